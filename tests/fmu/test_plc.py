"""tmm3m_plc.fmu in a loop with tmm3m_bridge.fmu (FMPy, 5 ms, the PLC stepped first) against the Python closed loop
with noise-free instruments: the same landing error within 1e-6 rad and the same stop within one tick, on the
engine path and on the hydraulic drive with its damping loop, with a dropout of the load pin; its parametric law
against the generated law with its tables in its code; bad tables and ticks refused."""
import dataclasses
import math
import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from controllers.actuators import ENGINE, HYDRAULIC
from controllers.angle_schedule import AngleSchedule
from controllers.automation import AutomationDrive
from controllers.damping import GainSchedule
from controllers.errors import DesignError
from controllers.faults import Fault
from controllers.instruments import SENSORS
from controllers.loop import SETPOINT_ALLOWANCE, run_prestart
from controllers.plc import angle_law_function, angle_law_table_function, law_table_config, law_table_sizes
from controllers.redundancy import RedundancyConfig
from controllers.safety import OperatingRange, SafetyLayer
from dynamics import DEFAULT, Simulator, compiled
from dynamics.drive import RPM_TO_RAD_S, drum_speed_from_engine_rpm
from ocp import Limits

fmpy = pytest.importorskip("fmpy")
from fmpy.validation import validate_fmu  # noqa: E402

from fmu import build_plc  # noqa: E402
from fmu.plc import co_simulated_loop  # noqa: E402

needs_c = pytest.mark.skipif(not compiled.available(), reason="the FMU's binary needs a C compiler")
TICK_S = 0.005
LANDING_RAD = 1e-6  # the acceptance: the same landing error within 1e-6 rad
#: Noise-free instruments: no noise, resolution or delay, a sample every tick (every reading is the true signal).
PERFECT = {k: dataclasses.replace(s, noise_std=0.0, resolution=0.0, delay_s=0.0, sample_time_s=TICK_S)
           for k, s in SENSORS.items()}
#: The automation tests' bridge: a transmission ratio 1 % low and a cable 30 % softer than designed for.
ODD = DEFAULT.replace(transmission_ratio=DEFAULT.transmission_ratio * 0.99, k_c=DEFAULT.k_c * 0.7)


def _schedule() -> AngleSchedule:
    """A plain angle schedule (no optimisation): 1400 rpm, slowing linearly from 0.2 rad to a creep at 0.01 rad,
    which it keeps to 1e-5 rad above horizontal (0 at horizontal, as every angle table ends)."""
    top = float(drum_speed_from_engine_rpm(1400.0, DEFAULT))
    angle = np.concatenate([np.linspace(1.4, 0.2, 20), np.linspace(0.2, 0.002, 40)[1:], [1e-5, 0.0]])
    speed = np.interp(angle, [0.0, 1e-5, 0.01, 0.2, 1.4], [0.0, 0.15, 0.15, top, top])
    return AngleSchedule(angle, speed, np.array([0.0, 2.0]), np.array([0.0, top]), 0.02, DEFAULT, Limits())


#: The damping loop's gains on the load pin (plain figures, not a design: the loop is what is compared).
GAINS = GainSchedule(np.array([0.2, 0.8, 1.5]), np.array([1e-6, 2e-6, 1e-6]), np.array([0.5, 0.5, 0.5]))


def _drive(actuator, gains, schedule=None, faults=()):
    return AutomationDrive(Simulator(ODD), schedule or _schedule(), actuator, gains, sensors=PERFECT,
                           sample_time_s=TICK_S, faults=faults)


def _compare(bridge_fmu, tmp_path, drive, signals=None):
    python = drive.closed_loop().run(drive.horizon_s)
    assert python.run.stop_time_s is not None
    plc_fmu = build_plc(drive, tmp_path)
    run, record = co_simulated_loop(bridge_fmu, plc_fmu, ODD, drive.actuator,
                                    float(python.run.trajectory.t_s[-1]), TICK_S, signals)
    assert abs(run.stop_time_s - python.run.stop_time_s) <= TICK_S + 1e-9, (run.stop_time_s, python.run.stop_time_s)
    assert abs(run.end_error_rad - python.run.end_error_rad) <= LANDING_RAD, (run.end_error_rad,
                                                                              python.run.end_error_rad)
    return python, record


@needs_c
def test_fmpy_validates_the_plc_fmu(tmp_path):
    from fmpy import read_model_description

    plc = build_plc(_drive(HYDRAULIC, GAINS), tmp_path)
    assert validate_fmu(str(plc)) == []
    # it refuses any step but its tick and samples its inputs: an importer must not assume otherwise
    description = read_model_description(str(plc))
    co_simulation, experiment = description.coSimulation, description.defaultExperiment
    assert not co_simulation.canHandleVariableCommunicationStepSize and not co_simulation.canInterpolateInputs
    ticks = (float(experiment.stopTime) - float(experiment.startTime)) / float(experiment.stepSize)
    assert ticks == pytest.approx(round(ticks), abs=1e-6)  # its default experiment ends on a tick


@pytest.mark.parametrize("actuator, gains", [pytest.param(ENGINE, None, id="engine", marks=pytest.mark.slow),
                                             pytest.param(HYDRAULIC, GAINS, id="hydraulic")])
def test_the_fmu_loop_lands_as_the_python_loop(bridge_fmu, tmp_path, actuator, gains):
    python, record = _compare(bridge_fmu, tmp_path, _drive(actuator, gains))
    assert record["plc.landed"][-1] and not record["plc.tripped"][-1] and not record["plc.refused"][-1]
    assert not python.log


@pytest.mark.slow
def test_the_engine_rpm_limiter_clamps_both_loops_alike(bridge_fmu, tmp_path):
    """The 1400 rpm schedule under limits of 1200 rpm (built in memory: no loader refuses it): the PLC FMU's
    engine_rpm_command is held at the limit as the Python loop's drive command is, and both land alike."""
    drive = _drive(ENGINE, None, dataclasses.replace(_schedule(), limits=Limits(engine_rpm_max=1200.0)))
    python, record = _compare(bridge_fmu, tmp_path, drive)
    limit = 1200.0 * (1.0 + SETPOINT_ALLOWANCE)
    asked = record["plc.drum_speed_command_rad_s"] * DEFAULT.transmission_ratio / RPM_TO_RAD_S
    assert asked.max() > 1.15 * 1200.0 and record["plc.engine_rpm_command"].max() == pytest.approx(limit, rel=1e-12)
    assert python.ticks["drive_command"].max() == pytest.approx(limit, rel=1e-12)


def test_a_load_pin_dropout_degrades_both_loops_alike(bridge_fmu, tmp_path):
    """One lost instrument: both land on the law without its damping loop, the mode entered at the same tick."""
    drive = _drive(HYDRAULIC, GAINS, faults=(Fault("load_pin", "dropout", 20.0),))
    python, record = _compare(bridge_fmu, tmp_path, drive, {"plc.load_pin_valid": lambda t: t < 20.0})
    assert [(e.sensor, e.fault) for e in python.log] == [("load_pin", "dropout"),
                                                         ("load_pin", "degraded: load_pin_lost")]
    assert python.mode == "load_pin_lost" and record["plc.landed"][-1] and not record["plc.tripped"][-1]
    entered = record["time"][np.argmax(record["plc.mode_load_pin_lost"] > 0.5)]
    assert record["plc.fault_load_pin_dropout"][-1] and entered == pytest.approx(python.log[1].t_s + TICK_S)


@needs_c
@pytest.mark.parametrize("logged_m_s, refused", [(-20.0, True), (-5.0, False)], ids=["over-the-limit", "under-it"])
def test_the_wind_log_as_parameters_decides_the_start_as_the_python_layer(bridge_fmu, tmp_path, logged_m_s, refused):
    """The logger's readings before the window, given the PLC as their mean and count, are summed with the
    window's as `SafetyLayer.log_wind` sums them: the same decision by the head-wind rule. (The noise-free
    anemometer samples every tick: the window's 2000 readings of no wind are averaged with 600 logged ones.)"""
    drive = dataclasses.replace(_drive(ENGINE, None), operating_range=OperatingRange(4.0, 1.5, source="test"))
    logged = np.full(600, logged_m_s) + 0.1 * np.sin(np.arange(600))
    layer = SafetyLayer(drive.safety())
    layer.log_wind(logged)
    run_prestart(layer, drive.simulator, PERFECT, 0, (), None, TICK_S, log_s=0.0)
    layer.step(0.0, np.zeros(24), 0.0)
    assert layer.decision.refused is refused and set(layer.decision.reasons) == ({"head_wind"} if refused else set())
    _, record = co_simulated_loop(bridge_fmu, build_plc(drive, tmp_path), ODD, ENGINE, 1.0, TICK_S,
                                  wind_log_m_s=logged)
    assert bool(record["plc.refused"][-1]) is refused and bool(record["plc.interlock_head_wind"][-1]) is refused


@pytest.mark.slow  # the FMU path of a mode is the load pin's test; chassis_lost in C against Python is test_compiled_loop's
def test_a_chassis_level_dropout_degrades_both_loops_alike(bridge_fmu, tmp_path):
    """The chassis inclinometer lost: both land in chassis_lost, its fault flag and mode output set at the tick
    the Python loop logs them."""
    drive = _drive(HYDRAULIC, GAINS, faults=(Fault("chassis_level", "dropout", 20.0),))
    python, record = _compare(bridge_fmu, tmp_path, drive, {"plc.chassis_level_valid": lambda t: t < 20.0})
    assert [(e.sensor, e.fault) for e in python.log] == [("chassis_level", "dropout"),
                                                         ("chassis_level", "degraded: chassis_lost")]
    assert python.mode == "chassis_lost" and record["plc.landed"][-1] and not record["plc.tripped"][-1]
    for output in ("plc.fault_chassis_level_dropout", "plc.mode_chassis_lost"):
        assert record["time"][np.argmax(record[output] > 0.5)] == pytest.approx(python.log[1].t_s + TICK_S)
    assert not record["plc.fault_chassis_level_stuck"][-1] and not record["plc.mode_stopped"][-1]


@pytest.mark.slow  # the FMU path of a mode is the load pin's test; the early loss's latch in C is test_compiled_loop's
def test_an_early_inclinometer_loss_latches_the_same_tolerance_in_both_loops(bridge_fmu, tmp_path):
    """Lost before the calibration is sharp: both land on the substitute, judged by the same latched tolerance."""
    drive = _drive(HYDRAULIC, GAINS, faults=(Fault("span_inclinometer", "dropout", 1.5),))
    python, record = _compare(bridge_fmu, tmp_path, drive, {"plc.span_inclinometer_valid": lambda t: t < 1.5})
    assert python.mode == "inclinometer_lost" and record["plc.landed"][-1]
    before = (record["time"] > 0.0) & (record["time"] < 1.5)
    assert record["plc.landing_tolerance_rad"][before] == pytest.approx(math.radians(0.1), rel=1e-12)
    assert python.landing_tolerance_rad > math.radians(0.1)
    assert record["plc.landing_tolerance_rad"][-1] == pytest.approx(python.landing_tolerance_rad, rel=1e-12)


def test_two_lost_instruments_stop_both_loops_alike(bridge_fmu, tmp_path):
    """The load pin, then the span inclinometer: both loops make the controlled stop at the same tick."""
    drive = _drive(HYDRAULIC, GAINS, faults=(Fault("load_pin", "dropout", 20.0),
                                             Fault("span_inclinometer", "dropout", 30.0)))
    python, record = _compare(bridge_fmu, tmp_path, drive, {"plc.load_pin_valid": lambda t: t < 20.0,
                                                             "plc.span_inclinometer_valid": lambda t: t < 30.0})
    assert python.mode == "stopped" and python.log[-1].fault == "controlled stop"
    tripped = record["time"][np.argmax(record["plc.tripped"] > 0.5)]
    assert record["plc.mode_stopped"][-1] and tripped == pytest.approx(python.log[-1].t_s + TICK_S)


def test_the_docs_fmpy_only_loop_is_the_co_simulation(bridge_fmu, tmp_path, monkeypatch, capsys):
    """docs/virtual_commissioning.md's loop in FMPy alone, run as written on FMUs where it looks for them."""
    drive = _drive(HYDRAULIC, GAINS)
    folder = tmp_path / "results" / "fmu"
    plc_fmu = build_plc(drive, folder)
    shutil.copy(bridge_fmu, folder / bridge_fmu.name)
    doc = (Path(__file__).parents[2] / "docs" / "virtual_commissioning.md").read_text()
    block = re.search(r"```python\n(.*?)```", doc, re.S).group(1)
    monkeypatch.chdir(tmp_path)
    namespace = {}
    exec(block, namespace)
    assert "landed (the PLC's latch) at" in capsys.readouterr().out
    _, record = co_simulated_loop(bridge_fmu, plc_fmu, DEFAULT, HYDRAULIC, namespace["landed_at_s"], TICK_S)
    first = np.argmax(record["plc.landed"] > 0.5)
    assert record["plc.landed"][first] and namespace["landed_at_s"] == record["time"][first]
    assert namespace["span_angle_rad"] == record["bridge.centroid_angle_rad"][first]  # end_centroid_angle_rad 0


def test_the_law_with_its_tables_as_config_is_the_law_with_them_in_its_code():
    schedule, rng = _schedule(), np.random.default_rng(1)
    for gains in (None, GAINS):
        coded = angle_law_function(schedule, gains)
        tabled = angle_law_table_function(*law_table_sizes(schedule, gains))
        config = np.concatenate(list(law_table_config(schedule, gains, 0.025, TICK_S).values()))
        for _ in range(500):
            readings = np.zeros(24)
            readings[0::3] = rng.uniform(-0.1, 1.6, 8) * np.array([1, 2e5, 1, 60, 60, 1, 10, 0.05])
            readings[1::3] = rng.random(8) > 0.1
            readings[2::3] = 1.0
            memory = np.array([rng.random() > 0.5, rng.uniform(0, 2e5), rng.uniform(-1e4, 1e4)])
            t = rng.uniform(-1.0, 80.0)
            a = [np.array(v).ravel() for v in coded(t, readings, memory, [0.025, TICK_S])]
            b = [np.array(v).ravel() for v in tabled(t, readings, memory, config)]
            for x, y in zip(a, b):
                np.testing.assert_array_equal(x, y)


def _messages_of_a_bad_start(fmu_path, name, value):
    from fmpy import simulate_fmu

    messages = []
    with pytest.raises(Exception):
        simulate_fmu(str(fmu_path), start_time=-PRESTART, stop_time=0.0, output_interval=TICK_S,
                     start_values={name: value}, logger=lambda env, inst, status, cat, text:
                     messages.append(text.decode()))
    return messages


PRESTART = 0.05


@needs_c
def test_a_refused_co_simulation_frees_its_fmus_and_removes_their_folders(tmp_path, monkeypatch):
    import tempfile

    from fmu import co_simulate

    plc = build_plc(_drive(HYDRAULIC, GAINS), tmp_path)
    scratch = tmp_path / "scratch"
    scratch.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(scratch))  # where FMPy extracts
    with pytest.raises(Exception, match="fmi2DoStep failed"):
        co_simulate({"plc": plc}, [], np.array([-0.01, -0.005, -0.001]))  # the last step is not the PLC's tick
    assert not list(scratch.iterdir())
    out = co_simulate({"plc": plc}, [], np.array([-0.01, -0.005, 0.0]), record={"plc": ["start_decided"]})
    assert list(out["plc.start_decided"]) == [0.0, 0.0, 0.0] and not list(scratch.iterdir())


@needs_c
def test_a_table_that_does_not_increase_and_a_wrong_tick_are_refused(tmp_path):
    plc = build_plc(_drive(HYDRAULIC, GAINS), tmp_path)
    messages = _messages_of_a_bad_start(plc, "table_span_angle_rad[3]", 5.0)
    assert any("table_span_angle_rad[4] =" in m and "must increase" in m for m in messages), messages
    messages = _messages_of_a_bad_start(plc, "sample_time_s", 0.004)
    assert any("ticks every sample_time_s = 0.004" in m for m in messages), messages
    messages = _messages_of_a_bad_start(plc, "stop_decel_rad_s2", -1.0)
    assert any(m.startswith("stop_decel_rad_s2 [rad/s^2], allowed (0.0, inf): got -1") for m in messages), messages
    messages = _messages_of_a_bad_start(plc, "engine_rpm_max", 0.0)
    assert any(m.startswith("engine_rpm_max [rpm], allowed (0.0, inf]: got 0") for m in messages), messages


@needs_c
def test_the_degraded_modes_parameters_are_refused_where_their_python_configuration_refuses_them(tmp_path):
    """A length of 0, a moving-mean weight or a landing factor of 0 (which would pass every substitute) and an
    infinite compliance: RedundancyConfig refuses each, and so does the PLC FMU at its start, naming it."""
    plc = build_plc(_drive(HYDRAULIC, GAINS), tmp_path)
    for name, value in (("cable_l4_m", 0.0), ("innovation_alpha", 0.0), ("landing_sigmas", 0.0),
                        ("compliance_m_N", math.inf)):
        with pytest.raises(DesignError, match=rf"^{name} \["):
            RedundancyConfig(**{name: value})
        messages = _messages_of_a_bad_start(plc, name, value)
        assert any(m.startswith(f"{name} [") and "allowed" in m for m in messages), (name, messages)


@pytest.mark.slow
@pytest.mark.parametrize("actuator", [ENGINE, HYDRAULIC], ids=lambda a: a.name)
def test_the_optimum_as_the_plc_runs_it(bridge_fmu, tmp_path, nominal_optimum, angle_tasks, actuator):
    schedule = AngleSchedule.from_solution(nominal_optimum[1])
    gains = None if actuator.engine_path else angle_tasks["angle_hydraulic"].gains  # designed at its top speed
    python, record = _compare(bridge_fmu, tmp_path, _drive(actuator, gains, schedule))
    assert record["plc.landed"][-1] and abs(python.run.end_error_rad) < math.radians(0.1)
