"""Command-line interface. Thin: parse, call the library's pure functions, print.

Every command takes ``--json`` and then prints exactly one JSON object to stdout.
Usage errors and bad input: one line on stderr, exit code 2, no traceback.
"""

from __future__ import annotations

import argparse
import json
import math
import sys

from .errors import HeadcheckError


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit 2, no usage dump
        raise HeadcheckError(f"{self.prog}: {message}")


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


def _fmt(v, digits=4):
    if v is None:
        return "—"
    if isinstance(v, float):
        return "—" if not math.isfinite(v) else f"{v:.{digits}g}"
    return str(v)


class Progress:
    """A one-line progress indicator on stderr, only on a terminal and without --quiet."""

    def __init__(self, enabled: bool):
        self.enabled = enabled and sys.stderr.isatty()
        self._last = ""

    def __call__(self, stage: str, fraction: float | None = None):
        if not self.enabled:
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

    def done(self):
        if self.enabled and self._last:
            sys.stderr.write("\r" + " " * len(self._last) + "\r")
            sys.stderr.flush()
            self._last = ""


# ---------------------------------------------------------------- reference options
def _add_reference_args(p, required=True):
    p.add_argument("--sigma-ref", type=float, required=required, help="reference sd sigma_ref")
    p.add_argument("--sigma-ref-max", type=float, help="reference norm sigma_ref,max (default sigma_ref)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--eps-ref", type=float, help="relative accuracy of sigma_ref")
    g.add_argument("--var-sigma-ref2", type=float, help="D(sigma_ref^2), variance of the estimate of sigma_ref^2")
    g.add_argument("--n-cal", type=float, help="size of the Gaussian calibration sample of sigma_ref")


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
    from .models import get_model

    if getattr(args, "model", None):
        return get_model(args.model).name
    return get_model("laws", tested_law=args.tested_model, reference_law=args.reference_model).name


# ---------------------------------------------------------------- commands
def cmd_estimate(args):
    from . import method

    ref = _reference(args)
    model = _model_name(args)
    if model == "empirical" and args.mu4 is None:
        raise HeadcheckError("--model empirical needs --mu4 (the fourth central moment of x)")
    try:
        e = method.estimate(args.n, args.var, ref, args.sigma_max, mean=args.mean, mu4=args.mu4,
                            model=model, M=args.M, P=args.P, variant=args.variant)
    except ValueError as err:
        raise HeadcheckError(str(err)) from None
    if args.json:
        _print_json(e.to_dict())
        return 0
    print(f"sigma~ = {_fmt(e.sigma)} +- {_fmt(e.sigma_sd, 3)}  (eps = {_fmt(e.eps, 3)}, model {e.model})")
    if not e.defined:
        print(f"  undefined: sigma <= {_fmt(e.sigma_upper)}")
    print(f"bounds (P = {e.P:g}): [{_fmt(e.bounds[0])}, {_fmt(e.bounds[1])}]")
    print(f"variance criterion (5')/(5''): {e.variance_decision.decision}  ({e.variance_decision.reason})")
    print(f"direct criterion (5'''):       {e.direct_decision.decision}  ({e.direct_decision.reason})")
    print(f"verdict: {e.verdict}")
    return 0


def cmd_plan(args):
    from . import plan

    if args.out:
        from . import report

        path = report.write_plan(args.out, k=args.k, eps_ref=args.eps_ref, n=args.n, mu=args.mu,
                                 M=args.M, model=args.model, force=args.force)
        if not args.json:
            print(f"planning page written to {path}")
    try:
        res = plan.plan_summary(args.k, args.eps_ref, args.n, model=args.model)
    except ValueError as err:
        raise HeadcheckError(str(err)) from None
    d = res.to_dict()
    if args.target_eps is not None:
        try:
            d["for_target_eps"] = {"n": plan.n_for_eps(args.target_eps, args.k, args.eps_ref, args.model).to_dict(),
                                   "k": plan.k_for_eps(args.target_eps, args.n, args.eps_ref, args.model).to_dict()}
        except ValueError as err:
            raise HeadcheckError(str(err)) from None
    return _emit(d, args.json)


def _emit(d, as_json):
    if as_json:
        _print_json(d)
        return 0
    for k, v in d.items():
        print(f"{k:28s} {_fmt(v) if not isinstance(v, (dict, list)) else json.dumps(_clean_json(v))}")
    return 0


def cmd_plan_hat(args):
    from . import hat

    try:
        d = {"sigmas": args.sigmas, "n": args.n, "n_eff": args.n_eff,
             "sigma_sd": hat.plan_hat(args.sigmas, args.n, n_eff=args.n_eff)}
        if args.third is not None:
            if args.sigma_ref is None or args.eps_ref is None:
                raise HeadcheckError("--third needs --sigma-ref and --eps-ref (the tested sigma is the first of --sigmas)")
            d["third_channel"] = hat.compare_third_channel(args.sigmas[0], args.sigma_ref, args.eps_ref, args.third,
                                                           args.n, n_eff=args.n_eff,
                                                           eps_ref_better=args.eps_ref_better)
    except ValueError as err:
        raise HeadcheckError(str(err)) from None
    return _emit(d, args.json)


def cmd_risk(args):
    from . import risk

    rng = None
    if args.model not in ("2", "normal") or args.monte_carlo:
        import numpy as np

        rng = np.random.default_rng(args.seed)
    try:
        res = risk.risks(args.n, args.k, args.mu, M=args.M, model=args.model, rng=rng)
    except ValueError as err:
        raise HeadcheckError(str(err)) from None
    d = res.to_dict()
    if args.target_alpha is not None or args.target_beta is not None:
        try:
            d["n_needed"] = risk.n_for_risks(args.target_alpha, args.target_beta, args.k, args.mu,
                                             mu_beta=args.mu_beta, M=args.M, model=args.model).to_dict()
        except ValueError as err:
            raise HeadcheckError(str(err)) from None
    if args.json:
        _print_json(d)
        return 0
    if "n_needed" in d:
        print("n needed: " + json.dumps(_clean_json(d["n_needed"])))
    for name in ("alpha", "beta"):
        v = d.get(name)
        if v is None:
            print(f"{name}: — (only for mu {'>=' if name == 'alpha' else '<='} 1)")
        else:
            print(f"{name}: " + ", ".join(f"{k} = {_fmt(x)}" for k, x in v.items()))
    return 0


def cmd_simulate(args):
    from . import simulate

    if args.what != "table2":
        raise HeadcheckError(f"unknown simulation {args.what!r}; available: table2")
    res = simulate.table2(seed=args.seed, repetitions=args.repetitions, fast=args.fast)
    if args.json:
        _print_json(res.to_dict())
    else:
        print(res.to_text())
    return 0


def _write_outputs(result, out, force):
    from . import report

    return report.write_report(result, out, force=force)


def _print_summary(result):
    d = result.to_dict()
    u = d.get("units", "")
    print(f"{'run':20s} {'n':>9s} {'mean':>9s} {'sigma~':>9s} {'sd':>8s} {'eps':>7s} {'(5)':>10s} {'verdict':>10s}")
    for r in d["runs"]:
        print(f"{r['name'][:20]:20s} {r['n']:9d} {_fmt(r['mean']):>9s} {_fmt(r['sigma']):>9s} "
              f"{_fmt(r['sigma_sd'], 3):>8s} {_fmt(r['eps'], 3):>7s} "
              f"{r['variance_decision']['decision']:>10s} {r['verdict']:>10s}")
        for w in r.get("warnings", []):
            print(f"  ! {w}")
    c = d["campaign"]
    b = c.get("bounds") or [None, None]
    print(f"campaign ({u}): bounds [{_fmt(b[0])}, {_fmt(b[1])}], verdict {c['verdict']}")
    for w in c.get("warnings", []):
        print(f"  ! {w}")


def _group_runs(argv):
    """Split repeated `--run NAME --tested F --reference F | --difference F` groups, in order."""
    runs, rest, cur = [], [], None
    keys = {"--run": "name", "--tested": "tested", "--reference": "reference", "--difference": "difference"}
    i = 0
    while i < len(argv):
        a = argv[i]
        opt, eq, val = a.partition("=")
        if opt in keys:
            if not eq:
                if i + 1 >= len(argv):
                    raise HeadcheckError(f"headcheck analyze: {opt} needs a value")
                val = argv[i + 1]
                i += 1
            field = keys[opt]
            if cur is None or field == "name" or field in cur:  # --run, or a repeated file, starts a run
                cur = {}
                runs.append(cur)
            cur[field] = val
        else:
            rest.append(a)
        i += 1
    return runs, rest


def cmd_analyze(args, run_groups):
    from . import campaign

    progress = Progress(not args.quiet)
    try:
        if args.campaign:
            if run_groups:
                raise HeadcheckError("give either a campaign file or --run/--tested/--reference groups, not both")
            cfg = campaign.load_campaign(args.campaign)
            cfg = campaign.override(cfg, variant=args.variant, offset=args.offset, units=args.units,
                                    correlation=args.correlation,
                                    compensate_rate=False if args.no_rate_compensation else None)
        else:
            if not run_groups:
                raise HeadcheckError("headcheck analyze: give a campaign file or --tested F --reference F "
                                     "(or --difference F) groups")
            if args.sigma_ref is None or args.sigma_max is None:
                raise HeadcheckError("headcheck analyze: --sigma-ref and --sigma-max are required without a campaign file")
            cfg = campaign.config_from_args(
                run_groups, reference=_reference(args), sigma_max=args.sigma_max,
                variant=args.variant or 2, offset=args.offset or "none", units=args.units or "deg",
                model=args.model or "2", M=args.M, P=args.P, bias_max=args.bias_max,
                correlation=args.correlation or "auto", unit_in=args.unit_in,
                compensate_rate=not args.no_rate_compensation)
        result = campaign.analyze_campaign(cfg, progress=progress)
    finally:
        progress.done()
    if args.out:
        path = _write_outputs(result, args.out, args.force)
        if not args.json:
            print(f"report written to {path}")
    if args.json:
        _print_json(result.to_dict())
    else:
        _print_summary(result)
    return 0


def cmd_demo(args):
    from pathlib import Path

    import numpy as np

    from . import campaign, demo

    out = Path(args.out)
    progress = Progress(not args.quiet)
    try:
        from . import report

        report.check_writable(out, force=args.force)
        toml_path = demo.write_demo_campaign(out / "data", rng=np.random.default_rng(args.seed))
        result = campaign.analyze_campaign(campaign.load_campaign(toml_path), progress=progress)
    finally:
        progress.done()
    path = _write_outputs(result, out, args.force)
    if args.json:
        _print_json(result.to_dict())
    else:
        _print_summary(result)
        print(f"campaign file: {toml_path}")
        print(f"report: {path}")
    return 0


# ---------------------------------------------------------------- parser
def build_parser():
    p = _Parser(prog="headcheck", description="Comparison tests of an INS heading channel against a "
                "reference channel (Granovskii, Kudryavtsev, Untilov 2017).")
    from . import __version__

    p.add_argument("--version", action="version", version=f"headcheck {__version__}")
    sub = p.add_subparsers(dest="command", parser_class=_Parser, metavar="COMMAND")

    def common(q):
        q.add_argument("--json", action="store_true", help="print one JSON object to stdout")

    q = sub.add_parser("estimate", help="estimates, criteria and bounds from a run's summary")
    q.add_argument("--n", type=int, required=True, help="number of samples")
    q.add_argument("--var", type=float, required=True, help="sample variance D~_x of the difference (4)")
    q.add_argument("--mean", type=float, default=0.0, help="mean of the difference (variant 2/3)")
    q.add_argument("--mu4", type=float, help="fourth central moment of x (model empirical)")
    _add_reference_args(q)
    q.add_argument("--sigma-max", type=float, required=True, help="norm on the tested channel's sd")
    q.add_argument("--M", type=float, default=1.0, help="M = inf(sigma_ref/sigma_ref,max), dead zone of (5')")
    q.add_argument("--P", type=float, default=0.997, help="confidence probability (default 0.997)")
    q.add_argument("--variant", type=int, choices=(1, 2, 3), default=2)
    q.add_argument("--model", choices=("2", "normal", "2a", "2b", "2c", "empirical"),
                   help="error model (overrides --tested-model/--reference-model)")
    q.add_argument("--tested-model", choices=("normal", "uniform"), default="normal")
    q.add_argument("--reference-model", choices=("normal", "uniform"), default="normal")
    common(q)
    q.set_defaults(func=cmd_estimate)

    q = sub.add_parser("plan", help="plan a test: eps, n_max, the paper's figures")
    q.add_argument("--k", type=float, required=True, help="k = sigma / sigma_ref")
    q.add_argument("--eps-ref", type=float, required=True, help="relative accuracy of sigma_ref")
    q.add_argument("--n", type=float, required=True, help="number of (independent) samples")
    q.add_argument("--model", choices=("2", "normal", "2a", "2b", "2c"), default="2")
    q.add_argument("--mu", type=float, help="mu = sigma_max / sigma, to mark on the risk figures")
    q.add_argument("--target-eps", type=float, help="also: the n (at this k) and the k (at this n) that give this eps")
    q.add_argument("--M", type=float, default=1.0)
    q.add_argument("--out", help="write the planning figures and page into this folder")
    q.add_argument("--force", action="store_true", help="overwrite existing outputs")
    common(q)
    q.set_defaults(func=cmd_plan)

    q = sub.add_parser("plan-hat", help="plan an N-channel test: the expected sd of each channel's sigma")
    q.add_argument("--sigmas", type=float, nargs="+", required=True, help="each channel's sd (first: the tested one)")
    q.add_argument("--n", type=float, required=True, help="number of samples")
    q.add_argument("--n-eff", type=float, help="effective number of samples (correlated data)")
    q.add_argument("--third", type=float, help="compare: a third channel of this sd vs a better-calibrated reference")
    q.add_argument("--sigma-ref", type=float, help="with --third: the reference's sd")
    q.add_argument("--eps-ref", type=float, help="with --third: the reference's eps_ref")
    q.add_argument("--eps-ref-better", type=float, default=0.0, help="with --third: the better calibration's eps_ref")
    common(q)
    q.set_defaults(func=cmd_plan_hat)

    q = sub.add_parser("risk", help="supplier's and consumer's risks of the variance criterion")
    q.add_argument("--n", type=int, required=True)
    q.add_argument("--k", type=float, required=True, help="k = sigma / sigma_ref")
    q.add_argument("--mu", type=float, required=True, help="mu = sigma_max / sigma")
    q.add_argument("--M", type=float, default=1.0)
    q.add_argument("--model", choices=("2", "normal", "2a", "2b", "2c"), default="2")
    q.add_argument("--target-alpha", type=float, help="also: the n needed for alpha <= this (at k, mu)")
    q.add_argument("--target-beta", type=float, help="also: the n needed for beta <= this (at --mu-beta)")
    q.add_argument("--mu-beta", type=float, help="mu of the bad unit for --target-beta (default: --mu if <= 1)")
    q.add_argument("--monte-carlo", action="store_true",
                   help="also a Monte Carlo estimate (always done for the uniform models 2a, 2b, 2c)")
    q.add_argument("--seed", type=int, default=1, help="seed of the Monte Carlo estimate")
    common(q)
    q.set_defaults(func=cmd_risk)

    q = sub.add_parser("simulate", help="reproduce the paper's model example")
    q.add_argument("what", choices=("table2",))
    q.add_argument("--seed", type=int, default=2017)
    q.add_argument("--repetitions", type=int, default=20)
    q.add_argument("--fast", action="store_true", help="sample D~_x from its exact law")
    common(q)
    q.set_defaults(func=cmd_simulate)

    q = sub.add_parser("analyze", help="analyze heading logs: a campaign file, or --run groups")
    q.add_argument("campaign", nargs="?", help="campaign file (TOML)")
    q.add_argument("--sigma-ref", type=float, help="reference sd (in --units)")
    q.add_argument("--sigma-ref-max", type=float)
    g = q.add_mutually_exclusive_group()
    g.add_argument("--eps-ref", type=float)
    g.add_argument("--var-sigma-ref2", type=float)
    g.add_argument("--n-cal", type=float)
    q.add_argument("--sigma-max", type=float, help="norm on the tested channel's sd (in --units)")
    q.add_argument("--bias-max", type=float, help="optional norm on the bias (in --units)")
    q.add_argument("--variant", type=int, choices=(1, 2, 3))
    q.add_argument("--offset", help="clock offset: auto, none or seconds")
    q.add_argument("--units", choices=("deg", "arcmin", "arcsec", "rad", "mrad"),
                   help="units of sigma options and results (default deg)")
    q.add_argument("--unit-in", default="deg", choices=("deg", "arcmin", "arcsec", "rad", "mrad"),
                   help="units of the headings in CSV/Parquet files (default deg)")
    q.add_argument("--model", choices=("2", "normal", "2a", "2b", "2c", "empirical"))
    q.add_argument("--M", type=float, default=1.0)
    q.add_argument("--P", type=float, default=0.997)
    q.add_argument("--no-rate-compensation", action="store_true",
                   help="keep the raw nearest pairs (do not remove heading rate x stamp mismatch)")
    q.add_argument("--correlation", choices=("auto", "iid"),
                   help="D(D~_x) correlation-aware (auto, default) or the paper's iid value")
    q.add_argument("--out", help="write report.html and results.json into this folder")
    q.add_argument("--force", action="store_true", help="overwrite an existing report")
    q.add_argument("--quiet", action="store_true", help="no progress display")
    common(q)
    q.set_defaults(func=None, analyze=True)

    q = sub.add_parser("demo", help="write and analyze a bundled synthetic campaign, with its report")
    q.add_argument("--out", default="headcheck-demo", help="output folder (default ./headcheck-demo)")
    q.add_argument("--seed", type=int, default=1)
    q.add_argument("--force", action="store_true", help="overwrite an existing report")
    q.add_argument("--quiet", action="store_true")
    common(q)
    q.set_defaults(func=cmd_demo)
    return p


def main(argv=None):
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        run_groups = []
        if argv and argv[0] == "analyze":
            run_groups, rest = _group_runs(argv[1:])
            argv = ["analyze"] + rest
        parser = build_parser()
        args = parser.parse_args(argv)
        if args.command is None:
            parser.print_help()
            return 2
        if getattr(args, "analyze", False):
            return cmd_analyze(args, run_groups)
        return args.func(args)
    except HeadcheckError as e:
        print(f"headcheck: {e}" if not str(e).startswith("headcheck") else str(e), file=sys.stderr)
        return 2
    except BrokenPipeError:
        return 0


if __name__ == "__main__":
    sys.exit(main())
