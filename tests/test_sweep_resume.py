"""`cosim sweep --resume OUT`: a sweep stopped in each way it can stop (its process killed
with SIGKILL, its scheduler killed, Ctrl-C) resumes to the bytes of the CSV of a sweep
that was never stopped; a resume that is not the same sweep (another seed, an FMU changed,
another version of the project) is refused, saying what differs; and the pieces (the rows
read back, which runs are done, the journal) against hand-made rows. The native pair with
a short stop time keeps the sweeps short (a few ms a run)."""

from __future__ import annotations

import csv
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from cosim.studies.sweep import RunSpec, mismatch_specs, write_rows
from cosim.studies.sweep.resume import (
    RowJournal,
    differences,
    read_rows,
    split_runs,
    unfinished,
)

RUNS = 400
SEED = 5
STOP = "4"  # s: a native run takes about 4 ms, the sweep a few seconds on 2 workers
START_TIMEOUT = 120.0  # s for a command or a cluster to come up on a busy 2-core machine


def _sweep_cmd(native: Path, native_controller: Path, out: Path, *more: str) -> list[str]:
    return [sys.executable, "-m", "cosim.cli", "sweep", "--runs", str(RUNS), "--seed",
            str(SEED), "--stop-time", STOP, "--plant", str(native), "--controller",
            str(native_controller), "--out", str(out), *more]


def _cosim(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "cosim.cli", *args], capture_output=True,
                          text=True, timeout=timeout, stdin=subprocess.DEVNULL)


def _rows_in(path: Path) -> int:
    """Rows of a CSV now (0 when there is none yet)."""
    try:
        with open(path, newline="") as f:
            return max(0, sum(1 for _ in f) - 1)
    except FileNotFoundError:
        return 0


def _start(cmd: list[str]) -> subprocess.Popen:
    """The command in a session of its own (its group holds it and its local workers)."""
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            stdin=subprocess.DEVNULL, text=True, start_new_session=True)


def _wait_for_rows(proc: subprocess.Popen, csv_path: Path, n: int = 1) -> int:
    """Until the CSV holds n rows at least (AssertionError if the command ends first)."""
    deadline = time.monotonic() + START_TIMEOUT
    while (found := _rows_in(csv_path)) < n:
        assert proc.poll() is None, f"the sweep ended first: {proc.communicate()}"
        assert time.monotonic() < deadline, f"no {n} rows within {START_TIMEOUT} s"
        time.sleep(0.01)
    return found


def _end_group(proc: subprocess.Popen) -> None:
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    proc.wait(30)


@pytest.fixture(scope="module")
def quiet_csv(native, native_controller, tmp_path_factory) -> bytes:
    """The CSV of the sweep never stopped."""
    out = tmp_path_factory.mktemp("quiet")
    p = subprocess.run(_sweep_cmd(native, native_controller, out, "--workers", "2"),
                       capture_output=True, text=True, timeout=600, stdin=subprocess.DEVNULL)
    assert p.returncode in (0, 1), p.stderr  # 1: a drawn mismatch may fail a run
    return (out / "sweep_mismatch.csv").read_bytes()


def _resume_and_compare(out: Path, quiet: bytes, *more: str) -> subprocess.CompletedProcess:
    """Resume the sweep in out (nothing but --resume and where it runs): its CSV is the
    quiet sweep's, byte for byte, and a figure is there."""
    p = _cosim("sweep", "--resume", str(out), *more)
    assert p.returncode in (0, 1), p.stderr
    assert (out / "sweep_mismatch.csv").read_bytes() == quiet
    assert (out / "sweep_mismatch.png").stat().st_size > 10_000
    return p


@pytest.mark.slow
def test_a_killed_sweep_resumes_to_the_rows_of_a_sweep_never_stopped(native, native_controller,
                                                                     quiet_csv, tmp_path):
    """SIGKILL of the `cosim sweep` process itself once its CSV holds rows: the CSV written
    as rows arrived is whole (the rows done, every one a row of the quiet sweep), and the
    resume runs only the others."""
    out = tmp_path / "killed"
    proc = _start(_sweep_cmd(native, native_controller, out, "--workers", "2"))
    try:
        _wait_for_rows(proc, out / "sweep_mismatch.csv")
        proc.send_signal(signal.SIGKILL)  # the command only, not its workers
        proc.wait(30)
    finally:
        _end_group(proc)  # its workers, if they outlived it
    rows = read_rows(out / "sweep_mismatch.csv")
    assert 0 < len(rows) < RUNS  # killed mid-sweep
    quiet = {r["run"]: r for r in read_rows_from_bytes(quiet_csv, tmp_path)}
    assert all(r == quiet[r["run"]] for r in rows)
    p = _resume_and_compare(out, quiet_csv, "--workers", "2")
    assert f"{RUNS - len(rows)} run now on local cluster" in p.stdout
    assert f"{len(rows)} kept from before" in p.stdout


def read_rows_from_bytes(data: bytes, folder: Path) -> list[dict]:
    path = folder / "rows.csv"
    path.write_bytes(data)
    return read_rows(path)


@pytest.mark.slow
def test_a_sweep_stopped_by_ctrl_c_resumes_to_the_rows_of_a_sweep_never_stopped(
        native, native_controller, quiet_csv, tmp_path):
    """Ctrl-C (SIGINT to the command's group, as a terminal sends it): exit 130 with rows
    "not run"; the resume runs those."""
    out = tmp_path / "ctrl-c"
    proc = _start(_sweep_cmd(native, native_controller, out, "--workers", "2"))
    try:
        _wait_for_rows(proc, out / "sweep_mismatch.csv")
        os.killpg(proc.pid, signal.SIGINT)
        _, stderr = proc.communicate(timeout=120)
    finally:
        _end_group(proc)
    assert proc.returncode == 130, stderr
    rows = read_rows(out / "sweep_mismatch.csv")
    not_run = [r for r in rows if r["status"] == "not run"]
    assert len(rows) == RUNS and not_run  # every run a row, some not run
    p = _resume_and_compare(out, quiet_csv, "--workers", "2")
    assert f"{len(not_run)} run now on local cluster" in p.stdout


@pytest.mark.slow
def test_a_sweep_whose_scheduler_died_resumes_on_another_cluster(native, native_controller,
                                                                  quiet_csv, tmp_path):
    """A sweep on a scheduler and a worker started apart; the scheduler SIGKILLed once the
    CSV holds rows: exit 2, the runs not done "lost"; the resume, on a local cluster, runs
    them."""
    procs = []
    info = tmp_path / "scheduler.json"

    def spawn(cmd: list[str], name: str) -> subprocess.Popen:
        log = open(tmp_path / f"{name}.log", "w")
        p = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT,
                             stdin=subprocess.DEVNULL, cwd=tmp_path, start_new_session=True)
        log.close()
        procs.append(p)
        return p

    out = tmp_path / "lost"
    try:
        scheduler = spawn([sys.executable, "-m", "dask", "scheduler", "--host", "127.0.0.1",
                           "--port", "0", "--no-dashboard", "--scheduler-file", str(info)],
                          "scheduler")
        deadline = time.monotonic() + START_TIMEOUT
        while not info.is_file() or not info.read_text().strip().endswith("}"):
            assert time.monotonic() < deadline and scheduler.poll() is None, \
                (tmp_path / "scheduler.log").read_text()
            time.sleep(0.1)
        address = json.loads(info.read_text())["address"]
        spawn([sys.executable, "-m", "dask", "worker", address, "--nthreads", "1",
               "--no-nanny", "--host", "127.0.0.1", "--no-dashboard"], "worker")
        sweep = _start(_sweep_cmd(native, native_controller, out, "--scheduler", address,
                                  "--runs-per-task", "4", "--connect-timeout", "3"))
        procs.append(sweep)
        _wait_for_rows(sweep, out / "sweep_mismatch.csv")
        scheduler.kill()
        _, stderr = sweep.communicate(timeout=120)
        assert sweep.returncode == 2, stderr
        assert f"lost the Dask scheduler at {address}" in stderr
    finally:
        for p in procs:
            _end_group(p)
    rows = read_rows(out / "sweep_mismatch.csv")
    lost = [r for r in rows if str(r["message"]).startswith("lost the Dask scheduler")]
    assert len(rows) == RUNS and lost
    p = _resume_and_compare(out, quiet_csv, "--workers", "2")
    assert f"{len(lost)} run now on local cluster" in p.stdout


# --- a resume that is not the same sweep ---------------------------------------------------

@pytest.fixture(scope="module")
def small_sweep(native, native_controller, tmp_path_factory) -> Path:
    """A finished sweep of 6 runs, its folder kept as made (copy it to change it)."""
    out = tmp_path_factory.mktemp("small") / "out"
    p = _cosim("sweep", "--runs", "6", "--seed", "2", "--stop-time", "0.5", "--workers", "1",
               "--plant", str(native), "--controller", str(native_controller), "--out", str(out))
    assert p.returncode in (0, 1), p.stderr
    return out


def _copy(folder: Path, tmp_path: Path) -> Path:
    mine = tmp_path / "sweep"
    shutil.copytree(folder, mine)
    return mine


@pytest.mark.slow  # the small sweep's local cluster
def test_a_finished_sweep_resumes_to_itself_without_a_cluster(small_sweep, tmp_path):
    out = _copy(small_sweep, tmp_path)
    before = (out / "sweep_mismatch.csv").read_bytes()
    (out / "sweep_mismatch.png").unlink()
    p = _cosim("sweep", "--resume", str(out))
    assert p.returncode in (0, 1), p.stderr
    assert "6 runs (" in p.stdout and "all done before, none to run" in p.stdout
    assert (out / "sweep_mismatch.csv").read_bytes() == before
    assert (out / "sweep_mismatch.png").is_file()


@pytest.mark.slow  # the small sweep's local cluster
def test_another_seed_or_changed_fmu_is_refused_saying_what_differs(small_sweep, native,
                                                                    fmus, tmp_path):
    out = _copy(small_sweep, tmp_path)
    before = (out / "sweep_mismatch.csv").read_bytes()
    p = _cosim("sweep", "--resume", str(out), "--seed", "3")
    assert p.returncode == 2
    assert f"cosim: --resume {out}: this is not the sweep of {out / 'sweep_mismatch.json'}" \
        in p.stderr
    assert "seed: 2 when the sweep started, 3 now" in p.stderr
    assert "Traceback" not in p.stderr
    # the plant rebuilt into another file at the same path: its GUID and SHA-256 differ
    plant = tmp_path / "FingerPlantNative.fmu"
    shutil.copy(native, plant)
    identity = json.loads((out / "sweep_mismatch.json").read_text())
    identity["options"]["plant"] = str(plant)
    (out / "sweep_mismatch.json").write_text(json.dumps(identity))
    shutil.copy(fmus["plant"], plant)  # the Python plant where the native one was
    p = _cosim("sweep", "--resume", str(out))
    assert p.returncode == 2
    assert "plant FMU SHA-256: " in p.stderr and "plant FMU GUID: " in p.stderr
    assert (out / "sweep_mismatch.csv").read_bytes() == before  # nothing written


@pytest.mark.slow  # the small sweep's local cluster
def test_another_version_of_the_project_is_refused(small_sweep, tmp_path, monkeypatch, capsys):
    import cosim.cli as cli
    import cosim.cli.sweep_resume as sweep_resume

    out = _copy(small_sweep, tmp_path)
    real = sweep_resume.sweep_project()
    monkeypatch.setattr(sweep_resume, "sweep_project",
                        lambda: {**real, "version": "9.9.9", "sources": "0123456789abcdef"})
    assert cli.main(["sweep", "--resume", str(out)]) == 2
    err = capsys.readouterr().err
    assert f"project fingerfmu: {real['version']} when the sweep started, 9.9.9 now" in err
    assert f"project sources: {real['sources']} when the sweep started, 0123456789abcdef now" \
        in err


@pytest.mark.slow  # the small sweep's local cluster
def test_a_csv_of_another_sweep_is_refused(small_sweep, tmp_path):
    out = _copy(small_sweep, tmp_path)
    rows = read_rows(out / "sweep_mismatch.csv")
    rows[3]["m1"] = rows[3]["m1"] * 2
    write_rows(rows, out / "sweep_mismatch.csv")
    p = _cosim("sweep", "--resume", str(out))
    assert p.returncode == 2
    assert f"{out / 'sweep_mismatch.csv'}: run 3 has m1 = {rows[3]['m1']!r} where this " \
        "sweep's run 3 has m1 = " in p.stderr


def test_resume_of_a_folder_without_a_sweep_is_refused(tmp_path, capsys):
    import cosim.cli as cli

    assert cli.main(["sweep", "--resume", str(tmp_path / "nowhere")]) == 2
    assert f"--resume {tmp_path / 'nowhere'}: there is no such folder" in capsys.readouterr().err
    assert cli.main(["sweep", "--resume", str(tmp_path)]) == 2
    assert "the folder holds no sweep (no sweep_<study>.json" in capsys.readouterr().err
    for study in ("gains", "mismatch"):
        (tmp_path / f"sweep_{study}.json").write_text("{}")
    assert cli.main(["sweep", "--resume", str(tmp_path)]) == 2
    assert "the folder holds the sweeps gains, mismatch: give --study" in capsys.readouterr().err
    assert cli.main(["sweep", "--resume", str(tmp_path), "--study", "gains"]) == 2
    assert f"{tmp_path / 'sweep_gains.json'} is not a sweep identity of format 1" \
        in capsys.readouterr().err
    assert cli.main(["sweep", "--resume", str(tmp_path), "--out", str(tmp_path / "x")]) == 2
    assert "--out " in capsys.readouterr().err


# --- the pieces, against hand-made rows ------------------------------------------------------

def _hand_rows() -> tuple[list[RunSpec], list[dict]]:
    """Five runs and their rows as each kind of outcome makes them."""
    specs = mismatch_specs(5, 0.2, seed=4)
    outcomes = [
        {"status": "ok", "settling_time_s": None, "overshoot_deg": 0,
         "max_error_deg": 0.0017750000000000001, "peak_voltage_V": 8.68, "message": ""},
        {"status": "failed", "message": "plant: diverged at t = 0.02 s"},
        {"status": "not run", "message": "not run: the sweep was interrupted (Ctrl-C) before "
                                         "this run finished"},
        {"status": "error", "message": "lost the Dask scheduler at tcp://127.0.0.1:1 (closed)"},
        {"status": "error", "message": "KilledWorker: the workers of run 4 died"},
    ]
    return specs, [{"run": s.index, **dict(s.controller), **o} for s, o in zip(specs, outcomes)]


def test_rows_read_back_write_the_same_bytes(tmp_path):
    """Every cell as written reads back to a value that writes the same text: floats by
    repr, an int 0 stays 0, an empty figure None."""
    _, rows = _hand_rows()
    write_rows(rows, tmp_path / "a.csv")
    back = read_rows(tmp_path / "a.csv")
    assert back[0]["overshoot_deg"] == 0 and isinstance(back[0]["overshoot_deg"], int)
    assert back[0]["settling_time_s"] is None and back[1]["max_error_deg"] is None
    assert back[0]["m1"] == rows[0]["m1"]  # the same float, bit for bit
    write_rows(back, tmp_path / "b.csv")
    assert (tmp_path / "a.csv").read_bytes() == (tmp_path / "b.csv").read_bytes()


def test_the_runs_still_to_do_are_those_not_done_by_the_run_itself(tmp_path):
    specs, rows = _hand_rows()
    assert [unfinished(r) for r in rows] == [False, False, True, True, True]
    kept, todo = split_runs(tmp_path / "s.csv", specs, rows[:1] + rows[2:])  # run 1 absent
    assert [r["run"] for r in kept] == [0]
    assert [s.index for s in todo] == [1, 2, 3, 4]
    with pytest.raises(ValueError, match="run 0 has two rows"):
        split_runs(tmp_path / "s.csv", specs, rows + rows[:1])
    with pytest.raises(ValueError, match="run 7 is not a run of this sweep .it has 5 runs"):
        split_runs(tmp_path / "s.csv", specs, [{**rows[0], "run": 7}])


def test_differences_name_what_changed_in_words():
    then = {"study": "mismatch", "seed": 1, "plant FMU": {"file": "/a/p.fmu", "GUID": "{1}",
                                                           "SHA-256": "aa"}}
    now = {"study": "mismatch", "seed": 2, "plant FMU": {"file": "/b/p.fmu", "GUID": "{1}",
                                                          "SHA-256": "bb"}}
    assert differences(then, now) == ["seed: 1 when the sweep started, 2 now",
                                      "plant FMU SHA-256: aa when the sweep started, bb now"]
    assert differences(then, {**then, "plant FMU": {**then["plant FMU"], "file": "/c"}}) == []


def test_the_journal_writes_the_identity_first_and_then_at_most_every_half_second(tmp_path):
    calls = []
    path = tmp_path / "sweep.csv"
    journal = RowJournal(path, [], seconds=3600, prologue=lambda: calls.append(path.exists()))
    _, rows = _hand_rows()
    journal.add(rows[:1])
    assert calls == [False] and len(read_rows(path)) == 1  # the first rows at once
    journal.add(rows[1:3])
    assert len(read_rows(path)) == 1  # not again within `seconds`
    journal.flush()
    assert calls == [False] and [r["run"] for r in read_rows(path)] == [0, 1, 2]
    with open(path, newline="") as f:
        assert next(csv.reader(f))[0] == "run"
