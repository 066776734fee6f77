"""THE pairing rule: nearest sample, each faster sample used at most once, closer claimant wins.

Each sample of the slower channel is paired with the nearest sample of the faster one (the
right neighbour only if strictly closer) if their stamps differ by at most ``tol``. A faster
sample claimed by several slower ones goes to the closest claimant (ties: the earliest); the
others stay unpaired. :func:`nearest` is the rule; its compiled twin is ``_jit.nearest``
(tests/test_kernels.py compares them). Everything else here assembles pairs from its picks.

Status codes of a slower sample: 0 used, 1 outside the overlap, 2 inside a gap of the other
channel, 3 unpaired (:data:`STATUS` names them).
"""

from __future__ import annotations

import numpy as np

from .. import kernels
from ..angles import wrap180, wrap360
from . import gaps as _gaps
from ._fast import BLOCK, PAIR_BLOCK, is_sorted, search_sorted, wrap180_owned

__all__ = ["DEFAULT_TOL_FRACTION", "STATUS", "tolerance", "nearest", "nearest_blocks", "nearest_distance", "bracket",
           "pair_samples", "mark_in_gap", "count_status", "faster_status", "faster_counts"]

#: Default pairing tolerance, in median periods of the faster channel ("the nearest sample"
#: whenever the faster channel is continuous).
DEFAULT_TOL_FRACTION = 0.5

#: Names of the status codes other than 0 (used), as counted in ``rejected``.
STATUS = {1: "outside_overlap", 2: "in_gap", 3: "unpaired"}

_INT32_MAX = (1 << 31) - 1


def tolerance(period_fast: float, tolerance_s: float | None = None) -> float:
    """The pairing tolerance (s): ``tolerance_s`` if given, else DEFAULT_TOL_FRACTION x the
    faster channel's median period."""
    return DEFAULT_TOL_FRACTION * float(period_fast) if tolerance_s is None else float(tolerance_s)


def nearest(ts, tf, tol, taken=None):
    """THE pairing rule: index of the faster sample paired with each slower stamp, or -1.

    Parameters
    ----------
    ts, tf : ndarray
        Slower and faster stamps (s), tf increasing.
    tol : float
        Largest stamp difference of a pair (s).
    taken : ndarray of bool, optional
        Faster samples already used (e.g. by an earlier chunk): they cannot be claimed.

    Returns
    -------
    pick : ndarray of int
        Faster index per slower stamp (-1: none within tol, taken, or lost to a closer claimant).
    dist : ndarray or None
        |ts - tf[nearest]| per slower stamp (numpy path), None when the kernel decided.

    Examples
    --------
    >>> nearest(np.array([0.0, 0.4, 2.0]), np.array([0.1, 1.9]), 0.5)[0].tolist()
    [0, -1, 1]
    """
    n = ts.size
    ity = np.int32 if tf.size < _INT32_MAX else np.int64  # indices: half the memory
    K = kernels.get(n + tf.size)
    if K is not None and n and tf.size:
        out = np.empty(n, dtype=np.int64)
        tk = taken if taken is not None else np.zeros(1, dtype=bool)
        if K.nearest(np.asarray(ts, dtype=float), np.asarray(tf, dtype=float), float(tol), tk,
                     taken is not None, out):
            return out, None
    out = np.full(n, -1, dtype=ity)
    if tf.size == 0 or n == 0:
        return out, np.zeros(n)
    if taken is None and is_sorted(ts) and is_sorted(tf):
        dist = np.empty(n)
        for a, b, _pick, d, win, wpick in nearest_blocks(ts, tf, tol):
            dist[a:b] = d
            out[win] = wpick
        return out, dist
    pick, dist = _nearest_candidates(ts, tf, ity)
    ok = dist <= tol
    if taken is not None:
        ok &= ~taken[pick]
    cand = np.flatnonzero(ok)
    if cand.size:
        win = _closest_claimants(cand, pick[cand], dist)
        out[win] = pick[win]
    return out, dist


def nearest_blocks(ts, tf, tol, shift=0.0, shift_slow=0.0):
    """:func:`nearest` on sorted stamps (:func:`~._fast.is_sorted`), block by block.

    The faster stamps are ``tf - shift``, the slower ``ts - shift_slow`` (element by element;
    no shifted copy). Yields, for
    consecutive blocks [a, b) of the slower stamps, ``(a, b, pick, dist, win, wpick)``: the
    nearest faster index and its distance for each slower stamp of the block (before the
    tolerance and the claimant rule), and the slower indices that won their faster sample
    (increasing, over all blocks each exactly once) with the sample won. Sorted stamps make the
    picks non-decreasing, so the claimants of a faster sample are consecutive candidates; the
    last run of a block is held back and decided with the next block.
    """
    ns, nf = ts.size, tf.size
    ity = np.int32 if max(ns, nf) < _INT32_MAX else np.int64
    held = (np.zeros(0, dtype=np.int64), np.zeros(0, dtype=ity), np.zeros(0))
    for a in range(0, ns, PAIR_BLOCK):
        b = min(a + PAIR_BLOCK, ns)
        x = ts[a:b] - shift_slow if shift_slow != 0.0 else ts[a:b]
        r, (vl, vr) = search_sorted(tf, x, "left", shift, values=True)
        dl = np.subtract(x, vl, out=vl)   # |ts - tf[clip(j - 1)]| (in place: fewer temporaries)
        np.abs(dl, out=dl)
        dr = np.subtract(vr, x, out=vr)   # |tf[clip(j)] - ts|
        np.abs(dr, out=dr)
        # clip(j) where strictly closer, else clip(j - 1); at either end both are one sample
        pick = r
        pick += dr < dl
        pick -= 1
        np.clip(pick, 0, nf - 1, out=pick)
        dist = np.minimum(dl, dr, out=dl)
        within = dist <= tol
        if bool(within.all()):
            c = None
            C, P, D = np.arange(a, b), pick, dist
        else:
            c = np.flatnonzero(within)
            C, P, D = c + a, pick[c], dist[c]
        if held[0].size:
            C, P, D = (np.concatenate([h, v]) for h, v in zip(held, (C, P, D)))
        cut = C.size
        if b < ns and C.size:  # the last run may continue in the next block
            cut = int(np.searchsorted(P, P[-1], side="left"))
        held = (C[cut:], P[cut:], D[cut:])
        C, P, D = C[:cut], P[:cut], D[:cut]
        if C.size > 1 and not bool((P[1:] > P[:-1]).all()):  # claimants sharing a sample
            w = _closest_claimants(np.arange(C.size), P, D)
            yield a, b, pick, dist, C[w], P[w]
        else:  # each candidate alone on its faster sample: all win
            yield a, b, pick, dist, C, P


def faster_counts(tf, used, lo, hi, gs_slow, ge_slow, shift=0.0) -> tuple:
    """Samples used and ``count_status(faster_status(...))`` of the faster channel, the rule of
    :func:`faster_status` applied block by block (no full-size status array); the stamps are
    ``tf - shift``.

    Returns
    -------
    n_used : int
    counts : dict
        {reason: count}, zeros left out, in the order of :data:`STATUS`.
    """
    n_used, c = 0, {}
    for a in range(0, tf.size, PAIR_BLOCK):
        t = tf[a:a + PAIR_BLOCK]
        if shift != 0.0:
            t = t - shift
        u = used[a:a + PAIR_BLOCK]
        nu = int(np.count_nonzero(u))
        n_used += nu
        if t.size:
            t0, t1 = t.min(), t.max()  # NaN: False below
            if lo <= t0 and t1 <= hi and not bool(np.any((gs_slow < t1) & (ge_slow > t0))):
                # the block lies in [lo, hi] and no gap overlaps it: faster_status gives
                # 3 (unpaired) to every sample not used
                if t.size > nu:
                    c[STATUS[3]] = c.get(STATUS[3], 0) + t.size - nu
                continue
        for name, k in count_status(faster_status(t, u, lo, hi, gs_slow, ge_slow)).items():
            c[name] = c.get(name, 0) + k
    return n_used, {name: c[name] for name in STATUS.values() if c.get(name)}


def nearest_distance(ts, tf):
    """|ts - tf[j]| for the nearest faster sample j of each slower stamp (before the tolerance
    and the claimant rule): tells "no sample within tol" from "taken by a closer claimant"."""
    if tf.size == 0:
        return np.full(ts.size, np.inf)
    return _nearest_candidates(ts, tf, np.int64)[1]


def _nearest_candidates(ts, tf, ity):
    """Nearest faster index (the right one only if strictly closer) and its distance, in blocks."""
    n = ts.size
    pick = np.empty(n, dtype=ity)
    dist = np.empty(n)
    for a in range(0, n, BLOCK):
        tsb = ts[a:a + BLOCK]
        j = np.searchsorted(tf, tsb)
        jl = np.clip(j - 1, 0, tf.size - 1)
        jr = np.clip(j, 0, tf.size - 1)
        dl = np.abs(tsb - tf[jl])
        dr = np.abs(tf[jr] - tsb)
        pick[a:a + tsb.size] = np.where(dr < dl, jr, jl)
        dist[a:a + tsb.size] = np.minimum(dl, dr)
    return pick, dist


def _closest_claimants(cand, pj, dist):
    """The candidates that win their faster sample: the closest claimant, ties the earliest."""
    if np.any(pj[1:] < pj[:-1]):
        order = np.lexsort((cand, dist[cand], pj))
        pj_o = pj[order]
        first = np.ones(order.size, dtype=bool)
        first[1:] = pj_o[1:] != pj_o[:-1]
        return cand[order[first]]
    # ts sorted: claimants of one faster sample are neighbours; resolve only those
    same = pj[1:] == pj[:-1]
    if not same.any():
        return cand
    inrun = np.zeros(cand.size, dtype=bool)
    inrun[1:] |= same
    inrun[:-1] |= same
    sub = np.flatnonzero(inrun)
    cs, ps = cand[sub], pj[sub]
    order = np.lexsort((cs, dist[cs], ps))
    pj_o = ps[order]
    first = np.ones(order.size, dtype=bool)
    first[1:] = pj_o[1:] != pj_o[:-1]
    keep = ~inrun
    keep[sub[order[first]]] = True
    return cand[keep]


def bracket(ts, tf, max_gap):
    """Interpolation brackets: left index j (tf[j] <= ts <= tf[j+1], step <= max_gap) or -1,
    the fraction f in [0, 1], and the mask of stamps whose bracket spans a gap."""
    n = ts.size
    if tf.size < 2:
        return np.full(n, -1, dtype=np.int64), np.zeros(n), np.zeros(n, dtype=bool)
    j = np.searchsorted(tf, ts, side="right") - 1
    inr = (j >= 0) & (ts <= tf[-1])
    j = np.clip(j, 0, tf.size - 2)
    step = tf[j + 1] - tf[j]
    spans_gap = inr & (step > max_gap)
    ok = inr & ~spans_gap
    f = np.where(ok, (ts - tf[j]) / np.where(step > 0, step, 1.0), 0.0)
    f = np.clip(f, 0.0, 1.0)
    return np.where(ok, j, -1), f, spans_gap


def mark_in_gap(status, t, gs, ge, shift=0.0):
    """Status 3 (unpaired) -> 2 (in_gap) where t (- shift) lies strictly inside a gap of the
    other channel."""
    if gs.size:
        i3 = np.flatnonzero(status == 3)
        t3 = t[i3] - shift if shift != 0.0 else t[i3]
        status[i3[_gaps.inside(t3, gs, ge)]] = 2


def count_status(status) -> dict:
    """{reason: count} of the status codes other than 0 (used), zeros left out."""
    c = {name: int(np.count_nonzero(status == code)) for code, name in STATUS.items()}
    return {name: v for name, v in c.items() if v}


def faster_status(tf, used, lo, hi, gs_slow, ge_slow):
    """Status codes of the faster channel's samples: used (0), else outside [lo, hi] (1), else
    inside a gap of the slower channel (2), else unpaired (3)."""
    st = np.full(tf.size, 3, dtype=np.int8)
    st[(tf < lo) | (tf > hi)] = 1
    if gs_slow.size:
        st[(st == 3) & _gaps.inside(tf, gs_slow, ge_slow)] = 2
    st[used] = 0
    return st


def pair_samples(ts, hs, tf, hf, *, slow_is_tested, tol, max_gap, interpolate, lo, hi,
                 taken_f=None, gaps_f=None):
    """Pair slower samples (ts, hs) with faster ones (tf, hf) by :func:`nearest` (or bracket
    them for interpolation).

    Returns a dict with: sel (indices of the paired slower samples), jf (faster index: nearest,
    or left bracket), x (tested - reference, wrapped), tp (pair time), h_ref, dt (t_tested -
    t_ref), wfactor and ff (interpolation only), used_f (faster samples used), status_s
    (codes of the slower samples), gaps_f ((gs, ge) of the faster channel; ``gaps_f`` if given).
    """
    ns, nf = ts.size, tf.size
    status = np.full(ns, 3, dtype=np.int8)
    outside = (ts < lo) | (ts > hi)
    status[outside] = 1
    gs_f, ge_f = (_gaps.gap_intervals(tf, max_gap)[:2] if gaps_f is None else gaps_f)
    used_f = np.zeros(nf, dtype=bool)
    if interpolate:
        j, f, spans = bracket(ts, tf, max_gap)
        ok = (j >= 0) & ~outside
        sel = np.flatnonzero(ok)
        jj = j[sel]
        ff = f[sel]
        hv = wrap360(hf[jj] + ff * wrap180(hf[jj + 1] - hf[jj]))
        used_f[jj] = True
        used_f[jj + 1] |= ff > 0
        wf = (1 - ff) ** 2 + ff ** 2
        dt = np.zeros(sel.size)
        status[(spans | _gaps.inside(ts, gs_f, ge_f)) & ~outside & ~ok] = 2
        status[sel] = 0
        hs_sel = hs[sel]
        if slow_is_tested:
            x, h_ref = wrap180_owned(np.subtract(hs_sel, hv)), hv
        else:
            x, h_ref = wrap180_owned(np.subtract(hv, hs_sel)), hs_sel
        return dict(sel=sel, jf=jj, x=np.asarray(x, dtype=float), tp=ts[sel], h_ref=np.asarray(h_ref, dtype=float),
                    dt=dt, wfactor=wf, ff=ff, used_f=used_f, status_s=status, gaps_f=(gs_f, ge_f))
    j, dist = nearest(ts, tf, tol, taken_f)
    K = kernels.get(ns + nf) if dist is None else None  # None: the pick came from the kernel
    if K is not None:
        sel, jf, x, tp, h_ref, dt = K.pair_arrays(ts, hs, tf, hf, j, lo, hi, bool(slow_is_tested), status, used_f)
        del j
        mark_in_gap(status, ts, gs_f, ge_f)
        return dict(sel=sel, jf=jf, x=x, tp=tp, h_ref=h_ref, dt=dt, wfactor=None, ff=None, used_f=used_f,
                    status_s=status, gaps_f=(gs_f, ge_f))
    del dist
    ok = (j >= 0) & ~outside
    sel = np.flatnonzero(ok)
    if sel.size and ns < _INT32_MAX:
        sel = sel.astype(np.int32)
    jf = j[sel]
    del j
    hv = hf[jf]
    used_f[jf] = True
    tf_j = tf[jf]
    dt = np.subtract(ts[sel], tf_j)  # slow - fast
    if not slow_is_tested:
        np.negative(dt, out=dt)  # tested (fast) - reference (slow)
    status[_gaps.inside(ts, gs_f, ge_f) & ~outside & ~ok] = 2
    hs_sel = hs[sel]
    status[sel] = 0
    if slow_is_tested:
        x = wrap180_owned(np.subtract(hs_sel, hv))
        h_ref = hv
        tp = ts[sel]
    else:
        x = wrap180_owned(np.subtract(hv, hs_sel))
        del hv
        h_ref = hs_sel
        tp = tf_j
    return dict(sel=sel, jf=jf, x=np.asarray(x, dtype=float), tp=tp, h_ref=np.asarray(h_ref, dtype=float),
                dt=dt, wfactor=None, ff=None, used_f=used_f, status_s=status, gaps_f=(gs_f, ge_f))
