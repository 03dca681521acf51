"""The closed-loop study's tasks on the nominal optimum, built once for the margin and replay tests."""
import pytest

from dynamics.parameters import DEFAULT
from ocp import MinimumTimeLowering
from robustness.closed_loop import closed_loop_tasks


@pytest.fixture(scope="session")
def tasks():
    return closed_loop_tasks(MinimumTimeLowering(DEFAULT).solve())
