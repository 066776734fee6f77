"""Readers: heading logs (CSV/TSV, NMEA 0183, Parquet) and ready difference series.

Every reader returns arrays plus an account of every line: a line is either a valid sample,
a rejected sample (counted by reason, with the first few 1-based line numbers), or a skipped
line (another NMEA sentence type, or a blank line), so that::

    len(log.t) + sum(log.rejected.values()) + sum(log.skipped.values()) == log.lines

Layout: :mod:`._bytes` (byte-level parsing), :mod:`._tally` (the accounting: :class:`Reason`,
:class:`Tally`), :mod:`.nmea` and :mod:`.nmea_fixed` (NMEA 0183), :mod:`.table` (CSV/TSV),
:mod:`.parquet`, :mod:`.difference` (ready difference series), :mod:`.chunks` (chunked reading),
:mod:`._pool` (the worker threads that parse the pieces of large NMEA files),
:mod:`.nav_table` (navigation columns of a table), :mod:`._source` (opening: regular files,
compression, encodings, binary refusal);
this module dispatches (:func:`read_heading`, :func:`read_many`).

Parsing is vectorised (numpy byte operations; polars for CSV tokenising): there is no
per-line Python loop on the hot path. NMEA files are processed in byte chunks so memory
stays bounded by the chunk size plus the output arrays; :func:`iter_heading_chunks` exposes
the chunks for the streaming path in :mod:`headcheck.align`.

Fast paths (same results as the general scans, which handle every line they do not take):
lines of equal length that match the layout of one of them (digits where it has digits, the
same bytes elsewhere) are parsed at fixed columns -- NMEA heading sentences with a valid
checksum and heading, and numeric CSV files (``-?d+(.d+)?`` fields of at most 15 digits,
whose correctly rounded values equal polars'). Anything else (another width, a bad
checksum, a blank line, quotes, ...) goes to the general scan of that line or file.

Rejection reasons
-----------------
``bad_checksum``, ``missing_checksum`` (NMEA without ``*hh`` unless
``allow_missing_checksum=True``), ``malformed`` (unparsable field, line without ``$``),
``empty`` (empty heading field), ``nan``, ``out_of_range`` (heading outside [0, 360] for NMEA,
outside [-180, 360] degrees for CSV/Parquet), ``invalid_mode_<M>`` (THS with mode other than
A), ``bad_time`` (unparsable stamp), ``missing_time`` (some lines stamped, this one not),
``duplicate_time`` (same stamp as the previous kept sample), ``backward_time`` (stamp
earlier than an already kept one); tables add ``field_count`` (a row with more or fewer fields
than the header) and skip ``blank`` and ``comment`` (``#``) lines. Time order is repaired by dropping the duplicate and
backward samples; if more than 1 % of the samples (and more than 10) would be dropped, the
file is refused with an :class:`~headcheck.errors.InputError`.
"""

from __future__ import annotations

import dataclasses
import os

from .. import kernels
from ..errors import InputError
from ._bytes import CHUNK_BYTES, parse_decimal, parse_iso
from ._log import HeadingLog
from ._source import TRANSFORMS, Source, detect_format, open_source
from ._tally import FIRST_BAD, MAX_REPAIR_FRACTION, Reason, Tally
from .chunks import HeadingChunks, iter_heading_chunks
from .difference import DifferenceLog, read_difference
from .nav_table import read_navigation_table
from .nmea import read_nmea
from .nmea_fixed import HEADING_TYPES
from .table import read_table_heading, read_table_headings

__all__ = [
    "CHUNK_BYTES", "FIRST_BAD", "HEADING_TYPES", "MAX_REPAIR_FRACTION", "DifferenceLog", "HeadingChunks",
    "HeadingLog", "Reason", "Source", "TRANSFORMS", "Tally", "detect_format", "iter_heading_chunks",
    "parse_decimal", "parse_iso",
    "read_difference", "read_heading", "read_many", "read_navigation_table", "read_nmea", "read_table_heading",
    "read_table_headings",
]


def _cache_key(path, kw: dict):
    try:
        st = os.stat(path)
        ident = (os.path.realpath(path), st.st_size, st.st_mtime_ns)
    except OSError:
        ident = (str(path),)
    return ident, tuple(sorted((k, repr(v)) for k, v in kw.items()))


def read_many(items) -> list:
    """Read several heading logs at once: ``items`` is a list of ``(path, kwargs)`` for
    :func:`read_heading`; returns the logs in the same order.

    The same file with the same options (tested and reference, or two runs) is read once and
    its log returned for each item; the same table with different ``heading_column`` values
    (several channels of one logger export) is also read once. The reads run on two threads
    (the parsers release the GIL); the pieces of an NMEA file and of a fixed-layout CSV file are
    parsed on the readers' shared pool (:mod:`._pool`), so two files of unequal size share the
    cores piece by piece instead of one file per core. If a read fails, the error of the first failing item (in list
    order) is raised after all have finished.
    """
    items = [(p, dict(kw or {})) for p, kw in items]
    # group identical files whose options differ only in the heading column
    groups: dict = {}
    for i, (p, kw) in enumerate(items):
        rest = {k: v for k, v in kw.items() if k != "heading_column"}
        g = groups.setdefault(_cache_key(p, rest), {"path": p, "kw": rest, "columns": []})
        hc = kw.get("heading_column")
        if hc not in g["columns"]:
            g["columns"].append(hc)
    tasks = list(groups.values())

    def run(g):
        if len(g["columns"]) > 1:
            return _read_columns(g["path"], g["columns"], g["kw"])
        kw = dict(g["kw"])
        if g["columns"][0] is not None:
            kw["heading_column"] = g["columns"][0]
        return [read_heading(g["path"], **kw)]

    if len(tasks) <= 1:
        done = [run(g) for g in tasks]
    else:
        from concurrent.futures import ThreadPoolExecutor

        with ThreadPoolExecutor(min(2, len(tasks)), thread_name_prefix="headcheck-read") as ex:
            futs = [ex.submit(run, g) for g in tasks]
            for f in futs:
                f.exception()  # wait for all
        errs = {}
        for g, f in zip(tasks, futs):
            if f.exception() is not None:
                errs[id(g)] = f.exception()
        if errs:  # the error of the first failing item in list order
            for p, kw in items:
                rest = {k: v for k, v in kw.items() if k != "heading_column"}
                g = groups[_cache_key(p, rest)]
                if id(g) in errs:
                    raise errs[id(g)]
        done = [f.result() for f in futs]
    by = {}
    for g, logs in zip(tasks, done):
        for hc, log in zip(g["columns"], logs):
            by[(id(g), repr(hc))] = log
    out = []
    for p, kw in items:
        rest = {k: v for k, v in kw.items() if k != "heading_column"}
        out.append(by[(id(groups[_cache_key(p, rest)]), repr(kw.get("heading_column")))])
    return out


def _read_columns(path, columns, kw) -> list:
    """Several heading columns of one table read once (other formats: one read per column,
    where the reader says what does not apply)."""
    path = str(path)
    fmt = kw.get("format", "auto")
    if fmt == "auto":
        fmt = detect_format(path)
    if fmt not in ("csv", "parquet", "json"):
        return [read_heading(path, **kw, heading_column=c) for c in columns]
    opts = _reader_options(path, fmt, read_table_headings, {k: v for k, v in kw.items() if k != "format"})
    logs = read_table_headings(path, columns, format=fmt, **opts)
    kernels.release_free_memory(sum(log.t.size for log in logs))  # the parse's freed buffers, before the next step
    return logs


#: Default of each reader option (an option equal to its default counts as not given).
_OPTION_DEFAULTS = {"time_column": None, "date_column": None, "heading_column": None, "time_format": None,
                    "sentence": None, "talker": None, "unit": "deg", "decimal": None, "start_time": None,
                    "rate": None, "allow_missing_checksum": False}


def _reader_options(path, fmt, reader, given: dict) -> dict:
    """The options given (not at their default) that ``reader`` takes; InputError for others."""
    import inspect

    takes = inspect.signature(reader).parameters
    out = {}
    for k, v in given.items():
        if v is None or (k in _OPTION_DEFAULTS and v == _OPTION_DEFAULTS[k] and type(v) is type(_OPTION_DEFAULTS[k])):
            continue
        if k not in takes:
            what = "NMEA headings are in degrees; unit does not apply" if (fmt == "nmea" and k == "unit") \
                else f"option {k}={v!r} does not apply to {fmt} files"
            raise InputError(path, what)
        out[k] = v
    return out


def read_heading(path, *, format="auto", time_column=None, date_column=None, heading_column=None,
                 time_format=None, sentence=None, talker=None, unit="deg", decimal=None,
                 allow_missing_checksum=False, start_time=None, rate=None, **more) -> HeadingLog:
    """Read a heading log; the format is detected unless ``format`` is given.

    Options that do not apply to the file's format (a ``sentence`` for a CSV, a
    ``heading_column`` for NMEA) are refused with an :class:`~headcheck.errors.InputError`.
    Compressed (gzip, bz2, xz), UTF-8-with-BOM and UTF-16 files are read transparently (the
    log's ``compression``/``encoding`` say so); binary files, directories, fifos and devices
    are refused.

    Parameters
    ----------
    path : str or Path
    format : {"auto", "csv", "nmea", "parquet", "json"}
    time_column, heading_column : str or int, optional
        CSV/Parquet columns by name or 0-based index. Defaults: a column named like "time"
        (else the first) and one named like "heading" (else the first other column).
    date_column : str or int, optional
        CSV: a separate date column (``2024/09/16``) completing ``time_column`` (``00:00:08.778``).
    time_format : str, optional
        strptime-like form of the stamps (needed for ambiguous day/month orders).
    sentence, talker : str, optional
        NMEA sentence to use: "HDT", "THS", "PASHR", "PSXN23" or a full address ("GPHDT");
        the talker ("HE") where the reader supports it.
    unit : {"deg", "arcmin", "arcsec", "rad", "mrad"}
        Unit of the CSV/Parquet heading column (NMEA is always degrees).
    decimal : {".", ","}, optional
        CSV decimal mark (a decimal-comma file needs ';' or tab separators).
    allow_missing_checksum : bool
        Accept NMEA sentences without ``*hh`` (a present checksum is still verified).
    start_time, rate : optional
        For files without time stamps: time of the first sample (seconds, ISO string or
        datetime) and the sampling rate in Hz.
    **more
        Further options of the format's reader (e.g. :func:`read_nmea`'s ``year``,
        ``navigation``), refused when that reader does not take them.

    Examples
    --------
    >>> import tempfile, os
    >>> p = os.path.join(tempfile.mkdtemp(), "g.nmea")
    >>> _ = open(p, "w").write("1717200000.0,$HEHDT,359.90,T*19\\n1717200000.5,$HEHDT,0.10,T*1E\\n")
    >>> log = read_heading(p)
    >>> log.source, log.heading.tolist(), log.rejected
    ('HDT', [359.9, 0.1], {})
    """
    path = str(path)
    given = dict(time_column=time_column, date_column=date_column, heading_column=heading_column,
                 time_format=time_format, sentence=sentence, talker=talker, unit=unit, decimal=decimal,
                 allow_missing_checksum=allow_missing_checksum, start_time=start_time, rate=rate, **more)
    if format not in ("auto", "csv", "nmea", "parquet", "json"):
        raise InputError(path, f"unknown format {format!r}; use auto, csv, nmea, parquet or json")
    src = None if format == "parquet" or path.lower().endswith((".parquet", ".pq")) else open_source(path)
    fmt = detect_format(src if src is not None else path) if format == "auto" else format
    if fmt == "nmea":
        log = read_nmea(path, **_reader_options(path, fmt, read_nmea, given))
    else:
        log = read_table_heading(path, format=fmt, **_reader_options(path, fmt, read_table_heading, given))
    if src is not None and src.describe() and not (log.compression or log.encoding or log.line_endings):
        log = dataclasses.replace(log, **src.describe())
    kernels.release_free_memory(log.t.size)  # the parse's freed buffers, before the next step's peak
    return log
