"""THE heading-rate estimate and the stamp-mismatch compensation.

The reference's heading rate at a sample is the central difference of its unwrapped heading
over about :data:`RATE_SPAN_S` seconds, u[i+k] - u[i-k] over t[i+k] - t[i-k] with k the
half-width in samples (:func:`central_k`): the sample itself is left out, so its noise does
not enter, and at 1 s the reference's noise barely enters at all. A window is valid when it
lies inside the record, spans at most 2 k p + max_gap seconds and contains no gap step
(:mod:`headcheck.align.gaps`). Where it is not valid the pair is not compensated and its rate
(for the synchronisation share) is the 3-point gradient of the unwrapped heading.

Compensation of a pair with stamp mismatch dt = t_tested - t_ref: x - omega dt (wrapped),
where the window is valid. With white reference noise it adds 2 dt^2 / span^2 sigma_ref^2 of
variance (``noise``), typically < 0.1 % of sigma_ref^2.

align (numpy path and its fused kernel twin), stream, LiveAligner and the N-cornered hat use
these functions.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._fast import BLOCK, unwrap360, wrap180_owned

__all__ = ["RATE_SPAN_S", "central_k", "window_span_max", "central_rate", "central_rate_at", "gradient",
           "gradient_at", "is_uniform", "heading_rate", "unwrap",
           "mismatch_correction", "RateTerms", "compensate"]

#: Span (s) of the central difference that estimates the reference's heading rate for the
#: stamp-mismatch compensation: long enough that the reference's noise barely enters, short
#: against ship yaw (a 9 s yaw oscillation loses 2 % of its rate).
RATE_SPAN_S = 1.0


def unwrap(h):
    """``np.unwrap(h, period=360)`` (same bits; blocked numpy or a kernel on large arrays)."""
    return unwrap360(h)


def central_k(period: float, span_s: float = RATE_SPAN_S) -> int:
    """Half-width (samples) of the central difference: about span_s / 2 seconds, at least 1."""
    return max(1, int(round(0.5 * span_s / period))) if period > 0 else 1


def window_span_max(period: float, max_gap: float, span_s: float = RATE_SPAN_S) -> float:
    """Widest time span (s) of a valid central-difference window: 2 k p + max_gap."""
    return (2 * central_k(period, span_s) * period if period > 0 else 0.0) + max_gap


def central_rate(t, u, max_gap, span_s=RATE_SPAN_S, period=None):
    """Rate (deg/s) at each sample from u[i+k] - u[i-k] (sample i itself left out).

    Parameters
    ----------
    t, u : ndarray
        Stamps (s) and unwrapped heading (deg).
    max_gap : float
        Gap threshold (s): a window holding a longer step is not valid.
    span_s : float
        Nominal span of the difference (s).
    period : float, optional
        The sampling period that fixes k; default the median step of t (a streaming caller
        that holds only part of t passes the period of the whole record).

    Returns
    -------
    omega, ok, span : ndarray
        Rate (0 where not valid), validity mask, window span in s (1 where not valid).
    """
    n = t.size
    omega = np.zeros(n)
    ok = np.zeros(n, dtype=bool)
    span = np.ones(n)
    if n < 3:
        return omega, ok, span
    h = float(np.median(np.diff(t))) if period is None else float(period)
    k = central_k(h, span_s)
    if n <= 2 * k:
        return omega, ok, span
    # THE window rule (central_rate_at) on the inner samples k .. n-k-1; the k at each end
    # have no window
    big = np.flatnonzero(np.diff(t) > max_gap)  # the gap steps
    sl = slice(k, n - k)
    omega[sl], ok[sl], span[sl] = _central_rate_range(t, lambda i: u[i], k, n - 2 * k, k, 2 * k * h + max_gap, big)
    return omega, ok, span


def central_rate_at(t, u_at, idx, max_gap, period, big):
    """:func:`central_rate` at the indices ``idx`` only (same bits), for sorted ``idx``.

    Parameters
    ----------
    t : ndarray
        The whole record's stamps (s).
    u_at : callable or None
        ``u_at(i)`` -> the unwrapped heading at the indices i (increasing; an int array or a
        slice) (deg); None: only ``ok`` and ``span`` are wanted (omega is returned as zeros).
    idx : ndarray of int
        Samples at which the rate is wanted (0 <= idx < t.size).
    max_gap, period : float
        As in :func:`central_rate` (``period`` fixes k).
    big : ndarray of int
        The gap steps of t: indices s with t[s+1] - t[s] > max_gap (``gaps.gap_intervals``).

    Returns
    -------
    omega, ok, span : ndarray
        As :func:`central_rate` returns them, at idx.
    """
    n = t.size
    m = idx.size
    h = float(period)
    k = central_k(h)
    if n < 3 or n <= 2 * k:
        return np.zeros(m), np.zeros(m, dtype=bool), np.ones(m)
    if m and int(idx[0]) >= k and int(idx[-1]) < n - k:
        a, L = int(idx[0]), int(idx[-1]) - int(idx[0]) + 1
        if L == m:
            return _central_rate_range(t, u_at, a, m, k, 2 * k * h + max_gap, big)
        if L <= 2 * m:  # nearly a range: the range, then its elements at idx (same values)
            om, ok, sp = _central_rate_range(t, u_at, a, L, k, 2 * k * h + max_gap, big)
            sub = idx - a
            return om[sub], ok[sub], sp[sub]
    inner = (idx >= k) & (idx < n - k)
    i_lo = np.where(inner, idx - k, 0)
    i_hi = np.where(inner, idx + k, 2 * k)
    dtw = t[i_hi] - t[i_lo]
    good = inner & (dtw > 0) & (dtw <= 2 * k * h + max_gap)
    if big.size:  # no gap step s with idx - k <= s < idx + k
        good &= np.searchsorted(big, i_hi, side="left") == np.searchsorted(big, i_lo, side="left")
    return _masked_rates(good, dtw, u_at, lambda g: (i_lo[g], i_hi[g]))


def _central_rate_range(t, u_at, a, m, k, widest, big):
    """:func:`central_rate_at` on the inner range a..a+m-1 (slices instead of gathers)."""
    dtw = t[a + k:a + k + m] - t[a - k:a - k + m]
    good = (dtw > 0) & (dtw <= widest)
    if big.size:
        lo_, hi_ = np.searchsorted(big, [a - k, a + m - 1 + k])
        if hi_ > lo_:  # a gap step s with i - k <= s < i + k
            i = np.arange(a, a + m)
            good &= np.searchsorted(big, i + k, side="left") == np.searchsorted(big, i - k, side="left")
    if bool(good.all()):
        omega = np.zeros(m) if u_at is None else (u_at(slice(a + k, a + k + m)) - u_at(slice(a - k, a - k + m))) / dtw
        return omega, good, dtw
    return _masked_rates(good, dtw, u_at, lambda g: (g + (a - k), g + (a + k)))


def _masked_rates(good, dtw, u_at, ends):
    """(omega, good, span) from the windows' spans ``dtw``: omega = (u(hi) - u(lo)) / span where
    ``good`` (0 elsewhere, and 0 everywhere without ``u_at``), span 1 where not good; ``ends(g)``
    gives the (lo, hi) indices of the good windows g."""
    omega = np.zeros(good.size)
    span = np.ones(good.size)
    g = np.flatnonzero(good)
    if g.size:
        dg = dtw[g]
        if u_at is not None:
            lo, hi = ends(g)
            omega[g] = (u_at(hi) - u_at(lo)) / dg
        span[g] = dg
    return omega, good, span


def gradient_at(f_at, x, idx, uniform):
    """:func:`gradient` (``np.gradient(f, x)``) at the indices ``idx`` only (same bits).

    ``f_at(i)`` gives f at the indices i; ``uniform``: every step of x equals x[1] - x[0] (as
    :func:`gradient` decides on the whole x)."""
    n = x.size
    idx = np.asarray(idx, dtype=np.int64)
    out = np.empty(idx.size)
    if not idx.size:
        return out
    first, last = idx == 0, idx == n - 1
    mid = np.flatnonzero(~first & ~last)
    if mid.size:
        i = idx[mid]
        fl, fc, fr = f_at(i - 1), f_at(i), f_at(i + 1)
        if uniform:
            out[mid] = (fr - fl) / (2. * (x[1] - x[0]))
        else:
            dx1 = x[i] - x[i - 1]
            dx2 = x[i + 1] - x[i]
            ca = -(dx2) / (dx1 * (dx1 + dx2))
            cb = (dx2 - dx1) / (dx1 * dx2)
            cc = dx1 / (dx2 * (dx1 + dx2))
            out[mid] = ca * fl + cb * fc + cc * fr
    if first.any():
        f01 = f_at(np.array([0, 1]))
        out[first] = (f01[1] - f01[0]) / (x[1] - x[0])
    if last.any():
        f2 = f_at(np.array([n - 2, n - 1]))
        out[last] = (f2[1] - f2[0]) / (x[-1] - x[-2])
    return out


def is_uniform(x) -> bool:
    """True if every step of x equals x[1] - x[0] (the test :func:`gradient` makes)."""
    n = x.size
    if n < 2:
        return True
    d0 = x[1] - x[0]
    for a in range(0, n - 1, BLOCK):
        b = min(a + BLOCK + 1, n)
        if not bool((np.diff(x[a:b]) == d0).all()):
            return False
    return True


def heading_rate(t, h, u=None):
    """Heading rate (deg/s) at each sample: the gradient of the unwrapped heading (``u`` if
    given), the fallback where the central window is not valid."""
    if t.size < 2:
        return np.zeros(t.size)
    return gradient(unwrap360(h) if u is None else u, t)


def gradient(f, x):
    """``np.gradient(f, x)`` for 1-d float arrays (edge_order 1), same formulas and bits,
    evaluated in blocks so that its temporaries stay small."""
    f = np.asarray(f)
    x = np.asarray(x)
    n = f.size
    if f.ndim != 1 or x.ndim != 1 or x.size != n or n < 2 or f.dtype != np.float64 or x.dtype != np.float64:
        return np.gradient(f, x)
    d0 = x[1] - x[0]
    uniform = is_uniform(x)
    out = np.empty(n)
    if uniform:
        for a in range(1, n - 1, BLOCK):
            b = min(a + BLOCK, n - 1)
            out[a:b] = (f[a + 1:b + 1] - f[a - 1:b - 1]) / (2. * d0)
        out[0] = (f[1] - f[0]) / d0
        out[-1] = (f[-1] - f[-2]) / d0
        return out
    for a in range(1, n - 1, BLOCK):
        b = min(a + BLOCK, n - 1)
        dx1 = x[a:b] - x[a - 1:b - 1]
        dx2 = x[a + 1:b + 1] - x[a:b]
        ca = -(dx2) / (dx1 * (dx1 + dx2))
        cb = (dx2 - dx1) / (dx1 * dx2)
        cc = dx1 / (dx2 * (dx1 + dx2))
        out[a:b] = ca * f[a - 1:b - 1] + cb * f[a:b] + cc * f[a + 1:b + 1]
    out[0] = (f[1] - f[0]) / (x[1] - x[0])
    out[-1] = (f[-1] - f[-2]) / (x[-1] - x[-2])
    return out


def mismatch_correction(omega, ok, dt):
    """THE compensation term (deg) subtracted from a pair: omega dt where the window is valid, else 0."""
    if isinstance(ok, np.ndarray) and ok.ndim == 1 and ok.size and bool(ok.all()):
        return np.multiply(omega, dt)  # the same values as the where below
    return np.where(ok, omega * dt, 0.0)


@dataclass(frozen=True, repr=False)
class RateTerms:
    """Rates and compensation of a set of pairs (see :func:`compensate`).

    Attributes
    ----------
    x : ndarray
        The pairs' differences after compensation (as given where not compensated; deg).
    rate : ndarray
        Reference heading rate at each pair (deg/s): central where valid, else the gradient.
    residual_dt : ndarray
        Stamp mismatch left in each pair (s): 0 where compensated, dt otherwise.
    n_compensated, n_uncompensated : int
        Pairs with / without the compensation (both 0 when it is disabled).
    noise_sum : float
        Sum of 2 dt^2 / span^2 over the compensated pairs (units of sigma_ref^2).
    """

    x: np.ndarray
    rate: np.ndarray
    residual_dt: np.ndarray
    n_compensated: int
    n_uncompensated: int
    noise_sum: float

    def __repr__(self) -> str:
        return f"RateTerms(n={self.x.size}, compensated={self.n_compensated})"


def compensate(x, dt, t_ref, u_ref, ridx, *, max_gap, period, enabled=True, omega=None):
    """Reference rate at each pair and the stamp-mismatch compensation of x.

    Parameters
    ----------
    x : ndarray
        Pair differences tested - reference (deg).
    dt : ndarray
        Stamp mismatch of each pair, t_tested - t_ref (s, after any applied offset).
    t_ref, u_ref : ndarray
        Reference stamps and unwrapped heading (the whole record, or a slice holding every
        window around the pairs).
    ridx : ndarray of int
        Index of each pair's reference sample in t_ref.
    max_gap, period : float
        Gap threshold and the reference period that fixes k (:func:`central_rate`).
    enabled : bool
        Apply the compensation (else only the rates are computed).
    omega : (omega, ok, span), optional
        :func:`central_rate` of (t_ref, u_ref) when the caller has it already.

    Returns
    -------
    RateTerms
    """
    om_all, ok_all, sp_all = central_rate(t_ref, u_ref, max_gap, period=period) if omega is None else omega
    om, ok, sp = om_all[ridx], ok_all[ridx], sp_all[ridx]
    del om_all, ok_all, sp_all
    grad = heading_rate(t_ref, None, u_ref)[ridx] if t_ref.size > 1 else np.zeros(ridx.size)
    rate = np.where(ok, om, grad)
    n_comp = n_unc = 0
    noise = 0.0
    e = dt
    if enabled and dt.size:
        x = wrap180_owned(np.subtract(x, mismatch_correction(om, ok, dt)))
        n_comp = int(np.count_nonzero(ok))
        n_unc = int(ok.size - n_comp)
        if n_comp:
            noise = float(np.sum(2.0 * dt[ok] ** 2 / sp[ok] ** 2))
        e = np.where(ok, 0.0, dt)
    return RateTerms(x=x, rate=rate, residual_dt=e, n_compensated=n_comp, n_uncompensated=n_unc,
                     noise_sum=noise)
