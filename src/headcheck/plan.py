"""Planning a comparison test: how accurate sigma~ will be, and what n, k, eps_ref it takes.

All in the paper's normalisation (section 1.1): ``k = sigma / sigma_ref``, ``eps_ref`` the
relative accuracy of sigma_ref, so ``D(sigma_ref^2) = 4 eps_ref^2 sigma_ref^4``, and n samples.
With the general form (beyond the paper; derivation in ``docs/models.md``)
``D(D~_x) = (2 D_x^2 + g_t sigma^4 + g_r sigma_ref^4) / n`` the relative accuracy
``eps = sqrt(D(sigma~)) / sigma`` of (10) is::

    eps^2 = (1/k^4) [ ((1 + k^2)^2 + (g_t k^4 + g_r)/2) / (2n) + eps_ref^2 ]

which is (12') for model (2) (g_t = g_r = 0) and the normalised (12a), (12b), (12c) otherwise.
As n -> inf eps tends to the floor (13), ``eps_ref / k^2``; as k -> inf to
``sqrt((1 + g_t/2) / (2n))`` (the paper's (2n)^-1/2 for model 2).

Everything is vectorised over numpy arrays (broadcasting) unless it says otherwise.
:func:`figure_data` returns the data of the paper's figures (no plotting here).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from . import risk as _risk
from .models import ErrorModel, get_model
from .jsonout import clean as _clean
from .stats import checks as _checks
from .stats.intervals import k_factor

__all__ = [
    "eps", "eps_floor", "eps_k_inf", "sigma_sd_lower_bound_rel", "n_max", "n_max_from_variances",
    "n_for_eps", "k_for_eps", "NForEps", "KForEps", "eps_ref_for_eps", "PlanSummary",
    "plan_summary", "PlanAnswers", "plan_answers", "Series", "Panel", "FigureData", "figure_data",
    "FIGURES",
]


def _model(model) -> ErrorModel:
    m = get_model(model)
    if m.empirical:
        raise ValueError("planning needs an a-priori error model (2, 2a, 2b, 2c); 'empirical' has "
                         "no kurtosis before the data exist")
    return m


def _check_array(name, v, *, low=0.0, low_open=True, allow_inf=False, high=1e50):
    return _checks.array(name, v, low=low, low_open=low_open, allow_inf=allow_inf, high=high)


def _nterm(k2, m: ErrorModel):
    """(1 + k^2)^2 + (g_t k^4 + g_r)/2: n D(D~_x) / (2 sigma_ref^4)."""
    return (1.0 + k2) ** 2 + 0.5 * (m.g_t * k2 * k2 + m.g_r)


def eps(k, eps_ref, n, model="2"):
    """Relative accuracy eps = sd(sigma~)/sigma of the estimate (10): (12') and its model variants.

    Examples
    --------
    >>> round(float(eps(1.5, 0.001, 1e6)), 6)     # table 2
    0.001114
    >>> round(float(eps(3.0, 0.3, 100)), 4)
    0.0853
    """
    m = _model(model)
    k2 = _check_array("k", k) ** 2
    e2 = _check_array("eps_ref", eps_ref, low_open=False) ** 2
    n = _check_array("n", n, low=1.0, low_open=True, allow_inf=True)
    # (12'), (12a)-(12c) normalised
    return np.sqrt((_nterm(k2, m) / (2.0 * n) + e2) / (k2 * k2))


def eps_floor(k, eps_ref):
    """The limit of eps as n -> inf, eps_ref / k^2: sqrt of the bound (13) over sigma (any model)."""
    return _check_array("eps_ref", eps_ref, low_open=False) / _check_array("k", k) ** 2


#: sd(sigma~)/sigma can never be below this, however long the test: sqrt((13)) / sigma.
sigma_sd_lower_bound_rel = eps_floor


def eps_k_inf(n, model="2"):
    """The limit of eps as k -> inf: sqrt((1 + g_t/2)/(2n)); (2n)^-1/2 for model (2)."""
    m = _model(model)
    return np.sqrt((1.0 + 0.5 * m.g_t) / (2.0 * _check_array("n", n, low=1.0, allow_inf=True)))


def n_max(k, eps_ref, model="2"):
    """(14), (14a)-(14c): the n at which the D(D~_x) term of (12) is 1/10 of the D(sigma_ref^2) term.

    ``n_max = 10 (2 D_x^2 + g_t sigma^4 + g_r sigma_ref^4) / D(sigma_ref^2)``; for model (2) this is
    ``20 D_x^2 / D(sigma_ref^2) = 5 (1 + k^2)^2 / eps_ref^2``. Beyond it a longer test gains
    little: eps is within 5% of its floor. inf when eps_ref = 0.
    """
    m = _model(model)
    k2 = _check_array("k", k) ** 2
    e2 = _check_array("eps_ref", eps_ref, low_open=False) ** 2
    # (14) in units of sigma_ref: n D(D~_x) = 2 nterm, D(sigma_ref^2) = 4 eps_ref^2
    return n_max_from_variances(2.0 * _nterm(k2, m), 4.0 * e2)


def n_max_from_variances(n_var_dx, var_sigma_ref2):
    """THE rule (14): n_max = 10 n D(D~_x) / D(sigma_ref^2) (inf when D(sigma_ref^2) = 0).

    ``n_var_dx`` is n times the D(D~_x) of the run (any model, iid or correlation-aware: it
    scales as 1/n). :func:`n_max` and ``method.estimate`` both use it. Vectorised.
    """
    nv = np.asarray(n_var_dx, dtype=float)
    vr = np.asarray(var_sigma_ref2, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        out = np.where(vr > 0, 10.0 * nv / np.where(vr > 0, vr, 1.0), np.inf)  # (14)
    return out if out.ndim else float(out)


@dataclass(frozen=True, repr=False)
class NForEps:
    """The n giving eps <= target at (k, eps_ref), or why none does."""

    possible: bool
    n: int | None
    n_exact: float
    target: float
    floor: float
    reason: str

    def to_dict(self) -> dict:
        return {f: _clean(getattr(self, f)) if f != "reason" else self.reason
                for f in self.__dataclass_fields__}

    def __repr__(self) -> str:
        return f"NForEps(n={self.n}, possible={self.possible}, floor={self.floor:.3g})"


def n_for_eps(target: float, k: float, eps_ref: float, model="2") -> NForEps:
    """Smallest n with eps(k, eps_ref, n) <= target (scalar).

    Impossible when the floor (13), eps_ref / k^2, is already >= target: then only a better
    reference (larger k or smaller eps_ref) helps.

    Examples
    --------
    >>> n_for_eps(0.02, 1.0, 0.01).n    # the paper: k = 1, eps_ref <= 0.01, n >= 1e4 -> eps < 0.02
    6667
    >>> n_for_eps(0.1, 1.0, 0.3).possible
    False
    """
    m = _model(model)
    target = _checks.positive("target", target)
    k = _checks.positive("k", k)
    eps_ref = _checks.non_negative("eps_ref", eps_ref)
    k2 = k * k
    floor = eps_ref / k2
    room = k2 * k2 * target * target - eps_ref * eps_ref
    if room <= 0:
        return NForEps(False, None, math.inf, float(target), float(floor),
                       f"the floor (13) eps_ref/k^2 = {floor:.4g} is not below the target "
                       f"{target:.4g}: no n suffices; use a larger k or a smaller eps_ref")
    nx = float(_nterm(k2, m)) / (2.0 * room)  # (12') solved for n
    n = max(2, math.ceil(nx * (1 - 1e-12)))
    return NForEps(True, n, nx, float(target), float(floor), "ok")


@dataclass(frozen=True, repr=False)
class KForEps:
    """The smallest k = sigma/sigma_ref giving eps <= target at (n, eps_ref), or why none does."""

    possible: bool
    k: float
    target: float
    limit: float
    reason: str

    def to_dict(self) -> dict:
        return {f: _clean(getattr(self, f)) if f != "reason" else self.reason
                for f in self.__dataclass_fields__}

    def __repr__(self) -> str:
        return f"KForEps(k={self.k:.4g}, possible={self.possible})"


def k_for_eps(target: float, n: float, eps_ref: float, model="2") -> KForEps:
    """Smallest k with eps(k, eps_ref, n) <= target (scalar, closed form).

    With u = 1/k^2, eps^2 = a u^2 + b u + c, a = (1 + g_r/2)/(2n) + eps_ref^2, b = 1/n,
    c = (1 + g_t/2)/(2n): a quadratic with positive coefficients, so eps falls monotonically with
    k towards sqrt(c); impossible when target <= sqrt(c) (only a longer test helps).

    Examples
    --------
    >>> round(k_for_eps(0.1, 100, 0.001).k, 3)
    1.554
    """
    m = _model(model)
    target = _checks.positive("target", target)
    n = _checks.positive("n", n)
    eps_ref = _checks.non_negative("eps_ref", eps_ref)
    a = (1.0 + 0.5 * m.g_r) / (2.0 * n) + eps_ref * eps_ref
    b = 1.0 / n
    c = (1.0 + 0.5 * m.g_t) / (2.0 * n)
    limit = math.sqrt(c)
    t2 = target * target
    if t2 <= c:
        return KForEps(False, math.inf, float(target), limit,
                       f"eps cannot go below sqrt((1 + g_t/2)/(2n)) = {limit:.4g} at n = {n:g} "
                       "whatever the reference; lengthen the test")
    u = 2.0 * (t2 - c) / (b + math.sqrt(b * b + 4.0 * a * (t2 - c)))  # stable root of a u^2 + b u + c = t2
    return KForEps(True, 1.0 / math.sqrt(u), float(target), limit, "ok")


@dataclass(frozen=True, repr=False)
class PlanSummary:
    """What a planned test (k, eps_ref, n, model) gives. ``to_dict()`` is the CLI's ``plan --json``."""

    k: float
    eps_ref: float
    n: float
    model: str
    eps: float
    n_max: float
    sigma_sd_lower_bound_rel: float
    eps_k_inf: float
    eps_n_part: float
    eps_ref_part: float

    def to_dict(self) -> dict:
        d = {f: _clean(getattr(self, f)) for f in self.__dataclass_fields__}
        d["model"] = self.model
        return d

    def __repr__(self) -> str:
        return (f"PlanSummary(k={self.k:g}, eps_ref={self.eps_ref:g}, n={self.n:g}, model={self.model}: "
                f"eps={self.eps:.4g}, n_max={self.n_max:.4g}, floor={self.sigma_sd_lower_bound_rel:.4g})")


def plan_summary(k: float, eps_ref: float, n: float, model="2") -> PlanSummary:
    """eps (12'), n_max (14) and the floor (13) of a planned test.

    ``eps_n_part`` and ``eps_ref_part`` split eps^2 into its two terms (the n term and the
    reference term), as square roots, so their ratio shows which one to improve.

    Examples
    --------
    >>> s = plan_summary(1.5, 0.001, 1e6)
    >>> round(s.eps, 6), round(s.sigma_sd_lower_bound_rel, 6)
    (0.001114, 0.000444)
    """
    m = _model(model)
    k = _checks.positive("k", k)
    eps_ref = _checks.non_negative("eps_ref", eps_ref)
    n = _checks.number("n", n, low=2.0)
    k2 = k * k
    return PlanSummary(
        k=float(k), eps_ref=float(eps_ref), n=float(n), model=m.name,
        eps=float(eps(k, eps_ref, n, m)), n_max=float(n_max(k, eps_ref, m)),
        sigma_sd_lower_bound_rel=float(eps_floor(k, eps_ref)), eps_k_inf=float(eps_k_inf(n, m)),
        eps_n_part=math.sqrt(float(_nterm(k2, m)) / (2.0 * n)) / k2,
        eps_ref_part=eps_ref / k2)


def eps_ref_for_eps(target: float, k: float, n: float, model="2") -> float | None:
    """Largest eps_ref giving eps <= target at (k, n), from (12'); None if no reference does.

    eps^2 = eps_n^2 + eps_ref^2 / k^4, with eps_n = eps(k, 0, n) the n term of (12').

    Examples
    --------
    >>> round(eps_ref_for_eps(0.01, 1.5, 1e6), 5)  # 2.25 sqrt(0.01^2 - (3.25 / 2.25)^2 / 2e6)
    0.02238
    """
    target = _checks.positive("target", target)
    k = _checks.positive("k", k)
    n = _checks.number("n", n, low=2.0)
    e0 = float(eps(k, 0.0, n, model))
    if not target > e0:
        return None
    return k * k * math.sqrt(target * target - e0 * e0)  # (12') solved for eps_ref


@dataclass(frozen=True, repr=False)
class PlanAnswers:
    """What a planned test gives, and what it would need for a target eps.

    ``to_dict()`` is the plan page's / ``plan --json`` dict (alpha_* only when mu >= 1, beta_*
    only when mu <= 1).
    """

    k: float
    eps_ref: float
    n: float
    mu: float | None
    M: float
    model: str
    target_eps: float
    target_from: str
    summary: PlanSummary
    n_for_eps: NForEps
    k_for_eps: KForEps
    eps_ref_for_eps: float | None
    alpha_paper: float | None = None
    alpha_exact: float | None = None
    beta_paper: float | None = None
    beta_exact: float | None = None

    def to_dict(self) -> dict:
        out = {"k": self.k, "eps_ref": self.eps_ref, "n": self.n, "mu": self.mu, "M": self.M,
               "model": self.model, "target_eps": self.target_eps, "target_from": self.target_from,
               "summary": self.summary.to_dict(), "n_for_eps": self.n_for_eps.to_dict(),
               "k_for_eps": self.k_for_eps.to_dict(), "eps_ref_for_eps": self.eps_ref_for_eps}
        if self.mu is not None and self.mu >= 1.0:
            out["alpha_paper"], out["alpha_exact"] = self.alpha_paper, self.alpha_exact
        if self.mu is not None and self.mu <= 1.0:
            out["beta_paper"], out["beta_exact"] = self.beta_paper, self.beta_exact
        return _clean(out)

    def __repr__(self) -> str:
        return (f"PlanAnswers(k={self.k:g}, eps_ref={self.eps_ref:g}, n={self.n:g}: eps="
                f"{self.summary.eps:.4g}, target {self.target_eps:.3g} ({self.target_from}), "
                f"n_for_eps={self.n_for_eps.n})")


def plan_answers(*, k, eps_ref, n, mu=None, M=1.0, model="2", target_eps=None, K=None) -> PlanAnswers:
    """What a planned test gives, and what it would need for a target eps.

    The target is `target_eps`, else |mu - 1| / K (the largest eps that still decides when
    sigma_max / sigma = mu; K = K(0.997) = 3 by default), else 0.05.
    """
    k = _checks.positive("k", k)
    eps_ref = _checks.non_negative("eps_ref", eps_ref)
    n = _checks.number("n", n, low=2.0)
    M = _checks.fraction("M", M)
    if mu is not None:
        mu = _checks.positive("mu", mu)
    K = k_factor(0.997) if K is None else _checks.positive("K", K)
    m = _model(model)
    if target_eps is None:
        decides = mu is not None and mu != 1.0
        target_eps = abs(mu - 1.0) / K if decides else 0.05
        target_from = "mu" if decides else "default"
    else:
        target_eps = _checks.positive("target_eps", target_eps)
        target_from = "given"
    kw = {}
    if mu is not None:
        if mu >= 1.0:
            kw.update(alpha_paper=float(_risk.alpha_paper(n, k, mu)),
                      alpha_exact=float(_risk.alpha_exact(n, k, mu)))
        if mu <= 1.0:
            kw.update(beta_paper=float(_risk.beta_paper(n, k, mu, M)),
                      beta_exact=float(_risk.beta_exact(n, k, mu, M)))
    return PlanAnswers(float(k), float(eps_ref), float(n), mu, float(M), str(model), float(target_eps),
                       target_from, plan_summary(k, eps_ref, n, m), n_for_eps(target_eps, k, eps_ref, m),
                       k_for_eps(target_eps, n, eps_ref, m), eps_ref_for_eps(target_eps, k, n, m), **kw)


# ----------------------------------------------------------------------------------------------
# Figure data

@dataclass(frozen=True)
class Series:
    """One curve: label, the parameters that distinguish it, y over the panel's x."""

    label: str
    params: dict
    y: np.ndarray

    def to_dict(self) -> dict:
        return {"label": self.label, "params": {k: _clean(v) if not isinstance(v, str) else v
                                                for k, v in self.params.items()},
                "y": [_clean(v) for v in np.asarray(self.y, dtype=float)]}


@dataclass(frozen=True)
class Panel:
    """One panel of a figure: its title, fixed parameters, x and curves."""

    title: str
    params: dict
    x: np.ndarray
    series: tuple[Series, ...]

    def to_dict(self) -> dict:
        return {"title": self.title, "params": {k: _clean(v) if not isinstance(v, str) else v
                                                for k, v in self.params.items()},
                "x": [_clean(v) for v in np.asarray(self.x, dtype=float)],
                "series": [s.to_dict() for s in self.series]}


@dataclass(frozen=True, repr=False)
class FigureData:
    """The data of one of the paper's figures; ``figures.py`` plots it."""

    name: str
    caption: str
    x_name: str
    y_name: str
    x_log: bool
    y_log: bool
    panels: tuple[Panel, ...] = field(default_factory=tuple)

    def to_dict(self) -> dict:
        return {"name": self.name, "caption": self.caption, "x_name": self.x_name,
                "y_name": self.y_name, "x_log": self.x_log, "y_log": self.y_log,
                "panels": [p.to_dict() for p in self.panels]}

    def __repr__(self) -> str:
        return f"FigureData({self.name}: {len(self.panels)} panel(s), {self.caption[:50]}...)"


FIGURES = ("eps_k", "eps_eps_ref", "alpha_k", "beta_k")


def figure_data(name: str, *, ns=(1e6, 1e4, 1e2), eps_refs=(0.001, 0.01, 0.1, 0.3),
                ks_curves=(1.0, 1.5, 2.0, 3.0, 5.0), k=None, eps_ref_grid=None, n_risk=100,
                mus_alpha=(1.2, 1.5, 2.0), mus_beta=(0.5, 0.7, 0.9, 1.0), M_beta=0.5,
                model="2") -> FigureData:
    """Data of the paper's figures.

    ``"eps_k"``        section 1.1 Fig. 1 (left curves): eps(k) for several eps_ref, one panel per n
                       (a) 1e6, (b) 1e4, (c) 1e2.
    ``"eps_eps_ref"``  section 1.1 Fig. 1 (right curves): eps(eps_ref) for several k, per n.
    ``"alpha_k"``      risk Fig. 1: supplier's risk alpha(k) for mu = 1.2, 1.5, 2 at n = 100;
                       the paper's (7) and the exact chi2 value as separate series.
    ``"beta_k"``       risk Fig. 2: consumer's risk beta(k) for mu = 0.5, 0.7, 0.9, 1 at M = 0.5,
                       n = 100; (9) and exact.

    The paper does not print its axes' ranges; the default k grid is 0.25..5 (log spaced), the
    eps_ref grid 1e-4..0.5. The exact series are model (2) only.
    """
    m = _model(model)
    kk = np.geomspace(0.25, 5.0, 200) if k is None else np.asarray(k, dtype=float)
    if name == "eps_k":
        panels = tuple(
            Panel(f"n = {n:.0e}", {"n": n}, kk,
                  tuple(Series(f"eps_ref = {e:g}", {"eps_ref": e}, eps(kk, e, n, m)) for e in eps_refs))
            for n in ns)
        return FigureData(name, "eps(k) of the estimate (10) for several eps_ref, (12') "
                          f"[model {m.name}]", "k = sigma/sigma_ref", "eps", True, True, panels)
    if name == "eps_eps_ref":
        eg = np.geomspace(1e-4, 0.5, 200) if eps_ref_grid is None else np.asarray(eps_ref_grid, float)
        panels = tuple(
            Panel(f"n = {n:.0e}", {"n": n}, eg,
                  tuple(Series(f"k = {kc:g}", {"k": kc}, eps(kc, eg, n, m)) for kc in ks_curves))
            for n in ns)
        return FigureData(name, "eps(eps_ref) of the estimate (10) for several k, (12') "
                          f"[model {m.name}]", "eps_ref", "eps", True, True, panels)
    if name == "alpha_k":
        series = []
        for mu in mus_alpha:
            series.append(Series(f"mu = {mu:g} (7)", {"mu": mu, "kind": "paper"},
                                 _risk.alpha_paper(n_risk, kk, mu)))
            series.append(Series(f"mu = {mu:g} exact", {"mu": mu, "kind": "exact"},
                                 _risk.alpha_exact(n_risk, kk, mu)))
        return FigureData(name, f"supplier's risk alpha(k), n = {n_risk:g}", "k = sigma/sigma_ref",
                          "alpha", True, True, (Panel(f"n = {n_risk:g}", {"n": n_risk}, kk, tuple(series)),))
    if name == "beta_k":
        series = []
        for mu in mus_beta:
            series.append(Series(f"mu = {mu:g} (9)", {"mu": mu, "kind": "paper"},
                                 _risk.beta_paper(n_risk, kk, mu, M_beta)))
            series.append(Series(f"mu = {mu:g} exact", {"mu": mu, "kind": "exact"},
                                 _risk.beta_exact(n_risk, kk, mu, M_beta)))
        return FigureData(name, f"consumer's risk beta(k), n = {n_risk:g}, M = {M_beta:g}",
                          "k = sigma/sigma_ref", "beta", True, True,
                          (Panel(f"n = {n_risk:g}, M = {M_beta:g}", {"n": n_risk, "M": M_beta}, kk,
                                 tuple(series)),))
    raise ValueError(f"unknown figure {name!r}; use one of {', '.join(FIGURES)}")
