"""Homogeneity across runs: the paper's ergodicity check and the choice of variant 2 or 3.

Run means are compared with their correlation-aware sds; the run-to-run spread of D~_x with the
within-run uncertainty var_dx (between-run variation dominating is a reservation on the
campaign's verdict).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import HeadcheckError
from ._dist import chi2_sf
from ._run import DETECTION_ALPHA, asdict

__all__ = ["Homogeneity", "homogeneity", "BETWEEN_RUNS"]

#: The campaign-level reservation (issue 13): D~_x varies between runs beyond its uncertainty.
BETWEEN_RUNS = "between-run variation dominates"


@dataclass(frozen=True, repr=False)
class Homogeneity:
    """Run-to-run homogeneity (the paper's ergodicity check; choice of variant 2 or 3).

    means_equal / p_means : chi-square test of equal run means with each run's correlation-aware
    mean_sd. recommended_variant : 2 when the means are equal, else 3. var_consistent / p_var :
    chi-square test that the run-to-run spread of ln D~_x matches the within-run var_dx.
    between_run_dominates : not var_consistent. var_dx_between : sample variance of D~_x over
    the runs (the uncertainty of one run's D~_x including run-to-run variation), when dominant.
    spread_ratio : sd over runs of D~_x / rms within-run sd.
    reservations : short reasons that qualify the campaign's verdict: BETWEEN_RUNS when the
    between-run variation dominates.
    """

    m: int
    means_equal: bool
    p_means: float
    var_consistent: bool
    p_var: float
    recommended_variant: int
    between_run_dominates: bool
    var_dx_between: float | None
    mean_between_sd: float
    spread_ratio: float
    alpha: float
    warnings: tuple = ()
    reservations: tuple = ()

    def to_dict(self) -> dict:
        return asdict(self)

    def __repr__(self) -> str:
        return (f"Homogeneity(m={self.m}, variant {self.recommended_variant}, p_means="
                f"{self.p_means:.3g}, p_var={self.p_var:.3g})")


def homogeneity(runs, *, alpha=DETECTION_ALPHA) -> Homogeneity:
    """Are the runs alike? Means (variant 2 vs 3) and the spread of D~_x.

    Parameters
    ----------
    runs : sequence of objects or dicts with ``n, mean, mean_sd, var, var_dx`` (e.g.
        RunDiagnostics).
    alpha : level of both tests.

    Examples
    --------
    >>> runs = [dict(n=1000, mean=m, mean_sd=0.01, var=1.0, var_dx=0.002) for m in (0, 0.5)]
    >>> homogeneity(runs).recommended_variant
    3
    """
    def get(r, k):
        return float(r[k] if isinstance(r, dict) else getattr(r, k))

    m = len(runs)
    if m == 0:
        raise HeadcheckError("homogeneity needs at least one run")
    mu = np.array([get(r, "mean") for r in runs])
    ms = np.array([get(r, "mean_sd") for r in runs])
    v = np.array([get(r, "var") for r in runs])
    vd = np.array([get(r, "var_dx") for r in runs])
    if m < 2:
        return Homogeneity(1, True, float("nan"), True, float("nan"), 2, False, None,
                           float("nan"), float("nan"), float(alpha), (
            "Only one run: run-to-run homogeneity (ergodicity) cannot be checked, and variants 2 "
            "and 3 coincide; add runs on other days to check it.",))
    if np.any(ms <= 0) or np.any(vd <= 0) or np.any(v <= 0):
        raise HeadcheckError("homogeneity: mean_sd, var and var_dx must be positive")
    w = 1.0 / ms**2
    mw = np.sum(w * mu) / np.sum(w)
    p_means = float(chi2_sf(np.sum(w * (mu - mw) ** 2), m - 1))
    lv = np.log(v)
    wl = v * v / vd  # 1 / Var(ln D~) = D~^2 / D(D~)
    lw = np.sum(wl * lv) / np.sum(wl)
    p_var = float(chi2_sf(np.sum(wl * (lv - lw) ** 2), m - 1))
    means_equal = bool(p_means >= alpha)
    var_ok = bool(p_var >= alpha)
    vb = float(np.var(v, ddof=1))
    ratio = math.sqrt(vb / float(np.mean(vd)))
    warn = []
    if not means_equal:
        warn.append(
            f"Run means differ more than their correlation-aware errors allow (p = {p_means:.2g}): "
            f"the bias a changes from run to run, so use variant 3 (bounds per run, worst case).")
    if not var_ok:
        warn.append(
            f"D~_x varies from run to run {ratio:.3g} times more than each run's own uncertainty "
            f"(p = {p_var:.2g}): the uncertainty is dominated by between-run variation; use "
            f"var_dx_between = {vb:.4g} for one run's D(D~_x), or the campaign mean of D~_x.")
    if m < 4:
        warn.append(f"Only {m} runs: the run-to-run tests have little power; more runs on other "
                    f"days would make the choice of variant firmer.")
    return Homogeneity(
        m=m, means_equal=means_equal, p_means=p_means, var_consistent=var_ok, p_var=p_var,
        recommended_variant=2 if means_equal else 3, between_run_dominates=not var_ok,
        var_dx_between=None if var_ok else vb, mean_between_sd=float(np.std(mu, ddof=1)),
        spread_ratio=float(ratio), alpha=float(alpha), warnings=tuple(warn),
        reservations=() if var_ok else (BETWEEN_RUNS,))
