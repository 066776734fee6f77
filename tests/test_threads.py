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


def test_one_blas_thread_before_numpy_keeps_the_users_count():
    """The command line sets one BLAS thread before numpy loads, where the user has set none."""
    import subprocess
    import sys as _sys

    code = ("import os, sys, contextlib, io\n"
            "from headcheck.cli import main\n"
            "with contextlib.redirect_stdout(io.StringIO()):\n"
            "    main(['risk', '--n', '50', '--k', '2', '--mu', '1.2'])\n"
            "print(os.environ['OPENBLAS_NUM_THREADS'], os.environ['MKL_NUM_THREADS'], 'numpy' in sys.modules)")
    env = {k: v for k, v in os.environ.items() if k not in _threads.BLAS_ENV}
    out = subprocess.run([_sys.executable, "-c", code], capture_output=True, text=True, check=True, env=env)
    assert out.stdout.split() == ["1", "1", "True"]
    env["OPENBLAS_NUM_THREADS"] = "2"
    out = subprocess.run([_sys.executable, "-c", code], capture_output=True, text=True, check=True, env=env)
    assert out.stdout.split() == ["2", "1", "True"]


def test_one_blas_thread_does_nothing_once_numpy_is_loaded():
    import numpy  # noqa: F401  (loaded: a BLAS count set now would change nothing)

    environ = {}
    assert _threads.one_blas_thread(environ) == [] and environ == {}


def test_run_ranges_cover_the_range_evenly_and_in_order():
    from hypothesis import given, settings, strategies as st

    @settings(max_examples=200, deadline=None)
    @given(st.integers(0, 10**7), st.integers(1, 8))
    def check(n, parts):
        got = _threads.run_ranges(lambda a, b: (a, b), n, parts)
        assert len(got) == parts and got[0][0] == 0 and got[-1][1] == n
        assert all(b0 == a1 for (_, b0), (a1, _) in zip(got[:-1], got[1:]))
        sizes = [b - a for a, b in got]
        assert max(sizes) - min(sizes) <= 1

    check()
