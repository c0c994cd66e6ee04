"""pythonfmu3's own faults and how the FMI 3.0 Python twins live with them: the slave class's
reference count over repeated instances and failed initializations (in fresh processes),
and a refusal's words reaching the host whatever the debug-logging categories.
"""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from fmi_state_tables import PY_EXCEPTION, status_of

from cosim.master.fmi3 import Slave3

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
            mod = next(m for name, m in sys.modules.items() if name.endswith(".slave_logic")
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


@pytest.mark.slow  # FMU instances in fresh processes
def test_pythonfmu3_creates_instances_again_and_again(fmus3):
    """pythonfmu 0.7.0 freed the slave module's namespace at the second instance; pythonfmu3
    0.3.4's loader does not (the entry point takes no extra reference): 60 instances, and
    the slave class's reference count is the same after each."""
    refs = _host(fmus3["FingerPlant3"], "instances", 60)
    assert len(refs) == 60 and len(set(refs[1:])) == 1, refs


@pytest.mark.slow  # FMU instances in fresh processes
def test_pythonfmu3_survives_repeated_failed_initializations(fmus3):
    """60 failed initializations in a row, each message in the log, the class's reference
    count the same after each: raise_in_fmu's extra references balance pythonfmu3's."""
    refs = _host(fmus3["FingerPlant3"], "compensated", 60)
    assert len(refs) == 60 and len(set(refs[1:])) == 1, refs


@pytest.mark.slow  # FMU instances in fresh processes
def test_without_the_compensation_pythonfmu3_loses_a_reference_per_failure(fmus3):
    """The fault is pythonfmu3 0.3.4's, as pythonfmu 0.7.0's: with raise_in_fmu's extra
    reference to the class taken away, every failed initialization releases the slave
    class once more than it took it (the process would die once the count reaches zero).
    If a pythonfmu3 release fixes it, this test fails, and raise_in_fmu must then stop
    compensating for pythonfmu3."""
    compensated = _host(fmus3["FingerPlant3"], "compensated", 1)
    once = _run_host(fmus3["FingerPlant3"], "uncompensated", 1)
    if once.returncode == 0:  # Python 3.11 here: one failure shows the lost reference
        assert json.loads(once.stdout.splitlines()[-1]) == [compensated[0] - 1], once.stdout
    # the class has few references: within a few failures it is freed and the process dies
    # (on Python 3.13 here at the first one, when the instance is collected)
    r = _run_host(fmus3["FingerPlant3"], "uncompensated", 6)
    assert r.returncode != 0, r.stdout


@pytest.mark.parametrize(("categories", "delivered"), [
    ([], True), (["logStatusError"], True), (["logStatusWarning"], True)])
def test_pythonfmu3_messages_before_a_raise_reach_the_host_whatever_the_categories(
        fmus3, categories, delivered):
    """The refusal's words reach the host (pythonfmu3_fixes.HostLog3 on x86-64 Linux, the
    wrapper elsewhere) whatever categories fmi3SetDebugLogging named: errors and warnings
    always go (the categories filter only the status OK messages)."""
    s = Slave3(str(fmus3["FingerPlant3"]), "p", None)
    try:
        if categories:
            s.fmu.setDebugLogging(True, categories)
        s.fmu.setFloat64([s.vr("m1")], [-1.0])
        s.fmu.enterInitializationMode(startTime=0.0)
        assert status_of(s.fmu.exitInitializationMode) == 4
        words = [e for e in s.log if "parameter m1 = -1.0 must be > 0" in e.message
                 and e.category == "logStatusError"]  # (pythonfmu3's own Fatal has category "")
        assert bool(words) is delivered, s.messages()
        assert not any(PY_EXCEPTION.search(e.message) for e in s.log), s.messages()
    finally:
        s.close()
