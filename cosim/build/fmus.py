"""Getting the FMUs a run uses: the given ones, or the default ones built into a build
directory when missing or out of date (what `cosim.api` and `cosim.cli` both need)."""

from __future__ import annotations

from pathlib import Path

from cosim.master.slaves import read_description

from .description import fmi3_name
from .python_fmus import build_fmu, is_current


def ensure_fmus(plant: Path | None, controller: Path | None, build_dir: Path,
                fmi: str = "2") -> tuple[Path, Path]:
    """Given FMU paths, or the default ones in build_dir (FMI 2.0, or with fmi = "3" their
    FMI 3.0 twins), built first if missing or older than the model sources. A given path
    that does not exist or is not an FMU is refused (UserError naming it and its role)."""
    names = ("FingerPlant", "BacksteppingController")
    if fmi == "3":
        names = tuple(fmi3_name(n) for n in names)
    out = []
    for given, name, role in zip((plant, controller), names, ("plant", "controller")):
        if given is not None:
            read_description(given, role)  # words for a missing file or one not an FMU
            out.append(Path(given))
            continue
        path = build_dir / f"{name}.fmu"
        if not is_current(path, name):
            print(f"building {path} ...")
            build_fmu(name, build_dir)
        out.append(path)
    return out[0], out[1]
