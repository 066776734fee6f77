"""Tests of headcheck.diagnostics against seeded simulations with known truth.

Monte Carlo tolerances are derived in the comments: for R replicates the sample sd of D~_x has
relative standard error ~ 1/sqrt(2(R-1)) (Gaussian-like D~_x), a proportion has binomial
standard error sqrt(p(1-p)/R); we allow 4 standard errors unless stated.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy import stats
from scipy.signal import lfilter

from headcheck import diagnostics as dg
from headcheck.diagnostics._run import fit_sines_both
from headcheck.diagnostics.allan import _oadev_freq


def ar1(rng, rho, n, R=None, sd=1.0):
    """Stationary AR(1) series with marginal sd `sd` (R rows if R is given)."""
    shape = (n,) if R is None else (R, n)
    e = rng.standard_normal(shape) * math.sqrt(1.0 - rho * rho)
    e[..., 0] = rng.standard_normal(shape[:-1]) if R is not None else rng.standard_normal()
    return sd * lfilter([1.0], [1.0, -rho], e, axis=-1)


# ----------------------------------------------------------------------------------------------
# 1. variance uncertainty
# ----------------------------------------------------------------------------------------------

@pytest.mark.parametrize("rho,n,R,seed", [(0.9, 20_000, 300, 11), (0.99, 100_000, 200, 12)])
def test_variance_uncertainty_ar1_matches_monte_carlo(rho, n, R, seed):
    rng = np.random.default_rng(seed)
    x = ar1(rng, rho, n, R)
    v = x.var(axis=1, ddof=1)
    res = [dg.variance_uncertainty(xi) for xi in x]
    sd_true = v.std(ddof=1)
    sd_est = np.mean([math.sqrt(r.var_dx) for r in res])
    sd_iid = np.mean([math.sqrt(r.var_dx_iid) for r in res])
    # exact asymptotic value for a Gaussian AR(1): D(D~) = (2/n) (1 + rho^2) / (1 - rho^2)
    sd_theory = math.sqrt(2.0 / n * (1 + rho**2) / (1 - rho**2))
    tol = 4.0 / math.sqrt(2.0 * (R - 1))  # 4 SE of the MC sd (the estimate's own SE is ~10x less)
    assert abs(sd_true / sd_theory - 1) < tol  # the simulation itself is right
    assert abs(sd_est / sd_true - 1) < tol
    # the paper's iid value understates the spread by sqrt((1+rho^2)/(1-rho^2)) = 3.1, 9.97
    assert sd_iid / sd_true < 0.45
    ntrue = n * (1 - rho**2) / (1 + rho**2)
    neff = np.mean([r.n_eff for r in res])
    assert abs(neff / ntrue - 1) < 0.15  # n_eff is var_iid/var_dx up to the kurtosis noise
    # coverage of 1-sigma and 3-sigma (99.73 %) statements built on var_dx
    z = (v - 1.0) / np.array([math.sqrt(r.var_dx) for r in res])
    p1 = 2 * stats.norm.cdf(1) - 1
    assert abs(np.mean(np.abs(z) < 1) - p1) < 4 * math.sqrt(p1 * (1 - p1) / R)
    # 3-sigma misses: nominal rate 0.0027, expected < 1 miss; P(X >= 6 | p = 0.0027) < 1e-3
    assert np.sum(np.abs(z) >= 3) <= 5
    # the iid statement covers badly
    z_iid = (v - 1.0) / np.array([math.sqrt(r.var_dx_iid) for r in res])
    assert np.mean(np.abs(z_iid) < 3) < 0.9


def test_variance_uncertainty_white_equals_iid():
    rng = np.random.default_rng(3)
    x = rng.standard_normal((200, 10_000))
    res = [dg.variance_uncertainty(xi) for xi in x]
    infl = np.array([r.var_dx / r.var_dx_iid for r in res])
    # For white noise tau_var = 1 up to the noise of the Sokal sum (~2M/n): a few per cent.
    assert abs(np.median(infl) - 1) < 0.05
    sd_true = x.var(axis=1, ddof=1).std(ddof=1)
    sd_est = np.mean([math.sqrt(r.var_dx) for r in res])
    assert abs(sd_est / sd_true - 1) < 4 / math.sqrt(2 * 199)


def test_variance_uncertainty_uniform_law_uses_fourth_moment():
    # uniform white: D(D~) = (mu4 - mu2^2)/n = (9/5 - 1) D^2 / n, formula (15); (11) says 2 D^2/n
    rng = np.random.default_rng(4)
    n = 20_000
    r = dg.variance_uncertainty(rng.uniform(-1, 1, n))
    D = 1 / 3
    assert abs(r.var_dx / (0.8 * D * D / n) - 1) < 0.1
    assert abs(r.var_dx_iid / (2 * D * D / n) - 1) < 0.05


def test_variance_uncertainty_obm_agrees_with_acf():
    rng = np.random.default_rng(5)
    x = ar1(rng, 0.95, 200_000)
    a = dg.variance_uncertainty(x, method="acf")
    b = dg.variance_uncertainty(x, method="obm")
    assert b.method == "obm"
    # batch means with ~sqrt(n) batches: relative sd of the estimate ~ sqrt(4 b/ (3 n)) ~ 10 %
    assert abs(b.var_dx / a.var_dx - 1) < 0.4


def test_obm_is_the_batch_means_formula_over_segments():
    """Overlapping batch means, batch by batch: b/nb sum (mean of batch - pooled mean)^2 n/(n-b),
    over every whole batch within a segment, divided by n."""
    from headcheck.diagnostics import variance as vmod

    rng = np.random.default_rng(8)
    y = rng.standard_normal(700) ** 2
    segs, b = [(0, 300), (300, 305), (305, 700)], 37  # the middle segment is shorter than a batch
    ybar = y.mean()
    means = [y[i:i + b].mean() - ybar for a, c in segs if c - a >= b + 1 for i in range(a, c - b + 1)]
    want = b * float(np.sum(np.square(means))) / len(means) * 700 / (700 - b) / 700
    assert math.isclose(vmod._obm_var(y, segs, b), want, rel_tol=1e-10)
    assert math.isnan(vmod._obm_var(y, [(0, 30)], 37))


def test_segments_ignore_gaps():
    rng = np.random.default_rng(6)
    x1, x2 = ar1(rng, 0.9, 30_000), ar1(rng, 0.9, 30_000)
    x = np.concatenate([x1, x2])
    a = dg.variance_uncertainty(x, segments=[(0, 30_000), (30_000, 60_000)])
    b = dg.variance_uncertainty(x)
    # the join adds one spurious product per lag: negligible, both close to the true 9.53
    assert abs(a.tau_var / 9.53 - 1) < 0.25 and abs(b.tau_var / 9.53 - 1) < 0.25
    # a segment list that leaves out a corrupted middle part gives the clean answer
    bad = x.copy()
    bad[29_000:31_000] = 50.0
    c = dg.variance_uncertainty(bad, segments=[(0, 29_000), (31_000, 60_000)])
    assert c.n == 58_000 and abs(c.var - 1) < 0.1
    with pytest.raises(dg.HeadcheckError):
        dg.variance_uncertainty(x, segments=[(0, 40_000), (30_000, 60_000)])


def test_mean_uncertainty_ar1():
    rng = np.random.default_rng(7)
    rho, n, R = 0.95, 20_000, 200
    x = ar1(rng, rho, n, R)
    sds = np.array([dg.mean_uncertainty(xi).sd for xi in x])
    sd_true = x.mean(axis=1).std(ddof=1)
    theory = math.sqrt((1 + rho) / (1 - rho) / n)
    tol = 4 / math.sqrt(2 * (R - 1))
    assert abs(sd_true / theory - 1) < tol
    assert abs(sds.mean() / sd_true - 1) < tol + 0.05  # + Geyer's small downward bias at n_eff=500


def test_to_dict_json_ready():
    r = dg.variance_uncertainty(np.random.default_rng(8).standard_normal(1000))
    d = r.to_dict()
    json.dumps(d)
    assert d["n"] == 1000 and isinstance(d["converged"], bool)


# ----------------------------------------------------------------------------------------------
# 2. periodic components
# ----------------------------------------------------------------------------------------------

P_S = dg.SCHULER_PERIOD_S
DT = 10.0  # s; 7 Schuler periods at 0.1 Hz are 3545 samples, enough for these checks


def _schuler_runs(rng, R, amp, random_amp, n_periods=7.0, noise=1.0):
    n = int(n_periods * P_S / DT)
    t = np.arange(n) * DT
    x = noise * rng.standard_normal((R, n))
    ph = rng.uniform(0, 2 * np.pi, R)
    if random_amp:  # Gaussian quadratures with variance amp^2/2: E(A^2)/2 = amp^2/2
        a, b = rng.standard_normal((2, R)) * amp / math.sqrt(2)
    else:
        a, b = amp * np.cos(ph), amp * np.sin(ph)
    w = 2 * np.pi / P_S
    x += a[:, None] * np.cos(w * t) + b[:, None] * np.sin(w * t)
    return t, x


def test_schuler_detected_and_amplitude_recovered():
    rng = np.random.default_rng(21)
    t, x = _schuler_runs(rng, 20, 0.3, False)
    for xi in x:
        comps = dg.periodic_components(xi, t)
        sch = [c for c in comps if c.label == "schuler"]
        assert len(sch) == 1 and sch[0].removed
        # amplitude sd ~ sqrt(2/n) = 0.024; 5 sd
        assert abs(sch[0].amplitude - 0.3) < 5 * math.sqrt(2 / t.size)
        assert abs(sch[0].n_periods - 7.0) < 0.01


def test_periodic_false_alarm_on_white():
    rng = np.random.default_rng(22)
    R, alpha = 200, 0.01
    n = int(7 * P_S / DT)
    hits = sum(bool(dg.periodic_components(rng.standard_normal(n), DT, alpha=alpha)) for _ in range(R))
    # two families (long periods: Schuler + daily if covered; wave band), each at alpha: nominal
    # <= 2 alpha = 0.02; P(X >= 10 | n=200, p=0.02) = 0.005
    assert hits <= 9


def test_wave_line_detected():
    rng = np.random.default_rng(23)
    n = 20_000
    t = np.arange(n) * 0.5
    x = rng.standard_normal(n) + 0.15 * np.sin(2 * np.pi * t / 8.0)
    comps = dg.periodic_components(x, t)
    wave = [c for c in comps if c.label == "wave"]
    assert len(wave) == 1 and abs(wave[0].period_s - 8.0) < 0.1
    assert not wave[0].removed
    # excess power ~ A^2/2 = 0.01125 (Welch bias and baseline noise: within 40 %)
    assert abs(wave[0].power / 0.01125 - 1) < 0.4


def test_fixed_amplitude_schuler_var_dx_matches_monte_carlo():
    rng = np.random.default_rng(24)
    R = 300
    t, x = _schuler_runs(rng, R, 1.0, False)
    v = x.var(axis=1, ddof=1)
    est = [dg.variance_uncertainty(xi, t=t, periodic=[P_S]) for xi in x]
    sd_true = v.std(ddof=1)
    sd_est = np.mean([math.sqrt(r.var_dx) for r in est])
    assert abs(sd_est / sd_true - 1) < 4 / math.sqrt(2 * (R - 1))
    # the residual is white: tau_var ~ 1
    assert abs(np.median([r.tau_var for r in est]) - 1) < 0.1


def test_random_amplitude_schuler_var_dx_random_amplitude():
    rng = np.random.default_rng(25)
    R = 300
    t, x = _schuler_runs(rng, R, 1.0, True)
    v = x.var(axis=1, ddof=1)
    est = [dg.variance_uncertainty(xi, t=t, periodic=[P_S]) for xi in x]
    true_var = v.var(ddof=1)  # dominated by Var(P) = (E A^2 / 2)^2 = 0.25
    m_rand = np.mean([r.var_dx_random_amplitude for r in est])
    m_fixed = np.mean([r.var_dx for r in est])
    # P is exponential: the MC variance has relative SE sqrt(8/R) = 16 %, the mean of P^2/2
    # sqrt(5/R) = 13 %; 4 combined SE ~ 0.8 on the log scale -> allow a factor 2
    assert 0.5 < m_rand / true_var < 2.0
    assert m_fixed / true_var < 0.1  # the fixed-amplitude figure alone is far too small


# ----------------------------------------------------------------------------------------------
# 3. stationarity
# ----------------------------------------------------------------------------------------------

def test_stationarity_false_alarm_white():
    rng = np.random.default_rng(31)
    R = 200
    fa = sum(not dg.stationarity(rng.standard_normal(4000), 1.0, unit_root_tests=False).stationary
             for _ in range(R))
    assert fa <= 6  # nominal 0.01: P(X >= 7 | 200, 0.01) = 0.005


def test_stationarity_false_alarm_ar1_vs_bartlett():
    rng = np.random.default_rng(32)
    R = 100
    fa = 0
    bart = 0
    for _ in range(R):
        x = ar1(rng, 0.9, 20_000)
        fa += not dg.stationarity(x, 1.0, unit_root_tests=False).stationary
        bart += stats.bartlett(*np.array_split(x, 8)).pvalue < 0.01
    assert fa <= 4  # nominal 0.01: P(X >= 5 | 100, 0.01) = 0.003
    assert bart >= 50  # plain Bartlett, blind to the correlation, rejects stationary AR(1)


def test_stationarity_detects_trend_step_and_variance_change():
    rng = np.random.default_rng(33)
    n = 40_000
    tt = np.arange(n, dtype=float)
    slope = 2e-5  # unit per s; total drift 0.8 sd over the run
    s = dg.stationarity(ar1(rng, 0.9, n) + slope * tt, 1.0)
    assert not s.stationary and s.p_trend < 1e-3
    assert abs(s.trend_slope - slope) < 4 * s.trend_slope_sd
    x = ar1(rng, 0.9, n)
    x[n // 2 :] += 0.4
    assert not dg.stationarity(x, 1.0).stationary
    x = ar1(rng, 0.9, n)
    x[n // 2 :] *= 1.3
    s = dg.stationarity(x, 1.0)
    assert not s.stationary and s.p_var < 1e-3


def test_trend_sd_matches_monte_carlo():
    rng = np.random.default_rng(34)
    R, n = 200, 20_000
    res = [dg.stationarity(ar1(rng, 0.95, n), 1.0, unit_root_tests=False) for _ in range(R)]
    slopes = np.array([r.trend_slope for r in res])
    sds = np.array([r.trend_slope_sd for r in res])
    assert abs(sds.mean() / slopes.std(ddof=1) - 1) < 4 / math.sqrt(2 * (R - 1)) + 0.05


def test_schuler_removal_keeps_stationarity():
    rng = np.random.default_rng(35)
    t, x = _schuler_runs(rng, 1, 1.0, False)
    x = x[0]
    raw = dg.stationarity(x, t)
    rem = dg.stationarity(x, t, remove=[P_S])
    assert rem.stationary
    # left in, the oscillation masquerades as correlation and eats the tests' power
    assert rem.n_eff_segment > 2 * raw.n_eff_segment


# ----------------------------------------------------------------------------------------------
# 4. homogeneity across runs
# ----------------------------------------------------------------------------------------------

def _run_summary(x, t=None, periodic=None):
    vu = dg.variance_uncertainty(x, t=t, periodic=periodic)
    sd = dg.mean_uncertainty(x, t=t, periodic=periodic).sd
    return dict(n=x.size, mean=float(x.mean()), mean_sd=sd, var=vu.var, var_dx=vu.var_dx)


def test_homogeneity_false_alarm_and_step():
    rng = np.random.default_rng(41)
    C, m = 100, 5
    fa_m = fa_v = 0
    for _ in range(C):
        h = dg.homogeneity([_run_summary(ar1(rng, 0.9, 10_000)) for _ in range(m)])
        fa_m += not h.means_equal
        fa_v += not h.var_consistent
    assert fa_m <= 4 and fa_v <= 4  # nominal 0.01: P(X >= 5 | 100, 0.01) = 0.003
    runs = [_run_summary(ar1(rng, 0.9, 10_000)) for _ in range(m)]
    runs[2] = _run_summary(ar1(rng, 0.9, 10_000) + 0.5)  # mean sd per run ~ 0.044
    h = dg.homogeneity(runs)
    assert not h.means_equal and h.recommended_variant == 3 and h.warnings


def test_homogeneity_random_amplitude_between_runs_dominates():
    rng = np.random.default_rng(42)
    t, x = _schuler_runs(rng, 8, 1.0, True)
    h = dg.homogeneity([_run_summary(xi, t, [P_S]) for xi in x])
    assert h.between_run_dominates and h.var_dx_between is not None
    t, x = _schuler_runs(rng, 8, 1.0, False)
    h = dg.homogeneity([_run_summary(xi, t, [P_S]) for xi in x])
    assert h.var_consistent and h.recommended_variant == 2


def test_homogeneity_single_run():
    h = dg.homogeneity([dict(n=10, mean=0.0, mean_sd=1.0, var=1.0, var_dx=0.1)])
    assert h.recommended_variant == 2 and h.warnings
    json.dumps(h.to_dict())


# ----------------------------------------------------------------------------------------------
# 5. error law
# ----------------------------------------------------------------------------------------------

def test_error_law_models():
    rng = np.random.default_rng(51)
    n, s_ref = 200_000, 0.5
    xn = rng.standard_normal(n) - s_ref * rng.standard_normal(n)
    lo = dg.error_law(xn, sigma_ref=s_ref)
    assert lo.recommended_model == "2" and abs(lo.g_t) < 4 * lo.g_t_sd
    assert lo.normal_p > 1e-3
    xu = rng.uniform(-math.sqrt(3), math.sqrt(3), n) - s_ref * rng.standard_normal(n)
    lu = dg.error_law(xu, sigma_ref=s_ref)
    assert lu.recommended_model == "2a" and abs(lu.g_t + 1.2) < 4 * lu.g_t_sd
    xb = rng.standard_normal(n) - rng.uniform(-math.sqrt(3), math.sqrt(3), n) * s_ref
    assert dg.error_law(xb, sigma_ref=s_ref, reference_law="uniform").recommended_model == "2b"
    xl = rng.laplace(size=n) / math.sqrt(2) - s_ref * rng.standard_normal(n)  # g_t = 3
    assert dg.error_law(xl, sigma_ref=s_ref).recommended_model == "empirical"


def test_kurtosis_sd_correlated_monte_carlo():
    rng = np.random.default_rng(52)
    R, n, rho = 200, 20_000, 0.9
    x = ar1(rng, rho, n, R)
    res = [dg.error_law(xi, sigma_ref=0.5) for xi in x]
    g = np.array([r.excess_kurtosis for r in res])
    sd_est = np.mean([r.excess_kurtosis_sd for r in res])
    # Gaussian theory: Var(g2) = 24/n (1 + r^4)/(1 - r^4) -> sd 0.076
    sd_theory = math.sqrt(24 / n * (1 + rho**4) / (1 - rho**4))
    tol = 4 / math.sqrt(2 * (R - 1))
    assert abs(g.std(ddof=1) / sd_theory - 1) < tol + 0.05  # + O(1/n_eff) bias of g2
    assert abs(sd_est / g.std(ddof=1) - 1) < tol + 0.05


# ----------------------------------------------------------------------------------------------
# 6. Allan deviation and 7. diagnose
# ----------------------------------------------------------------------------------------------

def test_allan_white_and_ar1():
    rng = np.random.default_rng(61)
    a = dg.allan(rng.standard_normal(50_000), 10.0)
    # white: adev = sigma / sqrt(tau * rate); slopes ~ -1/2
    k = len(a.taus) // 2
    assert abs(a.adev[k] / (1 / math.sqrt(a.taus[k] * 10.0)) - 1) < 0.15
    assert np.median(a.slopes[:8]) == pytest.approx(-0.5, abs=0.1)
    assert a.correlation_time_s < 0.2
    rho = 0.99
    b = dg.allan(ar1(rng, rho, 200_000), 1.0)
    tau_x = (1 + rho) / (1 - rho)  # integrated correlation time, 199 s at 1 Hz
    assert 0.6 < b.correlation_time_s / tau_x < 1.4


def test_diagnose_end_to_end():
    rng = np.random.default_rng(71)
    n, rate = 200_000, 10.0
    t = np.arange(n) / rate
    x = ar1(rng, 0.99, n) + 0.5 * np.sin(2 * np.pi * t / P_S + 0.3)
    d = dg.diagnose(x, t, sigma_ref=0.7)
    assert d.var_dx > 5 * d.var_dx_iid and d.n_eff < n / 50
    assert [c.label for c in d.periodic if c.removed] == ["schuler"]
    assert d.stationarity.stationary
    assert any("correlated" in w for w in d.warnings) and any("schuler" in w for w in d.warnings)
    assert not any("Schuler periods" in w for w in d.warnings)  # 5.6 h cover 3.9 periods
    short = dg.diagnose(x[: n // 2], t[: n // 2], sigma_ref=0.7)  # 2 periods
    assert any("Schuler periods" in w for w in short.warnings)
    js = json.dumps(d.to_dict())
    assert "NaN" not in js


def test_diagnose_takes_the_callers_moments_of_a_whole_run_only():
    from headcheck.stats import Moments

    rng = np.random.default_rng(74)
    n = 30_000
    t = np.arange(n) / 10.0
    x = ar1(rng, 0.9, n)
    plain = dg.diagnose(x, t, sigma_ref=0.5)
    given = dg.diagnose(x, t, sigma_ref=0.5, moments=Moments.from_array(x))
    assert given.to_dict() == plain.to_dict()  # the same numbers, a pass less
    m = Moments.from_array(x)
    other = Moments(m.n, m.mean, 4.0 * m.m2, 8.0 * m.m3, 16.0 * m.m4)  # of 2 x: it is what is used
    assert dg.diagnose(x, t, sigma_ref=0.5, moments=other).var == pytest.approx(4.0 * plain.var, rel=1e-12)
    short = Moments.from_array(x[:-1])  # another n: ignored
    assert dg.diagnose(x, t, sigma_ref=0.5, moments=short).to_dict() == plain.to_dict()
    segs = [(0, n // 2), (n // 2 + 10, n)]  # not one segment covering x: ignored
    assert (dg.diagnose(x, t, sigma_ref=0.5, segments=segs, moments=other).to_dict()
            == dg.diagnose(x, t, sigma_ref=0.5, segments=segs).to_dict())


def test_diagnose_clean_white_is_quiet():
    rng = np.random.default_rng(72)
    n = 40_000
    d = dg.diagnose(rng.standard_normal(n), 1.0, sigma_ref=0.5)  # 11 h at 1 Hz
    assert d.warnings == ()
    assert d.law.recommended_model == "2"


from hypothesis import given, settings, strategies as st  # noqa: E402


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), scale=st.floats(1e-4, 1e4), shift=st.floats(-1e3, 1e3))
def test_variance_uncertainty_equivariance(seed, scale, shift):
    x = ar1(np.random.default_rng(seed), 0.8, 3000)
    a = dg.variance_uncertainty(x)
    b = dg.variance_uncertainty(scale * x + shift)
    assert b.n_eff == pytest.approx(a.n_eff, rel=1e-6)
    assert b.var_dx == pytest.approx(a.var_dx * scale**4, rel=1e-6)
    assert b.var_dx_iid == pytest.approx(a.var_dx_iid * scale**4, rel=1e-6)


def test_diagnose_with_gaps():
    rng = np.random.default_rng(73)
    n = 60_000
    t = np.arange(n, dtype=float)
    t[30_000:] += 500.0  # a 500 s gap
    x = ar1(rng, 0.9, n)
    x[30_000:] = ar1(rng, 0.9, 30_000)  # no correlation across the gap
    d = dg.diagnose(x, t, sigma_ref=0.5, segments=[(0, 30_000), (30_000, n)])
    assert d.n == n and abs(d.variance.tau_var / 9.53 - 1) < 0.25
    json.dumps(d.to_dict())


# ----------------------------------------------------------------------------------------------
# fast paths (shared fits, chunked Allan sum) agree with
# direct computations
# ----------------------------------------------------------------------------------------------

# (the autocovariance and the window rules are tested in tests/test_autocorr.py)


def test_sine_fits_match_lstsq():
    rng = np.random.default_rng(83)
    n = 50_000
    t = 1000.0 + np.arange(n) * 0.5
    x = ar1(rng, 0.9, n) + 0.4 * np.cos(2 * np.pi * t / P_S) + 1e-4 * t
    periods = [P_S, 3600.0]
    tc = t - t.mean()
    cs = []
    for p in periods:
        cs += [np.cos(2 * np.pi / p * tc), np.sin(2 * np.pi / p * tc)]
    (c0, r0), (c1, r1) = fit_sines_both(x, t, periods)
    for trend, coef, res in ((False, c0, r0), (True, c1, r1)):
        X = np.column_stack([np.ones(n)] + ([tc / np.ptp(t)] if trend else []) + cs)
        want, *_ = np.linalg.lstsq(X, x, rcond=None)  # SVD solution, independent of the code
        np.testing.assert_allclose(coef, want, rtol=1e-9, atol=1e-12)
        # the residual: x minus the sinusoids only (the mean and trend stay in it)
        np.testing.assert_allclose(res, x - X[:, X.shape[1] - 4 :] @ want[-4:], atol=1e-10)


@pytest.mark.parametrize("case", ["uniform", "jitter", "gaps", "slow"])
def test_cos_sin_by_angle_addition_equals_numpy(case):
    """The anchored Taylor steps give np.cos / np.sin of w tc to rounding, and the direct
    functions where a step would be too long (a gap, slow sampling)."""
    from headcheck.diagnostics._run import ANCHOR, cos_sin

    rng = np.random.default_rng(86)
    L = 64 * ANCHOR
    dt = {"uniform": 0.02, "jitter": 0.02, "gaps": 0.02, "slow": 10.0}[case]
    t = 1.7e9 + np.arange(L) * dt
    if case == "jitter":
        t += rng.uniform(-0.004, 0.004, L)
    if case == "gaps":
        t[L // 3 :] += 3600.0
    tc = t - 1.7e9 - 5000.0
    for w in (2 * np.pi / P_S, 2 * np.pi / 86400.0, 2 * np.pi / 7.0):
        c, s, work = np.empty(L), np.empty(L), np.empty(L)
        cos_sin(work, tc, w, c, s)
        np.testing.assert_allclose(c, np.cos(w * tc), rtol=0, atol=2e-14)
        np.testing.assert_allclose(s, np.sin(w * tc), rtol=0, atol=2e-14)


@pytest.mark.parametrize("n,rate", [(3, 1.0), (1000, 0.7), (100_003, 100.0)])
def test_oadev_matches_allantools(n, rate):
    import allantools

    rng = np.random.default_rng(84)
    y = 5.0 + np.cumsum(rng.standard_normal(n)) * 0.01 + rng.standard_normal(n)
    want = allantools.oadev(y, rate=rate, data_type="freq", taus="octave")
    got = _oadev_freq(y, rate)
    for g, w in zip(got, want):
        np.testing.assert_allclose(g, w, rtol=1e-12, atol=0)


def _assert_close(a, b, where):
    """Numbers to 1e-9 relative; strings, flags and None exactly; lists and dicts recursively."""
    if isinstance(b, dict):
        assert isinstance(a, dict) and a.keys() == b.keys(), where
        for k in b:
            _assert_close(a[k], b[k], f"{where}.{k}")
    elif isinstance(b, (list, tuple)):
        assert isinstance(a, (list, tuple)) and len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b)):
            _assert_close(x, y, f"{where}[{i}]")
    elif isinstance(b, (str, bool)) or b is None:
        assert a == b, where
    else:
        assert a == pytest.approx(b, rel=1e-9, abs=1e-300), where


@pytest.mark.parametrize("segments", [None, [(0, 90_000), (90_300, 200_000)]])
def test_diagnose_parts_equal_the_standalone_checks(segments):
    # diagnose shares fits and autocovariances between its steps; the numbers must be those of
    # the public functions called one by one
    rng = np.random.default_rng(85)
    n, rate = 200_000, 10.0
    t = np.arange(n) / rate
    x = ar1(rng, 0.99, n) + 0.5 * np.sin(2 * np.pi * t / P_S + 0.3)
    d = dg.diagnose(x, t, sigma_ref=0.7, segments=segments)
    removed = [c for c in d.periodic if c.removed]
    assert removed  # the shared sinusoid fit is exercised
    kw = dict(segments=segments)
    assert d.periodic == tuple(dg.periodic_components(x, t, **kw))
    parts = [
        (d.variance, dg.variance_uncertainty(x, t=t, periodic=removed, **kw)),
        (d.stationarity, dg.stationarity(x, t, remove=removed, **kw)),
        (d.law, dg.error_law(x, sigma_ref=0.7, **kw)),
    ]
    # the Allan deviation of the residual of an independent (SVD) fit with trend
    idx = np.arange(n) if segments is None else np.concatenate([np.arange(a, b) for a, b in segments])
    tc = t[idx] - t[idx].mean()
    X = np.column_stack([np.ones(idx.size), tc] + [f(2 * np.pi / c.period_s * tc)
                                                   for c in removed for f in (np.cos, np.sin)])
    coef, *_ = np.linalg.lstsq(X, x[idx], rcond=None)
    r = x.copy()
    r[idx] = x[idx] - X[:, 2:] @ coef[2:]
    parts.append((d.allan, dg.allan(r, rate, **kw)))
    for got, want in parts:
        a, b = got.to_dict(), want.to_dict()
        assert a.keys() == b.keys()
        for k in a:
            _assert_close(a[k], b[k], k)
    mu = dg.mean_uncertainty(x, t=t, periodic=removed, **kw)
    sd, neff = mu.sd, mu.n_eff
    assert d.mean_sd == pytest.approx(sd, rel=1e-12) and d.n_eff_mean == pytest.approx(neff, rel=1e-12)


# ----------------------------------------------------------------------------------------------
# statsmodels / scipy computations written out (no heavy imports): same numbers as the originals
# ----------------------------------------------------------------------------------------------

def _unit_root_series():
    rng = np.random.default_rng(91)
    out = []
    for n in (20, 57, 400, 5000):
        e = rng.standard_normal(n)
        out += [e, ar1(rng, 0.7, n), np.cumsum(e), e + np.linspace(0.0, 3.0, n)]
    return out


def test_unit_root_tests_equal_statsmodels():
    import warnings

    from statsmodels.tsa.stattools import adfuller, kpss

    from headcheck.diagnostics._unitroot import adf_level, kpss_level

    for z in _unit_root_series():
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            k = kpss(z, regression="c", nlags="auto")
            a = adfuller(z, maxlag=min(8, z.size // 2 - 3), autolag="AIC")
        ks, kp, kl = kpss_level(z)
        as_, ap, al = adf_level(z, min(8, z.size // 2 - 3))
        assert (kl, al) == (k[2], a[2])  # the same lags chosen
        # rounding only (lstsq vs statsmodels' pinv): 1e-9 relative
        assert ks == pytest.approx(k[0], rel=1e-9) and kp == pytest.approx(k[1], rel=1e-9)
        assert as_ == pytest.approx(a[0], rel=1e-9) and ap == pytest.approx(a[1], rel=1e-9, abs=1e-300)


def test_stationarity_kpss_adf_are_statsmodels_on_its_block_means():
    import warnings

    from statsmodels.tsa.stattools import adfuller, kpss

    rng = np.random.default_rng(92)
    n = 60_000
    x = ar1(rng, 0.95, n) + np.linspace(0.0, 0.3, n)
    st_ = dg.stationarity(x, 1.0)
    L = st_.decimation
    z = x[: n // L * L].reshape(-1, L).mean(axis=1)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert st_.p_kpss == pytest.approx(kpss(z, regression="c", nlags="auto")[1], rel=1e-9)
        assert st_.p_adf == pytest.approx(adfuller(z, maxlag=8, autolag="AIC")[1], rel=1e-9)


def test_distribution_functions_equal_scipy():
    from scipy.signal import welch

    from headcheck.diagnostics import _dist as D

    rng = np.random.default_rng(93)
    for v, df in ((0.5, 1), (3.2, 5), (60.0, 40.5)):
        assert D.chi2_sf(v, df) == pytest.approx(stats.chi2.sf(v, df), rel=1e-12)
    for q, df in ((1e-4, 40.5), (0.5, 7.0), (0.9, 2.0)):
        assert D.chi2_isf(q, df) == pytest.approx(stats.chi2.isf(q, df), rel=1e-12)
    assert D.f_sf(2.5, 2, 14) == pytest.approx(stats.f.sf(2.5, 2, 14), rel=1e-12)
    assert D.norm_sf(2.1) == pytest.approx(stats.norm.sf(2.1), rel=1e-12)
    assert D.norm_isf(0.005) == pytest.approx(stats.norm.isf(0.005), rel=1e-12)
    for n in (20, 57, 5000):
        for z in (rng.standard_normal(n), rng.uniform(size=n), rng.exponential(size=n)):
            assert D.normaltest_p(z) == pytest.approx(stats.normaltest(z).pvalue, rel=1e-9,
                                                      abs=1e-300)
    x = rng.standard_normal(100_003)
    for nper in (256, 999, 1024):
        f0, p0 = welch(x, fs=4.0, nperseg=nper, detrend="constant")
        f1, p1 = D.welch_density(x, 4.0, nper)
        np.testing.assert_allclose(f1, f0, rtol=1e-12)
        np.testing.assert_allclose(p1, p0, rtol=1e-10)


def test_diagnose_imports_no_heavy_statistics_package():
    """Nor scipy.fft (~0.2 s of import): the transforms are numpy.fft."""
    import subprocess
    import sys

    code = ("import sys, numpy as np\nfrom headcheck import diagnostics as dg\n"
            "x = np.random.default_rng(0).standard_normal(20_000)\n"
            "dg.diagnose(x, np.arange(x.size) * 0.5, sigma_ref=0.3)\n"
            "print(sorted(m for m in ('statsmodels', 'scipy.stats', 'scipy.signal', 'allantools',"
            " 'pandas', 'scipy.fft') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         env={**__import__("os").environ, "HEADCHECK_JIT": "0"})
    assert out.stdout.strip() == "[]"


# ----------------------------------------------------------------------------------------------
# issue 12: a check that cannot run says so, never crashes
# ----------------------------------------------------------------------------------------------

def _log(name, t, h):
    from headcheck.readers import HeadingLog

    return HeadingLog(name, t, h, "csv", "h", t.size, {}, {}, {})


def test_reference_in_bursts_does_not_crash():
    """Reference in 1 s bursts every 3 s: 2400 segments of 10 pairs, shorter than two
    correlation times (the old code died in the KPSS block means)."""
    from headcheck.align import align

    rng = np.random.default_rng(0)
    t = np.arange(0.0, 7200.0, 0.1)
    true = (90.0 + 20.0 * np.sin(2 * np.pi * t / 600.0)) % 360.0
    tested = _log("tested", t, (true + 0.05 * ar1(rng, 0.99, t.size)) % 360.0)
    keep = (t % 3.0) < 1.0
    ref = _log("ref", t[keep], (true[keep] + 0.01 * rng.standard_normal(keep.sum())) % 360.0)
    al = align(tested, ref)
    assert len(al.segments) > 1000 and max(b - a for a, b in al.segments) <= 11
    d = dg.diagnose(al.x, al.t, sigma_ref=0.01, segments=al.segments)
    st_ = d.stationarity
    assert not st_.skipped and math.isnan(st_.p_kpss) and "KPSS / ADF not run" in st_.reason
    # the correlation does not die out within 10-sample segments: said, not hidden
    assert dg.RESERVATIONS["window"] in d.reservations
    json.dumps(d.to_dict())


def test_unapplied_clock_offset_does_not_crash():
    """A 0.3 s clock offset left unapplied on a turning ship, reference dropping out 20 s every
    10 min: the difference carries the heading rate, its correlation time exceeds the segments
    (seed 1 crashed the old code)."""
    from headcheck.align import align

    rng = np.random.default_rng(1)
    t = np.arange(0.0, 4 * 3600.0, 1.0)

    def f(tt):
        return (90.0 + 30.0 * np.sin(2 * np.pi * tt / 1200.0)) % 360.0
    tested = _log("tested", t + 0.3, (f(t) + 0.02 * rng.standard_normal(t.size)) % 360.0)
    keep = (t % 600.0) >= 20.0
    ref = _log("ref", t[keep], (f(t[keep]) + 0.01 * rng.standard_normal(keep.sum())) % 360.0)
    al = align(tested, ref)
    d = dg.diagnose(al.x, al.t, sigma_ref=0.01, segments=al.segments)
    st_ = d.stationarity
    assert st_.decimation > max(b - a for a, b in al.segments)  # the blocks did not fit
    assert math.isnan(st_.p_kpss) and "KPSS / ADF not run" in st_.reason
    assert st_.stationary in (True, False)  # the chi-square and trend tests still ran


@pytest.mark.parametrize("case", ["zeros", "constant", "step", "t_constant", "pairs_only"])
def test_degenerate_series_are_reported(case):
    n = 5000
    t = np.arange(n, dtype=float)
    segs = None
    if case == "zeros":  # tested file == reference file
        x = np.zeros(n)
    elif case == "constant":
        x = np.full(n, 0.3)
    elif case == "step":  # noise-free pieces with a jump in the middle
        x = np.r_[np.zeros(n // 2), np.ones(n // 2)]
    elif case == "t_constant":
        x, t = np.random.default_rng(5).standard_normal(n), np.zeros(n)
    else:  # only 2-sample continuous pieces
        x = np.random.default_rng(6).standard_normal(n)
        segs = [(i, i + 2) for i in range(0, n, 2)]
    d = dg.diagnose(x, t, sigma_ref=0.1, segments=segs)
    json.dumps(d.to_dict(), allow_nan=False)
    if case in ("zeros", "constant"):
        assert d.stationarity.skipped and d.stationarity.reason == "the series is constant"
        assert d.stationarity.stationary is None
        assert d.law.skipped and d.allan.skipped and set(d.skipped) >= {"stationarity", "law",
                                                                        "allan"}
        assert d.var_dx == 0.0 and d.periodic == ()
        assert "stationarity not computed: the series is constant" in d.reservations
        assert any("difference series is constant" in w for w in d.warnings)
        # each check called alone says so too
        assert dg.stationarity(x, t).skipped and dg.error_law(x, sigma_ref=0.1).skipped
        assert dg.allan(x, 1.0).skipped and dg.mean_uncertainty(x).sd == 0.0
    elif case == "step":
        assert d.stationarity.stationary is False and d.stationarity.p_mean == 0.0
        assert dg.RESERVATIONS["nonstationary"] in d.reservations
    elif case == "t_constant":
        assert d.skipped["time"] == "time stamps do not increase"
        assert d.stationarity.skipped and d.allan is None and d.periodic == ()
        assert math.isfinite(d.var_dx) and d.n == n  # what needs no time is still there
    else:
        assert d.allan.skipped and "2 samples" in d.allan.reason
        assert math.isfinite(d.n_eff)


# ----------------------------------------------------------------------------------------------
# issue 13: what an honest interval needs
# ----------------------------------------------------------------------------------------------

def test_reservations_name_the_failed_assumptions():
    rng = np.random.default_rng(7)
    # 2 h at 1 Hz with a strong trend: short of 3 Schuler periods, and not stationary
    n = 7200
    x = rng.standard_normal(n) + np.linspace(0.0, 2.0, n)
    d = dg.diagnose(x, 1.0, sigma_ref=0.3)
    assert dg.RESERVATIONS["schuler"] in d.reservations
    assert dg.RESERVATIONS["nonstationary"] in d.reservations
    assert d.n_schuler_periods == pytest.approx(n / dg.SCHULER_PERIOD_S)
    # 12 h of white noise at 1 Hz: none of them
    x = rng.standard_normal(43_200)
    d = dg.diagnose(x, 1.0, sigma_ref=0.3)
    assert d.reservations == () and d.skipped == {}
    # a kurtosis that fits neither law: Student t(4), heavy tails (g = inf)
    x = rng.standard_t(4, 43_200)
    d = dg.diagnose(x, 1.0, sigma_ref=0.1)
    assert d.law.tested_law == "empirical" and dg.RESERVATIONS["law"] in d.reservations
    # a correlation that does not die out within the run
    x = ar1(rng, 0.9999, 20_000)
    d = dg.diagnose(x, 1.0)
    assert not d.variance.converged and dg.RESERVATIONS["window"] in d.reservations
    out = d.to_dict()
    assert isinstance(out["reservations"], list) and "skipped" in out


def test_homogeneity_reservation_between_runs():
    runs = [dict(n=1000, mean=0.0, mean_sd=0.01, var=v, var_dx=1e-4) for v in (1.0, 1.5, 0.7)]
    h = dg.homogeneity(runs)
    assert h.between_run_dominates and h.reservations == (dg.RESERVATIONS["between_runs"],)
    runs = [dict(n=1000, mean=0.0, mean_sd=0.01, var=1.0 + 0.001 * k, var_dx=1e-4)
            for k in range(3)]
    assert dg.homogeneity(runs).reservations == ()


def test_random_amplitude_schuler_power_has_two_dof():
    """Gaussian quadratures of random variance: the fitted power P = A^2/2 ~ E(P) chi^2_2 / 2,
    so 2 E(P)^2 / Var(P) = 2 = the dof the component reports; a fixed amplitude carries many."""
    rng = np.random.default_rng(8)
    R, n = 200, 43_200  # 12 h at 1 Hz
    t = np.arange(n, dtype=float)
    w = 2 * np.pi / dg.SCHULER_PERIOD_S
    pw = {"random": [], "fixed": []}
    for _ in range(R):
        e = 0.05 * rng.standard_normal(n)
        a, b = rng.normal(0.0, 0.5, 2)
        for kind, (ca, cb) in (("random", (a, b)), ("fixed", (0.5, 0.0))):
            comps = dg.periodic_components(e + ca * np.cos(w * t) + cb * np.sin(w * t), t,
                                           include_insignificant=True)
            c = next(c for c in comps if c.label == "schuler")
            assert c.dof == dg.RANDOM_AMPLITUDE_DOF == 2.0
            pw[kind].append(c.power)
    # dof estimate 2 mean^2 / var: for chi^2_2 (exponential) the sample variance's relative sd
    # is sqrt(8 / R) = 0.2, so the estimate's sd is ~0.4; 4 sd = 1.6
    p = np.array(pw["random"])
    dof = 2 * p.mean() ** 2 / p.var(ddof=1)
    assert abs(dof - 2.0) < 1.6
    p = np.array(pw["fixed"])
    assert 2 * p.mean() ** 2 / p.var(ddof=1) > 100


@pytest.mark.parametrize("many", [False, True])
def test_stationarity_fused_passes_equal_direct_numpy(many):
    """The chunked, fused passes (and, with many short segments, the gathered vectorised ones)
    give the piece means, variances and slope of plain numpy."""
    rng = np.random.default_rng(94)
    n = 300_001  # several chunks per piece, partial last chunk
    t = 1.7e9 + np.arange(n) * 0.1  # epoch stamps: centring matters
    x = ar1(rng, 0.9, n) + 1e-5 * (t - t[0])
    segs = ([(a, a + 497) for a in range(0, n - 497, 500)] if many
            else [(0, 150_000), (150_100, n)])
    st_ = dg.stationarity(x, t, segments=segs)
    edges = np.linspace(0, n, 9).astype(int)
    for j in range(8):
        idx = np.concatenate([np.arange(max(a, edges[j]), min(b, edges[j + 1])) for a, b in segs])
        assert st_.segment_means[j] == pytest.approx(x[idx].mean(), rel=1e-10, abs=1e-12)
        assert st_.segment_vars[j] == pytest.approx(x[idx].var(ddof=1), rel=1e-10)
    idx = np.concatenate([np.arange(a, b) for a, b in segs])
    assert st_.trend_slope == pytest.approx(np.polyfit(t[idx] - t[0], x[idx], 1)[0], rel=1e-8)


def test_error_law_long_lags_from_block_means_equal_the_full_computation(monkeypatch):
    """A Schuler oscillation dominating x (as on the 12 h bench pair): Sokal's window on the law's
    rho^2 never closes, so tau4 sums rho^4 over all n/4 lags and the normality test's stride is
    where |rho| first drops below 0.05 (~P/4). The lags beyond LAW_EXACT_LAGS come from block
    means; the kurtosis sd and the law are those of the all-lags exact computation, the stride
    within a few lags (the estimation noise over the slope of rho)."""
    import importlib

    law_mod = importlib.import_module("headcheck.diagnostics.law")
    rng = np.random.default_rng(88)
    n, rate = 600_000, 50.0
    t = np.arange(n) / rate
    x = 0.012 * rng.standard_normal(n) + 0.03 * np.sin(2 * np.pi * t / P_S + 0.7)
    fast = dg.error_law(x, sigma_ref=0.005)
    monkeypatch.setattr(law_mod, "LAW_EXACT_LAGS", 10**9)  # no lazy tries: every lag exact
    full = dg.error_law(x, sigma_ref=0.005)
    assert full.decimation > 16_384  # the crossing lies in the block-mean lags
    assert fast.n_eff_kurtosis == pytest.approx(full.n_eff_kurtosis, rel=1e-4)
    assert fast.excess_kurtosis_sd == pytest.approx(full.excess_kurtosis_sd, rel=1e-4)
    assert fast.g_t_sd == pytest.approx(full.g_t_sd, rel=1e-4)
    assert (fast.tested_law, fast.recommended_model) == (full.tested_law, full.recommended_model)
    assert abs(fast.decimation - full.decimation) <= 100
    assert fast.excess_kurtosis == full.excess_kurtosis  # the moments do not depend on lags


def test_time_bins_of_ordered_stamps_equal_the_bincount_rule():
    """_bins on ordered stamps (binary search of the edges, reduceat) puts every sample in bin
    floor((t - t0) / delta), as the weighted bincount does: the same counts, the same means to
    rounding; stamps on a grid put many samples exactly on an edge, repeats and gaps leave
    empty bins."""
    import importlib

    pm = importlib.import_module("headcheck.diagnostics.periodic")
    from headcheck.diagnostics._run import Run

    rng = np.random.default_rng(89)
    for case in range(30):
        n = int(rng.integers(10, 20_000))
        t = 1.7e9 + np.cumsum(rng.choice([0.02, 0.1, 5.0, 0.0], n, p=[0.9, 0.05, 0.03, 0.02]))
        if case % 2 == 0:
            t = np.round(t / 0.01) * 0.01
        x = rng.standard_normal(n)
        delta = float(rng.choice([0.04, 0.1, 0.5, P_S / 32]))
        xb, tb, cnt = pm._bins(Run(x, None, t, need_t=True), delta)
        b = ((t - t[0]) / delta).astype(np.int64)
        c = np.bincount(b).astype(float)
        keep = c > 0
        np.testing.assert_array_equal(cnt, c[keep])
        np.testing.assert_allclose(xb, np.bincount(b, weights=x)[keep] / c[keep], rtol=0, atol=1e-12)
        np.testing.assert_allclose(tb, np.bincount(b, weights=t)[keep] / c[keep], rtol=1e-14)


@pytest.mark.parametrize("segments", [None, [(0, 120_000), (120_400, 300_000)]])
def test_trend_acf_from_the_pieces_equals_the_direct_one(monkeypatch, segments):
    """The trend test's residual autocovariance derived from the pieces' one (totals, edge
    sums and the cut pairs) gives the stationarity numbers of the direct computation on the
    detrended series; jittered stamps leave a bound above the tolerance and take the direct
    path."""
    import importlib

    stm = importlib.import_module("headcheck.diagnostics.stationarity")
    rng = np.random.default_rng(90)
    n = 300_000
    t = 1000.0 + np.arange(n) * 0.1
    x = ar1(rng, 0.9, n) + 0.5 * rng.standard_normal(n) + 2e-5 * (t - t[0]) + 3.0
    taken = []
    real = stm._shared_ge
    monkeypatch.setattr(stm, "_shared_ge", lambda *a: taken.append(real(*a)) or taken[-1])
    fast = dg.stationarity(x, t, segments=segments).to_dict()
    assert taken and taken[-1] is not None  # the derived path was used
    monkeypatch.setattr(stm, "SHARED_GE_TOL", -1.0)  # every bound too large: the direct path
    direct = dg.stationarity(x, t, segments=segments).to_dict()
    assert taken[-1] is None
    assert fast["p_trend"] < 1e-6  # a real trend: the slope terms matter
    for k in direct:
        _assert_close(fast[k], direct[k], k)
    # stamps with 3 ms jitter and a large trend: the jitter bound refuses the derived path
    monkeypatch.undo()
    monkeypatch.setattr(stm, "_shared_ge", lambda *a: taken.append(real(*a)) or taken[-1])
    tj = t + rng.uniform(-0.003, 0.003, n)
    dg.stationarity(x + 1e-3 * (t - t[0]), tj, segments=segments)
    assert taken[-1] is None


# ----------------------------------------------------------------------------------------------
# issue 15: long lags from checked block means, the second thread, the trend test's prefixes
# ----------------------------------------------------------------------------------------------

def _long_memory_cases(n):
    """Seeded series whose Sokal window (and Geyer's sequence) need more than the exact lags:
    a slow AR(1), a slow sinusoid + noise + a 300-sample oscillation, a random-walk piece."""
    rng = np.random.default_rng(91)
    k = np.arange(n)
    return {
        "ar1": ar1(rng, 0.99995, n) + 0.2 * rng.standard_normal(n),
        "sine": (np.sin(2 * np.pi * k / 90_000 + 0.3) + 0.5 * rng.standard_normal(n)
                 + 0.3 * np.sin(2 * np.pi * k / 300)),
        "random walk": np.r_[np.zeros(n // 2), 0.01 * np.cumsum(rng.standard_normal(n - n // 2))]
        + rng.standard_normal(n),
    }


@pytest.mark.parametrize("blocks", [None, 1 << 16])
def test_coarse_long_lags_keep_the_variance_mean_and_stationarity_of_the_exact_path(
        monkeypatch, blocks):
    """variance.RESIDUAL_COARSE (lags past 2^14 from checked block means) against every lag
    exact, on series whose windows lie in the coarse lags (b = 3 samples per block, and b = 10
    with 2^16 blocks): tau_var within 1 % of its own sd tau sqrt(2 (2M + 1) / n), the window
    within 0.1 %, convergence, method and the stationarity decision equal, the mean's sd within
    1 % (its Geyer sequence also runs into the coarse lags here; its own relative sd is ~50 %),
    the stationarity p values within 0.05 on the normal-score scale."""
    import importlib

    V = importlib.import_module("headcheck.diagnostics.variance")
    S = importlib.import_module("headcheck.diagnostics.stationarity")
    coarse = dict(V.RESIDUAL_COARSE)
    if blocks is not None:
        coarse["coarse_blocks"] = blocks
    n = 600_000
    t = np.arange(n) / 10.0
    for name, x in _long_memory_cases(n).items():
        got = {}
        for mode, kw in (("coarse", coarse), ("exact", {})):
            monkeypatch.setattr(V, "RESIDUAL_COARSE", kw)
            monkeypatch.setattr(S, "RESIDUAL_COARSE", kw)
            got[mode] = (dg.variance_uncertainty(x), dg.mean_uncertainty(x), dg.stationarity(x, t))
        (vc, mc, sc), (ve, me, se) = got["coarse"], got["exact"]
        assert ve.window > 1 << 15, name  # the window lies in the coarse lags
        assert vc.tau_var != ve.tau_var, name  # the block means were used
        sd = ve.tau_var * math.sqrt(2 * (2 * ve.window + 1) / n)
        assert abs(vc.tau_var - ve.tau_var) < 0.01 * sd, name
        assert vc.var_dx == pytest.approx(ve.var_dx, rel=0.01 * sd / ve.tau_var), name
        assert abs(vc.window - ve.window) <= 1e-3 * ve.window, name
        assert (vc.converged, vc.method) == (ve.converged, ve.method), name
        assert mc.sd == pytest.approx(me.sd, rel=0.01), name
        assert sc.stationary == se.stationary, name
        for p in ("p_mean", "p_var", "p_trend"):
            a, b = getattr(sc, p), getattr(se, p)
            za, zb = (stats.norm.isf(max(v, 1e-300)) for v in (a, b))
            assert abs(za - zb) < 0.05 or a == b, (name, p, a, b)


class _Eager:
    """diagnose's _SecondThread running every job as it is submitted (another serial order)."""

    def submit(self, fn, *args):
        return fn(*args)

    def result(self, got):
        return got

    def shutdown(self):
        pass


class _Late:
    """... every job when its result is asked for (after the variance and the mean)."""

    def submit(self, fn, *args):
        return (fn, args)

    def result(self, job):
        return job[0](*job[1])

    def shutdown(self):
        pass


@pytest.mark.parametrize("kind", ["schuler", "plain", "constant"])
def test_diagnose_on_two_threads_equals_the_serial_orders(monkeypatch, kind):
    """diagnose runs the law, the Allan deviation and the stationarity on a second thread: the
    result (to_dict, skip reasons and their order included) is that of either serial order,
    with a sinusoid removed (the law runs on the second thread), without (the law reuses the
    variance's autocovariance, after it) and on a constant series (every check skipped)."""
    rng = np.random.default_rng(92)
    n, rate = 150_000, 10.0
    t = 1000.0 + np.arange(n) / rate
    x = ar1(rng, 0.95, n, sd=0.02) + 0.01 * rng.standard_normal(n)
    if kind == "schuler":
        x = x + 0.03 * np.sin(2 * np.pi * t / dg.SCHULER_PERIOD_S + 0.5)
    elif kind == "constant":
        x = np.full(n, 0.25)
    segs = [(0, 70_000), (70_200, n)]
    pkg = __import__("headcheck.diagnostics", fromlist=["_SecondThread"])
    monkeypatch.setattr(pkg, "cores", lambda: 2)  # a worker thread even on a one-core machine
    threaded = [dg.diagnose(x, t, sigma_ref=0.005, segments=segs).to_dict() for _ in range(3)]
    if kind == "schuler":
        assert any(c["removed"] for c in threaded[0]["periodic"])
    for serial in (_Eager, _Late):
        monkeypatch.setattr(pkg, "_SecondThread", serial)
        ref = json.dumps(dg.diagnose(x, t, sigma_ref=0.005, segments=segs).to_dict())
        for d in threaded:
            assert json.dumps(d) == ref, serial.__name__


def test_run_cached_is_made_once_for_two_threads():
    """Two threads asking a Run for the same item: one makes it, the other waits for it and
    gets the same object; a maker that raises keeps nothing (the next asker makes it)."""
    import threading

    from headcheck.diagnostics._run import Run

    run = Run(np.arange(10.0))
    calls, inside, release = [], threading.Event(), threading.Event()

    def make():
        calls.append(threading.current_thread().name)
        inside.set()
        release.wait(5.0)  # the second thread asks meanwhile
        return object()

    got = {}
    first = threading.Thread(target=lambda: got.update(a=run.cached("k", make)))
    second = threading.Thread(target=lambda: got.update(b=run.cached("k", make)))
    first.start()
    assert inside.wait(5.0)
    second.start()
    second.join(0.1)
    assert second.is_alive()  # waiting for the first thread's item
    release.set()
    first.join(5.0)
    second.join(5.0)
    assert len(calls) == 1 and got["a"] is got["b"] is run.cached("k", make)

    def fail():
        raise ValueError("degenerate")

    with pytest.raises(ValueError):
        run.cached("j", fail)
    assert run.cached("j", lambda: 3) == 3


def test_trend_acf_from_the_pieces_on_jittered_stamps_uses_the_grid_deviation(monkeypatch):
    """Stamps 0.1 s apart with +-0.1 ms jitter and a real trend: the jitter bound by the steps'
    spread (k x 0.4 ms) refuses the derived trend autocovariance, the bound by the stamps'
    distance from an even grid (<= 0.2 ms) admits it, on the shortest prefix (1024 lags) of the
    pieces' autocovariance; the numbers are those of the direct computation (1e-9)."""
    import importlib

    stm = importlib.import_module("headcheck.diagnostics.stationarity")
    rng = np.random.default_rng(93)
    n = 300_000
    t = 1000.0 + np.arange(n) * 0.1 + rng.uniform(-1e-4, 1e-4, n)
    x = ar1(rng, 0.9, n) + 0.5 * rng.standard_normal(n) + 2e-5 * (t - t[0]) + 3.0
    taken, devs = [], []
    real, real_dev = stm._shared_ge, stm._grid_deviation
    monkeypatch.setattr(stm, "_shared_ge", lambda *a: taken.append(real(*a)) or taken[-1])
    monkeypatch.setattr(stm, "_grid_deviation", lambda *a: devs.append(real_dev(*a)) or devs[-1])
    fast = dg.stationarity(x, t).to_dict()
    assert taken and taken[-1] is not None and devs  # derived, after the spread bound refused
    # each stamp's jitter plus that of the line through the end stamps: at most 2 x 0.1 ms
    assert 5e-5 < devs[-1] <= 2e-4 + 1e-9
    assert taken[-1][2].size == 1025  # the shortest prefix
    assert fast["p_trend"] < 1e-6
    monkeypatch.setattr(stm, "SHARED_GE_TOL", -1.0)
    direct = dg.stationarity(x, t).to_dict()
    assert taken[-1] is None
    for k in direct:
        _assert_close(fast[k], direct[k], k)


def test_time_step_of_a_run_with_a_nan_stamp_is_the_median_of_the_positive_steps():
    """One NaN stamp: the step is np.median of the positive steps and the spread NaN (the fast
    path for increasing stamps must not take a NaN step for a positive one)."""
    from headcheck.diagnostics._run import _dt

    t = 5.0 + np.arange(300) * 0.1
    t[120] = np.nan
    d = np.diff(t)
    step, spread = _dt(t, [(0, t.size)])
    assert step == float(np.median(d[d > 0])) and math.isnan(spread)
    t2 = 5.0 + np.arange(300) * 0.1
    d2 = np.diff(t2)
    assert _dt(t2, [(0, t2.size)]) == (float(np.median(d2)), float(d2.max() - d2.min()))
