"""The loop from Python, in a few lines: run a scenario with any plant and controller FMUs
and get the result as a numpy structured array, with units, metrics, a figure and a CSV.

    from cosim.api import simulate

    r = simulate("step", set={"m1": 0.06, "controller.lambda": 5.0})
    r.data["time"], r.data["plant.theta1"]      # float64 arrays, one row per point
    r.units["plant.theta1"]                      # 'rad'
    r.metrics.settling_time                      # s (None when it never settles)
    r.parameters.lines()                         # what differs from the FMUs' defaults
    r.plot("step.png")                           # or .pdf, .svg
    r.write_csv("step.csv")                      # header 'plant.theta1 [rad]', ...

The FMUs default to this project's, built into build_dir when missing; `set` takes the
command line's --set names (`m1` for both FMUs, `plant.m1` or `controller.m1` for one,
values as numbers or as text with a unit, "60deg") and checks them against the FMUs'
modelDescriptions before anything runs; `record` the --record columns. Longer runs give
`data` as a read-only memory map of the .npy file (see cosim.master.recording).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cosim.studies.metrics import Metrics
from cosim.studies.overrides import check_sets
from cosim.studies.params import RunParameters, for_run
from cosim.studies.scenarios import run_scenario


@dataclass
class Result:
    """A run's rows and what is known about them.

    Fields:

    - `data`: numpy structured array, one row per recorded point: "time" [s], then one
      field "role.name" per recorded variable (`columns` lists them);
    - `units`: column -> unit, for the columns that have one ('plant.theta1': 'rad');
    - `metrics`: the figures of merit (None when plant.theta1 or plant.E is not recorded),
      a `cosim.studies.metrics.Metrics` with `settling_time` (s after the step, 2 % band;
      None when it never settles, or for the cubic), `overshoot_deg` (deg beyond the final
      reference; None for the cubic), `max_error_deg` and `final_error_deg` (deg,
      |theta1 - theta1_d| at worst and at the last point), `peak_voltage` (V, max |E|) and
      `end_time` (s, the last recorded time);
    - `status`: "ok", "failed" or "interrupted"; `message`: why a run did not end "ok"
      (the FMUs' own words);
    - `csv`, `npy`: the files written (None without out_dir); `log`: the FMUs' log lines;
    - `scenario`, `law`, `step_size`: what was run;
    - `parameters`: what the run changed from the FMUs' defaults, per FMU, and any model
      mismatch (`lines()`, `subtitle()`, `as_dict()`; cosim.studies.params.RunParameters).
    """

    data: np.ndarray
    units: dict[str, str]
    metrics: Metrics | None
    status: str
    message: str = ""
    csv: Path | None = None
    npy: Path | None = None
    log: list[str] = field(default_factory=list)
    scenario: str = ""
    law: int = 0
    step_size: float = 0.0
    parameters: RunParameters | None = None

    @property
    def columns(self) -> tuple[str, ...]:
        """The column names, time first."""
        return self.data.dtype.names

    @property
    def title(self) -> str:
        """'step: co-simulation 0.01 s, law 2', with the status when it is not "ok"."""
        text = f"{self.scenario}: co-simulation {self.step_size:g} s, law {self.law}"
        return text if self.status == "ok" else f"{text} ({self.status})"

    def plot(self, path: str | Path, title: str | None = None, e_max: float | None = None) -> Path:
        """The four panels of `cosim run`'s figures, in the format of path's suffix, titled
        by scenario and law (or `title`), the changed parameters under the title."""
        from cosim.studies.plots import plot_run

        subtitle = self.parameters.subtitle() if self.parameters is not None else ""
        return plot_run(self.data, title or self.title, path, e_max=e_max, subtitle=subtitle)

    def write_csv(self, path: str | Path) -> Path:
        """The rows as CSV, units in the header."""
        from cosim.master.recording import write_csv

        return write_csv(path, np.asarray(self.data), self.units)


def simulate(scenario: str = "step", plant: str | Path | None = None,
             controller: str | Path | None = None, law: int = 2, step_size: float = 0.01,
             stop_time: float = 10.0, set: dict[str, float | int | bool | str] | None = None,  # noqa: A002
             e_max: float | None = None, record: list[str] | None = None,
             interface: str = "cs", name_map: dict[str, dict[str, str]] | None = None,
             build_dir: str | Path = "build", out_dir: str | Path | None = None) -> Result:
    """One closed-loop run of `scenario` ("step" or "cubic") at `step_size`; the
    controller's Ts follows step_size unless `set` gives it. With out_dir, the CSV and
    `.npy` go there, and beside them `<scenario>_law<law>.json`: what the run changed."""
    from cosim.build.fmus import ensure_fmus

    p, c = ensure_fmus(Path(plant) if plant else None, Path(controller) if controller else None,
                       Path(build_dir))
    items = [f"{k}={v}" for k, v in (set or {}).items()]
    values = check_sets(items, {"plant": p, "controller": c}, name_map)
    values["controller"].setdefault("Ts", step_size)
    changed = for_run(p, c, values, name_map, e_max)
    log: list[str] = []
    run = run_scenario(p, c, scenario, law, step_size, stop_time, out_dir, name_map, e_max,
                       extra_start_values=values, echo=log.append, record=record,
                       interface=interface)
    if run.csv is not None:
        changed.write_sidecar(run.csv, scenario=scenario, law=law, step_size=step_size,
                              stop_time=stop_time)
    rec = run.result.recorder
    return Result(rec.data, dict(rec.units), run.metrics, run.result.status, run.result.message,
                  run.csv, run.npy, log, scenario, law, step_size, changed)
