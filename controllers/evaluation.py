"""Figures of merit of a start-up transient on the nonlinear model: decay time, tension swing, the case
table's row, and the robustness check of a design on a perturbed bridge.

The decay is measured on the dynamic tension T − T_static (what the damping law feeds back), because the
total tension's swing is dominated by the static fall from the start to the end, which no drive changes.
"""
from __future__ import annotations

import math
from typing import Mapping

import numpy as np

from dynamics.model import DEFAULT_VARIANT, PARAMETER_NAMES
from dynamics.parameters import Parameters
from dynamics.simulate import Simulator, Trajectory

from .actuators import Actuator
from .damped_drive import drive_for
from .damping import GainSchedule
from .errors import DesignError

DECAY_FRACTION = 0.05  # the envelope must stay under 5 % of the first peak
FIRST_PEAK_WINDOW_S = 3.0  # the first peak of the start-up oscillation falls in this window
SWING_WINDOW_S = 15.0  # the paper's start-up transient


def dynamic_tension_N(trajectory: Trajectory) -> np.ndarray:
    """The oscillating part of the cable tension, T − T_static.

    Parameters
    ----------
    trajectory : dynamics.Trajectory
        A simulated run.

    Returns
    -------
    numpy.ndarray
        T − T_static [N] over the run's time.
    """
    return trajectory["tension_N"] - trajectory["static_tension_N"]


def decay_time_s(t_s: np.ndarray, signal: np.ndarray, fraction: float = DECAY_FRACTION) -> float:
    """The last time |signal| exceeds a fraction of its first peak (the peak within FIRST_PEAK_WINDOW_S).

    Parameters
    ----------
    t_s : numpy.ndarray
        Times [s], increasing from 0.
    signal : numpy.ndarray
        The signal at those times (any unit).
    fraction : float, optional
        The fraction of the first peak [-], in (0, 1).

    Returns
    -------
    float
        The decay time [s]; 0 if the signal never exceeds it.
    """
    if not 0.0 < fraction < 1.0:
        raise DesignError(f"fraction [-], allowed (0, 1): got {fraction!r}")
    window = t_s <= FIRST_PEAK_WINDOW_S
    if t_s.shape != signal.shape or not window.any():
        raise DesignError(f"t_s [s], signal: equal shapes with samples in the first {FIRST_PEAK_WINDOW_S} s, "
                          f"got {t_s.shape}, {signal.shape}")
    magnitude = np.abs(signal)
    first_peak = magnitude[window].max()
    above = np.nonzero(magnitude > fraction * first_peak)[0]
    return float(t_s[above[-1]]) if above.size else 0.0


def case_row(trajectory: Trajectory) -> dict:
    """One row of the case table.

    Parameters
    ----------
    trajectory : dynamics.Trajectory
        A run that reached the end of the lowering.

    Returns
    -------
    dict
        decay_time_s (of the dynamic tension), lowering_time_s, peak_tension_N, min_tension_N,
        tension_swing_15s_N (peak-to-peak of the dynamic tension over SWING_WINDOW_S) and slack (bool).
    """
    dynamic = dynamic_tension_N(trajectory)
    early = trajectory.t_s <= SWING_WINDOW_S
    tension = trajectory["tension_N"]
    return {
        "decay_time_s": decay_time_s(trajectory.t_s, dynamic),
        "lowering_time_s": trajectory.lowering_time_s,
        "peak_tension_N": float(tension.max()),
        "min_tension_N": float(tension.min()),
        "tension_swing_15s_N": float(np.ptp(dynamic[early])),
        "slack": bool(trajectory.slack.any()),
    }


def start_static_tension_N(simulator: Simulator) -> float:
    """The static cable tension at the start of lowering, before the drum turns (no drive changes it).

    Parameters
    ----------
    simulator : dynamics.Simulator
        The bridge and model variant.

    Returns
    -------
    float
        The tension [N].
    """
    start = simulator.start
    return float(simulator.model.output_expressions(start.state, 0.0, start.parameter_vector)["static_tension_N"])


def robustness_case(params: Parameters, factors: Mapping[str, float], drum_speed_rad_s: float,
                    actuator: Actuator, schedule: GainSchedule) -> dict:
    """Open and closed loop on a perturbed bridge, the controller designed on the nominal one.

    Parameters
    ----------
    params : dynamics.Parameters
        The nominal bridge.
    factors : mapping of str to float
        Factors [-] (> 0) on named parameters, e.g. {"k_c": 1.2}.
    drum_speed_rad_s : float
        The lowering's drum speed [rad/s].
    actuator : Actuator
        The drive of the closed loop.
    schedule : GainSchedule
        The damping law designed on the nominal bridge.

    Returns
    -------
    dict
        {"open_loop": case_row, "closed_loop": case_row, "start_static_tension_N": float} of the
        perturbed bridge (the open loop is the paper's ideal drive).
    """
    unknown = sorted(set(factors) - set(PARAMETER_NAMES))
    if unknown:
        raise DesignError(f"factors: unknown parameters {unknown}; known: {PARAMETER_NAMES}")
    bad = {name: f for name, f in factors.items() if not 0.0 < f < math.inf}
    if bad:
        raise DesignError(f"factors [-], allowed (0, inf): got {bad}")
    perturbed = params.replace(**{name: getattr(params, name) * f for name, f in factors.items()})
    sim = Simulator(perturbed, DEFAULT_VARIANT)
    return {"open_loop": case_row(sim.run(drive_for(sim, drum_speed_rad_s, "none"))),
            "closed_loop": case_row(sim.run(drive_for(sim, drum_speed_rad_s, "feedback", actuator, schedule))),
            "start_static_tension_N": start_static_tension_N(sim)}
