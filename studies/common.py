"""What every study shares: command-line options, parameter loading, error exit codes and all-or-nothing
result writing.

Errors: nothing here ends the program. `load_parameters` raises the `ParameterError` of a bad file; a
study's `main` catches `dynamics.errors.LoweringError` (and `analysis.AnalysisError`) around its work and
returns `error_exit_code(exc)`: 2 for bad input (an `InputError` or `AnalysisError`), 3 for a failed
computation (a `ComputationError`), with the message on stderr.
"""
from __future__ import annotations

import argparse
import contextlib
import json
import shutil
import sys
import tempfile
import time
from pathlib import Path
from typing import Iterator

from analysis.errors import AnalysisError
from dynamics.errors import InputError, LoweringError
from dynamics.parameters import DEFAULT, Parameters

REPO_ROOT = Path(__file__).resolve().parent.parent


def base_parser(study: str, description: str) -> argparse.ArgumentParser:
    """An argument parser with the options every study takes: --params and --out."""
    parser = argparse.ArgumentParser(prog=f"studies/{study}.py", description=description)
    parser.add_argument("--params", type=Path, metavar="FILE.toml",
                        help="parameter file (TOML, [parameters] table); default: Table 1 and the documented assumptions")
    parser.add_argument("--out", type=Path, default=REPO_ROOT / "results" / study,
                        help=f"output folder (default: results/{study})")
    return parser


def load_parameters(path: Path | None) -> Parameters:
    """The parameters of --params, or the defaults; a bad file raises its `ParameterError` (an InputError)."""
    return DEFAULT if path is None else Parameters.from_toml(path)


def error_exit_code(exc: LoweringError | AnalysisError) -> int:
    """Print "error: <message>" on stderr; the exit code: 2 for bad input, 3 for a failed computation."""
    print(f"error: {exc}", file=sys.stderr)
    return 2 if isinstance(exc, (InputError, AnalysisError)) else 3


@contextlib.contextmanager
def results_folder(out: Path) -> Iterator[Path]:
    """A scratch folder that replaces `out` only when the block finishes: nothing half-written on failure."""
    out.parent.mkdir(parents=True, exist_ok=True)
    scratch = Path(tempfile.mkdtemp(prefix=f".{out.name}-", dir=out.parent))
    try:
        yield scratch
    except BaseException:
        shutil.rmtree(scratch, ignore_errors=True)
        raise
    if out.exists():
        shutil.rmtree(out)
    scratch.rename(out)


def write_json(path: Path, data: dict) -> None:
    """Pretty JSON with a trailing newline."""
    path.write_text(json.dumps(data, indent=2) + "\n")


def progress(message: str) -> None:
    """One line of progress on stderr, with the wall clock."""
    print(f"[{time.strftime('%H:%M:%S')}] {message}", file=sys.stderr, flush=True)


def markdown_table(header: list[str], rows: list[list[object]]) -> str:
    """A GitHub markdown table."""
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(cell) for cell in row) + " |" for row in rows]
    return "\n".join(lines)
