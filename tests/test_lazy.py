"""headcheck._lazy: modules imported on first use."""

import subprocess
import sys


def _fresh(code: str) -> str:
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()


def test_special_resolves_each_function_on_first_use_only():
    out = _fresh(
        "import sys\n"
        "from headcheck._lazy import special\n"
        "before = 'scipy.special' in sys.modules\n"
        "v = float(special.ndtr(0.0))\n"
        "print(before, 'scipy.special' in sys.modules, v, special.ndtr is sys.modules['scipy.special'].ndtr, repr(special))")
    assert out == "False True 0.5 True SpecialFunctions(['ndtr'])"


def test_the_analysis_modules_do_not_import_scipy_special():
    """campaign, method, plan and risk load without scipy.special (~0.2 s): the verdict imports it."""
    out = _fresh("import sys, headcheck.campaign, headcheck.risk, headcheck.plan, headcheck.method\n"
                 "print('scipy.special' in sys.modules, 'scipy.fft' in sys.modules)")
    assert out == "False False"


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


# -- scipy.special's compiled functions (headcheck._lazy.special)

_ARGS = {"chdtr": (3.5, 2.25), "chdtrc": (3.5, 2.25), "chdtri": (3.5, 0.01), "erfc": (0.7,), "erfinv": (0.3,),
         "fdtrc": (2.0, 14.0, 3.1), "gammainccinv": (2.5e5, 0.3), "gammaincinv": (7.5, 0.95), "gammaln": (12.5,),
         "ndtr": (-1.3,), "ndtri": (0.004,)}


def test_lean_special_gives_scipy_specials_own_functions_without_importing_it():
    """After lean_special, every listed function comes without scipy.special's package (nor its
    array-API layer), is the very object scipy.special exports, and scipy.special and scipy.stats
    still import and work afterwards."""
    from headcheck._lazy import SPECIAL_FUNCTIONS

    assert sorted(_ARGS) == sorted(SPECIAL_FUNCTIONS)
    out = _fresh(
        "import sys\n"
        "from headcheck._lazy import special, lean_special\n"
        "lean_special()\n"
        f"args = {_ARGS!r}\n"
        "vals = {k: float(getattr(special, k)(*a)) for k, a in args.items()}\n"
        "print('scipy.special' in sys.modules, 'scipy.special._support_alternative_backends' in sys.modules)\n"
        "import scipy.special, scipy.stats\n"
        "print(all(getattr(special, k) is getattr(scipy.special, k) for k in args))\n"
        "print(all(vals[k] == float(getattr(scipy.special, k)(*a)) for k, a in args.items()))\n"
        "print(round(float(scipy.stats.chi2.sf(2.25, 3.5)), 12) == round(vals['chdtrc'], 12))")
    assert out.split() == ["False", "False", "True", "True", "True"]


def test_special_without_lean_imports_scipy_special_and_uses_an_imported_one():
    out = _fresh(
        "import sys\n"
        "from headcheck._lazy import special, lean_special, special_ufuncs\n"
        "v = float(special.ndtr(0.0))\n"
        "print(v, 'scipy.special' in sys.modules, special.ndtr is sys.modules['scipy.special'].ndtr)\n"
        "lean_special()\n"  # scipy.special is imported now: the compiled module is not loaded apart
        "print(special_ufuncs() is None, float(special.chdtri(2.0, 0.5)) > 0)")
    assert out.split() == ["0.5", "True", "True", "True", "True"]


def test_headcheck_reaches_scipy_special_only_through_the_one_namespace():
    """Every scipy.special function headcheck's code calls is listed in SPECIAL_FUNCTIONS (so the
    command line never imports the package for one), and no module imports scipy.special itself."""
    import re
    from pathlib import Path

    import headcheck
    from headcheck._lazy import SPECIAL_FUNCTIONS

    used, direct = set(), []
    for p in Path(headcheck.__file__).parent.rglob("*.py"):
        code = "\n".join(ln for ln in p.read_text().splitlines() if not ln.lstrip().startswith((">>>", "...")))
        used |= set(re.findall(r"\bspecial\.([a-z]\w*)\(", code))
        if p.name != "_lazy.py" and re.search(r"from scipy import special|import scipy\.special|from scipy\.special", code):
            direct.append(p.name)
    assert used and used <= set(SPECIAL_FUNCTIONS), used - set(SPECIAL_FUNCTIONS)
    assert direct == []


def test_the_command_lines_analysis_does_not_import_scipy_special(tmp_path):
    """analyze reaches its tails and quantiles through the compiled functions only (~0.1 s less),
    and never numpy.ma (~0.01 s: np.median and np.unique load it for a masked-array check) nor
    tomllib (~0.01 s: only a campaign file needs it)."""
    import numpy as np

    rng = np.random.default_rng(5)
    t = np.arange(0.0, 4000.0, 0.5)
    h = (10.0 + 0.01 * t) % 360.0
    (tmp_path / "t.csv").write_text("time,heading\n" + "".join(
        f"{a:.2f},{b:.4f}\n" for a, b in zip(t, (h + rng.normal(0, 0.02, t.size)) % 360.0)))
    (tmp_path / "r.csv").write_text("time,heading\n" + "".join(
        f"{a:.2f},{b:.4f}\n" for a, b in zip(t, (h + rng.normal(0, 0.01, t.size)) % 360.0)))
    out = _fresh(
        "import sys, contextlib, io, json\n"
        "from headcheck.cli import main\n"
        "buf = io.StringIO()\n"
        "with contextlib.redirect_stdout(buf):\n"
        f"    rc = main(['analyze', '--tested', {str(tmp_path / 't.csv')!r}, '--reference', "
        f"{str(tmp_path / 'r.csv')!r}, '--sigma-ref', '0.01', '--eps-ref', '0.01', '--sigma-max', '0.06', '--json'])\n"
        "res = json.loads(buf.getvalue())\n"
        "print(rc, 'scipy.special' in sys.modules, 'scipy.special._ufuncs' in sys.modules, 'numpy.ma' in sys.modules,"
        " res['runs'][0]['allan'] is not None, 'tomllib' in sys.modules)")  # (Allan ran: np.unique's place)
    assert out.split() == ["0", "False", "True", "False", "True", "False"]


def test_dataclasses_that_write_their_repr_do_not_have_one_generated():
    """Python 3.11 compiles each method dataclasses generates (~0.15 ms each, ~60 ms for the
    classes an analysis imports): a class with its own __repr__ passes repr=False, so that no
    unused one is compiled (its repr is the class's own either way)."""
    import dataclasses
    import importlib
    import pkgutil

    import headcheck

    missing, seen = [], 0
    for m in pkgutil.walk_packages(headcheck.__path__, "headcheck."):
        mod = importlib.import_module(m.name)
        for obj in vars(mod).values():
            if isinstance(obj, type) and dataclasses.is_dataclass(obj) and obj.__module__ == m.name:
                seen += 1
                own = getattr(obj.__dict__.get("__repr__"), "__code__", None)
                if own is not None and own.co_filename == mod.__file__ and obj.__dataclass_params__.repr:
                    missing.append(f"{m.name}.{obj.__name__}")
    assert seen > 50 and missing == []
