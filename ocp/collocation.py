"""Free-final-time optimal control by Radau collocation (CasADi + IPOPT), independent of the physics.

The horizon [0, T] is cut into intervals at fixed fractions of T; on each, the state is a degree-d
polynomial through the interval start and d Radau points, the control is constant. Variables are
scaled (x = x_scale * x_hat) so that IPOPT sees O(1) numbers. Path constraints are enforced at
every collocation point; the terminal constraints at the end.

One NLP serves every parameter value (rockit's `ocp.parameter()`): the model parameters p and the
variable scales are NLP parameters, the bounds are numbers given at solve time, so a transcription
is built once per mesh and problem structure. Its multipliers give the derivative of the optimal
objective with respect to anything the numbers depend on (`envelope_derivative`).

The NLP is a set of blocks (one interval's collocation equations, continuity, the path constraints at
one point, the terminal conditions, the objective's terms); IPOPT gets exact Jacobian and Hessian
assembled from one differentiated copy of each (`ocp.blocks`), which builds in a tenth of a second where
differentiating the expanded graph took seconds. A neighbouring solution on the same mesh warm-starts
IPOPT in primal and dual variables.
"""
from __future__ import annotations

import time
from collections import OrderedDict
from dataclasses import dataclass
from typing import Callable

import casadi as ca
import numpy as np

from dynamics.errors import InputError, keyboard_interrupts

from .blocks import Block, BlockNlp

__all__ = ["PathConstraint", "MinimumTimeProblem", "NlpData", "Multipliers", "CollocationSolution",
           "RadauTranscription", "radau_coefficients", "collocation_residuals", "graded_fractions",
           "envelope_derivative", "capped_ipopt_options", "IPOPT_OPTIONS", "RECEDING_WARM_START_OPTIONS",
           "WARM_START_OPTIONS", "StructureCache"]

#: IPOPT's settings for every transcription (quiet; adaptive barrier; 800 iterations at most; MUMPS with the
#: AMD ordering, which factorises this banded KKT system ~25 % faster than the default, same iterates).
IPOPT_OPTIONS = {"print_level": 0, "sb": "yes", "tol": 1e-7, "acceptable_tol": 1e-5, "max_iter": 800,
                 "mu_strategy": "adaptive", "mumps_pivot_order": 0}

#: What IPOPT adds on a primal-dual warm start: start from the given point and multipliers, with a small
#: barrier and hardly any push off the bounds (the neighbour's active set is the guess); bench/README.md.
#: A warm start that needs more than 60 iterations is not warm: it stops and the caller starts cold.
WARM_START_OPTIONS = {"warm_start_init_point": "yes", "mu_init": 1e-6, "warm_start_bound_push": 1e-9,
                      "warm_start_mult_bound_push": 1e-9, "warm_start_slack_bound_push": 1e-9, "max_iter": 60}
#: The same for a receding horizon (a re-plan from the plan it replaces, shifted in time): the shift moves the
#: active set, so a moderate barrier and push (the re-plans' worst cases took 11 iterations where the
#: neighbour's options took 16, the medians equal; docs/real_time.md). From a start that close, MUMPS needs
#: neither its permutation nor its scaling of the KKT system and IPOPT no residual check of each step (the
#: same iterates to ~1e-8, each cheaper; docs/real_time.md).
RECEDING_WARM_START_OPTIONS = {**WARM_START_OPTIONS, "mu_init": 1e-4, "warm_start_bound_push": 1e-3,
                               "warm_start_mult_bound_push": 1e-3, "warm_start_slack_bound_push": 1e-3,
                               "mumps_permuting_scaling": 0, "mumps_scaling": 0, "fast_step_computation": "yes"}


class StructureCache:
    """The most recently used objects built for a structure (an NLP of a mesh and problem structure), by key; bounded,
    since each may hold tens of MB.

    Parameters
    ----------
    maxsize : int
        The objects kept; the least recently used goes first.
    """

    def __init__(self, maxsize: int = 8) -> None:
        self.maxsize, self._items = maxsize, OrderedDict()

    def __contains__(self, key: tuple) -> bool:
        return key in self._items

    def get(self, key: tuple, build: Callable[[], object]):
        """The object of key, built by build() if not kept (the least recently used dropped beyond maxsize)."""
        if key in self._items:
            self._items.move_to_end(key)
        else:
            self._items[key] = build()
            while len(self._items) > self.maxsize:
                self._items.popitem(last=False)
        return self._items[key]


class StructureError(InputError):
    """A problem does not fit a transcription built for another structure."""


@dataclass(frozen=True)
class PathConstraint:
    """A named constraint lower <= fn(x, u, p) <= upper at every collocation point; scale for IPOPT.

    Parameters
    ----------
    name : str
        The constraint's name.
    fn : casadi.Function
        (x, u, p) -> the constrained scalar, in unit.
    lower, upper : float
        Bounds on fn, in unit (±inf: none).
    scale : float
        Typical size of fn, in unit: IPOPT sees fn / scale.
    unit : str
        Unit of fn and its bounds.
    """

    name: str
    fn: ca.Function  # (x, u, p) -> scalar
    lower: float
    upper: float
    scale: float
    unit: str = ""


@dataclass(frozen=True)
class MinimumTimeProblem:
    """min T + regularisation, s.t. xdot = f(x, u, p), x(0) = x0, terminal(x(T), p) within its bounds.

    Also the variable bounds and the path constraints; p (`parameters`) is numeric here and symbolic in the NLP.
    Units are the dynamics' (SI for the lowering).

    Parameters
    ----------
    dynamics : casadi.Function
        (x, u, p) -> xdot.
    parameters : ndarray
        The numeric parameter vector p.
    x0 : ndarray
        The initial state, (nx,).
    terminal : casadi.Function
        (x, p) -> vector, kept within [terminal_lower, terminal_upper] at T (default: = 0).
    terminal_scale : ndarray
        Typical sizes of the terminal vector's entries (IPOPT sees terminal / terminal_scale).
    x_scale : ndarray
        State scales, (nx,): x = x_scale · x_hat.
    u_scale : ndarray
        Control scales, (nu,).
    x_lower, x_upper : ndarray
        State bounds, (nx,) (±inf: none).
    u_lower, u_upper : ndarray
        Control bounds, (nu,).
    path : tuple of PathConstraint
        Path constraints, enforced at every collocation point.
    time_bounds_s : tuple of float
        (lowest, highest) final time T [s].
    control_smoothing : float
        Weight [s] of Σ (Δu / u_scale)² added to T.
    terminal_lower, terminal_upper : ndarray or None
        Bounds on the terminal vector; None: 0.
    """

    dynamics: ca.Function  # (x, u, p) -> xdot
    parameters: np.ndarray
    x0: np.ndarray
    terminal: ca.Function  # (x, p) -> vector, kept within [terminal_lower, terminal_upper] (default: = 0)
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


@dataclass(frozen=True)
class NlpData:
    """The numbers a problem gives its transcription at solve time: NLP parameters and (scaled) bounds.

    Parameters
    ----------
    p : ndarray
        NLP parameters: the model parameters, the state scales, the control scales.
    lbx, ubx : ndarray
        Bounds on the scaled variables (T, node states, collocation states, controls).
    lbg, ubg : ndarray
        Bounds on the constraints (collocation, continuity, path / scale, terminal / scale).
    """

    p: np.ndarray
    lbx: np.ndarray
    ubx: np.ndarray
    lbg: np.ndarray
    ubg: np.ndarray


@dataclass(frozen=True)
class Multipliers:
    """IPOPT's Lagrange multipliers at the answer (CasADi's signs: positive on an active upper bound).

    Parameters
    ----------
    lam_x : ndarray
        Multipliers of the variable bounds.
    lam_g : ndarray
        Multipliers of the constraints.
    lam_p : ndarray
        Sensitivities of the Lagrangian to the NLP parameters.
    """

    lam_x: np.ndarray
    lam_g: np.ndarray
    lam_p: np.ndarray


@dataclass
class CollocationSolution:
    """IPOPT's answer on the collocation grid, with dense sampling of the state polynomials.

    N intervals, d Radau points, nx states, nu controls; units the problem's (SI for the lowering).

    Parameters
    ----------
    final_time_s : float
        The final time T [s].
    fractions : ndarray
        Interval lengths as fractions of T (sum 1), (N,).
    tau : ndarray
        Radau points in (0, 1], (d,).
    x_nodes : ndarray
        States at the interval boundaries, (N+1, nx).
    x_colloc : ndarray
        States at the collocation points, (N, d, nx).
    u : ndarray
        Control on each interval, (N, nu).
    success : bool
        IPOPT converged.
    status : str
        IPOPT's return status.
    iterations : int
        IPOPT iterations.
    solve_time_s : float
        Wall time of the IPOPT call [s].
    build_time_s : float
        Wall time of building the transcription [s].
    constraint_violation : float
        Largest violation of a (scaled) bound or constraint.
    path_values : dict of str to ndarray
        Each path constraint's values at the collocation points, (N, d), in its unit.
    objective : float
        The objective, T plus the control smoothing [s].
    w : ndarray
        The scaled variable vector (a warm start on the same transcription).
    data : NlpData
        The numbers it was solved with.
    multipliers : Multipliers
        IPOPT's multipliers at the answer.
    warm_started : bool
        IPOPT started from multipliers too (`RadauTranscription.solve` with multipliers).
    """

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
    path_values: dict[str, np.ndarray]  # name -> (N, d)
    objective: float
    w: np.ndarray  # the scaled variable vector (a warm start on the same transcription)
    data: NlpData  # the numbers it was solved with
    multipliers: Multipliers
    warm_started: bool = False

    @property
    def t_nodes_s(self) -> np.ndarray:
        """(N+1,) times [s] of the interval boundaries."""
        return self.final_time_s * np.concatenate([[0.0], np.cumsum(self.fractions)])

    @property
    def t_colloc_s(self) -> np.ndarray:
        """(N, d) times of the collocation points."""
        return self.t_nodes_s[:-1, None] + self.final_time_s * self.fractions[:, None] * self.tau[None, :]

    def sample(self, t_s: np.ndarray) -> np.ndarray:
        """States at times t_s from the collocation polynomials (Lagrange interpolation per interval).

        Parameters
        ----------
        t_s : ndarray
            Times [s], clipped to [0, T].

        Returns
        -------
        ndarray
            (n, nx) states.
        """
        t_s = np.clip(np.atleast_1d(np.asarray(t_s, dtype=float)), 0.0, self.final_time_s)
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

    def control(self, t_s: np.ndarray) -> np.ndarray:
        """The piecewise-constant control at times t_s, (n, nu).

        Parameters
        ----------
        t_s : ndarray
            Times [s].

        Returns
        -------
        ndarray
            (n, nu) controls, each its interval's.
        """
        t_s = np.atleast_1d(np.asarray(t_s, dtype=float))
        k = np.clip(np.searchsorted(self.t_nodes_s, t_s, side="right") - 1, 0, self.u.shape[0] - 1)
        return self.u[k]


def capped_ipopt_options(start_options: dict, max_iterations: int | None, max_wall_time_s: float | None) -> dict:
    """IPOPT's options for a solve: `IPOPT_OPTIONS` with a start's options, an iteration cap and a wall-time budget.

    Parameters
    ----------
    start_options : dict
        The start's IPOPT options (a warm start's; {} for a cold one).
    max_iterations : int or None
        The iteration cap (at most `IPOPT_OPTIONS`' own); None: that one.
    max_wall_time_s : float or None
        IPOPT gives up after this wall time [s]; None: no budget.

    Returns
    -------
    dict
        The options.
    """
    options = {**IPOPT_OPTIONS, **start_options}
    if max_iterations is not None:
        options["max_iter"] = min(options["max_iter"], max_iterations)
    if max_wall_time_s is not None:
        options["max_wall_time"] = float(max_wall_time_s)
    return options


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
    """Interval fractions denser at both ends (where the start and the soft landing happen).

    Parameters
    ----------
    intervals : int
        Number of intervals N.
    end_weight : float
        How much denser the mesh is at the ends than in the middle, less one [-].
    end_width : float
        Width of the dense ends as a fraction of T [-].

    Returns
    -------
    ndarray
        (N,) interval lengths as fractions of T, summing to 1.
    """
    s = (np.arange(intervals) + 0.5) / intervals
    density = 1.0 + end_weight * (np.exp(-s / end_width) + np.exp(-(1.0 - s) / end_width))
    h = 1.0 / density
    return h / h.sum()


def variable_layout(nx: int, nu: int, N: int, d: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Where `RadauTranscription` keeps its variables in w = [T, node states, collocation states, controls].

    Parameters
    ----------
    nx, nu, N, d : int
        States, controls, intervals, Radau points.

    Returns
    -------
    tuple of ndarray
        Indices into w of the node states (N+1, nx), the collocation states (N·d, nx; interval-major) and the
        controls (N, nu); T is w[0].
    """
    node = 1 + nx * np.arange(N + 1)[:, None] + np.arange(nx)
    point = 1 + nx * (N + 1) + nx * np.arange(N * d)[:, None] + np.arange(nx)
    control = 1 + nx * (N + 1) + nx * d * N + nu * np.arange(N)[:, None] + np.arange(nu)
    return node, point, control


def transcription_blocks(problem: MinimumTimeProblem, C: np.ndarray, fractions: np.ndarray, P: ca.MX,
                         layout: tuple[np.ndarray, np.ndarray, np.ndarray]) -> list[Block]:
    """One problem's NLP as blocks (`BlockNlp`), its variables where `layout` says.

    Constraints g = [collocation (N, d, nx), continuity (N, nx), each path constraint at the N·d points,
    terminal]; objective T + control smoothing.

    Parameters
    ----------
    problem : MinimumTimeProblem
        The problem (its functions and sizes; its numbers come at solve time).
    C : ndarray
        Radau differentiation coefficients (`radau_coefficients`).
    fractions : ndarray
        The mesh.
    P : casadi.MX
        Its NLP parameters: model parameters, state scales, control scales.
    layout : tuple of ndarray
        Node, collocation and control indices into w (`variable_layout`); T is w[0].

    Returns
    -------
    list of Block
        The blocks.
    """
    nx, nu, N, d = problem.x0.size, problem.u_scale.size, fractions.size, C.shape[0] - 1
    n_p = problem.parameters.size
    Pm, Xs, Us = P[:n_p], P[n_p:n_p + nx], P[n_p + nx:]
    ps, xs, us, frac = ca.SX.sym("p", n_p), ca.SX.sym("xs", nx), ca.SX.sym("us", nu), ca.SX.sym("frac")
    node, point, control = layout
    n_coll, n_eq = nx * d * N, nx * d * N + nx * N

    # one interval's collocation equations, in units of the state scale; z = [T, x_k, x_1..x_d, u]
    z = ca.SX.sym("z", 1 + nx * (d + 1) + nu)
    X = ca.reshape(z[1:1 + nx * (d + 1)], nx, d + 1) * ca.repmat(xs, 1, d + 1)
    u = z[1 + nx * (d + 1):] * us
    residual = collocation_residuals(C, X, frac * z[0], lambda x: problem.dynamics(x, u, ps), xs)
    interval = Block(ca.Function("interval", [z, frac, ps, xs, us], [residual]),
                     np.hstack([np.zeros((N, 1), int), node[:-1], point.reshape(N, d * nx), control]),
                     (ca.DM(fractions).T, Pm, Xs, Us), np.arange(n_coll).reshape(N, d * nx))

    # Radau: the last point is the interval's end
    pair = ca.SX.sym("pair", 2 * nx)
    continuity = Block(ca.Function("continuity", [pair], [pair[:nx] - pair[nx:]]),
                       np.hstack([node[1:], point[d - 1::d]]), (), n_coll + np.arange(nx * N).reshape(N, nx))

    blocks = [interval, continuity]
    if problem.path:
        xu = ca.SX.sym("xu", nx + nu)
        x, u = xu[:nx] * xs, xu[nx:] * us
        values = ca.vertcat(*[c.fn(x, u, ps) / c.scale for c in problem.path])
        rows = n_eq + d * N * np.arange(len(problem.path)) + np.arange(d * N)[:, None]
        blocks.append(Block(ca.Function("path", [xu, ps, xs, us], [values]),
                            np.hstack([point, np.repeat(control, d, axis=0)]), (Pm, Xs, Us), rows))
    xN = ca.SX.sym("xN", nx)
    terminal = problem.terminal(xN * xs, ps) / ca.DM(problem.terminal_scale)
    n_term = terminal.shape[0]
    blocks.append(Block(ca.Function("terminal", [xN, ps, xs], [terminal]), node[-1:], (Pm, Xs),
                        n_eq + len(problem.path) * d * N + np.arange(n_term)[None, :]))

    T = ca.SX.sym("T")
    blocks.append(Block(ca.Function("final_time", [T], [T]), np.zeros((1, 1), int)))
    if N > 1:
        du = ca.SX.sym("du", 2 * nu)
        smoothing = problem.control_smoothing * ca.sumsqr(du[nu:] - du[:nu])
        blocks.append(Block(ca.Function("smoothing", [du], [smoothing]), np.hstack([control[:-1], control[1:]])))
    return blocks


def problem_numbers(problem: MinimumTimeProblem, N: int, d: int) -> NlpData:
    """A problem's NLP parameters and scaled bounds in `RadauTranscription`'s layout (`variable_layout`).

    Parameters
    ----------
    problem : MinimumTimeProblem
        The problem.
    N, d : int
        Intervals and Radau points of the mesh.

    Returns
    -------
    NlpData
        Its numbers.
    """
    nx = problem.x0.size
    n_eq, n_term = nx * d * N + nx * N, problem.terminal.size1_out(0)
    terminal_scale = np.asarray(problem.terminal_scale, dtype=float)
    lbg, ubg = [np.zeros(n_eq)], [np.zeros(n_eq)]
    for c in problem.path:
        lbg.append(np.full(d * N, c.lower / c.scale))
        ubg.append(np.full(d * N, c.upper / c.scale))
    for bounds, store in ((problem.terminal_lower, lbg), (problem.terminal_upper, ubg)):
        store.append(np.zeros(n_term) if bounds is None else np.asarray(bounds) / terminal_scale)
    x_lo, x_hi = problem.x_lower / problem.x_scale, problem.x_upper / problem.x_scale
    lbx_n, ubx_n = np.tile(x_lo, (N + 1, 1)), np.tile(x_hi, (N + 1, 1))
    lbx_n[0] = ubx_n[0] = problem.x0 / problem.x_scale
    lbx = np.concatenate([[problem.time_bounds_s[0]], lbx_n.ravel(), np.tile(x_lo, d * N),
                          np.tile(problem.u_lower / problem.u_scale, N)])
    ubx = np.concatenate([[problem.time_bounds_s[1]], ubx_n.ravel(), np.tile(x_hi, d * N),
                          np.tile(problem.u_upper / problem.u_scale, N)])
    p = np.concatenate([problem.parameters, problem.x_scale, problem.u_scale])
    return NlpData(p, lbx, ubx, np.concatenate(lbg), np.concatenate(ubg))


class RadauTranscription:
    """The NLP of one problem structure (functions, sizes, switches) on one mesh, built once.

    It is solved for any parameters, scales, bounds and guesses of problems with that structure.

    Parameters
    ----------
    problem : MinimumTimeProblem
        A problem of the structure (its numbers are not kept).
    fractions : ndarray
        The mesh: interval lengths as fractions of T (sum 1).
    degree : int
        Radau points per interval d.
    compiled : bool or None
        Its blocks' derivatives as generated C (`BlockNlp`; built once per structure and kept on disk):
        for an NLP solved many times, as a controller's re-plans; False (the default): CasADi's evaluation.
    """

    def __init__(self, problem: MinimumTimeProblem, fractions: np.ndarray, degree: int = 3,
                 compiled: bool | None = False) -> None:
        t_build = time.perf_counter()
        self.fractions, self.degree = np.asarray(fractions, dtype=float), int(degree)
        self.tau, C = radau_coefficients(degree)
        nx, nu, N, d = problem.x0.size, problem.u_scale.size, self.fractions.size, degree
        n_p = problem.parameters.size
        self.shape = (nx, nu, N, d)
        self.path_names = tuple(c.name for c in problem.path)
        self.path_scales = tuple(float(c.scale) for c in problem.path)
        self.terminal_scale = np.asarray(problem.terminal_scale, dtype=float)
        self.n_parameters = n_p

        P = ca.MX.sym("P", n_p + nx + nu)  # model parameters, state scales, control scales
        w = ca.MX.sym("w", 1 + nx * (N + 1) + nx * d * N + nu * N)  # T, node states, collocation states, controls
        layout = variable_layout(nx, nu, N, d)
        self._blocks = BlockNlp(w, P, transcription_blocks(problem, C, self.fractions, P, layout), compiled,
                                "collocation_blocks")
        self.compiled = self._blocks.compiled  # its derivatives run as generated C
        self._n_eq = nx * d * N + nx * N
        self._n_term = problem.terminal.size1_out(0)
        self._path_slices = [(name, slice(self._n_eq + k * d * N, self._n_eq + (k + 1) * d * N))
                             for k, name in enumerate(self.path_names)]
        self._nlp = {"x": w, "p": P, "f": self._blocks.f, "g": self._blocks.g}
        self.solver = self._solver(IPOPT_OPTIONS)
        self._solvers: dict[tuple, ca.Function] = {(False, None, None): self.solver}
        self.build_time_s = time.perf_counter() - t_build

    def _solver(self, ipopt_options: dict, gradient_multipliers: bool = True) -> ca.Function:
        """IPOPT on this NLP with the blocks' derivatives; without gradient multipliers CasADi differentiates
        nothing itself, so the objective and constraints may be evaluated by the generated blocks."""
        options = {"print_time": False, "calc_lam_x": gradient_multipliers, "calc_lam_p": gradient_multipliers,
                   "no_nlp_grad": not gradient_multipliers, "ipopt": dict(ipopt_options), **self._blocks.solver_options}
        nlp = self._nlp if gradient_multipliers else self._blocks.evaluation
        return ca.nlpsol("min_time", "ipopt", nlp, options)

    def solver_for(self, warm: bool, max_iterations: int | None, max_wall_time_s: float | None = None,
                   receding: bool = False) -> ca.Function:
        """The IPOPT solver for a cold or a primal-dual warm start, with an iteration cap (built once each).

        Parameters
        ----------
        warm : bool
            For a primal-dual warm start (`WARM_START_OPTIONS`).
        max_iterations : int or None
            The iteration cap; None: `IPOPT_OPTIONS`' 800.
        max_wall_time_s : float or None
            IPOPT gives up after this wall time [s] (a real-time budget); None: none.
        receding : bool
            For a re-plan: a warm start from the same problem's earlier solution shifted in time
            (`RECEDING_WARM_START_OPTIONS`), and multipliers that only warm-start the next re-plan (`solve`).

        Returns
        -------
        casadi.Function
            The solver; a controller builds it before its first real-time solve.
        """
        key = (warm, max_iterations, max_wall_time_s, receding)
        if key not in self._solvers:
            warm_options = RECEDING_WARM_START_OPTIONS if receding else WARM_START_OPTIONS
            options = capped_ipopt_options(warm_options if warm else {}, max_iterations, max_wall_time_s)
            self._solvers[key] = self._solver(options, gradient_multipliers=not receding)
        return self._solvers[key]

    def data(self, problem: MinimumTimeProblem) -> NlpData:
        """The NLP parameters and scaled bounds of a problem with this transcription's structure.

        Parameters
        ----------
        problem : MinimumTimeProblem
            A problem of this structure (path constraint names, state and parameter sizes).

        Returns
        -------
        NlpData
            Its NLP parameters and bounds; a problem of another structure raises StructureError.
        """
        nx, nu, N, d = self.shape
        if (tuple(c.name for c in problem.path) != self.path_names or problem.x0.size != nx
                or problem.parameters.size != self.n_parameters):
            raise StructureError("a problem of another structure (states, parameters or path constraints) cannot "
                                 "reuse this transcription")
        return problem_numbers(problem, N, d)

    def guess_from(self, problem: MinimumTimeProblem, final_time_s: float, x_of_t, u_of_t) -> np.ndarray:
        """An initial guess from callables x(t) -> (n, nx) and u(t) -> (n, nu) sampled on this mesh.

        Parameters
        ----------
        problem : MinimumTimeProblem
            The problem, for its scales.
        final_time_s : float
            The guessed final time T [s].
        x_of_t : callable
            Times (n,) [s] -> states (n, nx).
        u_of_t : callable
            Times (n,) [s] -> controls (n, nu).

        Returns
        -------
        ndarray
            The scaled variable vector.
        """
        t_nodes = final_time_s * np.concatenate([[0.0], np.cumsum(self.fractions)])
        t_coll = (t_nodes[:-1, None] + final_time_s * self.fractions[:, None] * self.tau[None, :]).ravel()
        t_mid = 0.5 * (t_nodes[:-1] + t_nodes[1:])
        return np.concatenate([[final_time_s], (x_of_t(t_nodes) / problem.x_scale).ravel(),
                               (x_of_t(t_coll) / problem.x_scale).ravel(), (u_of_t(t_mid) / problem.u_scale).ravel()])

    def guess_from_solution(self, problem: MinimumTimeProblem, previous: CollocationSolution) -> np.ndarray:
        """Warm start from a neighbouring solution: its variables on the same mesh, else its polynomials sampled.

        Parameters
        ----------
        problem : MinimumTimeProblem
            The problem, for its scales.
        previous : CollocationSolution
            The neighbouring solution.

        Returns
        -------
        ndarray
            The scaled variable vector on this mesh.
        """
        same_mesh = previous.fractions.shape == self.fractions.shape and np.array_equal(
            previous.fractions, self.fractions) and previous.tau.size == self.tau.size
        if same_mesh:
            nx = self.shape[0]
            return np.concatenate([[previous.final_time_s], (previous.x_nodes / problem.x_scale).ravel(),
                                   (previous.x_colloc.reshape(-1, nx) / problem.x_scale).ravel(),
                                   (previous.u / problem.u_scale).ravel()])
        return self.guess_from(problem, previous.final_time_s, previous.sample, previous.control)

    def warm_multipliers(self, previous: CollocationSolution) -> Multipliers | None:
        """A neighbouring solution's multipliers, when it was solved on this mesh (else None: no dual warm start).

        Parameters
        ----------
        previous : CollocationSolution
            The neighbouring solution.

        Returns
        -------
        Multipliers or None
            Its multipliers, if they fit this NLP's variables and constraints.
        """
        lam = previous.multipliers
        if lam.lam_x.size != self.solver.size1_in("x0") or lam.lam_g.size != self.solver.size1_in("lam_g0"):
            return None
        same_mesh = previous.fractions.shape == self.fractions.shape and np.array_equal(previous.fractions,
                                                                                        self.fractions)
        return lam if same_mesh else None

    def shifted_multipliers(self, previous: CollocationSolution, offset_s: float, final_time_s: float
                            ) -> Multipliers | None:
        """A solution's multipliers moved with its primal guess: the rest of it from offset_s on, over final_time_s.

        Each interval of the new horizon takes the multipliers of the old interval its midpoint falls in (its
        collocation, continuity and path rows and its variables' bounds); the terminal rows keep theirs and T's
        bound none. For a re-plan a little later on the same mesh (a receding horizon), a primal-dual warm start.

        Parameters
        ----------
        previous : CollocationSolution
            The solution, on this transcription's mesh.
        offset_s : float
            How far into it the new horizon starts [s].
        final_time_s : float
            The new horizon's guessed length [s].

        Returns
        -------
        Multipliers or None
            The moved multipliers; None if previous was solved on another mesh.
        """
        lam = self.warm_multipliers(previous)
        if lam is None:
            return None
        nx, nu, N, d = self.shape
        cum = np.concatenate([[0.0], np.cumsum(self.fractions)])
        middle = offset_s + final_time_s * 0.5 * (cum[:-1] + cum[1:])
        old = np.clip(np.searchsorted(previous.t_nodes_s, middle, side="right") - 1, 0, N - 1)  # (N,)
        node, point, control = variable_layout(nx, nu, N, d)
        lam_x = np.zeros_like(lam.lam_x)
        nodes_from = np.concatenate([old, [N]])
        lam_x[node.ravel()] = lam.lam_x[node[nodes_from].ravel()]
        points = point.reshape(N, d * nx)
        lam_x[points.ravel()] = lam.lam_x[points[old].ravel()]
        lam_x[control.ravel()] = lam.lam_x[control[old].ravel()]
        rows = [np.arange(nx * d * N).reshape(N, d * nx), nx * d * N + np.arange(nx * N).reshape(N, nx)]
        for k in range(len(self.path_names)):
            rows.append(self._n_eq + k * d * N + np.arange(d * N).reshape(N, d))
        lam_g = lam.lam_g.copy()  # the terminal rows keep theirs
        for r in rows:
            lam_g[r.ravel()] = lam.lam_g[r[old].ravel()]
        return Multipliers(lam_x, lam_g, lam.lam_p)

    def solve(self, guess: np.ndarray, problem: MinimumTimeProblem, multipliers: Multipliers | None = None,
              max_iterations: int | None = None, max_wall_time_s: float | None = None,
              receding: bool = False) -> CollocationSolution:
        """Run IPOPT from a guess (see guess_from*) on the numbers of `problem`.

        With multipliers, a primal-dual warm start (`WARM_START_OPTIONS`, at most 60 iterations); a caller
        whose warm start fails starts cold (`MinimumTimeLowering.solve` does).

        Parameters
        ----------
        guess : ndarray
            The scaled variable vector to start from (`guess_from`, `guess_from_solution`).
        problem : MinimumTimeProblem
            A problem of this transcription's structure.
        multipliers : Multipliers or None
            The multipliers to start from (`warm_multipliers`); None: IPOPT's own initial multipliers.
        max_iterations : int or None
            Give up after this many IPOPT iterations (fewer than `IPOPT_OPTIONS`' 800); None: no cap.
        max_wall_time_s : float or None
            Give up after this wall time [s]; None: no limit.
        receding : bool
            A re-plan (`solver_for`): the multipliers given are the same problem's earlier ones shifted in time
            (`shifted_multipliers`), those returned IPOPT's own bound multipliers as lam_x and no lam_p (NaN), where
            otherwise lam_x = -∇ₓL and lam_p = -∇ₚL are evaluated after the solve (for `envelope_derivative`).

        Returns
        -------
        CollocationSolution
            IPOPT's answer, whether or not it converged (see its success and status).
        """
        data = self.data(problem)
        arguments = dict(x0=guess, p=data.p, lbx=data.lbx, ubx=data.ubx, lbg=data.lbg, ubg=data.ubg)
        t0 = time.perf_counter()
        warm_started = multipliers is not None
        solver = self.solver_for(warm_started, max_iterations, max_wall_time_s, receding)
        if warm_started:
            arguments.update(lam_x0=multipliers.lam_x, lam_g0=multipliers.lam_g)
        with keyboard_interrupts():  # IPOPT would report Ctrl-C as an ordinary failure
            result = solver(**arguments)
        stats = solver.stats()
        iterations = int(stats["iter_count"])
        solve_time = time.perf_counter() - t0
        multipliers = Multipliers(*(np.array(result[k]).ravel() for k in ("lam_x", "lam_g", "lam_p")))
        return self.solution(np.array(result["x"]).ravel(), np.array(result["g"]).ravel(), float(result["f"]),
                             multipliers, data, bool(stats["success"]), str(stats["return_status"]), iterations,
                             solve_time, warm_started)

    def solution(self, w: np.ndarray, g: np.ndarray, objective: float, multipliers: Multipliers, data: NlpData,
                 success: bool, status: str, iterations: int, solve_time_s: float,
                 warm_started: bool) -> CollocationSolution:
        """A solver's answer on this NLP (its variables, constraints and multipliers) as a `CollocationSolution`.

        Parameters
        ----------
        w, g : ndarray
            The scaled variables and the constraints at the answer.
        objective : float
            The objective there [s].
        multipliers : Multipliers
            The multipliers there.
        data : NlpData
            The numbers it was solved with (the scales are in its parameters).
        success, status, iterations, solve_time_s, warm_started
            The solver's outcome, as `CollocationSolution` keeps them.

        Returns
        -------
        CollocationSolution
            The answer in physical units, with its constraint violation and path values.
        """
        nx, nu, N, d = self.shape
        n_p = self.n_parameters
        x_scale, u_scale = data.p[n_p:n_p + nx], data.p[n_p + nx:]
        node, point, control = variable_layout(nx, nu, N, d)
        violation = float(max(np.max(data.lbg - g, initial=0.0), np.max(g - data.ubg, initial=0.0),
                              np.max(data.lbx - w, initial=0.0), np.max(w - data.ubx, initial=0.0)))
        path_values = {name: g[s].reshape(N, d) * scale for (name, s), scale in zip(self._path_slices, self.path_scales)}
        return CollocationSolution(
            final_time_s=float(w[0]), fractions=self.fractions, tau=self.tau, x_nodes=w[node] * x_scale,
            x_colloc=w[point].reshape(N, d, nx) * x_scale, u=w[control] * u_scale, success=success, status=status,
            iterations=iterations, solve_time_s=solve_time_s, build_time_s=self.build_time_s,
            constraint_violation=violation, path_values=path_values, objective=objective, w=w, data=data,
            multipliers=multipliers, warm_started=warm_started)


def envelope_derivative(solution: CollocationSolution, plus: NlpData, minus: NlpData, step: float) -> float:
    """dV*/dθ of the optimal objective V* for a quantity θ on which the NLP's numbers depend (envelope theorem).

    V* moves as the Lagrangian does with the NLP parameters and the bounds its multipliers hold,
    V*' = -λ_p·p' - Σ λ_x·(active bound)' - Σ λ_g·(active bound)'. The numbers are cheap; no NLP is solved.

    Parameters
    ----------
    solution : CollocationSolution
        The optimum, with its multipliers.
    plus, minus : NlpData
        The NLP's numbers at θ + step/2 and θ - step/2.
    step : float
        The step in θ, in θ's unit.

    Returns
    -------
    float
        dV*/dθ [objective unit (s) per unit of θ].
    """
    lam = solution.multipliers
    total = -float(np.dot(lam.lam_p, (plus.p - minus.p) / step))
    for mult, (lo_p, lo_m), (hi_p, hi_m) in ((lam.lam_x, (plus.lbx, minus.lbx), (plus.ubx, minus.ubx)),
                                             (lam.lam_g, (plus.lbg, minus.lbg), (plus.ubg, minus.ubg))):
        upper = mult > 0  # CasADi: positive multiplier on an active upper bound, negative on a lower one
        bound_p, bound_m = np.where(upper, hi_p, lo_p), np.where(upper, hi_m, lo_m)
        finite = np.isfinite(bound_p) & np.isfinite(bound_m) & (mult != 0)
        total -= float(np.dot(mult[finite], (bound_p[finite] - bound_m[finite]) / step))
    return total + 0.0  # never -0.0
