"""Streaming alignment: the moments of x = tested - reference over two logs read chunk by chunk.

:func:`stream_moments` gives what :func:`headcheck.align.align` gives for the moments of x,
its accounting, the clock-offset estimate, the synchronisation share and the stamp-mismatch
rate compensation, with memory that does not grow with file length. It uses the same
rules as the in-memory path, through their public homes: :func:`headcheck.align.pairing.pair_samples`
(the pairing), :mod:`headcheck.align.gaps` (the gap rule), :func:`headcheck.align.rate.compensate`
(rates and compensation) and :func:`headcheck.align.offset.estimate_offset_arrays` (the offset).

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
  x - omega_ref (t_tested - t_ref) with omega_ref from ``rate.central_rate`` evaluated on the
  buffered reference with ``period`` fixed to the median period of the reference's first
  chunk, so k does not depend on the buffer. Pairs whose window meets a gap or a record edge
  are left as they are and counted (``rate_uncompensated``); ``rate_noise_factor`` is the
  mean of 2 dt^2 / span^2 over the compensated pairs.
* **Clock offset.** Estimated with ``offset.estimate_offset_arrays`` on consecutive blocks of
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
  ``estimate_offset_arrays`` on the whole record, i.e. those of ``align`` when both logs start
  together. Two successful blocks (others failed) are combined by inverse variance. Blocks
  that cannot give an estimate (no motion, a gap, too short) are counted
  (``offset_blocks_failed``). Held memory: at most 3 blocks (1 h by default: 0.54 M samples
  at 100 + 50 Hz), then at most 2 blocks plus a chunk. The offset blocks are cut at fixed
  times, so the estimate does not depend on the chunk size either.
* **One engine.** :func:`stream_moments` (files, chunk by chunk) and :class:`LiveAligner`
  (samples as they arrive, ``headcheck watch``) feed the same incremental engine, so both give
  what align() gives, whatever the chunk sizes.
* **Streaming diagnostics** (``diagnostics=True``): block summaries (batch means), the
  autocovariance within segments to ``acov_max_lag_s`` (exact lag sums, one FFT per batch of
  pairs against the segment's tail), n_eff and the correlation-aware D(D~_x) from it, the
  non-overlapping Allan deviation at octave taus, and the sinusoid at the Schuler period by a
  least-squares projection; :data:`LEFT_OUT` names what the in-memory diagnostics add.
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

from .align import gap_record, gaps, pairing, rate
from .align import offset as offset_est
from .errors import InputError
from .stats import Moments
from .jsonout import clean as _f  # NaN/inf -> None: the one JSON rule



__all__ = ["stream_moments", "StreamResult", "StreamDiagnostics", "BlockSummary", "LiveAligner", "LEFT_OUT",
           "OFFSET_BLOCK_S", "ACOV_MAX_LAG_S"]

#: Default length (s of reference time) of the blocks on which the clock offset is estimated.
OFFSET_BLOCK_S = 1200.0


# --------------------------------------------------------------------------- result


@dataclass(frozen=True, repr=False)
class BlockSummary:
    """(n, mean, M2) of consecutive blocks of pairs (``block`` pairs each; adjacent blocks are
    merged, doubling ``block``, so that there are at most 2 x 4096): batch-means n_eff and
    D(D~_x), or decorrelated block statistics for a sequential test.

    Attributes
    ----------
    block : int
        Pairs per block (the last complete blocks may hold fewer after a merge of an odd count).
    n, mean, m2 : ndarray
        Per complete block: pairs, mean of x (deg), sum of squared deviations from the block
        mean (deg^2).
    """

    block: int
    n: np.ndarray
    mean: np.ndarray
    m2: np.ndarray

    @property
    def n_blocks(self) -> int:
        return int(self.n.size)

    def to_dict(self) -> dict:
        return {"block": int(self.block), "n_blocks": self.n_blocks}

    def __repr__(self) -> str:
        return f"BlockSummary({self.n_blocks} blocks of {self.block})"


@dataclass(frozen=True, repr=False)
class StreamDiagnostics:
    """The diagnostics that streaming summaries allow (:func:`stream_moments`).

    Attributes
    ----------
    n : int
        Pairs summarised.
    max_lag : int
        Largest lag of the autocovariance (pairs).
    autocovariance : ndarray
        gamma(0..max_lag) of x (deg^2), biased, lag products within segments (the estimator
        of :func:`headcheck.stats.autocorr.autocovariance`).
    tau_x, n_eff : float
        Integrated time of x for the mean (Geyer's initial sequence) and n / tau_x.
    tau_var, var_dx : float
        Sokal's integrated time for the variance (Gaussian formula, rho^2) and the
        correlation-aware D(D~_x) = (mu4 - mu2^2) / n x tau_var (deg^4).
    var_dx_iid : float
        (11): 2 D~_x^2 / n.
    n_eff_batch, var_dx_batch : float
        The same from the block summaries (batch means), as a check.
    window_converged : bool
        Sokal's window was reached within max_lag (False: tau_var is a lower bound).
    allan_taus_s, allan_adev, allan_count : tuple
        Non-overlapping Allan deviation of x at octave taus within segments (deg), and the
        number of differences behind each.
    schuler_period_s, schuler_amplitude, schuler_amplitude_sd, schuler_phase_rad : float
        Least-squares sinusoid of x at the Schuler period (deg); the sd is the white-noise sd
        scaled by tau_x.
    schuler_p_value : float
        p of "no oscillation at the Schuler period": the Wald statistic of the two fitted
        components, chi^2_2 under it, p = exp(-W / 2); NaN for a run shorter than one period.
        tau_x is that of x with the oscillation in it, so the covariance is too large and the
        test conservative.
    left_out : tuple of str
        The diagnostics of the in-memory path that streaming does not compute, with why.
    """

    n: int
    max_lag: int
    autocovariance: np.ndarray
    tau_x: float
    n_eff: float
    tau_var: float
    var_dx: float
    var_dx_iid: float
    n_eff_batch: float
    var_dx_batch: float
    window_converged: bool
    allan_taus_s: tuple
    allan_adev: tuple
    allan_count: tuple
    schuler_period_s: float
    schuler_amplitude: float
    schuler_amplitude_sd: float
    schuler_phase_rad: float
    left_out: tuple
    schuler_p_value: float = float("nan")

    def to_dict(self) -> dict:
        from .jsonout import clean

        d = {f: getattr(self, f) for f in (
            "n", "max_lag", "tau_x", "n_eff", "tau_var", "var_dx", "var_dx_iid", "n_eff_batch", "var_dx_batch",
            "window_converged", "allan_taus_s", "allan_adev", "allan_count", "schuler_period_s",
            "schuler_amplitude", "schuler_amplitude_sd", "schuler_phase_rad", "schuler_p_value", "left_out")}
        d["autocovariance"] = self.autocovariance
        return clean(d)

    def __repr__(self) -> str:
        return (f"StreamDiagnostics(n={self.n}, n_eff={self.n_eff:.4g}, tau_var={self.tau_var:.3g}, "
                f"schuler={self.schuler_amplitude:.3g}+-{self.schuler_amplitude_sd:.2g})")


#: What the streaming path leaves out of the in-memory diagnostics, and why.
LEFT_OUT = (
    "stationarity: the piecewise and unit-root tests need the whole series (or its pieces' "
    "autocovariances at every lag)",
    "error_law: the law test needs the pooled autocovariances of x^2 and x^3 as well",
    "periodic components other than the Schuler period (daily, wave band): the candidate "
    "search needs the whole spectrum",
    "removal of the periodic components before the correlation-aware D(D~_x)",
    "overlapping Allan deviation: the non-overlapping one (same expectation, larger spread) "
    "is given instead",
)


@dataclass(frozen=True, repr=False)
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
    blocks : BlockSummary or None
        Block summaries of x (batch means).
    diagnostics : StreamDiagnostics or None
        The streaming diagnostics (None when not asked for).
    left_out : tuple of str
        Diagnostics of the in-memory path not computed here.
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
    blocks: BlockSummary | None = None
    diagnostics: StreamDiagnostics | None = None
    left_out: tuple = ()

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
            "blocks": self.blocks.to_dict() if self.blocks is not None else None,
            "diagnostics": self.diagnostics.to_dict() if self.diagnostics is not None else None,
            "left_out": list(self.left_out),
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
    p = gaps.median_period(t)
    if not (p > 0):
        return 0.0
    om, ok, _ = rate.central_rate(t, rate.unwrap(h), gaps.max_gap(p), period=p)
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
        self._prov = None
        self._pool = None
        self._fut = None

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
            self._submit(tt, ht, tr, hr)
            del tt, ht, tr, hr
            self._keep(0, e - self.M, np.inf)
            self._keep(1, e, np.inf)
            self.k = k

    def _one(self, tt, ht, tr, hr):
        """(estimate, sd, rate energy) of one block, or None."""
        if tt.size < 2 or tr.size < 2:
            return None
        try:
            e = offset_est.estimate_offset_arrays(tt, ht, tr, hr, self.max_offset_s)
        except ValueError:
            return None
        if not math.isfinite(e.offset_s):
            return None
        return (float(e.offset_s), float(e.sd_s), _rate_energy(tr, hr))

    def _estimate(self, tt, ht, tr, hr):
        self._collect()
        self._add(self._one(tt, ht, tr, hr))

    def _add(self, e):
        if e is None:
            self.failed += 1
        else:
            self.ests.append(e)

    def _submit(self, tt, ht, tr, hr):
        """Estimate a cut block on a worker thread (numpy and the kernels release the GIL), beside
        the reading and pairing, so not cut into pieces itself (as align's offset thread:
        :func:`headcheck.align.offset.alone`); at most one block in flight, results kept in
        block order."""
        self._collect()
        if self._pool is None:
            from concurrent.futures import ThreadPoolExecutor

            self._pool = ThreadPoolExecutor(1, thread_name_prefix="headcheck-offset-blocks")
        self._fut = self._pool.submit(offset_est.alone, self._one, tt, ht, tr, hr)

    def _collect(self, wait=True):
        if self._fut is not None and (wait or self._fut.done()):
            f, self._fut = self._fut, None
            self._add(f.result())

    def close(self):
        self._collect()
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None

    def current(self):
        """(estimate, sd) from the blocks cut so far, or before the first cut from the held
        samples (recomputed when they have grown by 5 %); nothing is changed. None, None if
        there is none."""
        self._collect(wait=False)
        if self.ests:
            return self._combine(self.ests)
        if self._prov is None or self.held > 1.05 * self._prov[0]:
            e = self._one(*self._arrays(0), *self._arrays(1))
            self._prov = (self.held, self._combine([e]) if e is not None else (None, None))
        return self._prov[1]

    def finish(self):
        """(estimate, sd) with None where not available."""
        tt, ht = self._arrays(0)
        tr, hr = self._arrays(1)
        if tt.size or tr.size:
            self._estimate(tt, ht, tr, hr)
        self.close()
        self.buf[0][:], self.buf[1][:] = [], []
        self.held = 0
        return self._combine(self.ests)

    @staticmethod
    def _combine(e):
        """(estimate, sd) of block estimates (module docstring), None, None without any."""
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


class _Side:
    """One buffered channel of a stream: stamps shifted by ``shift``, its gaps so far."""

    def __init__(self, shift=0.0):
        self.shift = float(shift)
        self.t = np.zeros(0)
        self.h = np.zeros(0)
        self.flag = np.zeros(0, dtype=bool)  # used / taken
        self.done = False
        self.first = None
        self.last_seen = None
        self.gs: list = []
        self.ge: list = []

    def append(self, t, h, max_gap=None):
        t = t - self.shift if self.shift != 0.0 else t
        if not t.size:
            return
        if self.first is None:
            self.first = float(t[0])
        if max_gap is not None:
            self.add_gaps(t, max_gap)
        self.last_seen = float(t[-1])
        self.t = np.concatenate([self.t, t])
        self.h = np.concatenate([self.h, h])
        self.flag = np.concatenate([self.flag, np.zeros(t.size, dtype=bool)])

    def add_gaps(self, t, max_gap):
        tt = t if self.last_seen is None else np.concatenate([[self.last_seen], t])
        gs, ge, _ = gaps.gap_intervals(tt, max_gap)
        self.gs.extend(gs.tolist())
        self.ge.extend(ge.tolist())

    @property
    def last(self):
        return self.t[-1] if self.t.size else (self.last_seen if self.last_seen is not None else -np.inf)

    def gap_arrays(self):
        return np.asarray(self.gs, dtype=float), np.asarray(self.ge, dtype=float)


#: Default largest lag (s of pair time) of the streaming autocovariance.
ACOV_MAX_LAG_S = 600.0

#: Finalised pairs collected before the streaming diagnostics process them (one FFT per batch):
#: this many times the largest lag (FFT work (batch + lag) log, transient memory ~ 60 bytes per
#: pair of the batch), and at least _DIAG_MIN_BATCH.
_DIAG_BATCH_LAGS = 4
_DIAG_MIN_BATCH = 1024


class _Diag:
    """The streaming diagnostics' accumulators, fed finalised pieces (module _stream_stats)."""

    def __init__(self, max_lag, schuler_period_s):
        from ._stream_stats import AllanPyramid, BlockMoments, LagSums, SineProjection

        self.blocks = BlockMoments()
        self.lags = LagSums(max_lag)
        self.allan = AllanPyramid()
        self.sine = SineProjection(schuler_period_s)
        self.pend: list = []
        self.npend = 0

    def add(self, x, t, new_segment):
        self.blocks.add(x)
        self.sine.add(x, t)
        self.pend.append((x, bool(new_segment)))
        self.npend += x.size
        if self.npend >= max(_DIAG_BATCH_LAGS * self.lags.L, _DIAG_MIN_BATCH):
            self.flush()

    def flush(self):
        """Feed the held pieces to the lag sums and the Allan pyramid, joining pieces of one segment."""
        run, new = [], False
        for x, ns in self.pend:
            if ns and run:
                self._feed(np.concatenate(run), new)
                run = []
            if not run:
                new = ns
            run.append(x)
        if run:
            self._feed(np.concatenate(run), new)
        self.pend, self.npend = [], 0

    def _feed(self, x, new_segment):
        self.lags.add(x, new_segment)
        self.allan.add(x, new_segment)

    def result(self, mom: Moments, pair_rate: float) -> StreamDiagnostics:
        from .stats.autocorr import initial_sequence, variance_time

        self.flush()
        nan = float("nan")
        n = int(mom.n)
        g = self.lags.autocovariance()
        if g.size and g[0] > 0:
            rho = g / g[0]
            tx = initial_sequence(rho)
            tv = variance_time(rho, n)
            tau_x, tau_var, conv = float(tx.tau), float(tv.tau), bool(tv.converged)
        else:
            tau_x = tau_var = nan
            conv = False
        mu2, mu4 = (mom.mu2, mom.mu4) if n > 1 else (nan, nan)
        var = mom.var if n > 1 else nan
        var_dx = (mu4 - mu2 * mu2) / n * tau_var if n > 1 else nan
        taus, adev, cnt = self.allan.result(pair_rate) if pair_rate > 0 else (np.zeros(0),) * 3
        amp, amp_sd, ph, _, amp_p = self.sine.fit(tau_x if math.isfinite(tau_x) else 1.0)
        return StreamDiagnostics(
            n=n, max_lag=int(self.lags.L), autocovariance=g, tau_x=tau_x, n_eff=n / tau_x if tau_x > 0 else nan,
            tau_var=tau_var, var_dx=float(var_dx), var_dx_iid=2.0 * var * var / n if n > 1 else nan,
            n_eff_batch=self.blocks.n_eff(var), var_dx_batch=self.blocks.var_of_var(), window_converged=conv,
            allan_taus_s=tuple(taus.tolist()), allan_adev=tuple(adev.tolist()),
            allan_count=tuple(int(c) for c in cnt), schuler_period_s=self.sine.period_s, schuler_amplitude=amp,
            schuler_amplitude_sd=amp_sd, schuler_phase_rad=ph, left_out=LEFT_OUT,
            schuler_p_value=amp_p)

    def block_summary(self) -> BlockSummary:
        B, n, mean, m2 = self.blocks.summary()
        return BlockSummary(B, n, mean, m2)


class _Engine:
    """The incremental alignment shared by :func:`stream_moments` and :class:`LiveAligner`.

    Samples are appended per channel (0 tested, 1 reference) in time order; :meth:`step`
    finalises every slower sample that both channels extend at least the guard beyond (see
    the module docstring), with align's rules from the public align modules."""

    def __init__(self, *, tolerance_s, max_gap_s, applied, interpolate, compensate_rate,
                 diagnostics=True, acov_max_lag_s=ACOV_MAX_LAG_S, schuler_period_s=None):
        self.A, self.B = _Side(applied), _Side(0.0)
        self.applied = float(applied)
        self.tolerance_s, self.max_gap_s = tolerance_s, max_gap_s
        self.interpolate = bool(interpolate)
        self.compensate = bool(compensate_rate) and not interpolate
        self.want_diag = bool(diagnostics)
        self.acov_max_lag_s = float(acov_max_lag_s)
        self.schuler_period_s = schuler_period_s
        self.configured = False
        self.mom = Moments.empty()
        self.sync_acc = _CoMoments()
        self.cnt_s: dict = {}
        self.cnt_f: dict = {}
        self.used_s = self.used_f = 0
        self.n_seg = 0
        self.last_tp = None
        self.wsum = 0.0
        self.n_comp = self.n_uncomp = 0
        self.nf_sum = 0.0
        self.peak = 0
        self.hist_t, self.hist_h = np.zeros(0), np.zeros(0)  # finalised slower samples kept for rate windows
        self.diag = None

    # -- feeding
    def add(self, i, t, h):
        C = (self.A, self.B)[i]
        C.append(np.asarray(t, dtype=float), np.asarray(h, dtype=float), self.max_gap if self.configured else None)
        if not self.configured and self.A.t.size >= 2 and self.B.t.size >= 2:
            self._configure()

    def set_done(self, i):
        (self.A, self.B)[i].done = True

    @property
    def buffered(self) -> int:
        return int(self.A.t.size + self.B.t.size)

    def _configure(self):
        A, B = self.A, self.B
        self.p_t, self.p_r = gaps.median_period(A.t), gaps.median_period(B.t)
        self.slow_is_tested = self.p_t > self.p_r
        self.S, self.F = (A, B) if self.slow_is_tested else (B, A)
        p_fast, p_slow = (self.p_r, self.p_t) if self.slow_is_tested else (self.p_t, self.p_r)
        self.tol = pairing.tolerance(p_fast, self.tolerance_s)
        self.max_gap = gaps.max_gap(p_slow, self.max_gap_s)
        if not (self.tol >= 0 and self.max_gap > 0):
            raise ValueError("tolerance_s must be >= 0 and max_gap_s > 0")
        # k of the central difference and the widest time span of a valid window
        self.kr = rate.central_k(self.p_r)
        w_rate = rate.window_span_max(self.p_r, self.max_gap)
        for C in (A, B):  # gaps of the first samples
            C.last_seen = None
            C.add_gaps(C.t, self.max_gap)
            C.last_seen = float(C.t[-1])
        self.guard = 3.0 * self.tol + 2.0 * self.max_gap + w_rate + 1e-9
        self.lo = max(A.first, B.first) - self.tol
        if self.want_diag:
            from .diagnostics.periodic import SCHULER_PERIOD_S

            lag = int(math.ceil(self.acov_max_lag_s / p_slow)) if p_slow > 0 else 1
            self.diag = _Diag(max(lag, 1), self.schuler_period_s or SCHULER_PERIOD_S)
        self.configured = True

    def _add_counts(self, d, st):
        for k, v in pairing.count_status(st).items():
            d[k] = d.get(k, 0) + v

    def _hi(self):
        S, F = self.S, self.F
        hi = np.inf
        for C, O in ((S, F), (F, S)):
            if C.done and (O.done or O.last_seen >= C.last_seen):
                hi = min(hi, C.last_seen + self.tol)
        return hi

    # -- finalising
    def step(self):
        """Finalise what both channels now extend the guard beyond (everything once both are done)."""
        if not self.configured:
            return
        S, F = self.S, self.F
        final = S.done and F.done
        lasts = [C.last for C in (S, F) if not C.done]
        cutoff = np.inf if final else min(lasts) - self.guard
        hi = self._hi()
        self.peak = max(self.peak, S.t.size + F.t.size + self.hist_t.size)
        if S.t.size:
            self._pair_slower(cutoff, hi, final)
        self._drop_faster(cutoff, hi, final)

    def _pair_slower(self, cutoff, hi, final):
        S, F = self.S, self.F
        r = pairing.pair_samples(S.t, S.h, F.t, F.h, slow_is_tested=self.slow_is_tested, tol=self.tol,
                                 max_gap=self.max_gap, interpolate=self.interpolate, lo=self.lo, hi=hi,
                                 taken_f=None if self.interpolate else F.flag)
        fin_s = S.t < cutoff
        pm = fin_s[r["sel"]]
        x = r["x"][pm]
        jf = r["jf"][pm]
        F.flag[jf] = True
        if self.interpolate:
            ff = r["ff"][pm]
            F.flag[jf[ff > 0] + 1] = True
            self.wsum += float(np.sum(r["wfactor"][pm]))
        if x.size:
            # the reference around the finalised pairs (with the rate history if it is S)
            if not self.slow_is_tested:
                rt_b = S.t if not self.hist_t.size else np.concatenate([self.hist_t, S.t])
                rh_b = S.h if not self.hist_h.size else np.concatenate([self.hist_h, S.h])
                ridx = r["sel"][pm].astype(np.int64) + self.hist_t.size
            else:
                rt_b, rh_b, ridx = F.t, F.h, jf.astype(np.int64)
            x, nc, nu, nf = _rate_terms(rt_b, rh_b, ridx, r["dt"][pm], x, kr=self.kr, max_gap=self.max_gap,
                                        period=self.p_r, compensate=self.compensate, acc=self.sync_acc)
            self.n_comp += nc
            self.n_uncomp += nu
            self.nf_sum += nf
        self.mom = self.mom.merge(Moments.from_array(x))
        tp = r["tp"][pm]
        if tp.size:
            self._segments(x, tp)
        st = r["status_s"][fin_s]
        self.used_s += int(np.count_nonzero(st == 0))
        self._add_counts(self.cnt_s, st)
        keep = ~fin_s
        if not self.slow_is_tested and not final:
            ht_ = np.concatenate([self.hist_t, S.t[fin_s]])
            hh_ = np.concatenate([self.hist_h, S.h[fin_s]])
            k0 = int(np.searchsorted(ht_, cutoff - self.guard))
            self.hist_t, self.hist_h = ht_[k0:], hh_[k0:]
        S.t, S.h, S.flag = S.t[keep], S.h[keep], S.flag[keep]

    def _segments(self, x, tp):
        """Count the segments of the new pairs and feed them, piece by piece, to the diagnostics."""
        gsa, gea = self.S.gap_arrays()
        gfa, gfe = self.F.gap_arrays()
        first = self.last_tp is None
        tpp = tp if first else np.concatenate([[self.last_tp], tp])
        segs = gaps.segments(tpp, self.max_gap, [(gsa, gea), (gfa, gfe)])
        self.n_seg += len(segs) - (0 if first else 1)
        self.last_tp = float(tp[-1])
        if self.diag is not None:
            off = 0 if first else 1
            for a, b in segs:
                a2, b2 = max(a - off, 0), b - off
                if b2 > a2:
                    self.diag.add(x[a2:b2], tp[a2:b2], new_segment=first or a > 0)

    def _drop_faster(self, cutoff, hi, final):
        """Count and drop the faster samples no longer needed (one kept before the window for
        gap detection)."""
        F = self.F
        k = F.t.size if final else max(int(np.searchsorted(F.t, cutoff - self.guard)) - 1, 0)
        if k:
            st = pairing.faster_status(F.t[:k], F.flag[:k], self.lo, hi, *self.S.gap_arrays())
            self.used_f += int(np.count_nonzero(st == 0))
            self._add_counts(self.cnt_f, st)
            F.t, F.h, F.flag = F.t[k:], F.h[k:], F.flag[k:]

    # -- results
    def gap_list(self):
        hi = min(self.S.last_seen, self.F.last_seen) + self.tol
        out = []
        for name, C, p in (("tested", self.A, self.p_t), ("reference", self.B, self.p_r)):
            for a, b in zip(C.gs, C.ge):
                if b < self.lo or a > hi:
                    continue
                out.append(gap_record(name, a, b, p))
        out.sort(key=lambda g: g["start_s"])
        return out

    def result(self, *, t_off, t_off_sd, reader_rejected, tested, reference, peak_buffer, offset_blocks,
               offset_blocks_failed) -> StreamResult:
        names = ("tested", "reference") if self.slow_is_tested else ("reference", "tested")
        rejected = {}
        for name in ("tested", "reference"):
            d = dict(reader_rejected.get(name, {}))
            for k2, v in (self.cnt_s if names[0] == name else self.cnt_f).items():
                d[k2] = d.get(k2, 0) + v
            rejected[name] = d
        used = {names[0]: self.used_s, names[1]: self.used_f}
        mom = self.mom
        sync = self.sync_acc.sync(t_off - self.applied, t_off_sd) if t_off is not None else None
        diag = None
        if self.diag is not None and mom.n:
            diag = self.diag.result(mom, 1.0 / max(self.p_t, self.p_r))  # pairs per second
        return StreamResult(
            moments=mom, n_segments=self.n_seg, gaps=self.gap_list(),
            method="interp" if self.interpolate else "nearest", tolerance_s=self.tol, max_gap_s=self.max_gap,
            offset_applied_s=self.applied, slower="tested" if self.slow_is_tested else "reference", used=used,
            rejected=rejected, interpolation_variance_factor=(self.wsum / mom.n) if self.interpolate and mom.n else None,
            tested=tested, reference=reference, peak_buffer=int(peak_buffer), time_offset_s=t_off,
            time_offset_sd_s=t_off_sd, sync_variance=sync, rate_compensated=self.n_comp,
            rate_uncompensated=self.n_uncomp, rate_noise_factor=(self.nf_sum / self.n_comp) if self.n_comp else None,
            offset_blocks=offset_blocks, offset_blocks_failed=offset_blocks_failed,
            blocks=self.diag.block_summary() if self.diag is not None else None, diagnostics=diag,
            left_out=LEFT_OUT if diag is not None else ())


def _rate_terms(rt, rh, ridx, dt, x, *, kr, max_gap, period, compensate, acc, block=1 << 17):
    """Rate compensation of the pairs x (reference indices ridx into rt, rh; dt = t_tested -
    t_ref) by :func:`headcheck.align.rate.compensate`, and their sync-share terms (into acc),
    in blocks of pairs over a slice of the reference that holds every window (small
    temporaries). Returns x, n_comp, n_uncomp and the sum of 2 dt^2 / span^2 over the
    compensated pairs."""
    x = np.array(x, dtype=float)
    n_comp = n_uncomp = 0
    nf = 0.0
    for s0 in range(0, ridx.size, block):
        sl = slice(s0, s0 + block)
        ri = ridx[sl]
        a = max(int(ri.min()) - kr - 1, 0)
        b = min(int(ri.max()) + kr + 2, rt.size)
        R = rate.compensate(x[sl], dt[sl], rt[a:b], rate.unwrap(rh[a:b]), ri - a, max_gap=max_gap,
                            period=period, enabled=compensate)
        x[sl] = R.x
        n_comp += R.n_compensated
        n_uncomp += R.n_uncompensated
        nf += R.noise_sum
        acc.add(R.rate * R.residual_dt, R.rate)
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
                   interpolate=False, compensate_rate=True, max_offset_s=offset_est.DEFAULT_MAX_OFFSET_S,
                   tested_kw=None, reference_kw=None, chunk_bytes=8 << 20, offset_s=None,
                   offset_block_s=OFFSET_BLOCK_S, diagnostics=True, acov_max_lag_s=ACOV_MAX_LAG_S) -> StreamResult:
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
    diagnostics : bool
        Also compute the streaming diagnostics (:class:`StreamDiagnostics`: block means,
        autocovariance to ``acov_max_lag_s``, n_eff, correlation-aware D(D~_x), Allan deviation
        at octave taus, the Schuler-period component); ``left_out`` lists the others.
    acov_max_lag_s : float
        Largest lag of the streaming autocovariance (s of pair time).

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
    if offset_s is not None:
        if not (isinstance(offset, str) and offset == "none"):
            raise ValueError("give the offset either as offset= or as offset_s=, not both")
        offset = float(offset_s)
    offset = _check_offset(offset)
    if not (offset_block_s > 0):
        raise ValueError("offset_block_s must be > 0")
    tk = dict(tested_kw or {})
    rk = dict(reference_kw or {})
    pair_name = f"{tested_path} vs {reference_path}"

    return _stream(tested_path, reference_path, tk, rk, pair_name, offset, tolerance_s=tolerance_s,
                   max_gap_s=max_gap_s, interpolate=interpolate, compensate_rate=compensate_rate,
                   max_offset_s=max_offset_s, chunk_bytes=chunk_bytes, offset_block_s=offset_block_s,
                   diagnostics=diagnostics, acov_max_lag_s=acov_max_lag_s)


def _stream(tested_path, reference_path, tk, rk, pair_name, offset, *, tolerance_s, max_gap_s, interpolate,
            compensate_rate, max_offset_s, chunk_bytes, offset_block_s, diagnostics, acov_max_lag_s):
    """The body of :func:`stream_moments` (arguments checked)."""
    from .readers import HeadingChunks

    est = _OffsetBlocks(max_offset_s, offset_block_s)
    est_peak = 0
    if offset == "auto":
        _estimate_pass(tested_path, reference_path, tk, rk, chunk_bytes, est)
        t_off, t_off_sd = est.finish()
        est_peak = est.peak
        if t_off is None:
            raise InputError(pair_name, "offset='auto' but the clock offset cannot be estimated")
        applied = float(t_off)
    else:
        applied = 0.0 if offset == "none" else float(offset)
    feed_est = offset != "auto"
    eng = _Engine(tolerance_s=tolerance_s, max_gap_s=max_gap_s, applied=applied, interpolate=interpolate,
                  compensate_rate=compensate_rate, diagnostics=diagnostics, acov_max_lag_s=acov_max_lag_s)
    readers = (HeadingChunks(tested_path, chunk_bytes=chunk_bytes, **tk),
               HeadingChunks(reference_path, chunk_bytes=chunk_bytes, **rk))
    _pump(eng, readers, est if feed_est else None, pair_name)
    if feed_est:
        est_peak = est.peak
        t_off, t_off_sd = est.finish()
    if eng.mom.n == 0:
        raise InputError(pair_name, "no sample pairs (no time overlap or no match within tolerance)")
    sum_t, sum_r = readers[0].summary(), readers[1].summary()
    peak = max(eng.peak, est_peak) if offset == "auto" else eng.peak + est_peak
    return eng.result(t_off=t_off, t_off_sd=t_off_sd,
                      reader_rejected={"tested": sum_t.rejected, "reference": sum_r.rejected},
                      tested=readers[0].to_dict(), reference=readers[1].to_dict(), peak_buffer=peak,
                      offset_blocks=len(est.ests), offset_blocks_failed=est.failed)


def _check_offset(offset):
    if isinstance(offset, str):
        if offset not in ("none", "auto"):
            raise ValueError(f"offset must be 'none', 'auto' or seconds, got {offset!r}")
        return offset
    return float(offset)


def _pump(eng, readers, est, pair_name):
    """Read both files chunk by chunk, the channel that is behind first, into the engine (and
    the raw chunks into the offset estimator ``est`` unless None)."""
    its = [iter(r) for r in readers]

    def pull(i):
        try:
            t, h = next(its[i])
        except StopIteration:
            eng.set_done(i)
            if est is not None:
                est.done(i)
            return False
        if est is not None:
            est.feed(i, t, h)
        eng.add(i, t, h)
        return True

    pull(0)
    pull(1)
    if eng.A.first is None or eng.B.first is None:
        raise InputError(pair_name, "a log has no samples")
    sides = (eng.A, eng.B)
    while not (eng.A.done and eng.B.done):
        live = [i for i in (0, 1) if not sides[i].done]
        i = min(live, key=lambda c: sides[c].last)
        pull(i)
        if not eng.configured and eng.A.done and eng.B.done:
            break
        eng.step()
    if not eng.configured:
        raise InputError(pair_name, "too few samples to align (a log has fewer than 2)")
    eng.step()


# --------------------------------------------------------------------------- live


class LiveAligner:
    """Incremental alignment of two heading channels as their samples arrive (``headcheck watch``).

    The same pairing (:mod:`headcheck.align.pairing`), gap rule (:mod:`~headcheck.align.gaps`),
    rate compensation (:mod:`~headcheck.align.rate`) and block-wise clock-offset estimate as
    :func:`stream_moments` and :func:`headcheck.align.align`; memory bounded in the length of the
    stream (the pairing's guard tail, at most 3 offset blocks, the summaries).

    Parameters
    ----------
    tolerance_s, max_gap_s : float, optional
        As in :func:`headcheck.align.align`; the defaults come from the median periods of the
        first ``start_samples`` samples of each channel.
    offset : "none" | float | "auto"
        "none": estimate and report the clock offset (tested - reference, s), apply nothing; a
        number: apply it; "auto": hold the samples until the estimate over the first
        ``auto_offset_s`` seconds exists, then apply it (later blocks refine only the reported
        estimate, never the applied one).
    compensate_rate : bool
        Stamp-mismatch compensation (default, as align()).
    max_offset_s, offset_block_s : float
        Offset search window and block length (s), as :func:`stream_moments`.
    auto_offset_s : float
        Seconds of both channels the "auto" offset is estimated on before pairing starts.
    start_samples : int
        Samples of each channel buffered before the periods (tolerance, gap threshold) are fixed.
    diagnostics : bool
        Keep the streaming diagnostics (autocovariance, n_eff, Allan, Schuler).

    Examples
    --------
    >>> import numpy as np
    >>> t = np.arange(0.0, 600.0, 0.1)
    >>> la = LiveAligner()
    >>> for a in range(0, t.size, 700):
    ...     la.add("tested", t[a:a + 700], np.full(t[a:a + 700].size, 10.2))
    ...     la.add("reference", t[a:a + 700], np.full(t[a:a + 700].size, 10.0))
    >>> r = la.finish()
    >>> r.moments.n, round(r.moments.mean, 6)
    (6000, 0.2)
    """

    CHANNELS = ("tested", "reference")

    def __init__(self, tolerance_s=None, max_gap_s=None, offset="none", compensate_rate=True, *,
                 max_offset_s=offset_est.DEFAULT_MAX_OFFSET_S, offset_block_s=OFFSET_BLOCK_S,
                 auto_offset_s=300.0, start_samples=64, diagnostics=True, acov_max_lag_s=ACOV_MAX_LAG_S,
                 step_samples=4096):
        self._offset = _check_offset(offset)
        self._kw = dict(tolerance_s=tolerance_s, max_gap_s=max_gap_s, interpolate=False,
                        compensate_rate=compensate_rate, diagnostics=diagnostics, acov_max_lag_s=acov_max_lag_s)
        self._est = _OffsetBlocks(max_offset_s, offset_block_s)
        self._auto_s = float(auto_offset_s)
        self._start = max(int(start_samples), 2)
        self._step = int(step_samples)
        self._last = [-np.inf, -np.inf]
        self._first = [None, None]
        self._hold = ([], [])          # raw samples before the engine starts
        self._held = [0, 0]
        self._since = 0
        self.eng = None
        self.n_added = [0, 0]

    def add(self, channel: str, t, h) -> None:
        """Append samples of ``"tested"`` or ``"reference"`` (stamps s, increasing and after the
        channel's last one; headings deg). Any chunk size."""
        if channel not in self.CHANNELS:
            raise ValueError(f"channel must be 'tested' or 'reference', got {channel!r}")
        i = self.CHANNELS.index(channel)
        t = np.asarray(t, dtype=float).ravel()
        h = np.asarray(h, dtype=float).ravel()
        if t.size != h.size:
            raise ValueError(f"{channel}: t and h differ in length ({t.size} vs {h.size})")
        if not t.size:
            return
        if not (t[0] > self._last[i]) or (t.size > 1 and not bool(np.all(t[1:] > t[:-1]))):
            raise ValueError(f"{channel}: samples must come in increasing time order")
        self._last[i] = float(t[-1])
        if self._first[i] is None:
            self._first[i] = float(t[0])
        self.n_added[i] += t.size
        self._est.feed(i, t, h)
        if self.eng is None:
            self._hold[i].append((t, h))
            self._held[i] += t.size
            self._maybe_start()
            return
        self.eng.add(i, t, h)
        self._since += t.size
        if self._since >= self._step:
            self.eng.step()
            self._since = 0

    def _maybe_start(self, final=False):
        if min(self._held) < self._start and not final:
            return
        if self._offset == "auto":
            span = min(self._last[c] - self._first[c] for c in (0, 1)) if None not in self._first else 0.0
            if span < self._auto_s and not final:
                return
            d, _sd = self._est.current()
            if d is None:
                if not final:
                    return
                raise InputError("live", "offset='auto' but the clock offset cannot be estimated")
            applied = float(d)
        else:
            applied = 0.0 if self._offset == "none" else float(self._offset)
        self.eng = _Engine(applied=applied, **self._kw)
        for c in (0, 1):
            for t, h in self._hold[c]:
                self.eng.add(c, t, h)
        self._hold = ([], [])
        self._held = [0, 0]
        self.eng.step()

    def _result(self, est=None) -> StreamResult:
        e = self.eng
        if e is None or not e.configured:
            raise InputError("live", "no result yet: each channel needs samples first "
                                     f"(tested {self.n_added[0]}, reference {self.n_added[1]})")
        d, sd = self._est.current() if est is None else est
        return e.result(t_off=d, t_off_sd=sd, reader_rejected={}, tested={"samples": self.n_added[0]},
                        reference={"samples": self.n_added[1]}, peak_buffer=e.peak + self._est.peak,
                        offset_blocks=len(self._est.ests), offset_blocks_failed=self._est.failed)

    def snapshot(self) -> StreamResult:
        """Everything finalised so far (pairs closer to the channels' ends than the pairing guard,
        a few seconds, wait for more samples). Raises InputError before the first pairs can be made."""
        if self.eng is None:
            self._maybe_start()
        if self.eng is not None:
            self.eng.step()
        return self._result()

    def finish(self) -> StreamResult:
        """Both channels ended: finalise every sample and return the result."""
        if self.eng is None:
            self._maybe_start(final=True)
        self.eng.set_done(0)
        self.eng.set_done(1)
        self.eng.step()
        self._est.done(0)
        self._est.done(1)
        return self._result(self._est.finish())

    @property
    def buffered(self) -> int:
        """Samples held by the pairing (the bounded tail) and the offset blocks."""
        return (self.eng.buffered if self.eng is not None else sum(self._held)) + self._est.held

    def __repr__(self) -> str:
        return f"LiveAligner(tested={self.n_added[0]}, reference={self.n_added[1]}, buffered={self.buffered})"
