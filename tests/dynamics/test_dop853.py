"""The compiled DOP853 integrator: against an exact solution, against CVODES at rtol 1e-11 and scipy's DOP853,
exact continuation, events, thread safety, and what happens without a C compiler."""
from concurrent.futures import ThreadPoolExecutor

import casadi as ca
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from dynamics import ccache, dop853
from dynamics import simulate as simulate_module
from dynamics.drive import FeedbackLaw, SpeedTable, drum_speed_from_engine_rpm
from dynamics.errors import SimulationError, ValidationError
from dynamics.model import DEFAULT_VARIANT, N_STATE, PAPER_VARIANT, ModelVariant, model_for
from dynamics.parameters import DEFAULT
from dynamics.simulate import Simulator, Tolerances

REFERENCE = Tolerances(rtol=1e-11, atol=1e-13, method="adams")
EVENT_TIME_S = 1e-5  # the accuracy asked of the default tolerances: end time, and tension as a fraction of its peak
TENSION_OF_PEAK = 1e-4


def _speed(rpm):
    return drum_speed_from_engine_rpm(rpm, DEFAULT)


def _compare(drive, variant, **run):
    fast = Simulator(DEFAULT, variant).run(drive, **run)
    reference = Simulator(DEFAULT, variant, tolerances=REFERENCE).run(drive, **run)
    assert fast.ended_by == reference.ended_by
    n = min(fast.t_s.size, reference.t_s.size) - 1  # the grid up to the last row before the end
    np.testing.assert_allclose(fast.t_s[:n], reference.t_s[:n], atol=1e-9)
    assert abs(fast.t_s[-1] - reference.t_s[-1]) < EVENT_TIME_S
    peak = reference.tension_N.max()
    assert np.max(np.abs(fast.tension_N[:n] - reference.tension_N[:n])) < TENSION_OF_PEAK * peak
    return fast, reference


def test_the_default_is_the_compiled_integrator():
    assert Tolerances().method == "auto"
    assert Simulator(DEFAULT).method == "dop853"
    assert Simulator(DEFAULT, tolerances=Tolerances(jit=True)).method == "adams"  # jit is CVODES' option


@pytest.mark.parametrize("variant, rpm", [(PAPER_VARIANT, 1400.0), (DEFAULT_VARIANT, 1800.0)])
def test_agrees_with_cvodes_at_rtol_1e_11(variant, rpm):
    fast, _ = _compare(SpeedTable.constant(_speed(rpm)), variant)
    assert fast.reached_end


@pytest.mark.slow
@pytest.mark.parametrize("rpm", [900.0, 1400.0, 2200.0])
@pytest.mark.parametrize("variant", [PAPER_VARIANT, DEFAULT_VARIANT, ModelVariant("consistent", unilateral=False),
                                     ModelVariant("paper", unilateral=True)])
def test_agrees_with_cvodes_for_every_variant_and_speed(variant, rpm):
    _compare(SpeedTable.constant(_speed(rpm)), variant)


def test_a_table_with_breakpoints_off_the_grid():
    """Restarts at every breakpoint; the speed follows the table exactly; the grid is CVODES' grid."""
    w = _speed(1600.0)
    table = SpeedTable(np.array([0.0, 2.005, 9.0, 20.5, 31.0]), np.array([0.0, w, w, 0.6 * w, 0.6 * w]))
    fast, reference = _compare(table, DEFAULT_VARIANT, t_max_s=45.0, events=())
    np.testing.assert_allclose(fast.drum_speed_rad_s, np.interp(fast.t_s, table.t_s, table.drum_speed_rad_s),
                               atol=1e-9)
    np.testing.assert_array_equal(fast.drum_acceleration_rad_s2, reference.drum_acceleration_rad_s2)
    assert fast.t_s.size == reference.t_s.size and 2.005 in fast.t_s


def test_a_feedback_law_agrees_with_cvodes():
    law = FeedbackLaw(lambda t, x: 0.5 if t < 2.0 else 0.0, initial_speed_rad_s=0.0, sample_time_s=0.05)
    fast, _ = _compare(law, ModelVariant(unilateral=False))
    assert fast.drum_speed_rad_s[-1] == pytest.approx(1.0, abs=1e-9)


def test_a_long_run_continues_exactly_in_a_second_block(monkeypatch):
    sim = Simulator(DEFAULT, PAPER_VARIANT)
    drive = SpeedTable.constant(_speed(1400.0))
    whole = sim.run(drive)
    monkeypatch.setattr(dop853, "FIRST_BLOCK_ROWS", 1234)
    split = sim.run(drive)
    np.testing.assert_array_equal(split.states, whole.states)
    np.testing.assert_array_equal(split.tension_N, whole.tension_N)


def test_threads_give_the_results_of_one():
    sim = Simulator(DEFAULT)
    drives = [SpeedTable.constant(_speed(rpm)) for rpm in (1200.0, 1500.0, 1800.0, 2100.0)]
    alone = [sim.run(d).tension_N for d in drives]
    with ThreadPoolExecutor(2) as pool:
        together = list(pool.map(lambda d: sim.run(d).tension_N, drives))
    for a, b in zip(alone, together):
        np.testing.assert_array_equal(a, b)


# --- the driver on a system with a known solution -------------------------------------------------------

OMEGA = np.array([1.0, 3.0, 10.0, 30.0, 0.0])  # rad/s: four oscillators and a free mass driven by u


@pytest.fixture(scope="module")
def oscillators():
    """x = (q, v), q_i'' = -ω_i² q_i (+ u for the last): exact solutions; outputs are (q_0, x.x)."""
    x, u, p = ca.SX.sym("x", N_STATE), ca.SX.sym("u"), ca.SX.sym("p", 1)
    q, v = x[:5], x[5:]
    accel = ca.vertcat(*[-(w ** 2) * q[i] for i, w in enumerate(OMEGA[:4])], u)
    rhs = ca.Function("osc_rhs", [x, u, p], [ca.vertcat(v, accel)])
    outputs = ca.Function("osc_outputs", [x, u, p], [ca.vertcat(q[0], ca.dot(x, x))])
    events = ca.Function("osc_events", [x, p], [q[1] ** 2 - p[0]])  # not affine: |q_1| falls to sqrt(p)
    lib = dop853._load(ccache.casadi_library("test_oscillators", [rhs, outputs, events]))
    model = dop853.CompiledModel(dop853._function(lib, "osc_rhs", 3), dop853._function(lib, "osc_outputs", 3), 2)
    return model, dop853._function(lib, "osc_events", 2)


def _exact(t):
    """The oscillators from q = (1, 1, 0.5, 0.1), at rest; the free mass at rest at 0 (u = 0): rows at times t."""
    t = np.atleast_1d(t)[:, None]
    q0 = np.array([1.0, 1.0, 0.5, 0.1])
    zeros = np.zeros_like(t)
    return np.hstack([q0 * np.cos(OMEGA[:4] * t), zeros, -q0 * OMEGA[:4] * np.sin(OMEGA[:4] * t), zeros])


def test_dense_output_and_a_piecewise_input_are_exact(oscillators):
    model, _ = oscillators
    integrator = dop853.Integrator(model, np.array([0.0]), 1e-10, 1e-12, (np.zeros((0, N_STATE)), np.zeros(0)),
                                   None, 0)
    edges = np.array([0.0, 1.234, 5.0])
    path = dop853.follow_table(integrator, _exact(0.0)[0], edges, np.array([0.0, 0.0]), 0.01)
    assert path.t_s[-1] == 5.0 and path.event == -1
    np.testing.assert_allclose(path.states, _exact(path.t_s), atol=2e-8)
    np.testing.assert_allclose(path.outputs[1], np.sum(path.states ** 2, axis=1), rtol=1e-14)
    # a free mass under u = 2 then -1: quadratic on each piece, which an 8th-order method integrates exactly
    path = dop853.follow_table(integrator, _exact(0.0)[0], edges, np.array([2.0, -1.0]), 0.01)
    t = path.t_s
    q = np.where(t <= 1.234, t ** 2, 1.234 ** 2 + 2 * 1.234 * (t - 1.234) - 0.5 * (t - 1.234) ** 2)
    np.testing.assert_allclose(path.states[:, 4], q, atol=1e-12)
    np.testing.assert_array_equal(path.drum_acceleration_rad_s2, np.where(t <= 1.234, 2.0, -1.0))


def test_events_are_located_on_the_dense_output(oscillators):
    """An affine event q_0 = 0.5 (first at arccos(0.5)) and a compiled one q_1² = 0.25 (first at arccos(0.5)/3):
    the earlier ends the run, to 1e-9 s, as the last row."""
    model, events = oscillators
    c = np.zeros((1, N_STATE))
    c[0, 0] = 1.0
    integrator = dop853.Integrator(model, np.array([0.25]), 1e-9, 1e-11, (c, np.array([-0.5])), None, 0)
    path = dop853.follow_table(integrator, _exact(0.0)[0], np.array([0.0, 10.0]), np.array([0.0]), 0.01)
    assert path.event == 0 and path.t_s[-1] == pytest.approx(np.arccos(0.5), abs=1e-9)
    assert np.all(path.states[:-1, 0] > 0.5) and path.states[-1, 0] == pytest.approx(0.5, abs=1e-9)
    both = dop853.Integrator(model, np.array([0.25]), 1e-9, 1e-11, (c, np.array([-0.5])), events, 1)
    path = dop853.follow_table(both, _exact(0.0)[0], np.array([0.0, 10.0]), np.array([0.0]), 0.01)
    assert path.event == 1 and path.t_s[-1] == pytest.approx(np.arccos(0.5) / 3.0, abs=1e-9)


def test_steps_are_close_to_scipys_dop853_on_the_model():
    """The same tableau and error norm: accepted steps within 10 % of scipy's (the step-size filter differs,
    bench/README.md), the states agree to the tolerance."""
    sim = Simulator(DEFAULT, PAPER_VARIANT)
    m = model_for(PAPER_VARIANT)
    f = ca.Function("f", [m.x_sym, m.p_sym], [ca.substitute(m.xdot_expr, m.u_sym, 0.0)])
    p = sim.start.parameter_vector
    x0 = sim.start.state.copy()
    x0[9] = _speed(1400.0)
    integrator = dop853.Integrator(sim._compiled, p, 1e-6, 1e-8, (np.zeros((0, N_STATE)), np.zeros(0)), None, 0)
    rows = dop853.Rows(2, integrator.n_outputs)
    result = integrator.integrate(0.0, x0, np.array([20.0]), np.array([0.0]), np.array([0.0]), rows)
    scipy = solve_ivp(lambda t, x: np.array(f(x, p)).ravel(), (0.0, 20.0), x0, method="DOP853", rtol=1e-6, atol=1e-8)
    assert result.steps == pytest.approx(scipy.t.size - 1, rel=0.1)
    np.testing.assert_allclose(integrator.x_end, scipy.y[:, -1], rtol=1e-4, atol=1e-6)


def test_bad_tolerances_are_named():
    with pytest.raises(ValidationError, match="method: must be one of"):
        Tolerances(method="rk45")
    with pytest.raises(ValidationError, match="jit: only for the CVODES methods"):
        Tolerances(method="dop853", jit=True)


# --- without a C compiler ---------------------------------------------------------------------------------

def _clear_caches():
    for cached in (ccache.find_compiler, dop853.driver, dop853.compiled_model, dop853.compiled_events,
                   simulate_module._dop853_available, simulate_module._kernels):
        cached.cache_clear()


@pytest.fixture
def no_compiler(monkeypatch, tmp_path):
    """No compiler on PATH, an empty cache folder; the process's caches cleared before and after."""
    monkeypatch.setenv("PATH", str(tmp_path / "bin"))
    monkeypatch.delenv("CC", raising=False)
    monkeypatch.setenv(ccache.CACHE_ENV, str(tmp_path / "cache"))
    _clear_caches()
    yield tmp_path / "cache"
    _clear_caches()


def test_without_a_compiler_the_simulator_runs_cvodes_adams_as_before(no_compiler, recwarn):
    drive = SpeedTable.constant(_speed(1400.0))
    fallback = Simulator(DEFAULT, PAPER_VARIANT)
    assert fallback.method == "adams" and not recwarn.list  # silently: nothing is wrong
    adams = Simulator(DEFAULT, PAPER_VARIANT, tolerances=Tolerances(method="adams")).run(drive)
    result = fallback.run(drive)
    np.testing.assert_array_equal(result.states, adams.states)
    np.testing.assert_array_equal(result.tension_N, adams.tension_N)
    with pytest.raises(SimulationError, match="needs a C compiler"):
        Simulator(DEFAULT, tolerances=Tolerances(method="dop853"))
    with pytest.raises(SimulationError, match="needs a C compiler"):
        Simulator(DEFAULT, tolerances=Tolerances(jit=True))


def test_a_cached_library_needs_no_compiler(monkeypatch, tmp_path):
    monkeypatch.setenv(ccache.CACHE_ENV, str(tmp_path))
    _clear_caches()
    try:
        compiled = Simulator(DEFAULT, PAPER_VARIANT).run(SpeedTable.constant(_speed(1400.0)))
        monkeypatch.setenv("PATH", str(tmp_path / "bin"))
        monkeypatch.delenv("CC", raising=False)
        _clear_caches()
        sim = Simulator(DEFAULT, PAPER_VARIANT)
        assert sim.method == "dop853"
        np.testing.assert_array_equal(sim.run(SpeedTable.constant(_speed(1400.0))).states, compiled.states)
    finally:
        _clear_caches()
