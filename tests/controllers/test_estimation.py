"""The extended Kalman filter on lowerings of a bridge it was not designed for: noise-free convergence, and a
consistent error band with the instruments' noise."""
import dataclasses
import math

import numpy as np
import pytest

import casadi as ca

from controllers import ENGINE, HYDRAULIC, SENSORS, AngleSchedule, AutomationDrive
from controllers.errors import DesignError
from controllers.estimation import (
    STEP_OPTIMISATION,
    ExtendedKalmanFilter,
    _functions,
    step_function,
)
from dynamics import ccache
from dynamics.model import DEFAULT_VARIANT
from dynamics.parameters import DEFAULT
from dynamics.simulate import Simulator, Tolerances
from ocp import run_schedule

P0 = np.diag(np.r_[np.full(10, 1e-4), 0.3**2, 0.1**2, 0.5**2, 0.02**2])
Q = np.diag(np.r_[np.full(10, 1e-10), np.full(4, 1e-9)])
#: the instruments' noise: inclinometers, the encoder's quantisation (as white noise), the load pin, the tachometer
NOISE = np.array([SENSORS["span_inclinometer"].noise_std, SENSORS["chassis_inclinometer"].noise_std,
                  SENSORS["drum_encoder"].resolution / math.sqrt(12), SENSORS["load_pin"].noise_std,
                  SENSORS["engine_tachometer"].noise_std])
ODD = DEFAULT.replace(k_c=DEFAULT.k_c * 0.7, m_b=DEFAULT.m_b * 1.05, J_b=DEFAULT.J_b * 1.05)


@pytest.fixture(scope="module")
def lowering(nominal_optimum):
    """The odd bridge (cable 30 % softer, span 5 % heavier) lowered by the angle schedule, a row per tick.

    Its static start is over 162 kN, which the interlock refuses: the schedule's tension limit is raised here so
    that the filter has a lowering to estimate on."""
    angle = AngleSchedule.from_solution(nominal_optimum[1])
    angle = dataclasses.replace(angle, limits=angle.limits.replace(tension_max_N=200e3))
    sim = Simulator(ODD, tolerances=Tolerances(output_dt_s=0.005))
    trajectory = run_schedule(sim, AutomationDrive(sim, angle, HYDRAULIC, seed=1).closed_loop().feedback_law()[0], 60.0).trajectory
    design = Simulator(DEFAULT)
    truth = np.array([0.7, 1.05, 0.7 * sim.start.prestretch_m / design.start.prestretch_m, 1.0])
    return trajectory, design, truth


def _filter(design, R, compiled: bool | None = False):
    return ExtendedKalmanFilter(DEFAULT_VARIANT, design.start.parameter_vector, design.start.state, P0, Q, R, 0.005,
                                compiled=compiled)


def _readings(tr, k):
    """The four instruments of the hydraulic drive (it has no engine: no tachometer reading)."""
    return np.array([tr["centroid_angle_rad"][k], tr["phi_rad"][k], tr["drum_angle_rad"][k], tr.tension_N[k], np.nan])


def test_noise_free_the_filter_finds_the_bridge_within_2_s(lowering):
    """From the design bridge's values, the factors are within 0.1 % of the truth and the state within 1e-5
    after 2 s of lowering (RK4 on the 5 ms tick against the tight-tolerance truth)."""
    tr, design, truth = lowering
    ekf = _filter(design, np.diag([1e-8, 1e-8, 1e-8, 1e4, 1e-2]))
    k = 1
    while tr.t_s[k] < 2.0:
        z = ekf.step(tr.drum_acceleration_rad_s2[k], _readings(tr, k))
        k += 1
    np.testing.assert_allclose(z[10:], truth, rtol=1e-3)
    assert np.max(np.abs(z[:10] - tr.states[k - 1])) < 1e-5


def test_with_noise_the_error_band_is_consistent(lowering):
    """With the instruments' noise, the parameters' normalised estimation error squared averages near 3 (its
    expectation for 3 parameters) over the lowering after 10 s, and k_c ends within 2 % (its 1σ ≈ 0.3 %). It steps
    the generated step where a compiler is found (the Python step's, as the test of the generated C shows)."""
    tr, design, truth = lowering
    ekf = _filter(design, np.diag(NOISE ** 2), compiled=None)
    rng = np.random.default_rng(1)
    nees = []
    for k in range(1, tr.t_s.size):
        z = ekf.step(tr.drum_acceleration_rad_s2[k], _readings(tr, k) + rng.normal(0.0, NOISE))
        if tr.t_s[k] > 10.0:
            error = z[10:13] - truth[:3]  # the ratio is not observable without an engine
            nees.append(error @ np.linalg.solve(ekf.P[10:13, 10:13], error))
    assert 1.5 < np.mean(nees) < 6.0
    assert ekf.factors["k_c"] == pytest.approx(0.7, rel=0.02)
    assert math.sqrt(ekf.P[10, 10]) < 0.005


def test_a_covariance_of_the_wrong_size_is_refused(lowering):
    _, design, _ = lowering
    with pytest.raises(DesignError, match=r"R: a \(5, 5\) covariance, got shape \(3, 3\)"):
        _filter(design, np.eye(3))


def test_the_bridge_s_parameters_from_the_factors_numerically_and_symbolically(lowering):
    """The same vector from numbers and from CasADi symbols; k_c, the mass, the ratio scaled; Δl0 from the pre-tension."""
    import casadi as ca

    from controllers.estimation import bridge_parameters
    from dynamics.model import PARAMETER_NAMES

    _, design, _ = lowering
    p = design.start.parameter_vector
    factors = [0.7, 1.05, 0.8, 0.99]
    numeric = bridge_parameters(p, factors)
    theta, ps = ca.SX.sym("theta", 4), ca.SX.sym("p", p.size)
    symbolic = ca.Function("f", [ps, theta], [bridge_parameters(ps, [theta[i] for i in range(4)])])
    np.testing.assert_allclose(np.array(symbolic(p, factors)).ravel(), numeric, rtol=1e-15)
    for name, factor in (("k_c", 0.7), ("m_b", 1.05), ("J_b", 1.05), ("transmission_ratio", 0.99)):
        i = PARAMETER_NAMES.index(name)
        assert numeric[i] == pytest.approx(p[i] * factor)
    assert numeric[-1] == pytest.approx(p[-1] * 0.8 / 0.7)


@pytest.mark.parametrize("until_s", [10.0, pytest.param(math.inf, marks=pytest.mark.slow)], ids=["10s", "whole"])
def test_the_filter_generated_to_c_equals_the_python_one_on_a_lowering(lowering, until_s):
    """The whole step as generated C (masked readings) gives the Python filter's estimate and covariance to 1e-9
    relative over a noisy lowering with the tachometer absent (NaN) throughout and the inclinometers every 2nd tick."""
    tr, design, _ = lowering
    R = np.diag(NOISE ** 2)
    args = (DEFAULT_VARIANT, design.start.parameter_vector, design.start.state, P0, Q, R, 0.005)
    python, native = ExtendedKalmanFilter(*args), ExtendedKalmanFilter(*args, compiled=True)
    rng = np.random.default_rng(4)
    for k in range(1, tr.t_s.size, 1):
        if tr.t_s[k] > until_s:
            break
        y = _readings(tr, k) + rng.normal(0.0, NOISE)
        if k % 2:
            y[:2] = np.nan
        a, b = python.step(tr.drum_acceleration_rad_s2[k], y), native.step(tr.drum_acceleration_rad_s2[k], y)
    np.testing.assert_allclose(b, a, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(native.P, python.P, rtol=1e-7, atol=1e-15)


def test_filters_tuned_differently_step_one_generated_step_each_as_its_python_filter(lowering):
    """The tuning (Q, R, the instruments' delays) is the generated step's input: two tunings run the one compiled
    step, and each gives its own Python filter's estimate and covariance over a second of a noisy lowering."""
    tr, design, _ = lowering
    correlated = np.diag((3.0 * NOISE) ** 2) + 1e-3 * np.outer(NOISE, NOISE)
    tunings = [(Q, np.diag(NOISE ** 2), None), (4.0 * Q, correlated, np.array([0.0, 0.01, 0.0, 0.02, 0.0]))]
    pairs = []
    for q, r, delays_s in tunings:
        args = (DEFAULT_VARIANT, design.start.parameter_vector, design.start.state, P0, q, r, 0.005)
        pairs.append((ExtendedKalmanFilter(*args, delays_s=delays_s),
                      ExtendedKalmanFilter(*args, delays_s=delays_s, compiled=True)))
    assert pairs[0][1]._native is pairs[1][1]._native
    rng = np.random.default_rng(5)
    for k in range(1, 200):
        y = _readings(tr, k) + rng.normal(0.0, NOISE)
        for filters in pairs:
            for ekf in filters:
                ekf.step(tr.drum_acceleration_rad_s2[k], y)
    for python, native in pairs:
        np.testing.assert_allclose(native.z, python.z, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(native.P, python.P, rtol=1e-7, atol=1e-15)
    assert np.max(np.abs(pairs[0][0].z - pairs[1][0].z)) > 1e-9  # the tunings' estimates differ


def test_the_generated_step_is_built_at_its_own_optimisation_level(lowering):
    """The filter's compiled step is the library built at `STEP_OPTIMISATION`, not at the other libraries' flags."""
    _, design, _ = lowering
    native = ExtendedKalmanFilter(DEFAULT_VARIANT, design.start.parameter_vector, design.start.state, P0, Q,
                                  np.diag(NOISE ** 2), 0.005, compiled=True)._native
    step = step_function(DEFAULT_VARIANT, 0.005, None)
    assert STEP_OPTIMISATION != ccache.FLAGS[0]
    assert native._library._name == str(ccache.casadi_library(step.name(), [step], STEP_OPTIMISATION))


@pytest.mark.parametrize("drive", [None, ENGINE, HYDRAULIC], ids=["acceleration", "engine", "hydraulic"])
def test_the_generated_step_s_variational_jacobian_is_the_ad_jacobian_of_the_tick(lowering, drive):
    """The generated step's prediction (RK4 of the state and its variational equations, MX calling the rate's
    Jacobians) gives CasADi's AD of the inlined RK4 tick (SX): the same state and ∂z⁺/∂z to rounding, at states of a
    lowering, with the drive's command where it saturates (the top speed, the acceleration limit) and where not."""
    tr, design, _ = lowering
    by_sx, by_mx = (_functions(DEFAULT_VARIANT, 0.005, drive, symbols)[0] for symbols in (ca.SX, ca.MX))
    p = design.start.parameter_vector
    drum_acceleration_rad_s2, engine_rpm, drum_speed_rad_s = [0.5], [400.0, 1400.0, 2600.0], [-0.05, 0.2, 5.0]
    commands = drum_acceleration_rad_s2 if drive is None else (engine_rpm if drive.engine_path else drum_speed_rad_s)
    for k in (10, tr.t_s.size // 2, tr.t_s.size - 10):
        z = np.concatenate([tr.states[k], [0.8, 1.1, 0.9, 1.02]])
        for u in commands:
            (x_sx, F_sx), (x_mx, F_mx) = by_sx(z, u, p), by_mx(z, u, p)
            np.testing.assert_allclose(np.array(x_mx), np.array(x_sx), rtol=1e-13, atol=1e-13)
            F_sx, F_mx = np.array(ca.densify(F_sx)), np.array(ca.densify(F_mx))
            np.testing.assert_allclose(F_mx, F_sx, rtol=1e-10, atol=1e-10 * np.abs(F_sx).max())
