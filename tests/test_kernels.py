"""The compiled kernels against the numpy code they replace (headcheck.kernels / _jit).

Each check runs the same public function with the kernels on and off (HEADCHECK_JIT=0) and
asks for the same bits where the kernel claims them, or compares a kernel with numpy itself.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from headcheck import kernels
from headcheck.align import align
from headcheck.readers import HeadingLog, read_heading, read_many
from headcheck.stats import Moments

K = kernels.get(size=None)
pytestmark = pytest.mark.skipif(K is None, reason="numba not importable: only the numpy paths run")


def log(t, h, name="x"):
    return HeadingLog(name, np.asarray(t, float), np.asarray(h, float) % 360, "csv", "h", len(t), {}, {}, {})


def ship(t):
    return 350.0 + 25.0 * np.sin(2 * np.pi * t / 600.0) + 3.0 * np.sin(2 * np.pi * t / 9.0)


def _pair(seed, fast=0.01, slow=0.02, seconds=900, t0=1.7e9, offset=0.13, swap=False):
    """A tested / reference pair crossing north, with dropouts in both and jittered stamps."""
    rng = np.random.default_rng(seed)
    ta = t0 + np.arange(0, seconds, fast) + rng.uniform(-0.001, 0.001, int(round(seconds / fast)))
    tb = t0 + np.arange(0, seconds, slow) + 0.002
    ta = np.sort(ta[(ta - t0 < 300) | (ta - t0 > 301.5)])  # 1.5 s dropout in the tested log
    tb = tb[(tb - t0 < 500) | (tb - t0 > 502)]  # 2 s dropout in the reference
    a = log(ta, ship(ta - t0 - offset) + 0.05 + rng.normal(0, 0.01, ta.size), "tested")
    b = log(tb, ship(tb - t0) + rng.normal(0, 0.005, tb.size), "reference")
    return (b, a) if swap else (a, b)


def _both(monkeypatch, fn):
    monkeypatch.setenv("HEADCHECK_JIT", "0")
    ref = fn()
    monkeypatch.setenv("HEADCHECK_JIT", "always")  # the kernels even on these small arrays
    return fn(), ref


@pytest.mark.parametrize("swap", [False, True])  # tested faster / reference faster
@pytest.mark.parametrize("offset", ["none", "auto", 0.1])
@pytest.mark.parametrize("compensate", [True, False])
def test_align_kernels_equal_numpy(monkeypatch, swap, offset, compensate):
    a, b = _pair(3, swap=swap)
    got, ref = _both(monkeypatch, lambda: align(a, b, offset=offset, compensate_rate=compensate))
    for k in ("x", "t", "heading"):
        np.testing.assert_array_equal(getattr(got, k), getattr(ref, k), err_msg=k)
    assert got.segments == ref.segments and got.gaps == ref.gaps
    assert got.used == ref.used and got.rejected == ref.rejected
    assert got.rate_compensated == ref.rate_compensated and got.rate_uncompensated == ref.rate_uncompensated
    assert got.tolerance_s == ref.tolerance_s and got.max_gap_s == ref.max_gap_s
    # sums in another order: equal to rounding
    assert got.time_offset_s == pytest.approx(ref.time_offset_s, rel=1e-9, abs=1e-12)
    assert got.time_offset_sd_s == pytest.approx(ref.time_offset_sd_s, rel=1e-6)
    assert got.sync_variance == pytest.approx(ref.sync_variance, rel=1e-9, abs=1e-18)
    assert got.pair_dt_mean_s == pytest.approx(ref.pair_dt_mean_s, rel=1e-9, abs=1e-15)
    assert got.pair_dt_max_s == ref.pair_dt_max_s
    if compensate:
        assert got.rate_noise_factor == pytest.approx(ref.rate_noise_factor, rel=1e-9)
    # the scenario exercises what it should
    assert len(got.gaps) == 2 and len(got.segments) >= 3


def test_align_interpolation_unchanged_by_kernels(monkeypatch):
    a, b = _pair(5)
    got, ref = _both(monkeypatch, lambda: align(a, b, interpolate=True))
    np.testing.assert_array_equal(got.x, ref.x)
    assert got.interpolation_variance_factor == ref.interpolation_variance_factor
    assert got.used == ref.used and got.rejected == ref.rejected


def test_nearest_kernel_refuses_unsorted_stamps(monkeypatch):
    """Unsorted slower stamps (never from the readers) go to the numpy pairing."""
    from headcheck.align.pairing import nearest

    ts = np.array([0.0, 2.0, 1.0, 3.0])
    tf = np.arange(0.0, 4.0, 0.5)
    out = np.empty(ts.size, dtype=np.int64)
    assert not K.nearest(ts, tf, 0.1, np.zeros(1, dtype=bool), False, out)
    got, ref = _both(monkeypatch, lambda: nearest(ts, tf, 0.1)[0])
    np.testing.assert_array_equal(got, ref)
    np.testing.assert_array_equal(got, [0, 4, 2, 6])


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**31 - 1), st.sampled_from(["regular", "jitter", "ms", "random"]), st.integers(16005, 40000))
def test_median_step_is_numpys(seed, kind, n):
    rng = np.random.default_rng(seed)
    if kind == "regular":
        t = 1.7e9 + np.arange(n) * 0.01
    elif kind == "jitter":
        t = np.cumsum(rng.normal(0.02, 0.002, n))
    elif kind == "ms":
        t = np.round(1.7e9 + np.arange(n) * 0.02 + rng.uniform(-0.003, 0.003, n), 3)
    else:
        t = np.cumsum(rng.exponential(1.0, n))
    if seed % 3 == 0:
        t[n // 2:] += 50.0  # one long gap
    ok, v = K.median_step(t)
    if ok:  # when it answers, it is numpy's answer, bit for bit
        assert v == np.median(np.diff(t))


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_interp_sorted_is_numpys(seed):
    rng = np.random.default_rng(seed)
    xp = np.cumsum(rng.choice([0.01, 0.01, 0.011, 2.0], rng.integers(2, 3000)))
    fp = rng.uniform(0, 360, xp.size)
    q = np.sort(np.concatenate([rng.uniform(xp[0] - 1, xp[-1] + 1, 500), xp[rng.integers(0, xp.size, 50)]]))
    np.testing.assert_array_equal(K.interp_sorted(q, xp, fp, False), np.interp(q, xp, fp))
    # on the short arc: interpolating the unwrapped headings, up to a multiple of 360
    circ = K.interp_sorted(q, xp, fp, True)
    ref = np.interp(q, xp, np.unwrap(fp, period=360.0))
    d = (circ - ref) % 360.0
    assert np.all(np.minimum(d, 360.0 - d) < 1e-9)


def test_moments_kernel_matches_two_pass():
    x = np.random.default_rng(1).normal(3.0, 0.01, 300_000)
    m = Moments.from_array(x)  # the kernel at this size
    mean = float(np.mean(x))
    d = x - mean
    assert m.mean == pytest.approx(mean, rel=1e-15)
    for p, v in ((2, m.m2), (3, m.m3), (4, m.m4)):
        ref = float(np.sum(d ** p))
        assert v == pytest.approx(ref, rel=1e-11, abs=1e-12 * abs(float(np.sum(np.abs(d) ** p))))


def _fixed_csv(path, n, seed=2, neg=False):
    rng = np.random.default_rng(seed)
    t = 1717200000.0 + np.arange(n) * 0.01
    h = rng.uniform(0, 359.999, n)
    with open(path, "w") as f:
        f.write("time,heading\n")
        for a, b in zip(t, h):
            f.write(f"{a:.3f},{-b / 2:08.3f}\n" if neg else f"{a:.3f},{b:07.3f}\n")
    return path


@pytest.mark.parametrize("neg", [False, True])
def test_fixed_layout_csv_kernel_equals_numpy(tmp_path, monkeypatch, neg):
    p = _fixed_csv(tmp_path / "a.csv", 20_000, neg=neg)
    got, ref = _both(monkeypatch, lambda: read_heading(p))
    np.testing.assert_array_equal(got.t, ref.t)
    np.testing.assert_array_equal(got.heading, ref.heading)
    assert got.rejected == ref.rejected and got.lines == ref.lines == 20_000


@pytest.mark.parametrize("byte", [b"x", b"/", b":", b" "])
def test_fixed_layout_csv_bad_byte_same_outcome(tmp_path, monkeypatch, byte):
    """A line that breaks the layout sends both paths to the general reader: same result."""
    p = _fixed_csv(tmp_path / "a.csv", 20_000)
    raw = bytearray(p.read_bytes())
    line = raw.split(b"\n")[12_345]
    pos = raw.index(line) + 17  # inside the heading field
    raw[pos:pos + 1] = byte
    p.write_bytes(bytes(raw))
    got, ref = _both(monkeypatch, lambda: read_heading(p))
    np.testing.assert_array_equal(got.t, ref.t)
    np.testing.assert_array_equal(got.heading, ref.heading)
    assert got.rejected == ref.rejected and sum(got.rejected.values()) == 1


def test_read_many_equals_sequential_and_reports_first_error(tmp_path):
    pa = _fixed_csv(tmp_path / "a.csv", 5000, seed=1)
    pb = _fixed_csv(tmp_path / "b.csv", 3000, seed=2)
    logs = read_many([(pa, {}), (pb, {})])
    for lg, p in zip(logs, (pa, pb)):
        one = read_heading(p)
        np.testing.assert_array_equal(lg.t, one.t)
        np.testing.assert_array_equal(lg.heading, one.heading)
    (tmp_path / "empty.csv").write_text("")
    from headcheck.errors import InputError

    with pytest.raises(InputError, match="empty.csv"):
        read_many([(pa, {}), (tmp_path / "empty.csv", {}), (tmp_path / "missing.csv", {})])


def test_prep_computes_each_value_once_across_threads():
    from concurrent.futures import ThreadPoolExecutor

    from headcheck.align._prep import Prep

    calls = []
    prep = Prep()
    arr = np.arange(10.0)

    def slow():
        import time

        calls.append(1)
        time.sleep(0.05)
        return 42

    with ThreadPoolExecutor(4) as ex:
        res = list(ex.map(lambda _: prep._get("k", arr, slow), range(4)))
    assert res == [42] * 4 and len(calls) == 1

    def boom():
        raise ValueError("x")

    with ThreadPoolExecutor(2) as ex:
        futs = [ex.submit(prep._get, "e", arr, boom) for _ in range(2)]
    assert all(isinstance(f.exception(), ValueError) for f in futs)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.lists(st.one_of(st.floats(-2000, 2000), st.sampled_from([180.0, -180.0, 360.0, -0.0, 540.0, float("nan")])),
                min_size=2, max_size=300))
def test_angles_kernels_are_numpys(monkeypatch, vals):
    from headcheck import angles

    a = np.array(vals)  # the environment variable is set and restored inside each example
    got, ref = _both(monkeypatch, lambda: (angles.wrap180(a), angles.unwrap_deg(a)))
    for g, r in zip(got, ref):
        np.testing.assert_array_equal(g, r)
        np.testing.assert_array_equal(np.signbit(g), np.signbit(r))
    assert np.array_equal(a, np.array(vals), equal_nan=True)  # the input is not modified


def test_cold_start_policy_and_notifier(monkeypatch, tmp_path):
    """Without a compiled cache, "auto" keeps numpy below COLD_MIN_SIZE (no stall), compiles
    from there on, and tells the registered notifier once, before compiling."""
    monkeypatch.setenv("HEADCHECK_JIT", "auto")
    monkeypatch.setattr(kernels, "_STATE", {"mod": kernels._STATE.get("mod") or kernels._load()})
    monkeypatch.setattr(kernels, "cached", lambda: False)
    calls = []
    monkeypatch.setattr(kernels, "compile_all", lambda: calls.append("compile") or True)
    kernels.set_notifier(lambda msg: calls.append(msg))
    assert kernels.get(kernels.COLD_MIN_SIZE - 1) is None   # cold and small: numpy
    assert not kernels.will_compile(kernels.COLD_MIN_SIZE - 1)
    assert kernels.will_compile(kernels.COLD_MIN_SIZE)
    assert calls == []
    assert kernels.get(kernels.COLD_MIN_SIZE) is not None   # large: compile (all at once)
    assert calls == ["compile"]
    monkeypatch.setenv("HEADCHECK_JIT", "0")
    assert kernels.get(10 ** 9) is None and not kernels.will_compile(10 ** 9)
    monkeypatch.setenv("HEADCHECK_JIT", "auto")
    monkeypatch.setattr(kernels, "cached", lambda: True)
    kernels._STATE.pop("cached", None)
    assert kernels.get(kernels.MIN_SIZE) is not None         # warm: from MIN_SIZE
    kernels.set_notifier(None)


def test_compile_all_notifies_once_when_compiling(monkeypatch):
    monkeypatch.setattr(kernels, "_STATE", {"mod": K})
    monkeypatch.setattr(kernels, "cached", lambda: False)
    msgs = []
    kernels.set_notifier(msgs.append)
    assert kernels.compile_all() and kernels.compile_all()
    assert len(msgs) == 1 and "compiling" in msgs[0]
    kernels.set_notifier(None)


@pytest.mark.parametrize("kind", ["regular", "a gap", "a nan"])
def test_median_step_and_range_with_the_kernels_is_numpys(monkeypatch, kind):
    """The kernels' branch takes the step range block by block (no diff array): np.median,
    np.min and np.max of np.diff(t) all the same, across several blocks."""
    import headcheck.stats.steps as S

    monkeypatch.setattr(S, "BLOCK", 1000)  # several blocks of steps
    rng = np.random.default_rng(7)
    d = 0.02 + rng.normal(0, 1e-4, 5432)
    if kind == "a gap":
        d[4321] = 5.0
    t = 1.7e9 + np.r_[0.0, np.cumsum(d)]
    if kind == "a nan":
        t[2500] = np.nan
    steps = np.diff(t)
    monkeypatch.setenv("HEADCHECK_JIT", "always")
    got = S.median_step_and_range(t)
    for g, w in zip(got, (np.median(steps), np.min(steps), np.max(steps))):
        assert g == w or (np.isnan(g) and np.isnan(w))
