"""JSON records as heading tables: JSON Lines (one object per line) or one array of objects,
as data loggers write them (openrvdas: ``{"timestamp": 1544054400.1, "fields": {"HeadingTrue":
123.4}}``). Nested objects become dotted column names (``fields.HeadingTrue``); columns that are
lists, or strings that are neither numbers nor time stamps, are left out; then the columns are
chosen and read as for CSV (:mod:`.table`).

Every line is counted: a line that is not a JSON object is rejected (``malformed``), a blank
line skipped (``blank``). An array's elements are numbered as records (its "lines").
"""

from __future__ import annotations

import json

import numpy as np

from ..errors import InputError
from ._tally import LineRange, Reason, Tally

__all__ = ["read_json_frame"]


def _flatten(df):
    """Struct columns unnested to dotted names, list and binary columns dropped."""
    import polars as pl

    while True:
        cols, nested = [], False
        for name, dtype in df.schema.items():
            if isinstance(dtype, pl.Struct):
                nested = True
                cols += [pl.col(name).struct.field(f.name).alias(f"{name}.{f.name}") for f in dtype.fields]
            elif not isinstance(dtype, (pl.List, pl.Array, pl.Binary, pl.Object)):
                cols.append(pl.col(name))
        df = df.select(cols)
        if not nested:
            return df


def _usable(df):
    """The columns a heading table can use: numbers, and strings that are numbers or stamps."""
    import polars as pl

    from .table import is_number, looks_iso

    keep = []
    for name, dtype in df.schema.items():
        if dtype == pl.String:
            first = df.get_column(name).drop_nulls().head(1).to_list()
            if not first or not (is_number(first[0]) or looks_iso(first[0]) or ":" in first[0]):
                continue
        elif not (dtype.is_numeric() or dtype.is_temporal()):
            continue
        keep.append(name)
    return df.select(keep)


def _records_by_line(data: bytes, path, tally: Tally, skipped: dict):
    """(records, their line numbers) of JSON Lines, each line parsed alone (the slow path, for
    files with a bad line or records polars cannot type together)."""
    recs, lines = [], []
    blank = 0
    for i, ln in enumerate(data.split(b"\n"), start=1):
        s = ln.strip()
        if not s:
            blank += 1
            continue
        try:
            obj = json.loads(s)
        except ValueError:
            obj = None
        if not isinstance(obj, dict):
            tally.add(Reason.MALFORMED, np.array([i]))
            continue
        recs.append(obj)
        lines.append(i)
    if data.endswith(b"\n"):
        blank -= 1  # (the split's empty piece after the last newline is no line)
    if blank > 0:
        skipped[Reason.BLANK] = skipped.get(Reason.BLANK, 0) + blank
    return recs, np.asarray(lines, dtype=np.int64)


def read_json_frame(path, src):
    """``(df, lineno, lines, names, tally, skipped)`` of a JSON records log (see the module
    notes): the flattened, usable columns as a polars DataFrame, each row's line (or record)
    number, the lines counted, and the rejected and skipped lines."""
    import polars as pl

    data = src.read().tobytes()
    tally, skipped = Tally(), {}
    body = data.lstrip()
    if body.startswith(b"["):
        try:
            recs = json.loads(data)
        except ValueError as exc:
            raise InputError(path, f"not a valid JSON array: {exc}") from None
        if not isinstance(recs, list):
            raise InputError(path, "a JSON log is an array of objects or one object per line")
        bad = [i for i, r in enumerate(recs, start=1) if not isinstance(r, dict)]
        if bad:
            tally.add(Reason.MALFORMED, np.asarray(bad, dtype=np.int64))
        lineno = np.asarray([i for i, r in enumerate(recs, start=1) if isinstance(r, dict)], dtype=np.int64)
        recs = [r for r in recs if isinstance(r, dict)]
        nlines = len(bad) + lineno.size
        df = None
    else:
        lines = data.count(b"\n") + (0 if data.endswith(b"\n") else 1)
        df = None
        if not (data.startswith((b"\n", b"\r\n")) or b"\n\n" in data or b"\n\r\n" in data):
            # (no blank line: the rows are the lines, if polars reads them all)
            try:
                df = pl.read_ndjson(data, infer_schema_length=None)
            except BaseException as exc:  # noqa: BLE001 - a bad line or mixed types: parsed line by line
                if isinstance(exc, (KeyboardInterrupt, SystemExit, MemoryError)):
                    raise
                df = None
        if df is not None and df.height == lines:
            lineno, nlines = LineRange(1, lines), lines
        else:
            recs, lineno = _records_by_line(data, path, tally, skipped)
            nlines = lines
            df = None
    if df is None:
        if not recs:
            raise InputError(path, f"no JSON record (rejected: {tally.result()[0] or 'none'})")
        try:
            df = pl.from_dicts(recs, infer_schema_length=None)
        except BaseException as exc:  # noqa: BLE001 - records of clashing types
            if isinstance(exc, (KeyboardInterrupt, SystemExit, MemoryError)):
                raise
            raise InputError(path, f"JSON records of clashing types: {str(exc).splitlines()[0]}") from None
    df = _usable(_flatten(df))
    if df.width == 0:
        raise InputError(path, "the JSON records hold no number or time stamp")
    return df, lineno, nlines, list(df.columns), tally, skipped
