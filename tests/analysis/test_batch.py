"""The batch runner: every item ends as a record, failures keep their inputs, checkpoints resume."""
import json
import os
from pathlib import Path
import signal
import socket
import threading

import pytest

from analysis import (CHECKPOINT_MARKER, AnalysisError, Runner, RunnerStateError, SweepResult, batch,
                      check_scheduler, checked_checkpoint, code_version, max_workers, remove_checkpoint, run_batch)

TRIM = "MALLOC_TRIM_THRESHOLD_"  # glibc's, which Dask's nanny sets in its workers by default

CALLS: list[int] = []


def square(item: dict) -> dict:
    CALLS.append(item["i"])
    if item["i"] == 3:
        raise ValueError("bad parameter set")
    return {"y": item["i"] ** 2}


def items(n=10):
    return [{"i": i} for i in range(n)]


def test_failed_item_is_reported_with_its_inputs_and_the_others_complete():
    with Runner("serial", chunk_size=4) as runner:
        result = run_batch(runner, "squares", square, items())
    assert [r.index for r in result.records] == list(range(10))
    assert [r.outputs["y"] for r in result.records if r.ok] == [i * i for i in range(10) if i != 3]
    (failure,) = result.failure_report()
    assert failure["inputs"] == {"i": 3} and "ValueError: bad parameter set" in failure["error"]
    assert failure["sweep"] == "squares" and failure["index"] == 3


def test_interrupted_sweep_resumes_from_its_checkpoint(tmp_path):
    with Runner("serial", chunk_size=2) as runner:
        run_batch(runner, "squares", square, items(), checkpoint=tmp_path, context="v1")
        path = tmp_path / "squares.jsonl"
        lines = path.read_text().splitlines()
        assert json.loads(lines[0])["items"] == 10 and len(lines) == 11
        path.write_text("\n".join(lines[:5]) + "\n" + lines[5][:7])  # killed mid-write after 4 records
        CALLS.clear()
        result = run_batch(runner, "squares", square, items(), checkpoint=tmp_path, context="v1")
    assert result.resumed == 3  # records 0-3 were written; 3 had failed, so it runs again
    assert sorted(CALLS) == [3] + list(range(4, 10))
    assert [r.outputs["y"] for r in result.records if r.ok] == [i * i for i in range(10) if i != 3]
    assert len(result.failures) == 1
    rows = [json.loads(line) for line in path.read_text().splitlines()]  # the cut line was dropped, not glued
    assert sorted(r["index"] for r in rows[1:] if r["error"] is None) == [i for i in range(10) if i != 3]
    assert run_batch(Runner("serial"), "squares", square, items(), checkpoint=tmp_path, context="v1").resumed == 9


def test_checkpoint_of_other_settings_is_not_reused(tmp_path):
    with Runner("serial") as runner:
        run_batch(runner, "squares", square, items(), checkpoint=tmp_path, context="v1")
        CALLS.clear()
        result = run_batch(runner, "squares", square, items(), checkpoint=tmp_path, context="v2")
    assert result.resumed == 0 and sorted(CALLS) == list(range(10))


def test_local_cluster_runs_the_batch_in_worker_processes(monkeypatch):
    """The items run in the workers, configured as the runner says; the workers ignore Ctrl-C (Dask's hook: this
    process handles it when they start)."""
    monkeypatch.setenv(TRIM, "65536")  # as an earlier cluster's nanny leaves it in this process
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)  # not inherited as SIG_IGN (xdist, background)
    try:
        with Runner(n_workers=2, chunk_size=3) as runner:
            assert runner.worker_count() == 2
            result = run_batch(runner, "squares", square, items())
            pids = run_batch(runner, "pids", _worker, [{}] * 8, chunk_size=1)
            handlers = runner.client.run(_sigint_handler)
    finally:
        signal.signal(signal.SIGINT, previous)
    assert len(handlers) == 2 and set(handlers.values()) == {repr(signal.SIG_IGN)}
    assert [r.outputs["y"] for r in result.records if r.ok] == [i * i for i in range(10) if i != 3]
    assert result.failures[0].inputs == {"i": 3}
    assert os.getpid() not in {r.outputs["pid"] for r in pids.records}
    # glibc's adaptive mmap threshold in the workers, no profiler thread; this process's environment given back
    assert {r.outputs["trim"] for r in pids.records} == {None}
    assert {r.outputs["profiling"] for r in pids.records} == {False}
    assert {r.outputs["threads"] for r in pids.records} == {"1"}
    assert os.environ[TRIM] == "65536"


def _worker(item):
    import dask
    return {"pid": os.getpid(), "trim": os.environ.get(TRIM),
            "profiling": dask.config.get("distributed.worker.profile.enabled"),
            "threads": os.environ.get("OMP_NUM_THREADS")}


@pytest.mark.parametrize("kwargs", [{"n_workers": 0}, {"chunk_size": 0}, {"n_workers": 1.5}, {"scheduler": ""}])
def test_runner_sizes_must_be_positive_integers(kwargs):
    with pytest.raises(AnalysisError, match=next(iter(kwargs))):
        Runner(**kwargs)


def test_runner_must_be_started_before_any_work(tmp_path):
    with pytest.raises(RunnerStateError, match="not started"):
        list(Runner().run_chunks(square, [[(0, {"i": 1})]]))
    CALLS.clear()
    with pytest.raises(RunnerStateError, match="not started"):
        run_batch(Runner(), "squares", square, items(), checkpoint=tmp_path)
    assert CALLS == [] and not list(tmp_path.iterdir())  # nothing run, no checkpoint written
    assert issubclass(RunnerStateError, RuntimeError)


@pytest.mark.parametrize("name", ["", "a/b"])
def test_sweep_name_must_be_a_file_stem(name, tmp_path):
    with pytest.raises(AnalysisError, match="name"):
        run_batch(Runner("serial"), name, square, items(), checkpoint=tmp_path)
    assert not list(tmp_path.iterdir())


def test_bad_chunk_size_is_refused_before_any_item_runs():
    CALLS.clear()
    with pytest.raises(AnalysisError, match="chunk_size"):
        run_batch(Runner("serial"), "squares", square, items(), chunk_size=0)
    assert CALLS == []


def test_sweep_result_reports_only_the_failures():
    with Runner("serial") as runner:
        result = run_batch(runner, "squares", square, items(5))
    assert isinstance(result, SweepResult) and result.runner.startswith("serial")
    assert [r.index for r in result.failures] == [3]


def _written(tmp_path):
    """A complete checkpoint of the squares sweep: its lines."""
    with Runner("serial") as runner:
        run_batch(runner, "squares", square, items(), checkpoint=tmp_path, context="v1")
    return (tmp_path / "squares.jsonl").read_text().splitlines()


@pytest.mark.parametrize("bad", ["42", "[1, 2]", "null", '"text"', "{not json"])
def test_a_line_that_is_not_a_record_is_refused_naming_the_file_before_any_work(bad, tmp_path):
    lines = _written(tmp_path)
    (tmp_path / "squares.jsonl").write_text("\n".join(lines[:3] + [bad] + lines[3:]) + "\n")
    CALLS.clear()
    with pytest.raises(AnalysisError, match=r"squares\.jsonl: line 4: .*--fresh"):
        run_batch(Runner("serial"), "squares", square, items(), checkpoint=tmp_path, context="v1")
    assert CALLS == []


@pytest.mark.parametrize("edit", [lambda r: r.pop("outputs"), lambda r: r.update(index=99),
                                  lambda r: r.update(inputs={"i": 7}), lambda r: r.update(outputs=None),
                                  lambda r: r["outputs"].update(y=1.0)])
def test_a_record_missing_a_field_or_edited_is_refused(edit, tmp_path):
    lines = _written(tmp_path)
    row = json.loads(lines[2])
    edit(row)
    lines[2] = json.dumps(row)
    (tmp_path / "squares.jsonl").write_text("\n".join(lines) + "\n")
    with pytest.raises(AnalysisError, match=r"squares\.jsonl: line 3: "):
        run_batch(Runner("serial"), "squares", square, items(), checkpoint=tmp_path, context="v1")


def test_a_checkpoint_of_other_code_is_run_afresh(tmp_path, monkeypatch):
    _written(tmp_path)
    monkeypatch.setattr(batch, "code_version", lambda task=None: "edited-code")
    CALLS.clear()
    result = run_batch(Runner("serial"), "squares", square, items(), checkpoint=tmp_path, context="v1")
    assert result.resumed == 0 and sorted(CALLS) == list(range(10))


def test_the_code_version_changes_with_the_projects_source(tmp_path, monkeypatch):
    """A copy of the project's layout: editing a module of a package, or its C source, changes the version."""
    (tmp_path / "analysis").mkdir()
    (tmp_path / "dynamics" / "native").mkdir(parents=True)
    (tmp_path / "dynamics" / "model.py").write_text("a = 1\n")
    (tmp_path / "dynamics" / "native" / "dop853.c").write_text("int a;\n")
    monkeypatch.setattr(batch, "__file__", str(tmp_path / "analysis" / "batch.py"))
    versions = []
    for path, text in ((None, None), ("dynamics/model.py", "a = 2\n"), ("dynamics/native/dop853.c", "int b;\n")):
        if path:
            (tmp_path / path).write_text(text)
        batch._hash_sources.cache_clear()
        versions.append(code_version())
    batch._hash_sources.cache_clear()
    assert len(set(versions)) == 3


def test_a_checkpoint_path_that_is_a_file_is_refused_and_kept(tmp_path):
    path = tmp_path / "run.checkpoint"
    path.write_text("mine")
    with pytest.raises(AnalysisError, match="is a file, not a checkpoint folder"):
        run_batch(Runner("serial"), "squares", square, items(), checkpoint=path)
    with pytest.raises(AnalysisError, match="is a file"):
        remove_checkpoint(path)
    assert path.read_text() == "mine"


def test_a_folder_of_other_files_is_neither_used_nor_deleted(tmp_path):
    folder = tmp_path / "run.checkpoint"
    folder.mkdir()
    (folder / "notes.txt").write_text("n")
    with pytest.raises(AnalysisError, match="folder of other files"):
        run_batch(Runner("serial"), "squares", square, items(), checkpoint=folder)
    with pytest.raises(AnalysisError, match="folder of other files"):
        remove_checkpoint(folder)
    assert (folder / "notes.txt").read_text() == "n" and len(list(folder.iterdir())) == 1


def test_a_checkpoint_carries_its_marker_and_is_removed(tmp_path):
    folder = tmp_path / "run.checkpoint"
    with Runner("serial") as runner:
        run_batch(runner, "squares", square, items(), checkpoint=folder)
    assert (folder / CHECKPOINT_MARKER).is_file() and checked_checkpoint(folder) == folder
    remove_checkpoint(folder)
    assert not folder.exists()


def test_too_many_workers_are_refused_with_the_bound(monkeypatch):
    with pytest.raises(AnalysisError, match=rf"n_workers: at most {max_workers()} \(4 per core"):
        Runner(n_workers=100000)


@pytest.mark.parametrize("address", ["localhost", "localhost:8786", "http://h:1", "tcp://h", "tcp://h:x",
                                     "tcp://h:99999", "tcp://:8786", 3])
def test_a_scheduler_that_is_not_an_address_is_refused(address):
    with pytest.raises(AnalysisError, match="scheduler: an address tcp://HOST:PORT"):
        Runner(address)
    with pytest.raises(AnalysisError, match="scheduler: an address tcp://HOST:PORT"):
        check_scheduler(address)


def test_a_scheduler_nobody_answers_is_refused(unused_port):
    with pytest.raises(AnalysisError, match=rf"scheduler tcp://127.0.0.1:{unused_port}: nothing answers there"):
        check_scheduler(f"tcp://127.0.0.1:{unused_port}")


@pytest.fixture
def unused_port():
    """A local port nothing listens on (bound, then released)."""
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def test_an_address_where_something_else_answers_is_not_a_scheduler():
    """A server that answers with something other than Dask's handshake (here an HTTP error)."""
    with socket.socket() as server:
        server.bind(("127.0.0.1", 0))
        server.listen()

        def answer():
            while True:  # the probe's connection, then the client's, until the server closes
                try:
                    connection, _ = server.accept()
                except OSError:
                    return
                with connection:
                    connection.sendall(b"HTTP/1.0 400 Bad Request\r\n\r\n")
        threading.Thread(target=answer, daemon=True).start()
        address = f"tcp://127.0.0.1:{server.getsockname()[1]}"
        with pytest.raises(AnalysisError, match=f"scheduler {address}: something answers there, but not a Dask "):
            check_scheduler(address)


def test_an_address_where_something_answers_nothing_is_not_a_scheduler():
    with socket.socket() as server:
        server.bind(("127.0.0.1", 0))
        server.listen()
        address = f"tcp://127.0.0.1:{server.getsockname()[1]}"
        with pytest.raises(AnalysisError, match=f"scheduler {address}: something answers there, but not a Dask "):
            check_scheduler(address, timeout_s=0.5)


def test_a_running_scheduler_passes_the_check():
    from distributed import LocalCluster
    with LocalCluster(n_workers=0, processes=False, protocol="tcp", scheduler_port=0,
                      dashboard_address=None) as cluster:
        assert check_scheduler(cluster.scheduler_address) == cluster.scheduler_address


def test_a_sweep_file_that_is_a_folder_is_refused(tmp_path):
    (tmp_path / "squares.jsonl").mkdir()
    (tmp_path / CHECKPOINT_MARKER).touch()
    with pytest.raises(AnalysisError, match=r"squares\.jsonl: is not a file; .*--fresh"):
        run_batch(Runner("serial"), "squares", square, items(), checkpoint=tmp_path)


def test_a_checkpoint_from_before_the_marker_is_recognised_and_run_afresh(tmp_path):
    """A folder of sweep files only (each starting with its header), as an older run left it: a checkpoint."""
    folder = tmp_path / "run.checkpoint"
    folder.mkdir()
    (folder / "squares.jsonl").write_text('{"sweep": "squares", "fingerprint": "0123456789abcdef", "items": 10}\n'
                                          '{"index": 0, "inputs": {"i": 0}, "outputs": {"y": 5}, "error": null}\n')
    CALLS.clear()
    result = run_batch(Runner("serial"), "squares", square, items(), checkpoint=folder)
    assert result.resumed == 0 and sorted(CALLS) == list(range(10)) and (folder / CHECKPOINT_MARKER).is_file()
    remove_checkpoint(folder)
    assert not folder.exists()


def _sigint_handler() -> str:
    return repr(signal.getsignal(signal.SIGINT))


def test_importing_the_worker_preload_leaves_this_process_s_ctrl_c_alone():
    """Only Dask's hook in a worker ignores SIGINT: a test or tool that imports the module keeps its Ctrl-C."""
    import importlib

    import analysis.worker_signals
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)  # as in a terminal, not a background job
    try:
        importlib.reload(analysis.worker_signals)
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    finally:
        signal.signal(signal.SIGINT, previous)


def test_ctrl_c_while_the_workers_start_is_honoured_once_they_have(monkeypatch):
    """A SIGINT during the cluster's start is neither lost nor acted on inside Dask's start (which cannot always be
    closed half-way): it interrupts as the start ends, with the cluster closed (the workers themselves ignore it:
    test_local_cluster_runs_the_batch_in_worker_processes)."""
    import distributed

    start, started = distributed.LocalCluster, []

    def interrupted_start(*args, **kwargs):  # the Ctrl-C arrives as the first start runs, whatever the machine's speed
        if not started:
            os.kill(os.getpid(), signal.SIGINT)
        started.append(start(*args, **kwargs))  # not reached if the interrupt is acted on inside the start
        return started[-1]

    monkeypatch.setattr(distributed, "LocalCluster", interrupted_start)
    # a Ctrl-C raises here as in a terminal's Python (a pytest-xdist worker ignores SIGINT)
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    runner = Runner(None, n_workers=1)
    try:
        with pytest.raises(KeyboardInterrupt):
            with runner:
                pytest.fail("the interrupt was lost")
    finally:
        signal.signal(signal.SIGINT, previous)
    assert len(started) == 1 and started[0].status.name == "closed", "the start was cut, or its cluster left running"
    assert runner.client is None and runner._cluster is None


def _dies_once(item):
    """Kills its worker process the first time it runs (a marker file says it has), then returns its item."""
    marker = Path(item["marker"])
    if not marker.exists():
        marker.write_text("died")
        os._exit(1)
    return {"i": item["i"]}


def test_a_chunk_lost_with_its_worker_is_run_again_not_failed(tmp_path, monkeypatch):
    """The scheduler set to give up on a task at its first killed worker (allowed-failures 0): the chunk is
    submitted again and its items complete; only a second loss would mark them failed."""
    import dask

    monkeypatch.setenv(TRIM, "65536")
    with dask.config.set({"distributed.scheduler.allowed-failures": 0}):
        with Runner(n_workers=1, chunk_size=1) as runner:
            result = run_batch(runner, "dies", _dies_once, [{"i": 1, "marker": str(tmp_path / "m")}])
    assert [r.outputs for r in result.records] == [{"i": 1}] and (tmp_path / "m").exists(), result.records
