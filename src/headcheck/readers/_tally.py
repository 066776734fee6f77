"""THE reject/skip accounting of the readers: the :class:`Reason` codes, the :class:`Tally`
of counts and first offending line numbers, line-number ranges, and the time-order repair
(duplicate and backward stamps dropped and counted; refused beyond ``MAX_REPAIR_FRACTION``)."""

from __future__ import annotations

from enum import IntEnum, StrEnum

import numpy as np

from .. import kernels
from ..errors import InputError

#: How many offending line numbers are kept per reason.
FIRST_BAD = 5

#: Fraction of samples that time-order repair may drop before the file is refused.
MAX_REPAIR_FRACTION = 0.01


class Reason(StrEnum):
    """Why a line was rejected or skipped (the values are the keys of ``rejected``/``skipped``).

    THS lines with a mode other than A are rejected as ``invalid_mode_<M>`` (see
    :func:`invalid_mode`); other sentence types are skipped under their address (``GPGGA``).
    """

    BAD_CHECKSUM = "bad_checksum"  # NMEA checksum does not match
    MISSING_CHECKSUM = "missing_checksum"  # NMEA without *hh (unless allow_missing_checksum)
    MALFORMED = "malformed"  # unparsable field, line without '$', wrong number of fields
    EMPTY = "empty"  # empty heading (or difference) field
    NAN = "nan"  # literal nan
    OUT_OF_RANGE = "out_of_range"  # heading outside the accepted range
    BAD_TIME = "bad_time"  # unparsable stamp
    MISSING_TIME = "missing_time"  # some lines stamped, this one not
    DUPLICATE_TIME = "duplicate_time"  # same stamp as the previous kept sample
    BACKWARD_TIME = "backward_time"  # stamp earlier than an already kept one
    FIELD_COUNT = "field_count"  # table row with more or fewer fields than the header
    BLANK = "blank"  # skipped: an empty line
    COMMENT = "comment"  # skipped: a table line starting with '#'


def invalid_mode(mode: str) -> str:
    """Rejection reason of a THS sentence with mode ``mode`` (``invalid_mode_V``)."""
    return f"invalid_mode_{mode}"


class Code(IntEnum):
    """Per-line reason codes of the vectorised checks (int8 arrays; 0 = kept).

    ``OTHER`` marks a line already counted under another reason (THS mode)."""

    OK = 0
    MALFORMED = 1
    EMPTY = 2
    NAN = 3
    OUT_OF_RANGE = 4
    BAD_TIME = 5
    MISSING_TIME = 6
    OTHER = 7


_CODE_REASON = {c: Reason[c.name] for c in Code if c not in (Code.OK, Code.OTHER)}


def _clean_counts(d: dict) -> dict:
    return {str(k): int(v) for k, v in sorted(d.items()) if int(v) != 0}


class Tally:
    """Per-reason counts and first offending line numbers (the :data:`FIRST_BAD` smallest per
    reason): its state depends only on the lines added, not on the order of :meth:`add` and
    :meth:`merge` calls, so a file's pieces can be tallied apart and merged."""

    def __init__(self):
        self.counts: dict[str, int] = {}
        self.first: dict[str, list[int]] = {}

    def add(self, reason: str, line_numbers: np.ndarray):
        k = int(line_numbers.size)
        if k == 0:
            return
        reason = str(reason)
        self.counts[reason] = self.counts.get(reason, 0) + k
        lst = self.first.setdefault(reason, [])
        ln = np.asarray(line_numbers)
        if len(lst) < FIRST_BAD or int(ln.min()) < lst[-1]:
            # the FIRST_BAD smallest line numbers whatever the order of the calls, so that tallies
            # of pieces merge into the tally of the whole (merge keeps the smallest too)
            if ln.size > FIRST_BAD:
                ln = np.partition(ln, FIRST_BAD - 1)[:FIRST_BAD]
            lst.extend(int(v) for v in ln)
            lst.sort()
            del lst[FIRST_BAD:]

    def add_codes(self, codes: np.ndarray, line_numbers):
        """Count every line by its :class:`Code` (``codes[i]`` for line ``line_numbers[i]``)."""
        for code, reason in _CODE_REASON.items():
            bad = codes == code
            if bad.any():
                self.add(reason, line_numbers[bad])

    def merge(self, other: "Tally"):
        for r, c in other.counts.items():
            self.counts[r] = self.counts.get(r, 0) + c
            lst = self.first.setdefault(r, [])
            lst.extend(other.first.get(r, []))
            lst.sort()
            del lst[FIRST_BAD:]

    def shifted(self, offset: int) -> "Tally":
        """A copy with every line number plus ``offset`` (a piece tallied from line 0)."""
        out = Tally()
        out.counts = dict(self.counts)
        out.first = {r: [v + offset for v in lst] for r, lst in self.first.items()}
        return out

    def result(self):
        c = _clean_counts(self.counts)
        return c, {k: list(self.first[k]) for k in c}


class LineRange:
    """Line numbers start, start+1, ..., start+n-1 without an array (fast-path groups, table
    rows), materialised only where indexed."""

    __slots__ = ("start", "n")

    def __init__(self, start: int, n: int):
        self.start, self.n = int(start), int(n)

    @property
    def size(self):
        return self.n

    def __len__(self):
        return self.n

    def __array__(self, dtype=None, copy=None):
        return np.arange(self.start, self.start + self.n, dtype=dtype or np.int64)

    def __getitem__(self, mask):
        return self.start + np.flatnonzero(mask).astype(np.int64)


def _ln_array(part) -> np.ndarray:
    return np.asarray(part, dtype=np.int64)


def _ln_concat(parts) -> np.ndarray:
    if not parts:
        return np.zeros(0, dtype=np.int64)
    return np.concatenate([_ln_array(p) for p in parts])


def _order_repair(t: np.ndarray, ln: np.ndarray, tally: Tally, prev_max: float = -np.inf):
    """Drop duplicate and backward stamps (relative to the running maximum); return keep mask."""
    if t.size == 0:
        return np.ones(0, dtype=bool), prev_max
    K = kernels.get(t.size) if t.ndim == 1 and t.dtype == np.float64 else None
    if t[0] > prev_max and (t.size == 1 or (bool(K.strictly_increasing(t)) if K is not None
                                             else bool(np.all(t[1:] > t[:-1])))):
        return np.ones(t.size, dtype=bool), float(t[-1])  # strictly increasing: nothing to drop
    m = np.maximum.accumulate(np.concatenate([[prev_max], t]))
    pm = m[:-1]
    dup = t == pm
    back = t < pm
    tally.add(Reason.DUPLICATE_TIME, ln[dup])
    tally.add(Reason.BACKWARD_TIME, ln[back])
    return ~(dup | back), float(m[-1])


def _repair_order(path, t, h, ln, tally):
    """Drop (and count) duplicate and backward time stamps; refuse a file where too many are."""
    keep, _ = _order_repair(t, ln, tally)
    ndrop = t.size - int(np.count_nonzero(keep))
    _check_repair(path, t.size, ndrop, tally)
    if ndrop:
        t, h = t[keep], h[keep]
    return t, h


def _check_repair(path, n_total, n_dropped, tally):
    if n_dropped > 10 and n_dropped > MAX_REPAIR_FRACTION * max(n_total, 1):
        first = (tally.first.get(Reason.BACKWARD_TIME) or tally.first.get(Reason.DUPLICATE_TIME) or [None])[0]
        raise InputError(path, f"time stamps not monotonic: {n_dropped} of {n_total} samples go back "
                         f"or repeat; cannot repair", line=first)
