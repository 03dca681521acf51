"""Figures of merit of a start-up transient: decay time, tension swing, and the case table's row."""
from __future__ import annotations

import numpy as np

from dynamics.simulate import Trajectory

DECAY_FRACTION = 0.05  # the envelope must stay under 5 % of the first peak
FIRST_PEAK_WINDOW_S = 3.0  # the first peak of the start-up oscillation falls in this window
SWING_WINDOW_S = 15.0  # the paper's start-up transient


def dynamic_tension_N(trajectory: Trajectory) -> np.ndarray:
    """T − T_static: the oscillating part of the cable tension."""
    return trajectory.tension_N - trajectory.outputs["static_tension_N"]


def decay_time_s(t_s: np.ndarray, signal: np.ndarray, fraction: float = DECAY_FRACTION) -> float:
    """Last time |signal| exceeds `fraction` of its first peak (in the first FIRST_PEAK_WINDOW_S)."""
    magnitude = np.abs(signal)
    first_peak = magnitude[t_s <= FIRST_PEAK_WINDOW_S].max()
    above = np.nonzero(magnitude > fraction * first_peak)[0]
    return float(t_s[above[-1]]) if above.size else 0.0


def case_row(trajectory: Trajectory) -> dict:
    """Decay time (dynamic tension), lowering time, tension extremes and the first-15-s swing."""
    dynamic = dynamic_tension_N(trajectory)
    early = trajectory.t_s <= SWING_WINDOW_S
    return {
        "decay_time_s": decay_time_s(trajectory.t_s, dynamic),
        "lowering_time_s": trajectory.lowering_time_s,
        "peak_tension_N": float(trajectory.tension_N.max()),
        "min_tension_N": float(trajectory.tension_N.min()),
        "tension_swing_15s_N": float(np.ptp(dynamic[early])),
        "slack": bool(trajectory.slack.any()),
    }
