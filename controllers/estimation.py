"""An extended Kalman filter on the CasADi model: the bridge's state and the parameters that matter most for
the landing and the tension, from the automation's instruments.

The filter's state is the model's 10 states and four parameter factors, each 1 on the design bridge: the
cable stiffness k_c, the span's mass (m_b and J_b together, as the sensitivity study varies them), the
cable's pre-tension k_c·Δl0 (the model's start equilibrium fixes the pre-stretch Δl0 from k_c and m_b; on
another bridge it is as unknown as they are) and the engine-to-drum transmission ratio. The pre-tension rather
than the pre-stretch, because the tension is linear in (k_c, k_c·Δl0) and bilinear in (k_c, Δl0): with the
pre-stretch the filter is biased in k_c and overconfident (docs/automation.md). The factors are
random walks. The prediction is RK4 on the model over the controller's tick, driven either by the drum
acceleration the drive had or, in the loop, by the command sent to the drive through the drive's model
(`Actuator.drum_acceleration_rad_s2` at the tick's start, held over the tick as the sampled plant holds it: on
the engine path the ratio turns the rpm into drum speed); the
measurements are the span inclinometer (centroid line), the chassis inclinometer, the drum encoder, the load pin
and the engine's tachometer (the engine rpm, the drum speed times the ratio). Jacobians are CasADi's.
"""
from __future__ import annotations

import hashlib
from dataclasses import dataclass
from functools import lru_cache

import casadi as ca
import numpy as np

from dynamics import compiled as compiled_code
from dynamics.drive import RPM_TO_RAD_S
from dynamics.model import N_STATE, PARAMETER_NAMES, STATE_INDEX, ModelVariant
from dynamics.simulate import model_for

from .actuators import Actuator
from .errors import DesignError, check_whole_number

__all__ = ["ESTIMATED", "INSTRUMENTS", "MEASURED", "STEP_OPTIMISATION", "ExtendedKalmanFilter", "bridge_parameters",
           "predictor", "step_function"]

#: The parameter factors the filter estimates, after the 10 states (the pre-tension is k_c·Δl0).
ESTIMATED = ("k_c", "span_mass", "pretension", "transmission_ratio")
#: What it measures, in order: the span inclinometer, the chassis inclinometer, the drum encoder, the load pin,
#: the engine's tachometer.
MEASURED = ("centroid_angle_rad", "phi_rad", "drum_angle_rad", "tension_N", "engine_rpm")
#: The instruments (`controllers.SENSORS`) that read them, in the same order.
INSTRUMENTS = ("span_inclinometer", "chassis_inclinometer", "drum_encoder", "load_pin", "engine_tachometer")
_SUBSTEPS = 2  # RK4 steps per tick
_STEPS: dict[str, ca.Function] = {}  # step_function's, by name
_CALLS: dict[tuple[str, bool | None], object] = {}  # their fast calls, by name and compiled-code choice
_RATIO = PARAMETER_NAMES.index("transmission_ratio")
#: The generated step's C optimisation level: its update is long straight-line code whose compile is mostly gcc's
#: register allocation, which -O1 cuts while the step runs about as fast as at -O3 (docs/real_time.md).
STEP_OPTIMISATION = "-O1"


def bridge_parameters(design_parameters, factors):
    """The model's parameter vector of the bridge the factors describe (numbers or CasADi symbols).

    Parameters
    ----------
    design_parameters : ndarray or casadi.SX
        The design bridge's vector (`StartState.parameter_vector`: the pre-stretch Δl0 last).
    factors : sequence
        The `ESTIMATED` factors on it.

    Returns
    -------
    ndarray or casadi.SX
        The bridge's vector: k_c, m_b and J_b, the ratio scaled, the pre-stretch from the pre-tension.
    """
    symbolic = isinstance(design_parameters, (ca.SX, ca.MX))
    scaled = [design_parameters[i] for i in range(design_parameters.shape[0])]
    for name, factor in (("k_c", factors[0]), ("m_b", factors[1]), ("J_b", factors[1]),
                         ("transmission_ratio", factors[3])):
        index = PARAMETER_NAMES.index(name)
        scaled[index] = design_parameters[index] * factor
    scaled[-1] = design_parameters[-1] * factors[2] / factors[0]  # the pre-stretch from the pre-tension k_c Δl0
    return ca.vertcat(*scaled) if symbolic else np.array(scaled, dtype=float)


def _rk4(rate, x, h: float, substeps: int):
    """x after substeps classical RK4 steps of h [s] on rate(x)."""
    for _ in range(substeps):
        k1 = rate(x)
        k2 = rate(x + 0.5 * h * k1)
        k3 = rate(x + 0.5 * h * k2)
        k4 = rate(x + h * k3)
        x = x + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


@lru_cache(maxsize=8)
def _functions(variant: ModelVariant, dt_s: float, drive: Actuator | None, symbols: type = ca.SX
               ) -> tuple[ca.Function, ca.Function]:
    """(z, u, p) -> (z⁺, ∂z⁺/∂z) and (z, p) -> (y, ∂y/∂z), p the design bridge's parameter vector; u the drum
    acceleration (drive None) or the drive's command.

    Of SX symbols, ∂z⁺/∂z is CasADi's AD of the inlined RK4 (what CasADi's interpreter evaluates fastest). Of MX,
    the same RK4 integrates the variational equations beside the state, each stage calling the model's rate and its
    Jacobians as functions: for an explicit Runge-Kutta method that is the derivative of its map exactly, and its
    generated C is the rate, its Jacobians and small dense products instead of one straight-line expansion.
    """
    m = model_for(variant)
    n_theta, n_p = len(ESTIMATED), m.p_sym.shape[0]
    s, a_sx, theta_sx, p_sx = ca.SX.sym("s", N_STATE), ca.SX.sym("a"), ca.SX.sym("theta", n_theta), ca.SX.sym("p", n_p)
    p_bridge = bridge_parameters(p_sx, [theta_sx[i] for i in range(n_theta)])
    rate_sx = m.ode(s, a_sx, p_bridge)
    rate = ca.Function("ekf_rate", [s, a_sx, theta_sx, p_sx], [rate_sx])
    z, u, p = symbols.sym("z", N_STATE + n_theta), symbols.sym("u"), symbols.sym("p", n_p)
    x, theta = z[:N_STATE], z[N_STATE:]
    ratio = bridge_parameters(p, [theta[i] for i in range(n_theta)])[_RATIO]
    # the drive's acceleration is the one of the tick's start, held over the tick (as the sampled plant holds it)
    a = u if drive is None else drive.drum_acceleration_rad_s2(u, x[STATE_INDEX["drum_speed_rad_s"]], ratio)
    h = dt_s / _SUBSTEPS
    if symbols is ca.SX:
        x_next = _rk4(lambda state: rate(state, a, theta, p), x, h, _SUBSTEPS)
        F = ca.jacobian(ca.vertcat(x_next, theta), z)
    else:
        n_z = N_STATE + n_theta
        w_sx, held_sx = ca.SX.sym("w", N_STATE * (1 + n_z)), ca.SX.sym("held", 1 + n_theta, n_z)
        rate_w = ca.substitute(rate_sx, s, w_sx[:N_STATE])
        S = ca.reshape(w_sx[N_STATE:], N_STATE, n_z)
        sensitivity = (ca.jacobian(rate_w, w_sx[:N_STATE]) @ S
                       + ca.jacobian(rate_w, ca.vertcat(a_sx, theta_sx)) @ held_sx)
        # w = [state; vec ∂state/∂z] -> its rate, held = [∂a/∂z; ∂θ/∂z]
        variational = ca.Function("ekf_variational", [w_sx, a_sx, theta_sx, p_sx, held_sx],
                                  [ca.vertcat(rate_w, ca.vec(sensitivity))])
        held = ca.vertcat(ca.jacobian(a, z), ca.horzcat(ca.MX(n_theta, N_STATE), ca.MX.eye(n_theta)))
        start = ca.vertcat(x, ca.vec(ca.horzcat(ca.MX.eye(N_STATE), ca.MX(N_STATE, n_theta))))
        w = _rk4(lambda state: variational(state, a, theta, p, held), start, h, _SUBSTEPS)
        x_next = w[:N_STATE]
        F = ca.vertcat(ca.reshape(w[N_STATE:], N_STATE, n_z), held[1:, :])
    z_next = ca.vertcat(x_next, theta)
    out = m.output_expressions(s, 0.0, p_bridge)
    y = ca.vertcat(out["centroid_angle_rad"], s[STATE_INDEX["phi_rad"]], s[STATE_INDEX["drum_angle_rad"]],
                   out["tension_N"], s[STATE_INDEX["drum_speed_rad_s"]] * p_bridge[_RATIO] / RPM_TO_RAD_S)
    z_sx = ca.vertcat(s, theta_sx)
    predict = ca.Function("ekf_predict", [z, u, p], [z_next, F])
    measure = ca.Function("ekf_measure", [z_sx, p_sx], [y, ca.jacobian(y, z_sx)])
    return predict, measure


def step_function(variant: ModelVariant, dt_s: float, drive: Actuator | None) -> ca.Function:
    """One whole filter step as one CasADi function (for C): (z, vec P, u, y, fresh, p, vec Q, vec R, delays_s) ->
    [z⁺; vec P⁺].

    The readings without a new sample are masked (fresh 0: their rows of H and their innovations are zero, their
    R a 1 on the diagonal), which is the Python step's selection of the fresh rows; vec is column-major. The
    filter's tuning (Q, R, the instruments' delays) is an input, so that every tuning runs the one compiled library.

    Parameters
    ----------
    variant : ModelVariant
        The model variant.
    dt_s : float
        The tick [s].
    drive : Actuator or None
        The drive whose command u is (None: u is the drum acceleration).

    Returns
    -------
    casadi.Function
        The step, named by a hash of the variant, tick and drive (its compiled library is cached under that name);
        built once per process for them (a filter on every run of a loop asks for it again).
    """
    key = repr((variant, float(dt_s), drive)).encode()
    name = "ekf_step_" + hashlib.sha1(key).hexdigest()[:12]
    if name not in _STEPS:
        _STEPS[name] = _step_function(name, variant, float(dt_s), drive)
    return _STEPS[name]


def _step_function(name: str, variant: ModelVariant, dt_s: float, drive: Actuator | None) -> ca.Function:
    """`step_function`'s CasADi function, built: the prediction (MX, `_functions`) and the update as one SX
    function (a few hundred dense products, faster as straight-line code than as MX's loops)."""
    predict, measure = _functions(variant, dt_s, drive, ca.MX)
    n, m = N_STATE + len(ESTIMATED), len(MEASURED)
    n_p = model_for(variant).p_sym.shape[0]
    z, vec_P, u = ca.SX.sym("z", n), ca.SX.sym("P", n * n), ca.SX.sym("u")
    y, fresh, p = ca.SX.sym("y", m), ca.SX.sym("fresh", m), ca.SX.sym("p", n_p)
    vec_Q, vec_R, delays_s = ca.SX.sym("Q", n * n), ca.SX.sym("R", m * m), ca.SX.sym("delays_s", m)
    z_pred, F = ca.SX.sym("z_pred", n), ca.SX.sym("F", n, n)
    P = F @ ca.reshape(vec_P, n, n) @ F.T + ca.reshape(vec_Q, n, n)
    h, H = measure(z_pred, p)
    h = h - delays_s * (H @ (z_pred - z)) / dt_s
    M = ca.diag(fresh)
    H = M @ H
    S = H @ P @ H.T + M @ ca.reshape(vec_R, m, m) @ M + ca.diag(1 - fresh)
    D = ca.diag(1.0 / ca.sqrt(ca.diag(S)))  # S equilibrated: the instruments' scales differ by 1e12
    K = (D @ ca.solve(D @ S @ D, D @ H @ P)).T
    z_next = z_pred + K @ (fresh * (y - h))
    P_next = (ca.DM.eye(n) - K @ H) @ P
    P_next = 0.5 * (P_next + P_next.T)
    inputs = [z, vec_P, u, y, fresh, p, vec_Q, vec_R, delays_s]
    update = ca.Function("ekf_update", [*inputs, z_pred, F], [ca.vertcat(z_next, ca.vec(P_next))])
    mx_inputs = [ca.MX.sym(f"i{k}", v.sparsity()) for k, v in enumerate(inputs)]
    predicted, jacobian = predict(mx_inputs[0], mx_inputs[2], mx_inputs[5])
    return ca.Function(name, mx_inputs, [update(*mx_inputs, predicted, ca.densify(jacobian))])


def _step_call(step: ca.Function, compiled: bool | None):
    """The step's fast call by `dynamics.compiled.function`'s choice (its C at `STEP_OPTIMISATION`), made once per
    process (a run's filter is new, its generated library the same: it is not generated and loaded again on every
    run)."""
    key = (step.name(), compiled)
    if key not in _CALLS:
        _CALLS[key] = compiled_code.function(step, compiled, STEP_OPTIMISATION)
    return _CALLS[key]


@lru_cache(maxsize=8)
def predictor(variant: ModelVariant, dt_s: float, steps: int) -> ca.Function:
    """(x, a, p) -> x after `steps` ticks of dt_s [s] with the drum accelerations a (1 × steps): the filter's RK4
    without its factors, for a prediction over a controller's latency.

    Parameters
    ----------
    variant : ModelVariant
        The model variant.
    dt_s : float
        The tick [s].
    steps : int
        Ticks.

    Returns
    -------
    casadi.Function
        The prediction; p the bridge's parameter vector (`bridge_parameters`).
    """
    steps = check_whole_number("steps", steps, 1, " of ticks")
    m = model_for(variant)
    x, a, p = ca.SX.sym("x", N_STATE), ca.SX.sym("a"), ca.SX.sym("p", m.p_sym.shape[0])
    tick = ca.Function("tick", [x, a, p], [_rk4(lambda s: m.ode(s, a, p), x, dt_s / _SUBSTEPS, _SUBSTEPS)])
    return tick.fold(steps)


@dataclass
class ExtendedKalmanFilter:
    """The filter on one run: `step` once a controller tick.

    Parameters
    ----------
    variant : ModelVariant
        The model variant.
    design_parameters : ndarray
        The design bridge's parameter vector (`StartState.parameter_vector`: Δl0 last); the factors scale it.
    x0 : ndarray
        The initial state estimate (the design bridge's start).
    P0 : ndarray
        Its covariance, (13, 13).
    Q : ndarray
        Process noise covariance per tick, (13, 13).
    R : ndarray
        Measurement noise covariance, (5, 5) (`MEASURED` order).
    dt_s : float
        The tick [s].
    drive : Actuator or None
        The drive whose command `step` takes (its model predicts the drum); None: `step` takes the drum
        acceleration.
    delays_s : ndarray or None
        Each instrument's delay [s] (`MEASURED` order): a reading is compared with the output that long ago,
        to first order (the output less delay × its rate over the tick); None: no delays.
    compiled : bool or None
        Step with the whole masked step as one function (`step_function`) by `dynamics.compiled.function`'s
        choice (True: generated C or SimulationError; None: C where a compiler is found, else CasADi's
        evaluation), instead of Python around CasADi's prediction and measurement (False).
    """

    variant: ModelVariant
    design_parameters: np.ndarray
    x0: np.ndarray
    P0: np.ndarray
    Q: np.ndarray
    R: np.ndarray
    dt_s: float
    drive: Actuator | None = None
    delays_s: np.ndarray | None = None
    compiled: bool | None = False

    def __post_init__(self) -> None:
        n = N_STATE + len(ESTIMATED)
        for name, shape in (("P0", (n, n)), ("Q", (n, n)), ("R", (len(MEASURED),) * 2)):
            if np.shape(getattr(self, name)) != shape:
                raise DesignError(f"{name}: a {shape} covariance, got shape {np.shape(getattr(self, name))}")
        self.delays = np.zeros(len(MEASURED)) if self.delays_s is None else np.asarray(self.delays_s, dtype=float)
        if self.delays.shape != (len(MEASURED),) or np.any(self.delays < 0) or np.any(self.delays > 1):
            raise DesignError(f"delays_s [s]: {len(MEASURED)} delays in [0, 1], got {self.delays_s!r}")
        self.z = np.concatenate([np.asarray(self.x0, dtype=float), np.ones(len(ESTIMATED))])
        self.P = np.array(self.P0, dtype=float)
        self._predict, self._measure = _functions(self.variant, float(self.dt_s), self.drive)
        self._native = None if self.compiled is False else _step_call(
            step_function(self.variant, float(self.dt_s), self.drive), self.compiled)

    @property
    def factors(self) -> dict[str, float]:
        """The estimated factors on the design bridge's k_c, span mass, pre-tension and transmission ratio."""
        return dict(zip(ESTIMATED, self.z[N_STATE:].tolist()))

    @property
    def parameter_vector(self) -> np.ndarray:
        """The model's parameter vector of the bridge as estimated (`bridge_parameters`)."""
        return bridge_parameters(np.asarray(self.design_parameters, dtype=float), self.z[N_STATE:])

    def step(self, u: float, y: np.ndarray) -> np.ndarray:
        """Predict over one tick, then update with the readings.

        Parameters
        ----------
        u : float
            With a drive, the command it was sent for the tick (engine rpm on the engine path, else the drum
            speed [rad/s]); without, the drum acceleration the drive had [rad/s²].
        y : ndarray
            The readings at the tick's end (`MEASURED` order); NaN where an instrument has no new sample.

        Returns
        -------
        ndarray
            The estimate z (10 states, then the factors).
        """
        if self._native is not None:
            fresh = ~np.isnan(y)
            n = self.z.size
            out = self._native(self.z, self.P.ravel(order="F"), u, np.where(fresh, y, 0.0), fresh.astype(float),
                               self.design_parameters, np.ravel(self.Q, order="F"), np.ravel(self.R, order="F"),
                               self.delays)
            self.z, self.P = out[:n], out[n:].reshape(n, n, order="F")
            return self.z
        z, F = self._predict(self.z, u, self.design_parameters)
        z, F = np.array(z).ravel(), np.array(F)
        P = F @ self.P @ F.T + self.Q
        fresh = ~np.isnan(y)
        if np.any(fresh):
            h, H = self._measure(z, self.design_parameters)
            h, H = np.array(h).ravel(), np.array(H)
            h = h - self.delays * (H @ (z - self.z)) / self.dt_s  # what the instruments saw delay_s ago
            h, H = h[fresh], H[fresh]
            S = H @ P @ H.T + self.R[np.ix_(fresh, fresh)]
            K = np.linalg.solve(S, H @ P).T
            z = z + K @ (y[fresh] - h)
            P = (np.eye(z.size) - K @ H) @ P
            P = 0.5 * (P + P.T)
        self.z, self.P = z, P
        return z
