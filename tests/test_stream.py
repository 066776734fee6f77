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

SHARED = Path(__file__).resolve().parents[2] / "shared"
REAL = SHARED / "data" / "openrvdas-SKQ201822S"
needs_real = pytest.mark.skipif(not REAL.is_dir(), reason=f"shared real data not found at {REAL}")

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


def test_streaming_memory_flat(tmp_path):
    """The carried buffers and the offset blocks do not grow with file length (samples held)."""
    kw = dict(chunk_bytes=16384, offset_block_s=60.0, max_offset_s=5.0)
    short = stream_moments(*_write_pair(tmp_path, 300), **kw)
    long = stream_moments(*_write_pair(tmp_path, 1500), **kw)
    assert long.moments.n > 4 * short.moments.n
    assert long.offset_blocks >= 20 and short.offset_blocks >= 3
    assert long.peak_buffer <= short.peak_buffer * 1.2 + 50
    auto = stream_moments(*_write_pair(tmp_path, 1500), offset="auto", **kw)
    assert auto.peak_buffer <= short.peak_buffer * 1.2 + 50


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


@needs_real
def test_real_gyro_pair_streams_like_memory():
    pa, pb = REAL / "SKQ201822S_gyro_1-2018-12-06", REAL / "SKQ201822S_gyro_2-2018-12-06"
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
