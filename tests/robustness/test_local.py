"""Local elasticities: central differences on the baseline, and the optimum two independent ways."""
import pytest

from analysis import Runner
from dynamics import DEFAULT
from robustness import local
from robustness.cases import baseline_case
from robustness.optimum import OptimumSpec


def test_baseline_time_scales_with_ratio_over_drum_radius():
    """At constant engine rpm the drum turns at n/i and pays out R_t per radian: t ∝ i / R_t, nearly exactly."""
    with Runner("serial") as runner:
        result = local.simulated_case(runner, baseline_case(), DEFAULT, names=("transmission_ratio", "R_t", "l3"))
    el = result.elasticities
    assert el["lowering_time_s"]["transmission_ratio"] == pytest.approx(1.0, abs=1e-3)
    assert el["lowering_time_s"]["R_t"] == pytest.approx(-1.0, abs=1e-3)
    assert all(el[out]["l3"] == 0.0 for out in el)  # l3 is not in the model
    check = result.details["step_check"]["by_step"]  # k_c at three steps: the same elasticities
    values = [check[s]["min_tension_N"] for s in ("0.001", "0.0001", "1e-05")]
    assert max(values) - min(values) < 1e-3 * abs(values[0])


def test_optimum_elasticities_two_ways_agree_and_match_the_trapezoid(nominal_optimum):
    """Envelope theorem against re-solves; and the ratio's elasticity is 1 − (v/a)/T on the trapezoid bound,
    T = D/v + v/a with v and a both ∝ 1/i."""
    problem, solution = nominal_optimum
    names = ("transmission_ratio", "k_c", "l6")
    gradient = problem.time_gradient(solution, names)
    with Runner("serial") as runner:
        result = local.optimum(runner, OptimumSpec(problem.params, problem.limits), solution, gradient, names=names,
                               resolve_top=2)
    details = result.details
    assert set(details["resolved_parameters"]) == {"transmission_ratio", "l6"}
    for row in details["comparison"][:2]:
        assert row["agree"] and row["relative_difference"] < 1e-3, row
    ramp_s = problem.limits.engine_rpm_max / problem.limits.engine_rpm_rate_max
    T = details["final_time_s"]
    assert result.elasticities["lowering_time_s"]["transmission_ratio"] == pytest.approx(1 - ramp_s / T, abs=2e-3)
    assert result.elasticities["peak_tension_N"]["k_c"] is None  # not re-solved
    assert result.nominal["passed"]
