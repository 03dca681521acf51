"""The cases and their outputs: the baseline as the survey sees it, a schedule followed open loop."""
import pytest

from dynamics import DEFAULT, DEFAULT_VARIANT, ConstantRpm, Simulator
from ocp import EngineRpmSchedule, ScheduleError
from robustness import FACTORS, item_maker
from robustness.cases import OUTPUTS, Case, baseline_case, evaluate, schedule_cases


def test_baseline_is_the_1400_rpm_run_on_the_consistent_unilateral_model():
    out = evaluate(baseline_case(), DEFAULT)
    tr = Simulator(DEFAULT, DEFAULT_VARIANT).run(ConstantRpm(1400.0)(DEFAULT))
    assert DEFAULT_VARIANT.cable == "consistent" and DEFAULT_VARIANT.unilateral
    assert out["lowering_time_s"] == pytest.approx(tr.lowering_time_s, abs=1e-9)
    assert out["peak_tension_N"] == pytest.approx(tr.tension_N.max()) and out["reached_end"]
    assert out["peak_tension_time_s"] == 0.0  # the static start tension
    assert 0 < out["residual_sway_rad"] < 1e-3 and not out["slack"]
    assert set(OUTPUTS) <= set(out)


def test_schedule_followed_open_loop_reproduces_its_verification(nominal_optimum):
    problem, solution = nominal_optimum
    exact, = schedule_cases(solution.schedule, cycle_s=None)
    out = evaluate(exact, DEFAULT)
    assert out["lowering_time_s"] == pytest.approx(solution.lowering_time_s, abs=1e-6)
    assert out["residual_sway_rad"] == pytest.approx(solution.verification.residual_sway_rad, rel=0.05)
    assert out["min_tension_N"] == pytest.approx(solution.verification.trajectory.tension_N.min(), rel=1e-3)
    cycled, = schedule_cases(solution.schedule)  # on the 10 ms automation cycle: within 0.1 %
    on_cycle = evaluate(cycled, DEFAULT)
    for key in ("lowering_time_s", "peak_tension_N", "min_tension_N"):
        assert on_cycle[key] == pytest.approx(out[key], rel=1e-3), key


def test_a_slower_drum_never_brings_the_schedule_to_horizontal(nominal_optimum):
    _, solution = nominal_optimum
    case, = schedule_cases(solution.schedule)
    slower = evaluate(case, DEFAULT.replace(transmission_ratio=DEFAULT.transmission_ratio * 1.005))
    faster = evaluate(case, DEFAULT.replace(transmission_ratio=DEFAULT.transmission_ratio * 0.995))
    assert not slower["reached_end"] and slower["lowering_time_s"] is None
    assert faster["reached_end"] and faster["lowering_time_s"] < solution.lowering_time_s - 0.2


def test_engine_schedule_goes_through_the_bridges_ratio():
    sched = EngineRpmSchedule((0.0, 1.0, 2.0), (0.0, 1800.0, 0.0), cycle_s=None)
    table = sched(DEFAULT.replace(transmission_ratio=100.0))
    assert table.drum_speed_rad_s[1] == pytest.approx(1800 * 2 * 3.141592653589793 / 60 / 100.0)
    with pytest.raises(ScheduleError, match="closer than"):
        EngineRpmSchedule((0.0, 0.001, 1.0), (0.0, 1.0, 0.0))(DEFAULT)


def test_a_third_case_is_one_case_object():
    slower = Case("test_1200rpm", ConstantRpm(1200.0), description="test", stops_drum=False)
    assert evaluate(slower, DEFAULT)["lowering_time_s"] > evaluate(baseline_case(), DEFAULT)["lowering_time_s"]


def test_factors_set_the_documented_fields():
    make = item_maker(FACTORS, DEFAULT)
    item = make([1.3, 1.1, 1.0, -1.0, 0.002, 0.99])
    o = item["overrides"]
    assert o["k_c"] == pytest.approx(1.3 * DEFAULT.k_c)
    assert o["m_b"] == pytest.approx(1.1 * DEFAULT.m_b) and o["J_b"] == pytest.approx(1.1 * DEFAULT.J_b)
    assert o["b_c"] == pytest.approx(2 * DEFAULT.b_c)
    assert o["b_fs"] == pytest.approx(0.5 * DEFAULT.b_fs) and o["b_ro"] == pytest.approx(0.5 * DEFAULT.b_ro)
    assert o["gamma6"] == pytest.approx(DEFAULT.gamma6 + 0.002)
    assert o["transmission_ratio"] == pytest.approx(0.99 * DEFAULT.transmission_ratio)
    assert item["x"]["gamma6"] == 0.002
    DEFAULT.replace(**o)  # every override is a valid parameter set


def test_schedule_with_the_damping_controller_lands_and_stays_taut(nominal_optimum):
    """The third case: the schedule through the hydraulic drive with the damping controller reaches the
    horizontal (its encoder loop pays back what the damping held back) without slack."""
    _, solution = nominal_optimum
    cases = {c.name: c for c in schedule_cases(solution.schedule, with_controller=True)}
    damped = evaluate(cases["min_time_damping_controller"], DEFAULT)
    assert damped["reached_end"] and not damped["slack"]
    assert abs(damped["lowering_time_s"] - solution.lowering_time_s) < 0.01 * solution.lowering_time_s
    assert damped["min_tension_N"] > 20e3
