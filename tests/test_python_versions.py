"""The FMUs answer a host alike on every supported Python (3.10 to 3.13): a failed
initialization's message reaches the host's log the first time in a process and the
hundredth, the host is never called with a Python exception pending, and a good run
afterwards gives the same results as in a process that saw no failure.

The failures run in a fresh interpreter (the one running these tests), so that the first
one is the first in its process: that is where Python 3.13 lost the message.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys

import pytest
from fmpy.fmi1 import FMICallException

from cosim.master.fmi2 import Slave
from cosim.studies.scenarios import run_scenario

FAILURES = 100
BAD_VALUES = (math.nan, math.inf, -math.inf, 0.0, -1.0)

CHILD = r'''
import ctypes, gc, json, math, sys
from fmpy.fmi1 import FMICallException
from cosim.master.fmi2 import Slave
from cosim.studies.scenarios import run_scenario

plant, controller, failures = sys.argv[1], sys.argv[2], int(sys.argv[3])
bad_values = json.loads(sys.argv[4])
ctypes.pythonapi.PyErr_Occurred.restype = ctypes.c_void_p
pending = []  # host logger calls made with a Python exception set
unraisable = []  # exceptions ctypes swallowed in a callback


class Probe(Slave):
    def _logger(self, component, instance, status, category, message):
        try:
            # a PyDLL call raises the pending exception, whatever bytecode specialization did
            ctypes.pythonapi.PyErr_Occurred()
        except BaseException as exc:
            pending.append(repr(exc))
        super()._logger(component, instance, status, category, message)


sys.unraisablehook = lambda u: unraisable.append(repr(u.exc_value))
FMUS = {"plant": (plant, "m1", "FingerPlant"), "controller": (controller, "L", "BacksteppingController")}


def class_refs(which):
    """References to the slave class as the FMU's code defined it in this interpreter."""
    cls_name = FMUS[which][2]
    prefix = "_" + cls_name.lower() + "_"
    cls = next(getattr(m, cls_name) for k, m in list(sys.modules.items())
               if k.startswith(prefix) and k.endswith(".slaves"))
    gc.collect()
    return sys.getrefcount(cls), sum(1 for o in gc.get_objects() if type(o) is cls)


def cycle(which, values):
    """Instantiate, initialize with values, free; the FMI status and the log."""
    s = Probe(FMUS[which][0], which, None)
    status = 0
    try:
        s.set_start_values(values)
        s.fmu.setupExperiment(startTime=0.0)
        s.fmu.enterInitializationMode()
        s.fmu.exitInitializationMode()
    except FMICallException as exc:
        status = exc.status
    log = [[e.status, e.category, e.message] for e in s.log]
    s.close()
    refs, live = class_refs(which)
    return {"fmu": which, "status": status, "log": log, "class_refs": refs, "live": live}


good_cycles = {w: [cycle(w, {}) for _ in range(3)] for w in FMUS}
runs = []
for i in range(failures):
    which = ("plant", "controller")[i % 2]
    name = FMUS[which][1]
    value = float(bad_values[(i // 2) % len(bad_values)])
    run = cycle(which, {name: value})
    run.update(name=name, value=repr(value))
    runs.append(run)
good = run_scenario(plant, controller, "step", 2, stop_time=0.5, echo=None)
print(json.dumps({"good_cycles": good_cycles, "runs": runs, "pending": pending, "unraisable": unraisable,
                  "good": [good.result.status, good.metrics.max_error_deg,
                           good.metrics.peak_voltage,
                           good.result.recorder.column("plant.theta1")[-1]]}))
'''


@pytest.mark.slow  # 100 failed initializations in a fresh interpreter
def test_bad_parameter_message_reaches_the_log_on_every_failed_initialization(fmus):
    out = subprocess.run(
        [sys.executable, "-c", CHILD, str(fmus["plant"]), str(fmus["controller"]),
         str(FAILURES), json.dumps([repr(v) for v in BAD_VALUES])],
        capture_output=True, text=True, timeout=600,
    )
    assert out.returncode == 0, out.stderr[-3000:]
    report = json.loads(out.stdout)
    assert report["pending"] == [], "the FMU called the host with an exception pending"
    assert report["unraisable"] == []
    assert len(report["runs"]) == FAILURES
    # pythonfmu 0.7.0 leaks one reference to the slave class per instantiation (findClass
    # never releases the list it makes of the class's __mro__); a failed initialization
    # must change the count exactly as a good one does, neither adding nor releasing any
    good_refs, per_cycle = {}, {}
    for which, cycles in report["good_cycles"].items():
        assert [(c["status"], c["live"]) for c in cycles] == [(0, 0)] * 3, (which, cycles)
        refs = good_refs[which] = [c["class_refs"] for c in cycles]
        assert refs[2] - refs[1] == refs[1] - refs[0], (which, refs)
        per_cycle[which] = refs[1] - refs[0]
    for i, run in enumerate(report["runs"]):
        where = f"failure {i + 1} ({run['fmu']}, {run['name']} = {run['value']})"
        assert run["status"] == 4, where  # fmi2Fatal at exitInitializationMode
        text = f"{run['name']} = {run['value']}"
        log = run["log"]
        # the check's own message, with its status and category, comes first ...
        assert log[0][:2] == ["ERROR", "logStatusError"] and text in log[0][2], (where, log)
        # ... and pythonfmu's fatal message last, quoting the exception ("unknown error"
        # when the exception was lost on the way)
        assert log[-1][0] == "FATAL" and text in log[-1][2], (where, log)
        assert run["live"] == 0, where  # the freed instance is gone
        before = report["runs"][i - 2]["class_refs"] if i >= 2 else good_refs[run["fmu"]][-1]
        assert run["class_refs"] - before == per_cycle[run["fmu"]], where
    # after 100 failures in that process a good run gives what it gives here
    here = run_scenario(fmus["plant"], fmus["controller"], "step", 2, stop_time=0.5, echo=None)
    assert report["good"] == [
        here.result.status, here.metrics.max_error_deg, here.metrics.peak_voltage,
        here.result.recorder.column("plant.theta1")[-1],
    ]
    assert here.result.status == "ok"


def _status_of(call, *args) -> int:
    """The FMI status of call(*args)."""
    try:
        call(*args)
    except FMICallException as exc:
        return exc.status
    return 0


@pytest.mark.parametrize(("logging_on", "categories"), [
    (True, []), (True, ["logStatusError"]), (True, ["logStatusWarning", "logAll"]), (False, []),
])
@pytest.mark.slow  # two instances per case
def test_errors_reach_the_host_once_whatever_the_debug_logging(fmus, logging_on,
                                                                          categories):
    """An error reaches the host once, whatever fmi2SetDebugLogging says (loggingOn and
    the categories govern only status-OK messages), the same whether it was logged before a
    raise or before a method returned (here a discarded step's error)."""
    seen = {}
    for case in ("raise", "return"):
        s = Slave(str(fmus["plant"]), "plant", None)
        try:
            s.fmu.setDebugLogging(logging_on, categories)
            s.fmu.setupExperiment(startTime=0.0)
            if case == "raise":
                s.set_start_values({"m1": math.nan})
                s.fmu.enterInitializationMode()
                assert _status_of(s.fmu.exitInitializationMode) == 4
            else:
                s.fmu.enterInitializationMode()
                s.fmu.exitInitializationMode()
                s.fmu.setReal([s.vr("E")], [math.nan])
                assert _status_of(s.fmu.doStep, 0.0, 0.01) == 2
            seen[case] = [(e.status, e.category) for e in s.log if e.category == "logStatusError"]
        finally:
            s.close()
    assert seen["raise"] == seen["return"] == [("ERROR", "logStatusError")]
