"""The shrinking-horizon NMPC on measured signals: it lands a bridge it was not designed for near that bridge's
own optimum on both drives, its estimator finds the bridge, it recovers a knock of the span, and a re-plan that
fails leaves the plan it had (the lowering still ends safely)."""
import dataclasses
import math

import numpy as np
import pytest

from controllers import ENGINE, HYDRAULIC, SENSORS, verify_automation
from controllers.errors import DesignError
from controllers.nmpc import LAST_REPLAN_S, NmpcDrive, Plan, ShrinkingHorizonPlanner
from dynamics.drive import FeedbackLaw
from dynamics.model import STATE_INDEX
from dynamics.parameters import DEFAULT
from dynamics.simulate import Simulator
from ocp import MinimumTimeLowering, ScheduleRun

ODD = DEFAULT.replace(transmission_ratio=0.99 * DEFAULT.transmission_ratio, k_c=0.7 * DEFAULT.k_c)
LANDING_RAD = math.radians(0.1)


@pytest.fixture(scope="module")
def design(nominal_optimum):
    return nominal_optimum[1]


@pytest.fixture(scope="module")
def own_optimum_s():
    """The odd bridge's own optimum (the OCP on its true parameters)."""
    return MinimumTimeLowering(ODD).solve().lowering_time_s


@pytest.fixture(scope="module")
def engine_run(design):
    drive = NmpcDrive(Simulator(ODD), design, ENGINE, seed=3)
    return drive, *verify_automation(drive)


def test_a_replan_from_the_optimum_s_own_state_keeps_its_remaining_time(design):
    """The tail of an optimum is optimal: re-planned on the coarse mesh from the optimum's state at 20 s, the rest
    of the lowering takes the optimum's remaining time within 0.5 % (the meshes' difference)."""
    planner = ShrinkingHorizonPlanner(MinimumTimeLowering(DEFAULT, intervals=30))
    x20 = design.collocation.sample(np.array([20.0]))[0]
    solution = planner.solve(20.0, x20, design.parameter_vector, DEFAULT.transmission_ratio,
                             Plan(0.0, design.collocation))
    assert solution.success
    assert solution.final_time_s == pytest.approx(design.collocation.final_time_s - 20.0, rel=5e-3)


def test_the_last_re_plan_takes_over_before_the_design_plan_s_final_stop(design):
    """LAST_REPLAN_S covers the design optimum's final deceleration: from the last instant at its top drum speed
    (within 1 %) to rest."""
    t_s, speed = np.asarray(design.schedule.t_s), np.asarray(design.schedule.drum_speed_rad_s)
    stop_starts_s = t_s[np.flatnonzero(speed >= 0.99 * speed.max())[-1]]
    assert 0.5 * LAST_REPLAN_S < t_s[-1] - stop_starts_s <= LAST_REPLAN_S


def test_on_the_engine_path_it_lands_the_odd_bridge_within_2_percent_of_its_own_optimum(engine_run, own_optimum_s):
    """Ratio −1 %, k_c −30 %, noisy instruments: landed within ±0.1° with the drum stopped, every limit kept (the
    tight-tolerance verification), the drum's stop within 2 % of the bridge's own optimum."""
    drive, run, verification = engine_run
    assert abs(verification.worst["end_reached"].worst_value) <= LANDING_RAD
    assert all(r.relative_violation == 0.0 for n, r in verification.worst.items() if n != "end_reached")
    assert run.stop_time_s <= 1.02 * own_optimum_s
    assert sum(r.used for r in drive.replans) >= 45  # it re-planned throughout (once a second over ~55 s)
    assert drive.log == []  # honest instruments: the safety layer raised no alarm


def test_the_estimator_in_the_loop_finds_the_odd_bridge(engine_run):
    """After 10 s the EKF has the ratio within 0.2 % and k_c within 3 % (from the design's 1 and 1)."""
    drive = engine_run[0]
    late = [factors for t, factors in drive.estimates if t >= 10.0]
    assert len(late) >= 30
    assert all(f["transmission_ratio"] == pytest.approx(0.99, rel=2e-3) for f in late)
    assert all(f["k_c"] == pytest.approx(0.7, rel=3e-2) for f in late)


def _knocked(drive: NmpcDrive, t_knock_s: float, step_rad: float):
    """A run whose span angle is knocked by step_rad at t_knock_s (the state changed, the law carries on)."""
    sim, (law, safety) = drive.simulator, drive.closed_loop().feedback_law()
    before = sim.run(law, t_max_s=t_knock_s, events=())
    x = before.states[-1].copy()
    x[STATE_INDEX["omega_rad"]] += step_rad
    shifted = FeedbackLaw(lambda t, state: law.law(t + t_knock_s, state), float(x[STATE_INDEX["drum_speed_rad_s"]]),
                          law.sample_time_s)
    after = sim.run(shifted, t_max_s=drive.horizon_s - t_knock_s, initial_state=x, events=())

    def joined(a, b):
        return np.concatenate([a, b[1:]])

    trajectory = dataclasses.replace(
        before, t_s=joined(before.t_s, after.t_s + t_knock_s), states=np.vstack([before.states, after.states[1:]]),
        drum_acceleration_rad_s2=joined(before.drum_acceleration_rad_s2, after.drum_acceleration_rad_s2),
        outputs={k: joined(before.outputs[k], after.outputs[k]) for k in before.outputs})
    run = ScheduleRun.of(trajectory)
    return run, MinimumTimeLowering(sim.params, drive.limits).verify_run(run, run.stop_time_s, []), safety.log


@pytest.fixture(scope="module")
def own_hydraulic_optimum_s():
    """The odd bridge's own optimum on the hydraulic drive (no transmission: the design's drum limits)."""
    return MinimumTimeLowering(ODD.replace(transmission_ratio=DEFAULT.transmission_ratio)).solve().lowering_time_s


# every re-plan failing over a whole lowering is slow: a failed re-plan keeping its plan is test_nmpc_engine_limit's
@pytest.mark.parametrize("max_iterations", [pytest.param(40, id="re-planning"),
                                            pytest.param(1, marks=pytest.mark.slow, id="every-re-plan-fails")])
def test_it_recovers_a_knock_of_the_span_and_a_failed_re_plan_keeps_the_plan(design, own_hydraulic_optimum_s,
                                                                             max_iterations):
    """The span knocked up by 1.5 mrad at 50 s on the odd bridge (hydraulic drive; a knock of the state in one instant
    moves the tension by ~10 kN per mrad, and beyond SPIKE_N the safety layer rightly names it a load-pin spike and
    stops: the knock stays under it). Re-planning, the NMPC lands within
    ±0.1° with the sway within its limit, never slack, within 2 % of the own optimum. When every re-plan fails
    (one IPOPT iteration allowed), it keeps the design's plan (never nothing): it still lands within ±0.1°, never
    slack, by creeping the last of the way (the softer cable needs more drum), more than 5 s later."""
    drive = NmpcDrive(Simulator(ODD), design, HYDRAULIC, seed=2, max_iterations=max_iterations)
    run, verification, log = _knocked(drive, 50.0, 0.0015)
    assert log == []
    assert abs(verification.worst["end_reached"].worst_value) <= LANDING_RAD
    assert verification.worst["residual_sway"].relative_violation == 0.0
    assert verification.worst["slack"].relative_violation == 0.0
    assert verification.worst["braking"].relative_violation == 0.0
    if max_iterations == 1:
        assert not any(r.used for r in drive.replans) and drive.replans
        assert {r.reason for r in drive.replans} == {"not converged"}
        assert run.stop_time_s > own_hydraulic_optimum_s + 5.0
    else:
        assert run.stop_time_s <= 1.02 * own_hydraulic_optimum_s


@pytest.mark.parametrize("period_s", [2.0, 0.2025])
def test_a_period_out_of_range_or_off_the_ticks_is_refused(design, period_s):
    with pytest.raises(DesignError, match=r"period_s \[s\]"):
        NmpcDrive(Simulator(DEFAULT), design, HYDRAULIC, period_s=period_s)


def test_a_plan_reads_its_solution_from_its_own_start(design):
    """A plan taking over at 10 s is its solution shifted by 10 s: speed, drum angle, accelerations; 0 after its end."""
    coll = design.collocation
    plan = Plan(10.0, coll)
    t = np.array([0.3, 7.0, 30.0])
    np.testing.assert_allclose([plan.drum_speed_rad_s(10.0 + s) for s in t],
                               np.interp(t, coll.t_nodes_s, coll.x_nodes[:, STATE_INDEX["drum_speed_rad_s"]]))
    np.testing.assert_allclose([plan.drum_angle_rad(10.0 + s) for s in t],
                               coll.sample(t)[:, STATE_INDEX["drum_angle_rad"]])
    np.testing.assert_allclose(plan.accelerations(10.0 + t), coll.control(t)[:, 0])
    assert plan.end_s == pytest.approx(10.0 + coll.final_time_s)
    assert plan.drum_speed_rad_s(plan.end_s + 1.0) == 0.0 and plan.accelerations(np.array([plan.end_s + 1.0]))[0] == 0.0


def test_a_re_plan_over_its_wall_time_budget_does_not_converge(design):
    """IPOPT stops at the budget (0.1 ms here): the re-plan is not a solution (the drive then keeps its plan)."""
    planner = ShrinkingHorizonPlanner(MinimumTimeLowering(DEFAULT, intervals=30), budget_s=1e-4)
    x20 = design.collocation.sample(np.array([20.0]))[0]
    solution = planner.solve(20.0, x20, design.parameter_vector, DEFAULT.transmission_ratio,
                             Plan(0.0, design.collocation))
    assert not solution.success


def test_noise_free_in_the_loop_the_filter_finds_all_four_factors_within_2_s(design):
    """Perfect, undelayed instruments on the engine path (ratio −1 %, k_c −30 %, span +5 %), the filter tuned for the
    real ones: from 2 s on every factor — k_c, span mass, pre-tension and ratio — is within 0.1 % of the truth. The
    heavier span's static start is over 162 kN, which the interlock refuses: the design's tension limit is raised
    so that the filter has a lowering to estimate on."""
    bridge = ODD.replace(m_b=1.05 * DEFAULT.m_b, J_b=1.05 * DEFAULT.J_b)
    raised = design.schedule.limits.replace(tension_max_N=200e3)
    design = dataclasses.replace(design, schedule=dataclasses.replace(design.schedule, limits=raised))
    perfect = {k: dataclasses.replace(v, noise_std=0.0, resolution=0.0, delay_s=0.0) for k, v in SENSORS.items()}
    tuned = {k: dataclasses.replace(v, delay_s=0.0) for k, v in SENSORS.items()}
    sim = Simulator(bridge)
    drive = NmpcDrive(sim, design, ENGINE, sensors=perfect, tuning=tuned)
    sim.run(drive.closed_loop().feedback_law()[0], t_max_s=6.0, events=())
    truth = {"k_c": 0.7, "span_mass": 1.05, "transmission_ratio": 0.99,
             "pretension": 0.7 * sim.start.prestretch_m / Simulator(DEFAULT).start.prestretch_m}
    late = [factors for t, factors in drive.estimates if t >= 2.0]
    assert len(late) >= 3
    for factors in late:
        for name, value in truth.items():
            assert factors[name] == pytest.approx(value, rel=1e-3), name


@pytest.mark.parametrize("sensor, kind, start_s, within_s", [
    ("load_pin", "freeze", 20.0, 0.15),
    pytest.param("span_inclinometer", "stuck", 35.0, 0.25, marks=pytest.mark.slow),
    pytest.param("load_pin", "spike", 45.0, 0.05, marks=pytest.mark.slow),
    pytest.param("span_inclinometer", "dropout", 50.0, 0.05, marks=pytest.mark.slow)])
def test_not_fail_operational_the_safety_layer_names_a_fault_and_stops_safely(design, sensor, kind, start_s,
                                                                               within_s):
    """Not fail-operational, through the safety layer (hydraulic drive, odd bridge): the fault is the log's first
    entry within its stated time, no re-plan is made after it, and the controlled stop keeps the cable taut, the
    tension and the braking within their limits."""
    from controllers import Fault

    fault = Fault(sensor, kind, start_s, 50e3 if kind == "spike" else 0.0)
    drive = NmpcDrive(Simulator(ODD), design, HYDRAULIC, seed=1, faults=(fault,), fail_operational=False)
    run, verification = verify_automation(drive)
    first = drive.log[0]
    assert (first.sensor, first.fault) == (sensor, kind) and 0.0 <= first.t_s - start_s <= within_s
    assert all(r.t_s <= first.t_s for r in drive.replans)
    assert run.stop_time_s is not None and drive.result.mode == "stopped"
    for name in ("slack", "tension", "braking"):
        assert verification.worst[name].relative_violation == 0.0, name


@pytest.mark.parametrize("actuator, sensor, kind, start_s, magnitude, mode", [
    (ENGINE, "load_pin", "freeze", 20.0, 0.0, "load_pin_lost"),
    (HYDRAULIC, "span_inclinometer", "stuck", 35.0, 0.0, "inclinometer_lost"),
    pytest.param(ENGINE, "drum_encoder", "lost_counts", 30.0, 40.0, "encoder_lost", marks=pytest.mark.slow),
    pytest.param(HYDRAULIC, "load_pin", "spike", 45.0, 50e3, "load_pin_lost", marks=pytest.mark.slow),
    pytest.param(ENGINE, "span_inclinometer", "dropout", 10.0, 0.0, "inclinometer_lost", marks=pytest.mark.slow)])
def test_fail_operational_one_lost_instrument_hands_over_to_the_angle_law_and_it_lands(design, actuator, sensor, kind,
                                                                                      start_s, magnitude, mode):
    """One lost instrument the filter reads: the safety layer names it and enters its mode, the fallback takes over
    at the next tick with no re-plan after, and the span lands within the tolerance the mode supports, never slack,
    within every limit (the odd bridge)."""
    from controllers import Fault

    drive = NmpcDrive(Simulator(ODD), design, actuator, seed=1, faults=(Fault(sensor, kind, start_s, magnitude),),
                      replan_budget="iterations")
    run, verification = verify_automation(drive)
    events = [(e.sensor, e.fault) for e in drive.log]
    assert events[:2] == [(sensor, kind), (sensor, f"degraded: {mode}")] and drive.result.mode == mode
    named = drive.log[1].t_s
    assert drive.controller.state.handed_over_s == pytest.approx(named + 0.005)  # the tick after the mode's
    assert drive.replans and all(r.t_s < named for r in drive.replans)
    assert abs(verification.worst["end_reached"].worst_value) <= drive.result.landing_tolerance_rad
    assert [k for k, v in verification.worst.items() if v.relative_violation > 0.0] == []


def test_fail_operational_a_lost_chassis_inclinometer_changes_nothing_the_nmpc_reads(design):
    """The chassis inclinometer feeds only the safety layer's substitute: on its loss the NMPC re-plans on, with
    the very commands of the run without the fault."""
    from controllers import Fault

    runs = [NmpcDrive(Simulator(ODD), design, ENGINE, seed=1, faults=faults, replan_budget="iterations")
            for faults in ((), (Fault("chassis_level", "dropout", 15.0),))]
    for drive in runs:
        verify_automation(drive)
    assert runs[1].result.mode == "chassis_lost" and not runs[1].controller.handed_over
    assert len(runs[1].replans) == len(runs[0].replans)
    np.testing.assert_array_equal(runs[1].result.ticks["command_rad_s"], runs[0].result.ticks["command_rad_s"])


@pytest.mark.slow
def test_on_honest_instruments_the_safety_layer_raises_no_alarm_and_it_lands(design):
    drive = NmpcDrive(Simulator(ODD), design, ENGINE, seed=5)
    _, verification = verify_automation(drive)
    assert drive.log == []
    assert abs(verification.worst["end_reached"].worst_value) <= LANDING_RAD


SLOPED_SITE = (-5.0, 4.5, "rigid")  # a 5 m/s tail wind on a 4.5° slope


def _sloped_bridge():
    """A stiffer (k_c +23 %), heavier (+6 %) bridge on the sloped site."""
    from robustness.envelope import site_parameters

    return site_parameters(DEFAULT.replace(k_c=1.23 * DEFAULT.k_c, m_b=1.06 * DEFAULT.m_b, J_b=1.06 * DEFAULT.J_b),
                           *SLOPED_SITE)


def test_on_a_surveyed_sloped_site_it_re_plans_and_lands():
    """With the site surveyed (the design bridge placed on it the model, its optimum the first plan) every re-plan
    is used and the span lands within ±0.1°, within 2 % of the bridge's own optimum."""
    from robustness.envelope import site_parameters

    surveyed, bridge = site_parameters(DEFAULT, *SLOPED_SITE), _sloped_bridge()
    own = MinimumTimeLowering(bridge).solve().lowering_time_s
    drive = NmpcDrive(Simulator(bridge), MinimumTimeLowering(surveyed).solve(), ENGINE, seed=5, site=surveyed)
    run, verification = verify_automation(drive)
    assert sum(r.used for r in drive.replans) >= 45
    assert abs(verification.worst["end_reached"].worst_value) <= LANDING_RAD
    assert run.stop_time_s <= 1.02 * own


@pytest.mark.slow
def test_on_a_sloped_site_blind_the_first_re_plans_start_from_their_own_guess_and_it_lands(design):
    """With the calm, level design as its model on the same site, the first re-plans' warm starts (the level plan's
    states) do not fit the estimate: they are run again from the plan simulated on it, used, and the span lands
    within ±0.1°."""
    blind = NmpcDrive(Simulator(_sloped_bridge()), design, ENGINE, seed=5, replan_budget="iterations")
    _, blind_verification = verify_automation(blind)
    assert any(r.iterations > blind.planner.iteration_cap(True) for r in blind.replans[:3])
    assert all(r.used for r in blind.replans)
    assert abs(blind_verification.worst["end_reached"].worst_value) <= LANDING_RAD


@pytest.mark.parametrize("options, message", [
    ({"site": DEFAULT.replace(k_c=0.7 * DEFAULT.k_c, slope_rad=0.05)},
     r"site: another bridge than the design's \(k_c differ\); .* only in the site: slope_rad"),
    ({"site": "level"}, r"site: the design bridge's Parameters"),
    ({"faults": dataclasses.replace}, r"faults: a tuple of Fault"),
    ({"seed": -1}, r"seed \[-\]: a whole number ≥ 0"),
    ({"actuator": "hydraulic"}, r"actuator: an Actuator"),
    ({"replan_budget": "none"}, r"replan_budget: one of \('wall_time', 'iterations'\)"),
], ids=["other-bridge", "site-name", "faults", "seed", "actuator-name", "budget"])
def test_bad_parts_are_refused_at_construction_by_name(design, options, message):
    parts = {"actuator": ENGINE} | options
    with pytest.raises(DesignError, match=message):
        NmpcDrive(Simulator(ODD), design, **parts)


def test_a_surveyed_site_of_the_design_bridge_is_taken(design):
    site = DEFAULT.replace(slope_rad=0.05, wind_speed_m_s=3.0)
    assert NmpcDrive(Simulator(ODD), design, ENGINE, site=site).model_params == site


def _first_seconds(design, seconds_s=3.5, **options):
    """The odd bridge's first seconds under the NMPC (three re-plans): the trajectory and the re-plans."""
    sim = Simulator(ODD)
    drive = NmpcDrive(sim, design, ENGINE, seed=4, **options)
    trajectory = sim.run(drive.closed_loop().feedback_law()[0], t_max_s=seconds_s, events=())
    return trajectory, drive.replans


def test_with_an_iteration_budget_a_seed_gives_the_same_run(design):
    (first, first_replans), (second, second_replans) = (_first_seconds(design, replan_budget="iterations")
                                                        for _ in range(2))
    np.testing.assert_array_equal(first.states, second.states)
    assert len(first_replans) == 3 and any(r.used for r in first_replans)
    assert [dataclasses.replace(r, solve_time_s=0.0) for r in first_replans] == \
        [dataclasses.replace(r, solve_time_s=0.0) for r in second_replans]


def test_with_an_iteration_budget_a_slow_computer_drops_no_re_plan(design, monkeypatch):
    """Each re-plan made to seem to take 2 s of wall time (longer than its period): on the wall-time budget every
    one is dropped; on the iteration budget they are used as on a fast computer."""
    from controllers import nmpc

    ticks = iter(range(0, 10 ** 6, 2))
    monkeypatch.setattr(nmpc.time, "perf_counter", lambda: float(next(ticks)))
    _, on_wall_time = _first_seconds(design, 2.5)
    _, on_iterations = _first_seconds(design, 2.5, replan_budget="iterations")
    assert on_wall_time and not any(r.used for r in on_wall_time)
    assert on_iterations and all(r.used for r in on_iterations)


def test_a_new_run_s_filter_reuses_its_generated_step(design):
    """The EKF's generated step is made once per design, drive and tuning: a new run's filter (`FilterInTheLoop.reset`,
    on every run) neither builds nor generates and loads it again (that cost ~0.5 s a run)."""
    estimator = NmpcDrive(Simulator(ODD), design, ENGINE).closed_loop().estimator
    estimator.reset()
    first = estimator.filter
    estimator.reset()
    assert estimator.filter is not first and estimator.filter._native is first._native
