"""Checkpoints and resume of a long `cosim run`: a run stopped after a checkpoint and resumed
gives the uninterrupted run's CSV and .npy byte for byte, and its metrics to the last bit,
for the native pair and the pythonfmu pair of both FMI versions; a child `cosim run`
SIGKILLed at random moments and resumed each time ends with the same files; a checkpoint
of another FMU, version or setup, a damaged one and an FMU that cannot serialize its
state are refused in words with exit 2.

The oracle is always the same run made in one go without checkpoints: nothing of the
checkpoint's code is used to make it.
"""

from __future__ import annotations

import dataclasses
import os
import random
import signal
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest

import cosim.master.loop as loop
from cosim.cli import main
from cosim.master.checkpoint import read_checkpoint, write_checkpoint
from cosim.studies.scenarios import checkpoint_path, run_scenario

ROOT = Path(__file__).resolve().parent.parent
PAIRS = {  # modelIdentifiers of plant and controller
    "native FMI 2.0": ("FingerPlantNative", "BacksteppingControllerNative"),
    "native FMI 3.0": ("FingerPlantNative3", "BacksteppingControllerNative3"),
    "pythonfmu FMI 2.0": ("FingerPlant", "BacksteppingController"),
    "pythonfmu FMI 3.0": ("FingerPlant3", "BacksteppingController3"),
}


class StopAt:
    """Stands in for the master's interrupt flag: set from the `at`-th look on, as a
    Ctrl-C at communication point at - 1 would be (the rows after the last checkpoint
    are then on disk too, and the resumed run must cut them)."""

    def __init__(self, at: int) -> None:
        self.at, self.calls = at, 0

    def is_set(self) -> bool:
        self.calls += 1
        return self.calls >= self.at


def files_of(folder: Path, stem: str = "step_law2") -> tuple[bytes, bytes]:
    return (folder / f"{stem}.csv").read_bytes(), (folder / f"{stem}.npy").read_bytes()


def interrupted_then_resumed(monkeypatch, plant, controller, out: Path, at: int, **kw):
    """A run into out stopped at point `at` (checkpoints every kw['checkpoint_every']),
    then resumed in this process: (the stopped run, the resumed run)."""
    with monkeypatch.context() as m:
        m.setattr(loop, "INTERRUPTED", StopAt(at))
        stopped = run_scenario(plant, controller, out_dir=out, echo=None, **kw)
    every = kw.pop("checkpoint_every")
    resumed = run_scenario(plant, controller, out_dir=out, echo=None, resume=True, **kw)
    assert read_checkpoint(checkpoint_path(out, kw["scenario"], kw["law"])).every == every
    return stopped, resumed


@pytest.mark.parametrize("pair", PAIRS)
def test_a_resumed_run_is_the_uninterrupted_run_bit_for_bit(pair, fmu_named, tmp_path,
                                                            monkeypatch):
    plant, controller = (fmu_named(name) for name in PAIRS[pair])
    kw = dict(scenario="step", law=2, stop_time=3.0)
    whole = run_scenario(plant, controller, out_dir=tmp_path / "whole", echo=None, **kw)
    stopped, resumed = interrupted_then_resumed(
        monkeypatch, plant, controller, tmp_path / "resumed", 173, checkpoint_every=50,
        chunk_rows=64, **kw)
    assert stopped.result.status == "interrupted" and len(stopped.result.recorder) == 173
    assert resumed.result.status == "ok" and len(resumed.result.recorder) == 301
    assert files_of(tmp_path / "resumed") == files_of(tmp_path / "whole")
    assert resumed.metrics == whole.metrics  # floats compared exactly
    assert np.array_equal(resumed.result.recorder.data, whole.result.recorder.data)


@pytest.mark.parametrize("scheme", ["gauss-seidel", "jacobi"])
def test_checkpoints_off_the_recording_grid_and_a_long_run_out_of_memory(
        native, native_controller, tmp_path, monkeypatch, scheme):
    """Every 7th point recorded, a checkpoint every 30 steps (not a multiple of 7), the rows
    handed back as a map of the .npy (memory_bytes 0) and buffered 5 at a time; both
    coupling schemes (Jacobi's delay is in the FMUs' inputs, so in their states)."""
    kw = dict(scenario="cubic", law=2, stop_time=4.0, output_interval=7, memory_bytes=0,
              chunk_rows=5, scheme=scheme)
    whole = run_scenario(native, native_controller, out_dir=tmp_path / "whole", echo=None, **kw)
    _, resumed = interrupted_then_resumed(monkeypatch, native, native_controller,
                                          tmp_path / "resumed", 250, checkpoint_every=30, **kw)
    assert resumed.result.status == "ok"
    assert files_of(tmp_path / "resumed", "cubic_law2") == files_of(tmp_path / "whole",
                                                                     "cubic_law2")
    assert resumed.metrics == whole.metrics


def test_a_finished_run_says_so_and_does_nothing(native, native_controller, tmp_path):
    kw = dict(scenario="step", law=2, stop_time=1.0, out_dir=tmp_path, echo=None)
    done = run_scenario(native, native_controller, checkpoint_every=40, **kw)
    before = files_of(tmp_path), {p.name: p.stat().st_mtime_ns for p in tmp_path.iterdir()}
    again = run_scenario(native, native_controller, resume=True, **kw)
    assert done.result.status == "ok"
    assert again.result.status == "finished" and "nothing to resume" in again.result.message
    assert (files_of(tmp_path), {p.name: p.stat().st_mtime_ns for p in tmp_path.iterdir()}) \
        == before


# --- the command line: kept options, refusals ------------------------------------------------

def cli(*args: object) -> list[str]:
    return ["run", *map(str, args)]


@pytest.fixture
def stopped_cli_run(native, native_controller, tmp_path, monkeypatch):
    """A `cosim run` of the native pair stopped at point 120 of 200 (checkpoint at 100)."""
    out = tmp_path / "out"
    with monkeypatch.context() as m:
        m.setattr(loop, "INTERRUPTED", StopAt(120))
        code = main(cli("--scenario", "step", "--stop-time", 2, "--no-reference",
                        "--checkpoint-every", 50, "--plant", native, "--controller",
                        native_controller, "--out", out))
    assert code == 130
    return out


def test_resume_alone_takes_the_runs_options_from_the_checkpoint(stopped_cli_run, native,
                                                                 native_controller, tmp_path,
                                                                 capsys):
    assert main(cli("--scenario", "step", "--stop-time", 2, "--no-reference", "--plant", native,
                    "--controller", native_controller, "--out", tmp_path / "whole")) == 0
    capsys.readouterr()
    assert main(cli("--resume", stopped_cli_run)) == 0
    assert files_of(stopped_cli_run) == files_of(tmp_path / "whole")
    assert main(cli("--resume", stopped_cli_run)) == 0
    assert "step: the run had finished at t = 2 s (201 rows): nothing to resume" \
        in capsys.readouterr().out


@pytest.mark.slow
def test_all_scenarios_resume_where_each_stopped(native, native_controller, tmp_path,
                                                 monkeypatch, capsys):
    """--scenario all stopped in the step's run: the resume continues the step from its
    checkpoint and runs the cubic, which had not started, from the beginning."""
    run = cli("--scenario", "all", "--stop-time", 2, "--no-reference", "--plant", native,
              "--controller", native_controller)
    assert main([*run, "--out", str(tmp_path / "whole")]) == 0
    with monkeypatch.context() as m:
        m.setattr(loop, "INTERRUPTED", StopAt(120))
        assert main([*run, "--checkpoint-every", "50", "--out", str(tmp_path / "out")]) == 130
    assert not (tmp_path / "out" / "cubic_law2.csv").exists()
    capsys.readouterr()
    assert main(cli("--resume", tmp_path / "out")) == 0
    said = capsys.readouterr().out
    assert "no checkpoint" in said and "cubic" in said
    for stem in ("step_law2", "cubic_law2"):
        assert files_of(tmp_path / "out", stem) == files_of(tmp_path / "whole", stem)
    assert main(cli("--resume", tmp_path / "out")) == 0
    said = capsys.readouterr().out
    assert said.count("nothing to resume") == 2, said


def refused(capsys, *args) -> str:
    code = main(cli(*args))
    err = capsys.readouterr().err
    assert code == 2, err
    assert "Traceback" not in err and "Error" not in err and "Exception" not in err
    return err


def test_a_checkpoint_of_another_fmu_is_refused(stopped_cli_run, native3, capsys):
    before = files_of(stopped_cli_run)
    err = refused(capsys, "--resume", stopped_cli_run, "--plant", native3)
    assert f"cannot resume from {stopped_cli_run / 'step_law2.checkpoint'}: it was written by " \
           "another run" in err
    assert 'FMUs plant FMI version: "2.0" in the checkpoint, "3.0" now' in err
    assert "FMUs plant GUID" in err and "FMUs plant SHA-256" in err
    assert files_of(stopped_cli_run) == before  # nothing cut


def test_a_checkpoint_of_another_setup_is_refused(stopped_cli_run, capsys):
    err = refused(capsys, "--resume", stopped_cli_run, "--set", "plant.m1=0.06")
    assert "start values plant m1: (none) in the checkpoint, 0.06 now" in err
    err = refused(capsys, "--resume", stopped_cli_run, "--stop-time", 3)
    assert "stop time: 2.0 in the checkpoint, 3.0 now" in err


def test_a_checkpoint_of_another_version_of_the_project_is_refused(stopped_cli_run, capsys):
    path = stopped_cli_run / "step_law2.checkpoint"
    cp = read_checkpoint(path)
    write_checkpoint(path, dataclasses.replace(
        cp, identity={**cp.identity, "project version": "0.0.1"}))
    err = refused(capsys, "--resume", stopped_cli_run)
    assert 'project version: "0.0.1" in the checkpoint, "' in err


@pytest.mark.parametrize("damage, words", [
    (lambda b: b[:len(b) // 2], "is damaged: its"),
    (lambda b: b[:200] + bytes([b[200] ^ 1]) + b[201:], "is damaged: its"),
    (lambda b: b"not a checkpoint\n", "is not a checkpoint of cosim run"),
    (lambda b: b"", "is not a checkpoint of cosim run"),
])
def test_a_damaged_checkpoint_is_refused(stopped_cli_run, capsys, damage, words):
    path = stopped_cli_run / "step_law2.checkpoint"
    path.write_bytes(damage(path.read_bytes()))
    err = refused(capsys, "--resume", stopped_cli_run)
    assert f"{path} {words}" in err


def test_rows_changed_after_the_checkpoint_are_refused(stopped_cli_run, capsys):
    csv = stopped_cli_run / "step_law2.csv"
    csv.write_bytes(csv.read_bytes()[:1000])
    err = refused(capsys, "--resume", stopped_cli_run)
    assert f"cannot resume: {csv} has 1000 bytes" in err


def test_a_new_run_into_the_folder_removes_the_checkpoint_a_refused_one_keeps_it(
        stopped_cli_run, native, native_controller, capsys):
    path = stopped_cli_run / "step_law2.checkpoint"
    run = ("--scenario", "step", "--stop-time", 1, "--no-reference", "--plant", native,
           "--controller", native_controller, "--out", stopped_cli_run)
    refused(capsys, *run, "--record", "plant.theta9")
    assert path.exists()
    assert main(cli(*run)) == 0  # its rows replace the checkpoint's
    assert not path.exists()
    assert "holds no checkpoint" in refused(capsys, "--resume", stopped_cli_run)


def test_a_folder_without_a_checkpoint_is_refused(tmp_path, capsys):
    err = refused(capsys, "--resume", tmp_path)
    assert f"--resume {tmp_path}: the folder holds no checkpoint (*.checkpoint)" in err


@pytest.mark.parametrize("args, words", [
    (("--checkpoint-every", 0), "--checkpoint-every = 0 must be a whole number of "
                                "communication steps >= 1"),
    (("--ssp", "{tmp}/loop.ssp", "--checkpoint-every", 5),
     "--ssp {tmp}/loop.ssp: an SSP package's run has no checkpoints"),
    (("--resume", "{tmp}/none"), "--resume {tmp}/none: there is no such folder"),
    (("--resume", "{tmp}", "--out", "{tmp}/other"),
     "--resume {tmp} writes into {tmp}: --out {tmp}/other names another folder"),
])
def test_checkpoint_options_given_wrong_are_refused(tmp_path, capsys, args, words):
    err = refused(capsys, *(str(a).format(tmp=tmp_path) for a in args))
    assert words.format(tmp=tmp_path) in err


def without_serialization(fmu: Path, out: Path) -> Path:
    """A copy of an FMU whose modelDescription no longer declares canSerializeFMUstate."""
    with zipfile.ZipFile(fmu) as src, zipfile.ZipFile(out, "w") as dst:
        for item in src.infolist():
            data = src.read(item)
            if item.filename == "modelDescription.xml":
                assert b'canSerializeFMUstate="true"' in data
                data = data.replace(b'canSerializeFMUstate="true"', b'canSerializeFMUstate="false"')
            dst.writestr(item, data)
    return out


def test_an_fmu_that_cannot_serialize_its_state_is_refused_up_front(native, native_controller,
                                                                     tmp_path, capsys):
    plant = without_serialization(native, tmp_path / "NoState.fmu")
    err = refused(capsys, "--scenario", "step", "--stop-time", 1, "--no-reference",
                  "--checkpoint-every", 10, "--plant", plant, "--controller", native_controller,
                  "--out", tmp_path / "out")
    assert (f"checkpoints need every FMU's serialized FMU state: the plant FMU {plant} cannot "
            "give it: its modelDescription does not declare canSerializeFMUstate") in err
    assert not (tmp_path / "out").exists()


def test_a_model_exchange_plant_is_refused_up_front(native, native_controller, tmp_path, capsys):
    err = refused(capsys, "--scenario", "step", "--stop-time", 1, "--no-reference",
                  "--interface", "me", "--checkpoint-every", 10, "--plant", native,
                  "--controller", native_controller, "--out", tmp_path / "out")
    assert "it runs as Model Exchange, whose integrator the master keeps outside" in err


# --- SIGKILL at random moments -------------------------------------------------------------------

def child(args: list[str], log: Path) -> subprocess.Popen:
    env = {**os.environ, "PYTHONDONTWRITEBYTECODE": "1"}
    with log.open("ab") as f:
        return subprocess.Popen([sys.executable, "-m", "cosim.cli", *args], cwd=ROOT, env=env,
                                stdout=f, stderr=subprocess.STDOUT)


def wait_for_new_checkpoint(proc: subprocess.Popen, path: Path, after: int) -> None:
    """Until the child has written a checkpoint newer than `after` (ns) or has ended."""
    deadline = time.monotonic() + 120
    while proc.poll() is None and time.monotonic() < deadline:
        if path.exists() and path.stat().st_mtime_ns > after:
            return
        time.sleep(0.01)


def table_row(log: Path) -> list[str] | None:
    """The co-simulation's row of the last table in a log, without its wall time (None: no
    table, when the last kill came after the run had finished, before its table)."""
    rows = [line for line in log.read_text().splitlines() if line.startswith("step: cosim")]
    return rows[-1].split()[:-1] if rows else None


@pytest.mark.slow
def test_sigkill_at_random_moments_then_resume_gives_the_uninterrupted_run(fmus, tmp_path):
    """The pythonfmu pair over 50 s (5000 steps, a checkpoint every 50): SIGKILL a seeded
    random time after a checkpoint, resume, kill again, ..., resume to the end."""
    rng = random.Random(26)
    out, whole = tmp_path / "out", tmp_path / "whole"
    run = ["run", "--scenario", "step", "--stop-time", "50", "--no-reference",
           "--plant", str(fmus["plant"]), "--controller", str(fmus["controller"])]
    log = tmp_path / "killed.log"
    assert child([*run, "--out", str(whole)], tmp_path / "whole.log").wait(300) == 0
    path = out / "step_law2.checkpoint"
    kills, steps = 0, []
    args = [*run, "--checkpoint-every", "50", "--out", str(out)]
    while kills < 3:
        last = path.stat().st_mtime_ns if path.exists() else 0
        proc = child(args, log)
        wait_for_new_checkpoint(proc, path, last)
        time.sleep(rng.uniform(0.05, 0.5))
        if proc.poll() is not None:
            break
        proc.send_signal(signal.SIGKILL)
        proc.wait(60)
        kills += 1
        steps.append(read_checkpoint(path).step)
        args = ["run", "--resume", str(out)]
    print(f"killed {kills} times, the last checkpoints before the kills at steps {steps}")
    assert kills >= 2, log.read_text()
    assert steps == sorted(steps) and steps[0] >= 50
    assert child(["run", "--resume", str(out)], log).wait(300) == 0, log.read_text()
    assert read_checkpoint(path).finished
    assert files_of(out) == files_of(whole)
    if table_row(log) is not None:
        assert table_row(log) == table_row(tmp_path / "whole.log")
