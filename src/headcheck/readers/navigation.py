"""Navigation data beside the headings: position, speed, course, rate of turn, attitude.

Parsed (vectorised over the lines of one sentence type) from

``$--GGA``  UTC time, latitude, longitude (fix quality 0 = no fix: counted, not used)
``$--RMC``  UTC time, status (``V``: counted, not used), latitude, longitude, SOG (kn), COG (true), date
``$--VTG``  COG true (field 1), SOG in knots (field 5)
``$--ROT``  rate of turn in deg/min (negative: to port) -> deg/s, validity ``A``/``V``
            (``V``: counted as ``rot_invalid``, not used)
``$--ZDA``  UTC date and time
``$PASHR``  UTC time, roll, pitch, heading accuracy (deg), GPS quality flag

A :class:`NavigationSeries` holds one time base ``t`` (the union of the sentences' times,
rows with equal times merged) and one optional array per quantity, NaN at the times where that
quantity was not sent; a quantity no sentence carried is None. It is not used by the paper's
method: it is kept for heading metrics that need latitude, speed or rate of turn.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field

import numpy as np

from ..jsonout import clean

from ._bytes import _col, _days_from_civil, parse_decimal

__all__ = ["NavigationSeries", "NAV_TYPES", "QUANTITIES", "REASONS", "nav_type", "sentence_fields",
           "parse_navigation", "sentence_clock", "build_navigation", "NavParts"]

#: Quantities a NavigationSeries may carry, in order, with their units.
QUANTITIES: dict[str, str] = {
    "lat_deg": "deg", "lon_deg": "deg", "speed_kn": "kn", "course_deg": "deg", "rot_deg_s": "deg/s",
    "roll_deg": "deg", "pitch_deg": "deg", "heading_accuracy_deg": "deg", "quality": "flag",
}

#: Sentence types (address without talker, or full address for proprietary ones) parsed here.
NAV_TYPES = ("GGA", "RMC", "VTG", "ROT", "ZDA", "PASHR")


def nav_type(key: str) -> str | None:
    """Navigation sentence type of an address (``"INGGA"`` -> ``"GGA"``), else None."""
    if key == "PASHR":
        return "PASHR"
    if len(key) == 5 and key[2:] in NAV_TYPES and not key.startswith("P"):
        return key[2:]
    return None


@dataclass(frozen=True, repr=False)
class NavigationSeries:
    """Navigation quantities on one time base (float64 seconds, POSIX when the log is dated).

    Each quantity array has the length of ``t`` (NaN where its sentence was not sent at that
    time) or is None when no sentence carried it. ``sources`` names the sentence each quantity
    came from, ``lines`` counts the lines used per sentence address, ``rejected`` counts
    navigation lines not used, by reason (``rot_invalid``, ``rmc_invalid``, ``no_fix``,
    ``malformed``, ``bad_time``).
    """

    t: np.ndarray
    lat_deg: np.ndarray | None = None
    lon_deg: np.ndarray | None = None
    speed_kn: np.ndarray | None = None
    course_deg: np.ndarray | None = None
    rot_deg_s: np.ndarray | None = None
    roll_deg: np.ndarray | None = None
    pitch_deg: np.ndarray | None = None
    heading_accuracy_deg: np.ndarray | None = None
    quality: np.ndarray | None = None
    sources: dict = field(default_factory=dict)
    lines: dict = field(default_factory=dict)
    rejected: dict = field(default_factory=dict)
    path: str | None = None

    @property
    def n(self) -> int:
        return int(self.t.size)

    def present(self) -> list[str]:
        """Names of the quantities carried (not None)."""
        return [q for q in QUANTITIES if getattr(self, q) is not None]

    def to_dict(self) -> dict:
        """JSON-ready summary without the arrays: span, and per quantity count/min/max/unit."""
        n = self.n
        q = {}
        for name in self.present():
            v = getattr(self, name)
            fin = v[np.isfinite(v)]
            q[name] = {
                "unit": QUANTITIES[name], "n": int(fin.size), "source": self.sources.get(name),
                "min": float(fin.min()) if fin.size else None, "max": float(fin.max()) if fin.size else None,
            }
        return clean({
            "path": self.path,
            "n": n,
            "t_start": float(self.t[0]) if n else None,
            "t_end": float(self.t[-1]) if n else None,
            "quantities": q,
            "lines": {str(k): int(v) for k, v in sorted(self.lines.items())},
            "rejected": {str(k): int(v) for k, v in sorted(self.rejected.items()) if v},
        })

    def __repr__(self) -> str:
        name = os.path.basename(self.path) if self.path else "-"
        return f"NavigationSeries({name!r}, n={self.n}, {', '.join(self.present()) or 'empty'})"


# --------------------------------------------------------------------------- fields


def sentence_fields(buf: np.ndarray, d: np.ndarray, be: np.ndarray, k: int):
    """Bounds of fields 1..k of sentences ``buf[d:be]`` (``d`` at ``$``, ``be`` at ``*`` or the end).

    Returns ``(fs, fe, has)``, arrays of shape (n, k+1) (column 0 is the address); ``has`` is
    False where the sentence has fewer fields (the bounds are then empty).
    """
    d = np.asarray(d, dtype=np.int64)
    be = np.asarray(be, dtype=np.int64)
    n = d.size
    fs = np.zeros((n, k + 1), dtype=np.int64)
    fe = np.zeros((n, k + 1), dtype=np.int64)
    has = np.zeros((n, k + 1), dtype=bool)
    if n == 0:
        return fs, fe, has
    cpos = np.flatnonzero(buf == 44)
    ci = np.searchsorted(cpos, d)
    cend = np.searchsorted(cpos, be)
    ncomma = cend - ci
    top = max(cpos.size - 1, 0)
    for j in range(k + 1):
        hj = ncomma >= j
        if j == 0:
            s = d + 1
        else:
            s = cpos[np.minimum(ci + j - 1, top)] + 1 if cpos.size else d + 1
        nxt = ci + j
        e = np.where(nxt < cend, cpos[np.minimum(nxt, top)] if cpos.size else be, be)
        fs[:, j] = np.where(hj, s, d)
        fe[:, j] = np.where(hj, e, d)
        has[:, j] = hj
    return fs, fe, has


def _num(buf, fs, fe, j, width=16):
    v, ok = parse_decimal(buf, fs[:, j], fe[:, j], width=width)
    return v, ok


def _char(buf, fs, fe, j):
    L = fe[:, j] - fs[:, j]
    c = _col(buf, fs[:, j], 0, L)
    return np.where(L == 1, c, 0)


def _latlon(buf, fs, fe, j, pos, neg, maxdeg):
    """ddmm.mmmm / dddmm.mmmm and hemisphere letter -> signed degrees."""
    v, ok = _num(buf, fs, fe, j)
    hemi = _char(buf, fs, fe, j + 1)
    deg = np.floor(v / 100.0)
    mins = v - 100.0 * deg
    out = deg + mins / 60.0
    ok &= (hemi == pos) | (hemi == neg)
    ok &= (mins < 60.0) & (out <= maxdeg)
    out = np.where(hemi == neg, -out, out)
    out[~ok] = np.nan
    return out, ok


def _tod(buf, fs, fe, j):
    """hhmmss[.ss] -> seconds of the day (NaN where absent or bad)."""
    v, ok = _num(buf, fs, fe, j)
    L = fe[:, j] - fs[:, j]
    ok &= L >= 6
    if buf.size:
        dot = _col(buf, fs[:, j], 6, L)
        ok &= (L == 6) | (dot == 46)
    hh = np.floor(v / 10000.0)
    mm = np.floor(v / 100.0) - 100.0 * hh
    ss = v - 10000.0 * hh - 100.0 * mm
    ok &= (hh <= 23) & (mm <= 59) & (ss < 60.0)
    t = hh * 3600.0 + mm * 60.0 + ss
    t[~ok] = np.nan
    return t


def _days(y, m, d, ok):
    y = np.where(ok, y, 1970).astype(np.int64)
    m = np.where(ok, m, 1).astype(np.int64)
    d = np.where(ok, d, 1).astype(np.int64)
    ok = ok & (m >= 1) & (m <= 12) & (d >= 1) & (d <= 31)
    days = _days_from_civil(y, np.clip(m, 1, 12), np.clip(d, 1, 31)).astype(np.float64)
    days[~ok] = np.nan
    return days


def parse_navigation(kind: str, buf: np.ndarray, d: np.ndarray, be: np.ndarray) -> dict:
    """Parse the sentences of one navigation type (see :data:`NAV_TYPES`).

    ``d``/``be`` are the positions of each sentence's ``$`` and of its ``*`` (or end). Returns a
    dict of float64 arrays (one value per sentence): the quantities it carries, ``tod`` (UTC
    seconds of the day, NaN if the sentence has none), ``day`` (days since 1970-01-01 from RMC
    or ZDA, else NaN) and ``reason`` (int8: 0 used, else an index into :data:`REASONS`).
    """
    n = np.asarray(d).size
    out: dict = {}
    reason = np.zeros(n, dtype=np.int8)
    nan = np.full(n, np.nan)
    tod, day = nan.copy(), nan.copy()
    if kind == "GGA":
        fs, fe, has = sentence_fields(buf, d, be, 6)
        tod = _tod(buf, fs, fe, 1)
        lat, okl = _latlon(buf, fs, fe, 2, ord("N"), ord("S"), 90.0)
        lon, oko = _latlon(buf, fs, fe, 4, ord("E"), ord("W"), 180.0)
        q, okq = _num(buf, fs, fe, 6)
        reason[~(has[:, 6] & okq)] = 1
        reason[(reason == 0) & (q == 0)] = 3  # no fix
        reason[(reason == 0) & ~(okl & oko)] = 1
        out.update(lat_deg=lat, lon_deg=lon)
    elif kind == "RMC":
        fs, fe, has = sentence_fields(buf, d, be, 9)
        tod = _tod(buf, fs, fe, 1)
        st = _char(buf, fs, fe, 2)
        lat, okl = _latlon(buf, fs, fe, 3, ord("N"), ord("S"), 90.0)
        lon, oko = _latlon(buf, fs, fe, 5, ord("E"), ord("W"), 180.0)
        sog, oks = _num(buf, fs, fe, 7)
        cog, okc = _num(buf, fs, fe, 8)
        dv, okd = _num(buf, fs, fe, 9)
        okd &= (fe[:, 9] - fs[:, 9]) == 6
        dd = np.floor(dv / 10000.0)
        mo = np.floor(dv / 100.0) - 100.0 * dd
        yy = dv - 10000.0 * dd - 100.0 * mo
        day = _days(np.where(yy < 80, 2000 + yy, 1900 + yy), mo, dd, okd)
        reason[~has[:, 9]] = 1
        reason[(reason == 0) & (st == ord("V"))] = 4
        reason[(reason == 0) & ((st != ord("A")) | ~(okl & oko))] = 1
        sog[~oks] = np.nan
        cog[~okc | (cog < 0) | (cog > 360)] = np.nan
        out.update(lat_deg=lat, lon_deg=lon, speed_kn=sog, course_deg=cog)
    elif kind == "VTG":
        fs, fe, has = sentence_fields(buf, d, be, 6)
        cog, okc = _num(buf, fs, fe, 1)
        sog, oks = _num(buf, fs, fe, 5)
        unit_t = _char(buf, fs, fe, 2) == ord("T")
        unit_n = _char(buf, fs, fe, 6) == ord("N")
        reason[~(has[:, 6] & unit_t & unit_n)] = 1
        reason[(reason == 0) & ~(okc | oks)] = 1
        cog[~okc | (cog < 0) | (cog > 360)] = np.nan
        sog[~oks | (sog < 0)] = np.nan
        out.update(course_deg=cog, speed_kn=sog)
    elif kind == "ROT":
        fs, fe, has = sentence_fields(buf, d, be, 2)
        r, okr = _num(buf, fs, fe, 1)
        st = _char(buf, fs, fe, 2)
        reason[~(has[:, 2] & okr)] = 1
        reason[(reason == 0) & (st == ord("V"))] = 2
        reason[(reason == 0) & (st != ord("A"))] = 1
        out.update(rot_deg_s=r / 60.0)  # deg/min -> deg/s
    elif kind == "ZDA":
        fs, fe, has = sentence_fields(buf, d, be, 4)
        tod = _tod(buf, fs, fe, 1)
        dd, ok1 = _num(buf, fs, fe, 2)
        mo, ok2 = _num(buf, fs, fe, 3)
        yy, ok3 = _num(buf, fs, fe, 4)
        day = _days(yy, mo, dd, ok1 & ok2 & ok3 & (yy >= 1970))
        reason[~has[:, 4] | np.isnan(day) | np.isnan(tod)] = 1
    elif kind == "PASHR":
        fs, fe, has = sentence_fields(buf, d, be, 11)
        tod = _tod(buf, fs, fe, 1)
        roll, ok1 = _num(buf, fs, fe, 4)
        pitch, ok2 = _num(buf, fs, fe, 5)
        hacc, ok3 = _num(buf, fs, fe, 9)
        q, ok4 = _num(buf, fs, fe, 10)
        reason[~(has[:, 5] & ok1 & ok2)] = 1
        hacc[~ok3] = np.nan
        q[~ok4] = np.nan
        out.update(roll_deg=roll, pitch_deg=pitch, heading_accuracy_deg=hacc, quality=q)
    else:
        raise ValueError(f"not a navigation sentence type: {kind!r}")
    for k in list(out):
        v = out[k]
        v = v.astype(np.float64, copy=True)
        v[reason != 0] = np.nan
        out[k] = v
    out["tod"] = tod
    out["day"] = day
    out["reason"] = reason
    return out


#: Reason codes of :func:`parse_navigation` (index 0: used).
REASONS = ("ok", "malformed", "rot_invalid", "no_fix", "rmc_invalid", "bad_time")


def sentence_clock(ln: np.ndarray, tod: np.ndarray, day: np.ndarray, default_day: float | None = None):
    """Absolute UTC seconds of sentences that carry a time of day, dated by the sentences that
    carry a date (``$--ZDA``, ``$--RMC``) before them in the stream (else the first after
    them, else ``default_day``, days since 1970-01-01).

    A time of day earlier than its dating sentence's by more than 12 h is taken as the next day
    (midnight passed), later by more than 12 h as the previous day. ``ln`` orders the sentences
    (line numbers). Returns float64 seconds, NaN where no time of day or no date is known.
    """
    ln = np.asarray(ln, dtype=np.int64)
    order = np.argsort(ln, kind="stable")
    ln_o, tod_o, day_o = ln[order], tod[order], day[order]
    dated = np.flatnonzero(np.isfinite(day_o) & np.isfinite(tod_o))
    t = np.full(ln.size, np.nan)
    if dated.size:
        k = np.searchsorted(ln_o[dated], ln_o, side="right") - 1
        k = np.where(k < 0, 0, k)  # before the first dated sentence: the first one dates it
        ref = dated[k]
        base_day = day_o[ref]
        dt = tod_o - tod_o[ref]
        base_day = base_day + (dt < -43200) - (dt > 43200)
        t_o = base_day * 86400.0 + tod_o
    elif default_day is not None:
        t_o = float(default_day) * 86400.0 + tod_o
    else:
        return t
    t[order] = t_o
    return t


@dataclass
class NavParts:
    """Collects parsed navigation sentences over chunks (used by the NMEA reader)."""

    parts: list = field(default_factory=list)  # (key, kind, ln, t_stamp, parsed dict)

    def add(self, key: str, kind: str, ln: np.ndarray, t_stamp: np.ndarray, parsed: dict):
        self.parts.append((key, kind, np.asarray(ln, dtype=np.int64), np.asarray(t_stamp, dtype=np.float64), parsed))

    def clock_rows(self):
        """(ln, tod, day) of every collected sentence (for :func:`sentence_clock`)."""
        if not self.parts:
            z = np.zeros(0)
            return z.astype(np.int64), z, z
        return (np.concatenate([p[2] for p in self.parts]), np.concatenate([p[4]["tod"] for p in self.parts]),
                np.concatenate([p[4]["day"] for p in self.parts]))


def build_navigation(parts: NavParts, *, path=None, time_of=None) -> NavigationSeries | None:
    """Merge the collected sentences into one :class:`NavigationSeries` (None if none).

    ``time_of(key, ln, t_stamp, parsed) -> t`` gives each sentence's time (the logger stamp by
    default); rows with a NaN time are counted as ``bad_time``. Rows with equal times are
    merged (one row per time; a later sentence fills the quantities it carries).
    """
    if not parts.parts:
        return None
    ts, cols, lines, rejected, sources = [], {}, {}, {}, {}
    rows = []
    for key, kind, ln, t_stamp, parsed in parts.parts:
        t = t_stamp if time_of is None else time_of(key, ln, t_stamp, parsed)
        reason = parsed["reason"].copy()
        reason[(reason == 0) & ~np.isfinite(t)] = 5
        for code in np.unique(reason):
            if code:
                rejected[REASONS[code]] = rejected.get(REASONS[code], 0) + int(np.count_nonzero(reason == code))
        use = reason == 0
        lines[key] = lines.get(key, 0) + int(use.sum())
        if kind == "ZDA":
            continue
        rows.append((key, t[use], {q: v[use] for q, v in parsed.items() if q in QUANTITIES}))
        ts.append(t[use])
    if not ts or not any(x.size for x in ts):
        return NavigationSeries(t=np.zeros(0), lines=lines, rejected=rejected, path=None if path is None else str(path))
    tu = np.unique(np.concatenate(ts))
    for key, t, qs in rows:
        idx = np.searchsorted(tu, t)
        for q, v in qs.items():
            if q not in cols:
                cols[q] = np.full(tu.size, np.nan)
            fin = np.isfinite(v)
            cols[q][idx[fin]] = v[fin]
            if fin.any():
                sources.setdefault(q, key)
    return NavigationSeries(t=tu, sources=sources, lines=lines, rejected=rejected,
                            path=None if path is None else str(path), **cols)
