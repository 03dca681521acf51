"""The damping law, an input shaper and an actuator, run as a sampled drive of dynamics' simulator.

This is the nonlinear check of the linear design. Every sample (SAMPLE_TIME_S) the law reads what the
sensors would: the cable tension (load pin), the span angle (hinge encoder) and the chassis pitch
(inclinometer), all from the state; forms the dynamic tension T − T_static, updates its washout filter,
adds its correction to the nominal drum-speed command, and the actuator turns the command into a drum
acceleration (first-order lag, acceleration limit), the input the simulator integrates.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from dynamics.drive import FeedbackLaw, SpeedTable
from dynamics.model import state
from dynamics.simulate import Simulator

from .actuators import Actuator
from .damping import GainSchedule
from .errors import DesignError, check_number
from .instruments import signal_function
from .shaping import Shaper

SAMPLE_TIME_S = 0.005  # 200 Hz: 8 samples per period of a 25 Hz phenomenon, 5x the hydraulic lag
#: The drives of the case table: open loop, shaped step, tension feedback, both.
CONTROLLERS: tuple[str, ...] = ("none", "zvd", "feedback", "zvd+feedback")
STEP_RISE_S = 1e-3  # an ideal drive's "step" in a speed table: a ramp this short [s]


@dataclass
class DampedDrive:
    """A nominal drum-speed command, optionally damped, through an actuator: a sampled feedback drive.

    With nominal_angle_rad (the nominal drum angle over time) a slow drum-encoder loop makes the payout
    follow the nominal one, so that what the damping held back at the start is paid back before the
    schedule stops the drum (a schedule's end must find the span horizontal).

    Parameters
    ----------
    simulator : dynamics.Simulator
        The bridge the drive runs on (its model gives the sensors' readings).
    actuator : Actuator
        The drive's lag and limits.
    nominal_rad_s : callable
        The nominal drum-speed command [rad/s] as a function of time [s].
    schedule : GainSchedule, optional
        The damping law's gains; None runs the nominal command through the actuator undamped.
    sample_time_s : float, optional
        The law's sample time [s], > 0.
    nominal_angle_rad : callable, optional
        The nominal drum angle [rad] as a function of time [s], for the payout-tracking loop.
    position_gain_per_s : float, optional
        The tracking loop's bandwidth [1/s], far below the 1-6 Hz damping band.
    """

    simulator: Simulator
    actuator: Actuator
    nominal_rad_s: Callable[[float], float]
    schedule: GainSchedule | None = None
    sample_time_s: float = SAMPLE_TIME_S
    nominal_angle_rad: Callable[[float], float] | None = None
    position_gain_per_s: float = 0.5

    def __post_init__(self) -> None:
        check_number("sample_time_s", "s", self.sample_time_s, 0.0, math.inf, low_open=True, high_open=True)
        check_number("position_gain_per_s", "1/s", self.position_gain_per_s, 0.0, math.inf, high_open=True)

    def feedback_law(self) -> FeedbackLaw:
        """A fresh law for one simulation (its washout filter starts at rest).

        Returns
        -------
        dynamics.FeedbackLaw
            The drum acceleration as a function of time and state, sampled at sample_time_s, from the
            drum at rest.
        """
        p = self.simulator.start.parameter_vector
        loads = signal_function(self.simulator.variant, ("tension_N", "static_tension_N"))
        h = self.sample_time_s
        tau = self.actuator.time_constant_s
        a_max = self.actuator.accel_limit_rad_s2(self.simulator.params)
        v_max = self.actuator.speed_limit_rad_s(self.simulator.params)
        filt = {"last_tension": None, "high_pass": 0.0}

        def law(t: float, x: np.ndarray) -> float:
            command = self.nominal_rad_s(t)
            if self.schedule is not None and command > 0.0:  # a parked drum is braked, not modulated
                total, static = loads(x, p)
                tension = float(total - static)  # load pin less the static tension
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


def drive_for(simulator: Simulator, drum_speed_rad_s: float, controller: str, actuator: Actuator | None = None,
              schedule: GainSchedule | None = None, shaper: Shaper | None = None) -> SpeedTable | FeedbackLaw:
    """The drive of one case of the table: the paper's constant speed, shaped and/or damped, through an actuator.

    Parameters
    ----------
    simulator : dynamics.Simulator
        The bridge the drive runs on.
    drum_speed_rad_s : float
        The lowering's drum speed [rad/s], > 0.
    controller : str
        One of CONTROLLERS: "none", "zvd" (shaped step), "feedback" (tension feedback), "zvd+feedback".
    actuator : Actuator, optional
        The drive's lag and limits; None is the paper's ideal drive (the drum at speed at once), which
        has nothing to take feedback through.
    schedule : GainSchedule, optional
        The damping law's gains, needed for the feedback controllers.
    shaper : Shaper, optional
        The input shaper, needed for the zvd controllers.

    Returns
    -------
    dynamics.SpeedTable or dynamics.FeedbackLaw
        A speed table for the ideal drive, a feedback law through an actuator.
    """
    if controller not in CONTROLLERS:
        raise DesignError(f"controller: must be one of {CONTROLLERS}, got {controller!r}")
    check_number("drum_speed_rad_s", "rad/s", drum_speed_rad_s, 0.0, math.inf, low_open=True, high_open=True)
    shaped, damped = "zvd" in controller, "feedback" in controller
    if shaped and shaper is None:
        raise DesignError(f"shaper: controller {controller!r} needs one")
    if actuator is None:
        if damped:
            raise DesignError(f"actuator: controller {controller!r} needs one (the ideal drive cannot take feedback)")
        return _shaped_table(shaper, drum_speed_rad_s) if shaped else SpeedTable.constant(drum_speed_rad_s)
    if damped and schedule is None:
        raise DesignError(f"schedule: controller {controller!r} needs a gain schedule")
    nominal = (lambda t: shaper.step(t, drum_speed_rad_s)) if shaped else (lambda t: drum_speed_rad_s)
    return DampedDrive(simulator, actuator, nominal, schedule if damped else None).feedback_law()


def _shaped_table(shaper: Shaper, drum_speed_rad_s: float) -> SpeedTable:
    """The ideal drive's shaped step as a speed table: a staircase, each impulse a STEP_RISE_S ramp."""
    levels = np.cumsum(shaper.amplitudes) * drum_speed_rad_s  # the speed after each impulse
    times, speeds = [0.0], [levels[0]]
    for before, after, t in zip(levels[:-1], levels[1:], shaper.times_s[1:]):
        times += [t, t + STEP_RISE_S]
        speeds += [before, after]
    return SpeedTable(np.array(times), np.array(speeds))
