"""Shared test fixtures: where the real data live.

The real logger data (``shared/data/openrvdas-SKQ201822S``) are found through the environment
variable ``HEADCHECK_SHARED`` (a folder holding ``data/``), by default the repo's sibling
``../shared``. Without them a test that needs them is skipped on a developer's machine and
FAILS when ``CI`` is set: CI must never pass by skipping the real-data checks.
"""

import contextlib
import os
import subprocess
from pathlib import Path

import pytest


def shared_root() -> Path:
    """The shared folder: $HEADCHECK_SHARED, else ``<repo>/../shared``."""
    env = os.environ.get("HEADCHECK_SHARED")
    return Path(env).expanduser() if env else Path(__file__).resolve().parents[2] / "shared"


def _need(path: Path) -> Path:
    if not path.exists():
        msg = f"real data not found at {path} (set HEADCHECK_SHARED to the folder holding data/)"
        if os.environ.get("CI"):
            pytest.fail(msg)
        pytest.skip(msg)
    return path


@pytest.fixture(scope="session")
def shared() -> Path:
    """The shared folder (see the module docstring); skips, or fails under CI, when absent."""
    return _need(shared_root() / "data").parent


@pytest.fixture(scope="session")
def skq(shared) -> Path:
    """The Sikuliaq logger files (openrvdas-SKQ201822S)."""
    return _need(shared / "data" / "openrvdas-SKQ201822S")


@contextlib.contextmanager
def tmpfs(where: Path, options: str):
    """A tmpfs mounted at ``where`` (created) with mount ``options`` ("size=4m", "ro,size=64k");
    skips the test where mounting is not allowed (it needs root, as in CI's container)."""
    where.mkdir()
    if os.geteuid() != 0 or subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(where)],
                                           capture_output=True).returncode != 0:
        pytest.skip("cannot mount a tmpfs here (needs root)")
    try:
        yield where
    finally:
        subprocess.run(["umount", str(where)], capture_output=True)


@pytest.fixture
def full_fs(tmp_path):
    """A small tmpfs mounted in tmp_path and filled up. Yields the mount point; unmounted afterwards."""
    with tmpfs(tmp_path / "full", "size=256k") as mnt:
        with open(mnt / "filler", "wb", buffering=0) as f:
            try:
                while True:
                    f.write(b"\0" * 4096)
            except OSError:  # ENOSPC: the filesystem is full
                pass
        yield mnt


@pytest.fixture
def read_only_fs(tmp_path):
    """A read-only tmpfs mounted in tmp_path (root bypasses file modes, not a read-only mount)."""
    with tmpfs(tmp_path / "ro", "ro,size=64k") as mnt:
        yield mnt


def assert_same_log(a, b):
    """Two reads of one log agree exactly: the accounting, the source, the stamps and the headings
    (fast path against the general scan, chunked against whole)."""
    import numpy as np

    keys = ("lines", "rejected", "first_bad", "skipped", "address", "source", "time_basis", "stamp_form")
    assert tuple(getattr(a, k) for k in keys) == tuple(getattr(b, k) for k in keys)
    np.testing.assert_array_equal(a.t, b.t)
    np.testing.assert_array_equal(a.heading, b.heading)


def xor_checksum(body: str) -> str:
    """Independent NMEA checksum: XOR of the characters between '$' and '*', as two upper-case
    hex digits (written here, not taken from the readers)."""
    x = 0
    for c in body.encode():
        x ^= c
    return f"{x:02X}"


def nmea_sentence(body: str) -> str:
    """``$body*hh`` with its checksum."""
    return f"${body}*{xor_checksum(body)}"
