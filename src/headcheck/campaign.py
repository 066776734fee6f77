"""A campaign: the runs, the reference, the norm; and the analyze pipeline over them.

read -> align -> difference -> statistics -> diagnostics -> method, per run; then the campaign's
worst-case bounds, its verdict and the homogeneity of the runs. The campaign file is TOML::

    title = "Sea trials 2026"
    units = "arcmin"            # units of every sigma here and of the results
    variant = 2                 # 1, 2 or 3 (table 1)
    tested_model = "normal"     # normal | uniform | empirical
    reference_model = "normal"  # normal | uniform
    P = 0.997
    M = 1.0
    correlation = "auto"        # auto (correlation-aware D(D~_x)) | iid (the paper's)
    [reference]
    sigma_ref = 0.6             # and one of eps_ref, var_sigma_ref2, n_cal; sigma_ref_max optional
    eps_ref = 0.05
    [norm]
    sigma_max = 2.0
    bias_max = 5.0              # optional
    [align]
    offset = "auto"             # none | auto | seconds
    max_gap_s = 1.0             # optional; also tolerance_s, interpolate, correction (a file),
                                # compensate_rate (default true: remove heading rate x stamp mismatch)
    [[runs]]
    name = "Run 1"
    tested = "run1_tested.csv"  # relative to this file, or a table {path, format, time_column,
    reference = "run1_ref.nmea" #   heading_column, unit, sentence, allow_missing_checksum, start_time, rate}
    # or: difference = "run1_x.csv"
    # or three or more channels (N-cornered hat, and the paper's method for each channel
    # against the one marked reference):
    # channels = [{name = "gyro 1", path = "g1.nmea"}, {name = "INS", path = "ins.nmea", reference = true}, ...]
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from . import __version__, method
from .angles import UNITS, from_deg
from .errors import HeadcheckError, InputError
from .models import get_model
from .reference import Reference
from .stats import Moments
from .jsonout import clean as _clean

_TOP_KEYS = {"title", "units", "variant", "tested_model", "reference_model", "model", "P", "M",
             "correlation", "reference", "norm", "align", "runs"}
_REF_KEYS = {"sigma_ref", "sigma_ref_max", "eps_ref", "var_sigma_ref2", "n_cal"}
_NORM_KEYS = {"sigma_max", "bias_max"}
_ALIGN_KEYS = {"offset", "tolerance_s", "max_gap_s", "interpolate", "correction", "compensate_rate"}
_RUN_KEYS = {"name", "tested", "reference", "difference", "channels"}
_FILE_KEYS = {"path", "format", "time_column", "heading_column", "column", "unit", "sentence",
              "allow_missing_checksum", "start_time", "rate"}


@dataclass(frozen=True)
class FileSpec:
    """One input file and how to read it (see :func:`headcheck.readers.read_heading`)."""

    path: Path
    format: str = "auto"
    time_column: str | int | None = None
    heading_column: str | int | None = None
    column: str | int | None = None
    unit: str = "deg"
    sentence: str | None = None
    allow_missing_checksum: bool = False
    start_time: str | float | None = None
    rate: float | None = None

    def reader_kwargs(self) -> dict:
        kw = dict(format=self.format, time_column=self.time_column, heading_column=self.heading_column,
                  unit=self.unit, sentence=self.sentence, allow_missing_checksum=self.allow_missing_checksum,
                  start_time=self.start_time, rate=self.rate)
        return kw


@dataclass(frozen=True)
class ChannelSpec:
    """One heading channel of a multi-channel run."""

    name: str
    file: FileSpec
    reference: bool = False


@dataclass(frozen=True)
class RunSpec:
    name: str
    tested: FileSpec | None = None
    reference: FileSpec | None = None
    difference: FileSpec | None = None
    channels: tuple[ChannelSpec, ...] = ()

    @property
    def reference_channel(self) -> ChannelSpec | None:
        return next((c for c in self.channels if c.reference), None)

    def pairwise(self) -> list["RunSpec"]:
        """The paper's two-channel runs of a multi-channel run: each channel against the reference."""
        ref = self.reference_channel
        if ref is None:
            return []
        return [RunSpec(f"{self.name}: {c.name} vs {ref.name}", tested=c.file, reference=ref.file)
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
            "align": {k: (str(v) if isinstance(v, Path) else v) for k, v in self.align.items()},
            "campaign_file": self.source,
        }


# ------------------------------------------------------------------ loading
def _bad(path, problem):
    return InputError(path, problem)


def _check_keys(path, where, table, allowed):
    if not isinstance(table, dict):
        raise _bad(path, f"{where} must be a table")
    unknown = sorted(set(table) - allowed)
    if unknown:
        raise _bad(path, f"unknown key '{where + '.' if where else ''}{unknown[0]}' "
                         f"(allowed: {', '.join(sorted(allowed))})")


def _num(path, where, v, *, positive=False, nonneg=False, integer=False):
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise _bad(path, f"'{where}' must be a number, got {v!r}")
    if integer and int(v) != v:
        raise _bad(path, f"'{where}' must be a whole number, got {v!r}")
    if not math.isfinite(v) or (positive and not v > 0) or (nonneg and not v >= 0):
        raise _bad(path, f"'{where}' must be {'positive' if positive else 'non-negative'} and finite, got {v!r}")
    return int(v) if integer else float(v)


def _file_spec(path, base: Path, where, v) -> FileSpec:
    if isinstance(v, str):
        return FileSpec(path=(base / v))
    _check_keys(path, where, v, _FILE_KEYS)
    if "path" not in v:
        raise _bad(path, f"'{where}.path' is missing")
    kw = dict(v)
    kw["path"] = base / kw["path"]
    if "unit" in kw and kw["unit"] not in UNITS:
        raise _bad(path, f"'{where}.unit' must be one of {', '.join(UNITS)}, got {kw['unit']!r}")
    if "rate" in kw:
        kw["rate"] = _num(path, f"{where}.rate", kw["rate"], positive=True)
    return FileSpec(**kw)


def model_name(tested_model="normal", reference_model="normal", model=None) -> str:
    """The paper's model from the two laws ("empirical" for the tested one takes mu4 from the data)."""
    if model is not None:
        return get_model(model).name
    if tested_model == "empirical":
        return "empirical"
    return get_model("laws", tested_law=tested_model, reference_law=reference_model).name


def load_campaign(path) -> CampaignConfig:
    """Read and validate a campaign file; errors name the file and the key."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise _bad(path, "no such campaign file") from None
    except tomllib.TOMLDecodeError as e:
        raise _bad(path, f"not valid TOML: {e}") from None
    except UnicodeDecodeError:
        raise _bad(path, "not a UTF-8 text file") from None
    base = path.parent
    _check_keys(path, "", data, _TOP_KEYS)
    units = data.get("units", "deg")
    if units not in UNITS:
        raise _bad(path, f"'units' must be one of {', '.join(UNITS)}, got {units!r}")
    variant = data.get("variant", 2)
    if variant not in (1, 2, 3) or isinstance(variant, bool):
        raise _bad(path, f"'variant' must be 1, 2 or 3, got {variant!r}")
    tm, rm = data.get("tested_model", "normal"), data.get("reference_model", "normal")
    if tm not in ("normal", "uniform", "empirical"):
        raise _bad(path, f"'tested_model' must be normal, uniform or empirical, got {tm!r}")
    if rm not in ("normal", "uniform"):
        raise _bad(path, f"'reference_model' must be normal or uniform, got {rm!r}")
    try:
        model = model_name(tm, rm, data.get("model"))
    except ValueError as e:
        raise _bad(path, f"'model': {e}") from None
    P = _num(path, "P", data.get("P", 0.997), positive=True)
    if not P < 1:
        raise _bad(path, f"'P' must be in (0, 1), got {P!r}")
    M = _num(path, "M", data.get("M", 1.0), positive=True)
    if M > 1:
        raise _bad(path, f"'M' must be in (0, 1], got {M!r}")
    correlation = data.get("correlation", "auto")
    if correlation not in ("auto", "iid"):
        raise _bad(path, f"'correlation' must be auto or iid, got {correlation!r}")

    if "reference" not in data:
        raise _bad(path, "the [reference] table is missing (sigma_ref and eps_ref, var_sigma_ref2 or n_cal)")
    ref_t = data["reference"]
    _check_keys(path, "reference", ref_t, _REF_KEYS)
    if "sigma_ref" not in ref_t:
        raise _bad(path, "'reference.sigma_ref' is missing")
    vals = {k: _num(path, f"reference.{k}", v, nonneg=True) for k, v in ref_t.items()}
    try:
        reference = Reference.from_any(vals["sigma_ref"], eps_ref=vals.get("eps_ref"),
                                       var_sigma_ref2=vals.get("var_sigma_ref2"), n_cal=vals.get("n_cal"),
                                       sigma_ref_max=vals.get("sigma_ref_max"))
    except ValueError as e:
        raise _bad(path, f"[reference]: {e}") from None

    if "norm" not in data:
        raise _bad(path, "the [norm] table is missing (sigma_max)")
    _check_keys(path, "norm", data["norm"], _NORM_KEYS)
    if "sigma_max" not in data["norm"]:
        raise _bad(path, "'norm.sigma_max' is missing")
    sigma_max = _num(path, "norm.sigma_max", data["norm"]["sigma_max"], positive=True)
    bias_max = data["norm"].get("bias_max")
    if bias_max is not None:
        bias_max = _num(path, "norm.bias_max", bias_max, positive=True)

    align = dict(data.get("align", {}))
    _check_keys(path, "align", align, _ALIGN_KEYS)
    if "offset" in align:
        align["offset"] = _offset(path, align["offset"])
    for k in ("tolerance_s", "max_gap_s"):
        if k in align:
            align[k] = _num(path, f"align.{k}", align[k], positive=True)
    for k in ("interpolate", "compensate_rate"):
        if k in align and not isinstance(align[k], bool):
            raise _bad(path, f"'align.{k}' must be true or false, got {align[k]!r}")
    if "correction" in align:
        align["correction"] = base / align["correction"]

    runs_t = data.get("runs")
    if not runs_t or not isinstance(runs_t, list):
        raise _bad(path, "no [[runs]] given")
    runs, names = [], set()
    for i, r in enumerate(runs_t):
        where = f"runs[{i}]"
        _check_keys(path, where, r, _RUN_KEYS)
        name = str(r.get("name", f"run {i + 1}"))
        if name in names:
            raise _bad(path, f"'{where}.name' repeats the run name {name!r}")
        names.add(name)
        if "channels" in r:
            if any(k in r for k in ("tested", "reference", "difference")):
                raise _bad(path, f"'{where}': give either channels or tested + reference (or difference)")
            runs.append(RunSpec(name, channels=_channels(path, base, where, r["channels"])))
        elif "difference" in r:
            if "tested" in r or "reference" in r:
                raise _bad(path, f"'{where}': give either difference or tested + reference, not both")
            runs.append(RunSpec(name, difference=_file_spec(path, base, f"{where}.difference", r["difference"])))
        else:
            for k in ("tested", "reference"):
                if k not in r:
                    raise _bad(path, f"'{where}.{k}' is missing")
            runs.append(RunSpec(name, tested=_file_spec(path, base, f"{where}.tested", r["tested"]),
                                reference=_file_spec(path, base, f"{where}.reference", r["reference"])))
    return CampaignConfig(runs=tuple(runs), reference=reference, sigma_max=sigma_max, units=units,
                          title=str(data.get("title", path.stem)), variant=int(variant), model=model,
                          P=P, M=M, bias_max=bias_max, correlation=correlation, align=align,
                          source=str(path))


def _channels(path, base, where, chans) -> tuple[ChannelSpec, ...]:
    if not isinstance(chans, list) or len(chans) < 3:
        raise _bad(path, f"'{where}.channels' must list at least 3 channels (two: use tested + reference)")
    out, names = [], set()
    for j, c in enumerate(chans):
        w = f"{where}.channels[{j}]"
        _check_keys(path, w, c, _FILE_KEYS | {"name", "reference"})
        name = str(c.get("name", f"channel {j + 1}"))
        if name in names:
            raise _bad(path, f"'{w}.name' repeats the channel name {name!r}")
        names.add(name)
        is_ref = c.get("reference", False)
        if not isinstance(is_ref, bool):
            raise _bad(path, f"'{w}.reference' must be true or false, got {is_ref!r}")
        fs = _file_spec(path, base, w, {k: v for k, v in c.items() if k not in ("name", "reference")})
        out.append(ChannelSpec(name, fs, is_ref))
    if sum(c.reference for c in out) > 1:
        raise _bad(path, f"'{where}.channels': mark at most one channel as reference")
    return tuple(out)


def _offset(path, v):
    if isinstance(v, str) and v in ("auto", "none"):
        return v
    if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v):
        return float(v)
    if isinstance(v, str):
        try:
            return float(v)
        except ValueError:
            pass
    raise _bad(path or "--offset", f"offset must be auto, none or a number of seconds, got {v!r}")


def config_from_args(run_groups, *, reference, sigma_max, variant=2, offset="none", units="deg",
                     model="2", M=1.0, P=0.997, bias_max=None, correlation="auto",
                     unit_in="deg", compensate_rate=True) -> CampaignConfig:
    """A campaign from the CLI's repeated `--run NAME --tested F --reference F` groups."""
    runs = []
    for i, g in enumerate(run_groups):
        name = g.get("name", f"run {i + 1}")
        if "difference" in g:
            if "tested" in g or "reference" in g:
                raise HeadcheckError(f"run {name!r}: give either --difference or --tested and --reference")
            runs.append(RunSpec(name, difference=FileSpec(Path(g["difference"]), unit=unit_in)))
        else:
            missing = [k for k in ("tested", "reference") if k not in g]
            if missing:
                raise HeadcheckError(f"run {name!r}: --{missing[0]} FILE is missing")
            runs.append(RunSpec(name, tested=FileSpec(Path(g["tested"]), unit=unit_in),
                                reference=FileSpec(Path(g["reference"]), unit=unit_in)))
    if len({r.name for r in runs}) != len(runs):
        raise HeadcheckError("run names must be distinct (--run NAME)")
    try:
        model = get_model(model).name
    except ValueError as e:
        raise HeadcheckError(str(e)) from None
    return CampaignConfig(runs=tuple(runs), reference=reference, sigma_max=sigma_max, units=units,
                          variant=variant, model=model, M=M, P=P, bias_max=bias_max,
                          correlation=correlation,
                          align={"offset": _offset(None, offset), "compensate_rate": bool(compensate_rate)})


def override(cfg: CampaignConfig, *, variant=None, offset=None, units=None, correlation=None,
             compensate_rate=None) -> CampaignConfig:
    """The command line's options win over the campaign file's."""
    kw = {}
    if variant is not None:
        kw["variant"] = variant
    if correlation is not None:
        kw["correlation"] = correlation
    if offset is not None:
        kw["align"] = {**cfg.align, "offset": _offset(None, offset)}
    if compensate_rate is not None:
        kw["align"] = {**kw.get("align", cfg.align), "compensate_rate": bool(compensate_rate)}
    if units is not None and units != cfg.units:
        raise HeadcheckError(f"--units {units} differs from the campaign file's units {cfg.units}: "
                             "change the file, so that its sigma values and the results agree")
    return replace(cfg, **kw) if kw else cfg


# ------------------------------------------------------------------ results

@dataclass(frozen=True)
class RunResult:
    """One run: where its numbers came from, the estimate, the diagnostics, the series."""

    name: str
    files: dict
    units: str
    moments: Moments
    estimate: method.Estimate
    alignment: dict | None
    rejected: dict
    diagnostics: object | None
    bias_decision: method.Decision | None
    warnings: tuple[str, ...]
    series: tuple | None = field(default=None, repr=False, compare=False)

    def to_dict(self) -> dict:
        e = self.estimate.to_dict()
        d = {"name": self.name, "files": self.files, "units": self.units}
        d.update({k: e[k] for k in ("n", "mean", "mean_sd", "var", "sigma", "sigma_upper", "sigma_sd",
                                    "sigma_sd_iid", "eps", "sigma_sd_floor", "n_max", "var_dx",
                                    "var_dx_iid", "bounds", "bounds_conservative", "variance_decision",
                                    "direct_decision", "eps_decision", "verdict", "model", "K")})
        d["excess_kurtosis"] = _clean(self.moments.excess_kurtosis)
        al = self.alignment or {}
        d["time_offset_s"] = _clean(al.get("time_offset_s"))
        d["time_offset_sd_s"] = _clean(al.get("time_offset_sd_s"))
        d["offset_applied_s"] = _clean(al.get("offset_applied_s"))
        d["gaps"] = _clean(al.get("gaps", []))
        d["alignment"] = _clean(al) if al else None
        d["rejected"] = _clean(self.rejected)
        diag = self.diagnostics.to_dict() if self.diagnostics is not None else {}
        d["n_eff"] = _clean(diag.get("n_eff"))
        for k in ("periodic", "stationarity", "law", "allan"):
            d[k] = _clean(diag.get(k))
        d["diagnostics"] = _clean({k: v for k, v in diag.items()
                                   if k not in ("periodic", "stationarity", "law", "allan", "warnings")})
        d["bias_decision"] = self.bias_decision.to_dict() if self.bias_decision else None
        d["warnings"] = list(self.warnings)
        return d

    def series_frame(self):
        """The difference series as a polars DataFrame (t [s], x [units], segment)."""
        import polars as pl

        t, x, segs = self.series
        seg = np.zeros(len(x), dtype=np.int32)
        for i, (a, b) in enumerate(segs):
            seg[a:b] = i
        return pl.DataFrame({"t": t, "x": x, "segment": seg})

    def __repr__(self) -> str:
        return f"RunResult({self.name!r}, {self.estimate!r})"

    def _repr_html_(self) -> str:
        from .report import to_html_table

        return to_html_table(self.to_dict())


@dataclass(frozen=True)
class CampaignResult:
    """All runs and the campaign's answer: worst-case bounds, verdict, homogeneity."""

    config: CampaignConfig
    runs: tuple[RunResult, ...]
    bounds: tuple[float, float]
    verdict: str
    worst_run: str
    pooled: method.Estimate | None
    homogeneity: object | None
    warnings: tuple[str, ...]
    hats: tuple[HatRun, ...] = ()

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
                "worst_run": self.worst_run,
                "variant": self.config.variant,
                "pooled": self.pooled.to_dict() if self.pooled is not None else None,
                "homogeneity": _clean(h),
                "recommended_variant": (h or {}).get("recommended_variant"),
                "warnings": list(self.warnings),
            },
            "hat": [h.to_dict() for h in self.hats],
        }

    def to_frame(self):
        """One row per run (polars DataFrame) with the main numbers."""
        import polars as pl

        rows = []
        for r in self.runs:
            d = r.to_dict()
            rows.append({k: d[k] for k in ("name", "n", "mean", "var", "sigma", "sigma_sd", "sigma_sd_iid",
                                           "eps", "n_eff", "verdict")}
                        | {"bounds_lower": d["bounds"][0], "bounds_upper": d["bounds"][1],
                           "variance_decision": d["variance_decision"]["decision"]})
        return pl.DataFrame(rows)

    def __repr__(self) -> str:
        return (f"CampaignResult({len(self.runs)} runs, bounds=[{self.bounds[0]:.4g}, {self.bounds[1]:.4g}] "
                f"{self.config.units}, verdict={self.verdict})")

    def _repr_html_(self) -> str:
        from .report import to_html_table

        return to_html_table({"campaign": self.to_dict()["campaign"],
                              "runs": [r.to_dict() for r in self.runs]})


# ------------------------------------------------------------------ the pipeline
def _noop(stage, fraction=None):
    return None


def _read_logs(files: list, cache: dict | None) -> list:
    """The logs of several FileSpecs, read together (readers.read_many), through the cache."""
    from . import readers

    keys = [(str(f.path), tuple(sorted(f.reader_kwargs().items(), key=lambda kv: kv[0]))) for f in files]
    todo = [i for i, k in enumerate(keys) if cache is None or k not in cache]
    todo = list(dict((keys[i], i) for i in todo).values())  # a file named twice is read once
    got = dict(zip(todo, readers.read_many([(files[i].path, files[i].reader_kwargs()) for i in todo])))
    out = {}
    for i in todo:
        out[keys[i]] = got[i]
        if cache is not None:
            cache[keys[i]] = got[i]
    return [out[k] if k in out else cache[k] for k in keys]


def _read_run(spec: RunSpec, cfg: CampaignConfig, progress, cache=None):
    """Read and align one run; returns t [s], x [deg], segments, alignment dict, rejected."""
    from . import align, readers

    if spec.difference is not None:
        progress(f"{spec.name}: reading difference series")
        f = spec.difference
        dl = readers.read_difference(f.path, column=f.column, time_column=f.time_column, unit=f.unit)
        x = np.asarray(dl.x, dtype=float)
        t = np.asarray(dl.t, dtype=float) if dl.t is not None else np.arange(x.size, dtype=float)
        segments = [(0, x.size)]
        return t, x, segments, None, {"difference": dict(dl.rejected)}, dl.t is None
    progress(f"{spec.name}: reading tested and reference logs")
    tl, rl = _read_logs([spec.tested, spec.reference], cache)
    progress(f"{spec.name}: aligning")
    kw = dict(cfg.align)
    corr = kw.pop("correction", None)
    if corr is not None:
        kw["correction"] = align.read_correction(corr)
    al = align.align(tl, rl, **kw)
    d = al.to_dict()
    return al.t, al.x, [tuple(s) for s in al.segments], d, d.get("rejected", {}), False


def analyze_run(spec: RunSpec, cfg: CampaignConfig, progress=_noop, cache=None) -> RunResult:
    """The whole per-run chain for one two-channel run of a campaign."""
    from . import diagnostics

    t, x_deg, segments, al, rejected, no_time = _read_run(spec, cfg, progress, cache)
    if x_deg.size < 10:
        where = spec.difference.path if spec.difference else spec.tested.path
        raise InputError(where, f"run {spec.name!r}: only {x_deg.size} paired samples; at least 10 needed")
    x = from_deg(x_deg, cfg.units)
    mom = Moments.from_array(x)
    m = get_model(cfg.model)
    progress(f"{spec.name}: diagnostics")
    diag = diagnostics.diagnose(x, t, sigma_ref=cfg.reference.sigma_ref, reference_law=m.reference_law,
                                segments=segments)
    corr = cfg.correlation == "auto"
    mean_sd = float(diag.mean_sd) if corr and diag.mean_sd is not None else None  # correlation-aware
    est = method.estimate_moments(mom, cfg.reference, cfg.sigma_max, model=m, M=cfg.M, P=cfg.P,
                                  variant=cfg.variant, var_dx=diag.var_dx if corr else None,
                                  mean_sd=mean_sd)
    warnings = list(diag.warnings)
    if no_time:
        warnings.append("the difference series has no time column: samples are taken as equally spaced "
                        "at 1 s, so periods and the Allan deviation are in samples, not seconds")
    if not est.defined:
        warnings.append(f"D~_x <= sigma_ref^2: the tested channel is not resolved by this reference; "
                        f"only the upper bound sigma <= {est.sigma_upper:.4g} {cfg.units} is given")
    if corr and est.defined and est.sigma_sd > 2 * est.sigma_sd_iid:
        warnings.append(f"correlated samples: the sd of sigma~ is {est.sigma_sd / est.sigma_sd_iid:.1f} times "
                        f"the paper's iid value (n_eff = {diag.n_eff:.4g} of n = {mom.n}); the verdict uses "
                        "the correlation-aware value")
    vd, dd = est.variance_decision.decision, est.verdict
    if (vd == "reject" and dd == "pass") or (vd == "accept" and dd == "fail"):
        warnings.append(f"the variance criterion (5')/(5'') says {vd} but the direct criterion (5''') says "
                        f"{dd}: the reference's actual sigma_ref differs from its norm sigma_ref,max")
    sync = (al or {}).get("sync_variance")
    if sync is not None and mom.var > 0:
        share = sync / UNITS[cfg.units] ** 2 / mom.var  # deg^2 -> units^2
        if share > 0.1:
            est_off, est_sd = al.get("time_offset_s"), al.get("time_offset_sd_s") or 0.0
            applied = al.get("offset_applied_s") or 0.0
            if est_off is not None and abs(est_off - applied) > max(3 * est_sd, 1e-3):
                warnings.append(f"synchronisation: the clocks differ by {est_off:.3g} +- {est_sd:.2g} s but "
                                f"{applied:.3g} s is applied; heading rate x this offset explains "
                                f"{100 * share:.0f} % of the difference variance: use offset = auto")
            else:
                warnings.append(f"synchronisation: heading rate x the stamp mismatch of nearest-sample pairing "
                                f"(mean {al.get('pair_dt_mean_s') or 0:.3g} s, max {al.get('pair_dt_max_s') or 0:.3g} s) "
                                f"explains {100 * share:.0f} % of the difference variance; it inflates D~_x "
                                "(sigma~ too large: a supplier's risk). Log both units at common instants or "
                                "faster, or set align.interpolate = true (its variance factor is reported)")
    bias = None
    if cfg.bias_max is not None:
        bias = method.bias_criterion(mom.mean, est.mean_sd, cfg.bias_max, cfg.P)
    files = spec.files()
    return RunResult(name=spec.name, files=files, units=cfg.units, moments=mom, estimate=est,
                     alignment=al, rejected=rejected, diagnostics=diag, bias_decision=bias,
                     warnings=tuple(warnings), series=(t, x, segments))


@dataclass(frozen=True)
class HatRun:
    """The N-cornered hat of one multi-channel run (variances in units^2, sigmas in units)."""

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


def analyze_hat(spec: RunSpec, cfg: CampaignConfig, progress=_noop, cache=None) -> HatRun:
    """Each channel's sigma from the pairwise differences of a run's N >= 3 channels.

    Channels are paired on the slowest channel's stamps (no interpolation); with
    ``align.offset = "auto"`` each channel's clock offset against that channel is estimated
    first and removed (a latency biases the hat, as it does the two-channel method). With a
    reference channel, a second solution uses the reference's sigma_ref and eps_ref as a prior.
    """
    from . import align, hat
    from .angles import wrap180

    names = [c.name for c in spec.channels]
    progress(f"{spec.name}: reading {', '.join(names)}")
    logs = _read_logs([c.file for c in spec.channels], cache)
    base_i = int(np.argmax([np.median(np.diff(lg.t)) if lg.t.size > 1 else 0.0 for lg in logs]))
    offsets = {}
    mode = cfg.align.get("offset", "none")
    if mode == "auto":
        progress(f"{spec.name}: clock offsets")
        for nm, lg in zip(names, logs):
            if nm != names[base_i]:
                off, _sd = align.estimate_offset(lg, logs[base_i])
                offsets[nm] = -off  # added to that channel's stamps
    elif mode != "none":
        raise HeadcheckError(f"run {spec.name!r}: a multi-channel run takes offset = auto or none, "
                             f"not a single number ({mode!r})")
    t, hd, info = hat.align_channels(logs, names, base=names[base_i], offsets=offsets or None,
                                     return_info=True)
    if t.size < 10:
        raise InputError(spec.channels[0].file.path, f"run {spec.name!r}: only {t.size} common samples")
    # heading change between each channel's picked sample and the base stamp, removed with the
    # base channel's rate as align() does for two channels (align.compensate_rate)
    base = logs[base_i]
    u = np.unwrap(base.heading, period=360.0)
    max_gap = 3.0 * float(np.median(np.diff(base.t)))
    omega, ok, _span = align._central_rate(base.t, u, max_gap)
    bi = info["base_index"]
    om, okb = omega[bi], ok[bi] & bool(cfg.align.get("compensate_rate", True))
    hd = {nm: hd[nm] - np.where(okb, om * info["mismatch_s"][nm], 0.0) for nm in names}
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
    pairing = {k: v for k, v in info.items() if k not in ("segments", "mismatch_s", "base_index")}
    pairing["rate_compensated"] = int(np.count_nonzero(okb))
    pairing["n_segments"] = len(segs or [])
    return HatRun(spec.name, tuple(names), ref.name if ref else None, cfg.units, res, res_p,
                  offsets, pairing)


def _with_between_run_uncertainty(r: RunResult, cfg: CampaignConfig, var_dx_between: float) -> RunResult:
    """Re-estimate a run with D(D~_x) no smaller than the run-to-run variance of D~_x."""
    e = r.estimate
    if var_dx_between <= e.var_dx:
        return r
    m = get_model(cfg.model)
    new = method.estimate_moments(r.moments, cfg.reference, cfg.sigma_max, model=m, M=cfg.M, P=cfg.P,
                                  variant=cfg.variant, var_dx=var_dx_between, mean_sd=e.mean_sd)
    w = (f"the run-to-run spread of D~_x exceeds this run's own uncertainty: D(D~_x) = {var_dx_between:.4g} "
         f"from the spread between runs replaces {e.var_dx:.4g}"
         + (f"; the verdict changes from {e.verdict} to {new.verdict}" if new.verdict != e.verdict else ""))
    return replace(r, estimate=new, warnings=r.warnings + (w,))


def _campaign_verdict(verdicts):
    if "fail" in verdicts:
        return "fail"
    if all(v == "pass" for v in verdicts):
        return "pass"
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


def analyze_campaign(cfg: CampaignConfig | str | Path, *, progress=None) -> CampaignResult:
    """Analyze every run of a campaign and combine them.

    Parameters
    ----------
    cfg : a :class:`CampaignConfig` or the path of a campaign file.
    progress : optional callable(stage: str, fraction: float | None) for a progress display.
    """
    from . import diagnostics

    if not isinstance(cfg, CampaignConfig):
        cfg = load_campaign(cfg)
    progress = progress or _noop
    runs, hats = [], []
    for i, spec in enumerate(cfg.runs):
        def p(stage, fraction=None, i=i):
            progress(f"run {i + 1}/{len(cfg.runs)} {stage}", (i + (fraction or 0.0)) / len(cfg.runs))
        cache = {}
        if spec.channels:
            hats.append(analyze_hat(spec, cfg, p, cache))
            for pair in spec.pairwise():
                runs.append(analyze_run(pair, cfg, p, cache))
        else:
            runs.append(analyze_run(spec, cfg, p, cache))
    progress("combining runs", 1.0)
    warnings = [w for h in hats for w in (f"{h.name}: {x}" for x in h.result.warnings)]
    if not runs:
        return CampaignResult(config=cfg, runs=(), bounds=(math.nan, math.nan), verdict="undecided",
                              worst_run="", pooled=None, homogeneity=None,
                              warnings=tuple(warnings + ["no channel is marked as the reference: only the "
                                                         "N-cornered hat is given, no verdict"]),
                              hats=tuple(hats))
    homog = None
    if len(runs) >= 2:
        homog = diagnostics.homogeneity([
            {"n": r.moments.n, "mean": r.moments.mean, "mean_sd": r.estimate.mean_sd,
             "var": r.moments.var, "var_dx": r.estimate.var_dx} for r in runs])
        warnings.extend(homog.warnings)
        rv = homog.recommended_variant
        if cfg.variant == 2 and rv == 3:
            warnings.append("the run means differ beyond their uncertainty: variant 3 (a changes from run to "
                            "run) fits the data, not variant 2; the campaign bounds are the worst over the runs")
        elif cfg.variant == 1 and any(abs(r.moments.mean) > 3 * r.estimate.mean_sd for r in runs):
            warnings.append("variant 1 assumes a = 0 but a run mean differs from 0 beyond 3 sd: use variant 2 or 3")
    between = getattr(homog, "var_dx_between", None) if homog is not None else None
    if between is not None and getattr(homog, "between_run_dominates", False):
        runs = [_with_between_run_uncertainty(r, cfg, between) for r in runs]
    pooled = pooled_estimate(runs, cfg, between) if len(runs) >= 2 else None
    bounds = method.worst_bounds([r.estimate.bounds for r in runs])
    worst = max(runs, key=lambda r: max(abs(r.estimate.bounds[0]), abs(r.estimate.bounds[1])))
    verdicts = [r.estimate.verdict for r in runs]
    if cfg.bias_max is not None:  # the optional norm on the bias enters the campaign's verdict
        verdicts += [r.bias_decision.decision for r in runs]
        bad = [r.name for r in runs if r.bias_decision.decision != "pass"]
        if bad:
            warnings.append(f"the bias norm |a| <= {cfg.bias_max:g} {cfg.units} is not met with certainty in "
                            f"{', '.join(bad)}; the campaign verdict includes it")
    verdict = _campaign_verdict(verdicts)
    return CampaignResult(config=cfg, runs=tuple(runs), bounds=bounds, verdict=verdict,
                          worst_run=worst.name, pooled=pooled, homogeneity=homog, warnings=tuple(warnings),
                          hats=tuple(hats))
