"""A sweep's report: its rows as CSV and its figures of merit against what it varied."""

from __future__ import annotations

import csv
import io
import math
import numbers
from pathlib import Path

from cosim.master.checkpoint import write_atomically
from fmu_src.model import FingerParameters

from .oat import plot_tornado
from .specs import FIELDS, MISMATCH, NOT_RUN


def write_rows(rows: list[dict], path: Path, lines: RowLines | None = None) -> None:
    """CSV with the sweep's varied parameters first, then the figures; every number as
    `cell` writes it. Written atomically (a temporary file renamed over the CSV): a process
    killed meanwhile leaves the CSV that was there, whole. `lines`: the rows' lines as
    formatted for an earlier write, reused where a row and the header are the same (the
    journal writes the CSV again and again as rows arrive)."""
    params = sorted({k for r in rows for k in r} - set(FIELDS))
    path.parent.mkdir(parents=True, exist_ok=True)
    names = ("run", *params, *FIELDS[1:])
    lines = lines if lines is not None else RowLines()
    text = "".join([_csv_line(names), *(lines.line(r, names) for r in rows)])
    write_atomically(path, text.encode("utf-8"))


def _csv_line(cells) -> str:
    """One CSV line as csv.writer writes it (what csv.DictWriter writes for a row)."""
    text = io.StringIO(newline="")
    csv.writer(text).writerow(cells)
    return text.getvalue()


class RowLines:
    """The CSV line of each row, formatted once for a header: a row (by its run) equal to
    the one formatted before, under the same header, gets the same line again."""

    def __init__(self) -> None:
        self._names: tuple[str, ...] = ()
        self._lines: dict[object, tuple[dict, str]] = {}

    def line(self, row: dict, names: tuple[str, ...]) -> str:
        """The row's line under the header `names`."""
        if names != self._names:
            self._names, self._lines = names, {}
        run = row.get("run")
        kept = self._lines.get(run)
        if kept is not None and kept[0] == row:
            return kept[1]
        text = _csv_line([cell(row.get(k)) for k in names])
        self._lines[run] = (dict(row), text)  # a copy: a row changed in place is formatted again
        return text


def cell(value: object) -> str:
    """A CSV cell: a float as Python's repr of it, the shortest text that reads back to
    the same float (a grid value typed 0.83 stays 0.83; a drawn value has up to 17
    significant digits, all needed to read it back), numpy's floats alike; an integer or
    a text as it is; nothing (None) as an empty cell."""
    if value is None:
        return ""
    if type(value) is float:  # the common case first: what the checks below give it
        return repr(value)
    if isinstance(value, (bool, str)):
        return str(value)
    if isinstance(value, numbers.Integral):
        return str(int(value))
    if isinstance(value, numbers.Real):
        return repr(float(value))
    return str(value)


def plot_rows(rows: list[dict], path: Path, title: str, study: str = "mismatch",
              scenario: str | None = None, spread: float = 0.2) -> Path:
    """The sweep's figures of merit against what it varied. `mismatch`: max error against
    each perturbed parameter's relative error in the controller's model (one panel per
    parameter); `gains`: against lambda, one line per k1, settling time and overshoot for
    the step (its max error is the step itself, 60 deg in every run), max error for the
    cubic; `oat`: the tornado of `oat.plot_tornado`. Failed runs are marked in red; runs
    not run (an interrupted sweep) are left out and counted in the title. `scenario`
    (None: the step if any run settles, else the cubic) chooses the figures."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if scenario is None:
        scenario = "step" if any(r.get("settling_time_s") not in (None, "") for r in rows) \
            else "cubic"
    if study == "oat":
        return plot_tornado(rows, path, title, scenario, spread)
    ok = [r for r in rows if r.get("status") == "ok"]
    bad = [r for r in rows if r.get("status") not in ("ok", NOT_RUN)]
    skipped = len(rows) - len(ok) - len(bad)
    if study == "mismatch":
        fig = _mismatch_figure(plt, rows, ok, bad)
    else:
        fig = _gains_figure(plt, rows, ok, bad, scenario)
    fig.suptitle(f"{title}: {len(ok)} ok, {len(bad)} failed"
                 + (f", {skipped} not run" if skipped else "") if rows else f"{title}: no runs")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def _mismatch_figure(plt, rows: list[dict], ok: list[dict], bad: list[dict]):
    """Max error against each parameter's relative error in the controller's model."""
    nominal = FingerParameters()
    names = [n for n in MISMATCH if any(n in r for r in rows)]
    cols = 4
    nrows = max(1, math.ceil(len(names) / cols))
    fig, axes = plt.subplots(nrows, cols, figsize=(12, 2.6 * nrows), sharey=True,
                             squeeze=False)
    top = max([r["max_error_deg"] for r in ok] or [1.0])
    for ax, name in zip(axes.flat, names):
        base = getattr(nominal, name)
        ax.semilogy([100 * (r[name] / base - 1) for r in ok],
                    [r["max_error_deg"] for r in ok], "o", ms=3)
        if bad:
            ax.plot([100 * (r[name] / base - 1) for r in bad], [top] * len(bad), "rx")
        ax.set_xlabel(f"{name}: controller's model off by [%]", fontsize=8)
        ax.grid(True, alpha=0.3)
    for ax in axes.flat[len(names):]:
        ax.remove()  # no empty panels
    for row in axes:
        row[0].set_ylabel("max |e| [deg]")
    return fig


# The gains figure's panels by scenario: (row field, axis label, log scale)
GAINS_PANELS = {
    "step": (("settling_time_s", "settling 2 % [s]", False),
             ("overshoot_deg", "overshoot [deg]", False)),
    "cubic": (("max_error_deg", "max |e| [deg]", True),),
}


def _gains_figure(plt, rows: list[dict], ok: list[dict], bad: list[dict], scenario: str):
    """The scenario's GAINS_PANELS against lambda, one line per k1 (a run that never
    settles leaves a gap); a failed run is a red vertical line."""
    panels = GAINS_PANELS.get(scenario, GAINS_PANELS["cubic"])
    fig, axes = plt.subplots(len(panels), 1, figsize=(8, 3.2 * len(panels)), sharex=True,
                             squeeze=False)
    for k1 in sorted({r["k1"] for r in rows}):
        mine = sorted((r for r in ok if r["k1"] == k1), key=lambda r: r["lambda"])
        for (field, _, log), ax in zip(panels, axes[:, 0]):
            ys = [math.nan if r.get(field) is None else r[field] for r in mine]
            (ax.semilogy if log else ax.plot)([r["lambda"] for r in mine], ys, "o-",
                                              label=f"k1 = {k1:g}")
    for (_, label, _), ax in zip(panels, axes[:, 0]):
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
        for r in bad:
            ax.axvline(r["lambda"], color="r", alpha=0.4)
    axes[0][0].legend(fontsize=8)
    axes[-1][0].set_xlabel("lambda [1/s] (red: a failed run)")
    return fig
