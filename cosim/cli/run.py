"""`cosim run`: co-simulate the scenarios (or an SSP package's system), run the monolithic
references, print the table, write CSV, `.npy` and figures."""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from cosim.build.fmus import ensure_fmus
from cosim.cli import bigrun
from cosim.cli.common import (
    LAW_HELP,
    LAWS,
    add_command,
    check_e_max,
    check_out,
    e_max_for,
    fmu_arguments,
    fmu_sets,
)
from cosim.cli.resume import add_options, resumed_options, saved_options
from cosim.cli.ssp import run_ssp_package
from cosim.cli.table import format_table
from cosim.master.errors import UserError
from cosim.master.interrupt import EXIT_INTERRUPTED, INTERRUPTED
from cosim.master.recording import WARN_BYTES, write_csv
from cosim.studies import monolithic
from cosim.studies.metrics import Metrics, compute
from cosim.studies.params import RunParameters, for_run
from cosim.studies.plots import plot_run
from cosim.studies.scenarios import (
    PAST_CUBIC_MARK,
    SCENARIOS,
    check_scenario,
    past_cubic_end,
    run_scenario,
    step_of,
)
from fmu_src import model
from fmu_src.contract import DEFAULT_LAW


def _monolithic_rows(scenario: str, law: int, e_max: float, h: float, stop: float,
                     out: Path, sets: dict[str, dict] | None = None,
                     cache_dir: Path | None = None, continuous_e_max: float | None = None
                     ) -> tuple[list[tuple[str, str, Metrics | None, float]], list[tuple[str, object]]]:
    """The two monolithic references of a scenario (ZOH at h with this run's law and limit;
    continuous with law 1 and continuous_e_max, --e-max, else the FMU's default limit), with
    this run's --set values, from the cache when computed before. Rows for the table, and
    (label, trajectory) to plot."""
    from cosim.studies.scenarios import start_values

    step = step_of(scenario, (sets or {}).get("controller"))
    rows, trajectories = [], []
    runs = (
        (f"monolithic ZOH {h:g}s, law {law}", law, e_max, "sampled",
         {"step": h, "stop_time": stop}),
        ("monolithic continuous, law 1", model.LAW_PAPER,
         continuous_e_max if continuous_e_max is not None else model.ControllerGains().E_max,
         "continuous", {"stop_time": stop, "output_step": h}),
    )
    for name, run_law, limit, kind, kwargs in runs:
        values = start_values(scenario, run_law, limit, sets)
        values["controller"]["Ts"] = h
        setup = monolithic.setup_for(values)
        print(f"{scenario} reference: {name} ...", flush=True)
        wall = time.perf_counter()
        tr = monolithic.cached(kind, setup, str(cache_dir) if cache_dir else None,
                               progress=_progress(stop), **kwargs)
        wall = time.perf_counter() - wall
        if tr.status == "interrupted":
            print(f"interrupted: {scenario}: {name}: {tr.message}")
        elif tr.status != "ok":  # the co-simulation's own failure is said under the table
            print(f"{scenario}: {name} {tr.status}: {tr.message}")
        m = compute(tr.time, tr.theta1, tr.theta1_d, tr.E, step)
        rows.append((f"{scenario}: {name}", tr.status, m, wall))
        trajectories.append((name, tr))
        slug = name.split(",")[0].replace(" ", "_").replace(".", "p")
        write_csv(out / f"{scenario}_{slug}_law{run_law}.csv", *monolithic.as_rows(tr))
        if INTERRUPTED.is_set():
            break
    return rows, trajectories


def _progress(stop_time: float):
    """progress(t, wall) for a run to stop_time: a line now and then (every 5 s of wall)."""
    def progress(t: float, wall: float) -> None:
        print(f"  t = {t:.6g} s of {stop_time:g} s ({100 * t / stop_time:.0f} %), "
              f"{wall:.0f} s of wall time", flush=True)

    return progress


def cmd_run(args: argparse.Namespace) -> int:
    """`cosim run`: co-simulate the scenarios, print the table, write CSV and figures."""
    args = resumed_options(args, _defaults())
    if args.ssp is not None:
        return run_ssp_package(args)
    plan = _prepared(args)
    rows, failed, interrupted = _run_scenarios(args, plan)
    if not rows:  # every run resumed had finished
        return 0
    print()
    print("\n".join(plan.changed.lines()))
    print(format_table(rows))
    for name, message in failed:
        print(f"\nFAILED {name}:\n{message}\nPartial results were kept on disk.", file=sys.stderr)
    if interrupted or INTERRUPTED.is_set():
        print(f"\ninterrupted (Ctrl-C): the table shows what was reached; its rows are kept in "
              f"{plan.out}")
        return EXIT_INTERRUPTED
    return 1 if failed else 0


@dataclass(frozen=True)
class _Plan:
    """What `cosim run` runs, every option checked."""

    plant: Path
    controller: Path
    name_map: dict
    sets: dict[str, dict]
    scenarios: list[str]
    record: list[str] | None
    e_max: float | None
    out: Path
    changed: RunParameters


def _prepared(args: argparse.Namespace) -> _Plan:
    """The options' defaults filled in and every check made, before anything is written."""
    from cosim.master.connections import load_name_map

    args.scenario = args.scenario or "all"
    args.law = args.law or int(DEFAULT_LAW)
    args.step_size = args.step_size if args.step_size is not None else 0.01
    args.stop_time = args.stop_time if args.stop_time is not None else 10.0
    check_e_max(args.e_max)
    plant, controller = ensure_fmus(args.plant, args.controller, args.build_dir, args.fmi)
    name_map = load_name_map(args.name_map)
    sets = fmu_sets(args, plant, controller, name_map)
    scenarios = list(SCENARIOS) if args.scenario == "all" else [args.scenario]
    record = _record_columns(args.record)
    e_max = e_max_for(args.law, args.e_max)
    for scenario in scenarios:  # every check before anything is written
        check_scenario({"plant": plant, "controller": controller}, scenario, args.law,
                       args.step_size, args.stop_time, name_map, e_max, record,
                       args.interface, sets, name_map_source=args.name_map)
    out = Path(args.out)
    check_out(out)  # made by the run's first file: none if it cannot start
    bigrun.check_references(args, len(scenarios))
    return _Plan(plant, controller, name_map, sets, scenarios, record, e_max, out,
                 for_run(plant, controller, sets, name_map, e_max))


def _run_scenarios(args: argparse.Namespace, plan: _Plan
                   ) -> tuple[list, list[tuple[str, str]], bool]:
    """Each scenario's co-simulation, references and figure: (table rows, (name, message)
    of each failed run, whether Ctrl-C stopped it)."""
    rows, failed = [], []
    progress = _progress(args.stop_time)
    for scenario in plan.scenarios:
        run = run_scenario(
            plan.plant, plan.controller, scenario, args.law, args.step_size, args.stop_time,
            plan.out, plan.name_map, plan.e_max, args.scheme, extra_start_values=plan.sets,
            record=plan.record, output_interval=args.output_interval, warn_bytes=WARN_BYTES,
            interface=args.interface, progress=progress, checkpoint_every=args.checkpoint_every,
            resume=args.resume is not None, options=saved_options(args),
        )
        res = run.result
        if res.status == "finished":  # resumed, and it had finished: nothing to do
            print(f"{scenario}: {res.message} (in {plan.out})")
            continue
        name = f"{scenario}: cosim {args.scheme} {args.step_size:g}s, law {args.law}"
        if args.interface == "me":
            name += ", ME where offered"
        rows.extend(_marked(scenario, args.stop_time, [
            (name, res.status, run.metrics, res.wall_time),
            *_references_and_figure(args, run, name, plan.e_max, plan.sets, plan.out,
                                    plan.changed)]))
        if res.status == "interrupted" or INTERRUPTED.is_set():
            if res.status == "interrupted":  # Ctrl-C's line on stderr was said when it came
                print(f"interrupted: {name}: {res.message}")
            return rows, failed, True
        if res.status != "ok":
            failed.append((name, res.message))
    return rows, failed, False


def _defaults() -> argparse.Namespace:
    """The options of a bare `cosim run` (what --resume does not count as given)."""
    parser = argparse.ArgumentParser()
    add(parser.add_subparsers())
    return parser.parse_args(["run"])


def _marked(scenario: str, stop_time: float, rows: list) -> list:
    """The rows of a scenario, each name marked when the run went past the cubic's end
    (run_scenario said so in a line before the run)."""
    if past_cubic_end(scenario, stop_time) is None:
        return rows
    return [(f"{name} {PAST_CUBIC_MARK}", *rest) for name, *rest in rows]


def _record_columns(text: str | None) -> list[str] | None:
    """The --record columns (None: the default ones)."""
    if text is None:
        return None
    record = [c.strip() for c in text.split(",") if c.strip()]
    if not record:
        raise UserError(f"--record {text!r} names no variable")
    return record


def _references_and_figure(args: argparse.Namespace, run, name: str, e_max: float | None,
                           sets: dict[str, dict], out: Path, changed: RunParameters
                           ) -> list[tuple[str, str, Metrics | None, float]]:
    """After a scenario's run: its monolithic references (unless --no-reference or
    interrupted) and its figure; the references' rows for the table. `changed`: what
    the run changed from the defaults, written beside its CSV and under the figure's title."""
    res, scenario = run.result, run.scenario
    rec = res.recorder
    rows: list[tuple[str, str, Metrics | None, float]] = []
    references: list = []
    if args.reference and res.status != "interrupted" and not INTERRUPTED.is_set():
        rows, references = _monolithic_rows(
            scenario, args.law,
            e_max if e_max is not None else model.ControllerGains().E_max,
            args.step_size, args.stop_time, out, sets, args.build_dir / "reference-cache",
            continuous_e_max=args.e_max)
    sidecar = run.csv and changed.write_sidecar(run.csv, scenario=scenario, law=args.law,
                                                step_size=args.step_size, stop_time=args.stop_time)
    if len(rec):
        limit = sets["controller"].get("E_max", e_max if e_max is not None
                                       else model.ControllerGains().E_max)
        figure = plot_run(run.npy, f"{name} ({res.status})",
                          out / f"{scenario}_law{args.law}.{args.format}",
                          references=references, e_max=limit, subtitle=changed.subtitle())
        print(f"wrote {run.csv}, {run.npy} ({len(rec)} rows), {sidecar} and {figure}")
    if run.metrics is None and len(rec):
        print(f"{scenario}: no metrics (they need plant.theta1 and plant.E recorded)")
    return rows


def add(sub) -> None:
    """`cosim run`'s options."""
    run = add_command(sub, "run", help="co-simulate the paper's scenarios")
    run.add_argument("--scenario", choices=[*SCENARIOS, "all"],
                     help="which scenario (default: all)")
    fmu_arguments(run)
    run.add_argument("--law", type=int, choices=LAWS,
                     help=f"{LAW_HELP} (default: {int(DEFAULT_LAW)})")
    run.add_argument("--step-size", type=float,
                     help="communication step [s]; the controller's Ts follows it unless --set "
                     "controller.Ts=... (default: 0.01)")
    run.add_argument("--stop-time", type=float, help="stop time [s] (default: 10)")
    run.add_argument("--out", type=Path, default=Path("results"), help="output directory")
    run.add_argument("--name-map", type=Path, help="JSON name map for FMUs named otherwise")
    run.add_argument("--e-max", type=float,
                     help="controller voltage limit E_max [V], for the co-simulation and both "
                     "monolithic references. Without it: the FMU's 24 V, except that --law 1 "
                     "runs the paper's law unlimited in the co-simulation and its ZOH "
                     "reference; the continuous reference keeps 24 V")
    run.add_argument("--scheme", choices=["gauss-seidel", "jacobi"], default="gauss-seidel",
                     help="coupling: in the order the declared dependencies allow, or all at once")
    run.add_argument("--interface", choices=["cs", "me"], default="cs",
                     help="an FMU that offers both: run it as co-simulation or as "
                     "Model Exchange, integrated by the master with CVode (an FMU that offers "
                     "one of them is run as that one)")
    run.add_argument("--no-reference", dest="reference", action="store_false",
                     help="skip the monolithic scipy reference runs")
    run.add_argument("--ssp", type=Path, help="run the system of an SSP package instead")
    run.add_argument("--record", metavar="COLUMNS",
                     help="comma-separated role.name variables to record, e.g. "
                     "plant.theta1,plant.E,controller.law (default: the contract's outputs)")
    run.add_argument("--output-interval", type=int, default=1, metavar="N",
                     help="record every N-th communication step (and the last)")
    run.add_argument("--yes", action="store_true",
                     help="start a run whose CSV and .npy would pass 1 GB without asking "
                     "(without it such a run asks when standard input is a terminal, and is "
                     "refused otherwise)")
    run.add_argument("--format", choices=["png", "pdf", "svg"], default="png",
                     help="format of the figures")
    add_options(run)
    run.set_defaults(func=cmd_run)
