"""Every script in examples/ runs (`python examples/NAME.py ...`, in a folder of its own)
and prints the numbers cosim gives for the same run, to the tolerance its way of running
allows (each test says why)."""

from __future__ import annotations

import math
import re
import subprocess
import sys
from pathlib import Path

import pytest

from cosim import cli
from cosim.studies.scenarios import run_scenario, start_values
from cosim.studies.ssp import export_ssp

EXAMPLES = Path(__file__).parents[1] / "examples"
POINT = re.compile(r"^t = (\S+) s: theta1 = (\S+) rad", re.MULTILINE)
EVERY_SECOND = 100  # communication points of 0.01 s


def _example(name: str, *args: object, cwd: Path) -> str:
    r = subprocess.run([sys.executable, str(EXAMPLES / name), *map(str, args)], cwd=cwd,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, f"{name}: exit {r.returncode}\n{r.stdout[-2000:]}\n{r.stderr[-2000:]}"
    return r.stdout


def _points(out: str) -> dict[float, float]:
    """{t: theta1} of the lines 't = T s: theta1 = X rad' an example prints."""
    points = {float(t): float(x) for t, x in POINT.findall(out)}
    assert points, out
    return points


def _cosim(plant: Path, controller: Path, scenario: str = "step", **kw) -> dict[float, float]:
    """cosim's theta1 at every whole second of the scenario (10 s at 0.01 s)."""
    run = run_scenario(plant, controller, scenario, 2, echo=None, **kw)
    assert run.result.status == "ok"
    theta1 = run.result.recorder.column("plant.theta1")
    return {k / EVERY_SECOND: theta1[k] for k in range(0, len(theta1), EVERY_SECOND)}


def test_the_examples_are_short_and_say_how_to_run_them():
    for path in sorted(EXAMPLES.glob("*.py")):
        text = path.read_text()
        assert len(text.splitlines()) < 60, path.name
        assert f"python examples/{path.name}" in text, path.name


@pytest.mark.slow  # 1000 steps in a plain fmpy loop, and cosim's run
def test_fmpy_loop_is_cosim_bit_for_bit(fmus, tmp_path):
    """The same FMU calls with the same values, in an order that gives the controller the
    plant's outputs at t before E is read: the same numbers exactly (tolerance 0)."""
    out = _example("fmpy_loop.py", fmus["plant"], fmus["controller"], cwd=tmp_path)
    assert "import cosim" not in (EXAMPLES / "fmpy_loop.py").read_text()
    assert _points(out) == _cosim(fmus["plant"], fmus["controller"])


@pytest.mark.slow  # the FMI 3.0 pythonfmu3 pair, 1000 steps twice
def test_fmpy_loop_fmi3_is_cosim_bit_for_bit(fmus3, tmp_path):
    plant, controller = fmus3["FingerPlant3"], fmus3["BacksteppingController3"]
    out = _example("fmpy_loop_fmi3.py", plant, controller, cwd=tmp_path)
    assert "import cosim" not in (EXAMPLES / "fmpy_loop_fmi3.py").read_text()
    assert _points(out) == _cosim(plant, controller)


@pytest.mark.slow  # cosim's run, then the plant alone in fmpy's simulate_fmu
def test_simulate_plant_with_cosims_voltage_moves_as_in_the_loop(natives, tmp_path):
    """The plant driven by the voltage of cosim's run: theta1 within 1e-12 rad of that run
    (measured: 4e-15 rad; fmpy adds up its time, so it reads E off the samples by a few
    1e-16 s, linearly interpolated). The native plant: fmpy frees a pythonfmu plant's
    library with its embedded Python still set up, which glibc now and then aborts at exit
    (docs/hosts.md)."""
    plant, controller = natives["FingerPlantNative"], natives["BacksteppingControllerNative"]
    run = run_scenario(plant, controller, "step", 2, out_dir=tmp_path / "run", echo=None)
    out = _example("simulate_plant.py", run.csv, plant, cwd=tmp_path)
    theirs = _cosim(plant, controller)
    ours = _points(out)
    assert sorted(ours) == sorted(theirs)
    assert all(math.isclose(ours[t], theirs[t], rel_tol=0, abs_tol=1e-12) for t in theirs), out


@pytest.mark.slow  # OMSimulator
def test_omsimulator_loop_is_cosims_gauss_seidel_run(natives, tmp_path):
    """OMSimulator orders the calls by the declared dependencies as cosim's default scheme
    does; it adds up its time step by step, so the reference is taken up to 1.7e-13 s off:
    theta1 within 1e-12 rad (docs/hosts.md measured 1.4e-14 rad)."""
    pytest.importorskip("OMSimulator", reason="OMSimulator's wheel (FMU_HOSTS) is not installed")
    plant, controller = natives["FingerPlantNative"], natives["BacksteppingControllerNative"]
    ours = _points(_example("omsimulator_loop.py", plant, controller, cwd=tmp_path))
    theirs = _cosim(plant, controller)
    assert sorted(ours) == sorted(theirs)
    assert all(math.isclose(ours[t], theirs[t], rel_tol=0, abs_tol=1e-12) for t in theirs)


@pytest.mark.slow  # export, fmpy's simulate_ssp and cosim's Jacobi run
def test_ssp_fmpy_runs_the_packages_cubic(natives, tmp_path):
    """fmpy's simulate_ssp with the package's bindings runs the cubic (not the FMUs' default
    step), Jacobi-ordered from connectors at 0: theta1 within 1e-8 rad of cosim's Jacobi
    run from 5 s on, when that start has died out (docs/hosts.md: 1e-9 rad); the step
    scenario would be 0.99 rad away."""
    plant, controller = natives["FingerPlantNative"], natives["BacksteppingControllerNative"]
    ssp = export_ssp(plant, controller, tmp_path / "FingerLoop.ssp", start_values("cubic", 2, None))
    ours = _points(_example("ssp_fmpy.py", ssp, cwd=tmp_path))
    theirs = _cosim(plant, controller, "cubic", scheme="jacobi")
    assert sorted(ours) == [float(t) for t in range(1, 11)]
    late = [t for t in ours if t >= 5]
    assert all(math.isclose(ours[t], theirs[t], rel_tol=0, abs_tol=1e-8) for t in late), ours
    step = _cosim(plant, controller, "step", scheme="jacobi")
    assert abs(ours[1.0] - step[1.0]) > 0.5


@pytest.mark.slow  # three runs in the example, three more through cosim run
def test_sweep_prints_cosim_runs_table_values(fmus, tmp_path, capsys):
    """Each line's settling time, overshoot, max |e| and peak |E| are the text of the
    table of `cosim run --set controller.lambda=VALUE` (the same formats: exact text)."""
    out = _example("sweep.py", fmus["dir"], cwd=tmp_path)
    lines = re.findall(r"^lambda = (\S+): ok, t_settle = (\S+) s, overshoot = (\S+) deg, "
                       r"max\|e\| = (\S+) deg, peak\|E\| = (\S+) V$", out, re.MULTILINE)
    assert [lam for lam, *_ in lines] == ["2", "5", "10"], out
    for lam, settle, overshoot, max_e, peak in lines:
        assert cli.main(["run", "--scenario", "step", "--no-reference", "--set",
                         f"controller.lambda={lam}", "--plant", str(fmus["plant"]),
                         "--controller", str(fmus["controller"]), "--out", str(tmp_path / lam)]) == 0
        [row] = [r for r in capsys.readouterr().out.splitlines() if r.startswith("step: cosim")]
        cells = row.split()  # name (6 words), status, t_settle, overshoot, max, final, peak
        assert [cells[i] for i in (7, 8, 9, 11)] == [settle, overshoot, max_e, peak], row
