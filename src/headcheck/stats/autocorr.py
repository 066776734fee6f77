"""THE autocovariance, Sokal's window, Geyer's initial sequence and n_eff (one home).

Shared by :mod:`headcheck.diagnostics` and :mod:`headcheck.hat`. Conventions (the same
everywhere in headcheck):

* autocovariance ``gamma(k) = sum_seg sum_i d_i d_{i+k} / N`` of a centred series, lag
  products taken within continuous segments only, divisor ``N`` = all samples in the segments
  (the biased, positive-definite estimator), computed by FFT (exact up to rounding);
* Sokal's automatic window: the lag sum ``tau(M) = 1 + 2 sum_{k=1}^{M} r(k)`` stops at the first
  ``M >= c tau(M)``, ``c = SOKAL_C = 5`` (Sokal 1997; emcee's ``autocorr.py``);
* Geyer's initial monotone sequence for ``tau_x = 1 + 2 sum rho(k)`` (Geyer 1992);
* ``n_eff = n / tau``.

The transforms are numpy.fft at 5-smooth lengths (:func:`fast_len`); scipy.fft is not imported
(its import costs ~0.2 s per process).

Every statistic here is a "first lag where ..." rule, so the autocovariance need only be
computed as far as the rule fires: ``autocovariance(..., need=rule)`` tries short lag ranges
first (cheap blocked transforms) and returns as soon as ``rule`` is decided (the numbers are
those of the full lag range).

Examples
--------
>>> import numpy as np
>>> from scipy.signal import lfilter
>>> x = lfilter([1.0], [1.0, -0.5], np.random.default_rng(0).standard_normal(200_000))
>>> 2.8 < integrated_time(x).tau < 3.2        # AR(1): (1 + 0.5) / (1 - 0.5) = 3
True
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..errors import HeadcheckError

__all__ = [
    "SOKAL_C", "LAZY_LAGS", "IntegratedTime", "autocovariance", "cross_covariance",
    "sokal_window", "initial_sequence", "exact_lags", "variance_time", "bartlett_factor", "sokal_need",
    "geyer_need", "combine_needs", "integrated_time", "n_effective", "segment_ranges", "fast_len",
    "COARSE_BLOCKS", "COARSE_SPAN", "COARSE_TOL", "COARSE_FINE_BLOCKS", "PROBE_LAGS_FACTOR", "PROBE_RATIO",
]

#: Sokal's window constant: the lag sum stops at the first M with M >= C * tau(M).
SOKAL_C = 5.0

#: Lag ranges tried, in turn, by ``autocovariance(..., need=...)`` before the full lag range.
#: The blocked transform's cost grows only slowly with the lags (numpy.fft, 2.16 M samples on a
#: quiet core: ~17 ms at 2^10 lags, ~25 ms at 2^14, one full-length transform pair ~0.14 s), so
#: a failed short try costs nearly as much as a longer one that succeeds: 2^10 lags first
#: (enough for most residuals), then a factor 16 at a time.
LAZY_LAGS = (1 << 10, 1 << 14, 1 << 17, 1 << 19)
#: ... but a long series first tries the first of those ranges on a probe: the first
#: PROBE_LAGS_FACTOR x LAZY_LAGS[0] samples of its longest segment (~1 ms), when the series has at
#: least PROBE_RATIO times that many. When the rule is not decided there either (a correlation far
#: longer than the range: the heading-rate term of an uncorrected clock offset, ~1400 lags on the
#: 12 h bench pair, ~1360 on the probe), the whole-series try, a pass over the series (~35 ms on
#: 2 M samples) that would fail too, is skipped. Only which tries are made changes (the returned
#: statistics are the rule's, whatever range decides it).
PROBE_LAGS_FACTOR = 64
PROBE_RATIO = 16

#: Smallest block of the blocked transform (a power of 2): shorter blocks cost more in overhead.
_MIN_BLOCK_LOG2 = 8
#: Padded blocks transformed at a time by the blocked transform (2 MB of float64: the block
#: buffer, its transform and the products stay in cache; 8 MB chunks were 1.5x slower).
_CHUNK_VALUES = 1 << 18
#: Segments this long (2 M samples) run out of cache in one transform: blocked from 8 blocks.
_LONG_SEGMENT = 1 << 21
#: More segments than this are packed into one series, each followed by max_lag zeros (no
#: product spans two segments), when the zeros add at most PACK_OVERHEAD times the samples:
#: one transform instead of one per segment (10^5 two-sample segments: 8 s -> 0.05 s).
_MANY_SEGMENTS = 16
_PACK_OVERHEAD = 2

#: ``autocovariance(..., coarse_beyond=K)``: the lags beyond K come from the means of blocks of
#: b samples, b = N / COARSE_BLOCKS (rounded up) but at most K / COARSE_SPAN, so that the block
#: series has at most ~COARSE_BLOCKS samples and the smoothing (a triangle of half-width b) is
#: short against every lag it serves (see :func:`_acov_coarse`).
COARSE_BLOCKS = 1 << 16
COARSE_SPAN = 64
#: ``coarse_tol``: the checked coarse path (see :func:`_coarse_checked`) keeps the block-mean
#: lags only when, on the exact lags (K/2, K], their sum of rho^2 is within coarse_tol times the
#: relative sd of Sokal's sum there, sqrt(2 (2K + 1) / N); COARSE_TOL is the value the variance
#: checks use (5 % of that sd), COARSE_FINE_BLOCKS their number of block means (blocks of 8
#: samples on 2 M samples: a 400-sample oscillation of rho keeps ~99.5 % of its rho^2, while
#: 32-sample blocks lose ~7 %).
COARSE_TOL = 0.05
COARSE_FINE_BLOCKS = 1 << 18


@dataclass(frozen=True, repr=False)
class IntegratedTime:
    """An integrated autocorrelation time and the lag window it was summed over.

    Attributes
    ----------
    tau : 1 + 2 sum of the lag terms (>= 1 for positive correlation).
    window : last lag summed (Sokal's M, or Geyer's last lag used).
    converged : the rule fired inside the lags given (False: tau is a lower bound).
    """

    tau: float
    window: int
    converged: bool

    def to_dict(self) -> dict:
        return {"tau": float(self.tau), "window": int(self.window),
                "converged": bool(self.converged)}

    def __repr__(self) -> str:
        return (f"IntegratedTime(tau={self.tau:.4g}, window={self.window}, "
                f"converged={self.converged})")


# ----------------------------------------------------------------------------------------------
# segments
# ----------------------------------------------------------------------------------------------


def segment_ranges(n: int, segments) -> list[tuple[int, int]]:
    """[start, stop) index ranges with at least 2 samples, sorted and checked (inside the series,
    not overlapping); None = the whole series. The one rule for segments of a difference series."""
    if segments is None:
        return [(0, n)]
    out = []
    for s in segments:
        a, b = int(s[0]), int(s[1])
        if not 0 <= a <= b <= n:
            raise HeadcheckError(f"segment [{a}, {b}) lies outside the series of {n} samples")
        if b - a >= 2:
            out.append((a, b))
    out.sort()
    for (a0, b0), (a1, _) in zip(out, out[1:]):
        if a1 < b0:
            raise HeadcheckError(f"segments [{a0}, {b0}) and [{a1}, ...) overlap")
    if not out:
        raise HeadcheckError("no segment has at least 2 samples")
    return out


# ----------------------------------------------------------------------------------------------
# FFT autocovariance
# ----------------------------------------------------------------------------------------------


def fast_len(n: int) -> int:
    """Smallest 5-smooth integer (2^a 3^b 5^c) >= n: a length numpy.fft transforms fast.

    Examples
    --------
    >>> [fast_len(n) for n in (1, 7, 97, 1025, 2_160_000, 2_160_001)]
    [1, 8, 100, 1080, 2160000, 2187000]
    """
    n = int(n)
    if n <= 1:
        return 1
    best = 1 << (n - 1).bit_length()  # the power of 2
    p5 = 1
    while p5 < best:
        p35 = p5
        while p35 < best:
            q = -(-n // p35)  # the power of 2 that brings p35 to >= n
            c = p35 * (1 << (q - 1).bit_length())
            best = min(best, c)
            p35 *= 3
        p5 *= 5
    return best


def _block_len(m: int) -> int:
    """Block length of the blocked transform for lags 0..m: a power of 2 >= m (>= 256)."""
    return 1 << max(int(math.ceil(math.log2(max(m, 1)))), _MIN_BLOCK_LOG2)


def _acov_blocked(s: np.ndarray, m: int, shift: float = 0.0) -> np.ndarray:
    """sum_i d_i d_{i+k}, k = 0..m, d = s - shift, by FFTs of short blocks (overlap method;
    exact to rounding; the shift is subtracted while the blocks are filled: no centred copy).

    The series is cut into blocks of B >= m samples, each zero-padded to 2B. With U_j the rfft
    of block j, the rfft of [block j, block j+1] is U_j + (-1)^f U_{j+1}, so
    sum_j conj(U_j) (U_j + (-1)^f U_{j+1}) is the spectrum of the lag products up to lag B:
    one batched short rfft of the data and one short irfft instead of two transforms of length
    n + m. The blocks are processed a few MB at a time.
    """
    L = s.size
    B = _block_len(m)
    nf = 2 * B
    nb = -(-L // B)
    chunk = max(1, _CHUNK_VALUES // nf)
    sign = np.ones(B + 1)
    sign[1::2] = -1.0
    acc = np.zeros(B + 1)
    cross = np.zeros(B + 1, dtype=complex)
    buf = np.zeros((min(chunk, nb), nf))
    tmp = np.empty((max(min(chunk, nb) - 1, 1), B + 1), dtype=complex)
    prev = None
    for c0 in range(0, nb, chunk):
        k = min(nb, c0 + chunk) - c0
        piece = s[c0 * B : min(L, (c0 + k) * B)]
        kf = piece.size // B
        np.subtract(piece[: kf * B].reshape(kf, B), shift, out=buf[:kf, :B])
        if kf < k:  # the last, partial block
            buf[kf, :] = 0.0
            np.subtract(piece[kf * B :], shift, out=buf[kf, : piece.size - kf * B])
        U = np.fft.rfft(buf[:k], axis=1)
        V = U.view(np.float64)  # (re, im) pairs, contiguous
        q = np.einsum("ij,ij->j", V, V)
        acc += q[0::2] + q[1::2]  # sum_j |U_j|^2
        if k > 1:
            np.conjugate(U[:-1], out=tmp[: k - 1])
            tmp[: k - 1] *= U[1:]
            cross += tmp[: k - 1].sum(axis=0)  # sum_j conj(U_j) U_{j+1}
        if prev is not None:
            cross += prev.conj() * U[0]
        prev = U[-1].copy()
    cross *= sign
    cross += acc
    return np.fft.irfft(cross, nf)[: m + 1]


def _acov_segments(d: np.ndarray, segs, maxlag: int | None = None,
                   shift: float = 0.0) -> np.ndarray:
    """Pooled autocovariance of d - shift (centred: shift = the pooled mean, or 0 for a centred
    d) over validated segments, by FFT.

    Short lag ranges (a few per cent of a segment) use the blocked transform, long ones one
    rfft of a fast length (:func:`fast_len` >= L + maxlag + 1: the lags up to maxlag need only
    that much zero padding, not 2L); both exact to rounding.
    """
    longest = max(b - a for a, b in segs)
    if maxlag is None:
        maxlag = longest - 1
    maxlag = int(min(maxlag, longest - 1))
    tot = np.zeros(maxlag + 1)
    N = sum(b - a for a, b in segs)  # the divisor: samples in the segments
    if len(segs) > _MANY_SEGMENTS and len(segs) * maxlag <= _PACK_OVERHEAD * N:
        packed = np.zeros(N + len(segs) * maxlag)
        at = 0
        for a, b in segs:
            np.subtract(d[a:b], shift, out=packed[at : at + b - a])
            at += b - a + maxlag
        d, segs, shift = packed, [(0, packed.size)], 0.0
    for a, b in segs:
        s = d[a:b]
        L = s.size
        m = min(maxlag, L - 1)
        B = _block_len(m)
        # blocked when the blocks are short against the segment; long segments, whose
        # full-length transform runs out of cache, gain already at 8 blocks
        if m >= 1 and (16 * B <= L or (L >= _LONG_SEGMENT and 8 * B <= L)):
            tot[: m + 1] += _acov_blocked(s, m, shift)
            continue
        nfft = fast_len(L + m + 1)
        f = np.fft.rfft(s - shift if shift else s, nfft)
        pw = f.real**2
        pw += f.imag**2
        del f  # |f|^2 is real: its irfft is the same as that of the complex |f|^2
        tot[: m + 1] += np.fft.irfft(pw, nfft)[: m + 1]
        del pw
    return tot / N


def _acov_coarse(d, segs, K: int, maxlag: int, shift: float = 0.0,
                 blocks: int = COARSE_BLOCKS, start: int | None = None) -> np.ndarray:
    """gamma(K+1 .. maxlag) of a centred series, from the autocovariance of its block means.

    With z_m the means of consecutive blocks of b samples (whole blocks within each segment),
    b^2 sum_m z_m z_{m+j} is the sum of d_i d_{i+jb+h} over the pairs of samples of blocks m and
    m + j: for each |h| < b, b - |h| of the b positions i mod b. Up to the segments' ends
    (O(b / L) of the products), ``b sum_m z_m z_{m+j} / N = sum_h w_h gamma(jb + h)`` with
    weights ``w_h = (b - |h|) / b^2`` summing to 1, i.e. gamma smoothed by a triangle of
    half-width b centred on lag jb. Where gamma varies slowly against b -- the long lags of a rule
    that did not decide within K >= COARSE_SPAN b lags: a slow oscillation, a long memory -- this
    is gamma(jb) + O(b^2 gamma'' / 12), and the linear interpolation between block lags adds
    O(b^2 gamma'' / 8): for a sinusoid of period P samples a relative (2 pi b / P)^2 / 8 (1e-7 for
    the Schuler period at 50 Hz, b = 33). The estimator's own sampling noise at each lag
    (~ gamma(0) / sqrt(N)) is smoothed too, so a sum of powers of rho over many lags keeps its
    value, and a lag where |rho| crosses a level moves by about that noise over the slope of rho.
    Not for short lags (a white-noise spike or a short correlation would be blurred): the lags up
    to K stay exact. One transform of ~N / b samples instead of one of N + maxlag.

    ``blocks``: the number of block means (b = N / blocks rounded up, at most K / COARSE_SPAN);
    ``start``: return the lags start .. maxlag instead of K+1 .. maxlag (for a comparison with
    exact lags).
    """
    N = sum(b - a for a, b in segs)
    blk = max(1, min(K // COARSE_SPAN, -(-N // int(blocks))))
    k0 = K + 1 if start is None else int(start)
    zs, zsegs, at = [], [], 0
    for a, b in segs:
        m = (b - a) // blk
        if m >= 2:
            zs.append(d[a : a + m * blk].reshape(m, blk).mean(axis=1) - shift)
            zsegs.append((at, at + m))
            at += m
    out = np.zeros(maxlag + 1 - k0)
    if not zs:
        return out
    z = np.concatenate(zs)
    nj = maxlag // blk + 2  # block lags 0 .. nj - 1 bracket every lag up to maxlag
    J = min(nj - 1, max(b - a for a, b in zsegs) - 1)
    gz = np.zeros(nj)
    gz[: J + 1] = _acov_segments(z, zsegs, J) * (z.size * blk / N)
    # linear interpolation at every lag k = j blk + r, 0 <= r < blk, as one outer product
    frac = np.arange(blk) / float(blk)
    grid = gz[:-1, None] + (gz[1:] - gz[:-1])[:, None] * frac[None, :]
    return grid.ravel()[k0 : maxlag + 1]


def _coarse_checked(g, d, segs, K, full, shift, blocks, tol):
    """The lags K+1 .. full from block means (:func:`_acov_coarse`), or None when they fail the
    check on the exact lags g[0..K].

    The block means smooth gamma by a triangle of half-width b and the lags between block lags
    are interpolated: a component of gamma oscillating over P lags keeps ~1 - 0.2 (2 pi b / P)^2
    of its amplitude, so ~1 - 0.4 (2 pi b / P)^2 of its rho^2 -- the same share at every lag (a
    linear filter of gamma), so the error of a sum of rho^2 over long lags shows on the lags the
    exact range already holds. The
    coarse grid is therefore also computed on (K/2, K] and its sum of rho^2 there compared with
    the exact one: the block-mean lags are kept only when the relative difference is at most
    ``tol`` sqrt(2 (2K + 1) / N), tol times the relative sd of Sokal's sum tau(K) (Bartlett; the
    sd is larger at every window beyond K). Else None: the caller computes the exact lags. A
    check on data, not a bound: a component whose share of rho^2 grows beyond K (a coherent
    oscillation under a broad correlation that dies out near K) can be underweighted by the
    ratio of its shares -- tests compare with the exact path on such series.
    """
    N = sum(b - a for a, b in segs)
    k0 = K // 2 + 1
    gc = _acov_coarse(d, segs, K, full, shift, blocks, start=k0)
    ex = g[k0 : K + 1]
    se = float(np.einsum("i,i->", ex, ex))
    co = gc[: K + 1 - k0]
    sc = float(np.einsum("i,i->", co, co))
    if not se > 0 or abs(sc - se) > tol * math.sqrt(2.0 * (2 * K + 1) / N) * se:
        return None
    return gc[K + 1 - k0 :]


def exact_lags(g, coarse_beyond=None) -> int:
    """The last lag of an autocovariance g (:func:`autocovariance`) that is computed exactly:
    its whole range, or at most ``coarse_beyond`` when the lags beyond may come from block means.

    Examples
    --------
    >>> exact_lags(np.ones(100)), exact_lags(np.ones(100), 16), exact_lags(np.ones(10), 16)
    (99, 16, 9)
    """
    return g.size - 1 if coarse_beyond is None else min(g.size - 1, int(coarse_beyond))


def _probe_need(d, segs, need, shift) -> int:
    """need() on the first lazy lag range of a probe (see PROBE_LAGS_FACTOR): the lags the rule
    takes there when that is more than the range, else 0 (decided there, or a series too short
    for a probe)."""
    m = LAZY_LAGS[0]
    P = PROBE_LAGS_FACTOR * m
    a, b = max(segs, key=lambda s: s[1] - s[0])
    if b - a < P or sum(e - s for s, e in segs) < PROBE_RATIO * P:
        return 0
    g = _acov_segments(d, [(a, a + P)], m, shift)
    if not g[0] > 0:
        return 0
    h = int(need(g / g[0]))
    return h if h > m else 0


def _acov_lazy(d, segs, maxlag, need, start_lag=0, coarse_beyond=None, shift=0.0,
               coarse_blocks=COARSE_BLOCKS, coarse_tol=None) -> np.ndarray:
    """_acov_segments up to `maxlag`, computed only as far as ``need`` says (see the module);
    with ``coarse_beyond`` K, the lags beyond K from block means when the rule is undecided
    within K exact lags (:func:`_acov_coarse`; with ``coarse_tol``, only when they pass
    :func:`_coarse_checked`, else all lags exact)."""
    longest = max(b - a for a, b in segs)
    full = int(min(maxlag, longest - 1))
    coarse = coarse_beyond is not None and 4 * int(coarse_beyond) < full
    hint = int(start_lag)
    if hint <= LAZY_LAGS[0] < full // 4:
        hint = max(hint, _probe_need(d, segs, need, shift))
    g = None
    for m in LAZY_LAGS:
        if coarse and m > coarse_beyond:
            break
        if m < hint:
            continue
        if 4 * m >= full:
            break
        g = _acov_segments(d, segs, m, shift)
        if g[0] <= 0:
            break
        hint = need(g / g[0])
        if not hint:
            return g
    if coarse:
        K = int(coarse_beyond)
        if g is None or g.size != K + 1:
            g = _acov_segments(d, segs, K, shift)
        if g[0] > 0 and need(g / g[0]):
            if coarse_tol is None:
                return np.concatenate([g, _acov_coarse(d, segs, K, full, shift, coarse_blocks)])
            tail = _coarse_checked(g, d, segs, K, full, shift, coarse_blocks, coarse_tol)
            if tail is not None:
                return np.concatenate([g, tail])
            return _acov_segments(d, segs, full, shift)
        return g
    return _acov_segments(d, segs, full, shift)


def autocovariance(x, max_lag=None, segments=None, *, demean=True,
                   need: Callable[[np.ndarray], int] | None = None,
                   start_lag: int = 0, coarse_beyond: int | None = None,
                   shift: float | None = None, coarse_blocks: int = COARSE_BLOCKS,
                   coarse_tol: float | None = None) -> np.ndarray:
    """Pooled autocovariance gamma(0..max_lag) of a series, within segments, by FFT.

    gamma(k) = sum_seg sum_i d_i d_{i+k} / N, with d = x minus its pooled mean (or x itself
    when ``demean=False``) and N the number of samples in the segments (the biased,
    positive-definite estimator). Exact up to rounding (~1e-15 gamma(0)).

    Parameters
    ----------
    x : 1-D array.
    max_lag : largest lag (clipped to the longest segment's length - 1); None = all lags.
    segments : optional [start, stop) index ranges of continuous pieces; lag products are taken
        within pieces only, samples outside them are ignored.
    demean : subtract the mean of the samples in the segments first (False: x is centred, or
        ``shift`` is its mean). The subtraction is done as the transform reads x: no copy.
    need : a "first lag where ..." rule ``need(rho) -> int`` (0 when decided inside the lags of
        rho, else a lower bound on the lags it takes; e.g. :func:`sokal_need`). With it, short
        lag ranges (:data:`LAZY_LAGS`) are tried first and the returned array may be shorter
        than ``max_lag + 1``, but the rule's statistics are those of the full lag range.
    start_lag : with ``need``, skip the tried lag ranges shorter than this (e.g. the range a
        similar series needed: saves the tries that would fail).
    coarse_beyond : with ``need``, a lag K: when the rule is not decided within K exact lags,
        the lags K+1 .. max_lag are estimated from the autocovariance of block means (gamma
        smoothed over a few lags, exact in the limit of a gamma that varies slowly at those
        lags; see ``_acov_coarse`` for the error) instead of a transform of the whole length.
        For rules that sum powers of rho over many lags or look for a level crossing of a slow
        correlation (the error law's), not for a window that must resolve single lags. Only when
        max_lag > 4 K; None = all lags exact.
    shift : with ``demean=False``, the constant to subtract (a mean computed elsewhere).
    coarse_blocks : with ``coarse_beyond``, the number of block means (default COARSE_BLOCKS;
        more blocks: shorter ones, less smoothing, a longer transform).
    coarse_tol : with ``coarse_beyond``, keep the block-mean lags only if they pass the check
        of ``_coarse_checked`` on the exact lags (K/2, K] (their sum of rho^2 within coarse_tol
        times its relative sd), else compute all lags exactly; None = no check. For sums of
        rho^2 over long lags (Sokal's window of tau_var: COARSE_TOL, COARSE_FINE_BLOCKS).

    Returns
    -------
    numpy.ndarray of gamma(0), gamma(1), ...

    Examples
    --------
    >>> import numpy as np
    >>> g = autocovariance(np.array([1.0, -1.0, 1.0, -1.0]), 2)
    >>> np.allclose(g, [1.0, -0.75, 0.5])
    True
    """
    x = np.asarray(x, dtype=float).ravel()
    segs = segment_ranges(x.size, segments)
    if demean:
        if segments is None:
            shift = float(x.mean())
        else:
            N = sum(b - a for a, b in segs)
            shift = sum(float(x[a:b].sum()) for a, b in segs) / N
    shift = 0.0 if shift is None else float(shift)
    d = x
    longest = max(b - a for a, b in segs)
    m = longest - 1 if max_lag is None else int(min(max_lag, longest - 1))
    if m < 0:
        raise HeadcheckError(f"max_lag must be >= 0, got {max_lag}")
    if need is not None:
        return _acov_lazy(d, segs, m, need, start_lag, coarse_beyond, shift, coarse_blocks,
                          coarse_tol)
    return _acov_segments(d, segs, m, shift)


def cross_covariance(Y, max_lag, segments=None) -> np.ndarray:
    """Pooled cross-covariances Gamma[h, u, v] = sum_seg sum_t Y_u(t+h) Y_v(t) / N, by FFT.

    For already centred channels Y (m x n), lags h = 0..max_lag, lag products within segments
    only, N = samples in the segments (as :func:`autocovariance`: Gamma[:, u, u] is channel
    u's autocovariance). Gamma[h].T is the lag -h matrix.

    Parameters
    ----------
    Y : 2-D array (channels x samples), centred.
    max_lag : largest lag (clipped to the longest segment's length - 1).
    segments : optional [start, stop) index ranges of continuous pieces.

    Returns
    -------
    numpy.ndarray of shape (max_lag + 1, m, m)

    Examples
    --------
    >>> import numpy as np
    >>> Y = np.array([[1.0, 0.0, -1.0], [0.0, 1.0, -1.0]])
    >>> G = cross_covariance(Y, 1)
    >>> round(float(G[1, 1, 0]), 12)      # (Y_1(1) Y_0(0) + Y_1(2) Y_0(1)) / 3 = 1/3
    0.333333333333
    """
    Y = np.atleast_2d(np.asarray(Y, dtype=float))
    m, n = Y.shape
    segs = segment_ranges(n, segments)
    longest = max(b - a for a, b in segs)
    hmax = int(min(max_lag, longest - 1))
    G = np.zeros((hmax + 1, m, m))
    N = 0
    for a, b in segs:
        L = b - a
        N += L
        h = min(hmax, L - 1)
        nfft = fast_len(L + h + 1)
        F = np.fft.rfft(Y[:, a:b], nfft, axis=1)
        Fc = np.conj(F)
        for u in range(m):
            # r_uv(h) = sum_t Y_u(t+h) Y_v(t) = irfft(F_u conj(F_v))[h]
            R = np.fft.irfft(F[u][None, :] * Fc, nfft, axis=1)[:, : h + 1]
            G[: h + 1, u, :] += R.T
    return G / N


# ----------------------------------------------------------------------------------------------
# window rules on a normalised sequence (rho[0] = 1)
# ----------------------------------------------------------------------------------------------


def sokal_window(r, c: float = SOKAL_C) -> IntegratedTime:
    """tau = 1 + 2 sum_{k=1}^{M} r(k) with Sokal's window: the first M with M >= c tau(M).

    Parameters
    ----------
    r : lag terms r(0..K), r(0) unused (= 1): rho(k) for tau_x, rho(k)^2 for tau_var, or
        half the two-sided contribution of lags +-k for other sums.
    c : window constant (5: Sokal's choice; emcee's default).

    Returns
    -------
    IntegratedTime (tau, M, converged). Without a window inside the terms, tau(K), K, False.

    Examples
    --------
    >>> sokal_window([1.0, 0.5, 0.25, 0.125, 0.0625, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
    ...               0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    IntegratedTime(tau=2.875, window=15, converged=True)
    """
    r = np.asarray(r, dtype=float)
    if r.size < 2:
        return IntegratedTime(1.0, 0, False)
    cum = 1.0 + 2.0 * np.cumsum(r[1:])
    M = np.arange(1, r.size)
    ok = np.nonzero(M >= c * cum)[0]
    if ok.size:
        i = int(ok[0])
        return IntegratedTime(float(cum[i]), int(M[i]), True)
    return IntegratedTime(float(cum[-1]), int(M[-1]), False)


def initial_sequence(rho) -> IntegratedTime:
    """tau_x = 1 + 2 sum rho(k) by Geyer's initial monotone sequence estimator.

    The pair sums g_j = rho(2j) + rho(2j+1) are summed up to the first non-positive one and
    made monotone (running minimum): tau_x = 2 sum g_j - 1.

    Parameters
    ----------
    rho : autocorrelations rho(0) = 1, rho(1), ...

    Returns
    -------
    IntegratedTime (tau, last lag used, converged: a non-positive pair was found).

    Examples
    --------
    >>> initial_sequence([1.0, 0.5, 0.25, 0.125, -0.1, -0.2])
    IntegratedTime(tau=2.75, window=5, converged=True)
    """
    rho = np.asarray(rho, dtype=float)
    m = rho.size // 2
    if m < 1:
        return IntegratedTime(1.0, 0, False)
    g = rho[0 : 2 * m : 2] + rho[1 : 2 * m : 2]
    neg = np.nonzero(g <= 0)[0]
    conv = bool(neg.size)
    k = int(neg[0]) if conv else g.size
    if k == 0:
        return IntegratedTime(max(2.0 * g[0] - 1.0, 1.0 / rho.size), 1, True)
    g = np.minimum.accumulate(g[:k])
    tau = 2.0 * g.sum() - 1.0
    return IntegratedTime(float(max(tau, 1e-12)), 2 * k + 1, conv)


def bartlett_factor(window: int, n: int) -> float:
    """1 + 2 M / n: E[rho_hat(k)^2] ~ rho(k)^2 + tau/n (Bartlett), so a sum of M squared lags
    is inflated by this factor; divide it out."""
    return 1.0 + 2.0 * window / n


def variance_time(rho, n: int, c: float = SOKAL_C) -> IntegratedTime:
    """tau_var = 1 + 2 sum rho(k)^2 (Gaussian formula for the variance), Sokal's window on
    rho^2, divided by :func:`bartlett_factor` and kept >= 1.

    D(D~_x) = (mu4 - mu2^2) / n * tau_var; n / tau_var is the variance's n_eff.

    Parameters
    ----------
    rho : autocorrelations rho(0) = 1, rho(1), ...
    n : number of samples the autocorrelations come from.
    c : Sokal's window constant.

    Returns
    -------
    IntegratedTime (tau_var, window, converged)
    """
    rho = np.asarray(rho, dtype=float)
    w = sokal_window(rho * rho, c)
    return IntegratedTime(max(1.0, w.tau / bartlett_factor(w.window, n)), w.window, w.converged)


# ----------------------------------------------------------------------------------------------
# "need" rules for autocovariance(..., need=...)
# ----------------------------------------------------------------------------------------------


def sokal_need(rho, c: float = SOKAL_C) -> int:
    """0 when Sokal's window on rho^2 is found inside this lag range; else, as tau(M) never
    decreases, a lower bound on the lags: the window lies beyond c tau(last lag)."""
    rho = np.asarray(rho, dtype=float)
    if rho.size < 2:
        return rho.size + 1
    cum = 1.0 + 2.0 * np.cumsum(rho[1:] * rho[1:])
    if np.any(np.arange(1, rho.size) >= c * cum):
        return 0
    return max(rho.size, int(math.ceil(c * cum[-1])))


def geyer_need(rho) -> int:
    """0 when Geyer's initial sequence ends (first non-positive pair, at a pair k >= 1) inside
    this lag range; else the number of lags given (more are needed)."""
    rho = np.asarray(rho, dtype=float)
    m = rho.size // 2
    if m >= 1:
        g = rho[0 : 2 * m : 2] + rho[1 : 2 * m : 2]
        neg = np.nonzero(g <= 0)[0]
        if neg.size and int(neg[0]) > 0:
            return 0
    return rho.size


def combine_needs(*rules: Callable[[np.ndarray], int]) -> Callable[[np.ndarray], int]:
    """A rule decided when all ``rules`` are; else the largest of their lower bounds."""
    def need(rho) -> int:
        hints = [r(rho) for r in rules]
        return max(hints) if any(hints) else 0
    return need


# ----------------------------------------------------------------------------------------------
# from a series
# ----------------------------------------------------------------------------------------------


def integrated_time(x, *, segments=None, kind="mean", c: float = SOKAL_C,
                    max_lag=None) -> IntegratedTime:
    """Integrated autocorrelation time of a series.

    Parameters
    ----------
    x : 1-D array (its pooled mean is removed).
    segments : optional [start, stop) index ranges of continuous pieces.
    kind : "mean": tau_x = 1 + 2 sum rho(k) (Geyer's initial monotone sequence), the factor of
        Var(mean x) = gamma(0) tau_x / n; "variance": tau_var (:func:`variance_time`), the
        factor of D(D~_x) over its iid value (15).
    c : Sokal's window constant (kind="variance").
    max_lag : largest lag considered (default: all).

    Returns
    -------
    IntegratedTime

    Examples
    --------
    >>> import numpy as np
    >>> integrated_time(np.random.default_rng(1).standard_normal(10_000)).tau < 1.2
    True
    """
    x = np.asarray(x, dtype=float).ravel()
    segs = segment_ranges(x.size, segments)
    n = sum(b - a for a, b in segs)
    if kind == "mean":
        need = geyer_need
    elif kind == "variance":
        def need(rho):
            return sokal_need(rho, c)
    else:
        raise HeadcheckError(f"unknown kind {kind!r}; use mean or variance")
    longest = max(b - a for a, b in segs)
    g = autocovariance(x, longest - 1 if max_lag is None else max_lag, segments, need=need)
    if g[0] <= 0:
        return IntegratedTime(1.0, 0, True)
    rho = g / g[0]
    return initial_sequence(rho) if kind == "mean" else variance_time(rho, n, c)


def n_effective(x, *, segments=None, kind="mean", c: float = SOKAL_C, max_lag=None) -> float:
    """n / tau: the effective number of independent samples (see :func:`integrated_time`).

    Examples
    --------
    >>> import numpy as np
    >>> 8_000 < n_effective(np.random.default_rng(1).standard_normal(10_000)) < 12_000
    True
    """
    x = np.asarray(x, dtype=float).ravel()
    segs = segment_ranges(x.size, segments)
    n = sum(b - a for a, b in segs)
    return float(n / integrated_time(x, segments=segments, kind=kind, c=c, max_lag=max_lag).tau)
