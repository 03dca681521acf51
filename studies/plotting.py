"""Shared plotting for the studies: one style, rpm colour map, limit lines, saving PNGs."""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

plt.rcParams.update({"figure.dpi": 110, "axes.grid": True, "grid.alpha": 0.3, "legend.fontsize": 8})


def rpm_colours(rpms) -> dict[float, tuple]:
    """A colour per engine speed, dark (slow) to bright (fast)."""
    cmap = plt.get_cmap("viridis")
    rpms = list(rpms)
    return {rpm: cmap(i / max(len(rpms) - 1, 1)) for i, rpm in enumerate(rpms)}


def figure(rows: int = 1, cols: int = 1, width: float = 7.0, height: float = 3.2):
    """A figure with rows × cols axes (always a 2-D array of axes)."""
    fig, axes = plt.subplots(rows, cols, figsize=(width, height * rows), squeeze=False)
    return fig, axes


def limit_line(ax, value: float, label: str, colour: str = "crimson") -> None:
    """A dashed horizontal limit with its label."""
    ax.axhline(value, color=colour, linestyle="--", linewidth=1.0, label=label)


def save(fig, path: Path) -> str:
    """Save a PNG, close the figure, return the file name for the report."""
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return Path(path).name


def kN(values) -> np.ndarray:
    """Newtons to kilonewtons."""
    return np.asarray(values) / 1000.0
