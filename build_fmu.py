"""Build FingerPlant.fmu and BacksteppingController.fmu (default into build/)."""

from __future__ import annotations

import argparse
from pathlib import Path

from cosim.fmubuild import build_all


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--out", type=Path, default=Path("build"), help="output directory")
    args = parser.parse_args(argv)
    for path in build_all(args.out):
        print(f"built {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
