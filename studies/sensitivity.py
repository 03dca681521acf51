"""Sensitivity and robustness of the span lowering: local elasticities, Sobol/Morris indices and Monte Carlo
failure probabilities, every sweep a batch of simulations on Dask.

Writes results/sensitivity/: summary.json, report.md, tornado_<output>.png, sobol_<case>.png,
histograms_<case>.png and schedule.json (the minimum-time schedule the open-loop case follows).
An interrupted run resumes from <out>.checkpoint/ (removed when the study finishes; a folder there that is not a
checkpoint is refused, never deleted). The study runs on the default limits: a [limits] table in --params is
refused. Every sample size is bounded by the runs a sweep may have (`studies.common.MAX_RUNS`).
"""
from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from pathlib import Path

from analysis import DEFAULT_WORKERS, Runner, run_global, run_monte_carlo, salib_problem
from dynamics import DEFAULT_VARIANT, Tolerances
from ocp import EngineRpmSchedule, Limits, RpmSchedule
from robustness import FACTORS, item_maker, local
from robustness.cases import (CONTROLLER_CYCLE_S, OUTPUTS, OVERRUN_FACTOR, TAIL_S, CaseTask, baseline_case, evaluate,
                              schedule_cases)
from robustness.monte_carlo import flatten_probabilities, robustness
from robustness.optimum import OptimumSpec, solve_optimum
from studies.batch_options import (add_batch_options, check_counts, finish_checkpoint, fresh_checkpoint, runs_bound,
                                   with_checkpoint)
from studies.common import base_parser, finite, load_parameters, progress, study_main
from studies.reports.sensitivity import PENDING, render, top_parameters

SEED = 20261212
SIZES = {  # sample sizes: Sobol base sample N (N·(D + 2) runs), Morris trajectories, Monte Carlo samples
    "full": {"sobol": 256, "morris": 20, "monte_carlo": 1000, "resolve_top": None},
    "quick": {"sobol": 32, "morris": 4, "monte_carlo": 100, "resolve_top": local.AGREEMENT_TOP},
}


def parse(argv):
    parser = base_parser("sensitivity", __doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true",
                        help="small samples (a first look, and CI): under two minutes on two cores")
    add_batch_options(parser, DEFAULT_WORKERS)
    parser.add_argument("--seed", type=int, default=SEED, help=f"seed of all sampling (default {SEED})")
    parser.add_argument("--sobol-samples", type=int,
                        help=f"Sobol base sample N, a power of 2 up to {runs_bound(len(FACTORS) + 2)[0]} (N·(D + 2) "
                             "runs; default 256; quick 32)")
    parser.add_argument("--morris-trajectories", type=int,
                        help=f"Morris trajectories, 2 to {runs_bound(len(FACTORS) + 1)[0]} (default 20; quick 4)")
    parser.add_argument("--mc-samples", type=int,
                        help=f"Monte Carlo samples per case, 1 to {runs_bound()[0]} (default 1000; quick 100)")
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
    args = parser.parse_args(argv)
    args.sizes = dict(SIZES["quick" if args.quick else "full"])
    for key, flag in (("sobol", "sobol_samples"), ("morris", "morris_trajectories"), ("monte_carlo", "mc_samples"),
                      ("resolve_top", "resolve_top")):
        if getattr(args, flag) is not None:
            args.sizes[key] = getattr(args, flag)
    sobol = args.sizes["sobol"]
    if sobol < 2 or sobol & (sobol - 1):  # every size is checked here, before any work
        parser.error(f"--sobol-samples: a power of 2 (2, 4, 8, ..., the Saltelli base sample), got {sobol}")
    check_counts(parser, [
        ("--sobol-samples", sobol, 2, *runs_bound(len(FACTORS) + 2)),
        ("--morris-trajectories", args.sizes["morris"], 2, *runs_bound(len(FACTORS) + 1)),
        ("--mc-samples", args.sizes["monte_carlo"], 1, *runs_bound()),
        ("--resolve-top", 1 if args.sizes["resolve_top"] is None else args.sizes["resolve_top"], 1, None, ""),
        ("--seed", args.seed, 0, None, "")])
    return with_checkpoint(parser, args)


@dataclass
class SensitivityResult:
    """The study's summary (summary.json), the Monte Carlo values its histograms draw, the schedule followed."""

    summary: dict
    mc_values: dict[str, dict[str, list]]
    schedule: RpmSchedule


def run(args) -> SensitivityResult:
    """Every sweep of the study; raises InfeasibleLimits or SolveFailed if the nominal optimum has no solution."""
    t_start = time.perf_counter()
    params, limits, sizes = load_parameters(args.params), Limits(), args.sizes
    followed = RpmSchedule.from_json(args.schedule) if args.schedule else None  # a bad file fails before any work
    cycle = None if args.exact_schedule else CONTROLLER_CYCLE_S
    if followed is not None:
        EngineRpmSchedule.of(followed, cycle).times_s()  # breakpoints closer than the cycle: refused now
    fresh_checkpoint(args)
    if args.checkpoint.exists():
        progress(f"resuming from {args.checkpoint}")
    baseline = baseline_case()
    sweeps, results, mc_values, nominal, cases = [], {"sobol": {}, "morris": {}, "monte_carlo": {}, "sobol_notes": {},
                                                      "sobol_censored": {}}, {}, {}, [baseline]
    runner = Runner("serial" if args.serial else args.scheduler, n_workers=args.workers)
    spec = OptimumSpec(params, limits)
    with runner:
        progress(f"sweeps on {runner.describe()}; seed {args.seed}; checkpoint {args.checkpoint}")
        progress("minimum-time optimum on the nominal parameters, on a worker while the baseline sweeps run")
        pending = runner.submit(solve_optimum, spec)
        local_baseline = local.simulated_case(runner, baseline, params, checkpoint=args.checkpoint, progress=progress)
        sweeps += local_baseline.sweeps
        study = dict(runner=runner, params=params, sizes=sizes, seed=args.seed, limits=limits,
                     checkpoint=args.checkpoint, results=results, mc_values=mc_values, nominal=nominal)
        sweeps += global_and_monte_carlo(baseline, **study)
        solution, gradient = pending.result()
        progress(f"optimum: {solution.lowering_time_s:.3f} s (re-simulated)")
        schedule, source = ((followed, f"from {args.schedule}") if followed else
                            (solution.schedule, "computed by ocp/ for these parameters"))
        more = schedule_cases(schedule, source=source, cycle_s=cycle, with_controller=args.with_controller)
        cases += more
        local_optimum = local.optimum(runner, spec, solution, gradient, resolve_top=sizes["resolve_top"],
                                      checkpoint=args.checkpoint, progress=progress)
        sweeps += local_optimum.sweeps
        for case in more:
            sweeps += global_and_monte_carlo(case, **study)
        description = runner.describe()
    agreement = {**{k: local_optimum.details[k] for k in ("comparison", "final_time_s", "objective_s",
                                                          "resolved_parameters", "mesh_intervals")},
                 "tolerance": local_optimum.details["agreement_tolerance"]}
    agreement["all_agree"] = all(c["agree"] for c in agreement["comparison"])
    summary = {
        "seed": args.seed, "quick": bool(args.quick), "model": DEFAULT_VARIANT.as_dict(),
        "parameters": params.to_dict(), "runner": description,
        "settings": {"sobol_base_samples": sizes["sobol"], "sobol_runs": sizes["sobol"] * (len(FACTORS) + 2),
                     "morris_trajectories": sizes["morris"], "monte_carlo_samples": sizes["monte_carlo"],
                     "local_relative_step": local.RELATIVE_STEP, "sweep_tolerances": repr(Tolerances())},
        "cases": {c.name: {"description": c.description, "nominal": nominal[c.name],
                           "horizon_s": c.horizon_for(c.build_drive(params))} for c in cases},
        "pending_cases": {name: why for name, why in PENDING.items() if name not in {c.name for c in cases}},
        "overrun_factor": OVERRUN_FACTOR, "tail_s": TAIL_S, "tension_max_N": limits.tension_max_N,
        "limits": limits.to_dict(),
        "ranges": [{"name": f.name, "fields": list(f.fields), "kind": f.kind, "low": f.low, "high": f.high,
                    "range": f.range_label(), "justification": f.justification} for f in FACTORS],
        "local_parameters": list(local.LOCAL_PARAMETERS), "excluded_parameters": dict(local.EXCLUDED),
        "local_normalisation": {k: f"its reference step {v} rad" for k, v in local.REFERENCE_SCALE.items()},
        "local": {baseline.name: local_baseline.elasticities, "min_time_optimum": local_optimum.elasticities},
        "local_nominal": {baseline.name: local_baseline.nominal, "min_time_optimum": local_optimum.nominal},
        "local_methods": {baseline.name: local_baseline.method, "min_time_optimum": local_optimum.method},
        "local_step_check": local_baseline.details["step_check"], "local_agreement": agreement, **results,
        "failures": [f for sweep in sweeps for f in sweep.failure_report()],
        "timing": {s.name: {"runs": len(s.records), "resumed": s.resumed, "elapsed_s": s.elapsed_s,
                            "runs_per_s": (len(s.records) - s.resumed) / max(s.elapsed_s, 1e-9)} for s in sweeps},
        "total_runs": sum(len(s.records) for s in sweeps),
    }
    summary["top_parameters"] = top_parameters(summary)
    summary["elapsed_s"] = time.perf_counter() - t_start
    return SensitivityResult(finite(summary), mc_values, schedule)


def global_and_monte_carlo(case, *, runner, params, sizes: dict, seed: int, limits: Limits, checkpoint: Path,
                           results: dict, mc_values: dict, nominal: dict) -> list:
    """Sobol, Morris and Monte Carlo sweeps of one case; fills results, mc_values and nominal; the sweeps."""
    salib, make_item = salib_problem(FACTORS), item_maker(FACTORS, params)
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
    mc = run_monte_carlo(runner, f"monte_carlo_{case.name}", task, FACTORS, make_item, sizes["monte_carlo"], seed,
                         checkpoint=checkpoint, context=context, progress=progress)
    summary = robustness(mc.sweep, nominal[case.name]["lowering_time_s"], limits.tension_max_N)
    results["monte_carlo"][case.name] = flatten_probabilities({**summary, "seed": seed})
    mc_values[case.name] = {key: [r.outputs[key] for r in mc.sweep.records if r.ok]
                            for key in ("peak_tension_N", "lowering_time_s")}
    sweeps.append(mc.sweep)
    return sweeps


def main(argv: list[str] | None = None) -> int:
    return study_main("sensitivity", argv, parse, run, render, finish=finish_checkpoint)


if __name__ == "__main__":
    sys.exit(main())
