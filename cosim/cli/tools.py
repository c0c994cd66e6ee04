"""The smaller `cosim` subcommands: `cross-check`, `bench`, `doctor`, `build`."""

from __future__ import annotations

import argparse
import json
import math
import shutil
from pathlib import Path

from cosim.build.fmus import ensure_fmus
from cosim.cli.common import (
    DEFAULT_BUILD,
    add_command,
    fmu_arguments,
    fmu_sets,
)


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
    if not (args.stop_time >= 0.01 and math.isfinite(args.stop_time)):
        raise ValueError(f"--stop-time = {args.stop_time!r} must be at least one step "
                         "of 0.01 s")
    plant, controller = ensure_fmus(args.plant, args.controller, args.build_dir, args.fmi)
    sets = fmu_sets(args, plant, controller)
    native, native_controller = args.native, args.native_controller
    if shutil.which("cc") or shutil.which("gcc"):
        from cosim.build.native import NATIVE_CONTROLLER_NAME, build_native

        if native is None:
            native = build_native(args.build_dir)
        if native_controller is None:
            native_controller = build_native(args.build_dir, name=NATIVE_CONTROLLER_NAME)
    report = run_bench(plant, controller, native, args.repeats, args.profile,
                       native_controller, extra_start_values=sets, stop_time=args.stop_time)
    print(report.text)
    if args.json is not None:
        args.json.write_text(json.dumps({"medians_us": report.medians,
                                         "peers_us": report.peers}, indent=1) + "\n")
    return 0


def cmd_doctor(args: argparse.Namespace) -> int:
    """`cosim doctor`: host settings for this machine; checks that built FMUs load."""
    from cosim.doctor import report

    text, ok = report(args.build_dir)
    print(text)
    return 0 if ok else 1


def add_cross_check(sub) -> None:
    """`cosim cross-check`'s options."""
    xc = add_command(sub, "cross-check", help="FMI cross-check artefacts for both FMUs")
    fmu_arguments(xc)
    xc.add_argument("--out", type=Path, default=Path("build/cross-check"))
    xc.set_defaults(func=cmd_cross_check)


def add_bench(sub) -> None:
    """`cosim bench`'s options."""
    bench = add_command(sub, "bench", help="cost per communication step, with ratios to the "
                        "floors and to the other masters installed")
    fmu_arguments(bench)
    bench.add_argument("--native", type=Path,
                       help="native plant FMU for cases (b), (e) (default: build it with cc)")
    bench.add_argument("--native-controller", type=Path,
                       help="native controller FMU for case (e) (default: build it with cc)")
    bench.add_argument("--repeats", type=int, default=5, help="runs per case")
    bench.add_argument("--stop-time", type=float, default=10.0,
                       help="stop time of the cubic each case runs [s], at 0.01 s per step")
    bench.add_argument("--json", type=Path,
                       help="also write each case's median us per step (and each other "
                            "master's) to this JSON file")
    bench.add_argument("--profile", action="store_true",
                       help="also profile one run of (a) and print where a step goes")
    bench.set_defaults(func=cmd_bench)


def cmd_build(args: argparse.Namespace) -> int:
    """`cosim build`: every FMU into --out, as `python build_fmu.py` does."""
    from cosim.build.everything import build_everything

    build_everything(args.out, args.fmi, not args.no_native)
    return 0


def add_build(sub) -> None:
    """`cosim build`'s options (those of `python build_fmu.py`)."""
    from cosim.build.everything import add_arguments

    build = add_command(sub, "build", help="build the eight FMUs (the native ones where a C "
                        "compiler is on PATH), as python build_fmu.py does")
    add_arguments(build)
    build.set_defaults(func=cmd_build)


def add_doctor(sub) -> None:
    """`cosim doctor`'s options."""
    doctor = add_command(sub, "doctor", help="what a non-Python host needs; do the FMUs load")
    doctor.add_argument("--build-dir", type=Path, default=DEFAULT_BUILD)
    doctor.set_defaults(func=cmd_doctor)

