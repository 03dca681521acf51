"""The closed loop as parts with one runner: the plant, its instruments, an estimator, a controller, the safety
layer and the drive, ticked at the controller's period, returning one result with named signals and the log.

Every tick (`ClosedLoop.run`): the plant's true signals are read by the instruments the controller and the
estimator need (`controllers.instruments`), the estimator (if any) updates on them and on the command last sent,
the safety layer's supervisor gives the controller its readings (in a degraded mode a lost instrument's substitute,
`controllers.safety.supervisor_function`), the controller proposes a drum-speed command, the safety layer (`controllers.safety`) passes it on or overrides
it, and the drive turns it into the drum's acceleration (`Actuator.plant_rad_s2`, the bridge's own ratio on the
engine path, where the command is engine rpm through the ratio the automation believes). Before t = 0 the drum
is held for the pre-start window while the safety layer's interlock reads its instruments at rest. The adapter
to dynamics' `FeedbackLaw` is `ClosedLoop.feedback_law`, in this one place.

A run ends once its figures are complete (`SettledEnd`): the safety layer latched (landed, or tripped into its
controlled stop; the latches never release, the drum is held for good) and the drum at rest for the sway window
and a few output samples, so `ocp.evaluation.ScheduleRun` finds the stop and the window it finds on the run to the
horizon. The C runner (`controllers.compiled_loop`) ends at the same tick by the same rule.
"""
from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import NamedTuple, Protocol

import numpy as np

from dynamics.drive import RPM_TO_RAD_S, FeedbackLaw
from dynamics.model import STATE_INDEX
from dynamics.errors import InputError
from dynamics.simulate import Simulator, Trajectory
from dynamics.streams import check_noise_seed
from dynamics.wind import WindSeries
from ocp.evaluation import _AT_REST, SWAY_WINDOW_S, ScheduleRun, run_schedule

from .actuators import Actuator, check_actuator
from .errors import DesignError, check_flag, check_number
from .faults import Fault, FaultEvent, fault_tuple
from .instruments import Instruments, Sensor, check_sensors, signal_function
from .safety import (PRESTART_INSTRUMENTS, PRESTART_WINDOW_S, READING_INSTRUMENTS, WIND_LOG_S, InterlockDecision,
                     OperatingRange, SafetyConfig, SafetyLayer, reading_vector)

__all__ = ["END_MARGIN_SAMPLES", "SETPOINT_ALLOWANCE", "ClosedLoop", "Controller", "LoopResult", "Prestart", "SettledEnd",
           "Tick", "check_loop_inputs", "interlock_decision", "log_wind", "run_prestart"]

END_MARGIN_SAMPLES = 3  # a settled run goes on this many output samples past the sway window after the drum's rest


class Tick(NamedTuple):
    """What a controller sees at a tick: its time [s], the readings by instrument (value or None, fresh) and
    the same packed for the generated functions (`controllers.safety.reading_vector`)."""

    t_s: float
    readings: dict
    vector: np.ndarray


#: The setpoint limiter's allowance over engine_rpm_max [-]: the round-off of a command at the limit turned into rpm
#: (an angle schedule's top speed is engine_rpm_max through the design's ratio, computed: ~1e-8 over it), far below
#: the engine tachometer's 1 rpm resolution (`controllers.instruments.SENSORS`), so the limiter acts only on
#: commands really over the limit.
SETPOINT_ALLOWANCE = 1e-6


def _drive_ratio(controller, estimator) -> float:
    """The ratio [-] a command is turned into engine rpm with: the estimator's, or the design's where there is none
    or the controller has handed over to a law that uses nothing of it (an NMPC's fallback)."""
    if estimator is None or getattr(controller, "handed_over", False):
        return controller.design_transmission_ratio
    return estimator.transmission_ratio


class Controller(Protocol):
    """A controller of the loop: the instruments it reads (in their noise order), a reset, a step."""

    instruments: tuple[str, ...]
    design_transmission_ratio: float

    def reset(self) -> None: ...

    def step(self, tick: Tick, estimator, safety: SafetyLayer) -> tuple[float, bool]: ...


@dataclass(frozen=True)
class Prestart:
    """The bridge held before the lowering, for the interlock's window: states over negative times.

    Parameters
    ----------
    t_s : ndarray
        Times [s], increasing, the last 0 (the brake's release).
    states : ndarray
        The states at those times, (n, 10).
    wind_m_s : ndarray or None
        The wind at the span [m/s] at those times (None: the bridge's steady wind).
    record : WindSeries or None
        The wind record the held run is a part of, on its own time: the anemometer logger's wind before the held
        run (`past_wind_m_s`); None: the held run's first wind before it.
    release_s : float
        The brake's release on the record's time [s].
    period_s : float or None
        The record repeats itself after this [s] (a synthesised record: `dynamics.wind.RECORD_S`), so its end is the
        past before its start; None: held before its first sample.
    """

    t_s: np.ndarray
    states: np.ndarray
    wind_m_s: np.ndarray | None = None
    record: WindSeries | None = None
    release_s: float = 0.0
    period_s: float | None = None

    def __post_init__(self) -> None:
        if self.period_s is not None:
            check_number("period_s", "s", self.period_s, 0.0, math.inf, low_open=True, high_open=True)
            record = self.record
            spacing = None if record is None or record.t_s.size < 2 else float(record.t_s[1] - record.t_s[0])
            if spacing is None or not self.period_s - spacing <= record.duration_s < self.period_s:
                got = "none" if record is None else f"{record.t_s.size} samples to {record.duration_s:g} s"
                raise DesignError(f"period_s [s]: the period of a record that covers it once (its samples to one "
                                  f"spacing short of {self.period_s:g} s), got {got}")

    @classmethod
    def held(cls, trajectory: Trajectory, wind: WindSeries | None = None, period_s: float | None = None) -> "Prestart":
        """A held run (e.g. a spin-up in gusts) whose end is the lowering's start, and the wind it was run in.

        Parameters
        ----------
        trajectory : Trajectory
            The held run.
        wind : WindSeries or None
            The wind it was run in, on its own time (None: steady): a record, whose past the logger reads.
        period_s : float or None
            The record's period [s] (`record`'s: its end the past before its start); None: it has none.

        Returns
        -------
        Prestart
            Its times shifted to end at 0.
        """
        t = trajectory.t_s - trajectory.t_s[-1]
        return cls(t, trajectory.states, None if wind is None else np.asarray(wind(trajectory.t_s)), wind,
                   float(trajectory.t_s[-1]), period_s)

    def past_wind_m_s(self, t_s: np.ndarray) -> np.ndarray | None:
        """The wind at the span [m/s] at times before the start, as far back as the anemometer's logger reads.

        Parameters
        ----------
        t_s : ndarray
            Times [s], ≤ 0.

        Returns
        -------
        ndarray or None
            The record's wind there (repeated with its period), else the held run's first; None: steady.
        """
        t = np.asarray(t_s, dtype=float)
        if self.record is not None:
            on_record = self.release_s + t
            if self.period_s is None:
                return self.record(on_record)
            return np.interp(on_record, self.record.t_s, self.record.speed_m_s, period=self.period_s)
        return None if self.wind_m_s is None else np.interp(t, self.t_s, self.wind_m_s)

    def at(self, t_s: float) -> tuple[np.ndarray, float | None]:
        """The state and the wind at a time, linear between samples.

        Parameters
        ----------
        t_s : float
            The time [s], ≤ 0.

        Returns
        -------
        tuple of ndarray and (float or None)
            The state and the wind [m/s] (None: steady).
        """
        x = np.array([np.interp(t_s, self.t_s, self.states[:, j]) for j in range(self.states.shape[1])])
        return x, None if self.wind_m_s is None else float(np.interp(t_s, self.t_s, self.wind_m_s))


@dataclass
class LoopResult:
    """One closed-loop run: the simulated run, the tick record by name, the log and the interlock's decision.

    Parameters
    ----------
    run : ScheduleRun
        The plant's run (its stop, window and trajectory).
    ticks : dict of str to ndarray
        By name, one value a tick from power-on (pre-start ticks at t < 0): ``t_s``, ``command_rad_s`` (the
        controller's), ``safe_command_rad_s`` (after the safety layer), ``drive_command`` (what the drive got:
        engine rpm on the engine path, else rad/s), ``readings`` (rows of `reading_vector`), ``supervised`` (the
        readings the controller got: `controllers.safety.supervisor_function`'s).
    log : list of FaultEvent
        The faults and refusals the safety layer saw, and the modes it entered.
    decision : InterlockDecision
        The pre-start interlock's decision.
    mode : str
        The safety layer's mode at the end (`controllers.redundancy.MODES`).
    landing_tolerance_rad : float
        The landing tolerance [rad] the run's span angle supported (`SafetyLayer.landing_tolerance_rad`).
    """

    run: ScheduleRun
    ticks: dict[str, np.ndarray]
    log: list[FaultEvent]
    decision: InterlockDecision
    mode: str
    landing_tolerance_rad: float

    def __getitem__(self, name: str) -> np.ndarray:
        """A tick signal by name, or a reading by its tag (`READING_INSTRUMENTS`: its value column)."""
        if name in self.ticks:
            return self.ticks[name]
        if name in READING_INSTRUMENTS:
            return self.ticks["readings"][:, 3 * list(READING_INSTRUMENTS).index(name)]
        raise KeyError(f"{name!r}: one of {sorted(self.ticks)} or a reading of {list(READING_INSTRUMENTS)}")

    @property
    def refused(self) -> bool:
        """The interlock refused the start."""
        return self.decision.refused


def check_loop_inputs(plant: Simulator, sensors: dict[str, Sensor], read: tuple[str, ...], actuator: Actuator,
                      seed: int | tuple, faults, compiled_code: bool | None = None,
                      operating_range: OperatingRange = OperatingRange()) -> tuple[Fault, ...]:
    """Refuse a loop's parts before any run: the plant, the instruments it reads (the pre-start interlock's
    too), the drive, the noise seed, the faults, the compiled-code choice and the operating range, each named
    with what is allowed.

    Parameters
    ----------
    plant : Simulator
        The true bridge.
    sensors : dict of str to Sensor
        The instruments fitted.
    read : tuple of str
        The instruments the law and the estimator read.
    actuator : Actuator
        The drive.
    seed : int or stream
        The noise seed, a whole number ≥ 0, or a stream of (seed, weight) pairs (`dynamics.streams`).
    faults : tuple of Fault
        The faults injected.
    compiled_code : bool or None
        `dynamics.compiled.function`'s choice: true, false or None (a string is not a choice).
    operating_range : OperatingRange
        The sites the schedule was made for (the interlock's range).

    Returns
    -------
    tuple of Fault
        The faults as a tuple.
    """
    if not isinstance(plant, Simulator):
        raise DesignError(f"simulator: a dynamics.Simulator of the true bridge, got {plant!r}")
    check_sensors(sensors, tuple(read) + PRESTART_INSTRUMENTS, plant.variant)
    check_actuator(actuator)
    try:
        check_noise_seed(seed)
    except InputError as error:
        raise DesignError(str(error)) from None
    if compiled_code is not None:
        check_flag("compiled_code", compiled_code)
    if not isinstance(operating_range, OperatingRange):
        raise DesignError(f"operating_range: an OperatingRange (controllers.OperatingRange; its default: no limit), "
                          f"got {operating_range!r}")
    return fault_tuple(faults)


def log_wind(plant: Simulator, sensors: dict[str, Sensor], seed: int | tuple, prestart: Prestart | None = None,
             log_s: float = WIND_LOG_S, window_s: float = PRESTART_WINDOW_S,
             compiled_code: bool | None = None) -> np.ndarray:
    """The anemometer logger's readings of its samples from log_s before the start to the pre-start window.

    The logger reads the anemometer from power-on while the bridge is set up; the interlock's wind mean sums its
    readings with the window's (`SafetyLayer.log_wind`). Their noise is drawn from its own stream (seed, 2), so
    the window's and the run's are the same with or without it. The anemometer is outside the fault space
    (`controllers.FAULT_KINDS`): the log is a healthy one's.

    Parameters
    ----------
    plant : Simulator
        The true bridge (its steady wind where the prestart has none).
    sensors : dict of str to Sensor
        The instruments (the anemometer among them).
    seed : int or stream
        The run's noise seed, or a Gaussian stream (`dynamics.streams`).
    prestart : Prestart or None
        The held bridge and its wind record (`Prestart.past_wind_m_s`; None: the steady wind).
    log_s, window_s : float
        How far before the start the log begins [s], in [0, WIND_LOG_S] (the past a gust record holds beside its
        lowering), and the pre-start window it ends at [s].
    compiled_code : bool or None
        `dynamics.compiled.function`'s choice for the steady wind's signal.

    Returns
    -------
    ndarray
        The samples taken before the window [m/s], each delivered after the instrument's delay, in time order
        (none if log_s ≤ window_s).
    """
    check_number("log_s", "s", log_s, 0.0, WIND_LOG_S)
    sensor = sensors["anemometer"]
    dt = sensor.sample_time_s
    n = int(round((log_s - window_s) / dt))
    if n <= 0:
        return np.zeros(0)
    reads = n + math.ceil(sensor.delay_s / dt - 1e-9)  # until the last sample before the window is delivered
    t = -log_s + dt * np.arange(reads)
    truth = None if prestart is None else prestart.past_wind_m_s(t)
    if truth is None:
        steady = signal_function(plant.variant, (sensor.signal,), compiled_code)(plant.start.state,
                                                                                 plant.start.parameter_vector)
        truth = np.full(reads, float(np.asarray(steady).ravel()[0]))
    logger = Instruments(sensors, ("anemometer",), seed, key=(2,))
    readings = []
    for k in range(reads):  # the instrument's clock from the log's start
        value, fresh = logger.read(k * dt, truth[k:k + 1])["anemometer"]
        if fresh and value is not None and math.isfinite(value):
            readings.append(value)
    return np.array(readings[:n])


def run_prestart(layer: SafetyLayer, plant: Simulator, sensors: dict[str, Sensor], seed: int | tuple,
                 faults=(), prestart: Prestart | None = None, sample_time_s: float = 0.005,
                 window_s: float = PRESTART_WINDOW_S, compiled_code: bool | None = None,
                 log_s: float = WIND_LOG_S) -> list[tuple[float, np.ndarray]]:
    """Step a safety layer through the pre-start window, the drum held, on the interlock's instruments, after the
    anemometer logger's readings before it (`log_wind`).

    Their noise is drawn from its own stream (seed, 1), so a run's noise is the same with or without the window;
    a fault at power-on (start_s 0) is there already.

    Parameters
    ----------
    layer : SafetyLayer
        The run's safety layer, at power-on.
    plant : Simulator
        The true bridge.
    sensors : dict of str to Sensor
        The instruments (`PRESTART_INSTRUMENTS` among them).
    seed : int or stream
        The run's noise seed, or a Gaussian stream (`dynamics.streams`).
    faults : iterable of Fault
        The run's faults.
    prestart : Prestart or None
        The held bridge (None: at rest in its static start, in its steady wind).
    sample_time_s, window_s : float
        The tick and the window [s].
    compiled_code : bool or None
        `dynamics.compiled.function`'s choice for the signals.
    log_s : float
        How far before the start the anemometer's log begins [s] (≤ window_s: no log).

    Returns
    -------
    list of (float, ndarray)
        Each tick's time [s] (< 0) and readings (`reading_vector`).
    """
    layer.log_wind(log_wind(plant, sensors, seed, prestart, log_s, window_s, compiled_code))
    p = plant.start.parameter_vector
    instruments = Instruments(sensors, PRESTART_INSTRUMENTS, seed, [f for f in faults if f.start_s == 0.0], key=(1,))
    signals = signal_function(plant.variant, instruments.signals, compiled_code)
    wind_at = instruments.names.index("anemometer")
    x0, ticks = plant.start.state, []
    n = int(round(window_s / sample_time_s))
    for k in range(n):
        t = (k - n) * sample_time_s
        x, wind = (x0, None) if prestart is None else prestart.at(t)
        truth = signals(x, p)
        if wind is not None:
            truth[wind_at] = wind
        vector = reading_vector(instruments.read(k * sample_time_s, truth))  # the instruments' clock from 0
        layer.step(t, vector, 0.0)
        ticks.append((t, vector))
    return ticks


def interlock_decision(plant: Simulator, sensors: dict[str, Sensor], safety: SafetyConfig, seed: int | tuple = 0,
                       prestart: Prestart | None = None) -> tuple[InterlockDecision, list[FaultEvent]]:
    """The pre-start interlock's decision on a bridge, without running the lowering.

    Parameters
    ----------
    plant : Simulator
        The true bridge on its site.
    sensors : dict of str to Sensor
        The instruments.
    safety : SafetyConfig
        The safety layer's configuration (the limits and the loaded schedule's range).
    seed : int or stream
        The instruments' noise seed, or a Gaussian stream (`dynamics.streams`).
    prestart : Prestart or None
        The held bridge (None: at rest in its static start).

    Returns
    -------
    tuple of InterlockDecision and list of FaultEvent
        The decision at t = 0 and the refusals logged.
    """
    layer = SafetyLayer(safety)
    run_prestart(layer, plant, sensors, seed, (), prestart)
    layer.step(0.0, np.zeros(3 * len(READING_INSTRUMENTS)), 0.0)
    return layer.decision, list(layer.log)


class SettledEnd:
    """Whether a closed-loop run's figures are complete at the end of a sample (`FeedbackLaw.finished`).

    Complete: the safety layer has latched (landed, or tripped into its controlled stop: the latches never release
    and the drum is held for good), the drum has been at rest since a time t_rest with t ≥ t_rest + rest_s, and
    t ≥ not_before_s (a fault injected late is still seen). At
    rest as `ocp.evaluation.ScheduleRun` has it: its speed at most ScheduleRun's fraction of the largest speed, here
    the largest at a sample's end so far (no more than the run's, so the drum is at rest by ScheduleRun's measure
    too; the speed is linear over a sample, its drive acceleration held). With rest_s past the sway window, the run
    holds every sample ScheduleRun's stop and window read, and they are the same as on the run to the horizon.
    The C runner (controllers/native/closed_loop.c `settled`) is this rule, operation for operation.

    Parameters
    ----------
    layer : SafetyLayer
        The run's safety layer (its latches as the sample's tick left them).
    rest_s : float
        How long the drum must have been at rest [s] (`ClosedLoop.settled_rest_s`).
    not_before_s : float
        The run ends no earlier [s] (`ClosedLoop.settled_not_before_s`: a fault injected after the landing is
        still seen and logged).
    speed_index : int
        The drum speed's entry of the state.
    """

    def __init__(self, layer: SafetyLayer, rest_s: float, not_before_s: float = 0.0,
                 speed_index: int = STATE_INDEX["drum_speed_rad_s"]) -> None:
        self.layer, self.rest_s, self.speed_index = layer, float(rest_s), speed_index
        self.not_before_s = float(not_before_s)
        self.top_speed_rad_s = 0.0  # the largest |drum speed| at a sample's end so far
        self.rest_since_s = math.nan  # since when the drum has been at rest (nan: turning)

    def __call__(self, t_s: float, x: np.ndarray) -> bool:
        """Whether the run ends at the end of a sample.

        Parameters
        ----------
        t_s : float
            The sample's end [s].
        x : ndarray
            The state there.

        Returns
        -------
        bool
            True: the figures are complete, the run ends here.
        """
        speed = abs(float(x[self.speed_index]))
        self.top_speed_rad_s = max(self.top_speed_rad_s, speed)
        if speed > _AT_REST * max(self.top_speed_rad_s, 1e-12):
            self.rest_since_s = math.nan
        elif math.isnan(self.rest_since_s):
            self.rest_since_s = t_s
        return ((self.layer.landed or self.layer.tripped) and t_s >= self.rest_since_s + self.rest_s
                and t_s >= self.not_before_s)


@dataclass
class ClosedLoop:
    """The closed loop's parts: run it with `run`.

    Parameters
    ----------
    plant : Simulator
        The true bridge (its state feeds the instruments).
    sensors : dict of str to Sensor
        The instruments fitted (`SENSORS`): the controller's, the estimator's and the interlock's are read.
    estimator : object or None
        `step(t_s, drive_command, tick)`, `reset()` and `transmission_ratio` (the ratio it believes); None: the
        controller's design ratio.
    controller : Controller
        The controller.
    safety : SafetyConfig
        The safety layer's configuration.
    actuator : Actuator
        The drive.
    seed : int or stream
        Seed of the instruments' noise, or a Gaussian stream (`dynamics.streams`); the pre-start's is drawn apart
        (its sub-stream), so the run's is the same with or without.
    faults : tuple of Fault
        Instrument faults injected (one at power-on, start_s 0, is there in the pre-start too).
    sample_time_s : float
        The tick [s].
    prestart_window_s : float
        How long the interlock reads at rest [s].
    wind_log_s : float
        How far before the start the anemometer's log begins [s], at most WIND_LOG_S (`log_wind`; at most
        prestart_window_s: none).
    compiled_code : bool or None
        `dynamics.compiled.function`'s choice for the signals and the safety layer.
    engine_rpm_max : float
        The engine-rpm setpoint's limiter [rpm] on the engine path: the drive command is never above it by more than
        its round-off allowance (`SETPOINT_ALLOWANCE`: `setpoint_limit_rpm`), whatever the ratio it was turned into
        rpm with (a PLC's output limiter, IEC 61131-3 LIMIT); inf: none.
    runner : callable or None
        Another runner of the whole loop in place of the Python ticks, e.g. `controllers.compiled_loop.CompiledRunner`
        (the ticks in C, the same result): ``runner(loop, horizon_s, wind, initial_state, prestart,
        end_when_settled)`` (`run`'s arguments) returns the `LoopResult`, or None for a loop it cannot run (the
        Python ticks run it then); None: the Python ticks (the reference, `feedback_law`).
    """

    plant: Simulator
    sensors: dict[str, Sensor]
    estimator: object | None
    controller: Controller
    safety: SafetyConfig
    actuator: Actuator
    seed: int | tuple = 0
    faults: tuple[Fault, ...] = ()
    sample_time_s: float = 0.005
    prestart_window_s: float = PRESTART_WINDOW_S
    wind_log_s: float = WIND_LOG_S
    compiled_code: bool | None = None
    runner: Callable | None = None
    engine_rpm_max: float = math.inf
    result: LoopResult | None = field(default=None, init=False)

    def __post_init__(self) -> None:
        check_number("sample_time_s", "s", self.sample_time_s, 0.0, 1.0, low_open=True)
        check_number("prestart_window_s", "s", self.prestart_window_s, 0.0, 600.0, low_open=True)
        check_number("wind_log_s", "s", self.wind_log_s, 0.0, WIND_LOG_S)
        check_number("engine_rpm_max", "rpm", self.engine_rpm_max, 0.0, math.inf, low_open=True, high_open=False)
        if self.runner is not None and not callable(self.runner):
            raise DesignError(f"runner: None (the Python ticks) or a callable runner of the loop (controllers."
                              f"compiled_loop.CompiledRunner), got {self.runner!r}")
        self.faults = check_loop_inputs(self.plant, self.sensors, self._names(), self.actuator, self.seed, self.faults,
                                        self.compiled_code)

    @property
    def setpoint_limit_rpm(self) -> float:
        """The engine-rpm setpoint's limit [rpm]: engine_rpm_max and its round-off allowance (`SETPOINT_ALLOWANCE`)."""
        return self.engine_rpm_max * (1.0 + SETPOINT_ALLOWANCE)

    @property
    def settled_rest_s(self) -> float:
        """How long [s] the drum must be at rest for a settled run to end (`SettledEnd`).

        The sway window and `END_MARGIN_SAMPLES` of the plant's output spacing.
        """
        return SWAY_WINDOW_S + END_MARGIN_SAMPLES * self.plant.tolerances.output_dt_s

    @property
    def settled_not_before_s(self) -> float:
        """The earliest time [s] a settled run ends: its last injected fault's start and `settled_rest_s`.

        A fault that begins after the landing is then seen and logged as on the run to the horizon; 0 without faults.
        """
        return max((f.start_s + self.settled_rest_s for f in self.faults), default=0.0)

    def _names(self) -> tuple[str, ...]:
        """The instruments read in the loop: the estimator's first, in its order, then the controller's."""
        first = tuple(getattr(self.estimator, "instruments", ()))
        return first + tuple(n for n in self.controller.instruments if n not in first)

    def _prestart(self, layer: SafetyLayer, prestart: Prestart | None) -> None:
        """Step the safety layer through the pre-start window with the drum held, recording its ticks."""
        for t, vector in run_prestart(layer, self.plant, self.sensors, self.seed, self.faults, prestart,
                                      self.sample_time_s, self.prestart_window_s, self.compiled_code,
                                      self.wind_log_s):
            self._record(t, vector, vector, 0.0, 0.0, 0.0)

    def _record(self, t: float, vector: np.ndarray, supervised: np.ndarray, command: float, safe: float,
                drive: float) -> None:
        self._ticks["t_s"].append(t)
        self._ticks["readings"].append(vector)
        self._ticks["supervised"].append(supervised)
        self._ticks["command_rad_s"].append(command)
        self._ticks["safe_command_rad_s"].append(safe)
        self._ticks["drive_command"].append(drive)

    def feedback_law(self, prestart: Prestart | None = None) -> tuple[FeedbackLaw, SafetyLayer]:
        """A fresh law for one run, its safety layer already through the pre-start window.

        The instruments, the estimator, the controller and the safety layer start anew.

        Parameters
        ----------
        prestart : Prestart or None
            The held bridge before the start (None: at rest in its static start).

        Returns
        -------
        tuple of FeedbackLaw and SafetyLayer
            The drum acceleration as a function of time and state, and the run's safety layer.
        """
        self._ticks = {name: [] for name in ("t_s", "readings", "supervised", "command_rad_s", "safe_command_rad_s",
                                             "drive_command")}
        p, params = self.plant.start.parameter_vector, self.plant.params
        layer = SafetyLayer(self.safety, self.compiled_code)
        self._prestart(layer, prestart)
        instruments = Instruments(self.sensors, self._names(), self.seed, self.faults)
        signals = signal_function(self.plant.variant, instruments.signals, self.compiled_code)
        controller, estimator = self.controller, self.estimator
        controller.reset()
        if estimator is not None:
            estimator.reset()
        engine, h = self.actuator.engine_path, self.sample_time_s
        speed_index = STATE_INDEX["drum_speed_rad_s"]
        sent = [0.0]

        def law(t: float, x: np.ndarray) -> float:
            readings = instruments.read(t, signals(x, p))
            tick = Tick(t, readings, reading_vector(readings))
            if estimator is not None:
                estimator.step(t, sent[0], tick)
            supervised = layer.supervise(t, tick.vector)
            command, done = controller.step(Tick(t, readings, supervised), estimator, layer)
            safe = layer.step(t, tick.vector, command, done)
            drive = float(np.fmin(safe * _drive_ratio(controller, estimator) / RPM_TO_RAD_S, self.setpoint_limit_rpm)) \
                if engine else safe  # fmin as the C loop's
            sent[0] = drive
            self._record(t, tick.vector, supervised, command, safe, drive)
            return self.actuator.plant_rad_s2(drive, x[speed_index], params.transmission_ratio, h)

        return FeedbackLaw(law, initial_speed_rad_s=0.0, sample_time_s=h), layer

    def run(self, horizon_s: float, wind: WindSeries | None = None, initial_state: np.ndarray | None = None,
            prestart: Prestart | None = None, end_when_settled: bool = True) -> LoopResult:
        """Run the loop from power-on to horizon_s or until settled (a refused start: the sway window only).

        A settled run (`SettledEnd`: the safety layer latched, the drum at rest for `settled_rest_s`) ends there, at
        about half the ticks: its stop, window, landing and sway are those of the run to the horizon. What is read
        past the window (a check over the whole trajectory, the log) misses the held tail after the end.

        Parameters
        ----------
        horizon_s : float
            How long the lowering is simulated [s].
        wind : WindSeries or None
            A changing wind from t = 0 (None: the bridge's steady wind).
        initial_state : ndarray or None
            The state at t = 0 (None: the static start).
        prestart : Prestart or None
            The held bridge before t = 0 (None: at rest in the static start).
        end_when_settled : bool
            True: end once settled; False: run to horizon_s (what a settled end is checked against).

        Returns
        -------
        LoopResult
            The run, its tick record, the log and the interlock's decision (also kept as `result`).
        """
        check_number("horizon_s", "s", horizon_s, 0.0, math.inf, low_open=True, high_open=True)
        check_flag("end_when_settled", end_when_settled)
        if self.runner is not None:
            result = self.runner(self, horizon_s, wind, initial_state, prestart, end_when_settled)
            if result is not None:
                self.result = result
                return result
        law, layer = self.feedback_law(prestart)
        refused = layer.refuses_start()
        if end_when_settled and not refused:
            law = replace(law, finished=SettledEnd(layer, self.settled_rest_s, self.settled_not_before_s))
        run = run_schedule(self.plant, law, SWAY_WINDOW_S if refused else horizon_s, initial_state, wind)
        ticks = {name: np.array(values) for name, values in self._ticks.items()}
        self.result = LoopResult(run, ticks, list(layer.log), layer.decision, layer.mode,
                                 layer.landing_tolerance_rad)
        return self.result
