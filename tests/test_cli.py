"""The command line: JSON keys the users' scripts depend on, one-line errors, exit codes."""
import json
import math
import subprocess
import sys

import pytest

from headcheck import _cliargs, cli, method
from headcheck.reference import Reference


def run(args, capsys):
    code = cli.main(args)
    out, err = capsys.readouterr()
    return code, out, err


def test_estimate_json_keys_and_values(capsys):
    code, out, err = run(["estimate", "--n", "10000", "--var", "1.3", "--sigma-ref", "0.5",
                          "--eps-ref", "0.05", "--sigma-max", "1.2", "--mean", "0.1", "--json"], capsys)
    assert code == 0 and err == ""
    d = json.loads(out)
    for key in ("sigma", "sigma_sd", "eps", "bounds", "variance_decision", "verdict"):
        assert key in d
    # the same numbers as the paper's formulas (10), (12), (17) computed here independently
    sigma = math.sqrt(1.3 - 0.25)
    dvar = 4 * 0.05**2 * 0.5**4
    sd = math.sqrt(1.3 / (4 * (1 - 0.25 / 1.3)) * (2 / 10000 + dvar / 1.3**2))
    assert d["sigma"] == pytest.approx(sigma, rel=1e-12)
    assert d["sigma_sd"] == pytest.approx(sd, rel=1e-12)
    assert d["bounds"] == pytest.approx([0.1 - 3 * sigma, 0.1 + 3 * sigma])
    assert d["variance_decision"]["decision"] == "accept"  # 1.3 <= 1.44 + 0.25


def test_estimate_models_by_laws(capsys):
    base = ["estimate", "--n", "1000", "--var", "1.2", "--sigma-ref", "0.4", "--eps-ref", "0.01",
            "--sigma-max", "1.5", "--json"]
    _, out, _ = run(base + ["--tested-model", "uniform"], capsys)
    d = json.loads(out)
    e = method.estimate(1000, 1.2, Reference.from_eps_ref(0.4, 0.01), 1.5, model="2a", variant=2)
    assert d["model"] == "2a" and d["sigma_sd"] == pytest.approx(e.sigma_sd)
    assert d["bounds"][1] == pytest.approx(math.sqrt(3) * e.sigma)


def test_undefined_estimate_is_null_in_json(capsys):
    _, out, _ = run(["estimate", "--n", "100", "--var", "0.2", "--sigma-ref", "0.5", "--eps-ref", "0.1",
                     "--sigma-max", "1", "--json"], capsys)
    d = json.loads(out)
    assert d["sigma"] is None and d["sigma_upper"] > 0


@pytest.mark.parametrize("args, fragment", [
    (["estimate", "--n", "ten"], "invalid int"),
    (["estimate", "--n", "10", "--var", "1", "--sigma-ref", "0.5", "--sigma-max", "1"], "--eps-ref"),
    (["estimate", "--n", "10", "--var", "1", "--sigma-ref", "-1", "--eps-ref", "0.1", "--sigma-max", "1"],
     "--sigma-ref must be positive"),
    (["nosuchcommand"], "invalid choice"),
    (["analyze"], "campaign file"),
])
def test_usage_errors_are_one_line_exit_2(args, fragment, capsys):
    code, out, err = run(args, capsys)
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and fragment in err and "Traceback" not in err


def test_console_script_help_is_fast_to_import():
    # --help must not import the heavy modules
    code = ("import sys; from headcheck import cli; "
            "import contextlib, io\n"
            "with contextlib.redirect_stdout(io.StringIO()):\n"
            "    try: cli.main(['--help'])\n"
            "    except SystemExit: pass\n"
            "heavy = [m for m in ('matplotlib', 'statsmodels', 'polars', 'allantools', 'scipy') if m in sys.modules]\n"
            "print(heavy)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_group_runs_keeps_order():
    groups, rest = _cliargs.group_runs(["--run", "A", "--tested", "a.csv", "--reference", "r.csv",
                                    "--json", "--run=B", "--difference", "x.csv", "--tested", "t2",
                                    "--reference", "r2", "--tested", "t3", "--reference", "r3"])
    assert groups == [{"name": "A", "tested": "a.csv", "reference": "r.csv"},
                      {"name": "B", "difference": "x.csv", "tested": "t2", "reference": "r2"},
                      {"tested": "t3", "reference": "r3"}]
    assert rest == ["--json"]


def test_a_run_with_both_difference_and_logs_is_refused(capsys):
    code, out, err = run(["analyze", "--run", "B", "--difference", "x.csv", "--tested", "t.csv",
                          "--reference", "r.csv", "--sigma-ref", "1", "--eps-ref", "0.1",
                          "--sigma-max", "1"], capsys)
    assert code == 2 and "either --difference" in err


def test_plan_json_matches_12prime(capsys):
    code, out, _ = run(["plan", "--k", "1.5", "--eps-ref", "0.01", "--n", "10000", "--json"], capsys)
    d = json.loads(out)
    k, e, n = 1.5, 0.01, 10000
    assert code == 0
    assert d["eps"] == pytest.approx(math.sqrt((1 + k * k) ** 2 / (2 * n) + e * e) / k**2)  # (12')
    assert d["n_max"] == pytest.approx(20 * (1 + k * k) ** 2 / (4 * e * e))  # (14) in units of sigma_ref
    assert d["sigma_sd_lower_bound_rel"] == pytest.approx(e / k**2)  # sqrt((13)) / sigma


def test_risk_json_alpha_or_beta(capsys):
    from scipy import stats as ss

    _, out, _ = run(["risk", "--n", "100", "--k", "2", "--mu", "1.2", "--json"], capsys)
    d = json.loads(out)
    assert d["beta"] is None and set(d["alpha"]) >= {"paper", "exact"}
    r = (4 * 1.44 + 1) / 5
    assert d["alpha"]["exact"] == pytest.approx(ss.chi2.sf(99 * r, 99))
    assert d["alpha"]["paper"] == pytest.approx(0.5 - 0.5 * math.erf(10 * 4 * 0.44 / 10))  # (7)
    _, out, _ = run(["risk", "--n", "100", "--k", "2", "--mu", "0.8", "--M", "0.5", "--json"], capsys)
    d = json.loads(out)
    assert d["alpha"] is None and d["beta"]["exact"] == pytest.approx(ss.chi2.cdf(99 * (4 * 0.64 + 0.25) / 5, 99))
    _, out, _ = run(["risk", "--n", "100", "--k", "2", "--mu", "1", "--json"], capsys)
    d = json.loads(out)
    assert d["alpha"] is not None and d["beta"] is not None  # mu = 1: both defined


def test_risk_uniform_model_has_monte_carlo(capsys):
    _, out, _ = run(["risk", "--n", "200", "--k", "1.5", "--mu", "1.1", "--model", "2a", "--json"], capsys)
    a = json.loads(out)["alpha"]
    assert a["mc"] is not None and a["mc_se"] > 0
    assert abs(a["mc"] - a["approx"]) < 5 * a["mc_se"] + 0.01


def test_simulate_table2_json_rows(capsys):
    code, out, _ = run(["simulate", "table2", "--fast", "--seed", "3", "--json"], capsys)
    d = json.loads(out)
    assert code == 0 and len(d["rows"]) == 12
    row = next(r for r in d["rows"] if r["k"] == 1.5 and r["eps_ref"] == 0.001 and r["n"] == 10**6)
    assert f"{row['eps_theory']:.6f}" == "0.001114"


def test_plan_target_eps_answers_how_long(capsys):
    _, out, _ = run(["plan", "--k", "1", "--eps-ref", "0.01", "--n", "1e4", "--target-eps", "0.02", "--json"], capsys)
    n = json.loads(out)["for_target_eps"]["n"]["n"]
    eps = lambda n: math.sqrt(4 / (2 * n) + 0.01**2)  # (12') at k = 1
    assert eps(n) <= 0.02 < eps(n - 1)
    # the paper's remark: k = 1, eps_ref = 0.01, n >= 1e4 gives eps < 0.02
    assert n <= 10**4


def test_risk_target_gives_the_smallest_n(capsys):
    from scipy import stats as ss

    _, out, _ = run(["risk", "--n", "100", "--k", "1.5", "--mu", "1.2", "--target-alpha", "0.05", "--json"], capsys)
    n = json.loads(out)["n_needed"]["n_alpha"]
    r = (1.5**2 * 1.44 + 1) / (1.5**2 + 1)
    alpha = lambda n: ss.chi2.sf((n - 1) * r, n - 1)
    assert alpha(n) <= 0.05 < alpha(n - 1)


def test_plan_hat_matches_grubbs_variance(capsys):
    # three equal channels: Var(s_A^2) = 5 s^4 / n, so sd(sigma~) = sqrt(5/(4n)) s
    _, out, _ = run(["plan-hat", "--sigmas", "2", "2", "2", "--n", "20000", "--json"], capsys)
    d = json.loads(out)
    assert d["sigma_sd"] == pytest.approx([2 * math.sqrt(5 / (4 * 20000))] * 3, rel=1e-6)
    # a reference worse than the tested channel: a third channel beats the two-channel (12)
    _, out, _ = run(["plan-hat", "--sigmas", "1", "1.5", "1", "--n", "10000", "--third", "1",
                     "--sigma-ref", "1.5", "--eps-ref", "0.3", "--json"], capsys)
    t = json.loads(out)["third_channel"]
    two = math.sqrt((2 * (1 + 2.25) ** 2 / 10000 + 4 * 0.09 * 1.5**4) / 4)  # (12)
    assert t["sd_two_channel"] == pytest.approx(two) and t["sd_hat_with_prior"] < two


# ------------------------------------------------------------------ every value checked first (issue 12)
def _diff_file(tmp_path, n=400, seed=0):
    """A difference series in arcmin (white noise, sd 1), without a unit of its own."""
    import numpy as np

    x = np.random.default_rng(seed).normal(0.0, 1.0, n)
    f = tmp_path / "x.csv"
    f.write_text("t,x\n" + "\n".join(f"{i * 0.1:.1f},{v:.5f}" for i, v in enumerate(x)))
    return f


ANALYZE = ["--sigma-ref", "0.5", "--eps-ref", "0.1", "--sigma-max", "1.5", "--units", "arcmin"]


@pytest.mark.parametrize("bad, option", [
    (["--sigma-max", "0"], "--sigma-max"), (["--sigma-max", "-0.1"], "--sigma-max"),
    (["--sigma-max", "nan"], "--sigma-max"), (["--sigma-max", "1e308"], "--sigma-max"),
    (["--P", "1.5"], "--P"), (["--P", "0"], "--P"), (["--P", "nan"], "--P"),
    (["--M", "-1"], "--M"), (["--M", "2"], "--M"), (["--M", "nan"], "--M"),
    (["--offset", "nan"], "--offset"), (["--offset", "inf"], "--offset"),
    (["--sigma-ref", "1e300"], "--sigma-ref"), (["--bias-max", "-1"], "--bias-max"),
    (["--eps-ref", "-0.1"], "--eps-ref"),
])
def test_analyze_refuses_bad_numbers_before_any_work(bad, option, tmp_path, capsys, monkeypatch):
    from headcheck import campaign

    def no_analysis(*a, **k):
        raise AssertionError("the analysis started")

    monkeypatch.setattr(campaign, "analyze_campaign", no_analysis)
    args = ["analyze", "--difference", str(_diff_file(tmp_path))] + ANALYZE + bad
    code, out, err = run(args, capsys)
    assert code == 2 and out == "" and err.count("\n") == 1
    assert f"{option} must be" in err and "got" in err and "Traceback" not in err


@pytest.mark.parametrize("args, option", [
    (["plan", "--k", "-1", "--eps-ref", "0.01", "--n", "100", "--out", "D"], "--k"),
    (["simulate", "table2", "--repetitions", "0"], "--repetitions"),
    (["risk", "--n", "100", "--k", "2", "--mu", "1.2", "--M", "nan"], "--M"),
    (["estimate", "--n", "100", "--var", "1", "--sigma-ref", "0.5", "--eps-ref", "0.1", "--sigma-max", "1",
      "--P", "1"], "--P"),
    (["plan-hat", "--sigmas", "1", "-1", "1", "--n", "100"], "--sigmas"),
])
def test_other_commands_refuse_bad_numbers(args, option, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code, out, err = run(args, capsys)
    assert code == 2 and err.count("\n") == 1 and f"{option} must be" in err
    assert not (tmp_path / "D").exists()  # plan --out: nothing written


def test_M_zero_is_accepted(capsys):
    # M = 0: no dead zone, the variance criterion (5') alone (issue 13)
    code, out, err = run(["risk", "--n", "100", "--k", "2", "--mu", "0.8", "--M", "0", "--json"], capsys)
    assert code == 0, err


def test_bare_headcheck_prints_usage_on_stderr_exit_2(capsys):
    code, out, err = run([], capsys)
    assert code == 2 and out == "" and err.startswith("usage: headcheck")


def test_options_before_the_first_run_belong_to_no_run(capsys):
    code, out, err = run(["analyze", "--tested", "F", "--run", "G1", "--reference", "R"] + ANALYZE, capsys)
    assert code == 2 and err.count("\n") == 1
    assert "--tested F" in err and "before the first --run" in err and "no run" in err


# ------------------------------------------------------------------ outputs
def test_out_that_cannot_take_the_report_is_refused_before_the_analysis(tmp_path, capsys, monkeypatch):
    from headcheck import campaign

    monkeypatch.setattr(campaign, "analyze_campaign", lambda *a, **k: pytest.fail("the analysis started"))
    f = _diff_file(tmp_path)
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    for out in (a_file, a_file / "sub"):
        code, _, err = run(["analyze", "--difference", str(f), "--out", str(out), "--quiet"] + ANALYZE, capsys)
        assert code == 2 and err.count("\n") == 1 and str(a_file) in err


def test_a_second_writer_of_the_same_out_exits_2(tmp_path, capsys):
    from headcheck import report

    out = tmp_path / "out"
    args = ["analyze", "--difference", str(_diff_file(tmp_path)), "--out", str(out), "--quiet"] + ANALYZE
    script = ("import sys\nfrom headcheck import cli, report\n"
              f"with report.output_lock({str(out)!r}):\n"
              "    print('locked', flush=True)\n"
              "    sys.stdin.readline()\n")
    holder = subprocess.Popen([sys.executable, "-c", script], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                              text=True)
    try:
        assert holder.stdout.readline().strip() == "locked"  # the other process holds the folder
        code, _, err = run(args, capsys)
        assert code == 2 and err.count("\n") == 1 and "another headcheck process" in err
        assert not (out / "results.json").exists()
    finally:
        holder.stdin.write("\n")
        holder.stdin.close()
        holder.wait(timeout=60)
    assert report.REPORT_FILES  # the lock is REPORT's; once it is released the folder takes the report
    code, _, err = run(args, capsys)
    assert code == 0, err


def test_sigint_prints_interrupted_and_exits_130(tmp_path):
    import signal

    # the analysis is replaced by a wait that the signal ends; the test sends SIGINT once the
    # process has said it is inside the analysis (no timing involved)
    script = ("import sys, threading\nfrom headcheck import cli, campaign\n"
              "def wait(*a, **k):\n"
              "    print('analysing', flush=True)\n"
              "    threading.Event().wait()\n"
              "campaign.analyze_campaign = wait\n"
              "sys.exit(cli.main(sys.argv[1:]))\n")
    args = ["analyze", "--difference", str(_diff_file(tmp_path)), "--quiet"] + ANALYZE
    p = subprocess.Popen([sys.executable, "-c", script] + args, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True)
    assert p.stdout.readline().strip() == "analysing"
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=60)
    assert p.returncode == 130 and err == "interrupted\n"


@pytest.mark.parametrize("args", [["plan", "--k", "1.5", "--eps-ref", "0.01", "--n", "10000"], ["--version"]])
def test_a_full_stdout_is_one_line_exit_2(args):
    with open("/dev/full", "w") as full:
        p = subprocess.run([sys.executable, "-m", "headcheck.cli", *args], stdout=full, stderr=subprocess.PIPE,
                           text=True)
    assert p.returncode == 2 and p.stderr.count("\n") == 1 and "No space left" in p.stderr


def test_the_command_ends_with_mains_exit_code_and_its_whole_output(capsys):
    """The console command (cli.console: main, then a hard exit) keeps main's exit code and every
    byte main wrote, through a pipe."""
    big = ["plan", "--k", "1.5", "--eps-ref", "0.01", "--n", "10000", "--json"]
    p = subprocess.run([sys.executable, "-m", "headcheck.cli", *big], capture_output=True, text=True)
    code, out, _ = run(big, capsys)
    assert p.returncode == code == 0 and p.stdout == out and json.loads(p.stdout)
    p = subprocess.run([sys.executable, "-m", "headcheck.cli", "analyze", "--bogus"], capture_output=True, text=True)
    assert p.returncode == 2 and "--bogus" in p.stderr


# ------------------------------------------------------------------ help (issue 14)
def _subparsers():
    import argparse

    parser = cli.build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return sub.choices


def test_every_option_of_every_command_is_described_with_examples():
    for name, q in _subparsers().items():
        if name == "watch":
            continue  # WATCH's own parser
        for a in q._actions:
            if a.option_strings and a.dest != "help":
                assert a.help and len(a.help) > 10, (name, a.option_strings)
        assert "examples:" in (q.epilog or "") and f"headcheck {name}" in q.epilog, name


def test_analyze_help_lists_the_run_options_and_the_offset_convention(capsys):
    assert cli.main(["analyze", "--help"]) == 0
    out = capsys.readouterr().out
    for opt in ("--run", "--tested", "--reference", "--difference", "--tested-column", "--reference-sentence",
                "--stream"):
        assert opt in out
    assert "tested clock minus reference clock" in " ".join(out.split())


# ------------------------------------------------------------------ text output (issue 14)
def _long_floats(text):
    import re

    return [m for m in re.findall(r"\d+\.\d+", text) if len(m.replace(".", "").lstrip("0")) > 6]


@pytest.mark.parametrize("args", [
    ["plan", "--k", "1.5", "--eps-ref", "0.01", "--n", "10000", "--target-eps", "0.02"],
    ["plan-hat", "--sigmas", "1", "1.5", "1", "--n", "10000", "--third", "1", "--sigma-ref", "1.5",
     "--eps-ref", "0.3"],
    ["risk", "--n", "100", "--k", "2", "--mu", "1.2", "--target-alpha", "0.05"],
])
def test_text_output_is_a_labelled_rounded_table(args, capsys):
    code, out, err = run(args, capsys)
    assert code == 0 and "{" not in out and "[" not in out
    assert not _long_floats(out), _long_floats(out)
    assert out.splitlines()[1].startswith("---")  # a header line and its rule


def test_console_table_names_runs_in_full_and_rounds_to_the_uncertainty(tmp_path, capsys):
    import re

    name = "Ship, three sources: gyro 1 against the Seapath INS, second day"
    code, out, err = run(["analyze", "--run", name, "--difference", str(_diff_file(tmp_path, n=2000)),
                          "--quiet"] + ANALYZE, capsys)
    assert code == 0, err
    assert all(w in out for w in name.split())  # wrapped perhaps, never cut
    m = re.search(r"(-?\d[\d.]*) \+- (\d[\d.]*)", out)
    assert m
    sd = m.group(2).lstrip("0.")
    assert len(sd) <= 2  # the uncertainty has 2 significant digits, the value is rounded with it


def test_the_help_examples_parse():
    import shlex

    for name, q in _subparsers().items():
        for line in (q.epilog or "").splitlines()[1:]:
            argv = shlex.split(line.strip())[1:]
            if "--help" in argv:
                continue
            _, args, groups = cli._parse(argv)
            assert args.command == name or args.command is None, line


def test_the_package_exports_its_public_api_lazily():
    import headcheck

    code = ("import sys, headcheck; print('numpy' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "False"  # import headcheck loads nothing heavy
    for name in headcheck.__all__:
        assert getattr(headcheck, name) is not None, name
    assert headcheck.estimate is method.estimate and headcheck.Reference is Reference
    with pytest.raises(AttributeError):
        headcheck.no_such_name  # noqa: B018


def test_demo_runs_twice_but_never_over_a_foreign_report(tmp_path, capsys):
    foreign = tmp_path / "mine"
    foreign.mkdir()
    (foreign / "report.html").write_text("my own report")
    code, _, err = run(["demo", "--out", str(foreign), "--quiet"], capsys)
    assert code == 2 and "already exists" in err and "--force" in err
    assert (foreign / "report.html").read_text() == "my own report"
    out = tmp_path / "demo"
    for _ in range(2):  # the README's first command, run a second time
        code, _, err = run(["demo", "--out", str(out), "--quiet", "--json"], capsys)
        assert code == 0, err
    assert json.loads((out / "results.json").read_text())["campaign"]["n_runs"] == 3


def test_out_on_a_full_filesystem_is_refused_before_the_analysis(full_fs, tmp_path, capsys, monkeypatch):
    from headcheck import campaign

    monkeypatch.setattr(campaign, "analyze_campaign", lambda *a, **k: pytest.fail("the analysis started"))
    code, out, err = run(["analyze", "--difference", str(_diff_file(tmp_path)), "--out", str(full_fs / "out"),
                          "--quiet"] + ANALYZE, capsys)
    assert code == 2 and err.count("\n") == 1 and str(full_fs) in err and "Traceback" not in err


def test_text_output_to_a_full_filesystem_is_one_line_exit_2(full_fs):
    with open(full_fs / "out.txt", "w") as f:
        p = subprocess.run([sys.executable, "-m", "headcheck.cli", "analyze", "--help"], stdout=f,
                           stderr=subprocess.PIPE, text=True)
    assert p.returncode == 2 and p.stderr.count("\n") == 1 and "No space left" in p.stderr


def test_watch_is_registered_lazily(capsys):
    assert cli.main(["--help"]) == 0
    assert "watch" in capsys.readouterr().out
    assert cli.main(["watch", "--help"]) == 0  # WATCH's own parser, loaded for this command only
    out = capsys.readouterr().out
    assert "--tested" in out and "--sigma-max" in out


def test_out_on_a_read_only_filesystem_is_refused_before_the_analysis(read_only_fs, tmp_path, capsys, monkeypatch):
    from headcheck import campaign

    monkeypatch.setattr(campaign, "analyze_campaign", lambda *a, **k: pytest.fail("the analysis started"))
    code, out, err = run(["analyze", "--difference", str(_diff_file(tmp_path)), "--out",
                          str(read_only_fs / "out"), "--quiet"] + ANALYZE, capsys)
    assert code == 2 and err.count("\n") == 1 and str(read_only_fs) in err


# --------------------------------------------------------------------------- outputs: plan, pdf, demo space
def test_plan_out_refuses_to_overwrite_in_one_line(tmp_path, capsys):
    args = ["plan", "--k", "1.5", "--eps-ref", "0.01", "--n", "100", "--out", str(tmp_path / "P")]
    code, _, err = run(args, capsys)
    assert code == 0 and (tmp_path / "P" / "plan.html").is_file(), err
    before = (tmp_path / "P" / "plan.html").read_bytes()
    code, _, err = run(args, capsys)
    assert code == 2 and err.count("\n") == 1 and "already exists" in err and "--force" in err
    assert (tmp_path / "P" / "plan.html").read_bytes() == before
    code, _, err = run(args + ["--force"], capsys)
    assert code == 0, err


def test_pdf_without_a_renderer_is_one_line_before_any_work(tmp_path, capsys, monkeypatch):
    from headcheck import campaign, demo

    monkeypatch.setenv("HEADCHECK_CHROMIUM", str(tmp_path / "no-such-chromium"))
    monkeypatch.setattr(campaign, "analyze_campaign", lambda *a, **k: pytest.fail("the analysis started"))
    monkeypatch.setattr(demo, "write_demo_campaign", lambda *a, **k: pytest.fail("the demo started"))
    for args in (["analyze", "--difference", str(_diff_file(tmp_path)), "--out", str(tmp_path / "A"), "--pdf",
                  "--quiet"] + ANALYZE,
                 ["demo", "--out", str(tmp_path / "D"), "--pdf", "--quiet"]):
        code, out, err = run(args, capsys)
        assert code == 2 and err.count("\n") == 1 and "--pdf" in err and "chromium" in err, err
        assert not (tmp_path / args[args.index("--out") + 1]).exists() or not any(
            (tmp_path / args[args.index("--out") + 1]).iterdir())


def test_pdf_needs_out(tmp_path, capsys):
    code, _, err = run(["analyze", "--difference", str(_diff_file(tmp_path)), "--pdf", "--quiet"] + ANALYZE, capsys)
    assert code == 2 and err.count("\n") == 1 and "--pdf needs --out" in err


@pytest.mark.skipif(__import__("headcheck.report").report.pdf_renderer() is None, reason="no chromium")
def test_analyze_pdf_writes_the_pdf_beside_the_report(tmp_path, capsys):
    out = tmp_path / "out"
    code, _, err = run(["analyze", "--difference", str(_diff_file(tmp_path)), "--out", str(out), "--pdf",
                        "--quiet"] + ANALYZE, capsys)
    assert code == 0, err
    assert (out / "report.pdf").read_bytes()[:5] == b"%PDF-" and (out / "report.html").is_file()
    code, _, err = run(["analyze", "--difference", str(_diff_file(tmp_path)), "--out", str(out), "--pdf",
                        "--quiet"] + ANALYZE, capsys)  # the pdf is part of the set: refused without --force
    assert code == 2 and "already exists" in err


@pytest.fixture
def small_fs(tmp_path):
    """A 4 MB tmpfs: room for an analysis' report (report.MIN_FREE_BYTES, 2 MB), not for the
    demo's data (demo.DEMO_BYTES, 16 MB). Needs root; skipped elsewhere."""
    from conftest import tmpfs

    with tmpfs(tmp_path / "small", "size=4m") as mnt:
        yield mnt


def test_demo_checks_its_own_free_space_first(small_fs, tmp_path, capsys, monkeypatch):
    from headcheck import demo, report

    assert report.MIN_FREE_BYTES < 4 * 2**20 < demo.DEMO_BYTES
    monkeypatch.setattr(demo, "write_demo_campaign", lambda *a, **k: pytest.fail("the demo started"))
    code, _, err = run(["demo", "--out", str(small_fs / "demo"), "--quiet"], capsys)
    assert code == 2 and err.count("\n") == 1 and "full" in err, err
    report.check_writable(small_fs / "analyze")  # an analysis' report still fits


def test_listing_the_commands_does_not_import_watch():
    code = "import sys; from headcheck import cli; cli.build_parser(); print('headcheck.watch' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "False"


def test_text_output_says_what_the_pairing_left_out(tmp_path, capsys):
    """Logs that overlap for 100 s of 1000: the run block names the pairs and the samples left
    out by reason, for each log (the counts: the samples outside [900, 1000] s)."""
    import numpy as np

    rng = np.random.default_rng(1)
    ta = np.round(np.arange(0, 1000, 0.1), 1)
    tb = np.round(np.arange(900, 2000, 0.1), 1)
    f = lambda s: (100 + 10 * np.sin(s / 50)) % 360  # noqa: E731
    (tmp_path / "a.csv").write_text("time,heading\n" + "".join(
        f"{a:.1f},{b:.4f}\n" for a, b in zip(ta, f(ta) + rng.normal(0, 0.01, ta.size))))
    (tmp_path / "b.csv").write_text("time,heading\n" + "".join(
        f"{a:.1f},{b:.4f}\n" for a, b in zip(tb, f(tb) + rng.normal(0, 0.005, tb.size))))
    assert cli.main(["analyze", "--run", "A", "--tested", str(tmp_path / "a.csv"),
                     "--reference", str(tmp_path / "b.csv"),
                 "--sigma-ref", "0.005", "--eps-ref", "0.05", "--sigma-max", "0.06"]) == 0
    out = capsys.readouterr().out
    n_a = int(np.sum(ta < 900))
    n_b = int(np.sum(tb > ta[-1] + 0.05))
    line = next(ln for ln in out.splitlines() if ln.strip().startswith("paired:"))
    assert line.strip() == (f"paired: {ta.size - n_a} pairs; not paired: tested outside_overlap {n_a}; "
                            f"reference outside_overlap {n_b}")


def test_unit_in_applies_to_the_table_and_not_to_the_nmea_log(tmp_path, capsys):
    """``--unit-in rad --time-column time`` with a CSV tested log in radians and an NMEA
    reference (degrees and stamps of its own): the run reads (it was refused: "does not apply"
    to the NMEA file) and the difference is the one in degrees."""
    import numpy as np

    rng = np.random.default_rng(4)
    t = 1717200000.0 + 0.1 * np.arange(3000)
    truth = (350 + 0.01 * np.arange(3000)) % 360
    g = np.round(truth + rng.normal(0, 0.02, t.size), 3) % 360
    r = np.round(truth + rng.normal(0, 0.01, t.size), 3) % 360
    (tmp_path / "t.csv").write_text("time,heading\n" + "".join(f"{a:.1f},{float(np.radians(b))!r}\n"
                                                             for a, b in zip(t, g)))
    from conftest import nmea_sentence

    (tmp_path / "r.nmea").write_text("".join(f"{a:.1f},{nmea_sentence(f'HEHDT,{b:.3f},T')}\n" for a, b in zip(t, r)))
    assert cli.main(["analyze", "--run", "A", "--tested", str(tmp_path / "t.csv"), "--reference",
                     str(tmp_path / "r.nmea"), "--unit-in", "rad", "--time-column", "time", "--sigma-ref", "0.01",
                     "--eps-ref", "0.05",
                     "--sigma-max", "0.06", "--json"]) == 0
    run = json.loads(capsys.readouterr().out)["runs"][0]
    x = (g - r + 180) % 360 - 180
    assert run["n"] == t.size and run["mean"] == pytest.approx(x.mean(), abs=1e-9)
    assert run["sources"]["tested"]["unit"] == "rad" and run["sources"]["reference"]["unit"] == "deg"


def test_start_time_dates_a_log_of_times_of_day(tmp_path, capsys):
    """A tested log stamped ``23:59:00.000`` ... (times of day, across midnight) and an epoch
    reference: without --start-time the overlap error says what to give; with the date alone
    (``--start-time 2024-06-01``) the pairs are all the samples (datetime's stamps)."""
    import datetime as dt

    import numpy as np

    t0 = dt.datetime(2024, 6, 1, 23, 59, 0, tzinfo=dt.timezone.utc)
    ds = [t0 + dt.timedelta(milliseconds=100 * i) for i in range(3000)]
    h = (10 + 5 * np.sin(np.arange(3000) / 100)) % 360
    rng = np.random.default_rng(2)
    (tmp_path / "t.csv").write_text("time,heading\n" + "".join(
        f"{d:%H:%M:%S}.{d.microsecond // 1000:03d},{v + rng.normal(0, 0.01):.4f}\n" for d, v in zip(ds, h)))
    (tmp_path / "r.csv").write_text("time,heading\n" + "".join(
        f"{d.timestamp():.1f},{v + rng.normal(0, 0.005):.4f}\n" for d, v in zip(ds, h)))
    args = ["analyze", "--run", "A", "--tested", str(tmp_path / "t.csv"), "--reference", str(tmp_path / "r.csv"),
            "--sigma-ref", "0.005", "--eps-ref", "0.05", "--sigma-max", "0.06", "--json"]
    assert cli.main(args) == 2
    err = capsys.readouterr().err
    assert "no time overlap" in err and "times of day without a date: give start_time (--start-time)" in err
    assert cli.main(args + ["--start-time", "2024-06-01"]) == 0
    run = json.loads(capsys.readouterr().out)["runs"][0]
    assert run["n"] == 3000 and run["sources"]["tested"]["stamp_form"] == "time-of-day"
