"""The minimum-time optimum as batch tasks: the nominal solve with its envelope-theorem gradient, and warm
re-solves for perturbed parameters — both ocp's one NLP (`MinimumTimeLowering`), built once per worker."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dynamics.model import PARAMETER_NAMES, DEFAULT_VARIANT, ModelVariant
from dynamics.parameters import Parameters
from ocp.collocation import CollocationSolution
from ocp.limits import Limits
from ocp.lowering import LoweringSolution, MinimumTimeLowering

__all__ = ["OptimumSpec", "solve_optimum", "ResolveTask", "optimum_outputs"]


@dataclass(frozen=True)
class OptimumSpec:
    """What a worker needs to pose the minimum-time problem again (picklable).

    Parameters
    ----------
    params : Parameters
        The nominal bridge.
    limits : Limits
        The limits of the problem.
    disabled : tuple of str
        Constraints switched off (`ocp.SWITCHABLE`).
    variant : ModelVariant
        The model variant.
    """

    params: Parameters
    limits: Limits
    disabled: tuple[str, ...] = ()
    variant: ModelVariant = DEFAULT_VARIANT

    def problem(self, params: Parameters | None = None) -> MinimumTimeLowering:
        """The problem for these (or other) parameters.

        Parameters
        ----------
        params : Parameters or None
            Another bridge; None: the spec's.

        Returns
        -------
        MinimumTimeLowering
            The problem.
        """
        return MinimumTimeLowering(params or self.params, self.limits, disabled=self.disabled, variant=self.variant)


def optimum_outputs(solution: LoweringSolution) -> dict:
    """The re-simulated figures of an optimum, as a batch record.

    Parameters
    ----------
    solution : LoweringSolution
        A verified optimum.

    Returns
    -------
    dict
        final_time_s, lowering_time_s, peak_tension_N, min_tension_N, residual_sway_rad (SI units), passed,
        iterations, solve_time_s, objective.
    """
    tension = solution.verification.trajectory.tension_N
    return {"final_time_s": solution.collocation.final_time_s, "lowering_time_s": solution.lowering_time_s,
            "peak_tension_N": float(tension.max()), "min_tension_N": float(tension.min()),
            "residual_sway_rad": solution.verification.residual_sway_rad, "passed": solution.verification.passed,
            "iterations": solution.iterations, "solve_time_s": solution.solve_time_s,
            "objective": solution.collocation.objective}


def solve_optimum(spec: OptimumSpec) -> tuple[LoweringSolution, dict[str, float]]:
    """The optimum from a cold start and dV*/dp for every parameter by the envelope theorem, as one task.

    A worker does it while others run simulations, and then holds the NLP for the re-solves.

    Parameters
    ----------
    spec : OptimumSpec
        The problem.

    Returns
    -------
    solution : LoweringSolution
        The verified optimum.
    gradient : dict of str to float
        dV*/dp [s per unit of p] for every `PARAMETER_NAMES` entry.

    Raises
    ------
    InfeasibleLimits, SolveFailed
        ocp's errors, if the problem has no solution or IPOPT fails.
    """
    problem = spec.problem()
    solution = problem.solve()
    return solution, problem.time_gradient(solution, PARAMETER_NAMES)


@dataclass(frozen=True)
class ResolveTask:
    """A batch task: re-solve the optimum with an item's "overrides", warm-started from the nominal optimum.

    On the nominal optimum's mesh (no refinement), re-simulated; a callable item -> `optimum_outputs`.

    Parameters
    ----------
    spec : OptimumSpec
        The nominal problem.
    nominal : CollocationSolution
        The nominal optimum: warm start and mesh.
    """

    spec: OptimumSpec
    nominal: CollocationSolution

    def __call__(self, item: dict) -> dict:
        problem = self.spec.problem(self.spec.params.replace(**item["overrides"]))
        solution = problem.solve(warm_start=self.nominal, refine=0, fractions=np.array(self.nominal.fractions))
        return optimum_outputs(solution)
