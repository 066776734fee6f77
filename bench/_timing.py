"""Shared by the benchmarks: best-of-N wall time."""

import time


def best(fn, repeat):
    """Smallest wall time (s) of `repeat` calls of fn()."""
    out = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        out = min(out, time.perf_counter() - t0)
    return out
