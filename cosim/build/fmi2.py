"""Builds the FingerPlant and BacksteppingController FMUs with pythonfmu.

pythonfmu packs the slave class; this module then replaces its modelDescription.xml by
one written from fmu_src.contract (units, descriptions, variability, real output and
initial dependencies, DefaultExperiment), which validates with fmpy. Each FMU carries
its model code as a package whose name is unique to that FMU and that source version,
because all pythonfmu FMUs in one process share one interpreter and import by name.
"""

from __future__ import annotations

import hashlib
import shutil
import subprocess
import tempfile
import zipfile
from dataclasses import dataclass
from pathlib import Path
from xml.dom.minidom import parseString
from xml.etree.ElementTree import Element, SubElement, tostring

import fmu_src
from fmu_src import contract
from fmu_src.contract import UNITS, Var
from fmu_src.slave_logic import stable_guid

from .cheader import LOG_CATEGORIES, config_header

SOURCE_DIR = Path(fmu_src.__file__).parent
SOURCE_FILES = ("__init__.py", "model.py", "contract.py", "slave_logic.py", "slaves.py",
                "pythonfmu_fixes.py")

FMUS = {
    "FingerPlant": (contract.PLANT_VARIABLES, contract.PLANT_DESCRIPTION),
    "BacksteppingController": (contract.CONTROLLER_VARIABLES, contract.CONTROLLER_DESCRIPTION),
}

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

def source_digest() -> str:
    """Short hash of what goes into an FMU (model sources, this builder, the pythonfmu
    version), part of the in-FMU package name."""
    from pythonfmu import __version__ as pythonfmu_version

    h = hashlib.sha256()
    for name in SOURCE_FILES:
        h.update((SOURCE_DIR / name).read_bytes())
    h.update(Path(__file__).read_bytes())
    h.update((Path(__file__).parent / "cheader.py").read_bytes())
    h.update(pythonfmu_version.encode())
    return h.hexdigest()[:10]


def _fmt(value: float | int | bool) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    return str(value)


Unknowns = list[tuple[Var, tuple[str, ...]]]


def model_structure(variables: tuple[Var, ...], model_exchange: bool
                    ) -> tuple[Unknowns, Unknowns, Unknowns]:
    """The ModelStructure of an FMU of the contract, by variable name, for the FMI 2.0 and
    FMI 3.0 writers alike: its outputs, state derivatives and initial unknowns, each with
    what it depends on. At an instant, an output depends on the inputs in its `depends`
    (with Model Exchange, also on the continuous states it is made from), a derivative on
    its `depends` (states and inputs). At initialization a state is known from parameters
    only, an output or derivative also from the inputs it depends on."""
    outs = [v for v in variables if v.causality == "output"]
    ders = [v for v in variables if v.derivative_of is not None]
    states = {v.derivative_of for v in ders}
    order = {v.name: k for k, v in enumerate(variables)}

    def sort(names) -> tuple[str, ...]:
        return tuple(sorted(set(names), key=order.__getitem__))

    outputs = [(v, sort((*v.depends, *(contract.OUTPUT_STATE_DEPENDS.get(v.name, ())
                                       if model_exchange else ())))) for v in outs]
    derivatives = [(v, sort(v.depends)) for v in ders]
    initial = []
    for v in sorted(outs + ders, key=lambda v: order[v.name]):
        deps = set(v.init_depends)
        if v.name not in states:
            deps |= {d for d in v.depends if d not in states}
        initial.append((v, sort(deps)))
    return outputs, derivatives, initial


def model_description(
    model_name: str, variables: tuple[Var, ...], description: str, guid: str,
    generation_tool: str, source_files: tuple[str, ...] = (), model_exchange: bool = False,
) -> bytes:
    """modelDescription.xml for one FMU of the contract (FMI 2.0 co-simulation, and Model
    Exchange beside it when model_exchange: the variables then include the derivatives).

    source_files: C sources shipped in sources/ (a native FMU that needs no tool).
    """
    # no generationDateAndTime: two builds of the same sources give the same file
    root = Element("fmiModelDescription", {
        "fmiVersion": "2.0",
        "modelName": model_name,
        "guid": guid,
        "description": description,
        "generationTool": generation_tool,
        "variableNamingConvention": "flat",
        "numberOfEventIndicators": "0",
    })
    if model_exchange:
        me = SubElement(root, "ModelExchange", {
            "modelIdentifier": model_name,
            "needsExecutionTool": "false",
            "completedIntegratorStepNotNeeded": "false",  # it warns of a slack tendon there
            "canBeInstantiatedOnlyOncePerProcess": "false",
            "canNotUseMemoryManagementFunctions": "true",
            "canGetAndSetFMUstate": "true",
            "canSerializeFMUstate": "true",
        })
        files = SubElement(me, "SourceFiles")
        for name in source_files:
            SubElement(files, "File", {"name": name})
    cs = SubElement(root, "CoSimulation", {
        "modelIdentifier": model_name,
        "needsExecutionTool": "false" if source_files else "true",
        "canHandleVariableCommunicationStepSize": "true",
        "canInterpolateInputs": "false",
        "canBeInstantiatedOnlyOncePerProcess": "false",
        "canNotUseMemoryManagementFunctions": "true",
        # the pythonfmu slaves and the native glue (glue.c) save and restore all they depend on
        "canGetAndSetFMUstate": "true",
        "canSerializeFMUstate": "true",
    })
    if source_files:
        files = SubElement(cs, "SourceFiles")
        for name in source_files:
            SubElement(files, "File", {"name": name})
    units = SubElement(root, "UnitDefinitions")
    used = sorted({v.unit for v in variables if v.unit is not None})
    for name in used:
        exps, shown = UNITS[name]
        u = SubElement(units, "Unit", {"name": name})
        SubElement(u, "BaseUnit", {k: str(e) for k, e in exps.items()})
        for dname, factor in shown:
            SubElement(u, "DisplayUnit", {"name": dname, "factor": repr(factor)})
    cats = SubElement(root, "LogCategories")
    for name, text in LOG_CATEGORIES.items():
        SubElement(cats, "Category", {"name": name, "description": text})
    start, stop, step = contract.DEFAULT_EXPERIMENT
    SubElement(root, "DefaultExperiment", {
        "startTime": repr(start), "stopTime": repr(stop), "stepSize": repr(step),
    })
    mv = SubElement(root, "ModelVariables")
    index = {v.name: i + 1 for i, v in enumerate(variables)}
    for i, v in enumerate(variables):
        attrs = {
            "name": v.name,
            "valueReference": str(contract.value_reference(i)),
            "description": v.full_description,
            "causality": v.causality,
            "variability": v.fmi_variability,
        }
        if v.causality == "parameter":
            attrs["initial"] = "exact"
        sv = SubElement(mv, "ScalarVariable", attrs)
        tattrs = {}
        if v.unit is not None:
            tattrs["unit"] = v.unit
            if v.display_unit is not None:
                tattrs["displayUnit"] = v.display_unit
        if v.derivative_of is not None:
            tattrs["derivative"] = str(index[v.derivative_of])
        if model_exchange and v.name in contract.STATE_NOMINALS:
            tattrs["nominal"] = _fmt(contract.STATE_NOMINALS[v.name])
        if v.min is not None:
            tattrs["min"] = _fmt(v.min)
        if v.max is not None:
            tattrs["max"] = _fmt(v.max)
        if v.start is not None:
            tattrs["start"] = _fmt(v.start)
        SubElement(sv, v.type, tattrs)
    ms = SubElement(root, "ModelStructure")
    outputs, derivatives, initial = model_structure(variables, model_exchange)
    for tag, unknowns in (("Outputs", outputs), ("Derivatives", derivatives),
                          ("InitialUnknowns", initial)):
        if unknowns:
            element = SubElement(ms, tag)
            for v, deps in unknowns:
                SubElement(element, "Unknown", {
                    "index": str(index[v.name]),
                    "dependencies": " ".join(str(k) for k in sorted(index[d] for d in deps))})
    return parseString(tostring(root, "UTF-8")).toprettyxml(indent="  ", encoding="UTF-8")


def _replace_in_zip(fmu: Path, name: str, data: bytes) -> None:
    tmp = fmu.with_suffix(".tmp")
    with zipfile.ZipFile(fmu) as src, zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as dst:
        for item in src.infolist():
            if item.filename != name:
                dst.writestr(item, src.read(item.filename))
        dst.writestr(name, data)
    tmp.replace(fmu)


def build_fmu(model_name: str, out_dir: Path) -> Path:
    """Build one FMU of the contract into out_dir and return its path."""
    from pythonfmu import FmuBuilder
    from pythonfmu import __version__ as pythonfmu_version

    variables, description = FMUS[model_name]
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    pkg = f"_{model_name.lower()}_{source_digest()}"
    with tempfile.TemporaryDirectory(prefix="fingerfmu_") as tmp:
        tmp = Path(tmp)
        pkg_dir = tmp / pkg
        pkg_dir.mkdir()
        for name in SOURCE_FILES:
            shutil.copy2(SOURCE_DIR / name, pkg_dir / name)
        script = tmp / f"{pkg}_slave.py"
        script.write_text(ENTRY_POINT.format(model=model_name, pkg=pkg))
        fmu = Path(FmuBuilder.build_FMU(script, dest=out_dir, project_files=[pkg_dir]))
    target = out_dir / f"{model_name}.fmu"
    if fmu != target:
        fmu.replace(target)
    xml = model_description(
        model_name, variables, description, stable_guid(model_name, source_digest()),
        f"fingerfmu build_fmu.py (pythonfmu {pythonfmu_version})",
    )
    _replace_in_zip(target, "modelDescription.xml", xml)
    return target


def is_current(fmu: Path, model_name: str, digest: str | None = None) -> bool:
    """True when the pythonfmu FMU at fmu holds the model sources as they are now (digest:
    of the sources it is built from, source_digest() by default)."""
    prefix = f"resources/_{model_name.lower()}_{digest or source_digest()}/"
    try:
        with zipfile.ZipFile(fmu) as z:
            return any(n.startswith(prefix) for n in z.namelist())
    except (OSError, zipfile.BadZipFile):
        return False


def build_all(out_dir: Path) -> list[Path]:
    """Build both pythonfmu FMUs into out_dir."""
    return [build_fmu(name, out_dir) for name in FMUS]


# --- the native plant: the same interface, a C implementation, no Python -----------------

NATIVE_DIR = SOURCE_DIR / "native"
FMI_HEADERS = ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h")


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


_COMMON_HEADERS = ("model.h", "glue.h", "visibility.h", "finger_model.h", "finger_parameters.h")
NATIVE_FMUS: dict[str, NativeSpec] = {
    "FingerPlantNative": NativeSpec(
        contract.PLANT_VARIABLES + contract.PLANT_DERIVATIVES,
        contract.PLANT_DESCRIPTION + " (native C implementation, no Python; co-simulation and "
        "Model Exchange)",
        ("fmi2_glue.c", "glue.c", "finger_model.c", "finger_plant.c"),
        (*_COMMON_HEADERS, "finger_plant.h"), "finger_plant.h", model_exchange=True),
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
NATIVE_NAME = "FingerPlantNative"
NATIVE_CONTROLLER_NAME = "BacksteppingControllerNative"
NATIVE_SOURCES = NATIVE_FMUS[NATIVE_NAME].sources
NATIVE_HEADERS = NATIVE_FMUS[NATIVE_NAME].headers
WIN64_CC = "x86_64-w64-mingw32-gcc"
# Warnings the sources are kept free of, under gcc, clang and x86_64-w64-mingw32-gcc
C_FLAGS = ("-std=c99", "-O2", "-ffp-contract=off", "-Wall", "-Wextra", "-pedantic")


def native_digest(spec: NativeSpec) -> str:
    """Hash of what a native FMU is built from: its C sources, the contract, this builder."""
    h = hashlib.sha256()
    for name in spec.sources + spec.headers:
        h.update((NATIVE_DIR / name).read_bytes())
    for name in ("contract.py", "model.py"):
        h.update((SOURCE_DIR / name).read_bytes())
    h.update(Path(__file__).read_bytes())
    h.update((Path(__file__).parent / "cheader.py").read_bytes())
    h.update(repr(spec.variables).encode())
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
    """Copy the C sources, the FMI headers and the generated config.h into dest."""
    import fmpy

    spec = spec or NATIVE_FMUS[NATIVE_NAME]
    headers = Path(fmpy.__file__).parent / "c-code"
    for name in spec.sources + spec.headers:
        shutil.copy2(NATIVE_DIR / name, dest / name)
    (dest / "config.h").write_text(config_header(variables, guid, data_header, model_exchange))
    for h in FMI_HEADERS:
        shutil.copy2(headers / h, dest / h)


def build_native(out_dir: Path, cc: str | None = None, name: str = NATIVE_NAME,
                 win64: bool | None = None, spec: NativeSpec | None = None) -> Path:
    """Compile a native FMU (the plant by default) with the system C compiler against
    fmpy's FMI headers and pack it with its sources into out_dir: a linux64 binary, and a
    win64 DLL cross-compiled with mingw-w64 when it is installed (win64=None) or asked.
    spec: what to build it from, when name is not one of NATIVE_FMUS."""
    spec = spec or NATIVE_FMUS[name]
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
        libs = {f"binaries/linux64/{name}.so": tmp / f"{name}.so"}
        compile_native(src, libs[f"binaries/linux64/{name}.so"], cc, "linux64", spec.sources)
        if win64:
            dll = libs[f"binaries/win64/{name}.dll"] = tmp / f"{name}.dll"
            compile_native(src, dll, WIN64_CC, "win64", spec.sources)
        xml = model_description(name, spec.variables, spec.description, guid,
                                "fingerfmu build_fmu.py (native C)", spec.sources,
                                spec.model_exchange)
        target = out_dir / f"{name}.fmu"
        with zipfile.ZipFile(target, "w", zipfile.ZIP_DEFLATED) as z:
            z.writestr("modelDescription.xml", xml)
            for arcname, lib in libs.items():
                z.write(lib, arcname)
            for f in sorted(src.iterdir()):
                z.write(f, f"sources/{f.name}")
    return target


def build_natives(out_dir: Path, cc: str | None = None) -> list[Path]:
    """Build every native FMU into out_dir."""
    return [build_native(out_dir, cc, name) for name in NATIVE_FMUS]
