"""Sensitivity and robustness of the span lowering: local elasticities, Sobol/Morris indices and Monte Carlo
failure probabilities, every sweep a batch of simulations on Dask.

Writes results/sensitivity/: summary.json, report.md, tornado_<output>.png, sobol_<case>.png,
histograms_<case>.png and schedule.json (the minimum-time schedule the open-loop case follows).
An interrupted run resumes from <out>.checkpoint/ (removed when the study finishes).
"""
from __future__ import annotations

import shutil
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from dynamics.simulate import Tolerances  # noqa: E402
from ocp.feasibility import InfeasibleLimits, SolveFailed  # noqa: E402
from ocp.limits import Limits  # noqa: E402
from ocp.lowering import MinimumTimeLowering  # noqa: E402
from ocp.schedule import RpmSchedule, ScheduleError  # noqa: E402
from studies.analysis import local  # noqa: E402
from studies.analysis.batch import DEFAULT_WORKERS, Runner  # noqa: E402
from studies.analysis.cases import (BASELINE, CONTROLLER_CYCLE_S, OUTPUTS, OVERRUN_FACTOR, PENDING, TAIL_S, CaseTask,  # noqa: E402
                                    evaluate, register_schedule_cases)
from studies.analysis.global_sensitivity import run_global  # noqa: E402
from studies.analysis.monte_carlo import run_monte_carlo  # noqa: E402
from studies.analysis.optimum import solve_optimum  # noqa: E402
from studies.analysis.ranges import FACTORS, item_maker, salib_problem  # noqa: E402
from studies.analysis.report import finite, make_figures, render, top_parameters  # noqa: E402
from studies.common import base_parser, load_parameters, progress, results_folder, write_json  # noqa: E402

SEED = 20261212
SIZES = {  # sample sizes: Sobol base sample N (N·(D + 2) runs), Morris trajectories, Monte Carlo samples
    "full": {"sobol": 256, "morris": 20, "monte_carlo": 1000, "resolve_top": None},
    "quick": {"sobol": 32, "morris": 4, "monte_carlo": 100, "resolve_top": local.AGREEMENT_TOP},
}


def parse(argv):
    parser = base_parser("sensitivity", __doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true",
                        help="small samples (a first look, and CI): under two minutes on two cores")
    parser.add_argument("--scheduler", metavar="ADDRESS",
                        help="run the sweeps on an existing Dask cluster (e.g. tcp://host:8786) instead of a local one; "
                             "its workers need this project installed")
    parser.add_argument("--workers", type=int, default=DEFAULT_WORKERS,
                        help=f"worker processes of the local cluster (default {DEFAULT_WORKERS})")
    parser.add_argument("--serial", action="store_true", help="run every sweep in this process, without Dask")
    parser.add_argument("--seed", type=int, default=SEED, help=f"seed of all sampling (default {SEED})")
    parser.add_argument("--sobol-samples", type=int, help="Sobol base sample N, a power of 2 (default 256; quick 32)")
    parser.add_argument("--morris-trajectories", type=int, help="Morris trajectories (default 20; quick 4)")
    parser.add_argument("--mc-samples", type=int, help="Monte Carlo samples per case (default 1000; quick 100)")
    parser.add_argument("--resolve-top", type=int, metavar="N",
                        help="re-solve the optimum only for the N largest envelope elasticities (default: every "
                             f"parameter; quick {local.AGREEMENT_TOP}, the ones the two methods are compared on)")
    parser.add_argument("--schedule", type=Path, metavar="FILE.json",
                        help="follow this exported schedule (ocp RpmSchedule JSON, e.g. results/min_time/"
                             "schedule_1800rpm.json) in the open-loop case instead of the one computed here")
    parser.add_argument("--with-controller", action="store_true",
                        help="also run the schedule with the damping controller (hydraulic drive): a 200 Hz "
                             "feedback simulation, ≈4 s a run; with --quick about 15 min on two cores")
    parser.add_argument("--exact-schedule", action="store_true",
                        help="follow the schedule's breakpoints exactly instead of on a 10 ms automation cycle "
                             "(about 3x slower per run)")
    parser.add_argument("--fresh", action="store_true", help="ignore (and delete) a checkpoint of an interrupted run")
    return parser.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    args = parse(argv)
    t_start = time.perf_counter()
    params = load_parameters(args.params)
    sizes = dict(SIZES["quick" if args.quick else "full"])
    for key, flag in (("sobol", "sobol_samples"), ("morris", "morris_trajectories"), ("monte_carlo", "mc_samples"),
                      ("resolve_top", "resolve_top")):
        if getattr(args, flag) is not None:
            sizes[key] = getattr(args, flag)
    if args.schedule:  # fail before any work if the schedule file is bad
        try:
            RpmSchedule.from_json(args.schedule)
        except ScheduleError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
    checkpoint = args.out.with_name(args.out.name + ".checkpoint")
    if args.fresh and checkpoint.exists():
        shutil.rmtree(checkpoint)
    if checkpoint.exists():
        progress(f"resuming from {checkpoint}")
    limits = Limits()

    factors = FACTORS
    sweeps, results = [], {"sobol": {}, "morris": {}, "monte_carlo": {}, "sobol_notes": {}, "sobol_censored": {}}
    mc_values, nominal, cases = {}, {}, [BASELINE]
    runner = Runner("serial" if args.serial else args.scheduler, n_workers=args.workers)
    with runner:
        progress(f"sweeps on {runner.describe()}; seed {args.seed}; checkpoint {checkpoint}")
        progress("minimum-time optimum on the nominal parameters, on a worker while the baseline sweeps run")
        pending = runner.submit(solve_optimum, params, limits)
        local_baseline = local.simulated_case(runner, BASELINE, params, checkpoint=checkpoint, progress=progress)
        sweeps += local_baseline.sweeps
        sweeps += global_and_monte_carlo(runner, BASELINE, params, sizes, args.seed, limits, checkpoint, results,
                                         mc_values, nominal)
        try:
            solution, nominal_run = pending.result()
        except (InfeasibleLimits, SolveFailed) as exc:
            print(f"error: the nominal minimum-time problem has no solution: {exc}", file=sys.stderr)
            return 3
        progress(f"optimum: {solution.lowering_time_s:.3f} s (re-simulated), parametric NLP at the nominal parameters "
                 f"{nominal_run['outputs']['final_time_s']:.3f} s")
        if args.schedule:
            schedule, source = RpmSchedule.from_json(args.schedule), f"from {args.schedule}"
        else:
            schedule, source = solution.schedule, "computed by ocp/ for these parameters"
        cycle = None if args.exact_schedule else CONTROLLER_CYCLE_S
        schedule_cases = register_schedule_cases(schedule, source=source, cycle_s=cycle,
                                                 with_controller=args.with_controller)
        cases += schedule_cases
        local_optimum = local.optimum(runner, MinimumTimeLowering(params, limits), solution, nominal_run=nominal_run,
                                      resolve_top=sizes["resolve_top"], checkpoint=checkpoint, progress=progress)
        sweeps += local_optimum.sweeps
        for case in schedule_cases:
            sweeps += global_and_monte_carlo(runner, case, params, sizes, args.seed, limits, checkpoint, results,
                                             mc_values, nominal)
    description = runner.describe()

    summary = {
        "seed": args.seed,
        "quick": bool(args.quick),
        "model": {"cable": "consistent", "unilateral": True},
        "parameters": params.to_dict(),
        "runner": description,
        "settings": {"sobol_base_samples": sizes["sobol"], "sobol_runs": sizes["sobol"] * (len(factors) + 2),
                     "morris_trajectories": sizes["morris"], "monte_carlo_samples": sizes["monte_carlo"],
                     "local_relative_step": local.RELATIVE_STEP, "sweep_tolerances": repr(Tolerances())},
        "cases": {c.name: {"description": c.description, "nominal": nominal[c.name],
                           "horizon_s": c.horizon_for(c.build_drive(params))} for c in cases},
        "pending_cases": {name: why for name, why in PENDING.items() if name not in {c.name for c in cases}},
        "overrun_factor": OVERRUN_FACTOR, "tail_s": TAIL_S, "tension_max_N": limits.tension_max_N,
        "limits": limits.to_dict(),
        "ranges": [{"name": f.name, "fields": list(f.fields), "kind": f.kind, "low": f.low, "high": f.high,
                    "range": f.range_label(), "justification": f.justification} for f in factors],
        "local_parameters": list(local.LOCAL_PARAMETERS),
        "excluded_parameters": dict(local.EXCLUDED),
        "local_normalisation": {k: f"its reference step {v} rad" for k, v in local.REFERENCE_SCALE.items()},
        "local": {BASELINE.name: local_baseline.elasticities, "min_time_optimum": local_optimum.elasticities},
        "local_nominal": {BASELINE.name: local_baseline.nominal, "min_time_optimum": local_optimum.nominal},
        "local_methods": {BASELINE.name: local_baseline.method, "min_time_optimum": local_optimum.method},
        "local_step_check": local_baseline.extra["step_check"],
        "local_agreement": {key: local_optimum.extra[key] for key in (
            "comparison", "agreement_tolerance", "ocp_final_time_s", "parametric_final_time_s", "objective_s",
            "resolved_parameters", "mesh_intervals")},
        **results,
        "failures": [f for sweep in sweeps for f in sweep.failure_report()],
        "timing": {s.name: {"runs": len(s.records), "resumed": s.resumed, "elapsed_s": s.elapsed_s,
                            "runs_per_s": (len(s.records) - s.resumed) / max(s.elapsed_s, 1e-9)} for s in sweeps},
        "total_runs": sum(len(s.records) for s in sweeps),
    }
    summary["local_agreement"]["tolerance"] = summary["local_agreement"].pop("agreement_tolerance")
    summary["local_agreement"]["all_agree"] = all(c["agree"] for c in summary["local_agreement"]["comparison"])
    summary["top_parameters"] = top_parameters(summary)
    summary["elapsed_s"] = time.perf_counter() - t_start
    summary = finite(summary)
    with results_folder(args.out) as out:
        files = make_figures(summary, mc_values, out)
        schedule.to_json(out / "schedule.json")
        write_json(out / "summary.json", summary)
        (out / "report.md").write_text(render(summary, files))
    shutil.rmtree(checkpoint, ignore_errors=True)
    progress(f"wrote {args.out} in {time.perf_counter() - t_start:.0f} s"
             + (f"; {len(summary['failures'])} failed runs listed in the report" if summary["failures"] else ""))
    return 0


def global_and_monte_carlo(runner: Runner, case, params, sizes: dict, seed: int, limits: Limits, checkpoint: Path,
                           results: dict, mc_values: dict, nominal: dict) -> list:
    """Sobol, Morris and Monte Carlo sweeps of one case; fills results, mc_values and nominal; the sweeps."""
    factors = FACTORS
    salib, make_item = salib_problem(factors), item_maker(factors, params)
    nominal[case.name] = evaluate(case, params)
    horizon = case.horizon_for(case.build_drive(params))
    task = CaseTask(case, params, Tolerances())
    context = {"case": repr(case), "base": params.to_dict()}
    sweeps = []
    for method, n in (("sobol", sizes["sobol"]), ("morris", sizes["morris"])):
        result = run_global(method, runner, f"{method}_{case.name}", salib, task, make_item, OUTPUTS, n, seed,
                            censor={"lowering_time_s": horizon}, checkpoint=checkpoint, context=context,
                            progress=progress)
        results[method][case.name] = result.indices
        if method == "sobol":
            results["sobol_notes"][case.name] = result.notes
            results["sobol_censored"][case.name] = result.censored
        sweeps.append(result.sweep)
    mc = run_monte_carlo(runner, f"monte_carlo_{case.name}", task, factors, params, sizes["monte_carlo"], seed,
                         nominal[case.name]["lowering_time_s"], limits.tension_max_N, checkpoint=checkpoint,
                         context=context, progress=progress)
    results["monte_carlo"][case.name] = flatten_probabilities(mc.summary)
    mc_values[case.name] = {key: [r.outputs[key] for r in mc.sweep.records if r.ok]
                            for key in ("peak_tension_N", "lowering_time_s")}
    sweeps.append(mc.sweep)
    return sweeps


def flatten_probabilities(mc: dict) -> dict:
    """summary.json's monte_carlo entry: each probability as a number, its 95 % interval beside it."""
    out = {}
    for key, value in mc.items():
        if key.startswith("p_") and isinstance(value, dict):
            out[key] = value["p"]
            out[f"{key}_ci"] = [value["ci_low"], value["ci_high"]]
            out[f"{key}_events"] = value["events"]
        else:
            out[key] = value
    return out


if __name__ == "__main__":
    sys.exit(main())
