"""Block-assembled derivatives against CasADi's own AD of the whole NLP, and the primal-dual warm start."""
import casadi as ca
import numpy as np
import pytest

from dynamics import DEFAULT
from dynamics import compiled as compiled_code
from ocp import MinimumTimeLowering, RadauTranscription, graded_fractions
from ocp import collocation
from ocp.blocks import Block, BlockNlp


def _whole_graph_derivatives(nlp: BlockNlp, w: ca.MX, p: ca.MX) -> tuple[ca.Function, ca.Function]:
    """CasADi's AD of the assembled f and g: the reference the blocks must reproduce."""
    lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", nlp.g.shape[0])
    jac = ca.Function("ref_jac", [w, p], [ca.jacobian(nlp.g, w)])
    lagrangian = lam_f * nlp.f + ca.dot(lam_g, nlp.g)
    hess = ca.Function("ref_hess", [w, p, lam_f, lam_g], [ca.triu(ca.hessian(lagrangian, w)[0])])
    return jac, hess


def _assert_same_derivatives(nlp: BlockNlp, w: ca.MX, p: ca.MX, w0: np.ndarray, p0: np.ndarray, seed: int) -> None:
    rng = np.random.default_rng(seed)
    lam_f, lam_g = 0.7, rng.normal(size=nlp.g.shape[0])
    ref_jac, ref_hess = _whole_graph_derivatives(nlp, w, p)
    jac = np.array(ca.densify(nlp.jac_g(w0, p0)[1]))
    hess = np.array(ca.densify(nlp.hess_lag(w0, p0, lam_f, lam_g)))
    want_jac, want_hess = np.array(ca.densify(ref_jac(w0, p0))), np.array(ca.densify(ref_hess(w0, p0, lam_f, lam_g)))
    assert np.abs(want_jac).max() > 0 and np.abs(want_hess).max() > 0
    np.testing.assert_allclose(jac, want_jac, rtol=1e-9, atol=1e-9 * np.abs(want_jac).max())
    np.testing.assert_allclose(hess, want_hess, rtol=1e-9, atol=1e-9 * np.abs(want_hess).max())
    gradient = np.array(nlp.grad_f(w0, p0)[1]).ravel()
    np.testing.assert_allclose(gradient, np.array(ca.Function("g", [w, p], [ca.gradient(nlp.f, w)])(w0, p0)).ravel(),
                               rtol=1e-12, atol=1e-12)


def test_toy_chain_with_a_shared_variable_matches_whole_graph_ad():
    """Copies that share a variable (like T in every interval) get their Hessian entries summed."""
    n = 6
    w, p = ca.MX.sym("w", n + 1), ca.MX.sym("p", 2)
    z, a = ca.SX.sym("z", 3), ca.SX.sym("a", 2)
    link = ca.Function("link", [z, a], [ca.vertcat(z[0] * ca.sin(z[1]) - a[0] * z[2] ** 2, ca.exp(z[0] * z[2]))])
    cost = ca.Function("cost", [z[:2]], [(z[0] - 1) ** 2 * z[1] ** 2])
    shared = np.zeros((n - 1, 1), int)
    pairs = 1 + np.column_stack([np.arange(n - 1), np.arange(1, n)])
    blocks = [Block(link, np.hstack([shared, pairs]), (p,), np.arange(2 * (n - 1)).reshape(n - 1, 2)[::-1]),
              Block(cost, pairs)]
    nlp = BlockNlp(w, p, blocks)
    _assert_same_derivatives(nlp, w, p, np.linspace(0.3, 1.1, n + 1), np.array([0.4, -2.0]), seed=1)


@pytest.mark.skipif(not compiled_code.available(), reason="no C compiler: the derivatives run interpreted")
def test_compiled_block_derivatives_match_whole_graph_ad():
    """The same toy chain with its blocks' Jacobian and Hessian as generated C."""
    n = 5
    w, p = ca.MX.sym("w", n + 1), ca.MX.sym("p", 2)
    z, a = ca.SX.sym("z", 3), ca.SX.sym("a", 2)
    link = ca.Function("link", [z, a], [ca.vertcat(z[0] * ca.cos(z[1]) + a[1] * z[2] ** 3, ca.exp(z[0] - z[2]))])
    pairs = 1 + np.column_stack([np.arange(n - 1), np.arange(1, n)])
    cost = ca.Function("cost", [z[:2]], [z[0] ** 2 * ca.sin(z[1])])
    rows = np.arange(2 * (n - 1)).reshape(n - 1, 2)
    blocks = [Block(link, np.hstack([np.zeros((n - 1, 1), int), pairs]), (p,), rows),
              Block(cost, pairs)]
    nlp = BlockNlp(w, p, blocks, compiled=True, name="test_blocks")
    assert {"link_jac", "link_hess"} <= {f.name() for f in nlp.hess_lag.find_functions() + nlp.jac_g.find_functions()
                                         if f.class_name() == "External"}
    w0, p0 = np.linspace(0.2, 0.9, n + 1), np.array([0.3, 1.5])
    _assert_same_derivatives(nlp, w, p, w0, p0, seed=4)
    # the objective and constraints evaluated by the generated blocks: CasADi's expressions' values
    assert {"link", "cost"} <= {f.name() for f in nlp.evaluation.find_functions() if f.class_name() == "External"}
    f, g = nlp.evaluation(w0, p0)
    want_f, want_g = ca.Function("want", [w, p], [nlp.f, nlp.g])(w0, p0)
    assert float(f) == pytest.approx(float(want_f), rel=1e-13)
    np.testing.assert_allclose(np.array(g).ravel(), np.array(want_g).ravel(), rtol=1e-13, atol=1e-15)


def test_rows_must_tile_the_constraints():
    w = ca.MX.sym("w", 2)
    z = ca.SX.sym("z")
    square = ca.Function("square", [z], [z ** 2])
    with pytest.raises(ValueError, match="each exactly once"):
        BlockNlp(w, ca.MX.sym("p"), [Block(square, np.array([[0], [1]]), (), np.array([[0], [0]]))])


def test_lowering_transcription_derivatives_match_whole_graph_ad():
    """The lowering's NLP on a 12-interval mesh, at a perturbed trapezoid guess."""
    problem_def = MinimumTimeLowering(DEFAULT)
    problem = problem_def.problem()
    transcription = RadauTranscription(problem, graded_fractions(12))
    guess = problem_def.guess(transcription, problem, "trapezoid")
    guess = guess * (1 + 0.01 * np.random.default_rng(2).normal(size=guess.size))
    nlp = transcription._blocks
    _assert_same_derivatives(nlp, transcription._nlp["x"], transcription._nlp["p"], guess,
                             transcription.data(problem).p, seed=3)


@pytest.fixture(scope="module")
def nominal():
    problem = MinimumTimeLowering(DEFAULT)
    return problem, problem.solve(refine=0)


def test_dual_warm_start_from_a_neighbour_finds_the_cold_optimum_in_fewer_iterations(nominal):
    problem, solution = nominal
    fractions = solution.collocation.fractions
    neighbour = problem.with_params(DEFAULT.replace(m_b=DEFAULT.m_b * 1.02))
    cold = neighbour.solve(refine=0, fractions=fractions)
    warm = neighbour.solve(warm_start=solution, refine=0, fractions=fractions)
    assert warm.collocation.warm_started and not cold.collocation.warm_started
    assert warm.iterations < cold.iterations / 2
    assert warm.collocation.final_time_s == pytest.approx(cold.collocation.final_time_s, rel=1e-6)
    assert warm.collocation.final_time_s != pytest.approx(solution.collocation.final_time_s, rel=1e-4)


def test_failed_warm_start_falls_back_to_a_cold_start(nominal, monkeypatch):
    problem, solution = nominal
    transcription = problem.transcription(solution.collocation.fractions)
    monkeypatch.setattr(transcription, "_solvers", {(False, None): transcription.solver})
    monkeypatch.setitem(collocation.WARM_START_OPTIONS, "max_iter", 0)  # the warm solve cannot converge
    neighbour = problem.with_params(DEFAULT.replace(m_b=DEFAULT.m_b * 1.02))
    warm = neighbour.solve(warm_start=solution, refine=0, fractions=solution.collocation.fractions)
    cold = neighbour.solve(refine=0, fractions=solution.collocation.fractions)
    assert warm.collocation.success and not warm.collocation.warm_started
    assert warm.collocation.final_time_s == cold.collocation.final_time_s  # the same cold solve


@pytest.mark.slow
def test_a_warm_start_from_a_distant_site_gives_up_early_and_starts_cold(nominal):
    """A neighbour whose start tension differs by 20 % (a 0.05 rad slope) is too far for a warm start: it stops
    at WARM_START_OPTIONS' iteration cap and the cold start finds the optimum. Slow (the cap's iterations are
    spent); the fall-back itself is tested by default above."""
    _, solution = nominal
    fractions = solution.collocation.fractions
    sloped = MinimumTimeLowering(DEFAULT.replace(slope_rad=0.05))
    warm = sloped.solve(warm_start=solution, refine=0, fractions=fractions)
    cold = sloped.solve(refine=0, fractions=fractions)
    assert warm.collocation.final_time_s == cold.collocation.final_time_s
    assert warm.iterations <= cold.iterations + collocation.WARM_START_OPTIONS["max_iter"]
