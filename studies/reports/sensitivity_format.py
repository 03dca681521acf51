"""Number formats of the sensitivity report, and JSON-safe values."""
from __future__ import annotations


import numpy as np


def fmt(value, digits: int = 3) -> str:
    if value is None:
        return "–"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, (int, np.integer)):
        return str(value)
    return f"{value:.{digits}g}"


def pm(value: float | None, conf: float | None) -> str:
    if value is None:
        return "–"
    return f"{round(value, 3) + 0.0:.3f} ± " + ("–" if conf is None else f"{conf:.3f}")  # never "-0.000"


def two(value: float | None) -> str:
    return "–" if value is None else f"{value + 0.0:.2f}".replace("-0.00", "0.00")


def pct(p: float | None) -> str:
    return "–" if p is None else f"{100 * p:.1f} %"
