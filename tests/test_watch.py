"""headcheck watch: the followers, the UDP feed, the line parser's accounting, and end to end runs
where a writer appends a synthetic log at 100x real time (files, a rotated file, UDP on 127.0.0.1).

No assertion depends on timing: the runs are bounded by ``until_s`` and assert the decision and
the accounting. The synthetic units are far from the zone (sigma = 0.4 sigma_max or 2 sigma_max,
k >= 1), so that a wrong decision has probability far below 1e-6 at the seeds used.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import socket
import threading
import time

import numpy as np
import pytest

from headcheck import watch as W

T0 = 1.7e9
RATE = 10.0  # Hz of the synthetic logs
SPEED = 100.0  # log seconds per wall second


def _cs(body: str) -> str:
    c = 0
    for ch in body.encode():
        c ^= ch
    return f"{c:02X}"


def _line(t, h, addr):
    body = f"{addr},{h:08.4f},T"
    st = dt.datetime.fromtimestamp(t, dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%S.%fZ")
    return f"{st} ${body}*{_cs(body)}\n"


def _other(t=T0):
    """A valid non-heading sentence (rate of turn) with the logger stamp."""
    body = "TIROT,1.0,A"
    st = dt.datetime.fromtimestamp(t, dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%S.%fZ")
    return f"{st} ${body}*{_cs(body)}\n"


def _series(sigma, sigma_ref, dur, seed):
    rng = np.random.default_rng(seed)
    n = int(dur * RATE)
    ts = T0 + np.arange(n) / RATE
    tr = ts + 0.05  # stamps 50 ms apart: the aligner's rate compensation handles the turn

    def truth(s):
        return (100 + 20 * np.sin((s - T0) / 30.0)) % 360

    ht = (truth(ts) + rng.standard_normal(n) * sigma + 0.3) % 360
    hr = (truth(tr) + rng.standard_normal(n) * sigma_ref) % 360
    return ts, ht, tr, hr


class Writer(threading.Thread):
    """Appends tested/reference NMEA lines, one log second per write, at SPEED x real time.

    ``paths`` maps a log second to the pair of files to write (rotation); ``extra`` lines (other
    sentences, a bad checksum) go into the tested log once, at second 3."""

    def __init__(self, paths, sigma, sigma_ref=0.02, dur=900.0, seed=1, extra=()):
        super().__init__(daemon=True)
        self.paths, self.extra = paths, extra
        self.data = _series(sigma, sigma_ref, dur, seed)
        self.stop = threading.Event()
        self.written = {"tested": 0, "reference": 0}

    def run(self):
        ts, ht, tr, hr = self.data
        w0 = time.monotonic()
        k = int(RATE)
        for a in range(0, ts.size, k):
            if self.stop.is_set():
                break
            pt, pr = self.paths(a / RATE)
            lt = "".join(_line(ts[i], ht[i], "HEHDT") for i in range(a, min(ts.size, a + k)))
            if a == 3 * k:
                lt += "".join(self.extra)
            with open(pt, "a") as f:
                f.write(lt)
            with open(pr, "a") as f:
                f.write("".join(_line(tr[i], hr[i], "GPHDT") for i in range(a, min(ts.size, a + k))))
            self.written["tested"] += lt.count("\n")
            self.written["reference"] += min(ts.size, a + k) - a
            d = w0 + (a + k) / RATE / SPEED - time.monotonic()
            if d > 0:
                time.sleep(d)


def _cfg(tested, reference, **kw):
    base = dict(sigma_max=0.05, sigma_ref=0.02, eps_ref=0.01, update_s=0.3, until_s=20.0)
    base.update(kw)
    return W.WatchConfig(tested=str(tested), reference=str(reference), **base)


def _accounting_holds(src):
    # the readers' invariant, summed over the batches: every line used, rejected or skipped
    return src["lines"] == src["used"] + sum(src["rejected"].values()) + sum(src["skipped"].values())


# ----------------------------------------------------------------------------------------------
# units


def test_follower_keeps_a_partial_line_and_follows_rotation(tmp_path):
    a = tmp_path / "gyro-2024-01-01"
    a.write_bytes(b"one\ntw")
    f = W.FileFollower(str(tmp_path / "gyro-*"))
    assert f.poll() == b"one\n"
    assert f.poll() == b""
    with open(a, "ab") as fh:
        fh.write(b"o\nthree")
    assert f.poll() == b"two\n"
    (tmp_path / "gyro-2024-01-02").write_bytes(b"four\n")
    # rotation: the old file's unterminated last line is complete, then the new file
    assert f.poll() == b"three\nfour\n"
    assert f.files == [str(a), str(tmp_path / "gyro-2024-01-02")]
    # a truncated file is read again from its start
    (tmp_path / "gyro-2024-01-02").write_bytes(b"x\n")
    assert f.poll() == b"x\n" and f.truncations == 1
    f.close()


def test_follower_from_end_reads_only_new_lines(tmp_path):
    p = tmp_path / "log"
    p.write_bytes(b"old\n")
    f = W.FileFollower(str(p), from_end=True)
    assert f.poll() == b""
    with open(p, "ab") as fh:
        fh.write(b"new\n")
    assert f.poll() == b"new\n"
    f.close()


def test_udp_feed_dispatches_by_sentence_and_stamps_arrivals():
    feed = W.UdpFeed(0, {"tested": "HEHDT", "reference": "INHDT"}, host="127.0.0.1")
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        for _ in range(4):
            s.sendto(b"$HEHDT,100.0,T*00\r\n$INHDT,100.1,T*00\r\n$TIROT,1,A*00\r\n", ("127.0.0.1", feed.port))
            s.sendto(b"2024-01-01T00:00:00.5Z $HEHDT,101.0,T*00\n", ("127.0.0.1", feed.port))
        deadline = time.monotonic() + 5
        while feed.datagrams < 8 and time.monotonic() < deadline:
            feed.poll()
            time.sleep(0.01)
    finally:
        s.close()
    t = feed.take("tested").decode().splitlines()
    r = feed.take("reference").decode().splitlines()
    feed.close()
    assert feed.datagrams == 8
    assert len(t) == 8 and len(r) == 4 and feed.other == 4
    assert all("$INHDT" in x for x in r)
    stamped = [x for x in t if x.startswith("2024-01-01")]
    assert len(stamped) == 4  # a logger stamp already on the line is kept
    arrivals = [x.split()[0] for x in t if not x.startswith("2024")]
    assert all(x.endswith("Z") and "T" in x for x in arrivals)
    assert arrivals == sorted(arrivals)


def test_line_parser_accounts_for_every_line_across_batches(tmp_path):
    p = W.LineParser("tested", {}, str(tmp_path))
    good = [_line(T0 + i, 10.0 + i, "HEHDT") for i in range(6)]
    p.feed(("".join(good[:2]) + _other()).encode())
    t, _ = p.parse()
    assert t.size == 2 and p.address == "HEHDT"
    bad = good[3].replace("*", "*0")  # a broken checksum field
    p.feed(("".join([good[1], good[2], bad])).encode())  # good[1] again, across batches: duplicate_time
    t, _ = p.parse()
    assert t.size == 1
    p.feed(_other().encode())  # a batch without a heading sentence
    assert p.parse()[0].size == 0
    d = p.to_dict()
    assert d["lines"] == 7 and d["used"] == 3
    assert _accounting_holds(d)
    assert d["skipped"] == {"TIROT": 2}
    assert d["rejected"].get("duplicate_time") == 1 and sum(d["rejected"].values()) == 2


def test_line_parser_csv_keeps_the_header(tmp_path):
    p = W.LineParser("reference", {}, str(tmp_path))
    p.feed(b"time,heading\n1.0,10.0\n2.0,11.0\n")
    assert p.parse()[0].tolist() == [1.0, 2.0]
    p.feed(b"3.0,12.0\n4.0,oops\n")
    t, h = p.parse()
    assert t.tolist() == [3.0] and h.tolist() == [12.0]
    d = p.to_dict()
    assert d["lines"] == 4 and d["used"] == 3 and _accounting_holds(d)


def test_line_parser_dates_times_of_day_across_batches_and_midnight(tmp_path):
    """Live CSV batches stamped with a time of day: dated on --start-time's day, midnight passed
    between two batches adds a day (the dating is carried from batch to batch), and epoch ms in a
    later batch keep the unit the first batch decided."""
    p = W.LineParser("tested", {"start_time": "2024-06-01"}, str(tmp_path))
    day = 1717200000.0  # 2024-06-01 00:00 UTC
    p.feed(b"time,heading\n23:59:59.0,10.0\n23:59:59.5,10.1\n")
    assert p.parse()[0].tolist() == [day + 86399.0, day + 86399.5]
    p.feed(b"00:00:00.0,10.2\n00:00:00.5,10.3\n")
    assert p.parse()[0].tolist() == [day + 86400.0, day + 86400.5]
    q = W.LineParser("reference", {}, str(tmp_path))
    q.feed(b"time,heading\n1717200000000,10.0\n1717200000100,10.1\n")
    assert q.parse()[0].tolist() == [1717200000.0, 1717200000.1]
    q.feed(b"1717200000200,10.2\n")  # (one stamp: its unit is the first batch's)
    assert q.parse()[0].tolist() == [1717200000.2]


def test_config_refuses_a_shared_udp_port_without_sentences():
    with pytest.raises(W.InputError, match="sentence"):
        W.watch(_cfg("udp:0", "udp:0", until_s=0.1))


# ----------------------------------------------------------------------------------------------
# end to end


@pytest.mark.parametrize("sigma,expected", [(0.02, "pass"), (0.1, "fail")])
def test_watch_follows_growing_files_to_the_right_decision(tmp_path, sigma, expected):
    pt, pr = tmp_path / "tested.log", tmp_path / "reference.log"
    pt.touch()
    pr.touch()
    extra = (_other(), _line(T0 + 0.01, 1.0, "HEHDT").replace("*", "*F"))  # another sentence, a bad checksum
    w = Writer(lambda s: (pt, pr), sigma, extra=extra, seed=3 if expected == "pass" else 4)
    seen = []
    try:
        res = W.watch(_cfg(pt, pr), on_update=seen.append, on_start=w.start)
    finally:
        w.stop.set()
        w.join()
    assert res.stopped == "decision" and res.decision == expected
    assert seen and seen[-1].decision == expected and all(u.decision == "continue" for u in seen[:-1])
    last = res.last
    src = res.sources
    for c in ("tested", "reference"):
        assert _accounting_holds(src[c])
        assert src[c]["lines"] <= w.written[c]
    assert src["tested"]["skipped"] == {"TIROT": 1}
    assert sum(src["tested"]["rejected"].values()) >= 1  # the bad line, counted (reason by the readers)
    # the pairs summarised are the parsed samples that the aligner used
    assert 2 <= last.n <= min(src["tested"]["used"], src["reference"]["used"])
    assert res.stream.moments.n == last.n
    d = json.loads(json.dumps(res.to_dict(), allow_nan=False))
    assert d["watch"]["decision"] == expected and d["watch"]["last_update"]["n"] == last.n
    assert d["runs"][0]["n"] == last.n and d["runs"][0]["units"] == "deg"


def test_watch_until_stops_undecided_and_reports(tmp_path):
    pt, pr = tmp_path / "t.log", tmp_path / "r.log"
    ts, ht, tr, hr = _series(0.05, 0.02, 20.0, 7)  # 20 s of log at sigma = sigma_max: too short to decide
    pt.write_text("".join(_line(a, b, "HEHDT") for a, b in zip(ts, ht)))
    pr.write_text("".join(_line(a, b, "GPHDT") for a, b in zip(tr, hr)))
    res = W.watch(_cfg(pt, pr, update_s=0.1, until_s=0.5, zone=1.05))
    assert res.stopped == "until" and res.decision == "continue"
    assert res.sources["tested"]["lines"] == ts.size and res.sources["tested"]["used"] == ts.size
    assert res.last is not None and res.last.expected_remaining_s > 0


def test_watch_follows_a_rotated_file(tmp_path):
    names = {0: ("gyro-A-0001", "ref-A-0001"), 1: ("gyro-A-0002", "ref-A-0002")}

    def paths(s):  # the logger opens new files after 3 s of log: 30 lines, fewer than any
        a, b = names[int(s >= 3.0)]  # decision needs (n >= 50 tau_var), so it comes after the rotation
        return tmp_path / a, tmp_path / b

    (tmp_path / "gyro-A-0001").touch()
    (tmp_path / "ref-A-0001").touch()
    w = Writer(paths, 0.02, seed=5)
    try:
        res = W.watch(_cfg(tmp_path / "gyro-A-*", tmp_path / "ref-A-*", update_s=0.3), on_start=w.start)
    finally:
        w.stop.set()
        w.join()
    assert res.decision == "pass"
    f = res.sources["tested"]["follow"]
    assert f["files"] == [str(tmp_path / "gyro-A-0001"), str(tmp_path / "gyro-A-0002")]
    assert res.sources["tested"]["used"] > 50  # samples of both files (30 lines in the first)
    assert _accounting_holds(res.sources["tested"]) and _accounting_holds(res.sources["reference"])


def _free_port():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    p = s.getsockname()[1]
    s.close()
    return p


def test_watch_udp_feed_on_one_port(tmp_path):
    port = _free_port()
    ts, ht, tr, hr = _series(0.1, 0.02, 900.0, 9)
    stop = threading.Event()
    sent = {"n": 0}

    def sender():
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        w0 = time.monotonic()
        k = int(RATE)
        for a in range(0, ts.size, k):
            if stop.is_set():
                break
            for i in range(a, min(ts.size, a + k)):
                s.sendto((_line(ts[i], ht[i], "HEHDT") + _line(tr[i], hr[i], "INHDT")).encode(),
                         ("127.0.0.1", port))
                sent["n"] += 1
            s.sendto(b"$TIROT,1.0,A*00\r\n", ("127.0.0.1", port))
            d = w0 + (a + k) / RATE / SPEED - time.monotonic()
            if d > 0:
                time.sleep(d)
        s.close()

    cfg = _cfg(f"udp:{port}", f"udp:{port}", udp_host="127.0.0.1",
               tested_kw={"sentence": "HEHDT"}, reference_kw={"sentence": "INHDT"})
    th = threading.Thread(target=sender, daemon=True)
    try:  # the sender starts once the port is bound (datagrams before the bind would be lost)
        res = W.watch(cfg, on_start=th.start)
    finally:
        stop.set()
        th.join()
    assert res.decision == "fail"
    src = res.sources
    assert src["tested"]["address"] == "HEHDT" and src["reference"]["address"] == "INHDT"
    assert src["tested"]["udp"]["skipped"]["other_sentence"] >= 1
    assert src["tested"]["lines"] <= sent["n"] and src["reference"]["lines"] <= sent["n"]
    assert _accounting_holds(src["tested"]) and _accounting_holds(src["reference"])


def test_cli_run_prints_json_lines_and_writes_results(tmp_path, capsys):
    pt, pr = tmp_path / "t.log", tmp_path / "r.log"
    ts, ht, tr, hr = _series(0.02, 0.02, 120.0, 11)
    pt.write_text("".join(_line(a, b, "HEHDT") for a, b in zip(ts, ht)))
    pr.write_text("".join(_line(a, b, "GPHDT") for a, b in zip(tr, hr)))
    ap = argparse.ArgumentParser()
    sub = ap.add_subparsers()
    W.add_parser(sub)
    out = tmp_path / "out"
    args = ap.parse_args(["watch", "--tested", str(pt), "--reference", str(pr), "--sigma-max", "3",
                          "--sigma-ref", "1.2", "--eps-ref", "0.01", "--units", "arcmin", "--update-s", "0.1",
                          "--until", "10", "--json", "--out", str(out)])
    assert args.func(args) == 0
    lines = [json.loads(x) for x in capsys.readouterr().out.splitlines() if x.strip()]
    assert lines
    for k in ("t", "n", "n_eff", "sigma", "eps", "p_conformance", "decision", "alpha", "beta",
              "expected_remaining_s"):
        assert k in lines[-1]
    assert lines[-1]["decision"] == "pass"
    # sigma in arcmin: 0.02 deg = 1.2 arcmin, within 5 sd of sigma~ at this n
    assert abs(lines[-1]["sigma"] - 1.2) < 5 * (lines[-1]["sigma_interval"][1] - lines[-1]["sigma"]) / 3
    res = json.loads((out / "results.json").read_text())
    assert res["watch"]["decision"] == "pass" and res["watch"]["last_update"]["n"] == lines[-1]["n"]
    assert res["runs"][0]["sigma"] == pytest.approx(lines[-1]["sigma"])  # the report's run, in arcmin
    assert (out / "report.html").is_file()
    # a second run refuses to overwrite without --force
    with pytest.raises(Exception, match="exist"):
        args.func(args)


def test_interrupt_stops_with_a_result_and_the_panel_names_the_numbers(tmp_path):
    pt, pr = tmp_path / "t.log", tmp_path / "r.log"
    ts, ht, tr, hr = _series(0.05, 0.02, 30.0, 13)
    pt.write_text("".join(_line(a, b, "HEHDT") for a, b in zip(ts, ht)))
    pr.write_text("".join(_line(a, b, "GPHDT") for a, b in zip(tr, hr)))
    seen = []

    def stop():  # Ctrl-C after the first update
        if seen:
            raise KeyboardInterrupt
        return False

    res = W.watch(_cfg(pt, pr, update_s=0.1, until_s=30.0, zone=1.02), on_update=seen.append, should_stop=stop)
    assert res.stopped == "interrupted" and res.last is seen[-1]
    text = W.panel_text(res.last)
    for word in ("n_eff", "sigma~", "p_conformance", "offset", "rejected", "skipped", res.last.decision.upper()):
        assert word in text


def test_help_lists_the_options(capsys):
    ap = argparse.ArgumentParser(prog="headcheck")
    sub = ap.add_subparsers()
    W.add_parser(sub)
    with pytest.raises(SystemExit):
        ap.parse_args(["watch", "--help"])
    out = capsys.readouterr().out
    for opt in ("--tested", "--reference-sentence", "--sigma-ref", "--n-cal", "--alpha", "--beta", "--until",
                "--update-s", "--json", "--out", "--force", "udp:PORT"):
        assert opt in out


def test_a_missing_plain_file_is_refused_but_a_pattern_waits(tmp_path):
    with pytest.raises(W.InputError, match="no such file"):
        W.watch(_cfg(tmp_path / "nope.log", tmp_path / "nope2.log", until_s=0.1))
    res = W.watch(_cfg(tmp_path / "later-*", tmp_path / "ref-*", update_s=0.05, until_s=0.2))
    assert res.stopped == "until" and res.last is None and res.sources["tested"]["follow"]["files"] == []


SHARED = __import__("pathlib").Path(__file__).resolve().parents[2] / "shared" / "data" / "openrvdas-SKQ201822S"


@pytest.mark.skipif(not SHARED.is_dir(), reason="the shared Sikuliaq logs are not next to the repo")
def test_real_logs_whose_premises_fail_get_no_signed_decision():
    # gyro_1 against the Seapath's PSXN23 with sigma_ref = 0.02 deg: the difference's sd is ~0.008
    # deg, far below sigma_ref (issue 13): the method's premises fail, so watch must not sign "pass"
    cfg = W.WatchConfig(tested=str(SHARED / "SKQ201822S_gyro_1-2018-12-06"),
                        reference=str(SHARED / "SKQ201822S_ins_seapath_position-2018-12-06"),
                        sigma_max=0.5, sigma_ref=0.02, n_cal=10000, offset="auto",
                        reference_kw={"sentence": "PSXN23"}, update_s=0.5, until_s=1.0)
    res = W.watch(cfg)
    assert res.stopped == "until" and res.decision == "continue"
    assert res.last.warnings and "premises" in res.last.warnings[0]
    assert res.estimate.verdict == "inconclusive"
    src = res.sources
    assert src["tested"]["used"] == 2000 and src["tested"]["skipped"] == {"PPLAN": 1000, "TIROT": 2000}
    assert src["reference"]["address"] == "PSXN23"
    assert _accounting_holds(src["tested"]) and _accounting_holds(src["reference"])


def _catch_up_peak(tmp_path, n_lines, monkeypatch):
    """tracemalloc peak of following and parsing a log of n_lines already written (catching up)."""
    import tracemalloc

    monkeypatch.setattr(W, "READ_BYTES", 1 << 16)
    p = tmp_path / f"log{n_lines}"
    ts = T0 + np.arange(n_lines) / RATE
    p.write_text("".join(_line(t, 100.0 + (i % 7) * 0.01, "HEHDT") for i, t in enumerate(ts)))
    fol = W.FileFollower(str(p), max_read=1 << 16)
    par = W.LineParser("tested", {}, str(tmp_path))
    tracemalloc.start()
    used = 0
    while True:
        par.feed(fol.poll())
        if par.pending_bytes >= W.READ_BYTES or not fol.behind:
            used += par.parse()[0].size
        if not fol.behind and not par.pending:
            break
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    fol.close()
    return peak, used


def test_following_memory_is_flat_in_the_log_length(tmp_path, monkeypatch):
    # the watch's own state (follower + parser) while catching up on 5k and 50k lines: the peak is
    # set by the read size, not the log; allow 1.5x for allocator noise (a leak would give ~10x)
    p1, u1 = _catch_up_peak(tmp_path, 5_000, monkeypatch)
    p2, u2 = _catch_up_peak(tmp_path, 50_000, monkeypatch)
    assert (u1, u2) == (5_000, 50_000)
    assert p2 < 1.5 * p1
