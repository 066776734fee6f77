"""Simulation: the paper's model example (table 2) and difference series for tests.

Table 2 of the paper: two normal samples of size n, sigma = 1, sigma_ref = 1/k (k = 1, 1.5, 3),
eps_ref = 0.3 and 0.001, n = 100 and 1e6, 20 repetitions per cell. Per cell the paper prints the
spread of sigma~ over the repetitions ("1 +- max |sigma~ - 1|"), the range of eps computed from
each sample with (10)-(12), and the theoretical eps (12').

The paper's procedure is described in one paragraph; what it prints pins down the rest, and
:func:`table2` does this (our reconstruction, see ``docs/models.md``):

1. each repetition draws a perturbed reference sd ``s = sigma_ref (1 + eps_ref z)``, z ~ N(0, 1)
   (the calibration error of sigma_ref; only this makes the eps_ref = 0.3 spread of sigma~ large
   at n = 1e6, 1 +- 0.82 for k = 1);
2. D~_x (4) of n differences x = xi - xi_ref (full path: two normal samples are drawn; fast path:
   D~_x from its exact law D_x chi2(n-1)/(n-1));
3. sigma~ = sqrt(D~_x - s^2) (10);
4. the "model" eps = sqrt(D(sigma~)) / sigma~ from (11), (12) with the nominal sigma_ref and
   D(sigma_ref^2) = 4 eps_ref^2 sigma_ref^4 (this makes the n = 1e6 eps ranges as narrow as
   printed, 0.298-0.301 for k = 1, eps_ref = 0.3);
5. a repetition whose D~_x is not above s^2 (10 undefined) or not above sigma_ref^2 (eps
   undefined) is redrawn; both are counted by reason.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import plan as _plan
from .models import get_model
from .risk import draw_errors
from .stats import checks as _checks

__all__ = ["simulate_differences", "PAPER_TABLE2", "Cell", "Table2", "simulate_cell", "table2",
           "cell_statistics_distribution", "Plausibility", "table2_plausibility", "model_eps"]

#: The paper's table 2 as printed: (k, eps_ref, n) -> (sigma~ spread, model eps min, max, theory).
PAPER_TABLE2 = {
    (1.0, 0.3, 100): ("0.91", "0.26", "0.52", "0.33"),
    (1.0, 0.001, 100): ("0.32", "0.12", "0.19", "0.14"),
    (1.5, 0.3, 100): ("0.45", "0.14", "0.23", "0.17"),
    (1.5, 0.001, 100): ("0.27", "0.09", "0.12", "0.10"),
    (3.0, 0.3, 100): ("0.21", "0.083", "0.095", "0.085"),
    (3.0, 0.001, 100): ("0.17", "0.077", "0.082", "0.079"),
    (1.0, 0.3, 10**6): ("0.82", "0.298", "0.301", "0.3000"),
    (1.0, 0.001, 10**6): ("0.0041", "0.001725", "0.001736", "0.001732"),
    (1.5, 0.3, 10**6): ("0.34", "0.133", "0.134", "0.1333"),
    (1.5, 0.001, 10**6): ("0.0023", "0.001112", "0.001116", "0.001114"),
    (3.0, 0.3, 10**6): ("0.08", "0.0333", "0.0334", "0.03334"),
    (3.0, 0.001, 10**6): ("0.0015", "0.000793", "0.000794", "0.0007935"),
}

TABLE2_KS = (1.0, 1.5, 3.0)
TABLE2_EPS_REFS = (0.3, 0.001)
TABLE2_NS = (100, 10**6)
DEFAULT_SEED = 2017


def simulate_differences(n: int, sigma: float, sigma_ref: float, model="2", *,
                         rng: np.random.Generator, mean: float = 0.0) -> np.ndarray:
    """n differences x_i = xi_i - xi_ref,i (+ mean) of independent errors drawn per model.

    Model (2): both normal; (2a): tested uniform U(-sqrt3 sigma, sqrt3 sigma), reference normal;
    (2b): tested normal, reference uniform; (2c): both uniform.

    Examples
    --------
    >>> x = simulate_differences(10_000, 1.0, 0.5, "2c", rng=np.random.default_rng(0))
    >>> bool(abs(x.var() - 1.25) < 0.05), bool(np.abs(x).max() <= 3 ** 0.5 * 1.5)
    (True, True)
    """
    m = get_model(model)
    if m.empirical:
        raise ValueError("simulate_differences needs a distribution model (2, 2a, 2b, 2c)")
    n = _checks.count("n", n, minimum=1)
    _checks.non_negative("sigma", sigma)
    _checks.non_negative("sigma_ref", sigma_ref)
    _checks.number("mean", mean)
    x = draw_errors(m.tested_law, sigma, int(n), rng)
    x -= draw_errors(m.reference_law, sigma_ref, int(n), rng)
    if mean:
        x += mean
    return x


def model_eps(var, n, sigma_ref, eps_ref):
    """Per-sample eps = sqrt(D(sigma~)) / sigma~ from (10)-(12), model (2), vectorised over var.

    ``D(sigma~) = (2 D~_x^2 / n + D(sigma_ref^2)) / (4 (D~_x - sigma_ref^2))``, the same as
    :func:`headcheck.method.sigma_variance`; NaN where D~_x <= sigma_ref^2.
    """
    var = np.asarray(var, dtype=float)
    sr2 = sigma_ref * sigma_ref
    v = var - sr2
    with np.errstate(invalid="ignore", divide="ignore"):
        d_sigma = (2.0 * var * var / n + 4.0 * eps_ref**2 * sr2 * sr2) / (4.0 * v)  # (11), (12)
        return np.where(v > 0, np.sqrt(d_sigma) / np.sqrt(np.where(v > 0, v, 1.0)), np.nan)


def _draw_var_fast(n, dx, size, rng):
    return dx * rng.chisquare(n - 1, size) / (n - 1)  # exact law of (4) under model (2)


def _draw_var_full(n, sigma, sigma_ref, rng):
    x = simulate_differences(n, sigma, sigma_ref, "2", rng=rng)
    return float(x.var(ddof=1))  # (4)


def _candidates(k, eps_ref, n, size, rng):
    """`size` candidate repetitions (fast path): perturbed s^2, D~_x, acceptance masks."""
    sr = 1.0 / k
    z = rng.standard_normal(size)
    s2 = (sr * (1.0 + eps_ref * z)) ** 2
    d = _draw_var_fast(n, 1.0 + sr * sr, size, rng)
    ok_pert = d > s2
    ok_nom = d > sr * sr
    return s2, d, ok_pert, ok_nom


@dataclass(frozen=True, repr=False)
class Cell:
    """One cell of table 2: our simulation beside the paper's printed values."""

    k: float
    eps_ref: float
    n: int
    repetitions: int
    fast: bool
    sigma_values: tuple
    eps_values: tuple
    sigma_mean: float
    sigma_sd: float
    sigma_spread: float
    eps_model_min: float
    eps_model_max: float
    eps_model_mean: float
    eps_theory: float
    redraws_perturbed_ref: int
    redraws_nominal_ref: int
    paper: dict | None

    def to_dict(self) -> dict:
        d = {f: getattr(self, f) for f in self.__dataclass_fields__}
        d["sigma_values"] = [float(v) for v in self.sigma_values]
        d["eps_values"] = [float(v) for v in self.eps_values]
        d["redraws"] = {"perturbed_ref": self.redraws_perturbed_ref,
                        "nominal_ref": self.redraws_nominal_ref}
        return d

    def __repr__(self) -> str:
        return (f"Cell(k={self.k:g}, eps_ref={self.eps_ref:g}, n={self.n}: 1+-{self.sigma_spread:.2g}, "
                f"eps {self.eps_model_min:.4g}-{self.eps_model_max:.4g}, theory {self.eps_theory:.4g})")


def _paper_cell(k, eps_ref, n):
    p = PAPER_TABLE2.get((float(k), float(eps_ref), int(n)))
    if p is None:
        return None
    return {"sigma_spread": float(p[0]), "eps_model_min": float(p[1]), "eps_model_max": float(p[2]),
            "eps_theory": float(p[3]), "printed": list(p)}


def _check_cell(k, eps_ref, n, repetitions):
    _checks.positive("k", k)
    _checks.non_negative("eps_ref", eps_ref)
    _checks.count("n", n)
    _checks.count("repetitions", repetitions, minimum=1)


def simulate_cell(k: float, eps_ref: float, n: int, repetitions: int = 20, *, fast: bool = False,
                  rng: np.random.Generator, max_redraws: int = 100_000) -> Cell:
    """One cell of table 2 (sigma = 1, sigma_ref = 1/k), by the procedure of the module docstring.

    Parameters
    ----------
    fast : bool
        False: each repetition draws the two normal samples of size n (cost 2 n normals).
        True: D~_x is drawn from its exact law D_x chi2(n-1)/(n-1) (same distribution).
    """
    _check_cell(k, eps_ref, n, repetitions)
    max_redraws = _checks.count("max_redraws", max_redraws, minimum=0)
    sr = 1.0 / k
    sr2 = sr * sr
    s2_acc, d_acc = [], []
    red_p = red_n = 0
    if fast:
        while len(d_acc) < repetitions:
            s2, d, okp, okn = _candidates(k, eps_ref, n, repetitions, rng)
            for i in range(repetitions):
                if not okp[i]:
                    red_p += 1
                elif not okn[i]:
                    red_n += 1
                else:
                    s2_acc.append(s2[i])
                    d_acc.append(d[i])
                    if len(d_acc) == repetitions:
                        break
            if red_p + red_n > max_redraws:
                break
    else:
        while len(d_acc) < repetitions and red_p + red_n <= max_redraws:
            s2 = (sr * (1.0 + eps_ref * rng.standard_normal())) ** 2
            d = _draw_var_full(n, 1.0, sr, rng)
            if not d > s2:
                red_p += 1
            elif not d > sr2:
                red_n += 1
            else:
                s2_acc.append(s2)
                d_acc.append(d)
    if len(d_acc) < repetitions:
        raise RuntimeError(f"more than {max_redraws} redraws in cell k={k}, eps_ref={eps_ref}, n={n}")
    d = np.array(d_acc)
    sig = np.sqrt(d - np.array(s2_acc))  # (10) with the perturbed sigma_ref
    e = model_eps(d, n, sr, eps_ref)  # (10)-(12) with the nominal sigma_ref
    return Cell(
        k=float(k), eps_ref=float(eps_ref), n=int(n), repetitions=int(repetitions), fast=bool(fast),
        sigma_values=tuple(float(v) for v in sig), eps_values=tuple(float(v) for v in e),
        sigma_mean=float(sig.mean()), sigma_sd=float(sig.std(ddof=1)) if repetitions > 1 else math.nan,
        sigma_spread=float(np.max(np.abs(sig - 1.0))), eps_model_min=float(e.min()),
        eps_model_max=float(e.max()), eps_model_mean=float(e.mean()),
        eps_theory=float(_plan.eps(k, eps_ref, n)),  # (12')
        redraws_perturbed_ref=red_p, redraws_nominal_ref=red_n, paper=_paper_cell(k, eps_ref, n))


@dataclass(frozen=True, repr=False)
class Table2:
    """The reproduced table 2. ``to_dict()`` -> ``{"rows": [...], ...}``; ``text()`` renders it."""

    rows: tuple[Cell, ...]
    seed: int | None
    repetitions: int
    fast: bool

    def to_dict(self) -> dict:
        return {"rows": [c.to_dict() for c in self.rows], "seed": self.seed,
                "repetitions": self.repetitions, "path": "fast" if self.fast else "full"}

    def cell(self, k, eps_ref, n) -> Cell:
        for c in self.rows:
            if (c.k, c.eps_ref, c.n) == (float(k), float(eps_ref), int(n)):
                return c
        raise KeyError((k, eps_ref, n))

    def text(self) -> str:
        """Our values beside the paper's (ours | paper), one line per (k, eps_ref, n)."""
        head = (f"Table 2 reproduced ({'fast' if self.fast else 'full'} path, seed {self.seed}, "
                f"{self.repetitions} repetitions per cell); each column: ours | paper\n")
        cols = (f"{'k':>4} {'eps_ref':>7} {'n':>7}  {'sigma~':^21}  {'model eps range':^33}  "
                f"{'theory eps':^21}  {'mean sigma~':>11}  redraws\n")
        lines = [head, cols]
        for c in self.rows:
            big = c.n >= 10**4
            fe = (lambda v: f"{v:#.4g}") if big else (lambda v: f"{v:#.2g}")
            p = c.paper["printed"] if c.paper else ["-", "-", "-", "-"]
            sig = f"1+-{c.sigma_spread:#.2g} | 1+-{p[0]}"
            rng_ = f"{fe(c.eps_model_min)}-{fe(c.eps_model_max)} | {p[1]}-{p[2]}"
            th = f"{c.eps_theory:#.4g} | {p[3]}"
            lines.append(f"{c.k:>4g} {c.eps_ref:>7g} {c.n:>7.0e}  {sig:<21}  {rng_:<33}  {th:<21}  "
                         f"{c.sigma_mean:>11.4f}  {c.redraws_perturbed_ref}+{c.redraws_nominal_ref}\n")
        lines.append("redraws: D~_x <= perturbed sigma_ref^2 (10 undefined) + D~_x <= nominal "
                     "sigma_ref^2 (eps undefined)\n")
        return "".join(lines)

    to_text = text

    def __str__(self) -> str:
        return self.text()

    def __repr__(self) -> str:
        return f"Table2({len(self.rows)} cells, seed={self.seed}, {'fast' if self.fast else 'full'})"


def table2(seed: int | None = DEFAULT_SEED, repetitions: int = 20, fast: bool = False,
           rng: np.random.Generator | None = None, *, ks=TABLE2_KS, eps_refs=TABLE2_EPS_REFS,
           ns=TABLE2_NS) -> Table2:
    """Reproduce the paper's table 2 (see the module docstring for the procedure).

    Parameters
    ----------
    seed : int
        Seed of ``numpy.random.default_rng`` (ignored when `rng` is given).
    repetitions : int
        Accepted repetitions per cell (the paper: 20).
    fast : bool
        Draw D~_x from its exact law instead of drawing 2 n normals per repetition.
    ks, eps_refs, ns : the grid (the paper's by default); cells ordered n, then k, then eps_ref.

    Examples
    --------
    >>> t = table2(seed=1, fast=True)
    >>> len(t.to_dict()["rows"]), round(t.cell(1.5, 0.001, 10**6).eps_theory, 6)
    (12, 0.001114)
    """
    repetitions = _checks.count("repetitions", repetitions, minimum=1)
    if rng is None:
        rng = np.random.default_rng(seed)
    else:
        seed = None
    rows = tuple(simulate_cell(k, e, n, repetitions, fast=fast, rng=rng)
                 for n in ns for k in ks for e in eps_refs)
    return Table2(rows, seed, int(repetitions), bool(fast))


# ----------------------------------------------------------------------------------------------
# Is the paper's simulated column plausible under our procedure?

def cell_statistics_distribution(k: float, eps_ref: float, n: int, repetitions: int = 20,
                                 tables: int = 2000, *, rng: np.random.Generator) -> dict:
    """Distribution over `tables` independent simulated tables of one cell's printed statistics.

    Returns arrays ``sigma_spread``, ``eps_min``, ``eps_max`` and ``sigma_mean`` (one value per
    simulated table), from the fast path (the exact law of D~_x, so the same distribution as the
    full path), vectorised: candidates are drawn in bulk and each table takes the next
    `repetitions` accepted ones in order.
    """
    _check_cell(k, eps_ref, n, repetitions)
    tables = _checks.count("tables", tables, minimum=1)
    sr = 1.0 / k
    need = repetitions * tables
    s2_parts, d_parts = [], []
    got = 0
    while got < need:
        s2, d, okp, okn = _candidates(k, eps_ref, n, int((need - got) * 1.2) + 16, rng)
        ok = okp & okn
        s2_parts.append(s2[ok])
        d_parts.append(d[ok])
        got += int(ok.sum())
    s2 = np.concatenate(s2_parts)[:need].reshape(tables, repetitions)
    d = np.concatenate(d_parts)[:need].reshape(tables, repetitions)
    sig = np.sqrt(d - s2)
    e = model_eps(d, n, sr, eps_ref)
    return {"sigma_spread": np.max(np.abs(sig - 1.0), axis=1), "eps_min": e.min(axis=1),
            "eps_max": e.max(axis=1), "sigma_mean": sig.mean(axis=1)}


@dataclass(frozen=True)
class Plausibility:
    """Where the paper's printed value of each statistic falls in our simulated distribution.

    ``quantiles[stat]`` is the fraction of our simulated tables whose statistic is <= the
    paper's value (0.5 = typical; near 0 or 1 = unusual). ``ranges[stat]`` is our central 99%
    interval. Rounding of the printed digits is allowed for: the quantile is evaluated at both
    ends of the printed value's rounding interval, and a cell is ``consistent`` when that
    interval meets our central 99.8% interval for all three statistics.
    """

    k: float
    eps_ref: float
    n: int
    quantiles: dict
    ranges: dict
    consistent: bool

    def to_dict(self) -> dict:
        return {"k": self.k, "eps_ref": self.eps_ref, "n": self.n, "quantiles": self.quantiles,
                "ranges": self.ranges, "consistent": self.consistent}


def _rounding_interval(printed: str) -> tuple[float, float]:
    dec = len(printed.split(".")[1]) if "." in printed else 0
    h = 0.5 * 10.0 ** (-dec)
    v = float(printed)
    return v - h, v + h


def table2_plausibility(tables: int = 2000, repetitions: int = 20, *,
                        rng: np.random.Generator) -> tuple[Plausibility, ...]:
    """For each of the paper's 12 cells: is its printed simulated column plausible under ours?"""
    tables = _checks.count("tables", tables, minimum=1)
    repetitions = _checks.count("repetitions", repetitions, minimum=1)
    out = []
    for (k, e, n), printed in PAPER_TABLE2.items():
        dist = cell_statistics_distribution(k, e, n, repetitions, tables, rng=rng)
        q, r = {}, {}
        consistent = True
        for stat, p in (("sigma_spread", printed[0]), ("eps_min", printed[1]), ("eps_max", printed[2])):
            lo, hi = _rounding_interval(p)
            x = np.sort(dist[stat])
            q_lo = float(np.searchsorted(x, lo, side="right") / x.size)
            q_hi = float(np.searchsorted(x, hi, side="right") / x.size)
            q[stat] = [q_lo, q_hi]
            r[stat] = [float(np.quantile(x, 0.005)), float(np.quantile(x, 0.995))]
            # the printed value's rounding interval must meet our central 99.8% interval
            if q_hi < 0.001 or q_lo > 0.999:
                consistent = False
        out.append(Plausibility(float(k), float(e), int(n), q, r, consistent))
    return tuple(out)
