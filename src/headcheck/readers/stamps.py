"""Logger time stamps: the forms shipboard loggers write, detected once per file and parsed
vectorised over a byte buffer of lines.

A logger line is ``[label] stamp [label] $sentence``: the stamp is the run of tokens that
begin with a digit (or ``+``/``-``), the label words (``GYRO``, ``NAV ... SEAPATH``) are the
tokens that begin with a letter, on either side of it. :func:`stamp_bounds` finds the stamp in
each line's prefix; :func:`detect_stamp_form` names its form from one sample; the
:class:`StampForm` parses every line of that form.

Forms (``StampForm.name``):

``iso8601``
    ``2024-05-28T20:00:00.063000Z``, ``2024-05-28 20:00:00.063``, ``2024-05-28 20:00:00``,
    with or without zone (``Z``, ``+hh:mm``, ``+hhmm``; no zone is UTC).
``ymd-slash``
    ``2024/05/28 20:00:00.573`` (``T`` also accepted between date and time; optional ``Z``).
``epoch``
    decimal POSIX seconds ``1717200000.063``.
``doy``
    day of year: ``2018+340:00:00:01.234``, ``2018:340:00:00:01.234``, or ``340:00:00:01.234``
    with the year given as an option.
``time-of-day``
    ``20:00:00.063`` without a date: seconds of the day, dated by :class:`TimeOfDay` (the
    ``start_time`` option's day, else 1970-01-01; each midnight passed adds a day).
``format:<codes>``
    an explicit ``time_format`` with strptime codes ``%Y %y %m %d %j %H %M %S %f %z %%`` (fixed
    widths: 4, 2, 2, 2, 3, 2, 2, 2; ``%f`` 1-9 digits and ``%z`` must come last), e.g.
    ``format:%d/%m/%Y %H:%M:%S``. A fraction ``.ddd`` after a final ``%S`` is accepted.

A day-first or month-first date (``05/06/2024``) is ambiguous and refused unless a
``time_format`` says which it is.

Examples
--------
>>> import numpy as np
>>> f = detect_stamp_form("2018+340:00:00:01.250")
>>> f.name
'doy'
>>> b = np.frombuffer(b"2018+340:00:00:01.250", dtype=np.uint8)
>>> t, ok = f.parse(b, np.array([0]), np.array([b.size]))
>>> float(t[0]), bool(ok[0])
(1544054401.25, True)
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

import numpy as np

from ..errors import InputError

from ._bytes import _col, _days_from_civil, _POW10, parse_decimal, parse_iso

__all__ = ["StampForm", "detect_stamp_form", "stamp_bounds", "split_prefix", "parse_stamp_text",
           "civil_seconds", "fixed_stamp_layout", "MAX_PREFIX", "TimeUnit", "numeric_time_unit", "in_seconds",
           "TimeOfDay"]

#: Longest line prefix (bytes before ``$``) searched for a stamp.
MAX_PREFIX = 96

#: Bytes that separate the tokens of a line prefix (a serial terminal's ``[stamp]`` brackets too).
STAMP_SEPARATORS = b" \t,;\r\x00[]"
_SEP = np.zeros(256, dtype=bool)
for _c in STAMP_SEPARATORS:
    _SEP[_c] = True
_TOKEN = re.compile(b"[^" + re.escape(STAMP_SEPARATORS) + b"]+")
_LEAD = np.zeros(256, dtype=bool)
for _c in b"0123456789+-":
    _LEAD[_c] = True

_MDAYS = np.array([0, 31, 29, 31, 30, 31, 30, 31, 31, 30, 31, 30, 31])

# one compiled item: (kind, offset, width, allowed bytes for a literal)
_WIDTH = {"Y": 4, "y": 2, "m": 2, "d": 2, "j": 3, "H": 2, "M": 2, "S": 2}
_DATE_CODES = frozenset("Yymdj")


@dataclass(frozen=True, repr=False)
class StampForm:
    """One stamp form; :meth:`parse` turns byte ranges into POSIX seconds.

    ``name`` is the short form name reported in the source description; ``year`` is the
    year of day-of-year stamps that carry none.
    """

    name: str
    items: tuple = ()
    frac: str = "none"  # "none" | "optional" (after a final %S) | "required" (%f)
    zone: bool = False
    year: int | None = None

    def parse(self, buf: np.ndarray, s: np.ndarray, e: np.ndarray):
        """``(t, ok)`` for the stamps ``buf[s:e]``: float64 POSIX seconds, NaN where not ok."""
        s = np.asarray(s, dtype=np.int64)
        e = np.asarray(e, dtype=np.int64)
        if self.name in ("iso8601", "epoch"):
            return _parse_iso_or_epoch(buf, s, e)
        return _parse_items(buf, s, e, self)

    @property
    def time_of_day(self) -> bool:
        """True for a form without a date (``hh:mm:ss``): :meth:`parse` gives seconds of the day,
        which :class:`TimeOfDay` dates."""
        return self.name not in ("iso8601", "epoch") and not any(k in _DATE_CODES for k, *_ in self.items)

    def __repr__(self) -> str:
        return f"StampForm({self.name!r})" if self.year is None else f"StampForm({self.name!r}, year={self.year})"


def _parse_iso_or_epoch(buf, s, e):
    """ISO 8601 where the stamp has the ISO shape, decimal seconds elsewhere (one pass each)."""
    n = s.size
    t = np.full(n, np.nan)
    ok = np.zeros(n, dtype=bool)
    if n == 0:
        return t, ok
    cand = ((e - s) >= 19) & (buf.take(s + 4, mode="clip") == 45) & (buf.take(s + 13, mode="clip") == 58)
    if cand.any():
        ti, oi = parse_iso(buf, s, e) if cand.all() else parse_iso(buf, s[cand], e[cand])
        t[cand] = ti
        ok[cand] = oi
    rest = ~ok
    if rest.any():
        tn, on = parse_decimal(buf, s[rest], e[rest], width=24)
        t[rest] = tn
        ok[rest] = on
    return t, ok


def _compile(fmt: str, path=None) -> tuple[tuple, str, bool]:
    """strptime-like codes -> fixed-offset items, fraction mode, zone flag."""
    items = []
    off = 0
    frac = "none"
    zone = False
    i = 0
    seen = set()
    while i < len(fmt):
        ch = fmt[i]
        if frac == "required" or zone:
            if ch == "%" and fmt[i + 1: i + 2] == "z" and not zone:
                zone = True
                i += 2
                continue
            raise InputError(path or "<time_format>", f"time_format {fmt!r}: %f and %z must come last")
        if ch == "%":
            code = fmt[i + 1: i + 2]
            i += 2
            if code == "%":
                items.append(("lit", off, 1, b"%"))
                off += 1
            elif code in _WIDTH:
                items.append((code, off, _WIDTH[code], b""))
                off += _WIDTH[code]
                seen.add(code)
            elif code == "f":
                frac = "required"
            elif code == "z":
                zone = True
            else:
                raise InputError(path or "<time_format>",
                                 f"time_format {fmt!r}: unsupported code %{code} (use %Y %y %m %d %j %H %M %S %f %z)")
        else:
            b = ch.encode("latin-1", errors="replace")
            items.append(("lit", off, 1, b" T" if ch in " T" else b))
            off += 1
            i += 1
    has_date = ("Y" in seen or "y" in seen) and (("m" in seen and "d" in seen) or "j" in seen)
    no_date = not (seen & _DATE_CODES)  # a time of day (dated by the reader: start_time)
    if not ("H" in seen and "M" in seen) or not (has_date or "j" in seen or no_date):
        raise InputError(path or "<time_format>",
                         f"time_format {fmt!r} needs %H %M and a whole date (%Y/%y with %m %d, or %j) "
                         "or none (a time of day)")
    if frac == "none" and items and items[-1][0] == "S":
        frac = "optional"
    return tuple(items), frac, zone


def _form_from_format(fmt: str, name: str, year=None, path=None) -> StampForm:
    items, frac, zone = _compile(fmt, path)
    if name.startswith("format:") and not any(k in _DATE_CODES for k, *_ in items):
        name = "time-of-day:" + fmt
    return StampForm(name=name, items=items, frac=frac, zone=zone, year=year)


def _parse_items(buf, s, e, form: StampForm):
    """Fixed-offset fields, then an optional/required fraction and an optional zone."""
    n = s.size
    L = e - s
    ok = np.ones(n, dtype=bool)
    vals = {}
    end = 0
    for kind, off, width, allowed in form.items:
        end = off + width
        if kind == "lit":
            c = _col(buf, s, off, L)
            g = np.zeros(n, dtype=bool)
            for ch in allowed:
                g |= c == ch
            ok &= g
            continue
        v = np.zeros(n, dtype=np.int64)
        for j in range(off, off + width):
            c = _col(buf, s, j, L).astype(np.int64)
            ok &= (c >= 48) & (c <= 57)
            v = v * 10 + (c - 48)
        vals[kind] = v
    pos = np.full(n, end, dtype=np.int64)
    frac_m = np.zeros(n, dtype=np.int64)
    nf = np.zeros(n, dtype=np.int64)
    if form.frac != "none":
        if form.frac == "optional":
            has = (_col(buf, s, end, L) == 46) & (L > end)
            pos = pos + has
        else:
            has = np.ones(n, dtype=bool)
        going = has.copy()
        maxL = int(L.max()) if n else 0
        for k in range(0, max(0, min(12, maxL - end))):
            c = buf.take(s + pos + k, mode="clip") if buf.size else np.zeros(n, np.uint8)
            dig = going & (c >= 48) & (c <= 57) & (pos + k < L)
            frac_m = np.where(dig, frac_m * 10 + (c.astype(np.int64) - 48), frac_m)
            nf += dig
            going &= dig
        ok &= ~has | (nf >= 1)
        pos = pos + nf
    tz = np.zeros(n, dtype=np.int64)
    tl = L - pos
    if form.zone or form.name == "ymd-slash":
        ct = buf.take(s + pos, mode="clip") if buf.size else np.zeros(n, np.uint8)
        is_z = (tl == 1) & (ct == ord("Z"))
        is_off = np.zeros(n, dtype=bool)
        if form.zone:
            sign = (ct == ord("+")) | (ct == ord("-"))
            is_off = sign & ((tl == 6) | (tl == 5))
            if is_off.any():
                def dg(k):
                    c = buf.take(s + pos + k, mode="clip").astype(np.int64)
                    return c - 48, (c >= 48) & (c <= 57)

                h1, g1 = dg(1)
                h2, g2 = dg(2)
                colon = buf.take(s + pos + 3, mode="clip") == ord(":")
                jm = np.where(tl == 6, 4, 3)
                m1, g3 = dg(jm)
                m2, g4 = dg(jm + 1)
                is_off &= g1 & g2 & g3 & g4 & np.where(tl == 6, colon, True)
                off = (h1 * 10 + h2) * 3600 + (m1 * 10 + m2) * 60
                tz = np.where(is_off, np.where(ct == ord("-"), -off, off), 0)
        ok &= (tl == 0) | is_z | is_off
    else:
        ok &= tl == 0
    return civil_seconds(vals, frac_m, nf, tz, form.year, ok)


def civil_seconds(vals: dict, frac_m, nf, tz, year, ok):
    """POSIX seconds from stamp fields (int64 arrays keyed by strptime code: ``Y``/``y``,
    ``m`` and ``d`` or ``j``, ``H``, ``M``, ``S``), the fraction ``frac_m / 10**nf`` and the
    zone offset ``tz`` (seconds east); ``year`` stands in for a missing year. Impossible
    dates and times clear ``ok`` (updated in place); returns ``(t, ok)``, t NaN where not ok.
    The arithmetic of :func:`headcheck.readers._bytes.parse_iso` (same float results)."""
    n = ok.size
    if not any(k in vals for k in _DATE_CODES):  # a time of day: its seconds (dated by TimeOfDay)
        hh, mi, ss = vals.get("H", 0), vals.get("M", 0), vals.get("S", 0)
        ok &= (hh <= 23) & (mi <= 59) & (ss <= 59)
        t = (hh * 3600 + mi * 60 + ss - tz).astype(np.float64) + frac_m / _POW10[np.minimum(nf, 22)]
        t = np.broadcast_to(t, ok.shape).copy() if np.shape(t) != ok.shape else t
        t[~ok] = np.nan
        return t, ok
    if "Y" in vals:
        y = vals["Y"]
    elif "y" in vals:
        y = np.where(vals["y"] < 69, 2000 + vals["y"], 1900 + vals["y"])  # strptime's pivot
    elif year is not None:
        y = np.full(n, int(year), dtype=np.int64)
    else:
        y = np.full(n, 1970, dtype=np.int64)
        ok[:] = False
    if "j" in vals:
        mo, d = np.ones(n, dtype=np.int64), vals["j"]
    else:
        mo, d = vals["m"], vals["d"]
    key = (y * 13 + mo) * 400 + d
    if n and bool(np.all(key == key[0])):  # one date (the common case in a chunk): scalar work
        y, mo, d = y[:1], mo[:1], d[:1]
    leap = ((y % 4 == 0) & (y % 100 != 0)) | (y % 400 == 0)
    if "j" in vals:
        good = (d >= 1) & (d <= 365 + leap)
        days = _days_from_civil(y, np.ones_like(y), np.ones_like(y)) + d - 1
    else:
        mc = np.clip(mo, 0, 12)
        good = (mo >= 1) & (mo <= 12) & (d >= 1) & (d <= _MDAYS[mc] - ((mc == 2) & ~leap))
        days = _days_from_civil(y, np.clip(mo, 1, 12), d)
    ok &= good
    hh = vals.get("H", 0)
    mi = vals.get("M", 0)
    ss = vals.get("S", 0)
    ok &= (hh <= 23) & (mi <= 59) & (ss <= 59)
    sec = days * 86400 + hh * 3600 + mi * 60 + ss - tz
    t = sec.astype(np.float64) + frac_m / _POW10[np.minimum(nf, 22)]
    if t.shape != ok.shape:
        t = np.broadcast_to(t, ok.shape).copy()
    t[~ok] = np.nan
    return t, ok


_ISO_ITEMS = (("Y", 0, 4, b""), ("m", 5, 2, b""), ("d", 8, 2, b""), ("H", 11, 2, b""), ("M", 14, 2, b""),
              ("S", 17, 2, b""))


def fixed_stamp_layout(stamp: bytes, form: StampForm | None):
    """Digit columns of one stamp's fields, for lines of a fixed layout (the fast path).

    Returns ``{"cols": {code: [columns]}, "frac": [columns], "nf": digits, "year": year}`` with
    columns relative to the stamp's first byte, or None when the stamp has a zone offset (or
    does not fit the form): those rows are parsed by the form itself. ``form`` None or
    ``iso8601``/``epoch`` means an ISO 8601 stamp."""
    if form is None or form.name in ("iso8601", "epoch"):
        items, frac, zone_z, year = _ISO_ITEMS, "optional", True, None
    else:
        items, frac, zone_z, year = form.items, form.frac, form.zone or form.name == "ymd-slash", form.year
    cols, end = {}, 0
    for kind, off, width, _ in items:
        end = off + width
        if kind != "lit":
            cols[kind] = list(range(off, off + width))
    if any(c >= len(stamp) for v in cols.values() for c in v):
        return None
    pos = end
    fcols: list[int] = []
    if frac != "none":
        if frac == "optional" and stamp[pos:pos + 1] == b".":
            pos += 1
        if frac == "required" or pos > end:
            while pos < len(stamp) and stamp[pos:pos + 1].isdigit() and len(fcols) < 12:
                fcols.append(pos)
                pos += 1
    rest = stamp[pos:]
    if rest not in (b"",) + ((b"Z",) if zone_z else ()):
        return None
    return {"cols": cols, "frac": fcols, "nf": len(fcols), "year": year}


_RE_ISO = re.compile(r"^\d{4}-\d{2}-\d{2}[T ]\d{2}:\d{2}:\d{2}(\.\d+)?(Z|[+-]\d{2}:?\d{2})?$")
_RE_YMD_SLASH = re.compile(r"^\d{4}/\d{2}/\d{2}[T ]\d{2}:\d{2}:\d{2}(\.\d+)?Z?$")
_RE_DOY_Y = re.compile(r"^\d{4}([+:])\d{3}:\d{2}:\d{2}:\d{2}(\.\d+)?$")
_RE_DOY = re.compile(r"^\d{3}:\d{2}:\d{2}:\d{2}(\.\d+)?$")
_RE_EPOCH = re.compile(r"^[+-]?\d+(\.\d+)?$")
_RE_TOD = re.compile(r"^\d{2}:\d{2}:\d{2}(\.\d+)?$")
_RE_AMBIG = re.compile(r"^\d{1,2}[/.\-]\d{1,2}[/.\-]\d{2,4}")


def detect_stamp_form(sample: str | bytes, *, time_format: str | None = None, year: int | None = None,
                      path=None, line=None) -> StampForm:
    """Name the form of one stamp (the text :func:`stamp_bounds` finds before a sentence).

    Parameters
    ----------
    sample : str or bytes
        One stamp, e.g. ``"2024/05/28 20:00:00.573"``.
    time_format : str, optional
        strptime-like codes for a form not detected (or an ambiguous one): overrides detection.
    year : int, optional
        Year of day-of-year stamps without one (``340:00:00:01.234``).
    path, line : optional
        Named in the :class:`~headcheck.errors.InputError` raised for an unknown or ambiguous form.
    """
    where = path or "<stamp>"
    if year is not None:
        if isinstance(year, bool) or not isinstance(year, (int, np.integer)) or not 1 <= int(year) <= 9999:
            raise InputError(where, f"year must be an integer in 1..9999, got {year!r}")
        year = int(year)
    if time_format is not None:
        if not isinstance(time_format, str) or not time_format:
            raise InputError(where, f"time_format must be a non-empty string, got {time_format!r}")
        return _form_from_format(time_format, f"format:{time_format}", year, path)
    txt = sample.decode("latin-1") if isinstance(sample, (bytes, bytearray)) else str(sample)
    txt = txt.strip()
    if _RE_ISO.match(txt):
        return StampForm("iso8601")
    if _RE_YMD_SLASH.match(txt):
        sep = txt[10]
        f = _form_from_format(f"%Y/%m/%d{sep}%H:%M:%S", "ymd-slash", None, path)
        return f
    m = _RE_DOY_Y.match(txt)
    if m:
        return _form_from_format(f"%Y{m.group(1)}%j:%H:%M:%S", "doy", year, path)
    if _RE_DOY.match(txt):
        if year is None:
            raise InputError(where, f"day-of-year stamp {txt!r} carries no year: give the year option", line)
        return _form_from_format("%j:%H:%M:%S", "doy", year, path)
    if _RE_EPOCH.match(txt):
        return StampForm("epoch")
    if _RE_TOD.match(txt):
        return _form_from_format("%H:%M:%S", "time-of-day", None, path)
    short = txt if len(txt) <= 40 else txt[:37] + "..."
    if _RE_AMBIG.match(txt):
        raise InputError(where, f"ambiguous date in stamp {short!r} (day/month or month/day?): "
                         f"give time_format, e.g. '%d/%m/%Y %H:%M:%S'", line)
    raise InputError(where, f"unrecognised time stamp {short!r}: give time_format (strptime codes)", line)


def parse_stamp_text(text: str, form: StampForm) -> float:
    """One stamp string under ``form`` (NaN if it does not parse)."""
    b = np.frombuffer(text.strip().encode("latin-1", errors="replace"), dtype=np.uint8)
    t, ok = form.parse(b, np.array([0]), np.array([b.size]))
    return float(t[0]) if ok[0] else float("nan")


def stamp_bounds(buf: np.ndarray, ps: np.ndarray, pe: np.ndarray):
    """Locate the stamp in each line prefix ``buf[ps:pe]`` (the bytes before ``$``).

    The stamp runs from the first token that begins with a digit, ``+`` or ``-`` to the end of
    the last such token (so ``2024-05-28 20:00:00.063`` is one stamp); tokens are separated by
    blanks, tabs, commas, semicolons or brackets (:data:`STAMP_SEPARATORS`: ``[12:00:00.123]``),
    and the other tokens are label words. Returns
    ``(ss, se, has)``; ``has`` is False where the prefix holds no such token (or is longer
    than :data:`MAX_PREFIX`, where the first :data:`MAX_PREFIX` bytes are searched).
    """
    ps = np.asarray(ps, dtype=np.int64)
    pe = np.asarray(pe, dtype=np.int64)
    n = ps.size
    L = np.minimum(pe - ps, MAX_PREFIX)
    if n == 0 or buf.size == 0:
        return ps.copy(), ps.copy(), np.zeros(n, dtype=bool)
    W = int(max(L.max(), 0)) + 1
    M = np.zeros((n, W), dtype=np.uint8)
    for j in range(W - 1):
        M[:, j] = _col(buf, ps, j, L)
    sep = _SEP[M]
    sep[:, W - 1] = True
    start = ~sep
    start[:, 1:] &= sep[:, :-1]
    lead = start & _LEAD[M]
    has = lead.any(axis=1)
    first = np.argmax(lead, axis=1)
    last = W - 1 - np.argmax(lead[:, ::-1], axis=1)
    after = sep & (np.arange(W)[None, :] > last[:, None])
    end = np.argmax(after, axis=1)
    ss = np.where(has, ps + first, ps)
    se = np.where(has, ps + end, ps)
    return ss, se, has


def split_prefix(prefix: bytes):
    """Python twin of :func:`stamp_bounds` on one prefix: ``(i0, i1)`` of the stamp or None."""
    toks = [(m.start(), m.end()) for m in _TOKEN.finditer(prefix[:MAX_PREFIX])]
    lead = [(a, b) for a, b in toks if prefix[a] in b"0123456789+-"]
    if not lead:
        return None
    return lead[0][0], lead[-1][1]


# --------------------------------------------------------------------------- numeric stamps' unit

@dataclass(frozen=True, repr=False)
class TimeUnit:
    """A unit of numeric stamps other than POSIX seconds: ``seconds = (v - shift) * mul / div``.

    ``name`` is the form the logs report (``stamp_form`` and ``time_basis``)."""

    name: str
    shift: float = 0.0
    mul: float = 1.0
    div: float = 1.0

    def to_seconds(self, v) -> np.ndarray:
        """The stamps v (array) in POSIX seconds, as a new float64 array (exact division for
        the sub-second units: ms 1717200000123 -> 1717200000.123 correctly rounded)."""
        out = np.subtract(v, self.shift, dtype=np.float64) if self.shift else np.array(v, dtype=np.float64)
        if self.mul != 1.0:
            out *= self.mul
        if self.div != 1.0:
            out /= self.div
        return out

    def __repr__(self) -> str:
        return f"TimeUnit({self.name!r})"


EPOCH_MS = TimeUnit("epoch_ms", div=1e3)
EPOCH_US = TimeUnit("epoch_us", div=1e6)
EPOCH_NS = TimeUnit("epoch_ns", div=1e9)
#: MATLAB datenum (days since 0000-01-00; 719529 is 1970-01-01) and Excel's serial date (days
#: since 1899-12-30; 25569 is 1970-01-01).
DATENUM = TimeUnit("datenum", shift=719529.0, mul=86400.0)
EXCEL = TimeUnit("excel", shift=25569.0, mul=86400.0)

#: Name words of a time column that state its unit (``time_ms``, ``t_us``, ``epoch_ns``, ``millis``).
UNIT_WORDS = {"ms": EPOCH_MS, "msec": EPOCH_MS, "millis": EPOCH_MS, "milliseconds": EPOCH_MS,
              "us": EPOCH_US, "usec": EPOCH_US, "micros": EPOCH_US, "microseconds": EPOCH_US,
              "ns": EPOCH_NS, "nsec": EPOCH_NS, "nanos": EPOCH_NS, "nanoseconds": EPOCH_NS}
#: POSIX seconds of the years 1970 .. 2100: where an epoch stamp in seconds lies.
EPOCH_SPAN_S = (0.0, 4.1e9)
#: Numeric stamps of this size or more are not seconds (1e11 s is 3170 years): sub-second units
#: of the epoch by their size (ns from 1e17, us from 1e14, ms from 1e11).
SUBSECOND_SIZES = ((1e17, EPOCH_NS), (1e14, EPOCH_US), (1e11, EPOCH_MS))
#: A median step below this many "seconds" (5 kHz) is not a heading log's: with values in the span
#: of a day count of 1970 .. 2100 the stamps are days (MATLAB datenum, Excel serial date).
DAY_STEP_MAX = 2e-4
DAY_SPANS = ((DATENUM, (719529.0, 767011.0)), (EXCEL, (25569.0, 73051.0)))


def _middle(v) -> float:
    """The middle value of v (the upper of the two for an even count): a median for a rule's
    threshold, without np.median's masked-array check (which imports numpy.ma)."""
    return float(np.partition(v, v.size // 2)[v.size // 2])


def _name_unit(name) -> TimeUnit | None:
    words = re.split(r"[^a-z0-9]+", str(name).lower()) if name is not None else []
    return next((UNIT_WORDS[w] for w in words if w in UNIT_WORDS), None)


def numeric_time_unit(t, name=None, path=None) -> TimeUnit | None:
    """The unit of numeric stamps t (in order; NaN ignored) when it is not POSIX seconds, else
    None: the time column's ``name`` when a word of it states one (``time_ms``); else their size
    (a median of 1e11 or more: epoch ms, us or ns, whichever puts it in 1970 .. 2100); else days
    (MATLAB datenum, Excel serial date) when they lie in a day count's span of 1970 .. 2100 and
    step by less than :data:`DAY_STEP_MAX`. Stamps of 1e11 or more that fit no unit are refused
    (InputError naming ``path``).

    Examples
    --------
    >>> numeric_time_unit(np.array([1717200000123.0, 1717200000223.0]))
    TimeUnit('epoch_ms')
    >>> numeric_time_unit(np.array([1717200000.1, 1717200000.2])) is None
    True
    >>> numeric_time_unit(np.array([739404.0, 739404.0 + 1 / 864000])).to_seconds([739404.0])
    array([1.7172e+09])
    """
    t = np.asarray(t, dtype=np.float64)
    if t.size == 0:
        return None
    k = max(1, t.size // 2048)
    sample = t[::k]
    sample = sample[np.isfinite(sample)]
    if sample.size == 0:
        return None
    named = _name_unit(name)
    if named is not None:
        return named
    mid = _middle(sample)
    if abs(mid) >= SUBSECOND_SIZES[-1][0]:
        for size, unit in SUBSECOND_SIZES:
            if abs(mid) >= size and EPOCH_SPAN_S[0] <= mid / unit.div <= EPOCH_SPAN_S[1]:
                return unit
        raise InputError(path, f"time stamps of about {mid:.4g}: neither POSIX seconds nor ms, us or ns since "
                         "1970 (give the time column in seconds)")
    if t.size >= 2:
        i = np.arange(0, t.size - 1, k)
        steps = t[i + 1] - t[i]
        steps = steps[steps > 0]  # (False for NaN)
        if steps.size and _middle(steps) < DAY_STEP_MAX:
            for unit, (lo, hi) in DAY_SPANS:
                if lo <= mid <= hi:
                    return unit
    return None


def in_seconds(t, basis: str, name=None, path=None, start_time: float | None = None) -> tuple[np.ndarray, str]:
    """``(t, basis)`` of a whole column of stamps (in file order) in POSIX seconds, the readers'
    one step for it: numeric stamps (``basis`` "seconds" or "epoch") by :func:`numeric_time_unit`,
    the basis becoming the unit's name (``epoch_ms``, ``datenum``, ...); times of day (``basis``
    "time-of-day...") dated by :class:`TimeOfDay` from ``start_time`` (POSIX seconds). Other
    bases are returned as they are. Both are monotone, so it may come before the order repair."""
    if t is None:
        return t, basis
    if basis.startswith("time-of-day"):
        return TimeOfDay(start_time).dated(t), basis
    if basis not in ("seconds", "epoch"):
        return t, basis
    tu = numeric_time_unit(t, name, path)
    return (t, basis) if tu is None else (tu.to_seconds(t), tu.name)


# --------------------------------------------------------------------------- times of day

#: A time of day that falls back by more than this (s) from the previous stamp has passed midnight.
MIDNIGHT_DROP_S = 43200.0


class TimeOfDay:
    """Dates stamps that are times of day (seconds 0 .. 86400, :attr:`StampForm.time_of_day`),
    call after call (chunks of one log): each fall of more than :data:`MIDNIGHT_DROP_S` from the
    previous stamp passes midnight and adds a day; the first stamp's day is ``start_time``'s
    (POSIX seconds) when it is a midnight (a date given alone), else the day that puts the first
    stamp nearest ``start_time`` (an instant), or 1970-01-01 without one. NaN stamps stay NaN and
    are skipped by the comparison.

    Examples
    --------
    >>> TimeOfDay().dated(np.array([86399.5, 0.5, 1.0]))
    array([86399.5, 86400.5, 86401. ])
    >>> TimeOfDay(1717286000.0).dated(np.array([86000.0]))  # 2024-06-01 23:53:20 UTC
    array([1.717286e+09])
    >>> TimeOfDay(1717200000.0).dated(np.array([86340.0]))  # the date 2024-06-01: 23:59:00 that day
    array([1.71728634e+09])
    """

    def __init__(self, start_time: float | None = None):
        self.start_time = start_time
        self.day0: float | None = None  # POSIX seconds of the first stamp's midnight
        self.days = 0  # midnights passed
        self.last = math.nan

    def dated(self, tod) -> np.ndarray:
        tod = np.asarray(tod, dtype=np.float64)
        fin = np.flatnonzero(np.isfinite(tod))
        if fin.size == 0:
            return tod.copy()
        v = tod[fin]
        if self.day0 is None:
            s = self.start_time
            if s is None:
                self.day0 = 0.0
            elif s % 86400.0 == 0.0:  # a date (its midnight): the first stamp's day
                self.day0 = float(s)
            else:  # an instant: the day that puts the first stamp nearest it
                self.day0 = 86400.0 * math.floor((s - v[0] + MIDNIGHT_DROP_S) / 86400.0)
        prev = np.concatenate([[self.last if math.isfinite(self.last) else v[0]], v[:-1]])
        days = self.days + np.cumsum(v < prev - MIDNIGHT_DROP_S)
        out = np.full(tod.shape, np.nan)
        out[fin] = self.day0 + 86400.0 * days + v
        self.days, self.last = int(days[-1]), float(v[-1])
        return out
