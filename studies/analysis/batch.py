"""Batches of independent evaluations on Dask, with a checkpoint to resume from and every failure kept.

A sweep is a list of items (JSON-able dicts: the parameters of one simulation) and a task, a picklable
callable item -> dict of outputs (a module-level function or a functools.partial of one). The items are
cut into chunks (default 25 per Dask task, which amortises the per-task set-up; the model's integrators are
cached per worker process) and run on

- a local cluster (`Runner()`: `LocalCluster(n_workers=2, threads_per_worker=1)`, processes, because
  CasADi's integrators hold the GIL),
- an existing cluster (`Runner("tcp://host:8786")`: its workers must have this project installed), or
- in this process, one chunk after another (`Runner("serial")`: the same code path without Dask, used to
  measure what the cluster gains and for quick tests).

Every item ends as a `Record`: its outputs, or the error it raised with its inputs (an item's exception
is caught inside the task, so one bad parameter set never loses its chunk; a task lost with its worker
marks each of its items failed). Records are appended, chunk by chunk as they complete, to
`<checkpoint>/<sweep>.jsonl`, whose first line is a fingerprint of the sweep (its items and context); a
rerun with the same fingerprint skips the items that completed there, so an interrupted study resumes
from what it has written. Failed items are run again on a resume (and reported again if they fail).
"""
from __future__ import annotations

import hashlib
import json
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterator

Task = Callable[[dict], dict]
SERIAL = "serial"
DEFAULT_WORKERS = 2
DEFAULT_CHUNK = 25


@dataclass
class Record:
    """One item of a sweep: its inputs and either its outputs or the error it raised."""

    index: int
    inputs: dict
    outputs: dict | None = None
    error: str | None = None
    lost: bool = False  # lost with its worker's task, not raised by the item

    @property
    def ok(self) -> bool:
        return self.error is None

    def to_json(self) -> dict:
        return {"index": self.index, "inputs": self.inputs, "outputs": self.outputs, "error": self.error}


@dataclass
class SweepResult:
    """The records of a sweep in item order, with how it ran."""

    name: str
    records: list[Record]
    elapsed_s: float
    resumed: int = 0  # records read back from the checkpoint
    runner: str = ""
    extra: dict = field(default_factory=dict)

    @property
    def failures(self) -> list[Record]:
        return [r for r in self.records if not r.ok]

    def failure_report(self) -> list[dict]:
        """Each failed item with its inputs and error, for summary.json and the report."""
        return [{"sweep": self.name, "index": r.index, "inputs": r.inputs, "error": r.error} for r in self.failures]


def _run_chunk(task: Task, chunk: list[tuple[int, dict]]) -> list[dict]:
    """Run a task on each (index, item) of a chunk; an item's exception becomes its error record."""
    results = []
    for index, item in chunk:
        try:
            results.append({"index": index, "outputs": task(item), "error": None})
        except Exception as exc:  # noqa: BLE001 - every failure is reported with its parameters
            last = traceback.extract_tb(exc.__traceback__)[-1:]
            where = f" at {last[0].filename.rsplit('/', 1)[-1]}:{last[0].lineno}" if last else ""
            results.append({"index": index, "outputs": None, "error": f"{type(exc).__name__}: {exc}{where}"})
    return results


class Runner:
    """Where sweeps run: a local Dask cluster (default), an existing one (scheduler address) or this process.

    Use as a context manager; the local cluster is started on entry and closed on exit.
    """

    def __init__(self, scheduler: str | None = None, n_workers: int = DEFAULT_WORKERS,
                 chunk_size: int = DEFAULT_CHUNK) -> None:
        if n_workers < 1 or chunk_size < 1:
            raise ValueError(f"n_workers and chunk_size must be ≥ 1, got {n_workers}, {chunk_size}")
        self.scheduler, self.n_workers, self.chunk_size = scheduler, n_workers, chunk_size
        self.client = None
        self._cluster = None

    @property
    def serial(self) -> bool:
        return self.scheduler == SERIAL

    def worker_count(self) -> int:
        """Processes that run tasks (1 when serial)."""
        if self.serial or self.client is None:
            return 1
        return max(len(self.client.scheduler_info().get("workers", {})), 1)

    def describe(self) -> str:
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

        from distributed import Client, LocalCluster
        if self.scheduler is None:
            self._cluster = LocalCluster(n_workers=self.n_workers, threads_per_worker=1, processes=True,
                                         dashboard_address=None, silence_logs=logging.ERROR)
            self.client = Client(self._cluster)
        else:
            self.client = Client(self.scheduler, timeout="30s")
        return self

    def __exit__(self, *exc) -> None:
        if self.client is not None:
            self.client.close()
            self.client = None
        if self._cluster is not None:
            self._cluster.close()
            self._cluster = None

    def submit(self, fn: Callable, *args) -> "Pending":
        """Start one task (on a worker) and return at once; `.result()` waits for it. Serial: runs at .result()."""
        if self.serial:
            return Pending(None, fn, args)
        if self.client is None:
            raise RuntimeError("Runner is not started: use it as `with Runner(...) as runner:`")
        return Pending(self.client.submit(fn, *args, pure=False), fn, args)

    def run_chunks(self, task: Task, chunks: list[list[tuple[int, dict]]]) -> Iterator[tuple[int, list[dict] | str]]:
        """(chunk number, its result dicts) as chunks complete; a chunk lost with its task yields an error text."""
        if self.serial:
            for k, chunk in enumerate(chunks):
                yield k, _run_chunk(task, chunk)
            return
        if self.client is None:
            raise RuntimeError("Runner is not started: use it as `with Runner(...) as runner:`")
        from distributed import as_completed
        task_ref = self.client.scatter(task, broadcast=True, hash=False)
        futures = {self.client.submit(_run_chunk, task_ref, chunk, pure=False): k for k, chunk in enumerate(chunks)}
        try:
            for future in as_completed(futures):
                k = futures[future]
                try:
                    yield k, future.result()
                except Exception as exc:  # noqa: BLE001 - a worker died or the task was lost
                    yield k, f"task lost ({type(exc).__name__}: {exc})"
                finally:
                    future.release()
        finally:
            for future in futures:
                future.cancel()


class Pending:
    """A task started with Runner.submit."""

    def __init__(self, future, fn: Callable, args: tuple) -> None:
        self._future, self._fn, self._args = future, fn, args

    def result(self):
        """The task's return value; its exception is raised here."""
        return self._fn(*self._args) if self._future is None else self._future.result()


def fingerprint(items: list[dict], context: object) -> str:
    """A hash of a sweep's items and of everything else its results depend on."""
    text = json.dumps({"items": items, "context": context}, sort_keys=True, default=repr)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _read_checkpoint(path: Path, key: str, n_items: int, progress) -> dict[int, Record]:
    if not path.exists():
        return {}
    lines = path.read_text().splitlines()
    try:
        header = json.loads(lines[0]) if lines else {}
    except json.JSONDecodeError:
        header = {}
    if header.get("fingerprint") != key:
        if progress:
            progress(f"{path.name}: checkpoint of other settings, starting this sweep afresh")
        path.unlink()
        return {}
    done: dict[int, Record] = {}
    for line in lines[1:]:
        try:
            row = json.loads(line)
        except json.JSONDecodeError:  # a line cut short by the interruption
            continue
        if 0 <= row.get("index", -1) < n_items and row.get("error") is None:
            done[row["index"]] = Record(row["index"], row["inputs"], row["outputs"], None)
    return done


def run_batch(runner: Runner, name: str, task: Task, items: list[dict], *, context: object = None,
              checkpoint: Path | None = None, chunk_size: int | None = None,
              progress: Callable[[str], None] | None = None) -> SweepResult:
    """Run `task` on every item with `runner`; resume from and append to `checkpoint/<name>.jsonl`.

    context: whatever else the results depend on (the case, the nominal parameters...), for the fingerprint.
    """
    t0 = time.perf_counter()
    key = fingerprint(items, context)
    path = None if checkpoint is None else Path(checkpoint) / f"{name}.jsonl"
    done = _read_checkpoint(path, key, len(items), progress) if path else {}
    resumed = len(done)
    todo = [(i, item) for i, item in enumerate(items) if i not in done]
    size = chunk_size or runner.chunk_size
    if not runner.serial:  # at least four tasks per worker, so that no worker idles at the end of a sweep
        size = max(1, min(size, -(-len(todo) // (4 * runner.worker_count()))))
    chunks = [todo[k:k + size] for k in range(0, len(todo), size)]
    if progress:
        again = f", {resumed} read back from the checkpoint" if resumed else ""
        progress(f"{name}: {len(items)} runs in {len(chunks)} tasks on {runner.describe()}{again}")
    handle = None
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        fresh = not path.exists()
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
                    handle.write(json.dumps(record.to_json()) + "\n")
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
