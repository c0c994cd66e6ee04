"""FMI 3.0's co-simulation state machine on the four FMI 3.0 FMUs: every function in every
state against the standard's table, discarded steps, wrong variables and bad parameters
answered with the FMI 2.0 twins' words (the harness both versions share:
tests/fmi_state_tables.py).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path

import pytest
from contract_cases import CONTROLLER_RULE_CASES, PLANT_RULE_CASES, Case
from fmi_state_tables import (
    CONTROLLER,
    FMI3,
    PLANT,
    Expected,
    check_call,
    check_refused,
    common_calls,
    common_labels,
    expected_words,
    status_of,
)
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi3 import FMU3Slave
from twins import ALL3, NATIVE3, PYTHON3, by_name, is_native

from cosim.master.fmi3 import Slave3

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
# but the native plant offers its partial derivatives (tests/test_directional_derivatives.py)
PLANT_OFFERS = {"FingerPlantNative3": {"fmi3GetDirectionalDerivative"}}

# pythonfmu3 answers these itself, without the slave (and without checking the state)
PYTHONFMU3_OWN = {"fmi3SetDebugLogging", "fmi3EnterConfigurationMode", "fmi3ExitConfigurationMode",
                  "fmi3EnterEventMode", "fmi3EnterStepMode", "fmi3UpdateDiscreteStates",
                  "fmi3GetOutputDerivatives", "fmi3GetDirectionalDerivative"}

# Per FMU: the variables the calls use
KINDS = {"FingerPlant3": PLANT, "BacksteppingController3": CONTROLLER,
         "FingerPlantNative3": PLANT, "BacksteppingControllerNative3": CONTROLLER}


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
        assert status_of(s.fmu.exitInitializationMode) == 3
        return
    s.fmu.exitInitializationMode()
    if state == "step mode after a discarded step":
        assert status_of(lambda: s.fmu.doStep(0.0, -0.01)) == 2  # a step <= 0: discarded
    elif state == "terminated":
        s.fmu.terminate()


def _calls(s: Slave3, name: str) -> dict[str, Callable[[], object]]:
    v = KINDS[name]
    return common_calls(s, v, FMI3) | {
        "fmi3EnterInitializationMode": lambda: s.fmu.enterInitializationMode(startTime=0.0),
        "fmi3ExitInitializationMode": s.fmu.exitInitializationMode,
        "fmi3EnterConfigurationMode": s.fmu.enterConfigurationMode,
        "fmi3ExitConfigurationMode": s.fmu.exitConfigurationMode,
        "fmi3EnterEventMode": s.fmu.enterEventMode,
        "fmi3EnterStepMode": s.fmu.enterStepMode,
        "fmi3UpdateDiscreteStates": s.fmu.updateDiscreteStates,
        "fmi3GetOutputDerivatives": lambda: s.fmu.getOutputDerivatives([s.vr(v.output)], [1]),
        "fmi3GetDirectionalDerivative":
            lambda: s.fmu.getDirectionalDerivative([s.vr(v.output)], [s.vr(v.input)], [1.0]),
    }


def _labels(name: str) -> list[str]:
    labels = ["fmi3EnterInitializationMode", "fmi3ExitInitializationMode",
              *common_labels(KINDS[name], FMI3),
              "fmi3EnterConfigurationMode", "fmi3ExitConfigurationMode", "fmi3EnterEventMode",
              "fmi3EnterStepMode", "fmi3UpdateDiscreteStates", "fmi3GetOutputDerivatives",
              "fmi3GetDirectionalDerivative"]
    if name in PYTHON3:
        labels = [lb for lb in labels if lb not in PYTHONFMU3_OWN]
    return labels


# An allowed call in each state, to show a refused call left the state as it was
_STILL_THERE = {
    "instantiated": lambda s: s.fmu.enterInitializationMode(startTime=0.0),
    "initialization mode": lambda s: s.fmu.exitInitializationMode(),
    "step mode": lambda s: s.fmu.doStep(0.0, 0.01),
    "step mode after a discarded step": lambda s: s.fmu.terminate(),
    "terminated": lambda s: s.fmu.getFloat64([1]),
    "error": lambda s: s.fmu.reset(),
}

CASES = [pytest.param(name, state, label, id=f"{name}-{state.replace(' ', '_')}-{label}",
                      marks=[pytest.mark.slow] if is_native(name) else [])
         for name in ALL3 for state in STATES for label in _labels(name)
         if not (state == "error" and name in PYTHON3)]  # pythonfmu3: Fatal, no error state


@pytest.mark.slow  # every FMU instance in every state: hundreds of instances
@pytest.mark.parametrize(("name", "state", "label"), CASES)
def test_every_function_in_every_state(fmu_named, name, state, label):
    s = Slave3(str(fmu_named(name)), name, None)
    try:
        _reach(s, state)
        native = name in NATIVE3
        # fmi3Error from the native FMUs and from pythonfmu3's fmi3DoStep (a step result can
        # carry any status); pythonfmu3 turns any other refusal into fmi3Fatal
        recovers = native or label == "fmi3DoStep"
        expected = Expected(allowed=state in FMI3_TABLE[label],
                            unsupported=(NATIVE_REFUSED.get(label) if native and
                                         label not in PLANT_OFFERS.get(name, ()) else None),
                            refused_status=3 if recovers else 4,
                            words=expected_words(KINDS[name], FMI3, label, state, "step mode"),
                            recovers=recovers)
        check_call(s, _calls(s, name)[label], expected, _STILL_THERE[state])
    finally:
        s.close()


@pytest.mark.parametrize("name", by_name(ALL3))
@pytest.mark.parametrize(("t", "h", "words"), [
    (0.5, 0.01, "currentCommunicationPoint = 0.5 but the FMU is at t = 0.0"),
    (0.0, 0.0, "communicationStepSize = 0.0 must be > 0"),
    (0.0, -0.01, "communicationStepSize = -0.01 must be > 0"),
    (0.0, math.inf, "communicationStepSize = inf must be > 0"),
], ids=["wrong-time", "zero-step", "negative-step", "infinite-step"])
def test_a_discarded_step_asks_to_terminate_with_the_fmi2_words(fmu_named, name, t, h, words):
    """fmi3Discard, terminateSimulation true, lastSuccessfulTime the step's start; the
    words of the FMI 2.0 twins; fmi3DoStep is refused after it (fmi3Error)."""
    s = Slave3(str(fmu_named(name)), name, None)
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
        assert status_of(lambda: s.fmu.doStep(0.01, 0.01)) == 3
        assert "fmi3DoStep is not allowed in state step mode after a discarded step" in s.log[-1].message
        s.fmu.terminate()
    finally:
        s.close()


@pytest.mark.parametrize("name", by_name(["FingerPlant3", "FingerPlantNative3"]))
def test_a_step_too_long_to_integrate_is_discarded_in_fmi3_words(fmu_named, name):
    """1e6 s in one fmi3DoStep: fmi3Discard, nothing integrated, and both FMI 3.0 plants
    name the FMI 3.0 function (the words of the FMI 2.0 twins with fmi3 for fmi2)."""
    s = Slave3(str(fmu_named(name)), name, None)
    try:
        _reach(s, "step mode")
        s.fmu.doStep(0.0, 0.01)
        with pytest.raises(FMICallException) as exc:
            s.stepper()(0.01, 1e6)
        assert exc.value.status == 2
        words = ("communicationStepSize = 1000000.0 s needs 200000000 inner steps, more than the "
                 "10000 one fmi3DoStep takes (at most 50 s): nothing integrated, the FMU stays at "
                 "t = 0.01 s")
        assert any(words in e.message for e in s.log), s.messages()
        assert not any("fmi2" in e.message for e in s.log), s.messages()
    finally:
        s.close()


@pytest.mark.parametrize("name", by_name(ALL3))
@pytest.mark.parametrize(("call", "words"), [
    (lambda s: s.fmu.getFloat64([987654]), "fmi3GetFloat64: no variable has value reference 987654"),
    (lambda s: s.fmu.setFloat64([s.vr(KINDS[s.name].output)], [1.0]), "is an output: it cannot be set"),
    (lambda s: s.fmu.getFloat64([s.vr(KINDS[s.name].other)]), "is of type"),
    (lambda s: s.fmu.setFloat64([s.vr("time")], [1.0]),
     "fmi3SetFloat64: time is the independent variable: it cannot be set"),
    (lambda s: s.fmu.getInt32([s.vr("time")]),
     "fmi3GetInt32: time (value reference {time}) is of type Float64, not Int32"),
    (lambda s: s.fmu.getInt64([s.vr(KINDS[s.name].output)]), "is of type Float64, not Int64"),
], ids=["unknown-vr", "write-output", "wrong-type", "set-time", "time-as-int", "no-int64"])
def test_wrong_variables_are_named_in_words(fmu_named, name, call, words):
    s = Slave3(str(fmu_named(name)), name, None)
    try:
        _reach(s, "step mode")
        assert s.fmu.getFloat64([s.vr("time")]) == [0.0]
        check_refused(s, lambda: call(s), 3 if name in NATIVE3 else 4,
                      words.format(time=s.vr("time")))
    finally:
        s.close()


@pytest.mark.slow  # the native FMUs
@pytest.mark.parametrize("name", NATIVE3)
def test_native_nvalues_time_and_logging_categories(fmu_named, name):
    """nValues must match the scalar value references; time reads the FMU's clock; loggingOn
    and fmi3SetDebugLogging switch categories and an unknown one is refused."""
    from fmpy.fmi3 import fmi3Float64, fmi3ValueReference

    s = Slave3(str(fmu_named(name)), name, None)
    try:
        _reach(s, "step mode")
        refs = (fmi3ValueReference * 2)(s.vr(KINDS[name].output), s.vr("time"))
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
        assert status_of(lambda: s.fmu.doStep(0.5, 0.01)) == 2  # errors: said whatever is off
        assert [e.category for e in s.log[n:]] == ["logStatusError"]
        s.fmu.setDebugLogging(True, ["logAll"])
        s.fmu.setFMUState(state)  # back before the discarded step
        assert [(e.status, e.category) for e in s.log[n + 1:]] == [("OK", "logAll")]
        s.fmu.setDebugLogging(True, ["logStatusError"])
        assert status_of(lambda: s.fmu.doStep(0.5, 0.01)) == 2
        assert status_of(lambda: s.fmu.doStep(0.01, 0.01)) == 3
        assert [e.category for e in s.log[n + 2:]] == ["logStatusError"] * 2
        assert status_of(lambda: s.fmu.setDebugLogging(True, ["logNoSuchThing"])) == 3
        assert "unknown log category 'logNoSuchThing'" in s.log[-1].message
    finally:
        s.close()


@pytest.mark.slow  # the native plant
def test_native_refuses_event_mode_and_a_wrong_token(fmu_named, tmp_path):
    fmu = fmu_named(NATIVE3[0])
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
    return status_of(s.fmu.exitInitializationMode), s


PARAMETER_CASES = [pytest.param(n, c, id=f"{n}-{c.id}", marks=[pytest.mark.slow] if is_native(n) else [])
                   for n in ALL3 for c in
                   (PLANT_RULE_CASES if n.startswith("FingerPlant") else CONTROLLER_RULE_CASES)]


@pytest.mark.slow  # an instance per case (test_contract_bounds has them quick for FMI 2.0)
@pytest.mark.parametrize(("name", "case"), PARAMETER_CASES)
def test_bad_parameters_answer_with_the_fmi2_words(fmu_named, name, case):
    """fmi3Error from the native FMUs, fmi3Fatal from pythonfmu3 (a slave that raises), and
    the words of tests/contract_cases.py, as the FMI 2.0 twins say them."""
    status, s = _exit_init(fmu_named(name), name, case)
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
