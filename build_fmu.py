"""Build FingerPlant.fmu, BacksteppingController.fmu (pythonfmu) and FingerPlantNative.fmu
(C, with the system C compiler; skipped with a note when there is none) into build/."""

from __future__ import annotations

import argparse
import shutil
from pathlib import Path

from cosim.fmubuild import build_all, build_native


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--out", type=Path, default=Path("build"), help="output directory")
    parser.add_argument("--no-native", action="store_true", help="skip FingerPlantNative.fmu")
    args = parser.parse_args(argv)
    for path in build_all(args.out):
        print(f"built {path}")
    if not args.no_native:
        if shutil.which("cc") or shutil.which("gcc"):
            print(f"built {build_native(args.out)}")
        else:
            print("no C compiler on PATH: FingerPlantNative.fmu not built")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
