"""Wind on the span: a flat plate in quasi-steady cross flow, entering the model as a generalised force.

The span is a plate of length `span_length_m` and width `span_width_m` along its centroid line from
the hinge F. At each point the wind (horizontal in the world) has a component U across the plate,
which takes ½ ρ c_f b U |U| per metre along its normal (the cross-flow principle, Hoerner,
"Fluid-Dynamic Drag", 1965, ch. 3). The plate's own normal speed ṙ_n enters quasi-steadily,
linearised about the wind (Davenport's buffeting theory, 1962): ½ ρ c_f b (U |U| − 2 |U| ṙ_n), so the
wind also damps the span. Without wind the load is exactly zero: the still-air drag of the span's own
motion (~1 N, 4e-5 s of lowering time) is left out, so the windless model is the paper's. The
generalised force is the virtual work Σ_j w_j J_jᵀ f_j over Gauss-Legendre points along the span
(exact for the span at rest, where the load is uniform). The chassis's own wind load is left out:
~3 kN on its ~10 m² front at 20 m/s, a few tenths of a per cent of the support loads (docs/site.md).
"""
from __future__ import annotations

from types import SimpleNamespace

import casadi as ca

__all__ = ["WIND_SMOOTHING_M_S", "span_wind_force", "wind_direction"]

#: |U| is smoothed as sqrt(U² + ε²) − ε so that IPOPT's Hessian stays continuous where U changes sign
#: (the span parallel to the wind) and the load is exactly 0 without wind; the load changes by < ½ ρ c_f b L ε U.
WIND_SMOOTHING_M_S = 0.05


def wind_direction(p: SimpleNamespace) -> ca.SX:
    """Unit vector of a wind blowing towards the gap, world-horizontal, in the vehicle's (x, z) frame on the slope."""
    return ca.vertcat(ca.cos(p.slope_rad), -ca.sin(p.slope_rad))


def span_wind_force(p: SimpleNamespace, coords: ca.SX, rates: ca.SX, hinge: ca.SX, theta: ca.SX,
                    wind_speed_m_s: ca.SX) -> ca.SX:
    """The wind's generalised force on coords (its component on the span angle is the moment about F).

    The point at s along the span is r = F + s e(θ), e = (cos θ, sin θ), n = (−sin θ, cos θ); its normal speed is
    n·Ḟ + s θ̇ and the wind across the plate U = v d·n is the same all along it, so the load per metre is linear in
    s, c (U|U| − 2|U| (n·Ḟ + s θ̇)) with c = ½ ρ c_f b, and its virtual work integrates in closed form:
    Q = (∂F/∂Q)ᵀ n ∫ load ds + (∂θ/∂Q) ∫ s load ds (∂e/∂Q = n ∂θ/∂Q).

    Parameters
    ----------
    p : SimpleNamespace
        The symbolic parameters (`dynamics.model.symbolic_parameters`).
    coords, rates : casadi.SX
        The generalised coordinates and their rates.
    hinge : casadi.SX
        Position of the hinge F (x, z) in the vehicle frame [m], an expression in coords.
    theta : casadi.SX
        Angle of the span's centroid line to the vehicle's x axis [rad], an expression in coords.
    wind_speed_m_s : casadi.SX
        The along-wind speed [m/s], + towards the gap.

    Returns
    -------
    casadi.SX
        The generalised force, one entry per coordinate [N or N·m].
    """
    normal = ca.vertcat(-ca.sin(theta), ca.cos(theta))
    across = wind_speed_m_s * ca.dot(wind_direction(p), normal)
    magnitude = ca.sqrt(across**2 + WIND_SMOOTHING_M_S**2) - WIND_SMOOTHING_M_S  # smooth |U|, 0 at U = 0
    c = 0.5 * p.air_density_kg_m3 * p.span_force_coefficient * p.span_width_m
    hinge_jacobian = ca.jacobian(hinge, coords)
    theta_gradient = ca.gradient(theta, coords)
    load_at_hinge = c * (across * magnitude - 2.0 * magnitude * ca.dot(normal, ca.mtimes(hinge_jacobian, rates)))
    load_slope = -2.0 * c * magnitude * ca.dot(theta_gradient, rates)  # d(load)/ds [N/m²]
    L = p.span_length_m
    force = load_at_hinge * L + load_slope * L**2 / 2  # ∫ load ds
    moment = load_at_hinge * L**2 / 2 + load_slope * L**3 / 3  # ∫ s load ds
    return ca.mtimes(hinge_jacobian.T, normal) * force + theta_gradient * moment
