"""FMU state: get/set and serialize/deserialize cover everything a step depends on."""

from __future__ import annotations

import pytest

from cosim.master.fmi2 import Slave

H = 0.01


def _pair(fmus, law=2, reference=2):
    p = Slave(str(fmus["plant"]), "plant", None)
    c = Slave(str(fmus["controller"]), "controller", None)
    c.set_start_values({"law": law, "reference": reference, "E_max": 5.0})
    for s in (p, c):
        s.fmu.setupExperiment(startTime=0.0)
        s.fmu.enterInitializationMode()
        s.fmu.exitInitializationMode()
    return p, c


def _steps(p, c, k0, k1):
    """Gauss-Seidel loop from t = k0*H to k1*H; returns every exchanged value."""
    sensors = [p.vr(n) for n in ("theta1", "omega1", "tau_a")]
    cin = [c.vr(n) for n in ("theta1", "omega1", "tau_a")]
    out = []
    for k in range(k0, k1):
        x = p.fmu.getReal(sensors)
        c.fmu.setReal(cin, x)
        E = c.fmu.getReal([c.vr("E"), c.vr("E_demand"), c.vr("eta")])
        p.fmu.setReal([p.vr("E")], E[:1])
        out.append((*x, *E))
        for s in (p, c):
            s.fmu.doStep(k * H, H)
    return out


@pytest.mark.slow  # runs of 10 s, replayed
@pytest.mark.parametrize("law,reference", [(2, 2), (2, 1)], ids=["cubic", "step-limited"])
def test_get_set_state_replays_bit_identically(fmus, law, reference):
    p, c = _pair(fmus, law, reference)
    try:
        _steps(p, c, 0, 200)  # to 2 s
        saved = [s.fmu.getFMUstate() for s in (p, c)]
        first = _steps(p, c, 200, 400)  # to 4 s
        for s, st in zip((p, c), saved):
            s.fmu.setFMUstate(st)
        again = _steps(p, c, 200, 400)
        for s, st in zip((p, c), saved):
            s.fmu.freeFMUstate(st)
    finally:
        p.close()
        c.close()
    assert again == first


def test_serialized_state_continues_bit_identically_in_a_fresh_instance(fmus):
    p, c = _pair(fmus)
    try:
        _steps(p, c, 0, 200)
        blobs = []
        for s in (p, c):
            st = s.fmu.getFMUstate()
            blobs.append(s.fmu.serializeFMUstate(st))
            s.fmu.freeFMUstate(st)
        first = _steps(p, c, 200, 400)
    finally:
        p.close()
        c.close()
    p2, c2 = _pair(fmus, law=1, reference=1)  # different settings, overwritten by the state
    try:
        for s, blob in zip((p2, c2), blobs):
            st = s.fmu.deSerializeFMUstate(blob)
            s.fmu.setFMUstate(st)
            s.fmu.freeFMUstate(st)
        again = _steps(p2, c2, 200, 400)
    finally:
        p2.close()
        c2.close()
    assert again == first
