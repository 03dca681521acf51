"""The shrinking-horizon NMPC: the rest of the minimum-time lowering re-planned once a period from the estimated
state and bridge, followed by a 200 Hz tracking loop, ended on the measured span angle.

Every period (`NMPC_PERIOD_S`) the controller takes the extended Kalman filter's estimate (the 10 states and the
factors on k_c, span mass, pre-tension and transmission ratio, `controllers.estimation`), predicts it one period
ahead under the plan it is following (the re-plan is computed during that period), and solves the minimum-time
problem from there with ocp's named constraints on the estimated bridge: one NLP (`ocp.RadauTranscription`, the
parameters and the start as numbers) for every re-plan, warm-started from the plan it replaces shifted in time.
A re-plan that does not converge, or not within its period, is dropped: the controller keeps the plan it has
(never nothing) and logs it (`Replan`). No re-plan starts when the plan it would replace ends less than
`LAST_REPLAN_S` after the takeover. Underneath, every 5 ms tick: the plan's drum speed read ahead by the drive's
lag, plus the drum encoder's error against the plan's drum angle (`TRACKING_GAIN_PER_S`), that catch-up never past
the engine's top speed through the ratio believed at the last re-plan; on the engine path the command is an engine
rpm through the estimated ratio. On a surveyed site (`NmpcDrive.site`) the design bridge placed on it is the
filter's and the re-plans' model. The end is the span angle's: the command is at most the speed from which the drum
still stops before the measured span is horizontal (`LandingApproach`), so a wrong drum angle cannot carry the span
past it; once the measured span is horizontal the command is zero and the holding brake sets (the latch reads
ahead by the inclinometer's delay); a plan that ends short is followed by a creep to horizontal (`CREEP_RAD_S`).

Fail-operational (`NmpcDrive.fail_operational`), a lost instrument that the filter or the tracking law reads hands the
lowering over to the angle law on the design's angle-indexed schedule (`NmpcDrive.fallback`, `HANDOVER_MODES`), in
the safety layer's degraded mode, to the landing.

The loop ticks in C by default (`NmpcDrive.compiled_loop`, `controllers.compiled_loop`), the same run as the Python
ticks: the tracking law is one generated function both runners tick (`tracking_law_function`), the rules and the
re-plans (`NmpcController`) are Python's, called between the C loop's segments at the ticks they act at.
"""
from __future__ import annotations

import hashlib
import math
import time
from dataclasses import dataclass, field
from functools import lru_cache

import casadi as ca
import numpy as np

from dynamics import compiled
from dynamics.model import N_STATE, PARAMETER_NAMES, STATE_INDEX, state
from dynamics.parameters import SITE_FIELDS, Parameters
from dynamics.simulate import Simulator
from ocp import Limits, LoweringSolution, MinimumTimeLowering
from ocp.collocation import CollocationSolution
from ocp.constraints import drum_limits

from .actuators import Actuator
from .angle_schedule import AngleSchedule
from .automation import AUTOMATION_TAIL_S, safety_config
from .compiled_loop import CompiledRunner
from .damped_drive import SAMPLE_TIME_S
from .errors import DesignError, check_flag, check_number
from .estimation import (
    ESTIMATED,
    INSTRUMENTS,
    MEASURED,
    ExtendedKalmanFilter,
    predictor,
)
from .faults import Fault, FaultEvent
from .instruments import SENSORS, Sensor, check_sensors
from .loop import ClosedLoop, LoopResult, Tick, check_loop_inputs
from .plc import ANGLE_LAW_INSTRUMENTS, LAW_MEMORY, AngleScheduleController
from .redundancy import INCLINOMETER_LOST_SPEED_FRACTION, RedundancyConfig
from .replan import NMPC_INTERVALS, NMPC_MAX_ITERATIONS, ShrinkingHorizonPlanner
from .safety import READING_INSTRUMENTS, OperatingRange, SafetyLayer, split_readings

__all__ = ["APPROACH_DECEL_FRACTION", "CREEP_RAD_S", "HANDOVER_MODES", "LAST_REPLAN_S", "NMPC_INTERVALS",
           "NMPC_MAX_ITERATIONS", "NMPC_PERIOD_S",
           "REPLAN_BUDGETS", "TRACKING_CONFIG", "TRACKING_GAIN_PER_S", "FilterInTheLoop", "LandingApproach",
           "NmpcController", "NmpcDrive",
           "NmpcState", "Plan", "Replan", "ShrinkingHorizonPlanner", "estimator_for", "tracking_law_function"]

#: The re-plan period [s]: the issue asks ≥ 1 Hz; a re-plan is solved during the period it is made for.
NMPC_PERIOD_S = 1.0
#: No re-plan takes over later than this before the plan's end [s]: the last stretch is the plan's own stop, its
#: final deceleration to rest (on the design optimum, from its top drum speed, a little under this), where a re-plan
#: has its terminal rest and sway rows and almost no time left to meet them (docs/real_time.md).
LAST_REPLAN_S = 4.0
#: The tracking loop's gain [1/s] on the drum encoder's error against the plan's drum angle (a third of the
#: engine lag's corner, 1/0.35 s: the loop stays well inside the drive's bandwidth).
TRACKING_GAIN_PER_S = 1.0
#: The deceleration the landing's approach on the span angle allows at most [-], as a fraction of the drive's own
#: limit (`LandingApproach`): the rest is the authority that brings a drum running ahead of the bound back onto it
#: (a drum at its limit could not be). On the engine path the plans decelerate at that limit, so the approach, a
#: little gentler, sets the last seconds of every landing; the hydraulic winch has authority to spare.
APPROACH_DECEL_FRACTION = 0.8
#: The creep [rad/s at the drum] to horizontal of a plan that ends short: below the holding brake's 0.02 rad/s,
#: so the brake sets as soon as the span is horizontal. On the engine path it is ~22 engine rpm, far below idle:
#: the creep needs the clutch slipping (as the paper's start does) or the hydraulic drive.
CREEP_RAD_S = 0.015
#: How a re-plan's effort is bounded (`NmpcDrive.replan_budget`).
REPLAN_BUDGETS = {
    "wall_time": "at its IPOPT iterations or at its period's wall time, whichever first, and dropped if it took longer "
                 "than its period: as on a real controller, so a loaded computer drops more re-plans and a seed's "
                 "run varies from run to run",
    "iterations": "at its IPOPT iterations only, whatever the wall time: a seed gives the same run (reproducible "
                  "studies), though a slow computer's plans would come later than their period on a real controller",
}
#: The tracking law's config at a tick (`NmpcController.law_config`, `tracking_law_function`): how far ahead the plan
#: is read (the drive's lag) [s], the plan's end [s], its drum speed that far ahead [rad/s], its drum angle [rad], the
#: top drum speed the command may ask [rad/s] (`NmpcController.top_speed_rad_s`), then the approach to horizontal
#: (`LandingApproach`): horizontal as the inclinometer reads it [rad], the span's turn per drum turn [rad/rad], the
#: approach's deceleration [rad/s²] and the inclinometer's delay [s].
TRACKING_CONFIG = ("lead_s", "plan_end_s", "speed_ahead_rad_s", "angle_rad", "top_speed_rad_s", "end_angle_rad",
                   "span_per_drum_rad_rad", "approach_decel_rad_s2", "approach_latency_s")
#: The degraded modes (`controllers.MODES`) in which a fail-operational NMPC hands over to its fallback, the angle law
#: on its design's angle-indexed schedule: those that lose an instrument its filter or its tracking law reads (the
#: filter has taken the failed instrument's samples by the time the fault is named, and its estimate starts every
#: re-plan). The chassis inclinometer (`chassis_level`) feeds only the safety layer's substitute: on its loss the
#: NMPC goes on.
HANDOVER_MODES = ("load_pin_lost", "inclinometer_lost", "encoder_lost")
#: The instruments the NMPC's own rules and law read, after its filter's: the drum speed and index mark.
_CONTROLLER_INSTRUMENTS = ("drum_speed", "drum_index")
_RATIO_INDEX = PARAMETER_NAMES.index("transmission_ratio")
_RULE_TOLERANCE_S = 1e-9  # a tick this close before a takeover or a re-plan time is at it (the ticks' sums round)


def _instruments_read(fallback: tuple[str, ...] = ()) -> tuple[str, ...]:
    """What the NMPC reads after its filter's instruments: its own, then its fallback's others (their noise order)."""
    return _CONTROLLER_INSTRUMENTS + tuple(n for n in fallback if n not in INSTRUMENTS + _CONTROLLER_INSTRUMENTS)


@dataclass(frozen=True)
class Plan:
    """A plan: the collocation solution of the rest of the lowering, from start_s on.

    Parameters
    ----------
    start_s : float
        When it takes over [s] (its own t = 0).
    collocation : CollocationSolution
        The solution (drum speed a state, drum acceleration the piecewise-constant control).
    """

    start_s: float
    collocation: CollocationSolution

    @property
    def end_s(self) -> float:
        """When its drum stops [s]."""
        return self.start_s + self.collocation.final_time_s

    def drum_speed_rad_s(self, t_s: float | np.ndarray) -> float | np.ndarray:
        """The planned drum speed at a time or times (0 after the end).

        Parameters
        ----------
        t_s : float or ndarray
            The time(s) [s].

        Returns
        -------
        float or ndarray
            The planned drum speed(s) [rad/s], one for each time (each the number a single time gives).
        """
        coll = self.collocation
        speed = np.interp(np.asarray(t_s, dtype=float) - self.start_s, coll.t_nodes_s,
                          state(coll.x_nodes, "drum_speed_rad_s"), right=0.0)
        return float(speed) if np.ndim(t_s) == 0 else speed

    def drum_angle_rad(self, t_s: float | np.ndarray) -> float | np.ndarray:
        """The planned drum angle at a time or times (held after the end).

        Parameters
        ----------
        t_s : float or ndarray
            The time(s) [s].

        Returns
        -------
        float or ndarray
            The planned drum angle(s) [rad], one for each time (each the number a single time gives).
        """
        t = np.atleast_1d(np.asarray(t_s, dtype=float))
        angle = self.collocation.sample(t - self.start_s)[:, STATE_INDEX["drum_angle_rad"]]
        return float(angle[0]) if np.ndim(t_s) == 0 else angle

    def accelerations(self, t_s: np.ndarray) -> np.ndarray:
        """The planned drum accelerations at times (0 after the end).

        Parameters
        ----------
        t_s : ndarray
            The times [s].

        Returns
        -------
        ndarray
            The drum accelerations [rad/s²].
        """
        t = np.asarray(t_s, dtype=float) - self.start_s
        return np.where(t < self.collocation.final_time_s, self.collocation.control(t)[:, 0], 0.0)


@dataclass(frozen=True)
class Replan:
    """One re-plan, as logged.

    Parameters
    ----------
    t_s : float
        When it was started [s], from the estimate then; it takes over a period later if used.
    iterations : int
        IPOPT iterations.
    solve_time_s : float
        Wall time of the re-plan [s] (its guess, its numbers and the IPOPT call).
    converged : bool
        IPOPT converged.
    used : bool
        It took over: `ShrinkingHorizonPlanner.acceptable` (converged, or stopped at its iterations on a feasible
        plan), within its period.
    remaining_s : float
        The lowering time it planned from its takeover [s] (NaN if not acceptable).
    reason : str
        "used", "not converged" (neither converged nor stopped feasible, in its iterations or its period's wall
        time), "late" (acceptable but after its period) or "filter diverged".
    """

    t_s: float
    iterations: int
    solve_time_s: float
    converged: bool
    used: bool
    remaining_s: float
    reason: str = "used"


def estimator_for(simulator: Simulator, actuator: Actuator, sensors: dict[str, Sensor],
                  dt_s: float = SAMPLE_TIME_S) -> ExtendedKalmanFilter:
    """The filter for a design bridge and drive: from the design start, with the instruments' noise.

    P0: 1 cm / 10 mrad on the states, ±30 % on k_c, ±10 % on the mass, ±50 % on the pre-tension, ±2 % on the
    ratio (1σ, the sensitivity ranges' widths); Q: random walks small against a lowering (1e-9 per tick); R and
    the delays the instruments'. Its step is one function, generated C by `dynamics.compiled`'s policy.

    Parameters
    ----------
    simulator : Simulator
        The design bridge.
    actuator : Actuator
        The drive (its command drives the prediction).
    sensors : dict of str to Sensor
        The instruments (their noise: `R`; the encoder's quantisation as white noise).
    dt_s : float
        The tick [s].

    Returns
    -------
    ExtendedKalmanFilter
        The filter.
    """
    P0 = np.diag(np.r_[np.full(N_STATE, 1e-4), 0.3 ** 2, 0.1 ** 2, 0.5 ** 2, 0.02 ** 2])
    Q = np.diag(np.r_[np.full(N_STATE, 1e-10), np.full(len(ESTIMATED), 1e-9)])
    noise = [sensors["span_inclinometer"].noise_std, sensors["chassis_inclinometer"].noise_std,
             sensors["drum_encoder"].resolution / math.sqrt(12.0), sensors["load_pin"].noise_std,
             sensors["engine_tachometer"].noise_std]
    R = np.diag(np.maximum(noise, 1e-9) ** 2)
    delays = [sensors[name].delay_s for name in INSTRUMENTS]
    return ExtendedKalmanFilter(simulator.variant, simulator.start.parameter_vector, simulator.start.state, P0, Q, R,
                                dt_s, actuator, np.array(delays), compiled=None)


class FilterInTheLoop:
    """The extended Kalman filter as the loop's estimator: fresh readings in, the estimate kept.

    Parameters
    ----------
    design : Simulator
        The bridge the filter models (the design, on the surveyed site if there is one).
    actuator : Actuator
        The drive (its model predicts the drum; on the engine path the tachometer is read).
    tuning : dict of str to Sensor
        The instruments the filter is tuned for (its R and delays).
    design_transmission_ratio : float
        The ratio its factor scales [-].
    """

    instruments = INSTRUMENTS

    def __init__(self, design: Simulator, actuator: Actuator, tuning: dict[str, Sensor],
                 design_transmission_ratio: float) -> None:
        self.design, self.actuator, self.tuning = design, actuator, tuning
        self.design_transmission_ratio = design_transmission_ratio
        self.filter: ExtendedKalmanFilter | None = None

    def reset(self) -> None:
        """A new run: the filter from the design's start."""
        self.filter = estimator_for(self.design, self.actuator, self.tuning)

    @property
    def z(self) -> np.ndarray:
        """The estimate: the 10 states, then the `ESTIMATED` factors."""
        return self.filter.z

    @property
    def transmission_ratio(self) -> float:
        """The ratio the automation believes [-] (the design's where the estimate is not a positive number)."""
        factor = float(self.filter.z[N_STATE + ESTIMATED.index("transmission_ratio")])
        return (factor if math.isfinite(factor) and factor > 0.0 else 1.0) * self.design_transmission_ratio

    def step(self, t_s: float, drive_command: float, tick: Tick) -> None:
        """Update on the tick's fresh readings (none at t = 0) after the command last sent to the drive.

        Parameters
        ----------
        t_s : float
            The tick [s].
        drive_command : float
            The command the drive was sent for the tick just ended.
        tick : Tick
            The readings.
        """
        if t_s <= 0.0:
            return
        y = np.full(len(MEASURED), np.nan)
        for k, name in enumerate(INSTRUMENTS):
            value, fresh = tick.readings[name]
            if value is not None and fresh and (self.actuator.engine_path or name != "engine_tachometer"):
                y[k] = value
        self.filter.step(drive_command, y)


@dataclass
class NmpcState:
    """The NMPC's state on a run.

    Parameters
    ----------
    plan : Plan
        The plan followed.
    pending : Plan or None
        A re-plan that takes over at its start.
    next_s : float
        When the next re-plan starts [s].
    top_speed_rad_s : float
        The command's top drum speed [rad/s] before top_from_s (`NmpcController.top_speed_rad_s`).
    next_top_speed_rad_s : float
        The command's top drum speed [rad/s] from top_from_s on: the one of the last re-plan's ratio.
    top_from_s : float
        When next_top_speed_rad_s takes over [s]: the last re-plan's takeover time.
    replans : list of Replan
        The run's re-plans.
    estimates : list of tuple
        (t_s, the filter's factors) at each re-plan.
    handed_over_s : float
        The tick the fallback took over at [s] (inf: it has not).
    """

    plan: Plan
    pending: Plan | None
    next_s: float
    top_speed_rad_s: float
    next_top_speed_rad_s: float
    top_from_s: float
    replans: list[Replan] = field(default_factory=list)
    estimates: list[tuple[float, dict[str, float]]] = field(default_factory=list)
    handed_over_s: float = math.inf


@dataclass(frozen=True)
class LandingApproach:
    """How the tracking law approaches horizontal on the measured span angle (the tracking config's last four).

    The drum, from speed v, turns v·δ over the inclinometer's delay δ and v²/(2a) at the deceleration a; the
    speed from which it just stops at horizontal is a(√(δ² + 2d/a) − δ), with d the drum's turn left (the span's
    measured height above horizontal over its turn per drum turn). A drum decelerating at a lags its command by
    a·τ (the drive's lag τ, the config's lead_s), so the law asks for that much less. a is below the drive's own
    limit (`APPROACH_DECEL_FRACTION`): a drum that has run ahead of the bound is brought back onto it with the rest.

    Parameters
    ----------
    end_angle_rad : float
        Horizontal on the design bridge, as the span inclinometer reads it [rad] (the landing latch's).
    span_per_drum_rad_rad : float
        The span's turn per drum turn near the end [rad/rad], > 0.
    decel_rad_s2 : float
        The approach's deceleration a [rad/s²], > 0.
    latency_s : float
        The inclinometer's delay δ [s], ≥ 0.
    """

    end_angle_rad: float
    span_per_drum_rad_rad: float
    decel_rad_s2: float
    latency_s: float

    def __post_init__(self) -> None:
        check_number("end_angle_rad", "rad", self.end_angle_rad, -0.5, 0.5)
        check_number("span_per_drum_rad_rad", "rad/rad", self.span_per_drum_rad_rad, 0.0, 1.0, low_open=True,
                     high_open=True)
        check_number("decel_rad_s2", "rad/s²", self.decel_rad_s2, 0.0, math.inf, low_open=True, high_open=True)
        check_number("latency_s", "s", self.latency_s, 0.0, 10.0)

    def vector(self) -> tuple[float, float, float, float]:
        """The four numbers in `TRACKING_CONFIG` order.

        Returns
        -------
        tuple of float
            end_angle_rad, span_per_drum_rad_rad, decel_rad_s2, latency_s.
        """
        return self.end_angle_rad, self.span_per_drum_rad_rad, self.decel_rad_s2, self.latency_s


def tracking_law_function() -> ca.Function:
    """The tracking loop's law as one CasADi function (t, readings, memory, config) -> (command, done, memory'),
    the signature of the angle law (`controllers.plc.angle_law_function`): the one law both runners tick, the
    Python ticks through `dynamics.compiled.function`, the C loop in its law's slot.

    The plan comes in the config (`TRACKING_CONFIG`, `NmpcController.law_config`). The command [rad/s]: after the
    plan's end the creep (`CREEP_RAD_S`); before, the planned speed read ahead by the drive's lag, plus
    `TRACKING_GAIN_PER_S` times the drum encoder's error against the planned angle where the encoder reads and the
    plan asks for speed, the catch-up cut at the top speed (a drum behind a plan at its top speed is not run past the
    engine's limit; a plan's own speed above it, made on another ratio, is followed), floored at the creep within a
    lag of the plan's end, else at zero. Where the span inclinometer reads, the command is at most the speed from
    which the drum still stops before the span is horizontal (`LandingApproach`), that bound floored at the creep:
    the landing is read on the span's angle, so a drum angle that is wrong (counts lost and not yet seen at an index
    mark) cannot carry the span past horizontal. Never done (the landing is the safety layer's latch). Its memory is
    the angle law's (`controllers.plc.LAW_MEMORY`), passed on unchanged: the plan is the controller's state, and
    the fallback takes over the law's slot with the same memory.

    Returns
    -------
    casadi.Function
        ``tmm3m_nmpc_tracking_law``: the command, done (0) and the memory as it came.
    """
    t, readings = ca.SX.sym("t"), ca.SX.sym("readings", 3 * len(READING_INSTRUMENTS))
    memory, config = ca.SX.sym("memory", len(LAW_MEMORY)), ca.SX.sym("config", len(TRACKING_CONFIG))
    lead_s, end_s, speed_ahead, angle, top, end_angle, span_per_drum, decel, latency = ca.vertsplit(config)
    by_tag = split_readings(readings)
    encoder, valid, _ = by_tag["encoder"]
    tracked = ca.if_else(ca.logic_and(valid > 0.5, speed_ahead > 0.0),
                         speed_ahead + TRACKING_GAIN_PER_S * (angle - encoder), speed_ahead)
    floor = ca.if_else(end_s - t < lead_s, CREEP_RAD_S, 0.0)
    command = ca.if_else(t >= end_s, CREEP_RAD_S, ca.fmax(ca.fmin(tracked, ca.fmax(top, speed_ahead)), floor))
    # the approach on the span's own angle: no faster than the drum can stop from before the span is horizontal
    span, span_valid, _ = by_tag["angle"]
    drum_left = ca.fmax(span - end_angle, 0.0) / span_per_drum
    stoppable = decel * (ca.sqrt(latency ** 2 + 2.0 * drum_left / decel) - latency - lead_s)
    command = ca.if_else(span_valid > 0.5, ca.fmin(command, ca.fmax(stoppable, CREEP_RAD_S)), command)
    return ca.Function("tmm3m_nmpc_tracking_law", [t, readings, memory, config], [command, ca.SX(0.0), memory],
                       ["t", "readings", "memory", "config"], ["command", "done", "memory_next"])


@lru_cache(maxsize=1)
def _tracking_law():
    """The tracking law's function and its fast call (generated C where a compiler is found), built once."""
    f = tracking_law_function()
    return f, compiled.function(f)


@lru_cache(maxsize=4)
def _prediction(variant, steps: int):
    """The prediction over a period (`predictor`: steps ticks, one parameter vector) as a fast call (x, a, p) ->
    x after them: generated C where a compiler is found (~10x CasADi's evaluation of the fold, once a re-plan)."""
    fold = predictor(variant, SAMPLE_TIME_S, steps)
    x, a = ca.MX.sym("x", N_STATE), ca.MX.sym("a", 1, steps)
    p = ca.MX.sym("p", fold.size1_in(2))
    name = f"tmm3m_nmpc_prediction_{steps}_{hashlib.sha1(repr(variant).encode()).hexdigest()[:12]}"
    return compiled.function(ca.Function(name, [x, a, p], [fold(x, a, p)]))


def _reached(t_s: float, when_s: float) -> bool:
    """A tick at t_s is at or after a time of the rules (a takeover, a re-plan): to `_RULE_TOLERANCE_S`."""
    return t_s >= when_s - _RULE_TOLERANCE_S


class NmpcController:
    """The shrinking-horizon NMPC as the loop's controller: re-plans once a period, tracks the plan every tick.

    A tick is the rules (`begin_tick`: the takeover, the drop, the handover, whether a re-plan is due), the re-plan if
    due (`replan`, on the estimate after the tick's update; it takes over a period later, so the tick's command does
    not depend on it) and the tracking law (`tracking_law_function` on the plan's values, `law_config`). `step`
    does the three for the Python ticks; the C loop (`controllers.compiled_loop.CompiledLoop`) ticks the law in C on
    `law_config`'s rows and calls the rules and the re-plans between its segments, at the ticks they act at
    (`acts_at`): the same rules, the same run.

    Parameters
    ----------
    design : LoweringSolution
        The design bridge's optimum (on the surveyed site if there is one): the first plan.
    planner : ShrinkingHorizonPlanner
        The re-plans' problem.
    actuator : Actuator
        The drive (its lag: the plan is read ahead by it).
    period_s : float
        The re-plan period [s].
    variant : ModelVariant
        The model the prediction over a period uses.
    design_transmission_ratio : float
        The ratio the command is turned into engine rpm with, without an estimate [-].
    fallback : AngleScheduleController or None
        Fail-operational: the law that takes over once the safety layer enters one of `HANDOVER_MODES` (no re-plan
        after); its instruments are read too. None: a fault's mode changes nothing here (the safety layer stops).
    approach : LandingApproach
        How the tracking law approaches horizontal on the measured span angle.
    """

    def __init__(self, design: LoweringSolution, planner: ShrinkingHorizonPlanner, actuator: Actuator,
                 period_s: float, variant, design_transmission_ratio: float,
                 fallback: AngleScheduleController | None, approach: LandingApproach) -> None:
        self.design, self.planner, self.actuator, self.period_s = design, planner, actuator, period_s
        self.design_transmission_ratio, self.fallback, self.approach = design_transmission_ratio, fallback, approach
        self.instruments = _instruments_read(() if fallback is None else fallback.instruments)
        self.steps = round(period_s / SAMPLE_TIME_S)
        self.predict = _prediction(variant, self.steps)
        self.function, self._law = _tracking_law()
        self.reset()

    def reset(self) -> None:
        """A new run: the design's optimum the plan, the first re-plan a period from the start.

        The tracking law's top speed is the design ratio's until a re-plan brings another ratio.
        """
        top = self.top_speed_rad_s(self.design_transmission_ratio)
        self.memory = np.zeros(len(LAW_MEMORY))  # the fallback's, from rest (the tracking law passes it on)
        self.state = NmpcState(Plan(0.0, self.design.collocation), None, self.period_s, top, top, math.inf)
        self.planner.prepare(self.state.plan)  # the first re-plan's warm start, before the run

    def top_speed_rad_s(self, transmission_ratio: float) -> float:
        """The top drum speed the tracking law may ask [rad/s].

        On the engine path the limits' engine_rpm_max through the ratio the loop turns the command into engine rpm
        with; a hydraulic drive's own top speed clips it (its runs are checked against that), so none.

        Parameters
        ----------
        transmission_ratio : float
            The ratio the automation believes [-].

        Returns
        -------
        float
            The top speed [rad/s] (inf on a hydraulic drive).
        """
        if not self.actuator.engine_path:
            return math.inf
        limits = self.design.schedule.limits
        return drum_limits(limits, self.design.schedule.params.replace(transmission_ratio=transmission_ratio))[0]

    def step(self, tick: Tick, estimator: FilterInTheLoop, safety: SafetyLayer) -> tuple[float, bool]:
        """The drum-speed command [rad/s] for one tick (never done: the landing is the safety layer's latch).

        Parameters
        ----------
        tick : Tick
            The readings.
        estimator : FilterInTheLoop
            The filter, updated on the tick (its estimate the re-plans' start and bridge).
        safety : SafetyLayer
            The safety layer as it left the last tick (no re-plan once landed or tripped).

        Returns
        -------
        tuple of float and bool
            The command and False.
        """
        if self.begin_tick(tick.t_s, safety):
            self.replan(tick.t_s, estimator)
        if self.handed_over:
            command, done, self.memory = self.fallback.evaluate(tick.t_s, tick.vector, self.memory)
            return command, done
        out = self._law(tick.t_s, tick.vector, self.memory, self.law_config(np.array([tick.t_s]))[0])
        return float(out[0]), False

    @property
    def handed_over(self) -> bool:
        """The fallback has taken over (`HANDOVER_MODES`): its law ticks, no re-plan is made."""
        return math.isfinite(self.state.handed_over_s)

    def begin_tick(self, t_s: float, safety: SafetyLayer) -> bool:
        """The NMPC's rules at a tick, before its command: the takeover, the drop, the handover, the re-plan's due.

        The pending plan takes over at its start; once the safety layer has tripped or refused the start the
        pending plan is dropped, and no re-plan is made once tripped, refused (the drum is held) or landed; with a
        fallback, once the safety layer is in one of `HANDOVER_MODES` the fallback takes over for the rest of the
        run, the pending plan dropped, no re-plan after; else a re-plan is due once a period, unless the plan ends
        within `LAST_REPLAN_S` of its takeover.

        Parameters
        ----------
        t_s : float
            The tick [s].
        safety : SafetyLayer
            The safety layer as it left the last tick (its latches).

        Returns
        -------
        bool
            A re-plan is due at this tick (`replan`, after the estimator's update on it).
        """
        s = self.state
        if s.pending is not None and _reached(t_s, s.pending.start_s):
            s.plan, s.pending = s.pending, None
        if safety.tripped or safety.refused:
            s.pending, s.next_s = None, math.inf
            return False
        if self.fallback is not None and not self.handed_over and safety.mode in HANDOVER_MODES:
            s.pending, s.next_s, s.handed_over_s = None, math.inf, t_s
        if self.handed_over:
            return False
        if safety.landed:
            s.next_s = math.inf
        if not _reached(t_s, s.next_s):
            return False
        s.next_s += self.period_s
        return s.plan.end_s - (t_s + self.period_s) >= LAST_REPLAN_S

    def acts_at(self, t_s: float) -> bool:
        """Whether the rules change anything at a tick (a takeover, a re-plan's time), the safety latches as now.

        Parameters
        ----------
        t_s : float
            The tick [s].

        Returns
        -------
        bool
            `begin_tick` must run at this tick; between such ticks it changes nothing.
        """
        s = self.state
        return _reached(t_s, s.next_s) or (s.pending is not None and _reached(t_s, s.pending.start_s))

    def law_config(self, t_s: np.ndarray) -> np.ndarray:
        """The tracking law's config at ticks, from the plan followed (`TRACKING_CONFIG`).

        Parameters
        ----------
        t_s : ndarray
            The ticks' times [s] (no takeover among them but at the first).

        Returns
        -------
        ndarray
            One row a tick: the drive's lag, the plan's end, its speed a lag ahead, its drum angle, the top speed,
            then the approach's four (`LandingApproach.vector`).
        """
        s, lead_s = self.state, self.actuator.time_constant_s
        t = np.asarray(t_s, dtype=float)
        top = np.where(_reached(t, s.top_from_s), s.next_top_speed_rad_s, s.top_speed_rad_s)
        return np.column_stack([np.full(t.size, lead_s), np.full(t.size, s.plan.end_s),
                                s.plan.drum_speed_rad_s(t + lead_s), s.plan.drum_angle_rad(t), top]
                               + [np.full(t.size, value) for value in self.approach.vector()])

    def replan(self, t_s: float, estimator: FilterInTheLoop) -> None:
        """Make the re-plan due at a tick, from the estimate after the tick's update: pending if used, logged.

        It is for the takeover a period later; a diverged filter's or a dropped one leaves no pending plan. The top
        speed of the ratio the loop believes now takes over then too, whether the re-plan is used or not (a plan
        followed on past its re-plans is not run past the engine's limit by an old ratio).

        Parameters
        ----------
        t_s : float
            The tick [s].
        estimator : FilterInTheLoop
            The filter (its estimate the start and the bridge).
        """
        s, start, z, plan = self.state, t_s + self.period_s, estimator.z, self.state.plan
        if _reached(t_s, s.top_from_s):
            s.top_speed_rad_s = s.next_top_speed_rad_s
        s.next_top_speed_rad_s, s.top_from_s = self.top_speed_rad_s(estimator.transmission_ratio), start
        if not np.all(np.isfinite(z)):  # a diverged filter: no re-plan on it
            s.replans.append(Replan(t_s, 0, 0.0, False, False, math.nan, "filter diverged"))
            s.pending = None
            return
        ekf = estimator.filter
        p_hat = ekf.parameter_vector
        a = plan.accelerations(t_s + SAMPLE_TIME_S * np.arange(self.steps))
        x_now = z[:N_STATE].copy()  # the drum as the tracking loop keeps it: on the plan's speed, from where it is
        x_now[STATE_INDEX["drum_speed_rad_s"]] = plan.drum_speed_rad_s(t_s)
        x_pred = self.predict(x_now, a, p_hat)
        ratio = float(p_hat[_RATIO_INDEX])
        wall = time.perf_counter()
        solution = self.planner.solve(start, x_pred, p_hat, ratio, plan)
        elapsed = time.perf_counter() - wall
        taken = self.planner.acceptable(solution)  # converged, or stopped at its iterations on a feasible plan
        used = taken and (self.planner.budget_s is None or elapsed <= self.planner.budget_s)
        s.replans.append(Replan(t_s, solution.iterations, elapsed, solution.success, used,
                                solution.final_time_s if taken else math.nan,
                                "used" if used else ("late" if taken else "not converged")))
        s.estimates.append((t_s, ekf.factors))
        s.pending = Plan(start, solution) if used else None


@dataclass
class NmpcDrive:
    """The shrinking-horizon NMPC on measured signals through a drive, on a bridge: a closed loop's parts.

    Parameters
    ----------
    simulator : Simulator
        The bridge the drive runs on (the true one: its state feeds the instruments).
    design : LoweringSolution
        The design bridge's optimum: the first plan, and the problem every re-plan solves.
    actuator : Actuator
        The drive: the engine path or the hydraulic winch.
    sensors : dict of str to Sensor
        The instruments (`SENSORS`).
    seed : int or stream
        Seed of the instruments' noise, or a Gaussian stream of (seed, weight) pairs (`dynamics.streams`).
    period_s : float
        The re-plan period [s], in [0.2, 1] (≥ 1 Hz), a whole number of controller ticks.
    intervals : int
        Collocation intervals of a re-plan.
    max_iterations : int
        IPOPT iterations a re-plan may take.
    tuning : dict of str to Sensor or None
        The instruments the filter is tuned for (its R and delays); None: `sensors` (a noise-free run gives
        perfect `sensors` and the real ones here).
    faults : tuple of Fault
        Instrument faults injected into the run (`controllers.faults`): the safety layer names them and enters its
        mode (`fail_operational`), or stops the drum at the design's deceleration limit and holds it.
    site : Parameters or None
        The design bridge as placed on the site, as surveyed before the lowering (its slope from the chassis
        inclinometer at rest, its ground, the anemometer's mean wind): the filter's and the re-plans' model;
        None: the design's own (level, rigid, calm) site.
    operating_range : OperatingRange
        The sites the design was made for, the interlock's range (default: unbounded).
    replan_budget : str
        How a re-plan is bounded (`REPLAN_BUDGETS`): "wall_time" (a real controller's, the default) or "iterations"
        (a seed gives the same run).
    compiled_loop : bool or None
        Who ticks the loop (`controllers.compiled_loop.CompiledRunner`): None: C where it can run (the same run, the
        re-plans in Python between its segments), else Python; False: Python (the reference); True: C or
        SimulationError.
    fail_operational : bool
        One lost instrument is a degraded mode of the safety layer (`controllers.MODES`), and in one of
        `HANDOVER_MODES` the angle law on the design's angle-indexed schedule takes over (`fallback`) to the
        landing, as the automation (`AutomationDrive`) does without its damping loop; False: every fault stops.

    Attributes
    ----------
    result : LoopResult or None
        The last run's result.
    """

    simulator: Simulator
    design: LoweringSolution
    actuator: Actuator
    sensors: dict[str, Sensor] = field(default_factory=lambda: dict(SENSORS))
    seed: int | tuple = 0
    period_s: float = NMPC_PERIOD_S
    intervals: int = NMPC_INTERVALS
    max_iterations: int = NMPC_MAX_ITERATIONS
    tuning: dict[str, Sensor] | None = None
    faults: tuple[Fault, ...] = ()
    site: Parameters | None = None
    operating_range: OperatingRange = field(default_factory=OperatingRange)
    replan_budget: str = "wall_time"
    compiled_loop: bool | None = None
    fail_operational: bool = True

    def __post_init__(self) -> None:
        self._check()
        schedule = self.design.schedule
        self.planner = ShrinkingHorizonPlanner(MinimumTimeLowering(self.model_params, schedule.limits,
                                                                   intervals=self.intervals), self.max_iterations,
                                               self.period_s if self.replan_budget == "wall_time" else None)
        self.angle_schedule = AngleSchedule.from_solution(self.design)
        self.controller = NmpcController(self.design, self.planner, self.actuator, self.period_s,
                                         self.simulator.variant, schedule.params.transmission_ratio,
                                         self.fallback() if self.fail_operational else None, self.approach())
        self.result: LoopResult | None = None

    def fallback(self) -> AngleScheduleController:
        """The law a fail-operational NMPC hands over to: the angle law on the design's angle-indexed schedule.

        It has no damping loop and reads its table ahead by the drive's lag and the inclinometer's delay
        (`AutomationDrive.lag_s`); its tables are in its config (`angle_law_table_function`): one generated code for
        every design.

        Returns
        -------
        AngleScheduleController
            The law.
        """
        lag_s = self.actuator.time_constant_s + self.sensors["span_inclinometer"].delay_s
        return AngleScheduleController(self.angle_schedule, None, lag_s, SAMPLE_TIME_S, tables_in_config=True)

    def approach(self) -> LandingApproach:
        """The tracking law's approach to horizontal: the safety layer's horizontal, a gentle deceleration.

        The deceleration is the plans' or `APPROACH_DECEL_FRACTION` of the drive's own limit, whichever is gentler.

        Returns
        -------
        LandingApproach
            On the design bridge, its angle schedule's span turn per drum turn.
        """
        design = self.design.schedule.params
        decel = min(drum_limits(self.limits, design)[1],
                    APPROACH_DECEL_FRACTION * self.actuator.accel_limit_rad_s2(design))
        return LandingApproach(design.end_centroid_angle_rad, self.angle_schedule.span_per_drum_rad_rad, decel,
                               self.sensors["span_inclinometer"].delay_s)

    def _check(self) -> None:
        """Refuse bad parts before the planner is built, each named with what is allowed."""
        check_number("period_s", "s", self.period_s, 0.2, 1.0)
        check_flag("fail_operational", self.fail_operational)
        ticks = self.period_s / SAMPLE_TIME_S
        if abs(ticks - round(ticks)) > 1e-9:
            raise DesignError(f"period_s [s]: a whole number of {SAMPLE_TIME_S * 1e3:g} ms ticks in [0.2, 1], got "
                              f"{self.period_s!r}")
        if self.replan_budget not in REPLAN_BUDGETS:
            raise DesignError(f"replan_budget: one of {tuple(REPLAN_BUDGETS)}, got {self.replan_budget!r}")
        if self.compiled_loop is not None:
            check_flag("compiled_loop", self.compiled_loop)
        if not isinstance(self.design, LoweringSolution):
            raise DesignError(f"design: a LoweringSolution (MinimumTimeLowering(...).solve()), got "
                              f"{type(self.design).__name__}")
        read = INSTRUMENTS + _instruments_read(ANGLE_LAW_INSTRUMENTS if self.fail_operational else ())
        self.faults = check_loop_inputs(self.simulator, self.sensors, read, self.actuator,
                                        self.seed, self.faults, operating_range=self.operating_range)
        if self.tuning is not None:
            check_sensors(self.tuning, INSTRUMENTS, self.simulator.variant)
        if self.site is not None:
            _check_site(self.site, self.design.schedule.params)

    @property
    def model_params(self) -> Parameters:
        """The bridge the filter and the re-plans model: the design, on the surveyed site if one is given."""
        return self.design.schedule.params if self.site is None else self.site

    @property
    def limits(self) -> Limits:
        """The limits the design was made for (the bridge is verified against them)."""
        return self.design.schedule.limits

    @property
    def horizon_s(self) -> float:
        """How long a run is simulated [s]: the design's time and the tail (a slow bridge still lands).

        Fail-operational, the design's time at the slowest degraded mode's speed.
        """
        slowest = INCLINOMETER_LOST_SPEED_FRACTION if self.fail_operational else 1.0
        return float(self.design.schedule.duration_s) / slowest + AUTOMATION_TAIL_S

    @property
    def replans(self) -> list[Replan]:
        """The last run's re-plans."""
        return self.controller.state.replans

    @property
    def estimates(self) -> list[tuple[float, dict[str, float]]]:
        """The last run's (t_s, factors) at each re-plan."""
        return self.controller.state.estimates

    @property
    def log(self) -> list[FaultEvent]:
        """The last run's safety log (empty before a run)."""
        return [] if self.result is None else self.result.log

    def closed_loop(self) -> ClosedLoop:
        """The loop's parts: the bridge, instruments, filter, NMPC, safety layer, drive and runner.

        The safety layer latches the landing read ahead by the inclinometer's delay (the tracking law's approach
        keeps the drum slow enough there, `LandingApproach`), and stops at the design's
        ramp limit; fail-operational, its degraded modes' speed limits are fractions of the angle schedule's top
        speed (`AutomationDrive.safety`'s, without a damping loop: none without the load pin).

        Returns
        -------
        ClosedLoop
            Ready to `run`.
        """
        design = self.design.schedule.params
        sim_design = Simulator(self.model_params, self.simulator.variant)
        lead = self.sensors["span_inclinometer"].delay_s * self.angle_schedule.span_per_drum_rad_rad
        top = float(np.max(self.angle_schedule.drum_speed_rad_s))
        redundancy = RedundancyConfig.of_design(design, self.sensors, top, math.inf, INCLINOMETER_LOST_SPEED_FRACTION) \
            if self.fail_operational else None
        safety = safety_config(self.simulator, Simulator(design, self.simulator.variant), self.limits, self.sensors,
                               drum_limits(self.limits, design)[1], self.operating_range, lead, SAMPLE_TIME_S,
                               INSTRUMENTS + self.controller.instruments, redundancy)
        estimator = FilterInTheLoop(sim_design, self.actuator, self.sensors if self.tuning is None else self.tuning,
                                    design.transmission_ratio)
        return ClosedLoop(self.simulator, self.sensors, estimator, self.controller, safety, self.actuator, self.seed,
                          self.faults, SAMPLE_TIME_S, runner=CompiledRunner(self.compiled_loop),
                          engine_rpm_max=self.limits.engine_rpm_max)


def _check_site(site: Parameters, design: Parameters) -> None:
    """Refuse a surveyed site that is another bridge than the design: it may differ only in `SITE_FIELDS`."""
    if not isinstance(site, Parameters):
        raise DesignError(f"site: the design bridge's Parameters placed on the site, got {type(site).__name__}")
    changed = design.bridge_differences(site)
    if changed:
        raise DesignError(f"site: another bridge than the design's ({', '.join(changed)} differ); the surveyed site "
                          f"may differ from the design only in the site: {', '.join(SITE_FIELDS)}")

