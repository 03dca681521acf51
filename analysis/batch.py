"""Batches of independent evaluations on Dask, with a checkpoint to resume from and every failure kept.

A sweep is a list of items (JSON-able dicts: the inputs of one evaluation) and a task, a picklable
callable item -> dict of outputs (a module-level function or a functools.partial of one). The items are
cut into chunks (default 25 per Dask task, which amortises the per-task set-up; whatever a task caches
stays cached in its worker process) and run on

- a local cluster (`Runner()`: `LocalCluster(n_workers=2, threads_per_worker=1)`, processes, because a
  task that holds the GIL, such as a compiled integrator, does not run in parallel in threads; its workers
  without glibc's trim threshold and Dask's profiler, `_CLUSTER_SETTINGS`),
- an existing cluster (`Runner("tcp://host:8786")`: its workers must be able to import the task), or
- in this process, one chunk after another (`Runner("serial")`: the same code path without Dask, used to
  measure what the cluster gains and for quick tests).

Every item ends as a `Record`: its outputs, or the error it raised with its inputs (an item's exception
is caught inside the task, so one bad item never loses its chunk; a task lost with its worker is submitted
again, `LOST_TASK_RETRIES` times, before it marks each of its items failed). Records are appended, chunk by chunk as they complete, to
`<checkpoint>/<sweep>.jsonl`, whose first line is a fingerprint of the sweep (its items, its context and
the code version, `code_version`); a rerun with the same fingerprint skips the items that completed there,
so an interrupted study resumes from what it has written. Failed items are run again on a resume (and
reported again if they fail).

A checkpoint is read back only if every line is one of this sweep's records (an `AnalysisError` otherwise,
naming the file and the line): an object with exactly the record's fields, an index of the sweep, the
sweep's item as its inputs, outputs or an error, and a digest (a SHA-256 of the fingerprint and the record)
that an edited value no longer matches. The digest detects edits and damage, not an attacker: anyone with
this code can compute it. Only the last line may be cut short (a kill mid-write): it is dropped.

The checkpoint folder holds the marker file `CHECKPOINT_MARKER`; a folder of other files is never used nor
deleted (`checked_checkpoint`, `remove_checkpoint`).
"""
from __future__ import annotations

import contextlib
import functools
import hashlib
import importlib.metadata
import json
import os
import shutil
import signal
import socket
import sys
import threading
import time
import traceback
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterator
from urllib.parse import urlsplit

from .errors import AnalysisError, RunnerStateError

__all__ = ["CHECKPOINT_MARKER", "DEFAULT_CHUNK", "DEFAULT_WORKERS", "MAX_WORKERS_PER_CORE",
           "SERIAL", "SCHEDULER_TIMEOUT_S", "Pending", "Record", "Runner", "SweepResult", "Task", "checked_checkpoint",
           "check_scheduler", "code_version", "fingerprint", "max_workers", "remove_checkpoint", "run_batch"]

Task = Callable[[dict], dict]
SERIAL = "serial"
DEFAULT_WORKERS = 2
DEFAULT_CHUNK = 25
#: A local cluster's workers per core: one process per core runs tasks; a few more hide a worker's start or
#: a task's I/O. More only take memory (each worker imports the project) and time to start.
MAX_WORKERS_PER_CORE = 4
#: How long a scheduler address is given to answer a connection before any work [s].
SCHEDULER_TIMEOUT_S = 3.0
#: A chunk whose Dask task is lost (its worker killed, the scheduler forgot it) is submitted again this many times
#: before its items are marked failed: the loss is the cluster's, not the items', and an estimate that counts a
#: failed item as a failed run must not count it.
LOST_TASK_RETRIES = 1
#: The file that marks a folder as a checkpoint folder this package wrote.
CHECKPOINT_MARKER = ".tmm3m-checkpoint"
#: The project's packages whose source is the code version (`code_version`), beside this package.
_PROJECT_PACKAGES = ("analysis", "controllers", "dynamics", "ocp", "robustness", "studies")
#: Installed distributions whose version is part of the code version: they compute the records too.
_DEPENDENCIES = ("numpy", "scipy", "casadi")
#: The fields of a checkpoint line.
_RECORD_FIELDS = frozenset({"index", "inputs", "outputs", "error", "digest"})

#: glibc's variable that Dask's nanny sets in its workers (``distributed.nanny.pre-spawn-environ``): an explicit
#: trim threshold also fixes glibc's mmap threshold at 128 kB, so every trajectory's arrays (> 1 MB) would be
#: mapped and unmapped again task after task (~350 page faults, ~0.5 ms of kernel time per simulation). The
#: local cluster's workers start without it: freed arrays are reused from the heap, as in a plain process.
_TRIM_VARIABLE = "MALLOC_TRIM_THRESHOLD_"

#: Dask settings of the local cluster (bench/README.md, "sweep", measured there): no trim threshold in the
#: workers (the OMP/MKL/OPENBLAS thread limits stay); no statistical profiler (it samples the worker's stack
#: every 10 ms); the event loops' tick, system and memory monitors every second instead of every 20, 500 and
#: 100 ms (no dashboard reads them). Together ~80 ms of CPU per second of a two-worker sweep, ~4 % of 2 CPUs.
_CLUSTER_SETTINGS: tuple[tuple[str, object], ...] = (
    (f"distributed.nanny.pre-spawn-environ.{_TRIM_VARIABLE}", None),
    ("distributed.worker.profile.enabled", False),
    ("distributed.admin.tick.interval", "1s"),
    ("distributed.admin.system-monitor.interval", "1s"),
    ("distributed.worker.memory.monitor-interval", "1s"),
    ("distributed.worker.preload", ["analysis.worker_signals"]),  # the workers ignore Ctrl-C: this process has it
)



@contextlib.contextmanager
def _signals_deferred() -> Iterator[list[int]]:
    """SIGINT and SIGTERM recorded, not acted on, inside the block (in the main thread; elsewhere nothing changes):
    Dask cannot always close a half-started cluster. Yields the signals received, for the caller to raise again."""
    received: list[int] = []
    if threading.current_thread() is not threading.main_thread():
        yield received
        return
    previous = {sig: signal.signal(sig, lambda number, frame: received.append(number))
                for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield received
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)

@dataclass
class Record:
    """One item of a sweep: its inputs and either its outputs or the error it raised.

    Parameters
    ----------
    index : int
        Position of the item in the sweep.
    inputs : dict
        The item the task was called with.
    outputs : dict or None
        What the task returned; None if it failed.
    error : str or None
        ``"ExceptionType: message at file:line"`` if the item failed, else None.
    lost : bool
        True if the item failed because its Dask task was lost with its worker, not by raising.
    """

    index: int
    inputs: dict
    outputs: dict | None = None
    error: str | None = None
    lost: bool = False

    @property
    def ok(self) -> bool:
        """True if the item completed (it has outputs, no error).

        Returns
        -------
        bool
            Whether `error` is None.
        """
        return self.error is None

    def to_json(self) -> dict:
        """The record as one checkpoint line.

        Returns
        -------
        dict
            ``{"index", "inputs", "outputs", "error"}``, JSON-able if the item and outputs are.
        """
        return {"index": self.index, "inputs": self.inputs, "outputs": self.outputs, "error": self.error}


@dataclass
class SweepResult:
    """The records of a sweep in item order, with how it ran.

    Parameters
    ----------
    name : str
        The sweep's name (also its checkpoint file's stem).
    records : list of Record
        One record per item, in item order.
    elapsed_s : float
        Wall-clock time of the sweep [s].
    resumed : int
        How many records were read back from the checkpoint rather than run.
    runner : str
        `Runner.describe()` of the runner it ran on.
    """

    name: str
    records: list[Record]
    elapsed_s: float
    resumed: int = 0
    runner: str = ""

    @property
    def failures(self) -> list[Record]:
        """The records of the items that failed.

        Returns
        -------
        list of Record
            In item order; empty if every item completed.
        """
        return [r for r in self.records if not r.ok]

    def failure_report(self) -> list[dict]:
        """Each failed item with its inputs and error, for a summary or a report.

        Returns
        -------
        list of dict
            ``{"sweep", "index", "inputs", "error"}`` per failed item.
        """
        return [{"sweep": self.name, "index": r.index, "inputs": r.inputs, "error": r.error} for r in self.failures]


def _run_chunk(task: Task, chunk: list[tuple[int, dict]]) -> list[dict]:
    """Run a task on each (index, item) of a chunk; an item's exception becomes its error record."""
    results = []
    for index, item in chunk:
        try:
            results.append({"index": index, "outputs": task(item), "error": None})
        except Exception as exc:  # noqa: BLE001 - every failure is reported with its inputs
            last = traceback.extract_tb(exc.__traceback__)[-1:]
            where = f" at {last[0].filename.rsplit('/', 1)[-1]}:{last[0].lineno}" if last else ""
            results.append({"index": index, "outputs": None, "error": f"{type(exc).__name__}: {exc}{where}"})
    return results


def _positive_int(name: str, value: object) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise AnalysisError(f"{name}: must be an integer ≥ 1, got {value!r}")
    return value


def max_workers() -> int:
    """The most worker processes a local cluster may start: `MAX_WORKERS_PER_CORE` per core of this machine.

    Returns
    -------
    int
        At least `MAX_WORKERS_PER_CORE`.
    """
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
    return MAX_WORKERS_PER_CORE * max(cores, 1)


def _scheduler_host_port(address: object) -> tuple[str, int]:
    """(host, port) of a scheduler address ``tcp://host:port`` (or ``tls://``), or an AnalysisError saying why."""
    why = f"scheduler: an address tcp://HOST:PORT (or tls://HOST:PORT), got {address!r}"
    if not isinstance(address, str):
        raise AnalysisError(why)
    parts = urlsplit(address)
    try:
        port = parts.port
    except ValueError:  # a port that is not a number, or above 65535
        port = None
    if parts.scheme not in ("tcp", "tls") or not parts.hostname or port is None or port < 1 or parts.path:
        raise AnalysisError(why)
    return parts.hostname, port


def check_scheduler(address: str, timeout_s: float = SCHEDULER_TIMEOUT_S) -> str:
    """A scheduler address checked before any work: parsed, something answers there, and it is a Dask scheduler.

    Parameters
    ----------
    address : str
        ``tcp://host:port`` or ``tls://host:port``.
    timeout_s : float
        How long the connection may take [s].

    Returns
    -------
    str
        The address; an AnalysisError if it is not one, nothing answers within `timeout_s`, or what answers is
        not a Dask scheduler (checked on tcp:// by the handshake a scheduler sends first).
    """
    host, port = _scheduler_host_port(address)
    try:
        connection = socket.create_connection((host, port), timeout=timeout_s)
    except OSError as exc:
        why = exc.strerror or type(exc).__name__
        raise AnalysisError(f"scheduler {address}: nothing answers there within {timeout_s:g} s ({why}); start "
                            "the Dask scheduler first, or leave the address out for a local cluster") from None
    with connection:
        if address.startswith("tcp://") and not _sends_dask_handshake(connection):
            raise AnalysisError(f"scheduler {address}: something answers there, but not a Dask scheduler (no "
                                f"handshake within {timeout_s:g} s); check the host and port")
    return address


def _sends_dask_handshake(connection: socket.socket) -> bool:
    """Whether a peer starts as a Dask scheduler does on connection: a message of a plausible length (its first
    8 bytes, little-endian), at once."""
    try:
        head = connection.recv(8, socket.MSG_WAITALL)
    except OSError:  # timed out, or reset
        return False
    return len(head) == 8 and 0 < int.from_bytes(head, "little") < 2**20


class Runner:
    """Where sweeps run: a local Dask cluster (default), an existing one (scheduler address) or this process.

    Use as a context manager; the local cluster is started on entry and closed on exit.

    Parameters
    ----------
    scheduler : str or None
        None: start a local cluster; ``"serial"``: run in this process without Dask; otherwise the
        address of a running scheduler (``"tcp://host:8786"``).
    n_workers : int
        Worker processes of the local cluster (1 to `max_workers()`; ignored for the other two).
    chunk_size : int
        Items per Dask task (≥ 1); `run_batch` may cut chunks smaller so that every worker gets work.
    """

    def __init__(self, scheduler: str | None = None, n_workers: int = DEFAULT_WORKERS,
                 chunk_size: int = DEFAULT_CHUNK) -> None:
        self.n_workers = _positive_int("n_workers", n_workers)
        self.chunk_size = _positive_int("chunk_size", chunk_size)
        if self.n_workers > max_workers():
            raise AnalysisError(f"n_workers: at most {max_workers()} ({MAX_WORKERS_PER_CORE} per core: more only take "
                                f"memory and time to start), got {n_workers}")
        if scheduler is not None and scheduler != SERIAL:
            _scheduler_host_port(scheduler)
        self.scheduler = scheduler
        self.client = None
        self._cluster = None

    @property
    def serial(self) -> bool:
        """True if the runner runs chunks in this process, without Dask.

        Returns
        -------
        bool
            Whether the scheduler is ``"serial"``.
        """
        return self.scheduler == SERIAL

    def worker_count(self) -> int:
        """Processes that run tasks.

        Returns
        -------
        int
            The connected cluster's workers (at least 1); 1 when serial or not started.
        """
        if self.serial or self.client is None:
            return 1
        return max(len(self.client.scheduler_info().get("workers", {})), 1)

    def describe(self) -> str:
        """Where the runner runs, for progress lines and reports.

        Returns
        -------
        str
            E.g. ``"serial (one process, no Dask)"``.
        """
        if self.serial:
            return "serial (one process, no Dask)"
        if self.scheduler is None:
            return f"dask.distributed LocalCluster, {self.n_workers} worker processes × 1 thread"
        workers = len(self.client.scheduler_info().get("workers", {})) if self.client else "?"
        return f"dask.distributed cluster at {self.scheduler} ({workers} workers)"

    def __enter__(self) -> "Runner":
        if self.serial:
            return self
        import logging

        import dask
        from distributed import Client, LocalCluster
        if self.scheduler is None:
            # the workers inherit this process's environment: without the trim threshold (an earlier cluster's
            # nanny may have put it there), which is given back once they are started
            trim = os.environ.pop(_TRIM_VARIABLE, None)
            try:
                with _signals_deferred() as received, dask.config.set(dict(_CLUSTER_SETTINGS)):
                    try:
                        self._cluster = LocalCluster(n_workers=self.n_workers, threads_per_worker=1, processes=True,
                                                     dashboard_address=None, silence_logs=logging.ERROR)
                    except Exception:  # its workers killed by the signal (to the process group) as they started
                        if not received:
                            raise
            finally:
                if trim is not None:
                    os.environ[_TRIM_VARIABLE] = trim
            if received:  # Ctrl-C (or SIGTERM) while the workers started: honoured now, with the cluster closed
                self.__exit__()
                signal.raise_signal(received[0])
                return self.__enter__()  # the signal was to be ignored
            self.client = Client(self._cluster)
        else:
            try:
                self.client = Client(self.scheduler, timeout="30s")
            except Exception as exc:  # noqa: BLE001 - refused, timed out, or something that is not a scheduler
                raise AnalysisError(f"scheduler {self.scheduler}: no Dask scheduler answers there "
                                    f"({type(exc).__name__}: {str(exc)[:200]})") from None
        return self

    def __exit__(self, *exc) -> None:
        if self.client is not None:
            self.client.close()
            self.client = None
        if self._cluster is not None:
            self._cluster.close()
            self._cluster = None

    def _started(self) -> None:
        if self.client is None:
            raise RunnerStateError("Runner is not started: use it as `with Runner(...) as runner:`")

    def submit(self, fn: Callable, *args) -> "Pending":
        """Start one task (on a worker) and return at once; serial: the task runs at `Pending.result()`.

        Parameters
        ----------
        fn : callable
            A picklable function.
        *args
            Its arguments (picklable).

        Returns
        -------
        Pending
            The started task; its `result()` waits for it.
        """
        if self.serial:
            return Pending(None, fn, args)
        self._started()
        return Pending(self.client.submit(fn, *args, pure=False), fn, args)

    def run_chunks(self, task: Task, chunks: list[list[tuple[int, dict]]]) -> Iterator[tuple[int, list[dict] | str]]:
        """Run a task on chunks of items, yielding each chunk's results as it completes.

        Parameters
        ----------
        task : callable
            item -> dict of outputs, picklable.
        chunks : list of list of (int, dict)
            The (index, item) pairs of each chunk.

        Returns
        -------
        iterator of (int, list of dict or str)
            (chunk number, its result dicts ``{"index", "outputs", "error"}``) in completion order; a chunk
            lost with its Dask task is submitted again (`LOST_TASK_RETRIES`), then yields an error text instead of
            its results.
        """
        if self.serial:
            for k, chunk in enumerate(chunks):
                yield k, _run_chunk(task, chunk)
            return
        self._started()
        from distributed import as_completed
        task_ref = self.client.scatter(task, broadcast=True, hash=False)
        futures = {self.client.submit(_run_chunk, task_ref, chunk, pure=False): k for k, chunk in enumerate(chunks)}
        tries = dict.fromkeys(range(len(chunks)), 0)
        try:
            completed = as_completed(futures)
            for future in completed:
                k = futures[future]
                try:
                    result = future.result()
                except Exception as exc:  # noqa: BLE001 - a worker died or the task was lost
                    if tries[k] < LOST_TASK_RETRIES:
                        tries[k] += 1
                        # the task itself, not its scattered copy: that may have been lost with the worker
                        again = self.client.submit(_run_chunk, task, chunks[k], pure=False)
                        futures[again] = k
                        completed.add(again)
                        continue
                    result = f"task lost ({type(exc).__name__}: {exc})"
                finally:
                    future.release()
                yield k, result
        finally:
            for future in futures:
                future.cancel()


class Pending:
    """A task started with `Runner.submit`.

    Parameters
    ----------
    future : distributed.Future or None
        The Dask future; None for a serial runner (the task runs when its result is asked for).
    fn : callable
        The task's function.
    args : tuple
        Its arguments.
    """

    def __init__(self, future, fn: Callable, args: tuple) -> None:
        self._future, self._fn, self._args = future, fn, args

    def result(self):
        """Wait for the task; its exception is raised here.

        Returns
        -------
        object
            The task's return value.
        """
        return self._fn(*self._args) if self._future is None else self._future.result()


@functools.lru_cache(maxsize=None)
def _hash_sources(files: tuple[Path, ...]) -> str:
    digest = hashlib.sha256()
    for path in files:
        digest.update(str(path).encode() + b"\0" + path.read_bytes() + b"\0")
    for name in _DEPENDENCIES:
        try:
            digest.update(f"{name}=={importlib.metadata.version(name)}\0".encode())
        except importlib.metadata.PackageNotFoundError:
            digest.update(f"{name} absent\0".encode())
    digest.update(sys.version.encode())
    return digest.hexdigest()[:16]


def _task_source(task: object) -> Path | None:
    """The source file of the module that defines a task (a function, a partial of one, or an instance)."""
    while isinstance(task, functools.partial):
        task = task.func
    owner = task if hasattr(task, "__code__") or isinstance(task, type) else type(task)
    module = sys.modules.get(getattr(owner, "__module__", ""), None)
    source = getattr(module, "__file__", None)
    return Path(source).resolve() if source and source.endswith(".py") else None


def code_version(task: object = None) -> str:
    """The version of the code that computes a sweep's records, part of its fingerprint.

    A hash of the source (``.py`` and ``.c``) of the project's packages (`_PROJECT_PACKAGES`), of the task's own
    module if it lies elsewhere, of the installed versions of `_DEPENDENCIES` and of the Python version: a
    checkpoint written by other code is not resumed. Any edit of the project's source changes it, also one
    that leaves the records as they were (a checkpoint is then run afresh, never trusted wrongly).

    Parameters
    ----------
    task : object, optional
        The sweep's task.

    Returns
    -------
    str
        16 hexadecimal digits of a SHA-256.
    """
    root = Path(__file__).resolve().parent.parent
    files = sorted(path for package in _PROJECT_PACKAGES for suffix in ("*.py", "*.c")
                   for path in (root / package).rglob(suffix))
    source = _task_source(task)
    if source is not None and source not in files:
        files.append(source)
    return _hash_sources(tuple(files))


def fingerprint(items: list[dict], context: object, code: str | None = None) -> str:
    """A hash of a sweep's items and of everything else its results depend on.

    Parameters
    ----------
    items : list of dict
        The sweep's items.
    context : object
        Anything else the results depend on; JSON-encoded, with ``repr`` for what JSON cannot encode.
    code : str, optional
        The code version (`code_version`); default that of the project without a task.

    Returns
    -------
    str
        16 hexadecimal digits of a SHA-256.
    """
    code = code_version() if code is None else code
    text = json.dumps({"items": items, "context": context, "code": code}, sort_keys=True, default=repr)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _is_checkpoint(folder: Path) -> bool:
    """Empty, marked, or (from before the marker) nothing but sweep files that start with a sweep header."""
    entries = list(folder.iterdir())
    if not entries or (folder / CHECKPOINT_MARKER).is_file():
        return True
    return all(p.suffix == ".jsonl" and p.is_file() and p.open("rb").read(9) == b'{"sweep":' for p in entries)


def checked_checkpoint(folder: Path) -> Path:
    """A checkpoint folder checked before it is used or deleted: absent, or a folder this package wrote.

    Parameters
    ----------
    folder : Path
        The checkpoint folder.

    Returns
    -------
    Path
        The folder; an AnalysisError if it is a file, a symbolic link or a folder of other files (which is
        then neither used nor deleted).
    """
    folder = Path(folder)
    keep = "it is neither used nor deleted (--fresh neither): move it away, or give the study another --out"
    if folder.is_symlink():
        raise AnalysisError(f"checkpoint {folder}: is a symbolic link, not a checkpoint folder; {keep}")
    if folder.exists() and not folder.is_dir():
        raise AnalysisError(f"checkpoint {folder}: is a file, not a checkpoint folder; {keep}")
    if folder.is_dir() and not _is_checkpoint(folder):
        raise AnalysisError(f"checkpoint {folder}: is a folder of other files, not a checkpoint (no "
                              f"{CHECKPOINT_MARKER}); {keep}")
    return folder


def remove_checkpoint(folder: Path) -> None:
    """Delete a checkpoint folder, only if it is one (`checked_checkpoint`); nothing if it is absent.

    Parameters
    ----------
    folder : Path
        The checkpoint folder.
    """
    if checked_checkpoint(folder).exists():
        shutil.rmtree(folder)


def _record_digest(key: str, line: dict) -> str:
    """The digest of a checkpoint line (without its digest field) in the sweep of fingerprint `key`."""
    body = {k: line[k] for k in ("index", "inputs", "outputs", "error")}
    return hashlib.sha256((key + json.dumps(body, sort_keys=True)).encode()).hexdigest()[:16]


def _record_line(record: Record, key: str) -> str:
    line = record.to_json()
    return json.dumps({**line, "digest": _record_digest(key, line)})


def _drop_cut_line(path: Path) -> None:
    """Truncate a last line cut short by an interruption, so the next record starts on a line of its own."""
    data = path.read_bytes()
    if data and not data.endswith(b"\n"):
        with open(path, "r+b") as handle:
            handle.truncate(data.rfind(b"\n") + 1)


def _checked_record(row: object, items: list, key: str) -> str | None:
    """Why a checkpoint line is not one of this sweep's records, or None if it is."""
    if not isinstance(row, dict) or set(row) != _RECORD_FIELDS:
        return f"not a record (an object with exactly {', '.join(sorted(_RECORD_FIELDS))})"
    index = row["index"]
    if isinstance(index, bool) or not isinstance(index, int) or not 0 <= index < len(items):
        return f"index {index!r} is not one of the sweep's 0..{len(items) - 1}"
    if row["inputs"] != items[index]:
        return f"record {index}: its inputs are not the sweep's item {index}"
    if not ((isinstance(row["outputs"], dict) and row["error"] is None)
            or (row["outputs"] is None and isinstance(row["error"], str))):
        return f"record {index}: neither outputs (an object) nor an error (a text)"
    if row["digest"] != _record_digest(key, row):
        return f"record {index}: changed after it was written (its digest does not match)"
    return None


def _checkpoint_lines(path: Path) -> list[str]:
    """The complete lines of a checkpoint file (a last line cut short by a kill is left out)."""
    if path.is_dir() or path.is_symlink():
        raise AnalysisError(f"checkpoint {path}: is not a file; delete it, or run the study with --fresh")
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise AnalysisError(f"checkpoint {path}: cannot be read ({exc}); delete it, or run the study with "
                              "--fresh") from None
    lines = text.split("\n")
    return lines[:-1]  # the text after the last newline is empty, or a line cut short


def _read_checkpoint(path: Path, key: str, items: list[dict], progress) -> dict[int, Record]:
    if not path.exists() and not path.is_symlink():
        return {}
    lines = _checkpoint_lines(path)
    try:
        header = json.loads(lines[0]) if lines else None
    except json.JSONDecodeError:
        header = None
    if not isinstance(header, dict) or header.get("fingerprint") != key:
        if progress and lines:
            progress(f"{path.name}: checkpoint of other settings or code, starting this sweep afresh")
        path.unlink()
        return {}
    expected = json.loads(json.dumps(items, default=repr))  # as the items read back from JSON
    done: dict[int, Record] = {}
    for number, line in enumerate(lines[1:], start=2):
        try:
            row = json.loads(line)
            why = _checked_record(row, expected, key)
        except json.JSONDecodeError:
            why = "not JSON"
        if why:
            raise AnalysisError(f"checkpoint {path}: line {number}: {why}; delete it, or run the study with "
                                  "--fresh")
        if row["error"] is None:
            done[row["index"]] = Record(row["index"], items[row["index"]], row["outputs"], None)
    return done


def run_batch(runner: Runner, name: str, task: Task, items: list[dict], *, context: object = None,
              checkpoint: Path | None = None, chunk_size: int | None = None,
              progress: Callable[[str], None] | None = None) -> SweepResult:
    """Run `task` on every item with `runner`; resume from and append to ``checkpoint/<name>.jsonl``.

    Parameters
    ----------
    runner : Runner
        Where to run (started: inside its ``with`` block, unless serial).
    name : str
        The sweep's name: non-empty, no path separators (it names the checkpoint file).
    task : callable
        item -> dict of outputs, picklable; an exception it raises becomes the item's failure record.
    items : list of dict
        The inputs, JSON-able (they are fingerprinted and checkpointed).
    context : object, optional
        Whatever else the results depend on (a model variant, nominal values...), for the fingerprint.
    checkpoint : Path, optional
        Folder of the checkpoint files (absent, or one this package wrote: `checked_checkpoint`); None: no
        checkpoint. A damaged or edited checkpoint raises an AnalysisError before any item runs.
    chunk_size : int, optional
        Items per Dask task (≥ 1); default the runner's.
    progress : callable, optional
        Called with one line of progress text at the start, every 10 s and at the end.

    Returns
    -------
    SweepResult
        One record per item, in item order.
    """
    if not isinstance(name, str) or not name or "/" in name or "\\" in name:
        raise AnalysisError(f"name: must be a non-empty sweep name without path separators, got {name!r}")
    if not callable(task):
        raise AnalysisError(f"task: must be callable (item -> dict of outputs), got {task!r}")
    if not isinstance(items, list):
        raise AnalysisError(f"items: must be a list of dicts, got {type(items).__name__}")
    size = runner.chunk_size if chunk_size is None else _positive_int("chunk_size", chunk_size)
    if not runner.serial:
        runner._started()
    t0 = time.perf_counter()
    key = fingerprint(items, context, code_version(task))
    path = None if checkpoint is None else checked_checkpoint(checkpoint) / f"{name}.jsonl"
    done = _read_checkpoint(path, key, items, progress) if path else {}
    resumed = len(done)
    todo = [(i, item) for i, item in enumerate(items) if i not in done]
    if not runner.serial:  # at least four tasks per worker, so that no worker idles at the end of a sweep
        size = max(1, min(size, -(-len(todo) // (4 * runner.worker_count()))))
    chunks = [todo[k:k + size] for k in range(0, len(todo), size)]
    if progress:
        again = f", {resumed} read back from the checkpoint" if resumed else ""
        progress(f"{name}: {len(items)} runs in {len(chunks)} tasks on {runner.describe()}{again}")
    handle = None
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        (path.parent / CHECKPOINT_MARKER).touch()
        fresh = not path.exists()
        if not fresh:
            _drop_cut_line(path)
        handle = open(path, "a")
        if fresh:
            handle.write(json.dumps({"sweep": name, "fingerprint": key, "items": len(items)}) + "\n")
            handle.flush()
    records = dict(done)
    finished, failed, last_report = resumed, 0, time.perf_counter()
    try:
        for k, result in runner.run_chunks(task, chunks):
            chunk = chunks[k]
            if isinstance(result, str):  # the task was lost: each of its items failed
                new = [Record(i, item, None, result, lost=True) for i, item in chunk]
            else:
                inputs = dict(chunk)
                new = [Record(r["index"], inputs[r["index"]], r["outputs"], r["error"]) for r in result]
            for record in new:
                records[record.index] = record
                if handle:
                    handle.write(_record_line(record, key) + "\n")
            if handle:
                handle.flush()
            finished += len(new)
            failed += sum(not r.ok for r in new)
            now = time.perf_counter()
            if progress and (now - last_report > 10.0 or finished == len(items)):
                rate = (finished - resumed) / max(now - t0, 1e-9)
                progress(f"{name}: {finished}/{len(items)} done, {failed} failed, {now - t0:.0f} s, {rate:.1f} runs/s")
                last_report = now
    finally:
        if handle:
            handle.close()
    ordered = [records[i] for i in range(len(items))]
    return SweepResult(name, ordered, time.perf_counter() - t0, resumed, runner.describe())
