"""Builds the native FMUs: the same interface as the Python FMUs, a C implementation, no
Python. FMI 2.0 (fmi2_glue.c) or FMI 3.0 (fmi3_glue.c, the twins' names end in 3) around
the same glue (glue.c), model and integrator (finger_model.c) and model files; config.h is
written from the contract (cheader.config_header). A linux64 binary, and a win64 DLL
cross-compiled with mingw-w64 when it is installed; the sources ship in sources/ (FMI 3.0:
with sources/buildDescription.xml), so a tool can rebuild them.
"""

from __future__ import annotations

import dataclasses
import hashlib
import shutil
import subprocess
import tempfile
import zipfile
from dataclasses import dataclass
from pathlib import Path

import fmu_src
from fmu_src import contract
from fmu_src.contract import Var
from fmu_src.slave_logic import stable_guid

from .cheader import config_header
from .description import build_description, check_fmi, fmi3_name, model_description

SOURCE_DIR = Path(fmu_src.__file__).parent
NATIVE_DIR = SOURCE_DIR / "native"
# what a native FMU's identity is also made of: this builder and the writers it calls
BUILDER_FILES = ("native.py", "description.py", "cheader.py")
FMI_HEADERS = ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h")
FMI3_HEADERS = ("fmi3Functions.h", "fmi3FunctionTypes.h", "fmi3PlatformTypes.h")
HEADERS = {"2": FMI_HEADERS, "3": FMI3_HEADERS}  # fmpy's FMI headers, by FMI version
# FMI 3.0 platform tuples of the binaries
PLATFORMS = {"linux64": "x86_64-linux", "win64": "x86_64-windows"}
BINARY_DIRS = {"2": {"linux64": "linux64", "win64": "win64"}, "3": PLATFORMS}
GENERATION_TOOLS = {"2": "fingerfmu build_fmu.py (native C)",
                    "3": "fingerfmu build_fmu.py (native C, FMI 3.0)"}
WIN64_CC = "x86_64-w64-mingw32-gcc"
# Warnings the sources are kept free of, under gcc, clang and x86_64-w64-mingw32-gcc
C_FLAGS = ("-std=c99", "-O2", "-ffp-contract=off", "-Wall", "-Wextra", "-pedantic")


@dataclass(frozen=True)
class NativeSpec:
    """What a native FMU is built from: its variables, the generic glue, the model and
    integrator, its own equations (model file) behind model.h, and their headers."""

    variables: tuple[Var, ...]
    description: str
    sources: tuple[str, ...]
    headers: tuple[str, ...]
    data_header: str  # the model file's header, which defines its ModelData
    model_exchange: bool = False  # offers Model Exchange beside co-simulation
    fmi: str = "2"  # the FMI version of its glue (sources: fmi2_glue.c or fmi3_glue.c)
    # offers partial derivatives: its data header defines MODEL_N_KNOWNS (model.h)
    partial_derivatives: bool = False


_COMMON_HEADERS = ("model.h", "glue.h", "visibility.h", "finger_model.h", "finger_parameters.h")
NATIVE_FMUS: dict[str, NativeSpec] = {
    "FingerPlantNative": NativeSpec(
        contract.PLANT_VARIABLES + contract.PLANT_DERIVATIVES,
        contract.PLANT_DESCRIPTION + " (native C implementation, no Python; co-simulation and "
        "Model Exchange)",
        ("fmi2_glue.c", "glue.c", "finger_model.c", "finger_plant.c"),
        (*_COMMON_HEADERS, "finger_plant.h"), "finger_plant.h", model_exchange=True,
        partial_derivatives=True),
    "BacksteppingControllerNative": NativeSpec(
        contract.CONTROLLER_VARIABLES,
        contract.CONTROLLER_DESCRIPTION + " (native C implementation, no Python)",
        ("fmi2_glue.c", "glue.c", "finger_model.c", "backstepping.c", "backstepping_controller.c"),
        (*_COMMON_HEADERS, "backstepping.h", "backstepping_controller.h"),
        "backstepping_controller.h"),
}
# The FMI call floor of a native pair for the benchmark: the glue with no equations
_TRIVIAL_HEADERS = ("model.h", "glue.h", "visibility.h", "trivial_model.h")
TRIVIAL_NATIVE: dict[str, NativeSpec] = {
    "TrivialPlantNative": NativeSpec(contract.PLANT_VARIABLES, "no equations (benchmark floor)",
                                     ("fmi2_glue.c", "glue.c", "trivial_model.c"),
                                     _TRIVIAL_HEADERS, "trivial_model.h"),
    "TrivialControllerNative": NativeSpec(contract.CONTROLLER_VARIABLES,
                                          "no equations (benchmark floor)",
                                          ("fmi2_glue.c", "glue.c", "trivial_model.c"),
                                          _TRIVIAL_HEADERS, "trivial_model.h"),
}


def fmi3_spec(spec: NativeSpec) -> NativeSpec:
    """The FMI 3.0 twin of a native FMU: the FMI 3.0 glue with the same model files and
    interfaces (the plant: co-simulation and Model Exchange)."""
    sources = tuple("fmi3_glue.c" if s == "fmi2_glue.c" else s for s in spec.sources)
    description = spec.description.replace("(native C", "(FMI 3.0, native C")
    return dataclasses.replace(spec, sources=sources, description=description, fmi="3")


NATIVE3_FMUS: dict[str, NativeSpec] = {fmi3_name(n): fmi3_spec(s) for n, s in NATIVE_FMUS.items()}
NATIVE_NAME = "FingerPlantNative"
NATIVE_CONTROLLER_NAME = "BacksteppingControllerNative"
NATIVE3_NAME = fmi3_name(NATIVE_NAME)
NATIVE3_CONTROLLER_NAME = fmi3_name(NATIVE_CONTROLLER_NAME)
NATIVE_SOURCES = NATIVE_FMUS[NATIVE_NAME].sources
NATIVE_HEADERS = NATIVE_FMUS[NATIVE_NAME].headers


def native_spec(name: str) -> NativeSpec:
    """The spec of the native FMU name (FMI 2.0 or 3.0); a ValueError for another name."""
    known = NATIVE_FMUS | NATIVE3_FMUS
    if name not in known:
        raise ValueError(f"name: {name!r} is no native FMU ({', '.join(known)}); give its spec")
    return known[name]


def native_digest(spec: NativeSpec) -> str:
    """Hash of what a native FMU is built from: its C sources, the contract, its FMI
    version and the builder."""
    h = hashlib.sha256()
    for name in spec.sources + spec.headers:
        h.update((NATIVE_DIR / name).read_bytes())
    for name in ("contract.py", "model.py"):
        h.update((SOURCE_DIR / name).read_bytes())
    for name in BUILDER_FILES:
        h.update((Path(__file__).parent / name).read_bytes())
    h.update(repr(spec.variables).encode())
    h.update(spec.fmi.encode())
    return h.hexdigest()[:16]


def compile_native(src: Path, out: Path, cc: str, target: str = "linux64",
                   sources: tuple[str, ...] = NATIVE_SOURCES) -> None:
    """Compile the sources in src into the shared library out (warnings are errors). The
    win64 DLL links libgcc statically, so that it needs only system DLLs. Only the FMI
    functions are exported: on Linux every other symbol is hidden (visibility.h, and
    -fvisibility=hidden here), and -Bsymbolic binds the library's own calls of its FMI
    functions to themselves, whatever the host process has loaded before it; a DLL
    exports only its dllexport functions."""
    extra = ["-shared"] + (["-fPIC", "-fvisibility=hidden", "-Wl,-Bsymbolic"] if target == "linux64"
                           else ["-static-libgcc"])
    libs = ["-lm"] if target == "linux64" else []
    proc = subprocess.run([cc, *extra, *C_FLAGS, "-Werror", f"-I{src}", "-o", str(out),
                           *[str(src / n) for n in sources], *libs], capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"{cc} failed to compile the native FMU:\n{proc.stderr}")


def stage_native_sources(dest: Path, variables: tuple[Var, ...], guid: str, data_header: str,
                         spec: NativeSpec | None = None, model_exchange: bool = False) -> None:
    """Copy the C sources of spec (the plant by default), fmpy's headers of its FMI version
    and the generated config.h into dest."""
    import fmpy

    spec = spec or NATIVE_FMUS[NATIVE_NAME]
    headers = Path(fmpy.__file__).parent / "c-code"
    for name in spec.sources + spec.headers:
        shutil.copy2(NATIVE_DIR / name, dest / name)
    (dest / "config.h").write_text(config_header(variables=variables, guid=guid,
                                                 data_header=data_header,
                                                 model_exchange=model_exchange))
    for h in HEADERS[check_fmi(spec.fmi)]:
        shutil.copy2(headers / h, dest / h)


def _compile_binaries(src: Path, tmp: Path, name: str, spec: NativeSpec, cc: str,
                      win64: bool) -> dict[str, Path]:
    """The shared libraries of one FMU, compiled from src into tmp, by their path in the FMU."""
    dirs = BINARY_DIRS[spec.fmi]
    libs = {f"binaries/{dirs['linux64']}/{name}.so": tmp / f"{name}.so"}
    compile_native(src, tmp / f"{name}.so", cc, "linux64", spec.sources)
    if win64:
        dll = libs[f"binaries/{dirs['win64']}/{name}.dll"] = tmp / f"{name}.dll"
        compile_native(src, dll, WIN64_CC, "win64", spec.sources)
    return libs


def build_native(out_dir: Path, cc: str | None = None, name: str = NATIVE_NAME,
                 win64: bool | None = None, spec: NativeSpec | None = None) -> Path:
    """Compile a native FMU (FMI 2.0 or 3.0, as its spec says; the FMI 2.0 plant by default)
    with the system C compiler against fmpy's FMI headers and pack it with its sources into
    out_dir: a linux64 binary, and a win64 DLL cross-compiled with mingw-w64 when it is
    installed (win64=None) or asked. spec: what to build it from, when name is not one of
    NATIVE_FMUS or NATIVE3_FMUS."""
    spec = spec or native_spec(name)
    fmi = check_fmi(spec.fmi)
    cc = cc or shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        raise FileNotFoundError(f"no C compiler (cc or gcc) on PATH for {name}")
    if win64 is None:
        win64 = shutil.which(WIN64_CC) is not None
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    guid = stable_guid(name, native_digest(spec))
    with tempfile.TemporaryDirectory(prefix="fingernative_") as tmp:
        tmp = Path(tmp)
        src = tmp / "sources"
        src.mkdir()
        stage_native_sources(src, spec.variables, guid, spec.data_header, spec,
                             spec.model_exchange)
        libs = _compile_binaries(src, tmp, name, spec, cc, win64)
        xml = model_description(name, spec.variables, spec.description, guid,
                                GENERATION_TOOLS[fmi], spec.sources, spec.model_exchange, fmi=fmi,
                                partial_derivatives=spec.partial_derivatives)
        target = out_dir / f"{name}.fmu"
        with zipfile.ZipFile(target, "w", zipfile.ZIP_DEFLATED) as z:
            z.writestr("modelDescription.xml", xml)
            for arcname, lib in libs.items():
                z.write(lib, arcname)
            for f in sorted(src.iterdir()):
                z.write(f, f"sources/{f.name}")
            if fmi == "3":
                z.writestr("sources/buildDescription.xml", build_description(name, spec.sources))
    return target


def build_native3(out_dir: Path, name: str = NATIVE3_NAME, cc: str | None = None,
                  win64: bool | None = None, spec: NativeSpec | None = None) -> Path:
    """build_native of an FMI 3.0 twin (the plant by default): binaries under
    binaries/x86_64-linux and binaries/x86_64-windows, sources/buildDescription.xml."""
    return build_native(out_dir, cc, name, win64, spec or native_spec(name))


def build_natives(out_dir: Path, cc: str | None = None) -> list[Path]:
    """Build every FMI 2.0 native FMU into out_dir."""
    return [build_native(out_dir, cc, name) for name in NATIVE_FMUS]


def build_natives3(out_dir: Path, cc: str | None = None) -> list[Path]:
    """Build every FMI 3.0 native FMU into out_dir."""
    return [build_native3(out_dir, name, cc) for name in NATIVE3_FMUS]
