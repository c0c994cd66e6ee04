"""The stepping loop in C (cosim.master.compiled) against the Python loop, its reference:
every FMU set, both coupling schemes, every point and every 7th recorded, a failing run
(a step's discard, an exchange's error), an interrupted one and a checkpointed and resumed
one give the same rows byte for byte, the same status, message and steps.

The oracle is the Python loop of cosim.master.loop run on the same FMUs: nothing of the C
loop is used to make it.
"""

from __future__ import annotations

import threading
from pathlib import Path

import numpy as np
import pytest

import cosim.master.compiled as compiled
import cosim.master.loop as loop
from cosim.master.checkpoint import read_checkpoint
from cosim.master.connections import CONTROLLER, PLANT, Connection
from cosim.master.errors import UserError
from cosim.master.interrupt import INTERRUPTED
from cosim.master.loop import Master
from cosim.master.recording import Recorder
from cosim.master.slaves import loaded
from cosim.studies.scenarios import checkpoint_path, run_scenario
from cosim.studies.wiring import loop_connections

SETS = {  # modelIdentifiers of plant and controller
    "python2": ("FingerPlant", "BacksteppingController"),
    "python3": ("FingerPlant3", "BacksteppingController3"),
    "native2": ("FingerPlantNative", "BacksteppingControllerNative"),
    "native3": ("FingerPlantNative3", "BacksteppingControllerNative3"),
    "native3 plant, python2 controller": ("FingerPlantNative3", "BacksteppingController"),
}
QUICK = ["python2", "python3"]
SLOW = [pytest.param(k, marks=pytest.mark.slow) for k in SETS if k not in QUICK]  # compile C
# outputs, connected inputs, parameters; Real, Integer and Boolean; some read only at
# recorded points
RECORD = {PLANT: ["theta1", "E", "tendon_tension", "theta1_limit", "start_at_equilibrium"],
          CONTROLLER: ["E", "s", "theta1", "k1", "law", "reference"]}
START = {PLANT: {}, CONTROLLER: {"reference": 1}}
DIVERGING = {"E_max": 1e9, "lambda": 1e8}  # the plant discards the step to 0.02 s


def _master_run(paths: dict, loop_name: str, out: Path, scheme: str = "gauss-seidel",
                interval: int = 1, stop: float = 0.5, start_time: float = 0.0,
                step: float = 0.01, connections: list | None = None, start: dict | None = None):
    with loaded(paths, echo=None) as slaves:
        master = Master(slaves, connections or loop_connections({}), step, start_time,
                        start_time + stop, scheme, loop=loop_name)
        columns = [f"{n}.{v}" for n, vs in RECORD.items() for v in vs]
        recorder = Recorder(columns, out / f"{loop_name}.csv", out / f"{loop_name}.npy")
        result = master.run(RECORD, recorder, start or START, output_interval=interval)
        # each slave's failed mark, and fmi3DoStep's out-arguments kept by an FMI 3.0 slave
        failed = {name: (s.failed, getattr(s, "last_step", None)) for name, s in slaves.items()}
    return result, failed


def _same(a, b) -> None:
    """Two runs' status, message, steps and rows, byte for byte."""
    assert (a.status, a.message, a.steps) == (b.status, b.message, b.steps)
    assert a.recorder.data.dtype == b.recorder.data.dtype
    assert a.recorder.data.tobytes() == b.recorder.data.tobytes()


@pytest.mark.parametrize("interval", [1, 7, 64])  # 64: only the first and last
@pytest.mark.parametrize("scheme", ["gauss-seidel", "jacobi"])
@pytest.mark.parametrize("fmu_set", QUICK + SLOW)
def test_the_c_loop_records_the_python_loops_bytes(fmu_named, tmp_path, fmu_set, scheme,
                                                   interval):
    paths = dict(zip((PLANT, CONTROLLER), map(fmu_named, SETS[fmu_set])))
    py, _ = _master_run(paths, "python", tmp_path, scheme, interval)
    c, _ = _master_run(paths, "compiled", tmp_path, scheme, interval)
    assert (py.loop, c.loop) == ("python", "compiled")
    assert py.status == "ok", py.message
    _same(py, c)
    assert len(c.recorder.data) == 50 // interval + 1 + (1 if 50 % interval else 0)
    assert c.recorder.data["plant.theta1"][-1] > 0.0  # the loop moved: a step response
    for ext in ("csv", "npy"):
        assert (tmp_path / f"python.{ext}").read_bytes() == (tmp_path / f"compiled.{ext}").read_bytes()


def test_a_run_of_many_chunks_and_looks_out_of_memory(fmu_named, tmp_path):
    """5000 points: chunks end at the looks (every 2000 points) and the rows go to the
    recorder 700 at a time and back as a map of the .npy (memory_bytes 0), every 3rd
    recorded: the Python loop's files and rows."""
    paths = {PLANT: fmu_named("FingerPlant"), CONTROLLER: fmu_named("BacksteppingController")}
    columns = [f"{n}.{v}" for n, vs in RECORD.items() for v in vs]
    data = {}
    for name in ("python", "compiled"):
        with loaded(paths, echo=None) as slaves:
            master = Master(slaves, loop_connections({}), 0.01, 0.0, 50.0, loop=name)
            recorder = Recorder(columns, tmp_path / f"{name}.csv", tmp_path / f"{name}.npy",
                                memory_bytes=0, chunk_rows=700)
            result = master.run(RECORD, recorder, START, output_interval=3)
        assert (result.status, result.loop, result.steps) == ("ok", name, 5000), result.message
        assert not recorder.in_memory
        data[name] = result.recorder.data.tobytes()
    assert data["python"] == data["compiled"]
    assert len(data["python"]) == (5000 // 3 + 2) * recorder.dtype.itemsize
    for ext in ("csv", "npy"):
        assert (tmp_path / f"python.{ext}").read_bytes() == (tmp_path / f"compiled.{ext}").read_bytes()


@pytest.mark.slow  # builds the trivial native pair
def test_the_benchs_trivial_native_pair_too(tmp_path):
    from cosim.studies.bench import trivial_native_pair

    pair = trivial_native_pair(tmp_path)
    if pair is None:
        pytest.skip("no C compiler for the trivial native pair")
    paths = dict(zip((PLANT, CONTROLLER), pair))
    py, _ = _master_run(paths, "python", tmp_path, interval=7)
    c, _ = _master_run(paths, "compiled", tmp_path, interval=7)
    assert c.loop == "compiled" and py.status == "ok"
    _same(py, c)


def test_time_is_t0_plus_k_h_to_the_bit(fmu_named, tmp_path):
    """An awkward start and step (0.3 s, 0.003 s): the C loop's t0 + k*h, recorded in the
    time column, is Python's to the last bit (a fused multiply-add or an accumulated time
    would differ in the last bit at many k)."""
    paths = {PLANT: fmu_named("FingerPlant"), CONTROLLER: fmu_named("BacksteppingController")}
    c, _ = _master_run(paths, "compiled", tmp_path, stop=0.3, start_time=0.3, step=0.003)
    assert c.status == "ok", c.message
    expected = np.array([0.3 + k * 0.003 for k in range(101)])
    assert c.recorder.data["time"].tobytes() == expected.tobytes()


def _scenario(fmu_set: str, fmu_named, monkeypatch, loop_name: str, **kw):
    monkeypatch.setenv(compiled.ENV, loop_name)
    plant, controller = map(fmu_named, SETS[fmu_set])
    run = run_scenario(plant, controller, kw.pop("scenario", "step"), 2, echo=None, **kw)
    assert run.result.loop == loop_name
    return run


@pytest.mark.parametrize("fmu_set", QUICK + SLOW)
@pytest.mark.parametrize("what, kw", [
    ("diverged", dict(stop_time=0.5, extra_start_values={"controller": DIVERGING})),
    ("joint limit", dict(stop_time=1.5, extra_start_values={"controller": {"step_amplitude": 60.0}})),
])
def test_a_failing_step_ends_as_in_the_python_loop(fmu_named, monkeypatch, fmu_set, what, kw):
    """The plant discards a step (its words: 'plant diverged', 'joint limit reached'): the
    same status, message (the FMU's words, then the call), steps and rows kept."""
    py = _scenario(fmu_set, fmu_named, monkeypatch, "python", **kw)
    c = _scenario(fmu_set, fmu_named, monkeypatch, "compiled", **kw)
    assert py.result.status == "failed" and ("diverged" if what == "diverged" else what) \
        in py.result.message, py.result.message
    _same(py.result, c.result)


@pytest.mark.parametrize("fmu_set", QUICK + SLOW)
def test_a_failing_exchange_call_ends_as_in_the_python_loop(fmu_named, tmp_path, fmu_set):
    """A connection from the plant's theta1_limit (pi) into the controller's fixed parameter
    k1: accepted while initializing, refused (fmi2Error / fmi3Error) by the first set of the
    stepping: the same failure, the same rows (none of the point whose exchange failed), the
    slave marked failed."""
    paths = dict(zip((PLANT, CONTROLLER), map(fmu_named, SETS[fmu_set])))
    bad = [*loop_connections({}), Connection(PLANT, "theta1_limit", CONTROLLER, "k1")]
    py, py_failed = _master_run(paths, "python", tmp_path, connections=bad)
    c, c_failed = _master_run(paths, "compiled", tmp_path, connections=bad)
    assert py.status == "failed" and "Set" in py.message, py.message
    _same(py, c)
    assert py_failed == c_failed and any(f for f, _ in c_failed.values())


@pytest.mark.parametrize("fmu_set", QUICK + SLOW)
def test_a_discarded_step_leaves_the_slaves_as_the_python_loop_does(fmu_named, tmp_path,
                                                                    fmu_set):
    """The plant discards the step to 0.02 s: the same failure and rows, and the same
    slaves' state after it: not failed (a discard), and an FMI 3.0 plant's fmi3DoStep
    out-arguments (event, terminate, early return, last time) as the Python loop kept them."""
    paths = dict(zip((PLANT, CONTROLLER), map(fmu_named, SETS[fmu_set])))
    start = {PLANT: {}, CONTROLLER: {"reference": 1, **DIVERGING}}
    py, py_slaves = _master_run(paths, "python", tmp_path, start=start)
    c, c_slaves = _master_run(paths, "compiled", tmp_path, start=start)
    assert py.status == "failed" and "DoStep failed with status 2" in py.message, py.message
    _same(py, c)
    assert py_slaves == c_slaves
    if SETS[fmu_set][0].endswith("3"):
        assert c_slaves[PLANT][1] is not None


@pytest.mark.parametrize("fmu_set", QUICK)
def test_an_interrupted_run_keeps_the_same_rows(fmu_named, monkeypatch, fmu_set):
    """INTERRUPTED set before the run: both loops stop at the first point, one row kept."""
    runs = []
    INTERRUPTED.set()
    try:
        for name in ("python", "compiled"):
            runs.append(_scenario(fmu_set, fmu_named, monkeypatch, name, stop_time=0.5))
    finally:
        INTERRUPTED.clear()
    assert runs[0].result.status == "interrupted" and len(runs[0].result.recorder) == 1
    _same(runs[0].result, runs[1].result)


class _InterruptAt:
    """A progress callback that sets INTERRUPTED at its calls-th call (as a Ctrl-C there)."""

    def __init__(self, calls: int) -> None:
        self.calls = calls

    def __call__(self, t: float, wall: float) -> None:
        self.calls -= 1
        if self.calls == 0:
            INTERRUPTED.set()


@pytest.mark.parametrize("fmu_set", QUICK)
def test_an_interrupt_between_chunks_stops_both_loops_at_the_same_point(fmu_named, monkeypatch,
                                                                        fmu_set):
    """Looks every 25 points, progress at each: INTERRUPTED set at the third (point 75);
    the C loop looks at it at the next chunk's first point, 76, as the Python loop does."""
    monkeypatch.setattr(loop, "PROGRESS_STEPS", 25)
    monkeypatch.setattr(loop, "PROGRESS_EVERY", 0.0)
    runs = []
    try:
        for name in ("python", "compiled"):
            runs.append(_scenario(fmu_set, fmu_named, monkeypatch, name, stop_time=1.0,
                                  progress=_InterruptAt(3)))
            INTERRUPTED.clear()
    finally:
        INTERRUPTED.clear()
    assert runs[0].result.status == "interrupted" and runs[0].result.steps == 76
    _same(runs[0].result, runs[1].result)


@pytest.mark.parametrize("fmu_set", QUICK + SLOW)
def test_checkpoints_and_a_resumed_run_are_the_python_loops(fmu_named, monkeypatch, tmp_path,
                                                            fmu_set):
    """Checkpoints every 30 points, every 7th recorded, an interrupt at point 121 (the last at 119): the
    checkpoint each loop leaves (step, rows' position, FMU states) is the same, and each
    run resumed in its own loop ends with the uninterrupted Python run's files."""
    monkeypatch.setattr(loop, "PROGRESS_STEPS", 40)
    monkeypatch.setattr(loop, "PROGRESS_EVERY", 0.0)
    kw = dict(scenario="cubic", stop_time=2.0, output_interval=7, chunk_rows=5)
    whole = _scenario(fmu_set, fmu_named, monkeypatch, "python", out_dir=tmp_path / "whole", **kw)
    assert whole.result.status == "ok", whole.result.message
    files, points = {}, {}
    for name in ("python", "compiled"):
        out = tmp_path / name
        try:
            stopped = _scenario(fmu_set, fmu_named, monkeypatch, name, out_dir=out,
                                checkpoint_every=30, progress=_InterruptAt(3), **kw)
        finally:
            INTERRUPTED.clear()
        assert stopped.result.status == "interrupted" and stopped.result.steps == 121
        cp = read_checkpoint(checkpoint_path(out, "cubic", 2))
        points[name] = (cp.step, cp.position, dict(cp.states))
        resumed = _scenario(fmu_set, fmu_named, monkeypatch, name, out_dir=out,
                            checkpoint_every=30, resume=True, **kw)
        assert resumed.result.status == "ok", resumed.result.message
        files[name] = [(out / f"cubic_law2.{ext}").read_bytes() for ext in ("csv", "npy")]
    assert points["python"] == points["compiled"] and points["python"][0] == 120
    whole_files = [(tmp_path / "whole" / f"cubic_law2.{ext}").read_bytes() for ext in ("csv", "npy")]
    assert files["python"] == files["compiled"] == whole_files


def test_what_the_c_loop_does_not_know_runs_in_python(fmu_named, tmp_path):
    """A reader replaced on the instance (a test's counter): "auto" takes the Python loop,
    "compiled" refuses in words; a bad loop name is refused naming it."""
    paths = {PLANT: fmu_named("FingerPlant"), CONTROLLER: fmu_named("BacksteppingController")}
    for name in ("auto", "compiled"):
        with loaded(paths, echo=None) as slaves:
            master = Master(slaves, loop_connections({}), 0.01, 0.0, 0.1, loop=name)
            slaves[PLANT].reader = slaves[PLANT].reader  # replaced on the instance
            recorder = Recorder(["plant.theta1"])
            if name == "compiled":
                with pytest.raises(UserError, match="plant slave's reader are replaced"):
                    master.run({PLANT: ["theta1"]}, recorder)
            else:
                assert master.run({PLANT: ["theta1"]}, recorder).loop == "python"
    with pytest.raises(ValueError, match="loop = 'fast' must be one of"):
        Master({}, [], 0.01, 0.0, 0.1, loop="fast")


def test_the_library_is_compiled_once_into_the_cache_by_concurrent_users(tmp_path, monkeypatch):
    """Four threads loading at once with an empty cache: one library file, no temporary
    left, and each thread loads a library that runs."""
    if compiled.compiler() is None:
        pytest.skip("no C compiler (cc or gcc) on PATH")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    results = []

    def load() -> None:
        results.append(compiled._load())

    threads = [threading.Thread(target=load) for _ in range(4)]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    assert all(lib is not None for lib, _ in results), results
    assert [p.name for p in (tmp_path / "fingerfmu").iterdir()] == \
        [f"stepping_loop-{compiled._key(compiled.compiler())}.so"]
    monkeypatch.setenv("PATH", str(tmp_path))  # no compiler at all
    assert compiled._load() == (None, "no C compiler (cc or gcc) on PATH")


def test_doctor_says_which_loop_runs_and_why(monkeypatch, tmp_path):
    """cosim doctor's line: Python when asked for, Python without a compiler (saying so),
    else the compiled library and its compiler."""
    monkeypatch.setattr(compiled, "_LIBRARY", None)  # this process's library, found again
    monkeypatch.setenv(compiled.ENV, "python")
    assert compiled.loop_status() == "stepping loop: Python (COSIM_LOOP=python)"
    monkeypatch.setenv(compiled.ENV, "auto")
    monkeypatch.setenv("PATH", str(tmp_path))
    assert compiled.loop_status() == "stepping loop: Python (no C compiler (cc or gcc) on PATH)"
    monkeypatch.undo()  # PATH, COSIM_LOOP and the process's library as they were
    if compiled.compiler() is None:
        pytest.skip("no C compiler (cc or gcc) on PATH")
    assert compiled.loop_status().startswith("stepping loop: compiled C for co-simulation FMUs (")
    assert "stepping_loop-" in compiled.loop_status()


@pytest.mark.slow  # builds a wheel: some 20 s
def test_the_wheel_ships_the_c_source(tmp_path):
    import shutil
    import subprocess
    import sys
    import zipfile

    root = Path(__file__).parents[1]
    tree = tmp_path / "tree"
    skip = shutil.ignore_patterns(".git", "*.egg-info", "__pycache__", ".pytest_cache",
                                  ".ruff_cache", ".venv", "results")
    shutil.copytree(root, tree, ignore=lambda d, names: set(skip(d, names)) | (
        {"build"} & set(names) if Path(d) == root else set()))
    subprocess.run([sys.executable, "-m", "pip", "wheel", str(tree), "-w", str(tmp_path / "w"),
                    "--no-deps", "-q"], check=True, capture_output=True, timeout=600)
    (wheel,) = (tmp_path / "w").glob("fingerfmu-*.whl")
    shipped = zipfile.ZipFile(wheel).read("cosim/master/stepping_loop.c")
    assert shipped == compiled.SOURCE.read_bytes()


@pytest.mark.parametrize("fmu_set", ["python3", pytest.param("native3", marks=pytest.mark.slow)])
def test_an_fmi3_boolean_set_ends_as_in_the_python_loop(fmu_named, tmp_path, fmu_set):
    """The plant's Boolean parameter start_at_equilibrium wired to itself (Jacobi: the get,
    then the set, through a buffer of C bools): set while initializing, refused by the
    stepping's first set; the same failure, rows and marks."""
    paths = dict(zip((PLANT, CONTROLLER), map(fmu_named, SETS[fmu_set])))
    bad = [*loop_connections({}), Connection(PLANT, "start_at_equilibrium", PLANT,
                                             "start_at_equilibrium")]
    py, py_failed = _master_run(paths, "python", tmp_path, "jacobi", connections=bad)
    c, c_failed = _master_run(paths, "compiled", tmp_path, "jacobi", connections=bad)
    assert py.status == "failed" and "fmi3SetBoolean" in py.message, py.message
    _same(py, c)
    assert py_failed == c_failed


@pytest.mark.parametrize("span, points, seconds, expected", [
    (1, 1, 0.0001, 2),  # quick: doubled
    (1024, 1024, 0.001, 2048), (2048, 2048, 0.001, 2048),  # up to CHUNK_POINTS
    (64, 10, 0.0001, 64),  # a chunk cut short by a look: no evidence, kept
    (64, 64, 0.03, 64),  # near CHUNK_SECONDS: kept
    (64, 64, 0.2, 32), (1, 1, 5.0, 1),  # slow: halved, down to one point
])
def test_a_chunks_length_follows_the_fmus_speed(span, points, seconds, expected):
    assert compiled._next_span(span, points, seconds) == expected


def test_chunks_of_one_point_record_the_python_loops_bytes(fmu_named, tmp_path, monkeypatch):
    """An FMU slower than CHUNK_SECONDS per step (made so by CHUNK_SECONDS 0) gets chunks of
    one point, so that Ctrl-C is looked at after every step: the same rows."""
    monkeypatch.setattr(compiled, "CHUNK_SECONDS", 0.0)
    calls = []
    real = compiled._next_span
    monkeypatch.setattr(compiled, "_next_span", lambda *a: calls.append(a) or real(*a))
    paths = dict(zip((PLANT, CONTROLLER), map(fmu_named, SETS["python2"])))
    py, _ = _master_run(paths, "python", tmp_path, interval=7)
    c, _ = _master_run(paths, "compiled", tmp_path, interval=7)
    assert c.loop == "compiled"
    _same(py, c)
    assert len(calls) == 50 and all(points == 1 for _, points, _ in calls)  # 50 steps of 0.01 s
