"""Exact sparse derivatives of a block-structured NLP, from the derivatives of one copy of each block.

A collocation NLP is many copies of a few small functions: one interval's collocation equations,
a path constraint at one point, a continuity condition. Differentiating the whole expanded graph
costs CasADi seconds (SX Jacobian and Hessian of 150 intervals); differentiating one copy of each
block costs milliseconds. Each block's Jacobian and Lagrangian Hessian are differentiated once in
SX, mapped over the copies, and scattered (duplicates summed) into the global sparse matrices by a
constant matrix. The result is what IPOPT's `jac_g`, `grad_f` and `hess_lag` options take.

With `compiled`, each block, its Jacobian and its Hessian run as generated C (one library per set of blocks,
built once and kept in the disk cache of `dynamics.ccache`): the maps over the copies then call machine code
instead of CasADi's virtual machine, for a solver called many times on one NLP. The objective and constraints
stay CasADi expressions as well (`f`, `g`: what a solver differentiates itself); `evaluation` computes them
from the generated blocks, for a solver that takes every derivative from here.

Physics-free: the blocks are any CasADi functions.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Sequence

import casadi as ca
import numpy as np

from dynamics import ccache
from dynamics.errors import SimulationError

__all__ = ["Block", "BlockNlp", "Derivatives"]


@dataclass(frozen=True)
class Block:
    """K copies of fn(z, *args): stacked into rows of the constraints, or summed into the objective.

    Parameters
    ----------
    fn : casadi.Function
        An SX function (z, *args) -> r; z (nz,) is differentiated, the args are not.
    variables : ndarray
        (K, nz) indices into the NLP's variable vector of each copy's z.
    args : tuple
        The other inputs, each an MX or DM of K columns (one per copy) or of one (shared by all).
    rows : ndarray or None
        (K, nr) rows of the constraint vector that each copy's r fills; None: an objective term
        (r scalar, summed over the copies).
    derivatives : Derivatives or None
        The copy's Jacobian and Hessian, given (for an fn that SX cannot differentiate: an implicit function);
        None: differentiated from fn in SX.
    """

    fn: ca.Function
    variables: np.ndarray
    args: tuple = ()
    rows: np.ndarray | None = None
    derivatives: Derivatives | None = None

    @property
    def copies(self) -> int:
        """The number of copies K."""
        return int(self.variables.shape[0])


@dataclass(frozen=True)
class Derivatives:
    """One block's derivatives of one copy: Jacobian and Hessian nonzeros as functions, and their patterns."""

    jacobian: ca.Function  # (z, *args) -> nonzeros of dr/dz
    jacobian_pattern: ca.Sparsity
    hessian: ca.Function  # (z, *args, lam) -> nonzeros of d²(lam·r)/dz²
    hessian_pattern: ca.Sparsity


def _compiled(blocks: Sequence[Block], locals_: list[Derivatives], stem: str, required: bool
              ) -> tuple[list[ca.Function], list[Derivatives]] | None:
    """The blocks, their Jacobians and Hessians as generated C in one cached library: (the blocks, their
    derivatives); None where no library can be built and `required` is false (SimulationError if it is true)."""
    functions = [f for b, loc in zip(blocks, locals_) for f in (b.fn, loc.jacobian, loc.hessian)]
    try:
        path = str(ccache.casadi_library(stem, functions))
    except SimulationError:
        if required:
            raise
        return None
    native = [ca.external(f.name(), path) for f in functions]
    return native[::3], [dataclasses.replace(loc, jacobian=native[3 * k + 1], hessian=native[3 * k + 2])
                         for k, loc in enumerate(locals_)]


def _local(block: Block) -> Derivatives:
    if block.derivatives is not None:
        return block.derivatives
    fn = block.fn
    z = ca.SX.sym("z", fn.size1_in(0))
    args = [ca.SX.sym(f"a{i}", fn.sparsity_in(i)) for i in range(1, fn.n_in())]
    r = fn(z, *args)
    lam = ca.SX.sym("lam", r.shape[0])
    jac = ca.jacobian(r, z)
    hess = ca.hessian(ca.dot(lam, r), z)[0]
    name = fn.name()
    return Derivatives(ca.Function(f"{name}_jac", [z, *args], [jac.nz[:]]), jac.sparsity(),
                       ca.Function(f"{name}_hess", [z, *args, lam], [hess.nz[:]]), hess.sparsity())


class _Scatter:
    """Triplets (row, column) of many values -> one CCS sparse matrix, duplicates summed."""

    def __init__(self, shape: tuple[int, int]) -> None:
        self.shape = shape
        self._rows: list[np.ndarray] = []
        self._cols: list[np.ndarray] = []
        self._keep: list[np.ndarray] = []

    def add(self, rows: np.ndarray, cols: np.ndarray, keep: np.ndarray | None = None) -> None:
        self._rows.append(rows.ravel())
        self._cols.append(cols.ravel())
        self._keep.append(np.ones(rows.size, bool) if keep is None else keep.ravel())

    def matrix(self, values: ca.MX) -> ca.MX:
        """The sparse matrix whose triplet values (in the order added) are `values`."""
        rows, cols, keep = (np.concatenate(a) for a in (self._rows, self._cols, self._keep))
        n_rows, n_cols = self.shape
        key = cols[keep].astype(np.int64) * n_rows + rows[keep]
        unique, position = np.unique(key, return_inverse=True)  # sorted by column, then row: CCS order
        colind = np.searchsorted(unique // n_rows, np.arange(n_cols + 1), side="left")
        pattern = ca.Sparsity(n_rows, n_cols, colind.tolist(), (unique % n_rows).tolist())
        summing = ca.DM(ca.Sparsity.triplet(unique.size, rows.size, position.tolist(),
                                            np.nonzero(keep)[0].tolist()), 1.0)
        return ca.sparsity_cast(ca.mtimes(summing, values), pattern)


class BlockNlp:
    """The objective, constraints and their exact derivatives of an NLP made of blocks.

    Parameters
    ----------
    w : casadi.MX
        The variable vector (a symbol, (n_w,)).
    p : casadi.MX
        The parameter vector (a symbol) the blocks' args depend on.
    blocks : sequence of Block
        The constraint blocks (their rows tile 0 .. n_g-1, each row once) and the objective terms.
    compiled : bool or None
        The blocks and their derivatives as generated C (`dynamics.compiled`'s policy): None where a compiler or the
        cached library is found, else CasADi's evaluation; True: C or SimulationError; False: CasADi's evaluation.
    name : str
        The compiled library's name stem.

    Raises
    ------
    ValueError
        If the constraint rows do not cover every row exactly once.
    """

    def __init__(self, w: ca.MX, p: ca.MX, blocks: Sequence[Block], compiled: bool | None = False,
                 name: str = "nlp_blocks") -> None:
        n_w = w.shape[0]
        derivatives = [_local(b) for b in blocks]
        native = None if compiled is False else _compiled(blocks, derivatives, name, compiled is True)
        self.compiled = native is not None  # the blocks and their derivatives run as generated C
        functions = [b.fn for b in blocks] if native is None else native[0]
        derivatives = derivatives if native is None else native[1]
        locals_ = {id(b): loc for b, loc in zip(blocks, derivatives)}
        constraints = [b for b in blocks if b.rows is not None]
        objective = [b for b in blocks if b.rows is None]
        rows = np.concatenate([b.rows.ravel() for b in constraints])
        n_g = rows.size
        if not np.array_equal(np.sort(rows), np.arange(n_g)):
            raise ValueError("the constraint blocks' rows must cover 0 .. n_g-1, each exactly once")
        lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", n_g)

        def gathered(b: Block) -> ca.MX:
            return ca.reshape(w[b.variables.ravel().tolist()], b.variables.shape[1], b.copies)

        order = np.argsort(rows)

        def assembled(fns: Sequence[ca.Function]) -> tuple[ca.MX, ca.MX]:
            values = {id(b): fn.map(b.copies)(gathered(b), *b.args) for b, fn in zip(blocks, fns)}
            return (sum(ca.sum2(values[id(b)]) for b in objective),
                    ca.vertcat(*[ca.vec(values[id(b)]) for b in constraints])[order.tolist()])

        f, g = assembled([b.fn for b in blocks])
        f_evaluated, g_evaluated = (f, g) if native is None else assembled(functions)

        jacobian, gradient, hessian = _Scatter((n_g, n_w)), _Scatter((n_w, 1)), _Scatter((n_w, n_w))
        jac_values, grad_values, hess_values = [], [], []
        for b in blocks:
            loc, z = locals_[id(b)], gathered(b)
            sp = loc.jacobian_pattern
            cols = b.variables[:, sp.get_col()]
            nz = ca.vec(loc.jacobian.map(b.copies)(z, *b.args))
            if b.rows is None:
                gradient.add(cols, np.zeros_like(cols))
                grad_values.append(nz)
                lam = lam_f
            else:
                jacobian.add(b.rows[:, sp.row()], cols)
                jac_values.append(nz)
                lam = ca.reshape(lam_g[b.rows.ravel().tolist()], b.rows.shape[1], b.copies)
            hp = loc.hessian_pattern
            i, j = b.variables[:, hp.row()], b.variables[:, hp.get_col()]
            hessian.add(i, j, keep=i <= j)  # the upper triangle, as IPOPT's interface takes it
            hess_values.append(ca.vec(loc.hessian.map(b.copies)(z, *b.args, lam)))

        self.f, self.g = f, g
        self.evaluation = ca.Function("block_nlp", [w, p], [f_evaluated, g_evaluated], ["x", "p"], ["f", "g"])
        self.jac_g = ca.Function("block_jac_g", [w, p], [g_evaluated, jacobian.matrix(ca.vertcat(*jac_values))],
                                 ["x", "p"], ["g", "jac_g_x"])
        self.grad_f = ca.Function("block_grad_f", [w, p],
                                  [f_evaluated, ca.densify(gradient.matrix(ca.vertcat(*grad_values)))],
                                  ["x", "p"], ["f", "grad_f_x"])
        self.hess_lag = ca.Function("block_hess_lag", [w, p, lam_f, lam_g],
                                    [hessian.matrix(ca.vertcat(*hess_values))],
                                    ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"])

    @property
    def solver_options(self) -> dict:
        """nlpsol options that make IPOPT use these derivatives instead of CasADi's AD of the whole graph."""
        return {"jac_g": self.jac_g, "grad_f": self.grad_f, "hess_lag": self.hess_lag}
