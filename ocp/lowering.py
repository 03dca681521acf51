"""The minimum-time lowering: the span from omega0 to horizontal, drum stopped, span at rest.

Model: the consistent, unilateral cable by default. Decision: the drum acceleration, piecewise
constant (so drum speed and engine rpm are piecewise linear: exactly an RpmSchedule). Every
solution is re-simulated with the tight-tolerance integrator and checked on its fine grid; the
mesh is refined where the check fails.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from dynamics.drive import SpeedTable
from dynamics.equilibrium import end_state
from dynamics.parameters import DEFAULT, Parameters
from dynamics.simulate import TIGHT, Simulator, Trajectory

from .collocation import CollocationSolution, MinimumTimeProblem, RadauTranscription, graded_fractions
from .constraints import (NamedConstraint, brake_tension_limit_N, drum_limits, largest_static_load_torque_Nm,
                          path_constraints, residual_sway_rad)
from .feasibility import Diagnosis, InfeasibleLimits, SolveFailed, diagnose_failure, precheck
from .limits import Limits
from .schedule import RpmSchedule

SWITCHABLE = ("tension", "slack", "overload", "braking", "residual_sway")
SCALING_LIMITS = Limits(engine_rpm_max=2100.0, engine_rpm_rate_max=500.0)  # fixed variable scales for IPOPT
_TRANSCRIPTIONS: dict[tuple, RadauTranscription] = {}
VERIFY_TOLERANCE = 0.01  # re-simulated constraints must hold within 1 % of their limit
END_ANGLE_TOLERANCE_RAD = 1e-3  # the re-simulated span must be horizontal within this when the drum stops
SWAY_WINDOW_S = 6.0  # the re-simulation runs on this long with the drum held, to measure the residual sway


@dataclass
class Verification:
    """The re-simulation of a schedule and each constraint's worst value on its fine grid."""

    trajectory: Trajectory
    lowering_time_s: float
    worst: dict[str, dict]  # name -> {worst_value, limit, relative_violation, margin_min}
    residual_sway_rad: float
    engine_problems: list[str]

    @property
    def passed(self) -> bool:
        return not self.engine_problems and all(w["relative_violation"] <= VERIFY_TOLERANCE for w in self.worst.values())

    @property
    def max_relative_violation(self) -> float:
        return max((w["relative_violation"] for w in self.worst.values()), default=0.0)


@dataclass
class LoweringSolution:
    """An optimal schedule, its collocation solution and its verification (whose figures are reported)."""

    collocation: CollocationSolution
    schedule: RpmSchedule
    verification: Verification
    kinematic_bound_s: float
    refinements: int
    solve_time_s: float
    iterations: int
    history: list[dict] = field(default_factory=list)

    @property
    def lowering_time_s(self) -> float:
        return self.verification.lowering_time_s


class MinimumTimeLowering:
    """The problem for one parameter set and one set of limits; meshes and their NLPs are cached."""

    def __init__(self, params: Parameters = DEFAULT, limits: Limits = Limits(), *, disabled: tuple[str, ...] = (),
                 intervals: int = 150, degree: int = 3, cable: str = "consistent", unilateral: bool = True) -> None:
        unknown = sorted(set(disabled) - set(SWITCHABLE))
        if unknown:
            raise ValueError(f"unknown constraint(s) {unknown}; switchable: {list(SWITCHABLE)}")
        if intervals < 10:
            raise ValueError(f"intervals must be ≥ 10, got {intervals}")
        self.params, self.limits, self.disabled = params, limits, tuple(sorted(disabled))
        self.intervals, self.degree = intervals, degree
        self.simulator = Simulator(params, cable, unilateral=unilateral, tolerances=TIGHT)
        # the same model without the end event, to re-simulate past the stop
        self.free_simulator = Simulator(params.replace(end_centroid_angle_rad=-0.5), cable, unilateral=unilateral,
                                        tolerances=TIGHT)
        self.model = self.simulator.model
        self.p_vec = self.simulator.start.parameter_vector
        self.x0 = self.simulator.start.state.copy()
        self.x0[9] = 0.0  # the drum starts at rest
        self.x_end = end_state(self.model, self.simulator.start)
        self.payout_m = params.R_t * (self.x_end[8] - self.x0[8])
        self.drum_speed_max, self.drum_accel_max = drum_limits(limits, params)
        self.static_load_torque_Nm = largest_static_load_torque_Nm(self.model, params, self.p_vec, self.x0, self.x_end)
        all_constraints = path_constraints(self.model, params, self.p_vec, limits, self.static_load_torque_Nm)
        self.constraints: dict[str, NamedConstraint] = {
            n: c for n, c in all_constraints.items() if n not in self.disabled}
        self.residual_sway = residual_sway_rad(self.model, params, self.p_vec)
        self.variant = {"cable": cable, "unilateral": unilateral}

    # --- what can be known before solving ---
    @property
    def brake_tension_limit_N(self) -> float:
        return brake_tension_limit_N(self.limits, self.static_load_torque_Nm, self.params)

    def kinematic_bound_s(self) -> float:
        """Trapezoid bound: the payout at full drum speed plus the ramp time the rate limit forces."""
        v, a = self.params.R_t * self.drum_speed_max, self.params.R_t * self.drum_accel_max
        if self.payout_m >= v * v / a:
            return self.payout_m / v + v / a
        return 2.0 * math.sqrt(self.payout_m / a)

    def precheck(self) -> list[Diagnosis]:
        """Limits that no schedule can meet, found before solving."""
        return precheck(self)

    # --- the NLP ---
    def problem(self) -> MinimumTimeProblem:
        nx = self.x0.size
        x, u = self.model.x_sym, self.model.u_sym
        f = ca.Function("f", [x, u], [self.model.ode(x, u, self.p_vec)])
        # scales depend on the parameters only, so that one NLP serves every set of limits
        speed_scale, accel_scale = drum_limits(SCALING_LIMITS, self.params)
        terminal = [self.model.end_function(x, self.p_vec), x[9], x[7]]
        lower, upper, scale = [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [1e-2, speed_scale, 1e-2]
        if "residual_sway" not in self.disabled:
            terminal.append(self.residual_sway(x))
            lower.append(0.0); upper.append(self.limits.residual_sway_max_rad); scale.append(1e-3)
        x_scale = np.array([0.05, 0.05, 0.03, 1.0, 0.1, 0.1, 0.05, 0.1, max(self.x_end[8], 1.0), speed_scale])
        x_lower = np.full(nx, -np.inf); x_upper = np.full(nx, np.inf)
        x_lower[9], x_upper[9] = 0.0, self.drum_speed_max
        bound = self.kinematic_bound_s()
        return MinimumTimeProblem(
            dynamics=f, x0=self.x0, terminal=ca.Function("terminal", [x], [ca.vertcat(*terminal)]),
            terminal_scale=np.array(scale), terminal_lower=np.array(lower), terminal_upper=np.array(upper),
            x_scale=x_scale, u_scale=np.array([accel_scale]), x_lower=x_lower, x_upper=x_upper,
            u_lower=np.array([-self.drum_accel_max]), u_upper=np.array([self.drum_accel_max]),
            path=tuple(self.constraints.values()), time_bounds_s=(0.5 * bound, 6.0 * bound), control_smoothing=1e-3,
        )

    def transcription(self, fractions: np.ndarray) -> RadauTranscription:
        """The NLP on this mesh, shared by every problem of the same parameters, variant and switches."""
        key = (self.p_vec.tobytes(), tuple(self.variant.values()), self.disabled, self.degree,
               np.round(fractions, 12).tobytes())
        if key not in _TRANSCRIPTIONS:
            _TRANSCRIPTIONS[key] = RadauTranscription(self.problem(), fractions, self.degree)
        return _TRANSCRIPTIONS[key]

    # --- warm starts ---
    def trapezoid_table(self) -> SpeedTable:
        """The kinematic trapezoid: full ramp up, cruise at the largest drum speed, full ramp down."""
        v, a = self.drum_speed_max, self.drum_accel_max
        T = self.kinematic_bound_s()
        ramp = min(v / a, T / 2)
        peak = a * ramp
        return SpeedTable(np.array([0.0, ramp, T - ramp, T]), np.array([0.0, peak, peak, 0.0]))

    def guess(self, transcription: RadauTranscription, warm_start) -> np.ndarray:
        """An initial guess: 'trapezoid' (simulated), 'baseline' (constant top rpm), or a previous solution."""
        if isinstance(warm_start, LoweringSolution):
            warm_start = warm_start.collocation
        if isinstance(warm_start, CollocationSolution):
            return transcription.guess_from_solution(warm_start)
        if warm_start == "trapezoid":
            table = self.trapezoid_table()
        elif warm_start == "baseline":
            table = SpeedTable.constant(self.drum_speed_max)
        else:
            raise ValueError(f"warm_start must be 'trapezoid', 'baseline' or a solution, got {warm_start!r}")
        trajectory = self.simulator.run(table, t_max_s=table.t_s[-1] + 30.0, initial_state=self.x0)
        T = trajectory.t_s[-1]

        def x_of_t(t):
            return np.column_stack([np.interp(t, trajectory.t_s, trajectory.states[:, i]) for i in range(10)])

        def u_of_t(t):
            return table.acceleration(np.asarray(t))[:, None]

        return transcription.guess_from(T, x_of_t, u_of_t)

    # --- solving ---
    def solve(self, warm_start="trapezoid", refine: int = 3, fractions: np.ndarray | None = None,
              progress=None) -> LoweringSolution:
        """Solve, re-simulate, refine the mesh where the re-simulation breaks a limit; raise if infeasible."""
        issues = self.precheck()
        if issues:
            raise InfeasibleLimits(issues)
        fractions = graded_fractions(self.intervals) if fractions is None else fractions
        history, total_time, total_iter = [], 0.0, 0
        previous = warm_start
        for round_ in range(refine + 1):
            transcription = self.transcription(fractions)
            collocation = transcription.solve(self.guess(transcription, previous), self.problem())
            total_time += collocation.solve_time_s
            total_iter += collocation.iterations
            if not collocation.success:
                raise SolveFailed(diagnose_failure(self, collocation))
            schedule = self.schedule(collocation)
            verification = self.verify(schedule)
            history.append({"intervals": int(fractions.size), "final_time_s": collocation.final_time_s,
                            "resimulated_time_s": verification.lowering_time_s,
                            "max_relative_violation": verification.max_relative_violation,
                            "iterations": collocation.iterations, "solve_time_s": collocation.solve_time_s})
            if progress:
                progress(f"mesh {fractions.size} intervals: T = {collocation.final_time_s:.3f} s, re-simulated "
                         f"{verification.lowering_time_s:.3f} s, worst violation "
                         f"{100 * verification.max_relative_violation:.2f} %")
            if verification.passed or round_ == refine:
                break
            fractions = refined_fractions(collocation, verification, self.constraints)
            previous = collocation
        return LoweringSolution(collocation, schedule, verification, self.kinematic_bound_s(), round_,
                                total_time, total_iter, history)

    def schedule(self, collocation: CollocationSolution) -> RpmSchedule:
        """The piecewise-linear drum speed through the collocation nodes (exact: u is constant per interval)."""
        speed = np.clip(collocation.x_nodes[:, 9], 0.0, None)
        return RpmSchedule(collocation.t_nodes_s, speed, self.params, self.limits, self.disabled, self.variant)

    def verify(self, schedule: RpmSchedule) -> Verification:
        """Re-simulate a schedule at tight tolerance past its end; check every constraint on the 0.01 s grid,
        the span horizontal when the drum stops, and the sway it is left with."""
        trajectory = self.free_simulator.run(schedule.speed_table(), t_max_s=schedule.duration_s + SWAY_WINDOW_S,
                                             initial_state=self.x0)
        worst = {name: c.report(trajectory) for name, c in self.constraints.items()}
        stop = min(np.searchsorted(trajectory.t_s, schedule.duration_s - 1e-9), trajectory.t_s.size - 1)
        end_error = float(trajectory.outputs["centroid_angle_rad"][stop] - self.params.end_centroid_angle_rad)
        worst["end_reached"] = {"worst_value": end_error, "lower": -END_ANGLE_TOLERANCE_RAD,
                                "upper": END_ANGLE_TOLERANCE_RAD, "unit": "rad",
                                "margin_min": END_ANGLE_TOLERANCE_RAD - abs(end_error),
                                "relative_violation": max(0.0, abs(end_error) / END_ANGLE_TOLERANCE_RAD - 1)}
        sway = 0.5 * float(np.ptp(trajectory["omega_rad"][stop:]))
        if "residual_sway" not in self.disabled:
            limit = self.limits.residual_sway_max_rad
            worst["residual_sway"] = {"worst_value": sway, "lower": 0.0, "upper": limit, "unit": "rad",
                                      "margin_min": limit - sway, "relative_violation": max(0.0, sway / limit - 1)}
        lowering_time = schedule.duration_s if worst["end_reached"]["relative_violation"] == 0 else math.inf
        return Verification(trajectory, lowering_time, worst, sway, schedule.engine_limit_violations(VERIFY_TOLERANCE))


def refined_fractions(collocation: CollocationSolution, verification: Verification,
                      constraints: dict[str, NamedConstraint]) -> np.ndarray:
    """Split in two every interval (and its neighbours) where the re-simulation breaks a constraint."""
    trajectory = verification.trajectory
    bad = np.zeros(trajectory.t_s.size, dtype=bool)
    for name, c in constraints.items():
        values = c.values(trajectory.states, trajectory.drum_acceleration_rad_s2)
        bad |= c.margins(values) < -VERIFY_TOLERANCE * max(abs(c.upper) if math.isfinite(c.upper) else abs(c.lower),
                                                           c.scale * 1e-3)
    nodes = collocation.t_nodes_s
    n = collocation.fractions.size
    marked = np.zeros(n, dtype=bool)
    hit = np.clip(np.searchsorted(nodes, trajectory.t_s[bad], side="right") - 1, 0, n - 1)
    for k in np.unique(hit):
        marked[max(k - 1, 0):k + 2] = True
    if not marked.any():  # terminal or engine check failed: refine the last tenth
        marked[int(0.9 * n):] = True
    pieces = [[h / 2, h / 2] if m else [h] for h, m in zip(collocation.fractions, marked)]
    return np.array([h for piece in pieces for h in piece])
