"""Compiled loops (numba) for the hot paths of align and the fixed-layout readers.

Each kernel is a single pass that reproduces, bit for bit where the tests say so, a numpy
formulation kept beside its caller in :mod:`headcheck.align` or :mod:`headcheck.readers`; that
numpy code runs instead when numba cannot be imported or ``HEADCHECK_JIT=0`` is set, and the
tests compare the two paths. Kernels are compiled on first use and cached on disk
(``cache=True``), so only the first run on a machine pays the compilation.

When the kernels run (``HEADCHECK_JIT=auto``, the default): for arrays of at least
:data:`MIN_SIZE` elements when the compiled cache exists (then they pay for the ~0.4 s and
~110 MB that importing numba costs a process), and without a cache only from :data:`COLD_MIN_SIZE`
elements, where compiling them once (:data:`COLD_COMPILE_S`, measured) costs less than the
numpy path loses; below that the numpy path runs and nothing stalls. ``HEADCHECK_JIT=0``
turns them off, ``HEADCHECK_JIT=always`` uses them at any array size (compiling if needed).

Public hooks for a front end: :func:`will_compile` (would this size make the first run
compile?), :func:`set_notifier` (called once, before compiling starts, e.g. to tell a TTY
user) and :func:`compile_all` (compile every kernel now, e.g. at install time). Everything
else here is for headcheck's own modules.
"""

from __future__ import annotations

import os

from ._threads import cores, run_ranges

__all__ = ["MIN_SIZE", "COLD_MIN_SIZE", "COLD_COMPILE_S", "mode", "get", "cached", "will_compile",
           "set_notifier", "compile_all", "split_rows", "release_free_memory", "TRIM_MIN_SAMPLES"]

_STATE: dict = {}


#: Arrays smaller than this stay with numpy even when the compiled cache exists. Importing numba
#: and loading the cached kernels costs a process ~0.35-0.5 s and ~110 MB of RSS, and the numpy
#: paths are now as fast on whole jobs (bench/bench_scaling.py, 2 cores): 1 h pair 1.53 s / 210 MB
#: with kernels against 1.16 s / 100 MB without; 120 h in memory (6.5 e7 samples) 9.22 s /
#: 2462 MB against 8.53 s / 2040 MB; 120 h streamed 18.6 s / 303 MB against 19.8 s / 173 MB.
#: So "auto" uses them only from 10^8 samples (~280 h at 100 Hz, beyond what was measured);
#: ``HEADCHECK_JIT=always`` uses them at any size. numba is an optional extra (``pip install
#: headcheck[jit]``); the tests install it to compare both paths.
MIN_SIZE = 100_000_000

#: Without a compiled cache the kernels are compiled only for arrays at least this long. Measured
#: (bench/bench_stream.py --cold, 2 busy cores): compiling every core kernel costs COLD_COMPILE_S
#: once, while warm kernels save ~0.34 s per align() of 4.3 M samples (numpy 0.56 s, kernels
#: 0.21 s, plus ~0.4 s to import numba): compiling inside a run pays only beyond ~10^8 samples,
#: so a first run stays with numpy and never stalls; :func:`compile_all` (or
#: HEADCHECK_JIT=always) builds the cache once, after which MIN_SIZE applies.
COLD_MIN_SIZE = 100_000_000

#: Measured one-time compilation of every core kernel (s; 10.7-11.3 s on 2 busy cores).
COLD_COMPILE_S = 11.0

#: The kernels whose compiled cache makes a process "warm" (those align() and stream use).
CORE_KERNELS = ("unwrap360", "wrap180_inplace", "median_step", "nearest", "pair_arrays", "pair_fused",
                "status_counts", "segment_cuts", "gap_steps", "is_uniform", "interp_sorted", "central_moments",
                "strictly_increasing")


def mode() -> str:
    """``HEADCHECK_JIT``: "0" (off; also false/no/off), "always" (any size), else "auto"."""
    v = os.environ.get("HEADCHECK_JIT", "auto").strip().lower()
    if v in ("0", "false", "no", "off"):
        return "off"
    return "always" if v == "always" else "auto"


def set_notifier(fn) -> None:
    """Register ``fn(message: str)``, called once per process just before kernels are compiled
    (a first run on a machine); None removes it. The library itself prints nothing."""
    _STATE["notify"] = fn


def _cache_files_exist() -> bool:
    """Cheap check without importing numba: cache index files of _jit in numba's locations."""
    from pathlib import Path

    dirs = [Path(__file__).resolve().parent / "__pycache__"]
    if os.environ.get("NUMBA_CACHE_DIR"):
        base = Path(os.environ["NUMBA_CACHE_DIR"])
        dirs = [base] + [d for d in base.rglob("__pycache__")] + list(base.rglob("headcheck*"))
        dirs = [d for d in dirs if d.is_dir()]
    return any(any(d.glob("_jit.*.nbi")) for d in dirs if d.is_dir())


def cached() -> bool:
    """True if the compiled cache of every core kernel exists and matches the source."""
    if _STATE.get("cached"):
        return True
    if mode() == "off" or not _cache_files_exist():
        return False
    mod = _load()
    if mod is None:
        return False
    ok = True
    for name in CORE_KERNELS:
        disp = getattr(mod, name, None)
        try:
            ok &= bool(disp._cache._cache_file._load_index())  # numba's own stamp check
        except Exception:  # noqa: BLE001 - another numba layout: trust the files
            pass
        if not ok:
            break
    _STATE["cached"] = ok
    return ok


def will_compile(size: int | None = None) -> bool:
    """Would a call on arrays of ``size`` elements compile kernels first (no cache yet)?"""
    m = mode()
    if m == "off":
        return False
    if m == "auto" and (size is None or size < COLD_MIN_SIZE):
        return False
    return not cached() and _load() is not None


def _load():
    if "mod" not in _STATE:
        try:
            from . import _jit
        except Exception:  # noqa: BLE001 - numba missing, broken, or no cache locator: the
            _jit = None    # numpy paths are exact and complete
        _STATE["mod"] = _jit
    return _STATE["mod"]


def _notify_compile():
    if _STATE.get("notified"):
        return
    _STATE["notified"] = True
    fn = _STATE.get("notify")
    if fn is not None:
        fn(f"compiling headcheck's kernels (once per machine, about {COLD_COMPILE_S:.0f} s)")


def get(size: int | None = None):
    """The compiled kernels (module :mod:`headcheck._jit`) for arrays of ``size`` elements, or
    None: numba absent, disabled, or (in "auto" mode) ``size`` below :data:`MIN_SIZE`, or
    below :data:`COLD_MIN_SIZE` while the cache is not complete. Deciding to compile compiles
    every core kernel at once (:func:`compile_all`, notified). ``size=None``: the module as
    is (no size policy)."""
    m = mode()
    if size is None:  # the module itself (tests, warm-up): no size policy
        return None if m == "off" else _load()
    if m == "off" or (m == "auto" and size < MIN_SIZE):
        return None
    if not _STATE.get("cached") and not cached():
        if m == "auto" and size < COLD_MIN_SIZE:
            return None
        if _load() is None:
            return None
        compile_all()  # all at once (notified): the next process finds a complete cache
    return _load()


def compile_all() -> bool:
    """Compile (or load) every core kernel now on tiny inputs, notifying first if compiling;
    True if the kernels are available. E.g. ``python -c "import headcheck.kernels as k;
    k.compile_all()"`` after installing, so that no later run compiles."""
    import numpy as np

    mod = _load()
    if mod is None:
        return False
    if not cached():
        _notify_compile()
    t = np.arange(20000, dtype=float) * 0.01
    h = np.mod(t * 7.0, 360.0)
    b = np.zeros(t.size, dtype=bool)
    i8 = np.zeros(t.size, dtype=np.int64)
    mod.unwrap360(h)
    mod.wrap180_inplace(h.copy())
    mod.median_step(t)
    mod.nearest(t, t, 0.005, np.zeros(1, dtype=bool), False, i8)
    mod.nearest(t, t, 0.005, b, True, i8)
    st = np.empty(t.size, dtype=np.int8)
    mod.pair_arrays(t, h, t, h, i8, 0.0, 1e9, True, st, b.copy())
    x = np.empty(t.size)
    mod.pair_fused(t, h, t, h, i8, 0.0, 1e9, True, t, h, True, 1, 1.0, np.zeros(0, dtype=np.int64), 0.01, True,
                   st, b.copy(), x, x.copy(), x.copy())
    e = np.zeros(0)
    mod.status_counts(t, b, 0.0, 1e9, e, e)
    mod.segment_cuts(t, 1.0, e, e, e, e)
    mod.gap_steps(t, 1.0)
    mod.is_uniform(t)
    mod.interp_sorted(t, t, h, True)
    mod.central_moments(h)
    mod.strictly_increasing(t)
    _STATE["cached"] = True
    return True


def split_rows(kernel, n, *args, min_rows=1 << 16):
    """Run ``kernel(*args[:2], r0, r1, *args[2:])`` over row ranges covering [0, n) on up to
    two threads (the kernels release the GIL); True if every part returned True."""
    parts = min(2, cores()) if n >= 2 * min_rows else 1
    return all(bool(r) for r in run_ranges(lambda a, b: kernel(*args[:2], a, b, *args[2:]), n, parts))


#: A step (a read, a pairing) over at least this many samples leaves tens of MB of freed buffers
#: in the C heap's arenas (the worker threads' among them): :func:`release_free_memory` hands them
#: back then (~1-2 ms; the 12 h NMEA pair's peak RSS 317-360 -> 264-321 MB); below, not worth a call.
TRIM_MIN_SAMPLES = 1_000_000


def release_free_memory(n_samples: int | None = None) -> bool:
    """Hand the C heap's free pages back to the OS (glibc ``malloc_trim``; elsewhere a no-op),
    after a step over ``n_samples`` samples (None: whatever the size); True if it did.

    The readers and the pairing free many arrays of a few MB (below glibc's mmap threshold),
    which glibc keeps in its arenas (up to 64 MB per arena, more with worker threads): the
    process would carry that into the next step's peak. Nothing is moved or changed; the
    same call is what dask's workers make for the same reason. Below :data:`TRIM_MIN_SAMPLES`
    nothing is done."""
    if n_samples is not None and n_samples < TRIM_MIN_SAMPLES:
        return False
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
    if fn is None:
        return False
    fn(0)
    return True
