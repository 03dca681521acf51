"""What every study shares: command-line options, parameter loading, the one `study_main`, error exit codes
and result writing that can never lose an earlier result.

Exit codes (docs/reliability.md): 0 done; 2 bad input or infeasible limits (a flag, a file, --out, a size:
one line naming it, before any work); 3 a solver or integrator failure (with its status); 130 interrupted
(Ctrl-C; a sweep resumes from its checkpoint); 1 only for a bug (a traceback: please report it).
"""
from __future__ import annotations

import argparse
import contextlib
import json
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, Callable, Iterator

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


class OutputFolderError(InputError):
    """--out cannot hold a result: it is a file or a symbolic link, or its folder cannot be written."""


def error_exit_code(exc: LoweringError | AnalysisError) -> int:
    """Print "error: <message>" on stderr; the exit code: 2 for bad input, 3 for a failed computation."""
    print(f"error: {exc}\nnothing written; an earlier result in --out is unchanged", file=sys.stderr)
    return 2 if isinstance(exc, (InputError, AnalysisError)) else 3


def checked_out(out: Path) -> Path:
    """--out as an absolute path, checked before any work: not a file, not a symbolic link, and a folder in
    which a result can be written (tried: a scratch folder is made there and removed)."""
    out = Path(out).absolute()
    if out.is_symlink():
        raise OutputFolderError(f"--out {out}: is a symbolic link (to {os.path.realpath(out)}); a result replaces "
                                "its folder by renaming, which would replace the link: give the folder itself")
    if out.exists() and not out.is_dir():
        raise OutputFolderError(f"--out {out}: exists and is not a folder")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        Path(tempfile.mkdtemp(prefix=f".{out.name}-check-", dir=out.parent)).rmdir()
    except OSError as exc:
        raise OutputFolderError(f"--out {out}: cannot write in {out.parent} ({exc.strerror})") from None
    return out


def _scratch_name(out: Path, kind: str) -> str:
    return f".{out.name}-{kind}-{os.getpid()}-"


def _remove_stale(out: Path) -> None:
    """Scratch folders of this study left by a run that was killed (their process is gone)."""
    for path in out.parent.glob(f".{out.name}-*-*-*"):
        try:
            pid = int(path.name[len(out.name) + 2:].split("-")[1])
            os.kill(pid, 0)
        except ProcessLookupError:
            shutil.rmtree(path, ignore_errors=True)
        except (ValueError, IndexError, PermissionError, OSError):
            continue


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def results_folder(out: Path) -> Iterator[Path]:
    """A scratch folder beside `out` that replaces it only when the block finishes: nothing half-written on
    failure, and the earlier result is renamed aside (not deleted) until the new one is in place."""
    out = checked_out(out)
    _remove_stale(out)
    scratch = Path(tempfile.mkdtemp(prefix=_scratch_name(out, "new"), dir=out.parent))
    os.chmod(scratch, 0o777 & ~_umask())  # mkdtemp makes 0700; a result folder follows the user's umask
    try:
        yield scratch
    except BaseException:
        shutil.rmtree(scratch, ignore_errors=True)
        raise
    old = Path(tempfile.mkdtemp(prefix=_scratch_name(out, "old"), dir=out.parent)) / out.name if out.exists() else None
    if old is not None:
        os.rename(out, old)
    try:
        os.rename(scratch, out)
    except OSError:
        if old is not None:
            os.rename(old, out)  # the earlier result back where it was
            old.parent.rmdir()
        shutil.rmtree(scratch, ignore_errors=True)
        raise
    if old is not None:
        shutil.rmtree(old.parent, ignore_errors=True)  # what cannot be removed goes with the next run's clean-up


def study_main(argv: list[str] | None, parse: Callable[[list[str] | None], Any], run: Callable[[Any], Any],
               render: Callable[[Any, Path], None], finish: Callable[[Any], None] | None = None) -> int:
    """Every study's main: parse the flags, check --out, run, render into a folder that replaces --out, then
    `finish(config)` (e.g. remove a checkpoint); the exit code of the module docstring (bad input and
    failures as one line on stderr, no traceback)."""
    config = None
    try:
        config = parse(argv)
        out = checked_out(config.out)
        result = run(config)
        with results_folder(out) as folder:
            render(result, folder)
    except (LoweringError, AnalysisError) as exc:
        return error_exit_code(exc)
    except KeyboardInterrupt:
        print("interrupted: nothing written", file=sys.stderr)
        return 130
    except OSError as exc:
        where = config.out if config is not None else "the results"
        print(f"error: writing {where}: {exc}\nnothing written; an earlier result in --out is unchanged", file=sys.stderr)
        return 2
    if finish is not None:
        finish(config)
    progress(f"wrote {out}")
    return 0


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
