"""THE median step of a series of stamps (a log's sampling period; the gap rule's unit).

:func:`median_step` is exactly ``np.median(np.diff(t - shift))``, computed without the sorted
copy of the steps where it can: a selection kernel on large arrays (headcheck.kernels), and on
regular stamps a counting check (the middle step of a sample of the steps, confirmed by exact
counts over all steps). The readers (``HeadingLog.median_period``) and the gap rule
(``align.gaps.median_period``) both use it.
"""

from __future__ import annotations

import numpy as np

from .. import kernels

__all__ = ["median_step", "median_step_and_range", "stamp_steps", "BLOCK"]

#: Steps handled per block by the counting check and :func:`stamp_steps`' callers (in cache).
BLOCK = 1 << 18

#: Series longer than this try the counting median of their steps first.
COUNT_MEDIAN_MIN = 4096


def median_step(t, shift: float = 0.0) -> float:
    """Median step of the stamps t (s); NaN with fewer than two stamps.

    Exactly ``np.median(np.diff(t - shift))`` (a selection kernel on large arrays; a counting
    check on regular stamps; ``shift`` is subtracted block by block, no shifted copy).

    Examples
    --------
    >>> median_step(np.array([0.0, 0.1, 0.2, 0.5, 0.6]))
    0.1
    """
    if len(t) <= 1:
        return float("nan")
    K = kernels.get(len(t))
    if K is not None and isinstance(t, np.ndarray) and t.dtype == np.float64 and t.ndim == 1 and shift == 0.0:
        ok, v = K.median_step(t)
        if ok:
            return float(v)
    if isinstance(t, np.ndarray) and t.dtype == np.float64 and t.ndim == 1 and t.size > COUNT_MEDIAN_MIN:
        v = _median_step_by_count(t, float(shift))
        if v is not None:
            return v
    if shift != 0.0:
        t = np.asarray(t) - shift
    # overwrite_input: the same partition and value, without a second copy of the steps
    return float(np.median(np.diff(t), overwrite_input=True))


def median_step_and_range(t) -> tuple[float, float, float]:
    """(median_step(t), smallest step, largest step) of stamps t (>= 2), the median as
    :func:`median_step` finds it; on regular stamps from the same pass over the steps as the
    counting check. The extremes are NaN-propagating (np.min / np.max).

    Examples
    --------
    >>> median_step_and_range(np.array([0.0, 0.5, 1.0, 2.0, 2.5]))
    (0.5, 0.5, 1.0)
    """
    t = np.asarray(t, dtype=float)
    if t.size < 2:
        raise ValueError("median_step_and_range needs at least two stamps")
    K = kernels.get(t.size)
    if K is None and t.ndim == 1 and t.size > COUNT_MEDIAN_MIN:
        ext: list = []
        v = _median_step_by_count(t, 0.0, ext)
        if v is not None:
            return v, float(np.min([e[0] for e in ext])), float(np.max([e[1] for e in ext]))
    if K is not None:  # the kernel's selection; the extremes block by block, without a diff array
        n1 = t.size - 1
        buf = np.empty(min(BLOCK, n1))
        lo = hi = None
        for a in range(0, n1, BLOCK):
            st = stamp_steps(t, a, min(a + BLOCK, n1), 0.0, out=buf[:min(BLOCK, n1 - a)])
            lo = st.min() if lo is None else np.minimum(lo, st.min())  # (NaN-propagating, as np.min)
            hi = st.max() if hi is None else np.maximum(hi, st.max())
        return median_step(t), float(lo), float(hi)
    d = np.diff(t)
    lo, hi = float(d.min()), float(d.max())
    return float(np.median(d, overwrite_input=True)), lo, hi  # (median_step's last resort)


def stamp_steps(t, a, b, shift, out=None):
    """(t[a+1:b+1] - shift) - (t[a:b] - shift), i.e. np.diff(t - shift)[a:b]."""
    if shift == 0.0:
        return np.subtract(t[a + 1:b + 1], t[a:b], out=out)
    return np.subtract(t[a + 1:b + 1] - shift, t[a:b] - shift, out=out)


def _median_step_by_count(t, shift=0.0, extremes=None):
    """``np.median(np.diff(t))`` when a candidate proves to be it, else None.

    The candidate is the middle step of a strided sample of the steps; it is the median if, by
    exact counts over all steps (in blocks), both middle ranks hold it (then numpy's mean of the
    two middle values is the candidate itself). Regular stamps take a few distinct steps, so
    the candidate nearly always holds; irregular ones fall back to numpy's partition. A list
    ``extremes`` receives each block's (smallest, largest) step, when all blocks are counted."""
    n1 = t.size - 1
    stride = max(1, n1 // 2048)
    i = np.arange(0, n1, stride)
    ds = (t[i + 1] - shift) - (t[i] - shift)
    m0 = float(np.partition(ds, ds.size // 2)[ds.size // 2])
    if not np.isfinite(m0):
        return None
    lt = le = gt = 0
    d = np.empty(min(BLOCK, n1))
    m = np.empty(d.size, dtype=bool)
    for a in range(0, n1, BLOCK):
        b = min(a + BLOCK, n1)
        dd, mm = d[:b - a], m[:b - a]
        stamp_steps(t, a, b, shift, out=dd)
        if extremes is not None:
            extremes.append((dd.min(), dd.max()))
        lt += int(np.count_nonzero(np.less(dd, m0, out=mm)))
        le += int(np.count_nonzero(np.less_equal(dd, m0, out=mm)))
        gt += int(np.count_nonzero(np.greater(dd, m0, out=mm)))
    if le + gt != n1:  # a NaN step: numpy's median is NaN
        return None
    ranks = (n1 // 2,) if n1 % 2 else (n1 // 2 - 1, n1 // 2)
    return m0 if all(lt <= k < le for k in ranks) else None
