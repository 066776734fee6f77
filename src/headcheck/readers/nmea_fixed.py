"""Fixed-layout fast path of the NMEA reader, and the heading sentence table.

Lines of equal length that match the layout of one of them (digits where it has digits, the
same bytes elsewhere) are parsed at fixed columns: NMEA heading sentences with a valid
checksum and heading. Anything else (another width, a bad checksum, a blank line, ...) goes to
the general scan (:mod:`headcheck.readers.nmea`), which gives the same result for any line.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import InputError
from ._bytes import (_DIGITS, _HEX, _HEXCH, _POW10, _digits_value, _lead_digits_value, _line_bounds, _rows_match,
                     parse_iso)
from ._tally import LineRange, Tally
from .stamps import civil_seconds, fixed_stamp_layout, split_prefix

__all__ = ["HEADING_TYPES", "KeyAcc", "key_kind", "nmea_fast", "shift_lines"]

#: Heading sentence types in order of preference (the default when a file holds several), with
#: the 0-based field index of the heading (the address, e.g. ``HEHDT`` or ``PSXN``, is field 0).
#: ``HDG`` and ``HDM`` are magnetic: true = sensor + deviation + variation (see :mod:`.nmea`).
HEADING_TYPES: dict[str, int] = {"HDT": 1, "THS": 1, "PSXN23": 4, "PASHR": 2, "HDG": 1, "HDM": 1}

#: Heading types the fixed-layout pass takes (the magnetic ones need the general scan).
_FAST_KINDS = ("HDT", "THS", "PSXN23", "PASHR")


@dataclass
class KeyAcc:
    """Per-address accumulator over chunks."""

    kind: str
    lines: int = 0
    t: list = field(default_factory=list)
    h: list = field(default_factory=list)
    ln: list = field(default_factory=list)  # line numbers of accepted samples
    tally: Tally = field(default_factory=Tally)
    n_iso: int = 0
    n_stamped: int = 0
    all_ln: list = field(default_factory=list)  # every line number of this key
    pre_ln: list = field(default_factory=list)  # lines rejected before typing (shared)
    rt: list = field(default_factory=list)  # record stamps of kept samples (None: all NaN), as t
    n_unstamped: int = 0  # lines of this key without a stamp of their own
    novar: list = field(default_factory=list)  # HDG/HDM: kept samples without a variation, as t

    def extend(self, other: "KeyAcc", shift: int = 0) -> None:
        """Append another accumulator's samples and counts after this one's: THE merge of a
        piece's accumulator into the file's. ``shift`` is added to ``other``'s line numbers
        (``other`` counted from another first line, e.g. a piece parsed apart from line 0)."""
        self.lines += other.lines
        self.n_iso += other.n_iso
        self.n_stamped += other.n_stamped
        self.n_unstamped += other.n_unstamped
        self.tally.merge(other.tally.shifted(shift) if shift else other.tally)
        memo: dict = {}

        def sh(part):
            """``part`` shifted (a part listed twice, in ``all_ln`` and ``ln``, once)."""
            got = memo.get(id(part))
            if got is None:
                got = memo[id(part)] = shift_lines(part, shift)
            return got

        self.all_ln.extend(sh(p) for p in other.all_ln)
        self.t.extend(other.t)
        self.h.extend(other.h)
        self.ln.extend(sh(p) for p in other.ln)
        self.rt.extend(other.rt)
        self.novar.extend(other.novar)


def shift_lines(part, shift: int):
    """Line numbers ``part`` (an array or a :class:`LineRange`) plus ``shift`` (``part`` itself if 0)."""
    if not shift:
        return part
    if isinstance(part, LineRange):
        return LineRange(part.start + shift, part.n)
    return part + shift


def key_kind(key: str) -> str | None:
    """Heading type of an address (``"INHDT"`` -> ``"HDT"``, ``"PSXN23"``), else None."""
    if len(key) == 5 and key[2:] in ("HDT", "THS", "HDG", "HDM") and not key.startswith("P"):
        return key[2:]
    if key == "PASHR":
        return "PASHR"
    if key == "PSXN23":
        return "PSXN23"
    return None


#: Smallest group of equal-length lines worth a fixed-layout pass.
_FAST_MIN = 64


@dataclass
class _Template:
    """Fixed layout of a heading line, taken from one line of a group of equal-length lines.

    Columns listed in ``stamp_cols``/``field_cols`` hold digits (any digit accepted); every
    other column except the two checksum hex digits must equal the template byte. For such a
    line the general scan finds the same '$', '*', commas, key and fields, so its result is
    the decimal value of those digits (the checksum and the heading range are checked here).
    """

    key: str
    kind: str
    period: int  # row length in the matrix
    tmpl: np.ndarray  # uint8 expected byte (0x30 at digit columns)
    lim: np.ndarray  # uint8: byte ^ tmpl must be < lim (1 literal, 10 digit, 255 free)
    stamp: str  # "none" | "dec" | "iso" | "form" (any other stamp form, parsed by the StampForm)
    stamp_len: int
    stamp_cols: list
    stamp_nfrac: int
    field_cols: list
    field_nfrac: int
    hex_cols: tuple
    cs_const: int
    body_var_cols: list
    stamp_off: int = 0  # column of the stamp's first byte (after a label word)
    form: object = None  # the StampForm of a "form" stamp
    stamp_layout: dict | None = None  # fields' digit columns (stamps.fixed_stamp_layout), or None


def _dec_layout(b: bytes, width: int):
    """Digit columns and number of fraction digits of a plain unsigned decimal, else None."""
    if not b or len(b) > width or b.count(b".") > 1:
        return None
    if any(c not in _DIGITS and c != 46 for c in b):
        return None
    cols = [i for i, c in enumerate(b) if c != 46]
    if not cols or len(cols) > 18:
        return None
    dot = b.find(b".")
    nfrac = 0 if dot < 0 else len(b) - dot - 1
    return cols, nfrac


def _make_template(line: bytes, period: int, allow_missing_checksum: bool, only_key, ctx=None):
    """Template from one raw line (without its newline), or None if it does not fit.

    The bytes before ``$`` are a stamp (digit columns vary) between label words (literal
    columns), as :func:`.stamps.split_prefix` finds them. ``ctx`` (the scan state of
    :mod:`.nmea`) holds the stamp form; when it has none yet, the form is detected here."""
    cr = line.endswith(b"\r")
    bl = line[:-1] if cr else line
    Lc = len(bl)
    if Lc < 8 or bl[0] in b" \t\r" or bl[-1] in b" \t\r":
        return None
    p0 = bl.find(b"$")
    star = Lc - 3
    if p0 < 0 or bl.rfind(b"*") != star or star <= p0 or bl[Lc - 2] not in _HEXCH or bl[Lc - 1] not in _HEXCH:
        return None
    prefix = bl[:p0]
    if prefix and ctx is not None and ctx.form is None:
        try:
            ctx.detect([prefix])
        except InputError:
            return None  # the general scan detects the form from several lines (or refuses)
    s0 = 0
    if ctx is not None and ctx.labels:
        span = split_prefix(prefix) if prefix else None
        stamp_b = prefix[span[0]:span[1]] if span else b""
        s0 = span[0] if span else 0
    else:  # no label words: the whole prefix (without separators) is the stamp
        stamp_b = prefix.strip(b" \t,;")
        if (stamp_b and not prefix.startswith(stamp_b)) or (not stamp_b and p0 != 0):
            return None
    body = bl[p0 + 1: star]
    fields = body.split(b",")
    addr = fields[0]
    if not addr or len(addr) > 8 or any(not (65 <= c <= 90 or 48 <= c <= 57) for c in addr):
        return None
    key = addr.decode("ascii")
    if addr == b"PSXN":
        if len(fields) < 2:
            return None
        key = (addr + fields[1][:4]).decode("ascii", errors="replace")
    kind = key_kind(key)
    if kind not in _FAST_KINDS or (only_key is not None and key != only_key):
        return None
    if ctx is not None and not ctx.fast_ok(key, kind, bool(stamp_b)):
        return None
    fidx = HEADING_TYPES[kind]
    if len(fields) <= fidx:
        return None
    if kind == "THS" and (len(fields) < 3 or fields[2] != b"A"):
        return None
    fl = _dec_layout(fields[fidx], 16)
    if fl is None:
        return None
    f0 = p0 + 1 + sum(len(f) + 1 for f in fields[:fidx])
    tm = np.frombuffer(line + b"\n" * (period - len(line)), dtype=np.uint8).copy()
    lim = np.ones(period, dtype=np.uint8)
    stamp = "none"
    scols, snf = [], 0
    form = None
    if stamp_b:
        form = ctx.form if ctx is not None else None
        legacy = form is None or form.name in ("iso8601", "epoch")
        sl = _dec_layout(stamp_b, 24) if legacy else None
        sb = np.frombuffer(stamp_b, dtype=np.uint8)
        if sl is not None:
            stamp = "dec"
            scols, snf = sl
        elif legacy and len(stamp_b) >= 19 and stamp_b[4:5] == b"-" and stamp_b[13:14] == b":":
            if not parse_iso(sb, np.array([0]), np.array([len(stamp_b)]))[1][0]:
                return None
            stamp = "iso"
            scols = [i for i, c in enumerate(stamp_b) if c in _DIGITS]
        elif not legacy and form.parse(sb, np.array([0]), np.array([len(stamp_b)]))[1][0]:
            stamp = "form"
            scols = [i for i, c in enumerate(stamp_b) if c in _DIGITS]
        else:
            return None
        scols = [s0 + c for c in scols]
    fcols = [f0 + c for c in fl[0]]
    for c in scols + fcols:
        tm[c] = 48
        lim[c] = 10
    hex_cols = (Lc - 2, Lc - 1)
    for c in hex_cols:
        lim[c] = 255
    cs = 0
    fset = set(fcols)
    for c in range(p0 + 1, star):
        if c not in fset:
            cs ^= bl[c]
    return _Template(key=key, kind=kind, period=period, tmpl=tm, lim=lim, stamp=stamp,
                     stamp_len=len(stamp_b), stamp_cols=scols, stamp_nfrac=snf, field_cols=fcols,
                     field_nfrac=fl[1], hex_cols=hex_cols, cs_const=cs, body_var_cols=fcols,
                     stamp_off=s0, form=form,
                     stamp_layout=fixed_stamp_layout(stamp_b, form) if stamp in ("iso", "form") else None)


def _iso_fixed(M, tp: _Template):
    """parse_iso (or the template's stamp form) on the stamp columns of M (rows of one template).

    With a fixed field layout (no zone offset), the fields are read at their digit columns
    (validated as digits by the template) and combined by :func:`.stamps.civil_seconds`, the
    arithmetic of both parsers: the same values, without their column-by-column scans."""
    n = M.shape[0]
    lay = tp.stamp_layout
    if lay is not None:
        o = tp.stamp_off
        vals = {k: _digits_value(M, [o + c for c in cols]) for k, cols in lay["cols"].items()}
        frac = _digits_value(M, [o + c for c in lay["frac"]]) if lay["nf"] else np.zeros(n, dtype=np.int64)
        return civil_seconds(vals, frac, lay["nf"], 0, lay["year"], np.ones(n, dtype=bool))
    flat = np.ascontiguousarray(M[:, tp.stamp_off:tp.stamp_off + tp.stamp_len]).reshape(-1)
    s = np.arange(n, dtype=np.int64) * tp.stamp_len
    if tp.stamp == "form":
        return tp.form.parse(flat, s, s + tp.stamp_len)
    return parse_iso(flat, s, s + tp.stamp_len)


#: Upper-case hex characters of each byte value as a little-endian uint16 (``0x2B`` -> ``b"2B"``).
_HEX_PAIR = np.frombuffer(b"".join(b"%02X" % v for v in range(256)), dtype="<u2").copy()

#: Bytes of a group compared per step with the template (:func:`._bytes._rows_match`): the
#: four work buffers stay in a core's L2 cache (read_many of the 12 h NMEA pair, 2 cores: 0.26 s
#: against 0.32 s with the 1 MiB steps that suit the CSV pieces).
_MATCH_BLOCK_BYTES = 128 << 10


def _fast_rows(M, tp: _Template, slab=None):
    """(ok, t, h) for the rows of M under template tp; ok rows are valid samples; t and h are
    views of ``slab`` (a :class:`._slab.Slab`) when one is given.

    One numpy call per column over the whole group: decoding in cache-sized blocks was
    slower (read_many of the 12 h pair, 2 cores: 0.51 s with 256 KiB blocks against 0.27 s), as
    each of the ~40 calls of a block hands the GIL over between the pool's threads."""
    n, P = M.shape
    ok = _rows_match(M, tp.tmpl, tp.lim, block_bytes=_MATCH_BLOCK_BYTES)
    empty = np.empty if slab is None else slab.empty
    t = empty(n)
    h = empty(n)
    x = np.full(n, tp.cs_const, dtype=np.uint8)
    for c in tp.body_var_cols:
        x ^= M[:, c]
    c0, c1 = tp.hex_cols
    if M.flags.c_contiguous and c1 == c0 + 1:
        # both checksum characters as one uint16 against the upper-case pair of the XOR; the
        # rows that differ (lower or mixed case hex, or a wrong checksum) checked one by one
        given = np.ndarray((n,), dtype="<u2", buffer=M, offset=c0, strides=(P,))
        good = _HEX_PAIR[x] == given
        if not good.all():
            r = np.flatnonzero(~good)
            h1, h2 = _HEX[M[r, c0]], _HEX[M[r, c1]]
            good[r] = (h1 >= 0) & (h2 >= 0) & ((h1 * 16 + h2) == x[r])
        ok &= good
    else:
        h1, h2 = _HEX[M[:, c0]], _HEX[M[:, c1]]
        ok &= (h1 >= 0) & (h2 >= 0) & ((h1 * 16 + h2) == x)
    np.divide(_digits_value(M, tp.field_cols), _POW10[tp.field_nfrac], out=h)  # int64 -> float64, then /
    ok &= (h >= 0.0) & (h <= 360.0)
    if tp.stamp == "dec":
        # (a logger stamp's leading digits, the same on every line of a group in time order:
        # checked at once, not decoded)
        np.divide(_lead_digits_value(M, tp.stamp_cols), _POW10[tp.stamp_nfrac], out=t)
    elif tp.stamp in ("iso", "form"):
        tt, tok = _iso_fixed(M, tp)
        t[:] = tt
        ok &= tok
    else:
        t[:] = np.nan
    return ok, t, h


def _fast_group(M, L, period, allow_missing_checksum, only_key, ctx=None):
    """Template from one of the first rows of M and the fixed-column parse: (tp, ok, t, h)."""
    tp = None
    for r in range(min(3, M.shape[0])):
        tp = _make_template(M[r, :L].tobytes(), period, allow_missing_checksum, only_key, ctx)
        if tp is not None:
            break
    if tp is None:
        return None
    ok, t, h = _fast_rows(M, tp, ctx.slab if ctx is not None else None)
    return tp, ok, t, h


def _commit_fast(local, tp, ok, t, h, idx, line0, handled):
    rows = np.flatnonzero(ok)
    if rows.size == 0:
        return False
    li = rows if idx is None else idx[rows]
    handled[li] = True
    if li[-1] - li[0] + 1 == li.size:
        ln = LineRange(line0 + 1 + int(li[0]), li.size)
    else:
        ln = line0 + 1 + li.astype(np.int64)
    la = local.get(tp.key)
    if la is None:
        la = local[tp.key] = KeyAcc(tp.kind)
    la.lines += rows.size
    la.all_ln.append(ln)
    la.t.append(t[rows] if rows.size < t.size else t)
    la.h.append(h[rows] if rows.size < h.size else h)
    la.ln.append(ln)
    la.rt.append(None)
    if tp.stamp != "none":
        la.n_stamped += rows.size
        if tp.stamp == "iso":
            la.n_iso += rows.size
    else:
        la.n_unstamped += rows.size
    return True


def nmea_fast(buf, line0, allow_missing_checksum, local, only_key, ctx=None):
    """Fixed-layout pass over a chunk: returns (starts, ends, nlines, rest).

    ``rest`` holds the indices of the lines left to the general scan (None: all of them;
    empty: none, and then ``starts`` and ``ends`` are None).
    Accepted samples go into ``local`` (per key, one array per group).
    """
    first_nl = int(np.argmax(buf[: 1 << 16] == 10)) if buf.size else -1
    P = first_nl + 1
    n_exp = buf.size // P if P > 1 else 0
    if P > 8 and buf[first_nl] == 10 and n_exp * P == buf.size and n_exp >= _FAST_MIN \
            and bool(np.all(buf[P - 1::P] == 10)):
        # rows of equal length: one template over the whole piece. Rows that match it have
        # their only newline at the end, so when all match, no line hides inside a row;
        # otherwise the newlines are counted before the rows are taken as the lines.
        res = _fast_group(buf.reshape(n_exp, P), P - 1, P, allow_missing_checksum, only_key, ctx)
        all_ok = res is not None and bool(res[1].all())
        if all_ok or int(np.count_nonzero(buf == 10)) == n_exp:
            handled = np.zeros(n_exp, dtype=bool)
            if res is not None and _commit_fast(local, *res, None, line0, handled) and all_ok:
                return None, None, n_exp, np.zeros(0, dtype=np.int64)  # every line taken: no bounds needed
            starts = np.arange(n_exp, dtype=np.int64) * P
            ends = starts + (P - 1)
            if res is None or not handled.any():
                return starts, ends, n_exp, None
            return starts, ends, n_exp, np.flatnonzero(~handled)
        del res
    starts, ends = _line_bounds(buf)
    nlines = starts.size
    if nlines < _FAST_MIN:
        return starts, ends, nlines, None
    Lr = ends - starts
    cnt = np.bincount(np.minimum(Lr, 512))
    cnt[512:] = 0
    order = np.argsort(cnt)[::-1][:4]
    groups = [int(L) for L in order if cnt[L] >= max(_FAST_MIN, nlines // 20) and L >= 8]
    if not groups:
        return starts, ends, nlines, None
    from numpy.lib.stride_tricks import as_strided

    handled = np.zeros(nlines, dtype=bool)
    any_done = False
    for L in groups:
        idx = np.flatnonzero(Lr == L)
        V = as_strided(buf, shape=(buf.size - L + 1, L), strides=(1, 1))
        res = _fast_group(V[starts[idx]], L, L, allow_missing_checksum, only_key, ctx)
        if res is not None:
            any_done |= _commit_fast(local, *res, idx, line0, handled)
        del res
    if not any_done:
        return starts, ends, nlines, None
    return starts, ends, nlines, np.flatnonzero(~handled)
