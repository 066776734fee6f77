"""Tests of the NMEA reader on logger layouts (labels, block records, stamp forms, raw serial),
the heading sentences (HDG/HDM, the sentence and talker choices), the navigation sentences,
the shared Sikuliaq files, and a fuzz of the accounting invariant."""

from __future__ import annotations

import datetime as dt
import math
import os
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from conftest import assert_same_log, nmea_sentence, xor_checksum
import headcheck.readers.nmea_fixed as nmea_fixed
from headcheck.errors import InputError
from headcheck.readers import HeadingLog, read_heading
from headcheck.readers.navigation import NavigationSeries, parse_navigation, sentence_fields
from headcheck.readers.nmea import CONTINUATION, read_nmea, skipped_by_reason

SHARED = Path(__file__).resolve().parents[2] / "shared"
REAL = SHARED / "data" / "openrvdas-SKQ201822S"
GYRO1 = REAL / "SKQ201822S_gyro_1-2018-12-06"
SEAPATH = REAL / "SKQ201822S_ins_seapath_position-2018-12-06"
needs_real = pytest.mark.skipif(not REAL.is_dir(), reason=f"shared real data not found at {REAL}")
UTC = dt.timezone.utc
T0 = dt.datetime(2024, 5, 28, 20, 0, 0, tzinfo=UTC)


sen = nmea_sentence


def accounted(log: HeadingLog) -> bool:
    return log.n + sum(log.rejected.values()) + sum(log.skipped.values()) == log.lines


def write(tmp_path, name, lines) -> Path:
    p = tmp_path / name
    p.write_text("\n".join(lines) + "\n")
    return p


def iso(d: dt.datetime, digits=3, z=True) -> str:
    s = d.strftime("%Y-%m-%dT%H:%M:%S.%f")[: 20 + digits]
    return s + ("Z" if z else "")


def read_general(path, monkeypatch, **kw):
    """The same file through the general scan only (fixed-layout pass switched off)."""
    with monkeypatch.context() as m:
        m.setattr(nmea_fixed, "_FAST_MIN", 10 ** 12)
        return read_nmea(path, **kw)


def gga(tod_s: float, lat=48.2005, lon=-123.1235, q=2) -> str:
    hh, rem = divmod(tod_s, 3600)
    mm, ss = divmod(rem, 60)
    la, lo = abs(lat), abs(lon)
    lat_s = f"{int(la):02d}{(la - int(la)) * 60:09.6f}"
    lon_s = f"{int(lo):03d}{(lo - int(lo)) * 60:09.6f}"
    return sen(f"INGGA,{int(hh):02d}{int(mm):02d}{ss:05.2f},{lat_s},{'N' if lat >= 0 else 'S'},{lon_s},"
               f"{'E' if lon >= 0 else 'W'},{q},08,1.1,-1.44,M,-18.40,M,1.2,0001")


# --------------------------------------------------------------------------- labels and stamp forms


@pytest.mark.parametrize("pre, mid", [("", " GYRO "), ("GYRO ", " "), ("NAV ", " SEAPATH "), ("", ",")])
def test_label_words_around_the_stamp(tmp_path, monkeypatch, pre, mid):
    n = 300
    times = [T0 + dt.timedelta(milliseconds=500 * i + 63) for i in range(n)]
    heads = [(350 + 0.07 * i) % 360 for i in range(n)]
    rows = [f"{pre}{iso(d, 6)}{mid}{sen(f'HEHDT,{h:06.2f},T')}" for d, h in zip(times, heads)]
    rows[10] = f"{pre}{iso(times[10], 6)}{mid}{sen('TIROT,-0003.0,A')}"  # another sentence
    rows[20] = ""  # blank
    p = write(tmp_path, "lab.nmea", rows)
    log = read_nmea(p)
    keep = [i for i in range(n) if i not in (10, 20)]
    np.testing.assert_allclose(log.t, [times[i].timestamp() for i in keep], rtol=0, atol=1e-6)
    np.testing.assert_allclose(log.heading, [round(heads[i], 2) for i in keep], atol=1e-9)
    assert log.skipped == {"TIROT": 1, "blank": 1} and log.rejected == {} and accounted(log)
    assert log.stamp_form == "iso8601" and log.address == "HEHDT"
    assert_same_log(log, read_general(p, monkeypatch))


@pytest.mark.parametrize("fmt, kw, form", [
    ("%Y/%m/%d %H:%M:%S.{ms}", {}, "ymd-slash"),
    ("%Y-%m-%d %H:%M:%S", {}, "iso8601"),
    ("%Y+%j:%H:%M:%S.{ms}", {}, "doy"),
    ("%Y:%j:%H:%M:%S.{ms}", {}, "doy"),
    ("%j:%H:%M:%S.{ms}", {"year": 2024}, "doy"),
    ("%d/%m/%Y %H:%M:%S.{ms}", {"time_format": "%d/%m/%Y %H:%M:%S.%f"}, "format:%d/%m/%Y %H:%M:%S.%f"),
    ("epoch", {}, "epoch"),
])
def test_stamp_forms_in_a_log(tmp_path, monkeypatch, fmt, kw, form):
    n = 200
    times = [T0 + dt.timedelta(seconds=i, milliseconds=0 if "%S\"" in fmt or fmt.endswith("%S") else 250)
             for i in range(n)]
    if fmt == "epoch":
        stamps = [f"{d.timestamp():.3f}" for d in times]
    else:
        stamps = [d.strftime(fmt.replace("{ms}", f"{d.microsecond // 1000:03d}")) for d in times]
    rows = [f"LOG {s} GYRO {sen(f'HEHDT,{i * 0.5 % 360:05.1f},T')}" for i, s in enumerate(stamps)]
    p = write(tmp_path, "f.nmea", rows)
    log = read_nmea(p, **kw)
    np.testing.assert_allclose(log.t, [d.timestamp() for d in times], rtol=0, atol=1e-6)
    assert log.stamp_form == form and log.n == n and accounted(log)
    assert_same_log(log, read_general(p, monkeypatch, **kw))


def test_ambiguous_and_yearless_stamps_are_refused(tmp_path):
    rows = [f"05/06/2024 10:00:{i:02d} {sen('HEHDT,10.0,T')}" for i in range(20)]
    p = write(tmp_path, "amb.nmea", rows)
    with pytest.raises(InputError, match=r"amb\.nmea:1: ambiguous date .*give time_format"):
        read_nmea(p)
    log = read_nmea(p, time_format="%m/%d/%Y %H:%M:%S")
    assert log.t[0] == dt.datetime(2024, 5, 6, 10, tzinfo=UTC).timestamp()
    q = write(tmp_path, "doy.nmea", [f"340:00:00:{i:02d}.5 {sen('HEHDT,10.0,T')}" for i in range(20)])
    with pytest.raises(InputError, match="give the year option"):
        read_nmea(q)
    assert read_nmea(q, year=2018).t[0] == dt.datetime(2018, 12, 6, 0, 0, 0, 500000, tzinfo=UTC).timestamp()


def test_a_corrupt_stamp_is_bad_time_in_a_labelled_log(tmp_path):
    rows = [f"{iso(T0 + dt.timedelta(seconds=i))} GYRO {sen('HEHDT,10.0,T')}" for i in range(100)]
    rows[5] = rows[5].replace("T20:", "T2:")  # a digit lost
    log = read_nmea(write(tmp_path, "c.nmea", rows))
    assert log.rejected == {"bad_time": 1} and log.first_bad["bad_time"] == [6] and accounted(log)


# --------------------------------------------------------------------------- block records


def record_log(n_rec, with_blank=False):
    rows, want_t, want_h = [], [], []
    for i in range(n_rec):
        d = T0 + dt.timedelta(seconds=i, milliseconds=573)
        h = (100 + 0.37 * i) % 360
        rows.append(f"NAV {d.strftime('%Y/%m/%d %H:%M:%S.%f')[:-3]} SEAPATH {gga(72000 + i + 0.57)}")
        rows.append(sen(f"INVTG,{94 + 0.01 * i:.2f},T,78.47,M,{8 + 0.01 * i:.2f},N,16.1,K,D"))
        rows.append(sen(f"INHDT,{h:.2f},T"))
        rows.append(sen(f"PSXN,23,0.16,0.41,{h:.2f},-0.00"))
        if with_blank and i % 10 == 0:
            rows.append("")
        want_t.append(d.timestamp())
        want_h.append(round(h, 2))
    return rows, np.array(want_t), np.array(want_h)


def test_block_records_take_the_record_stamp(tmp_path, monkeypatch):
    rows, want_t, want_h = record_log(150, with_blank=True)
    p = write(tmp_path, "rec.nmea", rows)
    log = read_nmea(p, navigation=True)
    assert log.address == "INHDT" and log.stamp_form == "ymd-slash" and log.time_basis == "ymd-slash+record"
    np.testing.assert_allclose(log.t, want_t, rtol=0, atol=1e-6)
    np.testing.assert_allclose(log.heading, want_h, atol=1e-9)
    # the record headers are another sentence; the other continuation lines are counted as such
    assert log.skipped == {"INGGA": 150, CONTINUATION: 300, "blank": 15} and log.rejected == {}
    assert skipped_by_reason(log) == {"other_sentence": 150, CONTINUATION: 300, "blank": 15}
    assert accounted(log)
    nav = log.navigation
    assert isinstance(nav, NavigationSeries) and nav.n == 150
    np.testing.assert_allclose(nav.t, want_t, rtol=0, atol=1e-6)
    np.testing.assert_allclose(nav.speed_kn, 8 + 0.01 * np.arange(150), atol=1e-9)
    np.testing.assert_allclose(nav.lat_deg, 48.2005, atol=1e-6)  # printed to 1e-6 minutes
    np.testing.assert_allclose(nav.lon_deg, -123.1235, atol=1e-6)
    assert nav.roll_deg is None and nav.sources["speed_kn"] == "INVTG"
    assert nav.lines == {"INGGA": 150, "INVTG": 150}
    assert_same_log(log, read_general(p, monkeypatch, navigation=True))
    # the PSXN,23 continuation lines read the same way
    ps = read_nmea(p, sentence="PSXN23")
    np.testing.assert_allclose(ps.t, want_t, rtol=0, atol=1e-6)
    assert ps.skipped == {"INGGA": 150, CONTINUATION: 300, "blank": 15} and accounted(ps)


def test_block_records_across_chunks_and_pieces(tmp_path):
    rows, want_t, _ = record_log(300)
    p = write(tmp_path, "rec.nmea", rows)
    whole = read_nmea(p)
    for cb in (257, 1000, 4096):
        part = read_nmea(p, chunk_bytes=cb)
        np.testing.assert_array_equal(part.t, whole.t)
        assert (part.skipped, part.rejected, part.lines) == (whole.skipped, whole.rejected, whole.lines)
    np.testing.assert_allclose(whole.t, want_t, rtol=0, atol=1e-6)


def test_records_option_and_a_lost_stamp(tmp_path):
    rows = [f"{1000 + i}.0,{sen(f'HEHDT,{10 + i * 0.1:.2f},T')}" for i in range(100)]
    rows[40] = sen("HEHDT,50.00,T")  # one stamp lost: not a record layout
    p = write(tmp_path, "lost.nmea", rows)
    log = read_nmea(p)
    assert log.rejected == {"missing_time": 1} and log.first_bad["missing_time"] == [41] and accounted(log)
    forced = read_nmea(p, records=True)  # the line takes the stamp of the line before it
    assert forced.rejected == {"duplicate_time": 1} and forced.n == 99 and accounted(forced)
    with pytest.raises(InputError, match="records must be"):
        read_nmea(p, records="yes")


# --------------------------------------------------------------------------- raw serial


def test_raw_serial_times_from_zda_and_gga_across_midnight(tmp_path):
    day = dt.datetime(2023, 12, 31, tzinfo=UTC)
    rows = [sen("GPZDA,235950.00,31,12,2023,,")]
    want = []
    for i in range(200):
        tod = 86390 + i  # crosses midnight after 10 s
        rows.append(gga(tod % 86400))
        rows.append(sen(f"HEHDT,{(i * 0.5) % 360:.2f},T"))
        want.append((day + dt.timedelta(seconds=tod)).timestamp())
    p = write(tmp_path, "raw.nmea", rows)
    log = read_nmea(p, navigation=True)
    np.testing.assert_allclose(log.t, want, rtol=0, atol=1e-6)
    assert log.time_basis == "sentence" and log.stamp_form is None and accounted(log)
    assert log.skipped == {"GPZDA": 1, "INGGA": 200}
    np.testing.assert_allclose(log.navigation.t, want, rtol=0, atol=1e-6)
    # two HDT per GGA: the rate says how they are spaced
    rows2 = [sen("GPZDA,005959.00,31,12,2023,,")]
    rows2 += [r for i in range(100) for r in (gga(3600 + i), sen("HEHDT,1.00,T"), sen("HEHDT,2.00,T"))]
    q = write(tmp_path, "raw2.nmea", rows2)
    with pytest.raises(InputError, match="up to 2 times per timed sentence.*give rate"):
        read_nmea(q)
    log2 = read_nmea(q, rate=2.0)
    base = dt.datetime(2023, 12, 31, 1, tzinfo=UTC).timestamp()  # GGA times of day dated by the ZDA
    np.testing.assert_allclose(log2.t, base + np.arange(200) * 0.5, rtol=0, atol=1e-6)
    assert log2.time_basis == "sentence+rate"


def test_raw_pashr_uses_its_own_time(tmp_path):
    rows = [sen("GPZDA,115959.50,01,06,2024,,")]
    rows += [sen(f"PASHR,{120000 + i:06d}.50,{10 + 0.5 * i:.2f},T,0.10,-0.20,0.00,0.02,0.02,0.05,1,0")
             for i in range(50)]
    p = write(tmp_path, "pashr.nmea", rows)
    log = read_nmea(p, navigation=True)
    t0 = dt.datetime(2024, 6, 1, 12, 0, 0, 500000, tzinfo=UTC).timestamp()
    np.testing.assert_allclose(log.t, t0 + np.arange(50), rtol=0, atol=1e-6)
    nav = log.navigation
    np.testing.assert_allclose(nav.roll_deg, 0.10)
    np.testing.assert_allclose(nav.pitch_deg, -0.20)
    np.testing.assert_allclose(nav.heading_accuracy_deg, 0.05)
    np.testing.assert_array_equal(nav.quality, 1.0)
    # without a date: refused, unless start_time dates it (or start_time and rate replace it)
    q = write(tmp_path, "nodate.nmea", rows[1:])
    with pytest.raises(InputError, match="start_time and rate"):
        read_nmea(q)
    dated = read_nmea(q, start_time="2024-06-01T00:00:00Z")
    np.testing.assert_allclose(dated.t, t0 + np.arange(50), rtol=0, atol=1e-6)
    ratebased = read_nmea(q, start_time=100.0, rate=4.0)
    np.testing.assert_allclose(ratebased.t, 100 + np.arange(50) / 4.0)
    assert ratebased.time_basis == "rate"


# --------------------------------------------------------------------------- heading sentences


def test_hdg_true_is_sensor_plus_deviation_plus_variation(tmp_path):
    rng = np.random.default_rng(5)
    rows, want = [], []
    for i in range(120):
        m = rng.uniform(0, 360)
        dev, var = rng.uniform(-5, 5), rng.uniform(-20, 20)
        rows.append(f"{1000 + i}.0 " + sen(f"HCHDG,{m:.1f},{abs(dev):.1f},{'E' if dev >= 0 else 'W'},"
                                           f"{abs(var):.1f},{'E' if var >= 0 else 'W'}"))
        want.append((round(m, 1) + math.copysign(round(abs(dev), 1), dev) + math.copysign(round(abs(var), 1), var)) % 360)
    p = write(tmp_path, "hdg.nmea", rows)
    log = read_nmea(p)
    assert log.source == "HDG"
    np.testing.assert_allclose(np.exp(1j * np.radians(log.heading)), np.exp(1j * np.radians(want)), atol=1e-9)
    rows[7] = "1007.0 " + sen("HCHDG,100.0,,,,")  # no variation on this line
    q = write(tmp_path, "hdg2.nmea", rows)
    with pytest.raises(InputError, match=r"hdg2\.nmea:8: HCHDG is a magnetic heading .*magnetic_variation_deg"):
        read_nmea(q)
    log2 = read_nmea(q, magnetic_variation_deg=-4.0)
    assert log2.heading[7] == pytest.approx(96.0)
    rows[8] = "1008.0 " + sen("HCHDG,100.0,1.0,X,2.0,E")  # bad hemisphere letter
    assert read_nmea(write(tmp_path, "hdg3.nmea", rows), magnetic_variation_deg=0.0).rejected == {"malformed": 1}


def test_hdm_needs_the_variation(tmp_path):
    m = (358 + np.arange(10) * 0.5) % 360
    p = write(tmp_path, "hdm.nmea", [f"{i}.0 " + sen(f"HCHDM,{m[i]:.1f},M") for i in range(10)])
    with pytest.raises(InputError, match="magnetic_variation_deg"):
        read_nmea(p)
    log = read_nmea(p, magnetic_variation_deg=3.5)
    np.testing.assert_allclose(log.heading, (m + 3.5) % 360)  # true = magnetic + variation
    with pytest.raises(InputError, match="magnetic_variation_deg must be"):
        read_nmea(p, magnetic_variation_deg=float("nan"))


def posmv_log(tmp_path):
    """A POS MV-like log: $PASHR and $INHDT from the INS, $GPHDT from a GNSS compass."""
    rows = []
    for i in range(100):
        s = iso(T0 + dt.timedelta(seconds=i))
        rows.append(f"{s} " + sen(f"PASHR,{200000 + i:06d}.00,{100 + i * 0.1:.2f},T,0.50,-0.30,0.00,0.02,0.02,0.04,2,1"))
        rows.append(f"{iso(T0 + dt.timedelta(seconds=i, milliseconds=10))} " + sen(f"INHDT,{100.05 + i * 0.1:.2f},T"))
        if i % 2 == 0:
            rows.append(f"{iso(T0 + dt.timedelta(seconds=i, milliseconds=20))} " + sen(f"GPHDT,{100.1 + i * 0.1:.2f},T"))
    return write(tmp_path, "posmv.nmea", rows)


def test_sentence_and_talker_choices(tmp_path):
    p = posmv_log(tmp_path)
    default = read_nmea(p)  # documented default: HDT before PASHR, its most frequent address
    assert default.address == "INHDT" and default.source == "HDT" and default.talker_id() == "IN"
    assert default.skipped == {"PASHR": 100, "GPHDT": 50}
    assert skipped_by_reason(default) == {"other_sentence": 100, "other_talker": 50}
    assert read_nmea(p, sentence="PASHR").address == "PASHR"
    assert read_nmea(p, sentence="GPHDT").n == 50
    assert read_nmea(p, sentence="HDT", talker="gp").address == "GPHDT"
    assert read_nmea(p, talker="IN").address == "INHDT"
    assert read_nmea(p, sentence="$INHDT").n == 100
    with pytest.raises(InputError, match=r"no PSXN23 sentences found \(found: GPHDT, INHDT, PASHR\)"):
        read_nmea(p, sentence="PSXN23")
    with pytest.raises(InputError, match="not a heading sentence"):
        read_nmea(p, sentence="GGA")
    with pytest.raises(InputError, match="sentence must be"):
        read_nmea(p, sentence=5)
    with pytest.raises(InputError, match="talker must be two letters"):
        read_nmea(p, talker="INS")
    with pytest.raises(InputError, match="from talker HE"):
        read_nmea(p, talker="HE")
    for log in (default, read_nmea(p, sentence="PASHR")):
        assert accounted(log)


# --------------------------------------------------------------------------- navigation sentences


def _parse_one(line: str):
    b = line.encode()
    buf = np.frombuffer(b, dtype=np.uint8)
    kind = line[3:6] if not line.startswith("$PASHR") else "PASHR"
    return parse_navigation(kind, buf, np.array([0]), np.array([b.rfind(b"*")]))


def test_navigation_fields_by_hand():
    g = _parse_one(sen("GPGGA,000000.69,4812.030845,N,12307.411216,W,2,08,1.1,-1.44,M,-18.40,M,1.2,0001"))
    assert g["lat_deg"][0] == pytest.approx(48 + 12.030845 / 60, abs=1e-12)
    assert g["lon_deg"][0] == pytest.approx(-(123 + 7.411216 / 60), abs=1e-12)
    assert g["tod"][0] == pytest.approx(0.69) and g["reason"][0] == 0
    assert _parse_one(sen("GPGGA,000000.69,4812.03,N,12307.41,W,0,00,,,M,,M,,"))["reason"][0] == 3  # no fix
    r = _parse_one(sen("GPRMC,235959.00,A,3342.6618,S,01825.5000,E,8.7,94.3,061218,,,D"))
    assert r["lat_deg"][0] == pytest.approx(-(33 + 42.6618 / 60)) and r["lon_deg"][0] == pytest.approx(18 + 25.5 / 60)
    assert (r["speed_kn"][0], r["course_deg"][0]) == (8.7, 94.3)
    assert r["day"][0] == (dt.date(2018, 12, 6) - dt.date(1970, 1, 1)).days
    assert _parse_one(sen("GPRMC,235959.00,V,3342.6618,S,01825.5,E,8.7,94.3,061218,,,N"))["reason"][0] == 4
    v = _parse_one(sen("GPVTG,94.34,T,78.47,M,8.7,N,16.1,K,D"))
    assert (v["course_deg"][0], v["speed_kn"][0]) == (94.34, 8.7)
    rot = _parse_one(sen("TIROT,-0003.0,A"))
    assert rot["rot_deg_s"][0] == pytest.approx(-3.0 / 60)  # deg/min -> deg/s
    assert _parse_one(sen("TIROT,-0003.0,V"))["reason"][0] == 2
    z = _parse_one(sen("GPZDA,000000.69,06,12,2018,,"))
    assert z["day"][0] * 86400 + z["tod"][0] == pytest.approx(dt.datetime(2018, 12, 6, 0, 0, 0, 690000, tzinfo=UTC).timestamp())
    fs, fe, has = sentence_fields(np.frombuffer(b"$A,b,,cd*00", dtype=np.uint8), np.array([0]), np.array([8]), 4)
    assert has[0].tolist() == [True, True, True, True, False] and (fe - fs)[0, :4].tolist() == [1, 1, 0, 2]


def test_rot_validity_counted(tmp_path):
    rows = []
    for i in range(60):
        s = f"{1000 + i}.0"
        rows.append(f"{s} " + sen(f"HEHDT,{10 + i * 0.1:.2f},T"))
        rows.append(f"{s}5 " + sen(f"TIROT,{6.0 * (i % 5 - 2):.1f},{'V' if i % 10 == 3 else 'A'}"))
    log = read_nmea(write(tmp_path, "rot.nmea", rows), navigation=True)
    nav = log.navigation
    assert nav.rejected == {"rot_invalid": 6} and nav.lines == {"TIROT": 54}
    ok = [i for i in range(60) if i % 10 != 3]
    np.testing.assert_allclose(nav.rot_deg_s, [6.0 * (i % 5 - 2) / 60 for i in ok])
    assert nav.to_dict()["quantities"]["rot_deg_s"]["unit"] == "deg/s"
    assert log.skipped == {"TIROT": 60} and accounted(log)
    assert read_nmea(write(tmp_path, "rot.nmea", rows)).navigation is None


def test_navigation_option_is_checked(tmp_path):
    p = write(tmp_path, "x.nmea", ["1.0 " + sen("HEHDT,1.0,T")])
    with pytest.raises(InputError, match="navigation must be"):
        read_nmea(p, navigation="yes")


# --------------------------------------------------------------------------- shared real files


@needs_real
def test_sikuliaq_gyro_reads_as_is_with_rate_of_turn():
    log = read_nmea(GYRO1, navigation=True)
    n_rot = sum("$TIROT" in ln for ln in open(GYRO1))
    assert log.address == "HEHDT" and log.n == 2000 and accounted(log) and log.stamp_form == "iso8601"
    nav = log.navigation
    assert nav.lines == {"TIROT": n_rot} and nav.rejected == {}
    first = next(ln for ln in open(GYRO1) if "$TIROT" in ln)  # "... $TIROT,-0003.0,A*25"
    assert nav.rot_deg_s[0] == pytest.approx(float(first.split(",")[1]) / 60)


@needs_real
def test_sikuliaq_seapath_heading_and_navigation():
    log = read_nmea(SEAPATH, navigation=True)
    assert log.address == "GPHDT" and log.n == 500 and accounted(log)
    ps = read_heading(SEAPATH, sentence="PSXN23")
    assert ps.n == 500 and accounted(ps)
    nav = log.navigation
    first = next(ln for ln in open(SEAPATH) if "$GPGGA" in ln).split(",")
    assert nav.lat_deg[np.isfinite(nav.lat_deg)][0] == pytest.approx(int(first[2][:2]) + float(first[2][2:]) / 60)
    assert nav.lon_deg[np.isfinite(nav.lon_deg)][0] == pytest.approx(-(int(first[4][:3]) + float(first[4][3:]) / 60))
    sp = nav.speed_kn[np.isfinite(nav.speed_kn)]
    assert abs(np.median(sp) - 8.7) < 0.5  # README: the ship steams at about 8.7 kn
    assert nav.lines == {"GPGGA": 500, "GPRMC": 500, "GPVTG": 500, "GPZDA": 500}
    assert np.all(np.diff(nav.t) > 0) and nav.t[0] >= log.t[0] - 1 and nav.t[-1] <= log.t[-1] + 1
    d = nav.to_dict()
    assert set(d["quantities"]) == {"lat_deg", "lon_deg", "speed_kn", "course_deg"}


# --------------------------------------------------------------------------- fuzz


_GOOD_ROWS, _, _ = record_log(6)
_GOOD_ROWS += [f"{iso(T0 + dt.timedelta(seconds=30 + i))} GYRO " + sen(f"HEHDT,{i:.2f},T") for i in range(6)]
_GOOD_ROWS += [sen("GPZDA,200000.00,28,05,2024,,"), sen("PASHR,200001.00,10.00,T,0.1,0.2,0.0,0.02,0.02,0.05,1,0"),
               "", sen("HCHDG,100.0,1.0,E,2.0,W"), "05/06/2024 10:00:00 " + sen("HEHDT,1.0,T")]
_GOOD = ("\n".join(_GOOD_ROWS) + "\n").encode()
FUZZ_N = int(os.environ.get("HEADCHECK_FUZZ_N", "60"))  # small in the suite; more by hand


@st.composite
def mutated(draw):
    data = bytearray(_GOOD)
    for _ in range(draw(st.integers(1, 10))):
        op = draw(st.sampled_from(["flip", "insert", "delete", "dup", "swap"]))
        i = draw(st.integers(0, max(len(data) - 1, 0)))
        if op == "flip" and data:
            data[i] = draw(st.sampled_from(list(b"$*,. \n:/-TZ0123456789AV")))
        elif op == "insert":
            data[i:i] = draw(st.binary(min_size=1, max_size=6))
        elif op == "delete" and data:
            del data[i: i + draw(st.integers(1, 30))]
        elif op == "dup":
            data[i:i] = data[max(0, i - 60): i]
        elif op == "swap":
            lines = bytes(data).split(b"\n")
            j, k = draw(st.integers(0, len(lines) - 1)), draw(st.integers(0, len(lines) - 1))
            lines[j], lines[k] = lines[k], lines[j]
            data = bytearray(b"\n".join(lines))
    return bytes(data)


@given(mutated(), st.sampled_from([{}, {"navigation": True}, {"sentence": "PSXN23"}, {"records": True},
                                   {"rate": 2.0}, {"magnetic_variation_deg": 1.0, "sentence": "HDG"}]))
@settings(max_examples=FUZZ_N, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
def test_fuzz_accounting_and_only_input_errors(tmp_path, data, kw):
    p = tmp_path / "fz.nmea"
    p.write_bytes(data)
    try:
        log = read_nmea(p, **kw)
    except InputError as exc:
        assert str(p) in str(exc) and "\n" not in str(exc)
        return
    assert accounted(log)
    assert np.all(np.isfinite(log.t)) and np.all(np.diff(log.t) > 0)
    assert np.all((log.heading >= 0) & (log.heading < 360))
    if log.navigation is not None:
        assert log.navigation.t.size == 0 or np.all(np.diff(log.navigation.t) > 0)


@given(st.binary(max_size=300), st.sampled_from([{}, {"start_time": 0.0, "rate": 1.0, "allow_missing_checksum": True},
                                                  {"records": True, "navigation": True}, {"time_format": "%Y/%m/%d %H:%M:%S"}]))
@settings(max_examples=FUZZ_N, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
def test_fuzz_random_bytes(tmp_path, data, kw):
    p = tmp_path / "rb.nmea"
    p.write_bytes(b"2024/05/28 20:00:00 " + data)
    try:
        log = read_nmea(p, **kw)
    except InputError as exc:
        assert str(p) in str(exc)
        return
    assert accounted(log)


@given(st.lists(st.sampled_from(["ok", "ok", "ok", "ok", "cs", "big", "nostamp", "badstamp", "other", "label"]),
                min_size=70, max_size=150),
       st.sampled_from(["iso", "slash", "doy", "epoch"]), st.sampled_from(["", "GYRO "]),
       st.sampled_from([" ", " SEAPATH "]), st.booleans())
@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
def test_fixed_layout_equals_general_scan_on_logger_layouts(tmp_path_factory, monkeypatch, kinds, form, pre, mid, crlf):
    """Labelled lines of every stamp form take the fixed-column path; its result equals the
    general scan's (corrupt lines of every kind mixed in)."""
    d = tmp_path_factory.mktemp("lay")
    rows = []
    for i, k in enumerate(kinds):
        t = T0 + dt.timedelta(seconds=i, milliseconds=125)
        stamp = {"iso": iso(t), "slash": t.strftime("%Y/%m/%d %H:%M:%S.%f")[:-3],
                 "doy": t.strftime("%Y+%j:%H:%M:%S.%f")[:-3], "epoch": f"{t.timestamp():.3f}"}[form]
        body = f"HEHDT,{(i * 2.5) % 360:07.3f},T" if k != "big" else "HEHDT,361.000,T"
        s = sen(body)
        if k == "cs":
            s = s[:-2] + ("00" if s[-2:] != "00" else "01")
        if k == "other":
            s = sen(f"TIROT,{i % 7:07.1f},A")
        if k == "badstamp":
            stamp = stamp[:-3] + "x" + stamp[-2:]
        line = f"{pre}{stamp}{mid}{s}" if k != "nostamp" else s
        if k == "label":
            line = f"{pre}{stamp} OTHER {s}"
        rows.append(line)
    p = d / "lay.nmea"
    p.write_bytes(("\r\n" if crlf else "\n").join(rows).encode() + b"\n")
    try:
        fast = read_nmea(p)
    except InputError:
        with pytest.raises(InputError):
            read_general(p, monkeypatch)
        return
    assert_same_log(fast, read_general(p, monkeypatch))
    assert accounted(fast)


@pytest.mark.parametrize("piece", [4096, 1 << 22])
def test_logger_stamps_leading_digits_checked_at_once_keep_every_value(tmp_path, monkeypatch, piece):
    """A group's decimal stamps that share leading digits on every line have them checked at
    once, not decoded (readers._bytes._lead_digits_value). Stamps that cross a digit boundary
    (...09999.99 -> ...10000.00), rows out of time order with other leading digits, and a group
    whose first and last rows differ in the first digit all give the general scan's log, value
    for value."""
    import headcheck.readers._bytes as B
    import headcheck.readers.nmea as N

    monkeypatch.setattr(N, "_PIECE_BYTES", piece)
    rng = np.random.default_rng(21)
    n = 6000
    t = 1717209990.0 + np.arange(n) * 0.01  # crosses ...9999.99 -> ...10000.00 at i = 999
    t[[500, 3000]] = [1617200000.25, 1717200000.5]  # out of order (dropped, counted), other leading digits
    heads = rng.uniform(0, 359.999, n)
    rows = [f"{a:.2f},{sen(f'HEHDT,{h:07.3f},T')}" for a, h in zip(t, heads)]
    rows[-1] = f"{1517200000.0:.2f},{sen('HEHDT,001.000,T')}"  # the last row differs from the first at once
    p = write(tmp_path, "lead.nmea", rows)
    calls = []
    real = B._shared_lead
    monkeypatch.setattr(B, "_shared_lead", lambda M, cols: calls.append(real(M, cols)) or calls[-1])
    log = read_nmea(p)
    if piece == 4096:
        assert any(k >= 6 for k, _ in calls)  # leading digits were checked at once in some group
    else:  # one group, whose first and last rows differ in the first digit
        assert calls and all(k == 0 for k, _ in calls)
    monkeypatch.setattr(B, "_shared_lead", real)
    ref = read_general(p, monkeypatch)
    assert_same_log(log, ref)
    keep = np.ones(n, dtype=bool)
    keep[[500, 3000, n - 1]] = False  # the rows that go back in time
    np.testing.assert_array_equal(log.t, [float(f"{a:.2f}") for a in t[keep]])  # the decimals as written
    assert log.n == n - 3 and accounted(log)


def test_epoch_ms_logger_stamps_are_seconds_for_headings_and_navigation(tmp_path, monkeypatch):
    """``1717200000123,$INHDT,...``: a logger writing epoch milliseconds; headings and the GGA
    navigation read beside them get the same POSIX seconds (Python's int division), and the log
    says epoch_ms; the general scan and the chunked reader agree."""
    n = 300
    ms0 = 1717200000000
    rows, want_t, want_h = [], [], []
    for i in range(n):
        ms = ms0 + 100 * i
        h = (355.0 + 0.05 * i) % 360
        rows.append(f"{ms},{sen(f'INHDT,{h:.2f},T')}")
        if i % 10 == 0:
            rows.append(f"{ms},{gga(ms / 1000 % 86400)}")
        want_t.append(ms / 1000)
        want_h.append(round(h, 2))
    p = write(tmp_path, "ms.nmea", rows)
    log = read_nmea(p, navigation=True)
    assert log.stamp_form == "epoch_ms" and log.time_basis == "epoch_ms" and accounted(log)
    np.testing.assert_array_equal(log.t, want_t)
    np.testing.assert_allclose(log.heading, want_h, atol=1e-9)
    nav = log.navigation
    np.testing.assert_array_equal(nav.t, want_t[::10])
    np.testing.assert_allclose(nav.lat_deg, 48.2005, atol=1e-6)
    assert_same_log(log, read_general(p, monkeypatch, navigation=True))
    from headcheck.readers import HeadingChunks

    ch = HeadingChunks(p, chunk_bytes=2048)
    np.testing.assert_array_equal(np.concatenate([t for t, _ in ch]), want_t)
    assert ch.summary().stamp_form == "epoch_ms"


def test_time_of_day_logger_stamps_across_midnight(tmp_path, monkeypatch):
    """``23:59:58.100 $INHDT,...`` then ``00:00:00.100``: dated on start_time's day with the
    day after midnight added, for the headings and the GGA navigation; the general scan and the
    chunked reader agree (expected from datetime)."""
    from headcheck.readers import HeadingChunks

    t0 = dt.datetime(2024, 6, 1, 23, 59, 0, tzinfo=dt.timezone.utc)
    rows, want_t = [], []
    for i in range(1200):
        d = t0 + dt.timedelta(milliseconds=100 * i)
        stamp = f"{d:%H:%M:%S}.{d.microsecond // 1000:03d}"
        rows.append(f"{stamp} {sen(f'INHDT,{(10 + 0.01 * i) % 360:.2f},T')}")
        if i % 10 == 0:
            rows.append(f"{stamp} {gga(d.hour * 3600 + d.minute * 60 + d.second + d.microsecond / 1e6)}")
        want_t.append(d.timestamp())
    p = write(tmp_path, "tod.nmea", rows)
    log = read_nmea(p, navigation=True, start_time="2024-06-01T23:00:00Z")
    assert log.stamp_form == "time-of-day" and log.n == 1200 and log.rejected == {} and accounted(log)
    np.testing.assert_allclose(log.t, want_t, rtol=0, atol=1e-6)
    np.testing.assert_allclose(log.navigation.t, want_t[::10], rtol=0, atol=1e-6)
    assert_same_log(log, read_general(p, monkeypatch, navigation=True, start_time="2024-06-01T23:00:00Z"))
    ch = HeadingChunks(p, chunk_bytes=4096, start_time="2024-06-01T23:00:00Z")
    np.testing.assert_array_equal(np.concatenate([t for t, _ in ch]), log.t)


@pytest.mark.parametrize("form", ["epoch", "iso", "tod"])
def test_serial_terminal_stamps_in_brackets(tmp_path, form):
    """``[2024-06-01 12:00:00.123] $HEHDT,...`` (a serial terminal's capture): the brackets
    separate the stamp as blanks do; the samples are those of the same log without them."""
    n = 300
    t0 = dt.datetime(2024, 6, 1, 12, 0, 0, tzinfo=dt.timezone.utc)
    plain, bracketed = [], []
    for i in range(n):
        d = t0 + dt.timedelta(milliseconds=100 * i)
        stamp = {"epoch": f"{d.timestamp():.3f}", "iso": f"{d:%Y-%m-%d %H:%M:%S}.{d.microsecond // 1000:03d}",
                 "tod": f"{d:%H:%M:%S}.{d.microsecond // 1000:03d}"}[form]
        s = sen(f"HEHDT,{(100 + 0.1 * i) % 360:.2f},T")
        plain.append(f"{stamp} {s}")
        bracketed.append(f"[{stamp}]{' ' if i % 2 else ''}{s}")
    a = read_nmea(write(tmp_path, "plain.nmea", plain))
    b = read_nmea(write(tmp_path, "br.nmea", bracketed))
    day = 0.0 if form == "tod" else dt.datetime(2024, 6, 1, tzinfo=dt.timezone.utc).timestamp()
    np.testing.assert_allclose(b.t, day + 43200.0 + 0.1 * np.arange(n), rtol=0, atol=1e-6)  # (12:00:00.000 on)
    assert b.n == n and b.stamp_form == a.stamp_form and accounted(b)
    np.testing.assert_array_equal(b.t, a.t)
    np.testing.assert_array_equal(b.heading, a.heading)
