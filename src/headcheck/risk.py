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
``mc``      Monte Carlo with its standard error, bounded in time and memory: error samples of
            the model's laws are drawn (in chunks) while size x n fits the draw budget; beyond it
            model (2) draws D~_x from its exact chi2 law and the other models from the normal
            law of the sums (sum x, sum x^2) (CLT, exact first two moments). The result names
            its method, its size and the number of draws.

Beside the paper's beta (the reference at its norm, sigma_ref = sigma_ref,max), ``beta_at_M`` is
the consumer's risk with the reference at the bottom of its stated range, sigma_ref =
M sigma_ref,max: there D_x = sigma^2 + M^2 sigma_ref,max^2 and ``r = (k^2 mu^2 + M^2) / (k^2 +
M^2)`` (k = sigma / sigma_ref,max). The dead zone M opens is paid for there (n = 100, k = 1,
mu = 0.9, M = 0.5: beta 3.3e-5 at the norm, 0.140 at M).

The inverse question (smallest n for target risks) is :func:`n_for_risks`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ._lazy import special
from .jsonout import clean as _clean
from .models import ErrorModel, get_model
from .stats import checks as _checks

# scipy.stats costs ~0.9 s to import: the tails via scipy.special's functions (headcheck._lazy.special)

__all__ = [
    "sample_var_dx_bounded", "alpha_paper", "beta_paper", "alpha_approx", "beta_approx", "alpha_exact", "beta_exact",
    "ratio_beta_at_M", "beta_paper_at_M", "beta_approx_at_M", "beta_exact_at_M",
    "var_dx_rel", "draw_errors", "sample_var_dx", "MAX_DRAWS", "MonteCarloRisk",
    "risk_monte_carlo", "RiskValue", "Risk", "risks", "RiskSampleSize", "n_for_risks",
    "ratio_alpha", "ratio_beta",
]

#: Default budget of error draws of one Monte Carlo risk (about 1-3 s and <= 100 MB).
MAX_DRAWS = 50_000_000


def _norm_sf(z):
    """P(N(0, 1) > z) (scipy.stats.norm.sf)."""
    return special.ndtr(-np.asarray(z))


def _model(model) -> ErrorModel:
    m = get_model(model)
    if m.empirical:
        raise ValueError("risks need an a-priori error model (2, 2a, 2b, 2c); 'empirical' has none")
    return m


def _arrays(n, k, mu):
    """(n, k^2, mu) as checked arrays: n >= 2, 0 < k, mu <= 1e50."""
    n = _checks.array("n", n, low=2.0, low_open=False, high=1e300, allow_inf=True)
    return n, _checks.array("k", k) ** 2, _checks.array("mu", mu)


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
    n, k2, mu = _arrays(n, k, mu)
    # (7): 1/2 - 1/2 erf(t), written as erfc(t)/2 to keep the small tail
    return 0.5 * special.erfc(np.sqrt(n) * k2 * (mu**2 - 1.0) / (2.0 * (k2 + 1.0)))


def beta_paper(n, k, mu, M=1.0):
    """The paper's consumer's risk (9), vectorised."""
    n, k2, mu = _arrays(n, k, mu)
    M = _checks.array("M", M, low_open=False, high=1.0)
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
    return _norm_sf((ratio_alpha(k, mu) - 1.0) / s)


def beta_approx(n, k, mu, M=1.0, model="2"):
    """Consumer's risk P(0 <= D~_x <= T_b) from the normal approximation with the model's D(D~_x)."""
    s = np.sqrt(var_dx_rel(n, k, model))
    return special.ndtr((ratio_beta(k, mu, M) - 1.0) / s) - special.ndtr(-1.0 / s)


def alpha_exact(n, k, mu):
    """Exact supplier's risk under model (2): chi2(n-1).sf((n-1) r_a) (beyond the paper)."""
    _arrays(n, k, mu)
    df = np.asarray(n, dtype=float) - 1.0
    return special.chdtrc(df, df * ratio_alpha(k, mu))


def beta_exact(n, k, mu, M=1.0):
    """Exact consumer's risk under model (2): chi2(n-1).cdf((n-1) r_b) (beyond the paper)."""
    _arrays(n, k, mu)
    _checks.array("M", M, low_open=False, high=1.0)
    df = np.asarray(n, dtype=float) - 1.0
    return special.chdtr(df, df * ratio_beta(k, mu, M))


def ratio_beta_at_M(k, mu, M=1.0):
    """r = (k^2 mu^2 + M^2)/(k^2 + M^2): the accept threshold of (5'') over D_x when the reference
    is at sigma_ref = M sigma_ref,max (k = sigma / sigma_ref,max)."""
    k2 = np.asarray(k, dtype=float) ** 2
    M2 = np.asarray(M, dtype=float) ** 2
    return (k2 * np.asarray(mu, dtype=float) ** 2 + M2) / (k2 + M2)


def _var_rel_at(n, k, M, m):
    """D(D~_x)/D_x^2 with sigma = k, sigma_ref = M (general form (15))."""
    k2 = np.asarray(k, dtype=float) ** 2
    M2 = np.asarray(M, dtype=float) ** 2
    dx = k2 + M2
    return (2.0 * dx**2 + m.g_t * k2**2 + m.g_r * M2**2) / (np.asarray(n, dtype=float) * dx**2)


def beta_paper_at_M(n, k, mu, M=1.0):
    """The paper's normal approximation (9) of beta with the reference at M sigma_ref,max."""
    s = np.sqrt(2.0 / np.asarray(n, dtype=float))
    return special.ndtr((ratio_beta_at_M(k, mu, M) - 1.0) / s) - special.ndtr(-1.0 / s)


def beta_approx_at_M(n, k, mu, M=1.0, model="2"):
    """Kurtosis-corrected normal approximation of beta with the reference at M sigma_ref,max."""
    s = np.sqrt(_var_rel_at(n, k, M, _model(model)))
    return special.ndtr((ratio_beta_at_M(k, mu, M) - 1.0) / s) - special.ndtr(-1.0 / s)


def beta_exact_at_M(n, k, mu, M=1.0):
    """Exact beta under model (2) with the reference at M sigma_ref,max: chi2(n-1).cdf((n-1) r).

    Examples
    --------
    >>> round(float(beta_exact_at_M(100, 1.0, 0.9, 0.5)), 3), float(beta_exact(100, 1.0, 0.9, 0.5)) < 1e-4
    (0.14, True)
    """
    _arrays(n, k, mu)
    _checks.array("M", M, low_open=False, high=1.0)
    df = np.asarray(n, dtype=float) - 1.0
    return special.chdtr(df, df * ratio_beta_at_M(k, mu, M))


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
    n = _checks.count("n", n)
    size = _checks.count("size", size, minimum=1)
    _checks.positive("sigma", sigma)
    _checks.non_negative("sigma_ref", sigma_ref)
    chunk_elems = _checks.count("chunk_elems", chunk_elems, minimum=1)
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


def _sample_var_dx_sums(n: int, sigma: float, sigma_ref: float, m: ErrorModel, size: int,
                        rng: np.random.Generator) -> np.ndarray:
    """D~_x from the normal law of the sums S1 = sum x, S2 = sum x^2 of n iid x (CLT).

    E x = E x^3 = 0 (symmetric laws), so S1 ~ N(0, n D), S2 ~ N(n D, n (mu4 - D^2)) independent,
    mu4 = 3 D^2 + g_t sigma^4 + g_r sigma_ref^4; D~_x = (S2 - S1^2 / n) / (n - 1) (4). The neglected
    skewness of S2 is O(n^-1/2); used only for n beyond the draw budget (n >= 5e4 by default).
    """
    D = sigma * sigma + sigma_ref * sigma_ref
    mu4 = 3.0 * D * D + m.fourth_cumulant_term(sigma * sigma, sigma_ref * sigma_ref)
    s1 = math.sqrt(n * D) * rng.standard_normal(size)
    s2 = n * D + math.sqrt(n * max(mu4 - D * D, 0.0)) * rng.standard_normal(size)
    return (s2 - s1 * s1 / n) / (n - 1)  # (4)


def sample_var_dx_bounded(n: int, sigma: float, sigma_ref: float, model, size: int,
                          rng: np.random.Generator, *, max_draws: int = MAX_DRAWS):
    """`size` draws of D~_x within a budget of `max_draws` error draws: (values, method, draws).

    ``draws`` (size x n x 2 <= max_draws): error samples drawn (:func:`sample_var_dx`).
    ``chi2`` (model 2 beyond the budget): the exact law (n - 1) D~_x / D_x ~ chi2(n - 1).
    ``sums-clt`` (other models beyond it): :func:`_sample_var_dx_sums`. Memory stays below
    about 100 MB and time about linear in min(size n, max_draws).
    """
    m = _model(model)
    n = _checks.count("n", n)
    size = _checks.count("size", size, minimum=1)
    max_draws = _checks.count("max_draws", max_draws, minimum=1)
    if 2 * size * n <= max_draws:
        return sample_var_dx(n, sigma, sigma_ref, m, size, rng), "draws", 2 * size * n
    if m.name == "2":
        D = sigma * sigma + sigma_ref * sigma_ref
        return D * rng.chisquare(n - 1, size) / (n - 1), "chi2", size
    return _sample_var_dx_sums(n, sigma, sigma_ref, m, size, rng), "sums-clt", 2 * size


@dataclass(frozen=True)
class MonteCarloRisk:
    """Monte Carlo risks: fractions of `size` drawn D~_x beyond the thresholds, with SEs.

    ``beta_at_M`` is the consumer's fraction with the reference at M sigma_ref,max; ``method``
    is how D~_x was drawn (:func:`sample_var_dx_bounded`), ``draws`` the random numbers used.
    """

    alpha: float
    alpha_se: float
    beta: float
    beta_se: float
    size: int
    beta_at_M: float = math.nan
    beta_at_M_se: float = math.nan
    method: str = "draws"
    draws: int = 0

    def to_dict(self) -> dict:
        return _clean({k: getattr(self, k) for k in self.__dataclass_fields__})


def risk_monte_carlo(n: int, k: float, mu: float, M: float = 1.0, model="2", *,
                     rng: np.random.Generator, size: int = 20_000,
                     max_draws: int = MAX_DRAWS) -> MonteCarloRisk:
    """Monte Carlo estimate of alpha (P(D~_x > T_a)) and beta (P(D~_x <= T_b)) at one (n, k, mu).

    Errors drawn per model with sigma = k, sigma_ref = 1 (and, for ``beta_at_M``, sigma_ref = M);
    standard error sqrt(p(1-p)/size). Both fractions are returned whatever mu is (alpha is the
    supplier's risk only for mu >= 1, beta the consumer's only for mu <= 1). Bounded: at most
    `max_draws` error draws per law setting (:func:`sample_var_dx_bounded`).
    """
    n, k, mu, M = _check_risk_inputs(n, k, mu, M)
    size = _checks.count("size", size, minimum=1)
    d, how, draws = sample_var_dx_bounded(n, k, 1.0, model, size, rng, max_draws=max_draws)
    ta = (k * mu) * (k * mu) + 1.0
    tb = (k * mu) * (k * mu) + M * M
    a = float(np.mean(d > ta))
    b = float(np.mean((d >= 0) & (d <= tb)))
    if M < 1.0:
        dm, _, more = sample_var_dx_bounded(n, k, M, model, size, rng, max_draws=max_draws)
        bm = float(np.mean((dm >= 0) & (dm <= tb)))
        draws += more
    else:
        bm = b
    se = lambda p: math.sqrt(p * (1 - p) / size)  # noqa: E731
    return MonteCarloRisk(a, se(a), b, se(b), size, bm, se(bm), how, int(draws))


# ----------------------------------------------------------------------------------------------
# Result objects

@dataclass(frozen=True, repr=False)
class RiskValue:
    """One risk evaluated several ways (NaN where not available)."""

    paper: float
    approx: float
    exact: float = math.nan
    mc: float = math.nan
    mc_se: float = math.nan

    def to_dict(self) -> dict:
        return _clean({"paper": self.paper, "exact": self.exact, "approx": self.approx,
                       "mc": self.mc, "mc_se": self.mc_se})

    def __repr__(self) -> str:
        return f"RiskValue(paper={self.paper:.4g}, exact={self.exact:.4g}, approx={self.approx:.4g})"


@dataclass(frozen=True, repr=False)
class Risk:
    """Risks of the variance criterion at one (n, k, mu, M, model).

    ``alpha`` is present when mu >= 1 (a good unit), ``beta`` when mu <= 1 (a bad unit); both at
    mu = 1. ``beta_at_M`` is beta with the reference at M sigma_ref,max (present with beta).
    ``to_dict()`` gives ``{"alpha": {"paper", "exact", ...} or None, "beta": ..., "beta_at_M": ...,
    "inputs", "monte_carlo": {"size", "method", "draws"} or None}``.
    """

    n: int
    k: float
    mu: float
    M: float
    model: str
    alpha: RiskValue | None
    beta: RiskValue | None
    beta_at_M: RiskValue | None = None
    monte_carlo: MonteCarloRisk | None = None

    def to_dict(self) -> dict:
        mc = self.monte_carlo
        return {
            "alpha": self.alpha.to_dict() if self.alpha else None,
            "beta": self.beta.to_dict() if self.beta else None,
            "beta_at_M": self.beta_at_M.to_dict() if self.beta_at_M else None,
            "inputs": {"n": self.n, "k": self.k, "mu": self.mu, "M": self.M, "model": self.model},
            "monte_carlo": ({"size": mc.size, "method": mc.method, "draws": mc.draws} if mc else None),
        }

    def __repr__(self) -> str:
        return (f"Risk(n={self.n}, k={self.k:g}, mu={self.mu:g}, M={self.M:g}, model={self.model}, "
                f"alpha={self.alpha!r}, beta={self.beta!r})")


def _check_risk_inputs(n, k, mu, M):
    return (_checks.count("n", n), _checks.number("k", k, low=0.0, high=1e50, low_open=True),
            _checks.number("mu", mu, low=0.0, high=1e50, low_open=True), _checks.fraction("M", M))


def risks(n: int, k: float, mu: float, M: float = 1.0, model="2", *,
          rng: np.random.Generator | None = None, mc_size: int = 20_000,
          max_draws: int = MAX_DRAWS) -> Risk:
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
        Dead-zone factor of (5''), inf(sigma_ref / sigma_ref,max), in [0, 1] (0: (5') alone).
    model : str
        "2", "2a", "2b" or "2c". ``exact`` is available for model 2 only.
    rng : numpy Generator, optional
        If given, a Monte Carlo estimate of `mc_size` drawn samples is added, within
        `max_draws` error draws (its method and size in ``monte_carlo``).

    Examples
    --------
    >>> r = risks(100, 1.5, 1.2)
    >>> r.beta is None, round(r.alpha.exact, 3)
    (True, 0.023)
    """
    m = _model(model)
    n, k, mu, M = _check_risk_inputs(n, k, mu, M)
    mc = (risk_monte_carlo(n, k, mu, M, m, rng=rng, size=mc_size, max_draws=max_draws)
          if rng is not None else None)
    normal = m.name == "2"
    alpha = beta = beta_m = None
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
        beta_m = RiskValue(
            paper=float(beta_paper_at_M(n, k, mu, M)), approx=float(beta_approx_at_M(n, k, mu, M, m)),
            exact=float(beta_exact_at_M(n, k, mu, M)) if normal else math.nan,
            mc=mc.beta_at_M if mc else math.nan, mc_se=mc.beta_at_M_se if mc else math.nan)
    return Risk(int(n), float(k), float(mu), float(M), m.name, alpha, beta, beta_m, mc)


# ----------------------------------------------------------------------------------------------
# Inverse: sample size for target risks

@dataclass(frozen=True, repr=False)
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
        return _clean({f: getattr(self, f) for f in self.__dataclass_fields__})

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
    if alpha is not None:
        alpha = _checks.probability("alpha", alpha)
    if beta is not None:
        beta = _checks.probability("beta", beta)
    k, mu, M = _checks.positive("k", k), _checks.positive("mu", mu), _checks.fraction("M", M)
    if mu_beta is not None:
        mu_beta = _checks.positive("mu_beta", mu_beta)
    if k_beta is not None:
        k_beta = _checks.positive("k_beta", k_beta)
    n_cap = _checks.number("n_cap", n_cap, low=2.0)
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
