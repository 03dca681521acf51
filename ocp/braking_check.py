"""The braking proxy against simulated instantaneous drum stops along a trajectory."""
from __future__ import annotations

import numpy as np

from dynamics.simulate import Simulator, Trajectory
from dynamics.stops import abrupt_stop

from .constraints import NamedConstraint


def braking_check(braking: NamedConstraint, simulator: Simulator, trajectory: Trajectory,
                  times_s: np.ndarray) -> list[dict]:
    """At each time: the proxy's stop tension and the peak tension of a simulated dead stop of the drum.

    Parameters
    ----------
    braking : NamedConstraint
        The braking constraint (its values are the proxy's stop tension [N]).
    simulator : Simulator
        The bridge's simulator, for the dead stops.
    trajectory : Trajectory
        The simulated lowering.
    times_s : ndarray
        Times [s] at which the drum is stopped (the next sample of the trajectory is used).

    Returns
    -------
    list of dict
        One row per time: t_s, drum_speed_rad_s, tension_N, proxy_stop_tension_N, simulated_stop_peak_N,
        limit_N.
    """
    rows, proxies = [], braking.values(trajectory)
    for t in times_s:
        i = int(np.searchsorted(trajectory.t_s, t))
        state = trajectory.states[i]
        proxy = float(proxies[i])
        stop = abrupt_stop(simulator, state)
        rows.append({"t_s": float(trajectory.t_s[i]), "drum_speed_rad_s": float(trajectory.drum_speed_rad_s[i]),
                     "tension_N": float(trajectory.tension_N[i]), "proxy_stop_tension_N": proxy,
                     "simulated_stop_peak_N": stop.peak_tension_N, "limit_N": braking.upper})
    return rows
