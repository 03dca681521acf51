"""Gain-scheduled tension-feedback damping on the drum speed, designed on the linear models.

The law pays out a little more when the cable tension rises above its static value (from the measured
angles) and less when it falls: δϕ̇_cmd = k(ω) · s/(s + ω_w) · (T − T_static). With the load pin at the drum and the drum as actuator it is
collocated force feedback (a dashpot in series with the cable), which damps the span/cable mode without
destabilising the rest. At each scheduling point the gain k maximises the closed-loop damping ratio
of the span/cable mode through the actuator's lag; the washout ω_w removes the static tension.
"""
from __future__ import annotations

from dataclasses import dataclass

import control
import numpy as np
from scipy.optimize import minimize_scalar

from .actuators import Actuator
from .linearise import Linearizer, OperatingPoint

WASHOUT_FRACTION = 0.1 # washout corner as a fraction of the open-loop span/cable frequency
SCHEDULE_TOP_RAD = 1.4  # design points up to here; above, near dead centre, the gain is held (see docs)
TENSION_OUTPUT = 3  # the dynamic tension
REJECTED = 1e30  # the cost of an unstable or under-margined gain (finite: the line search multiplies it)
MIN_PHASE_MARGIN_DEG = 60.0  # robustness to the ±20 % parameter cases and the sampled implementation


@dataclass(frozen=True)
class DesignPoint:
    """One scheduling point: the gain, and what the linear model says the loop does with it."""

    omega_rad: float
    gain_rad_s_per_N: float
    washout_rad_s: float
    open_loop_span: dict  # the span/cable mode without control
    closed_loop_span: dict  # ... and with it
    closed_loop_poles: np.ndarray
    gain_margin: float
    phase_margin_deg: float
    crossover_hz: float
    loop: control.TransferFunction  # L = -P·G_a·K, negative-feedback form for margins and Bode


def controller(gain: float, washout_rad_s: float) -> control.TransferFunction:
    """K(s) = k s / (s + ω_w): dynamic tension [N] -> drum speed correction [rad/s]."""
    return control.tf([gain, 0.0], [1.0, washout_rad_s])


def plant(point: OperatingPoint, actuator: Actuator) -> control.StateSpace:
    """Drum speed command -> dynamic cable tension through the actuator (the loop's plant)."""
    tension = point.system[TENSION_OUTPUT, 0]
    return control.series(control.ss(actuator.transfer_function()), tension)


def closed_loop(point: OperatingPoint, actuator: Actuator, gain: float, washout_rad_s: float) -> control.StateSpace:
    """The loop closed with u = +K y (pay out when the tension rises)."""
    return control.feedback(plant(point, actuator), controller(gain, washout_rad_s), sign=+1)


def span_mode(linearizer: Linearizer, point: OperatingPoint, system: control.StateSpace) -> dict:
    """The span/cable mode of a (closed-loop) system whose first 9 states are the plant's."""
    return linearizer.mode_of(point, system.A, "span/cable")


def design_point(linearizer: Linearizer, omega_rad: float, drum_speed_rad_s: float, actuator: Actuator
                 ) -> DesignPoint:
    """The gain that minimises the tension transient of a drum-speed step (∫ δT² dt through the actuator),
    kept to a phase margin of at least MIN_PHASE_MARGIN_DEG; and what the linear loop does with it."""
    point = linearizer.at(omega_rad, drum_speed_rad_s)
    open_span = linearizer.mode_of(point, point.system.A, "span/cable")
    washout = WASHOUT_FRACTION * 2 * np.pi * open_span["frequency_hz"]
    reference = 1.0 / (linearizer.simulator.params.k_c * linearizer.simulator.params.R_t)  # [rad/s per N·s]
    horizon = np.linspace(0.0, max(8.0 / open_span["frequency_hz"], 4.0), 1000)

    def cost(log_gain: float) -> float:
        gain = reference * 10**log_gain
        cl = closed_loop(point, actuator, gain, washout)
        if not is_stable(cl):
            return REJECTED
        _, pm, _, _ = control.margin(-control.tf(plant(point, actuator)) * controller(gain, washout))
        if np.isfinite(pm) and pm < MIN_PHASE_MARGIN_DEG:
            return REJECTED
        response = control.forced_response(cl, horizon, np.ones_like(horizon)).outputs
        transient = response - response[-1]
        return float(np.trapezoid(transient**2, horizon))

    grid = np.arange(-3.0, 3.01, 0.5)  # the cost is not unimodal: grid first, then refine
    start = grid[int(np.argmin([cost(g) for g in grid]))]
    best = minimize_scalar(cost, bounds=(start - 0.5, start + 0.5), method="bounded", options={"xatol": 1e-3})
    gain = reference * 10**best.x
    cl = closed_loop(point, actuator, gain, washout)
    loop = -control.tf(plant(point, actuator)) * controller(gain, washout)
    gm, pm, wg, wp = control.margin(loop)
    return DesignPoint(omega_rad, gain, washout, open_span, span_mode(linearizer, point, _plant_first(cl)),
                       cl.poles(), float(gm), float(pm), float(wp / (2 * np.pi)), loop)


def is_stable(system: control.StateSpace, tolerance: float = 1e-9) -> bool:
    """No pole in the right half plane (the drum-angle integrator's pole at 0 is allowed)."""
    return bool(np.max(np.real(system.poles())) < tolerance)


def _plant_first(system: control.StateSpace) -> control.StateSpace:
    """The closed loop with the plant's 9 states first (control.feedback puts the actuator state first)."""
    n = system.A.shape[0]
    order = list(range(1, 10)) + [0] + list(range(10, n))
    T = np.eye(n)[order]
    return control.ss(T @ system.A @ T.T, T @ system.B, system.C @ T.T, system.D)


@dataclass(frozen=True)
class GainSchedule:
    """Gains and washouts at scheduling span angles, interpolated (gain in log scale) in between."""

    omega_rad: np.ndarray  # increasing
    gain_rad_s_per_N: np.ndarray
    washout_rad_s: np.ndarray

    def at(self, omega_rad: float) -> tuple[float, float]:
        w = float(np.clip(omega_rad, self.omega_rad[0], self.omega_rad[-1]))
        gain = float(np.exp(np.interp(w, self.omega_rad, np.log(self.gain_rad_s_per_N))))
        return gain, float(np.interp(w, self.omega_rad, self.washout_rad_s))


def design_schedule(linearizer: Linearizer, drum_speed_rad_s: float, actuator: Actuator,
                    omegas_rad: np.ndarray | None = None) -> tuple[GainSchedule, list[DesignPoint]]:
    """Design points along the path (default: 7 from the end angle to SCHEDULE_TOP_RAD) and the schedule."""
    if omegas_rad is None:
        omegas_rad = np.linspace(0.19, SCHEDULE_TOP_RAD, 7)
    points = [design_point(linearizer, w, drum_speed_rad_s, actuator) for w in np.sort(omegas_rad)]
    schedule = GainSchedule(np.array([p.omega_rad for p in points]), np.array([p.gain_rad_s_per_N for p in points]),
                            np.array([p.washout_rad_s for p in points]))
    return schedule, points
