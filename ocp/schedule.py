"""RpmSchedule: the piecewise-linear engine-rpm table an automation upgrade loads, with what it was made for.

CSV holds the table (header t_s,engine_rpm,drum_speed_rad_s); JSON holds the table plus the parameters,
limits and model variant, so that loading it back and simulating reproduces the reported figures.
"""
from __future__ import annotations

import csv
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dynamics.drive import SpeedTable, drum_speed_from_engine_rpm, engine_rpm_from_drum_speed
from dynamics.errors import InputError
from dynamics.model import DEFAULT_VARIANT, ModelVariant
from dynamics.parameters import Parameters

from .limits import Limits

CSV_HEADER = ("t_s", "engine_rpm", "drum_speed_rad_s")


class ScheduleError(InputError):
    """A schedule file is malformed or breaks the engine limits it claims."""


@dataclass(frozen=True)
class RpmSchedule:
    """Engine rpm and drum speed at times t_s, linear in between, zero after the last point.

    Parameters
    ----------
    t_s : ndarray
        Breakpoint times [s], from 0, strictly increasing.
    drum_speed_rad_s : ndarray
        Drum speed [rad/s] at each breakpoint.
    params : Parameters
        The bridge it was computed for (its transmission ratio gives the engine rpm).
    limits : Limits
        The limits it was computed for.
    disabled : tuple of str
        The constraints switched off when it was computed.
    variant : ModelVariant
        The model variant it was computed on.

    Raises
    ------
    DriveError
        If the table is malformed (as `SpeedTable`).
    """

    t_s: np.ndarray
    drum_speed_rad_s: np.ndarray
    params: Parameters
    limits: Limits
    disabled: tuple[str, ...] = ()
    variant: ModelVariant = DEFAULT_VARIANT

    def __post_init__(self) -> None:
        SpeedTable(self.t_s, self.drum_speed_rad_s)  # same checks: finite, from 0, increasing

    @property
    def engine_rpm(self) -> np.ndarray:
        """Engine speed [rpm] at each breakpoint."""
        return engine_rpm_from_drum_speed(self.drum_speed_rad_s, self.params)

    @property
    def duration_s(self) -> float:
        """Time [s] of the last breakpoint, where the drum stops."""
        return float(self.t_s[-1])

    def speed_table(self) -> SpeedTable:
        """The drum-speed profile the simulator follows.

        Returns
        -------
        SpeedTable
            The table's drum speed (held after the last point).
        """
        return SpeedTable(self.t_s, self.drum_speed_rad_s)

    def rpm_rate(self) -> np.ndarray:
        """Engine rpm rate on each segment [rpm/s].

        Returns
        -------
        ndarray
            One rate per segment [rpm/s].
        """
        return np.diff(self.engine_rpm) / np.diff(self.t_s)

    def below_idle_intervals(self) -> list[tuple[float, float]]:
        """Time spans where the engine would have to run below idle (a slipping clutch or a hydraulic drive).

        Returns
        -------
        list of tuple of float
            (start [s], end [s]) of each span.
        """
        idle, t, rpm = self.limits.engine_idle_rpm, self.t_s, self.engine_rpm
        spans: list[list[float]] = []
        for t0, t1, r0, r1 in zip(t[:-1], t[1:], rpm[:-1], rpm[1:]):
            if min(r0, r1) >= idle:
                continue
            # the part of this linear segment below idle
            cross = t0 + (idle - r0) / (r1 - r0) * (t1 - t0) if r0 != r1 else None
            a = t0 if r0 < idle else cross
            b = t1 if r1 < idle else cross
            if spans and abs(spans[-1][1] - a) < 1e-9:
                spans[-1][1] = b
            else:
                spans.append([a, b])
        return [(float(a), float(b)) for a, b in spans]

    def engine_limit_violations(self, tolerance: float = 0.01) -> list[str]:
        """Where the schedule leaves the engine's range or ramp (beyond a relative tolerance).

        Parameters
        ----------
        tolerance : float
            Relative tolerance [-] on the rpm and rpm-rate limits.

        Returns
        -------
        list of str
            One message per violation; empty if the engine limits are kept.
        """
        problems = []
        if np.max(self.engine_rpm) > self.limits.engine_rpm_max * (1 + tolerance):
            problems.append(f"engine rpm reaches {np.max(self.engine_rpm):.0f} > {self.limits.engine_rpm_max:.0f}")
        if np.min(self.engine_rpm) < -tolerance * self.limits.engine_rpm_max:
            problems.append(f"engine rpm goes negative ({np.min(self.engine_rpm):.0f}): the drum would hoist")
        rate = np.max(np.abs(self.rpm_rate()), initial=0.0)
        if rate > self.limits.engine_rpm_rate_max * (1 + tolerance):
            problems.append(f"engine rpm rate reaches {rate:.0f} > {self.limits.engine_rpm_rate_max:.0f} rpm/s")
        return problems

    # --- files ---
    def to_csv(self, path: str | Path) -> None:
        """Write the table as CSV with the header `CSV_HEADER`: t_s, engine_rpm, drum_speed_rad_s.

        Parameters
        ----------
        path : str or Path
            The file written.
        """
        with open(path, "w", newline="") as handle:
            writer = csv.writer(handle)
            writer.writerow(CSV_HEADER)
            for row in zip(self.t_s, self.engine_rpm, self.drum_speed_rad_s):
                writer.writerow([f"{row[0]:.6f}", f"{row[1]:.4f}", f"{row[2]:.9f}"])

    def to_json(self, path: str | Path) -> None:
        """Write the table with the parameters, limits, switches and model it was computed for, as JSON.

        Parameters
        ----------
        path : str or Path
            The file written.
        """
        Path(path).write_text(json.dumps({
            "columns": list(CSV_HEADER),
            "t_s": self.t_s.tolist(),
            "engine_rpm": self.engine_rpm.tolist(),
            "drum_speed_rad_s": self.drum_speed_rad_s.tolist(),
            "below_idle_intervals_s": self.below_idle_intervals(),
            "parameters": self.params.to_dict(),
            "limits": self.limits.to_dict(),
            "disabled_constraints": list(self.disabled),
            "model": self.variant.as_dict(),
        }, indent=1) + "\n")

    @classmethod
    def from_json(cls, path: str | Path) -> "RpmSchedule":
        """Load a schedule written by `to_json`, with what it was computed for.

        Parameters
        ----------
        path : str or Path
            The JSON file.

        Returns
        -------
        RpmSchedule
            The schedule; a malformed file raises ScheduleError.
        """
        try:
            data = json.loads(Path(path).read_text())
            return cls(np.array(data["t_s"], dtype=float), np.array(data["drum_speed_rad_s"], dtype=float),
                       Parameters.defaults().replace(**data["parameters"]), Limits().replace(**data["limits"]),
                       tuple(data.get("disabled_constraints", ())), ModelVariant.from_dict(data["model"]))
        except (OSError, KeyError, TypeError, ValueError) as exc:
            raise ScheduleError(f"{path}: not a schedule file ({exc})") from exc

    @classmethod
    def from_csv(cls, path: str | Path, params: Parameters, limits: Limits) -> "RpmSchedule":
        """A CSV table (engine rpm is authoritative; drum speed is recomputed through params' ratio).

        Parameters
        ----------
        path : str or Path
            The CSV file, header `CSV_HEADER`.
        params : Parameters
            The bridge it is to run on.
        limits : Limits
            The limits it is said to keep.

        Returns
        -------
        RpmSchedule
            The schedule; a malformed file raises ScheduleError.
        """
        try:
            with open(path, newline="") as handle:
                rows = list(csv.reader(handle))
            if tuple(rows[0]) != CSV_HEADER:
                raise ScheduleError(f"{path}: header must be {','.join(CSV_HEADER)}, got {','.join(rows[0])}")
            table = np.array(rows[1:], dtype=float)
        except (OSError, IndexError, ValueError) as exc:
            raise ScheduleError(f"{path}: not a schedule CSV ({exc})") from exc
        return cls(table[:, 0], drum_speed_from_engine_rpm(table[:, 1], params), params, limits)


@dataclass(frozen=True)
class EngineRpmSchedule:
    """An exported schedule followed open loop on any bridge: its engine rpm table, through that bridge's ratio.

    An automation commands the engine; a bridge with another transmission ratio turns the drum at another
    speed. A callable params -> SpeedTable, picklable for batches.

    Parameters
    ----------
    t_s : tuple of float
        Breakpoint times [s].
    engine_rpm : tuple of float
        Engine speed [rpm] at each breakpoint.
    cycle_s : float or None
        The automation's cycle [s]; each breakpoint is realised on the nearest tick (None: exactly). On the
        default schedule the 10 ms cycle moves the nominal figures by < 0.1 % (docs/sensitivity.md) and makes a
        run 3x faster: the simulator's integrator cache then holds every piece length of the table.
    """

    t_s: tuple[float, ...]
    engine_rpm: tuple[float, ...]
    cycle_s: float | None = 0.01

    @classmethod
    def of(cls, schedule: RpmSchedule, cycle_s: float | None = 0.01) -> "EngineRpmSchedule":
        """The engine table of an RpmSchedule.

        Parameters
        ----------
        schedule : RpmSchedule
            The exported schedule.
        cycle_s : float or None
            The automation's cycle [s] (None: breakpoints exactly).

        Returns
        -------
        EngineRpmSchedule
            Its engine-rpm table.
        """
        return cls(tuple(float(t) for t in schedule.t_s), tuple(float(n) for n in schedule.engine_rpm), cycle_s)

    def times_s(self) -> np.ndarray:
        """The breakpoints as the automation realises them (on its cycle's ticks).

        Returns
        -------
        ndarray
            Times [s]; breakpoints closer than one cycle raise ScheduleError.
        """
        t = np.array(self.t_s)
        if self.cycle_s is None:
            return t
        ticks = np.round(t / self.cycle_s) * self.cycle_s
        if np.any(np.diff(ticks) <= 0):
            raise ScheduleError(f"cycle_s [s]: the schedule has breakpoints closer than the {self.cycle_s} s cycle; "
                                "use cycle_s=None")
        return ticks

    def __call__(self, params: Parameters) -> SpeedTable:
        return SpeedTable(self.times_s(), drum_speed_from_engine_rpm(np.array(self.engine_rpm), params))
