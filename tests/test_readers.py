"""Tests of headcheck.readers: formats, checksums, bad-input accounting, real logger files, fuzzing."""

from __future__ import annotations

import datetime as dt
import math
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from conftest import assert_same_log, xor_checksum
from headcheck.errors import InputError
from headcheck.readers import (
    HeadingLog,
    detect_format,
    parse_decimal,
    parse_iso,
    read_difference,
    read_heading,
)

DATA = Path(__file__).resolve().parent / "data"
SHARED = Path(__file__).resolve().parents[2] / "shared"
REAL = SHARED / "data" / "openrvdas-SKQ201822S"
GYRO1 = REAL / "SKQ201822S_gyro_1-2018-12-06"
GYRO2 = REAL / "SKQ201822S_gyro_2-2018-12-06"
SEAPATH = REAL / "SKQ201822S_ins_seapath_position-2018-12-06"
needs_real = pytest.mark.skipif(not REAL.is_dir(), reason=f"shared real data not found at {REAL}")


def sentence(body: str, stamp: str | None = None, sep: str = " ") -> str:
    s = f"${body}*{xor_checksum(body)}"
    return f"{stamp}{sep}{s}" if stamp else s


def accounted(log: HeadingLog) -> bool:
    return log.t.size + sum(log.rejected.values()) + sum(log.skipped.values()) == log.lines


def grep_c(pattern: str, path: Path) -> int:
    """Count matching lines with grep -c (fallback: Python) - independent of the reader."""
    if shutil.which("grep"):
        out = subprocess.run(["grep", "-c", pattern, str(path)], capture_output=True, text=True)
        return int(out.stdout.strip() or 0)
    return sum(pattern in ln for ln in path.read_text().splitlines())


# --------------------------------------------------------------------------- real logger files


@needs_real
@pytest.mark.parametrize("path", [GYRO1, GYRO2])
def test_real_gyro_counts_match_grep(path):
    log = read_heading(path)
    assert log.format == "nmea" and log.source == "HDT" and log.address == "HEHDT"
    assert log.t.size == grep_c("$HEHDT", path) == 2000
    assert log.skipped == {"TIROT": grep_c("$TIROT", path), "PPLAN": grep_c("$PPLAN", path)}
    assert log.rejected == {}
    assert log.lines == sum(1 for _ in open(path, "rb"))
    assert accounted(log)
    assert np.all(np.diff(log.t) > 0)
    # first line, e.g. "2018-12-06T00:00:00.0117Z $HEHDT,092.34,T*13", parsed by the stdlib
    stamp, sent = next(ln for ln in open(path) if "$HEHDT" in ln).split()
    t0 = dt.datetime.fromisoformat(stamp.replace("Z", "+00:00")).timestamp()
    assert log.t[0] == pytest.approx(t0, abs=1e-6)
    assert log.heading[0] == pytest.approx(float(sent.split(",")[1]))
    assert 80 < log.heading.min() and log.heading.max() < 115  # README: 86..112 deg


@needs_real
def test_real_seapath_prefers_hdt_and_counts_others():
    log = read_heading(SEAPATH)
    assert log.source == "HDT" and log.address == "GPHDT"
    assert log.t.size == grep_c("$GPHDT", SEAPATH) == 500
    assert log.skipped["PSXN23"] == grep_c("$PSXN,23", SEAPATH)
    assert log.skipped["PSXN20"] == grep_c("$PSXN,20", SEAPATH)
    for typ in ("GPGGA", "GPRMC", "GPVTG", "GPZDA", "GPGST", "GPGBS", "GPGLL"):
        assert log.skipped[typ] == grep_c("$" + typ, SEAPATH)
    assert accounted(log)
    psxn = read_heading(SEAPATH, sentence="PSXN23")
    assert psxn.source == "PSXN23" and psxn.t.size == 500 and psxn.skipped["GPHDT"] == 500
    # PSXN,23 field 4 is the heading: first line "$PSXN,23,0.16,0.41,92.05,-0.00*29"
    assert psxn.heading[0] == pytest.approx(92.05)
    # the Seapath sends both from the same solution: headings agree to the printed digits
    assert np.max(np.abs(psxn.heading - log.heading)) < 0.011


# --------------------------------------------------------------------------- NMEA fixtures


def test_ths_keeps_mode_a_counts_others_by_mode():
    log = read_heading(DATA / "ths_modes.nmea")
    assert log.source == "THS"
    assert log.rejected == {"invalid_mode_V": 1, "invalid_mode_E": 1, "invalid_mode_M": 1, "bad_checksum": 1}
    assert log.first_bad["invalid_mode_V"] == [3] and log.first_bad["bad_checksum"] == [11]
    assert log.skipped == {"INROT": 1}
    assert log.t.size == 7 and accounted(log)
    assert log.time_basis == "epoch"
    assert log.heading[0] == pytest.approx(359.5) and log.heading[2] == pytest.approx(0.1)


def test_pashr_without_stamps_needs_start_and_rate():
    p = DATA / "pashr_nostamp.nmea"
    with pytest.raises(InputError, match="start_time and rate"):
        read_heading(p)
    log = read_heading(p, start_time="2024-06-01T12:00:00Z", rate=2.0)
    # the last line has no checksum: rejected unless allowed
    assert log.rejected == {"missing_checksum": 1} and log.t.size == 6
    t0 = dt.datetime(2024, 6, 1, 12, tzinfo=dt.timezone.utc).timestamp()
    np.testing.assert_allclose(log.t, t0 + np.arange(6) / 2.0)
    np.testing.assert_allclose(log.heading, 10 + 0.5 * np.arange(6))
    log2 = read_heading(p, start_time=100.0, rate=1.0, allow_missing_checksum=True)
    assert log2.t.size == 7 and log2.rejected == {} and log2.heading[-1] == pytest.approx(13.0)


def test_several_heading_types_default_hdt_and_sentence_option():
    p = DATA / "seapath_like.nmea"
    log = read_heading(p)
    assert log.source == "HDT" and log.skipped == {"PSXN23": 5, "PSXN20": 5}
    np.testing.assert_allclose(log.heading, 200 + np.arange(5))
    ps = read_heading(p, sentence="psxn,23")
    np.testing.assert_allclose(ps.heading, 200.5 + np.arange(5))
    assert ps.skipped == {"GPHDT": 5, "PSXN20": 5}
    with pytest.raises(InputError, match="THS"):
        read_heading(p, sentence="THS")


@given(st.lists(st.tuples(st.floats(0, 359.99), st.booleans()), min_size=1, max_size=40))
@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
def test_checksum_against_independent_xor(tmp_path_factory, items):
    """Lines with a corrupted checksum are rejected, the others kept; compared with Python XOR."""
    d = tmp_path_factory.mktemp("cs")
    lines, expect_good = [], []
    for i, (h, corrupt) in enumerate(items):
        body = f"HEHDT,{h:.2f},T"
        c = xor_checksum(body)
        if corrupt:
            c = "%02X" % ((int(c, 16) + 1 + i % 200) % 256)
        lines.append(f"{1000 + i}.000 ${body}*{c}")
        expect_good.append(not corrupt)
    p = d / "cs.nmea"
    p.write_text("\n".join(lines) + "\n")
    n_good = sum(expect_good)
    if n_good == 0:
        with pytest.raises(InputError):
            read_heading(p)
        return
    log = read_heading(p)
    assert log.t.size == n_good
    assert log.rejected.get("bad_checksum", 0) == len(items) - n_good
    bad_lines = [i + 1 for i, g in enumerate(expect_good) if not g]
    assert log.first_bad.get("bad_checksum", []) == bad_lines[:5]
    np.testing.assert_allclose(log.t, [1000 + i for i, g in enumerate(expect_good) if g])


def test_lowercase_hex_checksum_and_crlf(tmp_path):
    body = "HEHDT,123.40,T"
    c = xor_checksum(body).lower()
    p = tmp_path / "crlf.nmea"
    p.write_bytes(f"1.0,${body}*{c}\r\n2.0,${body}*{c}\r\n".encode())
    log = read_heading(p)
    assert log.t.tolist() == [1.0, 2.0] and log.rejected == {}


def test_time_order_repair_and_refusal(tmp_path):
    rows = [sentence("HEHDT,10.00,T", f"{t:.1f}", ",") for t in [1, 2, 2, 3, 2.5, 4] + list(range(5, 105))]
    p = tmp_path / "order.nmea"
    p.write_text("\n".join(rows) + "\n")
    log = read_heading(p)
    assert log.rejected == {"duplicate_time": 1, "backward_time": 1}
    assert log.first_bad == {"duplicate_time": [3], "backward_time": [5]}
    assert np.all(np.diff(log.t) > 0) and accounted(log)
    # a clock reset half way: cannot be repaired
    rows = [sentence("HEHDT,10.00,T", f"{t:.1f}", ",") for t in list(range(100, 200)) + list(range(0, 100))]
    p2 = tmp_path / "reset.nmea"
    p2.write_text("\n".join(rows) + "\n")
    with pytest.raises(InputError, match=r"reset\.nmea:101: time stamps not monotonic"):
        read_heading(p2)


def test_field_problems_counted(tmp_path):
    rows = [
        sentence("HEHDT,10.00,T", "1.0", ","),
        sentence("HEHDT,,T", "2.0", ","),  # empty
        sentence("HEHDT,abc,T", "3.0", ","),  # malformed
        sentence("HEHDT,361.00,T", "4.0", ","),  # out of range
        sentence("HEHDT,-1.00,T", "5.0", ","),  # out of range
        sentence("HEHDT,NaN,T", "6.0", ","),  # nan
        sentence("HEHDT,12.00,T", "xx", ","),  # bad time
        sentence("HEHDT,13.00,T"),  # missing time in a stamped file
        "garbage without dollar",
        "",
        sentence("HEHDT,360.00,T", "9.0", ","),  # 360 is north: kept as 0
    ]
    p = tmp_path / "f.nmea"
    p.write_text("\n".join(rows) + "\n")
    log = read_heading(p)
    assert log.rejected == {"empty": 1, "malformed": 2, "out_of_range": 2, "nan": 1, "bad_time": 1, "missing_time": 1}
    assert log.first_bad["malformed"] == [3, 9] and log.skipped == {"blank": 1}
    assert log.heading.tolist() == [10.0, 0.0] and accounted(log)


# --------------------------------------------------------------------------- bad files


def test_empty_and_no_valid_files(tmp_path):
    e = tmp_path / "empty.nmea"
    e.write_text("")
    with pytest.raises(InputError, match="empty.nmea: empty file"):
        read_heading(e)
    b = tmp_path / "blank.csv"
    b.write_text("\n\n  \n")
    with pytest.raises(InputError, match="blank.csv: empty file"):
        read_heading(b)
    bad = tmp_path / "allbad.nmea"
    bad.write_text("1.0,$HEHDT,10.00,T*00\n2.0,$HEHDT,11.00,T*00\n")
    with pytest.raises(InputError, match=r"allbad.nmea:1: no valid heading sentence.*bad_checksum"):
        read_heading(bad)
    c = tmp_path / "nohead.csv"
    c.write_text("time,heading\n1,x\n2,y\n")
    with pytest.raises(InputError, match="nohead.csv: no valid sample"):
        read_heading(c)
    with pytest.raises(InputError, match="missing.csv: no such file"):
        read_heading(tmp_path / "missing.csv")


# --------------------------------------------------------------------------- CSV / Parquet / difference


def test_csv_iso_header_and_columns():
    p = DATA / "heading_iso.csv"
    log = read_heading(p)
    assert log.format == "csv" and log.source == "heading" and log.time_basis == "iso"
    assert log.rejected == {"malformed": 1, "duplicate_time": 1}
    assert log.first_bad == {"malformed": [4], "duplicate_time": [6]}
    t0 = dt.datetime(2024, 6, 1, tzinfo=dt.timezone.utc).timestamp()
    np.testing.assert_allclose(log.t - t0, [0.0, 0.5, 1.5])
    np.testing.assert_allclose(log.heading, [359.8, 359.9, 0.1])
    by_index = read_heading(p, time_column=0, heading_column=2)
    np.testing.assert_array_equal(by_index.heading, log.heading)
    with pytest.raises(InputError, match="no heading column 'nope'"):
        read_heading(p, heading_column="nope")


def test_tsv_units_and_detection():
    p = DATA / "heading_arcmin.tsv"
    assert detect_format(p) == "csv"
    log = read_heading(p, heading_column="hdg_arcmin", unit="arcmin")
    np.testing.assert_allclose(log.heading, [10.0, 10.5, 21590 / 60])
    assert log.rejected == {"empty": 1} and log.time_basis == "seconds"


@pytest.mark.parametrize("unit,factor", [("rad", 180 / math.pi), ("mrad", 0.18 / math.pi), ("arcsec", 1 / 3600)])
def test_units(tmp_path, unit, factor):
    p = tmp_path / "u.csv"
    vals = [0.5, 1.0, 1.5]
    p.write_text("time,heading\n" + "".join(f"{i},{v}\n" for i, v in enumerate(vals)))
    log = read_heading(p, unit=unit)
    np.testing.assert_allclose(log.heading, np.array(vals) * factor)


def test_parquet_roundtrip(tmp_path):
    import polars as pl

    t = np.arange(10) * 0.1 + 1.7e9
    h = (355 + np.arange(10)) % 360.0
    p = tmp_path / "h.parquet"
    pl.DataFrame({"time": t, "heading": h}).write_parquet(p)
    log = read_heading(p)
    assert log.format == "parquet"
    np.testing.assert_array_equal(log.t, t)
    np.testing.assert_array_equal(log.heading, h)
    # datetime column
    p2 = tmp_path / "d.parquet"
    ts = pl.Series("time", (t * 1e6).astype("int64")).cast(pl.Datetime("us"))
    pl.DataFrame({"time": ts, "heading": h}).write_parquet(p2)
    np.testing.assert_allclose(read_heading(p2).t, t, atol=1e-6)


def test_read_difference():
    d = read_difference(DATA / "difference.csv")
    assert d.column == "x" and d.rejected == {"nan": 1}
    np.testing.assert_allclose(d.x, [0.01, -0.02, -0.01], atol=1e-9)  # 359.99 wraps to -0.01
    np.testing.assert_array_equal(d.t, [0.0, 1.0, 3.0])
    assert d.lines == 4


def test_read_difference_single_column(tmp_path):
    p = tmp_path / "x.csv"
    p.write_text("0.5\n-0.25\n190\n")
    d = read_difference(p, unit="arcmin")
    assert d.t is None
    np.testing.assert_allclose(d.x, [0.5 / 60, -0.25 / 60, 190 / 60])


# --------------------------------------------------------------------------- parsers vs Python


@given(st.floats(-1e6, 1e6, allow_nan=False), st.integers(0, 6))
@settings(max_examples=200, deadline=None)
def test_parse_decimal_matches_float(v, digits):
    s = f"{v:.{digits}f}"
    b = np.frombuffer(s.encode(), dtype=np.uint8)
    val, ok = parse_decimal(b, np.array([0]), np.array([b.size]))
    assert ok[0] and val[0] == float(s)


@given(st.datetimes(min_value=dt.datetime(1970, 1, 1), max_value=dt.datetime(2100, 1, 1)),
       st.sampled_from(["Z", "", "+02:00", "-0530"]), st.booleans())
@settings(max_examples=200, deadline=None)
def test_parse_iso_matches_datetime(d, tz, space):
    s = d.strftime("%Y-%m-%d") + (" " if space else "T") + d.strftime("%H:%M:%S.%f") + tz
    b = np.frombuffer(s.encode(), dtype=np.uint8)
    t, ok = parse_iso(b, np.array([0]), np.array([b.size]))
    ref = dt.datetime.fromisoformat(s.replace("Z", "+00:00").replace(" ", "T"))
    if ref.tzinfo is None:
        ref = ref.replace(tzinfo=dt.timezone.utc)
    assert ok[0] and t[0] == pytest.approx(ref.timestamp(), abs=2e-6)


def test_parse_iso_rejects_bad_dates():
    for s in ["2023-02-29T00:00:00", "2024-13-01T00:00:00", "2024-01-01T24:00:00", "2024-01-01T00:00", "2024-01-01T00:00:00.Z"]:
        b = np.frombuffer(s.encode(), dtype=np.uint8)
        assert not parse_iso(b, np.array([0]), np.array([b.size]))[1][0], s


# --------------------------------------------------------------------------- fuzzing

_GOOD = [sentence(f"HEHDT,{h:.2f},T", f"{100 + i * 0.5:.3f}", ",") for i, h in enumerate(np.linspace(350, 370, 30) % 360)]
_GOOD += [sentence("TIROT,-0003.0,A", "116.000", ","), sentence("INTHS,12.00,V", "117.0", ",")]
_GOOD_BYTES = ("\n".join(_GOOD) + "\n").encode()


@st.composite
def mutated(draw):
    data = bytearray(_GOOD_BYTES)
    for _ in range(draw(st.integers(1, 12))):
        op = draw(st.sampled_from(["flip", "insert", "delete", "dup"]))
        i = draw(st.integers(0, max(len(data) - 1, 0)))
        if op == "flip" and data:
            data[i] = draw(st.integers(0, 255))
        elif op == "insert":
            data[i:i] = draw(st.binary(min_size=1, max_size=8))
        elif op == "delete" and data:
            del data[i: i + draw(st.integers(1, 20))]
        elif op == "dup":
            data[i:i] = data[max(0, i - 40): i]
    return bytes(data)


def _check_fuzz(tmp_path, data: bytes, suffix: str, **kw):
    p = tmp_path / f"fuzz{suffix}"
    p.write_bytes(data)
    try:
        log = read_heading(p, **kw)
    except InputError as exc:
        assert str(p) in str(exc)
        return
    assert accounted(log)
    assert log.t.size == log.heading.size
    assert np.all(np.isfinite(log.t)) and np.all(np.diff(log.t) > 0)
    assert np.all((log.heading >= 0) & (log.heading < 360))


@given(mutated())
@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
def test_fuzz_mutated_nmea(tmp_path, data):
    _check_fuzz(tmp_path, data, ".nmea", format="nmea")


@given(st.binary(max_size=400))
@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
def test_fuzz_random_bytes(tmp_path, data):
    _check_fuzz(tmp_path, data, ".dat")
    _check_fuzz(tmp_path, data, ".nmea", format="nmea", start_time=0.0, rate=1.0, allow_missing_checksum=True)


_CSV = ("time,heading\n" + "".join(f"{i * 0.1:.1f},{(355 + i) % 360}\n" for i in range(20))).encode()


@given(st.lists(st.tuples(st.integers(0, len(_CSV) - 1), st.binary(min_size=0, max_size=4)), min_size=1, max_size=8))
@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
def test_fuzz_mutated_csv(tmp_path, edits):
    data = bytearray(_CSV)
    for i, b in edits:
        i = min(i, len(data))
        data[i: i + 1] = b
    _check_fuzz(tmp_path, bytes(data), ".csv", format="csv")
    p = tmp_path / "fd.csv"
    p.write_bytes(bytes(data))
    try:
        d = read_difference(p)
        assert d.x.size + sum(d.rejected.values()) + sum(d.skipped.values()) == d.lines
    except InputError:
        pass


# --------------------------------------------------------------------------- fixed-layout fast paths


def _read_general(p, monkeypatch, **kw):
    """The same file through the general scans only (fast paths switched off)."""
    import headcheck.readers as R

    with monkeypatch.context() as m:
        m.setattr(R.nmea_fixed, "_FAST_MIN", 10 ** 12)
        m.setattr(R.table, "fixed_csv_rows", lambda *a, **k: None)
        m.setattr(R.table, "fixed_csv_file", lambda *a, **k: None)
        return read_heading(p, **kw)


@given(st.lists(st.tuples(st.floats(0, 359.999), st.sampled_from(["ok", "ok", "ok", "cs", "mode", "big", "junk"])),
                min_size=70, max_size=160),
       st.sampled_from(["dec", "iso", "none"]), st.booleans(), st.sampled_from(["HEHDT", "INTHS", "GPHDT"]))
@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
def test_nmea_fixed_layout_equals_general_scan(tmp_path_factory, monkeypatch, items, stamp, crlf, addr):
    """Fixed-width logs take the fixed-column path; its result must equal the general scan's,
    and the kept headings must be Python's float() of the lines with a correct checksum."""
    d = tmp_path_factory.mktemp("fx")
    lines, expect = [], []
    for i, (h, kind) in enumerate(items):
        hs = f"{h:07.3f}" if kind != "big" else "361.000"
        tail = "T" if addr.endswith("HDT") else ("A" if kind != "mode" else "V")
        body = f"{addr},{hs},{tail}"
        c = xor_checksum(body)
        if kind == "cs":
            c = "%02X" % ((int(c, 16) + 1) % 256)
        s = f"${body}*{c}"
        if kind == "junk":
            s = s.replace(",", ";", 1)
        pre = {"dec": f"{1000 + i * 0.25:09.3f},", "iso": f"2024-06-01T00:{i // 60 % 60:02d}:{i % 60:02d}.500Z ",
               "none": ""}[stamp]
        lines.append(pre + s)
        if kind in ("ok",) or (kind == "mode" and addr.endswith("HDT")):
            expect.append(float(hs))
    p = d / "fx.nmea"
    p.write_bytes(("\r\n" if crlf else "\n").join(lines).encode() + (b"\r\n" if crlf else b"\n"))
    kw = {"start_time": 0.0, "rate": 4.0} if stamp == "none" else {}
    if not expect:
        with pytest.raises(InputError):
            read_heading(p, **kw)
        return
    fast = read_heading(p, **kw)
    assert_same_log(fast, _read_general(p, monkeypatch, **kw))
    np.testing.assert_array_equal(fast.heading, np.mod(expect, 360.0))
    assert accounted(fast)


def test_nmea_fixed_layout_mixed_sentences(tmp_path, monkeypatch):
    """Interleaved sentence types (lines of several lengths) and a blank line: same as general."""
    rows = []
    for i in range(300):
        rows.append(sentence(f"HEHDT,{(350 + i * 0.07) % 360:06.2f},T", f"{100 + i * 0.5:.3f}", ","))
        if i % 3 == 0:
            rows.append(sentence("TIROT,-0003.0,A", f"{100 + i * 0.5 + 0.1:.3f}", ","))
        if i == 150:
            rows.append("")
            rows.append(sentence("HEHDT,12.5,T", f"{100 + i * 0.5 + 0.2:.3f}", ","))  # other width
    p = tmp_path / "mix.nmea"
    p.write_text("\n".join(rows) + "\n")
    fast = read_heading(p)
    assert_same_log(fast, _read_general(p, monkeypatch))
    assert fast.skipped == {"TIROT": 100, "blank": 1} and fast.n == 301 and accounted(fast)


@pytest.mark.parametrize("neg", [False, True])
def test_fixed_csv_equals_polars(tmp_path, monkeypatch, neg):
    """A fixed-layout numeric CSV parsed at fixed columns gives polars' values (independent
    parser) and the same log as the polars path."""
    import polars as pl

    rng = np.random.default_rng(7)
    n = 6000  # above the size where the fixed-column path is tried
    t = 1717200000.0 + np.arange(n) * 0.02
    h = rng.uniform(0, 179.999, n)
    fmt = "{:.3f},-{:07.3f},{:d}\n" if neg else "{:.3f},{:07.3f},{:d}\n"
    p = tmp_path / "fx.csv"
    p.write_text("time,heading,flag\n" + "".join(fmt.format(a, b, i % 7) for i, (a, b) in enumerate(zip(t, h))))
    ref = pl.read_csv(p, schema_overrides={"time": pl.Float64, "heading": pl.Float64})
    log = read_heading(p)
    np.testing.assert_array_equal(log.t, ref["time"].to_numpy())
    np.testing.assert_array_equal(log.heading, np.mod(ref["heading"].to_numpy(), 360.0))
    assert_same_log(log, _read_general(p, monkeypatch))
    assert log.t.flags.writeable and log.heading.flags.writeable


@pytest.mark.parametrize("bad", ["361.500", "-181.000"])
def test_fixed_csv_heading_out_of_range_is_rejected_as_by_the_general_path(tmp_path, monkeypatch, bad):
    """The fixed-layout columns skip the empty / NaN / bad-stamp masks; a heading outside
    [-180, 360] still gets the general rule: that line rejected as out of range, the rest kept."""
    rng = np.random.default_rng(8)
    n = 6000
    t = 1717200000.0 + np.arange(n) * 0.02
    rows = [f"{a:.3f},{b:08.3f}\n" for a, b in zip(t, rng.uniform(0, 359.999, n))]
    rows[777] = f"{t[777]:.3f},{bad:>08s}\n"
    p = tmp_path / "fx.csv"
    p.write_text("time,heading\n" + "".join(rows))
    log = read_heading(p)
    assert log.rejected == {"out_of_range": 1} and log.n == n - 1 and log.first_bad["out_of_range"] == [779]
    assert_same_log(log, _read_general(p, monkeypatch))


def test_nmea_pieces_and_chunks_do_not_change_the_result(tmp_path, monkeypatch):
    """Splitting a chunk into pieces (and the file into chunks) is invisible in the result."""
    import headcheck.readers as R

    rows = [sentence(f"HEHDT,{(i * 0.37) % 360:07.3f},T", f"{1000 + i * 0.1:.3f}", ",") for i in range(4000)]
    rows[1234] = rows[1234].replace("HEHDT", "HEHDX")  # checksum now wrong
    rows[2000] = ""
    p = tmp_path / "pieces.nmea"
    p.write_text("\n".join(rows) + "\n")
    whole = read_heading(p)
    with monkeypatch.context() as m:
        m.setattr(R.nmea, "_PIECE_BYTES", 3000)
        assert_same_log(whole, R.read_nmea(p, chunk_bytes=20000))
        assert_same_log(whole, read_heading(p))
    assert whole.rejected == {"bad_checksum": 1} and whole.skipped == {"blank": 1} and accounted(whole)


@pytest.mark.parametrize("col", [3, 12, 20, 33])
def test_nmea_newline_inside_a_fixed_width_row(tmp_path, monkeypatch, col):
    """A newline in the middle of one row of a fixed-width file makes two short lines: the
    line numbers after it must still be those of the general scan."""
    rows = [sentence(f"HEHDT,{(i * 0.37) % 360:07.3f},T", f"{1000 + i * 0.1:.3f}", ",") for i in range(400)]
    b = bytearray(("\n".join(rows) + "\n").encode())
    width = len(rows[0]) + 1
    b[50 * width + col] = 10
    p = tmp_path / "nl.nmea"
    p.write_bytes(bytes(b))
    fast = read_heading(p)
    assert_same_log(fast, _read_general(p, monkeypatch))
    assert fast.lines == 401 and accounted(fast)


@pytest.mark.parametrize("threads", ["1", "2"])
@pytest.mark.parametrize("bad_row", [None, 1234])
def test_two_fixed_csv_files_read_at_once_share_the_pool_and_keep_their_own_layouts(tmp_path, monkeypatch,
                                                                                    threads, bad_row):
    """read_many of two fixed-layout CSV files with different layouts of the same line length
    (their pieces are jobs of one pool, each thread keeping a buffer and a template per file):
    both are decoded on the fixed path, each into its own log, the same as reading it alone; a
    bad row sends only its own file to the general path."""
    import headcheck.readers as R

    monkeypatch.setenv("HEADCHECK_THREADS", threads)
    monkeypatch.setattr(R.table, "FIXED_PIECE_BYTES", 2048)
    rng = np.random.default_rng(12)
    n = 6000
    t = 1717200000.0 + np.arange(n) * 0.01
    a = tmp_path / "a.csv"
    a.write_text("time,heading\n" + "".join(f"{x:.3f},{y:07.3f}\n" for x, y in zip(t, rng.uniform(0, 359.9, n))))
    rows = [f"{y:08.4f},{x:.2f}\n" for x, y in zip(t[::2], rng.uniform(0, 359.9, n // 2))]
    if bad_row is not None:
        rows[bad_row] = rows[bad_row][:3] + "z" + rows[bad_row][4:]
    b = tmp_path / "b.csv"
    b.write_text("heading,time\n" + "".join(rows))
    assert len(rows[0]) == len(a.read_text().splitlines()[1]) + 1  # the same line length
    fast = {}
    real = R.table.fixed_csv_file
    monkeypatch.setattr(R.table, "fixed_csv_file",
                        lambda src, *a, **k: fast.setdefault(Path(src.path).name, real(src, *a, **k)))
    both = R.read_many([(a, {}), (b, {})])
    assert fast["a.csv"] is not None and (fast["b.csv"] is None) == (bad_row is not None)
    monkeypatch.setattr(R.table, "fixed_csv_file", real)
    for log, p in zip(both, (a, b)):
        assert_same_log(log, read_heading(p))
    assert both[0].n == n and both[1].n == n // 2 - (bad_row is not None)


@pytest.mark.parametrize("jit", ["always", "0"])
@pytest.mark.parametrize("piece", [4096, 1 << 20])
@pytest.mark.parametrize("bad_row", [None, 4321])
def test_fixed_csv_file_pieces_equal_polars(tmp_path, monkeypatch, piece, jit, bad_row):
    """The piecewise fixed-layout read (compiled kernel or numpy, two threads, pieces of
    ``piece`` bytes) gives polars' values and the general path's log; a row that breaks the
    layout inside a piece (same length, a letter among the digits) sends the file to the
    general path, which rejects exactly that line."""
    import polars as pl

    import headcheck.readers as R

    monkeypatch.setenv("HEADCHECK_JIT", jit)
    if jit == "always" and R.kernels.get(10) is None:
        pytest.skip("numba not importable: only the numpy paths run")
    monkeypatch.setattr(R.table, "FIXED_PIECE_BYTES", piece)
    rng = np.random.default_rng(11)
    n = 9000
    t = 1717200000.0 + np.arange(n) * 0.02
    h = rng.uniform(0, 359.999, n)
    rows = [f"{a:.3f},{b:07.3f}\n" for a, b in zip(t, h)]
    if bad_row is not None:
        rows[bad_row] = rows[bad_row][:-3] + "x" + rows[bad_row][-2:]
    p = tmp_path / "pieces.csv"
    p.write_text("time,heading\n" + "".join(rows))
    calls = []
    real = R.table.fixed_csv_file
    monkeypatch.setattr(R.table, "fixed_csv_file", lambda *a, **k: calls.append(real(*a, **k)) or calls[-1])
    rescans = []
    real_rows = R.table.fixed_csv_rows
    monkeypatch.setattr(R.table, "fixed_csv_rows", lambda *a, **k: rescans.append(1) or real_rows(*a, **k))
    log = read_heading(p)
    assert len(calls) == 1 and log.lines == n and accounted(log)
    assert not rescans  # a plain file that breaks the layout is not scanned a second time
    assert (calls[0] is None) == (bad_row is not None)
    if bad_row is None:
        ref = pl.read_csv(p, schema_overrides={"time": pl.Float64, "heading": pl.Float64})
        np.testing.assert_array_equal(log.t, ref["time"].to_numpy())
        np.testing.assert_array_equal(log.heading, ref["heading"].to_numpy())
    else:
        assert log.n == n - 1 and log.rejected == {"malformed": 1} and log.first_bad == {"malformed": [bad_row + 2]}
    assert_same_log(log, _read_general(p, monkeypatch))


def test_a_long_logs_reader_hands_its_freed_buffers_back(tmp_path, monkeypatch):
    """A log of at least kernels.TRIM_MIN_SAMPLES samples (here lowered to 100) makes its reader
    trim the C heap once, for one file and for several columns of one table read together; a
    shorter one does not."""
    import headcheck.readers as R

    calls = []
    monkeypatch.setitem(R.kernels._STATE, "trim", lambda pad: calls.append(pad))  # malloc_trim's stand-in
    monkeypatch.setattr(R.kernels, "TRIM_MIN_SAMPLES", 100)
    short, long_ = tmp_path / "s.csv", tmp_path / "l.csv"
    short.write_text("time,heading\n" + "".join(f"{i}.0,{i % 360}.5\n" for i in range(50)))
    long_.write_text("time,heading\n" + "".join(f"{i}.0,{i % 360}.5\n" for i in range(500)))
    read_heading(short)
    assert calls == []
    read_heading(long_)
    assert calls == [0]
    R.read_many([(long_, {"heading_column": "heading"}), (long_, {"heading_column": 1})])
    assert calls == [0, 0]  # one table read once for both columns, trimmed once
    assert R.kernels.release_free_memory(99) is False and calls == [0, 0]


@settings(max_examples=60, deadline=None)
@given(st.lists(st.integers(0, 10**13 - 1), min_size=2, max_size=40), st.integers(0, 6), st.booleans())
def test_lead_digits_value_is_the_digits_value(values, spread, sort):
    """_lead_digits_value gives _digits_value's integers whether or not the rows share their
    leading digits (a value range of 10**spread around a base; sorted or not)."""
    from headcheck.readers._bytes import _digits_value, _lead_digits_value

    base = values[0]
    vals = [min(10**13 - 1, base + v % (10**spread)) for v in values]
    if sort:
        vals.sort()
    rows = [f"{v:013d}".encode() + b",x\n" for v in vals]
    M = np.frombuffer(b"".join(rows), dtype=np.uint8).reshape(len(rows), -1)
    cols = list(range(13))
    np.testing.assert_array_equal(_lead_digits_value(M, cols), _digits_value(M, cols))
    np.testing.assert_array_equal(_lead_digits_value(M, cols), vals)


_SPECIAL = [0.0, -0.0, 360.0, np.nextafter(360.0, 0.0), -1e-300, 5e-324, 720.5, -359.0, np.nan, -np.nan,
            np.inf, -np.inf]


@settings(max_examples=200, deadline=None)
@given(st.lists(st.one_of(st.floats(0.0, 359.999), st.sampled_from(_SPECIAL)), min_size=1, max_size=40))
def test_readers_wrap360_equals_wrap360_bit_for_bit(vals):
    """The readers' _wrap360 (one pass when every value is in [+0.0, 360)) is angles.wrap360,
    sign of zero included, whatever the values."""
    from headcheck.angles import wrap360
    from headcheck.readers._bytes import _wrap360

    h = np.array(vals, dtype=np.float64)
    with np.errstate(invalid="ignore"):  # (inf has no remainder)
        want = wrap360(h.copy())
        got = _wrap360(h.copy())
    np.testing.assert_array_equal(got, want)
    assert np.array_equal(np.signbit(got), np.signbit(want))
