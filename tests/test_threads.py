"""headcheck._threads: THE thread count, and one thread giving the numbers of several."""

import os

import numpy as np

from headcheck import _threads, diagnostics


def test_cores_is_the_affinity_or_the_environment(monkeypatch):
    monkeypatch.delenv(_threads.ENV, raising=False)
    expected = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    assert _threads.cores() == expected
    monkeypatch.setenv(_threads.ENV, "1")
    assert _threads.cores() == 1
    monkeypatch.setenv(_threads.ENV, "3")
    assert _threads.cores() == 3
    for bad in ("0", "-2", "two", " "):
        monkeypatch.setenv(_threads.ENV, bad)
        assert _threads.cores() == expected


def test_diagnose_on_one_thread_equals_two(monkeypatch):
    """With one core every diagnostics job runs on the calling thread: the same numbers."""
    rng = np.random.default_rng(7)
    n = 40_000
    t = np.arange(n) * 0.5  # 3.9 Schuler periods: the sinusoid is removed, the law runs on the worker
    x = 0.02 * np.sin(2 * np.pi * t / 5064.0) + 0.01 * rng.standard_normal(n)
    x = np.convolve(x, np.ones(5) / 5, mode="same")  # correlated
    monkeypatch.setattr(diagnostics, "cores", lambda: 2)
    two = diagnostics.diagnose(x, t, sigma_ref=0.005).to_dict()
    assert any(c["removed"] for c in two["periodic"])
    started = []
    real = diagnostics.ThreadPoolExecutor
    monkeypatch.setattr(diagnostics, "ThreadPoolExecutor", lambda *a, **k: started.append(1) or real(*a, **k))
    monkeypatch.setattr(diagnostics, "cores", lambda: 1)
    one = diagnostics.diagnose(x, t, sigma_ref=0.005).to_dict()
    assert started == []  # no worker thread at all
    assert one == two


def test_run_keeps_order_and_uses_threads_only_with_cores(monkeypatch):
    import threading

    main = threading.get_ident()
    for n, expect_other in ((1, False), (2, True)):
        monkeypatch.setattr(_threads, "cores", lambda n=n: n)
        got = _threads.run([lambda i=i: (i, threading.get_ident()) for i in range(3)])
        assert [i for i, _ in got] == [0, 1, 2]
        assert got[0][1] == main
        assert any(tid != main for _, tid in got[1:]) is expect_other
