"""Frozen linear models of the lowering along its path, by CasADi's exact Jacobians, as control.StateSpace.

At a span angle ω the operating point is the static rest there (chassis settled, cable balancing the
span) with the drum paying out at a given speed. States: q, y, φ, ω, their rates and the drum angle;
input: the drum speed (a correction to the nominal); outputs: what an upgrade could measure.
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import control
import numpy as np

from dynamics.equilibrium import rest_state_at
from dynamics.model import DEFAULT_VARIANT, STATE_INDEX, STATE_NAMES, ModelVariant, state
from dynamics.parameters import Parameters
from dynamics.simulate import Simulator

LINEAR_STATES = STATE_NAMES[:9]  # the drum speed is the input
# hinge encoder, its rate, the cable load pin, and the load pin less the static tension of the measured
# angles (encoder and a chassis inclinometer): the dynamic tension the damping law feeds back
OUTPUTS = ("span_angle_rad", "span_rate_rad_s", "tension_N", "dynamic_tension_N")
MODE_COORDINATES = ("front axle", "chassis heave", "chassis pitch", "span/cable")  # + "rear outrigger"


@dataclass(frozen=True)
class OperatingPoint:
    """A frozen linear model: the StateSpace and the state it was linearised at."""

    omega_rad: float
    drum_speed_rad_s: float
    state: np.ndarray  # the full 10-entry operating state
    system: control.StateSpace


class Linearizer:
    """Linear models of one model variant and parameter set, at any span angle."""

    def __init__(self, params: Parameters, variant: ModelVariant = DEFAULT_VARIANT) -> None:
        self.simulator = Simulator(params, variant)
        model = self.simulator.model
        x, u, p = model.x_sym, model.u_sym, model.p_sym
        xdot = model.xdot_expr
        out = model.output_expressions(x, u, p)
        tension = out["tension_N"]
        measured = ca.vertcat(state(x, "omega_rad"), state(x, "omega_rate_rad_s"), tension,
                              tension - out["static_tension_N"])
        free, speed = slice(0, STATE_INDEX["drum_speed_rad_s"]), STATE_INDEX["drum_speed_rad_s"]
        self._jacobians = ca.Function("linear_model", [x, u, p], [ca.jacobian(xdot[free], x)[:, free],
                                                      ca.jacobian(xdot[free], x)[:, speed],
                                                      ca.jacobian(measured, x)[:, free],
                                                      ca.jacobian(measured, x)[:, speed]])
        self._mass = ca.Function("M", [model.energies.coords, p], [model.terms.mass_matrix])

    def at(self, omega_rad: float, drum_speed_rad_s: float) -> OperatingPoint:
        """The linear model at span angle omega_rad with the drum paying out at drum_speed_rad_s."""
        sim = self.simulator
        rest = rest_state_at(sim.model, sim.start, omega_rad)
        rest[STATE_INDEX["drum_speed_rad_s"]] = drum_speed_rad_s
        A, B, C, D = (np.array(m) for m in self._jacobians(rest, 0.0, sim.start.parameter_vector))
        system = control.ss(A, B, C, D, inputs=["drum_speed_rad_s"], outputs=list(OUTPUTS),
                            states=list(LINEAR_STATES))
        return OperatingPoint(float(omega_rad), float(drum_speed_rad_s), rest, system)

    def modes(self, point: OperatingPoint, A: np.ndarray | None = None) -> list[dict]:
        """Oscillatory modes of A (default: the point's own; a closed loop whose first 9 states are the
        plant's also works): frequency [Hz], damping ratio, and what moves (the coordinate whose kinetic
        energy dominates; "rear outrigger" when those springs hold most of the strain energy)."""
        eigenvalues, vectors = np.linalg.eig(point.system.A if A is None else A)
        coords = np.r_[point.state[0:4], point.state[8]]
        M = np.array(self._mass(coords, self.simulator.start.parameter_vector))[:4, :4]
        rows = []
        for lam, v in zip(eigenvalues, vectors.T):
            if lam.imag <= 1e-6:  # one of each conjugate pair; real modes (drum, overdamped) are not modes here
                continue
            velocity = lam * v[0:4]
            energy = np.real(np.conj(velocity) * (M @ velocity))
            dominant = MODE_COORDINATES[int(np.argmax(np.abs(energy)))]
            if dominant.startswith("chassis") and self._outrigger_share(v[0:4]) > 0.5:
                dominant = "rear outrigger"
            rows.append({"omega_rad": point.omega_rad, "mode": dominant,
                         "frequency_hz": float(abs(lam) / (2 * np.pi)), "damping_ratio": float(-lam.real / abs(lam)),
                         "energy_share": float(np.max(np.abs(energy)) / np.sum(np.abs(energy)))})
        return sorted(rows, key=lambda r: r["frequency_hz"])

    def mode_of(self, point: OperatingPoint, A: np.ndarray, name: str) -> dict:
        """The least-damped mode of that name (e.g. "span/cable")."""
        candidates = [m for m in self.modes(point, A) if m["mode"] == name]
        if not candidates:
            raise ValueError(f"no {name} mode at omega = {point.omega_rad} rad")
        return min(candidates, key=lambda m: m["damping_ratio"])

    def _outrigger_share(self, shape: np.ndarray) -> float:
        """Share of a mode's spring energy held by the rear outriggers."""
        p = self.simulator.params
        q, y, phi = shape[0], shape[1], shape[2]
        springs = np.array([p.k_ft * abs(q) ** 2, p.k_fs * abs(y - q - p.f * phi) ** 2, p.k_ro * abs(y + p.e * phi) ** 2])
        return float(springs[2] / springs.sum())
