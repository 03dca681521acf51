"""Shared fixtures: the nominal minimum-time optimum (one cold solve per test session)."""
import pytest

from dynamics.parameters import DEFAULT
from ocp.limits import Limits
from ocp.lowering import MinimumTimeLowering


@pytest.fixture(scope="session")
def nominal_optimum():
    problem = MinimumTimeLowering(DEFAULT, Limits())
    return problem, problem.solve()


@pytest.fixture
def random_states():
    """(n, 10) states over the lowering range (as tests/dynamics/conftest.py)."""
    import numpy as np
    rng = np.random.default_rng(20261213)
    n = 25
    xs = np.zeros((n, 10))
    xs[:, 0:3] = rng.uniform(-0.05, 0.05, (n, 3))
    xs[:, 3] = rng.uniform(0.2, 1.5, n)
    xs[:, 4:7] = rng.uniform(-0.5, 0.5, (n, 3))
    xs[:, 7] = rng.uniform(-0.3, 0.3, n)
    xs[:, 8] = rng.uniform(0.0, 60.0, n)
    xs[:, 9] = rng.uniform(0.0, 0.2, n)
    return xs
