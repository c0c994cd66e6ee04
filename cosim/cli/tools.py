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

    if args.repeats is None:
        args.repeats = 3 if args.peers else 5
    if args.repeats < 1:
        raise ValueError(f"--repeats = {args.repeats!r} must be >= 1")
    if not (args.stop_time >= 0.01 and math.isfinite(args.stop_time)):
        raise ValueError(f"--stop-time = {args.stop_time!r} must be at least one step "
                         "of 0.01 s")
    plant, controller = ensure_fmus(args.plant, args.controller, args.build_dir, args.fmi)
    sets = fmu_sets(args, plant, controller)
    if args.peers and args.set:
        raise ValueError("--set is not taken by --peers: every master runs the same "
                         "exported package, the cubic at the FMUs' defaults")
    native, native_controller = args.native, args.native_controller
    if shutil.which("cc") or shutil.which("gcc"):
        from cosim.build.native import NATIVE_CONTROLLER_NAME, build_native

        if native is None:
            native = build_native(args.build_dir)
        if native_controller is None:
            native_controller = build_native(args.build_dir, name=NATIVE_CONTROLLER_NAME)
    if args.peers:
        return _bench_peers(args, (plant, controller), (native, native_controller))
    report = run_bench(plant, controller, native, args.repeats, args.profile,
                       native_controller, extra_start_values=sets, stop_time=args.stop_time)
    print(report.text)
    if args.json is not None:
        args.json.write_text(json.dumps({"medians_us": report.medians,
                                         "peers_us": report.peers}, indent=1) + "\n")
    return 0


def _bench_peers(args: argparse.Namespace, python2: tuple[Path, Path],
                 native2: tuple[Path | None, Path | None]) -> int:
    """`cosim bench --peers`: the pythonfmu and native pairs in ours and the other masters."""
    import tempfile

    from fmpy import read_model_description

    from cosim.studies.bench_peers import STEP, compare, peers_table

    for fmu in python2:
        version = read_model_description(str(fmu)).fmiVersion
        if version != "2.0":
            raise ValueError(f"--peers: {fmu} is an FMI {version} FMU; its first pair is the "
                             "FMI 2.0 pythonfmu pair (--plant, --controller; not --fmi 3)")
    pairs: dict[str, tuple[Path, Path] | str] = {"pythonfmu pair (FMI 2.0)": python2}
    no_cc = "no native FMUs: no C compiler (cc or gcc) to build them"
    pairs["native pair (FMI 2.0)"] = native2 if None not in native2 else no_cc
    if shutil.which("cc") or shutil.which("gcc"):
        from cosim.build.native import NATIVE3_CONTROLLER_NAME, NATIVE3_NAME, build_native3

        pairs["native pair (FMI 3.0)"] = (build_native3(args.build_dir, NATIVE3_NAME),
                                          build_native3(args.build_dir, NATIVE3_CONTROLLER_NAME))
    else:
        pairs["native pair (FMI 3.0)"] = no_cc
    with tempfile.TemporaryDirectory(prefix="bench_peers_") as tmp:
        runs = compare(pairs, Path(tmp), args.repeats, args.stop_time)
    print("\n".join(peers_table(runs, args.repeats, round(args.stop_time / STEP))))
    if args.json is not None:
        args.json.write_text(json.dumps({"peers": [
            {"pair": r.label, "ours_us": r.ours_us, "note": r.note,
             "masters": {name: {"us": run.us, "theta1": run.theta1, "note": run.note,
                                "scheme": peer.scheme}
                         for name, (peer, run) in r.peers.items()},
             "ours_theta1": r.ours_theta1} for r in runs]}, indent=1) + "\n")
    return 0


def cmd_doctor(args: argparse.Namespace) -> int:
    """`cosim doctor`: host settings for this machine; checks that built FMUs load."""
    from cosim.doctor import report
    from cosim.master.compiled import loop_status

    text, ok = report(args.build_dir)
    print(text)
    print(loop_status())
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
    bench.add_argument("--repeats", type=int, default=None,
                       help="runs per case (default: 5; with --peers, 3)")
    bench.add_argument("--stop-time", type=float, default=10.0,
                       help="stop time of the cubic each case runs [s], at 0.01 s per step")
    bench.add_argument("--json", type=Path,
                       help="also write each case's median us per step (and each other "
                            "master's) to this JSON file")
    bench.add_argument("--profile", action="store_true",
                       help="also profile one run of (a) and print where a step goes")
    bench.add_argument("--peers", action="store_true",
                       help="instead of the cases: the pythonfmu pair and the native FMI 2.0 "
                            "and 3.0 pairs in our master and in every other master installed "
                            "(OMSimulator, ecos, libcosim), side by side: us per step, ours "
                            "against each, theta1 against ours")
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

