"""Stationarity within one run: segment means and variances, linear trend, KPSS / ADF.

The paper assumes a stationary, ergodic difference series. The run is cut into pieces whose
means and log-variances are tested for homogeneity with correlation-aware standard errors, and
the OLS trend is tested with a HAC standard error; KPSS and ADF on block means are reported
beside (informative; statsmodels' computations without importing it, see _unitroot).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from ..stats.autocorr import LAZY_LAGS, exact_lags, fast_len, geyer_need, initial_sequence, sokal_window
from ._dist import chi2_sf, norm_sf
from ._run import DETECTION_ALPHA, Run, asdict, chunks, max_lag, periods_of
from ._unitroot import adf_level, kpss_level
from .variance import RESIDUAL_COARSE, RESIDUAL_NEED

__all__ = ["Stationarity", "stationarity", "N_SEGMENTS", "MAX_UNIT_ROOT_BLOCKS"]

#: The pieces' autocovariance serves tau_x (Geyer) and tau_var (Sokal on rho^2): the variance's
#: rule (variance.RESIDUAL_NEED) under a lag-hint key of its own (Run.lazy_acov) -- diagnose
#: runs this check on a second thread beside the variance. Exact up to the variance's
#: ``coarse_beyond``, the longer lags (only Sokal's sum of rho^2 for tau_var uses them when
#: Geyer closes early) from checked block means, as the variance's (variance.RESIDUAL_COARSE).
PIECES_HINT = "stationarity pieces"

#: Pieces the run is cut into for the homogeneity of means and variances.
N_SEGMENTS = 8
#: A piece enters the tests with at least this many samples.
MIN_PIECE = 4
#: KPSS / ADF run on block means of BLOCK_TAUS x tau_x samples (nearly independent, rho ~ e^-2
#: for AR(1)), and on at most MAX_UNIT_ROOT_BLOCKS of them (longer blocks for long runs: the
#: tests' cost grows with the series, their power on a slow drift does not need more).
BLOCK_TAUS = 2.0
MAX_UNIT_ROOT_BLOCKS = 5000
#: ... and only with at least MIN_UNIT_ROOT_BLOCKS blocks.
MIN_UNIT_ROOT_BLOCKS = 20
#: Lags of the ADF regression (z is nearly independent: a few lags suffice).
ADF_MAXLAG = 8
#: Each piece's own mean biases rho_hat(k) by ~ -tau_x / n_j; the correction factor
#: 1 - (2 M + 1) / n_j is kept >= MIN_MEAN_CORRECTION (short pieces: the bias is not linear).
MIN_MEAN_CORRECTION = 0.5
#: Floor of an estimated integrated time (a series anti-correlated at every lag).
MIN_TAU = 1e-6
#: With more continuous pieces than this, the passes run on gathered copies of the samples
#: (vectorised) instead of piece by piece (a Python loop per piece).
MANY_PIECES = 64
#: The trend test takes its residual's autocovariance from the pieces' one (:func:`_shared_ge`)
#: when the bound on what the time stamps' jitter leaves out is below this share of gamma_e(0)
#: (the estimator's own noise is ~1 / sqrt(n) of it: 1e-3 on 10^6 samples).
SHARED_GE_TOL = 1e-8


@dataclass(frozen=True, repr=False)
class Stationarity:
    """Stationarity of one run: segment means / variances and a linear trend.

    p_mean, p_var : chi-square homogeneity of the n_segments means and log-variances with
    correlation-aware standard errors. p_trend : two-sided test of the OLS slope with a HAC
    (long-run variance) standard error. stationary : all three above alpha / 3 (Bonferroni).
    trend_slope, trend_slope_sd : unit of x per second. p_kpss, p_adf : KPSS and ADF tests (as
    statsmodels computes them, diagnostics._unitroot) on a block-averaged, nearly independent
    series (informative, not part of `stationary`; KPSS p is clipped to [0.01, 0.1] by its
    table).
    skipped, reason : the tests could not run on this series (then stationary is None and the
    p values NaN), and why (a reason without skipped: a part that could not run, e.g. KPSS / ADF
    without enough blocks, or a shift between noise-free pieces).
    """

    stationary: bool | None
    alpha: float
    n_segments: int
    p_mean: float
    p_var: float
    p_trend: float
    trend_slope: float
    trend_slope_sd: float
    segment_means: tuple
    segment_mean_sd: tuple
    segment_vars: tuple
    n_eff_segment: float
    p_kpss: float
    p_adf: float
    decimation: int
    skipped: bool = False
    reason: str = ""

    def to_dict(self) -> dict:
        return asdict(self)

    def __repr__(self) -> str:
        if self.skipped:
            return f"Stationarity(skipped: {self.reason})"
        return (f"Stationarity(stationary={self.stationary}, p_mean={self.p_mean:.3g}, "
                f"p_var={self.p_var:.3g}, p_trend={self.p_trend:.3g})")

    @classmethod
    def skip(cls, reason: str, *, alpha: float, n_segments: int) -> "Stationarity":
        """The result of a series the tests cannot run on."""
        nan = float("nan")
        return cls(stationary=None, alpha=float(alpha), n_segments=int(n_segments), p_mean=nan,
                   p_var=nan, p_trend=nan, trend_slope=nan, trend_slope_sd=nan,
                   segment_means=(), segment_mean_sd=(), segment_vars=(), n_eff_segment=nan,
                   p_kpss=nan, p_adf=nan, decimation=0, skipped=True, reason=reason)


def stationarity(x, t=None, *, segments=None, n_segments=N_SEGMENTS, alpha=DETECTION_ALPHA, remove=None,
                 unit_root_tests=True) -> Stationarity:
    """Test one run for constant mean, constant variance and no linear trend.

    The run is cut into `n_segments` equal pieces (by index). The correlation is estimated from
    the series with each piece's own mean removed (so that a shift in the mean does not inflate
    it), pooled over the pieces, within continuous segments. Then

    * means: Q = sum (m_j - m_w)^2 / s_j^2, s_j^2 = gamma(0) tau_x / n_j, chi^2(J - 1);
    * variances: Q = sum n_j (ln v_j - l_w)^2 / c, c = (mu4/mu2^2 - 1) tau_var, chi^2(J - 1);
    * trend: z = b / sd(b), sd(b)^2 = gamma_e(0) tau_x,e / sum (t - t_mean)^2 (HAC).

    A series the tests cannot run on (constant, no piece of 2 samples) gives a result with
    ``skipped=True`` and the reason, never an exception.

    Parameters
    ----------
    x, t : differences and time stamps, s (t may be a scalar dt); or a prepared Run and no t.
    segments : optional [start, stop) index ranges of continuous pieces.
    n_segments : number of pieces.
    alpha : overall level; `stationary` is False when any p < alpha / 3.
    remove : periods (s) or PeriodicComponent objects to fit and remove first (a Schuler
        oscillation would otherwise look like a non-stationary mean).
    unit_root_tests : also run KPSS and ADF on the block-averaged series.
    """
    run = Run.of(x, segments, t, need_t=True)
    J = int(max(2, n_segments))
    r = run.residual1(periods_of(remove))
    pieces = _pieces(run, J)
    if not pieces:
        return Stationarity.skip("no piece of the run has 2 continuous samples", alpha=alpha,
                                 n_segments=J)
    means, counts, varis, d, mu2, mu4 = _piece_moments(r, run.n, pieces, J)
    psegs = [(a, b) for _, a, b in pieces]
    nn = int(sum(b - a for a, b in psegs))
    g = run.lazy_acov(d, RESIDUAL_NEED, psegs, max_lag(nn), hint_key=PIECES_HINT, **RESIDUAL_COARSE)
    if not g[0] > 0:
        return _constant_pieces(means, counts, alpha, J)
    rho = g / g[0]
    tau_x = _tau_within_pieces(rho, nn, len(pieces))
    tau_v = sokal_window(rho * rho).tau
    ok = counts >= MIN_PIECE
    c = max((mu4 / mu2**2 - 1.0) * tau_v, 1e-12)
    sj = np.sqrt(g[0] * tau_x / np.where(ok, counts, 1))
    p_mean, p_var = _homogeneity_of_pieces(means, counts, varis, ok, sj, c)
    slope, slope_sd, p_trend = _trend_test(run, r, nn, (d, g, pieces, means, mu2))
    del d
    Lb = int(max(1, math.ceil(BLOCK_TAUS * tau_x), math.ceil(nn / MAX_UNIT_ROOT_BLOCKS)))
    p_kpss, p_adf, why = (_unit_root_tests(r, run.segs, Lb) if unit_root_tests
                          else (math.nan, math.nan, ""))
    ps = [p for p in (p_mean, p_var, p_trend) if math.isfinite(p)]
    stat = bool(all(p >= alpha / 3.0 for p in ps))
    neff_seg = float(np.min(counts[ok]) / tau_x) if ok.any() else float("nan")
    return Stationarity(
        stationary=stat, alpha=float(alpha), n_segments=J, p_mean=p_mean, p_var=p_var,
        p_trend=p_trend, trend_slope=slope, trend_slope_sd=float(slope_sd),
        segment_means=tuple(float(v) for v in means), segment_mean_sd=tuple(float(v) for v in sj),
        segment_vars=tuple(float(v) for v in varis), n_eff_segment=neff_seg,
        p_kpss=p_kpss, p_adf=p_adf, decimation=Lb, reason=why)


def _constant_pieces(means, counts, alpha, J) -> Stationarity:
    """Every piece is constant: a constant series (skipped), or a mean that shifts between
    pieces with no noise at all (not stationary, with certainty: p_mean = 0)."""
    ok = counts >= MIN_PIECE
    if ok.sum() < 2 or np.ptp(means[ok]) == 0:
        return Stationarity.skip("the series is constant", alpha=alpha, n_segments=J)
    st = Stationarity.skip("", alpha=alpha, n_segments=J)
    return replace(st, stationary=False, p_mean=0.0, skipped=False,
                   segment_means=tuple(float(v) for v in means),
                   reason="constant within each piece, with different means: the mean shifts")


def _pieces(run: Run, J: int):
    """(j, a, b): the J equal index pieces cut by the continuous segments, >= 2 samples."""
    edges = np.linspace(0, run.n, J + 1).astype(int)
    A = np.array([a for a, _ in run.segs])
    B = np.array([b for _, b in run.segs])
    pieces = []
    for j in range(J):
        lo, hi = np.maximum(A, edges[j]), np.minimum(B, edges[j + 1])
        keep = hi - lo >= 2
        pieces += [(j, int(a), int(b)) for a, b in zip(lo[keep], hi[keep])]
    return pieces


def _piece_moments(r, n, pieces, J):
    """Means, counts and variances of the J pieces, r minus its piece's mean (d, defined on
    the pieces only) and the pooled mu2, mu4 of d; one pass for the means, one fused pass
    (in cache-sized chunks) for d and its sums of squares and fourth powers."""
    d = np.empty(n)  # read on the pieces only
    if len(pieces) > MANY_PIECES:
        return _piece_moments_gathered(r, d, pieces, J)
    sums, counts, m2 = np.zeros(J), np.zeros(J), np.zeros(J)
    for j, a, b in pieces:
        sums[j] += float(r[a:b].sum())
        counts[j] += b - a
    means = np.divide(sums, counts, out=np.zeros(J), where=counts > 0)
    s4 = 0.0
    for j, a, b in pieces:
        for c0, c1 in chunks([(a, b)]):
            dc = d[c0:c1]
            np.subtract(r[c0:c1], means[j], out=dc)
            q = dc * dc
            m2[j] += float(q.sum())
            s4 += float(np.einsum("i,i->", q, q))
    varis = np.divide(m2, counts - 1, out=np.zeros(J), where=counts > 1)
    nn = float(counts.sum())
    return means, counts, varis, d, float(m2.sum()) / nn, s4 / nn


def _piece_moments_gathered(r, d, pieces, J):
    """_piece_moments for many short pieces: on the gathered samples, by bincount."""
    pj = np.array([p[0] for p in pieces])
    starts = np.array([p[1] for p in pieces])
    lens = np.array([p[2] - p[1] for p in pieces])
    # the indices of all pieces' samples: concatenated aranges, vectorised
    pidx = np.repeat(starts - np.r_[0, np.cumsum(lens)[:-1]], lens) + np.arange(int(lens.sum()))
    jp = np.repeat(pj, lens)
    rp = r[pidx]
    counts = np.bincount(jp, minlength=J).astype(float)
    sums = np.bincount(jp, weights=rp, minlength=J)
    means = np.divide(sums, counts, out=np.zeros(J), where=counts > 0)
    dp = rp - means[jp]
    q = dp * dp
    m2 = np.bincount(jp, weights=q, minlength=J)
    s4 = float(np.einsum("i,i->", q, q))
    d[pidx] = dp
    varis = np.divide(m2, counts - 1, out=np.zeros(J), where=counts > 1)
    nn = float(counts.sum())
    return means, counts, varis, d, float(m2.sum()) / nn, s4 / nn


def _tau_within_pieces(rho, nn, n_pieces) -> float:
    """Geyer's tau_x of the series with each piece's mean removed, that removal's bias undone."""
    w = initial_sequence(rho)
    # each piece's own mean biases rho_hat(k) by ~ -tau_x / n_j: undo it for the Mx summed lags
    nj_mean = nn / max(n_pieces, 1)
    return max(w.tau, MIN_TAU) / max(1.0 - (2.0 * w.window + 1.0) / nj_mean, MIN_MEAN_CORRECTION)


def _homogeneity_of_pieces(means, counts, varis, ok, sj, c):
    """p values of the chi-square homogeneity of the piece means and log-variances."""
    w = np.where(ok, 1.0 / sj**2, 0.0)
    k = int(ok.sum())
    if k < 2:
        return float("nan"), float("nan")
    mw = np.sum(w * means) / np.sum(w)
    Qm = float(np.sum(w * (means - mw) ** 2))
    p_mean = chi2_sf(Qm, k - 1)
    lv = np.log(np.where(ok & (varis > 0), varis, 1.0))
    wv = np.where(ok, counts / c, 0.0)
    lw = np.sum(wv * lv) / np.sum(wv)
    Qv = float(np.sum(wv * (lv - lw) ** 2))
    p_var = chi2_sf(Qv, k - 1)
    return p_mean, p_var


def _trend_test(run: Run, r, nn, shared=None):
    """OLS slope of r on t, its HAC sd (Geyer's tau of the detrended residual), two-sided p.

    shared = (d, g, pieces, means, mu2) of the piece test: the detrended residual's
    autocovariance is then derived from the pieces' one when it can be (:func:`_shared_ge`).
    """
    segs, t = run.segs, run.t
    if shared is not None and len(segs) <= MANY_PIECES:
        got = _shared_ge(run, r, nn, *shared)
        if got is not None:
            slope, sxx, ge = got
            return _trend_p(slope, sxx, ge)
    gathered = len(segs) > MANY_PIECES  # many short segments: work on gathered copies
    if gathered:
        R, Tt, csegs = r[run.idx], t[run.idx], [(0, nn)]
    else:
        R, Tt, csegs = r, t, segs
    # means, then sums of t_c^2 and t_c e_c, then the detrended e, in cache-sized chunks
    tmean = sum(float(Tt[a:b].sum()) for a, b in csegs) / nn
    rmean = sum(float(R[a:b].sum()) for a, b in csegs) / nn
    sxx = sxy = 0.0
    for c0, c1 in chunks(csegs):
        tc = Tt[c0:c1] - tmean
        sxx += float(np.einsum("i,i->", tc, tc))
        sxy += float(np.einsum("i,i->", tc, R[c0:c1] - rmean))
    slope = sxy / sxx if sxx > 0 else float("nan")
    e = np.empty(run.n if not gathered else nn)  # read on the segments only
    for c0, c1 in chunks(csegs):
        ec = e[c0:c1]
        np.subtract(R[c0:c1], rmean, out=ec)
        ec -= slope * (Tt[c0:c1] - tmean)
    if gathered:
        full = np.empty(run.n)
        full[run.idx] = e
        e = full
        del R, Tt
    ge = run.lazy_acov(e, geyer_need, segs, max_lag(nn))
    del e
    return _trend_p(slope, sxx, ge)


def _trend_p(slope, sxx, ge):
    """(slope, HAC sd sqrt(gamma_e(0) tau_e / sxx), two-sided p) from e's autocovariance."""
    tau_e = initial_sequence(ge / ge[0]).tau if ge[0] > 0 else 1.0
    slope_sd = math.sqrt(ge[0] * max(tau_e, MIN_TAU) / sxx) if sxx > 0 else float("nan")
    p_trend = 2.0 * norm_sf(abs(slope / slope_sd)) if slope_sd > 0 else float("nan")
    return slope, slope_sd, p_trend


def _head_sums(total, last):
    """Sums over a piece less its last k terms, k = 0 .. len(last) (``last`` = its last terms)."""
    return total - np.r_[0.0, np.cumsum(last[::-1])]


def _tail_sums(total, first):
    """Sums over a piece less its first k terms, k = 0 .. len(first)."""
    return total - np.r_[0.0, np.cumsum(first)]


def _shared_ge(run: Run, r, nn, d, g, pieces, means, mu2):
    """(slope, sxx, gamma_e(0..K)) of the trend test from the pieces' autocovariance g of
    d = r - m_j (lags 0..K), or None when it cannot be derived.

    Within piece p, e = r - mean r - slope tau = d + f with f = mu_p - slope tau (mu_p = m_j -
    mean r, tau = t - mean t), so sum_i e_i e_{i+k} = sum d_i d_{i+k} + sum d_i f_{i+k} +
    sum f_i d_{i+k} + sum f_i f_{i+k}, and f_{i+k} = f_i - slope (t_{i+k} - t_i). With
    t_{i+k} - t_i = k h (h the piece's mean step) the three correction sums are sums over the
    piece less its first or last k terms (totals and edge cumulative sums: no lag products);
    what the steps' jitter leaves out is bounded by |slope| k (max step - min step) (sum |d| +
    sum |f|), and the path is taken only when that is below SHARED_GE_TOL gamma_e(0). The
    pairs across the cuts between pieces of one segment are added exactly (a short
    cross-correlation per cut). Exact to rounding otherwise; the same autocovariance as the
    direct computation on the series e (tests compare both). Needs pieces that tile the
    segments and are longer than K; Geyer's rule must close within K lags.

    Geyer's rule on e usually closes far inside g's lags (g's range is set by Sokal's window on
    the pieces, 10^5 lags on a slowly oscillating residual; Geyer needs ~10^2): the derivation
    is tried on the prefixes g[:K + 1], K in LAZY_LAGS, then on all of g's exact lags (up to
    RESIDUAL_COARSE's ``coarse_beyond``: the longer lags may come from block means), and the first K
    where the rule closes is kept -- the lags 0..K are the same numbers whichever prefix gives them,
    and the jitter bound, proportional to K, is smallest there.
    """
    segs, t = run.segs, run.t
    Kfull = exact_lags(g, RESIDUAL_COARSE.get("coarse_beyond"))  # beyond: maybe block means
    plen = [b - a for _, a, b in pieces]
    if nn != run.nn or Kfull < 1 or not g[0] > 0:
        return None
    Ks = [k for k in LAZY_LAGS if k < Kfull] + [Kfull]
    Ks = [k for k in Ks if min(plen) > k + 1]
    if not Ks:
        return None
    spread = run.step_spread
    tmean = sum(float(t[a:b].sum()) for a, b in segs) / nn
    rmean = sum(float(r[a:b].sum()) for a, b in segs) / nn
    P = len(pieces)
    St, Stt, Sdt = np.zeros(P), np.zeros(P), np.zeros(P)
    for q, (j, a, b) in enumerate(pieces):
        for c0, c1 in chunks([(a, b)]):
            tc = t[c0:c1] - tmean
            St[q] += float(tc.sum())
            Stt[q] += float(np.einsum("i,i->", tc, tc))
            Sdt[q] += float(np.einsum("i,i->", tc, d[c0:c1]))
    mu = np.array([means[j] - rmean for j, _, _ in pieces])
    L = np.array(plen, dtype=float)
    Sd = np.array([float(d[a:b].sum()) for _, a, b in pieces])  # ~0: d is centred per piece
    sxx = float(Stt.sum())
    if not sxx > 0:
        return None
    slope = float(np.sum(Sdt + mu * St)) / sxx  # sum tc (r - mean r) = sum tc (d + mu_p)
    absf = float(np.sum(L * np.abs(mu) + abs(slope) * np.sqrt(L * Stt)))
    # the cut pairs: i in a piece, i + k in the next one of the same segment
    seg_of = {a: next(s for s in range(len(segs)) if segs[s][0] <= a < segs[s][1])
              for _, a, _ in pieces}
    cuts = [(b0, a1) for (_, a0, b0), (_, a1, _) in zip(pieces, pieces[1:])
            if a1 == b0 and seg_of[a0] == seg_of[a1]]
    dev = None
    for K in Ks:
        ge = _shared_ge_lags(g[: K + 1] * nn, K, r, t, d, pieces, mu, L, St, Stt, Sdt, Sd,
                             slope, tmean, rmean, cuts)
        if ge is None:
            return None
        # what the jitter leaves out: |slope| max|delta| (sum |d| + sum |f|), sum |d| <=
        # sqrt(n sum d^2), delta = t_{i+k} - t_i - k h: |delta| <= k spread, and <= 2 dev,
        # dev the stamps' largest distance from the line through each piece's end stamps
        # (a grid with jitter: the jitter does not add up over k). Grows with K (or stays): a
        # larger K cannot pass where this one fails.
        scale = abs(slope) * (math.sqrt(nn * nn * mu2) + absf)
        if scale * K * spread > SHARED_GE_TOL * ge[0]:
            if dev is None:
                dev = _grid_deviation(t, pieces)
            if scale * min(K * spread, 2.0 * dev) > SHARED_GE_TOL * ge[0]:
                return None
        ge = ge / nn
        if not geyer_need(ge / ge[0]):
            return slope, sxx, ge
    return None


def _grid_deviation(t, pieces) -> float:
    """Largest |t_i - (t_a + (i - a) h)| over the pieces [a, b), h = (t_{b-1} - t_a) / (b - a - 1):
    how far the stamps stray from an even grid (one pass in cache-sized chunks)."""
    dev = 0.0
    for _, a, b in pieces:
        h = (t[b - 1] - t[a]) / (b - a - 1)
        for c0, c1 in chunks([(a, b)]):
            line = np.arange(c0 - a, c1 - a, dtype=float)
            line *= h
            line += t[a]
            np.subtract(t[c0:c1], line, out=line)
            dev = max(dev, float(np.max(np.abs(line, out=line))))
    return dev


def _shared_ge_lags(G, K, r, t, d, pieces, mu, L, St, Stt, Sdt, Sd, slope, tmean, rmean, cuts):
    """n gamma_e(0..K) from n gamma_d(0..K) = G (see :func:`_shared_ge`), or None when it is
    not positive at lag 0."""
    ks = np.arange(K + 1, dtype=float)
    corr = np.zeros(K + 1)
    for q, (j, a, b) in enumerate(pieces):
        h = (t[b - 1] - t[a]) / (b - a - 1)
        f_head = mu[q] - slope * (t[a : a + K] - tmean)  # first K samples of the piece
        f_tail = mu[q] - slope * (t[b - K : b] - tmean)  # last K
        d_head, d_tail = d[a : a + K], d[b - K : b]
        Sdf = mu[q] * Sd[q] - slope * Sdt[q]
        Sf = L[q] * mu[q] - slope * St[q]
        Sff = L[q] * mu[q] ** 2 - 2.0 * mu[q] * slope * St[q] + slope**2 * Stt[q]
        Hd, Td = _head_sums(Sd[q], d_tail), _tail_sums(Sd[q], d_head)
        Hdf, Tdf = _head_sums(Sdf, d_tail * f_tail), _tail_sums(Sdf, d_head * f_head)
        Hf, Hff = _head_sums(Sf, f_tail), _head_sums(Sff, f_tail * f_tail)
        corr += (Hdf - slope * h * ks * Hd) + (Tdf + slope * h * ks * Td) \
            + (Hff - slope * h * ks * Hf)
    for b0, a1 in cuts:
        lw = (r[b0 - K : b0] - rmean) - slope * (t[b0 - K : b0] - tmean)
        rw = (r[a1 : a1 + K] - rmean) - slope * (t[a1 : a1 + K] - tmean)
        m = fast_len(2 * K + 1)
        cc = np.fft.irfft(np.conj(np.fft.rfft(lw, m)) * np.fft.rfft(rw, m), m)
        # E(k) = sum_q lw[q] rw[q + k - K], k = 1..K: shift s = k - K <= 0 sits at cc[m + s]
        corr[1:] += np.r_[cc[m - K + 1 :], cc[0]]
    Ge = G + corr
    return Ge if Ge[0] > 0 else None


def _unit_root_tests(r, segs, Lb):
    """KPSS and ADF p values on block means of Lb samples, and why they are NaN (too few
    blocks, statsmodels failure) or ""."""
    blocks = [r[a : a + (b - a) // Lb * Lb].reshape(-1, Lb).mean(axis=1)
              for a, b in segs if b - a >= Lb]
    nz = sum(z.size for z in blocks)
    if nz < MIN_UNIT_ROOT_BLOCKS:
        return (float("nan"), float("nan"),
                f"KPSS / ADF not run: {nz} blocks of {Lb} continuous samples "
                f"(~{BLOCK_TAUS:g} correlation times), {MIN_UNIT_ROOT_BLOCKS} needed")
    z = np.concatenate(blocks)
    p_kpss = p_adf = float("nan")
    why = ""
    try:
        p_kpss = kpss_level(z)[1]
        p_adf = adf_level(z, ADF_MAXLAG)[1]  # z nearly independent: a few lags suffice
    except (ValueError, ArithmeticError, np.linalg.LinAlgError) as e:  # degenerate z: NaN
        why = f"KPSS / ADF failed: {type(e).__name__}: {e}"
    return p_kpss, p_adf, why
