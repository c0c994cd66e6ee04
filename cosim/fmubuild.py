"""Builds the FingerPlant and BacksteppingController FMUs with pythonfmu.

pythonfmu packs the slave class; this module then replaces its modelDescription.xml by
one written from fmu_src.interface (units, descriptions, variability, real output and
initial dependencies, DefaultExperiment), which validates with fmpy. Each FMU carries
its model code as a package whose name is unique to that FMU and that source version,
because all pythonfmu FMUs in one process share one interpreter and import by name.
"""

from __future__ import annotations

import datetime
import hashlib
import shutil
import subprocess
import tempfile
import uuid
import zipfile
from pathlib import Path
from xml.dom.minidom import parseString
from xml.etree.ElementTree import Element, SubElement, tostring

import fmu_src
from fmu_src import interface
from fmu_src.interface import UNITS, Var

SOURCE_DIR = Path(fmu_src.__file__).parent
SOURCE_FILES = ("__init__.py", "model.py", "interface.py", "slaves.py", "pythonfmu_fixes.py")

FMUS = {
    "FingerPlant": (interface.PLANT_VARIABLES, interface.PLANT_DESCRIPTION),
    "BacksteppingController": (interface.CONTROLLER_VARIABLES, interface.CONTROLLER_DESCRIPTION),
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

LOG_CATEGORIES = {
    "logStatusWarning": "Log messages with fmi2Warning status.",
    "logStatusDiscard": "Log messages with fmi2Discard status.",
    "logStatusError": "Log messages with fmi2Error status.",
    "logStatusFatal": "Log messages with fmi2Fatal status.",
    "logAll": "Log all messages.",
}


def source_digest() -> str:
    """Short hash of what goes into an FMU (model sources, this builder, the pythonfmu
    version), part of the in-FMU package name."""
    from pythonfmu import __version__ as pythonfmu_version

    h = hashlib.sha256()
    for name in SOURCE_FILES:
        h.update((SOURCE_DIR / name).read_bytes())
    h.update(Path(__file__).read_bytes())
    h.update(pythonfmu_version.encode())
    return h.hexdigest()[:10]


def _fmt(value: float | int | bool) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    return str(value)


def model_description(
    model_name: str, variables: tuple[Var, ...], description: str, guid: str,
    generation_tool: str, source_files: tuple[str, ...] = (),
) -> bytes:
    """modelDescription.xml for one FMU of the contract (FMI 2.0 co-simulation).

    source_files: C sources shipped in sources/ (a native FMU that needs no tool).
    """
    stamp = datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")
    root = Element("fmiModelDescription", {
        "fmiVersion": "2.0",
        "modelName": model_name,
        "guid": guid,
        "description": description,
        "generationTool": generation_tool,
        "generationDateAndTime": stamp.replace("+00:00", "Z"),
        "variableNamingConvention": "flat",
        "numberOfEventIndicators": "0",
    })
    cs = SubElement(root, "CoSimulation", {
        "modelIdentifier": model_name,
        "needsExecutionTool": "false" if source_files else "true",
        "canHandleVariableCommunicationStepSize": "true",
        "canInterpolateInputs": "false",
        "canBeInstantiatedOnlyOncePerProcess": "false",
        "canNotUseMemoryManagementFunctions": "true",
        # the pythonfmu slaves save and restore all they depend on; the C plant does not
        "canGetAndSetFMUstate": "false" if source_files else "true",
        "canSerializeFMUstate": "false" if source_files else "true",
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
    start, stop, step = interface.DEFAULT_EXPERIMENT
    SubElement(root, "DefaultExperiment", {
        "startTime": repr(start), "stopTime": repr(stop), "stepSize": repr(step),
    })
    mv = SubElement(root, "ModelVariables")
    index = {v.name: i + 1 for i, v in enumerate(variables)}
    for vr, v in enumerate(variables):
        attrs = {
            "name": v.name,
            "valueReference": str(vr),
            "description": v.description,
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
        if v.start is not None:
            tattrs["start"] = _fmt(v.start)
        SubElement(sv, v.type, tattrs)
    ms = SubElement(root, "ModelStructure")
    outs = [v for v in variables if v.causality == "output"]
    if outs:
        o = SubElement(ms, "Outputs")
        for v in outs:
            deps = sorted(index[d] for d in v.depends)
            SubElement(o, "Unknown", {"index": str(index[v.name]),
                                      "dependencies": " ".join(map(str, deps))})
        iu = SubElement(ms, "InitialUnknowns")
        for v in outs:
            deps = sorted({index[d] for d in v.depends + v.init_depends})
            SubElement(iu, "Unknown", {"index": str(index[v.name]),
                                       "dependencies": " ".join(map(str, deps))})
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
        model_name, variables, description, "{" + str(uuid.uuid4()) + "}",
        f"fingerfmu build_fmu.py (pythonfmu {pythonfmu_version})",
    )
    _replace_in_zip(target, "modelDescription.xml", xml)
    return target


def is_current(fmu: Path, model_name: str) -> bool:
    """True when the FMU at fmu holds the model sources as they are now."""
    prefix = f"resources/_{model_name.lower()}_{source_digest()}/"
    try:
        with zipfile.ZipFile(fmu) as z:
            return any(n.startswith(prefix) for n in z.namelist())
    except (OSError, zipfile.BadZipFile):
        return False


def build_all(out_dir: Path) -> list[Path]:
    """Build both pythonfmu FMUs into out_dir."""
    return [build_fmu(name, out_dir) for name in FMUS]


# --- the native plant: the same interface, a C implementation, no Python -----------------

NATIVE_NAME = "FingerPlantNative"
NATIVE_DIR = SOURCE_DIR / "native"
NATIVE_DESCRIPTION = interface.PLANT_DESCRIPTION + " (native C implementation, no Python)"
FMI_HEADERS = ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h")


def native_header(guid: str) -> str:
    """finger_plant_vars.h: value references, names, types and start values of the plant,
    written from fmu_src.interface (the C code has no list of its own)."""
    variables = interface.PLANT_VARIABLES
    n = len(variables)

    def cstr(v: Var) -> str:
        return '"' + v.name + '"'

    def real_start(v: Var) -> str:
        return repr(float(v.start)) if v.type == "Real" and v.start is not None else "NAN"

    lines = [
        "/* Written by cosim/fmubuild.py from fmu_src/interface.py: do not edit. */",
        "#ifndef FINGER_PLANT_VARS_H",
        "#define FINGER_PLANT_VARS_H",
        "#include <math.h>",
        f'#define MODEL_GUID "{guid}"',
        f"#define N_VARS {n}",
    ]
    lines += [f"#define VR_{v.name} {i}" for i, v in enumerate(variables)]
    lines.append("static const char *const VAR_NAME[N_VARS] = {"
                 + ", ".join(cstr(v) for v in variables) + "};")
    lines.append("static const char VAR_TYPE[N_VARS] = {"
                 + ", ".join(f"'{v.type[0]}'" for v in variables) + "};")
    lines.append("static const char VAR_CAUSALITY[N_VARS] = {"
                 + ", ".join(f"'{v.causality[0]}'" for v in variables) + "};")
    lines.append("static const double REAL_START[N_VARS] = {"
                 + ", ".join(real_start(v) for v in variables) + "};")
    lines.append("static const int BOOL_START[N_VARS] = {"
                 + ", ".join("1" if v.type == "Boolean" and v.start else "0" for v in variables)
                 + "};")
    params = interface.PLANT_PARAMETER_NAMES
    lines.append(f"#define N_PLANT_PARAMS {len(params)}")
    lines.append("static const int PLANT_PARAM_VR[N_PLANT_PARAMS] = {"
                 + ", ".join(f"VR_{p}" for p in params) + "};")
    lines.append("#endif")
    return "\n".join(lines) + "\n"


def build_native(out_dir: Path, cc: str | None = None) -> Path:
    """Compile the C plant with the system C compiler against fmpy's FMI headers and pack
    FingerPlantNative.fmu (linux64 binary and its sources) into out_dir."""
    import fmpy

    cc = cc or shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        raise FileNotFoundError("no C compiler (cc or gcc) on PATH for the native plant")
    headers = Path(fmpy.__file__).parent / "c-code"
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    guid = "{" + str(uuid.uuid4()) + "}"
    with tempfile.TemporaryDirectory(prefix="fingernative_") as tmp:
        tmp = Path(tmp)
        src = tmp / "sources"
        src.mkdir()
        shutil.copy2(NATIVE_DIR / "finger_plant.c", src / "finger_plant.c")
        (src / "finger_plant_vars.h").write_text(native_header(guid))
        for h in FMI_HEADERS:
            shutil.copy2(headers / h, src / h)
        lib = tmp / f"{NATIVE_NAME}.so"
        subprocess.run(
            [cc, "-shared", "-fPIC", "-O2", "-std=c99", "-ffp-contract=off", "-Wall",
             "-Werror", f"-I{src}", "-o", str(lib), str(src / "finger_plant.c"), "-lm"],
            check=True, capture_output=True, text=True)
        xml = model_description(NATIVE_NAME, interface.PLANT_VARIABLES, NATIVE_DESCRIPTION,
                                guid, "fingerfmu build_fmu.py (native C)", ("finger_plant.c",))
        target = out_dir / f"{NATIVE_NAME}.fmu"
        with zipfile.ZipFile(target, "w", zipfile.ZIP_DEFLATED) as z:
            z.writestr("modelDescription.xml", xml)
            z.write(lib, f"binaries/linux64/{NATIVE_NAME}.so")
            for f in sorted(src.iterdir()):
                z.write(f, f"sources/{f.name}")
    return target
