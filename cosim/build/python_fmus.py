"""Builds the Python FMUs: FingerPlant and BacksteppingController with pythonfmu (FMI 2.0,
slave classes in fmu_src/slaves.py), their twins FingerPlant3 and BacksteppingController3
with pythonfmu3 (FMI 3.0, fmu_src/slaves3.py). The names of the twins end in 3, so the FMI
2.0 and FMI 3.0 FMUs can lie in one folder and be loaded into one process.

pythonfmu or pythonfmu3 packs the slave class; this module then replaces its
modelDescription.xml by one written from fmu_src.contract (cosim.build.description). Each
FMU carries its model code as a package whose name is unique to that FMU and that source
version, because all Python FMUs in one process share one interpreter and import by name;
the GUID (instantiation token) follows from that name.
"""

from __future__ import annotations

import hashlib
import importlib
import shutil
import tempfile
import zipfile
from dataclasses import dataclass
from pathlib import Path

import fmu_src
from fmu_src import contract
from fmu_src.contract import Var
from fmu_src.slave_logic import stable_guid

from .description import check_fmi, fmi3_name, model_description

SOURCE_DIR = Path(fmu_src.__file__).parent
# what a Python FMU's identity is also made of: this builder and the writers it calls
BUILDER_FILES = ("python_fmus.py", "description.py", "cheader.py")

FMUS: dict[str, tuple[tuple[Var, ...], str]] = {
    "FingerPlant": (contract.PLANT_VARIABLES, contract.PLANT_DESCRIPTION),
    "BacksteppingController": (contract.CONTROLLER_VARIABLES, contract.CONTROLLER_DESCRIPTION),
}
FMUS3 = {fmi3_name(name): spec for name, spec in FMUS.items()}

# The script pythonfmu loads. pythonfmu 0.7.0 evaluates this file again in the module's
# namespace at every fmi2Instantiate and then releases one reference to that namespace
# it never took; without the matching Py_IncRef below, the second instance in a process
# finds the namespace freed ("[ctor] findClass ... bad argument to internal function").
ENTRY_POINT = '''"""FMU entry point: the {model} slave class."""
import ctypes

from {pkg}.slaves import {model}

ctypes.pythonapi.Py_IncRef(ctypes.py_object(globals()))

__all__ = ["{model}"]
'''

# The script pythonfmu3 loads. pythonfmu3 finds the slave class by a regular expression on
# this file ("class NAME(... Fmi3Slave ...):"), so the class is declared here, deriving
# from the twin. Unlike pythonfmu 0.7.0's, pythonfmu3 0.3.4's loader keeps its references
# to the module balanced (tests/test_pythonfmu3_faults.py creates instances again and again), so this
# entry point takes no extra reference.
ENTRY_POINT3 = '''"""FMU entry point: the {model} slave class (FMI 3.0)."""
from pythonfmu3 import Fmi3Slave

from {pkg}.slaves3 import {model} as _Twin


class {model}(_Twin, Fmi3Slave):
    """{model}, as fmu_src.slaves3 defines it."""


__all__ = ["{model}"]
'''


@dataclass(frozen=True)
class PythonBuilder:
    """How the Python FMUs of one FMI version are built: the packer (pythonfmu or
    pythonfmu3, a module with FmuBuilder and __version__), the fmu_src files they carry,
    the entry point script and the FMUs by name."""

    fmi: str
    packer: str
    source_files: tuple[str, ...]
    entry_point: str
    fmus: dict[str, tuple[tuple[Var, ...], str]]

    def packer_version(self) -> str:
        return importlib.import_module(self.packer).__version__


BUILDERS = {
    "2": PythonBuilder("2", "pythonfmu", ("__init__.py", "model.py", "contract.py",
                                          "slave_logic.py", "slaves.py", "pythonfmu_fixes.py"),
                       ENTRY_POINT, FMUS),
    "3": PythonBuilder("3", "pythonfmu3", ("__init__.py", "model.py", "contract.py",
                                           "slave_logic.py", "slaves3.py", "pythonfmu_fixes.py",
                                           "pythonfmu3_fixes.py"),
                       ENTRY_POINT3, FMUS3),
}


def fmi_of(model_name: str) -> str:
    """The FMI version of the Python FMU model_name; a ValueError for another name."""
    for fmi, builder in BUILDERS.items():
        if model_name in builder.fmus:
            return fmi
    names = [n for b in BUILDERS.values() for n in b.fmus]
    raise ValueError(f"model_name: {model_name!r} is no Python FMU ({', '.join(names)})")


def source_digest(fmi: str = "2") -> str:
    """Short hash of what goes into a Python FMU of that FMI version (model sources, the
    builder, the packer's version), part of the in-FMU package name and of the GUID."""
    builder = BUILDERS[check_fmi(fmi)]
    h = hashlib.sha256()
    for name in builder.source_files:
        h.update((SOURCE_DIR / name).read_bytes())
    for name in BUILDER_FILES:
        h.update((Path(__file__).parent / name).read_bytes())
    h.update(builder.packer_version().encode())
    return h.hexdigest()[:10]


def replace_in_zip(fmu: Path, name: str, data: bytes) -> None:
    """Replace (or add) the member name of the zip file fmu by data."""
    tmp = fmu.with_suffix(".tmp")
    with zipfile.ZipFile(fmu) as src, zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as dst:
        for item in src.infolist():
            if item.filename != name:
                dst.writestr(item, src.read(item.filename))
        dst.writestr(name, data)
    tmp.replace(fmu)


def build_fmu(model_name: str, out_dir: Path) -> Path:
    """Build one Python FMU of the contract into out_dir and return its path: with pythonfmu
    for a name of FMUS, with pythonfmu3 for one of FMUS3."""
    builder = BUILDERS[fmi_of(model_name)]
    FmuBuilder = importlib.import_module(builder.packer).FmuBuilder
    variables, description = builder.fmus[model_name]
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    digest = source_digest(builder.fmi)
    pkg = f"_{model_name.lower()}_{digest}"
    with tempfile.TemporaryDirectory(prefix="fingerfmu_") as tmp:
        tmp = Path(tmp)
        pkg_dir = tmp / pkg
        pkg_dir.mkdir()
        for name in builder.source_files:
            shutil.copy2(SOURCE_DIR / name, pkg_dir / name)
        script = tmp / f"{pkg}_slave.py"
        script.write_text(builder.entry_point.format(model=model_name, pkg=pkg))
        fmu = Path(FmuBuilder.build_FMU(script, dest=out_dir, project_files=[pkg_dir]))
    target = out_dir / f"{model_name}.fmu"
    if fmu != target:
        fmu.replace(target)
    xml = model_description(
        model_name, variables, description, stable_guid(model_name, digest),
        f"fingerfmu build_fmu.py ({builder.packer} {builder.packer_version()})",
        fmi=builder.fmi, native=False)
    replace_in_zip(target, "modelDescription.xml", xml)
    return target


build_fmu3 = build_fmu  # the FMI 3.0 twins (names of FMUS3) are built by the same function


def is_current(fmu: Path, model_name: str, digest: str | None = None) -> bool:
    """True when the Python FMU at fmu holds the model sources as they are now (digest:
    of the sources it is built from, source_digest of its FMI version by default)."""
    prefix = f"resources/_{model_name.lower()}_{digest or source_digest(fmi_of(model_name))}/"
    try:
        with zipfile.ZipFile(fmu) as z:
            return any(n.startswith(prefix) for n in z.namelist())
    except (OSError, zipfile.BadZipFile):
        return False


def build_all(out_dir: Path, fmi: str = "2") -> list[Path]:
    """Build both Python FMUs of that FMI version into out_dir."""
    return [build_fmu(name, out_dir) for name in BUILDERS[check_fmi(fmi)].fmus]


def build_all3(out_dir: Path) -> list[Path]:
    """Build both pythonfmu3 FMUs into out_dir."""
    return build_all(out_dir, "3")
