"""Simulation: CasADi against an independent scipy integration, drives, slack, and the end condition."""
import dataclasses

import numpy as np
import pytest

from dynamics.drive import (DriveError, FeedbackLaw, SpeedTable, drum_speed_from_engine_rpm,
                            engine_rpm_from_drum_speed)
from dynamics.model import PAPER_VARIANT, STATE_INDEX, ModelVariant
from dynamics.parameters import DEFAULT
from dynamics.errors import ValidationError
from dynamics.simulate import SPAN_HORIZONTAL, TIGHT, Event, SimulationError, Simulator, Tolerances
from dynamics import paper_equations as printed

SPEED_1400 = drum_speed_from_engine_rpm(1400.0, DEFAULT)


@pytest.fixture(scope="module")
def paper_1400():
    return Simulator(DEFAULT, PAPER_VARIANT, tolerances=TIGHT).run(SpeedTable.constant(SPEED_1400))


def test_scipy_solve_ivp_of_the_printed_equations_agrees(paper_1400):
    result = printed.simulate_constant_speed(DEFAULT, SPEED_1400, t_end_s=200.0, rtol=1e-8, atol=1e-10)
    assert result.t_events[0][0] == pytest.approx(paper_1400.lowering_time_s, abs=1e-5)
    t = paper_1400.t_s[(paper_1400.t_s > 0.5) & (paper_1400.t_s < 60)][::200]
    for i in range(4):
        scipy_state = np.interp(t, result.t, result.y[i])
        np.testing.assert_allclose(np.interp(t, paper_1400.t_s, paper_1400.states[:, i]), scipy_state,
                                   atol=1e-5 * (1 + np.ptp(result.y[i])))
    tension = [printed.tension(DEFAULT, x[:4], x[4:8], x[8], SPEED_1400) for x in result.y.T[::50]]
    casadi_tension = np.interp(result.t[::50], paper_1400.t_s, paper_1400.tension_N)
    np.testing.assert_allclose(casadi_tension, tension, atol=200.0)  # output grid 0.01 s vs a ~5 Hz ripple


def test_end_condition_is_the_horizontal_centroid_line(paper_1400):
    x = paper_1400.states[-1]
    assert paper_1400.reached_end
    assert x[2] + x[3] - DEFAULT.gamma1 - DEFAULT.gamma5 == pytest.approx(0.0, abs=1e-9)
    assert x[3] == pytest.approx(0.1925, abs=1e-3)  # model notes: ω ≈ 0.19 rad at the end


def test_speed_table_is_followed_exactly():
    table = SpeedTable(np.array([0.0, 3.0, 10.0]), np.array([0.0, SPEED_1400, SPEED_1400 * 0.5]))
    trajectory = Simulator(DEFAULT, ModelVariant(unilateral=False)).run(table)
    expected = np.interp(trajectory.t_s, table.t_s, table.drum_speed_rad_s)
    np.testing.assert_allclose(trajectory.drum_speed_rad_s, expected, atol=1e-9)
    assert trajectory.reached_end


def test_feedback_law_is_sampled_and_held():
    law = FeedbackLaw(lambda t, x: 0.5 if t < 2.0 else 0.0, initial_speed_rad_s=0.0, sample_time_s=0.05)
    trajectory = Simulator(DEFAULT, ModelVariant(unilateral=False)).run(law)
    assert trajectory.reached_end
    assert trajectory.drum_speed_rad_s[-1] == pytest.approx(1.0, abs=1e-9)


@pytest.mark.parametrize("method", ["dop853", "adams"])
def test_a_feedback_law_that_says_it_has_finished_ends_the_run_at_that_sample(method):
    """`FeedbackLaw.finished` is asked at each sample's end with its time and state: the run ends at the first
    sample it says so (here once the drum has turned 0.3 rad), on DOP853 and on CVODES, and not before."""
    seen = []

    def finished(t, x):
        seen.append(t)
        return x[STATE_INDEX["drum_angle_rad"]] - start >= 0.3

    sim = Simulator(DEFAULT, tolerances=Tolerances(method=method))
    start = sim.start.state[STATE_INDEX["drum_angle_rad"]]
    law = FeedbackLaw(lambda t, x: 0.5, initial_speed_rad_s=0.0, sample_time_s=0.05, finished=finished)
    trajectory = sim.run(law, t_max_s=10.0, events=())
    turned = trajectory["drum_angle_rad"] - start
    assert trajectory.t_s[-1] == pytest.approx(seen[-1]) == pytest.approx(1.1)  # 0.25 t² ≥ 0.3 first at 1.1 s
    assert turned[-1] >= 0.3 > np.interp(seen[-2], trajectory.t_s, turned)
    assert seen == pytest.approx(0.05 * np.arange(1, 23))
    full = sim.run(dataclasses.replace(law, finished=None), t_max_s=10.0, events=())
    assert full.t_s[-1] == pytest.approx(10.0)
    np.testing.assert_array_equal(full.states[:trajectory.t_s.size], trajectory.states)


def test_unilateral_cable_never_pushes_bilateral_does():
    speed = drum_speed_from_engine_rpm(1800.0, DEFAULT)
    bilateral = Simulator(DEFAULT, ModelVariant(unilateral=False)).run(SpeedTable.constant(speed))
    unilateral = Simulator(DEFAULT, ModelVariant(unilateral=True)).run(SpeedTable.constant(speed))
    assert bilateral.tension_N.min() < -1000.0 and bilateral.slack.any()
    assert unilateral.tension_N.min() >= 0.0 and unilateral.slack.any()


def test_rpm_and_drum_speed_round_trip():
    assert engine_rpm_from_drum_speed(drum_speed_from_engine_rpm(1234.0, DEFAULT), DEFAULT) == pytest.approx(1234.0)
    rpm = np.array([900.0, 1800.0])
    np.testing.assert_allclose(engine_rpm_from_drum_speed(drum_speed_from_engine_rpm(rpm, DEFAULT), DEFAULT), rpm)


@pytest.mark.parametrize("t, w", [([1.0, 2.0], [0.1, 0.1]), ([0.0, 0.0], [0.1, 0.1]), ([0.0, 1.0], [0.1, np.nan]),
                                  ([0.0, 1.0], [0.1])])
def test_bad_speed_tables(t, w):
    with pytest.raises(DriveError):
        SpeedTable(np.array(t), np.array(w))


def test_not_reaching_the_end_is_reported():
    trajectory = Simulator(DEFAULT, ModelVariant(unilateral=False)).run(SpeedTable.constant(0.0), t_max_s=2.0)
    assert not trajectory.reached_end
    with pytest.raises(SimulationError, match="did not reach"):
        trajectory.lowering_time_s


def _tension_below_150_kN(model):
    """Not affine in x: the cable tension (through the stretch and the lever arm) less 150 kN."""
    return model.output_expressions(model.x_sym, 0.0, model.p_sym)["tension_N"] - 150e3


def test_events_end_the_run_where_they_cross_and_name_themselves():
    """A non-affine event ends the run at its zero (located by Newton to 1e-6 of its scale); with events=()
    the same run goes on to t_max_s; of two events the earlier one ends it."""
    sim = Simulator(DEFAULT, ModelVariant(unilateral=False), tolerances=TIGHT)
    drive = SpeedTable.constant(SPEED_1400)
    tension_event = Event("tension_below_150kN", _tension_below_150_kN)
    stopped = sim.run(drive, events=(tension_event,))
    assert stopped.ended_by == "tension_below_150kN" and not stopped.reached_end
    assert stopped.tension_N[-1] == pytest.approx(150e3, abs=0.2)
    assert np.all(stopped.tension_N[:-1] > 150e3 - 0.2)
    free = sim.run(drive, t_max_s=stopped.t_s[-1] + 1.0, events=())
    assert free.ended_by is None and free.t_s[-1] == pytest.approx(stopped.t_s[-1] + 1.0)
    assert np.interp(stopped.t_s[-1], free.t_s, free.tension_N) == pytest.approx(150e3, rel=1e-4)
    both = sim.run(drive, events=(SPAN_HORIZONTAL, tension_event))
    assert both.ended_by == "tension_below_150kN" and both.t_s[-1] == pytest.approx(stopped.t_s[-1], abs=1e-9)


@pytest.mark.parametrize("t_max_s", [0.0, -1.0, float("inf"), float("nan")])
def test_bad_horizon_is_refused(t_max_s):
    with pytest.raises(ValidationError, match=r"t_max_s \[s\], allowed \(0, inf\)"):
        Simulator(DEFAULT).run(SpeedTable.constant(SPEED_1400), t_max_s=t_max_s)
