"""The FMI 3.0 twins run as their FMI 2.0 twins: closed loops bit for bit (through fmpy
directly, the master, and a C host with no Python), typed recording, start time, and the
pythonfmu3 twins' FMU state.

The twin loop below is written with fmpy's FMU2Slave and FMU3Slave, not with the master, so
that the master's own FMI 3.0 path (cosim/master/fmi3.py) is tested against it.
"""

from __future__ import annotations

import math
import subprocess
from pathlib import Path

import numpy as np
import pytest
from c_hosts import (
    WINE,
    compile_host,
    linux_and_wine_rows,
    loop_host_args,
    max_difference,
    without_python_env,
)
from fmi_state_tables import CONTROLLER, PLANT, status_of
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
from fmpy.fmi3 import FMU3Slave
from twins import ALL3, NATIVE3, PYTHON3, by_name, same_rows

from cosim.build.description import fmi3_name
from cosim.master.fmi3 import Slave3
from cosim.studies.scenarios import run_scenario
from fmu_src.contract import CONTROLLER_VARIABLES, PLANT_VARIABLES

# --- the twins give the same answers ----------------------------------------------------------

class _Fmu:
    """A plant or controller through fmpy's FMU2Slave or FMU3Slave, for the twin loop."""

    def __init__(self, path: Path, tmp: Path):
        self.md = read_model_description(str(path))
        self.v3 = self.md.fmiVersion == "3.0"
        cls = FMU3Slave if self.v3 else FMU2Slave
        self.fmu = cls(guid=self.md.instantiationToken if self.v3 else self.md.guid,
                       unzipDirectory=extract(str(path), str(tmp)),
                       modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName="x")
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.fmu.instantiate()
        self.get = self.fmu.getFloat64 if self.v3 else self.fmu.getReal
        self.set = self.fmu.setFloat64 if self.v3 else self.fmu.setReal

    def start(self, values: dict) -> None:
        if not self.v3:
            self.fmu.setupExperiment(startTime=0.0)
        for k, value in values.items():
            if isinstance(value, int):
                (self.fmu.setInt32 if self.v3 else self.fmu.setInteger)([self.vr[k]], [value])
            else:
                self.set([self.vr[k]], [value])
        if self.v3:
            self.fmu.enterInitializationMode(startTime=0.0, stopTime=10.0)
        else:
            self.fmu.enterInitializationMode()

    def step(self, t: float, h: float) -> None:
        result = self.fmu.doStep(t, h)
        if self.v3:
            event, terminate, early, _ = result
            assert not (event or terminate or early)

    def free(self) -> None:
        self.fmu.terminate()
        self.fmu.freeInstance()


def _loop(plant_fmu: Path, controller_fmu: Path, scenario: str, tmp: Path,
          steps: int = 1000) -> list[tuple[float, ...]]:
    """Gauss-Seidel at 0.01 s (plant outputs -> controller -> E -> plant), every output."""
    p, c = _Fmu(plant_fmu, tmp / "p"), _Fmu(controller_fmu, tmp / "c")
    sensors = ["theta1", "omega1", "tau_a"]
    p_out = [v.name for v in PLANT_VARIABLES if v.causality == "output"]
    c_out = [v.name for v in CONTROLLER_VARIABLES if v.causality == "output"]
    reference = {"step": 1, "cubic": 2}[scenario]
    p.start({})
    c.start({"law": 2, "reference": reference})
    rows = []

    def exchange(t: float) -> None:
        y = p.get([p.vr[n] for n in p_out])
        c.set([c.vr[n] for n in sensors], y[:3])
        u = c.get([c.vr[n] for n in c_out])
        p.set([p.vr["E"]], u[:1])
        rows.append((t, *y, *u))

    exchange(0.0)
    p.fmu.exitInitializationMode()
    c.fmu.exitInitializationMode()
    for k in range(steps):
        t = k * 0.01
        p.step(t, 0.01)
        c.step(t, 0.01)
        exchange((k + 1) * 0.01)
    p.free()
    c.free()
    return rows


# the quick suite's closed loops of every flavour: the step scenario of both pairs
@pytest.mark.parametrize(("scenario", "pair"), [
    pytest.param(scenario, pair, id=f"{scenario}-{flavour}",
                 marks=[pytest.mark.slow] if scenario == "cubic" else [])
    for scenario in ("step", "cubic")
    for flavour, pair in (("pythonfmu3", ("FingerPlant", "BacksteppingController")),
                          ("native", ("FingerPlantNative", "BacksteppingControllerNative")))])
def test_each_fmi3_pair_equals_its_fmi2_twin_bit_for_bit(fmu_named, tmp_path, scenario, pair):
    """10 s of both scenarios, every output of both FMUs at every point: no difference at
    all (the same model code runs the same operations; only the FMI layer differs). The
    step scenario is a closed loop of each flavour: pythonfmu, pythonfmu3, native FMI 2.0
    and native FMI 3.0."""
    plant, controller = pair
    twin3 = [fmu_named(fmi3_name(n)) for n in pair]
    a = _loop(fmu_named(plant), fmu_named(controller), scenario, tmp_path / "2")
    b = _loop(*twin3, scenario, tmp_path / "3")
    assert len(a) == len(b) == 1001
    assert a == b
    assert max(abs(r[1]) for r in a) > 0.5  # the loop moved the finger (1.05 rad for the step)


@pytest.mark.slow  # 7 runs of 10 s each, the native pairs among them
@pytest.mark.parametrize("scenario", ["step", "cubic"])
def test_the_master_runs_fmi3_and_mixed_pairs_as_the_fmi2_pair(fmu_named, scenario):
    """cosim's master on FMI 3.0 FMUs (cosim/master/fmi3.py) and on a mixture of versions gives
    the FMI 2.0 pair's recording bit for bit; pythonfmu and pythonfmu3 FMUs share one
    interpreter in this process."""
    pairs = [("FingerPlant3", "BacksteppingController3"), ("FingerPlant", "BacksteppingController3"),
             ("FingerPlant3", "BacksteppingController"),
             ("FingerPlantNative3", "BacksteppingControllerNative3"),
             ("FingerPlantNative3", "BacksteppingController"),
             ("FingerPlant3", "BacksteppingControllerNative")]
    ref = run_scenario(fmu_named("FingerPlant"), fmu_named("BacksteppingController"), scenario, 2, echo=None)
    assert ref.result.status == "ok"
    for plant, controller in pairs:
        run = run_scenario(fmu_named(plant), fmu_named(controller), scenario, 2, echo=None)
        assert run.result.status == "ok", (plant, controller, run.result.message)
        assert same_rows(run.result.recorder.rows, ref.result.recorder.rows), (plant, controller)


# --- FMU state of the pythonfmu3 twins --------------------------------------------------------

def _start(s: Slave3) -> None:
    """Into step mode, from t = 0."""
    s.fmu.enterInitializationMode(startTime=0.0)
    s.fmu.exitInitializationMode()


@pytest.mark.slow  # 800 steps, 2 instances
@pytest.mark.parametrize("name", PYTHON3)
def test_fmu_state_restores_and_serializes_bit_for_bit(fmu_named, name):
    """Saved at 2 s, run to 4 s, restored, run again: the same outputs; serialized,
    deserialized into a fresh instance, continued: the same outputs."""
    v = PLANT if name.startswith("Finger") else CONTROLLER
    inp, value = v.input, v.value

    def run(s: Slave3, t0: float, n: int) -> list[float]:
        outs = []
        for k in range(n):
            s.fmu.setFloat64([s.vr(inp)], [value * math.sin(t0 + k * 0.01)])
            s.fmu.doStep(t0 + k * 0.01, 0.01)
            outs += s.fmu.getFloat64([u.variable.valueReference for u in s.md.outputs])
        return outs

    s = Slave3(str(fmu_named(name)), name, None)
    other = Slave3(str(fmu_named(name)), name + "2", None)
    try:
        _start(s)
        run(s, 0.0, 200)
        state = s.fmu.getFMUState()
        first = run(s, 2.0, 200)
        s.fmu.setFMUState(state)
        assert run(s, 2.0, 200) == first
        s.fmu.setFMUState(state)
        blob = s.fmu.serializeFMUState(state)
        s.fmu.freeFMUState(state)
        _start(other)
        restored = other.fmu.deserializeFMUState(blob)
        other.fmu.setFMUState(restored)
        assert run(other, 2.0, 200) == first
        other.fmu.freeFMUState(restored)
    finally:
        s.close()
        other.close()


@pytest.mark.slow  # 4 master runs
@pytest.mark.parametrize("equilibrium", [True, False])
def test_int32_and_boolean_variables_are_recorded_as_the_fmi2_pairs(fmu_named, equilibrium):
    """The master's Integer and Boolean kinds through fmi3GetInt32 and fmi3GetBoolean (C
    bool, copied into the plan's fmi2Boolean staging array) and fmi3SetBoolean at start:
    the typed recording of the FMI 3.0 pair equals the FMI 2.0 pair's."""
    from cosim.master.connections import CONTROLLER, PLANT
    from cosim.master.loop import Master
    from cosim.master.recording import Recorder
    from cosim.master.slaves import loaded
    from cosim.studies.wiring import loop_connections

    record = [(PLANT, "theta1"), (CONTROLLER, "law"), (PLANT, "start_at_equilibrium"),
              (CONTROLLER, "reference"), (CONTROLLER, "E")]
    columns = [f"{role}.{name}" for role, name in record]
    start = {PLANT: {"start_at_equilibrium": equilibrium}, CONTROLLER: {"reference": 1, "law": 2}}
    data = []
    for plant, controller in (("FingerPlant", "BacksteppingController"),
                              ("FingerPlant3", "BacksteppingController3")):
        with loaded({PLANT: str(fmu_named(plant)), CONTROLLER: str(fmu_named(controller))}, echo=None) as s:
            master = Master(s, loop_connections({}), 0.01, 0.0, 0.2)
            result = master.run(record, Recorder(columns), start, output_interval=4)
        assert result.status == "ok", result.message
        data.append(result.recorder.data)
    assert data[1].dtype == data[0].dtype
    assert data[1].dtype["plant.start_at_equilibrium"] == np.bool_
    assert (data[1]["plant.start_at_equilibrium"] == equilibrium).all()
    assert (data[1]["controller.law"] == 2).all()
    assert data[1].tobytes() == data[0].tobytes()


@pytest.mark.parametrize("name", by_name(ALL3))
def test_start_time_reaches_the_native_twins_and_the_first_step_starts_pythonfmu3s(fmu_named, name):
    """fmi3EnterInitializationMode(startTime = 5): the native twins start their clock there;
    pythonfmu3 0.3.4 does not pass startTime to the slave, which takes the first step's
    currentCommunicationPoint as its start time (docs/hosts.md) and says so in a debug
    message."""
    s = Slave3(str(fmu_named(name)), name, None)
    try:
        s.fmu.enterInitializationMode(startTime=5.0)
        s.fmu.exitInitializationMode()
        assert status_of(lambda: s.fmu.doStep(5.0, 0.01)) == 0, s.messages()
        assert s.fmu.getFloat64([s.vr("time")]) == [5.01]
        if name not in NATIVE3:
            assert any("currentCommunicationPoint = 5.0 is taken as the start time" in e.message
                       and e.status == "OK" for e in s.log), s.messages()
        # only the first step: a wrong point afterwards is still discarded with both values
        assert status_of(lambda: s.fmu.doStep(7.0, 0.01)) == 2
        assert "currentCommunicationPoint = 7.0" in s.log[-1].message
    finally:
        s.close()


# --- a C host with no Python: loop_host3.c, on Linux and under Wine --------------------------

@pytest.mark.slow  # compiles two C hosts
def test_a_c_host_runs_the_fmi3_native_pair_as_the_fmi2_one(natives, cc, tmp_path):
    """loop_host3.c (fmi3 calls, nValues, fmi3DoStep's out-arguments checked at every step)
    on the FMI 3.0 native pair prints what loop_host.c prints for the FMI 2.0 pair, with no
    Python in the process."""
    pair3 = (natives["FingerPlantNative3"], natives["BacksteppingControllerNative3"])
    pair2 = (natives["FingerPlantNative"], natives["BacksteppingControllerNative"])
    env = without_python_env()
    r3 = subprocess.run([str(compile_host(cc, "loop_host3", tmp_path)),
                         *loop_host_args(pair3, tmp_path / "3")],
                        capture_output=True, text=True, timeout=120, env=env)
    r2 = subprocess.run([str(compile_host(cc, "loop_host", tmp_path)),
                         *loop_host_args(pair2, tmp_path / "2")],
                        capture_output=True, text=True, timeout=120, env=env)
    assert r3.returncode == 0 and r2.returncode == 0, r3.stderr + r2.stderr
    lines = r3.stdout.splitlines()
    assert lines[0] == "python: absent" and len(lines) == 1002
    assert r3.stdout == r2.stdout


@pytest.mark.slow  # mingw-w64 builds, Wine
@pytest.mark.skipif(WINE is None, reason="wine64 not installed (.ci/run installs it)")
def test_the_fmi3_win64_binaries_run_the_loop_under_wine(natives, cc, tmp_path):
    pair3 = (natives.win64("FingerPlantNative3"), natives.win64("BacksteppingControllerNative3"))
    lrows, wrows = linux_and_wine_rows(cc, "loop_host3", pair3, tmp_path)
    assert len(wrows) == len(lrows) == 1001
    # the Windows C runtime's sin, cos, exp and pow may round differently in the last bit
    assert max_difference(lrows, wrows) <= 1e-12
