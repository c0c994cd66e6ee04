"""The paper's scenarios (60 deg step, cubic trajectory) run through the master."""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np

from cosim.master.checkpoint import SUFFIX, Checkpointing, read_checkpoint
from cosim.master.connections import (
    CONTROLLER,
    PLANT,
    check_name_map,
    check_roles,
    fmu_name,
    load_name_map,
    loop_needs,
)
from cosim.master.errors import UnknownName, UserError, check_positive, did_you_mean
from cosim.master.loop import Master, RunResult
from cosim.master.recording import CHUNK_ROWS, MEMORY_BYTES, Recorder
from cosim.master.slaves import SlaveCache, check_fmu, loaded
from fmu_src import model

from .metrics import Metrics, Tracker
from .wiring import CONTROLLER_RECORD, PLANT_RECORD, VARIABLES, loop_connections

SCENARIOS = {"step": model.REFERENCE_STEP, "cubic": model.REFERENCE_CUBIC}
UNLIMITED_VOLTAGE = 1e9  # V, E_max for the paper's law "as written" (no limit)
CUBIC_END = 10.0  # s, the paper's cubic is its 0 to 60 deg move over 0..10 s
PAST_CUBIC_MARK = "*"  # after the table row of a cubic run past CUBIC_END


def past_cubic_end(scenario: str, stop_time: float) -> str | None:
    """The warning for a cubic run past CUBIC_END (the polynomial has its maximum there and
    falls away after it, so the errors then measure an extrapolation), else None."""
    if scenario != "cubic" or stop_time <= CUBIC_END:
        return None
    return (f"warning: cubic: stop time {stop_time:g} s goes past the cubic trajectory's end "
            f"at {CUBIC_END:g} s (theta1_d = a2*t^2 + a3*t^3 is the paper's 0 to 60 deg move "
            f"over 0..{CUBIC_END:g} s and falls away after it); its rows are marked "
            f"{PAST_CUBIC_MARK} in the table")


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
    """(role, contract name) of each 'role.name' column; UserError naming a bad one."""
    out = []
    for column in columns:
        role, dot, name = column.partition(".")
        if not dot or role not in (PLANT, CONTROLLER) or not name:
            near = did_you_mean(column, [f"{r}.{name}" for r in (PLANT, CONTROLLER)]) \
                if dot and name else ""
            raise UserError(f"record: {column!r} must be plant.NAME or controller.NAME{near}")
        out.append((role, name))
    dup = sorted({c for c in columns if list(columns).count(c) > 1})
    if dup:
        raise UserError(f"record: {', '.join(dup)} given more than once")
    return out


def check_record(columns: Sequence[str], nm: dict[str, dict[str, str]],
                 variables: dict[str, Iterable[str]], files: dict[str, str | Path]) -> None:
    """UnknownName for a recorded column whose FMU lacks the variable: the column, the
    FMU's file, the closest names (as the columns would name them, through the name map)."""
    for role, name in parse_record(columns):
        fname = fmu_name(nm, role, name)
        have = set(variables[role])
        if fname not in have:
            back = {v: k for k, v in nm.get(role, {}).items()}
            names = [f"{role}.{back.get(v, v)}" for v in have]
            raise UnknownName(f"record: column '{role}.{name}': the {role} FMU {files[role]} has "
                              f"no variable named '{fname}'"
                              f"{did_you_mean(f'{role}.{name}', names)}")


def check_arguments(scenario: str, law: int, step_size: float, stop_time: float,
                    name_map: dict[str, dict[str, str]] | None = None,
                    e_max: float | None = None, record: Sequence[str] | None = None) -> None:
    """The checks of a run's arguments that need no FMU: the scenario, the law, the step and
    stop time, the voltage limit, the name map's roles, a record that names no column."""
    if scenario not in SCENARIOS:
        raise UnknownName(f"scenario = {scenario!r} must be one of {', '.join(SCENARIOS)}"
                          f"{did_you_mean(scenario, SCENARIOS)}")
    if law not in {int(code) for code in model.Law}:
        raise UserError(f"law = {law!r} must be one of {model.describe_codes(model.Law)}")
    for what, value in (("step size", step_size), ("stop time", stop_time), ("E_max", e_max)):
        check_positive(what, value)
    steps = stop_time / step_size
    if not math.isclose(steps, round(steps), rel_tol=1e-9, abs_tol=1e-9):
        raise UserError(f"stop time {stop_time:g} s is not a whole number of communication "
                        f"steps of {step_size:g} s ({steps:.6g} steps)")
    for role in name_map or {}:
        if role not in (PLANT, CONTROLLER):
            raise UnknownName(f"the name map's key {role!r} must be 'plant' or 'controller'"
                              f"{did_you_mean(role, (PLANT, CONTROLLER))}")
    if record is not None and not list(record):
        raise UserError("record names no column (give None for the default ones)")


def check_scenario(fmus: dict[str, str | Path], scenario: str, law: int, step_size: float,
                   stop_time: float, name_map: dict[str, dict[str, str]] | None = None,
                   e_max: float | None = None, record: Sequence[str] | None = None,
                   interface: str = "cs", extra: dict[str, dict[str, float]] | None = None,
                   descriptions: dict[str, object] | None = None,
                   name_map_source: str | Path | None = None) -> None:
    """Everything a run checks before it loads or writes anything: the scenario, both FMU
    files (read here unless their `descriptions` are given), the name map, the variables
    the loop and its start values need, the recorded columns, the step against the stop
    time. UserError in words naming the file, the variable and the value."""
    check_arguments(scenario, law, step_size, stop_time, name_map, e_max, record)
    mds = descriptions or {role: check_fmu(path, role, interface)[0] for role, path in fmus.items()}
    nm = name_map or {}
    causality = {role: {v.name: v.causality for v in md.modelVariables}
                 for role, md in mds.items()}
    for role, mapping in nm.items():
        contract_names = [v.name for v in VARIABLES[role]]
        for key in mapping:
            if key not in contract_names:
                where = f"name map {name_map_source}" if name_map_source else "the name map"
                raise UnknownName(f"{where}: {role} '{key}' is not a name of the {role}'s "
                                  f"contract{did_you_mean(key, contract_names)}")
    check_name_map(nm, {role: set(c) for role, c in causality.items()}, fmus, name_map_source)
    values = start_values(scenario, law, e_max, extra)
    starts = {role: [fmu_name(nm, role, k) for k in vals] for role, vals in values.items()}
    check_roles(loop_needs(loop_connections(nm), starts), causality, fmus)
    if record is not None:
        check_record(record, nm, causality, fmus)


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
    checkpoint_every: int | None = None,
    resume: bool = False,
    options: Mapping[str, object] | None = None,
) -> ScenarioRun:
    """One closed-loop co-simulation; rows in out_dir/<scenario>_law<law>.csv and .npy if
    given.

    `record` lists the columns as role.contract_name (default: `default_record`), taken
    every `output_interval`-th step and at the last; a result above `warn_bytes` is
    announced (print) before the run. Metrics are computed as the rows come, when
    plant.theta1 and plant.E are recorded (theta1_d from controller.theta1_d if recorded,
    else from the scenario's reference). With a cache, the FMUs stay loaded for the next
    run as its `keeps` says. `interface` ("cs" or "me"): what an FMU that offers
    both co-simulation and Model Exchange is run as (the master integrates it for "me").
    `checkpoint_every`, `resume`, `options`: checkpoints and resuming (_checkpointing)."""
    source = None if isinstance(name_map, dict) else name_map
    nm = name_map if isinstance(name_map, dict) else load_name_map(name_map)
    fmus = {PLANT: plant_fmu, CONTROLLER: controller_fmu}
    check_arguments(scenario, law, step_size, stop_time, nm, e_max, record)  # before loading
    opener = cache.loaded if cache is not None else loaded
    with opener(fmus, echo, interface) as slaves:
        check_scenario(fmus, scenario, law, step_size, stop_time, nm, e_max, record, interface,
                       extra_start_values, {role: s.md for role, s in slaves.items()}, source)
        master = Master(slaves, loop_connections(nm), step_size, 0.0, stop_time, scheme)
        columns, chosen = _columns(nm, slaves, record)
        given = start_values(scenario, law, e_max, extra_start_values)
        values = {role: {fmu_name(nm, role, k): v for k, v in vals.items()}
                  for role, vals in given.items()}
        tracker = _tracker(scenario, columns, given[CONTROLLER])
        observers = [tracker] if tracker is not None else []
        recorder = _recorder(slaves, columns, chosen, out_dir, f"{scenario}_law{law}",
                             memory_bytes=memory_bytes, chunk_rows=chunk_rows,
                             observers=observers, warn_bytes=warn_bytes,
                             stale=[checkpoint_path(out_dir, scenario, law)] if out_dir else [])
        if echo is not None and (past_end := past_cubic_end(scenario, stop_time)):
            echo(past_end)
        saving = _checkpointing(out_dir, scenario, law, checkpoint_every, resume, options,
                                {"project version": project_version(), "scenario": scenario,
                                 "law": law, "name map": nm}, echo)
        result = master.run(chosen, recorder, values, output_interval, progress, saving)
        if cache is not None and cache.keeps(result.status, slaves.values()):
            cache.keep(slaves, interface, discarded=result.status != "ok")
    rec = result.recorder
    metrics = tracker.result(rec.chunks) if tracker is not None and len(rec) else None
    return ScenarioRun(scenario, law, result, metrics, rec.csv, rec.npy)


def _recorder(slaves: Mapping[str, object], columns: Sequence[str],
              chosen: Sequence[tuple[str, str]], out_dir: str | Path | None, stem: str,
              **options) -> Recorder:
    """The run's recorder: out_dir/stem.csv and .npy if out_dir, the columns' units."""
    base = Path(out_dir) / stem if out_dir is not None else None
    units = {"time": "s"}
    units.update((column, unit) for column, (role, fname) in zip(columns, chosen)
                 if (unit := getattr(slaves[role].vars.get(fname), "unit", None)))
    return Recorder(columns, base.with_suffix(".csv") if base else None,
                    base.with_suffix(".npy") if base else None, units=units, **options)


@functools.cache
def project_version() -> str:
    """This project's version, as installed ('unknown' from a source tree not installed);
    read once per process (reading the package's metadata costs about 1 ms, which a
    sweep's run would pay each time)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("fingerfmu")
    except PackageNotFoundError:
        return "unknown"


def checkpoint_path(out_dir: str | Path, scenario: str, law: int) -> Path:
    """Where a scenario's run into out_dir keeps its checkpoint."""
    return Path(out_dir) / f"{scenario}_law{law}{SUFFIX}"


def _checkpointing(out_dir: str | Path | None, scenario: str, law: int, every: int | None,
                   resume: bool, options: Mapping[str, object] | None,
                   about: Mapping[str, object],
                   echo: Callable[[str], None] | None) -> Checkpointing | None:
    """The run's checkpoints (None: none): `every` N steps into
    out_dir/<scenario>_law<law>.checkpoint (cosim.master.checkpoint); `resume`: continue from
    that checkpoint (at its interval unless `every` is given; from the beginning if there is
    none; status "finished" if it had finished); `options`: how the run was started (JSON
    data), kept in the checkpoint. A run into out_dir that does not resume removes the checkpoint of an
    earlier one, whose rows it writes over, when it opens its files (the recorder's
    `stale`)."""
    if out_dir is None:
        if every is not None or resume:
            raise UserError("checkpoints are kept beside the rows: the run needs an output "
                            "folder (--out, out_dir)")
        return None
    path = checkpoint_path(out_dir, scenario, law)
    if every is not None and not (isinstance(every, int) and every >= 1):
        raise UserError(f"--checkpoint-every = {every!r} must be a whole number of "
                        "communication steps >= 1")
    if resume and not path.exists():
        if echo is not None:
            echo(f"{scenario}: no checkpoint {path}: the run starts from the beginning")
        resume = False
    if not resume and every is None:
        return None
    if resume and every is None:
        every = read_checkpoint(path).every
    return Checkpointing(path, every, about, dict(options or {}), resume)


def _columns(nm: dict[str, dict[str, str]], slaves: dict, record: Sequence[str] | None
             ) -> tuple[list[str], list[tuple[str, str]]]:
    """The recorded columns as role.contract_name (`record`, else `default_record`), and
    each as (role, the FMU's name of it)."""
    columns = list(record) if record is not None else \
        default_record(nm, {role: set(s.vars) for role, s in slaves.items()})
    return columns, [(role, fmu_name(nm, role, name)) for role, name in parse_record(columns)]


def _tracker(scenario: str, columns: Sequence[str],
             controller: Mapping[str, object]) -> Tracker | None:
    """The metrics on the fly, when plant.theta1 and plant.E are recorded (theta1_d from
    controller.theta1_d if recorded, else from the scenario's reference with the
    controller's start values)."""
    if "plant.theta1" not in columns or "plant.E" not in columns:
        return None
    theta_d = "controller.theta1_d" if "controller.theta1_d" in columns else \
        (lambda t: reference_column(scenario, t, controller))
    return Tracker("plant.theta1", theta_d, "plant.E", step_of(scenario, controller))


def reference_settings(scenario: str,
                       controller: Mapping[str, object] | None = None) -> model.ReferenceSettings:
    """The scenario's reference with the controller's start values of its shape parameters
    (step_amplitude, step_time, cubic_a2, cubic_a3) where a run sets them."""
    given = {f.name: controller[f.name] for f in fields(model.ReferenceSettings)
             if f.name != "kind" and controller and f.name in controller}
    return model.ReferenceSettings(kind=SCENARIOS[scenario], **given)


def step_of(scenario: str, controller: Mapping[str, object] | None = None
            ) -> tuple[float, float] | None:
    """(step_time, amplitude) of the scenario's reference, the run's own where the controller's
    start values set them; None if not a step."""
    if scenario != "step":
        return None
    settings = reference_settings(scenario, controller)
    return settings.step_time, settings.step_amplitude


def reference_column(scenario: str, time: Iterable[float],
                     controller: Mapping[str, object] | None = None) -> np.ndarray:
    """The scenario's reference at the given times (controller without theta1_d), with the
    run's shape parameters."""
    settings = reference_settings(scenario, controller)
    none = model.Reference(0.0, 0.0, 0.0, 0.0)
    return np.array([model.reference(settings, float(t), none).theta for t in time])
