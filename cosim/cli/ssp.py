"""SSP on the command line: `cosim export-ssp` writes the loop as an SSP 1.0 package,
`cosim run --ssp` runs a package's system."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from cosim.build.fmus import ensure_fmus
from cosim.cli.common import (
    LAW_HELP,
    LAWS,
    add_command,
    check_e_max,
    check_out,
    e_max_for,
    fmu_arguments,
    fmu_sets,
    make_out,
)
from cosim.cli.table import format_table
from cosim.master.errors import UserError, check_positive
from cosim.master.interrupt import EXIT_INTERRUPTED
from cosim.studies.params import RunParameters
from cosim.studies.scenarios import SCENARIOS
from fmu_src.contract import DEFAULT_LAW


def run_ssp_package(args: argparse.Namespace) -> int:
    """`cosim run --ssp PACKAGE`: run the package's own system, parameters and experiment."""
    from cosim.studies.ssp import package_experiment, package_run_parameters, run_ssp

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
    check_package(args.ssp)
    start, stop, step = package_experiment(args.ssp)
    check_out(out)  # made by the run's first file: none if it cannot start
    changed = package_run_parameters(args.ssp)
    result, metrics = run_ssp(args.ssp, out)
    name = f"{Path(args.ssp).name}: cosim gauss-seidel {step:g}s to {stop:g}s"
    _write_figure(args, result, name, out, changed, step_size=step, stop_time=stop)
    print()
    if changed is not None:
        print("\n".join(changed.lines()))
    print(format_table([(name, result.status, metrics, result.wall_time)]))
    if result.status == "interrupted":
        print(f"\n{result.message}", file=sys.stderr)
        return EXIT_INTERRUPTED
    if result.status != "ok":
        print(f"\nFAILED {name}:\n{result.message}\nPartial results were kept on disk.",
              file=sys.stderr)
        return 1
    return 0


def _write_figure(args: argparse.Namespace, result, name: str, out: Path,
                  changed: RunParameters | None, **experiment: float) -> None:
    """The run's figure beside its CSV and `.npy`, as `cosim run` draws it (the package's
    E_max for the voltage limit, what it changes from the FMUs' defaults under the title),
    the sidecar `.json` that says those changes, and the line that names the files."""
    from cosim.studies.plots import plot_run
    from cosim.studies.ssp import package_parameters

    stem = out / Path(args.ssp).stem
    rows = len(result.recorder)
    if not rows:
        print(f"wrote {stem.with_suffix('.csv')} and {stem.with_suffix('.npy')} (no rows)")
        return
    e_max = package_parameters(args.ssp).get("controller", {}).get("E_max")
    figure = plot_run(stem.with_suffix(".npy"), f"{name} ({result.status})",
                      stem.with_suffix(f".{args.format}"), e_max=e_max,
                      subtitle=changed.subtitle() if changed is not None else "")
    sidecar = "" if changed is None else \
        f", {changed.write_sidecar(stem.with_suffix('.csv'), package=Path(args.ssp).name, **experiment)}"
    print(f"wrote {stem.with_suffix('.csv')}, {stem.with_suffix('.npy')} ({rows} rows){sidecar} "
          f"and {figure}")


def check_package(path: Path) -> None:
    """UserError naming the --ssp file when it is missing or not an SSP package."""
    import zipfile
    from xml.etree import ElementTree

    what = f"--ssp {path}"
    if not path.is_file():
        raise UserError(f"{what} " + ("is a folder, not an SSP package file" if path.is_dir()
                                      else "does not exist"))
    if not zipfile.is_zipfile(path):
        raise UserError(f"{what} is not an SSP package: it is not a zip file (an SSP package is "
                        "a zip file holding a SystemStructure.ssd)")
    with zipfile.ZipFile(path) as z:
        names = z.namelist()
        if "SystemStructure.ssd" not in names:
            fmu = " (it is an FMU: give it as --plant or --controller)" \
                if "modelDescription.xml" in names else ""
            raise UserError(f"{what} is a zip file but not an SSP package: it holds no "
                            f"SystemStructure.ssd{fmu}")
        try:
            ElementTree.fromstring(z.read("SystemStructure.ssd"))
        except ElementTree.ParseError as exc:
            line, column = exc.position
            raise UserError(f"{what}: its SystemStructure.ssd is not well-formed XML at line "
                            f"{line}, column {column}") from None


def cmd_export_ssp(args: argparse.Namespace) -> int:
    """`cosim export-ssp`: write the loop as an SSP 1.0 package."""
    from cosim.studies.overrides import merge
    from cosim.studies.scenarios import start_values
    from cosim.studies.ssp import export_ssp

    check_e_max(args.e_max)
    for name in ("step_size", "stop_time"):
        check_positive(f"--{name.replace('_', '-')}", getattr(args, name))
    plant, controller = ensure_fmus(args.plant, args.controller, args.build_dir, args.fmi)
    sets = fmu_sets(args, plant, controller)
    values = merge(start_values(args.scenario, args.law, e_max_for(args.law, args.e_max)), sets)
    if Path(args.out).is_dir():
        raise UserError(f"--out {args.out} is a folder: export-ssp writes one package file "
                        f"(e.g. --out {Path(args.out) / 'FingerLoop.ssp'})")
    make_out(Path(args.out).parent)
    path = export_ssp(plant, controller, args.out, values, args.step_size, args.stop_time)
    print(f"wrote {path}")
    return 0


def add_export_ssp(sub) -> None:
    """`cosim export-ssp`'s options."""
    ssp = add_command(sub, "export-ssp", help="write the loop as an SSP 1.0 package")
    fmu_arguments(ssp)
    ssp.add_argument("--scenario", choices=list(SCENARIOS), default="cubic",
                     help="the scenario whose reference and start values the package binds")
    ssp.add_argument("--law", type=int, choices=LAWS, default=int(DEFAULT_LAW), help=LAW_HELP)
    ssp.add_argument("--e-max", type=float,
                     help="controller voltage limit E_max [V] (default: the FMU's, 24 V; law 1: "
                     "none unless given)")
    ssp.add_argument("--step-size", type=float, default=0.01, help="fixed communication step [s]")
    ssp.add_argument("--stop-time", type=float, default=10.0, help="stop time [s]")
    ssp.add_argument("--out", type=Path, default=Path("results/FingerLoop.ssp"),
                     help="the SSP package file to write (its folder is made if missing)")
    ssp.set_defaults(func=cmd_export_ssp)
