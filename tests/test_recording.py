"""The recorder, the metrics on the fly and the plots' decimation, without FMUs.

The recorder is fed as the master feeds it: staging arrays that the FMI calls fill, one
per type, and record(t) at each recorded point.
"""

from __future__ import annotations

import math
import tracemalloc

import numpy as np
import pytest
from fmpy.util import write_csv as fmpy_write_csv

from cosim.master import recording
from cosim.master.recording import Recorder, expected_sizes, read_chunks, write_csv
from cosim.studies.metrics import Accumulator, Tracker, compute
from cosim.studies.plots import decimate, plot_run


def _feed(rec: Recorder, rows: int, check=None):
    """Record `rows` rows of three columns (Real, Integer, Boolean) with known values."""
    staging = {"Real": np.zeros(3), "Integer": np.zeros(2, np.int32),
               "Boolean": np.zeros(1, np.int32)}
    record = rec.open(["Real", "Integer", "Boolean"], staging, [2, 1, 0], rows)
    for k in range(rows):
        staging["Real"][2] = math.sin(k) * 10.0 ** (k % 7 - 3)
        staging["Integer"][1] = k * 7 - 50
        staging["Boolean"][0] = 2 if k % 3 == 0 else 0  # any non-zero fmi2Boolean is true
        record(k * 0.25)
        if check is not None:
            check(k + 1)
    rec.close()


def _expected(rows: int) -> np.ndarray:
    k = np.arange(rows)
    out = np.empty(rows, recording.row_dtype(["a.x", "a.n", "a.b"], ["Real", "Integer", "Boolean"]))
    out["time"] = k * 0.25
    out["a.x"] = [math.sin(i) * 10.0 ** (i % 7 - 3) for i in k]
    out["a.n"] = k * 7 - 50
    out["a.b"] = k % 3 == 0
    return out


def test_rows_are_typed_and_the_npy_file_is_valid_after_every_chunk(tmp_path):
    path = tmp_path / "rows.npy"
    rec = Recorder(["a.x", "a.n", "a.b"], npy=path, chunk_rows=4)
    seen = []

    def check(n):
        if n % 4 == 0:  # a chunk was just written: the file holds exactly the rows so far
            on_disk = np.load(path)
            seen.append(len(on_disk))
            assert on_disk.tobytes() == _expected(n).tobytes()

    _feed(rec, 10, check)
    assert seen == [4, 8]
    assert rec.data.dtype == np.dtype([("time", "<f8"), ("a.x", "<f8"), ("a.n", "<i4"), ("a.b", "?")])
    assert rec.data.tobytes() == _expected(10).tobytes()
    assert np.load(path).tobytes() == _expected(10).tobytes()
    assert rec.column("a.b") == [True, False, False, True, False, False, True, False, False, True]


def test_streamed_rows_equal_rows_in_memory_bit_for_bit(tmp_path):
    kept = Recorder(["a.x", "a.n", "a.b"], tmp_path / "m.csv", tmp_path / "m.npy")
    streamed = Recorder(["a.x", "a.n", "a.b"], tmp_path / "s.csv", tmp_path / "s.npy",
                        memory_bytes=0, chunk_rows=7)
    _feed(kept, 100)
    _feed(streamed, 100)
    assert kept.in_memory and not streamed.in_memory
    assert isinstance(streamed.data, np.memmap) and not isinstance(kept.data, np.memmap)
    assert streamed.data.tobytes() == kept.data.tobytes() == _expected(100).tobytes()
    for ext in ("csv", "npy"):
        assert (tmp_path / f"s.{ext}").read_bytes() == (tmp_path / f"m.{ext}").read_bytes()
    assert b"".join(c.tobytes() for c in streamed.chunks(9)) == kept.data.tobytes()


def test_a_long_run_without_a_path_comes_back_mapped_from_a_file_that_is_gone(tmp_path,
                                                                            monkeypatch):
    monkeypatch.setattr("tempfile.tempdir", str(tmp_path))
    rec = Recorder(["a.x", "a.n", "a.b"], memory_bytes=100, chunk_rows=16)
    _feed(rec, 50)
    assert isinstance(rec.data, np.memmap) and rec.npy is None
    assert list(tmp_path.iterdir()) == []  # unlinked once mapped
    assert rec.data.tobytes() == _expected(50).tobytes()


def test_csv_is_the_text_fmpys_write_csv_writes(tmp_path, monkeypatch):
    """Chunk by chunk, the same bytes as fmpy.util.write_csv of the whole array."""
    rng = np.random.default_rng(3)
    specials = [0.0, -0.0, 0.1, 1e-5, 1e16, 123456789.0, 5e-324, -2.2250738585072014e-308,
                1.7976931348623157e308, math.nan, math.inf, -math.inf, 1 / 3]
    n = 200
    data = np.empty(n, [("time", "f8"), ("p.x", "f8"), ("p.n", "i4"), ("p.b", "?")])
    data["time"] = np.arange(n) * 0.01
    data["p.x"] = rng.standard_normal(n) * 10.0 ** rng.integers(-30, 30, n)
    data["p.x"][:len(specials)] = specials
    data["p.n"] = rng.integers(-2**31, 2**31, n, dtype=np.int64).astype(np.int32)
    data["p.b"] = rng.integers(0, 2, n).astype(bool)
    monkeypatch.setattr(recording, "READ_ROWS", 7)
    ours = write_csv(tmp_path / "ours.csv", data)
    fmpy_write_csv(tmp_path / "fmpy.csv", data)
    assert ours.read_bytes() == (tmp_path / "fmpy.csv").read_bytes()
    # and a recorder's CSV of the same rows is that text too
    rec = Recorder(["a.x", "a.n", "a.b"], tmp_path / "rec.csv", chunk_rows=3)
    _feed(rec, 20)
    fmpy_write_csv(tmp_path / "rec_fmpy.csv", rec.data)
    assert (tmp_path / "rec.csv").read_bytes() == (tmp_path / "rec_fmpy.csv").read_bytes()


def test_expected_sizes_bound_the_files(tmp_path):
    rec = Recorder(["a.x", "a.n", "a.b"], tmp_path / "r.csv", tmp_path / "r.npy", chunk_rows=5)
    _feed(rec, 60)
    npy, csv = expected_sizes(rec.dtype, 60)
    assert npy == (tmp_path / "r.npy").stat().st_size
    assert (tmp_path / "r.csv").stat().st_size <= csv
    # the CSV bound is the longest text of each type: reached by rows of such values
    worst = np.empty(9, rec.dtype)
    worst["time"] = worst["a.x"] = -2.2250738585072014e-308
    worst["a.n"], worst["a.b"] = -2**31, False
    assert write_csv(tmp_path / "worst.csv", worst).stat().st_size == expected_sizes(rec.dtype, 9)[1]


@pytest.mark.slow  # 200 000 rows under tracemalloc
def test_recording_memory_stays_flat_however_many_rows(tmp_path):
    """200 000 rows of 16 columns (25.6 MB): the recorder holds one chunk of 4096 rows
    (0.5 MB) and the staging arrays; traced memory stays under 4 MB."""
    rows, cols = 200_000, 15
    rec = Recorder([f"p.v{i}" for i in range(cols)], npy=tmp_path / "big.npy", memory_bytes=0)
    staging = {"Real": np.zeros(cols + 1)}
    tracemalloc.start()
    try:
        record = rec.open(["Real"] * cols, staging, list(range(1, cols + 1)), rows)
        for k in range(rows):
            staging["Real"][1] = k
            record(k * 0.01)
        rec.close()
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert len(rec.data) == rows and rec.data["p.v0"][-1] == rows - 1
    assert peak < 4 * 2**20, peak


def test_size_warning_names_size_and_paths(tmp_path):
    said = []
    rec = Recorder(["a.x", "a.n", "a.b"], tmp_path / "w.csv", tmp_path / "w.npy",
                   warn_bytes=1000, say=said.append)
    _feed(rec, 100)
    npy, csv = expected_sizes(rec.dtype, 100)
    assert len(said) == 1
    assert "100 rows" in said[0] and str(tmp_path / "w.npy") in said[0] and \
        str(tmp_path / "w.csv") in said[0]
    assert recording._fmt_bytes(npy) in said[0] and recording._fmt_bytes(csv) in said[0]
    quiet = []
    rec = Recorder(["a.x", "a.n", "a.b"], tmp_path / "q.csv", tmp_path / "q.npy",
                   warn_bytes=npy + csv, say=quiet.append)
    _feed(rec, 100)
    assert quiet == []


def test_size_guard_asks_only_above_its_limit_and_a_refusal_writes_nothing(tmp_path):
    """decide() sees the estimate of both files (the sizes expected_sizes gives, and the
    same words as the warning) only above the limit; raising refuses before any file or
    folder is made; a recorder outside the guard is not asked."""
    asked = []

    def refuse(estimate):
        asked.append(estimate)
        raise recording.RecordingRefused("too big")

    probe = Recorder(["a.x", "a.n", "a.b"], None, None)
    _feed(probe, 1)
    npy, csv = expected_sizes(probe.dtype, 100)
    where = tmp_path / "new"
    with recording.size_guard(npy + csv, refuse):
        _feed(Recorder(["a.x", "a.n", "a.b"], where / "ok.csv", where / "ok.npy"), 100)
        assert asked == [] and len(np.load(where / "ok.npy")) == 100  # at the limit: no question
        big = Recorder(["a.x", "a.n", "a.b"], tmp_path / "far" / "b.csv", tmp_path / "far" / "b.npy")
        with pytest.raises(recording.RecordingRefused, match="too big"):
            _feed(big, 101)
    assert not (tmp_path / "far").exists()
    (est,) = asked
    big101 = expected_sizes(probe.dtype, 101)
    assert est.rows == 101 and est.columns == 4 and est.total == sum(big101)
    assert est.text.startswith("101 rows of 4 columns will write ")
    assert recording.fmt_bytes(big101[0]) in est.text and str(tmp_path / "far" / "b.csv") in est.text
    _feed(Recorder(["a.x", "a.n", "a.b"], tmp_path / "after.csv", tmp_path / "after.npy"), 101)
    assert len(asked) == 1  # the guard ended with its block


# --- metrics on the fly --------------------------------------------------------------------

def _compute_by_definition(time, theta, theta_d, voltage, step, band=0.02):
    """The metrics as defined, sample by sample in plain Python (the definition the
    vectorized, chunked code must reproduce exactly on finite data)."""
    err = [abs(a - b) for a, b in zip(theta, theta_d)]
    settling = overshoot = None
    if step is not None and len(time):
        t_step, amp = step
        final = theta_d[-1]
        inside_since = None
        for t, th in zip(time, theta):
            if t < t_step - 1e-12:
                continue
            if abs(th - final) <= band * abs(amp):
                if inside_since is None:
                    inside_since = t
            else:
                inside_since = None
        settling = inside_since - t_step if inside_since is not None else None
        after = [(1.0 if amp >= 0 else -1.0) * (th - final)
                 for t, th in zip(time, theta) if t >= t_step - 1e-12]
        overshoot = math.degrees(max(0.0, max(after))) if after else 0.0
    return (settling, overshoot, math.degrees(max(err)), math.degrees(err[-1]),
            max(abs(v) for v in voltage), time[-1])


def _step_run(seed: int, moving_reference: bool):
    rng = np.random.default_rng(seed)
    t = np.round(np.arange(0, 600) * 0.01, 12)
    amp = 1.0
    theta_d = np.where(t >= 0.5, amp, 0.0)
    if moving_reference:
        theta_d = theta_d + np.where(t >= 4.0, 0.05, 0.0)  # the final value moves late
    theta = np.where(t >= 0.5, amp * (1 - np.exp(-(t - 0.5) * 3.0) * np.cos(9 * (t - 0.5))), 0.0)
    if moving_reference:
        theta = theta + np.where(t >= 4.0, 0.05 * (1 - np.exp(-(t - 4.0) * 5.0)), 0.0)
    theta = theta + rng.normal(0, 0.004, t.size)
    voltage = rng.normal(0, 5, t.size)
    return t, theta, theta_d, voltage, (0.5, amp)


@pytest.mark.parametrize("moving", [False, True])
@pytest.mark.parametrize("chunk", [1, 2, 37, 600])
def test_metrics_in_chunks_equal_the_definition(moving, chunk):
    t, theta, theta_d, voltage, step = _step_run(7, moving)
    want = _compute_by_definition(list(t), list(theta), list(theta_d), list(voltage), step)
    whole = compute(t, theta, theta_d, voltage, step)
    assert whole.settling_time is not None and whole.overshoot_deg > 0  # a real case
    assert (whole.settling_time, whole.overshoot_deg, whole.max_error_deg,
            whole.final_error_deg, whole.peak_voltage, whole.end_time) == want
    rows = np.empty(t.size, [("time", "f8"), ("th", "f8"), ("ref", "f8"), ("v", "f8")])
    rows["time"], rows["th"], rows["ref"], rows["v"] = t, theta, theta_d, voltage
    tracker = Tracker("th", "ref", "v", step)
    pieces = [rows[i:i + chunk] for i in range(0, len(rows), chunk)]
    for piece in pieces:
        tracker(piece)
    assert tracker.acc.final_known is not moving  # a moved reference needs a second pass
    assert tracker.result(lambda: iter(pieces)) == whole


def test_metrics_without_a_step_and_of_no_rows():
    t = np.arange(5) * 0.1
    m = compute(t, t * 2, t, -t * 3)
    assert m.settling_time is None and m.overshoot_deg is None
    assert m.max_error_deg == math.degrees(0.4) and m.peak_voltage == 1.2000000000000002
    empty = Accumulator((0.0, 1.0)).result()
    assert empty.settling_time is None and math.isnan(empty.max_error_deg)


# --- decimation for the plots ----------------------------------------------------------------

def _signal(n: int) -> np.ndarray:
    rng = np.random.default_rng(n)
    data = np.empty(n, [("time", "f8"), ("plant.theta1", "f8"), ("plant.E", "f8")])
    data["time"] = np.arange(n) * 0.01
    data["plant.theta1"] = np.cumsum(rng.normal(size=n))
    data["plant.E"] = rng.normal(size=n)
    data["plant.E"][n // 3] = 50.0  # one spike a figure must show
    return data


def test_decimation_keeps_every_row_of_a_short_run():
    data = _signal(1000)
    out = decimate([data[:300], data[300:]], len(data), ["plant.E"], max_points=4000)
    assert np.array_equal(out["plant.E"][0], data["time"])
    assert np.array_equal(out["plant.E"][1], data["plant.E"])


def test_decimation_bounds_the_points_and_keeps_extremes_in_time_order():
    data = _signal(100_003)
    whole = decimate([data], len(data), ["plant.theta1", "plant.E"], max_points=2000)
    pieces = decimate([data[i:i + 977] for i in range(0, len(data), 977)], len(data),
                      ["plant.theta1", "plant.E"], max_points=2000)
    for name in ("plant.theta1", "plant.E"):
        t, y = whole[name]
        assert len(t) <= 2000 and np.all(np.diff(t) >= 0)
        assert y.max() == data[name].max() and y.min() == data[name].min()
        assert np.array_equal(pieces[name][0], t) and np.array_equal(pieces[name][1], y)
    assert 50.0 in whole["plant.E"][1]


@pytest.mark.slow  # matplotlib figure
def test_plot_from_the_file_reads_it_in_chunks(tmp_path, monkeypatch):
    data = _signal(30_000)
    path = tmp_path / "run.npy"
    np.save(path, data)
    reads = []
    original = recording.read_chunks

    def counting(p, rows=recording.READ_ROWS):
        for chunk in original(p, rows):
            reads.append(len(chunk))
            yield chunk

    monkeypatch.setattr("cosim.studies.plots.read_chunks", counting)
    monkeypatch.setattr("cosim.studies.plots.READ_ROWS", 5000)
    png = plot_run(path, "t", tmp_path / "run.png", max_points=1000)
    assert png.stat().st_size > 10_000
    assert sum(reads) == 30_000 and max(reads) <= 5000
    assert b"".join(c.tobytes() for c in read_chunks(path, 4096)) == data.tobytes()


def test_a_partial_buffer_goes_to_disk_when_the_last_write_is_old(tmp_path, monkeypatch):
    """A slow run does not keep its rows in memory until the buffer fills: every 256 rows
    the buffer is written if the last write is older than FLUSH_SECONDS."""
    path = tmp_path / "slow.npy"
    monkeypatch.setattr(recording, "FLUSH_SECONDS", 0.0)
    rec = Recorder(["a.x", "a.n", "a.b"], npy=path, chunk_rows=100_000)
    on_disk = {}

    def check(n):
        if n in (255, 256, 700):
            on_disk[n] = len(np.load(path))

    _feed(rec, 1000, check)
    assert on_disk == {255: 0, 256: 256, 700: 512}
    assert rec.data.tobytes() == _expected(1000).tobytes()
