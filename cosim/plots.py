"""PNG figures of a run like the paper's Figs. 3-7: response vs reference, tracking
error, error in virtual control eta, and voltage."""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def plot_run(columns: list[str], rows: list[tuple], title: str, path: str | Path) -> Path:
    """Four stacked panels over time; missing monitoring columns are left out."""
    col = {name: [r[i] for r in rows] for i, name in enumerate(columns)}
    t = col["time"]
    deg = [math.degrees(v) for v in col["plant.theta1"]]
    fig, axes = plt.subplots(4, 1, figsize=(8, 10), sharex=True)
    ax = axes[0]
    ax.plot(t, deg, label="theta1 (response)")
    if "controller.theta1_d" in col:
        ax.plot(t, [math.degrees(v) for v in col["controller.theta1_d"]], "--",
                label="theta1_d (reference)")
    ax.set_ylabel("proximal angle [deg]")
    ax.legend(loc="best")
    ax.set_title(title)
    ax = axes[1]
    if "controller.e" in col:
        ax.plot(t, [math.degrees(v) for v in col["controller.e"]])
    ax.set_ylabel("tracking error e [deg]")
    ax = axes[2]
    if "controller.eta" in col:
        ax.plot(t, col["controller.eta"])
    ax.set_ylabel("error in virtual\ncontrol eta [N.m]")
    ax = axes[3]
    ax.plot(t, col["plant.E"])
    ax.set_ylabel("voltage E [V]")
    ax.set_xlabel("time [s]")
    for a in axes:
        a.grid(True, alpha=0.3)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
