"""BacksteppingControllerNative: the C controller against the Python controller (bit for
bit), a closed loop with no Python in the process, and the win64 binaries under Wine."""

from __future__ import annotations

import math
import os
import random
import shutil
import subprocess
import zipfile
from pathlib import Path

import pytest
from fmpy import extract, read_model_description
from fmpy.validation import validate_fmu

from cosim import cli
from cosim.build.native import NATIVE_CONTROLLER_NAME, NATIVE_NAME, WIN64_CC, build_natives
from cosim.master.fmi2 import Slave
from cosim.studies.scenarios import run_scenario

pytestmark = pytest.mark.skipif(shutil.which("cc") is None and shutil.which("gcc") is None,
                                reason="no C compiler")
OUTPUTS = ("E", "E_demand", "theta1_d", "e", "s", "eta", "x3d")
SENSORS = ("theta1", "omega1", "tau_a")
REFS = ("theta1_ref", "dtheta1_ref", "ddtheta1_ref", "dddtheta1_ref")
HOST_DIR = Path(__file__).parent / "host"
WINE = shutil.which("wine64") or next(
    (p for p in ("/usr/lib/wine/wine64",) if os.access(p, os.X_OK)), None)


@pytest.fixture(scope="module")
def natives(fmus):
    plant, controller = build_natives(fmus["dir"])
    return {"plant": plant, "controller": controller}


def _same(a: float, b: float) -> bool:
    return a == b or (math.isnan(a) and math.isnan(b))


def test_native_controller_validates_and_matches_the_python_description(fmus, natives):
    assert validate_fmu(str(natives["controller"])) == []
    py = read_model_description(str(fmus["controller"]))
    c = read_model_description(str(natives["controller"]))
    assert c.coSimulation.needsExecutionTool is False
    for a, b in zip(py.modelVariables, c.modelVariables, strict=True):
        for attr in ("name", "valueReference", "description", "causality", "variability",
                     "initial", "type", "unit", "displayUnit", "start", "min", "max"):
            assert getattr(a, attr) == getattr(b, attr), (a.name, attr)
    for kind in ("outputs", "initialUnknowns"):
        pa = {u.variable.name: sorted(d.name for d in u.dependencies) for u in getattr(py, kind)}
        ca = {u.variable.name: sorted(d.name for d in u.dependencies) for u in getattr(c, kind)}
        assert pa == ca, kind


@pytest.mark.skipif(shutil.which(WIN64_CC) is None, reason="mingw-w64 not installed")
@pytest.mark.parametrize("which", ["plant", "controller"])
def test_win64_dlls_need_only_system_dlls(natives, which):
    """Linked with -static-libgcc: no libgcc_s_seh-1.dll, which a plain mingw build needs."""
    name = NATIVE_NAME if which == "plant" else NATIVE_CONTROLLER_NAME
    with zipfile.ZipFile(natives[which]) as z:
        dll = z.read(f"binaries/win64/{name}.dll")
    tmp = Path(natives[which]).with_suffix(".dll")
    tmp.write_bytes(dll)
    out = subprocess.run(["x86_64-w64-mingw32-objdump", "-p", str(tmp)], capture_output=True,
                         text=True, check=True).stdout
    imported = {ln.split(":", 1)[1].strip() for ln in out.splitlines() if "DLL Name:" in ln}
    assert imported and imported <= {"KERNEL32.dll", "msvcrt.dll"}, imported


@pytest.mark.parametrize("scenario", ["step", "cubic"])
@pytest.mark.parametrize(("law", "e_max"), [(2, None), (1, 24.0)])
def test_scenarios_equal_the_python_controller_bit_for_bit(fmus, natives, scenario, law, e_max):
    py = run_scenario(fmus["plant"], fmus["controller"], scenario, law, e_max=e_max,
                      echo=None).result.recorder
    for plant in (fmus["plant"], natives["plant"]):  # native controller, then the native pair
        c = run_scenario(plant, natives["controller"], scenario, law, e_max=e_max,
                         echo=None).result.recorder
        assert len(c.rows) == len(py.rows) == 1001
        for name in py.columns:
            assert py.column(name) == c.column(name), name


def _pair(fmus, natives, values: dict) -> tuple[Slave, Slave]:
    out = []
    for fmu in (fmus["controller"], natives["controller"]):
        s = Slave(str(fmu), "c", None)
        s.set_start_values(values)
        s.fmu.setupExperiment(startTime=0.0)
        s.fmu.enterInitializationMode()
        s.fmu.exitInitializationMode()
        out.append(s)
    return out[0], out[1]


def _compare_states(fmus, natives, values: dict, n: int, rng: random.Random) -> int:
    """n random sensor states (and external references) on both controllers, each at its
    own time; returns how many outputs were compared."""
    py, c = _pair(fmus, natives, values)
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


def test_2000_random_states_equal_the_python_controller(fmus, natives):
    rng = random.Random(11)
    compared = 0
    configs = [{"law": law, "reference": ref} for law in (1, 2) for ref in (0, 1, 2)]
    for values in configs:
        compared += _compare_states(fmus, natives, values, 2000 // len(configs) + 1, rng)
    assert compared >= 2000 * len(OUTPUTS)


def test_random_parameter_sets_equal_the_python_controller(fmus, natives):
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
        _compare_states(fmus, natives, values, 25, rng)


def test_runtime_messages_are_the_same_words(fmus, natives):
    """Saturation warning, a step other than Ts, a non-finite sensor: the same log lines."""
    logs = []
    for fmu in (fmus["controller"], natives["controller"]):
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


def test_cosim_run_with_the_native_pair_prints_the_same_table(fmus, natives, tmp_path, capsys):
    assert cli.main(["run", "--no-reference", "--plant", str(fmus["plant"]), "--controller",
                     str(fmus["controller"]), "--out", str(tmp_path / "a")]) == 0
    py = _table_without_wall(capsys.readouterr().out)
    assert cli.main(["run", "--no-reference", "--plant", str(natives["plant"]), "--controller",
                     str(natives["controller"]), "--out", str(tmp_path / "b")]) == 0
    assert _table_without_wall(capsys.readouterr().out) == py and len(py) == 2


def _host_args(natives, tmp_path, prefix: str = "") -> list[str]:
    args = []
    for which in ("plant", "controller"):
        md = read_model_description(str(natives[which]))
        d = extract(str(natives[which]), str(tmp_path / which))
        args += [prefix + str(d), md.coSimulation.modelIdentifier, md.guid]
    args.append("1000")
    for which in ("plant", "controller"):
        md = read_model_description(str(natives[which]))
        vr = {v.name: v.valueReference for v in md.modelVariables}
        args += [str(vr[n]) for n in ("theta1", "omega1", "tau_a", "E")]
    return args


def _rows(stdout: str) -> tuple[str, list[list[float]]]:
    lines = stdout.splitlines()
    return lines[0], [[float(v) for v in ln.split()[1:]] for ln in lines[1:]]


def _c_headers() -> str:
    import fmpy

    return str(Path(fmpy.__file__).parent / "c-code")


def test_a_c_host_runs_the_native_pair_without_python(fmus, natives, tmp_path):
    cc = shutil.which("cc") or shutil.which("gcc")
    host = tmp_path / "loop_host"
    subprocess.run([cc, "-std=c99", "-O1", f"-I{_c_headers()}", "-o", str(host),
                    str(HOST_DIR / "loop_host.c"), "-ldl"], check=True)
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PYTHON", "LD_PRELOAD"))}
    r = subprocess.run([str(host), *_host_args(natives, tmp_path)], capture_output=True,
                       text=True, timeout=120, env=env)
    assert r.returncode == 0, r.stderr
    python, rows = _rows(r.stdout)
    assert python == "python: absent"  # from the process's own /proc/self/maps
    run = run_scenario(natives["plant"], natives["controller"], "step", 2, echo=None)
    rec = run.result.recorder
    master = list(zip(rec.column("plant.theta1"), rec.column("plant.omega1"),
                      rec.column("plant.tau_a"), rec.column("controller.E")))
    assert len(rows) == len(master) == 1001
    assert [tuple(r_) for r_ in rows] == master  # the same numbers as the Python master's


@pytest.mark.slow
@pytest.mark.skipif(shutil.which(WIN64_CC) is None or WINE is None,
                    reason="mingw-w64 or wine64 not installed (.ci/run installs both)")
def test_win64_binaries_run_the_loop_under_wine(fmus, natives, tmp_path):
    cc = shutil.which("cc") or shutil.which("gcc")
    host = tmp_path / "loop_host"
    subprocess.run([cc, "-std=c99", "-O1", f"-I{_c_headers()}", "-o", str(host),
                    str(HOST_DIR / "loop_host.c"), "-ldl"], check=True)
    linux = subprocess.run([str(host), *_host_args(natives, tmp_path)], capture_output=True,
                           text=True, timeout=120, check=True)
    exe = tmp_path / "loop_host.exe"
    subprocess.run([WIN64_CC, "-std=c99", "-O1", "-static", f"-I{_c_headers()}", "-o", str(exe),
                    str(HOST_DIR / "loop_host.c")], check=True)
    env = dict(os.environ, WINEDEBUG="-all", WINEPREFIX=str(tmp_path / "wineprefix"))
    win = subprocess.run([WINE, str(exe), *_host_args(natives, tmp_path / "w", "Z:")],
                         capture_output=True, text=True, timeout=300, env=env)
    assert win.returncode == 0, win.stderr[-2000:]
    (lp, lrows), (wp, wrows) = _rows(linux.stdout), _rows(win.stdout)
    assert lp == wp == "python: absent"
    assert len(wrows) == len(lrows) == 1001
    # the Windows C runtime's sin, cos, exp and pow may round differently in the last bit
    worst = max(abs(a - b) for ra, rb in zip(lrows, wrows) for a, b in zip(ra, rb))
    assert worst <= 1e-12, worst
