"""FingerPlantNative: the C plant against the Python plant, its modelDescription against
the Python plant's, and the same bad-input rules."""

from __future__ import annotations

import math
import random
import shutil
import subprocess
import zipfile

import pytest
from fmpy import read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.validation import validate_fmu

from cosim import cli
from cosim.build.native import NATIVE_FMUS, NATIVE_HEADERS, NATIVE_SOURCES
from cosim.master.fmi2 import Slave
from cosim.studies.scenarios import run_scenario

pytestmark = pytest.mark.slow  # the native plant against the Python plant, in many ways
OUTPUTS = ("theta1", "omega1", "tau_a", "theta2", "current", "tendon_tension", "slider_x")
# Both plants run the same operations in the same order (pow for x**2, CPython's complex
# formulas), so their outputs are equal to the bit
TOL = 0.0


def test_native_fmu_validates_and_loads_no_python(native):
    assert validate_fmu(str(native)) == []
    with zipfile.ZipFile(native) as z:
        names = z.namelist()
        assert {f"sources/{n}" for n in NATIVE_SOURCES + NATIVE_HEADERS + ("config.h",)} <= set(names)
        assert "binaries/linux64/FingerPlantNative.so" in names
        lib = z.read("binaries/linux64/FingerPlantNative.so")
    assert b"libpython" not in lib and b"Py_Initialize" not in lib
    md = read_model_description(str(native))
    assert md.coSimulation.needsExecutionTool is False
    files = [f for b in md.buildConfigurations for fs in b.sourceFileSets for f in fs.sourceFiles]
    assert files == list(NATIVE_SOURCES)


@pytest.mark.skipif(shutil.which("fmutool") is None, reason="fmu-manipulation-toolbox not installed")
def test_fmutool_check_is_clean(native):
    fmu = native
    r = subprocess.run(["fmutool", "-input", str(fmu), "-check"], capture_output=True, text=True,
                       timeout=120)
    out = r.stdout + r.stderr
    assert r.returncode == 0, out
    assert "No semantic error" in out and "ERROR" not in out


def test_model_descriptions_agree_variable_by_variable(fmus, native):
    py = read_model_description(str(fmus["plant"]))
    c = read_model_description(str(native))
    # the co-simulation contract, variable by variable; then the derivatives of the states
    # that Model Exchange adds, after it
    n = len(py.modelVariables)
    assert [v.name for v in py.modelVariables] == [v.name for v in c.modelVariables[:n]]
    assert [v.name for v in c.modelVariables[n:]] == ["der(theta1)", "der(omega1)", "der(tau_a)"]
    for a, b in zip(py.modelVariables, c.modelVariables):
        for attr in ("valueReference", "description", "causality", "variability", "initial",
                     "type", "unit", "displayUnit", "start", "min", "max"):
            assert getattr(a, attr) == getattr(b, attr), (a.name, attr)
    for kind in ("outputs", "initialUnknowns"):
        pa = {u.variable.name: sorted(d.name for d in u.dependencies) for u in getattr(py, kind)}
        # the native plant's own for Model Exchange: the derivatives, and the states its
        # outputs are made from (knowns in Model Exchange)
        ca = {u.variable.name: sorted(d.name for d in u.dependencies
                                      if kind != "outputs" or d.causality == "input")
              for u in getattr(c, kind) if not u.variable.name.startswith("der(")}
        assert pa == ca, kind
    native_units = {u.name: [(d.name, d.factor) for d in u.displayUnits] for u in c.unitDefinitions}
    for u in py.unitDefinitions:  # the derivatives bring units of their own
        assert native_units[u.name] == [(d.name, d.factor) for d in u.displayUnits], u.name


def _held_profile_run(fmu, profile, values=None):
    s = Slave(str(fmu), "p", None)
    try:
        s.set_start_values(values or {})
        s.fmu.setupExperiment(startTime=0.0)
        s.fmu.enterInitializationMode()
        s.fmu.exitInitializationMode()
        vrs = [s.vr(n) for n in OUTPUTS]
        out = [s.fmu.getReal(vrs)]
        for k, E in enumerate(profile):
            s.fmu.setReal([s.vr("E")], [E])
            s.fmu.doStep(k * 0.01, 0.01)
            out.append(s.fmu.getReal(vrs))
        return out
    finally:
        s.close()


@pytest.mark.parametrize("values", [{}, {"r1": 0.012, "r2": 0.007, "ra": 0.009},
                                    {"L": 0.05, "start_at_equilibrium": False}],
                         ids=["default", "r1!=ra", "L=50mH,zero-current"])
def test_random_held_voltage_matches_python_plant(fmus, native, values):
    rng = random.Random(4)
    profile = [2.2 + 1.5 * math.sin(0.6 * k * 0.01) + rng.uniform(-1, 1) for k in range(1000)]
    py = _held_profile_run(fmus["plant"], profile, values)
    c = _held_profile_run(native, profile, values)
    for i, name in enumerate(OUTPUTS):  # every plant output
        assert max(abs(ra[i] - rb[i]) for ra, rb in zip(py, c)) <= TOL, name
    assert max(abs(ra[0]) for ra in py) > 0.05


@pytest.mark.parametrize("scenario", ["step", "cubic"])
def test_closed_loop_matches_python_plant(fmus, native, scenario):
    py = run_scenario(fmus["plant"], fmus["controller"], scenario, 2, echo=None).result.recorder
    c = run_scenario(native, fmus["controller"], scenario, 2, echo=None).result.recorder
    for name in (f"plant.{n}" for n in OUTPUTS):  # every plant output
        assert max(abs(a - b) for a, b in zip(py.column(name), c.column(name))) <= TOL, name


def _table_without_wall(out: str) -> list[str]:
    return [ln.rsplit(None, 1)[0] for ln in out.splitlines() if ln.startswith(("step:", "cubic:"))]


def test_cosim_run_prints_the_same_table(fmus, native, tmp_path, capsys):
    base = ["run", "--no-reference", "--controller", str(fmus["controller"])]
    assert cli.main(base + ["--plant", str(fmus["plant"]), "--out", str(tmp_path / "a")]) == 0
    py = _table_without_wall(capsys.readouterr().out)
    assert cli.main(base + ["--plant", str(native), "--out", str(tmp_path / "b")]) == 0
    c = _table_without_wall(capsys.readouterr().out)
    assert len(py) == 2 and py == c


@pytest.mark.skipif(shutil.which("fmutool") is None, reason="fmu-manipulation-toolbox not installed")
def test_renamed_ports_run_through_a_name_map_file(fmus, native, tmp_path, capsys):
    """Ports renamed by fmutool -rename-from-csv, as another tool would name them."""
    renames = {"theta1": "Finger.q1", "omega1": "Finger.qd1", "tau_a": "Motor.tau", "E": "Motor.u"}
    dump = tmp_path / "dump.csv"
    subprocess.run(["fmutool", "-input", str(native), "-dump-csv", str(dump)], check=True,
                   capture_output=True, timeout=120)
    lines = dump.read_text().splitlines()
    table = [lines[0]]
    for ln in lines[1:]:
        cols = ln.split(";")
        cols[1] = renames.get(cols[0], cols[1])
        table.append(";".join(cols))
    csv_in = tmp_path / "rename.csv"
    csv_in.write_text("\n".join(table) + "\n")
    other = tmp_path / "Renamed.fmu"
    subprocess.run(["fmutool", "-input", str(native), "-rename-from-csv", str(csv_in),
                    "-output", str(other)], check=True, capture_output=True, timeout=120)
    names = {v.name for v in read_model_description(str(other)).modelVariables}
    assert {"Finger.q1", "Motor.u"} <= names and "theta1" not in names
    mapping = tmp_path / "map.json"
    mapping.write_text('{"plant": ' + str(renames).replace("'", '"') + "}")
    assert cli.main(["run", "--scenario", "step", "--no-reference", "--plant", str(other),
                     "--controller", str(fmus["controller"]), "--name-map", str(mapping),
                     "--out", str(tmp_path / "r")]) == 0
    assert "step: cosim" in capsys.readouterr().out


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_native_rejects_a_non_finite_input_with_the_python_words(fmus, native, bad):
    words = []
    for fmu in (fmus["plant"], native):
        s = Slave(str(fmu), "p", None)
        try:
            s.fmu.setupExperiment(startTime=0.0)
            s.fmu.enterInitializationMode()
            s.fmu.exitInitializationMode()
            s.fmu.setReal([s.vr("E")], [bad])
            with pytest.raises(FMICallException) as exc:
                s.fmu.doStep(0.0, 0.01)
            assert exc.value.status == 2
            words.append(s.log[-1].message)
        finally:
            s.close()
    assert words[0] == words[1] == f"p: input E = {bad!r} V at t = 0.0"


def test_native_discards_divergence_and_warns_on_slack(native):
    s = Slave(str(native), "p", None)
    try:
        s.set_start_values({"theta1_limit": 0.3})
        s.fmu.setupExperiment(startTime=0.0)
        s.fmu.enterInitializationMode()
        s.fmu.exitInitializationMode()
        s.fmu.setReal([s.vr("E")], [-24.0])
        with pytest.raises(FMICallException) as exc:
            for k in range(200):
                s.fmu.doStep(k * 0.01, 0.01)
        assert exc.value.status == 2
        assert "joint limit reached" in s.log[-1].message
        assert any("tendon tension" in e.message and e.status == "WARNING" for e in s.log)
    finally:
        s.close()


def test_fmpy_compile_rebuilds_the_binary_from_the_shipped_sources(native, tmp_path):
    """What a user of another platform does: compile sources/ with fmpy (CMake)."""
    from fmpy import simulate_fmu

    stripped = tmp_path / "FingerPlantNative.fmu"
    with zipfile.ZipFile(native) as src, zipfile.ZipFile(stripped, "w") as dst:
        for item in src.infolist():
            if not item.filename.startswith("binaries/"):
                dst.writestr(item, src.read(item.filename))
    r = subprocess.run(["fmpy", "compile", str(stripped)], capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    with zipfile.ZipFile(stripped) as z:
        assert "binaries/linux64/FingerPlantNative.so" in z.namelist()
    a = simulate_fmu(str(stripped), start_values={"E": 1.0}, stop_time=0.5, output_interval=0.01)
    b = simulate_fmu(str(native), start_values={"E": 1.0}, stop_time=0.5, output_interval=0.01)
    assert max(abs(x - y) for x, y in zip(a["theta1"], b["theta1"])) <= TOL


@pytest.mark.parametrize("name", list(NATIVE_FMUS))
@pytest.mark.parametrize(("compiler", "target"), [("gcc", "linux64"), ("clang", "linux64"),
                                                  ("x86_64-w64-mingw32-gcc", "win64")])
def test_native_sources_compile_without_warnings(tmp_path, compiler, target, name):
    """-Wall -Wextra -pedantic -Werror under gcc, clang and mingw-w64 (no C99 complex, which
    the Visual Studio compiler of fmpy compile on Windows lacks)."""
    from cosim.build.native import compile_native, stage_native_sources

    if shutil.which(compiler) is None:
        pytest.skip(f"{compiler} is not installed (.ci/run installs it)")
    spec = NATIVE_FMUS[name]
    stage_native_sources(tmp_path, spec.variables, "{guid}", spec.data_header, spec,
                         spec.model_exchange)
    text = "".join((tmp_path / n).read_text() for n in spec.sources + spec.headers)
    assert "<complex.h>" not in text and "_Complex" not in text and "double complex" not in text
    compile_native(tmp_path, tmp_path / ("lib.dll" if target == "win64" else "lib.so"), compiler, target,
                   spec.sources)
