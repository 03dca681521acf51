"""Local elasticities: central differences on the baseline, and the optimum two independent ways."""
import numpy as np
import pytest

from dynamics.parameters import DEFAULT
from ocp.constraints import path_constraints, residual_sway_rad
from studies.analysis import local
from studies.analysis.batch import Record, Runner, SweepResult
from studies.analysis.cases import BASELINE
from studies.analysis.optimum import initial_guess, parametric_for, spec_for


def test_central_elasticity_of_a_power_law_is_its_exponent():
    base = DEFAULT
    items = local.step_items(("k_c", "end_centroid_angle_rad"), base, 1e-3)
    records = []
    for i, item in enumerate(items):
        (name, value), = item["overrides"].items()
        y = (value / base.k_c) ** 2.5 if name == "k_c" else 1.0 + 3.0 * value  # end angle: nominal 0
        records.append(Record(i, item, {"lowering_time_s": y}))
    el = local.central_elasticities(items, SweepResult("t", records, 0.0), {"lowering_time_s": 1.0}, base,
                                    outputs=("lowering_time_s",))["lowering_time_s"]
    assert el["k_c"] == pytest.approx(2.5, rel=1e-5)
    assert el["end_centroid_angle_rad"] == pytest.approx(3.0 * local.REFERENCE_SCALE["end_centroid_angle_rad"])


def test_baseline_time_scales_with_ratio_over_drum_radius():
    """At constant engine rpm the drum turns at n/i and pays out R_t per radian: t ∝ i / R_t, nearly exactly."""
    with Runner("serial") as runner:
        result = local.simulated_case(runner, BASELINE, DEFAULT, names=("transmission_ratio", "R_t", "l3"))
    el = result.elasticities
    assert el["lowering_time_s"]["transmission_ratio"] == pytest.approx(1.0, abs=1e-3)
    assert el["lowering_time_s"]["R_t"] == pytest.approx(-1.0, abs=1e-3)
    assert all(el[out]["l3"] == 0.0 for out in el)  # l3 is not in the model
    check = result.extra["step_check"]["by_step"]  # k_c at three steps: the same elasticities
    values = [check[s]["min_tension_N"] for s in ("0.001", "0.0001", "1e-05")]
    assert max(values) - min(values) < 1e-3 * abs(values[0])


def test_parametric_nlp_constraints_are_ocps(nominal_optimum, random_states):
    """The parametric copy poses the same path constraints and residual sway as ocp/ at the nominal p."""
    problem, solution = nominal_optimum
    parametric = parametric_for(spec_for(problem, solution))  # cached: the serial re-solves below reuse it
    ocp_fns = path_constraints(problem.model, problem.params, problem.p_vec, problem.limits,
                               problem.static_load_torque_Nm)
    u = np.linspace(-0.5, 0.5, random_states.shape[0])[None, :]
    ours = np.array(parametric.path_function(random_states.T, u, problem.p_vec, problem.x0)).T
    for j, name in enumerate(parametric.path_names):
        theirs = np.array(ocp_fns[name].fn(random_states.T, u)).ravel()
        if name == "braking":  # ours is stop tension − brake limit, ≤ 0
            theirs = theirs - problem.brake_tension_limit_N
        np.testing.assert_allclose(ours[:, j], theirs, rtol=1e-9, atol=1e-6, err_msg=name)
    sway = residual_sway_rad(problem.model, problem.params, problem.p_vec)
    np.testing.assert_allclose(np.array(parametric.sway_function(random_states.T, problem.p_vec)).ravel(),
                               np.array(sway(random_states.T)).ravel(), rtol=1e-9)


def test_optimum_elasticities_two_ways_agree_and_match_the_trapezoid(nominal_optimum):
    """Envelope theorem against re-solves; and the ratio's elasticity is 1 − (v/a)/T on the trapezoid bound,
    T = D/v + v/a with v and a both ∝ 1/i."""
    problem, solution = nominal_optimum
    with Runner("serial") as runner:
        result = local.optimum(runner, problem, solution, names=("transmission_ratio", "k_c", "l6"),
                               resolve_top=2)
    extra = result.extra
    assert extra["parametric_final_time_s"] == pytest.approx(solution.collocation.final_time_s, rel=1e-9)
    assert set(extra["resolved_parameters"]) == {"transmission_ratio", "l6"}
    for row in extra["comparison"][:2]:
        assert row["agree"] and row["relative_difference"] < 1e-3, row
    T = extra["parametric_final_time_s"]
    ramp_s = problem.limits.engine_rpm_max / problem.limits.engine_rpm_rate_max
    assert result.elasticities["lowering_time_s"]["transmission_ratio"] == pytest.approx(1 - ramp_s / T, abs=2e-3)
    assert result.elasticities["peak_tension_N"]["k_c"] is None  # not re-solved
    assert result.nominal["passed"]


def test_initial_guess_round_trips_the_ocp_solution(nominal_optimum):
    problem, solution = nominal_optimum
    w = initial_guess(problem, solution)
    assert w[0] == solution.collocation.final_time_s and w.size == 1 + 10 * 151 + 10 * 450 + 150 + 1
