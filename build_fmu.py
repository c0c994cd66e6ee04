"""Build FingerPlant.fmu, BacksteppingController.fmu (pythonfmu), FingerPlantNative.fmu and
BacksteppingControllerNative.fmu (C, with the system C compiler, linux64, and win64 DLLs
with mingw-w64 when it is installed; skipped with a note when there is no C compiler) into
build/."""

from __future__ import annotations

import argparse
import shutil
from pathlib import Path

from cosim.fmubuild import WIN64_CC, build_all, build_natives


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--out", type=Path, default=Path("build"), help="output directory")
    parser.add_argument("--no-native", action="store_true", help="skip the native FMUs")
    args = parser.parse_args(argv)
    for path in build_all(args.out):
        print(f"built {path}")
    if not args.no_native:
        if shutil.which("cc") or shutil.which("gcc"):
            for path in build_natives(args.out):
                print(f"built {path}")
            if shutil.which(WIN64_CC) is None:
                print(f"no {WIN64_CC} on PATH: the native FMUs carry linux64 binaries only")
        else:
            print("no C compiler on PATH: the native FMUs are not built")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
