"""The batch runner: every item ends as a record, failures keep their inputs, checkpoints resume."""
import json
import os

import pytest

from analysis import AnalysisError, Runner, RunnerStateError, SweepResult, run_batch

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
    monkeypatch.setenv(TRIM, "65536")  # as an earlier cluster's nanny leaves it in this process
    with Runner(n_workers=2, chunk_size=3) as runner:
        assert runner.worker_count() == 2
        result = run_batch(runner, "squares", square, items())
        pids = run_batch(runner, "pids", _worker, [{}] * 8, chunk_size=1)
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
