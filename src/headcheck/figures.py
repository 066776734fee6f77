"""Figures for the report: each function returns an inline-ready SVG string (or a PNG data URI).

matplotlib is imported lazily inside the functions (no pyplot, no global state: figures are
``matplotlib.figure.Figure`` objects rendered by the SVG or Agg canvas), so importing
headcheck stays fast. Long series are decimated for drawing (min/max envelope per pixel column,
so no spike is lost) and gaps are drawn as breaks with the missing span shaded.

Every function takes plain arrays / dicts and the keywords ``fmt`` and ``name`` (a unique name
salting the SVG ids, also written to the ``data-figure`` attribute); ``fmt="svg"`` (default) gives an ``<svg>`` element
without the XML prolog, ``fmt="png"`` a ``data:image/png;base64,...`` URI, ``fmt="figure"`` the
matplotlib Figure itself (for notebooks or saving to files).
"""

from __future__ import annotations

import base64
import io
import math
import re

import numpy as np

#: Schuler period, seconds (84.4 min).
SCHULER_PERIOD_S = 84.4 * 60.0

_BLUE, _ORANGE, _GREEN, _RED, _GREY, _PURPLE = ("#1f5a99", "#d9822b", "#2e8b57", "#c0392b",
                                               "#7f8c8d", "#6c3483")
_VERDICT_COLOUR = {"pass": _GREEN, "accept": _GREEN, "fail": _RED, "reject": _RED,
                   "undecided": _ORANGE}

_RC = {
    "svg.fonttype": "none",  # text stays text: small, selectable, escaped by the SVG writer
    "font.family": "sans-serif",
    "font.sans-serif": ["DejaVu Sans", "Liberation Sans", "Arial", "Helvetica"],
    "font.size": 9.0,
    "axes.titlesize": 10.0,
    "axes.labelsize": 9.0,
    "axes.grid": True,
    "grid.color": "#dddddd",
    "grid.linewidth": 0.6,
    "axes.spines.top": False,
    "axes.spines.right": False,
    "legend.fontsize": 8.0,
    "legend.frameon": False,
    "svg.image_inline": True,
}


def mpl_text(s) -> str:
    """User text made safe for matplotlib: '$' would start mathtext (and can raise)."""
    return str(s).replace("\\", "\\\\").replace("$", r"\$")


def _new_figure(w_in=7.5, h_in=3.0):
    from matplotlib.figure import Figure

    return Figure(figsize=(w_in, h_in), dpi=100, layout="constrained")


def render(fig, fmt: str = "svg", *, name: str = "fig"):
    """Render a Figure: 'svg' -> inline <svg> string, 'png' -> data URI, 'figure' -> fig.

    `name` salts the SVG element ids so that several inline SVGs never share an id.
    """
    import matplotlib

    if fmt == "figure":
        return fig
    buf = io.BytesIO()
    with matplotlib.rc_context({**_RC, "svg.hashsalt": f"headcheck-{name}"}):
        if fmt == "svg":
            fig.savefig(buf, format="svg", metadata={"Date": None, "Creator": None})
        elif fmt == "png":
            fig.savefig(buf, format="png", dpi=150, metadata={"Software": None})
        else:
            raise ValueError(f"fmt must be 'svg', 'png' or 'figure', got {fmt!r}")
    if fmt == "png":
        return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode("ascii")
    return _inline_svg(buf.getvalue().decode("utf-8"), name)


def _inline_svg(svg: str, name: str) -> str:
    start = svg.find("<svg")
    svg = svg[start:]
    # responsive: keep the viewBox, let CSS size it
    head_end = svg.find(">")
    head = svg[:head_end]
    head = re.sub(r'\s(width|height)="[^"]*"', "", head)
    head += f' class="hc-fig" data-figure="{name}" role="img" preserveAspectRatio="xMidYMid meet"'
    svg = head + svg[head_end:]
    # make every element id unique in the page: prefix it (and its references) with the name
    pfx = re.sub(r"[^A-Za-z0-9_-]", "_", name)
    svg = re.sub(r'\bid="([^"]+)"', lambda m: f'id="{pfx}-{m.group(1)}"', svg)
    svg = re.sub(r"url\(#([^)]+)\)", lambda m: f"url(#{pfx}-{m.group(1)})", svg)
    return re.sub(r'href="#([^"]+)"', lambda m: f'href="#{pfx}-{m.group(1)}"', svg)


def _with_rc(func):
    """Build the figure under headcheck's rc parameters."""
    import functools

    @functools.wraps(func)
    def wrapper(*args, fmt="svg", name=None, **kw):
        import matplotlib

        with matplotlib.rc_context(_RC):
            fig = func(*args, **kw)
        return render(fig, fmt, name=name or func.__name__.removesuffix("_figure"))

    return wrapper


# --------------------------------------------------------------------------- decimation
def segments_of(t, segments=None, *, gap_factor: float = 5.0):
    """Index ranges [start, stop) of contiguous pieces of a series.

    `segments` may be index pairs (ints) or time pairs (floats, seconds); None -> split where
    the step exceeds `gap_factor` times the median step.
    """
    t = np.asarray(t, dtype=float)
    n = t.size
    if n == 0:
        return []
    if segments is None:
        if n < 3:
            return [(0, n)]
        dt = np.diff(t)
        med = np.median(dt)
        cut = np.flatnonzero(dt > gap_factor * med) + 1
        edges = np.concatenate([[0], cut, [n]])
        return [(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:]) if b > a]
    segs = [tuple(s) for s in segments]
    if not segs:
        return []
    if all(isinstance(v, (int, np.integer)) for s in segs for v in s):
        return [(int(a), int(b)) for a, b in segs if b > a]
    out = []
    for a, b in segs:  # times -> indices
        i, j = np.searchsorted(t, a, "left"), np.searchsorted(t, b, "left")
        if j > i:
            out.append((int(i), int(j)))
    return out


def envelope(t, x, segments=None, *, columns: int = 900):
    """Min/max/mean of x per pixel column, per contiguous segment (for drawing long series).

    Parameters
    ----------
    t, x : array_like
        Times (s, increasing) and values.
    segments : list of (start, stop), optional
        See :func:`segments_of`.
    columns : int
        Number of pixel columns across the whole time span.

    Returns
    -------
    list of dict
        One per segment: ``tc`` (column-centre time of the samples' mean time), ``lo``, ``hi``,
        ``mean``, ``count``, plus ``t0``/``t1`` (segment's first and last time).

    Examples
    --------
    >>> e = envelope(np.arange(10.0), np.arange(10.0), columns=2)
    >>> [s["lo"].tolist() for s in e], [s["hi"].tolist() for s in e]
    ([[0.0, 5.0]], [[4.0, 9.0]])
    """
    t = np.asarray(t, dtype=float)
    x = np.asarray(x, dtype=float)
    segs = segments_of(t, segments)
    if not segs:
        return []
    t_lo, t_hi = t[segs[0][0]], t[segs[-1][1] - 1]
    width = (t_hi - t_lo) / columns if t_hi > t_lo else 1.0
    out = []
    for a, b in segs:
        ts, xs = t[a:b], x[a:b]
        ok = np.isfinite(xs)
        ts, xs = ts[ok], xs[ok]
        if ts.size == 0:
            continue
        col = np.minimum(((ts - t_lo) / width).astype(np.int64), columns - 1)
        starts = np.flatnonzero(np.r_[True, col[1:] != col[:-1]])
        cnt = np.diff(np.r_[starts, ts.size])
        out.append({
            "tc": np.add.reduceat(ts, starts) / cnt,
            "lo": np.minimum.reduceat(xs, starts),
            "hi": np.maximum.reduceat(xs, starts),
            "mean": np.add.reduceat(xs, starts) / cnt,
            "count": cnt,
            "t0": float(ts[0]),
            "t1": float(ts[-1]),
        })
    return out


def _time_axis(span_s):
    if span_s > 3 * 3600:
        return 3600.0, "h"
    if span_s > 600:
        return 60.0, "min"
    return 1.0, "s"


def _log_ticks(axis, values):
    """Readable log-axis ticks: 1-2-5 labels when the axis spans under two decades."""
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v) & (v > 0)]
    if v.size and np.log10(v.max() / v.min()) < 2.5:
        axis.set_major_locator(LogLocator(base=10.0, subs=(1.0, 2.0, 5.0)))
        axis.set_major_formatter(FuncFormatter(lambda val, _pos: f"{val:g}"))
        axis.set_minor_formatter(NullFormatter())


# --------------------------------------------------------------------------- run figures
@_with_rc
def difference_figure(t, x, segments=None, *, units="arcmin", mean=None, bounds=None,
                      title=None, columns: int = 900):
    """The difference series x(t) = tested - reference: envelope per pixel column, gaps shaded.

    Parameters
    ----------
    t, x : array_like
        Times (s) and differences (in `units`).
    segments : list of (start, stop), optional
        Contiguous pieces (indices or times); gaps between them are drawn as breaks.
    mean : float, optional
        Sample mean, drawn as a line.
    bounds : (lo, hi), optional
        Confidence bounds of the total error, drawn dashed.
    fmt : {'svg', 'png', 'figure'}
    """
    fig = _new_figure(7.5, 2.7)
    ax = fig.add_subplot()
    env = envelope(t, x, segments, columns=columns)
    if env:
        t0 = env[0]["t0"]
        scale, tu = _time_axis(env[-1]["t1"] - t0)
        for i, s in enumerate(env):
            tc = (s["tc"] - t0) / scale
            ax.fill_between(tc, s["lo"], s["hi"], color=_BLUE, alpha=0.35, linewidth=0.5,
                            edgecolor=_BLUE, label="min–max per pixel" if i == 0 else None)
            ax.plot(tc, s["mean"], color="#0b2545", linewidth=0.7,
                    label="column mean" if i == 0 else None)
        for i, (s0, s1) in enumerate(zip(env[:-1], env[1:])):
            ax.axvspan((s0["t1"] - t0) / scale, (s1["t0"] - t0) / scale, color=_RED, alpha=0.15,
                       linewidth=0, label="gap" if i == 0 else None)
        ax.set_xlabel(f"time since start, {tu}")
    else:
        ax.text(0.5, 0.5, "no samples", transform=ax.transAxes, ha="center")
    if mean is not None and math.isfinite(mean):
        ax.axhline(mean, color=_ORANGE, linewidth=1.0, label=f"mean {mean:.3g}")
    if bounds is not None and all(b is not None and math.isfinite(b) for b in bounds):
        for j, b in enumerate(bounds):
            ax.axhline(b, color=_RED, linewidth=0.9, linestyle="--",
                       label="bounds (17)" if j == 0 else None)
    ax.set_ylabel(f"tested − reference, {units}")
    if title:
        fig.suptitle(mpl_text(title), x=0.01, ha="left", fontsize=10)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="lower left", bbox_to_anchor=(0.0, 1.0), ncols=5, borderaxespad=0.2)
    return fig


def conv_uniform_normal_pdf(x, sigma, sigma_ref):
    """Density of a uniform (sd `sigma`) plus an independent normal (sd `sigma_ref`) error. (16)

    p(x) = [F0((x + sqrt3 sigma)/sigma_ref) - F0((x - sqrt3 sigma)/sigma_ref)] / (2 sqrt3 sigma)
    """
    from scipy.special import ndtr

    x = np.asarray(x, dtype=float)
    d = math.sqrt(3.0) * sigma
    # (16)
    return (ndtr((x + d) / sigma_ref) - ndtr((x - d) / sigma_ref)) / (2.0 * d)


@_with_rc
def histogram_figure(x, *, units="arcmin", sigma=None, sigma_ref=None, bins: int = 81,
                     title=None):
    """Histogram of x - mean with the fitted models.

    Drawn: the normal with the series' sd (model (2)) and, when sigma~ and sigma_ref are given,
    the tested-uniform (+) reference-normal density (16) (model (2a)).
    """
    x = np.asarray(x, dtype=float)
    x = x[np.isfinite(x)]
    fig = _new_figure(3.7, 2.8)
    ax = fig.add_subplot()
    if x.size < 2:
        ax.text(0.5, 0.5, "too few samples", transform=ax.transAxes, ha="center")
        return fig
    c = x - x.mean()
    sd = c.std(ddof=1)
    lim = max(4.5 * sd, np.quantile(np.abs(c), 0.999)) if sd > 0 else 1.0
    edges = np.linspace(-lim, lim, bins + 1)
    h, _ = np.histogram(c, bins=edges)
    w = edges[1] - edges[0]
    ax.bar(edges[:-1], h / (c.size * w), width=w, align="edge", color="#a9c4e0",
           edgecolor="#6f95bf", linewidth=0.3, label=f"x − mean (n = {c.size})")
    g = np.linspace(-lim, lim, 400)
    from scipy.stats import norm

    ax.plot(g, norm.pdf(g, 0.0, sd), color=_BLUE, linewidth=1.3, label=f"normal, sd {sd:.3g} (2)")
    if sigma and sigma_ref and sigma > 0 and sigma_ref > 0:
        ax.plot(g, conv_uniform_normal_pdf(g, sigma, sigma_ref), color=_ORANGE, linewidth=1.3,
                linestyle="--", label="uniform ⊕ normal (16)")
    ax.set_xlabel(f"x − mean, {units}")
    ax.set_ylabel(f"density, 1/{units}")
    ax.set_xlim(-lim, lim)
    if title:
        ax.set_title(mpl_text(title), loc="left")
    ax.legend(loc="upper left", fontsize=7)
    return fig


@_with_rc
def allan_figure(taus, adev, *, units="arcmin", title=None):
    """Allan deviation of the difference series (log-log) with a white-noise slope guide."""
    taus = np.asarray(taus if taus is not None else [], dtype=float)
    adev = np.asarray(adev if adev is not None else [], dtype=float)
    ok = np.isfinite(taus) & np.isfinite(adev) & (taus > 0) & (adev > 0)
    taus, adev = taus[ok], adev[ok]
    fig = _new_figure(3.7, 2.8)
    ax = fig.add_subplot()
    if taus.size == 0:
        ax.text(0.5, 0.5, "Allan deviation not available", transform=ax.transAxes, ha="center")
        return fig
    ax.loglog(taus, adev, "o-", color=_BLUE, markersize=3, linewidth=1.0, label="ADEV")
    ax.loglog(taus, adev[0] * np.sqrt(taus[0] / taus), ":", color=_GREY, linewidth=1.0,
              label="white noise, τ^−1/2")
    if taus[-1] >= SCHULER_PERIOD_S / 4:
        ax.axvline(SCHULER_PERIOD_S / 2, color=_PURPLE, linewidth=0.8, linestyle="--",
                   label="Schuler / 2")
    ax.set_xlabel("averaging time τ, s")
    ax.set_ylabel(f"Allan deviation, {units}")
    if title:
        ax.set_title(mpl_text(title), loc="left")
    ax.legend(loc="lower left", fontsize=7)
    return fig


# --------------------------------------------------------------------------- campaign figures
@_with_rc
def runs_sigma_figure(runs, *, sigma_max=None, units="arcmin", K: float = 3.0):
    """Per run: sigma~ +- K sd(sigma~) against sigma_max; an undefined sigma~ as an upper bound.

    Parameters
    ----------
    runs : list of dict
        results.json runs (keys used: name, sigma, sigma_sd, sigma_upper, verdict).
    """
    n = len(runs)
    fig = _new_figure(3.7, 2.8)
    ax = fig.add_subplot()
    xs = np.arange(n)
    for i, r in enumerate(runs):
        col = _VERDICT_COLOUR.get(r.get("verdict"), _GREY)
        s, sd = r.get("sigma"), r.get("sigma_sd")
        if s is not None:
            err = K * sd if sd is not None else 0.0
            ax.errorbar(i, s, yerr=err, fmt="o", color=col, capsize=5, markersize=5,
                        linewidth=1.3)
        elif r.get("sigma_upper") is not None:
            u = r["sigma_upper"]
            ax.plot(i, u, marker="v", color=col, markersize=8, linestyle="none")
            ax.annotate("", xy=(i, 0.0), xytext=(i, u),
                        arrowprops={"arrowstyle": "->", "color": col, "linewidth": 1.0})
            ax.annotate("upper bound", (i, u), xytext=(0, 7), textcoords="offset points",
                        fontsize=7, color=col, ha="center", va="bottom")
        else:
            ax.text(i, 0.0, "—", ha="center", color=_GREY)
    if sigma_max is not None:
        ax.axhline(sigma_max, color=_RED, linestyle="--", linewidth=1.2)
        ax.annotate(f"σ_max = {sigma_max:g}", (1.0, sigma_max), xycoords=("axes fraction", "data"),
                    ha="right", va="bottom", color=_RED, fontsize=8)
    names = [str(r.get("name", f"run {i + 1}")) for i, r in enumerate(runs)]
    names = [mpl_text(nm if len(nm) <= 18 else nm[:17] + "…") for nm in names]
    ax.set_xticks(xs, names, rotation=0 if n <= 3 else 30, ha="center" if n <= 3 else "right")
    ax.set_xlim(-0.6, n - 0.4)
    lo, hi = ax.get_ylim()
    ax.set_ylim(0.0, max(hi, (sigma_max or 0) * 1.15))
    ax.set_ylabel(f"σ̃ ± {K:g} sd, {units}")
    ax.set_title("σ̃ per run, criterion (5''')", loc="left")
    return fig


def eps_theory(n, k, eps_ref):
    """Relative accuracy of sigma~ from the paper's (12'), vectorised.

    Examples
    --------
    >>> round(float(eps_theory(1e6, 1.5, 0.001)), 6)   # table 2
    0.001114
    """
    n = np.asarray(n, dtype=float)
    k = np.asarray(k, dtype=float)
    # (12')
    return np.sqrt((1.0 + k**2) ** 2 / (2.0 * n) + np.asarray(eps_ref, dtype=float) ** 2) / k**2


@_with_rc
def risk_figure(n, k, *, M: float = 1.0, mu=None, n_eff=None, title=None):
    """Supplier's risk alpha(mu) (7) and consumer's risk beta(mu) (9) at this n and k.

    The paper's normal approximation is drawn solid, the exact chi^2 risk (model (2), beyond
    the paper) dotted, and, when `n_eff` is given, the risks at the effective n dashed.
    `mu` = sigma_max / sigma~ of the campaign is marked.
    """
    from . import risk

    fig = _new_figure(3.7, 2.8)
    ax = fig.add_subplot()
    if not (n and k and n > 1 and k > 0):
        ax.text(0.5, 0.5, "risks not available", transform=ax.transAxes, ha="center")
        return fig
    # span: where the paper's alpha falls to 1e-6 at this n (sqrt(n) k^2 (mu^2-1)/(2(k^2+1)) ~ 3.5)
    n_lo = min(n, n_eff) if n_eff else n
    dmu2 = 2 * 3.5 * 2 * (k**2 + 1) / (math.sqrt(n_lo) * k**2)
    mu_hi = min(3.0, math.sqrt(1 + dmu2))
    mu_lo = max(0.3, math.sqrt(max(1 - dmu2, 0.09)))
    if mu is not None and math.isfinite(mu):
        mu_hi, mu_lo = max(mu_hi, min(mu * 1.05, 3.0)), min(mu_lo, max(mu * 0.95, 0.3))
    ma = np.linspace(1.0, mu_hi, 300)
    mb = np.linspace(mu_lo, 1.0, 300)
    ax.semilogy(ma, risk.alpha_paper(n, k, ma), color=_BLUE, label="α, supplier (7)")
    ax.semilogy(mb, risk.beta_paper(n, k, mb, M), color=_RED, label="β, consumer (9)")
    ax.semilogy(ma, risk.alpha_exact(n, k, ma), ":", color=_BLUE, label="exact χ²")
    ax.semilogy(mb, risk.beta_exact(n, k, mb, M), ":", color=_RED)
    if n_eff and 1 < n_eff < n:
        ax.semilogy(ma, risk.alpha_paper(n_eff, k, ma), "--", color=_BLUE, linewidth=0.9,
                    label=f"at n_eff = {n_eff:.3g}")
        ax.semilogy(mb, risk.beta_paper(n_eff, k, mb, M), "--", color=_RED, linewidth=0.9)
    if mu is not None and math.isfinite(mu):
        ax.axvline(mu, color=_PURPLE, linewidth=1.0)
        ax.annotate(" campaign", (mu, 0.3), color=_PURPLE, fontsize=7)
    ax.set_ylim(1e-6, 1.0)
    ax.set_xlabel("μ = σ_max / σ")
    ax.set_ylabel("risk")
    ax.set_title(mpl_text(title or f"Risks at n = {n:.3g}, k = {k:.3g}"), loc="left")
    ax.legend(loc="lower left", fontsize=7)
    return fig


@_with_rc
def eps_figure(n, k, eps_ref, *, n_eff=None, eps=None, threshold=None, title=None):
    """Relative accuracy eps(k) from (12') at this n and eps_ref, the campaign point marked.

    `eps` is the campaign's eps (from (12)), `threshold` = |sigma_max / sigma~ - 1| / K, the
    largest eps that still decides.
    """
    fig = _new_figure(3.7, 2.8)
    ax = fig.add_subplot()
    if not (n and n > 1):
        ax.text(0.5, 0.5, "eps not available", transform=ax.transAxes, ha="center")
        return fig
    kk = np.geomspace(0.5, 10.0, 300)
    er = eps_ref or 0.0
    ax.loglog(kk, eps_theory(n, kk, er), color=_BLUE, label=f"(12'), n = {n:.3g}")
    if n_eff and 1 < n_eff < n:
        ax.loglog(kk, eps_theory(n_eff, kk, er), "--", color=_BLUE, linewidth=0.9,
                  label=f"n_eff = {n_eff:.3g}")
    ax.loglog(kk, er / kk**2 if er > 0 else np.full_like(kk, np.nan), ":", color=_GREY,
              label="limit n → ∞ (13)")
    if threshold is not None and math.isfinite(threshold) and threshold > 0:
        ax.axhline(threshold, color=_GREEN, linewidth=1.0, linestyle="-.",
                   label="decision threshold")
    if k and eps is not None and math.isfinite(eps) and eps > 0:
        ax.plot([k], [eps], "o", color=_PURPLE, markersize=6, label="campaign")
    _log_ticks(ax.xaxis, kk)
    ax.set_xlabel("k = σ / σ_ref")
    ax.set_ylabel("ε = sd(σ̃) / σ̃")
    ax.set_title(mpl_text(title or f"Relative accuracy, ε_ref = {er:g}"), loc="left")
    ax.legend(loc="lower left", fontsize=7)
    return fig


# --------------------------------------------------------------------------- planning figures
@_with_rc
def curves_figure(x, curves, *, xlabel, ylabel, title=None, logx=False, logy=False,
                  marker=None, hline=None):
    """Generic family of curves: ``curves`` maps a label to y(x) (the paper's planning figures).

    `marker` = (x, y, label) marks a point; `hline` = (y, label) a horizontal line.
    """
    fig = _new_figure(3.7, 2.8)
    ax = fig.add_subplot()
    x = np.asarray(x, dtype=float)
    colours = [_BLUE, _ORANGE, _GREEN, _RED, _PURPLE, _GREY]
    for i, (label, y) in enumerate(curves.items()):
        ax.plot(x, np.asarray(y, dtype=float), color=colours[i % len(colours)], linewidth=1.3,
                label=mpl_text(label))
    if logx:
        ax.set_xscale("log")
    if logy:
        ax.set_yscale("log")
    if hline is not None:
        ax.axhline(hline[0], color=_GREY, linestyle="-.", linewidth=1.0, label=mpl_text(hline[1]))
    if marker is not None:
        ax.plot([marker[0]], [marker[1]], "o", color="black", markersize=5,
                label=mpl_text(marker[2]))
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    if title:
        ax.set_title(mpl_text(title), loc="left")
    ax.legend(fontsize=7)
    return fig


@_with_rc
def plan_figure(fd, *, marker=None, vline=None):
    """One of the paper's planning figures from :func:`headcheck.plan.figure_data`.

    Parameters
    ----------
    fd : plan.FigureData or its ``to_dict()``
        Panels of curves; series with ``params["kind"] == "exact"`` are drawn dotted in the
        colour of the matching paper curve.
    marker : (x, y, label), optional
        A point marked on every panel (e.g. the planned test).
    vline : (x, label), optional
        A vertical line on every panel (e.g. the planned k).
    """
    d = fd.to_dict() if hasattr(fd, "to_dict") else fd
    panels = d["panels"]
    fig = _new_figure(3.6 * len(panels) if len(panels) > 1 else 4.6, 3.0)
    axes = fig.subplots(1, len(panels), squeeze=False, sharey=True)[0]
    colours = [_BLUE, _ORANGE, _GREEN, _RED, _PURPLE, _GREY]
    for ax, p in zip(axes, panels):
        x = np.asarray(p["x"], dtype=float)
        slot = {}
        for s in p["series"]:
            kind = s.get("params", {}).get("kind")
            group = s["label"].replace(" exact", "").replace(" (7)", "").replace(" (9)", "")
            c = slot.setdefault(group, colours[len(slot) % len(colours)])
            y = np.array([np.nan if v is None else v for v in s["y"]], dtype=float)
            if kind == "exact":
                ax.plot(x, y, ":", color=c, linewidth=1.2)
            else:
                ax.plot(x, y, "-", color=c, linewidth=1.3, label=mpl_text(s["label"]))
        if d.get("x_log"):
            ax.set_xscale("log")
            _log_ticks(ax.xaxis, x)
        if d.get("y_log"):
            ax.set_yscale("log")
        if vline is not None:
            ax.axvline(vline[0], color="black", linewidth=0.8, linestyle="--")
        if marker is not None and all(v is not None and np.isfinite(v) for v in marker[:2]):
            ax.plot([marker[0]], [marker[1]], "o", color="black", markersize=5,
                    label=mpl_text(marker[2]))
        ax.set_title(mpl_text(p["title"]), loc="left")
        ax.set_xlabel(mpl_text(d["x_name"]).replace("sigma_ref", "σ_ref").replace("sigma", "σ")
                      .replace("eps_ref", "ε_ref"))
        ax.legend(fontsize=6.5)
    axes[0].set_ylabel(mpl_text(d["y_name"]).replace("eps", "ε").replace("alpha", "α")
                       .replace("beta", "β"))
    if any(s.get("params", {}).get("kind") == "exact" for p in panels for s in p["series"]):
        fig.text(0.99, 0.01, "solid: the paper's formula; dotted: exact χ²", ha="right",
                 fontsize=7, color=_GREY)
    return fig
