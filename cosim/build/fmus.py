"""Getting the FMUs a run uses: the given ones, or the default ones built into a build
directory when missing or out of date (what `cosim.api` and `cosim.cli` both need)."""

from __future__ import annotations

from pathlib import Path

from .fmi2 import build_fmu, is_current
from .fmi3 import build_fmu3, fmi3_name, is_current3


def ensure_fmus(plant: Path | None, controller: Path | None, build_dir: Path,
                fmi: str = "2") -> tuple[Path, Path]:
    """Given FMU paths, or the default ones in build_dir (FMI 2.0, or with fmi = "3" their
    FMI 3.0 twins), built first if missing or older than the model sources."""
    names = ("FingerPlant", "BacksteppingController")
    build, current = build_fmu, is_current
    if fmi == "3":
        build, current = build_fmu3, is_current3
        names = tuple(fmi3_name(n) for n in names)
    out = []
    for given, name in zip((plant, controller), names):
        if given is not None:
            if not Path(given).is_file():
                raise FileNotFoundError(f"FMU not found: {given}")
            out.append(Path(given))
            continue
        path = build_dir / f"{name}.fmu"
        if not current(path, name):
            print(f"building {path} ...")
            build(name, build_dir)
        out.append(path)
    return out[0], out[1]
