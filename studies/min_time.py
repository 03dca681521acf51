"""Minimum-time rpm schedules for the span lowering, verified by re-simulation, against the constant-rpm baseline.

Writes results/min_time/: summary.json, report.md, figures, and schedule_<rpm>rpm.csv/.json per optimum.
The engine rpm ceilings are --rpm-max if given, else the limits file's engine_rpm_max if it sets one, else
1800 and 2100; every other limit is the flag if given, else the file's, else the default (docs/reliability.md).
"""
from __future__ import annotations

import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dynamics import (PAPER_RPMS, ConstantRpm, Trajectory, abrupt_stop, constant_rpm_survey,
                      highest_constant_rpm)
from ocp import (SWITCHABLE, InfeasibleLimits, Limits, LoweringSolution, MinimumTimeLowering, RpmSchedule,
                 braking_check, limit_grid, solve_cases)
from studies.common import base_parser, load_parameters, progress, study_main
from studies.reports.min_time import render

LIMIT_FLAGS = {  # command-line flag -> Limits field
    "--tension-max-N": "tension_max_N", "--slack-threshold-N": "slack_threshold_N",
    "--overload-max-N": "overload_max_N", "--residual-sway-max-rad": "residual_sway_max_rad",
    "--brake-factor": "brake_factor", "--rpm-rate-max": "engine_rpm_rate_max", "--idle-rpm": "engine_idle_rpm",
}
DEFAULT_RPM_MAX = (1800.0, 2100.0)
GRID = {"engine_rpm_max": [1500.0, 1800.0, 2100.0], "engine_rpm_rate_max": [200.0, 500.0, 1000.0],
        "overload_max_N": [5000.0, 15000.0, 30000.0]}


def parse(argv):
    parser = base_parser("min_time", __doc__.splitlines()[0])
    parser.add_argument("--rpm-max", type=float, nargs="+",
                        help="engine rpm ceilings to optimise for (default: the limits file's engine_rpm_max, else "
                             "1800 2100; allowed (0, 2100])")
    parser.add_argument("--limits", type=Path, metavar="FILE.toml", help="limits file ([limits] table)")
    for flag, name in LIMIT_FLAGS.items():
        parser.add_argument(flag, type=float, dest=name, help=Limits.describe(name) + f"; default {getattr(Limits(), name)}")
    parser.add_argument("--disable", nargs="*", default=[], choices=SWITCHABLE, metavar="NAME",
                        help=f"switch constraints off: {', '.join(SWITCHABLE)}")
    parser.add_argument("--intervals", type=int, default=150, help="collocation intervals (default 150)")
    parser.add_argument("--no-grid", action="store_true", help="skip the 27-case limit grid and trade-off figure")
    args = parser.parse_args(argv)
    if args.intervals < 10:
        parser.error(f"--intervals: at least 10 collocation intervals, got {args.intervals}")
    return args


def limits_of(args) -> tuple[Limits, list[Limits]]:
    """The base limits (defaults < file < flags) and one set per rpm ceiling; raises LimitError."""
    base = Limits.from_toml(args.limits) if args.limits else Limits()
    base = base.replace(**{name: getattr(args, name) for name in LIMIT_FLAGS.values() if getattr(args, name) is not None})
    in_file = args.limits is not None and "engine_rpm_max" in Limits.keys_in_toml(args.limits)
    rpms = list(dict.fromkeys(args.rpm_max or ([base.engine_rpm_max] if in_file else DEFAULT_RPM_MAX)))  # once each
    return base, [base.replace(engine_rpm_max=rpm) for rpm in rpms]


@dataclass
class MinTimeResult:
    """The study's summary, and the solutions and trajectories its figures draw."""

    summary: dict
    solutions: dict[float, tuple[MinimumTimeLowering, LoweringSolution]]
    baselines: dict[str, Trajectory]
    limits: Limits


def run(args) -> MinTimeResult:
    """Baseline, optima, limit grid and braking check; raises InputError (bad files or limits, infeasible
    limits) or SolveFailed."""
    params = load_parameters(args.params, limits_flag=True)
    base, per_rpm = limits_of(args)
    problems = [MinimumTimeLowering(params, lim, disabled=tuple(args.disable), intervals=args.intervals)
                for lim in per_rpm]
    issues = [i for p in problems for i in p.precheck()]
    if issues:
        raise InfeasibleLimits(issues)
    progress("baseline: ten constant rpms on the consistent, unilateral model")
    baseline = baseline_cases(params, problems[0])
    best_rpm, best_traj = highest_constant_rpm(params, base.tension_max_N, base.slack_threshold_N)
    progress("highest constant rpm within tension and slack limits: "
             + (f"{best_rpm:.0f} rpm" if best_rpm is not None else "none from 600 to 2100 rpm"))
    optimal, solutions = [], {}
    for lim, problem in zip(per_rpm, problems):
        progress(f"optimal schedule for rpm_max {lim.engine_rpm_max:.0f} (from a cold start)")
        t0 = time.perf_counter()
        solution = problem.solve(progress=progress)
        cold = time.perf_counter() - t0
        t0 = time.perf_counter()
        warm = problem.solve(warm_start=solution, refine=0)
        warm_s = time.perf_counter() - t0
        solutions[lim.engine_rpm_max] = (problem, solution)
        record = optimal_record(lim, solution, cold, warm_s, warm.iterations, best_traj)
        with tempfile.TemporaryDirectory() as folder:  # the exported file, loaded back and re-simulated
            solution.schedule.to_json(Path(folder) / "schedule.json")
            again = problem.verify(RpmSchedule.from_json(Path(folder) / "schedule.json"))
        optimal.append({**record, "round_trip_lowering_time_s": again.lowering_time_s})
    grid = []
    if not args.no_grid:
        cases = limit_grid(base, **GRID)
        progress(f"limit grid: {len(cases)} cases, each from a cold start")
        grid = solve_cases(params, cases, intervals=args.intervals, progress=progress)
    first_problem, first_solution = solutions[per_rpm[0].engine_rpm_max]
    braking_rows = []
    if "braking" in first_problem.constraints:
        progress("braking proxy against simulated drum stops")
        braking = first_problem.constraints["braking"]
        tr = first_solution.verification.trajectory
        worst_t = tr.t_s[np.argmax(braking.values(tr))]
        times = np.sort(np.append(np.linspace(0.02, 0.98, 9) * first_solution.lowering_time_s, worst_t))
        braking_rows = braking_check(braking, first_problem.simulator, tr, times)
    summary = {
        "baseline": baseline,
        "highest_constant_rpm": {"rpm": best_rpm, "lowering_time_s": best_traj.lowering_time_s if best_traj else None,
                                 "within": ["tension", "slack"]},
        "optimal": optimal, "limits": base.to_dict(), "disabled_constraints": list(args.disable),
        "brake_tension_limit_N": first_problem.brake_tension_limit_N, "model": first_problem.variant.as_dict(),
        "braking_check": braking_rows, "grid": grid,
        "schedules": {f"{rpm:.0f}": f"schedule_{rpm:.0f}rpm.csv" for rpm in solutions},
        "parameters": params.to_dict(),
    }
    return MinTimeResult(summary, solutions, baseline_trajectories(params, problems[0], best_rpm), base)


def main(argv: list[str] | None = None) -> int:
    return study_main("min_time", argv, parse, run, render)


def baseline_cases(params, problem: MinimumTimeLowering) -> list[dict]:
    """The ten paper rpms on the same model: slack, overload, and the snatch of the abrupt stop at the end."""
    cases, trajectories = constant_rpm_survey(params, PAPER_RPMS, problem.variant)
    rows = []
    for case, (rpm, tr) in zip(cases, trajectories.items()):
        overload = tr.tension_N - tr.outputs["static_tension_N"]
        stop = abrupt_stop(problem.simulator, tr.states[-1])
        rows.append({**case.as_dict(), "max_overload_N": float(np.max(np.abs(overload))),
                     "end_stop_peak_tension_N": stop.peak_tension_N, "end_stop_sway_rad": stop.sway_amplitude_rad,
                     "meets_tension_and_slack": bool(case.peak_tension_N <= problem.limits.tension_max_N
                                                     and case.min_tension_N >= problem.limits.slack_threshold_N)})
    return rows


def baseline_trajectories(params, problem, best_rpm):
    """Constant-rpm trajectories to draw beside the optima: 1800 rpm and the highest that meets the limits."""
    runs = {"constant 1800 rpm": 1800.0}
    if best_rpm is not None:  # None: no constant rpm meets the tension and slack limits
        runs[f"constant {best_rpm:.0f} rpm (highest within limits)"] = best_rpm
    return {label: problem.simulator.run(ConstantRpm(rpm)(params)) for label, rpm in runs.items()}


def optimal_record(limits: Limits, solution, cold_s: float, warm_s: float, warm_iterations: int, best_traj) -> dict:
    """One optimum's row of summary.json: re-simulated figures, solve statistics, margins."""
    verification = solution.verification
    tr = verification.trajectory
    end = tr.t_s <= solution.lowering_time_s + 1e-9
    record = {
        "rpm_max": limits.engine_rpm_max,
        "lowering_time_s": solution.lowering_time_s,
        "kinematic_bound_s": solution.kinematic_bound_s,
        "above_bound": solution.lowering_time_s / solution.kinematic_bound_s - 1,
        "peak_tension_N": float(tr.tension_N[end].max()),
        "min_tension_N": float(tr.tension_N[end].min()),
        "max_overload_N": float(np.max(np.abs(tr.tension_N[end] - tr.outputs["static_tension_N"][end]))),
        "residual_sway_rad": verification.residual_sway_rad,
        "solve_time_s": solution.solve_time_s,
        "iterations": solution.iterations,
        "cold_s": cold_s,
        "warm_s": warm_s,
        "warm_iterations": warm_iterations,
        "refinements": solution.refinements,
        "intervals": int(solution.collocation.fractions.size),
        "max_constraint_violation": verification.max_relative_violation,
        "verified": verification.passed,
        "margins": {name: report.as_dict() for name, report in verification.worst.items()},
        "below_idle_intervals_s": solution.schedule.below_idle_intervals(),
        "collocation_final_time_s": solution.collocation.final_time_s,
    }
    if best_traj is not None:
        record["faster_than_highest_constant"] = 1 - solution.lowering_time_s / best_traj.lowering_time_s
    return record


if __name__ == "__main__":
    sys.exit(main())
