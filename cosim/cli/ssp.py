"""SSP on the command line: `cosim export-ssp` writes the loop as an SSP 1.0 package,
`cosim run --ssp` runs a package's system."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from cosim.build.fmus import ensure_fmus
from cosim.cli.common import LAW_HELP, LAWS, add_command, check_e_max, e_max_for, fmu_arguments, fmu_sets
from cosim.cli.table import format_table
from cosim.master.interrupt import EXIT_INTERRUPTED
from cosim.studies.scenarios import SCENARIOS
from fmu_src.contract import DEFAULT_LAW


def run_ssp_package(args: argparse.Namespace) -> int:
    """`cosim run --ssp PACKAGE`: run the package's own system, parameters and experiment."""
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

    check_e_max(args.e_max)
    for name in ("step_size", "stop_time"):
        value = getattr(args, name)
        if not (value > 0 and math.isfinite(value)):
            raise ValueError(f"--{name.replace('_', '-')} = {value!r} must be > 0")
    plant, controller = ensure_fmus(args.plant, args.controller, args.build_dir, args.fmi)
    sets = fmu_sets(args, plant, controller)
    values = merge(start_values(args.scenario, args.law, e_max_for(args.law, args.e_max)), sets)
    path = export_ssp(plant, controller, args.out, values, args.step_size, args.stop_time)
    print(f"wrote {path}")
    return 0


def add_export_ssp(sub) -> None:
    """`cosim export-ssp`'s options."""
    ssp = add_command(sub, "export-ssp", help="write the loop as an SSP 1.0 package")
    fmu_arguments(ssp)
    ssp.add_argument("--scenario", choices=list(SCENARIOS), default="cubic")
    ssp.add_argument("--law", type=int, choices=LAWS, default=int(DEFAULT_LAW), help=LAW_HELP)
    ssp.add_argument("--e-max", type=float,
                     help="controller voltage limit E_max [V] (law 1: none unless given)")
    ssp.add_argument("--step-size", type=float, default=0.01, help="fixed communication step [s]")
    ssp.add_argument("--stop-time", type=float, default=10.0, help="stop time [s]")
    ssp.add_argument("--out", type=Path, default=Path("results/FingerLoop.ssp"))
    ssp.set_defaults(func=cmd_export_ssp)
