"""The rewrites before compiling for DOP853: the same functions (angle sums to round-off, hoisting bit for bit)
with fewer sines and cosines, and the compiled model's extended parameter vector."""
import casadi as ca
import numpy as np
import pytest

from dynamics import dop853
from dynamics.codegen import expand_angle_sums, hoist_parametric
from dynamics.model import DEFAULT_VARIANT, N_STATE, PAPER_VARIANT, PARAMETER_NAMES, model_for
from dynamics.parameters import DEFAULT
from dynamics.simulate import Simulator

RELATIVE = 1e-12  # the expanded angle sums against the original, relative to each function's largest entry


def _model_functions(variant):
    m = model_for(variant)
    return m, [m.xdot_expr, m.outputs(m.x_sym, m.u_sym, m.p_sym)]


def _trig_of_states(f: ca.Function) -> list[str]:
    """The argument of each sine and cosine f computes that depends on its first input (the states):
    ``"in0[i]"`` for a single state, ``"expression"`` for anything else."""
    work: dict[int, tuple[frozenset, str | None]] = {}
    found = []
    for k in range(f.n_instructions()):
        op, into, args = f.instruction_id(k), f.instruction_output(k), f.instruction_input(k)
        if op == ca.OP_INPUT:
            work[into[0]] = (frozenset({args[0]}), f"in{args[0]}[{args[1]}]")
        elif op == ca.OP_CONST:
            work[into[0]] = (frozenset(), None)
        elif op != ca.OP_OUTPUT:
            depends = frozenset().union(*(work[j][0] for j in args))
            if op in (ca.OP_SIN, ca.OP_COS) and 0 in depends:
                found.append(work[args[0]][1] or "expression")
            work[into[0]] = (depends, None)
    return found


@pytest.mark.parametrize("variant", [DEFAULT_VARIANT, PAPER_VARIANT])
def test_expanded_angle_sums_equal_the_model_at_random_states(variant, random_states):
    m, expressions = _model_functions(variant)
    expanded = expand_angle_sums(expressions, m.x_sym, m.p_sym, (m.u_sym,))
    before = ca.Function("before", [m.x_sym, m.u_sym, m.p_sym], [ca.cse(e) for e in expressions])
    after = ca.Function("after", [m.x_sym, m.u_sym, m.p_sym], [ca.cse(e) for e in expanded])
    p = Simulator(DEFAULT, variant).start.parameter_vector
    rng = np.random.default_rng(7)
    for x in random_states:
        u = rng.uniform(-0.05, 0.05)
        for a, b in zip(before(x, u, p), after(x, u, p)):
            a, b = np.array(a).ravel(), np.array(b).ravel()
            assert np.max(np.abs(a - b)) <= RELATIVE * np.max(np.abs(a))
    # every sine and cosine of the state is now one of a single angle, phi or omega
    assert "expression" in _trig_of_states(before)
    assert set(_trig_of_states(after)) == {"in0[2]", "in0[3]"}


def test_a_sum_is_expanded_only_with_unit_coefficients_and_without_the_input():
    x, p, u = ca.SX.sym("x", 3), ca.SX.sym("p", 2), ca.SX.sym("u")
    cases = [ca.sin(x[0] - x[1] + p[0] * p[1]), ca.cos(-x[2] + p[0]), ca.cos(x[0] + x[1] + x[2]),
             ca.sin(2 * x[0] + p[0]), ca.sin(x[0] + u), ca.cos(x[0] * x[1] + p[1]), ca.sin(x[1]), ca.cos(p[0])]
    expanded = expand_angle_sums([ca.vertcat(*cases)], x, p, (u,))[0]
    f = ca.Function("f", [x, p, u], [ca.vertcat(*cases), expanded])
    for values in np.random.default_rng(3).uniform(-3, 3, (20, 6)):
        a, b = (np.array(v).ravel() for v in f(values[:3], values[3:5], values[5]))
        np.testing.assert_allclose(b, a, rtol=0, atol=4e-15)
    kept = [ca.sin(2 * x[0] + p[0]), ca.sin(x[0] + u), ca.cos(x[0] * x[1] + p[1]), ca.sin(x[1]), ca.cos(p[0])]
    for i, original in enumerate(kept, start=3):
        assert ca.is_equal(expanded[i], original, 3), f"case {i} should be left as it is"
    for i in range(3):
        assert set(_trig_of_states(ca.Function("g", [x, p, u], [expanded[i]]))) <= {"in0[0]", "in0[1]", "in0[2]"}


def test_hoisting_is_bit_identical_and_takes_the_parameter_only_parts_out(random_states):
    m, expressions = _model_functions(DEFAULT_VARIANT)
    expressions = [ca.cse(e) for e in expressions]
    hoisted = hoist_parametric(expressions, m.p_sym)
    assert not ca.depends_on(hoisted.parametric, ca.vertcat(m.x_sym, m.u_sym))
    before = ca.Function("before", [m.x_sym, m.u_sym, m.p_sym], expressions)
    after = ca.Function("after", [m.x_sym, m.u_sym, hoisted.extended], hoisted.expressions)
    parametric = ca.Function("parametric", [m.p_sym], [hoisted.parametric])
    assert after.n_instructions() < before.n_instructions()
    p = Simulator(DEFAULT, DEFAULT_VARIANT).start.parameter_vector
    extended = np.r_[p, np.array(parametric(p)).ravel()]
    for x in random_states:
        for a, b in zip(before(x, 0.01, p), after(x, 0.01, extended)):
            np.testing.assert_array_equal(np.array(b), np.array(a))


def test_the_compiled_model_extends_the_parameters_and_set_parameter_updates_them():
    windy = Simulator(DEFAULT.replace(wind_speed_m_s=5.0), DEFAULT_VARIANT)
    model = dop853.compiled_model(DEFAULT_VARIANT, False)
    p = windy.start.parameter_vector
    assert model.n_parametric > 0 and model.extend(p).size == p.size + model.n_parametric
    integrator = dop853.Integrator(model, p, 1e-6, 1e-8, (np.zeros((0, N_STATE)), np.zeros(0)), None, 0)
    wind = PARAMETER_NAMES.index("wind_speed_m_s")
    integrator.set_parameter(wind, 12.0)
    changed = p.copy()
    changed[wind] = 12.0
    np.testing.assert_array_equal(integrator._p, model.extend(changed))
    assert not np.array_equal(model.extend(changed), model.extend(p))
