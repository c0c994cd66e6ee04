"""Ctrl-C in every phase of `cosim run` and the big-run rule.

The phase tests start `python -m cosim.cli run` as a child, read its progress lines until
it is in the phase, send SIGINT and check: exit 130, one line of words on stderr and no
traceback, the table of what was reached, the CSV/.npy and figure kept with their rows,
and the time from the signal to the exit. The monolithic references are also interrupted
in-process and compared with their uninterrupted runs, and the uninterrupted continuous
reference with scipy's solve_ivp over the whole span (the step-by-step integration must
give its numbers bit for bit).
"""

from __future__ import annotations

import io
import os
import queue
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from cosim import cli
from cosim.master import recording
from cosim.master.interrupt import INTERRUPTED
from cosim.master.loop import Master
from cosim.studies import monolithic
from cosim.studies.scenarios import start_values
from fmu_src import model

# From the signal to the exit: the step under way (milliseconds), the metrics, the CSV,
# the figure (matplotlib's import and drawing: 1-3 s here) and the table, on a shared
# 2-core machine whose load varies 3x; measured 1.1-1.9 s at a load of 4.8.
EXIT_BOUND = 10.0  # s
QUIT_BOUND = 5.0  # s, a second Ctrl-C: os._exit, nothing more is done
NOTICE = "cosim: interrupted (Ctrl-C): stopping at the next step"
AGAIN = "cosim: interrupted again (Ctrl-C): quit at once"


class Child:
    """`python -m cosim.cli COMMAND ARGS` (run by default) with its stdout and stderr read
    line by line."""

    def __init__(self, args: list[str], cwd: Path, command: str = "run") -> None:
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "cosim.cli", command, *args], cwd=cwd, text=True,
            stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
            env=dict(os.environ, PYTHONUNBUFFERED="1"))
        self.lines: queue.Queue[tuple[str, str]] = queue.Queue()
        self.text = {"out": [], "err": []}
        self.readers = [threading.Thread(target=self._read, args=(name, stream), daemon=True)
                        for name, stream in (("out", self.proc.stdout), ("err", self.proc.stderr))]
        for r in self.readers:
            r.start()
        self.signalled: float | None = None

    def _read(self, name: str, stream) -> None:
        for line in stream:
            self.text[name].append(line)
            self.lines.put((name, line))
        self.lines.put((name, ""))

    def wait_for(self, pattern: str, stream: str = "out", timeout: float = 180) -> str:
        """The first line of `stream` from now on that matches `pattern` (regex)."""
        deadline = time.monotonic() + timeout
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                self.proc.kill()
                pytest.fail(f"no line matching {pattern!r} on {stream} in {timeout} s: "
                            f"{''.join(self.text['out'])}{''.join(self.text['err'])}")
            try:
                name, line = self.lines.get(timeout=left)
            except queue.Empty:
                continue
            if name == stream and re.search(pattern, line):
                return line
            if line == "" and name == stream:  # the stream closed: the run ended
                pytest.fail(f"the run ended before {pattern!r}: {''.join(self.text['out'])}"
                            f"{''.join(self.text['err'])}")

    def interrupt(self) -> None:
        self.signalled = time.monotonic()
        self.proc.send_signal(signal.SIGINT)

    def finish(self, timeout: float = 120) -> tuple[int, str, str, float]:
        """(exit status, stdout, stderr, seconds from the last signal to the exit)."""
        rc = self.proc.wait(timeout=timeout)
        took = time.monotonic() - (self.signalled or time.monotonic())
        for r in self.readers:
            r.join(timeout=10)
        return rc, "".join(self.text["out"]), "".join(self.text["err"]), took


def _fmu_args(fmus, tmp_path: Path) -> list[str]:
    """The session's FMUs, a fresh reference cache (so the references are computed)."""
    return ["--plant", str(fmus["plant"]), "--controller", str(fmus["controller"]),
            "--build-dir", str(tmp_path / "build"), "--out", str(tmp_path / "out")]


def _table(stdout: str) -> dict[str, str]:
    """run name -> status, from the table."""
    lines = stdout.splitlines()
    start = next(i for i, ln in enumerate(lines) if ln.startswith("run ") and "status" in ln)
    rows = {}
    for ln in lines[start + 2:]:
        m = re.match(r"^(\S.*?)\s{2,}(ok|failed|interrupted)\b", ln)
        if m:
            rows[m.group(1)] = m.group(2)
    return rows


def _check_words(rc: int, stderr: str, took: float, bound: float) -> None:
    assert rc == 130, stderr
    assert "Traceback" not in stderr and "KeyboardInterrupt" not in stderr, stderr
    notices = [ln for ln in stderr.splitlines() if "Ctrl-C" in ln]
    assert notices and notices[0].startswith(NOTICE), stderr
    assert took < bound, f"{took:.1f} s from the signal to the exit"


def _csv_rows(path: Path) -> int:
    lines = path.read_text().splitlines()
    assert lines[0].startswith('"time [s]"')
    return len(lines) - 1


# --- the phases, in a child process ----------------------------------------------------------

@pytest.mark.slow  # a child cosim run, interrupted after its first progress line (5 s)
def test_ctrl_c_in_the_cosimulation_keeps_rows_table_and_figure(fmus, tmp_path):
    child = Child(["--scenario", "step", "--stop-time", "2000", *_fmu_args(fmus, tmp_path)],
                  tmp_path)
    line = child.wait_for(r"^  t = .* s of 2000 s")
    child.interrupt()
    rc, stdout, stderr, took = child.finish()
    _check_words(rc, stderr, took, EXIT_BOUND)
    assert len([ln for ln in stderr.splitlines() if "Ctrl-C" in ln]) == 1, stderr
    table = _table(stdout)
    assert table == {"step: cosim gauss-seidel 0.01s, law 2": "interrupted"}  # no reference
    out = tmp_path / "out"
    rows = np.load(out / "step_law2.npy")
    reached = float(line.split()[2])
    assert reached / 0.01 < len(rows) < 200_001  # past the progress line, short of the end
    assert _csv_rows(out / "step_law2.csv") == len(rows)
    assert (out / "step_law2.png").stat().st_size > 10_000
    assert "interrupted: step: cosim gauss-seidel 0.01s, law 2: interrupted at t = " in stdout


@pytest.mark.slow  # a child cosim run, interrupted at the ZOH reference's first progress line
def test_ctrl_c_in_the_zoh_reference_keeps_its_rows_and_never_caches_them(fmus, tmp_path):
    # 300 s: the ZOH reference takes some 0.07 s per simulated second on a quiet machine,
    # about 20 s in all, so its first progress line (after 5 s of wall time) comes well
    # before its end on any machine this runs on (60 s had ended in 4.4 s, unannounced)
    child = Child(["--scenario", "step", "--stop-time", "300", *_fmu_args(fmus, tmp_path)],
                  tmp_path)
    child.wait_for(r"^step reference: monolithic ZOH 0.01s, law 2")
    line = child.wait_for(r"^  t = .* s of 300 s")  # the reference's own progress line
    child.interrupt()
    rc, stdout, stderr, took = child.finish()
    _check_words(rc, stderr, took, EXIT_BOUND)
    assert _table(stdout) == {"step: cosim gauss-seidel 0.01s, law 2": "ok",
                              "step: monolithic ZOH 0.01s, law 2": "interrupted"}
    out = tmp_path / "out"
    assert len(np.load(out / "step_law2.npy")) == 30001  # the co-simulation ran whole
    reached = float(line.split()[2])
    assert reached / 0.01 < _csv_rows(out / "step_monolithic_ZOH_0p01s_law2.csv") < 30001
    assert not (out / "step_monolithic_continuous_law1.csv").exists()
    assert (out / "step_law2.png").stat().st_size > 10_000
    assert not list((tmp_path / "build" / "reference-cache").glob("*.npz"))


@pytest.mark.slow  # a child cosim run to its continuous reference (the ZOH first: ~1.5 s)
def test_ctrl_c_in_the_continuous_reference_keeps_the_rest(fmus, tmp_path):
    # 20 s: the continuous reference takes about 0.5 s on a quiet machine, ten times the
    # moment between its first line and the signal
    child = Child(["--scenario", "step", "--stop-time", "20", *_fmu_args(fmus, tmp_path)],
                  tmp_path)
    child.wait_for(r"^step reference: monolithic continuous, law 1")
    child.interrupt()  # in the Radau integration: it stops after the step under way
    rc, stdout, stderr, took = child.finish()
    _check_words(rc, stderr, took, EXIT_BOUND)
    assert _table(stdout) == {"step: cosim gauss-seidel 0.01s, law 2": "ok",
                              "step: monolithic ZOH 0.01s, law 2": "ok",
                              "step: monolithic continuous, law 1": "interrupted"}
    out = tmp_path / "out"
    assert _csv_rows(out / "step_monolithic_ZOH_0p01s_law2.csv") == 2001
    assert 1 <= _csv_rows(out / "step_monolithic_continuous_law1.csv") < 2001
    assert (out / "step_law2.png").stat().st_size > 10_000
    cache = sorted(p.name for p in (tmp_path / "build" / "reference-cache").glob("*.npz"))
    assert len(cache) == 1 and cache[0].startswith("sampled_")  # the whole ZOH only


@pytest.mark.slow  # a child cosim run, two signals
def test_a_second_ctrl_c_quits_at_once_without_a_traceback(fmus, tmp_path):
    child = Child(["--scenario", "all", "--stop-time", "2000", *_fmu_args(fmus, tmp_path)],
                  tmp_path)
    child.wait_for(r"^  t = .* s of 2000 s")
    child.interrupt()
    child.wait_for(re.escape(NOTICE), "err")  # the first is being honoured: rows closed, figure next
    child.interrupt()
    rc, stdout, stderr, took = child.finish()
    assert rc == 130 and "Traceback" not in stderr, stderr
    assert [ln for ln in stderr.splitlines() if "Ctrl-C" in ln][1].startswith(AGAIN), stderr
    assert took < QUIT_BOUND, f"{took:.1f} s from the second signal to the exit"
    assert "status" not in stdout  # out before the table
    rows = np.load(tmp_path / "out" / "step_law2.npy")  # what was written stays, whole
    assert len(rows) > 100 and np.all(np.diff(rows["time"]) > 0)
    assert not (tmp_path / "out" / "cubic_law2.csv").exists()


def _has_loaded_an_fmu(pid: int, timeout: float = 120) -> None:
    """Wait until the process has an FMU's binary mapped (binaries/linux64/*.so): it is
    inside the command, past the argument checks."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        maps = Path(f"/proc/{pid}/maps").read_text()
        if "binaries/linux64/" in maps:
            return
        time.sleep(0.05)
    pytest.fail(f"no FMU binary loaded by process {pid} in {timeout} s")


@pytest.mark.slow  # a child cosim bench, stopped once it has loaded an FMU
@pytest.mark.skipif(not Path("/proc/self/maps").exists(), reason="needs /proc to see the FMU load")
def test_ctrl_c_ends_a_command_without_steps_at_once_in_words(fmus, tmp_path):
    """bench (like cross-check, export-ssp, params, build, doctor) has no steps to stop
    between: the first Ctrl-C ends it at once with one line of words and exit 130."""
    child = Child(["--plant", str(fmus["plant"]), "--controller", str(fmus["controller"]),
                   "--native", str(fmus["plant"]), "--native-controller", str(fmus["controller"]),
                   "--repeats", "1000"], tmp_path, command="bench")
    _has_loaded_an_fmu(child.proc.pid)
    child.interrupt()
    rc, stdout, stderr, took = child.finish()
    assert rc == 130, stderr
    assert "Traceback" not in stderr and "KeyboardInterrupt" not in stderr, stderr
    assert stderr.strip().splitlines()[-1] == ("cosim bench: interrupted (Ctrl-C): stopped at "
                                               "once; a file it was writing may be incomplete")
    assert took < QUIT_BOUND, f"{took:.1f} s from the signal to the exit"


# --- the references, in-process ---------------------------------------------------------

def _setup(scenario: str, law: int) -> monolithic.Setup:
    values = start_values(scenario, law, model.ControllerGains().E_max,
                          {"plant": {}, "controller": {"Ts": 0.01}})
    return monolithic.setup_for(values)


def _interrupt_after(calls: int):
    """A progress callback that sets INTERRUPTED at its calls-th call."""
    seen = []

    def progress(t: float, wall: float) -> None:
        seen.append(t)
        if len(seen) == calls:
            INTERRUPTED.set()

    return progress, seen


@pytest.fixture
def every_step(monkeypatch):
    """Progress looked at after every integrator step; INTERRUPTED cleared after."""
    monkeypatch.setattr(monolithic, "PROGRESS_EVERY", 0.0)
    yield
    INTERRUPTED.clear()


def _same_prefix(part: monolithic.Trajectory, whole: monolithic.Trajectory) -> None:
    n = len(part.time)
    for name in ("time", "theta1", "omega1", "tau_a", "theta1_d", "E"):
        assert np.array_equal(getattr(part, name), getattr(whole, name)[:n]), name


def test_the_zoh_reference_stops_at_the_step_after_ctrl_c(every_step):
    setup = _setup("step", model.LAW_SAMPLED)
    whole = monolithic.sampled(setup, 0.01, 0.5)
    progress, seen = _interrupt_after(20)
    part = monolithic.sampled(setup, 0.01, 0.5, progress=progress)
    assert whole.status == "ok" and len(whole.time) == 51
    assert part.status == "interrupted" and len(seen) == 20
    assert len(part.time) == 21  # the row at the point Ctrl-C was seen, no step more
    assert part.message == "interrupted at t = 0.2 s of 0.5 s: the rows up to there are kept"
    _same_prefix(part, whole)  # the rows reached are the uninterrupted run's, bit for bit


def test_the_continuous_reference_stops_after_the_integrator_step_under_way(every_step):
    setup = _setup("cubic", model.LAW_PAPER)
    whole = monolithic.continuous(setup, 0.1)
    progress, seen = _interrupt_after(3)
    part = monolithic.continuous(setup, 0.1, progress=progress)
    assert whole.status == "ok" and len(whole.time) == 11
    assert part.status == "interrupted" and len(seen) == 3
    assert 1 <= len(part.time) < 11
    assert part.time[-1] <= seen[-1]  # only grid points the steps taken reached
    assert part.message.startswith("interrupted at t = ")
    _same_prefix(part, whole)


@pytest.mark.slow  # Radau at rtol 1e-9 twice: 2-5 s for the cubic, 10-20 s for the step
@pytest.mark.parametrize("scenario", ["step", "cubic"])
def test_the_step_by_step_continuous_reference_is_solve_ivp_bit_for_bit(scenario):
    """The numbers of an uninterrupted reference do not change: one solve_ivp call over the
    whole span, as the reference was computed before it could be interrupted."""
    setup = _setup(scenario, model.LAW_PAPER)
    tr = monolithic.continuous(setup, 0.3)
    plant = model.ReducedModel(setup.plant)
    law = model.SampledLaw(model.ReducedModel(setup.controller_plant), setup.gains)
    code = model.code_of(model.Law, "law", setup.law)
    cmodel = model.ReducedModel(setup.controller_plant)
    none = model.Reference(0.0, 0.0, 0.0, 0.0)

    def rhs(t, y):
        ref = model.reference(setup.reference, t, none)
        x = (y[0], y[1], y[2])
        bt = model.backstepping_terms(cmodel, setup.gains, x, ref)
        E = model.demanded_voltage(code, cmodel, setup.gains, law, x, bt, setup.reference, t, ref)
        return plant.rhs(y, model.limit(E, setup.gains.E_max))

    grid = np.array([k * 0.01 for k in range(31)])
    y0 = (0.0, 0.0, plant.equilibrium_torque(0.0))
    sol = solve_ivp(rhs, (0.0, 0.3), y0, method="Radau", t_eval=grid, rtol=1e-9, atol=1e-12)
    assert sol.success and tr.status == "ok"
    assert np.array_equal(tr.time, sol.t)
    for i, name in enumerate(("theta1", "omega1", "tau_a")):
        assert np.array_equal(getattr(tr, name), sol.y[i]), name


def test_an_interrupted_reference_is_never_cached(every_step, tmp_path):
    setup = _setup("step", model.LAW_SAMPLED)
    progress, _ = _interrupt_after(5)
    part = monolithic.cached("sampled", setup, str(tmp_path), progress=progress, step=0.01,
                             stop_time=0.2)
    assert part.status == "interrupted" and len(part.time) == 6
    assert list(tmp_path.iterdir()) == []
    INTERRUPTED.clear()
    whole = monolithic.cached("sampled", setup, str(tmp_path), step=0.01, stop_time=0.2)
    assert whole.status == "ok" and len(whole.time) == 21
    assert len(list(tmp_path.glob("sampled_*.npz"))) == 1
    again = monolithic.cached("sampled", setup, str(tmp_path), step=0.01, stop_time=0.2)
    assert np.array_equal(again.theta1, whole.theta1)


# --- big runs ask first -----------------------------------------------------------------

BIG = ["--scenario", "step", "--stop-time", "1e6", "--no-reference"]


def _refusal_interval(stderr: str) -> int:
    m = re.search(r"--output-interval (\d+) to record one row every \1 steps", stderr)
    assert m, stderr
    return int(m.group(1))


@pytest.mark.slow  # a child cosim run that loads the FMUs and refuses (2-3 s)
def test_a_run_above_1_gb_is_refused_without_a_terminal(fmus, tmp_path):
    child = Child([*BIG, *_fmu_args(fmus, tmp_path)], tmp_path)
    rc, stdout, stderr, _ = child.finish()
    assert rc == 2, stderr
    assert "Traceback" not in stderr
    line = [ln for ln in stderr.splitlines() if ln.startswith("cosim: not started")]
    assert len(line) == 1, stderr
    # 1e8 steps: 100000001 rows; the figures are recording's estimate, in words
    assert "100000001 rows of" in line[0] and "more than the 1.0 GB" in line[0]
    assert re.search(r": \d+\.\d GB in all", line[0]), line[0]
    assert "--yes" in line[0]
    n = _refusal_interval(stderr)
    assert 10 < n < 100, n  # some tens of bytes per row: a few tens of steps per row
    assert not (tmp_path / "out" / "step_law2.csv").exists()
    assert not (tmp_path / "out" / "step_law2.npy").exists()


@pytest.mark.slow  # two child runs, each stopped by Ctrl-C once it writes
def test_yes_or_the_fitting_output_interval_runs_it(fmus, tmp_path):
    refused = Child([*BIG, *_fmu_args(fmus, tmp_path)], tmp_path)
    n = _refusal_interval(refused.finish()[2])
    npy = tmp_path / "out" / "step_law2.npy"
    child = Child([*BIG, "--yes", *_fmu_args(fmus, tmp_path)], tmp_path)
    child.wait_for(r"100000001 rows of \d+ columns will write")  # the size, then the run
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and not (npy.exists() and
                                               recording.npy_layout(npy)[1] > 0):
        time.sleep(0.1)  # polls the file for its first rows
    child.interrupt()
    rc, _, stderr, took = child.finish()
    _check_words(rc, stderr, took, EXIT_BOUND)
    assert len(np.load(npy)) > 0
    child = Child([*BIG, "--output-interval", str(n), *_fmu_args(fmus, tmp_path)], tmp_path)
    line = child.wait_for(r"rows of \d+ columns will write")  # above 100 MB, below 1 GB
    child.interrupt()
    rc, _, stderr, took = child.finish()
    _check_words(rc, stderr, took, EXIT_BOUND)
    assert f"{-(-10**8 // n) + 1} rows" in line


def _small_run(fmus, tmp_path, *extra: str) -> int:
    return cli.main(["run", "--scenario", "step", "--stop-time", "1", "--no-reference",
                     "--plant", str(fmus["plant"]), "--controller", str(fmus["controller"]),
                     "--out", str(tmp_path / "out"), *extra])


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


@pytest.mark.slow  # six small runs in-process (3-4 s)
def test_the_rule_in_process_refuse_ask_yes_and_fit(fmus, tmp_path, monkeypatch, capsys):
    """With the limit lowered to 20 kB (101 rows: about 30 kB): refused without a terminal,
    asked on one (y runs, n refuses), --yes runs, and the interval the words give fits:
    the files it writes are within the limit."""
    monkeypatch.setattr(recording, "REFUSE_BYTES", 20_000)
    monkeypatch.setattr(sys, "stdin", io.StringIO(""))
    assert _small_run(fmus, tmp_path) == 2
    err = capsys.readouterr().err
    assert "not started, nothing written (standard input is not a terminal" in err
    assert not (tmp_path / "out" / "step_law2.csv").exists()
    n = _refusal_interval(err)
    monkeypatch.setattr(sys, "stdin", _Terminal("n\n"))
    assert _small_run(fmus, tmp_path) == 2
    assert "Write it? [y/N]" in capsys.readouterr().err
    monkeypatch.setattr(sys, "stdin", _Terminal("y\n"))
    assert _small_run(fmus, tmp_path) == 0
    monkeypatch.setattr(sys, "stdin", io.StringIO(""))
    assert _small_run(fmus, tmp_path, "--yes") == 0
    out = tmp_path / "out"
    assert len(np.load(out / "step_law2.npy")) == 101
    assert _small_run(fmus, tmp_path, "--output-interval", str(n)) == 0
    size = (out / "step_law2.csv").stat().st_size + (out / "step_law2.npy").stat().st_size
    assert size <= 20_000 and len(np.load(out / "step_law2.npy")) == -(-100 // n) + 1
    if n > 2:  # and one less would not have fitted by the estimate
        assert _small_run(fmus, tmp_path, "--output-interval", str(n - 1)) == 2


def test_fitting_interval_is_the_smallest_that_fits():
    """Against the master's own count of rows and a search over every interval: the interval
    fits the run, and is the smallest that fits the longest run recording these rows (a
    run of n steps at interval k: n known to within k steps from its rows)."""
    def rows(steps: int, k: int) -> int:
        return Master.recorded_rows(SimpleNamespace(n_steps=steps), k)

    for steps, interval, columns in ((10**8, 1, 9), (12345, 3, 4), (999, 7, 2), (50, 1, 30)):
        est = recording.SizeEstimate(rows(steps, interval), columns + 1, 128,
                                     33 * (columns + 1), "")
        longest = (est.rows - 1) * interval
        assert rows(longest, interval) == est.rows
        for limit in (est.total // 2, est.total // 7, est.total // 50, 300):
            n = recording.fitting_interval(est, interval, limit)

            def fits(k: int, n_steps: int, est=est, limit=limit) -> bool:
                return est.fixed_bytes + rows(n_steps, k) * est.row_bytes <= limit

            if n is None:
                assert not fits(longest, longest), (steps, interval, limit)
                continue
            assert fits(n, steps) and fits(n, longest), (steps, interval, limit, n)
            assert n == 1 or not fits(n - 1, longest), (steps, interval, limit, n)
            assert recording.rows_at(est, interval, n) == rows(longest, n)


@pytest.mark.slow  # three small runs in-process with their references (3-6 s)
def test_the_references_csvs_count_too_and_no_reference_is_the_way_out(fmus, tmp_path,
                                                                       monkeypatch, capsys):
    """Limit 20 kB: the 1 s step's co-simulation at --output-interval 10 (11 rows, about
    3 kB) fits, its two references' CSVs (101 rows of 6 columns each: --output-interval does
    not thin them; bound by the estimate, about 2 x 15 kB) do not: refused with words naming
    --no-reference, nothing written; --no-reference runs; --yes runs and writes both
    references, each within the estimate and with the estimate's columns."""
    from cosim.cli import bigrun
    from cosim.master.recording import expected_sizes

    limit = 20_000
    monkeypatch.setattr(recording, "REFUSE_BYTES", limit)
    monkeypatch.setattr(sys, "stdin", io.StringIO(""))
    with_refs = ["run", "--scenario", "step", "--stop-time", "1", "--plant", str(fmus["plant"]),
                 "--controller", str(fmus["controller"]), "--build-dir", str(tmp_path / "b"),
                 "--output-interval", "10"]
    assert cli.main([*with_refs, "--out", str(tmp_path / "a")]) == 2
    err = capsys.readouterr().err
    assert "the monolithic references would write 101 rows each to 2 CSV files" in err, err
    assert "pass --no-reference" in err and not (tmp_path / "a").exists()
    assert _small_run(fmus, tmp_path, "--output-interval", "10") == 0  # --no-reference
    assert cli.main([*with_refs, "--out", str(tmp_path / "c"), "--yes"]) == 0
    refs = sorted((tmp_path / "c").glob("step_monolithic_*.csv"))
    assert len(refs) == 2
    dtype = np.dtype([(name, "f8") for name in bigrun.REFERENCE_COLUMNS])
    bound = expected_sizes(dtype, 101)[1]
    for path in refs:
        header = path.read_text().splitlines()[0]
        assert [c.split(" [")[0].strip('"') for c in header.split(",")] == \
            list(bigrun.REFERENCE_COLUMNS)
        assert path.stat().st_size <= bound
    assert 2 * bound > limit > bound  # the two references together tip it
