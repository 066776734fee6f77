"""Campaign files: validation with one-line errors naming the key; the pipeline on real and synthetic data."""
import json
import math
from pathlib import Path

import numpy as np
import pytest

from headcheck import _cliargs, campaign, cli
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
    (("variant = 2", "variant = 4"), "'variant' must be one of 1, 2, 3"),
    (("units = \"arcmin\"", "units = \"furlong\""), "'units' must be one of"),
    (("eps_ref = 0.05", "eps_ref = 0.05\nfoo = 1"), "unknown key 'reference.foo'"),
    (("title = \"T\"", "title = \"T\"\ncolour = 3"), "unknown key 'colour'"),
    (("sigma_max = 2.0", "sigma_max = -2.0"), "'norm.sigma_max' must be positive"),
    (("sigma_max = 2.0", "sigma_max = \"two\""), "'norm.sigma_max' must be a number"),
    (("eps_ref = 0.05", "eps_ref = 0.05\nn_cal = 100"), "exactly one of"),
    (("tested = \"a.csv\"", ""), "'runs[0].tested' is missing"),
    (("format = \"nmea\"", "format = \"nmea\", colour = 1"), "unknown key 'runs[0].reference.colour'"),
    (("variant = 2", "variant = 2\n[align]\noffset = \"sometimes\""), "'align.offset' must be auto, none"),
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
        _cliargs.override(cfg, units="deg")
    assert _cliargs.override(cfg, variant=3).variant == 3


# ------------------------------------------------------------------ the pipeline on real data
def _skq_files(skq):
    return (skq / "SKQ201822S_gyro_1-2018-12-06", skq / "SKQ201822S_gyro_2-2018-12-06",
            skq / "SKQ201822S_ins_seapath_position-2018-12-06")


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


def test_real_gyro_pair_numbers_equal_an_independent_computation(capsys, skq):
    G1, G2, _ = _skq_files(skq)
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


def test_real_triple_hat_and_pairwise_runs_agree(tmp_path, skq):
    G1, G2, SP = _skq_files(skq)
    p = _write(tmp_path, TRIPLE.format(g1=G1, g2=G2, sp=SP))
    res = campaign.analyze_campaign(p)
    d = res.to_dict()
    assert [r["name"] for r in d["runs"]] == ["SKQ: g1 vs sp", "SKQ: g2 vs sp"]
    h = d["hat"][0]
    assert h["reference"] == "sp" and set(h["offsets_s"]) == {"g1", "g2"}
    # one sign convention (channel clock minus reference clock, s) in the hat and in the runs
    assert h["offsets_s"]["g1"] == pytest.approx(d["runs"][0]["time_offset_s"], abs=3 * d["runs"][0]["time_offset_sd_s"])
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
    """Difference series x = tested - reference in arcmin, in CSV files without a unit."""
    files = []
    for i, s in enumerate(sigmas):
        x = rng.normal(0, s, n) - rng.normal(0, sigma_ref, n) + (means[i] if means else 0.0)
        f = tmp_path / f"x{i}.csv"
        t = np.arange(n) * 0.1
        f.write_text("t,x\n" + "\n".join(f"{a:.1f},{b:.5f}" for a, b in zip(t, x)))  # arcmin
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
        assert abs(r["sigma"] - 1.0) < 4 * r["sigma_sd"]  # white noise: 4 sd, rounding to 1e-5 arcmin is tiny
        # white noise: tau = 1; Sokal's variance of a windowed tau (window 5 tau) is 2 (2 * 5 + 1) / n
        # tau^2, so n_eff = n / tau~ is within 4 of its relative sd (0.13) of n
        assert r["n_eff"] == pytest.approx(20000, rel=4 * math.sqrt(2 * (2 * 5 + 1) / 20000))
        assert r["verdict"] == "pass"
    assert d["campaign"]["verdict"] == "pass"
    assert d["campaign"]["recommended_variant"] == 2
    assert d["campaign"]["pooled"]["n"] == 60000


def test_a_step_in_the_mean_between_runs_recommends_variant_3(tmp_path):
    rng = np.random.default_rng(8)
    files = _difference_files(tmp_path, [1.0, 1.0], 0.5, 5000, rng, means=[0.0, 0.5])
    runs = [campaign.RunSpec(f"R{i}", difference=campaign.FileSpec(f, {"unit": "arcmin"})) for i, f in enumerate(files)]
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
    assert f.shape[0] == 5000 and set(f.columns) == {"t_s", f"x_{res.config.units}", "segment"}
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
    f.write_text("x\n" + "\n".join(f"{v:.6f}" for v in x))  # arcmin (the campaign's units)
    from headcheck.reference import Reference

    ref = Reference.from_eps_ref(0.5, 0.01)
    base = dict(runs=(campaign.RunSpec("AR", difference=campaign.FileSpec(f)),), reference=ref,
                sigma_max=1.0, units="arcmin")
    auto = campaign.analyze_campaign(campaign.CampaignConfig(**base)).runs[0]
    iid = campaign.analyze_campaign(campaign.CampaignConfig(**base, correlation="iid")).runs[0]
    # iid: the paper's (12) with (11); correlation-aware: n_eff ~ n (1 - rho^2) / (1 + rho^2) for a variance
    assert iid.estimate.sigma_sd == pytest.approx(iid.estimate.sigma_sd_iid)
    ratio = (auto.estimate.var_dx / auto.estimate.var_dx_iid)
    tau = (1 + 0.95**2) / (1 - 0.95**2)  # the true ratio: sum over lags of rho^(2|k|)
    # Sokal: an integrated autocorrelation time summed over a window W = c tau (c = 5) has
    # relative variance 2 (2W + 1) / n; 3 sd of it (0.42 at n = 20000) is the tolerance
    rel_sd = math.sqrt(2 * (2 * 5 * tau + 1) / n)
    assert ratio == pytest.approx(tau, rel=3 * rel_sd)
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

    runs = tuple(campaign.RunSpec(f"R{i}", difference=campaign.FileSpec(f, {"unit": "arcmin"})) for i, f in enumerate(files))
    base = dict(runs=runs, reference=Reference.from_eps_ref(0.5, 0.02), sigma_max=1.5, units="arcmin", variant=3)
    free = campaign.analyze_campaign(campaign.CampaignConfig(**base)).to_dict()
    assert free["campaign"]["verdict"] == "pass"
    d = campaign.analyze_campaign(campaign.CampaignConfig(**base, bias_max=1.0)).to_dict()
    # |a| = 3 arcmin +- ~0.01 against a 1 arcmin norm: the second run fails on its bias
    assert [r["bias_decision"]["decision"] for r in d["runs"]] == ["pass", "fail"]
    assert d["campaign"]["verdict"] == "fail"
    assert any("bias norm" in w for w in d["campaign"]["warnings"])


# ------------------------------------------------------------------ every key's type and range (issue 12)
@pytest.mark.parametrize("change, fragment", [
    (("units = \"arcmin\"", "units = [\"deg\"]"), "'units' must be one of"),
    (("format = \"nmea\"", "format = \"xml\""), "'runs[0].reference.format' must be one of"),
    (("reference = {path = \"r.nmea\", format = \"nmea\"}", "reference = {path = 5}"),
     "'runs[0].reference.path' must be a text string"),
    (("format = \"nmea\"", "sentence = 5"), "'runs[0].reference.sentence' must be a text string"),
    (("format = \"nmea\"", "allow_missing_checksum = \"yes\""),
     "'runs[0].reference.allow_missing_checksum' must be true or false"),
    (("title = \"T\"", "title = {a = 1}"), "'title' must be a text string"),
    (("variant = 2", "variant = 2\n[align]\ncorrection = 5"), "'align.correction' must be a text string"),
    (("sigma_max = 2.0", "sigma_max = 2.0\nbias_max = -1"), "'norm.bias_max' must be positive"),
    (("sigma_max = 2.0", "sigma_max = 1e308"), "'norm.sigma_max' must be positive and at most 10800 arcmin"),
    (("variant = 2", "variant = 2\nP = 1.5"), "'P' must be a number in (0, 1)"),
    (("variant = 2", "variant = 2\nM = 2"), "'M' must be a number in [0, 1]"),
    (("variant = 2", "variant = 2\nstream = 1"), "'stream' must be true or false"),
    (("format = \"nmea\"", "decimal = \";\""), "'runs[0].reference.decimal' must be one of"),
])
def test_bad_types_and_ranges_name_the_key(tmp_path, change, fragment):
    assert change[0] in GOOD
    p = _write(tmp_path, GOOD.replace(*change))
    with pytest.raises(InputError) as e:
        campaign.load_campaign(p)
    assert fragment in str(e.value) and str(p) in str(e.value) and "\n" not in str(e.value)


def test_the_same_rule_on_the_command_line_and_in_the_file(tmp_path, capsys):
    # --bias-max -1 and bias_max = -1: one rule (headcheck.options), the same words
    p = _write(tmp_path, GOOD.replace("sigma_max = 2.0", "sigma_max = 2.0\nbias_max = -1"))
    with pytest.raises(InputError) as e:
        campaign.load_campaign(p)
    code = cli.main(["analyze", "--difference", "x.csv", "--sigma-ref", "0.6", "--eps-ref", "0.05",
                     "--sigma-max", "2", "--bias-max", "-1", "--units", "arcmin"])
    err = capsys.readouterr().err
    assert code == 2
    tail = lambda s: s.split(" must be ", 1)[1]  # noqa: E731
    assert tail(str(e.value)) == tail(err.strip()).replace("-1.0", "-1")


def test_M_zero_is_accepted_in_the_file(tmp_path):
    cfg = campaign.load_campaign(_write(tmp_path, GOOD.replace("variant = 2", "variant = 2\nM = 0")))
    assert cfg.M == 0.0


def test_a_campaign_file_that_is_a_folder_or_unreadable(tmp_path, capsys, monkeypatch):
    d = tmp_path / "c.toml"
    d.mkdir()
    assert cli.main(["analyze", str(d)]) == 2
    err = capsys.readouterr().err
    assert "is a directory" in err and err.count("\n") == 1
    p = _write(tmp_path, GOOD, "u.toml")

    def denied(self, *a, **k):
        raise PermissionError(13, "Permission denied", str(self))

    monkeypatch.setattr(Path, "read_text", denied)  # root reads any file: simulate the refusal
    assert cli.main(["analyze", str(p)]) == 2
    err = capsys.readouterr().err
    assert "cannot read the campaign file: Permission denied" in err and err.count("\n") == 1


# ------------------------------------------------------------------ reader choices pass through (issue 11)
def test_file_specs_carry_the_reader_options_unchanged(tmp_path):
    text = GOOD.replace('tested = "a.csv"', 'tested = {path = "a.csv", time_column = "TIME_GMT", '
                        'date_column = "DATE_GMT", heading_column = "gyro1", time_format = "%Y/%m/%d", '
                        'decimal = ",", unit = "deg"}\nchannel = "gyro 1"\n'
                        'navigation = {path = "nav.csv", lat_column = "lat", speed_column = "sog"}')
    text = text.replace('format = "nmea"', 'format = "nmea", sentence = "PASHR", talker = "IN"')
    cfg = campaign.load_campaign(_write(tmp_path, text))
    r = cfg.runs[0]
    assert r.tested.reader_kwargs() == {"time_column": "TIME_GMT", "date_column": "DATE_GMT",
                                        "heading_column": "gyro1", "time_format": "%Y/%m/%d",
                                        "decimal": ",", "unit": "deg"}
    assert r.reference.reader_kwargs() == {"format": "nmea", "sentence": "PASHR", "talker": "IN"}
    assert r.channel == "gyro 1"
    assert r.navigation.path == tmp_path / "nav.csv"
    assert r.navigation.options == {"lat_column": "lat", "speed_column": "sog"}


def test_one_line_reader_options_reach_the_file_specs():
    import argparse

    args = argparse.Namespace(tested_column="gyro1", reference_column="ins", tested_sentence=None,
                              reference_sentence="PASHR", time_column="t", date_column=None)
    cfg = _cliargs.config_from_args([{"name": "A", "tested": "f.csv", "reference": "f.csv"}],
                                    reference=campaign.Reference.from_eps_ref(0.5, 0.1), sigma_max=1.0,
                                    readers=_cliargs.reader_options(args))
    r = cfg.runs[0]
    assert r.tested.reader_kwargs() == {"heading_column": "gyro1", "time_column": "t"}
    assert r.reference.reader_kwargs() == {"heading_column": "ins", "sentence": "PASHR", "time_column": "t"}


# ------------------------------------------------------------------ channels, not runs (issue 13 part 4)
def test_statistics_are_per_channel_across_runs(tmp_path):
    from headcheck.reference import Reference

    rng = np.random.default_rng(11)
    files = _difference_files(tmp_path, [1.0, 1.0, 1.0, 1.0], 0.5, 4000, rng, means=[0.0, 0.0, 2.0, 2.0])
    spec = lambda i, run, ch: campaign.RunSpec(  # noqa: E731
        f"{run}: {ch}", difference=campaign.FileSpec(files[i], {"unit": "arcmin"}), channel=ch, run=run)
    runs = (spec(0, "day 1", "g1"), spec(1, "day 2", "g1"), spec(2, "day 1", "g2"), spec(3, "day 2", "g2"))
    cfg = campaign.CampaignConfig(runs=runs, reference=Reference.from_eps_ref(0.5, 0.02), sigma_max=1.5,
                                  units="arcmin", variant=2)
    d = campaign.analyze_campaign(cfg).to_dict()
    assert [(r["run"], r["channel"]) for r in d["runs"]] == [("day 1", "g1"), ("day 2", "g1"),
                                                             ("day 1", "g2"), ("day 2", "g2")]
    ch = {c["name"]: c for c in d["campaign"]["channels"]}
    assert set(ch) == {"g1", "g2"} and ch["g1"]["runs"] == ["day 1: g1", "day 2: g1"]
    # g1 has mean 0 and g2 mean 2 arcmin in both of its runs: homogeneous within each channel
    # (mixing the channels would see a 2-arcmin step between "runs", ~ 100 sd of a mean here)
    assert ch["g1"]["recommended_variant"] == 2 and ch["g2"]["recommended_variant"] == 2
    for c in ch.values():
        lo = min(r["bounds"][0] for r in d["runs"] if r["channel"] == c["name"])
        hi = max(r["bounds"][1] for r in d["runs"] if r["channel"] == c["name"])
        assert c["bounds"] == pytest.approx([lo, hi])  # (17) over the channel's own runs
        assert c["sigma"]["source"] == "method" and c["sigma"]["sigma"] == pytest.approx(c["pooled"]["sigma"])
    assert d["campaign"]["homogeneity"] is None  # two channels: no homogeneity across them


def test_alignment_is_a_summary_object_with_the_same_json(tmp_path, skq):
    G1, G2, _ = _skq_files(skq)
    cfg = _cliargs.config_from_args([{"name": "g", "tested": str(G1), "reference": str(G2)}],
                                    reference=campaign.Reference.from_eps_ref(0.3, 0.1), sigma_max=1.0,
                                    units="arcmin")
    res = campaign.analyze_campaign(cfg)
    r = res.runs[0]
    assert isinstance(r.alignment, campaign.AlignmentSummary)
    assert r.alignment.n == r.moments.n and r.to_dict()["alignment"]["n"] == r.moments.n
    assert r.to_dict()["time_offset_s"] == r.alignment.time_offset_s
    src = r.to_dict()["sources"]
    assert set(src) == {"tested", "reference"} and src["tested"]["path"] == str(G1)
    assert r.to_dict()["skipped"].keys() == {"tested", "reference"}
    html = res._repr_html_()
    assert "<table" in html and "g" in html and len(html) < 8000  # a compact table, not a key dump


@pytest.mark.parametrize("units", ["deg", "arcmin"])
def test_the_pairs_moments_are_computed_once_in_degrees(skq, monkeypatch, units):
    """The alignment summary, the run's estimate and the diagnostics share one Moments of the
    series in degrees (in another unit the estimate makes its own, of the scaled series)."""
    from headcheck.stats import moments as M

    G1, G2, _ = _skq_files(skq)
    cfg = _cliargs.config_from_args([{"name": "g", "tested": str(G1), "reference": str(G2)}],
                                    reference=campaign.Reference.from_eps_ref(0.3, 0.1), sigma_max=1.0,
                                    units=units)
    sizes = []
    real = M.Moments.from_array.__func__

    def counting(cls, x):
        sizes.append(np.size(x))
        return real(cls, x)

    monkeypatch.setattr(M.Moments, "from_array", classmethod(counting))
    r = campaign.analyze_campaign(cfg).runs[0]
    assert sizes.count(r.moments.n) == (1 if units == "deg" else 2)


def test_a_difference_file_without_a_unit_is_read_in_the_stated_unit(tmp_path, capsys):
    rng = np.random.default_rng(5)
    x = rng.normal(0.0, 1.0, 3000)  # arcmin
    plain, own = tmp_path / "plain.csv", tmp_path / "own.csv"
    plain.write_text("t,x\n" + "\n".join(f"{i:d},{v:.5f}" for i, v in enumerate(x)))
    own.write_text("t,x_deg\n" + "\n".join(f"{i:d},{v / 60:.8f}" for i, v in enumerate(x)))
    args = ["--sigma-ref", "0.5", "--eps-ref", "0.05", "--sigma-max", "2", "--units", "arcmin", "--json"]
    for f in (plain, own):
        assert cli.main(["analyze", "--difference", str(f)] + args) == 0
        r = json.loads(capsys.readouterr().out)["runs"][0]
        # both hold the same series: mean and variance in arcmin, whatever the file's unit
        assert r["mean"] == pytest.approx(x.mean(), abs=1e-5) and r["var"] == pytest.approx(x.var(ddof=1), rel=1e-5)
        src = r["sources"]["difference"]
        assert (src["unit"], src["unit_source"]) == (("arcmin", "user") if f is plain else ("deg", "file"))
        said = [w for w in r["warnings"] if "states no unit" in w]
        assert bool(said) == (f is plain) and (not said or "read in arcmin" in said[0])


def test_navigation_is_put_on_the_runs_time_base():
    from headcheck.readers.navigation import NavigationSeries

    nt = np.array([0.0, 1.0, 2.0, 3.0, 10.0, 11.0])  # a 7 s hole between 3 and 10
    nav = NavigationSeries(t=nt, lat_deg=np.array([60.0, 60.1, 60.2, 60.3, 61.0, 61.1]),
                           course_deg=np.array([358.0, 359.0, 0.0, 1.0, 5.0, 6.0]), path="nav.nmea")
    t = np.array([0.5, 2.5, 6.0, 10.5, 20.0])
    rn = campaign.RunNavigation.at(nav, t)
    lat, cog = rn.values["lat_deg"], rn.values["course_deg"]
    assert lat[0] == pytest.approx(60.05) and lat[1] == pytest.approx(60.25) and lat[3] == pytest.approx(61.05)
    assert math.isnan(lat[2]) and math.isnan(lat[4])  # inside the hole / beyond the end: not bridged
    assert cog[0] == pytest.approx(358.5) and cog[1] == pytest.approx(0.5)  # across north, not through 180
    d = rn.to_dict()
    assert d["quantities"]["lat_deg"]["n"] == 3 and d["quantities"]["lat_deg"]["unit"]


def test_tested_file_equal_to_reference_file_is_an_undefined_estimate(skq, capsys):
    G1, _, _ = _skq_files(skq)
    code = cli.main(["analyze", "--tested", str(G1), "--reference", str(G1), "--sigma-ref", "0.3",
                     "--eps-ref", "0.1", "--sigma-max", "1.0", "--units", "arcmin", "--json"])
    out, err = capsys.readouterr()
    assert code == 0, err
    r = json.loads(out)["runs"][0]
    # x = 0 exactly: D~_x = 0 <= sigma_ref^2, so (10) is undefined; an upper bound is given, never 0
    assert r["var"] == 0 and r["sigma"] is None and r["sigma_upper"] > 0
    assert any("same file" in w for w in r["warnings"])
    assert r["verdict"] != "pass"


def test_streaming_gives_the_moments_of_the_in_memory_run_and_says_what_it_left_out(skq, capsys):
    G1, G2, _ = _skq_files(skq)
    base = ["analyze", "--tested", str(G1), "--reference", str(G2), "--sigma-ref", "0.3", "--eps-ref", "0.1",
            "--sigma-max", "1.0", "--units", "arcmin", "--json", "--correlation", "iid"]
    assert cli.main(base) == 0
    mem = json.loads(capsys.readouterr().out)["runs"][0]
    assert cli.main(base + ["--stream"]) == 0
    st = json.loads(capsys.readouterr().out)["runs"][0]
    # the same pairs (stream uses align's rules): the same n, mean and variance, to rounding
    assert st["n"] == mem["n"]
    assert st["mean"] == pytest.approx(mem["mean"], rel=1e-9) and st["var"] == pytest.approx(mem["var"], rel=1e-9)
    assert any("left out" in w and "stationarity" in w for w in st["warnings"])
    assert campaign.STREAM_RESERVATION in st["reservations"] and st["n_eff"] is None


def test_real_runs_report_their_sources_and_skipped_lines(skq, capsys):
    from collections import Counter

    G1, G2, _ = _skq_files(skq)
    assert cli.main(["analyze", "--run", "gyros", "--tested", str(G1), "--reference", str(G2), "--sigma-ref",
                     "0.3", "--eps-ref", "0.1", "--sigma-max", "1.0", "--units", "arcmin", "--json"]) == 0
    r = json.loads(capsys.readouterr().out)["runs"][0]
    for role, path in (("tested", G1), ("reference", G2)):
        # independently: the sentence address of every line; the heading sentence is HEHDT
        addr = Counter(line.split(" ", 1)[1][1:].split(",", 1)[0] for line in path.read_text().splitlines())
        src = r["sources"][role]
        assert src["path"] == str(path) and src["lines"] == sum(addr.values())
        assert r["skipped"][role] == {a: c for a, c in addr.items() if a != "HEHDT"} == src["skipped"]
        assert src["lines"] == src["n"] + sum(src["rejected"].values()) + sum(src["skipped"].values())


def test_warnings_that_change_the_verdict_come_first(tmp_path, skq, capsys):
    G1, G2, SP = _skq_files(skq)
    p = _write(tmp_path, TRIPLE.format(g1=G1, g2=G2, sp=SP))
    assert cli.main(["analyze", str(p), "--quiet"]) == 0
    out = capsys.readouterr().out.splitlines()
    first_table = next(i for i, ln in enumerate(out) if ln.startswith("run "))
    top = out[:first_table]
    assert top and all(ln.startswith("!! ") for ln in top)
    assert any("N=3" in ln for ln in top)  # the three-cornered hat's blind spot
    assert cli.main(["analyze", str(p), "--quiet", "--json"]) == 0
    o, err = capsys.readouterr()
    d = json.loads(o)
    assert d["campaign"]["verdict_warnings"] and all(f"warning: {w}" in err for w in d["campaign"]["verdict_warnings"])


def test_tolerance_bounds_beside_the_papers_bounds(tmp_path):
    from headcheck.reference import Reference

    rng = np.random.default_rng(21)
    files = _difference_files(tmp_path, [1.0, 1.0], 0.5, 3000, rng)
    runs = tuple(campaign.RunSpec(f"R{i}", difference=campaign.FileSpec(f, {"unit": "arcmin"}))
                 for i, f in enumerate(files))
    cfg = campaign.CampaignConfig(runs=runs, reference=Reference.from_eps_ref(0.5, 0.02), sigma_max=1.5,
                                  units="arcmin", variant=3, tolerance_confidence=0.9)
    res = campaign.analyze_campaign(cfg)
    c = res.to_dict()["campaign"]
    tb = c["tolerance_bounds"]
    assert tb["content"] == cfg.P and tb["confidence"] == 0.9
    # the method's own function on the runs' estimates gives the channel's tolerance bounds
    from headcheck import method

    ref = method.tolerance_bounds([r.estimate for r in res.runs], content=cfg.P, confidence=0.9)
    assert tb["interval"] == pytest.approx([ref.interval[0], ref.interval[1]])
    # a tolerance interval with content P is wider than the paper's point bounds (17) of the same P
    assert tb["interval"][0] < c["bounds"][0] and tb["interval"][1] > c["bounds"][1]


def test_one_csv_with_two_channels_as_tested_and_reference(tmp_path, capsys):
    rng = np.random.default_rng(9)
    n = 3000
    t = 1717200000.0 + np.arange(n) * 0.5
    truth = (350.0 + 0.02 * np.arange(n)) % 360  # crosses north
    g1 = (truth + rng.normal(0, 1.0 / 60, n)) % 360
    ins = (truth + rng.normal(0, 0.5 / 60, n)) % 360
    f = tmp_path / "logger.csv"
    f.write_text("time,gyro1,ins\n" + "\n".join(f"{a:.2f},{b:.5f},{c:.5f}" for a, b, c in zip(t, g1, ins)))
    assert cli.main(["analyze", "--run", "A", "--tested", str(f), "--reference", str(f), "--tested-column", "gyro1",
                     "--reference-column", "ins", "--sigma-ref", "0.5", "--eps-ref", "0.05", "--sigma-max", "2",
                     "--units", "arcmin", "--json"]) == 0
    r = json.loads(capsys.readouterr().out)["runs"][0]
    x = ((np.round(g1, 5) - np.round(ins, 5) + 180) % 360 - 180) * 60  # independent: same stamps, wrapped
    assert r["n"] == n and r["mean"] == pytest.approx(x.mean(), abs=1e-6)
    assert r["var"] == pytest.approx(x.var(ddof=1), rel=1e-6)
    assert r["sources"]["tested"]["source"] == "gyro1" and r["sources"]["reference"]["source"] == "ins"


@pytest.mark.parametrize("bad, warned, reserved", [(200, False, False), (600, True, False), (2000, True, True)])
def test_lines_lost_to_the_readers_warn_then_reserve(tmp_path, capsys, bad, warned, reserved):
    """A difference series of 20 000 lines, ``bad`` of them malformed: up to 1 % of the data lines
    nothing is said; above, a warning names the file, the count, the share and the first bad line;
    from 10 % the verdict carries a reservation ("pass, with reservations"; this short run has one
    of its own, fewer than 3 Schuler periods)."""
    rng = np.random.default_rng(5)
    (f,) = _difference_files(tmp_path, [1.0], 0.5, 20000, rng)
    lines = f.read_text().splitlines()
    idx = np.sort(rng.choice(np.arange(1, 20001), bad, replace=False))
    for i in idx:
        lines[i] = lines[i].split(",")[0] + ",1.2.3"
    f.write_text("\n".join(lines) + "\n")
    assert cli.main(["analyze", "--run", "R", "--difference", str(f), "--sigma-ref", "0.5", "--eps-ref", "0.02",
                     "--sigma-max", "1.2", "--units", "arcmin", "--json"]) == 0
    r = json.loads(capsys.readouterr().out)["runs"][0]
    assert r["n"] == 20000 - bad and sum(r["sources"]["difference"]["rejected"].values()) == bad
    msgs = [w for w in r["warnings"] if "data lines" in w]
    assert len(msgs) == int(warned)
    if warned:
        assert msgs[0].startswith(f"{f} (difference): {bad} of 20000 data lines ({100 * bad / 20000:.3g} %) rejected")
        assert f"the first at line {idx[0] + 1}" in msgs[0]
    assert any("data lines rejected" in s for s in r["reservations"]) == reserved
    assert r["verdict"] == "pass" and (r["verdict_text"] == "pass, with reservations" or not reserved)


def test_reader_losses_thresholds():
    def src(used, lost):
        return {"t": {"path": "t", "used": used, "rejected": {"nan": lost}, "first_bad": {}}}

    assert campaign.reader_losses(src(99, 1)) == ((), ())  # 1 %: said in the source line only
    w, r = campaign.reader_losses(src(98, 2))
    assert len(w) == 1 and "2 of 100 data lines (2 %)" in w[0] and r == ()
    w, r = campaign.reader_losses(src(90, 10))
    assert r == ("t: 10 % of the data lines rejected",)
    assert campaign.reader_losses({"t": {"path": "t", "used": 0, "rejected": {}}}) == ((), ())


def test_a_log_in_epoch_ms_pairs_with_one_in_seconds(tmp_path, capsys):
    """Tested log stamped in epoch ms, reference in epoch seconds: the pairs are the same samples
    and the difference the same as with both in seconds (independent: the same stamps, wrapped)."""
    rng = np.random.default_rng(3)
    n = 4000
    ms = 1717200000000 + 100 * np.arange(n)
    truth = (350.0 + 0.01 * np.arange(n)) % 360  # crosses north
    g = np.round((truth + rng.normal(0, 1 / 60, n)) % 360, 5)
    r = np.round((truth + rng.normal(0, 0.5 / 60, n)) % 360, 5)
    ft, fr = tmp_path / "t.csv", tmp_path / "r.csv"
    ft.write_text("time,heading\n" + "".join(f"{a},{b:.5f}\n" for a, b in zip(ms, g)))
    fr.write_text("time,heading\n" + "".join(f"{a / 1000:.1f},{b:.5f}\n" for a, b in zip(ms, r)))
    assert cli.main(["analyze", "--run", "A", "--tested", str(ft), "--reference", str(fr), "--sigma-ref", "0.5",
                     "--eps-ref", "0.05", "--sigma-max", "2", "--units", "arcmin", "--json"]) == 0
    run = json.loads(capsys.readouterr().out)["runs"][0]
    x = ((g - r + 180) % 360 - 180) * 60
    assert run["n"] == n and run["mean"] == pytest.approx(x.mean(), abs=1e-6)
    assert run["sources"]["tested"]["stamp_form"] == "epoch_ms"
    assert run["sources"]["reference"]["stamp_form"] == "seconds"
