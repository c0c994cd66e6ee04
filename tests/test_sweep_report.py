"""A sweep's CSV: numbers as typed or as the shortest text that reads back to the same
float, times on the communication grid without the noise of k·h."""

from __future__ import annotations

import csv
import subprocess
import sys
from decimal import Decimal

import numpy as np
import pytest

from cosim.studies.metrics import on_time_grid
from cosim.studies.scenarios import run_scenario
from cosim.studies.sweep import write_rows
from cosim.studies.sweep.report import cell


def test_cells_are_the_shortest_text_that_reads_back():
    assert [cell(v) for v in (0.83, 14.0, 3, None, "ok", np.float64(0.1), np.int64(7),
                              0.1 + 0.2, 1e-7)] == \
        ["0.83", "14.0", "3", "", "ok", "0.1", "7", "0.30000000000000004", "1e-07"]
    for v in (0.1 + 0.2, 2.0 / 3.0, 1e300 / 7):  # a computed value keeps every digit it needs
        assert float(cell(v)) == v


def test_a_time_on_the_grid_is_written_as_its_decimal():
    """k·0.01 for every k of 1000 s at 0.01 s against the decimal k/100 (Decimal, not a
    float operation), and 0.83 itself: the value of the issue, 83·0.01."""
    assert 83 * 0.01 == 0.8300000000000001 and on_time_grid(83 * 0.01) == 0.83
    for k in range(100_001):
        assert on_time_grid(k * 0.01) == float(Decimal(k) / 100), k


def test_write_rows_writes_grid_values_as_typed(tmp_path):
    rows = [{"run": 0, "lambda": float("0.83"), "k1": float("28"), "status": "ok",
             "settling_time_s": on_time_grid(83 * 0.01), "overshoot_deg": 0.0,
             "max_error_deg": 59.99999999999999, "peak_voltage_V": np.float64(14.5),
             "message": ""}]
    write_rows(rows, tmp_path / "s.csv")
    lines = (tmp_path / "s.csv").read_text().splitlines()
    assert lines == ["run,k1,lambda,status,settling_time_s,overshoot_deg,max_error_deg,"
                     "peak_voltage_V,message",
                     "0,28.0,0.83,ok,0.83,0.0,59.99999999999999,14.5,"]


@pytest.mark.slow  # a local Dask cluster
def test_a_step_gains_sweep_writes_its_settling_times_on_the_grid(native, native_controller,
                                                                  tmp_path):
    """lambda = 5, k1 = 28 settles 0.83 s after the step, at the point the master computes
    as 83 · 0.01 = 0.8300000000000001: the metrics and the CSV say 0.83, and the grid
    values as typed."""
    p = subprocess.run([sys.executable, "-m", "cosim.cli", "sweep", "--study", "gains",
                        "--scenario", "step", "--lambdas", "0.83,5", "--k1s", "28",
                        "--workers", "1", "--plant", str(native), "--controller",
                        str(native_controller), "--out", str(tmp_path)],
                       capture_output=True, text=True, timeout=300, stdin=subprocess.DEVNULL)
    assert p.returncode == 0, p.stderr
    with open(tmp_path / "sweep_gains.csv") as f:
        rows = list(csv.DictReader(f))
    assert [(r["lambda"], r["k1"]) for r in rows] == [("0.83", "28.0"), ("5.0", "28.0")]
    single = run_scenario(native, native_controller, "step", 2, echo=None,
                          extra_start_values={"controller": {"lambda": 5.0, "k1": 28.0}})
    assert 0.8300000000000001 in single.result.recorder.column("time")  # the point, 83 · 0.01
    assert single.metrics.settling_time == 0.83
    assert rows[1]["settling_time_s"] == "0.83"
