"""Sequential decision on the tested channel's variance, with error control under repeated looks.

Looking at a fixed-n test every few seconds and stopping at the first "pass" or "fail" inflates
both of its risks. This module gives a test that may be looked at after every update: Wald's
sequential probability ratio test (SPRT) for the variance D_x = sigma^2 + sigma_ref^2 of the
difference x (3), beyond the paper. ``docs/watch.md`` gives the derivation and the guarantees.

The law of a look
-----------------
At a look the data are summarised by n, D~_x (4) and the effective degrees of freedom nu of D~_x:
``nu D~_x / D_x ~ chi2(nu)`` (scaled chi-square, Satterthwaite), with

    nu = (n_eff - 1) * 2 / (2 + g)

n_eff the variance's effective sample size (n / tau_var, tau_var = 1 + 2 sum rho_k^2, see
:func:`headcheck.stats.autocorr.variance_time`) and g the excess kurtosis of x (0 under model (2);
the factor is 2 mu2^2 / (mu4 - mu2^2) of (15)). For iid normal x, nu = n - 1 and the law is exact.

Hypotheses and the reference's calibration
------------------------------------------
H0 (accept, "pass"): sigma = sigma_accept < sigma_max, risk alpha of failing it (supplier's risk);
H1 (reject, "fail"): sigma = sigma_reject > sigma_max, risk beta of passing it (consumer's risk).
sigma_ref^2 is known only to sd s_r = sqrt(D(sigma_ref^2)). A test on D_x that keeps its risks for
every sigma_ref^2 within ``sigma_ref^2 +- z s_r`` (z = K(ref_coverage), 3 at 0.997) must use the
worst case of each hypothesis::

    D0 = sigma_accept^2 + sigma_ref^2 + z s_r        (largest D_x of a good unit)     (3)
    D1 = sigma_reject^2 + sigma_ref^2 - z s_r        (smallest D_x of a bad unit)     (3)

The calibration thus narrows the zone in D_x by 2 z s_r; equivalently, at fixed D0, D1 the zone of
sigma in which the risks are not guaranteed widens to [sqrt(sigma_accept^2 - z s_r),
sqrt(sigma_reject^2 + z s_r)]. When D1 <= D0 no test length can decide: the reference is too
poorly known for this zone (widen it or calibrate the reference better).

The test
--------
The log likelihood ratio of H1 against H0 from the scaled chi-square law of D~_x is

    llr = nu/2 [ log(D0/D1) + D~_x (1/D0 - 1/D1) ]

fail when llr >= log A, pass when llr <= log B, A = (1 - beta)/alpha, B = beta/(1 - alpha)
(Wald 1947, section 3.2). For iid normal x this is the SPRT on the Helmert residuals, so Wald's
inequalities hold at any stopping rule that stops only at crossings, in particular at looks every
update: alpha' <= alpha/(1 - beta), beta' <= beta/(1 - alpha), alpha' + beta' <= alpha + beta
(conservative: the overshoot at discrete looks lowers the achieved risks further). For correlated x
they hold approximately, through nu (the Monte Carlo in tests/test_sequential.py measures them).

Predicted time to a decision
----------------------------
The llr grows by g1 = (log(D0/D1) + D (1/D0 - 1/D1))/2 per degree of freedom, with variance
s1 = (1/D0 - 1/D1)^2 D^2 / 2. From the current llr l (b < l < a, a = log A, b = log B) the expected
remaining dof is that of a Brownian motion with drift g1 and variance s1 (Wald's ASN approximation
with no overshoot, Wald 1947 eq. 4:8 from the start):

    P_a = (1 - exp(-theta (l - b))) / (1 - exp(-theta (a - b))),  theta = 2 g1 / s1
    E[T] = (P_a (a - l) + (1 - P_a) (b - l)) / g1      (-> (a - l)(l - b) / s1 as g1 -> 0)

evaluated at D = D~_x; samples and seconds from the current n / nu and the rate at which nu grows.

Examples
--------
>>> from headcheck.reference import Reference
>>> d = design(1.5, Reference(1.0), alpha=0.05, beta=0.05)
>>> round(d.log_a, 4), round(d.log_b, 4)
(2.9444, -2.9444)
>>> s = d.look(n=400, var=2.5, n_eff=400)
>>> s.decision
'pass'
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .jsonout import clean as _clean
from .reference import Reference
from .stats.intervals import Interval, dof_of_variance, k_factor

__all__ = ["SequentialDesign", "SequentialState", "SequentialDecision", "design", "llr", "effective_dof",
           "remaining_dof", "wald_theta", "EffectiveN", "effective_n_from_gamma", "TAU_Z", "TAU_GATE",
           "DECISIONS"]

#: Standard deviations of tau_var's own estimate by which it is raised (effective_n).
TAU_Z = 1.0
#: No decision before n >= TAU_GATE tau_var.
TAU_GATE = 50.0
#: The three answers of a look.
DECISIONS = ("continue", "pass", "fail")


def effective_dof(n_eff: float, excess_kurtosis: float = 0.0) -> float:
    """nu = (n_eff - 1) 2 / (2 + g): dof of the scaled chi-square law of D~_x.

    From (15): D(D~_x) = (mu4 - mu2^2) tau_var / n = (2 + g) D_x^2 / n_eff, and nu = 2 D_x^2 / D(D~_x)
    (Satterthwaite); the ``- 1`` makes it the exact n - 1 for iid normal samples.

    Examples
    --------
    >>> effective_dof(101), effective_dof(101, -1.2)
    (100.0, 250.0)
    """
    g = 0.0 if excess_kurtosis is None or not math.isfinite(excess_kurtosis) else float(excess_kurtosis)
    g = max(g, -1.9)  # mu4 >= mu2^2 (g >= -2); keep the factor finite
    m = float(n_eff) - 1.0
    if not m > 0:
        return 0.0
    return dof_of_variance(1.0, (2.0 + g) / m)  # 2 D^2 / D(D~_x), D(D~_x) from (15)


def llr(var, nu, d_accept: float, d_reject: float):
    """Log likelihood ratio of D_x = d_reject against D_x = d_accept, given nu D~_x / D_x ~ chi2(nu).

    llr = nu/2 [log(D0/D1) + D~_x (1/D0 - 1/D1)] (vectorised over var and nu).

    Examples
    --------
    >>> from scipy import stats
    >>> v, nu = 3.1, 50
    >>> ref = stats.chi2.logpdf(nu * v / 4.0, nu) - math.log(4.0) - stats.chi2.logpdf(nu * v / 2.0, nu) + math.log(2.0)
    >>> bool(abs(float(llr(v, nu, 2.0, 4.0)) - ref) < 1e-10)
    True
    """
    var = np.asarray(var, dtype=float)
    nu = np.asarray(nu, dtype=float)
    return 0.5 * nu * (math.log(d_accept / d_reject) + var * (1.0 / d_accept - 1.0 / d_reject))


def wald_theta(ratio: float, cd: float) -> float:
    """The nonzero root theta of E[exp(theta Z)] = 1 for the llr increment per dof.

    Z = (log r + c D W)/2, W ~ chi2(1), r = D0/D1, cD = (1/D0 - 1/D1) D_x: theta solves
    theta log r = log(1 - theta cD) (Wald 1947, eq. A:83 for this family); theta = 1 at D_x = D0,
    -1 at D_x = D1, 0 where the drift log r + cD vanishes (then NaN is returned).

    Examples
    --------
    >>> r = 2.0 / 4.0
    >>> round(wald_theta(r, 1.0 - r), 9), round(wald_theta(r, 1.0 / r - 1.0), 9)
    (1.0, -1.0)
    """
    lr = math.log(ratio)
    g2 = lr + cd
    if not (cd > 0 and lr < 0) or abs(g2) < 1e-12 * max(1.0, cd):
        return math.nan

    def f(th):
        u = th * cd
        return math.inf if u >= 1.0 else th * lr - math.log1p(-u)

    if g2 < 0:  # root in (0, 1/cD)
        lo, hi = 0.0, 1.0 / cd
        for _ in range(200):
            mid = 0.5 * (lo + hi)
            if f(mid) < 0:
                lo = mid
            else:
                hi = mid
        return 0.5 * (lo + hi)
    hi, lo = 0.0, -1.0  # root in (-inf, 0)
    while f(lo) < 0:
        lo *= 2.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if f(mid) < 0:
            hi = mid
        else:
            lo = mid
    return 0.5 * (lo + hi)


def remaining_dof(l: float, a: float, b: float, drift: float, var_per_dof: float,
                  theta: float | None = None) -> float:
    """Expected dof until the llr, now at l, leaves (b, a): Wald's ASN approximation (no overshoot).

    ``P_a = (e^{theta l} - e^{theta b}) / (e^{theta a} - e^{theta b})`` is the probability of ending
    at a (Wald's OC with the root theta of :func:`wald_theta`; the Brownian motion's -2 drift / var
    when not given), and ``E[T] = (P_a (a - l) + (1 - P_a)(b - l)) / drift``; at zero drift
    ``(a - l)(l - b) / var_per_dof``. 0 outside (b, a).

    Examples
    --------
    >>> round(remaining_dof(0.0, 2.0, -2.0, 0.0, 1.0), 6)   # (a - l)(l - b) / s
    4.0
    >>> round(remaining_dof(0.0, 2.0, -2.0, 1e-9, 1.0), 6)
    4.0
    """
    if not (b < l < a):
        return 0.0
    if not (var_per_dof > 0 and math.isfinite(var_per_dof) and math.isfinite(drift)):
        return math.nan
    if theta is None or not math.isfinite(theta):
        theta = -2.0 * drift / var_per_dof
    w = a - b
    if abs(theta) * w < 1e-6 or drift == 0.0:
        return (a - l) * (l - b) / var_per_dof
    if theta < 0:
        pa = math.expm1(theta * (l - b)) / math.expm1(theta * w)
    else:
        pa = (math.exp(theta * (l - a)) - math.exp(-theta * w)) / -math.expm1(-theta * w)
    pa = min(max(pa, 0.0), 1.0)
    return max((pa * (a - l) + (1.0 - pa) * (b - l)) / drift, 0.0)


@dataclass(frozen=True, repr=False)
class SequentialState:
    """One look of the sequential test. Angles in the units of the inputs; ``*_s`` in seconds.

    Attributes
    ----------
    n : samples so far; n_eff : the variance's effective sample size; nu : dof of D~_x.
    var : D~_x (4); sigma : sigma~ (10), NaN when D~_x <= sigma_ref^2; sigma_sd : sqrt of (12)
    with D(D~_x) = 2 D~_x^2 / nu; sigma_interval : sigma~ +- K(P) sigma_sd (clipped at 0).
    llr, log_a, log_b : the log likelihood ratio and Wald's boundaries (fail at >= log_a, pass at
    <= log_b). decision : "continue", "pass" or "fail". alpha, beta : the targets.
    expected_remaining_dof, expected_remaining_n, expected_remaining_s : Wald's ASN approximation
    from this look (0 once decided; NaN when unknown, e.g. no rate for the seconds).
    t : time of the look (seconds, caller's clock), or None.
    """

    n: int
    n_eff: float
    nu: float
    var: float
    sigma: float
    sigma_sd: float
    sigma_interval: Interval
    llr: float
    log_a: float
    log_b: float
    decision: str
    alpha: float
    beta: float
    expected_remaining_dof: float
    expected_remaining_n: float
    expected_remaining_s: float
    t: float | None = None

    @property
    def decided(self) -> bool:
        return self.decision != "continue"

    def to_dict(self) -> dict:
        d = {f: _clean(getattr(self, f)) for f in self.__dataclass_fields__}
        d["sigma_interval"] = self.sigma_interval.to_dict()
        d["decision"] = self.decision
        return d

    def __repr__(self) -> str:
        return (f"SequentialState(n={self.n}, n_eff={self.n_eff:.4g}, sigma={self.sigma:.4g}, "
                f"llr={self.llr:.3g} in ({self.log_b:.3g}, {self.log_a:.3g}), {self.decision})")


#: The brief's second name for a look's result.
SequentialDecision = SequentialState


@dataclass(frozen=True, repr=False)
class SequentialDesign:
    """Wald's SPRT for D_x (module docstring). Build it with :func:`design`.

    Attributes
    ----------
    sigma_max, sigma_accept, sigma_reject : the norm and the two hypotheses on sigma.
    sigma_ref, var_sigma_ref2 : the reference's sd and D(sigma_ref^2).
    alpha, beta : target supplier's and consumer's risks.
    ref_z : calibration band half-width in sd of sigma_ref^2 (K(ref_coverage)).
    d_accept, d_reject : D0, D1 of the test on D_x (widened for the calibration).
    log_a, log_b : log((1 - beta)/alpha), log(beta/(1 - alpha)).
    min_n_eff : no decision before n_eff reaches this (the n_eff estimate itself needs data).
    P : probability of the printed sigma interval.
    """

    sigma_max: float
    sigma_accept: float
    sigma_reject: float
    sigma_ref: float
    var_sigma_ref2: float
    alpha: float
    beta: float
    ref_z: float
    d_accept: float
    d_reject: float
    log_a: float
    log_b: float
    min_n_eff: float = 10.0
    P: float = 0.997

    @property
    def reference(self) -> Reference:
        return Reference(self.sigma_ref, self.var_sigma_ref2)

    def drift(self, d_true: float) -> tuple[float, float]:
        """(drift, variance) of the llr per degree of freedom when D_x = d_true."""
        c = 1.0 / self.d_accept - 1.0 / self.d_reject
        return (0.5 * (math.log(self.d_accept / self.d_reject) + d_true * c),
                0.5 * c * c * d_true * d_true)

    def asn(self, sigma: float | None = None, *, d_true: float | None = None) -> float:
        """Wald's ASN (expected dof to a decision from the start) when the tested sd is `sigma`
        (the reference at its stated sigma_ref) or D_x = d_true."""
        if d_true is None:
            d_true = float(sigma) ** 2 + self.sigma_ref**2
        g, s = self.drift(d_true)
        return remaining_dof(0.0, self.log_a, self.log_b, g, s, self.theta(d_true))

    def theta(self, d_true: float) -> float:
        """Wald's root theta at D_x = d_true (:func:`wald_theta`)."""
        return wald_theta(self.d_accept / self.d_reject, (1.0 / self.d_accept - 1.0 / self.d_reject) * d_true)

    def fixed_n(self, model="2"):
        """The paper's fixed-n plan at these risks: :func:`headcheck.risk.n_for_risks` with
        k = sigma_accept / sigma_ref, mu = sigma_max / sigma_accept, mu_beta = sigma_max /
        sigma_reject, M = 1 (criterion (5'), (5'') with one threshold), iid samples."""
        from .risk import n_for_risks

        return n_for_risks(self.alpha, self.beta, self.sigma_accept / self.sigma_ref,
                           self.sigma_max / self.sigma_accept, mu_beta=self.sigma_max / self.sigma_reject,
                           M=1.0, model=model)

    def decisions(self, var, n_eff, excess_kurtosis=0.0):
        """Vectorised decision codes of looks: 0 continue, 1 pass, 2 fail (index into DECISIONS).

        The rule of :meth:`look`: fail at llr >= log_a, pass at llr <= log_b, both only once
        n_eff >= min_n_eff; NaN inputs continue.
        """
        var = np.asarray(var, dtype=float)
        n_eff = np.asarray(n_eff, dtype=float)
        g = 0.0 if excess_kurtosis is None else excess_kurtosis
        g = np.maximum(np.nan_to_num(np.asarray(g, dtype=float), nan=0.0), -1.9)
        with np.errstate(invalid="ignore"):
            nu = np.where(n_eff > 1.0, (n_eff - 1.0) * 2.0 / (2.0 + g), 0.0)  # effective_dof
            l = llr(var, nu, self.d_accept, self.d_reject)
            ready = (n_eff >= self.min_n_eff) & (nu > 0) & np.isfinite(l)
            out = np.zeros(np.broadcast(var, n_eff).shape, dtype=np.int8)
            out[ready & (l <= self.log_b)] = 1
            out[ready & (l >= self.log_a)] = 2
        return out

    def look(self, n: int, var: float, n_eff: float, *, excess_kurtosis: float = 0.0,
             nu_rate_per_s: float | None = None, t: float | None = None, ready: bool = True) -> SequentialState:
        """The test at one look.

        Parameters
        ----------
        n : samples so far.
        var : D~_x (4) of all samples so far.
        n_eff : the variance's effective sample size (n for iid samples).
        excess_kurtosis : g of x (0 under model (2)); see :func:`effective_dof`.
        nu_rate_per_s : rate at which nu grows (dof per second), for ``expected_remaining_s``.
        t : time of the look, kept in the result.
        ready : False withholds a decision (e.g. the n_eff estimate is not yet trustworthy,
            :attr:`EffectiveN.ready`); the llr and the prediction are still computed.

        Returns
        -------
        SequentialState
        """
        nu = effective_dof(n_eff, excess_kurtosis) if n_eff is not None and math.isfinite(n_eff) else math.nan
        sr2 = self.sigma_ref**2
        ok = n >= 2 and math.isfinite(var) and var >= 0 and nu > 0
        if ok:
            l = float(llr(var, nu, self.d_accept, self.d_reject))
        else:
            l = math.nan
        decision = DECISIONS[int(self.decisions(var, n_eff, excess_kurtosis))] if ok and ready else "continue"
        # sigma~ (10) and sd from (12) with D(D~_x) = 2 var^2 / nu
        K = k_factor(self.P)
        if ok and var > sr2:
            sigma = math.sqrt(var - sr2)  # (10)
            sd = math.sqrt((2.0 * var * var / nu + self.var_sigma_ref2) / (4.0 * (var - sr2)))  # (12)
            iv = Interval(max(sigma - K * sd, 0.0), sigma + K * sd)
        else:
            sigma = sd = math.nan
            iv = Interval(math.nan, math.nan)
        if decision != "continue":
            rem = 0.0
        elif ok and ready is False and not (self.log_b < l < self.log_a):
            rem = 0.0  # crossed already: decided as soon as n_eff is trusted
        elif ok:
            g, s = self.drift(max(var, 1e-300))
            lc = min(max(l, self.log_b + 1e-12), self.log_a - 1e-12)
            dv = max(var, 1e-300)
            rem = remaining_dof(lc, self.log_a, self.log_b, g, s, self.theta(dv))
            rem = max(rem, self.min_n_eff - 1.0 - nu)  # withheld until min_n_eff
        else:
            rem = math.nan
        rem_n = rem * n / nu if ok and math.isfinite(rem) else math.nan
        rem_s = (rem / nu_rate_per_s if nu_rate_per_s and nu_rate_per_s > 0 and math.isfinite(rem)
                 else (0.0 if rem == 0.0 else math.nan))
        return SequentialState(n=int(n), n_eff=float(n_eff) if n_eff is not None else math.nan,
                               nu=float(nu), var=float(var), sigma=sigma, sigma_sd=sd, sigma_interval=iv,
                               llr=l, log_a=self.log_a, log_b=self.log_b, decision=decision,
                               alpha=self.alpha, beta=self.beta, expected_remaining_dof=float(rem),
                               expected_remaining_n=float(rem_n), expected_remaining_s=float(rem_s),
                               t=None if t is None else float(t))

    def to_dict(self) -> dict:
        return {f: _clean(getattr(self, f)) for f in self.__dataclass_fields__}

    def __repr__(self) -> str:
        return (f"SequentialDesign(sigma_max={self.sigma_max:.4g}, accept={self.sigma_accept:.4g}, "
                f"reject={self.sigma_reject:.4g}, alpha={self.alpha:g}, beta={self.beta:g})")


def _probability(name, p) -> float:
    try:
        p = float(p)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number in (0, 1), got {p!r}") from None
    if not 0.0 < p < 1.0:
        raise ValueError(f"{name} must be in (0, 1), got {p!r}")
    return p


def design(sigma_max: float, reference: Reference, *, alpha: float = 0.05, beta: float = 0.05,
           sigma_accept: float | None = None, sigma_reject: float | None = None, zone: float = 1.2,
           ref_coverage: float = 0.997, min_n_eff: float = 10.0, P: float = 0.997) -> SequentialDesign:
    """The SPRT for D_x at the norm `sigma_max` with target risks alpha, beta.

    Parameters
    ----------
    sigma_max : the norm on the tested channel's sd.
    reference : the reference (sigma_ref and D(sigma_ref^2)).
    alpha : supplier's risk at sigma_accept (fail a good unit).
    beta : consumer's risk at sigma_reject (pass a bad unit).
    sigma_accept, sigma_reject : the hypotheses; default sigma_max / zone and sigma_max * zone.
    zone : ratio of the default indifference zone (> 1).
    ref_coverage : probability of the calibration band of sigma_ref^2 (z = K(ref_coverage)); the
        risks are guaranteed for any sigma_ref^2 within the band.
    min_n_eff : no decision before n_eff reaches this.
    P : probability of the printed sigma interval.

    Raises
    ------
    ValueError
        Bad parameters, or D1 <= D0: the reference's calibration uncertainty covers the zone.
    """
    alpha = _probability("alpha", alpha)
    beta = _probability("beta", beta)
    if alpha + beta >= 1.0:
        raise ValueError(f"alpha + beta must be < 1, got {alpha + beta:g}")
    if not (sigma_max > 0 and math.isfinite(sigma_max)):
        raise ValueError(f"sigma_max must be a positive number, got {sigma_max!r}")
    if not (zone > 1 and math.isfinite(zone)):
        raise ValueError(f"zone must be > 1, got {zone!r}")
    sa = sigma_max / zone if sigma_accept is None else float(sigma_accept)
    sr = sigma_max * zone if sigma_reject is None else float(sigma_reject)
    if not (0 < sa < sr and math.isfinite(sr)):
        raise ValueError(f"need 0 < sigma_accept < sigma_reject, got {sa!r}, {sr!r}")
    if not (sa <= sigma_max <= sr):
        raise ValueError(f"need sigma_accept <= sigma_max <= sigma_reject, got {sa:g}, {sigma_max:g}, {sr:g}")
    z = k_factor(_probability("ref_coverage", ref_coverage))
    s_r = math.sqrt(reference.var_sigma_ref2)
    sr2 = reference.sigma_ref2
    d0 = sa * sa + sr2 + z * s_r  # (3), worst good unit
    d1 = sr * sr + sr2 - z * s_r  # (3), worst bad unit
    if not d1 > d0:
        raise ValueError(
            f"the reference's calibration (sd of sigma_ref^2 = {s_r:.3g}, band +-{z:.3g} sd) covers the "
            f"zone [{sa:.4g}, {sr:.4g}] of sigma: no test length decides; widen the zone or use a "
            "better-calibrated reference")
    return SequentialDesign(sigma_max=float(sigma_max), sigma_accept=float(sa), sigma_reject=float(sr),
                            sigma_ref=reference.sigma_ref, var_sigma_ref2=reference.var_sigma_ref2,
                            alpha=alpha, beta=beta, ref_z=float(z), d_accept=d0, d_reject=d1,
                            log_a=math.log((1.0 - beta) / alpha), log_b=math.log(beta / (1.0 - alpha)),
                            min_n_eff=float(min_n_eff), P=float(P))


# ----------------------------------------------------------------------------------------------
# n_eff of a stream, from its autocovariance (stream.LiveAligner keeps it: diagnostics.autocovariance)


def effective_n_from_gamma(g, n: int, *, z: float = TAU_Z, gate: float = TAU_GATE,
                           c: float | None = None) -> "EffectiveN":
    """The variance's n_eff for the sequential test from gamma(0..K) of n samples, conservative
    in its own uncertainty.

    * gamma(k) is corrected for the removal of the mean, gamma(k) + gamma(0) tau_x / n
      (E[gamma_hat(k)] ~ gamma(k) - Var(mean x)); tau_x by Geyer's initial sequence;
    * tau_var = :func:`headcheck.stats.autocorr.variance_time` of the corrected rho;
    * n_eff = n / (tau_var (1 + z sqrt(2 (2 M + 1) / n))): tau_var raised by z of its relative sd
      (Sokal 1997, var(tau_hat) ~ 2 (2 M + 1) tau^2 / n, M the window), so that a noisy tau does
      not make the test over-confident;
    * ``ready`` once the window converged and n >= gate tau_var (Sokal; emcee's N > 50 tau);
    * ``var_factor`` = (n - 1) / (n - tau_x): E[D~_x] = D_x (n - tau_x) / (n - 1), so
      D~_x var_factor is unbiased for D_x under correlation.

    Parameters
    ----------
    g : the biased autocovariance (divisor n) of the series, lags 0..K
        (:func:`headcheck.stats.autocorr.autocovariance`, or the aligner's streaming one).
    n : samples behind it.
    z, gate : see above (TAU_Z, TAU_GATE).
    c : Sokal's window constant (default that of :mod:`headcheck.stats.autocorr`).

    Examples
    --------
    >>> import numpy as np
    >>> from headcheck.stats.autocorr import autocovariance
    >>> x = np.random.default_rng(0).standard_normal(20_000)
    >>> e = effective_n_from_gamma(autocovariance(x, 200), x.size)
    >>> e.ready, 15_000 < e.n_eff < e.n_eff_point < 25_000
    (True, True)
    """
    from .stats import autocorr

    g = np.asarray(g, dtype=float)
    if g.size < 2 or not g[0] > 0:
        it = autocorr.IntegratedTime(1.0, 0, True)
        return EffectiveN(float(n), float(n), 1.0, 1.0, it, n >= 2)
    tx = autocorr.initial_sequence(g / g[0]).tau
    gc = g + g[0] * tx / n  # undo the mean-removal bias
    kw = {} if c is None else {"c": c}
    it = autocorr.variance_time(gc / gc[0], n, **kw)
    infl = 1.0 + z * math.sqrt(2.0 * (2 * it.window + 1) / n)  # Sokal: sd(tau_hat)/tau
    ready = bool(it.converged) and n >= gate * it.tau
    vf = (n - 1.0) / (n - tx) if n > tx + 1 else math.nan
    return EffectiveN(n / (it.tau * infl), n / it.tau, float(tx), float(vf), it, ready)


@dataclass(frozen=True, repr=False)
class EffectiveN:
    """The variance's effective sample size from a streaming autocovariance.

    n_eff : conservative n / (tau_var (1 + z sd_rel)); n_eff_point : n / tau_var; tau_x : the
    mean's integrated time; var_factor : (n - 1)/(n - tau_x), the bias factor of D~_x; time : the
    IntegratedTime of tau_var (tau, window, converged); ready : enough data to trust it.
    """

    n_eff: float
    n_eff_point: float
    tau_x: float
    var_factor: float
    time: object
    ready: bool

    def to_dict(self) -> dict:
        return {"n_eff": _clean(self.n_eff), "n_eff_point": _clean(self.n_eff_point),
                "tau_x": _clean(self.tau_x), "tau_var": _clean(self.time.tau), "window": int(self.time.window),
                "converged": bool(self.time.converged), "var_factor": _clean(self.var_factor),
                "ready": bool(self.ready)}

    def __repr__(self) -> str:
        return f"EffectiveN(n_eff={self.n_eff:.4g}, tau_var={self.time.tau:.4g}, ready={self.ready})"
