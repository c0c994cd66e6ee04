"""The typed master and streamed recording on the real FMUs, through the API and `cosim run`."""

from __future__ import annotations

import numpy as np
import pytest

from cosim import cli
from cosim.cli import run as cli_run
from cosim.master.connections import CONTROLLER, PLANT, Connection
from cosim.master.loop import Master
from cosim.master.plan import VariableTypeError
from cosim.master.recording import Recorder, _fmt_bytes, expected_sizes
from cosim.master.slaves import loaded
from cosim.studies.scenarios import run_scenario
from cosim.studies.wiring import loop_connections

STEPS = 20


def _paths(fmus):
    return {PLANT: fmus["plant"], CONTROLLER: fmus["controller"]}


def _counting(slaves, counts):
    """Count the calls each reader makes, by slave and kind."""
    for s in slaves.values():
        original = s.reader

        def reader(kind, vrs, values, _original=original, _name=s.name):
            call = _original(kind, vrs, values)

            def counted():
                counts[(_name, kind)] = counts.get((_name, kind), 0) + 1
                call()

            return counted

        s.reader = reader


def test_integer_and_boolean_variables_are_recorded_with_their_own_calls(fmus, tmp_path):
    """`law` and `reference` (Integer) and `start_at_equilibrium` (Boolean) recorded next
    to Real outputs: typed columns with the start values, read by fmi2GetInteger and
    fmi2GetBoolean at the recorded points only, and the Real rows unchanged."""
    record = [(PLANT, "theta1"), (CONTROLLER, "law"), (PLANT, "start_at_equilibrium"),
              (CONTROLLER, "reference"), (CONTROLLER, "E")]
    columns = ["plant.theta1", "controller.law", "plant.start_at_equilibrium",
               "controller.reference", "controller.E"]
    start = {PLANT: {"start_at_equilibrium": False}, CONTROLLER: {"reference": 1, "law": 2}}
    counts: dict = {}
    with loaded(_paths(fmus), echo=None) as slaves:
        master = Master(slaves, loop_connections({}), 0.01, 0.0, STEPS * 0.01)
        _counting(slaves, counts)
        result = master.run(record, Recorder(columns, tmp_path / "typed.csv"), start,
                            output_interval=4)
    assert result.status == "ok", result.message
    data = result.recorder.data
    assert data.dtype["controller.law"] == np.int32
    assert data.dtype["plant.start_at_equilibrium"] == np.bool_
    assert len(data) == STEPS // 4 + 1  # t = 0, 0.04, ..., 0.2
    assert (data["controller.law"] == 2).all() and (data["controller.reference"] == 1).all()
    assert not data["plant.start_at_equilibrium"].any()
    # the Integer and Boolean gets are made at the 6 recorded points, the Real gets of the
    # exchange at all 21 (the initialization exchange was made before the count began)
    assert counts == {(PLANT, "Real"): STEPS + 1, (CONTROLLER, "Real"): STEPS + 1,
                      (CONTROLLER, "Integer"): 6, (PLANT, "Boolean"): 6}
    lines = (tmp_path / "typed.csv").read_text().splitlines()
    assert lines[1].split(",")[2:4] == ["2", "False"]
    with loaded(_paths(fmus), echo=None) as slaves:
        master = Master(slaves, loop_connections({}), 0.01, 0.0, STEPS * 0.01)
        plain = master.run([(PLANT, "theta1"), (CONTROLLER, "E")],
                           Recorder(["plant.theta1", "controller.E"]), start, output_interval=4)
    for name in ("time", "plant.theta1", "controller.E"):
        assert data[name].tobytes() == plain.recorder.data[name].tobytes()


def test_a_type_mismatch_is_rejected_before_the_run_with_the_names(fmus):
    with loaded(_paths(fmus), echo=None) as slaves:
        bad = [*loop_connections({}), Connection(PLANT, "theta1", CONTROLLER, "law")]
        with pytest.raises(VariableTypeError, match=r"plant\.theta1 is Real, controller\.law is Integer"):
            Master(slaves, bad, 0.01, 0.0, 0.1)
        master = Master(slaves, loop_connections({}), 0.01, 0.0, 0.1)
        with pytest.raises(KeyError, match="no variable named 'nope'"):
            master.run({CONTROLLER: ["law", "nope"]}, Recorder(["c.law", "c.nope"]))
        # nothing was called: the FMUs are still instantiated, and a run goes through
        result = master.run({CONTROLLER: ["law"]}, Recorder(["controller.law"]),
                            {CONTROLLER: {"law": 2}})
        assert result.status == "ok", result.message
        assert result.recorder.column("controller.law") == [2] * 11


@pytest.mark.slow  # two runs of 10 s
def test_a_streamed_run_equals_a_run_in_memory_bit_for_bit(fmus, tmp_path):
    kw = dict(stop_time=3.0, echo=None)
    kept = run_scenario(fmus["plant"], fmus["controller"], "step", 2, out_dir=tmp_path / "m", **kw)
    streamed = run_scenario(fmus["plant"], fmus["controller"], "step", 2, out_dir=tmp_path / "s",
                            memory_bytes=0, chunk_rows=7, **kw)
    a, b = kept.result.recorder, streamed.result.recorder
    assert a.in_memory and not b.in_memory and isinstance(b.data, np.memmap)
    assert len(a.data) == 301 and a.data.tobytes() == b.data.tobytes()
    for ext in ("csv", "npy"):
        assert (tmp_path / "m" / f"step_law2.{ext}").read_bytes() == \
            (tmp_path / "s" / f"step_law2.{ext}").read_bytes()
    assert np.load(kept.npy).tobytes() == a.data.tobytes()
    assert kept.metrics == streamed.metrics and kept.metrics.settling_time == 1.19


def _run(fmus, out, *extra):
    return cli.main(["run", "--scenario", "step", "--no-reference", "--plant", str(fmus["plant"]),
                     "--controller", str(fmus["controller"]), "--out", str(out), *extra])


@pytest.mark.slow  # 2 cosim runs
def test_cosim_run_announces_a_large_result_before_the_run(fmus, tmp_path, capsys, monkeypatch):
    assert _run(fmus, tmp_path / "quiet", "--stop-time", "0.5") == 0
    assert "will write" not in capsys.readouterr().out  # 51 rows: under the set size
    monkeypatch.setattr(cli_run, "WARN_BYTES", 5000)
    out = tmp_path / "loud"
    assert _run(fmus, out, "--stop-time", "0.5") == 0
    text = capsys.readouterr().out
    lines = text.splitlines()
    warning = next(i for i, ln in enumerate(lines) if "will write" in ln)
    wrote = next(i for i, ln in enumerate(lines) if ln.startswith("wrote"))
    assert warning < wrote
    npy, csv = out / "step_law2.npy", out / "step_law2.csv"
    dtype = np.load(npy).dtype
    n_npy, n_csv = expected_sizes(dtype, 51)
    assert n_npy == npy.stat().st_size and csv.stat().st_size <= n_csv
    line = lines[warning]
    assert line.startswith("51 rows of 16 columns will write")
    assert f"{_fmt_bytes(n_npy)} to {npy}" in line and f"up to {_fmt_bytes(n_csv)} to {csv}" in line


@pytest.mark.slow  # 3 cosim runs
def test_cosim_run_output_interval_records_every_nth_step(fmus, tmp_path, capsys):
    assert _run(fmus, tmp_path / "all", "--stop-time", "1") == 0
    assert _run(fmus, tmp_path / "every7", "--stop-time", "1", "--output-interval", "7") == 0
    full = np.load(tmp_path / "all" / "step_law2.npy")
    some = np.load(tmp_path / "every7" / "step_law2.npy")
    picked = [*range(0, 101, 7), 100]  # every 7th step from t = 0, and the last
    assert len(full) == 101 and len(some) == len(picked) == 16
    assert some.tobytes() == full[picked].tobytes()
    assert len((tmp_path / "every7" / "step_law2.csv").read_text().splitlines()) == 17
    capsys.readouterr()
    assert _run(fmus, tmp_path / "zero", "--output-interval", "0") == 2
    assert "--output-interval = 0 must be >= 1" in capsys.readouterr().err


@pytest.mark.slow  # 4 cosim runs
def test_cosim_run_record_chooses_the_columns(fmus, tmp_path, capsys):
    assert _run(fmus, tmp_path / "r", "--stop-time", "3",
                "--record", "plant.theta1,plant.E,controller.law,plant.start_at_equilibrium") == 0
    out = capsys.readouterr().out
    data = np.load(tmp_path / "r" / "step_law2.npy")
    assert data.dtype.names == ("time", "plant.theta1", "plant.E", "controller.law",
                                "plant.start_at_equilibrium")
    assert (data["controller.law"] == 2).all() and data["plant.start_at_equilibrium"].all()
    assert " 1.19 " in out  # settling from theta1 against the scenario's reference function
    for bad, message in (("plant.nope", "no variable named 'nope'"),
                         ("theta1", "must be plant.NAME or controller.NAME"),
                         ("plant.E,plant.E", "given more than once")):
        assert _run(fmus, tmp_path / "bad", "--record", bad) == 2
        assert message in capsys.readouterr().err
        assert not (tmp_path / "bad" / "step_law2.csv").exists()  # rejected before the run


@pytest.mark.slow  # the native plant
def test_native_plant_records_its_boolean_parameter(fmus, native):
    """The native plant answers fmi2GetBoolean for `start_at_equilibrium` (fmi2GetReal
    of its value reference was refused: "no Real with valueReference 27")."""
    run = run_scenario(native, fmus["controller"], "step", 2, stop_time=0.5, echo=None,
                       record=["plant.theta1", "plant.E", "plant.start_at_equilibrium",
                               "controller.law"])
    assert run.result.status == "ok", run.result.message
    data = run.result.recorder.data
    assert data["plant.start_at_equilibrium"].all() and (data["controller.law"] == 2).all()
    python = run_scenario(fmus["plant"], fmus["controller"], "step", 2, stop_time=0.5, echo=None,
                          record=["plant.theta1", "plant.E"])
    assert data["plant.theta1"].tobytes() == python.result.recorder.data["plant.theta1"].tobytes()


def test_a_failed_streamed_run_leaves_every_row_in_both_files(fmus, tmp_path):
    run = run_scenario(fmus["plant"], fmus["controller"], "step", 1, out_dir=tmp_path, e_max=1e9,
                       echo=None, memory_bytes=0, chunk_rows=4)
    assert run.result.status == "failed" and "joint limit reached" in run.result.message
    rows = run.result.steps + 1  # every communication point reached, the failing one too
    assert rows % 4 and len(run.result.recorder) == rows  # a partial chunk at the failure
    on_disk = np.load(run.npy)
    assert len(on_disk) == rows and on_disk.tobytes() == run.result.recorder.data.tobytes()
    assert len(run.csv.read_text().splitlines()) == rows + 1
