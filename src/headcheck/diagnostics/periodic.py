"""Periodic components of one run: Schuler, daily and sea-wave oscillations (beyond the paper).

Long periods (Schuler 84.4 min, daily 24 h): weighted least-squares sinusoid fits on time bins,
each tested against the amplitudes fitted at neighbouring frequencies (F test). Sea waves
(5-20 s): Welch peaks against a running-median baseline.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ._dist import chi2_isf, chi2_sf, f_sf, welch_density
from ._run import DETECTION_ALPHA, Run, asdict

__all__ = ["SCHULER_PERIOD_S", "DAILY_PERIOD_S", "WAVE_BAND_S", "PeriodicComponent",
           "periodic_components", "RANDOM_AMPLITUDE_DOF"]

#: Schuler period, s (84.4 min).
SCHULER_PERIOD_S = 84.4 * 60.0
#: Daily period (solar day), s.
DAILY_PERIOD_S = 86400.0
#: Sea-wave band of periods, s.
WAVE_BAND_S = (5.0, 20.0)

#: Degrees of freedom that one run carries about the power of a periodic component whose
#: amplitude varies from run to run (Gaussian quadratures: the power A^2/2 is E(P) chi^2_2 / 2),
#: whatever the number of samples.
RANDOM_AMPLITUDE_DOF = 2.0

# -- long periods
#: Bins of 1/BINS_PER_PERIOD of the shortest candidate period (at least MIN_BIN_STEPS samples):
#: the averaging attenuates a sinusoid by sinc(1/32) = 0.998 (corrected), and 32 bins per period
#: keep the fit's cost independent of the sampling rate.
BINS_PER_PERIOD = 32.0
MIN_BIN_STEPS = 2
#: Neighbouring Fourier frequencies f_P + j/T used as the noise reference: |j| >= MIN_OFFSET,
#: within [f_P / NEIGHBOUR_FACTOR, NEIGHBOUR_FACTOR f_P] (a locally flat noise spectrum), above
#: EXCLUDE_BW / T, at least EXCLUDE_BW / T away from the other candidates, and below
#: NYQUIST_SHARE of the bins' Nyquist frequency 1 / (2 delta) (bin attenuation sinc >= 0.9).
NEIGHBOUR_FACTOR = 3.0
MIN_OFFSET = 2
EXCLUDE_BW = 1.5
NYQUIST_SHARE = 0.5

# -- sea-wave band
#: The series is averaged to steps of at least WAVE_STEP_S (Nyquist 2 Hz, above the band).
WAVE_STEP_S = 0.25
#: Welch segments of about WELCH_SEGMENT_S (a power of 2 samples, >= MIN_NPERSEG), and at
#: least MIN_WELCH_SEGMENTS of them in the longest continuous piece.
WELCH_SEGMENT_S = 200.0
MIN_NPERSEG = 16
MIN_WELCH_SEGMENTS = 8
#: Welch's equivalent degrees of freedom: 2 K / 1.056 for a Hann window with 50 % overlap.
WELCH_EDOF_HANN = 1.056
#: Half width (bins) of the running median that gives the baseline spectrum.
BASELINE_HALF_WIDTH = 12


@dataclass(frozen=True, repr=False)
class PeriodicComponent:
    """A detected oscillation.

    label : "schuler", "daily" or "wave". period_s : period, s. amplitude : sinusoid amplitude in
    the unit of x (for a wave peak: sqrt(2 * excess power in the peak)). amplitude_sd : its
    standard error (NaN for wave peaks). n_periods : run duration / period. power : A^2/2, its
    share of D~_x. p_value : of the detection test. coherent : fitted as a fixed sinusoid (True)
    or a narrow-band random process (wave). removed : fitted and removed before the correlation
    of the residual is estimated (coherent components only).
    dof : degrees of freedom one run carries about the component's power if its amplitude varies
    from run to run (RANDOM_AMPLITUDE_DOF = 2 for a coherent component; NaN for a wave peak,
    whose power is averaged over many periods within the run).
    """

    label: str
    period_s: float
    amplitude: float
    amplitude_sd: float
    n_periods: float
    power: float
    p_value: float
    significant: bool
    coherent: bool
    removed: bool
    dof: float = float("nan")

    def to_dict(self) -> dict:
        return asdict(self)

    def __repr__(self) -> str:
        return (f"PeriodicComponent({self.label}: period {self.period_s:.5g} s, amplitude "
                f"{self.amplitude:.4g}, {self.n_periods:.3g} periods, p={self.p_value:.3g})")


def _wls_sine(tb, xb, wb, freqs, T, t_mid):
    """Weighted LS of xb on [1, trend, cos, sin at each freq]; returns coefficients, fit."""
    tc = tb - t_mid
    cols = [np.ones_like(tb), tc / T]
    for f in freqs:
        cols += [np.cos(2 * np.pi * f * tc), np.sin(2 * np.pi * f * tc)]
    X = np.column_stack(cols)
    # normal equations (a few well-conditioned columns: 1, scaled trend, cos, sin): the same
    # solution as lstsq to rounding, without LAPACK's threaded least squares (which stalls on
    # a busy machine)
    Xw = X * wb[:, None]
    coef = np.linalg.solve(np.einsum("ti,tj->ij", Xw, X), np.einsum("ti,t->i", Xw, xb))
    return coef, np.einsum("ti,i->t", X, coef)


def periodic_components(x, t=None, *, segments=None, alpha=DETECTION_ALPHA, candidates=None,
                        include_insignificant=False) -> list[PeriodicComponent]:
    """Detect Schuler / daily oscillations and sea-wave lines in one run.

    Long periods (`candidates`, default Schuler 84.4 min and daily 24 h): the series is averaged
    in time bins of 1/32 Schuler period, a mean + linear trend + sinusoids at the candidates that
    the run covers at least once is fitted by weighted least squares, and each candidate's
    squared amplitude is compared with the squared amplitudes fitted to the residual at
    neighbouring Fourier frequencies f_P + j/T (|j| >= 2, within [f_P/3, 3 f_P]): under a locally
    flat noise spectrum the ratio is F(2, 2m). Sea-wave band (5-20 s): Welch spectrum of the
    longest continuous segment against a running-median baseline; a bin is significant when
    its ratio exceeds the chi-square quantile at alpha / (number of bins in the band).

    Parameters
    ----------
    x, t : differences and time stamps, s (t may be a scalar dt); or a prepared Run and no t.
    segments : optional [start, stop) index ranges of continuous pieces.
    alpha : significance level of each test (per candidate period; for the whole wave band).
    candidates : dict label -> period_s of long periods to test.
    include_insignificant : also return components that were not significant.

    Returns
    -------
    list of PeriodicComponent
    """
    run = Run.of(x, segments, t, need_t=True)
    cands = dict(candidates) if candidates is not None else {
        "schuler": SCHULER_PERIOD_S, "daily": DAILY_PERIOD_S}
    out = _long_periods(run, cands, alpha, include_insignificant)
    wave = _wave_peak(run, alpha, include_insignificant)
    if wave is not None:
        out.append(wave)
    return out


def _bin_of(ts, i, delta):
    """Bin index of sample(s) i: floor((t_i - t_0) / delta), the rule of :func:`_bins`."""
    return ((ts[i] - ts[0]) / delta).astype(np.int64)


def _bins(run: Run, delta):
    """Time bins of width delta: (bin means of x, bin mean times, counts); sample i lies in bin
    floor((t_i - t_0) / delta).

    Time stamps in order (the usual case) make the bin index non-decreasing: each bin is then a
    run of consecutive samples, whose first index a binary search of the bin edges finds (then
    checked against the rule itself at each edge), and one np.add.reduceat sums each of x and t
    (the same sums as weighted bincounts, without full-length index arrays); otherwise
    weighted bincounts.
    """
    ts, xs = run.ts, run.xs
    n = ts.size
    if n >= 2 and bool(np.all(ts[1:] >= ts[:-1])):
        nb = int(_bin_of(ts, n - 1, delta)) + 1
        k = np.arange(1, nb)
        s = np.searchsorted(ts, ts[0] + delta * k, side="left")  # first index of bin >= k
        # rounding at an edge may misplace the search by a sample or so: the rule decides
        for j in np.flatnonzero((s > 0) & (_bin_of(ts, np.maximum(s - 1, 0), delta) >= k)
                                | (s < n) & (_bin_of(ts, np.minimum(s, n - 1), delta) < k)):
            i = int(s[j])
            while i > 0 and _bin_of(ts, i - 1, delta) >= k[j]:
                i -= 1
            while i < n and _bin_of(ts, i, delta) < k[j]:
                i += 1
            s[j] = i
        starts = np.r_[0, s]
        cnt = np.diff(np.r_[starts, n])
        starts = starts[cnt > 0]
        cnt = cnt[cnt > 0].astype(float)
        return np.add.reduceat(xs, starts) / cnt, np.add.reduceat(ts, starts) / cnt, cnt
    b = ts - ts[0]
    b /= delta
    b = b.astype(np.int64)  # >= 0: truncation is the floor
    cnt = np.bincount(b).astype(float)
    keep = cnt > 0
    xb = (np.bincount(b, weights=xs)[keep]) / cnt[keep]
    tb = (np.bincount(b, weights=ts)[keep]) / cnt[keep]
    return xb, tb, cnt[keep]


def _neighbour_power(tb, res, wb, f0, other, T, t_mid, delta):
    """Squared amplitudes fitted to the residual at the neighbouring Fourier frequencies."""
    lo = max(EXCLUDE_BW / T, f0 / NEIGHBOUR_FACTOR)
    hi = min(NEIGHBOUR_FACTOR * f0, NYQUIST_SHARE * 0.5 / delta)
    js = [k for k in range(-int(T * f0) - 1, int(NEIGHBOUR_FACTOR * T * f0) + 2)
          if abs(k) >= MIN_OFFSET and lo <= f0 + k / T <= hi]
    nb = []
    for k in js:
        fk = f0 + k / T
        if any(abs(fk - fo) < EXCLUDE_BW / T for fo in other):
            continue
        ck, _ = _wls_sine(tb, res, wb, [fk], T, t_mid)
        nb.append((ck[2] ** 2 + ck[3] ** 2) / np.sinc(delta * fk) ** 2)
    return nb


def _long_periods(run: Run, cands, alpha, include_insignificant) -> list[PeriodicComponent]:
    """Candidates covered at least once: binned weighted LS fit and the F test per candidate."""
    ts, dt = run.ts, run.dt
    T = float(ts[-1] - ts[0]) + dt
    fit_c = {k: p for k, p in cands.items() if T / p >= 1.0}
    out: list[PeriodicComponent] = []
    if not fit_c:
        return out
    delta = max(min(fit_c.values()) / BINS_PER_PERIOD, MIN_BIN_STEPS * dt)
    xb, tb, wb = _bins(run, delta)
    t_mid = 0.5 * (ts[0] + ts[-1])
    labels = list(fit_c)
    freqs = [1.0 / fit_c[k] for k in labels]
    if xb.size < 2 * len(freqs) + 6:  # too few bins for the fit and its residual
        return out
    coef, fitted = _wls_sine(tb, xb, wb, freqs, T, t_mid)
    res = xb - fitted
    for j, lab in enumerate(labels):
        f0 = freqs[j]
        a, bb = coef[2 + 2 * j], coef[3 + 2 * j]
        atten = np.sinc(delta * f0)  # bin averaging attenuates the amplitude
        A2 = (a * a + bb * bb) / atten**2
        other = [ff for i, ff in enumerate(freqs) if i != j]
        nb = _neighbour_power(tb, res, wb, f0, other, T, t_mid, delta)
        if len(nb) >= 2:
            m = len(nb)
            s2 = float(np.mean(nb))
            # no noise at the neighbours: a sinusoid is certain, a zero amplitude undecided
            F = A2 / s2 if s2 > 0 else (float("inf") if A2 > 0 else float("nan"))
            p = f_sf(F, 2, 2 * m)
            asd = math.sqrt(s2 / 2.0)
        else:
            p, asd = float("nan"), float("nan")
        sig = bool(p < alpha)
        comp = PeriodicComponent(
            label=lab, period_s=float(fit_c[lab]), amplitude=float(math.sqrt(A2)),
            amplitude_sd=float(asd), n_periods=float(T * f0), power=float(A2 / 2.0),
            p_value=p, significant=sig, coherent=True, removed=sig, dof=RANDOM_AMPLITUDE_DOF)
        if sig or include_insignificant:
            out.append(comp)
    return out


def _wave_peak(run: Run, alpha, include_insignificant) -> PeriodicComponent | None:
    """The highest Welch peak in the sea-wave band of the longest continuous segment."""
    x, segs, ts, dt = run.x, run.segs, run.ts, run.dt
    T = float(ts[-1] - ts[0]) + dt
    lo_p, hi_p = WAVE_BAND_S
    a0, b0 = max(segs, key=lambda s: s[1] - s[0])
    seg = x[a0:b0]
    fac = max(1, int(WAVE_STEP_S // dt)) if dt < WAVE_STEP_S else 1
    if fac > 1:
        L = seg.size // fac * fac
        seg = seg[:L].reshape(-1, fac).mean(axis=1)
    dte = dt * fac
    nper = 1 << int(math.ceil(math.log2(max(WELCH_SEGMENT_S / dte, MIN_NPERSEG))))
    if not (2.0 * dte < lo_p and seg.size >= MIN_WELCH_SEGMENTS * nper):
        return None
    from numpy.lib.stride_tricks import sliding_window_view

    f, P = welch_density(seg - seg.mean(), 1.0 / dte, nper)
    K = 2 * seg.size // nper - 1
    nu = max(2.0 * K / WELCH_EDOF_HANN, 2.0)
    W = BASELINE_HALF_WIDTH
    Ppad = np.pad(P, W, mode="edge")
    # the running median of 2W + 1 bins: the middle of each window's partition (np.median's own
    # value for an odd count, without its masked-array check, which imports numpy.ma)
    base = np.partition(sliding_window_view(Ppad, 2 * W + 1), W, axis=1)[:, W]
    base = base / (chi2_isf(0.5, nu) / nu)  # the median of chi^2_nu / nu
    band = (f >= 1.0 / hi_p) & (f <= 1.0 / lo_p)
    nbins = int(band.sum())
    if not nbins:
        return None
    thr = chi2_isf(alpha / nbins, nu) / nu
    ratio = np.where(band, P / np.maximum(base, 1e-300), 0.0)
    k = int(np.argmax(ratio))
    pmin = float(min(1.0, chi2_sf(ratio[k] * nu, nu) * nbins))
    if not (ratio[k] > thr or include_insignificant):
        return None
    i0 = k
    while i0 > 0 and P[i0 - 1] > base[i0 - 1]:
        i0 -= 1
    i1 = k
    while i1 < P.size - 1 and P[i1 + 1] > base[i1 + 1]:
        i1 += 1
    df = f[1] - f[0]
    pw = float(np.sum(P[i0 : i1 + 1] - base[i0 : i1 + 1]) * df)
    fk = f[k]
    if 0 < k < P.size - 1:  # parabolic interpolation of the log peak
        y0, y1, y2 = np.log(P[k - 1 : k + 2])
        den = y0 - 2 * y1 + y2
        if den < 0:
            fk = f[k] + 0.5 * (y0 - y2) / den * df
    per = 1.0 / fk
    return PeriodicComponent(
        label="wave", period_s=float(per), amplitude=float(math.sqrt(2 * max(pw, 0))),
        amplitude_sd=float("nan"), n_periods=float(T / per), power=max(pw, 0.0),
        p_value=pmin, significant=bool(ratio[k] > thr), coherent=False, removed=False)
