"""The command line: JSON keys the users' scripts depend on, one-line errors, exit codes."""
import json
import math
import subprocess
import sys

import pytest

from headcheck import cli, method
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
     "sigma_ref must be"),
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
    groups, rest = cli._group_runs(["--run", "A", "--tested", "a.csv", "--reference", "r.csv",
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
