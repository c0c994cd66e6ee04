"""`cosim sweep`: many closed-loop runs with varied parameters, spread over processes
with Dask (a local cluster by default, or a scheduler given by address).

Studies: `mismatch` draws the controller's copy of the plant parameters off by up to
±spread from the plant's, all at once (seeded, so a sweep can be repeated); `oat` sets one
at a time at -spread and +spread (`oat`: the runs, the ranking, the tornado figure);
`gains` is a grid over lambda and k1. Every run becomes one row (its parameters, settling time, overshoot, max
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
runs not done become failed rows with that reason. A lost scheduler (`SchedulerLost`) and
a worker that joins mid-sweep unfit for it (`UnfitWorker`: it would fail every run given
to it) stop the sweep with a `SweepError` whose rows hold every run, those not done failed
with the reason. Ctrl-C (`SweepInterrupted`) stops it too: nothing more starts, the tasks
running get a few seconds (`collect.GRACE_SECONDS`) to finish, and the runs not done are
rows with the status "not run" (`NOT_RUN`), not failed. The local cluster's worker
processes ignore SIGINT (`run.workers_deaf_to_sigint`), so a Ctrl-C at a terminal, which
reaches the whole process group, stops the sweep rather than its workers.

Task size: a Dask task costs a few milliseconds of scheduling and transport, about as much
as one run of the native pair (docs/performance.md), so the runs can go to the workers in batches of
`runs_per_task` (one task, one list of rows; `auto`: about 8 tasks per worker thread, at
most 32 runs each). A batch on a worker that dies is run again whole; one whose workers
died more than allowed-failures times is split into its runs, one task each, so that only
a run that itself kills its workers becomes a failed row. A batch is done when all its runs
are: when the sweep stops early (Ctrl-C, a lost scheduler, no worker), the runs of an
unfinished batch are failed (or, on Ctrl-C, not run) rows, those it had already finished
on its worker included.

Resume: the sweep's identity is kept beside its CSV, which is written again, whole and
atomically, as rows arrive (`on_rows` of `run_sweep`), so that a sweep stopped in any
way (its process killed, its scheduler lost, Ctrl-C) resumes to the rows of a sweep never
stopped, running only the runs not done (`resume`). A cluster nobody else can use: a
tls:// scheduler with certificates (`security`).

The package: `specs` (the runs, the rows' fields, the errors), `worker` (what runs on a
worker), `collect` (the rows as the tasks complete), `run` (`run_sweep`: the cluster and
the tasks), `report` (CSV and figures), `resume` (identity, rows read back, the journal)
and `security` (TLS, the plain-address warning). The names below are the sweep's public ones,
as `cosim sweep` and scripts use them.
"""

from __future__ import annotations

from .collect import TIMEOUTS
from .oat import Effect, oat_effects, oat_specs, plot_tornado
from .report import plot_rows, write_rows
from .run import MAX_RUNS_PER_TASK, TASKS_PER_WORKER, batch_size, check_workers, run_sweep
from .specs import (
    FIELDS,
    MISMATCH,
    NOT_RUN,
    RunSpec,
    SchedulerLost,
    SweepError,
    SweepInterrupted,
    UnfitWorker,
    gain_specs,
    mismatch_specs,
)
from .worker import FmuFile, FmuPlugin, describe, project_fingerprint, run_batch, run_one

__all__ = [
    "FIELDS", "MAX_RUNS_PER_TASK", "MISMATCH", "NOT_RUN", "TASKS_PER_WORKER", "TIMEOUTS",
    "Effect", "FmuFile", "FmuPlugin", "RunSpec", "SchedulerLost", "SweepError",
    "SweepInterrupted", "UnfitWorker", "batch_size", "check_workers", "describe",
    "gain_specs", "mismatch_specs", "oat_effects", "oat_specs", "plot_rows", "plot_tornado",
    "project_fingerprint", "run_batch", "run_one", "run_sweep", "write_rows",
]
