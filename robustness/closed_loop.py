"""The closed-loop comparison on many bridges: the optimum followed open loop on time, against the automation
on measured signals (the angle-indexed schedule on the engine path and on the hydraulic drive with its
damping loop). One batch task per bridge and case; its figures are what an automation must guarantee.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from controllers import (ENGINE, HYDRAULIC, AngleSchedule, AutomationDrive, GainSchedule, design_schedule,
                         verify_automation)
from controllers.linearise import Linearizer
from dynamics.parameters import Parameters
from dynamics.simulate import Simulator
from ocp import (SWAY_WINDOW_S, EngineRpmSchedule, LoweringSolution, MinimumTimeLowering, ScheduleRun, Verification,
                 run_schedule)

from .cases import CONTROLLER_CYCLE_S

__all__ = ["CLOSED_LOOP_CASES", "LANDING_RAD", "ClosedLoopTask", "closed_loop_tasks"]

#: The automation's landing requirement: the span within ±0.1° of horizontal with the drum stopped.
LANDING_RAD = math.radians(0.1)
CLOSED_LOOP_CASES = {
    "time_schedule": "the optimum's engine-rpm table followed open loop on time (10 ms cycle), ideal drive",
    "angle_engine": "the angle-indexed schedule on measured signals, engine path (0.35 s lag)",
    "angle_hydraulic": "the angle-indexed schedule on measured signals, hydraulic drive with the damping loop",
}


@dataclass(frozen=True)
class ClosedLoopTask:
    """A batch task: one case on one bridge; item {"overrides": {...}, "seed": int (the instruments' noise)}.

    Returns landed (within LANDING_RAD with the drum stopped), end_error_rad, stopped, lowering_time_s (None
    if not landed), residual_sway_rad, sway_ok, slack, overload_ok, tension_ok, peak_tension_N,
    overload_N (the largest |T − T_static|), failed (the limits broken).

    Parameters
    ----------
    case : str
        A key of CLOSED_LOOP_CASES.
    base : Parameters
        The nominal bridge the overrides change.
    schedule : EngineRpmSchedule
        The optimum's table (for "time_schedule").
    angle : AngleSchedule
        The angle-indexed schedule (for the automation cases).
    gains : GainSchedule
        The damping loop's gains (for "angle_hydraulic").
    """

    case: str
    base: Parameters
    schedule: EngineRpmSchedule
    angle: AngleSchedule
    gains: GainSchedule

    def simulate(self, item: dict) -> tuple[ScheduleRun, Verification]:
        """The case's run on the item's bridge and its verification.

        Parameters
        ----------
        item : dict
            {"overrides": {...}, "seed": int}.

        Returns
        -------
        tuple of ScheduleRun and Verification
            The run and every constraint's report on it.
        """
        params = self.base.replace(**item["overrides"])
        sim = Simulator(params)
        if self.case == "time_schedule":
            table = self.schedule(params)
            run = run_schedule(sim, table, float(table.t_s[-1]) + SWAY_WINDOW_S)
            return run, MinimumTimeLowering(params, self.angle.limits).verify_run(run, float(table.t_s[-1]), [])
        actuator, gains = (ENGINE, None) if self.case == "angle_engine" else (HYDRAULIC, self.gains)
        return verify_automation(AutomationDrive(sim, self.angle, actuator, gains=gains, seed=int(item["seed"])))

    def __call__(self, item: dict) -> dict:
        run, verification = self.simulate(item)
        worst = verification.worst
        end = worst["end_reached"].worst_value
        stopped = run.stop_time_s is not None
        landed = stopped and math.isfinite(end) and abs(end) <= LANDING_RAD
        window = run.window
        tr = run.trajectory
        return {"landed": bool(landed), "end_error_rad": float(end) if math.isfinite(end) else None,
                "stopped": bool(stopped), "lowering_time_s": run.stop_time_s if landed else None,
                "residual_sway_rad": verification.residual_sway_rad if stopped else None,
                "sway_ok": worst["residual_sway"].relative_violation == 0.0,
                "slack": bool(np.any(tr.slack[window])), "overload_ok": worst["overload"].relative_violation == 0.0,
                "tension_ok": worst["tension"].relative_violation == 0.0,
                "peak_tension_N": float(np.max(tr.tension_N[window])),
                "overload_N": float(np.max(np.abs((tr.tension_N - tr["static_tension_N"])[window]))),
                "failed": sorted(name for name, r in worst.items() if r.relative_violation > 0.0)}


def closed_loop_tasks(solution: LoweringSolution) -> dict[str, ClosedLoopTask]:
    """Every case's task, built on the nominal optimum (its schedule, its angle-indexed schedule, the damping
    loop designed on the nominal bridge at the schedule's top speed).

    Parameters
    ----------
    solution : LoweringSolution
        The nominal minimum-time optimum.

    Returns
    -------
    dict of str to ClosedLoopTask
        By case name (CLOSED_LOOP_CASES order).
    """
    base = solution.schedule.params
    top = float(np.max(solution.schedule.drum_speed_rad_s))
    gains, _ = design_schedule(Linearizer(base), top, HYDRAULIC)
    angle = AngleSchedule.from_solution(solution)
    table = EngineRpmSchedule.of(solution.schedule, CONTROLLER_CYCLE_S)
    return {case: ClosedLoopTask(case, base, table, angle, gains) for case in CLOSED_LOOP_CASES}
