"""What a run derives from its slaves alone (variable infos, feedthrough, evaluation order,
call plans: the master's layout) is made once per loaded slaves and reused by the next run
on the same slave objects: the rows of runs on reused layouts must equal, bit for bit, the
rows of a run on freshly loaded FMUs, which derives everything again; a slave closed and
loaded again is another object and gets a layout of its own; errors are raised every time.
"""

from __future__ import annotations

import numpy as np
import pytest

from cosim.master.connections import CONTROLLER, PLANT, Connection
from cosim.master.loop import Master
from cosim.master.recording import Recorder
from cosim.master.slaves import loaded
from cosim.studies.wiring import loop_connections

RECORD = {PLANT: ["theta1", "E", "theta1_limit"], CONTROLLER: ["E", "s", "theta1"]}
COLUMNS = [f"{n}.{v}" for n, vs in RECORD.items() for v in vs]
START = {PLANT: {}, CONTROLLER: {"reference": 1}}
STOP = 0.5  # s: 50 steps of 0.01 s, enough for the loop to move


def _rows(slaves, loop: str, scheme: str = "gauss-seidel") -> tuple[Master, bytes]:
    master = Master(slaves, loop_connections({}), 0.01, 0.0, STOP, scheme, loop=loop)
    result = master.run(RECORD, Recorder(COLUMNS), START)
    assert result.status == "ok", result.message
    data = result.recorder.data
    assert data["plant.theta1"][-1] > data["plant.theta1"][1]  # it moved: not constants
    return master, data.tobytes()


@pytest.mark.parametrize("loop", ["python", "compiled"])
def test_reused_layout_gives_a_fresh_load_s_rows_bit_for_bit(native, native_controller, loop):
    paths = {PLANT: native, CONTROLLER: native_controller}
    with loaded(paths, echo=None) as slaves:
        fresh_master, fresh = _rows(slaves, loop)
    with loaded(paths, echo=None) as slaves:
        first, rows1 = _rows(slaves, loop)
        for s in slaves.values():
            s.reset(None)
        second, rows2 = _rows(slaves, loop)
    assert second._layout is first._layout  # reused: the same slave objects
    assert first._layout is not fresh_master._layout  # another load: made again
    # the reused layout holds what a fresh derivation gives (VarInfo compares by value)
    assert first._layout.variables == fresh_master._layout.variables
    assert first._layout.order == fresh_master._layout.order
    assert rows1 == fresh and rows2 == fresh  # bit for bit


def test_layout_per_scheme_and_connections_cleared_at_close(native, native_controller):
    paths = {PLANT: native, CONTROLLER: native_controller}
    with loaded(paths, echo=None) as slaves:
        gs = Master(slaves, loop_connections({}), 0.01, 0.0, STOP)
        jacobi = Master(slaves, loop_connections({}), 0.01, 0.0, STOP, "jacobi")
        again = Master(slaves, loop_connections({}), 0.01, 0.0, STOP)
        fewer = Master(slaves, loop_connections({})[:1], 0.01, 0.0, STOP)
        assert again._layout is gs._layout
        assert jacobi._layout is not gs._layout and fewer._layout is not gs._layout
        assert again.plan(RECORD) is gs.plan(RECORD)  # one plan per record
        assert jacobi.plan(RECORD) != gs.plan(RECORD)  # Jacobi: every get before any set
        assert again.order == gs.order and again.order is not gs.order  # the run's own list
        memo = slaves[PLANT].memo
        assert memo["layouts"]
    assert memo == {}  # closed: nothing kept


def test_unknown_connected_variable_refused_every_time(native, native_controller):
    paths = {PLANT: native, CONTROLLER: native_controller}
    bad = [*loop_connections({}), Connection(PLANT, "no_such_output", CONTROLLER, "E")]
    with loaded(paths, echo=None) as slaves:
        for _ in range(2):  # a refused layout is not kept
            with pytest.raises(KeyError, match="no_such_output"):
                Master(slaves, bad, 0.01, 0.0, STOP)
        assert not slaves[PLANT].memo.get("layouts")


def test_rows_equal_across_many_reused_runs(native, native_controller):
    """Ten runs on the same slaves (reset between them), the compiled loop: every run's
    rows the first's, bit for bit (nothing a run leaves in what is reused leaks into the
    next)."""
    paths = {PLANT: native, CONTROLLER: native_controller}
    with loaded(paths, echo=None) as slaves:
        _, first = _rows(slaves, "compiled")
        for _ in range(9):
            for s in slaves.values():
                s.reset(None)
            _, rows = _rows(slaves, "compiled")
            assert rows == first
    assert np.frombuffer(first, dtype=np.uint8).any()
