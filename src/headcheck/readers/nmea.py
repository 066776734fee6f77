"""NMEA 0183 heading reader: the general vectorised scan, chunk by chunk, behind the
fixed-layout fast path of :mod:`.nmea_fixed`.

Heading sentences: ``$--HDT``, ``$--THS`` (mode A only), ``$PSXN,23``, ``$PASHR`` and the
magnetic ``$--HDG`` (true = sensor + deviation + variation, east positive; without a
variation field the ``magnetic_variation_deg`` option is needed) and ``$--HDM`` (needs the
option). With several heading sentence types in a file and no ``sentence``/``talker`` choice,
the first present of HDT, THS, PSXN23, PASHR, HDG, HDM is taken (the most frequent address of
that type): the log's ``source``/``address`` say which, the others are counted in ``skipped``.

Logger lines are ``[label] stamp [label] $sentence`` (:mod:`.stamps`); the stamp form is
detected once per file (or given by ``time_format``). Block records: a stamped line followed
by sentence lines with no stamp of their own; those take the record's stamp (``records``:
auto when at least a fifth of the sentence lines lack a stamp). Raw serial NMEA (no logger
stamps): ``start_time`` + ``rate`` when both are given, else the sentences' own UTC times
(``$PASHR`` time field; sentences without a time take the latest ``$--GGA``/``$--RMC``/
``$--ZDA``/``$PASHR`` time before them, plus k/``rate`` for the k-th after it), dated by
``$--ZDA``/``$--RMC`` (else by ``start_time``'s date).

Skipped lines are counted under their sentence address (other sentences and other talkers,
e.g. ``TIROT``, ``GPHDT``), ``blank``, and ``continuation`` (record lines without their own
stamp that are not of the chosen sentence); :func:`skipped_by_reason` groups them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .._threads import run
from ..errors import InputError
from ._bytes import (CHUNK_BYTES, _HEX, _col, _compact_lines, _iter_file_chunks, _next_newline, _pop_concat, _rate_times,
                     _strip, _to_seconds, _wrap360, parse_decimal)
from ._log import HeadingLog
from ._slab import Slab
from ._tally import Code, Reason, Tally, invalid_mode, _clean_counts, _ln_concat, _repair_order
from .navigation import NavParts, build_navigation, nav_type, parse_navigation, sentence_clock
from .nmea_fixed import HEADING_TYPES, KeyAcc, key_kind, nmea_fast, shift_lines
from .stamps import StampForm, TimeOfDay, detect_stamp_form, numeric_time_unit, split_prefix, stamp_bounds

__all__ = ["read_nmea", "nmea_chunk", "choose_key", "NmeaScan", "skipped_by_reason", "CONTINUATION"]

#: A chunk is parsed in pieces of about this many bytes (per-piece temporaries stay in cache).
_PIECE_BYTES = 4 << 20
#: Samples from which the stamps and the headings are concatenated on two threads (12 h at
#: 100 Hz: 16 -> 10 ms at the end of the read, when the pool is idle).
_CONCAT_APART = 1 << 18
#: Skip reason of block-record lines (no stamp of their own) not of the chosen sentence.
CONTINUATION = "continuation"
#: Block records are assumed (``records=None``) when at least this fraction of the sentence
#: lines carry no stamp of their own (a logger that loses a stamp now and then stays below).
RECORD_FRACTION = 0.2
#: Sentence types whose own UTC time dates raw serial logs.
_CLOCK_TYPES = ("GGA", "RMC", "ZDA", "PASHR")
#: How many stamped lines the stamp form and the label layout are detected from.
_DETECT_LINES = 50


@dataclass
class NmeaScan:
    """State of one NMEA read across chunks and pieces: options, the stamp form and label
    layout once detected, the record stamp carried over, and the navigation/clock sentences.

    A reader that calls :func:`nmea_chunk` chunk by chunk creates one and passes it to every
    call (``ctx=``), so the form and the record stamps carry across chunks.
    """

    path: str = "<nmea>"
    time_format: str | None = None
    year: int | None = None
    navigation: bool = False
    form: StampForm | None = None
    labels: bool | None = None
    nav: NavParts | None = None
    clock: NavParts = field(default_factory=NavParts)
    carry_ln: int = 0  # the last stamped line so far and its stamp (record stamp of the next)
    carry_t: float = math.nan
    n_stamped: int = 0  # sentence lines with / without a stamp of their own
    n_unstamped: int = 0
    unst_skipped: dict = field(default_factory=dict)  # key -> skipped lines without own stamp
    slab: Slab | None = None  # where the fixed-layout pass puts the samples of a file read whole

    def __post_init__(self):
        if self.navigation and self.nav is None:
            self.nav = NavParts()

    def detect(self, prefixes, line=None):
        """Stamp form and label layout from line prefixes (bytes before ``$``); sets both.

        Label words are assumed when most prefixes hold words besides the stamp; the form is
        the most frequent among the prefixes that name one (an ambiguous or unknown form
        raises :class:`InputError` only when none does)."""
        texts, n_lab, n = [], 0, 0
        for p in prefixes:
            st = bytes(p).strip(b" \t,;\r")
            if not st:
                continue
            n += 1
            sp = split_prefix(bytes(p))
            stamp = bytes(p)[sp[0]:sp[1]] if sp else b""
            if stamp != st:
                n_lab += 1
            texts.append((stamp, st))
        if n == 0:
            return self.form
        self.labels = 2 * n_lab > n
        if self.time_format is not None:
            self.form = detect_stamp_form("", time_format=self.time_format, year=self.year, path=self.path, line=line)
            return self.form
        forms, first_err = {}, None
        for stamp, st in texts:
            txt = stamp if self.labels else st
            if not txt:
                continue
            try:
                f = detect_stamp_form(txt, year=self.year, path=self.path, line=line)
            except InputError as exc:
                if first_err is None or "ambiguous" in exc.problem:
                    first_err = exc
                continue
            forms.setdefault(f.name, [f, 0])[1] += 1
        if not forms:
            if first_err is not None:
                raise first_err
            return None
        self.form = max(forms.values(), key=lambda v: v[1])[0]
        return self.form

    def fast_ok(self, key, kind, stamped: bool) -> bool:
        """May the fixed-layout pass take lines of this key? (``$PASHR`` goes to the general
        scan when its navigation fields or, unstamped, its own time are needed.)"""
        return not (kind == "PASHR" and (self.navigation or not stamped))

    def record_lookup(self, table, ln):
        """Record stamp of lines ``ln``: the stamp of the latest stamped line before each."""
        TL, TT = table
        k = np.searchsorted(TL, ln) - 1
        out = np.where(k >= 0, TT[np.maximum(k, 0)] if TT.size else math.nan, self.carry_t)
        return out.astype(np.float64)


def skipped_by_reason(log: HeadingLog) -> dict:
    """Group a NMEA log's ``skipped`` counts by reason: ``other_sentence`` (types other than the
    chosen one), ``other_talker`` (the chosen type from another talker), ``blank``,
    ``continuation``."""
    out: dict[str, int] = {}
    for k, v in log.skipped.items():
        if k in (Reason.BLANK, CONTINUATION):
            r = str(k)
        elif key_kind(k) is not None and key_kind(k) == key_kind(log.address or ""):
            r = "other_talker"
        else:
            r = "other_sentence"
        out[r] = out.get(r, 0) + int(v)
    return out


def nmea_chunk(buf: np.ndarray, line0: int, allow_missing_checksum: bool, accs: dict,
               bad: Tally, skipped: dict, only_key: str | None = None, pre_ln: list | None = None,
               ctx: NmeaScan | None = None) -> int:
    """Process one chunk of complete lines; update accumulators. Returns the number of lines.

    Lines that fit a fixed layout (see :func:`nmea_fast`) are parsed at fixed columns; the
    others go through the general scan (:func:`_nmea_general`). Per key, the samples of both
    are merged back into line order, so the result is that of the general scan alone.
    ``ctx`` carries the stamp form and record stamps across calls (a new one if None).
    """
    if ctx is None:
        ctx = NmeaScan()
    if buf.size == 0:
        return 0
    if buf.size > 2 * _PIECE_BYTES:
        # pieces at line ends, in order: per-line results, merged in line order, are the same
        total = 0
        for a, b in _piece_bounds(buf):
            total += _nmea_piece(buf[a:b], line0 + total, allow_missing_checksum, accs, bad, skipped,
                                 only_key, pre_ln, ctx)
        return total
    return _nmea_piece(buf, line0, allow_missing_checksum, accs, bad, skipped, only_key, pre_ln, ctx)


def _piece_bounds(buf) -> list:
    """``(start, end)`` of the pieces of a chunk: about :data:`_PIECE_BYTES` each, cut after a
    newline, no last piece under half that size (one piece when the chunk is at most twice it)."""
    if buf.size <= 2 * _PIECE_BYTES:
        return [(0, buf.size)] if buf.size else []
    out = []
    pos = 0
    while pos < buf.size:
        nl = _next_newline(buf, pos + _PIECE_BYTES)
        end = nl + 1 if nl >= 0 else buf.size
        if buf.size - end < _PIECE_BYTES // 2:
            end = buf.size  # no small last piece
        out.append((pos, end))
        pos = end
    return out


#: Pieces of one file parsed ahead on the pool (per worker thread), waiting to be merged.
_AHEAD_PER_WORKER = 2


def _independent(ctx: NmeaScan) -> bool:
    """Does what a piece adds depend on nothing carried from the pieces before it? True once
    the stamp form is fixed while no line lacks a stamp of its own (no record stamp is carried)
    and no navigation is read: the rule for parsing the next piece apart (on the file's state)
    and for taking its result (on the piece's own state)."""
    return ctx.form is not None and ctx.n_unstamped == 0 and not ctx.unst_skipped and ctx.nav is None


def _scan_file(path, chunk_bytes, allow_missing_checksum, accs, bad, skipped, pre_ln, ctx: NmeaScan,
               only_key=None) -> int:
    """:func:`nmea_chunk` over every chunk of the file; returns the number of lines.

    While the scan state is :func:`_independent` (from the piece that fixed the stamp form on),
    the next pieces are parsed ahead on the readers' pool (:mod:`._pool`), each from line 0
    into its own accumulators and a copy of the scan state (:func:`_fork_piece`), and merged
    here in line order with their line numbers shifted (:func:`_merge_fork`). A piece whose own
    state is not independent (it holds a line without a stamp of its own, which takes the
    record stamp carried from before) or whose parse failed is parsed again here, in order,
    with the real state; the pieces after it are parsed here too while the state is not
    independent. Navigation reads stay sequential.
    """
    from collections import deque

    from . import _pool

    nw = _pool.workers()
    pending: deque = deque()
    lines = 0

    def settle():
        nonlocal lines
        piece, fut = pending.popleft()
        try:
            res = fut.result()
        except Exception:
            res = None  # parsed again below, in order: the same error, at its place
        if res is not None and _independent(res[5]):
            lines += _merge_fork(res, lines, accs, bad, skipped, pre_ln, ctx)
        else:
            lines += _nmea_piece(piece, lines, allow_missing_checksum, accs, bad, skipped, only_key, pre_ln, ctx)

    for buf, _ in _iter_file_chunks(path, chunk_bytes, count_lines=False):
        for a, b in _piece_bounds(buf):
            piece = buf[a:b]
            if nw > 1 and _independent(ctx):
                proto = NmeaScan(path=ctx.path, time_format=ctx.time_format, year=ctx.year, form=ctx.form,
                                 labels=ctx.labels, slab=ctx.slab)
                pending.append((piece, _pool.submit(_fork_piece, piece, allow_missing_checksum, only_key, proto)))
                while len(pending) > _AHEAD_PER_WORKER * nw:
                    settle()
                continue
            while pending:
                settle()
            lines += _nmea_piece(piece, lines, allow_missing_checksum, accs, bad, skipped, only_key, pre_ln, ctx)
        del buf
    while pending:
        settle()
    return lines


def _fork_piece(piece, allow_missing_checksum, only_key, ctx: NmeaScan):
    """One piece parsed apart from line 0: ``(lines, accs, bad, skipped, pre_ln, ctx)``."""
    accs: dict = {}
    bad = Tally()
    skipped: dict = {}
    pre_ln: list = []
    n = _nmea_piece(piece, 0, allow_missing_checksum, accs, bad, skipped, only_key, pre_ln, ctx)
    return n, accs, bad, skipped, pre_ln, ctx


def _merge_fork(res, line0, accs, bad, skipped, pre_ln, ctx: NmeaScan) -> int:
    """Merge a :func:`_fork_piece` result as if its lines came after ``line0`` lines: what
    :func:`_nmea_piece` would have added to the accumulators and the scan state."""
    n, f_accs, f_bad, f_skipped, f_pre, fctx = res
    for key, la in f_accs.items():
        accs.setdefault(key, KeyAcc(la.kind)).extend(la, line0)
    bad.merge(f_bad.shifted(line0))
    for k, v in f_skipped.items():
        skipped[k] = skipped.get(k, 0) + v
    pre_ln.extend(shift_lines(p, line0) for p in f_pre)
    ctx.n_stamped += fctx.n_stamped
    ctx.n_unstamped += fctx.n_unstamped
    if fctx.carry_ln > 0:  # set by the piece (its line numbers start at 1)
        ctx.carry_ln, ctx.carry_t = fctx.carry_ln + line0, fctx.carry_t
    return n


def _parts_concat(parts, sizes, fill):
    """Concatenate parts where None stands for ``fill`` repeated to the matching size."""
    if all(p is None for p in parts):
        return None
    return np.concatenate([np.full(n, fill) if p is None else p for p, n in zip(parts, sizes)])


def _nmea_piece(buf, line0, allow_missing_checksum, accs, bad, skipped, only_key, pre_ln, ctx) -> int:
    """:func:`nmea_chunk` on one piece of complete lines."""
    if buf.size == 0:
        return 0
    local: dict[str, KeyAcc] = {}
    starts, ends, nlines, rest = nmea_fast(buf, line0, allow_missing_checksum, local, only_key, ctx)
    if nlines == 0:
        return 0
    n_fast = {k: len(la.t) for k, la in local.items()}
    fast_st = sum(la.n_stamped for la in local.values())
    fast_un = sum(la.n_unstamped for la in local.values())
    ctx.n_stamped += fast_st
    ctx.n_unstamped += fast_un
    fast_stamps = None
    fast_last = None
    if fast_st:
        def fast_stamps():
            """(line numbers, stamps) of the fast path's stamped rows, built only when needed."""
            tl, ll = [], []
            for la in local.values():
                for tp, lp in list(zip(la.t, la.ln))[:n_fast.get(la_key[id(la)], 0)]:
                    if tp.size and np.isfinite(tp[0]):
                        tl.append(tp)
                        ll.append(_ln_concat([lp]))
            ln_, t_ = np.concatenate(ll), np.concatenate(tl)
            o = np.argsort(ln_, kind="stable")
            return ln_[o], t_[o]

        la_key = {id(la): k for k, la in local.items()}
        for la in local.values():
            for tp, lp in zip(la.t, la.ln):
                if tp.size and np.isfinite(tp[0]):
                    lastln = (lp.start + lp.n - 1) if hasattr(lp, "start") else int(lp[-1])
                    if fast_last is None or lastln > fast_last[0]:
                        fast_last = (lastln, float(tp[-1]))
    table = None
    last = None
    if rest is None or rest.size:
        if rest is None:
            sub, s2, e2, ln2 = buf, starts, ends, line0 + 1 + np.arange(nlines, dtype=np.int64)
        elif rest.size * 2 < nlines:
            sub, s2, e2 = _compact_lines(buf, starts[rest], ends[rest])
            ln2 = line0 + 1 + rest.astype(np.int64)
        else:
            sub, s2, e2, ln2 = buf, starts[rest], ends[rest], line0 + 1 + rest.astype(np.int64)
        table, last = _nmea_general(sub, s2, e2, ln2, allow_missing_checksum, local, bad, skipped, only_key,
                                    pre_ln, ctx, fast_stamps, fast_un)
    if table is None and fast_un and (fast_st or math.isfinite(ctx.carry_t)):
        table = fast_stamps() if fast_st else (np.zeros(0, dtype=np.int64), np.zeros(0))
    if table is not None and fast_un:
        for key, la in local.items():  # unstamped fast-path groups take their record stamps
            for i in range(n_fast.get(key, 0)):
                tp = la.t[i]
                if tp.size and not np.isfinite(tp[0]):
                    la.rt[i] = ctx.record_lookup(table, _ln_concat([la.ln[i]]))
    # the last stamped line of the piece: record stamp of the next piece's first lines
    cands = []
    if table is not None and table[0].size:
        cands.append((int(table[0][-1]), float(table[1][-1])))
    if last is not None:
        cands.append(last)
    if fast_last is not None:
        cands.append(fast_last)
    if cands:
        ctx.carry_ln, ctx.carry_t = max(cands)
    for key, la in local.items():
        if len(la.ln) > 1:  # the fast path's groups and the general scan's lines, into line order
            ln = _ln_concat(la.ln)
            order = np.argsort(ln, kind="stable")
            rt = _parts_concat(la.rt, [p.size for p in la.t], math.nan)
            la.t, la.h, la.ln = [np.concatenate(la.t)[order]], [np.concatenate(la.h)[order]], [ln[order]]
            la.rt = [None if rt is None else rt[order]]
            if la.novar:
                la.novar = [np.concatenate(la.novar)[order]]
        accs.setdefault(key, KeyAcc(la.kind)).extend(la)
    return nlines


def _iso_shaped(buf, s, e):
    return ((e - s) >= 19) & (buf.take(s + 4, mode="clip") == 45) & (buf.take(s + 13, mode="clip") == 58)


def _signed_field(buf, field_bounds, rows, j, pos=ord("E"), neg=ord("W")):
    """Field j (decimal) with the E/W letter of field j+1: (value, given, bad)."""
    fs, fe, fh = (a[rows] for a in field_bounds(j))
    ls, le, lh = (a[rows] for a in field_bounds(j + 1))
    v, ok = parse_decimal(buf, fs, fe, width=16)
    L = le - ls
    c = np.where(L == 1, _col(buf, ls, 0, L), 0)
    empty = ~fh | (fe <= fs)
    given = ~empty & ok & lh & ((c == pos) | (c == neg))
    bad = ~empty & ~given
    v = np.where(c == neg, -v, v)
    return np.where(given, v, 0.0), given, bad


def _nmea_general(buf, starts, ends, lineno, allow_missing_checksum, accs, bad, skipped, only_key, pre_ln,
                  ctx: NmeaScan, fast_stamps=None, fast_unstamped=0):
    """The general scan over the given lines (raw bounds; line numbers ``lineno``).

    Returns ``(table, last)``: ``table`` = (line numbers, stamps) of every stamped sentence
    line of the piece (with the fast path's ``fast_stamps``) when the piece has lines
    without a stamp of their own (for their record stamps), else None; ``last`` = (line,
    stamp) of the last stamped line scanned here, or None."""
    starts, ends, live, dollar, has_d = _sentence_starts(buf, starts, ends, lineno, bad, skipped)
    S_s, S_e, S_has, table, last, T_all, ok_all = _line_stamps(buf, starts, dollar, has_d, lineno, ctx,
                                                               fast_stamps, fast_unstamped)
    good, body_end = _checksums(buf, ends, dollar, has_d, live, lineno, allow_missing_checksum, bad, pre_ln)
    if not good.any():
        return table, last
    gi = np.flatnonzero(good)
    d = dollar[gi]
    be = body_end[gi]
    field_bounds = _field_locator(buf, d, be)
    ukeys, inv, too_long = _address_keys(buf, field_bounds, gi, lineno, bad)
    for ui, ku in enumerate(ukeys):
        key = np.array([ku], dtype=np.uint64).view("S8")[0].decode("ascii", errors="replace")
        sel = (inv == ui) & ~too_long
        cnt = int(sel.sum())
        if cnt == 0:
            continue
        rows = np.flatnonzero(sel)
        li = gi[rows]
        ln = lineno[li]
        stamped = S_has[li]
        kind = key_kind(key)
        nk = nav_type(key)
        if nk is not None and only_key is None and (ctx.nav is not None or (nk in _CLOCK_TYPES and not stamped.all())):
            _navigation_rows(buf, ctx, key, nk, d[rows], be[rows], ln, stamped, li, S_s, S_e, T_all, ok_all, table)
        if kind is None or (only_key is not None and key != only_key):
            skipped[key] = skipped.get(key, 0) + cnt
            nu = cnt - int(stamped.sum())
            if nu:
                ctx.unst_skipped[key] = ctx.unst_skipped.get(key, 0) + nu
            continue
        acc = accs.setdefault(key, KeyAcc(kind))
        acc.lines += cnt
        acc.all_ln.append(ln)
        val, reason, novar = _heading_values(buf, field_bounds, rows, kind, acc, ln)
        _keep_samples(buf, ctx, acc, val, reason, novar, rows, li, ln, stamped, S_s, S_e, T_all, ok_all, table)
    return table, last


def _sentence_starts(buf, starts, ends, lineno, bad, skipped):
    """Strip the lines, count the blank ones, find each line's first '$' (none: malformed)."""
    nlines = starts.size
    starts, ends = _strip(buf, starts, ends)
    blank = ends <= starts
    if blank.any():
        skipped[Reason.BLANK] = skipped.get(Reason.BLANK, 0) + int(blank.sum())
    live = ~blank
    # first '$' in the line
    dpos = np.flatnonzero(buf == 36)
    k = np.searchsorted(dpos, starts)
    kk = np.minimum(k, max(dpos.size - 1, 0))
    dollar = dpos[kk] if dpos.size else np.zeros(nlines, dtype=np.int64)
    has_d = (k < dpos.size) & (dollar < ends) & live
    bad.add(Reason.MALFORMED, lineno[live & ~has_d])
    return starts, ends, live, dollar, has_d


def _line_stamps(buf, starts, dollar, has_d, lineno, ctx: NmeaScan, fast_stamps, fast_unstamped):
    """Each line's logger stamp bounds (the form detected once) and the stamps the record times need."""
    nlines = starts.size
    # logger stamps of the sentence lines: the text before '$' (label words aside)
    di = np.flatnonzero(has_d)
    S_s = np.zeros(nlines, dtype=np.int64)
    S_e = np.zeros(nlines, dtype=np.int64)
    S_has = np.zeros(nlines, dtype=bool)
    table, last = None, None
    T_all = ok_all = None
    if di.size:
        ps, pe = _strip(buf, starts[di], dollar[di], b" \t,;")
        pref = pe > ps
        if ctx.form is None and pref.any():
            sel = np.flatnonzero(pref)[:_DETECT_LINES]
            ctx.detect([buf[starts[di[i]]:dollar[di[i]]].tobytes() for i in sel], line=int(lineno[di[sel[0]]]))
        if ctx.labels:
            ss, se, hs = stamp_bounds(buf, starts[di], dollar[di])
        else:
            ss, se, hs = ps, pe, pref
        S_s[di], S_e[di], S_has[di] = ss, se, hs
        n_st = int(hs.sum())
        ctx.n_stamped += n_st
        ctx.n_unstamped += di.size - n_st
        if n_st and ctx.form is None:  # stamps but no form could be named (label-free words)
            ctx.form = StampForm("epoch")
        if n_st and ((n_st < di.size) or fast_unstamped):
            # lines without their own stamp here: every stamp of the piece is needed
            T_all = np.full(nlines, np.nan)
            ok_all = np.zeros(nlines, dtype=bool)
            wi = di[hs]
            tv, tok = ctx.form.parse(buf, ss[hs], se[hs])
            T_all[wi], ok_all[wi] = tv, tok
            TL, TT = lineno[wi], tv
            if fast_stamps is not None:
                FL, FT = fast_stamps()
                TL = np.concatenate([TL, FL])
                TT = np.concatenate([TT, FT])
                o = np.argsort(TL, kind="stable")
                TL, TT = TL[o], TT[o]
            table = (TL, TT)
        elif n_st:
            w = di[hs][-1]
            tv, _ = ctx.form.parse(buf, S_s[w:w + 1], S_e[w:w + 1])
            last = (int(lineno[w]), float(tv[0]))
        elif fast_stamps is not None:
            table = fast_stamps()
        elif math.isfinite(ctx.carry_t):
            table = (np.zeros(0, dtype=np.int64), np.zeros(0))
    return S_s, S_e, S_has, table, last, T_all, ok_all


def _checksums(buf, ends, dollar, has_d, live, lineno, allow_missing_checksum, bad, pre_ln):
    """Verify the ``*hh`` checksums: ``(good, body_end)``, the lines that pass and where each body ends."""
    nlines = ends.size
    # last '*' in the line, after the '$'
    spos = np.flatnonzero(buf == 42)
    k2 = np.searchsorted(spos, ends) - 1
    star = spos[np.maximum(k2, 0)] if spos.size else np.zeros(nlines, dtype=np.int64)
    has_s = has_d & (k2 >= 0) & (star > dollar)
    body_end = np.where(has_s, star, ends)
    # checksum: XOR of the bytes strictly between '$' and '*'
    good = has_d.copy()
    if has_s.any():
        a = dollar[has_s] + 1
        b = star[has_s]
        ind = np.empty(2 * a.size, dtype=np.int64)
        ind[0::2] = a
        ind[1::2] = b
        x = np.bitwise_xor.reduceat(buf, ind)[0::2]
        x = np.where(b > a, x, 0).astype(np.int16)
        ee = ends[has_s]
        h1 = _HEX[buf[np.minimum(b + 1, buf.size - 1)]]
        h2 = _HEX[buf[np.minimum(b + 2, buf.size - 1)]]
        fmt = (ee - b == 3) & (h1 >= 0) & (h2 >= 0)
        given = h1 * 16 + h2
        cs_ok = fmt & (given == x)
        ln_s = lineno[has_s]
        bad.add(Reason.BAD_CHECKSUM, ln_s[~cs_ok])
        g = good[has_s]
        g &= cs_ok
        good[has_s] = g
    no_s = has_d & ~has_s
    if not allow_missing_checksum:
        bad.add(Reason.MISSING_CHECKSUM, lineno[no_s])
        good &= ~no_s
    if pre_ln is not None:
        pre = np.flatnonzero(live & ~good)
        if pre.size:
            pre_ln.append(lineno[pre])
    return good, body_end


def _field_locator(buf, d, be):
    """``field_bounds(fidx)`` of the sentence bodies ``buf[d:be]`` (from the commas inside them)."""
    # commas
    cpos = np.flatnonzero(buf == 44)
    ci = np.searchsorted(cpos, d)
    cend = np.searchsorted(cpos, be)  # commas at index ci..cend-1 are inside the body
    ncomma = cend - ci

    def field_bounds(fidx):
        """Start/end of 0-based field fidx (address = 0); valid where enough commas."""
        has = ncomma >= fidx
        if fidx == 0:
            fs = d + 1
        else:
            fs = cpos[np.minimum(ci + fidx - 1, max(cpos.size - 1, 0))] + 1 if cpos.size else d + 1
        nxt = ci + fidx
        fe = np.where(nxt < cend, cpos[np.minimum(nxt, max(cpos.size - 1, 0))] if cpos.size else be, be)
        return np.where(has, fs, d + 1), np.where(has, fe, d + 1), has

    return field_bounds


def _address_keys(buf, field_bounds, gi, lineno, bad):
    """Sentence address of each line as an 8-byte key (``$PSXN`` with field 1): ``(ukeys, inv, too_long)``."""
    a_s, a_e, _ = field_bounds(0)
    alen = a_e - a_s
    W = 8
    mat = np.zeros((gi.size, W), dtype=np.uint8)
    for j in range(W):
        mat[:, j] = _col(buf, a_s, j, alen)
    f1_s, f1_e, f1_has = field_bounds(1)
    # PSXN: key includes field 1 (e.g. PSXN23)
    is_psxn = (alen == 4) & (mat[:, 0] == ord("P")) & (mat[:, 1] == ord("S")) & (mat[:, 2] == ord("X")) & (mat[:, 3] == ord("N"))
    if is_psxn.any():
        f1len = np.where(is_psxn & f1_has, np.minimum(f1_e - f1_s, W - 4), 0)
        for j in range(W - 4):
            mat[:, 4 + j] = np.where(is_psxn, _col(buf, f1_s, j, f1len), mat[:, 4 + j])
    too_long = alen > W
    bad.add(Reason.MALFORMED, lineno[gi[too_long]])
    keys_u = mat.view(np.uint64).ravel()
    if keys_u.size and np.all(keys_u == keys_u[0]):
        ukeys, inv = keys_u[:1], np.zeros(keys_u.size, dtype=np.int64)
    else:
        ukeys, inv = np.unique(keys_u, return_inverse=True)
    inv = inv.ravel()
    return ukeys, inv, too_long


def _heading_values(buf, field_bounds, rows, kind, acc: KeyAcc, ln):
    """Heading field of one key's lines: ``(val, reason, novar)`` (HDG corrected, THS modes checked)."""
    fidx = HEADING_TYPES[kind]
    fs, fe, fhas = field_bounds(fidx)
    fs, fe, fhas = fs[rows], fe[rows], fhas[rows]
    fs, fe = _strip(buf, fs, fe, b" ")
    empty = fhas & (fe <= fs)
    val, vok = parse_decimal(buf, fs, fe, width=16)
    # literal nan / NaN
    L3 = fe - fs
    c0 = _col(buf, fs, 0, L3) | 32
    c1 = _col(buf, fs, 1, L3) | 32
    c2 = _col(buf, fs, 2, L3) | 32
    isnan = (L3 == 3) & (c0 == ord("n")) & (c1 == ord("a")) & (c2 == ord("n"))
    reason = np.zeros(rows.size, dtype=np.int8)  # 0 ok
    reason[~fhas | (~vok & ~empty & ~isnan)] = Code.MALFORMED
    reason[(reason == 0) & empty] = Code.EMPTY
    reason[(reason == 0) & isnan] = Code.NAN
    oor = vok & ~((val >= 0.0) & (val <= 360.0))
    reason[(reason == 0) & oor] = Code.OUT_OF_RANGE
    novar = None
    if kind == "HDG":
        # true = sensor + deviation + variation (E positive); absent deviation is 0
        dev, _, dbad = _signed_field(buf, field_bounds, rows, 2)
        var, vgiven, vbad = _signed_field(buf, field_bounds, rows, 4)
        reason[(reason == 0) & (dbad | vbad)] = Code.MALFORMED
        val = val + dev + var
        novar = ~vgiven
    elif kind == "HDM":
        novar = np.ones(rows.size, dtype=bool)
    if kind == "THS":
        ms, me, mhas = field_bounds(2)
        ms, me, mhas = ms[rows], me[rows], mhas[rows]
        ml = me - ms
        mc = _col(buf, ms, 0, ml)
        modeok = mhas & (ml == 1) & (mc == ord("A"))
        badmode = (reason == 0) & ~modeok
        if badmode.any():
            lab = np.where(mhas & (ml == 1), mc, 0)
            for code in np.unique(lab[badmode]):
                name = chr(code) if 32 < code < 127 else "missing"
                if name == ",":
                    name = "missing"
                acc.tally.add(invalid_mode(name), ln[badmode & (lab == code)])
            reason[badmode] = Code.OTHER
    return val, reason, novar


def _keep_samples(buf, ctx: NmeaScan, acc: KeyAcc, val, reason, novar, rows, li, ln, stamped, S_s, S_e, T_all,
                  ok_all, table):
    """Stamp one key's lines, tally the rejected ones and append the kept samples to ``acc``."""
    tt = np.full(rows.size, np.nan)
    if stamped.any():
        if T_all is not None:
            tv, tok = T_all[li[stamped]], ok_all[li[stamped]]
        else:
            tv, tok = ctx.form.parse(buf, S_s[li[stamped]], S_e[li[stamped]])
        tt[stamped] = tv
        r = reason[stamped]
        r[(r == 0) & ~tok] = Code.BAD_TIME
        reason[stamped] = r
        if ctx.form.name in ("iso8601", "epoch"):
            acc.n_iso += int((tok & _iso_shaped(buf, S_s[li[stamped]], S_e[li[stamped]])).sum())
        else:
            acc.n_iso += int(tok.sum())
        acc.n_stamped += int(stamped.sum())
    acc.n_unstamped += rows.size - int(stamped.sum())
    acc.tally.add_codes(reason, ln)
    keep = reason == 0
    # unstamped samples: kept with NaN time for now (resolved at the end)
    acc.t.append(tt[keep])
    acc.h.append(val[keep])
    acc.ln.append(ln[keep])
    if table is not None and not stamped.all():
        rt = np.full(rows.size, np.nan)
        rt[~stamped] = ctx.record_lookup(table, ln[~stamped])
        acc.rt.append(rt[keep])
    else:
        acc.rt.append(None)
    if novar is not None:
        acc.novar.append(novar[keep])


def _navigation_rows(buf, ctx, key, nk, d, be, ln, stamped, li, S_s, S_e, T_all, ok_all, table):
    """Parse navigation (or clock) sentences of one key; collect them in ctx."""
    parsed = parse_navigation(nk, buf, d, be)
    t_own = np.full(ln.size, np.nan)
    if stamped.any():
        if T_all is not None:
            tv, tok = T_all[li[stamped]], ok_all[li[stamped]]
        else:
            tv, tok = ctx.form.parse(buf, S_s[li[stamped]], S_e[li[stamped]])
        t_own[stamped] = np.where(tok, tv, np.nan)
    rt = np.full(ln.size, np.nan)
    if table is not None and not stamped.all():
        rt[~stamped] = ctx.record_lookup(table, ln[~stamped])
    parsed["t_rec"] = rt
    parsed["own_stamp"] = stamped
    if ctx.nav is not None:
        ctx.nav.add(key, nk, ln, t_own, parsed)
    if nk in _CLOCK_TYPES and not stamped.all():
        u = ~stamped
        ctx.clock.add(key, nk, ln[u], t_own[u], {"tod": parsed["tod"][u], "day": parsed["day"][u],
                                                "reason": parsed["reason"][u]})


def _norm_sentence(sentence, path) -> str:
    if not isinstance(sentence, str) or not sentence.strip():
        raise InputError(path, f"sentence must be a sentence name such as 'HDT', 'INHDT', 'PASHR', 'PSXN23', "
                         f"got {sentence!r}")
    return sentence.strip().upper().replace(",", "").replace("$", "")


def _norm_talker(talker, path) -> str | None:
    if talker is None:
        return None
    if not isinstance(talker, str) or len(talker.strip()) != 2 or not talker.strip().isalnum():
        raise InputError(path, f"talker must be two letters such as 'IN', 'HE', 'GP', got {talker!r}")
    return talker.strip().upper()


def choose_key(accs: dict, sentence: str | None, path, bad: "Tally | None" = None, talker: str | None = None) -> str:
    """The heading address to read: ``sentence`` (a type such as ``"HDT"`` or a full address
    such as ``"INHDT"``) and ``talker`` (``"IN"``) narrow the candidates; without them the first
    type present of :data:`HEADING_TYPES` (its most frequent address) is taken."""
    if not accs:
        rej = bad.result()[0] if bad is not None else {}
        first = min((v[0] for v in bad.first.values() if v), default=None) if bad is not None else None
        extra = f"; rejected lines: {rej}" if rej else ""
        raise InputError(path, f"no valid heading sentence (HDT, THS, PASHR, PSXN,23, HDG, HDM){extra}", line=first)
    talker = _norm_talker(talker, path)
    cands = list(accs)
    what = ""
    if sentence:
        want = _norm_sentence(sentence, path)
        if want in HEADING_TYPES:
            cands = [k for k in cands if accs[k].kind == want]
        elif key_kind(want) is not None:
            cands = [k for k in cands if k == want]
        else:
            raise InputError(path, f"sentence {sentence!r} is not a heading sentence "
                             f"(HDT, THS, PASHR, PSXN23, HDG, HDM, or an address such as INHDT)")
        what = f"{sentence} sentences"
    if talker is not None:
        cands = [k for k in cands if k[:2] == talker and not k.startswith("P")]
        what = f"{what or 'heading sentences'} from talker {talker}"
    if not cands:
        raise InputError(path, f"no {what} found (found: {', '.join(sorted(accs))})")
    if not sentence:
        order = list(HEADING_TYPES)
        best = min((accs[k] for k in cands), key=lambda a: order.index(a.kind)).kind
        cands = [k for k in cands if accs[k].kind == best]
    return max(cands, key=lambda k: (accs[k].lines, k))


def _check_options(path, rate, magnetic_variation_deg, records, navigation, year):
    if rate is not None:
        if isinstance(rate, bool) or not isinstance(rate, (int, float, np.integer, np.floating)) \
                or not math.isfinite(float(rate)) or not float(rate) > 0:
            raise InputError(path, f"rate must be a positive number of Hz, got {rate!r}")
    if magnetic_variation_deg is not None:
        v = magnetic_variation_deg
        if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)) \
                or not math.isfinite(float(v)) or abs(float(v)) > 180:
            raise InputError(path, f"magnetic_variation_deg must be degrees in [-180, 180] (east positive), got {v!r}")
    if records is not None and not isinstance(records, (bool, np.bool_)):
        raise InputError(path, f"records must be true, false or unset, got {records!r}")
    if not isinstance(navigation, (bool, np.bool_)):
        raise InputError(path, f"navigation must be true or false, got {navigation!r}")
    if year is not None and (isinstance(year, bool) or not isinstance(year, (int, np.integer)) or not 1 <= year <= 9999):
        raise InputError(path, f"year must be an integer in 1..9999, got {year!r}")


def _use_records(ctx: NmeaScan, records) -> bool:
    if records is not None:
        return bool(records)
    n = ctx.n_stamped + ctx.n_unstamped
    return ctx.n_stamped > 0 and ctx.n_unstamped >= 2 and ctx.n_unstamped >= RECORD_FRACTION * n


def _clock_table(ctx: NmeaScan, start_time, path):
    """(line numbers, absolute UTC seconds) of the unstamped time-bearing sentences, sorted;
    NaN where undated or unparsable."""
    ln, tod, day = ctx.clock.clock_rows()
    if ln.size == 0:
        return ln, np.zeros(0)
    default_day = math.floor(_to_seconds(start_time, path) / 86400.0) if start_time is not None else None
    reason = np.concatenate([p[4]["reason"] for p in ctx.clock.parts])
    tod = np.where(reason == 0, tod, np.nan)
    t = sentence_clock(ln, tod, day, default_day)
    o = np.argsort(ln, kind="stable")
    return ln[o], t[o]


def _read_nmea_body(path, *, sentence, talker, allow_missing_checksum, start_time, rate, time_format, year,
                    records, magnetic_variation_deg, navigation, chunk_bytes):
    accs: dict[str, KeyAcc] = {}
    bad = Tally()
    skipped: dict[str, int] = {}
    pre_ln: list = []
    ctx = NmeaScan(path=path, time_format=time_format, year=year, navigation=bool(navigation), slab=Slab())
    lines = _scan_file(path, chunk_bytes, allow_missing_checksum, accs, bad, skipped, pre_ln, ctx)
    if lines == 0:
        raise InputError(path, "empty file")
    key = choose_key(accs, sentence, path, bad, talker)
    use_rec = _use_records(ctx, records)
    for k, a in accs.items():
        if k != key:
            skipped[k] = skipped.get(k, 0) + a.lines
            if use_rec and a.n_unstamped:
                ctx.unst_skipped[k] = ctx.unst_skipped.get(k, 0) + a.n_unstamped
    if use_rec:
        for k, nu in ctx.unst_skipped.items():  # record lines of other sentences
            skipped[k] -= nu
            skipped[CONTINUATION] = skipped.get(CONTINUATION, 0) + nu
    acc = accs[key]
    acc.pre_ln = pre_ln
    tally = Tally()
    tally.merge(bad)
    tally.merge(acc.tally)
    stamped_file = ctx.n_stamped > 0
    if stamped_file:
        acc.all_ln.clear()  # only the rate-based times need the line numbers of the key
    sizes = [p.size for p in acc.t]
    if sum(sizes) >= _CONCAT_APART:  # (the last step of the read: its two copies at once)
        t, h = run([lambda: _pop_concat(acc.t, np.float64), lambda: _pop_concat(acc.h, np.float64)])
    else:
        t, h = _pop_concat(acc.t, np.float64), _pop_concat(acc.h, np.float64)
    rt = _parts_concat(acc.rt, sizes, math.nan)
    acc.rt.clear()
    if acc.kind in ("HDG", "HDM"):
        novar = np.concatenate(acc.novar) if acc.novar else np.zeros(0, dtype=bool)
        if novar.any():
            if magnetic_variation_deg is None:
                first = int(_ln_concat(acc.ln)[np.flatnonzero(novar)[0]])
                raise InputError(path, f"{key} is a magnetic heading and gives no magnetic variation: "
                                 f"give magnetic_variation_deg (degrees, east positive)", line=first)
            h = h + np.where(novar, float(magnetic_variation_deg), 0.0)  # true = magnetic + variation
        h = np.mod(h, 360.0)
    tod = stamped_file and ctx.form is not None and ctx.form.time_of_day
    if tod:  # logger stamps that are times of day: dated (start_time's day), midnights passed added
        start = None if start_time is None else _to_seconds(start_time, path)
        t = TimeOfDay(start).dated(t)
        if rt is not None:
            rt = TimeOfDay(start).dated(rt)
    n_rec = 0
    legacy = ctx.form is None or ctx.form.name in ("iso8601", "epoch")
    if stamped_file and t.size and t[0] > -np.inf and bool(np.all(t[1:] > t[:-1])):
        # stamped, none missing (NaN fails the test), strictly increasing: nothing to drop
        acc.ln.clear()
        basis = _stamp_basis(acc, legacy, ctx)
    else:
        ln = _ln_concat(acc.ln)
        acc.ln.clear()
        if stamped_file:
            nan = np.isnan(t)
            if use_rec and rt is not None and nan.any():
                take = nan & np.isfinite(rt)
                t[take] = rt[take]
                n_rec = int(take.sum())
                nan = np.isnan(t)
            if nan.any():
                tally.add(Reason.MISSING_TIME, ln[nan])
                t, h, ln = t[~nan], h[~nan], ln[~nan]
            basis = _stamp_basis(acc, legacy, ctx)
            if n_rec:
                basis += "+record"
        else:
            t, h, ln, basis = _raw_times(path, h, ln, acc, key, tally, ctx, start_time, rate)
        t, h = _repair_order(path, t, h, ln, tally)
        del ln
    if t.size == 0:
        rej, _ = tally.result()
        raise InputError(path, f"no valid {key} sample (rejected: {rej or 'none'})")
    # decimal logger stamps in another unit than seconds (epoch ms, us, ns): the navigation too
    tu = numeric_time_unit(t, None, path) if stamped_file and basis.split("+")[0] == "epoch" else None
    if tu is not None:
        t, basis = tu.to_seconds(t), basis.replace("epoch", tu.name, 1)
    nav = None
    if navigation:
        nav = _build_nav(path, ctx, stamped_file, use_rec, start_time, tu, tod)
    rej, first = tally.result()
    form = ctx.form.name if (stamped_file and ctx.form is not None) else None
    if tu is not None:
        form = tu.name
    return HeadingLog(path=path, t=t, heading=_wrap360(h, inplace=True), format="nmea", source=acc.kind,
                      lines=lines, rejected=rej, first_bad=first, skipped=_clean_counts(skipped),
                      address=key, time_basis=basis, stamp_form=form, navigation=nav)


def _stamp_basis(acc: KeyAcc, legacy: bool, ctx: NmeaScan) -> str:
    if not legacy:
        return ctx.form.name
    if acc.n_stamped == 0:
        return "iso" if ctx.form is not None and ctx.form.name == "iso8601" else "epoch"
    return "iso" if acc.n_iso == acc.n_stamped else ("epoch" if acc.n_iso == 0 else "mixed")


def _raw_times(path, h, ln, acc: KeyAcc, key, tally, ctx: NmeaScan, start_time, rate):
    """Times of a log without logger stamps (see the module docstring for the precedence)."""
    if start_time is not None and rate is not None:
        slots = _slot_index(ln, acc)
        return _rate_times(path, slots, start_time, rate), h, ln, "rate"
    CL, CT = _clock_table(ctx, start_time, path)
    fin = np.isfinite(CT)
    if acc.kind == "PASHR" and CL.size:
        # the sentence's own UTC time (collected with the clock sentences)
        k = np.minimum(np.searchsorted(CL, ln), CL.size - 1)
        t = np.where(CL[k] == ln, CT[k], np.nan)
        if not np.isfinite(t).any():
            raise InputError(path, "lines carry no time stamp and the sentence times no date ($--ZDA/$--RMC): "
                             "give start_time and rate, or start_time to date the sentences' own times")
        basis = "sentence"
    elif fin.any():
        AL, AT = CL[fin], CT[fin]
        a = np.searchsorted(AL, ln, side="right") - 1
        t = np.full(ln.size, np.nan)
        ok = a >= 0
        if ok.any():
            ag = a[ok]
            kth = np.arange(ag.size) - np.searchsorted(ag, ag, side="left")
            if rate is None and (kth > 0).any():
                raise InputError(path, f"{key} carries no time and comes up to {int(kth.max()) + 1} times per timed "
                                 f"sentence ($--GGA/$--RMC/$--ZDA): give rate (Hz), or start_time and rate")
            t[ok] = AT[ag] + (kth / float(rate) if rate is not None else 0.0)
        basis = "sentence" if rate is None else "sentence+rate"
    else:
        if CL.size and start_time is None:
            raise InputError(path, "lines carry no time stamp and the sentence times no date ($--ZDA/$--RMC): "
                             "give start_time and rate, or start_time to date the sentences' own times")
        slots = _slot_index(ln, acc)
        return _rate_times(path, slots, start_time, rate), h, ln, "rate"
    nan = np.isnan(t)
    if nan.any():
        tally.add(Reason.MISSING_TIME, ln[nan])
        t, h, ln = t[~nan], h[~nan], ln[~nan]
    return t, h, ln, basis


def _build_nav(path, ctx: NmeaScan, stamped_file: bool, use_rec: bool, start_time, unit=None, tod=False):
    """The navigation series read beside the headings; ``unit``: the stamps' unit when not seconds
    (:func:`.stamps.numeric_time_unit` of the headings' stamps); ``tod``: the stamps are times of
    day, dated as the headings' are."""
    if ctx.nav is None or not ctx.nav.parts:
        return None
    if stamped_file:
        start = None if start_time is None or not tod else _to_seconds(start_time, path)

        def time_of(key, ln, t_stamp, parsed):
            t = np.where(parsed["own_stamp"], t_stamp, parsed["t_rec"]) if use_rec else t_stamp
            if tod:
                t = TimeOfDay(start).dated(t)
            return unit.to_seconds(t) if unit is not None else t
    else:
        CL, CT = _clock_table(ctx, start_time, path)
        fin = np.isfinite(CT)
        AL, AT = CL[fin], CT[fin]

        def time_of(key, ln, t_stamp, parsed):
            t = np.full(ln.size, np.nan)
            if CL.size:
                k = np.minimum(np.searchsorted(CL, ln), CL.size - 1)
                t = np.where(CL[k] == ln, CT[k], np.nan)
            if AL.size:
                a = np.searchsorted(AL, ln, side="right") - 1
                t = np.where(np.isnan(t) & np.isnan(parsed["tod"]) & (a >= 0), AT[np.maximum(a, 0)], t)
            return t
    return build_navigation(ctx.nav, path=path, time_of=time_of)


def read_nmea(path, *, sentence=None, talker=None, allow_missing_checksum=False, start_time=None, rate=None,
              time_format=None, year=None, records=None, magnetic_variation_deg=None, navigation=False,
              chunk_bytes=CHUNK_BYTES) -> HeadingLog:
    """Read heading from an NMEA 0183 log (see the module docstring for layouts and times).

    Parameters
    ----------
    path : str or Path
    sentence : str, optional
        Heading sentence: a type (``"HDT"``, ``"THS"``, ``"PASHR"``, ``"PSXN23"``, ``"HDG"``,
        ``"HDM"``) or an address (``"INHDT"``, ``"HEHDT"``); default: the first type present in
        that order (its most frequent address).
    talker : str, optional
        Two-letter talker (``"IN"``): only addresses from it.
    allow_missing_checksum : bool
        Accept sentences without ``*hh`` (a present checksum is still verified).
    start_time, rate : optional
        Raw serial logs: with both, sample k of the sentence gets ``start_time + k / rate``;
        ``start_time`` alone dates the sentences' own UTC times; ``rate`` alone spaces the
        sentences that follow one timed sentence.
    time_format : str, optional
        strptime-like codes of the logger stamp when it is not detected (or is ambiguous).
    year : int, optional
        Year of day-of-year stamps without one (``340:00:00:01.234``).
    records : bool, optional
        Block records (lines without a stamp take the stamp of the record's first line):
        default auto (see :data:`RECORD_FRACTION`).
    magnetic_variation_deg : float, optional
        Variation (east positive) for ``$--HDM`` and for ``$--HDG`` without a variation field.
    navigation : bool
        Also parse navigation sentences into ``HeadingLog.navigation``
        (:class:`~headcheck.readers.navigation.NavigationSeries`).
    """
    path = str(path)
    _check_options(path, rate, magnetic_variation_deg, records, navigation, year)
    if sentence is not None:
        _norm_sentence(sentence, path)
    _norm_talker(talker, path)
    return _read_nmea_body(path, sentence=sentence, talker=talker, allow_missing_checksum=allow_missing_checksum,
                           start_time=start_time, rate=rate, time_format=time_format, year=year, records=records,
                           magnetic_variation_deg=magnetic_variation_deg, navigation=navigation,
                           chunk_bytes=chunk_bytes)


def _slot_index(ln, acc: KeyAcc):
    """Index of each accepted sample among the slots: all lines of its sentence (accepted or
    rejected) and the lines rejected before their type was known (bad checksum, no '$')."""
    parts = acc.all_ln + acc.pre_ln
    if not parts:
        return np.arange(ln.size, dtype=np.float64)
    all_ln = np.unique(_ln_concat(parts))
    return np.searchsorted(all_ln, ln).astype(np.float64)
