"""The plant's words when a step ends outside |theta1| <= theta1_limit: "joint limit reached"
for a finite state, "plant diverged" for a non-finite one, the same in every plant FMU and
in the monolithic reference."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest

from cosim.studies.monolithic import Setup, sampled
from cosim.studies.scenarios import run_scenario
from fmu_src import model

# the pairs of one FMI version and language: (plant, controller) modelIdentifiers
PAIRS = {
    "python2": ("FingerPlant", "BacksteppingController"),
    "python3": ("FingerPlant3", "BacksteppingController3"),
    "native2": ("FingerPlantNative", "BacksteppingControllerNative"),
    "native3": ("FingerPlantNative3", "BacksteppingControllerNative3"),
}
QUICK = ["python2"]
DIVERGING = {"E_max": 1e9, "lambda": 1e8}
OTHERS = [pytest.param(k, marks=pytest.mark.slow) for k in ("python3", "native2", "native3")]


def _message(fmu_named, pair: str, controller: dict, plant: dict | None = None) -> str:
    plant_fmu, controller_fmu = (fmu_named(name) for name in PAIRS[pair])
    run = run_scenario(plant_fmu, controller_fmu, "step", 2, stop_time=1.5, echo=None,
                       extra_start_values={"controller": controller, "plant": plant or {}})
    assert run.result.status == "failed"
    return run.result.message


def _plant_words(message: str) -> str:
    """The plant's own sentence out of the master's failure message."""
    start = message.index("plant: ") + len("plant: ")
    return message[start:].splitlines()[0]


@pytest.mark.parametrize("pair", QUICK + OTHERS)
def test_a_60_rad_step_reaches_the_joint_limit(fmu_named, pair):
    """step_amplitude = 60 (rad, meant as degrees) drives theta1 at E_max = 24 V into the
    limit pi at 0.95 s with a finite state: the words say so, with the limit, theta1 and t,
    and the same words (to the last digit) as the pythonfmu plant's."""
    words = _plant_words(_message(fmu_named, pair, {"step_amplitude": 60.0}))
    assert words.startswith("joint limit reached in the step to t = 0.95 s: theta1 = 3.14"), words
    assert f"theta1_limit = {math.pi!r} rad" in words and "diverged" not in words
    if pair != "python2":
        assert words == _plant_words(_message(fmu_named, "python2", {"step_amplitude": 60.0}))


@pytest.mark.parametrize("pair", QUICK + OTHERS)
def test_a_non_finite_state_is_still_a_divergence(fmu_named, pair):
    """lambda = 1e8 and E_max = 1e9 V: the second step's 1e9 V throws the state to infinity
    (measured: theta1 = inf at 0.02 s): the words stay "plant diverged". (A finite state far
    past the limit, 1e162 rad with E_max = 1e7 V, is "joint limit reached": the joint stops
    the finger before any such angle.)"""
    words = _plant_words(_message(fmu_named, pair, DIVERGING))
    assert words.startswith("plant diverged in the step to t = 0.02 s: theta1 = inf rad"), words
    if pair != "python2":
        assert words == _plant_words(_message(fmu_named, "python2", DIVERGING))


def test_the_monolithic_reference_says_joint_limit_too():
    """The ZOH reference of the same 60 rad step stops at the limit with the same words."""
    setup = Setup(reference=model.ReferenceSettings(step_amplitude=60.0))
    tr = sampled(setup, 0.01, 1.5)
    assert tr.status == "failed"
    assert tr.message.startswith("joint limit reached in the step to t = 0.95 s"), tr.message
    assert f"theta1_limit = {math.pi!r} rad" in tr.message


@pytest.mark.parametrize("pair", QUICK + OTHERS)
def test_a_state_that_breaks_math_is_a_divergence_with_the_c_plants_words(fmu_named, pair):
    """theta1_limit = inf and E = 1e4 V held: in the step to 0.03 s the state overflows;
    C's cos(inf) is NaN where Python's math raises ValueError. Every plant discards the step
    with the same words (NaN state), none ends in an error or fatal status. fmpy's
    simulate_fmu runs in a child process: on an FMI 3.0 discard it raises without freeing
    the instance, which would stay alive in this process for the tests after it."""
    plant = str(fmu_named(PAIRS[pair][0]))
    child = subprocess.run([sys.executable, "-c", SIMULATE_HELD, plant], capture_output=True,
                           text=True, timeout=120, stdin=subprocess.DEVNULL)
    said = dict(line.split(": ", 1) for line in child.stdout.splitlines() if ": " in line)
    assert child.returncode == 0, child.stderr
    assert said["end"] in ("rows to 0.02", "fmi3DoStep failed with status 2 (discard)."), said
    assert said["words"].endswith(
        "plant diverged in the step to t = 0.03 s: theta1 = nan rad, omega1 = nan rad/s, "
        "tau_a = nan N.m (|theta1| bound theta1_limit = inf rad, E = 10000.0 V)"), said


# fmpy's simulate_fmu of a plant with E = 1e4 V held and no joint limit; prints how it ended
# ("rows to T", or the FMI 3.0 call's exception) and the last message that says "diverged"
SIMULATE_HELD = """
import math, os, sys
from fmpy import simulate_fmu
from fmpy.fmi1 import FMICallException
logs = []
def logger(*args):  # FMI 2.0: (component, instance, status, category, message); 3.0: 4
    m = args[-1]
    logs.append(m.decode() if isinstance(m, bytes) else m)
try:  # fmpy ends an FMI 2.0 run at a discard with its rows, raises on an FMI 3.0 one
    rows = simulate_fmu(sys.argv[1], stop_time=1.0, output_interval=0.01,
                        start_values={"theta1_limit": math.inf, "E": 1e4}, logger=logger)
    end = f"rows to {rows['time'][-1]:.6g}"
except FMICallException as exc:
    end = str(exc)
words = [w for w in logs if "diverged" in w]
print(f"end: {end}")
print(f"words: {words[-1] if words else ''}", flush=True)
os._exit(0)  # no interpreter finalization under a pythonfmu FMU still loaded
"""


def test_the_continuous_reference_ends_at_the_first_point_past_the_limit():
    """The continuous reference of the 60 rad step (Radau, controller inside) keeps the grid
    points up to the last within |theta1| <= theta1_limit and says "joint limit reached" at
    the next one: the same points, bit for bit, as the same run with no limit (which
    test_interrupts checks against one solve_ivp over the span), stopping at its first point
    past pi."""
    from cosim.studies.monolithic import continuous

    setup = Setup(reference=model.ReferenceSettings(step_amplitude=60.0))
    tr = continuous(setup, 2.0, output_step=0.01)
    assert tr.status == "failed" and tr.message.startswith("joint limit reached at t = ")
    free = continuous(Setup(reference=setup.reference, theta1_limit=math.inf), 2.0)
    assert free.status == "ok" and np.max(np.abs(free.theta1)) > math.pi  # it would pass pi
    first = int(np.flatnonzero(np.abs(free.theta1) > math.pi)[0])
    assert len(tr.time) == first and f"t = {free.time[first]:.6g} s" in tr.message
    assert np.array_equal(tr.theta1, free.theta1[:first])
    assert np.all(np.abs(tr.theta1) <= math.pi)
