"""The cases a sensitivity study runs, and the outputs of one simulated lowering.

A case is a drive: a callable that builds the drum-speed input (a `SpeedTable` or a `FeedbackLaw`) for
given parameters, registered under a name with `register_case` (the schedule with the damping
controller is one: `DampedSchedule`, a callable params -> FeedbackLaw). Every case runs on the model ocp/ optimises: the consistent, unilateral cable.

Outputs of one run (`evaluate`), SI units:

- lowering_time_s: when the span's centroid line is horizontal. For a drive that runs until then (the
  constant-rpm baseline) it is the simulator's end event. For a drive that stops the drum itself (a
  schedule) it is the first time θ reaches the end angle, or the drum stop if the span is then within
  `END_ANGLE_TOLERANCE_RAD` of it (ocp/'s verification tolerance); the run goes on to `TAIL_S` past the
  drive's end, and a span that never gets there is `reached_end = False` (an overrun).
- peak_tension_N, min_tension_N: cable tension over the run to the end (baseline), or to
  `SWAY_WINDOW_S` past the drum stop (a schedule, as ocp/'s verification reads it, the stop included).
- residual_sway_rad: span-angle sway left when the drum stops: for the baseline the drum is stopped dead
  at the end (`dynamics.stops.abrupt_stop`, 3 s held), for a schedule half the peak-to-peak span angle
  over `SWAY_WINDOW_S` after its own stop.
- slack: the cable would be in compression (linear tension < 0) somewhere on that window.
- peak_tension_time_s, min_tension_time_s: when the extremes occur (the peak is the static tension of
  the start, t = 0, for every drive that starts from rest or steps the drum speed down from it).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from dynamics.drive import FeedbackLaw, SpeedTable, drum_speed_from_engine_rpm
from dynamics.parameters import Parameters
from dynamics.simulate import Simulator, Tolerances
from dynamics.stops import abrupt_stop
from ocp.lowering import END_ANGLE_TOLERANCE_RAD, SWAY_WINDOW_S
from controllers.actuators import HYDRAULIC
from controllers.closed_loop import DampedDrive
from controllers.damping import GainSchedule, design_schedule
from controllers.linearise import Linearizer
from ocp.schedule import RpmSchedule

MODEL = {"cable": "consistent", "unilateral": True}
OUTPUTS: tuple[str, ...] = ("lowering_time_s", "peak_tension_N", "min_tension_N", "residual_sway_rad")
OUTPUT_LABELS = {"lowering_time_s": "lowering time", "peak_tension_N": "peak tension",
                 "min_tension_N": "minimum tension", "residual_sway_rad": "residual oscillation (sway)"}
OVERRUN_FACTOR = 1.05  # a lowering overruns when it takes longer than 1.05 × the case's nominal time
TAIL_S = 30.0  # a drive that stops the drum is followed this long past its last breakpoint
HORIZON_S = 400.0  # a drive that runs until the end event is given at most this long
BASELINE_RPM = 1400.0
CONTROLLER_CYCLE_S = 0.01  # an automation's cycle: a followed schedule's breakpoints fall on its ticks

Drive = SpeedTable | FeedbackLaw


@dataclass(frozen=True)
class Case:
    """A named drive. stops_drum: the drive brings the drum to rest itself (a schedule); otherwise the
    drum runs until the span is horizontal and is then stopped dead. horizon_s: how long to simulate
    (default: the last breakpoint + TAIL_S for a table that stops the drum, else HORIZON_S)."""

    name: str
    build_drive: Callable[[Parameters], Drive]
    description: str
    stops_drum: bool
    horizon_s: float | None = None

    def horizon_for(self, drive: Drive) -> float:
        if self.horizon_s is not None:
            return self.horizon_s
        if self.stops_drum and isinstance(drive, SpeedTable):
            return float(drive.t_s[-1]) + TAIL_S
        return HORIZON_S


CASES: dict[str, Case] = {}
#: cases a study may leave out, with the reason the report gives when it does
PENDING: dict[str, str] = {
    "min_time_damping_controller": "not run: give --with-controller. The schedule through the hydraulic drive "
                                   "with the damping controller is a 200 Hz sampled feedback simulation, ≈3 s a "
                                   "run: ≈15 min with --quick, ≈2 h at the full sample sizes on two cores",
}


def register_case(name: str, build_drive: Callable[[Parameters], Drive], *, description: str,
                  stops_drum: bool, horizon_s: float | None = None) -> Case:
    """Register a case: a callable that builds the drive for given parameters (picklable, for Dask)."""
    case = Case(name, build_drive, description, stops_drum, horizon_s)
    CASES[name] = case
    return case


@dataclass(frozen=True)
class ConstantRpm:
    """The paper's drive: the engine at constant rpm from t = 0, through the bridge's transmission ratio."""

    engine_rpm: float

    def __call__(self, params: Parameters) -> SpeedTable:
        return SpeedTable.constant(drum_speed_from_engine_rpm(self.engine_rpm, params))


@dataclass(frozen=True)
class EngineRpmSchedule:
    """An exported schedule followed open loop: its engine rpm table, through the bridge's transmission ratio
    (an automation commands the engine; a bridge with another ratio turns the drum at another speed).

    cycle_s: the automation's cycle; each breakpoint is realised on the nearest tick (None: exactly). On the
    default schedule the 10 ms cycle moves the nominal figures by < 0.1 % (docs/sensitivity.md) and makes a
    run 3x faster: the simulator's integrator cache then holds every piece length of the table.
    """

    t_s: tuple[float, ...]
    engine_rpm: tuple[float, ...]
    cycle_s: float | None = CONTROLLER_CYCLE_S

    @classmethod
    def of(cls, schedule: RpmSchedule, cycle_s: float | None = CONTROLLER_CYCLE_S) -> "EngineRpmSchedule":
        return cls(tuple(float(t) for t in schedule.t_s), tuple(float(n) for n in schedule.engine_rpm), cycle_s)

    def times_s(self) -> np.ndarray:
        t = np.array(self.t_s)
        if self.cycle_s is None:
            return t
        ticks = np.round(t / self.cycle_s) * self.cycle_s
        if np.any(np.diff(ticks) <= 0):
            raise ValueError(f"the schedule has breakpoints closer than the {self.cycle_s} s cycle; use cycle_s=None")
        return ticks

    def __call__(self, params: Parameters) -> SpeedTable:
        return SpeedTable(self.times_s(), drum_speed_from_engine_rpm(np.array(self.engine_rpm), params))


BASELINE = register_case("baseline_1400rpm", ConstantRpm(BASELINE_RPM), stops_drum=False,
                         description=f"constant {BASELINE_RPM:.0f} engine rpm from t = 0 (the paper's drive), "
                                     "drum stopped dead when the span is horizontal")


@dataclass(frozen=True)
class DampedSchedule:
    """The schedule as the nominal drum-speed command of the hydraulic drive with the damping controller,
    whose gain schedule was designed on the nominal bridge (arrays as tuples: picklable)."""

    schedule: EngineRpmSchedule
    omega_rad: tuple[float, ...]
    gain_rad_s_per_N: tuple[float, ...]
    washout_rad_s: tuple[float, ...]

    def __call__(self, params: Parameters) -> FeedbackLaw:
        table = self.schedule(params)
        gains = GainSchedule(np.array(self.omega_rad), np.array(self.gain_rad_s_per_N), np.array(self.washout_rad_s))
        sim = Simulator(params, MODEL["cable"], unilateral=MODEL["unilateral"])
        t_fine = np.arange(0.0, table.t_s[-1] + 2 * CONTROLLER_CYCLE_S, DampedDrive.sample_time_s / 5)
        speed = np.interp(t_fine, table.t_s, table.drum_speed_rad_s, right=0.0)
        angle = sim.start.state[8] + np.concatenate([[0.0], np.cumsum(0.5 * (speed[1:] + speed[:-1]) * np.diff(t_fine))])
        return DampedDrive(sim, HYDRAULIC, lambda t: float(np.interp(t, t_fine, speed, right=0.0)), gains,
                           nominal_angle_rad=lambda t: float(np.interp(t, t_fine, angle))).feedback_law()


def register_schedule_cases(schedule: RpmSchedule, *, source: str = "", cycle_s: float | None = CONTROLLER_CYCLE_S,
                            with_controller: bool = False) -> list[Case]:
    """The cases built on a minimum-time schedule: followed open loop, and (with_controller) through the
    hydraulic drive with the damping controller."""
    cycle = f"on a {cycle_s * 1e3:g} ms cycle" if cycle_s else "exactly"
    followed = EngineRpmSchedule.of(schedule, cycle_s)
    what = (f"minimum-time schedule (engine rpm ≤ {schedule.limits.engine_rpm_max:.0f}, {schedule.duration_s:.2f} s"
            f"{', ' + source if source else ''})")
    cases = [register_case("min_time_open_loop", followed, stops_drum=True,
                           description=f"{what} followed open loop in engine rpm, {cycle}; the drum stops at its end")]
    if with_controller:
        top_speed = float(np.max(schedule.drum_speed_rad_s))
        gains, _ = design_schedule(Linearizer(schedule.params), top_speed, HYDRAULIC)
        drive = DampedSchedule(followed, tuple(gains.omega_rad), tuple(gains.gain_rad_s_per_N),
                               tuple(gains.washout_rad_s))
        cases.append(register_case("min_time_damping_controller", drive, stops_drum=True,
                                   horizon_s=schedule.duration_s + TAIL_S,
                                   description=f"{what} as the command of the hydraulic drive with the gain-scheduled "
                                               "damping controller (designed on the nominal bridge)"))
    return cases


def evaluate(case: Case, params: Parameters, tolerances: Tolerances = Tolerances()) -> dict:
    """Simulate one case on one parameter set; the outputs of the module docstring (None where undefined)."""
    drive = case.build_drive(params)
    horizon = case.horizon_for(drive)
    if not case.stops_drum:
        sim = Simulator(params, MODEL["cable"], unilateral=MODEL["unilateral"], tolerances=tolerances)
        tr = sim.run(drive, t_max_s=horizon)
        sway = abrupt_stop(sim, tr.states[-1]).sway_amplitude_rad
        return _figures(tr.t_s[-1] if tr.reached_end else None, tr.t_s, tr.tension_N, tr.outputs["tension_linear_N"],
                        sway)
    free = Simulator(params.replace(end_centroid_angle_rad=-0.5), MODEL["cable"], unilateral=MODEL["unilateral"],
                     tolerances=tolerances)
    tr = free.run(drive, t_max_s=horizon)
    t, theta = tr.t_s, tr.outputs["centroid_angle_rad"] - params.end_centroid_angle_rad
    speed = np.abs(tr.drum_speed_rad_s)
    moving = np.nonzero(speed > 1e-6 * max(float(speed.max()), 1e-12))[0]
    stop = int(moving[-1]) + 1 if moving.size and moving[-1] + 1 < t.size else None
    candidates = []
    below = np.nonzero(theta <= 0.0)[0]
    if below.size:
        k = int(below[0])
        candidates.append(t[k] if k == 0 else t[k - 1] + (t[k] - t[k - 1]) * theta[k - 1] / (theta[k - 1] - theta[k]))
    if stop is not None and abs(theta[stop]) <= END_ANGLE_TOLERANCE_RAD:
        candidates.append(t[stop])
    window = slice(0, t.size) if stop is None else slice(0, int(np.searchsorted(t, t[stop] + SWAY_WINDOW_S)) + 1)
    omega = tr["omega_rad"]
    sway = 0.5 * float(np.ptp(omega[stop:window.stop])) if stop is not None else None
    return _figures(min(candidates) if candidates else None, t[window], tr.tension_N[window],
                    tr.outputs["tension_linear_N"][window], sway)


def _figures(lowering_time: float | None, t: np.ndarray, tension: np.ndarray, tension_linear: np.ndarray,
             sway: float | None) -> dict:
    return {"lowering_time_s": None if lowering_time is None else float(lowering_time),
            "reached_end": lowering_time is not None,
            "peak_tension_N": float(np.max(tension)), "peak_tension_time_s": float(t[np.argmax(tension)]),
            "min_tension_N": float(np.min(tension)), "min_tension_time_s": float(t[np.argmin(tension)]),
            "min_tension_linear_N": float(np.min(tension_linear)), "slack": bool(np.any(tension_linear < 0.0)),
            "residual_sway_rad": None if sway is None else float(sway)}


@dataclass(frozen=True)
class CaseTask:
    """A batch task: evaluate a case on the base parameters with an item's "overrides" (picklable)."""

    case: Case
    base: Parameters
    tolerances: Tolerances = Tolerances()

    def __call__(self, item: dict) -> dict:
        return evaluate(self.case, self.base.replace(**item["overrides"]), self.tolerances)
