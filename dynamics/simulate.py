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

    def run(self, drive: SpeedTable | FeedbackLaw, t_max_s: float = 400.0,
            initial_state: np.ndarray | None = None) -> Trajectory:
        """Simulate until the span's centroid line is horizontal (or t_max_s).

        The start is the static equilibrium unless initial_state (10 entries, STATE_NAMES) is given;
        the drum speed at t = 0 is always the drive's.
        """
        x0 = self.start.state.copy() if initial_state is None else np.array(initial_state, dtype=float)
        if x0.shape != (N_STATE,) or not np.all(np.isfinite(x0)):
            raise SimulationError(f"initial_state must be {N_STATE} finite numbers {STATE_NAMES}, got {x0.shape}")
        x0[9] = drive.initial_speed_rad_s
        if isinstance(drive, FeedbackLaw):
            return self._run_feedback(drive, t_max_s, x0)
        return self._run_table(drive, t_max_s, x0)

    # --- internals ---
    def _run_table(self, drive: SpeedTable, t_max_s: float, x: np.ndarray) -> Trajectory:
        chunk = self.tolerances.chunk_s
        edges = np.union1d(drive.breakpoints_s[drive.breakpoints_s < t_max_s], np.arange(0.0, t_max_s, chunk))
        edges = np.append(edges, t_max_s)
        pieces = ((ta, tb, float(drive.acceleration(np.array([ta]))[0])) for ta, tb in zip(edges[:-1], edges[1:]))
        return self._run_pieces(pieces, x)

    def _run_feedback(self, drive: FeedbackLaw, t_max_s: float, x: np.ndarray) -> Trajectory:
        h = drive.sample_time_s
        state = {"x": x}

        def pieces():
            t = 0.0
            while t < t_max_s - 1e-12:
                t_next = min(t + h, t_max_s)
                yield t, t_next, float(drive.law(t, state["x"].copy()))
                t = t_next

        return self._run_pieces(pieces(), x, state)

    def _run_pieces(self, pieces, x: np.ndarray, latest: dict | None = None) -> Trajectory:
        """Integrate pieces (t_start, t_end, drum acceleration) in turn until the end condition is met.

        Each output point carries the drum acceleration of the interval that ends there (the start
        point that of the first interval); `latest` receives the newest state, for feedback laws.
        """
        dt = self.tolerances.output_dt_s
        times, states, accels = [np.array([0.0])], [x[None, :]], []
        for ta, tb, u in pieces:
            if not accels:  # the start point takes the first piece's acceleration
                accels.append(np.array([u]))
            n_full = int(np.floor((tb - ta) / dt + 1e-9))
            steps = [dt] * n_full
            if tb - ta - n_full * dt > 1e-9:
                steps.append(tb - ta - n_full * dt)
            grid = ta + np.cumsum(steps)
            xs = self._integrate(x, n_full, dt, steps[n_full:], u)
            path = np.vstack([x, xs])
            k = self._first_crossing(path)
            if k is not None:
                x_end, tau = self._locate_end(path[k], u, steps[k])
                times += [grid[:k], np.array([(grid[k - 1] if k else ta) + tau])]
                states += [xs[:k], x_end[None, :]]
                accels.append(np.full(k + 1, u))
                return self._trajectory(times, states, accels, reached_end=True)
            times.append(grid); states.append(xs); accels.append(np.full(len(steps), u))
            x = xs[-1]
            if latest is not None:
                latest["x"] = x
        return self._trajectory(times, states, accels, reached_end=False)

    def _integrate(self, x0: np.ndarray, n_full: int, dt: float, remainder: list[float], u: float) -> np.ndarray:
        """States after each of n_full steps of dt and then the remainder steps, drum acceleration u."""
        p = np.r_[self.start.parameter_vector, u]
        rows = []
        if n_full:
            rows.append(np.array(self._integrator(n_full, dt)(x0=x0, p=p)["xf"]).T)
            x0 = rows[-1][-1]
        for h in remainder:
            rows.append(np.array(self._integrator(1, h)(x0=x0, p=p)["xf"]).T)
        return np.vstack(rows)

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
            x = np.array(step(x0=x_k, p=np.r_[p, u_k, tau])["xf"]).ravel()
            if abs(delta) < 1e-9:
                break
        return x, tau

    def _trajectory(self, times: list, states: list, accels: list, reached_end: bool) -> Trajectory:
        t = np.concatenate(times)
        xs = np.vstack(states)
        u = np.concatenate(accels) if accels else np.zeros(1)
        y = np.array(self.model.outputs(xs.T, u[None, :], self.start.parameter_vector))
        outputs = {name: y[i] for i, name in enumerate(self.model.output_names)}
        return Trajectory(t, xs, u, outputs, self.params, self.model.cable, self.model.unilateral,
                          reached_end, self.start)


@lru_cache(maxsize=None)
def _model(cable: str, unilateral: bool) -> LoweringModel:
    return LoweringModel(cable, unilateral)


@lru_cache(maxsize=64)
def _integrator(cable: str, unilateral: bool, n_steps: int, h: float, rtol: float, atol: float) -> ca.Function:
    """CVODES over a uniform grid of n_steps intervals of h; p is the parameter vector and the drum acceleration.

    (A drum acceleration that changes on the grid, CasADi's "u", perturbs CVODES at the jumps by ~1e-5;
    pieces of constant acceleration, each its own call, integrate exactly.)
    """
    m = _model(cable, unilateral)
    dae = {"x": m.x_sym, "p": ca.vertcat(m.p_sym, m.u_sym), "ode": m.xdot_expr}
    opts = {"abstol": atol, "reltol": rtol, "max_num_steps": 100000}
    return ca.integrator("lowering", "cvodes", dae, 0.0, list(h * np.arange(1, n_steps + 1)), opts)


@lru_cache(maxsize=None)
def _variable_step(cable: str, unilateral: bool, rtol: float, atol: float) -> ca.Function:
    """CVODES over one step whose duration tau is the last entry of p (after the drum acceleration)."""
    m = _model(cable, unilateral)
    tau = ca.SX.sym("tau")
    dae = {"x": m.x_sym, "p": ca.vertcat(m.p_sym, m.u_sym, tau), "ode": tau * m.xdot_expr}
    return ca.integrator("end_step", "cvodes", dae, 0.0, 1.0, {"abstol": atol, "reltol": rtol})
