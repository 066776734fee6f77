"""The reference channel: its sd sigma_ref, its norm sigma_ref_max, and how well sigma_ref is known.

The uncertainty of sigma_ref enters the method as D(sigma_ref^2), the variance of its estimate.
method.md gives three equivalent ways to state it:

    eps_ref = sqrt(D(sigma_ref)) / E(sigma_ref),   D(sigma_ref^2) ~= 4 eps_ref^2 sigma_ref^4
    N_cal calibration samples (Gaussian):          D(sigma_ref^2)  = 2 sigma_ref^4 / N_cal
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .jsonout import clean as _clean
from .stats import checks as _checks

__all__ = ["Reference"]


@dataclass(frozen=True, repr=False)
class Reference:
    """A reference channel of known accuracy.

    Parameters
    ----------
    sigma_ref : float
        The reference's actual sd (from calibration), or its norm if no better is known.
    var_sigma_ref2 : float
        D(sigma_ref^2), the variance of the estimate of sigma_ref^2 (0 = known exactly).
    sigma_ref_max : float, optional
        The reference's norm sigma_ref,max used by (5') and (5''); defaults to sigma_ref.

    Examples
    --------
    >>> r = Reference.from_eps_ref(0.5, 0.1)
    >>> round(r.var_sigma_ref2, 6)   # 4 * 0.1^2 * 0.5^4
    0.0025
    >>> round(Reference.from_n_cal(0.5, 200).eps_ref, 4)  # 1 / sqrt(2 * 200)
    0.05
    """

    sigma_ref: float
    var_sigma_ref2: float = 0.0
    sigma_ref_max: float | None = None

    def __post_init__(self):
        sr = _checks.positive("sigma_ref", self.sigma_ref)
        if sr * sr * sr * sr == math.inf:  # D(sigma_ref^2) and n_cal need sigma_ref^4
            raise ValueError(f"sigma_ref must be > 0 and below 1e75, got {self.sigma_ref!r}")
        _checks.non_negative("D(sigma_ref^2)", self.var_sigma_ref2)
        if self.sigma_ref_max is None:
            object.__setattr__(self, "sigma_ref_max", float(self.sigma_ref))
        else:
            _checks.positive("sigma_ref_max", self.sigma_ref_max)

    @classmethod
    def from_eps_ref(cls, sigma_ref: float, eps_ref: float, sigma_ref_max: float | None = None):
        """From the relative accuracy eps_ref = sd(sigma_ref)/sigma_ref."""
        eps_ref = _checks.non_negative("eps_ref", eps_ref)
        _checks.positive("sigma_ref", sigma_ref)
        v = 4.0 * eps_ref * eps_ref * sigma_ref * sigma_ref * sigma_ref * sigma_ref
        if math.isinf(v):
            raise ValueError(f"eps_ref must be >= 0 and below 1e50, got {eps_ref!r}")
        return cls(sigma_ref, v, sigma_ref_max)

    @classmethod
    def from_n_cal(cls, sigma_ref: float, n_cal: float, sigma_ref_max: float | None = None):
        """From the size of a Gaussian calibration sample: D(sigma_ref^2) = 2 sigma_ref^4 / N_cal."""
        n_cal = _checks.number("n_cal", n_cal, low=1.0, low_open=True, allow_inf=True)
        _checks.positive("sigma_ref", sigma_ref)
        if math.isinf(n_cal):
            return cls(sigma_ref, 0.0, sigma_ref_max)
        return cls(sigma_ref, 2.0 * sigma_ref**4 / n_cal, sigma_ref_max)

    @classmethod
    def from_any(cls, sigma_ref, *, eps_ref=None, var_sigma_ref2=None, n_cal=None,
                 sigma_ref_max=None):
        """Exactly one of eps_ref, var_sigma_ref2 (D(sigma_ref^2)), n_cal must be given."""
        given = [k for k, v in (("eps_ref", eps_ref), ("var_sigma_ref2", var_sigma_ref2),
                                ("n_cal", n_cal)) if v is not None]
        if len(given) != 1:
            raise ValueError("give exactly one of eps_ref, var_sigma_ref2 (D(sigma_ref^2)), n_cal"
                             + (f"; got {', '.join(given)}" if given else ""))
        if eps_ref is not None:
            return cls.from_eps_ref(sigma_ref, eps_ref, sigma_ref_max)
        if n_cal is not None:
            return cls.from_n_cal(sigma_ref, n_cal, sigma_ref_max)
        return cls(sigma_ref, var_sigma_ref2, sigma_ref_max)

    @property
    def sigma_ref2(self) -> float:
        return self.sigma_ref * self.sigma_ref

    @property
    def eps_ref(self) -> float:
        """sqrt(D(sigma_ref^2)) / (2 sigma_ref^2), the relative accuracy of sigma_ref.

        Rounded to 15 significant digits, so that an eps_ref given as 0.05 reads back as 0.05.
        """
        return float(f"{math.sqrt(self.var_sigma_ref2) / (2.0 * self.sigma_ref2):.15g}")

    @property
    def n_cal(self) -> float:
        """Equivalent Gaussian calibration size 2 sigma_ref^4 / D(sigma_ref^2) (inf if exact)."""
        return 2.0 * self.sigma_ref**4 / self.var_sigma_ref2 if self.var_sigma_ref2 else math.inf

    def to_dict(self) -> dict:
        return {
            "sigma_ref": self.sigma_ref,
            "sigma_ref_max": self.sigma_ref_max,
            "var_sigma_ref2": self.var_sigma_ref2,
            "eps_ref": self.eps_ref,
            "n_cal": _clean(self.n_cal),
        }

    def __repr__(self) -> str:
        return f"Reference(sigma_ref={self.sigma_ref:.6g}, eps_ref={self.eps_ref:.3g}, max={self.sigma_ref_max:.6g})"
