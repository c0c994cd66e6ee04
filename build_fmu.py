"""Build every FMU into build/: FingerPlant.fmu, BacksteppingController.fmu (pythonfmu, FMI
2.0), FingerPlant3.fmu, BacksteppingController3.fmu (pythonfmu3, FMI 3.0), and the native
FingerPlantNative.fmu, BacksteppingControllerNative.fmu (FMI 2.0), FingerPlantNative3.fmu,
BacksteppingControllerNative3.fmu (FMI 3.0): C, with the system C compiler, linux64, and
win64 DLLs with mingw-w64 when it is installed; skipped with a note when there is no C
compiler. The same as `cosim build` (cosim/build/everything.py)."""

from __future__ import annotations

from cosim.build.everything import main as build_main


def main(argv: list[str] | None = None) -> int:
    return build_main(argv, __doc__)


if __name__ == "__main__":
    raise SystemExit(main())
