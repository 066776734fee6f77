"""The readers' worker threads: pieces of large files are parsed on them (numpy releases the
GIL), shared by every read of the process so that two files read at once (:func:`read_many`)
share the cores piece by piece instead of one file per core."""

from __future__ import annotations

import os
import threading

from .._threads import cores

__all__ = ["workers", "pool"]

_LOCK = threading.Lock()
_STATE: dict = {}


def workers() -> int:
    """Worker threads: headcheck._threads.cores(), at most 4."""
    return max(1, min(4, cores()))


def pool():
    """The shared executor (created on first use; again in a forked child, whose copy has no threads)."""
    with _LOCK:
        if _STATE.get("pid") != os.getpid():
            from concurrent.futures import ThreadPoolExecutor

            _STATE.update(pid=os.getpid(), pool=ThreadPoolExecutor(workers(), thread_name_prefix="headcheck-piece"))
        return _STATE["pool"]
