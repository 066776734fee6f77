"""Clock offset between two heading logs (tested clock minus reference clock, seconds).

Method (beyond the paper): the heading rates of both channels on a common grid (step: the
slower median period, coarsened to at most :data:`OFFSET_GRID` points but never beyond
:data:`MAX_GRID_STEP_S`), cells inside a gap
left out; their FFT cross-correlation (numpy's FFT, zero-padded to a 5-smooth length) within
+-max_offset_s; a parabola through the peak;
then up to :data:`GN_STEPS` Gauss-Newton steps of the regression x(t) = u_t(t + d) - u_r(t) ~
a - eps rate_r(t), stopped when a step is below :data:`GN_TOL` grid steps. The sd is the
batch-means spread of the regression over :data:`OFFSET_BLOCKS` contiguous blocks.

On the numpy path with sorted stamps the channels are interpolated on the grid by
:func:`interp_unwrapped`: np.interp of the unwrapped headings, bit for bit, unwrapping only the
two neighbours of each grid point (no unwrapped copy of a channel). On large inputs the two
channels' derived arrays and interpolations and the pieces of each Gauss-Newton
interpolation run at once (:mod:`headcheck.align._par`; the same values).

Sign convention: ``offset_s`` = tested clock - reference clock, i.e. a tested sample stamped
t_tested was taken at reference time t_tested - offset_s; applying the offset subtracts it
from the tested stamps.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import kernels
from ..errors import InputError
from ..stats.autocorr import fast_len
from . import _par
from . import gaps as _gaps
from ._fast import dot, search_sorted, unwrap360, unwrap_take, wrap180_owned
from ._par import alone  # public here: for a worker thread that estimates beside other work
from ._prep import Prep

__all__ = ["DEFAULT_MAX_OFFSET_S", "OFFSET_GRID", "MAX_GRID_STEP_S", "OFFSET_BLOCKS", "OffsetEstimate", "estimate_offset",
           "estimate_offset_arrays", "interp", "interp_unwrapped", "alone"]

#: Default search window of the offset estimate (+- s).
DEFAULT_MAX_OFFSET_S = 10.0

#: Largest number of grid points of the offset estimate (a 12 h log at 50 Hz: a 0.33 s grid;
#: the estimate's sd there is ~2e-5 s, far below any stamp resolution).
OFFSET_GRID = 1 << 17

#: Contiguous blocks whose regression estimates give the sd (batch means).
OFFSET_BLOCKS = 8

#: Largest number of Gauss-Newton steps after the correlation peak, and the step (in grid
#: steps) below which they stop.
GN_STEPS = 4
GN_TOL = 1e-5

#: Half-span (s) of the central difference of the reference rate used as the regressor: long
#: enough that its noise does not attenuate the slope (errors in variables).
REGRESSOR_HALF_SPAN_S = 0.5

#: The grid is never coarsened beyond this step (s), whatever the length of the logs (only a
#: slower channel's own period may be longer): the regressor's central difference spans
#: 2 x REGRESSOR_HALF_SPAN_S, and a coarser grid widens it over the shortest periods of the heading
#: motion (sea-wave yaw, 5-15 s), which biases the slope. A 120 h pair at 50 Hz coarsened to its
#: 1 << 17 points (a 3.3 s grid) gave -0.0889 +- 0.0001 s for a 0.012 s offset.
MAX_GRID_STEP_S = REGRESSOR_HALF_SPAN_S

_MIN_OVERLAP_STEPS = 8    # overlap needed, in grid steps
_MIN_LAGS = 2             # lags needed on each side of zero
_MAX_LAG_FRACTION = 4     # the search window is at most 1/4 of the grid
_MIN_SAMPLES = 16         # grid cells needed in the regression
_MIN_BLOCK = 8            # cells needed in a block for its estimate
_MIN_BLOCKS_SD = 3        # block estimates needed for an sd


@dataclass(frozen=True, repr=False)
class OffsetEstimate:
    """A clock-offset estimate.

    Attributes
    ----------
    offset_s : float
        Tested clock - reference clock (s).
    sd_s : float
        Its standard deviation (batch means over the blocks; NaN with fewer than 3 blocks).
    grid_step_s : float
        Step of the common grid (s).
    blocks : int
        Block estimates behind sd_s.
    converged : bool
        The Gauss-Newton steps converged within GN_STEPS.
    """

    offset_s: float
    sd_s: float
    grid_step_s: float = float("nan")
    blocks: int = 0
    converged: bool = True

    def __iter__(self):
        # the former tuple form (offset_s, sd_s): ``off, sd = estimate_offset(a, b)``
        return iter((self.offset_s, self.sd_s))

    def __getitem__(self, i):
        return (self.offset_s, self.sd_s)[i]

    def to_dict(self) -> dict:
        from ..jsonout import clean

        return clean({"offset_s": self.offset_s, "sd_s": self.sd_s, "grid_step_s": self.grid_step_s,
                      "blocks": int(self.blocks), "converged": bool(self.converged)})

    def __repr__(self) -> str:
        return f"OffsetEstimate({self.offset_s:.6g} s +- {self.sd_s:.2g} s)"


def interp(q, t, u, circular=False):
    """np.interp(q, t, u) (a merge kernel when q is non-decreasing, as the grids here);
    ``circular``: u are raw headings, interpolated on the short arc (kernel only: the result
    equals interpolating the unwrapped headings up to a multiple of 360)."""
    K = kernels.get(q.size + t.size)
    if K is not None and q.size and t.size and (q.size < 2 or bool(q[-1] >= q[0])):
        q = np.asarray(q, dtype=float)
        if q.size < 2 or bool((q[1:] >= q[:-1]).all()):
            return K.interp_sorted(q, np.asarray(t, dtype=float), np.asarray(u, dtype=float), circular)
    if circular:
        return np.interp(q, t, unwrap360(u))
    return np.interp(q, t, u)


def interp_unwrapped(q, t, h, jumps, increasing=False, parts=1):
    """``np.interp(q, t, np.unwrap(h, period=360))`` (same bits) for sorted stamps t (no NaN),
    from the jumps of h (:func:`headcheck.align._fast.unwrap_jumps`): only the two neighbours
    of each query are unwrapped, and their indices come from :func:`~._fast.search_sorted`.

    numpy's interp takes the last stamp <= q (j), returns fp[0] left of t, fp[-1] at or right
    of the last stamp, fp[j] on an exact hit, else slope * (q - t[j]) + fp[j] (falling back to
    the right neighbour where that is NaN); the same expressions are evaluated here, query by
    query. ``increasing``: q is non-decreasing (as the grids here). ``parts``: large q is
    interpolated in chunks of :data:`_INTERP_CHUNK` queries, taken by this many parts at once
    (:func:`._par.run`; the same values)."""
    n = t.size
    q = np.asarray(q, dtype=float)
    if n < 2:
        return np.interp(q, t, unwrap360(h))
    if q.ndim == 1 and q.size > _INTERP_CHUNK:  # in chunks: small temporaries, same values
        out = np.empty(q.size)
        parts = max(int(parts), 1)

        def chunks(i):  # every parts-th chunk from the i-th
            for a in range(i * _INTERP_CHUNK, q.size, parts * _INTERP_CHUNK):
                out[a:a + _INTERP_CHUNK] = interp_unwrapped(q[a:a + _INTERP_CHUNK], t, h, jumps, increasing)

        _par.run([lambda i=i: chunks(i) for i in range(parts)])
        return out
    j = search_sorted(t, q, "right") - 1
    jc = np.clip(j, 0, n - 2)
    x0, x1 = t[jc], t[jc + 1]
    y0, y1 = unwrap_take(h, jumps, jc, increasing), unwrap_take(h, jumps, jc + 1, increasing)
    with np.errstate(invalid="ignore", divide="ignore"):
        slope = (y1 - y0) / (x1 - x0)
        res = slope * (q - x0) + y0
        bad = np.isnan(res)
        if bad.any():
            alt = slope * (q - x1) + y1
            alt = np.where(np.isnan(alt) & (y0 == y1), y0, alt)
            res = np.where(bad, alt, res)
    res = np.where(x0 == q, y0, res)
    ends = unwrap_take(h, jumps, np.array([0, n - 1]))
    res[j < 0] = ends[0]
    res[j >= n - 1] = ends[1]
    nq = np.isnan(q)
    if nq.any():
        res[nq] = q[nq]
    return res


#: Queries per chunk of :func:`interp_unwrapped`.
_INTERP_CHUNK = 1 << 15

#: Work of one interpolated query, in elements of :func:`._par.pieces` (a search, two partial
#: unwraps and a dozen array operations).
_QUERY_WEIGHT = 4


def _grid(tt, tr, prep):
    """Common grid (start, step, n) over the overlap; ValueError if too short."""
    p_t, p_r = prep.period(tt), prep.period(tr)
    g = max(p_t, p_r)
    lo, hi = max(tt[0], tr[0]), min(tt[-1], tr[-1])
    if not (g > 0) or hi - lo < _MIN_OVERLAP_STEPS * g:
        raise ValueError("overlap too short to estimate a clock offset")
    n = int((hi - lo) / g)
    if n > OFFSET_GRID:  # a coarser grid is enough: the regression steps refine below the step
        g = max(g, min((hi - lo) / OFFSET_GRID, MAX_GRID_STEP_S))
        n = int((hi - lo) / g)
    return lo, g, n


def _peak(rt, rr, g, n, max_offset_s):
    """Offset (s) at the peak of the rates' cross-correlation, refined by a parabola."""
    K = int(min(max_offset_s / g, n // _MAX_LAG_FRACTION))
    if K < _MIN_LAGS:
        raise ValueError("search window too small for the sampling period")
    m = fast_len(rt.size + K + 1)  # zero padding: no circular wrap within +-K
    C = np.fft.irfft(np.fft.rfft(rt, m) * np.conj(np.fft.rfft(rr, m)), m)
    lags = np.arange(-K, K + 1)
    c = C[lags % m]
    if not np.any(c > 0):
        raise ValueError("no heading motion to correlate")
    k = int(np.argmax(c))
    if k == 0 or k == c.size - 1:
        raise ValueError("correlation peak at the edge of the search window (+-max_offset_s)")
    den = c[k - 1] - 2 * c[k] + c[k + 1]
    delta = 0.5 * (c[k - 1] - c[k + 1]) / den if den < 0 else 0.0
    return (lags[k] + delta) * g


def estimate_offset_arrays(tt, ht, tr, hr, max_offset_s=DEFAULT_MAX_OFFSET_S, blocks=OFFSET_BLOCKS,
                           prep=None) -> OffsetEstimate:
    """:func:`estimate_offset` on arrays (stamps s, headings deg); raises ValueError when the
    data allow no estimate (too short, no heading motion, peak at the edge of the window)."""
    prep = Prep() if prep is None else prep
    # the tested channel on the short arc (no unwrapped copy of it: the kernel path), or
    # unwrapped once (numpy)
    circ = kernels.get(ht.size) is not None
    # large inputs: the two channels' derived arrays and interpolations at once (:mod:`._par`)
    cut = _par.pieces(tt.size + tr.size) > 1

    def derive(t, h):
        prep.period(t)
        if not circ and prep.is_sorted(t):
            prep.jumps(h)

    if cut:
        _par.run([lambda: derive(tt, ht), lambda: derive(tr, hr)])
    p_t, p_r = prep.period(tt), prep.period(tr)
    lo, g, n = _grid(tt, tr, prep)
    grid = lo + g * np.arange(n)
    gap_thr = _gaps.max_gap(max(p_t, p_r))
    # numpy: the unwrapped headings only at the queries' neighbours where the stamps are
    # sorted (same bits as interpolating the unwrapped series), else unwrapped once
    sparse = not circ and prep.is_sorted(tt) and prep.is_sorted(tr)
    if sparse:
        jt = prep.jumps(ht)

        def at_tested(q):  # q: the grid, shifted (increasing); in parts at once when large
            return interp_unwrapped(q, tt, ht, jt, True, _par.pieces(q.size * _QUERY_WEIGHT))

        def channel(t, h, j):  # one channel on the grid, and its gaps (needed below)
            u = interp_unwrapped(grid, t, h, j, increasing=True)
            prep.gaps(t, gap_thr)
            return u

        jobs = [lambda: channel(tt, ht, jt), lambda: channel(tr, hr, prep.jumps(hr))]
        ut, ur = _par.run(jobs) if cut else [f() for f in jobs]
    else:
        ut_full = ht if circ else unwrap360(ht)

        def at_tested(q):
            return interp(q, tt, ut_full, circular=True) if circ else interp(q, tt, ut_full)

        ut = at_tested(grid)
        if circ:
            ut = unwrap360(ut)
        ur = interp(grid, tr, prep.unwrap(hr))
    rt = np.diff(ut) / g
    rr = np.diff(ur) / g
    # cells inside gaps carry no rate information
    mask = np.ones(n - 1, dtype=bool)
    for t in (tt, tr):
        gs, ge, _ = prep.gaps(t, gap_thr)
        mid = grid[:-1] + g / 2
        mask &= ~_gaps.inside(mid, gs - g, ge + g)
    rt = np.where(mask, rt - rt[mask].mean(), 0.0)
    rr = np.where(mask, rr - rr[mask].mean(), 0.0)
    d0 = _peak(rt, rr, g, n, max_offset_s)

    # Gauss-Newton steps: x(t) = u_t(t + d) - u_r(t) ~ a - eps * rate_r(t), with the rate a
    # centred difference over +-REGRESSOR_HALF_SPAN_S (at least one step)
    m = max(1, int(round(REGRESSOR_HALF_SPAN_S / g)))
    rc = np.full(n, np.nan)
    rc[m:-m] = (ur[2 * m:] - ur[:-2 * m]) / (2 * m * g)
    gap_t = prep.gaps(tt, gap_thr)
    base_ok = np.concatenate([mask, [False]]) & np.isfinite(rc)

    def setup(dd):
        xg = at_tested(grid + dd)
        xg -= ur
        if circ:
            xg = wrap180_owned(xg)
        ok = base_ok & (grid + dd >= tt[0]) & (grid + dd <= tt[-1])
        ok &= ~_gaps.inside(grid + dd, gap_t[0] - g, gap_t[1] + g)
        return xg, np.flatnonzero(ok)

    def reg(xg, sel):
        r = rc[sel]
        x = xg[sel]
        r0 = r - r.mean()
        v = dot(r0, r0)
        if v <= 0:
            return np.nan
        return -dot(r0, x - x.mean()) / v

    d = d0
    converged = False
    for _ in range(GN_STEPS):
        xg, idx = setup(d)
        if idx.size < _MIN_SAMPLES:
            raise ValueError("too few samples to estimate a clock offset")
        eps = reg(xg, idx)
        if not np.isfinite(eps):
            raise ValueError("no heading motion to correlate")
        d_x = d  # the offset at which xg was taken
        d = d + eps
        if abs(eps) < GN_TOL * g:
            converged = True
            break
    if not converged:
        xg, idx = setup(d)
        d_x = d
    # the blocks' estimates from the last xg (converged: < 1e-6 steps from d)
    parts = np.array_split(idx, blocks)
    ests = np.array([d_x + reg(xg, p) for p in parts if p.size >= _MIN_BLOCK])
    ests = ests[np.isfinite(ests)]
    sd = float(np.std(ests, ddof=1) / np.sqrt(ests.size)) if ests.size >= _MIN_BLOCKS_SD else float("nan")
    return OffsetEstimate(float(d), sd, float(g), int(ests.size), bool(converged))


def estimate_offset(tested, reference, *, max_offset_s=DEFAULT_MAX_OFFSET_S) -> OffsetEstimate:
    """Constant clock offset between two logs: tested clock - reference clock (s), and its sd.

    Cross-correlation of heading rates on a common grid, parabolic peak refinement, then up to
    GN_STEPS Gauss-Newton regression steps of x on the reference rate; the sd is the
    batch-means spread over OFFSET_BLOCKS contiguous blocks (module docstring). A positive
    offset means the tested clock runs ahead: subtract it from the tested stamps.

    Parameters
    ----------
    tested, reference : HeadingLog
    max_offset_s : float
        Search window (+- s).

    Returns
    -------
    OffsetEstimate
        (unpacks as ``offset_s, sd_s`` for the former tuple form)

    Raises
    ------
    InputError
        The logs allow no estimate (too short, no heading motion, peak at the edge of
        +-max_offset_s).

    Examples
    --------
    >>> import numpy as np
    >>> from headcheck.readers import HeadingLog
    >>> t = np.arange(0, 600, 0.1); h = lambda s: (100 + 20 * np.sin(s / 15)) % 360
    >>> a = HeadingLog("a", t, h(t - 0.3), "csv", "h", t.size, {}, {}, {})
    >>> b = HeadingLog("b", t, h(t), "csv", "h", t.size, {}, {}, {})
    >>> round(estimate_offset(a, b).offset_s, 3)
    0.3
    """
    try:
        return estimate_offset_arrays(tested.t, tested.heading, reference.t, reference.heading, max_offset_s)
    except ValueError as exc:
        raise InputError(f"{tested.path} vs {reference.path}", f"cannot estimate clock offset: {exc}") from None
