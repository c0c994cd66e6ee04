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
