"""Drum drive inputs: engine rpm <-> drum speed, and the drum-speed profiles a simulation follows.

A profile gives the drum speed at t = 0 and the drum acceleration (the model's input) over time:
constant speed (the paper's case), a piecewise-linear time table, or a sampled feedback law.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from .errors import DriveError
from .parameters import Parameters

RPM_TO_RAD_S = 2 * math.pi / 60


def drum_speed_from_engine_rpm(engine_rpm: float | np.ndarray, params: Parameters) -> float | np.ndarray:
    """Drum speed [rad/s] for an engine speed [rpm] through the transmission ratio."""
    return engine_rpm * RPM_TO_RAD_S / params.transmission_ratio


def engine_rpm_from_drum_speed(drum_speed_rad_s: float | np.ndarray, params: Parameters) -> float | np.ndarray:
    """Engine speed [rpm] for a drum speed [rad/s] through the transmission ratio."""
    return drum_speed_rad_s * params.transmission_ratio / RPM_TO_RAD_S


@dataclass(frozen=True)
class SpeedTable:
    """Piecewise-linear drum speed through (t_s, drum_speed_rad_s), held after the last point."""

    t_s: np.ndarray
    drum_speed_rad_s: np.ndarray

    def __post_init__(self) -> None:
        t = np.asarray(self.t_s, dtype=float)
        w = np.asarray(self.drum_speed_rad_s, dtype=float)
        if t.ndim != 1 or t.shape != w.shape or t.size < 1:
            raise DriveError(f"t_s and drum_speed_rad_s must be 1-D of equal length ≥ 1, got {t.shape}, {w.shape}")
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(w))):
            raise DriveError("t_s [s] and drum_speed_rad_s [rad/s] must be finite")
        if t[0] != 0.0 or np.any(np.diff(t) <= 0):
            raise DriveError(f"t_s [s] must start at 0 and increase strictly, got {t[:5]}...")
        object.__setattr__(self, "t_s", t)
        object.__setattr__(self, "drum_speed_rad_s", w)

    @classmethod
    def constant(cls, drum_speed_rad_s: float) -> "SpeedTable":
        """The paper's drive: the drum at a constant speed from t = 0."""
        return cls(np.array([0.0]), np.array([float(drum_speed_rad_s)]))

    @property
    def initial_speed_rad_s(self) -> float:
        return float(self.drum_speed_rad_s[0])

    @property
    def breakpoints_s(self) -> np.ndarray:
        return self.t_s

    def acceleration(self, t_start_s: np.ndarray) -> np.ndarray:
        """Drum acceleration [rad/s²] on intervals that start at t_start_s (none spans a breakpoint)."""
        slopes = np.append(np.diff(self.drum_speed_rad_s) / np.diff(self.t_s), 0.0)
        index = np.searchsorted(self.t_s, t_start_s, side="right") - 1
        return slopes[np.clip(index, 0, slopes.size - 1)]


@dataclass(frozen=True)
class FeedbackLaw:
    """A sampled law: every sample_time_s, law(t_s, state) gives the drum acceleration held until the next."""

    law: Callable[[float, np.ndarray], float]
    initial_speed_rad_s: float
    sample_time_s: float = 0.01

    def __post_init__(self) -> None:
        if not (math.isfinite(self.sample_time_s) and self.sample_time_s > 0):
            raise DriveError(f"sample_time_s [s] must be > 0, got {self.sample_time_s}")
        if not math.isfinite(self.initial_speed_rad_s):
            raise DriveError(f"initial_speed_rad_s [rad/s] must be finite, got {self.initial_speed_rad_s}")


@dataclass(frozen=True)
class ConstantRpm:
    """The paper's drive for any bridge: the engine at constant rpm from t = 0, through the bridge's
    transmission ratio (a callable params -> SpeedTable, picklable for batches)."""

    engine_rpm: float

    def __call__(self, params: Parameters) -> SpeedTable:
        return SpeedTable.constant(drum_speed_from_engine_rpm(self.engine_rpm, params))
