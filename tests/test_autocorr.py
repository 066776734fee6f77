"""Tests of headcheck.stats.autocorr against direct numpy sums and exact AR(1) values."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.signal import lfilter

from headcheck.errors import HeadcheckError
from headcheck.stats import autocorr as ac


def ar1(rng, rho, n):
    e = rng.standard_normal(n) * math.sqrt(1 - rho * rho)
    return lfilter([1.0], [1.0, -rho], e)


def direct_acov(d, segs, maxlag):
    """sum_seg sum_i d_i d_{i+k} / N by explicit dot products (independent of any FFT)."""
    N = sum(b - a for a, b in segs)
    out = np.zeros(maxlag + 1)
    for a, b in segs:
        s = d[a:b]
        for k in range(min(maxlag, s.size - 1) + 1):
            out[k] += s[: s.size - k] @ s[k:]
    return out / N


@pytest.mark.parametrize("n,segs,maxlag", [
    (700_001, None, 300),                              # blocked, several chunks, partial block
    (50_000, [(0, 20_000), (20_500, 50_000)], 1000),   # blocked per segment
    (3_000, [(0, 1_000), (1_200, 3_000)], 2_000),      # long lags: one FFT per segment
])
def test_autocovariance_matches_direct_sums(n, segs, maxlag):
    rng = np.random.default_rng(81)
    x = ar1(rng, 0.95, n) + 3.0
    sg = [(0, n)] if segs is None else segs
    got = ac.autocovariance(x, maxlag, segs)
    mean = np.concatenate([x[a:b] for a, b in sg]).mean()
    want = direct_acov(x - mean, sg, min(maxlag, max(b - a for a, b in sg) - 1))
    # rounding only: FFT error ~ eps log2(n) gamma(0)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12 * want[0])
    # demean=False takes x as centred
    np.testing.assert_allclose(ac.autocovariance(x - mean, maxlag, segs, demean=False), want,
                               rtol=0, atol=1e-12 * want[0])
    # ... or x - shift: the subtraction is done while the transform reads x, the same numbers
    np.testing.assert_array_equal(ac.autocovariance(x, maxlag, segs, demean=False, shift=mean),
                                  ac.autocovariance(x - mean, maxlag, segs, demean=False))


def test_many_short_segments_packed_equal_direct_sums():
    """More than 16 segments are packed with zero gaps into one transform: still no product
    across segments."""
    rng = np.random.default_rng(5)
    lens = rng.integers(2, 60, 300)
    gaps = rng.integers(0, 5, 300)
    segs, at = [], 0
    for L, g in zip(lens, gaps):
        segs.append((at, at + int(L)))
        at += int(L) + int(g)
    d = ar1(rng, 0.7, at)
    got = ac.autocovariance(d, 40, segs, demean=False)
    want = direct_acov(d, segs, 40)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12 * want[0])
    np.testing.assert_array_equal(ac.autocovariance(d + 2.5, 40, segs, demean=False, shift=2.5),
                                  ac.autocovariance((d + 2.5) - 2.5, 40, segs, demean=False))


def test_autocovariance_ignores_samples_outside_segments():
    rng = np.random.default_rng(3)
    x = rng.standard_normal(2000)
    y = x.copy()
    y[900:1100] = 1e6  # a gap filled with junk
    segs = [(0, 900), (1100, 2000)]
    np.testing.assert_allclose(ac.autocovariance(x, 50, segs), ac.autocovariance(y, 50, segs),
                               rtol=1e-12)


def test_cross_covariance_matches_direct_sums_and_autocovariance():
    rng = np.random.default_rng(4)
    n = 3000
    Y = np.vstack([ar1(rng, 0.8, n), rng.standard_normal(n), ar1(rng, -0.5, n)])
    Y[1] += 0.5 * Y[0]
    Y -= Y.mean(axis=1, keepdims=True)
    segs = [(0, 1200), (1300, 3000)]
    G = ac.cross_covariance(Y, 40, segs)
    N = 1200 + 1700
    for h in (0, 1, 7, 40):
        want = np.zeros((3, 3))
        for a, b in segs:
            for u in range(3):
                for v in range(3):
                    want[u, v] += Y[u, a + h : b] @ Y[v, a : b - h]
        np.testing.assert_allclose(G[h], want / N, rtol=0, atol=1e-12)
    for u in range(3):
        np.testing.assert_allclose(G[:, u, u], ac.autocovariance(Y[u], 40, segs, demean=False),
                                   rtol=0, atol=1e-12)


@pytest.mark.parametrize("rho", [0.0, 0.5, 0.9])
def test_integrated_time_ar1_exact(rho):
    """AR(1): tau_x = (1 + rho) / (1 - rho), tau_var = (1 + rho^2) / (1 - rho^2)."""
    rng = np.random.default_rng(int(rho * 100) + 7)
    n = 400_000
    x = ar1(rng, rho, n)
    tx = (1 + rho) / (1 - rho)
    tv = (1 + rho * rho) / (1 - rho * rho)
    # sd of an estimated tau ~ tau sqrt(2 (2M + 1) / n) (Sokal's variance formula) with the
    # window M <= 5..10 tau: ~0.02 tau here, so 4 sd = 8 %, plus Geyer's small downward bias
    got_x = ac.integrated_time(x, kind="mean")
    got_v = ac.integrated_time(x, kind="variance")
    assert got_x.converged and got_v.converged
    assert got_x.tau == pytest.approx(tx, rel=0.10)
    assert got_v.tau == pytest.approx(tv, rel=0.10)
    assert ac.n_effective(x) == pytest.approx(n / got_x.tau, rel=1e-12)
    assert ac.n_effective(x, kind="variance") == pytest.approx(n / got_v.tau, rel=1e-12)


def test_sokal_window_on_exact_ar1_terms():
    """On the exact rho(k) = r^k the window is the first M with M >= 5 tau(M), by hand."""
    r = 0.8
    rho = r ** np.arange(200)
    w = ac.sokal_window(rho)
    cum = 1.0
    for M in range(1, 200):
        cum += 2.0 * r**M
        if M >= 5.0 * cum:
            break
    assert w.converged and w.window == M and w.tau == pytest.approx(cum, rel=1e-12)
    # not found inside the terms: the last lag, converged False
    w2 = ac.sokal_window(rho[:10])
    assert not w2.converged and w2.window == 9
    assert w2.tau == pytest.approx(1 + 2 * sum(r**k for k in range(1, 10)), rel=1e-12)


def test_initial_sequence_by_hand():
    # pairs 1.5, 0.375, -0.3: the sum stops at the third pair
    w = ac.initial_sequence([1.0, 0.5, 0.25, 0.125, -0.1, -0.2])
    assert (w.tau, w.window, w.converged) == (pytest.approx(2.75), 5, True)
    # a non-monotone sequence is cut to its running minimum: pairs 1.2, 0.1, 0.4, -0.1
    w = ac.initial_sequence([1.0, 0.2, 0.05, 0.05, 0.3, 0.1, -0.05, -0.05])
    assert w.tau == pytest.approx(2 * (1.2 + 0.1 + 0.1) - 1)


def test_variance_time_applies_bartlett():
    rho = 0.5 ** np.arange(100)
    w = ac.sokal_window(rho * rho)
    v = ac.variance_time(rho, 1000)
    assert v.tau == pytest.approx(w.tau / (1 + 2 * w.window / 1000))
    assert ac.variance_time(np.r_[1.0, np.zeros(50)], 10).tau == 1.0  # kept >= 1


@pytest.mark.parametrize("kind", ["ar1", "slow_sine"])
def test_lazy_autocovariance_gives_the_full_lag_statistics(kind):
    rng = np.random.default_rng(82)
    n = 400_000
    if kind == "ar1":
        d = ar1(rng, 0.99, n)
    else:  # rho stays positive for ~1e5 lags: the lag-limited tries cannot decide
        d = rng.standard_normal(n) + 3 * np.sin(2 * np.pi * np.arange(n) / 4e5)
    need = ac.combine_needs(ac.sokal_need, ac.geyer_need)
    full = ac.autocovariance(d, n // 4)
    lazy = ac.autocovariance(d, n // 4, need=need)
    rf, rl = full / full[0], lazy / lazy[0]
    if kind == "ar1":
        assert lazy.size < full.size  # the cheap path was taken ...
    else:
        assert lazy.size == full.size  # ... and here it was not
    for rule in (lambda r: ac.sokal_window(r * r), ac.initial_sequence):
        a, b = rule(rf), rule(rl)
        assert (a.window, a.converged) == (b.window, b.converged)
        assert b.tau == pytest.approx(a.tau, rel=1e-12)


@pytest.mark.parametrize("phi, skipped", [(0.0, False), (0.3, False), (0.998, True)])
def test_the_probe_skips_only_a_first_try_that_would_fail_and_keeps_the_statistics(phi, skipped, monkeypatch):
    """A long series first tries the first lazy lag range on a probe: a correlation far longer
    than that range (AR(0.998): tau ~ 1000, Sokal's window ~5000 lags) skips the whole-series try
    at LAZY_LAGS[0]; a short one (white, AR(0.3)) keeps it. The rule's statistics are those of
    the full lag range either way."""
    rng = np.random.default_rng(83)
    n = ac.PROBE_RATIO * ac.PROBE_LAGS_FACTOR * ac.LAZY_LAGS[0] + 5000
    d = ar1(rng, phi, n) if phi else rng.standard_normal(n)
    d -= d.mean()
    need = ac.combine_needs(ac.sokal_need, ac.geyer_need)
    tries = []
    real = ac._acov_segments

    def spy(x, segs, m, shift):
        tries.append((sum(b - a for a, b in segs), m))
        return real(x, segs, m, shift)

    monkeypatch.setattr(ac, "_acov_segments", spy)
    lazy = ac.autocovariance(d, n // 4, demean=False, need=need)
    monkeypatch.setattr(ac, "_acov_segments", real)
    first_full = (n, ac.LAZY_LAGS[0]) in tries
    assert tries[0] == (ac.PROBE_LAGS_FACTOR * ac.LAZY_LAGS[0], ac.LAZY_LAGS[0])  # the probe
    assert first_full is not skipped
    full = ac.autocovariance(d, min(n // 4, 40_000), demean=False)
    rf, rl = full / full[0], lazy / lazy[0]
    for rule in (lambda r: ac.sokal_window(r * r), ac.initial_sequence):
        a, b = rule(rf), rule(rl)
        assert (a.window, a.converged) == (b.window, b.converged)
        assert b.tau == pytest.approx(a.tau, rel=1e-12)


def test_bad_segments_are_refused():
    x = np.zeros(10)
    with pytest.raises(HeadcheckError, match="outside"):
        ac.autocovariance(x, 3, [(0, 11)])
    with pytest.raises(HeadcheckError, match="overlap"):
        ac.autocovariance(x, 3, [(0, 6), (5, 10)])
    with pytest.raises(HeadcheckError, match="unknown kind"):
        ac.integrated_time(x + np.arange(10), kind="median")


def test_fast_len_is_the_smallest_5_smooth_length():
    def smooth(v):
        for p in (2, 3, 5):
            while v % p == 0:
                v //= p
        return v == 1
    for n in list(range(1, 400)) + [2_160_001, 2_700_001, 4_320_001]:
        m = ac.fast_len(n)
        assert m >= n and smooth(m)
        assert not any(smooth(v) for v in range(n, m))  # nothing smaller in between


def test_coarse_long_lags_keep_the_sums_and_the_window_of_the_full_computation():
    """coarse_beyond=K: lags past K from block means. On white noise + a short AR(0.99) + a
    slow sinusoid carrying half the variance (Sokal's window on rho^2 closes only at ~51 000
    lags, rho stays large to ~36 000): the first K lags are exact, the others within the
    estimator's own noise (5 / sqrt(n) of gamma(0)), and the statistics the error law takes from
    them -- Sokal's window, sum rho^4 over all lags, where |rho| first drops below 0.05 -- are
    those of the full computation (the crossing within the noise over the slope of rho)."""
    rng = np.random.default_rng(87)
    n = 600_000
    k = np.arange(n)
    d = (rng.standard_normal(n) + 0.3 * ar1(rng, 0.99, n)
         + 1.5 * np.sin(2 * np.pi * k / 150_000 + 0.3))
    d -= d.mean()
    K = 1 << 14
    full = ac.autocovariance(d, n // 4, demean=False)
    co = ac.autocovariance(d, n // 4, demean=False, need=lambda r: r.size + 1, coarse_beyond=K)
    assert co.size == full.size
    np.testing.assert_allclose(co[: K + 1], full[: K + 1], rtol=0, atol=1e-12 * full[0])
    assert np.max(np.abs(co[K + 1 :] - full[K + 1 :])) < 5 / math.sqrt(n) * full[0]
    assert np.max(np.abs(co[K + 1 :] - full[K + 1 :])) > 0  # the coarse path was taken
    rf, rc = full / full[0], co / co[0]
    wf, wc = ac.sokal_window(rf * rf), ac.sokal_window(rc * rc)
    assert wf.converged and wf.window > 3 * K  # the window lies in the coarse lags
    assert (wc.window, wc.converged) == (wf.window, wf.converged)
    assert wc.tau == pytest.approx(wf.tau, rel=1e-4)
    assert np.sum(rc[1:] ** 4) == pytest.approx(np.sum(rf[1:] ** 4), rel=1e-4)
    cf, cc = (int(np.nonzero(np.abs(r) < 0.05)[0][0]) for r in (rf, rc))
    assert cf > K and abs(cc - cf) < 200  # noise 1/sqrt(n) over the slope 2e-5 per lag: ~60
    # a rule decided within K exact lags never uses the block means
    ex = ac.autocovariance(d, n // 4, demean=False, need=lambda r: 0, coarse_beyond=K)
    assert ex.size <= K + 1
    np.testing.assert_allclose(ex, full[: ex.size], rtol=0, atol=1e-12 * full[0])


def test_checked_coarse_lags_keep_sokal_sum_or_fall_back_to_exact():
    """coarse_tol: the block-mean lags (b = 3 here) are kept only when their sum of rho^2 on the
    exact lags (K/2, K] matches within COARSE_TOL x its relative sd. A slow AR(0.9999) with a
    400-lag oscillation (Sokal's window on rho^2 at ~32 600 lags, in the coarse range): kept,
    and tau_var, the window and convergence are those of the full computation (tau within
    0.05 of its own sd tau sqrt(2 (2M + 1) / n), the window within 0.1 %). The same with a
    6-lag oscillation, which blocks of 3 samples wash out (the unchecked coarse path moves
    tau_var by > 10 %): refused, and every lag is the exact one."""
    rng = np.random.default_rng(88)
    n, K = 600_000, 1 << 14
    k = np.arange(n)
    for P, amp, kept in ((400.0, 0.5, True), (6.0, 1.0, False)):
        d = (0.3 * rng.standard_normal(n) + ar1(rng, 0.9999, n)
             + amp * np.sin(2 * np.pi * k / P + 0.7))
        d -= d.mean()
        full = ac.autocovariance(d, n // 4, demean=False)
        kw = dict(demean=False, need=ac.sokal_need, coarse_beyond=K,
                  coarse_blocks=ac.COARSE_FINE_BLOCKS)
        ch = ac.autocovariance(d, n // 4, coarse_tol=ac.COARSE_TOL, **kw)
        un = ac.autocovariance(d, n // 4, **kw)
        assert ch.size == un.size == full.size
        wf, wc, wu = (ac.variance_time(g / g[0], n) for g in (full, ch, un))
        assert wf.converged and wf.window > K  # the window lies in the coarse lags
        sd = wf.tau * math.sqrt(2 * (2 * wf.window + 1) / n)
        np.testing.assert_allclose(ch[: K + 1], full[: K + 1], rtol=0, atol=1e-12 * full[0])
        if kept:
            assert np.max(np.abs(ch[K + 1 :] - full[K + 1 :])) > 0  # the block means were used
            assert abs(wc.tau - wf.tau) < 0.05 * sd  # (Bartlett's sd of tau: the estimate's own noise)
            assert abs(wc.tau / wf.tau - 1) < 0.01  # and a fixed bound, independent of the check's rule
            assert wc.converged and abs(wc.window - wf.window) <= 1e-3 * wf.window
        else:
            assert abs(wu.tau / wf.tau - 1) > 0.1  # what the check prevents
            np.testing.assert_allclose(ch, full, rtol=0, atol=1e-12 * full[0])
            assert (wc.tau, wc.window) == pytest.approx((wf.tau, wf.window), rel=1e-12)
