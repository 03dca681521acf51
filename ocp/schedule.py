"""RpmSchedule: the piecewise-linear engine-rpm table an automation upgrade loads, with what it was made for.

CSV holds the table (header t_s,engine_rpm,drum_speed_rad_s); JSON holds the table plus the parameters,
limits and model variant, so that loading it back and simulating reproduces the reported figures.
"""
from __future__ import annotations

import csv
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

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


def read_csv_table(path: str | Path, header: tuple[str, ...]) -> np.ndarray:
    """A schedule CSV's numbers: the header checked, then at least two rows of finite numbers, one per column.

    Parameters
    ----------
    path : str or Path
        The CSV file.
    header : tuple of str
        The header its first line must be.

    Returns
    -------
    ndarray
        The table, (rows, len(header)); an unreadable file, another header, fewer than two data rows, or a row
        that is short, long, not numbers or not finite raises ScheduleError naming the file and the row.
    """
    try:
        with open(path, newline="", encoding="utf-8") as handle:
            rows = list(csv.reader(handle))
    except (OSError, UnicodeDecodeError) as exc:
        raise ScheduleError(f"{path}: cannot read the schedule CSV ({exc})") from exc
    if not rows or tuple(rows[0]) != header:
        got = ",".join(rows[0]) if rows else "an empty file"
        raise ScheduleError(f"{path}: row 0: header must be {','.join(header)}, got {got}")
    if len(rows) < 3:
        raise ScheduleError(f"{path}: {len(rows) - 1} data row(s); a schedule needs at least 2")
    table = np.empty((len(rows) - 1, len(header)))
    for i, row in enumerate(rows[1:], start=1):
        try:
            if len(row) != len(header):
                raise ValueError(f"{len(row)} values, expected {len(header)}")
            table[i - 1] = [float(v) for v in row]
        except ValueError as exc:
            raise ScheduleError(f"{path}: row {i}: not a row of numbers ({exc})") from None
        if not np.all(np.isfinite(table[i - 1])):
            raise ScheduleError(f"{path}: row {i}: {','.join(row)} is not finite")
    return table


#: What a loaded schedule may differ from its limits and its other column by: the rounding of the files'
#: printed digits (t 1e-6 s, rpm 1e-4, drum speed 1e-9 rad/s) and IPOPT's tolerance on the bounds.
LOAD_TOLERANCE = 1e-3
AT_REST_RAD_S = 1e-6  # a drum slower than this is at rest (the files print 9 decimals)
MAX_DURATION_S = 3600.0  # a lowering takes about a minute: an hour-long schedule is a unit or file error


def row_name(index: int) -> str:
    """A table's row as a message names it: "row 1" is the first data row."""
    return f"row {index + 1}"


def rows_name(index: int) -> str:
    """A table's segment from row index + 1 to the next, as a message names it ("rows 1-2")."""
    return f"rows {index + 1}-{index + 2}"


def _first(bad: np.ndarray) -> int | None:
    """The index of the first True, or None."""
    return int(np.argmax(bad)) if np.any(bad) else None


def _above(values: np.ndarray, limit: float, tolerance: float, name: Callable[[int], str], what: str,
           limit_name: str, unit: str) -> list[str]:
    """The first value above limit · (1 + tolerance), as "<name>: <what with the value> above <limit_name> = ..."."""
    row = _first(values > limit * (1 + tolerance))
    return [] if row is None else [f"{name(row)}: {what.format(f'{values[row]:.6g}')} above {limit_name} = "
                                   f"{limit:g} {unit}"]


def rpm_breaches(engine_rpm: np.ndarray, limit_rpm: float, tolerance: float = LOAD_TOLERANCE,
                 name: Callable[[int], str] = row_name, limit_name: str = "engine_rpm_max") -> list[str]:
    """The first engine speed [rpm] above limit_rpm beyond a relative tolerance: one message, named, or none.

    Parameters
    ----------
    engine_rpm : ndarray
        Engine speeds [rpm].
    limit_rpm : float
        The limit [rpm] (a Limits' engine_rpm_max).
    tolerance : float
        Relative tolerance [-] on the limit.
    name : callable
        Index -> how the message names that entry (`row_name`).
    limit_name : str
        The limit's name in the message.

    Returns
    -------
    list of str
        ["row k: engine_rpm ... above engine_rpm_max = ... rpm"], or [].
    """
    return _above(engine_rpm, limit_rpm, tolerance, name, "engine_rpm {}", limit_name, "rpm")


def ramp_breaches(engine_rpm_rate: np.ndarray, limit_rpm_s: float, tolerance: float = LOAD_TOLERANCE,
                  name: Callable[[int], str] = rows_name, limit_name: str = "engine_rpm_rate_max") -> list[str]:
    """The first engine ramp [rpm/s], up or down, steeper than limit_rpm_s beyond a relative tolerance, or none.

    Parameters
    ----------
    engine_rpm_rate : ndarray
        Engine ramps [rpm/s], signed.
    limit_rpm_s : float
        The limit [rpm/s] (a Limits' engine_rpm_rate_max).
    tolerance : float
        Relative tolerance [-] on the limit.
    name : callable
        Index -> how the message names that segment (`rows_name`).
    limit_name : str
        The limit's name in the message.

    Returns
    -------
    list of str
        ["rows k-k+1: engine rpm ramp ... rpm/s above engine_rpm_rate_max = ... rpm/s"], or [].
    """
    return _above(np.abs(engine_rpm_rate), limit_rpm_s, tolerance, name, "engine rpm ramp {} rpm/s", limit_name,
                  "rpm/s")


def table_breaches(t_s: np.ndarray | None, drum_speed_rad_s: np.ndarray, params: Parameters, limits: Limits,
                   tolerance: float = LOAD_TOLERANCE, prefix: str = "") -> list[str]:
    """Where a drum-speed table breaks what the engine may do: hoisting, overspeed, and (on time) its ramp.

    The one check of a speed table against Limits, for every schedule a drive loads.

    Parameters
    ----------
    t_s : ndarray or None
        The rows' times [s], increasing; None for a table not on time (no ramp checked).
    drum_speed_rad_s : ndarray
        The drum speed at each row [rad/s].
    params : Parameters
        The bridge (its transmission ratio gives the engine rpm).
    limits : Limits
        The limits (engine_rpm_max, engine_rpm_rate_max).
    tolerance : float
        Relative tolerance [-] on the rpm and ramp limits.
    prefix : str
        What the rows are called in front of "row k" (e.g. "start ramp ").

    Returns
    -------
    list of str
        One message per kind of breach ("row k: ..."): a negative drum speed, an engine rpm above
        engine_rpm_max, a ramp above engine_rpm_rate_max; empty if the table keeps them.
    """
    rpm = engine_rpm_from_drum_speed(drum_speed_rad_s, params)
    breaches = []
    row = _first(drum_speed_rad_s < -AT_REST_RAD_S)
    if row is not None:
        breaches.append(f"{prefix}row {row + 1}: drum_speed_rad_s {drum_speed_rad_s[row]:.6g} below 0: the drum "
                        "would hoist the span")
    breaches += rpm_breaches(rpm, limits.engine_rpm_max, tolerance, lambda i: prefix + row_name(i))
    if t_s is not None:
        breaches += ramp_breaches(np.diff(rpm) / np.diff(t_s), limits.engine_rpm_rate_max, tolerance,
                                  lambda i: prefix + rows_name(i))
    return breaches


def check_columns_agree(source: str, authoritative: str, truth: np.ndarray, stated: np.ndarray, column: str,
                        scale: float) -> None:
    """A file's second column must say what its authoritative one says, within LOAD_TOLERANCE of scale.

    Parameters
    ----------
    source : str
        The file, for the message.
    authoritative : str
        The name of the column that is the source of truth.
    truth : ndarray
        The second column's values as the authoritative one gives them.
    stated : ndarray
        The second column's values as the file states them.
    column : str
        The second column's name.
    scale : float
        The magnitude the tolerance is relative to (the column's unit).

    Raises
    ------
    ScheduleError
        Naming the file and the first row that disagrees.
    """
    row = _first(np.abs(truth - stated) > LOAD_TOLERANCE * scale)
    if row is not None:
        raise ScheduleError(f"{source}: row {row + 1}: {column} {stated[row]:.9g} disagrees with {authoritative} "
                            f"(which gives {truth[row]:.9g}); {authoritative} is the source of truth: "
                            f"correct or drop the edit")


def check_stated_engine_rpm(source: str, engine_rpm: np.ndarray, stated: np.ndarray, scale_rpm: float,
                            counted: str = "t_s") -> None:
    """A JSON schedule's engine_rpm column must have a row per drum speed and say what the drum speed (its source
    of truth) gives, within LOAD_TOLERANCE of scale_rpm.

    Parameters
    ----------
    source : str
        The file, for the message.
    engine_rpm : ndarray
        The engine speeds [rpm] the drum speeds give.
    stated : ndarray
        The engine speeds [rpm] the file states.
    scale_rpm : float
        The magnitude [rpm] the tolerance is relative to (the limits' engine_rpm_max).
    counted : str
        The column whose length engine_rpm's must match, for the message.

    Raises
    ------
    ScheduleError
        Naming the file and the first row that disagrees.
    """
    if stated.shape != engine_rpm.shape:
        raise ScheduleError(f"{source}: engine_rpm has {stated.size} entries, {counted} {engine_rpm.size}")
    check_columns_agree(source, "drum_speed_rad_s", engine_rpm, stated, "engine_rpm", max(scale_rpm, 1.0))


def read_json_object(path: str | Path, what: str, hint: str) -> dict:
    """A schedule file's JSON object; an unreadable file, or one that is not a JSON object, raises ScheduleError.

    Parameters
    ----------
    path : str or Path
        The file.
    what : str
        What the file should be, for the message ("a schedule file").
    hint : str
        What to give instead of a file that is not JSON.

    Returns
    -------
    dict
        The file's object.
    """
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as exc:
        raise ScheduleError(f"{path}: cannot read the schedule file ({getattr(exc, 'strerror', None) or exc})") from exc
    except json.JSONDecodeError as exc:
        raise ScheduleError(f"{path}: not JSON ({exc.msg}, line {exc.lineno}); {hint}") from exc
    if not isinstance(data, dict):
        raise ScheduleError(f"{path}: not {what} (a JSON {type(data).__name__}, expected an object)")
    return data


class FollowableSchedule:
    """A schedule a drive may follow only if its `limit_breaches` (the subclass's) finds none."""

    def limit_breaches(self, tolerance: float = LOAD_TOLERANCE) -> list[str]:
        """Every way the schedule breaks what a drive may follow ("row k: ..."); empty if followable.

        Parameters
        ----------
        tolerance : float
            Relative tolerance [-] on the rpm and ramp limits.

        Returns
        -------
        list of str
            One message per breach.
        """
        raise NotImplementedError

    def check_followable(self, source: str = "schedule"):
        """Refuse what no drive should follow (`limit_breaches` at LOAD_TOLERANCE), naming the row and limit.

        Parameters
        ----------
        source : str
            Where the schedule came from (a file name), for the message.

        Returns
        -------
        FollowableSchedule
            Itself; the first breach raises ScheduleError naming the source, the row (1 = the first data
            row) and the limit.
        """
        breaches = self.limit_breaches()
        if breaches:
            raise ScheduleError(f"{source}: {breaches[0]}")
        return self


def _switches(names) -> tuple[str, ...]:
    """A file's switched-off constraints: a list of SWITCHABLE names (one name alone is taken as one)."""
    names = [names] if isinstance(names, str) else list(names)
    unknown = sorted(set(names) - set(SWITCHABLE))
    if unknown:
        raise ScheduleError(f"disabled_constraints: unknown constraint(s) {unknown}; switchable: {list(SWITCHABLE)}")
    return tuple(names)


@dataclass(frozen=True)
class RpmSchedule(FollowableSchedule):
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
        speed = self.drum_speed_rad_s
        if speed.size < 2:
            return [f"{speed.size} row(s); a schedule needs at least 2 (a start and an end)"]
        breaches = [f"row {row + 1}: drum_speed_rad_s {speed[row]:.6g} at its {label}; a schedule "
                    f"{'starts' if row == 0 else 'ends'} with the drum at rest (|speed| ≤ {AT_REST_RAD_S:g} rad/s)"
                    for row, label in ((0, "start"), (speed.size - 1, "end")) if abs(speed[row]) > AT_REST_RAD_S]
        if self.duration_s > MAX_DURATION_S:
            breaches.append(f"row {speed.size}: t_s {self.duration_s:.6g} s, longer than {MAX_DURATION_S:g} s")
        return breaches + table_breaches(self.t_s, speed, self.params, self.limits, tolerance)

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
        data = read_json_object(path, "a schedule file", "give the .json twin of an exported schedule")
        try:
            schedule = cls(np.array(data["t_s"], dtype=float), np.array(data["drum_speed_rad_s"], dtype=float),
                           Parameters.defaults().replace(**data["parameters"]), Limits().replace(**data["limits"]),
                           _switches(data.get("disabled_constraints", ())), ModelVariant.from_dict(data["model"]))
            stated_rpm = np.array(data["engine_rpm"], dtype=float)
        except (OSError, KeyError, TypeError, ValueError) as exc:
            raise ScheduleError(f"{path}: not a schedule file ({type(exc).__name__}: {exc})") from exc
        check_stated_engine_rpm(str(path), schedule.engine_rpm, stated_rpm, schedule.limits.engine_rpm_max)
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
        table = read_csv_table(path, CSV_HEADER)
        t = table[:, 0]
        if t[0] != 0.0 or np.any(np.diff(t) <= 0):
            row = 1 if t[0] != 0.0 else int(np.argmax(np.diff(t) <= 0)) + 2
            raise ScheduleError(f"{path}: row {row}: t_s must start at 0 and increase strictly, got {t[row - 1]}")
        # engine_rpm is the source of truth of a CSV schedule; drum_speed_rad_s must agree with it
        drum = drum_speed_from_engine_rpm(table[:, 1], params)
        check_columns_agree(str(path), "engine_rpm", drum, table[:, 2], "drum_speed_rad_s",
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
        The automation's cycle [s]; each breakpoint is realised on the nearest tick, at the table's value there (None: exactly). On the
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
        """The breakpoints as the automation realises them: each on its nearest tick, the last on the next one.

        The last breakpoint goes to the tick at or after it, so the drum is at rest there.

        Returns
        -------
        ndarray
            Times [s]; breakpoints closer than one cycle raise ScheduleError.
        """
        t = np.array(self.t_s)
        if self.cycle_s is None:
            return t
        ticks = np.round(t / self.cycle_s) * self.cycle_s
        ticks[-1] = np.ceil(t[-1] / self.cycle_s - 1e-9) * self.cycle_s
        if np.any(np.diff(ticks) <= 0):
            raise ScheduleError(f"cycle_s [s]: the schedule has breakpoints closer than the {self.cycle_s} s cycle; "
                                "use cycle_s=None")
        return ticks

    def rpm_on_ticks(self) -> np.ndarray:
        """The engine rpm [rpm] at `times_s`: the table's own value at each tick.

        So no segment between two ticks ramps faster than the table does (moving a breakpoint's value to another
        time would).

        Returns
        -------
        ndarray
            Engine speed [rpm] at each of `times_s`.
        """
        return np.interp(self.times_s(), np.array(self.t_s), np.array(self.engine_rpm))

    def __call__(self, params: Parameters) -> SpeedTable:
        return SpeedTable(self.times_s(), drum_speed_from_engine_rpm(self.rpm_on_ticks(), params))
