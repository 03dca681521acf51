"""What every study shares: command-line options, parameter loading, the one `study_main`, error exit codes
and result writing that can never lose an earlier result.

Exit codes (docs/reliability.md): 0 done; 2 bad input or infeasible limits (a flag, a file, --out, a size:
one line naming it, before any work); 3 a solver or integrator failure (with its status); 130 interrupted
(Ctrl-C) and 143 terminated (SIGTERM, 128 + 15; after one, whatever stopped the run is), both with nothing
written and a sweep resuming from its checkpoint; 1 only for a bug (a traceback: please report it).

A study that runs batches takes the options of `studies.batch_options` and keeps a checkpoint there.
"""
from __future__ import annotations

import argparse
import contextlib
import json
import math
import signal
import sys
import threading
import time
import tomllib
from pathlib import Path
from typing import Any, Callable, Iterator

import numpy as np

from analysis.errors import AnalysisError
from dynamics.errors import InputError, LoweringError, caused_by_interrupt
from studies.results import checked_out, results_folder
from dynamics.parameters import DEFAULT, SITE_FIELDS, Parameters

REPO_ROOT = Path(__file__).resolve().parent.parent
#: The exit code of a run ended by SIGTERM: 128 + 15, the shell's convention.
TERMINATED_EXIT = 128 + signal.SIGTERM
UNCHANGED = "nothing written; an earlier result in --out is unchanged"


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised in the main thread as an interrupt: it unwinds (and cleans up) as Ctrl-C does."""


class _Parser(argparse.ArgumentParser):
    """argparse with a bad flag told in one line (no usage block) and exit code 2, like every other bad input."""

    def error(self, message: str):
        self.exit(2, f"error: {self.prog}: {message} (--help lists the options)\n{UNCHANGED}\n")


def base_parser(study: str, description: str) -> argparse.ArgumentParser:
    """An argument parser with the options every study takes: --params and --out."""
    parser = _Parser(prog=f"studies/{study}.py", description=description)
    parser.add_argument("--params", type=Path, metavar="FILE.toml",
                        help="parameter file (TOML, [parameters] table); default: Table 1 and the documented assumptions")
    parser.add_argument("--out", type=Path, default=REPO_ROOT / "results" / study,
                        help=f"output folder (default: results/{study})")
    return parser


def load_parameters(path: Path | None, *, limits_flag: bool = False) -> Parameters:
    """The parameters of --params, or the defaults; a bad file raises its `ParameterError` (an InputError), and
    so does anything beside its [parameters] table (ignored otherwise; limits are read from --limits only)."""
    if path is None:
        return DEFAULT
    params = Parameters.from_toml(path)
    data = tomllib.loads(Path(path).read_text(encoding="utf-8"))
    others = sorted(k for k in data if k != Parameters.toml_table) if Parameters.toml_table in data else []
    if "limits" in others:
        where = "give them with --limits FILE.toml" if limits_flag else "this study runs on the default limits"
        raise InputError(f"--params: {path} has a [limits] table; a parameter file holds [parameters] only, and "
                         f"limits are not read from it ({where})")
    if others:
        raise InputError(f"--params: {path}: {others[0]!r} is outside the [parameters] table, where it would be "
                         "ignored; a parameter file holds [parameters] only")
    return params


def refuse_site(params: Parameters, path: Path | None, why: str) -> None:
    """Refuse a parameter file that sets the site (`SITE_FIELDS`) in a study that sets the site itself (`why`),
    where it would be overridden without a word."""
    if not params.paper_site:
        set_ = ", ".join(f"{name} = {getattr(params, name):g}" for name in SITE_FIELDS if getattr(params, name))
        raise InputError(f"--params: {path} sets the site ({set_}); {why}")


def error_exit_code(exc: LoweringError | AnalysisError) -> int:
    """Print "error: <message>" on stderr; the exit code: 2 for bad input, 3 for a failed computation."""
    print(f"error: {exc}\n{UNCHANGED}", file=sys.stderr)
    return 2 if isinstance(exc, (InputError, AnalysisError)) else 3


def interrupted_exit_code(terminated: bool) -> int:
    """Print what stopped the run on stderr; the exit code: 143 for SIGTERM, 130 for Ctrl-C."""
    if terminated:
        print(f"terminated (SIGTERM): {UNCHANGED}", file=sys.stderr)
        return TERMINATED_EXIT
    print(f"interrupted: {UNCHANGED}", file=sys.stderr)
    return 130


@contextlib.contextmanager
def sigterm_as_interrupt() -> Iterator[list[int]]:
    """Within the block, SIGTERM raises `Terminated` (a KeyboardInterrupt) in the main thread, so it unwinds as
    Ctrl-C does; the list yielded records it, also when a solver caught the exception itself."""
    hits: list[int] = []
    if threading.current_thread() is not threading.main_thread():
        yield hits
        return

    def handler(signum, frame):
        hits.append(signum)
        raise Terminated

    previous = signal.signal(signal.SIGTERM, handler)
    try:
        yield hits
    finally:
        signal.signal(signal.SIGTERM, previous)


def study_main(study: str, argv: list[str] | None, parse: Callable[[list[str] | None], Any],
               run: Callable[[Any], Any], render: Callable[[Any, Path], None],
               finish: Callable[[Any], None] | None = None) -> int:
    """Every study's main: parse the flags, check --out, run, render into a folder that replaces --out (its
    marker names `study`), then `finish(config)` (e.g. remove a checkpoint); the exit code of the module
    docstring (bad input and failures as one line on stderr, no traceback)."""
    with sigterm_as_interrupt() as terminated:
        return _run_study(study, argv, parse, run, render, finish, terminated)


def _run_study(study, argv, parse, run, render, finish, terminated: list[int]) -> int:
    """`study_main` in its SIGTERM handler: an interrupt a solver swallowed or reported as another error is one."""
    try:
        config = parse(argv)
        out = checked_out(config.out, study)
        result = run(config)
        if terminated:
            raise Terminated
        try:
            with results_folder(out, study) as folder:
                render(result, folder)
        except OSError as exc:
            if terminated or caused_by_interrupt(exc):
                raise
            print(f"error: writing {out}: {exc}\n{UNCHANGED}", file=sys.stderr)
            return 2
    except (Exception, KeyboardInterrupt) as exc:
        if terminated or caused_by_interrupt(exc):
            return interrupted_exit_code(bool(terminated))
        if isinstance(exc, (LoweringError, AnalysisError)):
            return error_exit_code(exc)
        raise  # a bug: its traceback
    try:
        if finish is not None:
            finish(config)
    except KeyboardInterrupt:
        print(f"interrupted after the result was written: {out} holds it", file=sys.stderr)
        return TERMINATED_EXIT if terminated else 130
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
