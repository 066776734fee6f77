"""The method engine against the paper's formulas and tables, exact laws and Monte Carlo."""
import math

import numpy as np
import pytest
from scipy import stats as ss

from headcheck import method
from headcheck.models import get_model
from headcheck.reference import Reference

# Table 2 of the paper, theoretical column (12'): (k, eps_ref, n) -> printed value
TABLE2_THEORY = [
    (1.0, 0.3, 100, "0.33"), (1.0, 0.3, 10**6, "0.3000"),
    (1.0, 0.001, 100, "0.14"), (1.0, 0.001, 10**6, "0.001732"),
    (1.5, 0.3, 100, "0.17"), (1.5, 0.3, 10**6, "0.1333"),
    (1.5, 0.001, 100, "0.10"), (1.5, 0.001, 10**6, "0.001114"),
    (3.0, 0.3, 100, "0.085"), (3.0, 0.3, 10**6, "0.03334"),
    (3.0, 0.001, 100, "0.079"), (3.0, 0.001, 10**6, "0.0007935"),
]


def _round_like(value, printed):
    decimals = len(printed.split(".")[1])
    return f"{value:.{decimals}f}"


@pytest.mark.parametrize("k, eps_ref, n, printed", TABLE2_THEORY)
def test_eps_at_the_true_variance_reproduces_table2_theory(k, eps_ref, n, printed):
    sigma, sigma_ref = 1.0, 1.0 / k
    ref = Reference.from_eps_ref(sigma_ref, eps_ref)
    e = method.estimate(n, sigma**2 + sigma_ref**2, ref, sigma_max=2.0)
    assert _round_like(e.eps, printed) == printed


def _mc_var_of_sample_var(model, n, sigma, sigma_ref, reps, rng):
    m = get_model(model)
    def draw(law, s, size):
        if law == "normal":
            return rng.normal(0, s, size)
        d = s * math.sqrt(3)
        return rng.uniform(-d, d, size)
    x = draw(m.tested_law, sigma, (reps, n)) - draw(m.reference_law, sigma_ref, (reps, n))
    return x.var(axis=1, ddof=1).var(ddof=1)


@pytest.mark.parametrize("model", ["2", "2a", "2b", "2c"])
def test_var_of_var_matches_monte_carlo(model):
    # n = 400, 4000 repetitions: the MC variance of s^2 has relative SE ~ sqrt(2/R) (1 + kurtosis
    # of s^2 / 2)^0.5 ~ 2.3 %; tolerance 4 SE ~ 10 %. The models differ by up to a factor 2.
    rng = np.random.default_rng(11)
    n, sigma, sigma_ref = 400, 1.0, 1.0 / 3.0 if model in ("2", "2a") else 1.0
    mc = _mc_var_of_sample_var(model, n, sigma, sigma_ref, 4000, rng)
    formula = method.var_of_var(n, sigma**2 + sigma_ref**2, sigma_ref**2, model)
    assert abs(mc / formula - 1) < 0.10


def test_11a_is_half_of_11_at_k_3():
    # the paper, after (11a): "at k ~ 3 the estimate (11a) is half of (11)"
    v = 1 + 1 / 9
    r = method.var_of_var(100, v, 1 / 9, "2a") / method.var_of_var(100, v, 1 / 9, "2")
    assert 0.45 < r < 0.55


def test_empirical_model_uses_the_fourth_moment():
    rng = np.random.default_rng(3)
    x = rng.uniform(-1, 1, 200_000) - rng.normal(0, 0.2, 200_000)
    mu2 = x.var()
    mu4 = ((x - x.mean()) ** 4).mean()
    got = method.var_of_var(x.size, x.var(ddof=1), 0.04, "empirical", mu4=mu4)
    assert math.isclose(got, (mu4 - mu2**2) / x.size, rel_tol=1e-4)
    # and it agrees with the analytic (2a) value for these laws (sigma^2 = 1/3, sigma_ref^2 = 0.04)
    analytic = method.var_of_var(x.size, 1 / 3 + 0.04, 0.04, "2a")
    assert abs(got / analytic - 1) < 0.03
    with pytest.raises(ValueError):
        method.var_of_var(10, 1.0, 0.1, "empirical")


def test_sigma_sd_matches_monte_carlo_with_uncertain_reference():
    # sigma~ = sqrt(D~_x - sigma_ref_hat^2), sigma_ref_hat^2 drawn with D(sigma_ref^2) = 4 eps^2 s^4.
    # 20000 reps: SE of the MC sd is ~0.5 %; tolerance 4 % covers that and the O(1/n) terms.
    rng = np.random.default_rng(7)
    n, sigma, sr, eps_ref, reps = 2000, 1.0, 0.8, 0.05, 20000
    ref = Reference.from_eps_ref(sr, eps_ref)
    Dx = sigma**2 + sr**2
    dx = Dx * rng.chisquare(n - 1, reps) / (n - 1)
    sr2_hat = sr**2 + math.sqrt(ref.var_sigma_ref2) * rng.standard_normal(reps)
    s = np.sqrt(dx - sr2_hat)
    e = method.estimate(n, Dx, ref, sigma_max=2.0)
    assert abs(s.std() / e.sigma_sd - 1) < 0.04
    # floor (13): the part that does not shrink with n
    assert math.isclose(e.sigma_sd_floor, math.sqrt(ref.var_sigma_ref2 / (4 * sigma**2)))


def test_direct_criterion_covers_at_its_nominal_rate():
    # sigma~ +- 3 sd should cover the true sigma in ~99.7 % of runs (normal approx.); binomial
    # tolerance: at R = 3000, 99.7 % -> expect 9 misses, sd 3; require <= 25 misses.
    rng = np.random.default_rng(9)
    n, sr, reps = 1000, 0.7, 3000
    ref = Reference.from_eps_ref(sr, 0.02)
    dx = (1 + sr**2) * rng.chisquare(n - 1, reps) / (n - 1)
    misses = 0
    for v in dx:
        e = method.estimate(n, float(v), ref, sigma_max=5.0)
        if not (e.sigma - 3 * e.sigma_sd <= 1.0 <= e.sigma + 3 * e.sigma_sd):
            misses += 1
    assert misses <= 25


def test_variance_criterion_zones():
    ref = Reference(0.5, 0.0, sigma_ref_max=0.6)
    smax = 1.0
    reject, accept = smax**2 + 0.36, smax**2 + 0.25 * 0.36
    assert method.variance_criterion(reject + 1e-9, ref, smax, M=0.5).decision == "reject"
    assert method.variance_criterion(reject, ref, smax, M=0.5).decision == "undecided"
    assert method.variance_criterion(accept, ref, smax, M=0.5).decision == "accept"
    assert method.variance_criterion(accept + 1e-9, ref, smax, M=0.5).decision == "undecided"
    d = method.variance_criterion(accept + 0.01, ref, smax, M=0.5)
    assert d.values["accept_limit"] == pytest.approx(accept) and "dead zone" in d.reason


def test_direct_criterion_decisions_and_advice():
    ref = Reference.from_eps_ref(0.5, 0.01)
    passed = method.estimate(10**6, 1.0 + 0.25, ref, sigma_max=1.1)
    assert passed.verdict == "pass" and passed.eps_decision.decision == "pass"
    failed = method.estimate(10**6, 1.44 + 0.25, ref, sigma_max=1.1)
    assert failed.verdict == "fail" and failed.eps_decision.decision == "fail"
    und = method.estimate(500, 1.0 + 0.25, ref, sigma_max=1.1)
    assert und.verdict == "undecided" and "n >=" in und.direct_decision.reason
    n_need = und.direct_decision.values["n_needed"]
    # at the advised n the same D~_x is decided (and just below it, not)
    assert method.estimate(n_need, 1.25, ref, sigma_max=1.1).verdict == "pass"
    assert method.estimate(int(n_need * 0.9), 1.25, ref, sigma_max=1.1).verdict == "undecided"
    k_need = und.direct_decision.values["k_needed"]
    sr = 1.0 / k_need * 0.999
    assert method.estimate(500, 1.0 + sr**2, Reference.from_eps_ref(sr, 0.01), sigma_max=1.1).verdict == "pass"


def test_undecided_when_the_floor_13_exceeds_the_margin():
    ref = Reference.from_eps_ref(1.0, 0.3)  # k = 1, eps_ref = 0.3: eps >= 0.3 at any n
    e = method.estimate(10**6, 2.0, ref, sigma_max=1.2)
    assert e.verdict == "undecided"
    assert math.isinf(e.direct_decision.values["n_needed"])
    assert "no test length suffices" in e.direct_decision.reason


def test_undefined_estimate_is_not_zero():
    ref = Reference.from_eps_ref(1.0, 0.05)
    e = method.estimate(1000, 0.95, ref, sigma_max=1.0)
    assert not e.defined and math.isnan(e.sigma) and e.to_dict()["sigma"] is None
    s = math.sqrt(e.var_dx + ref.var_sigma_ref2)
    assert e.sigma_upper == pytest.approx(math.sqrt(0.95 - 1.0 + 3 * s))
    assert "not resolved" in e.direct_decision.reason
    assert e.verdict in ("pass", "undecided")


def test_bounds_variants_and_laws():
    ref = Reference.from_eps_ref(0.5, 0.01)
    v1 = method.estimate(10**4, 1.25, ref, 2.0, mean=0.3, variant=1)
    assert v1.bounds == pytest.approx((-3.0, 3.0))
    v2 = method.estimate(10**4, 1.25, ref, 2.0, mean=0.3, variant=2)
    assert v2.bounds == pytest.approx((0.3 - 3.0, 0.3 + 3.0))  # (17)
    u = method.estimate(10**4, 1.25, ref, 2.0, mean=0.3, variant=2, model="2a")
    assert u.bounds == pytest.approx((0.3 - math.sqrt(3), 0.3 + math.sqrt(3)))
    p95 = method.estimate(10**4, 1.25, ref, 2.0, variant=1, P=0.95)
    assert p95.bounds[1] == pytest.approx(ss.norm.ppf(0.975))
    assert method.worst_bounds([(-1, 2), (-3, 1), (0, 0.5)]) == (-3, 2)


def test_k_factor():
    assert method.k_factor(0.997) == 3.0
    assert method.k_factor(0.997, paper_rounding=False) == pytest.approx(ss.norm.ppf(0.9985))
    assert method.k_factor(0.95) == pytest.approx(ss.norm.ppf(0.975))
    assert method.k_factor(0.997, "uniform") == pytest.approx(math.sqrt(3))
    assert method.k_factor(0.9, "uniform") == pytest.approx(0.9 * math.sqrt(3))


def test_n_max_14_and_14a():
    ref = Reference.from_eps_ref(0.5, 0.01)
    D = 1.25
    e = method.estimate(1000, D, ref, 2.0)
    assert e.n_max == pytest.approx(20 * D**2 / ref.var_sigma_ref2)  # (14)
    ea = method.estimate(1000, D, ref, 2.0, model="2a")
    assert ea.n_max == pytest.approx(20 * D**2 / ref.var_sigma_ref2 * (1 - 0.6 * 1.0 / D**2))  # (14a)


def test_correlation_aware_var_dx_widens_sd():
    ref = Reference.from_eps_ref(0.5, 0.001)
    iid = method.estimate(10**6, 1.25, ref, 1.02)
    cor = method.estimate(10**6, 1.25, ref, 1.02, var_dx=iid.var_dx * 100)
    assert cor.sigma_sd > 5 * iid.sigma_sd and cor.sigma_sd_iid == pytest.approx(iid.sigma_sd)
    assert iid.verdict == "pass" and cor.verdict == "undecided"


def test_bias_criterion():
    assert method.bias_criterion(0.1, 0.01, 0.2).decision == "pass"
    assert method.bias_criterion(0.3, 0.01, 0.2).decision == "fail"
    assert method.bias_criterion(0.19, 0.01, 0.2).decision == "undecided"


def test_reference_conversions():
    r1 = Reference.from_n_cal(0.5, 800)
    r2 = Reference.from_eps_ref(0.5, 1 / math.sqrt(2 * 800))
    assert r1.var_sigma_ref2 == pytest.approx(r2.var_sigma_ref2)
    assert r1.eps_ref == pytest.approx(0.025) and r2.n_cal == pytest.approx(800)
    # eps_ref of a Gaussian calibration, checked by MC of the sample sd over N = 800
    rng = np.random.default_rng(2)
    s = rng.normal(0, 0.5, (4000, 800)).std(axis=1, ddof=1)
    assert abs(s.std() / s.mean() / r1.eps_ref - 1) < 0.06  # MC SE of an sd at R = 4000 ~ 1.1 %
    with pytest.raises(ValueError):
        Reference.from_any(0.5, eps_ref=0.1, n_cal=10)
