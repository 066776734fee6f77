"""The comparison method: estimates, criteria and confidence bounds for one run.

Everything here is a pure function of a run's summary (n, mean, D~_x and, for the empirical
model, mu4), the reference (:class:`headcheck.reference.Reference`) and the norm sigma_max.
Formula numbers are the paper's (Granovskii, Kudryavtsev, Untilov 2017); ``docs/models.md``
derives the (2b), (2c) and empirical variants from the general form

    mu4 - mu2^2 = 2 D_x^2 + g_t sigma^4 + g_r sigma_ref^4.

A correlation-aware D(D~_x) (from :mod:`headcheck.diagnostics`) can replace the iid model value
through the ``var_dx`` argument; the iid value is always reported beside it.

Examples
--------
>>> from headcheck.reference import Reference
>>> ref = Reference.from_eps_ref(sigma_ref=1 / 1.5, eps_ref=0.001)
>>> e = estimate(n=10**6, var=1 + (1 / 1.5) ** 2, reference=ref, sigma_max=1.2)
>>> round(e.sigma, 6), round(e.eps, 6)      # table 2: eps = 0.001114
(1.0, 0.001114)
>>> e.verdict
'pass'
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from scipy import special

from .models import ErrorModel, get_model
from .reference import Reference
from .jsonout import clean as _clean

SQRT3 = math.sqrt(3.0)



def k_factor(P: float = 0.997, law: str = "normal", *, paper_rounding: bool = True) -> float:
    """K(P) of the bound a +- K(P) sigma.

    Normal law: the quantile z_{(1+P)/2}; the paper rounds K(0.997) to 3 and so do we when
    `paper_rounding` (the default). Uniform law: the whole range sqrt(3) at P = 0.997 as the
    paper does, else the P-quantile P sqrt(3).

    Examples
    --------
    >>> k_factor(0.997), round(k_factor(0.997, paper_rounding=False), 4), k_factor(0.95, "uniform")
    (3.0, 2.9677, 1.6454482671904334)
    """
    if not 0.0 < P < 1.0:
        raise ValueError(f"P must be in (0, 1), got {P!r}")
    if paper_rounding and abs(P - 0.997) < 1e-12:
        return 3.0 if law == "normal" else SQRT3
    if law == "normal":
        return float(math.sqrt(2.0) * special.erfinv(P))
    if law == "uniform":
        return P * SQRT3
    raise ValueError(f"unknown law {law!r}")


def var_of_var(n: int, var: float, sigma_ref2: float, model: str | ErrorModel = "2",
               mu4: float | None = None) -> float:
    """D(D~_x), the variance of the sample variance, for iid samples.

    (11) for model 2, (11a) for 2a, (11b)/(11c) for 2b/2c, (15) for "empirical" (needs mu4).
    sigma^2 is taken as max(D~_x - sigma_ref^2, 0).
    """
    m = get_model(model)
    if m.empirical:
        if mu4 is None:
            raise ValueError("the empirical model needs mu4, the fourth central moment of x")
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
    v = var - reference.sigma_ref2
    if not v > 0:
        return math.nan
    if var_dx is None:
        var_dx = var_of_var(n, var, reference.sigma_ref2, model, mu4)
    return (var_dx + reference.var_sigma_ref2) / (4.0 * v)  # (12)


@dataclass(frozen=True)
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
    """The deterministic variance criterion (5'), (5'') with its dead zone set by M."""
    if not 0.0 < M <= 1.0:
        raise ValueError(f"M must be in (0, 1], got {M!r}")
    rmax2 = reference.sigma_ref_max**2
    reject_limit = sigma_max**2 + rmax2  # (5')
    accept_limit = sigma_max**2 + M * M * rmax2  # (5'')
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
    """What would resolve an undecided direct criterion: the n (same correlation structure, so
    D(D~_x) scales as 1/n) and, at this n, the largest sigma_ref (hence smallest k) that would do."""
    target = 4.0 * sigma * sigma * sd_needed * sd_needed  # needed D(D~_x) + D(sigma_ref^2)
    room = target - reference.var_sigma_ref2
    n_needed = math.ceil(n * var_dx / room) if room > 0 else math.inf
    # k at this n and eps_ref: solve D(D~_x)(sigma_ref) + 4 eps_ref^2 sigma_ref^4 = target for sigma_ref
    eps_ref = reference.eps_ref
    c = var_dx / var_of_var(n, sigma * sigma + reference.sigma_ref2, reference.sigma_ref2, model) \
        if not get_model(model).empirical else 1.0
    lo, hi = 1e-9 * sigma, 1e3 * sigma
    def excess(sr):
        dx = c * var_of_var(n, sigma * sigma + sr * sr, sr * sr,
                            model if not get_model(model).empirical else "2")
        return dx + 4.0 * eps_ref**2 * sr**4 - target
    if excess(lo) > 0:
        k_needed = math.inf
    else:
        for _ in range(200):
            mid = math.sqrt(lo * hi)
            if excess(mid) > 0:
                hi = mid
            else:
                lo = mid
        k_needed = sigma / lo
    return n_needed, k_needed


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


@dataclass(frozen=True)
class Estimate:
    """Everything the method says about one run. Angles in the units of the inputs.

    ``sigma`` is NaN (``None`` in JSON) when D~_x <= sigma_ref^2: the tested channel is not
    resolved by this reference at this n; ``sigma_upper`` then bounds it from above.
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
    bounds: tuple[float, float]
    bounds_conservative: tuple[float, float]
    variance_decision: Decision
    direct_decision: Decision
    eps_decision: Decision
    verdict: str

    def to_dict(self) -> dict:
        out = {}
        for k in ("n", "mean", "mean_sd", "var", "sigma_ref", "sigma_max", "model", "variant", "P",
                  "K", "defined", "sigma", "var_dx", "var_dx_iid", "sigma_sd", "sigma_sd_iid", "eps",
                  "sigma_sd_floor", "n_max", "sigma_upper"):
            out[k] = _clean(getattr(self, k))
        out["bounds"] = [_clean(b) for b in self.bounds]
        out["bounds_conservative"] = [_clean(b) for b in self.bounds_conservative]
        out["variance_decision"] = self.variance_decision.to_dict()
        out["direct_decision"] = self.direct_decision.to_dict()
        out["eps_decision"] = self.eps_decision.to_dict()
        out["verdict"] = self.verdict
        return out

    def __repr__(self) -> str:
        s = f"{self.sigma:.4g} +- {self.sigma_sd:.2g}" if self.defined else f"undefined (<= {self.sigma_upper:.4g})"
        return (f"Estimate(n={self.n}, sigma={s}, eps={self.eps:.3g}, "
                f"variance={self.variance_decision.decision}, verdict={self.verdict})")

    def _repr_html_(self) -> str:
        from .report import to_html_table

        return to_html_table(self.to_dict())


def estimate(n: int, var: float, reference: Reference, sigma_max: float, *, mean: float = 0.0,
             mu4: float | None = None, model: str | ErrorModel = "2", M: float = 1.0,
             P: float = 0.997, variant: int = 1, var_dx: float | None = None,
             mean_sd: float | None = None, paper_rounding: bool = True) -> Estimate:
    """Estimates, criteria and bounds of the method for one run.

    Parameters
    ----------
    n, var, mean : the run's sample size, D~_x (4) and mean of x.
    reference : the reference channel (sigma_ref, its norm and D(sigma_ref^2)).
    sigma_max : the norm on the tested channel's sd.
    mu4 : fourth central moment of x (model "empirical" only).
    model : "2" (normal), "2a", "2b", "2c" or "empirical".
    M : inf(sigma_ref / sigma_ref,max), sets the dead zone of (5'), (5'').
    P : confidence probability of the bounds and of the direct criterion.
    variant : 1 (a = 0: bounds centred on 0) or 2/3 (bounds centred on the mean, (17)).
    var_dx : D(D~_x) to use instead of the iid model value (e.g. correlation-aware).
    mean_sd : sd of the mean (default iid sqrt(D~_x / n)).
    """
    if n < 2:
        raise ValueError(f"need at least 2 samples, got n = {n}")
    if not (var >= 0 and math.isfinite(var)):
        raise ValueError(f"the variance must be finite and >= 0, got {var!r}")
    if not sigma_max > 0:
        raise ValueError(f"sigma_max must be positive, got {sigma_max!r}")
    if variant not in (1, 2, 3):
        raise ValueError(f"variant must be 1, 2 or 3, got {variant!r}")
    m = get_model(model)
    K = k_factor(P, "normal", paper_rounding=paper_rounding)  # for the sd of sigma~ (asymptotically normal)
    Kt = k_factor(P, m.tested_law, paper_rounding=paper_rounding)  # for the tested error's bounds
    sr2 = reference.sigma_ref2
    v = var - sr2
    defined = v > 0
    var_dx_iid = var_of_var(n, var, sr2, m, mu4)
    if var_dx is None:
        var_dx = var_dx_iid
    sigma = math.sqrt(v) if defined else math.nan  # (10)
    sd = math.sqrt(sigma_variance(n, var, reference, m, mu4, var_dx)) if defined else math.nan  # (12)
    sd_iid = math.sqrt(sigma_variance(n, var, reference, m, mu4, var_dx_iid)) if defined else math.nan
    eps = sd / sigma if defined else math.nan  # (12')
    floor = math.sqrt(reference.var_sigma_ref2 / (4.0 * v)) if defined else math.nan  # (13)
    # (14), (14a)-(14c): D(D~_x) term one tenth of the D(sigma_ref^2) term
    n_max = 10.0 * n * var_dx / reference.var_sigma_ref2 if reference.var_sigma_ref2 > 0 else math.inf
    # upper bound on sigma from the variance domain: sigma^2 <= v + K s
    s = math.sqrt(var_dx + reference.var_sigma_ref2)
    sigma_upper = math.sqrt(max(v + K * s, 0.0))
    if mean_sd is None:
        mean_sd = math.sqrt(var / n)

    centre = mean if variant in (2, 3) else 0.0
    sig_b = sigma if defined else sigma_upper
    bounds = (centre - Kt * sig_b, centre + Kt * sig_b)  # (17); variant 1: +-3 sigma~ / +-sqrt3 sigma~
    sig_c = sigma + K * sd if defined else sigma_upper
    bounds_c = (centre - Kt * sig_c, centre + Kt * sig_c)

    vdec = variance_criterion(var, reference, sigma_max, M)
    # direct criterion (5''')
    if defined:
        upper, lower = sigma + K * sd, sigma - K * sd
        vals = {"sigma": sigma, "sigma_sd": sd, "K": K, "upper": upper, "lower": lower,
                "sigma_max": sigma_max}
        if upper <= sigma_max:
            ddec = Decision("direct", "pass", f"sigma~ + {K:.3g} sd = {upper:.6g} <= sigma_max = {sigma_max:.6g} (5''')", vals)
        elif lower > sigma_max:
            ddec = Decision("direct", "fail", f"sigma~ - {K:.3g} sd = {lower:.6g} > sigma_max = {sigma_max:.6g} (5''')", vals)
        else:
            n_need, k_need = _needed(sigma, abs(sigma_max - sigma) / K, n, var_dx, reference, m)
            vals.update(n_needed=n_need, k_needed=k_need)
            ddec = Decision("direct", "undecided",
                            f"sigma_max = {sigma_max:.6g} lies within sigma~ +- {K:.3g} sd = "
                            f"[{lower:.6g}, {upper:.6g}]: " + _advice(n_need, k_need), vals)
        # the eps rule
        margin = abs(sigma_max / sigma - 1.0) / K
        evals = {"eps": eps, "threshold": margin}
        if eps <= margin:
            edec = Decision("eps", "pass" if sigma < sigma_max else "fail",
                            f"eps = {eps:.3g} <= |sigma_max/sigma~ - 1|/{K:.3g} = {margin:.3g}", evals)
        else:
            edec = Decision("eps", "undecided",
                            f"eps = {eps:.3g} > |sigma_max/sigma~ - 1|/{K:.3g} = {margin:.3g}: sigma~ is in "
                            "the dead zone sigma_max +- K sd; lengthen the test (n) or use a better "
                            "reference (k, eps_ref)", evals)
    else:
        vals = {"sigma_upper": sigma_upper, "sigma_max": sigma_max, "K": K}
        why = (f"D~_x = {var:.6g} <= sigma_ref^2 = {sr2:.6g}: sigma is not resolved by this reference "
               f"at this n; sigma <= {sigma_upper:.6g}")
        if sigma_upper <= sigma_max:
            ddec = Decision("direct", "pass", why + f" <= sigma_max = {sigma_max:.6g}", vals)
        else:
            ddec = Decision("direct", "undecided", why + f" > sigma_max = {sigma_max:.6g}: lengthen the test "
                            "or use a better-calibrated reference", vals)
        edec = Decision("eps", "undecided", why + ": eps is undefined", {"eps": math.nan})

    return Estimate(n=int(n), mean=float(mean), mean_sd=float(mean_sd), var=float(var),
                    sigma_ref=reference.sigma_ref, sigma_max=float(sigma_max), model=m.name,
                    variant=int(variant), P=float(P), K=K, defined=bool(defined), sigma=sigma,
                    var_dx=float(var_dx), var_dx_iid=float(var_dx_iid), sigma_sd=sd,
                    sigma_sd_iid=sd_iid, eps=eps, sigma_sd_floor=floor, n_max=n_max,
                    sigma_upper=sigma_upper, bounds=bounds, bounds_conservative=bounds_c,
                    variance_decision=vdec, direct_decision=ddec, eps_decision=edec,
                    verdict=ddec.decision)


def estimate_moments(moments, reference: Reference, sigma_max: float, **kw) -> Estimate:
    """:func:`estimate` from a :class:`headcheck.stats.Moments` summary (passes mu4 along)."""
    return estimate(moments.n, moments.var, reference, sigma_max, mean=moments.mean,
                    mu4=moments.mu4, **kw)


def bias_criterion(mean: float, mean_sd: float, bias_max: float, P: float = 0.997) -> Decision:
    """Optional norm on the bias: |mean| + K sd <= bias_max passes, |mean| - K sd > bias_max fails."""
    K = k_factor(P)
    vals = {"mean": mean, "mean_sd": mean_sd, "bias_max": bias_max, "K": K}
    if abs(mean) + K * mean_sd <= bias_max:
        return Decision("bias", "pass", f"|a| + {K:.3g} sd = {abs(mean) + K * mean_sd:.6g} <= {bias_max:.6g}", vals)
    if abs(mean) - K * mean_sd > bias_max:
        return Decision("bias", "fail", f"|a| - {K:.3g} sd = {abs(mean) - K * mean_sd:.6g} > {bias_max:.6g}", vals)
    return Decision("bias", "undecided", f"bias_max = {bias_max:.6g} lies within |a| +- {K:.3g} sd", vals)


def worst_bounds(bounds_list) -> tuple[float, float]:
    """The campaign's interval: the lowest lower and the highest upper bound over the runs (variant 3)."""
    b = [x for x in bounds_list if x is not None]
    return (min(lo for lo, _ in b), max(hi for _, hi in b))
