"""What happens when the drum stops dead: the snatch load and the sway the span is left with."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .drive import SpeedTable
from .simulate import Simulator, Trajectory


@dataclass(frozen=True)
class StopResponse:
    """The drum held from some state on: peak and least tension, span sway amplitude."""

    peak_tension_N: float
    min_tension_N: float
    sway_amplitude_rad: float
    trajectory: Trajectory


def abrupt_stop(simulator: Simulator, state: np.ndarray, duration_s: float = 3.0) -> StopResponse:
    """Stop the drum instantly at `state` and hold it for duration_s (no end event)."""
    trajectory = simulator.run(SpeedTable.constant(0.0), t_max_s=duration_s, initial_state=state, events=())
    tension = trajectory.tension_N
    return StopResponse(float(tension.max()), float(tension.min()),
                        0.5 * float(np.ptp(trajectory["omega_rad"])), trajectory)
