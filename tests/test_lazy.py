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
