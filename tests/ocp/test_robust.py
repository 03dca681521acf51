"""The robust schedule: one triggered schedule that lands the bridge on several sites, re-simulated on each."""
import numpy as np
import pytest

from dynamics.errors import InputError
from dynamics.parameters import DEFAULT
from dynamics.simulate import TIGHT, Simulator
from dynamics.wind import WindSeries
from ocp import END_ANGLE_TOLERANCE_RAD, Limits, MinimumTimeLowering
from ocp.robust import RobustLowering, TriggeredSchedule, run_triggered
from robustness.envelope import site_parameters

HEAD_WIND = site_parameters(DEFAULT, -8.0, 0.0, "rigid")


@pytest.fixture(scope="module")
def calm_and_head_wind():
    """The robust NLP on the calm site and an 8 m/s head wind, a long solve: its tests are slow; the robust NLP
    stays in the default run through the site class of tests/studies/test_envelope_study.py."""
    return RobustLowering({"calm": DEFAULT, "head_wind_8": HEAD_WIND}).solve()


@pytest.fixture(scope="module")
def calm_optimum(nominal_optimum):
    return nominal_optimum[1]


def test_the_calm_optimum_on_a_time_base_does_not_land_in_a_head_wind(calm_optimum):
    """Why the robust schedule is triggered: the head wind stretches the cable less, so the same payout
    leaves the span short of (or past) horizontal by more than the landing tolerance."""
    verification = MinimumTimeLowering(HEAD_WIND).verify(calm_optimum.schedule)
    assert abs(verification.worst["end_reached"].worst_value) > 2 * END_ANGLE_TOLERANCE_RAD


@pytest.mark.slow
def test_one_triggered_schedule_lands_both_sites_within_every_limit(calm_and_head_wind):
    solution = calm_and_head_wind
    for name, verification in solution.verifications.items():
        assert verification.passed, (name, {k: r.relative_violation for k, r in verification.worst.items()})
        assert abs(verification.worst["end_reached"].worst_value) <= END_ANGLE_TOLERANCE_RAD
        assert verification.engine_problems == []


def _assert_one_table_then_each_its_own_creep_and_stop(schedule, runs):
    table_end = schedule.t_s[-1]
    speeds = []
    for name, triggered in runs.items():
        tr = triggered.run.trajectory
        # the trigger comes after the table (or at its very end: the earliest site's hold may be nil)
        assert triggered.trigger_time_s is not None and triggered.trigger_time_s > table_end - 1e-6
        k = np.searchsorted(tr.t_s, triggered.trigger_time_s)
        above = tr["centroid_angle_rad"][k] - tr.params.end_centroid_angle_rad  # the event's row
        assert above == pytest.approx(schedule.trigger_angle_rad, abs=1e-7)
        creeping = (tr.t_s > table_end) & (tr.t_s < triggered.trigger_time_s)
        assert np.allclose(tr.drum_speed_rad_s[creeping], schedule.hold_speed_rad_s, rtol=1e-9)
        assert np.all(np.abs(tr.drum_speed_rad_s[tr.t_s >= triggered.stop_time_s + 1e-9]) < 1e-9)
        speeds.append(np.interp(np.linspace(0, table_end, 500), tr.t_s, tr.drum_speed_rad_s))
    np.testing.assert_allclose(speeds[0], speeds[1], atol=1e-9)  # one table for both
    # the sites need different creeps: the trigger, not the clock, ends them
    times = [r.trigger_time_s for r in runs.values()]
    assert abs(times[0] - times[1]) > 0.05


@pytest.mark.slow
def test_each_run_follows_the_one_table_creeps_and_stops_on_its_own_trigger(calm_and_head_wind):
    _assert_one_table_then_each_its_own_creep_and_stop(calm_and_head_wind.schedule, calm_and_head_wind.runs)


def test_a_hand_made_triggered_schedule_follows_its_table_then_creeps_and_stops_on_each_sites_trigger():
    """The same checks on a table that ends 10 s before the span reaches the trigger, on the calm site and in the
    head wind (the robust solution's own runs are checked in the slow test above)."""
    schedule = TriggeredSchedule(np.array([0.0, 5.0, 38.0, 40.0]), np.array([0.0, 1.6, 1.6, 0.5]), 0.03, 0.3,
                                 DEFAULT, Limits())
    runs = {name: run_triggered(Simulator(params), schedule) for name, params in
            (("calm", DEFAULT), ("head_wind_8", HEAD_WIND))}
    assert all(r.trigger_time_s > schedule.t_s[-1] + 5.0 for r in runs.values())  # a real creep
    _assert_one_table_then_each_its_own_creep_and_stop(schedule, runs)


@pytest.mark.slow
def test_the_robust_schedule_costs_little_against_each_sites_own_optimum(calm_and_head_wind, calm_optimum):
    own = {"calm": calm_optimum.lowering_time_s, "head_wind_8": MinimumTimeLowering(HEAD_WIND).solve().lowering_time_s}
    for name, t in calm_and_head_wind.lowering_times_s.items():
        assert t <= own[name] * 1.005, (name, t, own[name])
        # the landing tolerance lets it stop up to 5e-4 rad early: never much faster than the optimum
        assert t >= own[name] * 0.995, (name, t, own[name])


def test_a_wind_series_is_followed_across_the_trigger_as_the_steady_wind_is():
    """The ramp's leg starts at the trigger: its wind is the series from there (a steady series equals the
    parameters' steady wind to the integrator's tolerance)."""
    schedule = TriggeredSchedule(np.array([0.0, 5.0, 50.0, 53.0]), np.array([0.0, 1.6, 1.6, 0.5]), 0.03, 0.3,
                                 HEAD_WIND, Limits())
    sim = Simulator(HEAD_WIND, tolerances=TIGHT)
    steady = run_triggered(sim, schedule)
    series = run_triggered(sim, schedule, wind=WindSeries(np.array([0.0, 100.0]), np.array([-8.0, -8.0])))
    assert series.trigger_time_s == pytest.approx(steady.trigger_time_s, abs=1e-7)
    np.testing.assert_allclose(series.run.trajectory.tension_N, steady.run.trajectory.tension_N, rtol=1e-6)


@pytest.mark.parametrize("change, message", [
    ({"trigger_angle_rad": 0.0}, r"trigger_angle_rad \[rad\], allowed \(0, 0.2\]"),
    ({"trigger_angle_rad": 0.3}, r"trigger_angle_rad \[rad\], allowed \(0, 0.2\]"),
    ({"stop_deceleration_rad_s2": -1.0}, r"stop_deceleration_rad_s2 \[rad/s²\], allowed \(0, inf\)"),
    ({"drum_speed_rad_s": np.array([0.0, 1.0, 0.0])}, r"drum_speed_rad_s \[rad/s\]: the table starts at rest and "
                                                      r"ends at a hold speed > 0"),
])
def test_a_bad_triggered_schedule_is_refused_by_name(change, message):
    fields = {"t_s": np.array([0.0, 1.0, 2.0]), "drum_speed_rad_s": np.array([0.0, 1.0, 0.5]),
              "trigger_angle_rad": 0.03, "stop_deceleration_rad_s2": 0.3, "params": DEFAULT, "limits": Limits()}
    with pytest.raises(InputError, match=message):
        TriggeredSchedule(**{**fields, **change})


def test_scenarios_must_be_one_bridge_on_several_sites():
    with pytest.raises(InputError, match="'heavier' is another bridge \\(m_b differ\\)"):
        RobustLowering({"calm": DEFAULT, "heavier": DEFAULT.replace(m_b=DEFAULT.m_b * 1.1)})
    with pytest.raises(InputError, match="scenarios: a non-empty dict"):
        RobustLowering({})
