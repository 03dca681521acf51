"""The minimum-time NLP in condensed (multiple-shooting) Radau form: each interval's collocation states solved inside
the interval by Newton's method, the NLP's variables only the node states, the controls and T.

The discretisation is `ocp.collocation`'s (the same collocation equations, scales, path constraints at the Radau
points, terminal conditions and objective), so the optimum is the full-space NLP's to solver tolerance; only the
collocation states are no longer the solver's variables but the root Z(y) of G(Z; y) = 0 for the interval's
y = (T, x_k, u_k). The bounds on the states become constraints at the collocation points. An interval is one block
(`ocp.blocks`) whose value, Jacobian and Lagrangian Hessian run in a small C driver (native/condensed_interval.c):
Newton on the generated residual and its Jacobian, then the implicit-function theorem,

    Z_y = -G_Z⁻¹ G_y,  ∇²(λᵀr) = Wᵀ ∇²(λᵀr + νᵀG) W with W = [Z_y; I] and G_Zᵀ ν = -r_Zᵀ λ,

and the whole NLP (its blocks, their assembly) is generated to C with it, in one library (CasADi's own
`rootfinder` runs in its interpreter, and its derivatives' generated code is too large to compile in reasonable time).
"""
from __future__ import annotations

import time
from pathlib import Path

import casadi as ca
import numpy as np

from dynamics import ccache
from dynamics.errors import keyboard_interrupts

from .blocks import Block, BlockNlp, Derivatives
from .collocation import (
    RECEDING_WARM_START_OPTIONS,
    CollocationSolution,
    MinimumTimeProblem,
    Multipliers,
    NlpData,
    StructureCache,
    StructureError,
    capped_ipopt_options,
    collocation_residuals,
    radau_coefficients,
    variable_layout,
)

__all__ = [
    "INNER_SOLVE_FAILED",
    "MAX_SLOTS",
    "NEWTON_ITERATIONS",
    "NEWTON_TOLERANCE",
    "BufferedFunction",
    "CondensedTranscription",
    "compiled_nlp",
    "interval_block",
    "interval_library",
    "interval_pieces",
    "interval_sources",
    "take_slots",
]

#: The inner Newton's stopping tolerance on its step in the collocation states, scaled [-]: it converges
#: quadratically, so the root is then known far better and the residual is at its rounding floor (a residual
#: tolerance cannot be met at every point); far below IPOPT's tolerance (1e-7) on the same rows of the full-space
#: NLP, so the two optima agree (docs/real_time.md, third round).
NEWTON_TOLERANCE = 1e-10
#: The inner Newton's iterations at most, several times what a start from the shifted plan's collocation states or
#: from the last root moved by its sensitivities needs; a root not found in these is an evaluation error for the
#: solver (it shortens its step).
NEWTON_ITERATIONS = 12
#: The status of a condensed solve whose last point has no inner root (its plan keeps the guess's collocation
#: states, so its full-space constraint violation shows it and it is never taken).
INNER_SOLVE_FAILED = "Inner_Solve_Failed"


def interval_pieces(problem: MinimumTimeProblem, C: np.ndarray, bounded: np.ndarray) -> list[ca.Function]:
    """The SX pieces the interval's C driver (native/condensed_interval.c) is built from, dense outputs.

    z = (T, x_k, u_k, x_{k+1}) scaled, y its first 1 + nx + nu entries; Z the d collocation states scaled;
    q = (the interval's fraction of T, p, x_scale, u_scale); r(Z, z) = (x_{k+1} − Z_d, each path constraint / its
    scale at each point, each bounded state at each point).

    Parameters
    ----------
    problem : MinimumTimeProblem
        The problem (its functions and sizes).
    C : ndarray
        Radau differentiation coefficients (`radau_coefficients`).
    bounded : ndarray
        Indices of the states with a finite bound (constraints at the collocation points).

    Returns
    -------
    list of casadi.Function
        cond_newton (Z, z, q) -> (G, G_Z); cond_outputs (Z, z, q) -> r; cond_first (Z, z, q) -> (G_y, r_Z, r_z);
        cond_second (Z, z, q, λ, ν) -> the Hessian of λᵀr + νᵀG in (Z, y).
    """
    nx, nu, d = problem.x0.size, problem.u_scale.size, C.shape[0] - 1
    n_p = problem.parameters.size
    Z, z = ca.SX.sym("Z", nx * d), ca.SX.sym("z", 1 + 2 * nx + nu)
    q = ca.SX.sym("q", 1 + n_p + nx + nu)
    frac, ps, xs, us = q[0], q[1:1 + n_p], q[1 + n_p:1 + n_p + nx], q[1 + n_p + nx:]
    y = z[:1 + nx + nu]
    T, x, u, x_next = z[0], z[1:1 + nx], z[1 + nx:1 + nx + nu], z[1 + nx + nu:]
    points = ca.reshape(Z, nx, d)
    X = ca.horzcat(x, points) * ca.repmat(xs, 1, d + 1)
    G = collocation_residuals(C, X, frac * T, lambda xx: problem.dynamics(xx, u * us, ps), xs)
    rows = [x_next - points[:, d - 1]]
    for c in problem.path:
        rows.append(ca.vertcat(*[c.fn(X[:, j + 1], u * us, ps) / c.scale for j in range(d)]))
    rows += [points[int(i), :].T for i in bounded]
    r = ca.vertcat(*rows)
    lam, nu_ = ca.SX.sym("lam", r.shape[0]), ca.SX.sym("nu", Z.shape[0])
    hessian = ca.hessian(ca.dot(lam, r) + ca.dot(nu_, G), ca.vertcat(Z, y))[0]
    dense = ca.densify
    return [ca.Function("cond_newton", [Z, z, q], [G, dense(ca.jacobian(G, Z))]),
            ca.Function("cond_outputs", [Z, z, q], [r]),
            ca.Function("cond_first", [Z, z, q], [dense(ca.jacobian(G, y)), dense(ca.jacobian(r, Z)),
                                                    dense(ca.jacobian(r, z))]),
            ca.Function("cond_second", [Z, z, q, lam, nu_], [dense(hessian)])]


#: Intervals whose inner solves the C driver keeps at once (its slots: each interval of a transcription has its own
#: root and factors), a dozen and more re-plan transcriptions of 30 intervals. Slots are reused after that: a slot
#: keeps a root only for the very numbers it was found for, so sharing one costs time, never correctness. One
#: solve of a transcription at a time (the slots are shared by a process's threads; the scratch is each thread's).
MAX_SLOTS = 512
_slots_taken = [0, 0]  # the next free slot, the takes so far
_DRIVER = Path(__file__).with_name("native") / "condensed_interval.c"
#: The driver's exported functions (condensed_<name>).
INTERVAL_FUNCTIONS = ("value", "root", "jacobian", "adjoint", "hessian", "vjp")


def interval_sources(problem: MinimumTimeProblem, C: np.ndarray, bounded: np.ndarray
                     ) -> tuple[dict[str, str], dict[str, str]]:
    """The C sources of the interval's inner Newton solve and its implicit derivatives: the generated pieces
    (`interval_pieces`) and the driver (native/condensed_interval.c), and the header of their sizes and sparsity.

    Parameters
    ----------
    problem, C, bounded
        As `interval_pieces`'.

    Returns
    -------
    tuple of dict
        The sources and the headers (`dynamics.ccache.library`'s).
    """
    pieces = interval_pieces(problem, C, bounded)
    newton, outputs, first, second = pieces
    nz, nq, nc, nr = (newton.nnz_in(1), newton.nnz_in(2), newton.nnz_in(0), outputs.nnz_out(0))
    ny = first.size2_out(0)
    sizes = {"NZ": nz, "NQ": nq, "NC": nc, "NR": nr, "NY": ny, "NW": ny + nc,
             "SZ_IW": max(f.sz_iw() for f in pieces), "SZ_W": max(f.sz_w() for f in pieces), "MAX_SLOTS": MAX_SLOTS,
             "NEWTON_TOLERANCE": repr(NEWTON_TOLERANCE), "NEWTON_ITERATIONS": NEWTON_ITERATIONS}
    header = "".join(f"#define {name} {value}\n" for name, value in sizes.items())
    # the structural nonzeros of r_Z and of the Hessian's collocation columns, column by column (the driver's products
    # run over these only)
    r_Z, hessian = first.call(first.sx_in())[1], second.call(second.sx_in())[0]
    for name, matrix in (("RZ", r_Z), ("HF", hessian[:, :nc])):
        rows = [[i for i in range(matrix.size1()) if not matrix[i, j].is_zero()] for j in range(nc)]
        starts = np.cumsum([0] + [len(r) for r in rows])
        header += (f"static const int {name}_START[{nc + 1}] = {{{', '.join(map(str, starts))}}};\n"
                   f"static const int {name}_ROW[{max(starts[-1], 1)}] = {{{', '.join(str(i) for r in rows for i in r) or '0'}}};\n")
    return ({"condensed_parts.c": ccache.casadi_source("condensed_parts", pieces),
             "condensed_interval.c": _DRIVER.read_text()}, {"condensed_sizes.h": header})


def interval_library(problem: MinimumTimeProblem, C: np.ndarray, bounded: np.ndarray) -> dict[str, ca.Function]:
    """The interval's inner Newton solve and its implicit derivatives as compiled C (built once, kept on disk).

    Parameters
    ----------
    problem, C, bounded
        As `interval_pieces`'.

    Returns
    -------
    dict of str to casadi.Function
        External functions of (z, q, Zg, slot[, λ]): "value" -> r, "root" -> Z, "jacobian" -> dr/dz (dense),
        "adjoint" -> ν, "hessian" -> d²(λᵀr)/dz² (dense), "vjp" -> (dr/dz)ᵀλ.

    Raises
    ------
    dynamics.errors.SimulationError
        If the library is not cached and cannot be compiled.
    """
    sources, headers = interval_sources(problem, C, bounded)
    path = ccache.library("condensed_interval", sources, headers=headers)
    return {name: ca.external(f"condensed_{name}", str(path)) for name in INTERVAL_FUNCTIONS}


def take_slots(count: int) -> int:
    """The tag of the first of `count` consecutive slots of the C driver for one transcription's intervals: its
    number (the slots wrap around after `MAX_SLOTS`) plus MAX_SLOTS times this take's, so that the driver reuses a
    root only within the take, never one a run before the wrap left (the same iterates as on fresh slots)."""
    if count > MAX_SLOTS:
        raise ValueError(f"intervals: at most {MAX_SLOTS} (the condensed intervals' C driver's slots), got {count}")
    if _slots_taken[0] + count > MAX_SLOTS:
        _slots_taken[0] = 0
    first, take = _slots_taken[0], _slots_taken[1]
    _slots_taken[0] += count
    _slots_taken[1] += 1
    return first + MAX_SLOTS * take


def interval_block(functions: dict[str, ca.Function], variables: np.ndarray, q: ca.MX, guess: ca.MX, slots: ca.MX,
                   rows: np.ndarray, nx: int) -> Block:
    """The intervals as one block of `BlockNlp`: each copy's z = (T, x_k, u_k, x_{k+1}) at `variables`, its
    outputs at `rows`, its constants q, the guess of its collocation states and its slot as columns.

    The derivatives' patterns are the structural ones: every output depends on (T, x_k, u_k), only the continuity
    rows (the first nx) on x_{k+1}, as its identity; only (T, x_k, u_k) have second derivatives.
    """
    nr, nz = functions["jacobian"].size_out(0)
    ny = nz - nx
    jacobian_mask = np.zeros((nr, nz), bool)
    jacobian_mask[:, :ny] = True
    jacobian_mask[np.arange(nx), ny + np.arange(nx)] = True
    hessian_mask = np.zeros((nz, nz), bool)
    hessian_mask[:ny, :ny] = True
    z, q_, guess_, slot, lam = (ca.MX.sym(name, *functions["hessian"].size_in(i))
                                for i, name in enumerate(("z", "q", "guess", "slot", "lam")))
    patterns, wrapped = [], []
    for name, mask, extra in (("jacobian", jacobian_mask, []), ("hessian", hessian_mask, [lam])):
        pattern = ca.sparsify(ca.DM(mask.astype(float))).sparsity()
        rows_, cols = (np.array(a) for a in pattern.get_triplet())
        dense = ca.vec(functions[name](z, q_, guess_, slot, *extra))  # column-major
        wrapped.append(ca.Function(f"interval_{name}", [z, q_, guess_, slot, *extra],
                                   [dense[(cols * mask.shape[0] + rows_).tolist()]]))
        patterns.append(pattern)
    derivatives = Derivatives(wrapped[0], patterns[0], wrapped[1], patterns[1])
    return Block(functions["value"], variables, (q, guess, slots), rows, derivatives)


class BufferedFunction:
    """A CasADi function called on NumPy arrays through its function buffer (`casadi.Function.buffer`): its inputs
    and outputs are the arrays' memory, without the conversions to and from DM, which cost more than a re-plan's
    small compiled functions themselves. One call at a time (one buffer, one memory of the function).

    Parameters
    ----------
    fn : casadi.Function
        The function.
    outputs : sequence of str or None
        The outputs asked for, by name (the others are not computed); None: all of them.
    """

    def __init__(self, fn: ca.Function, outputs=None) -> None:
        self.fn = fn
        self._buffer, self._call = fn.buffer()
        names = fn.name_out() if outputs is None else list(outputs)
        self._results = [np.empty(fn.nnz_out(name)) for name in names]
        for name, result in zip(names, self._results):
            self._buffer.set_res(fn.index_out(name), memoryview(result))

    def __call__(self, *args: np.ndarray, **named: np.ndarray) -> list[np.ndarray]:
        """The outputs asked for (copies of their nonzeros, column-major) at the inputs given by position or name
        (each its nonzeros, column-major; an input not given is the function's default).

        Raises
        ------
        RuntimeError
            If the function reports a failed evaluation.
        """
        given = {**dict(enumerate(args)), **{self.fn.index_in(name): value for name, value in named.items()}}
        keep = {i: np.ascontiguousarray(value, dtype=float).ravel() for i, value in given.items()}
        for i, value in keep.items():  # the buffer holds pointers only: `keep` holds the arrays through the call
            self._buffer.set_arg(i, memoryview(value))
        self._call()
        if self._buffer.ret():
            raise RuntimeError(f"{self.fn.name()}: evaluation failed")
        return [result.copy() for result in self._results]

    def stats(self) -> dict:
        """The function's statistics of the last call (its buffer's memory)."""
        return self._buffer.stats()


#: Condensed transcriptions a process keeps (`CondensedTranscription.of`): a few structures (the re-plans' mesh on a
#: drive or two, a study's optima on their first mesh by FATROP), each tens of MB at most.
BUILT_MAX = 8
_BUILT = StructureCache(BUILT_MAX)


class CondensedTranscription:
    """The condensed NLP of a full-space transcription's problem structure and mesh, solved in its layout.

    w = [T, node states (N+1, nx), controls (N, nu)] scaled; g = for each interval (continuity x_{k+1} − Z_d, the
    path constraints at its points, the bounded states at its points), then the terminal conditions. A solve takes
    and returns the full-space layout (`RadauTranscription`'s guess, multipliers and `CollocationSolution`, its
    collocation states the inner solve's), so the two are interchangeable.

    Parameters
    ----------
    full : RadauTranscription
        The full-space transcription (its mesh, its problem structure; it evaluates the reconstructed plan).
    problem : MinimumTimeProblem
        A problem of its structure (its numbers are not kept; which states are bounded is).
    """

    def __init__(self, full, problem: MinimumTimeProblem) -> None:
        t_build = time.perf_counter()
        self._setup(full, problem)
        nx, _, N, _ = self.shape
        w, P, q, guess, slots, variables, node, control = self._symbols
        stage_rows = self.n_rows * np.arange(N)[:, None] + np.arange(self.n_rows)
        blocks = [interval_block(self.functions, variables, q, guess, slots, stage_rows, nx)]
        n_p = problem.parameters.size
        blocks += _end_blocks(problem, P[:n_p], P[n_p:n_p + nx], node[-1:], self.n_rows * N, np.zeros((1, 1), int),
                              control)
        self._nlp, self._derivatives, native = compiled_nlp("condensed_nlp", w, P, blocks,
                                                            self._inner_functions("condensed_nlp"), self._sources,
                                                            self.functions["vjp"])
        self._root, self._adjoint = (BufferedFunction(native[f"condensed_nlp_{name}"]) for name in ("root", "adjoint"))
        self._solvers: dict[tuple, ca.Function] = {}
        self.build_time_s = time.perf_counter() - t_build

    def _setup(self, full, problem: MinimumTimeProblem) -> None:
        """The intervals' library and slots, the condensed NLP's symbols and its maps to the full space."""
        self.full = full
        self.fractions = full.fractions
        nx, nu, N, d = self.shape = full.shape
        _, C = radau_coefficients(d)
        self.bounded = self._bounded(problem)
        self.functions = interval_library(problem, C, self.bounded)
        self._sources = interval_sources(problem, C, self.bounded)
        self.slot0 = take_slots(N)
        self._full_g = BufferedFunction(full._blocks.evaluation, ["g"])  # the answer's full-space constraints
        self.n_rows = self.functions["value"].size1_out(0)
        P = ca.MX.sym("P", problem.parameters.size + nx + nu + N * d * nx + 1)
        w = ca.MX.sym("w", 1 + nx * (N + 1) + nu * N)
        node = 1 + nx * np.arange(N + 1)[:, None] + np.arange(nx)
        control = 1 + nx * (N + 1) + nu * np.arange(N)[:, None] + np.arange(nu)
        variables = np.hstack([np.zeros((N, 1), int), node[:-1], control, node[1:]])
        self._symbols = (w, P, *self._interval_arguments(P, problem.parameters.size), variables, node, control)
        self._maps(problem)

    def _interval_arguments(self, P: ca.MX, n_p: int) -> tuple[ca.MX, ca.MX, ca.MX]:
        """The intervals' constants q, guesses of Z and slots from the condensed NLP's parameters P = (the full NLP's
        parameters, the guess of Z, the first slot): the slots are numbers of the solve, not of the generated code, so
        every transcription of a structure shares one library."""
        nx, nu, N, d = self.shape
        q = ca.vertcat(ca.DM(self.fractions).T, ca.repmat(P[:n_p + nx + nu], 1, N))
        guess = ca.reshape(P[n_p + nx + nu:n_p + nx + nu + N * d * nx], d * nx, N)
        slots = P[n_p + nx + nu + N * d * nx] + ca.DM(np.arange(N)).T
        return q, guess, slots

    def _inner_functions(self, stem: str) -> list[ca.Function]:
        """The inner solves' roots and adjoints at a condensed point (w, P), on this transcription's slots, compiled
        with its NLP (`to_full`)."""
        _, _, N, _ = self.shape
        w, P, q, guess, slots, variables, _, _ = self._symbols
        z = ca.reshape(w[variables.ravel().tolist()], variables.shape[1], N)
        lam_stage = ca.MX.sym("lam_stage", self.n_rows, N)
        return [ca.Function(f"{stem}_root", [w, P], [self.functions["root"].map(N)(z, q, guess, slots)]),
                ca.Function(f"{stem}_adjoint", [w, P, lam_stage],
                            [self.functions["adjoint"].map(N)(z, q, guess, slots, lam_stage)])]

    @classmethod
    def of(cls, full, problem: MinimumTimeProblem) -> CondensedTranscription:
        """The condensed transcription of a full-space one and a problem's bounded states, built once per process.

        Every re-plan problem of one structure (an NMPC run builds a planner per bridge) shares it instead of
        generating and hashing its code again. It keeps no numbers of a solve but its slots' roots; each call takes
        fresh slots, so that a run's solves never start from roots an earlier run left (the same iterates as on a
        transcription built for it alone).

        Parameters
        ----------
        full, problem
            As the constructor's.

        Returns
        -------
        CondensedTranscription
            Of this class, from `_BUILT` (the most recent `BUILT_MAX`) or built now.
        """
        key = (cls, id(full), tuple(cls._bounded(problem)))  # the value holds `full`: its id is not reused
        kept = key in _BUILT
        built = _BUILT.get(key, lambda: cls(full, problem))
        if kept:
            built.slot0 = take_slots(built.shape[2])
        return built

    @staticmethod
    def _bounded(problem: MinimumTimeProblem) -> np.ndarray:
        return np.flatnonzero(np.isfinite(problem.x_lower) | np.isfinite(problem.x_upper))

    def _maps(self, problem: MinimumTimeProblem) -> None:
        """Where each condensed variable and row is in the full-space NLP: x_from (condensed variable -> full
        variable); rows from a full row (g_from ≥ 0) or a full variable's bound (x_bound_from ≥ 0)."""
        nx, nu, N, d = self.shape
        node, point, control = variable_layout(nx, nu, N, d)
        self.x_from = np.concatenate([[0], node.ravel(), control.ravel()])
        n_coll, n_eq = nx * d * N, nx * d * N + nx * N
        g_from, x_bound_from = [], []
        for k in range(N):
            g_from += list(n_coll + k * nx + np.arange(nx))
            x_bound_from += [-1] * nx
            for c in range(len(problem.path)):
                g_from += list(n_eq + c * d * N + k * d + np.arange(d))
                x_bound_from += [-1] * d
            for i in self.bounded:
                g_from += [-1] * d
                x_bound_from += list(point[k * d + np.arange(d), i])
        n_term = problem.terminal.size1_out(0)
        g_from += list(n_eq + len(problem.path) * d * N + np.arange(n_term))
        x_bound_from += [-1] * n_term
        self.g_from, self.x_bound_from = np.array(g_from), np.array(x_bound_from)
        self.point = point

    def data(self, problem: MinimumTimeProblem, guess: np.ndarray) -> tuple[NlpData, NlpData]:
        """The full-space numbers of a problem and the condensed ones (the guess's collocation states and the first
        slot in p)."""
        if not np.array_equal(self._bounded(problem), self.bounded):
            raise StructureError("a problem with other bounded states cannot reuse this condensed transcription")
        full = self.full.data(problem)
        from_g, from_x = self.g_from >= 0, self.x_bound_from >= 0
        lbg, ubg = np.empty(self.g_from.size), np.empty(self.g_from.size)
        for bound, (g_bound, x_bound) in ((lbg, (full.lbg, full.lbx)), (ubg, (full.ubg, full.ubx))):
            bound[from_g] = g_bound[self.g_from[from_g]]
            bound[from_x] = x_bound[self.x_bound_from[from_x]]
        p = np.concatenate([full.p, guess[self.point.ravel()], [self.slot0]])
        return full, NlpData(p, full.lbx[self.x_from], full.ubx[self.x_from], lbg, ubg)

    def multipliers_from_full(self, lam: Multipliers) -> Multipliers:
        """Full-space multipliers in the condensed layout (the collocation rows' are the inner solve's own)."""
        from_g, from_x = self.g_from >= 0, self.x_bound_from >= 0
        lam_g = np.zeros(self.g_from.size)
        lam_g[from_g] = lam.lam_g[self.g_from[from_g]]
        lam_g[from_x] = lam.lam_x[self.x_bound_from[from_x]]
        return Multipliers(lam.lam_x[self.x_from], lam_g, lam.lam_p)

    def solver_for(self, warm: bool, max_iterations: int | None, max_wall_time_s: float | None = None
                   ) -> ca.Function:
        """IPOPT on the condensed NLP with the re-plans' options (`RECEDING_WARM_START_OPTIONS` when warm)."""
        key = (warm, max_iterations, max_wall_time_s)
        if key not in self._solvers:
            options = capped_ipopt_options(RECEDING_WARM_START_OPTIONS if warm else {}, max_iterations,
                                           max_wall_time_s)
            self._solvers[key] = ca.nlpsol("min_time_condensed", "ipopt", self._nlp, {
                "print_time": False, "calc_lam_x": False, "calc_lam_p": False, "no_nlp_grad": True,
                "ipopt": options, **self._derivatives})
        return self._solvers[key]

    def solve(self, guess: np.ndarray, problem: MinimumTimeProblem, multipliers: Multipliers | None = None,
              max_iterations: int | None = None, max_wall_time_s: float | None = None) -> CollocationSolution:
        """IPOPT on the condensed NLP from a full-space guess (and multipliers), answered in the full-space layout.

        Parameters
        ----------
        guess : ndarray
            The full-space scaled variable vector (`RadauTranscription.guess_from`); its collocation states start
            the inner Newton solves.
        problem : MinimumTimeProblem
            A problem of this structure.
        multipliers : Multipliers or None
            Full-space multipliers to start from (`RadauTranscription.shifted_multipliers`); None: a primal start.
        max_iterations : int or None
            IPOPT's cap; None: `IPOPT_OPTIONS`' 800.
        max_wall_time_s : float or None
            IPOPT's wall-time limit [s]; None: none.

        Returns
        -------
        CollocationSolution
            The plan in the full-space layout: the collocation states the inner solve's at the answer, the
            constraint violation over the full-space constraints, multipliers of every full-space row.
        """
        full, data = self.data(problem, guess)
        warm = multipliers is not None
        solver = self.solver_for(warm, max_iterations, max_wall_time_s)
        arguments = {"x0": guess[self.x_from], "p": data.p, "lbx": data.lbx, "ubx": data.ubx, "lbg": data.lbg,
                     "ubg": data.ubg}
        if warm:
            start = self.multipliers_from_full(multipliers)
            arguments.update(lam_x0=start.lam_x, lam_g0=start.lam_g)
        t0 = time.perf_counter()
        with keyboard_interrupts():
            result = solver(**arguments)
        stats = solver.stats()
        lam_c = Multipliers(np.array(result["lam_x"]).ravel(), np.array(result["lam_g"]).ravel(),
                            np.full(full.p.size, np.nan))
        return self.answer(np.array(result["x"]).ravel(), float(result["f"]), lam_c, guess, full, data,
                           (bool(stats["success"]), str(stats["return_status"]), int(stats["iter_count"])), t0, warm)

    def answer(self, w_c: np.ndarray, objective: float, lam_c: Multipliers, guess: np.ndarray, full: NlpData,
               data: NlpData, outcome: tuple[bool, str, int], t0: float, warm: bool) -> CollocationSolution:
        """A solver's condensed answer as the full-space `CollocationSolution` (`to_full`), its constraints evaluated
        in the full space; a point without inner roots keeps the guess's collocation states and is a failure.

        Parameters
        ----------
        w_c, objective, lam_c
            The condensed variables, objective and multipliers at the answer.
        guess : ndarray
            The full-space guess the solve started from.
        full, data : NlpData
            The full-space and the condensed numbers (`data`).
        outcome : tuple
            The solver's success, status and iterations.
        t0 : float
            `time.perf_counter()` when the solve began (the answer's solve time runs to now).
        warm : bool
            The solve started from multipliers.

        Returns
        -------
        CollocationSolution
            The plan.
        """
        success, status, iterations = outcome
        try:
            w, lam = self.to_full(w_c, data.p, lam_c, guess)
        except RuntimeError:  # no inner root at the solver's last point (it stopped on evaluation errors)
            w, lam = guess.copy(), Multipliers(np.zeros(guess.size), np.zeros(self.full.solver.size1_in("lam_g0")),
                                               lam_c.lam_p)
            w[self.x_from] = w_c
            success, status = False, INNER_SOLVE_FAILED
        solve_time = time.perf_counter() - t0
        g = self._full_g(w, full.p)[0]
        return self.full.solution(w, g, objective, lam, full, success, status, iterations, solve_time, warm)

    def to_full(self, w_c: np.ndarray, p: np.ndarray, lam_c: Multipliers, guess: np.ndarray
                ) -> tuple[np.ndarray, Multipliers]:
        """A condensed answer in the full-space layout: the inner solve's collocation states, the collocation
        rows' multipliers its adjoint."""
        nx, _, N, d = self.shape
        w = np.zeros(guess.size)
        w[self.x_from] = w_c
        w[self.point.ravel()] = self._root(w_c, p)[0]  # column-major: interval by interval
        nu_ = self._adjoint(w_c, p, lam_c.lam_g[:self.n_rows * N])[0]
        lam_x = np.zeros(guess.size)
        lam_x[self.x_from] = lam_c.lam_x
        lam_g = np.zeros(self.full.solver.size1_in("lam_g0"))
        from_g, from_x = self.g_from >= 0, self.x_bound_from >= 0
        lam_g[self.g_from[from_g]] = lam_c.lam_g[from_g]
        lam_x[self.x_bound_from[from_x]] = lam_c.lam_g[from_x]
        lam_g[:nx * d * N] = nu_
        return w, Multipliers(lam_x, lam_g, lam_c.lam_p)


def compiled_nlp(stem: str, w: ca.MX, P: ca.MX, blocks: list[Block], extra: list[ca.Function],
                 interval: tuple[dict[str, str], dict[str, str]], vjp: ca.Function) -> tuple[ca.Function, dict, dict]:
    """An NLP of blocks with condensed intervals, its derivatives (and extra functions of it) as one compiled library.

    Parameters
    ----------
    stem : str
        The library's name stem, also the prefix of its functions' names.
    w, P : casadi.MX
        The variables and the parameters.
    blocks : list of Block
        The NLP's blocks (`BlockNlp`), the intervals' calling the driver's functions.
    extra : list of casadi.Function
        More functions of the same graph, compiled with it (looked up by their names).
    interval : tuple of dict
        The intervals' sources and headers (`interval_sources`).
    vjp : casadi.Function
        The intervals' product (dr/dz)ᵀλ (`interval_library`'s "vjp"), for the blocks whose derivatives are given.

    Returns
    -------
    tuple
        The NLP as a function (x, p) -> (f, g), the derivative options of `nlpsol` (jac_g, grad_f, hess_lag),
        and the compiled functions by name (among them the oracle `<stem>_nlp`, whose library holds its solver's
        nlp_f, nlp_g, nlp_grad_f, nlp_jac_g, nlp_grad and nlp_hess_l).
    """
    nlp = BlockNlp(w, P, blocks, compiled=False, name=f"{stem}_blocks")
    lam_f, lam_g = nlp.hess_lag.mx_in(2), nlp.hess_lag.mx_in(3)
    _, jac_g = nlp.jac_g(w, P)
    triu = nlp.hess_lag(w, P, lam_f, lam_g)
    functions = [ca.Function(f"{stem}_fg", [w, P], [nlp.f, nlp.g]),
                 ca.Function(f"{stem}_jac_g", [w, P], nlp.jac_g(w, P)),
                 ca.Function(f"{stem}_grad_f", [w, P], nlp.grad_f(w, P)),
                 ca.Function(f"{stem}_hess_lag", [w, P, lam_f, lam_g], [triu]), *extra]
    # the NLP and its derivatives under the names and signatures a solver's oracle is built from (CasADi's
    # External.factory takes them from the oracle's library instead of differentiating the NLP itself): an External
    # oracle (`{stem}_nlp`) runs every evaluation a solver such as FATROP asks for as compiled code, with no
    # derivative graph interpreted around it. The Lagrangian's gradient in p (nlp_grad's last output, what CasADi's
    # lam_p is computed from) is not available from the inner solves: NaN, so that a solver asking for it cannot take
    # it for a value
    gradient = lam_f * nlp.grad_f(w, P)[1] + _transposed_jacobian_times(blocks, w, lam_g, vjp)
    no_gradient_in_p = ca.MX(ca.DM.nan(P.shape[0], 1))
    functions += [ca.Function(f"{stem}_nlp", [w, P], [nlp.f, nlp.g], ["x", "p"], ["f", "g"]),
                  ca.Function("nlp_f", [w, P], [nlp.f], ["x", "p"], ["f"]),
                  ca.Function("nlp_g", [w, P], [nlp.g], ["x", "p"], ["g"]),
                  ca.Function("nlp_grad_f", [w, P], [nlp.grad_f(w, P)[1]], ["x", "p"], ["grad_f_x"]),
                  ca.Function("nlp_jac_g", [w, P], [nlp.g, jac_g], ["x", "p"], ["g", "jac_g_x"]),
                  ca.Function("nlp_grad", [w, P, lam_f, lam_g], [nlp.f, nlp.g, gradient, no_gradient_in_p],
                              ["x", "p", "lam_f", "lam_g"], ["f", "g", "grad_gamma_x", "grad_gamma_p"]),
                  ca.Function("nlp_hess_l", [w, P, lam_f, lam_g], [gradient, _symmetric(triu)],
                              ["x", "p", "lam_f", "lam_g"], ["grad_gamma_x", "hess_gamma_x_x"])]
    sources, headers = interval
    path = str(ccache.library(stem, {**sources, f"{stem}.c": ccache.casadi_source(stem, functions)}, headers=headers))
    native = {f.name(): ca.external(f.name(), path) for f in functions}
    x, p = ca.MX.sym("x", w.shape[0]), ca.MX.sym("p", P.shape[0])
    lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", nlp.g.shape[0])
    derivatives = {
        "jac_g": ca.Function("jac_g", [x, p], native[f"{stem}_jac_g"](x, p), ["x", "p"], ["g", "jac_g_x"]),
        "grad_f": ca.Function("grad_f", [x, p], native[f"{stem}_grad_f"](x, p), ["x", "p"], ["f", "grad_f_x"]),
        "hess_lag": ca.Function("hess_lag", [x, p, lam_f, lam_g], [native[f"{stem}_hess_lag"](x, p, lam_f, lam_g)],
                                ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"])}
    fg = ca.Function("nlp", [x, p], native[f"{stem}_fg"](x, p), ["x", "p"], ["f", "g"])
    return fg, derivatives, native


def _transposed_jacobian_times(blocks: list[Block], w: ca.MX, lam_g: ca.MX, vjp: ca.Function) -> ca.MX:
    """(dg/dw)ᵀλ of the constraint blocks, each copy's product summed into its variables: the intervals' by the driver
    from the sensitivities kept in its slots (`vjp`), the others' by SX's reverse mode; no Jacobian is formed."""
    products, columns = [], []
    for b in blocks:
        if b.rows is None:
            continue
        fn = vjp
        if b.derivatives is None:
            z = ca.SX.sym("z", b.fn.size1_in(0))
            args = [ca.SX.sym(f"a{i}", b.fn.sparsity_in(i)) for i in range(1, b.fn.n_in())]
            r = b.fn(z, *args)
            lam = ca.SX.sym("lam", r.shape[0])
            fn = ca.Function(f"{b.fn.name()}_vjp", [z, *args, lam], [ca.jtimes(r, z, lam, True)])
        z = ca.reshape(w[b.variables.ravel().tolist()], b.variables.shape[1], b.copies)
        lam = ca.reshape(lam_g[b.rows.ravel().tolist()], b.rows.shape[1], b.copies)
        products.append(ca.vec(fn.map(b.copies)(z, *b.args, lam)))  # copy by copy, as b.variables' rows
        columns.append(b.variables.ravel())
    into = np.concatenate(columns)
    summing = ca.DM(ca.Sparsity.triplet(w.shape[0], into.size, into.tolist(), list(range(into.size))), 1.0)
    return ca.mtimes(summing, ca.vertcat(*products))


def _symmetric(triu: ca.MX) -> ca.MX:
    """The symmetric matrix of an upper triangle, each nonzero gathered from the triangle's (one gather, where
    triu + triuᵀ - diag is three sparse operations)."""
    pattern = triu.sparsity()
    position = {ij: k for k, ij in enumerate(zip(*pattern.get_triplet()))}
    both = pattern + pattern.T
    source = [position[min(i, j), max(i, j)] for i, j in zip(*both.get_triplet())]
    return ca.sparsity_cast(triu.nz[source], both)


def _end_blocks(problem: MinimumTimeProblem, ps: ca.MX, xs: ca.MX, last_node: np.ndarray, first_row: int,
                final_time: np.ndarray, control: np.ndarray) -> list[Block]:
    """The terminal conditions (rows from first_row), the final time and the control smoothing as blocks."""
    nx, nu = problem.x0.size, problem.u_scale.size
    p_sym, xs_sym, xN = ca.SX.sym("p", problem.parameters.size), ca.SX.sym("xs", nx), ca.SX.sym("xN", nx)
    terminal = problem.terminal(xN * xs_sym, p_sym) / ca.DM(problem.terminal_scale)
    blocks = [Block(ca.Function("terminal", [xN, p_sym, xs_sym], [terminal]), last_node, (ps, xs),
                    first_row + np.arange(terminal.shape[0])[None, :])]
    T = ca.SX.sym("T")
    blocks.append(Block(ca.Function("final_time", [T], [T]), final_time))
    if control.shape[0] > 1:
        du = ca.SX.sym("du", 2 * nu)
        smoothing = problem.control_smoothing * ca.sumsqr(du[nu:] - du[:nu])
        blocks.append(Block(ca.Function("smoothing", [du], [smoothing]), np.hstack([control[:-1], control[1:]])))
    return blocks
