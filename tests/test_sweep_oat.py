"""The one-at-a-time mismatch study: its runs, its ranking (against the rows themselves
and, for the top parameter, against the closed loop run as one model), its tornado."""

from __future__ import annotations

import csv
import math
import subprocess
import sys

import numpy as np
import pytest

from cosim.studies import monolithic
from cosim.studies.sweep import MISMATCH, oat_effects, oat_specs, plot_rows
from fmu_src import model


def test_oat_runs_vary_one_parameter_at_a_time():
    specs = oat_specs(0.2)
    assert [s.index for s in specs] == list(range(1 + 2 * len(MISMATCH)))
    assert specs[0].controller == ()  # the model right
    plant = model.FingerParameters()
    for k, name in enumerate(MISMATCH):
        low, high = specs[1 + 2 * k], specs[2 + 2 * k]
        for spec, factor in ((low, 0.8), (high, 1.2)):
            ((varied, value),) = spec.controller
            assert varied == name
            # 12 significant digits: 1e-12 relative of the exact product at most
            assert math.isclose(value, getattr(plant, name) * factor, rel_tol=1e-12)
            assert float(f"{value:.12g}") == value  # no digit past the 12th
    assert dict(specs[1].controller) == {"m1": 0.04}  # 0.05 * 0.8, not 0.04000000000000001


def _row(run, name=None, value=None, status="ok", **figures):
    row = {"run": run, "status": status, "settling_time_s": None, "max_error_deg": None}
    if name is not None:
        row[name] = value
    return {**row, **figures}


def test_the_ranking_of_hand_made_rows():
    """m1 moves max |e| by 3 (low) and 1 (high), J by 0.5, L's high run failed (first),
    Kb never settles (infinite: first with L for the settling time), B was not run."""
    p = model.FingerParameters()
    rows = [_row(0, max_error_deg=1.0, settling_time_s=1.0),
            _row(1, "m1", p.m1 * 0.8, max_error_deg=4.0, settling_time_s=1.5),
            _row(2, "m1", p.m1 * 1.2, max_error_deg=2.0, settling_time_s=1.2),
            _row(3, "J", p.J * 0.8, max_error_deg=1.5, settling_time_s=0.9),
            _row(4, "J", p.J * 1.2, max_error_deg=0.5, settling_time_s=1.1),
            _row(5, "L", p.L * 0.8, max_error_deg=1.0, settling_time_s=1.0),
            _row(6, "L", p.L * 1.2, status="failed"),
            _row(7, "Kb", p.Kb * 0.8, max_error_deg=1.2),
            _row(8, "Kb", p.Kb * 1.2, max_error_deg=1.1, settling_time_s=1.0),
            _row(9, "B", p.B * 0.8, status="not run")]
    by_error = oat_effects(rows, "max_error_deg")
    assert [e.name for e in by_error] == ["L", "m1", "J", "Kb"]
    assert [e.size for e in by_error] == [math.inf, 3.0, 0.5, pytest.approx(0.2)]
    assert (by_error[1].low, by_error[1].high, by_error[1].nominal) == (4.0, 2.0, 1.0)
    assert by_error[0].high is None  # failed
    by_settling = oat_effects(rows, "settling_time_s")
    assert [e.name for e in by_settling] == ["L", "Kb", "m1", "J"]  # ties: MISMATCH order
    assert by_settling[1].low == math.inf  # never settles


@pytest.mark.slow  # a local Dask cluster and a monolithic run
def test_an_oat_sweep_ranks_as_its_rows_and_the_monolithic_model_say(native,
                                                                    native_controller,
                                                                    tmp_path):
    p = subprocess.run([sys.executable, "-m", "cosim.cli", "sweep", "--study", "oat",
                        "--workers", "2", "--plant", str(native), "--controller",
                        str(native_controller), "--out", str(tmp_path)],
                       capture_output=True, text=True, timeout=300, stdin=subprocess.DEVNULL)
    assert p.returncode in (0, 1), p.stderr
    assert (tmp_path / "sweep_oat.png").stat().st_size > 20_000
    with open(tmp_path / "sweep_oat.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 27 and rows[0]["status"] == "ok"
    # the ranking written again from the rows: the larger move of max |e| off run 0's
    nominal = float(rows[0]["max_error_deg"])
    moves = {}
    for name in MISMATCH:
        mine = [r for r in rows if r[name] != ""]
        assert len(mine) == 2 and all(r["status"] == "ok" for r in mine)
        moves[name] = max(abs(float(r["max_error_deg"]) - nominal) for r in mine)
    expected = sorted(MISMATCH, key=lambda n: -moves[n])
    effects = oat_effects(rows, "max_error_deg")
    assert [e.name for e in effects] == expected
    top = effects[0]
    assert top.name == "Kt" and top.low > top.high  # the model's torque constant, too low
    # the top parameter's worse run, as one model (the sampled closed loop under scipy):
    # the co-simulation and this reference agree to about 1e-9 rad (docs/performance.md),
    # so 1e-6 relative on max |e| is far outside their difference and far inside any
    # ranking change
    setup = monolithic.Setup(
        controller_plant=model.FingerParameters(Kt=0.02),
        reference=model.ReferenceSettings(kind=model.REFERENCE_CUBIC))
    tr = monolithic.sampled(setup, 0.01, 10.0, rtol=1e-10, atol=1e-12)
    assert tr.status == "ok"
    max_error = math.degrees(float(np.max(np.abs(tr.theta1 - tr.theta1_d))))
    assert max_error == pytest.approx(top.low, rel=1e-6)
    assert max_error == pytest.approx(float(rows[1 + 2 * MISMATCH.index("Kt")]
                                            ["max_error_deg"]), rel=1e-6)


def test_the_tornado_is_written_for_rows_read_back(tmp_path):
    """From the CSV's strings, with a failed run and one never settling: a PNG."""
    p = model.FingerParameters()
    rows = [{"run": "0", "status": "ok", "settling_time_s": "1.19", "overshoot_deg": "0.0"},
            {"run": "1", "m1": repr(p.m1 * 0.8), "status": "failed", "settling_time_s": "",
             "overshoot_deg": ""},
            {"run": "2", "m1": repr(p.m1 * 1.2), "status": "ok", "settling_time_s": "",
             "overshoot_deg": "1.5"}]
    out = plot_rows(rows, tmp_path / "t.png", "oat", "oat", "step", 0.2)
    assert out.stat().st_size > 10_000


@pytest.mark.parametrize(("args", "words"), [
    (["--study", "oat", "--runs", "5"], "--runs: not an option of --study oat"),
    (["--study", "oat", "--k1s", "14"], "--k1s: not an option of --study oat"),
    (["--study", "oat", "--spread", "1"], "--spread = 1.0 must be >= 0 and < 1"),
])
def test_oat_arguments_are_checked_before_any_run(fmus, tmp_path, capsys, args, words):
    from cosim import cli

    out = tmp_path / "sweep"
    assert cli.main(["sweep", *args, "--plant", str(fmus["plant"]), "--controller",
                     str(fmus["controller"]), "--out", str(out)]) == 2
    assert words in capsys.readouterr().err and not out.exists()
