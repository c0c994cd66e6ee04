"""Build every FMU into build/: FingerPlant.fmu, BacksteppingController.fmu (pythonfmu, FMI
2.0), FingerPlant3.fmu, BacksteppingController3.fmu (pythonfmu3, FMI 3.0), and the native
FingerPlantNative.fmu, BacksteppingControllerNative.fmu (FMI 2.0), FingerPlantNative3.fmu,
BacksteppingControllerNative3.fmu (FMI 3.0): C, with the system C compiler, linux64, and
win64 DLLs with mingw-w64 when it is installed; skipped with a note when there is no C
compiler."""

from __future__ import annotations

import argparse
import shutil
from pathlib import Path

from cosim.build.native import WIN64_CC, build_natives, build_natives3
from cosim.build.python_fmus import build_all


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--out", type=Path, default=Path("build"), help="output directory")
    parser.add_argument("--no-native", action="store_true", help="skip the native FMUs")
    parser.add_argument("--fmi", choices=("2", "3", "all"), default="all",
                        help="FMI version of the FMUs to build (default: both)")
    args = parser.parse_args(argv)
    versions = ("2", "3") if args.fmi == "all" else (args.fmi,)
    native_builds = {"2": build_natives, "3": build_natives3}
    for fmi in versions:
        for path in build_all(args.out, fmi):
            print(f"built {path}")
    if not args.no_native:
        if shutil.which("cc") or shutil.which("gcc"):
            for fmi in versions:
                for path in native_builds[fmi](args.out):
                    print(f"built {path}")
            if shutil.which(WIN64_CC) is None:
                print(f"no {WIN64_CC} on PATH: the native FMUs carry linux64 binaries only")
        else:
            print("no C compiler on PATH: the native FMUs are not built")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
