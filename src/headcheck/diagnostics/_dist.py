"""The few distribution functions, the normality test and the Welch spectrum the checks use,
on scipy.special's compiled functions (headcheck._lazy.special) and numpy.fft only.

``scipy.stats`` and ``scipy.signal`` cost ~0.3-1 s to import (``scipy.fft`` ~0.2 s); the checks
need only these functions. Each is the computation scipy.stats / scipy.signal performs (same formulas, same
special functions), tests/test_diagnostics.py compares them with scipy.
"""

from __future__ import annotations

import math

import numpy as np

from .._lazy import special


def chi2_sf(x, df) -> float:
    """P(chi^2_df > x) (scipy.stats.chi2.sf)."""
    return float(special.chdtrc(df, x))


def chi2_isf(q, df) -> float:
    """x with P(chi^2_df > x) = q (scipy.stats.chi2.isf)."""
    return float(special.chdtri(df, q))


def f_sf(x, dfn, dfd) -> float:
    """P(F_{dfn, dfd} > x) (scipy.stats.f.sf)."""
    return float(special.fdtrc(dfn, dfd, x))


def norm_sf(z) -> float:
    """P(N(0, 1) > z) (scipy.stats.norm.sf)."""
    return float(special.ndtr(-z))


def norm_isf(q) -> float:
    """z with P(N(0, 1) > z) = q (scipy.stats.norm.isf)."""
    return float(-special.ndtri(q))


def normaltest_p(a) -> float:
    """p value of D'Agostino and Pearson's omnibus test (scipy.stats.normaltest), n >= 20.

    K^2 = Z_skew^2 + Z_kurt^2 with D'Agostino's (1970) transform of the sample skewness and
    Anscombe and Glynn's (1983) transform of the sample kurtosis; K^2 ~ chi^2_2.
    """
    a = np.asarray(a, dtype=float)
    n = float(a.size)
    d = a - a.mean()
    d2 = d * d
    m2 = float(d2.mean())
    m3 = float((d2 * d).mean())
    m4 = float((d2 * d2).mean())
    if not m2 > 0:
        return float("nan")
    # skewtest
    b1 = m3 / m2**1.5
    y = b1 * math.sqrt(((n + 1) * (n + 3)) / (6.0 * (n - 2)))
    beta2 = (3.0 * (n**2 + 27 * n - 70) * (n + 1) * (n + 3)
             / ((n - 2.0) * (n + 5) * (n + 7) * (n + 9)))
    W2 = -1 + math.sqrt(2 * (beta2 - 1))
    delta = 1 / math.sqrt(0.5 * math.log(W2))
    alpha = math.sqrt(2.0 / (W2 - 1))
    y = 1.0 if y == 0 else y
    zs = delta * math.log(y / alpha + math.sqrt((y / alpha) ** 2 + 1))
    # kurtosistest
    b2 = m4 / m2**2
    E = 3.0 * (n - 1) / (n + 1)
    varb2 = 24.0 * n * (n - 2) * (n - 3) / ((n + 1) * (n + 1.0) * (n + 3) * (n + 5))
    x = (b2 - E) / varb2**0.5
    sqrtbeta1 = (6.0 * (n * n - 5 * n + 2) / ((n + 7) * (n + 9))
                 * ((6.0 * (n + 3) * (n + 5)) / (n * (n - 2) * (n - 3))) ** 0.5)
    A = 6.0 + 8.0 / sqrtbeta1 * (2.0 / sqrtbeta1 + (1 + 4.0 / (sqrtbeta1**2)) ** 0.5)
    term1 = 1 - 2 / (9.0 * A)
    denom = 1 + x * (2 / (A - 4.0)) ** 0.5
    if denom == 0.0:
        return float("nan")
    term2 = math.copysign(((1 - 2.0 / A) / abs(denom)) ** (1 / 3), denom)
    zk = (term1 - term2) / (2 / (9.0 * A)) ** 0.5
    return float(math.exp(-(zs * zs + zk * zk) / 2.0))  # chi^2_2 survival function


def welch_density(x, fs: float, nperseg: int):
    """(f, P): scipy.signal.welch(x, fs, nperseg=nperseg, detrend="constant") -- periodic Hann
    window, 50 % overlap, each segment's mean removed, one-sided density, mean over segments."""
    from numpy.lib.stride_tricks import sliding_window_view

    x = np.asarray(x, dtype=float)
    step = nperseg - nperseg // 2
    win = 0.5 - 0.5 * np.cos(2.0 * np.pi * np.arange(nperseg) / nperseg)  # periodic Hann
    segs = sliding_window_view(x, nperseg)[::step]
    segs = segs - segs.mean(axis=1, keepdims=True)
    segs *= win
    F = np.fft.rfft(segs, axis=1)
    P = F.real**2 + F.imag**2
    P = P.mean(axis=0) / (fs * float(win @ win))
    if nperseg % 2:
        P[1:] *= 2.0
    else:
        P[1:-1] *= 2.0
    return np.fft.rfftfreq(nperseg, 1.0 / fs), P
