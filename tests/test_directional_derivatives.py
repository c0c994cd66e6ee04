"""Partial derivatives of the native plant (fmi2GetDirectionalDerivative,
fmi3GetDirectionalDerivative, fmi3GetAdjointDerivative), FMI 2.0 and 3.0, Model Exchange
and co-simulation.

Checked against two independent answers: a sympy derivation of the reduced model written
here from the equations as docs/model.md states them (not from fmu_src/model.py's code, nor
the C code), differentiated by sympy.diff; and central differences of fmi*GetDerivatives on
the FMU itself. The adjoint equals the transpose product v^T J; value references that are
no unknown or no known are refused with words that name them.
"""

from __future__ import annotations

import math
import zipfile
from ctypes import c_double
from pathlib import Path
from xml.etree import ElementTree

import numpy as np
import pytest
import sympy as sp
from fmpy.fmi1 import FMICallException
from fmpy.validation import validate_fmu
from hosts_support.raw_instance import RawInstance

pytestmark = pytest.mark.slow  # every test runs a native FMU (natives: tests/conftest.py)

PARAMETERS = ("m1", "m2", "l1", "l2", "r1", "r2", "ra", "J", "B", "m_slider", "k_s1", "k_s2",
              "g", "L", "Ra", "Kt", "Kb")
STATES = ("theta1", "omega1", "tau_a")
KNOWNS = (*STATES, "E")
DERIVATIVES = ("der(theta1)", "der(omega1)", "der(tau_a)")
OUTPUTS = ("theta1", "omega1", "tau_a", "theta2", "current", "tendon_tension", "slider_x")
UNKNOWNS = DERIVATIVES + OUTPUTS
NOMINALS = {"theta1": 1.0, "omega1": 10.0, "tau_a": 0.1, "E": 1.0}  # rad, rad/s, N.m, V
# A parameter set with r1 != ra (so n = ra/r1 != 1 reaches every term), gravity flipped
OTHER_PARAMETERS = {"r1": 0.012, "r2": 0.007, "g": -9.81, "m_slider": 0.03, "B": 0.01}
# sympy against C: the same function evaluated in double twice, with different operations;
# differences are rounding (~1e-15 of the row's largest term), far below 1e-10
SYMBOLIC_RTOL = 1e-10


# ---- the reduced model in sympy, from docs/model.md ------------------------------------------

def _symbolic_jacobian():
    """(J, parameter symbols, knowns): J = d(UNKNOWNS)/d(KNOWNS) as a sympy Matrix."""
    p = dict(zip(PARAMETERS, sp.symbols(" ".join(PARAMETERS), real=True)))
    th, w, tau, E = sp.symbols("theta1 omega1 tau_a E", real=True)
    rho = p["r1"] / p["r2"]
    c1, c2 = p["l1"] / 2, p["l2"] / 2
    I1, I2 = p["m1"] * p["l1"] ** 2 / 12, p["m2"] * p["l2"] ** 2 / 12
    th2 = rho * th  # the tendon constraint, theta2 = rho*theta1
    M11 = p["m1"] * c1**2 + I1 + p["m2"] * (p["l1"]**2 + c2**2 + 2 * p["l1"] * c2 * sp.cos(th2)) + I2
    M12 = p["m2"] * (c2**2 + p["l1"] * c2 * sp.cos(th2)) + I2
    M22 = p["m2"] * c2**2 + I2
    G1 = (p["m1"] * c1 + p["m2"] * p["l1"]) * p["g"] * sp.cos(th) + p["m2"] * c2 * p["g"] * sp.cos(th + th2)
    G2 = p["m2"] * c2 * p["g"] * sp.cos(th + th2)
    Mp = M11 + 2 * rho * M12 + rho**2 * M22                    # D^T M D
    Cp = sp.Rational(1, 2) * sp.diff(Mp, th) * w**2            # one-DOF Christoffel term
    Gp = G1 + rho * G2                                          # D^T G
    Kp = (p["k_s1"] + rho**2 * p["k_s2"]) * th                 # D^T K D theta1
    n = p["ra"] / p["r1"]
    ratio = p["r1"] / p["ra"]
    M2 = n * Mp + (p["J"] + p["m_slider"] * p["ra"]**2) * ratio
    Phi = n * (Cp + Gp + Kp) + p["B"] * ratio * w
    acc = (tau - Phi) / M2
    f = [w, acc, -(p["Ra"] / p["L"]) * tau - (p["Kt"] * p["Kb"] * ratio / p["L"]) * w
         + (p["Kt"] / p["L"]) * E]
    tension = (tau - (p["J"] + p["m_slider"] * p["ra"]**2) * ratio * acc - p["B"] * ratio * w) / p["ra"]
    g = [th, w, tau, th2, tau / p["Kt"], tension, p["r1"] * th]
    x = [th, w, tau, E]
    return sp.Matrix(f + g).jacobian(x), [p[k] for k in PARAMETERS], x


_JAC, _PSYMS, _XSYMS = _symbolic_jacobian()
_JAC_F = sp.lambdify([*_PSYMS, *_XSYMS], _JAC.tolist(), "math")


def symbolic(params: dict[str, float], x: list[float]) -> np.ndarray:
    """d(UNKNOWNS)/d(KNOWNS) from sympy at the parameters and (theta1, omega1, tau_a, E)."""
    return np.array(_JAC_F(*[params[k] for k in PARAMETERS], *x), dtype=float)


# ---- instances -------------------------------------------------------------------------------

class Plant(RawInstance):
    """One native plant instance (FMI 2.0 or 3.0, ME or CS), with its log."""

    def __init__(self, fmu: Path, me: bool, params: dict[str, float] | None = None) -> None:
        super().__init__(fmu, "p", me=me)
        self.params = {v.name: float(v.start) for v in self.md.modelVariables
                       if v.name in PARAMETERS}
        self.params.update(params or {})
        for k, value in (params or {}).items():
            self.set(k, value)

    def errors(self) -> str:
        return " | ".join(self.messages(3))

    def set(self, name: str, value: float) -> None:
        self.set_real(name, value)

    def get(self, names) -> list[float]:
        return self.get_reals(self.vr[n] for n in names)

    def start(self) -> None:
        """Initialized: ME in continuous-time mode, CS in step mode."""
        self.enter_initialization()
        self.fmu.exitInitializationMode()
        if self.me:
            (self.fmu.updateDiscreteStates if self.fmi3 else self.fmu.newDiscreteStates)()
            self.fmu.enterContinuousTimeMode()

    def set_states(self, x: list[float]) -> None:
        self.fmu.setContinuousStates((c_double * 3)(*x), 3)

    def derivatives(self) -> np.ndarray:
        dx = (c_double * 3)()
        (self.fmu.getContinuousStateDerivatives if self.fmi3 else self.fmu.getDerivatives)(dx, 3)
        return np.array(dx[:])

    def directional(self, unknowns, knowns, seed) -> np.ndarray:
        return np.array(self.fmu.getDirectionalDerivative([self.vr[u] for u in unknowns],
                                                          [self.vr[k] for k in knowns], list(seed)))

    def jacobian(self) -> np.ndarray:
        """d(UNKNOWNS)/d(KNOWNS), a column per call (seed 1)."""
        return np.column_stack([self.directional(UNKNOWNS, [k], [1.0]) for k in KNOWNS])



@pytest.fixture(params=["2", "3"])
def plant_fmu(request) -> Path:
    return request.getfixturevalue("native" if request.param == "2" else "native3")


def _random_points(seed: int, n: int) -> list[list[float]]:
    """(theta1, omega1, tau_a, E) inside the bounds: |theta1| <= pi, |E| <= E_max = 24 V."""
    rng = np.random.default_rng(seed)
    return [[rng.uniform(-math.pi, math.pi), rng.uniform(-20.0, 20.0), rng.uniform(-0.5, 0.5),
             rng.uniform(-24.0, 24.0)] for _ in range(n)]


def _assert_symbolic(J: np.ndarray, ref: np.ndarray) -> None:
    scale = np.max(np.abs(ref), axis=1, keepdims=True)  # each row's largest term
    assert np.all(np.abs(J - ref) <= SYMBOLIC_RTOL * np.maximum(np.abs(ref), scale * 1e-3)), (J, ref)
    assert np.array_equal(J == 0.0, ref == 0.0)  # the structural zeros are exact


# ---- the values --------------------------------------------------------------------------------

@pytest.mark.parametrize("params", [{}, OTHER_PARAMETERS], ids=["defaults", "r1_ne_ra"])
def test_model_exchange_matches_sympy(plant_fmu, params):
    p = Plant(plant_fmu, me=True, params=params)
    try:
        p.start()
        for x in _random_points(1, 8):
            p.set_states(x[:3])
            p.set("E", x[3])
            _assert_symbolic(p.jacobian(), symbolic(p.params, x))
    finally:
        p.close()


def test_initialization_mode_matches_sympy(plant_fmu):
    """At the start state (held at rest at theta1_start), the knowns being the input E."""
    p = Plant(plant_fmu, me=True, params={"theta1_start": 0.4})
    try:
        p.enter_initialization()
        p.set("E", 3.0)
        x = [*p.get(STATES), 3.0]
        got = p.directional(UNKNOWNS, ["E"], [1.0])
        ref = symbolic(p.params, x)[:, 3]
        assert np.array_equal(got, ref)  # only der(tau_a) depends on E: c = Kt/L, exactly
        assert got[2] == p.params["Kt"] / p.params["L"]
    finally:
        p.close()


def test_cosimulation_matches_sympy(plant_fmu):
    """At communication points after steps with a varying voltage."""
    p = Plant(plant_fmu, me=False)
    try:
        p.start()
        for k in range(20):
            E = 3.0 + 2.0 * math.sin(0.7 * k)
            p.set("E", E)
            p.fmu.doStep(k * 0.01, 0.01)
            if k % 5 == 4:
                x = [*p.get(STATES), E]
                _assert_symbolic(p.jacobian(), symbolic(p.params, x))
    finally:
        p.close()


def test_central_differences_of_the_derivatives(plant_fmu):
    """J of the state derivatives against central differences of fmi*GetDerivatives. Step
    h = 1e-6 of the known's nominal: truncation ~h^2 |f'''| (about 1e-11 of |J| here), rounding
    ~eps |f| / h; so |difference - J| <= 1e-6 |J| + 100 eps max|f| / h."""
    p = Plant(plant_fmu, me=True)
    try:
        p.start()
        for x in _random_points(2, 6):
            p.set_states(x[:3])
            p.set("E", x[3])
            J = p.jacobian()[:3]
            for j, name in enumerate(KNOWNS):
                h = 1e-6 * NOMINALS[name]
                f = []
                for sign in (1.0, -1.0):
                    y = list(x)
                    y[j] += sign * h
                    p.set_states(y[:3])
                    p.set("E", y[3])
                    f.append(p.derivatives())
                p.set_states(x[:3])
                p.set("E", x[3])
                fd = (f[0] - f[1]) / (2.0 * h)
                bound = 1e-6 * np.abs(J[:, j]) + 100 * np.finfo(float).eps * np.max(np.abs(f)) / h
                assert np.all(np.abs(fd - J[:, j]) <= bound), (name, fd, J[:, j])
    finally:
        p.close()


def test_seed_combines_the_columns(plant_fmu):
    """One call with every known and a seed v gives J v (the columns' sum, summation order
    aside: 1e-13 of the largest product)."""
    p = Plant(plant_fmu, me=True)
    try:
        p.start()
        rng = np.random.default_rng(3)
        for x in _random_points(3, 4):
            p.set_states(x[:3])
            p.set("E", x[3])
            J = p.jacobian()
            v = rng.normal(size=4)
            got = p.directional(UNKNOWNS, KNOWNS, v)
            assert np.allclose(got, J @ v, rtol=0, atol=1e-13 * np.max(np.abs(J) * np.abs(v)))
    finally:
        p.close()


@pytest.mark.parametrize("me", [True, False], ids=["me", "cs"])
def test_adjoint_is_the_transpose_product(native3, me):
    p = Plant(native3, me=me)
    try:
        p.start()
        if me:
            p.set_states([0.3, -2.0, 0.08])
        p.set("E", 5.0)
        J = p.jacobian()
        rng = np.random.default_rng(4)
        for _ in range(4):
            v = rng.normal(size=len(UNKNOWNS))
            got = p.fmu.getAdjointDerivative([p.vr[u] for u in UNKNOWNS], [p.vr[k] for k in KNOWNS],
                                             list(v), nSensitivity=len(KNOWNS))
            # v^T J: the same products summed in another order (1e-13 of the largest product)
            assert np.allclose(got, v @ J, rtol=0, atol=1e-13 * np.max(np.abs(J) * np.abs(v)[:, None]))
    finally:
        p.close()


# ---- refusals --------------------------------------------------------------------------------

def _refused(p: Plant, unknowns, knowns, words: list[str]) -> None:
    p.log.clear()
    with pytest.raises(FMICallException) as exc:
        p.fmu.getDirectionalDerivative(unknowns, knowns, [1.0] * len(knowns))
    assert exc.value.status == 3
    for w in words:
        assert w in p.errors(), (w, p.errors())


@pytest.mark.parametrize("me", [True, False], ids=["me", "cs"])
def test_illegal_value_references_are_refused(plant_fmu, me):
    p = Plant(plant_fmu, me=me)
    vr = p.vr
    fn = "fmi3GetDirectionalDerivative" if p.fmi3 else "fmi2GetDirectionalDerivative"
    try:
        p.enter_initialization()
        _refused(p, [vr["der(omega1)"]], [vr["theta1"]],
                 [fn, f"theta1 (value reference {vr['theta1']}) is no known", "initialization mode",
                  "E"])
        p.fmu.exitInitializationMode()
        _refused(p, [vr["der(omega1)"]], [vr["m1"]],
                 [f"m1 (value reference {vr['m1']}) is no known", "theta1, omega1, tau_a, E",
                  "parameters are not offered"])
        _refused(p, [vr["der(omega1)"]], [vr["theta2"]], [f"theta2 (value reference {vr['theta2']})"])
        _refused(p, [vr["E"]], [vr["theta1"]],
                 [f"E (value reference {vr['E']}) is no unknown", "outputs and the state derivatives"])
        _refused(p, [vr["m2"]], [vr["E"]], [f"m2 (value reference {vr['m2']}) is no unknown"])
        _refused(p, [vr["theta1"]], [9999], ["no variable has value reference 9999"])
        _refused(p, [0], [vr["E"]], ["no variable has value reference 0"])
        if p.fmi3:
            time_vr = next(v.valueReference for v in p.md.modelVariables if v.causality == "independent")
            _refused(p, [vr["theta1"]], [time_vr], [f"time (value reference {time_vr}) is no known"])
            p.log.clear()
            with pytest.raises(FMICallException):  # nSeed must be nKnowns
                p.fmu.getDirectionalDerivative([vr["theta1"]], [vr["E"]], [1.0, 2.0])
            assert "nSeed = 2" in p.errors()
    finally:
        p.close()


def _interface_flags(fmu: Path) -> dict[str, dict[str, str]]:
    """The attributes of each interface element of the FMU's modelDescription.xml."""
    with zipfile.ZipFile(fmu) as z:
        root = ElementTree.fromstring(z.read("modelDescription.xml"))
    return {e.tag: e.attrib for e in root if e.tag in ("ModelExchange", "CoSimulation")}


def test_capability_flags_and_validation(native, native3, native_controller):
    flags2, flags3 = _interface_flags(native), _interface_flags(native3)
    assert set(flags2) == set(flags3) == {"ModelExchange", "CoSimulation"}
    for attrs in flags2.values():
        assert attrs["providesDirectionalDerivative"] == "true"
    for attrs in flags3.values():
        assert attrs["providesDirectionalDerivatives"] == "true"
        assert attrs["providesAdjointDerivatives"] == "true"
    # the controller offers none: the flag is left out (its default, false)
    assert "providesDirectionalDerivative" not in _interface_flags(native_controller)["CoSimulation"]
    assert validate_fmu(str(native)) == [] and validate_fmu(str(native3)) == []


# ---- the master's CVode with the Jacobian ------------------------------------------------------

def test_master_cvode_takes_the_jacobian_from_the_plant(native, native_controller, monkeypatch):
    """The 10 s cubic (law 2) with the Model Exchange plant, CVode with and without the
    FMU's Jacobian: the same theta1 within the integration's accuracy, fewer derivative calls."""
    import cosim.master.fmi2 as master_fmi2
    from cosim.master.model_exchange import JACOBIAN_ENV, RELATIVE_TOLERANCE, ModelExchangeStepper
    from cosim.studies.scenarios import run_scenario

    made: list[ModelExchangeStepper] = []

    class Recorded(ModelExchangeStepper):
        def __init__(self, *args, **kwargs) -> None:
            super().__init__(*args, **kwargs)
            made.append(self)

    monkeypatch.setattr(master_fmi2, "ModelExchangeStepper", Recorded)
    runs = {}
    for flag in ("0", "1"):
        monkeypatch.setenv(JACOBIAN_ENV, flag)
        made.clear()
        r = run_scenario(native, native_controller, "cubic", 2, echo=None, interface="me")
        assert r.result.status == "ok"
        (stepper,) = made
        assert stepper.jacobian == (flag == "1")
        runs[flag] = (np.array(r.result.recorder.column("plant.theta1")), stepper.rhs_calls,
                      stepper.jacobian_calls)
    (a, rhs_without, jac_without), (b, rhs_with, jac_with) = runs["0"], runs["1"]
    # each run is within about 10 RELATIVE_TOLERANCE rad of the exact solution (|theta1| <=
    # 1.1 rad; test_model_exchange measures 1.1e-9 rad at 1e-10), so they differ by at most
    # twice that
    assert np.max(np.abs(a - b)) <= 20 * RELATIVE_TOLERANCE
    assert jac_without == 0 and jac_with > 0
    assert rhs_with < rhs_without  # CVode no longer differences the derivatives for J
