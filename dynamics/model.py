"""The 4-DOF span-lowering model posed in CasADi, derived from the paper's energies (2)-(5).

Coordinates (q, y, phi, omega) move freely; the drum angle (drum) is prescribed through its
acceleration, the model's input. The cable enters as the generalised force -T dΔl/dQ of its
tension T, which for the bilateral cable is exactly what Lagrange's equations give from
½ k_c Δl² and ½ b_c Δl̇² (a test derives it that way too).

State x = [q, y, phi, omega, qd, yd, phid, omegad, drum_angle, drum_speed] (read it by name:
`state(x, "drum_speed_rad_s")`); input u = drum acceleration [rad/s²]; parameters p = Parameters as a
vector plus the cable pre-stretch Δl0. A `ModelVariant` chooses the cable law and whether the cable
can push; `DEFAULT_VARIANT` (consistent, unilateral) is the model ocp/ optimises and every API's default.
"""
from __future__ import annotations

from dataclasses import dataclass, fields
from functools import lru_cache
from types import SimpleNamespace
from typing import Literal

import casadi as ca
import numpy as np

from .errors import ModelError
from .aerodynamics import span_wind_force
from .lagrange import lagrange_terms
from .parameters import Parameters

CableLaw = Literal["paper", "consistent"]
CABLE_LAWS: tuple[str, ...] = ("paper", "consistent")
PARAMETER_NAMES: tuple[str, ...] = tuple(f.name for f in fields(Parameters))
STATE_NAMES: tuple[str, ...] = (
    "q_m", "y_m", "phi_rad", "omega_rad",
    "q_rate_m_s", "y_rate_m_s", "phi_rate_rad_s", "omega_rate_rad_s",
    "drum_angle_rad", "drum_speed_rad_s",
)
STATE_INDEX: dict[str, int] = {name: i for i, name in enumerate(STATE_NAMES)}
N_FREE = 4  # q, y, phi, omega
N_STATE = len(STATE_NAMES)


def state(x, name: str):
    """The named entry of a state vector x (numpy or CasADi), or column of an (n, 10) array of states.

    Parameters
    ----------
    x : ndarray or casadi.SX or casadi.MX
        A state vector (`STATE_NAMES` order), or an (n, 10) numpy array of states.
    name : str
        A name of `STATE_NAMES`, e.g. ``"drum_speed_rad_s"``.

    Returns
    -------
    float or ndarray or casadi expression
        The entry (SI units, as its name says); a column for an (n, 10) array.
    """
    i = STATE_INDEX[name]
    return x[:, i] if isinstance(x, np.ndarray) and x.ndim == 2 else x[i]


@dataclass(frozen=True)
class ModelVariant:
    """Which model: the cable law and whether the cable is unilateral.

    Parameters
    ----------
    cable : {"consistent", "paper"}
        The cable law: ``"paper"``, eq. (5) as printed; ``"consistent"``, a constant pre-stretch from the
        static start.
    unilateral : bool
        The cable carries no compression (a real rope goes slack); False: linear (bilateral), as the paper.

    Raises
    ------
    ModelError
        If cable is not a known law or unilateral not a bool.
    """

    cable: CableLaw = "consistent"
    unilateral: bool = True

    def __post_init__(self) -> None:
        if self.cable not in CABLE_LAWS:
            raise ModelError(f"cable: must be one of {CABLE_LAWS}, got {self.cable!r}")
        if not isinstance(self.unilateral, (bool, np.bool_)):
            raise ModelError(f"unilateral: must be true or false, got {self.unilateral!r}")
        object.__setattr__(self, "unilateral", bool(self.unilateral))

    def as_dict(self) -> dict:
        """The variant in the form schedules and summaries store.

        Returns
        -------
        dict
            ``{"cable": ..., "unilateral": ...}``.
        """
        return {"cable": self.cable, "unilateral": self.unilateral}

    @classmethod
    def from_dict(cls, data: dict) -> "ModelVariant":
        """The variant of `as_dict`'s form; unknown keys or values raise ModelError.

        Parameters
        ----------
        data : dict
            ``{"cable": ..., "unilateral": ...}`` (either key may be missing: its default).

        Returns
        -------
        ModelVariant
            The variant.
        """
        if not isinstance(data, dict) or set(data) - {"cable", "unilateral"}:
            raise ModelError(f"model: expected {{'cable': ..., 'unilateral': ...}}, got {data!r}")
        return cls(**data)

    def __str__(self) -> str:
        return f"{self.cable} cable, {'unilateral' if self.unilateral else 'bilateral'}"


#: The model ocp/ optimises and every study but the paper's survey uses: consistent, unilateral.
DEFAULT_VARIANT = ModelVariant()
#: The paper's model: eq. (5) as printed, linear (bilateral) cable.
PAPER_VARIANT = ModelVariant("paper", unilateral=False)


def parameter_vector(params: Parameters, prestretch_m: float = 0.0) -> np.ndarray:
    """Numeric parameter vector in the order the CasADi functions take it (Δl0 last).

    Parameters
    ----------
    params : Parameters
        The bridge.
    prestretch_m : float
        Constant cable pre-stretch Δl0 [m] (`StartState.prestretch_m`; 0 for the paper's cable).

    Returns
    -------
    ndarray
        The `PARAMETER_NAMES` values [SI] followed by prestretch_m.
    """
    return np.array([getattr(params, name) for name in PARAMETER_NAMES] + [prestretch_m], dtype=float)


@dataclass(frozen=True)
class Energies:
    """Symbolic energies and cable kinematics of one model variant (coordinates Q = q, y, phi, omega, drum)."""

    coords: ca.SX
    rates: ca.SX
    kinetic: ca.SX
    potential_without_cable: ca.SX
    dissipation_without_cable: ca.SX
    cable_stretch: ca.SX
    cable_length: ca.SX
    cable_lever_arm: ca.SX
    centroid_angle: ca.SX
    hinge: ca.SX  # position (x towards the gap, z up) of the span hinge F in the vehicle frame


def energies(p: SimpleNamespace, cable: CableLaw) -> Energies:
    """T, Π and Φ of eqs. (2)-(4) with the cable stretch Δl of eq. (5) or its consistent form."""
    if cable not in CABLE_LAWS:
        raise ModelError(f"cable: must be one of {CABLE_LAWS}, got {cable!r}")
    coords = ca.SX.sym("Q", N_FREE + 1)
    rates = ca.SX.sym("Qd", N_FREE + 1)
    q, y, phi, omega, drum = (coords[i] for i in range(5))
    qd, yd, phid, omegad, drumd = (rates[i] for i in range(5))
    g = p.gravity_m_s2
    theta = phi + omega - p.gamma1 - p.gamma5  # span centroid line angle to the horizontal

    kinetic = (
        0.5 * p.m1 * qd**2 + 0.5 * p.m2 * yd**2 + 0.5 * (p.J2 + p.J3) * phid**2
        + 0.5 * p.J_b * omegad**2 + 0.5 * p.drum_inertia_kg_m2 * drumd**2
        + 0.5 * p.m3 * (p.l2**2 * phid**2 + yd**2 + 2 * p.l2 * ca.cos(phi + p.gamma2) * phid * yd)
        + 0.5 * p.m_b * (
            p.l1**2 * phid**2 + yd**2 + p.l5**2 * (phid + omegad) ** 2
            + 2 * p.l1 * p.l5 * ca.cos(omega - p.gamma5) * (phid + omegad) * phid
            + 2 * p.l1 * ca.cos(phi - p.gamma1) * phid * yd
            + 2 * p.l5 * ca.cos(theta) * (phid + omegad) * yd
        )
    )
    # heights z and forward positions x (towards the gap) in the vehicle frame; on a slope gravity has a
    # component along x too (g sin α), and its height component is g cos α
    g_z, g_x = g * ca.cos(p.slope_rad), g * ca.sin(p.slope_rad)
    hinge = ca.vertcat(p.l1 * ca.cos(phi - p.gamma1), y + p.l1 * ca.sin(phi - p.gamma1))
    gravity = (
        p.m1 * g_z * q + p.m2 * g_z * y + p.m3 * g_z * (y + p.l2 * ca.sin(phi + p.gamma2))
        + p.m_b * g_z * (hinge[1] + p.l5 * ca.sin(theta))
        + p.m3 * g_x * p.l2 * ca.cos(phi + p.gamma2) + p.m_b * g_x * (hinge[0] + p.l5 * ca.cos(theta))
    )  # the constant heights H1, H2 and positions of G1, G2 drop out of the equations
    supports = ground_supports(p)
    springs = (0.5 * p.k_fs * (y - q - p.f * phi) ** 2 + 0.5 * supports.k_ft * q**2
               + 0.5 * supports.k_ro * (y + p.e * phi) ** 2)
    dampers = (0.5 * p.b_fs * (yd - qd - p.f * phid) ** 2 + 0.5 * supports.b_ft * qd**2
               + 0.5 * supports.b_ro * (yd + p.e * phid) ** 2)

    beta = omega + p.gamma6
    length = _cable_length(p, beta)
    length0 = _cable_length(p, p.omega0_rad + p.gamma6)
    lever_arm = p.l4 * p.l6 * ca.sin(beta) / length  # cable's lever arm about the hinge F
    payout = p.R_t * (drum - p.phi0)
    if cable == "paper":  # eq. (5): static stretch as a function of the current state (gravity on the slope)
        static_factor = p.m_b * g * p.l5 * ca.cos(theta + p.slope_rad) / (p.k_c * p.l6 * p.l4 * ca.sin(beta))
        stretch = length * (1 + static_factor) - payout - length0
    else:  # constant pre-stretch Δl0 from the static equilibrium at the start
        stretch = length - length0 - payout + p.prestretch_m
    return Energies(coords, rates, kinetic, gravity + springs, dampers, stretch, length, lever_arm, theta, hinge)


def ground_supports(p: SimpleNamespace) -> SimpleNamespace:
    """The front tyres and rear outriggers on the ground: stiffness k / (1 + k c) and damping b / (1 + k c)²,
    each in series with the ground compliance c under it (rigid ground: c = 0, the paper's k and b exactly).

    The damping is the series pair's low-frequency limit (exact while ω b c ≪ 1 + k c; docs/site.md)."""
    tyre = 1 + p.k_ft * p.tyre_ground_compliance_m_N
    outrigger = 1 + p.k_ro * p.outrigger_ground_compliance_m_N
    return SimpleNamespace(k_ft=p.k_ft / tyre, b_ft=p.b_ft / tyre**2, k_ro=p.k_ro / outrigger,
                           b_ro=p.b_ro / outrigger**2)


def _cable_length(p: SimpleNamespace, beta: ca.SX) -> ca.SX:
    """Cable length HN, eq. (6)."""
    return ca.sqrt(p.l6**2 + p.l4**2 + 2 * p.l4 * p.l6 * ca.cos(beta))


def symbolic_parameters() -> tuple[ca.SX, SimpleNamespace]:
    """A symbolic parameter vector and a namespace of its named entries."""
    vec = ca.SX.sym("p", len(PARAMETER_NAMES) + 1)
    names = PARAMETER_NAMES + ("prestretch_m",)
    return vec, SimpleNamespace(**{name: vec[i] for i, name in enumerate(names)})


def smooth_positive(value: ca.SX, width: ca.SX) -> ca.SX:
    """Smooth max(0, value): 0.5 (v + sqrt(v² + w²)); exact away from |v| ≲ w."""
    return 0.5 * (value + ca.sqrt(value**2 + width**2))


class LoweringModel:
    """One variant of the model as CasADi functions of (x, u, p): the ODE, the outputs, the end function.

    Its attributes: `ode` (x, u, p -> xdot), `outputs` (by `output_names`), `end_function` (the span's
    centroid line above its end angle [rad]), `static_force` (generalised static forces at rest),
    `cable_force`; x the state, u the drum acceleration [rad/s²], p `parameter_vector`'s vector.

    Parameters
    ----------
    variant : ModelVariant
        The cable law and whether the cable is unilateral.
    """

    def __init__(self, variant: ModelVariant = DEFAULT_VARIANT) -> None:
        self.variant = variant
        unilateral = variant.unilateral
        p_vec, p = symbolic_parameters()
        self._p = p
        en = energies(p, variant.cable)
        terms = lagrange_terms(en.kinetic, en.potential_without_cable, en.dissipation_without_cable, en.coords, en.rates)
        self.terms = terms
        self.energies = en
        x = ca.SX.sym("x", N_STATE)
        self.x_sym = x
        u = ca.SX.sym("u")  # drum acceleration
        coords = ca.vertcat(x[0:4], x[8])
        rates = ca.vertcat(x[4:8], x[9])
        self._coords_of_state = (coords, rates)
        subs = self._to_state

        stretch_gradient = ca.gradient(en.cable_stretch, en.coords)
        stretch_rate = ca.dot(stretch_gradient, en.rates)
        tension_linear = p.k_c * en.cable_stretch + p.b_c * stretch_rate
        tension = smooth_positive(tension_linear, p.slack_smoothing_N) if unilateral else tension_linear
        cable_force = -tension * stretch_gradient
        # M qdd = Q - h - dV/dq - dD/dqd, the drum row solved for the torque the drive must apply.
        wind_force = span_wind_force(p, en.coords, en.rates, en.hinge, en.centroid_angle, p.wind_speed_m_s)
        residual = (cable_force + wind_force - terms.velocity_terms - terms.potential_gradient
                    - terms.dissipation_gradient)
        M = terms.mass_matrix
        free = slice(0, N_FREE)
        accel = ca.solve(M[free, free], residual[free] - M[free, N_FREE] * u)
        drum_torque = ca.mtimes(M[N_FREE, free], accel) + M[N_FREE, N_FREE] * u - residual[N_FREE]

        q, y, phi = coords[0], coords[1], coords[2]
        qd, yd, phid = rates[0], rates[1], rates[2]
        # the tension that holds the span at rest at this angle: gravity on the slope and the wind on a still span
        wind_at_rest = span_wind_force(p, en.coords, ca.DM.zeros(N_FREE + 1), en.hinge, en.centroid_angle,
                                       p.wind_speed_m_s)[3]
        static_tension = (p.m_b * p.gravity_m_s2 * p.l5 * ca.cos(en.centroid_angle + p.slope_rad)
                          - wind_at_rest) / en.cable_lever_arm
        supports = ground_supports(p)
        xdot = ca.vertcat(x[4:8], subs(accel), x[9], u)
        self.ode = ca.Function("ode", [x, u, p_vec], [xdot], ["x", "u", "p"], ["xdot"])
        outputs = {
            "tension_N": tension,
            "tension_linear_N": tension_linear,
            "static_tension_N": static_tension,
            "cable_stretch_m": en.cable_stretch,
            "cable_length_m": en.cable_length,
            "cable_lever_arm_m": en.cable_lever_arm,
            "centroid_angle_rad": en.centroid_angle,
            "front_tyre_force_N": -(supports.k_ft * q + supports.b_ft * qd),
            "suspension_force_N": -(p.k_fs * (y - q - p.f * phi) + p.b_fs * (yd - qd - p.f * phid)),
            "outrigger_force_N": -(supports.k_ro * (y + p.e * phi) + supports.b_ro * (yd + p.e * phid)),
            "drum_torque_Nm": drum_torque,
            "span_acceleration_rad_s2": accel[3],
            "span_wind_moment_Nm": wind_force[3],
            "wind_power_W": ca.dot(wind_force, en.rates),
        }
        self.output_names = tuple(outputs)
        self.outputs = ca.Function(
            "outputs", [x, u, p_vec], [subs(ca.vertcat(*outputs.values()))], ["x", "u", "p"], ["y"]
        )
        self.end_function = ca.Function("end", [x, p_vec], [subs(en.centroid_angle) - p.end_centroid_angle_rad])
        # static generalised forces on (q, y, phi, omega) at rest, drum at rest
        at_rest = ca.substitute(residual[free], en.rates, ca.DM.zeros(N_FREE + 1))
        self.static_force = ca.Function("static_force", [en.coords, p_vec], [at_rest])
        self.cable_force = ca.Function("cable_force", [x, p_vec], [subs(cable_force)])
        self.p_sym = p_vec
        self.u_sym = u
        self.xdot_expr = xdot

    @property
    def parameters(self) -> SimpleNamespace:
        """The entries of p_sym by name (Parameters fields and prestretch_m)."""
        return self._p

    @property
    def cable(self) -> str:
        """The cable law of the variant: "paper" or "consistent"."""
        return self.variant.cable

    @property
    def unilateral(self) -> bool:
        """Whether the cable carries no compression (goes slack)."""
        return self.variant.unilateral

    def output_expressions(self, x, u, p) -> dict:
        """The outputs at (x, u, p) by name: symbols, or numbers (a row each when x has several columns).

        Parameters
        ----------
        x : casadi.SX or casadi.DM or ndarray
            State(s), one per column (`STATE_NAMES` order).
        u : casadi.SX or casadi.DM or float or ndarray
            Drum acceleration(s) [rad/s²].
        p : casadi.SX or casadi.DM or ndarray
            Parameter vector (`parameter_vector`).

        Returns
        -------
        dict
            {output name: value}, the names (`output_names`) with their SI units.
        """
        y = self.outputs(x, u, p)
        return {name: y[i, :] for i, name in enumerate(self.output_names)}

    def _to_state(self, expr: ca.SX) -> ca.SX:
        """Rewrite an expression in (Q, Qd) as one in the state x."""
        en = self.energies
        coords, rates = self._coords_of_state
        return ca.substitute([expr], [en.coords, en.rates], [coords, rates])[0]

    def energy_function(self) -> ca.Function:
        """Total mechanical energy T + Π (cable included, bilateral form) of state x.

        Returns
        -------
        casadi.Function
            (x, p) -> energy [J].
        """
        en = self.energies
        total = en.kinetic + en.potential_without_cable + 0.5 * self._p.k_c * en.cable_stretch**2
        return ca.Function("energy", [self.x_sym, self.p_sym], [self._to_state(total)])


@lru_cache(maxsize=8)
def model_for(variant: ModelVariant) -> LoweringModel:
    """The model of a variant, derived once per process.

    Parameters
    ----------
    variant : ModelVariant
        The model variant.

    Returns
    -------
    LoweringModel
        The variant's model (cached: the same object on every call).
    """
    return LoweringModel(variant)
