"""Figures for the report and the planning page.

The report's figures (difference series, histogram, Allan deviation, sigma per run, risks,
relative accuracy) are written straight to SVG by :class:`SvgPlot`, without matplotlib (a few
milliseconds each, a few KB each); they take plain arrays / dicts and the keyword ``name`` (salts
the SVG ids, also written to ``data-figure``) and return an ``<svg>`` element without the XML
prolog, sized by CSS. Long series are decimated for drawing (min/max envelope per pixel column,
so no spike is lost) and gaps (THE gap rule, :mod:`headcheck.align.gaps`) are drawn as breaks
with the missing span shaded.

The planning figures (:func:`plan_figure`) use matplotlib, imported
lazily (no pyplot, no global state), and take ``fmt`` = 'svg' | 'png' (data URI) | 'figure'.
"""

from __future__ import annotations

import base64
import io
import math
import re
from html import escape
from typing import Callable, NamedTuple

import numpy as np

from ._lazy import special
from .diagnostics.periodic import SCHULER_PERIOD_S  # THE Schuler period (84.4 min), s

__all__ = ["mpl_text", "render", "segments_of", "envelope", "SvgPlot", "difference_figure",
           "conv_uniform_normal_pdf", "histogram_figure", "allan_figure", "SCATTER_POINTS",
           "decimate_indices", "heading_dependence_figure", "rate_figure", "runs_sigma_figure",
           "risk_figure", "eps_figure", "RISK_FLOOR", "plan_figure_width", "plan_figure"]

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


def _round_numbers(text: str) -> str:
    """Coordinates to 0.1 pt (a tenth of a point is far below a printed pixel)."""
    def rnd(m):
        v = round(float(m.group(0)), 1)
        out = f"{v:.1f}".rstrip("0").rstrip(".")
        return "0" if out in ("-0", "") else out

    return re.sub(r"-?\d+\.\d+", rnd, re.sub(r"\s+", " ", text).strip())


def _minify_svg(svg: str, pfx: str) -> str:
    """Smaller inline SVG, same drawing: no metadata or comments, ids only where referenced,
    coordinates rounded to 0.1 pt, repeated inline styles turned into classes."""
    svg = re.sub(r"<metadata>.*?</metadata>", "", svg, flags=re.S)
    svg = re.sub(r"<!--.*?-->", "", svg, flags=re.S)
    refs = set(re.findall(r"#([A-Za-z0-9_.:-]+)", svg))
    svg = re.sub(r'\sid="([^"]+)"', lambda m: m.group(0) if m.group(1) in refs else "", svg)
    svg = re.sub(r'(\s(?:d|x|y|transform|points)=")([^"]*)"',
                 lambda m: m.group(1) + _round_numbers(m.group(2)) + '"', svg)
    svg = re.sub(r">\s+<", "><", svg)
    svg = re.sub(r"<g>\s*</g>", "", svg)
    styles = {}
    for st in re.findall(r'\sstyle="([^"]+)"', svg):
        styles[st] = styles.get(st, 0) + 1
    common = [st for st, c in styles.items() if c >= 2 and len(st) > 12]
    if common:
        cls = {st: f"{pfx}-s{i}" for i, st in enumerate(common)}
        svg = re.sub(r'\sstyle="([^"]+)"',
                     lambda m: f' class="{cls[m.group(1)]}"' if m.group(1) in cls else m.group(0),
                     svg)
        css = "".join(f".{c}{{{st}}}" for st, c in cls.items())
        svg = re.sub(r"(<svg[^>]*>)", lambda m: m.group(1) + f"<style>{css}</style>", svg, count=1)
    return svg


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
    svg = re.sub(r'href="#([^"]+)"', lambda m: f'href="#{pfx}-{m.group(1)}"', svg)
    return _minify_svg(svg, f"hc-{pfx}")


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
def segments_of(t, segments=None, *, max_gap_s: float | None = None):
    """Index ranges [start, stop) of contiguous pieces of a series.

    `segments` may be index pairs (ints) or time pairs (floats, seconds); None -> split at the
    gaps of :mod:`headcheck.align.gaps` (THE gap rule: a step longer than ``max_gap_s``, by
    default ``GAP_PERIODS`` median sampling periods).
    """
    t = np.asarray(t, dtype=float)
    n = t.size
    if n == 0:
        return []
    if segments is None:
        from .align import gaps

        if n < 2:
            return [(0, n)]
        return gaps.segments(t, gaps.max_gap(gaps.median_period(t), max_gap_s))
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


# --------------------------------------------------------------------------- native SVG
_W_WIDE, _H_WIDE = 760.0, 250.0
_W_SMALL, _H_SMALL = 380.0, 270.0
_FONT = "DejaVu Sans, Liberation Sans, Arial, sans-serif"


def _fmt_tick(v: float) -> str:
    """Short tick label: 0.001, 0.5, 2, 1e-05, 2e+04."""
    if v == 0:
        return "0"
    a = abs(v)
    if 1e-3 <= a < 1e5:
        s = f"{v:.6f}".rstrip("0").rstrip(".")
        return s if s not in ("-0", "") else "0"
    m, e = f"{v:.0e}".split("e")
    return f"{m}e{int(e)}"


def _nice_step(span: float, target: int = 5) -> float:
    raw = span / max(target, 1)
    mag = 10.0 ** math.floor(math.log10(raw))
    for f in (1.0, 2.0, 2.5, 5.0, 10.0):
        if raw <= f * mag * 1.0000001:
            return f * mag
    return 10.0 * mag


def _lin_ticks(lo: float, hi: float, target: int = 5):
    if not (math.isfinite(lo) and math.isfinite(hi)) or hi <= lo:
        return [lo]
    step = _nice_step(hi - lo, target)
    start = math.ceil(lo / step - 1e-9) * step
    out, v = [], start
    while v <= hi + 1e-9 * step:
        out.append(0.0 if abs(v) < 1e-12 * step else v)
        v += step
    return out


def _svg_log_ticks(lo: float, hi: float):
    a, b = math.floor(math.log10(lo) + 1e-9), math.ceil(math.log10(hi) - 1e-9)
    decades = b - a
    subs = (1.0,) if decades > 2 else ((1.0, 2.0, 5.0) if decades > 0 else (1.0, 1.5, 2.0, 3.0, 5.0, 7.0))
    step = max(1, int(math.ceil(decades / 7)))
    out = []
    for e in range(a, b + 1, step):
        for s in subs:
            v = s * 10.0 ** e
            if lo * (1 - 1e-9) <= v <= hi * (1 + 1e-9):
                out.append(v)
    return out


def _wrap_label(text: str, width: int = 14, lines: int = 3) -> list[str]:
    """A category label on up to `lines` lines of about `width` characters (wrapped, and
    shortened with an ellipsis only beyond that)."""
    import textwrap

    out = textwrap.wrap(str(text), width, break_long_words=True) or [""]
    if len(out) > lines:
        out = out[:lines]
        out[-1] = out[-1][: width - 1] + "…"
    return out


def _r1(v):
    """A coordinate as SVG text: rounded to 0.1, without a trailing ``.0``."""
    s = f"{v:.1f}"
    return s[:-2] if s.endswith(".0") else s


def _svg_path(xs, ys):
    """SVG path data through the finite points (pixels), the pen lifted at the others."""
    ok = np.isfinite(xs) & np.isfinite(ys)
    parts, pen = [], False
    for a, b, good in zip(xs.tolist(), ys.tolist(), ok.tolist()):
        if not good:
            pen = False
            continue
        parts.append(("L" if pen else "M") + _r1(a) + " " + _r1(b))
        pen = True
    return "".join(parts)


class _Frame(NamedTuple):
    """Geometry of one :meth:`SvgPlot.svg`: data limits, plot area (px), font size, data-to-pixel maps."""

    x0: float
    x1: float
    y0: float
    y1: float
    left: float
    top: float
    pw: float
    ph: float
    fs: float
    fx: Callable
    fy: Callable


class SvgPlot:
    """A minimal x-y plot written straight to SVG (no matplotlib: ~1 ms per figure).

    Lines, filled bands, step histograms, markers, error bars, reference lines and shaded
    spans on linear or log axes; the legend sits in a row above the plot area so that it never
    covers a curve. Coordinates are rounded to 0.1 px; text is escaped.

    Examples
    --------
    >>> p = SvgPlot(xlabel="x", ylabel="y")
    >>> p.line([0, 1, 2], [0, 1, 4], label="x²")
    >>> p.svg("demo").startswith("<svg")
    True
    """

    def __init__(self, *, width=_W_SMALL, height=_H_SMALL, xlog=False, ylog=False, xlabel="",
                 ylabel="", title=None):
        self.w, self.h = float(width), float(height)
        self.xlog, self.ylog = xlog, ylog
        self.xlabel, self.ylabel, self.title = xlabel, ylabel, title
        self.items, self.legend = [], []
        self.xlim = self.ylim = None
        self.xcats = None  # category labels at x = 0, 1, ... (wrapped onto up to 3 lines)
        self.xticks = None  # explicit x tick values (linear axes)
        self.notes = []
        self._x, self._y = [], []

    # ---- data
    def _track(self, x, y):
        x = np.asarray(x, dtype=float).ravel()
        y = np.asarray(y, dtype=float).ravel()
        ok = np.isfinite(x)
        if self.xlog:
            ok &= x > 0
        self._x.append(x[ok])
        ok = np.isfinite(y)
        if self.ylog:
            ok &= y > 0
        self._y.append(y[ok])

    def _legend(self, label, kind, color, dash=None, alpha=1.0):
        if label:
            self.legend.append((str(label), kind, color, dash, alpha))

    def line(self, x, y, *, color=_BLUE, width=1.3, dash=None, label=None):
        self._track(x, y)
        self.items.append(("line", np.asarray(x, float), np.asarray(y, float), color, width, dash))
        self._legend(label, "line", color, dash)

    def band(self, x, lo, hi, *, color=_BLUE, alpha=0.35, label=None):
        self._track(x, lo)
        self._track(x, hi)
        self.items.append(("band", np.asarray(x, float), np.asarray(lo, float),
                           np.asarray(hi, float), color, alpha))
        self._legend(label, "band", color, alpha=alpha)

    def steps(self, edges, values, *, color="#a9c4e0", edge="#6f95bf", label=None):
        e = np.asarray(edges, float)
        v = np.asarray(values, float)
        self._track(e, np.r_[v, 0.0])
        self.items.append(("steps", e, v, color, edge))
        self._legend(label, "band", color, alpha=1.0)

    def points(self, x, y, *, color=_BLUE, marker="o", size=4.0, label=None, yerr=None):
        x = np.atleast_1d(np.asarray(x, float))
        y = np.atleast_1d(np.asarray(y, float))
        if yerr is not None:
            err = np.atleast_1d(np.asarray(yerr, float))
            self._track(np.r_[x, x], np.r_[y - err, y + err])
        else:
            err = None
            self._track(x, y)
        self.items.append(("points", x, y, color, marker, size, err))
        self._legend(label, "point", color)

    def scatter(self, x, y, *, color=_BLUE, size=2.2, alpha=0.55, label=None):
        """Many small dots as one SVG path (about 13 bytes a point; decimate first)."""
        x = np.atleast_1d(np.asarray(x, float))
        y = np.atleast_1d(np.asarray(y, float))
        self._track(x, y)
        self.items.append(("scatter", x, y, color, size, alpha))
        self._legend(label, "point", color)

    def hline(self, y, *, color=_GREY, dash="5,3", width=1.0, label=None):
        if y is None or not math.isfinite(y):
            return
        self._track([], [y])
        self.items.append(("hline", float(y), color, dash, width))
        self._legend(label, "line", color, dash)

    def vline(self, x, *, color=_GREY, dash="5,3", width=1.0, label=None):
        if x is None or not math.isfinite(x):
            return
        self._track([x], [])
        self.items.append(("vline", float(x), color, dash, width))
        self._legend(label, "line", color, dash)

    def vspan(self, x0, x1, *, color=_RED, alpha=0.15, label=None):
        self.items.append(("vspan", float(x0), float(x1), color, alpha))
        self._legend(label, "band", color, alpha=alpha)

    def text(self, x, y, s, *, color=_GREY, anchor="middle", dy=-5.0):
        self.items.append(("text", float(x), float(y), str(s), color, anchor, dy))

    def note(self, s):
        """Text in the middle of an empty plot ("no samples")."""
        self.notes.append(str(s))

    # ---- scales
    def _limits(self, vals, log, lim):
        if lim is not None:
            return lim
        v = np.concatenate(vals) if vals else np.zeros(0)
        v = v[np.isfinite(v)]
        if log:
            v = v[v > 0]
        if v.size == 0:
            return (1.0, 10.0) if log else (0.0, 1.0)
        lo, hi = float(v.min()), float(v.max())
        if log:
            if hi <= lo:
                lo, hi = lo / 2, hi * 2
            return lo, hi
        if hi <= lo:
            pad = abs(lo) * 0.1 or 1.0
            return lo - pad, hi + pad
        pad = 0.04 * (hi - lo)
        return lo - pad, hi + pad

    def svg(self, name: str) -> str:
        """The plot as an inline ``<svg>`` element (viewBox only: CSS sizes it)."""
        pfx = re.sub(r"[^A-Za-z0-9_-]", "_", name)
        fs = 11.0
        rows = self._legend_rows(fs)
        fr = self._frame(rows, fs)
        left, top, pw, ph = fr.left, fr.top, fr.pw, fr.ph
        out = [f'<svg xmlns="http://www.w3.org/2000/svg" viewBox="0 0 {_r1(self.w)} {_r1(self.h)}" '
               f'class="hc-fig" data-figure="{escape(name)}" role="img" '
               f'preserveAspectRatio="xMidYMid meet" font-family="{_FONT}" font-size="{_r1(fs)}">',
               f'<defs><clipPath id="{pfx}-clip"><rect x="{_r1(left)}" y="{_r1(top)}" '
               f'width="{_r1(pw)}" height="{_r1(ph)}"/></clipPath></defs>',
               f'<rect x="0" y="0" width="{_r1(self.w)}" height="{_r1(self.h)}" fill="#fff"/>']
        out.append(self._svg_grid(fr))
        out.append(self._svg_data(fr, pfx))
        out.extend(self._svg_annotations(fr))
        out.extend(self._svg_axes(fr))
        out.extend(self._svg_legend(fr, rows))
        out.append("</svg>")
        return "".join(out)

    def _legend_rows(self, fs):
        """The legend entries broken into rows that fit above the plot: rows of (entry, width)."""
        # legend rows above the plot
        rows, cur, cur_w, max_w = [], [], 0.0, self.w - 70
        for item in self.legend:
            iw = 26 + 0.58 * fs * len(item[0]) + 12
            if cur and cur_w + iw > max_w:
                rows.append(cur)
                cur, cur_w = [], 0.0
            cur.append((item, iw))
            cur_w += iw
        if cur:
            rows.append(cur)
        return rows

    def _frame(self, rows, fs) -> _Frame:
        """Data limits, the plot area left by the title, legend and tick labels, and the pixel maps."""
        x0, x1 = self._limits(self._x, self.xlog, self.xlim)
        y0, y1 = self._limits(self._y, self.ylog, self.ylim)
        top = 8 + (fs + 6 if self.title else 0) + len(rows) * (fs + 5) + 4
        left, right = 58.0, 10.0
        cat_lines = max((len(_wrap_label(c)) for c in self.xcats), default=1) if self.xcats else 1
        bottom = 38.0 + (cat_lines - 1) * (fs + 1)
        pw, ph = self.w - left - right, self.h - top - bottom

        def fx(v):
            v = np.asarray(v, float)
            if self.xlog:
                with np.errstate(divide="ignore", invalid="ignore"):
                    return left + (np.log10(v) - math.log10(x0)) / (math.log10(x1) - math.log10(x0)) * pw
            return left + (v - x0) / (x1 - x0) * pw

        def fy(v):
            v = np.asarray(v, float)
            if self.ylog:
                with np.errstate(divide="ignore", invalid="ignore"):
                    return top + ph - (np.log10(v) - math.log10(y0)) / (math.log10(y1) - math.log10(y0)) * ph
            return top + ph - (v - y0) / (y1 - y0) * ph

        return _Frame(x0, x1, y0, y1, left, top, pw, ph, fs, fx, fy)

    def _svg_grid(self, fr: _Frame) -> str:
        """Grid lines and tick labels of both axes, as one ``<g>``."""
        x0, x1, y0, y1, left, top, pw, ph, fs, fx, fy = fr
        # grid and ticks
        if self.xcats is not None:
            xt = [(float(i), lab) for i, lab in enumerate(self.xcats)]
        elif self.xticks is not None:
            xt = [(float(v), _fmt_tick(float(v))) for v in self.xticks]
        else:
            xt = [(v, _fmt_tick(v)) for v in (_svg_log_ticks(x0, x1) if self.xlog else _lin_ticks(x0, x1, 6))]
        yt = [(v, _fmt_tick(v)) for v in (_svg_log_ticks(y0, y1) if self.ylog else _lin_ticks(y0, y1, 5))]
        g = []
        for v, lab in xt:
            px = float(fx(v))
            if left - 0.5 <= px <= left + pw + 0.5:
                g.append(f'<path d="M{_r1(px)} {_r1(top)}V{_r1(top + ph)}" stroke="#e3e3e3"/>')
                lines = _wrap_label(lab) if self.xcats is not None else [lab]
                spans = "".join(f'<tspan x="{_r1(px)}" dy="{0 if j == 0 else _r1(fs + 1)}">'
                                f"{escape(t)}</tspan>" for j, t in enumerate(lines))
                g.append(f'<text x="{_r1(px)}" y="{_r1(top + ph + fs + 3)}" text-anchor="middle">'
                         f"{spans}</text>")
        for v, lab in yt:
            py = float(fy(v))
            if top - 0.5 <= py <= top + ph + 0.5:
                g.append(f'<path d="M{_r1(left)} {_r1(py)}H{_r1(left + pw)}" stroke="#e3e3e3"/>')
                g.append(f'<text x="{_r1(left - 4)}" y="{_r1(py + fs * 0.35)}" text-anchor="end">'
                         f"{escape(lab)}</text>")
        return '<g stroke-width="0.7">' + "".join(g) + "</g>"

    def _svg_data(self, fr: _Frame, pfx) -> str:
        """The data items (lines, bands, steps, points, scatter, reference lines, spans), clipped to the plot."""
        x0, x1, y0, y1, left, top, pw, ph, fs, fx, fy = fr
        # data
        d = [f'<g clip-path="url(#{pfx}-clip)" fill="none">']
        for it in self.items:
            kind = it[0]
            if kind == "line":
                _, xs, ys, col, wd, dash = it
                da = f' stroke-dasharray="{dash}"' if dash else ""
                d.append(f'<path d="{_svg_path(fx(xs), fy(ys))}" stroke="{col}" stroke-width="{wd}"{da}/>')
            elif kind == "band":
                _, xs, lo, hi, col, al = it
                px, plo, phi = fx(xs), fy(lo), fy(hi)
                pts = _svg_path(np.r_[px, px[::-1]], np.r_[phi, plo[::-1]])
                if pts:
                    d.append(f'<path d="{pts}Z" fill="{col}" fill-opacity="{al}" stroke="{col}" '
                             f'stroke-width="0.4" stroke-opacity="{al}"/>')
            elif kind == "steps":
                _, e, v, col, edge = it
                xs = np.repeat(fx(e), 2)[1:-1]
                ys = np.repeat(fy(v), 2)
                base = float(fy(max(y0, 0.0) if not self.ylog else y0))
                pts = _svg_path(np.r_[xs[0], xs, xs[-1]], np.r_[base, ys, base])
                d.append(f'<path d="{pts}Z" fill="{col}" stroke="{edge}" stroke-width="0.5"/>')
            elif kind == "points":
                _, xs, ys, col, mk, sz, err = it
                for j, (a, b) in enumerate(zip(fx(xs).tolist(), fy(ys).tolist())):
                    if not (math.isfinite(a) and math.isfinite(b)):
                        continue
                    if err is not None and math.isfinite(err[j]):
                        ya, yb = float(fy(ys[j] - err[j])), float(fy(ys[j] + err[j]))
                        d.append(f'<path d="M{_r1(a)} {_r1(ya)}V{_r1(yb)}M{_r1(a - 5)} {_r1(ya)}h10'
                                 f'M{_r1(a - 5)} {_r1(yb)}h10" stroke="{col}" stroke-width="1.3"/>')
                    if mk == "v":
                        d.append(f'<path d="M{_r1(a - sz)} {_r1(b - sz)}h{_r1(2 * sz)}l{_r1(-sz)} '
                                 f'{_r1(1.7 * sz)}Z" fill="{col}"/>')
                    else:
                        d.append(f'<circle cx="{_r1(a)}" cy="{_r1(b)}" r="{_r1(sz)}" fill="{col}"/>')
            elif kind == "scatter":
                _, xs, ys, col, sz, al = it
                px, py = fx(xs), fy(ys)
                ok = np.isfinite(px) & np.isfinite(py)
                dots = "".join(f"M{_r1(a)} {_r1(b)}h0" for a, b in zip(px[ok].tolist(), py[ok].tolist()))
                if dots:
                    d.append(f'<path d="{dots}" stroke="{col}" stroke-width="{_r1(sz)}" '
                             f'stroke-linecap="round" stroke-opacity="{al}"/>')
            elif kind == "hline":
                _, y, col, dash, wd = it
                py = float(fy(y))
                da = f' stroke-dasharray="{dash}"' if dash else ""
                d.append(f'<path d="M{_r1(left)} {_r1(py)}H{_r1(left + pw)}" stroke="{col}" '
                         f'stroke-width="{wd}"{da}/>')
            elif kind == "vline":
                _, x, col, dash, wd = it
                px = float(fx(x))
                da = f' stroke-dasharray="{dash}"' if dash else ""
                d.append(f'<path d="M{_r1(px)} {_r1(top)}V{_r1(top + ph)}" stroke="{col}" '
                         f'stroke-width="{wd}"{da}/>')
            elif kind == "vspan":
                _, a, b, col, al = it
                pa, pb = float(fx(a)), float(fx(b))
                d.append(f'<rect x="{_r1(min(pa, pb))}" y="{_r1(top)}" width="{_r1(abs(pb - pa))}" '
                         f'height="{_r1(ph)}" fill="{col}" fill-opacity="{al}"/>')
        d.append("</g>")
        return "".join(d)

    def _svg_annotations(self, fr: _Frame) -> list:
        """The text items and the notes, above the data and unclipped."""
        x0, x1, y0, y1, left, top, pw, ph, fs, fx, fy = fr
        out = []
        for it in self.items:  # annotations above the data, unclipped
            if it[0] == "text":
                _, x, y, s, col, anchor, dy = it
                out.append(f'<text x="{_r1(float(fx(x)))}" y="{_r1(float(fy(y)) + dy)}" '
                           f'text-anchor="{anchor}" fill="{col}" font-size="{_r1(fs - 1)}">'
                           f"{escape(s)}</text>")
        for j, s in enumerate(self.notes):
            out.append(f'<text x="{_r1(left + pw / 2)}" y="{_r1(top + ph / 2 + j * (fs + 4))}" '
                       f'text-anchor="middle" fill="{_GREY}">{escape(s)}</text>')
        return out

    def _svg_axes(self, fr: _Frame) -> list:
        """The axis frame and the x and y axis labels."""
        left, top, pw, ph = fr.left, fr.top, fr.pw, fr.ph
        out = []
        # frame and labels
        out.append(f'<path d="M{_r1(left)} {_r1(top)}V{_r1(top + ph)}H{_r1(left + pw)}" '
                   f'stroke="#333" stroke-width="0.8" fill="none"/>')
        out.append(f'<text x="{_r1(left + pw / 2)}" y="{_r1(self.h - 6)}" text-anchor="middle">'
                   f"{escape(self.xlabel)}</text>")
        out.append(f'<text transform="translate(13 {_r1(top + ph / 2)}) rotate(-90)" '
                   f'text-anchor="middle">{escape(self.ylabel)}</text>')
        return out

    def _svg_legend(self, fr: _Frame, rows) -> list:
        """The title and the legend rows above the plot area."""
        left, fs = fr.left, fr.fs
        out = []
        yy = 8 + fs
        if self.title:
            out.append(f'<text x="{_r1(left)}" y="{_r1(yy)}" font-weight="bold" '
                       f'font-size="{_r1(fs + 0.5)}">{escape(self.title)}</text>')
            yy += fs + 6
        for row in rows:
            xx = left
            for (label, kind, col, dash, al), iw in row:
                cy = yy - fs * 0.35
                if kind == "line":
                    da = f' stroke-dasharray="{dash}"' if dash else ""
                    out.append(f'<path d="M{_r1(xx)} {_r1(cy)}h20" stroke="{col}" stroke-width="1.5"{da}/>')
                elif kind == "band":
                    out.append(f'<rect x="{_r1(xx)}" y="{_r1(cy - 4)}" width="20" height="8" '
                               f'fill="{col}" fill-opacity="{al}"/>')
                else:
                    out.append(f'<circle cx="{_r1(xx + 10)}" cy="{_r1(cy)}" r="3.5" fill="{col}"/>')
                out.append(f'<text x="{_r1(xx + 25)}" y="{_r1(yy)}" font-size="{_r1(fs - 0.5)}">'
                           f"{escape(label)}</text>")
                xx += iw
            yy += fs + 5
        return out


def _native(func):
    """Figure functions drawn with :class:`SvgPlot`: keywords ``name`` (salts the ids) and
    ``fmt`` ('svg' only: these figures are written without matplotlib)."""
    import functools

    @functools.wraps(func)
    def wrapper(*args, fmt="svg", name=None, **kw):
        if fmt != "svg":
            raise ValueError(f"{func.__name__} draws SVG only (fmt='svg'), got fmt={fmt!r}")
        plot = func(*args, **kw)
        return plot.svg(name or func.__name__.removesuffix("_figure"))

    return wrapper


def _finite(v):
    return v is not None and isinstance(v, (int, float, np.floating, np.integer)) and math.isfinite(v)


# --------------------------------------------------------------------------- run figures
@_native
def difference_figure(t, x, segments=None, *, units="arcmin", mean=None, bounds=None,
                      title=None, columns: int = 480):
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
    """
    env = envelope(t, x, segments, columns=columns)
    p = SvgPlot(width=_W_WIDE, height=_H_WIDE, ylabel=f"tested − reference, {units}",
                title=title)
    if env:
        t0 = env[0]["t0"]
        scale, tu = _time_axis(env[-1]["t1"] - t0)
        for i, s in enumerate(env):
            tc = (s["tc"] - t0) / scale
            p.band(tc, s["lo"], s["hi"], color=_BLUE, alpha=0.35,
                   label="min–max per pixel column" if i == 0 else None)
            p.line(tc, s["mean"], color="#0b2545", width=0.7, label="column mean" if i == 0 else None)
        for i, (s0, s1) in enumerate(zip(env[:-1], env[1:])):
            p.vspan((s0["t1"] - t0) / scale, (s1["t0"] - t0) / scale, color=_RED, alpha=0.15,
                    label="gap" if i == 0 else None)
        p.xlabel = f"time since start, {tu}"
        p.xlim = (0.0, (env[-1]["t1"] - t0) / scale or 1.0)
    else:
        p.note("no samples")
    if _finite(mean):
        p.hline(mean, color=_ORANGE, dash=None, label=f"mean {mean:.3g}")
    if bounds is not None and len(bounds) == 2 and all(_finite(b) for b in bounds):
        for j, b in enumerate(bounds):
            p.hline(b, color=_RED, label="bounds (17)" if j == 0 else None)
    return p


def conv_uniform_normal_pdf(x, sigma, sigma_ref):
    """Density of a uniform (sd `sigma`) plus an independent normal (sd `sigma_ref`) error. (16)

    p(x) = [F0((x + sqrt3 sigma)/sigma_ref) - F0((x - sqrt3 sigma)/sigma_ref)] / (2 sqrt3 sigma)
    """
    ndtr = special.ndtr
    x = np.asarray(x, dtype=float)
    d = math.sqrt(3.0) * sigma
    # (16)
    return (ndtr((x + d) / sigma_ref) - ndtr((x - d) / sigma_ref)) / (2.0 * d)


def _normal_pdf(x, sd):
    return np.exp(-0.5 * (np.asarray(x, float) / sd) ** 2) / (sd * math.sqrt(2.0 * math.pi))


@_native
def histogram_figure(x, *, units="arcmin", sigma=None, sigma_ref=None, bins: int = 81,
                     title=None):
    """Histogram of x - mean with the fitted models.

    Drawn: the normal with the series' sd (model (2)) and, when sigma~ and sigma_ref are given,
    the tested-uniform (+) reference-normal density (16) (model (2a)).
    """
    x = np.asarray(x, dtype=float)
    x = x[np.isfinite(x)]
    p = SvgPlot(xlabel=f"x − mean, {units}", ylabel=f"density, 1/{units}", title=title)
    if x.size < 2:
        p.note("too few samples")
        return p
    c = x - x.mean()
    sd = c.std(ddof=1)
    lim = max(4.5 * sd, np.quantile(np.abs(c), 0.999)) if sd > 0 else 1.0
    edges = np.linspace(-lim, lim, bins + 1)
    h, _ = np.histogram(c, bins=edges)
    w = edges[1] - edges[0]
    p.steps(edges, h / (c.size * w), label=f"x − mean (n = {c.size})")
    g = np.linspace(-lim, lim, 200)
    if sd > 0:
        p.line(g, _normal_pdf(g, sd), color=_BLUE, label=f"normal, sd {sd:.3g} (2)")
    if _finite(sigma) and _finite(sigma_ref) and sigma > 0 and sigma_ref > 0:
        p.line(g, conv_uniform_normal_pdf(g, sigma, sigma_ref), color=_ORANGE, dash="5,3",
               label="uniform ⊕ normal (16)")
    p.xlim = (-lim, lim)
    p.ylim = (0.0, max(float(np.max(h / (c.size * w))), float(_normal_pdf(0.0, sd)) if sd > 0
                       else 0.0) * 1.08 or 1.0)
    return p


@_native
def allan_figure(taus, adev, *, units="arcmin", title=None):
    """Allan deviation of the difference series (log-log) with a white-noise slope guide."""
    taus = np.asarray(taus if taus is not None else [], dtype=float)
    adev = np.asarray(adev if adev is not None else [], dtype=float)
    ok = np.isfinite(taus) & np.isfinite(adev) & (taus > 0) & (adev > 0)
    taus, adev = taus[ok], adev[ok]
    p = SvgPlot(xlog=True, ylog=True, xlabel="averaging time τ, s",
                ylabel=f"Allan deviation, {units}", title=title)
    if taus.size == 0:
        p.xlog = p.ylog = False
        p.note("Allan deviation not available")
        return p
    p.line(taus, adev, color=_BLUE, label="ADEV")
    p.points(taus, adev, color=_BLUE, size=2.2)
    p.line(taus, adev[0] * np.sqrt(taus[0] / taus), color=_GREY, dash="2,2",
           label="white noise, τ^−1/2")
    if taus[-1] >= SCHULER_PERIOD_S / 4:
        p.vline(SCHULER_PERIOD_S / 2, color=_PURPLE, label="Schuler / 2")
    return p


# --------------------------------------------------------------------------- standards' figures
#: Points drawn at most in a scatter of the pairs (every k-th pair plus the extremes of x).
SCATTER_POINTS = 2000


def decimate_indices(x, max_points: int = SCATTER_POINTS):
    """Indices of at most ``max_points`` (+2) evenly spaced samples of `x`, its finite minimum
    and maximum always among them (so no extreme value is lost from a scatter).

    >>> decimate_indices(np.arange(10.0), 4).tolist()
    [0, 3, 6, 9]
    """
    x = np.asarray(x, dtype=float)
    n = x.size
    if n <= max_points:
        return np.arange(n)
    idx = np.unique(np.linspace(0, n - 1, max_points).round().astype(np.int64))
    ok = np.isfinite(x)
    if ok.any():
        j = np.flatnonzero(ok)
        idx = np.union1d(idx, [j[np.argmin(x[ok])], j[np.argmax(x[ok])]])
    return idx


def _fitted_curve(coefficients, psi_deg):
    """The heading-dependence curve A + B sin psi + C cos psi + D sin 2psi + E cos 2psi, from its
    one home (:meth:`headcheck.standards.HeadingDependence.at`)."""
    from .standards import HeadingDependence

    c = {k: float(coefficients[k]) for k in "ABCDE"}
    hd = HeadingDependence(c, {}, math.nan, math.nan, math.nan, math.nan, math.nan, 0, 0)
    return hd.at(psi_deg)


@_native
def heading_dependence_figure(heading_deg, x_deg, coefficients=None, *, max_points=SCATTER_POINTS,
                              title=None):
    """The difference (deg) against the reference heading (deg), with the fitted curve.

    Parameters
    ----------
    heading_deg, x_deg : array_like
        Reference heading and difference tested - reference at the pairs, deg.
    coefficients : dict, optional
        ``{"A": v, ..., "E": v}`` (values, or ``{"value": v}`` dicts as in results.json): the
        curve x = A + B sin psi + C cos psi + D sin 2psi + E cos 2psi is drawn when all are given.
    max_points : int
        Pairs drawn at most (:func:`decimate_indices`).
    """
    h = np.mod(np.asarray(heading_deg, dtype=float), 360.0)
    x = np.asarray(x_deg, dtype=float)
    p = SvgPlot(width=_W_SMALL, height=_H_SMALL, xlabel="reference heading, deg",
                ylabel="tested − reference, deg", title=title)
    m = min(h.size, x.size)
    h, x = h[:m], x[:m]
    if m == 0:
        p.note("no pairs")
        return p
    idx = decimate_indices(x, max_points)
    shown = "every pair" if idx.size >= m else f"{idx.size} of {m} pairs"
    p.scatter(h[idx], x[idx], color=_BLUE, label=f"pairs ({shown})")
    coefs = {}
    for k in "ABCDE":
        v = (coefficients or {}).get(k)
        v = v.get("value") if isinstance(v, dict) else v
        if _finite(v):
            coefs[k] = v
    if len(coefs) == 5:
        g = np.linspace(0.0, 360.0, 181)
        p.line(g, _fitted_curve(coefs, g), color=_ORANGE, width=1.8,
               label="A + B sin ψ + C cos ψ + D sin 2ψ + E cos 2ψ")
    p.xlim = (0.0, 360.0)
    p.xticks = [0.0, 90.0, 180.0, 270.0, 360.0]
    return p


@_native
def rate_figure(rate_deg_s, x_deg, *, edges=None, max_points=SCATTER_POINTS, rate_source=None,
                title=None):
    """The difference (deg) against the rate of turn (deg/s) at the pairs.

    ``edges``: the follow-up bins' rate limits (deg/s), drawn as dotted lines at +-edge where
    they fall inside the rates seen.
    """
    r = np.asarray(rate_deg_s, dtype=float)
    x = np.asarray(x_deg, dtype=float)
    m = min(r.size, x.size)
    r, x = r[:m], x[:m]
    src = f" ({rate_source})" if rate_source else ""
    p = SvgPlot(width=_W_SMALL, height=_H_SMALL, xlabel=f"rate of turn{src}, deg/s",
                ylabel="tested − reference, deg", title=title)
    ok = np.isfinite(r) & np.isfinite(x)
    if not ok.any():
        p.note("no rate of turn at the pairs")
        return p
    r, x = r[ok], x[ok]
    idx = decimate_indices(x, max_points)
    shown = "every pair" if idx.size >= r.size else f"{idx.size} of {r.size} pairs"
    p.scatter(r[idx], x[idx], color=_BLUE, label=f"pairs ({shown})")
    lo, hi = float(r.min()), float(r.max())
    first = True
    for e in edges or ():
        if not _finite(e) or e <= 0:
            continue
        for v in (-e, e):
            if lo <= v <= hi:
                p.vline(v, color=_GREY, dash="2,2", label="follow-up bin limits" if first else None)
                first = False
    return p


# --------------------------------------------------------------------------- campaign figures
@_native
def runs_sigma_figure(runs, *, sigma_max=None, units="arcmin", K: float = 3.0):
    """Per run: sigma~ +- K sd(sigma~) against sigma_max; an undefined sigma~ as an upper bound.

    Parameters
    ----------
    runs : list of dict
        results.json runs (keys used: name, sigma, sigma_sd, sigma_upper, verdict).
    """
    n = len(runs)
    p = SvgPlot(ylabel=f"σ̃ ± {K:g} sd, {units}", title="σ̃ per run, criterion (5''')")
    tops = [0.0]
    for i, r in enumerate(runs):
        col = _VERDICT_COLOUR.get(r.get("verdict"), _GREY)
        s, sd = r.get("sigma"), r.get("sigma_sd")
        if _finite(s):
            err = K * sd if _finite(sd) else 0.0
            p.points([i], [s], color=col, yerr=[err], size=4.5)
            tops.append(s + err)
        elif _finite(r.get("sigma_upper")):
            u = r["sigma_upper"]
            p.points([i], [u], color=col, marker="v", size=6)
            p.line([i, i], [0.0, u], color=col, width=1.0, dash="3,2")
            p.text(i, u, "upper bound", color=col)
            tops.append(u)
        else:
            p.text(i, 0.0, "—", color=_GREY, dy=-4)
    if _finite(sigma_max):
        p.hline(sigma_max, color=_RED, dash="6,3", width=1.2, label=f"σ_max = {sigma_max:g}")
        tops.append(sigma_max)
    names = [str(r.get("name", f"run {i + 1}")) for i, r in enumerate(runs)]
    p.xcats = names if n <= 6 else [str(i + 1) for i in range(n)]
    p.xlabel = "run" if n <= 6 else "run number"
    p.xlim = (-0.6, max(n, 1) - 0.4)
    p.ylim = (0.0, max(tops) * 1.15 or 1.0)
    return p


@_native
def risk_figure(n, k, *, M: float = 1.0, mu=None, n_eff=None, title=None):
    """Supplier's risk alpha(mu) (7) and consumer's risk beta(mu) (9) at this n and k.

    The paper's normal approximation is drawn solid, the exact chi^2 risk (model (2), beyond
    the paper) dotted, and, when `n_eff` is given, the risks at the effective n dashed.
    `mu` = sigma_max / sigma~ of the campaign is marked.
    """
    from . import risk

    p = SvgPlot(ylog=True, xlabel="μ = σ_max / σ", ylabel="risk",
                title=title or (f"Risks at n = {n:.3g}, k = {k:.3g}" if _finite(n) and _finite(k)
                                else None))
    if not (_finite(n) and _finite(k) and n > 1 and k > 0):
        p.ylog = False
        p.note("risks not available")
        return p
    # span: where the paper's alpha falls to 1e-6 at this n (sqrt(n) k^2 (mu^2-1)/(2(k^2+1)) ~ 3.5)
    n_lo = min(n, n_eff) if _finite(n_eff) else n
    dmu2 = 2 * 3.5 * 2 * (k**2 + 1) / (math.sqrt(n_lo) * k**2)
    mu_hi = min(3.0, math.sqrt(1 + dmu2))
    mu_lo = max(0.3, math.sqrt(max(1 - dmu2, 0.09)))
    if _finite(mu):
        mu_hi, mu_lo = max(mu_hi, min(mu * 1.05, 3.0)), min(mu_lo, max(mu * 0.95, 0.3))
    ma = np.linspace(1.0, mu_hi, 120)
    mb = np.linspace(mu_lo, 1.0, 120)
    floor = 1e-6
    clip = lambda v: np.clip(np.asarray(v, float), floor * 0.5, 1.0)  # noqa: E731
    p.line(ma, clip(risk.alpha_paper(n, k, ma)), color=_BLUE, label="α, supplier (7)")
    p.line(mb, clip(risk.beta_paper(n, k, mb, M)), color=_RED, label="β, consumer (9)")
    p.line(ma, clip(risk.alpha_exact(n, k, ma)), color=_BLUE, dash="2,2", label="exact χ²")
    p.line(mb, clip(risk.beta_exact(n, k, mb, M)), color=_RED, dash="2,2")
    if _finite(n_eff) and 1 < n_eff < n:
        p.line(ma, clip(risk.alpha_paper(n_eff, k, ma)), color=_BLUE, width=0.9, dash="6,3",
               label=f"at n_eff = {n_eff:.3g}")
        p.line(mb, clip(risk.beta_paper(n_eff, k, mb, M)), color=_RED, width=0.9, dash="6,3")
    if _finite(mu):
        p.vline(mu, color=_PURPLE, dash=None, label="campaign μ")
    p.ylim = (floor, 1.0)
    p.xlim = (mu_lo, mu_hi)
    return p


@_native
def eps_figure(n, k, eps_ref, *, n_eff=None, eps=None, threshold=None, title=None, model="2"):
    """Relative accuracy eps(k) from (12') (:func:`headcheck.plan.eps`) at this n and eps_ref,
    the campaign point marked.

    `eps` is the campaign's eps (from (12)), `threshold` = |sigma_max / sigma~ - 1| / K, the
    largest eps that still decides (the result's ``eps_decision.threshold``).
    """
    p = SvgPlot(xlog=True, ylog=True, xlabel="k = σ / σ_ref", ylabel="ε = sd(σ̃) / σ̃",
                title=title or f"Relative accuracy, ε_ref = {(eps_ref or 0.0):g}")
    if not (_finite(n) and n > 1):
        p.xlog = p.ylog = False
        p.note("ε not available")
        return p
    from .plan import eps as eps_of

    kk = np.geomspace(0.5, 10.0, 120)
    er = eps_ref or 0.0
    p.line(kk, eps_of(kk, er, n, model), color=_BLUE, label=f"(12'), n = {n:.3g}")
    if _finite(n_eff) and 1 < n_eff < n:
        p.line(kk, eps_of(kk, er, n_eff, model), color=_BLUE, width=0.9, dash="6,3",
               label=f"n_eff = {n_eff:.3g}")
    if er > 0:
        p.line(kk, er / kk**2, color=_GREY, dash="2,2", label="limit n → ∞ (13)")
    if _finite(threshold) and threshold > 0:
        p.hline(threshold, color=_GREEN, dash="6,2,2,2", label="decision threshold")
    if _finite(k) and _finite(eps) and eps > 0:
        p.points([k], [eps], color=_PURPLE, size=4.5, label="campaign")
    p.xlim = (0.5, 10.0)
    return p


# --------------------------------------------------------------------------- planning figures
#: Width of one panel of a planning figure, inches (plus PLAN_MARGIN_IN for the y label).
PLAN_PANEL_IN, PLAN_MARGIN_IN = 3.3, 0.9
#: Lowest risk drawn on a log axis.
RISK_FLOOR = 1e-6


def plan_figure_width(n_panels: int) -> float:
    """Width (inches) of a planning figure with `n_panels` panels: one scale for all."""
    return PLAN_PANEL_IN * max(int(n_panels), 1) + PLAN_MARGIN_IN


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
    from matplotlib.lines import Line2D

    d = fd.to_dict() if hasattr(fd, "to_dict") else fd
    panels = d["panels"]
    n_series = max((sum(1 for s in p["series"] if s.get("params", {}).get("kind") != "exact")
                    for p in panels), default=1)
    # the same scale for every figure: PLAN_PANEL_IN per panel (the page sizes them alike)
    fig = _new_figure(plan_figure_width(len(panels)), 3.0 + 0.16 * math.ceil(n_series / 3))
    axes = fig.subplots(1, len(panels), squeeze=False, sharey=True)[0]
    colours = [_BLUE, _ORANGE, _GREEN, _RED, _PURPLE, _GREY, "#000000", "#b7950b"]
    risk = any(w in d["y_name"] for w in ("alpha", "beta"))
    handles, labels, has_exact = [], [], False
    y_min_pos = math.inf
    for j, (ax, p) in enumerate(zip(axes, panels)):
        x = np.asarray(p["x"], dtype=float)
        slot = {}
        for s in p["series"]:
            kind = s.get("params", {}).get("kind")
            group = s["label"].replace(" exact", "").replace(" (7)", "").replace(" (9)", "")
            c = slot.setdefault(group, colours[len(slot) % len(colours)])
            y = np.array([np.nan if v is None else v for v in s["y"]], dtype=float)
            pos = y[np.isfinite(y) & (y > 0)]
            if pos.size:
                y_min_pos = min(y_min_pos, float(pos.min()))
            if kind == "exact":
                has_exact = True
                ax.plot(x, y, ":", color=c, linewidth=1.2)
            else:
                (h,) = ax.plot(x, y, "-", color=c, linewidth=1.3)
                if j == 0:
                    handles.append(h)
                    labels.append(mpl_text(s["label"]))
        if d.get("x_log"):
            ax.set_xscale("log")
            _log_ticks(ax.xaxis, x)
        if d.get("y_log"):
            ax.set_yscale("log")
        if vline is not None:
            ax.axvline(vline[0], color="black", linewidth=0.8, linestyle="--")
        if marker is not None and all(v is not None and np.isfinite(v) for v in marker[:2]):
            (h,) = ax.plot([marker[0]], [marker[1]], "o", color="black", markersize=5)
            if j == 0:
                handles.append(h)
                labels.append(mpl_text(marker[2]))
        ax.set_title(mpl_text(p["title"]), loc="left")
        ax.set_xlabel(mpl_text(d["x_name"]).replace("sigma_ref", "σ_ref").replace("sigma", "σ")
                      .replace("eps_ref", "ε_ref"))
    if d.get("y_log") and risk:  # risks below 1e-6 are zero for any purpose: no axis to 1e-96
        axes[0].set_ylim(max(RISK_FLOOR, min(y_min_pos, 1e-2)), 1.5)
    axes[0].set_ylabel(mpl_text(d["y_name"]).replace("eps", "ε").replace("alpha", "α")
                       .replace("beta", "β"))
    if has_exact:
        handles.append(Line2D([], [], color=_GREY, linestyle=":", linewidth=1.2))
        labels.append("dotted: exact χ²")
    # one legend for all panels, outside the axes: it never covers a curve
    fig.legend(handles, labels, loc="outside lower center",
               ncols=max(1, min(2 * len(panels), len(labels))), fontsize=7)
    return fig
