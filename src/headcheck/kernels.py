"""Compiled loops (numba) for the hot paths of align and the fixed-layout readers.

Each kernel is a single pass that reproduces, bit for bit where the tests say so, a numpy
formulation kept beside its caller in :mod:`headcheck.align` or :mod:`headcheck.readers`; that
numpy code runs instead when numba cannot be imported or ``HEADCHECK_JIT=0`` is set, and the
tests compare the two paths. Kernels are compiled on first use and cached on disk
(``cache=True``), so only the first run on a machine pays the compilation.

Nothing here is public API: :func:`get` returns the module of compiled kernels, or None.
"""

from __future__ import annotations

import os

_STATE: dict = {}


def enabled() -> bool:
    """False when ``HEADCHECK_JIT`` is set to 0/false/no/off."""
    return os.environ.get("HEADCHECK_JIT", "1").strip().lower() not in ("0", "false", "no", "off")


def get():
    """The compiled kernels (module :mod:`headcheck._jit`), or None (numba absent or disabled)."""
    if not enabled():
        return None
    if "mod" not in _STATE:
        try:
            from . import _jit
        except ImportError:  # numba missing or broken: the numpy paths are exact and complete
            _jit = None
        _STATE["mod"] = _jit
    return _STATE["mod"]


def split_rows(kernel, n, *args, min_rows=1 << 16):
    """Run ``kernel(*args[:2], r0, r1, *args[2:])`` over row ranges covering [0, n) on up to
    two threads (the kernels release the GIL); True if every part returned True."""
    parts = min(2, os.cpu_count() or 1) if n >= 2 * min_rows else 1
    if parts == 1:
        return bool(kernel(*args[:2], 0, n, *args[2:]))
    from concurrent.futures import ThreadPoolExecutor

    edges = [n * k // parts for k in range(parts + 1)]
    with ThreadPoolExecutor(parts) as ex:
        futs = [ex.submit(kernel, *args[:2], edges[k], edges[k + 1], *args[2:]) for k in range(parts)]
        return all(bool(f.result()) for f in futs)
