"""The automation on measured signals: the angle-indexed schedule as the PLC runs it, on a bridge, as a closed
loop (`controllers.loop.ClosedLoop`), and the check of a run against every limit.

Every tick the law (`controllers.plc`) reads its instruments (noise, rate, resolution, delay), looks up the
drum-speed command from the measured span angle read ahead by the drum's turn over the drive's lag and the
inclinometer's delay, adds the damping loop's correction from the load pin on the hydraulic drive; the safety
layer (`controllers.safety`) passes it on: before the start its interlock, then the landing latch at horizontal
(the holding brake sets), and on an instrument fault a controlled stop at the schedule's own deceleration limit.
On the engine path the command is an engine rpm computed with the design bridge's transmission ratio: the
bridge's own ratio turns it into the drum speed.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from dynamics.model import state
from dynamics.simulate import Simulator
from dynamics.wind import WindSeries
from ocp import VERIFY_TOLERANCE, Limits, RunCheck, ScheduleRun, Verification
from ocp.constraints import drum_limits

from .actuators import Actuator
from .angle_schedule import AngleSchedule
from .compiled_loop import CompiledRunner
from .damped_drive import SAMPLE_TIME_S
from .damping import GainSchedule
from .errors import DesignError, check_flag, check_number
from .faults import Fault, FaultEvent
from .instruments import SENSORS, Sensor
from .loop import ClosedLoop, LoopResult, Prestart, check_loop_inputs
from .plc import ANGLE_LAW_INSTRUMENTS, AngleScheduleController
from .redundancy import INCLINOMETER_LOST_SPEED_FRACTION, LOAD_PIN_LOST_SPEED_FRACTION, RedundancyConfig
from .safety import OperatingRange, SafetyConfig

__all__ = ["AUTOMATION_TAIL_S", "AutomationDrive", "rest_pitch_rad", "safety_config", "verify_automation"]

AUTOMATION_TAIL_S = 40.0  # a run goes on this long past the schedule's nominal time: a slow bridge still lands


def rest_pitch_rad(simulator: Simulator) -> float:
    """The chassis pitch [rad] of a bridge at rest in its static start (the interlock's zero for the slope).

    Parameters
    ----------
    simulator : Simulator
        The (design) bridge, on level ground.

    Returns
    -------
    float
        Its pitch on its ground.
    """
    return float(state(simulator.start.state, "phi_rad"))


def _counts_per_turn(encoder: Sensor) -> int:
    """The encoder's counts per drum turn (a perfect encoder, resolution 0, as 2³¹: finer than any real one)."""
    return round(2 * math.pi / encoder.resolution) if encoder.resolution > 0 else 2 ** 31


def safety_config(plant: Simulator, design: Simulator, limits: Limits, sensors: dict[str, Sensor],
                  stop_decel_rad_s2: float, operating_range: OperatingRange, latch_lead_rad_per_rad_s: float = 0.0,
                  sample_time_s: float = SAMPLE_TIME_S, read: tuple[str, ...] = (),
                  redundancy: RedundancyConfig | None = None) -> SafetyConfig:
    """The safety layer's configuration for a controller of the design bridge running on a plant.

    Parameters
    ----------
    plant : Simulator
        The bridge the encoder's zero is read on (its drum at the start).
    design : Simulator
        The design bridge (where horizontal is, its pitch at rest).
    limits : Limits
        The limits (the tension the start is checked against).
    sensors : dict of str to Sensor
        The instruments (the encoder's counts, the interlock's uncertainties).
    stop_decel_rad_s2 : float
        The controlled stop's deceleration [rad/s²].
    operating_range : OperatingRange
        The sites the loaded schedule was made for.
    latch_lead_rad_per_rad_s : float
        The landing latch's read-ahead (`SafetyConfig`).
    sample_time_s : float
        The tick [s].
    read : tuple of str
        The instruments the loop reads: each is needed from the start (`SafetyConfig.with_reading_timeouts`).
    redundancy : RedundancyConfig or None
        The degraded modes; None: not fail-operational (every fault stops).

    Returns
    -------
    SafetyConfig
        With the interlock's uncertainties from the instruments and the needed instruments' timeouts.
    """
    return SafetyConfig(
        end_angle_rad=design.params.end_centroid_angle_rad, latch_lead_rad_per_rad_s=latch_lead_rad_per_rad_s,
        encoder_age_s=sample_time_s + sensors["drum_encoder"].delay_s,
        drum_start_rad=float(state(plant.start.state, "drum_angle_rad")), stop_decel_rad_s2=stop_decel_rad_s2,
        counts_per_turn=_counts_per_turn(sensors["drum_encoder"]), tension_max_N=limits.tension_max_N,
        operating_range=operating_range, rest_pitch_rad=rest_pitch_rad(design),
        redundancy=RedundancyConfig() if redundancy is None else redundancy).with_instruments(
        sensors).with_reading_timeouts(sensors, read, sample_time_s)


@dataclass
class AutomationDrive:
    """The angle-indexed schedule on measured signals through a drive, on a bridge: a closed loop's parts.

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
        The instruments (`SENSORS`).
    seed : int or stream
        Seed of the instruments' noise, or a Gaussian stream of (seed, weight) pairs (`dynamics.streams`).
    sample_time_s : float
        The controller's tick [s], > 0.
    faults : tuple of Fault
        Instrument faults injected into the run (`controllers.faults`).
    operating_range : OperatingRange
        The sites the schedule was made for, the interlock's range (default: unbounded).
    compiled_code : bool or None
        `dynamics.compiled.function`'s choice for the law, the safety layer and the signals.
    compiled_loop : bool or None
        Who ticks the loop, by the same policy (`controllers.compiled_loop.CompiledRunner`): None: C where it can
        run (the same result, several times faster), else Python; False: Python (the reference); True: C or
        SimulationError.

    Attributes
    ----------
    result : LoopResult or None
        The last run's result (its `log`: the faults and refusals the safety layer saw).
    """

    simulator: Simulator
    schedule: AngleSchedule
    actuator: Actuator
    gains: GainSchedule | None = None
    sensors: dict[str, Sensor] = field(default_factory=lambda: dict(SENSORS))
    seed: int | tuple = 0
    sample_time_s: float = SAMPLE_TIME_S
    faults: tuple[Fault, ...] = ()
    operating_range: OperatingRange = field(default_factory=OperatingRange)
    compiled_code: bool | None = None
    compiled_loop: bool | None = None

    def __post_init__(self) -> None:
        check_number("sample_time_s", "s", self.sample_time_s, 0.0, 1.0, low_open=True)
        if not isinstance(self.schedule, AngleSchedule):
            raise DesignError(f"schedule: an AngleSchedule (AngleSchedule.from_solution, from_json), got "
                              f"{type(self.schedule).__name__}")
        self.faults = check_loop_inputs(self.simulator, self.sensors, ANGLE_LAW_INSTRUMENTS, self.actuator, self.seed,
                                        self.faults, self.compiled_code, self.operating_range)
        if self.compiled_loop is not None:
            check_flag("compiled_loop", self.compiled_loop)
        if self.gains is not None and not isinstance(self.gains, GainSchedule):
            raise DesignError(f"gains: a GainSchedule (controllers.design_schedule) or None (no damping loop), got "
                              f"{self.gains!r}")
        self.result: LoopResult | None = None

    @property
    def limits(self) -> Limits:
        """The limits the schedule was made for (the bridge is verified against them)."""
        return self.schedule.limits

    @property
    def horizon_s(self) -> float:
        """How long a run is simulated at most [s]: the start ramp, the slowest mode's minute and the tail.

        A minute at the slowest degraded mode's speed; the tail lets a slow bridge land. A settled run ends before
        (`controllers.loop.SettledEnd`).
        """
        return float(self.schedule.start_t_s[-1]) + 60.0 / INCLINOMETER_LOST_SPEED_FRACTION + AUTOMATION_TAIL_S

    @property
    def log(self) -> list[FaultEvent]:
        """The last run's log (empty before a run)."""
        return [] if self.result is None else self.result.log

    @property
    def lag_s(self) -> float:
        """How far ahead the law reads its table [s]: the drive's lag and the inclinometer's delay."""
        return self.actuator.time_constant_s + self.sensors["span_inclinometer"].delay_s

    def safety(self) -> SafetyConfig:
        """The safety layer's configuration: fail-operational, the controlled stop at the schedule's own ramp limit.

        The degraded modes' speed limits are fractions of the schedule's top speed (without the load pin only where
        the law has a damping loop).

        Returns
        -------
        SafetyConfig
            For this bridge, schedule and instruments.
        """
        top = float(np.max(self.schedule.drum_speed_rad_s))
        redundancy = RedundancyConfig.of_design(
            self.schedule.params, self.sensors, top,
            math.inf if self.gains is None else LOAD_PIN_LOST_SPEED_FRACTION, INCLINOMETER_LOST_SPEED_FRACTION)
        return safety_config(self.simulator, Simulator(self.schedule.params, self.simulator.variant), self.limits,
                             self.sensors, drum_limits(self.schedule.limits, self.simulator.params)[1],
                             self.operating_range, 0.0, self.sample_time_s, ANGLE_LAW_INSTRUMENTS, redundancy)

    def closed_loop(self) -> ClosedLoop:
        """The loop's parts: the bridge, its instruments, the angle law, the safety layer, the drive, its runner.

        Returns
        -------
        ClosedLoop
            Ready to `run`.
        """
        controller = AngleScheduleController(self.schedule, self.gains, self.lag_s, self.sample_time_s,
                                             self.compiled_code)
        return ClosedLoop(self.simulator, self.sensors, None, controller, self.safety(), self.actuator, self.seed,
                          self.faults, self.sample_time_s, compiled_code=self.compiled_code,
                          runner=CompiledRunner(self.compiled_loop), engine_rpm_max=self.limits.engine_rpm_max)


def verify_automation(drive, wind: WindSeries | None = None, initial_state: np.ndarray | None = None,
                      prestart: Prestart | None = None,
                      end_when_settled: bool = True) -> tuple[ScheduleRun, Verification]:
    """Run a drive's closed loop on its bridge until its figures are complete and check every limit there.

    The run ends once settled (`controllers.loop.SettledEnd`), at the latest at the drive's horizon, well past the
    schedule's time.

    The drive's schedule is checked against the limits it was made for, and the run's drum against the drive's
    speed and ramp: the engine path's are the limits' engine_rpm_max and engine_rpm_rate_max, a hydraulic drive's
    its own (`Actuator.drum_limits`: it does not run the engine at the drum's speed).

    Parameters
    ----------
    drive : AutomationDrive or controllers.nmpc.NmpcDrive
        The drive on its (true) bridge (its `closed_loop`, `horizon_s`, `limits` and `actuator`); its `result` is
        set.
    wind : WindSeries or None
        A changing wind (`Simulator.run`); None: the site's steady wind.
    initial_state : ndarray or None
        The state at t = 0, the drum at rest (e.g. after a spin-up in gusts); None: the static start.
    prestart : Prestart or None
        The held bridge before t = 0 (the interlock's window); None: at rest in the static start.
    end_when_settled : bool
        True: the run ends once settled (`controllers.loop.SettledEnd`: latched, the drum at rest past the sway
        window); False: it runs to the drive's horizon_s (the same stop, window, landing and sway).

    Returns
    -------
    tuple of ScheduleRun and Verification
        The run (its stop, landing and sway) and every constraint's report (`ocp.RunCheck.verify` on the
        bridge's own limits; the lowering time is the drum's stop if the span landed there); the schedule's and
        the drive's breaches are its `engine_problems`.
    """
    loop = drive.closed_loop()
    drive.result = loop.run(drive.horizon_s, wind, initial_state, prestart, end_when_settled)
    run = drive.result.run
    stop = run.stop_time_s if run.stop_time_s is not None else math.inf
    params = drive.simulator.params
    own = None if drive.actuator.engine_path else drive.actuator.drum_limits(params.transmission_ratio)
    return run, RunCheck(params, drive.limits).verify(run, stop, _schedule_breaches(drive), own)


def _schedule_breaches(drive) -> list[str]:
    """Where the drive's schedule (an NMPC's: its first plan) breaks the limits it was made for."""
    schedule = drive.schedule if isinstance(drive, AutomationDrive) else drive.design.schedule
    return schedule.limit_breaches(VERIFY_TOLERANCE)
