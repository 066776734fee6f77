"""Opening a log: what kind of file it is, before any parsing.

:func:`open_source` refuses what is not a readable text log with one line (no such file, a
directory, a fifo or device -- checked before ``open()`` so that nothing blocks --, binary
data, an archive) and finds what must be undone to get UTF-8 lines: gzip/bz2/xz compression
(by magic bytes) and a UTF-8 byte-order mark or UTF-16 (with a BOM, or ASCII text with every
other byte zero). The :class:`Source` then gives the text as UTF-8 bytes: ``open()`` for a
stream (chunked readers), ``read()`` for the whole (tables). ``compression`` and ``encoding``
are reported in the source description when not plain.

Reading never memory-maps the file: a log truncated while it is read gives a short read, which
is reported (:class:`~headcheck.errors.InputError` "file changed while being read"), where a
memory map would kill the process with SIGBUS.
"""

from __future__ import annotations

import io
import os
import stat
from dataclasses import dataclass

import numpy as np

from .._threads import cores, run_ranges
from ..errors import InputError

__all__ = ["Source", "TRANSFORMS", "open_source", "detect_format", "check_regular", "read_regular", "pread_into"]

#: What :class:`Source` may undo to read a file, as its fields, the logs' fields and their
#: ``to_dict`` keys name it (only the ones that apply are set).
TRANSFORMS = ("compression", "encoding", "line_endings")

#: Bytes examined to detect compression, encoding, binary data and the format.
HEAD_BYTES = 1 << 16

_COMPRESSED = ((b"\x1f\x8b", "gzip"), (b"BZh", "bz2"), (b"\xfd7zXZ\x00", "xz"))
_REFUSED = ((b"PK\x03\x04", "a zip archive"), (b"\x28\xb5\x2f\xfd", "zstd-compressed data"),
            (b"\x7fELF", "an executable"), (b"%PDF", "a PDF document"), (b"\x89PNG", "a PNG image"),
            (b"\xff\xd8\xff", "a JPEG image"), (b"SQLite format 3\x00", "an SQLite database"),
            (b"ustar", "a tar archive"))
#: Fraction of control bytes in the head above which a file is binary, not a text log.
BINARY_FRACTION = 0.01
#: Control bytes a text log may hold (tab, newline, vertical tab, form feed, carriage return).
_TEXT_CONTROLS = frozenset(b"\t\n\x0b\x0c\r")
_BINARY = np.ones(256, dtype=bool)
_BINARY[32:127] = False
_BINARY[128:] = False  # UTF-8 / Latin-1 text
_BINARY[list(_TEXT_CONTROLS)] = False


def _kind(mode: int) -> str:
    for test, name in ((stat.S_ISFIFO, "a fifo"), (stat.S_ISSOCK, "a socket"), (stat.S_ISCHR, "a character device"),
                       (stat.S_ISBLK, "a block device")):
        if test(mode):
            return name
    return "not a regular file"


def check_regular(path: str) -> os.stat_result:
    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise InputError(path, "no such file") from None
    except OSError as exc:
        raise InputError(path, f"cannot open: {exc.strerror or exc}") from None
    if stat.S_ISDIR(st.st_mode):
        raise InputError(path, "is a directory, not a log file")
    if not stat.S_ISREG(st.st_mode):
        raise InputError(path, f"is {_kind(st.st_mode)}, not a regular file: copy the log to a file first")
    return st


def _open_fd(path: str) -> int:
    """A read-only descriptor of a regular file; O_NONBLOCK so that a file replaced by a fifo
    after the check cannot block, and the type checked again on the descriptor."""
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0))
    except OSError as exc:
        raise InputError(path, f"cannot open: {exc.strerror or exc}") from None
    st = os.fstat(fd)
    if not stat.S_ISREG(st.st_mode):
        os.close(fd)
        raise InputError(path, f"is {_kind(st.st_mode)}, not a regular file: copy the log to a file first")
    return fd


def _decompressor(compression: str):
    if compression == "gzip":
        import gzip

        return gzip.GzipFile
    if compression == "bz2":
        import bz2

        return bz2.BZ2File
    import lzma

    return lzma.LZMAFile


def _stream_errors():
    """Exceptions a damaged compressed stream raises while it is read."""
    import lzma
    import zlib

    return (OSError, EOFError, lzma.LZMAError, zlib.error, ValueError)


def _utf16_without_bom(raw: bytes) -> str | None:
    """"utf-16-le"/"utf-16-be" when ASCII text was written as UTF-16 without a BOM."""
    b = np.frombuffer(raw[: len(raw) // 2 * 2], dtype=np.uint8)
    if b.size < 8:
        return None
    even, odd = b[0::2], b[1::2]
    if np.mean(odd == 0) > 0.9 and np.mean(even == 0) < 0.1:
        return "utf-16-le"
    if np.mean(even == 0) > 0.9 and np.mean(odd == 0) < 0.1:
        return "utf-16-be"
    return None


@dataclass(frozen=True)
class Source:
    """A regular text log file: its path, size, and what is undone to read it as UTF-8.

    ``compression`` is None, "gzip", "bz2" or "xz"; ``encoding`` is None (UTF-8 or ASCII
    without a BOM), "utf-8-sig", "utf-16-le" or "utf-16-be"; ``line_endings`` is None, or "CR"
    when the lines end in a carriage return alone (classic Mac OS; the head holds more lone CRs
    than newlines): each CR is then read as a newline (a CRLF among them gives a blank line). ``head`` holds the first :data:`HEAD_BYTES` of the UTF-8 text (after decompression,
    without the BOM, CR made newline).
    """

    path: str
    size: int
    head: bytes
    compression: str | None = None
    encoding: str | None = None
    line_endings: str | None = None

    @property
    def plain(self) -> bool:
        """True when the file's bytes are the text (no decompression, no BOM, no transcoding,
        newlines as they are)."""
        return self.compression is None and self.encoding is None and self.line_endings is None

    def describe(self) -> dict:
        """``{"compression": ..., "encoding": ..., "line_endings": ...}`` with only what is not plain."""
        return {k: getattr(self, k) for k in TRANSFORMS if getattr(self, k)}

    def open(self):
        """A binary stream of the UTF-8 text (close it after use)."""
        if self.encoding in ("utf-16-le", "utf-16-be"):
            return io.BytesIO(self.read())
        if self.compression:
            f = _decompressor(self.compression)(self.path, "rb")
        else:
            f = os.fdopen(_open_fd(self.path), "rb")
        if self.encoding == "utf-8-sig":
            f.read(3)
        return _Guarded(f, self)

    def read(self) -> np.ndarray:
        """The whole UTF-8 text as a uint8 array (read, not memory-mapped)."""
        if self.plain:
            return read_regular(self.path)
        if self.compression:
            try:
                with _decompressor(self.compression)(self.path, "rb") as f:
                    raw = f.read()
            except _stream_errors() as exc:
                raise InputError(self.path, f"damaged {self.compression} data: {exc}") from None
        else:
            raw = bytes(read_regular(self.path))
        if self.encoding == "utf-8-sig":
            raw = raw[3:]
        elif self.encoding in ("utf-16-le", "utf-16-be"):
            try:
                raw = raw.decode(self.encoding).lstrip("\ufeff").encode("utf-8")
            except UnicodeDecodeError as exc:
                raise InputError(self.path, f"not valid {self.encoding.upper()} text at byte {exc.start}") from None
        if self.line_endings == "CR":
            raw = raw.replace(b"\r", b"\n")
        return np.frombuffer(raw, dtype=np.uint8)


class _Guarded:
    """A binary stream whose read errors (damaged compressed data) become InputError."""

    def __init__(self, f, src: Source):
        self._f, self._src = f, src

    def readinto(self, b) -> int:
        try:
            n = self._f.readinto(b)
        except _stream_errors() as exc:
            what = f"damaged {self._src.compression} data" if self._src.compression else "read error"
            raise InputError(self._src.path, f"{what}: {exc}") from None
        if n and self._src.line_endings == "CR":  # (one byte for one: chunks need no carry)
            a = np.frombuffer(b, dtype=np.uint8, count=n)
            a[a == 13] = 10
        return n

    def read(self, n=-1) -> bytes:
        try:
            data = self._f.read(n)
        except _stream_errors() as exc:
            what = f"damaged {self._src.compression} data" if self._src.compression else "read error"
            raise InputError(self._src.path, f"{what}: {exc}") from None
        return data.replace(b"\r", b"\n") if self._src.line_endings == "CR" else data

    def close(self):
        self._f.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def pread_into(fd: int, mv: memoryview, pos: int) -> int:
    """Read the file from byte ``pos`` into ``mv`` until it is full or the file ends, with
    ``pread`` (no shared file offset: threads may read one descriptor at once); the bytes read."""
    got, want = 0, len(mv)
    while got < want:
        k = os.preadv(fd, [mv[got:]], pos + got)
        if k <= 0:
            break
        got += k
    return got


def read_regular(path: str, threads: int | None = None) -> np.ndarray:
    """The bytes of a regular file as a uint8 array, read with ``pread`` on up to ``threads``
    threads (None: min(2, headcheck._threads.cores())), no memory map. A file that shrinks
    while it is read is refused."""
    if threads is None:
        threads = min(2, cores())
    fd = _open_fd(path)
    try:
        n = os.fstat(fd).st_size
        out = np.empty(n, dtype=np.uint8)
        mv = memoryview(out)

        parts = threads if n >= 1 << 22 else 1
        got = sum(run_ranges(lambda lo, hi: pread_into(fd, mv[lo:hi], lo), n, parts))
    except OSError as exc:
        raise InputError(path, f"read error: {exc.strerror or exc}") from None
    finally:
        os.close(fd)
    if got != n:
        raise InputError(path, f"file changed while being read ({n} bytes when opened, {got} read)")
    return out


def open_source(path) -> Source:
    """Check a log file and find its compression and encoding (see the module notes)."""
    path = str(path)
    st = check_regular(path)
    fd = _open_fd(path)
    try:
        with os.fdopen(fd, "rb") as f:
            raw = f.read(HEAD_BYTES)
    except OSError as exc:
        raise InputError(path, f"cannot read: {exc.strerror or exc}") from None
    compression = next((name for magic, name in _COMPRESSED if raw.startswith(magic)), None)
    if compression:
        try:
            with _decompressor(compression)(path, "rb") as f:
                raw = f.read(HEAD_BYTES)
        except _stream_errors() as exc:
            raise InputError(path, f"damaged {compression} data: {exc}") from None
    for magic, what in _REFUSED:
        if raw.startswith(magic) or (magic == b"ustar" and raw[257:262] == magic):
            raise InputError(path, f"is {what}, not a text log")
    encoding = None
    if raw.startswith(b"\xef\xbb\xbf"):
        encoding, raw = "utf-8-sig", raw[3:]
    elif raw.startswith((b"\xff\xfe", b"\xfe\xff")):
        encoding = "utf-16-le" if raw.startswith(b"\xff\xfe") else "utf-16-be"
    else:
        encoding = _utf16_without_bom(raw)
    if encoding in ("utf-16-le", "utf-16-be"):
        cut = raw[: len(raw) // 2 * 2]
        try:
            raw = cut.decode(encoding, errors="strict" if len(cut) == len(raw) else "ignore")
        except UnicodeDecodeError as exc:
            raise InputError(path, f"not valid {encoding.upper()} text at byte {exc.start}") from None
        raw = raw.lstrip("\ufeff").encode("utf-8")
    if not raw.startswith(b"PAR1"):
        b = np.frombuffer(raw, dtype=np.uint8)
        bad = np.flatnonzero(_BINARY[b])
        if bad.size > BINARY_FRACTION * max(b.size, 1):  # a few stray bytes are line noise
            k = int(bad[0])
            raise InputError(path, f"binary data (byte 0x{int(b[k]):02x} at offset {k}), not a text log"
                             + (f" (after {compression} decompression)" if compression else ""))
    line_endings = None
    if b"\r" in raw and not raw.startswith(b"PAR1"):  # lines that end in CR alone: more lone CRs than LFs
        if raw.count(b"\r") - raw.count(b"\r\n") > raw.count(b"\n"):
            line_endings, raw = "CR", raw.replace(b"\r", b"\n")
    return Source(path=path, size=int(st.st_size), head=raw, compression=compression, encoding=encoding,
                  line_endings=line_endings)


def looks_json(head: bytes) -> bool:
    """True when a log's text begins as JSON records do (``{`` or ``[{``, blanks aside)."""
    s = head.lstrip()
    return s.startswith(b"{") or (s.startswith(b"[") and s[1:].lstrip().startswith((b"{", b"]")))


def detect_format(path) -> str:
    """"parquet" (by magic bytes or extension), "json" (records: JSON Lines or an array of
    objects), "nmea" (sentences with '$' in the first lines) or "csv". Compressed and UTF-16
    logs are looked at after decoding."""
    if isinstance(path, Source):
        src, path = path, path.path
    else:
        path, src = str(path), None
    if path.lower().endswith((".parquet", ".pq")):
        check_regular(path)
        return "parquet"
    head = (src or open_source(path)).head
    if not head.strip():
        raise InputError(path, "empty file")
    if head[:4] == b"PAR1":
        return "parquet"
    if looks_json(head):
        return "json"
    lines = [ln for ln in head.split(b"\n")[:50] if ln.strip()]
    nmea = sum(1 for ln in lines if b"$" in ln and (b"*" in ln or b"," in ln.split(b"$", 1)[1]))
    return "nmea" if nmea * 2 >= len(lines) and nmea > 0 else "csv"
