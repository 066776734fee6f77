"""Exact numpy helpers of the align package (private): blocked unwrap and wrap of large arrays.

Each reproduces a plain numpy expression bit for bit with small temporaries; the numba twins
are in :mod:`headcheck._jit`. Public names for other packages: :func:`headcheck.align.rate.unwrap`.
"""

from __future__ import annotations

import bisect
import threading

import numpy as np

from .. import kernels
from ..angles import wrap180

#: Elements per block of the blocked numpy loops (temporaries of 2 MB per float array).
BLOCK = 1 << 18

#: Elements per block of the pairing pipeline (align's numpy path): small enough that its
#: few dozen temporaries per block stay in cache (0.5 MB per float array).
PAIR_BLOCK = 1 << 16

#: Jumps of an unwrap beyond which the correction is added block-wise instead of per jump.
_MAX_JUMP_LOOP = 4096


def unwrap_jumps(p):
    """The jumps of ``np.unwrap(p, period=360)``: (j, cs), the indices i of the steps
    p[i] -> p[i+1] that numpy corrects (NaN counts as a jump) and the running correction
    after each (blocked differences, no full-size temporary).

    :func:`unwrap_slice` and :func:`unwrap_take` rebuild any part of the unwrapped series from
    them, bit for bit."""
    p = np.asarray(p, dtype=float)
    n = p.size
    js, ds = [], []
    for a in range(0, n - 1, BLOCK):
        b = min(a + BLOCK, n - 1)
        dd = p[a + 1:b + 1] - p[a:b]  # == np.diff(p)[a:b]
        jj = np.flatnonzero(~(np.abs(dd) < 180.0))  # NaN counts as a jump, as in numpy
        if jj.size:
            js.append(jj + a)
            ds.append(dd[jj])
    if not js:
        return np.zeros(0, dtype=np.int64), np.zeros(0)
    j = np.concatenate(js)
    d = np.concatenate(ds)
    ddmod = np.mod(d - (-180.0), 360.0) + (-180.0)
    np.copyto(ddmod, 180.0, where=(ddmod == -180.0) & (d > 0))
    # numpy adds the running sum of a correction array that is zero off the jumps; adding
    # +0.0 changes no partial sum (no correction is -0.0), so the running sum is the cumsum
    # of the corrections at the jumps, constant in between
    return j, np.cumsum(ddmod - d)


def unwrap_slice(p, jumps, a, b):
    """``np.unwrap(p, period=360)[a:b]`` (same bits) from the jumps of p (:func:`unwrap_jumps`).

    Element i > 0 is p[i] + c with c the running correction after the last jump before i
    (+0.0 before the first jump); element 0 is p[0] itself."""
    j, cs = jumps
    a, b = max(int(a), 0), min(int(b), p.size)
    up = np.array(p[a:b], dtype=float)
    if b <= a:
        return up
    a1 = max(a, 1)  # element 0 is left as it is
    if j.size == 0:
        up[a1 - a:] += 0.0  # turns -0.0 into 0.0, as numpy's cumsum of zeros does
        return up
    k0 = int(np.searchsorted(j, a1 - 1, side="right"))  # jumps before element a1
    k1 = int(np.searchsorted(j, b - 1, side="right"))   # jumps before element b
    if k1 - k0 > _MAX_JUMP_LOOP:
        for c in range(a1, b, BLOCK):
            d = min(c + BLOCK, b)
            k = np.searchsorted(j, np.arange(c - 1, d - 1), side="right") - 1
            up[c - a:d - a] += np.where(k >= 0, cs[np.maximum(k, 0)], 0.0)
        return up
    # runs of constant correction: [a1, j[k0]] gets cs[k0 - 1] (or +0.0), then cs[k] after j[k]
    start = a1
    for k in range(k0, k1 + 1):
        stop = b if k == k1 else int(j[k]) + 1
        if stop > start:
            up[start - a:stop - a] += cs[k - 1] if k > 0 else 0.0
        start = stop
    return up


def unwrap_take(p, jumps, idx, increasing=False):
    """``np.unwrap(p, period=360)[idx]`` (same bits) from the jumps of p, for indices
    0 <= idx < p.size; only the requested elements are computed. ``increasing``: idx is
    non-decreasing (the jumps before each index are then counted by a merge)."""
    j, cs = jumps
    idx = np.asarray(idx)
    v = p[idx].astype(float, copy=True)
    if j.size == 0:
        corr = np.zeros(1)
        k = None
    elif increasing and idx.size:
        # jumps before idx[q] (j < idx[q]): those of the range, counted at their place in idx
        lo_, hi_ = np.searchsorted(j, [idx[0], idx[-1]], side="left")
        at = np.searchsorted(idx, j[lo_:hi_], side="right")  # first q with idx[q] > j
        cnt = np.bincount(at, minlength=idx.size + 1)[:idx.size]
        k = np.cumsum(cnt) + (int(lo_) - 1)
        corr = cs
    else:
        k = np.searchsorted(j, idx - 1, side="right") - 1  # last jump before each element
        corr = cs
    c = np.where(k >= 0, corr[np.maximum(k, 0)], 0.0) if k is not None else 0.0
    np.add(v, c, out=v, where=idx >= 1)
    return v


def unwrap360(h):
    """``np.unwrap(h, period=360)`` with the same bits, computing the correction only at jumps
    (blocks for the differences, one output array)."""
    p = np.asarray(h, dtype=float)
    if p.ndim != 1 or p.size < 2:
        return np.unwrap(p, period=360.0)
    K = kernels.get(p.size)
    if K is not None:
        return K.unwrap360(p)
    return unwrap_slice(p, unwrap_jumps(p), 0, p.size)


def is_sorted(t) -> bool:
    """True if the 1-d float array t is non-decreasing and holds no NaN (blocked, no full-size
    temporary)."""
    t = np.asarray(t)
    n = t.size
    if t.ndim != 1 or t.dtype != np.float64:
        return False
    if n and np.isnan(t[0]):
        return False
    for a in range(0, n - 1, BLOCK):
        b = min(a + BLOCK, n - 1)
        if not bool((t[a + 1:b + 1] >= t[a:b]).all()):  # False also where NaN
            return False
    return True


def search_sorted(t, q, side="left", shift=0.0, values=False):
    """``np.searchsorted(t - shift, q, side)`` (same indices) for a sorted t (non-decreasing,
    no NaN: :func:`is_sorted`), without the binary search where the stamps are regular.

    Each index is first guessed from the mean step of t, then checked exactly against its two
    neighbours; only the guesses that fail (near gaps, irregular stamps, the two ends) are
    searched. ``shift`` is subtracted from t element by element as needed (no shifted copy).

    Returns
    -------
    r : ndarray of int64
    (tl, tr) : when ``values``: t[max(r-1, 0)] - shift and t[min(r, n-1)] - shift.
    """
    t = np.asarray(t)
    q = np.asarray(q, dtype=float)
    n = t.size
    right = side == "right"
    if n < 2:
        tv = t - shift if shift != 0.0 else t
        r = np.searchsorted(tv, q, side).astype(np.int64)
        if not values:
            return r
        if n == 0:
            return r, (np.zeros(q.shape), np.zeros(q.shape))
        return r, (tv[np.maximum(r - 1, 0)], tv[np.minimum(r, n - 1)])
    t0 = t[0] - shift
    span = (t[-1] - shift) - t0
    with np.errstate(over="ignore", divide="ignore"):
        scale = (n - 1) / span if span > 0 else 0.0
    if not np.isfinite(scale):  # a denormal span
        scale = 0.0
    with np.errstate(invalid="ignore"):
        g = np.subtract(q, t0)
        g *= scale
        np.floor(g, out=g) if right else np.ceil(g, out=g)
        if right:
            g += 1.0
        np.clip(g, 1.0, float(n - 1), out=g)  # guesses with two neighbours; the ends are checked
    nan = np.isnan(g)  # NaN keys (or inf x 0): any guess, the check sends them to the search
    if nan.any():
        g[nan] = 1.0
    r = g.astype(np.int64)
    del g
    vr = t[r]
    vl = t[r - 1]
    if shift != 0.0:
        vl -= shift
        vr -= shift
    ok = (vl <= q) if right else (vl < q)
    ok &= (q < vr) if right else (q <= vr)
    bad = np.flatnonzero(~ok)  # also NaN keys and the answers 0 and n
    if bad.size:
        qb = q[bad]
        if shift == 0.0:
            rb = np.searchsorted(t, qb, side)
        else:  # exact bisection on the shifted values (t - shift is non-decreasing too)
            qnan = np.isnan(qb)
            lo = np.where(qnan, n, 0).astype(np.int64)  # NaN keys sort last
            hi = np.full(bad.size, n, dtype=np.int64)
            act = np.flatnonzero(~qnan)
            while act.size:
                mid = (lo[act] + hi[act]) >> 1
                v = t[mid] - shift
                go = (v <= qb[act]) if right else (v < qb[act])
                lo[act[go]] = mid[go] + 1
                hi[act[~go]] = mid[~go]
                act = act[lo[act] < hi[act]]
            rb = lo
        r[bad] = rb
        if values:
            vl[bad] = t[np.maximum(rb - 1, 0)] - shift
            vr[bad] = t[np.minimum(rb, n - 1)] - shift
    return (r, (vl, vr)) if values else r


def wrap180_owned(d):
    """``angles.wrap180`` of a float64 array that may be overwritten (same bits).

    For |d| < 360, remainder(d, 360) is d + 360 (rounded) for d < 0 and d (-0.0 -> 0.0)
    otherwise, so no fmod is needed; anything else goes to wrap180."""
    d = np.asarray(d, dtype=float)
    K = kernels.get(d.size)
    if K is not None and d.ndim == 1 and d.flags.writeable and d.flags.c_contiguous:
        return K.wrap180_inplace(d)
    if d.ndim != 1 or not d.size or not (d.max() < 360.0 and d.min() > -360.0):  # False with NaN
        return np.asarray(wrap180(d), dtype=float)
    # d + 360 where d < 0, d + 0.0 elsewhere; then - 360 where above 180, - 0.0 (no change)
    # elsewhere: the same operations as masked ones, without numpy's slow masked loops
    c = np.less(d, 0.0)
    buf = np.multiply(c, 360.0)
    np.add(d, buf, out=d)
    np.greater(d, 180.0, out=c)
    np.multiply(c, 360.0, out=buf)
    np.subtract(d, buf, out=d)
    return d


def dot(a, b) -> float:
    # numpy's pairwise sum: BLAS dot stalls on busy machines and is no more accurate
    return float(np.multiply(a, b).sum())


#: numpy's pairwise summation sums runs of at most this many elements with 8 accumulators.
_PW_BLOCKSIZE = 128


class TreeSum:
    """``np.sum`` of a float64 sequence of known length n fed in pieces, with numpy's bits.

    numpy sums a contiguous float64 array pairwise: a run of n > 128 elements is split after
    n2 = n // 2 - (n // 2) % 8 elements and the halves' sums are added. Runs that fit in
    ``leaf`` elements are summed here by numpy itself (np.sum of the run is its pairwise sum);
    their sums are combined over the same tree. A leaf fed in several pieces is gathered in a
    buffer of its own until complete.

    :meth:`add` feeds the next elements; :meth:`add_at` the elements from a given position on,
    so that threads may feed disjoint ranges in any order (the result is the same).

    Examples
    --------
    >>> a = np.random.default_rng(0).normal(size=100_003)
    >>> s = TreeSum(a.size, leaf=1000)
    >>> for i in range(0, a.size, 777):
    ...     s.add(a[i:i + 777])
    >>> s.result() == float(np.sum(a))
    True
    """

    def __init__(self, n: int, leaf: int = 1 << 16):
        self.n = int(n)
        leaf = max(int(leaf), _PW_BLOCKSIZE)
        self._sizes = []
        self._tree = self._build(self.n, leaf) if self.n else None
        self._starts = np.concatenate([[0], np.cumsum(self._sizes, dtype=np.int64)]).tolist()
        self._sums = [None] * len(self._sizes)
        self._part = {}  # leaf -> [buffer, elements in it] while fed in pieces
        self._free = []  # buffers of finished leaves, for reuse (fresh ones cost page faults)
        self._buf_size = max(self._sizes, default=0)  # so that any buffer fits any leaf
        self._lock = threading.Lock()
        self._pos = 0

    def _build(self, n, leaf):
        if n <= leaf:
            self._sizes.append(n)
            return len(self._sizes) - 1
        n2 = n // 2
        n2 -= n2 % 8
        return (self._build(n2, leaf), self._build(n - n2, leaf))

    def add(self, v) -> None:
        """Feed the next elements (in order)."""
        v = np.asarray(v, dtype=float).ravel()
        self.add_at(self._pos, v)
        self._pos += v.size

    def add_at(self, pos: int, v) -> None:
        """Feed elements pos .. pos + len(v) - 1 (each element exactly once over all calls)."""
        v = np.asarray(v, dtype=float).ravel()
        end = pos + v.size
        if v.size == 0:
            return
        if pos < 0 or end > self.n:
            raise ValueError(f"TreeSum: elements {pos}..{end - 1} outside 0..{self.n - 1}")
        leaf = bisect.bisect_right(self._starts, pos) - 1
        i = pos
        while i < end:
            s0, size = self._starts[leaf], self._sizes[leaf]
            take = min(s0 + size, end) - i
            piece = v[i - pos:i - pos + take]
            if take == size:  # a whole leaf in v: no copy
                self._sums[leaf] = float(np.sum(piece))
            else:
                with self._lock:
                    e = self._part.get(leaf)
                    if e is None:
                        buf = self._free.pop() if self._free else np.empty(self._buf_size)
                        e = self._part[leaf] = [buf, 0]
                e[0][i - s0:i - s0 + take] = piece
                with self._lock:
                    e[1] += take
                    full = e[1] == size
                    if full:
                        del self._part[leaf]
                if full:
                    self._sums[leaf] = float(np.sum(e[0][:size]))
                    with self._lock:
                        self._free.append(e[0])
            i += take
            leaf += 1

    @classmethod
    def over(cls, n: int, values, leaf: int = 1 << 16) -> float:
        """``np.sum`` of the n elements that ``values(a, b)`` returns piece by piece (elements
        a..b-1), asked for leaf by leaf (no buffering)."""
        s = cls(n, leaf)
        for k, size in enumerate(s._sizes):
            a = s._starts[k]
            s._sums[k] = float(np.sum(values(a, a + size)))
        return s.result()

    def result(self) -> float:
        """The sum (all n elements must have been fed); 0.0 for n = 0."""
        if self.n == 0:
            return 0.0
        if any(v is None for v in self._sums):
            fed = sum(z for z, v in zip(self._sizes, self._sums) if v is not None)
            fed += sum(e[1] for e in self._part.values())
            raise ValueError(f"TreeSum: fed {fed} of {self.n} elements")

        def ev(node):
            if isinstance(node, int):
                return self._sums[node]
            return ev(node[0]) + ev(node[1])

        return float(ev(self._tree))
