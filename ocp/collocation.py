"""Free-final-time optimal control by Radau collocation (CasADi + IPOPT), independent of the physics.

The horizon [0, T] is cut into intervals at fixed fractions of T; on each, the state is a degree-d
polynomial through the interval start and d Radau points, the control is constant. Variables are
scaled (x = x_scale * x_hat) so that IPOPT sees O(1) numbers. Path constraints are enforced at
every collocation point; the terminal constraints at the end.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np


@dataclass(frozen=True)
class PathConstraint:
    """A named constraint lower <= fn(x, u) <= upper at every collocation point; scale for IPOPT."""

    name: str
    fn: ca.Function  # (x, u) -> scalar
    lower: float
    upper: float
    scale: float
    unit: str = ""


@dataclass(frozen=True)
class MinimumTimeProblem:
    """min T + regularisation, s.t. xdot = f(x, u), x(0) = x0, terminal bounds on terminal(x(T)), bounds,
    path constraints."""

    dynamics: ca.Function  # (x, u) -> xdot
    x0: np.ndarray
    terminal: ca.Function  # x -> vector, kept within [terminal_lower, terminal_upper] (default: = 0)
    terminal_scale: np.ndarray
    x_scale: np.ndarray
    u_scale: np.ndarray
    x_lower: np.ndarray
    x_upper: np.ndarray
    u_lower: np.ndarray
    u_upper: np.ndarray
    path: tuple[PathConstraint, ...] = ()
    time_bounds_s: tuple[float, float] = (1e-3, 1e4)
    control_smoothing: float = 1e-4  # weight of Σ (Δu / u_scale)², in seconds
    terminal_lower: np.ndarray | None = None
    terminal_upper: np.ndarray | None = None


@dataclass
class CollocationSolution:
    """IPOPT's answer on the collocation grid, with dense sampling of the state polynomials."""

    final_time_s: float
    fractions: np.ndarray  # interval lengths as fractions of T (sum 1)
    tau: np.ndarray  # Radau points in (0, 1]
    x_nodes: np.ndarray  # (N+1, nx) at interval boundaries
    x_colloc: np.ndarray  # (N, d, nx)
    u: np.ndarray  # (N, nu)
    success: bool
    status: str
    iterations: int
    solve_time_s: float
    build_time_s: float
    constraint_violation: float
    path_values: dict[str, np.ndarray] = field(default_factory=dict)  # name -> (N, d)
    raw: dict = field(default_factory=dict)

    @property
    def t_nodes_s(self) -> np.ndarray:
        return self.final_time_s * np.concatenate([[0.0], np.cumsum(self.fractions)])

    @property
    def t_colloc_s(self) -> np.ndarray:
        """(N, d) times of the collocation points."""
        return self.t_nodes_s[:-1, None] + self.final_time_s * self.fractions[:, None] * self.tau[None, :]

    def sample(self, t_s: np.ndarray) -> np.ndarray:
        """States at times t_s from the collocation polynomials (Lagrange interpolation per interval)."""
        t_s = np.clip(np.asarray(t_s, dtype=float), 0.0, self.final_time_s)
        nodes = self.t_nodes_s
        k = np.clip(np.searchsorted(nodes, t_s, side="right") - 1, 0, self.fractions.size - 1)
        s = (t_s - nodes[k]) / (nodes[k + 1] - nodes[k])
        points = np.concatenate([[0.0], self.tau])
        basis = np.ones((t_s.size, points.size))
        for j in range(points.size):
            for r in range(points.size):
                if r != j:
                    basis[:, j] *= (s - points[r]) / (points[j] - points[r])
        values = np.concatenate([self.x_nodes[:-1, None, :], self.x_colloc], axis=1)  # (N, d+1, nx)
        return np.einsum("tj,tjx->tx", basis, values[k])


def radau_coefficients(degree: int) -> tuple[np.ndarray, np.ndarray]:
    """Radau points τ_1..τ_d and C with C[r, j] = dℓ_r/dτ at τ_j (ℓ over 0, τ_1..τ_d)."""
    tau = np.array(ca.collocation_points(degree, "radau"))
    points = np.concatenate([[0.0], tau])
    C = np.zeros((degree + 1, degree + 1))
    for r in range(degree + 1):
        coeffs = np.poly1d([1.0])
        for s in range(degree + 1):
            if s != r:
                coeffs *= np.poly1d([1.0, -points[s]]) / (points[r] - points[s])
        derivative = np.polyder(coeffs)
        C[r] = derivative(points)
    return tau, C


def collocation_residuals(C: np.ndarray, X: ca.SX, h: ca.SX, rate, x_scale) -> ca.SX:
    """The collocation equations of one interval, in units of the state scale: for each Radau point j,
    Σ_r C[r, j] X_r − h · rate(X_j) (X: the start and the d points, physical units, as columns)."""
    d = C.shape[0] - 1
    return ca.vertcat(*[(sum(C[r, j] * X[:, r] for r in range(d + 1)) - h * rate(X[:, j])) / x_scale
                        for j in range(1, d + 1)])


def graded_fractions(intervals: int, end_weight: float = 4.0, end_width: float = 0.06) -> np.ndarray:
    """Interval fractions denser at both ends (where the start and the soft landing happen)."""
    s = (np.arange(intervals) + 0.5) / intervals
    density = 1.0 + end_weight * (np.exp(-s / end_width) + np.exp(-(1.0 - s) / end_width))
    h = 1.0 / density
    return h / h.sum()


class RadauTranscription:
    """The NLP of one MinimumTimeProblem on one mesh; built once, solved many times with other guesses."""

    def __init__(self, problem: MinimumTimeProblem, fractions: np.ndarray, degree: int = 3,
                 ipopt_options: dict | None = None) -> None:
        t_build = time.perf_counter()
        self.problem, self.fractions, self.degree = problem, np.asarray(fractions, dtype=float), degree
        self.tau, C = radau_coefficients(degree)
        nx, nu, N, d = problem.x0.size, problem.u_scale.size, self.fractions.size, degree
        self.shape = (nx, nu, N, d)
        xs, us = ca.DM(problem.x_scale), ca.DM(problem.u_scale)

        # one interval: residuals of the collocation equations, in units of the state scale
        xk, xc, uk, h = ca.SX.sym("xk", nx), ca.SX.sym("xc", nx, d), ca.SX.sym("u", nu), ca.SX.sym("h")
        X = ca.horzcat(xk, xc) * ca.repmat(xs, 1, d + 1)
        u = uk * us
        residual = collocation_residuals(C, X, h, lambda x: problem.dynamics(x, u), xs)
        interval = ca.Function("interval", [xk, xc, uk, h], [residual])
        path_fns = [ca.Function(f"path_{c.name}", [xk, uk], [c.fn(xk * xs, uk * us) / c.scale]) for c in problem.path]

        T = ca.MX.sym("T")
        Xn = ca.MX.sym("Xn", nx, N + 1)
        Xc = ca.MX.sym("Xc", nx, d * N)
        U = ca.MX.sym("U", nu, N)
        self._layout = (T, Xn, Xc, U)
        w = ca.vertcat(T, ca.vec(Xn), ca.vec(Xc), ca.vec(U))
        h_all = ca.DM(self.fractions).T * T
        g_coll = interval.map(N)(Xn[:, :-1], Xc, U, h_all)
        g_cont = Xn[:, 1:] - Xc[:, d - 1::d]  # Radau: the last point is the interval's end
        U_per_point = ca.repmat(U, d, 1)
        U_per_point = ca.reshape(U_per_point, nu, d * N)
        g_path = [fn.map(d * N)(Xc, U_per_point) for fn in path_fns]
        g_term = problem.terminal(Xn[:, -1] * xs) / ca.DM(problem.terminal_scale)
        g = ca.vertcat(ca.vec(g_coll), ca.vec(g_cont), *[ca.vec(v) for v in g_path], g_term)
        dU = U[:, 1:] - U[:, :-1]
        objective = T + problem.control_smoothing * ca.sumsqr(dU)

        self._n_eq = nx * d * N + nx * N
        self._n_term = g_term.shape[0]
        self._path_slices = []
        offset = self._n_eq
        for c in problem.path:
            self._path_slices.append((c, slice(offset, offset + d * N)))
            offset += d * N
        options = {"expand": True, "print_time": False,
                   "ipopt": {"print_level": 0, "sb": "yes", "tol": 1e-7, "acceptable_tol": 1e-5,
                             "max_iter": 800, "mu_strategy": "adaptive"}}
        for key, value in (ipopt_options or {}).items():
            options["ipopt"][key] = value
        self.solver = ca.nlpsol("min_time", "ipopt", {"x": w, "f": objective, "g": g}, options)
        self.build_time_s = time.perf_counter() - t_build

    def bounds(self, problem: MinimumTimeProblem) -> tuple[np.ndarray, ...]:
        """(lbx, ubx, lbg, ubg) of a problem with this one's structure (same functions, other bounds)."""
        nx, nu, N, d = self.shape
        if len(problem.path) != len(self.problem.path) or problem.x0.size != nx:
            raise ValueError("a problem of another structure cannot reuse this transcription")
        lbg, ubg = [np.zeros(self._n_eq)], [np.zeros(self._n_eq)]
        for c in problem.path:
            lbg.append(np.full(d * N, c.lower / c.scale))
            ubg.append(np.full(d * N, c.upper / c.scale))
        for bounds, store in ((problem.terminal_lower, lbg), (problem.terminal_upper, ubg)):
            store.append(np.zeros(self._n_term) if bounds is None else np.asarray(bounds) / problem.terminal_scale)
        x_lo = problem.x_lower / self.problem.x_scale
        x_hi = problem.x_upper / self.problem.x_scale
        lbx_n, ubx_n = np.tile(x_lo, (N + 1, 1)), np.tile(x_hi, (N + 1, 1))
        lbx_n[0] = ubx_n[0] = problem.x0 / self.problem.x_scale
        u_scale = self.problem.u_scale
        lbx = np.concatenate([[problem.time_bounds_s[0]], lbx_n.ravel(), np.tile(x_lo, d * N),
                              np.tile(problem.u_lower / u_scale, N)])
        ubx = np.concatenate([[problem.time_bounds_s[1]], ubx_n.ravel(), np.tile(x_hi, d * N),
                              np.tile(problem.u_upper / u_scale, N)])
        return lbx, ubx, np.concatenate(lbg), np.concatenate(ubg)

    def guess_from(self, final_time_s: float, x_of_t, u_of_t) -> np.ndarray:
        """An initial guess from callables x(t) -> (n, nx) and u(t) -> (n, nu) sampled on this mesh."""
        nx, nu, N, d = self.shape
        p = self.problem
        t_nodes = final_time_s * np.concatenate([[0.0], np.cumsum(self.fractions)])
        t_coll = (t_nodes[:-1, None] + final_time_s * self.fractions[:, None] * self.tau[None, :]).ravel()
        t_mid = 0.5 * (t_nodes[:-1] + t_nodes[1:])
        return np.concatenate([[final_time_s], (x_of_t(t_nodes) / p.x_scale).ravel(),
                               (x_of_t(t_coll) / p.x_scale).ravel(), (u_of_t(t_mid) / p.u_scale).ravel()])

    def guess_from_solution(self, previous: CollocationSolution) -> np.ndarray:
        """Warm start from a neighbouring solution (any mesh): its polynomials sampled on this mesh."""
        edges = previous.t_nodes_s
        controls = previous.u

        def u_of_t(t):
            k = np.clip(np.searchsorted(edges, t, side="right") - 1, 0, controls.shape[0] - 1)
            return controls[k]

        return self.guess_from(previous.final_time_s, previous.sample, u_of_t)

    def solve(self, guess: np.ndarray, problem: MinimumTimeProblem | None = None) -> CollocationSolution:
        """Run IPOPT from a guess (see guess_from*) with the bounds of `problem` (default: the one built
        for); the answer whether or not IPOPT converged."""
        nx, nu, N, d = self.shape
        p = self.problem
        lbx, ubx, lbg, ubg = self.bounds(problem or self.problem)
        args = dict(x0=guess, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
        t0 = time.perf_counter()
        result = self.solver(**args)
        solve_time = time.perf_counter() - t0
        stats = self.solver.stats()
        w = np.array(result["x"]).ravel()
        g = np.array(result["g"]).ravel()
        T = float(w[0])
        i = 1
        x_nodes = w[i:i + nx * (N + 1)].reshape(N + 1, nx) * p.x_scale; i += nx * (N + 1)
        x_colloc = w[i:i + nx * d * N].reshape(N, d, nx) * p.x_scale; i += nx * d * N
        u = w[i:i + nu * N].reshape(N, nu) * p.u_scale
        violation = float(max(np.max(lbg - g, initial=0.0), np.max(g - ubg, initial=0.0),
                              np.max(lbx - w, initial=0.0), np.max(w - ubx, initial=0.0)))
        path_values = {c.name: g[s].reshape(N, d) * c.scale for c, s in self._path_slices}
        return CollocationSolution(
            final_time_s=T, fractions=self.fractions, tau=self.tau, x_nodes=x_nodes, x_colloc=x_colloc, u=u,
            success=bool(stats["success"]), status=str(stats["return_status"]), iterations=int(stats["iter_count"]),
            solve_time_s=solve_time, build_time_s=self.build_time_s, constraint_violation=violation,
            path_values=path_values,
            raw={"w": w, "lam_x": np.array(result["lam_x"]).ravel(), "lam_g": np.array(result["lam_g"]).ravel()},
        )
