"""Minimum-time rpm schedules for the span lowering, verified by re-simulation, against the constant-rpm baseline.

Writes results/min_time/: summary.json, report.md, figures, and schedule_<rpm>rpm.csv/.json per optimum.
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from dynamics.drive import SpeedTable, drum_speed_from_engine_rpm  # noqa: E402
from dynamics.stops import abrupt_stop  # noqa: E402
from dynamics.survey import PAPER_RPMS, constant_rpm_survey, highest_constant_rpm  # noqa: E402
from ocp.braking_check import braking_check  # noqa: E402
from ocp.feasibility import InfeasibleLimits, SolveFailed  # noqa: E402
from ocp.limits import LimitError, Limits  # noqa: E402
from ocp.lowering import SWITCHABLE, MinimumTimeLowering  # noqa: E402
from ocp.schedule import RpmSchedule  # noqa: E402
from ocp.sweep import limit_grid, solve_cases  # noqa: E402
from studies.common import (base_parser, load_parameters, markdown_table, progress, results_folder,  # noqa: E402
                            write_json)
from studies.plotting import figure, kN, limit_line, save  # noqa: E402

LIMIT_FLAGS = {  # command-line flag -> Limits field
    "--tension-max-N": "tension_max_N", "--slack-threshold-N": "slack_threshold_N",
    "--overload-max-N": "overload_max_N", "--residual-sway-max-rad": "residual_sway_max_rad",
    "--brake-factor": "brake_factor", "--rpm-rate-max": "engine_rpm_rate_max", "--idle-rpm": "engine_idle_rpm",
}
GRID = {"engine_rpm_max": [1500.0, 1800.0, 2100.0], "engine_rpm_rate_max": [200.0, 500.0, 1000.0],
        "overload_max_N": [5000.0, 15000.0, 30000.0]}


def parse(argv):
    parser = base_parser("min_time", __doc__.splitlines()[0])
    parser.add_argument("--rpm-max", type=float, nargs="+", default=[1800.0, 2100.0],
                        help="engine rpm ceilings to optimise for (default: 1800 2100; allowed (0, 2100])")
    parser.add_argument("--limits", type=Path, metavar="FILE.toml", help="limits file ([limits] table)")
    for flag, name in LIMIT_FLAGS.items():
        parser.add_argument(flag, type=float, dest=name, help=Limits.describe(name) + f"; default {getattr(Limits(), name)}")
    parser.add_argument("--disable", nargs="*", default=[], choices=SWITCHABLE, metavar="NAME",
                        help=f"switch constraints off: {', '.join(SWITCHABLE)}")
    parser.add_argument("--intervals", type=int, default=150, help="collocation intervals (default 150)")
    parser.add_argument("--no-grid", action="store_true", help="skip the 27-case limit grid and trade-off figure")
    return parser.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    args = parse(argv)
    params = load_parameters(args.params)
    try:
        base = Limits.from_toml(args.limits) if args.limits else Limits()
        base = base.replace(**{name: getattr(args, name) for name in LIMIT_FLAGS.values()
                               if getattr(args, name) is not None})
        per_rpm = [base.replace(engine_rpm_max=rpm) for rpm in args.rpm_max]
    except LimitError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    problems = [MinimumTimeLowering(params, lim, disabled=tuple(args.disable), intervals=args.intervals)
                for lim in per_rpm]
    issues = {lim.engine_rpm_max: p.precheck() for lim, p in zip(per_rpm, problems)}
    if any(issues.values()):
        print(str(InfeasibleLimits([i for v in issues.values() for i in v])), file=sys.stderr)
        print("nothing written", file=sys.stderr)
        return 2

    progress("baseline: ten constant rpms on the consistent, unilateral model")
    baseline = baseline_cases(params, problems[0])
    best_rpm, best_traj = highest_constant_rpm(params, base.tension_max_N, base.slack_threshold_N)
    progress(f"highest constant rpm within tension and slack limits: {best_rpm}")

    optimal, solutions = [], {}
    for lim, problem in zip(per_rpm, problems):
        progress(f"optimal schedule for rpm_max {lim.engine_rpm_max:.0f} (cold start: builds the NLP)")
        t0 = time.perf_counter()
        try:
            solution = problem.solve(progress=progress)
        except (InfeasibleLimits, SolveFailed) as exc:
            print(f"error: rpm_max {lim.engine_rpm_max:.0f}: {exc}", file=sys.stderr)
            print("nothing written", file=sys.stderr)
            return 3
        cold = time.perf_counter() - t0
        t0 = time.perf_counter()
        warm = problem.solve(warm_start=solution, refine=0)
        warm_s = time.perf_counter() - t0
        solutions[lim.engine_rpm_max] = (problem, solution)
        optimal.append(optimal_record(lim, solution, cold, warm_s, warm.iterations, best_traj))

    grid = []
    if not args.no_grid:
        cases = limit_grid(base, **GRID)
        progress(f"limit grid: {len(cases)} cases, each from a cold start")
        grid = solve_cases(params, cases, intervals=args.intervals, progress=progress)

    first_problem, first_solution = solutions[per_rpm[0].engine_rpm_max]
    braking_rows = []
    if "braking" in first_problem.constraints:
        progress("braking proxy against simulated drum stops")
        braking = first_problem.constraints["braking"]
        tr = first_solution.verification.trajectory
        worst_t = tr.t_s[np.argmax(braking.values(tr.states, tr.drum_acceleration_rad_s2))]
        times = np.sort(np.append(np.linspace(0.02, 0.98, 9) * first_solution.lowering_time_s, worst_t))
        braking_rows = braking_check(braking, first_problem.simulator, tr, times)

    with results_folder(args.out) as out:
        files = {}
        for rpm, (problem, solution) in solutions.items():
            stem = f"schedule_{rpm:.0f}rpm"
            solution.schedule.to_csv(out / f"{stem}.csv")
            solution.schedule.to_json(out / f"{stem}.json")
            files[rpm] = stem
            round_trip = problem.verify(RpmSchedule.from_json(out / f"{stem}.json"))
            next(r for r in optimal if r["rpm_max"] == rpm)["round_trip_lowering_time_s"] = round_trip.lowering_time_s
        summary = {
            "baseline": baseline,
            "highest_constant_rpm": {"rpm": best_rpm, "lowering_time_s": best_traj.lowering_time_s if best_traj else None,
                                     "within": ["tension", "slack"]},
            "optimal": optimal,
            "limits": base.to_dict(),
            "disabled_constraints": list(args.disable),
            "brake_tension_limit_N": first_problem.brake_tension_limit_N,
            "model": first_problem.variant,
            "braking_check": braking_rows,
            "grid": grid,
            "schedules": {f"{rpm:.0f}": f"{stem}.csv" for rpm, stem in files.items()},
        }
        figures = plot_all(solutions, baseline_trajectories(params, problems[0], best_rpm), base, braking_rows, grid,
                           out, first_problem.brake_tension_limit_N)
        write_json(out / "summary.json", summary)
        (out / "report.md").write_text(report(summary, figures))
    progress(f"wrote {args.out}")
    return 0


def baseline_cases(params, problem: MinimumTimeLowering) -> list[dict]:
    """The ten paper rpms on the same model: slack, overload, and the snatch of the abrupt stop at the end."""
    cases, trajectories = constant_rpm_survey(params, PAPER_RPMS, problem.variant["cable"],
                                              problem.variant["unilateral"])
    rows = []
    for case, (rpm, tr) in zip(cases, trajectories.items()):
        overload = tr.tension_N - tr.outputs["static_tension_N"]
        stop = abrupt_stop(problem.simulator, tr.states[-1])
        rows.append({**case.as_dict(), "max_overload_N": float(np.max(np.abs(overload))),
                     "end_stop_peak_tension_N": stop.peak_tension_N, "end_stop_sway_rad": stop.sway_amplitude_rad,
                     "meets_tension_and_slack": bool(case.peak_tension_N <= problem.limits.tension_max_N
                                                     and case.min_tension_N >= problem.limits.slack_threshold_N)})
    return rows


def baseline_trajectories(params, problem, best_rpm):
    """Constant-rpm trajectories to draw beside the optima: 1800 rpm and the highest that meets the limits."""
    out = {}
    for label, rpm in (("constant 1800 rpm", 1800.0), (f"constant {best_rpm:.0f} rpm (highest within limits)",
                                                       best_rpm)):
        if rpm:
            out[label] = problem.simulator.run(SpeedTable.constant(drum_speed_from_engine_rpm(rpm, params)))
    return out


def optimal_record(limits: Limits, solution, cold_s: float, warm_s: float, warm_iterations: int, best_traj) -> dict:
    """One optimum's row of summary.json: re-simulated figures, solve statistics, margins."""
    verification = solution.verification
    tr = verification.trajectory
    end = tr.t_s <= solution.lowering_time_s + 1e-9
    record = {
        "rpm_max": limits.engine_rpm_max,
        "lowering_time_s": solution.lowering_time_s,
        "kinematic_bound_s": solution.kinematic_bound_s,
        "above_bound": solution.lowering_time_s / solution.kinematic_bound_s - 1,
        "peak_tension_N": float(tr.tension_N[end].max()),
        "min_tension_N": float(tr.tension_N[end].min()),
        "max_overload_N": float(np.max(np.abs(tr.tension_N[end] - tr.outputs["static_tension_N"][end]))),
        "residual_sway_rad": verification.residual_sway_rad,
        "solve_time_s": solution.solve_time_s,
        "iterations": solution.iterations,
        "cold_s": cold_s,
        "warm_s": warm_s,
        "warm_iterations": warm_iterations,
        "refinements": solution.refinements,
        "intervals": int(solution.collocation.fractions.size),
        "max_constraint_violation": verification.max_relative_violation,
        "verified": verification.passed,
        "margins": verification.worst,
        "below_idle_intervals_s": solution.schedule.below_idle_intervals(),
        "collocation_final_time_s": solution.collocation.final_time_s,
    }
    if best_traj is not None:
        record["faster_than_highest_constant"] = 1 - solution.lowering_time_s / best_traj.lowering_time_s
    return record


def plot_all(solutions, baselines, limits: Limits, braking_rows, grid, out: Path, brake_limit_N: float) -> dict:
    figures = {}
    fig, ax = figure(3, 1, height=2.6)
    for rpm, (problem, sol) in solutions.items():
        sched = sol.schedule
        ax[0, 0].plot(sched.t_s, sched.engine_rpm, label=f"optimal, rpm_max {rpm:.0f}")
        ax[1, 0].plot(sched.t_s, sched.drum_speed_rad_s, label=f"optimal, rpm_max {rpm:.0f}")
        tr = sol.verification.trajectory
        ax[2, 0].plot(tr.t_s, tr["omega_rad"], label=f"optimal, rpm_max {rpm:.0f}")
        for a, b in sched.below_idle_intervals():
            ax[0, 0].axvspan(a, b, color="orange", alpha=0.15)
    for label, tr in baselines.items():
        ax[0, 0].plot(tr.t_s, tr.engine_rpm, "--", linewidth=0.9, label=label)
        ax[1, 0].plot(tr.t_s, tr.drum_speed_rad_s, "--", linewidth=0.9, label=label)
        ax[2, 0].plot(tr.t_s, tr["omega_rad"], "--", linewidth=0.9, label=label)
    ax[0, 0].axhline(limits.engine_idle_rpm, color="orange", linewidth=0.8, label="engine idle (shaded: below)")
    ax[0, 0].set(ylabel="engine [rpm]", title="Schedules: engine rpm, drum speed, span angle")
    ax[1, 0].set(ylabel="drum speed [rad/s]")
    ax[2, 0].set(ylabel="span angle ω [rad]", xlabel="t [s]")
    ax[0, 0].legend(ncol=2)
    figures["Schedules"] = save(fig, out / "schedules.png")

    fig, ax = figure(2, 1)
    for a, zoom in zip(ax[:, 0], (None, 8.0)):
        for rpm, (problem, sol) in solutions.items():
            tr = sol.verification.trajectory
            a.plot(tr.t_s, kN(tr.tension_N), label=f"optimal, rpm_max {rpm:.0f} (re-simulated)")
        for label, tr in baselines.items():
            a.plot(tr.t_s, kN(tr.tension_N), "--", linewidth=0.8, label=label)
        limit_line(a, kN(limits.tension_max_N), "tension limit")
        limit_line(a, kN(limits.slack_threshold_N), "slack threshold", colour="darkorange")
        a.set(ylabel="cable tension [kN]")
        if zoom:
            a.set_xlim(0, zoom); a.set_title(f"first {zoom:.0f} s")
    ax[0, 0].set_title("Cable tension with its limits")
    ax[1, 0].set_xlabel("t [s]")
    ax[0, 0].legend(fontsize=7)
    figures["Tension"] = save(fig, out / "tension.png")

    fig, ax = figure(2, 1)
    for rpm, (problem, sol) in solutions.items():
        tr = sol.verification.trajectory
        overload = tr.tension_N - tr.outputs["static_tension_N"]
        ax[0, 0].plot(tr.t_s, kN(overload), label=f"rpm_max {rpm:.0f}")
        if "braking" in problem.constraints:
            proxy = problem.constraints["braking"].values(tr.states, tr.drum_acceleration_rad_s2)
            ax[1, 0].plot(tr.t_s, kN(brake_limit_N - proxy), label=f"rpm_max {rpm:.0f}: proxy margin")
    for a, b in ((ax[0, 0], limits.overload_max_N), (ax[0, 0], -limits.overload_max_N)):
        limit_line(a, kN(b), "overload limit")
    ax[0, 0].set(ylabel="T − T_static [kN]", title="Dynamic overload")
    if braking_rows:
        t = [r["t_s"] for r in braking_rows]
        ax[1, 0].plot(t, kN(np.array([r["limit_N"] - r["simulated_stop_peak_N"] for r in braking_rows])), "ko",
                      mfc="none", label="simulated dead stops")
    ax[1, 0].axhline(0.0, color="crimson", linestyle="--", linewidth=1.0)
    ax[1, 0].set(ylabel="brake margin [kN]", xlabel="t [s]", title="Braking: holding tension − stop tension")
    ax[1, 0].legend(); ax[0, 0].legend()
    figures["Overload and braking margin"] = save(fig, out / "overload_braking.png")

    solved = [g for g in grid if g["status"] == "solved"]
    if solved:
        rpms = sorted({g["limits"]["engine_rpm_max"] for g in grid})
        fig, ax = figure(1, len(rpms), width=4 * len(rpms), height=3.4)
        for a, rpm in zip(ax[0], rpms):
            for overload in sorted({g["limits"]["overload_max_N"] for g in grid}):
                pts = sorted((g["limits"]["engine_rpm_rate_max"], g["lowering_time_s"]) for g in solved
                             if g["limits"]["engine_rpm_max"] == rpm and g["limits"]["overload_max_N"] == overload)
                if pts:
                    a.plot(*zip(*pts), "o-", label=f"overload ≤ {overload / 1e3:.0f} kN")
            bounds = sorted((g["limits"]["engine_rpm_rate_max"], g["kinematic_bound_s"]) for g in grid
                            if g["limits"]["engine_rpm_max"] == rpm and g["kinematic_bound_s"])
            a.plot(*zip(*sorted(set(bounds))), "k:", label="trapezoid bound")
            a.set(xscale="log", xlabel="engine rate limit [rpm/s]", ylabel="lowering time [s]",
                  title=f"rpm_max {rpm:.0f}")
            a.legend()
        figures["Trade-off: lowering time against rate and overload limits"] = save(fig, out / "tradeoff.png")
    return figures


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
                     f"{o['kinematic_bound_s']:.2f} (+{100 * o['above_bound']:.2f} %)", f"{kN(o['peak_tension_N']):.1f}",
                     f"{kN(o['min_tension_N']):.1f}", "0.00", f"{kN(o['max_overload_N']):.1f}",
                     f"soft landing (sway {o['residual_sway_rad']:.1e} rad)", "yes" if o["verified"] else "NO"])
    lines.append(markdown_table(["case", "lowering time [s]", "trapezoid bound [s]", "peak T [kN]", "min T [kN]",
                                 "slack [s]", "max overload [kN]", "abrupt stop at end: peak T [kN]",
                                 "within limits"], rows))
    if best["rpm"]:
        lines += ["", f"Highest constant rpm within the tension and slack limits: **{best['rpm']:.0f} rpm**, "
                  f"{best['lowering_time_s']:.2f} s."]
    lines += [""] + [f"- rpm_max {o['rpm_max']:.0f}: {100 * o.get('faster_than_highest_constant', 0):.1f} % faster "
                     f"than it; cold solve {o['cold_s']:.1f} s (building included), warm re-solve {o['warm_s']:.2f} s "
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


if __name__ == "__main__":
    sys.exit(main())
