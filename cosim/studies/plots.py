"""PNG figures of a run like the paper's Figs. 3-7: response vs reference, tracking
error, error in virtual control eta, and voltage.

A figure is drawn from the run's rows in memory or from its `.npy` file, read in chunks.
Runs longer than `MAX_POINTS` are decimated per column to the minimum and the maximum of
each of MAX_POINTS / 2 equal runs of rows (in time order), so every peak and every
excursion stays visible while the figure holds a few thousand points whatever the run's
length (an 8-inch panel at 100 dpi is 800 pixels wide).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from pathlib import Path

import matplotlib
import numpy as np

from cosim.master.recording import READ_ROWS, npy_layout, read_chunks

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

MAX_POINTS = 4000  # points per curve at most
REFERENCE_COLORS = ("tab:green", "tab:red", "tab:purple", "tab:brown")  # one per reference run


def decimate(chunks: Iterable[np.ndarray], rows: int, columns: Sequence[str],
             max_points: int = MAX_POINTS) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Per column, (time, value) of at most max_points points: every row when there are
    no more than max_points, else the min and the max of each bucket of rows, in time
    order. `chunks` gives the `rows` rows in order (any chunk sizes)."""
    if max_points < 2:
        raise ValueError(f"max_points = {max_points!r} must be >= 2")
    bucket = 1 if rows <= max_points else math.ceil(rows / (max_points // 2))
    out: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {c: [] for c in columns}
    carry: np.ndarray | None = None

    def take(block: np.ndarray) -> None:
        t = block["time"]
        n = len(block) // bucket * bucket if bucket > 1 else len(block)
        for c in columns:
            y = block[c].astype(np.float64)
            if bucket == 1:
                out[c].append((t.copy(), y))
                continue
            yb = y[:n].reshape(-1, bucket)
            base = np.arange(0, n, bucket)
            lo, hi = base + yb.argmin(axis=1), base + yb.argmax(axis=1)
            if n < len(block):  # the last, shorter bucket
                rest = y[n:]
                lo = np.append(lo, n + rest.argmin())
                hi = np.append(hi, n + rest.argmax())
            first, second = np.minimum(lo, hi), np.maximum(lo, hi)
            idx = np.stack([first, second], axis=1).ravel()
            out[c].append((t[idx], y[idx]))

    for chunk in chunks:
        block = chunk if carry is None else np.concatenate([carry, chunk])
        whole = len(block) // bucket * bucket
        if whole:
            take(block[:whole])
        carry = block[whole:] if whole < len(block) else None
    if carry is not None and len(carry):
        take(carry)
    return {c: (np.concatenate([p[0] for p in parts]) if parts else np.empty(0),
                np.concatenate([p[1] for p in parts]) if parts else np.empty(0))
            for c, parts in out.items()}


PANELS = (
    ("proximal angle [deg]", (("plant.theta1", "theta1 (response)", "-"),
                              ("controller.theta1_d", "theta1_d (reference)", "--")), True),
    ("tracking error e [deg]", (("controller.e", None, "-"),), True),
    ("error in virtual\ncontrol eta [N.m]", (("controller.eta", None, "-"),), False),
    ("voltage E [V]", (("plant.E", None, "-"),), False),
)


def plot_run(source: np.ndarray | str | Path, title: str, path: str | Path,
             max_points: int = MAX_POINTS, references: Sequence[tuple[str, object]] = (),
             e_max: float | None = None, dpi: int = 150, subtitle: str = "") -> Path:
    """Four stacked panels over time from rows (a structured array) or a .npy file, in the
    format of path's suffix (png, pdf, svg); columns the run did not record are left out.
    `subtitle`, a second line under the title: what the run changed from the FMUs' defaults
    (cosim.studies.params.RunParameters.subtitle).

    references: (label, trajectory with time, theta1 and E) drawn over the co-simulation
    (the monolithic runs). The held voltage is drawn as steps; when the voltage limit
    e_max acts, E_demand and +-e_max are drawn too and the title says for how long.
    """
    curves = _curves(source, max_points)
    limited = 0.0
    if e_max is not None and "controller.E_demand" in curves:
        t, demand = curves["controller.E_demand"]
        over = np.abs(demand) > e_max
        if over.any():
            dt = np.diff(t, append=t[-1])
            limited = float(np.sum(dt[over]))
    fig, axes = plt.subplots(4, 1, figsize=(8, 10), sharex=True)
    for ax, (label, panel, degrees) in zip(axes, PANELS):
        drawn = _draw_columns(ax, panel, degrees, curves)
        if label.startswith("voltage") and limited > 0.0:
            t, demand = curves["controller.E_demand"]
            ax.plot(t, demand, ":", drawstyle="steps-post", label="E_demand (before the limit)")
            for sign in (1, -1):
                ax.axhline(sign * e_max, color="grey", lw=0.8, ls="--",
                           label="+-E_max" if sign > 0 else None)
            drawn = True
        drawn = _draw_references(ax, label, references) or drawn
        if drawn:
            ax.legend(loc="best", fontsize=8)
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
    if limited > 0.0:
        title += f"; voltage limited at +-{e_max:g} V for {limited:.2f} s"
    if subtitle:
        title += "\n" + _wrapped(subtitle)
    axes[0].set_title(title, fontsize=10 if not subtitle else 9)
    axes[-1].set_xlabel("time [s]")
    # fixed margins (tight_layout measures every text once more: a third of the drawing)
    top = 0.96 - 0.014 * title.count("\n")
    fig.subplots_adjust(left=0.12, right=0.97, top=top, bottom=0.055, hspace=0.12)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


def _wrapped(text: str, width: int = 100) -> str:
    """Text broken into lines of at most about width characters (a 9-point line across
    the 8-inch figure), at most three of them."""
    import textwrap

    lines = textwrap.wrap(text, width)
    return "\n".join(lines[:3]) + (" ..." if len(lines) > 3 else "")


def _curves(source: np.ndarray | str | Path, max_points: int
            ) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """The panels' columns the source has (and E_demand), decimated, read in whole buckets."""
    if isinstance(source, (str, Path)):
        dtype, rows, _ = npy_layout(source)
    else:
        dtype, rows = source.dtype, len(source)
    bucket = 1 if rows <= max_points else math.ceil(rows / (max_points // 2))
    per_read = max(bucket, READ_ROWS // bucket * bucket)  # whole buckets per read
    if isinstance(source, (str, Path)):
        chunks = read_chunks(source, per_read)
    else:
        chunks = (source[i:i + per_read] for i in range(0, rows, per_read))
    wanted = [c for _, panel, _ in PANELS for c, _, _ in panel if c in dtype.names]
    if "controller.E_demand" in dtype.names:
        wanted.append("controller.E_demand")
    return decimate(chunks, rows, wanted, max_points)


def _draw_columns(ax, panel: tuple, degrees: bool,
                  curves: dict[str, tuple[np.ndarray, np.ndarray]]) -> bool:
    """A panel's recorded columns (the held voltage as steps); whether any has a legend."""
    drawn = False
    for column, legend, style in panel:
        if column not in curves:
            continue
        t, y = curves[column]
        held = column == "plant.E"
        ax.plot(t, np.degrees(y) if degrees else y, style, zorder=3,
                label=("E (held per step)" if held else legend),
                drawstyle="steps-post" if held else "default")
        drawn = drawn or legend is not None or held
    return drawn


def _draw_references(ax, label: str, references: Sequence[tuple[str, object]]) -> bool:
    """The monolithic runs over the angle and the voltage panels; whether any was drawn."""
    drawn = False
    for (name, tr), color in zip(references, REFERENCE_COLORS):
        if label.startswith("proximal"):
            ax.plot(tr.time, np.degrees(tr.theta1), lw=0.8, alpha=0.8, color=color, label=name,
                    zorder=2)
            drawn = True
        elif label.startswith("voltage"):
            ax.plot(tr.time, tr.E, lw=0.8, alpha=0.8, color=color, label=name, zorder=2,
                    drawstyle="steps-post" if "ZOH" in name else "default")
            drawn = True
    return drawn
