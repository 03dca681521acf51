"""Closed loop against open loop on many bridges: the minimum-time optimum followed on time, the
angle-indexed schedule on measured signals (engine path; hydraulic drive with the damping loop) and the
shrinking-horizon NMPC on the EKF's estimate (both drives, each bridge against its own optimum), over the
sensitivity study's ranges, on sites and in gusts drawn in a site class, with sensor noise; and runs with an
injected instrument fault. Every case is a Monte Carlo batch on Dask.

Writes results/closed_loop/: summary.json, report.md (landing, slack, overload and time per case with 95 %
intervals, the worst bridges), landing.png, worst.png and angle_schedule.json/.csv (the PLC's table). An
interrupted run resumes from <out>.checkpoint/ (removed when the study finishes; a folder there that is not a
checkpoint is refused, never deleted).

With --case FILE (a case file, robustness.replay) it runs that one case instead and writes summary.json (case:
the run's record with its margin) and report.md; an NMPC case bounds its re-plans by their iterations (replays).

The study draws the sites itself (or runs on the paper's site with --no-sites) and runs on the default limits:
a --params file that sets the site, or has a [limits] table, is refused. Each case is given once.
"""
from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from pathlib import Path

from analysis import DEFAULT_WORKERS, Runner, run_batch, uniform_samples
from dynamics.parameters import Parameters
from ocp import MinimumTimeLowering
from robustness import FACTORS, item_maker
from robustness.closed_loop import (CLOSED_LOOP_CASES, CLOSED_LOOP_SITES, LANDING_RAD, NMPC_CASES, closed_loop_tasks,
                                    fault_items)
from robustness.replay import REPLAY_BUDGET, read_case, replay
from studies.batch_options import (add_batch_options, check_counts, finish_checkpoint, fresh_checkpoint, runs_bound,
                                   with_checkpoint)
from studies.common import base_parser, finite, load_parameters, progress, refuse_site, study_main
from studies.reports.closed_loop import render

SEED = 20261215
BRIDGES = {"full": 1000, "quick": 40}
FAULT_RUNS = {"full": 200, "quick": 12}  # runs with one injected fault, split over the two automation cases
#: the NMPC's bridges, the first of the others: on the engine path 400, so that none failing bounds the failure rate
#: below 1 % (95 % Wilson upper bound 0.95 %; 200 give 1.9 %); on the hydraulic drive 100 (~10 s a run: time)
NMPC_BRIDGES = {"full": {"nmpc_engine": 400, "nmpc_hydraulic": 100}, "quick": {"nmpc_engine": 4, "nmpc_hydraulic": 4}}

def parse(argv):
    parser = base_parser("closed_loop", "Closed loop against open loop on many bridges, sites and gusts, with "
                                        "instrument faults (results/closed_loop/).")
    parser.add_argument("--quick", action="store_true", help=f"{BRIDGES['quick']} bridges per case (a first look)")
    parser.add_argument("--bridges", type=int,
                        help=f"bridges per case, 1 to {runs_bound()[0]} (default {BRIDGES['full']})")
    parser.add_argument("--nmpc-bridges", type=int, metavar="N",
                        help=f"bridges of each NMPC case, the first N of the others (default {NMPC_BRIDGES['full']}, "
                             f"--quick {NMPC_BRIDGES['quick']})")
    parser.add_argument("--seed", type=int, default=SEED, help=f"seed of the bridges and the noise (default {SEED})")
    parser.add_argument("--faults", type=int, metavar="N",
                        help=f"runs with an injected fault, 0 (none) to {runs_bound()[0]} (default "
                             f"{FAULT_RUNS['full']}, --quick {FAULT_RUNS['quick']})")
    parser.add_argument("--no-sites", action="store_true",
                        help="every bridge on the paper's level, rigid, windless site (default: sites and gusts drawn "
                             "in robustness.closed_loop.CLOSED_LOOP_SITES)")
    parser.add_argument("--cases", nargs="+", choices=list(CLOSED_LOOP_CASES), default=list(CLOSED_LOOP_CASES),
                        help="the cases to run, each once (default all)")
    parser.add_argument("--case", type=Path, metavar="FILE",
                        help="run only this case file (robustness.replay: a case, bridge, site, seeds, fault)")
    add_batch_options(parser, DEFAULT_WORKERS)
    args = parser.parse_args(argv)
    shaping = {"--quick": args.quick, "--bridges": args.bridges is not None, "--faults": args.faults is not None,
               "--nmpc-bridges": args.nmpc_bridges is not None, "--no-sites": args.no_sites,
               "--params": args.params is not None, "--cases": args.cases != list(CLOSED_LOOP_CASES),
               "--seed": args.seed != SEED}
    given = [flag for flag, set_ in shaping.items() if set_]
    if args.case is not None and given:
        parser.error(f"--case runs its file's one case: {', '.join(given)} would be ignored; give --case alone")
    args.bridges = BRIDGES["quick" if args.quick else "full"] if args.bridges is None else args.bridges
    args.faults = FAULT_RUNS["quick" if args.quick else "full"] if args.faults is None else args.faults
    given = args.nmpc_bridges
    check_counts(parser, [("--bridges", args.bridges, 1, *runs_bound()), ("--seed", args.seed, 0, None, ""),
                          ("--faults", args.faults, 0, *runs_bound()),
                          ("--nmpc-bridges", 1 if given is None else given, 1, None, "")])
    repeated = sorted({case for case in args.cases if args.cases.count(case) > 1})
    if repeated:
        parser.error(f"--cases: {', '.join(repeated)} given more than once; each case runs once, give it once")
    if given is not None and given > args.bridges:
        parser.error(f"--nmpc-bridges {given}: at most --bridges ({args.bridges}): they are its first")
    args.nmpc_bridges = {case: min(n if given is None else given, args.bridges)
                         for case, n in NMPC_BRIDGES["quick" if args.quick else "full"].items()}
    if args.faults and not {"angle_engine", "angle_hydraulic"} & set(args.cases):
        parser.error(f"--faults {args.faults}: faults are injected into the automation's instruments; add "
                     "angle_engine or angle_hydraulic to --cases, or give --faults 0")
    return with_checkpoint(parser, args)

@dataclass
class ClosedLoopResult:
    """The study's summary (summary.json) and the schedules it wrote beside it."""

    summary: dict
    angle_schedule: object
    tasks: dict

def run(args) -> ClosedLoopResult:
    """The nominal optimum, then every case's Monte Carlo batch over the same bridges."""
    t_start = time.perf_counter()
    if args.case is not None:
        return run_case(args.case, t_start)
    params: Parameters = load_parameters(args.params)
    refuse_site(params, args.params, "the closed-loop study draws the sites itself (robustness.closed_loop."
                                     "CLOSED_LOOP_SITES), or runs on the paper's site with --no-sites: give the "
                                     "bridge on a level, rigid, windless site")
    progress("nominal optimum and its angle-indexed schedule")
    solution = MinimumTimeLowering(params).solve()
    tasks = closed_loop_tasks(solution)
    make = item_maker(FACTORS, params)
    rows = uniform_samples(FACTORS, args.bridges + args.faults, args.seed)
    sites = CLOSED_LOOP_SITES.gust_items(args.bridges + args.faults, args.seed)
    items = [{**make(row), "seed": k, **({} if args.no_sites else {"site": site})}
             for k, (row, site) in enumerate(zip(rows, sites))]
    bridges, faulty = items[:args.bridges], fault_items(items[args.bridges:], args.seed + 1)
    fresh_checkpoint(args)
    cases, faults = {}, []
    context = {"base": params.to_dict(), "seed": args.seed, "sites": not args.no_sites}
    with Runner("serial" if args.serial else args.scheduler, n_workers=args.workers) as runner:
        description = runner.describe()
        for case in args.cases:
            these = bridges[:args.nmpc_bridges[case]] if case in NMPC_CASES else bridges
            sweep = run_batch(runner, case, tasks[case], these, checkpoint=args.checkpoint,
                              context={**context, "case": case}, chunk_size=2, progress=progress)
            cases[case] = [{**r.inputs, **(r.outputs or {"error": r.error, "landed": False})} for r in sweep.records]
        automated = [c for c in args.cases if c in ("angle_engine", "angle_hydraulic")]
        for k, case in enumerate(automated if faulty else []):
            share = faulty[k::len(automated)]
            sweep = run_batch(runner, f"faults_{case}", tasks[case], share, checkpoint=args.checkpoint,
                              context={**context, "case": case, "faults": True}, chunk_size=2, progress=progress)
            faults += [{**r.inputs, "case": case, **(r.outputs or {"error": r.error})} for r in sweep.records]
    return ClosedLoopResult(finite({
        "parameters": params.to_dict(), "limits": solution.schedule.limits.to_dict(), "seed": args.seed,
        "bridges": args.bridges, "nmpc_bridges": args.nmpc_bridges, "runner": description, "landing_rad": LANDING_RAD,
        "factors": [{"name": f.name, "kind": f.kind, "low": f.low, "high": f.high} for f in FACTORS],
        "nominal_optimum_s": solution.lowering_time_s, "cases": cases, "faults": faults,
        "sites": None if args.no_sites else {"class": CLOSED_LOOP_SITES.describe()},
        "descriptions": {c: CLOSED_LOOP_CASES[c] for c in args.cases}, "elapsed_s": time.perf_counter() - t_start,
    }), tasks["angle_engine"].angle, tasks)

def run_case(path: Path, t_start: float) -> ClosedLoopResult:
    """The case file's one run (its NMPC re-plans bounded by their iterations, so that it replays exactly)."""
    case = read_case(path)
    progress(f"case {path}: {case.case}")
    record = {"controller": case.case, **replay(case)}
    return ClosedLoopResult(finite({"case": record, "case_file": str(path), "replan_budget": REPLAY_BUDGET,
                                    "parameters": case.base.to_dict(), "limits": case.limits.to_dict(),
                                    "turbulence": case.turbulence.to_dict(), "landing_rad": case.landing_rad,
                                    "elapsed_s": time.perf_counter() - t_start}), None, {})

def finish(args) -> None:
    """After a batch, its checkpoint is deleted; a case run leaves an interrupted batch's checkpoint as it was."""
    if args.case is None:
        finish_checkpoint(args)

def main(argv: list[str] | None = None) -> int:
    return study_main("closed_loop", argv, parse, run, render, finish=finish)

if __name__ == "__main__":
    sys.exit(main())
