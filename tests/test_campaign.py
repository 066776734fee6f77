"""Campaign files: validation with one-line errors naming the key; the pipeline on real and synthetic data."""
import json
import math
from pathlib import Path

import numpy as np
import pytest

from headcheck import campaign, cli
from headcheck.errors import HeadcheckError, InputError

GOOD = """
title = "T"
units = "arcmin"
variant = 2
[reference]
sigma_ref = 0.6
eps_ref = 0.05
[norm]
sigma_max = 2.0
[[runs]]
name = "A"
tested = "a.csv"
reference = {path = "r.nmea", format = "nmea"}
"""


def _write(tmp_path, text, name="c.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_good_campaign_is_read(tmp_path):
    cfg = campaign.load_campaign(_write(tmp_path, GOOD))
    assert cfg.units == "arcmin" and cfg.variant == 2 and cfg.sigma_max == 2.0
    assert cfg.reference.var_sigma_ref2 == pytest.approx(4 * 0.05**2 * 0.6**4)
    r = cfg.runs[0]
    assert r.tested.path == tmp_path / "a.csv" and r.reference.format == "nmea"


@pytest.mark.parametrize("change, fragment", [
    (("variant = 2", "variant = 4"), "'variant' must be 1, 2 or 3"),
    (("units = \"arcmin\"", "units = \"furlong\""), "'units' must be one of"),
    (("eps_ref = 0.05", "eps_ref = 0.05\nfoo = 1"), "unknown key 'reference.foo'"),
    (("title = \"T\"", "title = \"T\"\ncolour = 3"), "unknown key 'colour'"),
    (("sigma_max = 2.0", "sigma_max = -2.0"), "'norm.sigma_max' must be positive"),
    (("sigma_max = 2.0", "sigma_max = \"two\""), "'norm.sigma_max' must be a number"),
    (("eps_ref = 0.05", "eps_ref = 0.05\nn_cal = 100"), "exactly one of"),
    (("tested = \"a.csv\"", ""), "'runs[0].tested' is missing"),
    (("format = \"nmea\"", "format = \"nmea\", colour = 1"), "unknown key 'runs[0].reference.colour'"),
    (("variant = 2", "variant = 2\n[align]\noffset = \"sometimes\""), "offset must be auto, none"),
])
def test_bad_campaign_names_the_key(tmp_path, change, fragment):
    p = _write(tmp_path, GOOD.replace(*change))
    with pytest.raises(InputError) as e:
        campaign.load_campaign(p)
    msg = str(e.value)
    assert fragment in msg and str(p) in msg and "\n" not in msg


def test_bad_toml_and_missing_file(tmp_path, capsys):
    p = _write(tmp_path, "units = ")
    with pytest.raises(InputError, match="not valid TOML"):
        campaign.load_campaign(p)
    code = cli.main(["analyze", str(tmp_path / "nope.toml")])
    err = capsys.readouterr().err
    assert code == 2 and "no such campaign file" in err and err.count("\n") == 1


def test_cli_units_must_agree_with_the_file(tmp_path):
    cfg = campaign.load_campaign(_write(tmp_path, GOOD))
    with pytest.raises(HeadcheckError, match="differs from the campaign file"):
        campaign.override(cfg, units="deg")
    assert campaign.override(cfg, variant=3).variant == 3


# ------------------------------------------------------------------ the pipeline on real data
SHARED = Path(__file__).resolve().parents[2] / "shared" / "data" / "openrvdas-SKQ201822S"
needs_shared = pytest.mark.skipif(not SHARED.is_dir(), reason=f"real data not found at {SHARED}")
G1, G2 = SHARED / "SKQ201822S_gyro_1-2018-12-06", SHARED / "SKQ201822S_gyro_2-2018-12-06"
SP = SHARED / "SKQ201822S_ins_seapath_position-2018-12-06"


def _stdlib_hdt(path):
    """Independent parse: (t, heading) of $--HDT lines with a valid checksum."""
    from datetime import datetime
    from functools import reduce

    out = []
    for line in path.read_text().splitlines():
        stamp, _, sentence = line.partition(" ")
        body, _, cs = sentence[1:].partition("*")
        if body[2:5] != "HDT" or reduce(lambda a, c: a ^ ord(c), body, 0) != int(cs, 16):
            continue
        t = datetime.fromisoformat(stamp.replace("Z", "+00:00")).timestamp()
        out.append((t, float(body.split(",")[1])))
    return out


@needs_shared
def test_real_gyro_pair_numbers_equal_an_independent_computation(capsys):
    code = cli.main(["analyze", "--run", "gyros", "--tested", str(G1), "--reference", str(G2),
                     "--sigma-ref", "0.3", "--eps-ref", "0.1", "--sigma-max", "1.0", "--units", "arcmin",
                     "--json"])
    d = json.loads(capsys.readouterr().out)
    assert code == 0
    r = d["runs"][0]
    a, b = _stdlib_hdt(G1), _stdlib_hdt(G2)
    # nearest-in-time pairing, done here by brute force over a sorted list
    tb = [t for t, _ in b]
    x = []
    for t, h in a:
        j = min(range(max(0, bisect_left(tb, t) - 1), min(len(tb), bisect_left(tb, t) + 1)),
                key=lambda k: abs(tb[k] - t))
        if abs(tb[j] - t) <= 0.25:
            dx = (h - b[j][1] + 180) % 360 - 180
            if 0 < j < len(b) - 1:  # stamp-mismatch compensation with the reference's rate
                w = ((b[j + 1][1] - b[j - 1][1] + 180) % 360 - 180) / (tb[j + 1] - tb[j - 1])
                dx -= w * (t - tb[j])
            x.append(dx * 60)
    x = np.array(x)
    assert r["n"] == x.size == 2000
    assert r["mean"] == pytest.approx(x.mean(), rel=1e-9)
    assert r["var"] == pytest.approx(x.var(ddof=1), rel=1e-9)
    assert r["sigma"] == pytest.approx(math.sqrt(x.var(ddof=1) - 0.09), rel=1e-9)  # (10)
    # the JSON keys users' scripts rely on
    for k in ("name", "n", "mean", "var", "sigma", "sigma_sd", "eps", "bounds", "variance_decision",
              "verdict", "time_offset_s", "gaps", "rejected", "n_eff", "sigma_sd_iid", "periodic",
              "stationarity", "warnings"):
        assert k in r
    assert set(r["rejected"]) == {"tested", "reference"}
    for k in ("bounds", "verdict", "homogeneity", "recommended_variant"):
        assert k in d["campaign"]
    # every tested sample is used or counted
    assert r["n"] + sum(r["rejected"]["tested"].values()) == 2000
    # correlated 2 Hz samples: the correlation-aware sd is larger than the paper's iid one
    assert r["sigma_sd"] > r["sigma_sd_iid"]


from bisect import bisect_left  # noqa: E402


TRIPLE = """
title = "Sikuliaq"
units = "arcmin"
[reference]
sigma_ref = 0.5
eps_ref = 0.2
[norm]
sigma_max = 1.0
[align]
offset = "auto"
[[runs]]
name = "SKQ"
channels = [{{name = "g1", path = "{g1}"}}, {{name = "g2", path = "{g2}"}},
            {{name = "sp", path = "{sp}", reference = true}}]
"""


@needs_shared
def test_real_triple_hat_and_pairwise_runs_agree(tmp_path):
    p = _write(tmp_path, TRIPLE.format(g1=G1, g2=G2, sp=SP))
    res = campaign.analyze_campaign(p)
    d = res.to_dict()
    assert [r["name"] for r in d["runs"]] == ["SKQ: g1 vs sp", "SKQ: g2 vs sp"]
    h = d["hat"][0]
    assert h["reference"] == "sp" and set(h["offsets_s"]) == {"g1", "g2"}
    V = {(q["a"], q["b"]): q["v"] for q in h["result"]["pairs"]}
    # the hat pairs on the Seapath's stamps after the same clock offsets as the two-channel runs:
    # its V(g, sp) is the two-channel runs' D~_x, computed by another code path (the two differ
    # only at the edges of the overlap: at most one pair, ~0.2 % of D~_x at n = 500)
    assert abs(h["result"]["n"] - d["runs"][0]["n"]) <= 1
    assert V[("g1", "sp")] == pytest.approx(d["runs"][0]["var"], rel=0.01)
    assert V[("g2", "sp")] == pytest.approx(d["runs"][1]["var"], rel=0.01)
    # three-cornered hat, Grubbs: s_A^2 = (V_AB + V_AC - V_BC) / 2
    s2 = {c["name"]: c["var"] for c in h["result"]["channels"]}
    assert s2["g1"] == pytest.approx((V[("g1", "g2")] + V[("g1", "sp")] - V[("g2", "sp")]) / 2, rel=1e-9)
    assert s2["sp"] == pytest.approx((V[("g1", "sp")] + V[("g2", "sp")] - V[("g1", "g2")]) / 2, rel=1e-9)
    # a negative variance is reported as such, never clipped to 0
    for c in h["result"]["channels"]:
        assert (c["sigma"] is None) == (c["var"] <= 0)
    # the prior on the reference pulls its variance towards sigma_ref^2
    sp_hat = next(c for c in h["result"]["channels"] if c["name"] == "sp")["var"]
    sp_pri = next(c for c in h["result_with_prior"]["channels"] if c["name"] == "sp")["var"]
    assert abs(sp_pri - 0.25) < abs(sp_hat - 0.25)


# ------------------------------------------------------------------ synthetic difference series
def _difference_files(tmp_path, sigmas, sigma_ref, n, rng, means=None):
    files = []
    for i, s in enumerate(sigmas):
        x = rng.normal(0, s, n) - rng.normal(0, sigma_ref, n) + (means[i] if means else 0.0)
        f = tmp_path / f"x{i}.csv"
        t = np.arange(n) * 0.1
        f.write_text("t,x\n" + "\n".join(f"{a:.1f},{b:.6f}" for a, b in zip(t, x / 60)))  # deg
        files.append(f)
    return files


def test_difference_runs_recover_sigma_within_its_sd(tmp_path, capsys):
    rng = np.random.default_rng(4)
    files = _difference_files(tmp_path, [1.0, 1.0, 1.0], 0.5, 20000, rng)
    args = ["analyze", "--sigma-ref", "0.5", "--eps-ref", "0.02", "--sigma-max", "1.2", "--units", "arcmin",
            "--json"]
    for i, f in enumerate(files):
        args += ["--run", f"R{i}", "--difference", str(f)]
    assert cli.main(args) == 0
    d = json.loads(capsys.readouterr().out)
    assert len(d["runs"]) == 3
    for r in d["runs"]:
        assert abs(r["sigma"] - 1.0) < 4 * r["sigma_sd"]  # white noise: 4 sd, rounding to 1e-6 deg is tiny
        assert r["n_eff"] == pytest.approx(20000, rel=0.15)
        assert r["verdict"] == "pass"
    assert d["campaign"]["verdict"] == "pass"
    assert d["campaign"]["recommended_variant"] == 2
    assert d["campaign"]["pooled"]["n"] == 60000


def test_a_step_in_the_mean_between_runs_recommends_variant_3(tmp_path):
    rng = np.random.default_rng(8)
    files = _difference_files(tmp_path, [1.0, 1.0], 0.5, 5000, rng, means=[0.0, 0.5])
    runs = [campaign.RunSpec(f"R{i}", difference=campaign.FileSpec(f)) for i, f in enumerate(files)]
    from headcheck.reference import Reference

    cfg = campaign.CampaignConfig(runs=tuple(runs), reference=Reference.from_eps_ref(0.5, 0.02),
                                  sigma_max=1.5, units="arcmin", variant=2)
    res = campaign.analyze_campaign(cfg)
    d = res.to_dict()
    assert d["campaign"]["recommended_variant"] == 3
    assert any("variant 3" in w for w in d["campaign"]["warnings"])
    # variant 3: the campaign's bounds are the widest of the runs'
    lo = min(r["bounds"][0] for r in d["runs"])
    hi = max(r["bounds"][1] for r in d["runs"])
    assert d["campaign"]["bounds"] == pytest.approx([lo, hi])
    # notebook use: tables and frames
    assert res.to_frame().shape[0] == 2
    f = res.runs[0].series_frame()
    assert f.shape[0] == 5000 and set(f.columns) == {"t", "x", "segment"}
    assert "<table" in res._repr_html_() and "R0" in res._repr_html_()


def test_iid_option_restores_the_papers_uncertainty(tmp_path):
    rng = np.random.default_rng(3)
    n = 20000
    # AR(1) difference series with rho = 0.95: correlated samples
    e = rng.normal(0, 1, n)
    x = np.empty(n)
    x[0] = e[0]
    for i in range(1, n):
        x[i] = 0.95 * x[i - 1] + math.sqrt(1 - 0.95**2) * e[i]
    f = tmp_path / "ar.csv"
    f.write_text("x\n" + "\n".join(f"{v / 60:.8f}" for v in x))
    from headcheck.reference import Reference

    ref = Reference.from_eps_ref(0.5, 0.01)
    base = dict(runs=(campaign.RunSpec("AR", difference=campaign.FileSpec(f)),), reference=ref,
                sigma_max=1.0, units="arcmin")
    auto = campaign.analyze_campaign(campaign.CampaignConfig(**base)).runs[0]
    iid = campaign.analyze_campaign(campaign.CampaignConfig(**base, correlation="iid")).runs[0]
    # iid: the paper's (12) with (11); correlation-aware: n_eff ~ n (1 - rho^2) / (1 + rho^2) for a variance
    assert iid.estimate.sigma_sd == pytest.approx(iid.estimate.sigma_sd_iid)
    ratio = (auto.estimate.var_dx / auto.estimate.var_dx_iid)
    assert ratio == pytest.approx((1 + 0.95**2) / (1 - 0.95**2), rel=0.35)
    assert any("no time column" in w for w in auto.warnings)


def test_report_written_once_then_refused(tmp_path, capsys):
    rng = np.random.default_rng(1)
    (f,) = _difference_files(tmp_path, [1.0], 0.5, 2000, rng)
    args = ["analyze", "--difference", str(f), "--sigma-ref", "0.5", "--eps-ref", "0.1", "--sigma-max", "2",
            "--units", "arcmin", "--out", str(tmp_path / "out"), "--quiet"]
    assert cli.main(args) == 0
    first = (tmp_path / "out" / "results.json").read_text()
    assert json.loads(first)["runs"][0]["n"] == 2000
    capsys.readouterr()
    assert cli.main(args) == 2
    err = capsys.readouterr().err
    assert "already exists" in err and "--force" in err and err.count("\n") == 1
    assert (tmp_path / "out" / "results.json").read_text() == first
    assert cli.main(args + ["--force"]) == 0


def test_the_bias_norm_enters_the_campaign_verdict(tmp_path):
    rng = np.random.default_rng(6)
    files = _difference_files(tmp_path, [1.0, 1.0], 0.5, 5000, rng, means=[0.0, 3.0])
    from headcheck.reference import Reference

    runs = tuple(campaign.RunSpec(f"R{i}", difference=campaign.FileSpec(f)) for i, f in enumerate(files))
    base = dict(runs=runs, reference=Reference.from_eps_ref(0.5, 0.02), sigma_max=1.5, units="arcmin", variant=3)
    free = campaign.analyze_campaign(campaign.CampaignConfig(**base)).to_dict()
    assert free["campaign"]["verdict"] == "pass"
    d = campaign.analyze_campaign(campaign.CampaignConfig(**base, bias_max=1.0)).to_dict()
    # |a| = 3 arcmin +- ~0.01 against a 1 arcmin norm: the second run fails on its bias
    assert [r["bias_decision"]["decision"] for r in d["runs"]] == ["pass", "fail"]
    assert d["campaign"]["verdict"] == "fail"
    assert any("bias norm" in w for w in d["campaign"]["warnings"])
