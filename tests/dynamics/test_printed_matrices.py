"""The derived model against the paper's printed equations (11)-(17), with the misprints fixed.

dynamics/paper_equations.py transcribes the printed matrices entry by entry; the model derives them
from the energies. They must agree at random states to rounding error.
"""
import casadi as ca
import numpy as np
import pytest

from dynamics.model import LoweringModel, parameter_vector
from dynamics.model import PAPER_VARIANT
from dynamics.parameters import DEFAULT
from dynamics import paper_equations as printed


@pytest.fixture(scope="module")
def paper_model():
    return LoweringModel(PAPER_VARIANT)


@pytest.fixture(scope="module")
def derived(paper_model):
    """Functions of (Q, Qd, p) for the derived mass matrix, velocity + damping terms and potential gradient."""
    t, en = paper_model.terms, paper_model.energies
    args = [en.coords, en.rates, paper_model.p_sym]
    return {
        "M": ca.Function("M", args, [t.mass_matrix]),
        "h": ca.Function("h", args, [t.velocity_terms + t.dissipation_gradient]),
        "dV": ca.Function("dV", args, [t.potential_gradient]),
    }


def _split(x):
    return np.r_[x[0:4], x[8]], np.r_[x[4:8], x[9]]


P = parameter_vector(DEFAULT)


def test_mass_matrix_eq_11(derived, random_states):
    for x in random_states:
        Q, Qd = _split(x)
        M = np.array(derived["M"](Q, Qd, P))
        np.testing.assert_allclose(M[:4, :4], printed.mass_matrix(DEFAULT, x[:4]), rtol=1e-12, atol=1e-9)
        assert M[4, 4] == DEFAULT.drum_inertia_kg_m2 and not M[4, :4].any()


def test_velocity_and_damping_terms_eq_12(derived, random_states):
    for x in random_states:
        Q, Qd = _split(x)
        h = np.array(derived["h"](Q, Qd, P)).ravel()[:4]
        expected = printed.damping_matrix(DEFAULT, x[:4], x[4:8]) @ x[4:8]
        np.testing.assert_allclose(h, expected, rtol=1e-10, atol=1e-7)


def test_stiffness_and_gravity_eq_13_14(derived, random_states):
    for x in random_states:
        Q, Qd = _split(x)
        dV = np.array(derived["dV"](Q, Qd, P)).ravel()[:4]
        expected = printed.stiffness_matrix(DEFAULT) @ x[:4] + printed.gravity_vector(DEFAULT, x[:4])
        np.testing.assert_allclose(dV, expected, rtol=1e-10, atol=1e-6)


def test_cable_forces_eq_15_16(paper_model, random_states):
    for x in random_states:
        Q = np.array(paper_model.cable_force(x, P)).ravel()
        expected = printed.generalized_cable_force(DEFAULT, x[:4], x[4:8], x[8], x[9])
        np.testing.assert_allclose(Q[:4], expected, rtol=1e-10, atol=1e-6)


def test_tension_eq_17_with_l5(paper_model, random_states):
    names = paper_model.output_names
    for x in random_states:
        y = np.array(paper_model.outputs(x, 0.0, P)).ravel()
        expected = printed.tension(DEFAULT, x[:4], x[4:8], x[8], x[9])
        assert y[names.index("tension_N")] == pytest.approx(expected, rel=1e-10, abs=1e-6)


def test_misprint_5_sign_of_the_first_term_of_16():
    """d(5)/dω by finite differences matches (16) with the sign fixed, and not as printed."""
    p, x, h = DEFAULT, np.array([0.02, 0.03, -0.015, 1.0]), 1e-6
    numeric = (printed.stretch(p, x + [0, 0, 0, h], 0.0) - printed.stretch(p, x - [0, 0, 0, h], 0.0)) / (2 * h)
    length = np.sqrt(p.l6**2 + p.l4**2 + 2 * p.l4 * p.l6 * np.cos(x[3] + p.gamma6))
    first_term = p.m_b * p.gravity_m_s2 * p.l5 * length * np.cos(x[2] - p.gamma1 - p.gamma5 - p.gamma6) / (
        p.k_c * p.l6 * p.l4 * np.sin(x[3] + p.gamma6) ** 2)
    fixed = printed.stretch_gradient(p, x)[1]
    assert fixed == pytest.approx(numeric, rel=1e-7)
    assert abs(fixed + 2 * first_term - numeric) > 1e-3 * abs(numeric)  # the printed "+" is wrong
