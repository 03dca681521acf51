"""What happens when the drum stops dead: the snatch load and the sway the span is left with."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .drive import SpeedTable
from .simulate import Simulator, Trajectory


@dataclass(frozen=True)
class StopResponse:
    """The drum held from some state on: peak and least tension, span sway amplitude.

    Parameters
    ----------
    peak_tension_N : float
        Highest cable tension [N] while the drum is held.
    min_tension_N : float
        Lowest cable tension [N] while the drum is held.
    sway_amplitude_rad : float
        Half the peak-to-peak span angle [rad] while the drum is held.
    trajectory : Trajectory
        The simulated hold.
    """

    peak_tension_N: float
    min_tension_N: float
    sway_amplitude_rad: float
    trajectory: Trajectory


def abrupt_stop(simulator: Simulator, state: np.ndarray, duration_s: float = 3.0) -> StopResponse:
    """Stop the drum instantly at `state` and hold it for duration_s (no end event).

    Parameters
    ----------
    simulator : Simulator
        The bridge's simulator.
    state : ndarray
        The state [SI] at which the drum stops; its drum speed is set to 0.
    duration_s : float
        How long the drum is held [s].

    Returns
    -------
    StopResponse
        The snatch load, the least tension and the sway of the hold.
    """
    trajectory = simulator.run(SpeedTable.constant(0.0), t_max_s=duration_s, initial_state=state, events=())
    tension = trajectory.tension_N
    return StopResponse(float(tension.max()), float(tension.min()),
                        0.5 * float(np.ptp(trajectory["omega_rad"])), trajectory)
