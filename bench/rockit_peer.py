"""The minimum-time lowering in rockit (issue 10): the same problem, transcribed by rockit, timed beside ours.

rockit-meco is an optional benchmark dependency (`pip install rockit-meco`), never a runtime one: nothing
outside bench/ imports this module, and `available()` says whether rockit can be imported.
`python bench/rockit_peer.py` prints the side-by-side (`side_by_side`); bench/run.py can store its dict.

The rockit problem is built from the same `MinimumTimeProblem` object as ours (`MinimumTimeLowering.problem()`),
so the model is literally the same CasADi Function:

- free final time T (`FreeTime`), T within the problem's time bounds;
- `DirectCollocation(N, M=1, degree, scheme="radau")` on our mesh: a `FunctionGrid` whose normalised grid
  points are the cumulative sums of our interval fractions (`graded_fractions(150)`), the control piecewise
  constant (rockit's default, order 0);
- x(0) = x0; the state bounds at every node and collocation point (rockit's grids "control" and
  "integrator_roots"), the control bounds on every interval; every path constraint at every collocation point
  ("integrator_roots"), divided by its scale; the terminal function at T divided by its scale, within its bounds;
- the model parameters, x0 and every finite bound are `ocp.parameter`s, so that one NLP serves every problem
  of the structure (`set_problem`), as ours does;
- objective T + control_smoothing · Σ ((u_{k+1} − u_k) / u_scale)² (`ocp.sum` of `ocp.next`);
- variable scaling through rockit's `scale=` of `ocp.state` and `ocp.control` (x = x_scale · x_hat);
- IPOPT with `IPOPT_OPTIONS` (print_level 0) and CasADi's `expand`, as ours;
- the initial guess of `MinimumTimeLowering.solve()`: the simulated kinematic trapezoid, T its duration,
  the states at every node and collocation point, the control at each interval's midpoint (the same numbers
  as ours to 1e-15).

What rockit does not let us make identical (none moves the optimum: T agrees with ours to ~1e-12):

- Collocation equations. Ours are h · (Σ_r C_rj X_r / h − f) / x_scale per interval of length h; rockit's are
  (Σ_r C_rj X_r / h − f) / s with one s per state (`set_der(..., scale=s)`): we take s = x_scale / h_nominal,
  h_nominal = nominal T / N, the same equations scaled by a constant instead of by h (IPOPT takes 10
  iterations from the trapezoid instead of our 11).
- Constraint scales. The path and terminal constraints are divided by their scales in the expressions, not
  with rockit's `subject_to(..., scale=)`, which prints every scaled inequality's expression (rockit 0.6.7).
- Bounds. rockit states every bound as a constraint; CasADi's `detect_simple_bounds` turns those on a single
  variable back into variable bounds, so that IPOPT sees our NLP: the same variables, bounds and inequality
  constraints, except that the terminal drum speed and span-rate equalities (ours: constraints) become fixed
  variables too.
- Scales are numbers of the build (ours: NLP parameters), so a neighbouring problem keeps the build's scales.
- rockit has no way to hand IPOPT multipliers: its warm starts are primal (`WARM_STARTS`); ours by default
  also starts from the neighbour's multipliers (`RadauTranscription.warm_multipliers`).
"""
from __future__ import annotations

import importlib.util
import json
import statistics
import subprocess
import sys
import time
from dataclasses import dataclass
from typing import Callable

import casadi as ca
import numpy as np

from ocp.collocation import IPOPT_OPTIONS, MinimumTimeProblem

__all__ = ["available", "Guess", "trapezoid_guess", "RockitPeer", "build", "set_problem", "set_guess", "solve",
           "solve_cold", "solution_guess", "WARM_STARTS", "solve_warm", "cold_figures", "cold_in_fresh_process",
           "side_by_side"]


def available() -> bool:
    """Whether rockit (PyPI package rockit-meco) can be imported."""
    return importlib.util.find_spec("rockit") is not None


@dataclass(frozen=True)
class Guess:
    """An initial guess as functions of time, as ours takes it (`RadauTranscription.guess_from`).

    Parameters
    ----------
    final_time_s : float
        The guessed final time T [s].
    x_of_t : callable
        Times (n,) [s] -> states (n, nx).
    u_of_t : callable
        Times (n,) [s] -> controls (n, nu).
    """

    final_time_s: float
    x_of_t: Callable[[np.ndarray], np.ndarray]
    u_of_t: Callable[[np.ndarray], np.ndarray]


class _GuessRecorder:
    """Stands in for a transcription in `MinimumTimeLowering.guess`: keeps the guess as functions of time."""

    @staticmethod
    def guess_from(problem: MinimumTimeProblem, final_time_s: float, x_of_t, u_of_t) -> Guess:
        return Guess(float(final_time_s), x_of_t, u_of_t)


def trapezoid_guess(lowering) -> Guess:
    """The initial guess `lowering.solve()` starts from (the simulated kinematic trapezoid), by its own code.

    Parameters
    ----------
    lowering : ocp.MinimumTimeLowering
        The problem.

    Returns
    -------
    Guess
        Its final time and its state and control as functions of time.
    """
    return lowering.guess(_GuessRecorder(), lowering.problem(), "trapezoid")


def _bound_pairs(problem: MinimumTimeProblem) -> list[tuple[float, float]]:
    """Every (lower, upper) of the problem in a fixed order, in the units IPOPT sees (divided by the scales):
    T, the controls, the states, the path constraints, the terminal entries."""
    n_terminal = problem.terminal_scale.size
    t_lower = np.zeros(n_terminal) if problem.terminal_lower is None else np.asarray(problem.terminal_lower)
    t_upper = np.zeros(n_terminal) if problem.terminal_upper is None else np.asarray(problem.terminal_upper)
    return ([tuple(problem.time_bounds_s)]
            + list(zip(problem.u_lower / problem.u_scale, problem.u_upper / problem.u_scale))
            + list(zip(problem.x_lower / problem.x_scale, problem.x_upper / problem.x_scale))
            + [(c.lower / c.scale, c.upper / c.scale) for c in problem.path]
            + list(zip(t_lower / problem.terminal_scale, t_upper / problem.terminal_scale)))


def _bound_kind(lower: float, upper: float) -> str:
    """How a pair of bounds is stated: "==", "<=<=", ">=", "<=" or "" (none)."""
    if lower == upper:
        return "=="
    return {(True, True): "<=<=", (True, False): ">=", (False, True): "<=", (False, False): ""}[
        (bool(np.isfinite(lower)), bool(np.isfinite(upper)))]


#: the bound parameters each kind of bound uses: the lower one, the upper one or both
_BOUND_SIDES = {"==": (0,), "<=<=": (0, 1), ">=": (0,), "<=": (1,), "": ()}


def _bound_values(pairs: list[tuple[float, float]]) -> np.ndarray:
    """The bounds the pairs' kinds use, in order: the values of the bound parameters."""
    return np.array([pair[side] for pair in pairs for side in _BOUND_SIDES[_bound_kind(*pair)]], dtype=float)


@dataclass
class RockitPeer:
    """A rockit Ocp of one `MinimumTimeProblem` structure on one mesh, transcribed; the last solution, if any.

    Parameters
    ----------
    ocp : rockit.Ocp
        The optimal-control problem (transcribed by `build`).
    x, u : casadi.MX
        rockit's state and control.
    p, x0, bounds : casadi.MX
        rockit parameters: the model parameters, the initial state, the used bounds (`_bound_values`).
    structure : tuple of str
        How each bound is stated (`_bound_kind`): a problem must match it to be solved here.
    fractions : ndarray
        The mesh: interval lengths as fractions of T (sum 1).
    degree : int
        Radau points per interval.
    transcribe_s : float
        Wall time [s] of declaring and transcribing the Ocp (the NLP solver is created at the first solve).
    solver_setup_s : float or None
        Wall time [s] the first solve spent before IPOPT (CasADi creating and expanding the NLP solver).
    solution : rockit.solution.OcpSolution or None
        The last solution (converged or not).
    """

    ocp: object
    x: ca.MX
    u: ca.MX
    p: ca.MX
    x0: ca.MX
    bounds: ca.MX
    structure: tuple[str, ...]
    fractions: np.ndarray
    degree: int
    transcribe_s: float
    solver_setup_s: float | None = None
    solution: object = None

    @property
    def build_s(self) -> float | None:
        """Wall time [s] of the whole build: transcription and solver set-up (known after the first solve)."""
        return None if self.solver_setup_s is None else self.transcribe_s + self.solver_setup_s


def build(problem: MinimumTimeProblem, fractions: np.ndarray, degree: int = 3,
          nominal_time_s: float | None = None) -> RockitPeer:
    """Declare the problem in rockit on our mesh and transcribe it (see the module docstring for the mapping).

    The model parameters, the initial state and the bounds are rockit parameters (`set_problem` sets them for
    another problem of the structure); the scales are the numbers of `problem`.

    Parameters
    ----------
    problem : MinimumTimeProblem
        The problem, as ours solves it.
    fractions : ndarray
        The mesh: interval lengths as fractions of T (sum 1).
    degree : int
        Radau points per interval.
    nominal_time_s : float or None
        T [s] for the first guess of T and for the scale of the collocation equations; None: the geometric
        mean of the problem's time bounds.

    Returns
    -------
    RockitPeer
        The transcribed Ocp (its NLP solver is created at the first solve).
    """
    from rockit import DirectCollocation, FreeTime, Ocp
    from rockit.sampling_method import FunctionGrid

    t_start = time.perf_counter()
    fractions = np.asarray(fractions, dtype=float)
    intervals = fractions.size
    if nominal_time_s is None:
        nominal_time_s = float(np.sqrt(problem.time_bounds_s[0] * problem.time_bounds_s[1]))
    nx, nu = problem.x0.size, problem.u_scale.size
    grid_points = np.concatenate([[0.0], np.cumsum(fractions)])
    grid_points[-1] = 1.0
    pairs = _bound_pairs(problem)
    structure = tuple(_bound_kind(*pair) for pair in pairs)

    ocp = Ocp(T=FreeTime(nominal_time_s))
    x = ocp.state(nx, scale=ca.DM(problem.x_scale))
    u = ocp.control(nu, scale=ca.DM(problem.u_scale))
    p, x0, bounds = (ocp.parameter(n) for n in (problem.parameters.size, nx, _bound_values(pairs).size))
    ocp.set_der(x, problem.dynamics(x, u, p), scale=ca.DM(problem.x_scale * intervals / nominal_time_s))

    # what each pair of `_bound_pairs` bounds, and where (the states: at every node and collocation point)
    nodes_and_roots = ({"grid": "control"}, {"grid": "integrator_roots"})
    terminal = ocp.at_tf(problem.terminal(x, p))
    constrained = ([(ocp.T, ({},))]
                   + [(u[i] / problem.u_scale[i], ({"grid": "control", "include_last": False},)) for i in range(nu)]
                   + [(x[i] / problem.x_scale[i], nodes_and_roots) for i in range(nx)]
                   + [(c.fn(x, u, p) / c.scale, ({"grid": "integrator_roots"},)) for c in problem.path]
                   + [(terminal[k] / problem.terminal_scale[k], ({},)) for k in range(problem.terminal_scale.size)])
    used = 0
    for (expr, grids), kind in zip(constrained, structure):
        sides = dict(zip(_BOUND_SIDES[kind], (bounds[used + k] for k in range(len(_BOUND_SIDES[kind])))))
        used += len(sides)
        for where in grids:
            _bound(ocp, expr, kind, sides, where)
    ocp.subject_to(ocp.at_t0(x) == x0, scale=ca.DM(problem.x_scale))

    u_step = (ocp.next(u) - u) / ca.DM(problem.u_scale)  # 0 on the last interval (rockit's next of the last u)
    ocp.add_objective(ocp.T + problem.control_smoothing * ocp.sum(ca.sumsqr(u_step), grid="control"))

    ocp.method(DirectCollocation(N=intervals, M=1, degree=degree, scheme="radau",
                                 grid=FunctionGrid(lambda n: list(grid_points))))
    ocp.solver("ipopt", {"expand": True, "print_time": False, "record_time": True, "detect_simple_bounds": True,
                         "ipopt": dict(IPOPT_OPTIONS)})
    peer = RockitPeer(ocp, x, u, p, x0, bounds, structure, fractions, int(degree), 0.0)
    set_problem(peer, problem)
    ocp.gist  # any query of the transcribed problem transcribes it (rockit transcribes lazily)
    peer.transcribe_s = time.perf_counter() - t_start
    return peer


def _bound(ocp, expr: ca.MX, kind: str, sides: dict, where: dict) -> None:
    """State expr's bounds of a kind (`_bound_kind`) with the bound parameters sides {0: lower, 1: upper}."""
    if kind == "==":
        ocp.subject_to(expr == sides[0], **where)
    elif kind == "<=<=":
        ocp.subject_to(sides[0] <= (expr <= sides[1]), **where)
    elif kind == ">=":
        ocp.subject_to(expr >= sides[0], **where)
    elif kind == "<=":
        ocp.subject_to(expr <= sides[1], **where)


def set_problem(peer: RockitPeer, problem: MinimumTimeProblem) -> None:
    """Solve next for another problem of the peer's structure: its model parameters, initial state and bounds.

    Parameters
    ----------
    peer : RockitPeer
        The built problem.
    problem : MinimumTimeProblem
        The problem (its scales are not used: the peer keeps those it was built with).
    """
    pairs = _bound_pairs(problem)
    if tuple(_bound_kind(*pair) for pair in pairs) != peer.structure:
        raise ValueError("a problem whose bounds are of another structure needs its own rockit build")
    peer.ocp.set_value(peer.p, ca.DM(problem.parameters))
    peer.ocp.set_value(peer.x0, ca.DM(problem.x0))
    peer.ocp.set_value(peer.bounds, ca.DM(_bound_values(pairs)))


def set_guess(peer: RockitPeer, guess: Guess) -> float:
    """Give rockit the guess at our points: T, the states at every node and collocation point, u per interval.

    rockit takes a trajectory guess as an expression of `ocp.t` (for states its numeric form fails in
    DirectCollocation, rockit 0.6.7, and would hold each node's value over the interval): linear interpolants in t / T through the guess at the collocation points
    and at the interval starts (the control: its value at the midpoint, as ours), which rockit evaluates at
    those same points. One `set_initial` call: after transcription rockit re-evaluates every guess given so
    far at each call.

    Parameters
    ----------
    peer : RockitPeer
        The transcribed problem.
    guess : Guess
        T and the state and control as functions of time.

    Returns
    -------
    float
        Wall time [s] of building the interpolants and rockit's set_initial.
    """
    t_start = time.perf_counter()
    T = guess.final_time_s
    s_nodes = np.concatenate([[0.0], np.cumsum(peer.fractions)])
    tau = np.array(ca.collocation_points(peer.degree, "radau"))
    s_colloc = (s_nodes[:-1, None] + peer.fractions[:, None] * tau[None, :]).ravel()
    s_states = np.concatenate([[0.0], s_colloc])  # Radau: the last point of an interval is the next node
    s_mid = 0.5 * (s_nodes[:-1] + s_nodes[1:])
    u_values = guess.u_of_t(T * s_mid)
    x_guess = ca.interpolant("x_guess", "linear", [s_states], guess.x_of_t(T * s_states).ravel())
    u_guess = ca.interpolant("u_guess", "linear", [s_nodes], np.vstack([u_values, u_values[-1:]]).ravel())
    ocp = peer.ocp
    s = ocp.t / ocp.T
    ocp.set_initial(ca.vertcat(ocp.T, peer.x, peer.u), ca.vertcat(T, x_guess(s), u_guess(s)))
    return time.perf_counter() - t_start


def solve(peer: RockitPeer) -> dict:
    """Run IPOPT from the guess rockit holds; the first call also creates the NLP solver (`solver_setup_s`).

    Parameters
    ----------
    peer : RockitPeer
        The transcribed problem, with its guess.

    Returns
    -------
    dict
        solve_s (wall time of `ocp.solve()` [s]), ipopt_s (the IPOPT call [s]), iterations, success, status,
        final_time_s; the solution is kept in `peer.solution` (converged or not).
    """
    ocp = peer.ocp
    t_start = time.perf_counter()
    try:
        solution = ocp.solve()
    except RuntimeError:  # rockit raises when IPOPT does not converge; its last iterate is kept
        solution = ocp.non_converged_solution
    solve_s = time.perf_counter() - t_start
    stats = solution.stats
    ipopt_s = float(stats["t_wall_total"])
    if peer.solver_setup_s is None:
        peer.solver_setup_s = solve_s - ipopt_s
    peer.solution = solution
    return {"solve_s": solve_s, "ipopt_s": ipopt_s, "iterations": int(stats["iter_count"]),
            "success": bool(stats["success"]), "status": str(stats["return_status"]),
            "final_time_s": float(solution.value(ocp.T))}


def solve_cold(problem: MinimumTimeProblem, fractions: np.ndarray, degree: int, guess: Guess
               ) -> tuple[RockitPeer, dict]:
    """Build, set the guess and solve: rockit's cold solve, each step timed.

    Parameters
    ----------
    problem : MinimumTimeProblem
        The problem.
    fractions : ndarray
        The mesh: interval lengths as fractions of T (sum 1).
    degree : int
        Radau points per interval.
    guess : Guess
        The initial guess (`trapezoid_guess`).

    Returns
    -------
    peer : RockitPeer
        The transcribed problem and its solution (for `solve_warm`).
    figures : dict
        build_s (transcribe_s + solver_setup_s), set_guess_s, ipopt_s, total_s (wall time of the three [s]),
        iterations, success, status, final_time_s.
    """
    t_start = time.perf_counter()
    peer = build(problem, fractions, degree, nominal_time_s=guess.final_time_s)
    set_guess_s = set_guess(peer, guess)
    result = solve(peer)
    total_s = time.perf_counter() - t_start
    return peer, {"build_s": peer.build_s, "transcribe_s": peer.transcribe_s,
                  "solver_setup_s": peer.solver_setup_s, "set_guess_s": set_guess_s, "ipopt_s": result["ipopt_s"],
                  "total_s": total_s, **{k: result[k] for k in ("iterations", "success", "status", "final_time_s")}}


def solution_guess(peer: RockitPeer, solution) -> Guess:
    """A solution as a guess: its states through the collocation points, its control per interval.

    Parameters
    ----------
    peer : RockitPeer
        The problem it solved.
    solution : rockit.solution.OcpSolution
        The solution.

    Returns
    -------
    Guess
        Exact at this mesh's points (`set_guess` evaluates it there).
    """
    t_nodes, x_nodes = solution.sample(peer.x, grid="control")
    t_colloc, x_colloc = solution.sample(peer.x, grid="integrator_roots")
    _, u = solution.sample(peer.u, grid="control")
    t_points = np.concatenate([t_nodes[:1], t_colloc])
    x_points = np.vstack([x_nodes[:1], x_colloc])
    u_intervals = np.reshape(u, (t_nodes.size, -1))[:-1]

    def x_of_t(t_s):
        return np.column_stack([np.interp(t_s, t_points, x_points[:, i]) for i in range(x_points.shape[1])])

    def u_of_t(t_s):
        k = np.clip(np.searchsorted(t_nodes, t_s, side="right") - 1, 0, u_intervals.shape[0] - 1)
        return u_intervals[k]

    return Guess(float(solution.value(peer.ocp.T)), x_of_t, u_of_t)


#: how `solve_warm` starts from a solution (primal only: rockit has no way to pass multipliers)
WARM_STARTS = {
    "set_initial": "rockit's API: ocp.set_initial of the solution's states, control and T (set_guess)",
    "opti": "the CasADi Opti stack under rockit (ocp._method.opti): the solution's variables as the initial point",
}


def solve_warm(peer: RockitPeer, previous, warm_start: str = "opti", problem: MinimumTimeProblem | None = None
               ) -> dict:
    """Re-solve from a solution, optionally for another problem of the structure, on the NLP already built.

    Parameters
    ----------
    peer : RockitPeer
        A solved problem.
    previous : rockit.solution.OcpSolution
        The solution to start from (e.g. `peer.solution` after `solve_cold`).
    warm_start : str
        A key of `WARM_STARTS`: ``"set_initial"`` (rockit's API, the route a rockit user has) or ``"opti"``
        (the variable vector handed to the Opti stack rockit builds on: the fastest there is).
    problem : MinimumTimeProblem or None
        Another problem of the structure (`set_problem`); None: the numbers of the last solve.

    Returns
    -------
    dict
        set_guess_s (sampling the solution and setting it), ipopt_s, total_s (wall time of setting the
        numbers and the guess and of the solve [s]),
        iterations, success, status, final_time_s.
    """
    if warm_start not in WARM_STARTS:
        raise ValueError(f"warm_start: one of {list(WARM_STARTS)}, got {warm_start!r}")
    t_start = time.perf_counter()
    if problem is not None:
        set_problem(peer, problem)
    t_guess = time.perf_counter()
    if warm_start == "set_initial":
        set_guess(peer, solution_guess(peer, previous))
    else:
        ca.Opti.set_initial(peer.ocp._method.opti, previous.sol.sol.value_variables())
    set_guess_s = time.perf_counter() - t_guess
    result = solve(peer)
    total_s = time.perf_counter() - t_start
    return {"set_guess_s": set_guess_s, "ipopt_s": result["ipopt_s"], "total_s": total_s,
            **{k: result[k] for k in ("iterations", "success", "status", "final_time_s")}}


# --- side by side with ours ----------------------------------------------------------------------------

SIDES = ("ours", "rockit")
#: the warm re-solve is of a neighbouring bridge, as in bench/run.py's `ocp` benchmark: span mass +2 %
NEIGHBOUR_SPAN_MASS_FACTOR = 1.02

#: a cold solve in a fresh Python process (nothing built or cached by an earlier run), as bench/run.py's COLD_SOLVE
COLD_SCRIPT = """
import json, sys, time
sys.path.insert(0, {bench_dir!r})
t_start = time.perf_counter()
import rockit_peer
if {side!r} == "rockit":
    import rockit
t_import = time.perf_counter()
figures = rockit_peer.cold_figures({side!r})
figures["import_s"] = t_import - t_start
print(json.dumps(figures))
"""


def _ours_guess(transcription, problem: MinimumTimeProblem, guess: Guess) -> tuple[np.ndarray, float]:
    """Our scaled variable vector from a guess, and the wall time [s] it took."""
    t_start = time.perf_counter()
    w = transcription.guess_from(problem, guess.final_time_s, guess.x_of_t, guess.u_of_t)
    return w, time.perf_counter() - t_start


def cold_figures(side: str) -> dict:
    """One cold solve of the default problem by `side` ("ours" or "rockit"), in this process, each step timed.

    Both start from the same trapezoid simulation (`simulate_guess_s`); ours builds its transcription, samples
    the guess on it and runs IPOPT (`RadauTranscription`, without the verifying re-simulation of
    `MinimumTimeLowering.solve`), rockit does `solve_cold`.

    Parameters
    ----------
    side : str
        ``"ours"`` or ``"rockit"``.

    Returns
    -------
    dict
        simulate_guess_s, build_s (rockit: also transcribe_s and solver_setup_s), set_guess_s, ipopt_s, total_s
        (all of them [s]), iterations, success, final_time_s.
    """
    from ocp import MinimumTimeLowering
    from ocp.collocation import graded_fractions

    if side not in SIDES:
        raise ValueError(f"side: one of {SIDES}, got {side!r}")
    lowering = MinimumTimeLowering()
    fractions = graded_fractions(lowering.intervals)
    t_start = time.perf_counter()
    guess = trapezoid_guess(lowering)
    simulate_guess_s = time.perf_counter() - t_start
    problem = lowering.problem()
    if side == "ours":
        transcription = lowering.transcription(fractions)
        w, set_guess_s = _ours_guess(transcription, problem, guess)
        solution = transcription.solve(w, problem)
        figures = {"build_s": transcription.build_time_s, "set_guess_s": set_guess_s,
                   "ipopt_s": solution.solve_time_s, "iterations": solution.iterations,
                   "success": solution.success, "final_time_s": solution.final_time_s}
    else:
        _, result = solve_cold(problem, fractions, lowering.degree, guess)
        figures = {k: result[k] for k in ("build_s", "transcribe_s", "solver_setup_s", "set_guess_s", "ipopt_s",
                                          "iterations", "success", "final_time_s")}
    return {"simulate_guess_s": simulate_guess_s, **figures, "total_s": time.perf_counter() - t_start}


def cold_in_fresh_process(side: str) -> dict:
    """`cold_figures(side)` in a fresh Python process (plus its import_s), as bench/run.py times a cold solve.

    Parameters
    ----------
    side : str
        ``"ours"`` or ``"rockit"``.

    Returns
    -------
    dict
        The figures of `cold_figures` and import_s [s].
    """
    from pathlib import Path

    bench_dir = str(Path(__file__).resolve().parent)
    script = COLD_SCRIPT.format(bench_dir=bench_dir, side=side)
    run = subprocess.run([sys.executable, "-c", script], check=True, capture_output=True, text=True,
                         cwd=Path(bench_dir).parent)
    return json.loads(run.stdout.strip().splitlines()[-1])


def side_by_side(cold_repeats: int = 3, warm_repeats: int = 5) -> dict:
    """Ours against rockit on the default problem, interleaved: cold solves in fresh processes, then warm
    re-solves of a neighbouring bridge from the solution in this process; medians, and rockit / ours ratios
    (> 1: ours is faster).

    Parameters
    ----------
    cold_repeats : int
        Fresh processes per side, alternating ours and rockit.
    warm_repeats : int
        Warm re-solves per side and warm start, interleaved round by round.

    Returns
    -------
    dict
        "cold" figures per side, "warm" figures per case (ours primal-dual and primal only, rockit by each of
        `WARM_STARTS`), "ratios" rockit / ours, the final times' relative spread (cold, warm), rockit's T
        against `MinimumTimeLowering().solve()`'s, the largest difference of the cold solutions' controls
        (scaled), and the settings.
    """
    from ocp import MinimumTimeLowering
    from ocp.collocation import graded_fractions

    cold_runs = {side: [] for side in SIDES}
    for _ in range(cold_repeats):
        for side in SIDES:
            cold_runs[side].append(cold_in_fresh_process(side))
    cold = {side: _medians(runs) for side, runs in cold_runs.items()}

    lowering = MinimumTimeLowering()
    fractions = graded_fractions(lowering.intervals)
    problem = lowering.problem()
    guess = trapezoid_guess(lowering)
    transcription = lowering.transcription(fractions)
    ours = transcription.solve(_ours_guess(transcription, problem, guess)[0], problem)
    reference_final_time_s = lowering.solve().collocation.final_time_s  # verified, mesh refined if need be
    peer, rockit_cold = solve_cold(problem, fractions, lowering.degree, guess)
    base = peer.solution
    _, rockit_u = base.sample(peer.u, grid="control")
    control_difference = float(np.max(np.abs(np.reshape(rockit_u, (fractions.size + 1, -1))[:-1] - ours.u)
                                      / problem.u_scale))
    neighbour = lowering.with_params(lowering.params.replace(m_b=NEIGHBOUR_SPAN_MASS_FACTOR * lowering.params.m_b))
    neighbour_problem = neighbour.problem()

    def ours_warm(multipliers) -> dict:
        t_start = time.perf_counter()
        w = transcription.guess_from_solution(neighbour_problem, ours)
        set_guess_s = time.perf_counter() - t_start
        solution = transcription.solve(w, neighbour_problem, multipliers)
        return {"set_guess_s": set_guess_s, "ipopt_s": solution.solve_time_s,
                "total_s": time.perf_counter() - t_start, "iterations": solution.iterations,
                "success": solution.success, "final_time_s": solution.final_time_s}

    warm_cases = {"ours": lambda: ours_warm(transcription.warm_multipliers(ours)),
                  "ours_primal_only": lambda: ours_warm(None),
                  "rockit_opti": lambda: solve_warm(peer, base, "opti", neighbour_problem),
                  "rockit_set_initial": lambda: solve_warm(peer, base, "set_initial", neighbour_problem)}
    for case in warm_cases.values():  # warm-up: ours builds its primal-dual solver at the first use
        case()
    warm_runs = {name: [] for name in warm_cases}
    for _ in range(warm_repeats):
        for name, case in warm_cases.items():
            warm_runs[name].append(case())
    warm = {name: _medians(runs) for name, runs in warm_runs.items()}

    def spread(runs: dict) -> float:
        final_times = [run["final_time_s"] for side in runs.values() for run in side]
        return (max(final_times) - min(final_times)) / min(final_times)

    return {
        "cold": cold,
        "warm": warm,
        "ratios": {
            "build": cold["rockit"]["build_s"] / cold["ours"]["build_s"],
            "cold_total": cold["rockit"]["total_s"] / cold["ours"]["total_s"],
            "cold_ipopt": cold["rockit"]["ipopt_s"] / cold["ours"]["ipopt_s"],
            "warm_total": warm["rockit_opti"]["total_s"] / warm["ours"]["total_s"],
            "warm_total_primal_only": warm["rockit_opti"]["total_s"] / warm["ours_primal_only"]["total_s"],
            "warm_total_set_initial": warm["rockit_set_initial"]["total_s"] / warm["ours"]["total_s"],
        },
        "final_time_relative_spread": {"cold": spread(cold_runs), "warm": spread(warm_runs)},
        "reference_final_time_s": reference_final_time_s,
        "final_time_vs_reference": rockit_cold["final_time_s"] / reference_final_time_s - 1.0,
        "control_difference": control_difference,
        "all_converged": all(run["success"] for runs in (*cold_runs.values(), *warm_runs.values()) for run in runs),
        "intervals": int(fractions.size),
        "degree": lowering.degree,
        "warm_case": f"the neighbouring bridge (span mass x {NEIGHBOUR_SPAN_MASS_FACTOR}) from the default "
                     "bridge's solution, on its NLP; ours primal-dual (its default) and primal only",
        "warm_starts": WARM_STARTS,
        "statistic": f"medians; cold: {cold_repeats} fresh processes per side, alternating (imports apart, the "
                     f"same trapezoid simulation for both, no verifying re-simulation); warm: {warm_repeats} "
                     "re-solves per case in one process after a warm-up, interleaved round by round",
    }


def _medians(runs: list[dict]) -> dict:
    """Median of every timing [s] over runs; iterations and final time of the last run; all converged?"""
    timings = {k: statistics.median(run[k] for run in runs) for k in runs[0] if k.endswith("_s")
               and k != "final_time_s"}
    return {**timings, "iterations": runs[-1]["iterations"], "final_time_s": runs[-1]["final_time_s"],
            "success": all(run["success"] for run in runs)}


def _print(report: dict) -> None:
    """The side-by-side as a table."""
    print(f"rockit side-by-side: {report['intervals']} intervals, Radau degree {report['degree']}; "
          f"{report['statistic']}")
    columns = ("simulate_guess_s", "build_s", "set_guess_s", "ipopt_s", "total_s")
    print(f"  {'':26s}" + "".join(f"{c:>17s}" for c in columns) + f"{'iterations':>11s}{'T [s]':>16s}")
    for phase in ("cold", "warm"):
        for name, row in report[phase].items():
            cells = "".join(f"{row[c]:17.3f}" if c in row else f"{'':17s}" for c in columns)
            print(f"  {phase + ' ' + name:26s}{cells}{row['iterations']:11d}{row['final_time_s']:16.10f}")
    print("  rockit / ours: " + ", ".join(f"{k} {v:.2f}x" for k, v in report["ratios"].items()))
    spread = report["final_time_relative_spread"]
    print(f"  final times agree to {spread['cold']:.1e} (cold), {spread['warm']:.1e} (warm, relative); rockit's "
          f"T against MinimumTimeLowering().solve()'s {report['reference_final_time_s']:.10f} s: "
          f"{report['final_time_vs_reference']:+.1e}; cold controls differ by {report['control_difference']:.1e} "
          f"(scaled); all converged: {report['all_converged']}")


if __name__ == "__main__":
    if not available():
        sys.exit("rockit is not installed: pip install rockit-meco")
    _print(side_by_side())
