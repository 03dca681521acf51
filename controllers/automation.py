"""The automation on measured signals: the angle-indexed schedule through a drive, as the PLC would run it.

Every controller tick (SAMPLE_TIME_S) the law reads its instruments (`controllers.sensors`: noise, rate,
resolution, delay), looks up the drum-speed command from the measured span angle (`AngleSchedule`), read
ahead by the drum's turn over the drive's lag and the inclinometer's delay (measured drum speed × lag), adds the
damping loop's correction from the load pin on the hydraulic drive, and sends it to the drive. On the engine
path the command is an engine rpm, computed with the design bridge's transmission ratio: the bridge's own
ratio turns it into the drum speed. Once the measured span reaches horizontal the command is zero and the
holding brake sets (`controllers.actuators.BRAKE_ENGAGE_RAD_S`);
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
from dynamics.drive import RPM_TO_RAD_S, FeedbackLaw
from dynamics.errors import SimulationError
from dynamics.model import state
from dynamics.simulate import Simulator, model_for
from dynamics.wind import WindSeries
from ocp import Limits, MinimumTimeLowering, ScheduleRun, Verification, run_schedule
from ocp.constraints import drum_limits

from .actuators import Actuator
from .angle_schedule import AngleSchedule
from .closed_loop import SAMPLE_TIME_S
from .damping import GainSchedule
from .errors import DesignError, check_number
from .sensors import SENSORS, Sensor, SensorReader
from .plc import CompiledPlc, PlcConstants, PythonPlc, Readings
from .supervision import Fault

__all__ = ["AUTOMATION_TAIL_S", "AutomationDrive", "measured_signals", "verify_automation"]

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
    controller : {"python", "c"}
        The PLC's law: `controllers.plc.PythonPlc` or the generated C (`CompiledPlc`).

    Attributes
    ----------
    plc : PythonPlc or CompiledPlc or None
        The last law's PLC, its `log` the faults it saw (set by `feedback_law`).
    """

    simulator: Simulator
    schedule: AngleSchedule
    actuator: Actuator
    gains: GainSchedule | None = None
    sensors: dict[str, Sensor] = field(default_factory=lambda: dict(SENSORS))
    seed: int = 0
    sample_time_s: float = SAMPLE_TIME_S
    faults: tuple[Fault, ...] = ()
    controller: str = "python"

    def __post_init__(self) -> None:
        check_number("sample_time_s", "s", self.sample_time_s, 0.0, 1.0, low_open=True)
        if self.controller not in ("python", "c"):
            raise DesignError(f"controller: 'python' or 'c', got {self.controller!r}")
        self.plc: PythonPlc | CompiledPlc | None = None

    @property
    def limits(self) -> Limits:
        """The limits the schedule was made for (the bridge is verified against them)."""
        return self.schedule.limits

    @property
    def horizon_s(self) -> float:
        """How long a run is simulated [s]: the start ramp, a minute and the tail (a slow bridge still lands)."""
        return float(self.schedule.start_t_s[-1]) + 60.0 + AUTOMATION_TAIL_S

    def feedback_law(self) -> FeedbackLaw:
        """A fresh law for one run: its instruments and its PLC (filter, latches, supervision) start anew.

        Returns
        -------
        dynamics.FeedbackLaw
            The drum acceleration as a function of time and state, from the drum at rest.
        """
        p, params = self.simulator.start.parameter_vector, self.simulator.params
        signals = measured_signals(self.simulator.variant)
        rng = np.random.default_rng(self.seed)
        fault = {f.sensor: f for f in self.faults}
        inclinometer = SensorReader(self.sensors["span_inclinometer"], rng, fault.get("span_inclinometer"))
        speedometer = SensorReader(self.sensors["drum_speed"], rng)
        load_pin = SensorReader(self.sensors["load_pin"], rng, fault.get("load_pin"))
        encoder = SensorReader(self.sensors["drum_encoder"], rng, fault.get("drum_encoder"))
        constants = PlcConstants(
            end_angle_rad=self.schedule.params.end_centroid_angle_rad,  # the design geometry: where horizontal is
            lag_s=self.actuator.time_constant_s + self.sensors["span_inclinometer"].delay_s,
            encoder_age_s=self.sample_time_s + self.sensors["drum_encoder"].delay_s,
            drum_start_rad=float(state(self.simulator.start.state, "drum_angle_rad")),
            stop_decel_rad_s2=drum_limits(self.schedule.limits, params)[1],  # the schedule's own ramp limit
            counts_per_turn=round(2 * math.pi / self.sensors["drum_encoder"].resolution),
            sample_time_s=self.sample_time_s)
        plc = self.plc = (PythonPlc if self.controller == "python" else CompiledPlc)(self.schedule, self.gains,
                                                                                   constants)
        # the PLC commands drum speed for the design bridge; the engine path turns it into rpm with the design ratio
        to_command = self.schedule.params.transmission_ratio / RPM_TO_RAD_S if self.actuator.engine_path else 1.0
        nan = math.nan

        def law(t: float, x: np.ndarray) -> float:
            centroid_angle, tension_true = signals(x, p)
            drum = state(x, "drum_angle_rad")
            angle, tension = inclinometer.read(t, float(centroid_angle)), load_pin.read(t, float(tension_true))
            speed, counted = speedometer.read(t, state(x, "drum_speed_rad_s")), encoder.read(t, drum)
            command = plc.step(t, Readings(
                nan if angle is None else angle, inclinometer.fresh, nan if tension is None else tension,
                load_pin.fresh, nan if speed is None else speed, nan if counted is None else counted, drum,
                state(x, "omega_rad")))
            # the plant: the drive's lag and holding brake, on the bridge's own ratio
            return self.actuator.plant_rad_s2(command * to_command, state(x, "drum_speed_rad_s"),
                                              params.transmission_ratio, self.sample_time_s)

        return FeedbackLaw(law, initial_speed_rad_s=0.0, sample_time_s=self.sample_time_s)


@lru_cache(maxsize=4)
def measured_signals(variant) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
    """(x, p) -> [centroid_angle_rad, tension_N]: what the inclinometer and the load pin read (one call a tick).

    Compiled when a C compiler is there (`dynamics.dop853.NativeFunction`), else CasADi's.

    Parameters
    ----------
    variant : ModelVariant
        The model variant.

    Returns
    -------
    callable
        The two signals of a state on a bridge's parameter vector.
    """
    m = model_for(variant)
    out = m.output_expressions(m.x_sym, 0.0, m.p_sym)
    name = f"automation_signals_{variant.cable}_{'unilateral' if variant.unilateral else 'bilateral'}"
    f = ca.Function(name, [m.x_sym, m.p_sym], [ca.vertcat(out["centroid_angle_rad"], out["tension_N"])])
    try:
        return NativeFunction(f)
    except SimulationError:
        return lambda x, p: np.array(f(x, p)).ravel()


def verify_automation(drive, wind: WindSeries | None = None,
                      initial_state: np.ndarray | None = None) -> tuple[ScheduleRun, Verification]:
    """Run the automation on its bridge until well past the schedule's time and check every limit there.

    Parameters
    ----------
    drive : AutomationDrive or controllers.nmpc.NmpcDrive
        The drive on its (true) bridge (its `horizon_s`, `limits` and `feedback_law`).
    wind : WindSeries or None
        A changing wind (`Simulator.run`); None: the site's steady wind.
    initial_state : ndarray or None
        The state at t = 0, the drum at rest (e.g. after a spin-up in gusts); None: the static start.

    Returns
    -------
    tuple of ScheduleRun and Verification
        The run (its stop, landing and sway) and every constraint's report (`MinimumTimeLowering.verify_run`,
        the bridge's own limits; the lowering time is the drum's stop if the span landed there).
    """
    sim = drive.simulator
    run = run_schedule(sim, drive.feedback_law(), drive.horizon_s, initial_state, wind)
    lowering = MinimumTimeLowering(sim.params, drive.limits)
    stop = run.stop_time_s if run.stop_time_s is not None else math.inf
    return run, lowering.verify_run(run, stop, [])
