"""What every study shares: command-line options, parameter loading, the one `study_main`, error exit codes
and result writing that can never lose an earlier result.

Exit codes (docs/reliability.md): 0 done; 2 bad input or infeasible limits (a flag, a file, --out, a size:
one line naming it, before any work); 3 a solver or integrator failure (with its status); 130 interrupted
(Ctrl-C; a sweep resumes from its checkpoint); 1 only for a bug (a traceback: please report it).
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np

from analysis.errors import AnalysisError
from dynamics.errors import InputError, LoweringError
from studies.results import checked_out, results_folder
from dynamics.parameters import DEFAULT, Parameters

REPO_ROOT = Path(__file__).resolve().parent.parent


class _Parser(argparse.ArgumentParser):
    """argparse with a bad flag told in one line (no usage block) and exit code 2, like every other bad input."""

    def error(self, message: str):
        self.exit(2, f"error: {self.prog}: {message} (--help lists the options)\n"
                     "nothing written; an earlier result in --out is unchanged\n")


def base_parser(study: str, description: str) -> argparse.ArgumentParser:
    """An argument parser with the options every study takes: --params and --out."""
    parser = _Parser(prog=f"studies/{study}.py", description=description)
    parser.add_argument("--params", type=Path, metavar="FILE.toml",
                        help="parameter file (TOML, [parameters] table); default: Table 1 and the documented assumptions")
    parser.add_argument("--out", type=Path, default=REPO_ROOT / "results" / study,
                        help=f"output folder (default: results/{study})")
    return parser


def add_batch_options(parser: argparse.ArgumentParser, default_workers: int) -> None:
    """The options of a study that runs batches on Dask: --scheduler, --workers, --serial, --fresh."""
    parser.add_argument("--scheduler", metavar="ADDRESS",
                        help="run the sweeps on an existing Dask cluster (e.g. tcp://host:8786) instead of a local one; "
                             "its workers need this project installed")
    parser.add_argument("--workers", type=int, default=default_workers,
                        help=f"worker processes of the local cluster (default {default_workers})")
    parser.add_argument("--serial", action="store_true", help="run every sweep in this process, without Dask")
    parser.add_argument("--fresh", action="store_true", help="ignore (and delete) a checkpoint of an interrupted run")


def with_checkpoint(args: argparse.Namespace) -> argparse.Namespace:
    """--out made absolute, and beside it the checkpoint folder <out>.checkpoint of an interrupted run."""
    args.out = args.out.absolute()
    args.checkpoint = args.out.with_name(args.out.name + ".checkpoint")
    return args


def load_parameters(path: Path | None) -> Parameters:
    """The parameters of --params, or the defaults; a bad file raises its `ParameterError` (an InputError)."""
    return DEFAULT if path is None else Parameters.from_toml(path)


def error_exit_code(exc: LoweringError | AnalysisError) -> int:
    """Print "error: <message>" on stderr; the exit code: 2 for bad input, 3 for a failed computation."""
    print(f"error: {exc}\nnothing written; an earlier result in --out is unchanged", file=sys.stderr)
    return 2 if isinstance(exc, (InputError, AnalysisError)) else 3


def study_main(argv: list[str] | None, parse: Callable[[list[str] | None], Any], run: Callable[[Any], Any],
               render: Callable[[Any, Path], None], finish: Callable[[Any], None] | None = None) -> int:
    """Every study's main: parse the flags, check --out, run, render into a folder that replaces --out, then
    `finish(config)` (e.g. remove a checkpoint); the exit code of the module docstring (bad input and
    failures as one line on stderr, no traceback)."""
    try:
        config = parse(argv)
        out = checked_out(config.out)
        result = run(config)
    except (LoweringError, AnalysisError) as exc:
        return error_exit_code(exc)
    except KeyboardInterrupt:
        print("interrupted: nothing written; an earlier result in --out is unchanged", file=sys.stderr)
        return 130
    try:
        with results_folder(out) as folder:
            render(result, folder)
    except (LoweringError, AnalysisError) as exc:
        return error_exit_code(exc)
    except KeyboardInterrupt:
        print("interrupted: nothing written; an earlier result in --out is unchanged", file=sys.stderr)
        return 130
    except OSError as exc:
        print(f"error: writing {out}: {exc}\nnothing written; an earlier result in --out is unchanged", file=sys.stderr)
        return 2
    if finish is not None:
        finish(config)
    progress(f"wrote {out}")
    return 0


def finite(value):
    """JSON-safe data: non-finite floats become None (JSON has no Infinity), numpy scalars Python numbers.

    Parameters
    ----------
    value : object
        Nested dicts, lists, tuples, floats, numpy scalars and anything JSON takes.

    Returns
    -------
    object
        The same structure, strict JSON.
    """
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [finite(v) for v in value]
    return value


def write_json(path: Path, data: dict) -> None:
    """Pretty, strict JSON (an unbounded limit or an undefined figure is null) with a trailing newline."""
    path.write_text(json.dumps(finite(data), indent=2, allow_nan=False) + "\n")


def progress(message: str) -> None:
    """One line of progress on stderr, with the wall clock."""
    print(f"[{time.strftime('%H:%M:%S')}] {message}", file=sys.stderr, flush=True)


def markdown_table(header: list[str], rows: list[list[object]]) -> str:
    """A GitHub markdown table."""
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(cell) for cell in row) + " |" for row in rows]
    return "\n".join(lines)
