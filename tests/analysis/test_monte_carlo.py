"""Monte Carlo: Wilson intervals, event probabilities over completed runs (failures counted apart), the
seeded batch of uniform samples."""
from types import SimpleNamespace

import numpy as np
import pytest

from analysis import (AnalysisError, Record, Runner, SweepResult, event_probabilities, probability, quantiles,
                      run_monte_carlo, wilson_interval)

FACTORS = (SimpleNamespace(name="a", low=0.0, high=1.0), SimpleNamespace(name="b", low=-2.0, high=-1.0))


def test_wilson_interval_known_values():
    assert wilson_interval(0, 100) == (0.0, pytest.approx(0.0370, abs=1e-4))  # the "rule of three" region
    low, high = wilson_interval(50, 100)
    assert low == pytest.approx(0.4038, abs=1e-4) and high == pytest.approx(0.5962, abs=1e-4)
    assert wilson_interval(10, 10)[1] == 1.0 and wilson_interval(10, 10)[0] == pytest.approx(0.7225, abs=1e-4)
    assert wilson_interval(0, 0) == (0.0, 1.0)
    assert probability(3, 12)["p"] == 0.25 and probability(0, 0)["p"] is None


@pytest.mark.parametrize("events, n", [(5, 4), (-1, 4), (1, -1), (1.5, 4)])
def test_wilson_interval_refuses_impossible_counts(events, n):
    with pytest.raises(AnalysisError):
        wilson_interval(events, n)


def test_quantiles_of_a_known_sample():
    q = quantiles(list(range(101)))
    assert (q["mean"], q["p05"], q["p50"], q["p95"], q["min"], q["max"]) == (50.0, 5.0, 50.0, 95.0, 0.0, 100.0)
    assert quantiles([]) == {}


def test_event_probabilities_count_over_the_completed_runs_and_failures_apart():
    records = [Record(0, {}, {"y": 1.0}), Record(1, {}, {"y": 3.0}), Record(2, {}, {"y": 5.0}),
               Record(3, {}, None, "RuntimeError: boom")]
    summary = event_probabilities(SweepResult("mc", records, 0.0), {"high": lambda o: o["y"] > 2.0,
                                                                   "never": lambda o: False})
    assert (summary["samples"], summary["completed"], summary["failed"]) == (4, 3, 1)
    assert summary["high"]["events"] == 2 and summary["high"]["p"] == pytest.approx(2 / 3)
    assert summary["never"] == probability(0, 3)


def add(item):
    return {"y": item["a"] + item["b"]}


def row_item(row):
    return {"a": float(row[0]), "b": float(row[1])}


def test_run_monte_carlo_is_seeded_inside_the_ranges_and_runs_every_sample():
    with Runner("serial") as runner:
        first = run_monte_carlo(runner, "mc", add, FACTORS, row_item, 200, 5)
        again = run_monte_carlo(runner, "mc", add, FACTORS, row_item, 200, 5)
        other = run_monte_carlo(runner, "mc", add, FACTORS, row_item, 200, 6)
    assert first.samples.shape == (200, 2) and (first.samples == again.samples).all()
    assert not (first.samples == other.samples).all()
    for j, factor in enumerate(FACTORS):
        assert first.samples[:, j].min() >= factor.low and first.samples[:, j].max() <= factor.high
    y = np.array([r.outputs["y"] for r in first.sweep.records])
    np.testing.assert_allclose(y, first.samples.sum(axis=1))  # each record is its own sample's run


def test_run_monte_carlo_refuses_a_bad_size_before_running():
    calls = []
    with Runner("serial") as runner, pytest.raises(AnalysisError, match="n: must be an integer ≥ 1"):
        run_monte_carlo(runner, "mc", lambda item: calls.append(item) or {}, FACTORS, row_item, 0, 1)
    assert calls == []
