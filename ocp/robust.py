"""One schedule for a site class: the robust minimum-time lowering, stopped on the measured span angle.

A drum-speed table on a time base cannot land every site: the cable's stretch at the start depends on the
wind, the slope and the ground, so each site needs its own payout (docs/site.md). The robust schedule is
therefore a *triggered* schedule, the sequence a PLC runs:

1. a drum-speed table on a time base (`TriggeredSchedule.t_s`, `drum_speed_rad_s`), the same on every
   site, that ends at a hold speed;
2. the drum held at that hold speed until the span's inclinometer reads `trigger_angle_rad` above
   horizontal (the centroid line, as the model's end condition);
3. the drum ramped down at `stop_deceleration_rad_s2` to rest, and held: the span lands.

The NLP (`RobustLowering`): the scenarios (one bridge on several sites) share the table's duration and drum
accelerations, the trigger angle and the ramp; each has its own states, creep duration, path constraints
and landing (within ROBUST_LANDING_RAD of horizontal, its residual sway within the limit). Three
collocation phases per scenario (table, creep, ramp) from `ocp.collocation.transcription_blocks`, put
together with `ocp.blocks`. Objective: the table's duration + the ramp + the longest creep.
"""
from __future__ import annotations

import dataclasses
import json
import math
import time
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np

from dynamics.drive import SpeedTable, engine_rpm_from_drum_speed
from dynamics.errors import InputError, keyboard_interrupts
from dynamics.model import DEFAULT_VARIANT, STATE_INDEX, STATE_NAMES, ModelVariant
from dynamics.parameters import SITE_FIELDS, Parameters
from dynamics.simulate import Event, Simulator, Trajectory
from dynamics.validated import is_number
from dynamics.wind import WindSeries

from .blocks import Block, BlockNlp
from .collocation import (IPOPT_OPTIONS, MinimumTimeProblem, graded_fractions, problem_numbers,
                          radau_coefficients, transcription_blocks, variable_layout)
from .evaluation import END_ANGLE_TOLERANCE_RAD, SWAY_WINDOW_S, ScheduleRun
from .feasibility import InfeasibleLimits, SolveFailed
from .limits import Limits
from .lowering import MinimumTimeLowering
from .run_check import VERIFY_TOLERANCE, Verification
from .schedule import (LOAD_TOLERANCE, MAX_DURATION_S, FollowableSchedule, RpmSchedule, ScheduleError,
                       check_stated_engine_rpm, ramp_breaches, read_json_object, row_name, table_breaches)

__all__ = ["ROBUST_LANDING_RAD", "CREEP_LIMIT_S", "TriggeredSchedule", "TriggeredRun", "run_triggered", "verify_triggered",
           "RobustLowering", "RobustSolution"]

#: How far from horizontal each scenario's span may land in the NLP [rad]: half the verification's
#: END_ANGLE_TOLERANCE_RAD, a margin for the re-simulation.
ROBUST_LANDING_RAD = 0.5 * END_ANGLE_TOLERANCE_RAD
#: The longest creep [s] a triggered schedule waits for its trigger angle before it stops the drum anyway
#: (a span that never gets there: a fault, not a lowering).
CREEP_LIMIT_S = 60.0
CREEP_INTERVALS = 8  # collocation intervals of each scenario's creep phase
RAMP_INTERVALS = 8  # ... and of the ramp to rest
_TRIGGER_SCALE_RAD = 1e-2  # IPOPT sees the trigger angle in these units
_CREEP_WEIGHT = 1e-2  # weight of the mean creep time in the objective: each site creeps no longer than needed
_RAMP_MIN_FRACTION = 0.02  # the ramp's deceleration is at least this fraction of the drum's largest


@dataclass(frozen=True)
class _SpanAbove:
    """The span's centroid line above an angle over horizontal: an event value (hashable, so cached)."""

    angle_rad: float

    def __call__(self, model) -> ca.SX:
        return model.end_function(model.x_sym, model.p_sym) - self.angle_rad


@dataclass(frozen=True)
class TriggeredSchedule(FollowableSchedule):
    """A drum-speed table that ends at a hold speed, a trigger on the span angle, and a ramp to rest.

    Parameters
    ----------
    t_s : ndarray
        Table times [s], from 0, increasing.
    drum_speed_rad_s : ndarray
        Drum speed [rad/s] at each time, linear between; from rest, the last (the hold speed) > 0.
    trigger_angle_rad : float
        The span's centroid line above horizontal [rad] at which the ramp to rest starts, in (0, 0.2].
    stop_deceleration_rad_s2 : float
        The ramp's drum deceleration [rad/s²], > 0.
    params : Parameters
        The bridge it was designed for (the engine rpm through its transmission ratio).
    limits : Limits
        The limits it was designed for.
    variant : ModelVariant
        The model variant it was designed on.

    Raises
    ------
    InputError
        If the table does not start at rest and end turning, or the trigger or the deceleration is out of range.
    """

    t_s: np.ndarray
    drum_speed_rad_s: np.ndarray
    trigger_angle_rad: float
    stop_deceleration_rad_s2: float
    params: Parameters
    limits: Limits
    variant: ModelVariant = DEFAULT_VARIANT

    def __post_init__(self) -> None:
        table = SpeedTable(self.t_s, self.drum_speed_rad_s)  # finite, from 0, increasing
        if not self.drum_speed_rad_s[-1] > 0.0 or abs(self.drum_speed_rad_s[0]) > 1e-9:
            raise InputError(f"drum_speed_rad_s [rad/s]: the table starts at rest and ends at a hold speed > 0, "
                             f"got {self.drum_speed_rad_s[0]:.3g} ... {self.drum_speed_rad_s[-1]:.3g}")
        if not (is_number(self.trigger_angle_rad) and 0.0 < self.trigger_angle_rad <= 0.2):
            raise InputError(f"trigger_angle_rad [rad], allowed (0, 0.2]: got {self.trigger_angle_rad!r}")
        if not (is_number(self.stop_deceleration_rad_s2) and 0.0 < self.stop_deceleration_rad_s2 < math.inf):
            raise InputError(f"stop_deceleration_rad_s2 [rad/s²], allowed (0, inf): got "
                             f"{self.stop_deceleration_rad_s2!r}")
        object.__setattr__(self, "t_s", table.t_s)
        object.__setattr__(self, "drum_speed_rad_s", table.drum_speed_rad_s)

    @property
    def hold_speed_rad_s(self) -> float:
        """The drum speed [rad/s] held from the table's end to the trigger."""
        return float(self.drum_speed_rad_s[-1])

    @property
    def ramp_duration_s(self) -> float:
        """How long [s] the ramp from the hold speed to rest takes."""
        return self.hold_speed_rad_s / self.stop_deceleration_rad_s2

    @property
    def trigger(self) -> Event:
        """The terminal event that starts the ramp: the span's centroid line down to the trigger angle."""
        return Event("brake_trigger", _SpanAbove(float(self.trigger_angle_rad)))

    def with_stop_at(self, trigger_time_s: float) -> RpmSchedule:
        """The drum speed as a stopping schedule when the trigger comes at trigger_time_s (≥ the table's end).

        Parameters
        ----------
        trigger_time_s : float
            When the span reached the trigger angle [s].

        Returns
        -------
        RpmSchedule
            The table, the creep to trigger_time_s and the ramp to rest (for the engine's limits, and plots).
        """
        t, v = list(self.t_s), list(self.drum_speed_rad_s)
        if trigger_time_s > t[-1] + 1e-9:
            t.append(trigger_time_s)
            v.append(self.hold_speed_rad_s)
        t.append(max(trigger_time_s, self.t_s[-1]) + self.ramp_duration_s)
        v.append(0.0)
        return RpmSchedule(np.array(t), np.array(v), self.params, self.limits, (), self.variant)

    def limit_breaches(self, tolerance: float = LOAD_TOLERANCE) -> list[str]:
        """Every way the schedule breaks what a drive may follow, with its row (or the ramp) and the limit.

        Breaches: a table row past MAX_DURATION_S, or the table and its ramp to rest lasting longer; the table's
        drum turning backwards, its engine above engine_rpm_max or ramping above engine_rpm_rate_max
        (`ocp.schedule.table_breaches`); the ramp to rest steeper than engine_rpm_rate_max (each beyond
        `tolerance`).

        Parameters
        ----------
        tolerance : float
            Relative tolerance [-] on the rpm and ramp limits.

        Returns
        -------
        list of str
            One message per breach ("row k: ...", "the ramp to rest ..."); empty if the schedule is followable.
        """
        ramp = (f"the ramp to rest (stop_deceleration_rad_s2 {self.stop_deceleration_rad_s2:.6g} rad/s², "
                f"{self.ramp_duration_s:.6g} s from the hold speed)")
        late = self.t_s > MAX_DURATION_S
        breaches = [f"{row_name(int(np.argmax(late)))}: t_s {self.t_s[np.argmax(late)]:.6g} s, longer than "
                    f"{MAX_DURATION_S:g} s"] if np.any(late) else []
        if not late[-1] and self.t_s[-1] + self.ramp_duration_s > MAX_DURATION_S:
            breaches.append(f"{ramp}: the table and its ramp last {self.t_s[-1] + self.ramp_duration_s:.6g} s, "
                            f"longer than {MAX_DURATION_S:g} s")
        ramp_rpm_s = engine_rpm_from_drum_speed(np.array([self.stop_deceleration_rad_s2]), self.params)
        return breaches + table_breaches(self.t_s, self.drum_speed_rad_s, self.params, self.limits, tolerance) + \
            ramp_breaches(ramp_rpm_s, self.limits.engine_rpm_rate_max, tolerance, lambda _: ramp)

    @property
    def engine_rpm(self) -> np.ndarray:
        """Engine speed [rpm] at each row of the table, through the design bridge's transmission ratio."""
        return engine_rpm_from_drum_speed(self.drum_speed_rad_s, self.params)

    def to_dict(self) -> dict:
        """The schedule as a PLC would load it: the table, the trigger, the ramp (JSON-able, SI units)."""
        return {"t_s": self.t_s.tolist(), "drum_speed_rad_s": self.drum_speed_rad_s.tolist(),
                "engine_rpm": self.engine_rpm.tolist(),
                "hold_speed_rad_s": self.hold_speed_rad_s, "trigger_angle_rad": float(self.trigger_angle_rad),
                "stop_deceleration_rad_s2": float(self.stop_deceleration_rad_s2),
                "ramp_duration_s": self.ramp_duration_s}

    def to_json(self, path: str | Path, **fields) -> None:
        """Write the schedule with the bridge, limits and model it was designed for, as JSON (`from_json` loads it).

        Parameters
        ----------
        path : str or Path
            The file written.
        **fields
            JSON-able entries written before the schedule's (what the file is, its operating range, ...); they
            may not reuse the schedule's own keys.
        """
        own = {**self.to_dict(), "parameters": self.params.to_dict(), "limits": self.limits.to_dict(),
               "model": self.variant.as_dict()}
        clash = sorted(set(fields) & set(own))
        if clash:
            raise InputError(f"fields: {clash} are the schedule's own keys")
        Path(path).write_text(json.dumps({**fields, **own}, indent=1, allow_nan=False) + "\n")

    @classmethod
    def from_json(cls, path: str | Path) -> "TriggeredSchedule":
        """Load a schedule written by `to_json`, checked as a drive must follow it.

        Parameters
        ----------
        path : str or Path
            The JSON file.

        Returns
        -------
        TriggeredSchedule
            The schedule. A malformed file, an engine_rpm, hold_speed_rad_s or ramp_duration_s that disagrees with
            drum_speed_rad_s and stop_deceleration_rad_s2 (the source of truth), or a schedule no drive should follow
            (`check_followable`) raises ScheduleError naming the file and the row or field.
        """
        data = read_json_object(path, "a triggered schedule", "give a robust_schedule.json as the envelope study "
                                "writes it")
        try:
            schedule = cls(np.array(data["t_s"], dtype=float), np.array(data["drum_speed_rad_s"], dtype=float),
                           float(data["trigger_angle_rad"]), float(data["stop_deceleration_rad_s2"]),
                           Parameters.defaults().replace(**data["parameters"]), Limits().replace(**data["limits"]),
                           ModelVariant.from_dict(data["model"]))
            stated = {name: np.array(data[name], dtype=float)
                      for name in ("engine_rpm", "hold_speed_rad_s", "ramp_duration_s")}
        except (KeyError, TypeError, ValueError, InputError) as exc:
            raise ScheduleError(f"{path}: not a triggered schedule written by TriggeredSchedule.to_json "
                                f"({type(exc).__name__}: {exc})") from exc
        # drum_speed_rad_s and stop_deceleration_rad_s2 are the source of truth; the derived entries must agree
        check_stated_engine_rpm(str(path), schedule.engine_rpm, stated["engine_rpm"], schedule.limits.engine_rpm_max)
        for name, derived, truth in (("hold_speed_rad_s", schedule.hold_speed_rad_s, "drum_speed_rad_s's last row"),
                                     ("ramp_duration_s", schedule.ramp_duration_s,
                                      "hold_speed_rad_s / stop_deceleration_rad_s2")):
            if not stated[name].shape == () or not abs(float(stated[name]) - derived) <= LOAD_TOLERANCE * abs(derived):
                raise ScheduleError(f"{path}: {name} {data[name]!r} disagrees with {truth} (which gives {derived:.9g}); "
                                    "drum_speed_rad_s and stop_deceleration_rad_s2 are the source of truth: correct or "
                                    "drop the edit")
        return schedule.check_followable(str(path))


@dataclass(frozen=True)
class TriggeredRun:
    """A triggered schedule simulated on one bridge: the run, when the trigger came, and its schedule.

    Parameters
    ----------
    run : ScheduleRun
        The whole run (table, creep, ramp, hold), its stop and window.
    trigger_time_s : float or None
        When the span reached the trigger angle [s]; None: not within CREEP_LIMIT_S of the creep (the drum
        is then stopped by the ramp anyway).
    stop_time_s : float
        When the ramp brought the drum to rest [s].
    followed : RpmSchedule
        The drum speed the run followed, as a schedule.
    """

    run: ScheduleRun
    trigger_time_s: float | None
    stop_time_s: float
    followed: RpmSchedule


def _joined(first: Trajectory, second: Trajectory, t0: float) -> Trajectory:
    """Two runs end to end: the second started at t0 from the first's last state."""
    return dataclasses.replace(
        first, t_s=np.concatenate([first.t_s, second.t_s[1:] + t0]),
        states=np.vstack([first.states, second.states[1:]]),
        drum_acceleration_rad_s2=np.concatenate([first.drum_acceleration_rad_s2, second.drum_acceleration_rad_s2[1:]]),
        outputs={k: np.concatenate([v, second.outputs[k][1:]]) for k, v in first.outputs.items()}, ended_by=None)


def run_triggered(simulator: Simulator, schedule: TriggeredSchedule, initial_state: np.ndarray | None = None,
                  wind: WindSeries | None = None) -> TriggeredRun:
    """Simulate a triggered schedule: the table, the creep until the trigger angle, the ramp, SWAY_WINDOW_S held.

    Parameters
    ----------
    simulator : Simulator
        The bridge's simulator.
    schedule : TriggeredSchedule
        The schedule.
    initial_state : ndarray or None
        The state at t = 0 (`STATE_NAMES`); None: the static start.
    wind : WindSeries or None
        A changing wind (`Simulator.run`); None: the parameters' steady wind.

    Returns
    -------
    TriggeredRun
        The run and its figures.
    """
    table = SpeedTable(schedule.t_s, schedule.drum_speed_rad_s)  # held at the hold speed after its end
    approach = simulator.run(table, t_max_s=float(schedule.t_s[-1]) + CREEP_LIMIT_S, initial_state=initial_state,
                             events=(schedule.trigger,), wind=wind)
    t_trigger = float(approach.t_s[-1])
    ramp = SpeedTable(np.array([0.0, schedule.ramp_duration_s]), np.array([float(approach.drum_speed_rad_s[-1]), 0.0]))
    rest = simulator.run(ramp, t_max_s=schedule.ramp_duration_s + SWAY_WINDOW_S, initial_state=approach.states[-1],
                         events=(), wind=None if wind is None else wind.after(t_trigger))
    run = ScheduleRun.of(_joined(approach, rest, t_trigger))
    fired = approach.ended_by == schedule.trigger.name
    return TriggeredRun(run, t_trigger if fired else None, t_trigger + schedule.ramp_duration_s,
                        schedule.with_stop_at(t_trigger))


def verify_triggered(lowering: MinimumTimeLowering, schedule: TriggeredSchedule, wind: WindSeries | None = None,
                     initial_state: np.ndarray | None = None) -> tuple[TriggeredRun, Verification]:
    """Re-simulate a triggered schedule on a problem's bridge (its tight-tolerance simulator) and check it.

    Parameters
    ----------
    lowering : MinimumTimeLowering
        The bridge on its site, and the limits.
    schedule : TriggeredSchedule
        The schedule.
    wind : WindSeries or None
        A changing wind; None: the site's steady wind.
    initial_state : ndarray or None
        The state at t = 0 (the drum at rest); None: the problem's static start.

    Returns
    -------
    tuple of TriggeredRun and Verification
        The run, and every constraint's report on it (`MinimumTimeLowering.verify_run`).
    """
    start = lowering.x0 if initial_state is None else initial_state
    triggered = run_triggered(lowering.simulator, schedule, start, wind=wind)
    return triggered, lowering.verify_run(triggered.run, triggered.stop_time_s,
                                          triggered.followed.limit_breaches(VERIFY_TOLERANCE))


@dataclass
class RobustSolution:
    """The robust schedule, IPOPT's figures, and each scenario's re-simulation with it.

    Parameters
    ----------
    schedule : TriggeredSchedule
        The one schedule for every scenario.
    runs : dict of str to TriggeredRun
        Each scenario's tight-tolerance re-simulation, by name.
    verifications : dict of str to Verification
        Each scenario's constraint reports on its run.
    objective_s : float
        The NLP's table + ramp + longest creep [s].
    iterations : int
        IPOPT iterations.
    solve_time_s : float
        Wall time of IPOPT [s].
    build_time_s : float
        Wall time of building the NLP [s].
    """

    schedule: TriggeredSchedule
    runs: dict[str, TriggeredRun]
    verifications: dict[str, Verification]
    objective_s: float
    iterations: int
    solve_time_s: float
    build_time_s: float

    @property
    def passed(self) -> bool:
        """Every scenario's re-simulation lands and meets every limit."""
        return all(v.passed for v in self.verifications.values())

    @property
    def lowering_times_s(self) -> dict[str, float]:
        """Each scenario's lowering time [s]: the drum's stop with the span landed (inf if it did not)."""
        return {name: v.lowering_time_s for name, v in self.verifications.items()}


class RobustLowering:
    """The minimum-time triggered schedule that lowers every scenario's bridge within every limit.

    Parameters
    ----------
    scenarios : dict of str to Parameters
        The scenarios by name: one bridge on several sites (they may differ only in `SITE_FIELDS`).
    limits : Limits
        The limits, the same for every scenario.
    intervals : int
        Collocation intervals of the table, ≥ 10.
    degree : int
        Radau points per interval, 1-9.
    variant : ModelVariant
        The model variant.

    Raises
    ------
    InputError
        If there is no scenario, or two scenarios are different bridges.
    """

    def __init__(self, scenarios: dict[str, Parameters], limits: Limits = Limits(), *, intervals: int = 80,
                 degree: int = 3, variant: ModelVariant = DEFAULT_VARIANT) -> None:
        if not isinstance(scenarios, dict) or not scenarios:
            raise InputError("scenarios: a non-empty dict {name: Parameters}")
        first = next(iter(scenarios.values()))
        for name, params in scenarios.items():
            changed = first.bridge_differences(params)
            if changed:
                raise InputError(f"scenarios: {name!r} is another bridge ({', '.join(changed)} differ); scenarios "
                                 f"may differ only in the site: {', '.join(SITE_FIELDS)}")
        self.lowerings = {name: MinimumTimeLowering(params, limits, intervals=intervals, degree=degree,
                                                    variant=variant) for name, params in scenarios.items()}
        self.limits, self.variant, self.degree = limits, variant, degree
        self.fractions = (graded_fractions(intervals), np.full(CREEP_INTERVALS, 1.0 / CREEP_INTERVALS),
                          np.full(RAMP_INTERVALS, 1.0 / RAMP_INTERVALS))

    def problems(self) -> dict[str, MinimumTimeProblem]:
        """Each scenario's problem with its landing relaxed: ±ROBUST_LANDING_RAD, the span's rate free.

        Returns
        -------
        dict of str to MinimumTimeProblem
            By scenario name (the terminal vector: end angle, drum speed, span rate, residual sway).
        """
        problems = {}
        for name, lowering in self.lowerings.items():
            problem = lowering.problem()
            lower = np.array(problem.terminal_lower, dtype=float)
            upper = np.array(problem.terminal_upper, dtype=float)
            lower[0], upper[0] = -ROBUST_LANDING_RAD, ROBUST_LANDING_RAD
            lower[2], upper[2] = -np.inf, np.inf  # the ramp is fixed: the sway limit keeps the span still
            problems[name] = dataclasses.replace(problem, terminal_lower=lower, terminal_upper=upper)
        return problems

    def solve(self, guess: TriggeredSchedule | None = None, max_iterations: int | None = None) -> RobustSolution:
        """Solve from a schedule simulated on every scenario, then re-simulate every scenario.

        Parameters
        ----------
        guess : TriggeredSchedule or None
            The schedule to start from (e.g. the robust schedule of fewer scenarios); None: a trapezoid to a
            creep speed, a ramp at half the drum's largest deceleration.
        max_iterations : int or None
            IPOPT's iteration cap; None: `IPOPT_OPTIONS`'.

        Returns
        -------
        RobustSolution
            The schedule and every scenario's verification.

        Raises
        ------
        InfeasibleLimits
            If a scenario's start or end alone breaks a limit (the scenario is named).
        SolveFailed
            If IPOPT does not converge.
        """
        for name, lowering in self.lowerings.items():
            issues = lowering.precheck()
            if issues:
                raise InfeasibleLimits([dataclasses.replace(i, reason=f"scenario {name!r}: {i.reason}")
                                        for i in issues])
        problems = list(self.problems().values())
        t_build = time.perf_counter()
        nlp = _RobustNlp(problems, self.fractions, self.degree, max_iterations)
        build_time = time.perf_counter() - t_build
        start = self._guess_schedule() if guess is None else guess
        w0 = nlp.guess(problems, [_guess_runs(lowering, start) for lowering in self.lowerings.values()])
        t0 = time.perf_counter()
        w, stats, objective = nlp.solve(w0, problems)
        solve_time = time.perf_counter() - t0
        if not stats["success"]:
            raise SolveFailed([], str(stats["return_status"]))
        first = next(iter(self.lowerings.values()))
        t_nodes, speed, trigger, deceleration = nlp.schedule_numbers(w, problems[0])
        schedule = TriggeredSchedule(t_nodes, np.clip(speed, 0.0, None), trigger, deceleration, first.params,
                                     self.limits, self.variant)
        checked = {name: verify_triggered(lowering, schedule) for name, lowering in self.lowerings.items()}
        return RobustSolution(schedule, {name: c[0] for name, c in checked.items()},
                              {name: c[1] for name, c in checked.items()}, objective, int(stats["iter_count"]),
                              solve_time, build_time)

    def _guess_schedule(self) -> TriggeredSchedule:
        """A trapezoid to a quarter of the top drum speed, a ramp at half the largest deceleration, and the
        trigger where the first scenario's span lands with it; its table ends where the earliest-landing
        scenario still has 0.3 rad of drum to creep."""
        lowerings = list(self.lowerings.values())
        first = lowerings[0]
        v_top, a_max = first.drum_speed_max, first.drum_accel_max
        creep, decel = 0.25 * v_top, 0.5 * a_max
        drum = STATE_INDEX["drum_angle_rad"]
        shortest = min(low.x_end[drum] - low.x0[drum] for low in lowerings)
        ramp_travel = creep ** 2 / (2 * decel)
        table_travel = shortest - ramp_travel - 0.3
        t_up, t_down = v_top / a_max, (v_top - creep) / a_max
        cruise = (table_travel - v_top ** 2 / (2 * a_max) - (v_top ** 2 - creep ** 2) / (2 * a_max)) / v_top
        t = np.cumsum([0.0, t_up, max(cruise, 0.1), t_down])
        approach = first.simulator.run(SpeedTable(t, np.array([0.0, v_top, v_top, creep])), t_max_s=t[-1] + 200.0,
                                       initial_state=first.x0)
        at_trigger = approach["drum_angle_rad"][-1] - ramp_travel
        trigger = float(np.interp(at_trigger, approach["drum_angle_rad"],
                                  approach["centroid_angle_rad"] - first.params.end_centroid_angle_rad))
        return TriggeredSchedule(t, np.array([0.0, v_top, v_top, creep]), min(max(trigger, 1e-3), 0.2), decel,
                                 first.params, self.limits, self.variant)


def _guess_runs(lowering: MinimumTimeLowering, schedule: TriggeredSchedule) -> tuple:
    """A scenario's guess: its simulated run of the guess schedule, the phases' start times and the schedule."""
    triggered = run_triggered(lowering.simulator, schedule, lowering.x0)
    t_trigger = max(triggered.stop_time_s - schedule.ramp_duration_s, float(schedule.t_s[-1]))
    return triggered.run.trajectory, (0.0, float(schedule.t_s[-1]), t_trigger, t_trigger + schedule.ramp_duration_s), \
        schedule


class _RobustNlp:
    """The scenarios' NLP on shared variables [T, table controls, ramp T, creep control, ramp control,
    trigger angle, longest creep], then per scenario its three phases' states and its creep duration."""

    def __init__(self, problems: list[MinimumTimeProblem], fractions: tuple, degree: int,
                 max_iterations: int | None) -> None:
        nx, nu, d = problems[0].x0.size, problems[0].u_scale.size, degree
        self.nx, self.nu, self.d, self.fractions = nx, nu, d, fractions
        self.tau, C = radau_coefficients(degree)
        counter = [0]

        def new(*shape: int) -> np.ndarray:
            n = int(np.prod(shape))
            counter[0] += n
            return np.arange(counter[0] - n, counter[0]).reshape(shape)

        N1 = fractions[0].size
        self.table_time, self.table_controls = new(1)[0], new(N1, nu)
        self.ramp_time, self.creep_control, self.ramp_control = new(1)[0], new(1)[0], new(1)[0]
        self.trigger, self.longest_creep = new(1)[0], new(1)[0]
        n_P = problems[0].parameters.size + nx + nu
        P = ca.MX.sym("P", n_P * len(problems))
        self.maps, blocks, lbg, ubg, row = [], [], [], [], 0
        phase_ends, creep_times = [], []
        for s, problem in enumerate(problems):
            Ps = P[s * n_P:(s + 1) * n_P]
            scenario = []
            previous_end = None
            for k, frac in enumerate(fractions):
                N = frac.size
                node = np.vstack([new(1, nx) if previous_end is None else previous_end[None, :], new(N, nx)])
                point = new(N * d, nx)
                if k == 0:
                    T, control = self.table_time, self.table_controls
                elif k == 1:
                    T, control = new(1)[0], np.full((N, nu), self.creep_control)
                    creep_times.append(T)
                else:
                    T, control = self.ramp_time, np.full((N, nu), self.ramp_control)
                single = variable_layout(nx, nu, N, d)
                where = np.empty(1 + nx * (N + 1) + nx * d * N + nu * N, dtype=int)
                where[0] = T
                for s_idx, g_idx in zip(single, (node, point, control)):
                    where[s_idx] = g_idx
                numbers = problem_numbers(problem, N, d)
                keep = numbers.lbg.size - (problem.terminal.size1_out(0) if k < 2 else 0)
                wanted = {"interval", "continuity", "path"} | ({"terminal"} if k == 2 else set()) \
                    | ({"final_time"} if s == 0 and k != 1 else set()) | ({"smoothing"} if s == 0 and k == 0 else set())
                for block in transcription_blocks(problem, C, frac, Ps, single):
                    if block.fn.name() in wanted:
                        blocks.append(dataclasses.replace(
                            block, variables=where[block.variables],
                            rows=None if block.rows is None else block.rows + row))
                lbg.append(numbers.lbg[:keep])
                ubg.append(numbers.ubg[:keep])
                row += keep
                scenario.append((where, numbers, k))
                previous_end = node[-1]
                if k == 1:
                    phase_ends.append(node[-1])
            self.maps.append(scenario)
        self.n_w = counter[0]
        S = len(problems)
        # the ramp starts where each scenario's span reaches the one trigger angle
        xs, ps, zt = ca.SX.sym("xs", nx), ca.SX.sym("p", problems[0].parameters.size), ca.SX.sym("z", nx + 1)
        angle = problems[0].terminal(zt[:nx] * xs, ps)[0]
        trigger = ca.Function("trigger", [zt, ps, xs], [angle / _TRIGGER_SCALE_RAD - zt[nx]])
        n_p = problems[0].parameters.size
        P_model = ca.horzcat(*[P[s * n_P:s * n_P + n_p] for s in range(S)])
        P_scale = ca.horzcat(*[P[s * n_P + n_p:s * n_P + n_p + nx] for s in range(S)])
        blocks.append(Block(trigger, np.hstack([np.array(phase_ends), np.full((S, 1), self.trigger)]),
                            (P_model, P_scale), row + np.arange(S)[:, None]))
        lbg.append(np.zeros(S)); ubg.append(np.zeros(S)); row += S
        # the longest creep, as an epigraph: longest - creep_s ≥ 0
        pair = ca.SX.sym("pair", 2)
        blocks.append(Block(ca.Function("epigraph", [pair], [pair[0] - pair[1]]),
                            np.column_stack([np.full(S, self.longest_creep), creep_times]), (),
                            row + np.arange(S)[:, None]))
        lbg.append(np.zeros(S)); ubg.append(np.full(S, np.inf)); row += S
        one = ca.SX.sym("one")
        blocks.append(Block(ca.Function("longest_creep", [one], [one]), np.array([[self.longest_creep]])))
        blocks.append(Block(ca.Function("creep", [one], [_CREEP_WEIGHT / S * one]), np.array(creep_times)[:, None]))
        self.creep_times = np.array(creep_times)
        self.lbg, self.ubg = np.concatenate(lbg), np.concatenate(ubg)
        w = ca.MX.sym("w", self.n_w)
        block_nlp = BlockNlp(w, P, blocks)
        options = dict(IPOPT_OPTIONS)
        if max_iterations is not None:
            options["max_iter"] = min(options["max_iter"], int(max_iterations))
        self.solver = ca.nlpsol("robust_min_time", "ipopt", {"x": w, "p": P, "f": block_nlp.f, "g": block_nlp.g},
                                {"print_time": False, "ipopt": options, **block_nlp.solver_options})

    def bounds(self, problems: list[MinimumTimeProblem]) -> tuple[np.ndarray, np.ndarray]:
        """Scaled variable bounds: each phase's from its problem (the tightest where shared), then the shared."""
        lbx, ubx = np.full(self.n_w, -np.inf), np.full(self.n_w, np.inf)
        for problem, scenario in zip(problems, self.maps):
            for where, numbers, k in scenario:
                lo, hi = numbers.lbx.copy(), numbers.ubx.copy()
                lo[0], hi[0] = -np.inf, np.inf  # the phases' durations are bounded below
                if k > 0:  # a later phase starts at the previous one's end, not at x0
                    lo[1:1 + self.nx], hi[1:1 + self.nx] = -np.inf, np.inf
                lbx[where] = np.maximum(lbx[where], lo)
                ubx[where] = np.minimum(ubx[where], hi)
        u_max = np.max([-p.u_lower[0] / p.u_scale[0] for p in problems])
        lbx[self.table_time] = min(p.time_bounds_s[0] for p in problems) * 0.5
        ubx[self.table_time] = max(p.time_bounds_s[1] for p in problems)
        lbx[self.creep_times], ubx[self.creep_times] = 0.0, CREEP_LIMIT_S
        lbx[self.ramp_time], ubx[self.ramp_time] = 1e-2, CREEP_LIMIT_S
        lbx[self.creep_control] = ubx[self.creep_control] = 0.0
        lbx[self.ramp_control], ubx[self.ramp_control] = -u_max, -_RAMP_MIN_FRACTION * u_max
        lbx[self.trigger], ubx[self.trigger] = 0.0, 0.2 / _TRIGGER_SCALE_RAD
        lbx[self.longest_creep], ubx[self.longest_creep] = 0.0, CREEP_LIMIT_S
        return lbx, ubx

    def guess(self, problems: list[MinimumTimeProblem], runs: list[tuple]) -> np.ndarray:
        """Every variable from each scenario's simulated run of the guess schedule (scaled)."""
        w = np.zeros(self.n_w)
        for problem, scenario, (trajectory, starts, schedule) in zip(problems, self.maps, runs):
            for (where, _, k), frac, t0, t1 in zip(scenario, self.fractions, starts[:-1], starts[1:]):
                T = t1 - t0
                t_nodes = t0 + T * np.concatenate([[0.0], np.cumsum(frac)])
                t_points = (t_nodes[:-1, None] + T * frac[:, None] * self.tau[None, :]).ravel()
                N = frac.size
                sample = lambda t: np.column_stack([np.interp(t, trajectory.t_s, trajectory[n]) for n in STATE_NAMES])
                if k == 0:  # the table's speed is linear on each interval of its own mesh
                    accel = np.diff(np.interp(t_nodes, schedule.t_s, schedule.drum_speed_rad_s)) / np.diff(t_nodes)
                else:
                    accel = np.full(N, 0.0 if k == 1 else -schedule.stop_deceleration_rad_s2)
                single = np.concatenate([[T], (sample(t_nodes) / problem.x_scale).ravel(),
                                         (sample(t_points) / problem.x_scale).ravel(),
                                         (accel[:, None] / problem.u_scale).ravel()])
                w[where] = single
        w[self.trigger] = schedule.trigger_angle_rad / _TRIGGER_SCALE_RAD
        w[self.longest_creep] = float(np.max(w[self.creep_times]))
        w[self.creep_control] = 0.0
        return w

    def solve(self, guess: np.ndarray, problems: list[MinimumTimeProblem]) -> tuple[np.ndarray, dict, float]:
        """IPOPT from the guess: the variables found, IPOPT's stats and the objective [s]."""
        lbx, ubx = self.bounds(problems)
        p = np.concatenate([problem_numbers(pr, 1, self.d).p for pr in problems])
        with keyboard_interrupts():
            result = self.solver(x0=np.clip(guess, lbx, ubx), p=p, lbx=lbx, ubx=ubx, lbg=self.lbg, ubg=self.ubg)
        return np.array(result["x"]).ravel(), self.solver.stats(), float(result["f"])

    def schedule_numbers(self, w: np.ndarray, problem: MinimumTimeProblem) -> tuple:
        """The table's times [s] and drum speeds [rad/s], the trigger angle [rad] and the ramp's deceleration."""
        where, _, _ = self.maps[0][0]
        N = self.fractions[0].size
        nodes = w[where[1:1 + self.nx * (N + 1)]].reshape(N + 1, self.nx) * problem.x_scale
        T = float(w[self.table_time])
        t_nodes = T * np.concatenate([[0.0], np.cumsum(self.fractions[0])])
        return (t_nodes, nodes[:, STATE_INDEX["drum_speed_rad_s"]], float(w[self.trigger]) * _TRIGGER_SCALE_RAD,
                -float(w[self.ramp_control]) * float(problem.u_scale[0]))
