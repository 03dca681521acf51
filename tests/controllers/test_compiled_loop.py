"""The closed loop ticked in C (controllers.compiled_loop) is the Python runner's run: the same states, tick record,
log and decision, with noisy and faulty instruments, on both drives, with and without the damping loop, in a wind
series, after a pre-start, with the EKF, in segments; and who ticks a loop is chosen by the compiled-code policy."""
import dataclasses
import math

import numpy as np
import pytest

from controllers import (
    ENGINE,
    HYDRAULIC,
    SENSORS,
    AngleSchedule,
    AutomationDrive,
    DesignError,
    Fault,
    GainSchedule,
    OperatingRange,
    verify_automation,
)
from controllers.compiled_loop import CompiledLoop, CompiledRunner, unsupported
from controllers.loop import Prestart
from controllers.redundancy import INCLINOMETER_LOST_LANDING_RAD
from controllers.nmpc import FilterInTheLoop
from dynamics import compiled
from dynamics.errors import SimulationError
from dynamics.model import STATE_INDEX
from dynamics.parameters import DEFAULT
from dynamics.simulate import Simulator, Tolerances
from dynamics.wind import Turbulence, discrete_gust, turbulent_wind

pytestmark = pytest.mark.skipif(not compiled.available(), reason="the C loop needs a C compiler")

#: A bridge the schedule was not made for: its ratio 1 % low, its cable 30 % softer.
ODD = DEFAULT.replace(transmission_ratio=DEFAULT.transmission_ratio * 0.99, k_c=DEFAULT.k_c * 0.7)
#: One fault of each kind, the first at power-on (so in the pre-start window too).
EVERY_FAULT = (Fault("drum_encoder", "lost_counts", 0.0, 3.0), Fault("load_pin", "spike", 2.0, 30e3),
               Fault("load_pin", "freeze", 3.0), Fault("span_inclinometer", "stuck", 4.0),
               Fault("load_pin", "dropout", 6.0), Fault("span_inclinometer", "dropout", 7.0))
#: Damping gains of the designed schedule's size (design_schedule's take seconds to design).
GAINS = GainSchedule(np.array([0.19, 0.8, 1.4]), np.array([5e-5, 3.5e-5, 8.8e-5]), np.array([3.7, 3.5, 1.3]))


@pytest.fixture(scope="module")
def schedule(nominal_optimum):
    return AngleSchedule.from_solution(nominal_optimum[1])


def _swaying_prestart() -> Prestart:
    """A held bridge swaying in a rising wind over the pre-start window."""
    t = np.linspace(-12.0, 0.0, 241)
    states = np.tile(Simulator(DEFAULT).start.state, (t.size, 1))
    states[:, 3] += 2e-3 * np.sin(2 * math.pi * 0.8 * t) * np.exp(t / 6.0)
    return Prestart(t, states, 2.0 + 0.1 * t)


def _both(drive: AutomationDrive, horizon_s: float, **run):
    """The drive's loop run by the Python runner and by the C runner: (python, c) results and loops."""
    loops = [dataclasses.replace(drive, compiled_loop=choice).closed_loop() for choice in (False, True)]
    return [loop.run(horizon_s, **run) for loop in loops], loops


def assert_same_result(c, python, state_tolerance: float = 1e-9):
    """The C runner's LoopResult is the Python runner's: trajectory, stop, ticks, log, decision."""
    tc, tp = c.run.trajectory, python.run.trajectory
    np.testing.assert_array_equal(tc.t_s, tp.t_s)
    assert np.max(np.abs(tc.states - tp.states)) <= state_tolerance
    np.testing.assert_array_equal(tc.drum_acceleration_rad_s2, tp.drum_acceleration_rad_s2)
    assert (c.run.stop_index, c.run.first_horizontal_s) == (python.run.stop_index, python.run.first_horizontal_s)
    assert sorted(c.ticks) == sorted(python.ticks)
    for name in python.ticks:
        np.testing.assert_array_equal(c.ticks[name], python.ticks[name], err_msg=name)
    assert c.log == python.log
    assert (c.decision.refused, c.decision.reasons) == (python.decision.refused, python.decision.reasons)
    np.testing.assert_equal(c.decision.margins, python.decision.margins)
    np.testing.assert_equal(c.decision.measured, python.decision.measured)


def test_numpy_normal_is_zero_plus_scale_times_a_standard_normal():
    """The C loop's noise: a Generator's normal(0, s) draws equal 0 + s·standard_normal from an array, in turn."""
    scales = [SENSORS[n].noise_std for n in ("span_inclinometer", "load_pin", "drum_speed")] * 50
    rng = np.random.default_rng(11)
    drawn = [rng.normal(0.0, s) for s in scales]
    normals = np.random.default_rng(11).standard_normal(len(scales))
    assert drawn == [0.0 + s * z for s, z in zip(scales, normals)]


@pytest.mark.parametrize("case", ["hydraulic-damped-faults-gust-prestart", "engine-plain", "refused-start"])
def test_the_c_loop_is_the_python_loop_on_a_short_run(schedule, case):
    if case.startswith("hydraulic"):
        drive = AutomationDrive(Simulator(ODD), schedule, HYDRAULIC, gains=GAINS, seed=5, faults=EVERY_FAULT)
        run = {"wind": discrete_gust(2.0, 3.0, 1.0), "prestart": _swaying_prestart()}
    elif case == "engine-plain":
        drive, run = AutomationDrive(Simulator(ODD), schedule, ENGINE, seed=4), {}
    else:  # a head wind of 20 m/s at least: the interlock refuses the start in the steady 0 m/s
        drive, run = AutomationDrive(Simulator(DEFAULT), schedule, HYDRAULIC, seed=2,
                                     operating_range=OperatingRange(tail_wind_max_m_s=-20.0)), {}
    (python, c), _ = _both(drive, 9.0023, **run)  # the last sample a part of one
    assert_same_result(c, python)
    if case.startswith("hydraulic"):  # the drive turned, the faults were seen, the drum was stopped
        assert {"spike", "dropout"} <= {e.fault for e in python.log}
        assert python["drive_command"].max() > 0.1 and python["drive_command"][-1] == 0.0
    assert python.refused == (case == "refused-start")


def test_with_a_gaussian_stream_for_its_noise_the_c_loop_is_the_python_loop(schedule):
    """A stream's noise (dynamics.streams), the pre-start window's sub-stream too; a one-term stream of weight 1 is
    its seed's noise, bit for bit."""
    run = {"prestart": _swaying_prestart()}
    drive = AutomationDrive(Simulator(ODD), schedule, HYDRAULIC, gains=GAINS, seed=((5, 0.6), (9, 0.8)),
                            faults=EVERY_FAULT)
    (python, c), _ = _both(drive, 4.0, **run)
    assert_same_result(c, python)
    (by_seed, _), _ = _both(dataclasses.replace(drive, seed=5), 4.0, **run)
    (one_term, _), _ = _both(dataclasses.replace(drive, seed=((5, 1.0),)), 4.0, **run)
    np.testing.assert_array_equal(one_term.run.trajectory.states, by_seed.run.trajectory.states)
    assert not np.array_equal(python["tension"], by_seed["tension"])


def test_a_reading_on_a_half_count_rounds_to_even_as_pythons_round(schedule):
    """An encoder of 1 rad counts on a drum at 2.5 rad reads 2 (half to even), in both runners."""
    coarse = dict(SENSORS, drum_encoder=dataclasses.replace(SENSORS["drum_encoder"], resolution=1.0))
    drive = AutomationDrive(Simulator(DEFAULT), schedule, HYDRAULIC, sensors=coarse)
    x0 = Simulator(DEFAULT).start.state.copy()
    x0[STATE_INDEX["drum_angle_rad"]] = 2.5
    (python, c), _ = _both(drive, 0.1, initial_state=x0)
    assert_same_result(c, python)
    assert c["encoder"][c["t_s"] > 0.0][0] == 2.0


def test_a_run_in_segments_is_the_run_in_one(schedule):
    """Python may act between segments (an NMPC's re-plan): ticked in three pieces, the run is the same."""
    drive = AutomationDrive(Simulator(ODD), schedule, HYDRAULIC, gains=GAINS, seed=6, faults=EVERY_FAULT[1:2])
    whole = CompiledLoop(drive.closed_loop()).run(6.0, wind=discrete_gust(1.0, 2.0, 0.5))
    pieces = CompiledLoop(drive.closed_loop())
    pieces.begin(6.0, wind=discrete_gust(1.0, 2.0, 0.5))
    states = []
    for until_s in (2.0, 3.333):
        pieces.advance(until_s)
        assert until_s <= pieces.t_s + 1e-9 < until_s + drive.sample_time_s
        states.append((pieces.t_s, pieces.state))
    pieces.advance(math.inf)
    tr = whole.run.trajectory
    for t_s, x in states:  # where a segment ended, the state it handed back is the run's
        np.testing.assert_array_equal(x, tr.states[np.searchsorted(tr.t_s, t_s)])
    assert_same_result(pieces.finish(), whole, state_tolerance=0.0)


@pytest.mark.parametrize("actuator", [ENGINE, HYDRAULIC], ids=lambda a: a.name)
def test_the_c_loop_steps_the_ekf_as_the_python_loop(schedule, actuator):
    """With the filter in the loop (the engine's rpm from the ratio it estimates; the hydraulic drive's filter
    without the tachometer): the same run and estimate."""
    drive = AutomationDrive(Simulator(ODD), schedule, actuator, seed=8)
    results, loops = [], []
    for choice in (False, True):
        estimator = FilterInTheLoop(Simulator(DEFAULT), actuator, SENSORS, DEFAULT.transmission_ratio)
        runner = CompiledRunner(True) if choice else None
        loop = dataclasses.replace(drive.closed_loop(), estimator=estimator, runner=runner)
        results.append(loop.run(4.0))
        loops.append(loop)
    assert_same_result(results[1], results[0])
    np.testing.assert_array_equal(loops[1].estimator.filter.z, loops[0].estimator.filter.z)
    np.testing.assert_array_equal(loops[1].estimator.filter.P, loops[0].estimator.filter.P)
    start = np.r_[Simulator(DEFAULT).start.state, np.ones(4)]
    assert np.max(np.abs(loops[0].estimator.filter.z - start)[:10]) > 1e-3  # it did estimate: the drum turned
    assert (loops[0].estimator.transmission_ratio != DEFAULT.transmission_ratio) == actuator.engine_path


def test_the_automation_runs_in_c_by_default_and_python_on_request(schedule):
    def runs(drive):
        loop = drive.closed_loop()
        return loop.runner.runs(loop)

    drive = AutomationDrive(Simulator(DEFAULT), schedule, HYDRAULIC)
    assert runs(drive)
    assert not runs(dataclasses.replace(drive, compiled_loop=False))
    interpreted = dataclasses.replace(drive, compiled_code=False)
    assert not runs(interpreted)  # CasADi-evaluated parts: the Python ticks
    with pytest.raises(SimulationError, match=r"compiled_loop=True: .*compiled_code=False"):
        runs(dataclasses.replace(interpreted, compiled_loop=True))
    with pytest.raises(DesignError, match="compiled_loop"):
        dataclasses.replace(drive, compiled_loop="c")


def test_a_loop_the_c_runner_cannot_run_is_named_and_runs_in_python(schedule):
    class Hold:
        """A controller that asks for nothing."""
        instruments = ("span_inclinometer",)
        design_transmission_ratio = DEFAULT.transmission_ratio

        def reset(self):
            pass

        def step(self, tick, estimator, safety):
            return 0.0, False

    parts = AutomationDrive(Simulator(DEFAULT), schedule, HYDRAULIC).closed_loop()
    loop = dataclasses.replace(parts, controller=Hold())
    assert "controller Hold" in unsupported(loop) and not CompiledRunner().runs(loop)
    assert loop.run(0.05).ticks["command_rad_s"].size > 0  # the Python ticks ran it
    with pytest.raises(SimulationError, match="controller Hold"):
        CompiledLoop(loop)
    adams = dataclasses.replace(parts, plant=Simulator(DEFAULT, tolerances=Tolerances(method="adams")))
    assert "simulates with adams" in unsupported(adams)
    with pytest.raises(DesignError, match="runner"):
        dataclasses.replace(parts, runner="c")


@pytest.fixture(scope="module")
def gains(angle_tasks):
    """The damping loop designed for the optimum's top drum speed on the hydraulic drive."""
    return angle_tasks["angle_hydraulic"].gains


@pytest.mark.slow
@pytest.mark.parametrize("actuator", [HYDRAULIC, ENGINE], ids=lambda a: a.name)
def test_a_whole_lowering_in_c_is_the_python_one(schedule, gains, actuator):
    """The acceptance: whole lowerings (the bench's, and the engine's on an odd bridge in turbulence after a
    pre-start, with a fault late in the run), states within 1e-9, the same record and log."""
    if actuator is HYDRAULIC:
        drive, run = AutomationDrive(Simulator(DEFAULT), schedule, HYDRAULIC, gains=gains, seed=1), {}
    else:
        drive = AutomationDrive(Simulator(ODD), schedule, ENGINE, seed=3,
                                faults=(Fault("load_pin", "spike", 45.0, 3e4),))
        run = {"wind": turbulent_wind(3.0, Turbulence(), 140.0, seed=2), "prestart": _swaying_prestart()}
    python_drive, c_drive = (dataclasses.replace(drive, compiled_loop=choice) for choice in (False, True))
    verify_automation(python_drive, **run)
    verify_automation(c_drive, **run)
    assert_same_result(c_drive.result, python_drive.result)
    assert python_drive.result.run.stop_time_s is not None


@pytest.mark.parametrize("actuator, faults, mode", [
    (HYDRAULIC, (Fault("load_pin", "dropout", 15.0),), "load_pin_lost"),
    (ENGINE, (Fault("span_inclinometer", "stuck", 20.0),), "inclinometer_lost"),
    (HYDRAULIC, (Fault("span_inclinometer", "dropout", 1.5),), "inclinometer_lost"),
    (ENGINE, (Fault("drum_encoder", "lost_counts", 10.0, 100.0),), "encoder_lost"),
    (ENGINE, (Fault("chassis_level", "stuck", 20.0),), "chassis_lost"),
    (HYDRAULIC, (Fault("load_pin", "spike", 20.0, 5e4), Fault("span_inclinometer", "dropout", 30.0)), "stopped"),
    (ENGINE, (Fault("span_inclinometer", "dropout", 15.0), Fault("chassis_level", "dropout", 16.0)), "stopped"),
], ids=["load_pin_lost", "inclinometer_lost", "inclinometer_lost_early", "encoder_lost", "chassis_lost", "stopped",
        "stopped_on_the_substitutes_chassis_level"])
def test_a_whole_lowering_in_each_degraded_mode_in_c_is_the_python_one(schedule, actuator, faults, mode):
    """Each mode's whole lowering on the odd bridge (the damping loop's gains on the hydraulic drive): the C loop's
    states within 1e-9 of the Python loop's, the same record (the supervised readings too), log, mode and latched
    landing tolerance (an early inclinometer loss latches a wider one)."""
    drive = AutomationDrive(Simulator(ODD), schedule, actuator, gains=GAINS if actuator is HYDRAULIC else None,
                            seed=4, faults=faults)
    python_drive, c_drive = (dataclasses.replace(drive, compiled_loop=choice) for choice in (False, True))
    verify_automation(python_drive)
    verify_automation(c_drive)
    assert_same_result(c_drive.result, python_drive.result)
    assert python_drive.result.mode == c_drive.result.mode == mode
    assert any(e.fault.startswith("degraded") for e in python_drive.result.log)
    assert c_drive.result.landing_tolerance_rad == pytest.approx(python_drive.result.landing_tolerance_rad, rel=1e-9)
    early = faults[0].start_s < 2.0
    assert (python_drive.result.landing_tolerance_rad > INCLINOMETER_LOST_LANDING_RAD) == early
