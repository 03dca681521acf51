"""A drive that stops the drum itself, simulated past its stop: where it stopped, whether the span was then
horizontal, when it first was, and the sway it was left with. One definition, used by ocp's verification
of a schedule and by the analyses that follow a schedule on other bridges."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dynamics.drive import FeedbackLaw, SpeedTable
from dynamics.simulate import Simulator, Trajectory
from dynamics.wind import WindSeries

__all__ = ["END_ANGLE_TOLERANCE_RAD", "SWAY_WINDOW_S", "ScheduleRun", "run_schedule"]

END_ANGLE_TOLERANCE_RAD = 1e-3  # the span must be horizontal within this when the drum stops (0.06°)
SWAY_WINDOW_S = 6.0  # the run goes on this long with the drum held, to measure the residual sway
_AT_REST = 1e-6  # the drum is at rest below this fraction of its largest speed


@dataclass(frozen=True)
class ScheduleRun:
    """A simulated run of a drum-stopping drive: where it stopped, and the window its figures are read on.

    Parameters
    ----------
    trajectory : Trajectory
        The run, to the horizon.
    stop_index : int or None
        The first sample from which the drum stays at rest; None: still turning at the horizon.
    first_horizontal_s : float or None
        First time [s] the centroid line reached its end angle; None: never.
    window : slice
        The samples up to SWAY_WINDOW_S past the stop (all of them if it never stops): the figures of a
        schedule are read on it.
    """

    trajectory: Trajectory
    stop_index: int | None
    first_horizontal_s: float | None  # first time the centroid line reached its end angle
    window: slice

    @classmethod
    def of(cls, trajectory: Trajectory) -> "ScheduleRun":
        """Locate the stop, the first horizontal instant and the window of a run of a drum-stopping drive.

        Parameters
        ----------
        trajectory : Trajectory
            The run, simulated past the drum's stop (no end event).

        Returns
        -------
        ScheduleRun
            Its figures.
        """
        t, theta = trajectory.t_s, trajectory["centroid_angle_rad"] - trajectory.params.end_centroid_angle_rad
        speed = np.abs(trajectory.drum_speed_rad_s)
        moving = np.nonzero(speed > _AT_REST * max(float(speed.max()), 1e-12))[0]
        if not moving.size:  # a drive that never turns the drum: it is at rest from the start
            stop = 0
        else:
            stop = int(moving[-1]) + 1 if moving[-1] + 1 < t.size else None
        first = None
        below = np.nonzero(theta <= 0.0)[0]
        if below.size:
            k = int(below[0])
            first = float(t[k] if k == 0 else t[k - 1] + (t[k] - t[k - 1]) * theta[k - 1] / (theta[k - 1] - theta[k]))
        window = slice(0, t.size) if stop is None else slice(0, int(np.searchsorted(t, t[stop] + SWAY_WINDOW_S)) + 1)
        return cls(trajectory, stop, first, window)

    @property
    def stop_time_s(self) -> float | None:
        """When [s] the drum came to rest (None: it did not)."""
        return None if self.stop_index is None else float(self.trajectory.t_s[self.stop_index])

    @property
    def end_error_rad(self) -> float | None:
        """The centroid line's angle above its end value when the drum stops."""
        if self.stop_index is None:
            return None
        tr = self.trajectory
        return float(tr["centroid_angle_rad"][self.stop_index] - tr.params.end_centroid_angle_rad)

    @property
    def landed(self) -> bool:
        """The drum stopped with the span horizontal within END_ANGLE_TOLERANCE_RAD."""
        return self.end_error_rad is not None and abs(self.end_error_rad) <= END_ANGLE_TOLERANCE_RAD

    @property
    def lowering_time_s(self) -> float | None:
        """When [s] the span was first horizontal: its first crossing, or the drum stop if it landed there.

        None if it never got there.
        """
        candidates = [t for t in (self.first_horizontal_s, self.stop_time_s if self.landed else None) if t is not None]
        return min(candidates) if candidates else None

    @property
    def residual_sway_rad(self) -> float | None:
        """Half the peak-to-peak span angle over the window after the stop (None: the drum never stopped)."""
        if self.stop_index is None:
            return None
        return 0.5 * float(np.ptp(self.trajectory["omega_rad"][self.stop_index:self.window.stop]))


def run_schedule(simulator: Simulator, drive: SpeedTable | FeedbackLaw, horizon_s: float,
                 initial_state: np.ndarray | None = None, wind: WindSeries | None = None) -> ScheduleRun:
    """Simulate a drive that stops the drum itself until horizon_s (no end event) and locate its stop.

    Parameters
    ----------
    simulator : Simulator
        The bridge's simulator.
    drive : SpeedTable or FeedbackLaw
        A drive that brings the drum to rest.
    horizon_s : float
        How long to simulate [s].
    initial_state : ndarray or None
        The state at t = 0 (`STATE_NAMES`); None: the static start.
    wind : WindSeries or None
        A changing wind (`Simulator.run`); None: the parameters' steady wind.

    Returns
    -------
    ScheduleRun
        The run with its stop, its first horizontal instant and its window.
    """
    return ScheduleRun.of(simulator.run(drive, t_max_s=horizon_s, initial_state=initial_state, events=(), wind=wind))
