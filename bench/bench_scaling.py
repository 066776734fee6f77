"""Scaling of `headcheck analyze` with log length (issue 15), run by hand, not a test:

    python bench/bench_scaling.py                   # 1 h, 12 h and 120 h (120 h: ~1.5 GB of CSV)
    python bench/bench_scaling.py --sizes 1,12      # only these lengths (hours)
    python bench/bench_scaling.py --keep DIR        # keep the generated logs in DIR

For each length a CSV pair is written block by block (1 h blocks, bounded memory) with the
seeded generator of bench_readers (``heading_truth``: manoeuvres across north plus sea-wave
yaw; ``write_csv``: fixed-width rows): tested at 100 Hz, reference at 50 Hz. The tested log
adds a bias, a Schuler oscillation (84.4 min) and noise, and its stamps run ahead by a small
clock offset (tested clock minus reference clock = ``CLOCK_OFFSET_S``).

Timed as whole processes, each a fresh interpreter started from a small runner that reports
its child's wall time and peak RSS (``resource.getrusage(RUSAGE_CHILDREN)`` in the runner, so
the benchmark's own memory does not leak into the figure):

* ``memory``: ``headcheck analyze --run A --tested T --reference R --sigma-ref .. --eps-ref ..
  --sigma-max .. --offset auto --json`` (the whole pipeline with every diagnostic it runs);
* ``default``: the same without ``--offset`` (the default: no clock-offset estimate), the issue's
  command; the 12 ms offset left in the data makes the difference strongly correlated, so the
  diagnostics work on a long correlation window;
* ``stream``: the same with ``--stream`` when ``headcheck analyze --help`` lists it (else said
  and skipped);
* ``naive``: bench_readers.naive_pair (pandas.read_csv + numpy.interp of the raw headings,
  wrong across north) in a fresh interpreter too, pandas import included: the baseline;
* ``nmea``: ``memory`` on the same pair written as logger-stamped NMEA 0183
  (``1717200000.010,$HEHDT,123.456,T*hh``, bench_readers.write_nmea), both channels;
* ``pynmea2``: pynmea2.parse of the tested NMEA file alone (stamp split off, heading and stamp
  to float), timed in a fresh interpreter on its first PYNMEA2_LINES lines and extrapolated
  per line to the whole file (stated in the table); ``nmea`` should be >= 30x faster.

Time is the best of N runs (N = 3 up to 12 h, 1 above, ``--repeat``), peak RSS the largest of those
runs. The runs go in rounds, each mode once per round in an order rotated from round to round, so
that on a machine whose speed drifts every mode's best samples the same phases as the naive
pipeline's; the summary also gives the median over the rounds of each mode's time over the naive
time of the same round, and from 3 rounds their geometric mean with a 95 % confidence interval
(Student t on the log ratios): "no slower than naive" is supported when the interval lies below 1.
Before timing, each mode runs once on a 6-minute pair (kernels loaded or compiled; that
first-run time is printed, not tabled). In-memory modes are skipped with a message when 1.3 x
the RAM they would need (the growth per line measured on the shorter lengths, scaled) is not
available; a length is skipped when the disk cannot hold its pair; a mode whose process fails
is reported and skipped. Results also go to bench/out/bench_scaling.json.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
import bench_readers  # noqa: E402  (THE seeded log generator and the naive pipeline)

OUT = HERE / "out"
CLOCK_OFFSET_S = 0.012  # tested clock minus reference clock, s
BIAS_DEG = 0.02
SCHULER_PERIOD_S = 5064.0  # 84.4 min
SCHULER_AMP_DEG = 0.03
NOISE_TESTED_DEG, NOISE_REF_DEG = 0.01, 0.005
ROW_BYTES = 23  # bench_readers.write_csv rows: '1717200000.010,123.456\n'
NMEA_ROW_BYTES = 35  # bench_readers.write_nmea rows: '1717200000.010,$HEHDT,123.456,T*hh\n'
PYNMEA2_LINES = 200_000  # lines pynmea2 parses per timing (then extrapolated per line)
MODES = ("memory", "default", "stream", "nmea", "naive", "pynmea2")
HEADER = b"time,heading\n"
# peak RSS per tested line when nothing has been measured yet in this run (issue 15: 12 h
# in memory 760-770 MB for 4.32 M lines, ~180 B/line; pandas with two float columns and
# its parse buffers ~ 150 B/line): only used to decide whether the larger sizes fit. Once a
# length is measured, the growth above the 6-min pair's peak is scaled instead.
PRIOR_B_PER_LINE = {"memory": 200.0, "default": 200.0, "naive": 150.0, "stream": 0.0, "nmea": 200.0, "pynmea2": 0.0}

ARGS = ["--sigma-ref", "0.005", "--eps-ref", "0.05", "--sigma-max", "0.06", "--units", "deg"]

RUNNER = r"""
import json, resource, subprocess, sys, time
with open(sys.argv[1], "wb") as out:
    t0 = time.perf_counter()
    p = subprocess.run(sys.argv[2:], stdout=out, stderr=subprocess.PIPE)
    wall = time.perf_counter() - t0
ru = resource.getrusage(resource.RUSAGE_CHILDREN)
print(json.dumps({"rc": p.returncode, "s": wall, "peak_mb": ru.ru_maxrss / 1024,
                  "stderr": p.stderr.decode(errors="replace")[-3000:]}))
"""

NAIVE = r"""
import json, sys
sys.path.insert(0, sys.argv[1])
import bench_readers
print(json.dumps(bench_readers.naive_pair(sys.argv[2], sys.argv[3])))
"""

PYNMEA2 = r"""
import json, sys
sys.path.insert(0, sys.argv[1])
import bench_readers
per_line = bench_readers.pynmea2_rate(sys.argv[2], int(sys.argv[3]))
print(json.dumps({"per_line_s": per_line, "lines_timed": int(sys.argv[3]), "lines": int(sys.argv[4]),
                  "extrapolated_s": per_line * int(sys.argv[4])}))
"""


def write_pair(hours, folder, seed=20240615, block_h=1.0, nmea=False):
    """Tested (100 Hz) and reference (50 Hz) CSV logs of `hours`, written in blocks of
    `block_h` hours with bench_readers.write_csv (a part file per block, appended); with
    ``nmea``, the same samples also as logger-stamped NMEA (bench_readers.write_nmea), under the
    keys ``tested_nmea`` and ``reference_nmea``."""
    rng = np.random.default_rng([seed, int(round(hours * 3600))])
    paths = pair_paths(hours, folder, nmea)
    part = Path(folder) / "part.tmp"
    nblocks = max(1, int(np.ceil(hours / block_h - 1e-9)))
    files = {k: open(p, "wb") for k, p in paths.items()}
    try:
        for k, f in files.items():
            if not k.endswith("_nmea"):
                f.write(HEADER)
        for b in range(nblocks):
            h0, h1 = b * block_h, min(hours, (b + 1) * block_h)
            for name, hz, sd in (("tested", 100, NOISE_TESTED_DEG), ("reference", 50, NOISE_REF_DEG)):
                i = np.arange(int(round(h0 * 3600 * hz)), int(round(h1 * 3600 * hz)), dtype=np.int64)
                t_true = i / hz + (0.003 if name == "tested" else 0.0)  # s since T0
                h = bench_readers.heading_truth(t_true) + rng.normal(0.0, sd, i.size)
                stamp = t_true
                if name == "tested":
                    h = h + BIAS_DEG + SCHULER_AMP_DEG * np.sin(2 * np.pi * t_true / SCHULER_PERIOD_S)
                    stamp = t_true + CLOCK_OFFSET_S
                bench_readers.write_csv(part, bench_readers.T0 + stamp, h % 360.0)
                data = part.read_bytes()
                assert data.startswith(HEADER)
                files[name].write(memoryview(data)[len(HEADER):])
                if nmea:
                    bench_readers.write_nmea(part, bench_readers.T0 + stamp, h % 360.0)
                    files[name + "_nmea"].write(part.read_bytes())
    finally:
        for f in files.values():
            f.close()
        part.unlink(missing_ok=True)
    return paths


def pair_paths(hours, folder, nmea=False) -> dict:
    names = {"tested": f"tested_{hours:g}h.csv", "reference": f"reference_{hours:g}h.csv"}
    if nmea:
        names.update(tested_nmea=f"tested_{hours:g}h.nmea", reference_nmea=f"reference_{hours:g}h.nmea")
    return {k: Path(folder) / v for k, v in names.items()}


def file_bytes(hours, hz, key="tested"):
    if key.endswith("_nmea"):
        return int(round(hours * 3600 * hz)) * NMEA_ROW_BYTES
    return int(round(hours * 3600 * hz)) * ROW_BYTES + len(HEADER)


def pair_bytes(hours, nmea=False):
    return sum(file_bytes(hours, 100 if k.startswith("tested") else 50, k) for k in pair_paths(hours, ".", nmea))


def kept_pair(hours, folder, nmea=False):
    """The pair of `hours` already in `folder` (a previous --keep run: same sizes, same seed), or None."""
    paths = pair_paths(hours, folder, nmea)
    ok = all(p.exists() and p.stat().st_size == file_bytes(hours, 100 if k.startswith("tested") else 50, k)
             for k, p in paths.items())
    return paths if ok else None


def mem_available_mb():
    try:
        for ln in open("/proc/meminfo"):
            if ln.startswith("MemAvailable:"):
                return int(ln.split()[1]) / 1024
    except OSError:
        pass
    return float("inf")


def precompile():
    """Write headcheck's bytecode, as ``pip install`` of a wheel does: an editable install under
    PYTHONDONTWRITEBYTECODE=1 would otherwise compile every module in every timed process
    (~0.19 s here), while the naive pipeline's pandas comes with its bytecode."""
    import compileall

    import headcheck

    compileall.compile_dir(str(Path(headcheck.__file__).parent), quiet=1)
    print(f"headcheck bytecode compiled (PYTHONDONTWRITEBYTECODE={os.environ.get('PYTHONDONTWRITEBYTECODE', '(unset)')})")


def headcheck_cmd():
    exe = Path(sys.executable).parent / "headcheck"  # the console script itself (no pyenv shim)
    if exe.exists():
        return [str(exe)]
    return [sys.executable, "-c", "import sys; from headcheck.cli import main; sys.exit(main())"]


def has_stream(hc):
    p = subprocess.run([*hc, "analyze", "--help"], capture_output=True, text=True)
    return p.returncode == 0 and "--stream" in p.stdout


def run(cmd, tmp):
    """One whole process through RUNNER: {'s', 'peak_mb', 'stdout'}; raises on failure."""
    out = Path(tmp) / "child_stdout"
    p = subprocess.run([sys.executable, "-c", RUNNER, str(out), *map(str, cmd)], capture_output=True, text=True)
    if p.returncode:
        raise RuntimeError(p.stderr[-3000:])
    r = json.loads(p.stdout.strip().splitlines()[-1])
    r["stdout"] = out.read_text(errors="replace")
    if r["rc"]:
        raise RuntimeError(f"exit {r['rc']}: {' '.join(map(str, cmd))}\n{r['stderr']}")
    return r


def commands(hc, paths, offset, nt=0):
    def analyze(t, r, off=offset):
        return [*hc, "analyze", "--run", "A", "--tested", t, "--reference", r, *ARGS,
                *(["--offset", off] if off else []), "--json"]

    cmd = {"memory": analyze(paths["tested"], paths["reference"]),
           "default": analyze(paths["tested"], paths["reference"], None),
           "stream": [*analyze(paths["tested"], paths["reference"]), "--stream"]}
    if "tested_nmea" in paths:
        cmd["nmea"] = analyze(paths["tested_nmea"], paths["reference_nmea"])
        cmd["pynmea2"] = [sys.executable, "-c", PYNMEA2, HERE, paths["tested_nmea"], min(PYNMEA2_LINES, nt), nt]
    cmd["naive"] = [sys.executable, "-c", NAIVE, HERE, paths["tested"], paths["reference"]]
    return cmd


def _get(d, *path):
    for k in path:
        if isinstance(d, dict):
            d = d.get(k)
        elif isinstance(d, list) and isinstance(k, int) and len(d) > k:
            d = d[k]
        else:
            return None
    return d


def summary(mode, stdout):
    """A few numbers from the child's JSON, to see that the modes agree (not timed).
    n_eff: n / tau_var (the variance's; in memory runs[].n_eff, streaming n / tau_var of
    runs[].alignment.diagnostics when runs[].n_eff is empty); n_eff_mean: n / tau_x (in memory
    runs[].diagnostics.n_eff_mean, streaming runs[].alignment.diagnostics.n_eff)."""
    try:
        d = json.loads(stdout)
    except ValueError:
        return {}
    if mode == "naive":
        return {"n": d.get("n"), "mean": d.get("mean"), "sd": d.get("sd")}
    if mode == "pynmea2":
        return d
    r = _get(d, "runs", 0) or {}
    out = {k: r.get(k) for k in ("n", "mean", "sigma", "time_offset_s", "verdict", "n_eff")}
    out["n_eff_mean"] = _get(r, "diagnostics", "n_eff_mean")
    sd = _get(r, "alignment", "diagnostics") or {}
    if out["n_eff_mean"] is None:
        out["n_eff_mean"] = sd.get("n_eff")
    if out["n_eff"] is None and sd.get("tau_var") and out["n"]:
        out["n_eff"] = out["n"] / sd["tau_var"]  # the variance's n_eff, as runs[].n_eff in memory
    return {k: (round(v, 6) if isinstance(v, float) else v) for k, v in out.items()}


def paired_ratio(ratios, level=0.95):
    """Geometric mean of a mode's same-round time ratios to the naive run and its confidence
    interval (Student t on the log ratios: the rounds pair the two under the same machine
    phase, so the log ratios are taken as independent); None with fewer than 3 rounds.
    Returns {'n', 'geo_mean', 'ci': [lo, hi], 'level'}."""
    r = np.log(np.asarray(ratios, dtype=float))
    if r.size < 3:
        return None
    from scipy import stats

    m, se = float(r.mean()), float(r.std(ddof=1)) / np.sqrt(r.size)
    h = float(stats.t.ppf(0.5 + level / 2, r.size - 1)) * se
    return {"n": int(r.size), "geo_mean": float(np.exp(m)), "ci": [float(np.exp(m - h)), float(np.exp(m + h))],
            "level": level}


def _rounds(row) -> str:
    """The median of a mode's same-round ratios to the naive run, when there are several rounds,
    and their geometric mean with its confidence interval, from 3 rounds."""
    x = row.get("x_naive_rounds")
    if x is None or row["repeat"] <= 1:
        return ""
    out = f" (median of its {row['repeat']} same-round ratios: {x:.2f}"
    p = row.get("x_naive_paired")
    if p:
        out += (f"; geometric mean {p['geo_mean']:.3f}, {100 * p['level']:.0f} % CI {p['ci'][0]:.3f}-{p['ci'][1]:.3f}: "
                + ("below 1" if p["ci"][1] < 1 else "above 1" if p["ci"][0] > 1 else "1 inside"))
    return out + ")"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sizes", default="1,12,120", help="comma-separated lengths in hours (default 1,12,120)")
    ap.add_argument("--keep", metavar="DIR", help="write the logs into DIR and keep them (default: a temporary folder)")
    ap.add_argument("--repeat", type=int, help="runs per mode (default 3 up to 12 h, 1 above)")
    ap.add_argument("--offset", default="auto", help="--offset passed to headcheck analyze (default auto)")
    ap.add_argument("--modes", default="memory,default,stream,nmea,naive,pynmea2", help=f"subset of {','.join(MODES)}")
    a = ap.parse_args(argv)
    sizes = sorted(float(s) for s in a.sizes.split(",") if s.strip())
    modes = [m for m in MODES if m in a.modes.split(",")]
    nmea = "nmea" in modes or "pynmea2" in modes
    hc = headcheck_cmd()
    precompile()
    if "stream" in modes and not has_stream(hc):
        print("headcheck analyze has no --stream option (not in `headcheck analyze --help`): stream mode skipped")
        modes.remove("stream")
    OUT.mkdir(exist_ok=True)
    if a.keep:
        Path(a.keep).mkdir(parents=True, exist_ok=True)
    tmp = tempfile.TemporaryDirectory(prefix="bench_scaling_", dir=None if a.keep else OUT)
    folder = Path(a.keep) if a.keep else Path(tmp.name)
    load = os.getloadavg() if hasattr(os, "getloadavg") else (float("nan"),) * 3
    print(f"{os.cpu_count()} CPUs, load average {load[0]:.1f} {load[1]:.1f} {load[2]:.1f} (timings on a loaded "
          f"machine are upper bounds), {mem_available_mb():.0f} MB RAM available")
    print(f"logs in {folder}{' (kept)' if a.keep else ' (deleted at the end)'}; headcheck = {' '.join(hc)}; "
          f"HEADCHECK_JIT={os.environ.get('HEADCHECK_JIT', '(unset)')}", flush=True)

    rows, res = [], {"sizes_h": sizes, "modes": modes, "clock_offset_s": CLOCK_OFFSET_S, "args": ARGS,
                     "offset": a.offset, "warmup": {}, "runs": [],
                     "machine": {"cpus": os.cpu_count(), "load_avg_start": load, "mem_available_mb": mem_available_mb()}}
    slope = {}  # RSS MB per tested line above the 6-min pair's peak, by mode (largest so far)
    base = {}  # peak RSS MB of the 6-min pair, by mode
    nt_warm = int(round(0.1 * 3600 * 100))
    try:
        warm = write_pair(0.1, folder, nmea=nmea)
        for mode, cmd in commands(hc, warm, a.offset, nt_warm).items():
            if mode in modes:
                try:
                    r = run(cmd, tmp.name)
                except RuntimeError as e:
                    print(f"{mode}: failed on the 6-min pair, mode skipped:\n{str(e)[-1500:]}", flush=True)
                    modes.remove(mode)
                    continue
                res["warmup"][mode] = r["s"]
                base[mode] = r["peak_mb"]
        print("first run on a 6-min pair (kernels loaded/compiled, imports): "
              + ", ".join(f"{m} {s:.2f} s" for m, s in res["warmup"].items()), flush=True)
        for p in warm.values():
            p.unlink()

        for hours in sizes:
            need, free = pair_bytes(hours, nmea), shutil.disk_usage(folder).free
            nt = int(round(hours * 3600 * 100))
            paths = kept_pair(hours, folder, nmea) if a.keep else None
            if paths is not None:
                print(f"{hours:g} h: reusing the kept pair in {folder} ({need / 2**20:.0f} MB, {nt} tested lines)",
                      flush=True)
            elif need * 1.1 + 2**30 > free:
                print(f"{hours:g} h: skipped, the pair needs {need / 2**30:.2f} GB and {folder} has "
                      f"{free / 2**30:.2f} GB free", flush=True)
                continue
            else:
                t0 = time.perf_counter()
                paths = write_pair(hours, folder, nmea=nmea)
                print(f"{hours:g} h: wrote {need / 2**20:.0f} MB ({nt} tested lines at 100 Hz, {nt // 2} reference "
                      f"at 50 Hz) in {time.perf_counter() - t0:.1f} s", flush=True)
            repeat = a.repeat or (3 if hours <= 12 else 1)
            size_rows = {}
            todo = {}
            for mode, cmd in commands(hc, paths, a.offset, nt).items():
                if mode not in modes:
                    continue
                per_line = slope.get(mode, PRIOR_B_PER_LINE[mode] / 2**20)
                est, avail = base[mode] + per_line * (nt - nt_warm), mem_available_mb()
                if est * 1.3 > avail:
                    print(f"  {mode}: skipped, it would need ~{est:.0f} MB of RAM and {avail:.0f} MB are "
                          f"available", flush=True)
                    continue
                todo[mode] = cmd
            # rounds: each mode once per round, in an order rotated from round to round, so that
            # every mode's best of N samples the same phases of a busy machine as the naive one
            order = list(todo)
            runs = {m: [] for m in order}
            for k in range(repeat):
                for mode in order[k % len(order):] + order[: k % len(order)]:
                    if mode not in runs or (mode == "pynmea2" and runs[mode]):
                        continue
                    try:
                        runs[mode].append(dict(run(todo[mode], tmp.name), round=k))
                    except RuntimeError as e:
                        print(f"  {mode}: failed, skipped at {hours:g} h:\n{str(e)[-1500:]}", flush=True)
                        del runs[mode]
            naive_by_round = {r["round"]: r["s"] for r in runs.get("naive", [])}
            for mode in order:
                if mode not in runs:
                    continue
                rs = runs[mode]
                best = min(rs, key=lambda r: r["s"])
                peak = max(r["peak_mb"] for r in rs)
                if mode == "pynmea2":  # the whole file's parse time, extrapolated from the timed lines
                    best = dict(best, s=summary(mode, best["stdout"])["extrapolated_s"])
                if mode not in ("stream", "pynmea2") and nt >= 2 * nt_warm:
                    slope[mode] = max(slope.get(mode, 0.0), (peak - base[mode]) / (nt - nt_warm))
                paired = [r["s"] / naive_by_round[r["round"]] for r in rs if r["round"] in naive_by_round]
                size_rows[mode] = {"hours": hours, "mode": mode, "repeat": len(rs), "s": best["s"],
                                   "all_s": [r["s"] for r in rs],
                                   "x_naive_rounds": float(np.median(paired)) if paired and mode != "pynmea2" else None,
                                   "x_naive_paired": paired_ratio(paired) if mode not in ("pynmea2", "naive") else None,
                                   "peak_mb": peak, "summary": summary(mode, best["stdout"])}
                print(f"  {mode:<7} best of {len(rs)}: {best['s']:.2f} s, peak RSS {peak:.0f} MB; "
                      f"{size_rows[mode]['summary']}", flush=True)
            nv = size_rows.get("naive")
            for r in size_rows.values():
                r["x_naive"] = r["s"] / nv["s"] if nv else None
                r["rss_x_naive"] = r["peak_mb"] / nv["peak_mb"] if nv else None
                rows.append(r)
            res["runs"] = rows
            (OUT / "bench_scaling.json").write_text(json.dumps(res, indent=2, default=str))
            if not a.keep:
                for p in paths.values():
                    p.unlink()
    finally:
        tmp.cleanup()

    by = {(r["hours"], r["mode"]): r for r in rows}
    stream_rows = {r["hours"]: r["peak_mb"] for r in rows if r["mode"] == "stream"}
    print()
    print(f"{'size':>7}  {'mode':<7}{'time s':>9}{'peak RSS MB':>13}{'x naive':>9}{'RSS x naive':>13}")
    for r in rows:
        xn = f"{r['x_naive']:.2f}" if r["x_naive"] is not None else "-"
        rn = f"{r['rss_x_naive']:.2f}" if r["rss_x_naive"] is not None else "-"
        print(f"{r['hours']:>6g}h  {r['mode']:<7}{r['s']:>9.2f}{r['peak_mb']:>13.0f}{xn:>9}{rn:>13}")
    if len(stream_rows) > 1:
        hs = sorted(stream_rows)
        print(f"stream peak RSS, {hs[-1]:g} h / {hs[-2]:g} h: {stream_rows[hs[-1]] / stream_rows[hs[-2]]:.3f} "
              f"(target: within 10 %)")
    m12 = by.get((12.0, "memory"))
    if m12 and m12["x_naive"] is not None:
        print(f"12 h in memory: {m12['x_naive']:.2f} x naive{_rounds(m12)} (target <= 1.0), peak RSS "
              f"{m12['peak_mb']:.0f} MB (target < 400)")
    d12 = by.get((12.0, "default"))
    if d12 and d12["x_naive"] is not None:
        print(f"12 h in memory without --offset (the default, no clock-offset estimate): {d12['x_naive']:.2f} x "
              f"naive{_rounds(d12)} (target <= 1.0), peak RSS {d12['peak_mb']:.0f} MB (target < 400)")
    n12, p12 = by.get((12.0, "nmea")), by.get((12.0, "pynmea2"))
    if n12 and n12["x_naive"] is not None:
        print(f"12 h NMEA pair in memory: {n12['x_naive']:.2f} x naive{_rounds(n12)} (target <= 1.0), peak RSS "
              f"{n12['peak_mb']:.0f} MB (target < 400)")
    if n12 and p12:
        print(f"pynmea2 on the tested NMEA file alone (extrapolated from {PYNMEA2_LINES} lines): {p12['s']:.1f} s, "
              f"{p12['s'] / n12['s']:.0f} x the whole NMEA analyze (target >= 30)")
    s120 = by.get((120.0, "stream"))
    if s120:
        print(f"120 h streaming: {s120['s']:.1f} s (target < 60)")
    reps = sorted({(r["hours"], r["repeat"]) for r in rows if r["mode"] != "pynmea2"})  # (pynmea2: one run)
    how = ", ".join(f"{h:g} h best of {n}" if n > 1 else f"{h:g} h one run" for h, n in reps)
    label = {"memory": "`analyze` (in memory)", "default": "`analyze` without `--offset` (in memory)", "stream": "`analyze --stream`", "naive": "naive pandas + np.interp",
             "nmea": "`analyze`, NMEA pair (in memory)",
             "pynmea2": f"pynmea2, tested NMEA file only (extrapolated from {PYNMEA2_LINES} lines)"}
    print(f"\nREADME lines (whole processes, imports included; {how}; peak RSS = max over the runs; "
          f"CSV pair unless NMEA is named, tested 100 Hz, reference 50 Hz, `--offset {a.offset}`; "
          f"{os.cpu_count()} CPUs):\n")
    print("| length | mode | time (s) | peak RSS (MB) | time / naive |")
    print("|---:|---|---:|---:|---:|")
    for r in rows:
        xn = f"{r['x_naive']:.2f}" if r["x_naive"] is not None else "-"
        print(f"| {r['hours']:g} h | {label[r['mode']]} | {r['s']:.2f} | {r['peak_mb']:.0f} | {xn} |")


if __name__ == "__main__":
    main()
