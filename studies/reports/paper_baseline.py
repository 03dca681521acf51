"""The paper baseline's figures (the counterparts of the paper's Figs. 3-8, the variants) and report.md."""
from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from dynamics.survey import START_TRANSIENT_S, TENSION_LIMIT_N, fit_power_law, paper_fit_time_s
from studies.common import markdown_table, write_json
from studies.plotting import figure, kN, limit_line, rpm_colours, save
from studies.reports.text import number

if TYPE_CHECKING:
    from studies.paper_baseline import PaperBaselineResult

TITLE = "# The paper's constant-rpm baseline, reproduced"


def render(result: PaperBaselineResult, out: Path) -> dict[str, str]:
    """Write summary.json, the figures and report.md into out; the figures' titles and file names."""
    write_json(out / "summary.json", result.summary)
    figures = plot_all(result.surveys, out)
    (out / "report.md").write_text(report(result.summary, figures))
    return figures


def _tension_limits(a) -> None:
    limit_line(a, kN(TENSION_LIMIT_N), "allowable 162 kN")
    a.axhline(0.0, color="k", linewidth=0.6)


def plot_all(surveys: dict, out: Path) -> dict[str, str]:
    """The counterparts of the paper's Figs. 3-8 and a figure comparing the variants; title -> file."""
    cases, trajectories = surveys["paper"]
    colours = rpm_colours(trajectories)
    tr = trajectories[1400.0]
    figures = {}

    fig, ax = figure(1, 2, width=11)
    for rpm, tr_ in trajectories.items():
        for a in ax[0]:
            a.plot(tr_.t_s, tr_["omega_rad"], color=colours[rpm], label=f"{rpm:.0f} rpm")
    ax[0, 1].set_xlim(0, 20)
    ax[0, 1].set_ylim(1.0, 1.52)
    for a, title in zip(ax[0], ["(a) whole lowering", "(b) first 20 s"]):
        a.set(xlabel="t [s]", ylabel="span angle ω [rad]", title=title)
    ax[0, 0].legend(ncol=2)
    figures["Fig. 3: span angle"] = save(fig, out / "fig3_span_angle.png")

    fig, ax = figure(2, 1)
    ax[0, 0].plot(tr.t_s, tr["omega_rate_rad_s"])
    ax[0, 0].set(ylabel="ω̇ [rad/s]", title="(a) span angular velocity, 1400 rpm")
    ax[1, 0].plot(tr.t_s, tr["span_acceleration_rad_s2"])
    ax[1, 0].set(xlabel="t [s]", ylabel="ω̈ [rad/s²]", title="(b) span angular acceleration, 1400 rpm")
    figures["Fig. 4: span velocity and acceleration at 1400 rpm"] = save(fig, out / "fig4_span_rate_1400rpm.png")

    fig, ax = figure(1, 1)
    rpm = np.array(list(trajectories))
    n = np.linspace(850, 1850, 200)
    for name, marker in [("paper", "o"), ("consistent", "s"), ("consistent_unilateral", "^")]:
        ax[0, 0].plot(rpm, [c.lowering_time_s for c in surveys[name][0]], marker, mfc="none",
                      label=f"simulated, {name}")
    fit = fit_power_law(rpm, np.array([c.lowering_time_s for c in cases]))
    ax[0, 0].plot(n, fit["coefficient"] * n ** fit["exponent"], "-",
                  label=f"fit t = {fit['coefficient']:.0f}·n^{fit['exponent']:.3f} (paper variant)")
    ax[0, 0].plot(n, paper_fit_time_s(n), "--", label="paper eq. (18): t = 89041·n^-0.993")
    ax[0, 0].set(xlabel="engine speed n [rpm]", ylabel="lowering time t [s]", title="Fig. 5: lowering time")
    ax[0, 0].legend()
    figures["Fig. 5: lowering time against engine speed"] = save(fig, out / "fig5_lowering_time.png")

    fig, ax = figure(3, 2, width=11, height=2.6)
    for col, (names, units) in enumerate([(("q_m", "y_m", "phi_rad"), ("q [m]", "y [m]", "φ [rad]")),
                                          (("q_rate_m_s", "y_rate_m_s", "phi_rate_rad_s"),
                                           ("q̇ [m/s]", "ẏ [m/s]", "φ̇ [rad/s]"))]):
        for row in range(3):
            ax[row, col].plot(tr.t_s, tr[names[row]], linewidth=0.8)
            ax[row, col].set(ylabel=units[row])
    ax[2, 0].set_xlabel("t [s]")
    ax[2, 1].set_xlabel("t [s]")
    ax[0, 0].set_title("Fig. 6: chassis motion at 1400 rpm")
    figures["Fig. 6: chassis motion at 1400 rpm"] = save(fig, out / "fig6_chassis_1400rpm.png")

    fig, ax = figure(1, 2, width=11)
    for rpm_, tr_ in trajectories.items():
        for a in ax[0]:
            a.plot(tr_.t_s, kN(tr_.tension_N), color=colours[rpm_], linewidth=0.7, label=f"{rpm_:.0f} rpm")
    for a, title in zip(ax[0], ["(a) whole lowering", f"(b) first {START_TRANSIENT_S:.0f} s"]):
        _tension_limits(a)
        a.set(xlabel="t [s]", ylabel="cable tension F_d [kN]", title=title)
    ax[0, 1].set_xlim(0, START_TRANSIENT_S)
    ax[0, 0].legend(ncol=2)
    figures["Fig. 7: dynamic cable tension"] = save(fig, out / "fig7_dynamic_tension.png")

    fig, ax = figure(2, 1)
    for a, rpm_ in zip(ax[:, 0], (1400.0, 1500.0)):
        tr_ = trajectories[rpm_]
        a.plot(tr_.t_s, kN(tr_.tension_N), linewidth=0.7, label="dynamic F_d")
        a.plot(tr_.t_s, kN(tr_["static_tension_N"]), label="static F_s")
        a.set(ylabel="tension [kN]", title=f"Fig. 8: static and dynamic tension, n = {rpm_:.0f} rpm")
        a.legend()
    ax[1, 0].set_xlabel("t [s]")
    figures["Fig. 8: static against dynamic tension"] = save(fig, out / "fig8_static_dynamic_tension.png")

    fig, ax = figure(2, 1)
    for name, (_, variant_trajectories) in surveys.items():
        for a in ax[:, 0]:
            a.plot(variant_trajectories[1400.0].t_s, kN(variant_trajectories[1400.0].tension_N), linewidth=0.8,
                   label=name)
    ax[1, 0].set_xlim(0, START_TRANSIENT_S)
    for a in ax[:, 0]:
        _tension_limits(a)
        a.set(ylabel="tension [kN]")
    ax[0, 0].set_title("Cable tension at 1400 rpm: the paper's cable law against the consistent one")
    ax[1, 0].set_xlabel("t [s]")
    ax[0, 0].legend()
    figures["Variants: tension at 1400 rpm"] = save(fig, out / "variants_tension_1400rpm.png")
    return figures


def report(summary: dict, figures: dict[str, str]) -> str:
    """report.md: the paper variant against eq. (18) and the paper's tensions, the variants, the figures."""
    fit = summary["fit"]
    lines = [
        TITLE, "",
        f"Transmission ratio engine → drum: {summary['transmission_ratio']:.5f} (calibrated on the paper's "
        "variant so that t(1800 rpm) = 52 s). Every other time is a prediction.", "",
        f"Fit of the ten times: t = {fit['coefficient']:.0f}·n^{fit['exponent']:.4f} "
        f"(paper eq. 18: t = 89041·n^-0.993).", "",
        "## Paper variant (eq. 5 as printed, bilateral cable) against the paper", "",
    ]
    rows = []
    for c in summary["cases"]:
        paper_t = float(paper_fit_time_s(c["rpm"]))
        rows.append([f"{c['rpm']:.0f}", f"{paper_t:.2f}", f"{c['lowering_time_s']:.2f}",
                     f"{number(100 * (c['lowering_time_s'] / paper_t - 1), '+.2f')} %", f"{kN(c['peak_tension_N']):.1f}",
                     f"{kN(c['min_tension_N']):.1f}", f"{kN(c['end_tension_N']):.2f}", f"{c['slack_time_s']:.2f}"])
    lines.append(markdown_table(["rpm", "t eq. 18 [s]", "t ours [s]", "Δt", "peak T [kN]", "min T [kN]",
                                 "end T [kN] (paper ≈46)", "slack [s]"], rows))
    checks = summary["checks"]
    lines += ["", f"Largest deviation from eq. (18): {100 * checks['max_time_deviation_from_eq18']:.2f} %; "
              f"end tension within {100 * checks['max_end_tension_deviation_from_paper']:.2f} % of 46 kN; "
              f"peak tension below 162 kN: {checks['peak_tension_below_limit']}.",
              "The peak tension is the start value: eq. (5) makes the static tension near dead centre "
              "(≈154 kN) the initial tension; the minimum is in the start transient (negative: compression "
              "of a linear cable, i.e. a slack real cable).", "",
              "## The variants side by side", ""]
    variants = summary["variants"]
    rows = []
    for i, c in enumerate(summary["cases"]):
        row = [f"{c['rpm']:.0f}"]
        for v in variants.values():
            vc = v["cases"][i]
            row += [f"{vc['lowering_time_s']:.2f}", f"{kN(vc['peak_tension_N']):.1f}",
                    f"{kN(vc['min_tension_N']):.1f}", f"{vc['slack_time_s']:.2f}"]
        rows.append(row)
    header = ["rpm"] + [f"{name}: {q}" for name in variants for q in ("t [s]", "peak [kN]", "min [kN]", "slack [s]")]
    lines.append(markdown_table(header, rows))
    lines += [""] + [f"- **{name}**: {v['description']}" for name, v in variants.items()]
    lines += ["", "## Figures", ""] + [f"### {title}\n\n![{title}]({file})\n" for title, file in figures.items()]
    return "\n".join(lines) + "\n"
