"""Benchmark: diagnostics.diagnose and its parts on a seeded 12-hour 100 Hz run (4.32 M samples).

Run by hand (never timed in unit tests): ``python bench/bench_diagnostics.py [--n N]
[--repeat R] [--seed S] [--pair | --npz FILE] [--profile]``, with HEADCHECK_JIT=0 for the
numpy path users get. The series is white noise + AR(1) (rho = 0.999, 10 s correlation) + a
Schuler oscillation, t at 100 Hz; ``--pair`` uses instead the difference of the 12 h pair of
bench_campaign (tested 100 Hz, reference 50 Hz, aligned: 2.16 M pairs), ``--npz`` a saved
difference series (arrays x, t and segments, e.g. /tmp/w/pair12.npz of the team's bench pair,
diagnosed with sigma_ref = 0.005 as there).

Prints
* the wall time (best of R) of each public step that diagnose runs and of diagnose itself, each
  as a ratio to a baseline measured in this run: one real FFT of the full length
  (numpy.fft.rfft of the series), i.e. "how many full-length FFTs is this worth" (issue 15's
  target on the 12 h pair: diagnose <= 0.25 s, ~5 such FFTs);
* the peak memory that one diagnose call allocates (tracemalloc) in units of the input's size;
* the cold cost: a fresh process importing headcheck.diagnostics and diagnosing a short series,
  against a fresh process importing only what it cannot avoid (numpy, scipy.special), and the
  heavy packages that were imported (none expected, scipy.fft included);
* accuracy: the numbers the fast paths produce against independent computations on the same
  series (statsmodels' KPSS / ADF on the same block means, scipy's normaltest, n_eff from the
  full lag range instead of the lazily computed one, tau_var and the stationarity tests with
  every lag exact instead of the checked block means past 2^14 lags, the error law with every lag
  exact instead of the long lags from block means).

Before/after (issue 15), measured with this bench's series and the old module side by side in
one process on a loaded 2-core machine: see docs/diagnostics.md, "Speed".
"""

from __future__ import annotations

import argparse
import math
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _timing import best as _best  # noqa: E402


def series(n: int, seed: int, rate: float = 100.0):
    """White + AR(1) + Schuler oscillation; returns (x, t)."""
    from scipy.signal import lfilter

    from headcheck.diagnostics import SCHULER_PERIOD_S

    rng = np.random.default_rng(seed)
    t = np.arange(n) / rate
    rho = 0.999
    e = rng.standard_normal(n) * math.sqrt(1 - rho * rho)
    ar = lfilter([1.0], [1.0, -rho], e)
    x = 0.5 * rng.standard_normal(n) + 0.3 * ar + 0.2 * np.sin(2 * np.pi * t / SCHULER_PERIOD_S + 0.4)
    return x, t


def pair_series(hours: float = 12.0, seed: int = 12):
    """The aligned difference (arcmin) of bench_campaign's pair, generated in memory."""
    import bench_readers as br

    from headcheck.align import align
    from headcheck.angles import from_deg
    from headcheck.readers import HeadingLog

    rng = np.random.default_rng(seed)
    nt, nr = int(hours * 3600 * 100), int(hours * 3600 * 50)
    tt = br.T0 + np.arange(nt) * 0.01 + 0.003
    tr = br.T0 + np.arange(nr) * 0.02
    ht = br.heading_truth(tt - br.T0) + 0.02 + rng.normal(0, 0.01, nt)
    hr = br.heading_truth(tr - br.T0) + rng.normal(0, 0.005, nr)
    a = HeadingLog("tested", tt, ht % 360, "csv", "h", nt, {}, {}, {})
    b = HeadingLog("reference", tr, hr % 360, "csv", "h", nr, {}, {}, {})
    al = align(a, b, offset="auto")
    return from_deg(al.x, "arcmin"), al.t, al.segments


_COLD = ("import sys, time, numpy as np\nt0 = time.perf_counter()\n{imp}\n{run}\n"
         "print(time.perf_counter() - t0, sorted(m for m in ('statsmodels', 'scipy.stats', "
         "'scipy.signal', 'allantools', 'pandas', 'matplotlib', 'scipy.fft') if m in sys.modules))")


def cold(repeat: int):
    """(seconds of a fresh diagnose process, seconds of the baseline process, heavy modules)."""
    def run(code):
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                             check=True).stdout.split(maxsplit=1)
        return float(out[0]), out[1].strip()
    diag = _COLD.format(imp="from headcheck import diagnostics as dg",
                        run="x = np.random.default_rng(0).standard_normal(50_000)\n"
                            "dg.diagnose(x, np.arange(x.size) * 0.1, sigma_ref=0.3)")
    base = _COLD.format(imp="import scipy.special", run="")
    d = min(run(diag)[0] for _ in range(repeat))
    b = min(run(base)[0] for _ in range(repeat))
    return d, b, run(diag)[1]


def accuracy(x, t, segments, d, sigma_ref):
    """Rows (quantity, diagnose's value, independent value) on one series."""
    import importlib
    import warnings

    from scipy import stats as sst
    from statsmodels.tsa.stattools import adfuller, kpss

    from headcheck.diagnostics._run import Run
    from headcheck.stats.autocorr import autocovariance, variance_time

    rows = []
    removed = tuple(c.period_s for c in d.periodic if c.removed)
    run = Run(x, segments, t, need_t=True)
    _, r0 = run.residual0(removed)
    g = autocovariance(r0, None, run.segs, demean=False)  # all lags: no lazy shortcut
    tau = variance_time(g / g[0], run.nn).tau
    if d.variance.method == "acf":
        rows.append(("n_eff (full lag range)", d.n_eff, run.nn / tau))
        gm = g[: run.maxlag + 1]  # diagnose's lag range, every lag exact
        w = variance_time(gm / gm[0], run.nn)
        rows.append(("tau_var (lags to n/4 all exact)", d.variance.tau_var, w.tau))
        # the difference in units of tau_var's own sd, tau sqrt(2 (2M + 1) / n)
        sd = w.tau * math.sqrt(2.0 * (2 * w.window + 1) / run.nn)
        rows.append(("tau_var difference / its own sd", (d.variance.tau_var - w.tau) / sd, 0.0))
    # the stationarity tests with every lag of the pieces' autocovariance exact
    V = importlib.import_module("headcheck.diagnostics.variance")
    S = importlib.import_module("headcheck.diagnostics.stationarity")
    keep = S.RESIDUAL_COARSE
    S.RESIDUAL_COARSE = {}
    try:
        sx = S.stationarity(x, t, segments=segments, remove=list(removed))
    finally:
        S.RESIDUAL_COARSE = keep
    assert V.RESIDUAL_COARSE is keep
    rows.append(("stationarity p_var (all lags exact)", d.stationarity.p_var, sx.p_var))
    rows.append(("stationarity p_mean (all lags exact)", d.stationarity.p_mean, sx.p_mean))
    st = d.stationarity
    if st.decimation and math.isfinite(st.p_kpss):
        r1 = run.residual1(removed)
        L = st.decimation
        z = np.concatenate([r1[a : a + (b - a) // L * L].reshape(-1, L).mean(axis=1)
                            for a, b in run.segs if b - a >= L])
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            rows.append(("p_kpss (statsmodels)", st.p_kpss, kpss(z, regression="c", nlags="auto")[1]))
            rows.append(("p_adf (statsmodels)", st.p_adf, adfuller(z, maxlag=8, autolag="AIC")[1]))
    if d.law is not None and d.law.normal_n >= 20:
        z = run.xs[:: d.law.decimation]
        rows.append(("normal_p (scipy.stats)", d.law.normal_p, sst.normaltest(z).pvalue))
    if d.law is not None:  # the law with every lag exact (no block means for the long lags)
        law_mod = importlib.import_module("headcheck.diagnostics.law")
        keep = law_mod.LAW_EXACT_LAGS
        law_mod.LAW_EXACT_LAGS = 10**12
        try:
            full = law_mod.error_law(x, sigma_ref=sigma_ref, segments=segments)
        finally:
            law_mod.LAW_EXACT_LAGS = keep
        rows.append(("law n_eff_kurtosis (all lags exact)", d.law.n_eff_kurtosis, full.n_eff_kurtosis))
        rows.append(("law g_t_sd (all lags exact)", d.law.g_t_sd, full.g_t_sd))
        rows.append(("law stride (all lags exact)", d.law.decimation, full.decimation))
    return rows


def main(argv=None):
    from headcheck import diagnostics as dg

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=12 * 3600 * 100)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--seed", type=int, default=20240601)
    ap.add_argument("--pair", action="store_true", help="the aligned 12 h pair of bench_campaign")
    ap.add_argument("--npz", help="a saved difference series: arrays x, t, segments")
    ap.add_argument("--profile", action="store_true")
    a = ap.parse_args(argv)
    sigma_ref = 0.3
    if a.npz:
        z = np.load(a.npz)
        x, t = np.ascontiguousarray(z["x"], dtype=float), np.ascontiguousarray(z["t"], dtype=float)
        segments = [tuple(int(v) for v in s) for s in z["segments"]]
        rate, sigma_ref = 1.0 / float(np.median(np.diff(t[:10_000]))), 0.005
    elif a.pair:
        x, t, segments = pair_series()
        rate = 50.0
    else:
        x, t = series(a.n, a.seed)
        segments, rate = None, 100.0
    n = x.size
    base = _best(lambda: np.fft.rfft(x), a.repeat)
    print(f"n = {n:,} samples ({n / rate / 3600:.3g} h at {rate:g} Hz), best of {a.repeat}")
    print(f"{'baseline: one numpy rfft of the series':40s}: {base * 1e3:9.1f} ms   1.0 FFT")

    kw = dict(segments=segments)
    per = dg.periodic_components(x, t, **kw)
    removed = [c for c in per if c.removed]
    parts = [
        ("periodic_components", lambda: dg.periodic_components(x, t, **kw)),
        ("variance_uncertainty", lambda: dg.variance_uncertainty(x, t=t, periodic=removed, **kw)),
        ("mean_uncertainty", lambda: dg.mean_uncertainty(x, t=t, periodic=removed, **kw)),
        ("stationarity", lambda: dg.stationarity(x, t, remove=removed, **kw)),
        ("error_law", lambda: dg.error_law(x, sigma_ref=sigma_ref, **kw)),
        ("allan", lambda: dg.allan(x, rate, **kw)),
    ]
    tot = 0.0
    for name, fn in parts:
        s = _best(fn, a.repeat)
        tot += s
        print(f"{name:40s}: {s * 1e3:9.1f} ms  {s / base:6.1f} FFT")
    print(f"{'sum of the parts (standalone)':40s}: {tot * 1e3:9.1f} ms  {tot / base:6.1f} FFT")
    s = _best(lambda: dg.diagnose(x, t, sigma_ref=sigma_ref, **kw), a.repeat)
    print(f"{'diagnose':40s}: {s * 1e3:9.1f} ms  {s / base:6.1f} FFT")
    c0 = time.process_time()
    d = dg.diagnose(x, t, sigma_ref=sigma_ref, **kw)
    c1 = time.process_time() - c0
    print(f"{'diagnose, CPU time of one call':40s}: {c1 * 1e3:9.1f} ms")
    import tracemalloc

    tracemalloc.start()
    dg.diagnose(x, t, sigma_ref=sigma_ref, **kw)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    print(f"{'diagnose peak extra memory (tracemalloc)':40s}: {peak / 2**20:9.1f} MB  "
          f"{peak / x.nbytes:6.1f} x the input series")
    sd, sb, heavy = cold(a.repeat)
    print(f"{'cold: fresh process, diagnose 50 k':40s}: {sd * 1e3:9.1f} ms  {sd / sb:6.2f} x a process "
          f"importing numpy + scipy.special ({sb * 1e3:.0f} ms); heavy imports: {heavy}")
    print(f"results: n_eff = {d.n_eff:.6g}, periodic = "
          f"{[(c.label, round(c.amplitude, 5), round(c.p_value, 4)) for c in d.periodic]}, "
          f"stationary = {d.stationarity.stationary}, model = {d.law.recommended_model}, "
          f"reservations = {list(d.reservations)}")
    print(f"{'accuracy: quantity':40s}  {'diagnose':>14s}  {'independent':>14s}  rel. diff")
    for name, got, ref in accuracy(x, t, segments, d, sigma_ref):
        rel = abs(got - ref) / abs(ref) if ref else abs(got - ref)
        print(f"{name:40s}  {got:14.8g}  {ref:14.8g}  {rel:.1e}")
    if a.profile:
        import cProfile
        import pstats

        pr = cProfile.Profile()
        pr.enable()
        dg.diagnose(x, t, sigma_ref=sigma_ref, **kw)
        pr.disable()
        pstats.Stats(pr).sort_stats("cumulative").print_stats(30)


if __name__ == "__main__":
    main()
