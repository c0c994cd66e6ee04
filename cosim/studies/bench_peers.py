"""The bench's native pair in other co-simulation masters, where their Python packages are
installed: ecos (ecospy) and libcosim (libcosimpy). Each runs the loop as an SSP package
exported by `cosim export-ssp` (the cubic, law 2, the same step and stop time), and its
stepping loop alone is timed, as the bench times ours (loading and initialization left
out). Both step every FMU on the previous outputs (Jacobi), where our master follows the
dependencies: the same calls per step, theta1 one step of delay apart (docs/hosts.md).
"""

from __future__ import annotations

import importlib
import importlib.metadata
import statistics
import time
from collections.abc import Callable
from pathlib import Path

from .scenarios import start_values
from .ssp import PARAMETER_SET, export_ssp

STEP = 0.01  # s


def _version(dist: str) -> str:
    try:
        return importlib.metadata.version(dist)
    except importlib.metadata.PackageNotFoundError:
        return "?"


def _ecos(ssp: Path, steps: int) -> float:
    """Seconds of ecos's `steps` steps of the package."""
    from ecospy import EcosSimulation

    sim = EcosSimulation(STEP, ssp_path=str(ssp))
    try:
        if not sim.init(0, PARAMETER_SET):
            raise RuntimeError(f"ecos could not initialize {ssp}")
        t = time.perf_counter()
        for _ in range(steps):
            sim.step()
        elapsed = time.perf_counter() - t
        sim.terminate()
    finally:
        sim.free()
    return elapsed


def _libcosim(ssp: Path, steps: int) -> float:
    """Seconds of libcosim's `steps` steps of the package."""
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level

    log_output_level(CosimLogLevel.ERROR)
    execution = CosimExecution.from_ssp_file(str(ssp))
    t = time.perf_counter()
    for _ in range(steps):
        execution.step()
    elapsed = time.perf_counter() - t
    del execution
    return elapsed


# label, Python module, distribution, how to time it
PEERS: tuple[tuple[str, str, str, Callable[[Path, int], float]], ...] = (
    ("ecos", "ecospy", "ecospy", _ecos),
    ("libcosim", "libcosimpy", "libcosimpy", _libcosim),
)


def time_peers(plant: Path, controller: Path, tmp: Path, repeats: int,
               stop_time: float = 10.0) -> dict[str, tuple[float | None, str]]:
    """{master's label with its version: (median µs per step, "") or (None, why not)} for
    each master of PEERS whose package imports; masters not installed are left out. The
    FMUs must be FMI 2.0 (libcosimpy 0.0.6 runs no FMI 3.0) and native (a pythonfmu FMU
    in another master's process needs its embedded Python released by hand)."""
    steps = round(stop_time / STEP)
    ssp = export_ssp(plant, controller, tmp / "bench_peers.ssp", start_values("cubic", 2, None),
                     STEP, steps * STEP)
    out: dict[str, tuple[float | None, str]] = {}
    for label, module, dist, run in PEERS:
        try:
            importlib.import_module(module)
        except ImportError:
            continue  # not installed: not a peer here
        except OSError as exc:  # installed, but its native library does not load
            out[f"{label} ({module} {_version(dist)})"] = (
                None, f"cannot load its library ({exc})")
            continue
        key = f"{label} ({module} {_version(dist)})"
        try:
            seconds = [run(ssp, steps) for _ in range(repeats)]
        except Exception as exc:  # noqa: BLE001 - another master's failure, in whatever
            # class its package raises, must not lose the bench: it is said in its words
            out[key] = (None, f"did not run the package ({exc})")
            continue
        out[key] = (statistics.median(seconds) / steps * 1e6, "")
    return out
