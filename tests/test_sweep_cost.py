"""What a sweep's run costs besides its steps, made cheaper without changing an answer: the
FMUs of a run that stopped at a discarded step kept for the next run (which then gives the
rows of freshly loaded FMUs, bit for bit), the FMI version of an FMU remembered by the
digest of its bytes (a file changed in place is read again), and the sweep's CSV, written
again and again as rows arrive, with each row formatted once (the same bytes as formatting
every row each time).
"""

from __future__ import annotations

import csv
import io
import math
import re
import shutil
import zipfile

import numpy as np
import pytest
from fmpy.fmi1 import FMICallException

from cosim.master.errors import UserError
from cosim.master.slaves import SlaveCache, fmi_version, open_slave
from cosim.studies.scenarios import run_scenario
from cosim.studies.sweep.report import RowLines, write_rows
from cosim.studies.sweep.resume import RowJournal


def _declared_version(path) -> str:
    """The fmiVersion attribute of the FMU's modelDescription.xml, read with zipfile and a
    regular expression (not with the master's reader)."""
    with zipfile.ZipFile(path) as zf:
        text = zf.read("modelDescription.xml").decode("utf-8")
    return re.search(r'fmiVersion="([^"]+)"', text).group(1)


def test_an_fmu_changed_in_place_is_read_again(native, native3, tmp_path):
    """The same path holding an FMI 2.0 FMU, then an FMI 3.0 one, then a file that is no
    FMU, then the FMI 2.0 one again: each time the version of the bytes there now (and a
    Slave3 for the 3.0 one), the broken file refused every time, not only the first."""
    path = tmp_path / "Plant.fmu"
    assert _declared_version(native) == "2.0" and _declared_version(native3) == "3.0"
    shutil.copyfile(native, path)
    assert fmi_version(str(path), "plant") == "2.0"
    assert fmi_version(str(path), "plant") == "2.0"  # the second answer from the digest
    shutil.copyfile(native3, path)  # the same path, other bytes
    assert fmi_version(str(path), "plant") == "3.0"
    slave = open_slave(str(path), "plant", echo=None)
    try:
        assert type(slave).__name__ == "Slave3"
    finally:
        slave.close()
    path.write_bytes(b"not a zip")
    for _ in range(2):
        with pytest.raises(UserError, match="is not an FMU: it is not a zip file"):
            fmi_version(str(path), "plant")
    path.unlink()
    with pytest.raises(UserError, match="does not exist"):
        fmi_version(str(path), "plant")
    shutil.copyfile(native, path)
    assert fmi_version(str(path), "plant") == "2.0"


def _reference_csv(rows: list[dict]) -> bytes:
    """The CSV as write_rows wrote it before its lines were kept: csv.DictWriter over every
    row, each cell as report.cell writes it."""
    from cosim.studies.sweep.report import cell
    from cosim.studies.sweep.specs import FIELDS

    params = sorted({k for r in rows for k in r} - set(FIELDS))
    text = io.StringIO(newline="")
    w = csv.DictWriter(text, fieldnames=["run", *params, *FIELDS[1:]])
    w.writeheader()
    for r in rows:
        w.writerow({k: cell(r.get(k)) for k in w.fieldnames})
    return text.getvalue().encode("utf-8")


def _rows(n: int, params: tuple[str, ...] = ("J", "k1")) -> list[dict]:
    """Rows with every kind of cell: floats of every size, nan and inf, numpy numbers,
    integers, None, texts with commas, quotes and line breaks."""
    rng = np.random.default_rng(3)
    out = []
    for i in range(n):
        row = {"run": i, **{p: float(rng.uniform(0.8, 1.2)) * 10.0 ** (i % 7 - 3) for p in params}}
        row.update(status="ok" if i % 3 else "failed", settling_time_s=None if i % 4 else 0.83,
                   overshoot_deg=np.float64(i / 7), max_error_deg=[math.nan, math.inf, 1e-300][i % 3],
                   peak_voltage_V=np.int64(i) if i % 5 == 0 else 24.0,
                   message='' if i % 3 else f'[DISCARD] plant: "theta1", at t = {i}\nnext, line')
        out.append(row)
    return out


def test_rows_formatted_once_give_the_bytes_of_formatting_each_time(tmp_path):
    """write_rows with kept lines, again and again as rows arrive (in any order), a row
    changed in place, a row replaced by an equal copy and a new parameter column (another
    header): each CSV byte for byte the one csv.DictWriter writes of the same rows."""
    path = tmp_path / "sweep.csv"
    rows = _rows(40)
    lines = RowLines()
    for upto in (1, 7, 40, 40):
        part = sorted(rows[:upto][::-1], key=lambda r: r["run"])
        write_rows(part, path, lines)
        assert path.read_bytes() == _reference_csv(part)
    rows[5]["max_error_deg"] = 2.5  # changed in place after it was written
    rows[6] = dict(rows[6])
    write_rows(rows, path, lines)
    assert path.read_bytes() == _reference_csv(rows)
    assert b"2.5," in path.read_bytes()
    wider = rows + [{**_rows(41, ("J", "k1", "lambda"))[40]}]
    write_rows(wider, path, lines)
    assert path.read_bytes() == _reference_csv(wider)
    write_rows(rows, path)  # without kept lines, as before
    assert path.read_bytes() == _reference_csv(rows)


def test_the_journal_writes_the_csv_of_every_row_so_far(tmp_path):
    """RowJournal (written at every add here: seconds=0) keeps each row's line: after each
    batch, and after the sweep's last rows replace them, the CSV is the reference CSV of
    the rows kept from before and those that arrived."""
    path = tmp_path / "sweep.csv"
    rows = _rows(30)
    journal = RowJournal(path, rows[:4], seconds=0.0)
    for batch in (rows[10:14], rows[4:10], rows[20:30], rows[14:20]):
        journal.add(batch)
        have = sorted(journal.rows.values(), key=lambda r: r["run"])
        assert path.read_bytes() == _reference_csv(have)
    assert path.read_bytes() == _reference_csv(rows)
    last = [dict(r, status="error", message="lost the scheduler") if r["run"] % 9 == 0 else r
            for r in rows]
    journal.replace(last)
    assert path.read_bytes() == _reference_csv(last)


def _profiler_state(dask_worker) -> tuple[bool, bool]:
    """(Dask's profiler configured on, its periodic callback there) on a worker."""
    import dask

    return (dask.config.get("distributed.worker.profile.enabled"),
            "profile" in dask_worker.periodic_callbacks)


@pytest.mark.slow  # starts a local cluster
def test_a_local_clusters_workers_run_without_dasks_profiler():
    """The sweep's local cluster starts its worker processes without Dask's sampling
    profiler (its stack looks every 10 ms serve a dashboard the cluster does not have),
    and leaves this process's Dask configuration as it was."""
    import dask

    from cosim.studies.sweep.run import _close, _connect

    before = dask.config.get("distributed.worker.profile.enabled")
    client, cluster, _ = _connect(None, 1, 10.0)
    try:
        states = client.run(_profiler_state)
    finally:
        _close(client, cluster, 10.0)
    assert list(states.values()) == [(False, False)], states
    assert dask.config.get("distributed.worker.profile.enabled") == before


MISMATCH = {"controller": {"J": 3e-4, "k1": 20.0, "m1": 0.055}}


def _diverging(pair, **kw):
    """The paper's law 1 held over 0.01 s, without a voltage limit: the plant discards the
    step at its joint limit at t = 0.05 s."""
    return run_scenario(pair[0], pair[1], "step", 1, stop_time=0.3, echo=None, e_max=1e9, **kw)


def _mismatched(pair, **kw):
    """A run that ends well, with controller values other than the start values."""
    return run_scenario(pair[0], pair[1], "step", 2, stop_time=0.3, echo=None,
                        extra_start_values=MISMATCH, **kw)


def _outcome(run) -> tuple:
    return (run.result.status, run.result.message, run.result.recorder.data.tobytes(),
            run.metrics)


@pytest.fixture(params=["native", "native3", "pythonfmu"])
def pair(request):
    """(plant, controller): the native FMI 2.0 and FMI 3.0 pairs and the pythonfmu pair."""
    if request.param == "native":
        return request.getfixturevalue("native"), request.getfixturevalue("native_controller")
    if request.param == "native3":
        return request.getfixturevalue("native3"), request.getfixturevalue("native_controller3")
    fmus = request.getfixturevalue("fmus")
    return fmus["plant"], fmus["controller"]


def test_fmus_kept_after_a_discarded_step_give_the_runs_of_fresh_ones(pair):
    """With after_discard, the FMUs of a run that stopped at a discarded step are kept and
    reset for the next run, which gives the rows, status, words and metrics of the same run
    on freshly loaded FMUs, bit for bit, and so does a discard after it; a cache without
    after_discard frees them, as it always has."""
    fresh_failed, fresh_ok = _outcome(_diverging(pair)), _outcome(_mismatched(pair))
    assert fresh_failed[0] == "failed" and "(discard)" in fresh_failed[1], fresh_failed[1]
    assert fresh_ok[0] == "ok"
    plain = SlaveCache()
    try:
        assert _outcome(_diverging(pair, cache=plain)) == fresh_failed
        assert plain._kept == {}
    finally:
        plain.close()
    cache = SlaveCache(after_discard=True)
    try:
        assert _outcome(_diverging(pair, cache=cache)) == fresh_failed
        (kept,) = cache._kept.values()
        assert _outcome(_mismatched(pair, cache=cache)) == fresh_ok
        (again,) = cache._kept.values()
        assert all(again[role] is kept[role] for role in kept)  # the same instances, reset
        assert _outcome(_diverging(pair, cache=cache)) == fresh_failed
        assert _outcome(_mismatched(pair, cache=cache)) == fresh_ok
    finally:
        cache.close()


def test_fmus_failed_with_an_error_are_freed(native, native_controller):
    """A run whose plant refused a start value with an error (fmi2Error: the slave failed)
    frees its FMUs even with after_discard; the next run loads them again and ends well."""
    cache = SlaveCache(after_discard=True)
    try:
        bad = run_scenario(native, native_controller, "step", 2, stop_time=0.3, echo=None,
                           extra_start_values={"plant": {"m1": -1.0}}, cache=cache)
        assert bad.result.status == "failed" and "m1 = -1.0 must be > 0" in bad.result.message
        assert cache._kept == {}
        assert _outcome(_mismatched((native, native_controller), cache=cache)) == \
            _outcome(_mismatched((native, native_controller)))
    finally:
        cache.close()


def test_a_reset_refused_after_a_discard_loads_the_fmus_again(native, native_controller):
    """Kept after a discarded step, FMUs whose reset is refused are freed and the run gets
    freshly loaded ones (the rows of fresh FMUs); kept after a run that ended well, a
    refused reset fails the run, as before."""
    pair = (native, native_controller)
    fresh_ok = _outcome(_mismatched(pair))

    def refuse(echo=None):
        raise FMICallException(function="fmi2Reset", status=3)

    cache = SlaveCache(after_discard=True)
    try:
        _diverging(pair, cache=cache)
        (kept,) = cache._kept.values()
        kept["plant"].reset = refuse
        assert _outcome(_mismatched(pair, cache=cache)) == fresh_ok
        assert not kept["plant"]._alive and not kept["controller"]._alive  # freed
        (now,) = cache._kept.values()
        assert now["plant"] is not kept["plant"]
        now["plant"].reset = refuse  # kept after a run that ended well
        with pytest.raises(FMICallException):
            _mismatched(pair, cache=cache)
        assert cache._kept == {}
    finally:
        cache.close()


def test_an_fmu_replaced_at_the_same_path_is_not_served_by_the_kept_slaves(native, native3,
                                                                          native_controller,
                                                                          tmp_path):
    """A cache that keeps the slaves of a run, then the plant's file replaced by another FMU
    at the same path (FMI 2.0, then 3.0): the next run loads the file there now, and the
    slaves of the file before are freed, not kept for ever."""
    plant = tmp_path / "plant.fmu"
    shutil.copy(native, plant)
    cache = SlaveCache()
    first = run_scenario(plant, native_controller, "cubic", 2, stop_time=0.1, echo=None,
                         cache=cache)
    assert first.result.status == "ok"
    with cache.loaded({"plant": str(plant), "controller": str(native_controller)}, None) as s:
        assert s["plant"].md.fmiVersion == "2.0"
        kept = s["plant"]
        cache.keep(s)
    shutil.copy(native3, plant)  # another file, another size: FMI 3.0
    with cache.loaded({"plant": str(plant), "controller": str(native_controller)}, None) as s:
        assert s["plant"] is not kept and s["plant"].md.fmiVersion == "3.0"
    assert len(cache._kept) == 0  # the FMI 2.0 slaves were freed with their key
    cache.close()
