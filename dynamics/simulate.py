"""Simulation of a drum-speed profile with CasADi's CVODES, stopped when the span is horizontal.

The integrator runs over chunks of a uniform output grid (drum acceleration piecewise constant
on it), so a whole constant-rpm lowering is a handful of integrator calls; the end instant is
then located by Newton's method on the integration time of one short final step.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import casadi as ca
import numpy as np

from .drive import FeedbackLaw, SpeedTable, engine_rpm_from_drum_speed
from .equilibrium import StartState, start_state
from .model import N_STATE, STATE_NAMES, LoweringModel
from .parameters import Parameters


class SimulationError(RuntimeError):
    """The integrator failed or the span did not reach the end condition in time."""


@dataclass(frozen=True)
class Tolerances:
    """Integrator tolerances and output grid. The defaults put lowering time within 1e-6 s and tension
    within 0.02 % of a 1e-11 run; TIGHT is for verifying optimal profiles."""

    rtol: float = 1e-6
    atol: float = 1e-8
    output_dt_s: float = 0.01
    chunk_s: float = 20.0


@dataclass
class Trajectory:
    """One simulated lowering: time series of states and derived outputs, in SI units."""

    t_s: np.ndarray
    states: np.ndarray  # (n, 10), columns STATE_NAMES
    drum_acceleration_rad_s2: np.ndarray
    outputs: dict[str, np.ndarray]
    params: Parameters
    cable: str
    unilateral: bool
    reached_end: bool
    start: StartState
    extra: dict = field(default_factory=dict)

    def state(self, name: str) -> np.ndarray:
        return self.states[:, STATE_NAMES.index(name)]

    @property
    def lowering_time_s(self) -> float:
        if not self.reached_end:
            raise SimulationError("the span did not reach the end condition in this simulation")
        return float(self.t_s[-1])

    @property
    def tension_N(self) -> np.ndarray:
        return self.outputs["tension_N"]

    @property
    def drum_speed_rad_s(self) -> np.ndarray:
        return self.state("drum_speed_rad_s")

    @property
    def engine_rpm(self) -> np.ndarray:
        return engine_rpm_from_drum_speed(self.drum_speed_rad_s, self.params)

    @property
    def slack(self) -> np.ndarray:
        """True where the cable would be in compression (slack for a real, unilateral cable)."""
        return self.outputs["tension_linear_N"] < 0.0


TIGHT = Tolerances(rtol=1e-8, atol=1e-10)


class Simulator:
    """Simulates one model variant for one parameter set; integrators are built once and reused."""

    def __init__(self, params: Parameters, cable: str = "consistent", *, unilateral: bool = False,
                 tolerances: Tolerances = Tolerances()) -> None:
        self.params = params
        self.model = _model(cable, unilateral)
        self.tolerances = tolerances
        self.start = start_state(self.model, params)

    def run(self, drive: SpeedTable | FeedbackLaw, t_max_s: float = 400.0) -> Trajectory:
        """Simulate from the static start until the span's centroid line is horizontal (or t_max_s)."""
        if isinstance(drive, FeedbackLaw):
            return self._run_feedback(drive, t_max_s)
        return self._run_table(drive, t_max_s)

    # --- internals ---
    def _run_table(self, drive: SpeedTable, t_max_s: float) -> Trajectory:
        tol = self.tolerances
        n_chunk = int(round(tol.chunk_s / tol.output_dt_s))
        dt = tol.output_dt_s
        x = self.start.state.copy()
        x[9] = drive.initial_speed_rad_s
        times, states, accels = [np.array([0.0])], [x[None, :]], []
        t0 = 0.0
        while t0 < t_max_s:
            grid = t0 + dt * np.arange(n_chunk + 1)
            # breakpoints inside the chunk are honoured by splitting that chunk's grid there
            inside = drive.breakpoints_s[(drive.breakpoints_s > grid[0]) & (drive.breakpoints_s < grid[-1])]
            grid = np.union1d(grid, inside)
            if grid.size != n_chunk + 1:
                grid = grid[: n_chunk + 1]
            u = drive.acceleration(grid[:-1])
            xs = self._integrate(x, grid, u)
            end = self._first_crossing(np.vstack([x, xs]))
            if end is not None:
                k = end
                x_end, tau = self._locate_end(np.vstack([x, xs])[k], u[k], grid[k + 1] - grid[k])
                times.append(grid[1:k + 1]); states.append(xs[:k]); accels.append(u[:k + 1])
                times.append(np.array([grid[k] + tau])); states.append(x_end[None, :])
                return self._trajectory(times, states, accels, reached_end=True)
            times.append(grid[1:]); states.append(xs); accels.append(u)
            x, t0 = xs[-1], grid[-1]
        return self._trajectory(times, states, accels, reached_end=False)

    def _run_feedback(self, drive: FeedbackLaw, t_max_s: float) -> Trajectory:
        h = drive.sample_time_s
        x = self.start.state.copy()
        x[9] = drive.initial_speed_rad_s
        times, states, accels = [np.array([0.0])], [x[None, :]], []
        step = self._integrator(1, h)
        t = 0.0
        while t < t_max_s:
            u = float(drive.law(t, x.copy()))
            x_next = np.array(step(x0=x, p=self.start.parameter_vector, u=u)["xf"]).ravel()
            if self._first_crossing(np.vstack([x, x_next])) is not None:
                x_end, tau = self._locate_end(x, u, h)
                accels.append(np.array([u])); times.append(np.array([t + tau])); states.append(x_end[None, :])
                return self._trajectory(times, states, accels, reached_end=True)
            accels.append(np.array([u])); times.append(np.array([t + h])); states.append(x_next[None, :])
            x, t = x_next, t + h
        return self._trajectory(times, states, accels, reached_end=False)

    def _integrate(self, x0: np.ndarray, grid: np.ndarray, u: np.ndarray) -> np.ndarray:
        steps = np.diff(grid)
        if np.allclose(steps, steps[0], rtol=0, atol=1e-12):
            F = self._integrator(steps.size, float(steps[0]))
            out = F(x0=x0, p=self.start.parameter_vector, u=u[None, :])["xf"]
            return np.array(out).T
        # a breakpoint split this chunk: integrate interval by interval on the irregular grid
        rows, x = [], x0
        for h, uk in zip(steps, u):
            x = np.array(self._integrator(1, float(h))(x0=x, p=self.start.parameter_vector, u=uk)["xf"]).ravel()
            rows.append(x)
        return np.array(rows)

    def _integrator(self, n_steps: int, h: float) -> ca.Function:
        tol = self.tolerances
        return _integrator(self.model.cable, self.model.unilateral, n_steps, round(h, 12), tol.rtol, tol.atol)

    def _first_crossing(self, xs: np.ndarray) -> int | None:
        """Index k of the first interval [k, k+1] over which the end function changes sign."""
        g = np.array(self.model.end_function(xs.T, self.start.parameter_vector)).ravel()
        hits = np.nonzero((g[:-1] > 0) & (g[1:] <= 0))[0]
        return int(hits[0]) if hits.size else None

    def _locate_end(self, x_k: np.ndarray, u_k: float, h: float) -> tuple[np.ndarray, float]:
        """State and time offset in [0, h] where the end function crosses zero (Newton on the step length)."""
        p = self.start.parameter_vector
        tol = self.tolerances
        step = _variable_step(self.model.cable, self.model.unilateral, tol.rtol, tol.atol)
        tau, x = 0.0, x_k
        for _ in range(30):
            rate = x[6] + x[7]  # d/dt of the centroid angle phi + omega - gamma1 - gamma5
            delta = -float(self.model.end_function(x, p)) / rate if rate < 0 else h - tau
            tau = float(np.clip(tau + delta, 0.0, h))
            x = np.array(step(x0=x_k, p=np.r_[p, tau], u=u_k)["xf"]).ravel()
            if abs(delta) < 1e-9:
                break
        return x, tau

    def _trajectory(self, times: list, states: list, accels: list, reached_end: bool) -> Trajectory:
        t = np.concatenate(times)
        xs = np.vstack(states)
        u = np.concatenate(accels)[: t.size]
        u = np.append(u, u[-1]) if u.size < t.size else u
        y = np.array(self.model.outputs(xs.T, u[None, :], self.start.parameter_vector))
        outputs = {name: y[i] for i, name in enumerate(self.model.output_names)}
        return Trajectory(t, xs, u, outputs, self.params, self.model.cable, self.model.unilateral,
                          reached_end, self.start)


@lru_cache(maxsize=None)
def _model(cable: str, unilateral: bool) -> LoweringModel:
    return LoweringModel(cable, unilateral)


@lru_cache(maxsize=64)
def _integrator(cable: str, unilateral: bool, n_steps: int, h: float, rtol: float, atol: float) -> ca.Function:
    """CVODES over a uniform grid of n_steps intervals of h, drum acceleration constant on each."""
    m = _model(cable, unilateral)
    dae = {"x": m.x_sym, "p": m.p_sym, "u": m.u_sym, "ode": m.xdot_expr}
    opts = {"abstol": atol, "reltol": rtol, "max_num_steps": 100000}
    return ca.integrator("lowering", "cvodes", dae, 0.0, list(h * np.arange(1, n_steps + 1)), opts)


@lru_cache(maxsize=None)
def _variable_step(cable: str, unilateral: bool, rtol: float, atol: float) -> ca.Function:
    """CVODES over one step whose duration tau is the last entry of p."""
    m = _model(cable, unilateral)
    tau = ca.SX.sym("tau")
    dae = {"x": m.x_sym, "p": ca.vertcat(m.p_sym, tau), "u": m.u_sym, "ode": tau * m.xdot_expr}
    return ca.integrator("end_step", "cvodes", dae, 0.0, 1.0, {"abstol": atol, "reltol": rtol})
