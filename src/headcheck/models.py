"""The error-distribution models (2), (2a), (2b), (2c) and the empirical one.

Every model enters the method only through the fourth moment of the difference x = xi - xi_ref
of two independent errors. With g the excess kurtosis of each law (0 normal, -6/5 uniform)
the cumulants add, so (beyond the paper, which gives (2) and (2a) only)::

    mu4(x) - mu2(x)^2 = 2 D_x^2 + g_t sigma^4 + g_r sigma_ref^4

which with (15), D(D~_x) = (mu4 - mu2^2)/n, gives the four variants of (11):

    (2)  D(D~_x) = 2 D_x^2 / n                                   (11)
    (2a) D(D~_x) = (2/n) (D_x^2 - 3/5 sigma^4)                   (11a)
    (2b) D(D~_x) = (2/n) (D_x^2 - 3/5 sigma_ref^4)               (11b)
    (2c) D(D~_x) = (2/n) (D_x^2 - 3/5 (sigma^4 + sigma_ref^4))   (11c)

and "empirical" takes mu4 from the data, (15). The derivation of (12b), (12c), (14b), (14c)
and of the eps formula is in ``docs/models.md``.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["LAW_KURTOSIS", "LAWS", "ErrorModel", "MODELS", "get_model", "model_from_laws"]

#: Excess kurtosis of each law.
LAW_KURTOSIS = {"normal": 0.0, "uniform": -1.2}

#: The laws a model combines (K(P) of each law: :func:`headcheck.stats.intervals.k_factor`).
LAWS = tuple(LAW_KURTOSIS)


@dataclass(frozen=True, repr=False)
class ErrorModel:
    """A pair of error laws: the tested channel's and the reference's.

    ``tested_law`` / ``reference_law`` are "normal" or "uniform"; for the empirical model they are
    the laws used for the bounds, and the fourth moment comes from the data.
    """

    name: str
    tested_law: str
    reference_law: str
    empirical: bool = False

    @property
    def g_t(self) -> float:
        """Excess kurtosis of the tested error."""
        return LAW_KURTOSIS[self.tested_law]

    @property
    def g_r(self) -> float:
        """Excess kurtosis of the reference error."""
        return LAW_KURTOSIS[self.reference_law]

    def fourth_cumulant_term(self, sigma2: float, sigma_ref2: float) -> float:
        """g_t sigma^4 + g_r sigma_ref^4: the non-Gaussian part of mu4 - mu2^2."""
        return self.g_t * sigma2 * sigma2 + self.g_r * sigma_ref2 * sigma_ref2

    def to_dict(self) -> dict:
        return {
            "name": self.name,
            "tested_law": self.tested_law,
            "reference_law": self.reference_law,
            "empirical": self.empirical,
        }

    def __repr__(self) -> str:
        return f"ErrorModel({self.name}: tested {self.tested_law}, reference {self.reference_law})"


MODELS = {
    "2": ErrorModel("2", "normal", "normal"),
    "2a": ErrorModel("2a", "uniform", "normal"),
    "2b": ErrorModel("2b", "normal", "uniform"),
    "2c": ErrorModel("2c", "uniform", "uniform"),
}
_ALIASES = {"normal": "2", "(2)": "2", "(2a)": "2a", "(2b)": "2b", "(2c)": "2c"}


def get_model(name: str | ErrorModel = "2", *, tested_law: str | None = None,
              reference_law: str | None = None) -> ErrorModel:
    """Resolve a model by name: "2" (alias "normal"), "2a", "2b", "2c" or "empirical".

    Alternatively give the two laws and leave `name` None-like ("laws"): the matching paper model
    is returned. For "empirical", the laws (default normal) only set the K(P) of the bounds.

    Examples
    --------
    >>> get_model("2a").tested_law
    'uniform'
    >>> get_model("laws", tested_law="normal", reference_law="uniform").name
    '2b'
    """
    if isinstance(name, ErrorModel):
        return name
    key = str(name).strip().lower()
    if key == "empirical":
        return ErrorModel("empirical", tested_law or "normal", reference_law or "normal", True)
    if key == "laws":
        t, r = tested_law or "normal", reference_law or "normal"
        for m in MODELS.values():
            if (m.tested_law, m.reference_law) == (t, r):
                return m
        raise ValueError(f"unknown laws {t!r}/{r!r}; use normal or uniform")
    key = _ALIASES.get(key, key)
    if key not in MODELS:
        raise ValueError(f"unknown error model {name!r}; use 2 (normal), 2a, 2b, 2c or empirical")
    return MODELS[key]


def model_from_laws(tested_law: str | None = "normal", reference_law: str | None = "normal",
                    model: str | ErrorModel | None = None) -> ErrorModel:
    """THE rule "model from laws": an explicit `model` wins; else the paper's model of the two laws.

    ``tested_law`` "empirical" takes mu4 from the data (the reference law then sets nothing but
    is kept for the bounds). The CLI (``--model`` / ``--tested-model`` / ``--reference-model``)
    and the campaign file (``model`` / ``tested_model`` / ``reference_model``) both resolve
    through this function; use ``.name`` for the model's name.

    Examples
    --------
    >>> model_from_laws("uniform", "normal").name, model_from_laws(model="2c").name
    ('2a', '2c')
    >>> model_from_laws("empirical").empirical
    True
    """
    if model is not None and model != "":
        return get_model(model)
    t = (tested_law or "normal").strip().lower()
    r = (reference_law or "normal").strip().lower()
    if t == "empirical":
        return get_model("empirical", reference_law=r if r in LAW_KURTOSIS else None)
    if t not in LAW_KURTOSIS or r not in LAW_KURTOSIS:
        raise ValueError(f"laws must be one of {', '.join(LAWS)} (tested also 'empirical'); "
                         f"got {tested_law!r}/{reference_law!r}")
    return get_model("laws", tested_law=t, reference_law=r)
