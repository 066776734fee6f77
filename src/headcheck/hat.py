"""N-cornered hat: each channel's error variance from the pairwise differences of N >= 3 channels.

Beyond the paper (issue #6). The paper's accuracy is capped by how well sigma_ref is known
(bound (13)). With three or more heading sources the pairwise differences determine every
channel's variance without prior knowledge (Grubbs 1948, the "three-cornered hat")::

    sigma_A^2 = (V_AB + V_AC - V_BC) / 2,    V_XY = var(X - Y)

Model (channels a = 1..N, errors e_a independent with variances s_a^2)::

    E V_ab = s_a^2 + s_b^2 (- 2 c_ab if a covariance c_ab is fitted)       (3) for every pair

The m = N(N-1)/2 sample variances V (divisor n-1) are fitted by generalised least squares,
theta = G V with G = (A' W A)^-1 A' W, A the 0/1 pair-channel design (for N = 3 A is square and
G = A^-1, the classical hat). Because theta is linear in V, its covariance is G Omega G' for
any Omega = Cov(V). Two Omegas are reported:

* iid Gaussian (the analogue of (11)):  Cov(V_u, V_v) = 2 C_uv^2 / n, C the sample covariance
  matrix of the difference series (C_uv = Cov(d_u, d_v), u, v pairs);
* correlation-aware (default):  Cov(V_u, V_v) = (2/n) sum_{|h|<=L} Gamma_uv(h)^2, the Gaussian
  lag sum with cross-covariance functions Gamma of the differences; for one series this is
  n -> n_eff = n / (1 + 2 sum_h rho(h)^2). L is chosen by Sokal's automatic window
  (smallest L >= c tau(L), c = 5) on every fitted estimator. ``method="products"`` uses
  instead the lag sum of the cross-covariances of the per-sample products (d_u - mean)^2,
  which is also kurtosis-aware (the analogue of (15)).

The weights W are the inverse of the Gaussian Cov(V) implied by the current fit (two
reweighting passes from ordinary least squares); they only affect efficiency, never the
expectation (G A = I).

Prior knowledge of some channel's variance (``prior={name: (sigma_ref, eps_ref)}``) enters as
one more observation s_ref^2 = sigma_ref^2 with variance D(sigma_ref^2) = 4 eps_ref^2
sigma_ref^4, independent of the data: a joint weighted least squares. With N = 2 and a prior
this is exactly the paper's (10)/(12).

What the differences can and cannot tell (the error covariance Sigma enters the differences
only through Sigma + 1 v' + v 1', v any N-vector):

* N = 3: exactly determined; no residual. Any pairwise error covariance is absorbed into the
  variances (c_AB makes A and B look better by c_AB and C worse by c_AB) and cannot be seen.
  Negative variances are the only symptom.
* N >= 4: m - N = N(N-3)/2 residual degrees of freedom; a chi^2 test of additivity detects an
  error shared by a group of channels when at least two channels are inside and at least two
  outside the group. An error common to all channels is invisible (and harmless to the
  "independent part" interpretation); an error shared by all but one channel is
  indistinguishable from extra variance of the odd one out. Up to N(N-3)/2 covariances can be
  estimated (``covariances=[(a, b), ...]``) if the design stays of full rank.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from itertools import combinations
from typing import Iterable, Mapping, Sequence

import numpy as np

from .angles import wrap180
from .jsonout import clean as _clean
from .stats.autocorr import SOKAL_C, cross_covariance, sokal_window
from .stats.intervals import k_factor

__all__ = [
    "HatChannel", "HatPair", "HatResult", "n_cornered_hat", "hat_from_differences",
    "plan_hat", "plan_hat_var_sd", "compare_third_channel", "align_channels",
    "lag_window", "HatPlan", "ThirdChannelComparison", "ChannelAlignment",
]

# ----------------------------------------------------------------------------------------------
# results
# ----------------------------------------------------------------------------------------------


@dataclass(frozen=True, repr=False)
class HatChannel:
    """One channel's error variance from the hat.

    var can be negative (never clipped); then sigma, sigma_sd and sigma_sd_iid are NaN (None in
    JSON) and only sigma_upper is meaningful. sigma_sd is the delta-method sd var_sd / (2 sigma);
    sigma_lower/sigma_upper are the square roots of the variance interval var -+ K var_sd
    (lower clipped at 0 only for the bound), K = ``stats.intervals.k_factor(level)``.
    prior_share and var_sd_hat_only are NaN without a prior.
    """

    name: str
    var: float
    var_sd: float                 # correlation-aware when requested, else = var_sd_iid
    var_sd_iid: float
    sigma: float                  # NaN when var <= 0
    sigma_sd: float
    sigma_sd_iid: float
    sigma_lower: float
    sigma_upper: float
    n_eff: float                  # n * var_sd_iid^2 / var_sd^2 for this estimator
    z: float                      # var / var_sd
    defined: bool
    prior: tuple[float, float] | None = None   # (sigma_ref, eps_ref) if a prior was given
    prior_share: float = float("nan")          # share of var_sd^2 coming from the prior(s)
    var_sd_hat_only: float = float("nan")      # var_sd without any prior (if priors given)

    def to_dict(self) -> dict:
        return {
            "name": self.name, "var": _clean(self.var), "var_sd": _clean(self.var_sd),
            "var_sd_iid": _clean(self.var_sd_iid), "sigma": _clean(self.sigma),
            "sigma_sd": _clean(self.sigma_sd), "sigma_sd_iid": _clean(self.sigma_sd_iid),
            "sigma_lower": _clean(self.sigma_lower), "sigma_upper": _clean(self.sigma_upper),
            "n_eff": _clean(self.n_eff), "z": _clean(self.z), "defined": bool(self.defined),
            "prior": None if self.prior is None else [_clean(p) for p in self.prior],
            "prior_share": _clean(self.prior_share),
            "var_sd_hat_only": _clean(self.var_sd_hat_only),
        }

    def __repr__(self) -> str:
        if self.defined:
            return f"HatChannel({self.name}: sigma={self.sigma:.4g} +- {self.sigma_sd:.2g})"
        return f"HatChannel({self.name}: var={self.var:.3g} < 0, sigma <= {self.sigma_upper:.3g})"


@dataclass(frozen=True)
class HatPair:
    """A pair's observed V_ab = var(X_a - X_b) (divisor n-1), the fitted value and the residual."""

    a: str
    b: str
    v: float
    v_fit: float
    residual: float
    residual_sd: float            # sd of the residual (NaN where the fit is exact)
    z: float                      # residual / residual_sd

    def to_dict(self) -> dict:
        return {k: _clean(getattr(self, k)) for k in
                ("a", "b", "v", "v_fit", "residual", "residual_sd", "z")}


@dataclass(frozen=True, repr=False)
class HatResult:
    """Result of :func:`n_cornered_hat`. Variances in deg^2, sigmas in deg."""

    channels: tuple[HatChannel, ...]
    pairs: tuple[HatPair, ...]
    n: int
    correlation_aware: bool
    method: str                    # "gaussian" or "products" lag sum
    max_lag: int                   # L of the lag window (0 when not correlation-aware)
    level: float
    k: float                       # K(level), stats.intervals.k_factor (3.0 at 0.997)
    dof: int                       # residual degrees of freedom
    chi2: float                    # additivity (uncorrelated errors) statistic, NaN if dof = 0
    p_value: float
    covariances: tuple[tuple[str, str, float, float], ...] = ()   # (a, b, c_ab, sd)
    prior_checks: tuple[tuple[str, float, float, float], ...] = ()  # (name, hat var, its sd, z)
    warnings: tuple[str, ...] = ()
    notes: tuple[str, ...] = field(default_factory=tuple)

    @property
    def names(self) -> list[str]:
        return [c.name for c in self.channels]

    def channel(self, name: str) -> HatChannel:
        for c in self.channels:
            if c.name == name:
                return c
        raise KeyError(name)

    def __getitem__(self, name: str) -> HatChannel:
        return self.channel(name)

    @property
    def pairwise_var(self) -> dict[tuple[str, str], float]:
        return {(p.a, p.b): p.v for p in self.pairs}

    @property
    def any_negative(self) -> bool:
        return any(not c.defined for c in self.channels)

    def to_dict(self) -> dict:
        return {
            "n": int(self.n), "correlation_aware": bool(self.correlation_aware),
            "method": self.method, "max_lag": int(self.max_lag), "level": _clean(self.level),
            "k": _clean(self.k), "dof": int(self.dof), "chi2": _clean(self.chi2),
            "p_value": _clean(self.p_value),
            "channels": [c.to_dict() for c in self.channels],
            "pairs": [p.to_dict() for p in self.pairs],
            "covariances": [{"a": a, "b": b, "c": _clean(c), "sd": _clean(s)}
                            for a, b, c, s in self.covariances],
            "prior_checks": [{"name": nm, "hat_var": _clean(v), "hat_var_sd": _clean(s),
                              "z": _clean(z)} for nm, v, s, z in self.prior_checks],
            "warnings": list(self.warnings), "notes": list(self.notes),
        }

    def __repr__(self) -> str:
        parts = []
        for c in self.channels:
            if c.defined:
                parts.append(f"{c.name}={c.sigma:.4g}+-{c.sigma_sd:.2g}")
            else:
                parts.append(f"{c.name}<= {c.sigma_upper:.3g} (var<0)")
        chk = f", chi2={self.chi2:.3g}/{self.dof} p={self.p_value:.3g}" if self.dof else ""
        w = f", {len(self.warnings)} warning(s)" if self.warnings else ""
        return f"HatResult(n={self.n}, sigma: {', '.join(parts)}{chk}{w})"


# ----------------------------------------------------------------------------------------------
# linear algebra of the pairwise model
# ----------------------------------------------------------------------------------------------


def _pairs(N: int) -> list[tuple[int, int]]:
    return list(combinations(range(N), 2))


def _design(N: int, cov_pairs: Sequence[tuple[int, int]] = ()) -> np.ndarray:
    """Rows: pairs (a<b); columns: s_1^2..s_N^2 then the fitted covariances c_ab (coef -2)."""
    pairs = _pairs(N)
    A = np.zeros((len(pairs), N + len(cov_pairs)))
    for r, (a, b) in enumerate(pairs):
        A[r, a] = A[r, b] = 1.0
    for j, cp in enumerate(cov_pairs):
        A[pairs.index(tuple(sorted(cp))), N + j] = -2.0
    return A


def _diff_cov_from_error_cov(Sigma: np.ndarray) -> np.ndarray:
    """Cov(d_ab, d_cd) = S_ac - S_ad - S_bc + S_bd for d_ab = e_a - e_b, pairs a<b."""
    P = _pairs(Sigma.shape[0])
    a = np.array([p[0] for p in P])
    b = np.array([p[1] for p in P])
    return (Sigma[np.ix_(a, a)] - Sigma[np.ix_(a, b)] - Sigma[np.ix_(b, a)]
            + Sigma[np.ix_(b, b)])


def _error_cov(theta: np.ndarray, N: int, cov_pairs, floor: float) -> np.ndarray:
    Sigma = np.diag(np.maximum(theta[:N], floor))
    for j, (a, b) in enumerate(cov_pairs):
        Sigma[a, b] = Sigma[b, a] = theta[N + j]
    return Sigma


def _gls_operator(A: np.ndarray, Omega: np.ndarray) -> np.ndarray:
    """G = (A' W A)^-1 A' W with W = pinv(Omega) (symmetrised)."""
    Om = 0.5 * (Omega + Omega.T)
    W = np.linalg.pinv(Om, hermitian=True)
    AtW = A.T @ W
    return np.linalg.solve(AtW @ A, AtW)


def _model_weights_fit(A, obs, N, cov_pairs, n_data, prior_rows, prior_var, data_scale=1.0,
                       weights="gls", iterations=2, n=1.0):
    """Iteratively reweighted GLS; Omega for the weights from the model at the current fit."""
    m = n_data
    k = A.shape[0] - m
    # start: OLS on the data block (+ priors with a weight comparable to the data)
    G = np.linalg.pinv(A)
    theta = G @ obs
    if weights == "ols" and k == 0:
        return G
    for _ in range(iterations if weights == "gls" else 1):
        scale = max(float(np.max(np.abs(theta[:N]))), 1e-300)
        Sigma = _error_cov(theta, N, cov_pairs, floor=1e-6 * scale)
        C = _diff_cov_from_error_cov(Sigma)
        Om_data = 2.0 * C * C * data_scale / n
        if weights == "ols":
            Om_data = np.eye(m) * float(np.mean(np.diag(Om_data)))
        Om = np.zeros((m + k, m + k))
        Om[:m, :m] = Om_data
        for j in range(k):
            pv = prior_var[j]
            Om[m + j, m + j] = pv if pv > 0 else 1e-12 * max(float(np.mean(np.diag(Om_data))),
                                                             1e-300)
        G = _gls_operator(A, Om)
        theta = G @ obs
    return G


# ----------------------------------------------------------------------------------------------
# correlation-aware covariance of the sample variances
# ----------------------------------------------------------------------------------------------


def _segment_ranges(segments, n: int) -> list[tuple[int, int]]:
    """None -> one range; int labels (length n) -> runs of equal label; (start, stop) pairs or
    slices -> themselves. Ranges must lie in [0, n)."""
    if segments is None:
        return [(0, n)]
    seg = segments
    if isinstance(seg, np.ndarray) and seg.ndim == 1 and seg.size == n and n > 0 and \
            np.issubdtype(seg.dtype, np.integer):
        cuts = np.flatnonzero(np.diff(seg) != 0) + 1
        edges = np.concatenate([[0], cuts, [n]])
        return [(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:])]
    out = []
    for s in seg:
        if isinstance(s, slice):
            a, b, _ = s.indices(n)
        else:
            a, b = int(s[0]), int(s[1])
        if not 0 <= a <= b <= n:
            raise ValueError(f"segment ({a}, {b}) outside 0..{n}")
        if b > a:
            out.append((a, b))
    if not out:
        raise ValueError("segments cover no samples")
    return out


def lag_window(acf_sum_terms: np.ndarray, c: float = SOKAL_C) -> tuple[int, bool]:
    """Sokal's automatic window on the terms t(0)=1, t(h) (h>=1, already two-sided, i.e. the
    contributions of lags +h and -h): smallest L with L >= c * tau(L), tau(L) = sum_{h<=L} t(h).

    :func:`headcheck.stats.autocorr.sokal_window` on the one-sided terms t(h) / 2. Returns
    (L, found); if no such L exists within the terms, (last lag, False).
    """
    w = sokal_window(np.asarray(acf_sum_terms, dtype=float) / 2.0, c)
    return int(w.window), bool(w.converged)


def _psd(M: np.ndarray) -> tuple[np.ndarray, float]:
    """Nearest PSD matrix (negative eigenvalues set to 0) and the relative size removed."""
    M = 0.5 * (M + M.T)
    w, U = np.linalg.eigh(M)
    neg = float(-w[w < 0].sum())
    tot = float(np.abs(w).sum()) or 1.0
    return (U * np.maximum(w, 0.0)) @ U.T, neg / tot


# ----------------------------------------------------------------------------------------------
# the estimator
# ----------------------------------------------------------------------------------------------


def _validate_channels(channels: Mapping[str, np.ndarray]):
    if not isinstance(channels, Mapping):
        raise TypeError("channels must be a dict name -> array")
    names = [str(k) for k in channels]
    if len(set(names)) != len(names):
        raise ValueError("channel names must be unique")
    arrs = [np.asarray(v, dtype=float).ravel() for v in channels.values()]
    if len(arrs) < 2:
        raise ValueError(f"need at least 2 channels, got {len(arrs)}")
    n = arrs[0].size
    for nm, a in zip(names, arrs):
        if a.size != n:
            raise ValueError(f"channel {nm!r} has {a.size} samples, {names[0]!r} has {n}: "
                             "channels must be aligned on a common time base")
    return names, np.vstack(arrs)


def n_cornered_hat(channels: Mapping[str, np.ndarray], *, segments=None,
                   correlation_aware: bool = True,
                   prior: Mapping[str, tuple[float, float]] | None = None,
                   covariances: Iterable[tuple[str, str]] = (), level: float = 0.95,
                   method: str = "gaussian", max_lag: int | None = None,
                   weights: str = "gls", wrap: bool = True, unit: str = "deg") -> HatResult:
    """Each channel's error variance and sd from the pairwise differences of N channels.

    Parameters
    ----------
    channels : dict name -> array (degrees)
        Headings (or any error-bearing series) on a common time base; only the wrapped
        pairwise differences wrap180(X_a - X_b) are used, so the true heading cancels.
        Samples where any channel is NaN are dropped and counted in ``notes``.
    segments : None, int label array (length n) or sequence of (start, stop) / slices
        Contiguous pieces of the record (gaps): lag products never cross a boundary.
    correlation_aware : bool
        Use the lag-window (n_eff) covariance of the sample variances (default) instead of
        the iid one for ``var_sd``; the iid sd is always reported as ``var_sd_iid``.
    prior : dict name -> (sigma_ref, eps_ref), optional
        Calibration knowledge of some channel(s): one more observation s^2 = sigma_ref^2 with
        variance 4 eps_ref^2 sigma_ref^4 (joint weighted least squares). With two channels
        this is the paper's (10)/(12).
    covariances : pairs (a, b)
        Error covariances to fit in addition (N >= 4; each costs one residual dof).
    level : float
        Two-sided level of the intervals (sigma_lower, sigma_upper); the upper bound given
        for an undefined (negative-variance) channel is var + K var_sd.
    method : "gaussian" or "products"
        Correlation-aware Cov(V): Gaussian lag sum (2/n) sum_h Gamma(h)^2, or the lag sum of
        the per-sample products (kurtosis-aware).
    max_lag : int, optional
        Fix the lag window L instead of Sokal's automatic choice.
    weights : "gls" or "ols"
    wrap : bool
        Wrap the pairwise differences to (-180, 180] degrees (default). Give False when the
        channels are already unwrapped differences in another unit (e.g. arcmin against a pivot).
    unit : str
        The unit of the channels' values, for the messages (default "deg").

    Returns
    -------
    HatResult

    Examples
    --------
    >>> import numpy as np
    >>> rng = np.random.default_rng(1)
    >>> n = 20000
    >>> truth = np.cumsum(rng.normal(size=n))           # the ship's heading cancels
    >>> ch = {"A": truth + rng.normal(0, 1.0, n), "B": truth + rng.normal(0, 1.0, n),
    ...       "C": truth + rng.normal(0, 0.2, n)}
    >>> r = n_cornered_hat(ch, correlation_aware=False)
    >>> [round(c.sigma, 1) for c in r.channels]
    [1.0, 1.0, 0.2]
    """
    names, X = _validate_channels(channels)
    N = len(names)
    notes = []
    good = np.all(np.isfinite(X), axis=0)
    dropped = int(good.size - good.sum())
    if dropped:
        if segments is not None:
            raise ValueError("channels contain NaN and segments were given: drop the samples "
                             "before building the segments")
        notes.append(f"{dropped} sample(s) dropped: non-finite value in some channel")
        X = X[:, good]
    pairs = _pairs(N)
    D = np.vstack([wrap180(X[a] - X[b]) if wrap else X[a] - X[b] for a, b in pairs])
    return _hat_core(names, D, segments=segments, correlation_aware=correlation_aware,
                     prior=prior, covariances=covariances, level=level, method=method,
                     max_lag=max_lag, weights=weights, notes=notes, unit=unit)


def hat_from_differences(diffs, *, pivot: str | None = None, **kw) -> HatResult:
    """The hat from difference series instead of channels.

    Parameters
    ----------
    diffs : dict
        Either ``{name: x}`` with x = X_name - X_pivot (wrapped) for every non-pivot channel
        (give ``pivot``), or ``{(a, b): x_ab}`` with x_ab = X_a - X_b over pairs that connect
        all channels (a spanning set; further pairs must be consistent with it: same series
        up to 1e-9 deg, since all pairs must come from one common time base).
    **kw : passed to :func:`n_cornered_hat`.
    """
    if not diffs:
        raise ValueError("no differences given")
    keys = list(diffs)
    if all(isinstance(k, str) for k in keys):
        if pivot is None:
            raise ValueError("give pivot= (the channel the differences are taken against)")
        if pivot in diffs:
            raise ValueError(f"pivot {pivot!r} must not be a key of diffs")
        first = np.asarray(diffs[keys[0]], dtype=float)
        ch = {pivot: np.zeros(first.size)}
        for k in keys:
            ch[k] = np.asarray(diffs[k], dtype=float)
        return n_cornered_hat(ch, **kw)
    # pair-keyed: reconstruct channel offsets from a spanning tree, check the rest
    names = []
    for a, b in keys:
        for nm in (a, b):
            if nm not in names:
                names.append(nm)
    root = names[0]
    n = np.asarray(diffs[keys[0]]).size
    val = {root: np.zeros(n)}
    remaining = list(keys)
    progress = True
    while remaining and progress:
        progress = False
        for k in list(remaining):
            a, b = k
            x = np.asarray(diffs[k], dtype=float)
            if x.size != n:
                raise ValueError(f"difference {k} has {x.size} samples, expected {n}")
            if a in val and b not in val:
                val[b] = val[a] - x
            elif b in val and a not in val:
                val[a] = val[b] + x
            elif a in val and b in val:
                dev = np.max(np.abs(wrap180(val[a] - val[b] - x))) if n else 0.0
                if dev > 1e-9:
                    raise ValueError(f"difference {k} is not consistent with the others "
                                     f"(max deviation {dev:.3g} deg): pairs must share one "
                                     "common time base")
            else:
                continue
            remaining.remove(k)
            progress = True
    if remaining or len(val) != len(names):
        raise ValueError("the pairs do not connect all channels")
    return n_cornered_hat({nm: val[nm] for nm in names}, **kw)


@dataclass(frozen=True)
class _Design:
    """The linear model of one hat fit: pair-channel design, fitted covariances and priors."""

    A_data: np.ndarray           # pairs x parameters
    A: np.ndarray                # with one row per prior
    cov_pairs: tuple
    prior_rows: tuple            # channel index of each prior row
    prior_obs: tuple             # sigma_ref^2
    prior_var: tuple             # D(sigma_ref^2) = 4 eps^2 sigma^4
    prior_of: dict               # channel index -> (sigma_ref, eps_ref)

    @property
    def k_prior(self) -> int:
        return len(self.prior_rows)

    @property
    def p(self) -> int:
        return self.A_data.shape[1]


def _check_options(method, weights):
    if method not in ("gaussian", "products"):
        raise ValueError(f"method must be 'gaussian' or 'products', got {method!r}")
    if weights not in ("gls", "ols"):
        raise ValueError(f"weights must be 'gls' or 'ols', got {weights!r}")


def _build_design(names, covariances, prior) -> _Design:
    """Design matrix with the fitted covariances and the priors; ValueError if not identifiable."""
    N = len(names)
    idx = {nm: i for i, nm in enumerate(names)}
    cov_pairs = []
    for a, b in covariances:
        if a not in idx or b not in idx or a == b:
            raise ValueError(f"covariance pair ({a!r}, {b!r}) must name two different channels")
        cov_pairs.append(tuple(sorted((idx[a], idx[b]))))
    prior_rows, prior_obs, prior_var, prior_of = [], [], [], {}
    for nm, (s_ref, e_ref) in dict(prior or {}).items():
        if nm not in idx:
            raise ValueError(f"prior for unknown channel {nm!r}")
        if not (s_ref > 0 and e_ref >= 0):
            raise ValueError(f"prior for {nm!r} needs sigma_ref > 0, eps_ref >= 0")
        prior_rows.append(idx[nm])
        prior_obs.append(s_ref ** 2)
        prior_var.append(4.0 * e_ref ** 2 * s_ref ** 4)   # D(sigma_ref^2) = 4 eps^2 sigma^4
        prior_of[idx[nm]] = (float(s_ref), float(e_ref))
    A_data = _design(N, cov_pairs)
    p = A_data.shape[1]
    A = np.vstack([A_data] + [np.eye(1, p, j) for j in prior_rows]) if prior_rows else A_data
    if np.linalg.matrix_rank(A) < p:
        if N == 2 and not prior_rows:
            raise ValueError("two channels without a prior: the variances are not separable "
                             "(give prior= for one channel, or a third channel)")
        raise ValueError(f"the model is not identifiable: {p} parameters, design rank "
                         f"{np.linalg.matrix_rank(A)} (with N={N} channels at most "
                         f"{N * (N - 3) // 2} covariances can be fitted, and removing the "
                         "fitted pairs must leave every channel in a non-bipartite component)")
    return _Design(A_data, A, tuple(cov_pairs), tuple(prior_rows), tuple(prior_obs), tuple(prior_var),
                   prior_of)


#: Largest lag of the cross-covariances of the correlation-aware Cov(V) (and at most n / 4).
MAX_HAT_LAG = 200_000
_MAX_LAG_FRACTION = 4           # lags up to n / 4
_WIDE_WINDOW_FRACTION = 20      # warn when L > n / 20
_PSD_WARN = 0.01                # warn when the PSD projection removes > 1 % of the trace
_PRIOR_Z_WARN = 3.0             # |z| of a prior against the hat-only fit that is reported
_WEAK_Z = 2.0                   # variance < 2 sd above 0: the delta-method sigma_sd is unreliable


def _lag_sum(method, L, Gam, n):
    """Cov(V) from the cross-covariances up to lag L: (2/n) sum Gamma^2 (gaussian) or the
    lag sum of the products' cross-covariances / n (products)."""
    if method == "gaussian":
        S = Gam[0] * Gam[0]
        for h in range(1, L + 1):
            S = S + Gam[h] * Gam[h] + Gam[h].T * Gam[h].T
        return 2.0 * S / n
    S = Gam[0].copy()
    for h in range(1, L + 1):
        S = S + Gam[h] + Gam[h].T
    return S / n


def _cross_cov(Z, ranges, hcap, n):
    """Gamma[h, u, v] = (1/n) sum_t Z_u(t+h) Z_v(t) within segments (stats.autocorr's
    cross_covariance, whose divisor is the samples in segments of >= 2, rescaled to n)."""
    N_seg = sum(b - a for a, b in ranges if b - a >= 2)
    return cross_covariance(Z, hcap, [r for r in ranges if r[1] - r[0] >= 2]) * (N_seg / n)


def _sokal_lag(Gd, Gam, method, hcap, n, warnings):
    """Sokal's window L: the largest over the fitted estimators g (rows of Gd) of the window on
    the lag terms of g' Cov(V) g."""
    Ls, found_all = [], True
    for g in Gd:
        if method == "gaussian":
            s0 = g @ (Gam[0] * Gam[0]) @ g
            terms = np.einsum("u,huv,v->h", g, Gam * Gam, g)
            terms[1:] += np.einsum("u,hvu,v->h", g, Gam[1:] * Gam[1:], g)
        else:
            s0 = g @ Gam[0] @ g
            terms = np.einsum("u,huv,v->h", g, Gam, g)
            terms[1:] *= 2.0
        if not s0 > 0:
            continue
        Lk, found = lag_window(terms / s0)
        Ls.append(Lk)
        found_all &= found
    L = max(Ls) if Ls else 0
    if not found_all:
        warnings.append(
            f"correlation time comparable to the record: Sokal's window not reached "
            f"within {hcap} lags; the correlation-aware sd is a lower bound")
    elif L > n // _WIDE_WINDOW_FRACTION:
        warnings.append(f"lag window L={L} is more than 5% of n={n}: few independent "
                        "samples, the correlation-aware sd is itself uncertain")
    return L


def _cov_of_variances(Y, ranges, n, *, correlation_aware, method, max_lag, G_pre, m, Om_iid, warnings):
    """Cov(V) used for the sds: the lag-window (correlation-aware) one, or the iid one.
    Returns (Omega, L)."""
    if not correlation_aware:
        if method == "gaussian":
            return Om_iid, 0
        Z = Y * Y - (Y * Y).mean(axis=1, keepdims=True)
        return (Z @ Z.T) / n / n, 0
    Z = Y if method == "gaussian" else (Y * Y - (Y * Y).mean(axis=1, keepdims=True))
    longest = max(b - a for a, b in ranges)
    hcap = max(1, min(longest - 1, n // _MAX_LAG_FRACTION, MAX_HAT_LAG))
    Gam = _cross_cov(Z, ranges, hcap, n)
    if max_lag is None:
        L = _sokal_lag(G_pre[:, :m], Gam, method, hcap, n, warnings)
    else:
        L = int(min(max_lag, hcap))
    Om_raw = _lag_sum(method, L, Gam, n)
    if method == "gaussian" and L > 0:
        # E[Gamma_hat(h)^2] ~ Gamma(h)^2 + (tau/n) Gamma(0)^2 (Bartlett): the 2L summed
        # squared lags inflate the sum by ~ (1 + 2L/n); same correction as diagnostics.
        Om_raw = Om_raw / (1.0 + 2.0 * L / n)
    Om, removed = _psd(Om_raw)
    if removed > _PSD_WARN:
        warnings.append(f"lag-window Cov(V) not positive semidefinite ({removed:.1%} of "
                        "its trace removed)")
    return Om, L


def _data_scale(Dg, V, N, m, n, weights, Om_iid, Om_used, correlation_aware):
    """The n -> n_eff inflation carried by the data block of the weights when priors are
    joined (1 without priors or without correlation awareness)."""
    if not (Dg.k_prior and correlation_aware):
        return 1.0
    ratios = []
    if np.linalg.matrix_rank(Dg.A_data) == Dg.p:
        Gh = _model_weights_fit(Dg.A_data, V, N, Dg.cov_pairs, m, [], [], weights=weights, n=n)
        for j in Dg.prior_rows:
            vi = Gh[j] @ Om_iid @ Gh[j]
            vc = Gh[j] @ Om_used @ Gh[j]
            if vi > 0 and vc > 0:
                ratios.append(vc / vi)
    else:   # N = 2 with a prior: the data block is one pair
        ratios.append(float(Om_used[0, 0] / Om_iid[0, 0]) if Om_iid[0, 0] > 0 else 1.0)
    return float(np.mean(ratios)) if ratios else 1.0


def _augmented(Om_data, m, prior_var):
    """Cov of the observations (the pairs' V, then the priors, independent of the data)."""
    k = len(prior_var)
    Om = np.zeros((m + k, m + k))
    Om[:m, :m] = Om_data
    for j in range(k):
        Om[m + j, m + j] = prior_var[j]
    return Om


def _residual_check(names, pairs, V, obs, A, G, theta, Om_aug, dof):
    """Pair residuals and the chi^2 test of additivity (uncorrelated errors, consistent priors)."""
    from scipy import stats

    m = len(pairs)
    fit = A @ theta
    resid = obs - fit
    Mres = np.eye(A.shape[0]) - A @ G
    Cres = Mres @ Om_aug @ Mres.T
    res_sd = np.sqrt(np.clip(np.diag(Cres), 0.0, None))
    chi2 = p_value = float("nan")
    if dof > 0:
        w, U = np.linalg.eigh(0.5 * (Cres + Cres.T))
        order = np.argsort(w)[::-1][:dof]
        w, U = w[order], U[:, order]
        if np.all(w > 0):
            proj = U.T @ resid
            chi2 = float(np.sum(proj * proj / w))
            p_value = float(stats.chi2.sf(chi2, dof))
    tol = 1e-9 * max(float(np.max(np.abs(obs))), 1e-300)
    pair_objs = []
    for r in range(m):
        a, b = pairs[r]
        sd = res_sd[r] if res_sd[r] > tol * 1e-3 and dof > 0 else float("nan")
        pair_objs.append(HatPair(names[a], names[b], float(V[r]), float(fit[r]),
                                 float(resid[r]), float(sd),
                                 float(resid[r] / sd) if math.isfinite(sd) else float("nan")))
    return pair_objs, chi2, p_value


def _prior_checks(names, Dg, V, N, m, n, weights, Om_used, warnings):
    """The hat-only fit against each prior (name, hat var, its sd, z) and the hat-only sds."""
    checks, hat_only_sd = [], {}
    if not (Dg.k_prior and np.linalg.matrix_rank(Dg.A_data) == Dg.p):
        return checks, hat_only_sd
    Gh = _model_weights_fit(Dg.A_data, V, N, Dg.cov_pairs, m, [], [], weights=weights, n=n)
    th_h = Gh @ V
    cov_h = Gh @ Om_used @ Gh.T
    for i in range(N):
        hat_only_sd[i] = math.sqrt(max(cov_h[i, i], 0.0))
    for j, i in enumerate(Dg.prior_rows):
        s = math.sqrt(max(cov_h[i, i] + Dg.prior_var[j], 0.0))
        z = (th_h[i] - Dg.prior_obs[j]) / s if s > 0 else float("nan")
        checks.append((names[i], float(th_h[i]), hat_only_sd[i], float(z)))
        if abs(z) > _PRIOR_Z_WARN:
            warnings.append(f"prior on {names[i]!r} disagrees with the hat: hat var "
                            f"{th_h[i]:.4g} vs prior {Dg.prior_obs[j]:.4g} (z={z:.2f})")
    return checks, hat_only_sd


def _channel(i, nm, theta, cov_used, cov_iid, n, K, Dg, G, m, hat_only_sd, level, unit, warnings):
    """One channel's result; NaN sigma (and sds) where the variance is not positive."""
    nan = float("nan")
    var = float(theta[i])
    vsd = math.sqrt(max(cov_used[i, i], 0.0))
    vsd_iid = math.sqrt(max(cov_iid[i, i], 0.0))
    n_eff = n * cov_iid[i, i] / cov_used[i, i] if cov_used[i, i] > 0 else nan
    defined = var > 0
    sigma = math.sqrt(var) if defined else nan
    ssd = vsd / (2 * sigma) if defined else nan
    ssd_iid = vsd_iid / (2 * sigma) if defined else nan
    lo = math.sqrt(max(var - K * vsd, 0.0))
    hi = math.sqrt(max(var + K * vsd, 0.0))
    z = var / vsd if vsd > 0 else nan
    share = nan
    if Dg.k_prior:
        gp = G[i, m:]
        share = float(np.sum(gp * gp * np.array(Dg.prior_var)) / cov_used[i, i]) if cov_used[i, i] > 0 else nan
    if not defined:
        msg = (f"channel {nm!r}: variance estimate {var:.4g} {unit}^2 <= 0 (z={z:.2f}); "
               f"sigma undefined, upper bound {hi:.4g} {unit} at level {level}")
        if math.isfinite(z) and z < -K:
            msg += ("; significantly negative: the uncorrelated-errors assumption is "
                    "violated (a common error between the other channels?)")
        warnings.append(msg)
    elif math.isfinite(z) and z < _WEAK_Z:
        warnings.append(f"channel {nm!r}: variance only {z:.2f} sd above zero; sigma_sd "
                        "(delta method) is unreliable, use sigma_lower/sigma_upper")
    return HatChannel(nm, var, vsd, vsd_iid, sigma, ssd, ssd_iid, lo, hi, float(n_eff), float(z), defined,
                      Dg.prior_of.get(i), share, hat_only_sd.get(i, nan))


def _fit_notes(N, dof):
    if N == 3:
        return ["N=3: the hat is exactly determined; a correlation between two channels' "
                "errors is not identifiable from the differences (c_AB lowers the "
                "estimates of A and B by c_AB and raises C's by c_AB); only negative "
                "variances can hint at it"]
    if N >= 4:
        return [f"N={N}: {dof} residual dof test additivity; an error common to all "
                "channels, or to all but one, is not detectable from differences"]
    return []


def _hat_core(names, D, *, segments, correlation_aware, prior, covariances, level, method,
              max_lag, weights, notes, unit="deg"):
    """The fit behind :func:`n_cornered_hat` on the pairwise differences D (pairs x samples)."""
    _check_options(method, weights)
    N = len(names)
    pairs = _pairs(N)
    m, n = D.shape
    if n < 3:
        raise ValueError(f"need at least 3 common samples, got {n}")
    ranges = _segment_ranges(segments, n)
    warnings: list[str] = []
    Dg = _build_design(names, covariances, prior)
    k_prior, p = Dg.k_prior, Dg.p

    # sample statistics of the pairwise differences
    mu = D.mean(axis=1)
    Y = D - mu[:, None]
    V = (Y * Y).sum(axis=1) / (n - 1)            # (4) for every pair
    C = (Y @ Y.T) / (n - 1)                      # sample covariance of the differences
    Om_iid = 2.0 * C * C / n                     # (11), Gaussian, every pair
    obs = np.concatenate([V, Dg.prior_obs]) if k_prior else V

    G_pre = _model_weights_fit(Dg.A, obs, N, Dg.cov_pairs, m, Dg.prior_rows, Dg.prior_var,
                               weights=weights, n=n)
    Om_used, L = _cov_of_variances(Y, ranges, n, correlation_aware=correlation_aware, method=method,
                                   max_lag=max_lag, G_pre=G_pre, m=m, Om_iid=Om_iid, warnings=warnings)
    data_scale = _data_scale(Dg, V, N, m, n, weights, Om_iid, Om_used, correlation_aware)
    G = _model_weights_fit(Dg.A, obs, N, Dg.cov_pairs, m, Dg.prior_rows, Dg.prior_var,
                           data_scale=data_scale, weights=weights, n=n)
    theta = G @ obs
    Om_aug_iid = _augmented(Om_iid, m, Dg.prior_var)
    Om_aug = _augmented(Om_used, m, Dg.prior_var)
    cov_iid, cov_used = G @ Om_aug_iid @ G.T, G @ Om_aug @ G.T

    dof = m + k_prior - p
    pair_objs, chi2, p_value = _residual_check(names, pairs, V, obs, Dg.A, G, theta, Om_aug, dof)
    prior_checks, hat_only_sd = _prior_checks(names, Dg, V, N, m, n, weights, Om_used, warnings)
    K = k_factor(level)
    chans = [_channel(i, nm, theta, cov_used, cov_iid, n, K, Dg, G, m, hat_only_sd, level, unit, warnings)
             for i, nm in enumerate(names)]
    if dof > 0 and math.isfinite(p_value) and p_value < 1 - level:
        worst = max((po for po in pair_objs if math.isfinite(po.z)), key=lambda po: abs(po.z),
                    default=None)
        where = f"; largest residual {worst.a}-{worst.b} (z={worst.z:.2f})" if worst else ""
        warnings.append(f"pairwise variances not additive: chi2={chi2:.3g} on {dof} dof, "
                        f"p={p_value:.3g}: correlated errors between channels (or a prior "
                        f"that disagrees){where}")
    covs = [(names[a], names[b], float(theta[N + j]), math.sqrt(max(cov_used[N + j, N + j], 0.0)))
            for j, (a, b) in enumerate(Dg.cov_pairs)]
    notes = list(notes) + _fit_notes(N, dof)
    return HatResult(tuple(chans), tuple(pair_objs), int(n), bool(correlation_aware), method,
                     int(L), float(level), float(K), int(dof), float(chi2), float(p_value),
                     tuple(covs), tuple(prior_checks), tuple(warnings), tuple(notes))


# ----------------------------------------------------------------------------------------------
# planning
# ----------------------------------------------------------------------------------------------


def plan_hat_var_sd(sigmas: Sequence[float], n: float, *, n_eff: float | None = None,
                    prior: Mapping[int, tuple[float, float]] | None = None,
                    weights: str = "gls") -> list[float]:
    """Predicted sd of each channel's variance estimate (Gaussian, independent errors).

    Cov(V) = 2 C^2 / n_eff with C the model covariance of the pairwise differences; the
    estimator's covariance is G Cov(V) G' with the GLS operator G at the true sigmas.
    ``prior`` maps a channel index to (sigma_ref, eps_ref).
    """
    s2 = np.asarray(sigmas, dtype=float) ** 2
    N = s2.size
    ne = float(n if n_eff is None else n_eff)
    if not ne > 0:
        raise ValueError("n (or n_eff) must be positive")
    if N < 2 or (N == 2 and not prior):
        raise ValueError("need N >= 3 channels, or N = 2 with a prior")
    A_data = _design(N)
    m = A_data.shape[0]
    C = _diff_cov_from_error_cov(np.diag(s2))
    Om_data = 2.0 * C * C / ne
    prior = dict(prior or {})
    rows, pv = [], []
    for i, (s_ref, e_ref) in prior.items():
        rows.append(int(i))
        pv.append(4.0 * e_ref ** 2 * s_ref ** 4)
    A = np.vstack([A_data] + [np.eye(1, N, j) for j in rows]) if rows else A_data
    Om = np.zeros((m + len(rows),) * 2)
    Om[:m, :m] = Om_data
    for j, v in enumerate(pv):
        Om[m + j, m + j] = v
    Ow = Om.copy()
    for j, v in enumerate(pv):
        if v == 0:
            Ow[m + j, m + j] = 1e-12 * float(np.mean(np.diag(Om_data)))
    if weights == "ols":
        Ow[:m, :m] = np.eye(m) * float(np.mean(np.diag(Om_data)))
    G = _gls_operator(A, Ow)
    cov = G @ Om @ G.T
    return [math.sqrt(max(c, 0.0)) for c in np.diag(cov)]


class HatPlan(tuple):
    """Predicted sds of the hat's estimates (:func:`plan_hat`): a frozen tuple of the sigma sds
    (so JSON and list-like use stay as before) with the plan's inputs as attributes.

    Attributes
    ----------
    sigma_sd, var_sd : tuple of float
        Predicted sd of each channel's sigma estimate (delta method) and variance estimate.
    sigmas : tuple of float
        The channels' sigmas assumed.
    n, n_eff : float
        Samples, and the effective number used (= n unless given).
    """

    def __new__(cls, sigma_sd, *, sigmas, n, n_eff, var_sd):
        self = super().__new__(cls, tuple(float(v) for v in sigma_sd))
        d = self.__dict__
        d["sigmas"] = tuple(float(v) for v in sigmas)
        d["n"], d["n_eff"] = float(n), float(n_eff)
        d["var_sd"] = tuple(float(v) for v in var_sd)
        return self

    def __setattr__(self, name, value):
        raise AttributeError("HatPlan is frozen")

    __delattr__ = __setattr__

    def __reduce__(self):
        return (_hat_plan, (tuple(self), self.sigmas, self.n, self.n_eff, self.var_sd))

    @property
    def sigma_sd(self) -> tuple:
        return tuple(self)

    def to_dict(self) -> dict:
        return _clean({"sigmas": list(self.sigmas), "n": self.n, "n_eff": self.n_eff,
                       "sigma_sd": list(self.sigma_sd), "var_sd": list(self.var_sd)})

    def __repr__(self) -> str:
        return f"HatPlan(n_eff={self.n_eff:.6g}, sigma_sd=[{', '.join(f'{v:.3g}' for v in self)}])"


def _hat_plan(sigma_sd, sigmas, n, n_eff, var_sd):
    return HatPlan(sigma_sd, sigmas=sigmas, n=n, n_eff=n_eff, var_sd=var_sd)


def plan_hat(sigmas: Sequence[float], n: float, *, n_eff: float | None = None,
             prior: Mapping[int, tuple[float, float]] | None = None,
             weights: str = "gls") -> HatPlan:
    """Predicted sd of each channel's sigma estimate, var_sd / (2 sigma) (delta method).

    Returns
    -------
    HatPlan
        A tuple of the sigma sds (JSON: a list, as before), with ``var_sd``, ``n_eff``... attributes.

    Examples
    --------
    >>> [round(s, 4) for s in plan_hat([1.0, 1.0, 1.0], 10_000)]   # sqrt(5/(4n)) each
    [0.0112, 0.0112, 0.0112]
    """
    vsd = plan_hat_var_sd(sigmas, n, n_eff=n_eff, prior=prior, weights=weights)
    ssd = tuple(v / (2.0 * s) for v, s in zip(vsd, sigmas))
    return HatPlan(ssd, sigmas=sigmas, n=n, n_eff=n if n_eff is None else n_eff, var_sd=vsd)


@dataclass(frozen=True, repr=False)
class ThirdChannelComparison:
    """Result of :func:`compare_third_channel` (sds of the tested channel's sigma estimate).

    ``eps_ref_equivalent`` is NaN (None in JSON) when even a perfectly known reference cannot
    match the hat with prior; ``better`` is "better_reference" or "third_channel". Indexing by
    key (``r["sd_hat"]``) reads the same values as :meth:`to_dict`.
    """

    sigma: float
    sigma_ref: float
    eps_ref: float
    sigma_3: float
    n_eff: float
    eps_ref_better: float
    sd_two_channel: float
    sd_two_channel_better_ref: float
    sd_hat: float
    sd_hat_with_prior: float
    eps_ref_equivalent: float
    better: str

    _KEYS = ("sigma", "sigma_ref", "eps_ref", "sigma_3", "n_eff", "eps_ref_better", "sd_two_channel",
             "sd_two_channel_better_ref", "sd_hat", "sd_hat_with_prior", "eps_ref_equivalent", "better")

    def to_dict(self) -> dict:
        return _clean({k: getattr(self, k) for k in self._KEYS})

    def __getitem__(self, key):
        return self.to_dict()[key]

    def __repr__(self) -> str:
        return (f"ThirdChannelComparison(two-channel {self.sd_two_channel:.3g}, hat+prior "
                f"{self.sd_hat_with_prior:.3g}: {self.better})")


def compare_third_channel(sigma: float, sigma_ref: float, eps_ref: float, sigma_3: float,
                          n: float, *, n_eff: float | None = None,
                          eps_ref_better: float = 0.0) -> ThirdChannelComparison:
    """Is a third channel (sd sigma_3) worth more than a better-calibrated reference?

    Predicted sd of the tested channel's sigma estimate:

    * ``sd_two_channel``: the paper's (12) with the given eps_ref;
    * ``sd_two_channel_better_ref``: (12) with ``eps_ref_better`` (default 0: the reference
      known exactly, the best any calibration can give);
    * ``sd_hat``: three-cornered hat of (tested, reference, third), no prior;
    * ``sd_hat_with_prior``: the hat joined with the reference's prior (sigma_ref, eps_ref);
    * ``eps_ref_equivalent``: the eps_ref that would give the two-channel method the same sd
      as ``sd_hat_with_prior`` (NaN if even a perfectly known reference cannot).

    Returns
    -------
    ThirdChannelComparison

    Examples
    --------
    >>> d = compare_third_channel(1.0, 1.5, 0.3, 1.0, 10_000)   # reference worse than tested
    >>> d.sd_hat_with_prior < d.sd_two_channel
    True
    """
    ne = float(n if n_eff is None else n_eff)
    Dx = sigma ** 2 + sigma_ref ** 2                                    # (3)

    def two(e):  # (12): D(sigma~) = (2 Dx^2/n + D(sigma_ref^2)) / (4 sigma^2)
        return math.sqrt((2 * Dx ** 2 / ne + 4 * e ** 2 * sigma_ref ** 4) / (4 * sigma ** 2))

    sd2 = two(eps_ref)
    sd2b = two(eps_ref_better)
    sdh = plan_hat([sigma, sigma_ref, sigma_3], ne)[0]
    sdhp = plan_hat([sigma, sigma_ref, sigma_3], ne, prior={1: (sigma_ref, eps_ref)})[0]
    need = 4 * sigma ** 2 * sdhp ** 2 - 2 * Dx ** 2 / ne
    eps_eq = math.sqrt(need / (4 * sigma_ref ** 4)) if need >= 0 else float("nan")
    best = min((sd2b, "better_reference"), (sdhp, "third_channel"))[1]
    return ThirdChannelComparison(float(sigma), float(sigma_ref), float(eps_ref), float(sigma_3), ne,
                                  float(eps_ref_better), sd2, sd2b, sdh, sdhp, eps_eq, best)


# ----------------------------------------------------------------------------------------------
# alignment of N channels (nearest neighbour, no interpolation)
# ----------------------------------------------------------------------------------------------


@dataclass(frozen=True, repr=False)
class ChannelAlignment:
    """N heading logs paired on the stamps of the slowest one (:func:`align_channels`).

    Unpacks as ``t, headings`` (the former tuple form).

    Attributes
    ----------
    t : ndarray
        Kept base stamps (s).
    headings : dict name -> ndarray
        Each channel's heading (deg) at the kept stamps: the base channel's own samples, the
        others' paired samples, stamp-mismatch compensated where ``rate_compensated``.
    base : str
        The time-base channel (the slowest unless chosen).
    tol, max_gap_s : float
        Pairing tolerance and gap threshold (s) (:mod:`headcheck.align.pairing`, :mod:`~headcheck.align.gaps`).
    n_base : int
        Base stamps read.
    dropped : dict
        Base stamps dropped, by "channel: reason" (every dropped stamp counted once, under the
        first channel that drops it).
    offsets : dict
        Seconds added to each channel's stamps before pairing.
    segments : list of (start, stop)
        Contiguous pieces of the kept stamps (no gap of any channel inside).
    mismatch_s : dict name -> ndarray
        t_channel - t_base of each kept pair (s, after the offsets).
    base_index : ndarray
        Index of each kept stamp in the base log.
    rate_compensated : int
        Kept stamps whose base-rate window is valid (compensated when ``compensate_rate``).
    compensate_rate : bool
    """

    t: np.ndarray
    headings: dict
    base: str
    tol: float
    max_gap_s: float
    n_base: int
    dropped: dict
    offsets: dict
    segments: list
    mismatch_s: dict
    base_index: np.ndarray
    rate_compensated: int
    compensate_rate: bool

    @property
    def n_paired(self) -> int:
        return int(self.t.size)

    def __iter__(self):
        return iter((self.t, self.headings))

    def info(self) -> dict:
        """The former ``return_info`` dict (counts, segments, mismatches, base indices)."""
        return {"base": self.base, "tol": self.tol, "n_base": self.n_base, "dropped": dict(self.dropped),
                "offsets": dict(self.offsets), "mismatch_s": self.mismatch_s, "base_index": self.base_index,
                "segments": list(self.segments), "n_paired": self.n_paired, "max_gap_s": self.max_gap_s,
                "rate_compensated": self.rate_compensated}

    def to_dict(self) -> dict:
        """The pairing summary (no arrays): base, tol, n_base, dropped, offsets, n_paired,
        max_gap_s, rate_compensated, n_segments."""
        return _clean({"base": self.base, "tol": self.tol, "n_base": self.n_base, "dropped": dict(self.dropped),
                       "offsets": dict(self.offsets), "n_paired": self.n_paired, "max_gap_s": self.max_gap_s,
                       "rate_compensated": self.rate_compensated, "n_segments": len(self.segments)})

    def __repr__(self) -> str:
        return (f"ChannelAlignment(base={self.base}, n={self.n_paired}/{self.n_base}, "
                f"segments={len(self.segments)}, compensated={self.rate_compensated})")


def align_channels(logs: Sequence, names: Sequence[str], *, tol: float | None = None,
                   base: str | None = None, offsets: Mapping[str, float] | None = None,
                   max_gap_s: float | None = None, compensate_rate: bool = True,
                   return_info: bool = False):
    """Pair N heading logs on the stamps of the slowest one (nearest sample, no interpolation).

    The rules are align()'s: each other channel is paired with the base by
    :func:`headcheck.align.pairing.nearest` (nearest sample within tol, each of its samples
    used at most once, the closer base stamp wins), gaps by :mod:`headcheck.align.gaps`
    (a step > max_gap in any channel splits the segments), and the heading change between a
    channel's sample and the base stamp is removed with the base channel's rate
    (:mod:`headcheck.align.rate`), as align() does for two channels.

    Parameters
    ----------
    logs : objects with ``.t`` (seconds, increasing) and ``.heading`` (degrees)
    names : channel names, same order
    tol : float, optional
        Largest allowed |t_channel - t_base| in seconds; default half the base channel's median
        sampling interval.
    base : name of the time-base channel; default the one with the largest median interval.
    offsets : {name: seconds} added to that channel's stamps before pairing (a known
        latency, e.g. minus :func:`headcheck.align.estimate_offset` of that channel against the
        base); default none.
    max_gap_s : float, optional
        Gap threshold (s); default GAP_PERIODS x the base channel's median interval.
    compensate_rate : bool
        Subtract omega_base x (t_channel - t_base) from each paired heading where the base
        rate window is valid (default, as align()).
    return_info : bool
        Return the former tuple ``(t, headings, info)`` (``ChannelAlignment.info()``).

    Returns
    -------
    ChannelAlignment (unpacks as ``t, headings``), or ``(t, headings, info)`` with return_info.
    """
    from .align import gaps, pairing, rate

    if len(logs) != len(names) or len(logs) < 2:
        raise ValueError("need >= 2 logs and one name per log")
    offsets = dict(offsets or {})
    unknown = set(offsets) - set(names)
    if unknown:
        raise ValueError(f"offsets for unknown channel(s) {sorted(unknown)}")
    ts = [np.asarray(lg.t, dtype=float) + float(offsets.get(nm, 0.0)) for lg, nm in zip(logs, names)]
    hs = [np.asarray(lg.heading, dtype=float) for lg in logs]
    for nm, t, h in zip(names, ts, hs):
        if t.size != h.size or t.size < 2:
            raise ValueError(f"log {nm!r}: t and heading must have equal length >= 2")
        if np.any(np.diff(t) < 0):
            raise ValueError(f"log {nm!r}: time stamps not increasing")
    periods = [gaps.median_period(t) for t in ts]
    ib = int(np.argmax(periods)) if base is None else list(names).index(base)
    tb = ts[ib]
    tol = pairing.tolerance(periods[ib], tol)
    max_gap = gaps.max_gap(periods[ib], max_gap_s)
    keep = np.ones(tb.size, bool)
    dropped: dict = {}
    picks = {}
    for i, (nm, t) in enumerate(zip(names, ts)):
        if i == ib:
            continue
        j, _ = pairing.nearest(tb, t, tol)
        outside = (tb < t[0] - tol) | (tb > t[-1] + tol)
        far = (j < 0) & ~outside
        lost = far & (pairing.nearest_distance(tb, t) <= tol)   # taken by a closer base stamp
        dropped[f"{nm}: outside its time span"] = int((outside & keep).sum())
        keep &= ~outside
        dropped[f"{nm}: no sample within tol"] = int((far & ~lost & keep).sum())
        if lost.any():
            dropped[f"{nm}: nearest sample paired with a closer base stamp"] = int((lost & keep).sum())
        keep &= ~far
        picks[nm] = j
    bi = np.flatnonzero(keep)
    t_out = tb[bi]
    om = ok = None
    n_comp = 0
    if t_out.size:
        omega, okc, _span = rate.central_rate(tb, rate.unwrap(hs[ib]), max_gap, period=periods[ib])
        om, ok = omega[bi], okc[bi]
        n_comp = int(np.count_nonzero(ok))
    headings, mismatch = {}, {}
    for i, nm in enumerate(names):
        if i == ib:
            headings[nm] = hs[i][bi]
            mismatch[nm] = np.zeros(bi.size)
            continue
        jj = picks[nm][bi]
        mismatch[nm] = ts[i][jj] - t_out
        h = hs[i][jj]
        if compensate_rate and om is not None:
            h = h - rate.mismatch_correction(om, ok, mismatch[nm])
        headings[nm] = h
    gap_lists = [gaps.gap_intervals(t, max_gap)[:2] for t in ts]
    segs = gaps.segments(t_out, max_gap, gap_lists) if t_out.size else []
    res = ChannelAlignment(t_out, headings, names[ib], float(tol), float(max_gap), int(tb.size), dropped, offsets,
                           segs, mismatch, bi, n_comp if compensate_rate else 0, bool(compensate_rate))
    if return_info:
        return res.t, res.headings, res.info()
    return res
