"""Gain-scheduled tension-feedback damping on the drum speed, designed on the linear models.

The law pays out a little more when the cable tension rises above its static value (from the measured
angles) and less when it falls: δϕ̇_cmd = k(ω) · s/(s + ω_w) · (T − T_static). With the load pin at the
drum and the drum as actuator it is collocated force feedback (a dashpot in series with the cable), which
damps the span/cable mode without destabilising the rest. The washout ω_w (WASHOUT_FRACTION of the
span/cable frequency) removes what the static estimate misses.

At each scheduling point the gain k minimises the transient of the cable tension after a drum-speed step
through the actuator, ∫(T − T_final)² dt of the linear closed loop (the start-up is such a step), among
the gains that keep the loop stable with a phase margin of at least MIN_PHASE_MARGIN_DEG. The points run
from the end of the lowering (`lowest_design_angle_rad`) to SCHEDULE_TOP_BELOW_START_RAD below the start
angle; between them the gain is
interpolated in log scale, above the top it is held.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import control
import numpy as np
from scipy.optimize import minimize_scalar

from .actuators import Actuator
from .errors import DesignError, check_number
from .linearise import INPUT, LINEAR_STATES, Linearizer, Mode, OperatingPoint, design_path_rad

WASHOUT_FRACTION = 0.1  # washout corner as a fraction of the open-loop span/cable frequency
#: Design points up to this far below the start angle [rad] (1.4 rad on Table 1's bridge); above, near dead
#: centre, the linear step response does not settle, so the cost means nothing there and the gain is held
#: at the top point's value (docs/damping.md).
SCHEDULE_TOP_BELOW_START_RAD = 0.1
SCHEDULE_POINTS = 7  # design points from the lowest design angle to the top
FEEDBACK_SIGNAL = "dynamic_tension_N"  # the measured output the law feeds back
COMMAND = "drum_speed_command_rad_s"  # the loop's input: the drum speed commanded to the actuator
ACTUATOR_STATE = "actuator_drum_speed_rad_s"  # the actuator lag's state
WASHOUT_STATE = "washout"  # the controller's state
REJECTED = 1e30  # the cost of an unstable or under-margined gain (finite: the line search multiplies it)
MIN_PHASE_MARGIN_DEG = 60.0  # robustness to the ±20 % parameter cases and the sampled implementation
LOG_GAIN_GRID = np.arange(-3.0, 3.01, 0.5)  # log10 of the gain over 1/(k_c R_t): coarse search first
_STEP_SAMPLES = 1000  # samples of the step response over the cost's horizon
_STEP_PERIODS = 8.0  # the horizon: this many periods of the open-loop span/cable mode ...
_STEP_MIN_S = 4.0  # ... and at least this long [s]


@dataclass(frozen=True)
class DesignPoint:
    """One scheduling point: the gain, and what the linear model says the loop does with it.

    Parameters
    ----------
    omega_rad : float
        Span angle [rad].
    gain_rad_s_per_N : float
        Feedback gain k [rad/s per N].
    washout_rad_s : float
        Washout corner ω_w [rad/s].
    open_loop_span : Mode
        The span/cable mode without control.
    closed_loop_span : Mode
        The span/cable mode with the loop closed.
    closed_loop_poles : numpy.ndarray
        All poles of the closed loop [rad/s].
    gain_margin : float
        Gain margin of L [-] (inf when the phase never crosses −180°).
    phase_margin_deg : float
        Phase margin of L [°].
    crossover_hz : float
        Gain crossover frequency of L [Hz].
    loop : control.TransferFunction
        L = −P·G_a·K, the loop in negative-feedback form, for margins and Bode plots.
    """

    omega_rad: float
    gain_rad_s_per_N: float
    washout_rad_s: float
    open_loop_span: Mode
    closed_loop_span: Mode
    closed_loop_poles: np.ndarray
    gain_margin: float
    phase_margin_deg: float
    crossover_hz: float
    loop: control.TransferFunction

    def as_dict(self) -> dict:
        """The design's figures, the form summary.json stores (the poles and the loop left out).

        Returns
        -------
        dict
            omega_rad, gain_rad_s_per_N, washout_rad_s, gain_margin, phase_margin_deg, crossover_hz and
            the open- and closed-loop span modes as dicts.
        """
        return {"omega_rad": self.omega_rad, "gain_rad_s_per_N": self.gain_rad_s_per_N,
                "washout_rad_s": self.washout_rad_s, "gain_margin": self.gain_margin,
                "phase_margin_deg": self.phase_margin_deg, "crossover_hz": self.crossover_hz,
                "open_loop_span": self.open_loop_span.as_dict(), "closed_loop_span": self.closed_loop_span.as_dict()}


def controller(gain: float, washout_rad_s: float) -> control.TransferFunction:
    """The damping law K(s) = k s / (s + ω_w): dynamic tension [N] to drum-speed correction [rad/s].

    Parameters
    ----------
    gain : float
        k [rad/s per N].
    washout_rad_s : float
        ω_w [rad/s], ≥ 0.

    Returns
    -------
    control.TransferFunction
        K(s).
    """
    check_number("washout_rad_s", "rad/s", washout_rad_s, 0.0, math.inf, high_open=True)
    return control.tf([gain, 0.0], [1.0, washout_rad_s])


def plant(point: OperatingPoint, actuator: Actuator) -> control.StateSpace:
    """The loop's plant: commanded drum speed to dynamic cable tension, through the actuator.

    Parameters
    ----------
    point : OperatingPoint
        The linear model.
    actuator : Actuator
        The drive's lag.

    Returns
    -------
    control.StateSpace
        Input COMMAND [rad/s], output FEEDBACK_SIGNAL [N], states ACTUATOR_STATE then LINEAR_STATES.
    """
    tension = point.system[FEEDBACK_SIGNAL, INPUT]
    # control.series(G_a, P) = P·G_a stacks G_a's states before P's
    series = control.series(control.ss(actuator.transfer_function()), tension)
    return _named(series, (ACTUATOR_STATE, *LINEAR_STATES))


def damped_loop(point: OperatingPoint, actuator: Actuator, gain: float, washout_rad_s: float) -> control.StateSpace:
    """The loop closed with u = +K y (pay out when the tension rises).

    Parameters
    ----------
    point : OperatingPoint
        The linear model.
    actuator : Actuator
        The drive's lag.
    gain : float
        k [rad/s per N].
    washout_rad_s : float
        ω_w [rad/s].

    Returns
    -------
    control.StateSpace
        Input COMMAND (a disturbance of the command) [rad/s], output FEEDBACK_SIGNAL [N]; states the
        plant's (ACTUATOR_STATE, LINEAR_STATES) then WASHOUT_STATE.
    """
    loop_plant = plant(point, actuator)
    # control.feedback stacks the plant's states before the controller's
    system = control.feedback(loop_plant, controller(gain, washout_rad_s), sign=+1)
    return _named(system, (*loop_plant.state_labels, WASHOUT_STATE))


def loop_transfer(point: OperatingPoint, actuator: Actuator, gain: float, washout_rad_s: float
                  ) -> control.TransferFunction:
    """The loop L = −P·G_a·K in negative-feedback form, for margins and Bode plots.

    Parameters
    ----------
    point : OperatingPoint
        The linear model.
    actuator : Actuator
        The drive's lag.
    gain : float
        k [rad/s per N].
    washout_rad_s : float
        ω_w [rad/s].

    Returns
    -------
    control.TransferFunction
        L(s).
    """
    return -control.tf(plant(point, actuator)) * controller(gain, washout_rad_s)


def design_point(linearizer: Linearizer, omega_rad: float, drum_speed_rad_s: float, actuator: Actuator
                 ) -> DesignPoint:
    """The gain that minimises the tension transient of a drum-speed step, under a phase-margin floor.

    The cost is ∫(T − T_final)² dt of the closed loop's step response through the actuator; gains that
    leave the loop unstable or with a phase margin below MIN_PHASE_MARGIN_DEG are rejected. The cost is
    not unimodal: LOG_GAIN_GRID first, then a bounded line search around its best point.

    Parameters
    ----------
    linearizer : Linearizer
        The bridge's linear models.
    omega_rad : float
        Span angle [rad].
    drum_speed_rad_s : float
        Drum speed of the operating point [rad/s].
    actuator : Actuator
        The drive's lag.

    Returns
    -------
    DesignPoint
        The gain and what the linear loop does with it.
    """
    point = linearizer.at(omega_rad, drum_speed_rad_s)
    open_span = linearizer.mode_of(point, "span/cable")
    washout = WASHOUT_FRACTION * 2 * np.pi * open_span.frequency_hz
    params = linearizer.simulator.params
    reference = 1.0 / (params.k_c * params.R_t)  # [rad/s per N]: the gain that pays out the cable's stretch
    horizon = np.linspace(0.0, max(_STEP_PERIODS / open_span.frequency_hz, _STEP_MIN_S), _STEP_SAMPLES)

    def cost(log_gain: float) -> float:
        gain = reference * 10**log_gain
        cl = damped_loop(point, actuator, gain, washout)
        if not is_stable(cl):
            return REJECTED
        _, pm, _, _ = control.margin(loop_transfer(point, actuator, gain, washout))
        if np.isfinite(pm) and pm < MIN_PHASE_MARGIN_DEG:
            return REJECTED
        response = control.forced_response(cl, horizon, np.ones_like(horizon)).outputs
        transient = response - response[-1]
        return float(np.trapezoid(transient**2, horizon))

    start = LOG_GAIN_GRID[int(np.argmin([cost(g) for g in LOG_GAIN_GRID]))]
    best = minimize_scalar(cost, bounds=(start - 0.5, start + 0.5), method="bounded", options={"xatol": 1e-3})
    gain = reference * 10**best.x
    cl = damped_loop(point, actuator, gain, washout)
    loop = loop_transfer(point, actuator, gain, washout)
    gm, pm, _, wp = control.margin(loop)
    return DesignPoint(omega_rad, gain, washout, open_span, linearizer.mode_of(point, "span/cable", cl),
                       cl.poles(), float(gm), float(pm), float(wp / (2 * np.pi)), loop)


def is_stable(system: control.StateSpace, tolerance: float = 1e-9) -> bool:
    """Whether a system has no pole in the right half plane (the drum angle's pole at 0 is allowed).

    Parameters
    ----------
    system : control.StateSpace
        The system.
    tolerance : float, optional
        Largest real part [rad/s] still taken as on the imaginary axis.

    Returns
    -------
    bool
        True when every pole has a real part below the tolerance.
    """
    return bool(np.max(np.real(system.poles())) < tolerance)


def _named(system: control.StateSpace, states: tuple[str, ...]) -> control.StateSpace:
    """The system with its states named (python-control's interconnections number them x[i]) and its
    input and output named COMMAND and FEEDBACK_SIGNAL."""
    if len(states) != system.nstates:
        raise DesignError(f"states: {system.nstates} names needed, got {len(states)}: {states}")
    return control.ss(system.A, system.B, system.C, system.D, states=list(states), inputs=[COMMAND],
                      outputs=[FEEDBACK_SIGNAL])


@dataclass(frozen=True)
class GainSchedule:
    """Gains and washouts at scheduling span angles.

    Interpolated in between (the gain in log scale) and held outside.

    Parameters
    ----------
    omega_rad : numpy.ndarray
        Scheduling span angles [rad], strictly increasing.
    gain_rad_s_per_N : numpy.ndarray
        The gain at each [rad/s per N], > 0.
    washout_rad_s : numpy.ndarray
        The washout corner at each [rad/s], ≥ 0.
    """

    omega_rad: np.ndarray
    gain_rad_s_per_N: np.ndarray
    washout_rad_s: np.ndarray

    def __post_init__(self) -> None:
        w, k, ww = (np.asarray(a, dtype=float) for a in (self.omega_rad, self.gain_rad_s_per_N, self.washout_rad_s))
        if w.ndim != 1 or w.size == 0 or k.shape != w.shape or ww.shape != w.shape:
            raise DesignError(f"omega_rad, gain_rad_s_per_N, washout_rad_s: one value each per scheduling point, "
                              f"got shapes {w.shape}, {k.shape}, {ww.shape}")
        if not np.all(np.isfinite(w)) or np.any(np.diff(w) <= 0):
            raise DesignError(f"omega_rad [rad], allowed finite and strictly increasing: got {w}")
        if not np.all(k > 0) or not np.all(np.isfinite(k)):
            raise DesignError(f"gain_rad_s_per_N [rad/s per N], allowed (0, inf): got {k}")
        if not np.all(ww >= 0) or not np.all(np.isfinite(ww)):
            raise DesignError(f"washout_rad_s [rad/s], allowed [0, inf): got {ww}")

    def at(self, omega_rad: float) -> tuple[float, float]:
        """The gain and washout at a span angle.

        Parameters
        ----------
        omega_rad : float
            Span angle [rad].

        Returns
        -------
        tuple of float
            (gain [rad/s per N], washout corner [rad/s]).
        """
        w = float(np.clip(omega_rad, self.omega_rad[0], self.omega_rad[-1]))
        gain = float(np.exp(np.interp(w, self.omega_rad, np.log(self.gain_rad_s_per_N))))
        return gain, float(np.interp(w, self.omega_rad, self.washout_rad_s))


class ScheduleDesign(NamedTuple):
    """A gain schedule and the design points it interpolates (unpacks as `schedule, points = ...`).

    Parameters
    ----------
    schedule : GainSchedule
        The schedule through the points.
    points : list of DesignPoint
        The design points, by increasing span angle.
    """

    schedule: GainSchedule
    points: list[DesignPoint]


def schedule_angles_rad(linearizer: Linearizer) -> np.ndarray:
    """The default scheduling angles: SCHEDULE_POINTS from the lowest design angle to the top.

    The top is SCHEDULE_TOP_BELOW_START_RAD below the bridge's start angle omega0_rad.

    Parameters
    ----------
    linearizer : Linearizer
        The bridge's linear models (its end state gives the lowest angle).

    Returns
    -------
    numpy.ndarray
        Increasing span angles [rad].
    """
    top = linearizer.simulator.params.omega0_rad - SCHEDULE_TOP_BELOW_START_RAD
    return design_path_rad(linearizer.simulator, SCHEDULE_POINTS, top)


def design_schedule(linearizer: Linearizer, drum_speed_rad_s: float, actuator: Actuator,
                    omegas_rad: np.ndarray | None = None) -> ScheduleDesign:
    """Design points along the path and the schedule through them.

    Parameters
    ----------
    linearizer : Linearizer
        The bridge's linear models.
    drum_speed_rad_s : float
        Drum speed of the operating points [rad/s].
    actuator : Actuator
        The drive's lag.
    omegas_rad : numpy.ndarray, optional
        Scheduling span angles [rad] (default: `schedule_angles_rad`).

    Returns
    -------
    ScheduleDesign
        The schedule and its design points, by increasing angle.
    """
    if omegas_rad is None:
        omegas_rad = schedule_angles_rad(linearizer)
    points = [design_point(linearizer, w, drum_speed_rad_s, actuator) for w in np.sort(omegas_rad)]
    schedule = GainSchedule(np.array([p.omega_rad for p in points]), np.array([p.gain_rad_s_per_N for p in points]),
                            np.array([p.washout_rad_s for p in points]))
    return ScheduleDesign(schedule, points)
