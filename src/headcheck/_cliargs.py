"""Campaign configurations from command-line arguments (the CLI's; the library knows no argv).

``headcheck analyze --run A --tested F --reference R ...`` groups are split here
(:func:`group_runs`), turned into a :class:`~headcheck.campaign.CampaignConfig`
(:func:`config_from_args`), and the command line's options override a campaign file's
(:func:`override`). Values are checked with :mod:`headcheck.options`, the rules the campaign
file uses.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

from . import options
from .errors import HeadcheckError

#: The per-run options of ``analyze`` (each ``--run`` starts a group).
RUN_OPTIONS = {"--run": "name", "--tested": "tested", "--reference": "reference", "--difference": "difference"}
#: One-line reader choices of ``analyze`` -> (applies to, reader keyword).
READER_OPTIONS = {
    "tested_column": ("tested", "heading_column"),
    "reference_column": ("reference", "heading_column"),
    "tested_sentence": ("tested", "sentence"),
    "reference_sentence": ("reference", "sentence"),
    "time_column": ("both", "time_column"),
    "date_column": ("both", "date_column"),
    "start_time": ("both", "start_time"),
}


def group_runs(argv):
    """Split repeated ``--run NAME --tested F --reference F | --difference F`` groups, in order.

    Returns (groups, the other arguments). Options given before the first ``--run`` form a
    group of their own (an unnamed run), unless ``--run`` follows them: then they belong to no
    run and the call is refused.
    """
    runs, rest, cur = [], [], None
    i = 0
    while i < len(argv):
        a = argv[i]
        opt, eq, val = a.partition("=")
        if opt in RUN_OPTIONS:
            if not eq:
                if i + 1 >= len(argv):
                    raise HeadcheckError(f"headcheck analyze: {opt} needs a value")
                val = argv[i + 1]
                i += 1
            field = RUN_OPTIONS[opt]
            if cur is None or field == "name" or field in cur:  # --run, or a repeated file, starts a run
                cur = {}
                runs.append(cur)
            cur[field] = val
        else:
            rest.append(a)
        i += 1
    if runs and "name" not in runs[0] and any("name" in g for g in runs):
        loose = [f"--{k} {v}" for k, v in runs[0].items()]
        raise HeadcheckError(f"headcheck analyze: {' '.join(loose)} comes before the first --run and belongs "
                             "to no run: give --run NAME first, then its --tested/--reference (or --difference)")
    return runs, rest


def _file(path, opts) -> "object":
    from .campaign import FileSpec

    return FileSpec(Path(path), {k: v for k, v in opts.items() if v is not None})


#: Options of the command line for the table logs of a run (``--unit-in``, ``--time-column``,
#: ``--date-column``), which an NMEA log beside them does not take.
TABLE_ONLY = ("unit", "time_column", "date_column")


def _for_format(path, opts: dict) -> dict:
    """``opts`` for the log at ``path``: without :data:`TABLE_ONLY` when it is NMEA (its headings
    are degrees, its stamps its own), whatever the other log's format."""
    if not any(opts.get(k) is not None for k in TABLE_ONLY):
        return opts
    from .readers import detect_format

    try:
        nmea = detect_format(path) == "nmea"
    except HeadcheckError:
        return opts  # (the reader names what is wrong with the file)
    return {k: v for k, v in opts.items() if k not in TABLE_ONLY} if nmea else opts


def reader_options(args) -> dict:
    """{"tested": {...}, "reference": {...}} reader keywords from the one-line options."""
    out = {"tested": {}, "reference": {}}
    for dest, (which, key) in READER_OPTIONS.items():
        v = getattr(args, dest, None)
        if v is None:
            continue
        for w in (("tested", "reference") if which == "both" else (which,)):
            out[w][key] = v
    return out


def config_from_args(run_groups, *, reference, sigma_max, variant=2, offset="none", units="deg",
                     model="2", M=1.0, P=0.997, bias_max=None, correlation="auto",
                     unit_in=None, compensate_rate=True, readers=None, stream=False, standard=None):
    """A campaign from the CLI's repeated ``--run NAME --tested F --reference F`` groups.

    ``unit_in`` is the unit of the headings in CSV/Parquet files; a difference file without a
    unit of its own is read in ``unit_in`` if given, else in ``units`` (the user's stated unit;
    see :func:`headcheck.campaign.analyze_run`).
    """
    from .campaign import CampaignConfig, RunSpec
    from .models import get_model

    readers = readers or {"tested": {}, "reference": {}}
    runs = []
    for i, g in enumerate(run_groups):
        name = g.get("name", f"run {i + 1}")
        if "difference" in g:
            if "tested" in g or "reference" in g:
                raise HeadcheckError(f"run {name!r}: give either --difference or --tested and --reference")
            runs.append(RunSpec(name, difference=_file(g["difference"], {"unit": unit_in})))
        else:
            missing = [k for k in ("tested", "reference") if k not in g]
            if missing:
                raise HeadcheckError(f"run {name!r}: --{missing[0]} FILE is missing")
            files = {k: _file(g[k], _for_format(g[k], {"unit": unit_in, **readers[k]}))
                     for k in ("tested", "reference")}
            runs.append(RunSpec(name, **files))
    if len({r.name for r in runs}) != len(runs):
        raise HeadcheckError("run names must be distinct (--run NAME)")
    try:
        model = get_model(model).name
    except ValueError as e:
        raise HeadcheckError(str(e)) from None
    return CampaignConfig(runs=tuple(runs), reference=reference, sigma_max=sigma_max, units=units,
                          variant=variant, model=model, M=M, P=P, bias_max=bias_max,
                          correlation=correlation, stream=bool(stream), standard=_standard(standard),
                          align={"offset": options.check("offset", offset, label="--offset"),
                                 "compensate_rate": bool(compensate_rate)})


def _standard(name):
    """``--standard NAME`` checked by the standards' own catalogue."""
    if name is None:
        return None
    from .campaign import check_standard

    try:
        return check_standard(name, None, "--standard")[0]
    except ValueError as e:
        raise HeadcheckError(str(e)) from None


def override(cfg, *, variant=None, offset=None, units=None, correlation=None, compensate_rate=None,
             stream=None, standard=None):
    """The command line's options win over the campaign file's."""
    kw = {}
    if standard is not None:
        kw["standard"] = _standard(standard)
    if variant is not None:
        kw["variant"] = variant
    if correlation is not None:
        kw["correlation"] = correlation
    if stream:
        kw["stream"] = True
    if offset is not None:
        kw["align"] = {**cfg.align, "offset": options.check("offset", offset, label="--offset")}
    if compensate_rate is not None:
        kw["align"] = {**kw.get("align", cfg.align), "compensate_rate": bool(compensate_rate)}
    if units is not None and units != cfg.units:
        raise HeadcheckError(f"--units {units} differs from the campaign file's units {cfg.units}: "
                             "change the file, so that its sigma values and the results agree")
    return replace(cfg, **kw) if kw else cfg
