"""Lagrange's equations of the second kind from CasADi energy expressions.

For T(q, qd), V(q) and a Rayleigh function D(q, qd) the equations are
M(q) qdd + h(q, qd) + dV/dq + dD/dqd = Q, with M = d²T/dqd² and
h = (d/dq (dT/dqd)) qd - dT/dq (the velocity terms: Coriolis and centrifugal).
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca


@dataclass(frozen=True)
class LagrangeTerms:
    """The pieces of M qdd + velocity + potential_gradient + dissipation_gradient = Q."""

    mass_matrix: ca.SX
    velocity_terms: ca.SX
    potential_gradient: ca.SX
    dissipation_gradient: ca.SX


def lagrange_terms(kinetic: ca.SX, potential: ca.SX, dissipation: ca.SX, q: ca.SX, qd: ca.SX) -> LagrangeTerms:
    """Derive the terms of Lagrange's equations for coordinates q with velocities qd."""
    momentum = ca.gradient(kinetic, qd)
    mass_matrix = ca.jacobian(momentum, qd)
    velocity_terms = ca.mtimes(ca.jacobian(momentum, q), qd) - ca.gradient(kinetic, q)
    return LagrangeTerms(
        mass_matrix=ca.simplify(mass_matrix),
        velocity_terms=velocity_terms,
        potential_gradient=ca.gradient(potential, q),
        dissipation_gradient=ca.gradient(dissipation, qd),
    )
