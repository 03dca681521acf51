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
import secrets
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


#: Every result folder holds this file: only a folder that has it (or an earlier result's summary.json and
#: report.md, or nothing) is ever replaced, so `--out .` or `--out ~/work` cannot delete a user's files.
MARKER = ".tmm3m-result"


def _is_replaceable(out: Path) -> bool:
    entries = {p.name for p in out.iterdir()}
    return not entries or MARKER in entries or {"summary.json", "report.md"} <= entries


def checked_out(out: Path) -> Path:
    """--out as an absolute path, checked before any work: not a file, not a symbolic link, not a folder of
    other files, and a folder in which a result can be written (tried: a scratch folder is made there)."""
    out = Path(out).absolute()
    if out.is_symlink():
        raise OutputFolderError(f"--out {out}: is a symbolic link (to {os.path.realpath(out)}); a result replaces "
                                "its folder by renaming, which would replace the link: give the folder itself")
    if out.exists() and not out.is_dir():
        raise OutputFolderError(f"--out {out}: exists and is not a folder")
    if out.is_dir() and (Path.cwd() == out or out in Path.cwd().parents or not _is_replaceable(out)):
        raise OutputFolderError(f"--out {out}: is a folder of other files, not an earlier result (no {MARKER}); a "
                                "result replaces its whole folder: give a new folder or an earlier result's")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        Path(tempfile.mkdtemp(prefix=f".{out.name}-check-", dir=out.parent)).rmdir()
    except OSError as exc:
        raise OutputFolderError(f"--out {out}: cannot write in {out.parent} ({exc.strerror})") from None
    return out


def _scratch(out: Path, kind: str) -> Path:
    """A fresh name beside `out` for this process's new or old folder: .<out>-<kind>-<pid>-<token>."""
    return out.parent / f".{out.name}-{kind}-{os.getpid()}-{secrets.token_hex(4)}"


def _recover_and_clean(out: Path) -> None:
    """Before a run: if a killed run left `out` renamed aside (between the two renames), put it back; then
    remove the scratch folders of runs whose process is gone."""
    for path in sorted(out.parent.glob(f".{out.name}-*-*-*")):
        try:
            kind, pid = path.name[len(out.name) + 2:].split("-")[:2]
            os.kill(int(pid), 0)
        except ProcessLookupError:
            if kind == "old" and not out.exists():
                os.rename(path, out)  # the earlier result, back where it was
            else:
                shutil.rmtree(path, ignore_errors=True)
        except (ValueError, PermissionError, OSError):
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
    _recover_and_clean(out)
    scratch = _scratch(out, "new")
    scratch.mkdir(mode=0o777 & ~_umask())  # a result folder follows the user's umask
    (scratch / MARKER).write_text(f"written by tmm3m-lowering at {time.strftime('%Y-%m-%d %H:%M:%S')}\n")
    try:
        yield scratch
    except BaseException:
        shutil.rmtree(scratch, ignore_errors=True)
        raise
    old = _scratch(out, "old") if out.exists() else None
    try:
        if old is not None:
            os.rename(out, old)  # a sibling: needs no write permission on the earlier result itself
        os.rename(scratch, out)
    except BaseException:  # a failed rename or Ctrl-C between the two: the earlier result goes back
        if old is not None and old.exists() and not out.exists():
            os.rename(old, out)
        shutil.rmtree(scratch, ignore_errors=True)
        raise
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)  # what cannot be removed goes with the next run's clean-up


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
        print("interrupted: nothing written", file=sys.stderr)
        return 130
    try:
        with results_folder(out) as folder:
            render(result, folder)
    except (LoweringError, AnalysisError) as exc:
        return error_exit_code(exc)
    except KeyboardInterrupt:
        print("interrupted: nothing written", file=sys.stderr)
        return 130
    except OSError as exc:
        print(f"error: writing {out}: {exc}\nnothing written; an earlier result in --out is unchanged", file=sys.stderr)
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
