"""Alignment of a tested and a reference heading log into a difference series x.

Choices (documented, beyond the paper):

* **Pairing without interpolation (default).** Each sample of the slower channel (larger
  median period; the reference on a tie) is paired with the nearest sample of the faster one
  if their stamps differ by at most ``tolerance_s`` (default: half the faster channel's median
  period, i.e. "the nearest sample" whenever the faster channel is continuous). A faster
  sample is used at most once (the closer claimant wins). No noise is averaged, so sigma is
  not shrunk; the stamp mismatch adds rate x mismatch, which ``sync_variance`` reports.
* **Interpolation (``interpolate=True``).** The faster channel is interpolated on the short
  arc between its two neighbours (equivalent to unwrap-then-interp) at the slower channel's
  stamps. White noise of variance s^2 becomes ((1-f)^2 + f^2) s^2 at fractional position f:
  sigma looks smaller (consumer's risk). The mean factor over the pairs is reported as
  ``interpolation_variance_factor``.
* **Gaps are never bridged.** A step longer than ``max_gap_s`` (default 3 median periods of
  the slower channel) in either channel is a gap: it splits x into segments and no pair or
  interpolation spans it.
* **Clock offset.** Estimated by cross-correlating heading rates on a common grid (FFT),
  parabolic refinement of the peak and up to 4 Gauss-Newton regression steps (x on rate);
  its standard deviation from the spread of the estimate over 8 contiguous blocks (batch
  means); see :mod:`headcheck.align.offset`. Offset
  convention: ``time_offset_s`` = tested clock - reference clock; applying it subtracts it from
  the tested stamps. Applied only when asked (``offset="auto"`` or a number of seconds).
* **Synchronisation share.** With r the reference heading rate (deg/s) at each pair (the
  central difference over about RATE_SPAN_S seconds, which the reference's noise barely
  enters; the 3-point gradient where that window meets a gap or an edge), e the stamp
  mismatch of the pair after the applied offset (0 where it was compensated), delta = estimated - applied offset and
  s_d its sd: ``sync_variance = var(r (e - delta)) + mean(r^2) s_d^2`` (deg^2), the part of
  var(x) that timing explains.
* **Accounting.** For each channel every sample read is ``used`` or counted under
  ``outside_overlap``, ``in_gap`` (inside a gap of the other channel) or ``unpaired``; the
  reader's own rejections are listed alongside.

Layout: one home per rule. :mod:`~headcheck.align.gaps` (the gap rule),
:mod:`~headcheck.align.pairing` (the pairing rule), :mod:`~headcheck.align.rate` (heading rate and
stamp-mismatch compensation), :mod:`~headcheck.align.offset` (clock offset),
:mod:`~headcheck.align.correction` (per-rhumb tables); this module composes them.

Implementation note: on arrays of 200 000 samples and more, unwrap, wrap180, the pairing with
its accounting, rates and compensation, and the offset estimate's interpolation run as numba
kernels (:mod:`headcheck.kernels`) that reproduce the numpy code here bit for bit where
tests/test_kernels.py says so. Without them (no compiled cache, ``HEADCHECK_JIT=0``) sorted
stamps take the blocked numpy path (:func:`_pairs_blocked`): the pairing rule, rates and
compensation block by block (:data:`~headcheck.align._fast.PAIR_BLOCK` samples), indices guessed
from the mean step and checked exactly (:func:`~headcheck.align._fast.search_sorted`), the
unwrapped reference only where a rate looks (:func:`~headcheck.align._fast.unwrap_jumps`), an
applied offset subtracted element by element (no shifted copy of the tested stamps) and numpy's
pairwise sums rebuilt from blocks (:class:`~headcheck.align._fast.TreeSum`): the same bits as the
whole-array numpy code (:func:`_pairs_numpy`), which unsorted stamps and interpolation take.
Unless the offset must be applied first (``offset="auto"``), the offset estimate runs on a
worker thread beside the pairing; derived arrays (median periods, gaps, sortedness, the
reference unwrap or its jumps) are computed once per call and shared by both. On large inputs
the blocked path's two passes run pieces of the slower samples at once, one per core
(:func:`_cuts`, :mod:`~headcheck.align._par`), as does the offset estimate for its two
channels and its interpolations when it runs first: each piece writes its own part of the
outputs and sums, so the bits are those of one thread.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from .. import kernels
from ..errors import InputError
from ..readers import HeadingLog
from ..stats import Moments
from . import _par, gaps, offset, pairing, rate
from ._fast import PAIR_BLOCK, TreeSum, search_sorted, unwrap_slice, unwrap_take, wrap180_owned
from ._prep import Prep
from .correction import apply_correction, read_correction, resolve_table
from .gaps import GAP_PERIODS
from .offset import DEFAULT_MAX_OFFSET_S, OffsetEstimate, estimate_offset
from .pairing import DEFAULT_TOL_FRACTION
from .rate import RATE_SPAN_S
from ..jsonout import clean as _f  # NaN/inf -> None: the one JSON rule

__all__ = ["align", "Alignment", "estimate_offset", "OffsetEstimate", "read_correction", "apply_correction", "gap_record",
           "gaps", "pairing", "rate", "offset", "DEFAULT_TOL_FRACTION", "GAP_PERIODS", "DEFAULT_MAX_OFFSET_S",
           "RATE_SPAN_S"]

#: Former name of :data:`headcheck.align.gaps.GAP_PERIODS`.
DEFAULT_GAP_PERIODS = GAP_PERIODS


@dataclass(frozen=True, repr=False)
class Alignment:
    """The paired difference series and how it was obtained (see the module docstring)."""

    t: np.ndarray
    x: np.ndarray
    heading: np.ndarray
    segments: list
    gaps: list
    method: str
    tolerance_s: float
    interpolation_variance_factor: float | None
    time_offset_s: float | None
    time_offset_sd_s: float | None
    offset_applied_s: float
    sync_variance: float | None
    rejected: dict
    used: dict = field(default_factory=dict)
    max_gap_s: float = float("nan")
    slower: str = "reference"
    pair_dt_mean_s: float | None = None
    pair_dt_max_s: float | None = None
    rate_compensated: int = 0
    rate_uncompensated: int = 0
    rate_noise_factor: float | None = None

    @property
    def n(self) -> int:
        return int(self.x.size)

    def moments(self) -> Moments:
        """The Moments of x (computed once: the summary and the analysis share them)."""
        return self._moments

    @cached_property
    def _moments(self) -> Moments:
        return Moments.from_array(self.x)

    def to_dict(self) -> dict:
        m = self.moments() if self.n else Moments.empty()
        var = m.var if self.n > 1 else float("nan")
        return {
            "n": self.n,
            "mean_x": _f(m.mean) if self.n else None,
            "var_x": _f(var),
            "sd_x": _f(math.sqrt(var)) if math.isfinite(var) else None,
            "method": self.method,
            "slower": self.slower,
            "tolerance_s": _f(self.tolerance_s),
            "max_gap_s": _f(self.max_gap_s),
            "interpolation_variance_factor": _f(self.interpolation_variance_factor),
            "time_offset_s": _f(self.time_offset_s),
            "time_offset_sd_s": _f(self.time_offset_sd_s),
            "offset_applied_s": _f(self.offset_applied_s),
            "sync_variance": _f(self.sync_variance),
            "sync_fraction": _f(self.sync_variance / var) if self.sync_variance is not None and var > 0 else None,
            "pair_dt_mean_s": _f(self.pair_dt_mean_s),
            "pair_dt_max_s": _f(self.pair_dt_max_s),
            "rate_compensated": int(self.rate_compensated),
            "rate_uncompensated": int(self.rate_uncompensated),
            "rate_noise_factor": _f(self.rate_noise_factor),
            "segments": [[int(a), int(b)] for a, b in self.segments],
            "gaps": [{k: (_f(v) if isinstance(v, float) else v) for k, v in g.items()} for g in self.gaps],
            "used": dict(self.used),
            "rejected": {k: dict(v) for k, v in self.rejected.items()},
        }

    def __repr__(self) -> str:
        sd = float(np.std(self.x, ddof=1)) if self.n > 1 else float("nan")
        return (f"Alignment(n={self.n}, method={self.method}, mean={np.mean(self.x) if self.n else float('nan'):.4g}, "
                f"sd={sd:.4g}, segments={len(self.segments)}, gaps={len(self.gaps)})")


def align(tested: HeadingLog, reference: HeadingLog, *, tolerance_s=None, max_gap_s=None,
          offset="none", interpolate=False, correction=None, max_offset_s=DEFAULT_MAX_OFFSET_S,
          compensate_rate=True) -> Alignment:
    """Pair two heading logs into x = tested - reference, wrapped to (-180, 180] degrees.

    Parameters
    ----------
    tested, reference : HeadingLog
    tolerance_s : float, optional
        Largest stamp difference of a pair (nearest pairing). Default: 0.5 x the faster
        channel's median period.
    max_gap_s : float, optional
        A step longer than this in either channel is a gap (never bridged). Default: 3 x the
        slower channel's median period.
    offset : "none" | "auto" | float
        Clock offset (tested - reference, s) to apply. "none" (default) estimates and reports
        it but does not apply it; "auto" applies the estimate; a number is applied as given.
    interpolate : bool
        Interpolate the faster channel at the slower one's stamps (reports the variance factor).
    correction : (headings, corrections) or path, optional
        Per-rhumb correction added to the tested heading before differencing.
    compensate_rate : bool
        Remove the heading change between the two stamps of each nearest pair (default):
        x - omega_ref * (t_tested - t_ref), with omega_ref the reference's heading rate from a
        central difference over about RATE_SPAN_S seconds that leaves out the paired sample
        itself. Unlike interpolation this cannot shrink either channel's noise; it adds
        ``rate_noise_factor`` x sigma_ref^2 of variance (white reference noise), typically
        < 0.1 %. Pairs whose difference window meets a gap or an edge are left as they are and
        counted (``rate_uncompensated``).

    Examples
    --------
    >>> import numpy as np
    >>> from headcheck.readers import HeadingLog
    >>> t = np.arange(10.0)
    >>> a = HeadingLog("a", t, np.full(10, 0.2), "csv", "h", 10, {}, {}, {})
    >>> b = HeadingLog("b", t, np.full(10, 359.9), "csv", "h", 10, {}, {}, {})
    >>> al = align(a, b)
    >>> al.x.round(6).tolist()[:3], al.method, len(al.segments)
    ([0.3, 0.3, 0.3], 'nearest', 1)
    """
    for log in (tested, reference):
        if log.t.size < 2:
            raise InputError(log.path, f"too few samples to align ({log.t.size})")
    table = resolve_table(correction)
    ht = apply_correction(tested.heading, table) if table is not None else tested.heading
    if isinstance(offset, str) and offset not in ("none", "auto"):
        raise ValueError(f"offset must be 'none', 'auto' or seconds, got {offset!r}")
    prep = Prep()
    for log in (tested, reference):  # the period is the unit of the tolerance, gap and offset rules
        p = prep.period(log.t)  # (the offset estimate's, cached)
        if not (p > 0 and math.isfinite(p)):
            raise InputError(log.path, f"the median step of the time stamps is {p:g} s: most stamps repeat or "
                             "do not increase (drop duplicate stamps first, as the readers do)")

    why = []  # the estimator's reason when it cannot estimate

    def estimate():
        try:
            e = offset_mod.estimate_offset_arrays(tested.t, ht, reference.t, reference.heading, max_offset_s,
                                                  prep=prep)
            return e.offset_s, (e.sd_s if math.isfinite(e.sd_s) else None)
        except ValueError as exc:
            why.append(str(exc))
            return None, None

    # clock offset: needed first only to apply it; otherwise estimated in a thread beside the
    # pairing (kernels and numpy release the GIL), on derived arrays computed once here
    pending = None
    if offset == "auto":
        est, est_sd = estimate()
        if est is None:
            raise InputError(f"{tested.path} vs {reference.path}",
                             f"offset='auto' but the clock offset cannot be estimated ({'; '.join(why)}); "
                             "give the offset in seconds, or none")
        applied = float(est)
    else:
        applied = 0.0 if offset == "none" else float(offset)
        # (on one thread: the pairing beside it is cut into pieces); it begins with the tested
        # channel's period ...
        pending = _start(lambda: _par.alone(estimate))
        prep.period(reference.t)  # ... while this thread takes the reference's
        if kernels.get(tested.t.size + reference.t.size) is None:
            prep.jumps(reference.heading)  # the numpy paths unwrap only where they look
        else:
            prep.unwrap(reference.heading)
    try:
        return _align_pairs(tested, reference, ht, applied, pending, prep, tolerance_s=tolerance_s,
                            max_gap_s=max_gap_s, interpolate=interpolate, compensate_rate=compensate_rate,
                            est=None if pending else (est, est_sd))
    finally:
        if pending is not None:
            pending.shutdown(wait=True)
        kernels.release_free_memory(tested.t.size + reference.t.size)  # what the pairing and the offset thread freed


offset_mod = offset  # the module (align()'s ``offset`` argument shadows the name inside it)


def _start(fn):
    """Run fn() in a worker thread; returns the executor, whose ``.future`` holds the result."""
    import contextvars
    from concurrent.futures import ThreadPoolExecutor

    ex = ThreadPoolExecutor(1, thread_name_prefix="headcheck-offset")
    ex.future = ex.submit(contextvars.copy_context().run, fn)  # the caller's numpy error state
    return ex


class _Geometry:
    """Which channel is slower, tolerance, gap threshold and overlap of one pairing."""

    def __init__(self, tested, reference, tt, ht, prep, tolerance_s, max_gap_s, applied, shift=0.0):
        # the tested stamps are tt - shift (shift: an applied offset not yet subtracted)
        tr = reference.t
        self.shift = shift
        self.p_t, self.p_r = prep.period(tt, shift), prep.period(tr)
        self.slow_is_tested = self.p_t > self.p_r
        p_fast, p_slow = (self.p_r, self.p_t) if self.slow_is_tested else (self.p_t, self.p_r)
        self.tol = pairing.tolerance(p_fast, tolerance_s)
        self.max_gap = gaps.max_gap(p_slow, max_gap_s)
        if not (self.tol >= 0 and self.max_gap > 0):
            raise ValueError("tolerance_s must be >= 0 and max_gap_s > 0")
        tol = self.tol
        tt0, tt1 = tt[0] - shift, tt[-1] - shift
        self.lo = max(tt0, tr[0]) - tol
        self.hi = min(tt1, tr[-1]) + tol
        if self.hi < self.lo + tol * 2 or (tt1 < tr[0] - tol) or (tr[-1] < tt0 - tol):
            raise InputError(f"{tested.path} vs {reference.path}",
                             f"no time overlap: tested {tt0:.3f}..{tt1:.3f} s, reference {tr[0]:.3f}..{tr[-1]:.3f} s"
                             + (f" (after applied offset {applied:+.3f} s)" if applied else "")
                             + "".join(f"; the {role} log's stamps are times of day without a date: give start_time "
                                       "(--start-time)" for role, lg in (("tested", tested), ("reference", reference))
                                       if str(getattr(lg, "stamp_form", "") or "").startswith("time-of-day")))
        if self.slow_is_tested:
            self.ts, self.hs, self.tf, self.hf = tt, ht, tr, reference.heading
            self.shift_s, self.shift_f = shift, 0.0
        else:
            self.ts, self.hs, self.tf, self.hf = tr, reference.heading, tt, ht
            self.shift_s, self.shift_f = 0.0, shift
        self.names = ("tested", "reference") if self.slow_is_tested else ("reference", "tested")


def _align_pairs(tested, reference, ht, applied, pending, prep, *, tolerance_s, max_gap_s, interpolate,
                 compensate_rate, est):
    """The pairing part of :func:`align`, for a given applied offset; ``est`` is the offset
    estimate, or None while ``pending`` (an executor from _start) computes it."""
    K = kernels.get(tested.t.size + reference.t.size)
    # numpy on sorted stamps: the blocked path, which subtracts the offset element by element
    blocked = K is None and not interpolate and prep.is_sorted(tested.t) and prep.is_sorted(reference.t)
    shift = applied if blocked else 0.0
    tt = tested.t if (applied == 0.0 or blocked) else tested.t - applied  # t - 0.0 == t, bit for bit
    tr = reference.t
    G = _Geometry(tested, reference, tt, ht, prep, tolerance_s, max_gap_s, applied, shift)
    ts, tf, max_gap = G.ts, G.tf, G.max_gap
    comp = bool(compensate_rate and not interpolate)
    P = None
    if blocked:
        P = _pairs_blocked(G, tr, reference.heading, prep, compensate=comp)
    elif K is not None and not interpolate and tr.size > 1:
        u_ref = prep.unwrap(reference.heading)
        P = _pairs_fused(K, G, tr, u_ref, p_r=prep.period(tr), big=prep.gaps(tr, max_gap)[2], compensate=comp)
        if P is not None:  # pairing.pair_samples marks in_gap itself on the numpy path
            pairing.mark_in_gap(P["status_s"], ts, *prep.gaps(tf, max_gap)[:2])
        del u_ref
    if P is None:
        P = _pairs_numpy(G, tr, prep.unwrap(reference.heading), interpolate=interpolate, p_r=prep.period(tr),
                         compensate=comp, gaps_f=prep.gaps(tf, max_gap)[:2])
    if P["n"] == 0:
        raise InputError(f"{tested.path} vs {reference.path}",
                         f"no sample pairs within tolerance {G.tol:.4g} s (median periods: tested {G.p_t:.4g} s, "
                         f"reference {G.p_r:.4g} s)")
    used, rejected = _accounting(K, G, P, prep, tested, reference)
    gap_list = _gap_report(G, prep, tt, tr)
    tp = P["tp"]
    segs = gaps.segments(tp, max_gap, [prep.gaps(ts, max_gap, G.shift_s)[:2], prep.gaps(tf, max_gap, G.shift_f)[:2]])
    prep = None
    est, est_sd = pending.future.result() if est is None else est
    sync = None
    if est is not None:
        var_s, mean_r2 = P["sync"](est - applied)
        sync = float(var_s) + float(mean_r2) * (est_sd or 0.0) ** 2
    n_comp = int(P["n_comp"])
    return Alignment(
        t=np.add(tp, 0.0, out=tp), x=P["x"], heading=P["h_ref"], segments=segs, gaps=gap_list,
        method="interp" if interpolate else "nearest", tolerance_s=float(G.tol),
        interpolation_variance_factor=P["wfactor"], time_offset_s=est, time_offset_sd_s=est_sd,
        offset_applied_s=applied, sync_variance=sync, rejected=rejected, used=used,
        max_gap_s=float(max_gap), slower="tested" if G.slow_is_tested else "reference",
        pair_dt_mean_s=P["dt_mean"], pair_dt_max_s=P["dt_max"],
        rate_compensated=n_comp, rate_uncompensated=int(P["n"] - n_comp) if comp else 0,
        rate_noise_factor=P["noise_factor"],
    )


def _accounting(K, G, P, prep, tested, reference):
    """Samples used per channel, and the reader's rejections plus the alignment's, by reason."""
    ts, tf = G.ts, G.tf
    gs_s, ge_s, _ = prep.gaps(ts, G.max_gap, G.shift_s)
    if K is not None:
        used_f, *c = K.status_counts(tf, P["used_f"], G.lo, G.hi, gs_s, ge_s)
        cnt_f = {name: int(v) for name, v in zip(pairing.STATUS.values(), c) if v}
    else:
        used_f, cnt_f = pairing.faster_counts(tf, P["used_f"], G.lo, G.hi, gs_s, ge_s, G.shift_f)
    cnt_s, used_s = pairing.count_status(P["status_s"]), int(P["n"])
    names = G.names
    cnt = {names[0]: cnt_s, names[1]: cnt_f}
    used = {names[0]: used_s, names[1]: int(used_f)}
    rejected = {}
    for name, log in (("tested", tested), ("reference", reference)):
        d = dict(log.rejected)
        for k, v in cnt[name].items():
            d[k] = d.get(k, 0) + v
        rejected[name] = d
    return used, rejected


def gap_record(channel, start, end, period) -> dict:
    """One gap as reported in ``Alignment.gaps`` / ``StreamResult.gaps``."""
    return {"channel": channel, "start_s": float(start), "end_s": float(end), "duration_s": float(end - start),
            "samples_lost": int(max(round((end - start) / period) - 1, 0))}


def _gap_report(G, prep, tt, tr):
    """The gaps of both channels within the overlap, sorted by start."""
    out = []
    for name, t, p, sh in (("tested", tt, G.p_t, G.shift), ("reference", tr, G.p_r, 0.0)):
        gs, ge, _ = prep.gaps(t, G.max_gap, sh)
        for a, b in zip(gs, ge):
            if b < G.lo or a > G.hi:
                continue
            out.append(gap_record(name, a, b, p))
    out.sort(key=lambda g: g["start_s"])
    return out


def _pairs_fused(K, G, tr, u_ref, *, p_r, big, compensate):
    """Pairs (picks of the pairing kernel), rates and compensation from the fused kernel
    (None if the slower stamps are not sorted)."""
    ts, hs, tf, hf = G.ts, G.hs, G.tf, G.hf
    pick = np.empty(ts.size, dtype=np.int64)
    if not K.nearest(ts, tf, float(G.tol), np.zeros(1, dtype=bool), False, pick):
        return None
    cap = min(ts.size, tf.size)
    status = np.empty(ts.size, dtype=np.int8)
    used_f = np.zeros(tf.size, dtype=bool)
    x, tp, href = (np.empty(cap) for _ in range(3))
    m, n_comp, noise, dts, dtmax, sv, svv, sr, srr, svr = K.pair_fused(
        ts, hs, tf, hf, pick, float(G.lo), float(G.hi), bool(G.slow_is_tested), tr, u_ref, K.is_uniform(tr),
        rate.central_k(p_r), float(G.max_gap), np.asarray(big, dtype=np.int64), float(p_r), bool(compensate),
        status, used_f, x, tp, href)
    del pick

    def sync(delta):  # var(rate (e - delta), ddof=1) and mean(rate^2) from the sums
        s1 = sv - delta * sr
        s2 = svv - 2.0 * delta * svr + delta * delta * srr
        var = max(s2 - s1 * s1 / m, 0.0) / (m - 1) if m > 1 else 0.0
        return var, srr / m

    return dict(n=m, status_s=status, used_f=used_f, x=x[:m], tp=tp[:m], h_ref=href[:m],
                n_comp=n_comp, noise_factor=(noise / n_comp) if n_comp else None, wfactor=None,
                dt_mean=(dts / m) if m else None, dt_max=dtmax if m else None, sync=sync)


def _pairs_blocked(G, tr, hr, prep, *, compensate):
    """The numpy path of the nearest pairing on sorted stamps, block by block: the same pairs,
    rates, compensation and sums as :func:`_pairs_numpy` (bit for bit), with temporaries of a
    block: besides the outputs (x, t, heading, and the reference rate kept for the sync share)
    only the status codes and the faster samples' used flags are full-size; no unwrapped or
    shifted copy, no index arrays.

    Pass 1 takes the pairs from :func:`pairing.nearest_blocks` (the pairing rule) into the
    status codes and used flags and counts the pairs whose rate window is valid
    (:func:`rate.central_rate_at`), so that the sizes of the sums are known; pass 2 reads the
    pairs back, computes x, t, the reference heading and rate, the compensation
    (:func:`rate.mismatch_correction`) and feeds the sums of dt and of the noise terms to
    :class:`~._fast.TreeSum` (numpy's pairwise sums of the whole arrays, bit for bit).

    Large inputs are cut into pieces of slower samples (:func:`_cuts`, one per core:
    :mod:`._par`) where no two pieces compete for a faster sample; each pass runs the pieces
    at once, each writing its own part of the outputs (at the positions its predecessors'
    counts give) and of the sums (:meth:`~._fast.TreeSum.add_at`): the same bits as one piece.
    """
    ts, hs, tf, hf = G.ts, G.hs, G.tf, G.hf
    sh_s, sh_f = G.shift_s, G.shift_f
    sit = G.slow_is_tested
    ns, nf = ts.size, tf.size
    max_gap = G.max_gap
    p_r = prep.period(tr)
    big = prep.gaps(tr, max_gap)[2]
    jumps = prep.jumps(hr)
    gs_f, ge_f = prep.gaps(tf, max_gap, sh_f)[:2]

    def u_at(i):  # increasing indices or a slice
        if isinstance(i, slice):
            return unwrap_slice(hr, jumps, i.start, i.stop)
        return unwrap_take(hr, jumps, i, increasing=True)

    # pass 1: the pairs, kept as the status of the slower samples (0: paired) and the faster
    # samples used: both increase together (each pair's faster sample is its own, and the
    # picks of sorted stamps do not decrease), so pass 2 reads the pairs back from them
    status = np.full(ns, 3, dtype=np.int8)
    used_f = np.zeros(nf, dtype=bool)
    # sorted stamps: the slower samples outside [lo, hi] are a head [0, i_lo) and a tail [i_hi, ns)
    i_lo = int(search_sorted(ts, np.array([G.lo]), "left", sh_s)[0])
    i_hi = int(search_sorted(ts, np.array([G.hi]), "right", sh_s)[0])
    status[:i_lo] = 1
    status[i_hi:] = 1
    edges, f_firsts = _cuts(G, ns)
    ranges = list(zip(edges[:-1], edges[1:]))

    def pass1(A, B):
        """Pairs of the slower samples A..B-1: (pairs, compensable pairs, first and last
        slower sample paired)."""
        m = n_comp = 0
        s_first = s_last = -1
        for a, b, _pick, _dist, win, wpick in pairing.nearest_blocks(ts[A:B], tf, G.tol, sh_f, sh_s):
            if not win.size:
                continue
            if A:
                win = win + A
            if int(win[0]) < i_lo or int(win[-1]) >= i_hi:
                keep = (win >= i_lo) & (win < i_hi)  # winners outside [lo, hi] pair with nothing
                sel, jf = win[keep], wpick[keep]
            else:
                sel, jf = win, wpick
            if compensate:
                ok = rate.central_rate_at(tr, None, jf if sit else sel, max_gap, p_r, big)[1]
                n_comp += int(np.count_nonzero(ok))
            if sel.size and int(sel[-1]) - int(sel[0]) == sel.size - 1:
                status[int(sel[0]):int(sel[-1]) + 1] = 0
            else:
                status[sel] = 0
            used_f[jf] = True
            if sel.size:
                s_first = int(sel[0]) if s_first < 0 else s_first
                s_last = int(sel[-1])
            m += sel.size
        pairing.mark_in_gap(status[A:B], ts[A:B], gs_f, ge_f, shift=sh_s)
        return m, n_comp, s_first, s_last

    R1 = _par.run([lambda A=A, B=B: pass1(A, B) for A, B in ranges])
    m = sum(r[0] for r in R1)
    n_comp = sum(r[1] for r in R1)
    firsts = [r[2] for r in R1 if r[2] >= 0]
    s_first = firsts[0] if firsts else -1
    s_last = max(r[3] for r in R1)
    comp = bool(compensate and m)

    # pass 2: values
    x_out, tp_out, rr = np.empty(m), np.empty(m), np.empty(m)
    # the reference headings: a view where every slower (reference) sample of a range paired
    contiguous = not sit and m > 0 and s_last - s_first == m - 1
    h_out = None if contiguous else np.empty(m)
    dt_full = None if comp else np.empty(m)  # e = dt everywhere when not compensating
    s_dt, s_noise = TreeSum(m), TreeSum(n_comp)

    def pass2(A, B, c1, f_cur, c_noise):
        """Values of the pairs of the slower samples A..B-1, the first of which is pair c1 with
        faster sample f_cur or later, the c_noise-th compensable one: (max |dt|, positions and
        dt of the pairs not compensated)."""
        nok_pos, nok_dt = [], []
        dtmax = 0.0
        for a in range(A, B, PAIR_BLOCK):
            sel = np.flatnonzero(status[a:min(a + PAIR_BLOCK, B)] == 0)
            if not sel.size:
                continue
            sel += a
            c0, c1 = c1, c1 + sel.size
            jf, f_cur = _next_used(used_f, f_cur, sel.size)
            run = int(sel[-1]) - int(sel[0]) == sel.size - 1  # a range of slower samples: slices
            ss = slice(int(sel[0]), int(sel[-1]) + 1) if run else sel
            tp = tp_out[c0:c1]
            # (np.take into the outputs: mode="clip" only spares numpy's buffered copy; the
            # indices are in range)
            if sit:  # t of a pair: the slower (tested) stamp; reference heading: the faster's
                ts_sel = tp
                ts_sel[:] = ts[ss]
                if sh_s != 0.0:
                    ts_sel -= sh_s
                tf_j = tf[jf]
                hs_sel = hs[ss]
                hv = np.take(hf, jf, out=h_out[c0:c1], mode="clip") if h_out is not None else hf[jf]
            else:  # t of a pair: the faster (tested) stamp; reference heading: the slower's
                ts_sel = ts[ss]
                tf_j = np.take(tf, jf, out=tp, mode="clip")
                if sh_f != 0.0:
                    tf_j -= sh_f
                hs_sel = hs[ss] if h_out is None else np.take(hs, sel, out=h_out[c0:c1], mode="clip")
                hv = hf[jf]
            dt = np.subtract(ts_sel, tf_j)  # slow - fast
            if not sit:
                np.negative(dt, out=dt)  # tested (fast) - reference (slow)
            x = x_out[c0:c1]
            np.subtract(hs_sel, hv, out=x) if sit else np.subtract(hv, hs_sel, out=x)
            _wrap_in_place(x)
            ridx = jf if sit else sel
            om, ok, sp = rate.central_rate_at(tr, u_at, ridx, max_gap, p_r, big)
            rr[c0:c1] = om
            nok = np.flatnonzero(~ok)
            if nok.size:
                rr[c0 + nok] = rate.gradient_at(u_at, tr, ridx[nok], prep.is_uniform(tr))
            if comp:
                np.subtract(x, rate.mismatch_correction(om, ok, dt), out=x)
                _wrap_in_place(x)
                if n_comp:
                    d2 = np.square(dt[ok] if nok.size else dt)  # 2 dt^2 / span^2, as rate.compensate
                    d2 *= 2.0
                    sp2 = np.square(sp[ok] if nok.size else sp, out=sp if not nok.size else None)
                    d2 /= sp2
                    s_noise.add_at(c_noise, d2)
                    c_noise += d2.size
                if nok.size:
                    nok_pos.append(nok + c0)
                    nok_dt.append(dt[nok])
            else:
                dt_full[c0:c1] = dt
            s_dt.add_at(c0, dt)
            if dt.size:  # max |dt| (abs is exact): from the extremes, without a temporary
                dtmax = max(dtmax, abs(float(dt.max())), abs(float(dt.min())))
        return dtmax, nok_pos, nok_dt

    jobs, c, nc = [], 0, 0
    for (A, B), f, r in zip(ranges, f_firsts, R1):
        jobs.append(lambda A=A, B=B, c=c, f=f, nc=nc: pass2(A, B, c, f, nc))
        c, nc = c + r[0], nc + r[1]
    R2 = _par.run(jobs)
    dtmax = max(r[0] for r in R2)
    nok_pos = [p for r in R2 for p in r[1]]
    nok_dt = [d for r in R2 for d in r[2]]
    if contiguous:
        h_out = hs[s_first:s_first + m].view()
        h_out.flags.writeable = False
    nok_pos = np.concatenate(nok_pos) if nok_pos else np.zeros(0, dtype=np.int64)
    nok_dt = np.concatenate(nok_dt) if nok_dt else np.zeros(0)

    def sync(delta):
        """(var(rate (e - delta), ddof=1), mean(rate^2)) as np.var / np.mean give them, e the
        residual mismatch (0 where compensated), from block-wise pairwise sums."""
        if m == 0:
            return 0.0, float("nan")
        zero = 0.0 - delta

        def s_block(c0, c1):
            if dt_full is not None:
                return rr[c0:c1] * (dt_full[c0:c1] - delta)
            v = rr[c0:c1] * zero
            lo_, hi_ = np.searchsorted(nok_pos, [c0, c1])
            if hi_ > lo_:
                i = nok_pos[lo_:hi_]
                v[i - c0] = rr[i] * (nok_dt[lo_:hi_] - delta)
            return v

        def squares(c0, c1):
            r = rr[c0:c1]
            return np.multiply(r, r)

        msq = TreeSum.over(m, squares) / m
        if m < 2:
            return 0.0, msq
        mean = TreeSum.over(m, s_block) / m

        def dev2(c0, c1):
            d = s_block(c0, c1)
            d -= mean
            return np.multiply(d, d, out=d)

        return TreeSum.over(m, dev2) / (m - 1), msq

    return dict(n=m, status_s=status, used_f=used_f, x=x_out, tp=tp_out, h_ref=h_out, n_comp=n_comp,
                noise_factor=(s_noise.result() / n_comp) if n_comp else None, wfactor=None,
                dt_mean=(s_dt.result() / m) if m else None, dt_max=dtmax if m else None, sync=sync)


#: Slower samples after an even split in which :func:`_cuts` looks for a place to cut.
_CUT_SCAN = 64


def _cuts(G, ns):
    """Pieces of slower samples that :func:`_pairs_blocked` pairs at once: one per core for
    large inputs (:func:`._par.pieces`).

    Each edge is the first place at or after an even split where two neighbouring slower
    samples have different nearest faster samples (:func:`pairing.nearest_blocks`): picks do
    not decrease, so no faster sample is claimed from two pieces and the claimant rule is
    decided within each. Where no such place lies within _CUT_SCAN samples, that edge is left
    out.

    Returns
    -------
    edges : list of int
        0 = e_0 < ... < e_k = ns.
    f_firsts : list of int
        For each piece, a faster sample at or before the first one its pairs use and after the
        last one the pieces before it use: 0, then the nearest faster sample of each edge.
    """
    k = _par.pieces(ns)
    edges, f_firsts = [0], [0]
    for j in range(1, k):
        h0 = max((j * ns) // k, edges[-1] + 1)
        w0, w1 = h0 - 1, min(h0 + _CUT_SCAN, ns)
        if w1 - w0 < 2:
            break
        picks = np.concatenate([p for _a, _b, p, *_ in pairing.nearest_blocks(G.ts[w0:w1], G.tf, G.tol, G.shift_f,
                                                                              G.shift_s)])
        d = np.flatnonzero(picks[1:] != picks[:-1])
        if d.size:
            edges.append(w0 + 1 + int(d[0]))
            f_firsts.append(int(picks[d[0] + 1]))
    edges.append(ns)
    return edges, f_firsts


def _wrap_in_place(x):
    """x = wrap180(x) in x (wrap180_owned works in place only on its fast path)."""
    w = wrap180_owned(x)
    if w is not x:
        x[...] = w


def _next_used(used, start, k):
    """The indices of the next k True elements of ``used`` from ``start`` on, and where to go on."""
    parts, got, i = [], 0, start
    step = max(2 * k, 1024)
    while got < k:
        if i >= used.size:
            raise RuntimeError("align: fewer faster samples used than pairs")  # cannot happen
        j = np.flatnonzero(used[i:i + step])
        if j.size > k - got:
            j = j[:k - got]
        if j.size:
            parts.append(j + i)
            got += j.size
        i = int(j[-1]) + i + 1 if got == k else i + step
    idx = parts[0] if len(parts) == 1 else np.concatenate(parts)
    return idx, i


def _pairs_numpy(G, tr, u_ref, *, interpolate, p_r, compensate, gaps_f):
    """The numpy path of the pairing (and the only one for interpolation)."""
    r = pairing.pair_samples(G.ts, G.hs, G.tf, G.hf, slow_is_tested=G.slow_is_tested, tol=G.tol,
                             max_gap=G.max_gap, interpolate=interpolate, lo=G.lo, hi=G.hi, gaps_f=gaps_f)
    ridx = r["jf"] if G.slow_is_tested else r["sel"]
    dt = r["dt"]  # t_tested - t_ref of each pair (after the applied offset)
    R = rate.compensate(r["x"], dt, tr, u_ref, ridx, max_gap=G.max_gap, period=p_r, enabled=compensate)
    rr, e_pair = R.rate, R.residual_dt

    def sync(delta):
        s = rr * (e_pair - delta)
        return (float(np.var(s, ddof=1)) if s.size > 1 else 0.0), float(np.mean(rr ** 2))

    wf = r["wfactor"]
    n_comp = R.n_compensated
    return dict(n=int(r["sel"].size), status_s=r["status_s"], used_f=r["used_f"], x=R.x, tp=r["tp"],
                h_ref=r["h_ref"], n_comp=n_comp, noise_factor=(R.noise_sum / n_comp) if n_comp else None,
                wfactor=float(np.mean(wf)) if wf is not None else None,
                dt_mean=float(np.mean(dt)) if dt.size else None,
                dt_max=float(np.max(np.abs(dt))) if dt.size else None, sync=sync)
