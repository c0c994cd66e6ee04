"""Running a sweep from the client: the cluster (a local one, or a scheduler by address),
the check of its workers, the FMUs' plugin, the tasks (one run or a batch each, see
`batch_size`), and the rows in run order (`run_sweep`).
"""

from __future__ import annotations

import logging
import math
import os
import shlex
import tempfile
import time
import uuid
from collections.abc import Callable, Iterator
from contextlib import contextmanager, nullcontext
from pathlib import Path

from .collect import TIMEOUTS, answered, collect
from .security import tls_refusal
from .specs import RunSpec, SchedulerLost, SweepError, failed_rows
from .worker import (
    FmuFile,
    FmuPlugin,
    describe,
    fingerprint_function,
    project_fingerprint,
    run_batch,
    run_one,
    unfit_workers,
)

MAX_RUNS_PER_TASK = 32
TASKS_PER_WORKER = 8


def check_workers(client) -> None:
    """Stop with SweepError naming every worker that lacks this project or has another
    version (or other sources) of it than this client."""
    mine = project_fingerprint()
    try:
        theirs = answered(lambda: client.run(fingerprint_function(), on_error="return"),
                          "the version check on the workers")
    except TIMEOUTS as exc:
        raise SweepError(f"the sweep cannot start: {exc}") from exc
    bad = unfit_workers(mine, theirs)
    if bad:
        raise SweepError(
            "the sweep needs this project on every worker, the same version as here ("
            + describe(mine) + "):\n  " + "\n  ".join(bad)
            + "\ninstall it there (pip install fingerfmu==" + mine["version"]
            + ", or the same checkout) and restart those workers")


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
              on_rows: Callable[[list[dict]], None] | None = None,
              ) -> tuple[list[dict], float]:
    """All runs on Dask; returns one row per spec (in run order) and the runs per second.
    `start_values` ({role: {contract name: value}}) go to every run, under the spec's.
    `runs_per_task`: runs per Dask task (None: chosen from the runs and the workers there
    at the start, see `batch_size`). `on_rows(rows)` is told of the rows as they arrive
    (in the order they come; `resume.RowJournal` writes them).

    Raises SweepError (nothing run) when the scheduler cannot be reached within
    connect_timeout s, no worker is there within worker_timeout s, or a worker lacks this
    project's version; and (with the rows so far, the rest failed) when the scheduler is
    lost mid-sweep. Runs left when no worker was there for worker_timeout s become
    failed rows. Ctrl-C (cosim.master.interrupt.INTERRUPTED) raises SweepInterrupted with
    every row, the runs not done with the status NOT_RUN (see collect).
    """
    for name, value in (("connect_timeout", connect_timeout), ("worker_timeout", worker_timeout)):
        if not (value > 0 and math.isfinite(value)):
            raise ValueError(f"{name} = {value!r} must be > 0 (seconds)")
    batch_size(len(specs), 1, runs_per_task)  # a bad runs_per_task before any cluster
    files = (FmuFile.read(plant), FmuFile.read(controller))
    with workers_deaf_to_sigint() if scheduler is None else nullcontext():
        client, cluster, where = _connect(scheduler, workers, connect_timeout)
        try:
            _wait_for_workers(client, where, worker_timeout)
            threads = (lambda: workers) if cluster is not None else \
                (lambda: sum(answered(client.nthreads, "the scheduler's list of "
                                      "workers").values()))
            run_args = (scenario, law, stop_time, start_values)
            rows, rate = _with_plugin(client, files, specs, where, threads, run_args,
                                      runs_per_task, progress, worker_timeout, on_rows)
        finally:
            _close(client, cluster, connect_timeout)
    rows.sort(key=lambda r: r["run"])
    return rows, rate


# How long a local cluster may take to close: a few seconds, more on a busy machine
CLOSE_SECONDS = 60.0


def _close(client, cluster, connect_timeout: float) -> None:
    """The client closed within connect_timeout s, then the local cluster (if any) within
    CLOSE_SECONDS: a close that takes longer is given up, not waited for without end (the
    rows are whole by then; what is left ends with this process)."""
    try:
        client.close(timeout=connect_timeout)
    except TIMEOUTS:
        pass  # a scheduler gone or stuck: the client's connections end with this process
    if cluster is not None:
        try:
            cluster.close(timeout=CLOSE_SECONDS)
        except TIMEOUTS:
            pass  # its worker processes are this process's children: they end with it


# The Dask configuration of a local cluster's workers (its nannies hand it to the worker
# processes they start): no sampling profiler, which looks at the running task's stack
# every 10 ms for the dashboard's profile page (the local cluster has no dashboard), a
# few percent of a core taken from the runs
LOCAL_WORKER_CONFIG = {"distributed.worker.profile.enabled": False}


def _connect(scheduler: str | None, workers: int, connect_timeout: float):
    """(client, local cluster or None, where: the cluster in words)."""
    import dask
    from dask.distributed import Client, LocalCluster

    if scheduler is None:
        # no dashboard, and the scheduler's HTTP server on a free port (its default,
        # 8787, in use by another cluster, would be warned about); its workers without
        # Dask's sampling profiler (LOCAL_WORKER_CONFIG)
        with dask.config.set(LOCAL_WORKER_CONFIG):
            cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                   dashboard_address=None,
                                   scheduler_kwargs={"dashboard_address": "127.0.0.1:0"})
        return Client(cluster), cluster, f"the local cluster at {cluster.scheduler_address}"
    where = f"the Dask scheduler at {scheduler}"
    try:
        return Client(scheduler, timeout=connect_timeout), None, where
    except (OSError, *TIMEOUTS, ValueError) as exc:
        raise SweepError(tls_refusal(scheduler, exc) or
                         f"cannot reach {where} within {connect_timeout:g} s "
                         f"({type(exc).__name__}: {exc})") from exc


@contextmanager
def workers_deaf_to_sigint() -> Iterator[None]:
    """Within the block, the worker processes a local cluster starts ignore SIGINT from
    their first instruction on, so that a Ctrl-C at a terminal, which goes to the whole
    process group, reaches only this client, which stops the sweep (instead of killing
    every worker with a traceback and failing its runs). The processes are started by
    multiprocessing's spawn (Dask's default), here through a two-line shell script that
    sets SIGINT to ignored and then executes Python, which keeps it so: an ignored
    disposition survives exec, where a handler of this process would not; and this
    process's own handling of SIGINT never changes, so no Ctrl-C is lost meanwhile.
    POSIX only (elsewhere, and with Dask's fork method, nothing changes)."""
    import multiprocessing.spawn as spawn

    python = spawn.get_executable()
    if os.name != "posix" or not python:
        yield
        return
    with tempfile.TemporaryDirectory(prefix="fingerfmu-sweep-") as tmp:
        wrapper = Path(tmp) / "python-ignoring-sigint"
        wrapper.write_text(f'#!/bin/sh\ntrap "" INT\nexec {shlex.quote(os.fsdecode(python))} "$@"\n')
        wrapper.chmod(0o700)
        spawn.set_executable(str(wrapper))
        try:
            yield
        finally:
            spawn.set_executable(python)


# What quiet_dask puts into the environment of the processes started within it (the local
# cluster's scheduler and workers): Dask's log level, critical only (a worker whose heartbeat
# finds its scheduler gone, as after a Ctrl-C, logs an error with a traceback; what a run
# or a lost worker costs is in the rows, said by the client), and no warning from
# multiprocessing's resource tracker, which frees the semaphores of a client ended at once
# (a second Ctrl-C) and would say so.
QUIET_ENVIRONMENT = {"DASK_LOGGING__DISTRIBUTED": "critical",
                     "PYTHONWARNINGS": "ignore:resource_tracker:UserWarning"}


@contextmanager
def quiet_dask() -> Iterator[None]:
    """Dask's own log lines (warnings of cancelled tasks and of workers closing, which a
    Ctrl-C brings) kept off stderr: only its errors, here and in the local cluster's
    processes started within the block (they read QUIET_ENVIRONMENT as they start)."""
    before_env = {k: os.environ.get(k) for k in QUIET_ENVIRONMENT}
    logger = logging.getLogger("distributed")
    before_level = logger.level
    os.environ.update(QUIET_ENVIRONMENT)
    if before_env["PYTHONWARNINGS"]:
        os.environ["PYTHONWARNINGS"] += "," + before_env["PYTHONWARNINGS"]
    logger.setLevel(logging.ERROR)
    try:
        yield
    finally:
        logger.setLevel(before_level)
        for k, v in before_env.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _wait_for_workers(client, where: str, worker_timeout: float) -> None:
    """Wait for a worker, then check that every worker has this project's version."""
    try:
        client.wait_for_workers(1, timeout=worker_timeout)
    except TIMEOUTS as exc:
        raise SweepError(f"no worker joined {where} within {worker_timeout:g} s") from exc
    check_workers(client)


def _with_plugin(client, files: tuple[FmuFile, FmuFile], specs: list[RunSpec], where: str,
                 threads, run_args: tuple, runs_per_task: int | None, progress: bool,
                 worker_timeout: float, on_rows=None) -> tuple[list[dict], float]:
    """The rows and the runs per second, the FMUs carried by a plugin registered for the
    sweep and unregistered after it (unless the scheduler is gone)."""
    plugin = FmuPlugin(files, project_fingerprint(), uuid.uuid4().hex[:12])
    try:
        answered(lambda: client.register_plugin(plugin), "the sweep's FMUs sent to the workers")
    except TIMEOUTS as exc:
        raise SweepError(f"the sweep cannot start on {where}: {exc}") from exc
    gone = False
    try:
        args = (plugin.name, files[0].digest, files[1].digest, *run_args)
        try:
            k = batch_size(len(specs), threads(), runs_per_task)
        except (OSError, *TIMEOUTS) as exc:
            reason = f"lost {where} ({type(exc).__name__}: {exc})"
            raise SchedulerLost(reason, failed_rows(specs, reason)) from exc
        t0 = time.perf_counter()
        if k == 1:  # one run, one task
            futures = {client.submit(run_one, s, *args, pure=False): [s] for s in specs}
        else:
            batches = [specs[i:i + k] for i in range(0, len(specs), k)]
            futures = {client.submit(run_batch, b, *args, pure=False): b for b in batches}
        rows = collect(client, futures, where, progress, worker_timeout,
                       resubmit=lambda s: client.submit(run_one, s, *args, pure=False),
                       on_rows=on_rows)
        return rows, len(rows) / (time.perf_counter() - t0)
    except SchedulerLost:
        gone = True  # nothing more to ask it; the workers free their folders as they exit
        raise
    finally:
        if not gone and client.status == "running":
            try:
                answered(lambda: client.unregister_worker_plugin(plugin.name),
                         "the sweep's FMUs removed from the workers")
            except Exception:  # noqa: BLE001 - cleanup must not hide the sweep's rows
                pass  # a worker gone meanwhile frees its folder as it exits
