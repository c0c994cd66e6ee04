"""Every FMI 2.0 function in every state, on every FMU, against the standard's table.

The table below is this test's own statement of FMI 2.0 section 4.2.4 (co-simulation
state machine): where each function may be called. A call outside it must change nothing
and return a non-OK status (fmi2Error from the native FMU; from pythonfmu, which has no
fmi2Error, fmi2Fatal, or fmi2Discard for fmi2DoStep) with a log line naming the function
and the state in words; no Python exception text may reach the host's log.
"""

from __future__ import annotations

import math
import subprocess
from collections.abc import Callable
from pathlib import Path

import pytest
from fmi_state_tables import (
    CONTROLLER,
    FMI2,
    PLANT,
    Expected,
    check_call,
    check_refused,
    common_calls,
    common_labels,
    expected_words,
    status_of,
)
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import fmi2DoStepStatus, fmi2LastSuccessfulTime, fmi2PendingStatus, fmi2Terminated

from cosim.build.native import NATIVE_CONTROLLER_NAME, NATIVE_NAME
from cosim.master.fmi2 import Slave

STATES = ("instantiated", "initialization mode", "step complete", "step failed", "terminated",
          "error")
_GET = {"initialization mode", "step complete", "step failed", "terminated", "error"}
_SET = {"instantiated", "initialization mode", "step complete"}
FMI2_TABLE: dict[str, set[str]] = {  # FMI 2.0, section 4.2.4
    "fmi2SetupExperiment": {"instantiated"},
    "fmi2EnterInitializationMode": {"instantiated"},
    "fmi2ExitInitializationMode": {"initialization mode"},
    "fmi2DoStep": {"step complete"},
    "fmi2Terminate": {"step complete", "step failed"},
    "fmi2Reset": set(STATES),
    "fmi2GetReal": _GET,
    "fmi2GetBoolean": _GET,
    "fmi2GetInteger": _GET,
    "fmi2SetReal(input)": _SET,
    "fmi2SetReal(fixed parameter)": {"instantiated", "initialization mode"},
    "fmi2SetReal(tunable parameter)": _SET,
    "fmi2SetBoolean(fixed parameter)": {"instantiated", "initialization mode"},
    "fmi2SetInteger(fixed parameter)": {"instantiated", "initialization mode"},
    "fmi2GetFMUstate": set(STATES),
    "fmi2GetStatus": {"step complete", "step failed", "terminated"},
    "fmi2GetRealStatus": {"step complete", "step failed", "terminated"},
    "fmi2GetBooleanStatus": {"step complete", "step failed", "terminated"},
    "fmi2GetIntegerStatus": {"step complete", "step failed", "terminated"},
    "fmi2GetStringStatus": {"step complete", "step failed", "terminated"},
    "fmi2SetDebugLogging": set(STATES),
    "fmi2GetDirectionalDerivative": _GET,
    "fmi2SetRealInputDerivatives": _SET,
    "fmi2GetRealOutputDerivatives": {"step complete", "step failed", "terminated", "error"},
    "fmi2CancelStep": set(),  # only while an asynchronous step is pending: never here
}
# Allowed, but not offered by the native FMU (its capability flags say so): fmi2Error with
# the reason; and status kinds that have no value of that type (FMU state it offers:
# tests/test_native_fmu_state.py)
NATIVE_REFUSED = {
    "fmi2GetDirectionalDerivative": "is not supported (providesDirectionalDerivative is false)",
    "fmi2SetRealInputDerivatives": "is not supported (canInterpolateInputs is false)",
    "fmi2GetRealOutputDerivatives": "is not supported (maxOutputDerivativeOrder is 0)",
    "fmi2GetIntegerStatus": "has no Integer value",
    "fmi2GetStringStatus": "no step is pending",
}
# but the native plant offers its partial derivatives (tests/test_directional_derivatives.py)
PLANT_OFFERS = {"native": {"fmi2GetDirectionalDerivative"}}

# Per FMU: the variables the calls use
KINDS = {"plant": PLANT, "controller": CONTROLLER, "native": PLANT, "native-controller": CONTROLLER}
NATIVE_KINDS = {"native": NATIVE_NAME, "native-controller": NATIVE_CONTROLLER_NAME}


def _fmu(request, kind: str) -> Path:
    """The FMU of a kind; the native ones compiled when first asked for."""
    if kind in NATIVE_KINDS:
        return request.getfixturevalue("natives")[NATIVE_KINDS[kind]]
    return request.getfixturevalue("fmus")[kind]


def _open(request, kind: str) -> Slave:
    """A fresh instance of the kind's FMU."""
    return Slave(str(_fmu(request, kind)), kind, None)


def _reach(s: Slave, state: str) -> None:
    """Bring a fresh instance into state with allowed calls only."""
    if state == "instantiated":
        return
    if state == "error":
        s.fmu.setReal([s.vr("m1")], [-1.0])
    s.fmu.setupExperiment(startTime=0.0)
    s.fmu.enterInitializationMode()
    if state == "initialization mode":
        return
    if state == "error":
        with pytest.raises(FMICallException) as exc:
            s.fmu.exitInitializationMode()
        assert exc.value.status == 3
        return
    s.fmu.exitInitializationMode()
    if state == "step failed":
        with pytest.raises(FMICallException) as exc:
            s.fmu.doStep(0.5, 0.01)  # wrong time: discarded
        assert exc.value.status == 2
    elif state == "terminated":
        s.fmu.terminate()


def _calls(s: Slave, kind: str) -> dict[str, Callable[[], object]]:
    v = KINDS[kind]
    out = v.output
    calls = common_calls(s, v, FMI2)
    calls["fmi2SetupExperiment"] = lambda: s.fmu.setupExperiment(startTime=0.0)
    calls["fmi2EnterInitializationMode"] = s.fmu.enterInitializationMode
    calls["fmi2ExitInitializationMode"] = s.fmu.exitInitializationMode
    if kind in NATIVE_KINDS:  # these pythonfmu answers itself, without the slave
        calls["fmi2GetStatus"] = lambda: s.fmu.getStatus(fmi2DoStepStatus)
        calls["fmi2GetRealStatus"] = lambda: s.fmu.getRealStatus(fmi2LastSuccessfulTime)
        calls["fmi2GetBooleanStatus"] = lambda: s.fmu.getBooleanStatus(fmi2Terminated)
        calls["fmi2GetIntegerStatus"] = lambda: s.fmu.getIntegerStatus(fmi2DoStepStatus)
        calls["fmi2GetStringStatus"] = lambda: s.fmu.getStringStatus(fmi2PendingStatus)
        calls["fmi2GetDirectionalDerivative"] = \
            lambda: s.fmu.getDirectionalDerivative([s.vr(out)], [s.vr(v.input)], [1.0])
        calls["fmi2SetRealInputDerivatives"] = \
            lambda: s.fmu.setRealInputDerivatives([s.vr(v.input)], [1], [0.0])
        calls["fmi2GetRealOutputDerivatives"] = \
            lambda: s.fmu.getRealOutputDerivatives([s.vr(out)], [1])
        calls["fmi2CancelStep"] = s.fmu.cancelStep
    return calls


# An allowed call in each state, to show a refused call left the state as it was
_STILL_THERE = {
    "instantiated": lambda s: s.fmu.enterInitializationMode(),
    "initialization mode": lambda s: s.fmu.exitInitializationMode(),
    "step complete": lambda s: s.fmu.doStep(0.0, 0.01),
    "step failed": lambda s: s.fmu.terminate(),
    "terminated": lambda s: s.fmu.getReal([1]),
    "error": lambda s: s.fmu.reset(),
}

def _labels(kind: str) -> list[str]:
    labels = ["fmi2SetupExperiment", "fmi2EnterInitializationMode", "fmi2ExitInitializationMode",
              *common_labels(KINDS[kind], FMI2)]
    if kind in NATIVE_KINDS:
        return labels + ["fmi2GetStatus", "fmi2GetRealStatus", "fmi2GetBooleanStatus",
                         "fmi2GetIntegerStatus", "fmi2GetStringStatus",
                         "fmi2GetDirectionalDerivative", "fmi2SetRealInputDerivatives",
                         "fmi2GetRealOutputDerivatives", "fmi2CancelStep"]
    return [lb for lb in labels if lb != "fmi2SetDebugLogging"]  # pythonfmu answers it itself


def _param(kind: str, *values, id: str) -> object:
    """A parameter set of a test, slow when it runs a native FMU."""
    marks = [pytest.mark.slow] if kind in NATIVE_KINDS else []
    return pytest.param(kind, *values, id=id, marks=marks)


CASES = [_param(kind, state, label, id=f"{kind}-{state.replace(' ', '_')}-{label}")
         for kind in KINDS for state in STATES for label in _labels(kind)
         if not (state == "error" and kind not in NATIVE_KINDS)]  # pythonfmu: no error state
ALL_KINDS = [_param(kind, id=kind) for kind in KINDS]


@pytest.mark.slow  # every FMU instance in every state: hundreds of instances
@pytest.mark.parametrize(("kind", "state", "label"), CASES)
def test_every_function_in_every_state(request, kind, state, label):
    s = _open(request, kind)
    try:
        _reach(s, state)
        native = kind in NATIVE_KINDS
        refused = 3 if native else (2 if label == "fmi2DoStep" else 4)  # fmi2Error; pythonfmu
        expected = Expected(allowed=state in FMI2_TABLE[label],
                            unsupported=(NATIVE_REFUSED.get(label) if native and
                                         label not in PLANT_OFFERS.get(kind, ()) else None),
                            refused_status=refused,
                            words=expected_words(KINDS[kind], FMI2, label, state, "step complete"),
                            recovers=native or label == "fmi2DoStep")
        check_call(s, _calls(s, kind)[label], expected, _STILL_THERE[state])
    finally:
        s.close()


@pytest.mark.slow  # the native plant
def test_refused_set_leaves_the_value(request):
    """A fixed parameter set after initialization keeps its value (checked on the native
    FMU, which stays usable after fmi2Error; pythonfmu answers a refused call with
    fmi2Fatal: the instance is done), and a bad tunable value is refused."""
    s = _open(request, "native")
    try:
        _reach(s, "step complete")
        assert status_of(lambda: s.fmu.setReal([s.vr("m1")], [0.06])) == 3
        assert s.fmu.getReal([s.vr("m1")]) == [0.05]
        assert status_of(lambda: s.fmu.setReal([s.vr("theta1_limit")], [-1.0])) == 3
        assert "parameter theta1_limit = -1.0 must be > 0" in s.log[-1].message
        assert s.fmu.getReal([s.vr("theta1_limit")]) == [math.pi]
        s.fmu.setReal([s.vr("theta1_limit")], [math.inf])  # tunable, and inf is allowed
        assert s.fmu.getReal([s.vr("theta1_limit")]) == [math.inf]
        s.fmu.doStep(0.0, 0.01)
    finally:
        s.close()


@pytest.mark.parametrize("kind", ALL_KINDS)
@pytest.mark.parametrize(("call", "words"), [
    (lambda s: s.fmu.getReal([987654]), "fmi2GetReal: no variable has value reference 987654"),
    (lambda s: s.fmu.setReal([s.vr(KINDS[s.name].output)], [1.0]), "is an output: it cannot be set"),
    (lambda s: s.fmu.getReal([s.vr(KINDS[s.name].other)]), "is of type"),
], ids=["unknown-vr", "write-output", "wrong-type"])
def test_wrong_variables_are_named_in_words(request, kind, call, words):
    s = _open(request, kind)
    try:
        _reach(s, "step complete")
        check_refused(s, lambda: call(s), 3 if kind in NATIVE_KINDS else 4, words)
    finally:
        s.close()


@pytest.mark.parametrize("kind", ALL_KINDS)
@pytest.mark.parametrize(("t", "h", "words"), [
    (0.5, 0.01, "currentCommunicationPoint = 0.5 but the FMU is at t = 0.0"),
    (0.0, 0.0, "communicationStepSize = 0.0 must be > 0"),
    (0.0, -0.01, "communicationStepSize = -0.01 must be > 0"),
    (0.0, math.inf, "communicationStepSize = inf must be > 0"),
], ids=["wrong-time", "zero-step", "negative-step", "infinite-step"])
def test_step_arguments_are_refused_with_both_values(request, kind, t, h, words):
    """The same words from all FMUs; the step is discarded (step failed state)."""
    s = _open(request, kind)
    try:
        _reach(s, "step complete")
        assert status_of(lambda: s.fmu.doStep(t, h)) == 2
        assert any(words in e.message for e in s.log), s.messages()
        assert status_of(lambda: s.fmu.doStep(0.0, 0.01)) in (2, 3)  # doStep not allowed now
        assert "fmi2DoStep is not allowed in state step failed" in s.log[-1].message
    finally:
        s.close()


@pytest.mark.parametrize("kind", ["plant", pytest.param("native", marks=pytest.mark.slow)])
def test_a_very_long_step_returns_at_once_and_says_why(request, kind):
    """1e6 s in one fmi2DoStep: refused (fmi2Discard) in bounded time, nothing integrated,
    fmi2LastSuccessfulTime stays at the step's start; both plants use the same words."""
    import time

    s = _open(request, kind)
    try:
        _reach(s, "step complete")
        s.fmu.doStep(0.0, 0.01)
        wall = time.perf_counter()
        assert status_of(lambda: s.fmu.doStep(0.01, 1e6)) == 2
        assert time.perf_counter() - wall < 0.5
        words = ("communicationStepSize = 1000000.0 s needs 200000000 inner steps, more than the "
                 "10000 one fmi2DoStep takes (at most 50 s): nothing integrated, the FMU stays at "
                 "t = 0.01 s")
        assert any(words in e.message for e in s.log), s.messages()
        assert s.fmu.getRealStatus(fmi2LastSuccessfulTime) == 0.01
        assert s.fmu.getBooleanStatus(fmi2Terminated)
        # the longest step it takes: 50 s, 10000 inner steps
        t = _open(request, kind)
        try:
            _reach(t, "step complete")
            wall = time.perf_counter()
            t.fmu.doStep(0.0, 50.0)
            assert time.perf_counter() - wall < 1.0
        finally:
            t.close()
    finally:
        s.close()


@pytest.mark.slow  # fmpy simulate in a subprocess
@pytest.mark.parametrize("kind", ["plant", "native"])
def test_fmpy_simulate_after_a_discard_keeps_its_rows(request, tmp_path, kind):
    """fmpy simulate ends cleanly after the plant discards a diverging step (E = 100 V)."""
    fmu = _fmu(request, kind)
    out = tmp_path / "out.csv"
    r = subprocess.run(["fmpy", "simulate", str(fmu), "--start-values", "E", "100",
                        "--output-file", str(out)], capture_output=True, text=True, timeout=120)
    # pythonfmu 0.7.0 frees its embedded Python in a library destructor at process exit,
    # after the static that holds it is gone (cosim.master.fmi2.release_embedded_python,
    # which the master calls and fmpy's command line cannot): now and then glibc aborts
    # the process then, after the run and its output are complete. That abort, and only
    # it, is let through for the Python plant.
    exit_abort = (kind == "plant" and r.returncode == -6
                  and r.stderr.strip() == "corrupted double-linked list")
    assert r.returncode == 0 or exit_abort, r.stdout + r.stderr
    assert "joint limit reached in the step to t = 0.11 s" in r.stdout, r.stdout
    rows = out.read_text().splitlines()
    assert len(rows) > 5 and rows[-1].startswith("0.1,")  # up to the last successful time


@pytest.mark.slow  # the native plant
def test_native_logging_categories_are_honoured(native):
    """Errors and warnings reach the host whatever fmi2SetDebugLogging says; the categories
    switch the other messages (status OK: logAll); an unknown one is refused."""
    s = Slave(str(native), "native", None)
    try:
        s.fmu.setDebugLogging(False, [])  # everything off
        s.fmu.setupExperiment(startTime=0.0)
        s.fmu.enterInitializationMode()
        s.fmu.exitInitializationMode()
        state = s.fmu.getFMUstate()
        s.fmu.setFMUstate(state)  # says what it did, in logAll: off
        assert s.log == []
        assert status_of(lambda: s.fmu.doStep(0.5, 0.01)) == 2
        assert [e.category for e in s.log] == ["logStatusError"]  # still said
        s.fmu.setDebugLogging(True, ["logStatusError"])
        s.fmu.setFMUstate(state)
        assert [e.category for e in s.log] == ["logStatusError"]
        s.fmu.setDebugLogging(True, ["logAll"])
        s.fmu.setFMUstate(state)
        assert [(e.status, e.category) for e in s.log[1:]] == [("OK", "logAll")]
        assert status_of(lambda: s.fmu.doStep(0.5, 0.01)) == 2
        assert s.log[-1].category == "logStatusError"
        assert status_of(lambda: s.fmu.setDebugLogging(True, ["logNoSuchThing"])) == 3
        assert "unknown log category 'logNoSuchThing'" in s.log[-1].message
    finally:
        s.close()


@pytest.mark.parametrize("kind", ["plant", "controller", pytest.param("native", marks=pytest.mark.slow),
                                  pytest.param("native-controller", marks=pytest.mark.slow)])
def test_the_step_time_is_compared_with_isclose_at_1e_9(request, kind):
    """currentCommunicationPoint is the FMU's time to within math.isclose's rel_tol = 1e-9
    (time t0 + k*h computed by the host, rounded otherwise): a point 2e-10 relative off is
    taken, one 1e-7 relative off is refused (fmi2Discard) and named, in both twins."""
    s = _open(request, kind)
    try:
        _reach(s, "step complete")
        s.fmu.doStep(0.0, 0.01)
        assert status_of(lambda: s.fmu.doStep(0.01 * (1 + 2e-10), 0.01)) == 0
        off = 0.02 * (1 + 1e-7)
        assert status_of(lambda: s.fmu.doStep(off, 0.01)) == 2
        assert any(f"currentCommunicationPoint = {off!r} but the FMU is at t = 0.02" in e.message
                   for e in s.log), s.messages()
    finally:
        s.close()
