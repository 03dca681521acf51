"""summary.json and report.md of the minimum-time study (results/min_time/), from its result."""
from __future__ import annotations

from pathlib import Path

from studies.common import markdown_table, write_json
from studies.plotting import kN
from studies.reports.text import number

from .min_time_figures import plot_all

__all__ = ["render", "report"]


def render(result, out: Path) -> None:
    """Every file of the study into `out`: schedules (CSV and JSON), figures, summary.json, report.md."""
    for rpm, (_, solution) in result.solutions.items():
        stem = f"schedule_{rpm:.0f}rpm"
        solution.schedule.to_csv(out / f"{stem}.csv")
        solution.schedule.to_json(out / f"{stem}.json")
    figures = plot_all(result.solutions, result.baselines, result.limits, result.summary["braking_check"],
                       result.summary["grid"], out, result.summary["brake_tension_limit_N"])
    write_json(out / "summary.json", result.summary)
    (out / "report.md").write_text(report(result.summary, figures))


def report(summary: dict, figures: dict[str, str]) -> str:
    lim = summary["limits"]
    lines = ["# Minimum-time span lowering", "",
             f"Model: consistent cable law, unilateral cable (`{summary['model']}`). Limits: tension ≤ "
             f"{kN(lim['tension_max_N']):.0f} kN, ≥ {kN(lim['slack_threshold_N']):.0f} kN (slack); |T − T_static| ≤ "
             f"{kN(lim['overload_max_N']):.0f} kN; residual sway ≤ {lim['residual_sway_max_rad']:.4f} rad; brake "
             f"{lim['brake_factor']:.2f} × largest static load torque (stop tension ≤ "
             f"{kN(summary['brake_tension_limit_N']):.0f} kN); engine rate ≤ {lim['engine_rpm_rate_max']:.0f} rpm/s. "
             f"Disabled: {summary['disabled_constraints'] or 'none'}.", "",
             "All figures of the optimal schedules are from their tight-tolerance re-simulation.", "",
             "## Comparison", ""]
    rows = []
    best = summary["highest_constant_rpm"]
    for case in summary["baseline"]:
        rows.append([f"constant {case['rpm']:.0f} rpm", f"{case['lowering_time_s']:.2f}", "—",
                     f"{kN(case['peak_tension_N']):.1f}", f"{kN(case['min_tension_N']):.1f}",
                     f"{case['slack_time_s']:.2f}", f"{kN(case['max_overload_N']):.1f}",
                     f"{kN(case['end_stop_peak_tension_N']):.1f}", "yes" if case["meets_tension_and_slack"] else "no"])
    for o in summary["optimal"]:
        rows.append([f"**optimal, rpm_max {o['rpm_max']:.0f}**", f"**{o['lowering_time_s']:.2f}**",
                     f"{o['kinematic_bound_s']:.2f} ({number(100 * o['above_bound'], '+.2f')} %)", f"{kN(o['peak_tension_N']):.1f}",
                     f"{kN(o['min_tension_N']):.1f}", "0.00", f"{kN(o['max_overload_N']):.1f}",
                     f"soft landing (sway {o['residual_sway_rad']:.1e} rad)", "yes" if o["verified"] else "NO"])
    lines.append(markdown_table(["case", "lowering time [s]", "trapezoid bound [s]", "peak T [kN]", "min T [kN]",
                                 "slack [s]", "max overload [kN]", "abrupt stop at end: peak T [kN]",
                                 "within limits"], rows))
    if best["rpm"]:
        lines += ["", f"Highest constant rpm within the tension and slack limits: **{best['rpm']:.0f} rpm**, "
                  f"{best['lowering_time_s']:.2f} s."]
    else:
        lines += ["", "No constant rpm from 600 to 2100 keeps the tension and slack limits on this bridge."]
    lines += [""] + [f"- rpm_max {o['rpm_max']:.0f}: "
                     + (f"{100 * o['faster_than_highest_constant']:.1f} % faster than it; "
                        if "faster_than_highest_constant" in o else "")
                     + f"cold solve {o['cold_s']:.1f} s (building included), warm re-solve {o['warm_s']:.2f} s "
                     f"({o['warm_iterations']} iterations); {o['intervals']} intervals after {o['refinements']} "
                     f"refinement(s); worst re-simulated violation {100 * o['max_constraint_violation']:.2f} % of its "
                     f"limit; schedule file `schedule_{o['rpm_max']:.0f}rpm.csv`; below idle (slipping clutch): "
                     f"{', '.join(f'{a:.1f}-{b:.1f} s' for a, b in o['below_idle_intervals_s']) or 'never'}."
                     for o in summary["optimal"]]
    lines += ["", "## Constraint margins of the optimal schedules (re-simulated, 0.01 s grid)", ""]
    rows = [[f"{o['rpm_max']:.0f}", name, f"{m['worst_value']:.4g}", f"{m['lower']:.4g}", f"{m['upper']:.4g}",
             f"{m['margin_min']:.4g}", m["unit"]] for o in summary["optimal"] for name, m in o["margins"].items()]
    lines.append(markdown_table(["rpm_max", "constraint", "worst value", "lower", "upper", "least margin", "unit"], rows))
    if summary["braking_check"]:
        lines += ["", "## Braking proxy against simulated dead stops of the drum", "",
                  "Proxy: T + v_cable·√(k_c·m_eff), m_eff = (J_b + m_b·l5²)/lever², v_cable = R_t·ϕ̇.", ""]
        rows = [[f"{r['t_s']:.1f}", f"{r['drum_speed_rad_s']:.3f}", f"{kN(r['tension_N']):.1f}",
                 f"{kN(r['proxy_stop_tension_N']):.1f}", f"{kN(r['simulated_stop_peak_N']):.1f}",
                 f"{kN(r['limit_N']):.1f}"] for r in summary["braking_check"]]
        lines.append(markdown_table(["t [s]", "drum speed [rad/s]", "T [kN]", "proxy stop T [kN]",
                                     "simulated stop peak T [kN]", "brake limit [kN]"], rows))
    if summary["grid"]:
        lines += ["", f"## Limit grid ({len(summary['grid'])} cases, each from a cold start)", ""]
        rows = []
        for g in summary["grid"]:
            L = g["limits"]
            result = (f"{g['lowering_time_s']:.2f} s (bound {g['kinematic_bound_s']:.2f}), {g['iterations']} it, "
                      f"{g['solve_time_s']:.1f} s" if g["status"] == "solved" else f"{g['status']}: {'; '.join(g['reasons'])}")
            rows.append([f"{L['engine_rpm_max']:.0f}", f"{L['engine_rpm_rate_max']:.0f}",
                         f"{kN(L['overload_max_N']):.0f}", result])
        lines.append(markdown_table(["rpm_max", "rate [rpm/s]", "overload [kN]", "result"], rows))
    lines += ["", "## Figures", ""] + [f"### {title}\n\n![{title}]({file})\n" for title, file in figures.items()]
    return "\n".join(lines) + "\n"
