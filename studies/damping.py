"""Damping the start-up oscillation: modal table, gain-scheduled tension feedback and input shaping,
designed on the linear models and checked on the nonlinear one, for the engine path and a hydraulic drive.

Writes results/damping/: summary.json, report.md and figures.
"""
from __future__ import annotations

import sys
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from controllers.actuators import ACTUATORS  # noqa: E402
from controllers.closed_loop import drive_for  # noqa: E402
from controllers.damping import design_schedule  # noqa: E402
from controllers.evaluation import case_row, dynamic_tension_N  # noqa: E402
from controllers.linearise import Linearizer  # noqa: E402
from controllers.shaping import zvd_shaper  # noqa: E402
from dynamics.drive import drum_speed_from_engine_rpm  # noqa: E402
from dynamics.simulate import Simulator  # noqa: E402
from studies.common import (base_parser, load_parameters, markdown_table, progress, results_folder,  # noqa: E402
                            write_json)
from studies.plotting import figure, kN, save  # noqa: E402

RPMS = (900.0, 1400.0, 1800.0)
MODAL_OMEGAS = np.linspace(0.19, 1.5, 14)
BODE_OMEGAS = (0.4, 1.0, 1.3)
PERTURBATIONS = {  # name: factors on parameters (±20 % as the issue asks)
    "k_c +20 %": {"k_c": 1.2}, "k_c −20 %": {"k_c": 0.8},
    "m_b +20 %": {"m_b": 1.2}, "m_b −20 %": {"m_b": 0.8},
    "damping +20 %": {"b_ft": 1.2, "b_fs": 1.2, "b_ro": 1.2, "b_c": 1.2},
    "damping −20 %": {"b_ft": 0.8, "b_fs": 0.8, "b_ro": 0.8, "b_c": 0.8},
}


def main(argv: list[str] | None = None) -> int:
    parser = base_parser("damping", __doc__.splitlines()[0])
    parser.add_argument("--rpm", type=float, nargs="+", default=list(RPMS),
                        help="engine speeds of the case table (default: 900 1400 1800; allowed (0, 2100])")
    parser.add_argument("--no-robustness", action="store_true", help="skip the ±20 %% parameter cases")
    args = parser.parse_args(argv)
    if any(not 0 < rpm <= 2100 for rpm in args.rpm):
        parser.error(f"--rpm: engine speeds must be in (0, 2100] rpm, got {args.rpm}")
    if args.no_robustness is False and 1400.0 not in args.rpm:
        parser.error("the robustness cases use the 1400-rpm design: include 1400 in --rpm or give --no-robustness")
    params = load_parameters(args.params)
    warnings.filterwarnings("ignore", category=RuntimeWarning, module="control")
    linearizer = Linearizer(params)
    sim = linearizer.simulator
    progress("modal table along the path")
    modes = [m for w in MODAL_OMEGAS for m in linearizer.modes(linearizer.at(w, drum_speed_from_engine_rpm(1400.0, params)))]
    start_point = linearizer.at(params.omega0_rad, drum_speed_from_engine_rpm(1400.0, params))
    start_mode = linearizer.mode_of(start_point, start_point.system.A, "span/cable")
    shaper = zvd_shaper(start_mode["frequency_hz"], start_mode["damping_ratio"])

    cases, designs, trajectories = [], {}, {}
    for rpm in args.rpm:
        speed = drum_speed_from_engine_rpm(rpm, params)
        for actuator_name in ("ideal", *ACTUATORS):
            actuator = ACTUATORS.get(actuator_name)
            schedule = None
            if actuator is not None:
                progress(f"{rpm:.0f} rpm: gain schedule for the {actuator_name} drive")
                schedule, points = design_schedule(linearizer, speed, actuator)
                designs[(rpm, actuator_name)] = (schedule, points)
            for controller in ("none", "zvd") if actuator is None else ("none", "zvd", "feedback", "zvd+feedback"):
                trajectory = sim.run(drive_for(sim, speed, controller, actuator, schedule, shaper))
                row = {"rpm": rpm, "actuator": actuator_name, "controller": controller, **case_row(trajectory)}
                cases.append(row)
                trajectories[(rpm, actuator_name, controller)] = trajectory
                progress(f"{rpm:.0f} rpm, {actuator_name}, {controller}: decay {row['decay_time_s']:.2f} s, "
                         f"lowering {row['lowering_time_s']:.2f} s, min T {row['min_tension_N'] / 1e3:.1f} kN")

    robustness = []
    if not args.no_robustness:
        progress("robustness: ±20 % cable stiffness, span mass, damping, controller designed on nominal")
        robustness = robustness_cases(params, designs[(1400.0, "hydraulic")][0])

    with results_folder(args.out) as out:
        figures = plot_all(modes, designs, trajectories, out)
        summary = {
            "cases": cases, "modes": modes,
            "shaper": {"name": shaper.name, "times_s": shaper.times_s.tolist(),
                       "amplitudes": shaper.amplitudes.tolist(), "frequency_hz": shaper.frequency_hz,
                       "damping_ratio": shaper.damping_ratio},
            "designs": [{"rpm": rpm, "actuator": act, "omega_rad": p.omega_rad, "gain_rad_s_per_N": p.gain_rad_s_per_N,
                         "washout_rad_s": p.washout_rad_s, "gain_margin": p.gain_margin,
                         "phase_margin_deg": p.phase_margin_deg, "crossover_hz": p.crossover_hz,
                         "open_loop_span": p.open_loop_span, "closed_loop_span": p.closed_loop_span}
                        for (rpm, act), (_, points) in designs.items() for p in points],
            "robustness": robustness,
            "actuators": {name: {"time_constant_s": a.time_constant_s, "description": a.description}
                          for name, a in ACTUATORS.items()},
        }
        write_json(out / "summary.json", summary)
        (out / "report.md").write_text(report(summary, figures))
    progress(f"wrote {args.out}")
    return 0


def robustness_cases(params, schedule) -> list[dict]:
    """Open and closed loop at 1400 rpm on each perturbed bridge, the controller designed on nominal."""
    speed = drum_speed_from_engine_rpm(1400.0, params)
    rows = []
    for name, factors in PERTURBATIONS.items():
        perturbed = params.replace(**{k: getattr(params, k) * f for k, f in factors.items()})
        psim = Simulator(perturbed, "consistent", unilateral=True)
        rows.append({"case": name, "open_loop": case_row(psim.run(drive_for(psim, speed, "none"))),
                     "closed_loop": case_row(psim.run(drive_for(psim, speed, "feedback", ACTUATORS["hydraulic"],
                                                                schedule))),
                     "start_static_tension_N": float(np.array(psim.model.outputs(
                         psim.start.state, 0.0, psim.start.parameter_vector)).ravel()[
                         psim.model.output_names.index("static_tension_N")])})
    return rows


def plot_all(modes, designs, trajectories, out: Path) -> dict[str, str]:
    figures = {}
    fig, ax = figure(2, 1)
    for name in sorted({m["mode"] for m in modes}):
        pts = [(m["omega_rad"], m["frequency_hz"], m["damping_ratio"]) for m in modes if m["mode"] == name]
        w, f, z = zip(*pts)
        ax[0, 0].plot(w, f, "o-", label=name)
        ax[1, 0].plot(w, z, "o-", label=name)
    ax[0, 0].set(ylabel="frequency [Hz]", yscale="log", title="Modes along the path (1400 rpm drum speed)")
    ax[1, 0].set(ylabel="damping ratio", xlabel="span angle ω [rad] (1.5 = start, 0.19 = end)", yscale="log")
    ax[0, 0].legend()
    figures["Modal frequencies and damping along the path"] = save(fig, out / "modes.png")

    fig, ax = figure(2, 1)
    rpm = 1400.0 if (1400.0, "hydraulic") in designs else next(iter(designs))[0]
    points = {round(p.omega_rad, 2): p for p in designs[(rpm, "hydraulic")][1]}
    freq = np.logspace(-1, 2, 400) * 2 * np.pi
    for target in (0.4, 1.0, 1.3):
        p = points[min(points, key=lambda w: abs(w - target))]
        response = p.loop(1j * freq)
        ax[0, 0].loglog(freq / 2 / np.pi, np.abs(response),
                        label=f"ω = {p.omega_rad:.2f}: GM {p.gain_margin:.3g}, PM {p.phase_margin_deg:.0f}°")
        ax[1, 0].semilogx(freq / 2 / np.pi, np.degrees(np.unwrap(np.angle(response))))
    ax[0, 0].axhline(1.0, color="k", linewidth=0.6)
    ax[1, 0].axhline(-180.0, color="k", linewidth=0.6)
    ax[0, 0].set(ylabel="|L|", title=f"Loop L = −P·G_a·K at three scheduling points (hydraulic, {rpm:.0f} rpm)")
    ax[1, 0].set(ylabel="phase [°]", xlabel="frequency [Hz]")
    ax[0, 0].legend()
    figures["Bode plots and margins of the damping loop"] = save(fig, out / "bode.png")

    fig, ax = figure(3, 1, height=2.6)
    for key, label in (((rpm, "ideal", "none"), "open loop (paper's drive)"),
                       ((rpm, "hydraulic", "feedback"), "hydraulic + feedback"),
                       ((rpm, "engine", "none"), "engine lag only"),
                       ((rpm, "ideal", "zvd"), "ZVD shaper")):
        tr = trajectories[key]
        ax[0, 0].plot(tr.t_s, tr["omega_rate_rad_s"], linewidth=0.8, label=label)
        ax[1, 0].plot(tr.t_s, kN(tr.tension_N), linewidth=0.8, label=label)
        ax[2, 0].plot(tr.t_s, kN(dynamic_tension_N(tr)), linewidth=0.8, label=label)
    for a in ax[:, 0]:
        a.set_xlim(0, 15)
    ax[0, 0].set(ylabel="span rate [rad/s]", title=f"{rpm:.0f} rpm: open loop against damped")
    ax[1, 0].set(ylabel="tension [kN]")
    ax[2, 0].set(ylabel="T − T_static [kN]", xlabel="t [s]")
    ax[0, 0].legend(fontsize=7)
    figures["Span rate and tension, open and closed loop"] = save(fig, out / "open_closed_1400rpm.png")
    return figures


def report(summary: dict, figures: dict[str, str]) -> str:
    lines = ["# Damping the start-up oscillation", "",
             "Decay time: last instant the dynamic tension T − T_static exceeds 5 % of its first peak (first 3 s); "
             "tension swing: peak-to-peak of T − T_static over the first 15 s. Consistent, unilateral model. "
             f"Shaper: {summary['shaper']['name']} on the start's span/cable mode "
             f"({summary['shaper']['frequency_hz']:.3f} Hz, ζ {summary['shaper']['damping_ratio']:.3f}).", "",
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
             f"{d['open_loop_span']['frequency_hz']:.2f} Hz / {d['open_loop_span']['damping_ratio']:.3f}",
             f"{d['closed_loop_span']['frequency_hz']:.2f} Hz / {d['closed_loop_span']['damping_ratio']:.3f}"]
            for d in summary["designs"]]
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


if __name__ == "__main__":
    sys.exit(main())
