"""The NMPC on the C loop (controllers.compiled_loop) is its Python runner's run: the same states, tick record,
safety log, re-plans (iterations, use, remaining time) and estimates, on both drives, with noisy instruments and a
fault; in segments; and who ticks it is the compiled-code policy's choice (`NmpcDrive.compiled_loop`)."""
import dataclasses
import math
from typing import NamedTuple

import numpy as np
import pytest

from controllers import ENGINE, HYDRAULIC, DesignError, Fault, OperatingRange
from controllers.compiled_loop import CompiledLoop, CompiledRunner, unsupported
from controllers.estimation import ESTIMATED
from controllers.nmpc import NmpcDrive
from dynamics import compiled
from dynamics.drive import RPM_TO_RAD_S
from dynamics.errors import SimulationError
from dynamics.model import N_STATE
from dynamics.parameters import DEFAULT
from dynamics.simulate import Simulator

from .test_compiled_loop import assert_same_result

pytestmark = pytest.mark.skipif(not compiled.available(), reason="the C loop needs a C compiler")

#: The bench's bridge: its ratio 1 % low, its cable 30 % softer than the design's.
ODD = DEFAULT.replace(transmission_ratio=0.99 * DEFAULT.transmission_ratio, k_c=0.7 * DEFAULT.k_c)
#: Three re-plans (at 1, 2 and 3 s), two of them taken over.
SHORT_S = 3.6
#: A load-pin spike at 2.5 s: the safety layer trips between the re-plan at 2 s and its takeover at 3 s.
SPIKE = Fault("load_pin", "spike", 2.5, 50e3)
#: IPOPT iterations a re-plan may take here: enough for them to be taken over (the first, from the design's mesh,
#: takes ~25 on the hydraulic drive), so that the short runs exercise takeovers and a drop.
ITERATIONS = 40


@pytest.fixture(scope="module")
def design(nominal_optimum):
    return nominal_optimum[1]


class Run(NamedTuple):
    """A run of an NMPC drive: its result, re-plans, estimates, filter and controller state at the end."""

    result: object
    replans: list
    estimates: list
    z: np.ndarray
    P: np.ndarray
    state: object


def _run(drive: NmpcDrive, compiled_loop: bool, horizon_s: float | None = None) -> Run:
    """The drive run by the Python ticks (False) or the C loop (True) to horizon_s (None: a whole lowering, to the
    drive's horizon as `verify_automation` runs it)."""
    drive = dataclasses.replace(drive, compiled_loop=compiled_loop)  # its own planner: no state shared
    loop = drive.closed_loop()
    result = loop.run(drive.horizon_s if horizon_s is None else horizon_s)
    assert loop.runner.runs(loop) == compiled_loop
    return Run(result, drive.replans, drive.estimates, loop.estimator.filter.z, loop.estimator.filter.P,
               drive.controller.state)


def assert_same_nmpc_run(c: Run, python: Run) -> None:
    """The C loop's NMPC run is the Python runner's: the loop's result, every re-plan but its wall time, every
    estimate, the filter's end and the plan followed."""
    assert_same_result(c.result, python.result)
    assert len(c.replans) == len(python.replans)
    for ours, theirs in zip(c.replans, python.replans):  # NaN remaining_s where not converged: assert_equal's NaN
        np.testing.assert_equal(dataclasses.astuple(dataclasses.replace(ours, solve_time_s=0.0)),
                                dataclasses.astuple(dataclasses.replace(theirs, solve_time_s=0.0)))
    assert c.estimates == python.estimates
    np.testing.assert_array_equal(c.z, python.z)
    np.testing.assert_array_equal(c.P, python.P)
    assert c.state.plan.start_s == python.state.plan.start_s and c.state.next_s == python.state.next_s
    assert (c.state.pending is None) == (python.state.pending is None)


@pytest.mark.parametrize("actuator, faults, fail_operational", [(ENGINE, (), True), (HYDRAULIC, (SPIKE,), False),
                                                                 (HYDRAULIC, (SPIKE,), True)],
                         ids=["engine", "hydraulic-spike-stop", "hydraulic-spike-handover"])
def test_the_c_loop_runs_the_nmpc_as_the_python_loop_over_its_first_re_plans(design, actuator, faults,
                                                                             fail_operational):
    """Noisy instruments, the EKF in the loop, three re-plans on the iteration budget (reproducible): the same run.
    With the spike between a re-plan and its takeover, that plan is dropped in both, and the safety layer trips, or
    (fail-operational) the fallback's law takes over the law's slot at the next tick in both."""
    drive = NmpcDrive(Simulator(ODD), design, actuator, seed=3, faults=faults, max_iterations=ITERATIONS,
                      replan_budget="iterations", fail_operational=fail_operational)
    python, c = (_run(drive, choice, SHORT_S) for choice in (False, True))
    assert_same_nmpc_run(c, python)
    assert c.state.handed_over_s == python.state.handed_over_s
    assert len(python.replans) == (2 if faults else 3)  # no re-plan after the trip or the handover
    assert sum(r.used for r in python.replans) >= 2
    ticks = python.result.ticks
    if faults:  # the plan of the re-plan at 1 s is followed until the fault: the one of 2 s was dropped
        events = [(e.sensor, e.fault) for e in python.result.log]
        assert python.state.plan.start_s == pytest.approx(2.0) and python.state.pending is None
        if fail_operational:
            assert events == [("load_pin", "spike"), ("load_pin", "degraded: load_pin_lost")]
            assert python.state.handed_over_s == pytest.approx(python.result.log[1].t_s + 0.005)
            assert ticks["safe_command_rad_s"][-1] == ticks["command_rad_s"][-1] > 0.0  # the fallback's, passed on
        else:
            assert events == [("load_pin", "spike")] and python.state.handed_over_s == math.inf
            assert ticks["safe_command_rad_s"][-1] < ticks["command_rad_s"][-1]  # the controlled stop overrides
    else:
        assert python.result.log == [] and python.state.plan.start_s == pytest.approx(3.0)


def test_a_refused_start_is_held_without_a_re_plan_in_both_runners(design):
    """A tail-wind limit of -20 m/s refuses the start in the steady 0 m/s: the drum is held for the sway window and
    no re-plan is made for it, by either runner."""
    drive = NmpcDrive(Simulator(DEFAULT), design, ENGINE, seed=2, max_iterations=ITERATIONS,
                      replan_budget="iterations", operating_range=OperatingRange(tail_wind_max_m_s=-20.0))
    python, c = (_run(drive, choice, SHORT_S) for choice in (False, True))
    assert_same_nmpc_run(c, python)
    assert python.result.refused and python.replans == [] and python.state.next_s == math.inf
    assert np.all(python.result.ticks["safe_command_rad_s"] == 0.0)


def test_the_nmpc_in_segments_is_the_nmpc_in_one_run(design):
    """Python may stop the C loop anywhere (between a re-plan's tick and its takeover, at a re-plan's time): the run
    goes on as one."""
    drive = NmpcDrive(Simulator(ODD), design, HYDRAULIC, seed=4, max_iterations=ITERATIONS, replan_budget="iterations")
    whole = _run(drive, True, SHORT_S)
    pieces = CompiledLoop(drive.closed_loop())
    pieces.begin(SHORT_S)
    for until_s in (0.4, 1.0, 1.0025, 2.5, math.inf):
        pieces.advance(until_s)
    pieces.finish()
    assert_same_nmpc_run(Run(pieces.loop.result, drive.replans, drive.estimates, pieces.loop.estimator.filter.z,
                             pieces.loop.estimator.filter.P, drive.controller.state), whole)


def test_the_nmpc_runs_in_c_by_default_and_python_on_request(design):
    drive = NmpcDrive(Simulator(DEFAULT), design, HYDRAULIC)
    loop = drive.closed_loop()
    assert loop.runner.runs(loop)
    assert not CompiledRunner(False).runs(loop)
    interpreted = dataclasses.replace(loop, compiled_code=False)
    assert not CompiledRunner().runs(interpreted)  # CasADi-evaluated parts: the Python ticks
    with pytest.raises(SimulationError, match=r"compiled_loop=True: .*compiled_code=False"):
        CompiledRunner(True).runs(interpreted)
    blind = dataclasses.replace(loop, estimator=None)
    assert "NmpcController without an estimator" in unsupported(blind)
    with pytest.raises(DesignError, match="compiled_loop"):
        dataclasses.replace(drive, compiled_loop="c")


@pytest.mark.slow
@pytest.mark.parametrize("actuator, faults", [(ENGINE, ()), (HYDRAULIC, (Fault("load_pin", "freeze", 20.0),))],
                         ids=["engine-bench", "hydraulic-freeze"])
def test_a_whole_nmpc_lowering_in_c_is_the_python_one(design, actuator, faults):
    """The acceptance: whole lowerings (the bench's: the odd bridge on the engine path, seed 1, the default re-plans;
    and the hydraulic drive with a frozen load pin at 20 s), states within 1e-9, the same record, log, re-plans and
    estimates."""
    iterations = {"max_iterations": ITERATIONS} if faults else {}
    drive = NmpcDrive(Simulator(ODD), design, actuator, seed=1, faults=faults, replan_budget="iterations",
                      **iterations)
    python, c = (_run(drive, choice) for choice in (False, True))
    assert_same_nmpc_run(c, python)
    assert python.result.run.stop_time_s is not None
    if faults:
        first = python.result.log[0]
        assert first.fault == "freeze" and all(r.t_s <= first.t_s for r in python.replans)
    else:
        assert python.result.log == [] and len(python.replans) >= 45


def test_the_c_loop_limits_the_engine_setpoint_and_hands_over_as_the_python_loop(design):
    """Lost encoder counts at 1.5 s: the setpoint limiter holds the drive command at its limit while the filter's
    ratio is wrong, the counts are seen at the next index mark and the fallback takes over to the landing: the same
    run in both, the command turned into rpm with the design's ratio after the handover, not the filter's."""
    fault = Fault("drum_encoder", "lost_counts", 1.5, 100.0)
    drive = NmpcDrive(Simulator(ODD), design, ENGINE, seed=3, faults=(fault,), max_iterations=ITERATIONS,
                      replan_budget="iterations")
    python, c = (_run(drive, choice) for choice in (False, True))
    assert_same_nmpc_run(c, python)
    ticks, limit = python.result.ticks, drive.closed_loop().setpoint_limit_rpm
    assert np.any(ticks["drive_command"] == limit) and np.all(ticks["drive_command"] <= limit)
    after = (ticks["t_s"] >= python.state.handed_over_s) & (ticks["drive_command"] < 0.99 * limit)  # not clamped
    assert python.result.mode == "encoder_lost" and python.result.run.landed and np.sum(after) > 100
    safe = ticks["safe_command_rad_s"][after]
    np.testing.assert_allclose(ticks["drive_command"][after], safe * DEFAULT.transmission_ratio / RPM_TO_RAD_S,
                               rtol=1e-12)
    factor = python.z[N_STATE + ESTIMATED.index("transmission_ratio")]  # the filter's ratio over the design's
    assert abs(factor - 1.0) > 1e-3  # it would have given another command
