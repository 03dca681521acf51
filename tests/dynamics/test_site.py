"""The site in the model (slope, soft ground, wind) against hand balances, closed forms and the power balance."""
import math

import casadi as ca
import numpy as np
import pytest

from scipy.integrate import simpson

from dynamics import (DEFAULT, PAPER_VARIANT, ConstantRpm, ModelVariant, Simulator, Tolerances, model_for,
                      parameter_vector)
from dynamics import SimulationError, Turbulence, ValidationError, turbulent_wind
from dynamics.model import PARAMETER_NAMES
from dynamics.aerodynamics import WIND_SMOOTHING_M_S, span_wind_force, wind_direction
from dynamics.ground import GROUNDS, footing_compliance_m_N
from dynamics.model import STATE_INDEX, energies, ground_supports, symbolic_parameters

BILATERAL = ModelVariant("consistent", unilateral=False)
SOFT = dict(tyre_ground_compliance_m_N=GROUNDS["soft"].tyre_compliance_m_N,
            outrigger_ground_compliance_m_N=GROUNDS["soft"].outrigger_compliance_m_N)


def _hand_lever_arm(p, omega):
    beta = omega + p.gamma6
    return p.l4 * p.l6 * math.sin(beta) / math.sqrt(p.l4**2 + p.l6**2 + 2 * p.l4 * p.l6 * math.cos(beta))


def _hand_wind_load_per_metre(p, theta):
    """The load across a span at rest: uniform, ½ ρ c_f b U (|U|), U = −v sin(θ + α) the wind across it."""
    across = -p.wind_speed_m_s * math.sin(theta + p.slope_rad)
    magnitude = math.sqrt(across**2 + WIND_SMOOTHING_M_S**2) - WIND_SMOOTHING_M_S
    return 0.5 * p.air_density_kg_m3 * p.span_force_coefficient * p.span_width_m * across * magnitude


def _start(params, variant=BILATERAL):
    sim = Simulator(params, variant)
    x = sim.start.state
    outputs = sim.model.output_expressions(x, 0.0, sim.start.parameter_vector)
    return sim, x, {name: float(value) for name, value in outputs.items()}


@pytest.mark.parametrize("changes", [{"slope_rad": 0.1}, {"slope_rad": -0.15}, {"wind_speed_m_s": 12.0},
                                     {"wind_speed_m_s": -18.0, "slope_rad": 0.05}, SOFT])
def test_static_start_balances_by_hand(changes):
    """Moments about the hinge: T h = m_b g l5 cos(θ + α) + wind moment; forces along the chassis normal:
    tyres + outriggers = M g cos α − the wind's normal component."""
    p = DEFAULT.replace(**changes)
    _, x, out = _start(p)
    theta = out["centroid_angle_rad"]
    L = p.span_length_m
    load = _hand_wind_load_per_metre(p, theta)
    wind_moment = load * L**2 / 2  # on the span angle: the load is along the span's normal, lever arm s
    assert out["span_wind_moment_Nm"] == pytest.approx(wind_moment, rel=1e-12, abs=1e-9)
    gravity_moment = p.m_b * p.gravity_m_s2 * p.l5 * math.cos(theta + p.slope_rad)
    lever = _hand_lever_arm(p, x[STATE_INDEX["omega_rad"]])
    assert out["tension_N"] * lever == pytest.approx(gravity_moment - wind_moment, rel=1e-9)
    assert out["static_tension_N"] == pytest.approx(out["tension_N"], rel=1e-9)  # what holds the span at rest
    total_mass = p.m1 + p.m2 + p.m3 + p.m_b
    wind_normal = load * L * math.cos(theta)  # z component of the plate's normal (−sin θ, cos θ)
    supports = out["front_tyre_force_N"] + out["outrigger_force_N"]
    assert supports == pytest.approx(total_mass * p.gravity_m_s2 * math.cos(p.slope_rad) - wind_normal, rel=1e-9)


def test_the_windless_level_rigid_site_is_the_papers_model():
    """Every site term is exactly zero at the defaults: the lowering is the same number to the last bit."""
    p_vec, p = symbolic_parameters()
    supports = ground_supports(p)
    numbers = ca.Function("s", [p_vec], [supports.k_ft, supports.b_ft, supports.k_ro, supports.b_ro])(
        parameter_vector(DEFAULT))
    assert [float(v) for v in numbers] == [DEFAULT.k_ft, DEFAULT.b_ft, DEFAULT.k_ro, DEFAULT.b_ro]
    trajectory = Simulator(DEFAULT, PAPER_VARIANT).run(ConstantRpm(1400.0)(DEFAULT))
    assert not np.any(trajectory["span_wind_moment_Nm"]) and not np.any(trajectory["wind_power_W"])
    assert trajectory.lowering_time_s == pytest.approx(66.857, abs=1e-3)  # the figure the paper's survey gives


def _power_terms(variant=BILATERAL):
    """Symbolic dE/dt along the motion and P_drive + P_wind − P_dissipated, as functions of (x, u, p)."""
    m = model_for(variant)
    en, p = m.energies, m.parameters
    x, u = m.x_sym, m.u_sym
    energy = m.energy_function()(x, m.p_sym)
    rate = ca.mtimes(ca.jacobian(energy, x), m.xdot_expr)
    out = m.output_expressions(x, u, m.p_sym)
    stretch_rate = ca.dot(ca.gradient(en.cable_stretch, en.coords), en.rates)
    dissipated = 2 * en.dissipation_without_cable + p.b_c * stretch_rate**2
    balance = (out["drum_torque_Nm"] * x[STATE_INDEX["drum_speed_rad_s"]] + out["wind_power_W"]
               - m._to_state(dissipated))
    return ca.Function("power", [x, u, m.p_sym], [rate, balance])


def test_power_balance_holds_at_any_state_with_wind_slope_and_soft_ground():
    """d(T + Π)/dt = P_drive + P_wind − P_dissipated, an identity of the equations of motion."""
    power = _power_terms()
    rng = np.random.default_rng(4)
    params = DEFAULT.replace(wind_speed_m_s=17.0, slope_rad=-0.08, **SOFT)
    sim = Simulator(params, BILATERAL)
    for _ in range(20):
        x = sim.start.state + rng.normal(size=10) * np.array([1e-3, 1e-3, 1e-3, 0.2, 0.05, 0.05, 0.02, 0.05, 1, 0.3])
        rate, balance = (float(v) for v in power(x, rng.normal(), sim.start.parameter_vector))
        assert abs(balance) > 1.0  # real power flows, not zeros
        assert rate == pytest.approx(balance, rel=1e-9, abs=1e-9 * abs(balance))


def test_power_balance_integrates_along_a_windy_lowering():
    """ΔE over a lowering in a 15 m/s tail wind equals ∫ (P_drive + P_wind − P_diss) dt to 1e-6 of the energy
    exchanged (Simpson's rule on a 1 ms grid of a tight run)."""
    params = DEFAULT.replace(wind_speed_m_s=15.0, slope_rad=0.03)
    sim = Simulator(params, BILATERAL, tolerances=Tolerances(rtol=1e-11, atol=1e-12, output_dt_s=1e-3))
    trajectory = sim.run(ConstantRpm(1400.0)(params), t_max_s=8.0, events=())
    power = _power_terms()
    xs, u = trajectory.states.T, trajectory.drum_acceleration_rad_s2
    rate, balance = (np.array(v).ravel() for v in power.map(xs.shape[1])(xs, u[None, :], sim.start.parameter_vector))
    energy = np.array(sim.model.energy_function()(xs, sim.start.parameter_vector)).ravel()
    exchanged = simpson(np.abs(balance), x=trajectory.t_s)
    assert exchanged > 1e4
    assert abs(energy[-1] - energy[0] - simpson(balance, x=trajectory.t_s)) < 1e-6 * exchanged


def _frequencies_hz(params):
    """Undamped natural frequencies [Hz] of the free coordinates about the start, drum held: eig(K, M), sorted."""
    m = model_for(BILATERAL)
    sim = Simulator(params, BILATERAL)
    coords = sim.model.energies.coords
    stiffness = -ca.jacobian(m.static_force(coords, m.p_sym), coords)[:, :4]
    x = sim.start.state
    q = np.r_[x[:4], x[8]]
    K = np.array(ca.Function("K", [coords, m.p_sym], [stiffness])(q, sim.start.parameter_vector))
    M = np.array(ca.Function("M", [coords, m.p_sym], [m.terms.mass_matrix[:4, :4]])(q, sim.start.parameter_vector))
    return np.sort(np.sqrt(np.linalg.eigvals(np.linalg.solve(M, K)).real)) / (2 * np.pi)


@pytest.mark.parametrize("ground", ["firm", "soft"])
def test_soft_ground_lowers_the_axle_and_outrigger_frequencies_as_series_stiffness_predicts(ground):
    """Each 1-DOF estimate moved by the series stiffness (the axle between tyre and suspension, f ∝ sqrt(k_ft + k_fs);
    the chassis on its outriggers, f ∝ sqrt(k_ro)) lands within 4 % of a distinct mode of the soft-ground model
    (coupling with the neighbouring modes makes up the rest; on soft clay the two modes swap order)."""
    p = DEFAULT
    c_t, c_o = GROUNDS[ground].tyre_compliance_m_N, GROUNDS[ground].outrigger_compliance_m_N
    f_rigid = _frequencies_hz(p)
    f_soft = _frequencies_hz(p.replace(tyre_ground_compliance_m_N=c_t, outrigger_ground_compliance_m_N=c_o))
    k_ft, k_ro = p.k_ft / (1 + p.k_ft * c_t), p.k_ro / (1 + p.k_ro * c_o)
    axle = f_rigid[np.argmin(np.abs(f_rigid - math.sqrt((p.k_ft + p.k_fs) / p.m1) / (2 * math.pi)))]
    predicted = [axle * math.sqrt((k_ft + p.k_fs) / (p.k_ft + p.k_fs)), f_rigid[-1] * math.sqrt(k_ro / p.k_ro)]
    nearest = [int(np.argmin(np.abs(f_soft - f))) for f in predicted]
    assert len(set(nearest)) == 2
    for f, i in zip(predicted, nearest):
        assert f_soft[i] == pytest.approx(f, rel=0.04)
    assert np.all(f_soft <= f_rigid * (1 + 1e-9))


def test_closed_form_wind_load_equals_quadrature_of_the_point_loads():
    """At a swinging state, the closed form against Gauss-Legendre quadrature of each point's virtual work,
    J(s)ᵀ n c (U|U| − 2|U| ṙ_n(s)), with J(s) = ∂r(s)/∂Q of r(s) = F + s (cos θ, sin θ)."""
    p_vec, p = symbolic_parameters()
    en = energies(p, "consistent")
    theta = en.centroid_angle
    along, normal = ca.vertcat(ca.cos(theta), ca.sin(theta)), ca.vertcat(-ca.sin(theta), ca.cos(theta))
    across = p.wind_speed_m_s * ca.dot(wind_direction(p), normal)
    magnitude = ca.sqrt(across**2 + WIND_SMOOTHING_M_S**2) - WIND_SMOOTHING_M_S
    c = 0.5 * p.air_density_kg_m3 * p.span_force_coefficient * p.span_width_m
    nodes, weights = np.polynomial.legendre.leggauss(6)
    quadrature = 0
    for node, weight in zip(nodes, weights):
        s = 0.5 * p.span_length_m * (node + 1)
        J = ca.jacobian(en.hinge + s * along, en.coords)
        load = c * (across * magnitude - 2 * magnitude * ca.dot(normal, ca.mtimes(J, en.rates)))
        quadrature += 0.5 * p.span_length_m * weight * ca.mtimes(J.T, normal) * load
    closed = span_wind_force(p, en.coords, en.rates, en.hinge, theta, p.wind_speed_m_s)
    f = ca.Function("f", [en.coords, en.rates, p_vec], [closed, quadrature])
    for wind in (-9.0, 14.0):
        a, b = (np.array(v).ravel() for v in f([0.001, -0.002, 0.003, 1.0, 0.0], [0.05, -0.1, 0.08, -0.3, 2.0],
                                              parameter_vector(DEFAULT.replace(wind_speed_m_s=wind, slope_rad=0.1))))
        assert np.abs(a).max() > 1e3
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12 * np.abs(b).max())


def test_footing_compliance_by_hand():
    """(1 − ν²) / (2 E a) for a 0.49 m² pad on E = 15 MPa, ν = 0.4: a = sqrt(0.49 / π) = 0.395 m."""
    assert footing_compliance_m_N(15e6, 0.4, 0.49) == pytest.approx(0.84 / (2 * 15e6 * math.sqrt(0.49 / math.pi)))
    assert GROUNDS["rigid"].outrigger_compliance_m_N == 0.0
    with pytest.raises(ValidationError, match=r"poisson_ratio \[-\]"):
        footing_compliance_m_N(15e6, 0.7, 0.49)


def test_the_paper_site_specialisation_gives_the_general_models_numbers(monkeypatch):
    """On the paper's site the compiled model folds the site terms away; the general one gives the same bits."""
    from dynamics import dop853
    drive = ConstantRpm(1400.0)(DEFAULT)
    special = Simulator(DEFAULT)
    if special.method != "dop853":
        pytest.skip("no C compiler: the specialisation is of the compiled model")
    assert special._compiled is dop853.compiled_model(special.variant, True)
    general = Simulator(DEFAULT)
    monkeypatch.setattr(general, "_compiled", dop853.compiled_model(general.variant, False))
    a, b = special.run(drive), general.run(drive)
    np.testing.assert_array_equal(a.states, b.states)
    np.testing.assert_array_equal(a.tension_N, b.tension_N)
    windy = Simulator(DEFAULT.replace(wind_speed_m_s=3.0))
    assert windy._compiled is dop853.compiled_model(windy.variant, False)


def _gusts(mean_m_s, duration_s, dt_s, seed):
    return turbulent_wind(mean_m_s, Turbulence(), duration_s, seed=seed, dt_s=dt_s)


def test_a_gusty_run_matches_a_second_integrator_run_interval_by_interval():
    """The wind held at each interval's mean: CVODES on the model's ODE, restarted on every interval with the
    parameter vector's wind set to that mean (the bridge's pre-stretch unchanged), reaches the same state."""
    params = DEFAULT.replace(wind_speed_m_s=-6.0)
    sim = Simulator(params, tolerances=Tolerances(rtol=1e-10, atol=1e-12))
    if sim.method != "dop853":
        pytest.skip("a wind series needs the compiled integrator")
    wind = _gusts(-6.0, 4.0, 0.5, seed=5)
    gusty = sim.run(ConstantRpm(1400.0)(params), 4.0, events=(), wind=wind)  # constant drum speed: u = 0
    m = sim.model
    x, p = gusty.states[0], sim.start.parameter_vector.copy()
    for a, b in zip(wind.t_s[:-1], wind.t_s[1:]):
        p[PARAMETER_NAMES.index("wind_speed_m_s")] = 0.5 * float(wind(a) + wind(b))
        step = ca.integrator("reference", "cvodes", {"x": m.x_sym, "p": m.p_sym, "ode": ca.substitute(
            m.xdot_expr, m.u_sym, 0.0)}, 0.0, float(b - a), {"abstol": 1e-12, "reltol": 1e-11})
        x = np.array(step(x0=x, p=p)["xf"]).ravel()
    assert np.ptp(wind.speed_m_s) > 1.0  # a wind that changes
    np.testing.assert_allclose(gusty.states[-1], x, rtol=1e-6, atol=1e-8)


def test_power_balance_integrates_along_a_gusty_lowering():
    """ΔE over 6 s of a lowering in turbulence equals Σ ∫ (P_drive + P_wind − P_diss) dt over the wind's intervals
    (each at its own wind, Simpson's rule on a 1 ms grid) to 1e-6 of the energy exchanged."""
    params = DEFAULT.replace(wind_speed_m_s=10.0)
    sim = Simulator(params, BILATERAL, tolerances=Tolerances(rtol=1e-11, atol=1e-12, output_dt_s=1e-3))
    if sim.method != "dop853":
        pytest.skip("a wind series needs the compiled integrator")
    wind = _gusts(10.0, 6.0, 0.05, seed=2)
    trajectory = sim.run(ConstantRpm(1400.0)(params), t_max_s=6.0, events=(), wind=wind)
    power = _power_terms()
    xs, u, t = trajectory.states.T, trajectory.drum_acceleration_rad_s2, trajectory.t_s
    p = sim.start.parameter_vector.copy()
    index = PARAMETER_NAMES.index("wind_speed_m_s")
    integral, exchanged = 0.0, 0.0
    for a, b in zip(wind.t_s[:-1], wind.t_s[1:]):
        rows = (t >= a - 1e-9) & (t <= b + 1e-9)
        p[index] = 0.5 * float(wind(a) + wind(b))
        balance = np.array(power.map(int(rows.sum()))(xs[:, rows], u[None, rows], p)[1]).ravel()
        integral += simpson(balance, x=t[rows])
        exchanged += simpson(np.abs(balance), x=t[rows])
    energy = np.array(sim.model.energy_function()(xs[:, [0, -1]], p)).ravel()
    assert exchanged > 1e4
    assert abs(energy[1] - energy[0] - integral) < 1e-6 * exchanged


def test_a_wind_series_is_refused_where_it_cannot_run():
    with pytest.raises(ValidationError, match="wind: a dynamics.WindSeries"):
        Simulator(DEFAULT).run(ConstantRpm(1400.0)(DEFAULT), wind=3.0)
    with pytest.raises(SimulationError, match="needs the compiled DOP853"):
        Simulator(DEFAULT, tolerances=Tolerances(method="adams")).run(ConstantRpm(1400.0)(DEFAULT),
                                                                       wind=_gusts(0.0, 10.0, 0.1, seed=1))
