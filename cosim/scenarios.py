"""The paper's scenarios (60 deg step, cubic trajectory) run through the master."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from fmu_src import model

from .connections import CONTROLLER, PLANT, fmu_name, load_name_map, loop_connections
from .master import Master, RunResult, SlaveCache, loaded
from .metrics import Metrics, of_recording
from .recording import Recorder

SCENARIOS = {"step": model.REFERENCE_STEP, "cubic": model.REFERENCE_CUBIC}
PLANT_RECORD = ("E", "theta1", "omega1", "tau_a", "theta2", "current", "tendon_tension",
                "slider_x")
CONTROLLER_RECORD = ("E", "E_demand", "theta1_d", "e", "s", "eta", "x3d")
UNLIMITED_VOLTAGE = 1e9  # V, E_max for the paper's law "as written" (no limit)


@dataclass
class ScenarioRun:
    """One scenario's run: its result, figures of merit and CSV path."""

    scenario: str
    law: int
    result: RunResult
    metrics: Metrics | None
    csv: Path | None


def start_values(scenario: str, law: int, e_max: float | None,
                 extra: dict[str, dict[str, float]] | None = None) -> dict[str, dict]:
    """Contract start values of both FMUs for a scenario (contract names)."""
    ctrl: dict[str, float | int] = {"law": law, "reference": SCENARIOS[scenario]}
    if e_max is not None:
        ctrl["E_max"] = e_max
    values = {PLANT: {}, CONTROLLER: ctrl}
    for role, vals in (extra or {}).items():
        values[role].update(vals)
    return values


def run_scenario(
    plant_fmu: str | Path, controller_fmu: str | Path, scenario: str, law: int,
    step_size: float = 0.01, stop_time: float = 10.0, out_dir: str | Path | None = None,
    name_map: dict[str, dict[str, str]] | str | Path | None = None,
    e_max: float | None = None, scheme: str = "gauss-seidel",
    extra_start_values: dict[str, dict[str, float]] | None = None,
    echo: Callable[[str], None] | None = print,
    cache: SlaveCache | None = None,
) -> ScenarioRun:
    """One closed-loop co-simulation; CSV in out_dir/<scenario>_law<law>.csv if given.

    With a cache, the FMUs of a run that ended well stay loaded for the next run.
    """
    if scenario not in SCENARIOS:
        raise ValueError(f"scenario = {scenario!r} must be one of {sorted(SCENARIOS)}")
    nm = name_map if isinstance(name_map, dict) else load_name_map(name_map)
    opener = cache.loaded if cache is not None else loaded
    with opener({PLANT: plant_fmu, CONTROLLER: controller_fmu}, echo) as slaves:
        master = Master(slaves, loop_connections(nm), step_size, 0.0, stop_time, scheme)
        record: dict[str, list[str]] = {}
        columns: list[str] = []
        for role, names in ((PLANT, PLANT_RECORD), (CONTROLLER, CONTROLLER_RECORD)):
            record[role] = []
            for n in names:
                fn = fmu_name(nm, role, n)
                if fn in slaves[role].vars:
                    record[role].append(fn)
                    columns.append(f"{role}.{n}")
        values = {
            role: {fmu_name(nm, role, k): v for k, v in vals.items()}
            for role, vals in start_values(scenario, law, e_max, extra_start_values).items()
        }
        csv = Path(out_dir) / f"{scenario}_law{law}.csv" if out_dir is not None else None
        result = master.run(record, Recorder(columns, csv), values)
        if cache is not None and result.status == "ok":
            cache.keep(slaves)
    rec = result.recorder
    metrics = None
    if rec.rows:
        theta_d = (rec.column("controller.theta1_d") if "controller.theta1_d" in rec.columns
                   else reference_column(scenario, rec.column("time")))
        metrics = of_recording(rec.columns, rec.rows, theta_d, "plant.E", step_of(scenario))
    return ScenarioRun(scenario, law, result, metrics, csv)


def step_of(scenario: str) -> tuple[float, float] | None:
    """(step_time, amplitude) of the scenario's default reference, None if not a step."""
    if scenario != "step":
        return None
    settings = model.ReferenceSettings(kind=model.REFERENCE_STEP)
    return settings.step_time, settings.step_amplitude


def reference_column(scenario: str, time: list[float]) -> list[float]:
    """The scenario's default reference at the given times (controller without theta1_d)."""
    settings = model.ReferenceSettings(kind=SCENARIOS[scenario])
    none = model.Reference(0.0, 0.0, 0.0, 0.0)
    return [model.reference(settings, t, none).theta for t in time]
