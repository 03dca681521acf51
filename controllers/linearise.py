"""Frozen linear models of the lowering along its path, by CasADi's exact Jacobians, as control.StateSpace.

At a span angle ω the operating point is the static rest there (chassis settled, cable balancing the
span) with the drum paying out at a given speed. The StateSpace's signals carry names, so that it is
read by name (`system["dynamic_tension_N", "drum_speed_rad_s"]`), never by position: states q, y, φ, ω,
their rates and the drum angle (LINEAR_STATES); input the drum speed (a correction to the nominal);
outputs what an upgrade could measure (OUTPUTS). Modes are `Mode`s, named by what moves.

The design path runs from the end of the lowering (`lowest_design_angle_rad`) up to the start.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import casadi as ca
import control
import numpy as np

from dynamics.equilibrium import end_state, rest_state_at
from dynamics.model import DEFAULT_VARIANT, STATE_INDEX, STATE_NAMES, ModelVariant, state
from dynamics.parameters import Parameters
from dynamics.simulate import Simulator

from .errors import DesignError, DesignFailure, check_number

#: The linear model's input: the drum speed, which the drive sets [rad/s].
INPUT = "drum_speed_rad_s"
#: The linear model's states: every state but the drum speed (the input), in the model's order.
LINEAR_STATES: tuple[str, ...] = tuple(name for name in STATE_NAMES if name != INPUT)
#: The linear model's outputs: the hinge encoder [rad], its rate [rad/s], the cable load pin [N], and the
#: load pin less the static tension of the measured angles (encoder and a chassis inclinometer) [N]: the
#: dynamic tension the damping law feeds back.
OUTPUTS: tuple[str, ...] = ("span_angle_rad", "span_rate_rad_s", "tension_N", "dynamic_tension_N")
#: The coordinates a mode moves (the drum is driven), in the order of the model's mass matrix.
FREE_COORDINATES: tuple[str, ...] = ("q_m", "y_m", "phi_rad", "omega_rad")
_MASS_MATRIX_COORDINATES = FREE_COORDINATES + ("drum_angle_rad",)  # dynamics.model's generalised coordinates
#: A mode is named after the coordinate that holds most of its kinetic energy ...
MODE_OF_COORDINATE: dict[str, str] = {"q_m": "front axle", "y_m": "chassis heave", "phi_rad": "chassis pitch",
                                      "omega_rad": "span/cable"}
#: ... except a chassis mode whose strain energy sits mostly in the rear outrigger springs.
OUTRIGGER_MODE = "rear outrigger"
OUTRIGGER_SHARE = 0.5  # the outriggers' share of the spring energy above which a chassis mode is theirs
MODE_NAMES: tuple[str, ...] = (*MODE_OF_COORDINATE.values(), OUTRIGGER_MODE)
#: The lowest design angle is the end state's span angle rounded down to this many decimals (0.01 rad): a
#: round figure for the tables, at or below the end so that the design path covers the whole lowering
#: (0.19 rad for the default bridge, whose end state has ω = 0.1925 rad).
END_ANGLE_DECIMALS = 2
_MIN_OSCILLATION_RAD_S = 1e-6  # eigenvalues with a smaller imaginary part are real: not modes here


@dataclass(frozen=True)
class Mode:
    """One oscillatory mode of a linear model.

    Parameters
    ----------
    omega_rad : float
        Span angle of the operating point [rad].
    mode : str
        What moves (one of MODE_NAMES).
    frequency_hz : float
        Undamped natural frequency |λ| / 2π [Hz].
    damping_ratio : float
        Damping ratio −Re λ / |λ| [-].
    energy_share : float
        Share of the modal kinetic energy held by the dominant coordinate [-], in (0, 1].
    """

    omega_rad: float
    mode: str
    frequency_hz: float
    damping_ratio: float
    energy_share: float

    def as_dict(self) -> dict:
        """The mode as a dict, the form summary.json stores.

        Returns
        -------
        dict
            {"omega_rad", "mode", "frequency_hz", "damping_ratio", "energy_share"}.
        """
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class OperatingPoint:
    """A frozen linear model: the StateSpace and the state it was linearised at.

    Parameters
    ----------
    omega_rad : float
        Span angle [rad].
    drum_speed_rad_s : float
        Drum speed of the operating point [rad/s].
    state : numpy.ndarray
        The full operating state (10 entries, dynamics.STATE_NAMES; read it with dynamics.state).
    system : control.StateSpace
        The linear model, signals named INPUT, LINEAR_STATES and OUTPUTS.
    """

    omega_rad: float
    drum_speed_rad_s: float
    state: np.ndarray
    system: control.StateSpace


class Linearizer:
    """Linear models of one model variant and parameter set, at any span angle.

    Parameters
    ----------
    params : dynamics.Parameters
        The bridge.
    variant : dynamics.ModelVariant, optional
        The model variant (default: consistent cable, unilateral).
    """

    def __init__(self, params: Parameters, variant: ModelVariant = DEFAULT_VARIANT) -> None:
        self.simulator = Simulator(params, variant)
        model = self.simulator.model
        x, u, p = model.x_sym, model.u_sym, model.p_sym
        xdot = model.xdot_expr
        out = model.output_expressions(x, u, p)
        measured = {"span_angle_rad": state(x, "omega_rad"), "span_rate_rad_s": state(x, "omega_rate_rad_s"),
                    "tension_N": out["tension_N"], "dynamic_tension_N": out["tension_N"] - out["static_tension_N"]}
        outputs = ca.vertcat(*(measured[name] for name in OUTPUTS))
        linear, speed = [STATE_INDEX[name] for name in LINEAR_STATES], STATE_INDEX[INPUT]
        rates = xdot[linear]
        self._jacobians = ca.Function("linear_model", [x, u, p], [ca.jacobian(rates, x)[:, linear],
                                                                  ca.jacobian(rates, x)[:, speed],
                                                                  ca.jacobian(outputs, x)[:, linear],
                                                                  ca.jacobian(outputs, x)[:, speed]])
        self._mass = ca.Function("M", [model.energies.coords, p], [model.terms.mass_matrix])

    def at(self, omega_rad: float, drum_speed_rad_s: float) -> OperatingPoint:
        """The linear model at a span angle with the drum paying out at a speed.

        Parameters
        ----------
        omega_rad : float
            Span angle [rad], in [0, π].
        drum_speed_rad_s : float
            Drum speed [rad/s], finite and ≥ 0 (paying out).

        Returns
        -------
        OperatingPoint
            The static rest there and the StateSpace linearised at it.
        """
        check_number("omega_rad", "rad", omega_rad, 0.0, math.pi)
        check_number("drum_speed_rad_s", "rad/s", drum_speed_rad_s, 0.0, math.inf, high_open=True)
        sim = self.simulator
        rest = rest_state_at(sim.model, sim.start, omega_rad)
        rest[STATE_INDEX[INPUT]] = drum_speed_rad_s
        A, B, C, D = (np.array(m) for m in self._jacobians(rest, 0.0, sim.start.parameter_vector))
        system = control.ss(A, B, C, D, inputs=[INPUT], outputs=list(OUTPUTS), states=list(LINEAR_STATES))
        return OperatingPoint(float(omega_rad), float(drum_speed_rad_s), rest, system)

    def modes(self, point: OperatingPoint, system: control.StateSpace | None = None) -> list[Mode]:
        """The oscillatory modes of a linear model, by frequency.

        A mode is named by the coordinate whose kinetic energy (mass-matrix weighted) dominates, and
        "rear outrigger" when those springs hold most of its strain energy.

        Parameters
        ----------
        point : OperatingPoint
            The operating point (its state gives the mass matrix).
        system : control.StateSpace, optional
            A system whose states include LINEAR_STATES by name, e.g. a closed loop built on the point's
            model (default: the point's own).

        Returns
        -------
        list of Mode
            One per conjugate pair, sorted by frequency.
        """
        eigenvalues, vectors = np.linalg.eig(_plant_states_first(point.system if system is None else system))
        coords = point.state[[STATE_INDEX[name] for name in _MASS_MATRIX_COORDINATES]]
        free = [_MASS_MATRIX_COORDINATES.index(name) for name in FREE_COORDINATES]
        M = np.array(self._mass(coords, self.simulator.start.parameter_vector))[np.ix_(free, free)]
        shape_rows = [LINEAR_STATES.index(name) for name in FREE_COORDINATES]
        modes = []
        for lam, v in zip(eigenvalues, vectors.T):
            if lam.imag <= _MIN_OSCILLATION_RAD_S:  # one of each conjugate pair; real modes are not modes here
                continue
            shape = v[shape_rows]
            velocity = lam * shape
            energy = np.abs(np.real(np.conj(velocity) * (M @ velocity)))
            dominant = MODE_OF_COORDINATE[FREE_COORDINATES[int(np.argmax(energy))]]
            if dominant.startswith("chassis") and self._outrigger_share(dict(zip(FREE_COORDINATES, shape))) > \
                    OUTRIGGER_SHARE:
                dominant = OUTRIGGER_MODE
            modes.append(Mode(point.omega_rad, dominant, float(abs(lam) / (2 * np.pi)), float(-lam.real / abs(lam)),
                              float(np.max(energy) / np.sum(energy))))
        return sorted(modes, key=lambda m: m.frequency_hz)

    def mode_of(self, point: OperatingPoint, name: str, system: control.StateSpace | None = None) -> Mode:
        """The least-damped mode of one kind.

        Parameters
        ----------
        point : OperatingPoint
            The operating point.
        name : str
            The kind of mode, one of MODE_NAMES (e.g. "span/cable").
        system : control.StateSpace, optional
            As for `modes` (default: the point's own model).

        Returns
        -------
        Mode
            The mode of that kind with the smallest damping ratio.
        """
        if name not in MODE_NAMES:
            raise DesignError(f"name: a mode must be one of {MODE_NAMES}, got {name!r}")
        candidates = [m for m in self.modes(point, system) if m.mode == name]
        if not candidates:
            raise DesignFailure(f"no {name} mode at omega = {point.omega_rad} rad")
        return min(candidates, key=lambda m: m.damping_ratio)

    def _outrigger_share(self, shape: dict[str, complex]) -> float:
        """Share of a mode's spring energy held by the rear outriggers (shape: free coordinates by name)."""
        p = self.simulator.params
        q, y, phi = shape["q_m"], shape["y_m"], shape["phi_rad"]
        front_tyre = p.k_ft * abs(q) ** 2
        suspension = p.k_fs * abs(y - q - p.f * phi) ** 2
        outriggers = p.k_ro * abs(y + p.e * phi) ** 2
        return float(outriggers / (front_tyre + suspension + outriggers))


def lowest_design_angle_rad(simulator: Simulator) -> float:
    """The lowest span angle of the design path: the end state's, rounded down to END_ANGLE_DECIMALS.

    Parameters
    ----------
    simulator : dynamics.Simulator
        The bridge and model variant (their end state: the span at end_centroid_angle_rad, at rest).

    Returns
    -------
    float
        The angle [rad] (0.19 for the default bridge).
    """
    end = state(end_state(simulator.model, simulator.start), "omega_rad")
    scale = 10**END_ANGLE_DECIMALS
    return math.floor(end * scale) / scale


def design_path_rad(simulator: Simulator, n_points: int, top_rad: float | None = None) -> np.ndarray:
    """Evenly spaced span angles from the lowest design angle up.

    Parameters
    ----------
    simulator : dynamics.Simulator
        The bridge and model variant.
    n_points : int
        How many angles, ≥ 2.
    top_rad : float, optional
        The highest angle [rad] (default: the start, omega0_rad), above the lowest design angle.

    Returns
    -------
    numpy.ndarray
        n_points increasing angles [rad].
    """
    if isinstance(n_points, bool) or not isinstance(n_points, (int, np.integer)) or n_points < 2:
        raise DesignError(f"n_points [-], allowed integers >= 2: got {n_points!r}")
    bottom = lowest_design_angle_rad(simulator)
    top = simulator.params.omega0_rad if top_rad is None else top_rad
    check_number("top_rad", "rad", top, bottom, math.pi, low_open=True)  # above the lowest design angle
    return np.linspace(bottom, top, n_points)


def _plant_states_first(system: control.StateSpace) -> np.ndarray:
    """A of a system with its states reordered: LINEAR_STATES first (by name), the others after in their order."""
    labels = list(system.state_labels)
    missing = [name for name in LINEAR_STATES if name not in labels]
    if missing:
        raise DesignError(f"system: its states must include the linear model's {LINEAR_STATES} by name; "
                          f"missing {missing} among {labels}")
    plant = [labels.index(name) for name in LINEAR_STATES]
    order = plant + [i for i in range(len(labels)) if i not in plant]
    if order == list(range(len(labels))):
        return system.A
    T = np.eye(len(labels))[order]
    return T @ system.A @ T.T
