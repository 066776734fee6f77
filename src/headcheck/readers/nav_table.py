"""Navigation columns of a CSV/TSV log (latitude, longitude, speed, course, rate of turn,
roll, pitch) as a :class:`~headcheck.readers.navigation.NavigationSeries`."""

from __future__ import annotations

import numpy as np

from ..errors import InputError
from ._tally import Reason, _clean_counts, _order_repair
from .navigation import NavigationSeries
from .stamps import in_seconds
from .table import TIME_NAMES, column_values, pair_date_column, pick_column, read_table

__all__ = ["read_navigation_table"]

#: Quantity -> (valid range, keyword naming its column).
_QUANTITIES = {
    "lat_deg": ((-90.0, 90.0), "lat_column"),
    "lon_deg": ((-180.0, 360.0), "lon_column"),
    "speed_kn": ((0.0, 200.0), "speed_column"),
    "course_deg": ((-360.0, 360.0), "course_column"),
    "rot_deg_s": ((-1e4, 1e4), "rot_column"),
    "roll_deg": ((-180.0, 180.0), "roll_column"),
    "pitch_deg": ((-180.0, 180.0), "pitch_column"),
}


def _rot_per_second(name: str) -> float:
    """Factor to deg/s of a rate-of-turn column: deg/min (the NMEA ROT unit) unless the name
    says per second (``rot_deg_s``, ``rot_dps``)."""
    low = str(name).lower()
    return 1.0 if low.endswith(("_s", "_dps", "deg_s", "/s")) else 1.0 / 60.0


def read_navigation_table(path, *, time_column, date_column=None, lat_column=None, lon_column=None,
                          speed_column=None, course_column=None, rot_column=None, roll_column=None,
                          pitch_column=None, time_format=None, decimal=".", format="csv") -> NavigationSeries:
    """Read navigation columns of a CSV/TSV (or Parquet) table.

    Latitude and longitude in decimal degrees, speed over ground in knots, course in degrees,
    rate of turn in deg/min (converted to deg/s; a name ending ``_s`` or ``_dps`` is already
    deg/s), roll and pitch in degrees. A quantity whose column is not named is None. Values
    empty, unparsable or out of range are NaN and counted per quantity in ``rejected``
    (``lat_deg:empty``...); rows with a bad time are dropped (``bad_time``), as are rows that go
    back in time or repeat a time (``backward_time``, ``duplicate_time``).
    ``lines`` is ``{"table": rows used}``.
    """
    path = str(path)
    cols = dict(lat_column=lat_column, lon_column=lon_column, speed_column=speed_column,
                course_column=course_column, rot_column=rot_column, roll_column=roll_column,
                pitch_column=pitch_column)
    if all(v is None for v in cols.values()):
        raise InputError(path, "no navigation column named (lat_column, lon_column, speed_column, ...)")
    tab = read_table(path, format, None, decimal=decimal)
    df, lineno, names = tab.df, tab.lineno, tab.names
    tname = pick_column(names, time_column, TIME_NAMES, None, path, "time")
    if tname is None:
        raise InputError(path, "navigation table needs a time column")
    dname = pair_date_column(df, names, tname, date_column, path)
    t, tok, tempty, basis = column_values(df, tname, "time", date_name=dname, time_format=time_format, path=path)
    tally = tab.tally
    tally.add(Reason.MISSING_TIME, lineno[tempty])
    tally.add(Reason.BAD_TIME, lineno[~tok & ~tempty])
    keep = tok.copy()
    order = np.flatnonzero(keep)
    # numeric stamps in another unit (epoch ms, datenum, ...), times of day dated 1970-01-01; then
    # the readers' time-order rule: repeated and backward times dropped (counted)
    t, _ = in_seconds(t[order], basis, tname, path)
    good, _ = _order_repair(t, np.asarray(lineno[keep]), tally)
    rows = order[good]
    if rows.size == 0:
        raise InputError(path, f"no row with a valid time in column {tname!r} (rejected: {tally.result()[0] or 'none'})")
    out, sources, rejected = {}, {}, {}
    for q, ((lo, hi), kw) in _QUANTITIES.items():
        if cols[kw] is None:
            continue
        name = pick_column(names, cols[kw], (), None, path, kw.replace("_column", ""))
        v, empty, isnan = column_values(df, name, "num")
        v = np.asarray(v, dtype=np.float64)[rows]
        empty, isnan = empty[rows], isnan[rows]
        bad = ~np.isfinite(v) & ~empty & ~isnan
        oor = np.isfinite(v) & ~((v >= lo) & (v <= hi))
        for reason, m in ((Reason.EMPTY, empty), (Reason.NAN, isnan), (Reason.MALFORMED, bad),
                          (Reason.OUT_OF_RANGE, oor)):
            if m.any():
                rejected[f"{q}:{reason}"] = rejected.get(f"{q}:{reason}", 0) + int(m.sum())
        v = np.where(oor | ~np.isfinite(v), np.nan, v)
        if q == "rot_deg_s":
            v = v * _rot_per_second(name)
        out[q] = v
        sources[q] = str(name)
    rej, _ = tally.result()
    rejected.update(rej)
    return NavigationSeries(t=np.ascontiguousarray(t[good]), sources=sources, lines={"table": int(rows.size)},
                            rejected=_clean_counts(rejected), path=path, **out)
