"""Byte-level parsing shared by the readers: line bounds, stripping, vectorised decimal and
ISO 8601 digit parsing, fixed-column digit decoding, file chunks and whole-file reads, and the
times of unstamped samples (``start_time + k / rate``)."""

from __future__ import annotations

from typing import Iterator

import numpy as np

from ..angles import wrap360
from ..errors import InputError
from ._source import Source, open_source

#: Bytes per NMEA chunk.
CHUNK_BYTES = 16 << 20


#: The bits of 360.0: a float64 is in [+0.0, 360.0) (not -0.0, not NaN) exactly when its bits,
#: read as an unsigned integer, are below these (a negative number or -0.0 has the sign bit).
_BITS_360 = int(np.float64(360.0).view(np.uint64))


def _wrap360(h, inplace=False):
    """wrap360 of a float64 array; values already in [0, 360) only lose a negative zero."""
    h = np.asarray(h, dtype=np.float64)
    if h.size and h.flags.writeable and h.ndim == 1 and int(h.view(np.uint64).max()) < _BITS_360:
        return h  # every value in [+0.0, 360.0): remainder(x, 360) == x, bit for bit (one pass)
    lo = h.min() if h.size else 0.0
    if h.size and lo >= 0.0 and h.max() < 360.0:  # (False if a NaN is there)
        if h.flags.writeable and h.ndim == 1 and (lo != 0.0 or not np.signbit(h[h == 0.0]).any()):
            return h  # no -0.0 (it would equal the minimum, 0): remainder(x, 360) == x, bit for bit
        # remainder(x, 360) == x here, and -0.0 becomes 0.0 as with remainder
        return np.add(h, 0.0, out=h) if inplace else h + 0.0
    return wrap360(h)


def _pop_concat(parts: list, dtype):
    """Concatenate and empty a list of arrays (frees the parts as soon as possible). A single
    part is returned as it is unless it is a view (of a :class:`._slab.Slab`): then a copy, so
    that the result never keeps a larger buffer alive."""
    if not parts:
        return np.zeros(0, dtype=dtype)
    out = parts[0] if len(parts) == 1 and parts[0].base is None else np.concatenate(parts)
    parts.clear()
    return out


_HEX = np.full(256, -1, dtype=np.int16)
for _i, _ch in enumerate(b"0123456789ABCDEF"):
    _HEX[_ch] = _i
for _i, _ch in enumerate(b"abcdef"):
    _HEX[_ch] = 10 + _i
_POW10 = 10.0 ** np.arange(0, 23)


def _col(buf: np.ndarray, s: np.ndarray, j: int, L: np.ndarray) -> np.ndarray:
    """Byte j of each field [s, s+L) (0 where j >= L), vectorised over fields."""
    if buf.size == 0:
        return np.zeros(s.size, dtype=np.uint8)
    c = buf.take(s + j, mode="clip")
    c[j >= L] = 0
    return c


def parse_decimal(buf: np.ndarray, s: np.ndarray, e: np.ndarray, width: int = 24):
    """Parse plain decimals ``[+-]digits[.digits]`` from byte ranges ``buf[s:e]``.

    Vectorised Horner scheme over character columns; exact (correctly rounded, like
    ``float(str)``) for up to 15 significant digits. Returns ``(values, ok)``; ``ok`` is False
    for empty or malformed fields (values there are NaN). ``nan``/``NaN`` is not accepted here.
    """
    s = np.asarray(s, dtype=np.int64)
    L = np.asarray(e, dtype=np.int64) - s
    n = s.size
    ok = (L >= 1) & (L <= width)
    mant = np.zeros(n, dtype=np.int64)
    ndig = np.zeros(n, dtype=np.int64)
    nfrac = np.zeros(n, dtype=np.int64)
    seen_dot = np.zeros(n, dtype=bool)
    neg = np.zeros(n, dtype=bool)
    maxw = int(min(width, L.max())) if n else 0
    for j in range(maxw):
        c = _col(buf, s, j, L)
        inr = j < L
        dig = (c >= 48) & (c <= 57) & inr
        dot = (c == 46) & inr
        sign = ((c == 45) | (c == 43)) & inr & (j == 0)
        if j == 0:
            neg = c == 45
        bad = inr & ~(dig | dot | sign)
        bad |= dot & seen_dot
        ok &= ~bad
        mant = np.where(dig, mant * 10 + (c.astype(np.int64) - 48), mant)
        ndig += dig
        nfrac += dig & seen_dot
        seen_dot |= dot
    ok &= (ndig >= 1) & (ndig <= 18)
    with np.errstate(invalid="ignore"):
        val = mant.astype(np.float64) / _POW10[np.minimum(nfrac, 22)]
    val = np.where(neg, -val, val)
    val[~ok] = np.nan
    return val, ok


def _days_from_civil(y, m, d):
    # H. Hinnant's days_from_civil, vectorised (proleptic Gregorian, days since 1970-01-01)
    y = y - (m <= 2)
    era = np.floor_divide(y, 400)
    yoe = y - era * 400
    mp = np.where(m > 2, m - 3, m + 9)
    doy = (153 * mp + 2) // 5 + d - 1
    doe = yoe * 365 + yoe // 4 - yoe // 100 + doy
    return era * 146097 + doe - 719468


_MDAYS = np.array([0, 31, 29, 31, 30, 31, 30, 31, 31, 30, 31, 30, 31])


def parse_iso(buf: np.ndarray, s: np.ndarray, e: np.ndarray):
    """Parse ISO 8601 date-times ``YYYY-MM-DD[T ]hh:mm:ss[.f][Z|+hh:mm|+hhmm]`` (vectorised).

    Returns ``(posix_seconds, ok)``; a stamp without zone is taken as UTC.
    """
    s = np.asarray(s, dtype=np.int64)
    L = np.asarray(e, dtype=np.int64) - s
    n = s.size
    ok = L >= 19

    def num(j0, k):
        v = np.zeros(n, dtype=np.int64)
        for j in range(j0, j0 + k):
            c = _col(buf, s, j, L).astype(np.int64)
            good = (c >= 48) & (c <= 57)
            nonlocal ok
            ok &= good
            v = v * 10 + (c - 48)
        return v

    def lit(j, chars):
        nonlocal ok
        c = _col(buf, s, j, L)
        g = np.zeros(n, dtype=bool)
        for ch in chars:
            g |= c == ch
        ok &= g

    y = num(0, 4)
    lit(4, b"-")
    mo = num(5, 2)
    lit(7, b"-")
    d = num(8, 2)
    lit(10, b"T ")
    hh = num(11, 2)
    lit(13, b":")
    mi = num(14, 2)
    lit(16, b":")
    ss = num(17, 2)
    ok &= (mo >= 1) & (mo <= 12) & (d >= 1) & (hh <= 23) & (mi <= 59) & (ss <= 59)
    leap = ((y % 4 == 0) & (y % 100 != 0)) | (y % 400 == 0)
    mdays = _MDAYS[np.clip(mo, 0, 12)] - ((np.clip(mo, 0, 12) == 2) & ~leap)
    ok &= d <= mdays
    # fraction
    c19 = _col(buf, s, 19, L)
    has_frac = (c19 == 46) & (L > 19)
    frac_m = np.zeros(n, dtype=np.int64)
    nf = np.zeros(n, dtype=np.int64)
    going = has_frac.copy()
    maxL = int(L.max()) if n else 0
    for j in range(20, min(maxL, 20 + 12)):
        c = _col(buf, s, j, L)
        dig = going & (c >= 48) & (c <= 57) & (j < L)
        frac_m = np.where(dig, frac_m * 10 + (c.astype(np.int64) - 48), frac_m)
        nf += dig
        going &= dig
    ok &= ~has_frac | (nf >= 1)
    tail = 19 + np.where(has_frac, 1 + nf, 0)
    tl = L - tail
    ct = np.zeros(n, dtype=np.uint8)
    if buf.size:
        ct = np.where(tl > 0, buf[np.minimum(s + tail, buf.size - 1)], 0)
    tz = np.zeros(n, dtype=np.int64)
    is_z = (tl == 1) & (ct == ord("Z"))
    is_off = ((tl == 6) | (tl == 5)) & ((ct == ord("+")) | (ct == ord("-")))
    # offset +hh:mm or +hhmm
    if is_off.any():
        ss2 = s + tail
        L2 = np.where(is_off, tl, 0)

        def dig2(j):
            c = _col(buf, ss2, j, L2).astype(np.int64)
            return c - 48, (c >= 48) & (c <= 57)

        h1, g1 = dig2(1)
        h2, g2 = dig2(2)
        colon = _col(buf, ss2, 3, L2) == ord(":")
        j_m = np.where(tl == 6, 4, 3)
        m1c = np.where(is_off, buf[np.minimum(ss2 + j_m, buf.size - 1)], 0).astype(np.int64)
        m2c = np.where(is_off, buf[np.minimum(ss2 + j_m + 1, buf.size - 1)], 0).astype(np.int64)
        gm = (m1c >= 48) & (m1c <= 57) & (m2c >= 48) & (m2c <= 57)
        fmt_ok = g1 & g2 & gm & np.where(tl == 6, colon, True)
        is_off &= fmt_ok
        off = (h1 * 10 + h2) * 3600 + ((m1c - 48) * 10 + (m2c - 48)) * 60
        tz = np.where(is_off, np.where(ct == ord("-"), -off, off), 0)
    ok &= (tl == 0) | is_z | is_off
    days = _days_from_civil(y, np.clip(mo, 1, 12), d)
    sec = days * 86400 + hh * 3600 + mi * 60 + ss - tz
    t = sec.astype(np.float64) + frac_m / _POW10[np.minimum(nf, 22)]
    t[~ok] = np.nan
    return t, ok


def _strip(buf, s, e, chars=b" \t\r"):
    """Strip the given bytes from both ends of ranges [s, e) (vectorised, few passes)."""
    s = s.copy()
    e = e.copy()
    if buf.size == 0:
        return s, e
    for at_end in (True, False):  # trailing characters first, then leading ones
        for _ in range(64):
            c = buf[np.clip(e - 1 if at_end else s, 0, buf.size - 1)]
            mm = np.zeros(s.shape, dtype=bool)
            for ch in chars:
                mm |= c == ch
            mm &= e > s
            if not mm.any():
                break
            if at_end:
                e -= mm
            else:
                s += mm
    return s, e


def _line_bounds(buf: np.ndarray):
    nl = np.flatnonzero(buf == 10)
    ends = nl
    if buf.size and buf[-1] != 10:
        ends = np.append(nl, buf.size)
    starts = np.empty(ends.size, dtype=np.int64)
    if ends.size:
        starts[0] = 0
        starts[1:] = nl[: ends.size - 1] + 1
    return starts, ends.astype(np.int64)


def _parse_stamp(buf, s, e):
    """Logger stamps: ISO date-time or decimal seconds. Returns (t, ok, kind_iso)."""
    cand = ((e - s) >= 19) & (buf.take(s + 4, mode="clip") == 45) & (buf.take(s + 13, mode="clip") == 58)
    t = np.full(s.size, np.nan)
    ok = np.zeros(s.size, dtype=bool)
    ok_iso = np.zeros(s.size, dtype=bool)
    if cand.any():
        ti, oi = parse_iso(buf, s[cand], e[cand]) if not cand.all() else parse_iso(buf, s, e)
        t[cand] = ti
        ok[cand] = oi
        ok_iso[cand] = oi
    rest = ~ok_iso
    if rest.any():
        t_num, ok_num = parse_decimal(buf, s[rest], e[rest], width=24)
        t = t.copy()
        t[rest] = t_num
        ok[rest] = ok_num
    return t, ok, ok_iso


_HEXCH = b"0123456789ABCDEFabcdef"


_DIGITS = b"0123456789"


def _digits_value(M, cols):
    """Integer value of the digits at columns ``cols`` of each row of M (validated digits)."""
    val = None
    for k in range(0, len(cols), 8):
        part_cols = cols[k:k + 8]
        acc = M[:, part_cols[0]].astype(np.int32)
        for c in part_cols[1:]:
            acc *= 10
            acc += M[:, c]
        acc -= 48 * int("1" * len(part_cols))
        if val is None:
            val = acc.astype(np.int64)
        else:
            val *= 10 ** len(part_cols)
            val += acc
    return val


def _shared_lead(M, cols) -> tuple[int, int]:
    """(k, value): the first k digit columns of ``cols`` (consecutive columns, k <= 8) hold the
    same digits in every row of M (validated digits), and their integer; (0, 0) when not.

    The first and last rows propose the digits; one unaligned 8-byte load per row, masked to
    those k bytes, checks them all (three numpy passes instead of the 2 k of decoding them)."""
    n, P = M.shape
    if n < 2 or not M.flags.c_contiguous or cols[0] + 8 > P:
        return 0, 0
    first, last = M[0], M[-1]
    k = 0
    while (k < min(8, len(cols)) and cols[k] == cols[0] + k and first[cols[k]] == last[cols[k]]):
        k += 1
    if k < 2:  # (one digit: its check costs what decoding it does)
        return 0, 0
    words = np.ndarray((n,), dtype="<u8", buffer=M.reshape(-1), offset=cols[0], strides=(P,))
    mask = (1 << (8 * k)) - 1
    want = int.from_bytes(bytes(first[cols[0]:cols[0] + k]), "little")
    if not bool(np.all((words & np.uint64(mask)) == np.uint64(want))):
        return 0, 0
    return k, int(bytes(first[cols[0]:cols[0] + k]).decode("ascii"))


def _lead_digits_value(M, cols):
    """:func:`_digits_value` of the digit columns ``cols``, the leading ones that every row
    shares (:func:`_shared_lead`) checked and added as one integer instead of decoded: the same
    int64 values."""
    k, lead = _shared_lead(M, cols)
    if not k:
        return _digits_value(M, cols)
    rest = cols[k:]
    val = _digits_value(M, rest) if rest else np.zeros(M.shape[0], dtype=np.int64)
    val += lead * 10 ** len(rest)
    return val


def _rows_match(M, tmpl, lim, scratch=None, block_bytes=1 << 20):
    """Rows of M where ``byte ^ tmpl < lim`` in every column (1: literal, 10: digit, 255: any),
    compared ``block_bytes`` at a time.

    ``scratch`` (a dict) keeps the tiled template and work buffers between calls."""
    n, P = M.shape
    ok = np.ones(n, dtype=bool)
    if M.flags.c_contiguous:
        flat = M.reshape(-1)
        R = max(1, block_bytes // P)
        m = min(R, n)
        sc = scratch if scratch is not None else {}
        if sc.get("m", 0) < m:
            sc.update(m=m, tf=np.tile(tmpl, m), lf=np.tile(lim, m), Y=np.empty(m * P, dtype=np.uint8),
                      B=np.empty(m * P, dtype=bool))
        tf, lf, Y, B = sc["tf"], sc["lf"], sc["Y"], sc["B"]
        for r0 in range(0, n, R):
            seg = flat[r0 * P: (r0 + R) * P]
            k = seg.size
            np.bitwise_xor(seg, tf[:k], out=Y[:k])
            np.greater_equal(Y[:k], lf[:k], out=B[:k])
            if B[:k].any():
                ok[r0 + np.flatnonzero(B[:k]) // P] = False
    else:
        for c in range(P):
            if lim[c] == 255:
                continue
            ok &= (M[:, c] ^ tmpl[c]) < lim[c]
    return ok


def _compact_lines(buf, s, e):
    """Copy lines [s, e) into a new buffer, each followed by a newline: (buf, starts, ends)."""
    L = (e - s).astype(np.int64)
    ns = np.zeros(L.size, dtype=np.int64)
    np.cumsum(L[:-1] + 1, out=ns[1:])
    out = np.full(int(L.sum() + L.size), 10, dtype=np.uint8)
    nb = int(L.sum())
    if nb:
        lid = np.repeat(np.arange(L.size, dtype=np.int64), L)
        k = np.arange(nb, dtype=np.int64) - np.repeat(np.cumsum(L) - L, L)
        out[ns[lid] + k] = buf[s[lid] + k]
    return out, ns, ns + L


#: Bytes searched at a time for a newline (lines are short: usually the first window holds one).
_NL_WINDOW = 1 << 16


def _last_newline(a: np.ndarray, end: int) -> int:
    """Index of the last newline in ``a[:end]``, or -1."""
    pos = end
    while pos > 0:
        lo = max(0, pos - _NL_WINDOW)
        nl = np.flatnonzero(a[lo:pos] == 10)
        if nl.size:
            return lo + int(nl[-1])
        pos = lo
    return -1


def _next_newline(a: np.ndarray, start: int) -> int:
    """Index of the first newline in ``a[start:]``, or -1."""
    pos = start
    while pos < a.size:
        nl = np.flatnonzero(a[pos:pos + _NL_WINDOW] == 10)
        if nl.size:
            return pos + int(nl[0])
        pos += _NL_WINDOW
    return -1


def _iter_file_chunks(path: "str | Source", chunk_bytes=CHUNK_BYTES,
                      count_lines: bool = True) -> Iterator[tuple[np.ndarray, int]]:
    """Yield (uint8 array of complete lines, number of lines before it) of the UTF-8 text of a
    log (decompressed and decoded, see :class:`~headcheck.readers._source.Source`).

    With ``count_lines=False`` the lines are not counted (the number yielded is 0): for a
    consumer that counts them as it parses, which saves a pass over the bytes."""
    lines_before = 0
    src = path if isinstance(path, Source) else open_source(path)
    total_read = 0
    with src.open() as f:
        carry = b""
        while True:
            # read behind the carried partial line in one buffer (no second copy of the block;
            # np.empty, not bytearray: its zero fill cost as much as the read)
            data = np.empty(len(carry) + chunk_bytes, dtype=np.uint8)
            data[:len(carry)] = np.frombuffer(carry, dtype=np.uint8)
            got = f.readinto(memoryview(data)[len(carry):])
            total_read += got
            if not got:
                if src.plain and total_read < src.size:
                    raise InputError(src.path, f"file changed while being read ({src.size} bytes when opened, "
                                     f"{total_read} read)")
                if carry:
                    yield np.frombuffer(carry, dtype=np.uint8), lines_before
                return
            total = len(carry) + got
            k = _last_newline(data, total)
            if k < 0:
                carry = data[:total].tobytes()
                continue
            arr = data[:k + 1]
            yield arr, lines_before
            if count_lines:
                lines_before += int(np.count_nonzero(arr == 10))
            carry = data[k + 1:total].tobytes()
            del arr, data


def _rate_times(path, idx, start_time, rate):
    if start_time is None or rate is None:
        raise InputError(path, "lines carry no time stamp: give start_time and rate")
    rate = float(rate)
    if not rate > 0:
        raise InputError(path, f"rate must be positive, got {rate}")
    return _to_seconds(start_time, path) + idx / rate


def _to_seconds(start_time, path=None) -> float:
    """Start time as float seconds: a number, an ISO string or a datetime/np.datetime64."""
    if isinstance(start_time, (int, float, np.floating, np.integer)):
        return float(start_time)
    if isinstance(start_time, str):
        text = start_time.strip()
        if len(text) == 10 and text[4] == "-" and text[7] == "-":  # a date alone: its midnight (UTC)
            text += "T00:00:00"
        b = np.frombuffer(text.encode(), dtype=np.uint8)
        t, ok = parse_iso(b, np.array([0]), np.array([b.size]))
        if ok[0]:
            return float(t[0])
        try:
            return float(start_time)
        except ValueError:
            raise InputError(path or "<start_time>", f"cannot parse start_time {start_time!r}") from None
    v = np.datetime64(start_time, "ns")
    return float(v.astype("int64")) / 1e9
