"""The damping law, an input shaper and an actuator, run as a sampled drive of dynamics' simulator.

Every sample the law reads the cable tension (load pin), the span angle (hinge encoder) and the chassis
pitch (inclinometer) from the state, forms the dynamic tension, updates its washout filter, adds its correction to the nominal drum-speed command, and the
actuator turns the command into a drum acceleration (first-order lag, acceleration limit).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from dynamics.drive import FeedbackLaw, SpeedTable
from dynamics.model import state
from dynamics.simulate import Simulator

from .actuators import Actuator
from .damping import GainSchedule

SAMPLE_TIME_S = 0.005  # 200 Hz: 8 samples per period of a 25 Hz phenomenon, 5x the hydraulic lag


@dataclass
class DampedDrive:
    """Nominal drum-speed command (a function of time), optionally shaped and damped, through an actuator.

    With nominal_angle_rad (the nominal drum angle over time) a slow drum-encoder loop makes the payout
    follow the nominal one, so that what the damping held back at the start is paid back before the
    schedule stops the drum (a schedule's end must find the span horizontal)."""

    simulator: Simulator
    actuator: Actuator
    nominal_rad_s: Callable[[float], float]
    schedule: GainSchedule | None = None
    sample_time_s: float = SAMPLE_TIME_S
    nominal_angle_rad: Callable[[float], float] | None = None  # drum encoder tracking of the nominal payout
    position_gain_per_s: float = 0.5  # the tracking loop's bandwidth, far below the 1-6 Hz damping band

    def feedback_law(self) -> FeedbackLaw:
        """A fresh law (its filter starts at rest) for one simulation."""
        model, p = self.simulator.model, self.simulator.start.parameter_vector
        h = self.sample_time_s
        tau = self.actuator.time_constant_s
        a_max = self.actuator.accel_limit_rad_s2(self.simulator.params)
        v_max = self.actuator.speed_limit_rad_s(self.simulator.params)
        filt = {"last_tension": None, "high_pass": 0.0}

        def law(t: float, x: np.ndarray) -> float:
            command = self.nominal_rad_s(t)
            if self.schedule is not None and command > 0.0:  # a parked drum is braked, not modulated
                y = model.output_expressions(x, 0.0, p)
                tension = float(y["tension_N"] - y["static_tension_N"])  # load pin less the static tension
                gain, washout = self.schedule.at(state(x, "omega_rad"))
                last = tension if filt["last_tension"] is None else filt["last_tension"]
                filt["high_pass"] = (filt["high_pass"] + tension - last) / (1.0 + washout * h)  # backward Euler
                filt["last_tension"] = tension
                command += gain * filt["high_pass"]
                if self.nominal_angle_rad is not None:  # pay back what the damping held back
                    command += self.position_gain_per_s * (self.nominal_angle_rad(t) - state(x, "drum_angle_rad"))
            command = min(max(command, 0.0), v_max)
            return float(np.clip((command - state(x, "drum_speed_rad_s")) / tau, -a_max, a_max))

        return FeedbackLaw(law, initial_speed_rad_s=0.0, sample_time_s=h)


CONTROLLERS = ("none", "zvd", "feedback", "zvd+feedback")
STEP_RISE_S = 1e-3  # an ideal drive's "step" in a speed table


def drive_for(simulator: Simulator, drum_speed_rad_s: float, controller: str, actuator: Actuator | None = None,
              schedule: GainSchedule | None = None, shaper=None):
    """The drive of one case: the paper's constant speed, shaped and/or damped, through an actuator.

    actuator None is the paper's ideal drive (the drum at speed at once), which cannot take feedback.
    """
    if controller not in CONTROLLERS:
        raise ValueError(f"controller must be one of {CONTROLLERS}, got {controller!r}")
    shaped = "zvd" in controller
    if shaped and shaper is None:
        raise ValueError(f"controller {controller!r} needs a shaper")
    if actuator is None:
        if "feedback" in controller:
            raise ValueError("the ideal drive has no actuator to take feedback; give one")
        if not shaped:
            return SpeedTable.constant(drum_speed_rad_s)
        levels = np.cumsum(shaper.amplitudes) * drum_speed_rad_s
        times = np.concatenate([[0.0], np.repeat(shaper.times_s[1:], 2) + np.tile([0.0, STEP_RISE_S],
                                                                                    shaper.times_s.size - 1)])
        speeds = np.ravel(np.column_stack([levels[:-1], levels[1:]]))
        return SpeedTable(times, np.concatenate([[levels[0]], speeds]))
    nominal = (lambda t: shaper.step(t, drum_speed_rad_s)) if shaped else (lambda t: drum_speed_rad_s)
    return DampedDrive(simulator, actuator, nominal, schedule if "feedback" in controller else None).feedback_law()
