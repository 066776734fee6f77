"""Heavy modules imported on first use.

scipy.special costs ~0.15-0.2 s to import (its array-API layer loads numpy.testing and
numpy.f2py), more than a whole short analysis. :class:`LazyModule` stands in for such a module
at import time and imports it on the first attribute access, so that the commands and modules
that never reach a tail probability (``headcheck --help``, ``plan`` tables of closed forms,
importing :mod:`headcheck.campaign`) do not pay for it. (Importing it in a background thread
while the logs are read or aligned was measured twice and gained nothing on 2 cores: 1.24-1.44 s
either way on the 12 h pair, then, once align ran on two threads, 1.14-1.83 s with and without
over 8 runs each: reading, align and the diagnostics already use both cores.)

Most of that import is not scipy's: its array-API layer clones numpy's namespace
(``from numpy import *``), which imports every submodule numpy lists in ``__all__``, numpy's
developer tools among them -- ``numpy.f2py`` (with charset_normalizer when it is installed) and
``numpy.testing`` (with unittest). :func:`defer_numpy_tools` lets the command line, which never
uses them, register those as lazy modules first (the standard library's
:class:`importlib.util.LazyLoader`): the clone then holds a module object that loads itself on its
first attribute access, and scipy.special imports in ~0.09-0.14 s instead of ~0.18-0.25 s.
"""

from __future__ import annotations

import importlib
import importlib.util
import sys

__all__ = ["LazyModule", "defer_numpy_tools", "NUMPY_TOOLS"]

# numpy's developer tools, which scipy's namespace clone imports and headcheck never uses; the
# modules headcheck or its libraries do use (numpy.random, numpy.ma, ...) are left alone, since
# Python 3.11's LazyLoader is not safe against two threads touching a module first at once
NUMPY_TOOLS = ("numpy.f2py", "numpy.testing", "numpy.ctypeslib")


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


def defer_numpy_tools(names=NUMPY_TOOLS) -> list[str]:
    """Register numpy's developer tools as lazy modules, unless already imported; returns the
    names deferred.

    For a process, not a library: the command line calls it before its first scipy import. Each
    module is a :class:`importlib.util.LazyLoader` module, also set as numpy's attribute (as an
    import would), so ``import numpy.testing`` and ``numpy.testing.assert_allclose`` work as
    usual: the module runs its code on its first attribute access. A module that cannot be found
    is skipped.
    """
    import numpy

    done = []
    for name in names:
        if name in sys.modules:
            continue
        try:
            spec = importlib.util.find_spec(name)
        except (ImportError, ValueError):
            spec = None
        if spec is None or spec.loader is None or not hasattr(spec.loader, "exec_module"):
            continue
        spec.loader = importlib.util.LazyLoader(spec.loader)
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        spec.loader.exec_module(module)
        setattr(numpy, name.rpartition(".")[2], module)
        done.append(name)
    return done
