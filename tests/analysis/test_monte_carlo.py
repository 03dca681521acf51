"""Monte Carlo probabilities and their Wilson intervals; failed runs are counted, not dropped."""
import pytest

from studies.analysis.batch import Record, SweepResult
from studies.analysis.monte_carlo import probability, robustness, uniform_samples, wilson_interval
from studies.analysis.ranges import FACTORS


def test_wilson_interval_known_values():
    assert wilson_interval(0, 100) == (0.0, pytest.approx(0.0370, abs=1e-4))  # the "rule of three" region
    low, high = wilson_interval(50, 100)
    assert low == pytest.approx(0.4038, abs=1e-4) and high == pytest.approx(0.5962, abs=1e-4)
    assert wilson_interval(10, 10)[1] == 1.0 and wilson_interval(10, 10)[0] == pytest.approx(0.7225, abs=1e-4)
    assert probability(3, 12)["p"] == 0.25


def run(i, lowering, peak, slack=False):
    return Record(i, {"overrides": {}}, {"lowering_time_s": lowering, "peak_tension_N": peak, "slack": slack})


def test_robustness_counts_each_event_over_the_completed_runs():
    records = [run(0, 60.0, 150e3), run(1, 64.0, 170e3), run(2, None, 150e3, slack=True), run(3, 62.9, 150e3),
               Record(4, {"overrides": {"k_c": 1.0}}, None, "SimulationError: boom")]
    result = robustness(SweepResult("mc", records, 1.0), nominal_lowering_time_s=60.0, tension_max_N=162e3)
    assert result["samples"] == 5 and result["completed"] == 4 and result["failed"] == 1
    assert result["p_tension_exceeded"]["events"] == 1
    assert result["p_slack"]["events"] == 1
    assert result["p_overrun"]["events"] == 2  # 64 s > 1.05 × 60 s, and the one that never got there
    assert result["p_end_not_reached"]["events"] == 1
    assert result["overrun_threshold_s"] == pytest.approx(63.0)


def test_samples_are_seeded_and_inside_the_ranges():
    a, b = uniform_samples(FACTORS, 200, 5), uniform_samples(FACTORS, 200, 5)
    assert (a == b).all() and not (a == uniform_samples(FACTORS, 200, 6)).all()
    for j, factor in enumerate(FACTORS):
        assert a[:, j].min() >= factor.low and a[:, j].max() <= factor.high
