"""CSV/TSV heading tables (polars tokenising), with a fixed-layout fast path for numeric
files, and the column choice shared by every table reader."""

from __future__ import annotations

import os
import re
import threading
from dataclasses import dataclass

import numpy as np

from .. import kernels
from ..angles import to_deg, unit_factor
from ..errors import InputError
from ._bytes import (_POW10, _compact_lines, _lead_digits_value, _rate_times, _rows_match, _strip, _to_seconds,
                     _wrap360, parse_iso)
from . import _pool
from ._log import HeadingLog
from ._source import HEAD_BYTES, Source, _open_fd, open_source, pread_into
from ._tally import Code, LineRange, Reason, Tally, _clean_counts, _repair_order
from .stamps import in_seconds
from .jsonl import read_json_frame
from .parquet import read_parquet_frame

__all__ = ["read_table_heading", "read_table_headings", "choose_columns"]

TIME_NAMES = ("time", "t", "timestamp", "datetime", "date_time", "utc", "epoch", "unix_time",
               "time_s", "t_s", "seconds", "sec", "time_utc", "posix")


HEADING_NAMES = ("heading", "hdg", "hdt", "yaw", "psi", "heading_deg", "true_heading")


def is_number(s: str) -> bool:
    """True when the text is a number (Python's float() reads it)."""
    try:
        float(s)
        return True
    except ValueError:
        return False


def looks_iso(s: str) -> bool:
    """True when the text is an ISO 8601 date-time (the readers' parse_iso reads it)."""
    b = np.frombuffer(s.strip().encode("utf-8", "replace"), dtype=np.uint8)
    return bool(parse_iso(b, np.array([0]), np.array([b.size]))[1][0])


#: The separator of a table whose fields are separated by runs of spaces or tabs (MATLAB's
#: ``save -ascii``, fixed-width logger exports): no single character, so the fixed-layout paths
#: decline it and :func:`table_lines` reads it as tab-separated after :func:`whitespace_to_tabs`.
WHITESPACE = "whitespace"


_UNIT_WORDS = {"deg": "deg", "degree": "deg", "degrees": "deg", "°": "deg", "rad": "rad", "radian": "rad",
               "radians": "rad", "mrad": "mrad", "arcmin": "arcmin", "arcsec": "arcsec"}
_BRACKET_UNIT = re.compile(r"^(.*?)\s*[\[(]\s*([a-z°]+)\s*[\])]\s*$|^(.*?)\s*(°)\s*$")


def unit_from_name(name) -> tuple[str, str | None]:
    """``(base, unit)``: the unit an angle column's name states, by a suffix (``x_arcmin``,
    ``heading_rad``) or a bracket (``Heading [rad]``, ``hdg (deg)``, ``Heading (°)``), and the
    name without it; unit None when the name states none.

    Examples
    --------
    >>> unit_from_name("Heading [rad]"), unit_from_name("x_arcmin"), unit_from_name("gyro")
    (('Heading', 'rad'), ('x', 'arcmin'), ('gyro', None))
    """
    name = str(name)
    m = _BRACKET_UNIT.match(name.lower())
    if m:
        word = m.group(2) or m.group(4)
        if word in _UNIT_WORDS:
            return name[:len(m.group(1) if m.group(2) else m.group(3))], _UNIT_WORDS[word]
    base, sep, suf = name.rpartition("_")
    if sep and base and suf.lower() in _UNIT_WORDS and suf != "°":
        return base, _UNIT_WORDS[suf.lower()]
    return name, None


def stated_unit(path, name, unit, what="column") -> tuple[str, str]:
    """``(unit, source)`` of an angle column: the unit its name states ("file"), else ``unit``
    (the caller's: "user"), else degrees ("default"); a caller's unit that contradicts the name
    is refused."""
    stated = unit_from_name(name)[1]
    if stated is not None:
        if unit is not None and unit != stated:
            raise InputError(path, f"{what} {name!r} states unit {stated}, but unit={unit!r} was given")
        return stated, "file"
    return (unit, "user") if unit is not None else ("deg", "default")


def _fields(line: str, sep: str) -> list:
    if sep == WHITESPACE:
        return [_unquote(c) for c in line.split()]
    return [_unquote(c.strip()) for c in line.split(sep)]


def fixed_sep(sep: str) -> str:
    """The separator the fixed-layout paths try: a single blank for a whitespace-separated table
    (rows with one blank between fields, as the first row has, read at fixed columns; any other
    row sends the file to the general path)."""
    return " " if sep == WHITESPACE else sep


def _nfields(line: str, sep: str) -> int:
    return len(line.split()) if sep == WHITESPACE else line.count(sep) + 1


def _unquote(c: str) -> str:
    return c[1:-1].strip() if len(c) >= 2 and c[0] == c[-1] == '"' else c


def _is_comment(line: str) -> bool:
    return line.lstrip().startswith("#")


def _head_lines(src: Source) -> list:
    """The complete lines of the head of a text log (only \n ends a line), without \r."""
    head = src.head
    if len(head) >= HEAD_BYTES:
        head = head[: head.rfind(b"\n") + 1]
    lines = [ln.rstrip("\r") for ln in head.decode("utf-8", "replace").split("\n")]
    if lines and lines[-1] == "":
        lines.pop()
    return lines


def _choose_sep(content: list) -> tuple[str, int]:
    """Separator and modal field count: the separator whose modal count (>= 2) the most lines
    of the head share (tab, then ';', then ',' on ties; runs of whitespace, :data:`WHITESPACE`,
    only when more lines share its count than any separator's); ',' with 1 field for one column."""
    best = (",", 1, 0)
    for sep in ("\t", ";", ",", WHITESPACE):
        counts = [_nfields(ln, sep) for ln in content]
        m = max(set(counts), key=lambda c: (counts.count(c), c))
        score = counts.count(m)
        if m >= 2 and score > best[2]:
            best = (sep, m, score)
    return best[0], best[1]


def csv_head(src: Source):
    """Where the table starts: ``(skip, sep, header, names)``.

    ``skip`` is the 0-based index of the header line (``header`` True) or of the first data
    line. Blank lines, ``#`` comments and title lines (text lines before the header) above it
    are passed over; the header is the last text line before the first data line (a line
    with the modal number of fields and a number in it)."""
    path = src.path
    lines = _head_lines(src)
    content = [(i, ln) for i, ln in enumerate(lines) if ln.strip() and not _is_comment(ln)]
    if not content:
        raise InputError(path, "empty file" if not src.head.strip() else "no data rows")
    sep, m = _choose_sep([ln for _, ln in content[:200]])
    first_data = next((k for k, (_, ln) in enumerate(content)
                       if _nfields(ln, sep) == m and any(is_number(c) for c in _fields(ln, sep))), None)
    if first_data is None:  # no line with numbers: the first line decides, as a header or data
        skip, first = content[0]
        fields = _fields(first, sep)
        header = any(not (is_number(c) or looks_iso(c)) for c in fields if c) or all(not c for c in fields)
    elif first_data > 0:
        skip, first = content[first_data - 1]
        fields, header = _fields(first, sep), True
    else:
        skip, first = content[0]
        fields, header = _fields(first, sep), False
    names = fields if header else [f"column_{i + 1}" for i in range(len(fields))]
    return skip, sep, header, names


def pick_column(names, want, auto_names, default_index, path, what):
    if want is None:
        low = [n.lower() for n in names]
        for cand in auto_names:
            if cand in low:
                return names[low.index(cand)]
        for i, n in enumerate(low):
            if what == "time" and "time" in n:
                return names[i]
        if default_index is None or default_index >= len(names):
            return None
        return names[default_index]
    if isinstance(want, (int, np.integer)):
        if not 0 <= int(want) < len(names):
            raise InputError(path, f"{what} column index {want} out of range (file has {len(names)} columns)")
        return names[int(want)]
    if want not in names:
        raise InputError(path, f"no {what} column {want!r} (columns: {', '.join(names)})")
    return want


#: Name words of columns that are never taken as the heading unless named by the caller
#: (attitude, position, motion, environment, time, flags, and the logger's own differences).
NOT_HEADING_WORDS = frozenset((
    "roll", "pitch", "heave", "surge", "sway", "lat", "latitude", "lon", "long", "longitude", "speed", "sog",
    "stw", "cog", "course", "rot", "depth", "temperature", "temp", "time", "date", "timestamp", "datetime",
    "utc", "gmt", "epoch", "seconds", "sec", "status", "flag", "flags", "quality", "mode", "valid", "diff",
    "difference", "delta", "dx", "error", "err", "accuracy", "acc", "sigma", "std", "sd", "rms", "count", "id",
    "index", "seq", "rate", "wind", "pressure", "humidity", "x", "t"))


def name_words(name) -> list:
    """Lower-case words of a column name (``TIME_GMT`` -> time, gmt; ``gyro1`` -> gyro)."""
    return [w for w in re.split(r"[^a-z]+", str(name).lower()) if w]


def heading_candidates(names) -> list:
    """Columns that could hold a heading: every column with no :data:`NOT_HEADING_WORDS` word."""
    return [n for n in names if name_words(n) and not any(w in NOT_HEADING_WORDS for w in name_words(n))]


def choose_columns(names, time_column, heading_column, path, date_column=None):
    """THE column choice of a heading table: ``(time column or None, heading column or None)``.

    ``time_column``/``heading_column``/``date_column`` by name or 0-based index. Time: a
    column named like time (else the first, when there are several). Heading: one named like
    heading (``heading``, ``hdg``...), else the only column that could be one (roll, pitch,
    latitude, speed, time... never are, see :data:`NOT_HEADING_WORDS`); several candidates
    are refused with one line naming them."""
    tname = pick_column(names, time_column, TIME_NAMES, 0 if len(names) > 1 else None, path, "time")
    if heading_column is not None:
        return tname, pick_column(names, heading_column, HEADING_NAMES, 0, path, "heading")
    dname = None if date_column is None else pick_column(names, date_column, (), None, path, "date")
    others = [n for n in names if n not in (tname, dname)]
    exact = [n for n in others if str(n).lower() in HEADING_NAMES]
    if len(exact) == 1:
        return tname, exact[0]
    cands = exact or heading_candidates(others)
    if len(cands) > 1:
        raise InputError(path, f"several columns could be the heading: {', '.join(map(str, cands))}; "
                         f"choose one (heading_column)")
    if not cands and len(others) == 1 and tname is None:
        cands = others  # one column, no time: the heading (the caller gives start_time and rate)
    return tname, (cands[0] if cands else None)


def _arrow_bytes(series):
    """(uint8 buffer, starts, ends, is_null) of a polars string Series, zero-copy via Arrow."""
    import pyarrow as pa

    arr = series.to_arrow()
    if isinstance(arr, pa.ChunkedArray):
        arr = arr.combine_chunks()
    arr = arr.cast(pa.large_string())
    n = len(arr)
    bufs = arr.buffers()
    offs = np.frombuffer(bufs[1], dtype=np.int64, count=n + 1, offset=arr.offset * 8)
    data = np.frombuffer(bufs[2], dtype=np.uint8) if bufs[2] is not None and len(bufs[2]) else np.zeros(0, np.uint8)
    isnull = arr.is_null().to_numpy(zero_copy_only=False)
    return data, offs[:-1].astype(np.int64), offs[1:].astype(np.int64), isnull


def _clean_strings(series):
    """Fields without surrounding blanks and without one pair of enclosing double quotes."""
    s = series.str.strip_chars()
    if s.str.contains('"', literal=True).any():
        s = s.str.replace(r'^"(.*)"$', "${1}").str.strip_chars()
    return s


_TIME_OF_DAY = re.compile(r"^\d{1,2}:\d{2}(:\d{2}(\.\d*)?)?$")


def _parse_time_strings(series, time_format=None, path=None):
    """Numbers (seconds) or date-times in a logger stamp form from a string Series:
    ``(t, ok, empty, basis)``; basis "seconds", "iso" or the stamp form's name
    (:mod:`headcheck.readers.stamps`; an ambiguous day/month order needs ``time_format``)."""
    import polars as pl

    s = _clean_strings(series)
    firsts = s.drop_nulls().filter(s.drop_nulls().str.len_bytes() > 0).head(1).to_list()
    if time_format is None and firsts and is_number(firsts[0]):
        num = s.cast(pl.Float64, strict=False).to_numpy().astype(np.float64)
        ok = np.isfinite(num)
        empty = (s.is_null() | (s.str.len_bytes() == 0)).fill_null(True).to_numpy()
        return np.where(ok, num, np.nan), ok & ~empty, empty, "seconds"
    buf, st, en, isnull = _arrow_bytes(s)
    empty = isnull | (en <= st)
    if time_format is None and (not firsts or looks_iso(firsts[0])):
        t, ok = parse_iso(buf, st, en)
        basis = "iso"
    else:
        from .stamps import detect_stamp_form

        form = detect_stamp_form(firsts[0] if firsts else "", time_format=time_format, path=path)
        t, ok = form.parse(buf, st, en)
        basis = "iso" if form.name == "iso8601" else form.name
    t = np.where(ok, t, np.nan)
    return t, ok & ~empty, empty, basis


def _date_and_time(df, dname, tname):
    """The date and time columns joined as ``"date time"`` strings (a polars Series)."""
    import polars as pl

    d = _clean_strings(df.get_column(dname).cast(pl.String))
    t = _clean_strings(df.get_column(tname).cast(pl.String))
    both = (d.str.len_bytes() > 0) & (t.str.len_bytes() > 0)
    return pl.select(pl.when(both).then(pl.concat_str([d, t], separator=" ")).otherwise(None)).to_series()


def pair_date_column(df, names, tname, date_column, path):
    """The date column completing a time-of-day column: ``date_column`` when given, else the
    only other column with ``date`` in its name when the time column holds times of day."""
    if date_column is not None:
        return pick_column(names, date_column, (), None, path, "date")
    if tname is None or isinstance(df, _NumFrame) or "date" in name_words(tname):
        return None  # (a numeric fixed-layout table: polars is not even imported)
    import polars as pl

    s = df.get_column(tname)
    if s.dtype != pl.String:
        return None
    first = [v for v in _clean_strings(s.head(50)).to_list() if v][:1]
    if not first or not _TIME_OF_DAY.match(first[0]):
        return None
    dates = [n for n in names if n != tname and "date" in name_words(n)]
    return dates[0] if len(dates) == 1 else None


def _numeric(series):
    """(values, empty, isnan) from a string Series; unparsable -> NaN with not empty, not nan."""
    import polars as pl

    s = _clean_strings(series)
    isnull = s.is_null().to_numpy() | (s.str.len_bytes() == 0).fill_null(True).to_numpy()
    v = s.cast(pl.Float64, strict=False).to_numpy().astype(np.float64)
    low = s.str.to_lowercase()
    isnan = (low == "nan").fill_null(False).to_numpy()
    return v, isnull, isnan


@dataclass
class TableData:
    """A table as read: columns (polars DataFrame, or :class:`_NumFrame` from the fixed-layout
    path), the 1-based line number of each row, the number of lines counted (every line after
    the header), the rows rejected or lines skipped before typing, and where it came from."""

    df: object
    lineno: object
    lines: int
    names: list
    sep: str | None
    tally: Tally
    skipped: dict
    source: Source | None = None
    header_line: int | None = None


def read_table(path, fmt, columns_wanted, *, decimal=".", src: Source | None = None) -> TableData:
    """Read a CSV/TSV (or Parquet) table: lines are found and counted here, independently of
    the CSV tokeniser (which never sees quotes as quoting: each line is one row)."""
    if fmt == "parquet":
        df, lineno, nrows, names, _ = read_parquet_frame(path)
        return TableData(df, lineno, nrows, list(names), None, Tally(), {})
    src = open_source(path) if src is None else src
    if fmt == "json":
        df, lineno, nrows, names, tally, skipped = read_json_frame(path, src)
        return TableData(df, lineno, nrows, names, None, tally, skipped, src)
    skip, sep, header, names = csv_head(src)
    if decimal not in (".", ","):
        raise InputError(path, f"decimal must be '.' or ',', got {decimal!r}")
    if decimal == "," and sep == ",":
        raise InputError(path, "decimal=',' with ',' between fields is ambiguous: the file needs ';' or tab "
                         "separators")
    first = skip + (1 if header else 0)  # 0-based index of the first counted line
    hb = np.frombuffer(src.head, dtype=np.uint8)
    nl = np.flatnonzero(hb == 10)
    off = 0 if first == 0 else (int(nl[first - 1]) + 1 if first - 1 < nl.size else None)
    header_line = skip + 1 if header else None
    fixed = (columns_wanted and header and decimal == "." and len(set(names)) == len(names)
             and all(c in names for c in columns_wanted))
    offered = fixed and off is not None and src.plain  # fixed_csv_file decides for a plain file
    if offered:
        nf = fixed_csv_file(src, off, fixed_sep(sep), names, list(columns_wanted))
        if nf is not None:
            return TableData(nf, LineRange(first + 1, nf.height), nf.height, names, sep, Tally(), {}, src,
                             header_line)
    data = src.read()
    if off is None or off > data.size:
        off = data.size
    body = data[off:]
    del data
    # the decoded text of a compressed or re-encoded file (not offered above) is tried here;
    # a plain file that did not fit its fixed layout is not scanned a second time
    if fixed and not offered and body.size >= FIXED_MIN_BYTES:
        nf = fixed_csv_rows(body, fixed_sep(sep), names, list(columns_wanted))
        if nf is not None:
            return TableData(nf, LineRange(first + 1, nf.height), nf.height, names, sep, Tally(), {}, src,
                             header_line)
    tally, skipped = Tally(), {}
    df, lineno, lines = table_lines(body, first + 1, sep, names, columns_wanted, decimal, path, tally, skipped)
    return TableData(df, lineno, lines, names, sep, tally, skipped, src, header_line)


#: Smallest data region (bytes) for which the fixed-layout CSV path is tried.
FIXED_MIN_BYTES = 1 << 16


def _decimal_comma_line(df, lineno, names, sep):
    """Line number of the first of many rows with a decimal-comma number, else None."""
    import polars as pl

    k = min(df.height, 200)
    if k == 0:
        return None
    hit = np.zeros(k, dtype=bool)
    for c in names:
        v = df.get_column(c).head(k)
        if v.dtype == pl.String:
            hit |= v.str.contains(r"^\s*-?\d+,\d+\s*$").fill_null(False).to_numpy()
    if hit.sum() * 2 <= k:
        return None
    i = int(np.flatnonzero(hit)[0])
    return lineno.start + i if isinstance(lineno, LineRange) else int(lineno[i])


def table_lines(buf, line1, sep, names, wanted, decimal, path, tally: Tally, skipped: dict):
    """Rows of the data lines in ``buf`` (first line numbered ``line1``): ``(df, lineno, lines)``.

    Every line is counted here: blank lines and ``#`` comments are skipped, lines with more or
    fewer fields than the header are rejected (``field_count``); the others are tokenised by
    polars without quoting (a quote is a character: it never joins lines), as strings, or as
    Float64 for the ``wanted`` columns when all of them parse."""
    import polars as pl

    if sep == WHITESPACE:
        buf, sep = whitespace_to_tabs(buf), "\t"
    s, e, nf = _lines_and_fields(buf, ord(sep))
    lines = int(s.size)
    ws = b" \t\r".replace(sep.encode(), b"")  # stripped from the line ends (a field may be empty)
    lut = np.zeros(256, dtype=bool)
    lut[list(ws)] = True
    if buf.size and (lut[buf.take(e - 1, mode="clip")] | lut[buf.take(s, mode="clip")]).any():
        s2, e2 = _strip(buf, s, e, ws)
    else:
        s2, e2 = s, e
    blank = e2 <= s2
    comment = ~blank & (buf.take(s2, mode="clip") == ord("#")) if buf.size else blank
    _count(skipped, Reason.BLANK, blank)
    _count(skipped, Reason.COMMENT, comment)
    live = ~blank & ~comment
    wrong = live & (nf != len(names))
    nlive = int(live.sum())
    if decimal == "." and sep == "," and wrong.sum() * 2 > nlive and (nf[wrong] > len(names)).all():
        k = int(np.flatnonzero(wrong)[0])
        raise InputError(path, f"rows have more fields than the header ({int(nf[k])} vs {len(names)}): decimal "
                         f"commas? Write the file with ';' or tab separators and give decimal=','", line=line1 + k)
    tally.add(Reason.FIELD_COUNT, line1 + np.flatnonzero(wrong))
    good = live & ~wrong
    all_good = bool(good.all())
    lineno = LineRange(line1, lines) if all_good else line1 + np.flatnonzero(good).astype(np.int64)
    if lineno.size == 0:
        raise InputError(path, "no data rows" if nlive == 0 else
                         f"no row has the header's {len(names)} fields (rejected: {tally.result()[0]})",
                         line=int(line1 + np.flatnonzero(live)[0]) if nlive else None)
    if all_good and s2 is s:
        text = buf.tobytes()
    else:
        text = _compact_lines(buf, s2[good], e2[good])[0].tobytes()
    df = None
    if wanted and decimal == ".":
        try:
            df = pl.read_csv(text, has_header=False, separator=sep, quote_char=None, infer_schema=False,
                             new_columns=names, schema_overrides={c: pl.Float64 for c in wanted})
            if any(df[c].null_count() for c in wanted):
                df = None  # nulls: let the string path say whether empty or malformed
        except BaseException as exc:  # noqa: BLE001 - any parse problem falls back to the string path
            if isinstance(exc, (KeyboardInterrupt, SystemExit, MemoryError)):
                raise
            df = None
    if df is None:
        try:
            df = pl.read_csv(text, has_header=False, separator=sep, quote_char=None, infer_schema=False,
                             new_columns=names, encoding="utf8-lossy", truncate_ragged_lines=True)
        except BaseException as exc:  # noqa: BLE001 - polars raises several types (a panic too)
            if isinstance(exc, (KeyboardInterrupt, SystemExit, MemoryError)):
                raise
            msg = str(exc).splitlines()[0] if str(exc) else ""
            raise InputError(path, f"cannot parse CSV: {type(exc).__name__}: {msg}") from None
        if decimal == ",":
            df = df.with_columns(pl.col(c).str.replace_all(",", ".", literal=True) for c in names)
        elif sep != ",":
            k = _decimal_comma_line(df, lineno, names, sep)
            if k is not None:
                raise InputError(path, "decimal commas (like '100,08'): give decimal=','", line=k)
    if df.height != lineno.size:
        raise InputError(path, f"CSV tokeniser found {df.height} rows in {lineno.size} lines")
    return df, lineno, lines


def whitespace_to_tabs(buf):
    """The lines of ``buf`` (uint8) with each run of spaces, tabs and carriage returns between two
    fields made one tab, and the runs at the line ends (a CR before the newline too) removed; the
    newlines stay, so every line keeps its number.

    Examples
    --------
    >>> whitespace_to_tabs(np.frombuffer(b"  1.5   20\\t 3 \\r\\n\\n 4 5", np.uint8)).tobytes()
    b'1.5\\t20\\t3\\n\\n4\\t5'
    """
    n = buf.size
    ws = buf == 32  # (three comparisons: ~10x faster than a lookup table's take)
    ws |= buf == 9
    ws |= buf == 13
    edge = np.empty(n + 1, dtype=bool)  # edge[i]: ws changes between bytes i-1 and i
    edge[0], edge[n] = (ws[0], ws[-1]) if n else (False, False)
    np.not_equal(ws[1:], ws[:-1], out=edge[1:n])
    b = np.flatnonzero(edge)  # the runs of whitespace: [b[0], b[1]), [b[2], b[3]), ...
    if b.size == 0:
        return buf
    first, end = b[0::2], b[1::2]
    inner = (first > 0) & (end < n)  # neither at the start nor at the end of the buffer ...
    inner[inner] = (buf[first[inner] - 1] != 10) & (buf[end[inner]] != 10)  # ... nor of a line
    if inner.all() and first.size == int(np.count_nonzero(ws)):  # one blank between fields, always
        return np.where(ws, np.uint8(9), buf)
    keep = ~ws
    keep[first[inner]] = True  # a run between two fields: its first byte, made a tab
    out = buf[keep]
    return np.where(ws[keep], np.uint8(9), out)


def _lines_and_fields(buf, sep: int):
    """``(starts, ends, fields)`` of the lines of ``buf`` (only \\n ends a line): one pass over
    the separators and newlines, the field count of a line being its separators + 1."""
    pos = np.flatnonzero((buf == sep) | (buf == 10))
    isnl = buf[pos] == 10
    if buf.size and buf[-1] != 10:
        pos = np.append(pos, buf.size)
        isnl = np.append(isnl, True)
    at = np.flatnonzero(isnl)  # index in pos of each line end
    ends = pos[at].astype(np.int64)
    starts = np.zeros(ends.size, dtype=np.int64)
    starts[1:] = ends[:-1] + 1
    seps_upto = at - np.arange(at.size)  # separators before each line end
    nf = np.diff(seps_upto, prepend=0) + 1
    return starts, ends, nf


def _count(d: dict, reason, mask):
    k = int(np.count_nonzero(mask))
    if k:
        d[reason] = d.get(reason, 0) + k


class _NumFrame:
    """The two numeric columns of a fixed-layout CSV (what the polars fast path would give)."""

    def __init__(self, cols: dict):
        self.data = cols
        self.columns = list(cols)
        self.height = len(next(iter(cols.values())))
        self.width = len(cols)


def _dec_signed_layout(b: bytes):
    """(digit columns, fraction digits, negative) of ``-?d+(.d+)?`` with <= 15 digits, else None."""
    neg = b.startswith(b"-")
    body = b[1:] if neg else b
    ip, dot, fp = body.partition(b".")
    if not ip or (dot and not fp) or not ip.isdigit() or (fp and not fp.isdigit()):
        return None
    if len(ip) + len(fp) > 15:
        return None
    off = 1 if neg else 0
    cols = list(range(off, off + len(ip))) + list(range(off + len(ip) + 1, off + len(ip) + 1 + len(fp)))
    return cols, len(fp), neg


def _csv_template(line: bytes, sep: str, names) -> tuple | None:
    """(template bytes, limits, per-column layout) of one numeric CSV line (newline excluded),
    else None: digit columns take any digit, every other byte must equal the template's."""
    fields = line.split(sep.encode())
    if len(fields) != len(names):
        return None
    P = len(line) + 1
    tm = np.frombuffer(line + b"\n", dtype=np.uint8).copy()
    lim = np.ones(P, dtype=np.uint8)
    lay = {}
    c0 = 0
    for name, fb in zip(names, fields):
        ly = _dec_signed_layout(fb)
        if ly is None:
            return None
        cols = [c0 + c for c in ly[0]]
        for c in cols:
            tm[c] = 48
            lim[c] = 10
        lay[name] = (cols, ly[1], ly[2])
        c0 += len(fb) + 1
    return tm, lim, lay


def _kernel_layout(tm, lim, lay, columns) -> tuple:
    """The template as the arguments of ``fixed_rows_decode`` after ``(flat, P, r0, r1)``,
    without the output: (lit_c, lit_v, dig_c, cols, ncols, nfrac_pow, neg)."""
    F = len(columns)
    cols2 = np.zeros((F, 16), dtype=np.int64)
    ncols = np.zeros(F, dtype=np.int64)
    for f, c in enumerate(columns):
        ncols[f] = len(lay[c][0])
        cols2[f, :ncols[f]] = lay[c][0]
    pw = np.array([_POW10[lay[c][1]] for c in columns])
    neg = np.array([lay[c][2] for c in columns], dtype=bool)
    lit_c = np.flatnonzero(lim == 1)
    decoded = np.concatenate([lay[c][0] for c in columns])  # digits checked while decoded
    dig_c = np.setdiff1d(np.flatnonzero(lim == 10), decoded)
    return lit_c, tm[lit_c], dig_c, cols2, ncols, pw, neg


#: Bytes of a fixed-layout CSV file read per piece (two reused buffers, one per thread: no
#: page faults, the decoded piece stays in cache).
FIXED_PIECE_BYTES = 512 << 10


def _decode_rows(M, tpl, columns, out, r0, scratch: dict) -> bool:
    """Decode the rows M (n x P uint8, a whole number of lines) of a fixed layout into
    ``out[:, r0:r0 + n]`` with numpy, in blocks that stay in cache; False when a row does not
    fit the template (every byte is checked: literals, digits, the newline)."""
    tm, lim, lay = tpl
    B = 1 << 15  # rows per block: the column reads stay in cache
    for b0 in range(0, M.shape[0], B):
        Mb = M[b0:b0 + B]
        if not _rows_match(Mb, tm, lim, scratch).all():
            return False
        for f, c in enumerate(columns):
            cols, nf, neg = lay[c]
            v = out[f, r0 + b0:r0 + b0 + Mb.shape[0]]
            np.divide(_lead_digits_value(Mb, cols), _POW10[nf], out=v)  # int64 -> float64, then /
            if neg:
                np.negative(v, out=v)
    return True


def fixed_csv_file(src: Source, off: int, sep: str, names, columns):
    """:func:`fixed_csv_rows` on the data lines of a plain file from byte ``off``, read piece
    by piece with ``pread`` into one reused buffer per thread and decoded by the compiled kernel
    or by numpy (no memory map, no copy of the whole file: the file's bytes are never all in
    memory). None when a line does not fit the layout of the first one (the caller then reads
    the whole file); a file that changes meanwhile is refused."""
    nbytes = src.size - off
    if nbytes < FIXED_MIN_BYTES or len(sep) != 1 or not src.plain:
        return None
    fd = _open_fd(src.path)
    try:
        head = os.pread(fd, 1 << 16, off)
        k = head.find(b"\n")
        P = k + 1
        if k < 3 or nbytes % P:
            return None
        n = nbytes // P
        tpl = _csv_template(head[:k], sep, names)
        if tpl is None:
            return None
        K = kernels.get(n)
        args = _kernel_layout(*tpl, columns) if K is not None else None
        out = np.empty((len(columns), n))
        R = max(1, min(FIXED_PIECE_BYTES // P, n))
        own: dict = {}  # per thread: its piece buffer and scratch (of this file's template), reused
        failed: list = []

        def piece(r0):
            """Rows r0 .. r0 + R: read into this thread's buffer, decode, store; False when a row
            does not fit the template (then the pieces not yet begun are not decoded)."""
            if failed:
                return False
            mine = own.get(threading.get_ident())
            if mine is None:
                mine = own[threading.get_ident()] = (
                    np.empty(R * P, dtype=np.uint8), np.empty((len(columns), R)) if K is not None else {})
            buf, scratch = mine
            rows = min(R, n - r0)
            want = rows * P
            got = pread_into(fd, memoryview(buf)[:want], off + r0 * P)
            if got < want:
                raise InputError(src.path, f"file changed while being read ({src.size} bytes when "
                                 f"opened, {off + r0 * P + got} read)")
            if K is None:
                ok = _decode_rows(buf[:want].reshape(rows, P), tpl, columns, out, r0, scratch)
            else:
                ok = K.fixed_rows_decode(buf, P, 0, rows, *args, scratch)
                if ok:
                    out[:, r0:r0 + rows] = scratch[:, :rows]
            if not ok:
                failed.append(r0)
            return ok

        # the pieces are jobs of the readers' pool, shared with the other files read at once
        # (read_many): both cores work until the last piece of either file, instead of two
        # threads per file (four on two cores, the shorter file's done first)
        ok = all(_pool.map_ordered(piece, range(0, n, R)))
        if not ok:
            return None
        if os.fstat(fd).st_size != src.size:
            raise InputError(src.path, f"file changed while being read ({src.size} bytes when opened, "
                             f"{os.fstat(fd).st_size} now)")
    except OSError as exc:
        raise InputError(src.path, f"read error: {exc.strerror or exc}") from None
    finally:
        os.close(fd)
    return _NumFrame({c: out[f] for f, c in enumerate(columns)})


def fixed_csv_rows(data, sep, names, columns):
    """Numeric CSV with one fixed layout on every data line (uint8 buffer, no header),
    parsed at fixed columns: a :class:`_NumFrame` with the values polars would parse (correctly
    rounded decimals of at most 15 digits), or None when any line does not fit the layout of
    the first one. Only plain ASCII lines ``-?d+(.d+)?`` separated by ``sep`` qualify."""
    if data.size == 0 or len(sep) != 1:
        return None
    if data[-1] != 10:
        data = np.append(data, np.uint8(10))
    first_nl = int(np.argmax(data[: 1 << 16] == 10))
    P = first_nl + 1
    if data[first_nl] != 10 or P < 4 or data.size % P:
        return None
    n = data.size // P
    K = kernels.get(n)
    if K is None and not np.all(data[P - 1::P] == 10):  # a newline elsewhere fails the row match below
        return None
    tpl = _csv_template(data[:P - 1].tobytes(), sep, names)
    if tpl is None:
        return None
    out = np.empty((len(columns), n))
    if K is not None:  # the template's last column is the newline: checked by the kernel
        if not kernels.split_rows(K.fixed_rows_decode, n, data, P, *_kernel_layout(*tpl, columns), out):
            return None
    elif not _decode_rows(data.reshape(n, P), tpl, columns, out, 0, {}):
        return None
    return _NumFrame({c: out[f] for f, c in enumerate(columns)})


def column_values(df, name, kind, *, date_name=None, time_format=None, path=None):
    """Typed values of a column: kind 'time' -> (t, ok, empty, basis); 'num' -> (v, empty, nan).

    For 'time', ``date_name`` joins a date column before the time (``2024/09/16 00:00:08.778``)
    and ``time_format`` gives the stamp form (strptime-like codes)."""
    if isinstance(df, _NumFrame):  # the Float64, no-null branches below, on numpy columns (no polars)
        v = df.data[name]  # decoded from digits: always finite
        no = np.zeros(v.size, dtype=bool)
        if kind == "time":
            return v, np.ones(v.size, dtype=bool), no, "seconds"
        return v, no, no
    import polars as pl

    if kind == "time" and (date_name is not None or time_format is not None):
        s = _date_and_time(df, date_name, name) if date_name is not None else df.get_column(name).cast(pl.String)
        return _parse_time_strings(s, time_format, path)
    s = df.get_column(name)
    dt = s.dtype
    if kind == "time":
        if dt == pl.String:
            return _parse_time_strings(s, None, path)
        if dt.is_temporal():
            if dt == pl.Date:
                s = s.cast(pl.Datetime("ns"))
            ns = s.dt.epoch("ns").to_numpy().astype(np.float64)
            ok = np.isfinite(ns)
            return ns / 1e9, ok, ~ok, "iso"
        if dt == pl.Float64 and s.null_count() == 0:
            v = s.to_numpy()
            if not v.flags.writeable or v.dtype != np.float64:
                v = v.astype(np.float64)  # a writable array, as below
            ok = np.isfinite(v)
            return v, ok, np.zeros(v.size, dtype=bool), "seconds"
        v = s.cast(pl.Float64, strict=False).to_numpy().astype(np.float64)
        ok = np.isfinite(v)
        return v, ok, s.is_null().to_numpy(), "seconds"
    if dt == pl.String:
        return _numeric(s)
    if dt == pl.Float64 and s.null_count() == 0:
        v = s.to_numpy()  # read-only view: the callers derive new arrays from it
        return v, np.zeros(v.size, dtype=bool), np.isnan(v)
    v = s.cast(pl.Float64, strict=False).to_numpy().astype(np.float64)
    isnull = s.is_null().to_numpy()
    return v, isnull, np.isnan(v) & ~isnull


def table_rows(df, lineno, tname, hname, unit, tally, *, date_name=None, time_format=None, path=None):
    """Typed, checked time and heading of the rows of one table (or chunk)."""
    tkw = dict(date_name=date_name, time_format=time_format, path=path)
    nrows = df.height
    h, empty, isnan = column_values(df, hname, "num")
    h = to_deg(h, unit)
    if tname is not None and not empty.any():
        # common case first: every heading in range (so not empty, NaN or inf) and every time
        # valid give reason 0 everywhere, as the general rules below would
        # min / max are NaN if a NaN is there, and the test fails as the elementwise one would
        if h.size and bool(np.min(h) >= -180.0) and bool(np.max(h) <= 360.0):
            t, tok, tempty, basis = column_values(df, tname, "time", **tkw)
            if bool(tok.all()):
                return t, h, np.ones(nrows, dtype=bool), basis
    reason = np.zeros(nrows, dtype=np.int8)
    reason[empty] = Code.EMPTY
    reason[(reason == 0) & isnan] = Code.NAN
    reason[(reason == 0) & ~np.isfinite(h) & ~np.isinf(h)] = Code.MALFORMED
    reason[(reason == 0) & ~((h >= -180.0) & (h <= 360.0))] = Code.OUT_OF_RANGE
    if tname is not None:
        t, tok, tempty, basis = column_values(df, tname, "time", **tkw)
        reason[(reason == 0) & tempty] = Code.MISSING_TIME
        reason[(reason == 0) & ~tok] = Code.BAD_TIME
    else:
        basis = "rate"
        t = None
    tally.add_codes(reason, lineno)
    return t, h, reason == 0, basis


def _stamp_form(basis: str) -> str:
    return {"iso": "iso8601", "seconds": "seconds", "rate": "rate"}.get(basis, basis)


def read_table_heading(path, *, format="csv", time_column=None, date_column=None, heading_column=None,
                       time_format=None, unit=None, start_time=None, rate=None, decimal=".") -> HeadingLog:
    """Read a CSV/TSV or Parquet heading log (see :func:`read_heading`).

    Tables as loggers export them: title, comment and blank lines above the header, spaces
    after separators, quoted fields, date and time in two columns (``date_column``, or a
    column named like date beside a time-of-day column), stamps in the logger forms of
    :mod:`headcheck.readers.stamps` (``time_format`` for an ambiguous day/month order). The
    log's ``source`` is the heading column, ``time_columns`` the date and time columns read.
    The headings' unit is the one the column's name states (``heading_rad``, ``Heading [rad]``),
    else ``unit``, else degrees (:func:`stated_unit`); the log's ``unit`` says which.
    """
    return read_table_headings(path, [heading_column], format=format, time_column=time_column,
                               date_column=date_column, time_format=time_format, unit=unit,
                               start_time=start_time, rate=rate, decimal=decimal)[0]


def read_table_headings(path, heading_columns, *, format="csv", time_column=None, date_column=None,
                        time_format=None, unit=None, start_time=None, rate=None, decimal=".") -> list:
    """Several heading channels of one table, read once: one :class:`HeadingLog` per entry of
    ``heading_columns`` (a name, an index, or None for the automatic choice)."""
    path = str(path)
    if unit is not None:
        unit_factor(unit)
    wanted, src = None, None
    if format == "csv":
        src = open_source(path)
        _, _, hdr, names0 = csv_head(src)
        if hdr:
            chosen = [choose_columns(names0, time_column, hc, path, date_column) for hc in heading_columns]
            tn = chosen[0][0]
            hns = [hn for _, hn in chosen]
            if tn is not None and all(hn is not None and hn != tn for hn in hns):
                wanted = tuple(dict.fromkeys((tn, *hns)))
    tab = read_table(path, format, wanted, decimal=decimal, src=src)
    return [_table_log(path, tab, format, time_column, date_column, hc, time_format, unit, start_time, rate)
            for hc in heading_columns]


def _table_log(path, tab: TableData, format, time_column, date_column, heading_column, time_format, unit,
               start_time, rate) -> HeadingLog:
    """The HeadingLog of one heading column of a table read by :func:`read_table`."""
    df, lineno, names = tab.df, tab.lineno, tab.names
    tname, hname = choose_columns(names, time_column, heading_column, path, date_column)
    if hname is None:
        raise InputError(path, f"no heading column (columns: {', '.join(map(str, names))}; give heading_column)")
    if hname == tname:
        raise InputError(path, f"time and heading are the same column {hname!r}")
    dname = pair_date_column(df, names, tname, date_column, path)
    if dname is not None and dname in (tname, hname):
        raise InputError(path, f"the date column {dname!r} is also the time or heading column")
    unit = stated_unit(path, hname, unit, "heading column")[0]
    tally = Tally()
    tally.merge(tab.tally)
    nrows = df.height
    t, h, keep, basis = table_rows(df, lineno, tname, hname, unit, tally, date_name=dname, time_format=time_format,
                                   path=path)
    if t is None:
        if not keep.any():
            raise InputError(path, f"no valid sample in column {hname!r} (rejected: {tally.result()[0] or 'none'})")
        t = _rate_times(path, np.arange(nrows, dtype=np.float64), start_time, rate)
    if bool(keep.all()):
        ln = lineno
    else:
        t, h, ln = t[keep], h[keep], lineno[keep]
    del keep
    # numeric stamps in another unit (epoch ms, datenum, ...), times of day dated (start_time's day)
    t, basis = in_seconds(t, basis, tname, path, None if start_time is None else _to_seconds(start_time, path))
    t, h = _repair_order(path, t, h, ln, tally)
    if t.size == 0:
        rej, _ = tally.result()
        raise InputError(path, f"no valid sample in column {hname!r} (rejected: {rej or 'none'})")
    rej, first = tally.result()
    return HeadingLog(path=path, t=np.ascontiguousarray(t, dtype=np.float64), heading=_wrap360(h),
                      format=format, source=str(hname), lines=int(tab.lines), rejected=rej,
                      first_bad=first, skipped=_clean_counts(tab.skipped), address=None, time_basis=basis,
                      **(tab.source.describe() if tab.source is not None else {}),
                      header_line=tab.header_line, stamp_form=_stamp_form(basis), unit=unit,
                      time_columns=tuple(str(c) for c in (dname, tname) if c is not None))
