"""Fork-join of independent pieces of one align() call on two cores (private).

Each piece is a function of its inputs only that writes its own part of preallocated
outputs (or returns its result); :func:`run` returns the results in the order given, so
nothing depends on which thread ran first. numpy releases the GIL in its array loops, so two
pieces use two cores. Pieces are cut only for large inputs (:data:`MIN_ELEMENTS`): below,
everything stays on the calling thread.
"""

from __future__ import annotations

import threading

from .. import _threads

__all__ = ["THREADS", "MIN_ELEMENTS", "pieces", "alone", "run"]


#: Pieces run at once: None = headcheck._threads.cores() at each call, at most 2 (so
#: HEADCHECK_THREADS set after import holds here as in _threads.run); an int fixes it (tests).
THREADS: int | None = None


def _threads_now() -> int:
    return max(1, min(2, _threads.cores())) if THREADS is None else THREADS

#: Elements below which the callers do not cut their work (a thread costs ~0.1 ms).
MIN_ELEMENTS = 1 << 18


_local = threading.local()


def pieces(n: int) -> int:
    """Into how many pieces to cut work on n elements: THREADS, or 1 below MIN_ELEMENTS or
    on a thread that runs :func:`alone`."""
    k = _threads_now()
    return k if n >= MIN_ELEMENTS and k > 1 and not getattr(_local, "alone", False) else 1


def alone(fn, *args):
    """fn(*args) without cutting its work into pieces (on this thread): for work that runs
    beside other work already cut into pieces (the offset estimate's worker threads of
    :func:`headcheck.align.align` and of the streaming path)."""
    prev = getattr(_local, "alone", False)
    _local.alone = True
    try:
        return fn(*args)
    finally:
        _local.alone = prev


def run(fns) -> list:
    """``[f() for f in fns]``: :func:`headcheck._threads.run` (the pieces on threads, results in
    order, errors after all finished), on the calling thread alone when THREADS is 1."""
    fns = list(fns)
    if _threads_now() < 2:
        return [f() for f in fns]
    return _threads.run(fns)
