"""The paper's scenarios (60 deg step, cubic trajectory) run through the master."""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cosim.master.connections import CONTROLLER, PLANT, fmu_name, load_name_map
from cosim.master.loop import Master, RunResult
from cosim.master.recording import CHUNK_ROWS, MEMORY_BYTES, Recorder
from cosim.master.slaves import SlaveCache, loaded
from fmu_src import model

from .metrics import Metrics, Tracker
from .wiring import CONTROLLER_RECORD, PLANT_RECORD, loop_connections

SCENARIOS = {"step": model.REFERENCE_STEP, "cubic": model.REFERENCE_CUBIC}
UNLIMITED_VOLTAGE = 1e9  # V, E_max for the paper's law "as written" (no limit)


@dataclass
class ScenarioRun:
    """One scenario's run: its result, figures of merit and file paths."""

    scenario: str
    law: int
    result: RunResult
    metrics: Metrics | None
    csv: Path | None
    npy: Path | None = None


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


def default_record(nm: dict[str, dict[str, str]], variables: dict[str, set[str]]) -> list[str]:
    """The columns recorded by default: the contract's outputs (and the plant's E) that
    the FMUs have, as role.contract_name."""
    return [f"{role}.{n}" for role, names in ((PLANT, PLANT_RECORD), (CONTROLLER, CONTROLLER_RECORD))
            for n in names if fmu_name(nm, role, n) in variables[role]]


def parse_record(columns: Sequence[str]) -> list[tuple[str, str]]:
    """(role, contract name) of each 'role.name' column; ValueError naming a bad one."""
    out = []
    for column in columns:
        role, dot, name = column.partition(".")
        if not dot or role not in (PLANT, CONTROLLER) or not name:
            raise ValueError(f"record: {column!r} must be plant.NAME or controller.NAME")
        out.append((role, name))
    dup = sorted({c for c in columns if list(columns).count(c) > 1})
    if dup:
        raise ValueError(f"record: {', '.join(dup)} given more than once")
    return out


def run_scenario(
    plant_fmu: str | Path, controller_fmu: str | Path, scenario: str, law: int,
    step_size: float = 0.01, stop_time: float = 10.0, out_dir: str | Path | None = None,
    name_map: dict[str, dict[str, str]] | str | Path | None = None,
    e_max: float | None = None, scheme: str = "gauss-seidel",
    extra_start_values: dict[str, dict[str, float]] | None = None,
    echo: Callable[[str], None] | None = print,
    cache: SlaveCache | None = None,
    record: Sequence[str] | None = None,
    output_interval: int = 1,
    warn_bytes: int | None = None,
    memory_bytes: int = MEMORY_BYTES,
    chunk_rows: int = CHUNK_ROWS,
    interface: str = "cs",
    progress: Callable[[float, float], None] | None = None,
) -> ScenarioRun:
    """One closed-loop co-simulation; rows in out_dir/<scenario>_law<law>.csv and .npy if
    given.

    `record` lists the columns as role.contract_name (default: `default_record`), taken
    every `output_interval`-th step and at the last; a result above `warn_bytes` is
    announced (print) before the run. Metrics are computed as the rows come, when
    plant.theta1 and plant.E are recorded (theta1_d from controller.theta1_d if recorded,
    else from the scenario's reference). With a cache, the FMUs of a run that ended
    well stay loaded for the next run. `interface` ("cs" or "me"): what an FMU that offers
    both co-simulation and Model Exchange is run as (the master integrates it for "me").
    """
    if scenario not in SCENARIOS:
        raise ValueError(f"scenario = {scenario!r} must be one of {sorted(SCENARIOS)}")
    nm = name_map if isinstance(name_map, dict) else load_name_map(name_map)
    opener = cache.loaded if cache is not None else loaded
    with opener({PLANT: plant_fmu, CONTROLLER: controller_fmu}, echo, interface) as slaves:
        master = Master(slaves, loop_connections(nm), step_size, 0.0, stop_time, scheme)
        columns = list(record) if record is not None else \
            default_record(nm, {role: set(s.vars) for role, s in slaves.items()})
        chosen = [(role, fmu_name(nm, role, name)) for role, name in parse_record(columns)]
        values = {
            role: {fmu_name(nm, role, k): v for k, v in vals.items()}
            for role, vals in start_values(scenario, law, e_max, extra_start_values).items()
        }
        tracker = _tracker(scenario, columns)
        observers = [tracker] if tracker is not None else []
        stem = Path(out_dir) / f"{scenario}_law{law}" if out_dir is not None else None
        csv = stem.with_suffix(".csv") if stem is not None else None
        npy = stem.with_suffix(".npy") if stem is not None else None
        units = {"time": "s"}
        units.update((column, unit) for column, (role, fname) in zip(columns, chosen)
                     if (unit := getattr(slaves[role].vars.get(fname), "unit", None)))
        recorder = Recorder(columns, csv, npy, memory_bytes=memory_bytes, chunk_rows=chunk_rows,
                            observers=observers, warn_bytes=warn_bytes, units=units)
        result = master.run(chosen, recorder, values, output_interval, progress)
        if cache is not None and result.status == "ok":
            cache.keep(slaves, interface)
    rec = result.recorder
    metrics = tracker.result(rec.chunks) if tracker is not None and len(rec) else None
    return ScenarioRun(scenario, law, result, metrics, csv, npy)


def _tracker(scenario: str, columns: Sequence[str]) -> Tracker | None:
    """The metrics on the fly, when plant.theta1 and plant.E are recorded (theta1_d from
    controller.theta1_d if recorded, else from the scenario's reference)."""
    if "plant.theta1" not in columns or "plant.E" not in columns:
        return None
    theta_d = "controller.theta1_d" if "controller.theta1_d" in columns else \
        (lambda t: reference_column(scenario, t))
    return Tracker("plant.theta1", theta_d, "plant.E", step_of(scenario))


def step_of(scenario: str) -> tuple[float, float] | None:
    """(step_time, amplitude) of the scenario's default reference, None if not a step."""
    if scenario != "step":
        return None
    settings = model.ReferenceSettings(kind=model.REFERENCE_STEP)
    return settings.step_time, settings.step_amplitude


def reference_column(scenario: str, time: Iterable[float]) -> np.ndarray:
    """The scenario's default reference at the given times (controller without theta1_d)."""
    settings = model.ReferenceSettings(kind=SCENARIOS[scenario])
    none = model.Reference(0.0, 0.0, 0.0, 0.0)
    return np.array([model.reference(settings, float(t), none).theta for t in time])
