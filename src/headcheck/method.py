"""The comparison method: estimates, criteria and confidence bounds for one run.

Everything here is a pure function of a run's summary (n, mean, D~_x and, for the empirical
model, mu4), the reference (:class:`headcheck.reference.Reference`) and the norm sigma_max.
Formula numbers are the paper's (Granovskii, Kudryavtsev, Untilov 2017); ``docs/models.md``
derives the (2b), (2c) and empirical variants from the general form

    mu4 - mu2^2 = 2 D_x^2 + g_t sigma^4 + g_r sigma_ref^4.

A correlation-aware D(D~_x) (from :mod:`headcheck.diagnostics`) can replace the iid model value
through the ``var_dx`` argument; the iid value is always reported beside it.

Two answers side by side (beyond the paper, issue 13)
-----------------------------------------------------
* **The paper's**: sigma~ +- K sd(sigma~), symmetric (normal approximation), criterion (5''')
  (``direct_decision``, ``sigma_interval_paper``).
* **The honest one**: sigma's interval from the scaled chi-square law of D~_x with its effective
  degrees of freedom and the reference's calibration dof (:mod:`headcheck.stats.intervals`):
  asymmetric, exact for iid normal samples and an exact reference (``sigma_interval``,
  ``interval_decision``). **The verdict uses it.** From the same law: the premises test
  (``premises_decision``: D~_x significantly below sigma_ref^2 makes the verdict
  ``inconclusive``) and the probability of conformance ``p_conformance`` = P(sigma <= sigma_max |
  data) (JCGM 106 specific risk).

Examples
--------
>>> from headcheck.reference import Reference
>>> ref = Reference.from_eps_ref(sigma_ref=1 / 1.5, eps_ref=0.001)
>>> e = estimate(n=10**6, var=1 + (1 / 1.5) ** 2, reference=ref, sigma_max=1.2)
>>> round(e.sigma, 6), round(e.eps, 6)      # table 2: eps = 0.001114
(1.0, 0.001114)
>>> e.verdict, e.verdict_text
('pass', 'pass')
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from . import plan as _plan
from ._lazy import special
from .jsonout import clean as _clean
from .models import ErrorModel, get_model
from .reference import Reference
from .stats import checks as _checks
from .stats.intervals import (SQRT3, DofParts, Interval, dof_of_variance, k_factor,
                              premises_p_value, sigma2_cdf, sigma2_quantile, welch_dof)

__all__ = [
    "SQRT3", "k_factor", "Interval", "DofParts", "var_of_var", "sigma_variance", "Decision",
    "variance_criterion", "Estimate", "estimate", "estimate_moments", "bias_criterion",
    "worst_bounds", "ToleranceBounds", "tolerance_bounds", "VERDICTS",
]

#: Every value a verdict can take.
VERDICTS = ("pass", "fail", "undecided", "inconclusive")


def var_of_var(n: int, var: float, sigma_ref2: float, model: str | ErrorModel = "2",
               mu4: float | None = None) -> float:
    """D(D~_x), the variance of the sample variance, for iid samples.

    (11) for model 2, (11a) for 2a, (11b)/(11c) for 2b/2c, (15) for "empirical" (needs mu4).
    sigma^2 is taken as max(D~_x - sigma_ref^2, 0).
    """
    n = _checks.count("n", n)
    var = _checks.non_negative("var", var)
    sigma_ref2 = _checks.non_negative("sigma_ref2", sigma_ref2)
    m = get_model(model)
    if m.empirical:
        if mu4 is None:
            raise ValueError("the empirical model needs mu4, the fourth central moment of x")
        mu4 = _checks.non_negative("mu4", mu4)
        mu2 = var * (n - 1) / n
        return (mu4 - mu2 * mu2) / n  # (15)
    sigma2 = max(var - sigma_ref2, 0.0)
    # (11), (11a), (11b), (11c): (2 D_x^2 + g_t sigma^4 + g_r sigma_ref^4) / n
    return (2.0 * var * var + m.fourth_cumulant_term(sigma2, sigma_ref2)) / n


def sigma_variance(n: int, var: float, reference: Reference, model: str | ErrorModel = "2",
                   mu4: float | None = None, var_dx: float | None = None) -> float:
    """D(sigma~), the variance of the estimate (10); (12), (12a), (12b), (12c).

    D(sigma~) = [D(D~_x) + D(sigma_ref^2)] / (4 (D~_x - sigma_ref^2)); NaN when D~_x <= sigma_ref^2.
    """
    v = _checks.non_negative("var", var) - reference.sigma_ref2
    if not v > 0:
        return math.nan
    if var_dx is None:
        var_dx = var_of_var(n, var, reference.sigma_ref2, model, mu4)
    return (_checks.non_negative("var_dx", var_dx) + reference.var_sigma_ref2) / (4.0 * v)  # (12)


@dataclass(frozen=True, repr=False)
class Decision:
    """One criterion's answer, with the numbers it was made from and the reason in words."""

    criterion: str
    decision: str
    reason: str
    values: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        d = {"criterion": self.criterion, "decision": self.decision, "reason": self.reason}
        d.update({k: _clean(v) for k, v in self.values.items()})
        return d

    def __repr__(self) -> str:
        return f"Decision({self.criterion}: {self.decision})"


def variance_criterion(var: float, reference: Reference, sigma_max: float, M: float = 1.0) -> Decision:
    """The deterministic variance criterion (5'), (5'') with its dead zone set by M.

    M = inf(sigma_ref / sigma_ref,max) in [0, 1]; M = 0 leaves (5') alone (no assumption on how
    far below its norm the reference is): accept when D~_x <= sigma_max^2.
    """
    var = _checks.non_negative("var", var)
    sigma_max = _checks.positive("sigma_max", sigma_max)
    M = _checks.fraction("M", M)
    rmax2 = reference.sigma_ref_max * reference.sigma_ref_max
    reject_limit = sigma_max * sigma_max + rmax2  # (5')
    accept_limit = sigma_max * sigma_max + M * M * rmax2  # (5'')
    vals = {"D_x": var, "accept_limit": accept_limit, "reject_limit": reject_limit, "M": M}
    if var > reject_limit:
        return Decision("variance", "reject",
                        f"D~_x = {var:.6g} > sigma_max^2 + sigma_ref,max^2 = {reject_limit:.6g} (5')", vals)
    if var <= accept_limit:
        return Decision("variance", "accept",
                        f"D~_x = {var:.6g} <= sigma_max^2 + M^2 sigma_ref,max^2 = {accept_limit:.6g} (5'')", vals)
    return Decision("variance", "undecided",
                    f"D~_x = {var:.6g} is in the dead zone ({accept_limit:.6g}, {reject_limit:.6g}] "
                    f"set by M = {M:g}: a reference known to be closer to its norm (larger M) narrows it", vals)


def _needed(sigma, sd_needed, n, var_dx, reference, model):
    """What would resolve an undecided direct criterion, from plan's closed forms (12') solved
    for n and for k: the n (same correlation structure, so D(D~_x) scales as 1/n: the iid model's
    n is multiplied by c = var_dx / var_dx_model) and, at this n, the smallest k = sigma/sigma_ref
    (same eps_ref). The empirical model is planned as model (2) with its c."""
    m = get_model(model)
    pm = "2" if m.empirical else m
    sr2 = reference.sigma_ref2
    c = var_dx / var_of_var(n, sigma * sigma + sr2, sr2, pm)  # correlation / kurtosis inflation
    k, target, eps_ref = sigma / reference.sigma_ref, sd_needed / sigma, reference.eps_ref
    nf = _plan.n_for_eps(target, k, eps_ref, pm)
    n_needed = math.ceil(c * nf.n_exact * (1 - 1e-12)) if nf.possible else math.inf
    kf = _plan.k_for_eps(target, n / c, eps_ref, pm)
    return n_needed, (kf.k if kf.possible else math.inf)


def _advice(n_needed, k_needed):
    parts = []
    if math.isfinite(n_needed):
        parts.append(f"lengthen the test to n >= {n_needed:.3g}")
    else:
        parts.append("no test length suffices with this reference (the floor (13) is above the margin)")
    if math.isfinite(k_needed):
        parts.append(f"or use a reference with k = sigma/sigma_ref >= {k_needed:.3g}")
    else:
        parts.append("(at this n no reference with this eps_ref suffices, however small its sigma_ref)")
    return " ".join(parts)


#: The Estimate fields written to JSON as plain numbers/strings, in order.
_SCALAR_KEYS = ("n", "mean", "mean_sd", "var", "sigma_ref", "sigma_max", "model", "variant", "P",
                "K", "defined", "sigma", "var_dx", "var_dx_iid", "sigma_sd", "sigma_sd_iid", "eps",
                "sigma_sd_floor", "n_max", "sigma_upper")
_NEW_SCALAR_KEYS = ("M", "dof", "dof_dx", "dof_white", "n_cal", "p_conformance", "interpolation_factor",
                    "interpolated")


@dataclass(frozen=True, repr=False)
class Estimate:
    """Everything the method says about one run. Angles in the units of the inputs.

    ``sigma`` is NaN (``None`` in JSON) when D~_x <= sigma_ref^2: the tested channel is not
    resolved by this reference at this n; ``sigma_upper`` then bounds it from above (the honest
    upper confidence limit, never 0). ``verdict`` is one of :data:`VERDICTS`; ``verdict_text``
    adds ", with reservations" to a pass or fail when the caller passed reservations.
    """

    n: int
    mean: float
    mean_sd: float
    var: float
    sigma_ref: float
    sigma_max: float
    model: str
    variant: int
    P: float
    K: float
    defined: bool
    sigma: float
    var_dx: float
    var_dx_iid: float
    sigma_sd: float
    sigma_sd_iid: float
    eps: float
    sigma_sd_floor: float
    n_max: float
    sigma_upper: float
    bounds: Interval
    bounds_conservative: Interval
    variance_decision: Decision
    direct_decision: Decision
    eps_decision: Decision
    verdict: str
    # beyond the paper (issue 13)
    M: float = 1.0
    dof: float = math.nan
    dof_dx: float = math.nan
    dof_white: float = math.nan
    periodic: tuple | None = None
    n_cal: float = math.inf
    sigma_interval: Interval = Interval(math.nan, math.nan)
    sigma_interval_paper: Interval = Interval(math.nan, math.nan)
    p_conformance: float = math.nan
    premises_decision: Decision | None = None
    interval_decision: Decision | None = None
    reservations: tuple = ()
    warnings: tuple = ()
    interpolation_factor: float = math.nan
    interpolated: str | None = None

    @property
    def k(self) -> float:
        """k = sigma~ / sigma_ref (the paper's normalisation; NaN when sigma is undefined)."""
        return self.sigma / self.sigma_ref if self.defined else math.nan

    @property
    def mu(self) -> float:
        """mu = sigma_max / sigma~ (NaN when sigma is undefined)."""
        return self.sigma_max / self.sigma if self.defined and self.sigma > 0 else math.nan

    @property
    def verdict_text(self) -> str:
        """``pass, with reservations`` / ``fail, with reservations`` when the caller passed
        reservations (ILAC G8 conditional pass / fail); otherwise the verdict itself."""
        conditional = self.reservations and self.verdict in ("pass", "fail")
        return self.verdict + (", with reservations" if conditional else "")

    def to_dict(self) -> dict:
        out = {k: _clean(getattr(self, k)) for k in _SCALAR_KEYS}
        out["bounds"] = self.bounds.to_dict()
        out["bounds_conservative"] = self.bounds_conservative.to_dict()
        out["variance_decision"] = self.variance_decision.to_dict()
        out["direct_decision"] = self.direct_decision.to_dict()
        out["eps_decision"] = self.eps_decision.to_dict()
        out["verdict"] = self.verdict
        out.update({k: _clean(getattr(self, k)) for k in _NEW_SCALAR_KEYS})
        out["periodic"] = ({"var": _clean(self.periodic[0]), "dof": _clean(self.periodic[1])}
                           if self.periodic else None)
        out["sigma_interval"] = self.sigma_interval.to_dict()
        out["sigma_interval_paper"] = self.sigma_interval_paper.to_dict()
        out["premises_decision"] = self.premises_decision.to_dict() if self.premises_decision else None
        out["interval_decision"] = self.interval_decision.to_dict() if self.interval_decision else None
        out["reservations"] = list(self.reservations)
        out["warnings"] = list(self.warnings)
        out["verdict_text"] = self.verdict_text
        out["k"], out["mu"] = _clean(self.k), _clean(self.mu)
        return out

    def __repr__(self) -> str:
        s = (f"{self.sigma:.4g} +- {self.sigma_sd:.2g}" if self.defined
             else f"undefined (<= {self.sigma_upper:.4g})")
        return (f"Estimate(n={self.n}, sigma={s}, interval={self.sigma_interval!r}, eps={self.eps:.3g}, "
                f"p_conformance={self.p_conformance:.3g}, verdict={self.verdict_text})")

    def _repr_html_(self) -> str:
        from .display import to_html_table

        return to_html_table(self.to_dict())


# ----------------------------------------------------------------------------------------------
# estimate() and its parts

def _check_inputs(n, var, reference, sigma_max, M, P, variant, var_dx, mean, mean_sd, mu4,
                  interpolation_factor, interpolated):
    n = _checks.count("n", n)
    var = _checks.number("var", var, low=0.0, high=1e150)  # D~_x^2 enters (11)
    sigma_max = _checks.positive("sigma_max", sigma_max)
    M = _checks.fraction("M", M)
    P = _checks.probability("P", P)
    _checks.number("mean", mean)
    if not isinstance(reference, Reference):
        raise ValueError(f"reference must be a headcheck.reference.Reference, got {type(reference).__name__}")
    if variant not in (1, 2, 3):
        raise ValueError(f"variant must be 1, 2 or 3, got {variant!r}")
    if var_dx is not None:
        _checks.non_negative("var_dx", var_dx)
    if mean_sd is not None:
        _checks.non_negative("mean_sd", mean_sd)
    if mu4 is not None:
        _checks.non_negative("mu4", mu4)
    if interpolation_factor is not None:
        _checks.number("interpolation_factor", interpolation_factor, low=0.0, high=1.0, low_open=True)
        if interpolated not in ("tested", "reference"):
            raise ValueError(f"interpolated must be 'tested' or 'reference', got {interpolated!r}")
    return n, float(var), sigma_max, M, P


def _interpolation(reference, factor, side):
    """(reference on the difference's scale, scale of sigma): the correction of the variance
    factor w of interpolated white noise. Tested channel interpolated: D_x = w sigma^2 +
    sigma_ref^2, so sigma = sqrt((D~_x - sigma_ref^2) / w); reference interpolated: D_x =
    sigma^2 + w sigma_ref^2, i.e. a reference with sd sqrt(w) sigma_ref."""
    if factor is None or factor == 1.0:
        return reference, 1.0
    if side == "reference":
        return Reference(reference.sigma_ref * math.sqrt(factor), reference.var_sigma_ref2 * factor**2,
                         reference.sigma_ref_max * math.sqrt(factor)), 1.0
    return reference, 1.0 / math.sqrt(factor)


@dataclass(frozen=True)
class _Dof:
    """Degrees of freedom of D~_x: its non-periodic part (``white``), the periodic part
    (variance, dof) or None, and the Welch-Satterthwaite total (reported as ``dof_dx``)."""

    white: float
    periodic: tuple | None
    total: float


def _dof_dx(n, var, var_dx, var_dx_iid, dof_parts: DofParts | None) -> _Dof:
    """Effective dof of D~_x: the non-periodic part through n_eff (or the D(D~_x) in use), the
    periodic components as one part of Welch dof over their ~2 each. iid model (2): n - 1."""
    scale = (n - 1) / n  # the paper's D(D~_x) uses 1/n; the exact chi-square law has n - 1 dof
    if dof_parts is None or (dof_parts.n_eff is None and not dof_parts.periodic_var):
        nu = dof_of_variance(var, var_dx) * scale if var > 0 else n - 1.0
        return _Dof(nu, None, nu)
    per = [min(v, var) for v in dof_parts.periodic_var if v > 0]
    pv = min(sum(per), var)
    if dof_parts.n_eff is not None:
        nu_w = max(dof_parts.n_eff - 1.0, 1.0)
    else:  # the periodic parts are counted separately: the rest is iid (model's kurtosis)
        nu_w = dof_of_variance(var, var_dx_iid) * scale if var > 0 else n - 1.0
    if not pv > 0:
        return _Dof(nu_w, None, nu_w)
    nu_p = welch_dof([(v, dof_parts.periodic_dof) for v in per])
    return _Dof(nu_w, (pv, nu_p), welch_dof([(var - pv, nu_w), (pv, nu_p)]))


@dataclass(frozen=True)
class _Paper:
    """The paper's numbers of one run (on sigma's scale)."""

    defined: bool
    sigma: float
    sd: float
    sd_iid: float
    eps: float
    floor: float
    n_max: float
    upper: float  # sqrt(v + K s): the paper-style upper value


def _paper_part(n, var, ref, model, mu4, var_dx, var_dx_iid, K, scale) -> _Paper:
    v = var - ref.sigma_ref2
    defined = v > 0
    sigma = math.sqrt(v) if defined else math.nan  # (10)
    sd = math.sqrt(sigma_variance(n, var, ref, model, mu4, var_dx)) if defined else math.nan  # (12)
    sd_iid = math.sqrt(sigma_variance(n, var, ref, model, mu4, var_dx_iid)) if defined else math.nan
    eps = sd / sigma if defined else math.nan  # (12')
    floor = math.sqrt(ref.var_sigma_ref2 / (4.0 * v)) if defined else math.nan  # (13)
    n_max = _plan.n_max_from_variances(n * var_dx, ref.var_sigma_ref2)  # (14), (14a)-(14c)
    s = math.sqrt(var_dx + ref.var_sigma_ref2)
    upper = math.sqrt(max(v + K * s, 0.0))  # sigma^2 <= v + K s
    return _Paper(defined, sigma * scale, sd * scale, sd_iid * scale, eps, floor * scale, n_max,
                  upper * scale)


@dataclass(frozen=True)
class _Honest:
    """The scaled chi-square answers of one run (on sigma's scale)."""

    dof: float
    dof_dx: float
    interval: Interval
    upper: float
    p_conformance: float
    premises_p: float
    contradicted: bool


def _honest_part(var, ref, dofs: _Dof, P, sigma_max, scale) -> _Honest:
    n_cal = ref.n_cal
    sr2 = ref.sigma_ref2
    tail = 0.5 * (1.0 - P)
    law = (var, dofs.white, sr2, n_cal, dofs.periodic)
    q_lo, q_hi = (sigma2_quantile(p, *law) for p in (tail, 1.0 - tail))
    p_prem = premises_p_value(*law)
    contradicted = p_prem < tail  # the P interval of sigma^2 lies wholly below 0
    v = var - sr2
    # Welch-Satterthwaite dof of sigma~^2 = D~_x - sigma_ref^2 (reported; the law uses the parts)
    dof = welch_dof([(var, dofs.total), (sr2, n_cal)]) * (v / (var + sr2)) ** 2 if v > 0 else math.nan
    if not dof > 0:
        dof = math.nan
    if contradicted:
        # no independence to lean on: sd(xi) <= sd(x) + sd(xi_ref), each at its upper limit
        dx_hi = max(sigma2_quantile(1.0 - tail, var, dofs.white, 0.0, math.inf, dofs.periodic), var)
        sr_hi = math.sqrt(sr2 * n_cal / _chi2_ppf(tail, n_cal)) if math.isfinite(n_cal) else ref.sigma_ref
        upper = math.sqrt(dx_hi) + sr_hi
        interval = Interval(0.0, upper)
        p_conf = math.nan
    else:
        interval = Interval(math.sqrt(max(q_lo, 0.0)) * scale, math.sqrt(max(q_hi, 0.0)) * scale)
        upper = interval.upper
        # posterior of sigma^2 (scale priors, truncated to sigma^2 >= 0): JCGM 106 specific risk
        smax2 = (sigma_max / scale) * (sigma_max / scale)  # inf for a huge norm, no OverflowError
        f0 = 1.0 - p_prem
        p_conf = (sigma2_cdf(smax2, *law) - f0) / p_prem if p_prem > 0 else math.nan
        p_conf = min(max(p_conf, 0.0), 1.0)
    return _Honest(dof, dofs.total, interval, upper, p_conf, p_prem, contradicted)


def _chi2_ppf(p, dof):
    return 2.0 * special.gammaincinv(0.5 * dof, p)


def _direct_decision(paper: _Paper, K, sigma_max, n, var_dx, ref, model, var, sr2) -> Decision:
    """The paper's direct criterion (5''') with its advice."""
    sigma, sd = paper.sigma, paper.sd
    if paper.defined:
        upper, lower = sigma + K * sd, sigma - K * sd
        vals = {"sigma": sigma, "sigma_sd": sd, "K": K, "upper": upper, "lower": lower,
                "sigma_max": sigma_max}
        if upper <= sigma_max:
            return Decision("direct", "pass", f"sigma~ + {K:.3g} sd = {upper:.6g} <= sigma_max = {sigma_max:.6g} (5''')", vals)
        if lower > sigma_max:
            return Decision("direct", "fail", f"sigma~ - {K:.3g} sd = {lower:.6g} > sigma_max = {sigma_max:.6g} (5''')", vals)
        n_need, k_need = _needed(sigma, abs(sigma_max - sigma) / K, n, var_dx, ref, model)
        vals.update(n_needed=n_need, k_needed=k_need)
        return Decision("direct", "undecided",
                        f"sigma_max = {sigma_max:.6g} lies within sigma~ +- {K:.3g} sd = "
                        f"[{lower:.6g}, {upper:.6g}]: " + _advice(n_need, k_need), vals)
    vals = {"sigma_upper": paper.upper, "sigma_max": sigma_max, "K": K}
    why = (f"D~_x = {var:.6g} <= sigma_ref^2 = {sr2:.6g}: sigma is not resolved by this reference "
           f"at this n; sigma <= {paper.upper:.6g}")
    if paper.upper <= sigma_max:
        return Decision("direct", "pass", why + f" <= sigma_max = {sigma_max:.6g}", vals)
    return Decision("direct", "undecided", why + f" > sigma_max = {sigma_max:.6g}: lengthen the test "
                    "or use a better-calibrated reference", vals)


def _eps_decision(paper: _Paper, K, sigma_max, var, sr2) -> Decision:
    """The eps rule: eps <= |sigma_max/sigma~ - 1| / K decides."""
    if not paper.defined:
        return Decision("eps", "undecided", f"D~_x = {var:.6g} <= sigma_ref^2 = {sr2:.6g}: eps is "
                        "undefined", {"eps": math.nan})
    margin = abs(sigma_max / paper.sigma - 1.0) / K
    evals = {"eps": paper.eps, "threshold": margin}
    if paper.eps <= margin:
        return Decision("eps", "pass" if paper.sigma < sigma_max else "fail",
                        f"eps = {paper.eps:.3g} <= |sigma_max/sigma~ - 1|/{K:.3g} = {margin:.3g}", evals)
    return Decision("eps", "undecided",
                    f"eps = {paper.eps:.3g} > |sigma_max/sigma~ - 1|/{K:.3g} = {margin:.3g}: sigma~ is in "
                    "the dead zone sigma_max +- K sd; lengthen the test (n) or use a better "
                    "reference (k, eps_ref)", evals)


def _premises_decision(h: _Honest, var, ref, P) -> Decision:
    vals = {"p_value": h.premises_p, "level": 0.5 * (1.0 - P), "D_x": var,
            "sigma_ref2": ref.sigma_ref2, "dof_dx": h.dof_dx, "n_cal": ref.n_cal}
    if h.contradicted:
        return Decision("premises", "contradicted",
                        f"D~_x = {var:.6g} is significantly below sigma_ref^2 = {ref.sigma_ref2:.6g} "
                        f"(p = {h.premises_p:.2g} < {0.5 * (1.0 - P):.2g}): either the reference is "
                        "better than stated or both channels share an error that cancels in the "
                        "difference; recalibrate the reference, or add a third channel (hat)", vals)
    return Decision("premises", "ok", f"D~_x = {var:.6g} is consistent with sigma_ref^2 = "
                    f"{ref.sigma_ref2:.6g} (p = {h.premises_p:.2g})", vals)


def _interval_decision(h: _Honest, P, sigma_max, advice: str | None) -> Decision:
    """The verdict's criterion: sigma's honest P interval against sigma_max."""
    iv = h.interval
    vals = {"lower": iv.lower, "upper": iv.upper, "P": P, "dof": h.dof, "dof_dx": h.dof_dx,
            "sigma_max": sigma_max, "p_conformance": h.p_conformance}
    if h.contradicted:
        return Decision("interval", "inconclusive", "the premises of the method fail (see premises_decision): "
                        f"sigma <= {iv.upper:.6g} holds without them, nothing sharper", vals)
    what = f"sigma's {P:g} interval [{iv.lower:.6g}, {iv.upper:.6g}] (scaled chi-square, dof {h.dof_dx:.4g})"
    if iv.upper <= sigma_max:
        return Decision("interval", "pass", f"{what} is below sigma_max = {sigma_max:.6g}", vals)
    if iv.lower > sigma_max:
        return Decision("interval", "fail", f"{what} is above sigma_max = {sigma_max:.6g}", vals)
    return Decision("interval", "undecided", f"{what} holds sigma_max = {sigma_max:.6g}"
                    + (f": {advice}" if advice else ": lengthen the test or use a better reference"), vals)


def estimate(n: int, var: float, reference: Reference, sigma_max: float, *, mean: float = 0.0,
             mu4: float | None = None, model: str | ErrorModel = "2", M: float = 1.0,
             P: float = 0.997, variant: int = 1, var_dx: float | None = None,
             mean_sd: float | None = None, paper_rounding: bool = True,
             dof_parts: DofParts | None = None, reservations=(),
             interpolation_factor: float | None = None, interpolated: str = "tested") -> Estimate:
    """Estimates, criteria and bounds of the method for one run.

    Parameters
    ----------
    n, var, mean : the run's sample size (integer >= 2), D~_x (4) (>= 0) and mean of x.
    reference : the reference channel (sigma_ref, its norm and D(sigma_ref^2)).
    sigma_max : the norm on the tested channel's sd (> 0, finite).
    mu4 : fourth central moment of x (model "empirical" only).
    model : "2" (normal), "2a", "2b", "2c" or "empirical".
    M : inf(sigma_ref / sigma_ref,max) in [0, 1], sets the dead zone of (5'), (5''); 0: (5') alone.
    P : confidence probability in (0, 1) of the bounds and of the criteria.
    variant : 1 (a = 0: bounds centred on 0) or 2/3 (bounds centred on the mean, (17)).
    var_dx : D(D~_x) to use instead of the iid model value (e.g. correlation-aware).
    mean_sd : sd of the mean (default iid sqrt(D~_x / n)).
    dof_parts : :class:`DofParts`, optional
        The diagnostics' n_eff of D~_x and periodic components, for the effective dof of the
        honest interval (default: from ``var_dx``; iid model (2): n - 1).
    reservations : tuple of str
        Failed assumption checks (from the diagnostics): the verdict reads "..., with reservations".
    interpolation_factor, interpolated : float in (0, 1], "tested" or "reference"
        The alignment's ``interpolation_variance_factor`` w and the interpolated channel: sigma~
        is corrected for the variance shrink of interpolated white noise (tested:
        sigma = sqrt((D~_x - sigma_ref^2) / w); reference: sigma_ref is taken as sqrt(w) sigma_ref).
        The correction assumes the interpolated channel's error is white.

    Returns
    -------
    Estimate
        ``verdict`` from the honest interval (``inconclusive`` when the premises test fails);
        the paper's (5''') answer is ``direct_decision``.
    """
    n, var, sigma_max, M, P = _check_inputs(n, var, reference, sigma_max, M, P, variant, var_dx, mean,
                                            mean_sd, mu4, interpolation_factor, interpolated)
    if dof_parts is not None and not isinstance(dof_parts, DofParts):
        raise ValueError(f"dof_parts must be a DofParts, got {type(dof_parts).__name__}")
    m = get_model(model)
    ref, scale = _interpolation(reference, interpolation_factor, interpolated)
    K = k_factor(P, "normal", paper_rounding)  # for the sd of sigma~ (asymptotically normal)
    Kt = k_factor(P, m.tested_law, paper_rounding)  # for the tested error's bounds
    sr2 = ref.sigma_ref2
    var_dx_iid = var_of_var(n, var, sr2, m, mu4)
    if var_dx is None:
        var_dx = var_dx_iid
    paper = _paper_part(n, var, ref, m, mu4, var_dx, var_dx_iid, K, scale)
    dofs = _dof_dx(n, var, var_dx, var_dx_iid, dof_parts)
    honest = _honest_part(var, ref, dofs, P, sigma_max, scale)
    if mean_sd is None:
        mean_sd = math.sqrt(var / n)
    # undefined: the honest upper limit (never 0; without the premises the triangle bound)
    sigma_upper = paper.upper if paper.defined else honest.upper
    centre = mean if variant in (2, 3) else 0.0
    sig_b = paper.sigma if paper.defined else sigma_upper
    bounds = Interval.around(centre, Kt * sig_b)  # (17); variant 1: +-3 sigma~ / +-sqrt3 sigma~
    sig_c = paper.sigma + K * paper.sd if paper.defined else sigma_upper
    bounds_c = Interval.around(centre, Kt * sig_c)

    smax_dx = sigma_max / scale  # the norm on the difference's scale (interpolation)
    vdec = variance_criterion(var, ref, smax_dx, M)
    ddec = _direct_decision(paper, K, sigma_max, n, var_dx, ref, m, var, sr2)
    edec = _eps_decision(paper, K, sigma_max, var, sr2)
    pdec = _premises_decision(honest, var, ref, P)
    advice = ddec.reason.split(": ", 1)[1] if ddec.decision == "undecided" and ": " in ddec.reason else None
    if dofs.periodic is not None and dofs.periodic[1] < dofs.white:
        advice = ("the periodic part of D~_x (about 2 degrees of freedom per component, whatever n is) "
                  "dominates its uncertainty: more runs (independent phases and amplitudes) help, "
                  "a longer run only by the periods it adds")
    idec = _interval_decision(honest, P, sigma_max, advice)
    warnings = []
    if var == 0:
        warnings.append("the difference is constant (D~_x = 0): the two channels are identical or "
                        "share all their error; sigma is not estimable from this pair")
    if honest.contradicted:
        warnings.append(pdec.reason)
    if interpolation_factor is not None and interpolation_factor != 1.0:
        warnings.append(f"interpolated {interpolated} channel: sigma corrected for the variance factor "
                        f"w = {interpolation_factor:.4g} (white-noise assumption)")
    return Estimate(
        n=n, mean=float(mean), mean_sd=float(mean_sd), var=var, sigma_ref=reference.sigma_ref,
        sigma_max=sigma_max, model=m.name, variant=int(variant), P=P, K=K,
        defined=bool(paper.defined), sigma=paper.sigma, var_dx=float(var_dx),
        var_dx_iid=float(var_dx_iid), sigma_sd=paper.sd, sigma_sd_iid=paper.sd_iid, eps=paper.eps,
        sigma_sd_floor=paper.floor, n_max=paper.n_max, sigma_upper=sigma_upper, bounds=bounds,
        bounds_conservative=bounds_c, variance_decision=vdec, direct_decision=ddec,
        eps_decision=edec, verdict=idec.decision, M=M, dof=honest.dof, dof_dx=honest.dof_dx,
        dof_white=dofs.white, periodic=dofs.periodic,
        n_cal=ref.n_cal, sigma_interval=honest.interval,
        sigma_interval_paper=(Interval(paper.sigma - K * paper.sd, paper.sigma + K * paper.sd)
                              if paper.defined else Interval(math.nan, math.nan)),
        p_conformance=honest.p_conformance, premises_decision=pdec, interval_decision=idec,
        reservations=tuple(str(r) for r in reservations), warnings=tuple(warnings),
        interpolation_factor=(math.nan if interpolation_factor is None else float(interpolation_factor)),
        interpolated=(interpolated if interpolation_factor is not None else None))


def estimate_moments(moments, reference: Reference, sigma_max: float, **kw) -> Estimate:
    """:func:`estimate` from a :class:`headcheck.stats.Moments` summary (passes mu4 along)."""
    return estimate(moments.n, moments.var, reference, sigma_max, mean=moments.mean,
                    mu4=moments.mu4, **kw)


def bias_criterion(mean: float, mean_sd: float, bias_max: float, P: float = 0.997) -> Decision:
    """Optional norm on the bias: |mean| + K sd <= bias_max passes, |mean| - K sd > bias_max fails."""
    mean = _checks.number("mean", mean)
    mean_sd = _checks.non_negative("mean_sd", mean_sd)
    bias_max = _checks.non_negative("bias_max", bias_max)
    K = k_factor(P)
    vals = {"mean": mean, "mean_sd": mean_sd, "bias_max": bias_max, "K": K}
    if abs(mean) + K * mean_sd <= bias_max:
        return Decision("bias", "pass", f"|a| + {K:.3g} sd = {abs(mean) + K * mean_sd:.6g} <= {bias_max:.6g}", vals)
    if abs(mean) - K * mean_sd > bias_max:
        return Decision("bias", "fail", f"|a| - {K:.3g} sd = {abs(mean) - K * mean_sd:.6g} > {bias_max:.6g}", vals)
    return Decision("bias", "undecided", f"bias_max = {bias_max:.6g} lies within |a| +- {K:.3g} sd", vals)


def worst_bounds(bounds_list) -> Interval:
    """The campaign's interval: the lowest lower and the highest upper bound over the runs (variant 3).

    Takes Intervals (or (lower, upper) pairs; None entries are skipped) and returns an Interval.
    """
    b = [Interval(*x) for x in bounds_list if x is not None]
    if not b:
        raise ValueError("worst_bounds needs at least one interval")
    return Interval(min(x.lower for x in b), max(x.upper for x in b))


# ----------------------------------------------------------------------------------------------
# Tolerance bounds of a campaign (beyond the paper)

@dataclass(frozen=True, repr=False)
class ToleranceBounds:
    """Bounds holding at least a fraction `content` of each run's tested error, with confidence
    `confidence` simultaneously over the runs (beside the paper's point bounds (17))."""

    interval: Interval
    content: float
    confidence: float
    runs: tuple  # per-run Interval
    method: str

    def to_dict(self) -> dict:
        return {"interval": self.interval.to_dict(), "content": self.content,
                "confidence": self.confidence, "runs": [r.to_dict() for r in self.runs],
                "method": self.method}

    def __repr__(self) -> str:
        return (f"ToleranceBounds({self.interval!r}, content {self.content:g}, "
                f"confidence {self.confidence:g}, {len(self.runs)} runs)")


def tolerance_bounds(estimates, content: float = 0.997, confidence: float = 0.95, *,
                     law: str | None = None) -> ToleranceBounds:
    """Campaign tolerance bounds: content P of every run's tested error at confidence gamma.

    For each run i the tested error is taken as law(a_i, sigma_i) (normal or uniform, the
    model's tested law unless `law` is given). The per-run interval
    ``a~_i +- (z sd(a~_i) + K(P) sigma_up,i)`` holds [a_i - K sigma_i, a_i + K sigma_i] (content
    >= P) whenever |a~_i - a_i| <= z sd(a~_i) and sigma_i <= sigma_up,i; each of the two holds
    with probability 1 - (1 - gamma) / (2 m) (z the normal quantile, sigma_up the honest
    one-sided upper limit of sigma from the scaled chi-square law), so by Bonferroni all m runs are
    covered with probability >= gamma. The campaign interval is their hull.

    Parameters
    ----------
    estimates : sequence of Estimate
        One per run (their mean, mean_sd, D~_x, dof and reference).
    content : float in (0, 1)
        The fraction P of the error the bounds hold (the paper's P, default 0.997).
    confidence : float in (0, 1)
        gamma, the probability that the bounds hold it.
    """
    content = _checks.probability("content", content)
    confidence = _checks.probability("confidence", confidence)
    est = list(estimates)
    if not est:
        raise ValueError("tolerance_bounds needs at least one estimate")
    m = len(est)
    each = (1.0 - confidence) / (2.0 * m)  # Bonferroni share of each of the 2 m statements
    z = float(-special.ndtri(each / 2.0))  # two-sided on the mean
    runs = []
    for e in est:
        tl = law or get_model(e.model).tested_law
        Kc = k_factor(content, tl, paper_rounding=False)
        sr2 = e.sigma_ref * e.sigma_ref
        n_cal = e.n_cal
        scale = 1.0 / math.sqrt(e.interpolation_factor) if (
            math.isfinite(e.interpolation_factor) and e.interpolated == "tested") else 1.0
        q = sigma2_quantile(1.0 - each, e.var, e.dof_white, sr2, n_cal, e.periodic)
        s_up = math.sqrt(max(q, 0.0)) * scale
        if not s_up > 0:  # premises contradicted: the estimate's own honest upper limit
            s_up = e.sigma_upper
        runs.append(Interval.around(e.mean, z * e.mean_sd + Kc * s_up))
    hull = runs[0]
    for r in runs[1:]:
        hull = hull.hull(r)
    return ToleranceBounds(hull, content, confidence, tuple(runs),
                           "Bonferroni over runs: normal mean limit and scaled chi-square sigma limit")
