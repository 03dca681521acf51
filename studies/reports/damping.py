"""The damping study's results folder: summary.json, report.md and the figures (modes, Bode, open against
closed loop), from the `DampingResult` of studies/damping.py."""
from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from controllers import dynamic_tension_N
from studies.common import markdown_table, write_json
from studies.plotting import figure, kN, save

if TYPE_CHECKING:
    from studies.damping import DampingResult

BODE_OMEGAS = (0.4, 1.0, 1.3)  # span angles [rad] of the Bode figure: the nearest design points are drawn
BODE_FREQUENCIES_HZ = np.logspace(-1, 2, 400)
BODE_ACTUATOR = "hydraulic"
TIME_WINDOW_S = 15.0  # the start-up transient the time-series figure shows
TIME_SERIES = (  # (actuator, controller): label of the time-series figure
    (("ideal", "none"), "open loop (paper's drive)"),
    (("hydraulic", "feedback"), "hydraulic + feedback"),
    (("engine", "none"), "engine lag only"),
    (("ideal", "zvd"), "ZVD shaper"),
)


def render(result: DampingResult, out: Path) -> None:
    """Write summary.json, the figures and report.md (which links the figures) into out."""
    figures = plot_all(result, out)
    write_json(out / "summary.json", result.summary)
    (out / "report.md").write_text(report(result.summary, figures))


def plot_all(result: DampingResult, out: Path) -> dict[str, str]:
    """The figures as PNGs in out: {title: file name}."""
    rpm = result.design_rpm
    if (rpm, BODE_ACTUATOR) not in result.designs:  # a run without the design rpm: its first rpm
        rpm = next(rpm for rpm, _ in result.designs)
    return {
        "Modal frequencies and damping along the path": save(_modes_figure(result.modes, result.design_rpm),
                                                             out / "modes.png"),
        "Bode plots and margins of the damping loop": save(_bode_figure(result.designs, rpm), out / "bode.png"),
        "Span rate and tension, open and closed loop": save(_time_series_figure(result.trajectories, rpm),
                                                            out / f"open_closed_{rpm:.0f}rpm.png"),
    }


def _modes_figure(modes, rpm: float):
    fig, ax = figure(2, 1)
    for name in sorted({m.mode for m in modes}):
        same = [m for m in modes if m.mode == name]
        ax[0, 0].plot([m.omega_rad for m in same], [m.frequency_hz for m in same], "o-", label=name)
        ax[1, 0].plot([m.omega_rad for m in same], [m.damping_ratio for m in same], "o-", label=name)
    start, end = max(m.omega_rad for m in modes), min(m.omega_rad for m in modes)
    ax[0, 0].set(ylabel="frequency [Hz]", yscale="log", title=f"Modes along the path ({rpm:.0f} rpm drum speed)")
    ax[1, 0].set(ylabel="damping ratio", xlabel=f"span angle ω [rad] ({start:g} = start, {end:g} = end)", yscale="log")
    ax[0, 0].legend()
    return fig


def _bode_figure(designs, rpm: float):
    fig, ax = figure(2, 1)
    points = {round(p.omega_rad, 2): p for p in designs[(rpm, BODE_ACTUATOR)].points}
    freq = BODE_FREQUENCIES_HZ * 2 * np.pi
    for target in BODE_OMEGAS:
        p = points[min(points, key=lambda w: abs(w - target))]
        response = p.loop(1j * freq)
        ax[0, 0].loglog(freq / 2 / np.pi, np.abs(response),
                        label=f"ω = {p.omega_rad:.2f}: GM {p.gain_margin:.3g}, PM {p.phase_margin_deg:.0f}°")
        ax[1, 0].semilogx(freq / 2 / np.pi, np.degrees(np.unwrap(np.angle(response))))
    ax[0, 0].axhline(1.0, color="k", linewidth=0.6)
    ax[1, 0].axhline(-180.0, color="k", linewidth=0.6)
    count = {2: "two", 3: "three", 4: "four"}.get(len(BODE_OMEGAS), str(len(BODE_OMEGAS)))
    ax[0, 0].set(ylabel="|L|", title=f"Loop L = −P·G_a·K at {count} scheduling points "
                                     f"({BODE_ACTUATOR}, {rpm:.0f} rpm)")
    ax[1, 0].set(ylabel="phase [°]", xlabel="frequency [Hz]")
    ax[0, 0].legend()
    return fig


def _time_series_figure(trajectories, rpm: float):
    fig, ax = figure(3, 1, height=2.6)
    for (actuator, controller), label in TIME_SERIES:
        tr = trajectories[(rpm, actuator, controller)]
        ax[0, 0].plot(tr.t_s, tr["omega_rate_rad_s"], linewidth=0.8, label=label)
        ax[1, 0].plot(tr.t_s, kN(tr["tension_N"]), linewidth=0.8, label=label)
        ax[2, 0].plot(tr.t_s, kN(dynamic_tension_N(tr)), linewidth=0.8, label=label)
    for a in ax[:, 0]:
        a.set_xlim(0, TIME_WINDOW_S)
    ax[0, 0].set(ylabel="span rate [rad/s]", title=f"{rpm:.0f} rpm: open loop against damped")
    ax[1, 0].set(ylabel="tension [kN]")
    ax[2, 0].set(ylabel="T − T_static [kN]", xlabel="t [s]")
    ax[0, 0].legend(fontsize=7)
    return fig


def report(summary: dict, figures: dict[str, str]) -> str:
    """report.md: the case table, the design points, the robustness cases, the modal table and the figures."""
    shaper = summary["shaper"]
    lines = ["# Damping the start-up oscillation", "",
             "Decay time: last instant the dynamic tension T − T_static exceeds 5 % of its first peak (first 3 s); "
             "tension swing: peak-to-peak of T − T_static over the first 15 s. Consistent, unilateral model. "
             f"Shaper: {shaper['name']} on the start's span/cable mode "
             f"({shaper['frequency_hz']:.3f} Hz, ζ {shaper['damping_ratio']:.3f}).", "",
             "Actuators: " + "; ".join(f"**{n}**: {a['description']}" for n, a in summary["actuators"].items())
             + ". *ideal*: the paper's drive, drum at speed at once.", "", "## Cases", ""]
    rows = [[f"{c['rpm']:.0f}", c["actuator"], c["controller"], f"{c['decay_time_s']:.2f}",
             f"{c['lowering_time_s']:.2f}", f"{kN(c['peak_tension_N']):.1f}", f"{kN(c['min_tension_N']):.1f}",
             f"{kN(c['tension_swing_15s_N']):.1f}", "yes" if c["slack"] else "no"] for c in summary["cases"]]
    lines.append(markdown_table(["rpm", "actuator", "controller", "decay [s]", "lowering [s]", "peak T [kN]",
                                 "min T [kN]", "swing 15 s [kN]", "slack"], rows))
    lines += ["", "## Design points (python-control: margins of L = −P·G_a·K)", ""]
    rows = [[f"{d['rpm']:.0f}", d["actuator"], f"{d['omega_rad']:.2f}", f"{d['gain_rad_s_per_N']:.3e}",
             f"{d['washout_rad_s']:.2f}", f"{d['gain_margin']:.3g}", f"{d['phase_margin_deg']:.0f}",
             _mode_cell(d["open_loop_span"]), _mode_cell(d["closed_loop_span"])] for d in summary["designs"]]
    lines.append(markdown_table(["rpm", "actuator", "ω [rad]", "gain [rad/s per N]", "washout [rad/s]", "GM",
                                 "PM [°]", "span mode open", "span mode closed"], rows))
    lines += ["", "## Robustness (hydraulic feedback designed on nominal parameters, 1400 rpm)", ""]
    rows = [[r["case"], f"{r['open_loop']['decay_time_s']:.2f}", f"{r['closed_loop']['decay_time_s']:.2f}",
             f"{kN(r['closed_loop']['peak_tension_N']):.1f}", f"{kN(r['start_static_tension_N']):.1f}",
             f"{kN(r['closed_loop']['min_tension_N']):.1f}", f"{r['closed_loop']['lowering_time_s']:.2f}"]
            for r in summary["robustness"]]
    lines.append(markdown_table(["case", "decay open [s]", "decay closed [s]", "peak T closed [kN]",
                                 "static T at start [kN]", "min T closed [kN]", "lowering closed [s]"], rows))
    lines += ["", "The peak tension is the static tension at the start (no drive can change it); with the span "
              "20 % heavier it is above 162 kN before the drum turns.", "",
              "## Modal table", ""]
    rows = [[f"{m['omega_rad']:.2f}", m["mode"], f"{m['frequency_hz']:.3f}", f"{m['damping_ratio']:.4f}"]
            for m in summary["modes"]]
    lines.append(markdown_table(["ω [rad]", "mode", "frequency [Hz]", "damping ratio"], rows))
    lines += ["", "## Figures", ""] + [f"### {title}\n\n![{title}]({file})\n" for title, file in figures.items()]
    return "\n".join(lines) + "\n"


def _mode_cell(mode: dict) -> str:
    return f"{mode['frequency_hz']:.2f} Hz / {mode['damping_ratio']:.3f}"
