"""The FMI 3.0 twins against their FMI 2.0 twins, and FMI 3.0's state machine on each.

Twins: FingerPlant3 / BacksteppingController3 (pythonfmu3) and FingerPlantNative3 /
BacksteppingControllerNative3 (fmi3_glue.c), from the same contract and the same model.
The twin loops below are written here with fmpy's FMU2Slave and FMU3Slave, not with the
master, so that the master's own FMI 3.0 path (cosim/master/fmi3.py) is tested against them.
"""

from __future__ import annotations

import json
import math
import os
import re
import shutil
import subprocess
import sys
import textwrap
import zipfile
from collections.abc import Callable
from pathlib import Path
from xml.etree import ElementTree

import numpy as np
import pytest
from contract_cases import CONTROLLER_RULE_CASES, PLANT_RULE_CASES, Case
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave
from fmpy.fmi3 import FMU3Slave
from fmpy.validation import validate_fmu

from cosim.build.description import fmi3_name, model_description3
from cosim.build.native import NATIVE3_FMUS, NATIVE_FMUS, build_native, build_native3
from cosim.build.python_fmus import FMUS3, build_fmu3
from cosim.master.fmi3 import Slave3
from cosim.studies.scenarios import run_scenario
from fmu_src.contract import CONTROLLER_VARIABLES, PLANT_VARIABLES

HAS_CC = shutil.which("cc") is not None or shutil.which("gcc") is not None
TYPES = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean"}
PY_EXCEPTION = re.compile(r"\b\w*(Error|Exception|Interrupt)\(|Traceback|NoneType")


def _same(a, b) -> bool:
    """The same recorded rows, bit for bit."""
    a, b = np.asarray(a), np.asarray(b)
    return a.shape == b.shape and a.dtype == b.dtype and a.tobytes() == b.tobytes()


class _Built(dict):
    """FMUs by modelIdentifier; the native ones (with a C compiler) compiled when first
    asked for, so that the quick tests of the pythonfmu3 twins compile nothing."""

    def __init__(self, out: Path, built: dict[str, Path]) -> None:
        super().__init__(built)
        self.out = out

    def __contains__(self, name: object) -> bool:
        return dict.__contains__(self, name) or (HAS_CC and (name in NATIVE_FMUS or
                                                             name in NATIVE3_FMUS))

    def __missing__(self, name: str) -> Path:
        if not HAS_CC or not (name in NATIVE_FMUS or name in NATIVE3_FMUS):
            raise KeyError(name)
        path = build_native(self.out, name=name) if name in NATIVE_FMUS \
            else build_native3(self.out, name)
        self[name] = path
        return path


@pytest.fixture(scope="module")
def fmi3(fmus):
    """Every FMI 3.0 FMU, and the FMI 2.0 twins, by modelIdentifier."""
    out = fmus["dir"]
    built = {"FingerPlant": fmus["plant"], "BacksteppingController": fmus["controller"]}
    for name in FMUS3:
        built[name] = build_fmu3(name, out)
    return _Built(out, built)


PYTHON3 = ["FingerPlant3", "BacksteppingController3"]
NATIVE3 = ["FingerPlantNative3", "BacksteppingControllerNative3"]
ALL3 = PYTHON3 + NATIVE3


def _need(fmi3: dict, name: str) -> Path:
    if name not in fmi3:
        pytest.skip("no C compiler")
    return fmi3[name]


# --- modelDescriptions ----------------------------------------------------------------------

@pytest.mark.parametrize("name", ALL3)
def test_validate_fmu_finds_no_problem(fmi3, name):
    assert validate_fmu(str(_need(fmi3, name))) == []


@pytest.mark.skipif(shutil.which("fmutool") is None, reason="fmu-manipulation-toolbox not installed")
@pytest.mark.parametrize("name", ALL3)
def test_fmutool_finds_them_compliant_with_fmi3(fmi3, name):
    """The FMU Manipulation Toolbox's schema and semantic checks against FMI 3.0."""
    r = subprocess.run(["fmutool", "-input", str(_need(fmi3, name)), "-check"],
                       capture_output=True, text=True, timeout=120)
    out = r.stdout + r.stderr
    assert r.returncode == 0, out
    assert "compliant with FMI-3.0" in out and "No semantic error against the FMI-3 standard" in out
    assert "ERROR" not in out


@pytest.mark.parametrize("name", ALL3)
def test_the_description_is_the_fmi2_twins_variable_by_variable(fmi3, name):
    """Same names, value references, causality, variability, initial, units and display
    units, bounds, starts, descriptions, output and initial dependencies, experiment and
    log categories; Real/Integer as Float64/Int32; time as the independent variable."""
    fmu = _need(fmi3, name)
    md3 = read_model_description(str(fmu))
    md2 = read_model_description(str(fmi3[name[:-1]]))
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


def test_the_instantiation_token_follows_from_the_sources(fmi3, tmp_path):
    """Two builds of the same sources: the same modelDescription (no build time)."""
    if not HAS_CC:
        pytest.skip("no C compiler")
    a = build_native3(tmp_path / "a", NATIVE3[0], win64=False)
    b = build_native3(tmp_path / "b", NATIVE3[0], win64=False)
    read = [read_model_description(str(p)) for p in (a, b)]
    assert read[0].instantiationToken == read[1].instantiationToken
    assert read[0].instantiationToken != read_model_description(str(fmi3[NATIVE3[1]])).instantiationToken
    xml = model_description3("X", PLANT_VARIABLES, "d", "{t}", "g", native=True)
    assert xml == model_description3("X", PLANT_VARIABLES, "d", "{t}", "g", native=True)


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


@pytest.mark.parametrize("scenario", ["step", "cubic"])
@pytest.mark.parametrize("pair", [("FingerPlant", "BacksteppingController"),
                                  ("FingerPlantNative", "BacksteppingControllerNative")],
                         ids=["pythonfmu3", "native"])
def test_each_fmi3_pair_equals_its_fmi2_twin_bit_for_bit(fmi3, tmp_path, scenario, pair):
    """10 s of both scenarios, every output of both FMUs at every point: no difference at
    all (the same model code runs the same operations; only the FMI layer differs)."""
    plant, controller = pair
    twin3 = [_need(fmi3, fmi3_name(n)) for n in pair]
    a = _loop(fmi3[plant], fmi3[controller], scenario, tmp_path / "2")
    b = _loop(*twin3, scenario, tmp_path / "3")
    assert len(a) == len(b) == 1001
    assert a == b
    assert max(abs(r[1]) for r in a) > 0.5  # the loop moved the finger (1.05 rad for the step)


@pytest.mark.parametrize("scenario", ["step", "cubic"])
def test_the_master_runs_fmi3_and_mixed_pairs_as_the_fmi2_pair(fmi3, scenario):
    """cosim's master on FMI 3.0 FMUs (cosim/master/fmi3.py) and on a mixture of versions gives
    the FMI 2.0 pair's recording bit for bit; pythonfmu and pythonfmu3 FMUs share one
    interpreter in this process."""
    pairs = [("FingerPlant3", "BacksteppingController3"), ("FingerPlant", "BacksteppingController3"),
             ("FingerPlant3", "BacksteppingController")]
    if HAS_CC:
        pairs += [("FingerPlantNative3", "BacksteppingControllerNative3"),
                  ("FingerPlantNative3", "BacksteppingController"),
                  ("FingerPlant3", "BacksteppingControllerNative")]
    ref = run_scenario(fmi3["FingerPlant"], fmi3["BacksteppingController"], scenario, 2, echo=None)
    assert ref.result.status == "ok"
    for plant, controller in pairs:
        run = run_scenario(fmi3[plant], fmi3[controller], scenario, 2, echo=None)
        assert run.result.status == "ok", (plant, controller, run.result.message)
        assert _same(run.result.recorder.rows, ref.result.recorder.rows), (plant, controller)


# --- FMI 3.0 state machine ------------------------------------------------------------------
# This test's own statement of the FMI 3.0 co-simulation state machine (FMI 3.0, section
# 4.2 and the function tables of 3.2): no configuration mode (no structural parameters),
# no event mode (hasEventMode false), no clocks. FMI 3.0 has no "step failed" state: after
# a discarded step with terminateSimulation = true the FMU is still in step mode, and these
# FMUs then allow only what the host needs to end (get, terminate, reset).

STATES = ("instantiated", "initialization mode", "step mode", "step mode after a discarded step",
          "terminated", "error")
_GET = {"initialization mode", "step mode", "step mode after a discarded step", "terminated",
        "error"}
_SET = {"instantiated", "initialization mode", "step mode"}
FMI3_TABLE: dict[str, set[str]] = {
    "fmi3EnterInitializationMode": {"instantiated"},
    "fmi3ExitInitializationMode": {"initialization mode"},
    "fmi3DoStep": {"step mode"},
    "fmi3Terminate": {"step mode", "step mode after a discarded step"},
    "fmi3Reset": set(STATES),
    "fmi3GetFloat64": _GET,
    "fmi3GetInt32": _GET,
    "fmi3GetBoolean": _GET,
    "fmi3SetFloat64(input)": _SET,
    "fmi3SetFloat64(fixed parameter)": {"instantiated", "initialization mode"},
    "fmi3SetFloat64(tunable parameter)": _SET,
    "fmi3SetInt32(fixed parameter)": {"instantiated", "initialization mode"},
    "fmi3SetBoolean(fixed parameter)": {"instantiated", "initialization mode"},
    "fmi3GetFMUState": set(STATES),
    "fmi3SetDebugLogging": set(STATES),
    "fmi3EnterConfigurationMode": {"instantiated", "step mode"},  # with structural parameters
    "fmi3ExitConfigurationMode": set(),  # only in configuration mode
    "fmi3EnterEventMode": set(),  # only with event mode
    "fmi3EnterStepMode": set(),  # only from event mode
    "fmi3UpdateDiscreteStates": set(),
    "fmi3GetOutputDerivatives": {"step mode", "step mode after a discarded step", "terminated",
                                 "error"},
    "fmi3GetDirectionalDerivative": _GET,
}
# allowed, but not offered by the native FMUs (their capability flags say so; FMU state
# they offer: tests/test_native_fmu_state.py)
NATIVE_REFUSED = {
    "fmi3EnterConfigurationMode": "is not supported (the FMU has no structural parameters)",
    "fmi3GetOutputDerivatives": "is not supported (maxOutputDerivativeOrder is 0)",
    "fmi3GetDirectionalDerivative": "is not supported (providesDirectionalDerivatives is false)",
}
# pythonfmu3 answers these itself, without the slave (and without checking the state)
PYTHONFMU3_OWN = {"fmi3SetDebugLogging", "fmi3EnterConfigurationMode", "fmi3ExitConfigurationMode",
                  "fmi3EnterEventMode", "fmi3EnterStepMode", "fmi3UpdateDiscreteStates",
                  "fmi3GetOutputDerivatives", "fmi3GetDirectionalDerivative"}

# Per FMU: an input and a value, an output, a fixed parameter, a Boolean or Int32 variable,
# and a tunable parameter (or None)
KINDS = {
    "FingerPlant3": ("E", 1.0, "theta1", "m1", ("Boolean", "start_at_equilibrium"), "theta1_limit"),
    "BacksteppingController3": ("theta1", 0.1, "E", "lambda", ("Int32", "law"), None),
}
KINDS["FingerPlantNative3"] = KINDS["FingerPlant3"]
KINDS["BacksteppingControllerNative3"] = KINDS["BacksteppingController3"]


def _status(call: Callable[[], object]) -> int:
    try:
        call()
    except FMICallException as exc:
        return exc.status
    return 0


def _reach(s: Slave3, state: str) -> None:
    """Bring a fresh instance into state with allowed calls only."""
    if state == "instantiated":
        return
    if state == "error":
        s.fmu.setFloat64([s.vr("m1")], [-1.0])
    s.fmu.enterInitializationMode(startTime=0.0)
    if state == "initialization mode":
        return
    if state == "error":
        assert _status(s.fmu.exitInitializationMode) == 3
        return
    s.fmu.exitInitializationMode()
    if state == "step mode after a discarded step":
        assert _status(lambda: s.fmu.doStep(0.0, -0.01)) == 2  # a step <= 0: discarded
    elif state == "terminated":
        s.fmu.terminate()


def _calls(s: Slave3, name: str) -> dict[str, Callable[[], object]]:
    inp, value, out, fixed, (other_type, other), tunable = KINDS[name]
    calls = {
        "fmi3EnterInitializationMode": lambda: s.fmu.enterInitializationMode(startTime=0.0),
        "fmi3ExitInitializationMode": s.fmu.exitInitializationMode,
        "fmi3DoStep": lambda: s.fmu.doStep(0.0, 0.01),
        "fmi3Terminate": s.fmu.terminate,
        "fmi3Reset": s.fmu.reset,
        "fmi3GetFloat64": lambda: s.fmu.getFloat64([s.vr(out)]),
        f"fmi3Get{other_type}": lambda: getattr(s.fmu, f"get{other_type}")([s.vr(other)]),
        "fmi3SetFloat64(input)": lambda: s.fmu.setFloat64([s.vr(inp)], [value]),
        "fmi3SetFloat64(fixed parameter)": lambda: s.fmu.setFloat64([s.vr(fixed)], [0.06]),
        f"fmi3Set{other_type}(fixed parameter)":
            lambda: getattr(s.fmu, f"set{other_type}")([s.vr(other)], [1]),
        "fmi3GetFMUState": s.fmu.getFMUState,
        "fmi3SetDebugLogging": lambda: s.fmu.setDebugLogging(True, []),
        "fmi3EnterConfigurationMode": s.fmu.enterConfigurationMode,
        "fmi3ExitConfigurationMode": s.fmu.exitConfigurationMode,
        "fmi3EnterEventMode": s.fmu.enterEventMode,
        "fmi3EnterStepMode": s.fmu.enterStepMode,
        "fmi3UpdateDiscreteStates": s.fmu.updateDiscreteStates,
        "fmi3GetOutputDerivatives": lambda: s.fmu.getOutputDerivatives([s.vr(out)], [1]),
        "fmi3GetDirectionalDerivative":
            lambda: s.fmu.getDirectionalDerivative([s.vr(out)], [s.vr(inp)], [1.0]),
    }
    if tunable:
        calls["fmi3SetFloat64(tunable parameter)"] = lambda: s.fmu.setFloat64([s.vr(tunable)], [2.0])
    return calls


def _labels(name: str) -> list[str]:
    _, _, _, _, (other_type, _), tunable = KINDS[name]
    labels = ["fmi3EnterInitializationMode", "fmi3ExitInitializationMode", "fmi3DoStep",
              "fmi3Terminate", "fmi3Reset", "fmi3GetFloat64", f"fmi3Get{other_type}",
              "fmi3SetFloat64(input)", "fmi3SetFloat64(fixed parameter)",
              f"fmi3Set{other_type}(fixed parameter)", "fmi3GetFMUState", "fmi3SetDebugLogging",
              "fmi3EnterConfigurationMode", "fmi3ExitConfigurationMode", "fmi3EnterEventMode",
              "fmi3EnterStepMode", "fmi3UpdateDiscreteStates", "fmi3GetOutputDerivatives",
              "fmi3GetDirectionalDerivative"]
    if tunable:
        labels.append("fmi3SetFloat64(tunable parameter)")
    if name in PYTHON3:
        labels = [lb for lb in labels if lb not in PYTHONFMU3_OWN]
    return labels


def _expected_words(name: str, label: str, state: str) -> str:
    function = label.split("(")[0]
    if label.endswith("(fixed parameter)") and state == "step mode":
        var = KINDS[name][3] if label.startswith("fmi3SetFloat64") else KINDS[name][4][1]
        return f"{function}: parameter {var} is fixed: it cannot be set in state step mode"
    return f"{function} is not allowed in state {state}"


# An allowed call in each state, to show a refused call left the state as it was
_STILL_THERE = {
    "instantiated": lambda s: s.fmu.enterInitializationMode(startTime=0.0),
    "initialization mode": lambda s: s.fmu.exitInitializationMode(),
    "step mode": lambda s: s.fmu.doStep(0.0, 0.01),
    "step mode after a discarded step": lambda s: s.fmu.terminate(),
    "terminated": lambda s: s.fmu.getFloat64([1]),
    "error": lambda s: s.fmu.reset(),
}

CASES = [(name, state, label) for name in ALL3 for state in STATES for label in _labels(name)
         if not (state == "error" and name in PYTHON3)]  # pythonfmu3: Fatal, no error state


@pytest.mark.parametrize(("name", "state", "label"), CASES,
                         ids=[f"{n}-{s.replace(' ', '_')}-{lb}" for n, s, lb in CASES])
def test_every_function_in_every_state(fmi3, name, state, label):
    s = Slave3(str(_need(fmi3, name)), name, None)
    try:
        _reach(s, state)
        before = len(s.log)
        status = _status(_calls(s, name)[label])
        new = [e.message for e in s.log[before:]]
        allowed = state in FMI3_TABLE[label]
        native = name in NATIVE3
        if allowed and native and label in NATIVE_REFUSED:
            assert status == 3 and any(NATIVE_REFUSED[label] in m for m in new), (status, new)
        elif allowed:
            assert status in (0, 1), (status, new)
        else:
            # fmi3Error from the native FMUs and from pythonfmu3's fmi3DoStep (a step result
            # can carry any status); pythonfmu3 turns any other refusal into fmi3Fatal
            assert status == (3 if native or label == "fmi3DoStep" else 4), new
            words = _expected_words(name, label, state)
            assert any(words in m for m in new), (words, new)
            if native or label == "fmi3DoStep":  # nothing changed: go on as before
                assert _status(lambda: _STILL_THERE[state](s)) in (0, 1), s.messages()
        assert not any(PY_EXCEPTION.search(e.message) for e in s.log), [e.message for e in s.log]
    finally:
        s.close()


@pytest.mark.parametrize("name", ALL3)
@pytest.mark.parametrize(("t", "h", "words"), [
    (0.5, 0.01, "currentCommunicationPoint = 0.5 but the FMU is at t = 0.0"),
    (0.0, 0.0, "communicationStepSize = 0.0 must be > 0"),
    (0.0, -0.01, "communicationStepSize = -0.01 must be > 0"),
    (0.0, math.inf, "communicationStepSize = inf must be > 0"),
], ids=["wrong-time", "zero-step", "negative-step", "infinite-step"])
def test_a_discarded_step_asks_to_terminate_with_the_fmi2_words(fmi3, name, t, h, words):
    """fmi3Discard, terminateSimulation true, lastSuccessfulTime the step's start; the
    words of the FMI 2.0 twins; fmi3DoStep is refused after it (fmi3Error)."""
    s = Slave3(str(_need(fmi3, name)), name, None)
    try:
        _reach(s, "step mode")
        s.fmu.doStep(0.0, 0.01)  # now at t = 0.01
        step = s.stepper()
        start = t + 0.01 if t else 0.01
        with pytest.raises(FMICallException) as exc:
            step(start, h)
        assert exc.value.status == 2
        event, terminate, early, last = s.last_step
        # the native FMU's own clock; pythonfmu3 answers lastSuccessfulTime itself, with the
        # currentCommunicationPoint it was given (as pythonfmu does fmi2LastSuccessfulTime)
        assert terminate and not event and not early
        assert last == (0.01 if name in NATIVE3 else start)
        expected = words.replace("0.5 but", "0.51 but").replace("t = 0.0", "t = 0.01") \
            if t else words
        assert any(expected in e.message for e in s.log), s.messages()
        assert _status(lambda: s.fmu.doStep(0.01, 0.01)) == 3
        assert "fmi3DoStep is not allowed in state step mode after a discarded step" in s.log[-1].message
        s.fmu.terminate()
    finally:
        s.close()


@pytest.mark.parametrize("name", ALL3)
@pytest.mark.parametrize(("call", "words"), [
    (lambda s: s.fmu.getFloat64([987654]), "fmi3GetFloat64: no variable has value reference 987654"),
    (lambda s: s.fmu.setFloat64([s.vr(KINDS[s.name][2])], [1.0]), "is an output: it cannot be set"),
    (lambda s: s.fmu.getFloat64([s.vr(KINDS[s.name][4][1])]), "is of type"),
    (lambda s: s.fmu.setFloat64([s.vr("time")], [1.0]),
     "fmi3SetFloat64: time is the independent variable: it cannot be set"),
    (lambda s: s.fmu.getInt32([s.vr("time")]),
     "fmi3GetInt32: time (value reference {time}) is of type Float64, not Int32"),
    (lambda s: s.fmu.getInt64([s.vr(KINDS[s.name][2])]), "is of type Float64, not Int64"),
], ids=["unknown-vr", "write-output", "wrong-type", "set-time", "time-as-int", "no-int64"])
def test_wrong_variables_are_named_in_words(fmi3, name, call, words):
    s = Slave3(str(_need(fmi3, name)), name, None)
    try:
        _reach(s, "step mode")
        assert s.fmu.getFloat64([s.vr("time")]) == [0.0]
        status = _status(lambda: call(s))
        assert status == (3 if name in NATIVE3 else 4)
        words = words.format(time=s.vr("time"))
        assert any(words in e.message for e in s.log), s.messages()
        assert not any(PY_EXCEPTION.search(e.message) for e in s.log), s.messages()
    finally:
        s.close()


@pytest.mark.parametrize("name", NATIVE3)
def test_native_nvalues_time_and_logging_categories(fmi3, name):
    """nValues must match the scalar value references; time reads the FMU's clock; loggingOn
    and fmi3SetDebugLogging switch categories and an unknown one is refused."""
    from fmpy.fmi3 import fmi3Float64, fmi3ValueReference

    s = Slave3(str(_need(fmi3, name)), name, None)
    try:
        _reach(s, "step mode")
        refs = (fmi3ValueReference * 2)(s.vr(KINDS[name][2]), s.vr("time"))
        values = (fmi3Float64 * 3)()
        assert s.fmu.dll.fmi3GetFloat64(s.fmu.component, refs, 2, values, 3) == 3
        assert "nValues = 3, but the 2 value references name scalars: nValues must be 2" \
            in s.log[-1].message
        s.fmu.doStep(0.0, 0.01)
        assert s.fmu.dll.fmi3GetFloat64(s.fmu.component, refs, 2, values, 2) == 0
        assert values[1] == 0.01
        s.fmu.setDebugLogging(False, [])
        n = len(s.log)
        state = s.fmu.getFMUState()
        s.fmu.setFMUState(state)  # says what it did, in logAll: off
        assert len(s.log) == n
        assert _status(lambda: s.fmu.doStep(0.5, 0.01)) == 2  # errors: said whatever is off
        assert [e.category for e in s.log[n:]] == ["logStatusError"]
        s.fmu.setDebugLogging(True, ["logAll"])
        s.fmu.setFMUState(state)  # back before the discarded step
        assert [(e.status, e.category) for e in s.log[n + 1:]] == [("OK", "logAll")]
        s.fmu.setDebugLogging(True, ["logStatusError"])
        assert _status(lambda: s.fmu.doStep(0.5, 0.01)) == 2
        assert _status(lambda: s.fmu.doStep(0.01, 0.01)) == 3
        assert [e.category for e in s.log[n + 2:]] == ["logStatusError"] * 2
        assert _status(lambda: s.fmu.setDebugLogging(True, ["logNoSuchThing"])) == 3
        assert "unknown log category 'logNoSuchThing'" in s.log[-1].message
    finally:
        s.close()


def test_native_refuses_event_mode_and_a_wrong_token(fmi3, tmp_path):
    fmu = _need(fmi3, NATIVE3[0])
    md = read_model_description(str(fmu))
    messages = []
    for token, event_mode, words in [
        ("{wrong}", False, "the instantiation token does not match the modelDescription's"),
        (md.instantiationToken, True, "eventModeUsed is true, but the FMU has no event mode"),
    ]:
        f = FMU3Slave(guid=token, unzipDirectory=extract(str(fmu), str(tmp_path / str(event_mode))),
                      modelIdentifier=NATIVE3[0], instanceName="x")
        with pytest.raises(Exception, match="Failed to instantiate"):
            f.instantiate(eventModeUsed=event_mode,
                          logMessage=lambda env, st, cat, msg: messages.append(msg.decode()))
        assert any(words in m for m in messages), messages


# --- bad parameters: the contract's cases, FMI 3.0 statuses, the same words ----------------

def _exit_init(fmu: Path, name: str, case: Case) -> tuple[int, Slave3]:
    s = Slave3(str(fmu), name, None)
    s.set_start_values({case.name: case.value})
    s.fmu.enterInitializationMode(startTime=0.0)
    return _status(s.fmu.exitInitializationMode), s


PARAMETER_CASES = [(n, c) for n in ALL3 for c in
                   (PLANT_RULE_CASES if n.startswith("FingerPlant") else CONTROLLER_RULE_CASES)]


@pytest.mark.parametrize(("name", "case"), PARAMETER_CASES,
                         ids=[f"{n}-{c.id}" for n, c in PARAMETER_CASES])
def test_bad_parameters_answer_with_the_fmi2_words(fmi3, name, case):
    """fmi3Error from the native FMUs, fmi3Fatal from pythonfmu3 (a slave that raises), and
    the words of tests/contract_cases.py, as the FMI 2.0 twins say them."""
    status, s = _exit_init(_need(fmi3, name), name, case)
    try:
        if case.words is None:
            assert status == 0, s.messages()
            return
        assert status == (3 if name in NATIVE3 else 4)
        expected = f"parameter {case.name} = {case.value!r} {case.words}"
        errors = [e.message for e in s.log if e.category == "logStatusError"]
        assert any(expected in m for m in errors), (expected, errors)
    finally:
        s.close()


# --- FMU state of the pythonfmu3 twins --------------------------------------------------------

@pytest.mark.parametrize("name", PYTHON3)
def test_fmu_state_restores_and_serializes_bit_for_bit(fmi3, name):
    """Saved at 2 s, run to 4 s, restored, run again: the same outputs; serialized,
    deserialized into a fresh instance, continued: the same outputs."""
    inp, value, out = KINDS[name][:3]

    def run(s: Slave3, t0: float, n: int) -> list[float]:
        outs = []
        for k in range(n):
            s.fmu.setFloat64([s.vr(inp)], [value * math.sin(t0 + k * 0.01)])
            s.fmu.doStep(t0 + k * 0.01, 0.01)
            outs += s.fmu.getFloat64([u.variable.valueReference for u in s.md.outputs])
        return outs

    s = Slave3(str(fmi3[name]), name, None)
    other = Slave3(str(fmi3[name]), name + "2", None)
    try:
        _reach(s, "step mode")
        run(s, 0.0, 200)
        state = s.fmu.getFMUState()
        first = run(s, 2.0, 200)
        s.fmu.setFMUState(state)
        assert run(s, 2.0, 200) == first
        s.fmu.setFMUState(state)
        blob = s.fmu.serializeFMUState(state)
        s.fmu.freeFMUState(state)
        _reach(other, "step mode")
        restored = other.fmu.deserializeFMUState(blob)
        other.fmu.setFMUState(restored)
        assert run(other, 2.0, 200) == first
        other.fmu.freeFMUState(restored)
    finally:
        s.close()
        other.close()


# --- pythonfmu3's reference counts ---------------------------------------------------------------

_HOST = textwrap.dedent("""
    import ctypes, gc, json, sys
    from cosim.master.fmi3 import Slave3
    from fmpy.fmi1 import FMICallException

    fmu, mode, n = sys.argv[1], sys.argv[2], int(sys.argv[3])

    def slave_class():
        # the class pythonfmu3 instantiates: the entry point's, deriving from slaves3's
        return next(m.FingerPlant3 for name, m in sys.modules.items()
                    if name.startswith("_fingerplant3_") and name.endswith("_slave"))

    refs = []
    for k in range(n):
        s = Slave3(fmu, f"x{k}", None)
        if k == 0 and mode == "uncompensated":
            # the slave's package inside the FMU: take raise_in_fmu's extra reference to the
            # class away (those to the instance and its queue stay: without them the process
            # dies of their double release before the counts can be read)
            mod = next(m for name, m in sys.modules.items() if name.endswith(".contract")
                       and name.startswith("_fingerplant3_"))
            def uncompensated(slave, exc):
                slave.host_log.deliver(slave.log_queue)
                for obj in (slave, slave.log_queue):
                    ctypes.pythonapi.Py_IncRef(ctypes.py_object(obj))
                raise exc
            mod.raise_in_fmu = uncompensated
        if mode == "instances":
            s.fmu.enterInitializationMode(startTime=0.0)
            s.fmu.exitInitializationMode()
            s.fmu.doStep(0.0, 0.01)
        else:
            s.fmu.setFloat64([s.vr("m1")], [-1.0])
            s.fmu.enterInitializationMode(startTime=0.0)
            try:
                s.fmu.exitInitializationMode()
                raise SystemExit("exitInitializationMode accepted m1 = -1")
            except FMICallException as exc:
                assert exc.status == 4
            assert any("parameter m1 = -1.0 must be > 0" in e.message for e in s.log), s.log
        s.close()
        gc.collect()  # instances in reference cycles hold the class until collected
        refs.append(sys.getrefcount(slave_class()))
    print(json.dumps(refs))
""")


def _run_host(fmu: Path, mode: str, n: int) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", _HOST, str(fmu), mode, str(n)],
                          capture_output=True, text=True, timeout=300)


def _host(fmu: Path, mode: str, n: int) -> list[int]:
    """The slave class's reference count after each of n instances (mode "instances") or
    failed initializations ("compensated", "uncompensated") in a fresh process."""
    r = _run_host(fmu, mode, n)
    assert r.returncode == 0, r.stdout + r.stderr
    return json.loads(r.stdout.splitlines()[-1])


def test_pythonfmu3_creates_instances_again_and_again(fmi3):
    """pythonfmu 0.7.0 freed the slave module's namespace at the second instance; pythonfmu3
    0.3.4's loader does not (the entry point takes no extra reference): 60 instances, and
    the slave class's reference count is the same after each."""
    refs = _host(fmi3["FingerPlant3"], "instances", 60)
    assert len(refs) == 60 and len(set(refs[1:])) == 1, refs


def test_pythonfmu3_survives_repeated_failed_initializations(fmi3):
    """60 failed initializations in a row, each message in the log, the class's reference
    count the same after each: raise_in_fmu's extra references balance pythonfmu3's."""
    refs = _host(fmi3["FingerPlant3"], "compensated", 60)
    assert len(refs) == 60 and len(set(refs[1:])) == 1, refs


def test_without_the_compensation_pythonfmu3_loses_a_reference_per_failure(fmi3):
    """The fault is pythonfmu3 0.3.4's, as pythonfmu 0.7.0's: with raise_in_fmu's extra
    reference to the class taken away, every failed initialization releases the slave
    class once more than it took it (the process would die once the count reaches zero).
    If a pythonfmu3 release fixes it, this test fails, and raise_in_fmu must then stop
    compensating for pythonfmu3."""
    compensated = _host(fmi3["FingerPlant3"], "compensated", 1)
    once = _run_host(fmi3["FingerPlant3"], "uncompensated", 1)
    if once.returncode == 0:  # Python 3.11 here: one failure shows the lost reference
        assert json.loads(once.stdout.splitlines()[-1]) == [compensated[0] - 1], once.stdout
    # the class has few references: within a few failures it is freed and the process dies
    # (on Python 3.13 here at the first one, when the instance is collected)
    r = _run_host(fmi3["FingerPlant3"], "uncompensated", 6)
    assert r.returncode != 0, r.stdout


# --- the native FMI 3.0 sources -------------------------------------------------------------------

@pytest.mark.parametrize(("cc", "target"), [("gcc", "linux64"), ("clang", "linux64"),
                                            ("x86_64-w64-mingw32-gcc", "win64")])
@pytest.mark.parametrize("name", NATIVE3)
def test_fmi3_sources_compile_without_warnings(tmp_path, cc, target, name):
    """fmi3_glue.c, glue.c and the model files: -Wall -Wextra -pedantic -Werror."""
    import fmpy

    from cosim.build.cheader import config_header
    from cosim.build.native import FMI3_HEADERS, NATIVE_DIR, compile_native

    if shutil.which(cc) is None:
        pytest.skip(f"{cc} is not installed (.ci/run installs it)")
    spec = NATIVE3_FMUS[name]
    for f in spec.sources + spec.headers:
        shutil.copy2(NATIVE_DIR / f, tmp_path / f)
    for h in FMI3_HEADERS:
        shutil.copy2(Path(fmpy.__file__).parent / "c-code" / h, tmp_path / h)
    (tmp_path / "config.h").write_text(config_header(spec.variables, "{token}", spec.data_header))
    compile_native(tmp_path, tmp_path / ("lib.dll" if target == "win64" else "lib.so"), cc, target,
                   spec.sources)


def test_fmpy_compile_rebuilds_the_fmi3_binary_from_sources(fmi3, tmp_path):
    """sources/buildDescription.xml is enough for fmpy compile (CMake); the rebuilt plant
    gives the shipped binary's trajectory exactly."""
    from fmpy import simulate_fmu

    native = _need(fmi3, NATIVE3[0])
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


@pytest.mark.parametrize("name", NATIVE3)
def test_the_native_binaries_export_every_fmi3_function(fmi3, name, tmp_path):
    """All 75 functions of fmi3Functions.h (a host resolves them all at load, as fmpy does);
    the win64 DLL, linked with -static-libgcc, needs only system DLLs."""
    fmu = _need(fmi3, name)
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


@pytest.mark.parametrize("equilibrium", [True, False])
def test_int32_and_boolean_variables_are_recorded_as_the_fmi2_pairs(fmi3, equilibrium):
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
        with loaded({PLANT: str(fmi3[plant]), CONTROLLER: str(fmi3[controller])}, echo=None) as s:
            master = Master(s, loop_connections({}), 0.01, 0.0, 0.2)
            result = master.run(record, Recorder(columns), start, output_interval=4)
        assert result.status == "ok", result.message
        data.append(result.recorder.data)
    assert data[1].dtype == data[0].dtype
    assert data[1].dtype["plant.start_at_equilibrium"] == np.bool_
    assert (data[1]["plant.start_at_equilibrium"] == equilibrium).all()
    assert (data[1]["controller.law"] == 2).all()
    assert data[1].tobytes() == data[0].tobytes()


@pytest.mark.parametrize("name", ALL3)
def test_start_time_reaches_the_native_twins_and_the_first_step_starts_pythonfmu3s(fmi3, name):
    """fmi3EnterInitializationMode(startTime = 5): the native twins start their clock there;
    pythonfmu3 0.3.4 does not pass startTime to the slave, which takes the first step's
    currentCommunicationPoint as its start time (docs/hosts.md) and says so in a debug
    message."""
    s = Slave3(str(_need(fmi3, name)), name, None)
    try:
        s.fmu.enterInitializationMode(startTime=5.0)
        s.fmu.exitInitializationMode()
        assert _status(lambda: s.fmu.doStep(5.0, 0.01)) == 0, s.messages()
        assert s.fmu.getFloat64([s.vr("time")]) == [5.01]
        if name not in NATIVE3:
            assert any("currentCommunicationPoint = 5.0 is taken as the start time" in e.message
                       and e.status == "OK" for e in s.log), s.messages()
        # only the first step: a wrong point afterwards is still discarded with both values
        assert _status(lambda: s.fmu.doStep(7.0, 0.01)) == 2
        assert "currentCommunicationPoint = 7.0" in s.log[-1].message
    finally:
        s.close()


# --- a C host with no Python: loop_host3.c, on Linux and under Wine --------------------------

HOST_DIR = Path(__file__).parent / "host"
WINE = shutil.which("wine64") or next(
    (p for p in ("/usr/lib/wine/wine64",) if Path(p).is_file()), None)


def _host_args(fmus: list[Path], tmp: Path, prefix: str = "") -> list[str]:
    args = []
    mds = [read_model_description(str(f)) for f in fmus]
    for fmu, md, which in zip(fmus, mds, ("plant", "controller")):
        d = extract(str(fmu), str(tmp / which))
        token = md.instantiationToken if md.fmiVersion == "3.0" else md.guid
        args += [prefix + str(d), md.coSimulation.modelIdentifier, token]
    args.append("1000")
    for md in mds:
        vr = {v.name: v.valueReference for v in md.modelVariables}
        args += [str(vr[n]) for n in ("theta1", "omega1", "tau_a", "E")]
    return args


def _c_host(source: str, tmp: Path, win: bool = False) -> Path:
    import fmpy

    headers = Path(fmpy.__file__).parent / "c-code"
    if win:
        exe = tmp / f"{source}.exe"
        subprocess.run(["x86_64-w64-mingw32-gcc", "-std=c99", "-O1", "-static", f"-I{headers}",
                        "-o", str(exe), str(HOST_DIR / f"{source}.c")], check=True)
        return exe
    cc = shutil.which("cc") or shutil.which("gcc")
    exe = tmp / source
    subprocess.run([cc, "-std=c99", "-O1", f"-I{headers}", "-o", str(exe),
                    str(HOST_DIR / f"{source}.c"), "-ldl"], check=True)
    return exe


def test_a_c_host_runs_the_fmi3_native_pair_as_the_fmi2_one(fmi3, tmp_path):
    """loop_host3.c (fmi3 calls, nValues, fmi3DoStep's out-arguments checked at every step)
    on the FMI 3.0 native pair prints what loop_host.c prints for the FMI 2.0 pair, with no
    Python in the process."""
    pair3 = [_need(fmi3, n) for n in NATIVE3]
    pair2 = [fmi3["FingerPlantNative"], fmi3["BacksteppingControllerNative"]]
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PYTHON", "LD_PRELOAD"))}
    r3 = subprocess.run([str(_c_host("loop_host3", tmp_path)), *_host_args(pair3, tmp_path / "3")],
                        capture_output=True, text=True, timeout=120, env=env)
    r2 = subprocess.run([str(_c_host("loop_host", tmp_path)), *_host_args(pair2, tmp_path / "2")],
                        capture_output=True, text=True, timeout=120, env=env)
    assert r3.returncode == 0 and r2.returncode == 0, r3.stderr + r2.stderr
    lines = r3.stdout.splitlines()
    assert lines[0] == "python: absent" and len(lines) == 1002
    assert r3.stdout == r2.stdout


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("x86_64-w64-mingw32-gcc") is None or WINE is None,
                    reason="mingw-w64 or wine64 not installed (.ci/run installs both)")
def test_the_fmi3_win64_binaries_run_the_loop_under_wine(fmi3, tmp_path):
    pair3 = [_need(fmi3, n) for n in NATIVE3]
    linux = subprocess.run([str(_c_host("loop_host3", tmp_path)), *_host_args(pair3, tmp_path / "l")],
                           capture_output=True, text=True, timeout=120, check=True)
    env = dict(os.environ, WINEDEBUG="-all", WINEPREFIX=str(tmp_path / "wineprefix"))
    win = subprocess.run([WINE, str(_c_host("loop_host3", tmp_path, win=True)),
                          *_host_args(pair3, tmp_path / "w", "Z:")],
                         capture_output=True, text=True, timeout=300, env=env)
    assert win.returncode == 0, win.stderr[-2000:]

    def rows(out: str) -> list[list[float]]:
        return [[float(v) for v in ln.split()[1:]] for ln in out.splitlines()[1:]]

    assert win.stdout.splitlines()[0] == "python: absent"
    lrows, wrows = rows(linux.stdout), rows(win.stdout)
    assert len(wrows) == len(lrows) == 1001
    # the Windows C runtime's sin, cos, exp and pow may round differently in the last bit
    worst = max(abs(a - b) for ra, rb in zip(lrows, wrows) for a, b in zip(ra, rb))
    assert worst <= 1e-12, worst


@pytest.mark.parametrize(("categories", "delivered"), [
    ([], True), (["logStatusError"], True), (["logStatusWarning"], True)])
def test_pythonfmu3_messages_before_a_raise_reach_the_host_whatever_the_categories(
        fmi3, categories, delivered):
    """The refusal's words reach the host (pythonfmu3_fixes.HostLog3 on x86-64 Linux, the
    wrapper elsewhere) whatever categories fmi3SetDebugLogging named: errors and warnings
    always go (the categories filter only the status OK messages)."""
    s = Slave3(str(fmi3["FingerPlant3"]), "p", None)
    try:
        if categories:
            s.fmu.setDebugLogging(True, categories)
        s.fmu.setFloat64([s.vr("m1")], [-1.0])
        s.fmu.enterInitializationMode(startTime=0.0)
        assert _status(s.fmu.exitInitializationMode) == 4
        words = [e for e in s.log if "parameter m1 = -1.0 must be > 0" in e.message
                 and e.category == "logStatusError"]  # (pythonfmu3's own Fatal has category "")
        assert bool(words) is delivered, s.messages()
        assert not any(PY_EXCEPTION.search(e.message) for e in s.log), s.messages()
    finally:
        s.close()
