"""Flat memory over FMU lifecycles: each FMU instantiated, initialized, stepped and freed
thousands of times in a fresh child process (docs/write_memory.py's own measurement, with
fewer lifecycles than docs/memory.md's), the resident set's growth held to bounds taken
from that page's measurement, and what a Python FMU leaves allocated traced apart."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "docs" / "write_memory.py"
NATIVE_CYCLES = 20_000
PYTHON_CYCLES = 2_000
TRACE_CYCLES = 300  # traced twice: the second 300 are measured

# B per lifecycle, the least-squares slope of RSS after the warm-up, from docs/memory.md's
# measurement on the 2-core machine and these tests' own runs there:
# - native FMUs: 0.0 to 0.1 B over 10^5 lifecycles, 0.2 to 0.7 B over 2*10^4 (one 4 kB page
#   over 18000 lifecycles reads 0.2 B); 16 B leaves room for noise and still fails on an
#   instance left behind (the values alone of the plant's 32 variables are 256 B);
# - pythonfmu 0.7.0: 1.5 and 1.7 kB over 10^4, 1.9 kB over 2000, all of it the wrapper's
#   findClass (docs/memory.md, "Where a Python FMU's growth is kept"); 3 kB is that with
#   half again for the allocator's noise, far below a leaked slave (its variables, dicts
#   and integrator: tens of kB);
# - pythonfmu3 0.3.4: 14 and 1 B over 10^4, 120 to 430 B over 2000 (the allocator still
#   settling there); 1 kB.
SLOPE_BOUND = {"native": 16.0, "pythonfmu": 3072.0, "pythonfmu3": 1024.0}
NATIVE_IN_ALL = 1 << 20  # B: a native FMU's RSS growth over all its lifecycles (the target)
# B per lifecycle left allocated under tracemalloc: 1.34 and 1.48 kB measured for pythonfmu
# 0.7.0's pair (17.8 to 18.3 blocks per instance, its findClass), 26 to 60 B for pythonfmu3
# 0.3.4's (free lists settling, nothing per instance); a leaked slave would add tens of kB
TRACED_BOUND = {"pythonfmu": 2048.0, "pythonfmu3": 200.0}
NATIVE = ("FingerPlantNative", "BacksteppingControllerNative", "FingerPlantNative3",
          "BacksteppingControllerNative3")
PYTHON = {"FingerPlant": "pythonfmu", "BacksteppingController": "pythonfmu",
          "FingerPlant3": "pythonfmu3", "BacksteppingController3": "pythonfmu3"}


def measure(mode: str, fmu: Path, n: int) -> dict:
    """docs/write_memory.py --child MODE FMU N in a fresh process: its JSON."""
    r = subprocess.run([sys.executable, str(SCRIPT), "--child", mode, str(fmu), str(n)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    return json.loads(r.stdout.splitlines()[-1])


@pytest.mark.slow  # 2*10^4 lifecycles in a child process, about 3 s
@pytest.mark.parametrize("name", NATIVE)
def test_native_lifecycles_keep_memory_flat(fmu_named, name):
    m = measure("lifecycles", fmu_named(name), NATIVE_CYCLES)
    grown = m["after"] - m["before"]
    print(f"{name}: {grown / 1024:.1f} kB in all, {m['per_cycle']:.2f} B per lifecycle")
    assert len(m["samples"]) == 100 and m["cycles"] == NATIVE_CYCLES
    assert grown < NATIVE_IN_ALL
    assert m["per_cycle"] < SLOPE_BOUND["native"]


@pytest.mark.slow  # 2000 lifecycles of an embedded Python in a child process, 3 to 7 s
@pytest.mark.parametrize("name", PYTHON)
def test_python_lifecycles_grow_no_more_than_the_wrapper_keeps(fmu_named, name):
    m = measure("lifecycles", fmu_named(name), PYTHON_CYCLES)
    print(f"{name}: {m['per_cycle']:.0f} B per lifecycle, sys.path +{m['sys_path_added']}")
    assert m["per_cycle"] < SLOPE_BOUND[PYTHON[name]]
    # the wrappers put the resources folder in front of sys.path for every instance; the
    # slaves take it out again, so only the first instance's entry stays
    assert m["sys_path_added"] == 1


@pytest.mark.slow  # 600 lifecycles under tracemalloc in a child process, about 3 s
@pytest.mark.parametrize("name", PYTHON)
def test_what_a_python_lifecycle_leaves_allocated(fmu_named, name):
    m = measure("trace", fmu_named(name), TRACE_CYCLES)
    print(f"{name}: {m['bytes']:.0f} B per lifecycle traced, {m['sites']}")
    assert m["bytes"] < TRACED_BOUND[PYTHON[name]]
    assert m["sys_path_added"] == 0
    if PYTHON[name] == "pythonfmu":  # the wrapper's findClass: the MRO's list, reprs, bytes
        site = m["sites"][0]
        assert site["where"] == "fmi2Instantiate" and 15 <= site["blocks"] <= 20, m["sites"]


def test_the_slope_is_the_least_squares_fit():
    """slope() against numbers fitted by hand: y = 3x + 7 exactly, and a noisy line."""
    sys.path.insert(0, str(SCRIPT.parent))
    try:
        from write_memory import slope
    finally:
        sys.path.remove(str(SCRIPT.parent))
    assert slope([(x, 3 * x + 7) for x in range(1, 11)]) == pytest.approx(3.0, rel=1e-12)
    # (1, 1), (2, 3), (3, 2): mean x 2, mean y 2, sxy = 1, sxx = 2
    assert slope([(1, 1), (2, 3), (3, 2)]) == pytest.approx(0.5, rel=1e-12)
    assert slope([(5, 1), (5, 2)]) == 0.0
