"""The NMPC's re-plan solved by FATROP, the structure-exploiting interior point shipped in CasADi: a benchmark peer.

FATROP needs the NLP stage by stage: stage k holds its node state and T (and, from stage 1 on, the previous
interval's control, so that the control smoothing stays inside a stage) as FATROP's states, the interval's
collocation states and control as its controls; its gap-closing rows come first (the next node is the last
collocation point, T and the control carried over), then the stage's own rows (the initial state at stage 0,
the collocation equations, the named path constraints at the collocation points; the terminal conditions at the
last stage). The equations, the constraints, their scales and bounds are `ocp.collocation`'s, so its optimum is
the IPOPT re-plan's (the bench checks it); only the order and two carried copies differ. Derivatives are
CasADi's SX AD of the expanded graph (generated C of that graph takes gcc minutes).
"""
from __future__ import annotations

import time

import casadi as ca
import numpy as np

from ocp.collocation import (
    MinimumTimeProblem,
    collocation_residuals,
    radau_coefficients,
    variable_layout,
)

__all__ = ["FatropReplan"]


class FatropReplan:
    """One re-plan NLP in FATROP's stage order, solved from a re-plan's inputs in `RadauTranscription`'s layout.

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
        self.fractions, self.degree = np.asarray(fractions, dtype=float), degree
        self.tau, C = radau_coefficients(degree)
        nx, nu, N, d = problem.x0.size, problem.u_scale.size, self.fractions.size, degree
        self.shape = (nx, nu, N, d)
        n_p = problem.parameters.size
        P = ca.SX.sym("P", n_p + 2 * nx + nu)  # model parameters, state scales, control scales, start (scaled)
        ps, xs, us, start = P[:n_p], P[n_p:n_p + nx], P[n_p + nx:n_p + nx + nu], P[n_p + nx + nu:]
        S = [ca.SX.sym(f"s{k}", nx + 1 + (nu if k else 0)) for k in range(N + 1)]
        V = [ca.SX.sym(f"v{k}", d * nx + nu) for k in range(N)]
        rows, self.kinds, ng, f = [], [], [], 0
        for k in range(N + 1):
            x, T = S[k][:nx], S[k][nx]
            own, kinds = [], []
            if k == 0:
                own.append(x - start)
                kinds += ["initial"] * nx
            if k < N:
                points, u = ca.reshape(V[k][:d * nx], nx, d), V[k][d * nx:]
                X = ca.horzcat(x, points) * ca.repmat(xs, 1, d + 1)
                own.append(collocation_residuals(C, X, self.fractions[k] * T,
                                                 lambda xx, u=u: problem.dynamics(xx, u * us, ps), xs))
                kinds += ["collocation"] * (d * nx)
                for j in range(d):
                    own.append(ca.vertcat(*[c.fn(X[:, j + 1], u * us, ps) / c.scale for c in problem.path]))
                    kinds += [f"path{i}" for i in range(len(problem.path))]
                if k > 0:
                    f += problem.control_smoothing * ca.sumsqr(u - S[k][nx + 1:])
                after = S[k + 1]
                rows.append(ca.vertcat(after[:nx] - points[:, d - 1], after[nx] - T, after[nx + 1:] - u))
                self.kinds += ["gap"] * (nx + 1 + nu)
            else:
                own.append(problem.terminal(x * xs, ps) / ca.DM(problem.terminal_scale))
                kinds += ["terminal"] * problem.terminal.size1_out(0)
                f += T
            rows.append(ca.vertcat(*own))
            self.kinds += kinds
            ng.append(sum(r.shape[0] for r in own))
        w = ca.vertcat(*[v for k in range(N) for v in (S[k], V[k])], S[N])
        options = {"structure_detection": "manual", "N": N, "nx": [nx + 1] + [nx + 1 + nu] * N,
                   "nu": [d * nx + nu] * N + [0], "ng": ng, "expand": True, "print_time": False,
                   "equality": [kind in ("gap", "initial", "collocation") for kind in self.kinds],
                   "fatrop": {"print_level": 0, "tolerance": 1e-7, "max_iter": int(max_iterations)}}
        t0 = time.perf_counter()
        self.solver = ca.nlpsol("replan_fatrop", "fatrop", {"x": w, "p": P, "f": f, "g": ca.vertcat(*rows)}, options)
        self.build_time_s = time.perf_counter() - t0

    def solve(self, problem: MinimumTimeProblem, guess: np.ndarray) -> tuple[float, int, bool, float]:
        """FATROP from a re-plan's primal guess (`RadauTranscription` layout): (wall time [s], iterations,
        converged, final time [s])."""
        nx, nu, N, d = self.shape
        node, point, control = variable_layout(nx, nu, N, d)
        T, nodes, points, controls = guess[0], guess[node], guess[point].reshape(N, d * nx), guess[control]
        w0 = np.concatenate([np.concatenate([nodes[k], [T], controls[k - 1] if k else [], points[k], controls[k]])
                             for k in range(N)] + [np.concatenate([nodes[N], [T], controls[N - 1]])])
        p, lbx, ubx, lbg, ubg = self._numbers(problem)
        t0 = time.perf_counter()
        result = self.solver(x0=w0, p=p, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
        elapsed = time.perf_counter() - t0
        stats = self.solver.stats()
        return elapsed, int(stats["iter_count"]), bool(stats["success"]), float(np.array(result["x"])[nx, 0])

    def _numbers(self, problem: MinimumTimeProblem) -> tuple[np.ndarray, ...]:
        """The NLP parameters and the bounds in stage order."""
        _, nu, N, d = self.shape
        lbg, ubg = np.zeros(len(self.kinds)), np.zeros(len(self.kinds))
        for i, kind in enumerate(self.kinds):
            if kind.startswith("path"):
                c = problem.path[int(kind[4:])]
                lbg[i], ubg[i] = c.lower / c.scale, c.upper / c.scale
        terminal = np.array([kind == "terminal" for kind in self.kinds])
        scale = np.asarray(problem.terminal_scale, dtype=float)
        lbg[terminal] = 0.0 if problem.terminal_lower is None else problem.terminal_lower / scale
        ubg[terminal] = 0.0 if problem.terminal_upper is None else problem.terminal_upper / scale
        x_lo, x_hi = problem.x_lower / problem.x_scale, problem.x_upper / problem.x_scale
        u_lo, u_hi = problem.u_lower / problem.u_scale, problem.u_upper / problem.u_scale
        t_lo, t_hi = problem.time_bounds_s
        free = np.full(nu, np.inf)
        lbx = [np.concatenate([x_lo, [t_lo], -free if k else [], np.tile(x_lo, d), u_lo]) for k in range(N)]
        ubx = [np.concatenate([x_hi, [t_hi], free if k else [], np.tile(x_hi, d), u_hi]) for k in range(N)]
        lbx.append(np.concatenate([x_lo, [t_lo], -free]))
        ubx.append(np.concatenate([x_hi, [t_hi], free]))
        p = np.concatenate([problem.parameters, problem.x_scale, problem.u_scale, problem.x0 / problem.x_scale])
        return p, np.concatenate(lbx), np.concatenate(ubx), lbg, ubg
