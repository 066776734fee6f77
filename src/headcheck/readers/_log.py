"""The heading log a reader returns (:class:`HeadingLog`)."""

from __future__ import annotations

import os
from dataclasses import dataclass, field

import numpy as np

from ..jsonout import clean
from ..stats.steps import median_step
from ._source import TRANSFORMS

#: Optional navigation series of :class:`readers.navigation.NavigationSeries` (by name).
_NAV_SERIES = ("lat_deg", "lon_deg", "speed_kn", "course_deg", "rot_deg_s", "roll_deg", "pitch_deg")


@dataclass(frozen=True, repr=False)
class HeadingLog:
    """A heading channel as read from a file.

    ``t`` is float64 seconds (POSIX epoch seconds when the file has absolute stamps);
    ``heading`` is float64 degrees in [0, 360).

    Accounting: ``n + sum(rejected.values()) + sum(skipped.values()) == lines``. For a table,
    ``lines`` counts the lines after the header (``header_line``, 1-based; the title, comment
    and blank lines above it are not counted). ``compression`` ("gzip", "bz2", "xz"),
    ``encoding`` ("utf-8-sig", "utf-16-le", "utf-16-be") and ``line_endings`` ("CR": lines
    ended by a carriage return alone) say what was undone to read the file (None: plain).
    ``talker`` (NMEA, e.g. "HE"; None for proprietary sentences) and ``stamp_form`` (the
    logger stamp form; ``epoch_ms``, ``datenum``, ... for numeric stamps read in another unit
    than seconds, ``time-of-day`` for stamps without a date) describe the source; ``navigation`` holds optional
    navigation series read beside the heading (:class:`readers.navigation.NavigationSeries`).
    """

    path: str
    t: np.ndarray
    heading: np.ndarray
    format: str
    source: str
    lines: int
    rejected: dict = field(default_factory=dict)
    first_bad: dict = field(default_factory=dict)
    skipped: dict = field(default_factory=dict)
    address: str | None = None
    time_basis: str = "unknown"  # "iso" | "epoch" | "seconds" | "rate"
    compression: str | None = None
    encoding: str | None = None
    line_endings: str | None = None
    header_line: int | None = None
    talker: str | None = None
    stamp_form: str | None = None
    navigation: object | None = None
    time_columns: tuple = ()
    unit: str = "deg"  # the unit the headings were read in (``heading`` is in degrees)

    @property
    def used(self) -> int:
        """Samples kept (``n``)."""
        return int(self.t.size)

    def talker_id(self) -> str | None:
        """The NMEA talker: ``talker`` if set, else the first two letters of a non-proprietary
        address (``HEHDT`` -> ``HE``), else None."""
        if self.talker:
            return self.talker
        a = self.address or ""
        return a[:2] if len(a) == 5 and not a.startswith("P") else None

    @property
    def n(self) -> int:
        return int(self.t.size)

    def median_period(self) -> float:
        """Median sampling period in seconds (NaN with fewer than 2 samples)."""
        return median_step(self.t)

    def to_dict(self) -> dict:
        """JSON-ready summary, without the arrays."""
        n = self.n
        d = {
            "path": self.path,
            "format": self.format,
            "source": self.source,
            "address": self.address,
            "time_basis": self.time_basis,
            "lines": int(self.lines),
            "n": n,
            "t_start": float(self.t[0]) if n else None,
            "t_end": float(self.t[-1]) if n else None,
            "median_period_s": clean(self.median_period()),
            "rejected": dict(self.rejected),
            "first_bad": {k: list(v) for k, v in self.first_bad.items()},
            "skipped": dict(self.skipped),
            "used": n,
            "talker": self.talker_id(),
            "stamp_form": self.stamp_form,
            "unit": self.unit,
        }
        if self.time_columns:
            d["time_columns"] = list(self.time_columns)
        for k in (*TRANSFORMS, "header_line"):
            if getattr(self, k) is not None:
                d[k] = getattr(self, k)
        if self.navigation is not None:
            nav = self.navigation
            d["navigation"] = (list(nav.present()) if hasattr(nav, "present")
                               else [k for k in _NAV_SERIES if getattr(nav, k, None) is not None])
        return d

    def __repr__(self) -> str:
        return (
            f"HeadingLog({os.path.basename(self.path)!r}, {self.format}/{self.source}, n={self.n}, "
            f"lines={self.lines}, rejected={sum(self.rejected.values())}, "
            f"skipped={sum(self.skipped.values())})"
        )
