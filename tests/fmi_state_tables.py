"""What the FMI 2.0 and FMI 3.0 state-table tests share: every function in every state.

Each test module states its version's table (where each function may be called) and how
to reach each state; here: the variables a call uses on each FMU, the calls both versions
have, the words a refusal must carry, and the check of one call in one state.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from dataclasses import dataclass

from fmpy.fmi1 import FMICallException

PY_EXCEPTION = re.compile(r"\b\w*(Error|Exception|Interrupt)\(|Traceback|NoneType")


@dataclass(frozen=True)
class Variables:
    """The variables of one FMU the calls use: an input and a value for it, an output, a
    fixed Real parameter, a variable of another type (FMI 2.0 type name) and a tunable
    Real parameter (None: the FMU has none)."""

    input: str
    value: float
    output: str
    fixed: str
    other_type: str
    other: str
    tunable: str | None


PLANT = Variables("E", 1.0, "theta1", "m1", "Boolean", "start_at_equilibrium", "theta1_limit")
CONTROLLER = Variables("theta1", 0.1, "E", "lambda", "Integer", "law", None)


@dataclass(frozen=True)
class Version:
    """An FMI version's names: function prefix, Real and Integer type names, FMU state."""

    prefix: str
    real: str
    integer: str
    get_state: str

    def type(self, fmi2_type: str) -> str:
        return {"Real": self.real, "Integer": self.integer}.get(fmi2_type, fmi2_type)


FMI2 = Version("fmi2", "Real", "Integer", "getFMUstate")
FMI3 = Version("fmi3", "Float64", "Int32", "getFMUState")


def status_of(call: Callable[[], object]) -> int:
    """The FMI status of a call: 0 when it returns, the status it raised otherwise."""
    try:
        call()
    except FMICallException as exc:
        return exc.status
    return 0


def common_labels(v: Variables, fmi: Version) -> list[str]:
    """The labels of the calls both versions have, in table order."""
    p, real, other = fmi.prefix, fmi.real, fmi.type(v.other_type)
    labels = [f"{p}DoStep", f"{p}Terminate", f"{p}Reset", f"{p}Get{real}", f"{p}Get{other}",
              f"{p}Set{real}(input)", f"{p}Set{real}(fixed parameter)",
              f"{p}Set{other}(fixed parameter)", f"{p}Get{fmi.get_state[3:]}", f"{p}SetDebugLogging"]
    if v.tunable:
        labels.append(f"{p}Set{real}(tunable parameter)")
    return labels


def common_calls(s, v: Variables, fmi: Version) -> dict[str, Callable[[], object]]:
    """The calls of common_labels on the slave s (cosim.master's Slave or Slave3)."""
    f, p, real, other = s.fmu, fmi.prefix, fmi.real, fmi.type(v.other_type)
    get_real, set_real = getattr(f, f"get{real}"), getattr(f, f"set{real}")
    calls = {
        f"{p}DoStep": lambda: f.doStep(0.0, 0.01),
        f"{p}Terminate": f.terminate,
        f"{p}Reset": f.reset,
        f"{p}Get{real}": lambda: get_real([s.vr(v.output)]),
        f"{p}Get{other}": lambda: getattr(f, f"get{other}")([s.vr(v.other)]),
        f"{p}Set{real}(input)": lambda: set_real([s.vr(v.input)], [v.value]),
        f"{p}Set{real}(fixed parameter)": lambda: set_real([s.vr(v.fixed)], [0.06]),
        f"{p}Set{other}(fixed parameter)": lambda: getattr(f, f"set{other}")([s.vr(v.other)], [1]),
        f"{p}Get{fmi.get_state[3:]}": getattr(f, fmi.get_state),
        f"{p}SetDebugLogging": lambda: f.setDebugLogging(True, []),
    }
    if v.tunable:
        calls[f"{p}Set{real}(tunable parameter)"] = lambda: set_real([s.vr(v.tunable)], [2.0])
    return calls


def expected_words(v: Variables, fmi: Version, label: str, state: str, step_state: str) -> str:
    """What a refusal of the call `label` in `state` must say: a fixed parameter set in
    the step state is named; any other call names the function and the state."""
    function = label.split("(")[0]
    if label.endswith("(fixed parameter)") and state == step_state:
        name = v.fixed if label.startswith(f"{fmi.prefix}Set{fmi.real}") else v.other
        return f"{function}: parameter {name} is fixed: it cannot be set in state {state}"
    return f"{function} is not allowed in state {state}"


@dataclass(frozen=True)
class Expected:
    """How the FMU must answer one call in one state."""

    allowed: bool  # by the standard's table
    unsupported: str | None  # allowed, but the FMU does not offer it: fmiError with these words
    refused_status: int  # the status of a refusal
    words: str  # the words of a refusal
    recovers: bool  # after a refusal, the FMU goes on as before (an allowed call succeeds)


def check_call(s, call: Callable[[], object], expected: Expected,
               still_there: Callable[[object], object]) -> None:
    """Make the call on s and check its answer; still_there(s): an allowed call of the
    state the FMU was in, to show a refusal changed nothing."""
    before = len(s.log)
    status = status_of(call)
    new = [e.message for e in s.log[before:]]
    if expected.allowed and expected.unsupported:
        assert status == 3 and any(expected.unsupported in m for m in new), (status, new)
    elif expected.allowed:
        assert status in (0, 1), (status, new)
    else:
        assert status == expected.refused_status, (status, new)
        assert any(expected.words in m for m in new), (expected.words, new)
        if expected.recovers:
            assert status_of(lambda: still_there(s)) in (0, 1), s.messages()
    assert not any(PY_EXCEPTION.search(e.message) for e in s.log), [e.message for e in s.log]


def check_refused(s, call: Callable[[], object], status: int, words: str) -> None:
    """The call on s answers status, a log line holds words, and no Python exception text
    reached the log."""
    assert status_of(call) == status, s.messages()
    assert any(words in e.message for e in s.log), (words, s.messages())
    assert not any(PY_EXCEPTION.search(e.message) for e in s.log), s.messages()
