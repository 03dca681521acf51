"""The closed-loop study's tasks on the nominal optimum, built once for the margin tests."""
import dataclasses

import pytest

from robustness.closed_loop import closed_loop_tasks


@pytest.fixture(scope="session")
def tasks(nominal_optimum):
    """The time schedule, the angle schedule on the engine path, and on the hydraulic drive without its damping
    loop: the margins read the drive's own drum limits, not its damping, and the loop's design takes seconds."""
    tasks = closed_loop_tasks(nominal_optimum[1], ("time_schedule", "angle_engine"))
    return {**tasks, "angle_hydraulic": dataclasses.replace(tasks["angle_engine"], case="angle_hydraulic")}
