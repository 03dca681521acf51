"""The NMPC's re-plan in condensed (multiple-shooting) Radau form solved by FATROP: a benchmark peer.

Stage k holds its node state and T (and, from stage 1 on, the previous interval's control, so that the control
smoothing stays inside a stage) as FATROP's states, the interval's control as its one control; the interval's
collocation states are the inner Newton solve's (`ocp.condensed`), so a stage has 11-12 states and 1 control where
the full-space peer (`replan_peers.FatropReplan`) has 31 controls. Gap rows first (the next node is the last
collocation point, T and the control carried over), then the stage's own rows (the initial state at stage 0, the
path constraints and the bounded states at the collocation points; the terminal conditions at the last stage).
The equations, scales and bounds are `ocp.collocation`'s, so its optimum is the IPOPT re-plan's (the bench checks
it). Its derivatives are the condensed intervals' generated C.
"""
from __future__ import annotations

import time

import casadi as ca
import numpy as np

from ocp.blocks import Block
from ocp.collocation import MinimumTimeProblem, radau_coefficients, variable_layout
from ocp.condensed import (
    compiled_nlp,
    interval_block,
    interval_library,
    interval_sources,
    take_slots,
)

__all__ = ["FATROP_RECEDING_OPTIONS", "FatropCondensedReplan"]

#: FATROP's barrier and push off the bounds from a re-plan's primal guess (the shifted plan, near the optimum): fewer
#: iterations than its defaults (mu_init 1e-1) to the same optima (FATROP takes no multipliers to start from;
#: measured in docs/real_time.md, third round).
FATROP_RECEDING_OPTIONS = {"mu_init": 1e-4, "bound_push": 1e-3}


class FatropCondensedReplan:
    """One condensed re-plan NLP in FATROP's stage order, solved from a re-plan's inputs in `RadauTranscription`'s
    layout.

    Parameters
    ----------
    problem : MinimumTimeProblem
        A problem of the re-plans' structure.
    fractions : ndarray
        The re-plans' mesh.
    degree : int
        Radau points per interval.
    max_iterations : int
        FATROP's iteration cap.
    """

    def __init__(self, problem: MinimumTimeProblem, fractions: np.ndarray, degree: int = 3,
                 max_iterations: int = 40) -> None:
        t0 = time.perf_counter()
        self.fractions = np.asarray(fractions, dtype=float)
        _, C = radau_coefficients(degree)
        nx, nu, N, d = problem.x0.size, problem.u_scale.size, self.fractions.size, degree
        self.shape = (nx, nu, N, d)
        self.bounded = np.flatnonzero(np.isfinite(problem.x_lower) | np.isfinite(problem.x_upper))
        functions = interval_library(problem, C, self.bounded)
        nr = functions["value"].size1_out(0)
        n_p = problem.parameters.size
        # stage k: x_k, T_k, (u_{k-1} from k = 1), u_k; the last stage x_N, T_N, u_{N-1}
        sizes = [nx + 1 + (nu if k else 0) + (nu if k < N else 0) for k in range(N + 1)]
        start = np.concatenate([[0], np.cumsum(sizes)])
        x_at = start[:N + 1, None] + np.arange(nx)
        T_at = start[:N + 1] + nx
        carried = start[1:N + 1] + nx + 1  # u_{k-1} in stage k ≥ 1
        u_at = start[:N] + nx + 1 + np.where(np.arange(N) > 0, nu, 0)
        w = ca.MX.sym("w", int(start[-1]))
        P = ca.MX.sym("P", n_p + nx + nu + N * d * nx + nx)  # as the condensed IPOPT NLP's, then the start (scaled)

        rows, kinds, ng, row = {}, [], [], 0

        def take(kind: str, count: int) -> np.ndarray:
            nonlocal row
            kinds.extend([kind] * count)
            row += count
            return np.arange(row - count, row)

        for k in range(N + 1):
            if k < N:
                rows[("gap", k)] = take("gap", nx + 1 + nu)
            own = 0
            if k == 0:
                rows[("initial", k)] = take("initial", nx)
                own += nx
            if k < N:
                rows[("stage", k)] = take("stage", nr - nx)
                own += nr - nx
            else:
                rows[("terminal", k)] = take("terminal", problem.terminal.size1_out(0))
                own += problem.terminal.size1_out(0)
            ng.append(own)
        self.kinds = kinds

        q = ca.vertcat(ca.DM(self.fractions).T, ca.repmat(P[:n_p + nx + nu], 1, N))
        guess = ca.reshape(P[n_p + nx + nu:n_p + nx + nu + N * d * nx], d * nx, N)
        slots = ca.DM(take_slots(N) + np.arange(N)).T
        variables = np.hstack([T_at[:N, None], x_at[:N], u_at[:, None], x_at[1:]])
        interval_rows = np.vstack([np.concatenate([rows[("gap", k)][:nx], rows[("stage", k)]]) for k in range(N)])
        blocks = [interval_block(functions, variables, q, guess, slots, interval_rows, nx)]
        pair = ca.SX.sym("pair", 2 + 2 * nu)  # T_k, T_{k+1}, u_k, u carried into k+1
        blocks.append(Block(ca.Function("carry", [pair], [ca.vertcat(pair[1] - pair[0], pair[2 + nu:] - pair[2:2 + nu])]),
                            np.hstack([T_at[:N, None], T_at[1:, None], u_at[:, None], carried[:, None]]), (),
                            np.vstack([rows[("gap", k)][nx:] for k in range(N)])))
        x0, x_start = ca.SX.sym("x0", nx), ca.SX.sym("start", nx)
        blocks.append(Block(ca.Function("initial", [x0, x_start], [x0 - x_start]), x_at[:1], (P[-nx:],),
                            rows[("initial", 0)][None, :]))
        p_sym, xs_sym, xN = ca.SX.sym("p", n_p), ca.SX.sym("xs", nx), ca.SX.sym("xN", nx)
        terminal = problem.terminal(xN * xs_sym, p_sym) / ca.DM(problem.terminal_scale)
        blocks.append(Block(ca.Function("terminal", [xN, p_sym, xs_sym], [terminal]), x_at[N:], (P[:n_p],
                            P[n_p:n_p + nx]), rows[("terminal", N)][None, :]))
        T = ca.SX.sym("T")
        blocks.append(Block(ca.Function("final_time", [T], [T]), T_at[N:, None]))
        du = ca.SX.sym("du", 2 * nu)
        blocks.append(Block(ca.Function("smoothing", [du], [problem.control_smoothing * ca.sumsqr(du[nu:] - du[:nu])]),
                            np.hstack([carried[:N - 1, None], u_at[1:, None]])))
        _, _, native = compiled_nlp("condensed_fatrop", w, P, blocks, [], interval_sources(problem, C, self.bounded))
        f, g = native["f"](w, P), native["condensed_fatrop_g"](w, P)  # g by the library's jac_ and adj1_ functions
        options = {"structure_detection": "manual", "N": N, "nx": [nx + 1] + [nx + 1 + nu] * N,
                   "nu": [nu] * N + [0], "ng": ng, "print_time": False, "record_time": True,
                   "equality": [kind in ("gap", "initial") for kind in kinds],
                   "fatrop": {"print_level": 0, "tolerance": 1e-7, "max_iter": int(max_iterations),
                              **FATROP_RECEDING_OPTIONS}}
        self.solver = ca.nlpsol("replan_fatrop_condensed", "fatrop", {"x": w, "p": P, "f": f, "g": g}, options)
        self._layout = (x_at, T_at, carried, u_at, rows)
        self.build_time_s = time.perf_counter() - t0

    def solve(self, problem: MinimumTimeProblem, guess: np.ndarray) -> tuple[float, int, bool, float]:
        """FATROP from a re-plan's primal guess (`RadauTranscription` layout): (wall time [s], iterations,
        converged, final time [s])."""
        nx, nu, N, d = self.shape
        x_at, T_at, carried, u_at, _ = self._layout
        node, point, control = variable_layout(nx, nu, N, d)
        w0 = np.zeros(self.solver.size1_in("x0"))
        w0[x_at.ravel()] = guess[node.ravel()]
        w0[T_at] = guess[0]
        w0[u_at] = guess[control.ravel()]
        w0[carried] = guess[control.ravel()]
        p, lbx, ubx, lbg, ubg = self._numbers(problem, guess[point.ravel()])
        t0 = time.perf_counter()
        result = self.solver(x0=w0, p=p, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
        elapsed = time.perf_counter() - t0
        stats = self.solver.stats()
        return elapsed, int(stats["iter_count"]), bool(stats["success"]), float(np.array(result["x"])[T_at[0], 0])

    def _numbers(self, problem: MinimumTimeProblem, points: np.ndarray) -> tuple[np.ndarray, ...]:
        """The NLP parameters and the bounds in stage order."""
        _, _, N, d = self.shape
        x_at, T_at, _, u_at, rows = self._layout
        lbg, ubg = np.zeros(len(self.kinds)), np.zeros(len(self.kinds))
        stage_lo = [np.full(d, c.lower / c.scale) for c in problem.path]
        stage_hi = [np.full(d, c.upper / c.scale) for c in problem.path]
        stage_lo += [np.full(d, problem.x_lower[i] / problem.x_scale[i]) for i in self.bounded]
        stage_hi += [np.full(d, problem.x_upper[i] / problem.x_scale[i]) for i in self.bounded]
        for k in range(N):
            lbg[rows[("stage", k)]], ubg[rows[("stage", k)]] = np.concatenate(stage_lo), np.concatenate(stage_hi)
        scale = np.asarray(problem.terminal_scale, dtype=float)
        terminal = rows[("terminal", N)]
        lbg[terminal] = 0.0 if problem.terminal_lower is None else problem.terminal_lower / scale
        ubg[terminal] = 0.0 if problem.terminal_upper is None else problem.terminal_upper / scale
        lbx, ubx = np.full(self.solver.size1_in("x0"), -np.inf), np.full(self.solver.size1_in("x0"), np.inf)
        lbx[x_at.ravel()] = np.tile(problem.x_lower / problem.x_scale, N + 1)
        ubx[x_at.ravel()] = np.tile(problem.x_upper / problem.x_scale, N + 1)
        lbx[T_at], ubx[T_at] = problem.time_bounds_s
        lbx[u_at] = np.tile(problem.u_lower / problem.u_scale, N)
        ubx[u_at] = np.tile(problem.u_upper / problem.u_scale, N)
        p = np.concatenate([problem.parameters, problem.x_scale, problem.u_scale, points, problem.x0 / problem.x_scale])
        return p, lbx, ubx, lbg, ubg
