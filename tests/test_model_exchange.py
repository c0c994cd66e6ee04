"""Model Exchange: the native plant offers it beside co-simulation, in FMI 2.0 and FMI 3.0,
and the master integrates Model Exchange FMUs (ours, and one written apart) between
communication points."""

from __future__ import annotations

import ctypes
import math
import random
import subprocess
import zipfile
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Model
from fmpy.validation import validate_fmu

from cosim.master.fmi3 import Slave3
from cosim.master.model_exchange import ModelExchangeStepper
from cosim.master.slaves import open_slave
from fmu_src import model
from fmu_src.contract import PLANT_DERIVATIVES, PLANT_STATES

pytestmark = pytest.mark.slow  # the native plants as Model Exchange FMUs, C compiles
HOST_DIR = Path(__file__).parent / "host"
X3 = ctypes.c_double * 3  # fmi2Real and fmi3Float64 are both C doubles


@pytest.fixture(scope="module", params=["2.0", "3.0"])
def me_plant(request) -> Path:
    """The native plant of either FMI version (FingerPlantNative, FingerPlantNative3)."""
    return request.getfixturevalue("native" if request.param == "2.0" else "native3")


@pytest.fixture(scope="module")
def lag(tmp_path_factory, cc) -> Path:
    """FirstOrderLag.fmu: a Model Exchange FMU written apart from this project (C source and
    modelDescription in tests/host), dy/dt = (u - y)/T."""
    import fmpy

    d = tmp_path_factory.mktemp("lag")
    lib = d / "FirstOrderLag.so"
    subprocess.run([cc, "-shared", "-fPIC", "-std=c99", "-O2",
                    f"-I{Path(fmpy.__file__).parent / 'c-code'}", "-o", str(lib),
                    str(HOST_DIR / "first_order_me.c")], check=True)
    fmu = d / "FirstOrderLag.fmu"
    with zipfile.ZipFile(fmu, "w") as z:
        z.write(HOST_DIR / "first_order_me.xml", "modelDescription.xml")
        z.write(lib, "binaries/linux64/FirstOrderLag.so")
    return fmu


def test_native_plant_describes_its_model_exchange_interface(me_plant):
    assert validate_fmu(str(me_plant)) == []
    md = read_model_description(str(me_plant))
    assert md.modelExchange is not None and md.coSimulation is not None
    assert md.modelExchange.modelIdentifier == md.coSimulation.modelIdentifier
    assert md.numberOfContinuousStates == 3 and md.numberOfEventIndicators == 0
    ders = {u.variable.name: (u.variable.derivative.name, sorted(d.name for d in u.dependencies))
            for u in md.derivatives}
    assert ders == {
        "der(theta1)": ("theta1", ["omega1"]),
        "der(omega1)": ("omega1", ["omega1", "tau_a", "theta1"]),
        "der(tau_a)": ("tau_a", ["E", "omega1", "tau_a"]),
    }
    nominal = {v.name: v.nominal for v in md.modelVariables if v.name in PLANT_STATES}
    assert all(float(n) > 0 for n in nominal.values()), nominal


def test_fmpy_simulate_runs_both_native_plants_as_model_exchange_alike(native, native3, tmp_path):
    """fmpy's own Model Exchange loop (its CVode, its event handling) on the FMI 2.0 and the
    FMI 3.0 plant: both run, and give the same numbers bit for bit (one model, one glue)."""
    results = []
    for fmu in (native, native3):
        out = tmp_path / f"{fmu.stem}.csv"
        r = subprocess.run(["fmpy", "simulate", str(fmu), "--interface-type", "ModelExchange",
                            "--start-values", "E", "1.5", "--stop-time", "1", "--output-file",
                            str(out)], capture_output=True, text=True, timeout=120)
        assert r.returncode == 0, r.stdout + r.stderr
        results.append(np.genfromtxt(out, delimiter=",", names=True))
    a, b = results
    assert len(a) > 10 and a.dtype.names == b.dtype.names
    for name in a.dtype.names:
        assert np.array_equal(a[name], b[name]), name


def _me(fmu: Path, tmp: Path, name: str = "p") -> FMU2Model:
    md = read_model_description(str(fmu))
    f = FMU2Model(guid=md.guid, unzipDirectory=extract(str(fmu), str(tmp / name)),
                  modelIdentifier=md.modelExchange.modelIdentifier, instanceName=name)
    f.instantiate()
    return f


class _Instance:
    """A Model Exchange (or co-simulation) instance of the native plant of either FMI
    version, with the calls of both versions under one set of names (fmi2GetDerivatives is
    fmi3GetContinuousStateDerivatives, fmi2NewDiscreteStates fmi3UpdateDiscreteStates) and
    the log kept (cosim's Slave/Slave3)."""

    def __init__(self, fmu: Path, interface: str = "me") -> None:
        self.s = open_slave(str(fmu), "p", None, prefer=interface)
        assert self.s.interface == interface
        self.v3 = isinstance(self.s, Slave3)
        self.prefix = "fmi3" if self.v3 else "fmi2"
        f = self.s.fmu
        self.f = f
        self.vr = self.s.vr
        self.set_real = f.setFloat64 if self.v3 else f.setReal
        self.get_real = f.getFloat64 if self.v3 else f.getReal
        if interface == "me":
            self.derivatives = f.getContinuousStateDerivatives if self.v3 else f.getDerivatives
            self.discrete = f.updateDiscreteStates if self.v3 else f.newDiscreteStates

    def name(self, fmi2_function: str) -> str:
        """The function's name in this version."""
        if self.v3:
            return {"fmi2GetDerivatives": "fmi3GetContinuousStateDerivatives",
                    "fmi2NewDiscreteStates": "fmi3UpdateDiscreteStates",
                    "fmi2SetReal": "fmi3SetFloat64",
                    "fmi2GetReal": "fmi3GetFloat64"}.get(fmi2_function,
                                                         fmi2_function.replace("fmi2", "fmi3"))
        return fmi2_function

    def enter_initialization(self) -> None:
        if self.v3:
            self.f.enterInitializationMode(startTime=0.0)
        else:
            self.f.setupExperiment(startTime=0.0)
            self.f.enterInitializationMode()

    def do_step(self) -> None:
        """fmi*DoStep through the library (fmpy declares it for co-simulation only)."""
        fn = getattr(self.f.dll, f"{self.prefix}DoStep")
        if self.v3:
            b, t = ctypes.c_bool(), ctypes.c_double()
            fn.argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_bool,
                           ctypes.POINTER(ctypes.c_bool), ctypes.POINTER(ctypes.c_bool),
                           ctypes.POINTER(ctypes.c_bool), ctypes.POINTER(ctypes.c_double)]
            args = (True, ctypes.byref(b), ctypes.byref(b), ctypes.byref(b), ctypes.byref(t))
        else:
            fn.argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_int]
            args = (1,)
        fn.restype = ctypes.c_int
        status = fn(self.f.component, 0.0, 0.01, *args)
        if status > 1:
            raise FMICallException(function=f"{self.prefix}DoStep", status=status)

    def messages(self, since: int = 0) -> list[str]:
        return [e.message for e in self.s.log[since:]]

    def close(self) -> None:
        self.s.close()


def test_derivatives_are_the_models_right_hand_side(me_plant):
    """fmi2GetDerivatives / fmi3GetContinuousStateDerivatives, and the der(...) variables,
    at random states, voltages and times equal fmu_src.model's rhs bit for bit (the same
    equations in C and in Python)."""
    m = _Instance(me_plant)
    rm = model.ReducedModel(model.FingerParameters())
    rng = random.Random(5)
    try:
        m.enter_initialization()
        m.f.exitInitializationMode()
        m.discrete()
        m.f.enterContinuousTimeMode()
        dx = X3()
        for _ in range(500):
            x = (rng.uniform(-2, 2), rng.uniform(-20, 20), rng.uniform(-0.5, 0.5))
            E = rng.uniform(-24, 24)
            m.set_real([m.vr("E")], [E])
            m.f.setTime(rng.uniform(0, 10))
            m.f.setContinuousStates(X3(*x), 3)
            m.derivatives(dx, 3)
            expected = rm.rhs(x, E)
            assert tuple(dx) == expected
            assert tuple(m.get_real([m.vr(d.name) for d in PLANT_DERIVATIVES])) == expected
            got = X3()
            m.f.getContinuousStates(got, 3)
            assert tuple(got) == x
    finally:
        m.close()


# --- the Model Exchange state machine --------------------------------------------------------
# This test's own statement of where each function may be called on a Model Exchange
# instance (FMI 2.0 section 3.2.3; FMI 3.0 section 3.2, as the Reference FMUs read it): no
# events, so event mode only passes through. Labels are FMI 2.0 names; FMI 3.0 (ME_TABLE3)
# differs in where fmi3EnterEventMode, the derivatives and the nominals may be called.

ME_STATES = ("instantiated", "initialization mode", "event mode", "continuous-time mode",
             "terminated", "error")
_ME_GET = {"initialization mode", "event mode", "continuous-time mode", "terminated", "error"}
_AFTER_INIT = {"event mode", "continuous-time mode", "terminated", "error"}
ME_TABLE: dict[str, set[str]] = {
    "fmi2EnterInitializationMode": {"instantiated"},
    "fmi2ExitInitializationMode": {"initialization mode"},
    "fmi2EnterEventMode": {"event mode", "continuous-time mode"},  # FMI 3.0: not event mode
    "fmi2NewDiscreteStates": {"event mode"},
    "fmi2EnterContinuousTimeMode": {"event mode"},
    "fmi2CompletedIntegratorStep": {"continuous-time mode"},
    "fmi2SetTime": {"event mode", "continuous-time mode"},
    "fmi2SetContinuousStates": {"continuous-time mode"},
    "fmi2GetDerivatives": _AFTER_INIT,  # FMI 3.0: in initialization mode too
    "fmi2GetEventIndicators": _ME_GET,
    "fmi2GetContinuousStates": _ME_GET,
    "fmi2GetNominalsOfContinuousStates": {"instantiated"} | _AFTER_INIT,  # FMI 3.0: _ME_GET
    "fmi2DoStep": set(),  # co-simulation only
    "fmi2Terminate": {"event mode", "continuous-time mode"},
    "fmi2Reset": set(ME_STATES),
    "fmi2GetReal": _ME_GET,
    "fmi2SetReal(input)": {"instantiated", "initialization mode", "event mode",
                           "continuous-time mode"},
    "fmi2SetReal(tunable parameter)": {"instantiated", "initialization mode", "event mode"},
    "fmi2SetReal(fixed parameter)": {"instantiated", "initialization mode"},
}
ME_TABLE3 = {**ME_TABLE, "fmi2EnterEventMode": {"continuous-time mode"},
             "fmi2GetDerivatives": _ME_GET, "fmi2GetNominalsOfContinuousStates": _ME_GET,
             "fmi3GetNumberOfContinuousStates": set(ME_STATES),
             "fmi3GetNumberOfEventIndicators": set(ME_STATES)}


def _me_reach(m: _Instance, state: str) -> None:
    """Bring a fresh Model Exchange instance into state with allowed calls only."""
    if state == "instantiated":
        return
    if state == "error":
        m.set_real([m.vr("m1")], [-1.0])
    m.enter_initialization()
    if state == "initialization mode":
        return
    if state == "error":
        with pytest.raises(FMICallException):
            m.f.exitInitializationMode()
        return
    m.f.exitInitializationMode()
    if state == "continuous-time mode":
        m.f.enterContinuousTimeMode()
    elif state == "terminated":
        m.f.terminate()


def _me_calls(m: _Instance) -> dict[str, Callable[[], object]]:
    f = m.f
    calls = {
        "fmi2EnterInitializationMode": (lambda: f.enterInitializationMode(startTime=0.0)) if m.v3
        else f.enterInitializationMode,
        "fmi2ExitInitializationMode": f.exitInitializationMode,
        "fmi2EnterEventMode": f.enterEventMode,
        "fmi2NewDiscreteStates": m.discrete,
        "fmi2EnterContinuousTimeMode": f.enterContinuousTimeMode,
        "fmi2CompletedIntegratorStep": f.completedIntegratorStep,
        "fmi2SetTime": lambda: f.setTime(0.5),
        "fmi2SetContinuousStates": lambda: f.setContinuousStates(X3(0.1, 0.0, 0.05), 3),
        "fmi2GetDerivatives": lambda: m.derivatives(X3(), 3),
        "fmi2GetEventIndicators": lambda: f.getEventIndicators((ctypes.c_double * 1)(), 0),
        "fmi2GetContinuousStates": lambda: f.getContinuousStates(X3(), 3),
        "fmi2GetNominalsOfContinuousStates": lambda: f.getNominalsOfContinuousStates(X3(), 3),
        "fmi2DoStep": m.do_step,
        "fmi2Terminate": f.terminate,
        "fmi2Reset": f.reset,
        "fmi2GetReal": lambda: m.get_real([m.vr("theta1")]),
        "fmi2SetReal(input)": lambda: m.set_real([m.vr("E")], [1.0]),
        "fmi2SetReal(tunable parameter)": lambda: m.set_real([m.vr("theta1_limit")], [2.0]),
        "fmi2SetReal(fixed parameter)": lambda: m.set_real([m.vr("m1")], [0.06]),
    }
    if m.v3:
        calls["fmi3GetNumberOfContinuousStates"] = f.getNumberOfContinuousStates
        calls["fmi3GetNumberOfEventIndicators"] = f.getNumberOfEventIndicators
    return calls


# Calls that leave the state as it is, whose answers tell the states apart (all but
# terminated from error): after a refused call the instance answers them as its state should
PROBES = ("fmi2GetReal", "fmi2SetReal(input)", "fmi2SetReal(fixed parameter)", "fmi2SetTime",
          "fmi2SetContinuousStates")


def _signature(m: _Instance) -> tuple[bool, ...]:
    calls = _me_calls(m)
    answers = []
    for probe in PROBES:
        try:
            calls[probe]()
            answers.append(True)
        except FMICallException:
            answers.append(False)
    return tuple(answers)


ME_CASES = [(v, state, label) for v in ("2.0", "3.0") for state in ME_STATES
            for label in (ME_TABLE if v == "2.0" else ME_TABLE3)]


def _me_words(m: _Instance, label: str, state: str) -> str:
    function = m.name(label.split("(")[0])
    if label == "fmi2SetReal(fixed parameter)" and state in ("event mode", "continuous-time mode"):
        return f"{function}: parameter m1 is fixed: it cannot be set in state {state} (only " \
               f"before {m.prefix}ExitInitializationMode)"
    if label == "fmi2SetReal(tunable parameter)" and state == "continuous-time mode":
        return f"{function}: theta1_limit cannot be set in state {state}"
    return f"{function} is not allowed in state {state}"


@pytest.mark.parametrize(("version", "state", "label"), ME_CASES,
                         ids=[f"{v}-{s.replace(' ', '_')}-{lb}" for v, s, lb in ME_CASES])
def test_every_model_exchange_function_in_every_state(native, native3, version, state, label):
    """Allowed: OK (or Warning); refused: fmi*Error with the function and the state in
    words, and the instance still where it was."""
    m = _Instance(native if version == "2.0" else native3)
    try:
        _me_reach(m, state)
        before = len(m.s.log)
        try:
            _me_calls(m)[label]()
            status = 0
        except FMICallException as exc:
            status = exc.status
        new = m.messages(before)
        if state in (ME_TABLE if version == "2.0" else ME_TABLE3)[label]:
            assert status in (0, 1), (status, new)
        else:
            words = _me_words(m, label, state)
            assert status == 3 and any(words in w for w in new), (status, words, new)
            table = ME_TABLE if version == "2.0" else ME_TABLE3
            assert _signature(m) == tuple(state in table[p] for p in PROBES), state
    finally:
        m.close()


@pytest.mark.parametrize("function", ["fmi2SetTime", "fmi2GetContinuousStates",
                                      "fmi2GetNominalsOfContinuousStates", "fmi2GetDerivatives",
                                      "fmi2EnterContinuousTimeMode"])
def test_model_exchange_functions_are_refused_on_a_co_simulation_instance(me_plant, function):
    """The FMU offers both interfaces; an instance made for co-simulation answers a Model
    Exchange function with fmi*Error naming it, whatever its state."""
    m = _Instance(me_plant, interface="cs")
    f = m.f
    name = m.name(function)
    fn = getattr(f.dll, name)  # fmpy declares these for Model Exchange instances only
    fn.restype = ctypes.c_int
    if function == "fmi2SetTime":
        fn.argtypes, args = [ctypes.c_void_p, ctypes.c_double], (0.5,)
    elif function == "fmi2EnterContinuousTimeMode":
        fn.argtypes, args = [ctypes.c_void_p], ()
    else:
        fn.argtypes, args = [ctypes.c_void_p, ctypes.POINTER(ctypes.c_double), ctypes.c_size_t], \
            (X3(), 3)

    def call() -> None:
        status = fn(f.component, *args)
        if status > 1:
            raise FMICallException(function=name, status=status)

    try:
        m.enter_initialization()  # a state in which a Model Exchange instance could call most
        with pytest.raises(FMICallException) as exc:
            call()
        assert exc.value.status == 3
        words = f"{name} is a Model Exchange function, but the instance was " \
                "instantiated for co-simulation"
        assert any(words in w for w in m.messages()), m.messages()
        f.exitInitializationMode()  # still in initialization mode
    finally:
        m.close()


def test_beyond_theta1_limit_the_integrator_step_asks_to_terminate(me_plant):
    """No events: a diverged state is told at fmi*CompletedIntegratorStep, which asks the
    host to terminate (terminateSimulation) with the co-simulation plant's words."""
    m = _Instance(me_plant)
    try:
        m.enter_initialization()
        m.f.exitInitializationMode()
        m.discrete()
        m.f.enterContinuousTimeMode()
        m.f.setContinuousStates(X3(0.5, 0.0, 0.0), 3)
        assert m.f.completedIntegratorStep() == (False, False)
        m.f.setContinuousStates(X3(7.0, 0.0, 0.0), 3)  # beyond theta1_limit (2*pi)
        assert m.f.completedIntegratorStep() == (False, True)
        assert any("joint limit reached at t = 0 s: theta1 = 7.0 rad" in w for w in m.messages())
    finally:
        m.close()


def test_a_model_exchange_fmu_written_apart_gives_its_known_answer(lag, tmp_path):
    """FirstOrderLag under the master's stepper with u held per step: y at each
    communication point is u + (y - u)*exp(-h/T), exactly so up to the integrator's
    tolerance (rtol 1e-10 of nominal 1: bound 1e-8)."""
    md = read_model_description(str(lag))
    f = _me(lag, tmp_path, "lag")
    try:
        f.setupExperiment(startTime=0.0)
        f.enterInitializationMode()
        f.exitInitializationMode()
        me = ModelExchangeStepper(f, md, "lag")
        me.enter_continuous_time(0.0)
        step = me.stepper()
        T, h, y = 0.5, 0.01, 1.0
        worst = 0.0
        for k in range(300):
            u = math.sin(0.3 * k)  # a different held input every step
            f.setReal([0], [u])
            step(k * h, h)
            y = u + (y - u) * math.exp(-h / T)
            worst = max(worst, abs(f.getReal([1])[0] - y))
        assert worst < 1e-8, worst
    finally:
        f.terminate()
        f.freeInstance()


def test_master_runs_the_plant_as_model_exchange_within_1e_7_rad(native, native_controller):
    """The same plant through two integrators: fmi2DoStep's ETDRK4 and the master's CVode
    (relative tolerance 1e-10; measured: 1e-7 leaves 2.3e-6 rad, 1e-8 1.5e-8 rad, 1e-10
    1.1e-9 rad, which is what the co-simulation plant itself is off the exact solution)."""
    from cosim.studies.scenarios import run_scenario

    cs = run_scenario(native, native_controller, "cubic", 2, echo=None)
    me = run_scenario(native, native_controller, "cubic", 2, echo=None, interface="me")
    a = cs.result.recorder.column("plant.theta1")
    b = me.result.recorder.column("plant.theta1")
    assert me.result.status == "ok" and len(a) == len(b) == 1001
    assert max(abs(x - y) for x, y in zip(a, b)) < 1e-7
    assert me.metrics.max_error_deg == pytest.approx(cs.metrics.max_error_deg, abs=1e-5)
    step = run_scenario(native, native_controller, "step", 2, echo=None, interface="me")
    assert step.metrics.settling_time == pytest.approx(1.19, abs=0.005)  # the paper's figure
    assert step.metrics.peak_voltage == pytest.approx(12.09, abs=0.005)


def test_the_fmi3_plant_as_model_exchange_gives_the_fmi2_plants_numbers(native, native3,
                                                                       native_controller):
    """The same loop with the FMI 3.0 plant's Model Exchange interface: every recorded value
    equal to the FMI 2.0 plant's bit for bit (the same model and glue under both APIs, the
    same stepper), and so as close to the co-simulation plant."""
    from cosim.studies.scenarios import run_scenario

    for scenario in ("step", "cubic"):
        a = run_scenario(native, native_controller, scenario, 2, echo=None, interface="me")
        b = run_scenario(native3, native_controller, scenario, 2, echo=None, interface="me")
        assert a.result.status == b.result.status == "ok"
        ra, rb = a.result.recorder.rows, b.result.recorder.rows
        assert len(ra) == len(rb) == 1001 and ra.dtype.names == rb.dtype.names
        for name in ra.dtype.names:
            assert np.array_equal(ra[name], rb[name]), (scenario, name)


@pytest.mark.parametrize("plant", ["native", "native3"])
def test_cosim_run_takes_the_interface_from_the_fmu_or_the_option(plant, native_controller,
                                                                 tmp_path, capsys, request):
    from cosim import cli

    native = request.getfixturevalue(plant)
    base = ["run", "--no-reference", "--scenario", "step", "--plant", str(native),
            "--controller", str(native_controller), "--out", str(tmp_path)]
    assert cli.main(base + ["--interface", "me"]) == 0
    out = capsys.readouterr().out
    assert "ME where offered" in out and " ok " in out
    assert "1.19" in out


PROPORTIONAL = '''"""A proportional controller u = K*(r - y), for the Model Exchange loop test."""
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real


class PController(Fmi2Slave):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.y = 0.0
        self.K = 2.0
        self.r = 0.5
        self.register_variable(Real("y", causality=Fmi2Causality.input))
        self.register_variable(Real("u", causality=Fmi2Causality.output,
                                    getter=lambda: self.K * (self.r - self.y)))
        self.register_variable(Real("K", causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.fixed))
        self.register_variable(Real("r", causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.fixed))

    def do_step(self, current_time, step_size):
        return True
'''


def test_a_loop_with_a_model_exchange_fmu_written_apart_has_its_known_answer(lag, tmp_path):
    """FirstOrderLag (Model Exchange, from tests/host) under a proportional controller
    (co-simulation), coupled by the master: with u_k = K*(r - y_k) held over each step,
    y_{k+1} = a*y_k + (1 - a)*u_k, a = exp(-h/T): a geometric sequence."""
    from pythonfmu import FmuBuilder

    from cosim.master.connections import Connection
    from cosim.master.loop import Master
    from cosim.master.recording import Recorder
    from cosim.master.slaves import loaded

    script = tmp_path / "pcontroller.py"
    script.write_text(PROPORTIONAL)
    ctrl = Path(FmuBuilder.build_FMU(script, dest=tmp_path))
    conns = [Connection("lag", "y", "p", "y"), Connection("p", "u", "lag", "u")]
    with loaded({"lag": str(lag), "p": str(ctrl)}, echo=None) as slaves:
        assert slaves["lag"].interface == "me" and slaves["p"].interface == "cs"
        master = Master(slaves, conns, 0.01, 0.0, 2.0)
        result = master.run({"lag": ["y"], "p": ["u"]}, Recorder(["lag.y", "p.u"]))
    assert result.status == "ok", result.message
    T, h, K, r, y = 0.5, 0.01, 2.0, 0.5, 1.0
    a = math.exp(-h / T)
    expected = []
    for _ in range(201):
        expected.append(y)
        y = a * y + (1.0 - a) * K * (r - y)
    got = result.recorder.column("lag.y")
    assert len(got) == 201
    assert max(abs(g - e) for g, e in zip(got, expected)) < 1e-8  # CVode at rtol 1e-10
    assert got[-1] == pytest.approx(K * r / (1 + K), abs=1e-3)  # the loop's steady state
