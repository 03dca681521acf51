"""The condensed Radau NLP's intervals: the inner Newton solve's root is the root of today's collocation equations,
and its Jacobian and Lagrangian Hessian are the implicit function's, against CasADi's own Newton rootfinder
differentiated by CasADi (the full-space blocks' equations, reduced) and against finite differences."""
import dataclasses

import casadi as ca
import numpy as np
import pytest

from dynamics import compiled
from dynamics.parameters import DEFAULT
from ocp import MinimumTimeLowering
from ocp.collocation import (
    StructureError,
    radau_coefficients,
    transcription_blocks,
    variable_layout,
)
from ocp.condensed import MAX_SLOTS, interval_library, take_slots

pytestmark = pytest.mark.skipif(not compiled.available(), reason="no C compiler: the condensed intervals are C")


@pytest.fixture(scope="module")
def interval(nominal_optimum):
    """The intervals' functions on the re-plans' problem, and one interval of the design optimum as a point:
    z = (T, x_k, u_k, x_{k+1}) and q scaled, the guess of Z moved off the optimum's collocation states."""
    design = nominal_optimum[1]
    problem = MinimumTimeLowering(DEFAULT, intervals=30).problem()
    _, C = radau_coefficients(3)
    bounded = np.flatnonzero(np.isfinite(problem.x_lower) | np.isfinite(problem.x_upper))
    functions = interval_library(problem, C, bounded)
    solution = design.collocation
    k, xs, us = 7, problem.x_scale, problem.u_scale
    z = np.concatenate([[solution.final_time_s], solution.x_nodes[k] / xs, solution.u[k] / us,
                        solution.x_nodes[k + 1] / xs])
    q = np.concatenate([[solution.fractions[k]], design.parameter_vector, xs, us])
    Z_opt = (solution.x_colloc[k] / xs).ravel()
    guess = Z_opt + 1e-3 * np.sin(np.arange(Z_opt.size))
    return problem, C, bounded, functions, z, q, guess, float(take_slots(1))


def _reference(problem, C, bounded):
    """The interval's outputs r(Z(z), z) from the full-space blocks' own equations, Z by CasADi's Newton rootfinder
    in its interpreter: an MX function of (z, q) that CasADi differentiates through the implicit function."""
    nx, nu, d = problem.x0.size, problem.u_scale.size, C.shape[0] - 1
    n_p = problem.parameters.size
    P = ca.MX.sym("P", n_p + nx + nu)
    layout = variable_layout(nx, nu, 1, d)
    blocks = {b.fn.name(): b.fn for b in transcription_blocks(problem, C, np.ones(1), P, layout)}
    Z, z, q = ca.SX.sym("Z", nx * d), ca.SX.sym("z", 1 + 2 * nx + nu), ca.SX.sym("q", 1 + n_p + nx + nu)
    frac, ps, xs, us = q[0], q[1:1 + n_p], q[1 + n_p:1 + n_p + nx], q[1 + n_p + nx:]
    T, x, u = z[0], z[1:1 + nx], z[1 + nx:1 + nx + nu]
    residual = blocks["interval"](ca.vertcat(T, x, Z, u), frac, ps, xs, us)
    newton = ca.rootfinder("reference", "newton", ca.Function("G", [Z, ca.vertcat(z, q)], [residual]),
                           {"abstol": 1e-13, "abstolStep": 1e-14, "max_iter": 50})
    Zg, zm, qm = ca.MX.sym("Zg", nx * d), ca.MX.sym("z", z.shape[0]), ca.MX.sym("q", q.shape[0])
    root = newton(Zg, ca.vertcat(zm, qm))
    points = ca.reshape(root, nx, d)
    qs = [qm[1:1 + n_p], qm[1 + n_p:1 + n_p + nx], qm[1 + n_p + nx:]]
    rows = [blocks["continuity"](ca.vertcat(zm[1 + nx + nu:], points[:, d - 1]))]
    path = [blocks["path"](ca.vertcat(points[:, j], zm[1 + nx:1 + nx + nu]), *qs) for j in range(d)]
    rows += [ca.vertcat(*[path[j][c] for j in range(d)]) for c in range(len(problem.path))]
    rows += [points[int(i), :].T for i in bounded]
    return ca.Function("reference", [Zg, zm, qm], [root, ca.vertcat(*rows)])


def test_the_inner_solve_s_root_is_the_collocation_equations_root(interval):
    problem, C, bounded, functions, z, q, guess, slot = interval
    reference = _reference(problem, C, bounded)
    Z = np.array(functions["root"](z, q, guess, slot)).ravel()
    Z_ref, r_ref = (np.array(v).ravel() for v in reference(guess, z, q))
    assert np.abs(Z - guess).max() > 1e-4  # it moved
    np.testing.assert_allclose(Z, Z_ref, atol=1e-10)
    np.testing.assert_allclose(np.array(functions["value"](z, q, guess, slot)).ravel(), r_ref, atol=1e-10)


def test_the_jacobian_is_the_implicit_function_s(interval):
    """Against CasADi's AD through its rootfinder and against central differences of the value."""
    problem, C, bounded, functions, z, q, guess, slot = interval
    reference = _reference(problem, C, bounded)
    zm = ca.MX.sym("z", z.size)
    r = reference(guess, zm, q)[1]
    J_ad = np.array(ca.Function("j", [zm], [ca.jacobian(r, zm)])(z))
    J = np.array(functions["jacobian"](z, q, guess, slot))
    np.testing.assert_allclose(J, J_ad, atol=1e-8 * np.abs(J_ad).max())
    step = 1e-6
    value = functions["value"]
    J_fd = np.column_stack([(np.array(value(z + step * e, q, guess, slot)) - np.array(value(z - step * e, q, guess,
                             slot))).ravel() / (2 * step) for e in np.eye(z.size)])
    np.testing.assert_allclose(J, J_fd, atol=1e-6 * np.abs(J).max())


def test_the_vector_jacobian_product_is_the_implicit_function_s(interval):
    """(dr/dz)ᵀλ against CasADi's reverse-mode AD through its rootfinder, at a new point and at the point whose
    sensitivities the slot already holds (the product then reuses them)."""
    problem, C, bounded, functions, z, q, guess, slot = interval
    lam = np.cos(np.arange(functions["value"].size1_out(0)))
    reference = _reference(problem, C, bounded)
    zm = ca.MX.sym("z", z.size)
    adjoint = ca.Function("v", [zm], [ca.jtimes(reference(guess, zm, q)[1], zm, ca.DM(lam), True)])
    for point in (z * (1.0 + 1e-7), z * (1.0 + 1e-7)):
        expected = np.array(adjoint(point)).ravel()
        np.testing.assert_allclose(np.array(functions["vjp"](point, q, guess, slot, lam)).ravel(), expected,
                                   atol=1e-8 * np.abs(expected).max())


def test_the_hessian_is_the_implicit_function_s(interval):
    """d²(λᵀr)/dz² against CasADi's second-order AD through its rootfinder and against central differences of
    λᵀ(dr/dz)."""
    problem, C, bounded, functions, z, q, guess, slot = interval
    nr = functions["value"].size1_out(0)
    lam = np.cos(np.arange(nr))
    reference = _reference(problem, C, bounded)
    zm = ca.MX.sym("z", z.size)
    H_ad = np.array(ca.Function("h", [zm], [ca.hessian(ca.dot(lam, reference(guess, zm, q)[1]), zm)[0]])(z))
    H = np.array(functions["hessian"](z, q, guess, slot, lam))
    np.testing.assert_allclose(H, H.T, atol=0.0)
    np.testing.assert_allclose(H, H_ad, atol=1e-7 * np.abs(H_ad).max())
    step = 1e-6
    jacobian = functions["jacobian"]
    H_fd = np.column_stack([(lam @ np.array(jacobian(z + step * e, q, guess, slot))
                             - lam @ np.array(jacobian(z - step * e, q, guess, slot))) / (2 * step)
                            for e in np.eye(z.size)])
    np.testing.assert_allclose(H, H_fd, atol=1e-5 * np.abs(H).max())


def test_the_adjoint_is_the_collocation_rows_multiplier(interval):
    """ν solves G_Zᵀ ν = −r_Zᵀ λ: the Lagrangian λᵀr + νᵀG is stationary in Z (CasADi's AD of the full-space
    equations at the root)."""
    problem, C, bounded, functions, z, q, guess, slot = interval
    nr = functions["value"].size1_out(0)
    lam = np.cos(np.arange(nr))
    nu = np.array(functions["adjoint"](z, q, guess, slot, lam)).ravel()
    Z = np.array(functions["root"](z, q, guess, slot)).ravel()
    nx, d = problem.x0.size, C.shape[0] - 1
    Zs = ca.SX.sym("Z", nx * d)
    P = ca.MX.sym("P", q.size - 1)
    blocks = {b.fn.name(): b.fn for b in transcription_blocks(problem, C, np.ones(1), P,
                                                               variable_layout(nx, 1, 1, d))}
    n_p = problem.parameters.size
    qs = [q[1:1 + n_p], q[1 + n_p:1 + n_p + nx], q[1 + n_p + nx:]]
    G = blocks["interval"](ca.vertcat(z[0], z[1:1 + nx], Zs, z[1 + nx]), q[0], *qs)
    points = ca.reshape(Zs, nx, d)
    path = [blocks["path"](ca.vertcat(points[:, j], z[1 + nx]), *qs) for j in range(d)]
    r = ca.vertcat(z[2 + nx:] - points[:, d - 1], *[ca.vertcat(*[path[j][c] for j in range(d)])
                                                    for c in range(len(problem.path))],
                   *[points[int(i), :].T for i in bounded])
    gradient = ca.Function("grad", [Zs], [ca.gradient(ca.dot(lam, r) + ca.dot(nu, G), Zs)])
    assert np.abs(np.array(gradient(Z))).max() <= 1e-9 * max(np.abs(nu).max(), 1.0)


def test_a_point_without_an_inner_root_answers_finite_values_a_solver_rejects(interval):
    """Where Newton finds no root (here a NaN in the interval's time), the value is one huge residual in every row
    and the derivatives are zero, all finite (an error or a NaN can stall FATROP's inertia correction); the root
    and the adjoint, read at an answer, raise; the slot then finds the good point's root again."""
    _, _, _, functions, z, q, guess, slot = interval
    nr = functions["value"].size1_out(0)
    lam = np.cos(np.arange(nr))
    before = np.array(functions["value"](z, q, guess, slot)).ravel()
    bad = z.copy()
    bad[0] = np.nan
    value = np.array(functions["value"](bad, q, guess, slot)).ravel()
    assert np.all(value == value[0]) and value[0] >= 1e9 and np.isfinite(value[0])
    for name, extra in (("jacobian", ()), ("vjp", (lam,)), ("hessian", (lam,))):
        np.testing.assert_array_equal(np.array(functions[name](bad, q, guess, slot, *extra)), 0.0)
    for name, extra in (("root", ()), ("adjoint", (lam,))):
        with pytest.raises(RuntimeError):
            functions[name](bad, q, guess, slot, *extra)
    np.testing.assert_allclose(np.array(functions["value"](z, q, guess, slot)).ravel(), before, rtol=0, atol=1e-12)


@pytest.mark.slow  # it builds a condensed planner's NLP library (~25 s on an empty cache)
def test_a_problem_with_other_bounded_states_is_refused(nominal_optimum):
    from controllers.replan import ShrinkingHorizonPlanner

    planner = ShrinkingHorizonPlanner(MinimumTimeLowering(DEFAULT, intervals=30), formulation="condensed")
    problem = planner.problem
    free = np.full(problem.x0.size, np.inf)
    other = dataclasses.replace(problem, x_lower=-free, x_upper=free)  # the drum speed no longer bounded
    with pytest.raises(StructureError, match="bounded states"):
        planner.condensed.data(other, np.zeros(planner.transcription.solver.size1_in("x0")))


def test_threads_on_their_own_slots_give_the_results_of_one(interval):
    """Two threads evaluating the Hessian of two slots at once get what one thread gets: the pieces' scratch is
    each thread's own (the slots are the only shared state, one a thread here)."""
    from concurrent.futures import ThreadPoolExecutor

    _, _, _, functions, z, q, guess, _ = interval
    lam = np.cos(np.arange(functions["value"].size1_out(0)))
    points = [z, z * (1.0 + 1e-6)]

    def hessians(i, slot):  # a fresh slot each time: a slot's next Newton starts from its last root
        return [np.array(functions["hessian"](points[i] * (1.0 + 1e-9 * (r % 7)), q, guess, slot, lam))
                for r in range(200)]

    alone = [hessians(i, float(take_slots(1))) for i in (0, 1)]
    with ThreadPoolExecutor(2) as pool:
        together = list(pool.map(hessians, [0, 1], [float(take_slots(1)) for _ in range(2)]))
    for one, two in zip(alone, together):
        for a, b in zip(one, two):
            np.testing.assert_array_equal(b, a)


def test_a_buffered_call_is_the_function_s_call_and_a_failed_evaluation_raises(interval):
    """BufferedFunction (the arrays' memory, no DM conversions) answers what the function's own call answers, inputs
    by position or by name, the outputs asked for only; a failed evaluation (a root where there is none) raises as the
    function's own call does."""
    from ocp.condensed import BufferedFunction

    _, _, _, functions, z, q, guess, slot = interval
    lam = np.cos(np.arange(functions["value"].size1_out(0)))
    hessian = functions["hessian"]
    buffered = BufferedFunction(hessian)
    expected = np.array(hessian(z, q, guess, slot, lam)).ravel(order="F")
    np.testing.assert_array_equal(buffered(z, q, guess, slot, lam)[0], expected)
    names = hessian.name_in()
    np.testing.assert_array_equal(buffered(**dict(zip(names, (z, q, guess, slot, lam))))[0], expected)
    assert buffered(z, q, guess, slot, 2.0 * lam)[0] is not buffered(z, q, guess, slot, lam)[0]  # copies
    bad = z.copy()
    bad[0] = np.nan
    with pytest.raises(RuntimeError):
        functions["root"](bad, q, guess, slot)
    with pytest.raises(RuntimeError, match="evaluation failed"):
        BufferedFunction(functions["root"])(bad, q, guess, slot)


def test_a_root_is_reused_only_within_its_take_never_after_the_slots_wrap(interval):
    """A slot holds its last root and starts Newton from it for the same constants and guess: within one take (one
    NLP solve's) that is the point. Once the slots wrap around, the same slot number in a new take starts from the
    guess, as a never-used slot does, so a run's iterates never depend on an earlier run's (which they did when
    the slot was its number alone)."""
    _, _, _, functions, z, q, guess, _ = interval
    moved = z + 1e-4 * np.cos(np.arange(z.size))

    def root(slot: int, point: np.ndarray) -> np.ndarray:
        return np.array(functions["root"](point, q, guess, float(slot))).ravel()

    first = take_slots(1)
    root(first, z)
    within = root(first, moved)  # Newton from the root the slot holds
    tag = take_slots(1)
    while tag % MAX_SLOTS != first % MAX_SLOTS:  # the slots wrap around to the same number
        tag = take_slots(1)
    again = root(tag, moved)
    fresh = root(take_slots(1), moved)
    np.testing.assert_array_equal(again, fresh)
    assert not np.array_equal(within, fresh)  # the start matters: a reused root would show
    np.testing.assert_allclose(within, fresh, atol=1e-9)
