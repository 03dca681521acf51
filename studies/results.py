"""Result folders: --out checked before any work, and a result that replaces an earlier one without ever
losing it (docs/reliability.md: a marker file, sibling renames, recovery after a kill).

The marker `.tmm3m-result` is two lines of text, ``written by tmm3m-lowering at YYYY-mm-dd HH:MM:SS`` and
``study: <name>`` (the study that wrote it, e.g. ``study: envelope``). A study replaces only its own earlier
result: a marker naming another study is refused. A marker without a ``study:`` line (older results) names no
study, and any study may replace it, as it may an unmarked result from before the marker.
"""
from __future__ import annotations

import contextlib
import os
import secrets
import shutil
import tempfile
import time
from pathlib import Path
from typing import Iterator

from dynamics.errors import InputError

__all__ = ["MARKER", "OutputFolderError", "checked_out", "marker_study", "results_folder"]


class OutputFolderError(InputError):
    """--out cannot hold a result: it is a file or a symbolic link, or its folder cannot be written."""


#: Every result folder holds this file: only a folder that has it (or an earlier result's summary.json and
#: report.md, or nothing) is ever replaced, so `--out .` or `--out ~/work` cannot delete a user's files.
MARKER = ".tmm3m-result"


def _is_replaceable(out: Path) -> bool:
    entries = {p.name for p in out.iterdir()}
    return not entries or MARKER in entries or {"summary.json", "report.md"} <= entries


def _marker_text(study: str) -> str:
    return f"written by tmm3m-lowering at {time.strftime('%Y-%m-%d %H:%M:%S')}\nstudy: {study}\n"


def marker_study(folder: Path) -> str | None:
    """The study a result folder's marker names.

    Parameters
    ----------
    folder : Path
        A result folder.

    Returns
    -------
    str or None
        The name on the marker's ``study:`` line; None if the marker has none (an older result) or is absent.
        An unreadable marker raises OutputFolderError.
    """
    marker = Path(folder) / MARKER
    if not marker.exists():
        return None
    try:
        lines = marker.read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise OutputFolderError(f"--out {folder}: its {MARKER} cannot be read ({exc}): give another folder") from None
    names = [line.removeprefix("study:").strip() for line in lines if line.startswith("study:")]
    return names[0] if names else None


def checked_out(out: Path, study: str) -> Path:
    """--out as an absolute path, checked before any work: not a file, not a symbolic link, not a folder of
    other files nor another study's result, and a folder in which a result can be written (tried: a scratch
    folder is made there). First, what a killed run left beside it is put back (an earlier result) or removed
    (scratch)."""
    out = Path(out).absolute()
    if out.parent.is_dir():
        _recover_and_clean(out)  # an earlier result a killed run left aside goes back first
    if out.is_symlink():
        raise OutputFolderError(f"--out {out}: is a symbolic link (to {os.path.realpath(out)}); a result replaces "
                                "its folder by renaming, which would replace the link: give the folder itself")
    if out.exists() and not out.is_dir():
        raise OutputFolderError(f"--out {out}: exists and is not a folder")
    if out.is_dir() and (Path.cwd() == out or out in Path.cwd().parents or not _is_replaceable(out)):
        raise OutputFolderError(f"--out {out}: is a folder of other files, not an earlier result (no {MARKER}); a "
                                "result replaces its whole folder: give a new folder or an earlier result's")
    writer = marker_study(out) if out.is_dir() else None
    if writer is not None and writer != study:
        raise OutputFolderError(f"--out {out}: holds a result of the {writer} study (its {MARKER} says so), which "
                                f"a result of the {study} study would replace: give the {study} study a different "
                                "--out")
    existing = next(p for p in out.parents if p.exists())  # nothing is created before the run succeeds
    if not existing.is_dir():
        raise OutputFolderError(f"--out {out}: {existing} is a file, not a folder")
    try:
        Path(tempfile.mkdtemp(prefix=f".{out.name}-check-", dir=existing)).rmdir()
    except OSError as exc:
        raise OutputFolderError(f"--out {out}: cannot write in {existing} ({exc.strerror})") from None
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
def results_folder(out: Path, study: str) -> Iterator[Path]:
    """A scratch folder beside `out` that replaces it only when the block finishes: nothing half-written on
    failure, and the earlier result is renamed aside (not deleted) until the new one is in place. Its marker
    names `study`."""
    out = checked_out(out, study)
    out.parent.mkdir(parents=True, exist_ok=True)
    scratch = _scratch(out, "new")
    scratch.mkdir(mode=0o777 & ~_umask())  # a result folder follows the user's umask
    try:
        (scratch / MARKER).write_text(_marker_text(study))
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
