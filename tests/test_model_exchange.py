"""Model Exchange: the native plant offers it beside co-simulation, and the master
integrates Model Exchange FMUs (ours, and one written apart) between communication points."""

from __future__ import annotations

import math
import random
import shutil
import subprocess
import zipfile
from pathlib import Path

import pytest
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Model
from fmpy.validation import validate_fmu

from cosim.fmubuild import build_native
from cosim.model_exchange import ModelExchangeStepper
from fmu_src import model
from fmu_src.interface import PLANT_DERIVATIVES, PLANT_STATES

pytestmark = pytest.mark.skipif(shutil.which("cc") is None and shutil.which("gcc") is None,
                                reason="no C compiler")
HOST_DIR = Path(__file__).parent / "host"


@pytest.fixture(scope="module")
def native(fmus):
    return build_native(fmus["dir"])


@pytest.fixture(scope="module")
def lag(tmp_path_factory) -> Path:
    """FirstOrderLag.fmu: a Model Exchange FMU written apart from this project (C source and
    modelDescription in tests/host), dy/dt = (u - y)/T."""
    import fmpy

    d = tmp_path_factory.mktemp("lag")
    cc = shutil.which("cc") or shutil.which("gcc")
    lib = d / "FirstOrderLag.so"
    subprocess.run([cc, "-shared", "-fPIC", "-std=c99", "-O2",
                    f"-I{Path(fmpy.__file__).parent / 'c-code'}", "-o", str(lib),
                    str(HOST_DIR / "first_order_me.c")], check=True)
    fmu = d / "FirstOrderLag.fmu"
    with zipfile.ZipFile(fmu, "w") as z:
        z.write(HOST_DIR / "first_order_me.xml", "modelDescription.xml")
        z.write(lib, "binaries/linux64/FirstOrderLag.so")
    return fmu


def test_native_plant_describes_its_model_exchange_interface(native):
    assert validate_fmu(str(native)) == []
    md = read_model_description(str(native))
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


def test_fmpy_simulate_runs_the_native_plant_as_model_exchange(native, tmp_path):
    out = tmp_path / "me.csv"
    r = subprocess.run(["fmpy", "simulate", str(native), "--interface-type", "ModelExchange",
                        "--start-values", "E", "1.5", "--stop-time", "1", "--output-file",
                        str(out)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    assert len(out.read_text().splitlines()) > 10


def _me(fmu: Path, tmp: Path, name: str = "p") -> FMU2Model:
    md = read_model_description(str(fmu))
    f = FMU2Model(guid=md.guid, unzipDirectory=extract(str(fmu), str(tmp / name)),
                  modelIdentifier=md.modelExchange.modelIdentifier, instanceName=name)
    f.instantiate()
    return f


def test_derivatives_are_the_models_right_hand_side(native, tmp_path):
    """fmi2GetDerivatives at random states and voltages equals fmu_src.model's rhs bit for
    bit (the same equations in C and in Python)."""
    md = read_model_description(str(native))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    f = _me(native, tmp_path)
    rm = model.ReducedModel(model.FingerParameters())
    rng = random.Random(5)
    try:
        f.setupExperiment(startTime=0.0)
        f.enterInitializationMode()
        f.exitInitializationMode()
        f.newDiscreteStates()
        f.enterContinuousTimeMode()
        for _ in range(500):
            x = (rng.uniform(-2, 2), rng.uniform(-20, 20), rng.uniform(-0.5, 0.5))
            E = rng.uniform(-24, 24)
            f.setReal([vr["E"]], [E])
            f.setTime(rng.uniform(0, 10))
            f.setContinuousStates((ctypes_array(x)), 3)
            dx = f.getReal([vr[d.name] for d in PLANT_DERIVATIVES])
            assert tuple(dx) == rm.rhs(x, E)
    finally:
        f.terminate()
        f.freeInstance()


def ctypes_array(values):
    from fmpy.fmi2 import fmi2Real

    return (fmi2Real * len(values))(*values)


def test_model_exchange_calls_out_of_order_are_refused(native, tmp_path):
    f = _me(native, tmp_path)
    try:
        f.setupExperiment(startTime=0.0)
        f.enterInitializationMode()
        with pytest.raises(FMICallException) as exc:
            f.setTime(0.5)  # only in event and continuous-time mode
        assert exc.value.status == 3
        f.exitInitializationMode()  # now in event mode
        with pytest.raises(FMICallException) as exc:
            f.setContinuousStates(ctypes_array((0.0, 0.0, 0.0)), 3)  # only in continuous time
        assert exc.value.status == 3
        f.newDiscreteStates()
        f.enterContinuousTimeMode()
        with pytest.raises(FMICallException):
            f.newDiscreteStates()  # only in event mode
        f.setContinuousStates(ctypes_array((0.1, 0.0, 0.05)), 3)
        f.completedIntegratorStep()
    finally:
        f.terminate()
        f.freeInstance()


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


@pytest.fixture(scope="module")
def native_controller(fmus):
    from cosim.fmubuild import NATIVE_CONTROLLER_NAME

    return build_native(fmus["dir"], name=NATIVE_CONTROLLER_NAME)


def test_master_runs_the_plant_as_model_exchange_within_1e_7_rad(native, native_controller):
    """The same plant through two integrators: fmi2DoStep's ETDRK4 and the master's CVode
    (relative tolerance 1e-10; measured: 1e-7 leaves 2.3e-6 rad, 1e-8 1.5e-8 rad, 1e-10
    1.1e-9 rad, which is what the co-simulation plant itself is off the exact solution)."""
    from cosim.scenarios import run_scenario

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


def test_cosim_run_takes_the_interface_from_the_fmu_or_the_option(native, native_controller,
                                                                 tmp_path, capsys):
    from cosim import cli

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

    from cosim.connections import Connection
    from cosim.master import Master, loaded
    from cosim.recording import Recorder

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
