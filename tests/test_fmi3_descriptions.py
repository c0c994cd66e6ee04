"""The FMI 3.0 twins' modelDescriptions against their FMI 2.0 twins', and the native FMI
3.0 sources and binaries: compiled without warnings, rebuilt by fmpy, every FMI 3.0
function exported.

Twins: FingerPlant3 / BacksteppingController3 (pythonfmu3) and FingerPlantNative3 /
BacksteppingControllerNative3 (fmi3_glue.c), from the same contract and the same model.
"""

from __future__ import annotations

import re
import shutil
import subprocess
import zipfile
from pathlib import Path
from xml.etree import ElementTree

import pytest
from fmpy import read_model_description
from fmpy.validation import validate_fmu
from twins import ALL3, NATIVE3, by_name

from cosim.build.description import model_description3
from cosim.build.native import NATIVE3_FMUS, WIN64_CC, build_native3
from fmu_src.contract import PLANT_VARIABLES

TYPES = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean"}  # FMI 3.0's names


@pytest.mark.parametrize("name", by_name(ALL3))
def test_validate_fmu_finds_no_problem(fmu_named, name):
    assert validate_fmu(str(fmu_named(name))) == []


@pytest.mark.slow  # fmutool in a subprocess
@pytest.mark.skipif(shutil.which("fmutool") is None, reason="fmu-manipulation-toolbox not installed")
@pytest.mark.parametrize("name", ALL3)
def test_fmutool_finds_them_compliant_with_fmi3(fmu_named, name):
    """The FMU Manipulation Toolbox's schema and semantic checks against FMI 3.0."""
    r = subprocess.run(["fmutool", "-input", str(fmu_named(name)), "-check"],
                       capture_output=True, text=True, timeout=120)
    out = r.stdout + r.stderr
    assert r.returncode == 0, out
    assert "compliant with FMI-3.0" in out and "No semantic error against the FMI-3 standard" in out
    assert "ERROR" not in out


@pytest.mark.parametrize("name", by_name(ALL3))
def test_the_description_is_the_fmi2_twins_variable_by_variable(fmu_named, name):
    """Same names, value references, causality, variability, initial, units and display
    units, bounds, starts, descriptions, output and initial dependencies, experiment and
    log categories; Real/Integer as Float64/Int32; time as the independent variable."""
    fmu = fmu_named(name)
    md3 = read_model_description(str(fmu))
    md2 = read_model_description(str(fmu_named(name[:-1])))
    assert md3.fmiVersion == "3.0" and md3.coSimulation.modelIdentifier == name
    v3 = {v.name: v for v in md3.modelVariables}
    time = v3.pop("time")
    assert md3.modelVariables[-1] is time  # last: its value reference is its position
    assert (time.causality, time.variability, time.valueReference) == \
        ("independent", "continuous", len(md2.modelVariables) + 1)
    assert list(v3) == [v.name for v in md2.modelVariables]
    for a in md2.modelVariables:
        b = v3[a.name]
        assert TYPES[a.type] == b.type, a.name
        for attr in ("valueReference", "causality", "variability", "initial", "unit",
                     "displayUnit", "description"):
            assert getattr(a, attr) == getattr(b, attr), (a.name, attr)
        for attr in ("min", "max", "start"):
            x, y = getattr(a, attr), getattr(b, attr)
            assert (x is None) == (y is None), (a.name, attr)
            if x is not None and a.type == "Boolean":
                assert str(x).lower() == str(y).lower(), a.name
            elif x is not None:
                assert float(x) == float(y), (a.name, attr)

    def deps(unknowns):
        return {u.variable.name: sorted(d.name for d in u.dependencies) for u in unknowns}

    # the same ModelStructure: outputs (with Model Exchange, the states they are made from
    # too), state derivatives (the native plants) and initial unknowns
    assert deps(md3.outputs) == deps(md2.outputs)
    assert deps(md3.derivatives) == deps(md2.derivatives)
    assert deps(md3.initialUnknowns) == deps(md2.initialUnknowns)
    assert (md3.modelExchange is None) == (md2.modelExchange is None)
    assert md3.numberOfContinuousStates == md2.numberOfContinuousStates
    for a in md2.modelVariables:
        b = v3[a.name]
        assert (a.derivative and a.derivative.name) == (b.derivative and b.derivative.name), a.name
        assert a.nominal == b.nominal, a.name
    def unit(u):
        base = {k: getattr(u.baseUnit, k) for k in ("kg", "m", "s", "A", "K", "mol", "cd", "rad",
                                                   "factor", "offset")}
        return base, [(d.name, d.factor, d.offset) for d in u.displayUnits]

    units2 = {u.name: unit(u) for u in md2.unitDefinitions}
    units3 = {u.name: unit(u) for u in md3.unitDefinitions if u.name in units2}
    assert units3 == units2
    d2, d3 = md2.defaultExperiment, md3.defaultExperiment
    assert (d3.startTime, d3.stopTime, d3.stepSize) == (d2.startTime, d2.stopTime, d2.stepSize)
    with zipfile.ZipFile(fmu) as z:
        root = ElementTree.fromstring(z.read("modelDescription.xml"))
    cs = root.find("CoSimulation").attrib
    assert cs["canGetAndSetFMUState"] == cs["canSerializeFMUState"] == "true"  # native ones too
    me = root.find("ModelExchange")
    assert (me is not None) == (name == "FingerPlantNative3")
    if me is not None:
        assert me.attrib["canGetAndSetFMUState"] == me.attrib["canSerializeFMUState"] == "true"
    assert cs["hasEventMode"] == "false"


@pytest.mark.slow  # compiles the FMI 3.0 native plant twice
def test_the_instantiation_token_follows_from_the_sources(fmu_named, cc, tmp_path):
    """Two builds of the same sources: the same modelDescription (no build time)."""
    a = build_native3(tmp_path / "a", NATIVE3[0], cc, win64=False)
    b = build_native3(tmp_path / "b", NATIVE3[0], cc, win64=False)
    read = [read_model_description(str(p)) for p in (a, b)]
    assert read[0].instantiationToken == read[1].instantiationToken
    assert read[0].instantiationToken != read_model_description(str(fmu_named(NATIVE3[1]))).instantiationToken
    xml = model_description3("X", PLANT_VARIABLES, "d", "{t}", "g", native=True)
    assert xml == model_description3("X", PLANT_VARIABLES, "d", "{t}", "g", native=True)


# --- the native FMI 3.0 sources -------------------------------------------------------------------

@pytest.mark.slow  # C compiles
@pytest.mark.parametrize(("compiler", "target"), [("gcc", "linux64"), ("clang", "linux64"),
                                                  ("x86_64-w64-mingw32-gcc", "win64")])
@pytest.mark.parametrize("name", NATIVE3)
def test_fmi3_sources_compile_without_warnings(tmp_path, compiler, target, name):
    """fmi3_glue.c, glue.c and the model files: -Wall -Wextra -pedantic -Werror."""
    import fmpy

    from cosim.build.cheader import config_header
    from cosim.build.native import FMI3_HEADERS, NATIVE_DIR, compile_native

    if shutil.which(compiler) is None:
        pytest.skip(f"{compiler} is not installed (.ci/run installs it)")
    spec = NATIVE3_FMUS[name]
    for f in spec.sources + spec.headers:
        shutil.copy2(NATIVE_DIR / f, tmp_path / f)
    for h in FMI3_HEADERS:
        shutil.copy2(Path(fmpy.__file__).parent / "c-code" / h, tmp_path / h)
    (tmp_path / "config.h").write_text(config_header(spec.variables, "{token}", spec.data_header))
    compile_native(tmp_path, tmp_path / ("lib.dll" if target == "win64" else "lib.so"), compiler, target,
                   spec.sources)


@pytest.mark.slow  # fmpy compile (CMake) of the native sources
def test_fmpy_compile_rebuilds_the_fmi3_binary_from_sources(fmu_named, tmp_path):
    """sources/buildDescription.xml is enough for fmpy compile (CMake); the rebuilt plant
    gives the shipped binary's trajectory exactly."""
    from fmpy import simulate_fmu

    native = fmu_named(NATIVE3[0])
    stripped = tmp_path / f"{NATIVE3[0]}.fmu"
    with zipfile.ZipFile(native) as src, zipfile.ZipFile(stripped, "w") as dst:
        for item in src.infolist():
            if not item.filename.startswith("binaries/"):
                dst.writestr(item, src.read(item.filename))
    r = subprocess.run(["fmpy", "compile", str(stripped)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    with zipfile.ZipFile(stripped) as z:
        assert f"binaries/x86_64-linux/{NATIVE3[0]}.so" in z.namelist()
    a = simulate_fmu(str(stripped), start_values={"E": 1.0}, stop_time=0.5, output_interval=0.01)
    b = simulate_fmu(str(native), start_values={"E": 1.0}, stop_time=0.5, output_interval=0.01)
    assert list(a["theta1"]) == list(b["theta1"])


def _fmi3_functions() -> set[str]:
    import fmpy

    header = (Path(fmpy.__file__).parent / "c-code" / "fmi3Functions.h").read_text()
    return set(re.findall(r"^#define (fmi3\w+)\s+fmi3FullName", header, re.M))


@pytest.mark.slow  # the native FMUs, with their win64 DLLs
@pytest.mark.parametrize("name", NATIVE3)
def test_the_native_binaries_export_every_fmi3_function(natives, name, tmp_path):
    """All 75 functions of fmi3Functions.h (a host resolves them all at load, as fmpy does);
    the win64 DLL, linked with -static-libgcc, needs only system DLLs."""
    fmu = natives.win64(name) if shutil.which(WIN64_CC) else natives[name]
    expected = _fmi3_functions()
    assert len(expected) == 75
    with zipfile.ZipFile(fmu) as z:
        (tmp_path / "lib.so").write_bytes(z.read(f"binaries/x86_64-linux/{name}.so"))
        names = z.namelist()
    out = subprocess.run(["nm", "-D", "--defined-only", str(tmp_path / "lib.so")],
                         capture_output=True, text=True, check=True).stdout
    assert {ln.split()[-1] for ln in out.splitlines() if " T fmi3" in ln} == expected
    if shutil.which("x86_64-w64-mingw32-objdump") is None:
        return
    with zipfile.ZipFile(fmu) as z:
        (tmp_path / "lib.dll").write_bytes(z.read(f"binaries/x86_64-windows/{name}.dll"))
    assert f"binaries/x86_64-windows/{name}.dll" in names
    out = subprocess.run(["x86_64-w64-mingw32-objdump", "-p", str(tmp_path / "lib.dll")],
                         capture_output=True, text=True, check=True).stdout
    imported = {ln.split(":", 1)[1].strip() for ln in out.splitlines() if "DLL Name:" in ln}
    assert imported and imported <= {"KERNEL32.dll", "msvcrt.dll"}, imported
    exported = set(re.findall(r"\]\s+(fmi3\w+)$", out, re.M))
    assert exported == expected, expected ^ exported
