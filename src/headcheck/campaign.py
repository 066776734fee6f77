"""A campaign: the runs, the reference, the norm; and the analyze pipeline over them.

read -> align -> difference -> statistics -> diagnostics -> method, per run; then, per tested
channel across the runs, the worst-case bounds, the verdict and the homogeneity of the runs.
The campaign file is TOML::

    title = "Sea trials 2026"
    units = "arcmin"            # units of every sigma here and of the results
    variant = 2                 # 1, 2 or 3 (table 1)
    tested_model = "normal"     # normal | uniform | empirical
    reference_model = "normal"  # normal | uniform
    P = 0.997
    M = 1.0                     # [0, 1]; 0: no dead zone, criterion (5') alone
    correlation = "auto"        # auto (correlation-aware D(D~_x)) | iid (the paper's)
    stream = false              # true: align chunk by chunk (logs larger than memory)
    tolerance_confidence = 0.95 # gamma of the tolerance bounds (content P) beside the paper's (17)
    standard = "iso22090-1-class-a"  # optional: the standards' heading metrics (headcheck.standards);
                                # also "iso22090-1-class-b", "imo-msc116-thd"
    [limits]                    # optional: own limits (deg), override or extend the standard's
    settle_point_error = 0.5    # or { value = 0.5, sec = true, clause = "contract 4.2" }
    [signature]                 # optional: the report's signature block
    lab = "Test lab"            # also engineer, unit (under test), serial, reference_unit
    [reference]
    sigma_ref = 0.6             # and one of eps_ref, var_sigma_ref2, n_cal; sigma_ref_max optional
    eps_ref = 0.05
    [norm]
    sigma_max = 2.0
    bias_max = 5.0              # optional
    [align]
    offset = "auto"             # none | auto | seconds (tested clock minus reference clock)
    max_gap_s = 1.0             # optional; also tolerance_s, interpolate, correction (a file),
                                # compensate_rate (default true: remove heading rate x stamp mismatch)
    [[runs]]
    name = "Run 1"
    channel = "gyro 1"          # optional: the tested channel's name (statistics per channel)
    tested = "run1_tested.csv"  # relative to this file, or a table {path, format, time_column,
    reference = "run1_ref.nmea" #   date_column, heading_column, time_format, unit, sentence, talker,
                                #   decimal, allow_missing_checksum, start_time, rate}
    navigation = {path = "nav.csv", lat_column = "lat", speed_column = "sog"}   # optional
    # or: difference = "run1_x.csv"
    # or three or more channels (N-cornered hat, and the paper's method for each channel
    # against the one marked reference):
    # channels = [{name = "gyro 1", path = "g1.nmea"}, {name = "INS", path = "ins.nmea", reference = true}, ...]

Every value is checked with the rules of :mod:`headcheck.options` (the same rules as the command
line's) before any file is read.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from . import __version__, method, options
from .angles import UNITS, from_deg
from .errors import HeadcheckError, InputError
from .jsonout import clean as _clean
from .models import get_model
from .reference import Reference
from .stats import Moments

__all__ = ["FileSpec", "ChannelSpec", "RunSpec", "CampaignConfig", "RunResult", "RunNavigation", "HatRun",
           "ChannelResult", "CampaignResult", "AlignmentSummary", "load_campaign", "analyze_campaign",
           "analyze_run", "analyze_hat", "pooled_estimate", "model_name", "DEFAULT_CHANNEL"]

_TOP_KEYS = {"title", "units", "variant", "tested_model", "reference_model", "model", "P", "M",
             "correlation", "stream", "tolerance_confidence", "reference", "norm", "align", "runs",
             "standard", "limits", "signature"}
_REF_KEYS = {"sigma_ref", "sigma_ref_max", "eps_ref", "var_sigma_ref2", "n_cal"}
_NORM_KEYS = {"sigma_max", "bias_max"}
_ALIGN_KEYS = {"offset", "tolerance_s", "max_gap_s", "interpolate", "correction", "compensate_rate"}
_RUN_KEYS = {"name", "channel", "tested", "reference", "difference", "channels", "navigation"}
_FILE_KEYS = {"path", *options.READER_KEYS}
_NAV_KEYS = {"path", "format", "lat_column", "lon_column", "speed_column", "course_column", "rot_column",
             "roll_column", "pitch_column", "date_column", "time_column", "time_format", "decimal", "sentence",
             "talker"}
#: The fields of the report's signature block (``[signature]``), in the order shown.
SIGNATURE_KEYS = ("lab", "engineer", "unit", "serial", "reference_unit")
#: The tested channel's name of a two-channel run that does not name it.
DEFAULT_CHANNEL = "tested"


@dataclass(frozen=True)
class FileSpec:
    """One input file and how to read it: ``options`` are the reader's keyword arguments
    (see :func:`headcheck.readers.read_heading`), passed through unchanged."""

    path: Path
    options: dict = field(default_factory=dict)

    def __post_init__(self):
        object.__setattr__(self, "path", Path(self.path))
        object.__setattr__(self, "options", {k: v for k, v in dict(self.options).items() if v is not None})

    def reader_kwargs(self) -> dict:
        """Keyword arguments for the heading readers (``column`` is the difference reader's)."""
        return {k: v for k, v in self.options.items() if k != "column"}

    def difference_kwargs(self) -> dict:
        return {k: v for k, v in self.options.items()
                if k in ("column", "time_column", "unit", "format", "decimal")}

    @property
    def format(self) -> str:
        return self.options.get("format", "auto")

    @property
    def unit(self) -> str | None:
        return self.options.get("unit")

    def key(self) -> tuple:
        return (str(self.path), tuple(sorted((k, str(v)) for k, v in self.options.items())))

    def with_navigation(self) -> "FileSpec":
        """The same file read with its navigation sentences too (NMEA logs; others unchanged)."""
        from .readers import detect_format

        fmt = self.format if self.format != "auto" else detect_format(self.path)
        if fmt != "nmea" or "navigation" in self.options:
            return self
        return FileSpec(self.path, {**self.options, "navigation": True})

    def to_dict(self) -> dict:
        return {"path": str(self.path), **{k: (str(v) if isinstance(v, Path) else v)
                                           for k, v in self.options.items()}}


@dataclass(frozen=True)
class ChannelSpec:
    """One heading channel of a multi-channel run."""

    name: str
    file: FileSpec
    reference: bool = False


@dataclass(frozen=True)
class RunSpec:
    """One run: two logs (tested, reference), a ready difference series, or N >= 3 channels.

    ``channel`` names the tested channel (statistics across runs are per channel);
    ``navigation`` an optional file with latitude / speed beside the headings.
    """

    name: str
    tested: FileSpec | None = None
    reference: FileSpec | None = None
    difference: FileSpec | None = None
    channels: tuple[ChannelSpec, ...] = ()
    channel: str = DEFAULT_CHANNEL
    navigation: FileSpec | None = None
    run: str | None = None  # the multi-channel run this pair comes from

    @property
    def reference_channel(self) -> ChannelSpec | None:
        return next((c for c in self.channels if c.reference), None)

    def pairwise(self) -> list["RunSpec"]:
        """The paper's two-channel runs of a multi-channel run: each channel against the reference."""
        ref = self.reference_channel
        if ref is None:
            return []
        return [RunSpec(f"{self.name}: {c.name} vs {ref.name}", tested=c.file, reference=ref.file,
                        channel=c.name, run=self.name, navigation=self.navigation)
                for c in self.channels if c is not ref]

    def files(self) -> dict:
        if self.channels:
            return {c.name: str(c.file.path) for c in self.channels}
        if self.difference is not None:
            return {"difference": str(self.difference.path)}
        return {"tested": str(self.tested.path), "reference": str(self.reference.path)}


@dataclass(frozen=True)
class CampaignConfig:
    """Everything an analysis needs; angles in `units`."""

    runs: tuple[RunSpec, ...]
    reference: Reference
    sigma_max: float
    units: str = "deg"
    title: str = "headcheck campaign"
    variant: int = 2
    model: str = "2"
    P: float = 0.997
    M: float = 1.0
    bias_max: float | None = None
    correlation: str = "auto"
    align: dict = field(default_factory=dict)
    source: str | None = None
    stream: bool = False
    tolerance_confidence: float = 0.95
    standard: str | None = None
    limits: dict | None = None
    signature: dict = field(default_factory=dict)

    @property
    def wants_standards(self) -> bool:
        """True when the standards' heading metrics are asked for (a standard or own limits)."""
        return self.standard is not None or bool(self.limits)

    def inputs_dict(self) -> dict:
        m = get_model(self.model)
        return {
            "reference": self.reference.to_dict(),
            "norm": {"sigma_max": self.sigma_max, "bias_max": self.bias_max},
            "variant": self.variant,
            "model": m.name,
            "tested_model": "empirical" if m.empirical else m.tested_law,
            "reference_model": m.reference_law,
            "P": self.P,
            "M": self.M,
            "correlation": self.correlation,
            "stream": self.stream,
            "tolerance_confidence": self.tolerance_confidence,
            "align": {k: (str(v) if isinstance(v, Path) else v) for k, v in self.align.items()},
            "standard": self.standard,
            "limits": self.limits,
            "signature": dict(self.signature),
            "campaign_file": self.source,
        }


def model_name(tested_model="normal", reference_model="normal", model=None) -> str:
    """The paper's model's name from the two laws (:func:`headcheck.models.model_from_laws`,
    the one home of the rule; "empirical" for the tested law takes mu4 from the data)."""
    from .models import model_from_laws

    return model_from_laws(tested_model, reference_model, model).name


# ------------------------------------------------------------------ loading
class _Toml:
    """Checks one campaign file's values with :mod:`headcheck.options`; errors name the file and key."""

    def __init__(self, path: Path, units: str | None = None):
        self.path, self.units = path, units

    def bad(self, problem) -> InputError:
        return InputError(self.path, problem)

    def value(self, name, v, where=None):
        try:
            return options.check(name, v, label=f"'{where or name}'", units=self.units)
        except options.OptionError as e:
            raise self.bad(str(e)) from None

    def keys(self, where, table, allowed):
        if not isinstance(table, dict):
            raise self.bad(f"'{where}' must be a table" if where else "the file must hold a table")
        unknown = sorted(set(table) - allowed)
        if unknown:
            raise self.bad(f"unknown key '{where + '.' if where else ''}{unknown[0]}' "
                           f"(allowed: {', '.join(sorted(allowed))})")

    def need(self, table, key, where, hint=""):
        if key not in table:
            raise self.bad(f"'{where}' is missing{hint}")
        return table[key]


def _read_toml(path: Path) -> dict:
    try:
        if path.is_dir():
            raise InputError(path, "is a directory, not a campaign file")
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputError(path, "no such campaign file") from None
    except UnicodeDecodeError:
        raise InputError(path, "not a UTF-8 text file") from None
    except OSError as e:
        raise InputError(path, f"cannot read the campaign file: {e.strerror or e}") from None
    import tomllib  # (~9 ms of imports: only for a campaign file)

    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise InputError(path, f"not valid TOML: {e}") from None


def _method_settings(v: _Toml, data: dict) -> dict:
    tm = v.value("tested_model", data.get("tested_model", "normal"))
    rm = v.value("reference_model", data.get("reference_model", "normal"))
    mdl = data.get("model")
    if mdl is not None:
        mdl = v.value("model", mdl)
    try:
        model = model_name(tm, rm, mdl)
    except ValueError as e:
        raise v.bad(f"'model': {e}") from None
    return dict(variant=v.value("variant", data.get("variant", 2)), model=model,
                P=v.value("P", data.get("P", 0.997)), M=v.value("M", data.get("M", 1.0)),
                correlation=v.value("correlation", data.get("correlation", "auto")),
                stream=v.value("stream", data.get("stream", False)),
                tolerance_confidence=v.value("tolerance_confidence", data.get("tolerance_confidence", 0.95)))


def _reference_table(v: _Toml, data: dict) -> Reference:
    ref_t = v.need(data, "reference", "reference",
                   " (the [reference] table: sigma_ref and eps_ref, var_sigma_ref2 or n_cal)")
    v.keys("reference", ref_t, _REF_KEYS)
    v.need(ref_t, "sigma_ref", "reference.sigma_ref")
    vals = {k: v.value(k, x, f"reference.{k}") for k, x in ref_t.items()}
    try:
        return Reference.from_any(vals["sigma_ref"], eps_ref=vals.get("eps_ref"),
                                  var_sigma_ref2=vals.get("var_sigma_ref2"), n_cal=vals.get("n_cal"),
                                  sigma_ref_max=vals.get("sigma_ref_max"))
    except ValueError as e:
        raise v.bad(f"[reference]: {e}") from None


def _norm_table(v: _Toml, data: dict) -> tuple[float, float | None]:
    norm = v.need(data, "norm", "norm", " (the [norm] table: sigma_max)")
    v.keys("norm", norm, _NORM_KEYS)
    sigma_max = v.value("sigma_max", v.need(norm, "sigma_max", "norm.sigma_max"), "norm.sigma_max")
    bias_max = norm.get("bias_max")
    return sigma_max, (None if bias_max is None else v.value("bias_max", bias_max, "norm.bias_max"))


def _align_table(v: _Toml, data: dict, base: Path) -> dict:
    align = data.get("align", {})
    v.keys("align", align, _ALIGN_KEYS)
    out = {k: v.value(k, x, f"align.{k}") for k, x in align.items()}
    if "correction" in out:
        out["correction"] = base / out["correction"]
    return out


def _file_spec(v: _Toml, base: Path, where, spec, allowed=_FILE_KEYS) -> FileSpec:
    if isinstance(spec, str):
        return FileSpec(path=base / spec)
    if not isinstance(spec, dict):
        raise v.bad(f"'{where}' must be a file name or a table {{path = ..., ...}}, got {spec!r}")
    v.keys(where, spec, allowed)
    path = v.value("path", v.need(spec, "path", f"{where}.path"), f"{where}.path")
    opts = {k: v.value(k, x, f"{where}.{k}") for k, x in spec.items() if k != "path"}
    return FileSpec(path=base / path, options=opts)


def _run_spec(v: _Toml, base: Path, i: int, r) -> RunSpec:
    where = f"runs[{i}]"
    v.keys(where, r, _RUN_KEYS)
    name = v.value("name", r.get("name", f"run {i + 1}"), f"{where}.name")
    channel = v.value("name", r.get("channel", DEFAULT_CHANNEL), f"{where}.channel")
    nav = None
    if "navigation" in r:
        nav = _file_spec(v, base, f"{where}.navigation", r["navigation"], _NAV_KEYS)
    if "channels" in r:
        if any(k in r for k in ("tested", "reference", "difference", "channel")):
            raise v.bad(f"'{where}': give either channels or tested + reference (or difference)")
        return RunSpec(name, channels=_channels(v, base, where, r["channels"]), navigation=nav)
    if "difference" in r:
        if "tested" in r or "reference" in r:
            raise v.bad(f"'{where}': give either difference or tested + reference, not both")
        return RunSpec(name, difference=_file_spec(v, base, f"{where}.difference", r["difference"]),
                       channel=channel, navigation=nav)
    files = {k: _file_spec(v, base, f"{where}.{k}", v.need(r, k, f"{where}.{k}"))
             for k in ("tested", "reference")}
    return RunSpec(name, channel=channel, navigation=nav, **files)


def _runs_table(v: _Toml, data: dict, base: Path) -> tuple[RunSpec, ...]:
    runs_t = data.get("runs")
    if not runs_t or not isinstance(runs_t, list):
        raise v.bad("no [[runs]] given")
    runs = [_run_spec(v, base, i, r) for i, r in enumerate(runs_t)]
    seen = set()
    for i, r in enumerate(runs):
        if r.name in seen:
            raise v.bad(f"'runs[{i}].name' repeats the run name {r.name!r}")
        seen.add(r.name)
    return tuple(runs)


def _channels(v: _Toml, base, where, chans) -> tuple[ChannelSpec, ...]:
    if not isinstance(chans, list) or len(chans) < 3:
        raise v.bad(f"'{where}.channels' must list at least 3 channels (two: use tested + reference)")
    out, names = [], set()
    for j, c in enumerate(chans):
        w = f"{where}.channels[{j}]"
        v.keys(w, c, _FILE_KEYS | {"name", "reference"})
        name = v.value("name", c.get("name", f"channel {j + 1}"), f"{w}.name")
        if name in names:
            raise v.bad(f"'{w}.name' repeats the channel name {name!r}")
        names.add(name)
        is_ref = v.value("is_reference", c.get("reference", False), f"{w}.reference")
        fs = _file_spec(v, base, w, {k: x for k, x in c.items() if k not in ("name", "reference")})
        out.append(ChannelSpec(name, fs, is_ref))
    if sum(c.reference for c in out) > 1:
        raise v.bad(f"'{where}.channels': mark at most one channel as reference")
    return tuple(out)


def load_campaign(path) -> CampaignConfig:
    """Read and validate a campaign file; errors name the file and the key.

    Every value is checked (:mod:`headcheck.options`) before any log is read.
    """
    path = Path(path)
    data = _read_toml(path)
    v = _Toml(path)
    v.keys("", data, _TOP_KEYS)
    v.units = v.value("units", data.get("units", "deg"))
    title = v.value("title", data.get("title", path.stem))
    settings = _method_settings(v, data)
    reference = _reference_table(v, data)
    sigma_max, bias_max = _norm_table(v, data)
    align = _align_table(v, data, path.parent)
    runs = _runs_table(v, data, path.parent)
    standard, limits = _standards_table(v, data)
    return CampaignConfig(runs=runs, reference=reference, sigma_max=sigma_max, units=v.units, title=title,
                          bias_max=bias_max, align=align, source=str(path), standard=standard, limits=limits,
                          signature=_signature_table(v, data), **settings)


def check_standard(standard, limits, label="standard"):
    """``(standard, limits)`` checked against :func:`headcheck.standards.limits_for` (the one home
    of the standards' names and metrics); a ValueError's text names what is wrong."""
    from . import standards

    if standard is not None and not isinstance(standard, str):
        raise ValueError(f"{label} must be one of {', '.join(standards.STANDARDS)}, got {standard!r}")
    if limits is not None and not isinstance(limits, dict):
        raise ValueError(f"'limits' must be a table of metric = degrees, got {limits!r}")
    standards.limits_for(standard, limits)
    return standard, (dict(limits) if limits else None)


def _standards_table(v: _Toml, data: dict):
    try:
        return check_standard(data.get("standard"), data.get("limits"), "'standard'")
    except ValueError as e:
        raise v.bad(str(e)) from None


def _signature_table(v: _Toml, data: dict) -> dict:
    sig = data.get("signature", {})
    v.keys("signature", sig, set(SIGNATURE_KEYS))
    return {k: v.value("title", sig[k], f"signature.{k}") for k in SIGNATURE_KEYS if k in sig}


# ------------------------------------------------------------------ results
#: Fields of the estimate copied into a run's JSON (the keys users' scripts read).
_ESTIMATE_KEYS = ("n", "mean", "mean_sd", "var", "sigma", "sigma_upper", "sigma_sd", "sigma_sd_iid", "eps",
                  "sigma_sd_floor", "n_max", "var_dx", "var_dx_iid", "bounds", "bounds_conservative",
                  "variance_decision", "direct_decision", "eps_decision", "verdict", "model", "K")
#: The honest interval and decision quantities of the estimate (issue 13).
_ESTIMATE_EXTRA = ("verdict_text", "reservations", "p_conformance", "sigma_interval", "sigma_interval_paper",
                   "dof", "dof_dx", "premises_decision", "interval_decision", "interpolation_factor",
                   "k", "mu", "M", "n_cal", "dof_white", "periodic")


@dataclass(frozen=True, repr=False)
class AlignmentSummary:
    """How a run's pairs were obtained (:class:`headcheck.align.Alignment` without its arrays).

    Attributes are the numbers a reader looks for; :meth:`to_dict` is the alignment's own
    ``to_dict()`` (the ``alignment`` object of a run in results.json).
    """

    n: int
    method: str
    time_offset_s: float | None
    time_offset_sd_s: float | None
    offset_applied_s: float | None
    sync_variance: float | None
    pair_dt_mean_s: float | None
    pair_dt_max_s: float | None
    gaps: tuple
    rejected: dict
    details: dict = field(repr=False, compare=False, default_factory=dict)

    @classmethod
    def from_dict(cls, d: dict) -> "AlignmentSummary":
        return cls(n=int(d.get("n") or 0), method=str(d.get("method", "")),
                   time_offset_s=d.get("time_offset_s"), time_offset_sd_s=d.get("time_offset_sd_s"),
                   offset_applied_s=d.get("offset_applied_s"), sync_variance=d.get("sync_variance"),
                   pair_dt_mean_s=d.get("pair_dt_mean_s"), pair_dt_max_s=d.get("pair_dt_max_s"),
                   gaps=tuple(d.get("gaps") or ()), rejected=dict(d.get("rejected") or {}), details=dict(d))

    @classmethod
    def of(cls, alignment) -> "AlignmentSummary":
        """The summary of an :class:`~headcheck.align.Alignment` (or a StreamResult)."""
        return cls.from_dict(alignment.to_dict())

    def to_dict(self) -> dict:
        return _clean(self.details)

    def __repr__(self) -> str:
        off = "none" if self.time_offset_s is None else f"{self.time_offset_s:.4g} s"
        return f"AlignmentSummary(n={self.n}, {self.method}, offset={off}, gaps={len(self.gaps)})"


@dataclass(frozen=True, repr=False)
class RunNavigation:
    """Navigation quantities (latitude, speed, rate of turn, ...) at the run's pair times ``t``.

    From the run's ``navigation`` file or the navigation the heading logs carry
    (:class:`headcheck.readers.navigation.NavigationSeries`); NaN where the navigation series has
    no sample within its gap threshold (``headcheck.align.gaps``). Not used by the paper's method.
    """

    t: np.ndarray = field(repr=False)
    values: dict = field(repr=False)
    units: dict
    source: str | None

    @classmethod
    def at(cls, nav, t) -> "RunNavigation":
        from .align import gaps
        from .readers.navigation import QUANTITIES

        t = np.asarray(t, dtype=float)
        nt = np.asarray(nav.t, dtype=float)
        values, units = {}, {}
        for q in nav.present():
            v = np.asarray(getattr(nav, q), dtype=float)
            ok = np.isfinite(v)
            if ok.sum() < 2:
                continue
            tq, vq = nt[ok], v[ok]  # each quantity on its own samples (sentences come at their own rates)
            circular = q in ("course_deg",)
            y = np.unwrap(vq, period=360.0) if circular else vq
            out = np.interp(t, tq, y, left=np.nan, right=np.nan)
            if circular:
                out = np.mod(out, 360.0)
            j = np.clip(np.searchsorted(tq, t), 1, tq.size - 1)
            out[(tq[j] - tq[j - 1]) > gaps.max_gap(gaps.median_period(tq))] = np.nan  # THE gap rule: never bridged
            values[q] = out
            units[q] = QUANTITIES.get(q)
        return cls(t, values, units, nav.path)

    @classmethod
    def merged(cls, navs) -> "RunNavigation":
        """One navigation from several at the same times: each quantity from the first that has it."""
        values, units, sources = {}, {}, []
        for n in navs:
            new = [q for q in n.values if q not in values]
            values.update({q: n.values[q] for q in new})
            units.update({q: n.units[q] for q in new})
            if new and n.source:
                sources.append(f"{n.source} ({', '.join(new)})")
        return cls(navs[0].t, values, units, "; ".join(sources) or navs[0].source)

    def to_dict(self) -> dict:
        q = {}
        for name, v in self.values.items():
            fin = v[np.isfinite(v)]
            q[name] = {"n": int(fin.size), "min": float(fin.min()) if fin.size else None,
                       "max": float(fin.max()) if fin.size else None}
            q[name]["unit"] = self.units.get(name)
        return {"source": self.source, "n": int(self.t.size), "quantities": q}

    def __repr__(self) -> str:
        return f"RunNavigation({', '.join(self.values) or 'empty'}, n={self.t.size})"


@dataclass(frozen=True, repr=False)
class RunResult:
    """One run (one tested channel against the reference): where its numbers came from, the
    estimate, the diagnostics, the series."""

    name: str
    files: dict
    units: str
    moments: Moments
    estimate: method.Estimate
    alignment: AlignmentSummary | None
    rejected: dict
    diagnostics: object | None
    bias_decision: method.Decision | None
    warnings: tuple[str, ...]
    series: tuple | None = field(default=None, repr=False, compare=False)
    run: str | None = None
    channel: str = DEFAULT_CHANNEL
    sources: dict = field(default_factory=dict)
    skipped: dict = field(default_factory=dict)
    navigation: RunNavigation | None = field(default=None, repr=False, compare=False)
    standards: object | None = None  # headcheck.standards.RunStandards (deg), when asked for
    #: per-pair arrays beside ``series`` for the standards' figures: ``heading_ref`` (the reference
    #: heading, deg) and ``rate_deg_s`` (the rate of turn the follow-up bins use), when computed
    extra_series: dict = field(default_factory=dict, repr=False, compare=False)

    def to_dict(self) -> dict:
        e = self.estimate.to_dict()
        d = {"name": self.name, "run": self.run or self.name, "channel": self.channel,
             "files": self.files, "units": self.units}
        d.update({k: e[k] for k in _ESTIMATE_KEYS})
        d.update({k: e[k] for k in _ESTIMATE_EXTRA})
        d["excess_kurtosis"] = _clean(self.moments.excess_kurtosis)
        al = self.alignment.to_dict() if self.alignment is not None else {}
        d["time_offset_s"] = _clean(al.get("time_offset_s"))
        d["time_offset_sd_s"] = _clean(al.get("time_offset_sd_s"))
        d["offset_applied_s"] = _clean(al.get("offset_applied_s"))
        d["gaps"] = _clean(al.get("gaps", []))
        d["alignment"] = al or None
        d["rejected"] = _clean(self.rejected)
        d["skipped"] = _clean(self.skipped)
        d["sources"] = _clean(self.sources)
        diag = self.diagnostics.to_dict() if self.diagnostics is not None else {}
        d["n_eff"] = _clean(diag.get("n_eff"))
        for k in ("periodic", "stationarity", "law", "allan"):
            d[k] = _clean(diag.get(k))
        d["diagnostics"] = _clean({k: v for k, v in diag.items()
                                   if k not in ("periodic", "stationarity", "law", "allan", "warnings")})
        d["bias_decision"] = self.bias_decision.to_dict() if self.bias_decision else None
        d["warnings"] = list(self.warnings)
        if self.navigation is not None:
            d["navigation"] = self.navigation.to_dict()
        if self.standards is not None:  # the standards' metrics: always in deg
            sd = self.standards.to_dict()
            for k in ("latitude", "heading_dependence", "speed_error", "standard"):
                d[k] = sd.pop(k)
            d["standards"] = {"units": "deg", **sd}
        return d

    def series_frame(self):
        """The difference series as a polars DataFrame: ``t_s`` (s), ``x_<units>`` (the unit in the
        column name, so that :func:`headcheck.readers.read_difference` reads it back as written),
        ``segment``."""
        import polars as pl

        t, x, segs = self.series
        seg = np.zeros(len(x), dtype=np.int32)
        for i, (a, b) in enumerate(segs):
            seg[a:b] = i
        return pl.DataFrame({"t_s": t, f"x_{self.units}": x, "segment": seg})

    def summary_row(self) -> dict:
        """The numbers of the run's line in a table (full precision)."""
        e = self.estimate
        return {"run": self.name, "channel": self.channel, "n": self.moments.n, "mean": self.moments.mean,
                "mean_sd": e.mean_sd, "sigma": e.sigma if e.defined else None, "sigma_sd": e.sigma_sd,
                "sigma_upper": e.sigma_upper, "eps": e.eps,
                "variance_criterion": e.variance_decision.decision,
                "verdict": e.verdict_text}

    def __repr__(self) -> str:
        return f"RunResult({self.name!r}, {self.estimate!r})"

    def _repr_html_(self) -> str:
        from .display import to_html_table

        return to_html_table(self.summary_row())


@dataclass(frozen=True, repr=False)
class HatRun:
    """The N-cornered hat of one multi-channel run (variances in units^2, sigmas in units).

    ``offsets_s``: each channel's clock offset against the base (the slowest) channel, channel
    clock minus base clock in seconds (the sign of a two-channel run's ``time_offset_s``),
    applied before pairing with ``offset = "auto"``.
    """

    name: str
    channels: tuple[str, ...]
    reference: str | None
    units: str
    result: object
    result_with_prior: object | None
    offsets_s: dict
    pairing: dict

    def to_dict(self) -> dict:
        return {"name": self.name, "channels": list(self.channels), "reference": self.reference,
                "units": self.units, "offsets_s": _clean(self.offsets_s), "pairing": _clean(self.pairing),
                "result": self.result.to_dict(),
                "result_with_prior": self.result_with_prior.to_dict() if self.result_with_prior else None}

    def __repr__(self) -> str:
        return f"HatRun({self.name!r}, {self.result!r})"


@dataclass(frozen=True)
class SigmaAnswer:
    """A channel's one answer for its sd, and where it comes from.

    ``source`` is "method" (the paper's (10) against the reference, pooled over the channel's
    runs), "hat" (N-cornered hat) or "hat with prior" (the hat with the reference's
    calibration); ``sigma`` is None when undefined, then ``sigma_upper`` is the answer.
    """

    sigma: float | None
    sigma_sd: float | None
    sigma_upper: float | None
    source: str
    reason: str
    alternatives: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return _clean({"sigma": self.sigma, "sigma_sd": self.sigma_sd, "sigma_upper": self.sigma_upper,
                       "source": self.source, "reason": self.reason, "alternatives": self.alternatives})


@dataclass(frozen=True, repr=False)
class ChannelResult:
    """One tested channel across the campaign's runs: bounds (17), verdict, homogeneity, its sigma."""

    name: str
    runs: tuple[str, ...]
    bounds: tuple[float, float]
    verdict: str
    worst_run: str
    pooled: method.Estimate | None
    homogeneity: object | None
    sigma: SigmaAnswer
    warnings: tuple[str, ...] = ()
    p_conformance: float | None = None
    tolerance_bounds: object | None = None  # method.ToleranceBounds beside the paper's (17)
    standard: object | None = None  # standards.StandardVerdict: settle point repeatability across runs

    def to_dict(self) -> dict:
        h = self.homogeneity.to_dict() if self.homogeneity is not None else None
        tb = self.tolerance_bounds.to_dict() if self.tolerance_bounds is not None else None
        return {"name": self.name, "tolerance_bounds": tb, "runs": list(self.runs), "n_runs": len(self.runs),
                "bounds": _clean(list(self.bounds)), "verdict": self.verdict, "worst_run": self.worst_run,
                "pooled": self.pooled.to_dict() if self.pooled is not None else None,
                "homogeneity": _clean(h), "recommended_variant": (h or {}).get("recommended_variant"),
                "sigma": self.sigma.to_dict(), "p_conformance": _clean(self.p_conformance),
                "standard": self.standard.to_dict() if self.standard is not None else None,
                "warnings": list(self.warnings)}

    def __repr__(self) -> str:
        return f"ChannelResult({self.name!r}, {len(self.runs)} runs, verdict={self.verdict})"


@dataclass(frozen=True, repr=False)
class CampaignResult:
    """All runs and the campaign's answer per tested channel: worst-case bounds, verdict, homogeneity.

    With one tested channel the campaign's ``bounds``, ``homogeneity`` and ``pooled`` are that
    channel's; with several, ``bounds`` is the widest over the channels, the verdict fails if
    any channel fails, and ``channels`` holds each channel's own answer.
    """

    config: CampaignConfig
    runs: tuple[RunResult, ...]
    bounds: tuple[float, float]
    verdict: str
    worst_run: str
    pooled: method.Estimate | None
    homogeneity: object | None
    warnings: tuple[str, ...]
    hats: tuple[HatRun, ...] = ()
    channels: tuple[ChannelResult, ...] = ()

    @property
    def reservations(self) -> tuple[str, ...]:
        """The runs' reservations (failed assumption checks), each once, in order."""
        out = []
        for r in self.runs:
            out += [x for x in r.estimate.reservations if x not in out]
        return tuple(out)

    @property
    def verdict_text(self) -> str:
        """The verdict, "with reservations" when a run has any (ILAC G8 conditional)."""
        return self.verdict + (", with reservations" if self.reservations and self.verdict in ("pass", "fail")
                               else "")

    @property
    def advice(self) -> tuple[str, ...]:
        """What to do next, for each run whose verdict is undecided or inconclusive (the method's
        own words: how much longer, which reference, or why the premises fail)."""
        out = []
        for r in self.runs:
            e = r.estimate
            if e.verdict == "inconclusive":
                dec = e.premises_decision
            elif e.verdict == "undecided":
                dec = e.interval_decision or e.direct_decision
            else:
                continue
            if dec is not None and dec.reason:
                out.append(f"{r.name}: {dec.reason}")
        return tuple(out)

    @property
    def verdict_warnings(self) -> tuple[str, ...]:
        """Warnings that change what the verdict means: the premises of the method contradicted,
        the hat's prior conflicts and non-additivity, the N = 3 blind spot of a hat."""
        out = []
        for r in self.runs:
            pd = r.estimate.premises_decision
            if pd is not None and pd.decision not in ("ok", "accept", "pass"):
                out.append(f"{r.name}: {pd.reason}")
        for h in self.hats:
            for res in (h.result, h.result_with_prior):
                if res is None:
                    continue
                out += [f"{h.name}: {w}" for w in res.warnings if f"{h.name}: {w}" not in out]
                out += [f"{h.name}: {w}" for w in res.notes if w.startswith("N=3")
                        and f"{h.name}: {w}" not in out]
        return tuple(out)

    def to_dict(self) -> dict:
        h = self.homogeneity.to_dict() if self.homogeneity is not None else None
        return {
            "headcheck_version": __version__,
            "title": self.config.title,
            "units": self.config.units,
            "inputs": _clean(self.config.inputs_dict()),
            "runs": [r.to_dict() for r in self.runs],
            "campaign": {
                "n_runs": len(self.runs),
                "n_total": int(sum(r.moments.n for r in self.runs)),
                "bounds": _clean(list(self.bounds)),
                "verdict": self.verdict,
                "verdict_text": self.verdict_text,
                "reservations": list(self.reservations),
                "verdict_warnings": list(self.verdict_warnings),
                "advice": list(self.advice),
                "worst_run": self.worst_run,
                "tolerance_bounds": _hull([c.tolerance_bounds for c in self.channels]),
                "variant": self.config.variant,
                "pooled": self.pooled.to_dict() if self.pooled is not None else None,
                "homogeneity": _clean(h),
                "recommended_variant": (h or {}).get("recommended_variant"),
                "warnings": list(self.warnings),
                "channels": [c.to_dict() for c in self.channels],
            },
            "hat": [h.to_dict() for h in self.hats],
        }

    def to_frame(self):
        """One row per run (polars DataFrame) with the main numbers."""
        import polars as pl

        rows = []
        for r in self.runs:
            d = r.to_dict()
            rows.append({k: d[k] for k in ("name", "run", "channel", "n", "mean", "var", "sigma", "sigma_sd",
                                           "sigma_sd_iid", "eps", "n_eff", "verdict")}
                        | {"bounds_lower": d["bounds"][0], "bounds_upper": d["bounds"][1],
                           "variance_decision": d["variance_decision"]["decision"]})
        return pl.DataFrame(rows)

    def summary_rows(self) -> list[dict]:
        """One row per run (full precision), for text and HTML tables."""
        return [r.summary_row() for r in self.runs]

    def __repr__(self) -> str:
        return (f"CampaignResult({len(self.runs)} runs, bounds=[{self.bounds[0]:.4g}, {self.bounds[1]:.4g}] "
                f"{self.config.units}, verdict={self.verdict})")

    def _repr_html_(self) -> str:
        from .display import to_html_table

        rows = self.summary_rows()
        head = {"title": self.config.title, "units": self.config.units, "verdict": self.verdict_text,
                "bounds": list(self.bounds), "worst run": self.worst_run}
        html = to_html_table(head)
        if rows:
            html += to_html_table({r["run"]: {k: v for k, v in r.items() if k != "run"} for r in rows})
        if self.warnings:
            html += to_html_table({"warnings": list(self.warnings)})
        return html


# ------------------------------------------------------------------ the pipeline
def _noop(stage, fraction=None):
    return None


def _read_logs(files: list, cache: dict | None) -> list:
    """The logs of several FileSpecs, read together (readers.read_many), through the cache.

    A file named twice with the same options is read once; the same file with different
    columns goes to ``read_many`` once per column set, which reads the file once."""
    from . import readers

    keys = [f.key() for f in files]
    todo = [i for i, k in enumerate(keys) if cache is None or k not in cache]
    todo = list(dict((keys[i], i) for i in todo).values())
    got = dict(zip(todo, readers.read_many([(files[i].path, files[i].reader_kwargs()) for i in todo])))
    out = {}
    for i in todo:
        out[keys[i]] = got[i]
        if cache is not None:
            cache[keys[i]] = got[i]
    return [out[k] if k in out else cache[k] for k in keys]


@dataclass(frozen=True)
class _Pairs:
    """What reading and aligning one run gives the statistics."""

    t: np.ndarray
    x_deg: np.ndarray
    segments: list
    alignment: AlignmentSummary | None
    rejected: dict
    skipped: dict
    sources: dict
    no_time: bool = False
    notes: tuple = ()
    moments_deg: Moments | None = None  # streaming: the moments without the series
    navigation: tuple = ()  # the NavigationSeries the logs carry (the reference's first)
    heading: np.ndarray | None = None  # the reference heading at the pairs (deg)
    stream_diagnostics: object | None = None  # stream.StreamDiagnostics of a streaming run (deg)
    x_moments: Moments | None = None  # the Moments of x_deg, when the pairing made them


def _source(log) -> dict:
    return log.to_dict() if log is not None else {}


def _read_difference(spec: RunSpec, cfg: CampaignConfig, progress) -> _Pairs:
    """A ready difference series. Its unit: the file's own (a column suffix ``x_arcmin`` or a
    ``# unit:`` line), else the spec's ``unit``, else the campaign's ``units`` (the unit the
    user states); the run's notes say which was assumed when the file states none."""
    from . import readers

    progress(f"{spec.name}: reading difference series")
    f = spec.difference
    kw = f.difference_kwargs()
    dl = readers.read_difference(f.path, **kw)
    if "unit" not in kw and dl.unit_source != "file" and cfg.units != dl.unit:
        dl = readers.read_difference(f.path, **kw, unit=cfg.units)  # a file without a unit: the user's
    x = np.asarray(dl.x, dtype=float)
    t = np.asarray(dl.t, dtype=float) if dl.t is not None else np.arange(x.size, dtype=float)
    notes = ()
    if dl.unit_source != "file":
        given = "the file's unit option" if "unit" in kw else "the campaign's units (--units)"
        notes = (f"{f.path}: the difference file states no unit; its values are read in {dl.unit} "
                 f"({given})",)
    return _Pairs(t, x, [(0, x.size)], None, {"difference": dict(dl.rejected)},
                  {"difference": dict(dl.skipped)}, {"difference": dl.to_dict()},
                  no_time=dl.t is None, notes=notes)


def _align_kwargs(cfg: CampaignConfig) -> dict:
    from . import align

    kw = dict(cfg.align)
    corr = kw.pop("correction", None)
    if corr is not None:
        kw["correction"] = align.read_correction(corr)
    return kw


def _read_pair(spec: RunSpec, cfg: CampaignConfig, progress, cache=None) -> _Pairs:
    from . import align

    progress(f"{spec.name}: reading tested and reference logs")
    files = [spec.tested, spec.reference]
    if cfg.wants_standards:  # latitude, speed, rate of turn from the logs' own sentences
        files = [f.with_navigation() for f in files]
    tl, rl = _read_logs(files, cache)
    progress(f"{spec.name}: aligning")
    al = align.align(tl, rl, **_align_kwargs(cfg))
    summary = AlignmentSummary.of(al)
    nav = tuple(lg.navigation for lg in (rl, tl) if lg.navigation is not None)  # the reference's first
    return _Pairs(al.t, al.x, [tuple(s) for s in al.segments], summary, summary.rejected,
                  {"tested": dict(tl.skipped), "reference": dict(rl.skipped)},
                  {"tested": _source(tl), "reference": _source(rl)}, navigation=nav, heading=al.heading,
                  x_moments=al.moments())


#: The reservation a streaming run's verdict carries (the diagnostics that need the series in memory).
STREAM_RESERVATION = "stationarity, the error law and periodic errors other than Schuler's not checked (streaming)"


def _read_stream(spec: RunSpec, cfg: CampaignConfig, progress) -> _Pairs:
    from . import stream

    progress(f"{spec.name}: aligning chunk by chunk")
    kw = {k: v for k, v in cfg.align.items() if k in ("tolerance_s", "max_gap_s", "offset", "interpolate",
                                                       "compensate_rate")}
    if "correction" in cfg.align:
        raise InputError(spec.tested.path, f"run {spec.name!r}: align.correction is not available with stream")
    res = stream.stream_moments(spec.tested.path, spec.reference.path, tested_kw=spec.tested.reader_kwargs(),
                                reference_kw=spec.reference.reader_kwargs(), **kw)
    summary = AlignmentSummary.of(res)
    sk = {k: dict((getattr(res, k) or {}).get("skipped", {})) for k in ("tested", "reference")}
    left = res.diagnostics.left_out if res.diagnostics is not None else res.left_out
    note = "streaming analysis: left out " + "; ".join(left)
    return _Pairs(np.empty(0), np.empty(0), [], summary, summary.rejected, sk,
                  {"tested": res.tested, "reference": res.reference}, notes=(note,), moments_deg=res.moments,
                  stream_diagnostics=res.diagnostics)


def _sync_warning(al: AlignmentSummary | None, var: float, units: str) -> str | None:
    if al is None or al.sync_variance is None or not var > 0:
        return None
    share = al.sync_variance / UNITS[units] ** 2 / var  # deg^2 -> units^2
    if share <= 0.1:
        return None
    est_off, est_sd = al.time_offset_s, al.time_offset_sd_s or 0.0
    applied = al.offset_applied_s or 0.0
    if est_off is not None and abs(est_off - applied) > max(3 * est_sd, 1e-3):
        return (f"synchronisation: the clocks differ by {est_off:.3g} +- {est_sd:.2g} s (tested minus reference) "
                f"but {applied:.3g} s is applied; heading rate x this offset explains {100 * share:.0f} % of the "
                "difference variance: use offset = auto")
    return (f"synchronisation: heading rate x the stamp mismatch of nearest-sample pairing "
            f"(mean {al.pair_dt_mean_s or 0:.3g} s, max {al.pair_dt_max_s or 0:.3g} s) explains "
            f"{100 * share:.0f} % of the difference variance; it inflates D~_x (sigma~ too large: a supplier's "
            "risk). Log both units at common instants or faster")


def _estimate_warnings(est, diag, mom, cfg, corr) -> list[str]:
    w = []
    if not est.defined:
        w.append(f"D~_x <= sigma_ref^2: the tested channel is not resolved by this reference; "
                 f"only the upper bound sigma <= {est.sigma_upper:.4g} {cfg.units} is given")
    if corr and diag is not None and est.defined and est.sigma_sd > 2 * est.sigma_sd_iid:
        w.append(f"correlated samples: the sd of sigma~ is {est.sigma_sd / est.sigma_sd_iid:.1f} times "
                 f"the paper's iid value (n_eff = {diag.n_eff:.4g} of n = {mom.n}); the verdict uses "
                 "the correlation-aware value")
    vd, dd = est.variance_decision.decision, est.verdict
    if (vd == "reject" and dd == "pass") or (vd == "accept" and dd == "fail"):
        w.append(f"the variance criterion (5')/(5'') says {vd} but the direct criterion (5''') says "
                 f"{dd}: the reference's actual sigma_ref differs from its norm sigma_ref,max")
    return w


def _run_navigation(spec: RunSpec, pairs: _Pairs):
    """(RunNavigation or None, a note or None): each quantity from the run's navigation file if
    it has it, else from the reference's log, else from the tested log."""
    from . import readers

    navs, note = list(pairs.navigation), None
    if spec.navigation is not None:
        f = spec.navigation
        opts = dict(f.options)
        fmt = opts.pop("format", "auto")
        fmt = readers.detect_format(f.path) if fmt == "auto" else fmt
        if fmt == "nmea":
            nmea_opts = {k: v for k, v in opts.items() if k in ("sentence", "talker", "time_format")}
            nav = readers.read_heading(f.path, format="nmea", navigation=True, **nmea_opts).navigation
        else:
            if "time_column" not in opts:
                raise InputError(f.path, "a navigation table needs time_column (and lat_column, speed_column ...)")
            nav = readers.read_navigation_table(f.path, format=fmt, **{k: v for k, v in opts.items()
                                                                         if k not in ("sentence", "talker")})
        if nav is None:
            note = f"{f.path}: no navigation sentences found; not used"
        else:
            navs.insert(0, nav)
    if not navs or pairs.t.size == 0:
        return None, note
    return RunNavigation.merged([RunNavigation.at(n, pairs.t) for n in navs]), note


def _estimate_extras(diag, al: AlignmentSummary | None, correlation_aware: bool, streaming=False) -> dict:
    """What the diagnostics and the alignment tell the estimate (issue 13): the effective dof of
    D~_x (n_eff and periodic components), the failed assumption checks (reservations) and the
    interpolation's variance factor."""
    from .stats.intervals import DofParts

    kw = {"reservations": (STREAM_RESERVATION,)} if streaming else {}
    if diag is not None:
        kw["reservations"] = tuple(diag.reservations)
        if correlation_aware:
            n_eff = diag.n_eff if diag.n_eff is not None and math.isfinite(diag.n_eff) and diag.n_eff > 1 else None
            # the components the diagnostics removed before n_eff (n_eff is of the residual): their
            # power A^2 / 2 each
            pv = tuple(p.power for p in diag.periodic if p.removed and math.isfinite(p.power))
            kw["dof_parts"] = DofParts(n_eff=n_eff, periodic_var=pv)
    if al is not None and al.method == "interp":
        w = al.details.get("interpolation_variance_factor")
        if w is not None and 0 < w <= 1:
            kw["interpolation_factor"] = float(w)
            kw["interpolated"] = "reference" if al.details.get("slower") == "tested" else "tested"
    return kw


#: Share of a log's data lines (used + rejected) whose rejection the run warns about, and the share
#: from which the verdict carries a reservation: the samples used may not represent the run when
#: most of its lines are lost (a rejection that depends on the heading or on time biases the estimate).
REJECTED_WARN_SHARE = 0.01
REJECTED_RESERVATION_SHARE = 0.10


def reader_losses(sources: dict) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """(warnings, reservations) about the lines the readers rejected, from a run's ``sources``
    (``{"tested": {...}, "reference": {...}}`` or ``{"difference": {...}}``, each with ``used``,
    ``rejected`` and ``first_bad``): a warning for each log that lost more than
    :data:`REJECTED_WARN_SHARE` of its data lines, a reservation from :data:`REJECTED_RESERVATION_SHARE`.

    Examples
    --------
    >>> w, r = reader_losses({"tested": {"path": "t.csv", "used": 90, "rejected": {"malformed": 10},
    ...                                  "first_bad": {"malformed": [12]}}})
    >>> r
    ('t.csv: 10 % of the data lines rejected',)
    """
    warnings, reservations = [], []
    for role, src in sources.items():
        rej = {k: int(v) for k, v in (src.get("rejected") or {}).items() if v}
        lost, used = sum(rej.values()), int(src.get("used") or 0)
        if not lost or lost <= REJECTED_WARN_SHARE * (lost + used):
            continue
        share = lost / (lost + used)
        first = min((v[0] for v in (src.get("first_bad") or {}).values() if v), default=None)
        why = ", ".join(f"{k} {v}" for k, v in sorted(rej.items(), key=lambda kv: -kv[1]))
        path = src.get("path", role)
        warnings.append(f"{path} ({role}): {lost} of {lost + used} data lines ({100 * share:.3g} %) rejected "
                        f"({why}{f'; the first at line {first}' if first is not None else ''}): the estimate "
                        "rests on the rest; if the rejection depends on the heading or on time (a logger "
                        "fault), it is biased")
        if share >= REJECTED_RESERVATION_SHARE:
            reservations.append(f"{path}: {100 * share:.3g} % of the data lines rejected")
    return tuple(warnings), tuple(reservations)


def _diagnose(x, t, segments, cfg, m, mom):
    from . import diagnostics

    return diagnostics.diagnose(x, t, sigma_ref=cfg.reference.sigma_ref, reference_law=m.reference_law,
                                segments=segments, moments=mom)


def analyze_run(spec: RunSpec, cfg: CampaignConfig, progress=_noop, cache=None) -> RunResult:
    """The whole per-run chain for one two-channel run of a campaign."""
    if spec.difference is not None:
        pairs = _read_difference(spec, cfg, progress)
    elif cfg.stream:
        pairs = _read_stream(spec, cfg, progress)
    else:
        pairs = _read_pair(spec, cfg, progress, cache)
    where = spec.difference.path if spec.difference else spec.tested.path
    m = get_model(cfg.model)
    if pairs.moments_deg is not None:  # streaming: moments only, in units
        mom = _scaled(pairs.moments_deg, 1.0 / UNITS[cfg.units])  # deg -> units
        x = None
    else:
        x = from_deg(pairs.x_deg, cfg.units)
        # (in degrees x is x_deg itself: the pairing's Moments of it, a pass less)
        mom = pairs.x_moments if pairs.x_moments is not None and x is pairs.x_deg else Moments.from_array(x)
    if mom.n < 10:
        raise InputError(where, f"run {spec.name!r}: only {mom.n} paired samples; at least 10 needed")
    diag = None
    corr = cfg.correlation == "auto"
    if x is not None:
        progress(f"{spec.name}: diagnostics")
        diag = _diagnose(x, pairs.t, pairs.segments, cfg, m, mom)
    use = corr and diag is not None
    mean_sd = float(diag.mean_sd) if use and diag.mean_sd is not None else None  # correlation-aware
    var_dx = diag.var_dx if use else None
    extras = _estimate_extras(diag, pairs.alignment, use, streaming=x is None)
    lost_warnings, lost_reservations = reader_losses(pairs.sources)
    if lost_reservations:
        extras["reservations"] = tuple(extras.get("reservations", ())) + lost_reservations
    sd = pairs.stream_diagnostics
    stream_notes: list[str] = []
    if corr and sd is not None and math.isfinite(sd.var_dx) and sd.var_dx > 0:
        f = 1.0 / UNITS[cfg.units]  # deg -> units
        var_dx = sd.var_dx * f**4  # the streaming summaries' correlation-aware D(D~_x)
        n_eff_var = mom.n / sd.tau_var if sd.tau_var > 0 else None  # the n_eff of D~_x, as in memory
        from .diagnostics import DETECTION_ALPHA
        from .stats.intervals import DofParts

        # a Schuler oscillation the streaming projection detects (its own Wald test, at the
        # in-memory tests' level) is a random-amplitude part of D~_x, ~2 dof whatever n is, as in
        # memory; n_eff is of x with the oscillation in it (smaller than the residual's): both
        # conservative
        pv = ()
        if sd.schuler_p_value < DETECTION_ALPHA:  # (False for NaN: a run shorter than one period)
            a = sd.schuler_amplitude * f  # deg -> units
            pv = (DofParts.sine_var(a),)
            stream_notes.append(
                f"A Schuler oscillation (streaming projection at {sd.schuler_period_s / 60:.4g} min: amplitude "
                f"{a:.3g} +- {sd.schuler_amplitude_sd * f:.2g} {cfg.units}, p = {sd.schuler_p_value:.2g}) adds "
                f"{pv[0]:.3g} {cfg.units}^2 to D~_x; its amplitude may change from run to run, so the "
                "interval counts it as about 2 degrees of freedom, as the in-memory analysis does (it is not "
                "removed before the correlation in streaming: n_eff is smaller)")
        extras["dof_parts"] = DofParts(n_eff=n_eff_var if n_eff_var and n_eff_var > 1 else None, periodic_var=pv)
        if math.isfinite(sd.tau_x) and sd.tau_x > 0:
            mean_sd = math.sqrt(mom.var * sd.tau_x / mom.n)
        if not sd.window_converged:
            extras["reservations"] = tuple(extras.get("reservations", ())) + (
                "the autocovariance window did not converge within the streaming maximum lag: "
                "D(D~_x) is a lower bound",)
    est = method.estimate_moments(mom, cfg.reference, cfg.sigma_max, model=m, M=cfg.M, P=cfg.P,
                                  variant=cfg.variant, var_dx=var_dx, mean_sd=mean_sd, **extras)
    warnings = list(diag.warnings) if diag is not None else []
    warnings += list(pairs.notes)
    warnings += stream_notes
    if pairs.no_time:
        warnings.append("the difference series has no time column: samples are taken as equally spaced "
                        "at 1 s, so periods and the Allan deviation are in samples, not seconds")
    warnings += list(est.warnings)
    warnings += _estimate_warnings(est, diag, mom, cfg, use)
    warnings += lost_warnings
    if spec.tested is not None and spec.reference is not None and spec.tested.key() == spec.reference.key():
        warnings.append(f"the tested and the reference log are the same file ({spec.tested.path}) read the "
                        "same way: identical channels, x = 0; no sigma can be estimated")
    sync = _sync_warning(pairs.alignment, mom.var, cfg.units)
    if sync:
        warnings.append(sync)
    bias = None
    if cfg.bias_max is not None:
        bias = method.bias_criterion(mom.mean, est.mean_sd, cfg.bias_max, cfg.P)
    nav, note = _run_navigation(spec, pairs)
    if note:
        warnings.append(note)
    std, extra = _run_standards(pairs, nav, cfg) if cfg.wants_standards else (None, {})
    if cfg.wants_standards and std is None:
        warnings.append("the standards' heading metrics need the aligned tested and reference logs "
                        "(not a difference file or a streaming run): not computed")
    warnings = list(dict.fromkeys(warnings))  # each once, in order
    series = (pairs.t, x, pairs.segments) if x is not None else None
    return RunResult(name=spec.name, files=spec.files(), units=cfg.units, moments=mom, estimate=est,
                     alignment=pairs.alignment, rejected=pairs.rejected, diagnostics=diag, bias_decision=bias,
                     warnings=tuple(warnings), series=series, run=spec.run or spec.name, channel=spec.channel,
                     sources=pairs.sources, skipped=pairs.skipped, navigation=nav, standards=std,
                     extra_series=extra)


def _run_standards(pairs: _Pairs, nav: RunNavigation | None, cfg: CampaignConfig):
    """(RunStandards or None, the per-pair arrays of its figures): the standards' heading metrics
    of a run (deg), from its pairs and its navigation."""
    from . import standards

    if pairs.heading is None or pairs.t.size < 10:
        return None, {}
    v = nav.values if nav is not None else {}
    rot = v.get("rot_deg_s")
    rate = rot if rot is not None and np.isfinite(rot).any() else standards.reference_rate(pairs.t, pairs.heading)
    res = standards.evaluate_run(pairs.t, pairs.x_deg, pairs.heading, lat_deg=v.get("lat_deg"),
                                 speed_kn=v.get("speed_kn"), course_deg=v.get("course_deg"), rot_deg_s=rot,
                                 roll_deg=v.get("roll_deg"), standard=cfg.standard, limits=cfg.limits)
    return res, {"heading_ref": pairs.heading, "rate_deg_s": rate}


def _hat_offsets(spec, cfg, names, logs, base_i, progress) -> dict:
    """Each channel's clock offset against the base channel (channel clock minus base clock, s:
    the convention of the two-channel runs' time_offset_s)."""
    from . import align

    mode = cfg.align.get("offset", "none")
    if mode == "none":
        return {}
    if mode != "auto":
        raise HeadcheckError(f"run {spec.name!r}: a multi-channel run takes offset = auto or none, "
                             f"not a single number ({mode!r})")
    progress(f"{spec.name}: clock offsets")
    return {nm: float(align.estimate_offset(lg, logs[base_i]).offset_s)
            for nm, lg in zip(names, logs) if nm != names[base_i]}


def analyze_hat(spec: RunSpec, cfg: CampaignConfig, progress=_noop, cache=None) -> HatRun:
    """Each channel's sigma from the pairwise differences of a run's N >= 3 channels.

    Channels are paired on the slowest channel's stamps (no interpolation); with
    ``align.offset = "auto"`` each channel's clock offset against that channel is estimated
    first and removed (a latency biases the hat, as it does the two-channel method). With a
    reference channel, a second solution uses the reference's sigma_ref and eps_ref as a prior.
    """
    from . import hat
    from .align import gaps
    from .angles import wrap180

    names = [c.name for c in spec.channels]
    progress(f"{spec.name}: reading {', '.join(names)}")
    logs = _read_logs([c.file for c in spec.channels], cache)
    base_i = int(np.argmax([gaps.median_period(lg.t) if lg.t.size > 1 else 0.0 for lg in logs]))
    offsets = _hat_offsets(spec, cfg, names, logs, base_i, progress)
    # pairing, gaps and the stamp-mismatch rate compensation: hat.align_channels (align's rules)
    shifts = {nm: -off for nm, off in offsets.items()}  # applying an offset subtracts it from the stamps
    t, hd, info = hat.align_channels(logs, names, base=names[base_i], offsets=shifts or None,
                                     compensate_rate=bool(cfg.align.get("compensate_rate", True)),
                                     return_info=True)
    if t.size < 10:
        raise InputError(spec.channels[0].file.path, f"run {spec.name!r}: only {t.size} common samples")
    pivot = names[0]
    ch = {nm: from_deg(wrap180(hd[nm] - hd[pivot]), cfg.units) for nm in names}
    progress(f"{spec.name}: N-cornered hat")
    segs = info.get("segments")
    res = hat.n_cornered_hat(ch, segments=segs, wrap=False, level=cfg.P, unit=cfg.units)
    ref = spec.reference_channel
    res_p = None
    if ref is not None:
        res_p = hat.n_cornered_hat(ch, segments=segs, wrap=False, level=cfg.P, unit=cfg.units,
                                   prior={ref.name: (cfg.reference.sigma_ref, cfg.reference.eps_ref)})
    # the stamp shifts in info["offsets"] are -offsets_s: only offsets_s (the convention) is reported
    pairing = {k: v for k, v in info.items() if k not in ("segments", "mismatch_s", "base_index", "offsets")}
    pairing["n_segments"] = len(segs or [])
    return HatRun(spec.name, tuple(names), ref.name if ref else None, cfg.units, res, res_p,
                  offsets, pairing)


def _with_between_run_uncertainty(r: RunResult, cfg: CampaignConfig, var_dx_between: float) -> RunResult:
    """Re-estimate a run with D(D~_x) no smaller than the run-to-run variance of D~_x."""
    e = r.estimate
    if var_dx_between <= e.var_dx:
        return r
    m = get_model(cfg.model)
    from .diagnostics import RESERVATIONS

    extras = _estimate_extras(r.diagnostics, r.alignment, cfg.correlation == "auto")
    extras["reservations"] = tuple(extras.get("reservations", ())) + (RESERVATIONS["between_runs"],)
    extras.pop("dof_parts", None)  # the between-run spread, not the run's own n_eff, sets D(D~_x)
    new = method.estimate_moments(r.moments, cfg.reference, cfg.sigma_max, model=m, M=cfg.M, P=cfg.P,
                                  variant=cfg.variant, var_dx=var_dx_between, mean_sd=e.mean_sd, **extras)
    w = (f"the run-to-run spread of D~_x exceeds this run's own uncertainty: D(D~_x) = {var_dx_between:.4g} "
         f"from the spread between runs replaces {e.var_dx:.4g}"
         + (f"; the verdict changes from {e.verdict} to {new.verdict}" if new.verdict != e.verdict else ""))
    return replace(r, estimate=new, warnings=r.warnings + (w,))


#: How verdicts combine: any fail fails; all pass passes; an inconclusive run (premises
#: contradicted, issue 13) makes the whole inconclusive unless something fails; else undecided.
def _campaign_verdict(verdicts) -> str:
    verdicts = list(verdicts)
    if "fail" in verdicts:
        return "fail"
    if verdicts and all(v == "pass" for v in verdicts):
        return "pass"
    if "inconclusive" in verdicts:
        return "inconclusive"
    return "undecided"


def pooled_estimate(runs: list[RunResult], cfg: CampaignConfig, var_dx_between=None) -> method.Estimate:
    """sigma from all runs together: the within-run variances pooled (valid for variants 2 and 3)."""
    N = sum(r.moments.n for r in runs)
    m = len(runs)
    pooled_var = sum(r.moments.m2 for r in runs) / (N - m)
    var_dx = sum((r.moments.n - 1) ** 2 * r.estimate.var_dx for r in runs) / (N - m) ** 2
    if var_dx_between is not None and var_dx_between > var_dx:
        var_dx = var_dx_between
    total = Moments.empty()
    for r in runs:
        total = total + r.moments
    mean_sd = math.sqrt(sum((r.moments.n * r.estimate.mean_sd) ** 2 for r in runs)) / N
    mu4 = total.mu4 if get_model(cfg.model).empirical else None
    return method.estimate(N, pooled_var, cfg.reference, cfg.sigma_max, mean=total.mean, mu4=mu4,
                           model=cfg.model, M=cfg.M, P=cfg.P, variant=cfg.variant, var_dx=var_dx,
                           mean_sd=mean_sd)


def _homogeneity(runs, cfg, warnings):
    from . import diagnostics

    if len(runs) < 2:
        return None
    homog = diagnostics.homogeneity([
        {"n": r.moments.n, "mean": r.moments.mean, "mean_sd": r.estimate.mean_sd,
         "var": r.moments.var, "var_dx": r.estimate.var_dx} for r in runs])
    warnings.extend(homog.warnings)
    if cfg.variant == 2 and homog.recommended_variant == 3:
        warnings.append("the run means differ beyond their uncertainty: variant 3 (a changes from run to "
                        "run) fits the data, not variant 2; the campaign bounds are the worst over the runs")
    elif cfg.variant == 1 and any(abs(r.moments.mean) > 3 * r.estimate.mean_sd for r in runs):
        warnings.append("variant 1 assumes a = 0 but a run mean differs from 0 beyond 3 sd: use variant 2 or 3")
    return homog


def _hat_channel(hats, channel):
    """(hat, hat with prior) entries of a channel across the multi-channel runs (last one wins)."""
    plain = prior = None
    for h in hats:
        if channel in h.channels:
            plain = h.result.channel(channel)
            if h.result_with_prior is not None:
                prior = h.result_with_prior.channel(channel)
    return plain, prior


def _sigma_answer(est: method.Estimate, hats, channel) -> SigmaAnswer:
    """The channel's one sd answer: the method if it resolves the channel, else the hat."""
    plain, prior = _hat_channel(hats, channel)
    alt = {}
    for label, c in (("hat", plain), ("hat with prior", prior)):
        if c is not None:
            alt[label] = {"sigma": c.sigma, "sigma_sd": c.sigma_sd, "sigma_upper": c.sigma_upper}
    inconclusive = est.verdict == "inconclusive"
    if est.defined and not inconclusive:
        alt["method"] = {"sigma": est.sigma, "sigma_sd": est.sigma_sd, "sigma_upper": est.sigma_upper}
        return SigmaAnswer(est.sigma, est.sigma_sd, est.sigma_upper, "method",
                           "the paper's (10) against the reference", {k: v for k, v in alt.items() if k != "method"})
    why = "D~_x <= sigma_ref^2" if not est.defined else "the data contradict the method's premises"
    for label, c in (("hat with prior", prior), ("hat", plain)):
        if c is not None and c.defined:
            return SigmaAnswer(c.sigma, c.sigma_sd, c.sigma_upper, label,
                               f"the method gives no value ({why}); the N-cornered hat does",
                               {k: v for k, v in alt.items() if k != label}
                               | {"method": {"sigma": None, "sigma_upper": est.sigma_upper}})
    return SigmaAnswer(None, None, est.sigma_upper, "method",
                       f"undefined ({why}): only the upper bound is given", alt)


def _channel_result(name: str, runs: list[RunResult], hats, cfg: CampaignConfig):
    """One tested channel across its runs; returns (ChannelResult, the runs, re-estimated if needed)."""
    warnings = []
    homog = _homogeneity(runs, cfg, warnings)
    between = homog.var_dx_between if homog is not None else None
    if between is not None and homog.between_run_dominates:
        runs = [_with_between_run_uncertainty(r, cfg, between) for r in runs]
    pooled = pooled_estimate(runs, cfg, between) if len(runs) >= 2 else None
    bounds = method.worst_bounds([r.estimate.bounds for r in runs])
    worst = max(runs, key=lambda r: max(abs(r.estimate.bounds[0]), abs(r.estimate.bounds[1])))
    verdicts = [r.estimate.verdict for r in runs]
    if cfg.bias_max is not None:  # the optional norm on the bias enters the verdict
        verdicts += [r.bias_decision.decision for r in runs]
        bad = [r.name for r in runs if r.bias_decision.decision != "pass"]
        if bad:
            warnings.append(f"the bias norm |a| <= {cfg.bias_max:g} {cfg.units} is not met with certainty in "
                            f"{', '.join(bad)}; the campaign verdict includes it")
    est = pooled if pooled is not None else runs[0].estimate
    pc = est.p_conformance
    try:  # content P at confidence gamma, beside the paper's point bounds (17)
        tb = method.tolerance_bounds([r.estimate for r in runs], content=cfg.P, confidence=cfg.tolerance_confidence)
    except ValueError as e:
        tb = None
        warnings.append(f"tolerance bounds not computed: {e}")
    res = ChannelResult(name, tuple(r.name for r in runs), bounds, _campaign_verdict(verdicts), worst.name,
                        pooled, homog, _sigma_answer(est, hats, name), tuple(warnings),
                        None if pc is None else float(pc), tb, _channel_standard(runs, cfg))
    return res, runs


def _channel_standard(runs: list[RunResult], cfg: CampaignConfig):
    """Repeatability of the channel's settle points across its runs (run-ups), at the runs' mean
    sec(latitude) (1 without latitude); None with fewer than two runs with a settle point."""
    got = [r.standards for r in runs if r.standards is not None and math.isfinite(r.standards.settle.value)]
    if not cfg.wants_standards or len(got) < 2:
        return None
    from . import standards
    secs = [s.latitude.sec for s in got if math.isfinite(s.latitude.sec)]
    return standards.campaign_verdict([s.settle.value for s in got], float(np.mean(secs)) if secs else 1.0,
                                      standard=cfg.standard, limits=cfg.limits)


def _analyze_specs(cfg: CampaignConfig, progress):
    runs, hats = [], []
    for i, spec in enumerate(cfg.runs):
        def p(stage, fraction=None, i=i):
            progress(f"run {i + 1}/{len(cfg.runs)} {stage}", (i + (fraction or 0.0)) / len(cfg.runs))
        cache = {}
        if spec.channels:
            hats.append(analyze_hat(spec, cfg, p, cache))
            runs.extend(analyze_run(pair, cfg, p, cache) for pair in spec.pairwise())
        else:
            runs.append(analyze_run(spec, cfg, p, cache))
    return runs, hats


def analyze_campaign(cfg: CampaignConfig | str | Path, *, progress=None) -> CampaignResult:
    """Analyze every run of a campaign and combine them per tested channel.

    Parameters
    ----------
    cfg : a :class:`CampaignConfig` or the path of a campaign file.
    progress : optional callable(stage: str, fraction: float | None) for a progress display.
    """
    if not isinstance(cfg, CampaignConfig):
        cfg = load_campaign(cfg)
    progress = progress or _noop
    runs, hats = _analyze_specs(cfg, progress)
    progress("combining runs", 1.0)
    warnings = [w for h in hats for w in (f"{h.name}: {x}" for x in h.result.warnings)]
    if hats:
        warnings += [f"{h.name} (with the reference's prior): {x}" for h in hats if h.result_with_prior
                     for x in h.result_with_prior.warnings if x not in h.result.warnings]
    if not runs:
        return CampaignResult(config=cfg, runs=(), bounds=(math.nan, math.nan), verdict="undecided",
                              worst_run="", pooled=None, homogeneity=None,
                              warnings=tuple(warnings + ["no channel is marked as the reference: only the "
                                                         "N-cornered hat is given, no verdict"]),
                              hats=tuple(hats))
    by_channel: dict[str, list[RunResult]] = {}
    for r in runs:
        by_channel.setdefault(r.channel, []).append(r)
    channels, new_runs = [], {}
    for name, rs in by_channel.items():
        c, rs = _channel_result(name, rs, hats, cfg)
        channels.append(c)
        new_runs.update({r.name: r for r in rs})
        warnings += [w if len(by_channel) == 1 else f"{name}: {w}" for w in c.warnings]
    runs = [new_runs[r.name] for r in runs]
    bounds = method.worst_bounds([c.bounds for c in channels])
    worst = max(runs, key=lambda r: max(abs(r.estimate.bounds[0]), abs(r.estimate.bounds[1])))
    one = channels[0] if len(channels) == 1 else None
    return CampaignResult(config=cfg, runs=tuple(runs), bounds=bounds,
                          verdict=_campaign_verdict(c.verdict for c in channels), worst_run=worst.name,
                          pooled=one.pooled if one else None, homogeneity=one.homogeneity if one else None,
                          warnings=tuple(warnings), hats=tuple(hats), channels=tuple(channels))


def _hull(tbs) -> dict | None:
    """The campaign's tolerance bounds: the hull of its channels' (each at the same content
    and confidence), as [lower, upper] with the content and confidence; None without any."""
    tbs = [t for t in tbs if t is not None]
    if not tbs:
        return None
    lo = min(float(t.interval[0]) for t in tbs)
    hi = max(float(t.interval[1]) for t in tbs)
    return _clean({"interval": [lo, hi], "content": tbs[0].content, "confidence": tbs[0].confidence,
                   "method": tbs[0].method, "channels": len(tbs)})


def _scaled(m: Moments, f: float) -> Moments:
    """The moments of f x from those of x (exact)."""
    return Moments(m.n, m.mean * f, m.m2 * f**2, m.m3 * f**3, m.m4 * f**4)
