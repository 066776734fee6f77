"""Streaming alignment: the moments of x = tested - reference over two logs read chunk by chunk.

:func:`stream_moments` gives what :func:`headcheck.align.align` gives for the moments of x,
its accounting, the clock-offset estimate, the synchronisation share and the stamp-mismatch
rate compensation, with memory that does not grow with file length. It uses the same
pairing core (``align._pair_core``), offset core (``align._offset_core``) and rate
estimator (``align._central_rate``) as the in-memory path.

Design (beyond the paper, documented here):

* **Buffers.** Each channel keeps the chunk being read plus a guard tail of
  ``3 tol + 2 max_gap + W`` seconds, with ``W = 2 k p_ref + max_gap`` the widest time span a
  valid central-difference window around a reference sample can have (``k ~ RATE_SPAN_S / 2``
  reference periods). A slower sample is finalised (paired, compensated, counted) only when
  both channels extend at least the guard beyond it, so the pairing, the ~1 s central rate
  and the gradient used by the sync share see the same samples as in memory: the result
  does not depend on the chunk size (to rounding). When the reference is the slower channel
  its finalised samples are kept for another guard (a rate history) because later rate
  windows reach back into them.
* **Rate compensation** (``compensate_rate=True``, nearest pairing only, as in align):
  x - omega_ref (t_tested - t_ref) with omega_ref from ``_central_rate`` evaluated on the
  buffered reference with ``period`` fixed to the median period of the reference's first
  chunk, so k does not depend on the buffer. Pairs whose window meets a gap or a record edge
  are left as they are and counted (``rate_uncompensated``); ``rate_noise_factor`` is the
  mean of 2 dt^2 / span^2 over the compensated pairs.
* **Clock offset.** Estimated with ``_offset_core`` on consecutive blocks of
  ``offset_block_s`` seconds of reference time (default 20 min), each holding the reference
  samples of the block and the tested samples of the block widened by
  ``M = 1.5 max_offset_s + 1`` s on each side (so any offset within ``+-max_offset_s`` finds
  its data). Nothing is cut before the data reach 3 blocks; after that a block is cut when
  the data extend one block past it, so there are either at least 3 blocks (the last one
  between 1 and 2 block lengths) or a single block holding the whole record. With >= 3
  successful blocks the estimate is the weighted mean of the block estimates and its sd the
  weighted batch-means spread, sqrt(sum w_i (d_i - d)^2 / ((n_b - 1) sum w_i)), with w_i the
  block's heading-rate energy (integral of (r - mean r)^2 dt of the reference's ~1 s central
  rate: the denominator of the offset regression, so var(d_i) ~ 1 / w_i and a block on a
  straight leg does not count as much as one with turns; equal motion gives equal weights, the
  unweighted batch means that ``align`` uses over its 8 sub-blocks). With a
  single block (records shorter than 3 blocks) the estimate and sd are those of
  ``_offset_core`` on the whole record, i.e. those of ``align`` when both logs start
  together. Two successful blocks (others failed) are combined by inverse variance. Blocks
  that cannot give an estimate (no motion, a gap, too short) are counted
  (``offset_blocks_failed``). Held memory: at most 3 blocks (1 h by default: 0.54 M samples
  at 100 + 50 Hz), then at most 2 blocks plus a chunk. The offset blocks are cut at fixed
  times, so the estimate does not depend on the chunk size either.
* **Passes.** ``offset="none"`` or a number: one pass; the estimator is fed the raw
  (unshifted) chunks alongside the pairing. ``offset="auto"``: a first pass estimates, the
  second pairs with the estimate applied (the files are read twice).
* **Synchronisation share.** As in align: with r the reference's heading rate at each pair
  (the ~1 s central rate where its window is valid, else the gradient of the unwrapped
  heading), e the residual stamp mismatch (0 for compensated
  pairs, t_tested - t_ref otherwise), delta = estimate - applied and s_d its sd,
  ``sync_variance = var(r (e - delta)) + mean(r^2) s_d^2``. Because delta is known only at
  the end, the pairs are summarised by mergeable co-moments of (r e, r) and sum r^2
  (var(a - delta b) = var a - 2 delta cov(a, b) + delta^2 var b).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import align as _al
from .errors import InputError
from .stats import Moments

_f = _al._f

#: Default length (s of reference time) of the blocks on which the clock offset is estimated.
OFFSET_BLOCK_S = 1200.0


# --------------------------------------------------------------------------- result


@dataclass(frozen=True)
class StreamResult:
    """Moments of x over two logs read chunk by chunk, with the accounting of ``align()``.

    Attributes
    ----------
    moments : Moments
        n, mean and central moments of x = tested - reference (deg), after the applied offset
        and (if enabled) the rate compensation.
    n_segments : int
        Pieces of x not separated by a gap.
    gaps : list of dict
        Gaps within the overlap (channel, start_s, end_s, duration_s, samples_lost).
    method : str
        "nearest" or "interp".
    tolerance_s, max_gap_s : float
        Pairing tolerance and gap threshold actually used (s).
    offset_applied_s : float
        Offset subtracted from the tested stamps (s).
    slower : str
        "tested" or "reference": the channel whose samples are paired.
    used, rejected : dict
        Per channel: samples used, and the reasons for the others (reader + alignment).
    interpolation_variance_factor : float or None
        Mean of (1-f)^2 + f^2 over the pairs (interpolation only).
    tested, reference : dict
        The readers' summaries (``HeadingLog.to_dict()`` without arrays).
    peak_buffer : int
        Upper bound of the samples held at once: peak of the pairing buffers (+ rate history)
        plus peak of the offset blocks in one pass; with ``offset="auto"`` the larger of the
        two passes. Flat in file length once the record exceeds 3 offset blocks.
    time_offset_s, time_offset_sd_s : float or None
        Estimated clock offset (tested clock - reference clock, s) and its sd; None when it
        cannot be estimated.
    sync_variance : float or None
        Part of var(x) explained by timing (deg^2), see the module docstring.
    rate_compensated, rate_uncompensated : int
        Pairs with / without the stamp-mismatch compensation.
    rate_noise_factor : float or None
        Variance added by the compensation, in units of sigma_ref^2.
    offset_blocks, offset_blocks_failed : int
        Blocks whose offset estimates were combined, and blocks that gave none.
    """

    moments: Moments
    n_segments: int
    gaps: list
    method: str
    tolerance_s: float
    max_gap_s: float
    offset_applied_s: float
    slower: str
    used: dict
    rejected: dict
    interpolation_variance_factor: float | None
    tested: dict
    reference: dict
    peak_buffer: int
    time_offset_s: float | None = None
    time_offset_sd_s: float | None = None
    sync_variance: float | None = None
    rate_compensated: int = 0
    rate_uncompensated: int = 0
    rate_noise_factor: float | None = None
    offset_blocks: int = 0
    offset_blocks_failed: int = 0

    def to_dict(self) -> dict:
        return {
            "moments": {k: (_f(v) if isinstance(v, float) else v) for k, v in self.moments.to_dict().items()},
            "n_segments": self.n_segments,
            "gaps": [{k: (_f(v) if isinstance(v, float) else v) for k, v in g.items()} for g in self.gaps],
            "method": self.method,
            "tolerance_s": _f(self.tolerance_s),
            "max_gap_s": _f(self.max_gap_s),
            "offset_applied_s": _f(self.offset_applied_s),
            "slower": self.slower,
            "used": dict(self.used),
            "rejected": {k: dict(v) for k, v in self.rejected.items()},
            "interpolation_variance_factor": _f(self.interpolation_variance_factor),
            "tested": self.tested,
            "reference": self.reference,
            "peak_buffer": int(self.peak_buffer),
            "time_offset_s": _f(self.time_offset_s),
            "time_offset_sd_s": _f(self.time_offset_sd_s),
            "sync_variance": _f(self.sync_variance),
            "rate_compensated": int(self.rate_compensated),
            "rate_uncompensated": int(self.rate_uncompensated),
            "rate_noise_factor": _f(self.rate_noise_factor),
            "offset_blocks": int(self.offset_blocks),
            "offset_blocks_failed": int(self.offset_blocks_failed),
        }

    def __repr__(self) -> str:
        off = "none" if self.time_offset_s is None else f"{self.time_offset_s:.4g}"
        return (f"StreamResult({self.moments!r}, segments={self.n_segments}, gaps={len(self.gaps)}, "
                f"offset={off})")


# --------------------------------------------------------------------------- helpers


class _CoMoments:
    """Mergeable n, means and central co-moments of a pair (a, b), plus sum b^2."""

    __slots__ = ("n", "ma", "mb", "saa", "sbb", "sab", "b2")

    def __init__(self):
        self.n, self.ma, self.mb, self.saa, self.sbb, self.sab, self.b2 = 0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0

    def add(self, a, b):
        n2 = a.size
        if n2 == 0:
            return
        ma2, mb2 = float(a.mean()), float(b.mean())
        da, db = a - ma2, b - mb2
        saa2, sbb2, sab2 = float((da * da).sum()), float((db * db).sum()), float((da * db).sum())
        self.b2 += float((b * b).sum())
        n1 = self.n
        n = n1 + n2
        dA, dB = ma2 - self.ma, mb2 - self.mb
        f = n1 * n2 / n
        self.saa += saa2 + dA * dA * f
        self.sbb += sbb2 + dB * dB * f
        self.sab += sab2 + dA * dB * f
        self.ma += dA * n2 / n
        self.mb += dB * n2 / n
        self.n = n

    def sync(self, delta, sd):
        """var(a - delta b) (ddof 1; 0 for one pair) + mean(b^2) sd^2."""
        if self.n == 0:
            return None
        v = (self.saa - 2.0 * delta * self.sab + delta * delta * self.sbb) / (self.n - 1) if self.n > 1 else 0.0
        return float(max(v, 0.0) + self.b2 / self.n * (sd or 0.0) ** 2)


def _rate_energy(t, h):
    """Integral over the record of (r - mean r)^2 dt (deg^2/s), r the ~1 s central rate: the
    denominator of the offset regression, i.e. the information a block carries on the offset."""
    p = _al._median_period(t)
    if not (p > 0):
        return 0.0
    om, ok, _ = _al._central_rate(t, _al._unwrap360(h), _al.DEFAULT_GAP_PERIODS * p, period=p)
    r = om[ok]
    return float(np.sum((r - r.mean()) ** 2) * p) if r.size > 1 else 0.0


class _OffsetBlocks:
    """Clock-offset estimate over consecutive blocks of reference time (module docstring).

    Fed raw (unshifted) chunks: channel 0 tested, 1 reference."""

    def __init__(self, max_offset_s, block_s):
        self.max_offset_s = float(max_offset_s)
        self.B = float(block_s)
        self.M = 1.5 * self.max_offset_s + 1.0
        self.buf = ([], [])
        self.first = [None, None]
        self.raw_last = [-np.inf, -np.inf]
        self.last = [-np.inf, -np.inf]
        self.end = [None, None]
        self.a0 = None
        self.k = 0
        self.held = 0
        self.peak = 0
        self.ests: list = []
        self.failed = 0

    def feed(self, i, t, h):
        if t.size == 0:
            return
        if self.first[i] is None:
            self.first[i] = float(t[0])
        self.raw_last[i] = float(t[-1])
        o = 1 - i
        lo = self.first[o] - self.M if self.first[o] is not None else -np.inf
        hi = self.end[o] + self.M if self.end[o] is not None else np.inf
        if t[0] < lo or t[-1] > hi:
            m = (t >= lo) & (t <= hi)
            t, h = t[m], h[m]
        if t.size:
            self.buf[i].append((t, h))
            self.last[i] = float(t[-1])
            self.held += t.size
        if self.a0 is None and self.first[o] is not None:
            self.a0 = max(self.first)
            for c in (0, 1):  # samples that came before the other channel's first one
                self._keep(c, self.first[1 - c] - self.M, np.inf)
        self.peak = max(self.peak, self.held)
        self._cut()

    def done(self, i):
        self.end[i] = self.raw_last[i]
        o = 1 - i
        if self.end[i] > -np.inf:
            self._keep(o, -np.inf, self.end[i] + self.M)

    def _arrays(self, c, hi=np.inf):
        """Copy of the held samples of channel c with t < hi (the chunk list is left as is)."""
        ts, hs = [], []
        for t, h in self.buf[c]:
            if t[0] >= hi:
                break
            z = t.size if t[-1] < hi else int(np.searchsorted(t, hi, side="left"))
            ts.append(t[:z])
            hs.append(h[:z])
        if not ts:
            return np.zeros(0), np.zeros(0)
        return np.concatenate(ts), np.concatenate(hs)

    def _keep(self, c, lo, hi):
        """Drop the held samples of channel c outside [lo, hi] (partial chunks are copied so
        that no view keeps a whole chunk alive)."""
        out = []
        for t, h in self.buf[c]:
            if t[-1] < lo or t[0] > hi:
                continue
            if t[0] < lo or t[-1] > hi:
                a, z = np.searchsorted(t, lo, side="left"), np.searchsorted(t, hi, side="right")
                t, h = t[a:z].copy(), h[a:z].copy()
            if t.size:
                out.append((t, h))
        self.buf[c][:] = out
        self.held = sum(t.size for b in self.buf for t, _ in b)

    def _cut(self):
        if self.a0 is None:
            return
        while True:
            reach = min(self.last[1], self.last[0] - self.M)
            k = self.k + 1
            if reach < self.a0 + max(k + 1, 3) * self.B:
                return
            e = self.a0 + k * self.B
            tt, ht = self._arrays(0, e + self.M)
            tr, hr = self._arrays(1, e)
            self._estimate(tt, ht, tr, hr)
            del tt, ht, tr, hr
            self._keep(0, e - self.M, np.inf)
            self._keep(1, e, np.inf)
            self.k = k

    def _estimate(self, tt, ht, tr, hr):
        if tt.size < 2 or tr.size < 2:
            self.failed += 1
            return
        try:
            d, sd = _al._offset_core(tt, ht, tr, hr, self.max_offset_s)
        except ValueError:
            self.failed += 1
            return
        if not math.isfinite(d):
            self.failed += 1
            return
        self.ests.append((float(d), float(sd), _rate_energy(tr, hr)))

    def finish(self):
        """(estimate, sd) with None where not available."""
        tt, ht = self._arrays(0)
        tr, hr = self._arrays(1)
        if tt.size or tr.size:
            self._estimate(tt, ht, tr, hr)
        self.buf[0][:], self.buf[1][:] = [], []
        self.held = 0
        e = self.ests
        if not e:
            return None, None
        if len(e) == 1:
            d, sd = e[0][0], e[0][1]
        elif len(e) == 2:
            sds = np.array([x[1] for x in e])
            ds = np.array([x[0] for x in e])
            if np.all(np.isfinite(sds)) and np.all(sds > 0):
                w = 1.0 / sds ** 2
                d, sd = float(np.sum(w * ds) / w.sum()), float(1.0 / math.sqrt(w.sum()))
            else:
                d, sd = float(ds.mean()), float("nan")
        else:
            ds = np.array([x[0] for x in e])
            w = np.array([x[2] for x in e])
            if not np.all(w > 0):
                w = np.ones(ds.size)
            # weighted batch means: var(d_i) ~ s^2 / w_i, var(mean) = s^2 / sum w
            d = float(np.sum(w * ds) / w.sum())
            sd = float(math.sqrt(np.sum(w * (ds - d) ** 2) / ((ds.size - 1) * w.sum())))
        return d, (sd if math.isfinite(sd) else None)


class _Chan:
    """A buffered channel of a stream (stamps shifted by ``shift``; raw chunks go to ``sink``)."""

    def __init__(self, it, shift, sink=None):
        self.it = iter(it)
        self.shift = shift
        self.sink = sink  # (callable(t, h), callable()) or None
        self.t = np.zeros(0)
        self.h = np.zeros(0)
        self.flag = np.zeros(0, dtype=bool)  # used / taken
        self.done = False
        self.first = None
        self.last_seen = None
        self.gs: list = []
        self.ge: list = []
        self.period = None

    def pull(self, max_gap=None):
        try:
            t, h = next(self.it)
        except StopIteration:
            self.done = True
            if self.sink is not None:
                self.sink[1]()
            return False
        if self.sink is not None:
            self.sink[0](t, h)
        t = t - self.shift if self.shift != 0.0 else t
        if self.first is None:
            self.first = float(t[0])
            if t.size > 1:
                self.period = _al._median_period(t)
        if max_gap is not None:
            self._gaps(t, max_gap)
        self.last_seen = float(t[-1])
        self.t = np.concatenate([self.t, t])
        self.h = np.concatenate([self.h, h])
        self.flag = np.concatenate([self.flag, np.zeros(t.size, dtype=bool)])
        return True

    def _gaps(self, t, max_gap):
        tt = t if self.last_seen is None else np.concatenate([[self.last_seen], t])
        gs, ge, _ = _al._gap_intervals(tt, max_gap)
        self.gs.extend(gs.tolist())
        self.ge.extend(ge.tolist())

    @property
    def last(self):
        return self.t[-1] if self.t.size else (self.last_seen if self.last_seen is not None else -np.inf)

    def gap_arrays(self):
        return np.asarray(self.gs, dtype=float), np.asarray(self.ge, dtype=float)


def _rate_terms(rt, rh, ridx, dt, x, *, kr, max_gap, period, compensate, acc, block=1 << 17):
    """Rate compensation of the pairs x (reference indices ridx into rt, rh; dt = t_tested -
    t_ref) and their sync-share terms (into acc), in blocks of pairs over a slice of the
    reference that holds every window (small temporaries). Returns x, n_comp, n_uncomp and
    the sum of 2 dt^2 / span^2 over the compensated pairs."""
    x = np.array(x, dtype=float)
    n_comp = n_uncomp = 0
    nf = 0.0
    for s0 in range(0, ridx.size, block):
        sl = slice(s0, s0 + block)
        ri = ridx[sl]
        a = max(int(ri.min()) - kr - 1, 0)
        b = min(int(ri.max()) + kr + 2, rt.size)
        tw, uw = rt[a:b], _al._unwrap360(rh[a:b])
        ri = ri - a
        om, okc, sp = _al._central_rate(tw, uw, max_gap, period=period)
        om, ok, sp = om[ri], okc[ri], sp[ri]
        # the rate of a pair (as align): the central rate where its window is valid, else the
        # gradient of the unwrapped reference
        grad = _al._gradient(uw, tw)[ri] if tw.size > 1 else np.zeros(ri.size)
        rate = np.where(ok, om, grad)
        d = dt[sl]
        e = d
        if compensate:
            x[sl] = _al._wrap180_owned(np.subtract(x[sl], np.where(ok, om * d, 0.0)))
            nc = int(np.count_nonzero(ok))
            n_comp += nc
            n_uncomp += int(ok.size - nc)
            if nc:
                nf += float(np.sum(2.0 * d[ok] ** 2 / sp[ok] ** 2))
            e = np.where(ok, 0.0, d)
        acc.add(rate * e, rate)
    return x, n_comp, n_uncomp, nf


def _estimate_pass(tested_path, reference_path, tk, rk, chunk_bytes, est):
    """First pass of offset='auto': feed both files in time lockstep to the estimator."""
    from .readers import HeadingChunks

    its = [iter(HeadingChunks(tested_path, chunk_bytes=chunk_bytes, **tk)),
           iter(HeadingChunks(reference_path, chunk_bytes=chunk_bytes, **rk))]
    last = [-np.inf, -np.inf]
    done = [False, False]
    while not all(done):
        i = 0 if (done[1] or (not done[0] and last[0] <= last[1])) else 1
        try:
            t, h = next(its[i])
        except StopIteration:
            done[i] = True
            est.done(i)
            continue
        est.feed(i, t, h)
        last[i] = float(t[-1])


# --------------------------------------------------------------------------- stream_moments


def stream_moments(tested_path, reference_path, *, tolerance_s=None, max_gap_s=None, offset="none",
                   interpolate=False, compensate_rate=True, max_offset_s=_al.DEFAULT_MAX_OFFSET_S,
                   tested_kw=None, reference_kw=None, chunk_bytes=8 << 20, offset_s=None,
                   offset_block_s=OFFSET_BLOCK_S) -> StreamResult:
    """Align two large logs chunk by chunk and accumulate the moments of x = tested - reference.

    The pairing, gap, accounting, clock-offset and rate-compensation rules are those of
    :func:`headcheck.align.align` (same cores), so with the same ``tolerance_s``,
    ``max_gap_s`` and applied offset the moments and counts equal the in-memory ones (to
    rounding), whatever ``chunk_bytes``. Memory does not grow with file length (see the
    module docstring for the buffers and the block-wise offset estimate).

    Parameters
    ----------
    tested_path, reference_path : str or PathLike
        Stamped NMEA or CSV/TSV logs (see :class:`headcheck.readers.HeadingChunks`).
    tolerance_s : float, optional
        Largest stamp difference of a pair. Default: 0.5 x the faster channel's median period,
        taken from the first chunk of each file.
    max_gap_s : float, optional
        A step longer than this in either channel is a gap. Default: 3 x the slower channel's
        median period (first chunk).
    offset : "none" | "auto" | float
        Clock offset (tested - reference, s) to apply. "none" (default) estimates and reports
        it without applying it (one pass); "auto" applies the estimate (two passes over the
        files); a number is applied as given (and the estimate is still reported).
    interpolate : bool
        Interpolate the faster channel at the slower one's stamps (no rate compensation then).
    compensate_rate : bool
        Remove omega_ref x (t_tested - t_ref) from each nearest pair (default), omega_ref from
        a ~``RATE_SPAN_S`` central difference of the reference that leaves the paired sample
        out; pairs whose window meets a gap or an edge are counted as ``rate_uncompensated``.
    max_offset_s : float
        Search window of the offset estimate (+- s).
    tested_kw, reference_kw : dict, optional
        Keyword arguments of :class:`headcheck.readers.HeadingChunks` (format, columns, unit...).
    chunk_bytes : int
        Bytes read per chunk.
    offset_s : float, optional
        Backward-compatible spelling of a numeric ``offset`` (applied as given).
    offset_block_s : float
        Length of the blocks of reference time on which the offset is estimated (s).

    Returns
    -------
    StreamResult

    Raises
    ------
    InputError
        A log has no samples, there are no pairs, or ``offset="auto"`` and the offset cannot be
        estimated.

    Examples
    --------
    >>> import numpy as np, tempfile, os
    >>> d = tempfile.mkdtemp()
    >>> h = lambda s: (100 + 20 * np.sin(s / 15)) % 360
    >>> for name, dt, bias in (("a.csv", 0.0, 0.1), ("b.csv", 0.05, 0.0)):  # stamps 0.05 s apart
    ...     t = np.arange(0, 600, 0.2) + dt
    ...     with open(os.path.join(d, name), "w") as f:
    ...         _ = f.write("time,heading\\n" + "".join(f"{x:.3f},{(h(x) + bias) % 360:.5f}\\n" for x in t))
    >>> r = stream_moments(os.path.join(d, "a.csv"), os.path.join(d, "b.csv"), tolerance_s=0.1)
    >>> r.moments.n, round(r.moments.mean, 3), r.rate_compensated > 2900
    (3000, 0.1, True)
    """
    from .readers import HeadingChunks

    if offset_s is not None:
        if not (isinstance(offset, str) and offset == "none"):
            raise ValueError("give the offset either as offset= or as offset_s=, not both")
        offset = float(offset_s)
    if isinstance(offset, str):
        if offset not in ("none", "auto"):
            raise ValueError(f"offset must be 'none', 'auto' or seconds, got {offset!r}")
    else:
        offset = float(offset)
    if not (offset_block_s > 0):
        raise ValueError("offset_block_s must be > 0")
    tk = dict(tested_kw or {})
    rk = dict(reference_kw or {})
    pair_name = f"{tested_path} vs {reference_path}"

    est = _OffsetBlocks(max_offset_s, offset_block_s)
    est_peak = 0
    if offset == "auto":
        _estimate_pass(tested_path, reference_path, tk, rk, chunk_bytes, est)
        t_off, t_off_sd = est.finish()
        est_peak = est.peak
        if t_off is None:
            raise InputError(pair_name, "offset='auto' but the clock offset cannot be estimated")
        applied = float(t_off)
        sinks = (None, None)
    else:
        applied = 0.0 if offset == "none" else float(offset)
        sinks = ((lambda t, h: est.feed(0, t, h), lambda: est.done(0)),
                 (lambda t, h: est.feed(1, t, h), lambda: est.done(1)))

    rt = HeadingChunks(tested_path, chunk_bytes=chunk_bytes, **tk)
    rr = HeadingChunks(reference_path, chunk_bytes=chunk_bytes, **rk)
    A = _Chan(rt, applied, sinks[0])
    B = _Chan(rr, 0.0, sinks[1])
    A.pull()
    B.pull()
    if A.first is None or B.first is None:
        raise InputError(pair_name, "a log has no samples")
    p_t, p_r = A.period or np.nan, B.period or np.nan
    slow_is_tested = p_t > p_r
    S, F = (A, B) if slow_is_tested else (B, A)
    p_fast, p_slow = (p_r, p_t) if slow_is_tested else (p_t, p_r)
    tol = _al.DEFAULT_TOL_FRACTION * p_fast if tolerance_s is None else float(tolerance_s)
    max_gap = _al.DEFAULT_GAP_PERIODS * p_slow if max_gap_s is None else float(max_gap_s)
    if not (tol >= 0 and max_gap > 0):
        raise ValueError("tolerance_s must be >= 0 and max_gap_s > 0")
    compensate = bool(compensate_rate) and not interpolate
    # k of the central difference (as _central_rate computes it from the period) and the
    # widest time span of a valid window: t[i+k] - t[i-k] <= 2 k p + max_gap
    kr = (_al._central_k(p_r) if hasattr(_al, "_central_k")
          else max(1, int(round(0.5 * _al.RATE_SPAN_S / p_r))) if p_r > 0 else 1)
    w_rate = (2 * kr * p_r if p_r > 0 else 0.0) + max_gap
    # gaps of the first chunks
    for C in (A, B):
        C.last_seen = None
        C._gaps(C.t, max_gap)
        C.last_seen = float(C.t[-1])
    guard = 3.0 * tol + 2.0 * max_gap + w_rate + 1e-9
    lo = max(A.first, B.first) - tol
    mom = Moments.empty()
    sync_acc = _CoMoments()
    cnt_s: dict = {}
    cnt_f: dict = {}
    used_s = used_f = 0
    n_seg = 0
    last_tp = None
    wsum = 0.0
    n_comp = n_uncomp = 0
    nf_sum = 0.0
    peak = 0
    ref_is_slow = not slow_is_tested
    hist_t, hist_h = np.zeros(0), np.zeros(0)  # finalised slower samples kept for rate windows

    def add(d, st):
        for k, v in _al._count_status(st).items():
            d[k] = d.get(k, 0) + v

    def classify_f(tf, flag, hi):
        st = np.full(tf.size, 3, dtype=np.int8)
        st[(tf < lo) | (tf > hi)] = 1
        gs, ge = S.gap_arrays()
        st[(st == 3) & _al._inside(tf, gs, ge)] = 2
        st[flag] = 0
        return st

    while True:
        # keep both channels ahead of the cutoff
        while not (S.done and F.done):
            need_s = not S.done and (F.done or S.last <= F.last)
            C = S if need_s else F
            if C.done:
                C = F if C is S else S
            C.pull(max_gap)
            if (S.done or S.last - guard > (F.last if not F.done else -np.inf)) and \
               (F.done or F.last - guard > (S.last if not S.done else -np.inf)):
                break
            if (not S.done and not F.done and min(S.last, F.last) - guard > (S.t[0] if S.t.size else np.inf)):
                break
        final = S.done and F.done
        lasts = [C.last for C in (S, F) if not C.done]
        cutoff = np.inf if final else min(lasts) - guard
        hi = np.inf
        for C, O in ((S, F), (F, S)):
            if C.done and (O.done or O.last_seen >= C.last_seen):
                hi = min(hi, C.last_seen + tol)
        peak = max(peak, S.t.size + F.t.size + hist_t.size)
        if S.t.size:
            r = _al._pair_core(S.t, S.h, F.t, F.h, slow_is_tested=slow_is_tested, tol=tol, max_gap=max_gap,
                               interpolate=interpolate, lo=lo, hi=hi, taken_f=None if interpolate else F.flag)
            fin_s = S.t < cutoff
            pm = fin_s[r["sel"]]
            x = r["x"][pm]
            jf = r["jf"][pm]
            if interpolate:
                F.flag[jf] = True
                ff = r["ff"][pm]
                F.flag[jf[ff > 0] + 1] = True
                wsum += float(np.sum(r["wfactor"][pm]))
            else:
                F.flag[jf] = True
            if x.size:
                # the reference around the finalised pairs (with the rate history if it is S)
                if ref_is_slow:
                    rt_b = S.t if not hist_t.size else np.concatenate([hist_t, S.t])
                    rh_b = S.h if not hist_h.size else np.concatenate([hist_h, S.h])
                    ridx = r["sel"][pm].astype(np.int64) + hist_t.size
                else:
                    rt_b, rh_b, ridx = F.t, F.h, jf.astype(np.int64)
                x, nc, nu, nf = _rate_terms(rt_b, rh_b, ridx, r["dt"][pm], x, kr=kr, max_gap=max_gap,
                                            period=p_r, compensate=compensate, acc=sync_acc)
                n_comp += nc
                n_uncomp += nu
                nf_sum += nf
            mom = mom.merge(Moments.from_array(x))
            tp = r["tp"][pm]
            if tp.size:
                gsa, gea = S.gap_arrays()
                gfa, gfe = F.gap_arrays()
                tpp = tp if last_tp is None else np.concatenate([[last_tp], tp])
                segs = _al._segments(tpp, max_gap, [(gsa, gea), (gfa, gfe)])
                n_seg += len(segs) - (0 if last_tp is None else 1)
                last_tp = float(tp[-1])
            st = r["status_s"][fin_s]
            used_s += int(np.count_nonzero(st == 0))
            add(cnt_s, st)
            keep = ~fin_s
            if ref_is_slow and not final:
                ht_ = np.concatenate([hist_t, S.t[fin_s]])
                hh_ = np.concatenate([hist_h, S.h[fin_s]])
                k0 = int(np.searchsorted(ht_, cutoff - guard))
                hist_t, hist_h = ht_[k0:], hh_[k0:]
            S.t, S.h, S.flag = S.t[keep], S.h[keep], S.flag[keep]
        # drop faster samples no longer needed (keep one before the window for gap detection)
        if final:
            k = F.t.size
        else:
            k = max(int(np.searchsorted(F.t, cutoff - guard)) - 1, 0)
        if k:
            st = classify_f(F.t[:k], F.flag[:k], hi)
            used_f += int(np.count_nonzero(st == 0))
            add(cnt_f, st)
            F.t, F.h, F.flag = F.t[k:], F.h[k:], F.flag[k:]
        if final:
            break
    if offset != "auto":
        est_peak = est.peak
        t_off, t_off_sd = est.finish()
    names = ("tested", "reference") if slow_is_tested else ("reference", "tested")
    sum_t, sum_r = rt.summary(), rr.summary()
    rejected = {}
    for name, summ in (("tested", sum_t), ("reference", sum_r)):
        d = dict(summ.rejected)
        for k2, v in (cnt_s if names[0] == name else cnt_f).items():
            d[k2] = d.get(k2, 0) + v
        rejected[name] = d
    used = {names[0]: used_s, names[1]: used_f}
    hi = min(S.last_seen, F.last_seen) + tol
    gaps = []
    for name, C, p in (("tested", A, p_t), ("reference", B, p_r)):
        for a, b in zip(C.gs, C.ge):
            if b < lo or a > hi:
                continue
            gaps.append({"channel": name, "start_s": float(a), "end_s": float(b), "duration_s": float(b - a),
                         "samples_lost": int(max(round((b - a) / p) - 1, 0))})
    gaps.sort(key=lambda g: g["start_s"])
    if mom.n == 0:
        raise InputError(pair_name, "no sample pairs (no time overlap or no match within tolerance)")
    sync = sync_acc.sync(t_off - applied, t_off_sd) if t_off is not None else None
    return StreamResult(moments=mom, n_segments=n_seg, gaps=gaps, method="interp" if interpolate else "nearest",
                        tolerance_s=tol, max_gap_s=max_gap, offset_applied_s=float(applied),
                        slower="tested" if slow_is_tested else "reference", used=used, rejected=rejected,
                        interpolation_variance_factor=(wsum / mom.n) if interpolate else None,
                        tested=sum_t.to_dict(), reference=sum_r.to_dict(), peak_buffer=int(max(peak, est_peak) if offset == "auto" else peak + est_peak),
                        time_offset_s=t_off, time_offset_sd_s=t_off_sd, sync_variance=sync,
                        rate_compensated=n_comp, rate_uncompensated=n_uncomp,
                        rate_noise_factor=(nf_sum / n_comp) if n_comp else None,
                        offset_blocks=len(est.ests), offset_blocks_failed=est.failed)
