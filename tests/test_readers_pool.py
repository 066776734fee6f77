"""The readers' pool (readers._pool): its thread count follows headcheck._threads.cores() at
each call (at most MAX_WORKERS), and its jobs run in a copy of the caller's context."""

from __future__ import annotations

import contextvars
import threading

import numpy as np

from headcheck import _threads
from headcheck.readers import _pool


def all_at_once(n: int) -> list:
    """n jobs that each wait for all n: they pass only when the pool runs n at once."""
    barrier = threading.Barrier(n, timeout=10)
    return [f.result() for f in [_pool.submit(barrier.wait) for _ in range(n)]]


def test_pool_follows_the_thread_count_at_each_call(monkeypatch):
    monkeypatch.setenv(_threads.ENV, "1")
    one = _pool.pool()
    assert _pool.workers() == 1 and _pool.pool() is one  # the same pool while the count holds
    monkeypatch.setenv(_threads.ENV, "3")
    assert _pool.workers() == 3 and _pool.pool() is not one
    assert sorted(all_at_once(3)) == [0, 1, 2]
    monkeypatch.setenv(_threads.ENV, "64")
    assert _pool.workers() == _pool.MAX_WORKERS == 4
    assert sorted(all_at_once(4)) == [0, 1, 2, 3]


VAR = contextvars.ContextVar("VAR", default="unset")


def test_pool_jobs_run_in_a_copy_of_the_callers_context():
    def seen():
        return VAR.get(), np.geterr()["invalid"]

    token = VAR.set("caller")
    try:
        with np.errstate(invalid="raise"):
            assert _pool.submit(seen).result() == ("caller", "raise")
    finally:
        VAR.reset(token)
    assert _pool.submit(seen).result() == ("unset", np.geterr()["invalid"])
