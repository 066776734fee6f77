"""THE interval law of headcheck: K(P), the interval type, effective degrees of freedom and the
scaled chi-square law of a variance estimate.

``k_factor`` is the one home of K(P) (``method.k_factor`` re-exports it). :class:`Interval` is
the bounds type of every result (JSON ``[lower, upper]``).

The law of sigma^2 = D_x - sigma_ref^2 (beyond the paper)
---------------------------------------------------------
D~_x is taken as a scaled chi-square, ``D~_x ~ D_x chi2(nu)/nu``, with nu its effective number of
degrees of freedom (Welch-Satterthwaite over its parts: the white/correlated part through n_eff,
each random-amplitude periodic component ~2, :func:`welch_dof`); the reference's calibration is an
independent ``sigma_ref_hat^2 ~ sigma_ref^2 chi2(n_cal)/n_cal`` (n_cal = 2 sigma_ref^4 /
D(sigma_ref^2), i.e. 1/(2 eps_ref^2)). The generalized pivot (Weerahandi 1993; Tsui & Weerahandi
1989) of sigma^2 is

    R = D~_x nu / U - sigma_ref_hat^2 n_cal / V,    U ~ chi2(nu),  V ~ chi2(n_cal)

whose law gives asymmetric confidence limits (exact when sigma_ref is known exactly and the
samples are iid normal, nu = n - 1), the premises test (R <= 0 is "sigma^2 <= 0": the difference
scatters less than the reference alone implies) and, truncated to R >= 0, the posterior of
sigma^2 under the scale priors 1/D_x, 1/sigma_ref^2 (used for the probability of conformance).
Its cdf is one exact chi-square tail integrated over V on a normal-score grid
(:func:`sigma2_cdf`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from .._lazy import special
from .checks import non_negative, number, positive, probability

__all__ = [
    "SQRT3", "k_factor", "Interval", "DofParts", "welch_dof", "dof_of_variance",
    "sigma2_cdf", "sigma2_quantile", "premises_p_value",
]

SQRT3 = math.sqrt(3.0)


def k_factor(P: float = 0.997, law: str = "normal", paper_rounding: bool = True) -> float:
    """K(P) of the bound a +- K(P) sigma.

    Normal law: the quantile z_{(1+P)/2}; the paper rounds K(0.997) to 3 and so do we when
    `paper_rounding` (the default). Uniform law: the whole range sqrt(3) at P = 0.997 as the
    paper does, else the P-quantile P sqrt(3).

    Examples
    --------
    >>> k_factor(0.997), round(k_factor(0.997, paper_rounding=False), 4), k_factor(0.95, "uniform")
    (3.0, 2.9677, 1.6454482671904334)
    """
    P = probability("P", P)
    if law not in ("normal", "uniform"):
        raise ValueError(f"law must be 'normal' or 'uniform', got {law!r}")
    if paper_rounding and abs(P - 0.997) < 1e-12:
        return 3.0 if law == "normal" else SQRT3
    if law == "normal":
        return float(math.sqrt(2.0) * special.erfinv(P))
    return P * SQRT3


@dataclass(frozen=True, eq=False, repr=False)
class Interval:
    """A closed interval [lower, upper] (NaN ends allowed: unknown). JSON: ``[lower, upper]``.

    Examples
    --------
    >>> b = Interval(-3.0, 3.0)
    >>> b.width, b.contains(2.5), b.to_dict()
    (6.0, True, [-3.0, 3.0])
    >>> lo, hi = b          # unpacks like the tuple it replaces
    """

    lower: float
    upper: float

    def __post_init__(self):
        object.__setattr__(self, "lower", float(self.lower))
        object.__setattr__(self, "upper", float(self.upper))
        if self.lower > self.upper:
            raise ValueError(f"Interval lower {self.lower!r} is above upper {self.upper!r}")

    @classmethod
    def around(cls, centre: float, half_width: float) -> "Interval":
        """[centre - half_width, centre + half_width]."""
        return cls(centre - half_width, centre + half_width)

    @property
    def width(self) -> float:
        return self.upper - self.lower

    @property
    def centre(self) -> float:
        return 0.5 * (self.lower + self.upper)

    def contains(self, value) -> bool:
        """lower <= value <= upper (value a number or an Interval)."""
        if isinstance(value, Interval):
            return self.lower <= value.lower and value.upper <= self.upper
        return bool(self.lower <= value <= self.upper)

    def hull(self, other: "Interval") -> "Interval":
        """The smallest interval holding both."""
        return Interval(min(self.lower, other.lower), max(self.upper, other.upper))

    def to_dict(self) -> list:
        """``[lower, upper]`` with NaN/inf as None (JSON-ready)."""
        from ..jsonout import clean

        return [clean(self.lower), clean(self.upper)]

    def __eq__(self, other):
        """Equal to an Interval or a 2-sequence with the same ends (a bounds tuple compares equal)."""
        try:
            lo, hi = other
        except (TypeError, ValueError):
            return NotImplemented
        return (lo, hi) == (self.lower, self.upper)

    def __hash__(self):
        return hash((self.lower, self.upper))

    def __iter__(self):
        return iter((self.lower, self.upper))

    def __len__(self) -> int:
        return 2

    def __getitem__(self, i):
        return (self.lower, self.upper)[i]

    def __repr__(self) -> str:
        return f"[{self.lower:.6g}, {self.upper:.6g}]"


# ----------------------------------------------------------------------------------------------
# Effective degrees of freedom

@dataclass(frozen=True)
class DofParts:
    """What the diagnostics know about the degrees of freedom of D~_x (all optional).

    Parameters
    ----------
    n_eff : float, optional
        Effective number of samples of the variance estimate of the non-periodic part,
        ``2 D^2 / D(D~)`` (for a Gaussian process n / (1 + 2 sum rho_k^2), not the mean's
        n / (1 + 2 sum rho_k)). Its dof is n_eff - 1.
    periodic_var : tuple of float
        The variance of each periodic component (A^2 / 2 for amplitude A), part of D~_x.
    periodic_dof : float
        Degrees of freedom of one random-amplitude periodic component (2: amplitude and phase).
    """

    n_eff: float | None = None
    periodic_var: tuple = field(default_factory=tuple)
    periodic_dof: float = 2.0

    def __post_init__(self):
        if self.n_eff is not None:
            number("n_eff", self.n_eff, low=1.0, low_open=True)
        object.__setattr__(self, "periodic_var", tuple(float(non_negative("periodic_var", v))
                                                       for v in self.periodic_var))
        positive("periodic_dof", self.periodic_dof)

    @staticmethod
    def sine_var(amplitude: float) -> float:
        """A^2 / 2: the variance a sinusoid of amplitude A adds to D~_x (one periodic_var), for a
        streaming projection's amplitude (the in-memory components carry it: ``power``).

        Examples
        --------
        >>> DofParts(periodic_var=(DofParts.sine_var(0.03),)).periodic_var
        (0.00045,)
        """
        return amplitude * amplitude / 2.0

    def to_dict(self) -> dict:
        from ..jsonout import clean

        return clean({"n_eff": self.n_eff, "periodic_var": list(self.periodic_var),
                      "periodic_dof": self.periodic_dof})


def welch_dof(parts) -> float:
    """Welch-Satterthwaite dof of a sum of independent variance estimates.

    ``parts`` is an iterable of (variance, dof); nu = (sum v)^2 / sum (v^2 / dof).
    Zero-variance parts are ignored; inf when all dof are inf.

    Examples
    --------
    >>> round(welch_dof([(1.0, 99.0)]), 9), welch_dof([(1.0, 10.0), (1.0, 10.0)])
    (99.0, 20.0)
    """
    parts = [(float(v), float(d)) for v, d in parts if v > 0]
    if not parts:
        return math.inf
    den = sum(v * v / d for v, d in parts)
    return math.inf if den == 0 else sum(v for v, _ in parts) ** 2 / den


def dof_of_variance(var: float, var_of_var: float) -> float:
    """nu = 2 var^2 / D(var): the dof of a scaled chi-square with this mean and variance."""
    if not var_of_var > 0:
        return math.inf
    return 2.0 * var * var / var_of_var


# ----------------------------------------------------------------------------------------------
# The generalized pivot of sigma^2 = D_x - sigma_ref^2

_Z = np.linspace(-8.0, 8.0, 81)  # trapezoid on normal scores: spectrally accurate
_W = np.exp(-0.5 * _Z * _Z)
_W = _W / _W.sum()
_EXACT_DOF = 1e12  # beyond this a part is treated as known exactly


@lru_cache(maxsize=128)
def _x_grid(dof: float) -> np.ndarray:
    """chi2(dof)/dof at the normal-score nodes _Z (weights _W)."""
    a = 0.5 * dof
    lo = special.gammaincinv(a, special.ndtr(_Z[_Z < 0]))
    hi = special.gammainccinv(a, special.ndtr(-_Z[_Z >= 0]))
    return np.concatenate([lo, hi]) / a


def _check_var(name, v):
    v = np.asarray(v, dtype=float)
    if np.any(~(v >= 0)) or np.any(~np.isfinite(v)):
        raise ValueError(f"{name} must be >= 0 and finite, got {v!r}")
    return v


def _parts(var, dof, ref_var, ref_dof, periodic):
    """The pivot's parts (c, dof, sign): R = sum sign c / (chi2(dof)/dof), checked."""
    var = _check_var("var", var)
    dof = positive("dof", dof, allow_inf=True)
    ref_var = _check_var("ref_var", ref_var)
    ref_dof = positive("ref_dof", ref_dof, allow_inf=True)
    if periodic is None:
        return [(var, dof, 1.0), (ref_var, ref_dof, -1.0)]
    pv, pd = periodic
    pv = _check_var("periodic variance", pv)
    pd = positive("periodic dof", pd, allow_inf=True)
    return [(np.maximum(var - pv, 0.0), dof, 1.0), (np.minimum(pv, var), pd, 1.0),
            (ref_var, ref_dof, -1.0)]


def _chi2_logpdf(u, k):
    return ((0.5 * k - 1.0) * np.log(np.where(u > 0, u, 1.0)) - 0.5 * u
            - 0.5 * k * math.log(2.0) - special.gammaln(0.5 * k))


def _engine(r, parts, density=True):
    with np.errstate(over="ignore", divide="ignore", invalid="ignore", under="ignore"):
        return _engine_core(r, parts, density)


def _engine_core(r, parts, density):
    """(P(R <= r), dP/dr) for R = sum sign_i c_i / X_i, X_i ~ chi2(dof_i)/dof_i independent.

    (:func:`_engine` runs it with numpy's overflow warnings off: tails overflow to 0/inf.)

    Parts of infinite dof (or c = 0) are constants. The part with the fewest dof (the broadest
    law) enters through its exact cdf; the others are integrated on a product of normal-score
    grids, so that the integrand is smooth on each grid.
    """
    r = np.asarray(r, dtype=float)
    const = 0.0
    rand = []
    for c, nu, sg in parts:
        if nu >= _EXACT_DOF or not np.any(c):
            const = const + sg * c
        else:
            rand.append((c, nu, sg))
    shape = np.broadcast_shapes(r.shape, np.shape(const), *(np.shape(c) for c, _, _ in rand))
    base = np.broadcast_to(r - const, shape)
    if not rand:
        return (base >= 0).astype(float), np.zeros(shape)
    k = min(range(len(rand)), key=lambda j: rand[j][1])
    ci, nui, si = rand[k]
    outer = [q for j, q in enumerate(rand) if j != k]
    g = len(outer)
    y = base.reshape(shape + (1,) * g)
    w = np.ones((1,) * g)
    for j, (c, nu, sg) in enumerate(outer):
        ax = [1] * g
        ax[j] = _Z.size
        xg = _x_grid(nu).reshape(ax)
        y = y - sg * np.broadcast_to(c, shape).reshape(shape + (1,) * g) / xg
        w = w * _W.reshape(ax)
    c = np.broadcast_to(ci, shape).reshape(shape + (1,) * g)
    if si > 0:  # P(c / X <= y) = P(X >= c / y), y > 0
        pos = y > 0
        yy = np.where(pos, y, 1.0)
        u = nui * c / yy
        f = np.where(pos, special.chdtrc(nui, u), 0.0)
        dens = np.where(pos & (u > 0), np.exp(_chi2_logpdf(u, nui)) * u / yy, 0.0) if density else f
    else:  # P(-c / X <= y) = P(X <= c / (-y)), y < 0; 1 for y >= 0
        neg = y < 0
        yy = np.where(neg, -y, 1.0)
        u = nui * c / yy
        f = np.where(neg, special.chdtr(nui, u), 1.0)
        dens = np.where(neg & (u > 0), np.exp(_chi2_logpdf(u, nui)) * u / yy, 0.0) if density else f
    axes = tuple(range(len(shape), len(shape) + g))
    return (f * w).sum(axis=axes), (dens * w).sum(axis=axes)


def _scalar(x):
    return x if np.ndim(x) else float(x)


def sigma2_cdf(s2, var, dof, ref_var=0.0, ref_dof=math.inf, periodic=None):
    """P(R <= s2) of the pivot R of sigma^2 (module docstring); broadcasts s2, var, ref_var.

    Parameters
    ----------
    s2 : float or array
        Values of sigma^2 (any real).
    var : float or array
        D~_x (>= 0).
    dof : float
        Degrees of freedom of D~_x (> 0, may be inf); with `periodic`, of its non-periodic part.
    ref_var : float or array
        sigma_ref_hat^2 (>= 0).
    ref_dof : float
        Its calibration dof n_cal (inf = known exactly).
    periodic : (variance, dof), optional
        The periodic part of D~_x (its variance and dof, ~2 per random-amplitude component);
        it enters the pivot as its own scaled chi-square (generalized pivot of a sum).

    Examples
    --------
    >>> from scipy import stats
    >>> float(sigma2_cdf(0.5, 1.5, 20, 1.0)) == float(stats.chi2.sf(1.5 * 20 / 1.5, 20))
    True
    """
    parts = _parts(var, dof, ref_var, ref_dof, periodic)
    return _scalar(_engine(s2, parts, density=False)[0])


def sigma2_quantile(p, var, dof, ref_var=0.0, ref_dof=math.inf, periodic=None):
    """The p-quantile of the pivot R of sigma^2 (may be negative); vectorised over var, ref_var.

    Closed form when D~_x is the only random part: ``var dof / chi2.isf(p, dof) - ref_var``;
    otherwise safeguarded Newton steps on :func:`sigma2_cdf` (probability precision ~1e-13).
    Arguments as :func:`sigma2_cdf`.

    Examples
    --------
    >>> from scipy import stats
    >>> q = sigma2_quantile(0.025, 2.0, 99, 1.0)
    >>> bool(abs(q - (2.0 * 99 / stats.chi2.isf(0.025, 99) - 1.0)) < 1e-12)
    True
    """
    p = probability("p", p)
    parts = _parts(var, dof, ref_var, ref_dof, periodic)
    var, ref_var = parts[0][0] if periodic is None else np.asarray(var, float), parts[-1][0]
    if periodic is None and (ref_dof >= _EXACT_DOF or not np.any(ref_var)):
        q = var / (special.chdtri(dof, p) / dof if math.isfinite(dof) else 1.0) - ref_var
        return _scalar(q)
    # start: the broadest part at its p-quantile, the others at their estimates
    k = min(range(len(parts)), key=lambda j: parts[j][1] if np.any(parts[j][0]) else math.inf)
    mean = sum(sg * np.asarray(c) for j, (c, _, sg) in enumerate(parts) if j != k)
    ck, nuk, sk = parts[k]
    if math.isfinite(nuk):
        xk = (special.chdtri(nuk, p) if sk > 0 else special.chdtri(nuk, 1.0 - p)) / nuk
        mean = mean + sk * np.asarray(ck) / xk
    else:
        mean = mean + sk * np.asarray(ck)
    spread = np.sqrt(sum(np.asarray(c) ** 2 * (2.0 / nu) for c, nu, _ in parts)) + 1e-300
    lo = np.atleast_1d(mean - 2.0 * spread).astype(float)
    hi = np.atleast_1d(mean + 2.0 * spread).astype(float)
    lo, hi = np.broadcast_arrays(lo, hi)
    lo, hi = lo.copy(), hi.copy()
    fa = _engine(lo, parts, False)[0] - p
    fb = _engine(hi, parts, False)[0] - p
    for _ in range(200):  # widen the bracket until it holds the quantile
        bad_lo, bad_hi = fa > 0, fb < 0
        if not (np.any(bad_lo) or np.any(bad_hi)):
            break
        wdt = 2.0 * (hi - lo)
        lo, hi = np.where(bad_lo, lo - wdt, lo), np.where(bad_hi, hi + wdt, hi)
        fa = np.where(bad_lo, _engine(lo, parts, False)[0] - p, fa)
        fb = np.where(bad_hi, _engine(hi, parts, False)[0] - p, fb)
    a, b = lo, hi
    x = np.clip(np.broadcast_to(mean, a.shape).astype(float), a, b)
    for _ in range(200):  # Newton inside the bracket, bisection when a step leaves it
        f, d = _engine(x, parts)
        f = np.atleast_1d(f - p)
        a, b = np.where(f < 0, x, a), np.where(f < 0, b, x)
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            step = x - f / np.atleast_1d(d)
        ok = np.isfinite(step) & (step >= a) & (step <= b)
        x_new = np.where(ok, step, 0.5 * (a + b))
        small = np.abs(f) <= 1e-13
        done = small | (np.abs(x_new - x) <= 1e-13 * (np.abs(x) + spread))
        x = np.where(small, x, x_new)
        if np.all(done):
            break
    shape = np.broadcast_shapes(np.shape(var), np.shape(ref_var))
    return _scalar(x.reshape(shape))


def premises_p_value(var, dof, ref_var=0.0, ref_dof=math.inf, periodic=None):
    """P-value of "D~_x is no smaller than the reference alone implies" (sigma^2 >= 0).

    ``1 - P(R <= 0)``: the F(nu, n_cal) tail ``P(F <= D~_x / sigma_ref_hat^2)`` (chi2(nu)/nu
    when the reference is exact). Small when the difference scatters less than sigma_ref says.

    Examples
    --------
    >>> from scipy import stats
    >>> bool(abs(premises_p_value(0.8, 50, 1.0, 200) - stats.f.cdf(0.8, 50, 200)) < 1e-6)
    True
    """
    return _scalar(1.0 - np.asarray(sigma2_cdf(0.0, var, dof, ref_var, ref_dof, periodic)))
