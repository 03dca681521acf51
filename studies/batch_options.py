"""The options of a study that runs batches on Dask (--scheduler, --workers, --serial, --fresh), their bounds,
and its checkpoint folder.

The checkpoint is the folder <out>.checkpoint, which carries its own marker (`analysis.CHECKPOINT_MARKER`): a
file or a folder of other files there is refused before any work, and is neither used nor deleted (on
finishing, or with --fresh). Every count of runs is bounded by `MAX_RUNS`, the workers by the cores.
"""
from __future__ import annotations

import argparse

from analysis.batch import MAX_WORKERS_PER_CORE, check_scheduler, checked_checkpoint, max_workers, remove_checkpoint
from analysis.errors import AnalysisError

#: The most runs a sweep may have: a run is a simulation (or a solve) of a second or more on one core, so this
#: is already a day's work of a workstation; a larger study is split over several seeds.
MAX_RUNS = 100_000


def add_batch_options(parser: argparse.ArgumentParser, default_workers: int) -> None:
    """The options of a study that runs batches on Dask: --scheduler, --workers, --serial, --fresh."""
    parser.add_argument("--scheduler", metavar="ADDRESS",
                        help="run the sweeps on an existing Dask cluster (tcp://HOST:PORT, checked to answer before "
                             "any work) instead of a local one; its workers need this project installed")
    parser.add_argument("--workers", type=int,
                        help=f"worker processes of the local cluster, 1 to {MAX_WORKERS_PER_CORE} per core "
                             f"(default {default_workers})")
    parser.add_argument("--serial", action="store_true",
                        help="run every sweep in this process, without Dask (not with --scheduler or --workers)")
    parser.add_argument("--fresh", action="store_true",
                        help="ignore (and delete) the checkpoint <out>.checkpoint of an interrupted run; a folder "
                             "there that is not a checkpoint is never deleted")
    parser.set_defaults(default_workers=default_workers)


def check_counts(parser: argparse.ArgumentParser, counts: list[tuple[str, int, int, int | None, str]]) -> None:
    """Each (flag, value, least, most, why) within its bounds (most None: unbounded; `why` says why a count is
    bounded), or exit 2 naming the flag."""
    for flag, value, least, most, why in counts:
        if value < least:
            parser.error(f"{flag}: at least {least}, got {value}")
        if most is not None and value > most:
            parser.error(f"{flag}: at most {most} ({why}), got {value}")


def runs_bound(runs_per_unit: int = 1) -> tuple[int, str]:
    """The most of a count whose every unit costs `runs_per_unit` runs of a sweep, and why (`MAX_RUNS`)."""
    per = f", {runs_per_unit} runs each" if runs_per_unit > 1 else ""
    return MAX_RUNS // runs_per_unit, (f"at most {MAX_RUNS} runs a sweep{per}: a day's work of a workstation")


def with_checkpoint(parser: argparse.ArgumentParser, args: argparse.Namespace) -> argparse.Namespace:
    """The batch options checked (--serial alone, --workers within the cores, --scheduler answering) and --out
    made absolute, with beside it the checkpoint folder <out>.checkpoint (absent or a checkpoint: refused
    otherwise, before any work)."""
    if args.serial and (args.scheduler is not None or args.workers is not None):
        given = "--scheduler" if args.scheduler is not None else "--workers"
        parser.error(f"--serial runs in this process, without Dask: {given} would be ignored; give one of them")
    args.workers = args.default_workers if args.workers is None else args.workers
    if args.workers < 1:
        parser.error(f"--workers: at least 1, got {args.workers}")
    if args.workers > max_workers():
        parser.error(f"--workers: at most {max_workers()} ({MAX_WORKERS_PER_CORE} per core of this machine: more "
                     f"only take memory and time to start), got {args.workers}")
    if args.scheduler is not None:
        try:
            check_scheduler(args.scheduler)
        except AnalysisError as exc:
            parser.error(f"--{exc}")
    args.out = args.out.absolute()
    args.checkpoint = checked_checkpoint(args.out.with_name(args.out.name + ".checkpoint"))
    return args


def fresh_checkpoint(args: argparse.Namespace) -> None:
    """With --fresh, delete the checkpoint of an interrupted run (only if it is one)."""
    if args.fresh:
        remove_checkpoint(args.checkpoint)


def finish_checkpoint(args: argparse.Namespace) -> None:
    """After the result is written, delete the checkpoint (only if it is one)."""
    remove_checkpoint(args.checkpoint)
