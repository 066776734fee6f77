"""How many threads headcheck's array work may use: THE rule, imported by every part that cuts
its work into pieces (the readers' pool, align's pieces, the kernels' row ranges, the
diagnostics' second thread).

numpy releases the GIL in its array loops and transforms, so pieces of one job on threads use
several cores. The count is the cores this process may run on (its CPU affinity, as a container
or ``taskset`` sets it), or ``HEADCHECK_THREADS`` when set (``1``: everything on the calling
thread, e.g. on a shared machine). The numbers never depend on it: the pieces are merged in
order (the tests compare one thread with several).
"""

from __future__ import annotations

import os

__all__ = ["cores", "ENV"]

#: Environment variable that overrides the thread count (a positive integer).
ENV = "HEADCHECK_THREADS"


def cores() -> int:
    """Threads headcheck may use: ``HEADCHECK_THREADS`` if set to a positive integer, else the
    cores of this process's CPU affinity (``os.cpu_count()`` where affinity is unknown).

    Examples
    --------
    >>> cores() >= 1
    True
    """
    env = os.environ.get(ENV, "").strip()
    if env:
        try:
            n = int(env)
        except ValueError:
            n = 0
        if n >= 1:
            return n
    try:
        return len(os.sched_getaffinity(0)) or 1
    except (AttributeError, OSError):
        return os.cpu_count() or 1
