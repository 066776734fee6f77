"""How many threads headcheck's array work may use: THE rule, imported by every part that cuts
its work into pieces (the readers' pool, align's pieces, the kernels' row ranges, the
diagnostics' second thread).

numpy releases the GIL in its array loops and transforms, so pieces of one job on threads use
several cores. The count is the cores this process may run on (its CPU affinity, as a container
or ``taskset`` sets it), or ``HEADCHECK_THREADS`` when set (``1``: everything on the calling
thread, e.g. on a shared machine). The numbers never depend on it: the pieces are merged in
order (the tests compare one thread with several).

BLAS is not among those threads: headcheck's BLAS calls are small (the sinusoid fits' few
regressors), and an OpenBLAS pool -- numpy and scipy each load one -- spins its threads for a while
after loading and after each call, on the cores headcheck's own threads use (measured on the 12 h
pair on 2 cores: 1.72 s of CPU instead of 2.09 s for the whole `analyze`). So the command line
starts with one BLAS thread (:func:`one_blas_thread`) unless the user set the count.
"""

from __future__ import annotations

import contextvars
import os
import sys
import threading

__all__ = ["cores", "run", "run_ranges", "one_blas_thread", "ENV", "BLAS_ENV"]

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


#: The BLAS libraries' thread-count variables (OpenBLAS, as numpy's and scipy's wheels ship it; MKL).
BLAS_ENV = ("OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def one_blas_thread(environ=None) -> list[str]:
    """Set the BLAS thread counts to 1 where the user has not set them; returns the names set.

    For a process, not a library, and only before numpy is loaded (a BLAS library reads them
    when it loads): the command line calls it first. With numpy already loaded it does nothing
    (it would change no thread count, only what child processes inherit).
    """
    environ = os.environ if environ is None else environ
    if "numpy" in sys.modules:
        return []
    done = [name for name in BLAS_ENV if not environ.get(name, "").strip()]
    for name in done:
        environ[name] = "1"
    return done


def run(fns) -> list:
    """``[f() for f in fns]`` with fns[1:] each on a thread of its own and fns[0] on the calling
    thread (all on the calling thread when :func:`cores` is 1): THE fork-join of headcheck's
    pieces. Each runs in a copy of the caller's context (numpy's error state); the results come
    in the order of fns, and all are finished before the first exception (in that order) is
    raised, so nothing depends on which thread ran first.

    Examples
    --------
    >>> run([lambda i=i: i * i for i in range(4)])
    [0, 1, 4, 9]
    """
    fns = list(fns)
    if len(fns) < 2 or cores() < 2:
        return [f() for f in fns]
    out = [None] * len(fns)
    err = [None] * len(fns)

    def call(i, ctx=None):
        try:
            out[i] = ctx.run(fns[i]) if ctx is not None else fns[i]()
        except BaseException as exc:  # noqa: BLE001 - re-raised below, in order
            err[i] = exc

    ths = [threading.Thread(target=call, args=(i, contextvars.copy_context()), name="headcheck-piece", daemon=True)
           for i in range(1, len(fns))]
    for t in ths:
        t.start()
    call(0)
    for t in ths:
        t.join()
    for e in err:
        if e is not None:
            raise e
    return out


def run_ranges(fn, n: int, parts: int) -> list:
    """``fn(a, b)`` over ``parts`` consecutive ranges [a, b) of equal size (+-1) covering [0, n),
    by :func:`run`: the even split of headcheck's pieces.

    Examples
    --------
    >>> run_ranges(lambda a, b: (a, b), 10, 3)
    [(0, 3), (3, 6), (6, 10)]
    """
    parts = max(1, int(parts))
    edges = [n * k // parts for k in range(parts + 1)]
    return run([lambda a=a, b=b: fn(a, b) for a, b in zip(edges[:-1], edges[1:])])
