"""The compiled stepping loop's runner (cosim.master.compiled.ChunkRunner) lasts one run:
the master does not keep it, nor so the recorder and the row buffer it holds, once the
run has ended."""

from __future__ import annotations

import gc
import weakref

import pytest

from cosim.master.connections import CONTROLLER, PLANT
from cosim.master.loop import Master
from cosim.master.recording import Recorder
from cosim.master.slaves import loaded
from cosim.studies.wiring import loop_connections

RECORD = {PLANT: ["theta1"], CONTROLLER: ["E"]}


@pytest.mark.parametrize("diverging", [False, True], ids=["ok", "failed"])
def test_the_master_lets_the_runs_recorder_go(fmu_named, tmp_path, diverging):
    """After run (finished or failed), the recorder is freed with the result while the
    master and its slaves live on (before: Master._runner kept it)."""
    paths = {PLANT: fmu_named("FingerPlant"), CONTROLLER: fmu_named("BacksteppingController")}
    # E_max and lambda this large make the plant discard the step to 0.02 s
    start = {PLANT: {}, CONTROLLER: {"reference": 1, **({"E_max": 1e9, "lambda": 1e8}
                                                       if diverging else {})}}
    with loaded(paths, echo=None) as slaves:
        master = Master(slaves, loop_connections({}), 0.01, 0.0, 0.2, loop="compiled")
        recorder = Recorder(["plant.theta1", "controller.E"], tmp_path / "r.csv",
                            tmp_path / "r.npy")
        result = master.run(RECORD, recorder, start)
        assert result.loop == "compiled"
        assert result.status == ("failed" if diverging else "ok"), result.message
        gone = weakref.ref(recorder)
        del recorder, result
        gc.collect()
        assert gone() is None
