"""Sobol indices through the library's pipeline (SALib sampling, the batch runner, SALib analysis) on a
function with known indices, and what the pipeline does with failed or undefined runs."""
import numpy as np
import pytest

from analysis import AnalysisError, Runner, morris_samples, run_global, sobol_samples

from . import ishigami

TOLERANCE = 0.05


def run_ishigami(runner, n, seed=7, **kw):
    return run_global("sobol", runner, "ishigami", ishigami.PROBLEM, ishigami.task, ishigami.item, ("y",), n, seed,
                      chunk_size=512, **kw)


# None: a real dask.distributed LocalCluster, slow: its statistics need the 4096 base samples; the cluster path
# of the batch runner is tested by default in test_batch.py
@pytest.mark.parametrize("scheduler", ["serial", pytest.param(None, marks=pytest.mark.slow)])
def test_ishigami_first_order_and_total_indices_match_the_known_values(scheduler):
    with Runner(scheduler, n_workers=2) as runner:
        result = run_ishigami(runner, 4096)
    indices = result.indices["y"]
    assert len(result.sweep.records) == 4096 * 5 and not result.sweep.failures
    for name, known in ishigami.S1.items():
        assert indices[name]["S1"] == pytest.approx(known, abs=TOLERANCE), name
        assert indices[name]["S1_conf"] < TOLERANCE
    for name, known in ishigami.ST.items():
        assert indices[name]["ST"] == pytest.approx(known, abs=TOLERANCE), name


def test_the_tolerance_separates_the_indices():
    """±0.05 is tight enough that swapped or zeroed indices would fail the test above."""
    values = list(ishigami.S1.values())
    assert min(abs(a - b) for i, a in enumerate(values) for b in values[i + 1:]) > 2 * TOLERANCE


def test_a_failed_run_blocks_the_indices_and_is_reported():
    def item(row):
        return {"x": {"x1": float(row[0]), "x2": float(row[1]), "x3": float(row[2])}, "poison": bool(row[0] > 3.0)}

    with Runner("serial") as runner:
        result = run_global("sobol", runner, "poisoned", ishigami.PROBLEM, poisoned_task, item, ("y",), 64, 1)
    assert result.indices["y"] is None and "failed" in result.notes["y"]
    assert result.sweep.failures and all(f.inputs["poison"] for f in result.sweep.failures)


def poisoned_task(item):
    if item["poison"]:
        raise RuntimeError("integrator failed")
    return ishigami.task(item)


def test_undefined_outputs_are_censored_only_when_asked():
    def task(item):
        return {"y": None if item["x"]["x1"] > 2.0 else item["x"]["x1"]}

    with Runner("serial") as runner:
        plain = run_global("sobol", runner, "censor", ishigami.PROBLEM, task, ishigami.item, ("y",), 32, 1)
        censored = run_global("sobol", runner, "censor", ishigami.PROBLEM, task, ishigami.item, ("y",), 32, 1,
                              censor={"y": 5.0})
    assert plain.indices["y"] is None and "undefined" in plain.notes["y"]
    assert censored.indices["y"]["x1"]["ST"] > 0.9 and censored.censored["y"] > 0


def test_sobol_base_sample_must_be_a_power_of_two():
    with pytest.raises(AnalysisError, match=r"n \(the Sobol base sample\) must be a power of 2 .*got 100; "
                                            r"nearest: 64 or 128"):
        sobol_samples(ishigami.PROBLEM, 100, 0)
    assert sobol_samples(ishigami.PROBLEM, 8, 0).shape == (8 * 5, 3)


def test_bad_sizes_are_refused_before_any_run():
    rows = []

    def item(row):
        rows.append(row)
        return ishigami.item(row)

    with Runner("serial") as runner:
        with pytest.raises(AnalysisError, match="power of 2"):
            run_global("sobol", runner, "bad", ishigami.PROBLEM, ishigami.task, item, ("y",), 100, 0)
        with pytest.raises(AnalysisError, match="trajectories"):
            run_global("morris", runner, "bad", ishigami.PROBLEM, ishigami.task, item, ("y",), 1, 0)
        with pytest.raises(AnalysisError, match="method"):
            run_global("fast", runner, "bad", ishigami.PROBLEM, ishigami.task, item, ("y",), 64, 0)
        with pytest.raises(AnalysisError, match="censor"):
            run_global("sobol", runner, "bad", ishigami.PROBLEM, ishigami.task, item, ("y",), 64, 0,
                       censor={"z": 1.0})
    assert rows == []


def test_a_problem_whose_sizes_disagree_is_refused():
    bad = dict(ishigami.PROBLEM, num_vars=2)
    with pytest.raises(AnalysisError, match="num_vars"):
        sobol_samples(bad, 8, 0)
    with pytest.raises(AnalysisError, match="num_vars"):
        morris_samples(bad, 4, 0)


def test_morris_ranks_the_ishigami_factors():
    with Runner("serial") as runner:
        result = run_global("morris", runner, "ishigami_morris", ishigami.PROBLEM, ishigami.task, ishigami.item,
                            ("y",), 50, 3)
    mu = {k: v["mu_star"] for k, v in result.indices["y"].items()}
    assert mu["x2"] > mu["x3"] and mu["x1"] > mu["x3"] * 0.5 and np.isfinite(list(mu.values())).all()
