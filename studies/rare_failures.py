"""Rare failures of the closed loop: the worst case of each controller found by a global search beside the worst of
a plain Monte Carlo with as many runs, the probability of a failure (robustness margin < 0) by subset simulation
checked against crude Monte Carlo on a case made to fail often, and the degraded-mode matrix (every single
instrument fault, at instants over the lowering, on both drives, and two faults at once).

Writes results/rare_failures/: summary.json (its contract in docs/rare_failures.md), report.md, the worst cases as
case files (cases/*.json: `studies/closed_loop.py --case FILE` replays each, the same margin), margins.png,
worst_case.png and search.png. Every batch runs on Dask; an interrupted run resumes from <out>.checkpoint/.
"""
from __future__ import annotations

import sys
import time
from dataclasses import dataclass

import numpy as np

from analysis import (DEFAULT_WORKERS, Runner, counts_consistent, crude_monte_carlo, falsify, intervals_agree,
                      monte_carlo_worst, run_batch, series_subset_simulation)
from ocp import MinimumTimeLowering
from robustness.closed_loop import closed_loop_tasks
from robustness.margins import MARGIN_REQUIREMENTS
from robustness.rare_failures import (HELD_BY_THE_DRIVE, RareFailureSpace, degraded_items, degraded_rows,
                                     estimate_inputs, estimate_item, replayable)
from studies.batch_options import add_batch_options, check_counts, finish_checkpoint, fresh_checkpoint, with_checkpoint
from studies.common import base_parser, finite, load_parameters, progress, refuse_site, study_main
from studies.reports.rare_failures import render

SEED = 20261221
CONTROLLERS = ("angle_engine", "angle_hydraulic", "nmpc_engine")
MATRIX = ("angle_engine", "angle_hydraulic")  # the degraded matrix's controllers always (an NMPC studied joins them)
#: The runs of each part by controller kind (angle schedule: ~0.15 s a run, NMPC: ~1.1 s).
#: "screen"/"level": the series estimate's samples a level in each requirement's screening (None: the most whose
#: levels all reach the floor within "simulations") and in a refinement (docs/rare_failures.md).
BUDGETS = {
    "quick": {"search": {"angle": 150, "nmpc": 12}, "screen": {"angle": 100, "nmpc": 20},
              "level": {"angle": 150, "nmpc": 20}, "p0": {"angle": 0.1, "nmpc": 0.5},
              "simulations": {"angle": 1000, "nmpc": 20}, "validation_mc": 600, "validation_screen": 100,
              "validation_level": 150, "validation_simulations": 1000, "degraded_instants": 3, "degraded_bridges": 1},
    "full": {"search": {"angle": 2000, "nmpc": 200}, "screen": {"angle": None, "nmpc": None},
             "level": {"angle": 2000, "nmpc": 2000}, "p0": {"angle": 0.1, "nmpc": 0.1},
             "simulations": {"angle": 20000, "nmpc": 20000}, "validation_mc": 5000, "validation_screen": 200,
             "validation_level": 500, "validation_simulations": 4000, "degraded_instants": 8, "degraded_bridges": 4},
}
#: The estimate's resolution: a requirement whose levels' estimate reaches it is reported as bounded by it.
PROBABILITY_FLOOR = 1e-5
#: The case made to fail often: the angle schedule on the engine path, with every requirement tightened by this
#: much of its scale (a failure is margin < VALIDATION_MARGIN), so that crude Monte Carlo sees ~1 % failures.
VALIDATION = ("angle_engine", 0.03)


def parse(argv):
    parser = base_parser("rare_failures", "Worst cases by search, failure probabilities by subset simulation and the "
                                          "degraded-mode matrix of the closed loop (results/rare_failures/).")
    parser.add_argument("--quick", action="store_true", help="small budgets: a first look in under 10 minutes")
    parser.add_argument("--seed", type=int, default=SEED, help=f"seed of every draw and search (default {SEED})")
    parser.add_argument("--controllers", nargs="+", choices=CONTROLLERS + ("nmpc_hydraulic",), default=list(CONTROLLERS),
                        help=f"the controllers, each once (default {' '.join(CONTROLLERS)})")
    add_batch_options(parser, DEFAULT_WORKERS)
    args = parser.parse_args(argv)
    check_counts(parser, [("--seed", args.seed, 0, 2 ** 32 - 1000, "the searches' seeds are 32-bit")])
    repeated = sorted({c for c in args.controllers if args.controllers.count(c) > 1})
    if repeated:
        parser.error(f"--controllers: {', '.join(repeated)} given more than once; give each once")
    args.budget = BUDGETS["quick" if args.quick else "full"]
    return with_checkpoint(parser, args)


@dataclass
class RareFailureResult:
    """The study's summary, the tasks its worst cases re-run on and their items (for the case files and figures)."""

    summary: dict
    tasks: dict
    worst_items: dict
    base: object


def _kind(controller: str) -> str:
    return "nmpc" if controller.startswith("nmpc") else "angle"

def _requirements(name: str) -> dict:
    """The requirements estimated for a controller and those its drive holds (watched: `HELD_BY_THE_DRIVE`)."""
    held = HELD_BY_THE_DRIVE.get(name, ())
    return {"components": tuple(r for r in MARGIN_REQUIREMENTS if r not in held), "watched": held}


def _controller(runner, name, task, budget, seed, checkpoint, base) -> tuple[dict, dict | None]:
    """One controller: its search and a Monte Carlo with the same runs, its failure probability."""
    kind = _kind(name)
    searched = RareFailureSpace(base, fault=True)
    space = RareFailureSpace(base)  # the probability: over the random inputs, without a fault
    common = {"checkpoint": checkpoint, "progress": progress}
    progress(f"{name}: search ({budget['search'][kind]} runs over {searched.dimension} inputs)")
    search = falsify(runner, f"{name}_search", task, searched.dimension, searched.item,
                     budget=budget["search"][kind], seed=seed, **common)
    mc = monte_carlo_worst(runner, f"{name}_mc", task, searched.dimension, searched.item, n=budget["search"][kind],
                           seed=seed + 1, **common)
    progress(f"{name}: subset simulation by requirement ({budget['screen'][kind] or 'as the budget pays'} a level, "
             f"{budget['level'][kind]} refined, at most {budget['simulations'][kind]})")
    ss = series_subset_simulation(runner, f"{name}_ss", task, **estimate_inputs(space), **_requirements(name),
                                  screen_per_level=budget["screen"][kind], n_per_level=budget["level"][kind],
                                  p0=budget["p0"][kind], max_simulations=budget["simulations"][kind],
                                  probability_floor=PROBABILITY_FLOOR, seed=seed + 2, **common)
    found = [r for r in (search, mc) if r.best_value is not None]  # None: every run refused or failed
    worst = min(found, key=lambda r: r.best_value) if found else search
    worst_item = searched.item(worst.best_u) if found else None
    rare = {} if ss.worst_u is None else {"rare": estimate_item(space, ss.worst_u)}
    started = mc.values[np.isfinite(mc.values)]  # the plain runs the estimate did not use (a refused start: NaN)
    failures = int(np.sum(started < 0.0))
    first = np.min([r.values[:ss.screen_per_level] for r in ss.screening.values()], axis=0)  # NaN: refused
    return {"name": name, "method": "subset_simulation", "estimate": "series", "probability": ss.probability,
            "probability_low": ss.probability_low, "cov": ss.cov, "ci95": list(ss.ci95), "converged": ss.resolved,
            "screen_per_level": ss.screen_per_level, "sampler": estimate_inputs(space)["sampler"],
            "requirements": [{"requirement": c, "probability": r.probability, "cov": r.cov, "ci95": list(r.ci95),
                              "stop": r.stop, "levels": list(r.levels), "moves": list(r.moves),
                              "simulations": r.simulations, "refined": c in ss.refined} for c, r in ss.components.items()],
            "watched": [{"requirement": c, "least_margin": v} for c, v in ss.watched.items()],
            "rare_event_worst": {"margin": ss.worst_value, "binding": (ss.worst_outputs or {}).get("binding"),
                                 "case_file": f"cases/{name}_rare_worst.json" if rare else None},
            "simulations": ss.simulations, "interlock_refusals": ss.refusals, "errors": ss.errors,
            "worst_case": {"margin": worst.best_value, "case_file": f"cases/{name}_worst.json" if found else None,
                           "found_by": worst.method, "found_after": worst.found_after,
                           "binding": (worst.best_outputs or {}).get("binding"),
                           "search_margin": search.best_value, "evaluations": search.evaluations},
            "monte_carlo_worst_margin": mc.best_value, "monte_carlo_failures": failures,
            "monte_carlo_started": int(started.size),
            "consistent_with_monte_carlo": counts_consistent(ss.probability, failures, int(started.size)),
            "search": {"running_minimum": search.running_minimum().tolist(),
                       "monte_carlo_running_minimum": mc.running_minimum().tolist(),
                       "refusals": search.refusals, "errors": search.errors},
            "margins_sampled": [float(v) for v in first if np.isfinite(v)]}, \
        {"worst": worst_item, **rare}


def _degraded(runner, tasks, base, budget, seed, checkpoint) -> list[dict]:
    """Every single fault at instants over the lowering on both drives, and two faults at once: how each ended."""
    items = degraded_items(RareFailureSpace(base), budget["degraded_bridges"], budget["degraded_instants"], seed)
    records = []
    for case in tasks:
        sweep = run_batch(runner, f"degraded_{case}", tasks[case], items, checkpoint=checkpoint,
                          context={"case": case, "degraded": True}, chunk_size=2, progress=progress)
        records += [{**r.inputs, "case": case, **(r.outputs or {"error": r.error})} for r in sweep.records]
    return degraded_rows([r for r in records if "error" not in r]) + [
        {"fault": "error", "drive": r["case"], "error": r["error"]} for r in records if "error" in r]


def _validation(runner, task, base, budget, seed, checkpoint) -> dict:
    """Subset simulation against crude Monte Carlo where failures are frequent enough for both."""
    case, margin = VALIDATION
    space = RareFailureSpace(base)
    common = {"threshold": margin, "checkpoint": checkpoint, "progress": progress}
    progress(f"validation on {case}, margin < {margin}")
    mc = crude_monte_carlo(runner, "validation_mc", task, space.dimension, space.item, n=budget["validation_mc"],
                           seed=seed + 3, key="margin", **common)
    ss = series_subset_simulation(runner, "validation_ss", task, **estimate_inputs(space), **_requirements(case),
                                  screen_per_level=budget["validation_screen"], n_per_level=budget["validation_level"],
                                  max_simulations=budget["validation_simulations"], seed=seed + 4, **common)
    return {"case": f"{case}, every requirement tightened by {margin} of its scale (margin < {margin})",
            "crude_mc_probability": mc.probability, "crude_mc_ci95": list(mc.ci95), "crude_mc_simulations": mc.simulations,
            "rare_event_probability": ss.probability, "rare_event_probability_low": ss.probability_low,
            "rare_event_ci95": list(ss.ci95),
            "rare_event_simulations": ss.simulations, "agree": intervals_agree(mc, ss)}


def run(args) -> RareFailureResult:
    """The nominal optimum and the tasks, then each controller, the validation and the degraded modes."""
    t_start = time.perf_counter()
    params = load_parameters(args.params)
    refuse_site(params, args.params, "the study draws the sites itself (robustness.closed_loop.CLOSED_LOOP_SITES): "
                                     "give the bridge on a level, rigid, windless site")
    progress("nominal optimum and the controllers")
    solution = MinimumTimeLowering(params).solve()
    tasks = {c: replayable(t) for c, t in closed_loop_tasks(solution, tuple(set(args.controllers) | set(MATRIX))).items()}
    fresh_checkpoint(args)
    controllers, worst_items = [], {}
    with Runner("serial" if args.serial else args.scheduler, n_workers=args.workers) as runner:
        description = runner.describe()
        for k, name in enumerate(args.controllers):
            row, worst_items[name] = _controller(runner, name, tasks[name], args.budget, args.seed + 10 * k,
                                                 args.checkpoint, params)
            controllers.append(row)
        validation = _validation(runner, tasks[VALIDATION[0]], params, args.budget, args.seed, args.checkpoint)
        degraded = _degraded(runner, {c: t for c, t in tasks.items() if c in MATRIX or c in args.controllers}, params,
                             args.budget, args.seed, args.checkpoint)
    return RareFailureResult(finite({
        "seed": args.seed, "budget": "quick" if args.quick else "full", "budgets": args.budget, "runner": description,
        "parameters": params.to_dict(), "limits": solution.schedule.limits.to_dict(),
        "space": RareFailureSpace(params, fault=True).describe(), "probability_floor": PROBABILITY_FLOOR,
        "controllers": controllers,
        "validation": validation, "degraded": degraded, "elapsed_s": time.perf_counter() - t_start}),
        tasks, worst_items, params)


def main(argv: list[str] | None = None) -> int:
    return study_main("rare_failures", argv, parse, run, render, finish=finish_checkpoint)


if __name__ == "__main__":
    sys.exit(main())
