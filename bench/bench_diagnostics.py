"""Benchmark: diagnostics.diagnose and its parts on a seeded 12-hour 100 Hz run (4.32 M samples).

Run by hand: ``python bench/bench_diagnostics.py [--n N] [--repeat R] [--seed S] [--profile]``.
The series is white noise + AR(1) (rho = 0.999, 10 s correlation) + a Schuler oscillation, t at
100 Hz. Prints the wall time (best of R) of each public step that diagnose runs and of diagnose
itself, each as a ratio to a baseline measured in this run: one real FFT of the full length
(scipy.fft.rfft at next_fast_len), i.e. "how many full-length FFTs is this worth".
Also prints the peak memory that one diagnose call allocates (tracemalloc, numpy arrays included)
in units of the input series' size. ``--profile`` adds a cProfile listing of one diagnose call.
"""

from __future__ import annotations

import argparse
import math
import sys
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


def main(argv=None):
    from scipy import fft as sfft

    from headcheck import diagnostics as dg

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=12 * 3600 * 100)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--seed", type=int, default=20240601)
    ap.add_argument("--profile", action="store_true")
    a = ap.parse_args(argv)
    x, t = series(a.n, a.seed)
    n = x.size
    nfft = sfft.next_fast_len(n, real=True)
    base = _best(lambda: sfft.rfft(x, nfft), a.repeat)
    print(f"n = {n:,} samples ({n / 360000:.3g} h at 100 Hz), best of {a.repeat}")
    print(f"{'baseline: one rfft of length ' + str(nfft):40s}: {base * 1e3:9.1f} ms   1.0 FFT")

    per = dg.periodic_components(x, t)
    removed = [c for c in per if c.removed]
    rate = 100.0
    parts = [
        ("periodic_components", lambda: dg.periodic_components(x, t)),
        ("variance_uncertainty", lambda: dg.variance_uncertainty(x, t=t, periodic=removed)),
        ("mean_uncertainty", lambda: dg.mean_uncertainty(x, t=t, periodic=removed)),
        ("stationarity", lambda: dg.stationarity(x, t, remove=removed)),
        ("error_law", lambda: dg.error_law(x, sigma_ref=0.3)),
        ("allan", lambda: dg.allan(x, rate)),
    ]
    tot = 0.0
    for name, fn in parts:
        s = _best(fn, a.repeat)
        tot += s
        print(f"{name:40s}: {s * 1e3:9.1f} ms  {s / base:6.1f} FFT")
    print(f"{'sum of the parts (standalone)':40s}: {tot * 1e3:9.1f} ms  {tot / base:6.1f} FFT")
    s = _best(lambda: dg.diagnose(x, t, sigma_ref=0.3), a.repeat)
    print(f"{'diagnose':40s}: {s * 1e3:9.1f} ms  {s / base:6.1f} FFT")
    import tracemalloc

    tracemalloc.start()
    dg.diagnose(x, t, sigma_ref=0.3)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    print(f"{'diagnose peak extra memory (tracemalloc)':40s}: {peak / 2**20:9.1f} MB  "
          f"{peak / x.nbytes:6.1f} x the input series")
    if a.profile:
        import cProfile
        import pstats

        pr = cProfile.Profile()
        pr.enable()
        dg.diagnose(x, t, sigma_ref=0.3)
        pr.disable()
        pstats.Stats(pr).sort_stats("cumulative").print_stats(30)


if __name__ == "__main__":
    main()
