"""The sweep's rows are the single runs' figures, and a failing run is a row; on a real
cluster (scheduler and workers started apart, a worker that cannot see the client's
files) the rows are the local sweep's, a worker killed mid-sweep loses no row, and the
exit status says whether every run was ok (0), some failed (1) or the sweep could not run
(2)."""

from __future__ import annotations

import csv
import importlib
import json
import os
import shlex
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest
from csv_watch import complete_at

from cosim.studies.scenarios import run_scenario
from cosim.studies.sweep import (
    TIMEOUTS,
    FmuFile,
    RunSpec,
    SchedulerLost,
    SweepError,
    SweepInterrupted,
    batch_size,
    describe,
    mismatch_specs,
    project_fingerprint,
    run_sweep,
    write_rows,
)
from cosim.studies.sweep import collect as collecting
from cosim.studies.sweep.collect import GRACE_SECONDS, NOT_RUN_WORDS, answered, collect


@pytest.mark.slow  # a local Dask cluster
def test_tiny_sweep_rows_match_single_runs(fmus, tmp_path):
    specs = mismatch_specs(2, 0.2, seed=3) + [RunSpec(2, (("L", -1.0),))]  # last one fails
    rows, rate = run_sweep(specs, fmus["plant"], fmus["controller"], "cubic", 2, 1.0,
                           workers=1, progress=False)
    assert [r["run"] for r in rows] == [0, 1, 2] and rate > 0
    for spec, row in zip(specs[:2], rows[:2]):
        single = run_scenario(fmus["plant"], fmus["controller"], "cubic", 2, stop_time=1.0,
                              extra_start_values={"controller": dict(spec.controller)}, echo=None)
        assert row["status"] == "ok"
        assert row["max_error_deg"] == single.metrics.max_error_deg
        assert row["peak_voltage_V"] == single.metrics.peak_voltage
        assert row["J"] == dict(spec.controller)["J"]
    assert rows[2]["status"] == "failed"
    assert "L = -1.0" in rows[2]["message"]  # the FMU's own words reach the row
    write_rows(rows, tmp_path / "s.csv")
    with open(tmp_path / "s.csv") as f:
        assert len(list(csv.DictReader(f))) == 3


@pytest.mark.parametrize(("runs", "workers", "given", "expected"), [
    (400, 2, None, 25),  # 16 tasks of 25 runs: 8 per worker
    (10_000, 2, None, 32),  # at most 32 runs per task
    (20, 2, None, 1),  # fewer runs than 8 tasks per worker: one run per task
    (400, 0, None, 32),  # no worker known yet: as for one
    (400, 2, 7, 7),  # as given
])
def test_batch_size_known_answers(runs, workers, given, expected):
    assert batch_size(runs, workers, given) == expected


def test_batch_size_rejects_less_than_one_run_per_task():
    with pytest.raises(ValueError, match="runs_per_task = 0 must be >= 1"):
        batch_size(10, 2, 0)


@pytest.mark.slow
def test_batched_sweep_rows_equal_one_run_per_task(fmus, local_rows):
    """The same 24 runs sent in tasks of 5 runs (the last of 4) to 2 workers: every row as
    the local sweep's of one run per task, in run order."""
    from dask.distributed import LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                      dashboard_address=None) as cluster:
        rows, rate = run_sweep(SPECS, fmus["plant"], fmus["controller"], "cubic", 2, STOP,
                               scheduler=cluster.scheduler_address, progress=False,
                               runs_per_task=5)
        prefix = cluster.scheduler.task_prefixes.get("run_batch")
        tasks = prefix.state_counts["memory"] if prefix is not None else 0
    assert tasks == 5  # ceil(24 / 5) batches went through that scheduler
    assert rows == local_rows and rate > 0


@pytest.mark.slow  # a Dask scheduler and worker
def test_sweep_runs_on_a_scheduler_given_by_address(fmus):
    """The same runs through a separately started Dask cluster, whose worker runs two
    threads (each with its own kept FMUs), give the same rows."""
    from dask.distributed import LocalCluster

    specs = mismatch_specs(6, 0.2, seed=5)
    local, _ = run_sweep(specs, fmus["plant"], fmus["controller"], "cubic", 2, 0.5,
                         workers=1, progress=False)
    with LocalCluster(n_workers=1, threads_per_worker=2, processes=True,
                      dashboard_address=None) as cluster:
        remote, rate = run_sweep(specs, fmus["plant"], fmus["controller"], "cubic", 2, 0.5,
                                 scheduler=cluster.scheduler_address, progress=False)
        prefix = cluster.scheduler.task_prefixes.get("run_one")
        ran_here = prefix.state_counts["memory"] if prefix is not None else 0
    assert ran_here == 6  # the runs went through that scheduler, not a cluster of its own
    assert rate > 0
    assert [r["status"] for r in remote] == ["ok"] * 6
    assert remote == local


# --- a real cluster: `dask scheduler` and `dask worker` as processes of their own ----------

START_TIMEOUT = 90.0  # s for a scheduler or a worker to come up on a busy 2-core machine


def free_port() -> int:
    """A loopback TCP port nothing listens on (bound, then released)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class ProcessCluster:
    """A scheduler and workers started with the `dask` command as separate processes, on
    127.0.0.1 with free ports, each in a working directory of its own; a worker may be
    started in its own mount namespace (`unshare --mount`) with folders hidden under empty
    tmpfs mounts, or files hidden under /dev/null. `close` ends them all."""

    def __init__(self, root: Path, scheduler_env: dict[str, str] | None = None) -> None:
        self.root = root
        self.procs: list[subprocess.Popen] = []
        self.workers: dict[str, subprocess.Popen] = {}  # by name
        folder = root / "scheduler"
        folder.mkdir(parents=True)
        info = folder / "scheduler.json"
        self._spawn([sys.executable, "-m", "dask", "scheduler", "--host", "127.0.0.1",
                     "--port", "0", "--no-dashboard", "--scheduler-file", str(info)],
                    folder, scheduler_env)
        deadline = time.monotonic() + START_TIMEOUT
        try:
            while not info.is_file() or not info.read_text().strip().endswith("}"):
                if time.monotonic() > deadline or self.procs[0].poll() is not None:
                    raise RuntimeError(f"no scheduler within {START_TIMEOUT} s: "
                                       f"{(folder / 'log').read_text()[-2000:]}")
                time.sleep(0.1)
            self.address = json.loads(info.read_text())["address"]
        except BaseException:
            self.close()
            raise

    def _spawn(self, cmd: list[str], cwd: Path, env: dict[str, str] | None) -> subprocess.Popen:
        log = open(cwd / "log", "w")
        p = subprocess.Popen(cmd, cwd=cwd, stdout=log, stderr=subprocess.STDOUT,
                             stdin=subprocess.DEVNULL, env={**os.environ, **(env or {})},
                             start_new_session=True)
        log.close()
        self.procs.append(p)
        return p

    def add_worker(self, name: str, hide_dirs: tuple[Path, ...] = (),
                   without_project: bool = False, env: dict[str, str] | None = None,
                   nanny: bool = False) -> Path:
        """Start a worker (one thread, no nanny) in its folder root/name, its TMPDIR there
        too; returns the folder. hide_dirs: folders it sees empty; without_project: it sees
        its site-packages without this project's entries (as if never installed); nanny:
        under a nanny process, which starts the worker again when it dies."""
        folder = self.root / name
        (folder / "tmp").mkdir(parents=True)
        cmd = [sys.executable, "-m", "dask", "worker", self.address, "--name", name,
               "--nthreads", "1", "--nanny" if nanny else "--no-nanny", "--host", "127.0.0.1",
               "--no-dashboard",
               "--local-directory", str(folder / "dask")]
        if hide_dirs or without_project:
            mounts = [f"mount -t tmpfs -o size=1m tmpfs {shlex.quote(str(d))}" for d in hide_dirs]
            if without_project:
                mounts.append(_SITE_WITHOUT_PROJECT.format(site=shlex.quote(_site_packages())))
            script = " && ".join(["set -e", *mounts, "exec " + shlex.join(cmd)])
            cmd = ["unshare", "--mount", "--propagation", "private", "sh", "-c", script]
        self.workers[name] = self._spawn(cmd, folder, {"TMPDIR": str(folder / "tmp"),
                                                       **(env or {})})
        return folder

    def wait_for_workers(self, n: int) -> None:
        """Until n workers are connected (RuntimeError with the logs if not in time)."""
        from distributed import Client

        with Client(self.address, timeout=START_TIMEOUT) as c:
            try:
                c.wait_for_workers(n, timeout=START_TIMEOUT)
            except TIMEOUTS:
                logs = {p.name: (p / "log").read_text()[-1500:] for p in self.root.iterdir()
                        if (p / "log").is_file()}
                raise RuntimeError(f"fewer than {n} workers within {START_TIMEOUT} s: "
                                   f"{logs}") from None

    def address_of(self, name: str) -> str:
        """The address of the worker started as `name`."""
        from distributed import Client

        with Client(self.address, timeout=START_TIMEOUT) as c:
            found = [a for a, w in c.scheduler_info()["workers"].items() if w["name"] == name]
        assert len(found) == 1, f"worker {name}: {found}"
        return found[0]

    def close(self) -> None:
        """End every process started (and its process group): the workers first (a worker
        told to stop while its scheduler closes can hang), SIGKILL after 20 s."""
        for group in (self.procs[1:], self.procs[:1]):
            for p in group:
                if p.poll() is None:
                    _signal_group(p, signal.SIGTERM)
            deadline = time.monotonic() + 20
            for p in group:
                try:
                    p.wait(max(0.1, deadline - time.monotonic()))
                except subprocess.TimeoutExpired:
                    _signal_group(p, signal.SIGKILL)
                    p.wait(10)


def _signal_group(p: subprocess.Popen, sig: int) -> None:
    try:
        os.killpg(p.pid, sig)
    except ProcessLookupError:
        pass


# In a mount namespace: site-packages replaced by a tmpfs into which every entry but this
# project's (its dist-info, an editable install's .pth and finder) is bind-mounted back.
_SITE_WITHOUT_PROJECT = """stash=$(mktemp -d); mount --bind {site} "$stash"
mount -t tmpfs tmpfs {site}
for e in "$stash"/* "$stash"/.[!.]*; do
  [ -e "$e" ] || continue; n=$(basename "$e")
  case "$n" in fingerfmu-*|__editable__*fingerfmu*) continue;; esac
  if [ -d "$e" ]; then mkdir {site}/"$n"; else touch {site}/"$n"; fi
  mount --bind "$e" {site}/"$n"
done"""


def _site_packages() -> str:
    """The site-packages folder this project is installed in."""
    import importlib.metadata

    dist = importlib.metadata.distribution("fingerfmu")
    for entry in map(Path, sys.path):
        if entry.name == "site-packages" and list(entry.glob("fingerfmu-*.dist-info")):
            return str(entry)
    raise RuntimeError(f"fingerfmu {dist.version} is not in a site-packages folder on {sys.path}")


@contextmanager
def process_cluster(root: Path, scheduler_env: dict[str, str] | None = None
                    ) -> Iterator[ProcessCluster]:
    cluster = ProcessCluster(root, scheduler_env)
    try:
        yield cluster
    finally:
        cluster.close()


needs_root = pytest.mark.skipif(os.geteuid() != 0 or shutil.which("unshare") is None,
                                reason="hiding a folder from a worker needs root and unshare")


# The same 24 mismatch runs of the full 10 s cubic (about 0.1 s each, so that a sweep lasts
# long enough to be watched and interrupted) for every cluster test, against one local
# sweep of them.
SPECS = mismatch_specs(24, 0.2, seed=11)
STOP = 10.0

# SPECS three times over, for sweeps that must outlast what the test does meanwhile (a
# worker's start, or the watcher's own connection on a busy machine); their rows are the
# local sweep's, run by run.
LONG_SPECS = [RunSpec(i, SPECS[i % len(SPECS)].controller) for i in range(3 * len(SPECS))]


def _long_rows(local_rows: list[dict]) -> list[dict]:
    return [{**local_rows[i % len(SPECS)], "run": i} for i in range(len(LONG_SPECS))]


@pytest.fixture(scope="module")
def local_rows(fmus) -> list[dict]:
    rows, _ = run_sweep(SPECS, fmus["plant"], fmus["controller"], "cubic", 2, STOP, workers=1,
                        progress=False)
    assert len(rows) == len(SPECS) and any(r["status"] == "ok" for r in rows)
    return rows


@pytest.fixture(scope="module")
def hidden_cluster(fmus, tmp_path_factory) -> Iterator[ProcessCluster]:
    """A scheduler and one worker started apart; the worker in its own folder and mount
    namespace, where the folder holding the client's FMUs is an empty tmpfs."""
    with process_cluster(tmp_path_factory.mktemp("cluster")) as cluster:
        cluster.add_worker("hidden", hide_dirs=(fmus["dir"],))
        cluster.wait_for_workers(1)
        yield cluster


class SweepThread(threading.Thread):
    """run_sweep in a thread, so that the test can watch or break the cluster meanwhile."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(daemon=True)
        self.args_, self.kwargs_ = args, kwargs
        self.result: tuple[list[dict], float] | None = None
        self.error: BaseException | None = None

    def run(self) -> None:
        try:
            self.result = run_sweep(*self.args_, progress=False, **self.kwargs_)
        except BaseException as exc:  # noqa: BLE001 - handed to the test
            self.error = exc

    def outcome(self, timeout: float = 300.0) -> tuple[list[dict], float]:
        self.join(timeout)
        assert not self.is_alive(), f"the sweep did not end within {timeout} s"
        if self.error is not None:
            raise self.error
        assert self.result is not None
        return self.result


@pytest.mark.slow
@needs_root
def test_sweep_on_a_separate_worker_that_cannot_see_the_clients_fmus(fmus, hidden_cluster,
                                                                    local_rows):
    from distributed import Client

    with Client(hidden_cluster.address) as c:
        ((exists, listing, cwd),) = c.run(
            lambda p, d: (os.path.exists(p), os.listdir(d), os.getcwd()),
            str(fmus["plant"]), str(fmus["dir"])).values()
    assert Path(fmus["plant"]).is_file()  # here, the FMUs are there
    assert not exists and listing == []  # on the worker, their folder is empty
    assert Path(cwd) == hidden_cluster.root / "hidden" != Path.cwd()
    worker_tmp = hidden_cluster.root / "hidden" / "tmp"
    sweep = SweepThread(SPECS, fmus["plant"], fmus["controller"], "cubic", 2, STOP,
                        scheduler=hidden_cluster.address)
    sweep.start()
    fmu_files: set[Path] = set()
    extractions: set[str] = set()
    while sweep.is_alive():  # what the worker holds in its own temporary folder meanwhile
        fmu_files |= {p.relative_to(worker_tmp)
                      for p in worker_tmp.glob("fingerfmu-fmus-*/*/*.fmu")}
        extractions |= {p.name for p in worker_tmp.glob("cosim_plant_*")}
        time.sleep(0.01)
    rows, rate = sweep.outcome()
    assert rows == local_rows  # every figure and message equal, run by run
    assert rate > 0
    # each FMU went there once, as a file named by its digest, in one folder of the worker's
    digests = {FmuFile.read(fmus[k]).digest: Path(fmus[k]).name for k in ("plant", "controller")}
    assert {(p.parent.name, p.name) for p in fmu_files} == set(digests.items())
    assert len({p.parts[0] for p in fmu_files}) == 1
    # the plant was unzipped and instantiated once, then reset for the next run, except
    # after a failed run (whose FMUs are freed): without that reuse there would be one per run
    failed = sum(r["status"] != "ok" for r in rows)
    assert 1 <= len(extractions) <= 1 + failed < len(SPECS) / 2
    assert list(worker_tmp.iterdir()) == []  # and everything freed at the end


def _cosim(*args: str, cwd: Path) -> tuple[subprocess.CompletedProcess, float]:
    t0 = time.monotonic()
    p = subprocess.run([sys.executable, "-m", "cosim.cli", *args], cwd=cwd, capture_output=True,
                       text=True, timeout=300, stdin=subprocess.DEVNULL)
    return p, time.monotonic() - t0


# `cosim sweep --runs 72 --seed 11 --spread 0.2`: its first 24 runs are SPECS
# (test_a_seed_gives_the_same_runs_and_more_runs_begin_with_them)
CLI_SPECS = mismatch_specs(len(LONG_SPECS), 0.2, seed=11)


def test_a_seed_gives_the_same_runs_and_more_runs_begin_with_them():
    """What the CLI tests below rely on: a seed fixes the mismatch runs, whatever the random
    module's own state, and 72 runs of seed 11 begin with the 24; another seed gives other
    runs; every factor lies within the spread."""
    import random

    from fmu_src.model import FingerParameters

    random.seed(0)
    assert mismatch_specs(24, 0.2, seed=11) == SPECS
    assert [s.controller for s in CLI_SPECS[:len(SPECS)]] == [s.controller for s in SPECS]
    assert [s.controller for s in mismatch_specs(24, 0.2, seed=12)] != \
        [s.controller for s in SPECS]
    nominal = FingerParameters()
    factors = [value / getattr(nominal, name) for s in CLI_SPECS for name, value in s.controller]
    assert all(0.8 <= f <= 1.2 for f in factors)
    assert len(set(factors)) == len(factors)  # drawn, not repeated


def _cli_sweep(scheduler: str, fmus: dict, out: Path, cwd: Path, *options: str) -> subprocess.Popen:
    """`cosim sweep` of CLI_SPECS on that scheduler, started (a context manager)."""
    cmd = [sys.executable, "-m", "cosim.cli", "sweep", "--scheduler", scheduler,
           "--runs", str(len(LONG_SPECS)), "--seed", "11", "--spread", "0.2", "--stop-time",
           str(STOP), *options, "--plant", str(fmus["plant"]),
           "--controller", str(fmus["controller"]), "--out", str(out)]
    return subprocess.Popen(cmd, cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            stdin=subprocess.DEVNULL, text=True)


def _assert_cli_row(row: dict[str, str], local_rows: list[dict]) -> None:
    """A CSV row of a CLI sweep of CLI_SPECS: its run's parameters; for the first 24, every
    field as the local sweep wrote it."""
    i = int(row["run"])
    assert {k: float(row[k]) for k, _ in CLI_SPECS[i].controller} == dict(CLI_SPECS[i].controller)
    if i < len(SPECS):
        mine = local_rows[i]
        assert row == {k: "" if mine.get(k) is None else str(mine[k]) for k in row}


# The command's own start (Python, dask, numpy, matplotlib imports) on a loaded 2-core
# machine takes 2-5 s; Dask's default connect timeout (30 s) would exceed this margin.
START_MARGIN = 15.0


@pytest.mark.slow
@needs_root
def test_sweep_exit_status(fmus, hidden_cluster, tmp_path):
    fmu_args = ["--plant", str(fmus["plant"]), "--controller", str(fmus["controller"]),
                "--stop-time", "0.5", "--out", str(tmp_path / "out")]
    address = f"tcp://127.0.0.1:{free_port()}"  # nothing listens there
    p, elapsed = _cosim("sweep", "--scheduler", address, "--connect-timeout", "3", *fmu_args,
                        cwd=tmp_path)
    assert p.returncode == 2, p.stderr
    assert f"cannot reach the Dask scheduler at {address} within 3 s" in p.stderr
    assert elapsed < 3 + START_MARGIN
    assert not (tmp_path / "out").exists()  # nothing written
    # one run of two fails (lambda = 1e8 at E_max = 1e9 V throws the state to infinity in
    # the second step; lambda = 3.4 follows the cubic with a few volts): 1
    p, _ = _cosim("sweep", "--study", "gains", "--lambdas=1e8,3.4", "--k1s", "28",
                  "--set", "controller.E_max=1e9", "--scheduler", hidden_cluster.address,
                  *fmu_args, cwd=tmp_path)
    assert p.returncode == 1, p.stderr
    with open(tmp_path / "out" / "sweep_gains.csv") as f:
        rows = list(csv.DictReader(f))
    assert [(r["lambda"], r["status"]) for r in rows] == [("100000000.0", "failed"), ("3.4", "ok")]
    assert "2 runs (1 not ok)" in p.stdout and "run 0 failed" in p.stderr
    # every run ok: 0 (and --set reaches every run: a 1 V limit caps each peak voltage)
    p, _ = _cosim("sweep", "--study", "gains", "--lambdas", "3.4", "--k1s", "14,28",
                  "--set", "controller.E_max=1", "--scheduler", hidden_cluster.address,
                  *fmu_args, cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    assert "2 runs (0 not ok)" in p.stdout
    with open(tmp_path / "out" / "sweep_gains.csv") as f:
        assert [r["peak_voltage_V"] for r in csv.DictReader(f)] == ["1.0", "1.0"]


@pytest.mark.slow
@needs_root
def test_ctrl_c_stops_the_sweep_with_every_row_and_exit_130(fmus, hidden_cluster, local_rows,
                                                            tmp_path):
    out = tmp_path / "out"
    with _cli_sweep(hidden_cluster.address, fmus, out, tmp_path) as sweep:
        try:
            _watch_until(hidden_cluster.address, hidden_cluster.address_of("hidden"), done=3,
                         alive=lambda: sweep.poll() is None)
            sweep.send_signal(signal.SIGINT)
            t0 = time.monotonic()
            _, stderr = sweep.communicate(timeout=120)
            elapsed = time.monotonic() - t0
        finally:
            sweep.kill()
    assert sweep.returncode == 130, stderr
    assert "cosim: sweep interrupted (Ctrl-C): " in stderr and "Traceback" not in stderr
    # the loop looks every 0.5 s, the running run may take GRACE_SECONDS; 10 s for a busy
    # machine
    assert elapsed < GRACE_SECONDS + 10
    with open(out / "sweep_mismatch.csv") as f:
        rows = list(csv.DictReader(f))
    assert [int(r["run"]) for r in rows] == list(range(len(LONG_SPECS)))
    stopped = [r for r in rows if r["message"] == NOT_RUN_WORDS]
    assert stopped and all(r["status"] == "not run" for r in stopped)
    for r in rows:
        if r not in stopped:
            _assert_cli_row(r, local_rows)


def _watch_until(address: str, worker: str, done: int, alive, timeout: float = 120.0) -> list:
    """Wait until `done` tasks (runs, or batches of runs) are finished and `worker` is
    running one; its tasks then. alive(): whether the sweep is still going (AssertionError
    at once if not)."""
    from distributed import Client

    with Client(address) as c:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            finished = c.run_on_scheduler(
                lambda dask_scheduler: sum(ts.state == "memory" and
                                           ts.prefix.name in ("run_one", "run_batch")
                                           for ts in dask_scheduler.tasks.values()))
            busy = c.processing().get(worker, [])
            if finished >= done and busy:
                return list(busy)
            if not alive():
                raise AssertionError(f"the sweep ended before {done} runs were done with "
                                     f"{worker} busy")
            time.sleep(0.02)
    raise AssertionError(f"not {done} runs done with {worker} busy within {timeout} s")


@pytest.mark.slow
@pytest.mark.sweep_faults
@pytest.mark.parametrize("runs_per_task", [1, 4], ids=["runs", "batches"])
@pytest.mark.parametrize("allowed_failures", [None, 0], ids=["retried", "failed-row"])
def test_a_worker_killed_mid_sweep_loses_no_row(fmus, local_rows, tmp_path, allowed_failures,
                                                runs_per_task):
    """SIGKILL of a worker while it runs a run (or a batch of 4 runs): with Dask's default
    (a task may see 3 workers die) its runs are run again on the other worker, every row as
    the local sweep's. With allowed-failures 0 on the scheduler a run it was running is a
    failed row saying that its worker died, and every other row is the local sweep's; a
    batch it was running is split into its runs, one task each, which the other worker
    runs: every row is the local sweep's."""
    env = ({} if allowed_failures is None
           else {"DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES": str(allowed_failures)})
    with process_cluster(tmp_path, env) as cluster:
        cluster.add_worker("a")
        cluster.add_worker("b")
        cluster.wait_for_workers(2)
        victim = cluster.address_of("b")
        sweep = SweepThread(LONG_SPECS, fmus["plant"], fmus["controller"], "cubic", 2, STOP,
                            scheduler=cluster.address, runs_per_task=runs_per_task)
        sweep.start()
        running = _watch_until(cluster.address, victim, done=3 if runs_per_task == 1 else 1,
                               alive=sweep.is_alive)
        cluster.workers["b"].kill()
        rows, _ = sweep.outcome()
    assert running  # b was running a run when it died
    expected = _long_rows(local_rows)
    assert [r["run"] for r in rows] == list(range(len(LONG_SPECS)))
    if allowed_failures is None or runs_per_task > 1:
        assert rows == expected
    else:
        killed = [r for r in rows if r != expected[r["run"]]]
        assert killed, "the run on the killed worker should be a failed row"
        for r in killed:
            assert r["status"] == "error" and r["message"].startswith("KilledWorker")
            assert victim in r["message"]


@pytest.mark.slow
@pytest.mark.sweep_faults
def test_a_worker_started_again_gets_the_fmus_and_finishes_the_sweep(fmus, local_rows, tmp_path):
    """The only worker, under a nanny, killed mid-sweep: the nanny starts a new worker
    process, which gets the FMUs from the scheduler as it joins and runs the rest."""
    from distributed import Client

    with process_cluster(tmp_path) as cluster:
        cluster.add_worker("n", nanny=True)
        cluster.wait_for_workers(1)
        with Client(cluster.address) as c:
            ((first, pid),) = c.run(os.getpid).items()
        sweep = SweepThread(LONG_SPECS, fmus["plant"], fmus["controller"], "cubic", 2, STOP,
                            scheduler=cluster.address)
        sweep.start()
        _watch_until(cluster.address, first, done=3, alive=sweep.is_alive)
        os.kill(pid, signal.SIGKILL)
        rows, _ = sweep.outcome()
        with Client(cluster.address) as c:
            ((second, pid_after),) = c.run(os.getpid).items()
    assert pid_after != pid and second != first  # a new worker process did the rest
    assert rows == _long_rows(local_rows)


@pytest.mark.slow
@pytest.mark.sweep_faults
def test_a_lost_scheduler_ends_the_sweep_with_every_row_and_exit_2(fmus, local_rows, tmp_path):
    """`cosim sweep` whose scheduler is killed mid-sweep: exit 2 soon after, naming it; the
    CSV has a row for every run, those done as the local sweep's, the others failed."""
    with process_cluster(tmp_path / "cluster") as cluster:
        cluster.add_worker("a")
        cluster.wait_for_workers(1)
        out = tmp_path / "out"
        with _cli_sweep(cluster.address, fmus, out, tmp_path, "--connect-timeout", "3") as sweep:
            try:
                _watch_until(cluster.address, cluster.address_of("a"), done=5,
                             alive=lambda: sweep.poll() is None)
                cluster.procs[0].kill()  # the scheduler
                t0 = time.monotonic()
                ended: dict[str, tuple[str, str]] = {}
                talk = threading.Thread(target=lambda: ended.setdefault(
                    "out", sweep.communicate(timeout=120)), daemon=True)
                talk.start()  # its pipes read while the CSV is watched
                done_at = complete_at(out / "sweep_mismatch.csv", len(LONG_SPECS),
                                      talk.is_alive, 120)
                talk.join(120)
                stdout, stderr = ended["out"]
            finally:
                sweep.kill()
    assert sweep.returncode == 2, stderr
    assert f"cosim: lost the Dask scheduler at {cluster.address}" in stderr
    # noticed at once: every row written within the 3 s connect timeout and 10 s for a busy
    # machine (the figure drawn after that and the command's exit are not the sweep's wait)
    assert done_at - t0 < 3 + 10
    with open(out / "sweep_mismatch.csv") as f:
        rows = list(csv.DictReader(f))
    assert [int(r["run"]) for r in rows] == list(range(len(LONG_SPECS)))
    done = lost = 0
    for r in rows:
        if r["message"].startswith(f"lost the Dask scheduler at {cluster.address}"):
            assert r["status"] == "error"
            lost += 1
        else:
            _assert_cli_row(r, local_rows)
            done += 1
    # rows done on the worker but not yet fetched by the client go with the scheduler
    assert done >= 1 and lost >= 1


@pytest.mark.slow
@pytest.mark.sweep_faults
@needs_root
def test_a_worker_without_the_project_or_with_other_sources_stops_the_sweep(fmus, tmp_path):
    from distributed import Client

    import cosim
    import fmu_src

    original = (Path(cosim.__file__).parent / "studies" / "sweep" / "worker.py").read_text()
    copies = {}
    for name in ("other", "stale"):  # the project with one line changed, first on that worker
        copies[name] = tmp_path / name
        for pkg in (cosim, fmu_src):
            shutil.copytree(Path(pkg.__file__).parent, copies[name] / pkg.__name__,
                            ignore=shutil.ignore_patterns("__pycache__"))
        (copies[name] / "cosim" / "studies" / "sweep" / "worker.py").write_text(original + "# changed\n")
    with process_cluster(tmp_path / "cluster") as cluster:
        cluster.add_worker("bare", without_project=True)
        for name, copy in copies.items():
            cluster.add_worker(name, env={"PYTHONPATH": str(copy)})
        cluster.wait_for_workers(3)
        bare, changed, stale = (cluster.address_of(n) for n in ("bare", "other", "stale"))
        # "stale" imports the changed code, then its files become this client's again: it
        # still runs the changed code, and the check must say so
        with Client(cluster.address) as c:
            c.run(importlib.import_module, "cosim.studies.sweep.worker", workers=[stale])
        (copies["stale"] / "cosim" / "studies" / "sweep" / "worker.py").write_text(original)
        with pytest.raises(SweepError) as caught:
            run_sweep(SPECS, fmus["plant"], fmus["controller"], "cubic", 2, STOP,
                      scheduler=cluster.address, progress=False)
        with Client(cluster.address) as c:
            submitted = c.run_on_scheduler(
                lambda dask_scheduler: {"run_one", "run_batch"} & set(dask_scheduler.task_prefixes))
    message = str(caught.value)
    mine = project_fingerprint()
    assert describe(mine) in message
    assert f"worker {bare}: the fingerfmu project is not installed" in message
    for address in (changed, stale):
        line = next(ln for ln in message.splitlines() if address in ln)
        assert f"fingerfmu {mine['version']} (sources " in line and mine["sources"] not in line
    assert not submitted  # stopped before any run was sent


@pytest.mark.slow
@pytest.mark.sweep_faults
def test_no_worker_left_fails_the_runs_not_done_and_no_worker_stops_a_sweep(fmus, local_rows,
                                                                             tmp_path):
    with process_cluster(tmp_path) as cluster:
        cluster.add_worker("a")
        cluster.wait_for_workers(1)
        sweep = SweepThread(LONG_SPECS, fmus["plant"], fmus["controller"], "cubic", 2, STOP,
                            scheduler=cluster.address, worker_timeout=2)
        sweep.start()
        _watch_until(cluster.address, cluster.address_of("a"), done=3, alive=sweep.is_alive)
        cluster.workers["a"].kill()  # the only worker
        t0 = time.monotonic()
        rows, _ = sweep.outcome()
        elapsed = time.monotonic() - t0
        assert [r["run"] for r in rows] == list(range(len(LONG_SPECS)))
        expected = _long_rows(local_rows)
        ok = [r for r in rows if r == expected[r["run"]]]
        gone = [r for r in rows if r["message"] == f"no worker on the Dask scheduler at "
                                                  f"{cluster.address} for 2 s"]
        # the watcher saw 3 runs finished on the worker; a finished run whose row the client
        # had not fetched yet when the worker died went with it (no worker is left to run
        # it again), so at least one, not all three, is certain to be kept
        assert ok and gone and len(ok) + len(gone) == len(LONG_SPECS)
        assert all(r["status"] == "error" for r in gone)
        # the timeout on one clock for every run not done, 1 s of polling, one wait for a
        # result that went with the worker (when the row was taken before Dask marked it
        # lost) and a busy machine's margin (10 s). (12.6 s was seen once when the
        # collection waited for each lost result in turn, 5 s apiece.)
        print(f"no worker left: the sweep ended {elapsed:.2f} s after the kill")
        assert elapsed < 2 + 2 * collecting.POLL_SECONDS + collecting.FETCH_SECONDS + 10
        t0 = time.monotonic()
        with pytest.raises(SweepError, match=f"no worker joined the Dask scheduler at "
                                             f"{cluster.address} within 2 s"):
            run_sweep(SPECS, fmus["plant"], fmus["controller"], "cubic", 2, STOP,
                      scheduler=cluster.address, worker_timeout=2, progress=False)
        assert time.monotonic() - t0 < 2 + 10


@pytest.mark.slow
@pytest.mark.sweep_faults
@needs_root
@pytest.mark.parametrize("kind", ["other-sources", "no-project"])
def test_a_worker_joining_mid_sweep_unfit_for_it(fmus, local_rows, tmp_path, kind):
    """One with other sources would fail at once every run it is given: the sweep stops,
    naming it, with the rows done so far (as the local sweep's) and the others failed.
    One without the project cannot load the sweep's worker plugin, so Dask stops it as it
    starts, and the sweep goes on without it."""
    import cosim
    import fmu_src

    other = tmp_path / "other"
    for pkg in (cosim, fmu_src):
        shutil.copytree(Path(pkg.__file__).parent, other / pkg.__name__,
                        ignore=shutil.ignore_patterns("__pycache__"))
    with open(other / "cosim" / "sweep.py", "a") as f:
        f.write("# changed\n")
    specs, expected = LONG_SPECS, _long_rows(local_rows)
    with process_cluster(tmp_path / "cluster") as cluster:
        cluster.add_worker("a")
        cluster.wait_for_workers(1)
        sweep = SweepThread(specs, fmus["plant"], fmus["controller"], "cubic", 2, STOP,
                            scheduler=cluster.address)
        sweep.start()
        _watch_until(cluster.address, cluster.address_of("a"), done=3, alive=sweep.is_alive)
        if kind == "no-project":
            folder = cluster.add_worker("late", without_project=True)
            rows, _ = sweep.outcome()
            assert rows == expected
            assert cluster.workers["late"].wait(60) != 0  # it stopped, having run nothing
            assert "Reason: failure-to-start-<class 'ModuleNotFoundError'>" in \
                (folder / "log").read_text()
            return
        cluster.add_worker("late", env={"PYTHONPATH": str(other)})
        with pytest.raises(SweepError) as caught:
            sweep.outcome()
        joined = cluster.address_of("late")
    message = str(caught.value)
    assert message.startswith(f"the sweep stopped: worker {joined}: fingerfmu ")
    assert f"; the client: {describe(project_fingerprint())}" in message
    rows = caught.value.rows
    assert [r["run"] for r in rows] == list(range(len(specs)))
    done = [r for r in rows if r["message"] != message]
    assert len(done) >= 3 and all(r == expected[r["run"]] for r in done)
    assert all(r["status"] == "error" for r in rows if r not in done)


# --- the collection's deadlines, on a stand-in for Dask's client and futures ----------------
# What a worker killed under a sweep can leave behind in Dask's bookkeeping, made on purpose:
# a future whose result went with its worker and is never computed again, tasks that stay
# pending with every worker idle, a scheduler that stops answering. Each must end the
# sweep (or be run again) within a deadline, never wait for ever.


class FakeFuture:
    """A Dask future as collect uses it: status, key, result(timeout), add_done_callback.
    As distributed's own: a callback waits while the status is "pending" and is called at
    once otherwise, "lost" included (a future that had finished, then lost its result with
    its worker); result() of a future without a result waits its timeout. `slow`: the
    first `slow` fetches of a finished one wait their timeout too (rows slow to come)."""

    def __init__(self, key: str, status: str, value=None, slow: int = 0) -> None:
        self.key, self.status, self.value, self.slow = key, status, value, slow
        self.callbacks: list = []
        self.callbacks_added = 0
        self.fetches = 0

    def add_done_callback(self, fn) -> None:
        self.callbacks_added += 1
        if self.status == "pending":
            self.callbacks.append(fn)
        else:
            fn(self)

    def result(self, timeout: float | None = None):
        self.fetches += 1
        if self.status == "finished" and self.slow == 0:
            return self.value
        self.slow = max(0, self.slow - 1)
        time.sleep(timeout)  # Dask's wait for a result that does not come
        raise TimeoutError(f"timed out after {timeout} s.")


class FakeClient:
    """The client's calls collect makes: status, nthreads, processing, cancel; `hang`:
    nthreads never returns (a scheduler that stopped answering); `workers`: how many."""

    def __init__(self, hang: bool = False, workers: int = 1) -> None:
        self.status = "running"
        self.hang = hang
        self.workers = workers
        self.cancelled: list = []
        self.asked = 0  # nthreads calls

    def nthreads(self) -> dict:
        self.asked += 1
        if self.hang:
            threading.Event().wait()
        return {f"tcp://127.0.0.1:{i + 1}": 1 for i in range(self.workers)}

    def processing(self) -> dict:
        return {"tcp://127.0.0.1:1": []}  # the worker is idle

    def cancel(self, futures) -> None:
        self.cancelled += list(futures)


def _row(spec: RunSpec) -> dict:
    return {"run": spec.index, "status": "ok"}


def _collect_within(seconds: float, *args, **kwargs) -> list[dict]:
    """collect(*args, **kwargs) in a thread: its rows, AssertionError if it has not ended
    within `seconds` (where the code before these deadlines waited for ever)."""
    box: dict = {}

    def go() -> None:
        try:
            box["rows"] = collect(*args, **kwargs)
        except BaseException as exc:  # noqa: BLE001 - handed to the test
            box["error"] = exc

    t = threading.Thread(target=go, daemon=True)
    t.start()
    t.join(seconds)
    assert not t.is_alive(), f"collect did not end within {seconds} s"
    if "error" in box:
        raise box["error"]
    return box["rows"]


def test_a_result_lost_with_its_worker_and_never_computed_again_is_run_again():
    """Run 1's task finished on a worker that then died: Dask has marked it lost, and its
    result never comes, while a worker is there. Its run goes again as a new task (the old
    one cancelled), instead of waiting for it for ever; run 0 is as it was."""
    specs = [RunSpec(0, ()), RunSpec(1, ())]
    done = FakeFuture("a", "finished", _row(specs[0]))
    lost = FakeFuture("b", "lost")
    client = FakeClient()
    sent = []

    def resubmit(spec: RunSpec) -> FakeFuture:
        sent.append(spec)
        return FakeFuture(f"again-{spec.index}", "finished", _row(spec))

    rows = _collect_within(10, client, {done: [specs[0]], lost: [specs[1]]}, "the cluster",
                           False, 60.0, resubmit)
    assert sorted(rows, key=lambda r: r["run"]) == [_row(s) for s in specs]
    assert sent == [specs[1]] and client.cancelled == [lost]


def test_results_lost_with_the_only_worker_fail_together_after_worker_timeout():
    """Ten tasks had finished on the only worker, which died before their rows were
    fetched: Dask marks them lost, and no worker is left to compute them again. They wait
    for a worker on one clock: after worker_timeout (1 s here) with none, all ten are
    failed rows at once. (Waiting for each lost result in turn, as the collection once
    did, took 5 s apiece: 50 s here, a minute apiece with the default worker_timeout.)"""
    specs = [RunSpec(i, ()) for i in range(10)]
    futures = {FakeFuture(f"k{i}", "lost"): [spec] for i, spec in enumerate(specs)}
    client = FakeClient(workers=0)

    def resubmit(spec: RunSpec) -> FakeFuture:
        raise AssertionError(f"run {spec.index} sent again with no worker there")

    t0 = time.monotonic()
    rows = _collect_within(30, client, futures, "the cluster", False, 1.0, resubmit)
    elapsed = time.monotonic() - t0
    assert [(r["run"], r["status"], r["message"]) for r in sorted(rows, key=lambda r: r["run"])] \
        == [(i, "error", "no worker on the cluster for 1 s") for i in range(10)]
    assert set(client.cancelled) == set(futures)
    # worker_timeout after the first look, at most two 0.5 s polls (a busy machine: 3 s more)
    assert 1.0 <= elapsed < 1.0 + 2 * collecting.POLL_SECONDS + 3
    # no spin: a lost future's done-callback fires at once, so it is not waited on again
    # (that asked the scheduler for its workers thousands of times a second): one question
    # for each lost future as it is taken, then one per look at the cluster
    assert client.asked <= len(futures) + elapsed / collecting.POLL_SECONDS + 2
    assert all(f.callbacks_added == 1 for f in futures)


def test_rows_slow_to_come_are_fetched_again_not_run_again(monkeypatch):
    """A finished task whose rows take longer than FETCH_SECONDS (0.2 s here) to come, a
    busy cluster say, while a worker is there: asked again at the next look at the
    cluster, its rows taken then; nothing is sent again."""
    monkeypatch.setattr(collecting, "FETCH_SECONDS", 0.2)
    spec = RunSpec(0, ())
    slow = FakeFuture("s", "finished", _row(spec), slow=2)
    client = FakeClient()

    def resubmit(spec: RunSpec) -> FakeFuture:
        raise AssertionError(f"run {spec.index} sent again while its rows were coming")

    rows = _collect_within(10, client, {slow: [spec]}, "the cluster", False, 60.0, resubmit)
    assert rows == [_row(spec)] and client.cancelled == []
    assert slow.fetches == 3  # two that timed out, then the rows, once a look apart each


def test_rows_that_never_come_go_again_after_fetch_tries(monkeypatch):
    """A finished task whose rows never come (its worker stuck, say), a worker there:
    after FETCH_TRIES fetches (3) that time out (0.2 s each here) its run goes again as a
    new task, the old one cancelled; its row comes once."""
    monkeypatch.setattr(collecting, "FETCH_SECONDS", 0.2)
    spec = RunSpec(0, ())
    stuck = FakeFuture("s", "finished", _row(spec), slow=10**6)
    client = FakeClient()
    sent = []

    def resubmit(spec: RunSpec) -> FakeFuture:
        sent.append(spec)
        return FakeFuture("again", "finished", _row(spec))

    rows = _collect_within(10, client, {stuck: [spec]}, "the cluster", False, 60.0, resubmit)
    assert rows == [_row(spec)] and sent == [spec] and client.cancelled == [stuck]
    assert stuck.fetches == collecting.FETCH_TRIES


def test_ctrl_c_takes_a_task_that_ended_as_it_was_looked_at_once():
    """Ctrl-C while a task is listed as running on a worker and has finished by the time
    its rows are taken: its rows are kept once (taken with the finished ones, then no
    longer waited for as running), and the task not started is a not-run row."""
    from cosim.master.interrupt import INTERRUPTED

    specs = [RunSpec(0, ()), RunSpec(1, ())]
    ended = FakeFuture("a", "finished", _row(specs[0]))
    queued = FakeFuture("b", "pending")
    client = FakeClient()
    client.processing = lambda: {"tcp://127.0.0.1:1": ["a"]}  # listed still running
    INTERRUPTED.set()
    try:
        with pytest.raises(SweepInterrupted) as caught:
            _collect_within(10, client, {ended: [specs[0]], queued: [specs[1]]},
                            "the cluster", False, 60.0, lambda spec: None)
    finally:
        INTERRUPTED.clear()
    assert [(r["run"], r["status"]) for r in caught.value.rows] == [(0, "ok"), (1, "not run")]
    assert str(caught.value).startswith("sweep interrupted (Ctrl-C): 1 of 2 runs done, 1 not run")


def test_a_lost_result_waits_for_a_worker_and_goes_again_when_one_comes():
    """A result lost with the only worker, no worker there for 1 s, then one joins (a
    nanny's new worker): the parked future is taken again at the look that finds it, and
    its run goes again as a new task; its row comes once, no run failed."""
    spec = RunSpec(0, ())
    lost = FakeFuture("k", "lost")
    client = FakeClient(workers=0)
    sent = []

    def resubmit(spec: RunSpec) -> FakeFuture:
        sent.append(spec)
        return FakeFuture("again", "finished", _row(spec))

    threading.Timer(1.0, setattr, (client, "workers", 1)).start()
    rows = _collect_within(10, client, {lost: [spec]}, "the cluster", False, 5.0, resubmit)
    assert rows == [_row(spec)] and sent == [spec] and client.cancelled == [lost]


def test_tasks_pending_with_every_worker_idle_are_run_again_after_worker_timeout():
    """A batch of 2 runs and a run stay pending for ever, their callbacks never called,
    while the one worker runs nothing: after worker_timeout (0.5 s here) with no row, each
    run goes again as a task of its own; every row comes, once."""
    specs = [RunSpec(i, ()) for i in range(3)]
    stuck = {FakeFuture("b", "pending"): specs[:2], FakeFuture("c", "pending"): specs[2:]}
    client = FakeClient()
    sent = []

    def resubmit(spec: RunSpec) -> FakeFuture:
        sent.append(spec)
        return FakeFuture(f"again-{spec.index}", "finished", _row(spec))

    t0 = time.monotonic()
    rows = _collect_within(10, client, dict(stuck), "the cluster", False, 0.5, resubmit)
    assert sorted(rows, key=lambda r: r["run"]) == [_row(s) for s in specs]
    assert sorted(s.index for s in sent) == [0, 1, 2]
    assert set(client.cancelled) == set(stuck)
    # worker_timeout, then at most two 0.5 s polls (a busy machine: 5 s more)
    assert 0.5 <= time.monotonic() - t0 < 0.5 + 2 * collecting.POLL_SECONDS + 5


def test_a_scheduler_that_stops_answering_ends_the_sweep_with_every_row(monkeypatch):
    """While no task completes the collection asks the scheduler for its workers; when
    that question goes unanswered for ANSWER_SECONDS (0.3 s here) the scheduler is lost:
    SchedulerLost with a failed row for every run, saying what went unanswered."""
    monkeypatch.setattr(collecting, "ANSWER_SECONDS", 0.3)
    specs = [RunSpec(0, ()), RunSpec(1, ())]
    futures = {FakeFuture("a", "pending"): [specs[0]], FakeFuture("b", "pending"): [specs[1]]}
    with pytest.raises(SchedulerLost) as caught:
        _collect_within(10, FakeClient(hang=True), futures, "the Dask scheduler at X",
                        False, 60.0, lambda spec: None)
    words = ("lost the Dask scheduler at X (TimeoutError: the scheduler's list of workers: "
             "no answer within 0.3 s)")
    assert str(caught.value) == words
    assert [(r["run"], r["status"], r["message"]) for r in caught.value.rows] == \
        [(0, "error", words), (1, "error", words)]


def test_answered_gives_the_value_the_exception_or_a_timeout_naming_the_question():
    assert answered(lambda: 42, "a question", 5) == 42
    with pytest.raises(KeyError, match="m1"):
        answered(lambda: {}["m1"], "a question", 5)
    t0 = time.monotonic()
    with pytest.raises(TimeoutError, match="^the version check on the workers: no answer "
                                           "within 0.2 s$"):
        answered(threading.Event().wait, "the version check on the workers", 0.2)
    assert 0.2 <= time.monotonic() - t0 < 0.2 + 2  # 2 s for a busy machine
