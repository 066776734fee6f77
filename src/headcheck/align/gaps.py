"""THE gap rule: what counts as a gap in a stamped series, and the pieces it leaves.

A step between consecutive stamps longer than ``max_gap`` seconds is a gap. The default
threshold is :data:`GAP_PERIODS` median sampling periods (of the slower channel when two
channels are aligned). Gaps are never bridged: no pair, interpolation, rate window or
segment spans one. align, stream, the N-cornered hat and the figures all use this module.
"""

from __future__ import annotations

import numpy as np

from .. import kernels
from ..stats.steps import median_step, stamp_steps
from ._fast import BLOCK

__all__ = ["GAP_PERIODS", "median_period", "max_gap", "gap_intervals", "inside", "segments"]

#: A step longer than this many median sampling periods is a gap.
GAP_PERIODS = 3.0


def median_period(t, shift: float = 0.0) -> float:
    """Median step of the stamps t (s); NaN with fewer than two stamps: THE period of the gap
    rule, :func:`headcheck.stats.steps.median_step` (exactly ``np.median(np.diff(t - shift))``)."""
    return median_step(t, shift)


def max_gap(period_s: float, max_gap_s: float | None = None) -> float:
    """The gap threshold (s): ``max_gap_s`` if given, else GAP_PERIODS x ``period_s``.

    Examples
    --------
    >>> max_gap(0.1), max_gap(0.1, 2.0)
    (0.30000000000000004, 2.0)
    """
    return GAP_PERIODS * float(period_s) if max_gap_s is None else float(max_gap_s)


def gap_intervals(t, max_gap: float, shift: float = 0.0):
    """Gaps of the stamps t: arrays (start_s, end_s, index_before) of steps longer than max_gap.

    ``shift``: the stamps are ``t - shift`` (subtracted block by block; no shifted copy).

    Examples
    --------
    >>> gs, ge, i = gap_intervals(np.array([0.0, 1.0, 5.0, 6.0]), 3.0)
    >>> gs.tolist(), ge.tolist(), i.tolist()
    ([1.0], [5.0], [1])
    """
    t = np.asarray(t)
    K = kernels.get(t.size)
    if shift != 0.0 and (t.ndim != 1 or t.dtype != np.float64):
        t, shift = t - shift, 0.0
    if K is not None and t.ndim == 1 and t.dtype == np.float64 and t.size > 1 and shift == 0.0:
        i = K.gap_steps(t, float(max_gap))
    elif t.ndim != 1 or (t.size <= BLOCK and shift == 0.0):
        i = np.flatnonzero(np.diff(t) > max_gap)
    else:
        n1 = t.size - 1
        d = np.empty(min(BLOCK, max(n1, 0)))
        parts = [np.zeros(0, dtype=np.int64)]
        for a in range(0, n1, BLOCK):
            b = min(a + BLOCK, n1)
            parts.append(np.flatnonzero(stamp_steps(t, a, b, shift, out=d[:b - a]) > max_gap) + a)
        i = np.concatenate(parts)
    if shift != 0.0:
        return t[i] - shift, t[i + 1] - shift, i
    return t[i], t[i + 1], i


def inside(t, gs, ge):
    """Mask of the times t strictly inside any gap (gs, ge) (disjoint, sorted intervals)."""
    t = np.asarray(t)
    if gs.size == 0:
        return np.zeros(t.shape, dtype=bool)
    k = np.searchsorted(gs, t, side="left") - 1
    ok = k >= 0
    kk = np.maximum(k, 0)
    return ok & (t > gs[kk]) & (t < ge[kk])


def segments(t, max_gap: float, gap_lists=()) -> list:
    """[start, stop) index ranges of the pieces of t not separated by a gap.

    A piece ends where the step exceeds ``max_gap`` or where a gap of another series
    (``gap_lists``: (gs, ge) arrays, e.g. the two channels' own gaps) lies between two stamps.

    Examples
    --------
    >>> segments(np.array([0.0, 1.0, 2.0, 9.0, 10.0]), 3.0)
    [(0, 3), (3, 5)]
    """
    tp = np.asarray(t)
    n = tp.size
    if n == 0:
        return []
    K = kernels.get(n)
    if K is not None and len(gap_lists) <= 2:
        e = np.zeros(0)
        gl = [(np.asarray(gs, dtype=float), np.asarray(ge, dtype=float)) for gs, ge in gap_lists] + [(e, e)] * 2
        ok, cut = K.segment_cuts(np.asarray(tp, dtype=float), float(max_gap), *gl[0], *gl[1])
        if ok:
            edges = np.concatenate([[0], cut, [n]])
            return [(int(edges[i]), int(edges[i + 1])) for i in range(edges.size - 1)]
    cuts = [np.zeros(0, dtype=np.int64)]
    for c in range(0, n - 1, BLOCK):  # blocks of the steps tp[i] -> tp[i+1], i in [c, d)
        d = min(c + BLOCK, n - 1)
        brk = (tp[c + 1:d + 1] - tp[c:d]) > max_gap
        for gs, ge in gap_lists:
            if gs.size:
                a = np.searchsorted(gs, tp[c + 1:d + 1], side="left")
                b = np.searchsorted(ge, tp[c:d], side="right")
                brk |= a > b
        cuts.append(np.flatnonzero(brk) + (c + 1))
    cut = np.concatenate(cuts)
    edges = np.concatenate([[0], cut, [n]])
    return [(int(edges[i]), int(edges[i + 1])) for i in range(edges.size - 1)]
