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
    """Engine rpm and drum speed at times t_s, linear in between, zero after the last point."""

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
        return engine_rpm_from_drum_speed(self.drum_speed_rad_s, self.params)

    @property
    def duration_s(self) -> float:
        return float(self.t_s[-1])

    def speed_table(self) -> SpeedTable:
        """The drum-speed profile the simulator follows."""
        return SpeedTable(self.t_s, self.drum_speed_rad_s)

    def rpm_rate(self) -> np.ndarray:
        """Engine rpm rate on each segment [rpm/s]."""
        return np.diff(self.engine_rpm) / np.diff(self.t_s)

    def below_idle_intervals(self) -> list[tuple[float, float]]:
        """Time spans where the engine would have to run below idle (a slipping clutch or a hydraulic drive)."""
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
        """Where the schedule leaves the engine's range or ramp (beyond a relative tolerance)."""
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
        with open(path, "w", newline="") as handle:
            writer = csv.writer(handle)
            writer.writerow(CSV_HEADER)
            for row in zip(self.t_s, self.engine_rpm, self.drum_speed_rad_s):
                writer.writerow([f"{row[0]:.6f}", f"{row[1]:.4f}", f"{row[2]:.9f}"])

    def to_json(self, path: str | Path) -> None:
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
        try:
            data = json.loads(Path(path).read_text())
            return cls(np.array(data["t_s"], dtype=float), np.array(data["drum_speed_rad_s"], dtype=float),
                       Parameters.defaults().replace(**data["parameters"]), Limits().replace(**data["limits"]),
                       tuple(data.get("disabled_constraints", ())), ModelVariant.from_dict(data["model"]))
        except (OSError, KeyError, TypeError, ValueError) as exc:
            raise ScheduleError(f"{path}: not a schedule file ({exc})") from exc

    @classmethod
    def from_csv(cls, path: str | Path, params: Parameters, limits: Limits) -> "RpmSchedule":
        """A CSV table (engine rpm is authoritative; drum speed is recomputed through params' ratio)."""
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
    """An exported schedule followed open loop on any bridge: its engine rpm table, through that bridge's
    transmission ratio (an automation commands the engine; a bridge with another ratio turns the drum at
    another speed). A callable params -> SpeedTable, picklable for batches.

    cycle_s: the automation's cycle; each breakpoint is realised on the nearest tick (None: exactly). On the
    default schedule the 10 ms cycle moves the nominal figures by < 0.1 % (docs/sensitivity.md) and makes a
    run 3x faster: the simulator's integrator cache then holds every piece length of the table.
    """

    t_s: tuple[float, ...]
    engine_rpm: tuple[float, ...]
    cycle_s: float | None = 0.01

    @classmethod
    def of(cls, schedule: RpmSchedule, cycle_s: float | None = 0.01) -> "EngineRpmSchedule":
        """The engine table of an RpmSchedule."""
        return cls(tuple(float(t) for t in schedule.t_s), tuple(float(n) for n in schedule.engine_rpm), cycle_s)

    def times_s(self) -> np.ndarray:
        """The breakpoints as the automation realises them (on its cycle's ticks)."""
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
