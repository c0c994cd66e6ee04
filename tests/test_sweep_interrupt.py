"""Ctrl-C in `cosim sweep` on its local Dask cluster, sent as a terminal sends it: SIGINT to
the whole process group, the command and its Dask worker processes alike. The command
exits 130 with one line of words, no traceback and no Dask log line; the rows done are
the rows of a quiet sweep of the same runs, the others are marked "not run"; a Ctrl-C
while the cluster starts stops the sweep once it has started; a second Ctrl-C ends the
command at once. The native pair keeps the runs short (the 60 s step, about 18 ms each)."""

from __future__ import annotations

import csv
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from csv_watch import complete_at

from cosim.studies.sweep.collect import GRACE_SECONDS, NOT_RUN_WORDS

pytestmark = pytest.mark.slow  # each test starts a local Dask cluster, some two

RUNS = 600  # native runs: about 5 s on 2 workers, far longer than any test waits
# each run the 60 s step (6000 steps, some 18 ms; a batch of 32 about 0.5 s): the sweep
# sends its tasks one by one before it looks at Ctrl-C's flag, and the 10 s cubic's batches
# (about 0.1 s) could end while the others are being sent
RUN_OPTIONS = ("--scenario", "step", "--stop-time", "60")
SEED = 3
# The command's start (imports, the cluster's two worker processes) on a loaded 2-core
# machine: 3-10 s; the margin for what follows a Ctrl-C besides GRACE_SECONDS (closing
# the cluster: about 1 s).
START_TIMEOUT = 90.0
MARGIN = 10.0
DASK_NOISE = ("Traceback", "CancelledError", "KeyboardInterrupt", "distributed.",
              "Port 8787", "WARNING", "Exception")


class Sweep:
    """`cosim sweep` of RUNS mismatch runs of the native pair, in a session of its own
    (its process group holds it and its workers); stderr is read as it comes."""

    def __init__(self, native: Path, native_controller: Path, out: Path, runs: int = RUNS,
                 options: tuple[str, ...] = RUN_OPTIONS):
        cmd = [sys.executable, "-m", "cosim.cli", "sweep", "--runs", str(runs), "--seed",
               str(SEED), "--workers", "2", "--plant", str(native), "--controller",
               str(native_controller), "--out", str(out), *options]
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                     stdin=subprocess.DEVNULL, text=True,
                                     start_new_session=True)
        self.err: list[str] = []
        self.reader = threading.Thread(target=self._read, daemon=True)
        self.reader.start()
        self.out = out

    def _read(self) -> None:
        while True:
            chunk = self.proc.stderr.read(1)
            if not chunk:
                return
            self.err.append(chunk)

    def stderr(self) -> str:
        return "".join(self.err)

    def wait_for(self, ready, what: str) -> None:
        """Until ready() (AssertionError if the command ends first or it takes too long)."""
        deadline = time.monotonic() + START_TIMEOUT
        while not ready():
            assert self.proc.poll() is None, f"the sweep ended before {what}: {self.stderr()}"
            assert time.monotonic() < deadline, f"not {what} within {START_TIMEOUT} s"
            time.sleep(0.02)

    def rows_done(self) -> int:
        """Runs done as the progress bar last showed them."""
        counts = re.findall(rf"(\d+)/{RUNS} \[", self.stderr())
        return int(counts[-1]) if counts else 0

    def ctrl_c(self) -> float:
        os.killpg(self.proc.pid, signal.SIGINT)
        return time.monotonic()

    def end(self, timeout: float) -> tuple[int, str, str]:
        """(exit status, stdout, stderr) once it has ended."""
        try:
            self.proc.wait(timeout=timeout)  # stdout holds a line at most: no pipe fills up
        finally:
            if self.proc.poll() is None:
                os.killpg(self.proc.pid, signal.SIGKILL)
        self.reader.join(10)
        return self.proc.returncode, self.proc.stdout.read(), self.stderr()

    def group_empty(self, timeout: float = 20.0) -> bool:
        """Whether every process of its group (the workers too) has ended within timeout."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            try:
                os.killpg(self.proc.pid, 0)
            except ProcessLookupError:
                return True
            time.sleep(0.1)
        os.killpg(self.proc.pid, signal.SIGKILL)
        return False


def _words(stderr: str) -> list[str]:
    """stderr without the progress bar: its lines of words."""
    return [ln.strip() for ln in re.split(r"[\r\n]", stderr)
            if ln.strip() and not ln.strip().startswith("sweep:")]


def _worker_processes(pid: int) -> list[int]:
    """Dask's worker processes (multiprocessing's spawn_main) whose parent is pid, from
    /proc: they appear as the local cluster starts, and their imports take a second or
    two before they join it."""
    found = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
            if int(fields[1]) == pid and b"spawn_main" in (stat.parent / "cmdline").read_bytes():
                found.append(int(stat.parent.name))
        except OSError:
            continue  # ended meanwhile
    return found


def _rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def _check_interrupted(status: int, stderr: str, out: Path) -> tuple[list[dict], list[dict]]:
    """Exit 130, one line of words naming the counts and the files, no traceback or Dask
    log line; every run a row: (the rows done, the rows not run)."""
    assert status == 130, stderr
    for noise in DASK_NOISE:
        assert noise not in stderr, stderr
    csv_path, png_path = out / "sweep_mismatch.csv", out / "sweep_mismatch.png"
    words = _words(stderr)
    assert len(words) == 1, words
    m = re.fullmatch(rf"cosim: sweep interrupted \(Ctrl-C\): (\d+) of {RUNS} runs done, "
                     rf"(\d+) not run; wrote {re.escape(str(csv_path))} and "
                     rf"{re.escape(str(png_path))}", words[0])
    assert m, words[0]
    rows = _rows(csv_path)
    assert [int(r["run"]) for r in rows] == list(range(RUNS))
    not_run = [r for r in rows if r["status"] == "not run"]
    done = [r for r in rows if r["status"] != "not run"]
    assert (len(done), len(not_run)) == (int(m[1]), int(m[2]))
    for r in not_run:  # its parameters, no figures, the reason
        assert r["message"] == NOT_RUN_WORDS
        assert r["m1"] and r["max_error_deg"] == "" and r["settling_time_s"] == ""
    assert png_path.stat().st_size > 10_000
    return done, not_run


def test_ctrl_c_mid_sweep_keeps_the_rows_done_as_a_quiet_sweep_has_them(native,
                                                                         native_controller,
                                                                         tmp_path):
    sweep = Sweep(native, native_controller, tmp_path / "stopped")
    sweep.wait_for(lambda: sweep.rows_done() > 0, "a row was done")
    t0 = sweep.ctrl_c()
    # every row written (those not run too) within the grace and the margin; the figure
    # and the cluster's close come after, and a loaded machine slows those down
    done_at = complete_at(tmp_path / "stopped" / "sweep_mismatch.csv", RUNS,
                          lambda: sweep.proc.poll() is None, GRACE_SECONDS + MARGIN + 30)
    status, stdout, stderr = sweep.end(GRACE_SECONDS + MARGIN + 30)
    assert sweep.group_empty(), "worker processes outlived the sweep"
    done, not_run = _check_interrupted(status, stderr, tmp_path / "stopped")
    assert stdout == ""
    assert done_at - t0 < GRACE_SECONDS + MARGIN
    assert done and not_run
    # a quiet sweep of the same seed up to the last run done: the same rows, run by run
    last = max(int(r["run"]) for r in done)
    quiet = subprocess.run(
        [sys.executable, "-m", "cosim.cli", "sweep", "--runs", str(last + 1), "--seed",
         str(SEED), "--workers", "2", "--plant", str(native), "--controller",
         str(native_controller), "--out", str(tmp_path / "quiet"), *RUN_OPTIONS],
        capture_output=True, text=True, timeout=300, stdin=subprocess.DEVNULL)
    assert quiet.returncode in (0, 1), quiet.stderr  # 1: some drawn mismatch fails a run
    by_run = {r["run"]: r for r in _rows(tmp_path / "quiet" / "sweep_mismatch.csv")}
    for r in done:
        assert r == by_run[r["run"]]


def test_ctrl_c_while_the_cluster_starts_stops_the_sweep_when_it_starts(native,
                                                                         native_controller,
                                                                         tmp_path):
    """SIGINT while the local cluster starts its worker processes (they get it too): the
    workers ignore it, the command notes it, and the sweep stops as soon as it has started;
    no traceback."""
    sweep = Sweep(native, native_controller, tmp_path / "out")
    sweep.wait_for(lambda: len(_worker_processes(sweep.proc.pid)) == 2,
                   "the cluster started its two worker processes")
    # a moment for each to be Python (through the shell line that ignores SIGINT: a Ctrl-C
    # within the millisecond between its start and that line would end it)
    time.sleep(0.2)
    assert "sweep:" not in sweep.stderr()  # the sweep has not started
    sweep.ctrl_c()
    status, _, stderr = sweep.end(START_TIMEOUT)
    assert sweep.group_empty(), "worker processes outlived the sweep"
    done, not_run = _check_interrupted(status, stderr, tmp_path / "out")
    # only the tasks the scheduler had handed to the workers when the sweep looked at the
    # flag ran: at most 2 per worker thread (Dask's worker-saturation 1.1, rounded up),
    # each a batch of 600 // 16 = 37, capped at 32, runs
    assert len(done) <= 2 * 2 * 32 and len(not_run) >= RUNS - 2 * 2 * 32


def test_a_second_ctrl_c_ends_the_sweep_at_once(native, native_controller, tmp_path):
    sweep = Sweep(native, native_controller, tmp_path / "out")
    sweep.wait_for(lambda: sweep.rows_done() > 0, "a row was done")
    sweep.ctrl_c()
    time.sleep(0.2)
    assert sweep.proc.poll() is None  # still stopping (the grace, the cluster's close)
    t0 = sweep.ctrl_c()
    status, stdout, stderr = sweep.end(30)
    elapsed = time.monotonic() - t0
    assert status == 130, stderr
    assert elapsed < 3.0  # no grace, no closing of the cluster: the process ends
    assert sweep.group_empty(), "worker processes outlived the sweep"
    for noise in DASK_NOISE:
        assert noise not in stderr, stderr
    # the CSV, written as rows arrive, holds rows done (those the progress bar counted)
    csv_path = tmp_path / "out" / "sweep_mismatch.csv"
    assert _words(stderr) == [f"cosim: stopped at once (Ctrl-C twice): {csv_path} holds the "
                              "rows done before, no figure is written; cosim sweep --resume "
                              f"{tmp_path / 'out'} runs the others"]
    rows = _rows(csv_path)
    assert rows and all(r["status"] not in ("not run", "") for r in rows)
    assert not (tmp_path / "out" / "sweep_mismatch.png").exists()
