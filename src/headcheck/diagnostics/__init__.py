"""Checks of the paper's assumptions on one run and across runs (beyond the paper).

The paper's formulas (7), (9), (11)-(12') treat the n samples of the difference series x as
independent, and the series as stationary and ergodic, and say this must be checked. This package
checks it and replaces the iid uncertainty of D~_x by a correlation-aware one. One module per
check (the autocovariance, Sokal's window and Geyer's sequence live in
:mod:`headcheck.stats.autocorr`):

* ``variance``: :func:`variance_uncertainty` -- D(D~_x) for correlated samples. The iid value
  (11), 2 D~_x^2 / n, is multiplied by ``tau_var = 1 + 2 sum_k rho(k)^2`` (Gaussian-process
  formula) with the lag sum cut by Sokal's automatic window and the fourth moment taken from the
  data (15); overlapping batch means of (x - mean)^2 is the alternative ("obm").
  :func:`mean_uncertainty` -- sd of mean x with Geyer's initial monotone sequence estimator.
* ``periodic``: :func:`periodic_components` -- Schuler (84.4 min) and daily oscillations by
  least-squares sinusoid fits tested against neighbouring frequencies, sea-wave lines (5-20 s)
  from Welch peaks against a running-median baseline.
* ``stationarity``: :func:`stationarity` -- segment means and variances (chi-square homogeneity
  with correlation-aware standard errors) and a linear trend with a HAC standard error.
* ``homogeneity``: :func:`homogeneity` -- run-to-run equality of means (variant 2 vs 3) and
  consistency of the run-to-run spread of D~_x with the within-run uncertainty.
* ``law``: :func:`error_law` -- kurtosis of x, the implied kurtosis g_t of the tested error and
  the model.
* ``allan``: :func:`allan` -- overlapping Allan deviation of x (as "frequency"-type data).
* here: :func:`diagnose` -- all of the above for one run, with plain-language warnings and
  short ``reservations`` (assumption checks that failed, checks that could not run).

A check that cannot run on a series (constant, too short, too fragmented) says so in its result
(``skipped``, ``reason``) and never raises. The choices, formulas and their limits are described
in ``docs/diagnostics.md``. The functions named like their module (``stationarity``, ``allan``,
``homogeneity``) shadow the module attribute here: import result types from the package.
"""

from __future__ import annotations

import contextvars
import math
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np

from .._threads import cores
from ..errors import HeadcheckError
from ..stats.autocorr import SOKAL_C
from ._run import DETECTION_ALPHA, Run, asdict
from .allan import AllanResult, allan
from .homogeneity import BETWEEN_RUNS, Homogeneity, homogeneity
from .law import ErrorLaw, error_law
from .periodic import (DAILY_PERIOD_S, RANDOM_AMPLITUDE_DOF, SCHULER_PERIOD_S, WAVE_BAND_S,
                       PeriodicComponent, periodic_components)
from .stationarity import N_SEGMENTS, Stationarity, stationarity
from .variance import MeanUncertainty, VarianceUncertainty, mean_uncertainty, variance_uncertainty

__all__ = [
    "SCHULER_PERIOD_S", "DAILY_PERIOD_S", "WAVE_BAND_S", "SOKAL_C", "RANDOM_AMPLITUDE_DOF",
    "MIN_SCHULER_PERIODS", "DETECTION_ALPHA", "RESERVATIONS", "HeadcheckError",
    "VarianceUncertainty", "MeanUncertainty", "variance_uncertainty", "mean_uncertainty",
    "PeriodicComponent", "periodic_components", "Stationarity", "stationarity",
    "Homogeneity", "homogeneity", "ErrorLaw", "error_law", "AllanResult", "allan",
    "RunDiagnostics", "diagnose",
]

#: A run shorter than this many Schuler periods cannot tell a Schuler oscillation from noise.
MIN_SCHULER_PERIODS = 3
#: Warn about correlated samples when the correlation-aware sd of D~_x exceeds the iid one by
#: this factor (20 %).
CORRELATION_WARN_INFLATION = 1.2

#: The short reasons a run's (or campaign's) verdict carries as ``reservations`` (issue 13).
RESERVATIONS = {
    "nonstationary": "non-stationary run",
    "schuler": f"fewer than {MIN_SCHULER_PERIODS} Schuler periods in the run",
    "window": "lag window beyond Sokal's rule",
    "law": "error law doubtful",
    "between_runs": BETWEEN_RUNS,
}

#: Exceptions a check may raise on a degenerate series (recorded as skipped, never raised).
_DEGENERATE = (HeadcheckError, ArithmeticError, ValueError, np.linalg.LinAlgError)


@dataclass(frozen=True, repr=False)
class RunDiagnostics:
    """All checks of one run. See the module docstring and docs/diagnostics.md.

    n_eff, var_dx, var_dx_iid, var_dx_random_amplitude : from VarianceUncertainty.
    mean, mean_sd, n_eff_mean : mean x and its correlation-aware sd (variant 2/3 bias a).
    periodic : detected PeriodicComponent tuple (each with its ``dof``). stationarity :
    Stationarity. law : ErrorLaw or None (without sigma_ref). allan : AllanResult. warnings :
    plain-language warnings. reservations : short reasons that qualify a verdict on this run
    (values of :data:`RESERVATIONS`, and "<check> not computed: <why>"). skipped : check name
    -> why it could not run on this series.
    """

    n: int
    duration_s: float
    rate_hz: float
    mean: float
    mean_sd: float
    n_eff_mean: float
    var: float
    n_eff: float
    var_dx: float
    var_dx_iid: float
    var_dx_random_amplitude: float
    variance: VarianceUncertainty
    periodic: tuple
    stationarity: Stationarity
    law: ErrorLaw | None
    allan: AllanResult | None
    warnings: tuple = field(default_factory=tuple)
    reservations: tuple = ()
    skipped: dict = field(default_factory=dict, hash=False)  # (a dict: kept out of the hash)
    n_schuler_periods: float = float("nan")

    def to_dict(self) -> dict:
        return asdict(self)

    def __repr__(self) -> str:
        return (f"RunDiagnostics(n={self.n}, n_eff={self.n_eff:.4g}, sd_dx={math.sqrt(self.var_dx):.4g}"
                f" (iid {math.sqrt(self.var_dx_iid):.4g}), {len(self.periodic)} periodic, "
                f"stationary={self.stationarity.stationary}, {len(self.warnings)} warnings, "
                f"{len(self.reservations)} reservations)")


def _guarded(name, skipped, fn, fallback):
    """fn() or, when the series is degenerate for this check, fallback() and a skip reason."""
    try:
        return fn()
    except _DEGENERATE as e:
        skipped[name] = f"{type(e).__name__}: {e}" if not isinstance(e, HeadcheckError) else str(e)
        return fallback()


class _SecondThread:
    """Jobs for one worker thread; a job it has not started by the time its result is asked
    for runs in the asking thread instead (the caller is the other worker). With one core
    (headcheck._threads.cores()) every job runs in the asking thread. Exceptions propagate as
    from a direct call."""

    def __init__(self):
        self._pool = ThreadPoolExecutor(1, thread_name_prefix="headcheck-diagnose") if cores() > 1 else None
        self._calls = {}

    def submit(self, fn, *args):
        if self._pool is None:
            fut = Future()  # never started: result() runs it
        else:
            fut = self._pool.submit(contextvars.copy_context().run, fn, *args)  # the caller's numpy error state
        self._calls[fut] = (fn, args)
        return fut

    def result(self, fut):
        if fut.cancel():  # not started: run it here
            fn, args = self._calls[fut]
            return fn(*args)
        return fut.result()

    def shutdown(self):
        for fut in self._calls:
            fut.cancel()
        if self._pool is not None:
            self._pool.shutdown(wait=True)


def _iid_variance(run: Run) -> VarianceUncertainty:
    """The paper's iid D(D~_x) when the correlation-aware one cannot be computed."""
    mom = run.moments
    nn, var = mom.n, mom.var
    v11 = 2.0 * var * var / nn  # (11)
    return VarianceUncertainty(
        n=int(nn), var=float(var), var_dx_iid=float(v11),
        var_dx_iid15=float((mom.mu4 - mom.mu2**2) / nn), var_dx=float(v11), n_eff=float(nn),
        tau_var=1.0, window=0, converged=False, method="iid", var_dx_random_amplitude=float(v11))


def _iid_mean(run: Run) -> MeanUncertainty:
    mom = run.moments
    return MeanUncertainty(int(mom.n), float(math.sqrt(mom.var / mom.n)), float(mom.n), 1.0)


def _warnings_for(vu, al, per, st, law, n_sch) -> list[str]:
    """Plain-language warnings of one run."""
    warn: list[str] = []
    if not vu.var > 0:
        warn.append(
            "The difference series is constant: the two channels are identical (the same file "
            "or one channel copied into the other?) or differ by a constant; no correlation, "
            "stationarity, law or Allan check applies.")
    infl = math.sqrt(vu.var_dx / vu.var_dx_iid) if vu.var_dx_iid > 0 else float("nan")
    if infl > CORRELATION_WARN_INFLATION:
        dec = al.decimation_s if al is not None else float("nan")
        warn.append(
            f"Samples are correlated: the variance rests on n_eff = {vu.n_eff:.4g} independent "
            f"samples of n = {vu.n}, so the paper's D(D~_x) = 2 D~_x^2/n understates the sd of "
            f"D~_x {infl:.3g} times; use var_dx (or n_eff for n) in (7), (9), (11)-(12'). Samples "
            f"closer than ~{dec:.3g} s are strongly correlated, so logging faster "
            f"than ~{1.0 / dec:.3g} Hz adds little.")
    if not vu.converged and vu.method != "iid":
        warn.append(
            "The correlation of x does not die out within the run (no automatic window found), "
            "so var_dx may still be too small; look for a trend or slow oscillation, or use a "
            "longer run.")
    if n_sch < MIN_SCHULER_PERIODS:
        warn.append(
            f"The run covers only {n_sch:.2g} Schuler periods (84.4 min): a Schuler oscillation "
            f"cannot be told from noise and trend, so var_dx may be over-confident; run at least "
            f"{MIN_SCHULER_PERIODS} periods "
            f"({MIN_SCHULER_PERIODS * SCHULER_PERIOD_S / 3600:.1f} h).")
    # (a daily component in a shorter run is part of the run-to-run variation: homogeneity())
    for c in per:
        if c.removed:
            extra = vu.var_dx_random_amplitude - vu.var_dx
            warn.append(
                f"A {c.label} oscillation (period {c.period_s / 60:.4g} min, amplitude "
                f"{c.amplitude:.3g} +- {c.amplitude_sd:.2g}, {c.n_periods:.3g} periods) adds "
                f"{c.power:.3g} to D~_x; it was fitted and removed before estimating the "
                f"correlation. If its amplitude changes from run to run, one run's sd of D~_x "
                f"grows to {math.sqrt(vu.var_dx + extra):.3g}: compare runs with homogeneity().")
        elif c.label == "wave":
            warn.append(
                f"A sea-wave component (period {c.period_s:.3g} s, power {c.power:.3g}) is "
                f"present; it stays in sigma and its correlation is accounted for in var_dx.")
    if st.stationary is False:
        warn.append(
            f"The run is not stationary (p: mean {st.p_mean:.2g}, variance {st.p_var:.2g}, trend "
            f"{st.p_trend:.2g}; slope {st.trend_slope:.3g} +- {st.trend_slope_sd:.2g} per s): "
            f"D~_x mixes different regimes and the verdict is doubtful; remove the trend's cause "
            f"or split the run.")
    if law is not None and law.note:
        warn.append(law.note)
    return warn


def _reservations_for(vu, st, law, n_sch, skipped) -> list[str]:
    res = []
    if st.stationary is False:
        res.append(RESERVATIONS["nonstationary"])
    if n_sch < MIN_SCHULER_PERIODS:
        res.append(RESERVATIONS["schuler"])
    if not vu.converged and vu.method != "iid":
        res.append(RESERVATIONS["window"])
    if law is not None and law.doubtful and not law.skipped:
        res.append(RESERVATIONS["law"])
    res += [f"{name} not computed: {why}" for name, why in skipped.items()]
    return res


def diagnose(x, t, *, sigma_ref=None, reference_law="normal", segments=None,
             alpha=DETECTION_ALPHA, moments=None) -> RunDiagnostics:
    """Check one run against the paper's assumptions (independence, stationarity, law).

    Parameters
    ----------
    x : 1-D array of differences (any angle unit, consistent with sigma_ref).
    t : time stamps, s, same length (or a scalar dt).
    sigma_ref : sd of the reference error; without it the law is not examined.
    reference_law : "normal" or "uniform".
    segments : optional [start, stop) index ranges of continuous pieces (gaps between them).
    alpha : level of the detection and stationarity tests.
    moments : ``stats.Moments.from_array(x)`` when the caller has it already: the pooled moments
        of a run whose one segment covers x (else it is not used), without a pass over x.

    Returns
    -------
    RunDiagnostics. A check that cannot run on this series is listed in ``skipped`` (and in
    ``reservations``) with the reason; diagnose raises only on invalid input (fewer than 4
    samples, non-finite values, bad segments or t, unknown reference law).
    """
    from ..models import LAW_KURTOSIS

    if sigma_ref is not None and reference_law not in LAW_KURTOSIS:
        raise HeadcheckError(f"unknown reference law {reference_law!r}; use normal or uniform")
    # One prepared run shared by all steps: the sinusoid fits, the residuals and their
    # autocovariances are computed once (each public step called alone gives the same numbers).
    run = Run(x, segments, t, need_t=True, moments=moments)
    skipped: dict[str, str] = {}
    ts = run.ts
    dt = _guarded("time", skipped, lambda: run.dt, lambda: 1.0)
    rate = 1.0 / dt
    T = float(ts[-1] - ts[0]) + dt
    if "time" in skipped:  # no increasing time stamps: nothing time-based can run
        return _without_time(run, T, rate, skipped, sigma_ref, reference_law, alpha)

    per = _guarded("periodic", skipped, lambda: periodic_components(run, alpha=alpha), list)
    removed = [c for c in per if c.removed]
    # Two threads (numpy releases the GIL in its passes and transforms): this one runs the
    # variance and the mean; a second one the error law, the Allan deviation of the residual
    # (a removed sinusoid would dominate adev^2 tau near P/2) and the stationarity tests, in
    # that order, and a job it has not started when this thread is done runs here
    # (_SecondThread). What they share (the pooled moments, the fits, the residuals) is made
    # once, by whichever thread asks first, with the same code (Run.cached); their
    # autocovariances use lag hints of their own (Run.lazy_acov). Without a removed sinusoid
    # the law reuses the variance's autocovariance (both are then of x itself), so it runs
    # here, after the variance. So the numbers never depend on the threads' timing (tests
    # compare with the serial orders).
    periods = tuple(c.period_s for c in removed)
    jobs = _SecondThread()
    law_skipped: dict[str, str] = {}

    def law_check():
        if sigma_ref is None:
            return None
        got = _guarded("law", law_skipped,
                       lambda: error_law(run, sigma_ref=float(sigma_ref),
                                         reference_law=reference_law, alpha=alpha),
                       lambda: None)
        if got is not None and got.skipped:
            law_skipped.setdefault("law", got.reason)
        return got

    try:
        law_job = None
        if periods:
            _guarded("law", {}, lambda: run.moments, lambda: None)  # (a failure is the law's)
            law_job = jobs.submit(law_check)
        # the trend residual here while the law runs there (Allan and the stationarity tests
        # need it; made first by the second thread, it would wait behind the law)
        _guarded("allan", {}, lambda: run.residual1(periods), lambda: None)  # (a failure is allan's)
        allan_skipped: dict[str, str] = {}
        allan_job = jobs.submit(_guarded, "allan", allan_skipped,
                                lambda: allan(run.residual1(periods), rate, segments=segments),
                                lambda: None)
        st_skipped: dict[str, str] = {}
        st_job = jobs.submit(_guarded, "stationarity", st_skipped,
                             lambda: stationarity(run, alpha=alpha, remove=removed),
                             lambda: Stationarity.skip(st_skipped["stationarity"], alpha=alpha,
                                                       n_segments=N_SEGMENTS))
        vu = _guarded("variance", skipped, lambda: variance_uncertainty(run, periodic=removed),
                      lambda: _iid_variance(run))
        mu = _guarded("mean", skipped, lambda: mean_uncertainty(run, periodic=removed),
                      lambda: _iid_mean(run))
        law = law_check() if law_job is None else None
        st = jobs.result(st_job)  # the last submitted first: the one least likely started
        al = jobs.result(allan_job)
        if law_job is not None:
            law = jobs.result(law_job)
    finally:
        jobs.shutdown()
    # the skip reasons in the serial order of the checks
    skipped.update(st_skipped)
    if st.skipped:
        skipped.setdefault("stationarity", st.reason)
    skipped.update(law_skipped)
    skipped.update(allan_skipped)
    if al is not None and al.skipped:
        skipped.setdefault("allan", al.reason)
    n_sch = T / SCHULER_PERIOD_S
    warn = _warnings_for(vu, al, per, st, law, n_sch)
    res = _reservations_for(vu, st, law, n_sch, skipped)
    return RunDiagnostics(
        n=int(vu.n), duration_s=T, rate_hz=rate, mean=float(run.xs.mean()), mean_sd=mu.sd,
        n_eff_mean=mu.n_eff, var=vu.var, n_eff=vu.n_eff, var_dx=vu.var_dx,
        var_dx_iid=vu.var_dx_iid, var_dx_random_amplitude=vu.var_dx_random_amplitude,
        variance=vu, periodic=tuple(per), stationarity=st, law=law, allan=al,
        warnings=tuple(warn), reservations=tuple(res), skipped=dict(skipped),
        n_schuler_periods=float(n_sch))


def _without_time(run, T, rate, skipped, sigma_ref, reference_law, alpha) -> RunDiagnostics:
    """Time stamps that never increase: the checks that need no time only."""
    vu = _guarded("variance", skipped, lambda: variance_uncertainty(run),
                  lambda: _iid_variance(run))
    mu = _guarded("mean", skipped, lambda: mean_uncertainty(run), lambda: _iid_mean(run))
    why = skipped["time"]
    skipped.update(periodic=why, stationarity=why, allan=why)
    st = Stationarity.skip(why, alpha=alpha, n_segments=N_SEGMENTS)
    law = None
    if sigma_ref is not None:
        law = _guarded("law", skipped, lambda: error_law(run, sigma_ref=float(sigma_ref),
                                                         reference_law=reference_law, alpha=alpha),
                       lambda: None)
    res = _reservations_for(vu, st, law, float("nan"), skipped)
    return RunDiagnostics(
        n=int(vu.n), duration_s=T, rate_hz=rate, mean=float(run.xs.mean()), mean_sd=mu.sd,
        n_eff_mean=mu.n_eff, var=vu.var, n_eff=vu.n_eff, var_dx=vu.var_dx,
        var_dx_iid=vu.var_dx_iid, var_dx_random_amplitude=vu.var_dx_random_amplitude,
        variance=vu, periodic=(), stationarity=st, law=law, allan=None,
        warnings=(f"time stamps do not increase: {why}; only the variance, mean and law were "
                  "checked",), reservations=tuple(res), skipped=dict(skipped))
