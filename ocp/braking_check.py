"""The braking proxy against simulated instantaneous drum stops along a trajectory."""
from __future__ import annotations

import numpy as np

from dynamics.simulate import Simulator, Trajectory
from dynamics.stops import abrupt_stop

from .constraints import NamedConstraint


def braking_check(braking: NamedConstraint, simulator: Simulator, trajectory: Trajectory,
                  times_s: np.ndarray) -> list[dict]:
    """At each time: the proxy's stop tension and the peak tension of a simulated dead stop of the drum."""
    rows = []
    for t in times_s:
        i = int(np.searchsorted(trajectory.t_s, t))
        state = trajectory.states[i]
        proxy = float(braking.values(state[None, :], trajectory.drum_acceleration_rad_s2[i:i + 1])[0])
        stop = abrupt_stop(simulator, state)
        rows.append({"t_s": float(trajectory.t_s[i]), "drum_speed_rad_s": float(state[9]),
                     "tension_N": float(trajectory.tension_N[i]), "proxy_stop_tension_N": proxy,
                     "simulated_stop_peak_N": stop.peak_tension_N, "limit_N": braking.upper})
    return rows
