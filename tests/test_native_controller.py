"""BacksteppingControllerNative: the C controller against the Python controller (bit for
bit), a closed loop with no Python in the process, and the win64 binaries under Wine."""

from __future__ import annotations

import math
import random
import subprocess
import zipfile
from pathlib import Path

import pytest
from c_hosts import (
    WINE,
    compile_host,
    linux_and_wine_rows,
    loop_host_args,
    loop_rows,
    max_difference,
    without_python_env,
)
from fmpy import read_model_description
from fmpy.validation import validate_fmu

from cosim import cli
from cosim.build.native import NATIVE_CONTROLLER_NAME, NATIVE_NAME
from cosim.master.fmi2 import Slave
from cosim.studies.scenarios import run_scenario

pytestmark = pytest.mark.slow  # the native pair against the Python pair, in many ways
OUTPUTS = ("E", "E_demand", "theta1_d", "e", "s", "eta", "x3d")
SENSORS = ("theta1", "omega1", "tau_a")
REFS = ("theta1_ref", "dtheta1_ref", "ddtheta1_ref", "dddtheta1_ref")


@pytest.fixture(scope="module")
def pair(native, native_controller) -> dict[str, Path]:
    return {"plant": native, "controller": native_controller}


@pytest.fixture(scope="module")
def pair64(natives) -> dict[str, Path]:
    """The native pair with their win64 DLLs."""
    return {"plant": natives.win64(NATIVE_NAME), "controller": natives.win64(NATIVE_CONTROLLER_NAME)}


def _same(a: float, b: float) -> bool:
    return a == b or (math.isnan(a) and math.isnan(b))


def test_native_controller_validates_and_matches_the_python_description(fmus, pair):
    assert validate_fmu(str(pair["controller"])) == []
    py = read_model_description(str(fmus["controller"]))
    c = read_model_description(str(pair["controller"]))
    assert c.coSimulation.needsExecutionTool is False
    for a, b in zip(py.modelVariables, c.modelVariables, strict=True):
        for attr in ("name", "valueReference", "description", "causality", "variability",
                     "initial", "type", "unit", "displayUnit", "start", "min", "max"):
            assert getattr(a, attr) == getattr(b, attr), (a.name, attr)
    for kind in ("outputs", "initialUnknowns"):
        pa = {u.variable.name: sorted(d.name for d in u.dependencies) for u in getattr(py, kind)}
        ca = {u.variable.name: sorted(d.name for d in u.dependencies) for u in getattr(c, kind)}
        assert pa == ca, kind


@pytest.mark.parametrize("which", ["plant", "controller"])
def test_win64_dlls_need_only_system_dlls(pair64, which):
    """Linked with -static-libgcc: no libgcc_s_seh-1.dll, which a plain mingw build needs."""
    name = NATIVE_NAME if which == "plant" else NATIVE_CONTROLLER_NAME
    with zipfile.ZipFile(pair64[which]) as z:
        dll = z.read(f"binaries/win64/{name}.dll")
    tmp = Path(pair64[which]).with_suffix(".dll")
    tmp.write_bytes(dll)
    out = subprocess.run(["x86_64-w64-mingw32-objdump", "-p", str(tmp)], capture_output=True,
                         text=True, check=True).stdout
    imported = {ln.split(":", 1)[1].strip() for ln in out.splitlines() if "DLL Name:" in ln}
    assert imported and imported <= {"KERNEL32.dll", "msvcrt.dll"}, imported


@pytest.mark.parametrize("scenario", ["step", "cubic"])
@pytest.mark.parametrize(("law", "e_max"), [(2, None), (1, 24.0)])
def test_scenarios_equal_the_python_controller_bit_for_bit(fmus, pair, scenario, law, e_max):
    py = run_scenario(fmus["plant"], fmus["controller"], scenario, law, e_max=e_max,
                      echo=None).result.recorder
    for plant in (fmus["plant"], pair["plant"]):  # native controller, then the native pair
        c = run_scenario(plant, pair["controller"], scenario, law, e_max=e_max,
                         echo=None).result.recorder
        assert len(c.rows) == len(py.rows) == 1001
        for name in py.columns:
            assert py.column(name) == c.column(name), name


def _pair(fmus, pair, values: dict) -> tuple[Slave, Slave]:
    out = []
    for fmu in (fmus["controller"], pair["controller"]):
        s = Slave(str(fmu), "c", None)
        s.set_start_values(values)
        s.fmu.setupExperiment(startTime=0.0)
        s.fmu.enterInitializationMode()
        s.fmu.exitInitializationMode()
        out.append(s)
    return out[0], out[1]


def _compare_states(fmus, pair, values: dict, n: int, rng: random.Random) -> int:
    """n random sensor states (and external references) on both controllers, each at its
    own time; returns how many outputs were compared."""
    py, c = _pair(fmus, pair, values)
    compared = 0
    try:
        vr_in = [py.vr(n_) for n_ in SENSORS + REFS]
        vr_out = [py.vr(n_) for n_ in OUTPUTS]
        for k in range(n):
            x = [rng.uniform(-1.5, 1.5), rng.uniform(-8.0, 8.0), rng.uniform(-0.3, 0.3),
                 rng.uniform(-1.0, 1.0), rng.uniform(-2.0, 2.0), rng.uniform(-5, 5), rng.uniform(-9, 9)]
            for s in (py, c):
                s.fmu.setReal(vr_in, x)
            a, b = py.fmu.getReal(vr_out), c.fmu.getReal(vr_out)
            assert all(_same(u, v) for u, v in zip(a, b)), (values, k, x, a, b)
            compared += len(a)
            for s in (py, c):
                s.fmu.doStep(k * 0.01, 0.01)
        return compared
    finally:
        py.close()
        c.close()


def test_2000_random_states_equal_the_python_controller(fmus, pair):
    rng = random.Random(11)
    compared = 0
    configs = [{"law": law, "reference": ref} for law in (1, 2) for ref in (0, 1, 2)]
    for values in configs:
        compared += _compare_states(fmus, pair, values, 2000 // len(configs) + 1, rng)
    assert compared >= 2000 * len(OUTPUTS)


def test_random_parameter_sets_equal_the_python_controller(fmus, pair):
    rng = random.Random(12)
    scaled = ("m1", "m2", "l1", "l2", "r1", "r2", "ra", "J", "B", "m_slider", "k_s1", "k_s2",
              "L", "Ra", "Kt", "Kb")
    defaults = {v.name: v.start for v in read_model_description(str(fmus["controller"])).modelVariables
                if v.causality == "parameter"}
    for _ in range(20):
        values = {n: float(defaults[n]) * rng.uniform(0.6, 1.4) for n in scaled}
        values.update(g=rng.uniform(-9.81, 9.81), **{"lambda": rng.uniform(1.0, 8.0)},
                      k1=rng.uniform(5.0, 60.0), k2=rng.uniform(5.0, 80.0),
                      Ts=rng.choice([0.005, 0.01, 0.02]), E_max=rng.uniform(5.0, 30.0),
                      law=rng.choice([1, 2]), reference=rng.choice([0, 1, 2]),
                      step_amplitude=rng.uniform(-1.2, 1.2), step_time=rng.uniform(0.0, 0.2),
                      cubic_a2=rng.uniform(-0.1, 0.1), cubic_a3=rng.uniform(-0.01, 0.01))
        _compare_states(fmus, pair, values, 25, rng)


def test_runtime_messages_are_the_same_words(fmus, pair):
    """Saturation warning, a step other than Ts, a non-finite sensor: the same log lines."""
    logs = []
    for fmu in (fmus["controller"], pair["controller"]):
        s = Slave(str(fmu), "c", None)
        try:
            s.set_start_values({"E_max": 2.0})
            s.fmu.setupExperiment(startTime=0.0)
            s.fmu.enterInitializationMode()
            s.fmu.exitInitializationMode()
            s.fmu.getReal([s.vr("E")])
            s.fmu.doStep(0.0, 0.02)
            s.fmu.setReal([s.vr("omega1")], [math.inf])
            s.fmu.getReal([s.vr("E")])
            logs.append([(e.status, e.category, e.message) for e in s.log])
        finally:
            s.close()
    assert logs[0] == logs[1]
    assert [m[0] for m in logs[0]] == ["WARNING", "WARNING", "ERROR"]


def _table_without_wall(out: str) -> list[str]:
    return [ln.rsplit(None, 1)[0] for ln in out.splitlines() if ln.startswith(("step:", "cubic:"))]


def test_cosim_run_with_the_native_pair_prints_the_same_table(fmus, pair, tmp_path, capsys):
    assert cli.main(["run", "--no-reference", "--plant", str(fmus["plant"]), "--controller",
                     str(fmus["controller"]), "--out", str(tmp_path / "a")]) == 0
    py = _table_without_wall(capsys.readouterr().out)
    assert cli.main(["run", "--no-reference", "--plant", str(pair["plant"]), "--controller",
                     str(pair["controller"]), "--out", str(tmp_path / "b")]) == 0
    assert _table_without_wall(capsys.readouterr().out) == py and len(py) == 2


def test_a_c_host_runs_the_native_pair_without_python(pair, cc, tmp_path):
    host = compile_host(cc, "loop_host", tmp_path)
    r = subprocess.run([str(host), *loop_host_args((pair["plant"], pair["controller"]), tmp_path)],
                       capture_output=True, text=True, timeout=120, env=without_python_env())
    assert r.returncode == 0, r.stderr
    python, rows = loop_rows(r.stdout)
    assert python == "python: absent"  # from the process's own /proc/self/maps
    run = run_scenario(pair["plant"], pair["controller"], "step", 2, echo=None)
    rec = run.result.recorder
    master = list(zip(rec.column("plant.theta1"), rec.column("plant.omega1"),
                      rec.column("plant.tau_a"), rec.column("controller.E")))
    assert len(rows) == len(master) == 1001
    assert [tuple(r_) for r_ in rows] == master  # the same numbers as the Python master's


@pytest.mark.skipif(WINE is None, reason="wine64 not installed (.ci/run installs it)")
def test_win64_binaries_run_the_loop_under_wine(pair64, cc, tmp_path):
    lrows, wrows = linux_and_wine_rows(cc, "loop_host", (pair64["plant"], pair64["controller"]), tmp_path)
    assert len(wrows) == len(lrows) == 1001
    # the Windows C runtime's sin, cos, exp and pow may round differently in the last bit
    assert max_difference(lrows, wrows) <= 1e-12
