"""Every FMU into one folder, as `python build_fmu.py` and `cosim build` do: the pythonfmu
and pythonfmu3 FMUs, and the native ones (FMI 2.0 and 3.0) when a C compiler is on PATH,
with win64 DLLs when mingw-w64 is too. Works from an installed package: the sources it
builds from (fmu_src, with its C files and headers) are package data."""

from __future__ import annotations

import argparse
import shutil
from collections.abc import Callable
from pathlib import Path

from .native import WIN64_CC, build_natives, build_natives3
from .python_fmus import build_all

VERSIONS = {"2": ("2",), "3": ("3",), "all": ("2", "3")}


def c_compiler() -> str | None:
    """The C compiler the native builds use (cc, else gcc), None when neither is on PATH."""
    return shutil.which("cc") or shutil.which("gcc")


def build_everything(out: Path, fmi: str = "all", native: bool = True,
                     say: Callable[[str], None] = print) -> list[Path]:
    """Build the FMUs of FMI version `fmi` ("2", "3" or "all") into out, the native ones
    too unless native is False; say() tells each FMU built and what was skipped."""
    if fmi not in VERSIONS:
        raise ValueError(f"fmi = {fmi!r} must be one of {', '.join(VERSIONS)}")
    built: list[Path] = []

    def told(paths: list[Path]) -> None:
        for path in paths:
            say(f"built {path}")
        built.extend(paths)

    for version in VERSIONS[fmi]:
        told(build_all(out, version))
    if native and c_compiler() is None:
        say("no C compiler (cc or gcc) on PATH: the native FMUs are not built")
    elif native:
        native_builds = {"2": build_natives, "3": build_natives3}
        for version in VERSIONS[fmi]:
            told(native_builds[version](out))
        if shutil.which(WIN64_CC) is None:
            say(f"no {WIN64_CC} on PATH: the native FMUs carry linux64 binaries only")
    return built


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of `python build_fmu.py` and `cosim build`: the folder and which FMUs."""
    parser.add_argument("--out", type=Path, default=Path("build"),
                        help="the folder the FMUs are written to (made if missing)")
    parser.add_argument("--no-native", action="store_true",
                        help="build only the Python FMUs, not the native (C) ones")
    parser.add_argument("--fmi", choices=tuple(VERSIONS), default="all",
                        help="FMI version of the FMUs to build: 2, 3 or all (both)")


def main(argv: list[str] | None = None, description: str | None = None) -> int:
    """`python build_fmu.py [--out DIR] [--no-native] [--fmi 2|3|all]`."""
    parser = argparse.ArgumentParser(description=description or __doc__)
    add_arguments(parser)
    args = parser.parse_args(argv)
    build_everything(args.out, args.fmi, not args.no_native)
    return 0
