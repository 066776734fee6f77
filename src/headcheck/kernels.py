"""Compiled loops (numba) for the hot paths of align and the fixed-layout readers.

Each kernel is a single pass that reproduces, bit for bit where the tests say so, a numpy
formulation kept beside its caller in :mod:`headcheck.align` or :mod:`headcheck.readers`; that
numpy code runs instead when numba cannot be imported or ``HEADCHECK_JIT=0`` is set, and the
tests compare the two paths. Kernels are compiled on first use and cached on disk
(``cache=True``), so only the first run on a machine pays the compilation.

Nothing here is public API: :func:`get` returns the module of compiled kernels, or None.
``HEADCHECK_JIT=0`` turns them off, ``HEADCHECK_JIT=always`` uses them at any array size.
"""

from __future__ import annotations

import os

_STATE: dict = {}


#: Arrays shorter than this stay with numpy: there the kernels would not repay the ~0.5 s that
#: importing numba and loading the cached kernels costs a process.
MIN_SIZE = 200_000


def mode() -> str:
    """``HEADCHECK_JIT``: "0" (off; also false/no/off), "always" (any size), else "auto"."""
    v = os.environ.get("HEADCHECK_JIT", "auto").strip().lower()
    if v in ("0", "false", "no", "off"):
        return "off"
    return "always" if v == "always" else "auto"


def get(size: int | None = None):
    """The compiled kernels (module :mod:`headcheck._jit`), or None: numba absent, disabled,
    or (in "auto" mode) ``size`` below :data:`MIN_SIZE`."""
    m = mode()
    if m == "off" or (m == "auto" and size is not None and size < MIN_SIZE):
        return None
    if "mod" not in _STATE:
        try:
            from . import _jit
        except Exception:  # noqa: BLE001 - numba missing, broken, or no cache locator: the
            _jit = None    # numpy paths are exact and complete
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


def release_free_memory() -> None:
    """Hand the C heap's free pages back to the OS (glibc ``malloc_trim``; elsewhere a no-op).

    The readers and the pairing free many arrays of a few MB (below glibc's mmap threshold),
    which glibc keeps in its arenas (up to 64 MB per arena, more with worker threads): the
    process would carry that into the next step's peak. Nothing is moved or changed; the
    same call is what dask's workers make for the same reason."""
    fn = _STATE.get("trim", False)
    if fn is False:
        fn = None
        if os.name == "posix":
            try:
                import ctypes

                fn = ctypes.CDLL("libc.so.6").malloc_trim
            except (OSError, AttributeError):
                fn = None
        _STATE["trim"] = fn
    if fn is not None:
        fn(0)
