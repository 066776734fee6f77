"""Heading-device metrics of the standards, beside the paper's method.

Type-approval and acceptance tests of gyrocompasses and transmitting heading devices (THD) do
not speak of the sd of the tested channel but of settle point error, its RMS, repeatability,
dynamic error and follow-up error, most of them scaled by sec(latitude). This module computes
them from an aligned difference series ``x = tested - reference`` (deg) at times ``t`` (s),
the reference heading ``psi`` (deg) and, where the logs carry them, latitude, speed and course.
Every function is pure (arrays in, a frozen result out) and prints nothing.

The metrics never change the paper's verdict: each has its own limit, clause and verdict.

Definitions (stated so a reader can check them)
-----------------------------------------------
* **Steady periods**: time bins of ``STEADY_BIN_S`` (60 s) in which the reference heading
  changes by less than ``STEADY_RATE_DEG_S`` x the bin length (0.1 deg/s: 6 deg a minute).
  The rest is *dynamic* (manoeuvres; with roll data, bins where the roll sd exceeds
  ``ROLLING_SD_DEG`` count as dynamic too).
* **Settle point** (IMO A.424, A.821; ISO 8728 / ISO 22090-1): readings of the difference at
  ``interval_s`` (20 min) intervals during steady periods, each the mean of x over one steady
  bin; the settle point error is their mean, its RMS the RMS of the readings about that mean.
  The standard asks for 10 readings; fewer are used when the run is shorter and the result
  says so (``complete = False``).
* **Repeatability** between runs (run-ups): the largest deviation of a run's settle point from
  the mean of the settle points (IMO), and the largest distance between two settle points
  (ISO 22090-1: no two of 3 settle points more than 0.35 deg sec(phi) apart).
* **Dynamic error**: during dynamic periods, amplitude = sqrt(2) x the RMS of x about the settle
  point (exact for a sinusoid, conservative with noise: the reference's noise is in x) and its
  dominant frequency (the largest peak of the periodogram of x in the dynamic stretches).
* **Follow-up error**: x about the settle point binned by |rate of turn| (from ``$--ROT`` or the
  reference's heading rate): peak and RMS in [0, 10) and [10, 20] deg/s.
* **Speed error** of an uncorrected gyrocompass, ``delta = asin(V cos C / (Omega R cos phi))``
  with Omega R = ``OMEGA_R_KN`` (Earth rate 7.292115e-5 rad/s times the WGS-84 equatorial radius
  6 378 137 m = 904.08 kn); the gyro reads high by delta on northerly courses. The coefficient
  ``c`` of x on delta tells how much of it the unit leaves uncorrected (0: fully corrected,
  1: not corrected); the residual at 20 kn on a northerly course is ``|c| delta(20 kn)``.
* **Heading-dependent error**: x = A + B sin psi + C cos psi + D sin 2psi + E cos 2psi, the
  compass-deviation coefficients, by least squares on the means of contiguous time blocks
  longer than ten correlation times, so correlated errors do not pass for information; an F
  test of B..E = 0 with the blocks' degrees of freedom.

Uncertainty-aware verdicts: where a metric has an sd, ``pass`` needs value + K sd <= limit,
``fail`` needs value - K sd > limit, otherwise ``undecided`` (K = K(P) at ``P = 0.95``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from .angles import unwrap_deg, wrap180
from .jsonout import clean

__all__ = [
    "OMEGA_E_RAD_S", "EARTH_A_M", "OMEGA_R_KN", "STANDARDS",
    "sec_latitude", "speed_error_deg", "Limit", "limits_for",
    "Latitude", "latitude_summary", "steady_mask",
    "SettlePoint", "settle_point", "Repeatability", "settle_repeatability",
    "DynamicError", "dynamic_error", "FollowUpBin", "FollowUp", "follow_up_error",
    "SpeedError", "speed_error_fit", "HeadingDependence", "heading_dependence", "correction_table",
    "MetricVerdict", "StandardVerdict", "judge", "RunStandards", "evaluate_run", "campaign_verdict",
    "reference_rate",
]

OMEGA_E_RAD_S = 7.292115e-5  # Earth's rotation rate (IERS, WGS-84), rad/s
EARTH_A_M = 6378137.0  # WGS-84 equatorial semi-major axis, m
KNOT_M_S = 1852.0 / 3600.0
OMEGA_R_KN = OMEGA_E_RAD_S * EARTH_A_M / KNOT_M_S  # 904.08 kn: the "about 900 kn" of the manuals

STEADY_BIN_S = 60.0
STEADY_RATE_DEG_S = 0.1
ROLLING_SD_DEG = 1.0
SETTLE_INTERVAL_S = 1200.0
SETTLE_READINGS = 10
FOLLOW_UP_EDGES = (0.0, 10.0, 20.0)
SPEED_CHECK_KN = 20.0
VERDICT_P = 0.95
N_BLOCKS = 40  # contiguous time blocks of the block-mean fits, at most
BLOCK_TAUS = 10.0  # each block at least this many integrated autocorrelation times long
MIN_BLOCKS = 8


# --------------------------------------------------------------------------- formulas

def sec_latitude(lat_deg):
    """sec(phi) = 1 / cos(phi); NaN at the poles.

    >>> round(float(sec_latitude(60.0)), 12)
    2.0
    """
    c = np.cos(np.radians(np.asarray(lat_deg, dtype=float)))
    with np.errstate(divide="ignore"):
        s = np.where(np.abs(c) > 1e-12, 1.0 / c, np.nan)
    return s if s.ndim else float(s)


def speed_error_deg(lat_deg, speed_kn, course_deg, *, omega_r_kn=OMEGA_R_KN):
    """North speed error of an uncorrected gyrocompass, deg: asin(V cos C / (Omega R cos phi)).

    Positive on northerly courses: the gyro reads high by this much, the correction to apply
    to its heading is minus this. ``omega_r_kn`` is Earth's rate times its equatorial radius
    (904.08 kn; manuals round it to 900).

    Examples
    --------
    Raytheon Anschuetz Standard 22 NX manual, example 1: 55 deg, 16 kn, heading 345 deg,
    correction -1.7 deg:

    >>> round(float(speed_error_deg(55.0, 16.0, 345.0)), 1)
    1.7
    """
    lat = np.radians(np.asarray(lat_deg, dtype=float))
    v = np.asarray(speed_kn, dtype=float)
    c = np.radians(np.asarray(course_deg, dtype=float))
    s = v * np.cos(c) / (omega_r_kn * np.cos(lat))
    with np.errstate(invalid="ignore"):
        d = np.degrees(np.arcsin(np.where(np.abs(s) <= 1.0, s, np.nan)))
    return d if d.ndim else float(d)


# --------------------------------------------------------------------------- limits

@dataclass(frozen=True)
class Limit:
    """One limit of a standard: ``value`` deg, times sec(phi) when ``sec`` is true."""

    metric: str
    value: float
    sec: bool
    clause: str
    condition: str = ""

    def at(self, sec_phi: float) -> float:
        return self.value * (sec_phi if self.sec and math.isfinite(sec_phi) else 1.0)

    def to_dict(self) -> dict:
        return clean({"metric": self.metric, "value": self.value, "sec": self.sec,
                      "clause": self.clause, "condition": self.condition})


def _gyro(settle, clause):
    return (
        Limit("settle_point_error", settle, True, f"{clause}: settle point error"),
        Limit("settle_point_rms", 0.25, True, f"{clause}: RMS of the settle point readings"),
        Limit("repeatability", 0.25, True, "IMO A.424: settle point repeatability between run-ups"),
        Limit("settle_point_spread", 0.35, True, "ISO 22090-1: no two of 3 settle points further apart"),
        Limit("dynamic_amplitude", 1.5, True, "ISO 22090-1: dynamic error amplitude"),
        Limit("dynamic_frequency_hz", 0.033, False, "ISO 22090-1: dynamic error frequency",
              condition="where the amplitude exceeds 0.5 deg"),
        Limit("follow_up_0_10", 0.5, False, "ISO 22090-1: follow-up error, rate of turn up to 10 deg/s"),
        Limit("follow_up_10_20", 1.5, False, "ISO 22090-1: follow-up error, rate of turn 10 to 20 deg/s"),
        Limit("speed_error_residual", 0.35, True, "ISO 22090-1: residual speed error at 20 kn"),
    )


STANDARDS: dict[str, tuple[Limit, ...]] = {
    "iso22090-1-class-a": _gyro(0.75, "IMO A.424 / A.821, ISO 22090-1 (class A)"),
    "iso22090-1-class-b": _gyro(1.0, "IMO A.424 / A.821, ISO 22090-1 (class B)"),
    "imo-msc116-thd": (
        Limit("settle_point_error", 1.0, True, "IMO MSC.116(73) THD: static error"),
        Limit("dynamic_amplitude", 1.5, True, "IMO MSC.116(73) THD: dynamic error amplitude"),
        Limit("dynamic_frequency_hz", 0.033, False, "IMO MSC.116(73) THD: dynamic error frequency",
              condition="where the amplitude exceeds 0.5 deg"),
        Limit("follow_up_0_10", 0.5, False, "IMO MSC.116(73) THD: follow-up error up to 10 deg/s"),
        Limit("follow_up_10_20", 1.5, False, "IMO MSC.116(73) THD: follow-up error 10 to 20 deg/s"),
    ),
}
_SEC_DEFAULT = {lim.metric: lim.sec for lim in STANDARDS["iso22090-1-class-a"]}


def limits_for(standard="iso22090-1-class-a", limits=None) -> tuple[str, tuple[Limit, ...]]:
    """The limits that apply: a named standard, overridden or extended by a user's table.

    ``limits`` maps a metric to a number (deg; scaled by sec(phi) where the metric is scaled in
    the standards) or to ``{"value": v, "sec": bool, "clause": str}``.

    >>> name, lims = limits_for("imo-msc116-thd", {"settle_point_error": 0.5})
    >>> [(l.metric, l.value) for l in lims][:1]
    [('settle_point_error', 0.5)]
    """
    if standard is None and not limits:
        return "", ()
    if standard is not None and standard not in STANDARDS:
        raise ValueError(f"standard must be one of {', '.join(STANDARDS)}, got {standard!r}")
    base = {lim.metric: lim for lim in STANDARDS.get(standard, ())}
    for metric, spec in (limits or {}).items():
        if metric not in _SEC_DEFAULT:
            raise ValueError(f"limits: unknown metric {metric!r} (known: {', '.join(_SEC_DEFAULT)})")
        if isinstance(spec, dict):
            value, sec, clause = spec.get("value"), spec.get("sec", _SEC_DEFAULT[metric]), spec.get("clause", "user limit")
        else:
            value, sec, clause = spec, _SEC_DEFAULT[metric], "user limit"
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
            raise ValueError(f"limits.{metric} must be a positive number of degrees, got {value!r}")
        old = base.get(metric)
        base[metric] = Limit(metric, float(value), bool(sec), str(clause), old.condition if old else "")
    name = standard or "user limits"
    if standard and limits:
        name += " + user limits"
    return name, tuple(base.values())


# --------------------------------------------------------------------------- latitude

@dataclass(frozen=True, repr=False)
class Latitude:
    """Mean latitude of a run and sec(phi)."""

    mean_deg: float
    sec: float
    min_deg: float
    max_deg: float

    def to_dict(self) -> dict:
        return clean({"mean_deg": self.mean_deg, "sec": self.sec, "min_deg": self.min_deg, "max_deg": self.max_deg})

    def __repr__(self) -> str:
        return f"Latitude(mean={self.mean_deg:.4f} deg, sec={self.sec:.4f})"


def latitude_summary(lat_deg) -> Latitude:
    """Mean latitude (finite samples) and its secant.

    >>> latitude_summary([71.9, 72.1]).sec > 3
    True
    """
    lat = np.asarray(lat_deg, dtype=float)
    lat = lat[np.isfinite(lat)]
    if lat.size == 0:
        return Latitude(math.nan, math.nan, math.nan, math.nan)
    m = float(np.mean(lat))
    return Latitude(m, float(sec_latitude(m)), float(lat.min()), float(lat.max()))


# --------------------------------------------------------------------------- steady / dynamic

def _bins(t, width):
    t = np.asarray(t, dtype=float)
    b = np.floor((t - t[0]) / width).astype(np.int64)
    starts = np.flatnonzero(np.r_[True, b[1:] != b[:-1]])
    ends = np.r_[starts[1:], t.size]
    return b, starts, ends


def steady_mask(t, psi, *, roll_deg=None, bin_s=STEADY_BIN_S, rate_deg_s=STEADY_RATE_DEG_S):
    """True where the ship is on a steady course (see the module docstring), per sample.

    >>> t = np.arange(0.0, 600.0)
    >>> psi = np.where(t < 300, 10.0, 10.0 + (t - 300))  # a turn at 1 deg/s after 300 s
    >>> m = steady_mask(t, psi)
    >>> bool(m[:240].all()), bool(m[360:].any())
    (True, False)
    """
    t = np.asarray(t, dtype=float)
    u = unwrap_deg(np.asarray(psi, dtype=float))
    out = np.zeros(t.size, dtype=bool)
    if t.size == 0:
        return out
    _, starts, ends = _bins(t, bin_s)
    for a, b in zip(starts, ends):
        seg = u[a:b]
        change = float(seg.max() - seg.min()) if b > a else 0.0
        ok = change < rate_deg_s * bin_s
        if ok and roll_deg is not None:
            r = np.asarray(roll_deg[a:b], dtype=float)
            r = r[np.isfinite(r)]
            ok = r.size < 2 or float(np.std(r)) <= ROLLING_SD_DEG
        out[a:b] = ok
    return out


# --------------------------------------------------------------------------- settle point

@dataclass(frozen=True, repr=False)
class SettlePoint:
    """Settle point error (mean of the readings), its sd, the RMS of the readings about it."""

    value: float
    sd: float
    rms: float
    readings: tuple
    times: tuple
    interval_s: float
    complete: bool

    @property
    def n_readings(self) -> int:
        return len(self.readings)

    def to_dict(self) -> dict:
        return clean({"value": self.value, "sd": self.sd, "rms": self.rms, "n_readings": self.n_readings,
                      "readings": list(self.readings), "times": list(self.times),
                      "interval_s": self.interval_s, "complete": self.complete})

    def __repr__(self) -> str:
        return f"SettlePoint({self.value:.4g} deg, rms={self.rms:.3g}, readings={self.n_readings})"


def settle_point(t, x, steady, *, interval_s=SETTLE_INTERVAL_S, n_readings=SETTLE_READINGS,
                 bin_s=STEADY_BIN_S) -> SettlePoint:
    """Readings of x every ``interval_s`` during steady periods; their mean and RMS.

    Reading k is the mean of x over the first steady bin that starts at or after
    ``t0 + k interval_s`` (t0 the start of the first steady bin) and before the next reading
    is due. The sd of the settle point error is the readings' sd over sqrt(n) (readings 20 min
    apart taken as independent).

    Examples
    --------
    >>> t = np.arange(0.0, 4 * 3600.0, 1.0)
    >>> sp = settle_point(t, 0.3 + 0.0 * t, np.ones(t.size, bool))
    >>> round(sp.value, 12), sp.n_readings, sp.complete
    (0.3, 10, True)
    """
    t = np.asarray(t, dtype=float)
    x = np.asarray(x, dtype=float)
    steady = np.asarray(steady, dtype=bool)
    if t.size == 0:
        return SettlePoint(math.nan, math.nan, math.nan, (), (), interval_s, False)
    _, starts, ends = _bins(t, bin_s)
    ok = np.array([steady[a:b].all() for a, b in zip(starts, ends)])
    cand = np.flatnonzero(ok)
    readings, times = [], []
    if cand.size:
        due = t[starts[cand[0]]]
        for i in cand:
            t_bin = t[starts[i]]
            if t_bin + 1e-9 < due:
                continue
            a, b = starts[i], ends[i]
            readings.append(float(np.mean(x[a:b])))
            times.append(float(t_bin))
            if len(readings) == n_readings:
                break
            due = times[0] + len(readings) * interval_s
    r = np.asarray(readings)
    if r.size == 0:
        return SettlePoint(math.nan, math.nan, math.nan, (), (), interval_s, False)
    m = float(r.mean())
    rms = float(np.sqrt(np.mean((r - m) ** 2)))
    sd = float(np.std(r, ddof=1) / math.sqrt(r.size)) if r.size > 1 else math.nan
    return SettlePoint(m, sd, rms, tuple(readings), tuple(times), float(interval_s), r.size >= n_readings)


@dataclass(frozen=True, repr=False)
class Repeatability:
    """Settle points of several runs: largest deviation from their mean and largest spread."""

    values: tuple
    deviation: float
    spread: float

    def to_dict(self) -> dict:
        return clean({"values": list(self.values), "deviation": self.deviation, "spread": self.spread})

    def __repr__(self) -> str:
        return f"Repeatability(n={len(self.values)}, deviation={self.deviation:.3g}, spread={self.spread:.3g})"


def settle_repeatability(settle_values) -> Repeatability:
    """Repeatability of settle points between runs (run-ups).

    >>> settle_repeatability([0.1, 0.3, 0.2]).spread
    0.19999999999999998
    """
    v = np.asarray([s for s in settle_values if s is not None and math.isfinite(s)], dtype=float)
    if v.size < 2:
        return Repeatability(tuple(v.tolist()), math.nan, math.nan)
    return Repeatability(tuple(v.tolist()), float(np.max(np.abs(v - v.mean()))), float(v.max() - v.min()))


# --------------------------------------------------------------------------- dynamic and follow-up

@dataclass(frozen=True, repr=False)
class DynamicError:
    """Amplitude (sqrt 2 x RMS about the settle point) and dominant frequency while manoeuvring."""

    amplitude: float
    peak: float
    frequency_hz: float
    n: int
    duration_s: float

    def to_dict(self) -> dict:
        return clean({"amplitude": self.amplitude, "peak": self.peak, "frequency_hz": self.frequency_hz,
                      "n": self.n, "duration_s": self.duration_s})

    def __repr__(self) -> str:
        return f"DynamicError(amplitude={self.amplitude:.3g} deg, f={self.frequency_hz:.3g} Hz, n={self.n})"


def _runs_of(mask):
    m = np.r_[False, np.asarray(mask, bool), False]
    d = np.diff(m.astype(np.int8))
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1)))


def dynamic_error(t, x, dynamic, *, reference_value=0.0, min_stretch=16) -> DynamicError:
    """Dynamic error during the samples where ``dynamic`` is true.

    The dominant frequency is the peak of the periodogram averaged over the dynamic stretches
    (each at least ``min_stretch`` samples, linearly detrended), excluding zero frequency.

    >>> t = np.arange(0.0, 600.0, 0.5)
    >>> d = dynamic_error(t, 1.0 * np.sin(2 * np.pi * 0.02 * t), np.ones(t.size, bool))
    >>> round(d.amplitude, 2), round(d.frequency_hz, 3)
    (1.0, 0.02)
    """
    t = np.asarray(t, dtype=float)
    e = np.asarray(x, dtype=float) - float(reference_value)
    dyn = np.asarray(dynamic, dtype=bool)
    n = int(dyn.sum())
    if n == 0:
        return DynamicError(math.nan, math.nan, math.nan, 0, 0.0)
    ed = e[dyn]
    amp = math.sqrt(2.0) * float(np.sqrt(np.mean(ed * ed)))
    stretches = [(a, b) for a, b in _runs_of(dyn) if b - a >= min_stretch]
    duration = float(sum(t[b - 1] - t[a] for a, b in _runs_of(dyn)))
    freq = math.nan
    if stretches:
        dt = float(np.median(np.diff(t)))
        L = max(b - a for a, b in stretches)
        nfft = 1 << int(math.ceil(math.log2(L)))
        f = np.fft.rfftfreq(nfft, dt)
        P = np.zeros(f.size)
        for a, b in stretches:
            s = e[a:b]
            k = np.arange(s.size)
            s = s - np.polyval(np.polyfit(k, s, 1), k)
            P += np.abs(np.fft.rfft(s * np.hanning(s.size), nfft)) ** 2
        if f.size > 1:
            freq = float(f[1 + int(np.argmax(P[1:]))])
    return DynamicError(amp, float(np.max(np.abs(ed))), freq, n, duration)


@dataclass(frozen=True)
class FollowUpBin:
    """x about the settle point for |rate of turn| in [lo, hi) deg/s."""

    lo: float
    hi: float
    n: int
    peak: float
    rms: float

    def to_dict(self) -> dict:
        return clean({"rate_from_deg_s": self.lo, "rate_to_deg_s": self.hi, "n": self.n,
                      "peak": self.peak, "rms": self.rms})


@dataclass(frozen=True, repr=False)
class FollowUp:
    """Follow-up error binned by rate of turn; ``rate_source`` says where the rate came from."""

    bins: tuple
    rate_source: str
    beyond: int

    def to_dict(self) -> dict:
        return clean({"bins": [b.to_dict() for b in self.bins], "rate_source": self.rate_source,
                      "beyond_last_bin": self.beyond})

    def __repr__(self) -> str:
        body = ", ".join(f"[{b.lo:g},{b.hi:g}): n={b.n} peak={b.peak:.3g}" for b in self.bins)
        return f"FollowUp({body})"


def follow_up_error(x, rate_deg_s, *, reference_value=0.0, edges=FOLLOW_UP_EDGES, rate_source="") -> FollowUp:
    """Peak and RMS of x - reference_value by |rate of turn| bin (the last bin closed).

    >>> fu = follow_up_error([0.1, -0.2, 1.0], [1.0, 5.0, 15.0])
    >>> [(b.n, round(b.peak, 3)) for b in fu.bins]
    [(2, 0.2), (1, 1.0)]
    """
    e = np.asarray(x, dtype=float) - float(reference_value)
    r = np.abs(np.asarray(rate_deg_s, dtype=float))
    ok = np.isfinite(r) & np.isfinite(e)
    bins = []
    for i, (lo, hi) in enumerate(zip(edges[:-1], edges[1:])):
        last = i == len(edges) - 2
        sel = ok & (r >= lo) & ((r <= hi) if last else (r < hi))
        es = e[sel]
        bins.append(FollowUpBin(float(lo), float(hi), int(es.size),
                                float(np.max(np.abs(es))) if es.size else math.nan,
                                float(np.sqrt(np.mean(es * es))) if es.size else math.nan))
    return FollowUp(tuple(bins), rate_source, int(np.sum(ok & (r > edges[-1]))))


# --------------------------------------------------------------------------- regression on block means

def _block_ols(X, y, n_blocks=N_BLOCKS):
    """Least squares on the means of contiguous time blocks: (beta, cov, residual, G).

    Blocks are at least ``BLOCK_TAUS`` integrated autocorrelation times of the residual long,
    so their means are close to independent and the classical covariance of the block-level
    fit, with G - p degrees of freedom, is honest for correlated errors (a sample-level OLS
    covariance would treat every correlated sample as new information). cov is NaN with fewer
    than ``MIN_BLOCKS`` blocks.
    """
    from .stats.autocorr import integrated_time

    n, p = X.shape
    beta0 = np.linalg.lstsq(X, y, rcond=None)[0]
    tau = max(integrated_time(y - X @ beta0).tau, 1.0)
    G = int(min(n_blocks, n / (BLOCK_TAUS * tau)))
    nan = np.full((p, p), np.nan)
    if G < max(MIN_BLOCKS, p + 3):
        return beta0, nan, y - X @ beta0, G
    edges = np.linspace(0, n, G + 1).astype(np.int64)
    sizes = np.diff(edges).astype(float)
    Xb = np.add.reduceat(X, edges[:-1], axis=0) / sizes[:, None]
    yb = np.add.reduceat(y, edges[:-1]) / sizes
    if np.linalg.matrix_rank(Xb) < p:
        return beta0, nan, y - X @ beta0, G
    beta, *_ = np.linalg.lstsq(Xb, yb, rcond=None)
    rb = yb - Xb @ beta
    s2 = float(rb @ rb) / (G - p)
    return beta, s2 * np.linalg.inv(Xb.T @ Xb), y - X @ beta, G


@dataclass(frozen=True, repr=False)
class SpeedError:
    """Coefficient of x on the expected speed error delta and the residual at 20 kn."""

    coefficient: float
    sd: float
    residual_deg: float
    residual_sd: float
    delta_range_deg: tuple
    n: int
    omega_r_kn: float = OMEGA_R_KN
    warnings: tuple = ()

    def to_dict(self) -> dict:
        return clean({"coefficient": self.coefficient, "sd": self.sd, "residual_deg": self.residual_deg,
                      "residual_sd": self.residual_sd, "delta_range_deg": list(self.delta_range_deg),
                      "n": self.n, "omega_r_kn": self.omega_r_kn, "warnings": list(self.warnings)})

    def __repr__(self) -> str:
        return f"SpeedError(c={self.coefficient:.3g} +- {self.sd:.2g}, residual={self.residual_deg:.3g} deg)"


def speed_error_fit(x, lat_deg, speed_kn, course_deg, *, n_blocks=N_BLOCKS) -> SpeedError:
    """Fit x = a + c delta (delta from :func:`speed_error_deg`): how much the unit leaves.

    ``residual_deg = |c| delta(mean latitude, 20 kn, course 0)``, compared with the standard's
    residual limit (0.35 deg sec(phi) in ISO 22090-1).
    """
    x = np.asarray(x, dtype=float)
    d = np.broadcast_to(speed_error_deg(lat_deg, speed_kn, course_deg), x.shape)
    lat = np.broadcast_to(np.asarray(lat_deg, dtype=float), x.shape)
    ok = np.isfinite(x) & np.isfinite(d)
    n = int(ok.sum())
    if n < 3:
        return SpeedError(math.nan, math.nan, math.nan, math.nan, (math.nan, math.nan), n,
                          warnings=("no speed, course or latitude to fit the speed error on",))
    X = np.column_stack([np.ones(n), d[ok]])
    warnings = []
    spread = float(np.ptp(d[ok]))
    if spread < 0.05:
        warnings.append(f"the expected speed error varies by {spread:.3g} deg only: "
                        "the coefficient is confounded with the constant bias")
        c, sd = math.nan, math.nan
    else:
        beta, cov, _, G = _block_ols(X, x[ok], n_blocks)
        c, sd = float(beta[1]), float(math.sqrt(cov[1, 1])) if np.isfinite(cov[1, 1]) else math.nan
        if not math.isfinite(sd):
            warnings.append(f"only {G} independent time blocks (at least {MIN_BLOCKS} needed): "
                            "the coefficient has no uncertainty and decides nothing")
    d20 = float(speed_error_deg(float(np.mean(lat[ok])), SPEED_CHECK_KN, 0.0))
    return SpeedError(c, sd, abs(c) * d20, sd * d20, (float(np.min(d[ok])), float(np.max(d[ok]))), n,
                      warnings=tuple(warnings))


# --------------------------------------------------------------------------- heading dependence

@dataclass(frozen=True, repr=False)
class HeadingDependence:
    """x = A + B sin psi + C cos psi + D sin 2psi + E cos 2psi with correlation-aware sds."""

    coefficients: dict
    sd: dict
    p_heading_terms: float
    sigma_before: float
    sigma_after: float
    coverage_deg: float
    confounding: float
    n: int
    n_blocks: int
    warnings: tuple = ()

    def at(self, psi_deg, *, include_constant=True):
        """The fitted error at headings ``psi_deg`` (deg)."""
        p = np.radians(np.asarray(psi_deg, dtype=float))
        c = self.coefficients
        v = c["B"] * np.sin(p) + c["C"] * np.cos(p) + c["D"] * np.sin(2 * p) + c["E"] * np.cos(2 * p)
        return v + (c["A"] if include_constant else 0.0)

    def to_dict(self) -> dict:
        d = {k: {"value": self.coefficients[k], "sd": self.sd[k]} for k in "ABCDE"}
        d.update(p_heading_terms=self.p_heading_terms, sigma_before=self.sigma_before,
                 sigma_after=self.sigma_after, coverage_deg=self.coverage_deg, confounding=self.confounding,
                 n=self.n, n_blocks=self.n_blocks, warnings=list(self.warnings))
        return clean(d)

    def __repr__(self) -> str:
        c = self.coefficients
        return (f"HeadingDependence(A={c['A']:.3g}, B={c['B']:.3g}, C={c['C']:.3g}, D={c['D']:.3g}, "
                f"E={c['E']:.3g}, p={self.p_heading_terms:.3g}, coverage={self.coverage_deg:.0f} deg)")


def _coverage_deg(psi):
    h = np.unique(np.floor(np.mod(psi, 360.0)).astype(int))
    if h.size == 0:
        return 0.0
    gaps = np.diff(np.r_[h, h[0] + 360])
    return float(360 - (gaps.max() - 1))


def heading_dependence(t, x, psi, *, n_blocks=N_BLOCKS) -> HeadingDependence:
    """Fit the compass-deviation coefficients A..E to x against the reference heading psi.

    ``p_heading_terms`` is the p value of the F test of B = C = D = E = 0 on the block-mean
    fit (F(4, G - 5), G blocks); ``coverage_deg`` is 360 minus the largest arc
    of headings never visited (1 deg bins); ``confounding`` the R^2 of time on the heading terms:
    near 1, heading and time are one variable (one long leg, a slow turn) and a drift of the
    unit passes for heading dependence.

    Examples
    --------
    >>> rng = np.random.default_rng(1)
    >>> t = np.arange(20000.0); psi = (t * 0.05) % 360
    >>> x = 0.2 + 0.5 * np.sin(np.radians(psi)) + rng.normal(0, 0.05, t.size)
    >>> hd = heading_dependence(t, x, psi)
    >>> round(hd.coefficients["B"], 2), hd.p_heading_terms < 1e-6
    (0.5, True)
    """
    from scipy import stats as st

    t = np.asarray(t, dtype=float)
    x = np.asarray(x, dtype=float)
    psi = np.asarray(psi, dtype=float)
    ok = np.isfinite(t) & np.isfinite(x) & np.isfinite(psi)
    t, x, psi = t[ok], x[ok], psi[ok]
    p = np.radians(psi)
    X = np.column_stack([np.ones(x.size), np.sin(p), np.cos(p), np.sin(2 * p), np.cos(2 * p)])
    names = "ABCDE"
    nan5 = {k: math.nan for k in names}
    if x.size < 10 or np.linalg.matrix_rank(X) < 5:
        return HeadingDependence(nan5, nan5, math.nan, float(np.std(x)) if x.size else math.nan, math.nan,
                                 _coverage_deg(psi), math.nan, int(x.size), 0,
                                 ("too few distinct headings to fit the heading terms",))
    beta, cov, res, G = _block_ols(X, x, n_blocks)
    coefs = {k: float(v) for k, v in zip(names, beta)}
    sd = {k: float(math.sqrt(cov[i, i])) if np.isfinite(cov[i, i]) else math.nan for i, k in enumerate(names)}
    pval = math.nan
    if G >= MIN_BLOCKS and np.all(np.isfinite(cov)):
        b = beta[1:]
        V = cov[1:, 1:]
        try:
            W = float(b @ np.linalg.solve(V, b))
            pval = float(st.f.sf(W / 4.0, 4, G - 5))
        except np.linalg.LinAlgError:
            pval = math.nan
    tn = (t - t.mean()) / (t.std() or 1.0)
    fit_t = X @ np.linalg.lstsq(X, tn, rcond=None)[0]
    r2 = float(1.0 - np.sum((tn - fit_t) ** 2) / max(np.sum(tn * tn), 1e-300))
    cover = _coverage_deg(psi)
    warnings = []
    if cover < 180.0:
        warnings.append(f"headings cover {cover:.0f} deg only: the heading terms are extrapolated outside it")
    if r2 > 0.8:
        warnings.append(f"heading is confounded with time (R^2 = {r2:.2f}): a drift of the unit "
                        "would pass for heading dependence; sail more headings, in both orders")
    if G < MIN_BLOCKS:
        warnings.append("too short for correlation-aware uncertainties")
    return HeadingDependence(coefs, sd, pval, float(np.std(x, ddof=1)), float(np.std(res, ddof=5)),
                             cover, r2, int(x.size), G, tuple(warnings))


def correction_table(hd: HeadingDependence, *, step_deg=10.0, include_constant=False):
    """The per-rhumb correction table (headings, corrections) that removes the fitted curve.

    The correction is *added* to the tested heading (the convention of ``align.correction``).

    >>> hd = HeadingDependence(dict(A=0.0, B=1.0, C=0.0, D=0.0, E=0.0), {}, 0.0, 1, 1, 360, 0, 1, 1)
    >>> h, c = correction_table(hd, step_deg=90)
    >>> h.tolist(), np.round(c, 12).tolist()
    ([0.0, 90.0, 180.0, 270.0], [-0.0, -1.0, -0.0, 1.0])
    """
    h = np.arange(0.0, 360.0, float(step_deg))
    return h, -hd.at(h, include_constant=include_constant)


# --------------------------------------------------------------------------- verdicts

@dataclass(frozen=True)
class MetricVerdict:
    """One metric against its limit: value, sd, limit at the run's latitude, clause, verdict."""

    metric: str
    value: float
    sd: float
    limit: float
    sec_multiple: float
    clause: str
    verdict: str
    note: str = ""
    base_limit: float = math.nan  # the X of "X deg x sec(phi)" (the standard's number)
    sec: bool = False  # the limit is scaled by sec(phi)

    def to_dict(self) -> dict:
        return clean({"metric": self.metric, "value": self.value, "sd": self.sd, "limit": self.limit,
                      "base_limit": self.base_limit, "sec": self.sec, "sec_multiple": self.sec_multiple,
                      "clause": self.clause, "verdict": self.verdict, "note": self.note})


@dataclass(frozen=True, repr=False)
class StandardVerdict:
    """Every applicable metric of a standard, and the overall verdict of the standard."""

    name: str
    metrics: tuple
    verdict: str

    def to_dict(self) -> dict:
        d = {"name": self.name, "verdict": self.verdict}
        d.update({m.metric: m.to_dict() for m in self.metrics})
        return clean(d)

    def __repr__(self) -> str:
        return f"StandardVerdict({self.name}: {self.verdict}, {len(self.metrics)} metrics)"


def _k():
    from .stats.intervals import k_factor

    return k_factor(VERDICT_P, paper_rounding=False)


def judge(metric, value, limit: Limit, sec_phi, *, sd=math.nan, strict=False, need_sd=False) -> MetricVerdict:
    """Value against a limit, uncertainty-aware where ``sd`` is finite (see the module docstring).

    ``need_sd``: an estimate whose uncertainty could not be computed (too few independent time
    blocks) is ``undecided``, never a plain pass or fail.
    """
    lim = limit.at(sec_phi)
    secm = value / sec_phi if limit.sec and math.isfinite(sec_phi) and sec_phi else math.nan
    if not math.isfinite(value):
        return MetricVerdict(metric, value, sd, lim, secm, limit.clause, "not evaluated", "no data for this metric",
                             limit.value, limit.sec)
    if need_sd and not math.isfinite(sd):
        return MetricVerdict(metric, value, sd, lim, secm, limit.clause, "undecided",
                             "no uncertainty: too few independent time blocks (a longer run or more legs)",
                             limit.value, limit.sec)
    u = _k() * sd if math.isfinite(sd) else 0.0
    over = (value - u >= lim) if strict else (value - u > lim)
    under = (value + u < lim) if strict else (value + u <= lim)
    verdict = "fail" if over else ("pass" if under else "undecided")
    return MetricVerdict(metric, value, sd, lim, secm, limit.clause, verdict, "", limit.value, limit.sec)


def _overall(metrics):
    v = [m.verdict for m in metrics if m.verdict != "not evaluated"]
    if not v:
        return "not evaluated"
    if "fail" in v:
        return "fail"
    return "undecided" if "undecided" in v else "pass"


# --------------------------------------------------------------------------- one run

@dataclass(frozen=True, repr=False)
class RunStandards:
    """The standards' heading metrics of one run (JSON keys as the issue names them)."""

    latitude: Latitude
    settle: SettlePoint
    dynamic: DynamicError
    follow_up: FollowUp
    speed_error: SpeedError | None
    heading_dependence: HeadingDependence
    standard: StandardVerdict | None
    steady_fraction: float
    warnings: tuple = field(default=())

    def to_dict(self) -> dict:
        return clean({
            "latitude": self.latitude.to_dict(),
            "settle_point": self.settle.to_dict(),
            "dynamic": self.dynamic.to_dict(),
            "follow_up": self.follow_up.to_dict(),
            "speed_error": self.speed_error.to_dict() if self.speed_error else None,
            "heading_dependence": self.heading_dependence.to_dict(),
            "standard": self.standard.to_dict() if self.standard else None,
            "steady_fraction": self.steady_fraction,
            "warnings": list(self.warnings),
        })

    def __repr__(self) -> str:
        v = self.standard.verdict if self.standard else "no standard"
        return f"RunStandards(lat={self.latitude.mean_deg:.3f}, settle={self.settle.value:.4g} deg, {v})"


def reference_rate(t, psi):
    """Reference heading rate (deg/s) at each pair (:func:`headcheck.align.rate.heading_rate`)."""
    from .align.rate import heading_rate

    return heading_rate(np.asarray(t, dtype=float), np.asarray(psi, dtype=float))


def evaluate_run(t, x, psi, *, lat_deg=None, speed_kn=None, course_deg=None, rot_deg_s=None, roll_deg=None,
                 standard="iso22090-1-class-a", limits=None) -> RunStandards:
    """All the standards' metrics of one run from its aligned arrays.

    Parameters
    ----------
    t, x, psi : array_like
        Pair times (s), difference tested - reference (deg), reference heading (deg).
    lat_deg, speed_kn, course_deg, rot_deg_s, roll_deg : array_like or float, optional
        Navigation data at the pair times (the caller aligns them). Without latitude, sec(phi)
        is taken as 1 and the result says so; without speed, no speed-error fit; without
        ``rot_deg_s`` the follow-up bins use the reference heading rate; ``course_deg``
        defaults to the reference heading.
    standard, limits
        Which limits apply (:func:`limits_for`); ``standard=None`` and no ``limits``: metrics
        without verdicts.
    """
    t = np.asarray(t, dtype=float)
    x = wrap180(np.asarray(x, dtype=float))
    psi = np.asarray(psi, dtype=float)
    warnings = []

    def arr(v):
        return None if v is None else np.broadcast_to(np.asarray(v, dtype=float), t.shape)

    lat, spd, crs, rot, roll = arr(lat_deg), arr(speed_kn), arr(course_deg), arr(rot_deg_s), arr(roll_deg)
    latitude = latitude_summary(lat) if lat is not None else Latitude(math.nan, math.nan, math.nan, math.nan)
    sec_phi = latitude.sec
    if not math.isfinite(sec_phi):
        warnings.append("no latitude in the logs: limits scaled by sec(phi) are evaluated with sec(phi) = 1")
        sec_phi = 1.0
    steady = steady_mask(t, psi, roll_deg=roll)
    settle = settle_point(t, x, steady)
    if not settle.complete:
        warnings.append(f"settle point from {settle.n_readings} readings (the standard asks for "
                        f"{SETTLE_READINGS} at {SETTLE_INTERVAL_S / 60:g} min intervals: "
                        f"{(SETTLE_READINGS - 1) * SETTLE_INTERVAL_S / 3600:g} h of steady course)")
    ref_value = settle.value if math.isfinite(settle.value) else float(np.mean(x)) if x.size else 0.0
    dynamic = dynamic_error(t, x, ~steady, reference_value=ref_value)
    if rot is not None and np.isfinite(rot).any():
        rate, source = rot, "rate of turn ($--ROT)"
    else:
        rate, source = reference_rate(t, psi), "reference heading rate"
    follow = follow_up_error(x, rate, reference_value=ref_value, rate_source=source)
    speed = None
    if spd is not None and lat is not None:
        speed = speed_error_fit(x, lat, spd, crs if crs is not None else psi)
    hd = heading_dependence(t, x, psi)
    warnings.extend(hd.warnings)

    name, lims = limits_for(standard, limits)
    verdict = None
    if lims:
        got = {
            "settle_point_error": (abs(settle.value), settle.sd),
            "settle_point_rms": (settle.rms, math.nan),
            "dynamic_amplitude": (dynamic.amplitude, math.nan),
            "follow_up_0_10": (follow.bins[0].peak, math.nan),
            "follow_up_10_20": (follow.bins[1].peak, math.nan),
            "speed_error_residual": (speed.residual_deg, speed.residual_sd) if speed else (math.nan, math.nan),
        }
        out = []
        for lim in lims:
            if lim.metric == "dynamic_frequency_hz":
                if math.isfinite(dynamic.amplitude) and dynamic.amplitude <= 0.5:
                    out.append(MetricVerdict(lim.metric, dynamic.frequency_hz, math.nan, lim.value, math.nan,
                                             lim.clause, "pass", "amplitude <= 0.5 deg: no frequency limit",
                                             lim.value, lim.sec))
                else:
                    out.append(judge(lim.metric, dynamic.frequency_hz, lim, sec_phi, strict=True))
            elif lim.metric in got:
                value, sd = got[lim.metric]
                v = judge(lim.metric, value, lim, sec_phi, sd=sd,
                          strict=lim.metric in ("settle_point_rms", "dynamic_amplitude"),
                          need_sd=lim.metric == "speed_error_residual")
                if lim.metric.startswith("settle_point") and not settle.complete and v.verdict == "pass":
                    # fewer readings than the standard's procedure: no pass on its behalf
                    v = replace(v, verdict="undecided",
                                note=f"{settle.n_readings} of {SETTLE_READINGS} readings: the standard's "
                                     f"procedure needs {(SETTLE_READINGS - 1) * SETTLE_INTERVAL_S / 3600:g} h "
                                     "of steady course")
                out.append(v)
        verdict = StandardVerdict(name, tuple(out), _overall(out))
    return RunStandards(latitude, settle, dynamic, follow, speed, hd, verdict, float(np.mean(steady)) if steady.size else math.nan,
                        tuple(warnings))


def campaign_verdict(runs_settle, sec_phi, *, standard="iso22090-1-class-a", limits=None) -> StandardVerdict | None:
    """Repeatability of the settle points across runs against the standard's limits."""
    name, lims = limits_for(standard, limits)
    rep = settle_repeatability(runs_settle)
    out = []
    for lim in lims:
        if lim.metric == "repeatability":
            out.append(judge(lim.metric, rep.deviation, lim, sec_phi))
        elif lim.metric == "settle_point_spread":
            out.append(judge(lim.metric, rep.spread, lim, sec_phi))
    return StandardVerdict(name, tuple(out), _overall(out)) if lims else None
