"""Heavy modules imported on first use.

scipy.special costs ~0.15-0.2 s to import (its array-API layer loads numpy.testing and
numpy.f2py), more than a whole short analysis. :data:`special` stands in for it at import time
and resolves each function on its first use, so that the commands and modules that never reach
a tail probability (``headcheck --help``, ``plan`` tables of closed forms, importing
:mod:`headcheck.campaign`) do not pay for it. (Importing it in a background thread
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

headcheck calls only a dozen of scipy.special's compiled functions (:data:`SPECIAL_FUNCTIONS`,
tail probabilities and quantiles), and those are the very ufunc objects of its compiled module
``scipy.special._ufuncs``, which scipy.special's package re-exports. :data:`special` is the one
namespace through which headcheck reaches them. After :func:`lean_special` (the command line's
choice, like :func:`defer_numpy_tools`) it takes them from the compiled module, imported without the
package's Python layer (~0.02 s instead of ~0.1 s, on the critical path of every analysis); the
objects, hence the numbers, are the same, and scipy.special itself still imports as usual for
whoever needs the rest (scipy.stats for the standards' metrics, a notebook).
"""

from __future__ import annotations

import importlib
import importlib.util
import sys
import threading

__all__ = ["defer_numpy_tools", "NUMPY_TOOLS", "SPECIAL_FUNCTIONS", "SpecialFunctions",
           "special", "lean_special", "special_ufuncs"]

# numpy's developer tools, which scipy's namespace clone imports and headcheck never uses; the
# modules headcheck or its libraries do use (numpy.random, numpy.ma, ...) are left alone, since
# Python 3.11's LazyLoader is not safe against two threads touching a module first at once
NUMPY_TOOLS = ("numpy.f2py", "numpy.testing", "numpy.ctypeslib")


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


#: The scipy.special functions headcheck calls (all compiled ufuncs of ``scipy.special._ufuncs``;
#: the tests check that scipy.special exports these same objects and that headcheck's code calls
#: no other through :data:`special`).
SPECIAL_FUNCTIONS = ("chdtr", "chdtrc", "chdtri", "erfc", "erfinv", "fdtrc", "gammainccinv", "gammaincinv",
                     "gammaln", "ndtr", "ndtri")

_LEAN = {"special": False}
_SPECIAL_LOCK = threading.Lock()


def lean_special(on: bool = True) -> None:
    """Let :data:`special` take :data:`SPECIAL_FUNCTIONS` from scipy.special's compiled module
    (:func:`special_ufuncs`) instead of importing scipy.special.

    For a process, not a library (the command line calls it, as it calls
    :func:`defer_numpy_tools`): while the compiled module loads, an unfinished ``scipy.special``
    package stands in ``sys.modules`` for ~0.02 s, which another thread importing scipy.special at
    that very moment would see. The command line's threads reach scipy.special only through
    :data:`special`, under one lock.
    """
    _LEAN["special"] = bool(on)


def special_ufuncs():
    """scipy.special's compiled module ``scipy.special._ufuncs``, imported without the package's
    ``__init__`` (its array-API layer and namespace clone); None when scipy.special is already
    imported (then use it) or when this cannot be done (then import scipy.special).

    The package's ``__init__`` would only re-export these ufuncs (``from ._ufuncs import *``); the
    compiled module needs its package in ``sys.modules`` while it loads, so a module object of the
    package, not run, stands there meanwhile and is removed after: a later ``import
    scipy.special`` runs the package as usual and finds the same compiled module.
    """
    with _SPECIAL_LOCK:
        done = sys.modules.get("scipy.special._ufuncs")
        if "scipy.special" in sys.modules:
            return None
        if done is not None:
            return done
        try:
            spec = importlib.util.find_spec("scipy.special")
        except (ImportError, ValueError):
            return None
        if spec is None or spec.submodule_search_locations is None:
            return None
        stub = importlib.util.module_from_spec(spec)
        sys.modules["scipy.special"] = stub
        try:
            return importlib.import_module("scipy.special._ufuncs")
        except ImportError:  # another scipy layout: the usual import
            return None
        finally:
            if sys.modules.get("scipy.special") is stub:
                del sys.modules["scipy.special"]


class SpecialFunctions:
    """scipy.special's functions, resolved on first use of each name: the compiled ufunc itself
    (:func:`special_ufuncs`) when the process chose :func:`lean_special` and the name is one of
    :data:`SPECIAL_FUNCTIONS`, else the attribute of scipy.special (imported then).

    Examples
    --------
    >>> float(special.ndtr(0.0))
    0.5
    """

    def __getattr__(self, name):  # called once per name: the function is then kept as an attribute
        if name.startswith("__"):
            raise AttributeError(name)
        fn = None
        if _LEAN["special"] and name in SPECIAL_FUNCTIONS:
            mod = special_ufuncs()
            fn = getattr(mod, name, None) if mod is not None else None
        if fn is None:
            fn = getattr(importlib.import_module("scipy.special"), name)
        setattr(self, name, fn)
        return fn

    def __repr__(self) -> str:
        return f"SpecialFunctions({sorted(k for k in vars(self))})"


#: The one namespace of scipy.special functions in headcheck (``from .._lazy import special``).
special = SpecialFunctions()
