"""The Lagrange helper on known systems, and the cable force it gives from the cable's energies."""
import casadi as ca
import numpy as np

from dynamics.lagrange import lagrange_terms
from dynamics.model import LoweringModel, parameter_vector
from dynamics.model import ModelVariant
from dynamics.parameters import DEFAULT


def test_pendulum_on_a_cart():
    """Cart position q[0], pendulum angle a = q[1] (from the downward vertical): textbook equations."""
    M, m, l, g = 3.0, 2.0, 0.7, 9.81
    q, qd = ca.SX.sym("q", 2), ca.SX.sym("qd", 2)
    a = q[1]
    kinetic = 0.5 * (M + m) * qd[0] ** 2 + m * l * ca.cos(a) * qd[0] * qd[1] + 0.5 * m * l**2 * qd[1] ** 2
    potential = -m * g * l * ca.cos(a)
    terms = lagrange_terms(kinetic, potential, 0.5 * 0.1 * qd[0] ** 2, q, qd)
    f = ca.Function("f", [q, qd], [terms.mass_matrix, terms.velocity_terms + terms.potential_gradient
                                   + terms.dissipation_gradient])
    qv, qdv = np.array([0.3, 0.4]), np.array([1.1, -0.7])
    mass, rest = (np.array(v) for v in f(qv, qdv))
    np.testing.assert_allclose(mass, [[M + m, m * l * np.cos(0.4)], [m * l * np.cos(0.4), m * l**2]])
    np.testing.assert_allclose(rest.ravel(), [-m * l * np.sin(0.4) * qdv[1] ** 2 + 0.1 * qdv[0],
                                              m * g * l * np.sin(0.4)])


def test_cable_force_equals_lagrange_of_the_cable_energies(random_states):
    """The model's -T dΔl/dQ is what Lagrange gives from ½ k_c Δl² (in Π) and ½ b_c Δl̇² (in Φ)."""
    for cable in ("paper", "consistent"):
        model = LoweringModel(ModelVariant(cable, unilateral=False))
        en, p = model.energies, model.p_sym
        k_c, b_c = p[_index("k_c")], p[_index("b_c")]
        stretch_rate = ca.dot(ca.gradient(en.cable_stretch, en.coords), en.rates)
        terms = lagrange_terms(ca.SX(0), 0.5 * k_c * en.cable_stretch**2, 0.5 * b_c * stretch_rate**2,
                               en.coords, en.rates)
        lagrange = ca.Function("Q", [en.coords, en.rates, p], [-terms.potential_gradient - terms.dissipation_gradient])
        pv = parameter_vector(DEFAULT, 0.06)
        for x in random_states:
            expected = np.array(lagrange(np.r_[x[0:4], x[8]], np.r_[x[4:8], x[9]], pv)).ravel()
            np.testing.assert_allclose(np.array(model.cable_force(x, pv)).ravel(), expected, rtol=1e-10, atol=1e-6)


def _index(name):
    from dynamics.model import PARAMETER_NAMES

    return PARAMETER_NAMES.index(name)
