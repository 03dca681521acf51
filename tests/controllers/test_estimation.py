"""The extended Kalman filter on a noise-free lowering of a bridge it was not designed for."""
import numpy as np
import pytest

from controllers import HYDRAULIC, AngleSchedule, AutomationDrive
from controllers.errors import DesignError
from controllers.estimation import ExtendedKalmanFilter
from dynamics.model import DEFAULT_VARIANT
from dynamics.parameters import DEFAULT
from dynamics.simulate import Simulator, Tolerances
from ocp import MinimumTimeLowering, run_schedule

P0 = np.diag(np.r_[np.full(10, 1e-4), 0.3**2, 0.1**2, 0.5**2])
Q = np.diag(np.r_[np.full(10, 1e-10), np.full(3, 1e-9)])
R = np.diag([1e-8, 1e-8, 1e-8, 1e4])


def test_noise_free_the_filter_finds_the_bridges_stiffness_mass_and_prestretch_within_10_s():
    """Cable 30 % softer, span 5 % heavier than designed: after 10 s of lowering the factors are within
    2.5 % (k_c), 0.5 % (mass) and 1.5 % (pre-stretch) of the truth, the state within 1e-4 (RK4 on the tick
    against the tight-tolerance truth: the residual bias in k_c is ~1.5 %, along the k_c-pre-stretch
    direction the tension alone cannot separate)."""
    angle = AngleSchedule.from_solution(MinimumTimeLowering(DEFAULT).solve())
    odd = DEFAULT.replace(k_c=DEFAULT.k_c * 0.7, m_b=DEFAULT.m_b * 1.05, J_b=DEFAULT.J_b * 1.05)
    sim = Simulator(odd, tolerances=Tolerances(output_dt_s=0.005))  # one row per controller tick
    tr = run_schedule(sim, AutomationDrive(sim, angle, HYDRAULIC, seed=1).feedback_law(), 12.0).trajectory
    design = Simulator(DEFAULT)
    ekf = ExtendedKalmanFilter(DEFAULT_VARIANT, design.start.parameter_vector, design.start.state, P0, Q, R, 0.005)
    for k in range(1, tr.t_s.size):
        y = np.array([tr["centroid_angle_rad"][k], tr["phi_rad"][k], tr["drum_angle_rad"][k], tr.tension_N[k]])
        z = ekf.step(tr.drum_acceleration_rad_s2[k], y)
        if tr.t_s[k] >= 10.0:
            break
    truth = {"k_c": 0.7, "span_mass": 1.05, "prestretch": sim.start.prestretch_m / design.start.prestretch_m}
    found = ekf.factors
    assert found["k_c"] == pytest.approx(truth["k_c"], rel=0.025)
    assert found["span_mass"] == pytest.approx(truth["span_mass"], rel=0.005)
    assert found["prestretch"] == pytest.approx(truth["prestretch"], rel=0.015)
    assert np.max(np.abs(z[:10] - tr.states[k])) < 1e-4
    assert abs(found["k_c"] - 1.0) > 0.25  # it did move from the design value


def test_a_covariance_of_the_wrong_size_is_refused():
    design = Simulator(DEFAULT)
    with pytest.raises(DesignError, match=r"R: a \(4, 4\) covariance, got shape \(3, 3\)"):
        ExtendedKalmanFilter(DEFAULT_VARIANT, design.start.parameter_vector, design.start.state, P0, Q, np.eye(3),
                             0.005)
