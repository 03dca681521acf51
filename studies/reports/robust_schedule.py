"""robust_schedule.json: the envelope study's site-class schedule as a PLC loads it, with its operating range."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from dynamics.parameters import Parameters
from ocp import Limits
from ocp.robust import CREEP_LIMIT_S, TriggeredSchedule

__all__ = ["SCHEDULE_VERIFIED_ON", "SCHEDULE_WHAT", "write_schedule"]

#: robust_schedule.json's "what": how a PLC runs the schedule, and its operating range.
SCHEDULE_WHAT = (
    "the site class's robust schedule (ocp.robust.TriggeredSchedule; load it with TriggeredSchedule.from_json, which "
    "checks it), as a PLC runs it. Before the start: refuse it outside operating_range, the sites the schedule is "
    "verified for: a mean head wind up to head_wind_max_m_s and a tail wind up to tail_wind_max_m_s [m/s] "
    "(anemometer), a slope from slope_min_rad to slope_max_rad [rad, + rising towards the gap] (chassis inclinometer), "
    "and only the grounds listed (the operator's check); it is the class (site_class) with its head wind narrowed "
    "to gust_limit.head_wind_max_m_s, the limit the gust check derived; a null gust_limit.head_wind_max_m_s means no "
    "limit could be derived (gust_limit.reason says why) and the class is not verified in gusts. Then: (1) from rest, "
    "command the drum speed of the table, linear between its rows (drum_speed_rad_s is the command; engine_rpm is it "
    "through the design bridge's transmission ratio); (2) after the table, hold its last speed (hold_speed_rad_s) "
    "until the span's centroid line is trigger_angle_rad above the chassis (a span inclinometer less the chassis "
    "inclinometer: the model's end condition); (3) ramp the drum to rest at stop_deceleration_rad_s2 "
    f"(ramp_duration_s) and hold it braked. If the trigger has not come {CREEP_LIMIT_S:g} s after the table, or an "
    "instrument fails, ramp to rest anyway. parameters, limits and model: what it was designed for.")
#: robust_schedule.json's "verified_on": the drive it was verified on, and the rule for a lagging one.
SCHEDULE_VERIFIED_ON = (
    "a drive that follows the drum-speed command exactly (as every schedule of ocp/), with the inclinometer read "
    "without delay; on a drive with a lag tau [s] start the ramp early: at trigger_angle_rad + span_per_drum_rad_rad "
    "* hold_speed_rad_s * tau (the drum's turn during the lag, as controllers.AutomationDrive reads its table ahead); "
    "not verified here")


def write_schedule(summary: dict, path: Path) -> None:
    """robust_schedule.json: the site class's schedule as a PLC loads it (`TriggeredSchedule.from_json`), with the
    operating range it must enforce and the rules it runs by.

    Parameters
    ----------
    summary : dict
        The study's summary, with its site class.
    path : Path
        The file written.
    """
    site = summary["site_class"]
    plan = site["schedule"]
    schedule = TriggeredSchedule(np.array(plan["t_s"]), np.array(plan["drum_speed_rad_s"]), plan["trigger_angle_rad"],
                                 plan["stop_deceleration_rad_s2"], Parameters.defaults().replace(**summary["parameters"]),
                                 Limits().replace(**summary["limits"]))
    schedule.to_json(path, what=SCHEDULE_WHAT, verified_on=SCHEDULE_VERIFIED_ON,
                     operating_range=site["operating_range"], gust_limit=site["gust_limit"],
                     span_per_drum_rad_rad=site["span_per_drum_rad_rad"], site_class=site["class"])
