"""Static equilibrium at the start of lowering: q0, y0, phi0 (and the cable pre-stretch Δl0).

In the paper's variant only the chassis rows can balance (the printed cable law leaves an
unbalanced moment on the span, which the docs report); in the consistent variant the span row
balances too, which fixes the constant pre-stretch Δl0.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import casadi as ca
import numpy as np

from .errors import EquilibriumError
from .model import N_FREE, N_STATE, PARAMETER_NAMES, STATE_INDEX, LoweringModel, parameter_vector
from .parameters import Parameters


@dataclass(frozen=True)
class StartState:
    """The solved start: state vector, parameter vector (with Δl0) and the static residual.

    Parameters
    ----------
    state : ndarray
        The state vector at rest at the start (`STATE_NAMES` order, SI units).
    parameter_vector : ndarray
        The model's numeric parameter vector (`PARAMETER_NAMES` order) with the pre-stretch Δl0 last.
    prestretch_m : float
        Constant cable pre-stretch Δl0 [m] (0 in the paper's variant).
    static_residual : ndarray
        Generalised static forces on (q, y, phi, omega) at the start [N, N·m]: the chassis rows balance;
        the span row is the paper's unbalanced moment in its variant.
    """

    state: np.ndarray
    parameter_vector: np.ndarray
    prestretch_m: float
    static_residual: np.ndarray  # generalised static forces on (q, y, phi, omega) at the start


#: Newton's start for the pre-stretch Δl0 [m] (the consistent cable's 4th unknown): the design bridge's is 0.068 m.
START_PRESTRETCH_GUESS_M = 0.05
#: Newton's tolerance on the scaled static residual [-] (O(1) rows: ~1e-13 of the span's moment is at rounding).
START_ABSTOL = 1e-13
#: The chassis rows' residual a start may keep, over the span's weight [-]: far above Newton's, far below a load.
CHASSIS_BALANCE = 1e-6


def start_state(model: LoweringModel, params: Parameters) -> StartState:
    """Solve the static equilibrium at omega0 with the drum at phi0 and everything at rest.

    Parameters
    ----------
    model : LoweringModel
        The model (its cable variant decides whether the span row fixes the pre-stretch).
    params : Parameters
        The bridge: omega0_rad and phi0 set the span and the drum.

    Returns
    -------
    StartState
        The start state, the parameter vector with Δl0 and the static residual.

    Raises
    ------
    EquilibriumError
        If Newton finds no equilibrium or the chassis rows do not balance.
    """
    solver = _start_solver(model)
    consistent = model.cable == "consistent"
    p_num = parameter_vector(params)
    guess = [0.0, 0.0, 0.0, START_PRESTRETCH_GUESS_M if consistent else 0.0]
    try:
        sol = np.array(solver(guess, p_num)).ravel()
    except RuntimeError as exc:
        raise EquilibriumError(f"no static equilibrium found at omega0 = {params.omega0_rad} rad: {exc}") from exc
    prestretch = float(sol[3]) if consistent else 0.0
    p_full = parameter_vector(params, prestretch)
    state = _rest(sol[0:3], params.omega0_rad, params.phi0)
    residual = np.array(model.static_force(np.r_[state[:N_FREE], params.phi0], p_full)).ravel()
    if np.max(np.abs(residual[:3])) > CHASSIS_BALANCE * params.m_b * params.gravity_m_s2:
        raise EquilibriumError(f"chassis rows did not balance: residual {residual[:3]} N")
    return StartState(state, p_full, prestretch, residual)


@lru_cache(maxsize=8)
def _start_solver(model: LoweringModel) -> ca.Function:
    """Newton on `start_residual`; p is the parameter vector. Built once per model (a simulator is built for every
    bridge of a sweep)."""
    return ca.rootfinder("start", "newton", start_residual(model),
                         {"abstol": START_ABSTOL, "show_eval_warnings": False})


def start_residual(model: LoweringModel) -> ca.Function:
    """The static start's residual, the equations `start_state` solves by Newton, scaled to O(1).

    The chassis rows by the span's weight, the span row (consistent cable: it fixes the pre-stretch, the 4th
    unknown) by the span's moment; the paper's cable has no 4th unknown (its row is z[3] itself).

    Parameters
    ----------
    model : LoweringModel
        The model.

    Returns
    -------
    casadi.Function
        (z, p) -> the 4 scaled rows; z = (q [m], y [m], phi [rad], pre-stretch [m]), p the parameter vector
        (its last entry, the pre-stretch, read by the paper's cable only).
    """
    z = ca.SX.sym("z", 4)
    p_sym = model.p_sym
    consistent = model.cable == "consistent"
    coords = ca.vertcat(z[0], z[1], z[2], _param(p_sym, "omega0_rad"), _param(p_sym, "phi0"))
    forces = model.static_force(coords, ca.vertcat(p_sym[:-1], z[3] if consistent else p_sym[-1]))
    weight = _param(p_sym, "m_b") * _param(p_sym, "gravity_m_s2")
    rows = ca.vertcat(forces[0:3] / weight, forces[3] / (weight * _param(p_sym, "l5")) if consistent else z[3])
    return ca.Function("g", [z, p_sym], [rows])


def end_state(model: LoweringModel, start: StartState) -> np.ndarray:
    """The state at rest with the span at the end condition: chassis settled, drum where the cable balances.

    Parameters
    ----------
    model : LoweringModel
        The model.
    start : StartState
        The solved start (its parameter vector and state are the guess).

    Returns
    -------
    ndarray
        The state vector at rest with the span's centroid line at the end angle.

    Raises
    ------
    EquilibriumError
        If no static rest state is found.
    """
    return _rest_state(model, start, lambda z, p: _param(p, "end_centroid_angle_rad") + _param(p, "gamma1")
                       + _param(p, "gamma5") - z[2])


def rest_state_at(model: LoweringModel, start: StartState, omega_rad: float) -> np.ndarray:
    """The state at rest with the span at omega_rad: chassis settled, drum where the cable balances.

    Parameters
    ----------
    model : LoweringModel
        The model.
    start : StartState
        The solved start (its parameter vector and state are the guess).
    omega_rad : float
        Span angle [rad].

    Returns
    -------
    ndarray
        The state vector at rest with the span at omega_rad.

    Raises
    ------
    EquilibriumError
        If no static rest state is found.
    """
    return _rest_state(model, start, lambda z, p: ca.SX(omega_rad))


def _rest_state(model: LoweringModel, start: StartState, span_angle) -> np.ndarray:
    """Static rest with span angle span_angle(z, p): unknowns z = (q, y, phi, drum angle)."""
    z = ca.SX.sym("z", 4)
    p = ca.SX.sym("p", start.parameter_vector.size)
    omega = span_angle(z, p)
    forces = model.static_force(ca.vertcat(z[0], z[1], z[2], omega, z[3]), p)
    weight = _param(p, "m_b") * _param(p, "gravity_m_s2")
    rows = ca.vertcat(forces[0:3] / weight, forces[3] / (weight * _param(p, "l5")))
    solver = ca.rootfinder("rest", "newton", ca.Function("g", [z, p], [rows]),
                           {"abstol": START_ABSTOL, "show_eval_warnings": False})
    guess = np.r_[start.state[0:3], start.state[STATE_INDEX["drum_angle_rad"]]]
    try:
        sol = np.array(solver(guess, start.parameter_vector)).ravel()
    except RuntimeError as exc:
        raise EquilibriumError(f"no static rest state found: {exc}") from exc
    return _rest(sol[0:3], float(ca.Function("omega", [z, p], [omega])(sol, start.parameter_vector)), sol[3])


def _rest(chassis: np.ndarray, omega_rad: float, drum_angle_rad: float) -> np.ndarray:
    """The state at rest with the chassis at (q, y, phi), the span at omega_rad and the drum at drum_angle_rad."""
    state = np.zeros(N_STATE)
    state[[STATE_INDEX[n] for n in ("q_m", "y_m", "phi_rad")]] = chassis
    state[STATE_INDEX["omega_rad"]] = omega_rad
    state[STATE_INDEX["drum_angle_rad"]] = drum_angle_rad
    return state


def _param(p_sym: ca.SX, name: str) -> ca.SX:
    """The named entry of the symbolic parameter vector."""
    return p_sym[PARAMETER_NAMES.index(name)]
