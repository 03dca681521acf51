"""The condensed Radau NLP (`ocp.condensed`) in FATROP's stage order, solved by FATROP, answered in the full space.

Stage k holds its node state and T (and, from stage 1 on, the previous interval's control, so that the control
smoothing stays inside a stage) as FATROP's states, the interval's control as its one control; the interval's
collocation states are the inner Newton solve's. Gap rows first (the next node is the last collocation point, T and
the control carried over), then the stage's own rows (the initial state at stage 0, the path constraints and the
bounded states at the collocation points; the terminal conditions at the last stage). The equations, scales and
bounds are the condensed NLP's, so its optimum is the full-space NLP's; a solve takes and returns the full-space
layout (`CondensedTranscription.answer`: the collocation states the inner solve's, the full-space multipliers).
"""
from __future__ import annotations

import time

import casadi as ca
import numpy as np

from dynamics.errors import keyboard_interrupts

from .blocks import Block
from .collocation import MinimumTimeProblem, Multipliers
from .condensed import (
    BufferedFunction,
    CondensedTranscription,
    compiled_nlp,
    interval_block,
)

__all__ = ["FAILED", "FATROP_COLD_OPTIONS", "FATROP_DEFAULT_MAX_ITER", "FATROP_RECEDING_OPTIONS", "FATROP_TOLERANCE",
           "LATE", "FatropCondensedTranscription", "fatrop_status"]

#: FATROP's barrier and push off the bounds from a re-plan's primal guess (the shifted plan, near the optimum), and how
#: loosely each barrier problem is solved before the barrier falls (barrier_tol_factor: to 300 μ where its default, as
#: IPOPT's, is 10 μ; from so close a start the barrier may fall sooner): fewer iterations than its defaults (mu_init
#: 1e-1) to the same optima, and from a small barrier the first iterations' plans are already near them, which the
#: re-plans' first attempt takes (`controllers.replan.FIRST_ITERATIONS`; docs/real_time.md, the fourth and eighth
#: rounds). FATROP takes no multipliers to start from (its C interface passes a primal guess only).
FATROP_RECEDING_OPTIONS = {"mu_init": 1e-6, "bound_push": 1e-5, "barrier_tol_factor": 300.0}
#: FATROP's convergence tolerance [-]: a tenth of IPOPT's on the full-space NLP (`ocp.collocation.IPOPT_OPTIONS`), where
#: the two stop at the same optimum (at IPOPT's own value FATROP stops measurably short of it; docs/real_time.md).
FATROP_TOLERANCE = 1e-8
#: FATROP's options for an optimum solved cold (from a simulated guess, far from it): its own barrier start and push,
#: and a hundredth of IPOPT's tolerance, the loosest at which its optimum is IPOPT's to IPOPT's own accuracy (at a
#: tenth it stops measurably short; docs/real_time.md, the seventh round).
FATROP_COLD_OPTIONS = {"tolerance": 1e-9}
#: FATROP's default cap on its iterations (its `max_iter` option when none is given).
FATROP_DEFAULT_MAX_ITER = 1000
#: The status of a solve that ran past its wall time (FATROP has no wall-time limit: it is judged after the call).
LATE = "Maximum_WallTime_Exceeded"
#: The status of a solve FATROP ended by an exception (an evaluation error where it cannot shorten its step, as at its
#: start): the answer is the guess, never taken.
FAILED = "FATROP_Exception"



def fatrop_status(flag: int, iterations: int, max_iterations: int | None) -> str:
    """FATROP's return flag as the status the planner's guard reads (IPOPT's name for the same outcome).

    FATROP (1.1.8, in CasADi 3.8.2) returns 0 when it converged and 1 both at its iteration cap and when its
    restoration phase failed; the iterations tell the two apart.

    Parameters
    ----------
    flag : int
        FATROP's ``return_status``.
    iterations : int
        Its ``iter_count``.
    max_iterations : int or None
        The planner's cap (FATROP's `max_iter` one fewer), None for FATROP's default.

    Returns
    -------
    str
        "Solve_Succeeded", "Maximum_Iterations_Exceeded", "Restoration_Failed" or "FATROP_return_flag_<flag>".
    """
    if flag == 0:
        return "Solve_Succeeded"
    cap = FATROP_DEFAULT_MAX_ITER if max_iterations is None else max(int(max_iterations) - 1, 0)
    if flag == 1:
        return "Maximum_Iterations_Exceeded" if iterations >= cap else "Restoration_Failed"
    return f"FATROP_return_flag_{flag}"

class FatropCondensedTranscription(CondensedTranscription):
    """The condensed NLP of a full-space transcription in FATROP's stage order, solved in the full-space layout.

    Parameters
    ----------
    full, problem
        As `CondensedTranscription`'s.
    """

    def __init__(self, full, problem: MinimumTimeProblem) -> None:
        t_build = time.perf_counter()
        self._setup(full, problem)
        nx, nu, N, _ = self.shape
        P_c = self._symbols[1]
        nr, n_p = self.n_rows, problem.parameters.size
        # stage k: x_k, T_k, (u_{k-1} from k = 1), u_k; the last stage x_N, T_N, u_{N-1}
        sizes = [nx + 1 + (nu if k else 0) + (nu if k < N else 0) for k in range(N + 1)]
        start = np.concatenate([[0], np.cumsum(sizes)])
        x_at = start[:N + 1, None] + np.arange(nx)
        T_at = start[:N + 1] + nx
        carried = start[1:N + 1, None] + nx + 1 + np.arange(nu)  # u_{k-1} in stage k ≥ 1
        u_at = (start[:N] + nx + 1 + np.where(np.arange(N) > 0, nu, 0))[:, None] + np.arange(nu)
        w = ca.MX.sym("w", int(start[-1]))
        P = ca.MX.sym("P", P_c.shape[0] + nx)  # the condensed NLP's parameters, then the start (scaled)

        kinds, ng, rows = [], [], {}

        def take(kind: str, count: int) -> np.ndarray:
            kinds.extend([kind] * count)
            return np.arange(len(kinds) - count, len(kinds))

        n_term = problem.terminal.size1_out(0)
        for k in range(N + 1):
            if k < N:
                rows["gap", k] = take("gap", nx + 1 + nu)
            if k == 0:
                rows["initial", k] = take("initial", nx)
            if k < N:
                rows["stage", k] = take("stage", nr - nx)
            else:
                rows["terminal", k] = take("terminal", n_term)
            ng.append((nx if k == 0 else 0) + (nr - nx if k < N else n_term))

        q, guess, slots = self._interval_arguments(P, n_p)
        variables = np.hstack([T_at[:N, None], x_at[:N], u_at, x_at[1:]])
        interval_rows = np.vstack([np.concatenate([rows["gap", k][:nx], rows["stage", k]]) for k in range(N)])
        blocks = [interval_block(self.functions, variables, q, guess, slots, interval_rows, nx)]
        pair = ca.SX.sym("pair", 2 + 2 * nu)  # T_k, T_{k+1}, u_k, u carried into k+1
        blocks.append(Block(ca.Function("carry", [pair], [ca.vertcat(pair[1] - pair[0], pair[2 + nu:] - pair[2:2 + nu])]),
                            np.hstack([T_at[:N, None], T_at[1:, None], u_at, carried]), (),
                            np.vstack([rows["gap", k][nx:] for k in range(N)])))
        x0, x_start = ca.SX.sym("x0", nx), ca.SX.sym("start", nx)
        blocks.append(Block(ca.Function("initial", [x0, x_start], [x0 - x_start]), x_at[:1], (P[-nx:],),
                            rows["initial", 0][None, :]))
        p_sym, xs_sym, xN = ca.SX.sym("p", n_p), ca.SX.sym("xs", nx), ca.SX.sym("xN", nx)
        terminal = problem.terminal(xN * xs_sym, p_sym) / ca.DM(problem.terminal_scale)
        blocks.append(Block(ca.Function("terminal", [xN, p_sym, xs_sym], [terminal]), x_at[N:],
                            (P[:n_p], P[n_p:n_p + nx]), rows["terminal", N][None, :]))
        T = ca.SX.sym("T")
        blocks.append(Block(ca.Function("final_time", [T], [T]), T_at[N:, None]))
        du = ca.SX.sym("du", 2 * nu)
        blocks.append(Block(ca.Function("smoothing", [du], [problem.control_smoothing * ca.sumsqr(du[nu:] - du[:nu])]),
                            np.hstack([carried[:N - 1], u_at[1:]])))
        _, _, native = compiled_nlp("condensed_fatrop", w, P, blocks, self._inner_functions("condensed_fatrop"),
                                    self._sources, self.functions["vjp"])
        self._root, self._adjoint = (BufferedFunction(native[f"condensed_fatrop_{name}"]) for name in ("root", "adjoint"))
        self._nlp = native["condensed_fatrop_nlp"]  # its derivatives the library's (`compiled_nlp`)
        self._structure = {"structure_detection": "manual", "N": N, "nx": [nx + 1] + [nx + 1 + nu] * N,
                           "nu": [nu] * N + [0], "ng": ng, "equality": [kind in ("gap", "initial") for kind in kinds]}
        self._stage_maps(x_at, T_at, carried, u_at, rows, np.array(kinds))
        self._solvers, self._buffered = {}, {}  # the solvers and their buffered calls, by (receding, cap)
        self.build_time_s = time.perf_counter() - t_build

    def _stage_maps(self, x_at, T_at, carried, u_at, rows, kinds) -> None:
        """Where each stage variable and row is in the condensed NLP: from_c (stage variable -> condensed variable;
        a carried control copies its interval's), c_at (condensed variable -> its stage variable), row_from
        (stage row -> condensed row, -1 for the carried copies' and the initial rows), the initial rows."""
        nx, nu, N, _ = self.shape
        node = 1 + nx * np.arange(N + 1)[:, None] + np.arange(nx)
        control = 1 + nx * (N + 1) + nu * np.arange(N)[:, None] + np.arange(nu)
        n_w = int(T_at[-1]) + 1 + nu
        self.from_c = np.zeros(n_w, int)
        self.from_c[x_at.ravel()] = node.ravel()
        self.from_c[T_at] = 0
        self.from_c[u_at.ravel()] = control.ravel()
        self.from_c[carried.ravel()] = control.ravel()
        self.c_at = np.concatenate([[T_at[0]], x_at.ravel(), u_at.ravel()])
        self.carried = carried.ravel()
        nr = self.n_rows
        self.row_from = np.full(kinds.size, -1)
        for k in range(N):
            self.row_from[rows["gap", k][:nx]] = nr * k + np.arange(nx)
            self.row_from[rows["stage", k]] = nr * k + nx + np.arange(nr - nx)
        self.row_from[rows["terminal", N]] = nr * N + np.arange(rows["terminal", N].size)
        self.initial_rows = rows["initial", 0]
        self.first_node = x_at[0]

    def solver_for(self, warm: bool, max_iterations: int | None, max_wall_time_s: float | None = None,
                   receding: bool = True) -> ca.Function:
        """FATROP on the stage-ordered NLP with the re-plans' (or a cold optimum's) options and an iteration cap
        (built once each).

        Parameters
        ----------
        warm, max_wall_time_s
            As `CondensedTranscription.solver_for`'s; neither changes FATROP's solver (no dual start, no wall-time
            limit: `solve`).
        max_iterations : int or None
            The cap on FATROP's iterations (its own `max_iter` one fewer: FATROP takes one more step than it is
            allowed); None: FATROP's default.
        receding : bool
            A re-plan from a shifted plan (`FATROP_RECEDING_OPTIONS`); False: an optimum from a simulated guess
            (`FATROP_COLD_OPTIONS`).

        Returns
        -------
        casadi.Function
            The solver.
        """
        key = (receding, max_iterations)
        if key not in self._solvers:
            options = {"print_level": 0, "tolerance": FATROP_TOLERANCE,
                       **(FATROP_RECEDING_OPTIONS if receding else FATROP_COLD_OPTIONS)}
            if max_iterations is not None:
                options["max_iter"] = max(int(max_iterations) - 1, 0)
            solver = ca.nlpsol("min_time_condensed_fatrop", "fatrop", self._nlp, {
                **self._structure, "print_time": False, "calc_lam_p": False, "fatrop": options})  # not used
            self._solvers[key] = solver
            self._buffered[key] = BufferedFunction(solver, ["x", "f", "lam_x", "lam_g"])
        return self._solvers[key]

    def solve(self, guess: np.ndarray, problem: MinimumTimeProblem, multipliers: Multipliers | None = None,
              max_iterations: int | None = None, max_wall_time_s: float | None = None, receding: bool = True):
        """FATROP on the condensed NLP from a full-space guess, answered in the full-space layout.

        Parameters
        ----------
        guess, problem
            As `CondensedTranscription.solve`'s.
        multipliers : Multipliers or None
            Full-space multipliers of the start: FATROP cannot take them (a primal start either way); the answer
            records whether they were given (`CollocationSolution.warm_started`), as the planner's start.
        max_iterations : int or None
            The iteration cap (`solver_for`); None: FATROP's default.
        max_wall_time_s : float or None
            A solve that took longer [s] is late (`LATE`, not a success): FATROP cannot be stopped on time, its
            iteration cap bounds it; None: no limit.
        receding : bool
            A re-plan's options; False: a cold optimum's (`solver_for`).

        Returns
        -------
        CollocationSolution
            The plan in the full-space layout, as `CondensedTranscription.solve`'s.
        """
        full, data = self.data(problem, guess)
        self.solver_for(multipliers is not None, max_iterations, max_wall_time_s, receding)
        call = self._buffered[receding, max_iterations]
        x_bounds = (problem.x_lower / problem.x_scale, problem.x_upper / problem.x_scale)
        lbx, ubx = data.lbx[self.from_c], data.ubx[self.from_c]
        lbx[self.carried], ubx[self.carried] = -np.inf, np.inf  # the copies: bounded as their originals
        lbx[self.first_node], ubx[self.first_node] = x_bounds  # the start is the initial rows'
        lbg, ubg = np.zeros(self.row_from.size), np.zeros(self.row_from.size)
        mapped = self.row_from >= 0
        lbg[mapped], ubg[mapped] = data.lbg[self.row_from[mapped]], data.ubg[self.row_from[mapped]]
        p = np.concatenate([data.p, problem.x0 / problem.x_scale])
        x0 = guess[self.x_from][self.from_c]
        t0 = time.perf_counter()
        try:
            with keyboard_interrupts():
                w, objective, lam_x, lam_g = call(x0=x0, p=p, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
            stats = call.stats()
            flag, iterations = int(stats["return_status"]), int(stats.get("iter_count", 0))
            status = fatrop_status(flag, iterations, max_iterations)
        except RuntimeError:
            flag, status, iterations = -1, FAILED, 0
            w, objective, lam_x, lam_g = x0, np.nan, np.zeros(x0.size), np.zeros(lbg.size)
        late = max_wall_time_s is not None and time.perf_counter() - t0 > max_wall_time_s
        success = flag == 0 and not late
        status = LATE if late else status
        lam_x_c = np.zeros(self.x_from.size)
        np.add.at(lam_x_c, self.from_c, lam_x)  # T's bound is every stage's: their multipliers sum
        lam_x_c[self.from_c[self.first_node]] = lam_g[self.initial_rows]
        lam_g_c = np.zeros(data.lbg.size)
        lam_g_c[self.row_from[mapped]] = lam_g[mapped]
        lam_c = Multipliers(lam_x_c, lam_g_c, np.full(full.p.size, np.nan))
        return self.answer(w[self.c_at], float(np.squeeze(objective)), lam_c, guess, full, data,
                           (success, status, iterations), t0, multipliers is not None)
