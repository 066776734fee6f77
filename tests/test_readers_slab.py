"""readers._slab: the pieces' arrays carved from shared buffers, and no log keeping one."""

from __future__ import annotations

import threading

import numpy as np
import pytest

import headcheck.readers as R
import headcheck.readers._pool  # noqa: F401  (R._pool)
from headcheck.readers import read_heading
from headcheck.readers._bytes import _pop_concat
from headcheck.readers._slab import MAX_SHARE, Slab
from test_readers_pieces import PIECE, clean_rows


def test_views_are_disjoint_aligned_and_large_arrays_get_their_own():
    s = Slab(1 << 15)  # 4096 values; arrays of up to 1024 are carved
    sizes = [1, 7, 100, 513, 1000, 3, 1024, 900, 5, 1000]  # 4553 values: two slabs
    arrs = [s.empty(n) for n in sizes]
    for i, a in enumerate(arrs):
        a[:] = i
    for i, (a, n) in enumerate(zip(arrs, sizes)):
        assert a.shape == (n,) and a.dtype == np.float64 and np.all(a == i)  # nothing overwrote it
        assert a.ctypes.data % 64 == 0
    assert any(a.base is not arrs[0].base for a in arrs)  # a slab full: a new one
    big = s.empty((1 << 15) // 8 // MAX_SHARE + 1)
    assert big.base is None and big.flags.owndata
    ints = s.empty(10, dtype=np.int64)
    assert ints.dtype == np.int64 and ints.shape == (10,)


def test_carving_from_many_threads_gives_disjoint_views():
    s = Slab(1 << 14)
    out: dict = {}

    def work(k):
        got = []
        for j in range(200):
            a = s.empty(1 + (j * 7 + k) % 60)
            a[:] = k * 1000 + j
            got.append(a)
        out[k] = got

    threads = [threading.Thread(target=work, args=(k,)) for k in range(4)]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    for k, got in out.items():
        for j, a in enumerate(got):
            assert np.all(a == k * 1000 + j)


def test_pop_concat_never_returns_a_view_of_a_slab():
    s = Slab(1 << 12)
    v = s.empty(5)
    v[:] = np.arange(5.0)
    parts = [v]
    out = _pop_concat(parts, np.float64)
    assert out.flags.owndata and out.base is None and out.tolist() == [0, 1, 2, 3, 4] and parts == []
    own = np.arange(3.0)
    assert _pop_concat([own], np.float64) is own  # an array of its own is not copied


@pytest.mark.parametrize("rows", [100, 3000])  # one piece, many pieces on the pool
def test_a_read_carves_the_pieces_from_slabs_and_the_log_holds_none(tmp_path, monkeypatch, rows):
    monkeypatch.setattr(R.nmea, "_PIECE_BYTES", PIECE)
    monkeypatch.setattr(R._pool, "workers", lambda: 2)
    carved = []
    real = Slab.empty

    def empty(self, n, dtype=np.float64):
        a = real(self, n, dtype)
        carved.append(a.base is not None)
        return a

    monkeypatch.setattr(Slab, "empty", empty)
    p = tmp_path / "h.nmea"
    p.write_text("\n".join(clean_rows(rows)) + "\n")
    log = read_heading(p)
    assert carved and all(carved)  # stamps and headings of every piece came from a slab
    pieces = len(R.nmea._piece_bounds(np.frombuffer(p.read_bytes(), np.uint8)))
    assert len(carved) >= 2 * max(1, pieces - 1)  # (the first piece may fix the stamp form first)
    for a in (log.t, log.heading):
        assert a.base is None and a.flags.owndata
    assert log.t.size == rows
