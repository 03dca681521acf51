"""Input shaping of the rpm step: ZV and ZVD shapers designed from a mode's frequency and damping.

The step to the lowering speed is split into impulses timed and sized so that the residual vibration
of the design mode cancels (Singer & Seering): ZV two impulses, ZVD three (robust to frequency error).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Shaper:
    """Impulse times [s] and amplitudes (summing to 1) of a shaper."""

    name: str
    times_s: np.ndarray
    amplitudes: np.ndarray
    frequency_hz: float
    damping_ratio: float

    def step(self, t_s: float, level: float) -> float:
        """The shaped step of height `level` at time t_s."""
        return float(level * np.sum(self.amplitudes[self.times_s <= t_s]))

    def residual_vibration(self, frequency_hz: float, damping_ratio: float) -> float:
        """Residual vibration of a mode after the last impulse, relative to an unshaped step (0 = none)."""
        w = 2 * np.pi * frequency_hz
        wd = w * np.sqrt(1 - damping_ratio**2)
        decay = np.exp(damping_ratio * w * self.times_s)
        c = np.sum(self.amplitudes * decay * np.cos(wd * self.times_s))
        s = np.sum(self.amplitudes * decay * np.sin(wd * self.times_s))
        return float(np.exp(-damping_ratio * w * self.times_s[-1]) * np.hypot(c, s))


def zv_shaper(frequency_hz: float, damping_ratio: float) -> Shaper:
    """Zero-vibration shaper: two impulses half a damped period apart."""
    K, half_period = _ratio_and_half_period(frequency_hz, damping_ratio)
    return Shaper("ZV", np.array([0.0, half_period]), np.array([1.0, K]) / (1 + K), frequency_hz, damping_ratio)


def zvd_shaper(frequency_hz: float, damping_ratio: float) -> Shaper:
    """Zero-vibration-and-derivative shaper: three impulses over one damped period."""
    K, half_period = _ratio_and_half_period(frequency_hz, damping_ratio)
    return Shaper("ZVD", np.array([0.0, half_period, 2 * half_period]), np.array([1.0, 2 * K, K * K]) / (1 + K) ** 2,
                  frequency_hz, damping_ratio)


def _ratio_and_half_period(frequency_hz: float, damping_ratio: float) -> tuple[float, float]:
    if not (frequency_hz > 0 and 0 <= damping_ratio < 1):
        raise ValueError(f"shaper needs frequency_hz > 0 and 0 <= damping_ratio < 1, got {frequency_hz}, {damping_ratio}")
    root = np.sqrt(1 - damping_ratio**2)
    return float(np.exp(-damping_ratio * np.pi / root)), float(0.5 / (frequency_hz * root))
