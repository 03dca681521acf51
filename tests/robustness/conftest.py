"""Shared fixtures: the nominal minimum-time optimum (one cold solve per test session)."""
import pytest

from dynamics.parameters import DEFAULT
from ocp.limits import Limits
from ocp.lowering import MinimumTimeLowering


@pytest.fixture(scope="session")
def nominal_optimum():
    problem = MinimumTimeLowering(DEFAULT, Limits())
    return problem, problem.solve()
