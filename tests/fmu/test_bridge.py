"""tmm3m_bridge.fmu against the project's simulator: FMPy's validation, the paper's constant-speed lowering, a ramp,
a steady wind and the lagged drives (lowering time within 1e-6 relative, peak tension within 1e-5), the static start
against dynamics.equilibrium, the outputs against the instruments' signals, the FMU state's round trip, bad values."""
import numpy as np
import pytest

from controllers.actuators import ENGINE, HYDRAULIC
from controllers.instruments import signal_function
from dynamics import DEFAULT, Simulator
from dynamics.drive import FeedbackLaw, SpeedTable, drum_speed_from_engine_rpm
from dynamics.equilibrium import start_state
from dynamics.model import DEFAULT_VARIANT, STATE_INDEX, STATE_NAMES, model_for

fmpy = pytest.importorskip("fmpy")
from fmpy import extract, read_model_description, simulate_fmu  # noqa: E402
from fmpy.fmi2 import FMU2Slave  # noqa: E402
from fmpy.validation import validate_fmu  # noqa: E402

PAPER_RPM = 1400.0
TIME_RTOL = 1e-6  # the acceptance: the lowering time within 1e-6 relative
PEAK_RTOL = 1e-5  # and the peak tension within 1e-5


def _run(fmu, stop_s, dt_s=0.01, start_values=None, signals=None):
    return simulate_fmu(str(fmu), stop_time=stop_s, output_interval=dt_s, start_values=start_values or {},
                        input=signals, set_input_derivatives=signals is not None,
                        output=["span_angle_rad", "cable_tension_N", "span_horizontal_time_s", "span_horizontal"])


def _assert_same_lowering(result, trajectory):
    t_end = trajectory.lowering_time_s
    assert result["span_horizontal"][-1], "the FMU's span never reached its end"
    t_fmu = float(result["span_horizontal_time_s"][-1])
    assert abs(t_fmu - t_end) <= TIME_RTOL * t_end, (t_fmu, t_end)
    # the span angle crosses 0 where the FMU says it does (its output, not only its event)
    crossing = np.flatnonzero(result["span_angle_rad"] <= 0.0)[0]
    assert result["time"][crossing - 1] < t_fmu <= result["time"][crossing]
    lowering = result["time"] <= t_end
    peak_fmu, peak = result["cable_tension_N"][lowering].max(), trajectory.tension_N.max()
    assert abs(peak_fmu - peak) <= PEAK_RTOL * peak, (peak_fmu, peak)


def test_fmpy_validates_the_fmu(bridge_fmu):
    assert validate_fmu(str(bridge_fmu)) == []


@pytest.mark.parametrize("start_values", [{}, {"drive_kind": 1, "engine_rpm_command": PAPER_RPM},
                                          {"drum_speed_command_rad_s": float(drum_speed_from_engine_rpm(PAPER_RPM,
                                                                                                        DEFAULT))}])
def test_the_paper_lowering_at_1400_rpm(bridge_fmu, start_values):
    trajectory = Simulator(DEFAULT).run(SpeedTable.constant(drum_speed_from_engine_rpm(PAPER_RPM, DEFAULT)))
    _assert_same_lowering(_run(bridge_fmu, 75.0, start_values=start_values), trajectory)


@pytest.fixture
def input_derivatives(monkeypatch):
    """FMPy 0.3.32's simulate_fmu(set_input_derivatives=True) keeps the derivatives in a buffer of 9 entries and fails
    unless the FMU has 9 continuous inputs (fmpy/simulation.py, Input.__init__): one of the inputs' own size."""
    from fmpy import simulation

    original = simulation.Input.__init__

    def init(self, *args, **kwargs):
        original(self, *args, **kwargs)
        self.continuous = [info._replace(derivatives=(type(info.values)._type_ * len(info.vrs))())
                           for info in getattr(self, "continuous", [])]

    monkeypatch.setattr(simulation.Input, "__init__", init)


@pytest.mark.parametrize("dt_s", [0.001, 1.0])
def test_the_lowering_time_does_not_depend_on_the_communication_step(bridge_fmu, dt_s):
    trajectory = Simulator(DEFAULT).run(SpeedTable.constant(drum_speed_from_engine_rpm(PAPER_RPM, DEFAULT)))
    t_fmu = float(_run(bridge_fmu, 70.0, dt_s)["span_horizontal_time_s"][-1])
    assert abs(t_fmu - trajectory.lowering_time_s) <= TIME_RTOL * trajectory.lowering_time_s


def test_a_start_ramp_given_with_its_derivative(bridge_fmu, input_derivatives):
    top = float(drum_speed_from_engine_rpm(PAPER_RPM, DEFAULT))
    trajectory = Simulator(DEFAULT).run(SpeedTable(np.array([0.0, 5.0]), np.array([0.0, top])))
    # the kinks as FMPy's time events (a repeated time): it sets the derivative of the segment that follows
    signals = np.array([(-1.0, 0.0), (0.0, 0.0), (0.0, 0.0), (5.0, top), (5.0, top), (100.0, top)],
                       dtype=[("time", float), ("drum_speed_command_rad_s", float)])
    _assert_same_lowering(_run(bridge_fmu, 75.0, signals=signals), trajectory)


@pytest.mark.parametrize("wind_m_s", [8.0, -12.0])
def test_a_steady_wind(bridge_fmu, wind_m_s):
    bridge = DEFAULT.replace(wind_speed_m_s=wind_m_s)
    trajectory = Simulator(bridge).run(SpeedTable.constant(drum_speed_from_engine_rpm(PAPER_RPM, bridge)))
    _assert_same_lowering(_run(bridge_fmu, 80.0, start_values={"wind_speed_m_s": wind_m_s}), trajectory)


@pytest.mark.parametrize("kind, actuator, command", [(2, ENGINE, PAPER_RPM),
                                                     (3, HYDRAULIC, float(drum_speed_from_engine_rpm(PAPER_RPM,
                                                                                                     DEFAULT)))])
def test_the_lagged_drives_are_the_closed_loops(bridge_fmu, kind, actuator, command):
    tick = 0.005
    speed = STATE_INDEX["drum_speed_rad_s"]
    law = FeedbackLaw(lambda t, x: actuator.plant_rad_s2(command, x[speed], DEFAULT.transmission_ratio, tick),
                      initial_speed_rad_s=0.0, sample_time_s=tick)
    trajectory = Simulator(DEFAULT).run(law)
    name = "engine_rpm_command" if actuator.engine_path else "drum_speed_command_rad_s"
    _assert_same_lowering(_run(bridge_fmu, 75.0, tick, {"drive_kind": kind, name: command}), trajectory)


def test_the_start_is_the_static_equilibrium_of_the_parameters(bridge_fmu):
    bridge = DEFAULT.replace(k_c=0.7 * DEFAULT.k_c, m_b=1.1 * DEFAULT.m_b, slope_rad=0.05, wind_speed_m_s=5.0,
                             tyre_ground_compliance_m_N=1.5e-7)
    start = start_state(model_for(DEFAULT_VARIANT), bridge)
    names = ["q_m", "y_m", "phi_rad", "prestretch_m"]
    changed = {k: getattr(bridge, k) for k in ("k_c", "m_b", "slope_rad", "wind_speed_m_s",
                                                "tyre_ground_compliance_m_N")}
    result = simulate_fmu(str(bridge_fmu), stop_time=0.01, output_interval=0.01, start_values=changed, output=names)
    expected = [*start.state[:3], start.prestretch_m]
    assert np.allclose([result[n][0] for n in names], expected, rtol=1e-11, atol=1e-14)


def _open(fmu, messages=None):
    folder = extract(str(fmu))
    description = read_model_description(folder)
    instance = FMU2Slave(guid=description.guid, unzipDirectory=folder, modelIdentifier="tmm3m_bridge",
                         instanceName="bridge")
    callbacks = None
    if messages is not None:
        from fmpy.fmi2 import fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, fmi2CallbackAllocateMemoryTYPE, \
            fmi2CallbackFreeMemoryTYPE, calloc, free
        callbacks = fmi2CallbackFunctions()
        callbacks.logger = fmi2CallbackLoggerTYPE(lambda env, name, status, category, text:
                                                  messages.append(text.decode()))
        callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
    instance.instantiate(callbacks=callbacks)
    instance.keep = callbacks  # the callbacks must outlive the instance
    return instance, {v.name: v.valueReference for v in description.modelVariables}


def test_the_outputs_are_the_instruments_true_signals(bridge_fmu):
    bridge = DEFAULT.replace(slope_rad=0.04, wind_speed_m_s=6.0, end_centroid_angle_rad=0.01)
    fmu, vr = _open(bridge_fmu)
    fmu.setReal([vr[n] for n in ("slope_rad", "wind_speed_m_s", "end_centroid_angle_rad")],
                [bridge.slope_rad, bridge.wind_speed_m_s, bridge.end_centroid_angle_rad])
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    for k in range(300):
        fmu.doStep(k * 0.01, 0.01)
    x = np.array(fmu.getReal([vr[n] for n in STATE_NAMES]))
    start = start_state(model_for(DEFAULT_VARIANT), bridge)
    truth = signal_function(DEFAULT_VARIANT, ("centroid_angle_rad", "chassis_pitch_rad", "tension_N", "drum_angle_rad",
                                              "drum_speed_rad_s", "engine_rpm", "omega_rad", "wind_speed_m_s"), False)
    truth = truth(x, start.parameter_vector)
    names = ["centroid_angle_rad", "chassis_pitch_rad", "cable_tension_N", "drum_angle_rad", "drum_speed_rad_s",
             "engine_rpm", "span_hinge_angle_rad", "span_wind_m_s"]
    assert np.allclose(fmu.getReal([vr[n] for n in names]), truth, rtol=1e-12, atol=1e-12)
    span_angle = fmu.getReal([vr["span_angle_rad"]])[0]
    assert span_angle == pytest.approx(truth[0] - bridge.end_centroid_angle_rad, rel=1e-12)
    fmu.terminate()
    fmu.freeInstance()


def _advance(fmu, vr, t0, n, dt=0.01):
    rows = []
    for k in range(n):
        fmu.doStep(t0 + k * dt, dt)
        rows.append(fmu.getReal([vr["cable_tension_N"], vr["span_angle_rad"], vr["q_rate_m_s"]]))
    return np.array(rows)


def test_the_fmu_state_round_trips(bridge_fmu):
    fmu, vr = _open(bridge_fmu)
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    _advance(fmu, vr, 0.0, 500)
    state = fmu.getFMUstate()
    serialized = fmu.serializeFMUstate(state)
    first = _advance(fmu, vr, 5.0, 300)
    fmu.setFMUstate(state)
    assert np.array_equal(_advance(fmu, vr, 5.0, 300), first)
    fmu.setFMUstate(fmu.deSerializeFMUstate(serialized))
    assert np.array_equal(_advance(fmu, vr, 5.0, 300), first)
    fmu.freeFMUstate(state)
    fmu.terminate()
    fmu.freeInstance()


def test_a_bad_value_is_refused_naming_it_its_unit_and_range(bridge_fmu):
    messages = []
    fmu, vr = _open(bridge_fmu, messages)
    with pytest.raises(Exception):
        fmu.setReal([vr["k_c"]], [-1.0])
    assert messages[-1].startswith(DEFAULT.describe("k_c") + ": got -1")  # "k_c [N/m], allowed (0.0, inf)"
    with pytest.raises(Exception):
        fmu.setReal([vr["wind_speed_m_s"]], [45.0])
    assert messages[-1].startswith(DEFAULT.describe("wind_speed_m_s") + ": got 45")
    with pytest.raises(Exception):
        fmu.setInteger([vr["drive_kind"]], [7])
    assert messages[-1].startswith("drive_kind [-], allowed [0, 3]: got 7")
    fmu.setReal([vr["omega0_rad"]], [2.0])  # in its own range, but past the cable's dead centre with gamma6
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    with pytest.raises(Exception):
        fmu.exitInitializationMode()
    assert "omega0_rad + gamma6 [rad], allowed < pi" in messages[-1]
    fmu.freeInstance()


def _initialised(fmu):
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()


def test_a_failed_step_is_an_error_with_the_integrators_message_and_reset_starts_again(bridge_fmu):
    messages = []
    fmu, vr = _open(bridge_fmu, messages)
    _initialised(fmu)
    first = _advance(fmu, vr, 0.0, 100)
    # a command in its range (any finite speed) that the model cannot follow: its right-hand side overflows
    fmu.setReal([vr["drum_speed_command_rad_s"]], [1e300])
    with pytest.raises(Exception, match="fmi2DoStep failed"):
        fmu.doStep(1.0, 0.01)
    assert messages[-1].startswith("the integrator failed: DOP853 stopped at t = "), messages[-1]
    with pytest.raises(Exception):  # the instance is failed: no step until a reset
        fmu.doStep(1.0, 0.01)
    fmu.reset()
    _initialised(fmu)
    assert np.array_equal(_advance(fmu, vr, 0.0, 100), first)
    fmu.terminate()
    fmu.freeInstance()


def test_the_initial_unknowns_follow_the_values_set_in_the_initialisation_mode(bridge_fmu):
    fmu, vr = _open(bridge_fmu)
    names = ["prestretch_m", "q_m", "span_angle_rad", "cable_tension_N"]
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    designed = fmu.getReal([vr[n] for n in names])  # as an importer initialising a loop asks for them
    fmu.setReal([vr["k_c"]], [0.7 * DEFAULT.k_c])
    softer = fmu.getReal([vr[n] for n in names])
    fmu.exitInitializationMode()
    assert fmu.getReal([vr[n] for n in names]) == softer
    for bridge, values in ((DEFAULT, designed), (DEFAULT.replace(k_c=0.7 * DEFAULT.k_c), softer)):
        start = start_state(model_for(DEFAULT_VARIANT), bridge)
        assert np.allclose(values[:2], [start.prestretch_m, start.state[0]], rtol=1e-11, atol=1e-14)
    fmu.terminate()
    fmu.freeInstance()


def test_the_limit_flags_are_the_tension_against_its_limits(bridge_fmu):
    # paid out at three times the paper's speed the cable goes slack; the peaks pass a lowered limit
    speed = 3.0 * float(drum_speed_from_engine_rpm(PAPER_RPM, DEFAULT))
    result = simulate_fmu(str(bridge_fmu), stop_time=3.0, output_interval=0.01,
                          start_values={"drum_speed_command_rad_s": speed, "tension_max_N": 1.2e5},
                          output=["cable_tension_N", "tension_linear_N", "cable_slack", "cable_over_tension"])
    slack, over = result["tension_linear_N"] < 0.0, result["cable_tension_N"] > 1.2e5
    assert slack.any() and over.any() and not (slack & over).any()
    assert np.array_equal(result["cable_slack"], slack) and np.array_equal(result["cable_over_tension"], over)
