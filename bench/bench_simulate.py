"""Benchmark: table 2 by the full path (2 n normals per repetition) vs the fast path (chi2 law).

Run by hand: ``python bench/bench_simulate.py [--repeat R]``. Prints the wall time of each path
(best of R) and the ratio full / fast, both measured in this run.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from headcheck import simulate

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _timing import best as _best  # noqa: E402


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--seed", type=int, default=simulate.DEFAULT_SEED)
    a = ap.parse_args(argv)
    fast = _best(lambda: simulate.table2(seed=a.seed, fast=True), a.repeat)
    full = _best(lambda: simulate.table2(seed=a.seed, fast=False), a.repeat)
    n100 = _best(lambda: simulate.table2(seed=a.seed, fast=False, ns=(100,)), a.repeat)
    print(f"table2 fast path (chi2 law)        : {fast * 1e3:9.2f} ms  (baseline)")
    print(f"table2 full path (2n normals/rep)  : {full * 1e3:9.2f} ms  ratio full/fast = {full / fast:,.0f}")
    print(f"  of which the n = 100 cells        : {n100 * 1e3:9.2f} ms")
    print(f"  per n = 1e6 repetition (approx.)  : {(full - n100) / (6 * 21) * 1e3:9.2f} ms "
          "(6 cells x ~21 draws incl. redraws)")


if __name__ == "__main__":
    main()
