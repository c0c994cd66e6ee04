"""What a control engineer reaches for after the happy path: parameters from the command
line and from Python, Ctrl-C, arguments checked up front, SSP experiments, figures that
explain, CSV headers with units."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time
import zipfile

import numpy as np
import pytest

from cosim import cli
from cosim.api import simulate
from cosim.studies.scenarios import run_scenario


def _run(fmus, tmp_path, *extra: str) -> int:
    return cli.main(["run", "--plant", str(fmus["plant"]), "--controller", str(fmus["controller"]),
                     "--out", str(tmp_path / "out"), *extra])


@pytest.mark.parametrize(("item", "words"), [
    ("plant.m9=1", "the plant FMU (FingerPlant.fmu) has no variable 'm9'"),
    ("controller.law=1.5", "'1.5' is not an integer (Integer)"),
    ("controller.law=3", "controller.law = 3 is above its max 2"),
    ("plant.m1=abc", "'abc' is not a number (Real)"),
    ("plant.m1=0", "plant.m1 = 0.0 must be > 0"),
    ("plant.B=-1", "plant.B = -1.0 is below its min 0.0"),
    ("plant.start_at_equilibrium=maybe", "'maybe' is not a Boolean"),
    ("plant.theta1=0", "plant.theta1 is output, not a parameter or an input"),
    ("motor.L=1", "role 'motor' must be one of plant, controller"),
    ("plant.m1", "expected ROLE.NAME=VALUE"),
])
def test_bad_set_exits_2_naming_role_variable_and_value_before_anything_runs(
        fmus, tmp_path, capsys, item, words):
    assert _run(fmus, tmp_path, "--set", item, "--no-reference") == 2
    err = capsys.readouterr().err
    assert words in err and item.split("=")[0] in err
    assert not (tmp_path / "out").exists()  # nothing ran, nothing was written


@pytest.mark.slow  # cosim run with its references
def test_set_reaches_the_fmus_and_the_reference(fmus, tmp_path, capsys):
    """--set plant.m1 and controller.lambda change the co-simulation exactly as the Python
    API's set does, and the monolithic reference of the same table runs the same values."""
    assert _run(fmus, tmp_path, "--scenario", "cubic", "--set", "controller.lambda=5",
                "--set", "controller.m1=0.06", "--set", "plant.m1=0.06") == 0
    table = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("cubic:")]
    errors = [float(ln.split()[-4]) for ln in table[:2]]  # max|e| of cosim and ZOH reference
    assert errors[0] == pytest.approx(errors[1], rel=1e-3)
    api = simulate("cubic", fmus["plant"], fmus["controller"],
                   set={"controller.lambda": 5.0, "controller.m1": 0.06, "plant.m1": 0.06})
    default = run_scenario(fmus["plant"], fmus["controller"], "cubic", 2, echo=None)
    assert api.status == "ok"
    assert float(f"{api.metrics.max_error_deg:.4g}") == errors[0]  # the table prints 4 digits
    assert api.metrics.max_error_deg != default.metrics.max_error_deg


@pytest.mark.slow  # cosim run with its references
def test_step_size_sets_the_controllers_ts(fmus, tmp_path, capsys):
    assert _run(fmus, tmp_path, "--scenario", "step", "--step-size", "0.02") == 0
    out = capsys.readouterr().out
    assert "differs from Ts" not in out  # no step/Ts warning: Ts = 0.02 too
    lines = [ln for ln in out.splitlines() if ln.startswith("step:")]
    assert "0.02s" in lines[0] and "ZOH 0.02s" in lines[1]
    # --set wins over the rule
    assert _run(fmus, tmp_path, "--scenario", "step", "--step-size", "0.02", "--no-reference",
                "--set", "controller.Ts=0.01") == 0
    assert "differs from Ts" in capsys.readouterr().out


@pytest.mark.slow  # cosim run in a subprocess, interrupted
def test_ctrl_c_stops_the_run_keeps_its_rows_and_exits_130(fmus, tmp_path):
    """SIGINT to a child `cosim run`: exit 130, the rows reached on disk, no FMU failure,
    and the next scenario does not start."""
    out = tmp_path / "out"
    args = [sys.executable, "-m", "cosim.cli", "run", "--no-reference", "--stop-time", "2000",
            "--plant", str(fmus["plant"]), "--controller", str(fmus["controller"]),
            "--out", str(out)]
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=dict(os.environ, PYTHONUNBUFFERED="1"))
    csv = out / "step_law2.csv"
    deadline = time.monotonic() + 60
    while not (csv.exists() and csv.stat().st_size > 100_000) and time.monotonic() < deadline:
        time.sleep(0.2)  # the run is under way, inside the FMUs most of the time
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, stderr
    assert "interrupted" in stderr and "Fatal" not in stdout + stderr
    rows = np.load(out / "step_law2.npy")
    lines = csv.read_text().splitlines()
    assert 100 < len(rows) < 200_001 and len(lines) == len(rows) + 1
    assert np.all(np.diff(rows["time"]) > 0)
    assert not (out / "cubic_law2.csv").exists()


def test_arguments_are_checked_up_front(fmus, tmp_path, capsys):
    ssp = tmp_path / "loop.ssp"
    base = ["--plant", str(fmus["plant"]), "--controller", str(fmus["controller"])]
    assert cli.main(["export-ssp", *base, "--step-size", "-1", "--out", str(ssp)]) == 2
    assert "--step-size = -1.0 must be > 0" in capsys.readouterr().err
    assert cli.main(["export-ssp", *base, "--e-max", "-5", "--out", str(ssp)]) == 2
    assert cli.main(["run", *base, "--e-max", "-5"]) == 2
    assert "--e-max = -5.0 must be > 0" in capsys.readouterr().err
    wall = time.perf_counter()
    assert cli.main(["bench", *base, "--repeats", "0"]) == 2
    assert time.perf_counter() - wall < 10 and "--repeats = 0 must be >= 1" in capsys.readouterr().err
    assert not ssp.exists()


@pytest.mark.slow  # cosim run of an SSP package
def test_run_ssp_uses_the_packages_experiment_and_refuses_options_beside_it(fmus, tmp_path,
                                                                            capsys):
    ssp = tmp_path / "loop.ssp"
    base = ["--plant", str(fmus["plant"]), "--controller", str(fmus["controller"])]
    assert cli.main(["export-ssp", *base, "--scenario", "step", "--stop-time", "5",
                     "--step-size", "0.02", "--out", str(ssp)]) == 0
    assert cli.main(["run", "--ssp", str(ssp), "--out", str(tmp_path / "r")]) == 0
    out = capsys.readouterr().out
    assert "0.02s to 5s" in out and "(251 rows)" in out
    for extra in (["--law", "1"], ["--scenario", "cubic"], ["--plant", str(fmus["plant"])],
                  ["--stop-time", "3"], ["--set", "plant.m1=0.05"]):
        assert cli.main(["run", "--ssp", str(ssp), *extra]) == 2
        assert extra[0] in capsys.readouterr().err


def test_export_ssp_law_1_means_what_run_law_1_means(fmus, tmp_path, capsys):
    ssp = tmp_path / "law1.ssp"
    assert cli.main(["export-ssp", "--plant", str(fmus["plant"]), "--controller",
                     str(fmus["controller"]), "--law", "1", "--out", str(ssp)]) == 0
    assert "no voltage limit" in capsys.readouterr().out
    with zipfile.ZipFile(ssp) as z:
        ssd = z.read("SystemStructure.ssd").decode()
    e_max = ssd.split('name="E_max"')[1].split('value="')[1].split('"')[0]
    assert float(e_max) == 1e9  # as `cosim run --law 1`: the paper's law with no limit


@pytest.mark.slow  # cosim run with its references
def test_figures_explain_the_limit_in_any_format(fmus, tmp_path):
    assert _run(fmus, tmp_path, "--scenario", "step", "--set", "controller.E_max=8",
                "--format", "svg") == 0
    svg = (tmp_path / "out" / "step_law2.svg").read_text()
    assert svg.lstrip().startswith("<?xml")
    for words in ("voltage limited at +-8 V", "E_demand (before the limit)", "+-E_max",
                  "E (held per step)", "monolithic ZOH 0.01s, law 2", "monolithic continuous"):
        assert words in svg, words


@pytest.mark.slow  # cosim run with its references
def test_reference_and_cosim_csvs_share_names_and_units(fmus, tmp_path):
    assert _run(fmus, tmp_path, "--scenario", "step") == 0
    out = tmp_path / "out"
    cosim_head = (out / "step_law2.csv").read_text().splitlines()[0].split(",")
    ref_head = (out / "step_monolithic_ZOH_0p01s_law2.csv").read_text().splitlines()[0].split(",")
    assert ref_head == ['"time [s]"', '"plant.theta1 [rad]"', '"plant.omega1 [rad/s]"',
                        '"plant.tau_a [N.m]"', '"controller.theta1_d [rad]"', '"controller.E [V]"']
    assert set(ref_head) <= set(cosim_head)


@pytest.mark.slow  # 3 DOP853 references
def test_references_are_cached_by_all_they_depend_on(fmus, tmp_path, capsys):
    from cosim.studies import monolithic
    from fmu_src import model

    setup = monolithic.Setup(reference=model.ReferenceSettings(kind=model.REFERENCE_STEP))
    wall = time.perf_counter()
    a = monolithic.cached("sampled", setup, str(tmp_path), step=0.01, stop_time=1.0)
    first = time.perf_counter() - wall
    wall = time.perf_counter()
    b = monolithic.cached("sampled", setup, str(tmp_path), step=0.01, stop_time=1.0)
    second = time.perf_counter() - wall
    assert np.array_equal(a.theta1, b.theta1) and second < first
    other = monolithic.cached("sampled", monolithic.Setup(
        reference=model.ReferenceSettings(kind=model.REFERENCE_STEP, step_amplitude=0.5)),
        str(tmp_path), step=0.01, stop_time=1.0)
    assert not np.array_equal(a.theta1, other.theta1)
    assert len(list(tmp_path.glob("sampled_*.npz"))) == 2


def test_version_and_defaults_in_help(capsys):
    with pytest.raises(SystemExit):
        cli.main(["--version"])
    assert "cosim (fingerfmu) " in capsys.readouterr().out
    with pytest.raises(SystemExit):
        cli.main(["sweep", "--help"])
    assert "(default: 0.2)" in capsys.readouterr().out


def test_progress_is_reported_for_long_runs(fmus, monkeypatch):
    import cosim.master.loop as master

    monkeypatch.setattr(master, "PROGRESS_STEPS", 50)
    monkeypatch.setattr(master, "PROGRESS_EVERY", 0.0)
    seen = []
    run_scenario(fmus["plant"], fmus["controller"], "step", 2, stop_time=2.0, echo=None,
                 progress=lambda t, wall: seen.append(t))
    assert seen == [k * 50 * 0.01 for k in range(1, 4)] or len(seen) >= 3
    assert all(0 < t < 2.0 for t in seen) and math.isclose(seen[0], 0.5)


@pytest.mark.slow  # 2 runs and a PDF figure
def test_python_api_in_a_few_lines(fmus, tmp_path):
    r = simulate("step", fmus["plant"], fmus["controller"], stop_time=2.0)
    assert r.status == "ok" and r.columns[0] == "time" and len(r.data) == 201
    assert r.units["plant.theta1"] == "rad" and r.units["time"] == "s"
    assert r.metrics.settling_time == pytest.approx(1.19, abs=0.01)
    assert r.plot(tmp_path / "f.pdf").read_bytes().startswith(b"%PDF")
    head = r.write_csv(tmp_path / "r.csv").read_text().splitlines()[0]
    assert head.startswith('"time [s]","plant.E [V]"')
    with pytest.raises(ValueError, match="plant.m1 = -1.0 is below its min 0.0"):
        simulate("step", fmus["plant"], fmus["controller"], set={"plant.m1": -1.0})


def test_ctrl_c_handler_does_not_raise_inside_the_loop():
    """The handler only sets the flag (a KeyboardInterrupt inside pythonfmu's code would
    become fmi2Fatal); a second Ctrl-C raises as usual."""
    from cosim.master.interrupt import INTERRUPTED, deferred_sigint

    try:
        with deferred_sigint():
            signal.raise_signal(signal.SIGINT)
            assert INTERRUPTED.is_set()
            with pytest.raises(KeyboardInterrupt):
                signal.raise_signal(signal.SIGINT)
    finally:
        INTERRUPTED.clear()  # the flag is process-wide: later runs in this process go on
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    assert not INTERRUPTED.is_set()  # honoured within the block only: later runs start afresh


@pytest.mark.parametrize(("args", "words"), [
    (["--runs", "0"], "--runs = 0 must be >= 1"),
    (["--runs", "-3"], "--runs = -3 must be >= 1"),
    (["--spread", "1.5"], "--spread = 1.5 must be >= 0 and < 1"),
    (["--workers", "0"], "--workers = 0 must be >= 1"),
    (["--runs-per-task", "0"], "--runs-per-task = '0' must be 'auto' or an integer >= 1"),
    (["--runs-per-task", "many"], "--runs-per-task = 'many' must be 'auto' or an integer >= 1"),
    (["--study", "gains", "--lambdas", "2,x"], "--lambdas '2,x': expected comma-separated"),
    (["--study", "gains", "--k1s", "inf"], "--k1s 'inf': every value must be a finite number"),
    (["--study", "gains", "--k1s", ""], "--k1s '': every value must be a finite number"),
])
def test_sweep_arguments_are_checked_before_any_run(fmus, tmp_path, capsys, args, words):
    out = tmp_path / "sweep"
    assert cli.main(["sweep", *args, "--plant", str(fmus["plant"]), "--controller",
                     str(fmus["controller"]), "--out", str(out)]) == 2
    assert words in capsys.readouterr().err and not out.exists()


@pytest.mark.slow  # sweep runs and figures
def test_sweep_figures_are_drawn_against_what_was_varied(tmp_path):
    """mismatch: one panel per perturbed parameter (no empty one); gains: max error
    against lambda, and a settling panel only when some run settles."""
    import matplotlib.pyplot as plt

    from cosim.studies import sweep

    drawn = []
    real = plt.Figure.savefig
    specs = sweep.mismatch_specs(5, 0.2, seed=2)
    rows = [{"run": s.index, "status": "ok", "max_error_deg": 1.0 + s.index,
             "settling_time_s": None, **dict(s.controller)} for s in specs]
    try:
        plt.Figure.savefig = lambda self, *a, **k: (drawn.append(self), real(self, *a, **k))[1]
        sweep.plot_rows(rows, tmp_path / "m.png", "m", "mismatch")
        grid = sweep.gain_specs([2.0, 3.4], [14.0, 28.0])
        rows = [{"run": s.index, "status": "ok", "max_error_deg": 0.1, "settling_time_s": None,
                 **dict(s.controller)} for s in grid]
        sweep.plot_rows(rows, tmp_path / "g.png", "g", "gains")
        rows[0]["settling_time_s"] = 1.2
        sweep.plot_rows(rows, tmp_path / "g2.png", "g", "gains")
    finally:
        plt.Figure.savefig = real
    mismatch, gains, settling = drawn
    assert len(mismatch.axes) == len(sweep.MISMATCH)
    assert all("controller's model off by" in ax.get_xlabel() for ax in mismatch.axes)
    assert len(gains.axes) == 1 and gains.axes[0].get_xlabel().startswith("lambda")
    assert len(settling.axes) == 2
