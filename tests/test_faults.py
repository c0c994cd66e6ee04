"""Bad input, faults and lifecycle of the real FMUs: every misuse gets a clear, logged,
FMI-conformant answer, and nothing crashes the host or loses results."""

from __future__ import annotations

import math
import os
import shutil
import subprocess
import sys
import sysconfig

import pytest
from c_hosts import compile_host
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException

from cosim.master.fmi2 import Slave
from cosim.studies.scenarios import run_scenario


def _init(slave: Slave, values: dict) -> int:
    """Initialize with start values; return the FMI status of the first failing call."""
    try:
        slave.set_start_values(values)
        slave.fmu.setupExperiment(startTime=0.0)
        slave.fmu.enterInitializationMode()
        slave.fmu.exitInitializationMode()
    except FMICallException as exc:
        return exc.status
    return 0


@pytest.mark.parametrize(("fmu", "values", "text"), [
    ("plant", {"theta1_start": 2.0, "theta1_limit": 1.0}, "theta1_start = 2.0"),
    ("plant", {"theta1_start": math.nan}, "theta1_start = nan"),
    ("controller", {"law": 3}, "law = 3"),
    ("controller", {"reference": 7}, "reference = 7"),
    ("controller", {"step_amplitude": math.inf}, "step_amplitude = inf"),
])
def test_inconsistent_or_invalid_settings_are_rejected(fmus, fmu, values, text):
    s = Slave(str(fmus[fmu]), fmu, None)
    try:
        assert _init(s, values) == 4
        assert any(text in e.message for e in s.log if e.category == "logStatusError")
    finally:
        s.close()


def _initialized(fmus, which, values=None):
    s = Slave(str(fmus[which]), which, None)
    assert _init(s, values or {}) == 0
    return s


@pytest.mark.parametrize("which, name, bad", [
    ("plant", "E", math.nan), ("plant", "E", math.inf), ("plant", "E", -math.inf),
    ("controller", "theta1", math.nan), ("controller", "omega1", math.nan),
    ("controller", "tau_a", math.nan),
])
def test_non_finite_input_is_rejected_at_the_step(fmus, which, name, bad):
    s = _initialized(fmus, which)
    try:
        s.fmu.setReal([s.vr(name)], [bad])
        with pytest.raises(FMICallException) as exc:
            s.fmu.doStep(0.0, 0.01)
        assert exc.value.status == 2
        assert f"input {name} = {bad!r}" in s.log[-1].message
    finally:
        s.close()


def test_voltage_beyond_limit_is_limited_and_visible(fmus):
    s = _initialized(fmus, "controller", {"E_max": 2.0})
    try:
        E, demand = s.fmu.getReal([s.vr("E"), s.vr("E_demand")])
        assert E == 2.0 and demand > 2.0
        assert any("voltage limited" in e.message and e.status == "WARNING" for e in s.log)
    finally:
        s.close()


def test_controller_warns_once_on_a_step_other_than_ts(fmus):
    s = _initialized(fmus, "controller")
    try:
        for k in range(5):
            s.fmu.doStep(k * 0.02, 0.02)
        assert sum("differs from" in e.message for e in s.log) == 1
    finally:
        s.close()


def test_divergence_is_discarded_with_time_and_state(fmus):
    s = _initialized(fmus, "plant", {"theta1_limit": 0.05})
    try:
        s.fmu.setReal([s.vr("E")], [24.0])
        with pytest.raises(FMICallException) as exc:
            for k in range(100):
                s.fmu.doStep(k * 0.01, 0.01)
        assert exc.value.status == 2
        msg = s.log[-1].message
        assert "joint limit reached" in msg and "t = " in msg and "theta1 = " in msg
    finally:
        s.close()


def test_slack_tendon_warns_once_per_episode_with_time(fmus):
    s = _initialized(fmus, "plant")
    try:
        vr, vt = s.vr("E"), s.vr("tendon_tension")
        episodes, slack_before = 0, False
        for k in range(60):  # hard pulses of +-24 V, 0.1 s each: repeated slack episodes
            s.fmu.setReal([vr], [24.0 if (k // 10) % 2 == 0 else -24.0])
            s.fmu.doStep(k * 0.01, 0.01)
            slack = s.fmu.getReal([vt])[0] < 0.0
            episodes += slack and not slack_before
            slack_before = slack
        warnings = [e for e in s.log if "tendon tension" in e.message]
        assert episodes >= 2
        assert len(warnings) == episodes  # once per episode, not once per slack step
        assert all(e.status == "WARNING" and "t = " in e.message for e in warnings)
    finally:
        s.close()


def _run(s: Slave, E_values):
    out = []
    for k, E in enumerate(E_values):
        s.fmu.setReal([s.vr("E")], [E])
        s.fmu.doStep(k * 0.01, 0.01)
        out.append(tuple(s.fmu.getReal([s.vr("theta1"), s.vr("omega1"), s.vr("tau_a")])))
    return out


PROFILE = [0.8 + 0.3 * math.sin(0.05 * k) for k in range(200)]


def test_two_plant_instances_keep_their_own_parameters(fmus):
    a = _initialized(fmus, "plant")
    b = _initialized(fmus, "plant", {"m2": 0.08, "k_s1": 0.2})
    try:
        ra, rb = [], []
        for k, E in enumerate(PROFILE):  # interleaved calls in one process
            for s, r in ((a, ra), (b, rb)):
                s.fmu.setReal([s.vr("E")], [E])
                s.fmu.doStep(k * 0.01, 0.01)
                r.append(s.fmu.getReal([s.vr("theta1")])[0])
    finally:
        a.close()
        b.close()
    alone = _initialized(fmus, "plant", {"m2": 0.08, "k_s1": 0.2})
    try:
        ref = [x[0] for x in _run(alone, PROFILE)]
    finally:
        alone.close()
    assert rb == ref
    assert max(abs(x - y) for x, y in zip(ra, rb)) > 1e-3


def test_reset_gives_a_run_bit_identical_to_a_fresh_instance(fmus):
    s = _initialized(fmus, "plant")
    try:
        first = _run(s, PROFILE)
        s.fmu.reset()
        assert _init(s, {}) == 0
        again = _run(s, PROFILE)
    finally:
        s.close()
    assert again == first


def doctor_environment(build_dir) -> dict[str, str]:
    """Exactly the settings `cosim doctor` prints, applied to this environment."""
    r = subprocess.run([sys.executable, "-m", "cosim.cli", "doctor", "--build-dir", str(build_dir)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    env = dict(os.environ)
    for line in r.stdout.splitlines():
        if line.startswith("export "):
            key, value = line[len("export "):].split("=", 1)
            env[key] = value.strip("'")
    return env


@pytest.mark.slow  # a C host in 5 processes, cosim doctor in a subprocess
@pytest.mark.parametrize("which", ["plant", "controller"])
def test_c_host_loads_and_unloads_repeatedly_and_exits_cleanly(fmus, cc, tmp_path, which):
    if not sysconfig.get_config_var("Py_ENABLE_SHARED"):
        pytest.skip("this Python has no shared libpython to preload")
    host = compile_host(cc, "fmu_host", tmp_path)
    md = read_model_description(str(fmus[which]))
    d = extract(str(fmus[which]), str(tmp_path / which))
    args = [str(host), d, md.coSimulation.modelIdentifier, md.guid, "3", "50"]
    if which == "plant":
        args += [str(next(v.valueReference for v in md.modelVariables if v.name == "E")), "0.3"]
    env = doctor_environment(fmus["dir"])
    assert "LD_PRELOAD" in env and "PYTHONHOME" in env
    outputs = []
    for _ in range(5):  # five processes, three load/unload cycles each
        r = subprocess.run(args, env=env, capture_output=True, text=True, timeout=120)
        assert r.returncode == 0, r.stderr
        lines = [ln for ln in r.stdout.splitlines() if ln.startswith("cycle")]
        assert len(lines) == 3
        assert len({ln.split(":", 1)[1] for ln in lines}) == 1  # same result every cycle
        outputs.append(lines[0])
    assert len(set(outputs)) == 1


def test_master_leaves_rows_on_disk_when_a_run_fails(fmus, tmp_path):
    run = run_scenario(fmus["plant"], fmus["controller"], "step", 1, out_dir=tmp_path,
                       e_max=1e9, echo=None)
    assert run.result.status == "failed"
    assert "joint limit reached" in run.result.message
    rows = run.csv.read_text().splitlines()
    assert len(rows) == run.result.steps + 2  # header + every communication point reached


@pytest.mark.slow  # 80 FMU lifecycles per case
@pytest.mark.parametrize(("which", "name", "out"), [("controller", "L", "E"),
                                                    ("plant", "r2", "theta2")])
def test_outputs_read_in_initialization_with_bad_parameters_never_crash(fmus, which, name, out):
    """A master reads outputs before exitInitializationMode; with an invalid parameter
    they are NaN and the error comes at exit, 80 times in one process without a crash."""
    for _ in range(80):
        s = Slave(str(fmus[which]), which, None)
        try:
            s.set_start_values({name: 0.0})
            s.fmu.setupExperiment(startTime=0.0)
            s.fmu.enterInitializationMode()
            assert math.isnan(s.fmu.getReal([s.vr(out)])[0])
            with pytest.raises(FMICallException) as exc:
                s.fmu.exitInitializationMode()
            assert exc.value.status == 4
            assert any(f"{name} = 0.0" in e.message for e in s.log)
        finally:
            s.close()


def test_controller_names_a_non_finite_sensor_when_computing_e(fmus):
    s = _initialized(fmus, "controller")
    try:
        s.fmu.setReal([s.vr("omega1")], [math.inf])
        assert math.isnan(s.fmu.getReal([s.vr("E")])[0])  # not a silently limited voltage
        assert any("input omega1 = inf" in e.message and e.status == "ERROR" for e in s.log)
    finally:
        s.close()


def test_negative_gravity_is_a_valid_orientation(fmus):
    s = _initialized(fmus, "plant", {"g": -9.81})
    s.close()


EXIT_CHECK = """
import sys
from cosim.studies.scenarios import run_scenario
run = run_scenario(sys.argv[1], sys.argv[2], "step", 2, stop_time=0.05, echo=None)
print(run.result.status, len(run.result.recorder.rows))
"""


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("valgrind") is None, reason="no valgrind")
def test_a_process_that_ran_pythonfmu_fmus_exits_without_touching_freed_memory(fmus, fmus3, tmp_path):
    """pythonfmu 0.7.0 and pythonfmu3 0.3.4 free their embedded-Python state in a library
    destructor that runs at exit after that state's static is destroyed (valgrind: "Invalid
    read ... finalizePythonInterpreter", in every process that loaded one; now and then an
    abort, "corrupted double-linked list", after a good run). The master releases it when it
    frees a slave (cosim.master.fmi2.release_embedded_python). Under valgrind, a child process
    runs the FMI 2.0 plant with the FMI 3.0 controller (both kinds of library) and exits:
    no error in that function. (Without the release the same run shows two.)"""
    controller3 = fmus3["BacksteppingController3"]
    log = tmp_path / "valgrind.log"
    script = tmp_path / "run.py"
    script.write_text(EXIT_CHECK)
    r = subprocess.run(["valgrind", "--error-limit=no", f"--log-file={log}", sys.executable,
                        str(script), str(fmus["plant"]), str(controller3)],
                       capture_output=True, text=True, timeout=600,
                       env={**os.environ, "PYTHONMALLOC": "malloc"})
    assert r.returncode == 0 and r.stdout.split() == ["ok", "6"], r.stdout + r.stderr
    text = log.read_text()
    assert "ERROR SUMMARY" in text  # valgrind ran the child to its end
    at = text.find("finalizePythonInterpreter")
    assert at < 0, text[max(0, at - 2000):at + 2000]


_TWO_SLAVES = r"""
import json, sys
from fmpy.fmi1 import FMICallException
from cosim.master.fmi2 import Slave
plant, ctrl = Slave(sys.argv[1], "plant", None), Slave(sys.argv[2], "controller", None)
plant.set_start_values({"m1": -1.0})
plant.fmu.setupExperiment(startTime=0.0)
plant.fmu.enterInitializationMode()
try:
    plant.fmu.exitInitializationMode()
except FMICallException:
    pass
logs = {"plant": [e.message for e in plant.log], "controller": [e.message for e in ctrl.log]}
ctrl.close()  # the slave instantiated last goes first: the plant still logs afterwards
del ctrl
import gc; gc.collect()
before = len(plant.log)
try:
    plant.fmu.setReal([plant.vr("E")], [1.0])  # refused after the failed initialization
except FMICallException:
    pass
logs["plant after"] = [e.message for e in plant.log[before:]]
plant.close()
print(json.dumps(logs))
"""


@pytest.mark.slow  # several instances
def test_each_fmi2_slave_keeps_its_own_messages_while_another_is_alive_or_gone(fmus):
    """fmpy's logger proxy keeps one FMI 2.0 logger per process (the last one given): the
    master routes every message by its instance's componentEnvironment, so the plant's
    words land in the plant's log, not in the controller's (instantiated after it), and a
    message after the controller was freed neither crashes nor goes astray."""
    import json

    r = subprocess.run([sys.executable, "-c", _TWO_SLAVES, str(fmus["plant"]), str(fmus["controller"])],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
    logs = json.loads(r.stdout.splitlines()[-1])
    assert any("parameter m1 = -1.0 must be > 0" in m for m in logs["plant"]), logs
    assert logs["controller"] == []
    assert any("fmi2SetReal" in m for m in logs["plant after"]), logs


_FOREIGN_PROXY = r"""
import gc, json, sys
import fmpy
from cosim.studies.scenarios import run_scenario
from cosim.master.slaves import SlaveCache
cache = SlaveCache()
first = run_scenario(sys.argv[1], sys.argv[2], "step", 2, stop_time=0.05, echo=None, cache=cache)
# another user of fmpy's logger proxy in the process, its callback gone afterwards
seen = []
fmpy.simulate_fmu(sys.argv[1], stop_time=0.02, logger=lambda *a: seen.append(a))
gc.collect()
# the kept slaves run again, with a plant parameter that fails initialization
again = run_scenario(sys.argv[1], sys.argv[2], "step", 2, stop_time=0.05, echo=None, cache=cache,
                     extra_start_values={"plant": {"m1": -1.0}})
cache.close()
print(json.dumps({"status": again.result.status, "message": again.result.message}))
"""


@pytest.mark.slow  # several instances
def test_master_takes_fmpys_logger_proxy_back_from_another_user(fmus):
    """fmpy.simulate_fmu with a logger between two runs of kept slaves takes over fmpy's
    one process-wide logger proxy, and its callback is gone after it: the next run of the
    master takes the proxy back, so the FMU's words reach the run's message, no crash."""
    import json

    r = subprocess.run([sys.executable, "-c", _FOREIGN_PROXY, str(fmus["plant"]), str(fmus["controller"])],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
    out = json.loads(r.stdout.splitlines()[-1])
    assert out["status"] == "failed" and "parameter m1 = -1.0 must be > 0" in out["message"], out
