"""Hostile input to the readers (issue 12): stray quotes, decimal commas, ragged rows, blank
lines, compression, encodings, binary data, files that change or are not regular files, and a
fuzz of every table reader asserting the accounting invariant and that only InputError is
raised. Expected values come from the fixture writers here (Python's float() of the text they
wrote, the line numbers they wrote it on), not from the readers."""

from __future__ import annotations

import bz2
import gzip
import lzma
import os
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from headcheck.errors import InputError
from headcheck.readers import HeadingChunks, read_difference, read_heading, read_many
from headcheck.readers import _source

T0 = 1717200000.0


def accounted(log) -> bool:
    n = log.t.size if hasattr(log, "heading") else log.x.size
    return n + sum(log.rejected.values()) + sum(log.skipped.values()) == log.lines


def csv_rows(n=3000, sep=",", seed=1):
    """(text lines without header, times, headings) of a simple CSV log written here."""
    rng = np.random.default_rng(seed)
    t = T0 + np.arange(n) * 0.1
    h = np.round(rng.uniform(0, 359.99, n), 2)
    return [f"{a:.1f}{sep}{b:.2f}" for a, b in zip(t, h)], t, h


def write(path: Path, lines, header="time,heading", end="\n") -> Path:
    path.write_text((header + end if header is not None else "") + end.join(lines) + end)
    return path


def nmea_lines(n=400):
    def cs(body):
        x = 0
        for c in body.encode():
            x ^= c
        return f"{x:02X}"

    out, hs = [], []
    for i in range(n):
        h = (350.0 + 0.37 * i) % 360
        body = f"HEHDT,{h:.2f},T"
        out.append(f"{T0 + 0.2 * i:.1f},${body}*{cs(body)}")
        hs.append(float(f"{h:.2f}"))
    return out, np.array(hs)


# --------------------------------------------------------------------------- quotes and fields


def test_stray_quotes_lose_no_line_and_do_not_shift_line_numbers(tmp_path):
    rows, t, h = csv_rows(3000)
    rows[100] += ',"'  # line 102 (header is line 1): an extra field holding a quote
    rows[2000] += ',"'  # line 2002
    rows[2499] = rows[2499].split(",")[0] + ",abc"  # line 2501: malformed heading
    p = write(tmp_path / "q.csv", rows)
    log = read_heading(p)
    assert log.rejected == {"field_count": 2, "malformed": 1}
    assert log.first_bad == {"field_count": [102, 2002], "malformed": [2501]}
    assert log.n == 2997 and log.lines == 3000 and accounted(log)
    keep = np.ones(3000, dtype=bool)
    keep[[100, 2000, 2499]] = False
    np.testing.assert_array_equal(log.t, t[keep])


def test_quote_inside_a_field_and_quoted_fields(tmp_path):
    rows, t, h = csv_rows(300)
    rows[9] = rows[9] + '"'  # line 11: '123.45"' is not a number (no enclosing pair)
    rows[20] = '"{}","{}"'.format(*rows[20].split(","))  # line 22: quoted fields are read
    p = write(tmp_path / "q2.csv", rows, header='"time","heading"')
    log = read_heading(p)
    assert log.rejected == {"malformed": 1} and log.first_bad == {"malformed": [11]}
    assert log.n == 299 and accounted(log)
    assert log.heading[20 - 1] == pytest.approx(h[20])  # row 20 (0-based) after the rejected row 9


def test_rows_with_more_or_fewer_fields_are_rejected(tmp_path):
    rows, t, h = csv_rows(200)
    rows[5] += ",7"  # line 7: extra field (today the heading would be read from it)
    rows[50] = rows[50].split(",")[0]  # line 52: one field
    p = write(tmp_path / "ragged.csv", rows)
    log = read_heading(p)
    assert log.rejected == {"field_count": 2} and log.first_bad["field_count"] == [7, 52]
    assert log.n == 198 and accounted(log)


def test_decimal_commas_refused_with_hint_or_read(tmp_path):
    rows, t, h = csv_rows(200)
    comma = [r.split(",")[0] + "," + r.split(",")[1].replace(".", ",") for r in rows]  # 1717200000.0,100,08
    p = write(tmp_path / "dc.csv", comma)
    with pytest.raises(InputError, match="decimal") as e:
        read_heading(p)
    assert "\n" not in str(e.value) and e.value.line == 2
    semi = [f"{a:.1f};{b:.2f}".replace(".", ",") for a, b in zip(t, h)]  # 1717200000,0;100,08
    p2 = write(tmp_path / "dc2.csv", semi, header="time;heading")
    with pytest.raises(InputError, match="decimal=','"):
        read_heading(p2)
    log = read_heading(p2, decimal=",")
    expect_t = [float(r.split(";")[0].replace(",", ".")) for r in semi]
    expect_h = [float(r.split(";")[1].replace(",", ".")) for r in semi]
    np.testing.assert_array_equal(log.t, expect_t)
    np.testing.assert_array_equal(log.heading, expect_h)
    with pytest.raises(InputError, match="ambiguous"):
        read_heading(p, decimal=",")


def test_blank_lines_before_the_header(tmp_path):
    rows, t, h = csv_rows(100)
    p = tmp_path / "blank.csv"
    p.write_text("\n\n  \ntime,heading\n" + "\n".join(rows) + "\n")
    log = read_heading(p)
    assert log.n == 100 and log.header_line == 4 and log.lines == 100 and accounted(log)
    np.testing.assert_array_equal(log.t, t)
    np.testing.assert_array_equal(log.heading, h)


def test_blank_and_comment_lines_among_rows_are_skipped_and_counted(tmp_path):
    rows, t, h = csv_rows(100)
    rows.insert(10, "")
    rows.insert(20, "# operator note")
    p = write(tmp_path / "bc.csv", rows)
    log = read_heading(p)
    assert log.skipped == {"blank": 1, "comment": 1} and log.n == 100 and log.lines == 102 and accounted(log)


# --------------------------------------------------------------------------- compression, encodings


@pytest.mark.parametrize("comp,opener", [("gzip", gzip.open), ("bz2", bz2.open), ("xz", lzma.open)])
def test_compressed_logs_read_transparently(tmp_path, comp, opener):
    rows, t, h = csv_rows(500)
    text = ("time,heading\n" + "\n".join(rows) + "\n").encode()
    p = tmp_path / f"c.csv.{comp}"
    with opener(p, "wb") as f:
        f.write(text)
    log = read_heading(p)
    assert log.compression == comp and log.to_dict()["compression"] == comp
    np.testing.assert_array_equal(log.t, t)
    np.testing.assert_array_equal(log.heading, h)
    lines, hs = nmea_lines()
    pn = tmp_path / f"c.nmea.{comp}"
    with opener(pn, "wb") as f:
        f.write(("\n".join(lines) + "\n").encode())
    ln = read_heading(pn)
    assert ln.format == "nmea" and ln.compression == comp and ln.n == len(lines) and accounted(ln)
    np.testing.assert_array_equal(ln.heading, hs)
    plain = read_heading(write(tmp_path / "plain.csv", rows))
    assert "compression" not in plain.to_dict() and "encoding" not in plain.to_dict()


def test_damaged_gzip_is_refused(tmp_path):
    rows, _, _ = csv_rows(2000)
    raw = gzip.compress(("time,heading\n" + "\n".join(rows) + "\n").encode())
    p = tmp_path / "cut.csv.gz"
    p.write_bytes(raw[: len(raw) // 2])
    with pytest.raises(InputError, match="gzip"):
        read_heading(p)


@pytest.mark.parametrize("enc,bom,label", [("utf-8", b"\xef\xbb\xbf", "utf-8-sig"),
                                           ("utf-16-le", b"\xff\xfe", "utf-16-le"),
                                           ("utf-16-be", b"\xfe\xff", "utf-16-be"),
                                           ("utf-16-le", b"", "utf-16-le")])
def test_bom_and_utf16(tmp_path, enc, bom, label):
    rows, t, h = csv_rows(300)
    p = tmp_path / "e.csv"
    p.write_bytes(bom + ("time,heading\r\n" + "\r\n".join(rows) + "\r\n").encode(enc))
    log = read_heading(p)
    assert log.encoding == label and log.source == "heading" and accounted(log)
    np.testing.assert_array_equal(log.t, t)
    np.testing.assert_array_equal(log.heading, h)
    lines, hs = nmea_lines()
    pn = tmp_path / "e.nmea"
    pn.write_bytes(bom + ("\n".join(lines) + "\n").encode(enc))
    ln = read_heading(pn)
    assert ln.encoding == label and ln.n == len(lines) and accounted(ln)
    np.testing.assert_array_equal(ln.heading, hs)


@pytest.mark.parametrize("wrap", ["plain", "gzip"])
def test_lines_ended_by_cr_alone(tmp_path, wrap):
    """Classic Mac OS line ends (CR alone): each CR is a newline, for tables, NMEA, difference
    series and chunked reading, with the same samples and line numbers as the LF file, and the
    source says so; a CR inside LF lines stays a character."""
    pack = gzip.compress if wrap == "gzip" else (lambda b: b)
    rows, t, h = csv_rows(500)
    rows[99] = rows[99].split(",")[0] + ",x"  # line 101: malformed
    text = ("time,heading\n" + "\n".join(rows) + "\n").encode()
    p = tmp_path / "cr.csv"
    p.write_bytes(pack(text.replace(b"\n", b"\r")))
    log = read_heading(p)
    assert log.line_endings == "CR" and log.to_dict()["line_endings"] == "CR" and accounted(log)
    assert log.first_bad == {"malformed": [101]} and log.n == 499
    keep = np.arange(500) != 99
    np.testing.assert_array_equal(log.t, t[keep])
    np.testing.assert_array_equal(log.heading, h[keep])
    ch = HeadingChunks(p, chunk_bytes=1024)
    np.testing.assert_array_equal(np.concatenate([a for a, _ in ch]), t[keep])
    assert ch.to_dict()["line_endings"] == "CR" and ch.summary().first_bad == {"malformed": [101]}
    lines, hs = nmea_lines()
    pn = tmp_path / "cr.nmea"
    pn.write_bytes(pack(("\r".join(lines) + "\r").encode()))
    ln = read_heading(pn)
    assert ln.format == "nmea" and ln.line_endings == "CR" and ln.n == len(lines) and accounted(ln)
    np.testing.assert_array_equal(ln.heading, hs)
    pd = tmp_path / "crx.csv"
    pd.write_bytes(pack(b"t,x_arcmin\r" + b"".join(b"%d,%.2f\r" % (i, v) for i, v in enumerate(h[:50]))))
    d = read_difference(pd)
    assert d.to_dict()["line_endings"] == "CR" and d.x.size == 50
    np.testing.assert_allclose(d.x, h[:50] / 60, rtol=0, atol=1e-12)
    mixed = tmp_path / "mixed.csv"
    mixed.write_bytes(text.replace(b"time,heading", b"time,heading\r", 1))  # header ends in CRLF
    assert read_heading(mixed).line_endings is None
    lf_header = tmp_path / "lfhead.csv"  # a header ended by LF, the rows by CR alone
    lf_header.write_bytes(pack(b"time,heading\n" + text.split(b"\n", 1)[1].replace(b"\n", b"\r")))
    lh = read_heading(lf_header)
    assert lh.line_endings == "CR" and lh.first_bad == {"malformed": [101]} and lh.n == 499
    np.testing.assert_array_equal(lh.t, t[keep])


def test_broken_utf16_is_refused(tmp_path):
    p = tmp_path / "bad16.csv"
    p.write_bytes(b"\xff\xfe" + "time,heading\n1,2\n".encode("utf-16-le") + b"\x00\xd8\x41\x00")  # lone surrogate
    with pytest.raises(InputError, match="UTF-16"):
        read_heading(p)


@pytest.mark.parametrize("data,what", [(bytes(range(256)) * 40, "binary data"),
                                       (b"PK\x03\x04" + bytes(200), "zip archive"),
                                       (b"\x7fELF" + bytes(200), "executable")])
def test_binary_files_refused_clearly(tmp_path, data, what):
    p = tmp_path / "b.log"
    p.write_bytes(data)
    with pytest.raises(InputError, match=what) as e:
        read_heading(p)
    assert "time stamp" not in str(e.value)


def test_text_without_headings_is_not_called_a_time_stamp_problem(tmp_path):
    p = tmp_path / "passwd"
    p.write_text("root:x:0:0:root:/root:/bin/bash\ndaemon:x:1:1:daemon:/usr/sbin:/usr/sbin/nologin\n")
    with pytest.raises(InputError) as e:
        read_heading(p)
    assert "time stamp" not in str(e.value)


# --------------------------------------------------------------------------- files that are not logs


def test_directory_refused(tmp_path):
    with pytest.raises(InputError, match="directory"):
        read_heading(tmp_path)
    with pytest.raises(InputError, match="directory"):
        read_difference(tmp_path)


def test_fifo_refused_without_blocking(tmp_path):
    fifo = tmp_path / "f.nmea"
    os.mkfifo(fifo)
    out = {}

    def run():
        try:
            read_heading(fifo)
        except InputError as exc:
            out["err"] = str(exc)

    th = threading.Thread(target=run, daemon=True)
    th.start()
    th.join(30)  # a safety net only: the check happens before open(), so this returns at once
    assert not th.is_alive(), "read_heading blocked on a fifo"
    assert "fifo" in out["err"]


def test_missing_file(tmp_path):
    with pytest.raises(InputError, match="no such file"):
        read_heading(tmp_path / "nope.csv")


# --------------------------------------------------------------------------- files that change


def test_truncated_while_read_is_reported(tmp_path, monkeypatch):
    """The file shrinks between the size check and the read (pread after the first block)."""
    rows, _, _ = csv_rows(200_000)
    p = write(tmp_path / "big.csv", rows)
    real = os.preadv
    calls = []

    def shrinking(fd, bufs, pos):
        if not calls:
            os.truncate(p, 1000)
        calls.append(pos)
        return real(fd, bufs, pos)

    monkeypatch.setattr(_source.os, "preadv", shrinking)
    with pytest.raises(InputError, match="changed while being read"):
        read_heading(p)


def test_truncated_before_chunked_read_is_reported(tmp_path):
    lines, _ = nmea_lines(2000)
    p = tmp_path / "t.nmea"
    p.write_text("\n".join(lines) + "\n")
    src = _source.open_source(p)
    os.truncate(p, 500)
    from headcheck.readers._bytes import _iter_file_chunks

    with pytest.raises(InputError, match="changed while being read"):
        list(_iter_file_chunks(src, 1 << 16))


CHILD = r"""
import os, sys, threading
from headcheck.errors import InputError
from headcheck.readers import read_heading
p = sys.argv[1]
data = open(p, "rb").read()
stop = False
def churn():  # truncate and rewrite the file while it is being read
    while not stop:
        os.truncate(p, len(data) // 3)
        with open(p, "r+b") as f:
            f.write(data)
t = threading.Thread(target=churn); t.start()
ok = err = 0
for _ in range(6):
    try:
        read_heading(p); ok += 1
    except InputError:
        err += 1
stop = True; t.join()
print(ok, err)
"""


@pytest.mark.parametrize("jit", ["0", "auto"])
def test_no_sigbus_when_a_file_is_truncated_during_reads(tmp_path, jit):
    """In a child process: the reads either succeed or raise InputError; the process never
    dies of a signal (a memory map would end in SIGBUS). With the kernels on, the fixed-layout
    path reads the file in pieces."""
    _, t, h = csv_rows(300_000)
    p = write(tmp_path / "churn.csv", [f"{a:.1f},{b:06.2f}" for a, b in zip(t, h)])  # fixed layout
    r = subprocess.run([sys.executable, "-c", CHILD, str(p)], capture_output=True, text=True, timeout=300,
                       env={**os.environ, "HEADCHECK_JIT": jit})
    assert r.returncode == 0, r.stderr[-2000:]
    ok, err = map(int, r.stdout.split())
    assert ok + err == 6


# --------------------------------------------------------------------------- read_many cache


def test_read_many_reads_the_same_file_once(tmp_path, monkeypatch):
    import headcheck.readers as R

    rows, _, _ = csv_rows(100)
    p = write(tmp_path / "same.csv", rows)
    q = write(tmp_path / "other.csv", rows)
    seen = []
    real = R.read_heading

    def counting(path, **kw):
        seen.append((str(path), tuple(sorted(kw))))
        return real(path, **kw)

    monkeypatch.setattr(R, "read_heading", counting)
    a, b, c, d = read_many([(p, {}), (p, None), (q, {}), (p, {"unit": "arcmin"})])
    assert a is b and a is not c and a is not d
    assert sorted(seen) == sorted([(str(p), ()), (str(q), ()), (str(p), ("unit",))])
    np.testing.assert_allclose(d.heading, np.mod(a.heading / 60.0, 360.0))


# --------------------------------------------------------------------------- fuzz


def _base_csv(n=40):
    rows, _, _ = csv_rows(n, seed=3)
    return ("# title line\ntime,heading\n" + "\n".join(rows) + "\n").encode()


def _mutate(data: bytes, ops) -> bytes:
    lines = data.split(b"\n")
    for op, i, j, b in ops:
        if not lines:
            break
        i %= len(lines)
        j %= len(lines)
        if op == "flip" and data:
            ln = bytearray(lines[i])
            if ln:
                ln[j % len(ln)] ^= (b[0] if b else 1)
            lines[i] = bytes(ln)
        elif op == "delete":
            del lines[i]
        elif op == "dup":
            lines.insert(j, lines[i])
        elif op == "swap":
            lines[i], lines[j] = lines[j], lines[i]
        elif op == "insert":
            lines.insert(i, b)
        elif op == "quote":
            lines[i] = lines[i][: j % (len(lines[i]) + 1)] + b'"' + lines[i][j % (len(lines[i]) + 1):]
        elif op == "sep":
            lines[i] = lines[i].replace(b",", b[:1] or b";")
    return b"\n".join(lines)


_OPS = st.lists(st.tuples(st.sampled_from(["flip", "delete", "dup", "swap", "insert", "quote", "sep"]),
                          st.integers(0, 60), st.integers(0, 60), st.binary(max_size=3)), max_size=6)


def _encode(data: bytes, how: str) -> bytes:
    if how == "gzip":
        return gzip.compress(data)
    if how == "bom":
        return b"\xef\xbb\xbf" + data
    if how == "utf16":
        return b"\xff\xfe" + data.decode("utf-8", "replace").encode("utf-16-le")
    if how == "crlf":
        return data.replace(b"\n", b"\r\n")
    if how == "cr":
        return data.replace(b"\n", b"\r")
    return data


@given(_OPS, st.sampled_from(["plain", "plain", "gzip", "bom", "utf16", "crlf", "cr"]))
@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
def test_fuzz_table_readers(tmp_path, ops, how):
    """Every table reader on a mutated, re-encoded CSV: InputError or a fully accounted log."""
    data = _encode(_mutate(_base_csv(), ops), how)
    p = tmp_path / "fz.csv"
    p.write_bytes(data)
    for read in (lambda: read_heading(p), lambda: read_heading(p, format="csv", decimal=","),
                 lambda: read_difference(p)):
        try:
            log = read()
        except InputError as exc:
            assert "\n" not in str(exc)
            continue
        assert accounted(log)
    try:
        ch = HeadingChunks(p, chunk_bytes=256)
        n = sum(t.size for t, _ in ch)
    except InputError:
        return
    s = ch.summary()
    assert n + sum(s.rejected.values()) + sum(s.skipped.values()) == s.lines


def _parquet_bytes():
    import io

    import polars as pl

    rows, t, h = csv_rows(60, seed=9)
    buf = io.BytesIO()
    pl.DataFrame({"time": t, "heading": h}).write_parquet(buf)
    return buf.getvalue()


_PQ = _parquet_bytes()


@given(st.lists(st.tuples(st.integers(0, len(_PQ) - 1), st.integers(1, 255)), min_size=1, max_size=6),
       st.integers(0, len(_PQ)))
@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
def test_fuzz_parquet(tmp_path, flips, cut):
    """Byte flips and truncation of a Parquet file: InputError or an accounted log."""
    data = bytearray(_PQ)
    for i, x in flips:
        data[i] ^= x
    p = tmp_path / "fz.parquet"
    p.write_bytes(bytes(data[: max(cut, 1)]))
    try:
        log = read_heading(p)
    except InputError as exc:
        assert "\n" not in str(exc)
        return
    assert accounted(log)
