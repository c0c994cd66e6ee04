"""The master's stepping loop against a loop written with fmpy's own FMU2Slave calls.

The master calls the FMI functions on preallocated arrays and takes recorded values from
the exchange's reads where the declared dependencies allow. A second loop, written the
plain way (fmpy's getReal/setReal/doStep, every recorded value read after the exchange),
must give the same rows bit for bit, in both schemes.
"""

from __future__ import annotations

import numpy as np
import pytest

from cosim.master.connections import CONTROLLER, PLANT
from cosim.master.loop import Master
from cosim.master.recording import Recorder
from cosim.master.slaves import loaded
from cosim.studies.wiring import loop_connections

RECORD = {
    PLANT: ["theta1", "E", "tendon_tension", "theta1_limit"],  # output, connected input, parameter
    CONTROLLER: ["E", "s", "theta1", "k1"],  # feedthrough outputs, connected input, parameter
}
START = {PLANT: {}, CONTROLLER: {"reference": 1}}
STEPS = 40


def _plain_loop(slaves, scheme: str) -> list[tuple[float, ...]]:
    p, c = slaves[PLANT], slaves[CONTROLLER]
    for s in (p, c):
        s.fmu.setupExperiment(startTime=0.0, stopTime=STEPS * 0.01)
        s.set_start_values(START[s.name])
    for s in (p, c):
        s.fmu.enterInitializationMode()
    sensors = [p.vr(n) for n in ("theta1", "omega1", "tau_a")]
    inputs = [c.vr(n) for n in ("theta1", "omega1", "tau_a")]

    def exchange():
        if scheme == "gauss-seidel":
            c.fmu.setReal(inputs, p.fmu.getReal(sensors))
            p.fmu.setReal([p.vr("E")], c.fmu.getReal([c.vr("E")]))
        else:
            y, u = p.fmu.getReal(sensors), c.fmu.getReal([c.vr("E")])
            c.fmu.setReal(inputs, y)
            p.fmu.setReal([p.vr("E")], u)

    exchange()
    for s in (p, c):
        s.fmu.exitInitializationMode()
    rows = []
    for k in range(STEPS + 1):
        t = k * 0.01
        exchange()
        row = [t]
        for name, names in RECORD.items():
            row += slaves[name].fmu.getReal([slaves[name].vr(n) for n in names])
        rows.append(tuple(row))
        if k < STEPS:
            p.fmu.doStep(t, 0.01)
            c.fmu.doStep(t, 0.01)
    return rows


@pytest.mark.parametrize("scheme", ["gauss-seidel", "jacobi"])
def test_master_rows_equal_a_plain_fmpy_loop(fmus, scheme):
    paths = {PLANT: fmus["plant"], CONTROLLER: fmus["controller"]}
    with loaded(paths, echo=None) as slaves:
        master = Master(slaves, loop_connections({}), 0.01, 0.0, STEPS * 0.01, scheme)
        columns = [f"{n}.{v}" for n, vs in RECORD.items() for v in vs]
        result = master.run(RECORD, Recorder(columns), START)
    assert result.status == "ok", result.message
    with loaded(paths, echo=None) as slaves:
        plain = _plain_loop(slaves, scheme)
    data = result.recorder.data
    assert len(data) == STEPS + 1
    assert data.tobytes() == np.array(plain, dtype=data.dtype).tobytes()  # bit for bit
    # the loop did move: a step response, not a row of constants
    theta = data["plant.theta1"]
    assert theta[-1] > theta[1] > 0.0


def test_exchange_reads_recorded_outputs_with_the_connections(fmus):
    """Gauss-Seidel: the plant's outputs and the controller's outputs are read in the
    exchange's two gets; nothing is read after it (4 FMI calls, 2 of them sets)."""
    paths = {PLANT: fmus["plant"], CONTROLLER: fmus["controller"]}
    with loaded(paths, echo=None) as slaves:
        master = Master(slaves, loop_connections({}), 0.01, 0.0, 0.1)
        calls: list[str] = []
        for s in slaves.values():
            for op in ("reader", "writer"):
                original = getattr(s, op)

                def wrapped(kind, vrs, values, _original=original, _op=op, _name=s.name):
                    calls.append(f"{_op}:{kind}:{_name}:{len(vrs)}")
                    return _original(kind, vrs, values)

                setattr(s, op, wrapped)
        master._calls(master.plan(RECORD))
    # one get per slave holding connections and recorded values, one set per connection group
    assert sorted(calls) == sorted([
        "reader:Real:plant:5",  # theta1 omega1 tau_a + tendon_tension theta1_limit
        "reader:Real:controller:3",  # E + s k1 (its theta1 is the value set)
        "writer:Real:controller:3",
        "writer:Real:plant:1",
    ])


@pytest.mark.slow  # 205 runs through a cache
def test_kept_slaves_give_the_runs_of_fresh_ones(fmus):
    """A cache resets kept FMUs (fmi2Reset) for the next run: a run after a run with other
    controller parameters equals a run on freshly loaded FMUs, bit for bit, and so does
    the 200th reuse (pythonfmu re-creates the slave object at each reset)."""
    from cosim.master.slaves import SlaveCache
    from cosim.studies.scenarios import run_scenario

    def rows(**kw):
        run = run_scenario(fmus["plant"], fmus["controller"], "step", 2, stop_time=0.3,
                           echo=None, **kw)
        assert run.result.status == "ok", run.result.message
        return run.result.recorder.data.tolist()

    fresh = rows()
    other = rows(extra_start_values={"controller": {"J": 3e-4, "k1": 20.0}})
    assert other != fresh
    cache = SlaveCache()
    try:
        assert rows(cache=cache, extra_start_values={"controller": {"J": 3e-4, "k1": 20.0}}) \
            == other
        kept = next(iter(cache._kept.values()))
        assert rows(cache=cache) == fresh  # reset restored J and k1 to their start values
        assert next(iter(cache._kept.values()))[CONTROLLER] is kept[CONTROLLER]  # reused
        for _ in range(200):
            last = rows(cache=cache)
        assert last == fresh
        failed = run_scenario(fmus["plant"], fmus["controller"], "step", 1, stop_time=0.3,
                              echo=None, cache=cache, e_max=1e9)
        assert failed.result.status == "failed"
        assert cache._kept == {}  # slaves of a failed run are freed, not kept
        assert rows(cache=cache) == fresh
    finally:
        cache.close()


@pytest.mark.parametrize(("h", "start", "stop", "n"), [
    (0.01, 0.0, 10.0, 1000), (0.1, 0.0, 0.3, 3), (0.012, 0.0, 1.2, 100), (0.01, 0.5, 1.0, 50)])
def test_the_number_of_steps_is_the_span_over_the_step(h, start, stop, n):
    """stop - start = n*h to within rounding (0.1*3 is 0.30000000000000004): n steps."""
    assert Master({}, [], h, start, stop).n_steps == n


@pytest.mark.parametrize(("h", "stop"), [(0.01, 1.005), (0.01, 10.001), (0.012, 1.0)])
def test_a_span_that_is_not_a_multiple_of_the_step_is_refused(h, stop):
    """The master never stops beside the asked stop time: a span that is not a
    multiple of the step (by 0.01 % and more here) is refused, the step named."""
    with pytest.raises(ValueError, match=f"is not a multiple of step_size = {h!r}"):
        Master({}, [], h, 0.0, stop)
