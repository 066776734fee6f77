"""Chunked reading of heading logs (bounded memory) for the streaming path."""

from __future__ import annotations

import numpy as np

from ..errors import InputError
from ._bytes import CHUNK_BYTES, _iter_file_chunks, _to_seconds, _wrap360
from ._log import HeadingLog
from ._source import detect_format, open_source
from ._tally import Reason, Tally, _check_repair, _clean_counts, _ln_concat, _order_repair
from .nmea import NmeaScan, choose_key, nmea_chunk
from .nmea_fixed import KeyAcc
from .stamps import TimeOfDay, numeric_time_unit
from .table import (choose_columns, csv_head, fixed_csv_rows, fixed_sep, pair_date_column, stated_unit,
                    table_lines, table_rows)

__all__ = ["HeadingChunks", "iter_heading_chunks"]


class HeadingChunks:
    """Iterate a heading log chunk by chunk: yields ``(t, heading)`` arrays.

    Memory is bounded by ``chunk_bytes`` (plus one chunk of output). Time order is repaired
    across chunk boundaries exactly as :func:`read_heading` does. Numeric stamps in another unit
    than seconds (epoch ms, MATLAB datenum, ...) are converted as the whole-file readers do, the unit
    decided on the first chunk with samples (``time_unit``: "auto", or a decided :attr:`time_unit`).
    Stamps that are times of day are dated by :attr:`time_of_day` (a :class:`.stamps.TimeOfDay`
    from ``start_time``, or one passed on from the reader of the previous part of the log).
    After the iteration, :meth:`summary` gives the :class:`HeadingLog` accounting without the arrays (``t`` and
    ``heading`` empty). Supports stamped NMEA and CSV/TSV with a time column.
    For NMEA without ``sentence``, the sentence is chosen from the first chunk.
    """

    def __init__(self, path, *, format="auto", time_column=None, heading_column=None, unit=None,
                 sentence=None, allow_missing_checksum=False, chunk_bytes=CHUNK_BYTES, date_column=None,
                 time_format=None, decimal=".", talker=None, time_unit="auto", start_time=None, time_of_day=None):
        self.path = str(path)
        self._src = open_source(self.path)
        self.format = detect_format(self._src) if format == "auto" else format
        if self.format not in ("nmea", "csv"):
            raise InputError(self.path, f"chunked reading supports NMEA and CSV, not {self.format}")
        self.kw = dict(time_column=time_column, heading_column=heading_column, unit=unit,
                       sentence=sentence, allow_missing_checksum=allow_missing_checksum, date_column=date_column,
                       time_format=time_format, decimal=decimal, talker=talker)
        self.chunk_bytes = int(chunk_bytes)
        self.lines = 0
        self.tally = Tally()
        self.skipped: dict[str, int] = {}
        self.n = 0
        self.source = ""
        self.address = None
        self._dropped = 0
        self.header_line = None
        self.unit = "deg"  # the headings' unit (a CSV column's name may state another: heading_rad)
        self.t_start = self.t_end = None  # the first and last stamps passed on (s)
        # numeric stamps' unit (stamps.numeric_time_unit), decided on the first samples unless given
        self._unit = _UNDECIDED if time_unit == "auto" else time_unit
        # stamps that are times of day: dated across chunks (start_time's day), or by the dating
        # of the previous part of the same log (``time_of_day``: a TimeOfDay, shared)
        self.time_of_day = time_of_day if time_of_day is not None else \
            TimeOfDay(None if start_time is None else _to_seconds(start_time, self.path))

    def __iter__(self):
        if self.format == "nmea":
            yield from self._iter_nmea()
        else:
            yield from self._iter_csv()
        _check_repair(self.path, self.n + self._dropped, self._dropped, self.tally)
        if self.n == 0:
            rej, _ = self.tally.result()
            raise InputError(self.path, f"no valid sample (rejected: {rej or 'none'})")

    @property
    def time_unit(self):
        """The numeric stamps' :class:`.stamps.TimeUnit` (None: seconds, or stamps that are not
        numbers; "auto" while undecided): pass it to the reader of the next part of the same log."""
        return "auto" if self._unit is _UNDECIDED else self._unit

    def _seconds(self, t, numeric: bool, name=None):
        """t in POSIX seconds: the unit of numeric stamps is decided on the first chunk with
        samples (:func:`.stamps.numeric_time_unit`) and kept for the later chunks."""
        if self._unit is _UNDECIDED:
            if numeric and not np.isfinite(t).any():
                return t
            self._unit = numeric_time_unit(t, name, self.path) if numeric else None
        return self._unit.to_seconds(t) if self._unit is not None else t

    def _emit(self, t, h, ln, prev_max):
        keep, prev_max = _order_repair(t, ln, self.tally, prev_max)
        self._dropped += int((~keep).sum())
        t, h = t[keep], h[keep]
        self.n += t.size
        if t.size:
            self.t_start = float(t[0]) if self.t_start is None else self.t_start
            self.t_end = float(t[-1])
        return t, _wrap360(h), prev_max

    def _iter_nmea(self):
        key = None
        sentence = self.kw["sentence"]
        prev_max = -np.inf
        scan = NmeaScan(path=self.path)  # the stamp form and a record's stamp carry across chunks
        for buf, _ in _iter_file_chunks(self._src, self.chunk_bytes, count_lines=False):
            accs: dict[str, KeyAcc] = {}
            bad = Tally()
            k = nmea_chunk(buf, self.lines, self.kw["allow_missing_checksum"], accs, bad,
                            self.skipped, only_key=key, ctx=scan)
            self.lines += k  # (the lines before the next chunk)
            self.tally.merge(bad)
            if key is None:
                if not accs:
                    continue
                key = choose_key(accs, sentence, self.path, bad, talker=self.kw["talker"])
                self.address, self.source = key, accs[key].kind
                for k, a in accs.items():
                    if k != key:
                        self.skipped[k] = self.skipped.get(k, 0) + a.lines
            acc = accs.get(key)
            if acc is None:
                continue
            self.tally.merge(acc.tally)
            t = np.concatenate(acc.t) if acc.t else np.zeros(0)
            h = np.concatenate(acc.h) if acc.h else np.zeros(0)
            ln = _ln_concat(acc.ln)
            if acc.n_stamped == 0 and t.size:
                raise InputError(self.path, "chunked reading needs time stamps on the lines")
            nan = np.isnan(t)
            self.tally.add(Reason.MISSING_TIME, ln[nan])
            decimal = acc.n_iso == 0 and (scan.form is None or scan.form.name == "epoch")
            t = self._seconds(t[~nan], decimal)
            if scan.form is not None and scan.form.time_of_day:
                t = self.time_of_day.dated(t)
            t, h, prev_max = self._emit(t, h[~nan], ln[~nan], prev_max)
            if t.size:
                yield t, h
        if self.lines == 0:
            raise InputError(self.path, "empty file")
        if key is None:
            choose_key({}, sentence, self.path, self.tally, talker=self.kw["talker"])

    def _iter_csv(self):
        src = self._src
        skip, sep, header, names = csv_head(src)
        tname, hname = choose_columns(names, self.kw["time_column"], self.kw["heading_column"], self.path,
                                      self.kw["date_column"])
        if tname is None:
            raise InputError(self.path, "chunked reading needs a time column")
        if hname is None or hname == tname:
            raise InputError(self.path, "no heading column")
        self.source = str(hname)
        self.unit = stated_unit(self.path, hname, self.kw["unit"], "heading column")[0]
        self.header_line = skip + 1 if header else None
        prev_max = -np.inf
        drop = skip + (1 if header else 0)  # lines above the first counted one
        fixed_ok = len(set(names)) == len(names) and self.kw["decimal"] == "."
        dname = False  # decided on the first rows
        for buf, before in _iter_file_chunks(src, self.chunk_bytes):
            line0 = before
            if drop > before:  # the chunk holds lines above the table's first counted line
                nl = np.flatnonzero(buf == 10)
                k = drop - before
                if k > nl.size:
                    continue
                buf = buf[int(nl[k - 1]) + 1:]
                line0 = drop
            if buf.size == 0:
                continue
            df = fixed_csv_rows(buf, fixed_sep(sep), names, [tname, hname]) if fixed_ok else None
            if df is not None:
                lineno = line0 + 1 + np.arange(df.height, dtype=np.int64)
                self.lines += df.height
            else:
                try:
                    df, lineno, nlines = table_lines(buf, line0 + 1, sep, names, (tname, hname), self.kw["decimal"],
                                                     self.path, self.tally, self.skipped)
                except InputError as exc:
                    if exc.problem != "no data rows" and not exc.problem.startswith("no row has"):
                        raise
                    self.lines += int(np.count_nonzero(buf == 10)) + (buf[-1] != 10)
                    continue
                self.lines += nlines
            if dname is False:
                dname = pair_date_column(df, names, tname, self.kw["date_column"], self.path)
            t, h, keep, basis = table_rows(df, lineno, tname, hname, self.unit, self.tally, date_name=dname,
                                           time_format=self.kw["time_format"], path=self.path)
            t = self._seconds(t[keep], basis == "seconds", tname)
            if basis.startswith("time-of-day"):
                t = self.time_of_day.dated(t)
            t, h, prev_max = self._emit(t, h[keep], lineno[keep], prev_max)
            if t.size:
                yield t, h

    def summary(self) -> HeadingLog:
        rej, first = self.tally.result()
        return HeadingLog(path=self.path, t=np.zeros(0), heading=np.zeros(0), format=self.format,
                          source=self.source, lines=self.lines, rejected=rej, first_bad=first,
                          skipped=_clean_counts(self.skipped), address=self.address, time_basis="stream",
                          stamp_form=getattr(self._unit, "name", None) or
                          ("time-of-day" if self.time_of_day.day0 is not None else None),
                          header_line=self.header_line, unit=self.unit, **self._src.describe())

    def to_dict(self) -> dict:
        """:meth:`HeadingLog.to_dict` of :meth:`summary`, with the samples this reader passed on:
        ``n`` and ``used`` (as a log's), ``t_start`` and ``t_end``; ``median_period_s`` stays None
        (the steps are not kept)."""
        return dict(self.summary().to_dict(), n=self.n, used=self.n, t_start=self.t_start, t_end=self.t_end)


_UNDECIDED = object()


def iter_heading_chunks(path, **kw) -> HeadingChunks:
    """Chunked reader (see :class:`HeadingChunks`)."""
    return HeadingChunks(path, **kw)
