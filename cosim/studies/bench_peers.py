"""The bench's loop in other co-simulation masters, where their Python packages are
installed: OMSimulator (its Python API), ecos (ecospy) and libcosim (libcosimpy). Each runs
the loop as an SSP package exported by `cosim export-ssp` (the 10 s cubic, law 2, the same
step and stop time, the same FMUs), and its stepping loop alone is timed, as the bench
times ours (loading and initialization left out).

OMSimulator orders the calls by the declared dependencies, as our Gauss-Seidel master does;
ecos and libcosim step every FMU on the previous outputs (Jacobi): the same calls per step,
theta1 one step of delay apart (7.4e-4 rad on the cubic, docs/hosts.md). So each peer's
theta1 at the stop time is held to our run of its own ordering (`SCHEMES`), within
THETA1_TOLERANCE.

Every peer run is a child process of its own (`python -m cosim.studies.bench_peers`): a
master that crashes or cannot load a pair then gives words in its cell, not the end of the
bench; and a pythonfmu FMU's embedded Python, which is the child's own, is released after
the peer has freed it (as cosim's master does, `release_embedded_python`).
"""

from __future__ import annotations

import ctypes
import gc
import importlib.metadata
import importlib.util
import json
import os
import statistics
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

STEP = 0.01  # s
# rad: a peer's theta1 at the stop time against ours of the same ordering. OMSimulator and
# ecos accumulate time (t += h), which moves theta1 by 1.4e-14 rad (docs/hosts.md); one step
# of delay (the other ordering) is 7.4e-4 rad: 1e-9 lies far from both.
THETA1_TOLERANCE = 1e-9
CHILD_TIMEOUT = 300.0  # s, one peer run in its child process (loading and 1000 steps)


@dataclass(frozen=True)
class Peer:
    """Another master: its label, Python module, distribution and our scheme it matches."""

    label: str
    module: str
    dist: str
    scheme: str  # "gauss-seidel" or "jacobi": our ordering of the same calls


PEERS = (Peer("OMSimulator", "OMSimulator", "OMSimulator", "gauss-seidel"),
         Peer("ecos", "ecospy", "ecospy", "jacobi"),
         Peer("libcosim", "libcosimpy", "libcosimpy", "jacobi"))


@dataclass(frozen=True)
class PeerRun:
    """One master's median µs per step and theta1 at the stop time, or why there is none
    (`note`: "not installed ...", "cannot load: ...", "did not run: ...")."""

    us: float | None
    theta1: float | None = None
    note: str = ""


def _version(dist: str) -> str:
    try:
        return importlib.metadata.version(dist)
    except importlib.metadata.PackageNotFoundError:
        return "?"


def peer_label(peer: Peer) -> str:
    """'ecos (ecospy 0.7.2)': the master with the package and version that ran it."""
    return f"{peer.label} ({peer.module} {_version(peer.dist)})"


def installed(peer: Peer) -> bool:
    """Whether the peer's Python package is installed (importing it is the child's)."""
    return importlib.util.find_spec(peer.module) is not None


# --- in the child process: one run of one master -------------------------------------------


class CannotLoad(RuntimeError):
    """The master did not load or initialize the package: its cell says why."""


def _mapped_libraries() -> set[str]:
    with open("/proc/self/maps") as f:
        return {line.split(None, 5)[5].strip().removesuffix(" (deleted)")
                for line in f if len(line.split(None, 5)) == 6 and ".so" in line}


def _release_python_fmus(before: set[str]) -> None:
    """Release the embedded Python of the pythonfmu libraries the master loaded, once it
    has freed them: pythonfmu 0.7.0 and pythonfmu3 0.3.4 otherwise free it at exit after
    its static is gone (docs/hosts.md, Notes for FMU hosts)."""
    from cosim.master.fmi2 import release_embedded_python

    gc.collect()  # libcosimpy frees its execution in __del__
    for path in sorted(_mapped_libraries() - before):
        try:
            lib = ctypes.CDLL(path, mode=os.RTLD_NOLOAD)
        except OSError:
            continue  # unloaded meanwhile
        release_embedded_python(lib)


def _omsimulator(ssp: Path, steps: int) -> tuple[float, int, float]:
    """(seconds, steps timed, theta1) of OMSimulator's simulate() of the package."""
    from OMSimulator import SSP, CRef
    from OMSimulator.capi import Capi, Status

    # an FMI 3.0 plant makes OMSimulator see a loop at initialization, which its default
    # solver cannot solve without directional derivatives (docs/hosts.md); it changes
    # nothing for FMI 2.0 pairs
    Capi.setCommandLineOption("--algLoopSolver=fixedpoint")
    try:
        run = SSP(str(ssp)).instantiate()
    except Exception as exc:  # noqa: BLE001 - OMSimulator raises plain Exception and others
        raise CannotLoad(str(exc) or type(exc).__name__) from None
    try:
        if Capi.setResultFile(run.modelName, "", 1) != Status.ok:
            raise CannotLoad("setResultFile refused to switch the result file off")
        run.setStopTime(steps * STEP)
        run.setFixedStepSize(STEP)  # its Python import reads no step from the package
        try:
            run.initialize()
        except RuntimeError as exc:
            raise CannotLoad(str(exc)) from None
        t = time.perf_counter()
        run.simulate()
        elapsed = time.perf_counter() - t
        theta1 = run.getValue(CRef("FingerLoop", "plant", "theta1"))
        run.terminate()
    finally:
        run.delete()  # else OMSimulator deletes it after this Python is finalized
    return elapsed, steps, theta1


def _ecos(ssp: Path, steps: int) -> tuple[float, int, float]:
    """(seconds, steps timed, theta1) of ecos's steps of the package."""
    from ecospy import EcosSimulation

    from .ssp import PARAMETER_SET

    try:
        sim = EcosSimulation(STEP, ssp_path=str(ssp))
    except Exception as exc:  # noqa: BLE001 - ecospy's classes, in its words
        raise CannotLoad(str(exc) or type(exc).__name__) from None
    try:
        if not sim.init(0, PARAMETER_SET):
            raise CannotLoad(f"ecos could not initialize {ssp.name}")
        t = time.perf_counter()
        for _ in range(steps):
            sim.step()
        elapsed = time.perf_counter() - t
        theta1 = sim.get_real("plant::theta1")
        sim.terminate()
    finally:
        sim.free()
    return elapsed, steps, theta1


def _libcosim(ssp: Path, steps: int) -> tuple[float, int, float]:
    """(seconds, steps timed, theta1) of libcosim's steps of the package. libcosim
    initializes in its first step, which is left out of the time; a last-value observer
    gives theta1."""
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver

    log_output_level(CosimLogLevel.ERROR)
    try:
        execution = CosimExecution.from_ssp_file(str(ssp))
    except Exception as exc:  # noqa: BLE001 - libcosimpy's classes, in its words
        raise CannotLoad(str(exc) or type(exc).__name__) from None
    plant = execution.slave_index_from_instance_name("plant")
    vr = next(v.reference for v in execution.slave_variables(plant) if v.name == b"theta1")
    observer = CosimObserver.create_last_value()
    execution.add_observer(observer)
    if not execution.step():
        raise CannotLoad("libcosim could not initialize and take the first step")
    t = time.perf_counter()
    for _ in range(steps - 1):
        execution.step()
    elapsed = time.perf_counter() - t
    theta1 = observer.last_real_values(plant, [vr])[0]
    del execution, observer
    return elapsed, steps - 1, theta1


RUNS: dict[str, Callable[[Path, int], tuple[float, int, float]]] = {
    "OMSimulator": _omsimulator, "ecos": _ecos, "libcosim": _libcosim}


def child(label: str, ssp: Path, steps: int) -> dict:
    """One run of master `label` (in this process): {"seconds", "steps", "theta1"}, or
    {"error": words}."""
    before = _mapped_libraries()
    try:
        seconds, timed, theta1 = RUNS[label](ssp, steps)
    except CannotLoad as exc:
        return {"error": f"cannot load: {exc}"}
    except ImportError as exc:
        return {"error": f"not installed: {exc}"}
    except OSError as exc:  # installed, but its native library does not load
        return {"error": f"cannot load its library: {exc}"}
    except Exception as exc:  # noqa: BLE001 - another master's failure, in whatever class
        return {"error": f"did not run: {type(exc).__name__}: {exc}"}
    finally:
        _release_python_fmus(before)
    return {"seconds": seconds, "steps": timed, "theta1": theta1}


# --- in the bench's process ----------------------------------------------------------------


def run_child(label: str, ssp: Path, steps: int, timeout: float = CHILD_TIMEOUT) -> dict:
    """child() in a process of its own: its JSON answer, or the words of its end."""
    try:
        out = subprocess.run([sys.executable, "-m", "cosim.studies.bench_peers", label,
                              str(ssp), str(steps)], capture_output=True, text=True,
                             timeout=timeout, cwd=ssp.parent)
    except subprocess.TimeoutExpired:
        return {"error": f"did not run: no answer within {timeout:g} s"}
    for line in reversed(out.stdout.splitlines()):
        if line.startswith("{"):
            return json.loads(line)
    why = f"signal {-out.returncode}" if out.returncode < 0 else f"exit status {out.returncode}"
    tail = " ".join(out.stderr.strip().splitlines()[-1:])
    return {"error": f"did not run: it ended with {why}" + (f" ({tail})" if tail else "")}


def time_peer(peer: Peer, ssp: Path, repeats: int, steps: int) -> PeerRun:
    """The peer's median µs per step over `repeats` runs (each in a child process) and its
    theta1 at the stop time (the last run's), or why there is none."""
    if not installed(peer):
        return PeerRun(None, note=f"not installed (pip install {peer.dist})")
    per_step, theta1 = [], None
    for _ in range(repeats):
        answer = run_child(peer.label, ssp, steps)
        if "error" in answer:
            return PeerRun(None, note=answer["error"])
        per_step.append(answer["seconds"] / answer["steps"] * 1e6)
        theta1 = answer["theta1"]
    return PeerRun(statistics.median(per_step), theta1)


def package(plant: Path, controller: Path, out: Path, stop_time: float) -> Path:
    """The bench's loop as an SSP package: the cubic, law 2, STEP, to stop_time."""
    from .scenarios import start_values
    from .ssp import export_ssp

    steps = round(stop_time / STEP)
    return export_ssp(plant, controller, out, start_values("cubic", 2, None), STEP, steps * STEP)


# the pairs `cosim bench --peers` runs: (label, FMI version)
PAIRS = (("pythonfmu pair (FMI 2.0)", "2.0"), ("native pair (FMI 2.0)", "2.0"),
         ("native pair (FMI 3.0)", "3.0"))
# what a master is known not to run, said after its own words when it cannot load a pair
UNSUPPORTED = {("libcosim", "3.0"): "libcosimpy 0.0.6's libcosim runs FMI 1.0 and 2.0 only"}


@dataclass(frozen=True)
class PairRuns:
    """One pair in every master: ours (its median µs per step, theta1 at the stop time of
    each ordering) and each peer's run, by peer label; or why the pair is missing."""

    label: str
    fmi: str
    ours_us: float | None
    ours_theta1: dict[str, float]  # scheme -> theta1 at the stop time
    peers: dict[str, tuple[Peer, PeerRun]]
    note: str = ""


def _ours(plant: Path, controller: Path, stop_time: float, scheme: str = "gauss-seidel"
          ) -> tuple[float, float]:
    """(µs per step, theta1 at the stop time) of our master's run of the pair, recording
    theta1 alone. RunResult.wall_time holds the initialization too (for the native pair
    about a tenth of its 1000 steps): a run of one step, timed the same way, is taken off,
    and the difference divided by the steps after the first."""
    from .scenarios import run_scenario

    def run(stop: float):
        done = run_scenario(plant, controller, "cubic", 2, STEP, stop, scheme=scheme,
                            echo=None, record=["plant.theta1"])
        if done.result.status != "ok":
            raise RuntimeError(f"our master's run of {plant.name} + {controller.name} ended "
                               f"{done.result.status}: {done.result.message}")
        return done.result

    whole = run(stop_time)
    theta1 = float(whole.recorder.column("plant.theta1")[-1])
    if whole.steps < 2:
        return whole.wall_time / whole.steps * 1e6, theta1
    first = run(STEP)  # initialization and one step
    return (whole.wall_time - first.wall_time) / (whole.steps - 1) * 1e6, theta1


def compare(pairs: dict[str, tuple[Path, Path] | str], tmp: Path, repeats: int = 3,
            stop_time: float = 10.0) -> list[PairRuns]:
    """Each pair (label of PAIRS: its FMUs, or why there are none) in our master and in
    every peer, `repeats` rounds that go round the masters (ours, then each peer), so a
    change of the machine's speed falls on all alike; medians of the rounds."""
    steps = round(stop_time / STEP)
    out = []
    for label, fmi in PAIRS:
        fmus = pairs.get(label, "not given")
        if isinstance(fmus, str):
            out.append(PairRuns(label, fmi, None, {}, {}, fmus))
            continue
        ssp = package(*fmus, tmp / f"peers_{len(out)}.ssp", stop_time)
        ours, answers = [], {p.label: [] for p in PEERS if installed(p)}
        theta1 = {}
        for _ in range(repeats):
            us, theta1["gauss-seidel"] = _ours(*fmus, stop_time)
            ours.append(us)
            for name, runs in answers.items():
                if not runs or "error" not in runs[-1]:  # a peer that failed is not asked again
                    runs.append(run_child(name, ssp, steps))
        theta1["jacobi"] = _ours(*fmus, stop_time, "jacobi")[1]
        peers = {peer_label(p): (p, _peer_run(p, fmi, answers.get(p.label))) for p in PEERS}
        out.append(PairRuns(label, fmi, statistics.median(ours), theta1, peers))
    return out


def _peer_run(peer: Peer, fmi: str, answers: list[dict] | None) -> PeerRun:
    """A peer's PeerRun from its children's answers (None: it is not installed)."""
    if answers is None:
        return PeerRun(None, note=f"not installed (pip install {peer.dist})")
    failed = next((a["error"] for a in answers if "error" in a), None)
    if failed is not None:
        known = UNSUPPORTED.get((peer.label, fmi))
        return PeerRun(None, note=failed + (f" ({known})" if known and
                                            failed.startswith("cannot load") else ""))
    per_step = [a["seconds"] / a["steps"] * 1e6 for a in answers]
    return PeerRun(statistics.median(per_step), answers[-1]["theta1"])


def peers_table(runs: list[PairRuns], repeats: int, steps: int) -> list[str]:
    """The side-by-side table: each pair in ours and in each peer, µs per step, our cost
    against theirs, and theta1 at the stop time against ours of the same ordering."""
    lines = [f"the same loop in other masters: the cubic, law 2, {steps} steps of {STEP:g} s, "
             f"the stepping loop alone (loading and initialization left out; ours: the "
             f"master's loop less a run of one step), median of {repeats} "
             f"{'run' if repeats == 1 else 'runs'}; theta1 at the stop time against ours of "
             f"the same ordering, within {THETA1_TOLERANCE:g} rad",
             f"{'pair':<26} {'master':<42} {'us per step':>11}  {'ours / it':>9}  "
             f"|theta1 - ours| rad"]
    for pair in runs:
        if pair.ours_us is None:
            lines.append(f"{pair.label:<26} {'-':<42} {pair.note}")
            continue
        lines.append(f"{pair.label:<26} {'cosim (ours, gauss-seidel)':<42} "
                     f"{pair.ours_us:11.1f}  {'-':>9}  -")
        for name, (peer, run) in pair.peers.items():
            if run.us is None:
                lines.append(f"{'':<26} {name:<42} {run.note}")
                continue
            dev = abs(run.theta1 - pair.ours_theta1[peer.scheme])
            verdict = "" if dev <= THETA1_TOLERANCE else " FAIL"
            lines.append(f"{'':<26} {name:<42} {run.us:11.1f}  {pair.ours_us / run.us:9.2f}  "
                         f"{dev:.1e} ({peer.scheme}){verdict}")
    return lines


def time_peers(plant: Path, controller: Path, tmp: Path, repeats: int,
               stop_time: float = 10.0) -> dict[str, tuple[float | None, str]]:
    """{master's label with its version: (median µs per step, "") or (None, why not)} for
    each master of PEERS whose package is installed, on one pair (the bench's native
    pair); masters not installed are left out."""
    steps = round(stop_time / STEP)
    ssp = package(plant, controller, tmp / "bench_peers.ssp", stop_time)
    return {peer_label(p): (run.us, run.note) for p in PEERS if installed(p)
            for run in (time_peer(p, ssp, repeats, steps),)}


def main(argv: list[str]) -> int:
    """`python -m cosim.studies.bench_peers MASTER SSP STEPS`: one run, one JSON line."""
    label, ssp, steps = argv[0], Path(argv[1]), int(argv[2])
    print(json.dumps(child(label, ssp, steps)), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
