"""Sweeps over limits: every case solved from a cold start (trapezoid guess), infeasible ones with the reason."""
from __future__ import annotations

import itertools
from typing import Callable

from dynamics.parameters import Parameters

from .feasibility import InfeasibleLimits, SolveFailed
from .limits import Limits
from .lowering import LoweringSolution, MinimumTimeLowering


def limit_grid(base: Limits, **axes: list[float]) -> list[Limits]:
    """The cartesian product of the given limit values (e.g. engine_rpm_max=[...]) over a base.

    Parameters
    ----------
    base : Limits
        The limits not swept.
    **axes : list of float
        Values of each swept limit by name, in its unit (e.g. ``engine_rpm_max=[1800.0, 2100.0]``).

    Returns
    -------
    list of Limits
        One per combination, the last axis varying fastest.
    """
    names = list(axes)
    return [base.replace(**dict(zip(names, values))) for values in itertools.product(*axes.values())]


def case_record(limits: Limits, solution: LoweringSolution | None = None, error: Exception | None = None,
                problem: MinimumTimeLowering | None = None) -> dict:
    """One sweep case as plain data: the limits, and the re-simulated figures or why there are none.

    Parameters
    ----------
    limits : Limits
        The case's limits.
    solution : LoweringSolution or None
        The solved case; None if it failed.
    error : Exception or None
        Why it failed (InfeasibleLimits, SolveFailed): its issues become the reasons.
    problem : MinimumTimeLowering or None
        The case's problem, for the kinematic bound of a failed case.

    Returns
    -------
    dict
        ``limits``, ``status`` ("solved", "infeasible" or "failed") and either the re-simulated figures
        (lowering_time_s, peak_tension_N, ..., SI units) or ``reasons``.
    """
    record = {"limits": limits.to_dict()}
    if solution is not None:
        tension = solution.verification.trajectory.tension_N
        record.update(status="solved", lowering_time_s=solution.lowering_time_s,
                      kinematic_bound_s=solution.kinematic_bound_s, peak_tension_N=float(tension.max()),
                      min_tension_N=float(tension.min()), solve_time_s=solution.solve_time_s,
                      iterations=solution.iterations, refinements=solution.refinements,
                      max_constraint_violation=solution.verification.max_relative_violation,
                      verified=solution.verification.passed)
    else:
        status = "infeasible" if isinstance(error, InfeasibleLimits) else "failed"
        reasons = [str(issue) for issue in getattr(error, "issues", [])] or [str(error)]
        record.update(status=status, reasons=reasons,
                      kinematic_bound_s=problem.kinematic_bound_s() if problem else None)
    return record


def solve_cases(params: Parameters, cases: list[Limits], *, intervals: int = 150,
                progress: Callable[[str], None] | None = None) -> list[dict]:
    """Solve every case from a cold start; a case that cannot be solved is recorded with its reasons.

    Parameters
    ----------
    params : Parameters
        The bridge.
    cases : list of Limits
        The limits of each case (`limit_grid`).
    intervals : int
        Collocation intervals of each problem.
    progress : callable or None
        Called with one line per solved case.

    Returns
    -------
    list of dict
        One `case_record` per case, in order.
    """
    records = []
    for i, limits in enumerate(cases, 1):
        problem = MinimumTimeLowering(params, limits, intervals=intervals)
        try:
            record = case_record(limits, problem.solve(warm_start="trapezoid"), problem=problem)
        except (InfeasibleLimits, SolveFailed) as exc:
            record = case_record(limits, error=exc, problem=problem)
        records.append(record)
        if progress:
            figure = (f"{record['lowering_time_s']:.2f} s" if record["status"] == "solved"
                      else f"{record['status']}: {record['reasons'][0]}")
            progress(f"case {i}/{len(cases)} rpm_max {limits.engine_rpm_max:.0f}, rate "
                     f"{limits.engine_rpm_rate_max:.0f} rpm/s, overload {limits.overload_max_N / 1e3:.0f} kN: {figure}")
    return records
