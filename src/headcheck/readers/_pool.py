"""The readers' worker threads: pieces of large files are parsed on them (numpy releases the
GIL), shared by every read of the process so that two files read at once (:func:`read_many`)
share the cores piece by piece instead of one file per core.

The thread count follows :func:`headcheck._threads.cores` at each call (the pool is made again
when it changes, e.g. ``HEADCHECK_THREADS`` set later), but at most :data:`MAX_WORKERS`, not
``min(2, cores())`` as the parts that cut one job in two halves: the pool serves the pieces of
every file read at once, and each read keeps up to ``nmea._AHEAD_PER_WORKER`` pieces (4 MiB
each) per worker parsed ahead, with the chunks they are cut from. Uncapped, that memory would
grow with the machine's cores instead of staying a few tens of MiB per file. A job runs in a
copy of the submitting thread's context (numpy's error state), as in :func:`headcheck._threads.run`.
"""

from __future__ import annotations

import contextvars
import os
import threading

from .._threads import cores

__all__ = ["MAX_WORKERS", "workers", "pool", "submit", "map_ordered"]

#: Most worker threads (see the module docstring).
MAX_WORKERS = 4

_LOCK = threading.Lock()
_STATE: dict = {}


def workers() -> int:
    """Worker threads: headcheck._threads.cores(), at most :data:`MAX_WORKERS`."""
    return max(1, min(MAX_WORKERS, cores()))


def pool():
    """The shared executor of :func:`workers` threads: created on first use, and again when that
    count changed or in a forked child (whose copy has no threads). A replaced executor is not
    shut down: the jobs already given to it still run, and its threads end once it is unused."""
    n = workers()
    with _LOCK:
        if _STATE.get("key") != (os.getpid(), n):
            from concurrent.futures import ThreadPoolExecutor

            _STATE.update(key=(os.getpid(), n), pool=ThreadPoolExecutor(n, thread_name_prefix="headcheck-piece"))
        return _STATE["pool"]


def submit(fn, *args):
    """``fn(*args)`` on the pool, in a copy of the caller's context: a Future."""
    return pool().submit(contextvars.copy_context().run, fn, *args)


def map_ordered(fn, items) -> list:
    """``[fn(x) for x in items]``, each a job on the pool (on the calling thread when the pool has
    one worker or there is one item); the results in the order of items, all finished before the
    first exception (in that order) is raised, as :func:`headcheck._threads.run`. The caller
    waits: it must not be one of the pool's workers.

    Examples
    --------
    >>> map_ordered(lambda i: i * i, range(4))
    [0, 1, 4, 9]
    """
    items = list(items)
    if workers() < 2 or len(items) < 2:
        return [fn(x) for x in items]
    from concurrent.futures import wait

    futs = [submit(fn, x) for x in items]
    wait(futs)
    return [f.result() for f in futs]
