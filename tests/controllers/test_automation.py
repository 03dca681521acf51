"""The automation on measured signals: instruments, the angle-indexed schedule, and landing bridges the time
schedule does not."""
import dataclasses
import math

import numpy as np
import pytest

from controllers.actuators import ENGINE, HYDRAULIC
from controllers.angle_schedule import ANGLE_CSV_HEADER, AngleSchedule
from controllers.automation import AutomationDrive, verify_automation
from controllers.errors import DesignError
from controllers.plc import CompiledPlc
from controllers.faults import Fault
from controllers.instruments import SENSORS, Instrument, Sensor
from dynamics.ccache import find_compiler
from dynamics.parameters import DEFAULT
from dynamics.simulate import Simulator
from ocp import END_ANGLE_TOLERANCE_RAD, MinimumTimeLowering

#: The issue's bridge: a transmission ratio 1 % low and a cable 30 % softer than designed for.
ODD = DEFAULT.replace(transmission_ratio=DEFAULT.transmission_ratio * 0.99, k_c=DEFAULT.k_c * 0.7)
LANDING_RAD = math.radians(0.1)  # the automation's landing requirement: ±0.1° of horizontal


@pytest.fixture(scope="module")
def optimum(nominal_optimum):
    return nominal_optimum[1]


@pytest.fixture(scope="module")
def angle_schedule(optimum):
    return AngleSchedule.from_solution(optimum)


@pytest.fixture(scope="module")
def gains(angle_tasks):
    """The damping loop designed for the optimum's top drum speed on the hydraulic drive."""
    return angle_tasks["angle_hydraulic"].gains


def test_the_time_schedule_stops_short_on_the_odd_bridge(optimum):
    verification = MinimumTimeLowering(ODD).verify(optimum.schedule)
    assert verification.worst["end_reached"].worst_value > 2 * END_ANGLE_TOLERANCE_RAD  # still above horizontal


@pytest.mark.parametrize("actuator", [ENGINE, HYDRAULIC], ids=lambda a: a.name)
def test_the_angle_schedule_lands_the_odd_bridge_on_noisy_sensors(angle_schedule, actuator):
    run, verification = verify_automation(AutomationDrive(Simulator(ODD), angle_schedule, actuator, seed=3))
    assert run.stop_time_s is not None  # the drum stopped, and stays stopped
    assert abs(verification.worst["end_reached"].worst_value) <= LANDING_RAD
    assert verification.passed, {k: r.relative_violation for k, r in verification.worst.items()}
    assert not run.trajectory.slack[run.window].any()


def test_the_damping_loop_on_the_load_pin_cuts_the_dynamic_tension(angle_schedule, gains):
    worst = {}
    for label, g in (("plain", None), ("damped", gains)):
        _, verification = verify_automation(AutomationDrive(Simulator(ODD), angle_schedule, HYDRAULIC, gains=g))
        assert verification.passed
        worst[label] = abs(verification.worst["overload"].worst_value)
    assert worst["damped"] < 0.3 * worst["plain"]


def test_a_reloaded_angle_schedule_reproduces_its_run(angle_schedule, tmp_path):
    angle_schedule.to_json(tmp_path / "s.json")
    again = AngleSchedule.from_json(tmp_path / "s.json")
    for name in ("span_angle_rad", "drum_speed_rad_s", "start_t_s", "start_drum_speed_rad_s"):
        np.testing.assert_array_equal(getattr(again, name), getattr(angle_schedule, name))
    first = verify_automation(AutomationDrive(Simulator(DEFAULT), angle_schedule, HYDRAULIC, seed=5))[1]
    second = verify_automation(AutomationDrive(Simulator(DEFAULT), again, HYDRAULIC, seed=5))[1]
    assert second.lowering_time_s == first.lowering_time_s
    np.testing.assert_array_equal(second.trajectory.tension_N, first.trajectory.tension_N)
    angle_schedule.to_csv(tmp_path / "s.csv")
    lines = (tmp_path / "s.csv").read_text().splitlines()
    assert lines[0] == ",".join(ANGLE_CSV_HEADER) and len(lines) == angle_schedule.span_angle_rad.size + 1
    assert lines[-1].startswith("0.000000000,0.000000000,")


def test_the_angle_table_is_the_optimum_read_by_angle(optimum, angle_schedule):
    """At the optimum's own angles the table gives the optimum's drum speed (after its start ramp)."""
    tr = optimum.verification.trajectory
    above = tr["centroid_angle_rad"] - DEFAULT.end_centroid_angle_rad
    late = (tr.t_s > angle_schedule.start_t_s[-1] + 1.0) & (tr.t_s < optimum.schedule.duration_s - 1.0)
    table = np.interp(above[late] - above[tr.t_s <= optimum.schedule.duration_s][-1],
                      angle_schedule.span_angle_rad[::-1], angle_schedule.drum_speed_rad_s[::-1])
    np.testing.assert_allclose(table, tr.drum_speed_rad_s[late], atol=0.02 * np.max(tr.drum_speed_rad_s))


def test_a_sensor_samples_at_its_rate_quantises_and_arrives_after_its_delay():
    sensor = Sensor("test", "omega_rad", "rad", 0.01, 0.0, 0.001, 0.02, "test")
    reader = Instrument(sensor, np.random.default_rng(0))
    ticks = np.arange(0.0, 0.2, 0.005)
    seen = [reader.read(t, 0.1234567 * t) for t in ticks]
    assert all(v is None for v, t in zip(seen, ticks) if t < 0.02 - 1e-12)  # nothing before the delay
    for v, t in zip(seen, ticks):
        if t >= 0.02:
            sampled = math.floor((t - 0.02) / 0.01 + 1e-9) * 0.01  # the newest sample at least 20 ms old
            assert v == pytest.approx(0.001 * round(0.1234567 * sampled / 0.001), abs=1e-12)


def test_a_sensors_noise_has_its_stated_deviation():
    sensor = SENSORS["load_pin"]
    reader = Instrument(Sensor("pin", "tension_N", "N", 0.005, sensor.noise_std, 0.0, 0.0, ""),
                          np.random.default_rng(1))
    values = np.array([reader.read(0.005 * k, 1e5) for k in range(4000)])
    assert np.std(values) == pytest.approx(sensor.noise_std, rel=0.05)  # 4000 samples: ±2.2 % (1σ)


@pytest.mark.parametrize("build, message", [
    (lambda: Sensor("pin", "tension_N", "N", 0.0, 1.0, 0.0, 0.0, ""), r"pin.sample_time_s \[s\], allowed \(0, 1\]"),
    (lambda: Sensor("pin", "tension_N", "N", 0.01, -1.0, 0.0, 0.0, ""), r"pin.noise_std \[N\], allowed \[0, inf\)"),
    (lambda: AngleSchedule(np.array([0.0, 0.1]), np.array([0.0, 1.0]), np.array([0.0, 1.0]), np.array([0.0, 1.0]),
                           0.02, DEFAULT, None), r"span_angle_rad \[rad\]: strictly decreasing to 0"),
    (lambda: AngleSchedule(np.array([0.1, 0.0]), np.array([1.0, 0.5]), np.array([0.0, 1.0]), np.array([0.0, 1.0]),
                           0.02, DEFAULT, None), r"0 at horizontal"),
])
def test_bad_instruments_and_tables_are_refused_by_name(build, message):
    with pytest.raises(DesignError, match=message):
        build()


#: Each fault and how soon it must be in the log [s]: a sample and the instrument's delay for a dropout or a
#: spike, FROZEN_SAMPLES of its samples for a frozen one, one drum turn (5 s at top speed) for lost counts (or
#: never, if the drum stops before its next index mark: the landing does not use the encoder's count).
FAULTS = [(Fault("load_pin", "dropout", 0.0), 0.05), (Fault("load_pin", "freeze", 0.0), 0.15),
          (Fault("load_pin", "spike", 0.0, 50e3), 0.05), (Fault("span_inclinometer", "stuck", 0.0), 0.25),
          (Fault("span_inclinometer", "dropout", 0.0), 0.05), (Fault("drum_encoder", "lost_counts", 0.0, 100.0), 8.0)]


def _faulty_run(schedule, actuator, fault, at_s):
    drive = AutomationDrive(Simulator(DEFAULT), schedule, actuator, faults=(dataclasses.replace(fault, start_s=at_s),),
                            seed=11)
    run, verification = verify_automation(drive)
    return drive.log, run, verification, drive.result.mode, drive.result.landing_tolerance_rad


#: The mode one lost instrument degrades the safety layer to (controllers.redundancy.MODES).
MODE_OF = {"load_pin": "load_pin_lost", "span_inclinometer": "inclinometer_lost", "drum_encoder": "encoder_lost"}
#: Before this [s] the span has hardly moved and the span inclinometer's substitute may not support even the widest
#: landing tolerance (`controllers.redundancy.INCLINOMETER_LOST_LANDING_MAX_RAD`): its loss may stop
#: (docs/degraded_modes.md).
CALIBRATING_S = 1.0


def _check_named_and_safe(log, run, verification, mode, tolerance_rad, fault, at_s, within_s):
    """Named in time, then landed in its degraded mode within the landing tolerance its safety layer latched (or,
    the inclinometer lost before the span has moved, stopped), within the tension, slack and brake limits."""
    tr = run.trajectory
    drum = tr["drum_angle_rad"]
    if not log and fault.kind == "lost_counts":  # seen at the next index mark: the drum stopped before it
        assert drum[-1] - np.interp(at_s, tr.t_s, drum) < 2 * math.pi
        assert run.stop_time_s is not None
        return
    assert [(e.sensor, e.fault) for e in log][:1] == [(fault.sensor, fault.kind)]
    assert at_s <= log[0].t_s <= at_s + within_s, (fault, log[0].t_s)
    assert run.stop_time_s is not None  # stopped and held
    for name in ("tension", "slack", "braking"):
        assert verification.worst[name].relative_violation == 0.0, (fault, name)
    assert not run.trajectory.slack.any()
    if mode == "stopped":
        assert fault.sensor == "span_inclinometer" and at_s < CALIBRATING_S, (fault, at_s, log)
    else:
        assert mode == MODE_OF[fault.sensor] and abs(run.end_error_rad) <= tolerance_rad, (fault, mode)
        assert tolerance_rad == LANDING_RAD or fault.sensor == "span_inclinometer"


#: By default every rule of the fault checks once (a dropout, a jump, a frozen reading, lost counts); every fault
#: of every instrument in the slow tests.
DEFAULT_FAULTS = [p if (p[0].sensor, p[0].kind) in {("load_pin", "dropout"), ("load_pin", "spike"),
                                                     ("span_inclinometer", "stuck"), ("drum_encoder", "lost_counts")}
                  else pytest.param(*p, marks=pytest.mark.slow) for p in FAULTS]


@pytest.mark.parametrize("fault, within_s", DEFAULT_FAULTS,
                         ids=lambda f: f"{f.sensor}-{f.kind}" if isinstance(f, Fault) else "")
def test_each_fault_is_named_in_time_and_the_drum_lands_in_its_mode(angle_schedule, fault, within_s):
    _check_named_and_safe(*_faulty_run(angle_schedule, HYDRAULIC, fault, 25.0), fault, 25.0, within_s)


@pytest.mark.slow
@pytest.mark.parametrize("actuator", [ENGINE, HYDRAULIC], ids=lambda a: a.name)
@pytest.mark.parametrize("at_s", [2.0, 12.0, 40.0, 54.0])
@pytest.mark.parametrize("fault, within_s", FAULTS, ids=lambda f: f"{f.sensor}-{f.kind}" if isinstance(f, Fault) else "")
def test_every_fault_at_every_stage_on_both_drives(angle_schedule, actuator, at_s, fault, within_s):
    _check_named_and_safe(*_faulty_run(angle_schedule, actuator, fault, at_s), fault, at_s, within_s)


def test_no_false_alarm_on_noisy_honest_instruments(angle_schedule):
    for bridge in (DEFAULT, ODD):
        drive = AutomationDrive(Simulator(bridge), angle_schedule, ENGINE, seed=7)
        verify_automation(drive)
        assert drive.log == []


@pytest.mark.skipif(find_compiler() is None, reason="the generated C needs a C compiler")
@pytest.mark.parametrize("faults", [(), pytest.param((Fault("load_pin", "spike", 30.0, 5e4),), marks=pytest.mark.slow)],
                         ids=["honest", "spike"])
def test_the_generated_c_plc_is_the_law_and_safety_layer_of_the_loop(angle_schedule, gains, faults):
    """A whole lowering (pre-start included) with the law and the safety layer evaluated by CasADi, then its
    recorded readings replayed through the PLC generated to C as one step: the same command every tick to 1e-9,
    the same log; and the loop run on C parts lands at the same tick."""
    runs = {}
    for compiled_code in (False, True):
        drive = AutomationDrive(Simulator(ODD), angle_schedule, HYDRAULIC, gains=gains, seed=4, faults=faults,
                                compiled_code=compiled_code)
        runs[compiled_code] = verify_automation(drive)[0], drive.result
    (python, python_result), (c, c_result) = runs[False], runs[True]
    assert c_result.log == python_result.log and len(c_result.log) == 2 * len(faults)  # the fault, its mode
    assert c.stop_time_s == python.stop_time_s
    np.testing.assert_allclose(c.trajectory.states, python.trajectory.states, rtol=0, atol=1e-9)
    loop = AutomationDrive(Simulator(ODD), angle_schedule, HYDRAULIC, gains=gains, seed=4, faults=faults)
    plc = CompiledPlc(angle_schedule, gains, loop.lag_s, loop.sample_time_s, loop.safety())
    replayed = plc.replay(python_result["t_s"], python_result["readings"])
    np.testing.assert_allclose(replayed, python_result["safe_command_rad_s"], rtol=0, atol=1e-9)
    assert np.ptp(replayed) > 0.5  # the lowering was replayed, not a held drum


def test_the_holding_brake_sets_on_a_stop_command_at_creep_speed():
    """A stop command below BRAKE_ENGAGE_RAD_S brings the drum to rest within the tick (at most at the drive's
    limit); above it, or with a command, the drive's lag acts."""
    from controllers.actuators import BRAKE_ENGAGE_RAD_S

    ratio, tick = DEFAULT.transmission_ratio, 0.005
    assert HYDRAULIC.plant_rad_s2(0.0, 0.01, ratio, tick) == pytest.approx(-0.01 / tick)
    assert ENGINE.plant_rad_s2(0.0, 0.01, ratio, tick) == pytest.approx(-ENGINE.accel_limit_rad_s2(DEFAULT))
    assert HYDRAULIC.plant_rad_s2(0.0, 0.0, ratio, tick) == 0.0
    fast = 2.0 * BRAKE_ENGAGE_RAD_S
    assert HYDRAULIC.plant_rad_s2(0.0, fast, ratio, tick) == pytest.approx(-fast / HYDRAULIC.time_constant_s)
    assert HYDRAULIC.plant_rad_s2(0.5, 0.01, ratio, tick) == pytest.approx(
        min((0.5 - 0.01) / HYDRAULIC.time_constant_s, 15.0))


@pytest.mark.parametrize("sensor, kind, start", [("load_pin", "freeze", 1e5), ("span_inclinometer", "stuck", 1.0)])
def test_a_freeze_from_power_on_holds_the_first_reading(sensor, kind, start):
    """A freeze at start_s 0 has no earlier sample to hold: it holds its first, whatever the signal does."""
    reader = Instrument(SENSORS[sensor], np.random.default_rng(3), (Fault(sensor, kind, 0.0),))
    readings = [reader.read(0.005 * k, start * (1.0 + 0.01 * k)) for k in range(200)]
    delivered = [r for r in readings if r is not None]
    assert len(delivered) > 150 and len(set(delivered)) == 1
    assert delivered[0] == pytest.approx(start, abs=5 * SENSORS[sensor].noise_std + SENSORS[sensor].resolution)


@pytest.mark.parametrize("fault", [Fault("load_pin", "freeze", 0.0), Fault("span_inclinometer", "stuck", 0.0)],
                         ids=lambda f: f"{f.sensor}-{f.kind}")
def test_a_freeze_from_power_on_is_named_once_the_drum_turns_and_the_drum_is_safe(angle_schedule, fault):
    """The frozen load pin lands on the law without its damping loop; the stuck inclinometer stops (its substitute
    has no healthy reading to calibrate on)."""
    log, run, verification, mode, tolerance_rad = _faulty_run(angle_schedule, HYDRAULIC, fault, 0.0)
    turning_s = float(run.trajectory.t_s[np.argmax(run.trajectory.drum_speed_rad_s > 0.05)])
    _check_named_and_safe(log, run, verification, mode, tolerance_rad, fault, 0.0, turning_s + 0.5)


def test_two_faults_on_one_instrument_both_act_in_time_order():
    """A load pin that spikes at 0.1 s, freezes at 0.2 s and drops out at 0.3 s (given out of order): each acts
    from its time on, on what the earlier ones left."""
    from controllers.instruments import Instruments

    faults = (Fault("load_pin", "dropout", 0.3), Fault("load_pin", "spike", 0.1, 50e3), Fault("load_pin", "freeze", 0.2))
    instruments = Instruments(SENSORS, ("load_pin",), 5, faults)
    pin = SENSORS["load_pin"]
    sampled = {}
    for k in range(100):
        t = 0.005 * k
        value, fresh = instruments.read(t, np.array([1e5]))["load_pin"]
        if fresh:
            sampled[round(t - pin.delay_s, 3)] = value
    honest = [v for t, v in sampled.items() if t < 0.1]
    assert max(abs(v - 1e5) for v in honest) < 5 * pin.noise_std
    assert sampled[0.1] == pytest.approx(1.5e5, abs=5 * pin.noise_std)  # the spike, one sample
    frozen = [v for t, v in sampled.items() if 0.2 <= t < 0.3]
    assert len(frozen) > 15 and set(frozen) == {sampled[0.195]}  # holds the sample before the freeze
    assert instruments.read(0.5, np.array([1e5]))["load_pin"][0] is None  # then nothing


def _without(name):
    return {k: v for k, v in SENSORS.items() if k != name}


@pytest.mark.parametrize("options, message", [
    (dict(faults=Fault("load_pin", "freeze", 20.0)), r"faults: a tuple of Fault"),
    (dict(faults=("load_pin",)), r"faults: each a controllers.faults.Fault, got 'load_pin'"),
    (dict(sensors=_without("drum_speed")), r"sensors: the loop reads \['drum_speed'\]"),
    (dict(sensors=_without("anemometer")), r"sensors: the loop reads \['anemometer'\]"),
    (dict(actuator="engine"), r"actuator: an Actuator, one of controllers.ENGINE, HYDRAULIC"),
    (dict(seed=-1), r"seed \[-\]: a whole number ≥ 0 or a stream of pairs \(seed, weight\), got -1"),
    (dict(seed=1.5), r"seed \[-\]: a whole number ≥ 0 or a stream of pairs \(seed, weight\), got 1.5"),
    (dict(seed=[[1, 0.5]]), r"seed \[-\]: a stream, .* squares sum to 0.25"),
    (dict(compiled_code="no"), r"compiled_code: must be true or false, got 'no'"),
    (dict(gains="x"), r"gains: a GainSchedule \(controllers.design_schedule\) or None"),
    (dict(operating_range=None), r"operating_range: an OperatingRange"),
], ids=["one-fault", "not-a-fault", "no-drum-speed", "no-anemometer", "actuator-name", "negative-seed", "float-seed",
        "unnormalised-stream", "compiled-code-string", "gains-string", "no-operating-range"])
def test_bad_drive_parts_are_refused_at_construction_by_name(angle_schedule, options, message):
    parts = dict(actuator=ENGINE) | options
    with pytest.raises(DesignError, match=message):
        AutomationDrive(Simulator(DEFAULT), angle_schedule, **parts)


def test_numpy_numbers_in_range_are_taken(angle_schedule):
    drive = AutomationDrive(Simulator(DEFAULT), angle_schedule, ENGINE, seed=np.int64(10),
                            sample_time_s=np.float32(0.005), faults=[Fault("load_pin", "spike", np.float32(20.0),
                                                                           np.int64(50000))])
    assert drive.faults == (Fault("load_pin", "spike", 20.0, 50000.0),)


def test_a_sensor_of_a_signal_the_model_has_not_is_refused_naming_the_signals():
    with pytest.raises(DesignError, match=r"pin.signal: one of the plant's signals \(.*'tension_N'.*\), got "
                                          r"'no_such_output'"):
        Sensor("pin", "no_such_output", "N", 0.005, 1.0, 0.0, 0.0, "")
