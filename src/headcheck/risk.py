"""Risks of the variance criterion (5'), (5''): the supplier's alpha and the consumer's beta.

Notation (the paper's): n samples, ``k = sigma / sigma_ref``, ``mu = sigma_max / sigma``, and the
reference's norm is taken equal to its actual sd (``sigma_ref,max = sigma_ref``, the paper's
normalisation), so in units of sigma_ref: ``sigma = k``, ``D_x = 1 + k^2``, ``sigma_max = mu k``.

* supplier's risk (reject a good unit, mu >= 1), (6):
  ``alpha = P(D~_x > sigma_max^2 + sigma_ref,max^2) = P(D~_x / D_x > r_a)``,
  ``r_a = (k^2 mu^2 + 1) / (k^2 + 1)``;
* consumer's risk (accept a bad unit, mu <= 1), (8):
  ``beta = P(0 <= D~_x <= sigma_max^2 + M^2 sigma_ref,max^2) = P(D~_x / D_x <= r_b)``,
  ``r_b = (k^2 mu^2 + M^2) / (k^2 + 1)``.

Three ways to evaluate them:

``paper``   the paper's (7), (9): D~_x taken normal with variance 2 D_x^2 / n.
``approx``  the same normal approximation with the variance of D~_x from the general form
            (beyond the paper) ``(2 D_x^2 + g_t sigma^4 + g_r sigma_ref^4) / n``; equal to
            ``paper`` for model (2), kurtosis-corrected for (2a), (2b), (2c).
``exact``   model (2) only: ``(n - 1) D~_x / D_x ~ chi2(n - 1)`` exactly (beyond the paper).
``mc``      Monte Carlo from drawn error samples of the model's laws, with its standard error.

The inverse question (smallest n for target risks) is :func:`n_for_risks`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import special, stats

from .models import ErrorModel, get_model

__all__ = [
    "alpha_paper", "beta_paper", "alpha_approx", "beta_approx", "alpha_exact", "beta_exact",
    "var_dx_rel", "draw_errors", "sample_var_dx", "risk_monte_carlo", "RiskValue", "Risk",
    "risks", "RiskSampleSize", "n_for_risks", "ratio_alpha", "ratio_beta",
]


def _nan_none(v):
    if v is None:
        return None
    v = float(v)
    return None if math.isnan(v) else v


def _model(model) -> ErrorModel:
    m = get_model(model)
    if m.empirical:
        raise ValueError("risks need an a-priori error model (2, 2a, 2b, 2c); 'empirical' has none")
    return m


def ratio_alpha(k, mu):
    """r_a = (k^2 mu^2 + 1)/(k^2 + 1): the reject threshold of (5') over D_x."""
    k2 = np.asarray(k, dtype=float) ** 2
    return (k2 * np.asarray(mu, dtype=float) ** 2 + 1.0) / (k2 + 1.0)


def ratio_beta(k, mu, M=1.0):
    """r_b = (k^2 mu^2 + M^2)/(k^2 + 1): the accept threshold of (5'') over D_x."""
    k2 = np.asarray(k, dtype=float) ** 2
    return (k2 * np.asarray(mu, dtype=float) ** 2 + np.asarray(M, dtype=float) ** 2) / (k2 + 1.0)


def alpha_paper(n, k, mu):
    """The paper's supplier's risk (7), vectorised.

    Examples
    --------
    >>> round(float(alpha_paper(100, 1.0, 1.2)), 4)   # erfc(1.1) / 2
    0.0599
    """
    n = np.asarray(n, dtype=float)
    k2 = np.asarray(k, dtype=float) ** 2
    mu = np.asarray(mu, dtype=float)
    # (7): 1/2 - 1/2 erf(t), written as erfc(t)/2 to keep the small tail
    return 0.5 * special.erfc(np.sqrt(n) * k2 * (mu**2 - 1.0) / (2.0 * (k2 + 1.0)))


def beta_paper(n, k, mu, M=1.0):
    """The paper's consumer's risk (9), vectorised."""
    n = np.asarray(n, dtype=float)
    k2 = np.asarray(k, dtype=float) ** 2
    mu = np.asarray(mu, dtype=float)
    M = np.asarray(M, dtype=float)
    a = np.sqrt(n) / 2.0 * ((k2 * mu**2 + M**2) / (k2 + 1.0) - 1.0)
    # (9): erf(a)/2 + erf(sqrt(n)/2)/2, written with erfc to keep the small tail
    return 0.5 * special.erfc(-a) - 0.5 * special.erfc(np.sqrt(n) / 2.0)


def var_dx_rel(n, k, model="2"):
    """D(D~_x) / D_x^2 from the general form (beyond the paper):

    ``(2 D_x^2 + g_t sigma^4 + g_r sigma_ref^4) / (n D_x^2)`` with sigma = k, sigma_ref = 1.
    """
    m = _model(model)
    k2 = np.asarray(k, dtype=float) ** 2
    dx = 1.0 + k2
    # (15) with mu4 - mu2^2 = 2 D_x^2 + g_t sigma^4 + g_r sigma_ref^4
    return (2.0 * dx**2 + m.g_t * k2**2 + m.g_r) / (np.asarray(n, dtype=float) * dx**2)


def alpha_approx(n, k, mu, model="2"):
    """Supplier's risk from the normal approximation with the model's D(D~_x).

    Equals :func:`alpha_paper` for model (2).
    """
    s = np.sqrt(var_dx_rel(n, k, model))
    return stats.norm.sf((ratio_alpha(k, mu) - 1.0) / s)


def beta_approx(n, k, mu, M=1.0, model="2"):
    """Consumer's risk P(0 <= D~_x <= T_b) from the normal approximation with the model's D(D~_x)."""
    s = np.sqrt(var_dx_rel(n, k, model))
    return stats.norm.cdf((ratio_beta(k, mu, M) - 1.0) / s) - stats.norm.cdf(-1.0 / s)


def alpha_exact(n, k, mu):
    """Exact supplier's risk under model (2): chi2(n-1).sf((n-1) r_a) (beyond the paper)."""
    df = np.asarray(n, dtype=float) - 1.0
    return stats.chi2.sf(df * ratio_alpha(k, mu), df)


def beta_exact(n, k, mu, M=1.0):
    """Exact consumer's risk under model (2): chi2(n-1).cdf((n-1) r_b) (beyond the paper)."""
    df = np.asarray(n, dtype=float) - 1.0
    return stats.chi2.cdf(df * ratio_beta(k, mu, M), df)


# ----------------------------------------------------------------------------------------------
# Monte Carlo

def draw_errors(law: str, sd: float, size, rng: np.random.Generator) -> np.ndarray:
    """Zero-mean errors of one law with sd `sd`: normal, or uniform U(-sqrt(3) sd, sqrt(3) sd)."""
    if law == "normal":
        return sd * rng.standard_normal(size)
    if law == "uniform":
        a = math.sqrt(3.0) * sd
        return rng.uniform(-a, a, size)
    raise ValueError(f"unknown law {law!r}; use normal or uniform")


def sample_var_dx(n: int, sigma: float, sigma_ref: float, model, size: int,
                  rng: np.random.Generator, *, chunk_elems: int = 4_000_000) -> np.ndarray:
    """`size` independent sample variances (4) of n differences x = xi - xi_ref, drawn per model.

    The errors are drawn (not the law of D~_x), in chunks of about `chunk_elems` values, and each
    row is reduced to its sums S1 = sum x, S2 = sum x^2: ``D~_x = (S2 - S1^2/n) / (n - 1)``
    (after centring on the known zero mean, which keeps the subtraction well conditioned).
    Cost is ``size * n`` draws of each error.
    """
    m = _model(model)
    n = int(n)
    if n < 2:
        raise ValueError(f"n must be >= 2, got {n}")
    rows = max(1, chunk_elems // n)
    out = np.empty(int(size))
    for start in range(0, int(size), rows):
        r = min(rows, int(size) - start)
        x = draw_errors(m.tested_law, sigma, (r, n), rng)
        x -= draw_errors(m.reference_law, sigma_ref, (r, n), rng)
        s1 = x.sum(axis=1)
        s2 = np.einsum("ij,ij->i", x, x)
        out[start:start + r] = (s2 - s1 * s1 / n) / (n - 1)  # (4)
    return out


@dataclass(frozen=True)
class MonteCarloRisk:
    """Monte Carlo risks: fractions of `size` drawn D~_x beyond the thresholds, with SEs."""

    alpha: float
    alpha_se: float
    beta: float
    beta_se: float
    size: int

    def to_dict(self) -> dict:
        return {k: _nan_none(getattr(self, k)) for k in ("alpha", "alpha_se", "beta", "beta_se")} | {
            "size": self.size}


def risk_monte_carlo(n: int, k: float, mu: float, M: float = 1.0, model="2", *,
                     rng: np.random.Generator, size: int = 20_000) -> MonteCarloRisk:
    """Monte Carlo estimate of alpha (P(D~_x > T_a)) and beta (P(D~_x <= T_b)) at one (n, k, mu).

    Errors drawn per model with sigma = k, sigma_ref = 1; standard error sqrt(p(1-p)/size).
    Both fractions are returned whatever mu is (alpha is the supplier's risk only for mu >= 1,
    beta the consumer's only for mu <= 1).
    """
    d = sample_var_dx(n, k, 1.0, model, size, rng)
    ta = (k * mu) ** 2 + 1.0
    tb = (k * mu) ** 2 + M**2
    a = float(np.mean(d > ta))
    b = float(np.mean((d >= 0) & (d <= tb)))
    return MonteCarloRisk(a, math.sqrt(a * (1 - a) / size), b, math.sqrt(b * (1 - b) / size), size)


# ----------------------------------------------------------------------------------------------
# Result objects

@dataclass(frozen=True)
class RiskValue:
    """One risk evaluated several ways (NaN where not available)."""

    paper: float
    approx: float
    exact: float = math.nan
    mc: float = math.nan
    mc_se: float = math.nan

    def to_dict(self) -> dict:
        return {"paper": _nan_none(self.paper), "exact": _nan_none(self.exact),
                "approx": _nan_none(self.approx), "mc": _nan_none(self.mc),
                "mc_se": _nan_none(self.mc_se)}

    def __repr__(self) -> str:
        return f"RiskValue(paper={self.paper:.4g}, exact={self.exact:.4g}, approx={self.approx:.4g})"


@dataclass(frozen=True)
class Risk:
    """Risks of the variance criterion at one (n, k, mu, M, model).

    ``alpha`` is present when mu >= 1 (a good unit), ``beta`` when mu <= 1 (a bad unit); both at
    mu = 1. ``to_dict()`` gives ``{"alpha": {"paper", "exact", ...} or None, "beta": ..., "inputs"}``.
    """

    n: int
    k: float
    mu: float
    M: float
    model: str
    alpha: RiskValue | None
    beta: RiskValue | None

    def to_dict(self) -> dict:
        return {
            "alpha": self.alpha.to_dict() if self.alpha else None,
            "beta": self.beta.to_dict() if self.beta else None,
            "inputs": {"n": self.n, "k": self.k, "mu": self.mu, "M": self.M, "model": self.model},
        }

    def __repr__(self) -> str:
        return (f"Risk(n={self.n}, k={self.k:g}, mu={self.mu:g}, M={self.M:g}, model={self.model}, "
                f"alpha={self.alpha!r}, beta={self.beta!r})")


def risks(n: int, k: float, mu: float, M: float = 1.0, model="2", *,
          rng: np.random.Generator | None = None, mc_size: int = 20_000) -> Risk:
    """Supplier's (mu >= 1) and consumer's (mu <= 1) risks of the variance criterion.

    Parameters
    ----------
    n : int
        Number of samples (>= 2).
    k : float
        sigma / sigma_ref (> 0).
    mu : float
        sigma_max / sigma (> 0).
    M : float
        Dead-zone factor of (5''), inf(sigma_ref / sigma_ref,max), 0 < M <= 1 normally.
    model : str
        "2", "2a", "2b" or "2c". ``exact`` is available for model 2 only.
    rng : numpy Generator, optional
        If given, a Monte Carlo estimate of `mc_size` drawn samples is added.

    Examples
    --------
    >>> r = risks(100, 1.5, 1.2)
    >>> r.beta is None, round(r.alpha.exact, 3)
    (True, 0.023)
    """
    m = _model(model)
    if not (n >= 2 and k > 0 and mu > 0 and M > 0):
        raise ValueError(f"need n >= 2, k > 0, mu > 0, M > 0; got n={n}, k={k}, mu={mu}, M={M}")
    mc = risk_monte_carlo(n, k, mu, M, m, rng=rng, size=mc_size) if rng is not None else None
    normal = m.name == "2"
    alpha = beta = None
    if mu >= 1:
        alpha = RiskValue(
            paper=float(alpha_paper(n, k, mu)), approx=float(alpha_approx(n, k, mu, m)),
            exact=float(alpha_exact(n, k, mu)) if normal else math.nan,
            mc=mc.alpha if mc else math.nan, mc_se=mc.alpha_se if mc else math.nan)
    if mu <= 1:
        beta = RiskValue(
            paper=float(beta_paper(n, k, mu, M)), approx=float(beta_approx(n, k, mu, M, m)),
            exact=float(beta_exact(n, k, mu, M)) if normal else math.nan,
            mc=mc.beta if mc else math.nan, mc_se=mc.beta_se if mc else math.nan)
    return Risk(int(n), float(k), float(mu), float(M), m.name, alpha, beta)


# ----------------------------------------------------------------------------------------------
# Inverse: sample size for target risks

@dataclass(frozen=True)
class RiskSampleSize:
    """Smallest n meeting the risk targets (None where a target cannot be met at any n)."""

    n: int | None
    n_alpha: int | None
    n_beta: int | None
    feasible: bool
    reason: str
    k: float
    mu: float
    k_beta: float | None
    mu_beta: float | None
    M: float
    method: str

    def to_dict(self) -> dict:
        return {f: getattr(self, f) for f in self.__dataclass_fields__}

    def __repr__(self) -> str:
        return f"RiskSampleSize(n={self.n}, n_alpha={self.n_alpha}, n_beta={self.n_beta}, {self.reason})"


def _smallest_n(f, target: float, n_cap: float) -> int | None:
    """Smallest integer n >= 2 with f(n') <= target for every n' >= n (f smooth in n).

    f is evaluated on a log grid up to the first grid point where it is below target and stays
    below up to the cap; the last crossing is then bisected on integers.
    """
    grid = np.unique(np.round(np.geomspace(2, n_cap, 1200)).astype(np.int64))
    vals = np.asarray(f(grid.astype(float)), dtype=float)
    bad = np.nonzero(vals > target)[0]
    if bad.size == 0:
        return 2
    last = bad[-1]
    if last == grid.size - 1:
        return None
    lo, hi = int(grid[last]), int(grid[last + 1])  # f(lo) > target >= f(hi)
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if float(f(float(mid))) > target:
            lo = mid
        else:
            hi = mid
    return hi


def n_for_risks(alpha: float | None, beta: float | None, k: float, mu: float, *,
                mu_beta: float | None = None, k_beta: float | None = None, M: float = 1.0,
                model="2", n_cap: float = 1e12) -> RiskSampleSize:
    """Smallest n with supplier's risk <= `alpha` (at k, mu >= 1) and consumer's risk <= `beta`.

    The consumer's risk is evaluated for a bad unit with ``mu_beta <= 1``; its k defaults to the
    same norm and reference, ``k_beta = k mu / mu_beta`` (sigma_max / sigma_ref = k mu is fixed).
    Model (2) uses the exact chi2 law; the other models the kurtosis-corrected normal
    approximation. "Smallest n" is the smallest n from which on the risk stays below target.

    Examples
    --------
    >>> s = n_for_risks(0.05, 0.05, k=1.5, mu=1.2, mu_beta=0.8, M=0.9)
    >>> s.feasible, s.n == max(s.n_alpha, s.n_beta)
    (True, True)
    """
    m = _model(model)
    normal = m.name == "2"
    method = "exact chi2" if normal else "kurtosis-corrected normal approximation"
    reasons = []
    n_a = n_b = None
    kb = None
    if alpha is not None:
        if mu < 1:
            raise ValueError(f"the supplier's risk needs mu >= 1, got mu={mu}")
        fa = (lambda nn: alpha_exact(nn, k, mu)) if normal else (lambda nn: alpha_approx(nn, k, mu, m))
        n_a = _smallest_n(fa, alpha, n_cap)
        if n_a is None:
            reasons.append(f"alpha <= {alpha:g} unreachable (r_a = {float(ratio_alpha(k, mu)):.4g}; "
                           "needs mu > 1)")
    if beta is not None:
        if mu_beta is None:
            raise ValueError("give mu_beta (<= 1) for the consumer's risk")
        if mu_beta > 1:
            raise ValueError(f"the consumer's risk needs mu_beta <= 1, got {mu_beta}")
        kb = float(k_beta) if k_beta is not None else k * mu / mu_beta
        fb = ((lambda nn: beta_exact(nn, kb, mu_beta, M)) if normal
              else (lambda nn: beta_approx(nn, kb, mu_beta, M, m)))
        n_b = _smallest_n(fb, beta, n_cap)
        if n_b is None:
            reasons.append(f"beta <= {beta:g} unreachable (r_b = {float(ratio_beta(kb, mu_beta, M)):.4g};"
                           " needs k'^2 mu'^2 + M^2 < k'^2 + 1)")
    feasible = not reasons
    ns = [v for v in (n_a, n_b) if v is not None]
    n = max(ns) if feasible and ns else None
    return RiskSampleSize(n, n_a, n_b, feasible, "; ".join(reasons) or "ok", float(k), float(mu),
                          kb, None if mu_beta is None else float(mu_beta), float(M), method)
