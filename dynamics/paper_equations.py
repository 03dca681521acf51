"""Independent numpy transcription of the paper's printed equations (5), (10)-(17): the reference the tests
check the derived CasADi model against, and scipy's side of the simulation benchmark. Deliberately a second,
hand-copied implementation of the physics (not used by the toolkit itself): it must not share code with
dynamics.model, or it would check nothing.

Entries are copied from the printed matrices, not derived. Misprint fixes, and only these:
(13) k11 = k_fs + k_ft (printed k_fl); (12) c43 uses ω (printed ψ); (16) the first term of
(Δl)'_ω has sign minus; (17) uses l5 (printed l3). (7) is garbled in print, so the stretch rate
is (Δl)'_φ φ̇ + (Δl)'_ω ω̇ − R_t ϕ̇ with the gradient of (16).
"""
from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import OptimizeResult, fsolve

from .parameters import Parameters

Vector = Sequence[float] | np.ndarray


def _cable_length(p: Parameters, omega: float) -> float:
    """L of (6) at span angle omega (L0 at omega0_rad)."""
    return math.sqrt(p.l6**2 + p.l4**2 + 2.0 * p.l4 * p.l6 * math.cos(omega + p.gamma6))  # (6)


def mass_matrix(p: Parameters, qv: Vector) -> np.ndarray:
    """M of (11) at qv = [q, y, phi, omega]."""
    _, _, phi, omega = qv
    m11 = p.m1  # (11)
    m12 = m21 = 0.0  # (11)
    m13 = m31 = 0.0  # (11)
    m14 = m41 = 0.0  # (11)
    m22 = p.m2 + p.m3 + p.m_b  # (11)
    m24 = m42 = p.m_b * p.l5 * math.cos(phi + omega - p.gamma1 - p.gamma5)  # (11)
    m23 = p.m3 * p.l2 * math.cos(phi + p.gamma2) + p.m_b * (
        p.l1 * math.cos(phi - p.gamma1) + p.l5 * math.cos(phi + omega - p.gamma1 - p.gamma5))  # (11)
    m32 = m23  # (11)
    m33 = p.J2 + p.J3 + p.m3 * p.l2**2 + p.m_b * (
        p.l1**2 + p.l5**2 + 2.0 * p.l1 * p.l5 * math.cos(omega - p.gamma5))  # (11)
    m34 = m43 = p.m_b * (p.l5**2 + p.l1 * p.l5 * math.cos(omega - p.gamma5))  # (11)
    m44 = p.J_b + p.m_b * p.l5**2  # (11)
    return np.array([[m11, m12, m13, m14],
                     [m21, m22, m23, m24],
                     [m31, m32, m33, m34],
                     [m41, m42, m43, m44]])


def damping_matrix(p: Parameters, qv: Vector, qv_dot: Vector) -> np.ndarray:
    """C of (12), velocity terms included, at qv and qv_dot."""
    _, _, phi, omega = qv
    _, _, phid, omegad = qv_dot
    c11 = p.b_fs + p.b_ft  # (12)
    c12 = c21 = -p.b_fs  # (12)
    c13 = c31 = p.b_fs * p.f  # (12)
    c14 = c41 = 0.0  # (12)
    c22 = p.b_fs + p.b_ro  # (12)
    c24 = -p.m_b * p.l5 * math.sin(phi + omega - p.gamma1 - p.gamma5) * (2.0 * phid + omegad)  # (12)
    c23 = p.b_ro * p.e - p.b_fs * p.f - (
        p.m3 * p.l2 * math.sin(phi + p.gamma2)
        + p.m_b * (p.l1 * math.sin(phi - p.gamma1) + p.l5 * math.sin(phi + omega - p.gamma1 - p.gamma5))
    ) * phid  # (12)
    c32 = p.b_ro * p.e - p.b_fs * p.f  # (12)
    c33 = p.b_fs * p.f**2 + p.b_ro * p.e**2  # (12)
    c34 = -p.m_b * p.l1 * p.l5 * math.sin(omega - p.gamma5) * (2.0 * phid + omegad)  # (12)
    c42 = 0.0  # (12)
    c43 = p.m_b * p.l1 * p.l5 * math.sin(omega - p.gamma5) * phid  # (12), printed ψ read as ω
    c44 = 0.0  # (12)
    return np.array([[c11, c12, c13, c14],
                     [c21, c22, c23, c24],
                     [c31, c32, c33, c34],
                     [c41, c42, c43, c44]])


def stiffness_matrix(p: Parameters) -> np.ndarray:
    """K of (13)."""
    k11 = p.k_fs + p.k_ft  # (13), printed k_fl read as k_ft
    k12 = k21 = -p.k_fs  # (13)
    k13 = k31 = p.k_fs * p.f  # (13)
    k14 = k41 = 0.0  # (13)
    k22 = p.k_fs + p.k_ro  # (13)
    k23 = k32 = -p.k_fs * p.f + p.k_ro * p.e  # (13)
    k24 = k42 = 0.0  # (13)
    k33 = p.k_fs * p.f**2 + p.k_ro * p.e**2  # (13)
    k34 = k43 = 0.0  # (13)
    k44 = 0.0  # (13)
    return np.array([[k11, k12, k13, k14],
                     [k21, k22, k23, k24],
                     [k31, k32, k33, k34],
                     [k41, k42, k43, k44]])


def gravity_vector(p: Parameters, qv: Vector) -> np.ndarray:
    """G of (14) at qv."""
    _, _, phi, omega = qv
    g = p.gravity_m_s2
    g1 = p.m1 * g  # (14)
    g2 = (p.m2 + p.m3 + p.m_b) * g  # (14)
    g4 = p.m_b * g * p.l5 * math.cos(phi + omega - p.gamma1 - p.gamma5)  # (14)
    g3 = p.m3 * g * p.l2 * math.cos(phi + p.gamma2) + p.m_b * g * (
        p.l1 * math.cos(phi - p.gamma1) + p.l5 * math.cos(phi + omega - p.gamma1 - p.gamma5))  # (14)
    return np.array([g1, g2, g3, g4])


def stretch(p: Parameters, qv: Vector, drum_angle: float) -> float:
    """Δl of (5), static stretch term included."""
    _, _, phi, omega = qv
    L = _cable_length(p, omega)  # (6)
    L0 = _cable_length(p, p.omega0_rad)  # (6)
    return L * (1.0 + p.m_b * p.gravity_m_s2 * p.l5 * math.cos(phi + omega - p.gamma1 - p.gamma5)
                / (p.k_c * p.l6 * p.l4 * math.sin(omega + p.gamma6))) - p.R_t * drum_angle + p.R_t * p.phi0 - L0  # (5)


def stretch_gradient(p: Parameters, qv: Vector) -> np.ndarray:
    """[(Δl)'_φ, (Δl)'_ω] of (16)."""
    _, _, phi, omega = qv
    L = _cable_length(p, omega)  # (6)
    w = p.m_b * p.gravity_m_s2 * p.l5
    d_phi = -w * L * math.sin(phi + omega - p.gamma1 - p.gamma5) / (
        p.k_c * p.l6 * p.l4 * math.sin(omega + p.gamma6))  # (16)
    d_omega = -w * L * math.cos(phi - p.gamma1 - p.gamma5 - p.gamma6) / (
        p.k_c * p.l6 * p.l4 * math.sin(omega + p.gamma6) ** 2) + (
        -p.l4 * p.l6 * math.sin(omega + p.gamma6) / L) * (
        1.0 + w * math.cos(phi + omega - p.gamma1 - p.gamma5) / (
            p.k_c * p.l6 * p.l4 * math.sin(omega + p.gamma6)))  # (16), first term sign fixed to minus
    return np.array([d_phi, d_omega])


def stretch_rate(p: Parameters, qv: Vector, qv_dot: Vector, drum_speed: float) -> float:
    """Δl̇ = (Δl)'_φ φ̇ + (Δl)'_ω ω̇ − R_t ϕ̇, the time derivative of (5) that (7) garbles."""
    d_phi, d_omega = stretch_gradient(p, qv)
    return float(d_phi * qv_dot[2] + d_omega * qv_dot[3] - p.R_t * drum_speed)


def generalized_cable_force(p: Parameters, qv: Vector, qv_dot: Vector, drum_angle: float,
                            drum_speed: float) -> np.ndarray:
    """Q of (15): [0, 0, Q3, Q4]."""
    dl = stretch(p, qv, drum_angle)
    dl_rate = stretch_rate(p, qv, qv_dot, drum_speed)
    d_phi, d_omega = stretch_gradient(p, qv)
    q3 = -p.k_c * dl * d_phi - p.b_c * dl_rate * d_phi  # (15)
    q4 = -p.k_c * dl * d_omega - p.b_c * dl_rate * d_omega  # (15)
    return np.array([0.0, 0.0, q3, q4])


def tension(p: Parameters, qv: Vector, qv_dot: Vector, drum_angle: float, drum_speed: float) -> float:
    """F_d of (17), with l5 for the printed l3 and drum angle measured from phi0."""
    _, _, phi, omega = qv
    L = _cable_length(p, omega)  # (6)
    L0 = _cable_length(p, p.omega0_rad)  # (6)
    return (p.m_b * p.gravity_m_s2 * p.l5 * L * math.cos(phi + omega - p.gamma1 - p.gamma5)
            / (p.l6 * p.l4 * math.sin(omega + p.gamma6))
            + p.k_c * (L - L0 - p.R_t * (drum_angle - p.phi0))
            + p.b_c * stretch_rate(p, qv, qv_dot, drum_speed))  # (17)


def make_rhs(p: Parameters, drum_speed: float) -> Callable[[float, np.ndarray], np.ndarray]:
    """f(t, x) of (10) for solve_ivp at a constant drum speed; x = [q, y, phi, omega, rates, drum_angle]."""
    K = stiffness_matrix(p)

    def f(t: float, x: np.ndarray) -> np.ndarray:
        xs = x.tolist()
        qv, qd = xs[0:4], xs[4:8]
        force = (generalized_cable_force(p, qv, qd, xs[8], drum_speed)
                 - damping_matrix(p, qv, qd) @ qd - K @ qv - gravity_vector(p, qv))
        qdd = np.linalg.solve(mass_matrix(p, qv), force)  # (10)
        return np.concatenate((x[4:8], qdd, (drum_speed,)))

    return f


def rhs(t: float, x: np.ndarray, p: Parameters, drum_speed: float) -> np.ndarray:
    """dx/dt of (10) at a constant drum speed (use make_rhs in loops)."""
    return make_rhs(p, drum_speed)(t, np.asarray(x, dtype=float))


def static_equilibrium(p: Parameters) -> tuple[float, float, float]:
    """(q0, y0, phi0) from rows 1-3 of K q + G = Q at rest, ω = omega0_rad, drum angle phi0."""
    K = stiffness_matrix(p)
    weight = p.m_b * p.gravity_m_s2
    scale = np.array([weight, weight, weight * p.l5])
    rest = [0.0, 0.0, 0.0, 0.0]

    def residual(z: np.ndarray) -> np.ndarray:
        qv = [z[0], z[1], z[2], p.omega0_rad]
        r = K @ qv + gravity_vector(p, qv) - generalized_cable_force(p, qv, rest, p.phi0, 0.0)
        return r[:3] / scale

    z, _, _, msg = fsolve(residual, np.zeros(3), xtol=1e-13, full_output=True)
    if np.max(np.abs(residual(z))) > 1e-10:
        raise RuntimeError(f"static equilibrium not found: {msg}")
    return float(z[0]), float(z[1]), float(z[2])


def simulate_constant_speed(p: Parameters, drum_speed_rad_s: float, t_end_s: float, rtol: float = 1e-8,
                            atol: float = 1e-10, method: str = "LSODA") -> OptimizeResult:
    """solve_ivp from the static equilibrium; stops when the span centroid line is horizontal."""
    q0, y0, phi_0 = static_equilibrium(p)
    x0 = np.array([q0, y0, phi_0, p.omega0_rad, 0.0, 0.0, 0.0, 0.0, p.phi0])

    def centroid_horizontal(t: float, x: np.ndarray) -> float:
        return x[2] + x[3] - p.gamma1 - p.gamma5

    centroid_horizontal.terminal = True
    centroid_horizontal.direction = -1
    return solve_ivp(make_rhs(p, drum_speed_rad_s), (0.0, t_end_s), x0, method=method, rtol=rtol,
                     atol=atol, events=centroid_horizontal)
