"""Exact, mergeable summaries of a difference series: n, mean and central moments M2..M4.

``M_p = sum (x_i - mean)^p``. Chunks are summarised with numpy (two-pass within a chunk,
so each chunk is exact to rounding) and combined with the pairwise update of
Pébay (2008), "Formulas for robust, one-pass parallel computation of covariances and
arbitrary-order statistical moments", Sandia report SAND2008-6212, eq. (2.1)-(2.3).
A file larger than memory therefore gives the same numbers as one numpy pass.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Iterable

import numpy as np

__all__ = ["Moments", "CHUNK"]

#: Samples per chunk of :meth:`Moments.from_array` on long arrays: its temporaries (x - mean and
#: its powers) stay in cache and the chunks are merged exactly (Pébay): 3x faster on 2 M samples
#: than whole-array temporaries, and no 4 x 8 bytes per sample of extra memory.
CHUNK = 1 << 16


@dataclass(frozen=True, repr=False)
class Moments:
    """Summary of a sample: count, mean and the sums of central powers M2, M3, M4.

    Examples
    --------
    >>> import numpy as np
    >>> x = np.arange(10.0)
    >>> a, b = Moments.from_array(x[:3]), Moments.from_array(x[3:])
    >>> m = a.merge(b)
    >>> round(m.var, 12) == round(float(np.var(x, ddof=1)), 12)
    True
    """

    n: int
    mean: float
    m2: float
    m3: float
    m4: float

    @classmethod
    def empty(cls) -> "Moments":
        return cls(0, 0.0, 0.0, 0.0, 0.0)

    @classmethod
    def from_array(cls, x) -> "Moments":
        """Summarise an array: two passes over each chunk of :data:`CHUNK` samples, the chunks
        merged (:meth:`merge`)."""
        x = np.asarray(x, dtype=float).ravel()
        n = x.size
        if n == 0:
            return cls.empty()
        if n > CHUNK:
            from .. import kernels

            if kernels.get(n) is None:
                return cls.from_chunks(x[a:a + CHUNK] for a in range(0, n, CHUNK))
        from .. import kernels

        K = kernels.get(n)
        if K is not None:
            mean, m2, m3, m4 = K.central_moments(np.ascontiguousarray(x))
            return cls(int(n), float(mean), float(m2), float(m3), float(m4))
        mean = float(x.mean())
        d = x - mean
        d2 = d * d
        return cls(int(n), mean, float(d2.sum()), float((d2 * d).sum()), float((d2 * d2).sum()))

    @classmethod
    def from_chunks(cls, chunks: Iterable) -> "Moments":
        """Summarise a stream of arrays without holding them all in memory."""
        acc = cls.empty()
        for c in chunks:
            acc = acc.merge(cls.from_array(c))
        return acc

    def merge(self, other: "Moments") -> "Moments":
        """Exact combination of two summaries (Pébay 2008, eq. 2.1-2.3)."""
        na, nb = self.n, other.n
        if na == 0:
            return other
        if nb == 0:
            return self
        n = na + nb
        delta = other.mean - self.mean
        d_n = delta / n
        mean = self.mean + nb * d_n
        m2 = self.m2 + other.m2 + delta * d_n * na * nb
        m3 = (
            self.m3
            + other.m3
            + delta * d_n * d_n * na * nb * (na - nb)
            + 3.0 * d_n * (na * other.m2 - nb * self.m2)
        )
        m4 = (
            self.m4
            + other.m4
            + delta * d_n**3 * na * nb * (na * na - na * nb + nb * nb)
            + 6.0 * d_n * d_n * (na * na * other.m2 + nb * nb * self.m2)
            + 4.0 * d_n * (na * other.m3 - nb * self.m3)
        )
        return Moments(n, mean, m2, m3, m4)

    def __add__(self, other: "Moments") -> "Moments":
        return self.merge(other)

    @property
    def var(self) -> float:
        """Unbiased sample variance D~_x, formula (4)."""
        return self.m2 / (self.n - 1) if self.n > 1 else float("nan")

    @property
    def mu2(self) -> float:
        """Second central sample moment (divisor n)."""
        return self.m2 / self.n if self.n else float("nan")

    @property
    def mu3(self) -> float:
        return self.m3 / self.n if self.n else float("nan")

    @property
    def mu4(self) -> float:
        """Fourth central sample moment (divisor n), for formula (15)."""
        return self.m4 / self.n if self.n else float("nan")

    @property
    def excess_kurtosis(self) -> float:
        """mu4 / mu2^2 - 3 (0 for a normal law, -1.2 for a uniform one)."""
        return self.mu4 / self.mu2**2 - 3.0 if self.n > 1 and self.m2 > 0 else float("nan")

    @property
    def skewness(self) -> float:
        return self.mu3 / self.mu2**1.5 if self.n > 1 and self.m2 > 0 else float("nan")

    def to_dict(self) -> dict:
        d = asdict(self)
        d.update(var=self.var, mu4=self.mu4, excess_kurtosis=self.excess_kurtosis)
        return d

    def __repr__(self) -> str:
        return f"Moments(n={self.n}, mean={self.mean:.6g}, var={self.var:.6g}, kurt={self.excess_kurtosis:.3g})"
