"""Rewrites of a model's expressions before they are compiled for DOP853: the same functions, less work per call.

`dynamics.dop853.compiled_model` applies both to the right-hand side and the outputs (bench/README.md has
what each gains):

- `expand_angle_sums`: a sine or cosine of a sum of angles, ±x_i ± x_j + c(p) (the model's geometry is
  full of them: cos(phi + omega - gamma1 - gamma5)), is expanded by the angle-addition formulas into sines
  and cosines of the single states and of the parameters' part c(p). The state's sines and cosines are then
  shared by every such sum (the C compiler computes each pair with one sincos), and c(p)'s are parametric.
  The values agree with the original to a few units in the last place, not bit for bit.
- `hoist_parametric`: the subexpressions that depend on the parameters only are taken out
  (`casadi.extract_parametric`) and become extra entries of the parameter vector, computed once per
  parameter set instead of at every evaluation (bit-identical: the same operations, done once).
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

__all__ = ["Hoisted", "expand_angle_sums", "hoist_parametric"]

_TRIG = (ca.OP_SIN, ca.OP_COS)


def _angle_sum(arg: ca.SX, x: ca.SX, others: ca.SX) -> tuple[list[tuple[int, int]], ca.SX] | None:
    """arg as sum(sign · x[i]) + c, signs ±1, c free of x and of `others`: the (i, sign) terms and c, else None."""
    if ca.depends_on(arg, others):
        return None
    coefficients = ca.jacobian(arg, x)
    if ca.depends_on(coefficients, ca.vertcat(x, others)):
        return None  # not affine in x
    values = [float(v) for v in ca.evalf(coefficients).full().ravel()]
    if any(v not in (-1.0, 0.0, 1.0) for v in values):
        return None
    terms = [(i, int(v)) for i, v in enumerate(values) if v != 0.0]
    offset = ca.substitute(arg, x, ca.SX.zeros(x.sparsity()))  # exact: arg is affine in x
    return terms, offset


def _is_zero(expr: ca.SX) -> bool:
    return bool(expr.is_constant() and float(ca.evalf(expr)) == 0.0)


def _sin_cos_of_sum(terms: list[tuple[int, int]], offset: ca.SX, states: dict[int, tuple[ca.SX, ca.SX]]
                    ) -> tuple[ca.SX, ca.SX]:
    """sin and cos of sum(sign · x[i]) + offset by the angle-addition formulas; states[i] = (sin x[i], cos x[i])."""
    (first, sign), *rest = terms
    s, c = states[first]
    if sign < 0:
        s = -s
    for i, sign in rest:
        si, ci = states[i]
        if sign < 0:
            si = -si
        s, c = s * ci + c * si, c * ci - s * si
    if not _is_zero(offset):
        so, co = ca.sin(offset), ca.cos(offset)
        s, c = s * co + c * so, c * co - s * so
    return s, c


def expand_angle_sums(expressions: list[ca.SX], x: ca.SX, p: ca.SX, others: tuple[ca.SX, ...] = ()) -> list[ca.SX]:
    """The expressions with each sine and cosine of a sum of states plus parameters expanded into sines and
    cosines of the single states and of the parameters' part.

    sin(a) and cos(a) with a = sum(sign_i · x_i) + c(p), signs ±1, at least two terms, become polynomials in
    sin(x_i), cos(x_i), sin(c) and cos(c). Every other operation is rebuilt as it was.

    Parameters
    ----------
    expressions : list of casadi.SX
        The expressions (any shapes), in x, p and the others.
    x : casadi.SX
        The states, a column of symbols.
    p : casadi.SX
        The parameters, a column of symbols.
    others : tuple of casadi.SX
        Any other symbols of the expressions (an input): an argument that depends on them is left as it is.

    Returns
    -------
    list of casadi.SX
        The rewritten expressions, same shapes.
    """
    inputs = [x, p, *others]
    f = ca.Function("expanded", inputs, expressions)
    excluded = ca.vertcat(*others) if others else ca.SX(0, 1)
    work: list[ca.SX | None] = [None] * f.sz_w()
    states = {i: (ca.sin(x[i]), ca.cos(x[i])) for i in range(x.numel())}
    outputs = [ca.SX.zeros(f.sparsity_out(k)) for k in range(f.n_out())]
    for k in range(f.n_instructions()):
        op, into, args = f.instruction_id(k), f.instruction_output(k), f.instruction_input(k)
        if op == ca.OP_INPUT:
            work[into[0]] = inputs[args[0]].nz[args[1]]
        elif op == ca.OP_OUTPUT:
            outputs[into[0]].nz[into[1]] = work[args[0]]
        elif op == ca.OP_CONST:
            work[into[0]] = ca.SX(f.instruction_constant(k))
        elif op in _TRIG:
            sum_ = _angle_sum(work[args[0]], x, excluded)
            if sum_ is None or len(sum_[0]) + (not _is_zero(sum_[1])) < 2:
                work[into[0]] = ca.SX.unary(op, work[args[0]])
            else:
                s, c = _sin_cos_of_sum(*sum_, states)
                work[into[0]] = s if op == ca.OP_SIN else c
        elif len(args) == 1:
            work[into[0]] = ca.SX.unary(op, work[args[0]])
        elif len(args) == 2:
            work[into[0]] = ca.SX.binary(op, work[args[0]], work[args[1]])
        else:
            raise NotImplementedError(f"expand_angle_sums: operation {op} with {len(args)} arguments")
    return outputs


@dataclass(frozen=True)
class Hoisted:
    """Expressions with their parameter-only parts taken out as extra parameters.

    Parameters
    ----------
    expressions : list of casadi.SX
        The expressions in the states, inputs and the extended parameter vector.
    extended : casadi.SX
        The extended parameter vector, [p; e]: the parameters, then the symbols e of the parts taken out.
    parametric : casadi.SX
        The parts taken out, in the parameters p only: e = parametric(p).
    """

    expressions: list[ca.SX]
    extended: ca.SX
    parametric: ca.SX


def hoist_parametric(expressions: list[ca.SX], p: ca.SX) -> Hoisted:
    """Take the subexpressions that depend on the parameters only out of the expressions.

    Parameters
    ----------
    expressions : list of casadi.SX
        The expressions.
    p : casadi.SX
        The parameters, a column of symbols.

    Returns
    -------
    Hoisted
        The expressions in [p; e], e's symbols and their values in p.
    """
    rewritten, symbols, parametric = ca.extract_parametric(expressions, p)
    extra = ca.vertcat(*symbols) if symbols else ca.SX(0, 1)
    values = ca.vertcat(*parametric) if parametric else ca.SX(0, 1)
    return Hoisted(list(rewritten), ca.vertcat(p, extra), values)
