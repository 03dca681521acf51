"""The wind inputs against EN 1991-1-4's closed forms, their own spectrum, and IEC 61400-1's gust shape."""
import math

import numpy as np
import pytest
from scipy import integrate, signal

from dynamics import DEFAULT, Simulator, WindError
from dynamics.drive import SpeedTable
from dynamics.wind import (RECORD_S, WIND_SPEED_LIMIT_M_S, Turbulence, WindSeries, discrete_gust, spectral_density,
                           steady_wind, turbulent_wind, window_mean_std_m_s)


def test_terrain_values_are_the_standards_by_hand():
    """Category II (z0 = 0.05 m) at 5 m: I = 1 / ln(100); L = 300 (5/200)^(0.67 + 0.05 ln 0.05)."""
    t = Turbulence.for_terrain(5.0, 0.05)
    assert t.intensity == pytest.approx(1 / math.log(100.0), rel=1e-12)
    assert t.length_scale_m == pytest.approx(300 * 0.025 ** (0.67 + 0.05 * math.log(0.05)), rel=1e-12)
    defaults = Turbulence()  # the documented defaults are these values, rounded
    assert defaults.intensity == pytest.approx(t.intensity, rel=2e-3)
    assert defaults.length_scale_m == pytest.approx(t.length_scale_m, abs=0.05)
    # below category III's z_min of 5 m, the values at z_min
    assert Turbulence.for_terrain(1.0, 0.3) == Turbulence.for_terrain(5.0, 0.3)


@pytest.mark.parametrize("speed", [5.0, -12.0, 25.0])
def test_spectrum_integrates_to_the_variance(speed):
    t = Turbulence(intensity=0.18, length_scale_m=60.0)
    tau = t.length_scale_m / abs(speed)
    # substitute n = s / tau to integrate the heavy tail
    area, _ = integrate.quad(lambda s: spectral_density(np.array([s / tau]), speed, t)[0] / tau, 0, np.inf, limit=200)
    assert area == pytest.approx((t.intensity * speed) ** 2, rel=1e-6)


def test_record_variance_is_exactly_the_sampled_spectrum_and_the_seed_fixes_it():
    t = Turbulence()
    record = turbulent_wind(10.0, t, 600.0, seed=7, dt_s=0.05, record_s=600.0)
    n = 12000
    k = np.arange(1, (n - 1) // 2 + 1)
    want = np.sum(spectral_density(k / 600.0, 10.0, t)) / 600.0
    gusts = record.speed_m_s - 10.0  # the whole record, one period of every component
    assert record.t_s.size == n and np.mean(gusts) == pytest.approx(0.0, abs=1e-12)
    assert np.mean(gusts ** 2) == pytest.approx(want, rel=1e-10)
    assert 0.95 < math.sqrt(want) / (t.intensity * 10.0) < 1.0  # what 10 minutes leave out of σ
    again = turbulent_wind(10.0, t, 600.0, seed=7)
    np.testing.assert_array_equal(record.speed_m_s, again.speed_m_s)
    assert not np.allclose(turbulent_wind(10.0, t, 600.0, seed=8).speed_m_s, record.speed_m_s)


@pytest.mark.parametrize("window_s", [10.0, 300.0])
def test_a_windows_mean_scatters_over_records_as_the_closed_form_says(window_s):
    """400 records' 1-Hz means over the window (an anemometer's): the standard deviation's sampling error is
    1 / √800 ≈ 3.5 %; allow 12 %."""
    t, speed = Turbulence(), -4.0
    means = [turbulent_wind(speed, t, window_s, seed=seed).speed_m_s[::20][:int(window_s)].mean() - speed
             for seed in range(400)]
    assert np.std(means) == pytest.approx(window_mean_std_m_s(speed, t, window_s), rel=0.12)


def test_a_windows_mean_error_runs_from_the_records_variance_to_nothing_over_the_whole_record():
    t = Turbulence()
    k = np.arange(1, (12000 - 1) // 2 + 1)
    variance = np.sum(spectral_density(k / RECORD_S, 4.0, t)) / RECORD_S
    assert window_mean_std_m_s(4.0, t, 1e-6) == pytest.approx(math.sqrt(variance), rel=1e-9)
    assert window_mean_std_m_s(-4.0, t, RECORD_S) == pytest.approx(0.0, abs=1e-12)
    assert window_mean_std_m_s(4.0, t, 60.0) < window_mean_std_m_s(4.0, t, 10.0)
    with pytest.raises(WindError, match=r"window_s \[s\], allowed \(0, record_s = 600\]"):
        window_mean_std_m_s(4.0, t, 601.0)


def test_welch_spectrum_of_many_records_matches_the_target():
    """Averaged over 20 seeds (≈ 400 Welch segments) the estimate's sampling error is ~ 5 %; allow 12 %."""
    t, speed, dt = Turbulence(), -10.0, 0.05
    estimates = []
    for seed in range(20):
        record = turbulent_wind(speed, t, 600.0, seed=seed, dt_s=dt)
        f, pxx = signal.welch(record.speed_m_s - speed, fs=1 / dt, nperseg=2048)
        estimates.append(pxx)
    mean = np.mean(estimates, axis=0)
    for low, high in ((0.02, 0.05), (0.05, 0.2), (0.2, 1.0), (1.0, 4.0)):
        band = (f >= low) & (f < high)
        ratio = np.sum(mean[band]) / np.sum(spectral_density(f[band], speed, t))
        assert ratio == pytest.approx(1.0, abs=0.12), (low, high)


def test_discrete_gust_has_the_iec_shape_in_the_mean_winds_direction():
    gust = discrete_gust(8.0, 5.0, start_s=2.0, duration_s=10.0, dt_s=0.01)
    assert gust(0.0) == 8.0 and gust(2.0) == pytest.approx(8.0) and gust(12.0) == pytest.approx(8.0)
    assert gust(7.0) == pytest.approx(8.0 + 0.74 * 5.0, rel=1e-12)  # τ = 1/2: sin(3π/2) (1 - cos π) = -2
    assert gust.speed_m_s.max() == pytest.approx(8.0 + 0.74 * 5.0, rel=1e-9)
    head = discrete_gust(-8.0, 5.0, start_s=2.0, duration_s=10.0, dt_s=0.01)
    np.testing.assert_allclose(head.speed_m_s, -gust.speed_m_s, rtol=0, atol=1e-12)


def test_bad_wind_inputs_name_the_quantity():
    with pytest.raises(WindError, match=r"intensity \[-\], allowed \(0.0, 1.0\]"):
        Turbulence(intensity=0.0)  # a gust spectrum with no energy
    with pytest.raises(WindError, match=r"length_scale_m \[m\]"):
        Turbulence(length_scale_m=-5.0)
    with pytest.raises(WindError, match=r"mean_speed_m_s \[m/s\], allowed \[-40, 40\]"):
        turbulent_wind(45.0, Turbulence(), 60.0, seed=1)
    with pytest.raises(WindError, match=r"duration_s \[s\]"):
        turbulent_wind(10.0, Turbulence(), 700.0, seed=1)
    with pytest.raises(WindError, match="the series reaches"):
        WindSeries(np.array([0.0, 1.0]), np.array([0.0, WIND_SPEED_LIMIT_M_S + 1]))
    with pytest.raises(WindError, match="roughness_length_m"):
        Turbulence.for_terrain(5.0, 3.0)
    assert steady_wind(-12.0)(30.0) == -12.0


def test_a_wind_sample_a_rounding_error_off_a_table_edge_is_no_sliver_of_a_step():
    """Found by the gust check: a series shifted by `after` puts samples ~1e-15 s off the table's breakpoints;
    the run must go through (the sample taken on the edge), and give the unshifted series' result."""
    table = SpeedTable(np.array([0.0, 3.6, 20.0]), np.array([0.0, 1.2, 1.2]))
    t = np.arange(0.0, 90.0, 0.05)
    shifted = WindSeries(t, -5.0 + np.sin(t)).after(30.0)
    assert np.any(np.abs(shifted.t_s - 3.6) < 1e-13) and not np.any(shifted.t_s == 3.6)
    sim = Simulator(DEFAULT.replace(wind_speed_m_s=-5.0))
    a = sim.run(table, t_max_s=10.0, events=(), wind=shifted)
    b = sim.run(table, t_max_s=10.0, events=(), wind=WindSeries(np.round(shifted.t_s, 9), shifted.speed_m_s))
    np.testing.assert_allclose(a.tension_N, b.tension_N, rtol=1e-9)


def _speed_loop(t, x):
    """A feedback law: drum speed to 1.2 rad/s by a proportional loop on the drum speed (state index 9)."""
    return 2.0 * (1.2 - x[9])


def test_a_feedback_law_takes_a_wind_series_as_a_table_does():
    """A steady series is the parameters' steady wind (to the integrator's tolerance); a gust changes the run
    exactly as it changes a table's, for the same drum motion (the law closes on the drum speed only)."""
    from dynamics.drive import FeedbackLaw
    windy = DEFAULT.replace(wind_speed_m_s=-6.0)
    sim = Simulator(windy)
    law = FeedbackLaw(_speed_loop, 0.0, 0.01)
    steady = sim.run(law, t_max_s=8.0, events=())
    series = sim.run(law, t_max_s=8.0, events=(), wind=WindSeries(np.array([0.0, 50.0]), np.array([-6.0, -6.0])))
    np.testing.assert_allclose(series.tension_N, steady.tension_N, rtol=1e-8)
    gust = discrete_gust(-6.0, 4.0, 1.0)
    gusty = sim.run(law, t_max_s=8.0, events=(), wind=gust)
    assert np.max(np.abs(gusty.tension_N - steady.tension_N)) > 1e3  # the gust does act
    # the same drum motion as a table gets the same span response in the same gust
    table = SpeedTable(gusty.t_s, gusty.drum_speed_rad_s)
    as_table = sim.run(table, t_max_s=8.0, events=(), wind=gust)
    np.testing.assert_allclose(as_table.tension_N, gusty.tension_N, rtol=2e-3)


@pytest.mark.parametrize("make, words", [
    (lambda: turbulent_wind(5.0, Turbulence(), 60.0, seed=1, dt_s=0.02, record_s=86400.0),
     ["(record_s) / dt_s", "86400 s / 0.02 s is 4,320,000 samples", "MAX_WIND_SAMPLES = 2,000,000",
      "at dt_s = 0.02 s, record_s ≤ 40000 s fits", "needs dt_s ≥ 0.0432 s"]),
    (lambda: discrete_gust(5.0, 3.0, 2e5),
     ["(start_s + duration_s) / dt_s", "4,000,211 samples", "start_s + duration_s ≤ 100000 s fits"]),
])
def test_a_wind_series_too_large_for_memory_is_refused_before_it_is_made(make, words):
    """Sizes inside each argument's range whose series would not fit (a day at 0.1 ms would take tens of GB):
    refused with what would fit. These are small enough that code without the check returns a series."""
    with pytest.raises(WindError) as info:
        make()
    assert all(w in str(info.value) for w in words), str(info.value)


def test_a_day_long_record_at_the_default_spacing_is_within_the_bound():
    assert turbulent_wind(5.0, Turbulence(), 60.0, seed=1, record_s=86400.0).t_s.size == 1201


@pytest.mark.parametrize("seed", [-1, 1.5, True, "1"])
def test_a_bad_seed_is_a_wind_error_naming_it(seed):
    with pytest.raises(WindError, match=r"seed \[-\], allowed a whole number ≥ 0 .*: got"):
        turbulent_wind(5.0, Turbulence(), 60.0, seed=seed)


def test_numpy_scalars_in_range_are_taken_as_numbers():
    t = Turbulence()
    as_numpy = turbulent_wind(np.int64(5), t, np.int64(60), seed=np.int64(1), dt_s=np.float32(0.05),
                              record_s=np.int64(600))
    as_python = turbulent_wind(5.0, t, 60.0, seed=1, dt_s=float(np.float32(0.05)), record_s=600.0)
    np.testing.assert_array_equal(as_numpy.speed_m_s, as_python.speed_m_s)
    gust = discrete_gust(np.float32(5.0), np.int64(3), np.int64(10), duration_s=np.int64(8), dt_s=np.float32(0.05))
    assert gust.t_s.size == discrete_gust(5.0, 3.0, 10.0, duration_s=8.0, dt_s=float(np.float32(0.05))).t_s.size
    assert Turbulence.for_terrain(np.int64(5), np.float32(0.05)) == Turbulence.for_terrain(5.0, float(np.float32(0.05)))
