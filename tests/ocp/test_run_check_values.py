"""`RunCheck.verify` evaluates every constraint's quantity once for all (one function of the model's outputs over the
trajectory): its reports are those of each constraint evaluated on its own (`NamedConstraint.report`), to the bit, on
automated lowerings landed and tripped, on the engine path and the hydraulic drive, with constraints switched off."""
import pytest

from controllers import (
    ENGINE,
    HYDRAULIC,
    AngleSchedule,
    AutomationDrive,
    Fault,
    verify_automation,
)
from dynamics.parameters import DEFAULT
from dynamics.simulate import Simulator
from ocp import RunCheck

#: A load-pin spike and a span-inclinometer dropout in mid-lowering: two lost instruments, the safety layer trips
#: into its controlled stop (one alone degrades its mode and lands, docs/degraded_modes.md).
TRIPPED = (Fault("load_pin", "spike", 25.0, 50e3), Fault("span_inclinometer", "dropout", 25.0))


@pytest.fixture(scope="module")
def schedule(nominal_optimum):
    return AngleSchedule.from_solution(nominal_optimum[1])


@pytest.fixture(scope="module", params=[(ENGINE, ()), (HYDRAULIC, ()), (ENGINE, TRIPPED), (HYDRAULIC, TRIPPED)],
                ids=["engine-landed", "hydraulic-landed", "engine-tripped", "hydraulic-tripped"])
def lowering(request, schedule):
    actuator, faults = request.param
    drive = AutomationDrive(Simulator(DEFAULT), schedule, actuator, seed=1, faults=faults)
    run, verification = verify_automation(drive)
    assert run.landed == (not faults)  # the cases are what they say
    return drive, run, verification


@pytest.mark.parametrize("disabled", [(), ("braking", "slack"), ("tension", "slack", "overload", "braking")],
                         ids=["all", "two-off", "none-on"])
def test_the_reports_are_each_constraint_s_own_to_the_bit(lowering, disabled):
    drive, run, _ = lowering
    check = RunCheck(DEFAULT, drive.limits, disabled)
    verification = check.verify(run, run.stop_time_s)
    assert set(check.constraints) == {"tension", "slack", "overload", "braking"} - set(disabled)
    for name, constraint in check.constraints.items():
        assert verification.worst[name] == constraint.report(run.trajectory), name
    assert set(verification.worst) - set(check.constraints) <= {"end_reached", "residual_sway"}


def test_verify_automation_s_check_is_the_constraints_own(lowering):
    """The closed loop's own check (a RunCheck of the bridge's limits) reports as each constraint does."""
    drive, run, verification = lowering
    for name, constraint in RunCheck(DEFAULT, drive.limits).constraints.items():
        assert verification.worst[name] == constraint.report(run.trajectory), name
