"""The residual sway's amplitude: the closed form of the free hinge mode, and finite derivatives at rest (where the
square root's own is 0/0), so that no NLP row of the terminal sway is NaN."""
import casadi as ca
import numpy as np
import pytest

from dynamics.model import STATE_INDEX, STATE_NAMES
from dynamics.parameters import DEFAULT
from ocp.constraints import sway_amplitude

LEVER_M = 0.8


def _amplitude() -> tuple[ca.Function, ca.SX]:
    """The amplitude as a function of (tension, its static value, the state), on the paper's bridge."""
    tension, static, x = ca.SX.sym("T"), ca.SX.sym("T0"), ca.SX.sym("x", len(STATE_NAMES))
    out = {"cable_lever_arm_m": LEVER_M, "tension_N": tension, "static_tension_N": static}
    v = ca.vertcat(tension, x)
    a = sway_amplitude(out, DEFAULT, x)
    return ca.Function("a", [v, static], [a, ca.jacobian(a, v), ca.hessian(a, v)[0]]), v


def test_the_amplitude_is_the_hinge_mode_s_closed_form():
    f, v = _amplitude()
    rate = np.zeros(v.size1())
    rate[0], rate[1 + STATE_INDEX["omega_rate_rad_s"]] = 151e3, 0.02
    value = float(f(rate, 150e3)[0])
    natural = LEVER_M * np.sqrt(DEFAULT.k_c / (DEFAULT.J_b + DEFAULT.m_b * DEFAULT.l5 ** 2))
    assert value == pytest.approx(np.hypot(1e3 / (DEFAULT.k_c * LEVER_M), 0.02 / natural), rel=1e-14)


def test_at_rest_its_derivatives_are_finite():
    """No offset and no rate: the amplitude is (practically) 0 and its Jacobian and Hessian finite."""
    f, v = _amplitude()
    rest = np.zeros(v.size1())
    rest[0] = 150e3
    value, jacobian, hessian = (np.array(r) for r in f(rest, 150e3))
    assert value < 1e-12
    assert np.all(np.isfinite(jacobian)) and np.all(np.isfinite(hessian))
