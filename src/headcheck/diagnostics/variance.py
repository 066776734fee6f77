"""Correlation-aware uncertainty of D~_x and of mean x for one run (beyond the paper).

The paper's D(D~_x) = 2 D~_x^2 / n (11) holds for independent samples. Here the iid value
(15), (mu4 - mu2^2) / n, is multiplied by tau_var = 1 + 2 sum rho(k)^2 (Gaussian-process
formula) with Sokal's window (stats.autocorr), or replaced by overlapping batch means of
(x - mean)^2 ("obm"); removed sinusoids add their explicit terms. The sd of mean x uses Geyer's
initial monotone sequence.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import HeadcheckError
from ..jsonout import clean as _clean
from ..stats.autocorr import (COARSE_FINE_BLOCKS, COARSE_TOL, LAZY_LAGS, combine_needs, geyer_need,
                              initial_sequence, sokal_need, variance_time)
from ._run import Run, asdict, periods_of

__all__ = ["VarianceUncertainty", "MeanUncertainty", "variance_uncertainty", "mean_uncertainty",
           "RESIDUAL_NEED"]

#: The residual's autocovariance serves the variance (Sokal on rho^2) and the mean (Geyer):
#: it is computed as far as both rules need.
RESIDUAL_NEED = combine_needs(sokal_need, geyer_need)
#: ... exactly up to this lag; when the rules need more (a correlation that does not die out:
#: on the 12 h bench pair without clock-offset compensation Sokal's window never closes within
#: the 518 400 lags), the longer lags come from block means, checked on the exact lags
#: (stats.autocorr ``coarse_tol``: their sum of rho^2 within COARSE_TOL = 5 % of its own sd,
#: else all lags exact). tau_var sums rho^2 over those lags and its sd is ~ tau_var
#: sqrt(2 (2M + 1) / n) (100 % at M = n/4), so the block means move it by a small fraction of its
#: own uncertainty (on the bench pair -0.42 %, i.e. 0.004 sd). Geyer's sequence (the mean) closes
#: within the exact lags there (109 lags); where it does not, it sums rho over the block-mean lags,
#: a linear sum they keep. One short transform instead of one of the full length (0.15 s on
#: 2 M samples). Tests compare with the exact path on seeded series (tau_var, window, the mean's
#: sd, the stationarity tests).
RESIDUAL_EXACT_LAGS = LAZY_LAGS[1]
RESIDUAL_COARSE = dict(coarse_beyond=RESIDUAL_EXACT_LAGS, coarse_blocks=COARSE_FINE_BLOCKS,
                       coarse_tol=COARSE_TOL)

#: Overlapping batch means: batches of OBM_WINDOWS x Sokal's window (at least sqrt(n)), so
#: that batch means of (x - mean)^2 are nearly independent; at most half the shortest segment.
OBM_WINDOWS = 4


@dataclass(frozen=True, repr=False)
class VarianceUncertainty:
    """Correlation-aware uncertainty of the sample variance D~_x (4) of one run.

    Attributes
    ----------
    n : number of samples.
    var : D~_x, formula (4), of x as given (periodic components included).
    var_dx_iid : the paper's D(D~_x) = 2 D~_x^2 / n, formula (11).
    var_dx_iid15 : (mu4 - mu2^2) / n, formula (15) (iid, any law).
    var_dx : correlation-aware D(D~_x) (includes the explicit periodic terms).
    n_eff : n / tau_var, the effective number of independent samples for the variance; put it
        in place of n in (7), (9), (11)-(12') of whichever error model is used.
    tau_var : 1 + 2 sum rho(k)^2 (residual after removing the periodic components).
    window : number of lags in the sum (Sokal window) or batch size ("obm").
    converged : the automatic window found a cut-off inside the data.
    method : "acf" or "obm".
    var_dx_periodic : the explicit variance terms of the removed sinusoids (fixed amplitude).
    var_dx_random_amplitude : var_dx plus sum P_j^2 (P_j = A_j^2/2): D(D~_x) if the
        amplitudes vary from run to run (Gaussian quadratures); equals var_dx without sinusoids.
    """

    n: int
    var: float
    var_dx_iid: float
    var_dx_iid15: float
    var_dx: float
    n_eff: float
    tau_var: float
    window: int
    converged: bool
    method: str
    var_dx_periodic: float = 0.0
    var_dx_random_amplitude: float = float("nan")
    periods_removed_s: tuple = ()

    @property
    def sd_dx(self) -> float:
        return math.sqrt(self.var_dx)

    @property
    def inflation(self) -> float:
        """var_dx / var_dx_iid (>= 1 for positively correlated samples)."""
        return self.var_dx / self.var_dx_iid if self.var_dx_iid > 0 else float("nan")

    def to_dict(self) -> dict:
        d = asdict(self)
        d.update(sd_dx=_clean(self.sd_dx), inflation=_clean(self.inflation))
        return d

    def __repr__(self) -> str:
        return (f"VarianceUncertainty(n={self.n}, var={self.var:.6g}, n_eff={self.n_eff:.4g}, "
                f"sd_dx={self.sd_dx:.4g} vs iid {math.sqrt(self.var_dx_iid):.4g}, {self.method})")


@dataclass(frozen=True, repr=False)
class MeanUncertainty:
    """sd of mean x for correlated samples (Geyer's initial monotone sequence).

    Attributes
    ----------
    n : number of samples.
    sd : sd of the mean, unit of x.
    n_eff : gamma(0) / sd^2, the effective number of independent samples for the mean.
    tau : tau_x = 1 + 2 sum rho(k) of the residual (1 for a constant residual).
    var_periodic : variance of the removed sinusoids' average over the run (random phase).
    """

    n: int
    sd: float
    n_eff: float
    tau: float
    var_periodic: float = 0.0

    def to_dict(self) -> dict:
        return asdict(self)

    def __repr__(self) -> str:
        return f"MeanUncertainty(sd={self.sd:.4g}, n_eff={self.n_eff:.4g} of n={self.n})"


def _acf_tau_var(g, n):
    """tau_var and window of a centred series from its pooled acf g (Sokal on rho^2)."""
    if g[0] <= 0:
        return 1.0, 0, True
    w = variance_time(g / g[0], n)
    return w.tau, w.window, w.converged


def _obm_var(y, segs, b) -> float:
    """Overlapping batch means estimate of Var(mean y) for the pooled series, batches of b.

    Three arrays of a segment's size at most (the cumulative sums, the batch means and, for
    several segments, the pooled copy for the mean); the operations and their order are those of
    the textbook form ``cs = [0, cumsum(s - ybar)]; bm = (cs[b:] - cs[:-b]) / b; sum(bm * bm)``,
    so the bits are too."""
    ss = 0.0
    nb_tot = 0
    ybar = np.mean(y[segs[0][0]:segs[0][1]] if len(segs) == 1 else np.concatenate([y[a:c] for a, c in segs]))
    for a, c in segs:
        s = y[a:c]
        L = s.size
        if L < b + 1:
            continue
        cs = np.empty(L + 1)
        cs[0] = 0.0
        np.subtract(s, ybar, out=cs[1:])
        np.cumsum(cs[1:], out=cs[1:])
        bm = np.subtract(cs[b:], cs[:-b])
        del cs
        bm /= b
        np.multiply(bm, bm, out=bm)
        ss += float(np.sum(bm))
        nb_tot += bm.size
        del bm
    if nb_tot == 0:
        return float("nan")
    n_all = sum(c - a for a, c in segs)
    # Var(batch mean) ~ sigma_lr^2 / b;  Var(mean y) = sigma_lr^2 / n.
    sigma_lr2 = b * ss / nb_tot * n_all / (n_all - b)
    return sigma_lr2 / n_all


def _periodic_variance_terms(run: Run, periods, g, coef, T):
    """(fixed-amplitude terms, extra terms if the amplitudes vary) of D(D~_x) for the removed
    sinusoids: cross term with the residual, random phase, Rayleigh amplitude."""
    nn, dt = run.nn, run.dt
    rho = g / g[0]
    Mx = min(initial_sequence(rho).window, rho.size - 1)
    lags = np.arange(1, Mx + 1)
    var_per = var_rand = 0.0
    for j, p in enumerate(periods):
        a, b = coef[1 + 2 * j], coef[2 + 2 * j]
        A2 = a * a + b * b
        w = 2.0 * np.pi / p
        # residual spectral density at w: gamma0 (1 + 2 sum rho(k) cos(w k dt)), Geyer cut
        s_w = g[0] * max(1.0 + 2.0 * float(np.sum(rho[1 : Mx + 1] * np.cos(w * lags * dt))),
                         1.0 / nn)
        cross = 2.0 * A2 * s_w / nn  # Var(2 mean(s r))
        wT = w * T
        phase = A2 * A2 * (1.0 - math.cos(2.0 * wT)) / (16.0 * wT * wT)  # random phase
        var_per += cross + phase
        # Rayleigh amplitude (Gaussian quadratures): P = A^2/2 ~ E(P) Exp(1), Var(P) = E(P)^2,
        # and P_hat^2 / 2 is its unbiased one-run estimate
        var_rand += (A2 / 2.0) ** 2 / 2.0
    return var_per, var_rand


def variance_uncertainty(x, *, segments=None, method="auto", t=None, periodic=None,
                         ) -> VarianceUncertainty:
    """Correlation-aware D(D~_x) of the sample variance of one run.

    Parameters
    ----------
    x : 1-D array of differences (or a prepared diagnostics Run).
    segments : optional list of [start, stop) index ranges of continuous pieces; correlations
        are computed within pieces only.
    method : "auto"/"acf" (Gaussian formula tau_var = 1 + 2 sum rho^2, Sokal window, with the
        data's fourth moment) or "obm" (overlapping batch means of (x - mean)^2, batch 4*window
        but at least sqrt(n)).
    t : time stamps, s (needed only with `periodic`).
    periodic : sinusoid periods (s) or PeriodicComponent objects to fit and remove before the
        correlation is estimated; their explicit variance terms are added.

    Returns
    -------
    VarianceUncertainty

    Examples
    --------
    >>> import numpy as np
    >>> from scipy.signal import lfilter
    >>> e = np.random.default_rng(1).standard_normal(100_000)
    >>> x = lfilter([1.0], [1.0, -0.9], e)
    >>> vu = variance_uncertainty(x)
    >>> 7 < vu.tau_var < 12          # true (1 + 0.81) / (1 - 0.81) = 9.5
    True
    """
    if method not in ("auto", "acf", "obm"):
        raise HeadcheckError(f"unknown method {method!r}; use auto, acf or obm")
    run = Run.of(x, segments, t)
    segs = run.segs
    mom = run.moments
    nn = mom.n
    var = mom.var
    var_iid = 2.0 * var * var / nn  # (11)
    var_iid15 = (mom.mu4 - mom.mu2**2) / nn  # (15)

    periods = periods_of(periodic)
    if periods and not run.has_t:
        raise HeadcheckError("variance_uncertainty: periodic components need time stamps t")
    mr, d = run.residual0(periods)
    # the residual's acf is shared with mean_uncertainty (Geyer), hence both rules
    g = run.acov(("res0", periods), d, RESIDUAL_NEED, **RESIDUAL_COARSE)
    tau, M, conv = _acf_tau_var(g, nn)
    kfac = (mr.mu4 - mr.mu2**2) / nn  # (15) of the residual
    var_r = kfac * tau
    var_per = var_rand = 0.0
    if periods:
        tt = run.t
        coef = run.fit(periods, trend=False)
        T = float(sum(tt[b - 1] - tt[a] for a, b in segs)) + run.dt * len(segs)
        var_per, var_rand = _periodic_variance_terms(run, periods, g, coef, T)
    meth = "acf"
    if method == "obm" or (method == "auto" and not conv):
        b = int(max(OBM_WINDOWS * max(M, 1), math.sqrt(nn)))
        b = min(b, max(2, min(bb - aa for aa, bb in segs) // 2))
        v_obm = _obm_var(d * d, segs, b)
        if method == "obm" or (math.isfinite(v_obm) and v_obm > var_r):
            var_r = v_obm
            tau = var_r / kfac if kfac > 0 else float("nan")
            M = b
            meth = "obm"
    var_dx = var_r + var_per
    return VarianceUncertainty(
        n=int(nn), var=float(var), var_dx_iid=float(var_iid), var_dx_iid15=float(var_iid15),
        var_dx=float(var_dx), n_eff=float(nn / tau), tau_var=float(tau), window=int(M),
        converged=bool(conv), method=meth, var_dx_periodic=float(var_per),
        var_dx_random_amplitude=float(var_dx + var_rand), periods_removed_s=tuple(periods))


def mean_uncertainty(x, *, segments=None, t=None, periodic=None) -> MeanUncertainty:
    """sd of mean x for correlated samples and the effective n for the mean.

    Var(mean) = gamma(0) tau_x / n with tau_x = 1 + 2 sum rho(k) by Geyer's initial monotone
    sequence estimator (correlations within segments only). With `periodic` (periods in s or
    PeriodicComponent) and `t`, the sinusoids are fitted and removed first and the variance of
    a random-phase sinusoid's average over the run, A^2 (1 - cos wT) / (wT)^2, is added.

    Parameters
    ----------
    x : 1-D array of differences (or a prepared diagnostics Run).
    segments : optional [start, stop) index ranges of continuous pieces.
    t : time stamps, s (needed only with `periodic`).
    periodic : sinusoid periods (s) or PeriodicComponent objects to remove first.

    Returns
    -------
    MeanUncertainty (sd, n_eff, tau, ...)

    Examples
    --------
    >>> import numpy as np
    >>> mu = mean_uncertainty(np.random.default_rng(0).standard_normal(10_000))
    >>> 0.008 < mu.sd < 0.012
    True
    """
    run = Run.of(x, segments, t)
    nn = run.nn
    periods = periods_of(periodic)
    extra = 0.0
    if periods:
        if not run.has_t:
            raise HeadcheckError("mean_uncertainty: periodic components need time stamps t")
        coef = run.fit(periods, trend=False)
        T = float(np.ptp(run.ts))
        for j, p in enumerate(periods):
            A2 = coef[1 + 2 * j] ** 2 + coef[2 + 2 * j] ** 2
            wT = 2.0 * np.pi / p * T
            extra += A2 * (1.0 - math.cos(wT)) / (wT * wT)
    _, d = run.residual0(periods)
    g = run.acov(("res0", periods), d, RESIDUAL_NEED, **RESIDUAL_COARSE)
    if g[0] <= 0:
        return MeanUncertainty(int(nn), 0.0, float(nn), 1.0, float(extra))
    tau_x = initial_sequence(g / g[0]).tau
    v = g[0] * tau_x / nn + extra
    return MeanUncertainty(int(nn), float(math.sqrt(v)), float(g[0] / v) if v > 0 else float(nn),
                           float(tau_x), float(extra))
