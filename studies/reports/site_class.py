"""The site class's part of the envelope report: the operator's rule, the schedule, its cost, the gust check,
and its figure (results/envelope/)."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ocp import END_ANGLE_TOLERANCE_RAD
from ocp.robust import ROBUST_LANDING_RAD
from studies.common import markdown_table
from studies.plotting import figure, save

__all__ = ["plot_site_class", "site_class_section"]


def _rounds(rounds: list[dict]) -> str:
    return "; ".join(f"{len(r['scenarios'])} corners, {r['iterations']} IPOPT iterations, {r['solve_time_s']:.1f} s"
                     for r in rounds)


def site_class_section(site: dict, limits: dict) -> list[str]:
    """The report's lines on the site class: the operator's rule, the schedule, its cost, the gust check."""
    c, schedule, corners, gusts = site["class"], site["schedule"], site["corners"], site["gusts"]
    passed = [g for g in gusts if g["passed"]]
    all_corners = all(k["passed"] for k in corners)
    rpm = schedule["engine_rpm"]
    lines = ["", "## One schedule for a site class", "",
             f"Site class: {site['description']}. One triggered schedule for all of it (ocp.robust, docs/site.md): "
             f"the engine follows a table on a time base for {schedule['t_s'][-1]:.2f} s (up to {max(rpm):.0f} "
             f"rpm), ending at {rpm[-1]:.0f} rpm ({schedule['hold_speed_rad_s']:.3f} rad/s at the drum), which "
             f"the drum holds until the span's centroid line is {schedule['trigger_angle_rad']:.4f} rad "
             f"({np.degrees(schedule['trigger_angle_rad']):.2f}°) above the chassis (span inclinometer less chassis "
             f"inclinometer); then the drum ramps to rest in {schedule['ramp_duration_s']:.2f} s. The file, with the "
             "PLC's rules: robust_schedule.json. Verified on a drive that follows its command exactly: on a lagging "
             "drive (the engine path's 0.35 s) the ramp must start early by the drum's turn during the lag "
             f"({1e3 * site['span_per_drum_rad_rad']:.1f} mrad of span per rad of drum; the rule is in the file), as "
             "the angle-indexed automation does (docs/automation.md).", "",
             f"Designed by scenario generation in {len(site['rounds'])} round(s) ({_rounds(site['rounds'])}); "
             f"re-simulated at tight tolerance on all {len(corners)} corners in steady wind: "
             f"{'every limit holds on every corner' if all_corners else 'some corners fail (table)'}.", ""]
    gust_limit = _gust_head_limit(gusts)
    if all_corners and (len(passed) == len(gusts) or gust_limit is not None):
        head = c["head_wind_m_s"] if len(passed) == len(gusts) else math.floor(10 * gust_limit[1]) / 10
        sample = "" if len(passed) == len(gusts) else (
            f" From {len(gusts)} gusty sites: the limit is the strongest passing head wind below the weakest "
            "failing one; with few sites (a --quick run) it is a rough bound.")
        lines += [f"**For the operator's manual:** with this schedule, lowering is allowed in mean winds up to "
                  f"{head:g} m/s head and {c['tail_wind_m_s']:g} m/s tail, on slopes from "
                  f"{c['slope_min_deg']:g}° to {c['slope_max_deg']:g}° (+ rising towards the gap), on "
                  f"{' to '.join(c['grounds'])} ground, with gusts of turbulence intensity "
                  f"{c['turbulence']['intensity']:.3g}; the drum stops on the span's inclinometer, not on the clock."
                  + ("" if len(passed) == len(gusts) else
                     f" (In steady wind the schedule serves head winds to {c['head_wind_m_s']:g} m/s; in gusts, the "
                     f"sampled sites fail from {gust_limit[0]:.2f} m/s mean head wind: see below.)") + sample, ""]
    rows = []
    for k in corners:
        own, t = k["own_optimum_s"], k["lowering_time_s"]
        cost = "—" if own is None or t is None else f"{t - own:+.3f} s ({100 * (t / own - 1):+.2f} %)"
        rows.append([k["name"], "—" if t is None else f"{t:.3f} s", "—" if own is None else f"{own:.3f} s", cost,
                     f"{1e3 * k['end_error_rad']:+.3f}", "yes" if k["passed"] else "**no**"])
    lines.append(markdown_table(["corner", "lowering time, class schedule", "the corner's own optimum",
                                 "cost of one schedule", "landing error [mrad]", "every limit holds"], rows))
    lines += ["", "The own optimum is the corner's minimum-time schedule on a time base (the envelope's problem), "
              f"landing within ±{1e3 * END_ANGLE_TOLERANCE_RAD:g} mrad at its end; the class "
              f"schedule's landing is within ±{1e3 * ROBUST_LANDING_RAD:g} mrad in its NLP, so a corner can come out a few hundredths of a "
              "second faster than its own optimum.", "",
              "### Gusty sites the schedule was not designed on", "",
              f"{len(gusts)} sites drawn uniformly in the class (mean wind, slope, ground), each with its own "
              f"EN 1991-1-4 turbulent wind about its mean (turbulence intensity {c['turbulence']['intensity']:.3g}, "
              f"length scale {c['turbulence']['length_scale_m']:g} m; seeds {gusts[0]['seed']}-{gusts[-1]['seed']}): "
              f"**every limit holds on {len(passed)} of {len(gusts)}**."]
    failed = [g for g in gusts if not g["passed"]]
    if failed:
        reasons: dict[str, int] = {}
        for g in failed:
            for name in g.get("failed") or ["unknown"]:
                reasons[name] = reasons.get(name, 0) + 1
        lines += ["", "Failures by limit: " + ", ".join(f"{n}: {k}" for n, k in sorted(reasons.items())) + ".", ""]
        lines += [f"- wind {g['wind_speed_m_s']:+.2f} m/s, slope {g['slope_deg']:.2f}°, {g['ground']}, seed {g['seed']}: "
                  f"{', '.join(g.get('failed') or [])}" for g in failed[:10]]
        lines += ["", _why_gusts_fail(gusts, failed, site, limits)]
    ok = [g for g in gusts if g.get("lowering_time_s") is not None]
    if ok:
        lines += ["", f"Over the gusty sites: lowering time {min(g['lowering_time_s'] for g in ok):.2f}-"
                      f"{max(g['lowering_time_s'] for g in ok):.2f} s; peak tension "
                      f"{max(g['peak_tension_N'] for g in ok) / 1e3:.1f} kN (limit {limits['tension_max_N'] / 1e3:.0f} kN); "
                      f"lowest tension {min(g['min_tension_N'] for g in ok) / 1e3:.1f} kN (slack threshold "
                      f"{limits['slack_threshold_N'] / 1e3:.0f} kN); landing error up to "
                      f"{1e3 * max(abs(g['end_error_rad']) for g in ok):.3f} mrad; residual sway up to "
                      f"{1e3 * max(g['residual_sway_rad'] for g in ok):.3f} mrad; strongest tail-ward gust "
                      f"{max(g['peak_gust_m_s'] for g in ok):+.2f} m/s."]
    lines.append(f"The site-class stage took {site['elapsed_s']:.0f} s.")
    return lines


def _why_gusts_fail(gusts: list[dict], failed: list[dict], site: dict, limits: dict) -> str:
    """What the failing gusty sites have in common, from the sample."""
    held = [g for g in failed if g.get("held_overload_N", 0.0) > limits["overload_max_N"]]
    text = (f"{len(held)} of the {len(failed)} already break the overload limit (±{limits['overload_max_N'] / 1e3:.0f} kN "
            "about the static tension) while the drum is held before the lowering starts, from the gusts alone: "
            "gusts push the span about, and a head wind pushes it back towards the cable's dead centre (the "
            f"cable's lever arm about the hinge down to {min(g['lever_arm_min_m'] for g in failed):.3f} m on the "
            f"failing sites, against {site['start_lever_arm_m']:.3f} m at the start in calm air), where the static "
            "tension that would hold the span grows steeply. No drive can prevent what happens with the drum held.")
    limit = _gust_head_limit(gusts)
    if limit is not None:
        text += (f" Every failing site has a mean head wind of {limit[0]:.2f} m/s or more; every sampled site below "
                 f"passes (the strongest: {limit[1]:.2f} m/s head). The hazard behind the overload figure is the "
                 "dead centre: a span pushed past it can no longer be held back by the cable. In gusty wind the "
                 "class's head-wind limit comes down to that; the closed loop cannot help while the "
                 "drum is held, only a lower limit, or a start angle further from the dead centre, can.")
    return text


def _gust_head_limit(gusts: list[dict]) -> tuple[float, float] | None:
    """(the weakest mean head wind that fails, the strongest that passes below it) [m/s] when every failing
    gusty site is in a head wind and some site below passes; None otherwise."""
    failed = [g for g in gusts if not g["passed"]]
    if not failed or any(g["wind_speed_m_s"] >= 0 for g in failed):
        return None
    weakest = min(-g["wind_speed_m_s"] for g in failed)
    below = [-g["wind_speed_m_s"] for g in gusts if g["passed"] and 0 < -g["wind_speed_m_s"] < weakest]
    return (weakest, max(below)) if below else None


def plot_site_class(summary: dict, curves: dict, out: Path) -> str:
    """The class schedule on each corner: engine rpm over the run, and the landing (the span's angle above
    horizontal over the last seconds, the trigger marked)."""
    fig, axes = figure(1, 2, width=11.0, height=4.2)
    for name, c in curves.items():
        line, = axes[0, 0].plot(c["t_s"], c["engine_rpm"], lw=0.9, label=name)
        axes[0, 1].plot(c["t_s"], 1e3 * c["above_horizontal_rad"], lw=0.9, color=line.get_color())
        if c["trigger_time_s"] is not None:
            axes[0, 1].axvline(c["trigger_time_s"], color=line.get_color(), lw=0.5, ls=":")
    stop = max(float(c["t_s"][-1]) for c in curves.values())
    axes[0, 1].set_xlim(stop - 14.0, stop)
    axes[0, 1].set_ylim(-2.0, 60.0)
    axes[0, 1].axhline(0.0, color="black", lw=0.6)
    axes[0, 0].set_xlabel("time [s]")
    axes[0, 0].set_ylabel("engine [rpm]")
    axes[0, 0].set_title("one schedule: engine rpm on every corner")
    axes[0, 1].set_xlabel("time [s]")
    axes[0, 1].set_ylabel("span above horizontal [mrad]")
    axes[0, 1].set_title("hold, trigger (dotted) and ramp: each corner lands")
    axes[0, 0].legend(fontsize=6, loc="lower center")
    return save(fig, out / "site_class.png")
