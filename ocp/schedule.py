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

from .constraints import SWITCHABLE
from .limits import Limits

CSV_HEADER = ("t_s", "engine_rpm", "drum_speed_rad_s")


def write_csv(path: str | Path, header: tuple[str, ...], columns: tuple[np.ndarray, ...],
              formats: tuple[str, ...]) -> None:
    """Write columns as a CSV table: the header, then one row per entry, each column in its format.

    Parameters
    ----------
    path : str or Path
        The file written.
    header : tuple of str
        The column names.
    columns : tuple of ndarray
        The columns, of one length.
    formats : tuple of str
        Each column's format spec (e.g. ".6f").
    """
    with open(path, "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(header)
        for row in zip(*columns):
            writer.writerow([format(value, spec) for value, spec in zip(row, formats)])


class ScheduleError(InputError):
    """A schedule file is malformed or breaks the engine limits it claims."""


#: What a loaded schedule may differ from its limits and its other column by: the rounding of the files'
#: printed digits (t 1e-6 s, rpm 1e-4, drum speed 1e-9 rad/s) and IPOPT's tolerance on the bounds.
LOAD_TOLERANCE = 1e-3
AT_REST_RAD_S = 1e-6  # a drum slower than this is at rest (the files print 9 decimals)
MAX_DURATION_S = 3600.0  # a lowering takes about a minute: an hour-long schedule is a unit or file error


def _switches(names) -> tuple[str, ...]:
    """A file's switched-off constraints: a list of SWITCHABLE names (one name alone is taken as one)."""
    names = [names] if isinstance(names, str) else list(names)
    unknown = sorted(set(names) - set(SWITCHABLE))
    if unknown:
        raise ScheduleError(f"disabled_constraints: unknown constraint(s) {unknown}; switchable: {list(SWITCHABLE)}")
    return tuple(names)


@dataclass(frozen=True)
class RpmSchedule:
    """Engine rpm and drum speed at times t_s, linear in between, stopped after the last point.

    A followable schedule (`check_followable`: every loaded one) starts and ends with the drum at rest.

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

    def limit_breaches(self, tolerance: float = LOAD_TOLERANCE) -> list[str]:
        """Every way the schedule breaks what a drive may follow, with its row and the limit.

        Breaches: fewer than two points, a start or end with the drum turning (it stops at its last point), a
        duration above MAX_DURATION_S, a negative drum speed (hoisting), an engine rpm above the limits'
        engine_rpm_max or a ramp above their engine_rpm_rate_max (each beyond `tolerance`).

        Parameters
        ----------
        tolerance : float
            Relative tolerance [-] on the rpm and ramp limits.

        Returns
        -------
        list of str
            One message per breach ("row k: ..."), in the order above; empty if the schedule is followable.
        """
        rpm, speed, lim = self.engine_rpm, self.drum_speed_rad_s, self.limits
        if speed.size < 2:
            return [f"{speed.size} row(s); a schedule needs at least 2 (a start and an end)"]
        breaches = [f"row {row + 1}: drum_speed_rad_s {speed[row]:.6g} at its {label}; a schedule "
                    f"{'starts' if row == 0 else 'ends'} with the drum at rest (|speed| ≤ {AT_REST_RAD_S:g} rad/s)"
                    for row, label in ((0, "start"), (speed.size - 1, "end")) if abs(speed[row]) > AT_REST_RAD_S]
        if self.duration_s > MAX_DURATION_S:
            breaches.append(f"row {speed.size}: t_s {self.duration_s:.6g} s, longer than {MAX_DURATION_S:g} s")
        for bad, column, values, what in (
                (speed < -AT_REST_RAD_S, "drum_speed_rad_s", speed, "below 0: the drum would hoist the span"),
                (rpm > lim.engine_rpm_max * (1 + tolerance), "engine_rpm", rpm,
                 f"above engine_rpm_max = {lim.engine_rpm_max:g} rpm")):
            if np.any(bad):
                row = int(np.argmax(bad))
                breaches.append(f"row {row + 1}: {column} {values[row]:.6g} {what}")
        rate = np.abs(self.rpm_rate())
        over = rate > lim.engine_rpm_rate_max * (1 + tolerance)
        if np.any(over):
            row = int(np.argmax(over))
            breaches.append(f"rows {row + 1}-{row + 2}: engine rpm ramp {rate[row]:.6g} rpm/s above "
                            f"engine_rpm_rate_max = {lim.engine_rpm_rate_max:g} rpm/s")
        return breaches

    def check_followable(self, source: str = "schedule") -> "RpmSchedule":
        """Refuse what no drive should follow (`limit_breaches` at LOAD_TOLERANCE), naming the row and limit.

        Parameters
        ----------
        source : str
            Where the schedule came from (a file name), for the message.

        Returns
        -------
        RpmSchedule
            Itself; the first breach raises ScheduleError naming the source, the row (1 = the first data
            row) and the limit.
        """
        breaches = self.limit_breaches()
        if breaches:
            raise ScheduleError(f"{source}: {breaches[0]}")
        return self

    @staticmethod
    def _consistent(source: str, authoritative: str, drum_speed: np.ndarray, stated: np.ndarray, column: str,
                    scale: float) -> None:
        """The file's second column must say what its authoritative one says (within the printed digits)."""
        gap = np.abs(drum_speed - stated)
        bad = gap > LOAD_TOLERANCE * scale
        if np.any(bad):
            row = int(np.argmax(bad))
            raise ScheduleError(f"{source}: row {row + 1}: {column} {stated[row]:.9g} disagrees with {authoritative} "
                                f"(which gives {drum_speed[row]:.9g}); {authoritative} is the source of truth: "
                                f"correct or drop the edit")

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

    # --- files ---
    def to_csv(self, path: str | Path) -> None:
        """Write the table as CSV with the header `CSV_HEADER`: t_s, engine_rpm, drum_speed_rad_s.

        Parameters
        ----------
        path : str or Path
            The file written.
        """
        write_csv(path, CSV_HEADER, (self.t_s, self.engine_rpm, self.drum_speed_rad_s), (".6f", ".4f", ".9f"))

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
            The schedule; a malformed file, an engine_rpm that disagrees with drum_speed_rad_s (the source of
            truth) or a schedule no drive should follow (`check_followable`) raises ScheduleError.
        """
        try:
            text = Path(path).read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as exc:
            raise ScheduleError(f"{path}: cannot read the schedule file ({getattr(exc, 'strerror', None) or exc})") from exc
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise ScheduleError(f"{path}: not JSON ({exc.msg}, line {exc.lineno}); give the .json twin of an exported "
                                "schedule") from exc
        try:
            schedule = cls(np.array(data["t_s"], dtype=float), np.array(data["drum_speed_rad_s"], dtype=float),
                           Parameters.defaults().replace(**data["parameters"]), Limits().replace(**data["limits"]),
                           _switches(data.get("disabled_constraints", ())), ModelVariant.from_dict(data["model"]))
            stated_rpm = np.array(data["engine_rpm"], dtype=float)
        except (OSError, KeyError, TypeError, ValueError) as exc:
            raise ScheduleError(f"{path}: not a schedule file ({type(exc).__name__}: {exc})") from exc
        if stated_rpm.shape != schedule.t_s.shape:
            raise ScheduleError(f"{path}: engine_rpm has {stated_rpm.size} entries, t_s {schedule.t_s.size}")
        # drum_speed_rad_s is the source of truth of a JSON schedule; engine_rpm must agree with it
        cls._consistent(str(path), "drum_speed_rad_s", schedule.engine_rpm, stated_rpm, "engine_rpm",
                        max(schedule.limits.engine_rpm_max, 1.0))
        return schedule.check_followable(str(path))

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
            The schedule; a malformed file, or one no drive should follow (`check_followable`), raises
            ScheduleError naming the file, the row and the limit.
        """
        try:
            with open(path, newline="", encoding="utf-8") as handle:
                rows = list(csv.reader(handle))
        except (OSError, UnicodeDecodeError) as exc:
            raise ScheduleError(f"{path}: cannot read the schedule CSV ({exc})") from exc
        if not rows or tuple(rows[0]) != CSV_HEADER:
            got = ",".join(rows[0]) if rows else "an empty file"
            raise ScheduleError(f"{path}: row 0: header must be {','.join(CSV_HEADER)}, got {got}")
        if len(rows) < 3:
            raise ScheduleError(f"{path}: {len(rows) - 1} data row(s); a schedule needs at least 2")
        table = np.empty((len(rows) - 1, len(CSV_HEADER)))
        for i, row in enumerate(rows[1:], start=1):
            try:
                if len(row) != len(CSV_HEADER):
                    raise ValueError(f"{len(row)} values, expected {len(CSV_HEADER)}")
                table[i - 1] = [float(v) for v in row]
            except ValueError as exc:
                raise ScheduleError(f"{path}: row {i}: not a row of numbers ({exc})") from None
            if not np.all(np.isfinite(table[i - 1])):
                raise ScheduleError(f"{path}: row {i}: {','.join(row)} is not finite")
        t = table[:, 0]
        if t[0] != 0.0 or np.any(np.diff(t) <= 0):
            row = 1 if t[0] != 0.0 else int(np.argmax(np.diff(t) <= 0)) + 2
            raise ScheduleError(f"{path}: row {row}: t_s must start at 0 and increase strictly, got {t[row - 1]}")
        # engine_rpm is the source of truth of a CSV schedule; drum_speed_rad_s must agree with it
        drum = drum_speed_from_engine_rpm(table[:, 1], params)
        cls._consistent(str(path), "engine_rpm", drum, table[:, 2], "drum_speed_rad_s",
                        max(float(np.max(np.abs(drum))), AT_REST_RAD_S))
        return cls(t, drum, params, limits).check_followable(str(path))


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
