"""The safety layer's pre-start interlock: the start refused on the instruments at rest, each refusal named with
its margin, against the bridge's static start computed independently."""
import math

import numpy as np
import pytest

from controllers import ENGINE, SENSORS, AngleSchedule, AutomationDrive, Fault, OperatingRange
from controllers.safety import PRESTART_WINDOW_S, measurement_uncertainty
from dynamics.parameters import DEFAULT
from dynamics.simulate import Simulator
from ocp import MinimumTimeLowering
from robustness.envelope import site_parameters, start_tension_N


@pytest.fixture(scope="module")
def schedule():
    return AngleSchedule.from_solution(MinimumTimeLowering(DEFAULT).solve())


def _decision(schedule, params, **options):
    """The interlock's decision on a bridge at rest: the pre-start window, then the decision tick at t = 0."""
    drive = AutomationDrive(Simulator(params), schedule, ENGINE, seed=2, **options)
    _, layer = drive.closed_loop().feedback_law()
    layer.step(0.0, np.zeros(24), 0.0)
    return layer.decision, layer.log


def test_the_uncertainty_of_a_mean_is_the_gum_combination():
    pin = SENSORS["load_pin"]
    n = PRESTART_WINDOW_S / pin.sample_time_s
    by_hand = 2.0 * math.sqrt(1250.0 ** 2 / 3 + 250.0 ** 2 / n + (250e3 / 4096) ** 2 / 12)
    assert measurement_uncertainty(pin, PRESTART_WINDOW_S) == pytest.approx(by_hand, rel=1e-12)


def test_the_design_bridge_is_allowed_with_its_measured_start_tension(schedule):
    decision, log = _decision(schedule, DEFAULT)
    assert not decision.refused and log == []
    truth = start_tension_N(DEFAULT)
    uncertainty = measurement_uncertainty(SENSORS["load_pin"], PRESTART_WINDOW_S)
    assert decision.measured["tension_N"] == pytest.approx(truth, abs=uncertainty)
    assert decision.margins["start_tension"] == pytest.approx(
        schedule.limits.tension_max_N - uncertainty - decision.measured["tension_N"], rel=1e-12)


@pytest.mark.parametrize("wind, slope", [(5.0, 0.0), (0.0, -1.0)], ids=["tail-wind", "falling-slope"])
def test_a_start_over_the_tension_limit_is_refused_by_name(schedule, wind, slope):
    """A 5 m/s tail wind or a 1° slope falling towards the gap: the static start alone is over 162 kN."""
    site = site_parameters(DEFAULT, wind, slope, "rigid")
    assert start_tension_N(site) > schedule.limits.tension_max_N
    decision, log = _decision(schedule, site)
    assert decision.refused and decision.reasons[0] == "start_tension"
    assert decision.margins["start_tension"] < 0
    assert [(e.sensor, e.fault) for e in log][:1] == [("load_pin", "interlock: start_tension")]
    assert "start_tension (margin -" in decision.describe()


def test_a_wind_and_a_slope_outside_the_schedules_range_are_refused(schedule):
    site = site_parameters(DEFAULT, -6.0, 2.0, "rigid")  # a 6 m/s head wind on a 2° rising slope
    narrow = OperatingRange(head_wind_max_m_s=5.0, tail_wind_max_m_s=1.5, slope_min_rad=0.0,
                            slope_max_rad=math.radians(1.0), source="test")
    decision, _ = _decision(schedule, site, operating_range=narrow)
    assert decision.refused and set(decision.reasons) == {"head_wind", "slope_rising"}
    assert decision.measured["wind_m_s"] == pytest.approx(-6.0, abs=0.3)
    assert decision.measured["slope_rad"] == pytest.approx(math.radians(2.0), abs=math.radians(0.2))
    wide = OperatingRange(8.0, 1.5, 0.0, math.radians(5.0), "test")
    assert not _decision(schedule, site, operating_range=wide)[0].refused


def test_an_instrument_dead_from_power_on_refuses_the_start(schedule):
    decision, log = _decision(schedule, DEFAULT, faults=(Fault("load_pin", "dropout", 0.0),))
    assert decision.refused and "no_reading_load_pin" in decision.reasons
    assert math.isnan(decision.measured["tension_N"])


def test_a_refused_start_never_turns_the_drum(schedule):
    site = site_parameters(DEFAULT, 5.0, 0.0, "rigid")
    drive = AutomationDrive(Simulator(site), schedule, ENGINE, seed=2)
    result = drive.closed_loop().run(drive.horizon_s)
    assert result.refused
    assert np.all(result["safe_command_rad_s"] == 0.0)
    assert np.max(np.abs(result.run.trajectory.drum_speed_rad_s)) < 1e-9
