"""A sweep under chaos: `cosim sweep` on a Dask scheduler and two worker processes started
apart (127.0.0.1 only), while a killer thread SIGKILLs a random worker every few seconds and
starts a new one in its place, a bounded number of times. Every run's row is there exactly
once and equal, field by field as written in the CSV (every figure to its last digit), to
the row of a quiet sweep of the same runs on a local cluster; the command ends within a
deadline with the quiet sweep's exit status. The native pair with 2000 short runs, the
pythonfmu pair with 200."""

from __future__ import annotations

import csv
import random
import signal
import subprocess
import sys
import threading
import time
from collections import Counter
from pathlib import Path

import pytest
from test_sweep import START_TIMEOUT, ProcessCluster, process_cluster

pytestmark = pytest.mark.slow  # two sweeps each, one of them under a killer: about a minute

# What the killer does: the first kill KILL_AFTER s after the sweep's first task runs, then
# one every KILL_EVERY s, at most MAX_KILLS in all; it stops earlier when the sweep ends.
# A worker takes 2-5 s to start and join on the shared 2-core machine, so that at times
# one worker, or none, is left: both must lose no row.
KILL_AFTER = 1.0
KILL_EVERY = 2.5
MAX_KILLS = 6
# No hang: the chaos sweep ends within this many seconds (a quiet one takes 20-40 s; each
# kill costs at most a worker's start, and a batch run again)
DEADLINE = 300.0


class Killer(threading.Thread):
    """SIGKILLs a random one of the cluster's workers (seeded), then starts a new worker
    under a new name, every KILL_EVERY s, at most MAX_KILLS times; `stop` ends it at once.
    `kills`: the names killed, in order."""

    def __init__(self, cluster: ProcessCluster, seed: int) -> None:
        super().__init__(daemon=True)
        self.cluster = cluster
        self.rng = random.Random(seed)
        self.stopped = threading.Event()
        self.kills: list[str] = []
        self.started = 0

    def run(self) -> None:
        self.stopped.wait(KILL_AFTER)
        while len(self.kills) < MAX_KILLS and not self.stopped.is_set():
            alive = sorted(n for n, p in self.cluster.workers.items() if p.poll() is None)
            if alive:
                victim = self.rng.choice(alive)
                self.cluster.workers[victim].send_signal(signal.SIGKILL)
                self.cluster.workers[victim].wait(10)
                self.kills.append(victim)
            self.started += 1
            self.cluster.add_worker(f"new{self.started}")
            self.stopped.wait(KILL_EVERY)

    def stop(self) -> None:
        self.stopped.set()
        self.join(30)


def _sweep_command(plant: Path, controller: Path, runs: int, stop_time: float, out: Path,
                   *where: str) -> list[str]:
    return [sys.executable, "-m", "cosim.cli", "sweep", "--runs", str(runs), "--seed", "5",
            "--stop-time", str(stop_time), "--plant", str(plant), "--controller",
            str(controller), "--out", str(out), *where]


def _rows(out: Path) -> list[dict[str, str]]:
    with open(out / "sweep_mismatch.csv", newline="") as f:
        return list(csv.DictReader(f))


def _wait_for_a_task(address: str, sweep: subprocess.Popen) -> None:
    """Until a worker of that scheduler runs a task (AssertionError if the sweep ends first)."""
    from distributed import Client

    deadline = time.monotonic() + START_TIMEOUT
    with Client(address, timeout=START_TIMEOUT) as c:
        while not any(c.processing().values()):
            assert sweep.poll() is None, "the sweep ended before any task ran"
            assert time.monotonic() < deadline, f"no task ran within {START_TIMEOUT} s"
            time.sleep(0.05)


def _chaos_sweep(cluster: ProcessCluster, command: list[str], seed: int
                 ) -> tuple[subprocess.CompletedProcess, list[str]]:
    """The command run against the cluster while a Killer works on it: (its outcome, the
    workers killed)."""
    sweep = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                             stdin=subprocess.DEVNULL, text=True)
    killer = Killer(cluster, seed)
    try:
        _wait_for_a_task(cluster.address, sweep)
        killer.start()
        try:
            stdout, stderr = sweep.communicate(timeout=DEADLINE)
        except subprocess.TimeoutExpired:
            sweep.kill()
            stdout, stderr = sweep.communicate()
            raise AssertionError(f"the sweep did not end within {DEADLINE} s "
                                 f"(killed {killer.kills}): {stderr[-3000:]}") from None
    finally:
        killer.stop()
        if sweep.poll() is None:
            sweep.kill()
            sweep.wait(10)
    assert not killer.is_alive(), "the killer did not stop"
    return subprocess.CompletedProcess(command, sweep.returncode, stdout, stderr), killer.kills


def _check_chaos(plant: Path, controller: Path, runs: int, stop_time: float, tmp_path: Path,
                 seed: int) -> None:
    """A quiet sweep on a local cluster, then the same runs under chaos: the same rows, each
    once, and the same exit status."""
    quiet = subprocess.run(_sweep_command(plant, controller, runs, stop_time,
                                          tmp_path / "quiet", "--workers", "2"),
                           capture_output=True, text=True, timeout=DEADLINE,
                           stdin=subprocess.DEVNULL)
    expected = _rows(tmp_path / "quiet")
    assert [int(r["run"]) for r in expected] == list(range(runs))
    # 1 when some drawn mismatch fails a run, else 0
    assert quiet.returncode == int(any(r["status"] != "ok" for r in expected)), quiet.stderr
    with process_cluster(tmp_path / "cluster") as cluster:
        cluster.add_worker("a")
        cluster.add_worker("b")
        cluster.wait_for_workers(2)
        chaos, kills = _chaos_sweep(cluster, _sweep_command(
            plant, controller, runs, stop_time, tmp_path / "chaos", "--scheduler",
            cluster.address), seed)
    # the killer did its work while the sweep ran: at least two workers died under it
    assert 2 <= len(kills) <= MAX_KILLS, f"killed {kills}: the sweep ended too soon to test anything"
    assert chaos.returncode == quiet.returncode, chaos.stderr
    rows = sorted(_rows(tmp_path / "chaos"), key=lambda r: int(r["run"]))
    counts = Counter(int(r["run"]) for r in rows)
    assert sorted(counts) == list(range(runs)) and set(counts.values()) == {1}
    differ = [(r, q) for r, q in zip(rows, expected) if r != q]
    assert not differ, f"{len(differ)} rows differ from the quiet sweep's, the first: {differ[0]}"


def test_native_sweep_under_a_worker_killer_keeps_every_row(native, native_controller,
                                                            tmp_path):
    # 2000 runs of 5 s (about 3 ms each, some 20 s on two workers; runs 18, 100, 660 and
    # 1728 of seed 5 reach the joint limit: exit status 1, and failed rows compared too)
    _check_chaos(native, native_controller, 2000, 5.0, tmp_path, seed=1)


def test_pythonfmu_sweep_under_a_worker_killer_keeps_every_row(fmus, tmp_path):
    # 200 runs of 5 s of the pythonfmu pair (about 0.25 s each, some 25 s on two workers;
    # runs 18 and 100 fail as in the native sweep: exit status 1)
    _check_chaos(fmus["plant"], fmus["controller"], 200, 5.0, tmp_path, seed=2)

