"""The signed test report: one self-contained HTML file (inline CSS and SVG) + results.json.

* :func:`render_report` renders a campaign result (anything with ``to_dict()`` giving the
  results.json dict, or that dict itself) to an HTML string;
* :func:`write_report` writes ``report.html`` and ``results.json`` atomically;
* :func:`write_plan` writes the paper's planning figures and ``plan.html``;
* :func:`to_html_table` renders any result dict as an HTML table (for ``_repr_html_``).

Every number in the report that is also in results.json sits in an element with a
``data-key`` attribute holding its dotted path in results.json (``runs.0.sigma``), printed
with 5 significant digits (exact values shorter than that are printed exactly), so the report
can be checked against results.json mechanically. Missing or null values print as "—".
jinja2 autoescaping is on: every user-given text (titles, run and file names) is escaped.
"""

from __future__ import annotations

import datetime as _dt
import io
import json
import math
import os
import tempfile
from pathlib import Path

from .errors import HeadcheckError
from .jsonout import clean as _clean

DIGITS = 5
DASH = "—"
_TEMPLATES = Path(__file__).with_name("templates")


# --------------------------------------------------------------------------- formatting
def fmt_number(v, digits: int = DIGITS) -> str:
    """A number as printed in the report: ints exactly, floats to `digits` significant digits.

    Floats that are exact with fewer digits print short (2.0 -> "2"); others keep trailing
    zeros so that the printed precision is visible (1.20004 -> "1.2000"). None/NaN -> "—".

    Examples
    --------
    >>> fmt_number(2.0), fmt_number(1.20004), fmt_number(None), fmt_number(54000)
    ('2', '1.2000', '—', '54000')
    """
    if v is None:
        return DASH
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, int):
        return str(v)
    try:
        f = float(v)
    except (TypeError, ValueError):
        return str(v)
    if not math.isfinite(f):
        return DASH
    if f == int(f) and abs(f) < 1e15:
        return str(int(f))
    short = f"{f:.{digits}g}"
    if float(short) == f:
        return short
    return f"{f:#.{digits}g}".rstrip(".")


def _get(d, path, default=None):
    """d['a']['b'][0] for path 'a.b.0'; `default` when any step is missing."""
    cur = d
    for part in str(path).split("."):
        if isinstance(cur, dict):
            if part not in cur:
                return default
            cur = cur[part]
        elif isinstance(cur, (list, tuple)):
            try:
                cur = cur[int(part)]
            except (ValueError, IndexError):
                return default
        else:
            return default
    return default if cur is None else cur



def _markup():
    from markupsafe import Markup, escape

    return Markup, escape


def _is_num(v):
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def to_html_table(d: dict, *, key_prefix: str | None = None, _depth: int = 0) -> str:
    """Render a (nested) result dict as an HTML table; all text escaped.

    Parameters
    ----------
    d : dict
        Plain JSON-like data (as from ``to_dict()``).
    key_prefix : str, optional
        When given, numeric and text leaves carry ``data-key="<prefix>.<path>"``.

    Examples
    --------
    >>> to_html_table({"n": 3, "name": "<b>"})[:30]
    '<table class="hc-kv"><tr><th>n'
    """
    Markup, escape = _markup()

    def leaf(v, key):
        attr = f' data-key="{escape(key)}"' if key is not None else ""
        if isinstance(v, (list, tuple)) and all(_is_num(x) or x is None for x in v) and len(v) <= 12:
            parts = [f'<span{"" if key is None else f" data-key={chr(34)}{escape(key)}.{i}{chr(34)}"}>'
                     f"{escape(fmt_number(x))}</span>" for i, x in enumerate(v)]
            return "[" + ", ".join(parts) + "]"
        if isinstance(v, (list, tuple)) and v and all(isinstance(x, str) for x in v):
            items = "".join(f'<li{"" if key is None else f" data-key={chr(34)}{escape(key)}.{i}{chr(34)}"}>'
                            f"{escape(x)}</li>" for i, x in enumerate(v))
            return f'<ul class="hc-list">{items}</ul>'
        if isinstance(v, (list, tuple)) and len(v) > 12:
            return f"{len(v)} values"
        if _is_num(v) or v is None:
            return f'<span class="num"{attr}>{escape(fmt_number(v))}</span>'
        if isinstance(v, bool):
            return escape(fmt_number(v))
        return f"<span{attr}>{escape(str(v))}</span>"

    def rows(obj, prefix):
        out = []
        items = obj.items() if isinstance(obj, dict) else enumerate(obj)
        for k, v in items:
            key = None if prefix is None else (f"{prefix}.{k}" if prefix else str(k))
            if isinstance(v, dict) or (isinstance(v, (list, tuple)) and v
                                       and all(isinstance(x, dict) for x in v)):
                inner = to_html_table(v if isinstance(v, dict) else dict(enumerate(v)),
                                      key_prefix=key, _depth=_depth + 1) if v else DASH
                out.append(f"<tr><th>{escape(str(k))}</th><td>{inner}</td></tr>")
            else:
                out.append(f"<tr><th>{escape(str(k))}</th><td>{leaf(v, key)}</td></tr>")
        return out

    if not isinstance(d, dict) or not d:
        return str(escape(DASH))
    return '<table class="hc-kv">' + "".join(rows(d, key_prefix)) + "</table>"


# --------------------------------------------------------------------------- jinja
def _env():
    import jinja2

    Markup, escape = _markup()
    env = jinja2.Environment(
        loader=jinja2.FileSystemLoader(str(_TEMPLATES)),
        autoescape=True,  # every {{ }} is escaped unless explicitly Markup
        undefined=jinja2.ChainableUndefined,
        trim_blocks=True,
        lstrip_blocks=True,
    )
    def _u(v):
        return None if isinstance(v, jinja2.Undefined) else v

    env.filters["fmt"] = lambda v, digits=DIGITS: fmt_number(_u(v), digits)

    def num(value, key, digits=DIGITS, cls="num"):
        """A number with its results.json path in data-key."""
        value = _u(value)
        return Markup(f'<span class="{cls}" data-key="{escape(key)}">'
                      f"{escape(fmt_number(value, digits))}</span>")

    def text(value, key, cls=""):
        value = _u(value)
        v = DASH if value is None or value == "" else str(value)
        c = f' class="{escape(cls)}"' if cls else ""
        return Markup(f'<span{c} data-key="{escape(key)}">{escape(v)}</span>')

    def badge(value, key):
        v = _u(value)
        v = v if isinstance(value, str) and value else None
        cls = f"badge badge-{v}" if v else "badge badge-none"
        return Markup(f'<span class="{escape(cls)}" data-key="{escape(key)}">'
                      f"{escape(v or DASH)}</span>")

    def kv(value, key_prefix=None):
        value = _u(value)
        return Markup(to_html_table(value, key_prefix=key_prefix)) if value else DASH

    env.globals.update(num=num, text=text, badge=badge, kv=kv, get=lambda d, k, default=None:
                       _get(_u(d) or {}, k, default), DASH=DASH)
    return env


# --------------------------------------------------------------------------- figures
def _series_for(result, d, series):
    """name -> (t, x, segments) from the override or result.runs[i].series."""
    out = {}
    runs_obj = getattr(result, "runs", None)
    for i, r in enumerate(d.get("runs") or []):
        name = r.get("name", f"run {i + 1}")
        s = None
        if series and name in series:
            s = series[name]
        elif runs_obj is not None:
            try:
                s = getattr(runs_obj[i], "series", None)
            except (IndexError, TypeError, KeyError):
                s = None
        if s is not None:
            out[i] = s
    return out


def _worst_run_index(d):
    runs = d.get("runs") or []
    w = _get(d, "campaign.worst_run")
    if isinstance(w, int) and not isinstance(w, bool) and 0 <= w < len(runs):
        return w
    for i, r in enumerate(runs):
        if w is not None and r.get("name") == w:
            return i
    # fall back: the run with the largest sigma (or sigma_upper)
    best, idx = -math.inf, None
    for i, r in enumerate(runs):
        s = r.get("sigma") if r.get("sigma") is not None else r.get("sigma_upper")
        if s is not None and s > best:
            best, idx = s, i
    return idx


def _k_factor(P):
    try:
        from .method import k_factor

        return k_factor(P if P is not None else 0.997)
    except Exception:  # pragma: no cover - method.py is the source; 3 is the paper's K(0.997)
        return 3.0


def _figures(d, series_map):
    """All figures as {'campaign': [(id, caption, svg)], 'runs': {i: [(id, caption, svg)]}}."""
    from . import figures as F
    Markup, _ = _markup()

    units = d.get("units") or ""
    inputs = d.get("inputs") or {}
    sigma_ref = _get(inputs, "reference.sigma_ref")
    sigma_max = _get(inputs, "norm.sigma_max")
    eps_ref = _get(inputs, "reference.eps_ref")
    M = _get(inputs, "M", 1.0)
    K = _k_factor(_get(inputs, "P"))
    runs = d.get("runs") or []
    camp = []
    if runs:
        camp.append(("fig-runs", f"σ̃ ± {fmt_number(K, 3)} sd per run against σ_max ({units}); "
                     "an unresolved σ̃ is drawn as its upper bound.",
                     F.runs_sigma_figure(runs, sigma_max=sigma_max, units=units, K=K,
                                         name="campaign-runs")))
    w = _worst_run_index(d)
    if w is not None:
        r = runs[w]
        n, s, n_eff = r.get("n"), r.get("sigma"), r.get("n_eff")
        k = s / sigma_ref if (s and sigma_ref) else None
        if n and k:
            mu = sigma_max / s if sigma_max else None
            camp.append(("fig-risk", f"Risks of the variance criterion at the worst run's n and k "
                         f"({r.get('name')}); μ of the campaign marked.",
                         F.risk_figure(n, k, M=M, mu=mu, n_eff=n_eff, name="campaign-risk")))
            thr = abs(sigma_max / s - 1.0) / K if sigma_max else None
            camp.append(("fig-eps", f"Relative accuracy ε(k) from (12') at the worst run's n and "
                         f"ε_ref; the campaign's ε from (12) marked ({r.get('name')}).",
                         F.eps_figure(n, k, eps_ref or 0.0, n_eff=n_eff, eps=r.get("eps"),
                                      threshold=thr, name="campaign-eps")))
    per_run = {}
    for i, r in enumerate(runs):
        figs = []
        if i in series_map:
            t, x, segs = series_map[i]
            figs.append((f"fig-run{i}-diff", f"Difference tested − reference ({units}) over time: "
                         "min–max envelope per pixel column; gaps shaded.",
                         F.difference_figure(t, x, segs, units=units, mean=r.get("mean"),
                                             bounds=r.get("bounds"), name=f"run{i}-diff")))
            figs.append((f"fig-run{i}-hist", "Histogram of x − mean with the normal model (2) and "
                         "the uniform ⊕ normal model (16).",
                         F.histogram_figure(x, units=units, sigma=r.get("sigma"), sigma_ref=sigma_ref,
                                            name=f"run{i}-hist")))
        al = r.get("allan") or {}
        if al.get("taus") and al.get("adev"):
            figs.append((f"fig-run{i}-allan", f"Allan deviation of the difference series ({units}).",
                         F.allan_figure(al["taus"], al["adev"], units=units, name=f"run{i}-allan")))
        per_run[i] = [(fid, cap, Markup(svg)) for fid, cap, svg in figs]
    return {"campaign": [(fid, cap, Markup(svg)) for fid, cap, svg in camp], "runs": per_run}


# --------------------------------------------------------------------------- report
_KNOWN_RUN_KEYS = {
    "name", "files", "n", "mean", "var", "sigma", "sigma_upper", "sigma_sd", "sigma_sd_iid", "eps",
    "bounds", "variance_decision", "direct_decision", "verdict", "time_offset_s",
    "time_offset_sd_s", "gaps", "rejected", "n_eff", "periodic", "stationarity", "law", "allan",
    "warnings",
}


_KNOWN_CAMPAIGN_KEYS = {"bounds", "verdict", "worst_run", "homogeneity", "recommended_variant",
                        "n_total", "warnings"}


def _as_dict(result) -> dict:
    if isinstance(result, dict):
        return _clean(result)
    if hasattr(result, "to_dict"):
        return _clean(result.to_dict())
    raise TypeError(f"expected a result with to_dict() or a dict, got {type(result).__name__}")


def render_report(result, *, series=None, generated=None) -> str:
    """Render a campaign result as one self-contained HTML page.

    Parameters
    ----------
    result : CampaignResult or dict
        Anything with ``to_dict()`` returning the results.json dict (or that dict). For the
        time-series figures, ``result.runs[i].series`` = (t s, x in the result's units,
        segments [start, stop)) or None.
    series : dict, optional
        Run name -> (t, x, segments), overriding ``result.runs[i].series``.
    generated : datetime, optional
        Date printed as the report's date (default: now, UTC).

    Returns
    -------
    str
        The HTML document.
    """
    from . import __version__

    d = _as_dict(result)
    figs = _figures(d, _series_for(result, d, series))
    n_figs = len(figs["campaign"]) + sum(len(v) for v in figs["runs"].values())
    runs = d.get("runs") or []
    extra = [{k: v for k, v in r.items() if k not in _KNOWN_RUN_KEYS} for r in runs]
    camp = d.get("campaign") or {}
    camp_extra = {k: v for k, v in camp.items() if k not in _KNOWN_CAMPAIGN_KEYS}
    gen = generated or _dt.datetime.now(_dt.timezone.utc)
    tmpl = _env().get_template("report.html")
    return tmpl.render(
        d=d, runs=runs, inputs=d.get("inputs") or {}, campaign=d.get("campaign") or {},
        units=d.get("units") or DASH, figs=figs, n_figures=n_figs, extra=extra,
        camp_extra=camp_extra,
        generated=gen.strftime("%Y-%m-%d %H:%M UTC"), version=__version__,
        K=_k_factor(_get(d, "inputs.P")), worst=_worst_run_index(d),
    )


def _umask_mode() -> int:
    """0o666 less the process umask: what a plain open() would give (mkstemp gives 0o600)."""
    m = os.umask(0)
    os.umask(m)
    return 0o666 & ~m


def _atomic_write(path: Path, data: str | bytes) -> None:
    """Write to a temp file in the same directory, then os.replace (never a half file)."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data.encode("utf-8") if isinstance(data, str) else data)
        os.chmod(tmp, _umask_mode())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise


def _refuse_existing(paths, force):
    if force:
        return
    for p in paths:
        if p.exists():
            raise HeadcheckError(f"{p} already exists; use --force to overwrite it")


def check_writable(out_dir, *, force: bool = False) -> None:
    """Raise HeadcheckError if ``out_dir`` already holds a report and ``force`` is not set."""
    out = Path(out_dir)
    _refuse_existing((out / "report.html", out / "results.json"), force)


def write_report(result, out_dir, *, force: bool = False, series=None) -> Path:
    """Write ``out_dir/report.html`` and ``out_dir/results.json`` (atomically).

    Parameters
    ----------
    result : CampaignResult or dict
        See :func:`render_report`.
    out_dir : str or Path
        Created if missing.
    force : bool
        Overwrite an existing report.html / results.json; otherwise raise HeadcheckError.

    Returns
    -------
    Path
        The report.html written.
    """
    out = Path(out_dir)
    report, results = out / "report.html", out / "results.json"
    _refuse_existing((report, results), force)
    out.mkdir(parents=True, exist_ok=True)
    d = _as_dict(result)
    html = render_report(result, series=series)
    _atomic_write(results, json.dumps(d, indent=2, allow_nan=False) + "\n")
    _atomic_write(report, html)
    return report


# --------------------------------------------------------------------------- plan
def eps_ref_for_eps(target: float, k: float, n: float, model="2") -> float | None:
    """Largest eps_ref giving eps <= target at (k, n), from (12'); None if no reference does.

    eps^2 = eps_n^2 + eps_ref^2 / k^4, with eps_n = eps(k, 0, n) the n term of (12').
    """
    from . import plan

    e0 = float(plan.eps(k, 0.0, n, model))
    if not target > e0:
        return None
    return k * k * math.sqrt(target * target - e0 * e0)  # (12') solved for eps_ref


def plan_answers(*, k, eps_ref, n, mu=None, M=1.0, model="2", target_eps=None, K=3.0) -> dict:
    """What a planned test gives, and what it would need for a target eps (plain dict).

    The target is `target_eps`, else |mu - 1| / K (the largest eps that still decides when
    sigma_max / sigma = mu), else 0.05.
    """
    from . import plan, risk

    if target_eps is None:
        target_eps = abs(mu - 1.0) / K if (mu is not None and mu != 1.0) else 0.05
        target_from = "mu" if (mu is not None and mu != 1.0) else "default"
    else:
        target_from = "given"
    out = {"k": float(k), "eps_ref": float(eps_ref), "n": float(n), "mu": mu, "M": float(M),
           "model": str(model), "target_eps": float(target_eps), "target_from": target_from}
    out["summary"] = plan.plan_summary(k, eps_ref, n, model).to_dict()
    out["n_for_eps"] = plan.n_for_eps(target_eps, k, eps_ref, model).to_dict()
    out["k_for_eps"] = plan.k_for_eps(target_eps, n, eps_ref, model).to_dict()
    out["eps_ref_for_eps"] = eps_ref_for_eps(target_eps, k, n, model)
    if mu is not None:
        if mu >= 1.0:
            out["alpha_paper"] = float(risk.alpha_paper(n, k, mu))
            out["alpha_exact"] = float(risk.alpha_exact(n, k, mu))
        if mu <= 1.0:
            out["beta_paper"] = float(risk.beta_paper(n, k, mu, M))
            out["beta_exact"] = float(risk.beta_exact(n, k, mu, M))
    return _clean(out)


def write_plan(out_dir, *, k, eps_ref, n, mu=None, M: float = 1.0, model="2", force: bool = False,
               target_eps=None) -> Path:
    """Write the paper's planning figures (PNG and SVG) and ``plan.html`` into `out_dir`.

    Figures (plan.figure_data): eps vs k and eps vs eps_ref at n = 1e2, 1e4, 1e6 (12');
    alpha vs k for mu = 1.2, 1.5, 2 (7) and beta vs k for mu = 0.5, 0.7, 0.9, 1 at M = 0.5 (9),
    at the paper's n = 100 and at the planned n; the planned (k, eps_ref, n) marked. The page
    answers "how long must the run be / how good must the reference be" for a target eps
    (see :func:`plan_answers`). Refuses to overwrite plan.html unless `force`.

    Returns
    -------
    Path
        The plan.html written.
    """
    from . import __version__, plan
    from . import figures as F

    out = Path(out_dir)
    page = out / "plan.html"
    _refuse_existing([page], force)
    out.mkdir(parents=True, exist_ok=True)
    ans = plan_answers(k=k, eps_ref=eps_ref, n=n, mu=mu, M=M, model=model, target_eps=target_eps)
    eps_plan = ans["summary"]["eps"]
    specs = [
        ("eps_k", plan.figure_data("eps_k", model=model), (k, None, None), None,
         "ε(k) from (12') for several ε_ref at n = 10⁶, 10⁴, 10²; dashed: the planned k."),
        ("eps_eps_ref", plan.figure_data("eps_eps_ref", model=model), (eps_ref, None, None), None,
         "ε(ε_ref) from (12') for several k at n = 10⁶, 10⁴, 10²; dashed: the planned ε_ref."),
        ("alpha_k", plan.figure_data("alpha_k", model=model), (k, None, None), None,
         "Supplier's risk α(k), (7) solid and exact χ² dotted, n = 100 (the paper's figure)."),
        ("beta_k", plan.figure_data("beta_k", model=model), (k, None, None), None,
         "Consumer's risk β(k), (9) solid and exact χ² dotted, M = 0.5, n = 100 (the paper's figure)."),
        ("eps_k_plan", plan.figure_data("eps_k", ns=(n,), eps_refs=tuple(sorted({0.001, 0.01, 0.1, float(eps_ref)})),
                                        model=model), None, (k, eps_plan, "planned test"),
         f"ε(k) at the planned n = {fmt_number(n)}; the planned test marked."),
        ("alpha_k_plan", plan.figure_data("alpha_k", n_risk=n, model=model), (k, None, None), None,
         f"Supplier's risk α(k) at the planned n = {fmt_number(n)}."),
        ("beta_k_plan", plan.figure_data("beta_k", n_risk=n, M_beta=M, model=model), (k, None, None), None,
         f"Consumer's risk β(k) at the planned n = {fmt_number(n)}, M = {fmt_number(M)}."),
    ]
    Markup, _ = _markup()
    figs = []
    for name, fd, vl, marker, caption in specs:
        kw = {"vline": (vl[0], "planned") if vl else None, "marker": marker}
        fig = F.plan_figure(fd, fmt="figure", **kw)
        svg = F.render(fig, "svg", name=f"plan-{name}")
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=150, metadata={"Software": None})
        _atomic_write(out / f"{name}.png", buf.getvalue())
        _atomic_write(out / f"{name}.svg", '<?xml version="1.0" encoding="utf-8"?>\n' + svg + "\n")
        figs.append({"name": name, "caption": caption, "svg": Markup(svg), "png": f"{name}.png",
                     "svg_file": f"{name}.svg"})
    html = _env().get_template("plan.html").render(
        a=ans, figs=figs, version=__version__, n_figures=len(figs),
        generated=_dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"))
    _atomic_write(page, html)
    return page
