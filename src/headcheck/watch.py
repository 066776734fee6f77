"""``headcheck watch``: follow the logs of a sea trial live and stop as soon as the decision is safe.

Sources: heading logs that a logger appends to (``tail -f``; a glob pattern such as ``gyro_1-*``
follows rotation to newer files, in name order), or a live UDP NMEA feed (``udp:PORT``; one port
may carry both channels, dispatched by sentence). Complete lines are parsed by the readers,
paired by :class:`headcheck.stream.LiveAligner` (pairing, gaps, rate compensation, clock offset:
their one home), and every ``update_s`` seconds the sequential test of
:mod:`headcheck.sequential` and the paper's criteria (:func:`headcheck.method.estimate`) are
evaluated on the summaries so far. Memory stays flat: lines are parsed once per update and
dropped, the aligner keeps bounded state (its streaming autocovariance gives n_eff).

The library part (:class:`WatchConfig`, :func:`watch`) prints nothing; :func:`add_parser` and
:func:`run` are the CLI's (``docs/watch.md``).
"""

from __future__ import annotations

import argparse
import datetime as _dt
import glob as _glob
import json
import math
import os
import shutil
import socket
import struct
import sys
import tempfile
import time
from dataclasses import dataclass, field

import numpy as np

from .errors import HeadcheckError, InputError
from .jsonout import clean as _clean

__all__ = ["WatchConfig", "WatchUpdate", "WatchResult", "FileFollower", "UdpFeed", "LineParser",
           "watch", "add_parser", "run", "UPDATE_S"]

#: Default seconds between updates.
UPDATE_S = 10.0
#: Bytes a follower reads per poll at most, and pending bytes of a channel that are parsed and
#: aligned at once, before the next update: memory stays flat when catching up on a long log.
READ_BYTES = 4 << 20
#: Reader options the line parser passes to the readers.
_READER_KEYS = ("format", "time_column", "heading_column", "unit", "sentence", "allow_missing_checksum",
                "date_column", "time_format", "talker", "decimal", "start_time")


# --------------------------------------------------------------------------- sources


class FileFollower:
    """Follow a log file (or the newest of a glob pattern) as it grows: ``tail -f`` with rotation.

    :meth:`poll` returns the complete new lines (bytes ending in ``\\n``); a partial last line is
    kept until it is completed. With a glob pattern the files matching it are followed in name
    order: when a file that sorts after the current one appears, the current one is read to its
    end (a last line without newline is then taken as complete) and the next one is followed
    from its start. A file that shrinks (truncated in place) is read again from its start.

    Parameters
    ----------
    spec : a path or a glob pattern (``*``, ``?``, ``[``).
    from_end : start at the current end of the newest file (only new data) instead of the start
        of the first file.
    max_read : bytes read per call at most (memory stays flat when starting on a long log).
    """

    def __init__(self, spec: str, *, from_end: bool = False, max_read: int = READ_BYTES):
        self.spec = str(spec)
        self.max_read = int(max_read)
        self.behind = False
        self.is_glob = any(c in self.spec for c in "*?[")
        self.files: list[str] = []
        self.path: str | None = None
        self.pos = 0
        self.rest = b""
        self.bytes = 0
        self.truncations = 0
        self._from_end = from_end
        self._fh = None

    def _matches(self) -> list[str]:
        if self.is_glob:
            return sorted(p for p in _glob.glob(self.spec) if os.path.isfile(p))
        return [self.spec] if os.path.isfile(self.spec) else []

    def _open(self, path, pos=0):
        if self._fh is not None:
            self._fh.close()
        self._fh = open(path, "rb")  # noqa: SIM115 (kept open while followed)
        self.path, self.pos, self.rest = path, pos, b""
        self.files.append(path)

    def _read(self) -> bytes:
        try:
            size = os.fstat(self._fh.fileno()).st_size
        except OSError:
            return b""
        if size < self.pos:  # truncated in place: start again
            self.truncations += 1
            self.pos, self.rest = 0, b""
        if size == self.pos:
            self.behind = False
            return b""
        self._fh.seek(self.pos)
        data = self._fh.read(min(size - self.pos, self.max_read))
        self.pos += len(data)
        self.bytes += len(data)
        self.behind = self.pos < size
        return data

    def poll(self) -> bytes:
        """Complete lines appended since the last call (at most about ``max_read`` bytes; ``behind``
        tells whether more are waiting), possibly across a rotation."""
        if self.path is None:
            m = self._matches()
            if not m:
                return b""
            if self._from_end:
                self._open(m[-1], os.path.getsize(m[-1]))
            else:
                self._open(m[0])
        data = self.rest + self._read()
        k = data.rfind(b"\n")
        out, self.rest = data[: k + 1], data[k + 1:]
        if self.behind or not self.is_glob:
            return out
        later = [p for p in self._matches() if p > self.path]
        if not later:
            return out
        # rotation: the old file is at its end (read again: the logger may have written more since)
        more = self._read()
        if more or self.behind:
            data = self.rest + more
            k = data.rfind(b"\n")
            self.rest = data[k + 1:]
            return out + data[: k + 1]
        last = self.rest + b"\n" if self.rest else b""
        self._open(later[0])
        return out + last + self.poll()

    def close(self) -> None:
        if self._fh is not None:
            self._fh.close()
            self._fh = None

    def to_dict(self) -> dict:
        return {"spec": self.spec, "files": list(self.files), "bytes": int(self.bytes),
                "truncations": int(self.truncations), "partial_line_bytes": len(self.rest)}


#: Linux's SO_TIMESTAMPNS (= SCM_TIMESTAMPNS): the kernel's receive time of each datagram.
_SO_TIMESTAMPNS = 35


def _iso_stamp(t: float) -> bytes:
    return _dt.datetime.fromtimestamp(t, _dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%S.%fZ").encode()


def _address(line: bytes) -> str | None:
    """The NMEA address of a line (``HEHDT``; ``PSXN23`` for ``$PSXN,23``), None without ``$``."""
    k = line.find(b"$")
    if k < 0:
        return None
    fields = line[k + 1:].split(b"*", 1)[0].split(b",")
    a = fields[0].decode("ascii", "replace").strip()
    if a == "PSXN" and len(fields) > 1:
        a += fields[1].decode("ascii", "replace").strip()
    return a


def _matches_sentence(address: str | None, sentence: str | None) -> bool:
    """Whether an address is the chosen sentence: the full address (``GPHDT``), or its type
    (``HDT``) for talker sentences, as the readers' ``sentence`` option means."""
    if address is None or sentence is None:
        return False
    s = sentence.upper()
    return address == s or (len(address) == len(s) + 2 and address[2:] == s)


class UdpFeed:
    """A live UDP feed of NMEA lines (ships' loggers broadcast one datagram per sentence or more).

    Lines without a logger stamp before the ``$`` get the arrival time (UTC, ISO 8601), as a
    logger would stamp them; stamped lines keep their stamp. With ``channels`` of more than one
    name (one port carrying both), every line goes to the channel whose sentence it is; other
    lines are counted (``other_sentence``).

    Parameters
    ----------
    port : UDP port; host : address to bind ("" = all interfaces).
    channels : {name: sentence or None}; with one channel every line goes to it.
    clock : function returning POSIX seconds (arrival stamps).
    """

    def __init__(self, port: int, channels: dict, *, host: str = "", clock=time.time):
        self.port = int(port)
        self.channels = dict(channels)
        self.clock = clock
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            self.sock.bind((host, self.port))
        except OSError as err:
            self.sock.close()
            raise InputError(f"udp:{port}", f"cannot listen: {err.strerror or err}") from None
        self.port = int(self.sock.getsockname()[1])
        self.sock.setblocking(False)
        # kernel arrival stamps (Linux SO_TIMESTAMPNS): datagrams read together keep their own times
        self.kernel_stamps = False
        if sys.platform.startswith("linux") and clock is time.time:
            try:
                self.sock.setsockopt(socket.SOL_SOCKET, _SO_TIMESTAMPNS, 1)
                self.kernel_stamps = True
            except OSError:
                pass
        self.datagrams = 0
        self.bytes = 0
        self.other = 0
        self.pending: dict[str, list] = {c: [] for c in self.channels}

    def poll(self) -> None:
        """Read every waiting datagram and dispatch its lines."""
        while True:
            try:
                data, anc, _flags, _addr = self.sock.recvmsg(65536, 64)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                return
            now = None
            for level, kind, raw in anc:
                if level == socket.SOL_SOCKET and kind == _SO_TIMESTAMPNS and len(raw) >= 16:
                    sec, nsec = struct.unpack("qq", raw[:16])
                    now = sec + nsec * 1e-9
            if now is None:
                now = self.clock()
            self.datagrams += 1
            self.bytes += len(data)
            stamp = _iso_stamp(now)
            for line in data.splitlines():
                if not line.strip():
                    continue
                if line.lstrip()[:1] in (b"$", b"!"):
                    line = stamp + b" " + line.strip()
                if len(self.channels) == 1:
                    self.pending[next(iter(self.channels))].append(line)
                    continue
                a = _address(line)
                for c, s in self.channels.items():
                    if _matches_sentence(a, s):
                        self.pending[c].append(line)
                        break
                else:
                    self.other += 1

    def take(self, channel: str) -> bytes:
        lines = self.pending[channel]
        self.pending[channel] = []
        return b"".join(ln + b"\n" for ln in lines)

    def close(self) -> None:
        self.sock.close()

    def to_dict(self) -> dict:
        return {"port": self.port, "datagrams": int(self.datagrams), "bytes": int(self.bytes),
                "skipped": {"other_sentence": int(self.other)} if self.other else {}}


# --------------------------------------------------------------------------- parsing


class LineParser:
    """Complete log lines -> (t, heading) with the readers' rules, batch by batch.

    A thin adapter: the lines of one update are written to a scratch file and read by
    :class:`headcheck.readers.HeadingChunks` (the readers have no public bytes parser yet), the
    accounting (lines, rejected and skipped by reason) is summed over the batches, samples not
    after the last one kept are dropped and counted (``duplicate_time``, ``backward_time``), and
    the NMEA sentence chosen in the first batch is kept for the others. A CSV header is
    remembered from the first batch and put before each later one.
    """

    def __init__(self, name: str, reader_kw: dict, scratch_dir: str):
        self.name = name
        self.kw = {k: v for k, v in dict(reader_kw or {}).items() if v is not None}
        self.path = os.path.join(scratch_dir, f"{name}.batch")
        self.pending: list[bytes] = []
        self.pending_bytes = 0
        self.lines = 0
        self.used = 0
        self.rejected: dict[str, int] = {}
        self.skipped: dict[str, int] = {}
        self.header: bytes | None = None
        self.format: str | None = self.kw.get("format") if self.kw.get("format") not in (None, "auto") else None
        self.address: str | None = None
        self.source: str | None = None
        self.last_t = -math.inf
        self.first_t: float | None = None
        self.time_unit = "auto"  # the numeric stamps' unit, kept from the first batch with samples
        self.time_of_day = None  # the dating of stamps that are times of day, kept across batches

    def feed(self, data: bytes) -> None:
        if data:
            self.pending.append(data)
            self.pending_bytes += len(data)

    def _count(self, d: dict, reason: str, k: int) -> None:
        if k:
            d[reason] = d.get(reason, 0) + int(k)

    def parse(self):
        """Parse the pending lines; returns (t, heading) arrays in strictly increasing time."""
        from .readers import HeadingChunks, detect_format

        data = b"".join(self.pending)
        self.pending = []
        self.pending_bytes = 0
        empty = (np.zeros(0), np.zeros(0))
        if not data.strip():
            self._count(self.skipped, "blank", data.count(b"\n"))
            self.lines += data.count(b"\n")
            return empty
        prefix = self.header or b""
        with open(self.path, "wb") as f:
            f.write(prefix + data)
        if self.format is None:
            self.format = detect_format(self.path)
        kw = {k: v for k, v in self.kw.items() if k in _READER_KEYS}
        kw["format"] = self.format
        if self.format == "nmea" and self.address and "sentence" not in self.kw:
            kw["sentence"] = self.address
        kw["time_unit"] = self.time_unit  # (decided by the first batch with samples)
        kw["time_of_day"] = self.time_of_day  # (times of day dated across batches)
        try:
            rd = HeadingChunks(self.path, chunk_bytes=max(READ_BYTES, 1 << 20), **kw)
        except TypeError as err:
            raise InputError(self.name, f"reader option not supported by the chunked reader: {err}") from None
        ts, hs = [], []
        try:
            for t, h in rd:
                ts.append(t)
                hs.append(h)
        except InputError as err:
            # a batch without a valid sample is normal (other sentences, a bad line); anything the
            # reader refused before reaching the end of the batch is a real error
            if ts or "need" in str(err.problem):
                raise InputError(self.name, err.problem, err.line) from None
        self.time_unit, self.time_of_day = rd.time_unit, rd.time_of_day
        s = rd.summary()
        n_lines = data.count(b"\n") + (0 if data.endswith(b"\n") else 1)
        if self.format == "csv" and self.header is None:
            self.header = self._header_of(data, n_lines - int(s.lines))
            n_lines -= self.header.count(b"\n")
        self.lines += n_lines
        for k, v in s.rejected.items():
            self._count(self.rejected, k, v)
        for k, v in s.skipped.items():
            self._count(self.skipped, k, v)
        if s.address and self.address is None:
            self.address, self.source = s.address, s.source
        elif s.source and self.source is None:
            self.source = s.source
        if not ts:
            return empty
        t = np.concatenate(ts)
        h = np.concatenate(hs)
        dup = t == self.last_t
        back = t < self.last_t
        self._count(self.rejected, "duplicate_time", int(dup.sum()))
        self._count(self.rejected, "backward_time", int(back.sum()))
        keep = ~(dup | back)
        t, h = t[keep], h[keep]
        if t.size:
            self.last_t = float(t[-1])
            if self.first_t is None:
                self.first_t = float(t[0])
        self.used += int(t.size)
        return t, h

    @staticmethod
    def _header_of(data: bytes, k: int) -> bytes:
        """The first k lines of data (title/header lines the CSV reader did not count)."""
        pos = 0
        for _ in range(max(k, 0)):
            j = data.find(b"\n", pos)
            if j < 0:
                return data
            pos = j + 1
        return data[:pos]

    def to_dict(self) -> dict:
        return {"channel": self.name, "format": self.format, "address": self.address, "source": self.source,
                "lines": int(self.lines), "used": int(self.used), "rejected": dict(sorted(self.rejected.items())),
                "skipped": dict(sorted(self.skipped.items())), "t_start": self.first_t,
                "t_end": None if self.last_t == -math.inf else self.last_t}


# --------------------------------------------------------------------------- configuration and results


@dataclass(frozen=True, repr=False)
class WatchConfig:
    """What ``watch`` follows and decides. Angles (sigma_*) in `units`.

    ``tested``, ``reference``: a path, a glob pattern, or ``udp:PORT``; ``*_kw`` the reader
    options (``sentence``, ``format``, columns, ``unit``...). ``offset``: "none", "auto" or seconds
    (tested clock minus reference clock). ``until_s``: stop after this many seconds of watching
    (None: until a decision). ``sigma_accept``/``sigma_reject``: the sequential hypotheses
    (default sigma_max / zone, sigma_max * zone).
    """

    tested: str
    reference: str
    sigma_max: float
    sigma_ref: float
    eps_ref: float | None = None
    n_cal: float | None = None
    var_sigma_ref2: float | None = None
    sigma_ref_max: float | None = None
    units: str = "deg"
    tested_kw: dict = field(default_factory=dict)
    reference_kw: dict = field(default_factory=dict)
    offset: object = "none"
    tolerance_s: float | None = None
    max_gap_s: float | None = None
    compensate_rate: bool = True
    alpha: float = 0.05
    beta: float = 0.05
    sigma_accept: float | None = None
    sigma_reject: float | None = None
    zone: float = 1.2
    ref_coverage: float = 0.997
    update_s: float = UPDATE_S
    poll_s: float | None = None
    until_s: float | None = None
    from_end: bool = False
    udp_host: str = ""
    model: str = "2"
    P: float = 0.997
    M: float = 1.0
    title: str = "headcheck watch"

    def reference_channel(self):
        """The reference channel (:class:`headcheck.reference.Reference`) in ``units``."""
        from .reference import Reference

        try:
            return Reference.from_any(self.sigma_ref, eps_ref=self.eps_ref, n_cal=self.n_cal,
                                      var_sigma_ref2=self.var_sigma_ref2, sigma_ref_max=self.sigma_ref_max)
        except ValueError as err:
            raise HeadcheckError(str(err)) from None

    def __repr__(self) -> str:
        return (f"WatchConfig({self.tested!r} vs {self.reference!r}, sigma_max={self.sigma_max:g} {self.units}, "
                f"alpha={self.alpha:g}, beta={self.beta:g}, update_s={self.update_s:g})")

    def to_dict(self) -> dict:
        d = {}
        for k in self.__dataclass_fields__:
            v = getattr(self, k)
            d[k] = _clean(v) if not isinstance(v, dict) else {a: str(b) for a, b in v.items()}
        return d


@dataclass(frozen=True, repr=False)
class WatchUpdate:
    """One update of the watch. Angles in the config's units; times in seconds.

    ``t`` is the seconds since the watch started (wall clock), ``t_data`` the last paired log
    time (POSIX seconds). ``decision`` is the sequential test's ("continue", "pass", "fail");
    ``criteria`` the fixed-n answers of (5')/(5''), (5''') and the eps rule at this n (their risks
    hold for one look only); ``expected_remaining_s`` is in log time (real time when live).
    ``warnings``: why a decision is withheld (the method's premises contradicted).
    """

    t: float
    t_data: float | None
    n: int
    n_eff: float
    sigma: float
    sigma_interval: tuple
    eps: float
    p_conformance: float | None
    decision: str
    alpha: float
    beta: float
    llr: float
    expected_remaining_s: float
    expected_remaining_n: float
    criteria: dict
    offset_s: float | None
    offset_sd_s: float | None
    gaps: int
    rejected: dict
    skipped: dict
    units: str
    n_eff_basis: str
    warnings: tuple = ()

    def to_dict(self) -> dict:
        return {k: _clean(getattr(self, k)) for k in self.__dataclass_fields__}

    def __repr__(self) -> str:
        return (f"WatchUpdate(t={self.t:.1f}s, n={self.n}, n_eff={self.n_eff:.4g}, "
                f"sigma={self.sigma:.4g} {self.units}, {self.decision})")


@dataclass(frozen=True, repr=False)
class WatchResult:
    """Everything a watch saw: the last update, why it stopped, the sequential design, the
    paper's estimate on all pairs (``estimate``, in the config's units), the aligner's summary
    (``stream``, deg) and the sources.

    ``to_dict()`` has the shape of :meth:`headcheck.campaign.CampaignResult.to_dict` with one run
    (so the report renders it) plus a ``watch`` section: the sequential decision, why the watch
    stopped, the design and the last update.
    """

    config: WatchConfig
    stopped: str
    last: WatchUpdate | None
    updates: int
    design: object
    estimate: object
    stream: object
    sources: dict
    moments: object = None

    @property
    def decision(self) -> str:
        return self.last.decision if self.last is not None else "continue"

    def sequential_text(self) -> str:
        """One line: the sequential decision, its risks and what the fixed-n criteria mean here."""
        a = self.design
        return (f"sequential decision: {self.decision} (stopped: {self.stopped}) at alpha = {a.alpha:g} "
                f"(sigma = {a.sigma_accept:.4g}) and beta = {a.beta:g} (sigma = {a.sigma_reject:.4g}) "
                f"{self.config.units}, valid under looks at every update; the criteria (5'), (5''), "
                "(5''') beside it are fixed-n answers, valid for one look")

    def _run_dict(self) -> dict | None:
        e = self.estimate
        if e is None:
            return None
        cfg = self.config
        d = {"name": "watch", "run": "watch", "channel": "tested",
             "files": {"tested": cfg.tested, "reference": cfg.reference}, "units": cfg.units}
        d.update(_clean(e.to_dict()))
        st = self.stream
        d["excess_kurtosis"] = _clean(self.moments.excess_kurtosis) if self.moments is not None else None
        d["time_offset_s"] = _clean(getattr(st, "time_offset_s", None))
        d["time_offset_sd_s"] = _clean(getattr(st, "time_offset_sd_s", None))
        d["offset_applied_s"] = _clean(getattr(st, "offset_applied_s", None))
        d["gaps"] = _clean(getattr(st, "gaps", []) or [])
        d["alignment"] = _clean(st.to_dict()) if st is not None else None
        if self.last is not None:
            d["rejected"] = _clean(self.last.rejected)
            d["skipped"] = _clean(self.last.skipped)
            d["n_eff"] = _clean(self.last.n_eff)
        d["sources"] = _clean(self.sources)
        d["bias_decision"] = None
        d["warnings"] = [self.sequential_text()]
        return d

    def to_dict(self) -> dict:
        cfg = self.config
        run = self._run_dict()
        e = self.estimate
        off = cfg.offset if isinstance(cfg.offset, str) else _clean(cfg.offset)
        from . import __version__

        return {
            "kind": "watch",
            "headcheck_version": __version__,
            "title": cfg.title,
            "units": cfg.units,
            "inputs": {"reference": cfg.reference_channel().to_dict(),
                       "norm": {"sigma_max": cfg.sigma_max, "bias_max": None},
                       "variant": 2, "model": cfg.model, "P": cfg.P, "M": cfg.M,
                       "align": {"offset": off, "tolerance_s": cfg.tolerance_s, "max_gap_s": cfg.max_gap_s,
                                 "compensate_rate": cfg.compensate_rate},
                       "watch": cfg.to_dict()},
            "runs": [run] if run is not None else [],
            "campaign": {"n_runs": 1 if run is not None else 0, "n_total": int(e.n) if e is not None else 0,
                         "bounds": _clean(list(e.bounds)) if e is not None else None,
                         "verdict": e.verdict if e is not None else None,
                         "verdict_text": getattr(e, "verdict_text", None) if e is not None else None,
                         "reservations": [], "verdict_warnings": [], "worst_run": "watch" if run else None,
                         "variant": 2, "pooled": None, "homogeneity": None, "recommended_variant": None,
                         "warnings": [self.sequential_text()], "channels": []},
            "hat": [],
            "watch": {"decision": self.decision, "stopped": self.stopped, "updates": int(self.updates),
                      "sequential_design": _clean(self.design.to_dict()),
                      "last_update": self.last.to_dict() if self.last is not None else None,
                      "sources": _clean(self.sources)},
        }

    def __repr__(self) -> str:
        return f"WatchResult({self.decision}, stopped={self.stopped}, updates={self.updates})"


# --------------------------------------------------------------------------- the engine


def _merge_counts(*ds) -> dict:
    out: dict = {}
    for d in ds:
        for k, v in (d or {}).items():
            out[k] = out.get(k, 0) + int(v)
    return dict(sorted(out.items()))


def _snapshot_n_eff(snap):
    """The variance's n_eff of the pairs so far (:class:`headcheck.sequential.EffectiveN`) from the
    aligner's streaming autocovariance; None when the aligner keeps no diagnostics (then iid)."""
    from .sequential import effective_n_from_gamma

    diag = getattr(snap, "diagnostics", None)
    g = getattr(diag, "autocovariance", None) if diag is not None else None
    if g is None or len(g) < 2:
        return None
    return effective_n_from_gamma(np.asarray(g, dtype=float), int(snap.moments.n))


class _Watch:
    """The loop's state; :func:`watch` drives it."""

    def __init__(self, cfg: WatchConfig, clock):
        from . import sequential
        from .angles import to_deg
        from .stream import LiveAligner

        self.cfg = cfg
        self.clock = clock
        self.f = float(to_deg(1.0, cfg.units))  # deg per unit: x (deg) / f is in units
        self.ref = cfg.reference_channel()
        self.sigma_max = float(cfg.sigma_max)
        try:  # everything of the tests in the config's units
            self.design = sequential.design(
                self.sigma_max, self.ref, alpha=cfg.alpha, beta=cfg.beta, sigma_accept=cfg.sigma_accept,
                sigma_reject=cfg.sigma_reject, zone=cfg.zone, ref_coverage=cfg.ref_coverage, P=cfg.P)
        except ValueError as err:
            raise HeadcheckError(f"watch: {err}") from None
        self.scratch = tempfile.mkdtemp(prefix="headcheck-watch-")
        self.parsers = {"tested": LineParser("tested", cfg.tested_kw, self.scratch),
                        "reference": LineParser("reference", cfg.reference_kw, self.scratch)}
        self.files: dict = {}
        self.udp: dict = {}
        self._open_sources()
        self.aligner = LiveAligner(tolerance_s=cfg.tolerance_s, max_gap_s=cfg.max_gap_s,
                                   offset=cfg.offset, compensate_rate=cfg.compensate_rate)
        self.t0 = clock()
        self.updates = 0
        self.last: WatchUpdate | None = None
        self.snap = None
        self.estimate = None
        self.moments = None
        self.effective_n = None

    def _open_sources(self):
        cfg = self.cfg
        udp_ports: dict = {}
        for name, spec, kw in (("tested", cfg.tested, cfg.tested_kw), ("reference", cfg.reference, cfg.reference_kw)):
            if str(spec).startswith("udp:"):
                try:
                    port = int(str(spec)[4:])
                except ValueError:
                    raise InputError(spec, "expected udp:PORT") from None
                udp_ports.setdefault(port, {})[name] = (kw or {}).get("sentence")
            else:
                fol = FileFollower(spec, from_end=cfg.from_end)
                if not fol.is_glob and not os.path.isfile(fol.spec):
                    raise InputError(fol.spec, "no such file (a glob pattern waits for files the logger "
                                     "has not created yet)")
                self.files[name] = fol
        for port, chans in udp_ports.items():
            if len(chans) > 1 and not all(chans.values()):
                raise InputError(f"udp:{port}", "one port carries both channels: give --tested-sentence "
                                 "and --reference-sentence to tell them apart")
            feed = UdpFeed(port, chans, host=cfg.udp_host)
            for name in chans:
                self.udp[name] = feed

    def poll(self) -> bool:
        """Read what the sources have; parse and align a channel's lines once they pass
        READ_BYTES. True when a follower has more data waiting (catching up)."""
        for name, fol in self.files.items():
            try:
                self.parsers[name].feed(fol.poll())
            except OSError as err:
                raise InputError(fol.path or fol.spec, f"cannot read: {err.strerror or err}") from None
        for feed in set(self.udp.values()):
            feed.poll()
        for name, feed in self.udp.items():
            self.parsers[name].feed(feed.take(name))
        for name, p in self.parsers.items():
            if p.pending_bytes >= READ_BYTES:
                self._align(name, p)
        return any(f.behind for f in self.files.values())

    def _align(self, name, p):
        t, h = p.parse()
        if t.size:
            self.aligner.add(name, t, h)

    def update(self, final: bool = False) -> WatchUpdate | None:
        """One look; ``final``: the sources have stopped, every pair is finalised first."""
        for name, p in self.parsers.items():
            self._align(name, p)
        self.updates += 1
        try:
            snap = self.aligner.finish() if final else self.aligner.snapshot()
        except (InputError, ValueError):
            snap = None
        elapsed = self.clock() - self.t0
        if snap is None or snap.moments.n < 2:
            return None
        self.snap = snap
        from .stats import Moments

        f = self.f
        m0 = snap.moments
        m = Moments(m0.n, m0.mean / f, m0.m2 / f**2, m0.m3 / f**3, m0.m4 / f**4)  # in units
        self.moments = m
        en = _snapshot_n_eff(snap)
        if en is None:
            n_eff, basis, ready, vf = float(m.n), "iid (the aligner keeps no autocovariance)", True, 1.0
        else:
            n_eff, ready = en.n_eff, en.ready
            vf = en.var_factor if math.isfinite(en.var_factor) else 1.0
            basis = f"tau_var = {en.time.tau:.4g}, Sokal window {en.time.window}"
        self.effective_n = en
        g = m.excess_kurtosis if self.cfg.model == "empirical" else 0.0
        # rate of nu in log time: dof per second of paired log
        pt, pr = self.parsers["tested"], self.parsers["reference"]
        span = None
        if pt.first_t is not None and pr.first_t is not None:
            span = min(pt.last_t, pr.last_t) - max(pt.first_t, pr.first_t)
        from .sequential import effective_dof

        nu = effective_dof(n_eff, g)
        rate = nu / span if span and span > 0 else None
        e = self._estimate(m, en)
        self.estimate = e
        # the method's premises: D~_x significantly below sigma_ref^2 contradicts the reference's
        # sd or the independence of the two errors; no sequential decision is signed then
        pdec = getattr(e, "premises_decision", None) if e is not None else None
        premises_ok = pdec is None or pdec.decision != "contradicted"
        st = self.design.look(m.n, m.var * vf, n_eff, excess_kurtosis=g, nu_rate_per_s=rate, t=elapsed,
                              ready=ready and premises_ok)
        warnings = () if premises_ok else ("premises contradicted, no decision is signed: " + pdec.reason,)
        rem_n, rem_s = st.expected_remaining_n, st.expected_remaining_s
        if not premises_ok:
            rem_n = rem_s = math.nan
        elif not ready and en is not None:
            # the decision also waits for n >= TAU_GATE tau_var (the n_eff estimate's gate)
            from .sequential import TAU_GATE

            gate_n = max(TAU_GATE * en.time.tau - m.n, 0.0)
            rem_n = max(rem_n, gate_n) if math.isfinite(rem_n) else gate_n
            rem_s = rem_n * span / m.n if span and span > 0 else math.nan
        crit = {}
        if e is not None:
            crit = {"variance": e.variance_decision.decision, "direct": e.direct_decision.decision,
                    "eps": e.eps_decision.decision, "verdict": e.verdict}
            sigma, iv = e.sigma, tuple(e.sigma_interval)
            pc = e.p_conformance
        else:
            sigma, iv, pc = st.sigma, tuple(st.sigma_interval), None
        off = getattr(snap, "time_offset_s", None)
        off_sd = getattr(snap, "time_offset_sd_s", None)
        rej = {c: _merge_counts(self.parsers[c].rejected, (getattr(snap, "rejected", {}) or {}).get(c, {}))
               for c in ("tested", "reference")}
        skp = {c: _merge_counts(self.parsers[c].skipped) for c in ("tested", "reference")}
        for c, feed in self.udp.items():
            if feed.other:
                skp[c] = _merge_counts(skp[c], {"udp_other_sentence": feed.other})
        upd = WatchUpdate(
            t=float(elapsed), t_data=min(pt.last_t, pr.last_t) if span is not None else None,
            n=int(m.n), n_eff=float(n_eff), sigma=float(sigma),
            sigma_interval=(float(iv[0]), float(iv[1])), eps=float(e.eps) if e is not None else math.nan,
            p_conformance=None if pc is None or not math.isfinite(pc) else float(pc),
            decision=st.decision, alpha=st.alpha, beta=st.beta, llr=st.llr,
            expected_remaining_s=float(rem_s), expected_remaining_n=float(rem_n),
            criteria=crit, offset_s=off, offset_sd_s=off_sd, gaps=len(getattr(snap, "gaps", []) or []),
            rejected=rej, skipped=skp, units=self.cfg.units, n_eff_basis=basis + ("" if ready else " (not ready)"),
            warnings=warnings)
        self.last = upd
        return upd

    def _estimate(self, m, en):
        """The paper's estimate and criteria on all pairs so far (as analyze gives them)."""
        from . import method
        from .stats.intervals import DofParts

        kw = dict(mean=m.mean, mu4=m.mu4 if self.cfg.model == "empirical" else None, model=self.cfg.model,
                  M=self.cfg.M, P=self.cfg.P, variant=2)
        if en is not None and en.n_eff_point > 1:
            # correlation-aware D(D~_x) = (2 + g) D~_x^2 / n_eff, g = 0 unless the model is empirical
            g = m.excess_kurtosis if self.cfg.model == "empirical" else 0.0
            kw["var_dx"] = (2.0 + g) * m.var * m.var / en.n_eff_point
            kw["dof_parts"] = DofParts(n_eff=en.n_eff_point)
        try:
            return method.estimate(m.n, m.var, self.ref, self.sigma_max, **kw)
        except (ValueError, HeadcheckError):
            return None

    def sources(self) -> dict:
        d = {}
        for name, p in self.parsers.items():
            s = p.to_dict()
            if name in self.files:
                s["follow"] = self.files[name].to_dict()
            if name in self.udp:
                s["udp"] = self.udp[name].to_dict()
            d[name] = s
        return d

    def close(self):
        for fol in self.files.values():
            fol.close()
        for feed in set(self.udp.values()):
            feed.close()
        shutil.rmtree(self.scratch, ignore_errors=True)


def watch(cfg: WatchConfig, *, on_update=None, clock=time.monotonic, sleep=time.sleep,
          should_stop=None, on_start=None) -> WatchResult:
    """Follow the sources of `cfg` until the sequential test decides, ``until_s`` passes, or
    KeyboardInterrupt; return everything seen.

    Parameters
    ----------
    cfg : WatchConfig
    on_update : callable(WatchUpdate), optional
        Called at every update (the CLI prints from it).
    clock, sleep : the time source and the pause (tests may pass their own).
    should_stop : callable() -> bool, optional
        Polled between reads; True stops the watch (stopped = "requested").
    on_start : callable(), optional
        Called once the sources are open (files found, UDP ports bound).

    Returns
    -------
    WatchResult
        ``stopped`` is "decision", "until", "interrupted" or "requested".
    """
    if not (cfg.update_s > 0):
        raise HeadcheckError(f"watch: update_s must be > 0, got {cfg.update_s!r}")
    w = _Watch(cfg, clock)
    if on_start is not None:
        try:
            on_start()
        except BaseException:
            w.close()
            raise
    poll_s = cfg.poll_s if cfg.poll_s else min(0.2, cfg.update_s / 4.0)
    stopped = "until"
    next_update = w.t0 + cfg.update_s
    try:
        while True:
            behind = w.poll()
            now = clock()
            if now >= next_update:
                next_update = now + cfg.update_s
                u = w.update()
                if u is not None and on_update is not None:
                    on_update(u)
                if u is not None and u.decision != "continue":
                    stopped = "decision"
                    break
            if cfg.until_s is not None and now - w.t0 >= cfg.until_s:
                stopped = "until"
                break
            if should_stop is not None and should_stop():
                stopped = "requested"
                break
            if not behind:
                sleep(poll_s)
    except KeyboardInterrupt:
        stopped = "interrupted"
    try:
        if stopped != "decision":
            # a last look on everything read: the pairs held back by the pairing guard included
            while w.poll():
                pass
            u = w.update(final=True)
            if u is not None and on_update is not None:
                on_update(u)
    except KeyboardInterrupt:
        pass
    finally:
        res = WatchResult(config=cfg, stopped=stopped, last=w.last, updates=w.updates, design=w.design,
                          estimate=w.estimate, stream=w.snap, sources=w.sources(), moments=w.moments)
        w.close()
    return res


# --------------------------------------------------------------------------- output


def write_outputs(result: WatchResult, out_dir, *, force: bool = False):
    """report.html and results.json of a watch, as one set (through :func:`headcheck.report.write_report`
    when it renders the watch's dict, else results.json and a plain summary page)."""
    from . import report

    d = result.to_dict()
    try:
        return report.write_report(d, out_dir, force=force)
    except (KeyError, TypeError, AttributeError, ValueError, IndexError):
        pass
    from pathlib import Path

    from .display import to_html_table

    out = Path(out_dir)
    report.check_writable(out, force=force)
    out.mkdir(parents=True, exist_ok=True)
    html = ("<!doctype html><meta charset='utf-8'><title>headcheck watch</title>"
            f"<h1>{result.config.title}: {result.decision}</h1>" + to_html_table(_clean(d)))
    for name, data in (("results.json", json.dumps(_clean(d), indent=2, allow_nan=False) + "\n"),
                       ("report.html", html)):
        tmp = out / f".{name}.tmp"
        tmp.write_text(data, encoding="utf-8")
        os.replace(tmp, out / name)
    return out / "report.html"


def _fmt(v, digits=4):
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    if isinstance(v, float):
        return f"{v:.{digits}g}"
    return str(v)


def panel_text(u: WatchUpdate) -> str:
    """The live panel's lines for one update."""
    lo, hi = u.sigma_interval
    rem = "-" if not (u.expected_remaining_s == u.expected_remaining_s) else f"{u.expected_remaining_s:.0f} s"
    lines = [
        f"headcheck watch   t = {u.t:.0f} s   decision: {u.decision.upper()}  (alpha {u.alpha:g}, beta {u.beta:g})",
        f"n = {u.n}   n_eff = {_fmt(u.n_eff)}   [{u.n_eff_basis}]",
        f"sigma~ = {_fmt(u.sigma)} {u.units}   interval [{_fmt(lo)}, {_fmt(hi)}]   eps = {_fmt(u.eps, 3)}",
        f"p_conformance = {_fmt(u.p_conformance, 3)}   llr = {_fmt(u.llr, 3)}   expected to decide in {rem}",
        "criteria at this n: " + ", ".join(f"{k} {v}" for k, v in u.criteria.items()),
        f"offset = {_fmt(u.offset_s)} s (sd {_fmt(u.offset_sd_s, 2)})   gaps = {u.gaps}",
        "rejected: " + "; ".join(f"{c} {d or '{}'}" for c, d in u.rejected.items()),
        "skipped:  " + "; ".join(f"{c} {d or '{}'}" for c, d in u.skipped.items()),
    ] + [f"warning: {w}" for w in u.warnings]
    return "\n".join(lines)


def add_parser(subparsers):
    """Register ``headcheck watch`` on an argparse subparsers object; returns the parser."""
    q = subparsers.add_parser(
        "watch", help="follow logs live and stop when the sequential decision is safe",
        description="Follow the tested and reference logs as they are written (files, rotating "
                    "files by glob pattern, or udp:PORT) and decide sequentially, with error "
                    "control under repeated looks, whether sigma <= sigma_max.",
        epilog="examples:\n  headcheck watch --tested 'gyro_1-*' --reference 'seapath-*' "
               "--tested-sentence HEHDT --reference-sentence PSXN23 --sigma-ref 0.02 --n-cal 10000 "
               "--sigma-max 0.1 --out report/\n  headcheck watch --tested udp:5000 --tested-sentence HEHDT "
               "--reference udp:5000 --reference-sentence PASHR --sigma-ref 0.01 --eps-ref 0.05 "
               "--sigma-max 0.1 --json",
        formatter_class=argparse.RawDescriptionHelpFormatter)
    g = q.add_argument_group("inputs")
    g.add_argument("campaign", nargs="?", help="campaign TOML file (its first run is watched)")
    g.add_argument("--tested", metavar="F", help="tested log: a file, a glob pattern ('gyro_1-*'), or udp:PORT")
    g.add_argument("--reference", metavar="F", help="reference log: a file, a glob pattern, or udp:PORT")
    for ch in ("tested", "reference"):
        g.add_argument(f"--{ch}-sentence", metavar="S", help=f"NMEA sentence of the {ch} log (HDT, HEHDT, PASHR, PSXN23)")
        g.add_argument(f"--{ch}-column", metavar="NAME", help=f"heading column of the {ch} CSV log")
        g.add_argument(f"--{ch}-format", choices=("auto", "nmea", "csv"), help=f"format of the {ch} log (default auto)")
    g.add_argument("--time-column", metavar="NAME", help="time column of CSV logs")
    g.add_argument("--unit-in", metavar="U", help="unit of CSV heading columns (default deg)")
    g.add_argument("--start-time", metavar="T", help="date of logs stamped with a time of day alone (hh:mm:ss; "
                   "ISO 8601 or epoch s; default 1970-01-01)")
    g.add_argument("--from-end", action="store_true", help="start at the end of the files (only new data)")
    g.add_argument("--udp-host", default="", help="address to listen on for udp:PORT (default all)")
    g = q.add_argument_group("reference and norm (in --units)")
    g.add_argument("--sigma-max", type=float, help="norm on the tested channel's sd")
    g.add_argument("--sigma-ref", type=float, help="the reference's sd (from calibration)")
    g.add_argument("--sigma-ref-max", type=float, help="the reference's norm (default --sigma-ref)")
    r = g.add_mutually_exclusive_group()
    r.add_argument("--eps-ref", type=float, help="relative sd of sigma_ref")
    r.add_argument("--n-cal", type=float, help="size of the reference's Gaussian calibration sample")
    r.add_argument("--var-sigma-ref2", type=float, help="D(sigma_ref^2), in units^4")
    g.add_argument("--units", default="deg", choices=("deg", "arcmin", "arcsec", "rad", "mrad"),
                   help="unit of the norm, the reference and the output (default deg)")
    g.add_argument("--offset", default="none", help="clock offset: none, auto, or seconds (tested - reference)")
    g.add_argument("--model", default="2", help="error model of the criteria (2, 2a, 2b, 2c, empirical)")
    g = q.add_argument_group("sequential test")
    g.add_argument("--alpha", type=float, default=0.05, help="supplier's risk at --sigma-accept (default 0.05)")
    g.add_argument("--beta", type=float, default=0.05, help="consumer's risk at --sigma-reject (default 0.05)")
    g.add_argument("--sigma-accept", type=float, help="a good unit's sd (default sigma_max / zone)")
    g.add_argument("--sigma-reject", type=float, help="a bad unit's sd (default sigma_max * zone)")
    g.add_argument("--zone", type=float, default=1.2, help="indifference zone ratio (default 1.2)")
    g.add_argument("--update-s", type=float, default=UPDATE_S, help="seconds between updates (default 10)")
    g.add_argument("--until", type=float, metavar="SECONDS", help="stop after this many seconds")
    g = q.add_argument_group("output")
    g.add_argument("--json", action="store_true", help="one JSON object per update on stdout (JSON lines)")
    g.add_argument("--out", metavar="DIR", help="write report.html and results.json here on stop")
    g.add_argument("--force", action="store_true", help="overwrite an existing report in --out")
    q.set_defaults(func=run)
    return q


def _offset_value(v):
    if v in (None, "none", "auto"):
        return v or "none"
    try:
        x = float(v)
    except ValueError:
        raise HeadcheckError(f"--offset must be none, auto or seconds, got {v!r}") from None
    if not math.isfinite(x):
        raise HeadcheckError(f"--offset must be finite, got {v!r}")
    return x


def config_from_args(args) -> WatchConfig:
    """A :class:`WatchConfig` from ``watch``'s arguments (a campaign file's first run, or the options)."""
    def kw(ch):
        d = {"sentence": getattr(args, f"{ch}_sentence", None), "heading_column": getattr(args, f"{ch}_column", None),
             "format": getattr(args, f"{ch}_format", None), "time_column": getattr(args, "time_column", None),
             "unit": getattr(args, "unit_in", None), "start_time": getattr(args, "start_time", None)}
        return {k: v for k, v in d.items() if v is not None}

    if args.until is not None and not (math.isfinite(args.until) and args.until > 0):
        raise HeadcheckError(f"--until must be a positive number of seconds, got {args.until!r}")
    if not (math.isfinite(args.update_s) and args.update_s > 0):
        raise HeadcheckError(f"--update-s must be a positive number of seconds, got {args.update_s!r}")
    common = dict(alpha=args.alpha, beta=args.beta, sigma_accept=args.sigma_accept, sigma_reject=args.sigma_reject,
                  zone=args.zone, update_s=args.update_s, until_s=args.until, from_end=args.from_end,
                  udp_host=args.udp_host)
    if args.campaign:
        from .campaign import load_campaign

        c = load_campaign(args.campaign)
        run0 = c.runs[0]
        if run0.tested is None or run0.reference is None:
            raise HeadcheckError(f"{args.campaign}: watch needs a run with tested and reference logs")
        r = c.reference
        return WatchConfig(tested=args.tested or str(run0.tested.path), reference=args.reference or str(run0.reference.path),
                           sigma_max=c.sigma_max, sigma_ref=r.sigma_ref, var_sigma_ref2=r.var_sigma_ref2,
                           sigma_ref_max=r.sigma_ref_max, units=c.units,
                           tested_kw={**run0.tested.reader_kwargs(), **kw("tested")},
                           reference_kw={**run0.reference.reader_kwargs(), **kw("reference")},
                           offset=_offset_value(c.align.get("offset", args.offset)),
                           tolerance_s=c.align.get("tolerance_s"), max_gap_s=c.align.get("max_gap_s"),
                           compensate_rate=c.align.get("compensate_rate", True), model=c.model, P=c.P, M=c.M,
                           title=c.title, **common)
    missing = [o for o, v in (("--tested", args.tested), ("--reference", args.reference),
                              ("--sigma-max", args.sigma_max), ("--sigma-ref", args.sigma_ref)) if v is None]
    if missing:
        raise HeadcheckError("headcheck watch: give a campaign file, or " + ", ".join(missing))
    for name in ("sigma_max", "sigma_ref", "update_s"):
        v = getattr(args, name)
        if not (math.isfinite(v) and v > 0):
            raise HeadcheckError(f"--{name.replace('_', '-')} must be a positive number, got {v!r}")
    if args.eps_ref is None and args.n_cal is None and args.var_sigma_ref2 is None:
        raise HeadcheckError("headcheck watch: give one of --eps-ref, --n-cal, --var-sigma-ref2")
    return WatchConfig(tested=args.tested, reference=args.reference, sigma_max=args.sigma_max,
                       sigma_ref=args.sigma_ref, eps_ref=args.eps_ref, n_cal=args.n_cal,
                       var_sigma_ref2=args.var_sigma_ref2, sigma_ref_max=args.sigma_ref_max, units=args.units,
                       tested_kw=kw("tested"), reference_kw=kw("reference"), offset=_offset_value(args.offset),
                       model=args.model, **common)


def run(args) -> int:
    """``headcheck watch``: follow, print updates, write the report on stop; 0 on any stop."""
    cfg = config_from_args(args)
    if args.out:
        from . import report

        report.check_writable(args.out, force=args.force)
    tty = sys.stdout.isatty() and not args.json
    state = {"lines": 0}

    def on_update(u: WatchUpdate):
        if args.json:
            sys.stdout.write(json.dumps(_clean(u.to_dict()), allow_nan=False) + "\n")
        elif tty:
            text = panel_text(u)
            if state["lines"]:
                sys.stdout.write(f"\x1b[{state['lines']}F\x1b[J")
            sys.stdout.write(text + "\n")
            state["lines"] = text.count("\n") + 1
        else:
            sys.stdout.write(panel_text(u) + "\n\n")
        sys.stdout.flush()

    res = watch(cfg, on_update=on_update)
    if args.out:
        path = write_outputs(res, args.out, force=args.force)
        if not args.json:
            print(f"report written to {path}")
    if not args.json:
        print(f"stopped ({res.stopped}): decision {res.decision}")
    return 0
