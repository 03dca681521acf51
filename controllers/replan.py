"""The re-plan of the shrinking-horizon NMPC: the rest of the minimum-time lowering from any state on any estimated
bridge, one NLP for every re-plan, warm-started from the plan it replaces shifted in time.
"""
from __future__ import annotations

import dataclasses
import hashlib
import math
import time
from functools import lru_cache
from typing import NamedTuple

import casadi as ca
import numpy as np

from dynamics import compiled as compiled_code
from dynamics.errors import SimulationError
from dynamics.model import N_STATE, STATE_INDEX
from ocp import MinimumTimeLowering
from ocp.collocation import (
    CollocationSolution,
    MinimumTimeProblem,
    Multipliers,
    graded_fractions,
)
from ocp.condensed import CondensedTranscription
from ocp.condensed_fatrop import FatropCondensedTranscription
from ocp.constraints import drum_limits

from .damped_drive import SAMPLE_TIME_S
from .errors import DesignError, check_number, check_whole_number
from .estimation import predictor

__all__ = ["FIRST_ITERATIONS", "FORMULATIONS", "NMPC_INTERVALS", "NMPC_MAX_ITERATIONS", "PLAN_FEASIBILITY_TOL", "SOLVERS",
           "WARM_STARTS", "ReplanInputs", "ShrinkingHorizonPlanner"]

#: Collocation intervals of a re-plan (graded, Radau 3): the coarsest mesh whose plans keep every limit.
NMPC_INTERVALS = 30
#: IPOPT iterations a re-plan may take: a primal-dual start from the shifted plan converges in ~6 (19 of 20 within
#: 12 on the bench lowering); the cap bounds the worst case's time, and a plan stopped there on a feasible point
#: is taken (`ShrinkingHorizonPlanner.acceptable`).
NMPC_MAX_ITERATIONS = 20
#: Iterations of a re-plan's first attempt from the shifted plan, by solver: a plan feasible there is taken (the next
#: re-plan starts from it, so the plans are refined period by period, as in a real-time iteration scheme); one that is
#: not is solved again, to the cap. FATROP's 6: the fewest whose closed-loop lowerings take as long as with converged
#: re-plans (docs/real_time.md, the eighth round). IPOPT's None: one attempt, to the cap (the re-plan program's).
FIRST_ITERATIONS = {"fatrop": 6, "ipopt": None}
#: The largest scaled constraint violation of a plan taken over without IPOPT's convergence [-]: on the NLP's
#: scales, 10 N of tension (scale 100 kN), 5 µm of a displacement (0.05 m), 1e-6 rad of the landing (1e-2): far
#: inside what the run's check allows, so a feasible plan is followed even where optimality was not proven.
PLAN_FEASIBILITY_TOL = 1e-4
#: How a re-plan starts (`ShrinkingHorizonPlanner.warm_start`).
WARM_STARTS = ("primal-dual", "primal")
#: The NLP a re-plan solves (`ShrinkingHorizonPlanner.formulation`): "full-space", the collocation states among its
#: variables (`ocp.RadauTranscription`); "condensed", each interval's collocation states by an inner Newton solve
#: (`ocp.condensed.CondensedTranscription`): the same discretisation and optimum.
FORMULATIONS = ("full-space", "condensed")
#: The re-plan's solver (`ShrinkingHorizonPlanner.solver`): "ipopt" on either formulation; "fatrop", the
#: structure-exploiting interior point, on the condensed one in its stage order
#: (`ocp.condensed_fatrop.FatropCondensedTranscription`: its stages a dozen variables, where the full space's have 43).
SOLVERS = ("ipopt", "fatrop")
#: Controller ticks of one call of the simulated guess's compiled RK4 (`ShrinkingHorizonPlanner.simulated_guess`):
#: one second's, so a plan of any length is a few dozen calls of one generated function.
_GUESS_STEPS = round(1.0 / SAMPLE_TIME_S)


@lru_cache(maxsize=4)
def _simulation(variant, steps: int):
    """`steps` controller ticks of the filter's RK4 from x with the drum accelerations a, every tick's state:
    (x, a, p) -> the states after each tick, tick-major (generated C where a compiler is found)."""
    tick = predictor(variant, SAMPLE_TIME_S, 1)
    x, a, p = ca.MX.sym("x", N_STATE), ca.MX.sym("a", 1, steps), ca.MX.sym("p", tick.size1_in(2))
    name = f"tmm3m_replan_guess_{steps}_{hashlib.sha1(repr(variant).encode()).hexdigest()[:12]}"
    return compiled_code.function(ca.Function(name, [x, a, p], [ca.vec(tick.mapaccum(steps)(x, a, p))]))


class ReplanInputs(NamedTuple):
    """What one re-plan gives its solver: the problem's numbers, the primal guess and the multipliers to start from
    (None: a primal-only start)."""

    problem: MinimumTimeProblem
    guess: np.ndarray
    multipliers: Multipliers | None


class ShrinkingHorizonPlanner:
    """The minimum-time problem from any state on any estimated bridge: one NLP for every re-plan.

    Parameters
    ----------
    design : MinimumTimeLowering
        The design bridge's problem on the re-plans' mesh (its intervals): its limits, constraints and scales
        (the numbers change per re-plan).
    max_iterations : int
        Solver iterations an attempt may take from a primal-dual start, ≥ 1; from a primal one (the first re-plan,
        from the design's optimum on its own mesh, and the run from the simulated guess) twice as many
        (`iteration_cap`). A re-plan makes up to three attempts (`solve`).
    budget_s : float or None
        The wall time a re-plan may take [s] (IPOPT stops there, FATROP's is judged after its call: the re-plan is
        dropped); None: no limit.
    compiled : bool or None
        The NLP's derivatives as generated C (`ocp.RadauTranscription`; the same iterates, a third less time);
        None: where a compiler or the cached library is found.
    warm_start : str
        "primal-dual": from the plan's variables and multipliers, both shifted in time (`RadauTranscription.
        shifted_multipliers`; a plan on another mesh, the design's optimum, has none), about half the iterations;
        one that ends neither converged nor feasible (nor late) is run again from `simulated_guess` without
        multipliers; "primal": from the plan's variables only.
    formulation : str or None
        One of `FORMULATIONS`: the NLP the solver solves; either way a re-plan's answer is the full-space
        `CollocationSolution` (the condensed one's collocation states its inner solve's), judged by `acceptable` on the
        full-space constraints. "condensed" needs a C compiler (or its cached library). None, with solver None: the
        NMPC's re-plan, "condensed" by FATROP (the fewest milliseconds to the same plans), or "full-space" by IPOPT
        where the condensed library can be neither built nor found and with `compiled` False.
    solver : str or None
        One of `SOLVERS`; None: FATROP on the default formulation, IPOPT on a formulation given. "fatrop" solves the
        condensed formulation only; it starts from the primal guess alone (its interface takes no multipliers; the cap
        is still `iteration_cap` of the planner's start) and cannot be stopped on time: a re-plan that took longer
        than `budget_s` is late, as IPOPT's stopped there is.
    first_iterations : int or None
        Iterations of a re-plan's first attempt from a primal-dual start, ≥ 1 (taken if feasible there; stopped there
        short of a feasible plan, solved again to the cap from the same guess); None: the solver's
        `FIRST_ITERATIONS`. At or above the cap: no first attempt.
    """

    def __init__(self, design: MinimumTimeLowering, max_iterations: int = NMPC_MAX_ITERATIONS,
                 budget_s: float | None = None, compiled: bool | None = None, warm_start: str = "primal-dual",
                 formulation: str | None = None, solver: str | None = None,
                 first_iterations: int | None = None) -> None:
        check_whole_number("max_iterations", max_iterations, 1)
        if first_iterations is not None:
            check_whole_number("first_iterations", first_iterations, 1)
        if budget_s is not None:
            check_number("budget_s", "s", budget_s, 0.0, 10.0, low_open=True)
        if warm_start not in WARM_STARTS:
            raise DesignError(f"warm_start: one of {WARM_STARTS}, got {warm_start!r}")
        default = formulation is None and solver is None
        if formulation is None:
            formulation = "condensed" if solver == "fatrop" or (solver is None and compiled is not False) else "full-space"
        if solver is None:
            solver = "fatrop" if default and formulation == "condensed" else "ipopt"
        if formulation not in FORMULATIONS:
            raise DesignError(f"formulation: one of {FORMULATIONS}, got {formulation!r}")
        if solver not in SOLVERS:
            raise DesignError(f"solver: one of {SOLVERS}, got {solver!r}")
        if solver == "fatrop" and formulation != "condensed":
            raise DesignError(f"solver: 'fatrop' solves the condensed formulation only, got formulation {formulation!r}")
        self.design, self.max_iterations, self.budget_s = design, int(max_iterations), budget_s
        self.warm_start = warm_start
        self.problem = self.design.problem()
        self.transcription = self.design.transcription(graded_fractions(self.design.intervals), compiled)
        condensed = FatropCondensedTranscription if solver == "fatrop" else CondensedTranscription
        try:
            self.condensed = condensed.of(self.transcription, self.problem) if formulation == "condensed" else None
        except SimulationError:  # no compiler and no cached library: the default falls back to IPOPT's full space
            if not (default and compiled is None):
                raise
            formulation, solver, self.condensed = "full-space", "ipopt", None
        self.formulation, self.solver = formulation, solver
        first = FIRST_ITERATIONS[solver] if first_iterations is None else int(first_iterations)
        self.first_iterations = first if first is not None and first < self.max_iterations else None
        caps = [(False, self.iteration_cap(False)), (True, self.iteration_cap(True))]
        for warm, cap in caps + ([(True, self.first_iterations)] if self.first_iterations else []):
            if self.condensed is None:  # built now, not inside a period
                self.transcription.solver_for(warm, cap, budget_s, receding=True)
            else:
                self.condensed.solver_for(warm, cap, budget_s)
        self._simulate = _simulation(self.design.variant, _GUESS_STEPS)
        self._stand_in: tuple | None = None  # (a plan on another mesh, its problem solved on this mesh): `prepare`

    def prepare(self, plan) -> None:
        """Before a run: the re-plans' problem solved on this mesh from the start of a plan on another mesh.

        The plan is the design's optimum; solved on this mesh, the first re-plan from it starts primal-dual like every
        later one. The stand-in only warm-starts re-plans from `plan` (`inputs`); the plan followed is still `plan`. Nothing is
        solved for a primal planner, a plan on this mesh, or a plan prepared before.

        Parameters
        ----------
        plan : controllers.nmpc.Plan
            The plan a run starts on.
        """
        stale = self._stand_in is None or self._stand_in[0] is not plan.collocation
        on_mesh = self.transcription.warm_multipliers(plan.collocation) is not None
        if self.warm_start != "primal-dual" or not stale or on_mesh:
            return
        solution = self.solve(plan.start_s, plan.collocation.x_nodes[0], self.design.p_vec,
                              self.design.params.transmission_ratio, plan)
        self._stand_in = (plan.collocation, solution) if self.acceptable(solution) else None

    def solve(self, start_s: float, x0: np.ndarray, parameter_vector: np.ndarray, transmission_ratio: float,
              previous) -> CollocationSolution:
        """The rest of the lowering from x0 at start_s, warm-started from `previous` shifted to start_s.

        Parameters
        ----------
        start_s : float
            When the plan takes over [s].
        x0 : ndarray
            The (predicted) state then; its drum speed is kept within the drive's range.
        parameter_vector : ndarray
            The estimated bridge (`controllers.estimation.bridge_parameters`).
        transmission_ratio : float
            Its estimated ratio [-] (the engine's limits at the drum).
        previous : controllers.nmpc.Plan
            The plan being followed.

        Returns
        -------
        CollocationSolution
            The solver's answer, converged or not (its success); its iterations and solve time those of every
            attempt (the first, the run to the cap, the run from the simulated guess) it made.
        """
        t0 = time.perf_counter()
        # FATROP takes no multipliers: the plan's own, unshifted, only mark its start primal-dual
        inputs = self._inputs(start_s, x0, parameter_vector, transmission_ratio, previous,
                              shifted=self.solver != "fatrop")
        warm = inputs.multipliers is not None
        first = self.first_iterations if warm else None
        attempts = [self._solve_nlp(inputs.guess, inputs.problem, inputs.multipliers, first)]
        if first is not None and attempts[-1].status == "Maximum_Iterations_Exceeded" and self._again(attempts, t0):
            attempts.append(self._solve_nlp(inputs.guess, inputs.problem, inputs.multipliers))  # stopped short of it
        if warm and self._again(attempts, t0):  # the plan's states do not fit the estimate (a jump in it)
            old, offset, remaining = self._shifted(start_s, previous)
            attempts.append(self._solve_nlp(self.simulated_guess(inputs.problem, old, offset, remaining),
                                            inputs.problem, None))
        solution = attempts[-1]
        solution.iterations = sum(a.iterations for a in attempts)
        solution.solve_time_s = sum(a.solve_time_s for a in attempts)
        return solution

    def _again(self, attempts: list[CollocationSolution], t0: float) -> bool:
        """Whether a re-plan tries once more: its last attempt is not taken, and neither it nor the whole re-plan is
        past the wall-time budget."""
        late = attempts[-1].status == "Maximum_WallTime_Exceeded" or (
            self.budget_s is not None and time.perf_counter() - t0 >= self.budget_s)
        return not self.acceptable(attempts[-1]) and not late

    def _solve_nlp(self, guess: np.ndarray, problem: MinimumTimeProblem, multipliers: Multipliers | None,
                   cap: int | None = None) -> CollocationSolution:
        """The planner's solver on its formulation from a guess (and multipliers), with a cap (None: the re-plans'
        `iteration_cap`) and the budget."""
        cap = self.iteration_cap(multipliers is not None) if cap is None else cap
        if self.condensed is not None:
            return self.condensed.solve(guess, problem, multipliers, max_iterations=cap, max_wall_time_s=self.budget_s)
        return self.transcription.solve(guess, problem, multipliers, max_iterations=cap,
                                        max_wall_time_s=self.budget_s, receding=True)

    def simulated_guess(self, problem: MinimumTimeProblem, old: CollocationSolution, offset_s: float,
                        final_time_s: float) -> np.ndarray:
        """The plan's drum accelerations from offset_s on, simulated on the re-plan's bridge from its start.

        A guess that satisfies the re-plan's own model where the plan's states, made on another bridge, do not: the
        filter's RK4 over controller ticks (`predictor`), the drum at rest after the plan's end; the controls
        are the plan's.

        Parameters
        ----------
        problem : MinimumTimeProblem
            The re-plan's problem (its start, its bridge, its scales).
        old : CollocationSolution
            The plan's solution.
        offset_s : float
            How far into it the re-plan starts [s].
        final_time_s : float
            The guessed final time [s].

        Returns
        -------
        ndarray
            The scaled variable vector.
        """
        steps = _GUESS_STEPS
        calls = max(math.ceil(final_time_s / (steps * SAMPLE_TIME_S)), 1)
        t_s = SAMPLE_TIME_S * np.arange(calls * steps + 1)
        accelerations = np.where(t_s[:-1] < final_time_s, old.control(t_s[:-1] + offset_s)[:, 0], 0.0)
        states = [np.asarray(problem.x0, dtype=float)[None, :]]
        for k in range(calls):
            block = self._simulate(states[-1][-1], accelerations[k * steps:(k + 1) * steps], problem.parameters)
            states.append(block.reshape(steps, N_STATE))
        states = np.vstack(states)

        def x_of_t(t):
            return np.column_stack([np.interp(t, t_s, states[:, k]) for k in range(N_STATE)])

        return self.transcription.guess_from(problem, final_time_s, x_of_t, lambda t: old.control(t + offset_s))

    def iteration_cap(self, warm: bool) -> int:
        """A re-plan's iteration cap: `max_iterations` from a primal-dual start, twice that from a primal one.

        Parameters
        ----------
        warm : bool
            A primal-dual start.

        Returns
        -------
        int
            The cap.
        """
        return self.max_iterations if warm else 2 * self.max_iterations

    def inputs(self, start_s: float, x0: np.ndarray, parameter_vector: np.ndarray, transmission_ratio: float,
               previous) -> ReplanInputs:
        """The numbers one re-plan solves with (`solve`'s arguments), for its solver or a stored re-plan.

        Parameters
        ----------
        start_s, x0, parameter_vector, transmission_ratio, previous
            As `solve`'s.

        Returns
        -------
        ReplanInputs
            The problem, the guess and the multipliers.
        """
        return self._inputs(start_s, x0, parameter_vector, transmission_ratio, previous, shifted=True)

    def _inputs(self, start_s: float, x0: np.ndarray, parameter_vector: np.ndarray, transmission_ratio: float,
                previous, shifted: bool) -> ReplanInputs:
        """`inputs`, its multipliers the plan's shifted in time (shifted) or as they are (for a solver that reads only
        whether there are any)."""
        speed_max, accel_max = drum_limits(self.design.limits,
                                           self.design.params.replace(transmission_ratio=transmission_ratio))
        x0 = np.array(x0, dtype=float)
        speed = STATE_INDEX["drum_speed_rad_s"]
        x0[speed] = min(max(x0[speed], 0.0), speed_max)
        x_upper = self.problem.x_upper.copy()
        x_upper[speed] = speed_max
        old, offset, remaining = self._shifted(start_s, previous)
        problem = dataclasses.replace(self.problem, parameters=np.asarray(parameter_vector, dtype=float), x0=x0,
                                      x_upper=x_upper, u_lower=np.array([-accel_max]), u_upper=np.array([accel_max]),
                                      time_bounds_s=(0.2 * remaining, 3.0 * remaining + 5.0))
        guess = self.transcription.guess_from(problem, remaining, lambda t: old.sample(t + offset),
                                              lambda t: old.control(t + offset))
        multipliers = None
        if self.warm_start == "primal-dual":  # None where the plan is not on this mesh (the design's optimum)
            multipliers = (self.transcription.shifted_multipliers(old, offset, remaining) if shifted
                           else self.transcription.warm_multipliers(old))
        return ReplanInputs(problem, guess, multipliers)

    def _shifted(self, start_s: float, previous) -> tuple[CollocationSolution, float, float]:
        """The plan a re-plan at start_s starts from (`prepare`'s stand-in for the design's optimum), how far into it
        [s] and the rest of it [s] (at least 0.2 s)."""
        if self._stand_in is not None and previous.collocation is self._stand_in[0]:  # `prepare`'s, on this mesh
            previous = dataclasses.replace(previous, collocation=self._stand_in[1])
        offset = start_s - previous.start_s
        return previous.collocation, offset, max(previous.collocation.final_time_s - offset, 0.2)

    @staticmethod
    def acceptable(solution: CollocationSolution) -> bool:
        """Whether a re-plan may take over: converged, or stopped at its iterations on a feasible plan.

        Feasible: every constraint within `PLAN_FEASIBILITY_TOL` (the plan is safe to follow; only its optimality
        is not proven). A re-plan stopped by its wall time is late and never taken.

        Parameters
        ----------
        solution : CollocationSolution
            The re-plan's answer.

        Returns
        -------
        bool
            It may take over.
        """
        stopped = solution.status == "Maximum_Iterations_Exceeded"
        feasible = np.isfinite(solution.final_time_s) and solution.constraint_violation <= PLAN_FEASIBILITY_TOL
        return bool(solution.success or (stopped and feasible))
