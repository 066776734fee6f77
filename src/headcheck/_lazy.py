"""Heavy modules imported on first use.

scipy.special costs ~0.15-0.2 s to import (its array-API layer loads numpy.testing and
numpy.f2py), more than a whole short analysis. :class:`LazyModule` stands in for such a module
at import time and imports it on the first attribute access, so that the commands and modules
that never reach a tail probability (``headcheck --help``, ``plan`` tables of closed forms,
importing :mod:`headcheck.campaign`) do not pay for it. (Importing it in a background thread
while the logs are read or aligned was measured twice and gained nothing on 2 cores: 1.24-1.44 s
either way on the 12 h pair, then, once align ran on two threads, 1.14-1.83 s with and without
over 8 runs each: reading, align and the diagnostics already use both cores.)
"""

from __future__ import annotations

import importlib

__all__ = ["LazyModule"]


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
