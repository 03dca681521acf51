"""The uncertain parameters of the global study and of the Monte Carlo, with their ranges and why.

A factor is one sampled variable (uniform between low and high) and how it sets `Parameters` fields:
"scale" multiplies the nominal values by it, "log2" by 2**x (so x uniform in [-1, 1] is a log-uniform
factor 0.5-2), "offset" adds it. docs/sensitivity.md gives the same table with its sources.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dynamics.parameters import Parameters

KINDS = ("scale", "log2", "offset")


@dataclass(frozen=True)
class Factor:
    """One uncertain quantity: its sampled range and the `Parameters` fields it moves."""

    name: str
    fields: tuple[str, ...]
    kind: str
    low: float
    high: float
    unit: str
    justification: str

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"{self.name}: kind must be one of {KINDS}, got {self.kind!r}")
        if not self.low < self.high:
            raise ValueError(f"{self.name}: need low < high, got {self.low}, {self.high}")

    def overrides(self, x: float, base: Parameters) -> dict[str, float]:
        """The parameter values at sampled value x."""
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
        """The range as an engineer reads it: ×0.70–1.30, ×0.5–2 (log-uniform), ±0.002 rad."""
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


def by_name(names: list[str] | None = None) -> tuple[Factor, ...]:
    """The factors with these names (default: all), in the order given."""
    if names is None:
        return FACTORS
    known = {f.name: f for f in FACTORS}
    unknown = sorted(set(names) - set(known))
    if unknown:
        raise ValueError(f"unknown factor(s) {unknown}; known: {list(known)}")
    return tuple(known[n] for n in names)


def salib_problem(factors: tuple[Factor, ...]) -> dict:
    """SALib's problem description of the factors."""
    return {"num_vars": len(factors), "names": [f.name for f in factors], "bounds": [[f.low, f.high] for f in factors]}


def item_maker(factors: tuple[Factor, ...], base: Parameters):
    """row of sampled values -> batch item {"x": {factor: value}, "overrides": {parameter: value}}."""
    def item(row: np.ndarray) -> dict:
        overrides: dict[str, float] = {}
        for factor, x in zip(factors, row):
            overrides.update(factor.overrides(float(x), base))
        return {"x": {f.name: float(x) for f, x in zip(factors, row)}, "overrides": overrides}
    return item
