"""Figures: decimation keeps every extreme, the densities are right, SVG is inline-ready."""

import math
import xml.etree.ElementTree as ET

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import integrate, stats

from headcheck import figures as F


def _parse_svg(svg):
    assert svg.startswith("<svg") and "<?xml" not in svg and "<!DOCTYPE" not in svg
    return ET.fromstring(svg)  # well-formed XML


@settings(max_examples=40, deadline=None)
@given(n=st.integers(2, 400), columns=st.integers(1, 50), seed=st.integers(0, 2**31))
def test_envelope_matches_a_naive_binning(n, columns, seed):
    rng = np.random.default_rng(seed)
    t = np.cumsum(rng.uniform(0.01, 1.0, n))
    x = rng.normal(size=n)
    env = F.envelope(t, x, [(0, n)], columns=columns)
    assert len(env) == 1
    e = env[0]
    # naive: the column of each sample, then min/max over each non-empty column
    width = (t[-1] - t[0]) / columns
    col = np.minimum(((t - t[0]) / width).astype(int), columns - 1)
    cols = np.unique(col)
    assert np.array_equal(e["lo"], [x[col == c].min() for c in cols])
    assert np.array_equal(e["hi"], [x[col == c].max() for c in cols])
    assert e["count"].sum() == n
    assert np.allclose(e["mean"], [x[col == c].mean() for c in cols])


def test_envelope_breaks_at_gaps():
    t = np.r_[np.arange(0, 100, 0.1), np.arange(160, 260, 0.1)]
    x = np.sin(t)
    auto = F.envelope(t, x, None, columns=100)
    assert len(auto) == 2 and auto[0]["t1"] < 100 < 160 <= auto[1]["t0"]
    by_index = F.envelope(t, x, [(0, 1000), (1000, 2000)], columns=100)
    by_time = F.envelope(t, x, [(0.0, 100.0), (160.0, 260.0)], columns=100)
    for a, b, c in zip(auto, by_index, by_time):
        assert np.array_equal(a["lo"], b["lo"]) and np.array_equal(b["hi"], c["hi"])


@pytest.mark.parametrize("sigma,sigma_ref", [(1.0, 0.5), (1.5, 0.6), (0.3, 1.0)])
def test_uniform_normal_density_is_the_convolution(sigma, sigma_ref):
    # independent: numerical convolution of scipy's uniform and normal densities
    d = math.sqrt(3) * sigma
    x = np.linspace(-4 * d, 4 * d, 9)
    conv = [integrate.quad(lambda u: stats.uniform.pdf(u, -d, 2 * d) * stats.norm.pdf(xi - u, 0, sigma_ref),
                           -d, d)[0] for xi in x]
    assert np.allclose(F.conv_uniform_normal_pdf(x, sigma, sigma_ref), conv, atol=1e-10)
    total, _ = integrate.quad(lambda u: float(F.conv_uniform_normal_pdf(u, sigma, sigma_ref)), -np.inf, np.inf)
    assert abs(total - 1) < 1e-8


@pytest.mark.parametrize("k,eps_ref,n,paper", [
    (1.0, 0.3, 1e6, 0.3000), (1.0, 0.001, 1e6, 0.001732), (1.5, 0.001, 1e6, 0.001114),
    (3.0, 0.3, 1e6, 0.03334), (3.0, 0.001, 1e6, 0.0007935), (1.5, 0.3, 100, 0.17),
])
def test_eps_theory_reproduces_table_2(k, eps_ref, n, paper):
    digits = len(str(paper).split(".")[1].lstrip("0")) if paper < 1 else 4
    assert float(F.eps_theory(n, k, eps_ref)) == pytest.approx(paper, rel=0.6 * 10 ** (1 - digits))


def _series(rng, n=20000):
    t = np.arange(n) * 0.1
    keep = (t < 600) | (t > 660)
    return t[keep], rng.normal(2.0, 1.3, keep.sum())


def test_every_figure_is_wellformed_svg_and_png(rng=np.random.default_rng(3)):
    t, x = _series(rng)
    runs = [{"name": "a", "sigma": 1.4, "sigma_sd": 0.05, "verdict": "pass"},
            {"name": "b", "sigma": None, "sigma_upper": 0.7, "verdict": "undecided"},
            {"name": "c"}]
    svgs = {
        "diff": F.difference_figure(t, x, None, mean=2.0, bounds=(-2.0, 6.0), name="d"),
        "hist": F.histogram_figure(x, sigma=1.2, sigma_ref=0.6, name="h"),
        "allan": F.allan_figure([0.1, 1, 10], [1.0, 0.4, 0.2], name="a"),
        "runs": F.runs_sigma_figure(runs, sigma_max=2.0, name="r"),
        "risk": F.risk_figure(20000, 2.3, mu=1.4, n_eff=300, name="k"),
        "eps": F.eps_figure(20000, 2.3, 0.05, n_eff=300, eps=0.02, threshold=0.13, name="e"),
    }
    ids = []
    for key, svg in svgs.items():
        root = _parse_svg(svg)
        assert root.get("viewBox") and root.get("width") is None  # sized by CSS
        ids += [el.get("id") for el in root.iter() if el.get("id")]
    assert len(ids) == len(set(ids))  # inline SVGs never share an element id
    png = F.histogram_figure(x, fmt="png")
    assert png.startswith("data:image/png;base64,iVBOR")


def test_difference_figure_is_decimated():
    # 1e6 samples must not give 1e6 path vertices: the drawing is O(columns)
    t = np.arange(1_000_000) * 0.01
    x = np.random.default_rng(1).normal(size=t.size)
    svg = F.difference_figure(t, x, None, columns=500)
    assert len(svg) < 200_000


def test_degenerate_inputs_do_not_crash():
    for svg in (F.difference_figure([], [], None), F.histogram_figure([1.0]),
                F.allan_figure(None, None), F.runs_sigma_figure([], sigma_max=None),
                F.risk_figure(None, None), F.eps_figure(None, None, None)):
        _parse_svg(svg)


def test_user_text_is_escaped_and_dollar_safe():
    runs = [{"name": "<script>alert(1)</script>", "sigma": 1.0, "sigma_sd": 0.1},
            {"name": "cost $5 and $x^$", "sigma": 1.1, "sigma_sd": 0.1}]
    svg = F.runs_sigma_figure(runs, sigma_max=2.0)  # '$' must not start mathtext (it raises)
    root = _parse_svg(svg)
    assert "<script" not in svg and not any(el.tag.endswith("script") for el in root.iter())
    text = "".join(root.itertext())
    assert "<script>alert(1)" in text and "cost $5 and $x^$" in text


def test_plan_figure_from_plan_figure_data():
    plan = pytest.importorskip("headcheck.plan")
    for name in plan.FIGURES:
        fd = plan.figure_data(name)
        root = _parse_svg(F.plan_figure(fd, marker=(2.0, 0.01, "plan"), vline=(2.0, "k"),
                                        name=f"p{name}"))
        # every curve of every panel is drawn: one <path> per series at least
        n_series = sum(len(p.series) for p in fd.panels)
        assert len([el for el in root.iter() if el.tag.endswith("path")]) >= n_series
