"""Every FMU in FMI hosts that nobody in this project wrote: fmusim (the FMI project's
reference importer), the FMU Compliance Checker and OMSimulator.

The hosts are found through the environment variable FMU_HOSTS, a folder holding `fmusim`,
`fmuCheck.linux64` and the OMSimulator wheel (installed into the test environment), which
.ci/run sets when the machine has such a folder; without it every test here skips, saying
so. The pythonfmu/pythonfmu3 FMUs run in the C hosts with `cosim doctor`'s
settings (PYTHONHOME, PYTHONPATH, LD_PRELOAD of libpython); the native ones with nothing.

- fmusim: co-simulation of all eight FMUs for 10 s at 0.01 s, with an input file (the
  plants: a held voltage around the equilibrium voltage; the controllers: smooth sensor
  signals), against fmpy's FMU2Slave/FMU3Slave driven the same way; Model Exchange of the
  two native plants with CVode against the co-simulation of the same FMU, and at
  tolerance 1e-10 against scipy's DOP853 of the plant's own state equations.
- Compliance Checker: the four FMI 2.0 FMUs, its default run, a co-simulation with an input
  file compared with fmpy, and the plants discarding a step (a voltage that drives |theta1|
  past theta1_limit).
- OMSimulator: the closed loop, step and cubic, for the four pairs of one version and kind
  and the four pairs that mix FMI versions, against the project's Gauss-Seidel master.

docs/hosts.md, "Independent hosts", gives what each test measured.
"""

from __future__ import annotations

import importlib.util
import json
import math
import re
import sys
from pathlib import Path

import numpy as np
import pytest
from hosts_support import (
    Ran,
    checker_counts,
    fmpy_run,
    hosts_dir,
    read_csv,
    read_mat,
    run,
    significant_digits,
    write_input_csv,
)

from cosim.build.crosscheck import plant_inputs
from cosim.studies.scenarios import SCENARIOS, run_scenario
from fmu_src.contract import PLANT_VARIABLES, variable

HOSTS, WHY_SKIPPED = hosts_dir()
pytestmark = [pytest.mark.slow,  # the independent hosts, each in a subprocess
              pytest.mark.skipif(HOSTS is None, reason=WHY_SKIPPED)]

STOP, STEP = 10.0, 0.01
N_STEPS = round(STOP / STEP)
PLANTS = ["FingerPlant", "FingerPlant3", "FingerPlantNative", "FingerPlantNative3"]
CONTROLLERS = ["BacksteppingController", "BacksteppingController3",
               "BacksteppingControllerNative", "BacksteppingControllerNative3"]
FMI2 = [n for n in PLANTS + CONTROLLERS if not n.endswith("3")]
NATIVE_PLANTS = ["FingerPlantNative", "FingerPlantNative3"]
# fmusim prints every Float64 with "%.16g" (FMIRecorder.c) and has no option for more
FMUSIM_DIGITS = 16
THETA1_LIMIT = variable(PLANT_VARIABLES, "theta1_limit").start
DISCARD_VOLTAGE = 30.0  # V, held from t = 0: |theta1| passes pi in the step to 0.49 s


def _tool(name: str) -> Path:
    path = HOSTS / name
    if not path.is_file():
        pytest.skip(f"{path} is missing")
    return path


@pytest.fixture(scope="module")
def fmusim() -> Path:
    return _tool("fmusim")


@pytest.fixture(scope="module")
def fmucheck() -> Path:
    return _tool("fmuCheck.linux64")


@pytest.fixture(scope="module")
def omsimulator() -> None:
    if importlib.util.find_spec("OMSimulator") is None:
        pytest.skip("OMSimulator is not installed (pip install "
                    f"{HOSTS}/OMSimulator-*.whl)")


def controller_inputs() -> np.ndarray:
    """Smooth sensor signals around the 60 deg step's range, a row every step."""
    t = np.array([k * STEP for k in range(N_STEPS + 1)])
    return np.array(list(zip(t, 0.5 * np.sin(0.7 * t), 0.35 * np.cos(0.7 * t),
                             0.03 + 0.01 * np.sin(1.3 * t))),
                    dtype=[("time", float), ("theta1", float), ("omega1", float),
                           ("tau_a", float)])


def constant_voltage(volts: float) -> np.ndarray:
    return np.array([(0.0, volts), (STOP, volts)], dtype=[("time", float), ("E", float)])


def inputs_for(name: str) -> np.ndarray:
    return plant_inputs() if name.startswith("FingerPlant") else controller_inputs()


def _report(what: str, **numbers) -> None:
    """The measured numbers, for docs/hosts.md (shown with pytest -s)."""
    print(f"\n[measured] {what}: " + ", ".join(f"{k} = {v}" for k, v in numbers.items()))


def _ok(ran: Ran, why: str = "") -> None:
    assert ran.returncode == 0, f"{why}\n{ran.describe()}"


def _compare(host: np.ndarray, ref: np.ndarray, time_tol: float = 1e-9) -> float:
    """Same columns, same times (within time_tol), the largest output difference."""
    assert set(host.dtype.names) == set(ref.dtype.names)
    assert len(host) == len(ref), (len(host), len(ref))
    assert np.abs(host["time"] - ref["time"]).max() <= time_tol
    return max(float(np.abs(host[c] - ref[c]).max()) for c in ref.dtype.names if c != "time")


# --- fmusim -------------------------------------------------------------------------------

def _fmusim_cs(fmusim: Path, fmu: Path, inputs: Path, out: Path, cwd: Path) -> Ran:
    return run([fmusim, "--interface-type", "cs", "--stop-time", STOP, "--output-interval",
                STEP, "--input-file", inputs, "--output-file", out, fmu], cwd)


@pytest.mark.parametrize("name", PLANTS + CONTROLLERS)
def test_fmusim_cosimulates_every_fmu_as_fmpy_does(name, fmu_named, fmusim, tmp_path):
    """fmusim exits 0 and records fmpy's outputs at every step, within 1e-9 (fmpy
    stepping exactly 0.01 s; fmusim steps t_{k+1} - t_k, which is 0.01 s within an ulp or
    two, so the two differ by some 1e-16) and, with fmpy stepping t_{k+1} - t_k too, each
    value is fmpy's printed as fmusim prints it: "%.16g" (FMIRecorder.c; 16 significant
    digits, no option for more), so equal within 5e-16 relative, all fmusim can show.
    fmusim runs one simulation per process (its --help offers no repeated runs), so
    'repeated' here is a second process: the same CSV, byte for byte."""
    fmu = fmu_named(name)
    inputs = inputs_for(name)
    in_csv = write_input_csv(tmp_path / "in.csv", inputs)
    first = _fmusim_cs(fmusim, fmu, in_csv, tmp_path / "out1.csv", tmp_path)
    _ok(first, f"fmusim on {name}")
    second = _fmusim_cs(fmusim, fmu, in_csv, tmp_path / "out2.csv", tmp_path)
    _ok(second, f"fmusim on {name}, second process")
    assert (tmp_path / "out1.csv").read_text() == (tmp_path / "out2.csv").read_text()

    host = read_csv(tmp_path / "out1.csv")
    digits = significant_digits(tmp_path / "out1.csv")
    assert digits <= FMUSIM_DIGITS
    diff = _compare(host, fmpy_run(fmu, inputs, STOP, STEP))
    assert diff <= 1e-9
    same = fmpy_run(fmu, inputs, STOP, STEP, differences=True)
    printed_diff = _compare(host, same)
    for c in same.dtype.names:
        printed = np.array([float(f"{x:.16g}") for x in same[c]])
        bad = np.flatnonzero(printed != host[c])
        assert bad.size == 0, f"{c}: at t = {host['time'][bad[:5]]}: {host[c][bad[:5]]} " \
                              f"against fmpy's {same[c][bad[:5]]}"
    _report(f"fmusim cs {name}", rows=len(host), max_abs_diff=f"{diff:.3g}",
            max_abs_diff_same_steps=f"{printed_diff:.3g}", digits=digits)


# CVode's tolerance -> (bound on |theta1 difference| [rad], on every output's difference
# scaled by its largest magnitude)
CVODE_BOUNDS = {1e-6: (1e-5, 1e-4), 1e-10: (1e-8, 1e-6)}


@pytest.mark.parametrize("tolerance", sorted(CVODE_BOUNDS))
@pytest.mark.parametrize("name", NATIVE_PLANTS)
def test_fmusim_model_exchange_with_cvode_follows_the_cosimulation(name, tolerance, fmu_named,
                                                                   fmusim, tmp_path):
    """Model Exchange, fmusim's CVode (BDF; --tolerance is its relative tolerance, the
    absolute one of every state is the same number in the Reference-FMUs' FMICVode.c), at
    a constant 1.5 V (a held and a continuous voltage are then the same input), against
    fmpy's co-simulation of the same FMU (ETDRK4 over each 10 ms step). Bounds, from
    what limits the difference (docs/hosts.md has the numbers):
    - tolerance 1e-6: CVode's global error, some 1e3 times its per-step tolerance on this
      stiff plant (L/Ra = 0.25 ms) over 10 s: 1e-5 rad on theta1, 1e-4 of each output's
      range;
    - tolerance 1e-10: no longer CVode's (from 1e-10 to 1e-11 the difference stays at
      6.7e-9 rad; at 1e-12 CVode gives up), but the co-simulation's own integration error,
      which docs/model.md, Accuracy, bounds by 1e-8 rad of DOP853 at rtol 1e-12: 1e-8 rad on theta1,
      1e-6 of each output's range (omega1's 2.5e-7 right after the start, where the
      electrical transient is fastest)."""
    fmu = fmu_named(name)
    inputs = constant_voltage(1.5)
    in_csv = write_input_csv(tmp_path / "in.csv", inputs)
    ran = run([fmusim, "--interface-type", "me", "--solver", "cvode", "--tolerance", tolerance,
               "--stop-time", STOP, "--output-interval", STEP, "--input-file", in_csv,
               "--output-file", tmp_path / "me.csv", fmu], tmp_path)
    _ok(ran, f"fmusim me cvode on {name}")
    host = read_csv(tmp_path / "me.csv")
    ref = fmpy_run(fmu, inputs, STOP, STEP)
    _compare(host, ref)
    errors = {c: float(np.abs(host[c] - ref[c]).max() / max(np.abs(ref[c]).max(), 1e-300))
              for c in ref.dtype.names[1:]}
    theta1 = float(np.abs(host["theta1"] - ref["theta1"]).max())
    _report(f"fmusim me cvode {name} tol {tolerance}", theta1_abs=f"{theta1:.3g}",
            worst_scaled=f"{max(errors.values()):.3g} ({max(errors, key=errors.get)})")
    theta1_bound, scaled_bound = CVODE_BOUNDS[tolerance]
    assert theta1 <= theta1_bound
    assert max(errors.values()) <= scaled_bound, errors


# fmusim's CVode at --tolerance 1e-10 against DOP853 of the plant's own right-hand side:
# output -> bound on |difference| over the 1001 output points (measured with the
# hosts folder's fmusim, both native plants alike: theta1 4.80e-10 rad at t = 1.27 s,
# omega1 5.67e-9 rad/s, tau_a 4.0e-11 N.m; about half of each bound)
CVODE_DOP853_BOUNDS = {"theta1": 1e-9, "omega1": 1e-8, "tau_a": 1e-10}


@pytest.mark.parametrize("name", NATIVE_PLANTS)
def test_fmusim_model_exchange_with_cvode_is_the_plants_own_equations(name, fmu_named, fmusim,
                                                                      tmp_path):
    """Model Exchange, fmusim's CVode at --tolerance 1e-10, at a constant 1.5 V, against an
    independent integration of the plant's state equations (fmu_src.model.ReducedModel.rhs,
    which the native plant's fmi*GetDerivatives computes in C: theta1' = omega1,
    omega1' = (tau_a - Phi)/M'', tau_a' = -a tau_a - b omega1 + c E) with the
    modelDescription's parameters, from the FMU's start state (theta1_start, omega1_start,
    the equilibrium torque: fmusim's first row), by scipy's DOP853 at rtol 1e-13 and atol
    1e-16, restarted at each of fmusim's output points. The reference's own error is some
    1e-15 rad on theta1 (rtol 1e-12 or 1e-13, atol 1e-14, 1e-16 or 1e-20, and Radau at
    rtol 1e-13 agree within 3.3e-15 rad), so the difference is CVode's.
    theta1 is within 1e-9 rad (measured 4.80e-10 rad); omega1 is not within 1e-9: CVode
    at 1e-10 is 5.67e-9 rad/s off (3.3e-9 at 1e-11), bounded by 1e-8 rad/s; tau_a 4.0e-11
    N.m, bounded by 1e-10."""
    from dataclasses import fields

    from fmpy import read_model_description
    from scipy.integrate import solve_ivp

    from fmu_src.model import FingerParameters, ReducedModel

    fmu = fmu_named(name)
    volts = 1.5
    in_csv = write_input_csv(tmp_path / "in.csv", constant_voltage(volts))
    ran = run([fmusim, "--interface-type", "me", "--solver", "cvode", "--tolerance", 1e-10,
               "--stop-time", STOP, "--output-interval", STEP, "--input-file", in_csv,
               "--output-file", tmp_path / "me.csv", fmu], tmp_path)
    _ok(ran, f"fmusim me cvode on {name}")
    host = read_csv(tmp_path / "me.csv")
    t = host["time"]
    assert len(t) == N_STEPS + 1 and t[-1] == STOP

    starts = {v.name: v.start for v in read_model_description(str(fmu)).modelVariables}
    model = ReducedModel(FingerParameters(**{f.name: float(starts[f.name])
                                             for f in fields(FingerParameters)}))
    assert starts["start_at_equilibrium"] == "true"
    theta1_0 = float(starts["theta1_start"])
    x = (theta1_0, float(starts["omega1_start"]), model.equilibrium_torque(theta1_0))
    states = list(CVODE_DOP853_BOUNDS)
    assert [float(f"{v:.16g}") for v in x] == [host[c][0] for c in states]  # the FMU's start
    ref = [x]
    for k in range(len(t) - 1):
        sol = solve_ivp(lambda _t, y: model.rhs(y, volts), (t[k], t[k + 1]), x,
                        method="DOP853", rtol=1e-13, atol=1e-16)
        assert sol.success, sol.message
        x = tuple(sol.y[:, -1])
        ref.append(x)
    ref = np.array(ref)
    diffs = {c: float(np.abs(host[c] - ref[:, j]).max()) for j, c in enumerate(states)}
    worst = float(t[np.argmax(np.abs(host["theta1"] - ref[:, 0]))])
    _report(f"fmusim me cvode {name} tol 1e-10 vs DOP853",
            **{c: f"{d:.3g}" for c, d in diffs.items()}, theta1_worst_at=worst)
    for c, bound in CVODE_DOP853_BOUNDS.items():
        assert diffs[c] <= bound, (c, diffs)


# --- FMU Compliance Checker ---------------------------------------------------------------

def _fmucheck(fmucheck: Path, fmu: Path, tmp: Path, *extra) -> tuple[Ran, str]:
    unpack = tmp / "unpack"
    unpack.mkdir(exist_ok=True)
    log = tmp / "check.log"
    ran = run([fmucheck, "-h", STEP, "-s", STOP, "-l", 3, "-n", 0, *extra, "-o",
               tmp / "out.csv", "-e", log, "-t", unpack, fmu], tmp)
    return ran, log.read_text() if log.exists() else ""


def _checked(ran: Ran, log: str, name: str) -> None:
    _ok(ran, f"fmuCheck on {name}\n{log[-3000:]}")
    counts = checker_counts(log)
    assert counts is not None, f"no 'FMU check summary' in the log of {name}:\n{log[-3000:]}"
    assert counts == (0, 0), f"checker warnings, errors = {counts} for {name}:\n{log[-3000:]}"


@pytest.mark.parametrize("name", FMI2)
def test_compliance_checker_default_run_finds_nothing(name, fmu_named, fmucheck, tmp_path):
    """Its default run (the XML, then a simulation of every interface the FMU offers: for
    the native plant Model Exchange by forward Euler at -h 0.01 too), no input file, at
    log level 3 (warnings): exit 0, no checker warning or error."""
    ran, log = _fmucheck(fmucheck, fmu_named(name), tmp_path)
    _checked(ran, log, name)
    _report(f"fmuCheck default {name}", fmu_reported=_fmu_reported(log))


def _fmu_reported(log: str) -> str:
    m = re.search(r"FMU reported:\s*(\d+) warning", log)
    return m.group(1) if m else "?"


@pytest.mark.parametrize("name", FMI2)
def test_compliance_checker_cosimulates_as_fmpy_does(name, fmu_named, fmucheck, tmp_path):
    """Co-simulation only (-k cs) with the input file of the fmusim test, every step
    recorded (-n 0): no checker warning or error, and its outputs (printed with 17
    significant digits, %.16E) are fmpy's within 1e-9. The checker accumulates its time
    (t + h), so its input and communication times differ from k*h by some 1e-15 s."""
    fmu = fmu_named(name)
    inputs = inputs_for(name)
    in_csv = write_input_csv(tmp_path / "in.csv", inputs)
    ran, log = _fmucheck(fmucheck, fmu, tmp_path, "-k", "cs", "-i", in_csv)
    _checked(ran, log, name)
    host = read_csv(tmp_path / "out.csv")
    ref = fmpy_run(fmu, inputs, STOP, STEP)
    diff = _compare(host, ref)
    _report(f"fmuCheck cs {name}", rows=len(host), max_abs_diff=f"{diff:.3g}")
    assert diff <= 1e-9


@pytest.mark.parametrize("name", [n for n in FMI2 if n.startswith("FingerPlant")])
def test_compliance_checker_sees_the_plant_discard_a_step(name, fmu_named, fmucheck, tmp_path):
    """A held 30 V drives |theta1| past theta1_limit (pi) within 0.5 s: the plant discards
    the step to 0.49 s and says why at status Discard; the checker stops there with exit 0
    and no warning or error of its own. Its file (measured: 50 rows, 0 to 0.49 s) ends
    with a row at the discarded step's end, 0.49000000000000027 s (the checker accumulates
    t + h), holding the outputs of the last successful communication point, 0.48 s, bit for
    bit: the discarded step is not kept. Every recorded row is within the limit."""
    fmu = fmu_named(name)
    in_csv = write_input_csv(tmp_path / "in.csv", constant_voltage(DISCARD_VOLTAGE))
    ran, log = _fmucheck(fmucheck, fmu, tmp_path, "-k", "cs", "-i", in_csv)
    _checked(ran, log, name)
    assert "[FMU status:Discard]" in log and "theta1_limit" in log, log[-3000:]
    said = re.search(r"joint limit reached in the step to t = (\S+) s", log)
    assert said, log[-3000:]
    discarded = float(said.group(1))
    assert math.isclose(discarded, 0.49, abs_tol=1e-9)
    host = read_csv(tmp_path / "out.csv")
    assert len(host) == round(discarded / STEP) + 1 > 1
    assert math.isclose(host["time"][-1], discarded, abs_tol=1e-9)
    last_ok = host["time"][-2]
    assert math.isclose(last_ok, 0.48, abs_tol=1e-9)
    outputs = [c for c in host.dtype.names if c != "time"]
    assert [host[c][-1] for c in outputs] == [host[c][-2] for c in outputs]
    assert host["theta1"][-2] != host["theta1"][-3]  # 0.48 s was a step that went through
    assert np.abs(host["theta1"]).max() <= THETA1_LIMIT
    _report(f"fmuCheck discard {name}", rows=len(host), last_time=float(host["time"][-1]),
            last_ok_time=float(last_ok),
            max_theta1=float(np.abs(host["theta1"]).max()))


# --- OMSimulator ----------------------------------------------------------------------------

# OMSimulator acb56d9d (the wheel in the hosts folder) takes every initial unknown of an
# FMI 3.0 FMU to depend on every input, so with an FMI 3.0 plant it sees an algebraic loop at
# initialization; oms_loop.py has it solve that loop by fixed-point iteration (its default,
# KINSOL, needs directional derivatives). See hosts_support/oms_loop.py and docs/hosts.md.
PAIRS = [
    ("FingerPlant", "BacksteppingController"),
    ("FingerPlant3", "BacksteppingController3"),
    ("FingerPlantNative", "BacksteppingControllerNative"),
    ("FingerPlantNative3", "BacksteppingControllerNative3"),
    ("FingerPlant", "BacksteppingController3"),
    ("FingerPlant3", "BacksteppingController"),
    ("FingerPlantNative", "BacksteppingControllerNative3"),
    ("FingerPlantNative3", "BacksteppingControllerNative"),
]
_PAIR_IDS = ["-".join(p) for p in PAIRS]
OMS_LOOP = Path(__file__).parent / "hosts_support" / "oms_loop.py"


@pytest.mark.parametrize("scenario", sorted(SCENARIOS))
@pytest.mark.parametrize("pair", PAIRS, ids=_PAIR_IDS)
def test_omsimulator_closed_loop_is_the_masters(pair, scenario, fmu_named, omsimulator, tmp_path):
    """OMSimulator (its Python API, in a process of its own) runs the loop 10 s at 0.01 s
    with the controller's `reference` code of the scenario; every row of its .mat result
    (full doubles) has a time within 1e-9 s of a master point k*h (OMSimulator accumulates
    its time, so it ends with a step of 1.7e-13 s, and writes some points twice) and
    theta1 within 1e-12 rad of the master's (Gauss-Seidel, cosim/studies/scenarios.py) there;
    every master point is among them."""
    plant, controller = (fmu_named(n) for n in pair)
    mat = tmp_path / "loop.mat"
    ran = run([sys.executable, OMS_LOOP, plant, controller, SCENARIOS[scenario], mat],
              tmp_path, timeout=300)
    # its last line (OMSimulator prints its own info lines before it)
    said = [line for line in ran.stdout.splitlines() if line.startswith("{")]
    status = json.loads(said[-1]) if said else {}
    assert ran.returncode == 0 and status.get("status") == "ok", ran.describe()
    oms = read_mat(mat)
    master = run_scenario(plant, controller, scenario, 2, STEP, STOP, echo=None).result
    assert master.status == "ok", master.message
    t_master = np.asarray(master.recorder.column("time"))
    th_master = np.asarray(master.recorder.column("plant.theta1"))
    t, theta1 = oms["time"], oms["default.plant.theta1"]
    assert oms["default.controller.reference"][0] == SCENARIOS[scenario]
    k = np.rint(t / STEP).astype(int)
    assert k.min() == 0 and k.max() == N_STEPS and set(k) == set(range(N_STEPS + 1))
    dt = float(np.abs(t - t_master[k]).max())
    diff = float(np.abs(theta1 - th_master[k]).max())
    _report(f"OMSimulator {scenario} {'+'.join(pair)}", rows=len(t), max_dt=f"{dt:.3g}",
            max_theta1_diff=f"{diff:.3g}", last_step=f"{float(np.diff(np.unique(t))[-1]):.3g}")
    assert dt <= 1e-9
    assert diff <= 1e-12
    assert math.isclose(float(th_master[-1]), float(theta1[-1]), abs_tol=1e-12)
