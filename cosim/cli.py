"""Command line of the co-simulation master: `cosim run`, `export-ssp`, `cross-check`,
`bench`, `sweep`, `doctor`."""

from __future__ import annotations

import argparse
import math
import os
import shutil
import sys
import time
from pathlib import Path

from cosim.build.fmus import ensure_fmus
from cosim.master.connections import CONTROLLER, fmu_name
from cosim.master.interrupt import EXIT_INTERRUPTED, INTERRUPTED, deferred_sigint
from cosim.master.recording import WARN_BYTES, write_csv
from cosim.studies import monolithic
from cosim.studies.metrics import Metrics, compute
from cosim.studies.plots import plot_run
from cosim.studies.scenarios import SCENARIOS, UNLIMITED_VOLTAGE, run_scenario, step_of
from fmu_src import model
from fmu_src.contract import DEFAULT_LAW

LAWS = [int(code) for code in model.Law]
LAW_HELP = f"control law: {model.describe_codes(model.Law)}"

DEFAULT_BUILD = Path("build")


def _fmt(value: float | None, spec: str) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return format("-", ">" + spec.split(".")[0])
    return format(value, spec)


def format_table(rows: list[tuple[str, str, Metrics | None, float]]) -> str:
    """One line per run: settling, overshoot, max |e|, final |e|, peak |E|, wall time."""
    w = max([40, *(len(name) for name, _, _, _ in rows)])
    head = (f"{'run':<{w}} {'status':<11} {'t_settle 2% [s]':>15} {'overshoot [deg]':>15} "
            f"{'max|e| [deg]':>13} {'final|e| [deg]':>14} {'peak|E| [V]':>11} {'wall [s]':>9}")
    lines = [head, "-" * len(head)]
    for name, status, m, wall in rows:
        if m is None:
            lines.append(f"{name:<{w}} {status:<11}")
            continue
        lines.append(
            f"{name:<{w}} {status:<11} {_fmt(m.settling_time, '15.2f')} "
            f"{_fmt(m.overshoot_deg, '15.3g')} {_fmt(m.max_error_deg, '13.4g')} "
            f"{_fmt(m.final_error_deg, '14.3g')} {_fmt(m.peak_voltage, '11.2f')} {wall:9.2f}"
        )
    return "\n".join(lines)


def _monolithic_rows(scenario: str, law: int, e_max: float, h: float, stop: float,
                     out: Path, sets: dict[str, dict] | None = None,
                     cache_dir: Path | None = None
                     ) -> tuple[list[tuple[str, str, Metrics | None, float]], list[tuple[str, object]]]:
    """The two monolithic references of a scenario (ZOH at h with this run's law and limit;
    continuous with law 1 and the FMU's default limit), with this run's --set values, from
    the cache when computed before. Rows for the table, and (label, trajectory) to plot."""
    from cosim.studies.scenarios import start_values

    step = step_of(scenario)
    rows, trajectories = [], []
    runs = (
        (f"monolithic ZOH {h:g}s, law {law}", law, e_max, "sampled",
         {"step": h, "stop_time": stop}),
        ("monolithic continuous, law 1", model.LAW_PAPER, model.ControllerGains().E_max,
         "continuous", {"stop_time": stop, "output_step": h}),
    )
    for name, run_law, limit, kind, kwargs in runs:
        values = start_values(scenario, run_law, limit, sets)
        values["controller"]["Ts"] = h
        setup = monolithic.setup_for(values)
        wall = time.perf_counter()
        tr = monolithic.cached(kind, setup, str(cache_dir) if cache_dir else None, **kwargs)
        wall = time.perf_counter() - wall
        m = compute(tr.time, tr.theta1, tr.theta1_d, tr.E, step)
        rows.append((f"{scenario}: {name}", tr.status, m, wall))
        trajectories.append((name, tr))
        slug = name.split(",")[0].replace(" ", "_").replace(".", "p")
        write_csv(out / f"{scenario}_{slug}_law{run_law}.csv", *monolithic.as_rows(tr))
        if INTERRUPTED.is_set():
            break
    return rows, trajectories


def _sets(args: argparse.Namespace, plant: Path, controller: Path,
          name_map: dict | None = None) -> dict[str, dict]:
    """The --set values, checked against the FMUs; the controller's Ts follows --step-size
    unless --set gives it."""
    from fmpy import read_model_description

    from cosim.studies.overrides import check_sets

    sets = check_sets(args.set, {"plant": plant, "controller": controller}, name_map)
    step = getattr(args, "step_size", None)
    if step is not None and "Ts" not in sets["controller"]:
        names = {v.name for v in read_model_description(str(controller)).modelVariables}
        ts = fmu_name(name_map or {}, CONTROLLER, "Ts")
        if ts in names:
            sets["controller"]["Ts"] = step
    return sets


def _check_e_max(e_max: float | None) -> None:
    if e_max is not None and not (e_max > 0 and math.isfinite(e_max)):
        raise ValueError(f"--e-max = {e_max!r} must be > 0")


def _e_max_for(law: int, e_max: float | None, say=print) -> float | None:
    """The paper's law 1 runs as written, with no voltage limit, unless --e-max gives one;
    the same rule for run and export-ssp."""
    if e_max is None and law == model.LAW_PAPER:
        say(f"law 1 is the paper's eq. (31) as written: no voltage limit (E_max = "
            f"{UNLIMITED_VOLTAGE:g} V); pass --e-max to limit it")
        return UNLIMITED_VOLTAGE
    return e_max


def cmd_run(args: argparse.Namespace) -> int:
    """`cosim run`: co-simulate the scenarios, print the table, write CSV and figures."""
    if args.ssp is not None:
        return _run_ssp(args)
    from cosim.master.connections import load_name_map

    args.scenario = args.scenario or "all"
    args.law = args.law or int(DEFAULT_LAW)
    args.step_size = args.step_size if args.step_size is not None else 0.01
    args.stop_time = args.stop_time if args.stop_time is not None else 10.0
    _check_e_max(args.e_max)
    plant, controller = ensure_fmus(args.plant, args.controller, args.build_dir, args.fmi)
    name_map = load_name_map(args.name_map)
    sets = _sets(args, plant, controller, name_map)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    scenarios = list(SCENARIOS) if args.scenario == "all" else [args.scenario]
    e_max = _e_max_for(args.law, args.e_max)
    rows = []
    failed = []
    record = None
    if args.record is not None:
        record = [c.strip() for c in args.record.split(",") if c.strip()]
        if not record:
            raise ValueError(f"--record {args.record!r} names no variable")

    def progress(t: float, wall: float) -> None:
        print(f"  t = {t:.6g} s of {args.stop_time:g} s ({100 * t / args.stop_time:.0f} %), "
              f"{wall:.0f} s of wall time", flush=True)

    interrupted = False
    for scenario in scenarios:
        run = run_scenario(
            plant, controller, scenario, args.law, args.step_size, args.stop_time, out,
            name_map, e_max, args.scheme, extra_start_values=sets, record=record,
            output_interval=args.output_interval, warn_bytes=WARN_BYTES,
            interface=args.interface, progress=progress,
        )
        res = run.result
        name = f"{scenario}: cosim {args.scheme} {args.step_size:g}s, law {args.law}"
        if args.interface == "me":
            name += ", ME where offered"
        rows.append((name, res.status, run.metrics, res.wall_time))
        rows.extend(_references_and_figure(args, run, name, e_max, sets, out))
        if res.status == "interrupted" or INTERRUPTED.is_set():
            interrupted = True
            print(f"{scenario}: {res.message or 'interrupted'}", file=sys.stderr)
            break
        if res.status != "ok":
            failed.append((name, res.message))
    print()
    print(format_table(rows))
    for name, message in failed:
        print(f"\nFAILED {name}:\n{message}\nPartial results were kept on disk.", file=sys.stderr)
    if interrupted:
        print("\ninterrupted (Ctrl-C): the rows reached are kept on disk", file=sys.stderr)
        return EXIT_INTERRUPTED
    return 1 if failed else 0


def _references_and_figure(args: argparse.Namespace, run, name: str, e_max: float | None,
                           sets: dict[str, dict], out: Path
                           ) -> list[tuple[str, str, Metrics | None, float]]:
    """After a scenario's run: its monolithic references (unless --no-reference or
    interrupted) and its figure; the references' rows for the table."""
    res, scenario = run.result, run.scenario
    rec = res.recorder
    rows: list[tuple[str, str, Metrics | None, float]] = []
    references: list = []
    if args.reference and res.status != "interrupted" and not INTERRUPTED.is_set():
        rows, references = _monolithic_rows(
            scenario, args.law,
            e_max if e_max is not None else model.ControllerGains().E_max,
            args.step_size, args.stop_time, out, sets, args.build_dir / "reference-cache")
    if len(rec):
        limit = sets["controller"].get("E_max", e_max if e_max is not None
                                       else model.ControllerGains().E_max)
        figure = plot_run(run.npy, f"{name} ({res.status})",
                          out / f"{scenario}_law{args.law}.{args.format}",
                          references=references, e_max=limit)
        print(f"wrote {run.csv}, {run.npy} ({len(rec)} rows) and {figure}")
    if run.metrics is None and len(rec):
        print(f"{scenario}: no metrics (they need plant.theta1 and plant.E recorded)")
    return rows


def _run_ssp(args: argparse.Namespace) -> int:
    from cosim.studies.ssp import package_experiment, run_ssp

    given = [f"--{n.replace('_', '-')}" for n in ("scenario", "law", "plant", "controller",
                                                    "name_map", "e_max", "step_size", "stop_time",
                                                    "set", "record")
             if getattr(args, n) is not None]
    if args.output_interval != 1:
        given.append("--output-interval")
    if args.interface != "cs":
        given.append("--interface")
    if given:
        raise ValueError(f"--ssp runs the package's own system, parameters and experiment: "
                         f"{', '.join(given)} cannot be given with it (export the package again "
                         "with cosim export-ssp to change them)")
    out = Path(args.out)
    start, stop, step = package_experiment(args.ssp)
    result, metrics = run_ssp(args.ssp, out)
    name = f"{Path(args.ssp).name}: cosim gauss-seidel {step:g}s to {stop:g}s"
    print(f"wrote {out / (Path(args.ssp).stem + '.csv')} ({len(result.recorder)} rows)")
    print()
    print(format_table([(name, result.status, metrics, result.wall_time)]))
    if result.status == "interrupted":
        print(f"\n{result.message}", file=sys.stderr)
        return EXIT_INTERRUPTED
    if result.status != "ok":
        print(f"\nFAILED {name}:\n{result.message}\nPartial results were kept on disk.",
              file=sys.stderr)
        return 1
    return 0


def cmd_export_ssp(args: argparse.Namespace) -> int:
    """`cosim export-ssp`: write the loop as an SSP 1.0 package."""
    from cosim.studies.overrides import merge
    from cosim.studies.scenarios import start_values
    from cosim.studies.ssp import export_ssp

    _check_e_max(args.e_max)
    for name in ("step_size", "stop_time"):
        value = getattr(args, name)
        if not (value > 0 and math.isfinite(value)):
            raise ValueError(f"--{name.replace('_', '-')} = {value!r} must be > 0")
    plant, controller = ensure_fmus(args.plant, args.controller, args.build_dir, args.fmi)
    sets = _sets(args, plant, controller)
    values = merge(start_values(args.scenario, args.law, _e_max_for(args.law, args.e_max)), sets)
    path = export_ssp(plant, controller, args.out, values, args.step_size, args.stop_time)
    print(f"wrote {path}")
    return 0


def cmd_cross_check(args: argparse.Namespace) -> int:
    """`cosim cross-check`: FMI cross-check artefacts for both FMUs."""
    from cosim.build.crosscheck import generate

    plant, controller = ensure_fmus(args.plant, args.controller, args.build_dir, args.fmi)
    for d in generate(plant, controller, args.out):
        print(f"wrote {d}")
    return 0


def cmd_bench(args: argparse.Namespace) -> int:
    """`cosim bench`: print the per-step cost report."""
    from cosim.studies.bench import run_bench

    if args.repeats < 1:
        raise ValueError(f"--repeats = {args.repeats!r} must be >= 1")
    plant, controller = ensure_fmus(args.plant, args.controller, args.build_dir, args.fmi)
    sets = _sets(args, plant, controller)
    native, native_controller = args.native, args.native_controller
    if shutil.which("cc") or shutil.which("gcc"):
        from cosim.build.native import NATIVE_CONTROLLER_NAME, build_native

        if native is None:
            native = build_native(args.build_dir)
        if native_controller is None:
            native_controller = build_native(args.build_dir, name=NATIVE_CONTROLLER_NAME)
    print(run_bench(plant, controller, native, args.repeats, args.profile, native_controller,
                    extra_start_values=sets))
    return 0


def cmd_sweep(args: argparse.Namespace) -> int:
    """`cosim sweep`: many runs on Dask, one CSV row each, and a plot. Exit status 0 when
    every run is ok, 1 when some run failed, 2 when the sweep could not run (bad
    arguments, scheduler unreachable or lost, no worker, a worker without this project's
    version), 130 on Ctrl-C (the rows done kept)."""
    from cosim.studies.sweep import SweepError, SweepInterrupted, plot_rows, run_sweep, write_rows

    if args.scheduler is None and args.workers < 1:
        raise ValueError(f"--workers = {args.workers} must be >= 1")
    runs_per_task = _runs_per_task(args.runs_per_task)
    grids = _study_arguments(args)
    plant, controller = ensure_fmus(args.plant, args.controller, args.build_dir, args.fmi)
    fixed = _sets(args, plant, controller)
    specs = _sweep_specs(args, grids)
    out = Path(args.out)
    csv_path, png_path = out / f"sweep_{args.study}.csv", out / f"sweep_{args.study}.png"
    try:
        rows, rate = run_sweep(specs, plant, controller, args.scenario, args.law,
                               args.stop_time, args.workers, args.scheduler,
                               connect_timeout=args.connect_timeout,
                               worker_timeout=args.worker_timeout, start_values=fixed,
                               runs_per_task=runs_per_task)
    except SweepError as exc:
        if exc.rows:
            write_rows(exc.rows, csv_path)
            plot_rows(exc.rows, png_path, f"{args.study} sweep, {args.scenario} (stopped)",
                      args.study)
            print(f"cosim: wrote {csv_path} ({len(exc.rows)} rows, the runs not done failed) and "
                  f"{png_path}", file=sys.stderr)
        print(f"cosim: {exc}", file=sys.stderr)
        return EXIT_INTERRUPTED if isinstance(exc, SweepInterrupted) else 2
    write_rows(rows, csv_path)
    plot_rows(rows, png_path, f"{args.study} sweep, {args.scenario}", args.study)
    failed = [r for r in rows if r["status"] != "ok"]
    where = args.scheduler or f"local cluster, {args.workers} workers"
    print(f"{len(rows)} runs ({len(failed)} not ok) on {where}: {rate:.2f} runs/s; "
          f"wrote {csv_path} and {png_path}")
    for r in failed[:5]:
        print(f"run {r['run']} {r['status']}: {r.get('message', '')}", file=sys.stderr)
    if len(failed) > 5:
        print(f"... and {len(failed) - 5} more failed runs, see {csv_path}", file=sys.stderr)
    return 1 if failed else 0


def _runs_per_task(text: str) -> int | None:
    """--runs-per-task: None for auto, else an integer >= 1."""
    if text == "auto":
        return None
    try:
        runs_per_task = int(text)
    except ValueError:
        runs_per_task = 0
    if runs_per_task < 1:
        raise ValueError(f"--runs-per-task = {text!r} must be 'auto' or an integer >= 1")
    return runs_per_task


def _study_arguments(args: argparse.Namespace) -> dict[str, list[float]]:
    """Check the study's options (and fill in their defaults); the gains study's grids."""
    other = {"mismatch": ("lambdas", "k1s"), "gains": ("runs", "spread")}[args.study]
    given = [f"--{n}" for n in other if getattr(args, n) is not None]
    if given:
        raise ValueError(f"{', '.join(given)} belong to the other study, not to --study "
                         f"{args.study}")
    args.runs = 20 if args.runs is None else args.runs
    args.spread = 0.2 if args.spread is None else args.spread
    args.lambdas = "2,3.4,5" if args.lambdas is None else args.lambdas
    args.k1s = "14,28,56" if args.k1s is None else args.k1s
    grids = {}
    if args.study == "mismatch":
        if args.runs < 1:
            raise ValueError(f"--runs = {args.runs} must be >= 1")
        if not (0.0 <= args.spread < 1.0):
            raise ValueError(f"--spread = {args.spread!r} must be >= 0 and < 1 (a spread of 1 or "
                             "more would draw masses and lengths of zero or less)")
        return grids
    for name in ("lambdas", "k1s"):
        text = getattr(args, name)
        try:
            values = [float(v) for v in text.split(",") if v.strip()]
        except ValueError:
            raise ValueError(f"--{name} {text!r}: expected comma-separated numbers") from None
        if not values or not all(math.isfinite(v) for v in values):
            raise ValueError(f"--{name} {text!r}: every value must be a finite number "
                             "(one outside the gain's bound makes a failed run of its own)")
        grids[name] = values
    return grids


def _sweep_specs(args: argparse.Namespace, grids: dict[str, list[float]]) -> list:
    """The runs of the study."""
    from cosim.studies.sweep import gain_specs, mismatch_specs

    if args.study == "mismatch":
        return mismatch_specs(args.runs, args.spread, args.seed)
    return gain_specs(grids["lambdas"], grids["k1s"])


def cmd_doctor(args: argparse.Namespace) -> int:
    """`cosim doctor`: host settings for this machine; checks that built FMUs load."""
    from cosim.doctor import report

    text, ok = report(args.build_dir)
    print(text)
    return 0 if ok else 1


def _fmu_arguments(p: argparse.ArgumentParser) -> None:
    """--plant, --controller, --build-dir and --set, shared by the subcommands that load FMUs."""
    p.add_argument("--plant", type=Path, help="plant FMU (default: build/FingerPlant.fmu)")
    p.add_argument("--controller", type=Path,
                   help="controller FMU (default: build/BacksteppingController.fmu)")
    p.add_argument("--build-dir", type=Path, default=DEFAULT_BUILD,
                   help="where default FMUs are built if missing or out of date, and the "
                   "monolithic references are cached")
    p.add_argument("--set", action="append", metavar="ROLE.NAME=VALUE",
                   help="a start value, e.g. plant.m1=0.06 or controller.lambda=5 (repeatable; "
                   "checked against the FMU's modelDescription before anything runs)")
    p.add_argument("--fmi", choices=["2", "3"], default="2",
                   help="FMI version of the default FMUs: 2 (FingerPlant.fmu, ...) or 3 "
                        "(FingerPlant3.fmu, ...); given FMUs may be of either version")


class _Help(argparse.ArgumentDefaultsHelpFormatter):
    """--help shows each option's default (not when it has none)."""

    def _get_help_string(self, action: argparse.Action) -> str:
        if action.default is None or isinstance(action.default, bool):  # flags say it
            return action.help or ""
        return super()._get_help_string(action)


def build_parser() -> argparse.ArgumentParser:
    """The `cosim` argument parser."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        own = version("fingerfmu")
    except PackageNotFoundError:  # run from a source tree that is not installed
        own = "unknown (not installed)"
    parser = argparse.ArgumentParser(prog="cosim", description=__doc__, formatter_class=_Help)
    parser.add_argument("--version", action="version", version=f"cosim (fingerfmu) {own}")
    sub = parser.add_subparsers(dest="command", required=True)

    _add_run(sub)
    _add_export_ssp(sub)
    _add_cross_check(sub)
    _add_bench(sub)
    _add_sweep(sub)
    _add_doctor(sub)
    return parser


def _add(sub, name: str, **kw) -> argparse.ArgumentParser:
    return sub.add_parser(name, formatter_class=_Help, **kw)


def _add_run(sub) -> None:
    """`cosim run`'s options."""
    run = _add(sub, "run", help="co-simulate the paper's scenarios")
    run.add_argument("--scenario", choices=[*SCENARIOS, "all"],
                     help="which scenario (default: all)")
    _fmu_arguments(run)
    run.add_argument("--law", type=int, choices=LAWS,
                     help=f"{LAW_HELP} (default: {int(DEFAULT_LAW)})")
    run.add_argument("--step-size", type=float,
                     help="communication step [s]; the controller's Ts follows it unless --set "
                     "controller.Ts=... (default: 0.01)")
    run.add_argument("--stop-time", type=float, help="stop time [s] (default: 10)")
    run.add_argument("--out", type=Path, default=Path("results"), help="output directory")
    run.add_argument("--name-map", type=Path, help="JSON name map for FMUs named otherwise")
    run.add_argument("--e-max", type=float,
                     help="controller voltage limit E_max [V] (default: the FMU's, 24 V; law 1: "
                     "none)")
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
    run.add_argument("--format", choices=["png", "pdf", "svg"], default="png",
                     help="format of the figures")
    run.set_defaults(func=cmd_run)


def _add_export_ssp(sub) -> None:
    """`cosim export-ssp`'s options."""
    ssp = _add(sub, "export-ssp", help="write the loop as an SSP 1.0 package")
    _fmu_arguments(ssp)
    ssp.add_argument("--scenario", choices=list(SCENARIOS), default="cubic")
    ssp.add_argument("--law", type=int, choices=LAWS, default=int(DEFAULT_LAW), help=LAW_HELP)
    ssp.add_argument("--e-max", type=float,
                     help="controller voltage limit E_max [V] (law 1: none unless given)")
    ssp.add_argument("--step-size", type=float, default=0.01, help="fixed communication step [s]")
    ssp.add_argument("--stop-time", type=float, default=10.0, help="stop time [s]")
    ssp.add_argument("--out", type=Path, default=Path("results/FingerLoop.ssp"))
    ssp.set_defaults(func=cmd_export_ssp)


def _add_cross_check(sub) -> None:
    """`cosim cross-check`'s options."""
    xc = _add(sub, "cross-check", help="FMI cross-check artefacts for both FMUs")
    _fmu_arguments(xc)
    xc.add_argument("--out", type=Path, default=Path("build/cross-check"))
    xc.set_defaults(func=cmd_cross_check)


def _add_bench(sub) -> None:
    """`cosim bench`'s options."""
    bench = _add(sub, "bench", help="cost per communication step, with ratios")
    _fmu_arguments(bench)
    bench.add_argument("--native", type=Path,
                       help="native plant FMU for cases (b), (e) (default: build it with cc)")
    bench.add_argument("--native-controller", type=Path,
                       help="native controller FMU for case (e) (default: build it with cc)")
    bench.add_argument("--repeats", type=int, default=5, help="runs per case")
    bench.add_argument("--profile", action="store_true",
                       help="also profile one run of (a) and print where a step goes")
    bench.set_defaults(func=cmd_bench)


def _add_sweep(sub) -> None:
    """`cosim sweep`'s options."""
    sweep = _add(sub, "sweep", help="many runs with varied parameters, on Dask")
    sweep.add_argument("--study", choices=["mismatch", "gains"], default="mismatch",
                       help="mismatch: the controller's copy of the plant parameters drawn off "
                       "the plant's; gains: a grid over lambda and k1")
    sweep.add_argument("--runs", type=int, help="mismatch: number of runs (default: 20)")
    sweep.add_argument("--spread", type=float,
                       help="mismatch: +- relative spread of the parameters (default: 0.2)")
    sweep.add_argument("--seed", type=int, default=1, help="mismatch: random seed")
    sweep.add_argument("--lambdas", help="gains: comma-separated lambda values (default: 2,3.4,5)")
    sweep.add_argument("--k1s", help="gains: comma-separated k1 values (default: 14,28,56)")
    sweep.add_argument("--scenario", choices=list(SCENARIOS), default="cubic",
                       help="the scenario every run follows")
    sweep.add_argument("--law", type=int, choices=LAWS, default=int(DEFAULT_LAW), help=LAW_HELP)
    sweep.add_argument("--stop-time", type=float, default=10.0, help="stop time of each run [s]")
    sweep.add_argument("--workers", type=int, default=os.cpu_count() or 1,
                       help="local Dask workers (one per core)")
    sweep.add_argument("--scheduler", help="address of a Dask scheduler (default: local cluster)")
    sweep.add_argument("--runs-per-task", default="auto",
                       help="runs per Dask task: an integer, or auto (about 8 tasks per worker thread, "
                            "at most 32 runs each; a task costs about as much as a native run)")
    sweep.add_argument("--connect-timeout", type=float, default=10.0,
                       help="seconds to reach the scheduler before giving up (exit 2)")
    sweep.add_argument("--worker-timeout", type=float, default=60.0,
                       help="seconds without any worker before giving up: at the start, "
                            "exit 2; mid-sweep, the runs not done fail")
    _fmu_arguments(sweep)
    sweep.add_argument("--out", type=Path, default=Path("results"),
                       help="where the CSV and the figure go")
    sweep.set_defaults(func=cmd_sweep)


def _add_doctor(sub) -> None:
    """`cosim doctor`'s options."""
    doctor = _add(sub, "doctor", help="what a non-Python host needs; do the FMUs load")
    doctor.add_argument("--build-dir", type=Path, default=DEFAULT_BUILD)
    doctor.set_defaults(func=cmd_doctor)


def main(argv: list[str] | None = None) -> int:
    """Entry point of the `cosim` console command; returns the exit status."""
    args = build_parser().parse_args(argv)
    with deferred_sigint():
        return _main(args)


def _main(args: argparse.Namespace) -> int:
    if args.command == "run" and args.output_interval < 1:
        print(f"cosim: --output-interval = {args.output_interval!r} must be >= 1", file=sys.stderr)
        return 2
    if args.command in ("run", "sweep"):
        for name in (("step_size", "stop_time") if args.command == "run"
                     else ("stop_time", "connect_timeout", "worker_timeout")):
            value = getattr(args, name)
            if value is not None and not (value > 0 and math.isfinite(value)):
                print(f"cosim: --{name.replace('_', '-')} = {value!r} must be > 0",
                      file=sys.stderr)
                return 2
    try:
        return args.func(args)
    except (FileNotFoundError, KeyError, ValueError) as exc:
        print(f"cosim: {exc}", file=sys.stderr)
        return 2
    except Exception as exc:  # noqa: BLE001 - fmpy reports a failed load as plain Exception
        print(f"cosim: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
