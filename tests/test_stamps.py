"""Tests of headcheck.readers.stamps: logger stamp forms against the stdlib's datetime, form
detection and refusals, and the vectorised stamp search against its Python twin."""

from __future__ import annotations

import datetime as dt
import re

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from headcheck.errors import InputError
from headcheck.readers.stamps import (MAX_PREFIX, detect_stamp_form, parse_stamp_text, split_prefix,
                                      stamp_bounds)

UTC = dt.timezone.utc


def parse_many(texts, form):
    """Parse several stamps in one buffer (one call of the vectorised parser)."""
    raw = "\n".join(texts).encode()
    buf = np.frombuffer(raw, dtype=np.uint8)
    s, pos = [], 0
    for x in texts:
        s.append(pos)
        pos += len(x.encode()) + 1
    s = np.array(s)
    e = s + np.array([len(x.encode()) for x in texts])
    return form.parse(buf, s, e)


datetimes = st.datetimes(min_value=dt.datetime(1971, 1, 1), max_value=dt.datetime(2099, 12, 31, 23, 59, 59))


def _ms(d: dt.datetime) -> dt.datetime:
    return d.replace(microsecond=d.microsecond // 1000 * 1000)


@given(st.lists(datetimes, min_size=1, max_size=20), st.sampled_from(["iso_t", "iso_space", "iso_z", "iso_off",
                                                                       "ymd_slash", "doy_plus", "doy_colon",
                                                                       "fmt_dmy", "fmt_mdy_f", "epoch"]))
@settings(max_examples=120, deadline=None)
def test_forms_match_datetime(ds, kind):
    ds = [_ms(d) for d in ds]
    off = dt.timezone(dt.timedelta(hours=-3, minutes=-30))
    time_format = None
    if kind == "iso_t":
        texts = [d.strftime("%Y-%m-%dT%H:%M:%S.%f") for d in ds]
        want = [d.replace(tzinfo=UTC).timestamp() for d in ds]
    elif kind == "iso_space":
        texts = [d.strftime("%Y-%m-%d %H:%M:%S") for d in ds]
        want = [d.replace(microsecond=0, tzinfo=UTC).timestamp() for d in ds]
    elif kind == "iso_z":
        texts = [d.strftime("%Y-%m-%dT%H:%M:%S.%f")[:-3] + "Z" for d in ds]
        want = [d.replace(tzinfo=UTC).timestamp() for d in ds]
    elif kind == "iso_off":
        texts = [d.strftime("%Y-%m-%dT%H:%M:%S") + "-03:30" for d in ds]
        want = [d.replace(microsecond=0, tzinfo=off).timestamp() for d in ds]
    elif kind == "ymd_slash":
        texts = [d.strftime("%Y/%m/%d %H:%M:%S.%f")[:-3] for d in ds]
        want = [d.replace(tzinfo=UTC).timestamp() for d in ds]
    elif kind in ("doy_plus", "doy_colon"):
        sep = "+" if kind == "doy_plus" else ":"
        texts = [d.strftime(f"%Y{sep}%j:%H:%M:%S.%f")[:-3] for d in ds]
        want = [d.replace(tzinfo=UTC).timestamp() for d in ds]
    elif kind == "fmt_dmy":
        time_format = "%d/%m/%Y %H:%M:%S"
        texts = [d.strftime(time_format) for d in ds]
        want = [d.replace(microsecond=0, tzinfo=UTC).timestamp() for d in ds]
    elif kind == "fmt_mdy_f":
        time_format = "%m/%d/%y %H:%M:%S.%f"
        ds = [d.replace(year=2000 + d.year % 69, day=min(d.day, 28)) for d in ds]  # %y: 00-68 -> 20xx (no Feb 29)
        texts = [d.strftime(time_format) for d in ds]
        want = [d.replace(tzinfo=UTC).timestamp() for d in ds]
    else:
        want = [d.replace(tzinfo=UTC).timestamp() for d in ds]
        texts = [f"{w:.3f}" for w in want]
    form = detect_stamp_form(texts[0], time_format=time_format)
    t, ok = parse_many(texts, form)
    assert ok.all()
    np.testing.assert_allclose(t, want, rtol=0, atol=5e-7)


@pytest.mark.parametrize("text, name", [
    ("2024-05-28T20:00:00.063000Z", "iso8601"),
    ("2024-05-28 20:00:00.063", "iso8601"),
    ("2024-05-28 20:00:00", "iso8601"),
    ("2024-05-28T20:00:00+02:00", "iso8601"),
    ("2024/05/28 20:00:00.573", "ymd-slash"),
    ("2024/05/28T20:00:00Z", "ymd-slash"),
    ("1717200000.063", "epoch"),
    ("2018+340:00:00:01.234", "doy"),
    ("2018:340:00:00:01.234", "doy"),
])
def test_detected_form_names(text, name):
    form = detect_stamp_form(text)
    assert form.name == name
    t = parse_stamp_text(text, form)
    assert np.isfinite(t)


def test_doy_without_year_needs_the_year_option():
    with pytest.raises(InputError, match=r"log\.txt:7: .*no year: give the year option"):
        detect_stamp_form("340:00:00:01.234", path="log.txt", line=7)
    form = detect_stamp_form("340:00:00:01.234", year=2018)
    want = dt.datetime(2018, 12, 6, 0, 0, 1, 234000, tzinfo=UTC).timestamp()  # day 340 of 2018
    assert parse_stamp_text("340:00:00:01.234", form) == pytest.approx(want, abs=1e-6)


@pytest.mark.parametrize("text", ["05/06/2024 10:00:00", "28/05/2024 20:00:00.5", "5.6.2024 10:00:00"])
def test_day_month_forms_are_refused_without_time_format(text):
    with pytest.raises(InputError) as exc:
        detect_stamp_form(text, path="gyro.log", line=3)
    msg = str(exc.value)
    assert msg.startswith("gyro.log:3: ambiguous date") and "time_format" in msg and "\n" not in msg
    f = detect_stamp_form(text, time_format="%d/%m/%Y %H:%M:%S") if "/" in text else None
    if f is not None:
        assert f.name == "format:%d/%m/%Y %H:%M:%S"


def test_explicit_format_reads_day_first_and_month_first():
    dmy = detect_stamp_form("", time_format="%d/%m/%Y %H:%M:%S")
    mdy = detect_stamp_form("", time_format="%m/%d/%Y %H:%M:%S")
    a = parse_stamp_text("05/06/2024 10:00:00", dmy)
    b = parse_stamp_text("05/06/2024 10:00:00", mdy)
    assert a == dt.datetime(2024, 6, 5, 10, tzinfo=UTC).timestamp()
    assert b == dt.datetime(2024, 5, 6, 10, tzinfo=UTC).timestamp()


def test_unknown_stamp_and_bad_formats():
    with pytest.raises(InputError, match="unrecognised time stamp 'noon'"):
        detect_stamp_form("noon")
    with pytest.raises(InputError, match="must come last"):
        detect_stamp_form("", time_format="%H:%M:%S.%f %Y-%m-%d")
    with pytest.raises(InputError, match="unsupported code %b"):
        detect_stamp_form("", time_format="%d %b %Y %H:%M")
    with pytest.raises(InputError, match="needs %H %M and a whole date"):
        detect_stamp_form("", time_format="%d %H:%M:%S")  # a day without month and year
    with pytest.raises(InputError, match="year must be"):
        detect_stamp_form("340:00:00:01.0", year="2018")


@pytest.mark.parametrize("text, sample, fmt", [
    ("2023-02-29T00:00:00", "2024-02-29T00:00:00", None), ("2024-13-01T00:00:00", "2024-02-29T00:00:00", None),
    ("2024-01-01T24:00:00", "2024-02-29T00:00:00", None), ("2023/02/29 00:00:00", "2024/02/29 00:00:00", None),
    ("2023+366:00:00:00", "2024+366:00:00:00", None), ("2024+000:00:00:00", "2024+366:00:00:00", None),
    ("31/04/2024 00:00:00", "", "%d/%m/%Y %H:%M:%S"), ("2024/01/01 00:60:00", "2024/01/01 00:00:00", None),
    ("2024/01/01 00:00:00.", "2024/01/01 00:00:00", None), ("2024/01/01 00:00:00X", "2024/01/01 00:00:00", None),
])
def test_impossible_stamps_do_not_parse(text, sample, fmt):
    form = detect_stamp_form(sample, time_format=fmt)
    assert np.isfinite(parse_stamp_text(sample, form)) if sample else True
    assert np.isnan(parse_stamp_text(text, form))


def test_leap_day_of_year():
    form = detect_stamp_form("2024+366:23:59:59")
    assert parse_stamp_text("2024+366:23:59:59", form) == dt.datetime(2024, 12, 31, 23, 59, 59, tzinfo=UTC).timestamp()


# --------------------------------------------------------------------------- finding the stamp


@pytest.mark.parametrize("prefix, stamp", [
    ("2024-05-28T20:00:00.063000Z GYRO ", "2024-05-28T20:00:00.063000Z"),
    ("NAV 2024/05/28 20:00:00.573 SEAPATH ", "2024/05/28 20:00:00.573"),
    ("GYRO1\t1717200000.5,", "1717200000.5"),
    ("2024-05-28 20:00:00.063 ", "2024-05-28 20:00:00.063"),
    ("SEAPATH ", None),
    ("", None),
])
def test_stamp_between_labels(prefix, stamp):
    b = prefix.encode()
    sp = split_prefix(b)
    assert (None if sp is None else b[sp[0]:sp[1]].decode()) == stamp
    buf = np.frombuffer(b + b"$", dtype=np.uint8)
    ss, se, has = stamp_bounds(buf, np.array([0]), np.array([len(b)]))
    assert bool(has[0]) == (stamp is not None)
    if stamp is not None:
        assert buf[ss[0]:se[0]].tobytes().decode() == stamp


tokens = st.one_of(st.sampled_from(["GYRO", "NAV", "SEAPATH", "x1", "2024-05-28", "20:00:00.5", "+3", "-", "17.5"]),
                   st.text(alphabet="ab09+-.:", min_size=1, max_size=6))
seps = st.sampled_from([" ", "  ", "\t", ",", ";", ", ", "[", "] ", "]"])


@given(st.lists(st.lists(st.tuples(tokens, seps), min_size=0, max_size=6), min_size=1, max_size=30))
@settings(max_examples=120, deadline=None)
def test_stamp_bounds_equals_python_twin(rows):
    """The vectorised search equals a plain regex tokenizer on every prefix."""
    prefixes = ["".join(t + s for t, s in r).encode() for r in rows]
    raw = b"$\n".join(prefixes) + b"$\n"
    buf = np.frombuffer(raw, dtype=np.uint8)
    ps, pos = [], 0
    for p in prefixes:
        ps.append(pos)
        pos += len(p) + 2
    ps = np.array(ps)
    pe = ps + np.array([len(p) for p in prefixes])
    ss, se, has = stamp_bounds(buf, ps, pe)
    for i, p in enumerate(prefixes):
        toks = [(m.start(), m.end()) for m in re.finditer(rb"[^ \t,;\[\]]+", p[:MAX_PREFIX])]
        lead = [(a, b) for a, b in toks if p[a:a + 1] in (b"0", b"1", b"2", b"3", b"4", b"5", b"6", b"7",
                                                          b"8", b"9", b"+", b"-")]
        assert bool(has[i]) == bool(lead)
        if lead:
            assert (ss[i] - ps[i], se[i] - ps[i]) == (lead[0][0], lead[-1][1])
            assert split_prefix(p) == (lead[0][0], lead[-1][1])


# --------------------------------------------------------------------------- numeric stamps' unit

from headcheck.readers import stamps as _st  # noqa: E402


def _steps(t0, step, n=500):
    return t0 + step * np.arange(n)


@pytest.mark.parametrize("values, name, want", [
    (_steps(1717200000.0, 0.1), None, None),  # POSIX seconds
    (_steps(0.0, 0.01), None, None),  # seconds since the start
    (_steps(1717200000000.0, 100.0), None, "epoch_ms"),
    (_steps(1717200000e6, 1e5), None, "epoch_us"),
    (_steps(1717200000e9, 1e8), None, "epoch_ns"),
    (_steps(739404.0, 0.1 / 86400), None, "datenum"),  # MATLAB datenum of 2024-06-01 at 10 Hz
    (_steps(45444.0, 1.0 / 86400), None, "excel"),  # Excel serial date at 1 Hz
    (_steps(30000.0, 0.1), None, None),  # seconds of a day in the Excel span: steps of seconds
    (_steps(739404.0, 0.1), None, None),  # seconds in the datenum span: steps of seconds
    (_steps(0.0, 10.0), "time_ms", "epoch_ms"),  # elapsed ms, named
    (_steps(0.0, 10.0), "t [us]", "epoch_us"),
    (_steps(0.0, 10.0), "status", None),  # ("us" is a word of the name, not a part of one)
])
def test_numeric_time_unit(values, name, want):
    got = _st.numeric_time_unit(values, name)
    assert (got.name if got is not None else None) == want


def test_numeric_time_unit_ignores_nan_and_refuses_impossible_sizes():
    v = _steps(1717200000000.0, 100.0)
    v[::7] = np.nan
    assert _st.numeric_time_unit(v).name == "epoch_ms"
    assert _st.numeric_time_unit(np.full(5, np.nan)) is None
    with pytest.raises(InputError, match=r"log\.csv: time stamps of about 5e\+12: neither POSIX seconds"):
        _st.numeric_time_unit(_steps(5e12, 100.0), path="log.csv")  # ms of the year 2128


def test_time_unit_to_seconds_against_the_stdlib():
    """ms / us by exact integer division (Python's int / int is correctly rounded), days by
    datetime's calendar."""
    ms = np.array([1717200000123, 1717200000223, 1717286399999], dtype=np.int64)
    np.testing.assert_array_equal(_st.EPOCH_MS.to_seconds(ms.astype(float)), [int(v) / 1000 for v in ms])
    us = np.array([1717200000123456, 1717200000223457])
    np.testing.assert_array_equal(_st.EPOCH_US.to_seconds(us.astype(float)), [int(v) / 10**6 for v in us])
    days = np.array([739404.0, 739404.25, 739404.5 + 1.0 / 86400])
    want = [(dt.datetime(1970, 1, 1, tzinfo=UTC) + dt.timedelta(days=float(d) - 719529)).timestamp() for d in days]
    np.testing.assert_allclose(_st.DATENUM.to_seconds(days), want, rtol=0, atol=1e-5)
    assert dt.datetime.fromtimestamp(float(_st.DATENUM.to_seconds([739404.0])[0]), UTC) == \
        dt.datetime(2024, 6, 1, tzinfo=UTC)
    assert dt.datetime.fromtimestamp(float(_st.EXCEL.to_seconds([45444.0])[0]), UTC) == \
        dt.datetime(2024, 6, 1, tzinfo=UTC)


# --------------------------------------------------------------------------- times of day

@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(0.001, 43000.0), min_size=1, max_size=60), st.floats(-39000.0, 39000.0),
       st.lists(st.integers(0, 60), max_size=4))
def test_time_of_day_dating_property(steps, lead, cuts):
    """True stamps t (steps under 12 h, across several midnights); their times of day t mod 86400
    dated by TimeOfDay, given a start_time within 11 h of t[0], are t again, bit for bit, also
    when fed in parts (the chunks of one log)."""
    from headcheck.readers.stamps import TimeOfDay

    t = np.round(1717200000.0 + np.cumsum(steps), 3)
    tod = np.mod(t, 86400.0)
    np.testing.assert_array_equal(TimeOfDay(float(t[0]) + lead).dated(tod), t)
    d = TimeOfDay(float(t[0]) + lead)
    parts = np.split(tod, sorted(set(min(c, tod.size) for c in cuts)))
    np.testing.assert_array_equal(np.concatenate([d.dated(p) for p in parts]), t)


def test_time_of_day_stamps_are_detected_and_need_no_date():
    f = detect_stamp_form("23:59:59.875")
    assert f.name == "time-of-day" and f.time_of_day
    assert parse_stamp_text("23:59:59.875", f) == 86399.875 and np.isnan(parse_stamp_text("24:00:00", f))
    g = detect_stamp_form("", time_format="%H%M%S")
    assert g.name == "time-of-day:%H%M%S" and parse_stamp_text("012345", g) == 5025.0
    assert not detect_stamp_form("2024-06-01 00:00:00").time_of_day
    with pytest.raises(InputError, match="whole date"):
        detect_stamp_form("", time_format="%m/%d %H:%M")  # a date without a year
