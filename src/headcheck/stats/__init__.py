"""Statistics shared by the method, diagnostics and the hat.

``moments``   exact mergeable moments (:class:`Moments`)
``intervals`` THE K(P), the interval type, effective dof and the scaled chi-square law
``autocorr``  THE autocovariance, Sokal window and n_eff (DIAG's module)
``steps``     THE median step of stamps (a log's period, the gap rule's unit)
"""

from __future__ import annotations

from .intervals import DofParts, Interval, k_factor
from .moments import Moments

__all__ = ["Moments", "Interval", "DofParts", "k_factor"]
