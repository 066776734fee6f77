"""Overlapping Allan deviation of the difference series (beyond the paper).

x is treated as "frequency"-type data; the slopes of adev(tau) name the noise type and the
largest adev^2 tau / var over short taus gives the correlation time (the spacing at which
samples become nearly independent).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ._run import as_segments, as_x, asdict, chunks

__all__ = ["AllanResult", "allan", "MIN_AVERAGES_SHARE"]

#: The correlation time uses taus <= T / MIN_AVERAGES_SHARE only (>= ~100 independent
#: averages: beyond, the estimate is too noisy).
MIN_AVERAGES_SHARE = 50.0
#: The longest continuous segment needs this many samples (two octave taus).
_MIN_SEGMENT = 4
#: Phase samples processed at a time by the second differences, for all taus in turn (the
#: phase slices of a chunk are read once per tau from memory or cache; on 2.16 M samples 2^18
#: took 51 ms, 2^15 62 ms, 2^13 84 ms: the per-call overhead dominates short chunks).
_CHUNK = 1 << 18
#: Slope limits between the noise types (adev ~ tau^slope: -1 periodic, -1/2 white, 0 flicker,
#: +1/2 random walk, +1 drift): the midpoints.
_SLOPE_LIMITS = (-0.75, -0.25, 0.25, 0.75)


def _noise_type(slope: float) -> str:
    if not math.isfinite(slope):
        return "unknown"
    l0, l1, l2, l3 = _SLOPE_LIMITS
    if slope < l0:
        return "periodic or anti-correlated"
    if slope < l1:
        return "white"
    if slope < l2:
        return "correlated (flicker-like)"
    if slope < l3:
        return "random walk"
    return "drift or slow oscillation"


@dataclass(frozen=True, repr=False)
class AllanResult:
    """Overlapping Allan deviation of x treated as "frequency"-type data.

    taus, adev, adev_err : allantools.oadev output (s; unit of x). slopes : d ln adev / d ln tau
    between successive taus (-1/2 white, 0 correlated/flicker, +1/2 random walk, +1 drift);
    noise_types : their names. correlation_time_s : max over tau <= T/50 of adev^2 tau / var
    (= dt for white noise, -> integrated correlation time tau_x dt for short-memory noise;
    tau <= T/50 only, so a correlation time beyond ~T/500 is underestimated).
    decimation_s : correlation_time_s rounded up to whole samples: samples this far apart are
    nearly independent (rho ~ e^-2 for AR(1)) and keep about half the information on D~_x
    (n_eff of the decimated AR(1) series ~ 0.5 n_eff); twice it leaves them practically
    independent but keeps only ~1/4.
    skipped, reason : no Allan deviation could be computed (constant series, too short a
    segment), and why; the tuples are then empty.
    """

    rate: float
    n_used: int
    taus: tuple
    adev: tuple
    adev_err: tuple
    slopes: tuple
    noise_types: tuple
    correlation_time_s: float
    decimation_s: float
    skipped: bool = False
    reason: str = ""

    def to_dict(self) -> dict:
        return asdict(self)

    def __repr__(self) -> str:
        if self.skipped:
            return f"AllanResult(skipped: {self.reason})"
        return (f"AllanResult({len(self.taus)} taus, correlation time "
                f"{self.correlation_time_s:.4g} s, decimation {self.decimation_s:.4g} s)")


def _oadev_freq(y, rate, mean=None):
    """allantools.oadev(y, rate, data_type="freq", taus="octave") for a finite series y.

    Same phase, taus, formula and output (taus with a single term are dropped, as allantools'
    remove_small_ns does; allantools itself is not imported: it imports scipy.stats). The sums of
    squared second differences of the phase, sum (x_{i+2m} - 2 x_{i+m} + x_i)^2, are accumulated
    chunk by chunk (_CHUNK samples) for all taus at each chunk position: the octave taus m = 1,
    2, 4, ... read the phase at offsets c, c + m, c + 2m, so neighbouring taus share slices
    (c + 2m of tau m is c + m of tau 2m), and there are no full-length temporaries. Same terms,
    summed in another order than allantools: equal up to rounding (tests compare it with
    allantools).
    """
    # frequency2phase without its copies: phase = [0, cumsum(y - mean y) / rate] (y is finite,
    # so allantools' trimming of leading / trailing NaNs does nothing, and nanmean is the mean)
    N = y.size + 1
    phase = np.empty(N)
    phase[0] = 0.0
    np.subtract(y, y.mean() if mean is None else mean, out=phase[1:])
    np.cumsum(phase[1:], out=phase[1:])
    phase[1:] *= 1.0 / float(rate)
    # tau_generator(phase, rate, "octave"): m = 1, 2, 4, ... < N
    maxn = np.floor(np.log2(N))
    ms = np.round((1.0 / rate) * np.logspace(0, int(maxn), int(maxn + 1), base=2.0) * rate)
    ms = ms[(ms < N) & (ms > 0)]
    # np.unique of this increasing array: its repeats dropped (np.unique would import numpy.ma)
    ms = ms[np.r_[True, ms[1:] != ms[:-1]]].astype(np.int64)
    taus = ms / float(rate)
    nvs = N - 2 * ms
    ssq = np.zeros(ms.size)
    C = _CHUNK
    buf = np.empty(C)
    for c in range(0, max(int(nvs.max()), 0), C):
        for i, mj in enumerate(ms.tolist()):
            nv = int(nvs[i])
            if nv <= c:  # nv falls with m: no longer tau has terms here
                break
            v = buf[: min(C, nv - c)]
            k = v.size
            np.multiply(phase[mj + c : mj + c + k], 2.0, out=v)
            np.subtract(phase[2 * mj + c : 2 * mj + c + k], v, out=v)
            v += phase[c : c + k]
            # einsum, not v @ v: a BLAS dot per chunk wakes BLAS threads, which stall for
            # seconds when the cores are busy (measured: 0.2 s single-threaded, 5 s)
            ssq[i] += float(np.einsum("i,i->", v, v))
    nv = np.maximum(nvs, 1).astype(float)
    ad = np.sqrt(ssq / (2.0 * nv)) / ms * rate
    ade, adn = ad / np.sqrt(nv), nv
    keep = adn > 1
    return taus[keep], ad[keep], ade[keep], adn[keep]


def allan(x, rate, *, segments=None) -> AllanResult:
    """Overlapping Allan deviation of the difference series (allantools, data_type="freq").

    Computed on the longest continuous segment at octave-spaced taus.

    Parameters
    ----------
    x : differences. rate : sampling rate, Hz. segments : optional continuous pieces.

    Examples
    --------
    >>> import numpy as np
    >>> a = allan(np.random.default_rng(0).standard_normal(10_000), 10.0)
    >>> 0.05 < a.correlation_time_s < 0.2    # white noise: ~ dt = 0.1 s
    True
    """
    x = as_x(x)
    segs = as_segments(x.size, segments)
    a0, b0 = max(segs, key=lambda s: s[1] - s[0])
    seg = x[a0:b0]
    mean = float(seg.mean())
    ss, varies = 0.0, False
    for c0, c1 in chunks([(0, seg.size)]):  # variance and constancy in one fused pass
        dc = seg[c0:c1] - mean
        ss += float(np.einsum("i,i->", dc, dc))
        varies = varies or bool(np.any(seg[c0:c1] != seg[0]))
    var = ss / seg.size
    if seg.size < _MIN_SEGMENT or not varies:
        nan = float("nan")
        why = ("the series is constant" if seg.size >= _MIN_SEGMENT else
               f"the longest continuous segment has {seg.size} samples (< {_MIN_SEGMENT})")
        return AllanResult(rate=float(rate), n_used=int(seg.size), taus=(), adev=(), adev_err=(),
                           slopes=(), noise_types=(), correlation_time_s=nan, decimation_s=nan,
                           skipped=True, reason=why)
    with np.errstate(all="ignore"):  # (thread-local, unlike warnings.catch_warnings: allan runs beside other checks)
        taus, ad, ade, _ = _oadev_freq(seg, float(rate), mean)
    taus, ad, ade = (np.asarray(v, dtype=float) for v in (taus, ad, ade))
    ok = np.isfinite(ad) & (ad > 0)
    taus, ad, ade = taus[ok], ad[ok], ade[ok]
    T = seg.size / float(rate)
    use = taus <= T / MIN_AVERAGES_SHARE
    if use.any() and var > 0:
        tc = float(np.max(ad[use] ** 2 * taus[use]) / var)
    else:
        tc = float("nan")
    slopes = np.diff(np.log(ad)) / np.diff(np.log(taus)) if taus.size > 1 else np.array([])
    # whole samples (the 1e-9 keeps an exact whole number of samples from rounding up)
    dec = math.ceil(tc * rate - 1e-9) / rate if math.isfinite(tc) else float("nan")
    return AllanResult(
        rate=float(rate), n_used=int(seg.size), taus=tuple(taus.tolist()), adev=tuple(ad.tolist()),
        adev_err=tuple(ade.tolist()), slopes=tuple(slopes.tolist()),
        noise_types=tuple(_noise_type(s) for s in slopes), correlation_time_s=tc,
        decimation_s=float(dec))
