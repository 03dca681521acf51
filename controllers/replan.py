"""The re-plan of the shrinking-horizon NMPC: the rest of the minimum-time lowering from any state on any estimated
bridge, one NLP for every re-plan, warm-started from the plan it replaces shifted in time.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from dynamics.model import STATE_INDEX
from ocp import MinimumTimeLowering
from ocp.collocation import CollocationSolution, graded_fractions
from ocp.constraints import drum_limits

from .errors import check_number, check_whole_number

__all__ = ["NMPC_INTERVALS", "NMPC_MAX_ITERATIONS", "ShrinkingHorizonPlanner"]

#: Collocation intervals of a re-plan (graded, Radau 3): the coarsest mesh whose plans keep every limit.
NMPC_INTERVALS = 30
#: IPOPT iterations a re-plan may take: a shifted plan converges in ~10; one that needs more is dropped.
NMPC_MAX_ITERATIONS = 40


class ShrinkingHorizonPlanner:
    """The minimum-time problem from any state on any estimated bridge: one NLP for every re-plan.

    Parameters
    ----------
    design : MinimumTimeLowering
        The design bridge's problem on the re-plans' mesh (its intervals): its limits, constraints and scales
        (the numbers change per re-plan).
    max_iterations : int
        IPOPT iterations a re-plan may take, ≥ 1.
    budget_s : float or None
        The wall time a re-plan may take [s] (IPOPT stops there: the re-plan is dropped); None: no limit.
    """

    def __init__(self, design: MinimumTimeLowering, max_iterations: int = NMPC_MAX_ITERATIONS,
                 budget_s: float | None = None) -> None:
        check_whole_number("max_iterations", max_iterations, 1)
        if budget_s is not None:
            check_number("budget_s", "s", budget_s, 0.0, 10.0, low_open=True)
        self.design, self.max_iterations, self.budget_s = design, int(max_iterations), budget_s
        self.problem = self.design.problem()
        self.transcription = self.design.transcription(graded_fractions(self.design.intervals))
        self.transcription.solver_for(False, self.max_iterations, budget_s)  # built now, not inside a period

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
            IPOPT's answer, converged or not (its success).
        """
        speed_max, accel_max = drum_limits(self.design.limits,
                                           self.design.params.replace(transmission_ratio=transmission_ratio))
        x0 = np.array(x0, dtype=float)
        speed = STATE_INDEX["drum_speed_rad_s"]
        x0[speed] = min(max(x0[speed], 0.0), speed_max)
        x_upper = self.problem.x_upper.copy()
        x_upper[speed] = speed_max
        offset = start_s - previous.start_s
        remaining = max(previous.collocation.final_time_s - offset, 0.2)
        problem = dataclasses.replace(self.problem, parameters=np.asarray(parameter_vector, dtype=float), x0=x0,
                                      x_upper=x_upper, u_lower=np.array([-accel_max]), u_upper=np.array([accel_max]),
                                      time_bounds_s=(0.2 * remaining, 3.0 * remaining + 5.0))
        old = previous.collocation
        guess = self.transcription.guess_from(problem, remaining, lambda t: old.sample(t + offset),
                                              lambda t: old.control(t + offset))
        return self.transcription.solve(guess, problem, max_iterations=self.max_iterations,
                                        max_wall_time_s=self.budget_s)
