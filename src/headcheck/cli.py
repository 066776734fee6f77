"""Command-line interface. Thin: parse, check every value, call the library, print.

Every command takes ``--json`` and then prints exactly one JSON object to stdout.
Usage errors and bad input: one line on stderr, exit code 2, no traceback; an interrupt
(Ctrl-C): ``interrupted``, exit code 130. Values are checked with :mod:`headcheck.options`
(the campaign file's rules) before any work starts.
"""

from __future__ import annotations

import argparse
import json
import os
import sys

from .errors import HeadcheckError

__all__ = ["main", "build_parser", "Progress"]

from .options import RULES as _RULES  # the one home of every setting's allowed values (stdlib only)
from .options import UNIT_NAMES as _UNITS

_MODELS = tuple(m for m in _RULES["model"].choices if m != "empirical")  # the paper's models
_MODEL_HELP = ("error model of the paper: 2 = normal, 2a = uniform tested, 2b = uniform "
               "reference, 2c = both uniform")
_OFFSET_HELP = ("clock offset of the tested log: auto (estimate it from the heading rates), none, or "
                "seconds; convention: tested clock minus reference clock, in s")


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit 2, no usage dump
        raise HeadcheckError(f"{self.prog}: {message}")

    def _print_message(self, message, file=None):  # argparse hides write errors: a full stdout must show
        if message:
            (file or sys.stderr).write(message)


class _Help(argparse.RawDescriptionHelpFormatter):
    """Keeps the examples' layout and appends each option's default (when it has one)."""

    def _get_help_string(self, action):
        h = action.help or ""
        d = action.default
        if (action.option_strings and d not in (None, False, argparse.SUPPRESS) and "default" not in h
                and not isinstance(action, argparse._VersionAction)):
            h += f" (default: {d})"
        return h


def _desc(text: str) -> str:
    import textwrap

    return textwrap.fill(text, 78)


def _examples(*lines) -> str:
    return "examples:\n" + "\n".join(f"  {ln}" for ln in lines)


# ---------------------------------------------------------------- output
def _json_default(o):
    if hasattr(o, "to_dict"):
        return o.to_dict()
    if hasattr(o, "tolist"):
        return o.tolist()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def _clean_json(obj):
    from .jsonout import clean

    return clean(obj)


def _print_json(obj):
    print(json.dumps(_clean_json(obj), default=_json_default, allow_nan=False))


def _width() -> int:
    import shutil

    return max(60, shutil.get_terminal_size((100, 24)).columns)


class Progress:
    """A progress indicator on stderr: a one-line bar on a terminal, or (``lines=True``) one
    line per stage on any stderr; silent with --quiet."""

    def __init__(self, enabled: bool, lines: bool = False):
        self.lines = bool(enabled and lines)
        self.enabled = enabled and (self.lines or sys.stderr.isatty())
        self._last = ""
        self._stage = None

    def __call__(self, stage: str, fraction: float | None = None):
        if not self.enabled:
            return
        if self.lines:
            if stage != self._stage:
                sys.stderr.write(f"progress: {stage}\n")
                sys.stderr.flush()
                self._stage = stage
            return
        bar = ""
        if fraction is not None:
            w = 24
            k = int(round(max(0.0, min(1.0, fraction)) * w))
            bar = "[" + "#" * k + "." * (w - k) + f"] {100 * fraction:3.0f}% "
        line = f"\r{bar}{stage}"[:100]
        sys.stderr.write(line + " " * max(0, len(self._last) - len(line)))
        sys.stderr.flush()
        self._last = line

    def note(self, text: str):
        """A message that stays (e.g. the one-time kernel compile notice)."""
        if self.enabled:
            self.done()
            sys.stderr.write(text + "\n")
            sys.stderr.flush()

    def done(self):
        if self.enabled and not self.lines and self._last:
            sys.stderr.write("\r" + " " * len(self._last) + "\r")
            sys.stderr.flush()
            self._last = ""


def _compile_notice(progress: Progress):
    """On a terminal, say once when the numba kernels will compile (ALIGN's hook in kernels)."""
    if not (progress.enabled and sys.stderr.isatty()):
        return
    from . import kernels

    kernels.set_notifier(progress.note)  # the kernels word the notice (first run only, ~11 s)


# ---------------------------------------------------------------- checking values
def _check_values(args, units=None, skip=()):
    """Every option with a rule in :mod:`headcheck.options`, checked before any work (exit 2)."""
    from . import options

    for dest, v in sorted(vars(args).items()):
        if v is None or dest in skip or dest not in options.RULES or isinstance(v, bool) and \
                options.RULES[dest].kind != "bool":
            continue
        label = "--" + dest.replace("_", "-")
        try:
            if isinstance(v, list):
                setattr(args, dest, [options.check(dest, x, label=label, units=units) for x in v])
            else:
                setattr(args, dest, options.check(dest, v, label=label, units=units))
        except options.OptionError as e:
            raise HeadcheckError(f"headcheck {args.command}: {e}") from None


# ---------------------------------------------------------------- reference options
def _add_reference_args(p, required=True, unit="the units of the sigma options"):
    p.add_argument("--sigma-ref", type=float, required=required, metavar="SD",
                   help=f"reference channel's sd sigma_ref, in {unit}")
    p.add_argument("--sigma-ref-max", type=float, metavar="SD",
                   help=f"the reference's norm sigma_ref,max, in {unit} (default: --sigma-ref)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--eps-ref", type=float, metavar="E",
                   help="how well sigma_ref is known: relative sd of sigma_ref (e.g. 0.05 = 5 %%)")
    g.add_argument("--var-sigma-ref2", type=float, metavar="V",
                   help=f"or: D(sigma_ref^2), the variance of the estimate of sigma_ref^2, in ({unit})^2")
    g.add_argument("--n-cal", type=float, metavar="N",
                   help="or: the size of the Gaussian calibration sample behind sigma_ref")


def _reference(args):
    from .reference import Reference

    given = [v for v in (args.eps_ref, args.var_sigma_ref2, args.n_cal) if v is not None]
    if not given:
        raise HeadcheckError("give how well sigma_ref is known: --eps-ref, --var-sigma-ref2 or --n-cal")
    try:
        return Reference.from_any(args.sigma_ref, eps_ref=args.eps_ref, var_sigma_ref2=args.var_sigma_ref2,
                                  n_cal=args.n_cal, sigma_ref_max=args.sigma_ref_max)
    except ValueError as e:
        raise HeadcheckError(str(e)) from None


def _model_name(args):
    from .campaign import model_name

    return model_name(args.tested_model, args.reference_model, getattr(args, "model", None))


def _add_criteria_args(q):
    q.add_argument("--M", type=float, default=1.0,
                   help="M = inf(sigma_ref / sigma_ref,max) in [0, 1]: the dead zone of the variance "
                        "criterion (5'); 0 = no dead zone, (5') alone")
    q.add_argument("--P", type=float, default=0.997, help="confidence probability of the bounds, in (0, 1)")
    q.add_argument("--variant", type=int, choices=_RULES["variant"].choices,
                   help="table 1 of the paper: 1 = no bias, 2 = the same bias in every run, 3 = the bias "
                        "changes from run to run (default 2)")


# ---------------------------------------------------------------- commands
def cmd_estimate(args):
    from . import method
    from .display import fmt_number as _fmt
    from .display import fmt_uncertain

    _check_values(args)
    ref = _reference(args)
    model = _model_name(args)
    if model == "empirical" and args.mu4 is None:
        raise HeadcheckError("--model empirical needs --mu4 (the fourth central moment of x)")
    try:
        e = method.estimate(args.n, args.var, ref, args.sigma_max, mean=args.mean, mu4=args.mu4,
                            model=model, M=args.M, P=args.P, variant=args.variant or 2)
    except ValueError as err:
        raise HeadcheckError(str(err)) from None
    if args.json:
        _print_json(e.to_dict())
        return 0
    if e.defined:
        print(f"sigma~ = {fmt_uncertain(e.sigma, e.sigma_sd)}  (eps = {_fmt(e.eps, 2)}, model {e.model})")
    else:
        print(f"sigma~ undefined (D~_x <= sigma_ref^2): sigma <= {_fmt(e.sigma_upper)}  (model {e.model})")
    print(f"bounds (P = {e.P:g}): [{_fmt(e.bounds[0])}, {_fmt(e.bounds[1])}]")
    print(f"variance criterion (5')/(5''): {e.variance_decision.decision}  ({e.variance_decision.reason})")
    print(f"direct criterion (5'''):       {e.direct_decision.decision}  ({e.direct_decision.reason})")
    d = e.to_dict()
    iv = d.get("sigma_interval")
    if iv:
        print(f"sigma's {e.P:g} interval (scaled chi-square, the verdict's): [{_fmt(iv[0])}, {_fmt(iv[1])}]"
              + (f"; P(sigma <= sigma_max | data) = {_fmt(d['p_conformance'], 3)}"
                 if d.get("p_conformance") is not None else ""))
    pd = d.get("premises_decision") or {}
    if pd.get("decision") not in (None, "ok"):
        print(f"premises: {pd['decision']}  ({pd.get('reason')})")
    print(f"verdict: {d.get('verdict_text', e.verdict)}")
    return 0


#: Labels and units of the numbers ``plan``, ``plan-hat`` and ``risk`` print.
_LABELS = {
    "k": ("k = sigma / sigma_ref", ""), "eps_ref": ("eps_ref (relative sd of sigma_ref)", ""),
    "n": ("n, samples", ""), "model": ("error model", ""), "eps": ("eps (12'), relative sd of sigma~", ""),
    "n_max": ("n_max (14), samples beyond which eps stops falling", ""),
    "sigma_sd_lower_bound_rel": ("floor of sd(sigma~) / sigma (13)", ""),
    "eps_k_inf": ("eps as k -> infinity", ""), "eps_n_part": ("eps, sampling part", ""),
    "eps_ref_part": ("eps, calibration part", ""), "n_eff": ("effective n, samples", ""),
    "sigmas": ("channel sd", "unit of --sigmas"), "sigma_sd": ("sd of each channel's sigma~", "unit of --sigmas"),
    "mu": ("mu = sigma_max / sigma", ""), "M": ("M (dead zone of (5'))", ""),
    "sigma": ("tested channel's sd", "unit of --sigmas"), "sigma_ref": ("reference's sd", "unit of --sigmas"),
    "sigma_3": ("third channel's sd", "unit of --sigmas"),
    "sd_two_channel": ("sd of sigma~, two channels (12)", "unit of --sigmas"),
    "sd_two_channel_better_ref": ("sd of sigma~, two channels, better-calibrated reference", "unit of --sigmas"),
    "sd_hat": ("sd of sigma~, three-cornered hat", "unit of --sigmas"),
    "sd_hat_with_prior": ("sd of sigma~, hat with the reference's prior", "unit of --sigmas"),
    "eps_ref_better": ("eps_ref of the better calibration", ""),
    "eps_ref_equivalent": ("eps_ref a reference would need to match the third channel", ""),
    "better": ("the better choice", ""), "n_exact": ("n before rounding up", ""), "target": ("target eps", ""),
    "floor": ("lowest eps reachable by n (13)", ""), "limit": ("lowest eps reachable by k", ""),
    "possible": ("reachable", ""), "reason": ("why", ""), "n_alpha": ("n for alpha", ""),
    "n_beta": ("n for beta", ""), "k_beta": ("k of the bad unit", ""), "mu_beta": ("mu of the bad unit", ""),
    "feasible": ("feasible", ""), "method": ("method", ""),
}
#: How the nested parts of those outputs are named.
_PARTS = {"for_target_eps.n": "for the target eps, n at this k", "for_target_eps.k": "for the target eps, k at this n",
          "third_channel": "third channel", "n needed": "n needed"}


def _flat(d, prefix=""):
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            yield from _flat(v, key + ".")
        else:
            yield key, v


def _cell(v):
    from .display import fmt_number

    if isinstance(v, (list, tuple)):
        return ", ".join(_cell(x) for x in v)
    if isinstance(v, bool) or v is None or isinstance(v, str):
        return "—" if v is None else str(v)
    return fmt_number(v, 4)


def _kv_table(d: dict) -> str:
    from .display import text_table

    rows = []
    for key, v in _flat(_clean_json(d)):
        leaf = key.rsplit(".", 1)[-1]
        label, unit = _LABELS.get(leaf, (leaf.replace("_", " "), ""))
        part = key.rsplit(".", 1)[0] if "." in key else ""
        where = _PARTS.get(part, part.replace("_", " ")) + ": " if part else ""
        rows.append([where + label, _cell(v), unit])
    return text_table(rows, ["quantity", "value", "unit"], width=_width())


def _emit(d, as_json):
    if as_json:
        _print_json(d)
    else:
        print(_kv_table(d))
    return 0


def cmd_plan(args):
    from . import plan

    _check_values(args)
    try:
        res = plan.plan_summary(args.k, args.eps_ref, args.n, model=args.model)
        d = res.to_dict()
        if args.target_eps is not None:
            d["for_target_eps"] = {
                "n": plan.n_for_eps(args.target_eps, args.k, args.eps_ref, args.model).to_dict(),
                "k": plan.k_for_eps(args.target_eps, args.n, args.eps_ref, args.model).to_dict()}
    except ValueError as err:
        raise HeadcheckError(str(err)) from None
    if args.out:
        from . import report

        path = _words_output_exists(lambda: report.write_plan(
            args.out, k=args.k, eps_ref=args.eps_ref, n=args.n, mu=args.mu, M=args.M, model=args.model,
            force=args.force))
        if not args.json:
            print(f"planning page written to {path}")
    return _emit(d, args.json)


def cmd_plan_hat(args):
    from . import hat

    _check_values(args)
    try:
        sd = hat.plan_hat(args.sigmas, args.n, n_eff=args.n_eff)
        d = {"sigmas": args.sigmas, "n": args.n, "n_eff": args.n_eff,
             "sigma_sd": [float(v) for v in sd]}
        if args.third is not None:
            if args.sigma_ref is None or args.eps_ref is None:
                raise HeadcheckError("--third needs --sigma-ref and --eps-ref (the tested sigma is the first of --sigmas)")
            d["third_channel"] = hat.compare_third_channel(args.sigmas[0], args.sigma_ref, args.eps_ref, args.third,
                                                           args.n, n_eff=args.n_eff,
                                                           eps_ref_better=args.eps_ref_better).to_dict()
    except ValueError as err:
        raise HeadcheckError(str(err)) from None
    return _emit(d, args.json)


def cmd_risk(args):
    from . import risk

    _check_values(args)
    rng = None
    if args.model not in ("2", "normal") or args.monte_carlo:
        import numpy as np

        rng = np.random.default_rng(args.seed)
    try:
        res = risk.risks(args.n, args.k, args.mu, M=args.M, model=args.model, rng=rng)
        d = res.to_dict()
        if args.target_alpha is not None or args.target_beta is not None:
            d["n_needed"] = risk.n_for_risks(args.target_alpha, args.target_beta, args.k, args.mu,
                                             mu_beta=args.mu_beta, M=args.M, model=args.model).to_dict()
    except ValueError as err:
        raise HeadcheckError(str(err)) from None
    if args.json:
        _print_json(d)
        return 0
    return _print_risks(_clean_json(d))


def _print_risks(d):
    from .display import fmt_number, fmt_uncertain, text_table

    rows = []
    for name, what in (("alpha", "supplier's risk alpha (7)"), ("beta", "consumer's risk beta (9)")):
        v = d.get(name)
        if v is None:
            rows.append([what, "—", "—", "—", f"only for mu {'>=' if name == 'alpha' else '<='} 1"])
            continue
        mc = fmt_uncertain(v["mc"], v.get("mc_se")) if v.get("mc") is not None else "—"
        rows.append([what, fmt_number(v.get("paper"), 3), fmt_number(v.get("exact"), 3), mc, ""])
    print(text_table(rows, ["risk", "paper", "exact (chi-square)", "Monte Carlo", "note"], width=_width()))
    if "n_needed" in d:
        print()
        print(_kv_table({"n needed": d["n_needed"]}))
    return 0


def cmd_simulate(args):
    from . import simulate

    _check_values(args)
    if args.what != "table2":
        raise HeadcheckError(f"unknown simulation {args.what!r}; available: table2")
    res = simulate.table2(seed=args.seed, repetitions=args.repetitions, fast=args.fast)
    if args.json:
        _print_json(res.to_dict())
    else:
        print(res.to_text())
    return 0


# ---------------------------------------------------------------- outputs
def _words_output_exists(write):
    """Run ``write()``; report's typed refusal of an existing output becomes the CLI's wording."""
    from .report import OutputExists

    try:
        return write()
    except OutputExists as e:
        raise HeadcheckError(f"{e.path} already exists; use --force to overwrite it") from None


def _report_files(pdf: bool):
    from . import report

    return report.REPORT_FILES + (("report.pdf",) if pdf else ())


def _check_out(out, force, *, pdf: bool = False, min_free_bytes=None) -> None:
    """Before any analysis: --out can take the report (report.check_writable: not a file, no
    file as parent, writable, free space) and holds no report unless --force; with ``pdf``
    the PDF renderer is there too."""
    from . import report

    if pdf:
        _check_pdf()
    kw = {} if min_free_bytes is None else {"min_free_bytes": min_free_bytes}
    _words_output_exists(lambda: report.check_writable(out, force=force, files=_report_files(pdf), **kw))


def _check_pdf() -> None:
    """--pdf: a renderer must be installed (report.pdf_renderer) before any work is done."""
    from . import report

    if report.pdf_renderer() is None:
        raise HeadcheckError("--pdf: no PDF renderer found (install chromium, or set HEADCHECK_CHROMIUM "
                             "to its path); nothing written")


def _words_pdf(write):
    """Run ``write()``; report's PdfUnavailable becomes one line naming --pdf."""
    from .report import PdfUnavailable

    try:
        return write()
    except PdfUnavailable as e:
        raise HeadcheckError(f"--pdf: {e}; nothing written") from None


def _out_lock(out):
    """The output folder's lock (report.output_lock): a second writer exits 2 at once."""
    from . import report

    return report.output_lock(out)


def _write_outputs(result, out, force, pdf: bool = False):
    from . import report

    return _words_pdf(lambda: _words_output_exists(
        lambda: report.write_report(result, out, force=force, pdf=pdf)))


# ---------------------------------------------------------------- analyze
def _summary_table(result) -> str:
    from .display import fmt_number, fmt_uncertain, text_table

    u = result.config.units
    named = any(r.channel != "tested" for r in result.runs)  # campaign.DEFAULT_CHANNEL
    rows = []
    for r in result.runs:
        e = r.estimate
        sigma = fmt_uncertain(e.sigma, e.sigma_sd) if e.defined else f"<= {fmt_number(e.sigma_upper, 3)}"
        row = [r.name] + ([r.channel] if named else [])
        rows.append(row + [r.moments.n, fmt_uncertain(r.moments.mean, e.mean_sd), sigma, fmt_number(e.eps, 2),
                           e.variance_decision.decision, e.verdict_text])
    head = ["run"] + (["channel"] if named else [])
    return text_table(rows, head + ["n", f"mean [{u}]", f"sigma~ [{u}]", "eps", "(5')/(5'')", "verdict"],
                      width=_width())


def _source_line(role, s: dict) -> str:
    what = s.get("source") or s.get("column") or "?"
    parts = [f"{role}: {s.get('path')}", f"{s.get('format', 'difference')}/{what}"]
    if s.get("address"):
        parts.append(f"talker {s['address']}")
    if s.get("time_basis"):
        parts.append(f"stamps {s['time_basis']}")
    if s.get("unit") not in (None, "deg"):
        parts.append(f"unit {s['unit']}")
    parts.append(f"lines {s.get('lines')}, used {s.get('used', s.get('n'))}")
    for k in ("rejected", "skipped"):
        if s.get(k):
            parts.append(f"{k} " + ", ".join(f"{r} {c}" for r, c in s[k].items()))
    from .readers import TRANSFORMS

    for k in TRANSFORMS:
        if s.get(k):
            parts.append(f"{k} {s[k]}")
    return "  " + "; ".join(str(p) for p in parts)


def _print_summary(result):
    from .display import fmt_number, fmt_uncertain

    for w in result.verdict_warnings:  # what changes the meaning of the verdict comes first
        print(f"!! {w}")
    print(_summary_table(result))
    for r in result.runs:
        if r.sources:
            print(f"{r.name}:")
            for role, s in r.sources.items():
                print(_source_line(role, s))
            lost = "; ".join(f"{role} " + ", ".join(f"{k} {v}" for k, v in d.items())
                             for role, d in (r.rejected or {}).items() if d and role in r.sources)
            if lost and r.alignment is not None:
                print(f"  paired: {r.alignment.n} pairs; not paired: {lost}")
        res = r.estimate.reservations
        if res:
            print(f"  reservations: {'; '.join(res)}")
        for w in r.warnings:
            print(f"  ! {w}")
        if r.standards is not None and r.standards.standard is not None:
            print(_standard_line(r.standards))
    u = result.config.units
    b = result.bounds
    print(f"campaign ({u}): bounds [{fmt_number(b[0])}, {fmt_number(b[1])}], verdict {result.verdict_text}")
    if len(result.channels) > 1:
        for c in result.channels:
            s = c.sigma
            val = (f"sigma {fmt_uncertain(s.sigma, s.sigma_sd)} ({s.source})" if s.sigma is not None
                   else f"sigma <= {fmt_number(s.sigma_upper)} ({s.source})")
            print(f"  channel {c.name}: bounds [{fmt_number(c.bounds[0])}, {fmt_number(c.bounds[1])}], {val}, "
                  f"verdict {c.verdict}")
    for a in result.advice:
        print(f"  next: {a}")
    shown = set(result.verdict_warnings)
    for w in result.warnings:
        if w not in shown:
            print(f"  ! {w}")


def _standard_line(std) -> str:
    """One line of a run's standards' metrics: the standard's verdict and each metric's (deg)."""
    from .display import fmt_number

    lat = std.latitude
    where = f" at {lat.mean_deg:.2f} deg latitude (sec {lat.sec:.3g})" if lat.mean_deg == lat.mean_deg else ""
    parts = [f"{m.metric} {fmt_number(m.value)} / {fmt_number(m.limit)} {m.verdict}" for m in std.standard.metrics
             if m.verdict != "not evaluated"]
    return (f"  standard {std.standard.name}{where}: {std.standard.verdict} (deg, value / limit: "
            f"{'; '.join(parts) or 'nothing evaluated'}; these do not change the paper's verdict)")


def _analyze_config(args, run_groups):
    from . import _cliargs, campaign

    if args.campaign:
        if run_groups:
            raise HeadcheckError("give either a campaign file or --run/--tested/--reference groups, not both")
        _check_values(args)
        cfg = campaign.load_campaign(args.campaign)
        return _cliargs.override(cfg, variant=args.variant, offset=args.offset, units=args.units,
                                 correlation=args.correlation, stream=args.stream, standard=args.standard,
                                 compensate_rate=False if args.no_rate_compensation else None)
    if not run_groups:
        raise HeadcheckError("headcheck analyze: give a campaign file or --tested F --reference F "
                             "(or --difference F) groups")
    if args.sigma_ref is None or args.sigma_max is None:
        raise HeadcheckError("headcheck analyze: --sigma-ref and --sigma-max are required without a campaign file")
    units = args.units or "deg"
    _check_values(args, units=units)
    return _cliargs.config_from_args(
        run_groups, reference=_reference(args), sigma_max=args.sigma_max,
        variant=args.variant or 2, offset=args.offset or "none", units=units,
        model=args.model or "2", M=args.M, P=args.P, bias_max=args.bias_max,
        correlation=args.correlation or "auto", unit_in=args.unit_in, stream=args.stream,
        compensate_rate=not args.no_rate_compensation, readers=_cliargs.reader_options(args),
        standard=args.standard)


def cmd_analyze(args, run_groups):
    cfg = _analyze_config(args, run_groups)
    if args.pdf and not args.out:
        raise HeadcheckError("--pdf needs --out DIR (the folder of report.html and report.pdf)")
    if args.out:
        _check_out(args.out, args.force, pdf=args.pdf)
        with _out_lock(args.out):
            _check_out(args.out, args.force, pdf=args.pdf)  # again, now that no one else can write there
            result = _run_analysis(cfg, args)
            path = _write_outputs(result, args.out, args.force, pdf=args.pdf)
    else:
        result = _run_analysis(cfg, args)
        path = None
    if args.json:
        _print_json(result.to_dict())
    else:
        if path:
            print(f"report written to {path}")
        _print_summary(result)
    if args.json:  # the text output shows them first; with --json they go to stderr
        for w in result.verdict_warnings:
            print(f"headcheck: warning: {w}", file=sys.stderr)
    return 0


def _run_analysis(cfg, args):
    from . import campaign

    progress = Progress(not args.quiet, lines=getattr(args, "verbose", False))
    _compile_notice(progress)
    try:
        return campaign.analyze_campaign(cfg, progress=progress)
    except ValueError as e:  # a library's check of a value the user gave: one line, exit 2
        raise HeadcheckError(str(e)) from None
    finally:
        progress.done()


def cmd_demo(args):
    from pathlib import Path

    import numpy as np

    from . import campaign, demo

    _check_values(args)
    out = Path(args.out)
    force = args.force or demo.is_demo_folder(out)  # the demo replaces what it wrote itself
    # the demo's data and report need DEMO_BYTES free (report.check_writable)
    _check_out(out, force, pdf=args.pdf, min_free_bytes=demo.DEMO_BYTES)
    progress = Progress(not args.quiet)
    with _out_lock(out):
        try:
            toml_path = _words_output_exists(lambda: demo.write_demo_campaign(
                out / "data", rng=np.random.default_rng(args.seed), force=force))
            _compile_notice(progress)
            result = campaign.analyze_campaign(campaign.load_campaign(toml_path), progress=progress)
        finally:
            progress.done()
        path = _write_outputs(result, out, force, pdf=args.pdf)
    if args.json:
        _print_json(result.to_dict())
    else:
        _print_summary(result)
        print(f"campaign file: {toml_path}")
        print(f"report: {path}")
    return 0


# ---------------------------------------------------------------- parser
def _common(q):
    q.add_argument("--json", action="store_true", help="print one JSON object to stdout instead of text")


def _add_estimate(sub):
    q = sub.add_parser(
        "estimate", help="estimates, criteria and bounds from a run's summary (n, D~_x)", formatter_class=_Help,
        description=_desc("The paper's estimate (10), its sd (12), the criteria (5')-(5''') and the bounds (17) "
                    "from the summary of a difference series x = tested - reference. Every sd, variance "
                    "and norm is in one angle unit of your choice (the same for all options)."),
        epilog=_examples("headcheck estimate --n 1000000 --var 1.4444 --sigma-ref 0.6667 --eps-ref 0.001 "
                         "--sigma-max 1.2",
                         "headcheck estimate --n 3600 --var 0.09 --mean 0.05 --sigma-ref 0.2 --n-cal 5000 "
                         "--sigma-max 0.3 --variant 2 --json"))
    q.add_argument("--n", type=int, required=True, help="number of samples of x")
    q.add_argument("--var", type=float, required=True, help="sample variance D~_x of the difference (4), unit^2")
    q.add_argument("--mean", type=float, default=0.0, help="mean of the difference, unit (variants 2 and 3)")
    q.add_argument("--mu4", type=float, help="fourth central moment of x, unit^4 (model empirical only)")
    _add_reference_args(q, unit="the unit")
    q.add_argument("--sigma-max", type=float, required=True, help="norm on the tested channel's sd, unit")
    _add_criteria_args(q)
    q.add_argument("--model", choices=_RULES["model"].choices,
                   help=_MODEL_HELP + "; empirical = fourth moment from --mu4 (overrides --tested-model "
                                      "and --reference-model)")
    q.add_argument("--tested-model", choices=_RULES["reference_model"].choices, default="normal",
                   help="law of the tested errors (empirical: use --model empirical)")
    q.add_argument("--reference-model", choices=_RULES["reference_model"].choices, default="normal",
                   help="law of the reference errors")
    _common(q)
    q.set_defaults(func=cmd_estimate)


def _add_plan(sub):
    q = sub.add_parser(
        "plan", help="plan a test: eps, n_max, the paper's figures", formatter_class=_Help,
        description=_desc("How well a test of n samples determines sigma (12'), where more samples stop helping "
                    "(14), and the n or k needed for a target eps."),
        epilog=_examples("headcheck plan --k 1.5 --eps-ref 0.01 --n 10000",
                         "headcheck plan --k 1 --eps-ref 0.01 --n 1e4 --target-eps 0.02 --out plan-dir"))
    q.add_argument("--k", type=float, required=True, help="k = sigma / sigma_ref (no unit), > 0")
    q.add_argument("--eps-ref", type=float, required=True, help="relative sd of sigma_ref (no unit), in [0, 1]")
    q.add_argument("--n", type=float, required=True, help="number of independent samples, >= 2")
    q.add_argument("--model", choices=_MODELS, default="2", help=_MODEL_HELP)
    q.add_argument("--mu", type=float, help="mu = sigma_max / sigma (no unit), marked on the risk figures")
    q.add_argument("--target-eps", type=float,
                   help="also: the n (at this k) and the k (at this n) that give this eps (no unit)")
    q.add_argument("--M", type=float, default=1.0, help="M in [0, 1] for the risk figures (dead zone of (5'))")
    q.add_argument("--out", metavar="DIR", help="write the planning figures and page into this folder")
    q.add_argument("--force", action="store_true", help="overwrite an existing planning page")
    _common(q)
    q.set_defaults(func=cmd_plan)


def _add_plan_hat(sub):
    q = sub.add_parser(
        "plan-hat", help="plan an N-channel test: the expected sd of each channel's sigma", formatter_class=_Help,
        description=_desc("The sd of each channel's sigma from an N-cornered hat of n samples, and whether a third "
                    "channel beats a better-calibrated reference. All sds in one angle unit of your choice."),
        epilog=_examples("headcheck plan-hat --sigmas 2 2 2 --n 20000",
                         "headcheck plan-hat --sigmas 1 1.5 1 --n 10000 --third 1 --sigma-ref 1.5 --eps-ref 0.3"))
    q.add_argument("--sigmas", type=float, nargs="+", required=True,
                   help="each channel's sd, unit (first: the tested one)")
    q.add_argument("--n", type=float, required=True, help="number of samples, >= 2")
    q.add_argument("--n-eff", type=float, help="effective number of samples of correlated data (default: n)")
    q.add_argument("--third", type=float, help="compare: a third channel of this sd (unit) against a "
                                               "better-calibrated reference")
    q.add_argument("--sigma-ref", type=float, help="with --third: the reference's sd, unit")
    q.add_argument("--eps-ref", type=float, help="with --third: the reference's relative sd of sigma_ref")
    q.add_argument("--eps-ref-better", type=float, default=0.0,
                   help="with --third: the better calibration's eps_ref")
    _common(q)
    q.set_defaults(func=cmd_plan_hat)


def _add_risk(sub):
    q = sub.add_parser(
        "risk", help="supplier's and consumer's risks of the variance criterion", formatter_class=_Help,
        description=_desc("alpha (7): the probability that a good unit (mu >= 1) is rejected; beta (9): that a bad "
                    "one (mu <= 1) is accepted; as in the paper, exactly (chi-square) and by Monte Carlo."),
        epilog=_examples("headcheck risk --n 100 --k 2 --mu 1.2",
                         "headcheck risk --n 100 --k 1.5 --mu 1.2 --target-alpha 0.05 --json"))
    q.add_argument("--n", type=int, required=True, help="number of samples, >= 2")
    q.add_argument("--k", type=float, required=True, help="k = sigma / sigma_ref (no unit)")
    q.add_argument("--mu", type=float, required=True, help="mu = sigma_max / sigma (no unit)")
    q.add_argument("--M", type=float, default=1.0, help="M in [0, 1]: the dead zone of (5')")
    q.add_argument("--model", choices=_MODELS, default="2", help=_MODEL_HELP)
    q.add_argument("--target-alpha", type=float, help="also: the n needed for alpha <= this (at k, mu)")
    q.add_argument("--target-beta", type=float, help="also: the n needed for beta <= this (at --mu-beta)")
    q.add_argument("--mu-beta", type=float, help="mu of the bad unit for --target-beta (default: --mu if <= 1)")
    q.add_argument("--monte-carlo", action="store_true",
                   help="also a Monte Carlo estimate (always done for the uniform models 2a, 2b, 2c)")
    q.add_argument("--seed", type=int, default=1, help="seed of the Monte Carlo estimate")
    _common(q)
    q.set_defaults(func=cmd_risk)


def _add_simulate(sub):
    q = sub.add_parser(
        "simulate", help="reproduce the paper's model example (table 2)", formatter_class=_Help,
        epilog=_examples("headcheck simulate table2 --fast", "headcheck simulate table2 --seed 7 --json"))
    q.add_argument("what", choices=("table2",), help="the simulation: table2 (the paper's table 2)")
    q.add_argument("--seed", type=int, default=2017, help="seed of the random numbers")
    q.add_argument("--repetitions", type=int, default=20, help="repetitions per row, >= 1")
    q.add_argument("--fast", action="store_true", help="sample D~_x from its exact law instead of full series")
    _common(q)
    q.set_defaults(func=cmd_simulate)


def _add_analyze(sub):
    q = sub.add_parser(
        "analyze", help="analyze heading logs: a campaign file, or --run groups", formatter_class=_Help,
        description=_desc("Read, align and analyze heading logs: a campaign file (TOML, see the README), or "
                    "one group of options per run on the command line. Exit 0 whenever the analysis ran, "
                    "whatever the verdict. The clock offset is tested clock minus reference clock, in s."),
        epilog=_examples(
            "headcheck analyze campaign.toml --out report-dir",
            "headcheck analyze --run A --tested ins_a.nmea --reference ref_a.csv --run B --tested ins_b.nmea "
            "--reference ref_b.csv --sigma-ref 0.5 --eps-ref 0.05 --sigma-max 1.0 --units arcmin --offset auto"))
    q.add_argument("campaign", nargs="?", help="campaign file (TOML)")
    g = q.add_argument_group("runs (repeat per run; options before the first --run belong to no run)")
    g.add_argument("--run", metavar="NAME", help="starts a run named NAME")
    g.add_argument("--tested", metavar="FILE", help="the run's tested heading log (NMEA, CSV/TSV, Parquet, JSON)")
    g.add_argument("--reference", metavar="FILE", help="the run's reference heading log")
    g.add_argument("--difference", metavar="FILE",
                   help="or: a ready difference series x = tested - reference (CSV/Parquet); without a "
                        "unit of its own it is read in --unit-in, else in --units")
    g = q.add_argument_group("reading the logs (all runs)")
    g.add_argument("--tested-column", metavar="NAME", help="heading column of the tested CSV/Parquet file")
    g.add_argument("--reference-column", metavar="NAME", help="heading column of the reference CSV/Parquet file")
    g.add_argument("--tested-sentence", metavar="S",
                   help="NMEA sentence of the tested log: HDT, THS, PASHR, PSXN23 or an address (HEHDT)")
    g.add_argument("--reference-sentence", metavar="S", help="NMEA sentence of the reference log")
    g.add_argument("--time-column", metavar="NAME", help="time column of both CSV files (default: found by name)")
    g.add_argument("--date-column", metavar="NAME", help="date column of both CSV files, when date and time "
                                                         "are separate")
    g.add_argument("--start-time", metavar="T", help="date of logs stamped with a time of day alone "
                   "(hh:mm:ss, dated on T's day, ISO 8601 or epoch s; default 1970-01-01)")
    g.add_argument("--unit-in", choices=_UNITS,
                   help="unit of the headings in CSV/Parquet files (default deg; NMEA is always deg)")
    g = q.add_argument_group("reference and norm (without a campaign file; in --units)")
    _add_reference_args(g, required=False, unit="--units")
    g.add_argument("--sigma-max", type=float, help="norm on the tested channel's sd, in --units")
    g.add_argument("--bias-max", type=float, help="optional norm on the bias |a|, in --units")
    g.add_argument("--standard", metavar="NAME",
                   help="also the standards' heading metrics (settle point, dynamic, follow-up and speed "
                        "errors, heading dependence; deg) against iso22090-1-class-a, iso22090-1-class-b or "
                        "imo-msc116-thd (default: none; a campaign file says standard = ...)")
    g.add_argument("--units", choices=_UNITS,
                   help="unit of the sigma options and of the results (default deg; a campaign file states its own)")
    g = q.add_argument_group("method")
    _add_criteria_args(g)
    g.add_argument("--model", choices=_RULES["model"].choices,
                   help=_MODEL_HELP + "; empirical = the fourth moment of the data (default 2)")
    g.add_argument("--correlation", choices=_RULES["correlation"].choices,
                   help="D(D~_x): auto = correlation-aware (default), iid = the paper's")
    g = q.add_argument_group("alignment")
    g.add_argument("--offset", help=_OFFSET_HELP + " (default none)")
    g.add_argument("--no-rate-compensation", action="store_true",
                   help="keep the raw nearest pairs (do not remove heading rate x stamp mismatch)")
    g.add_argument("--stream", action="store_true",
                   help="align chunk by chunk, for logs larger than memory (the diagnostics that need the "
                        "whole series are left out, and said so)")
    g = q.add_argument_group("output")
    g.add_argument("--out", metavar="DIR", help="write report.html and results.json into this folder")
    g.add_argument("--force", action="store_true", help="overwrite an existing report in --out")
    g.add_argument("--pdf", action="store_true",
                   help="also report.pdf (A4, printed by headless chromium) in --out (default: no PDF)")
    g.add_argument("--quiet", action="store_true", help="no progress display")
    g.add_argument("--verbose", action="store_true", help="progress as one line per stage on stderr, "
                                                          "also when stderr is not a terminal")
    _common(q)
    q.set_defaults(func=None, analyze=True)


def _add_demo(sub):
    q = sub.add_parser(
        "demo", help="write and analyze a bundled synthetic campaign, with its report", formatter_class=_Help,
        description=_desc("Writes a synthetic three-run campaign into DIR/data, analyzes it and writes "
                    "DIR/report.html and DIR/results.json. Running it again replaces what it wrote itself."),
        epilog=_examples("headcheck demo", "headcheck demo --out /tmp/demo --seed 3 --json"))
    q.add_argument("--out", default="headcheck-demo", metavar="DIR", help="output folder")
    q.add_argument("--seed", type=int, default=1, help="seed of the synthetic data")
    q.add_argument("--force", action="store_true", help="overwrite a report the demo did not write")
    q.add_argument("--pdf", action="store_true",
                   help="also DIR/report.pdf (A4, printed by headless chromium; default: no PDF)")
    q.add_argument("--quiet", action="store_true", help="no progress display")
    _common(q)
    q.set_defaults(func=cmd_demo)


def _add_watch(sub, real: bool):
    """WATCH's live mode: ``headcheck.watch.add_parser`` is called (one lazy import) only when
    the command is ``watch``; otherwise a light entry keeps it in the list of commands."""
    if real:
        from . import watch

        watch.add_parser(sub)
    else:
        sub.add_parser("watch", help="follow growing logs live and decide sequentially (headcheck watch --help)")


def build_parser(watch: bool = False):
    """The argument parser; ``watch=True`` registers WATCH's full ``watch`` command."""
    from . import __version__

    p = _Parser(prog="headcheck", formatter_class=_Help,
                description=_desc("Comparison tests of an INS heading channel against a reference channel "
                            "(Granovskii, Kudryavtsev, Untilov 2017)."),
                epilog=_examples("headcheck demo", "headcheck analyze campaign.toml --out report-dir",
                                 "headcheck COMMAND --help"))
    p.add_argument("--version", action="version", version=f"headcheck {__version__}")
    sub = p.add_subparsers(dest="command", parser_class=_Parser, metavar="COMMAND")
    for add in (_add_estimate, _add_plan, _add_plan_hat, _add_risk, _add_simulate, _add_analyze, _add_demo):
        add(sub)
    _add_watch(sub, real=watch)
    return p


def _parse(argv):
    from . import _cliargs

    run_groups = []
    if argv and argv[0] == "analyze":
        run_groups, rest = _cliargs.group_runs(argv[1:])
        argv = ["analyze"] + rest
    parser = build_parser(watch=bool(argv) and argv[0] == "watch")
    return parser, parser.parse_args(argv), run_groups


def _dispatch(argv):
    if not argv:
        build_parser().print_usage(sys.stderr)
        return 2
    parser, args, run_groups = _parse(argv)
    if args.command is None:
        parser.print_usage(sys.stderr)
        return 2
    from ._lazy import defer_numpy_tools, lean_special

    defer_numpy_tools()  # ~0.1 s off scipy.special's import (headcheck._lazy)
    lean_special()  # and its compiled functions without the package: ~0.1 s more
    if getattr(args, "analyze", False):
        return cmd_analyze(args, run_groups)
    if args.command == "watch":
        from . import watch

        return watch.run(args)
    return args.func(args)


def _stdout_failed(e: OSError) -> int:
    # the rest of the output cannot be written either: send it to /dev/null so that the
    # interpreter's final flush does not fail a second time
    try:
        fd = os.open(os.devnull, os.O_WRONLY)
        os.dup2(fd, sys.stdout.fileno())
    except (OSError, ValueError):
        pass
    print(f"headcheck: cannot write the output: {e.strerror or e}", file=sys.stderr)
    return 2


def main(argv=None):
    from ._threads import one_blas_thread

    one_blas_thread()  # before numpy loads: headcheck's threads, not BLAS's (headcheck._threads)
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        try:
            code = _dispatch(argv)
        except SystemExit as e:  # --help, --version: argparse printed and exits
            code = e.code if isinstance(e.code, int) else (0 if e.code is None else 2)
        sys.stdout.flush()
        return code
    except HeadcheckError as e:
        print(f"headcheck: {e}" if not str(e).startswith("headcheck") else str(e), file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        try:
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        except (OSError, ValueError):
            pass
        return 0
    except OSError as e:
        if e.filename is None and getattr(e, "errno", None) is not None:
            return _stdout_failed(e)
        print(f"headcheck: cannot write {e.filename}: {e.strerror or e}", file=sys.stderr)
        return 2


def console() -> None:
    """The ``headcheck`` command: :func:`main`, then the output streams flushed and the process
    ended at once (``os._exit``, as mypy's ``hard_exit``): the interpreter's own teardown, freeing
    every object and module one by one, cost ~30 ms after a 12 h analysis, and nothing is left
    to it (files are written and closed, temporary folders removed, worker threads idle, before
    main returns)."""
    code = main()
    code = 0 if code is None else code if isinstance(code, int) else 1  # as sys.exit(code)
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):  # a closed or broken stream: nothing more can be said on it
            code = code or 2
    os._exit(code)


if __name__ == "__main__":
    console()
