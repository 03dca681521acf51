"""The errors of the control design, in the toolkit's one hierarchy (`dynamics.errors`).

An invalid design input (a controller name, a shaper's mode, an operating point out of range) is a
`DesignError`, an `InputError` and so a `ValueError`; a design that finds no answer on valid input (no
mode of the asked kind in a linear model) is a `DesignFailure`, a `ComputationError` and so a
`RuntimeError`. Studies map the first to exit code 2, the second to 3.
"""
from __future__ import annotations

import math

import numpy as np

from dynamics.errors import ComputationError, InputError
from dynamics.validated import is_number

__all__ = ["DesignError", "DesignFailure", "check_flag", "check_number", "check_whole_number"]


class DesignError(InputError):
    """A design input is invalid: the message names it, its unit and the allowed range."""


class DesignFailure(ComputationError):
    """A design step found no answer on valid input (e.g. no mode of the asked kind at an operating point)."""


def check_number(name: str, unit: str, value, low: float, high: float, *, low_open: bool = False,
                 high_open: bool = False) -> float:
    """The value as a float if it is a number within [low, high] (ends open as asked), else a DesignError
    that names it, its unit and the allowed range ("name [unit], allowed (0, inf): got ...")."""
    interval = f"{'(' if low_open else '['}{_end(low)}, {_end(high)}{')' if high_open else ']'}"
    inside = is_number(value) and (low < value if low_open else low <= value) and (value < high if high_open else value <= high)
    if not inside:
        raise DesignError(f"{name} [{unit}], allowed {interval}: got {value!r}")
    return float(value)


def check_whole_number(name: str, value, low: int, what: str = "") -> int:
    """The value as an int if it is a whole number ≥ low (a Python or numpy integer, never a bool), else a
    DesignError naming it ("name [-]: a whole number ≥ low, got ...")."""
    whole = isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))
    if not whole or value < low:
        raise DesignError(f"{name} [-]: a whole number ≥ {low}{what}, got {value!r}")
    return int(value)


def check_flag(name: str, value) -> bool:
    """The value as a bool if it is one (Python's or numpy's), else a DesignError: "name: must be true or false"."""
    if not isinstance(value, (bool, np.bool_)):
        raise DesignError(f"{name}: must be true or false, got {value!r}")
    return bool(value)


def _end(value: float) -> str:
    return {math.inf: "inf", -math.inf: "-inf", math.pi: "pi"}.get(value, f"{value:g}")
