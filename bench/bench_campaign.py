"""Time `headcheck analyze` on a 12-hour campaign (run by hand: python bench/bench_campaign.py [--hours H]).

One run: tested INS at 100 Hz (NMEA, 4.32 M lines for 12 h), reference at 50 Hz (CSV), generated
with a fixed seed by bench_readers.generate. Prints the time of each stage of the pipeline
(read, align, diagnostics, method, report) and its ratio to a baseline measured in the same run:
reading both files into memory as bytes (the I/O floor of any analysis).
"""

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import bench_readers  # noqa: E402  (the seeded generator of 12-hour logs)


def _t(f):
    t0 = time.perf_counter()
    out = f()
    return time.perf_counter() - t0, out


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--hours", type=float, default=12.0)
    a = ap.parse_args(argv)
    from headcheck import align, campaign, diagnostics, method, readers, report
    from headcheck.angles import from_deg
    from headcheck.reference import Reference
    from headcheck.stats import Moments

    bench_readers.OUT.mkdir(exist_ok=True)
    paths, nt = bench_readers.generate(a.hours, f"campaign{a.hours:g}h", np.random.default_rng(12))
    t_base, _ = _t(lambda: (paths["nmea"].read_bytes(), paths["ref"].read_bytes()))
    t_rt, tl = _t(lambda: readers.read_heading(paths["nmea"]))
    t_rr, rl = _t(lambda: readers.read_heading(paths["ref"]))
    t_al, al = _t(lambda: align.align(tl, rl, offset="auto"))
    x = from_deg(al.x, "arcmin")
    t_mo, mom = _t(lambda: Moments.from_array(x))
    t_di, diag = _t(lambda: diagnostics.diagnose(x, al.t, sigma_ref=0.3, segments=al.segments))
    ref = Reference.from_eps_ref(0.3, 0.05)
    t_me, est = _t(lambda: method.estimate_moments(mom, ref, 1.0, var_dx=diag.var_dx))
    toml = bench_readers.OUT / "campaign.toml"
    toml.write_text(f'units = "arcmin"\n[reference]\nsigma_ref = 0.3\neps_ref = 0.05\n[norm]\nsigma_max = 1.0\n'
                    f'[align]\noffset = "auto"\n[[runs]]\nname = "12 h"\ntested = "{paths["nmea"]}"\n'
                    f'reference = "{paths["ref"]}"\n')
    t_all, res = _t(lambda: campaign.analyze_campaign(toml))
    with tempfile.TemporaryDirectory() as tmp:
        t_rep, _ = _t(lambda: report.write_report(res, tmp))
    print(f"{a.hours:g} h run: tested {nt} lines (100 Hz NMEA), reference {rl.n} samples (50 Hz CSV); "
          f"n = {mom.n}, sigma~ = {est.sigma:.4g} arcmin, n_eff = {diag.n_eff:.4g}")
    print(f"{'stage':<34}{'seconds':>9}{'x baseline':>12}")
    rows = (("baseline: read both files as bytes", t_base), ("read tested NMEA", t_rt),
            ("read reference CSV", t_rr), ("align (offset auto)", t_al), ("moments", t_mo),
            ("diagnostics", t_di), ("method", t_me), ("analyze_campaign (all of it)", t_all),
            ("write_report", t_rep), ("analyze + report", t_all + t_rep))
    for name, t in rows:
        print(f"{name:<34}{t:>9.3f}{t / t_base:>12.1f}")


if __name__ == "__main__":
    main()
