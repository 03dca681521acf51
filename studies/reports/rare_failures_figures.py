"""The rare-failure study's figures: the margin's distribution, the margin over the search, the worst cases' runs."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from studies.plotting import figure, kN, limit_line, save
from studies.reports.closed_loop import LABELS

__all__ = ["controller_label", "plot_margins", "plot_search", "plot_worst"]


def controller_label(name: str) -> str:
    """A controller's label in the figures and the report (the closed-loop study's), its name if it has none."""
    return LABELS.get(name, name)


def plot_margins(summary: dict, out: Path) -> str:
    """The margin's distribution over the random inputs (subset simulation's first level: plain draws)."""
    fig, axes = figure(1, 1, width=7.0, height=3.6)
    ax = axes[0, 0]
    for row in summary["controllers"]:
        values = np.asarray(row["margins_sampled"], dtype=float)
        if values.size:
            ax.hist(values, bins=40, histtype="step", lw=1.1,
                    label=f"{controller_label(row['name'])} ({values.size} runs)")
    ax.axvline(0.0, color="crimson", lw=1.0, label="failure: margin < 0")
    ax.set_xlabel("robustness margin (least of the normalised margins) [-]")
    ax.set_ylabel("runs")
    ax.set_title("the margin over drawn bridges, sites, gusts and noise")
    ax.legend(fontsize=7)
    return save(fig, out / "margins.png")


def plot_search(summary: dict, out: Path) -> str:
    """The least margin found so far against the runs spent: the search beside a plain Monte Carlo."""
    fig, axes = figure(1, 1, width=7.0, height=3.6)
    ax = axes[0, 0]
    for k, row in enumerate(summary["controllers"]):
        colour = f"C{k}"
        search, mc = row["search"]["running_minimum"], row["search"]["monte_carlo_running_minimum"]
        ax.plot(np.arange(1, len(search) + 1), search, color=colour, lw=1.2,
                label=f"{controller_label(row['name'])}: search")
        ax.plot(np.arange(1, len(mc) + 1), mc, color=colour, lw=0.9, ls="--", label="  Monte Carlo, same runs")
    ax.axhline(0.0, color="crimson", lw=0.8)
    ax.set_yscale("symlog", linthresh=0.1)  # a landing missed by degrees is hundreds below 0; a near miss is 0.01
    ax.set_xlabel("runs")
    ax.set_ylabel("least margin so far [-]")
    ax.set_title("the margin over the search")
    ax.legend(fontsize=7)
    return save(fig, out / "search.png")


def plot_worst(result, out: Path) -> str:
    """Each controller's worst case re-simulated: the span above horizontal, the tension and the drum speed."""
    fig, axes = figure(3, 1, width=8.0, height=6.5)
    limits = result.summary["limits"]
    for row in result.summary["controllers"]:
        if result.worst_items[row["name"]]["worst"] is None:
            continue
        run = result.tasks[row["name"]].simulate(result.worst_items[row["name"]]["worst"])[0]
        tr = run.trajectory
        label = f"{controller_label(row['name'])} (margin {row['worst_case']['margin']:+.3f})"
        axes[0, 0].plot(tr.t_s, np.degrees(tr["centroid_angle_rad"] - tr.params.end_centroid_angle_rad), lw=0.9,
                        label=label)
        axes[1, 0].plot(tr.t_s, kN(tr.tension_N), lw=0.9)
        axes[2, 0].plot(tr.t_s, tr["drum_speed_rad_s"], lw=0.9)
    axes[0, 0].set_ylabel("span above\nhorizontal [°]")
    axes[0, 0].legend(fontsize=7)
    axes[1, 0].set_ylabel("tension [kN]")
    limit_line(axes[1, 0], limits["tension_max_N"] / 1e3, "tension limit")
    axes[2, 0].set_ylabel("drum speed [rad/s]")
    axes[2, 0].set_xlabel("time [s]")
    axes[0, 0].set_title("the worst case found for each controller")
    return save(fig, out / "worst_case.png")
