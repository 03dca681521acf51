"""The cases a robustness study runs on many bridges, and the outputs of one run.

A case is a named drive: a picklable callable params -> drum-speed input (a `SpeedTable` or a
`FeedbackLaw`) — the paper's constant rpm (`dynamics.ConstantRpm`), an exported schedule followed open loop
in engine rpm (`ocp.EngineRpmSchedule`), or that schedule through the hydraulic drive with the damping
controller (`DampedSchedule`). Every case runs on `DEFAULT_VARIANT`, the model ocp/ optimises.

Outputs of one run (`evaluate`), SI units:

- lowering_time_s: when the span's centroid line is horizontal. For a drive that runs until then (the
  constant-rpm baseline) it is the simulator's end event; for a drive that stops the drum itself (a
  schedule) `ocp.ScheduleRun.lowering_time_s`: the first crossing, or the drum stop if the span is then
  within `ocp.END_ANGLE_TOLERANCE_RAD` of it; None (an overrun) if it never gets there within TAIL_S.
- peak_tension_N, min_tension_N: cable tension over the run to the end (baseline), or to
  `ocp.SWAY_WINDOW_S` past the drum stop (a schedule, as ocp's verification reads it).
- residual_sway_rad: span-angle sway left when the drum stops: for the baseline the drum is stopped dead
  at the end (`dynamics.abrupt_stop`, 3 s held), for a schedule `ocp.ScheduleRun.residual_sway_rad`.
- slack: the cable would be in compression (linear tension < 0) somewhere on that window.
- peak_tension_time_s, min_tension_time_s: when the extremes occur.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from controllers.actuators import HYDRAULIC
from controllers.damped_drive import DampedDrive
from controllers.damping import GainSchedule, design_schedule
from controllers.linearise import Linearizer
from dynamics.drive import ConstantRpm, FeedbackLaw, SpeedTable
from dynamics.model import DEFAULT_VARIANT, state
from dynamics.parameters import Parameters
from dynamics.simulate import Simulator, Tolerances
from dynamics.stops import abrupt_stop
from ocp.evaluation import run_schedule
from ocp.run_check import tension_figures
from ocp.schedule import EngineRpmSchedule, RpmSchedule

__all__ = ["OUTPUTS", "OUTPUT_LABELS", "OVERRUN_FACTOR", "TAIL_S", "BASELINE_RPM", "CONTROLLER_CYCLE_S", "Case",
           "CaseTask", "DampedSchedule", "baseline_case", "schedule_cases", "evaluate"]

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
    """A named drive, the unit a robustness study runs on many bridges.

    Parameters
    ----------
    name : str
        The case's name (a key of the study's results).
    build_drive : callable
        params -> the drum-speed input (`SpeedTable` or `FeedbackLaw`) on that bridge; picklable.
    description : str
        What the drive is, for reports.
    stops_drum : bool
        The drive brings the drum to rest itself (a schedule); otherwise the drum runs until the span is
        horizontal and is then stopped dead.
    horizon_s : float or None
        How long to simulate [s]; None: the last breakpoint + TAIL_S for a table that stops the drum,
        else HORIZON_S.
    """

    name: str
    build_drive: Callable[[Parameters], Drive]
    description: str
    stops_drum: bool
    horizon_s: float | None = None

    def horizon_for(self, drive: Drive) -> float:
        """How long a run of this case's drive is simulated.

        Parameters
        ----------
        drive : SpeedTable or FeedbackLaw
            The drive built for one bridge.

        Returns
        -------
        float
            The horizon [s].
        """
        if self.horizon_s is not None:
            return self.horizon_s
        if self.stops_drum and isinstance(drive, SpeedTable):
            return float(drive.t_s[-1]) + TAIL_S
        return HORIZON_S


def baseline_case(engine_rpm: float = BASELINE_RPM) -> Case:
    """The paper's drive: constant engine rpm, the drum stopped dead when the span is horizontal.

    Parameters
    ----------
    engine_rpm : float
        The constant engine speed [rpm].

    Returns
    -------
    Case
        ``baseline_<rpm>rpm``, through each bridge's transmission ratio.
    """
    return Case(f"baseline_{engine_rpm:.0f}rpm", ConstantRpm(engine_rpm), stops_drum=False,
                description=f"constant {engine_rpm:.0f} engine rpm from t = 0 (the paper's drive), drum stopped "
                            "dead when the span is horizontal")


@dataclass(frozen=True)
class DampedSchedule:
    """The schedule as the nominal drum-speed command of the hydraulic drive with the damping controller.

    The gain schedule was designed on the nominal bridge; arrays are tuples, so the drive is picklable. A
    callable params -> `FeedbackLaw`.

    Parameters
    ----------
    schedule : EngineRpmSchedule
        The engine-rpm table followed.
    omega_rad : tuple of float
        Span angles [rad] of the gain schedule's breakpoints.
    gain_rad_s_per_N : tuple of float
        Tension-feedback gain [rad/s per N] at each breakpoint.
    washout_rad_s : tuple of float
        Washout corner frequency [rad/s] at each breakpoint.
    """

    schedule: EngineRpmSchedule
    omega_rad: tuple[float, ...]
    gain_rad_s_per_N: tuple[float, ...]
    washout_rad_s: tuple[float, ...]

    def __call__(self, params: Parameters) -> FeedbackLaw:
        table = self.schedule(params)
        gains = GainSchedule(np.array(self.omega_rad), np.array(self.gain_rad_s_per_N), np.array(self.washout_rad_s))
        sim = Simulator(params, DEFAULT_VARIANT)
        t_fine = np.arange(0.0, table.t_s[-1] + 2 * CONTROLLER_CYCLE_S, DampedDrive.sample_time_s / 5)
        speed = np.interp(t_fine, table.t_s, table.drum_speed_rad_s, right=0.0)
        angle = state(sim.start.state, "drum_angle_rad") + np.concatenate(
            [[0.0], np.cumsum(0.5 * (speed[1:] + speed[:-1]) * np.diff(t_fine))])
        return DampedDrive(sim, HYDRAULIC, lambda t: float(np.interp(t, t_fine, speed, right=0.0)), gains,
                           nominal_angle_rad=lambda t: float(np.interp(t, t_fine, angle))).feedback_law()


def schedule_cases(schedule: RpmSchedule, *, source: str = "", cycle_s: float | None = CONTROLLER_CYCLE_S,
                   with_controller: bool = False) -> list[Case]:
    """The cases built on a minimum-time schedule: followed open loop, and through the damping controller.

    Parameters
    ----------
    schedule : RpmSchedule
        The minimum-time schedule.
    source : str
        Where the schedule comes from, for the description.
    cycle_s : float or None
        The automation's cycle [s] its breakpoints fall on (None: exactly).
    with_controller : bool
        Also the case of the schedule through the hydraulic drive with the damping controller, designed now
        on the schedule's bridge.

    Returns
    -------
    list of Case
        ``min_time_open_loop`` and, with_controller, ``min_time_damping_controller``.
    """
    cycle = f"on a {cycle_s * 1e3:g} ms cycle" if cycle_s else "exactly"
    followed = EngineRpmSchedule.of(schedule, cycle_s)
    what = (f"minimum-time schedule (engine rpm ≤ {schedule.limits.engine_rpm_max:.0f}, {schedule.duration_s:.2f} s"
            f"{', ' + source if source else ''})")
    cases = [Case("min_time_open_loop", followed, stops_drum=True,
                  description=f"{what} followed open loop in engine rpm, {cycle}; the drum stops at its end")]
    if with_controller:
        top_speed = float(np.max(schedule.drum_speed_rad_s))
        gains, _ = design_schedule(Linearizer(schedule.params), top_speed, HYDRAULIC)
        drive = DampedSchedule(followed, tuple(gains.omega_rad), tuple(gains.gain_rad_s_per_N),
                               tuple(gains.washout_rad_s))
        cases.append(Case("min_time_damping_controller", drive, stops_drum=True,
                          horizon_s=schedule.duration_s + TAIL_S,
                          description=f"{what} as the command of the hydraulic drive with the gain-scheduled "
                                      "damping controller (designed on the nominal bridge)"))
    return cases


def evaluate(case: Case, params: Parameters, tolerances: Tolerances = Tolerances()) -> dict:
    """Simulate one case on one parameter set; the outputs of the module docstring (None where undefined).

    Parameters
    ----------
    case : Case
        The drive.
    params : Parameters
        The bridge.
    tolerances : Tolerances
        Integrator tolerances.

    Returns
    -------
    dict
        lowering_time_s, reached_end, peak_tension_N, peak_tension_time_s, min_tension_N, min_tension_time_s,
        min_tension_linear_N, slack, residual_sway_rad (SI units; None where undefined).
    """
    drive = case.build_drive(params)
    horizon = case.horizon_for(drive)
    sim = Simulator(params, DEFAULT_VARIANT, tolerances=tolerances)
    if not case.stops_drum:
        tr = sim.run(drive, t_max_s=horizon)
        sway = abrupt_stop(sim, tr.states[-1]).sway_amplitude_rad
        return _figures(tr.t_s[-1] if tr.reached_end else None, tr, slice(None), sway)
    run = run_schedule(sim, drive, horizon)
    return _figures(run.lowering_time_s, run.trajectory, run.window, run.residual_sway_rad)


def _figures(lowering_time: float | None, trajectory, window: slice, sway: float | None) -> dict:
    figures = tension_figures(trajectory, window)
    return {"lowering_time_s": None if lowering_time is None else float(lowering_time),
            "reached_end": lowering_time is not None,
            **{k: figures[k] for k in ("peak_tension_N", "peak_tension_time_s", "min_tension_N", "min_tension_time_s",
                                       "min_tension_linear_N", "slack")},
            "residual_sway_rad": None if sway is None else float(sway)}


@dataclass(frozen=True)
class CaseTask:
    """A batch task: evaluate a case on the base parameters with an item's "overrides" (picklable).

    A callable item -> outputs (`evaluate`'s), as `analysis.run_batch` takes it.

    Parameters
    ----------
    case : Case
        The drive.
    base : Parameters
        The nominal bridge the overrides change.
    tolerances : Tolerances
        Integrator tolerances.
    """

    case: Case
    base: Parameters
    tolerances: Tolerances = Tolerances()

    def __call__(self, item: dict) -> dict:
        return evaluate(self.case, self.base.replace(**item["overrides"]), self.tolerances)
