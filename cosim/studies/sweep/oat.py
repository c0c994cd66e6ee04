"""The one-at-a-time mismatch study (`cosim sweep --study oat`): the controller's model of
one plant parameter off by -spread and by +spread, the others as the plant's, one run each,
after one run with the model right; the parameters ranked by how far each moves a figure
of merit from that run's, drawn as a tornado (one panel per figure).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from fmu_src.model import FingerParameters

from .specs import MISMATCH, NOT_RUN, RunSpec

# What the tornado's two panels show, by scenario: the step's max |e| is the step itself
# (60 deg in every run), the cubic never settles (it has no step)
PANELS = {"step": ("settling_time_s", "overshoot_deg"),
          "cubic": ("max_error_deg", "peak_voltage_V")}
LABELS = {"settling_time_s": "settling time 2 % [s]", "overshoot_deg": "overshoot [deg]",
          "max_error_deg": "max |e| [deg]", "peak_voltage_V": "peak |E| [V]"}


def oat_specs(spread: float = 0.2) -> list[RunSpec]:
    """Run 0: the controller's model equal to the plant; then, for each MISMATCH
    parameter in turn, its model value at (1 - spread) and at (1 + spread) times the
    plant's, the others the plant's. The values are rounded to 12 significant digits, so
    that 0.05 · 0.8 is written 0.04, not 0.04000000000000001."""
    nominal = FingerParameters()
    specs = [RunSpec(0, ())]
    for name in MISMATCH:
        for factor in (1 - spread, 1 + spread):
            value = float(f"{getattr(nominal, name) * factor:.12g}")
            specs.append(RunSpec(len(specs), ((name, value),)))
    return specs


@dataclass(frozen=True)
class Effect:
    """What one parameter's model error does to one figure of merit: its value with the
    model right (`nominal`), with the parameter's model at -spread (`low`) and at +spread
    (`high`); None where the run failed, infinite where an ok run has no such figure (it
    never settles within the run)."""

    name: str
    nominal: float | None
    low: float | None
    high: float | None

    @property
    def size(self) -> float:
        """How far the figure moves: the larger of |low - nominal| and |high - nominal|;
        infinite when a run failed or never settles (it ranks first), 0 when the nominal
        run has no finite figure."""
        if self.nominal is None or not math.isfinite(self.nominal):
            return 0.0
        return max(math.inf if v is None else abs(v - self.nominal)
                   for v in (self.low, self.high))


def varied(row: dict) -> str | None:
    """The MISMATCH parameter an oat row varies (None for the nominal run)."""
    names = [n for n in MISMATCH if row.get(n) is not None and row.get(n) != ""]
    return names[0] if names else None


def oat_effects(rows: list[dict], figure: str) -> list[Effect]:
    """The effect of each varied parameter on `figure` (a row field), largest first (ties
    in MISMATCH order). Rows of failed runs count as a lost figure; rows not run are left
    out, and so is a parameter with no row run."""
    def value(row: dict | None) -> float | None:
        if row is None or row.get("status") != "ok":
            return None
        return math.inf if row.get(figure) in (None, "") else float(row[figure])

    nominal = next((r for r in rows if varied(r) is None and r.get("status") == "ok"), None)
    plant = FingerParameters()
    effects = []
    for name in MISMATCH:
        mine = [r for r in rows if varied(r) == name and r.get("status") != NOT_RUN]
        if not mine:
            continue
        low = [r for r in mine if float(r[name]) < getattr(plant, name)]
        high = [r for r in mine if r not in low]
        effects.append(Effect(name, value(nominal), value(low[0] if low else None),
                              value(high[0] if high else None)))
    return sorted(effects, key=lambda e: -e.size)


def plot_tornado(rows: list[dict], path: Path, title: str, scenario: str,
                 spread: float) -> Path:
    """The tornado: for each of the scenario's two PANELS, one bar per parameter from the
    run with the model right to the run with that parameter's model at -spread (blue) and
    at +spread (orange), the largest effect on top; a failed run is a red bar to the
    panel's edge."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figures = PANELS.get(scenario, PANELS["cubic"])
    fig, axes = plt.subplots(1, len(figures), figsize=(12, 0.35 * len(MISMATCH) + 1.8),
                             squeeze=False)
    for ax, figure in zip(axes[0], figures):
        _tornado_panel(ax, oat_effects(rows, figure), figure, spread)
    ok = sum(r.get("status") == "ok" for r in rows)
    fig.suptitle(f"{title}: one parameter of the controller's model at -{100 * spread:g} % "
                 f"and +{100 * spread:g} % at a time ({ok} of {len(rows)} runs ok)")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def _tornado_panel(ax, effects: list[Effect], figure: str, spread: float) -> None:
    """One panel: two bars per parameter (-spread above, +spread below) from the nominal
    run's value, the largest effect on top; a run that failed (red) or never settles
    (grey, hatched) reaches the panel's edge."""
    from matplotlib.patches import Patch

    ranked = effects[::-1]  # barh draws from the bottom
    nominal = next((e.nominal for e in effects if e.nominal is not None), None)
    if nominal is None or not math.isfinite(nominal):
        ax.text(0.5, 0.5, f"no {LABELS[figure]} in the run with the model right",
                ha="center", va="center", transform=ax.transAxes)
        ax.set_axis_off()
        return
    finite = [v for e in effects for v in (e.low, e.high)
              if v is not None and math.isfinite(v)] + [nominal]
    span = (max(finite) - min(finite)) or 1.0
    edges = (min(finite) - 0.05 * span, max(finite) + 0.05 * span)
    sides = ((-0.2, "tab:blue", edges[0]), (+0.2, "tab:orange", edges[1]))
    for i, e in enumerate(ranked):
        for (offset, color, edge), v in zip(sides, (e.low, e.high)):
            if v is None or not math.isfinite(v):
                ax.barh(i + (-offset), edge - nominal, height=0.4, left=nominal,
                        color="tab:red" if v is None else "0.75",
                        hatch=None if v is None else "//")
            else:
                ax.barh(i + (-offset), v - nominal, height=0.4, left=nominal, color=color)
    ax.axvline(nominal, color="k", lw=0.8)
    ax.set_yticks(range(len(ranked)), [e.name for e in ranked])
    ax.set_xlim(*edges)
    ax.set_xlabel(f"{LABELS[figure]} (line: the controller's model right)")
    handles = [Patch(color="tab:blue", label=f"model -{100 * spread:g} %"),
               Patch(color="tab:orange", label=f"model +{100 * spread:g} %"),
               Patch(color="tab:red", label="the run failed"),
               Patch(facecolor="0.75", hatch="//", label="never settles")]
    ax.legend(handles=handles, fontsize=8, loc="lower right")
    ax.grid(True, axis="x", alpha=0.3)
