"""The site class's part of the envelope report: the operator's rule, the schedule, its cost, the gust check,
and its figure (results/envelope/)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ocp import END_ANGLE_TOLERANCE_RAD, VERIFY_TOLERANCE
from ocp.robust import ROBUST_LANDING_RAD
from robustness.site_class import GUST_SPIN_UP_S
from studies.common import markdown_table
from studies.reports.text import listing, number
from studies.plotting import figure, save

__all__ = ["plot_site_class", "site_class_section"]


def _rounds(rounds: list[dict]) -> str:
    return "; ".join(f"{len(r['scenarios'])} corners, {r['iterations']} IPOPT iterations, {r['solve_time_s']:.1f} s"
                     for r in rounds)


def site_class_section(site: dict, limits: dict) -> list[str]:
    """The report's lines on the site class: the operator's rule, the schedule, its cost, the gust check."""
    schedule, corners = site["schedule"], site["corners"]
    rpm = schedule["engine_rpm"]
    lines = ["", "## One schedule for a site class", "",
             f"Site class: {site['description']}. One triggered schedule for all of it (ocp.robust, docs/site.md): "
             f"the engine follows a table on a time base for {schedule['t_s'][-1]:.2f} s (up to {max(rpm):.0f} "
             f"rpm), ending at {rpm[-1]:.0f} rpm ({schedule['hold_speed_rad_s']:.3f} rad/s at the drum), which "
             f"the drum holds until the span's centroid line is {schedule['trigger_angle_rad']:.4f} rad "
             f"({np.degrees(schedule['trigger_angle_rad']):.2f}°) above the chassis (span inclinometer less chassis "
             f"inclinometer); then the drum ramps to rest in {schedule['ramp_duration_s']:.2f} s. The file, with the "
             "PLC's rules and the operating range it must enforce: robust_schedule.json. Verified on a drive that "
             "follows its command exactly: on a lagging drive (the engine path's 0.35 s) the ramp must start early by "
             f"the drum's turn during the lag ({1e3 * site['span_per_drum_rad_rad']:.1f} mrad of span per rad of "
             "drum; the rule is in the file), as the angle-indexed automation does (docs/automation.md).", "",
             f"Designed by scenario generation in {len(site['rounds'])} round(s) ({_rounds(site['rounds'])}); "
             f"re-simulated at tight tolerance on all {len(corners)} corners in steady wind: "
             f"{'every limit holds on every corner' if _all_corners(site) else 'some corners fail (table)'}.", ""]
    lines += [_operator_line(site), ""]
    rows = []
    for k in corners:
        own, t = k["own_optimum_s"], k["lowering_time_s"]
        cost = "—" if own is None or t is None else \
            f"{number(t - own, '+.3f')} s ({number(100 * (t / own - 1), '+.2f')} %)"
        rows.append([k["name"], "—" if t is None else f"{t:.3f} s", "—" if own is None else f"{own:.3f} s", cost,
                     number(1e3 * k["end_error_rad"], "+.3f"), "yes" if k["passed"] else "**no**"])
    lines.append(markdown_table(["corner", "lowering time, class schedule", "the corner's own optimum",
                                 "cost of one schedule", "landing error [mrad]", "every limit holds"], rows))
    lines += ["", "The own optimum is the corner's minimum-time schedule on a time base (the envelope's problem), "
              f"landing within ±{1e3 * END_ANGLE_TOLERANCE_RAD:g} mrad at its end; the class "
              f"schedule's landing is within ±{1e3 * ROBUST_LANDING_RAD:g} mrad in its NLP, so a corner can come out a few hundredths of a "
              "second faster than its own optimum.", ""]
    lines += _gust_lines(site, limits)
    lines.append(f"The site-class stage took {site['elapsed_s']:.0f} s.")
    return lines


def _all_corners(site: dict) -> bool:
    return all(k["passed"] for k in site["corners"])


def _calm(c: dict) -> bool:
    """A calm class: its gusts, which scale with the mean wind, are nil."""
    return c["head_wind_m_s"] == 0.0 and c["tail_wind_m_s"] == 0.0


def _gusts_in(c: dict) -> str:
    """The class's gusts in words: none in a calm class (they scale with the mean wind)."""
    if _calm(c):
        return "in calm air (no gusts: a calm class; gusts scale with the mean wind)"
    return f"with gusts of turbulence intensity {c['turbulence']['intensity']:.3g}"


def _operator_line(site: dict) -> str:
    """The operator's rule: the operating range (robust_schedule.json's), or why there is none."""
    c, span, limit = site["class"], site["operating_range"], site["gust_limit"]
    if not _all_corners(site):
        return ("**For the operator's manual:** no operating range: the schedule breaks a limit on a corner of the "
                "class in steady wind (table).")
    where = (f"on slopes from {number(np.degrees(span['slope_min_rad']), '.3g')}° to "
             f"{number(np.degrees(span['slope_max_rad']), '.3g')}° (+ rising towards the gap), on "
             f"{listing(span['grounds'])} ground, {_gusts_in(c)}")
    if limit["head_wind_max_m_s"] is None:
        return (f"**For the operator's manual:** no gust limit was derived: {limit['reason']}; {limit['failing']} of "
                f"the {limit['sites']} gusty sites fail (below). In steady wind the schedule serves mean winds up to "
                f"{number(c['head_wind_m_s'])} m/s head and {number(c['tail_wind_m_s'])} m/s tail, {where}; "
                "robust_schedule.json carries that range with a null gust limit.")
    narrowed = span["head_wind_max_m_s"] < c["head_wind_m_s"]
    return (f"**For the operator's manual:** with this schedule, lowering is allowed in mean winds up to "
            f"{number(span['head_wind_max_m_s'])} m/s head and {number(span['tail_wind_max_m_s'])} m/s tail, {where}; "
            "the drum stops on the span's inclinometer, not on the clock (robust_schedule.json's operating_range)."
            + (f" In steady wind the schedule serves head winds to {number(c['head_wind_m_s'])} m/s; in gusts, "
               f"{limit['reason']}: see below." if narrowed else ""))


def _gust_lines(site: dict, limits: dict) -> list[str]:
    """The gust check: how many gusty sites pass in both phases (held, then lowered), the failures and why, the
    passing sites' figures."""
    c, gusts = site["class"], site["gusts"]
    passed = [g for g in gusts if g["passed"]]
    failed = [g for g in gusts if not g["passed"]]
    lines = ["### Gusty sites the schedule was not designed on", "",
             f"{len(gusts)} sites drawn uniformly in the class (mean wind, slope, ground), each "
             + ("in calm air: no gusts (a calm class; the turbulence scales with the mean wind)" if _calm(c) else
                f"with its own EN 1991-1-4 turbulent wind about its mean (turbulence intensity "
                f"{c['turbulence']['intensity']:.3g}, length scale {c['turbulence']['length_scale_m']:g} m)")
             + f"; seeds {gusts[0]['seed']}-{gusts[-1]['seed']}. Each is held {GUST_SPIN_UP_S:g} s with the drum "
             "stopped, then lowered; it passes when every limit holds in both phases: **every limit holds on "
             f"{len(passed)} of {len(gusts)}**."]
    if failed:
        reasons: dict[str, int] = {}
        for g in failed:
            for name in g.get("failed") or ["unknown"]:
                reasons[name] = reasons.get(name, 0) + 1
        lines += ["", "Failures by limit (\"(held)\": while the drum is held before the lowering): "
                  + ", ".join(f"{n}: {k}" for n, k in sorted(reasons.items())) + ".", ""]
        lines += [f"- wind {number(g['wind_speed_m_s'], '+.2f')} m/s, slope {number(g['slope_deg'], '.2f')}°, "
                  f"{g['ground']}, seed {g['seed']}: {', '.join(g.get('failed') or [])}" for g in failed[:10]]
        lines += ["", _why_gusts_fail(site, failed, limits)]
    figures = _passing_figures(passed, limits)
    if figures:
        lines += ["", figures]
    return lines


def _passing_figures(passed: list[dict], limits: dict) -> str:
    """The passing gusty sites' figures against their limits, lowering and held phase."""
    if not passed:
        return ""
    top = lambda key: max(g[key] for g in passed)  # noqa: E731
    low = lambda key: min(g[key] for g in passed)  # noqa: E731
    return (f"Over the {len(passed)} passing gusty sites (every figure within its limit to the verification's "
            f"{100 * VERIFY_TOLERANCE:g} %): lowering time {low('lowering_time_s'):.2f}-"
            f"{top('lowering_time_s'):.2f} s; peak tension {top('peak_tension_N') / 1e3:.1f} kN lowering, "
            f"{top('held_peak_tension_N') / 1e3:.1f} kN held (limit {limits['tension_max_N'] / 1e3:.0f} kN); lowest "
            f"tension {low('min_tension_N') / 1e3:.1f} kN lowering, {low('held_min_tension_N') / 1e3:.1f} kN held "
            f"(slack threshold {limits['slack_threshold_N'] / 1e3:.0f} kN); overload up to "
            f"{top('overload_N') / 1e3:.1f} kN lowering, {top('held_overload_N') / 1e3:.1f} kN held (limit "
            f"±{limits['overload_max_N'] / 1e3:.0f} kN); landing error up to "
            f"{1e3 * max(abs(g['end_error_rad']) for g in passed):.3f} mrad; residual sway up to "
            f"{1e3 * top('residual_sway_rad'):.3f} mrad; lever arm down to {low('lever_arm_min_m'):.3f} m; strongest "
            f"tail-ward gust {number(top('peak_gust_m_s'), '+.2f')} m/s.")


def _why_gusts_fail(site: dict, failed: list[dict], limits: dict) -> str:
    """What the failing gusty sites have in common, from the sample, and the gust limit it gives (or why none)."""
    held = [g for g in failed if "overload (held)" in (g.get("failed") or [])]
    arms = [g["lever_arm_min_m"] for g in failed if g.get("lever_arm_min_m") is not None]
    text = (f"{len(held)} of the {len(failed)} already break the overload limit (±{limits['overload_max_N'] / 1e3:.0f} "
            "kN about the static tension) while the drum is held before the lowering starts, from the gusts alone: "
            "gusts push the span about, and a head wind pushes it back towards the cable's dead centre"
            + (f" (the cable's lever arm about the hinge down to {min(arms):.3f} m on the failing sites, against "
               f"{site['start_lever_arm_m']:.3f} m at the start in calm air)" if arms else "")
            + ", where the static tension that would hold the span grows steeply. No drive can prevent what happens "
            "with the drum held.")
    limit = site["gust_limit"]
    if limit["head_wind_max_m_s"] is None:
        return text + f" No gust limit was derived: {limit['reason']}."
    return text + (f" Every failing site has a mean head wind of {limit['weakest_failing_head_wind_m_s']:.2f} m/s or "
                   "more; every sampled site below passes (the strongest: "
                   f"{limit['strongest_passing_head_wind_m_s']:.2f} m/s head). The hazard behind the overload figure "
                   "is the dead centre: a span pushed past it can no longer be held back by the cable. In gusty wind "
                   f"the class's head-wind limit comes down to {number(limit['head_wind_max_m_s'])} m/s; the closed "
                   "loop cannot help while the drum is held, only a lower limit, or a start angle further from the "
                   "dead centre, can.")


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
