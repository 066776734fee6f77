"""Heavy modules imported on first use, or ahead of use on a second thread.

scipy.special costs ~0.15-0.2 s to import (its array-API layer loads numpy.testing and
numpy.f2py), more than a whole short analysis. :class:`LazyModule` stands in for such a module
at import time and imports it on the first attribute access, so that the commands and modules
that never reach a tail probability (``headcheck --help``, ``plan`` tables of closed forms,
importing :mod:`headcheck.campaign`) do not pay for it. :func:`prefetch` imports a module that
will surely be needed on a second thread, while this one works in numpy (which releases the
GIL): the analysis starts it when it begins to align, a phase that uses one core.
"""

from __future__ import annotations

import importlib
import sys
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


def prefetch(name: str) -> threading.Thread | None:
    """Import module `name` on a background thread (None when it is already imported).

    The thread is not a daemon: the interpreter waits for the import at exit, so an import is
    never cut in half. A later ``import`` of the same module in another thread waits for this
    one (Python's per-module import lock) and gets the same module; an import error is raised
    there again, where the module is used.

    Examples
    --------
    >>> th = prefetch("json")   # json is imported already: nothing to do
    >>> th is None
    True
    """
    if name in sys.modules:
        return None

    def _load():
        try:
            importlib.import_module(name)
        except Exception:  # re-raised by the import where the module is used
            pass

    th = threading.Thread(target=_load, name=f"prefetch {name}")
    th.start()
    return th
