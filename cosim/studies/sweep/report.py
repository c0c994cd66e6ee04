"""A sweep's report: its rows as CSV and its figures of merit against what it varied."""

from __future__ import annotations

import csv
import math
import numbers
from pathlib import Path

from fmu_src.model import FingerParameters

from .specs import FIELDS, MISMATCH, NOT_RUN


def write_rows(rows: list[dict], path: Path) -> None:
    """CSV with the sweep's varied parameters first, then the figures; every number as
    `cell` writes it."""
    params = sorted({k for r in rows for k in r} - set(FIELDS))
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=["run", *params, *FIELDS[1:]])
        w.writeheader()
        for r in rows:
            w.writerow({k: cell(r.get(k)) for k in w.fieldnames})


def cell(value: object) -> str:
    """A CSV cell: a float as Python's repr of it, the shortest text that reads back to
    the same float (a grid value typed 0.83 stays 0.83; a drawn value has up to 17
    significant digits, all needed to read it back), numpy's floats alike; an integer or
    a text as it is; nothing (None) as an empty cell."""
    if value is None:
        return ""
    if isinstance(value, (bool, str)):
        return str(value)
    if isinstance(value, numbers.Integral):
        return str(int(value))
    if isinstance(value, numbers.Real):
        return repr(float(value))
    return str(value)


def plot_rows(rows: list[dict], path: Path, title: str, study: str = "mismatch") -> Path:
    """The sweep's figures of merit against what it varied: for `mismatch`, max error
    against each perturbed parameter's relative error in the controller's model (one panel
    per parameter); for `gains`, max error (and settling time, when any run settles)
    against lambda, one line per k1. Failed runs are marked with a red x at the top."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ok = [r for r in rows if r.get("status") == "ok"]
    bad = [r for r in rows if r.get("status") not in ("ok", NOT_RUN)]
    skipped = len(rows) - len(ok) - len(bad)
    if study == "mismatch":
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
    else:
        settles = any(r.get("settling_time_s") is not None for r in ok)
        panels = 2 if settles else 1
        fig, axes = plt.subplots(panels, 1, figsize=(8, 3.2 * panels), sharex=True,
                                 squeeze=False)
        k1s = sorted({r["k1"] for r in rows})
        for k1 in k1s:
            mine = sorted((r for r in ok if r["k1"] == k1), key=lambda r: r["lambda"])
            axes[0][0].semilogy([r["lambda"] for r in mine], [r["max_error_deg"] for r in mine],
                                "o-", label=f"k1 = {k1:g}")
            if settles:
                axes[1][0].plot([r["lambda"] for r in mine],
                                [r["settling_time_s"] if r.get("settling_time_s") is not None
                                 else math.nan for r in mine], "o-", label=f"k1 = {k1:g}")
        for r in bad:
            axes[0][0].axvline(r["lambda"], color="r", alpha=0.4)
        axes[0][0].set_ylabel("max |e| [deg]")
        axes[0][0].legend(fontsize=8)
        if settles:
            axes[1][0].set_ylabel("settling 2 % [s]")
        axes[-1][0].set_xlabel("lambda [1/s] (red: a failed run)")
        for ax in axes.flat:
            ax.grid(True, alpha=0.3)
    fig.suptitle(f"{title}: {len(ok)} ok, {len(bad)} failed"
                 + (f", {skipped} not run" if skipped else "") if rows else f"{title}: no runs")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
