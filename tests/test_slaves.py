"""Fast plain-Python tests of the slave classes (no FMU packaging, no FMI host)."""

from __future__ import annotations

import math

import pytest

from fmu_src import model
from fmu_src.contract import CONTROLLER_VARIABLES, PLANT_VARIABLES
from fmu_src.slaves import BacksteppingController, FingerPlant, FMICallRejected


def _by_name(slave):
    return {v.name: vr for vr, v in slave.vars.items()}


def _initialized(cls, name, **params):
    s = cls(instance_name=name)
    for k, v in params.items():
        setattr(s, k, v)
    s.setup_experiment(0.0, None, None)
    s.enter_initialization_mode()
    s.exit_initialization_mode()
    return s


def _plant(**params):
    return _initialized(FingerPlant, "p", **params)


def test_value_references_follow_the_contract_order():
    """Value reference = 1-based position in the contract's list, as in the native twins."""
    for cls, variables in ((FingerPlant, PLANT_VARIABLES), (BacksteppingController, CONTROLLER_VARIABLES)):
        registered = cls(instance_name="s").vars
        assert [v.name for v in registered.values()] == [v.name for v in variables]
        assert list(registered) == [v.value_reference for v in registered.values()] == \
            list(range(1, len(variables) + 1))


def test_plant_starts_at_static_equilibrium_and_stays():
    s = _plant()
    vr = _by_name(s)
    rm = model.ReducedModel(model.FingerParameters())
    tau0 = s.get_real([vr["tau_a"]])[0]
    assert tau0 == pytest.approx(rm.equilibrium_torque(0.0), rel=1e-15)
    s.set_real([vr["E"]], [rm.voltage_for_torque(tau0, 0.0)])
    for k in range(100):
        assert s.do_step(k * 0.01, 0.01)
    theta, omega = s.get_real([vr["theta1"], vr["omega1"]])
    assert abs(theta) < 1e-12 and abs(omega) < 1e-12


def test_plant_zero_current_start_drops_under_gravity():
    s = _plant(start_at_equilibrium=False)
    vr = _by_name(s)
    assert s.get_real([vr["tau_a"]])[0] == 0.0
    assert s.do_step(0.0, 0.01)
    assert s.get_real([vr["omega1"]])[0] < 0.0  # gravity pulls the finger down


def test_plant_outputs_follow_start_parameters_in_initialization_mode():
    s = FingerPlant(instance_name="p")
    vr = _by_name(s)
    s.set_real([vr["theta1_start"]], [0.5])
    s.enter_initialization_mode()
    assert s.get_real([vr["theta1"]])[0] == 0.5
    assert s.get_real([vr["theta2"]])[0] == pytest.approx(0.5 * 0.010 / 0.008, rel=1e-15)


@pytest.mark.parametrize(("t", "h", "words"), [
    (0.5, 0.01, ["currentCommunicationPoint = 0.5", "t = 0.0"]),
    (0.0, 0.0, ["communicationStepSize = 0.0"]),
    (0.0, -0.01, ["communicationStepSize = -0.01"]),
    (0.0, math.nan, ["communicationStepSize = nan"]),
])
def test_plant_rejects_wrong_time_and_nonpositive_step(t, h, words):
    s = _plant()
    assert not s.do_step(t, h)
    assert all(w in s.log_queue[-1].msg for w in words)
    assert s.fmi_state == "step failed"  # a discarded step: FMI 2.0's stepFailed
    assert not s.do_step(0.0, 0.01)  # doStep is not allowed there
    assert "fmi2DoStep is not allowed in state step failed" in s.log_queue[-1].msg


def test_plant_rejects_invalid_parameter_with_its_name_and_value():
    s = FingerPlant(instance_name="p")
    s.m1 = -1.0
    s.enter_initialization_mode()
    with pytest.raises(FMICallRejected, match=r"m1 = -1.0 must be > 0"):
        s.exit_initialization_mode()
    assert "m1 = -1.0" in s.log_queue[-1].msg


def test_plant_discards_a_diverging_step():
    s = _plant(theta1_limit=0.01)
    vr = _by_name(s)
    s.set_real([vr["E"]], [24.0])
    ok = all(s.do_step(k * 0.01, 0.01) for k in range(50))
    assert not ok
    assert "joint limit reached" in s.log_queue[-1].msg


def _controller(**params):
    return _initialized(BacksteppingController, "c", **params)


def test_controller_has_direct_feedthrough():
    """E at a communication point follows the inputs set at that point, without a step."""
    c = _controller()
    vr = _by_name(c)
    E1 = c.get_real([vr["E"]])[0]
    c.set_real([vr["theta1"]], [0.5])
    E2 = c.get_real([vr["E"]])[0]
    assert E1 != E2


def test_controller_law1_is_eq31_with_limit():
    c = _controller(law=1, E_max=5.0, reference=2)
    vr = _by_name(c)
    x = (0.1, 0.2, 0.05)
    c.set_real([vr["theta1"], vr["omega1"], vr["tau_a"]], list(x))
    rm = model.ReducedModel(model.FingerParameters())
    gains = model.ControllerGains(E_max=5.0)
    ref = model.reference(model.ReferenceSettings(kind=2), 0.0, model.Reference(0, 0, 0, 0))
    bt = model.backstepping_terms(rm, gains, x, ref)
    # eq. (31) written out from the paper's symbols
    p = rm.p
    M = rm.terms(x[0], x[1])[0]
    u = bt.dx3d - gains.k2 * bt.eta - (1.0 / M) * bt.s
    E31 = (p.L / p.Kt) * (p.Ra / p.L * x[2] + p.Kt * p.Kb * p.r1 / (p.ra * p.L) * x[1] + u)
    demand, E = c.get_real([vr["E_demand"], vr["E"]])
    assert demand == pytest.approx(E31, rel=1e-12)
    assert E == max(-5.0, min(5.0, E31))


def test_controller_external_reference_equals_builtin_cubic():
    t = 0.0
    ext = _controller(reference=0)
    cub = _controller(reference=2)
    vr = _by_name(ext)
    ref = model.reference(model.ReferenceSettings(kind=2), t, model.Reference(0, 0, 0, 0))
    ext.set_real([vr["theta1_ref"], vr["dtheta1_ref"], vr["ddtheta1_ref"], vr["dddtheta1_ref"]],
                 list(ref))
    for c in (ext, cub):
        c.set_real([vr["theta1"], vr["omega1"], vr["tau_a"]], [0.01, 0.02, 0.06])
    # the cubic is a polynomial of degree 3: the Taylor prediction of law 2 is exact
    assert ext.get_real([vr["E"]])[0] == pytest.approx(cub.get_real([vr["E"]])[0], rel=1e-9)


def test_controller_warns_once_when_step_differs_from_ts():
    c = _controller()
    assert c.do_step(0.0, 0.02)
    assert c.do_step(0.02, 0.02)
    warnings = [m for m in c.log_queue if "differs from" in m.msg]
    assert len(warnings) == 1


def test_controller_rejects_non_finite_sensor():
    c = _controller()
    c.omega1 = math.nan
    assert not c.do_step(0.0, 0.01)
    assert "omega1 = nan" in c.log_queue[-1].msg
