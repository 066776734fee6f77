"""The HTML report: its numbers are results.json's, user text is escaped, files are safe.

The numbers are checked mechanically: every element with ``data-key`` is parsed with the
standard library's html.parser and compared with the value at that path in results.json, to
half a unit in the last printed digit (the printed precision). Two results are checked: the
real pipeline on the bundled demo campaign (when campaign.analyze_campaign exists) and a
hand-built dict with nulls, missing keys and hostile names.
"""

import json
import math
import re
import shutil
import subprocess
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest

from headcheck import report
from headcheck.errors import HeadcheckError

EVIL = "<script>alert(1)</script>"


# --------------------------------------------------------------------------- helpers
class _Keyed(HTMLParser):
    """Collect (data-key, text) of every element carrying data-key (they do not nest)."""

    def __init__(self):
        super().__init__(convert_charrefs=True)
        self.items, self._open, self._depth = [], None, 0
        self.body = {}

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "body":
            self.body = a
        if self._open is not None:
            self._depth += 1
        elif "data-key" in a:
            self._open, self._depth, self._buf = a["data-key"], 0, []

    def handle_endtag(self, tag):
        if self._open is None:
            return
        if self._depth == 0:
            self.items.append((self._open, "".join(self._buf).strip()))
            self._open = None
        else:
            self._depth -= 1

    def handle_data(self, data):
        if self._open is not None:
            self._buf.append(data)


def keyed(html):
    p = _Keyed()
    p.feed(html)
    return p.items, p.body


_MISSING = object()


def lookup(d, key):
    cur = d
    for part in key.split("."):
        if isinstance(cur, dict) and part in cur:
            cur = cur[part]
        elif isinstance(cur, list) and part.isdigit() and int(part) < len(cur):
            cur = cur[int(part)]
        else:
            return _MISSING
    return cur


def half_ulp(printed):
    """Half a unit in the last printed digit of a decimal string (0 for an integer)."""
    m = re.fullmatch(r"-?(\d+)(?:\.(\d+))?(?:e([+-]\d+))?", printed)
    assert m, f"not a number: {printed!r}"
    decimals = len(m.group(2) or "")
    exp = int(m.group(3) or 0)
    return 0.5 * 10.0 ** (exp - decimals)


def check_against(html, d):
    """Every data-key element equals results.json; returns the keys seen."""
    items, _ = keyed(html)
    seen = set()
    for key, text in items:
        v = lookup(d, key)
        seen.add(key)
        if text == "—":
            assert v is _MISSING or v is None or v == "" or (isinstance(v, float) and math.isnan(v)), (key, v)
            continue
        assert v is not _MISSING, f"{key} printed as {text!r} but absent from results.json"
        if isinstance(v, bool):
            assert text == ("yes" if v else "no"), (key, text, v)
        elif isinstance(v, int):
            assert text == str(v), (key, text, v)  # counts print exactly
        elif isinstance(v, float):
            # floats to the printed precision
            x = float(text)
            tol = half_ulp(text) * (1 + 1e-9) + 1e-300
            assert abs(x - v) <= tol, f"{key}: printed {text}, results.json {v!r}"
        else:
            assert text == str(v), (key, text, v)
    return seen


def fake_result(names=("Run 1", "Run 2", "Run 3"), rng=None):
    """A hand-built results dict (+ series) covering every branch: pass/undecided/fail,
    undefined sigma, a gap, nulls and a missing key."""
    rng = rng or np.random.default_rng(7)
    runs, series = [], {}
    for i, name in enumerate(names):
        t = np.arange(0, 1800 + 600 * i, 0.5)
        x = 2 + 1.2 * np.sin(2 * np.pi * t / 5064 + i) + rng.normal(0, 1.3, t.size)
        segs, gaps = [(0, t.size)], []
        if i == 2:
            segs = [(0, 1000), (1100, t.size)]
            gaps = [{"start_s": float(t[999]), "end_s": float(t[1100]),
                     "duration_s": float(t[1100] - t[999]), "samples_lost": 100}]
        n = int(t.size)
        var = float(x.var(ddof=1))
        defined = i != 1
        runs.append({
            "name": name, "files": {"tested": f"{name}_tested.csv", "reference": f"{name}_ref.nmea"},
            "n": n, "mean": float(x.mean()), "var": var,
            "sigma": math.sqrt(var - 0.36) if defined else None,
            "sigma_upper": 0.9 * math.sqrt(var),
            "sigma_sd": 0.1234567 if defined else None, "sigma_sd_iid": 0.00612345 if defined else None,
            "eps": 0.08512345 if defined else None,
            "bounds": [float(x.mean()) - 4.321987, float(x.mean()) + 4.321987],
            "variance_decision": {"decision": ["accept", "undecided", "reject"][i], "D_x": var,
                                  "accept_limit": 4.36, "reject_limit": 4.36, "reason": "D~x vs limits"},
            "direct_decision": {"decision": ["pass", "undecided", "fail"][i], "upper": 1.87654321,
                                "lower": 1.1234, "reason": "sigma~ +- 3 sd vs sigma_max"},
            "verdict": ["pass", "undecided", "fail"][i],
            "time_offset_s": [0.0012345, 0.2001234, None][i], "time_offset_sd_s": 1.23456e-4,
            "gaps": gaps, "rejected": {"tested": {"bad_checksum": i}, "reference": {}},
            "n_eff": 812.3456 + i,
            "periodic": [{"period_s": 5064.0, "amplitude": 1.1876543, "n_periods": 0.71234, "label": "Schuler"}],
            "stationarity": {"p_value": 0.0123456, "stationary": False},
            "law": {"excess_kurtosis": -0.0123456, "suggested": "normal"},
            "allan": {"taus": [0.5, 5.0, 50.0, 500.0], "adev": [1.3, 0.45, 0.25, 0.4]},
            "warnings": ["samples are correlated"] if i == 0 else [],
            "extra_value": 3.14159265,
        })
        series[name] = (t, x, segs)
    if len(runs) > 1:
        del runs[1]["n_eff"]  # a missing key renders as a dash
    d = {
        "headcheck_version": "0.1.0", "title": "Fake campaign", "units": "arcmin",
        "inputs": {"reference": {"sigma_ref": 0.6, "sigma_ref_max": 0.6, "var_sigma_ref2": 0.001296,
                                 "eps_ref": 0.05, "n_cal": None},
                   "norm": {"sigma_max": 2.0, "bias_max": None}, "variant": 2, "tested_model": "normal",
                   "reference_model": "normal", "P": 0.997, "M": 1.0, "align": {"offset": "auto"}},
        "runs": runs,
        "campaign": {"bounds": [-2.4567891, 6.5432109], "verdict": "fail", "worst_run": names[-1],
                     "homogeneity": {"p_means": 0.3456789, "means_equal": True},
                     "recommended_variant": 2, "n_total": sum(r["n"] for r in runs)},
    }
    return d, series


def _pipeline_available():
    try:
        from headcheck import campaign
    except ImportError:
        return None
    return campaign if hasattr(campaign, "analyze_campaign") else None


# --------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def real(tmp_path_factory):
    """The bundled demo campaign through the real pipeline, written with write_report."""
    campaign = _pipeline_available()
    if campaign is None:
        pytest.skip("campaign.analyze_campaign not available yet")
    from headcheck import demo

    base = tmp_path_factory.mktemp("real")
    toml = demo.write_demo_campaign(base / "data", rng=np.random.default_rng(5))
    result = campaign.analyze_campaign(toml)
    out = base / "out"
    report.write_report(result, out)
    return result, out


@pytest.fixture(scope="module")
def fake(tmp_path_factory):
    d, series = fake_result(names=("Run 1", EVIL, 'cost $5 & "quotes"'))
    out = tmp_path_factory.mktemp("fake")
    report.write_report(d, out, series=series)
    return d, out


# --------------------------------------------------------------------------- tests
def test_real_report_numbers_equal_results_json(real):
    result, out = real
    html = (out / "report.html").read_text(encoding="utf-8")
    d = json.loads((out / "results.json").read_text())
    assert d == json.loads(json.dumps(report._clean(result.to_dict())))
    seen = check_against(html, d)
    for i, r in enumerate(d["runs"]):
        for k in ("name", "n", "mean", "var", "sigma_sd", "sigma_sd_iid", "eps", "bounds.0",
                  "bounds.1", "verdict", "variance_decision.decision", "direct_decision.decision",
                  "time_offset_s", "n_eff"):
            assert f"runs.{i}.{k}" in seen, k
        assert (f"runs.{i}.sigma" in seen) or (f"runs.{i}.sigma_upper" in seen)
    for k in ("campaign.bounds.0", "campaign.bounds.1", "campaign.verdict", "inputs.norm.sigma_max",
              "inputs.reference.sigma_ref", "inputs.P", "units", "headcheck_version"):
        assert k in seen, k
    # the figures: 3 for the campaign, and difference, histogram (and Allan when present) per run
    _, body = keyed(html)
    assert int(body["data-figures-expected"]) >= 3 + 2 * len(d["runs"])


def test_fake_report_numbers_nulls_and_missing_keys(fake):
    d, out = fake
    html = (out / "report.html").read_text(encoding="utf-8")
    seen = check_against(html, json.loads((out / "results.json").read_text()))
    assert "runs.1.sigma_upper" in seen and "runs.1.n_eff" in seen  # missing -> "—", checked
    assert "runs.0.extra_value" in seen  # unknown keys are shown, not hidden
    assert "inputs.norm.bias_max" in seen


@pytest.mark.parametrize("d", [{}, {"runs": [{}]}, {"runs": [{"name": None, "bounds": None,
                                                              "rejected": None, "gaps": None}],
                                                     "campaign": None, "inputs": None}])
def test_empty_and_null_results_render(d):
    html = report.render_report(d)
    items, _ = keyed(html)
    assert items and all(text == "—" or key in ("runs.0.name",) or text for key, text in items)
    assert "—" in html


def test_hostile_names_are_escaped(fake):
    d, out = fake
    html = (out / "report.html").read_text(encoding="utf-8")
    assert EVIL not in html
    assert "&lt;script&gt;alert(1)&lt;/script&gt;" in html
    assert html.count("<script") == 1  # only the report's own figure-count script
    items, _ = keyed(html)
    assert ("runs.1.name", EVIL) in items  # ...and it reads back as the user wrote it
    assert ("runs.2.name", 'cost $5 & "quotes"') in items


def test_overwrite_refused_without_force(tmp_path):
    d, _ = fake_result(names=("A",))
    report.write_report(d, tmp_path)
    before = (tmp_path / "report.html").read_bytes()
    with pytest.raises(HeadcheckError) as e:
        report.write_report(d, tmp_path)
    msg = str(e.value)
    assert "report.html" in msg and "--force" in msg and "\n" not in msg
    assert (tmp_path / "report.html").read_bytes() == before
    (tmp_path / "report.html").unlink()  # results.json alone also blocks
    with pytest.raises(HeadcheckError, match="results.json.*--force"):
        report.write_report(d, tmp_path)
    d["title"] = "Second title"
    report.write_report(d, tmp_path, force=True)
    assert "Second title" in (tmp_path / "report.html").read_text(encoding="utf-8")
    assert json.loads((tmp_path / "results.json").read_text())["title"] == "Second title"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["report.html", "results.json"]  # no temp


def test_failed_render_leaves_no_files(tmp_path):
    class Broken:
        def to_dict(self):
            raise RuntimeError("boom")

    with pytest.raises(RuntimeError):
        report.write_report(Broken(), tmp_path / "o")
    assert not (tmp_path / "o").exists() or not any((tmp_path / "o").iterdir())


def test_fmt_number_precision():
    for v in (1.23456789, -0.000123456, 12345.678, 6.02e23, 1e-9 * 3.3333333):
        s = report.fmt_number(v)
        assert abs(float(s) - v) <= half_ulp(s) * (1 + 1e-12)
        assert abs(float(s) - v) <= 5e-5 * abs(v)  # 5 significant digits
    assert report.fmt_number(2.0) == "2" and report.fmt_number(float("nan")) == "—"


def test_to_html_table_escapes_and_keys():
    html = report.to_html_table({"a": 1.5, "b": {"c": EVIL}, "l": [1, None]}, key_prefix="x")
    assert EVIL not in html and "&lt;script&gt;" in html
    items, _ = keyed(html)
    assert ("x.a", "1.5") in items and ("x.b.c", EVIL) in items and ("x.l.1", "—") in items
    assert report.to_html_table({}) == "—"


def _chromium():
    for name in ("chromium", "chromium-browser", "google-chrome"):
        p = shutil.which(name)
        if p:
            return p
    return None


def _headless(path, profile):
    cmd = [_chromium(), "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
           "--no-first-run", "--disable-background-networking", "--disable-component-update",
           "--disable-sync", f"--user-data-dir={profile}", "--enable-logging=stderr", "--v=0",
           "--virtual-time-budget=3000", "--dump-dom", Path(path).resolve().as_uri()]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    console = [ln for ln in p.stderr.splitlines() if "CONSOLE" in ln]
    return p.stdout, console


@pytest.mark.skipif(_chromium() is None, reason="no chromium binary (apt-get install chromium)")
def test_report_renders_in_headless_chromium(real, fake, tmp_path):
    # control: a page with a console error proves the capture works in this chromium
    ctl = tmp_path / "control.html"
    ctl.write_text("<html><body><script>console.error('control-marker')</script></body></html>")
    _, console = _headless(ctl, tmp_path / "p0")
    assert any("control-marker" in ln for ln in console)
    for _, out in (real, fake):
        dom, console = _headless(out / "report.html", tmp_path / "p1")
        _, body = keyed(dom)
        assert int(body["data-figures-expected"]) > 0
        assert body.get("data-figures-rendered") == body["data-figures-expected"]
        assert console == [], console
        assert "<svg" in dom and EVIL not in dom


def test_plan_page(tmp_path):
    pytest.importorskip("headcheck.plan")
    from headcheck import plan

    page = report.write_plan(tmp_path, k=2.4, eps_ref=0.05, n=54000, mu=1.35)
    names = {p.name for p in tmp_path.iterdir()}
    for fig in ("eps_k", "eps_eps_ref", "alpha_k", "beta_k"):
        assert {f"{fig}.png", f"{fig}.svg"} <= names
        assert (tmp_path / f"{fig}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    html = page.read_text(encoding="utf-8")
    ans = report.plan_answers(k=2.4, eps_ref=0.05, n=54000, mu=1.35)
    check_against(html, ans)
    # the answers answer the question: plugging them back into (12') meets the target
    t = ans["target_eps"]
    assert t == pytest.approx(0.35 / 3)
    assert float(plan.eps(2.4, 0.05, ans["n_for_eps"]["n"])) <= t
    assert float(plan.eps(2.4, ans["eps_ref_for_eps"], 54000)) == pytest.approx(t, rel=1e-9)
    with pytest.raises(HeadcheckError, match="--force"):
        report.write_plan(tmp_path, k=2.4, eps_ref=0.05, n=54000)
    if _chromium():
        dom, console = _headless(page, tmp_path / "prof")
        _, body = keyed(dom)
        assert body.get("data-figures-rendered") == body["data-figures-expected"] != "0"
        assert console == [], console
