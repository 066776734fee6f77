"""Ready difference series x = tested - reference (CSV/TSV or Parquet)."""

from __future__ import annotations

import os
import re
from dataclasses import dataclass, field

import numpy as np

from ..angles import to_deg, unit_factor, wrap180
from ..errors import InputError
from ._source import TRANSFORMS, detect_format
from ._tally import Code, _check_repair, _clean_counts, _order_repair
from .stamps import in_seconds
from .table import TIME_NAMES, column_values, pick_column, read_table, stated_unit, unit_from_name

__all__ = ["DifferenceLog", "read_difference"]

_DIFF_NAMES = ("x", "diff", "difference", "dx", "delta", "dpsi", "dheading")
#: Units a difference column may state in its name (``x_arcmin``) or in a ``# unit:`` comment.
UNITS = ("deg", "arcmin", "arcsec", "rad", "mrad")
_UNIT_COMMENT = re.compile(r"^\s*#\s*units?\s*[:=]\s*([A-Za-z]+)\s*$")


@dataclass(frozen=True, repr=False)
class DifferenceLog:
    """A ready difference series x (degrees, wrapped to (-180, 180]), with or without time.

    ``unit`` is the unit of the values in the file (converted to degrees in ``x``), and
    ``unit_source`` says where it came from: "file" (a column-name suffix such as
    ``x_arcmin`` or a ``# unit: arcmin`` comment line), "user" (the ``unit`` argument) or
    "default" (degrees). Accounting: ``x.size + sum(rejected) + sum(skipped) == lines``.
    """

    path: str
    t: np.ndarray | None
    x: np.ndarray
    lines: int
    rejected: dict = field(default_factory=dict)
    first_bad: dict = field(default_factory=dict)
    column: str | None = None
    unit: str = "deg"
    unit_source: str = "default"
    skipped: dict = field(default_factory=dict)
    time_column: str | None = None
    compression: str | None = None
    encoding: str | None = None
    line_endings: str | None = None

    def to_dict(self) -> dict:
        d = {
            "path": self.path,
            "column": self.column,
            "lines": int(self.lines),
            "n": int(self.x.size),
            "used": int(self.x.size),
            "has_time": self.t is not None,
            "time_column": self.time_column,
            "unit": self.unit,
            "unit_source": self.unit_source,
            "rejected": dict(self.rejected),
            "first_bad": {k: list(v) for k, v in self.first_bad.items()},
            "skipped": dict(self.skipped),
        }
        for k in TRANSFORMS:
            if getattr(self, k) is not None:
                d[k] = getattr(self, k)
        return d

    def __repr__(self) -> str:
        return (f"DifferenceLog({os.path.basename(self.path)!r}, n={self.x.size}, lines={self.lines}, "
                f"unit={self.unit} ({self.unit_source}))")


def _wrap180_exact(x):
    """wrap180, leaving values already in (-180, 180] bit for bit (a round trip is exact)."""
    x = np.asarray(x, dtype=np.float64)
    inside = (x > -180.0) & (x <= 180.0)
    return x.copy() if inside.all() else np.where(inside, x, wrap180(x))


def _base_name(name: str) -> str:
    return unit_from_name(name)[0]


def _comment_unit(src, path) -> str | None:
    """The unit of a ``# unit: arcmin`` comment line above the table, else None."""
    if src is None:
        return None
    for ln in src.head.decode("utf-8", "replace").split("\n")[:200]:
        m = _UNIT_COMMENT.match(ln.rstrip("\r"))
        if m:
            u = m.group(1).lower()
            if u not in UNITS:
                raise InputError(path, f"unknown unit {m.group(1)!r} in the unit comment (use {', '.join(UNITS)})")
            return u
        if ln.strip() and not ln.lstrip().startswith("#"):
            return None
    return None


def _choose_unit(path, xname, src, unit):
    """(unit, unit_source): the file's statement (the column's name, else a ``# unit:``
    comment), else the caller's, else degrees."""
    if unit_from_name(xname)[1] is None:
        stated = _comment_unit(src, path)
        if stated is not None:
            if unit is not None and unit != stated:
                raise InputError(path, f"the '# unit:' comment states unit {stated}, but unit={unit!r} was given")
            return stated, "file"
    return stated_unit(path, xname, unit)


def read_difference(path, *, column=None, time_column=None, unit=None, format="auto", decimal=".") -> DifferenceLog:
    """Read a ready difference series x = tested - reference (CSV/TSV or Parquet).

    One column (x only) or several (a time column, found by name or index, and x). The unit
    of x is read from the column name's suffix (``x_arcmin``; also ``_deg _arcsec _rad
    _mrad``) or a ``# unit: arcmin`` comment line above the header, else ``unit`` (the
    caller's), else degrees; a caller's unit that contradicts the file is refused. x is
    converted to degrees and wrapped to (-180, 180].
    """
    path = str(path)
    if unit is not None:
        unit_factor(unit)
    fmt = detect_format(path) if format == "auto" else format
    if fmt == "nmea":
        raise InputError(path, "a difference series must be CSV or Parquet, not NMEA")
    tab = read_table(path, fmt, None, decimal=decimal)
    df, lineno, names = tab.df, tab.lineno, tab.names
    nrows = df.height
    if len(names) == 1:
        tname = None if time_column is None else pick_column(names, time_column, TIME_NAMES, None, path, "time")
    else:
        tname = pick_column(names, time_column, TIME_NAMES, 0, path, "time")
    others = [n for n in names if n != tname]
    if column is None:
        low = [_base_name(n).lower() for n in others]
        xname = next((others[low.index(c)] for c in _DIFF_NAMES if c in low), others[-1] if others else None)
    else:
        xname = pick_column(names, column, _DIFF_NAMES, None, path, "difference")
    if xname is None or xname == tname:
        raise InputError(path, "no difference column")
    unit, unit_source = _choose_unit(path, xname, tab.source, unit)
    x, empty, isnan = column_values(df, xname, "num")
    x = to_deg(x, unit)
    reason = np.zeros(nrows, dtype=np.int8)
    reason[empty] = Code.EMPTY
    reason[(reason == 0) & isnan] = Code.NAN
    reason[(reason == 0) & ~np.isfinite(x) & ~np.isinf(x)] = Code.MALFORMED
    reason[(reason == 0) & np.isinf(x)] = Code.OUT_OF_RANGE
    t = None
    if tname is not None:
        t, tok, _, basis = column_values(df, tname, "time")
        reason[(reason == 0) & ~tok] = Code.BAD_TIME
    tally = tab.tally
    tally.add_codes(reason, lineno)
    keep = reason == 0
    x = x[keep]
    if t is not None:
        # numeric stamps in another unit (epoch ms, datenum, ...); times of day dated 1970-01-01
        # (only the steps matter here)
        t, _ = in_seconds(t[keep], basis, tname, path)
        k2, _ = _order_repair(t, lineno[keep], tally)
        _check_repair(path, t.size, int((~k2).sum()), tally)
        t, x = t[k2], x[k2]
    if x.size == 0:
        rej, _ = tally.result()
        raise InputError(path, f"no valid sample in column {xname!r} (rejected: {rej or 'none'})")
    rej, first = tally.result()
    return DifferenceLog(path=path, t=t, x=_wrap180_exact(x), lines=int(tab.lines),
                         rejected=rej, first_bad=first, column=str(xname), unit=unit, unit_source=unit_source,
                         skipped=_clean_counts(tab.skipped), time_column=None if tname is None else str(tname),
                         **(tab.source.describe() if tab.source is not None else {}))
