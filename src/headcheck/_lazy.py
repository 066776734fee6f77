"""Heavy modules imported on first use, and imports warmed in the background.

scipy.special costs ~0.2 s to import (its array-API layer loads numpy.testing and numpy.f2py),
more than a whole short analysis. :class:`LazyModule` stands in for such a module at import
time and imports it on the first attribute access; :func:`prefetch` imports modules in a
daemon thread, so that a command which will need them (``headcheck analyze``) pays for them
while its main thread waits for files being parsed (polars and numpy release the GIL there).
Python's import lock makes the two safe together: a first use in the main thread waits for a
prefetch of the same module to finish.
"""

from __future__ import annotations

import importlib
import threading

__all__ = ["LazyModule", "prefetch"]


class LazyModule:
    """A module imported on first attribute access.

    Examples
    --------
    >>> special = LazyModule("scipy.special")
    >>> float(special.ndtr(0.0))
    0.5
    """

    def __init__(self, name: str):
        self._name = name
        self._module = None

    def __getattr__(self, attr):  # called only for names not set in __init__
        mod = self._module
        if mod is None:
            mod = self._module = importlib.import_module(self._name)
        return getattr(mod, attr)

    def __repr__(self) -> str:
        return f"LazyModule({self._name!r}, loaded={self._module is not None})"


def _import_quietly(names) -> None:
    for name in names:
        try:
            importlib.import_module(name)
        except Exception:  # noqa: BLE001 - a warm-up only: the real import raises where it is used
            return


def prefetch(*names: str) -> threading.Thread:
    """Import ``names`` in a daemon thread (a warm-up: errors surface at the real import)."""
    th = threading.Thread(target=_import_quietly, args=(names,), name="headcheck-prefetch", daemon=True)
    th.start()
    return th
