"""Derived arrays of one align() call, shared by the pairing and the offset thread (private)."""

from __future__ import annotations

import threading

from . import gaps as _gaps
from . import rate as _rate
from ._fast import is_sorted, unwrap360, unwrap_jumps


class Prep:
    """Median period, gaps, unwrap (or its jumps), sortedness and uniform steps of the arrays of one align()
    call, by array identity (and the shift subtracted from the stamps, see
    :func:`headcheck.align.gaps.median_period`).

    Shared by the pairing and the offset thread: the first to ask for a value computes it,
    the other waits for it (each value is computed once)."""

    def __init__(self):
        self._d: dict = {}
        self._lock = threading.Lock()

    def _get(self, key, a, fn):
        k = (key, id(a))
        with self._lock:
            e = self._d.get(k)
            mine = e is None or e["a"] is not a
            if mine:
                e = self._d[k] = {"a": a, "done": threading.Event()}
        if mine:
            try:
                e["value"] = fn()
            except BaseException as exc:
                e["error"] = exc
                raise
            finally:
                e["done"].set()
        else:
            e["done"].wait()
            if "error" in e:
                raise e["error"]
        return e["value"]

    def period(self, t, shift=0.0):
        return self._get(("period", shift), t, lambda: _gaps.median_period(t, shift))

    def gaps(self, t, max_gap, shift=0.0):
        return self._get(("gaps", float(max_gap), shift), t, lambda: _gaps.gap_intervals(t, max_gap, shift))

    def unwrap(self, h):
        return self._get("unwrap", h, lambda: unwrap360(h))

    def jumps(self, h):
        return self._get("jumps", h, lambda: unwrap_jumps(h))

    def is_uniform(self, t):
        return self._get("uniform", t, lambda: _rate.is_uniform(t))

    def is_sorted(self, t):
        return self._get("sorted", t, lambda: is_sorted(t))
