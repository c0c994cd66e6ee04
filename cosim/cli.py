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

import numpy as np

from fmu_src import model
from fmu_src.interface import DEFAULT_LAW

from . import reference as monolithic
from .metrics import Metrics, compute
from .plots import plot_run
from .recording import WARN_BYTES, write_csv
from .scenarios import SCENARIOS, UNLIMITED_VOLTAGE, run_scenario, step_of

LAWS = [int(code) for code in model.Law]
LAW_HELP = f"control law: {model.describe_codes(model.Law)} (default {int(DEFAULT_LAW)})"

DEFAULT_BUILD = Path("build")


def _fmt(value: float | None, spec: str) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return format("-", ">" + spec.split(".")[0])
    return format(value, spec)


def format_table(rows: list[tuple[str, str, Metrics | None, float]]) -> str:
    """One line per run: settling, overshoot, max |e|, final |e|, peak |E|, wall time."""
    head = (f"{'run':<40} {'status':<7} {'t_settle 2% [s]':>15} {'overshoot [deg]':>15} "
            f"{'max|e| [deg]':>13} {'final|e| [deg]':>14} {'peak|E| [V]':>11} {'wall [s]':>9}")
    lines = [head, "-" * len(head)]
    for name, status, m, wall in rows:
        if m is None:
            lines.append(f"{name:<40} {status:<7}")
            continue
        lines.append(
            f"{name:<40} {status:<7} {_fmt(m.settling_time, '15.2f')} "
            f"{_fmt(m.overshoot_deg, '15.3g')} {_fmt(m.max_error_deg, '13.4g')} "
            f"{_fmt(m.final_error_deg, '14.3g')} {_fmt(m.peak_voltage, '11.2f')} {wall:9.2f}"
        )
    return "\n".join(lines)


def ensure_fmus(plant: Path | None, controller: Path | None, build_dir: Path) -> tuple[Path, Path]:
    """Given FMU paths, or the default ones in build_dir, built first if missing or older
    than the model sources."""
    from .fmubuild import build_fmu, is_current

    out = []
    for given, name in ((plant, "FingerPlant"), (controller, "BacksteppingController")):
        if given is not None:
            if not Path(given).is_file():
                raise FileNotFoundError(f"FMU not found: {given}")
            out.append(Path(given))
            continue
        path = build_dir / f"{name}.fmu"
        if not is_current(path, name):
            print(f"building {path} ...")
            build_fmu(name, build_dir)
        out.append(path)
    return out[0], out[1]


def _monolithic_rows(scenario: str, law: int, e_max: float, h: float, stop: float,
                     out: Path) -> list[tuple[str, str, Metrics | None, float]]:
    settings = model.ReferenceSettings(kind=SCENARIOS[scenario])
    step = step_of(scenario)
    rows = []
    runs = (
        (f"monolithic ZOH {h:g}s, law {law}", law, lambda s: monolithic.sampled(s, h, stop)),
        ("monolithic continuous, law 1", model.LAW_PAPER,
         lambda s: monolithic.continuous(s, stop, h)),
    )
    for name, run_law, fn in runs:
        # the sampled run uses this run's limit; the continuous one the FMU default
        limit = e_max if name.startswith("monolithic ZOH") else model.ControllerGains().E_max
        gains = model.ControllerGains(E_max=limit, Ts=h)
        setup = monolithic.Setup(gains=gains, reference=settings, law=run_law)
        wall = time.perf_counter()
        tr = fn(setup)
        wall = time.perf_counter() - wall
        m = compute(tr.time, tr.theta1, tr.theta1_d, tr.E, step)
        rows.append((f"{scenario}: {name}", tr.status, m, wall))
        slug = name.split(",")[0].replace(" ", "_").replace(".", "p")
        fields = ("time", "theta1", "omega1", "tau_a", "theta1_d", "E")
        data = np.empty(len(tr.time), [(f, np.float64) for f in fields])
        for f in fields:
            data[f] = getattr(tr, f)
        write_csv(out / f"{scenario}_{slug}_law{run_law}.csv", data)
    return rows


def cmd_run(args: argparse.Namespace) -> int:
    """`cosim run`: co-simulate the scenarios, print the table, write CSV and PNG."""
    if args.ssp is not None:
        return _run_ssp(args)
    plant, controller = ensure_fmus(args.plant, args.controller, args.build_dir)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    scenarios = list(SCENARIOS) if args.scenario == "all" else [args.scenario]
    e_max = args.e_max
    if e_max is None and args.law == model.LAW_PAPER:
        e_max = UNLIMITED_VOLTAGE
        print(f"law 1 is the paper's eq. (31) as written: no voltage limit (E_max = {e_max:g} V);"
              " pass --e-max to limit it")
    rows = []
    failed = []
    record = None
    if args.record is not None:
        record = [c.strip() for c in args.record.split(",") if c.strip()]
        if not record:
            raise ValueError(f"--record {args.record!r} names no variable")
    for scenario in scenarios:
        run = run_scenario(
            plant, controller, scenario, args.law, args.step_size, args.stop_time, out,
            args.name_map, e_max, args.scheme, record=record,
            output_interval=args.output_interval, warn_bytes=WARN_BYTES,
            interface=args.interface,
        )
        res = run.result
        name = f"{scenario}: cosim {args.scheme} {args.step_size:g}s, law {args.law}"
        if args.interface == "me":
            name += ", ME where offered"
        rows.append((name, res.status, run.metrics, res.wall_time))
        rec = res.recorder
        if len(rec):
            png = plot_run(run.npy, f"{name} ({res.status})", out / f"{scenario}_law{args.law}.png")
            print(f"wrote {run.csv}, {run.npy} ({len(rec)} rows) and {png}")
        if run.metrics is None and len(rec):
            print(f"{scenario}: no metrics (they need plant.theta1 and plant.E recorded)")
        if res.status != "ok":
            failed.append((name, res.message))
        if args.reference:
            rows.extend(_monolithic_rows(
                scenario, args.law, e_max if e_max is not None else model.ControllerGains().E_max,
                args.step_size, args.stop_time, out))
    print()
    print(format_table(rows))
    for name, message in failed:
        print(f"\nFAILED {name}:\n{message}\nPartial results were kept on disk.", file=sys.stderr)
    return 1 if failed else 0


def _run_ssp(args: argparse.Namespace) -> int:
    from .ssp import run_ssp

    if args.record is not None or args.output_interval != 1:
        raise ValueError("--record and --output-interval apply to the scenarios, not to --ssp")
    out = Path(args.out)
    result, metrics = run_ssp(args.ssp, out, args.step_size, args.stop_time)
    name = f"{Path(args.ssp).name}: cosim gauss-seidel {args.step_size:g}s"
    print(f"wrote {out / (Path(args.ssp).stem + '.csv')} ({len(result.recorder)} rows)")
    print()
    print(format_table([(name, result.status, metrics, result.wall_time)]))
    if result.status != "ok":
        print(f"\nFAILED {name}:\n{result.message}\nPartial results were kept on disk.",
              file=sys.stderr)
        return 1
    return 0


def cmd_export_ssp(args: argparse.Namespace) -> int:
    """`cosim export-ssp`: write the loop as an SSP 1.0 package."""
    from .scenarios import start_values
    from .ssp import export_ssp

    plant, controller = ensure_fmus(args.plant, args.controller, args.build_dir)
    values = start_values(args.scenario, args.law, args.e_max)
    path = export_ssp(plant, controller, args.out, values, args.step_size, args.stop_time)
    print(f"wrote {path}")
    return 0


def cmd_cross_check(args: argparse.Namespace) -> int:
    """`cosim cross-check`: FMI cross-check artefacts for both FMUs."""
    from .crosscheck import generate

    plant, controller = ensure_fmus(args.plant, args.controller, args.build_dir)
    for d in generate(plant, controller, args.out):
        print(f"wrote {d}")
    return 0


def cmd_bench(args: argparse.Namespace) -> int:
    """`cosim bench`: print the per-step cost report."""
    from .bench import run_bench

    plant, controller = ensure_fmus(args.plant, args.controller, args.build_dir)
    native, native_controller = args.native, args.native_controller
    if shutil.which("cc") or shutil.which("gcc"):
        from .fmubuild import NATIVE_CONTROLLER_NAME, build_native

        if native is None:
            native = build_native(args.build_dir)
        if native_controller is None:
            native_controller = build_native(args.build_dir, name=NATIVE_CONTROLLER_NAME)
    print(run_bench(plant, controller, native, args.repeats, args.profile, native_controller))
    return 0


def cmd_sweep(args: argparse.Namespace) -> int:
    """`cosim sweep`: many runs on Dask, one CSV row each, and a plot."""
    from .sweep import gain_specs, mismatch_specs, plot_rows, run_sweep, write_rows

    plant, controller = ensure_fmus(args.plant, args.controller, args.build_dir)
    if args.study == "mismatch":
        specs = mismatch_specs(args.runs, args.spread, args.seed)
    else:
        specs = gain_specs([float(v) for v in args.lambdas.split(",")],
                           [float(v) for v in args.k1s.split(",")])
    rows, rate = run_sweep(specs, plant, controller, args.scenario, args.law, args.stop_time,
                           args.workers, args.scheduler)
    out = Path(args.out)
    write_rows(rows, out / f"sweep_{args.study}.csv")
    plot_rows(rows, out / f"sweep_{args.study}.png", f"{args.study} sweep, {args.scenario}")
    failed = sum(r["status"] != "ok" for r in rows)
    where = args.scheduler or f"local cluster, {args.workers} workers"
    print(f"{len(rows)} runs ({failed} not ok) on {where}: {rate:.2f} runs/s; "
          f"wrote {out / f'sweep_{args.study}.csv'} and {out / f'sweep_{args.study}.png'}")
    return 0


def cmd_doctor(args: argparse.Namespace) -> int:
    """`cosim doctor`: host settings for this machine; checks that built FMUs load."""
    from .doctor import report

    text, ok = report(args.build_dir)
    print(text)
    return 0 if ok else 1


def _fmu_arguments(p: argparse.ArgumentParser) -> None:
    """--plant, --controller and --build-dir, shared by the subcommands that load FMUs."""
    p.add_argument("--plant", type=Path, help="plant FMU (default: build/FingerPlant.fmu)")
    p.add_argument("--controller", type=Path,
                   help="controller FMU (default: build/BacksteppingController.fmu)")
    p.add_argument("--build-dir", type=Path, default=DEFAULT_BUILD,
                   help="where default FMUs are built if missing or out of date")


def build_parser() -> argparse.ArgumentParser:
    """The `cosim` argument parser."""
    parser = argparse.ArgumentParser(prog="cosim", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="co-simulate the paper's scenarios")
    run.add_argument("--scenario", choices=[*SCENARIOS, "all"], default="all")
    _fmu_arguments(run)
    run.add_argument("--law", type=int, choices=LAWS, default=int(DEFAULT_LAW), help=LAW_HELP)
    run.add_argument("--step-size", type=float, default=0.01, help="communication step [s]")
    run.add_argument("--stop-time", type=float, default=10.0, help="stop time [s]")
    run.add_argument("--out", type=Path, default=Path("results"), help="output directory")
    run.add_argument("--name-map", type=Path, help="JSON name map for FMUs named otherwise")
    run.add_argument("--e-max", type=float, help="controller voltage limit E_max [V]")
    run.add_argument("--scheme", choices=["gauss-seidel", "jacobi"], default="gauss-seidel",
                     help="coupling: by declared dependencies (default) or all at once")
    run.add_argument("--interface", choices=["cs", "me"], default="cs",
                     help="an FMU that offers both: run it as co-simulation (default) or as "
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
    run.set_defaults(func=cmd_run)
    ssp = sub.add_parser("export-ssp", help="write the loop as an SSP 1.0 package")
    _fmu_arguments(ssp)
    ssp.add_argument("--scenario", choices=list(SCENARIOS), default="cubic")
    ssp.add_argument("--law", type=int, choices=LAWS, default=int(DEFAULT_LAW), help=LAW_HELP)
    ssp.add_argument("--e-max", type=float)
    ssp.add_argument("--step-size", type=float, default=0.01)
    ssp.add_argument("--stop-time", type=float, default=10.0)
    ssp.add_argument("--out", type=Path, default=Path("results/FingerLoop.ssp"))
    ssp.set_defaults(func=cmd_export_ssp)
    xc = sub.add_parser("cross-check", help="FMI cross-check artefacts for both FMUs")
    _fmu_arguments(xc)
    xc.add_argument("--out", type=Path, default=Path("build/cross-check"))
    xc.set_defaults(func=cmd_cross_check)
    bench = sub.add_parser("bench", help="cost per communication step, with ratios")
    _fmu_arguments(bench)
    bench.add_argument("--native", type=Path,
                       help="native plant FMU for cases (b), (e) (default: build it with cc)")
    bench.add_argument("--native-controller", type=Path,
                       help="native controller FMU for case (e) (default: build it with cc)")
    bench.add_argument("--repeats", type=int, default=5, help="runs per case")
    bench.add_argument("--profile", action="store_true",
                       help="also profile one run of (a) and print where a step goes")
    bench.set_defaults(func=cmd_bench)
    sweep = sub.add_parser("sweep", help="many runs with varied parameters, on Dask")
    sweep.add_argument("--study", choices=["mismatch", "gains"], default="mismatch")
    sweep.add_argument("--runs", type=int, default=20, help="mismatch: number of runs")
    sweep.add_argument("--spread", type=float, default=0.2, help="mismatch: +- relative spread")
    sweep.add_argument("--seed", type=int, default=1)
    sweep.add_argument("--lambdas", default="2,3.4,5", help="gains: comma-separated lambda values")
    sweep.add_argument("--k1s", default="14,28,56", help="gains: comma-separated k1 values")
    sweep.add_argument("--scenario", choices=list(SCENARIOS), default="cubic")
    sweep.add_argument("--law", type=int, choices=LAWS, default=int(DEFAULT_LAW), help=LAW_HELP)
    sweep.add_argument("--stop-time", type=float, default=10.0)
    sweep.add_argument("--workers", type=int, default=os.cpu_count() or 1,
                       help="local Dask workers (default: one per core)")
    sweep.add_argument("--scheduler", help="address of a Dask scheduler (default: local cluster)")
    _fmu_arguments(sweep)
    sweep.add_argument("--out", type=Path, default=Path("results"))
    sweep.set_defaults(func=cmd_sweep)
    doctor = sub.add_parser("doctor", help="what a non-Python host needs; do the FMUs load")
    doctor.add_argument("--build-dir", type=Path, default=DEFAULT_BUILD)
    doctor.set_defaults(func=cmd_doctor)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the `cosim` console command; returns the exit status."""
    args = build_parser().parse_args(argv)
    if args.command == "run" and args.output_interval < 1:
        print(f"cosim: --output-interval = {args.output_interval!r} must be >= 1", file=sys.stderr)
        return 2
    if args.command in ("run", "sweep"):
        for name in ("step_size", "stop_time") if args.command == "run" else ("stop_time",):
            value = getattr(args, name)
            if not (value > 0 and math.isfinite(value)):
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
