"""A closed-loop run ends once its figures are complete (`controllers.loop.SettledEnd`): the safety layer latched
and the drum at rest past the sway window. Ended so, a run has the stop, window, landing, sway, check of every
limit and log of the same run to the horizon, on both drives (the angle schedule's, the NMPC's), landed and
tripped, and both runners end it at the same tick."""
import dataclasses
import math

import numpy as np
import pytest

from controllers import (
    HYDRAULIC,
    AngleSchedule,
    AutomationDrive,
    DesignError,
    Fault,
    OperatingRange,
    verify_automation,
)
from controllers.loop import END_MARGIN_SAMPLES, SettledEnd
from controllers.nmpc import NmpcDrive
from dynamics import compiled
from dynamics.parameters import DEFAULT
from dynamics.simulate import Simulator
from ocp import SWAY_WINDOW_S

from .test_compiled_loop import assert_same_result

#: A load-pin spike in mid-lowering: the safety layer trips into its controlled stop.
SPIKE = Fault("load_pin", "spike", 25.0, 50e3)
#: A load-pin spike soon after the start: a short run to the settled end.
EARLY_SPIKE = Fault("load_pin", "spike", 2.5, 50e3)
#: Two instruments lost at once: the automation's controlled stop (one alone degrades its mode and lands).
TWO_LOST = (SPIKE, Fault("span_inclinometer", "dropout", 25.0))
EARLY_TWO_LOST = (EARLY_SPIKE, Fault("span_inclinometer", "dropout", 2.5))
needs_c = pytest.mark.skipif(not compiled.available(), reason="the C loop needs a C compiler")


@pytest.fixture(scope="module")
def design(nominal_optimum):
    return nominal_optimum[1]


@pytest.fixture(scope="module")
def schedule(design):
    return AngleSchedule.from_solution(design)


class _Latches:
    """A safety layer's latches, set by hand."""

    landed = tripped = False


def test_the_rule_ends_after_the_sway_window_at_rest_once_latched():
    """Not before a latch; the rest counted from the first sample at rest (at most ScheduleRun's fraction of the
    largest speed so far), started anew if the drum turns again."""
    layer, rest_s = _Latches(), 1.0
    end = SettledEnd(layer, rest_s, speed_index=0)
    speeds = {0.0: 0.0, 0.5: 2.0, 1.0: 3e-6, 1.5: 2e-6}  # at 1.5 s: 1e-6 of the largest, at rest
    assert not any(end(t, np.array([v])) for t, v in speeds.items())
    assert end.rest_since_s == 1.5 and end.top_speed_rad_s == 2.0
    assert not end(2.5, np.zeros(1))  # at rest for the time, not latched
    layer.tripped = True
    assert not end(2.4999, np.zeros(1))  # (times in any order: the rule only counts from the first at rest)
    assert end(2.5, np.zeros(1))
    assert not end(3.0, np.array([1e-5]))  # it turned again: counted anew
    assert not end(3.5, np.zeros(1)) and not end(4.4999, np.zeros(1)) and end(4.5, np.zeros(1))
    layer.tripped, layer.landed = False, True
    assert end(4.5, np.zeros(1))


def _same_figures(settled, full) -> None:
    """Two runs of a drive (verify_automation's) have the same stop, window, landing, sway, checks and log, the
    settled one a part of the full one."""
    (run_a, check_a, result_a), (run_b, check_b, result_b) = settled, full
    assert (run_a.stop_index, run_a.window, run_a.first_horizontal_s) == (run_b.stop_index, run_b.window,
                                                                           run_b.first_horizontal_s)
    assert run_a.stop_index is not None
    assert (run_a.stop_time_s, run_a.end_error_rad, run_a.residual_sway_rad, run_a.landed, run_a.lowering_time_s) \
        == (run_b.stop_time_s, run_b.end_error_rad, run_b.residual_sway_rad, run_b.landed, run_b.lowering_time_s)
    assert check_a.worst == check_b.worst and check_a.engine_problems == check_b.engine_problems
    assert (check_a.lowering_time_s, check_a.residual_sway_rad) == (check_b.lowering_time_s, check_b.residual_sway_rad)
    assert result_a.log == result_b.log
    n = run_a.trajectory.t_s.size
    np.testing.assert_array_equal(run_a.trajectory.t_s, run_b.trajectory.t_s[:n])
    np.testing.assert_array_equal(run_a.trajectory.states, run_b.trajectory.states[:n])
    for name in result_a.ticks:
        np.testing.assert_array_equal(result_a.ticks[name], result_b.ticks[name][:result_a.ticks[name].shape[0]])


def _both_ends(drive):
    """verify_automation's run ended once settled and to the drive's horizon: (run, check, loop result) each."""
    runs = []
    for settled in (True, False):
        run, check = verify_automation(drive, end_when_settled=settled)
        runs.append((run, check, drive.result))
    return runs


def _ended_early(settled, full, horizon_s: float, output_dt_s: float) -> None:
    """The settled run ended a sway window and its margin after the stop, well before the horizon the full one
    reached."""
    run = settled[0]
    t_end = run.trajectory.t_s[-1]
    assert full[0].trajectory.t_s[-1] == pytest.approx(horizon_s)
    assert run.stop_time_s + SWAY_WINDOW_S + END_MARGIN_SAMPLES * output_dt_s <= t_end + 1e-9
    assert t_end <= run.stop_time_s + SWAY_WINDOW_S + (END_MARGIN_SAMPLES + 2) * output_dt_s
    assert t_end < horizon_s - 30.0


# The Python runner's landed run is slow: the landed run is the C runner's here, the Python runner's settled end the
# tripped run's, and both runners end a settled run at the same tick (test_both_runners_end_a_settled_run_...)
@pytest.mark.parametrize("faults, compiled_loop", [
    pytest.param((), True, marks=needs_c, id="landed-c"),
    pytest.param((), False, marks=pytest.mark.slow, id="landed-python"),
    pytest.param(TWO_LOST, True, marks=needs_c, id="tripped-c"),
    pytest.param(TWO_LOST, False, id="tripped-python")])
def test_a_settled_automation_run_has_the_figures_of_the_run_to_the_horizon(schedule, faults, compiled_loop):
    drive = AutomationDrive(Simulator(DEFAULT), schedule, HYDRAULIC, seed=1, faults=faults,
                            compiled_loop=compiled_loop)
    settled, full = _both_ends(drive)
    _same_figures(settled, full)
    _ended_early(settled, full, drive.horizon_s, drive.simulator.tolerances.output_dt_s)
    if faults:  # tripped into the controlled stop, short of horizontal
        assert [(e.sensor, e.fault) for e in settled[2].log] == [
            ("load_pin", "spike"), ("load_pin", "degraded: load_pin_lost"), ("span_inclinometer", "dropout"),
            ("safety_layer", "controlled stop")]  # the spike seen a tick before the dropout
        assert not settled[0].landed and settled[2].mode == "stopped"
    else:
        assert settled[0].landed and settled[2].log == []


@needs_c
@pytest.mark.parametrize("faults, fail_operational", [pytest.param((), True, marks=pytest.mark.slow),
                                                      ((EARLY_SPIKE,), False), ((EARLY_SPIKE,), True)],
                         ids=["landed", "tripped", "handed-over"])
def test_a_settled_nmpc_run_has_the_figures_of_the_run_to_the_horizon(design, faults, fail_operational):
    drive = NmpcDrive(Simulator(DEFAULT), design, HYDRAULIC, seed=1, faults=faults, replan_budget="iterations",
                      fail_operational=fail_operational)
    settled, full = _both_ends(drive)
    _same_figures(settled, full)
    _ended_early(settled, full, drive.horizon_s, drive.simulator.tolerances.output_dt_s)
    assert settled[0].landed == fail_operational  # the spike stops it, or the fallback lands it


@pytest.mark.parametrize("compiled_loop", [pytest.param(True, marks=needs_c, id="c"),
                                           pytest.param(False, marks=pytest.mark.slow, id="python")])
def test_a_fault_after_the_landing_is_logged_as_on_the_run_to_the_horizon(schedule, compiled_loop):
    """A load-pin spike 10 s after the drum's stop: the settled run waits for it and logs it."""
    landed = AutomationDrive(Simulator(DEFAULT), schedule, HYDRAULIC, seed=1, compiled_loop=compiled_loop)
    stop_s = verify_automation(landed)[0].stop_time_s
    late = Fault("load_pin", "spike", round(stop_s + 10.0, 2), 50e3)
    drive = dataclasses.replace(landed, faults=(late,))
    settled, full = _both_ends(drive)
    _same_figures(settled, full)
    assert [(e.sensor, e.fault) for e in settled[2].log] == [("load_pin", "spike"),
                                                              ("load_pin", "degraded: load_pin_lost")]
    t_end = settled[0].trajectory.t_s[-1]
    assert late.start_s + SWAY_WINDOW_S <= t_end < full[0].trajectory.t_s[-1] - 20.0


@needs_c
def test_both_runners_end_a_settled_run_at_the_same_tick(schedule):
    """A trip soon after the start: the C runner ends where the Python runner does, bit for bit."""
    drive = AutomationDrive(Simulator(DEFAULT), schedule, HYDRAULIC, seed=2, faults=EARLY_TWO_LOST)
    python, c = (dataclasses.replace(drive, compiled_loop=choice).closed_loop().run(drive.horizon_s)
                 for choice in (False, True))
    assert_same_result(c, python, state_tolerance=0.0)
    assert python.run.trajectory.t_s[-1] < 15.0 and python.log


def test_a_refused_start_is_held_for_the_sway_window(schedule):
    """The interlock refuses (a head wind beyond the range): held for the sway window, settled end or not."""
    drive = AutomationDrive(Simulator(DEFAULT), schedule, HYDRAULIC, seed=2,
                            operating_range=OperatingRange(tail_wind_max_m_s=-20.0))
    for settled in (True, False):
        result = drive.closed_loop().run(drive.horizon_s, end_when_settled=settled)
        assert result.refused and result.run.trajectory.t_s[-1] == pytest.approx(SWAY_WINDOW_S)


def test_end_when_settled_must_be_true_or_false(schedule):
    loop = AutomationDrive(Simulator(DEFAULT), schedule, HYDRAULIC).closed_loop()
    with pytest.raises(DesignError, match="end_when_settled: must be true or false"):
        loop.run(1.0, end_when_settled="yes")
    assert math.isclose(loop.settled_rest_s, SWAY_WINDOW_S + END_MARGIN_SAMPLES * loop.plant.tolerances.output_dt_s)
