import numpy as np
from hypothesis import given, settings, strategies as st
from scipy import stats as ss

from headcheck.stats import Moments

arrays = st.lists(st.floats(min_value=-1e3, max_value=1e3, allow_nan=False), min_size=0, max_size=60)


def _ref(x):
    x = np.asarray(x, float)
    m = x.mean()
    d = x - m
    return len(x), m, (d**2).sum(), (d**3).sum(), (d**4).sum()


@given(arrays, arrays, arrays)
@settings(max_examples=200)
def test_merge_equals_one_pass(a, b, c):
    x = a + b + c
    m = Moments.from_array(a).merge(Moments.from_array(b)).merge(Moments.from_array(c))
    if not x:
        assert m.n == 0
        return
    n, mean, m2, m3, m4 = _ref(x)
    scale = max(1.0, float(np.max(np.abs(x))))
    assert m.n == n
    assert abs(m.mean - mean) <= 1e-9 * scale
    assert abs(m.m2 - m2) <= 1e-8 * scale**2 * n
    assert abs(m.m3 - m3) <= 1e-7 * scale**3 * n
    assert abs(m.m4 - m4) <= 1e-7 * scale**4 * n


@given(arrays, arrays)
def test_merge_is_commutative(a, b):
    ab = Moments.from_array(a) + Moments.from_array(b)
    ba = Moments.from_array(b) + Moments.from_array(a)
    assert ab.n == ba.n
    np.testing.assert_allclose([ab.mean, ab.m2, ab.m3, ab.m4], [ba.mean, ba.m2, ba.m3, ba.m4],
                               rtol=1e-9, atol=1e-6)


def test_chunked_million_matches_numpy_to_1e12():
    rng = np.random.default_rng(5)
    x = 37.0 + rng.standard_normal(4_000_000) * 0.01  # large offset: a naive sum-of-powers fails here
    m = Moments.from_chunks(np.array_split(x, 97))
    assert m.n == x.size
    assert abs(m.mean / x.mean() - 1) < 1e-12
    assert abs(m.var / x.var(ddof=1) - 1) < 1e-12
    assert abs(m.excess_kurtosis - ss.kurtosis(x)) < 1e-9
    assert abs(m.skewness - ss.skew(x)) < 1e-9


def test_kurtosis_of_laws():
    # exact: normal 0, uniform -1.2; MC tolerance 5 SE with SE ~ sqrt(24/n) for the normal
    rng = np.random.default_rng(1)
    n = 400_000
    assert abs(Moments.from_array(rng.standard_normal(n)).excess_kurtosis) < 5 * np.sqrt(24 / n)
    assert abs(Moments.from_array(rng.uniform(-1, 1, n)).excess_kurtosis + 1.2) < 0.02


# ---------------------------------------------------------------- stats.intervals / stats.checks
import math  # noqa: E402

import pytest  # noqa: E402

from headcheck.stats import checks, intervals  # noqa: E402
from headcheck.stats.intervals import Interval  # noqa: E402


def test_k_factor_is_the_normal_quantile_and_the_papers_rounding():
    assert intervals.k_factor(0.997) == 3.0
    assert intervals.k_factor(0.997, paper_rounding=False) == pytest.approx(ss.norm.ppf(0.9985))
    assert intervals.k_factor(0.95, "uniform") == pytest.approx(0.95 * math.sqrt(3))
    from headcheck import method
    assert method.k_factor is intervals.k_factor  # one home
    for bad in (0.0, 1.0, 1.5, float("nan"), "x"):
        with pytest.raises(ValueError, match="P must be"):
            intervals.k_factor(bad)


def test_interval_type():
    b = Interval(-1.0, 2.0)
    assert b.width == 3.0 and b.contains(0.5) and not b.contains(2.5)
    assert b.to_dict() == [-1.0, 2.0] and Interval(0.0, float("nan")).to_dict() == [0.0, None]
    assert tuple(b) == (-1.0, 2.0) and b == (-1.0, 2.0) and b[1] == 2.0
    assert b.hull(Interval(-3.0, 0.0)) == Interval(-3.0, 2.0)
    with pytest.raises(ValueError):
        Interval(2.0, 1.0)


def test_welch_dof():
    # two equal parts of 10 dof each: 20 (the Welch-Satterthwaite formula by hand)
    assert intervals.welch_dof([(1.0, 10.0), (1.0, 10.0)]) == pytest.approx(20.0)
    # a dominant 2-dof part pulls the total towards 2
    assert intervals.welch_dof([(0.1, 1e6), (1.0, 2.0)]) == pytest.approx(1.21 / (0.01 / 1e6 + 0.5))


def test_pivot_is_exact_chi2_when_the_reference_is_exact():
    # R = D~ nu / U - sr2: P(R <= s2) = chi2.sf(nu D~ / (s2 + sr2), nu)
    for s2 in (-0.5, 0.0, 0.3, 2.0):
        want = ss.chi2.sf(30 * 1.4 / (s2 + 1.0), 30) if s2 + 1 > 0 else 0.0
        assert intervals.sigma2_cdf(s2, 1.4, 30, 1.0) == pytest.approx(want, abs=1e-14)
    q = intervals.sigma2_quantile(0.9, 1.4, 30, 1.0)
    assert q == pytest.approx(1.4 * 30 / ss.chi2.ppf(0.1, 30) - 1.0)


@pytest.mark.parametrize("var, dof, ref_var, ref_dof", [(1.5, 1e5, 1.0, 200.0), (2.0, 50.0, 1.0, 10.0),
                                                        (0.9, 300.0, 1.0, 1e4)])
def test_pivot_quantiles_match_monte_carlo(var, dof, ref_var, ref_dof):
    # MC of R = var dof / U - ref_var ref_dof / V, 4e5 draws: the MC p-quantile's probability
    # error is ~sqrt(p(1-p)/4e5) <= 8e-4; we check the cdf at the MC quantile to 4e-3 (5 se).
    rng = np.random.default_rng(5)
    R = var * dof / rng.chisquare(dof, 400_000) - ref_var * ref_dof / rng.chisquare(ref_dof, 400_000)
    for p in (0.01, 0.5, 0.99):
        qmc = np.quantile(R, p)
        assert abs(intervals.sigma2_cdf(qmc, var, dof, ref_var, ref_dof) - p) < 4e-3
        q = intervals.sigma2_quantile(p, var, dof, ref_var, ref_dof)
        assert intervals.sigma2_cdf(q, var, dof, ref_var, ref_dof) == pytest.approx(p, abs=1e-9)


def test_premises_p_value_is_the_f_test():
    # under sigma = 0: D~ / sr2_hat ~ F(nu, n_cal); the p-value is its lower tail
    for ratio in (0.5, 0.9, 1.2):
        assert intervals.premises_p_value(ratio, 40, 1.0, 120) == pytest.approx(ss.f.cdf(ratio, 40, 120), abs=1e-6)
    assert intervals.premises_p_value(0.9, 40, 1.0) == pytest.approx(ss.chi2.cdf(0.9 * 40, 40))


def test_checks_name_the_argument_and_range():
    assert checks.count("n", 1e6) == 10**6
    for fn, args, msg in [(checks.count, ("n", 1.5), "n must be an integer"),
                          (checks.count, ("n", 1), "n must be an integer >= 2"),
                          (checks.positive, ("sigma_max", 0.0), "sigma_max must be > 0"),
                          (checks.positive, ("sigma_max", float("inf")), "sigma_max must be > 0"),
                          (checks.fraction, ("M", -1), r"M must be in \[0, 1\]"),
                          (checks.probability, ("P", float("nan")), r"P must be in \(0, 1\)"),
                          (checks.non_negative, ("eps_ref", "a"), "eps_ref must be a number")]:
        with pytest.raises(ValueError, match=msg):
            fn(*args)


@given(st.integers(0, 2**31 - 1), st.sampled_from(["regular", "jitter", "holes", "ties", "short"]),
       st.sampled_from([0.0, 1717200000.0, -3.3]))
@settings(max_examples=80, deadline=None)
def test_median_step_is_numpys_median_of_the_steps(seed, kind, shift):
    """stats.steps.median_step equals np.median(np.diff(t - shift)) exactly, on stamps where the
    counting check holds (regular, ties) and where it falls back (jitter, holes)."""
    from headcheck.stats.steps import median_step

    rng = np.random.default_rng(seed)
    n = 3 if kind == "short" else int(rng.integers(5000, 40000))
    t = 1717200000.0 + np.arange(n) * 0.02
    if kind == "jitter":
        t = t + rng.normal(0, 0.003, n)
        t.sort()
    elif kind == "holes":
        t = np.delete(t, rng.choice(n, n // 3, replace=False))
    elif kind == "ties":
        t = np.round(t, 1)
    want = float(np.median(np.diff(t - shift)))
    got = median_step(t, shift)
    assert got == want or (np.isnan(got) and np.isnan(want))


@settings(max_examples=40, deadline=None)
@given(st.integers(2, 30_000), st.sampled_from(["regular", "two steps", "jitter", "a gap", "a nan"]),
       st.integers(0, 2**32 - 1))
def test_median_step_and_range_is_numpys_median_min_and_max_of_the_steps(n, kind, seed):
    """One pass for the median step and the step range: np.median, np.min and np.max of
    np.diff(t), on regular stamps (the counting path) and irregular ones (the fallback)."""
    from headcheck.stats.steps import median_step_and_range

    rng = np.random.default_rng(seed)
    d = np.full(n - 1, 0.02)
    if kind == "two steps":
        d = rng.choice([0.01, 0.02], n - 1)
    elif kind == "jitter":
        d = 0.02 + rng.normal(0, 1e-4, n - 1)
    elif kind == "a gap":
        d[rng.integers(0, n - 1)] = 5.0
    t = 1.7e9 + np.r_[0.0, np.cumsum(d)]
    if kind == "a nan":
        t[rng.integers(0, n)] = np.nan
    med, lo, hi = median_step_and_range(t)
    steps = np.diff(t)
    for got, want in ((med, np.median(steps)), (lo, np.min(steps)), (hi, np.max(steps))):
        assert got == want or (np.isnan(got) and np.isnan(want))
