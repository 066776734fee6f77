"""Tables as ship loggers export them (issue 11): title and comment lines, date and time in two
columns, spaces after separators, empty fields, several heading channels, columns that are
never the heading, ambiguous dates, navigation columns, difference units and round trips.
Fixtures are written by the helpers here (a few hundred lines each); expected values come
from the stdlib (datetime, float()) applied to the text written, never from the readers."""

from __future__ import annotations

import datetime as dt
from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from headcheck.errors import InputError
from headcheck.readers import (HeadingChunks, read_difference, read_heading, read_many, read_navigation_table)

N = 300
START = dt.datetime(2024, 9, 16, 0, 0, 8, 778000, tzinfo=dt.timezone.utc)


def accounted(log) -> bool:
    n = log.t.size if hasattr(log, "heading") else log.x.size
    return n + sum(log.rejected.values()) + sum(log.skipped.values()) == log.lines


def stamps(n=N, step_ms=500):
    return [START + dt.timedelta(milliseconds=step_ms * i) for i in range(n)]


def headings(n=N, seed=0, k=1):
    rng = np.random.default_rng(seed)
    return [np.round(rng.uniform(0, 359.9, n), 2) for _ in range(k)]


# --------------------------------------------------------------------------- layouts


def test_title_and_comment_lines_before_the_header(tmp_path):
    ts = stamps()
    (h,) = headings()
    p = tmp_path / "titled.csv"
    p.write_text("R/V Example gyro export\n# logger: SCS 4.2\n\nCreated 2024-09-16\ntime,heading\n"
                 + "".join(f"{t.isoformat().replace('+00:00', 'Z')},{v:.2f}\n" for t, v in zip(ts, h)))
    log = read_heading(p)
    assert log.header_line == 5 and log.lines == N and log.n == N and accounted(log)
    np.testing.assert_allclose(log.t, [t.timestamp() for t in ts], rtol=0, atol=1e-6)
    np.testing.assert_array_equal(log.heading, h)


@pytest.mark.parametrize("explicit", [False, True])
def test_date_and_time_columns(tmp_path, explicit):
    """``DATE_GMT, TIME_GMT`` with ``2024/09/16, 00:00:08.778``: spaces after the separators."""
    ts = stamps()
    (h,) = headings()
    p = tmp_path / "scs.csv"
    p.write_text("DATE_GMT, TIME_GMT, GYRO_HDG, ROLL\n" + "".join(
        f"{t:%Y/%m/%d}, {t:%H:%M:%S}.{t.microsecond // 1000:03d}, {v:.2f}, 0.5\n" for t, v in zip(ts, h)))
    kw = dict(date_column="DATE_GMT", time_column="TIME_GMT") if explicit else {}
    log = read_heading(p, **kw)
    assert log.source == "GYRO_HDG" and log.n == N and accounted(log)
    assert log.to_dict()["time_columns"] == ["DATE_GMT", "TIME_GMT"]
    np.testing.assert_allclose(log.t, [t.timestamp() for t in ts], rtol=0, atol=1e-6)
    np.testing.assert_array_equal(log.heading, h)
    chunks = HeadingChunks(p, chunk_bytes=2048, **kw)
    got = np.concatenate([t for t, _ in chunks])
    np.testing.assert_allclose(got, log.t, rtol=0, atol=1e-6)
    s = chunks.summary()
    assert s.lines == N and sum(s.rejected.values()) == 0


def _ws_rows(ts, h, layout):
    if layout == "matlab":  # save -ascii -double: leading spaces, exponents, no header
        return "".join(f"   {t.timestamp():.16e}   {v:.16e}\n" for t, v in zip(ts, h))
    # mixed: tabs on every other line only, so no one separator character splits all lines
    sep, end = {"space": (" ", "\n"), "runs": ("   ", "  \n"), "mixed": (" \t ", "\r\n")}[layout]
    seps = [sep if layout != "mixed" or i % 2 else "  " for i in range(len(ts) + 1)]
    return f"time{seps[0]}heading{end}" + "".join(f"{t.timestamp():.3f}{s}{v:.2f}{end}"
                                                   for t, v, s in zip(ts, h, seps[1:]))


@pytest.mark.parametrize("layout", ["space", "runs", "mixed", "matlab"])
def test_whitespace_separated_columns(tmp_path, layout):
    """Fields separated by runs of spaces or tabs (MATLAB's ``save -ascii``, fixed-width exports)
    read as their comma-separated twin; a blank line, a comment and a line of three fields are
    counted; chunked reading gives the same samples."""
    ts = stamps()
    (h,) = headings()
    text = _ws_rows(ts, h, layout)
    lines = text.splitlines(keepends=True)
    k = 1 if layout != "matlab" else 0  # the first data line
    body = lines[k + 40].rstrip("\r\n")
    lines[k + 40] = body + " 7" + lines[k + 40][len(body):]  # three fields: rejected
    lines.insert(k + 10, "  \n")
    lines.insert(k + 20, "# logger restarted\n")
    p = tmp_path / "ws.txt"
    p.write_text("".join(lines))
    log = read_heading(p)
    assert log.lines == N + 2 and log.n == N - 1 and accounted(log)
    assert log.rejected == {"field_count": 1} and log.skipped == {"blank": 1, "comment": 1}
    assert log.first_bad["field_count"] == [k + 40 + 3]  # after the blank line and the comment
    keep = np.arange(N) != 40
    want_t = [float(f"{t.timestamp():.16e}") if layout == "matlab" else round(t.timestamp(), 3) for t in ts]
    np.testing.assert_array_equal(log.t, np.asarray(want_t)[keep])
    np.testing.assert_array_equal(log.heading, h[keep])
    assert log.source == ("heading" if layout != "matlab" else "column_2")
    chunks = HeadingChunks(p, chunk_bytes=2048)
    got = [np.concatenate(a) for a in zip(*chunks)]
    np.testing.assert_array_equal(got[0], log.t)
    np.testing.assert_array_equal(got[1], log.heading)
    assert chunks.to_dict()["used"] == log.n and chunks.to_dict()["t_end"] == log.t[-1]


def test_whitespace_separated_date_and_time(tmp_path):
    ts = stamps()
    (h,) = headings()
    p = tmp_path / "dt.txt"
    p.write_text("date time heading\n" + "".join(
        f"{t:%Y/%m/%d} {t:%H:%M:%S}.{t.microsecond // 1000:03d}  {v:.2f}\n" for t, v in zip(ts, h)))
    log = read_heading(p)
    assert log.to_dict()["time_columns"] == ["date", "time"] and log.n == N and accounted(log)
    np.testing.assert_allclose(log.t, [t.timestamp() for t in ts], rtol=0, atol=1e-6)
    np.testing.assert_array_equal(log.heading, h)


def test_a_space_inside_a_field_keeps_the_separator(tmp_path):
    """``2024-09-16 00:00:08.778,12.34``: as many lines split on ',' as on whitespace, so ','
    (a separator character) is the separator, and the stamp keeps its space."""
    ts = stamps()
    (h,) = headings()
    p = tmp_path / "isospace.csv"
    p.write_text("time,heading\n" + "".join(f"{t:%Y-%m-%d %H:%M:%S}.{t.microsecond // 1000:03d},{v:.2f}\n"
                                            for t, v in zip(ts, h)))
    log = read_heading(p)
    assert log.source == "heading" and log.n == N and accounted(log)
    np.testing.assert_allclose(log.t, [t.timestamp() for t in ts], rtol=0, atol=1e-6)


@settings(max_examples=300, deadline=None)
@given(st.lists(st.sampled_from([b"a", b"7", b".", b" ", b"\t", b"\r", b"\n", b"  ", b" \r\n"]), max_size=40))
def test_whitespace_to_tabs_property(parts):
    """Line by line as ``re.split`` would: the runs of spaces, tabs and CRs at the ends go, each
    run between two fields becomes one tab, and the newlines stay."""
    import re

    from headcheck.readers.table import whitespace_to_tabs

    b = b"".join(parts)
    segs = b.split(b"\n")
    want = []
    for seg in segs:
        seg = seg.strip(b" \t\r")
        want.append(b"\t".join(re.split(rb"[ \t\r]+", seg)) if seg else b"")
    got = whitespace_to_tabs(np.frombuffer(b, dtype=np.uint8)).tobytes()
    assert got == b"\n".join(want)


def test_empty_fields_are_counted(tmp_path):
    ts = stamps()
    (h,) = headings()
    rows = [f"{t.timestamp():.3f},{v:.2f}" for t, v in zip(ts, h)]
    rows[10] = rows[10].split(",")[0] + ","  # line 12: empty heading
    rows[20] = "," + rows[20].split(",")[1]  # line 22: empty time
    p = tmp_path / "empty.csv"
    p.write_text("time,heading\n" + "\n".join(rows) + "\n")
    log = read_heading(p)
    assert log.rejected == {"empty": 1, "missing_time": 1}
    assert log.first_bad == {"empty": [12], "missing_time": [22]} and accounted(log)


def test_several_heading_channels_need_a_choice(tmp_path):
    ts = stamps()
    g1, g2, ins = headings(k=3)
    p = tmp_path / "multi.csv"
    p.write_text("TIME,GYRO1,GYRO2,INS,DIFF_G1_INS\n" + "".join(
        f"{t.timestamp():.3f},{a:.2f},{b:.2f},{c:.2f},{a - c:.2f}\n" for t, a, b, c in zip(ts, g1, g2, ins)))
    with pytest.raises(InputError, match="several columns could be the heading: GYRO1, GYRO2, INS") as e:
        read_heading(p)
    assert "\n" not in str(e.value)
    log = read_heading(p, heading_column="GYRO2")
    np.testing.assert_array_equal(log.heading, g2)
    a, b = read_many([(p, {"heading_column": "GYRO1"}), (p, {"heading_column": "INS"})])
    np.testing.assert_array_equal(a.heading, g1)
    np.testing.assert_array_equal(b.heading, ins)


@pytest.mark.parametrize("other", ["roll", "pitch", "heave", "lat", "latitude", "lon", "speed", "sog", "cog",
                                   "course", "rot", "depth", "temperature", "date"])
def test_columns_never_taken_as_the_heading(tmp_path, other):
    """``time,roll,pitch,gyro`` reads ``gyro`` (today: ``roll``, mean -3521 arcmin)."""
    ts = stamps(100)
    (h,) = headings(100)
    p = tmp_path / "att.csv"
    p.write_text(f"time,{other},gyro\n" + "".join(f"{t.timestamp():.3f},-3.5,{v:.2f}\n" for t, v in zip(ts, h)))
    log = read_heading(p)
    assert log.source == "gyro"
    np.testing.assert_array_equal(log.heading, h)


@pytest.mark.parametrize("name, text, msg", [
    ("nohdg.csv", "time,roll,pitch\n1,0.1,0.2\n2,0.1,0.2\n", "no heading column"),
    ("words.jsonl", '{"a": "x"}\n{"a": "y"}\n', r"words\.jsonl: the JSON records hold no number or time stamp")])
def test_a_table_without_a_heading_is_refused(tmp_path, name, text, msg):
    p = tmp_path / name
    p.write_text(text)
    with pytest.raises(InputError, match=msg):
        read_heading(p)


def test_ambiguous_day_month_needs_time_format(tmp_path):
    ts = stamps(200, step_ms=3_600_000 * 7)  # crosses days: 16/09, 17/09, ...
    (h,) = headings(200)
    p = tmp_path / "dmy.csv"
    p.write_text("time,heading\n" + "".join(f"{t:%d/%m/%Y %H:%M:%S},{v:.2f}\n" for t, v in zip(ts, h)))
    with pytest.raises(InputError, match="time_format"):
        read_heading(p)
    log = read_heading(p, time_format="%d/%m/%Y %H:%M:%S")
    np.testing.assert_allclose(log.t, [t.replace(microsecond=0).timestamp() for t in ts], rtol=0, atol=1e-6)
    assert log.stamp_form.startswith("format:") and accounted(log)


def test_source_description(tmp_path):
    ts = stamps()
    (h,) = headings()
    p = tmp_path / "desc.csv"
    rows = [f"{t.timestamp():.3f},{v:.2f}" for t, v in zip(ts, h)]
    rows[3] += ",9"
    p.write_text("# export\ntime,heading\n" + "\n".join(rows) + "\n\n")
    d = read_heading(p).to_dict()
    assert {k: d[k] for k in ("format", "source", "lines", "used", "rejected", "skipped", "header_line")} == {
        "format": "csv", "source": "heading", "lines": N + 1, "used": N - 1, "rejected": {"field_count": 1},
        "skipped": {"blank": 1}, "header_line": 2}
    assert d["path"] == str(p) and d["stamp_form"] == "seconds" and "compression" not in d


# --------------------------------------------------------------------------- navigation columns


def test_read_navigation_table(tmp_path):
    ts = stamps()
    rng = np.random.default_rng(5)
    lat = np.round(rng.uniform(-70, 70, N), 6)
    sog = np.round(rng.uniform(0, 12, N), 2)
    rot = np.round(rng.uniform(-30, 30, N), 1)  # deg/min
    rows = [f"{t:%Y/%m/%d},{t:%H:%M:%S}.{t.microsecond // 1000:03d},{a:.6f},{b:.2f},{c:.1f}"
            for t, a, b, c in zip(ts, lat, sog, rot)]
    rows[7] = rows[7].rsplit(",", 3)[0] + ",,{:.2f},{:.1f}".format(sog[7], rot[7])  # empty latitude
    rows[9] = rows[9].rsplit(",", 3)[0] + ",95.0,{:.2f},{:.1f}".format(sog[9], rot[9])  # latitude out of range
    p = tmp_path / "nav.csv"
    p.write_text("DATE_GMT,TIME_GMT,LAT,SOG,ROT\n" + "\n".join(rows) + "\n")
    nav = read_navigation_table(p, time_column="TIME_GMT", date_column="DATE_GMT", lat_column="LAT",
                                speed_column="SOG", rot_column="ROT")
    np.testing.assert_allclose(nav.t, [t.timestamp() for t in ts], rtol=0, atol=1e-6)
    expect_lat = lat.copy()
    expect_lat[[7, 9]] = np.nan
    np.testing.assert_array_equal(nav.lat_deg, expect_lat)
    np.testing.assert_array_equal(nav.speed_kn, sog)
    np.testing.assert_allclose(nav.rot_deg_s, rot / 60.0, rtol=1e-15)
    assert nav.lon_deg is None and nav.course_deg is None
    assert nav.rejected == {"lat_deg:empty": 1, "lat_deg:out_of_range": 1}
    assert nav.sources == {"lat_deg": "LAT", "speed_kn": "SOG", "rot_deg_s": "ROT"}


# --------------------------------------------------------------------------- difference units


def _diff_rows(n=200, seed=2):
    rng = np.random.default_rng(seed)
    t = np.arange(n) * 0.5
    x = rng.normal(0.5, 2.0, n)  # arcmin
    return t, x


@pytest.mark.parametrize("layout,kw,unit,source", [
    ("t_s,x_arcmin\n", {}, "arcmin", "file"),
    ("# unit: arcmin\nt,x\n", {}, "arcmin", "file"),
    ("t,x\n", {"unit": "arcmin"}, "arcmin", "user"),
    ("t,x\n", {}, "deg", "default"),
    ("t_s,x_arcsec\n", {}, "arcsec", "file"),
])
def test_difference_unit_from_file_user_or_default(tmp_path, layout, kw, unit, source):
    t, x = _diff_rows()
    p = tmp_path / "d.csv"
    p.write_text(layout + "".join(f"{float(a)!r},{float(b)!r}\n" for a, b in zip(t, x)))
    d = read_difference(p, **kw)
    assert (d.unit, d.unit_source) == (unit, source)
    assert d.to_dict()["unit"] == unit and d.to_dict()["unit_source"] == source and accounted(d)
    per_deg = {"deg": 1.0, "arcmin": 60.0, "arcsec": 3600.0}[unit]
    np.testing.assert_array_equal(d.x, x * (1.0 / per_deg))  # angles.unit_factor multiplies; no wrap needed
    np.testing.assert_array_equal(d.t, t)


def test_difference_unit_conflict_refused(tmp_path):
    p = tmp_path / "c.csv"
    p.write_text("t_s,x_arcmin\n0,1.0\n1,2.0\n")
    with pytest.raises(InputError, match="arcmin.*unit='deg'"):
        read_difference(p, unit="deg")


def test_round_trip_of_the_series_frame(tmp_path):
    """campaign.RunResult.series_frame written as CSV reads back with the same values: with
    the unit stated by the caller (columns t, x) and with the unit in the column name."""
    import polars as pl

    from headcheck.campaign import RunResult

    t, x = _diff_rows(300, seed=4)
    segs = [(0, 120), (120, 300)]
    frame = RunResult.series_frame(SimpleNamespace(series=(t, x, segs), units="arcmin"))
    p = tmp_path / "series.csv"
    frame.write_csv(p)
    stated = "x_arcmin" in frame.columns  # the frame names its unit (issue 11) or the caller states it
    d = read_difference(p) if stated else read_difference(p, unit="arcmin")
    assert d.unit == "arcmin" and d.unit_source == ("file" if stated else "user")
    np.testing.assert_array_equal(d.t, t)
    np.testing.assert_array_equal(d.x, x * (1.0 / 60.0))  # exact: the reader multiplies by 1/60
    named = frame if stated else frame.rename({"t": "t_s", "x": "x_arcmin"})
    q = tmp_path / "series_named.csv"
    named.write_csv(q)
    e = read_difference(q)
    assert (e.column, e.unit, e.unit_source) == ("x_arcmin", "arcmin", "file")
    np.testing.assert_array_equal(e.x, d.x)
    np.testing.assert_array_equal(e.t, t)
    pq = tmp_path / "series.parquet"
    named.write_parquet(pq)
    f = read_difference(pq)
    assert f.unit == "arcmin"
    np.testing.assert_array_equal(f.x, d.x)
    assert pl.read_csv(q).columns == ["t_s", "x_arcmin", "segment"]


def test_same_table_with_two_heading_columns_is_read_once(tmp_path, monkeypatch):
    import headcheck.readers as R

    ts = stamps()
    g1, g2 = headings(k=2)
    p = tmp_path / "two.csv"
    p.write_text("time,gyro1,gyro2\n" + "".join(f"{t.timestamp():.3f},{a:.2f},{b:.2f}\n"
                                                for t, a, b in zip(ts, g1, g2)))
    calls = []
    real = R.read_table_headings

    def counting(path, cols, **kw):
        calls.append(list(cols))
        return real(path, cols, **kw)

    monkeypatch.setattr(R, "read_table_headings", counting)
    a, b, c = read_many([(p, {"heading_column": "gyro1"}), (p, {"heading_column": "gyro2"}),
                         (p, {"heading_column": "gyro1"})])
    assert calls == [["gyro1", "gyro2"]] and a is c
    np.testing.assert_array_equal(a.heading, g1)
    np.testing.assert_array_equal(b.heading, g2)
    assert a.source == "gyro1" and b.source == "gyro2" and accounted(a) and accounted(b)


def test_options_that_do_not_apply_are_refused(tmp_path):
    p = tmp_path / "o.csv"
    p.write_text("time,heading\n1,2\n2,3\n")
    for kw in ({"sentence": "HDT"}, {"talker": "HE"}, {"allow_missing_checksum": True}):
        with pytest.raises(InputError, match="does not apply to csv"):
            read_heading(p, **kw)
    q = tmp_path / "o.nmea"
    q.write_text("1.0,$HEHDT,10.00,T*10\n2.0,$HEHDT,11.00,T*11\n")
    with pytest.raises(InputError, match="does not apply to nmea"):
        read_heading(q, heading_column="heading")
    with pytest.raises(InputError, match="degrees"):
        read_heading(q, unit="arcmin")
    with pytest.raises(InputError, match="unknown format"):
        read_heading(p, format="xml")


def test_to_dict_names_talker_and_navigation():
    from headcheck.readers import HeadingLog
    from headcheck.readers.navigation import NavigationSeries

    nav = NavigationSeries(t=np.zeros(3), lat_deg=np.zeros(3), speed_kn=np.ones(3))
    d = HeadingLog("p.nmea", np.arange(3.0), np.zeros(3), "nmea", "HDT", 4, skipped={"GPGGA": 1},
                   address="HEHDT", navigation=nav).to_dict()
    assert d["talker"] == "HE" and d["used"] == 3 and d["navigation"] == ["lat_deg", "speed_kn"]
    assert HeadingLog("p", np.zeros(1), np.zeros(1), "nmea", "PASHR", 1, address="PASHR").to_dict()["talker"] is None


def test_parquet_directory_refused(tmp_path):
    d = tmp_path / "x.parquet"
    d.mkdir()
    with pytest.raises(InputError, match="directory"):
        read_heading(d)


@pytest.mark.parametrize("form", ["ms", "ms_named", "us", "datenum", "excel"])
def test_numeric_stamps_in_other_units_are_seconds(tmp_path, form):
    """Epoch ms / us (by their size, or a ``_ms`` column name for elapsed ms) and day counts
    (MATLAB datenum, Excel) read as POSIX seconds, in memory, chunk by chunk and from Parquet,
    and the log says which unit it was; expected values from Python's int division and datetime."""
    import polars as pl

    ts = stamps()
    (h,) = headings()
    ms = [round(t.timestamp() * 1000) for t in ts]
    name = "time"
    if form in ("ms", "ms_named"):
        vals = [m - ms[0] if form == "ms_named" else m for m in ms]
        text = [str(v) for v in vals]
        want = [v / 1000 for v in vals]
        name = "time_ms" if form == "ms_named" else "time"
    elif form == "us":
        text = [str(m * 1000) for m in ms]
        want = [m / 1000 for m in ms]
    else:
        shift = 719529 if form == "datenum" else 25569
        days = [(t - dt.datetime(1970, 1, 1, tzinfo=dt.timezone.utc)) / dt.timedelta(days=1) + shift for t in ts]
        text = [f"{d:.10f}" for d in days]
        want = [t.timestamp() for t in ts]
    p = tmp_path / "u.csv"
    p.write_text(f"{name},heading\n" + "".join(f"{a},{v:.2f}\n" for a, v in zip(text, h)))
    unit = {"ms": "epoch_ms", "ms_named": "epoch_ms", "us": "epoch_us"}.get(form, form)
    log = read_heading(p)
    assert log.stamp_form == unit and log.to_dict()["time_basis"] == unit and accounted(log)
    np.testing.assert_allclose(log.t, want, rtol=0, atol=1e-5 if form in ("datenum", "excel") else 0)
    ch = HeadingChunks(p, chunk_bytes=1024)
    np.testing.assert_array_equal(np.concatenate([a for a, _ in ch]), log.t)
    assert ch.summary().stamp_form == unit
    pq = tmp_path / "u.parquet"
    col = pl.Series(name, [int(v) for v in text]) if form != "datenum" and form != "excel" else \
        pl.Series(name, [float(v) for v in text])
    pl.DataFrame({name: col, "heading": h}).write_parquet(pq)
    lp = read_heading(pq)
    assert lp.stamp_form == unit
    np.testing.assert_array_equal(lp.t, log.t)


@pytest.mark.parametrize("start", [None, "2024-09-16T23:00:00Z"])
def test_time_of_day_stamps_across_midnight(tmp_path, start):
    """``hh:mm:ss.sss`` without a date, across midnight: dated on start_time's day (else
    1970-01-01), the day after midnight added; chunked reading agrees; expected from datetime."""
    t0 = dt.datetime(2024, 9, 16, 23, 59, 30, tzinfo=dt.timezone.utc)
    ts = [t0 + dt.timedelta(milliseconds=250 * i) for i in range(N)]  # to 00:00:44.75
    (h,) = headings()
    p = tmp_path / "tod.csv"
    p.write_text("utc,heading\n" + "".join(f"{t:%H:%M:%S}.{t.microsecond // 1000:03d},{v:.2f}\n"
                                          for t, v in zip(ts, h)))
    kw = {"start_time": start} if start else {}
    log = read_heading(p, **kw)
    day = dt.datetime(2024, 9, 16, tzinfo=dt.timezone.utc) if start else dt.datetime(1970, 1, 1, tzinfo=dt.timezone.utc)
    want = [(day + (t - t0.replace(hour=0, minute=0, second=0))).timestamp() for t in ts]
    assert log.stamp_form == "time-of-day" and log.n == N and accounted(log) and log.rejected == {}
    np.testing.assert_allclose(log.t, want, rtol=0, atol=1e-6)
    ch = HeadingChunks(p, chunk_bytes=1024, **kw)
    np.testing.assert_array_equal(np.concatenate([a for a, _ in ch]), log.t)


def test_difference_series_with_time_of_day_across_midnight(tmp_path):
    t0 = dt.datetime(2024, 6, 1, 23, 59, 0)
    p = tmp_path / "dtod.csv"
    p.write_text("utc,x_arcmin\n" + "".join(f"{t0 + dt.timedelta(seconds=0.5 * i):%H:%M:%S.%f},{i % 7}\n"
                                            for i in range(400)))
    d = read_difference(p)
    assert d.x.size == 400 and d.rejected == {}
    np.testing.assert_array_equal(np.diff(d.t), 0.5)  # the samples after midnight kept, in order


@pytest.mark.parametrize("name, unit, scale", [("heading_rad", "rad", np.pi / 180),
                                               ("Heading [rad]", "rad", np.pi / 180),
                                               ("hdg_mrad", "mrad", 1000 * np.pi / 180),
                                               ("gyro (arcmin)", "arcmin", 60.0),
                                               ("Heading (°)", "deg", 1.0), ("Heading [deg]", "deg", 1.0),
                                               ("gyro", "deg", 1.0)])
def test_the_heading_columns_name_states_its_unit(tmp_path, name, unit, scale):
    """A heading column named ``heading_rad`` or ``Heading [rad]`` is read in radians (today
    degrees: 0.17 for 10 deg), in memory and chunk by chunk; the log says the unit; a unit
    option that contradicts the name is refused."""
    ts = stamps()
    h = np.round(np.linspace(350.0, 359.0, N), 6)  # (in range in every unit: the name decides)
    p = tmp_path / "u.csv"
    p.write_text(f"time,{name}\n" + "".join(f"{t.timestamp():.3f},{float(v * scale)!r}\n" for t, v in zip(ts, h)),
                 encoding="utf-8")
    log = read_heading(p)
    assert log.unit == unit and log.to_dict()["unit"] == unit and log.source == name and accounted(log)
    np.testing.assert_allclose(log.heading, h, rtol=0, atol=1e-9)
    ch = HeadingChunks(p, chunk_bytes=2048)
    np.testing.assert_array_equal(np.concatenate([b for _, b in ch]), log.heading)
    assert ch.summary().unit == unit
    if unit != "deg":
        with pytest.raises(InputError, match=f"states unit {unit}, but unit='arcsec' was given"):
            read_heading(p, unit="arcsec")


def test_a_difference_columns_bracketed_unit():
    from headcheck.readers.table import unit_from_name

    assert unit_from_name("x [arcmin]") == ("x", "arcmin") and unit_from_name("dx (mrad)") == ("dx", "mrad")
    assert unit_from_name("x_arcsec") == ("x", "arcsec") and unit_from_name("x [m]") == ("x [m]", None)
    assert unit_from_name("heading_deg") == ("heading", "deg") and unit_from_name("roll_rate") == ("roll_rate", None)


def test_json_records_as_a_logger_writes_them(tmp_path):
    """openrvdas-style JSON Lines (``{"data_id": .., "timestamp": .., "fields": {"HeadingTrue":
    ..}}``): the nested heading is found, a bad line and a blank line are counted at their line
    numbers, and an array of the same objects reads the same samples; the values are the ones
    json.dumps wrote."""
    import json

    ts = stamps()
    (h,) = headings()
    recs = [{"data_id": "gyro1", "message_type": "$HEHDT", "timestamp": t.timestamp(),
             "fields": {"HeadingTrue": float(v), "GyroStatus": "A"}} for t, v in zip(ts, h)]
    lines = [json.dumps(r) for r in recs]
    lines.insert(50, '{"timestamp": 1, "fields": ')  # line 51: not JSON
    lines.insert(100, "")  # line 101: blank
    p = tmp_path / "gyro.jsonl"
    p.write_text("\n".join(lines) + "\n")
    log = read_heading(p)
    assert log.format == "json" and log.source == "fields.HeadingTrue" and log.n == N and accounted(log)
    assert log.rejected == {"malformed": 1} and log.first_bad == {"malformed": [51]} and log.skipped == {"blank": 1}
    np.testing.assert_array_equal(log.t, [t.timestamp() for t in ts])
    np.testing.assert_array_equal(log.heading, h)
    q = tmp_path / "gyro.json"
    q.write_text(json.dumps(recs, indent=1))
    arr = read_heading(q)
    assert arr.format == "json" and arr.n == N and arr.rejected == {}
    np.testing.assert_array_equal(arr.heading, h)
    clean = tmp_path / "clean.jsonl"  # (polars' fast path: no bad line)
    clean.write_text("\n".join(json.dumps(r) for r in recs) + "\n")
    fast = read_heading(clean)
    np.testing.assert_array_equal(fast.t, log.t)
    np.testing.assert_array_equal(fast.heading, h)
    assert fast.lines == N and accounted(fast)


def test_single_blank_tables_take_the_fixed_layout_path_and_fall_back(tmp_path):
    """A large table with one blank between fields reads at fixed columns (as its comma twin);
    one row with two blanks sends it to the general whitespace path: the same samples."""
    n = 6000
    t = 1717200000.0 + 0.01 * np.arange(n)
    h = np.round(np.random.default_rng(2).uniform(100, 999.99, n) % 360, 2)
    rows = [f"{a:.2f} {b:06.2f}" for a, b in zip(t, h)]
    comma = tmp_path / "c.csv"
    comma.write_text("time,heading\n" + "\n".join(r.replace(" ", ",") for r in rows) + "\n")
    want = read_heading(comma)
    np.testing.assert_array_equal(want.t, [float(f"{a:.2f}") for a in t])  # (Python's float of the text)
    np.testing.assert_array_equal(want.heading, [float(f"{b:06.2f}") for b in h])
    for k, text in enumerate([rows, rows[:3000] + [rows[3000].replace(" ", "  ")] + rows[3001:]]):
        p = tmp_path / f"s{k}.txt"
        p.write_text("time heading\n" + "\n".join(text) + "\n")
        got = read_heading(p)
        np.testing.assert_array_equal(got.t, want.t)
        np.testing.assert_array_equal(got.heading, want.heading)
        assert got.lines == n and accounted(got)
        ch = HeadingChunks(p, chunk_bytes=1 << 16)
        np.testing.assert_array_equal(np.concatenate([a for a, _ in ch]), want.t)
