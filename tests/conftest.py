"""Fixtures shared by every test package: random states spread over the lowering range, and the nominal
minimum-time optimum (one cold solve per test session)."""
import numpy as np
import pytest


@pytest.fixture
def random_states():
    """(n, 10) states: small chassis motion, span angle over the whole path, drum anywhere."""
    rng = np.random.default_rng(20261212)
    n = 25
    xs = np.zeros((n, 10))
    xs[:, 0:3] = rng.uniform(-0.05, 0.05, (n, 3))
    xs[:, 3] = rng.uniform(0.2, 1.5, n)
    xs[:, 4:7] = rng.uniform(-0.5, 0.5, (n, 3))
    xs[:, 7] = rng.uniform(-0.3, 0.3, n)
    xs[:, 8] = rng.uniform(0.0, 60.0, n)
    xs[:, 9] = rng.uniform(0.0, 0.2, n)
    return xs


@pytest.fixture(scope="session")
def nominal_optimum():
    """(problem, solution): the minimum-time lowering of the default bridge on the default limits (rpm ≤ 1800),
    solved once for every package that needs it; tests only read it."""
    from dynamics.parameters import DEFAULT
    from ocp.limits import Limits
    from ocp.lowering import MinimumTimeLowering

    problem = MinimumTimeLowering(DEFAULT, Limits())
    return problem, problem.solve()


@pytest.fixture(scope="session")
def angle_tasks(nominal_optimum):
    """The closed-loop study's angle-schedule tasks on the nominal optimum (engine path; hydraulic drive with its
    damping loop, whose design takes seconds), built once for every package that needs them; tests only read them."""
    from robustness.closed_loop import closed_loop_tasks

    return closed_loop_tasks(nominal_optimum[1], ("angle_engine", "angle_hydraulic"))
