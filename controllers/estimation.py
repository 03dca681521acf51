"""An extended Kalman filter on the CasADi model: the bridge's state and the parameters that matter most for
the landing and the tension, from the automation's instruments.

The filter's state is the model's 10 states and three parameter factors, each 1 on the design bridge: the
cable stiffness k_c, the span's mass (m_b and J_b together, as the sensitivity study varies them) and the
cable's pre-tension k_c·Δl0 (the model's start equilibrium fixes the pre-stretch Δl0 from k_c and m_b; on
another bridge it is as unknown as they are). The pre-tension rather than the pre-stretch, because the
tension is linear in (k_c, k_c·Δl0) and bilinear in (k_c, Δl0): with the pre-stretch the filter came out
6-11 % low in k_c and overconfident (NEES 30-360 against 3). The factors are random walks. The prediction is RK4 on the model with the drum
acceleration the drive was given, over the controller's tick; the measurements are the span inclinometer
(centroid line), the chassis inclinometer, the drum encoder and the load pin. Jacobians are CasADi's.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import casadi as ca
import numpy as np

from dynamics.model import N_STATE, PARAMETER_NAMES, STATE_INDEX, ModelVariant
from dynamics.simulate import model_for

from .errors import DesignError

__all__ = ["ESTIMATED", "MEASURED", "ExtendedKalmanFilter"]

#: The parameter factors the filter estimates, after the 10 states (the pre-tension is k_c·Δl0).
ESTIMATED = ("k_c", "span_mass", "pretension")
#: What it measures, in order: the span inclinometer, the chassis inclinometer, the drum encoder, the load pin.
MEASURED = ("centroid_angle_rad", "phi_rad", "drum_angle_rad", "tension_N")
_SUBSTEPS = 2  # RK4 steps per tick


@lru_cache(maxsize=4)
def _functions(variant: ModelVariant, dt_s: float) -> tuple[ca.Function, ca.Function]:
    """(z, u, p) -> (z⁺, ∂z⁺/∂z) and (z, p) -> (y, ∂y/∂z), p the design bridge's parameter vector."""
    m = model_for(variant)
    z, u, p = ca.SX.sym("z", N_STATE + len(ESTIMATED)), ca.SX.sym("u"), ca.SX.sym("p", m.p_sym.shape[0])
    x, theta = z[:N_STATE], z[N_STATE:]
    scaled = [p[i] for i in range(p.shape[0])]
    for name, factor in (("k_c", theta[0]), ("m_b", theta[1]), ("J_b", theta[1])):
        index = PARAMETER_NAMES.index(name)
        scaled[index] = p[index] * factor
    scaled[-1] = p[-1] * theta[2] / theta[0]  # the pre-stretch (last entry) from the pre-tension k_c Δl0
    p_bridge = ca.vertcat(*scaled)
    h = dt_s / _SUBSTEPS

    def rate(state):
        return m.ode(state, u, p_bridge)

    step = x
    for _ in range(_SUBSTEPS):
        k1 = rate(step)
        k2 = rate(step + 0.5 * h * k1)
        k3 = rate(step + 0.5 * h * k2)
        k4 = rate(step + h * k3)
        step = step + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    z_next = ca.vertcat(step, theta)
    out = m.output_expressions(x, u, p_bridge)
    y = ca.vertcat(out["centroid_angle_rad"], x[STATE_INDEX["phi_rad"]], x[STATE_INDEX["drum_angle_rad"]],
                   out["tension_N"])
    predict = ca.Function("ekf_predict", [z, u, p], [z_next, ca.jacobian(z_next, z)])
    measure = ca.Function("ekf_measure", [z, p], [ca.substitute(y, u, 0.0), ca.substitute(ca.jacobian(y, z), u, 0.0)])
    return predict, measure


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
        Measurement noise covariance, (4, 4) (`MEASURED` order).
    dt_s : float
        The tick [s].
    """

    variant: ModelVariant
    design_parameters: np.ndarray
    x0: np.ndarray
    P0: np.ndarray
    Q: np.ndarray
    R: np.ndarray
    dt_s: float

    def __post_init__(self) -> None:
        n = N_STATE + len(ESTIMATED)
        for name, shape in (("P0", (n, n)), ("Q", (n, n)), ("R", (len(MEASURED),) * 2)):
            if np.shape(getattr(self, name)) != shape:
                raise DesignError(f"{name}: a {shape} covariance, got shape {np.shape(getattr(self, name))}")
        self.z = np.concatenate([np.asarray(self.x0, dtype=float), np.ones(len(ESTIMATED))])
        self.P = np.array(self.P0, dtype=float)
        self._predict, self._measure = _functions(self.variant, float(self.dt_s))

    @property
    def factors(self) -> dict[str, float]:
        """The estimated factors on the design bridge's k_c, span mass and pre-stretch."""
        return dict(zip(ESTIMATED, self.z[N_STATE:].tolist()))

    def step(self, drum_acceleration_rad_s2: float, y: np.ndarray) -> np.ndarray:
        """Predict over one tick with the drum acceleration the drive had, then update with the readings.

        Parameters
        ----------
        drum_acceleration_rad_s2 : float
            The drive's drum acceleration over the tick [rad/s²].
        y : ndarray
            The readings at the tick's end (`MEASURED` order); NaN where an instrument has no new sample.

        Returns
        -------
        ndarray
            The estimate z (10 states, then the factors).
        """
        z, F = self._predict(self.z, drum_acceleration_rad_s2, self.design_parameters)
        z, F = np.array(z).ravel(), np.array(F)
        P = F @ self.P @ F.T + self.Q
        fresh = ~np.isnan(y)
        if np.any(fresh):
            h, H = self._measure(z, self.design_parameters)
            h, H = np.array(h).ravel()[fresh], np.array(H)[fresh]
            S = H @ P @ H.T + self.R[np.ix_(fresh, fresh)]
            K = np.linalg.solve(S, H @ P).T
            z = z + K @ (y[fresh] - h)
            P = (np.eye(z.size) - K @ H) @ P
            P = 0.5 * (P + P.T)
        self.z, self.P = z, P
        return z
