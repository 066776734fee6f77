"""Tests of headcheck.stream: chunked alignment equals the in-memory align(), offset estimate,
rate compensation, flat memory."""

from __future__ import annotations

import json
from functools import reduce
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy import stats as sps

from headcheck.align import align
from headcheck.errors import InputError
from headcheck.readers import read_heading
from headcheck.stream import StreamResult, stream_moments


TRUE_OFFSET = 0.25
BIAS = 0.1


def ship(t):
    """A manoeuvring heading (deg) crossing north, up to ~1.3 deg/s."""
    return 350.0 + 15.0 * np.sin(2 * np.pi * t / 240.0) + 6.0 * np.sin(2 * np.pi * t / 41.0 + 1.0)


def _xor(body):
    return "%02X" % reduce(lambda x, y: x ^ y, body.encode(), 0)


def _write_pair(d, seconds, *, seed=7, pt=0.1, pr=0.2, off=0.0, bias=0.0, tag=""):
    """Tested: NMEA HDT (+ other sentences, some bad checksums, a 3 s dropout); reference: CSV
    with stamps 0.04 s off the tested grid and a 2.5 s dropout. The tested clock runs ``off``
    ahead: its stamp t shows the heading of true time t - off."""
    rng = np.random.default_rng(seed)
    t = np.arange(0, seconds, pt)
    ta = t[~((t > seconds * 0.4) & (t < seconds * 0.4 + 3.0))]
    ha = (ship(ta - off) + bias + rng.normal(0, 0.03, ta.size)) % 360
    lines = []
    for i, (ti, hi) in enumerate(zip(ta, ha)):
        body = f"HEHDT,{hi:.3f},T"
        lines.append(f"{1.7e9 + ti:.3f},${body}*{_xor(body) if i % 997 else '00'}")
        if i % 5 == 0:
            lines.append(f"{1.7e9 + ti + 0.01:.3f},$TIROT,1.0,A*{_xor('TIROT,1.0,A')}")
    pa = Path(d) / f"tested_{seconds}{tag}.nmea"
    pa.write_text("\n".join(lines) + "\n")
    tb = np.arange(0.04, seconds + 5, pr)
    tb = tb[~((tb > seconds * 0.7) & (tb < seconds * 0.7 + 2.5))]
    hb = (ship(tb) + rng.normal(0, 0.02, tb.size)) % 360
    pb = Path(d) / f"reference_{seconds}{tag}.csv"
    pb.write_text("time,heading\n" + "".join(f"{1.7e9 + x:.3f},{y:.4f}\n" for x, y in zip(tb, hb)))
    return pa, pb


@pytest.fixture(scope="module")
def pairs(tmp_path_factory):
    d = tmp_path_factory.mktemp("stream")
    return {
        "ref_slow": _write_pair(d, 900, pt=0.1, pr=0.2, tag="a"),      # reference paired (slower)
        "ref_fast": _write_pair(d, 900, pt=0.2, pr=0.1, tag="b"),      # tested paired (slower)
        "offset": _write_pair(d, 1800, seed=11, off=TRUE_OFFSET, bias=BIAS, tag="c"),
    }


def _same_as_memory(sr, al, rel=1e-9):
    m = al.moments()
    assert sr.moments.n == m.n == al.n
    assert sr.moments.mean == pytest.approx(m.mean, rel=rel, abs=1e-12)
    assert sr.moments.var == pytest.approx(m.var, rel=rel)
    for k in ("m3", "m4"):
        assert getattr(sr.moments, k) == pytest.approx(getattr(m, k), rel=1e-7, abs=1e-15)
    assert sr.used == al.used and sr.rejected == al.rejected
    assert sr.n_segments == len(al.segments) and sr.gaps == al.gaps
    assert sr.slower == al.slower and sr.offset_applied_s == pytest.approx(al.offset_applied_s, abs=1e-12)
    assert sr.rate_compensated == al.rate_compensated and sr.rate_uncompensated == al.rate_uncompensated
    if al.rate_noise_factor is None:
        assert sr.rate_noise_factor is None
    else:
        assert sr.rate_noise_factor == pytest.approx(al.rate_noise_factor, rel=1e-9)


# --------------------------------------------------------------------------- equality with align()


@pytest.mark.parametrize("which", ["ref_slow", "ref_fast"])
@pytest.mark.parametrize("chunk", [16384, 65536, 8 << 20])
def test_streaming_with_compensation_equals_in_memory(pairs, which, chunk):
    pa, pb = pairs[which]
    a, b = read_heading(pa), read_heading(pb)
    al = align(a, b)
    raw = align(a, b, compensate_rate=False)
    # the compensation matters here (the stamps are 0.04-0.06 s apart on a turning ship), and the
    # dropouts leave some pairs uncompensated: both branches are exercised
    assert al.rate_compensated > 4000 and 0 < al.rate_uncompensated < 20
    assert abs(raw.moments().var / al.moments().var - 1) > 0.02
    assert len(al.gaps) == 2 and len(al.segments) >= 3  # both dropouts split x
    sr = stream_moments(pa, pb, tolerance_s=al.tolerance_s, max_gap_s=al.max_gap_s, chunk_bytes=chunk)
    _same_as_memory(sr, al)
    # records shorter than 3 offset blocks: the estimate is _offset_core on the whole record, as in align
    assert sr.offset_blocks == 1 and sr.offset_blocks_failed == 0
    assert sr.time_offset_s == pytest.approx(al.time_offset_s, rel=1e-12, abs=1e-15)
    assert sr.time_offset_sd_s == pytest.approx(al.time_offset_sd_s, rel=1e-12)
    assert sr.sync_variance == pytest.approx(al.sync_variance, rel=1e-6)


@pytest.mark.parametrize("interpolate", [False, True])
def test_streaming_without_compensation_or_interpolated_equals_in_memory(pairs, interpolate):
    pa, pb = pairs["ref_slow"]
    a, b = read_heading(pa), read_heading(pb)
    al = align(a, b, interpolate=interpolate, compensate_rate=False)
    sr = stream_moments(pa, pb, tolerance_s=al.tolerance_s, max_gap_s=al.max_gap_s, interpolate=interpolate,
                        compensate_rate=False, chunk_bytes=20000)
    _same_as_memory(sr, al)
    assert sr.rate_compensated == 0
    if interpolate:
        assert sr.interpolation_variance_factor == pytest.approx(al.interpolation_variance_factor, rel=1e-9)


@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(chunk=st.integers(4096, 300_000))
def test_result_does_not_depend_on_chunk_size(pairs, chunk):
    pa, pb = pairs["ref_fast"]
    kw = dict(tolerance_s=0.05, max_gap_s=0.6, offset_block_s=120.0)
    ref = _chunk_reference(pa, pb, kw)
    sr = stream_moments(pa, pb, chunk_bytes=chunk, **kw)
    assert sr.moments.n == ref.moments.n and sr.used == ref.used and sr.rejected == ref.rejected
    assert sr.moments.var == pytest.approx(ref.moments.var, rel=1e-9)
    assert (sr.rate_compensated, sr.rate_uncompensated) == (ref.rate_compensated, ref.rate_uncompensated)
    # the offset blocks are cut at fixed times: the same blocks, the same estimate
    assert sr.offset_blocks == ref.offset_blocks >= 3
    assert sr.time_offset_s == ref.time_offset_s and sr.time_offset_sd_s == ref.time_offset_sd_s


_CACHE: dict = {}


def _chunk_reference(pa, pb, kw):
    key = (str(pa), str(pb))
    if key not in _CACHE:
        _CACHE[key] = stream_moments(pa, pb, **kw)
    return _CACHE[key]


# --------------------------------------------------------------------------- clock offset


def test_offset_estimate_near_truth_with_batch_means_sd(pairs):
    pa, pb = pairs["offset"]
    al = align(read_heading(pa), read_heading(pb))
    sr = stream_moments(pa, pb, chunk_bytes=65536, offset_block_s=150.0)
    # 1800 s in 150 s blocks: 10 blocks, the last 300 s (the remainder joins the last block)
    assert sr.offset_blocks == 11 and sr.offset_blocks_failed == 0
    assert sr.offset_applied_s == 0.0
    # |z| < 4: a t statistic with 10 dof exceeds 4 with probability 0.25 %
    assert abs(sr.time_offset_s - TRUE_OFFSET) < 4 * sr.time_offset_sd_s
    assert abs(sr.time_offset_s - TRUE_OFFSET) < 4 * al.time_offset_sd_s
    # both sds estimate the sd of the whole-record estimate, from 11 blocks (10 dof) and from
    # align's 8 sub-blocks (7 dof): their squared ratio is ~F(10, 7); accept its central 99.8 %
    lo, hi = sps.f.ppf([0.001, 0.999], 10, 7)
    assert np.sqrt(lo) < sr.time_offset_sd_s / al.time_offset_sd_s < np.sqrt(hi)
    # unapplied, the offset dominates var(x) and the sync share says so
    assert sr.sync_variance > 0.5 * sr.moments.var


def test_offset_worker_does_not_cut_its_estimate(pairs, monkeypatch):
    """The streaming offset worker runs beside the reading and pairing: like align's offset
    thread it does not cut its estimate into pieces (headcheck.align.offset.alone), and the
    estimate is that of one thread."""
    import threading

    from headcheck.align import _par
    from headcheck.align import offset as O

    pa, pb = pairs["offset"]
    one = stream_moments(pa, pb, chunk_bytes=65536, offset_block_s=150.0)
    seen = []
    original = O.estimate_offset_arrays

    def spy(*a, **kw):
        seen.append((threading.current_thread().name.startswith("headcheck-offset-blocks"), _par.pieces(1 << 30)))
        return original(*a, **kw)

    monkeypatch.setattr(_par, "MIN_ELEMENTS", 1)
    monkeypatch.setattr(_par, "THREADS", 2)
    monkeypatch.setattr(O, "estimate_offset_arrays", spy)
    cut = stream_moments(pa, pb, chunk_bytes=65536, offset_block_s=150.0)
    # uncut on the worker (every block but the last), cut on the calling thread (the last one)
    assert {k for w, k in seen if w} == {1} and {k for w, k in seen if not w} == {2}
    assert (cut.time_offset_s, cut.time_offset_sd_s) == (one.time_offset_s, one.time_offset_sd_s)


def test_offset_auto_applies_the_estimate(pairs):
    pa, pb = pairs["offset"]
    none = stream_moments(pa, pb, chunk_bytes=65536, offset_block_s=150.0)
    auto = stream_moments(pa, pb, chunk_bytes=65536, offset_block_s=150.0, offset="auto")
    assert auto.offset_applied_s == auto.time_offset_s == none.time_offset_s
    # with the estimate applied (and stamps compensated) x is the bias plus white noise of
    # variance 0.03^2 + 0.02^2: mean within 5 standard errors of the true bias
    se = np.sqrt(auto.moments.var / auto.moments.n)
    assert abs(auto.moments.mean - BIAS) < 5 * se
    assert auto.moments.var < 0.1 * none.moments.var
    assert auto.sync_variance < 0.05 * auto.moments.var
    # and it is the in-memory alignment with that offset applied
    a, b = read_heading(pa), read_heading(pb)
    al = align(a, b, offset=auto.offset_applied_s, tolerance_s=auto.tolerance_s, max_gap_s=auto.max_gap_s)
    _same_as_memory(auto, al)


def test_numeric_offset_and_backward_compatible_offset_s(pairs):
    pa, pb = pairs["offset"]
    a, b = read_heading(pa), read_heading(pb)
    al = align(a, b, offset=TRUE_OFFSET)
    sr = stream_moments(pa, pb, tolerance_s=al.tolerance_s, max_gap_s=al.max_gap_s, offset=TRUE_OFFSET,
                        chunk_bytes=16384)
    old = stream_moments(pa, pb, tolerance_s=al.tolerance_s, max_gap_s=al.max_gap_s, offset_s=TRUE_OFFSET,
                         chunk_bytes=16384)
    _same_as_memory(sr, al)
    assert old.moments == sr.moments and old.offset_applied_s == TRUE_OFFSET
    assert sr.time_offset_s == pytest.approx(al.time_offset_s, rel=1e-12)  # one block: align's estimate
    with pytest.raises(ValueError, match="either"):
        stream_moments(pa, pb, offset="auto", offset_s=1.0)
    with pytest.raises(ValueError, match="offset must be"):
        stream_moments(pa, pb, offset="bogus")


def test_no_motion_offset_not_estimable(tmp_path):
    t = np.arange(0, 300, 0.2)
    pa, pb = tmp_path / "a.csv", tmp_path / "b.csv"
    pa.write_text("time,heading\n" + "".join(f"{x:.3f},10.0\n" for x in t))
    pb.write_text("time,heading\n" + "".join(f"{x + 0.05:.3f},10.1\n" for x in t))
    sr = stream_moments(pa, pb, chunk_bytes=4096)
    assert sr.time_offset_s is None and sr.sync_variance is None and sr.offset_blocks_failed == 1
    assert sr.moments.mean == pytest.approx(-0.1, abs=1e-9)
    d = sr.to_dict()
    json.dumps(d, allow_nan=False)
    assert d["time_offset_s"] is None and d["moments"]["n"] == t.size
    with pytest.raises(InputError, match="cannot be estimated"):
        stream_moments(pa, pb, offset="auto")


# --------------------------------------------------------------------------- memory, result


def _traced_peak(fn):
    """Peak bytes allocated (tracemalloc: Python objects and numpy buffers) while fn runs."""
    import gc
    import tracemalloc

    gc.collect()
    tracemalloc.start()
    try:
        out = fn()
        return out, tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def test_streaming_memory_flat(tmp_path):
    """Measured memory (tracemalloc peak), not the code's own counter, does not grow with file
    length: a 10x longer pair peaks within 20 % (+ 256 kB of fixed overhead) of the short one."""
    kw = dict(chunk_bytes=16384, offset_block_s=60.0, max_offset_s=5.0, acov_max_lag_s=20.0)
    p_short, p_long = _write_pair(tmp_path, 400), _write_pair(tmp_path, 4000)
    stream_moments(*p_short, **kw)  # imports and first-use caches outside the measurement
    short, m_short = _traced_peak(lambda: stream_moments(*p_short, **kw))
    long, m_long = _traced_peak(lambda: stream_moments(*p_long, **kw))
    assert long.moments.n > 9 * short.moments.n
    assert long.offset_blocks >= 20 and short.offset_blocks >= 3
    assert m_long <= 1.2 * m_short + (256 << 10), (m_short, m_long)
    auto, m_auto = _traced_peak(lambda: stream_moments(*p_long, offset="auto", **kw))
    assert m_auto <= 1.2 * m_short + (256 << 10), (m_short, m_auto)
    assert long.peak_buffer <= short.peak_buffer * 1.2 + 50  # the counter agrees


def test_to_dict_is_json_ready(pairs):
    sr = stream_moments(*pairs["ref_slow"], chunk_bytes=65536)
    assert isinstance(sr, StreamResult)
    d = sr.to_dict()
    s = json.dumps(d, allow_nan=False)
    for k in ("moments", "n_segments", "gaps", "used", "rejected", "peak_buffer", "time_offset_s",
              "time_offset_sd_s", "offset_applied_s", "sync_variance", "rate_compensated",
              "rate_uncompensated", "rate_noise_factor"):
        assert k in d
    assert json.loads(s)["rate_compensated"] == sr.rate_compensated > 0
    assert "offset=" in repr(sr)


def test_real_gyro_pair_streams_like_memory(skq):
    pa, pb = skq / "SKQ201822S_gyro_1-2018-12-06", skq / "SKQ201822S_gyro_2-2018-12-06"
    al = align(read_heading(pa), read_heading(pb))
    sr = stream_moments(pa, pb, tolerance_s=al.tolerance_s, max_gap_s=al.max_gap_s, chunk_bytes=16384)
    _same_as_memory(sr, al)
    assert sr.time_offset_s == pytest.approx(al.time_offset_s, rel=1e-12)


@settings(max_examples=20, deadline=None)
@given(block=st.integers(1, 64), seed=st.integers(0, 2**16))
def test_rate_terms_do_not_depend_on_the_pair_block(block, seed):
    """The compensation is evaluated in blocks of pairs over a slice of the reference: the block
    size changes no compensated pair and no sync-share term (beyond rounding)."""
    from headcheck.stream import _CoMoments, _rate_terms

    rng = np.random.default_rng(seed)
    tr = np.cumsum(rng.uniform(0.15, 0.25, 300))
    tr[150:] += 2.0  # a gap
    hr = ship(tr) % 360
    ridx = np.union1d(rng.choice(np.arange(tr.size), 120, replace=False), [0, 150])  # an edge, the gap
    dt = rng.uniform(-0.05, 0.05, ridx.size)
    x = rng.normal(0, 0.1, ridx.size)
    kw = dict(kr=2, max_gap=0.6, period=0.2, compensate=True)
    a, b = _CoMoments(), _CoMoments()
    x1, *c1 = _rate_terms(tr, hr, ridx, dt, x, acc=a, block=1 << 17, **kw)
    x2, *c2 = _rate_terms(tr, hr, ridx, dt, x, acc=b, block=block, **kw)
    np.testing.assert_allclose(x2, x1, rtol=0, atol=1e-12)
    assert c1[:2] == c2[:2] and 0 < c1[0] < ridx.size  # some pairs meet the gap or an edge
    assert c2[2] == pytest.approx(c1[2], rel=1e-12)
    for delta in (0.0, 0.3):
        assert b.sync(delta, 0.01) == pytest.approx(a.sync(delta, 0.01), rel=1e-9)


# --------------------------------------------------------------------------- live (issue 17)


def _feed_live(la, a, b, rng, max_chunk=400):
    """Feed two logs into a LiveAligner in random-size chunks, interleaved roughly in time."""
    pos = [0, 0]
    logs = (a, b)
    names = ("tested", "reference")
    while pos[0] < a.t.size or pos[1] < b.t.size:
        live = [i for i in (0, 1) if pos[i] < logs[i].t.size]
        i = min(live, key=lambda c: logs[c].t[pos[c]])
        k = int(rng.integers(1, max_chunk))
        sl = slice(pos[i], pos[i] + k)
        la.add(names[i], logs[i].t[sl], logs[i].heading[sl])
        pos[i] += k


@pytest.mark.parametrize("which", ["ref_slow", "ref_fast"])
def test_live_aligner_in_random_chunks_equals_align(pairs, which):
    from headcheck.stream import LiveAligner

    pa, pb = pairs[which]
    a, b = read_heading(pa), read_heading(pb)
    al = align(a, b)
    la = LiveAligner(tolerance_s=al.tolerance_s, max_gap_s=al.max_gap_s)
    _feed_live(la, a, b, np.random.default_rng(3))
    mid = la.snapshot()                 # everything finalised so far: all but the guard tail
    assert 0 < mid.moments.n <= al.n
    r = la.finish()
    m = al.moments()
    assert r.moments.n == al.n
    assert r.moments.mean == pytest.approx(m.mean, rel=1e-9, abs=1e-12)
    assert r.moments.var == pytest.approx(m.var, rel=1e-9)
    assert r.used == al.used and r.n_segments == len(al.segments) and r.gaps == al.gaps
    # the alignment's own rejections (the reader's are not the aligner's business)
    for ch in ("tested", "reference"):
        want = {k: v for k, v in al.rejected[ch].items() if k in ("outside_overlap", "in_gap", "unpaired")}
        assert r.rejected[ch] == want
    assert r.rate_compensated == al.rate_compensated
    assert r.time_offset_s == pytest.approx(al.time_offset_s, rel=1e-12, abs=1e-15)


def test_live_aligner_memory_is_bounded_and_rejects_disorder():
    from headcheck.stream import LiveAligner

    rng = np.random.default_rng(5)
    la = LiveAligner(offset_block_s=60.0, diagnostics=True)
    peaks = [0, 0]
    for k in range(0, 7200, 10):  # 2 h at 10 Hz / 5 Hz in 10 s chunks
        t = np.arange(k, k + 10, 0.1)
        tr = np.arange(k, k + 10, 0.2) + 0.03
        la.add("tested", t, (ship(t) + rng.normal(0, 0.02, t.size)) % 360)
        la.add("reference", tr, (ship(tr) + rng.normal(0, 0.02, tr.size)) % 360)
        if k > 600:
            peaks[k >= 3600] = max(peaks[k >= 3600], la.buffered)
    s = la.snapshot()
    assert s.moments.n > 35_000
    # bounded: at most 3 offset blocks (3 x 60 s x 15 Hz), the samples between two pairing
    # steps (step_samples = 4096), the pairing guard and one chunk; the same in both hours
    assert peaks[1] <= 3 * 60 * 15 + 4096 + 2 * 150 + 200
    assert peaks[1] <= 1.1 * peaks[0]
    with pytest.raises(ValueError, match="increasing time"):
        la.add("tested", np.array([5.0]), np.array([1.0]))
    with pytest.raises(ValueError, match="channel"):
        la.add("gyro", np.array([1e6]), np.array([1.0]))


# --------------------------------------------------------------------------- streaming diagnostics (issue 15)


def test_streaming_diagnostics_equal_whole_record_computations(pairs):
    """Autocovariance within segments, its n_eff / tau_var, the Schuler projection and the
    non-overlapping Allan deviation equal independent whole-record computations on align's x."""
    from headcheck.stats.autocorr import autocovariance, initial_sequence, variance_time

    pa, pb = pairs["ref_slow"]
    al = align(read_heading(pa), read_heading(pb))
    sr = stream_moments(pa, pb, tolerance_s=al.tolerance_s, max_gap_s=al.max_gap_s, chunk_bytes=16384,
                        acov_max_lag_s=40.0)
    d = sr.diagnostics
    assert d is not None and d.left_out and sr.left_out == d.left_out
    x, t = al.x, al.t
    g = autocovariance(x, d.max_lag, al.segments)
    np.testing.assert_allclose(d.autocovariance, g[:d.autocovariance.size], rtol=1e-8, atol=1e-12 * g[0])
    rho = g / g[0]
    assert d.tau_x == pytest.approx(initial_sequence(rho).tau, rel=1e-6)
    assert d.tau_var == pytest.approx(variance_time(rho, al.n).tau, rel=1e-6)
    m = al.moments()
    assert d.var_dx == pytest.approx((m.mu4 - m.mu2 ** 2) / m.n * d.tau_var, rel=1e-6)
    # Schuler sinusoid: ordinary least squares on the whole record
    w = 2 * np.pi / d.schuler_period_s
    X = np.column_stack([np.ones(x.size), np.cos(w * (t - t[0])), np.sin(w * (t - t[0]))])
    beta = np.linalg.lstsq(X, x, rcond=None)[0]
    assert d.schuler_amplitude == pytest.approx(np.hypot(beta[1], beta[2]), rel=1e-6, abs=1e-10)
    # Allan: non-overlapping averages of 2^j pairs within each segment
    rate = 1.0 / 0.2
    for tau, adev, cnt in zip(d.allan_taus_s[:6], d.allan_adev, d.allan_count):
        mlen = int(round(tau * rate))
        ssq, c = 0.0, 0
        for a0, b0 in al.segments:
            s = x[a0:b0]
            k = s.size // mlen
            if k >= 2:
                av = s[:k * mlen].reshape(k, mlen).mean(axis=1)
                ssq += float(np.sum(np.diff(av) ** 2))
                c += k - 1
        assert cnt == c and adev == pytest.approx(np.sqrt(ssq / (2 * c)), rel=1e-9)
    json.dumps(sr.to_dict(), allow_nan=False)


def test_batch_means_n_eff_of_ar1():
    """Block summaries: for AR(1) with phi = 0.9, n_eff / n = (1 - phi) / (1 + phi) = 0.0526;
    batch means of 4096+ blocks estimate it within 15 % (the se of a batch-means variance with
    ~ 240 blocks is sqrt(2/240) = 9 %)."""
    from scipy.signal import lfilter

    from headcheck._stream_stats import BlockMoments

    x = lfilter([1.0], [1.0, -0.9], np.random.default_rng(8).standard_normal(1_000_000))
    bm = BlockMoments(block=64, max_blocks=128)
    for a in range(0, x.size, 7777):
        bm.add(x[a:a + 7777])
    assert bm.n.size <= 256 and bm.block >= 4096
    ratio = bm.n_eff(float(np.var(x, ddof=1))) / x.size
    assert ratio == pytest.approx(0.1 / 1.9, rel=0.15)


def test_live_aligner_auto_offset_applies_the_early_estimate():
    """offset="auto": pairing waits for the estimate over the first auto_offset_s, then applies
    it; the tested clock runs 0.25 s ahead, so the applied offset is +0.25 (within 5 sd)."""
    from headcheck.stream import LiveAligner

    rng = np.random.default_rng(9)
    la = LiveAligner(offset="auto", auto_offset_s=300.0)
    for k in range(0, 900, 30):
        t = np.arange(k, k + 30, 0.1)
        tr = np.arange(k, k + 30, 0.2) + 0.04
        la.add("tested", t, (ship(t - TRUE_OFFSET) + rng.normal(0, 0.02, t.size)) % 360)
        la.add("reference", tr, (ship(tr) + rng.normal(0, 0.02, tr.size)) % 360)
        if k < 270:
            assert la.eng is None  # still estimating: nothing paired yet
    r = la.finish()
    assert r.offset_applied_s == pytest.approx(TRUE_OFFSET, abs=5 * (r.time_offset_sd_s or 1e-3) + 2e-3)
    assert abs(r.moments.mean) < 0.01  # the offset no longer biases x on the turning ship


def test_sine_p_value_is_uniform_without_a_sinusoid_and_small_with_one():
    """Under "no sinusoid" (white noise) P(p < q) = q, the chi^2_2 law of the Wald statistic of
    the two fitted components; with a sinusoid of 0.2 noise sd over 5 periods p is tiny; a span
    shorter than one period gives no p. Monte Carlo, 600 series, fixed seed: each fraction within
    3.5 binomial sd of q."""
    from headcheck._stream_stats import SineProjection

    rng = np.random.default_rng(11)
    t = np.arange(3000.0)
    ps = []
    for _ in range(600):
        sp = SineProjection(600.0)
        sp.add(rng.standard_normal(t.size), t)
        ps.append(sp.fit(1.0)[4])
    ps = np.array(ps)
    for q in (0.05, 0.2, 0.5):
        assert abs(np.mean(ps < q) - q) <= 3.5 * np.sqrt(q * (1 - q) / ps.size)
    sp = SineProjection(600.0)
    sp.add(0.2 * np.sin(2 * np.pi * t / 600.0) + rng.standard_normal(t.size), t)
    assert sp.fit(1.0)[4] < 1e-6
    sp = SineProjection(5000.0)  # 0.6 periods
    sp.add(0.2 * np.sin(2 * np.pi * t / 5000.0) + rng.standard_normal(t.size), t)
    assert np.isnan(sp.fit(1.0)[4])


def _schuler_pair(d, amp, seed):
    """6 h at 1 Hz (4.3 Schuler periods): the tested channel adds a bias, a Schuler oscillation of
    `amp` deg and white noise to a slowly turning ship; the reference only its own noise."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, 6 * 3600.0)
    truth = (30.0 + 0.004 * t + 2.0 * np.sin(2 * np.pi * t / 900.0)) % 360
    ht = (truth + 0.02 + amp * np.sin(2 * np.pi * t / 5064.0 + 0.7) + rng.normal(0, 0.01, t.size)) % 360
    hr = (truth + rng.normal(0, 0.005, t.size)) % 360
    pa, pb = Path(d) / f"t_{amp}.csv", Path(d) / f"r_{amp}.csv"
    for p, h in ((pa, ht), (pb, hr)):
        p.write_text("time,heading\n" + "".join(f"{1.7e9 + x:.3f},{y:.5f}\n" for x, y in zip(t, h)))
    return pa, pb


@pytest.mark.parametrize("amp", [0.03, 0.0])
def test_streaming_verdict_counts_a_detected_schuler_oscillation_as_in_memory(tmp_path, capsys, amp):
    """A Schuler oscillation the stream detects is a random-amplitude part of D~_x (~2 dof): the
    interval and its decision follow the in-memory analysis, which removes it and counts it the
    same way; without one, no periodic part is counted."""
    from headcheck import cli

    pa, pb = _schuler_pair(tmp_path, amp, seed=5)
    base = ["analyze", "--tested", str(pa), "--reference", str(pb), "--sigma-ref", "0.005", "--eps-ref", "0.05",
            "--sigma-max", "0.06", "--units", "deg", "--json"]
    assert cli.main(base) == 0
    mem = json.loads(capsys.readouterr().out)["runs"][0]
    assert cli.main(base + ["--stream"]) == 0
    st = json.loads(capsys.readouterr().out)["runs"][0]
    p = st["alignment"]["diagnostics"]["schuler_p_value"]
    schuler_mem = [c for c in mem["periodic"] if c["label"] == "schuler" and c["removed"]]
    if amp:
        assert schuler_mem and p < 1e-6
        # both intervals rest on the oscillation's ~2 dof: a few dof, not thousands
        assert st["interval_decision"]["dof"] < 6 and mem["interval_decision"]["dof"] < 6
        assert st["interval_decision"]["decision"] == mem["interval_decision"]["decision"] == "undecided"
        assert any("Schuler oscillation (streaming projection" in w for w in st["warnings"])
    else:
        assert not schuler_mem and p > 0.01
        assert st["interval_decision"]["dof"] > 100
        assert not any("Schuler oscillation (streaming projection" in w for w in st["warnings"])
