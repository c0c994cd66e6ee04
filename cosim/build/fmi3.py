"""Builds the FMI 3.0 twins of every FMU, from the same interface description.

The FMI 3.0 twins carry the same variables (names, units with display units, bounds,
descriptions, causality, variability, initial), the same output and initial dependencies,
DefaultExperiment and log categories as the FMI 2.0 FMUs, written here by an FMI 3.0
writer from fmu_src.contract. The native plant offers Model Exchange beside co-
simulation, as its FMI 2.0 twin does (states, nominals, derivatives and their
dependencies). fmpy's own modelDescription template (fmpy/templates/modelDescription.xml)
writes Float64 variables only, without units, bounds, display units or dependencies, so it
cannot carry this contract.

- native: `fmi3_glue.c` in place of `fmi2_glue.c`, with the same model files, binaries
  under `binaries/x86_64-linux` and `binaries/x86_64-windows` and the sources listed in
  `sources/buildDescription.xml`.
- Python: pythonfmu3 slave classes (fmu_src/slaves3.py).

modelIdentifiers end in 3 (FingerPlant3, FingerPlantNative3, ...), so the FMI 2.0 and
FMI 3.0 FMUs can lie in one folder and be loaded into one process.
"""

from __future__ import annotations

import dataclasses
import hashlib
import shutil
import tempfile
import zipfile
from pathlib import Path
from xml.dom.minidom import parseString
from xml.etree.ElementTree import Element, SubElement, tostring

from fmu_src import contract
from fmu_src.contract import UNITS, Var
from fmu_src.slave_logic import stable_guid

from .fmi2 import (
    FMUS,
    LOG_CATEGORIES,
    NATIVE_DIR,
    NATIVE_FMUS,
    SOURCE_DIR,
    WIN64_CC,
    NativeSpec,
    _fmt,
    _replace_in_zip,
    compile_native,
    config_header,
    is_current,
    model_structure,
    native_digest,
)

TIME = "time"  # the independent variable, last: value reference len(variables) + 1
FMI3_TYPES = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean"}
FMI3_HEADERS = ("fmi3Functions.h", "fmi3FunctionTypes.h", "fmi3PlatformTypes.h")
LOG_CATEGORIES3 = {name: text.replace("fmi2", "fmi3") for name, text in LOG_CATEGORIES.items()}
# FMI 3.0 platform tuples of the binaries
PLATFORMS = {"linux64": "x86_64-linux", "win64": "x86_64-windows"}


def fmi3_name(fmi2_name: str) -> str:
    """The FMI 3.0 twin's name (and modelIdentifier) of an FMI 2.0 FMU."""
    return fmi2_name + "3"


def _fmt3(value: float | int | bool) -> str:
    """A value as xs:double/xs:int/xs:boolean writes it."""
    if isinstance(value, float) and value != value:
        return "NaN"
    if isinstance(value, float) and value in (float("inf"), float("-inf")):
        return "INF" if value > 0 else "-INF"
    return _fmt(value)


def model_description3(
    model_name: str, variables: tuple[Var, ...], description: str, token: str,
    generation_tool: str, native: bool, model_exchange: bool = False,
) -> bytes:
    """modelDescription.xml for one FMU of the contract (FMI 3.0 co-simulation, and Model
    Exchange beside it when model_exchange: the variables then include the derivatives).

    native: a C FMU (no execution tool); else a pythonfmu3 FMU. Both save, restore and
    serialize their FMU state.
    """
    root = Element("fmiModelDescription", {
        "fmiVersion": "3.0",
        "modelName": model_name,
        "instantiationToken": token,
        "description": description,
        "generationTool": generation_tool,
        "variableNamingConvention": "flat",
    })
    if model_exchange:
        SubElement(root, "ModelExchange", {
            "modelIdentifier": model_name,
            "needsExecutionTool": "false",
            "canBeInstantiatedOnlyOncePerProcess": "false",
            "canGetAndSetFMUState": "true",
            "canSerializeFMUState": "true",
            "needsCompletedIntegratorStep": "true",  # it warns of a slack tendon there
            "providesEvaluateDiscreteStates": "false",
        })
    SubElement(root, "CoSimulation", {
        "modelIdentifier": model_name,
        "needsExecutionTool": "false" if native else "true",
        "canBeInstantiatedOnlyOncePerProcess": "false",
        "canGetAndSetFMUState": "true",  # pythonfmu3 and the native glue (glue.c) alike
        "canSerializeFMUState": "true",
        "canHandleVariableCommunicationStepSize": "true",
        "hasEventMode": "false",
    })
    units = SubElement(root, "UnitDefinitions")
    for name in sorted({v.unit for v in variables if v.unit is not None} | {"s"}):
        exps, shown = UNITS[name]
        u = SubElement(units, "Unit", {"name": name})
        SubElement(u, "BaseUnit", {k: str(e) for k, e in exps.items()})
        for dname, factor in shown:
            SubElement(u, "DisplayUnit", {"name": dname, "factor": repr(factor)})
    cats = SubElement(root, "LogCategories")
    for name, text in LOG_CATEGORIES3.items():
        SubElement(cats, "Category", {"name": name, "description": text})
    start, stop, step = contract.DEFAULT_EXPERIMENT
    SubElement(root, "DefaultExperiment", {
        "startTime": repr(start), "stopTime": repr(stop), "stepSize": repr(step),
    })
    mv = SubElement(root, "ModelVariables")
    vr_of = {v.name: contract.value_reference(i) for i, v in enumerate(variables)}
    for v in variables:
        attrs = {
            "name": v.name,
            "valueReference": str(vr_of[v.name]),
            "description": v.full_description,
            "causality": v.causality,
            "variability": v.fmi_variability,
        }
        if v.causality == "parameter":
            attrs["initial"] = "exact"
        if v.unit is not None:
            attrs["unit"] = v.unit
            if v.display_unit is not None:
                attrs["displayUnit"] = v.display_unit
        if model_exchange and v.name in contract.STATE_NOMINALS:
            attrs["nominal"] = _fmt3(contract.STATE_NOMINALS[v.name])
        if v.derivative_of is not None:  # FMI 3.0: the state's value reference
            attrs["derivative"] = str(vr_of[v.derivative_of])
        if v.min is not None:
            attrs["min"] = _fmt3(v.min)
        if v.max is not None:
            attrs["max"] = _fmt3(v.max)
        if v.start is not None:
            attrs["start"] = _fmt3(v.start)
        SubElement(mv, FMI3_TYPES[v.type], attrs)
    # FMI 3.0 declares the independent variable: last, so that its value reference too is
    # its position (contract.value_reference)
    SubElement(mv, "Float64", {"name": TIME, "valueReference": str(contract.value_reference(len(variables))),
                               "description": "simulation time", "causality": "independent",
                               "variability": "continuous", "unit": "s"})
    ms = SubElement(root, "ModelStructure")
    outputs, derivatives, initial = model_structure(variables, model_exchange)
    for tag, unknowns in (("Output", outputs), ("ContinuousStateDerivative", derivatives),
                          ("InitialUnknown", initial)):
        for v, deps in unknowns:
            SubElement(ms, tag, {
                "valueReference": str(vr_of[v.name]),
                "dependencies": " ".join(str(k) for k in sorted(vr_of[d] for d in deps))})
    return parseString(tostring(root, "UTF-8")).toprettyxml(indent="  ", encoding="UTF-8")


def build_description(model_identifier: str, sources: tuple[str, ...]) -> bytes:
    """sources/buildDescription.xml: how a tool (fmpy compile) rebuilds the binary."""
    root = Element("fmiBuildDescription", {"fmiVersion": "3.0"})
    config = SubElement(root, "BuildConfiguration", {"modelIdentifier": model_identifier})
    files = SubElement(config, "SourceFileSet", {"language": "C99"})
    for name in sources:
        SubElement(files, "SourceFile", {"name": name})
    return parseString(tostring(root, "UTF-8")).toprettyxml(indent="  ", encoding="UTF-8")


# --- native twins: the FMI 3.0 glue with the same model files ------------------------------

def _fmi3_spec(spec: NativeSpec) -> NativeSpec:
    """The FMI 3.0 twin of a native FMU: the FMI 3.0 glue with the same model files and
    interfaces (the plant: co-simulation and Model Exchange)."""
    sources = tuple("fmi3_glue.c" if s == "fmi2_glue.c" else s for s in spec.sources)
    description = spec.description.replace("(native C", "(FMI 3.0, native C")
    return dataclasses.replace(spec, sources=sources, description=description)


NATIVE3_FMUS: dict[str, NativeSpec] = {fmi3_name(n): _fmi3_spec(s) for n, s in NATIVE_FMUS.items()}
NATIVE3_NAME = fmi3_name("FingerPlantNative")
NATIVE3_CONTROLLER_NAME = fmi3_name("BacksteppingControllerNative")


def native3_token(name: str, spec: NativeSpec) -> str:
    """The instantiation token: the FMI 2.0 GUID scheme, from the sources and this builder."""
    h = hashlib.sha256(native_digest(spec).encode())
    h.update(Path(__file__).read_bytes())
    return stable_guid(name, h.hexdigest()[:16])


def build_native3(out_dir: Path, name: str = NATIVE3_NAME, cc: str | None = None,
                  win64: bool | None = None, spec: NativeSpec | None = None) -> Path:
    """Compile an FMI 3.0 native FMU (warnings are errors) and pack it with its sources:
    x86_64-linux, and x86_64-windows when mingw-w64 is installed (win64=None) or asked."""
    import fmpy

    spec = spec or NATIVE3_FMUS[name]
    cc = cc or shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        raise FileNotFoundError(f"no C compiler (cc or gcc) on PATH for {name}")
    if win64 is None:
        win64 = shutil.which(WIN64_CC) is not None
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    token = native3_token(name, spec)
    headers = Path(fmpy.__file__).parent / "c-code"
    with tempfile.TemporaryDirectory(prefix="fingernative3_") as tmp:
        tmp = Path(tmp)
        src = tmp / "sources"
        src.mkdir()
        for f in spec.sources + spec.headers:
            shutil.copy2(NATIVE_DIR / f, src / f)
        (src / "config.h").write_text(config_header(spec.variables, token, spec.data_header,
                                                    spec.model_exchange))
        for h in FMI3_HEADERS:
            shutil.copy2(headers / h, src / h)
        libs = {f"binaries/{PLATFORMS['linux64']}/{name}.so": tmp / f"{name}.so"}
        compile_native(src, tmp / f"{name}.so", cc, "linux64", spec.sources)
        if win64:
            dll = libs[f"binaries/{PLATFORMS['win64']}/{name}.dll"] = tmp / f"{name}.dll"
            compile_native(src, dll, WIN64_CC, "win64", spec.sources)
        xml = model_description3(name, spec.variables, spec.description, token,
                                 "fingerfmu build_fmu.py (native C, FMI 3.0)", native=True,
                                 model_exchange=spec.model_exchange)
        target = out_dir / f"{name}.fmu"
        with zipfile.ZipFile(target, "w", zipfile.ZIP_DEFLATED) as z:
            z.writestr("modelDescription.xml", xml)
            for arcname, lib in libs.items():
                z.write(lib, arcname)
            for f in sorted(src.iterdir()):
                z.write(f, f"sources/{f.name}")
            z.writestr("sources/buildDescription.xml", build_description(name, spec.sources))
    return target


def build_natives3(out_dir: Path, cc: str | None = None) -> list[Path]:
    """Build every FMI 3.0 native FMU into out_dir."""
    return [build_native3(out_dir, name, cc) for name in NATIVE3_FMUS]


# --- pythonfmu3 twins: the same contract logic under the FMI 3.0 API ---------------------

SOURCE_FILES3 = ("__init__.py", "model.py", "contract.py", "slave_logic.py", "slaves3.py",
                 "pythonfmu_fixes.py", "pythonfmu3_fixes.py")
FMUS3 = {fmi3_name(name): spec for name, spec in FMUS.items()}

# The script pythonfmu3 loads. pythonfmu3 finds the slave class by a regular expression on
# this file ("class NAME(... Fmi3Slave ...):"), so the class is declared here, deriving
# from the twin. Unlike pythonfmu 0.7.0's, pythonfmu3 0.3.4's loader keeps its references
# to the module balanced (tests/test_fmi3.py creates instances again and again), so this
# entry point takes no extra reference.
ENTRY_POINT3 = '''"""FMU entry point: the {model} slave class (FMI 3.0)."""
from pythonfmu3 import Fmi3Slave

from {pkg}.slaves3 import {model} as _Twin


class {model}(_Twin, Fmi3Slave):
    """{model}, as fmu_src.slaves3 defines it."""


__all__ = ["{model}"]
'''


def source_digest3() -> str:
    """Short hash of what goes into a pythonfmu3 FMU (model sources, the builders, the
    pythonfmu3 version), part of the in-FMU package name and of the instantiation token."""
    from pythonfmu3 import __version__ as pythonfmu3_version

    h = hashlib.sha256()
    for name in SOURCE_FILES3:
        h.update((SOURCE_DIR / name).read_bytes())
    h.update(Path(__file__).read_bytes())
    h.update(pythonfmu3_version.encode())
    return h.hexdigest()[:10]


def build_fmu3(model_name: str, out_dir: Path) -> Path:
    """Build one pythonfmu3 FMU of the contract (FingerPlant3, BacksteppingController3)."""
    from pythonfmu3 import FmuBuilder
    from pythonfmu3 import __version__ as pythonfmu3_version

    variables, description = FMUS3[model_name]
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    digest = source_digest3()
    pkg = f"_{model_name.lower()}_{digest}"
    with tempfile.TemporaryDirectory(prefix="fingerfmu3_") as tmp:
        tmp = Path(tmp)
        pkg_dir = tmp / pkg
        pkg_dir.mkdir()
        for name in SOURCE_FILES3:
            shutil.copy2(SOURCE_DIR / name, pkg_dir / name)
        script = tmp / f"{pkg}_slave.py"
        script.write_text(ENTRY_POINT3.format(model=model_name, pkg=pkg))
        fmu = Path(FmuBuilder.build_FMU(script, dest=out_dir, project_files=[pkg_dir]))
    target = out_dir / f"{model_name}.fmu"
    if fmu != target:
        fmu.replace(target)
    xml = model_description3(model_name, variables, description, stable_guid(model_name, digest),
                             f"fingerfmu build_fmu.py (pythonfmu3 {pythonfmu3_version})",
                             native=False)
    _replace_in_zip(target, "modelDescription.xml", xml)
    return target


def is_current3(fmu: Path, model_name: str) -> bool:
    """True when the pythonfmu3 FMU at fmu holds the model sources as they are now."""
    return is_current(fmu, model_name, source_digest3())


def build_all3(out_dir: Path) -> list[Path]:
    """Build both pythonfmu3 FMUs into out_dir."""
    return [build_fmu3(name, out_dir) for name in FMUS3]
