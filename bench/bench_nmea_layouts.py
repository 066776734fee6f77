"""Benchmark of NMEA logger layouts (run by hand, not a test).

    python bench/bench_nmea_layouts.py [--hours H] [--rate HZ] [--repeat N]

Writes (seeded) a 12 h, 100 Hz heading log in three layouts of the same samples and times
``read_nmea`` on each (best of N, in one run):

* ``plain``:    ``2024-05-28T20:00:00.063Z $HEHDT,123.456,T*hh``
* ``label``:    ``2024-05-28T20:00:00.063Z GYRO $HEHDT,123.456,T*hh`` (a label word between)
* ``label2``:   ``NAV 2024-05-28T20:00:00.063Z GYRO $HEHDT,123.456,T*hh`` (label before too)

and prints the ratios label/plain and label2/plain, wall and CPU time (target <= 2: the label is a fixed-width
field of the fixed layout, so labelled lines take the fixed-column fast path too). It also
checks that all three give the same times and headings, and times ``plain`` with the pieces
parsed on one thread against the readers' pool. Output files go to bench/out/.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _timing import best  # noqa: E402

OUT = Path(__file__).resolve().parent / "out"
T0 = 1716926400  # 2024-05-28T20:00:00Z


def _digits(mat, col, values, width):
    v = values.copy()
    for k in range(width - 1, -1, -1):
        mat[:, col + k] = 48 + (v % 10)
        v //= 10


def write_log(path, ms, hd, pre: bytes, mid: bytes):
    """Lines ``pre + ISO stamp + mid + $HEHDT,ddd.ddd,T*hh`` built as a byte matrix."""
    import datetime as dt

    n = ms.size
    p0 = len(pre)
    sl = 24  # 2024-05-28T20:00:00.063Z
    b0 = p0 + sl + len(mid)
    body = b"$HEHDT,000.000,T*00"
    L = b0 + len(body) + 1
    m = np.zeros((n, L), dtype=np.uint8)
    m[:, :p0] = np.frombuffer(pre, dtype=np.uint8) if p0 else 0
    day0 = dt.datetime.fromtimestamp(T0, dt.timezone.utc)
    m[:, p0:p0 + 11] = np.frombuffer(day0.strftime("%Y-%m-%dT").encode(), dtype=np.uint8)
    sec = T0 % 86400 + ms // 1000  # seconds from the first day's midnight
    days = sec // 86400
    if days.max() > 0:  # a second day: write its date where needed
        for k in np.unique(days):
            dk = (day0 + dt.timedelta(days=int(k))).strftime("%Y-%m-%dT").encode()
            m[days == k, p0:p0 + 11] = np.frombuffer(dk, dtype=np.uint8)
    sec = sec % 86400
    _digits(m, p0 + 11, sec // 3600, 2)
    m[:, p0 + 13] = ord(":")
    _digits(m, p0 + 14, sec // 60 % 60, 2)
    m[:, p0 + 16] = ord(":")
    _digits(m, p0 + 17, sec % 60, 2)
    m[:, p0 + 19] = ord(".")
    _digits(m, p0 + 20, ms % 1000, 3)
    m[:, p0 + 23] = ord("Z")
    m[:, p0 + sl:b0] = np.frombuffer(mid, dtype=np.uint8)
    m[:, b0:b0 + len(body)] = np.frombuffer(body, dtype=np.uint8)
    _digits(m, b0 + 7, hd // 1000, 3)
    m[:, b0 + 10] = ord(".")
    _digits(m, b0 + 11, hd % 1000, 3)
    cs = np.bitwise_xor.reduce(m[:, b0 + 1:b0 + 16], axis=1)
    hexd = np.frombuffer(b"0123456789ABCDEF", dtype=np.uint8)
    m[:, b0 + 17] = hexd[cs >> 4]
    m[:, b0 + 18] = hexd[cs & 15]
    m[:, L - 1] = 10
    with open(path, "wb") as f:
        f.write(m.tobytes())


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--hours", type=float, default=12.0)
    ap.add_argument("--rate", type=float, default=100.0)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args(argv)
    from headcheck.readers.nmea import read_nmea

    OUT.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(20240528)
    n = int(args.hours * 3600 * args.rate)
    ms = np.round(np.arange(n) * (1000.0 / args.rate) + rng.uniform(0, 3, n)).astype(np.int64)
    t = ms / 1000.0
    h = (355.0 + 20.0 * np.sin(2 * np.pi * t / 1800.0) + 2.0 * np.sin(2 * np.pi * t / 9.0)) % 360.0
    hd = np.round(h * 1000).astype(np.int64) % 360000
    layouts = {"plain": (b"", b" "), "label": (b"", b" GYRO "), "label2": (b"NAV ", b" GYRO ")}
    paths = {}
    for name, (pre, mid) in layouts.items():
        paths[name] = OUT / f"layout_{name}.nmea"
        write_log(paths[name], ms, hd, pre, mid)
    print(f"wrote {n} lines per layout ({args.hours} h at {args.rate} Hz); first lines:")
    for name, p in paths.items():
        with open(p, "rb") as f:
            print(f"  {name:7s} {f.readline().decode().rstrip()}")
    logs = {name: read_nmea(p) for name, p in paths.items()}  # warm (and check)
    ref = logs["plain"]
    for name, log in logs.items():
        assert log.n == n and log.stamp_form == "iso8601", (name, log)
        np.testing.assert_array_equal(log.t, ref.t)
        np.testing.assert_array_equal(log.heading, ref.heading)
    times = {name: best(lambda p=p: read_nmea(p), args.repeat) for name, p in paths.items()}
    cpu = {name: best(lambda p=p: read_nmea(p), args.repeat, clock=time.process_time) for name, p in paths.items()}
    print(f"read_nmea, best of {args.repeat}, wall: " + ", ".join(f"{k} {v:.3f} s" for k, v in times.items()))
    print(f"read_nmea, best of {args.repeat}, CPU:  " + ", ".join(f"{k} {v:.3f} s" for k, v in cpu.items()))
    for name in ("label", "label2"):
        print(f"RATIO {name} / plain: wall {times[name] / times['plain']:.2f}x, "
              f"CPU {cpu[name] / cpu['plain']:.2f}x (target <= 2)")
    # pieces parsed on the readers' pool against one thread (same log; the wall time gains on
    # 2 cores only when no other process takes the second one)
    import headcheck.readers._pool as pool

    workers = pool.workers
    try:
        pool.workers = lambda: 1
        pool._STATE.clear()
        one = read_nmea(paths["plain"])
        t_one = best(lambda: read_nmea(paths["plain"]), args.repeat)
    finally:
        pool.workers = workers
        pool._STATE.clear()
    np.testing.assert_array_equal(one.t, ref.t)
    print(f"plain on one thread {t_one:.3f} s, on the pool ({pool.workers()} workers) {times['plain']:.3f} s: "
          f"{t_one / times['plain']:.2f}x")


if __name__ == "__main__":
    main()
