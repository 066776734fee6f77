"""The NMEA reader's pieces parsed apart on the readers' pool and merged (nmea._scan_file):
the merged log must be the one-piece parse -- values, stamps, counts, first bad line numbers,
errors -- with bad lines at and next to the cuts, CRLF, no final newline, gzip, block
records (whose pieces are parsed again in order), tiny files; and the Tally that makes the
merge possible keeps the smallest line numbers whatever the order of its calls."""

from __future__ import annotations

import gzip

import numpy as np
import pytest

import headcheck.readers as R
import headcheck.readers._pool  # noqa: F401  (R._pool)
from conftest import assert_same_log, xor_checksum
from headcheck.errors import InputError
from headcheck.readers import read_heading, read_many
from headcheck.readers._tally import FIRST_BAD, Tally
from headcheck.readers.nmea import read_nmea

PIECE = 2500  # bytes per piece in these tests (~71 lines of 35 bytes: the fixed path still runs)




def line(i: int, h: float, stamp: float | None = None, addr: str = "HEHDT") -> str:
    body = f"{addr},{h:07.3f},T"
    st = f"{1717200000 + i * 0.01:.3f}" if stamp is None else f"{stamp:.3f}"
    return f"{st},${body}*{xor_checksum(body)}"


def clean_rows(n: int) -> list:
    return [line(i, (i * 0.37) % 360) for i in range(n)]


@pytest.fixture
def forks(monkeypatch):
    """Small pieces, two pool workers whatever the machine, and a record of the pieces parsed
    apart (``forks["apart"]``) and merged (``forks["merged"]``)."""
    monkeypatch.setattr(R.nmea, "_PIECE_BYTES", PIECE)
    monkeypatch.setattr(R._pool, "workers", lambda: 2)
    rec = {"apart": 0, "merged": 0}
    real_fork, real_merge = R.nmea._fork_piece, R.nmea._merge_fork

    def fork(*a):
        rec["apart"] += 1
        return real_fork(*a)

    def merge(*a):
        rec["merged"] += 1
        return real_merge(*a)

    monkeypatch.setattr(R.nmea, "_fork_piece", fork)
    monkeypatch.setattr(R.nmea, "_merge_fork", merge)
    return rec


def one_piece(p, monkeypatch, **kw):
    """The reference: the whole file as one chunk and one piece, on the calling thread."""
    with monkeypatch.context() as m:
        m.setattr(R.nmea, "_PIECE_BYTES", 1 << 40)
        m.setattr(R._pool, "workers", lambda: 1)
        return read_nmea(p, chunk_bytes=1 << 30, **kw)


def cut_lines(data: bytes) -> list:
    """0-based index of the first line of each piece after the first (pieces of PIECE bytes)."""
    buf = np.frombuffer(data, dtype=np.uint8)
    return [data.count(b"\n", 0, a) for a, _ in R.nmea._piece_bounds(buf)[1:]]


def test_pieces_parsed_apart_equal_one_piece_on_a_clean_file(tmp_path, monkeypatch, forks):
    p = tmp_path / "clean.nmea"
    p.write_text("\n".join(clean_rows(3000)) + "\n")
    ref = one_piece(p, monkeypatch)
    log = read_heading(p)
    assert forks["apart"] >= 20 and forks["merged"] == forks["apart"]  # the pool path ran
    assert_same_log(log, ref)
    assert log.lines == 3000 and log.t.size == 3000 and log.rejected == {} and log.skipped == {}


def test_stamps_and_headings_concatenated_on_two_threads_equal_one_thread(tmp_path, monkeypatch, forks):
    p = tmp_path / "clean.nmea"
    p.write_text("\n".join(clean_rows(3000)) + "\n")
    ref = one_piece(p, monkeypatch)
    calls = []
    real = R.nmea.run

    def run(fns):
        calls.append(len(fns))
        return real(fns)

    monkeypatch.setattr(R.nmea, "_CONCAT_APART", 1000)  # (12 h logs: 2^18 samples)
    monkeypatch.setattr(R.nmea, "run", run)
    log = read_heading(p)
    assert calls == [2]
    assert_same_log(log, ref)


@pytest.mark.parametrize("where", [-1, 0, 1])  # last line of a piece, first line, the one after
@pytest.mark.parametrize("kind", ["checksum", "range", "duplicate", "backward", "other", "nodollar"])
def test_bad_lines_at_the_cuts(tmp_path, monkeypatch, forks, where, kind):
    """Bad lines of the same length as the others (the cuts stay where they are) on every cut."""
    rows = clean_rows(3000)
    with monkeypatch.context() as m:
        m.setattr(R.nmea, "_PIECE_BYTES", PIECE)
        cuts = cut_lines(("\n".join(rows) + "\n").encode())
    assert len(cuts) > 20
    bad = sorted({c + where for c in cuts})
    for k in bad:
        r = rows[k]
        if kind == "checksum":
            r = r[:-1] + ("0" if r[-1] != "0" else "1")
        elif kind == "range":
            r = line(k, 400.0)
        elif kind == "duplicate":
            r = line(k, 1.0, stamp=1717200000 + (k - 1) * 0.01)
        elif kind == "backward":
            r = line(k, 1.0, stamp=1717200000 + (k - 3) * 0.01)
        elif kind == "other":
            r = line(k, 1.0, addr="HEHDX")
        else:
            r = r.replace("$", "#")
        assert len(r) == len(rows[k])
        rows[k] = r
    p = tmp_path / f"{kind}.nmea"
    data = ("\n".join(rows) + "\n").encode()
    p.write_bytes(data)
    if kind in ("duplicate", "backward"):  # beyond 1 % of the samples: refused, at the same line
        with pytest.raises(InputError) as e_ref:
            one_piece(p, monkeypatch)
        with pytest.raises(InputError) as e_log:
            read_heading(p)
        assert str(e_log.value) == str(e_ref.value) and e_log.value.line == e_ref.value.line
        rows2 = rows[: cuts[8] + 3] + clean_rows(3000)[cuts[8] + 3:]  # keep 8 cuts' bad lines only
        p.write_text("\n".join(rows2) + "\n")
        bad = [k for k in bad if k < cuts[8] + 3]
    ref = one_piece(p, monkeypatch)
    log = read_heading(p)
    assert forks["apart"] > 0
    assert_same_log(log, ref)
    reason = {"checksum": ("rejected", "bad_checksum"), "range": ("rejected", "out_of_range"),
              "duplicate": ("rejected", "duplicate_time"), "backward": ("rejected", "backward_time"),
              "other": ("skipped", "HEHDX"), "nodollar": ("rejected", "malformed")}[kind]
    assert getattr(log, reason[0]) == {reason[1]: len(bad)}
    if reason[0] == "rejected":
        assert log.first_bad[reason[1]] == [k + 1 for k in bad[:FIRST_BAD]]  # 1-based, the first five


@pytest.mark.parametrize("layout", ["crlf", "no_final_newline", "gzip", "small_chunks", "mixed", "tiny"])
def test_layouts_through_the_pool(tmp_path, monkeypatch, forks, layout):
    rows = clean_rows(2500)
    rng = np.random.default_rng(3)
    for k in rng.choice(2500, 40, replace=False):  # checksum errors anywhere
        rows[k] = rows[k][:-2] + ("00" if rows[k][-2:] != "00" else "11")
    nl = "\n"
    if layout == "crlf":
        nl = "\r\n"
    elif layout == "mixed":  # other sentences, blank lines, other widths: the general scan
        for k in range(0, 2500, 37):
            rows[k] = f"{1717200000 + k * 0.01:.3f},$GPGGA,1,2,3*{xor_checksum('GPGGA,1,2,3')}"
        for k in range(5, 2500, 101):
            rows[k] = ""
        for k in range(9, 2500, 53):
            rows[k] = line(k, 12.5).replace(",$", " , $")
    elif layout == "tiny":
        rows = rows[:50]
    text = nl.join(rows) + ("" if layout == "no_final_newline" else nl)
    p = tmp_path / "f.nmea"
    if layout == "gzip":
        p = tmp_path / "f.nmea.gz"
        p.write_bytes(gzip.compress(text.encode()))
    else:
        p.write_bytes(text.encode())
    kw = {"chunk_bytes": 10000} if layout == "small_chunks" else {}
    ref = one_piece(p, monkeypatch)
    log = read_nmea(p, **kw)
    assert_same_log(log, ref)
    assert (forks["apart"] > 0) == (layout != "tiny")
    assert log.lines == len(rows) and (layout == "tiny" or log.rejected["bad_checksum"] >= 35)


def test_block_records_are_parsed_again_in_order(tmp_path, monkeypatch, forks):
    """Lines without their own stamp take the record stamp carried from the piece before:
    a piece parsed apart that holds one is parsed again in order (and the rest sequentially)."""

    def ths(k):
        body = f"HETHS,{(k * 0.5) % 360:07.3f},A"
        return f"${body}*{xor_checksum(body)}"  # same record as the line before: no stamp of its own

    rows = []
    for i in range(1500):
        rows.append(line(i, (i * 0.37) % 360))
        if i % 3 == 0:
            rows.append(ths(i))
    p = tmp_path / "records.nmea"
    p.write_text("\n".join(rows) + "\n")
    ref = one_piece(p, monkeypatch, sentence="THS")
    log = read_nmea(p, sentence="THS")
    assert_same_log(log, ref)
    assert log.time_basis.endswith("+record") and log.t.size == 500
    assert forks["apart"] == 0  # the first piece has unstamped lines: nothing is parsed apart
    # unstamped lines only late in the file: pieces parsed apart, the late ones again in order
    rows2 = clean_rows(3000)
    for k in range(2999, 2000, -9):
        rows2.insert(k + 1, ths(k))
    p.write_text("\n".join(rows2) + "\n")
    forks.update(apart=0, merged=0)
    for kw in ({"sentence": "THS", "records": True}, {}):
        ref = one_piece(p, monkeypatch, **kw)
        log = read_nmea(p, **kw)
        assert_same_log(log, ref)
    assert log.skipped == {"HETHS": 111} and log.t.size == 3000  # (auto: too few for block records)
    assert forks["apart"] > forks["merged"] > 0
    # an unstamped line first in a piece: its record stamp is carried from a piece merged from the pool
    rows3 = clean_rows(3000)
    with monkeypatch.context() as m:
        m.setattr(R.nmea, "_PIECE_BYTES", PIECE)
        cuts = cut_lines(("\n".join(rows3) + "\n").encode())
    for k in cuts[20:]:
        rows3[k] = ths(k).rjust(len(rows3[k]))  # same length: the cuts stay
    p.write_text("\n".join(rows3) + "\n")
    forks.update(apart=0, merged=0)
    ref = one_piece(p, monkeypatch, sentence="THS", records=True)
    log = read_nmea(p, sentence="THS", records=True)
    assert_same_log(log, ref)
    assert log.t[0] == float(rows3[cuts[20] - 1].split(",")[0]) and forks["merged"] >= 19


def test_read_many_through_the_pool_equals_read_heading(tmp_path, monkeypatch, forks):
    a, b = tmp_path / "a.nmea", tmp_path / "b.nmea"
    rows = clean_rows(4000)
    rows[1000] = rows[1000][:-1] + "Z"
    a.write_text("\n".join(rows) + "\n")
    b.write_text("\n".join(clean_rows(1700)[::2]) + "\n")
    la, lb = read_many([(a, {}), (b, {})])
    assert forks["merged"] > 0  # the pool's path was taken
    assert_same_log(la, one_piece(a, monkeypatch))
    assert_same_log(lb, one_piece(b, monkeypatch))
    assert la.first_bad == {"bad_checksum": [1001]}


def test_tally_keeps_the_smallest_line_numbers_whatever_the_order():
    """Adds out of line order (a piece's two sources of one reason) and merges of pieces give
    the FIRST_BAD smallest line numbers, so a piece-wise tally equals the whole one."""
    one = Tally()
    one.add("malformed", np.array([50, 60, 70]))
    one.add("malformed", np.array([90, 91]))
    one.add("malformed", np.array([10, 95]))  # smaller than what is kept: must still come in
    assert one.first["malformed"] == [10, 50, 60, 70, 90] and one.counts["malformed"] == 7
    a, b = Tally(), Tally()
    b.add("malformed", np.array([10, 95, 90]))
    a.add("malformed", np.array([70, 60, 50, 91]))
    a.merge(b)
    assert a.result() == one.result()
    s = Tally()
    s.add("x", np.array([3, 1, 2]))
    assert s.shifted(100).result() == ({"x": 3}, {"x": [101, 102, 103]}) and s.result()[1] == {"x": [1, 2, 3]}


def test_chunks_smaller_than_a_line(tmp_path, monkeypatch, forks):
    """Chunks of 16 bytes (no newline in most reads: the partial line is carried), no final newline."""
    rows = clean_rows(300)
    rows[150] = rows[150][:-1] + "Q"
    p = tmp_path / "short.nmea"
    p.write_text("\n".join(rows))
    log = read_nmea(p, chunk_bytes=16)
    assert_same_log(log, one_piece(p, monkeypatch))
    assert log.lines == 300 and log.first_bad == {"bad_checksum": [151]}


def test_a_piece_whose_parse_fails_apart_is_parsed_again_in_order(tmp_path, monkeypatch, forks):
    """A piece parsed apart that raises (any error) is parsed again on the calling thread with
    the real state: the log of the one-piece parse. The scan state is still independent after
    it, so the pieces after it are still parsed apart and merged."""
    p = tmp_path / "a.nmea"
    rows = clean_rows(4000)
    rows[2500] = rows[2500][:-1] + "Z"
    p.write_text("\n".join(rows) + "\n")
    calls = {"n": 0}
    wrapped = R.nmea._fork_piece

    def flaky(*a):
        calls["n"] += 1
        if calls["n"] == 2:
            raise RuntimeError("a worker failed")
        return wrapped(*a)

    monkeypatch.setattr(R.nmea, "_fork_piece", flaky)
    got = read_heading(p)
    assert calls["n"] == len(cut_lines(p.read_bytes())) > 20  # every piece after the first went to the pool
    assert forks["merged"] == forks["apart"] == calls["n"] - 1  # all but the failed one merged
    assert_same_log(got, one_piece(p, monkeypatch))
    assert got.first_bad == {"bad_checksum": [2501]}


def test_newline_searches_find_the_nearest_newline_across_windows():
    """_next_newline / _last_newline (the pieces' cuts and the chunks' ends) against a plain
    search, with newlines further apart than the search window."""
    from hypothesis import given, settings, strategies as st

    from headcheck.readers import _bytes

    @settings(max_examples=60, deadline=None)
    @given(st.lists(st.integers(0, 200_000), max_size=6), st.integers(0, 200_001))
    def check(nls, at):
        a = np.full(200_001, ord("x"), dtype=np.uint8)
        a[nls] = 10
        where = np.flatnonzero(a == 10)
        after, before = where[where >= at], where[where < at]
        assert _bytes._next_newline(a, at) == (int(after[0]) if after.size else -1)
        assert _bytes._last_newline(a, at) == (int(before[-1]) if before.size else -1)

    check()
