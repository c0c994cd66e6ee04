"""`cosim sweep`: many closed-loop runs with varied parameters, spread over processes
with Dask (a local cluster by default, or a scheduler given by address).

Studies: `mismatch` draws the controller's copy of the plant parameters off by up to
±spread from the plant's (seeded, so a sweep can be repeated); `gains` is a grid over
lambda and k1. Every run becomes one row (its parameters, settling time, overshoot, max
error, peak voltage, status, message); a run that fails is a row too, never a lost sweep.

What travels to the workers: the FMUs' bytes, once per worker, inside a Dask worker plugin
(`FmuPlugin`, registered with the scheduler, which also hands it to workers that join
later). Each worker writes them into a temporary folder of its own, keyed by their
SHA-256 digests, loads them from there for every run (kept loaded between runs, see
`SlaveCache`) and frees both the loaded FMUs and the folder when the sweep ends. A run
names its FMUs by digest: nothing in it depends on the client's paths or working
directory. The code does not travel: every worker needs this project installed, the same
version with the same sources; `check_workers` compares them when the sweep starts.

Faults: a scheduler that cannot be reached within `connect_timeout` seconds, no worker
within `worker_timeout` seconds, or a worker unfit for the sweep raise `SweepError`
before any run starts. A worker that dies mid-sweep loses no row: Dask runs its runs again
elsewhere, and a run on which `distributed.scheduler.allowed-failures` + 1 workers died
becomes a failed row saying so. When no worker is left for `worker_timeout` seconds, the
runs not done become failed rows with that reason. A lost scheduler (`SchedulerLost`), a
worker that joins mid-sweep unfit for it (`UnfitWorker`: it would fail every run given to
it) and Ctrl-C (`SweepInterrupted`) stop the sweep with a `SweepError` whose rows hold
every run, those not done failed with the reason.

Task size: a Dask task costs a few milliseconds of scheduling and transport, about as much
as one run of the native pair (7 ms), so the runs can go to the workers in batches of
`runs_per_task` (one task, one list of rows; `auto`: about 8 tasks per worker thread, at
most 32 runs each). A batch on a worker that dies is run again whole; one whose workers
died more than allowed-failures times is split into its runs, one task each, so that only
a run that itself kills its workers becomes a failed row. A batch is done when all its runs
are: when the sweep stops early (Ctrl-C, a lost scheduler, no worker), the runs of an
unfinished batch are failed rows, those it had already finished on its worker included.
"""

from __future__ import annotations

import asyncio
import csv
import hashlib
import math
import random
import shutil
import tempfile
import threading
import time
import uuid
from dataclasses import dataclass
from pathlib import Path

from distributed import WorkerPlugin

from cosim.master.interrupt import INTERRUPTED
from cosim.master.slaves import SlaveCache
from fmu_src.contract import PLANT_PARAMETER_NAMES
from fmu_src.model import FingerParameters

from .scenarios import run_scenario

# Dask's timeouts: asyncio.TimeoutError, which is TimeoutError only from Python 3.11 on
TIMEOUTS = (TimeoutError, asyncio.TimeoutError)
FIELDS = ("run", "status", "settling_time_s", "overshoot_deg", "max_error_deg",
          "peak_voltage_V", "message")
# Parameters the mismatch study perturbs (g and the radii define the geometry, kept)
MISMATCH = ("m1", "m2", "l1", "l2", "J", "B", "m_slider", "k_s1", "k_s2", "L", "Ra", "Kt",
            "Kb")


@dataclass(frozen=True)
class RunSpec:
    """One run of a sweep: an index and the controller start values that differ."""

    index: int
    controller: tuple[tuple[str, float], ...]


def mismatch_specs(runs: int, spread: float = 0.2, seed: int = 1) -> list[RunSpec]:
    """Controller model parameters scaled by factors uniform in [1 - spread, 1 + spread]."""
    rng = random.Random(seed)
    nominal = FingerParameters()
    assert set(MISMATCH) <= set(PLANT_PARAMETER_NAMES)
    return [RunSpec(i, tuple((n, getattr(nominal, n) * rng.uniform(1 - spread, 1 + spread))
                             for n in MISMATCH)) for i in range(runs)]


def gain_specs(lams: list[float], k1s: list[float]) -> list[RunSpec]:
    """A grid over lambda and k1."""
    return [RunSpec(i, (("lambda", lam), ("k1", k1)))
            for i, (lam, k1) in enumerate((a, b) for a in lams for b in k1s)]


class SweepError(RuntimeError):
    """The sweep cannot go on: the scheduler cannot be reached or was lost, no worker
    joined, or a worker lacks this project or has another version of it. `rows`, when the
    sweep had started: one per run in run order, those not done failed with the reason."""

    def __init__(self, message: str, rows: list[dict] | None = None) -> None:
        super().__init__(message)
        self.rows = rows or []


class SweepInterrupted(SweepError):
    """Ctrl-C (SIGINT, see cosim.interrupt) during the sweep: the runs not done are
    cancelled; `rows` holds every run, those not done failed."""


class SchedulerLost(SweepError):
    """The connection to the scheduler broke mid-sweep (`rows`: every run, those not done
    failed)."""


class UnfitWorker(SweepError):
    """Raised by a run on a worker that cannot run the sweep (it joined after the start
    with another version of this project, or without the sweep's FMUs): the sweep stops."""


@dataclass(frozen=True)
class FmuFile:
    """An FMU as it travels to the workers: its file name, SHA-256 digest and bytes."""

    name: str
    digest: str
    data: bytes

    @classmethod
    def read(cls, path: str | Path) -> FmuFile:
        """The FMU at `path` (FileNotFoundError naming it if there is none)."""
        p = Path(path)
        if not p.is_file():
            raise FileNotFoundError(f"FMU not found: {path}")
        data = p.read_bytes()
        return cls(p.name, hashlib.sha256(data).hexdigest(), data)


def _fingerprint_function():
    """A function, pickled by value (it is local), that tells which version of this project
    a process has: {"version": ..., "sources": digest of the packages' sources, "python":
    ...}; "error" instead when the project is not installed there. It imports nothing of
    the project, so it runs on a worker that lacks it. In a process that has imported this
    module, the answer is the one of that import (the code it runs, even if the files have
    changed since)."""

    def fingerprint() -> dict[str, str]:
        import hashlib as _hashlib
        import importlib.metadata as _metadata
        import importlib.util as _util
        import os as _os
        import platform as _platform
        import sys as _sys

        loaded = getattr(_sys.modules.get("cosim.sweep"), "FINGERPRINT_AT_IMPORT", None)
        if loaded is not None:
            return dict(loaded)
        out = {"python": _platform.python_version()}
        try:
            out["version"] = _metadata.version("fingerfmu")
        except _metadata.PackageNotFoundError:
            return {**out, "error": "the fingerfmu project is not installed"}
        except Exception as exc:  # noqa: BLE001 - a broken install is reported, not raised
            return {**out, "error": f"the fingerfmu project's metadata cannot be read "
                                    f"({type(exc).__name__}: {exc})"}
        h = _hashlib.sha256()
        for package in ("cosim", "fmu_src"):
            spec = _util.find_spec(package)
            if spec is None or not spec.submodule_search_locations:
                return {**out, "error": f"fingerfmu {out['version']} is installed but its "
                                        f"package {package} cannot be imported"}
            root = list(spec.submodule_search_locations)[0]
            for folder, dirs, files in _os.walk(root):  # top-down, in sorted order
                dirs[:] = sorted(d for d in dirs if d != "__pycache__")
                for f in sorted(files):
                    if f.endswith((".py", ".c")):
                        path = _os.path.join(folder, f)
                        h.update(f"{package}/{_os.path.relpath(path, root)}\0".encode())
                        with open(path, "rb") as fh:
                            h.update(fh.read())
        out["sources"] = h.hexdigest()[:16]
        return out

    return fingerprint


def project_fingerprint() -> dict[str, str]:
    """This process's version of the project, as it was when this module was imported
    (see `_fingerprint_function`)."""
    return dict(FINGERPRINT_AT_IMPORT)


FINGERPRINT_AT_IMPORT: dict[str, str] = _fingerprint_function()()


def describe(fp: dict[str, str]) -> str:
    """A fingerprint as text: 'fingerfmu 0.1.0 (sources 0123abcd..., Python 3.11.2)'."""
    if "error" in fp:
        return f"{fp['error']} (Python {fp.get('python', '?')})"
    return f"fingerfmu {fp['version']} (sources {fp['sources']}, Python {fp['python']})"


def unfit_workers(mine: dict[str, str], theirs: dict[str, object]) -> list[str]:
    """One line per worker whose fingerprint differs from `mine` (version or sources), or
    on which the check failed; Python versions are shown, not compared."""
    lines = []
    for address, fp in sorted(theirs.items()):
        if isinstance(fp, BaseException):
            lines.append(f"worker {address}: the version check failed there "
                         f"({type(fp).__name__}: {fp})")
        elif not isinstance(fp, dict):
            lines.append(f"worker {address}: the version check returned {fp!r}")
        elif "error" in fp:
            lines.append(f"worker {address}: {describe(fp)}")
        elif (fp.get("version"), fp.get("sources")) != (mine["version"], mine["sources"]):
            lines.append(f"worker {address} has {describe(fp)}")
    return lines


def check_workers(client) -> None:
    """Stop with SweepError naming every worker that lacks this project or has another
    version (or other sources) of it than this client."""
    mine = project_fingerprint()
    theirs = client.run(_fingerprint_function(), on_error="return")
    bad = unfit_workers(mine, theirs)
    if bad:
        raise SweepError(
            "the sweep needs this project on every worker, the same version as here ("
            + describe(mine) + "):\n  " + "\n  ".join(bad)
            + "\ninstall it there (pip install fingerfmu==" + mine["version"]
            + ", or the same checkout) and restart those workers")


class FmuPlugin(WorkerPlugin):
    """Carries the sweep's FMUs to each worker (the scheduler hands it to every worker,
    including those that join later). On a worker, `setup` writes them into a temporary
    folder of that worker's own, one file per digest, and drops the bytes; runs take the
    files by digest and a per-thread `SlaveCache`; `teardown` (at the end of the sweep, when
    the client unregisters the plugin, or when the worker closes) frees the kept FMUs and
    removes the folder. A worker whose project differs from the client's (`fingerprint`)
    gets no files, and its runs fail with the reason."""

    def __init__(self, fmus: tuple[FmuFile, ...], fingerprint: dict[str, str], token: str):
        self.fmus = fmus
        self.fingerprint = fingerprint
        self.name = f"fingerfmu-sweep-{token}"
        self.folder: str | None = None
        self.paths: dict[str, str] = {}
        self.problem: str | None = None
        self._caches: dict[int, SlaveCache] = {}
        self._lock: threading.Lock | None = None

    def __getstate__(self) -> dict:
        state = dict(self.__dict__)
        state["_lock"] = None
        state["_caches"] = {}
        return state

    def setup(self, worker) -> None:
        """Write the FMUs into this worker's own temporary folder."""
        self._lock = threading.Lock()
        mine = project_fingerprint()
        if unfit_workers(self.fingerprint, {worker.address: mine}):
            self.problem = (f"worker {worker.address}: {describe(mine)}; the client: "
                            f"{describe(self.fingerprint)}")
            self.fmus = ()
            return
        self.folder = tempfile.mkdtemp(prefix="fingerfmu-fmus-")
        for f in self.fmus:
            folder = Path(self.folder) / f.digest
            folder.mkdir(exist_ok=True)
            path = folder / f.name
            path.write_bytes(f.data)
            if hashlib.sha256(path.read_bytes()).hexdigest() != f.digest:
                raise OSError(f"{path}: written FMU does not match its digest {f.digest}")
            self.paths[f.digest] = str(path)
        self.fmus = ()  # the files hold them now

    def cache(self) -> SlaveCache:
        """The calling thread's cache of loaded FMUs (one per thread, see SlaveCache)."""
        assert self._lock is not None, "FmuPlugin.setup has not run"
        with self._lock:
            return self._caches.setdefault(threading.get_ident(), SlaveCache())

    def teardown(self, worker) -> None:
        """Free the kept FMUs and remove the folder."""
        if self._lock is not None:
            with self._lock:
                caches = list(self._caches.values())
                self._caches.clear()
            for c in caches:
                c.close()
        if self.folder is not None:
            shutil.rmtree(self.folder, ignore_errors=True)
            self.folder = None
        self.paths = {}


def run_one(spec: RunSpec, plugin: str, plant: str, controller: str, scenario: str, law: int,
            stop_time: float, fixed: dict[str, dict[str, float | int | bool]] | None = None
            ) -> dict[str, object]:
    """One closed-loop run as a row, on a Dask worker holding the FmuPlugin named `plugin`;
    the FMUs are given by digest; `fixed`: start values of every run ({role: {name: value}},
    the spec's controller values over them). Any failure of the run is caught into the row; a worker
    unfit for the sweep raises UnfitWorker instead (the sweep stops: such a worker would
    fail every run it is given, at once)."""
    from distributed import get_worker

    worker = get_worker()
    fmus = worker.plugins.get(plugin)
    if not isinstance(fmus, FmuPlugin):
        raise UnfitWorker(f"worker {worker.address} has not received the sweep's FMUs "
                          f"(no worker plugin {plugin})")
    if fmus.problem is not None:
        raise UnfitWorker(fmus.problem)
    row: dict[str, object] = {"run": spec.index, **dict(spec.controller)}
    try:
        run = run_scenario(fmus.paths[plant], fmus.paths[controller], scenario, law,
                           stop_time=stop_time,
                           extra_start_values=_start_values(fixed, spec), echo=None,
                           cache=fmus.cache())
        m = run.metrics
        row.update(status=run.result.status,
                   message=" | ".join(run.result.message.splitlines()))
        if m is not None:
            row.update(settling_time_s=m.settling_time, overshoot_deg=m.overshoot_deg,
                       max_error_deg=m.max_error_deg, peak_voltage_V=m.peak_voltage)
    except Exception as exc:  # noqa: BLE001 - a sweep keeps every run, failed ones too
        row.update(status="error", message=f"{type(exc).__name__}: {exc}")
    return row


def _start_values(fixed: dict[str, dict] | None, spec: RunSpec) -> dict[str, dict]:
    """A run's extra start values: the fixed ones, the spec's controller values over them."""
    fixed = fixed or {}
    return {"plant": dict(fixed.get("plant", {})),
            "controller": {**fixed.get("controller", {}), **dict(spec.controller)}}


def run_batch(specs: list[RunSpec], *args) -> list[dict[str, object]]:
    """run_one for each spec, in one Dask task (args: run_one's after the spec)."""
    return [run_one(spec, *args) for spec in specs]


def _failed_row(spec: RunSpec, message: str) -> dict[str, object]:
    return {"run": spec.index, **dict(spec.controller), "status": "error", "message": message}


def _failed_rows(specs: list[RunSpec], message: str) -> list[dict[str, object]]:
    return [_failed_row(s, message) for s in specs]


MAX_RUNS_PER_TASK = 32
TASKS_PER_WORKER = 8


def batch_size(runs: int, workers: int, runs_per_task: int | None) -> int:
    """Runs per Dask task: runs_per_task, or (None) about TASKS_PER_WORKER tasks per worker
    thread (`workers`: how many threads run tasks) and at most MAX_RUNS_PER_TASK runs each."""
    if runs_per_task is not None:
        if runs_per_task < 1:
            raise ValueError(f"runs_per_task = {runs_per_task!r} must be >= 1")
        return runs_per_task
    return max(1, min(MAX_RUNS_PER_TASK, runs // (TASKS_PER_WORKER * max(1, workers))))


def run_sweep(specs: list[RunSpec], plant: Path, controller: Path, scenario: str = "cubic",
              law: int = 2, stop_time: float = 10.0, workers: int = 2,
              scheduler: str | None = None, progress: bool = True,
              connect_timeout: float = 10.0, worker_timeout: float = 60.0,
              start_values: dict[str, dict[str, float | int | bool]] | None = None,
              runs_per_task: int | None = 1,
              ) -> tuple[list[dict], float]:
    """All runs on Dask; returns one row per spec (in run order) and the runs per second.
    `start_values` ({role: {contract name: value}}) go to every run, under the spec's.
    `runs_per_task`: runs per Dask task (None: chosen from the runs and the workers there
    at the start, see `batch_size`).

    Raises SweepError (nothing run) when the scheduler cannot be reached within
    connect_timeout s, no worker is there within worker_timeout s, or a worker lacks this
    project's version; and (with the rows so far, the rest failed) when the scheduler is
    lost mid-sweep. Runs left when no worker was there for worker_timeout s become
    failed rows.
    """
    for name, value in (("connect_timeout", connect_timeout), ("worker_timeout", worker_timeout)):
        if not (value > 0 and math.isfinite(value)):
            raise ValueError(f"{name} = {value!r} must be > 0 (seconds)")
    batch_size(len(specs), 1, runs_per_task)  # a bad runs_per_task before any cluster
    from dask.distributed import Client, LocalCluster

    files = (FmuFile.read(plant), FmuFile.read(controller))
    cluster = None
    if scheduler is None:
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                               dashboard_address=None)
        client = Client(cluster)
        where = f"the local cluster at {cluster.scheduler_address}"
    else:
        where = f"the Dask scheduler at {scheduler}"
        try:
            client = Client(scheduler, timeout=connect_timeout)
        except (OSError, *TIMEOUTS, ValueError) as exc:
            raise SweepError(f"cannot reach {where} within {connect_timeout:g} s "
                             f"({type(exc).__name__}: {exc})") from exc
    try:
        try:
            client.wait_for_workers(1, timeout=worker_timeout)
        except TIMEOUTS as exc:
            raise SweepError(f"no worker joined {where} within {worker_timeout:g} s") from exc
        check_workers(client)
        plugin = FmuPlugin(files, project_fingerprint(), uuid.uuid4().hex[:12])
        client.register_plugin(plugin)
        gone = False
        try:
            args = (plugin.name, files[0].digest, files[1].digest, scenario, law, stop_time,
                    start_values)
            try:
                threads = workers if cluster is not None else sum(client.nthreads().values())
            except (OSError, *TIMEOUTS) as exc:
                reason = f"lost {where} ({type(exc).__name__}: {exc})"
                raise SchedulerLost(reason, _failed_rows(specs, reason)) from exc
            k = batch_size(len(specs), threads, runs_per_task)
            t0 = time.perf_counter()
            if k == 1:  # one run, one task
                futures = {client.submit(run_one, s, *args, pure=False): [s] for s in specs}
            else:
                batches = [specs[i:i + k] for i in range(0, len(specs), k)]
                futures = {client.submit(run_batch, b, *args, pure=False): b for b in batches}
            rows = _collect(client, futures, where, progress, worker_timeout,
                            resubmit=lambda s: client.submit(run_one, s, *args, pure=False))
            rate = len(rows) / (time.perf_counter() - t0)
        except SchedulerLost:
            gone = True  # nothing more to ask it; the workers free their folders as they exit
            raise
        finally:
            if not gone and client.status == "running":
                try:
                    client.unregister_worker_plugin(plugin.name)
                except Exception:  # noqa: BLE001 - cleanup must not hide the sweep's rows
                    pass  # a worker gone meanwhile frees its folder as it exits
    finally:
        client.close(timeout=connect_timeout)
        if cluster is not None:
            cluster.close()
    rows.sort(key=lambda r: r["run"])
    return rows, rate


def _collect(client, futures: dict, where: str, progress: bool, worker_timeout: float,
             resubmit=None) -> list[dict]:
    """The rows of the futures (each of the specs it maps to: a run, or a batch of runs) as
    they complete. A run whose workers died (KilledWorker) is a failed row; when no worker
    is left for worker_timeout s, the runs not done are; a lost scheduler raises SweepError
    with every row (the runs not done failed). resubmit(spec): a future of one run, for the
    runs of a batch whose workers died (None: the batch's rows fail)."""
    import queue
    from concurrent.futures import CancelledError

    from distributed.scheduler import KilledWorker

    finished: queue.Queue = queue.Queue()
    for fut in futures:  # called in a thread of Dask's when the run ends, errs or is cancelled
        fut.add_done_callback(finished.put)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=sum(len(b) for b in futures.values()), desc="sweep", unit="run")
    rows: list[dict] = []
    pending = set(futures)
    alone_since: float | None = None

    def lost(reason: str, kind: type[SweepError] = SchedulerLost) -> SweepError:
        every = rows + [r for f in pending for r in _failed_rows(futures[f], reason)]
        return kind(reason, sorted(every, key=lambda r: r["run"]))

    try:
        while pending:
            if INTERRUPTED.is_set():  # Ctrl-C: keep what is done, cancel the rest
                client.cancel(list(pending))
                every = rows + [r for f in pending
                                for r in _failed_rows(futures[f], "interrupted (Ctrl-C)")]
                raise SweepInterrupted("sweep interrupted (Ctrl-C)",
                                       sorted(every, key=lambda r: r["run"]))
            try:
                fut = finished.get(timeout=0.5)
            except queue.Empty:
                fut = None
            if fut is not None:
                if fut not in pending:
                    continue
                try:
                    # a row held by a worker that died since is computed again, which never
                    # ends with no worker left: wait for it as long as for a worker
                    done = fut.result(timeout=max(5.0, worker_timeout))
                    done = done if isinstance(done, list) else [done]
                except TIMEOUTS:
                    try:
                        alive = len(client.nthreads())
                    except (OSError, *TIMEOUTS) as exc:
                        raise lost(f"lost {where} ({type(exc).__name__}: {exc})") from exc
                    if alive:  # it is being computed again: wait for it as for any run
                        fut.add_done_callback(finished.put)
                        continue
                    # its result went with its worker, and no worker is left to compute it
                    done = _failed_rows(futures[fut], f"no worker on {where} for {worker_timeout:g} s")
                except CancelledError as exc:
                    if client.status != "running":
                        raise lost(f"lost {where} ({type(exc).__name__}: {exc})") from exc
                    done = _failed_rows(futures[fut], f"cancelled: {exc}")
                except KilledWorker as exc:  # the workers running it died
                    batch = futures[fut]
                    if len(batch) > 1 and resubmit is not None:
                        # its runs again, one task each: only a run that kills its workers
                        # itself becomes a failed row
                        pending.discard(fut)
                        for spec in batch:
                            one = resubmit(spec)
                            futures[one] = [spec]
                            pending.add(one)
                            one.add_done_callback(finished.put)
                        continue
                    done = _failed_rows(batch, f"KilledWorker: {exc}")
                except OSError as exc:  # fetching the row: the connection to the scheduler
                    raise lost(f"lost {where} ({type(exc).__name__}: {exc})") from exc
                except Exception as exc:  # noqa: BLE001 - run_one keeps a run's own failures:
                    # this is a worker that cannot run the sweep (UnfitWorker, or one that
                    # cannot even load run_one), which would fail every run given to it
                    client.cancel(list(pending))
                    why = str(exc) if isinstance(exc, UnfitWorker) else \
                        f"{type(exc).__name__}: {exc}"
                    raise lost(f"the sweep stopped: {why}", SweepError) from exc
                pending.discard(fut)
                rows += done
                alone_since = None
                if bar is not None:
                    bar.update(len(done))
                continue
            if client.status != "running":
                raise lost(f"lost {where} (client {client.status})")
            try:
                n = len(client.nthreads())
            except (OSError, *TIMEOUTS) as exc:
                raise lost(f"lost {where} ({type(exc).__name__}: {exc})") from exc
            if n:
                alone_since = None
            elif alone_since is None:
                alone_since = time.monotonic()
            elif time.monotonic() - alone_since > worker_timeout:
                reason = f"no worker on {where} for {worker_timeout:g} s"
                gone = [r for f in pending for r in _failed_rows(futures[f], reason)]
                rows += gone
                if bar is not None:
                    bar.update(len(gone))
                client.cancel(list(pending))
                pending = set()
    finally:
        if bar is not None:
            bar.close()
    return rows


def write_rows(rows: list[dict], path: Path) -> None:
    """CSV with the sweep's varied parameters first, then the figures."""
    params = sorted({k for r in rows for k in r} - set(FIELDS))
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=["run", *params, *FIELDS[1:]])
        w.writeheader()
        for r in rows:
            w.writerow({k: r.get(k, "") for k in w.fieldnames})


def plot_rows(rows: list[dict], path: Path, title: str, study: str = "mismatch") -> Path:
    """The sweep's figures of merit against what it varied: for `mismatch`, max error
    against each perturbed parameter's relative error in the controller's model (one panel
    per parameter); for `gains`, max error (and settling time, when any run settles)
    against lambda, one line per k1. Failed runs are marked with a red x at the top."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ok = [r for r in rows if r.get("status") == "ok"]
    bad = [r for r in rows if r.get("status") != "ok"]
    if study == "mismatch":
        nominal = FingerParameters()
        names = [n for n in MISMATCH if any(n in r for r in rows)]
        cols = 4
        nrows = max(1, math.ceil(len(names) / cols))
        fig, axes = plt.subplots(nrows, cols, figsize=(12, 2.6 * nrows), sharey=True,
                                 squeeze=False)
        top = max([r["max_error_deg"] for r in ok] or [1.0])
        for ax, name in zip(axes.flat, names):
            base = getattr(nominal, name)
            ax.semilogy([100 * (r[name] / base - 1) for r in ok],
                        [r["max_error_deg"] for r in ok], "o", ms=3)
            if bad:
                ax.plot([100 * (r[name] / base - 1) for r in bad], [top] * len(bad), "rx")
            ax.set_xlabel(f"{name}: controller's model off by [%]", fontsize=8)
            ax.grid(True, alpha=0.3)
        for ax in axes.flat[len(names):]:
            ax.remove()  # no empty panels
        for row in axes:
            row[0].set_ylabel("max |e| [deg]")
    else:
        settles = any(r.get("settling_time_s") is not None for r in ok)
        panels = 2 if settles else 1
        fig, axes = plt.subplots(panels, 1, figsize=(8, 3.2 * panels), sharex=True,
                                 squeeze=False)
        k1s = sorted({r["k1"] for r in rows})
        for k1 in k1s:
            mine = sorted((r for r in ok if r["k1"] == k1), key=lambda r: r["lambda"])
            axes[0][0].semilogy([r["lambda"] for r in mine], [r["max_error_deg"] for r in mine],
                                "o-", label=f"k1 = {k1:g}")
            if settles:
                axes[1][0].plot([r["lambda"] for r in mine],
                                [r["settling_time_s"] if r.get("settling_time_s") is not None
                                 else math.nan for r in mine], "o-", label=f"k1 = {k1:g}")
        for r in bad:
            axes[0][0].axvline(r["lambda"], color="r", alpha=0.4)
        axes[0][0].set_ylabel("max |e| [deg]")
        axes[0][0].legend(fontsize=8)
        if settles:
            axes[1][0].set_ylabel("settling 2 % [s]")
        axes[-1][0].set_xlabel("lambda [1/s] (red: a failed run)")
        for ax in axes.flat:
            ax.grid(True, alpha=0.3)
    fig.suptitle(f"{title}: {len(ok)} ok, {len(bad)} failed" if rows else f"{title}: no runs")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
