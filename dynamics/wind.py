"""Wind at the span as a time series: steady, turbulent (EN 1991-1-4 spectrum) or a discrete gust.

The along-wind speed is signed: positive blows from behind the vehicle (a tail wind, towards the gap
the span is lowered over), negative from the front (a head wind). Turbulence follows EN 1991-1-4:2005
Annex B (the normalised spectrum B.1, the length scale B.2) with the intensity of its eq. (4.7); a
record is synthesised by the spectral representation method (Shinozuka and Deodatis 1991, Appl. Mech.
Rev. 44(4)) from a seed. The discrete gust is the extreme operating gust shape of IEC 61400-1:2019
§6.3.3.2, the one standard that prescribes a gust time history.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, ClassVar

import numpy as np
from scipy.special import ndtr

from .errors import InputError, ValidationError, WindError
from .streams import check_noise_seed, is_stream, stream_normals
from .validated import Validated, document_quantities, is_number, quantity, time_series

__all__ = ["GUST_DURATION_S", "MAX_WIND_SAMPLES", "RECORD_S", "WIND_SPEED_LIMIT_M_S", "Turbulence", "WindSeries",
           "discrete_gust", "spectral_density", "steady_wind", "turbulent_wind", "window_mean_std_m_s"]

#: Largest |wind speed| a series may reach [m/s]: 40 m/s is beyond the storm state of every lifting-appliance
#: standard (EN 13001-2 out-of-service wind); the quasi-steady plate model is not meant for more.
WIND_SPEED_LIMIT_M_S = 40.0

#: Most samples a synthesised series may have: a day-long record (the largest record_s, 86400 s) at the default
#: 0.05 s spacing is 1.73 million; a few arrays of this many values take some tens of MB. A finer or longer series
#: is refused before anything is allocated (its FFT's arrays grow with it, to tens of GB).
MAX_WIND_SAMPLES = 2_000_000

#: Length of a synthesised turbulent record [s]: EN 1991-1-4's 10-minute averaging period of the mean wind. The
#: record repeats itself after it (its frequencies are multiples of 1 / RECORD_S).
RECORD_S = 600.0

#: EN 1991-1-4 Annex B.2: reference length scale L_t [m] at the reference height z_t [m].
_L_T_M, _Z_T_M = 300.0, 200.0

#: EN 1991-1-4 Table 4.1: roughness length z0 [m] and minimum height z_min [m] of terrain categories 0 to IV.
_CATEGORY_Z0_M = (0.003, 0.01, 0.05, 0.3, 1.0)
_CATEGORY_Z_MIN_M = (1.0, 1.0, 2.0, 5.0, 10.0)

#: IEC 61400-1:2019 §6.3.3.2: duration of the extreme operating gust [s].
GUST_DURATION_S = 10.5


@document_quantities
@dataclass(frozen=True)
class Turbulence(Validated):
    """The along-wind turbulence of a site: intensity and integral length scale (EN 1991-1-4).

    Use `Turbulence.for_terrain` for the standard's values at a height over a terrain roughness.
    """

    error: ClassVar[type[ValidationError]] = WindError
    toml_table: ClassVar[str] = "turbulence"
    kind: ClassVar[str] = "turbulence quantity"

    intensity: float = quantity("-", 0.0, 1.0, low_open=True, default=0.217,
                                doc="turbulence intensity σ_v / v_m; default EN 1991-1-4 eq. (4.7) at 5 m over "
                                    "terrain category II (z0 = 0.05 m): 1 / ln(5 / 0.05); 0 would be no gusts")
    length_scale_m: float = quantity("m", 0.0, 1000.0, low_open=True, default=44.0,
                                     doc="integral length scale L(z); default EN 1991-1-4 eq. (B.2) at 5 m, "
                                         "z0 = 0.05 m")

    @classmethod
    def for_terrain(cls, height_m: float, roughness_length_m: float) -> "Turbulence":
        """EN 1991-1-4's intensity (eq. 4.7, k_I = c_o = 1) and length scale (eq. B.2) at a height.

        Parameters
        ----------
        height_m : float
            Height above ground [m], in (0, 200]; a height below the standard's minimum height z_min
            (EN 1991-1-4 Table 4.1, interpolated in log z0 between its terrain categories) is taken at z_min.
        roughness_length_m : float
            Terrain roughness length z0 [m], in [0.003, 1.0] (EN 1991-1-4 Table 4.1: categories 0 to IV).

        Returns
        -------
        Turbulence
            The standard's values there.
        """
        height_m = _checked("height_m", "m", height_m, "(0, 200]", lambda v: 0 < v <= 200)
        roughness_length_m = _checked("roughness_length_m", "m", roughness_length_m, "[0.003, 1.0]",
                                      lambda v: 0.003 <= v <= 1.0)
        z_min = float(np.interp(math.log(roughness_length_m), np.log(_CATEGORY_Z0_M), _CATEGORY_Z_MIN_M))
        z = max(height_m, z_min)
        exponent = 0.67 + 0.05 * math.log(roughness_length_m)
        return cls(intensity=1.0 / math.log(z / roughness_length_m),
                   length_scale_m=_L_T_M * (z / _Z_T_M) ** exponent)


def spectral_density(frequency_hz: np.ndarray, mean_speed_m_s: float, turbulence: Turbulence) -> np.ndarray:
    """One-sided power spectral density S_v(n) [(m/s)²/Hz] of the along-wind speed, EN 1991-1-4 eq. (B.1).

    n S_v / σ² = 6.8 f_L / (1 + 10.2 f_L)^(5/3), f_L = n L / v_m; it integrates to σ² = (I v_m)².

    Parameters
    ----------
    frequency_hz : ndarray
        Frequencies n [Hz], ≥ 0.
    mean_speed_m_s : float
        Mean wind speed v_m [m/s]; its magnitude sets σ and f_L.
    turbulence : Turbulence
        Intensity and length scale.

    Returns
    -------
    ndarray
        S_v at each frequency.
    """
    v = abs(float(mean_speed_m_s))
    n = np.asarray(frequency_hz, dtype=float)
    if v == 0.0:
        return np.zeros_like(n)
    sigma2 = (turbulence.intensity * v) ** 2
    tau = turbulence.length_scale_m / v
    return sigma2 * 6.8 * tau / (1.0 + 10.2 * n * tau) ** (5.0 / 3.0)


@dataclass(frozen=True)
class WindSeries:
    """Along-wind speed at the span over time, linear between samples and held after the last.

    Parameters
    ----------
    t_s : ndarray
        Sample times [s], 1-D, starting at 0 and strictly increasing.
    speed_m_s : ndarray
        Signed wind speed [m/s] at each sample (+: from behind, a tail wind), |v| ≤ WIND_SPEED_LIMIT_M_S.

    Raises
    ------
    WindError
        If the arrays are malformed, not finite, or a speed exceeds WIND_SPEED_LIMIT_M_S.
    """

    t_s: np.ndarray
    speed_m_s: np.ndarray

    def __post_init__(self) -> None:
        t, v = time_series(self.t_s, self.speed_m_s, "speed_m_s", "m/s", WindError)
        peak = float(np.max(np.abs(v)))
        if peak > WIND_SPEED_LIMIT_M_S:
            raise WindError(f"speed_m_s [m/s], allowed [-{WIND_SPEED_LIMIT_M_S:g}, {WIND_SPEED_LIMIT_M_S:g}]: "
                            f"the series reaches {peak:.3g} m/s")
        object.__setattr__(self, "t_s", t)
        object.__setattr__(self, "speed_m_s", v)

    def __call__(self, t_s: np.ndarray | float) -> np.ndarray:
        """The wind speed [m/s] at times t_s [s] (linear between samples, held outside)."""
        return np.interp(t_s, self.t_s, self.speed_m_s)

    @property
    def duration_s(self) -> float:
        """Time of the last sample [s]."""
        return float(self.t_s[-1])

    def after(self, t0_s: float) -> "WindSeries":
        """The wind from t0_s on, as a series that starts at 0 (a run that begins at t0_s of this one).

        Parameters
        ----------
        t0_s : float
            The new origin [s], ≥ 0.

        Returns
        -------
        WindSeries
            v'(t) = v(t + t0_s).
        """
        if not 0.0 <= t0_s < math.inf:
            raise WindError(f"t0_s [s], allowed [0, inf): got {t0_s!r}")
        later = self.t_s > t0_s
        return WindSeries(np.concatenate([[0.0], self.t_s[later] - t0_s]),
                          np.concatenate([[float(self(t0_s))], self.speed_m_s[later]]))


def steady_wind(speed_m_s: float) -> WindSeries:
    """A constant wind [m/s] (signed: + from behind), held for ever.

    Parameters
    ----------
    speed_m_s : float
        The wind speed [m/s].

    Returns
    -------
    WindSeries
        A one-sample series.
    """
    return WindSeries(np.array([0.0]), np.array([float(speed_m_s)]))


def window_mean_std_m_s(mean_speed_m_s: float, turbulence: Turbulence, window_s: float, *, dt_s: float = 0.05,
                        record_s: float = RECORD_S) -> float:
    """The standard deviation [m/s] of a turbulent record's mean over a window, as an estimate of its mean wind.

    σ_T² = Σ_k S_v(n_k) Δn sinc²(n_k T): the variance of a T-second moving average of the record `turbulent_wind`
    synthesises (the same frequencies n_k; each cosine's mean over T is its amplitude × sinc(n_k T)). It is 0 at
    T = record_s, over which the record is periodic.

    Parameters
    ----------
    mean_speed_m_s : float
        Mean speed v_m [m/s], signed; its magnitude sets the spectrum.
    turbulence : Turbulence
        Intensity and length scale.
    window_s : float
        The averaging window T [s], in (0, record_s].
    dt_s, record_s : float
        The record's sample spacing and length [s], as `turbulent_wind` takes them.

    Returns
    -------
    float
        σ_T [m/s].
    """
    mean_speed_m_s = _check_speed("mean_speed_m_s", mean_speed_m_s)
    dt_s = _checked("dt_s", "s", dt_s, "(0, 1]", lambda v: 0 < v <= 1.0)
    record_s = _checked("record_s", "s", record_s, "[10 dt_s, 86400]", lambda v: 10 * dt_s <= v <= 86400)
    window_s = _checked("window_s", "s", window_s, f"(0, record_s = {record_s:g}]", lambda v: 0 < v <= record_s)
    n_samples = int(round(record_s / dt_s))
    _check_samples(n_samples, "record_s", record_s, dt_s)
    n = np.arange(1, (n_samples - 1) // 2 + 1) / (n_samples * dt_s)
    density = spectral_density(n, mean_speed_m_s, turbulence)
    return float(np.sqrt(np.sum(density * np.sinc(n * window_s) ** 2) / (n_samples * dt_s)))


def turbulent_wind(mean_speed_m_s: float, turbulence: Turbulence, duration_s: float, *, seed: int,
                   dt_s: float = 0.05, record_s: float = RECORD_S) -> WindSeries:
    """A turbulent wind record synthesised from EN 1991-1-4's spectrum with random phases (seeded).

    The record is synthesised over record_s (EN 1991-1-4's 10-minute averaging period, so that it holds
    all but ~5 % of the variance at default turbulence and 10 m/s; slower content is part of the mean
    wind) and its first duration_s returned. Over the whole record the variance is exactly Σ S_v(n_k) Δn
    (the spectrum sampled at n_k = k / record_s below the Nyquist frequency).

    Parameters
    ----------
    mean_speed_m_s : float
        Mean speed v_m [m/s], signed (+ from behind); the gusts add to it.
    turbulence : Turbulence
        Intensity and length scale.
    duration_s : float
        Length of the series returned [s], in (0, record_s].
    seed : int or stream
        Seed of the random phases, a whole number ≥ 0 (the same seed gives the same record), or a Gaussian stream
        of (seed, weight) pairs (`dynamics.streams`), whose standard normals x give the phases 2π Φ(x): uniform
        too, and moved by small steps when a sampler moves the stream.
    dt_s : float
        Sample spacing [s], in (0, 1].
    record_s : float
        Length of the synthesised record [s], ≥ duration_s; at most MAX_WIND_SAMPLES samples of dt_s.

    Returns
    -------
    WindSeries
        The record's first duration_s.

    Raises
    ------
    WindError
        If an argument is out of range, the record has more than MAX_WIND_SAMPLES samples, or it exceeds
        WIND_SPEED_LIMIT_M_S.
    """
    mean_speed_m_s = _check_speed("mean_speed_m_s", mean_speed_m_s)
    dt_s = _checked("dt_s", "s", dt_s, "(0, 1]", lambda v: 0 < v <= 1.0)
    record_s = _checked("record_s", "s", record_s, "[10 dt_s, 86400]", lambda v: 10 * dt_s <= v <= 86400)
    duration_s = _checked("duration_s", "s", duration_s, f"(0, record_s = {record_s:g}]", lambda v: 0 < v <= record_s)
    seed = _check_seed(seed)
    n_samples = int(round(record_s / dt_s))
    _check_samples(n_samples, "record_s", record_s, dt_s)
    k = np.arange(1, (n_samples - 1) // 2 + 1)  # below the Nyquist bin, which a real FFT cannot phase
    df = 1.0 / (n_samples * dt_s)
    amplitude = np.sqrt(2.0 * spectral_density(k * df, mean_speed_m_s, turbulence) * df)
    if is_stream(seed):
        phase = 2 * np.pi * ndtr(stream_normals(seed, k.size))
    else:
        phase = np.random.default_rng(seed).uniform(0.0, 2 * np.pi, k.size)
    spectrum = np.zeros(n_samples // 2 + 1, dtype=complex)
    spectrum[1:k.size + 1] = 0.5 * n_samples * amplitude * np.exp(1j * phase)  # Σ_k A_k cos(2π n_k t + φ_k) by one FFT
    gusts = np.fft.irfft(spectrum, n_samples)
    keep = int(round(duration_s / dt_s)) + 1
    t = dt_s * np.arange(min(keep, n_samples))
    return WindSeries(t, float(mean_speed_m_s) + gusts[:t.size])


def discrete_gust(mean_speed_m_s: float, amplitude_m_s: float, start_s: float, *,
                  duration_s: float = GUST_DURATION_S, dt_s: float = 0.05) -> WindSeries:
    """IEC 61400-1's extreme operating gust on a mean wind: a dip, a rise of 0.74 A and a dip, over duration_s.

    v(t) = v_m − 0.37 A sin(3π τ/T) (1 − cos(2π τ/T)) for τ = t − start in [0, T], v_m elsewhere; the gust
    acts in the direction of the mean wind (a head wind gusts harder from the front).

    Parameters
    ----------
    mean_speed_m_s : float
        Mean speed v_m [m/s], signed (+ from behind).
    amplitude_m_s : float
        Gust magnitude A [m/s] (IEC's V_gust), ≥ 0.
    start_s : float
        When the gust starts [s], ≥ 0.
    duration_s : float
        Gust duration T [s], > 0; IEC's 10.5 s by default.
    dt_s : float
        Sample spacing [s], in (0, 1]; the series has at most MAX_WIND_SAMPLES samples.

    Returns
    -------
    WindSeries
        The series from 0 to the gust's end.
    """
    mean_speed_m_s = _check_speed("mean_speed_m_s", mean_speed_m_s)
    amplitude_m_s = _checked("amplitude_m_s", "m/s", amplitude_m_s, f"[0, {WIND_SPEED_LIMIT_M_S:g}]",
                             lambda v: 0 <= v <= WIND_SPEED_LIMIT_M_S)
    start_s = _checked("start_s", "s", start_s, "[0, inf)", lambda v: 0 <= v < math.inf)
    duration_s = _checked("duration_s", "s", duration_s, "(0, inf)", lambda v: 0 < v < math.inf)
    dt_s = _checked("dt_s", "s", dt_s, "(0, 1]", lambda v: 0 < v <= 1.0)
    end_s = start_s + duration_s
    _check_samples(math.floor(end_s / dt_s + 0.5) + 1, "start_s + duration_s", end_s, dt_s)
    t = np.arange(0.0, end_s + 0.5 * dt_s, dt_s)
    tau = np.clip((t - start_s) / duration_s, 0.0, 1.0)
    direction = 1.0 if mean_speed_m_s >= 0 else -1.0
    shape = -0.37 * np.sin(3 * np.pi * tau) * (1 - np.cos(2 * np.pi * tau))
    return WindSeries(t, mean_speed_m_s + direction * amplitude_m_s * shape)


def _checked(name: str, unit: str, value, allowed: str, inside: Callable[[float], bool]) -> float:
    """The value as a float if it is a number (numpy's too) inside its range, else a WindError naming them."""
    if not (is_number(value) and inside(float(value))):
        raise WindError(f"{name} [{unit}], allowed {allowed}: got {value!r}")
    return float(value)


def _check_speed(name: str, value) -> float:
    """A wind speed [m/s] within ±WIND_SPEED_LIMIT_M_S, as a float."""
    return _checked(name, "m/s", value, f"[-{WIND_SPEED_LIMIT_M_S:g}, {WIND_SPEED_LIMIT_M_S:g}]",
                    lambda v: abs(v) <= WIND_SPEED_LIMIT_M_S)


def _check_seed(seed):
    """A random seed: a whole number ≥ 0 (Python's or numpy's) as an int, or a checked stream."""
    try:
        return check_noise_seed(seed)
    except InputError:
        raise WindError(f"seed [-], allowed a whole number ≥ 0 (the same seed gives the same record) or a stream of "
                        f"(seed, weight) pairs whose weights' squares sum to 1: got {seed!r}") from None


def _check_samples(samples: int, span_name: str, span_s: float, dt_s: float) -> None:
    """Refuse, before anything is allocated, a series of more than MAX_WIND_SAMPLES samples: say what fits."""
    if samples > MAX_WIND_SAMPLES:
        finer = span_s / MAX_WIND_SAMPLES
        coarser = f"dt_s ≥ {finer:.3g} s" + ("" if finer <= 1.0 else ", above the largest allowed 1 s")
        raise WindError(f"({span_name}) / dt_s: {span_s:g} s / {dt_s:g} s is {samples:,} samples, more than "
                        f"MAX_WIND_SAMPLES = {MAX_WIND_SAMPLES:,}; at dt_s = {dt_s:g} s, {span_name} ≤ "
                        f"{MAX_WIND_SAMPLES * dt_s:g} s fits, and {span_name} = {span_s:g} s needs {coarser}")
