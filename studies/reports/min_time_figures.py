"""Figures of the minimum-time study: schedules, tension with its limits, overload and braking margin, and
the trade-off over the limit grid."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ocp import Limits
from studies.plotting import figure, kN, limit_line, save

__all__ = ["plot_all"]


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
            proxy = problem.constraints["braking"].values(tr)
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
