"""The minimum-time lowering: the span from omega0 to horizontal, drum stopped, span at rest.

Model: `DEFAULT_VARIANT` (consistent, unilateral cable). Decision: the drum acceleration, piecewise
constant (so drum speed and engine rpm are piecewise linear: exactly an RpmSchedule). Every solution is
re-simulated with the tight-tolerance integrator and checked on its fine grid; the mesh is refined where
the check fails. The NLP has the model parameters symbolic, so one transcription per mesh serves every
parameter set and set of limits, and the optimum's sensitivity to every parameter comes from its
multipliers (`time_gradient`, the envelope theorem).
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Callable

import casadi as ca
import numpy as np

from dynamics.drive import SpeedTable
from dynamics.errors import InputError, SimulationError
from dynamics.model import DEFAULT_VARIANT, PARAMETER_NAMES, STATE_INDEX, STATE_NAMES, ModelVariant, state
from dynamics.parameters import DEFAULT, Parameters
from dynamics.simulate import model_for

from .collocation import (CollocationSolution, MinimumTimeProblem, Multipliers, RadauTranscription, StructureCache,
                          envelope_derivative, graded_fractions)
from .condensed import MAX_SLOTS
from .condensed_fatrop import FatropCondensedTranscription
from .constraints import (SWITCHABLE, NamedConstraint, brake_tension_limit_N, drum_limits,
                          residual_sway_rad)
from .evaluation import SWAY_WINDOW_S, ScheduleRun, run_schedule
from .run_check import VERIFY_TOLERANCE, RunCheck, Verification
from .feasibility import Diagnosis, InfeasibleLimits, SolveFailed, diagnose_failure, precheck
from .limits import Limits
from .schedule import RpmSchedule

__all__ = ["OPTIMUM_SOLVERS", "SWITCHABLE", "VERIFY_TOLERANCE", "Verification", "MeshRound", "LoweringSolution",
           "MinimumTimeLowering", "refined_fractions"]

SCALING_LIMITS = Limits(engine_rpm_max=2100.0, engine_rpm_rate_max=500.0)  # fixed variable scales for IPOPT
#: state scales for IPOPT (the drum angle and speed are scaled by the payout and the engine's top speed)
STATE_SCALE = {"q_m": 0.05, "y_m": 0.05, "phi_rad": 0.03, "omega_rad": 1.0, "q_rate_m_s": 0.1, "y_rate_m_s": 0.1,
               "phi_rate_rad_s": 0.05, "omega_rate_rad_s": 0.1}
_ENVELOPE_STEP = 1e-6  # relative step of the (cheap) numbers the NLP gets, for the envelope theorem


#: The solvers of an optimum's first mesh: IPOPT on the full-space NLP, or FATROP on its condensed (multiple-shooting)
#: form, generated C, falling back to IPOPT where FATROP fails or no compiler is found. Refined meshes are IPOPT's.
OPTIMUM_SOLVERS = ("ipopt", "fatrop")

#: The most recently used NLPs by structure (variant, switches, degree, mesh): an NLP of 150 intervals holds tens of MB.
TRANSCRIPTIONS = StructureCache(maxsize=8)


@dataclass(frozen=True)
class MeshRound:
    """One solve of the mesh-refinement loop.

    Parameters
    ----------
    intervals : int
        Collocation intervals of the mesh.
    final_time_s : float
        The collocation's final time [s].
    resimulated_time_s : float
        The re-simulated lowering time [s].
    max_relative_violation : float
        The re-simulation's worst relative constraint violation [-].
    iterations : int
        The solvers' iterations (every attempt's, a failed one's included).
    solve_time_s : float
        Wall time of the solver calls [s].
    solver : str
        The solver whose answer it is: "ipopt", or "fatrop" (the condensed NLP, `OPTIMUM_SOLVERS`).
    """

    intervals: int
    final_time_s: float
    resimulated_time_s: float
    max_relative_violation: float
    iterations: int
    solve_time_s: float
    solver: str = "ipopt"


@dataclass
class LoweringSolution:
    """An optimal schedule, its collocation solution and its verification (whose figures are reported).

    Parameters
    ----------
    collocation : CollocationSolution
        The solver's answer on the last mesh (`MeshRound.solver` says whose).
    schedule : RpmSchedule
        The engine-rpm schedule through the collocation nodes.
    verification : Verification
        Its tight-tolerance re-simulation.
    kinematic_bound_s : float
        The trapezoid bound [s]: no schedule within the engine limits is faster.
    refinements : int
        Mesh refinements made.
    solve_time_s : float
        Total wall time of the solvers over the rounds [s].
    iterations : int
        Total iterations of the solvers over the rounds.
    history : list of MeshRound
        One entry per mesh round.
    variant : ModelVariant
        The model variant solved.
    parameter_vector : ndarray
        The model's p (Parameters and the pre-stretch) it was solved for.
    """

    collocation: CollocationSolution
    schedule: RpmSchedule
    verification: Verification
    kinematic_bound_s: float
    refinements: int
    solve_time_s: float
    iterations: int
    history: list[MeshRound]
    variant: ModelVariant
    parameter_vector: np.ndarray  # the model's p (Parameters and the pre-stretch) it was solved for

    @property
    def lowering_time_s(self) -> float:
        """The re-simulated lowering time [s] (inf if the span did not land when the drum stopped)."""
        return self.verification.lowering_time_s

    def sample(self, name: str, grid: str | np.ndarray = "nodes") -> tuple[np.ndarray, np.ndarray]:
        """(t, values) of a state, a model output or the drum acceleration, from the collocation polynomials.

        Parameters
        ----------
        name : str
            A state (`STATE_NAMES`), an output of the model (`LoweringModel.output_names`) or
            ``"drum_acceleration_rad_s2"``.
        grid : str or ndarray
            ``"nodes"`` (interval boundaries), ``"collocation"`` (every point) or times [s].

        Returns
        -------
        t : ndarray
            The times [s].
        values : ndarray
            The quantity at those times, in its unit; an unknown name or grid raises InputError.
        """
        coll = self.collocation
        t = {"nodes": coll.t_nodes_s, "collocation": coll.t_colloc_s.ravel()}.get(grid) if isinstance(grid, str) \
            else np.asarray(grid, dtype=float)
        if t is None:
            raise InputError(f"grid: must be 'nodes', 'collocation' or an array of times [s], got {grid!r}")
        x = coll.sample(t)
        # on the collocation grid each point takes its own interval's control (the last Radau point of an
        # interval lies on the next node, where `control` would pick the next interval's)
        u = np.repeat(coll.u[:, 0], coll.tau.size) if isinstance(grid, str) and grid == "collocation" \
            else coll.control(t)[:, 0]
        if name == "drum_acceleration_rad_s2":
            return t, u
        if name in STATE_INDEX:
            return t, x[:, STATE_INDEX[name]]
        model = model_for(self.variant)
        if name not in model.output_names:
            raise InputError(f"name: {name!r} is neither a state {STATE_NAMES}, an output {model.output_names} "
                             "nor drum_acceleration_rad_s2")
        y = model.output_expressions(x.T, u[None, :], self.parameter_vector)[name]
        return t, np.array(y).ravel()


def _multipliers(transcription: RadauTranscription, warm_start) -> Multipliers | None:
    """A warm start's multipliers for a primal-dual warm start, when it is a solution on the same mesh."""
    if isinstance(warm_start, LoweringSolution):
        warm_start = warm_start.collocation
    return transcription.warm_multipliers(warm_start) if isinstance(warm_start, CollocationSolution) else None


class MinimumTimeLowering:
    """The problem for one parameter set and one set of limits; NLPs are shared through TRANSCRIPTIONS.

    Parameters
    ----------
    params : Parameters
        The bridge.
    limits : Limits
        The limits the schedule must respect.
    disabled : tuple of str
        Constraints switched off, names of `SWITCHABLE` (a single name is accepted).
    intervals : int
        Collocation intervals of the first mesh, ≥ 10.
    degree : int
        Radau points per interval, 1-9.
    variant : ModelVariant
        The model variant; default `DEFAULT_VARIANT`.

    Raises
    ------
    InputError
        If a disabled name is unknown or intervals or degree is out of range.
    """

    def __init__(self, params: Parameters = DEFAULT, limits: Limits = Limits(), *, disabled: tuple[str, ...] = (),
                 intervals: int = 150, degree: int = 3, variant: ModelVariant = DEFAULT_VARIANT) -> None:
        if isinstance(disabled, str):
            disabled = (disabled,)
        unknown = sorted(set(disabled) - set(SWITCHABLE))
        if unknown:
            raise InputError(f"disabled: unknown constraint(s) {unknown}; switchable: {list(SWITCHABLE)}")
        if isinstance(intervals, bool) or not isinstance(intervals, (int, np.integer)) or intervals < 10:
            raise InputError(f"intervals [-]: a whole number ≥ 10, got {intervals!r}")
        if isinstance(degree, bool) or not isinstance(degree, (int, np.integer)) or not 1 <= degree <= 9:
            raise InputError(f"degree [-]: a whole number in [1, 9], got {degree!r}")
        self.params, self.limits, self.disabled = params, limits, tuple(sorted(disabled))
        self.intervals, self.degree, self.variant = int(intervals), int(degree), variant
        self.check = RunCheck(params, limits, self.disabled, variant)
        self.simulator, self.model = self.check.simulator, self.check.model
        self.p_vec, self.x0, self.x_end = self.check.p_vec, self.check.x0, self.check.x_end
        drum = STATE_INDEX["drum_angle_rad"]
        self.payout_m = params.R_t * (self.x_end[drum] - self.x0[drum])
        self.drum_speed_max, self.drum_accel_max = drum_limits(limits, params)
        self.static_load_torque_Nm = self.check.static_load_torque_Nm
        self.constraints: dict[str, NamedConstraint] = self.check.constraints
        self.residual_sway = residual_sway_rad(self.model)

    def with_params(self, params: Parameters) -> "MinimumTimeLowering":
        """The same problem (limits, switches, mesh size, variant) for other parameters.

        Parameters
        ----------
        params : Parameters
            The other bridge.

        Returns
        -------
        MinimumTimeLowering
            The new problem.
        """
        return MinimumTimeLowering(params, self.limits, disabled=self.disabled, intervals=self.intervals,
                                   degree=self.degree, variant=self.variant)

    # --- what can be known before solving ---
    @property
    def brake_tension_limit_N(self) -> float:
        """Cable tension [N] equivalent of the brake's holding torque: the braking constraint's limit."""
        return brake_tension_limit_N(self.limits, self.static_load_torque_Nm, self.params)

    def kinematic_bound_s(self) -> float:
        """Trapezoid bound: the payout at full drum speed plus the ramp time the rate limit forces.

        Returns
        -------
        float
            The least lowering time [s] within the engine's speed and ramp limits.
        """
        v, a = self.params.R_t * self.drum_speed_max, self.params.R_t * self.drum_accel_max
        if self.payout_m >= v * v / a:
            return self.payout_m / v + v / a
        return 2.0 * math.sqrt(self.payout_m / a)

    def precheck(self) -> list[Diagnosis]:
        """Limits that no schedule can meet, found before solving.

        Returns
        -------
        list of Diagnosis
            Empty if none is found.
        """
        return precheck(self)

    # --- the NLP ---
    def problem(self) -> MinimumTimeProblem:
        """The optimal-control problem with this bridge's numbers (its scales depend on the parameters only).

        Returns
        -------
        MinimumTimeProblem
            Dynamics, start, terminal rest (and residual sway), bounds and the enabled path constraints.
        """
        x, p = self.model.x_sym, self.model.p_sym
        # scales depend on the parameters only, so that one NLP serves every set of limits
        speed_scale, accel_scale = drum_limits(SCALING_LIMITS, self.params)
        terminal = [self.model.end_function(x, p), state(x, "drum_speed_rad_s"), state(x, "omega_rate_rad_s")]
        lower, upper, scale = [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [1e-2, speed_scale, 1e-2]
        if "residual_sway" not in self.disabled:
            terminal.append(self.residual_sway(x, p))
            lower.append(0.0); upper.append(self.limits.residual_sway_max_rad); scale.append(1e-3)
        scales = {**STATE_SCALE, "drum_angle_rad": max(state(self.x_end, "drum_angle_rad"), 1.0),
                  "drum_speed_rad_s": speed_scale}
        nx = self.x0.size
        x_lower, x_upper = np.full(nx, -np.inf), np.full(nx, np.inf)
        x_lower[STATE_INDEX["drum_speed_rad_s"]], x_upper[STATE_INDEX["drum_speed_rad_s"]] = 0.0, self.drum_speed_max
        bound = self.kinematic_bound_s()
        return MinimumTimeProblem(
            dynamics=self.model.ode, parameters=self.p_vec, x0=self.x0,
            terminal=ca.Function("terminal", [x, p], [ca.vertcat(*terminal)]),
            terminal_scale=np.array(scale), terminal_lower=np.array(lower), terminal_upper=np.array(upper),
            x_scale=np.array([scales[n] for n in STATE_NAMES]), u_scale=np.array([accel_scale]),
            x_lower=x_lower, x_upper=x_upper,
            u_lower=np.array([-self.drum_accel_max]), u_upper=np.array([self.drum_accel_max]),
            path=tuple(self.constraints.values()), time_bounds_s=(0.5 * bound, 6.0 * bound), control_smoothing=1e-3,
        )

    def transcription(self, fractions: np.ndarray, compiled: bool | None = False) -> RadauTranscription:
        """The NLP on this mesh, shared by every problem of the same variant and switches (any parameters).

        Parameters
        ----------
        fractions : ndarray
            The mesh: interval lengths as fractions of T (sum 1).
        compiled : bool or None
            Its derivatives as generated C (`RadauTranscription`): for an NLP solved many times on one mesh.

        Returns
        -------
        RadauTranscription
            The NLP, from TRANSCRIPTIONS or built now.
        """
        key = (self.variant, self.disabled, self.degree, np.round(fractions, 12).tobytes(), compiled)
        return TRANSCRIPTIONS.get(key, lambda: RadauTranscription(self.problem(), fractions, self.degree,
                                                                  compiled))

    # --- warm starts ---
    def trapezoid_table(self) -> SpeedTable:
        """The kinematic trapezoid: full ramp up, cruise at the largest drum speed, full ramp down.

        Returns
        -------
        SpeedTable
            The trapezoid's drum speed over `kinematic_bound_s`.
        """
        v, a = self.drum_speed_max, self.drum_accel_max
        T = self.kinematic_bound_s()
        ramp = min(v / a, T / 2)
        peak = a * ramp
        return SpeedTable(np.array([0.0, ramp, T - ramp, T]), np.array([0.0, peak, peak, 0.0]))

    def guess(self, transcription: RadauTranscription, problem: MinimumTimeProblem, warm_start) -> np.ndarray:
        """An initial guess: 'trapezoid' (simulated), 'baseline' (constant top rpm), or a previous solution.

        Parameters
        ----------
        transcription : RadauTranscription
            The NLP the guess is for.
        problem : MinimumTimeProblem
            The problem, for its scales.
        warm_start : str or LoweringSolution or CollocationSolution
            ``"trapezoid"``, ``"baseline"`` or a neighbouring solution.

        Returns
        -------
        ndarray
            The scaled variable vector; an unknown warm_start raises InputError.
        """
        if isinstance(warm_start, LoweringSolution):
            warm_start = warm_start.collocation
        if isinstance(warm_start, CollocationSolution):
            return transcription.guess_from_solution(problem, warm_start)
        if warm_start == "trapezoid":
            table = self.trapezoid_table()
        elif warm_start == "baseline":
            table = SpeedTable.constant(self.drum_speed_max)
        else:
            raise InputError(f"warm_start: must be 'trapezoid', 'baseline' or a solution, got {warm_start!r}")
        trajectory = self.simulator.run(table, t_max_s=table.t_s[-1] + 30.0, initial_state=self.x0)
        T = trajectory.t_s[-1]

        def x_of_t(t):
            return np.column_stack([np.interp(t, trajectory.t_s, trajectory[name]) for name in STATE_NAMES])

        def u_of_t(t):
            return table.acceleration(np.asarray(t))[:, None]

        return transcription.guess_from(problem, T, x_of_t, u_of_t)

    # --- solving ---
    def solve(self, warm_start="trapezoid", refine: int = 3, fractions: np.ndarray | None = None,
              progress: Callable[[str], None] | None = None, max_iterations: int | None = None,
              compiled: bool | None = False, solver: str = "ipopt") -> LoweringSolution:
        """Solve, re-simulate, refine the mesh where the re-simulation breaks a limit; raise if infeasible.

        Parameters
        ----------
        warm_start : str or LoweringSolution or CollocationSolution
            ``"trapezoid"`` (the simulated kinematic trapezoid), ``"baseline"`` (constant top rpm) or a
            neighbouring solution.
        refine : int
            Mesh refinements allowed, ≥ 0.
        fractions : ndarray or None
            The first mesh (interval fractions of T); None: `graded_fractions` of `intervals`.
        progress : callable or None
            Called with one line per mesh round.
        max_iterations : int or None
            Give up (SolveFailed) after this many iterations per solve, ≥ 1 (each of a mesh's solves: FATROP's
            and IPOPT's after it); None: the solver's own (IPOPT's 800, FATROP's 1000). A sweep over many problems
            caps it so that an infeasible one fails in seconds.
        compiled : bool or None
            The first mesh's NLP as generated C (`transcription`; None: where a compiler or its cached library is
            found): for a study that solves many problems on one mesh. A refined mesh is each problem's own, so its
            NLP is evaluated by CasADi.
        solver : str
            The first mesh's solver (`OPTIMUM_SOLVERS`): "ipopt", or "fatrop" on the condensed NLP (needs compiled True
            or None; None falls back to IPOPT where no compiler is found, and so does a FATROP solve that fails). A
            FATROP optimum's multipliers carry no parameter gradient (`time_gradient` refuses it).

        Returns
        -------
        LoweringSolution
            The verified optimum (its figures are the re-simulation's).

        Raises
        ------
        InfeasibleLimits
            If a limit cannot be met by any schedule (found before solving).
        SolveFailed
            If IPOPT does not converge, with the constraints it found violated or active.
        """
        if isinstance(refine, bool) or not isinstance(refine, (int, np.integer)) or refine < 0:
            raise InputError(f"refine [-]: a whole number ≥ 0 of mesh refinements, got {refine!r}")
        if max_iterations is not None and (isinstance(max_iterations, bool) or not isinstance(
                max_iterations, (int, np.integer)) or max_iterations < 1):
            raise InputError(f"max_iterations [-]: a whole number ≥ 1 or None, got {max_iterations!r}")
        if not (compiled is None or isinstance(compiled, bool)):
            raise InputError(f"compiled: True, False or None (where a compiler is found), got {compiled!r}")
        if solver not in OPTIMUM_SOLVERS:
            raise InputError(f"solver: one of {', '.join(OPTIMUM_SOLVERS)}, got {solver!r}")
        if solver == "fatrop" and compiled is False:
            raise InputError("compiled: True or None with solver 'fatrop' (it solves the condensed NLP, generated C), "
                             "got False")
        issues = self.precheck()
        if issues:
            raise InfeasibleLimits(issues)
        fractions = graded_fractions(self.intervals) if fractions is None else np.asarray(fractions, dtype=float)
        if solver == "fatrop" and fractions.size > MAX_SLOTS:
            raise InputError(f"intervals [-]: at most {MAX_SLOTS} with solver 'fatrop' (the condensed NLP's inner "
                             f"solves), got {fractions.size}")
        history, total_time, total_iter = [], 0.0, 0
        previous = warm_start
        problem = self.problem()
        for round_ in range(refine + 1):
            transcription = self.transcription(fractions, compiled if round_ == 0 else False)
            fatrop = round_ == 0 and solver == "fatrop"
            condensed = self._condensed(transcription, problem, compiled) if fatrop else None
            attempts = self._solve_mesh(transcription, condensed, problem, previous, max_iterations)
            collocation = attempts[-1]
            round_time, round_iter = sum(a.solve_time_s for a in attempts), sum(a.iterations for a in attempts)
            total_time += round_time
            total_iter += round_iter
            if not collocation.success:
                raise SolveFailed(diagnose_failure(self, collocation), collocation.status)
            schedule = self.schedule(collocation)
            verification = self.verify(schedule)
            history.append(MeshRound(int(fractions.size), collocation.final_time_s, verification.lowering_time_s,
                                     verification.max_relative_violation, round_iter, round_time,
                                     "fatrop" if condensed is not None and len(attempts) == 1 else "ipopt"))
            if progress:
                progress(f"mesh {fractions.size} intervals: T = {collocation.final_time_s:.3f} s, re-simulated "
                         f"{verification.lowering_time_s:.3f} s, worst violation "
                         f"{100 * verification.max_relative_violation:.2f} %")
            if verification.passed or round_ == refine:
                break
            fractions = refined_fractions(collocation, verification, self.constraints)
            previous = collocation
        return LoweringSolution(collocation, schedule, verification, self.kinematic_bound_s(), round_,
                                total_time, total_iter, history, self.variant, self.p_vec)

    @staticmethod
    def _condensed(transcription: RadauTranscription, problem: MinimumTimeProblem, compiled: bool | None
                   ) -> FatropCondensedTranscription | None:
        """The mesh's condensed NLP for FATROP, built once per process; None where it cannot be compiled and
        `compiled` is None (IPOPT solves the mesh instead)."""
        try:
            return FatropCondensedTranscription.of(transcription, problem)
        except SimulationError:
            if compiled is None:
                return None
            raise

    def _solve_mesh(self, transcription: RadauTranscription, condensed: FatropCondensedTranscription | None,
                    problem: MinimumTimeProblem, previous, max_iterations: int | None) -> list[CollocationSolution]:
        """Every solve of one mesh, the answer last: FATROP on the condensed NLP first where given, IPOPT from the
        same guess (and the previous solution's multipliers) where it failed or is not given, IPOPT cold from the
        trapezoid where that warm start failed."""
        guess = self.guess(transcription, problem, previous)
        attempts = []
        if condensed is not None:
            attempts.append(condensed.solve(guess, problem, max_iterations=max_iterations, receding=False))
        if not attempts or not attempts[-1].success:
            attempts.append(transcription.solve(guess, problem, _multipliers(transcription, previous), max_iterations))
        if not attempts[-1].success and isinstance(previous, (LoweringSolution, CollocationSolution)):
            attempts.append(transcription.solve(self.guess(transcription, problem, "trapezoid"), problem,
                                                max_iterations=max_iterations))
        return attempts

    def schedule(self, collocation: CollocationSolution) -> RpmSchedule:
        """The piecewise-linear drum speed through the collocation nodes (exact: u is constant per interval).

        Parameters
        ----------
        collocation : CollocationSolution
            A solution of this problem.

        Returns
        -------
        RpmSchedule
            The schedule, with this problem's parameters, limits, switches and variant.
        """
        speed = np.clip(state(collocation.x_nodes, "drum_speed_rad_s"), 0.0, None)
        return RpmSchedule(collocation.t_nodes_s, speed, self.params, self.limits, self.disabled, self.variant)

    def verify(self, schedule: RpmSchedule) -> Verification:
        """Re-simulate a schedule at tight tolerance past its end and check every constraint on the 0.01 s grid.

        Also checks that the span is horizontal when the drum stops, and the sway it is left with.

        Parameters
        ----------
        schedule : RpmSchedule
            The schedule, on this problem's bridge.

        Returns
        -------
        Verification
            The re-simulation and each constraint's report.
        """
        run = run_schedule(self.simulator, schedule.speed_table(), schedule.duration_s + SWAY_WINDOW_S, self.x0)
        return self.verify_run(run, schedule.duration_s, schedule.limit_breaches(VERIFY_TOLERANCE))

    def verify_run(self, run: ScheduleRun, duration_s: float, engine_problems: list[str]) -> Verification:
        """Check every constraint, the landing and the residual sway on a run (`RunCheck.verify`).

        Parameters
        ----------
        run : ScheduleRun
            The run (of a schedule or of a triggered schedule, `ocp.robust`) on this problem's bridge.
        duration_s : float
            When the drive stops the drum [s]: the lowering time if the span then landed.
        engine_problems : list of str
            Where the drive leaves the engine's range or ramp.

        Returns
        -------
        Verification
            Each constraint's report; the lowering time is duration_s if the span landed, else inf.
        """
        return self.check.verify(run, duration_s, engine_problems)

    # --- sensitivity of the optimum ---
    def time_gradient(self, solution: LoweringSolution, names: tuple[str, ...] = PARAMETER_NAMES
                      ) -> dict[str, float]:
        """dV*/dθ of the optimal objective (final time plus a regularisation worth < 0.01 %) for each parameter.

        By the envelope theorem on the solution's multipliers: no re-solve, a few cheap problem set-ups each.

        Parameters
        ----------
        solution : LoweringSolution
            The optimum of this problem.
        names : tuple of str
            `Parameters` fields to differentiate by.

        Returns
        -------
        dict of str to float
            dV*/dθ [s per unit of the parameter] by name.
        """
        coll = solution.collocation
        if not np.all(np.isfinite(coll.multipliers.lam_p)):
            raise InputError("solution: its multipliers carry no parameter gradient (a FATROP optimum); solve it with "
                             "solver 'ipopt'")
        transcription = self.transcription(coll.fractions)
        gradient = {}
        for name in names:
            low, high = _envelope_points(name, getattr(self.params, name))
            plus, minus = (transcription.data(self.with_params(self.params.replace(**{name: v})).problem())
                           for v in (high, low))
            gradient[name] = envelope_derivative(coll, plus, minus, high - low)
        return gradient


def _envelope_points(name: str, value: float) -> tuple[float, float]:
    """The two values of a parameter the envelope derivative differences: value ± step/2, or one-sided at the
    edge of the parameter's allowed range (a zero compliance or slope); the step is _ENVELOPE_STEP times the
    value or, for a value near zero, a hundredth of the range (at most 1e-2)."""
    meta = {f.name: f.metadata for f in dataclasses.fields(Parameters)}[name]
    floor = min(1e-2, 1e-2 * (meta["high"] - meta["low"]))
    step = _ENVELOPE_STEP * max(abs(value), floor)
    low, high = value - 0.5 * step, value + 0.5 * step
    if low < meta["low"] or (meta["low_open"] and low == meta["low"]):
        low, high = value, value + step
    elif high > meta["high"]:
        low, high = value - step, value
    return low, high


def refined_fractions(collocation: CollocationSolution, verification: Verification,
                      constraints: dict[str, NamedConstraint]) -> np.ndarray:
    """Split in two every interval (and its neighbours) where the re-simulation breaks a constraint."""
    trajectory = verification.trajectory
    bad = np.zeros(trajectory.t_s.size, dtype=bool)
    for c in constraints.values():
        values = c.values(trajectory)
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
