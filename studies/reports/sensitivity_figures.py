"""Figures of the sensitivity study: tornado bars of the local elasticities, Sobol indices, Monte Carlo
histograms; each a PNG in the study's folder."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from robustness.cases import OUTPUT_LABELS, OUTPUTS
from studies.plotting import figure, save

def tornado(local: dict, output: str, path: Path, n: int = 12) -> str:
    """Horizontal bars of the largest elasticities of one output, one bar per local case."""
    cases = list(local)
    score: dict[str, float] = {}
    for case in cases:
        for name, value in local[case][output].items():
            if value is not None:
                score[name] = max(score.get(name, 0.0), abs(value))
    names = [k for k, _ in sorted(score.items(), key=lambda kv: -kv[1])[:n]][::-1]
    fig, axes = figure(1, 1, width=7.0, height=0.35 * max(len(names), 4) + 1.2)
    ax = axes[0, 0]
    height = 0.8 / max(len(cases), 1)
    for j, case in enumerate(cases):
        values = [local[case][output].get(name) or 0.0 for name in names]
        ax.barh(np.arange(len(names)) + (j - (len(cases) - 1) / 2) * height, values, height=height, label=case)
    ax.set_yticks(np.arange(len(names)), names)
    ax.axvline(0.0, color="k", linewidth=0.8)
    ax.set_xlabel("elasticity (∂y/∂p)·p/y")
    ax.set_title(f"local sensitivity of {OUTPUT_LABELS[output]}")
    ax.legend(loc="lower right")
    return save(fig, path)


def sobol_bars(sobol: dict, case: str, path: Path) -> str:
    """S1 and ST with their confidence half-widths, one panel per output."""
    fig, axes = figure(2, 2, width=9.0, height=2.8)
    for ax, output in zip(axes.ravel(), OUTPUTS):
        indices = sobol.get(output)
        ax.set_title(OUTPUT_LABELS[output], fontsize=9)
        if not indices:
            ax.text(0.5, 0.5, "not computed", ha="center", va="center", transform=ax.transAxes)
            continue
        names = list(indices)
        x = np.arange(len(names))
        s1, st = ([indices[n][key] or 0.0 for n in names] for key in ("S1", "ST"))
        s1_conf, st_conf = ([indices[n][key] or 0.0 for n in names] for key in ("S1_conf", "ST_conf"))
        ax.bar(x - 0.2, s1, 0.4, yerr=s1_conf, capsize=2, label="S1 (first order)")
        ax.bar(x + 0.2, st, 0.4, yerr=st_conf, capsize=2, label="ST (total)")
        ax.set_xticks(x, names, rotation=30, ha="right", fontsize=7)
        ax.set_ylim(min(-0.1, min(s1) - 0.1), max(1.1, max(st + s1) + 0.1))
    axes[0, 0].legend(fontsize=7)
    fig.suptitle(f"Sobol indices, {case} (95 % confidence intervals)", fontsize=10)
    return save(fig, path)


def histograms(values: dict[str, list[float]], not_reached: int, tension_max_N: float, overrun_s: float, case: str,
               path: Path) -> str:
    """Monte Carlo histograms of peak tension and lowering time, with the limit and the overrun threshold."""
    fig, axes = figure(1, 2, width=9.0, height=3.2)
    ax = axes[0, 0]
    ax.hist(np.asarray(values["peak_tension_N"]) / 1e3, bins=30, color="tab:blue", alpha=0.8)
    ax.axvline(tension_max_N / 1e3, color="crimson", linestyle="--", label=f"limit {tension_max_N / 1e3:.0f} kN")
    ax.set_xlabel("peak tension [kN]"); ax.set_ylabel("samples"); ax.legend()
    ax = axes[0, 1]
    times = [t for t in values["lowering_time_s"] if t is not None]
    if times:
        ax.hist(times, bins=30, color="tab:green", alpha=0.8)
    ax.axvline(overrun_s, color="crimson", linestyle="--", label=f"overrun threshold {overrun_s:.1f} s")
    title = f"{not_reached} samples never horizontal (overrun)" if not_reached else "every sample reached horizontal"
    ax.set_title(title, fontsize=9)
    ax.set_xlabel("lowering time [s]"); ax.legend()
    fig.suptitle(f"Monte Carlo, {case}", fontsize=10)
    return save(fig, path)


def make_figures(summary: dict, mc_values: dict[str, dict[str, list]], out: Path) -> dict[str, str]:
    """Every figure of the report; name -> file."""
    files = {}
    for output in OUTPUTS:
        files[f"tornado_{output}"] = tornado(summary["local"], output, out / f"tornado_{output}.png")
    for case, sobol in summary["sobol"].items():
        files[f"sobol_{case}"] = sobol_bars(sobol, case, out / f"sobol_{case}.png")
    for case, mc in summary["monte_carlo"].items():
        values = mc_values[case]
        files[f"histograms_{case}"] = histograms(values, mc["p_end_not_reached_events"], mc["tension_max_N"],
                                                 mc["overrun_threshold_s"], case, out / f"histograms_{case}.png")
    return files
