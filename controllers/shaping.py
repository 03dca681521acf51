"""Input shaping of the drum-speed step: ZV and ZVD shapers designed from a mode's frequency and damping.

The step to the lowering speed is split into impulses timed and sized so that the residual vibration
of the design mode cancels (Singer & Seering): ZV two impulses, ZVD three (robust to frequency error).
The study designs them on the start's span/cable mode.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .errors import check_number


@dataclass(frozen=True)
class Shaper:
    """Impulse times and amplitudes of a shaper, and the mode it was designed for.

    Parameters
    ----------
    name : str
        "ZV" or "ZVD".
    times_s : numpy.ndarray
        Impulse times [s], increasing from 0.
    amplitudes : numpy.ndarray
        Impulse amplitudes [-], summing to 1.
    frequency_hz : float
        The design mode's natural frequency [Hz].
    damping_ratio : float
        The design mode's damping ratio [-].
    """

    name: str
    times_s: np.ndarray
    amplitudes: np.ndarray
    frequency_hz: float
    damping_ratio: float

    def step(self, t_s: float, level: float) -> float:
        """The shaped step: the sum of the impulses up to a time, scaled.

        Parameters
        ----------
        t_s : float
            Time from the start of the step [s].
        level : float
            The step's final height (any unit; the result has the same).

        Returns
        -------
        float
            The shaped step's value at t_s.
        """
        return float(level * np.sum(self.amplitudes[self.times_s <= t_s]))

    def residual_vibration(self, frequency_hz: float, damping_ratio: float) -> float:
        """A mode's residual vibration after the last impulse, relative to an unshaped step's.

        Parameters
        ----------
        frequency_hz : float
            The mode's natural frequency [Hz].
        damping_ratio : float
            The mode's damping ratio [-], in [0, 1).

        Returns
        -------
        float
            The ratio [-]: 0 cancels the mode, 1 does nothing.
        """
        _check_mode(frequency_hz, damping_ratio)
        w = 2 * np.pi * frequency_hz
        wd = w * np.sqrt(1 - damping_ratio**2)
        decay = np.exp(damping_ratio * w * self.times_s)
        c = np.sum(self.amplitudes * decay * np.cos(wd * self.times_s))
        s = np.sum(self.amplitudes * decay * np.sin(wd * self.times_s))
        return float(np.exp(-damping_ratio * w * self.times_s[-1]) * np.hypot(c, s))

    def as_dict(self) -> dict:
        """The shaper, the form summary.json stores.

        Returns
        -------
        dict
            {"name", "times_s", "amplitudes", "frequency_hz", "damping_ratio"} (arrays as lists).
        """
        return {"name": self.name, "times_s": self.times_s.tolist(), "amplitudes": self.amplitudes.tolist(),
                "frequency_hz": self.frequency_hz, "damping_ratio": self.damping_ratio}


def zv_shaper(frequency_hz: float, damping_ratio: float) -> Shaper:
    """The zero-vibration shaper: two impulses half a damped period apart.

    Parameters
    ----------
    frequency_hz : float
        The mode's natural frequency [Hz], > 0.
    damping_ratio : float
        The mode's damping ratio [-], in [0, 1).

    Returns
    -------
    Shaper
        The ZV shaper.
    """
    K, half_period = _ratio_and_half_period(frequency_hz, damping_ratio)
    return Shaper("ZV", np.array([0.0, half_period]), np.array([1.0, K]) / (1 + K), frequency_hz, damping_ratio)


def zvd_shaper(frequency_hz: float, damping_ratio: float) -> Shaper:
    """The zero-vibration-and-derivative shaper: three impulses over one damped period.

    Parameters
    ----------
    frequency_hz : float
        The mode's natural frequency [Hz], > 0.
    damping_ratio : float
        The mode's damping ratio [-], in [0, 1).

    Returns
    -------
    Shaper
        The ZVD shaper.
    """
    K, half_period = _ratio_and_half_period(frequency_hz, damping_ratio)
    return Shaper("ZVD", np.array([0.0, half_period, 2 * half_period]), np.array([1.0, 2 * K, K * K]) / (1 + K) ** 2,
                  frequency_hz, damping_ratio)


def _check_mode(frequency_hz: float, damping_ratio: float) -> None:
    check_number("frequency_hz", "Hz", frequency_hz, 0.0, math.inf, low_open=True, high_open=True)
    check_number("damping_ratio", "-", damping_ratio, 0.0, 1.0, high_open=True)  # an oscillating mode


def _ratio_and_half_period(frequency_hz: float, damping_ratio: float) -> tuple[float, float]:
    """The amplitude ratio K = exp(−ζπ/√(1−ζ²)) of successive half-cycles and the damped half period [s]."""
    _check_mode(frequency_hz, damping_ratio)
    root = np.sqrt(1 - damping_ratio**2)
    return float(np.exp(-damping_ratio * np.pi / root)), float(0.5 / (frequency_hz * root))
