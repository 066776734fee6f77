"""headcheck._lazy: modules imported on first use, and imports warmed in the background."""

import subprocess
import sys

from headcheck._lazy import LazyModule, prefetch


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


def test_prefetch_imports_in_a_thread_and_swallows_errors():
    th = prefetch("headcheck.display", "headcheck_no_such_module", "headcheck.jsonout")
    th.join(30)
    assert not th.is_alive() and th.daemon
    assert "headcheck.display" in sys.modules
    # the failed import stops the warm-up there; the real import would raise where it is used
    assert "headcheck_no_such_module" not in sys.modules


def test_lazy_module_repr_says_whether_loaded():
    m = LazyModule("json")
    assert repr(m) == "LazyModule('json', loaded=False)"
    assert m.dumps([1]) == "[1]"
    assert repr(m) == "LazyModule('json', loaded=True)"
