"""The anemometer's log before the start: the interlock's wind mean is its readings and the window's, its past is
the gust record's, and the 300-s mean refuses the starts over the head-wind limit that a 10-s mean lets through as
often as the closed form of its sampling error says."""
import math
from dataclasses import replace

import numpy as np
import pytest
from scipy.stats import binom, norm

from controllers import SENSORS, AngleSchedule, AutomationDrive, DesignError, ENGINE, Prestart
from controllers.loop import log_wind, run_prestart
from controllers.safety import (INTERLOCK_TURBULENCE, PRESTART_WINDOW_S, READING_INSTRUMENTS, WIND_LOG_S, SafetyLayer,
                                measurement_uncertainty, wind_mean_uncertainty_m_s)
from dynamics.parameters import DEFAULT
from dynamics.simulate import Simulator
from dynamics.wind import RECORD_S, steady_wind, turbulent_wind, window_mean_std_m_s
from robustness.closed_loop import CLOSED_LOOP_RANGE
from robustness.envelope import site_parameters
from robustness.site_class import GUST_SPIN_UP_S

ANEMOMETER = SENSORS["anemometer"]


def _held_in(plant: Simulator, mean_m_s: float, seed: int) -> Prestart:
    """The bridge at its static start through the held phase, in a gust record's wind (the wind rules read only
    the anemometer, so the held motion is left out)."""
    record = turbulent_wind(mean_m_s, INTERLOCK_TURBULENCE, RECORD_S, seed=seed)
    t = np.linspace(-GUST_SPIN_UP_S, 0.0, 601)
    states = np.tile(plant.start.state, (t.size, 1))
    return Prestart(t, states, record(t + GUST_SPIN_UP_S), record, GUST_SPIN_UP_S, RECORD_S)


@pytest.fixture(scope="module")
def config(nominal_optimum):
    drive = AutomationDrive(Simulator(DEFAULT), AngleSchedule.from_solution(nominal_optimum[1]), ENGINE,
                            operating_range=CLOSED_LOOP_RANGE)
    return drive.safety()


def test_the_uncertainty_adds_the_windows_sampling_error_at_the_strongest_limit():
    sampling = window_mean_std_m_s(CLOSED_LOOP_RANGE.head_wind_max_m_s, INTERLOCK_TURBULENCE, WIND_LOG_S)
    by_hand = math.hypot(measurement_uncertainty(ANEMOMETER, WIND_LOG_S), 2.0 * sampling)
    assert wind_mean_uncertainty_m_s(ANEMOMETER, WIND_LOG_S, CLOSED_LOOP_RANGE) == pytest.approx(by_hand, rel=1e-12)
    assert 0.45 < by_hand < 0.55  # docs/rare_failures.md's 0.50 m/s
    unbounded = replace(CLOSED_LOOP_RANGE, head_wind_max_m_s=math.inf, tail_wind_max_m_s=math.inf)
    assert wind_mean_uncertainty_m_s(ANEMOMETER, WIND_LOG_S, unbounded) == measurement_uncertainty(ANEMOMETER,
                                                                                                 WIND_LOG_S)


def test_the_past_before_the_held_run_is_the_records_end():
    plant = Simulator(site_parameters(DEFAULT, -4.0, 0.0, "rigid"))
    prestart = _held_in(plant, -4.0, 11)
    record = prestart.record
    t = np.array([-WIND_LOG_S, -GUST_SPIN_UP_S - 1.0, -GUST_SPIN_UP_S, -PRESTART_WINDOW_S, 0.0])
    want = [record(RECORD_S - WIND_LOG_S + GUST_SPIN_UP_S), record(RECORD_S - 1.0), record(0.0),
            record(GUST_SPIN_UP_S - PRESTART_WINDOW_S), record(GUST_SPIN_UP_S)]
    np.testing.assert_allclose(prestart.past_wind_m_s(t), want, rtol=0, atol=1e-12)


def test_the_interlocks_wind_mean_is_the_logs_readings_and_the_windows(config):
    plant = Simulator(site_parameters(DEFAULT, -3.0, 0.0, "rigid"))
    prestart = _held_in(plant, -3.0, 5)
    logged = log_wind(plant, SENSORS, 3, prestart)
    dt = ANEMOMETER.sample_time_s
    assert logged.size == round((WIND_LOG_S - PRESTART_WINDOW_S) / dt)  # every sample before the window
    truth = prestart.past_wind_m_s(-WIND_LOG_S + dt * np.arange(logged.size))
    error = logged - truth  # each reading is its instant's wind, its noise and its rounding
    assert abs(np.mean(error)) < 4 * 0.1 / math.sqrt(logged.size)
    assert np.std(error) == pytest.approx(math.hypot(ANEMOMETER.noise_std, ANEMOMETER.resolution / math.sqrt(12)),
                                          rel=0.2)
    layer = SafetyLayer(config)
    ticks = run_prestart(layer, plant, SENSORS, 3, (), prestart)
    layer.step(0.0, np.zeros(24), 0.0)
    at = 3 * list(READING_INSTRUMENTS).index("wind")  # the anemometer's value, then its valid and fresh flags
    window = [v[at] for _, v in ticks if v[at + 1] > 0.5 and v[at + 2] > 0.5]
    assert len(window) >= PRESTART_WINDOW_S / dt - 2
    want = (np.sum(logged) + np.sum(window)) / (logged.size + len(window))
    assert layer.decision.measured["wind_m_s"] == pytest.approx(want, rel=1e-12)
    with pytest.raises(DesignError, match="before the layer's first step"):
        layer.log_wind(logged)
    with pytest.raises(DesignError, match=r"log_s \[s\], allowed \[0, 300\]"):
        log_wind(plant, SENSORS, 3, prestart, 400.0)


def test_a_record_shorter_or_longer_than_its_period_is_refused():
    plant = Simulator(DEFAULT)
    held = _held_in(plant, -3.0, 5)
    for record in (held.record.after(300.0), steady_wind(-3.0),
                   turbulent_wind(-3.0, INTERLOCK_TURBULENCE, RECORD_S, seed=5, record_s=2 * RECORD_S)):
        with pytest.raises(DesignError, match=r"period_s \[s\]: the period of a record that covers it once"):
            replace(held, record=record)


def _starts(config, mean_m_s: float, log_s: float, draws: int) -> int:
    plant = Simulator(site_parameters(DEFAULT, mean_m_s, 2.0, "rigid"))  # inside the slopes
    started = 0
    for seed in range(draws):
        layer = SafetyLayer(config)
        run_prestart(layer, plant, SENSORS, seed, (), _held_in(plant, mean_m_s, 1000 + seed), log_s=log_s)
        layer.step(0.0, np.zeros(24), 0.0)
        assert set(layer.decision.reasons) <= {"head_wind"}
        started += not layer.decision.refused
    return started


def _closed_form(mean_m_s: float, window_s: float, uncertainty_m_s: float) -> float:
    """P(start): the window's mean of a Gaussian scatter (the gusts' sampling error, the noise averaged, the
    rounding) under the limit less the uncertainty (the simulated anemometer has no systematic error)."""
    n = window_s / ANEMOMETER.sample_time_s
    sigma = math.sqrt(window_mean_std_m_s(mean_m_s, INTERLOCK_TURBULENCE, window_s) ** 2
                      + ANEMOMETER.noise_std ** 2 / n + ANEMOMETER.resolution ** 2 / 12 / n)
    return float(norm.cdf((CLOSED_LOOP_RANGE.head_wind_max_m_s - uncertainty_m_s - abs(mean_m_s)) / sigma))


@pytest.mark.slow
@pytest.mark.parametrize("mean_m_s", [-4.5, -3.0], ids=["over-the-limit", "under-it"])
def test_the_logs_mean_decides_the_head_wind_as_its_closed_form_and_the_10_s_mean_as_its_own(config, mean_m_s):
    draws = 60
    ten_s = replace(config, wind_uncertainty_m_s=measurement_uncertainty(ANEMOMETER, PRESTART_WINDOW_S))
    for rule, log_s, window_s in ((config, WIND_LOG_S, WIND_LOG_S), (ten_s, 0.0, PRESTART_WINDOW_S)):
        p = _closed_form(mean_m_s, window_s, rule.wind_uncertainty_m_s)
        low, high = binom.interval(0.999, draws, p)
        assert low <= _starts(rule, mean_m_s, log_s, draws) <= high, (rule.wind_uncertainty_m_s, p)
    assert _closed_form(-4.5, WIND_LOG_S, config.wind_uncertainty_m_s) < 1e-3 < 0.05 < _closed_form(
        -4.5, PRESTART_WINDOW_S, ten_s.wind_uncertainty_m_s)
