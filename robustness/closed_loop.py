"""The closed-loop comparison on many bridges: the optimum followed open loop on time, against the automation
on measured signals (the angle-indexed schedule on the engine path and on the hydraulic drive with its
damping loop; the shrinking-horizon NMPC on both drives). One batch task per bridge and case; its figures are
what an automation must guarantee.
"""
from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, replace

import numpy as np

from controllers import (ENGINE, FAULT_KINDS, HYDRAULIC, AngleSchedule, AutomationDrive, DesignError, Fault,
                         GainSchedule, OperatingRange, Prestart, design_schedule, verify_automation)
from controllers.linearise import Linearizer
from controllers.nmpc import NmpcDrive
from controllers.redundancy import INCLINOMETER_LOST_LANDING_RAD
from dynamics.parameters import Parameters
from dynamics.simulate import Simulator
from dynamics.streams import check_noise_seed, is_stream
from dynamics.wind import RECORD_S, Turbulence
from ocp import (SWAY_WINDOW_S, EngineRpmSchedule, InfeasibleLimits, LoweringSolution, MinimumTimeLowering, RunCheck,
                 ScheduleRun, SolveFailed, Verification, run_figures, run_schedule)

from .cases import CONTROLLER_CYCLE_S
from .envelope import site_parameters
from .margins import run_margins
from .site_class import SiteClass, gusty_start

__all__ = ["AUTOMATION_HEAD_WIND_MAX_M_S", "CLOSED_LOOP_CASES", "CLOSED_LOOP_RANGE", "CLOSED_LOOP_SITES", "FAULT_MAGNITUDES", "FAULT_WINDOW_S",
           "LANDING_RAD", "NMPC_CASES", "ClosedLoopTask", "closed_loop_tasks", "fault_items", "run_landing_rad"]

#: The automation's landing requirement: the span within ±0.1° of horizontal with the drum stopped.
LANDING_RAD = math.radians(0.1)
#: The sites the comparison draws: the envelope's default class with its head wind at the gusty-wind limit the
#: envelope found (5.8 m/s mean: above it head-wind gusts push the span towards the cable's dead centre).
CLOSED_LOOP_SITES = SiteClass(head_wind_m_s=5.5)
#: The automation's strongest mean head wind [m/s] at a start (the interlock refuses a stronger one, less its
#: measurement's uncertainty): on the class's sites the angle schedule breaks its overload limit in stronger
#: head-wind gusts (docs/rare_failures.md, the head-wind decision, and a start at a 4.03 m/s mean its interlock's
#: 10-s mean let through: the full run with conditional sampling).
AUTOMATION_HEAD_WIND_MAX_M_S = 4.0
#: The interlock's operating range on the comparison's sites: the class the bridges are drawn from, its head wind
#: limited to the automation's.
CLOSED_LOOP_RANGE = replace(OperatingRange.of_site_class(CLOSED_LOOP_SITES),
                            head_wind_max_m_s=AUTOMATION_HEAD_WIND_MAX_M_S,
                            source=f"the closed-loop site class, head wind at most {AUTOMATION_HEAD_WIND_MAX_M_S} m/s")
#: The injected faults' sizes: a load-pin spike [N], encoder counts lost [-].
FAULT_MAGNITUDES = {"spike": 50e3, "lost_counts": 100.0}
#: The instants a fault is injected at [s]: from a second after the start to the end of a nominal lowering.
FAULT_WINDOW_S = (1.0, 56.0)
CLOSED_LOOP_CASES = {
    "time_schedule": "the optimum's engine-rpm table followed open loop on time (10 ms cycle), ideal drive",
    "angle_engine": "the angle-indexed schedule on measured signals, engine path (0.35 s lag)",
    "angle_hydraulic": "the angle-indexed schedule on measured signals, hydraulic drive with the damping loop",
    "nmpc_engine": "the shrinking-horizon NMPC on the EKF's estimate (1 Hz re-plans, 200 Hz tracking), engine path",
    "nmpc_hydraulic": "the shrinking-horizon NMPC on the EKF's estimate (1 Hz re-plans, 200 Hz tracking), hydraulic "
                      "drive",
}
#: The cases whose lowering time is compared with each bridge's own optimum.
NMPC_CASES = ("nmpc_engine", "nmpc_hydraulic")


def _seed(value):
    """An item's seed as the drives and the gusts take it: a whole number, or a stream as a tuple of pairs."""
    return check_noise_seed(value) if is_stream(value) else int(value)


@dataclass(frozen=True)
class ClosedLoopTask:
    """A batch task: one case on one bridge; item {"overrides": {...}, "seed": int (the instruments' noise)} and
    optionally "site" {"wind_speed_m_s", "slope_deg", "ground", "seed" (its gusts)}, "fault" (`Fault`'s fields) or
    "faults" (a list of them, at once). Either seed may be a Gaussian stream, a list of [seed, weight] pairs
    (`dynamics.streams`): what the rare-failure estimate's sampler moves.

    Returns mode (the safety layer's at the end, `controllers.redundancy.MODES`; "nominal" for the time schedule),
    landing_tolerance_rad (the tolerance the run is judged by: `run_landing_rad` of the one its safety layer
    latched), landed (within it with the drum stopped), end_error_rad, stopped, lowering_time_s (None if not
    landed), residual_sway_rad, sway_ok, slack, overload_ok, tension_ok, peak_tension_N, overload_N
    (`ocp.run_figures`: T_static at the mean wind), braking_ok, log (the faults the safety layer saw: t_s, sensor,
    fault), failed (the limits broken), refused, stopped_at_start, margin, margins and binding
    (`robustness.margins.run_margins`);
    for the NMPC also own_optimum_s (the OCP on the bridge's true parameters; None if it has none, the start
    was refused or `own_optimum` is False), replans,
    replans_dropped, replan_median_s, replan_max_s and factors (the EKF's at its last re-plan).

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
    gains : GainSchedule or None
        The damping loop's gains (for "angle_hydraulic"; None for the other cases).
    turbulence : Turbulence
        The gusts of an item with a site.
    design : LoweringSolution or None
        The nominal optimum (for the NMPC cases: its first plan and its problem).
    replan_budget : str
        How the NMPC's re-plans are bounded (`controllers.nmpc.REPLAN_BUDGETS`): "iterations" replays a run exactly.
    landing_rad : float
        The landing requirement [rad]: |span above horizontal| when the drum stops (a case file states its own).
    own_optimum : bool
        Solve each NMPC bridge's own optimum for the time comparison (False: a study that needs only the margin).
    """

    case: str
    base: Parameters
    schedule: EngineRpmSchedule
    angle: AngleSchedule
    gains: GainSchedule | None
    turbulence: Turbulence = Turbulence()
    design: LoweringSolution | None = None
    replan_budget: str = "wall_time"
    landing_rad: float = LANDING_RAD
    own_optimum: bool = True

    def simulate(self, item: dict) -> tuple[ScheduleRun, Verification, object]:
        """The case's run on the item's bridge, its verification and its drive.

        Parameters
        ----------
        item : dict
            {"overrides": {...}, "seed": int}.

        Returns
        -------
        tuple
            The run, every constraint's report on it (`Verification`) and the drive (an `AutomationDrive` with
            its PLC's log, an `NmpcDrive` with its re-plans; None for the time schedule).
        """
        params = self.base.replace(**item["overrides"])
        site = item.get("site")
        if site is not None:
            params = site_parameters(params, site["wind_speed_m_s"], site["slope_deg"], site["ground"])
        sim = Simulator(params)
        start, wind, prestart = None, None, None
        if site is not None:  # held in its gusts first: the lowering starts where they put the bridge
            held, wind, record = gusty_start(sim, site["wind_speed_m_s"], self.turbulence, _seed(site["seed"]),
                                             float(self.angle.start_t_s[-1]) + 120.0)
            start, prestart = held.states[-1], Prestart.held(held, record, RECORD_S)
        if self.case == "time_schedule":
            table = self.schedule(params)
            run = run_schedule(sim, table, float(table.t_s[-1]) + SWAY_WINDOW_S, start, wind)
            return run, RunCheck(params, self.angle.limits).verify(run, float(table.t_s[-1])), None
        actuator = ENGINE if self.case.endswith("engine") else HYDRAULIC
        faults = tuple(Fault(**f) for f in item.get("faults") or ([item["fault"]] if item.get("fault") else []))
        if self.case in NMPC_CASES:  # the site surveyed: the design bridge on it is the NMPC's model and first plan
            design, surveyed = self.design, None
            if site is not None:
                surveyed = site_parameters(self.base, site["wind_speed_m_s"], site["slope_deg"], site["ground"])
                design = MinimumTimeLowering(surveyed, self.design.schedule.limits).solve(compiled=None,
                                                                                          solver="fatrop")
            drive = NmpcDrive(sim, design, actuator, seed=_seed(item["seed"]), faults=faults, site=surveyed,
                              operating_range=CLOSED_LOOP_RANGE, replan_budget=self.replan_budget)
        else:
            drive = AutomationDrive(sim, self.angle, actuator, gains=None if actuator is ENGINE else self.gains,
                                    seed=_seed(item["seed"]), faults=faults, operating_range=CLOSED_LOOP_RANGE)
        return (*verify_automation(drive, wind, start, prestart), drive)

    def __call__(self, item: dict) -> dict:
        run, verification, drive = self.simulate(item)
        events = [] if drive is None else drive.log
        log = [{"t_s": e.t_s, "sensor": e.sensor, "fault": e.fault} for e in events]
        decision = None if drive is None else drive.result.decision
        refused = bool(decision is not None and decision.refused)
        own = None if drive is None or drive.actuator.engine_path else drive.actuator.drum_limits(
            run.trajectory.params.transmission_ratio)
        mode = "nominal" if drive is None else drive.result.mode
        landing_rad = run_landing_rad(INCLINOMETER_LOST_LANDING_RAD if drive is None
                                      else drive.result.landing_tolerance_rad, self.landing_rad)
        return {**run_figures(run, verification, landing_rad), "log": log, "mode": mode,
                "landing_tolerance_rad": landing_rad,
                **run_margins(run, verification, self.angle.limits if drive is None else drive.limits,
                              landing_rad, own, refused, mode == "stopped"),
                "interlock_refused": refused,
                "interlock_reason": "" if decision is None else decision.describe(),
                **(_nmpc_figures(drive, run.trajectory.params, self.angle.limits, self.own_optimum and not refused)
                   if isinstance(drive, NmpcDrive) else {})}


def run_landing_rad(supported_rad: float, landing_rad: float) -> float:
    """The landing tolerance [rad] a run is judged by: the study's, widened by as much as the run's safety layer
    latched a wider one than its nominal (`controllers.redundancy.INCLINOMETER_LOST_LANDING_RAD`).

    Parameters
    ----------
    supported_rad : float
        The landing tolerance the run's span angle supported (`LoopResult.landing_tolerance_rad`) [rad].
    landing_rad : float
        The study's (or the case file's) landing tolerance [rad].

    Returns
    -------
    float
        The tolerance [rad]: landing_rad where nothing wider was latched.
    """
    return landing_rad * max(supported_rad / INCLINOMETER_LOST_LANDING_RAD, 1.0)


def _nmpc_figures(drive: NmpcDrive, params: Parameters, limits, own_optimum: bool) -> dict:
    """The NMPC's re-plans, its last estimate and the bridge's own optimum (None where the OCP has none, or not
    asked for). A hydraulic drive has no transmission: its drum's limits are the design's, on its own optimum too."""
    if not drive.actuator.engine_path:
        params = params.replace(transmission_ratio=drive.design.schedule.params.transmission_ratio)
    own = None
    if own_optimum:
        try:
            own = MinimumTimeLowering(params, limits).solve(max_iterations=300, compiled=None,
                                                           solver="fatrop").lowering_time_s
        except (InfeasibleLimits, SolveFailed):
            pass
    times = [r.solve_time_s for r in drive.replans]
    return {"own_optimum_s": own if own is not None and math.isfinite(own) else None, "replans": len(times),
            "replans_dropped": sum(not r.used for r in drive.replans),
            "replan_median_s": float(np.median(times)) if times else None, "replan_max_s": max(times, default=None),
            "factors": drive.estimates[-1][1] if drive.estimates else None}


def closed_loop_tasks(solution: LoweringSolution, cases: tuple[str, ...] = tuple(CLOSED_LOOP_CASES)
                      ) -> dict[str, ClosedLoopTask]:
    """Every case's task, built on the nominal optimum (its schedule, its angle-indexed schedule, the damping
    loop designed on the nominal bridge at the schedule's top speed).

    Parameters
    ----------
    solution : LoweringSolution
        The nominal minimum-time optimum.
    cases : tuple of str
        The cases wanted (keys of CLOSED_LOOP_CASES; default all): the damping loop is designed only for
        "angle_hydraulic".

    Returns
    -------
    dict of str to ClosedLoopTask
        By case name (CLOSED_LOOP_CASES order).
    """
    unknown = sorted(set(cases) - set(CLOSED_LOOP_CASES))
    if unknown:
        raise DesignError(f"cases: each one of {', '.join(CLOSED_LOOP_CASES)}, got {unknown}")
    base = solution.schedule.params
    gains = None
    if "angle_hydraulic" in cases:
        top = float(np.max(solution.schedule.drum_speed_rad_s))
        with warnings.catch_warnings():  # python-control's margins warn on the loops' NaN crossings, harmlessly
            warnings.simplefilter("ignore", RuntimeWarning)
            gains, _ = design_schedule(Linearizer(base), top, HYDRAULIC)
    angle = AngleSchedule.from_solution(solution)
    table = EngineRpmSchedule.of(solution.schedule, CONTROLLER_CYCLE_S)
    return {case: ClosedLoopTask(case, base, table, angle, gains, CLOSED_LOOP_SITES.turbulence,
                                 solution if case in NMPC_CASES else None) for case in CLOSED_LOOP_CASES if case in cases}


def fault_items(items: list[dict], seed: int) -> list[dict]:
    """The items with one fault each: an instrument and fault kind drawn uniformly (`FAULT_KINDS`), at an
    instant drawn uniformly over the lowering (FAULT_WINDOW_S), sized by FAULT_MAGNITUDES.

    Parameters
    ----------
    items : list of dict
        The bridges (and sites) to put a fault on.
    seed : int
        Seed of the draw.

    Returns
    -------
    list of dict
        The items, each with its "fault".
    """
    kinds = [(sensor, kind) for sensor, names in FAULT_KINDS.items() for kind in names]
    rng = np.random.default_rng(seed)
    out = []
    for item in items:
        sensor, kind = kinds[int(rng.integers(len(kinds)))]
        out.append({**item, "fault": {"sensor": sensor, "kind": kind, "start_s": float(rng.uniform(*FAULT_WINDOW_S)),
                                      "magnitude": FAULT_MAGNITUDES.get(kind, 0.0)}})
    return out
