"""The loop from Python, in a few lines: run a scenario with any plant and controller FMUs
and get the result as a numpy structured array, with units, metrics, a figure and a CSV.

    from cosim.api import simulate

    r = simulate("step", set={"plant.m1": 0.06, "controller.lambda": 5.0})
    r.data["time"], r.data["plant.theta1"]      # float64 arrays, one row per point
    r.units["plant.theta1"]                      # 'rad'
    r.metrics.settling_time                      # s (None when it never settles)
    r.plot("step.png")                           # or .pdf, .svg
    r.write_csv("step.csv")                      # header 'plant.theta1 [rad]', ...

The FMUs default to this project's, built into build_dir when missing; `set` takes the
command line's --set names (contract names, role.name) and checks them against the FMUs'
modelDescriptions before anything runs; `record` the --record columns. Longer runs give
`data` as a read-only memory map of the .npy file (see cosim.master.recording).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cosim.studies.metrics import Metrics
from cosim.studies.overrides import check_sets, parse_sets
from cosim.studies.scenarios import run_scenario


@dataclass
class Result:
    """A run's rows and what is known about them."""

    data: np.ndarray  # structured: "time" [s], then "role.name" per recorded variable
    units: dict[str, str]  # column -> unit, for those that have one
    metrics: Metrics | None  # settling time, overshoot, errors, peak voltage
    status: str  # "ok", "failed" or "interrupted"
    message: str = ""  # why a run did not end "ok" (the FMUs' own words)
    csv: Path | None = None
    npy: Path | None = None
    log: list[str] = field(default_factory=list)

    @property
    def columns(self) -> tuple[str, ...]:
        """The column names, time first."""
        return self.data.dtype.names

    def plot(self, path: str | Path, title: str | None = None, e_max: float | None = None) -> Path:
        """The four panels of `cosim run`'s figures, in the format of path's suffix."""
        from cosim.studies.plots import plot_run

        return plot_run(self.data, title or f"{self.status}", path, e_max=e_max)

    def write_csv(self, path: str | Path) -> Path:
        """The rows as CSV, units in the header."""
        from cosim.master.recording import write_csv

        return write_csv(path, np.asarray(self.data), self.units)


def simulate(scenario: str = "step", plant: str | Path | None = None,
             controller: str | Path | None = None, law: int = 2, step_size: float = 0.01,
             stop_time: float = 10.0, set: dict[str, float | int | bool] | None = None,  # noqa: A002
             e_max: float | None = None, record: list[str] | None = None,
             interface: str = "cs", name_map: dict[str, dict[str, str]] | None = None,
             build_dir: str | Path = "build", out_dir: str | Path | None = None) -> Result:
    """One closed-loop run of `scenario` ("step" or "cubic") at `step_size`; the
    controller's Ts follows step_size unless `set` gives controller.Ts."""
    from cosim.build.fmus import ensure_fmus

    p, c = ensure_fmus(Path(plant) if plant else None, Path(controller) if controller else None,
                       Path(build_dir))
    items = [f"{k}={v}" for k, v in (set or {}).items()]
    parse_sets(items)  # the same ROLE.NAME=VALUE checks as the command line
    values = check_sets(items, {"plant": p, "controller": c}, name_map)
    values["controller"].setdefault("Ts", step_size)
    log: list[str] = []
    run = run_scenario(p, c, scenario, law, step_size, stop_time, out_dir, name_map, e_max,
                       extra_start_values=values, echo=log.append, record=record,
                       interface=interface)
    rec = run.result.recorder
    return Result(rec.data, dict(rec.units), run.metrics, run.result.status, run.result.message,
                  run.csv, run.npy, log)
