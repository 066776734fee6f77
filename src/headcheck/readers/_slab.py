"""Arrays that a read keeps until its end, carved from slabs large enough for huge pages.

The NMEA reader parses a file in pieces of a few MiB on the pool's threads, and each piece's
stamps and headings (about 1 MiB each) stay alive until the read concatenates them. An array that
size comes from the C heap in 4 KiB pages, one page fault each on first touch; numpy backs an
array of at least 4 MiB with transparent huge pages instead (``madvise(MADV_HUGEPAGE)``, where
the kernel allows it). A :class:`Slab` hands out the pieces' arrays as views of :data:`SLAB_BYTES`
buffers: the same values, far fewer faults (read of the 12 h NMEA pair: 25 k -> 10 k page faults,
CPU 0.53 -> 0.46 s, median of 12 reads each). Nothing is copied; a slab is freed when the last
view of it is (the read's concatenation), so a log never holds one (:func:`._bytes._pop_concat`
copies a single view).
"""

from __future__ import annotations

import threading

import numpy as np

__all__ = ["SLAB_BYTES", "Slab"]

#: Bytes of one slab: twice numpy's huge-page threshold (4 MiB), so that a slab holds a few
#: pieces' arrays and at most a quarter of it (:data:`MAX_SHARE`) is left unused at its end.
SLAB_BYTES = 8 << 20

#: Arrays larger than this share of a slab get their own buffer (at 2 MiB and more a plain
#: array wastes little: the kernel backs the aligned part of it with huge pages when it is 4 MiB).
MAX_SHARE = 4

_ALIGN = 64  # each view starts on a cache line


class Slab:
    """Uninitialised arrays carved one after another from shared buffers; thread-safe.

    Examples
    --------
    >>> s = Slab()
    >>> a, b = s.empty(3), s.empty(2)
    >>> a.shape, b.dtype.name, a.base is b.base
    ((3,), 'float64', True)
    """

    def __init__(self, nbytes: int = SLAB_BYTES):
        self._nbytes = int(nbytes)
        self._lock = threading.Lock()
        self._buf = None
        self._pos = 0

    def empty(self, n: int, dtype=np.float64) -> np.ndarray:
        """An uninitialised 1-D array of n values (a view of a slab, or its own buffer when large)."""
        dt = np.dtype(dtype)
        size = int(n) * dt.itemsize
        if size * MAX_SHARE > self._nbytes:
            return np.empty(n, dtype=dt)
        with self._lock:
            if self._buf is None or self._pos + size > self._buf.size:
                raw = np.empty(self._nbytes + _ALIGN, dtype=np.uint8)
                off = -raw.ctypes.data % _ALIGN
                self._buf = raw[off:off + self._nbytes]
                self._pos = 0
            a = self._pos
            self._pos = -(-(a + size) // _ALIGN) * _ALIGN
            return self._buf[a:a + size].view(dt)
