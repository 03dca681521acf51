"""The named constraints of the lowering problem, as CasADi functions of (state, drum acceleration).

Each constraint is evaluated with the same function on the collocation points (inside IPOPT) and
on the re-simulated fine grid (verification), so the two can never disagree about what they check.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from dynamics.drive import RPM_TO_RAD_S
from dynamics.model import LoweringModel, state
from dynamics.parameters import Parameters
from dynamics.simulate import evaluate_rows

from .collocation import PathConstraint
from .limits import Limits

#: the constraints a problem can switch off (the path constraints and the terminal residual sway)
SWITCHABLE = ("tension", "slack", "overload", "braking", "residual_sway")
TENSION_SCALE_N = 1e5  # IPOPT sees tensions in units of 100 kN
#: The floor [rad²] of the squared sway amplitude under its square root: at rest (no offset, no rate) the root's
#: derivative is then 0, not 0/0 = NaN, which a solver's KKT system cannot take; an amplitude of 1e-15 rad, far
#: below every tolerance, and the same value and derivatives everywhere above it (IEEE 754 sqrt).
SWAY_SQUARED_FLOOR_RAD2 = 1e-30


@dataclass(frozen=True)
class ConstraintReport:
    """One constraint along a simulated trajectory: its worst value, bounds, least margin, relative violation.

    Parameters
    ----------
    name : str
        The constraint's name.
    worst_value : float
        The value where the margin is least, in unit.
    lower, upper : float
        The bounds, in unit (±inf: none).
    unit : str
        The constraint's unit.
    margin_min : float
        Least distance to the nearest bound along the trajectory, in unit (negative: violated).
    relative_violation : float
        Worst violation as a fraction of the bound it breaks (0: satisfied).
    """

    name: str
    worst_value: float
    lower: float
    upper: float
    unit: str
    margin_min: float
    relative_violation: float

    def as_dict(self) -> dict:
        """summary.json's form (the name is the key it is stored under).

        Returns
        -------
        dict
            The fields but name.
        """
        return {"worst_value": self.worst_value, "lower": self.lower, "upper": self.upper, "unit": self.unit,
                "margin_min": self.margin_min, "relative_violation": self.relative_violation}


@dataclass(frozen=True)
class NamedConstraint(PathConstraint):
    """A path constraint of the lowering that can report on a trajectory; description says what it protects.

    Parameters
    ----------
    name : str
        The constraint's name (a key of `SWITCHABLE` or "terminal").
    fn : casadi.Function
        (x, u, p) -> the constrained scalar, in unit.
    lower, upper : float
        Bounds on fn, in unit (±inf: none).
    scale : float
        Typical size of fn, in unit: IPOPT sees fn / scale.
    unit : str
        Unit of fn and its bounds.
    description : str
        What the constraint protects.
    """

    description: str = ""

    def values(self, trajectory) -> np.ndarray:
        """The constrained quantity along a simulated trajectory (at its own parameters).

        Parameters
        ----------
        trajectory : Trajectory
            A simulated run.

        Returns
        -------
        ndarray
            The value at each sample, in unit.
        """
        return evaluate_rows(self.fn, trajectory.states, trajectory.drum_acceleration_rad_s2,
                             trajectory.start.parameter_vector)[:, 0]

    def report(self, trajectory) -> ConstraintReport:
        """Worst value, bounds, least margin and relative violation along a simulated trajectory.

        Parameters
        ----------
        trajectory : Trajectory
            A simulated run.

        Returns
        -------
        ConstraintReport
            The constraint's report on it.
        """
        return self.report_of(self.values(trajectory))

    def report_of(self, values: np.ndarray) -> ConstraintReport:
        """Worst value, bounds, least margin and relative violation of the constrained quantity's values.

        Parameters
        ----------
        values : ndarray
            The values at a trajectory's samples (`values`), in unit.

        Returns
        -------
        ConstraintReport
            The constraint's report on them.
        """
        margins = self.margins(values)
        return ConstraintReport(self.name, float(values[np.argmin(margins)]), self.lower, self.upper, self.unit,
                                float(np.min(margins)), self.relative_violation(values))

    def margins(self, values: np.ndarray) -> np.ndarray:
        """Distance to the nearest bound, positive when satisfied.

        Parameters
        ----------
        values : ndarray
            Values of the constrained quantity, in unit.

        Returns
        -------
        ndarray
            The margins, in unit.
        """
        return np.minimum(values - self.lower, self.upper - values)

    def relative_violation(self, values: np.ndarray) -> float:
        """Worst violation as a fraction of the bound it breaks (0 when satisfied everywhere).

        Parameters
        ----------
        values : ndarray
            Values of the constrained quantity, in unit.

        Returns
        -------
        float
            The relative violation [-] (a bound near 0 is replaced by scale · 1e-3).
        """
        worst = 0.0
        for bound, excess in ((self.lower, self.lower - values), (self.upper, values - self.upper)):
            if math.isfinite(bound):
                worst = max(worst, float(np.max(excess, initial=0.0)) / max(abs(bound), self.scale * 1e-3))
        return worst


def largest_static_load_torque_Nm(model: LoweringModel, params: Parameters, p_vec: np.ndarray,
                                  start_state: np.ndarray, end_state: np.ndarray, samples: int = 200) -> float:
    """max over the path of T_static · R_t, the torque the drum brake must hold at rest."""
    path = np.linspace(start_state, end_state, samples)
    static = model.output_expressions(path.T, np.zeros((1, samples)), p_vec)["static_tension_N"]
    return float(np.max(np.array(static)) * params.R_t)


def brake_tension_limit_N(limits: Limits, static_load_torque_Nm: float, params: Parameters) -> float:
    """Cable tension equivalent of the brake's holding torque."""
    return limits.brake_factor * static_load_torque_Nm / params.R_t


def stop_tension(out: dict, P, x: ca.SX) -> ca.SX:
    """Peak tension of an instantaneous drum stop at state x: the span's kinetic energy goes into the cable.

    ΔT = v sqrt(k_c m_eff), v = R_t ϕ̇, m_eff = (J_b + m_b l5²) / lever².

    Parameters
    ----------
    out : dict
        The model's output expressions by name (`LoweringModel.output_expressions`).
    P : object
        The parameters by attribute (numbers, or CasADi symbols: `LoweringModel.parameters`).
    x : casadi.SX
        The state.

    Returns
    -------
    casadi.SX
        The peak tension [N].
    """
    effective_mass = (P.J_b + P.m_b * P.l5**2) / out["cable_lever_arm_m"] ** 2
    return out["tension_N"] + P.R_t * state(x, "drum_speed_rad_s") * ca.sqrt(P.k_c * effective_mass)


def sway_amplitude(out: dict, P, x: ca.SX) -> ca.SX:
    """Span-angle amplitude of the free span-cable oscillation left if the drum stops at state x.

    Mode about the hinge: offset δω = (T - T_static) / (k_c · lever), frequency ω_n = lever sqrt(k_c / J_F),
    J_F = J_b + m_b l5²; amplitude sqrt(δω² + (ω̇ / ω_n)²), its square floored (`SWAY_SQUARED_FLOOR_RAD2`).

    Parameters
    ----------
    out : dict
        The model's output expressions by name (`LoweringModel.output_expressions`).
    P : object
        The parameters by attribute (numbers, or CasADi symbols: `LoweringModel.parameters`).
    x : casadi.SX
        The state.

    Returns
    -------
    casadi.SX
        The sway amplitude [rad].
    """
    lever = out["cable_lever_arm_m"]
    offset = (out["tension_N"] - out["static_tension_N"]) / (P.k_c * lever)
    natural = lever * ca.sqrt(P.k_c / (P.J_b + P.m_b * P.l5**2))
    return ca.sqrt(ca.fmax(offset**2 + (state(x, "omega_rate_rad_s") / natural) ** 2, SWAY_SQUARED_FLOOR_RAD2))


def path_constraints(model: LoweringModel, limits: Limits, brake_tension_limit_N: float) -> dict[str, NamedConstraint]:
    """The path constraints by name (tension, slack, overload, braking) as functions of (x, u, p)."""
    x, u, p = model.x_sym, model.u_sym, model.p_sym
    out = model.output_expressions(x, u, p)
    tension, static = out["tension_N"], out["static_tension_N"]
    fn = lambda name, expr: ca.Function(name, [x, u, p], [expr])  # noqa: E731
    return {
        "tension": NamedConstraint("tension", fn("tension", tension), -math.inf, limits.tension_max_N,
                                   TENSION_SCALE_N, "N", "cable tension below the allowable"),
        "slack": NamedConstraint("slack", fn("slack", tension), limits.slack_threshold_N, math.inf,
                                 TENSION_SCALE_N, "N", "cable tension above the slack threshold (no snatch)"),
        "overload": NamedConstraint("overload", fn("overload", tension - static), -limits.overload_max_N,
                                    limits.overload_max_N, TENSION_SCALE_N, "N",
                                    "dynamic overload T - T_static within ± the limit (oscillation)"),
        "braking": NamedConstraint("braking", fn("braking", stop_tension(out, model.parameters, x)), -math.inf,
                                   brake_tension_limit_N, TENSION_SCALE_N, "N",
                                   "peak tension of an instantaneous drum stop below the brake's holding torque / R_t"),
    }


def residual_sway_rad(model: LoweringModel) -> ca.Function:
    """sway_amplitude as a function of (x, p), the drum held."""
    x, p = model.x_sym, model.p_sym
    return ca.Function("residual_sway", [x, p], [sway_amplitude(model.output_expressions(x, 0.0, p),
                                                                model.parameters, x)])


def drum_limits(limits: Limits, params: Parameters) -> tuple[float, float]:
    """(largest drum speed [rad/s], largest drum acceleration [rad/s²]) from the engine limits."""
    per_rpm = RPM_TO_RAD_S / params.transmission_ratio
    return limits.engine_rpm_max * per_rpm, limits.engine_rpm_rate_max * per_rpm
