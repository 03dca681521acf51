"""The angle-indexed schedule: the optimal drum speed as a function of the measured span angle.

A time schedule followed open loop ends where the clock says; a bridge whose cable stretches more, or whose
transmission turns the drum slower, is then not horizontal. Indexed by the span angle, the same optimum
ends where the span is: the drum speed falls to zero as the measured angle reaches horizontal, on any
bridge. From rest the span angle does not move until the cable has taken the drive up, so the start is
a ramp on time (the optimum's own, up to its top speed); the command is the lower of the two.

The PLC's table is `AngleSchedule.to_csv` (span_angle_rad, drum_speed_rad_s, engine_rpm); `to_json` keeps it
with its start ramp and the bridge and limits it was made for. `from_json` reloads it, and `from_csv` checks a
PLC's table back against the schedule it came from; both refuse, naming the file and the row, what no drive
should follow (`check_followable`: as `ocp.RpmSchedule` does).
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from dynamics.drive import drum_speed_from_engine_rpm, engine_rpm_from_drum_speed
from dynamics.parameters import Parameters
from ocp import Limits, LoweringSolution
from ocp.schedule import (AT_REST_RAD_S, LOAD_TOLERANCE, MAX_DURATION_S, FollowableSchedule, ScheduleError,
                          check_columns_agree, check_stated_engine_rpm, read_csv_table, table_breaches,
                          write_csv)

from .errors import DesignError

__all__ = ["ANGLE_CSV_HEADER", "ANGLE_ROWS", "AngleSchedule"]

ANGLE_CSV_HEADER = ("span_angle_rad", "drum_speed_rad_s", "engine_rpm")
ANGLE_ROWS = 200  # rows of the angle table, dense towards horizontal where the speed changes


@dataclass(frozen=True)
class AngleSchedule(FollowableSchedule):
    """Drum speed over the measured span angle, after a start ramp on time.

    Parameters
    ----------
    span_angle_rad : ndarray
        The span's centroid line above horizontal [rad], decreasing to 0.
    drum_speed_rad_s : ndarray
        The drum speed at each angle [rad/s], ≥ 0, 0 at horizontal.
    start_t_s : ndarray
        The start ramp's times [s], from 0, increasing.
    start_drum_speed_rad_s : ndarray
        The start ramp's drum speeds [rad/s], from rest; held after its last time.
    span_per_drum_rad_rad : float
        How far the span turns per radian of drum near horizontal [rad/rad], > 0: for a command that looks
        ahead by the drive's lag (`command_rad_s`'s lead).
    params : Parameters
        The bridge it was made for (engine rpm through its transmission ratio).
    limits : Limits
        The limits it was made for.

    Raises
    ------
    DesignError
        If the angles do not decrease to 0, a speed is negative or not 0 at horizontal, or the ramp is malformed.
    """

    span_angle_rad: np.ndarray = field(repr=False)
    drum_speed_rad_s: np.ndarray = field(repr=False)
    start_t_s: np.ndarray = field(repr=False)
    start_drum_speed_rad_s: np.ndarray = field(repr=False)
    span_per_drum_rad_rad: float
    params: Parameters
    limits: Limits

    def __post_init__(self) -> None:
        for name in ("span_angle_rad", "drum_speed_rad_s", "start_t_s", "start_drum_speed_rad_s"):
            value = np.asarray(getattr(self, name), dtype=float)
            if value.ndim != 1 or value.size < 2 or not np.all(np.isfinite(value)):
                raise DesignError(f"{name}: a 1-D array of at least 2 finite numbers, got {getattr(self, name)!r}")
            object.__setattr__(self, name, value)
        angle, speed = self.span_angle_rad, self.drum_speed_rad_s
        if angle.size != speed.size or not np.all(np.diff(angle) < 0) or angle[-1] != 0.0:
            raise DesignError("span_angle_rad [rad]: strictly decreasing to 0, one drum speed per angle")
        if np.any(speed < 0) or speed[-1] != 0.0:
            raise DesignError("drum_speed_rad_s [rad/s]: ≥ 0 at every angle and 0 at horizontal (the last row)")
        if not 0.0 < self.span_per_drum_rad_rad < 1.0:
            raise DesignError(f"span_per_drum_rad_rad [rad/rad], allowed (0, 1): got {self.span_per_drum_rad_rad!r}")
        t, ramp = self.start_t_s, self.start_drum_speed_rad_s
        if t.size != ramp.size or t[0] != 0.0 or not np.all(np.diff(t) > 0) or ramp[0] != 0.0 or np.any(ramp < 0):
            raise DesignError("start_t_s [s], start_drum_speed_rad_s [rad/s]: a ramp from rest at t = 0, times "
                              "increasing, speeds ≥ 0")

    def limit_breaches(self, tolerance: float = LOAD_TOLERANCE) -> list[str]:
        """Every way the schedule breaks the engine limits it was made for, with its row and the limit.

        The table's rows (1 = the first angle) and the start ramp's ("start ramp row k"): a negative drum speed,
        an engine rpm above engine_rpm_max, and on the start ramp (the part on time) a ramp above
        engine_rpm_rate_max, each beyond `tolerance` (`ocp.schedule.table_breaches`).

        Parameters
        ----------
        tolerance : float
            Relative tolerance [-] on the rpm and ramp limits.

        Returns
        -------
        list of str
            One message per breach; empty if a drive may follow the schedule.
        """
        return _breaches(self.drum_speed_rad_s, self.start_t_s, self.start_drum_speed_rad_s, self.params,
                         self.limits, tolerance)

    @property
    def engine_rpm(self) -> np.ndarray:
        """The engine speed [rpm] at each angle, through the design bridge's transmission ratio."""
        return engine_rpm_from_drum_speed(self.drum_speed_rad_s, self.params)

    def command_rad_s(self, t_s: float, span_angle_rad: float, lead_drum_rad: float = 0.0) -> float:
        """The drum-speed command [rad/s] at time t_s for a measured span angle above horizontal.

        Parameters
        ----------
        t_s : float
            Time since the start [s].
        span_angle_rad : float
            The measured centroid line above horizontal [rad].
        lead_drum_rad : float
            How far [rad] the drum will turn before the command takes effect (drum speed × the drive's lag):
            the table is read that far ahead, at span_angle_rad − span_per_drum_rad_rad · lead_drum_rad.

        Returns
        -------
        float
            The lower of the start ramp at t_s and the angle table (0 at and below horizontal; the table's top
            speed above its first angle).
        """
        ahead = span_angle_rad - self.span_per_drum_rad_rad * max(lead_drum_rad, 0.0)
        ramp = float(np.interp(t_s, self.start_t_s, self.start_drum_speed_rad_s))
        table = float(np.interp(ahead, self.span_angle_rad[::-1], self.drum_speed_rad_s[::-1]))
        return min(ramp, table) if ahead > 0.0 else 0.0

    @classmethod
    def from_solution(cls, solution: LoweringSolution, rows: int = ANGLE_ROWS) -> "AngleSchedule":
        """The optimum re-indexed by the span angle of its own tight-tolerance run.

        The start ramp is the schedule up to its top speed; the table is the run's (angle, drum speed) from
        there on, made monotone in angle, shifted so that the drum stops exactly at horizontal (the optimum
        lands within the verification's tolerance), on `rows` angles dense towards horizontal.

        Parameters
        ----------
        solution : LoweringSolution
            A verified minimum-time optimum.
        rows : int
            Rows of the angle table, ≥ 10.

        Returns
        -------
        AngleSchedule
            The schedule.
        """
        if isinstance(rows, bool) or not isinstance(rows, (int, np.integer)) or rows < 10:
            raise DesignError(f"rows [-]: a whole number ≥ 10, got {rows!r}")
        schedule = solution.schedule
        top = int(np.argmax(schedule.drum_speed_rad_s))
        tr = solution.verification.trajectory
        run = tr.t_s <= schedule.duration_s
        t, speed = tr.t_s[run], tr.drum_speed_rad_s[run]
        angle = (tr["centroid_angle_rad"] - tr.params.end_centroid_angle_rad)[run]
        after = t >= schedule.t_s[top]
        drum = tr["drum_angle_rad"][run][after]
        angle, speed = np.minimum.accumulate(angle[after]), speed[after]  # the sway's reversals taken out
        angle = angle - angle[-1]  # the drum stops at horizontal
        ramp = speed < 0.5 * speed[0]  # the last half of the ramp to rest: the span's turn per drum turn there
        ratio = float((angle[ramp][0] - angle[-1]) / (drum[-1] - drum[ramp][0]))
        keep = np.concatenate([[True], np.diff(angle) < 0])
        angle, speed = angle[keep], speed[keep]
        grid = angle[0] * (1.0 - np.linspace(0.0, 1.0, rows)) ** 2  # dense towards horizontal
        table = np.interp(grid[::-1], angle[::-1], speed[::-1])[::-1]
        table[-1] = 0.0
        return cls(grid, np.maximum(table, 0.0), schedule.t_s[:top + 1], schedule.drum_speed_rad_s[:top + 1],
                   ratio, schedule.params, schedule.limits)

    def to_csv(self, path: str | Path) -> None:
        """Write the PLC's table: header `ANGLE_CSV_HEADER`, one row per angle, decreasing to horizontal.

        Parameters
        ----------
        path : str or Path
            The file written.
        """
        write_csv(path, ANGLE_CSV_HEADER, (self.span_angle_rad, self.drum_speed_rad_s, self.engine_rpm),
                  (".9f", ".9f", ".4f"))

    def to_json(self, path: str | Path) -> None:
        """Write the whole schedule: the table, the start ramp, the bridge and the limits it was made for.

        Parameters
        ----------
        path : str or Path
            The file written.
        """
        Path(path).write_text(json.dumps({
            "what": "angle-indexed drum-speed schedule (controllers.AngleSchedule): the command is the lower of "
                    "the start ramp on time and the table over the measured span angle; 0 at horizontal",
            "span_angle_rad": self.span_angle_rad.tolist(), "drum_speed_rad_s": self.drum_speed_rad_s.tolist(),
            "engine_rpm": self.engine_rpm.tolist(), "start_t_s": self.start_t_s.tolist(),
            "start_drum_speed_rad_s": self.start_drum_speed_rad_s.tolist(),
            "span_per_drum_rad_rad": self.span_per_drum_rad_rad,
            "parameters": self.params.to_dict(), "limits": self.limits.to_dict()}, indent=1))

    @classmethod
    def from_json(cls, path: str | Path) -> "AngleSchedule":
        """Reload a schedule written by `to_json`, checked as a drive would follow it.

        drum_speed_rad_s is the source of truth; the file's engine_rpm must agree with it within LOAD_TOLERANCE
        (of engine_rpm_max).

        Parameters
        ----------
        path : str or Path
            The file.

        Returns
        -------
        AngleSchedule
            The schedule; a malformed file, an entry not finite, an engine_rpm that disagrees, or a schedule no
            drive should follow (`check_followable`) raises ScheduleError naming the file and the row.
        """
        try:
            data = json.loads(Path(path).read_text(encoding="utf-8"))
            arrays = {k: np.array(data[k], dtype=float) for k in _JSON_ARRAYS}
            params, limits = Parameters(**data["parameters"]), Limits(**data["limits"])
            ratio = float(data["span_per_drum_rad_rad"])
        except (OSError, UnicodeDecodeError, ValueError, KeyError, TypeError) as exc:
            raise ScheduleError(f"{path}: not an angle schedule written by AngleSchedule.to_json ({exc})") from exc
        for name, values in arrays.items():
            _check_finite(path, name, values)
        speed, stated = arrays["drum_speed_rad_s"], arrays["engine_rpm"]
        check_stated_engine_rpm(str(path), engine_rpm_from_drum_speed(speed, params), stated, limits.engine_rpm_max,
                                "drum_speed_rad_s")
        return _checked(path, arrays["span_angle_rad"], speed, arrays["start_t_s"], arrays["start_drum_speed_rad_s"],
                        ratio, params, limits)

    @classmethod
    def from_csv(cls, path: str | Path, like: "AngleSchedule") -> "AngleSchedule":
        """A PLC's table (`to_csv`) checked back: its rows with the rest of the schedule it was written from.

        The CSV holds only the table; the start ramp, the span-per-drum ratio, the bridge and the limits are
        `like`'s (the schedule's JSON, `from_json`). engine_rpm is the source of truth, as the PLC reads it:
        the drum speed is recomputed through like's transmission ratio, and the file's drum_speed_rad_s must
        agree with it within LOAD_TOLERANCE.

        Parameters
        ----------
        path : str or Path
            The CSV file, header `ANGLE_CSV_HEADER`.
        like : AngleSchedule
            The schedule the table was written from (its start ramp, ratio, bridge and limits).

        Returns
        -------
        AngleSchedule
            The table with like's start ramp; a malformed file, a drum speed that disagrees, or a schedule no
            drive should follow (`check_followable`) raises ScheduleError naming the file and the row.
        """
        if not isinstance(like, AngleSchedule):
            raise ScheduleError(f"like: the AngleSchedule the table was written from, got {like!r}")
        table = read_csv_table(path, ANGLE_CSV_HEADER)
        angle, stated, rpm = table.T
        speed = drum_speed_from_engine_rpm(rpm, like.params)
        check_columns_agree(str(path), "engine_rpm", speed, stated, "drum_speed_rad_s",
                            max(float(np.max(np.abs(speed))), AT_REST_RAD_S))
        return _checked(path, angle, speed, like.start_t_s, like.start_drum_speed_rad_s, like.span_per_drum_rad_rad,
                        like.params, like.limits)


#: The arrays of `AngleSchedule.to_json`'s file.
_JSON_ARRAYS = ("span_angle_rad", "drum_speed_rad_s", "engine_rpm", "start_t_s", "start_drum_speed_rad_s")


def _breaches(drum_speed_rad_s: np.ndarray, start_t_s: np.ndarray, start_drum_speed_rad_s: np.ndarray,
              params: Parameters, limits: Limits, tolerance: float) -> list[str]:
    """The angle table's and the start ramp's breaches of the engine limits (the ramp only on time), and a start
    ramp longer than any schedule may last (MAX_DURATION_S)."""
    too_long = ([f"start ramp row {start_t_s.size}: t_s {start_t_s[-1]:.6g} s, longer than {MAX_DURATION_S:g} s"]
                if start_t_s[-1] > MAX_DURATION_S else [])
    return (too_long + table_breaches(None, drum_speed_rad_s, params, limits, tolerance)
            + table_breaches(start_t_s, start_drum_speed_rad_s, params, limits, tolerance, "start ramp "))


def _check_finite(path: str | Path, name: str, values: np.ndarray) -> None:
    """A file's array must be 1-D and finite: else a ScheduleError naming the file and the first bad row."""
    if values.ndim != 1:
        raise ScheduleError(f"{path}: {name}: a list of numbers, got an array of shape {values.shape}")
    bad = ~np.isfinite(values)
    if np.any(bad):
        row = int(np.argmax(bad))
        where = "start ramp row" if name.startswith("start_") else "row"
        raise ScheduleError(f"{path}: {where} {row + 1}: {name} {values[row]} is not finite")


def _checked(path: str | Path, span_angle_rad: np.ndarray, drum_speed_rad_s: np.ndarray, start_t_s: np.ndarray,
             start_drum_speed_rad_s: np.ndarray, span_per_drum_rad_rad: float, params: Parameters,
             limits: Limits) -> AngleSchedule:
    """A loaded schedule: the rows' order and the engine limits checked by row, then the schedule's own checks."""
    rising = np.diff(span_angle_rad) >= 0
    if np.any(rising):
        row = int(np.argmax(rising)) + 2
        raise ScheduleError(f"{path}: row {row}: span_angle_rad {span_angle_rad[row - 1]:.9g} not below the row "
                            "before; the angles decrease strictly to 0")
    if span_angle_rad.size and (span_angle_rad[-1] != 0.0 or drum_speed_rad_s[-1] != 0.0):
        raise ScheduleError(f"{path}: row {span_angle_rad.size}: span_angle_rad {span_angle_rad[-1]:.9g}, "
                            f"drum_speed_rad_s {drum_speed_rad_s[-1]:.9g} at the end; the table ends at horizontal (0) "
                            "with the drum at rest (0)")
    if start_t_s.size != start_drum_speed_rad_s.size:
        raise ScheduleError(f"{path}: start_t_s has {start_t_s.size} entries, start_drum_speed_rad_s "
                            f"{start_drum_speed_rad_s.size}")
    early = np.diff(start_t_s) <= 0
    if np.any(early):
        row = int(np.argmax(early)) + 2
        raise ScheduleError(f"{path}: start ramp row {row}: start_t_s {start_t_s[row - 1]:.9g} not after the row "
                            "before; the times increase strictly")
    breaches = _breaches(drum_speed_rad_s, start_t_s, start_drum_speed_rad_s, params, limits, LOAD_TOLERANCE)
    if breaches:
        raise ScheduleError(f"{path}: {breaches[0]}")
    try:
        return AngleSchedule(span_angle_rad, drum_speed_rad_s, start_t_s, start_drum_speed_rad_s,
                             span_per_drum_rad_rad, params, limits)
    except DesignError as exc:
        raise ScheduleError(f"{path}: {exc}") from exc
