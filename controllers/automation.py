"""The automation on measured signals: the angle-indexed schedule through a drive, as the PLC would run it.

Every controller tick (SAMPLE_TIME_S) the law reads its instruments (`controllers.sensors`: noise, rate,
resolution, delay), looks up the drum-speed command from the measured span angle (`AngleSchedule`), read
ahead by the drum's turn over the drive's lag and the inclinometer's delay (measured drum speed × lag), adds the
damping loop's correction from the load pin on the hydraulic drive, and sends it to the drive. On the engine
path the command is an engine rpm, computed with the design bridge's transmission ratio: the bridge's own
ratio turns it into the drum speed. Once the measured span reaches horizontal the drum is braked and held;
once the supervision (`controllers.supervision`) sees an instrument fail, the drum is ramped to rest at the
schedule's own deceleration limit (the engine ramp of its `Limits`: a controlled stop, not the drive's
fastest) and held, and the fault is logged.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Callable

import casadi as ca

import numpy as np

from dynamics.dop853 import NativeFunction
from dynamics.drive import FeedbackLaw
from dynamics.errors import SimulationError
from dynamics.model import state
from dynamics.simulate import Simulator, model_for
from ocp import MinimumTimeLowering, ScheduleRun, Verification, run_schedule
from ocp.constraints import drum_limits

from .actuators import Actuator
from .angle_schedule import AngleSchedule
from .closed_loop import SAMPLE_TIME_S
from .damping import GainSchedule
from .errors import check_number
from .sensors import SENSORS, Sensor, SensorReader
from .supervision import Fault, Supervisor

__all__ = ["AutomationDrive", "AUTOMATION_TAIL_S", "verify_automation"]

AUTOMATION_TAIL_S = 40.0  # a run goes on this long past the schedule's nominal time: a slow bridge still lands


@dataclass
class AutomationDrive:
    """The angle-indexed schedule on measured signals through a drive: a sampled feedback drive.

    Parameters
    ----------
    simulator : Simulator
        The bridge the drive runs on (the true one: its state feeds the instruments).
    schedule : AngleSchedule
        The schedule, made for its own (design) bridge.
    actuator : Actuator
        The drive: the engine path or the hydraulic winch.
    gains : GainSchedule or None
        The damping loop's gains (by span angle) on the load pin; None: no damping loop.
    sensors : dict of str to Sensor
        The instruments (`SENSORS`; at least "span_inclinometer", and "load_pin" with gains).
    seed : int
        Seed of the instruments' noise.
    sample_time_s : float
        The controller's tick [s], > 0.
    faults : tuple of Fault
        Instrument faults injected into the run (`controllers.supervision`).

    Attributes
    ----------
    supervisor : Supervisor or None
        The last law's supervision, its `log` the faults it saw (set by `feedback_law`).
    """

    simulator: Simulator
    schedule: AngleSchedule
    actuator: Actuator
    gains: GainSchedule | None = None
    sensors: dict[str, Sensor] = field(default_factory=lambda: dict(SENSORS))
    seed: int = 0
    sample_time_s: float = SAMPLE_TIME_S
    faults: tuple[Fault, ...] = ()

    def __post_init__(self) -> None:
        check_number("sample_time_s", "s", self.sample_time_s, 0.0, 1.0, low_open=True)
        self.supervisor: Supervisor | None = None

    def feedback_law(self) -> FeedbackLaw:
        """A fresh law for one run: its instruments, filter and brake latch start anew.

        Returns
        -------
        dynamics.FeedbackLaw
            The drum acceleration as a function of time and state, from the drum at rest.
        """
        p, params = self.simulator.start.parameter_vector, self.simulator.params
        signals = _signals(self.simulator.variant)
        rng = np.random.default_rng(self.seed)
        fault = {f.sensor: f for f in self.faults}
        inclinometer = SensorReader(self.sensors["span_inclinometer"], rng, fault.get("span_inclinometer"))
        speedometer = SensorReader(self.sensors["drum_speed"], rng)
        load_pin = SensorReader(self.sensors["load_pin"], rng, fault.get("load_pin"))
        encoder = SensorReader(self.sensors["drum_encoder"], rng, fault.get("drum_encoder"))
        supervisor = self.supervisor = Supervisor(round(2 * math.pi / self.sensors["drum_encoder"].resolution))
        drum_start = state(self.simulator.start.state, "drum_angle_rad")
        encoder_age_s = self.sample_time_s + self.sensors["drum_encoder"].delay_s  # its reading's age at most
        lag_s = self.actuator.time_constant_s + self.sensors["span_inclinometer"].delay_s
        end_angle = self.schedule.params.end_centroid_angle_rad  # the design geometry: where horizontal is
        engine_path = self.actuator.engine_rpm_rate_max is not None
        ratio = self.schedule.params.transmission_ratio / params.transmission_ratio if engine_path else 1.0
        tau, h = self.actuator.time_constant_s, self.sample_time_s
        a_max, v_max = self.actuator.accel_limit_rad_s2(params), self.actuator.speed_limit_rad_s(params)
        memory = {"landed": False, "last": None, "high_pass": 0.0, "trip": None}
        stop_decel = drum_limits(self.schedule.limits, params)[1]  # the schedule's own deceleration limit

        def law(t: float, x: np.ndarray) -> float:
            centroid_angle, tension_true = signals(x, p)
            measured = inclinometer.read(t, float(centroid_angle))
            tension = load_pin.read(t, float(tension_true))
            speed = speedometer.read(t, state(x, "drum_speed_rad_s"))
            known_speed = 0.0 if speed is None else speed
            supervisor.check(t, "span_inclinometer", measured, inclinometer.fresh, known_speed)
            supervisor.check(t, "load_pin", tension, load_pin.fresh, known_speed)
            supervisor.check_index(t, state(x, "drum_angle_rad"), encoder.read(t, state(x, "drum_angle_rad")),
                                   drum_start, known_speed * encoder_age_s)
            above = math.inf if measured is None else measured - end_angle
            memory["landed"] = memory["landed"] or (above <= 0.0 and t > 0.0)
            lead = known_speed * lag_s  # the drum's turn before a command takes effect
            if supervisor.tripped and memory["trip"] is None:  # a fault: a controlled stop, then hold
                memory["trip"] = (t, known_speed)
            stop = memory["landed"] or measured is None or memory["trip"] is not None
            command = 0.0 if stop else self.schedule.command_rad_s(t, above, lead)
            if memory["trip"] is not None and not memory["landed"]:
                t_trip, v_trip = memory["trip"]
                command = max(v_trip - stop_decel * (t - t_trip), 0.0)
            memory["landed"] = memory["landed"] or (command == 0.0 and t > 0.0 and measured is not None)
            if self.gains is not None:
                if tension is not None and command > 0.0:  # the washout takes the static part out
                    gain, washout = self.gains.at(state(x, "omega_rad"))
                    last = tension if memory["last"] is None else memory["last"]
                    memory["high_pass"] = (memory["high_pass"] + tension - last) / (1.0 + washout * h)
                    memory["last"] = tension
                    command = max(command + gain * memory["high_pass"], 0.0)
            target = min(command * ratio, v_max)
            return float(np.clip((target - state(x, "drum_speed_rad_s")) / tau, -a_max, a_max))

        return FeedbackLaw(law, initial_speed_rad_s=0.0, sample_time_s=h)


@lru_cache(maxsize=4)
def _signals(variant) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
    """(x, p) -> [centroid_angle_rad, tension_N]: what the inclinometer and the load pin read (one call a
    tick), compiled when a C compiler is there (`dynamics.dop853.NativeFunction`), else CasADi's."""
    m = model_for(variant)
    out = m.output_expressions(m.x_sym, 0.0, m.p_sym)
    name = f"automation_signals_{variant.cable}_{'unilateral' if variant.unilateral else 'bilateral'}"
    f = ca.Function(name, [m.x_sym, m.p_sym], [ca.vertcat(out["centroid_angle_rad"], out["tension_N"])])
    try:
        return NativeFunction(f)
    except SimulationError:
        return lambda x, p: np.array(f(x, p)).ravel()


def verify_automation(drive: AutomationDrive) -> tuple[ScheduleRun, Verification]:
    """Run the automation on its bridge until well past the schedule's time and check every limit there.

    Parameters
    ----------
    drive : AutomationDrive
        The drive on its (true) bridge.

    Returns
    -------
    tuple of ScheduleRun and Verification
        The run (its stop, landing and sway) and every constraint's report (`MinimumTimeLowering.verify_run`,
        the bridge's own limits; the lowering time is the drum's stop if the span landed there).
    """
    sim = drive.simulator
    horizon = float(drive.schedule.start_t_s[-1]) + 60.0 + AUTOMATION_TAIL_S
    run = run_schedule(sim, drive.feedback_law(), horizon)
    lowering = MinimumTimeLowering(sim.params, drive.schedule.limits)
    stop = run.stop_time_s if run.stop_time_s is not None else math.inf
    return run, lowering.verify_run(run, stop, [])
