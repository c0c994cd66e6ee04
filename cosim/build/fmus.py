"""Getting the FMUs a run uses: the given ones, or the default ones built into a build
directory when missing or out of date (what `cosim.api` and `cosim.cli` both need)."""

from __future__ import annotations

from pathlib import Path

from cosim.master.errors import UserError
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
            _make_build_dir(Path(build_dir))
            print(f"building {path} ...")
            build_fmu(name, build_dir)
        out.append(path)
    return out[0], out[1]


def _make_build_dir(build_dir: Path) -> None:
    """The folder the default FMUs are built into; UserError naming it when it is a file or
    cannot be made."""
    if build_dir.exists() and not build_dir.is_dir():
        raise UserError(f"the build folder {build_dir} (--build-dir) is a file, not a folder")
    try:
        build_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"the build folder {build_dir} (--build-dir) cannot be made "
                        f"({exc.strerror})") from None
