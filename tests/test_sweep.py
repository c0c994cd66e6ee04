"""The sweep's rows are the single runs' figures, and a failing run is a row."""

from __future__ import annotations

import csv

from cosim.scenarios import run_scenario
from cosim.sweep import RunSpec, mismatch_specs, run_sweep, write_rows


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
