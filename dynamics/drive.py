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
from .validated import time_series

RPM_TO_RAD_S = 2 * math.pi / 60


def drum_speed_from_engine_rpm(engine_rpm: float | np.ndarray, params: Parameters) -> float | np.ndarray:
    """Drum speed [rad/s] for an engine speed [rpm] through the transmission ratio.

    Parameters
    ----------
    engine_rpm : float or ndarray
        Engine speed [rpm].
    params : Parameters
        The bridge, for its transmission_ratio (engine -> drum) [-].

    Returns
    -------
    float or ndarray
        Drum speed [rad/s], shaped as engine_rpm.
    """
    return engine_rpm * RPM_TO_RAD_S / params.transmission_ratio


def engine_rpm_from_drum_speed(drum_speed_rad_s: float | np.ndarray, params: Parameters) -> float | np.ndarray:
    """Engine speed [rpm] for a drum speed [rad/s] through the transmission ratio.

    Parameters
    ----------
    drum_speed_rad_s : float or ndarray
        Drum speed [rad/s].
    params : Parameters
        The bridge, for its transmission_ratio (engine -> drum) [-].

    Returns
    -------
    float or ndarray
        Engine speed [rpm], shaped as drum_speed_rad_s.
    """
    return drum_speed_rad_s * params.transmission_ratio / RPM_TO_RAD_S


@dataclass(frozen=True)
class SpeedTable:
    """Piecewise-linear drum speed through (t_s, drum_speed_rad_s), held after the last point.

    Parameters
    ----------
    t_s : ndarray
        Breakpoint times [s], 1-D, starting at 0 and strictly increasing.
    drum_speed_rad_s : ndarray
        Drum speed [rad/s] at each breakpoint, the same length as t_s.

    Raises
    ------
    DriveError
        If the arrays are not 1-D of equal length ≥ 1, not finite, or t_s does not start at 0 and increase.
    """

    t_s: np.ndarray
    drum_speed_rad_s: np.ndarray

    def __post_init__(self) -> None:
        t, w = time_series(self.t_s, self.drum_speed_rad_s, "drum_speed_rad_s", "rad/s", DriveError)
        object.__setattr__(self, "t_s", t)
        object.__setattr__(self, "drum_speed_rad_s", w)

    @classmethod
    def constant(cls, drum_speed_rad_s: float) -> "SpeedTable":
        """The paper's drive: the drum at a constant speed from t = 0.

        Parameters
        ----------
        drum_speed_rad_s : float
            The constant drum speed [rad/s].

        Returns
        -------
        SpeedTable
            A one-point table, held for ever.
        """
        return cls(np.array([0.0]), np.array([float(drum_speed_rad_s)]))

    @property
    def initial_speed_rad_s(self) -> float:
        """Drum speed at t = 0 [rad/s]."""
        return float(self.drum_speed_rad_s[0])

    @property
    def breakpoints_s(self) -> np.ndarray:
        """Times [s] where the acceleration may jump (the integrator restarts there): t_s."""
        return self.t_s

    def acceleration(self, t_start_s: np.ndarray) -> np.ndarray:
        """Drum acceleration [rad/s²] on intervals that start at t_start_s (none spans a breakpoint).

        Parameters
        ----------
        t_start_s : ndarray
            Start times [s] of the intervals.

        Returns
        -------
        ndarray
            The table's slope [rad/s²] on each interval; 0 after the last breakpoint.
        """
        slopes = np.append(np.diff(self.drum_speed_rad_s) / np.diff(self.t_s), 0.0)
        index = np.searchsorted(self.t_s, t_start_s, side="right") - 1
        return slopes[np.clip(index, 0, slopes.size - 1)]


@dataclass(frozen=True)
class FeedbackLaw:
    """A sampled law: every sample_time_s, law(t_s, state) gives the drum acceleration held until the next.

    Parameters
    ----------
    law : callable
        (t [s], state vector) -> drum acceleration [rad/s²], held over one sample.
    initial_speed_rad_s : float
        Drum speed at t = 0 [rad/s].
    sample_time_s : float
        Sample time of the law [s], > 0.
    finished : callable or None
        (t [s], state vector) at the end of each sample -> whether the run ends there, before the horizon (e.g.
        a closed loop whose figures are complete: `controllers.loop.SettledEnd`); None: it runs to the horizon.

    Raises
    ------
    DriveError
        If sample_time_s is not > 0 or initial_speed_rad_s is not finite.
    """

    law: Callable[[float, np.ndarray], float]
    initial_speed_rad_s: float
    sample_time_s: float = 0.01
    finished: Callable[[float, np.ndarray], bool] | None = None

    def __post_init__(self) -> None:
        if not (math.isfinite(self.sample_time_s) and self.sample_time_s > 0):
            raise DriveError(f"sample_time_s [s] must be > 0, got {self.sample_time_s}")
        if not math.isfinite(self.initial_speed_rad_s):
            raise DriveError(f"initial_speed_rad_s [rad/s] must be finite, got {self.initial_speed_rad_s}")


@dataclass(frozen=True)
class ConstantRpm:
    """The paper's drive for any bridge: the engine at constant rpm from t = 0, through its transmission ratio.

    A callable params -> `SpeedTable`, picklable for batches.

    Parameters
    ----------
    engine_rpm : float
        The constant engine speed [rpm].
    """

    engine_rpm: float

    def __call__(self, params: Parameters) -> SpeedTable:
        return SpeedTable.constant(drum_speed_from_engine_rpm(self.engine_rpm, params))
