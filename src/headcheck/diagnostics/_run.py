"""One run prepared once (validated x, t, segments) and the pieces several checks share.

:class:`Run` computes the sinusoid fits, residuals and autocovariances on first use and keeps
them: :func:`headcheck.diagnostics.diagnose` builds one and hands it to every check (on two
threads: an item is made once, by whichever thread asks first), each public check called alone
builds its own (same numbers).
"""

from __future__ import annotations

import math
import threading
from dataclasses import fields

import numpy as np

from ..errors import HeadcheckError
from ..jsonout import clean as _clean
from ..stats import Moments
from ..stats.autocorr import COARSE_BLOCKS, autocovariance, exact_lags
from ..stats.steps import median_step_and_range

#: Level of the detection (periodic components), stationarity, law and homogeneity tests (the
#: default of every check and of diagnose; the streaming Schuler projection is detected at it too).
DETECTION_ALPHA = 0.01

#: The autocovariances are computed up to lag max(MIN_MAX_LAG, n / MAX_LAG_DIVISOR) (lazily,
#: see stats.autocorr): a quarter of the run, as in the usual lag-window practice, but at least
#: 1000 lags so that short runs with long correlations still find their window.
MIN_MAX_LAG = 1000
MAX_LAG_DIVISOR = 4

#: Diagnostics need at least this many samples.
MIN_SAMPLES = 4

#: Samples per chunk of the fused passes (sums of powers, detrending): temporaries of this size
#: stay in cache, so a pass over the series reads it once instead of once per operation.
CHUNK = 1 << 16


def chunks(segs):
    """[start, stop) index ranges of at most CHUNK samples covering the segments in order."""
    for a, b in segs:
        for c in range(a, b, CHUNK):
            yield c, min(b, c + CHUNK)


def max_lag(n: int) -> int:
    """Largest lag of the autocovariances for n pooled samples (see MIN_MAX_LAG)."""
    return max(MIN_MAX_LAG, n // MAX_LAG_DIVISOR)


def asdict(obj) -> dict:
    """A result dataclass as JSON-ready plain types (NaN -> None)."""
    return {f.name: _clean(getattr(obj, f.name)) for f in fields(obj)}


def periods_of(components) -> tuple:
    """Periods (s) of a list of periods or PeriodicComponent objects."""
    return tuple(float(getattr(p, "period_s", p)) for p in (components or []))


def as_x(x) -> np.ndarray:
    x = np.asarray(x, dtype=float).ravel()
    if x.size < MIN_SAMPLES:
        raise HeadcheckError(f"diagnostics need at least {MIN_SAMPLES} samples, got {x.size}")
    if not np.all(np.isfinite(x)):
        raise HeadcheckError(f"difference series has {int((~np.isfinite(x)).sum())} non-finite samples")
    return x


def as_segments(n: int, segments) -> list[tuple[int, int]]:
    """Validate [start, stop) index ranges of continuous pieces; None = one piece
    (:func:`headcheck.stats.autocorr.segment_ranges`)."""
    from ..stats.autocorr import segment_ranges

    return segment_ranges(n, segments)


def _seg_index(segs) -> np.ndarray:
    return np.concatenate([np.arange(a, b) for a, b in segs]) if len(segs) > 1 else np.arange(*segs[0])


#: cos / sin of w t by angle addition from anchors every ANCHOR samples: cos(a + e) =
#: cos a cos e - sin a sin e with |e| <= ANGLE_STEP_MAX, where the Taylor sums to e^4 (cos) and
#: e^5 (sin) are exact to rounding (the next terms e^6/720, e^7/5040 < 6e-18). Elsewhere (a
#: chunk with a gap or slow sampling) the direct np.cos / np.sin.
ANCHOR = 128
ANGLE_STEP_MAX = 4e-3


def cos_sin(theta_ref, tc, w, out_c, out_s):
    """out_c, out_s = cos(w tc), sin(w tc) for a chunk tc of centred times (1-D).

    Anchors a = w tc[0::ANCHOR] (np.cos, np.sin of ~1/ANCHOR of the samples), then the steps
    e = w (tc - tc_anchor) by their Taylor sums when all |e| <= ANGLE_STEP_MAX (five times
    fewer operations than the two transcendental functions; the same values to ~1e-16, the
    rounding of w tc itself): cos(a + e) = cos a cos e - sin a sin e, sin(a + e) = sin a cos e
    + cos a sin e. theta_ref is a work array of tc's size.
    """
    L = tc.size
    nb = -(-L // ANCHOR)
    if nb * ANCHOR != L or L < 4 * ANCHOR:
        np.multiply(tc, w, out=theta_ref)
        np.cos(theta_ref, out=out_c)
        np.sin(theta_ref, out=out_s)
        return
    T = tc.reshape(nb, ANCHOR)
    ta = T[:, :1]
    e = np.subtract(T, ta, out=theta_ref.reshape(nb, ANCHOR))
    e *= w
    if float(np.max(np.abs(e))) > ANGLE_STEP_MAX:
        np.multiply(tc, w, out=theta_ref)
        np.cos(theta_ref, out=out_c)
        np.sin(theta_ref, out=out_s)
        return
    a = ta * w
    ca, sa = np.cos(a), np.sin(a)
    C = out_c.reshape(nb, ANCHOR)
    S = out_s.reshape(nb, ANCHOR)
    e2 = e * e
    # cos e = 1 - e^2 (1/2 - e^2/24);  sin e = e (1 - e^2 (1/6 - e^2/120))
    np.multiply(e2, -1.0 / 24.0, out=C)
    C += 0.5
    C *= e2
    np.subtract(1.0, C, out=C)
    np.multiply(e2, -1.0 / 120.0, out=S)
    S += 1.0 / 6.0
    S *= e2
    np.subtract(1.0, S, out=S)
    S *= e  # sin e
    e2 = np.multiply(S, sa, out=e2)  # sin a sin e
    np.multiply(S, ca, out=S)  # cos a sin e
    e = np.multiply(C, sa, out=e)  # sin a cos e
    C *= ca
    C -= e2  # cos(a + e)
    S += e  # sin(a + e)


def fit_sines_both(x, t, periods):
    """Least-squares fits of mean + sinusoids, without and with a linear trend, and their
    residuals.

    The regressors (1, trend (t - mean t) / span, cos w tc, sin w tc, ...) are built in
    cache-sized chunks (:func:`cos_sin`) and shared by the two fits, solved by the normal
    equations: the columns are well conditioned, and this is ~10x faster than an SVD on
    millions of rows. The sums of products are einsum reductions (no BLAS call: a BLAS call
    wakes threads that stall on a busy machine). The cos / sin rows are kept in the two arrays
    that receive the residuals (plus 2 x periods - 2 more), and the residual pass overwrites
    them chunk by chunk: no second evaluation, no memory beyond the residuals for one period.
    Returns ((coef, x - sines) without trend, (coef, x - sines) with trend), where "sines" is
    the fitted sinusoid part only (no mean, no trend): x minus the sinusoids.
    """
    n = x.size
    J = len(periods)
    k = 2 + 2 * J
    tmean = float(t.mean())
    span = max(float(np.ptp(t)), 1e-300)  # a single time stamp: no trend column to scale
    ws = [2.0 * np.pi / p for p in periods]
    G = np.zeros((k, k))
    rhs = np.zeros(k)
    X = np.empty((k, min(n, CHUNK)))
    work = np.empty(min(n, CHUNK))
    X[0] = 1.0

    def regressors(c0, c1):
        Xc = X[:, : c1 - c0]
        np.subtract(t[c0:c1], tmean, out=Xc[1])
        for j, w in enumerate(ws):
            cos_sin(work[: c1 - c0], Xc[1], w, Xc[2 + 2 * j], Xc[3 + 2 * j])
        return Xc

    res = (np.empty(n), np.empty(n))
    rows = list(res) + [np.empty(n) for _ in range(2 * J - 2)]  # cos, sin rows, then residuals
    for c0, c1 in chunks([(0, n)]):
        Xc = regressors(c0, c1)
        for i, row in enumerate(rows):
            row[c0:c1] = Xc[2 + i]
        Xc[1] *= 1.0 / span
        xc = x[c0:c1]
        G[0] += Xc.sum(axis=1)  # the column of ones: plain sums
        rhs[0] += xc.sum()
        for i in range(1, k):
            rhs[i] += float(np.einsum("k,k->", Xc[i], xc))
            for j in range(i, k):
                G[i, j] += float(np.einsum("k,k->", Xc[i], Xc[j]))
    G = np.triu(G) + np.triu(G, 1).T
    fits = []
    for trend in (False, True):
        sel = np.arange(k) if trend else np.r_[0, 2:k]
        fits.append(np.linalg.solve(G[np.ix_(sel, sel)], rhs[sel]))
    for c0, c1 in chunks([(0, n)]):
        Xc = X[:, : c1 - c0]
        for i, row in enumerate(rows):
            Xc[2 + i] = row[c0:c1]
        tc = work[: c1 - c0]
        for coef, r, k0 in zip(fits, res, (1, 2)):
            rc = r[c0:c1]
            np.multiply(Xc[2], coef[k0], out=rc)
            for i in range(1, 2 * J):
                np.multiply(Xc[2 + i], coef[k0 + i], out=tc)
                rc += tc
            np.subtract(x[c0:c1], rc, out=rc)
    return (fits[0], res[0]), (fits[1], res[1])


def _dt(t, segs) -> tuple[float, float]:
    """(median positive step of t within the segments, largest - smallest step there).

    One continuous segment whose steps are all positive (the usual run): THE median step and
    the step range from one pass over the steps (stats.steps.median_step_and_range: exactly
    np.median of the steps, without their sorted copy). Else from one diff array (sorted in
    place)."""
    if len(segs) == 1 and segs[0][1] - segs[0][0] >= 2:
        a, b = segs[0]
        med, lo, hi = median_step_and_range(t[a:b])
        if lo > 0 and math.isfinite(hi):  # (False for a NaN step too)
            return med, hi - lo
    d = np.concatenate([np.diff(t[a:b]) for a, b in segs]) if len(segs) > 1 else \
        np.diff(t[segs[0][0] : segs[0][1]])
    spread = float(d.max() - d.min())
    pos = d > 0
    if not pos.all():
        d = d[pos]
    del pos
    if d.size == 0:
        raise HeadcheckError("time stamps do not increase")
    return float(np.median(d, overwrite_input=True)), spread


def _as_t(t, n):
    t = np.asarray(t, dtype=float).ravel()
    if t.size == 1:  # dt given
        return np.arange(n) * float(t[0])
    if t.size != n:
        raise HeadcheckError(f"t has {t.size} values for {n} samples")
    return t


class Run:
    """One run prepared once: validated x (and t), segments and the intermediate results that
    several checks use (sinusoid fits, residuals, autocovariances), computed on first use.

    Every public check accepts a Run in place of x (then without t and segments); each builds
    its own from arrays otherwise. The numbers are the same either way. Threads may share a Run:
    each cached item is made once (:meth:`cached`).
    """

    def __init__(self, x, segments=None, t=None, need_t=False, moments=None):
        self.x = x = as_x(x)
        self.n = n = x.size
        self._t_in = t
        self._c: dict = {"lag_hints": {}}  # lazy_acov's lag hints, per hint key
        self._making: dict = {}  # cached(): one lock per key
        self._making_lock = threading.Lock()
        if need_t:  # validate t before the segments (the public functions' order of checks)
            if t is None:
                raise HeadcheckError("this check needs time stamps t (or a scalar dt)")
            self._c["t"] = _as_t(t, n)
        self.segs = as_segments(n, segments)
        # one segment covering the series is no segmentation: no index, no gathered copies
        whole = self.segs == [(0, n)]
        self.idx = None if whole else _seg_index(self.segs)
        self.xs = x[self.idx] if self.idx is not None else x
        self.nn = self.xs.size
        self.maxlag = max_lag(self.nn)
        if moments is not None and whole and isinstance(moments, Moments) and moments.n == n:
            self._c["mom_x"] = moments  # (the caller's Moments.from_array(x): the same numbers)

    @classmethod
    def of(cls, x, segments=None, t=None, need_t=False) -> "Run":
        """x itself when it is a Run (then segments and t must be None), else a new Run."""
        if isinstance(x, Run):
            if segments is not None or t is not None:
                raise HeadcheckError("a prepared Run carries its own t and segments")
            if need_t and not x.has_t:
                raise HeadcheckError("this check needs time stamps t")
            return x
        return cls(x, segments, t, need_t)

    # -- time
    @property
    def has_t(self) -> bool:
        return self._t_in is not None or "t" in self._c

    @property
    def t(self) -> np.ndarray:
        return self.cached("t", lambda: _as_t(self._t_in, self.n))

    @property
    def ts(self) -> np.ndarray:
        return self.t[self.idx] if self.idx is not None else self.t

    @property
    def dt(self) -> float:
        """Median positive time step within the segments, s."""
        return self._steps()[0]

    @property
    def step_spread(self) -> float:
        """Largest minus smallest time step within the segments, s (0 for uniform stamps)."""
        return self._steps()[1]

    def _steps(self):
        return self.cached("steps", lambda: _dt(self.t, self.segs))  # (dt, step_spread)

    def cached(self, key, make):
        """The item `key`: make() on first use, kept.

        Thread-safe: the first thread to ask makes the item, others asking meanwhile wait for
        it and get the same object (so it is computed by the same code whichever thread asks
        first). A make() that raises keeps nothing: the next one to ask tries again.
        """
        if key in self._c:
            return self._c[key]
        with self._making_lock:
            lock = self._making.setdefault(key, threading.Lock())
        with lock:
            if key not in self._c:
                self._c[key] = make()
        return self._c[key]

    @property
    def moments(self) -> Moments:
        """Moments of the pooled samples (shared by the variance and the law)."""
        return self.cached("mom_x", lambda: Moments.from_array(self.xs))

    # -- sinusoid fits and residuals
    def _fits(self, periods):
        """[[coef, residual or None], ...] of fit_sines_both, without and with trend."""
        return self.cached(("fit", tuple(periods)), lambda: [
            list(f) for f in fit_sines_both(self.xs, self.ts, list(periods))])

    def fit(self, periods, trend):
        """Coefficients of the least-squares fit on the pooled samples (fit_sines_both): mean,
        (scaled trend,) cos, sin per period."""
        return self._fits(periods)[1 if trend else 0][0]

    def _take_residual(self, periods, trend):
        """The pooled residual array of the fit, handed over once (residual0 / residual1 keep
        what they make of it): the fit's cache then holds only the coefficients."""
        f = self._fits(periods)[1 if trend else 0]
        rs, f[1] = f[1], None
        return rs

    def residual0(self, periods):
        """x minus the fitted sinusoids (fit without trend), zero off the segments, its
        Moments and the centred residual d (as in variance_uncertainty / mean_uncertainty)."""
        def make():
            if not periods:
                mr = self.moments
                return mr, self.x - mr.mean
            rs = self._take_residual(periods, trend=False)  # centred in place below
            mr = Moments.from_array(rs)
            if self.idx is not None:
                d = np.zeros(self.n)
                np.subtract(rs, mr.mean, out=rs)
                d[self.idx] = rs
            else:
                d = np.subtract(rs, mr.mean, out=rs)  # the fit's residual array, centred
            return mr, d
        return self.cached(("res0", tuple(periods)), make)

    def residual1(self, periods):
        """x minus the fitted sinusoids (fit with trend), x kept off the segments."""
        def make():
            if not periods:
                return self.x
            rs = self._take_residual(periods, trend=True)
            if self.idx is not None:
                r = self.x.copy()
                r[self.idx] = rs
                return r
            return rs
        return self.cached(("res1", tuple(periods)), make)

    def lazy_acov(self, d, need, segs=None, maxlag=None, start_lag=0, coarse_beyond=None,
                  shift=None, coarse_blocks=COARSE_BLOCKS, coarse_tol=None, hint_key=None):
        """Pooled autocovariance of the centred d up to maxlag (default max_lag(nn)), as far as
        `need` says (stats.autocorr.autocovariance, also for ``start_lag``, ``coarse_beyond``
        and ``shift``: d - shift is the centred series).

        The lag range an earlier series of this run needed under the same ``hint_key`` (default:
        the rule `need` itself) is tried first (this changes only which tries are made, never the
        statistics). The hint is kept per key: a Geyer-only rule (a few hundred lags) must not
        start from a Sokal window's 10^5 lags, and checks that run on different threads use
        different keys, so that neither reads the other's hint and the numbers do not depend
        on the threads' timing.
        """
        hints = self._c["lag_hints"]
        key = need if hint_key is None else hint_key
        g = autocovariance(d, self.maxlag if maxlag is None else maxlag,
                           self.segs if segs is None else segs, demean=False, need=need,
                           start_lag=max(start_lag, hints.get(key, 0)),
                           coarse_beyond=coarse_beyond, shift=shift,
                           coarse_blocks=coarse_blocks, coarse_tol=coarse_tol)
        hints[key] = max(hints.get(key, 0), exact_lags(g, coarse_beyond))
        return g

    def acov(self, key, d, need, segs=None, **kw):
        """lazy_acov(d, need, segs, **kw), cached by key."""
        return self.cached(("acov", key), lambda: self.lazy_acov(d, need, segs, **kw))

    def acov_if_cached(self, key):
        """The autocovariance acov(key, ...) computed earlier, or None."""
        return self._c.get(("acov", key))
