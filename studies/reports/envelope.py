"""summary.json, report.md and the envelope figures of the operating-envelope study (results/envelope/)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from studies.common import markdown_table, write_json
from studies.plotting import figure, save
from studies.reports.robust_schedule import write_schedule
from studies.reports.site_class import plot_site_class, site_class_section
from studies.reports.text import number

__all__ = ["render", "report"]

#: Colours of the limit that leaves a site without a schedule (the first one named).
BINDING_COLOURS = {"tension": "#d62728", "slack": "#1f77b4", "overload": "#9467bd", "braking": "#8c564b",
                   "residual_sway": "#e377c2", "end_reached": "#7f7f7f", "terminal": "#7f7f7f", "error": "black"}


def render(result, out: Path) -> None:
    """summary.json, envelope_<ground>.png and report.md into `out`."""
    summary = result.summary
    times = [s["lowering_time_s"] for s in summary["sites"] if s["feasible"]]
    scale = (min(times), max(times)) if times else (0.0, 1.0)
    figures = [plot_ground(summary, ground, out, scale) for ground in summary["grid"]["grounds"]]
    if summary["site_class"] is not None:
        figures.append(plot_site_class(summary, result.curves, out))
        site = summary["site_class"]
        write_schedule(summary, out / "robust_schedule.json")
    write_json(out / "summary.json", summary)
    (out / "report.md").write_text(report(summary, figures))


def _wind_label(value: float | None, at_edge: bool = False) -> str:
    if value is None:
        return "none (no schedule in calm air)"
    if value == 0.0:
        return "none tested (calm only)" if at_edge else "0 (the next wind of the grid has none)"
    return f"{number(abs(value))} m/s or more (grid edge)" if at_edge else f"{number(abs(value))} m/s"


def _ranges(ranges: list) -> str:
    return ", ".join(f"{number(low, '+g')} to {number(high, '+g')} m/s" if low != high else f"{number(low, '+g')} m/s" for low, high in ranges) or "none"


def interlock_lines(sites: list[dict]) -> list[str]:
    """The pre-start interlock's decision over the grid: how many starts it refuses, and why."""
    if not any("interlock_refused" in s for s in sites):
        return []
    refused = [s for s in sites if s.get("interlock_refused")]
    with_schedule = [s for s in refused if s["feasible"]]
    by_start = sum("start_tension" in s["interlock_reason"] for s in refused)
    return ["", "## The pre-start interlock", "",
            f"The automation's interlock (controllers.safety), loaded with each site's own schedule and reading the "
            f"load pin, anemometer and chassis inclinometer at rest for 10 s, refuses {len(refused)} of the "
            f"{len(sites)} starts: every site without a schedule ({len(refused) - len(with_schedule)}; "
            f"{by_start} of all refusals on the measured start tension over the limit less its uncertainty)"
            + (f" and {len(with_schedule)} with a schedule, whose start is within the instruments' uncertainty of a "
               "limit" if with_schedule else "") + ". Each site's `interlock_reason` in summary.json names the rule "
            "and its margin."]


def report(summary: dict, figures: list[str]) -> str:
    grid, limits = summary["grid"], summary["limits"]
    sites = summary["sites"]
    feasible = [s for s in sites if s["feasible"]]
    lines = ["# Operating envelope of the span lowering", "",
             f"{len(sites)} sites: winds {number(grid['winds'][0])} to {number(grid['winds'][-1])} m/s (+ towards the gap, "
             f"a tail wind; − a head wind), slopes {number(grid['slopes'][0])} to {number(grid['slopes'][-1])}° (+ rising "
             f"towards the gap), grounds {', '.join(grid['grounds'])} (docs/site.md). Each site is the minimum-time "
             f"problem of ocp/ with the default limits (tension ≤ {limits['tension_max_N'] / 1e3:.0f} kN, slack ≥ "
             f"{limits['slack_threshold_N'] / 1e3:.0f} kN, overload, braking, landing), solved cold with at most "
             f"{summary['max_iterations']} IPOPT iterations and re-simulated; {len(feasible)} have a schedule. "
             f"Steady wind (gusts: the site class below). Ran on {summary['runner']} in "
             f"{summary['elapsed_s']:.0f} s.", "",
             "## What an operator's manual would print", ""]
    rows = [[a["ground"], f"{number(a['slope_deg'], '+.3g')}°", _wind_label(a["head_wind_max_m_s"], a["head_at_grid_edge"]),
             _wind_label(a["tail_wind_max_m_s"], a["tail_at_grid_edge"]), _ranges(a["wind_ranges_m_s"]),
             "—" if a["calm_lowering_time_s"] is None else f"{a['calm_lowering_time_s']:.1f} s"]
            for a in summary["allowed"]]
    lines.append(markdown_table(["ground", "slope", "head wind up to", "tail wind up to",
                                 "every wind with a schedule (signed: − head, + tail)", "lowering time, calm"], rows))
    lines += ["", "The wind limits are those of the grid (the last wind of each side that has a schedule, "
              "counting from calm air): the true limit lies between it and the next wind of the grid. Where calm air "
              "has no schedule, a steady head wind can make one possible again (it holds the span back); an "
              "operator cannot count on a wind, so only the columns counted from calm air are operating limits.",
              ""]
    lines += [f"The start alone, which no schedule can change, reaches the {limits['tension_max_N'] / 1e3:.0f} kN "
              "tension limit (found by bisection on the start's equilibrium, not on the grid):", ""]
    for ground, edge in summary["start_limits"].items():
        slope, wind = edge["falling_slope_deg"], edge["tail_wind_m_s"]
        lines.append(f"- **{ground} ground**: in calm air on a slope falling towards the gap of "
                     f"{'more than ' + number(-slope, '.2f') + '°' if slope is not None else '—'}; on level ground "
                     f"in a tail wind of {number(wind, '.2f') + ' m/s' if wind is not None else '—'}.")
    lines.append("")
    level = [a for a in summary["allowed"] if a["slope_deg"] == 0.0]
    if level:
        lines += ["On level ground, from the grid:", ""]
    for a in level:
        lines.append(f"- **{a['ground']} ground, level**: head wind "
                     f"{_wind_label(a['head_wind_max_m_s'], a['head_at_grid_edge'])}, tail wind "
                     f"{_wind_label(a['tail_wind_max_m_s'], a['tail_at_grid_edge'])}.")
    lines += interlock_lines(sites)
    lines += ["", "## Which limit binds", ""]
    reasons: dict[str, int] = {}
    for s in sites:
        if not s["feasible"]:
            key = s["binding"][0] if s["binding"] else "unknown"
            reasons[key] = reasons.get(key, 0) + 1
    lines += [f"- no schedule because of **{name}**: {count} sites" for name, count in sorted(reasons.items())]
    examples = {}
    for s in sites:
        if not s["feasible"] and s["binding"] and s["binding"][0] not in examples:
            examples[s["binding"][0]] = s
    lines += ["", "One example of each:", ""]
    lines += [f"- {s['ground']}, {number(s['slope_deg'], '+g')}°, {number(s['wind_speed_m_s'], '+g')} m/s: {s['reason']}"
              for s in examples.values()]
    binding_feasible = sorted({b for s in feasible for b in s["binding"]})
    lines += ["", f"At sites with a schedule, the limits within {100 * summary['margin_binding']:.0f} % of binding: "
              f"{', '.join(binding_feasible) or 'none'}."]
    if summary["site_class"] is not None:
        lines += site_class_section(summary["site_class"], limits)
    lines += ["", "## Figures", ""]
    lines += [f"![{name}]({name})" for name in figures]
    if summary["failures"]:
        lines += ["", f"{len(summary['failures'])} sites failed with an error (summary.json `failures`)."]
    return "\n".join(lines) + "\n"


def plot_ground(summary: dict, ground: str, out: Path, scale: tuple[float, float]) -> str:
    """Lowering time over wind × slope on one ground (one colour scale for every ground); sites without a
    schedule marked by their binding limit."""
    winds, slopes = summary["grid"]["winds"], summary["grid"]["slopes"]
    time_s = np.full((len(slopes), len(winds)), np.nan)
    fig, axes = figure(1, 1, width=7.5, height=4.8)
    ax = axes[0, 0]
    for s in summary["sites"]:
        if s["ground"] != ground:
            continue
        i, j = slopes.index(s["slope_deg"]), winds.index(s["wind_speed_m_s"])
        if s["feasible"]:
            time_s[i, j] = s["lowering_time_s"]
        else:
            limit = s["binding"][0] if s["binding"] else "error"
            ax.scatter(s["wind_speed_m_s"], s["slope_deg"], marker="s", s=160,
                       color=BINDING_COLOURS.get(limit, "black"), label=f"no schedule: {limit}")
    if np.any(np.isfinite(time_s)):
        image = ax.pcolormesh(winds, slopes, np.ma.masked_invalid(time_s), shading="nearest", cmap="viridis",
                              vmin=scale[0], vmax=scale[1])
        fig.colorbar(image, ax=ax, label="lowering time [s]")
    handles, labels = ax.get_legend_handles_labels()
    unique = dict(zip(labels, handles))
    if unique:
        ax.legend(unique.values(), unique.keys(), loc="upper center", bbox_to_anchor=(0.5, -0.18), ncol=3,
                  fontsize=7)
    ax.set_xticks(winds)
    ax.set_yticks(slopes, [number(s, "+.3g") for s in slopes])
    ax.set_xlabel("wind [m/s] (− head, + tail)")
    ax.set_ylabel("slope [°] (+ rising towards the gap)")
    ax.set_title(f"{ground} ground: minimum lowering time, or the limit that rules a schedule out")
    return save(fig, out / f"envelope_{ground}.png")
