"""Mergeable streaming summaries of the difference series x (private to :mod:`headcheck.stream`).

Each accumulator takes the finalised pairs in time order, piece by piece (a piece never spans
a gap: ``new_segment`` marks the first piece after one), holds memory that does not grow with
the length of the record, and gives at any time the statistic of everything fed so far:

* :class:`BlockMoments`: (n, mean, M2) of consecutive blocks of pairs, for batch-means n_eff
  and the batch-means D(D~_x); at most ``2 * max_blocks`` blocks (adjacent blocks are merged
  and the block length doubles when there are more).
* :class:`LagSums`: the autocovariance to a maximum lag within segments (the lag products of
  every pair of samples in one segment, by FFT per piece against the tail of the segment).
* :class:`AllanPyramid`: non-overlapping Allan variance at octave taus within segments (a
  pyramid of pairwise averages: O(log n) state).
* :class:`SineProjection`: least-squares projection on a + b cos(w t) + c sin(w t) at one
  period (the Schuler period), from the normal equations' sums.

The values are those of the whole-record computations where the statistic is the same
(moments, the autocovariance within segments up to max_lag), and estimators of the same
quantities otherwise (non-overlapping instead of overlapping Allan variance).
"""

from __future__ import annotations

import math

import numpy as np

from .stats.autocorr import fast_len


class BlockMoments:
    """(n, mean, M2) of consecutive blocks of ``block`` pairs (the last one partial)."""

    def __init__(self, block: int = 1024, max_blocks: int = 4096):
        self.block = int(block)
        self.max_blocks = int(max_blocks)
        self.n = np.zeros(0, dtype=np.int64)
        self.mean = np.zeros(0)
        self.m2 = np.zeros(0)
        self._pend = np.zeros(0)  # samples of the open block

    def add(self, x) -> None:
        x = np.asarray(x, dtype=float)
        if not x.size:
            return
        buf = np.concatenate([self._pend, x]) if self._pend.size else x
        B = self.block
        full = (buf.size // B) * B
        if full:
            y = buf[:full].reshape(-1, B)
            mu = y.mean(axis=1)
            d = y - mu[:, None]
            self.n = np.concatenate([self.n, np.full(mu.size, B, dtype=np.int64)])
            self.mean = np.concatenate([self.mean, mu])
            self.m2 = np.concatenate([self.m2, np.einsum("ij,ij->i", d, d)])
        self._pend = buf[full:].copy()
        while self.n.size > 2 * self.max_blocks:
            self._halve()

    def _halve(self) -> None:
        """Merge adjacent blocks (Pebay's pairwise update): the block length doubles; an odd
        last block is kept as it is."""
        k = (self.n.size // 2) * 2
        na, nb = self.n[:k:2], self.n[1:k:2]
        ma, mb = self.mean[:k:2], self.mean[1:k:2]
        n = na + nb
        delta = mb - ma
        mean = ma + delta * nb / n
        m2 = self.m2[:k:2] + self.m2[1:k:2] + delta * delta * na * nb / n
        self.n = np.concatenate([n, self.n[k:]])
        self.mean = np.concatenate([mean, self.mean[k:]])
        self.m2 = np.concatenate([m2, self.m2[k:]])
        self.block *= 2

    def summary(self):
        """(block, n per block, means, M2s) of the complete blocks."""
        return self.block, self.n.copy(), self.mean.copy(), self.m2.copy()

    def n_eff(self, var_x: float) -> float:
        """Batch means: var(x) / var(grand mean), var(grand mean) = var(block means) / n_blocks."""
        nb = self.n.size
        if nb < 2 or not (var_x > 0):
            return float("nan")
        vm = float(np.var(self.mean, ddof=1)) / nb  # var of the grand mean
        return float(var_x / vm) if vm > 0 else float("nan")

    def var_of_var(self) -> float:
        """Batch-means D(D~_x): var(block variances) / n_blocks."""
        nb = self.n.size
        if nb < 2:
            return float("nan")
        v = self.m2 / (self.n - 1)
        return float(np.var(v, ddof=1) / nb)


class LagSums:
    """Lag sums of x within segments, for the autocovariance at lags 0..max_lag.

    With y = x - c (c: a provisional centre, the first sample's value), per lag h:
    ``P[h] = sum y_t y_{t+h}``, ``A[h] = sum y_t``, ``B[h] = sum y_{t+h}`` and ``C[h]`` the
    number of such pairs, over pairs within one segment. Then with m = mean(y) and N the number
    of samples (segments of one sample left out, as there), gamma(h) = (P - m (A + B) + C m^2) / N, the biased within-segment estimator of
    :func:`headcheck.stats.autocorr.autocovariance`."""

    def __init__(self, max_lag: int):
        self.L = int(max_lag)
        self.P = np.zeros(self.L + 1)
        self.A = np.zeros(self.L + 1)
        self.B = np.zeros(self.L + 1)
        self.C = np.zeros(self.L + 1)
        self.c = None
        self.n = 0
        self.s = 0.0
        self.tail = np.zeros(0)
        self._single = None

    def add(self, x, new_segment: bool) -> None:
        x = np.asarray(x, dtype=float)
        if not x.size:
            return
        # a segment of one sample is ignored (as autocorr does): hold a segment's first sample
        # until the segment proves longer
        if new_segment:
            self._single = None
            if x.size == 1:
                self._single = float(x[0])
                return
        elif self._single is not None:
            x = np.concatenate([[self._single], x])
            self._single = None
            new_segment = True
        if self.c is None:
            self.c = float(x[0])
        y = x - self.c
        if new_segment:
            self.tail = np.zeros(0)
        T = self.tail.size
        z = np.concatenate([self.tail, y]) if T else y
        L = self.L
        n = y.size
        self.n += n
        self.s += float(y.sum())
        H = min(L, z.size - 1)
        h = np.arange(H + 1)
        # pairs (earlier z[j], later y[i]) with j = i + T - h >= 0: i >= max(0, h - T)
        i0 = np.maximum(h - T, 0)
        ok = i0 < n
        m = fast_len(z.size + n)
        # corr[h] = sum_i y_i z_{i + T - h}
        R = np.fft.irfft(np.fft.rfft(y, m) * np.conj(np.fft.rfft(z, m)), m)
        idx = (-(T - h)) % m
        P = np.where(ok, R[idx], 0.0)
        cy = np.concatenate([[0.0], np.cumsum(y)])
        cz = np.concatenate([[0.0], np.cumsum(z)])
        Bh = np.where(ok, cy[n] - cy[np.minimum(i0, n)], 0.0)
        j0 = i0 + T - h
        j1 = n + T - h
        Ah = np.where(ok, cz[np.clip(j1, 0, z.size)] - cz[np.clip(j0, 0, z.size)], 0.0)
        Ch = np.where(ok, n - i0, 0)
        self.P[:H + 1] += P
        self.A[:H + 1] += Ah
        self.B[:H + 1] += Bh
        self.C[:H + 1] += Ch
        self.tail = z[-L:].copy() if L else np.zeros(0)

    def autocovariance(self) -> np.ndarray:
        """gamma(0..max_lag) of everything fed (biased, within segments)."""
        if self.n == 0:
            return np.zeros(0)
        m = self.s / self.n
        g = (self.P - m * (self.A + self.B) + self.C * m * m) / self.n
        last = int(np.max(np.flatnonzero(self.C > 0))) if np.any(self.C > 0) else 0
        return g[:last + 1]


class AllanPyramid:
    """Non-overlapping Allan variance of x (frequency-type data) at taus 2^j samples, within
    segments: AVAR(tau_j) = <(ybar_{k+1} - ybar_k)^2> / 2 over consecutive averages of 2^j
    samples of one segment."""

    def __init__(self, max_levels: int = 40):
        self.J = int(max_levels)
        self.ssq = np.zeros(self.J)
        self.cnt = np.zeros(self.J, dtype=np.int64)
        self._reset()

    def _reset(self):
        self.last = [None] * self.J      # last complete average per level
        self.pend = [None] * self.J      # an unpaired average waiting for its partner

    def add(self, x, new_segment: bool) -> None:
        if new_segment:
            self._reset()
        a = np.asarray(x, dtype=float)
        for j in range(self.J):
            if not a.size:
                break
            prev = self.last[j]
            d = np.diff(a) if prev is None else np.diff(np.concatenate([[prev], a]))
            self.ssq[j] += float(d @ d)
            self.cnt[j] += d.size
            self.last[j] = float(a[-1])
            if self.pend[j] is not None:
                a = np.concatenate([[self.pend[j]], a])
                self.pend[j] = None
            k = (a.size // 2) * 2
            if a.size > k:
                self.pend[j] = float(a[-1])
            a = 0.5 * (a[:k:2] + a[1:k:2])

    def result(self, rate: float, min_count: int = 2):
        """(taus_s, adev, count) for the levels with at least ``min_count`` differences."""
        ok = self.cnt >= min_count
        j = np.flatnonzero(ok)
        taus = (2.0 ** j) / float(rate)
        adev = np.sqrt(self.ssq[ok] / (2.0 * self.cnt[ok]))
        return taus, adev, self.cnt[ok].copy()


class SineProjection:
    """Least squares x ~ a + b cos(w t) + c sin(w t) from streamed sums (t relative to the
    first time fed; x relative to its first value)."""

    def __init__(self, period_s: float):
        self.period_s = float(period_s)
        self.w = 2.0 * math.pi / self.period_s
        self.XtX = np.zeros((3, 3))
        self.Xty = np.zeros(3)
        self.yy = 0.0
        self.n = 0
        self.t0 = None
        self.t1 = None
        self.c = None

    def add(self, x, t) -> None:
        x = np.asarray(x, dtype=float)
        if not x.size:
            return
        if self.t0 is None:
            self.t0, self.c = float(t[0]), float(x[0])
        ph = self.w * (np.asarray(t, dtype=float) - self.t0)
        X = np.vstack([np.ones(x.size), np.cos(ph), np.sin(ph)])
        y = x - self.c
        self.XtX += X @ X.T
        self.Xty += X @ y
        self.yy += float(y @ y)
        self.n += x.size
        self.t1 = float(t[-1])

    def fit(self, tau: float = 1.0):
        """(amplitude, amplitude_sd, phase_rad, residual_var, p_value); the sd from the residual
        variance times the integrated time ``tau`` of x (1: white). p_value: of "no sinusoid",
        the Wald statistic W = (b, c) cov^-1 (b, c)^T ~ chi^2_2 under it, p = exp(-W / 2); NaN
        when the data span less than one period (a sinusoid cannot be told from a trend there,
        as in the in-memory detection)."""
        nan = float("nan")
        if self.n < 4:
            return nan, nan, nan, nan, nan
        try:
            inv = np.linalg.inv(self.XtX)
        except np.linalg.LinAlgError:
            return nan, nan, nan, nan, nan
        beta = inv @ self.Xty
        rss = max(self.yy - float(beta @ self.Xty), 0.0)
        s2 = rss / (self.n - 3)
        b, c = float(beta[1]), float(beta[2])
        amp = math.hypot(b, c)
        cov = inv[1:, 1:] * s2 * max(float(tau), 1.0)
        if amp > 0:
            g = np.array([b, c]) / amp
            sd = math.sqrt(max(float(g @ cov @ g), 0.0))
        else:
            sd = math.sqrt(max(float(np.trace(cov)) / 2.0, 0.0))
        p = nan
        if self.t1 - self.t0 >= self.period_s and s2 > 0:
            bc = np.array([b, c])
            p = math.exp(-0.5 * float(bc @ np.linalg.solve(cov, bc)))
        return amp, sd, math.atan2(c, b), s2, p
