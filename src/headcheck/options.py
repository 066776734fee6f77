"""The rules for every value a user gives: one home for the command line and the campaign file.

Each setting (``sigma_max``, ``P``, ``units``, a reader option such as ``sentence`` ...) has one
:class:`Rule`. The command line (``headcheck analyze --P 1.5``) and the campaign file
(``P = 1.5``) both check it with :func:`check`, before any work, and get the same one-line
message naming the option or key and the allowed range::

    >>> check("P", 1.5, label="--P")
    Traceback (most recent call last):
    ...
    headcheck.options.OptionError: --P must be a number in (0, 1), got 1.5

Only the standard library and :mod:`headcheck.errors` are imported: the CLI validates its
arguments with this module before it imports any numerical code.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .errors import HeadcheckError

__all__ = ["Rule", "RULES", "OptionError", "check", "UNIT_NAMES", "FORMATS", "READER_KEYS",
           "OFFSET_HELP"]

#: Angle units accepted everywhere (the same names as :data:`headcheck.angles.UNITS`).
UNIT_NAMES = ("deg", "arcmin", "arcsec", "rad", "mrad")
_DEG_PER_UNIT = {"deg": 1.0, "arcmin": 1 / 60, "arcsec": 1 / 3600, "rad": 180 / math.pi,
                 "mrad": 0.18 / math.pi}
#: Input formats a file spec may name.
FORMATS = ("auto", "csv", "nmea", "parquet", "json")
#: Reader keyword arguments a file spec may carry (passed through unchanged to the readers).
READER_KEYS = ("format", "time_column", "date_column", "heading_column", "column", "time_format",
               "sentence", "talker", "unit", "decimal", "start_time", "rate", "allow_missing_checksum",
               "year", "records", "magnetic_variation_deg", "navigation")
#: The clock offset's convention, stated once for the help texts and the README.
OFFSET_HELP = ("clock offset = tested clock minus reference clock, in seconds (positive: the tested "
               "log's stamps are late; applying it subtracts it from the tested stamps)")

# An angle's sd above half a turn means nothing; where no unit is stated (estimate, plan-hat),
# a scale is refused when its fourth power would overflow a double ((11), (12) use sigma^4).
_MAX_ANGLE_DEG = 180.0
_MAX_SCALE = 1e75


class OptionError(HeadcheckError, ValueError):
    """A value outside its rule: the message names the option or key and the allowed range."""


@dataclass(frozen=True)
class Rule:
    """The allowed values of one setting.

    kind : "number", "int", "angle" (a positive sd or norm, at most 180 deg in the stated unit),
        "bool", "choice", "str", "column" (a name or a 0-based index), "offset"
        ("auto", "none" or seconds), "time" (seconds or an ISO string).
    lo, hi : bounds of a number; ``lo_open``/``hi_open`` exclude them.
    """

    kind: str
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    hi_open: bool = False
    choices: tuple = ()

    def describe(self, units: str | None = None) -> str:
        if self.kind == "angle":
            if units in _DEG_PER_UNIT:
                hi = _MAX_ANGLE_DEG / _DEG_PER_UNIT[units]
                return f"positive and at most {hi:.6g} {units} (180 deg)"
            return f"positive and at most {_MAX_SCALE:g}"
        if self.kind in ("number", "int"):
            whole = "a whole number" if self.kind == "int" else "a number"
            if self.lo is not None and self.hi is not None:
                return (f"{whole} in {'(' if self.lo_open else '['}{self.lo:g}, "
                        f"{self.hi:g}{')' if self.hi_open else ']'}")
            if self.lo is not None:
                if self.lo == 0:
                    return ("positive and finite" if self.lo_open else "non-negative and finite") + \
                        (" (a whole number)" if self.kind == "int" else "")
                return f"{whole} {'>' if self.lo_open else '>='} {self.lo:g}"
            return f"a finite {whole[2:]}"
        if self.kind == "bool":
            return "true or false"
        if self.kind == "choice":
            return "one of " + ", ".join(str(c) for c in self.choices)
        if self.kind == "str":
            return "a text string"
        if self.kind == "column":
            return "a column name or a 0-based column index"
        if self.kind == "offset":
            return "auto, none or a finite number of seconds"
        if self.kind == "time":
            return "seconds or an ISO 8601 time"
        return self.kind

    def check(self, label: str, v, units: str | None = None):
        """``v`` converted to its plain type, or :class:`OptionError`."""
        def bad(what=None):
            what = what or f"must be {self.describe(units)}"
            return OptionError(f"{label} {what}, got {v!r}")

        k = self.kind
        if k == "bool":
            if not isinstance(v, bool):
                raise bad()
            return v
        if k == "choice":
            if isinstance(v, (list, dict, set)) or v not in self.choices or isinstance(v, bool):
                raise bad()
            return v
        if k == "str":
            if not isinstance(v, str):
                raise bad()
            return v
        if k == "column":
            if isinstance(v, bool) or not isinstance(v, (str, int)) or (isinstance(v, int) and v < 0):
                raise bad()
            return v
        if k == "time":
            if isinstance(v, str):
                return v
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise bad()
            return float(v)
        if k == "offset":
            if isinstance(v, str) and v in ("auto", "none"):
                return v
            f = _as_float(v)
            if f is None or not math.isfinite(f):
                raise OptionError(f"{label} must be auto, none or a finite number of seconds "
                                  f"(tested clock minus reference clock), got {v!r}")
            return f
        f = _as_float(v)
        if f is None:
            raise bad("must be a number")
        if k == "angle":
            hi = _MAX_ANGLE_DEG / _DEG_PER_UNIT[units] if units in _DEG_PER_UNIT else _MAX_SCALE
            if not (math.isfinite(f) and 0 < f <= hi):
                raise bad()
            return f
        if not math.isfinite(f):
            raise bad()
        if k == "int" and f != int(f):
            raise bad()
        if self.lo is not None and (f < self.lo or (self.lo_open and f == self.lo)):
            raise bad()
        if self.hi is not None and (f > self.hi or (self.hi_open and f == self.hi)):
            raise bad()
        return int(f) if k == "int" else f


def _as_float(v):
    if isinstance(v, bool):
        return None
    if isinstance(v, (int, float)):
        return float(v)
    if isinstance(v, str):
        try:
            return float(v)
        except ValueError:
            return None
    try:  # numpy scalars
        return float(v) if hasattr(v, "dtype") and v.ndim == 0 else None
    except (TypeError, ValueError):
        return None


_POS = Rule("number", lo=0, lo_open=True)
_NONNEG = Rule("number", lo=0)
_PROB = Rule("number", lo=0, hi=1, lo_open=True, hi_open=True)

#: Every setting's rule, by its name in the campaign file (CLI options use the same names).
RULES: dict[str, Rule] = {
    # the norm and the reference (angles in the campaign's units)
    "sigma_ref": Rule("angle"), "sigma_ref_max": Rule("angle"), "sigma_max": Rule("angle"),
    "bias_max": Rule("angle"),
    "eps_ref": Rule("number", lo=0, hi=1),
    "var_sigma_ref2": _NONNEG,
    "n_cal": Rule("number", lo=1, lo_open=True),
    # the method
    "P": _PROB,
    "M": Rule("number", lo=0, hi=1),
    "variant": Rule("choice", choices=(1, 2, 3)),
    "units": Rule("choice", choices=UNIT_NAMES),
    "tested_model": Rule("choice", choices=("normal", "uniform", "empirical")),
    "reference_model": Rule("choice", choices=("normal", "uniform")),
    "model": Rule("choice", choices=("2", "normal", "2a", "2b", "2c", "empirical")),
    "correlation": Rule("choice", choices=("auto", "iid")),
    "title": Rule("str"),
    "stream": Rule("bool"),
    "tolerance_confidence": _PROB,
    # alignment
    "offset": Rule("offset"),
    "tolerance_s": _POS, "max_gap_s": _POS,
    "interpolate": Rule("bool"), "compensate_rate": Rule("bool"),
    "correction": Rule("str"),
    # a file and how to read it
    "path": Rule("str"),
    "format": Rule("choice", choices=FORMATS),
    "time_column": Rule("column"), "date_column": Rule("column"), "heading_column": Rule("column"),
    "column": Rule("column"),
    "lat_column": Rule("column"), "lon_column": Rule("column"), "speed_column": Rule("column"),
    "course_column": Rule("column"), "rot_column": Rule("column"), "roll_column": Rule("column"),
    "pitch_column": Rule("column"),
    "time_format": Rule("str"), "sentence": Rule("str"), "talker": Rule("str"),
    "unit": Rule("choice", choices=UNIT_NAMES),
    "decimal": Rule("choice", choices=(".", ",")),
    "start_time": Rule("time"),
    "rate": _POS,
    "allow_missing_checksum": Rule("bool"),
    "year": Rule("int", lo=1900, hi=2200), "records": Rule("bool"),
    "magnetic_variation_deg": Rule("number", lo=-180, hi=180), "navigation": Rule("bool"),
    "name": Rule("str"),
    "is_reference": Rule("bool"),
    # command-line only (estimate, plan, risk, simulate, plan-hat)
    "n": Rule("number", lo=2),
    "var": _NONNEG,
    "mean": Rule("number"),
    "mu4": _NONNEG,
    "k": _POS,
    "mu": _POS,
    "mu_beta": _POS,
    "target_eps": _POS,
    "target_alpha": _PROB, "target_beta": _PROB,
    "n_eff": Rule("number", lo=1),
    "sigmas": Rule("angle"), "third": Rule("angle"),
    "eps_ref_better": Rule("number", lo=0, hi=1),
    "repetitions": Rule("int", lo=1),
    "seed": Rule("int", lo=0),
}


def check(name: str, value, *, label: str | None = None, units: str | None = None):
    """Check ``value`` against the rule of setting ``name``; returns it in its plain type.

    Parameters
    ----------
    name : the setting's name in the campaign file (``"sigma_max"``, ``"P"``, ``"sentence"``).
    value : the value given.
    label : how the message names it (``"--sigma-max"``, ``"'norm.sigma_max'"``); default ``name``.
    units : the angle unit of the campaign, for the upper bound of an angle.

    Raises
    ------
    OptionError
        One line: ``"<label> must be <allowed range>, got <value>"``.

    Examples
    --------
    >>> check("sigma_max", "2", label="--sigma-max", units="arcmin")
    2.0
    >>> check("M", 2, label="'M'")
    Traceback (most recent call last):
    ...
    headcheck.options.OptionError: 'M' must be a number in [0, 1], got 2
    """
    return RULES[name].check(label or name, value, units=units)
