"""Time the demo: generation, analysis and report (run by hand: python bench/bench_report.py).

Prints seconds per stage and each stage's ratio to a baseline measured in the same run: reading
every demo file and splitting it into lines (the I/O floor of any analysis of these files).
"""

import tempfile
import time
from pathlib import Path

import numpy as np


def _t(f):
    t0 = time.perf_counter()
    out = f()
    return time.perf_counter() - t0, out


def main(seed: int = 0) -> None:
    from headcheck import campaign, demo, report

    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        t_gen, toml = _t(lambda: demo.write_demo_campaign(tmp / "data", rng=np.random.default_rng(seed)))
        files = [p for p in (tmp / "data").iterdir() if p.suffix in (".csv", ".nmea")]
        t_base, n_lines = _t(lambda: sum(len(p.read_bytes().splitlines()) for p in files))
        t_an, result = _t(lambda: campaign.analyze_campaign(toml))
        t_rep, _ = _t(lambda: report.write_report(result, tmp / "out"))
        t_html, html = _t(lambda: report.render_report(result))  # warm: figures only
        size = (tmp / "out" / "report.html").stat().st_size
    print(f"demo files: {len(files)}, {n_lines} lines; report.html {size / 1e6:.2f} MB")
    print(f"{'stage':<28}{'seconds':>9}{'x baseline':>12}")
    for name, t in (("baseline (read + split)", t_base), ("demo generation", t_gen),
                    ("analysis (campaign)", t_an), ("write_report (cold)", t_rep),
                    ("render_report (warm)", t_html), ("total gen+analysis+report", t_gen + t_an + t_rep)):
        print(f"{name:<28}{t:>9.3f}{t / t_base:>12.1f}")


if __name__ == "__main__":
    main()
