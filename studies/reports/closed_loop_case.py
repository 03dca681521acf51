"""report.md of one closed-loop case replayed from its case file (`studies/closed_loop.py --case`)."""
from __future__ import annotations

import math

from studies.common import markdown_table
from studies.reports.text import number

__all__ = ["case_report"]


def case_report(summary: dict, labels: dict) -> str:
    """report.md of one replayed case: what ran, its margins (the binding one first) and what it broke."""
    case = summary["case"]
    site = case.get("site")
    fault = case.get("fault")
    lines = [f"# One closed-loop case: {labels.get(case['controller'], case['controller'])}", "",
             f"Case file {summary['case_file']}; bridge {', '.join(f'{k} = {v:.4g}' for k, v in case['overrides'].items())}; "
             + ("the paper's level, rigid, windless site" if site is None else
                f"site: {site['wind_speed_m_s']:+.2f} m/s mean wind, {site['slope_deg']:+.2f}° slope, {site['ground']} "
                f"ground, gust seed {site['seed']}")
             + f"; noise seed {case['seed']}; "
             + ("no fault" if fault is None else f"fault: {fault['sensor']} {fault['kind']} at {fault['start_s']:.3f} s")
             + f". Landing within ±{math.degrees(summary['landing_rad']):.3f}°, the limits in summary.json; NMPC "
               f"re-plans bounded by their {summary['replan_budget']} (a case replays exactly).", ""]
    if case["refused"]:
        return "\n".join(lines + [f"Refused at the start (no margin): {case['interlock_reason']}"]) + "\n"
    end = case.get("end_error_rad")
    lines += [f"Margin {case['margin']:+.4f} (binding: {case['binding']}); landed: {'yes' if case['landed'] else 'no'} "
              f"(span {'—' if end is None else number(1e3 * end, '+.3f') + ' mrad'} above horizontal when the drum "
              f"stopped); failed: {', '.join(case['failed']) or 'nothing'}.", "",
              "Each margin is (allowed − value) / scale, ≥ 0 when the requirement holds (docs/rare_failures.md).", ""]
    ordered = sorted(case["margins"].items(), key=lambda kv: kv[1])
    lines.append(markdown_table(["requirement", "margin"], [[name, f"{m:+.4f}"] for name, m in ordered]))
    return "\n".join(lines) + "\n"
