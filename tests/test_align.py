"""Tests of headcheck.align: wrap, pairing vs interpolation, gaps, clock offset, accounting, streaming."""

from __future__ import annotations


import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from headcheck.align import align, apply_correction, estimate_offset, read_correction
from headcheck.errors import InputError
from headcheck.readers import HeadingLog, read_heading


ALIGN_REASONS = ("outside_overlap", "in_gap", "unpaired")


def log(t, h, name="log"):
    t = np.asarray(t, dtype=float)
    return HeadingLog(name, t, np.mod(np.asarray(h, dtype=float), 360.0), "csv", "heading", t.size, {}, {}, {})


def accounted(al, tested, reference):
    for name, lg in (("tested", tested), ("reference", reference)):
        lost = sum(al.rejected[name].get(k, 0) for k in ALIGN_REASONS)
        if al.used[name] + lost != lg.t.size:
            return False
    return True


def ship(t, rng=None):
    """A smooth heading history (deg) with turns, crossing north."""
    return 350.0 + 15.0 * np.sin(2 * np.pi * t / 240.0) + 6.0 * np.sin(2 * np.pi * t / 41.0 + 1.0)


# --------------------------------------------------------------------------- wrap


def test_north_crossing_has_no_outliers():
    rng = np.random.default_rng(1)
    sig = 0.02
    tt = np.arange(0, 600, 0.1)
    tr = tt + 0.05  # reference stamps half way between the tested ones
    a = log(tt, ship(tt) + rng.normal(0, sig, tt.size), "tested")
    b = log(tr, ship(tr) + rng.normal(0, sig, tr.size), "reference")
    assert np.any(a.heading > 359) and np.any(a.heading < 1)  # really crosses north
    for kw in ({}, {"interpolate": True}, {"interpolate": True, "offset": "auto"}):
        al = align(a, b, **kw)
        # |x| is bounded by noise plus rate x stamp mismatch (<= 1.1 deg/s x 0.05 s): no 360 jumps
        assert np.max(np.abs(al.x)) < 0.2, kw
        assert np.all((al.x > -180) & (al.x <= 180))
    naive = np.interp(tr, tt, a.heading) - b.heading  # what a heading-unaware pipeline does
    assert np.max(np.abs(naive)) > 90


# --------------------------------------------------------------------------- sigma is not shrunk / factor


def test_pairing_without_interpolation_keeps_variance():
    rng = np.random.default_rng(2)
    n, s_t, s_r = 40000, 0.10, 0.05
    t = np.arange(n) * 0.1
    h0 = np.cumsum(rng.normal(0, 0.02, n)) + 180.0  # true heading, slow random walk
    # same stamps up to small jitter (well inside tolerance)
    a = log(t + rng.uniform(-0.005, 0.005, n), h0 + rng.normal(0, s_t, n))
    b = log(t, h0 + rng.normal(0, s_r, n))
    al = align(a, b, tolerance_s=0.02)
    assert al.n == n and al.interpolation_variance_factor is None
    D = s_t**2 + s_r**2
    se = D * np.sqrt(2.0 / n)  # SE of a normal sample variance
    # jitter adds rate x dt: var(rate) * var(dt) = (0.02^2/0.1^2... ) is < 1e-6 deg^2, far below se
    assert abs(np.var(al.x, ddof=1) - D) < 4 * se


@pytest.mark.parametrize("f", [0.3, 0.5])
def test_interpolation_variance_factor(f):
    rng = np.random.default_rng(3)
    n, T, s_t, s_r = 40000, 0.1, 0.10, 0.02
    tt = np.arange(n) * T
    tr = (np.arange(n - 1) + f) * T
    a = log(tt, 100.0 + 0.05 * tt + rng.normal(0, s_t, n))  # linear heading: interpolation exact for the signal
    b = log(tr, 100.0 + 0.05 * tr + rng.normal(0, s_r, tr.size))
    al = align(a, b, interpolate=True)
    k = (1 - f) ** 2 + f**2
    assert al.method == "interp" and al.interpolation_variance_factor == pytest.approx(k, rel=1e-9)
    D = k * s_t**2 + s_r**2
    g1 = s_t**2 * f * (1 - f)  # lag-1 autocovariance of interpolated noise (MA(1))
    se = np.sqrt(2.0 / al.n * (D**2 + 2 * g1**2))
    assert abs(np.var(al.x, ddof=1) - D) < 4 * se
    # nearest pairing on the same data does not shrink sigma_t
    near = align(a, b, tolerance_s=0.5 * T)
    D0 = s_t**2 + s_r**2
    assert abs(np.var(near.x, ddof=1) - D0) < 4 * D0 * np.sqrt(2.0 / near.n)


# --------------------------------------------------------------------------- gaps and accounting


@pytest.mark.parametrize("interpolate", [False, True])
def test_gap_splits_and_is_counted(interpolate):
    t = np.arange(1000.0)
    keep = (t < 300) | (t >= 320)  # 20 tested samples lost, t = 300..319
    a = log(t[keep], 10 + 0.01 * t[keep], "tested")
    b = log(t + 0.1, 10 + 0.01 * (t + 0.1), "reference")
    al = align(a, b, interpolate=interpolate)
    assert al.gaps == [{"channel": "tested", "start_s": 299.0, "end_s": 320.0, "duration_s": 21.0, "samples_lost": 20}]
    assert len(al.segments) == 2
    s0, s1 = al.segments
    assert al.t[s0[1] - 1] < 300 and al.t[s1[0]] > 319
    assert al.rejected["reference"]["in_gap"] == 20 if not interpolate else al.rejected["reference"]["in_gap"] >= 20
    assert accounted(al, a, b)
    # no pair straddles the gap
    assert not np.any((al.t > 299.5) & (al.t < 319.5))


@given(st.lists(st.tuples(st.integers(0, 400), st.integers(1, 30)), max_size=4),
       st.lists(st.tuples(st.integers(0, 400), st.integers(1, 30)), max_size=4),
       st.floats(0.3, 3.0), st.floats(-20, 20), st.booleans())
@settings(max_examples=60, deadline=None)
def test_every_sample_accounted(holes_a, holes_b, period_b, shift, interpolate):
    ta = np.arange(0, 400, 1.0)
    tb = np.arange(0, 400, period_b) + shift
    ma = np.ones(ta.size, bool)
    for s, L in holes_a:
        ma[s: s + L] = False
    mb = np.ones(tb.size, bool)
    for s, L in holes_b:
        i = int(s / period_b)
        mb[i: i + L] = False
    ta, tb = ta[ma], tb[mb]
    if ta.size < 2 or tb.size < 2:
        return
    a, b = log(ta, 359.5 + 0.01 * ta), log(tb, 359.5 + 0.01 * tb)
    try:
        al = align(a, b, interpolate=interpolate, compensate_rate=False)  # streaming does not compensate
    except InputError:
        return
    assert accounted(al, a, b)
    assert sum(b - a for a, b in al.segments) == al.n
    assert np.all(np.diff(al.t) > 0)


def test_bad_inputs_raise():
    t = np.arange(100.0)
    a = log(t, 10 + 0 * t, "tested.nmea")
    b = log(t + 1000, 10 + 0 * t, "reference.csv")
    with pytest.raises(InputError, match=r"tested.nmea vs reference.csv: no time overlap"):
        align(a, b)
    with pytest.raises(InputError, match="too few samples"):
        align(log([1.0], [2.0], "one.csv"), b)


# --------------------------------------------------------------------------- clock offset


@pytest.mark.parametrize("seed,d", [(4, 0.237), (5, -1.61)])
def test_offset_recovered_within_uncertainty(seed, d):
    rng = np.random.default_rng(seed)
    t = np.arange(0, 3600, 0.1)
    # tested clock runs d ahead: its stamp t shows the heading of true time t - d
    a = log(t, ship(t - d) + rng.normal(0, 0.05, t.size), "tested")
    b = log(t + 0.03, ship(t + 0.03) + rng.normal(0, 0.05, t.size), "reference")
    est, sd = estimate_offset(a, b)
    assert 0 < sd < 0.02
    assert abs(est - d) < 3.5 * sd  # |z| < 3.5 for a correct sd
    none = align(a, b)
    assert none.offset_applied_s == 0.0 and none.time_offset_s == pytest.approx(est)
    auto = align(a, b, offset="auto", interpolate=True)
    assert auto.offset_applied_s == pytest.approx(est)
    # synchronisation dominates var(x) before the offset is applied, not after
    assert none.sync_variance > 0.5 * np.var(none.x)
    assert auto.sync_variance < 0.05 * np.var(auto.x)
    assert np.var(auto.x) < 0.5 * np.var(none.x)


def test_float_offset_applied():
    t = np.arange(0, 600, 0.5)
    a = log(t + 2.0, ship(t), "tested")
    b = log(t, ship(t), "reference")
    al = align(a, b, offset=2.0)
    np.testing.assert_allclose(al.x, 0.0, atol=1e-9)


# --------------------------------------------------------------------------- correction


def test_correction_is_periodic(tmp_path):
    p = tmp_path / "corr.csv"
    p.write_text("heading,correction\n0,1.0\n90,0.0\n180,-1.0\n270,0.0\n")
    table = read_correction(p)
    # between 270 (0.0) and 360 = 0 (1.0): linear through north
    np.testing.assert_allclose(apply_correction([315.0, 359.0, 0.0, 360.0], table),
                               [315.5, (359 + 89 / 90) % 360, 1.0, 1.0])
    rng = np.random.default_rng(6)
    t = np.arange(0, 3000, 1.0)
    h = (t * 0.3) % 360  # turning circle: every heading visited
    rh = np.arange(0, 360, 10.0)
    err = 0.5 * np.cos(np.radians(h))  # heading-dependent error of the tested channel
    a = log(t, h + err + rng.normal(0, 0.01, t.size))
    b = log(t, h)
    raw = align(a, b)
    cor = align(a, b, correction=(rh, -0.5 * np.cos(np.radians(rh))))
    assert np.var(raw.x) > 0.1 and np.var(cor.x) < 2e-4


# streaming: tests/test_stream.py


# --------------------------------------------------------------------------- real data


def _hdt_direct(path):
    """Independent parse: stamp and heading of every $HEHDT line with the stdlib."""
    import datetime as dt

    t, h = [], []
    for ln in open(path):
        stamp, sent = ln.split()
        if sent.startswith("$HEHDT"):
            t.append(dt.datetime.fromisoformat(stamp.replace("Z", "+00:00")).timestamp())
            h.append(float(sent.split(",")[1]))
    return np.array(t), np.array(h)


def test_real_gyro_pair(skq):
    g1p, g2p = skq / "SKQ201822S_gyro_1-2018-12-06", skq / "SKQ201822S_gyro_2-2018-12-06"
    g1, g2 = read_heading(g1p), read_heading(g2p)
    al = align(g1, g2, compensate_rate=False)  # raw nearest pairs, as computed here line by line
    t1, h1 = _hdt_direct(g1p)
    t2, h2 = _hdt_direct(g2p)
    # both gyros send at 2 Hz with stamps ~0.04 s apart: pairs are line by line
    assert np.max(np.abs(t1 - t2)) < 0.1
    x = ((h1 - h2 + 180) % 360) - 180
    assert al.n == x.size == 2000 and len(al.segments) == 1 and al.gaps == []
    assert np.mean(al.x) == pytest.approx(np.mean(x), abs=1e-9)
    assert np.std(al.x, ddof=1) == pytest.approx(np.std(x, ddof=1), rel=1e-9)
    assert accounted(al, g1, g2)
    assert al.time_offset_s is not None and abs(al.time_offset_s) < 0.5


def test_real_seapath_vs_gyro(skq):
    sp = read_heading(skq / "SKQ201822S_ins_seapath_position-2018-12-06")
    g1 = read_heading(skq / "SKQ201822S_gyro_1-2018-12-06")
    al = align(sp, g1)
    assert al.n == 500 and al.slower == "tested"
    assert al.rejected["reference"]["outside_overlap"] > 900  # the Seapath file covers half the gyro log
    assert accounted(al, sp, g1)
    d = al.to_dict()
    assert d["n"] == 500 and d["sd_x"] > 0


# --------------------------------------------------------------------------- exact fast kernels


_special = st.sampled_from([0.0, -0.0, 180.0, -180.0, 359.99999999999994, -1e-300, 1e-300, 179.99999999999997,
                            -179.99999999999997, 360.0, -360.0, np.nan])


@given(st.lists(st.one_of(st.floats(-720, 720, allow_nan=False), _special), min_size=0, max_size=300))
@settings(max_examples=150, deadline=None)
def test_kernels_bitwise_equal_numpy(vals):
    """The memory/speed kernels in align give numpy's (and angles') bits, signed zeros included."""
    from headcheck.align import _fast, rate
    from headcheck.angles import wrap180

    a = np.asarray(vals, dtype=float)

    def same(x, y):
        assert np.array_equal(x, y, equal_nan=True) and np.array_equal(np.signbit(x), np.signbit(y))

    same(_fast.unwrap360(a), np.unwrap(a, period=360.0))
    same(_fast.wrap180_owned(a.copy()), np.asarray(wrap180(a), dtype=float))
    if a.size >= 2:
        x = np.cumsum(np.abs(np.nan_to_num(a)) + 0.5)
        same(rate.gradient(np.nan_to_num(a), x), np.gradient(np.nan_to_num(a), x))
        same(rate.gradient(np.nan_to_num(a), np.arange(a.size) * 0.02), np.gradient(np.nan_to_num(a), np.arange(a.size) * 0.02))


def test_kernels_blocked_paths(monkeypatch):
    """Small blocks: the blocked unwrap (many jumps), gaps and gradient still equal numpy."""
    from headcheck.align import _fast, gaps, rate

    for mod in (_fast, gaps, rate):
        monkeypatch.setattr(mod, "BLOCK", 97)
    rng = np.random.default_rng(5)
    h = np.mod(rng.normal(0, 170, 20011).cumsum(), 360.0)  # thousands of jumps
    np.testing.assert_array_equal(_fast.unwrap360(h), np.unwrap(h, period=360.0))
    t = np.cumsum(rng.exponential(1.0, 20011))
    np.testing.assert_array_equal(gaps.gap_intervals(t, 3.0)[2], np.flatnonzero(np.diff(t) > 3.0))
    np.testing.assert_array_equal(rate.gradient(h, t), np.gradient(h, t))


@given(st.lists(st.floats(0, 50), min_size=1, max_size=60, unique=True),
       st.lists(st.floats(0, 50), min_size=1, max_size=60, unique=True), st.floats(0.01, 3))
@settings(max_examples=150, deadline=None)
def test_nearest_matches_brute_force(ts, tf, tol):
    """Nearest pairing: each faster sample to the closest claimant (ties: nearer, then the
    earlier slow sample); checked against an O(n m) Python loop."""
    from headcheck.align.pairing import nearest

    ts, tf = np.sort(ts), np.sort(tf)
    got, _ = nearest(ts, tf, tol)
    np.testing.assert_array_equal(got, _brute_nearest(ts, tf, tol))


def _brute_nearest(ts, tf, tol):
    """The pairing rule as an O(n m) Python loop: the nearest faster sample (the right one only
    if strictly closer) within tol, each to its closest claimant (ties: the earlier)."""
    claims = {}
    for i, s in enumerate(ts):
        j = int(np.searchsorted(tf, s))
        cands = [k for k in (j - 1, j) if 0 <= k < tf.size]
        k = cands[-1] if len(cands) == 2 and abs(tf[cands[-1]] - s) < abs(s - tf[cands[0]]) else cands[0]
        d = abs(s - tf[k])
        if d <= tol and (k not in claims or (d, i) < claims[k]):
            claims[k] = (d, i)
    want = np.full(ts.size, -1)
    for k, (_, i) in claims.items():
        want[i] = k
    return want


def test_rate_compensation_removes_the_stamp_mismatch_and_adds_no_shrinkage():
    # A turning ship (up to ~3 deg/s), tested at 10 Hz, reference at 5 Hz whose stamps sit 0.045 s
    # off the tested ones: nearest pairs compare headings 0.045-0.055 s apart, so x carries
    # omega * dt. Compensation must bring var(x) back to sigma_t^2 + sigma_r^2 (within 5 SE of
    # a sample variance, SE ~ var sqrt(2/n) inflated by the small lag correlations it creates),
    # and may only add its stated noise factor x sigma_r^2.
    rng = np.random.default_rng(21)
    T = 3600.0
    true = lambda t: (10.0 + 60.0 * np.sin(2 * np.pi * t / 120.0)) % 360.0   # crosses north
    tt = np.arange(0, T, 0.1)
    tr = np.arange(0, T, 0.2) + 0.045
    st, sr = 0.01, 0.005
    a = HeadingLog("t", tt, (true(tt) + rng.normal(0, st, tt.size)) % 360, "csv", "h", tt.size, {}, {}, {})
    b = HeadingLog("r", tr, (true(tr) + rng.normal(0, sr, tr.size)) % 360, "csv", "h", tr.size, {}, {}, {})
    raw = align(a, b, compensate_rate=False)
    comp = align(a, b)
    v0 = st**2 + sr**2
    n = comp.n
    assert np.var(raw.x, ddof=1) > 20 * v0                       # the mismatch dominates raw pairs
    assert comp.rate_compensated + comp.rate_uncompensated == n and comp.rate_uncompensated <= 10
    ok = slice(10, -10)                                          # edges are left uncompensated
    v = np.var(comp.x[ok], ddof=1)
    added = comp.rate_noise_factor * sr**2
    assert 0 < comp.rate_noise_factor < 0.01
    assert abs(v - (v0 + added)) < 5 * v0 * np.sqrt(2 / n) * 1.5
    # the sync share left after compensation is small
    assert comp.sync_variance < 0.05 * v


def test_gap_rule_is_one_rule():
    """align, the gap module and the defaults agree: a step > GAP_PERIODS x the slower period."""
    from headcheck.align import gaps

    assert gaps.max_gap(0.2) == gaps.GAP_PERIODS * 0.2 and gaps.max_gap(0.2, 5.0) == 5.0
    t = np.concatenate([np.arange(0, 10, 0.2), np.arange(10.7, 20, 0.2)])  # a 0.9 s step > 0.6 s
    gs, ge, i = gaps.gap_intervals(t, gaps.max_gap(0.2))
    assert i.tolist() == [49] and gs[0] == t[49] and ge[0] == t[50]
    assert gaps.segments(t, 0.6) == [(0, 50), (50, t.size)]
    # a gap of another channel between two stamps also splits
    tt = np.arange(0, 20, 0.2)
    assert gaps.segments(tt, 0.6, [(np.array([5.05]), np.array([5.15]))]) == [(0, 26), (26, tt.size)]
    h = np.full(t.size, 1.0)
    al = align(HeadingLog("a", t, h, "csv", "h", t.size, {}, {}, {}), HeadingLog("b", t + 0.01, h, "csv", "h", t.size, {}, {}, {}))
    assert al.max_gap_s == gaps.GAP_PERIODS * gaps.median_period(t)
    assert not any(al.t[a] < 10.0 < al.t[b - 1] for a, b in al.segments)  # none spans the gap


def test_offset_estimate_object_and_sign():
    """OffsetEstimate: tested clock - reference clock; a tested clock 0.3 s ahead gives +0.3
    (its stamp t shows the heading of reference time t - 0.3), with an sd and the old tuple form."""
    from headcheck.align import OffsetEstimate

    rng = np.random.default_rng(4)
    t = np.arange(0, 1200, 0.1)
    h = lambda s: (100 + 20 * np.sin(s / 15) + 5 * np.sin(s / 4.0)) % 360  # noqa: E731
    a = HeadingLog("a", t, (h(t - 0.3) + rng.normal(0, 0.01, t.size)) % 360, "csv", "h", t.size, {}, {}, {})
    b = HeadingLog("b", t, (h(t) + rng.normal(0, 0.01, t.size)) % 360, "csv", "h", t.size, {}, {}, {})
    e = estimate_offset(a, b)
    assert isinstance(e, OffsetEstimate) and e.blocks == 8 and e.converged
    assert abs(e.offset_s - 0.3) < 5 * e.sd_s + 1e-4 and 0 < e.sd_s < 0.01
    off, sd = e
    assert (off, sd) == (e.offset_s, e.sd_s)
    assert set(e.to_dict()) >= {"offset_s", "sd_s"}
    al = align(a, b, offset="auto")
    assert al.offset_applied_s == pytest.approx(e.offset_s, abs=1e-12)


def test_offset_auto_without_heading_motion_says_why():
    """A steady heading carries no timing information: offset='auto' refuses, naming the pair,
    the estimator's reason and what to give instead."""
    t = np.arange(0, 600, 0.1)
    a, b = log(t, np.full(t.size, 42.0), "a.csv"), log(t, np.full(t.size, 42.1), "b.csv")
    with pytest.raises(InputError, match=r"a\.csv vs b\.csv.*cannot be estimated \(no heading motion to "
                                         r"correlate\); give the offset in seconds, or none"):
        align(a, b, offset="auto")


# --------------------------------------------------------------------------- the blocked numpy path


def _hostile_pair(seed):
    """Irregular stamps of many kinds: jitter, holes, duplicates, exponential steps, quantised or
    identical stamps, NaN headings, north crossings, either channel faster."""
    rng = np.random.default_rng(seed)
    n = int(rng.integers(30, 1500))
    pa, pb = rng.choice([0.01, 0.02, 0.1, 0.2, 0.5, 1.0], 2)
    ta = 1.7e9 * (seed % 2) + np.arange(n) * pa
    tb = ta[0] + np.arange(max(3, int((ta[-1] - ta[0]) / pb))) * pb + rng.uniform(-2, 2)
    kind = seed % 6
    if kind == 1:
        ta = np.sort(ta + rng.uniform(-0.3, 0.3, ta.size) * pa)
        tb = np.sort(tb + rng.uniform(-0.3, 0.3, tb.size) * pb)
    elif kind == 2:
        for _ in range(int(rng.integers(1, 8))):
            for arr in ("ta", "tb"):
                v = ta if arr == "ta" else tb
                if v.size > 60:
                    s = int(rng.integers(0, v.size))
                    v = np.delete(v, np.s_[s:s + int(rng.integers(1, 40))])
                ta, tb = (v, tb) if arr == "ta" else (ta, v)
    elif kind == 3:
        ta = np.sort(np.concatenate([ta, ta[rng.integers(0, ta.size, ta.size // 10)]]))
        tb = np.cumsum(rng.exponential(pb, tb.size)) + tb[0]
    elif kind == 4:
        ta, tb = np.round(ta + 3.3, 2), np.round(tb, 1)
    elif kind == 5:
        tb = ta.copy()
    d = rng.uniform(-1, 1)
    ha = ship(ta - ta[0] - d) + rng.normal(0, 0.05, ta.size)
    hb = ship(tb - ta[0]) + rng.normal(0, 0.02, tb.size)
    if seed % 7 == 3:
        ha[rng.integers(0, ha.size, 3)] = np.nan
    return log(ta, ha, "a"), log(tb, hb, "b")


def _same_alignment(got, ref):
    for k in ("x", "t", "heading"):
        a, b = getattr(got, k), getattr(ref, k)
        assert a.shape == b.shape and np.array_equal(a.view(np.uint64), b.view(np.uint64)), k
    assert got.to_dict() == ref.to_dict()


# degenerate draws (repeated stamps, a channel all in gaps) divide by zero steps in both the
# new and the reference path, as np.gradient does: the warnings are expected, the values compared
@pytest.mark.filterwarnings("ignore::RuntimeWarning")
@given(st.integers(0, 10_000), st.sampled_from([{}, {"offset": "auto"}, {"offset": 0.37}, {"compensate_rate": False},
                                                {"tolerance_s": 0.05, "max_gap_s": 2.0}]),
       st.sampled_from([7, 64, 1 << 16]), st.booleans())
@settings(max_examples=80, deadline=None)
def test_blocked_numpy_path_equals_whole_array_path(seed, kw, block, swap):
    """align's blocked numpy path (sorted stamps: block-wise pairing, rates, compensation and
    pairwise sums, the offset subtracted element by element) gives the bits of the whole-array
    path (taken for unsorted stamps), for any block size, summary included."""
    import headcheck.align as A
    from headcheck.align import _prep, pairing

    a, b = _hostile_pair(seed)
    if swap:
        a, b = b, a
    mp = pytest.MonkeyPatch()
    try:
        mp.setenv("HEADCHECK_JIT", "0")
        mp.setattr(pairing, "PAIR_BLOCK", block)
        mp.setattr(A, "PAIR_BLOCK", block)
        try:
            got = align(a, b, **kw)
        except Exception as e:  # noqa: BLE001 - the same failure on both paths
            got = e
        mp.setattr(_prep.Prep, "is_sorted", lambda self, t: False)  # the whole-array path
        try:
            ref = align(a, b, **kw)
        except Exception as e:  # noqa: BLE001
            ref = e
    finally:
        mp.undo()
    if isinstance(ref, Exception):
        assert type(got) is type(ref) and str(got) == str(ref)
        return
    _same_alignment(got, ref)


def test_blocked_numpy_path_on_a_long_pair(monkeypatch):
    """Half a million samples (both paths in several default blocks), with a gap in each channel."""
    import headcheck.align as A
    from headcheck.align import _prep

    monkeypatch.setenv("HEADCHECK_JIT", "0")
    rng = np.random.default_rng(7)
    ta = 1.7e9 + np.arange(500_000) * 0.01
    ta = ta[(ta < ta[0] + 1000) | (ta > ta[0] + 1003)]
    tb = 1.7e9 + np.arange(250_000) * 0.02 + 0.003
    tb = tb[(tb < tb[0] + 3000) | (tb > tb[0] + 3001)]
    a = log(ta, ship(ta - ta[0] - 0.05) + rng.normal(0, 0.01, ta.size), "a")
    b = log(tb, ship(tb - ta[0]) + rng.normal(0, 0.005, tb.size), "b")
    for kw in ({}, {"offset": "auto"}):
        got = align(a, b, **kw)
        with monkeypatch.context() as m:
            m.setattr(_prep.Prep, "is_sorted", lambda self, t: False)
            ref = align(a, b, **kw)
        _same_alignment(got, ref)
        assert A.PAIR_BLOCK < got.n and len(got.segments) >= 3 and len(got.gaps) == 2


@given(st.lists(st.floats(0, 50), min_size=1, max_size=80), st.lists(st.floats(0, 50), min_size=1, max_size=80),
       st.floats(0.01, 3), st.sampled_from([1, 3, 16]))
@settings(max_examples=150, deadline=None)
def test_nearest_blocks_match_brute_force_across_blocks(ts, tf, tol, block):
    """The block-wise pairing (claimant runs carried over block edges) against nearest's rule,
    with duplicates in both channels."""
    from headcheck.align import pairing

    ts, tf = np.sort(np.round(ts, 0)), np.sort(np.round(tf, 0) + 0.5 * (np.arange(len(tf)) % 2))
    mp = pytest.MonkeyPatch()
    mp.setattr(pairing, "PAIR_BLOCK", block)
    try:
        got = np.full(ts.size, -1)
        for _a, _b, _p, _d, win, wpick in pairing.nearest_blocks(ts, tf, tol):
            got[win] = wpick
    finally:
        mp.undo()
    np.testing.assert_array_equal(got, _brute_nearest(ts, tf, tol))


# degenerate draws (repeated stamps, a channel all in gaps) divide by zero steps in both the
# new and the reference path, as np.gradient does: the warnings are expected, the values compared
@pytest.mark.filterwarnings("ignore::RuntimeWarning")
@given(st.integers(0, 2**31 - 1), st.sampled_from([0.0, 0.0123, -3.3, 1e-9]))
@settings(max_examples=100, deadline=None)
def test_exact_helpers_equal_numpy(seed, shift):
    """The fast exact helpers of the numpy path against the numpy expressions they replace:
    searchsorted on shifted stamps, partial unwraps, interpolation of the unwrapped heading,
    pairwise sums fed in pieces, the counting median, rates and gradients at indices, the
    faster channel's counts."""
    from headcheck.align import _fast, gaps, offset, pairing, rate

    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 400))
    t = np.sort([rng.uniform(0, 100, n), np.round(np.cumsum(rng.exponential(1, n)), 1), 1.7e9 + np.arange(n) * 0.1,
                 np.cumsum(rng.choice([0.01, 0.01, 0.011, 2.0, 0.0], n))][seed % 4])
    h = [np.mod(np.cumsum(rng.normal(0, 90, n)), 360), rng.choice([0.0, -0.0, 180.0, 359.9, np.nan, 1.0], n)][seed % 2]
    q = np.concatenate([rng.uniform(t[0] - 2, t[-1] + 2, 60), t[rng.integers(0, n, 20)], [np.nan]])
    tv = t - shift
    for side in ("left", "right"):
        r, (vl, vr) = _fast.search_sorted(t, q, side, shift, values=True)
        want = np.searchsorted(tv, q, side)
        np.testing.assert_array_equal(r, want)
        np.testing.assert_array_equal(vl, tv[np.maximum(want - 1, 0)])
        np.testing.assert_array_equal(vr, tv[np.minimum(want, n - 1)])
    u = np.unwrap(h, period=360.0)
    J = _fast.unwrap_jumps(h)
    a0 = int(rng.integers(0, n))
    b0 = int(rng.integers(a0, n + 1))
    assert np.array_equal(_fast.unwrap_slice(h, J, a0, b0).view(np.uint64), u[a0:b0].view(np.uint64))
    idx = np.sort(rng.integers(0, n, 30))
    for inc in (False, True):
        assert np.array_equal(_fast.unwrap_take(h, J, idx, inc).view(np.uint64), u[idx].view(np.uint64))
    qs = np.sort(q[:-1])
    want = np.interp(qs, t, u)
    for chunk, parts in ((offset._INTERP_CHUNK, 1), (7, 1), (7, 3)):  # whole, in chunks, in parts at once
        mp = pytest.MonkeyPatch()
        mp.setattr(offset, "_INTERP_CHUNK", chunk)
        mp.setattr(offset._par, "THREADS", 2)
        try:
            got = offset.interp_unwrapped(qs, t, h, J, increasing=True, parts=parts)
        finally:
            mp.undo()
        assert np.array_equal(np.isnan(got), np.isnan(want))
        assert np.array_equal(got[~np.isnan(want)].view(np.uint64), want[~np.isnan(want)].view(np.uint64))
    v = rng.normal(0, 1, int(rng.integers(0, 3000))) * 10.0 ** rng.uniform(-8, 8)
    s = _fast.TreeSum(v.size, leaf=int(rng.integers(128, 1000)))
    for i in range(0, v.size, 97):
        s.add(v[i:i + 97])
    assert s.result() == float(np.sum(v))
    tl = np.concatenate([t, t[-1] + np.cumsum(rng.choice([0.1, 0.1, 0.2], 5000))])  # above the counting size
    assert gaps.median_period(tl, shift) == np.median(np.diff(tl - shift))
    assert all(np.array_equal(x, y) for x, y in zip(gaps.gap_intervals(tl, 0.15, shift), gaps.gap_intervals(tl - shift, 0.15)))
    ug = np.nan_to_num(u)
    p, mg = float(rng.choice([0.02, 0.1, 0.5])), float(rng.choice([0.06, 0.3, 3.0]))
    om, ok, sp = rate.central_rate(t, ug, mg, period=p)
    # the window rule written out per sample: u[i+k] - u[i-k] over a window of span > 0 and
    # <= 2 k p + max_gap holding no step longer than max_gap; no window within k of an end
    k = rate.central_k(p)
    for i in rng.choice(n, min(n, 200), replace=False):
        lo_, hi_ = i - k, i + k
        valid = lo_ >= 0 and hi_ < n and n > 2 * k
        if valid:
            w = t[hi_] - t[lo_]
            valid = w > 0 and w <= 2 * k * p + mg and not np.any(np.diff(t[lo_:hi_ + 1]) > mg)
        assert ok[i] == valid
        if valid:
            assert om[i] == (ug[hi_] - ug[lo_]) / (t[hi_] - t[lo_]) and sp[i] == t[hi_] - t[lo_]
        else:
            assert om[i] == 0.0 and sp[i] == 1.0
    big = gaps.gap_intervals(t, mg)[2]
    for ii in (idx, np.unique(idx), np.arange(n // 3, n // 3 + n // 2)):
        o2, k2, s2 = rate.central_rate_at(t, lambda i: ug[i], ii, mg, p, big)
        assert np.array_equal(om[ii], o2) and np.array_equal(ok[ii], k2) and np.array_equal(sp[ii], s2)
    assert np.array_equal(rate.gradient(ug, t)[idx], rate.gradient_at(lambda i: ug[i], t, idx, rate.is_uniform(t)),
                          equal_nan=True)
    used = rng.random(n) < 0.5
    gs, ge = np.sort(rng.uniform(0, 100, 2)), None
    ge = gs + rng.uniform(0, 5, 2)
    st_ = pairing.faster_status(tv, used, float(tv[0] + 1), float(tv[-1] - 1), gs, ge)
    assert pairing.faster_counts(t, used, float(tv[0] + 1), float(tv[-1] - 1), gs, ge, shift) == (
        int(np.count_nonzero(st_ == 0)), pairing.count_status(st_))


def test_offset_estimate_imports_no_scipy():
    """numpy's FFT: scipy.fft costs ~0.2 s to import per process."""
    import subprocess
    import sys

    code = ("import sys, numpy as np; from headcheck.align.offset import estimate_offset_arrays as e; t = np.arange(0, 600, 0.1); "
            "h = (100 + 20 * np.sin(t / 15)) % 360; e(t, np.roll(h, 3), t, h); "
            "assert 'scipy' not in sys.modules, sorted(m for m in sys.modules if m.startswith('scipy'))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       env={**__import__("os").environ, "HEADCHECK_JIT": "0"})
    assert r.returncode == 0, r.stderr


def test_search_sorted_extreme_stamps():
    """Denormal spans, infinite and NaN keys: the guesses fail and numpy's answer is searched."""
    from headcheck.align import _fast

    t = np.array([0.0, 5e-324, 1e308])
    q = np.array([0.0, np.inf, -np.inf, np.nan, 5e-324, 1e308])
    for side in ("left", "right"):
        for shift in (0.0, 1e-300, -2.0):
            np.testing.assert_array_equal(_fast.search_sorted(t, q, side, shift), np.searchsorted(t - shift, q, side))
            np.testing.assert_array_equal(_fast.search_sorted(t[:2], q, side, shift),
                                          np.searchsorted(t[:2] - shift, q, side))


def test_offset_grid_never_coarser_than_the_regressor_span(monkeypatch):
    """A long log is not coarsened beyond MAX_GRID_STEP_S: on a coarse grid the regressor's
    central difference spans the sea-wave yaw and biases the slope (a 120 h pair on 3.3 s gave
    -0.089 s for 0.012 s). Here OFFSET_GRID is shrunk so a 2 h pair would take a 3.5 s grid."""
    from headcheck.align import offset as O

    rng = np.random.default_rng(5)

    def truth(s):
        return (355.0 + 20.0 * np.sin(2 * np.pi * s / 1800.0) + 2.0 * np.sin(2 * np.pi * s / 9.0)) % 360.0

    tt = np.arange(0.0, 7200.0, 0.1) + 0.003
    tr = np.arange(0.0, 7200.0, 0.2)
    off = 0.012
    ht = (truth(tt) + rng.normal(0, 0.01, tt.size)) % 360.0
    hr = (truth(tr) + rng.normal(0, 0.005, tr.size)) % 360.0
    monkeypatch.setattr(O, "OFFSET_GRID", 2048)
    e = O.estimate_offset_arrays(tt + off, ht, tr, hr)
    assert e.grid_step_s == pytest.approx(O.MAX_GRID_STEP_S)
    assert abs(e.offset_s - off) < 5 * e.sd_s + 1e-4
    monkeypatch.setattr(O, "MAX_GRID_STEP_S", float("inf"))  # the former rule: 7200 s / 2048
    bad = O.estimate_offset_arrays(tt + off, ht, tr, hr)  # -0.38 +- 0.001 s
    assert bad.grid_step_s > 3.5 and abs(bad.offset_s - off) > 10 * max(bad.sd_s, e.sd_s)


# --------------------------------------------------------------------------- pieces on two cores


def _threads(mp, threads, block):
    """Cut even small inputs into ``threads`` pieces, with pairing blocks of ``block`` samples."""
    import headcheck.align as A
    from headcheck.align import _par, pairing

    mp.setenv("HEADCHECK_JIT", "0")
    mp.setattr(pairing, "PAIR_BLOCK", block)
    mp.setattr(A, "PAIR_BLOCK", block)
    mp.setattr(_par, "MIN_ELEMENTS", 1)
    mp.setattr(_par, "THREADS", threads)


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
@given(st.integers(0, 10_000), st.sampled_from([{}, {"offset": "auto"}, {"offset": 0.37}, {"compensate_rate": False},
                                                {"tolerance_s": 0.05, "max_gap_s": 2.0}]),
       st.sampled_from([5, 64, 1 << 16]), st.sampled_from([2, 3]), st.booleans())
@settings(max_examples=80, deadline=None)
def test_pieces_on_threads_equal_one_thread(seed, kw, block, threads, swap):
    """align cut into pieces run on threads (the blocked pairing's two passes, the offset
    estimate's channels, interpolations and FFTs) gives the bits of one thread: gaps, rejected
    claimants, duplicates, NaN headings, block edges at the cuts. (Unsorted stamps take the
    whole-array path, which is not cut: test_blocked_numpy_path_equals_whole_array_path.)"""
    from headcheck.align import _par

    a, b = _hostile_pair(seed)
    if swap:
        a, b = b, a
    out = {}
    for th in (threads, 1):
        mp = pytest.MonkeyPatch()
        try:
            _threads(mp, th, block)
            assert _par.pieces(2) == th
            try:
                out[th] = align(a, b, **kw)
            except Exception as e:  # noqa: BLE001 - the same failure either way
                out[th] = e
        finally:
            mp.undo()
    got, ref = out[threads], out[1]
    if isinstance(ref, Exception):
        assert type(got) is type(ref) and str(got) == str(ref)
        return
    _same_alignment(got, ref)


def test_cuts_never_split_claimants(monkeypatch):
    """Where an even split falls inside a run of slower samples claiming one faster sample
    (duplicated stamps), the cut moves past the run; the pieces give one thread's pairs."""
    import headcheck.align as A
    from headcheck.align import _par

    rng = np.random.default_rng(11)
    tb = np.arange(2000) * 0.1  # faster: 10 Hz
    ta = np.arange(1000) * 0.2 + 0.01
    ta = np.sort(np.concatenate([ta, np.full(6, ta[500])]))  # claimants of one sample at the split
    a = log(ta, ship(ta) + rng.normal(0, 0.05, ta.size), "a")
    b = log(tb, ship(tb) + rng.normal(0, 0.02, tb.size), "b")
    _threads(monkeypatch, 2, 64)
    al1 = None
    with monkeypatch.context() as m:
        m.setattr(_par, "THREADS", 1)
        al1 = align(a, b)
    G = A._Geometry(a, b, a.t, a.heading, A.Prep(), None, None, 0.0)
    edges, f_firsts = A._cuts(G, ta.size)
    assert edges == [0, 507, ta.size]  # past the 7 samples at ta[500] (indices 500-506)
    assert ta[edges[1] - 1] != ta[edges[1]]
    assert f_firsts == [0, int(np.argmin(np.abs(tb - ta[507])))]  # the nearest faster sample of the edge
    _same_alignment(align(a, b), al1)
    assert al1.rejected["tested"]["unpaired"] == 6  # the losers of the claimant rule


def test_treesum_fed_at_positions_from_threads():
    """TreeSum.add_at: disjoint ranges fed in any order, from several threads, give np.sum."""
    from concurrent.futures import ThreadPoolExecutor

    from headcheck.align._fast import TreeSum

    rng = np.random.default_rng(3)
    for n in (0, 1, 127, 1000, 20_011):
        v = rng.normal(0, 1, n) * 10.0 ** rng.uniform(-6, 6, n)
        edges = np.unique(np.concatenate([[0, n], rng.integers(0, n + 1, 25)])).tolist()
        parts = list(zip(edges[:-1], edges[1:]))
        rng.shuffle(parts)
        s = TreeSum(n, leaf=300)
        with ThreadPoolExecutor(4) as ex:
            list(ex.map(lambda p: s.add_at(p[0], v[p[0]:p[1]]), parts))
        assert s.result() == float(np.sum(v))
    s = TreeSum(10)
    s.add_at(3, np.ones(4))
    with pytest.raises(ValueError, match="fed 4 of 10"):
        s.result()
    with pytest.raises(ValueError, match="outside"):
        s.add_at(8, np.ones(4))


def test_par_run_order_and_errors(monkeypatch):
    from headcheck.align import _par

    monkeypatch.setattr(_par, "THREADS", 2)
    assert _par.run([lambda i=i: i * i for i in range(5)]) == [0, 1, 4, 9, 16]
    done = []

    def slow_fail():
        import time

        time.sleep(0.01)
        done.append(1)
        raise KeyError("second")

    with pytest.raises(KeyError, match="second"):
        _par.run([lambda: 1, slow_fail, lambda: 3])
    assert done == [1]  # raised after every piece finished
    with pytest.raises(ValueError, match="first"):
        _par.run([lambda: (_ for _ in ()).throw(ValueError("first")), slow_fail])
    monkeypatch.setattr(_par, "MIN_ELEMENTS", 100)
    assert _par.pieces(99) == 1 and _par.pieces(100) == 2
    with np.errstate(divide="raise"):  # the caller's numpy error state on every thread
        assert _par.run([lambda: np.geterr()["divide"]] * 3) == ["raise"] * 3


@given(st.integers(0, 2**31 - 1), st.sampled_from([0.0, 0.0123, -3.3]))
@settings(max_examples=60, deadline=None)
def test_faster_counts_whole_blocks_equal_the_rule(seed, shift):
    """faster_counts' shortcut (a block inside [lo, hi] that no gap overlaps: every unused
    sample unpaired) against faster_status sample by sample: blocks at the edges of [lo, hi]
    and of gaps, NaN and unsorted stamps."""
    from headcheck.align import pairing

    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 600))
    t = np.cumsum(rng.choice([0.1, 0.1, 0.1, 0.1, 2.0, 0.0], n))
    if seed % 5 == 1:
        t[rng.integers(0, n, 2)] = np.nan
    if seed % 5 == 2:
        t = rng.permutation(t)
    used = rng.random(n) < 0.6
    tv = t - shift
    span = float(np.nanmax(tv) - np.nanmin(tv)) if np.isfinite(tv).any() else 1.0
    t0 = float(np.nanmin(tv)) if np.isfinite(tv).any() else 0.0
    lo, hi = t0 + rng.uniform(-1, 0.2) * span, t0 + rng.uniform(0.8, 1.1) * span
    k = int(rng.integers(0, 4))
    gs = np.sort(t0 + rng.uniform(0, 1, k) * span)
    ge = gs + rng.uniform(0, 0.05, k) * span
    st_ = pairing.faster_status(tv, used, lo, hi, gs, ge)
    want = (int(np.count_nonzero(st_ == 0)), pairing.count_status(st_))
    mp = pytest.MonkeyPatch()
    try:
        mp.setattr(pairing, "PAIR_BLOCK", int(rng.choice([1, 7, 50])))
        assert pairing.faster_counts(t, used, lo, hi, gs, ge, shift) == want
    finally:
        mp.undo()


@pytest.mark.parametrize("which", ["tested", "reference"])
def test_stamps_that_mostly_repeat_are_refused_with_the_file_named(which):
    """A log whose median stamp step is 0 (most stamps repeated: the readers drop such duplicates,
    a log built by hand may not) has no period for the tolerance and gap rules: a one-line error
    naming its file, not an OverflowError from the gap report."""
    good = np.arange(0.0, 60.0, 0.5)
    bad = np.array([0.0] * 6 + [1.0, 2.0, 50.0, 51.0])
    tt, tr = (bad, good) if which == "tested" else (good, bad)
    T = HeadingLog("T.csv", tt, np.linspace(0, 10, tt.size), "csv", "heading", tt.size)
    R = HeadingLog("R.csv", tr, np.linspace(0, 10, tr.size), "csv", "heading", tr.size)
    for kw in ({}, {"offset": "auto"}, {"offset": 0.5}):  # before the offset estimate too
        with pytest.raises(InputError) as e:
            align(T, R, **kw)
        msg = str(e.value)
        assert msg.startswith(("T.csv" if which == "tested" else "R.csv") + ":") and "median step" in msg
        assert "\n" not in msg
