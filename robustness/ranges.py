"""The uncertain parameters of the global study and of the Monte Carlo, with their ranges and why.

A factor is one sampled variable (uniform between low and high) and how it sets `Parameters` fields:
"scale" multiplies the nominal values by it, "log2" by 2**x (so x uniform in [-1, 1] is a log-uniform
factor 0.5-2), "offset" adds it. docs/sensitivity.md gives the same table with its sources. A `Factor`
has the ``.name``, ``.low`` and ``.high`` that `analysis.sampling` samples.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Callable, Sequence

import numpy as np

from dynamics.errors import InputError
from dynamics.parameters import Parameters

__all__ = ["FACTORS", "KINDS", "Factor", "FactorError", "item_maker"]

KINDS = ("scale", "log2", "offset")
_FIELDS = frozenset(f.name for f in fields(Parameters))


class FactorError(InputError):
    """An uncertain factor is malformed: unknown kind or parameter field, or an empty range."""


@dataclass(frozen=True)
class Factor:
    """One uncertain quantity: its sampled range and the `Parameters` fields it moves.

    Parameters
    ----------
    name : str
        The factor's name (a column of the samples).
    fields : tuple of str
        The `Parameters` fields it sets, at least one.
    kind : str
        How a sampled value x sets them: ``"scale"`` (nominal·x), ``"log2"`` (nominal·2**x) or
        ``"offset"`` (nominal + x).
    low : float
        Lower end of the sampled range.
    high : float
        Upper end of the sampled range, > low.
    unit : str
        Unit of the sampled value (``"-"`` for a scale).
    justification : str
        Why this range: the source or the argument.
    """

    name: str
    fields: tuple[str, ...]
    kind: str
    low: float
    high: float
    unit: str
    justification: str

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise FactorError(f"{self.name}: kind must be one of {KINDS}, got {self.kind!r}")
        if not isinstance(self.fields, tuple) or not self.fields:
            raise FactorError(f"{self.name}: fields must be a non-empty tuple of Parameters fields, "
                              f"got {self.fields!r}")
        unknown = sorted(set(self.fields) - _FIELDS)
        if unknown:
            raise FactorError(f"{self.name}: {unknown} are not Parameters fields")
        if not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in (self.low, self.high)):
            raise FactorError(f"{self.name}: low and high must be numbers [{self.unit}], "
                              f"got {self.low!r}, {self.high!r}")
        if not (math.isfinite(self.low) and math.isfinite(self.high) and self.low < self.high):
            raise FactorError(f"{self.name}: need finite low < high [{self.unit}], got {self.low}, {self.high}")

    def overrides(self, x: float, base: Parameters) -> dict[str, float]:
        """The parameter values at a sampled value.

        Parameters
        ----------
        x : float
            The sampled value, in the factor's unit.
        base : Parameters
            The nominal parameters the factor moves.

        Returns
        -------
        dict of str to float
            {field: value} for each of the factor's fields.
        """
        out = {}
        for name in self.fields:
            nominal = getattr(base, name)
            if self.kind == "scale":
                out[name] = nominal * float(x)
            elif self.kind == "log2":
                out[name] = nominal * 2.0 ** float(x)
            else:
                out[name] = nominal + float(x)
        return out

    def range_label(self) -> str:
        """The range as an engineer reads it.

        Returns
        -------
        str
            E.g. ``"×0.70–1.30 (uniform)"``, ``"×0.5–2 (log-uniform)"``, ``"±0.002 rad (uniform)"``.
        """
        if self.kind == "scale":
            return f"×{self.low:.2f}–{self.high:.2f} (uniform)"
        if self.kind == "log2":
            return f"×{2 ** self.low:.2g}–{2 ** self.high:.2g} (log-uniform)"
        if -self.low == self.high:
            return f"±{self.high:g} {self.unit} (uniform)"
        return f"{self.low:+g} to {self.high:+g} {self.unit} (uniform)"


FACTORS: tuple[Factor, ...] = (
    Factor("k_c", ("k_c",), "scale", 0.7, 1.3, "-",
           "cable stiffness: a wire rope's effective modulus depends on its construction, lay and bedding-in "
           "(a new rope stretches more than a bedded-in one) and the reeved length changes with the drum "
           "layers; Table 1 gives one value with no source: ±30 %"),
    Factor("m_b", ("m_b", "J_b"), "scale", 0.9, 1.1, "-",
           "span mass, with its inertia J_b scaled alike (a uniformly heavier span): fabrication tolerances, "
           "fitted equipment, mud, water or ice on the deck: ±10 %"),
    Factor("b_c", ("b_c",), "log2", -1.0, 1.0, "-",
           "cable damping: not measured in the paper (500 N·s/m, light); damping values identified on "
           "structures scatter by a factor of two either way: ×0.5–2"),
    Factor("chassis_damping", ("b_fs", "b_ft", "b_ro"), "log2", -1.0, 1.0, "-",
           "suspension, tyre and outrigger damping together (one factor: the shock absorbers' wear and "
           "temperature dominate, the tyre and outrigger values are small): ×0.5–2"),
    Factor("gamma6", ("gamma6",), "offset", -0.002, 0.002, "rad",
           "angle H-F-G2 (sheave, hinge, chassis): an as-built angle differs from the drawing by fabrication "
           "and assembly tolerances; ±0.002 rad (±0.11°, ±14 mm over FH = 7 m). The start is only 0.017 rad "
           "above the cable's dead centre, so this already moves the start tension by about ±12 %; at 0.017 rad "
           "the start has no equilibrium"),
    Factor("transmission_ratio", ("transmission_ratio",), "scale", 0.99, 1.01, "-",
           "engine-to-drum ratio: calibrated on the paper's 52 s at 1800 rpm, which is given to the second "
           "(±0.5 s of 52 s): ±1 %"),
)


def item_maker(factors: Sequence[Factor], base: Parameters) -> Callable[[np.ndarray], dict]:
    """The function that turns a sampled row into a batch item.

    Parameters
    ----------
    factors : sequence of Factor
        The sampled factors, in the order of the row's columns.
    base : Parameters
        The nominal parameters the factors move.

    Returns
    -------
    callable
        row -> ``{"x": {factor: value}, "overrides": {parameter: value}}``; a row of another length
        raises FactorError.
    """
    factors = tuple(factors)

    def item(row: np.ndarray) -> dict:
        if len(row) != len(factors):
            raise FactorError(f"row: need one value per factor ({len(factors)}), got {len(row)}")
        overrides: dict[str, float] = {}
        for factor, x in zip(factors, row):
            overrides.update(factor.overrides(float(x), base))
        return {"x": {f.name: float(x) for f, x in zip(factors, row)}, "overrides": overrides}
    return item
