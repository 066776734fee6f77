"""headcheck._lazy: modules imported on first use."""

import subprocess
import sys

from headcheck._lazy import LazyModule


def _fresh(code: str) -> str:
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()


def test_lazy_module_imports_on_first_use_only():
    out = _fresh(
        "import sys\n"
        "from headcheck._lazy import LazyModule\n"
        "sp = LazyModule('scipy.special')\n"
        "before = 'scipy.special' in sys.modules\n"
        "v = float(sp.ndtr(0.0))\n"
        "print(before, 'scipy.special' in sys.modules, v, sp._module is sys.modules['scipy.special'])")
    assert out == "False True 0.5 True"


def test_the_analysis_modules_do_not_import_scipy_special():
    """campaign, method, plan and risk load without scipy.special (~0.2 s): the verdict imports it."""
    out = _fresh("import sys, headcheck.campaign, headcheck.risk, headcheck.plan, headcheck.method\n"
                 "print('scipy.special' in sys.modules, 'scipy.fft' in sys.modules)")
    assert out == "False False"


def test_lazy_module_repr_says_whether_loaded():
    m = LazyModule("json")
    assert repr(m) == "LazyModule('json', loaded=False)"
    assert m.dumps([1]) == "[1]"
    assert repr(m) == "LazyModule('json', loaded=True)"


def test_deferred_numpy_tools_are_not_run_by_scipy_special_but_load_on_use():
    """scipy.special's namespace clone touches numpy.f2py and numpy.testing: deferred, their code
    runs only on first use, and then works as a normal import."""
    out = _fresh(
        "import sys\n"
        "from headcheck._lazy import defer_numpy_tools\n"
        "done = defer_numpy_tools()\n"
        "import scipy.special, numpy\n"
        "ran = [m for m in ('numpy.f2py.crackfortran', 'numpy.testing._private.utils') if m in sys.modules]\n"
        "v = float(scipy.special.chdtri(3.2, 0.01))\n"
        "import numpy.testing\n"
        "numpy.testing.assert_allclose(1.0, 1.0)\n"
        "print(done, ran, 'numpy.testing._private.utils' in sys.modules, numpy.testing is sys.modules['numpy.testing'],"
        " round(v, 9), defer_numpy_tools())")
    assert out == ("['numpy.f2py', 'numpy.testing', 'numpy.ctypeslib'] [] True True 11.743872978 []")


def test_the_command_line_defers_numpy_tools_and_help_imports_no_numpy():
    out = _fresh(
        "import sys, contextlib, io\n"
        "from headcheck.cli import main\n"
        "with contextlib.redirect_stdout(io.StringIO()):\n"
        "    main(['--help'])\n"
        "print('numpy' in sys.modules)\n"
        "with contextlib.redirect_stdout(io.StringIO()):\n"
        "    main(['risk', '--n', '50', '--k', '2', '--mu', '1.2'])\n"
        "print('numpy.f2py.crackfortran' in sys.modules, type(sys.modules['numpy.f2py']).__name__)")
    assert out.split() == ["False", "False", "_LazyModule"]
