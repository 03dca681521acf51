"""The safety layer's pre-start interlock: the start refused on the instruments at rest, each refusal named with
its margin, against the bridge's static start computed independently."""
import math

import numpy as np
import pytest

from controllers import ENGINE, HYDRAULIC, SENSORS, AngleSchedule, AutomationDrive, Fault, OperatingRange
from controllers.faults import NO_READING
from controllers.plc import ANGLE_LAW_INSTRUMENTS
from controllers.safety import (PRESTART_INSTRUMENTS, PRESTART_WINDOW_S, SafetyLayer, measurement_uncertainty,
                                no_reading_timeout_s, reading_vector)
from dynamics.parameters import DEFAULT
from dynamics.simulate import Simulator
from robustness.envelope import site_parameters, start_tension_N


@pytest.fixture(scope="module")
def schedule(nominal_optimum):
    return AngleSchedule.from_solution(nominal_optimum[1])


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


TICK_S = 0.005


def _healthy(config):
    """Every instrument's reading at rest on the design bridge, by name (value, fresh)."""
    return {"span_inclinometer": (1.0, True), "load_pin": (100e3, True), "drum_speed": (0.0, True),
            "drum_encoder": (config.drum_start_rad, True), "drum_index": (config.drum_start_rad, True),
            "hinge_encoder": (0.5, True), "anemometer": (0.0, True), "chassis_level": (config.rest_pitch_rad, True)}


def _silent_from_start(config, silent, until_s=0.2, compiled_code=False):
    """A safety layer through a healthy pre-start, then from t = 0 one instrument silent while the controller asks
    for 1 rad/s: each tick's time, the layer and the command it passed on."""
    layer = SafetyLayer(config, compiled_code)
    n = int(round(PRESTART_WINDOW_S / TICK_S))
    for k in range(-n, int(round(until_s / TICK_S)) + 1):
        t = k * TICK_S
        readings = _healthy(config)
        if t >= 0.0 and silent is not None:
            readings[silent] = (None, False)
        command = layer.step(t, reading_vector(readings), 1.0 if t > 0 else 0.0)
        yield t, layer, command


@pytest.mark.parametrize("silent", ANGLE_LAW_INSTRUMENTS)
def test_an_instrument_silent_since_the_start_is_named_and_the_drum_holds(schedule, silent):
    """Through a healthy pre-start, then no valid reading from t = 0 on: named "no_reading" at the first tick past its
    timeout (a sample time, its delay and a tick), and the drive is held from then on."""
    config = AutomationDrive(Simulator(DEFAULT), schedule, ENGINE).safety()
    timeout_s = no_reading_timeout_s(SENSORS[silent], TICK_S)
    ticks = list(_silent_from_start(config, silent))
    layer = ticks[-1][1]
    assert not layer.refused
    assert [(e.sensor, e.fault) for e in layer.log] == [(silent, NO_READING), ("safety_layer", "controlled stop")]
    tripped_s = layer.log[0].t_s
    assert timeout_s < tripped_s <= timeout_s + TICK_S + 1e-12
    assert all(command == 0.0 for t, _, command in ticks if t >= tripped_s)


def test_the_no_reading_rule_is_the_same_in_python_and_in_the_generated_c(schedule):
    from dynamics.ccache import find_compiler

    if find_compiler() is None:
        pytest.skip("the generated C needs a C compiler")
    config = AutomationDrive(Simulator(DEFAULT), schedule, ENGINE).safety()
    runs = {}
    for compiled_code in (False, True):
        runs[compiled_code] = [(t, layer.memory.copy(), list(layer.log))
                               for t, layer, _ in _silent_from_start(config, "load_pin", 0.05, compiled_code)]
    python, c = runs[False], runs[True]
    assert python[-1][2] == c[-1][2] and python[-1][2][0].fault == NO_READING
    np.testing.assert_allclose(np.array([m for _, m, _ in c]), np.array([m for _, m, _ in python]), atol=1e-12)


def test_with_every_instrument_delivering_no_reading_fault_and_an_unneeded_one_may_be_silent(schedule):
    """The anemometer is the interlock's only: silent in the lowering, no fault (the chassis level is the angle
    law's too, for the span angle's substitute)."""
    config = AutomationDrive(Simulator(DEFAULT), schedule, ENGINE).safety()
    for silent in (None, "anemometer"):
        *_, (_, layer, command) = _silent_from_start(config, silent)
        assert layer.log == [] and not layer.tripped and command == 1.0


def test_a_dead_load_pin_from_power_on_is_named_and_the_damped_drive_never_turns(schedule):
    """The damping loop's load pin dead from power-on: the start refused by name, the drum never turned."""
    drive = AutomationDrive(Simulator(DEFAULT), schedule, HYDRAULIC, seed=2,
                            faults=(Fault("load_pin", "dropout", 0.0),))
    result = drive.closed_loop().run(drive.horizon_s)
    assert ("load_pin", "interlock: no_reading_load_pin") in [(e.sensor, e.fault) for e in result.log]
    assert np.max(np.abs(result.run.trajectory.drum_speed_rad_s)) < 1e-9


def test_without_a_pre_start_every_instrument_is_unread_and_the_start_refused(schedule):
    """A safety layer stepped from t = 0 on (no pre-start window): the interlock has read nothing and refuses."""
    config = AutomationDrive(Simulator(DEFAULT), schedule, ENGINE).safety()
    layer = SafetyLayer(config, False)
    command = layer.step(0.0, reading_vector(_healthy(config)), 1.0)
    assert layer.refused and command == 0.0
    assert {f"no_reading_{name}" for name in PRESTART_INSTRUMENTS} <= set(layer.decision.reasons)
