"""The error law: kurtosis of x, the implied kurtosis g_t of the tested error and the model.

Uses the general form (beyond the paper, see models.py)
mu4 - mu2^2 = 2 D_x^2 + g_t sigma^4 + g_r sigma_ref^4, so
g_t = (mu4 - 3 mu2^2 - g_r sigma_ref^4) / sigma^4.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import HeadcheckError
from ..stats.autocorr import LAZY_LAGS, sokal_need, sokal_window
from ._dist import norm_isf, normaltest_p
from ._run import DETECTION_ALPHA, Run, asdict, chunks

__all__ = ["ErrorLaw", "error_law", "MODEL_NAME"]

#: Error model of (tested law, reference law) (models.py names).
MODEL_NAME = {("normal", "normal"): "2", ("uniform", "normal"): "2a",
              ("normal", "uniform"): "2b", ("uniform", "uniform"): "2c"}

#: The normality test runs on samples taken every `stride` lags: the first lag where
#: |rho| < INDEPENDENT_RHO (nearly independent samples) ...
INDEPENDENT_RHO = 0.05
#: ... and on at most NORMALTEST_MAX samples (D'Agostino-Pearson's power is ample there).
NORMALTEST_MAX = 5000
#: ... with at least NORMALTEST_MIN samples (the test's normal approximations need ~20).
NORMALTEST_MIN = 20
#: The law's autocovariance is exact up to this lag (its first lazy try); when its rules need
#: more (x holds a slow oscillation: on the 12 h bench pair, Sokal's window never closes and
#: |rho| first drops below 0.05 at lag ~61 370), the longer lags come from block means
#: (stats.autocorr, ``coarse_beyond``): the rules sum rho^4 over those lags (tau4) and find where
#: a slowly varying rho crosses 0.05, statistics that the block means keep (tests compare them
#: with the full computation); the crossing lag may move by a few lags where rho is dominated
#: by white estimation noise, which changes the normality test's subsample, not its purpose.
LAW_EXACT_LAGS = LAZY_LAGS[1]


@dataclass(frozen=True, repr=False)
class ErrorLaw:
    """Kurtosis of x and what it implies for the tested channel's law.

    excess_kurtosis (+- excess_kurtosis_sd): g_x = mu4/mu2^2 - 3 of x, sd from the delta method
    on the sample moments times the correlation factor 1 + 2 sum rho^4. g_t (+- g_t_sd): implied
    excess kurtosis of the tested error, g_t = (mu4 - 3 mu2^2 - g_r sigma_ref^4) / sigma^4 with
    sigma^2 = D~_x - sigma_ref^2. tested_law: "normal" (g_t consistent with 0: kept also when
    uniform is consistent too, being the conservative choice), "uniform" (consistent with -6/5
    only) or "empirical". recommended_model: "2", "2a", "2b", "2c" or "empirical".
    normal_p: D'Agostino-Pearson test of x on a decimated, nearly independent subsample.
    skipped, reason : the law could not be examined on this series (constant), and why.
    doubtful : the law is not settled: the tested error's kurtosis fits neither law (or the law
    was not examined).
    """

    n: int
    excess_kurtosis: float
    excess_kurtosis_sd: float
    n_eff_kurtosis: float
    skewness: float
    sigma_ref: float
    reference_law: str
    sigma2: float
    g_t: float
    g_t_sd: float
    tested_law: str
    recommended_model: str
    normal_p: float
    normal_n: int
    decimation: int
    note: str = ""
    skipped: bool = False
    reason: str = ""

    @property
    def doubtful(self) -> bool:
        return bool(self.skipped or self.tested_law == "empirical")

    def to_dict(self) -> dict:
        d = asdict(self)
        d["doubtful"] = self.doubtful
        return d

    def __repr__(self) -> str:
        if self.skipped:
            return f"ErrorLaw(skipped: {self.reason})"
        return (f"ErrorLaw(g_x={self.excess_kurtosis:.3g}+-{self.excess_kurtosis_sd:.2g}, "
                f"g_t={self.g_t:.3g}+-{self.g_t_sd:.2g}, model {self.recommended_model})")


def _need_law(rho) -> int:
    """Sokal's window and the first |rho| < INDEPENDENT_RHO (the normality test's stride)."""
    a = sokal_need(rho)
    b = 0 if np.any(np.abs(rho) < INDEPENDENT_RHO) else rho.size
    return max(a, b) if (a or b) else 0


def _central_moments(run: Run):
    """mu2, mu3, mu4 (from the run's Moments), mu6, mu8 of the pooled samples (one fused pass
    in cache-sized chunks)."""
    mom = run.moments  # shared with the variance
    nn, mean = run.nn, mom.mean
    mu2, mu3, mu4 = mom.m2 / nn, mom.m3 / nn, mom.m4 / nn
    s6 = s8 = 0.0
    for c0, c1 in chunks([(0, nn)]):  # the pooled samples (gathered when segmented)
        dc = run.xs[c0:c1] - mean
        q = dc * dc
        q4 = q * q
        s6 += float(np.einsum("i,i->", q4, q))
        s8 += float(np.einsum("i,i->", q4, q4))
    return mu2, mu3, mu4, s6 / nn, s8 / nn


def _tested_law(g_t, g_t_sd, zc):
    """"normal", "uniform" or "empirical" for the implied kurtosis g_t +- g_t_sd."""
    from ..models import LAW_KURTOSIS

    if abs(g_t) <= zc * g_t_sd:
        return "normal", ""
    if abs(g_t - LAW_KURTOSIS["uniform"]) <= zc * g_t_sd:
        return "uniform", ""
    return "empirical", (f"The tested error's kurtosis g_t = {g_t:.3g} +- {g_t_sd:.2g} fits neither "
                         f"the normal (0) nor the uniform (-1.2) law; use the empirical model (15).")


def error_law(x, *, sigma_ref, reference_law="normal", segments=None, alpha=DETECTION_ALPHA) -> ErrorLaw:
    """Kurtosis of x, implied law of the tested error and the recommended model.

    Uses the general form (beyond the paper, see models.py)
    mu4 - mu2^2 = 2 D_x^2 + g_t sigma^4 + g_r sigma_ref^4, so
    g_t = (mu4 - 3 mu2^2 - g_r sigma_ref^4) / sigma^4.

    Parameters
    ----------
    x : differences (or a prepared diagnostics Run). sigma_ref : sd of the reference error
        (same unit as x).
    reference_law : "normal" or "uniform" (g_r = 0 or -6/5).
    segments : optional [start, stop) continuous pieces.
    alpha : level for "consistent with a law" (|g_t - g| <= z_{1-alpha/2} sd) and for the
        normality test.

    Examples
    --------
    >>> import numpy as np
    >>> rng = np.random.default_rng(2)
    >>> x = rng.uniform(-np.sqrt(3), np.sqrt(3), 200_000) - 0.5 * rng.standard_normal(200_000)
    >>> error_law(x, sigma_ref=0.5).recommended_model
    '2a'
    """
    from ..models import LAW_KURTOSIS

    if reference_law not in LAW_KURTOSIS:
        raise HeadcheckError(f"unknown reference law {reference_law!r}; use normal or uniform")
    run = Run.of(x, segments)
    nn = run.nn
    mu2, mu3, mu4, mu6, mu8 = _central_moments(run)
    if not mu2 > 0:
        nan = float("nan")
        return ErrorLaw(
            n=int(nn), excess_kurtosis=nan, excess_kurtosis_sd=nan, n_eff_kurtosis=nan,
            skewness=nan, sigma_ref=float(sigma_ref), reference_law=reference_law, sigma2=nan,
            g_t=nan, g_t_sd=nan, tested_law="normal",
            recommended_model=MODEL_NAME[("normal", reference_law)], normal_p=nan, normal_n=0,
            decimation=0, note="", skipped=True, reason="the series is constant")
    g_x = mu4 / mu2**2 - 3.0
    # delta method for b2 = mu4 / mu2^2 (symmetric law; for the normal law this is 24/n)
    vb = ((mu8 - mu4**2) / mu2**4 - 4 * mu4 * (mu6 - mu4 * mu2) / mu2**5
          + 4 * mu4**2 * (mu4 - mu2**2) / mu2**6)
    g = _autocov_law(run)
    rho = g / g[0]
    r2 = rho * rho
    M = sokal_window(r2).window
    r2 = r2[1 : M + 1]
    tau4 = 1.0 + 2.0 * float(np.einsum("i,i->", r2, r2))
    del r2
    sd_gx = math.sqrt(max(vb, 0.0) / nn * tau4)
    var = mu2 * nn / (nn - 1)
    g_r = LAW_KURTOSIS[reference_law]
    s2 = var - sigma_ref**2
    zc = norm_isf(alpha / 2)
    if s2 > 0:
        g_t = (mu4 - 3 * mu2**2 - g_r * sigma_ref**4) / s2**2
        g_t_sd = sd_gx * mu2**2 / s2**2
        law, note = _tested_law(g_t, g_t_sd, zc)
    else:
        g_t = g_t_sd = float("nan")
        law = "normal"
        note = ("D~_x <= sigma_ref^2: the tested error is not resolved, its law cannot be "
                "inferred; the normal law (conservative) is assumed.")
    model = "empirical" if law == "empirical" else MODEL_NAME[(law, reference_law)]
    # normality test on a nearly independent subsample: stride = first lag with |rho| < 0.05
    below = np.nonzero(np.abs(rho) < INDEPENDENT_RHO)[0]
    stride = int(below[0]) if below.size else max(1, rho.size)
    stride = max(stride, int(math.ceil(nn / NORMALTEST_MAX)))
    z = run.xs[::stride]
    normal_p = normaltest_p(z) if z.size >= NORMALTEST_MIN else float("nan")
    return ErrorLaw(
        n=int(nn), excess_kurtosis=float(g_x), excess_kurtosis_sd=float(sd_gx),
        n_eff_kurtosis=float(nn / tau4), skewness=float(mu3 / mu2**1.5),
        sigma_ref=float(sigma_ref), reference_law=reference_law, sigma2=float(s2),
        g_t=float(g_t), g_t_sd=float(g_t_sd), tested_law=law, recommended_model=model,
        normal_p=normal_p, normal_n=int(z.size), decimation=stride, note=note)


def _autocov_law(run: Run):
    """Autocovariance of the centred x as far as the law's rules need: the variance's, when
    it was computed for x itself and reaches far enough, else a new one (exact up to
    LAW_EXACT_LAGS, beyond from block means; x centred as the transform reads it)."""
    g = run.acov_if_cached(("res0", ()))
    if g is not None and g[0] > 0 and _need_law(g / g[0]) == 0:
        return g
    return run.lazy_acov(run.x, _need_law, start_lag=LAW_EXACT_LAGS,
                         coarse_beyond=LAW_EXACT_LAGS, shift=run.moments.mean)
