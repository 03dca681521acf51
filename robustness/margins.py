"""The robustness margin of one closed-loop run: each requirement's normalised distance to its limit, signed.

Each margin is (allowed − value) / scale from the figures the run's check already has (`ocp.RunCheck`'s
reports, the run's landing and drum), ≥ 0 exactly when that requirement holds; the run's margin is the least,
so an optimiser can minimise it and a rare-event method threshold it at 0. A start the pre-start interlock
refuses has no margin: it is a refusal, not a failure. A controlled stop before the span has left its start
(`STOPPED_AT_START_RAD`) leaves the bridge where the interlock held it, as a refusal does: its landing and
residual-sway requirements become that of staying there, its cable and drive requirements still hold.
docs/rare_failures.md gives each definition and why.
"""
from __future__ import annotations

import math

import numpy as np

from controllers.instruments import SENSORS
from dynamics.errors import InputError
from ocp import ScheduleRun, Verification
from ocp.limits import Limits
from ocp.run_check import DRIVE_TOLERANCE, drive_limits_rpm

__all__ = ["MARGIN_REQUIREMENTS", "SLACK_SCALE_MIN_N", "STOPPED_AT_START_RAD", "engine_margin", "run_margins"]

#: Each requirement: what it compares (value against allowed) and the scale its margin is divided by.
MARGIN_REQUIREMENTS = {
    "landing": "|span above horizontal| when the drum stops against the landing tolerance (0.1°), scale the "
               "tolerance; a drum that never stops: −1 − |span above horizontal at the run's end| / tolerance; a "
               "controlled stop: the better of that and |span moved from its start| against STOPPED_AT_START_RAD",
    "slack": "least cable tension above slack_threshold_N, scale the threshold (at least SLACK_SCALE_MIN_N)",
    "overload": "largest |T − T_static| against overload_max_N, scale the limit",
    "braking": "largest tension of an instantaneous drum stop against the brake's holding limit, scale that limit",
    "residual_sway": "span sway left after the drum stops against residual_sway_max_rad, scale the limit; a drum "
                     "that never stops has no sway window, a stop at the start no landing: the landing's margin",
    "tension": "peak tension against the larger of tension_max_N and the tension at rest at the start, scale "
               "tension_max_N",
    "engine": "the drum's largest speed and acceleration against the drive's limits (engine_rpm_max and "
              "engine_rpm_rate_max on the engine path, the winch's own on a hydraulic drive) · (1 + "
              "DRIVE_TOLERANCE), as the run check allows them, scale the tolerance's band (limit · DRIVE_TOLERANCE): "
              "1 at the limit, where the drive runs by design",
}
#: How far from its start [rad] the span may be when a controlled stop has it at rest for the stop to leave the
#: bridge at its start, as a refusal does: 1°, the tip of the 10.5-m span within a fifth of a metre of where the
#: interlock held it, 1/80 of the lowering's turn, and beyond the furthest stop of an inclinometer lost before
#: its substitute can land (docs/rare_failures.md, "The 300-s wind log and the stop at the start, built").
STOPPED_AT_START_RAD = math.radians(1.0)
#: The least scale [N] of the slack margin: a zero slack threshold (which Limits allows) would divide by zero;
#: the load pin's accuracy (0.5 % of its 250 kN full scale, `controllers.instruments.SENSORS`, docs/automation.md)
#: is the smallest tension that means anything.
SLACK_SCALE_MIN_N = SENSORS["load_pin"].accuracy


def engine_margin(run: ScheduleRun, limits: Limits, drive_limits: tuple[float, float] | None = None) -> float:
    """The drum's least margin [-] to its drive's top speed and acceleration as `ocp.drive_breaches` checks them
    (each limit · (1 + DRIVE_TOLERANCE) allowed), in tolerance bands: a drive that runs at its limit has 1.

    Parameters
    ----------
    run : ScheduleRun
        The run.
    limits : Limits
        The limits (the engine's).
    drive_limits : tuple of float or None
        (top drum speed [rad/s], largest drum acceleration [rad/s²]) of a drive with limits of its own; None: the
        engine's (`ocp.constraints.drum_limits`).

    Returns
    -------
    float
        min over speed and ramp of (limit · (1 + DRIVE_TOLERANCE) − largest value) / (limit · DRIVE_TOLERANCE);
        ≥ 0 iff no breach.
    """
    trajectory = run.trajectory
    top_rpm, ramp_rpm_s, per_rad_s = drive_limits_rpm(trajectory, limits, drive_limits)
    largest = [(top_rpm, float(np.max(trajectory.engine_rpm))),
               (ramp_rpm_s, float(np.max(np.abs(trajectory.drum_acceleration_rad_s2 * per_rad_s))))]
    return min((limit * (1 + DRIVE_TOLERANCE) - value) / (limit * DRIVE_TOLERANCE) for limit, value in largest)


def run_margins(run: ScheduleRun, verification: Verification, limits: Limits, landing_rad: float,
                drive_limits: tuple[float, float] | None = None, refused: bool = False,
                stopped: bool = False) -> dict:
    """Every requirement's margin on a run (`MARGIN_REQUIREMENTS`), the least and which one it is.

    Parameters
    ----------
    run : ScheduleRun
        The run.
    verification : Verification
        Its check (`ocp.RunCheck.verify` with every constraint and the residual sway checked).
    limits : Limits
        The limits it was checked against.
    landing_rad : float
        The landing tolerance [rad] (|span above horizontal| when the drum stops), > 0.
    drive_limits : tuple of float or None
        A drive's own (top drum speed [rad/s], largest drum acceleration [rad/s²]), as the check was given them;
        None: the engine's.
    refused : bool
        The pre-start interlock refused the start: no margin.
    stopped : bool
        The safety layer ended the run in its controlled stop, whose landing requirement is met at its start
        (within `STOPPED_AT_START_RAD` when the drum stops) or at horizontal: its landing margin is the better of
        (bound − |moved|) / bound and the landing's own. Stopped at its start, its residual sway's margin is that
        distance too.

    Returns
    -------
    dict
        refused, stopped_at_start; margins (by requirement, [-]), margin (the least) and binding (its requirement's
        name); the three None for a refused start.
    """
    if not landing_rad > 0.0:
        raise InputError(f"landing_rad [rad], allowed (0, inf): got {landing_rad!r}")
    if refused:
        return {"refused": True, "stopped_at_start": False, "margin": None, "margins": None, "binding": None}
    worst = verification.worst
    trajectory = run.trajectory
    angle_rad = trajectory["centroid_angle_rad"]
    if run.end_error_rad is None:  # never stopped: short of a landing by at least a whole tolerance
        above = float(angle_rad[-1] - trajectory.params.end_centroid_angle_rad)
        landing = -1.0 - abs(above) / landing_rad
        sway = landing
    else:
        landing = (landing_rad - abs(run.end_error_rad)) / landing_rad
        sway = worst["residual_sway"].margin_min / worst["residual_sway"].upper
    # a controlled stop meets the landing requirement at its start or at horizontal: the better of the two
    at_start_margin = -math.inf if not stopped or run.stop_index is None else (
        STOPPED_AT_START_RAD - abs(float(angle_rad[run.stop_index] - angle_rad[0]))) / STOPPED_AT_START_RAD
    at_start = at_start_margin >= 0.0
    if at_start:  # the bridge left where the interlock held it: its sway is a held span's, not a landing's
        landing = sway = at_start_margin
    else:
        landing = max(landing, at_start_margin)
    tension = worst["tension"]
    allowed_N = max(tension.upper, float(trajectory.tension_N[0]))
    margins = {
        "landing": landing,
        "slack": worst["slack"].margin_min / max(worst["slack"].lower, SLACK_SCALE_MIN_N),
        "overload": worst["overload"].margin_min / worst["overload"].upper,
        "braking": worst["braking"].margin_min / worst["braking"].upper,
        "residual_sway": sway,
        "tension": (allowed_N - tension.worst_value) / tension.upper,
        "engine": engine_margin(run, limits, drive_limits),
    }
    binding = min(margins, key=margins.get)
    return {"refused": False, "stopped_at_start": at_start, "margin": margins[binding], "margins": margins,
            "binding": binding}
