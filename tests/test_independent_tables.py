"""The contract against tables written here, apart from it: units, bounds, start limits, substeps.

Each table below is written from the physics (SI definitions, which quantities must be
positive), not read from fmu_src, so that a slip in the contract (a wrong exponent in a
unit, a bound loosened from > 0 to >= 0) is caught where a test that reads the contract
back would agree with it. Plus two checks of rules the contract cannot state: theta1_start
is limited in magnitude (both signs), and the integrator takes the fewest substeps of at
most MAX_SUBSTEP, at communication steps that are not a multiple of it too.
"""

from __future__ import annotations

import math
import re

import pytest
from fmpy.fmi1 import FMICallException

from cosim.master.fmi2 import Slave
from fmu_src import model
from fmu_src.contract import CONTROLLER_VARIABLES, PLANT_VARIABLES, UNITS

# SI base units (and rad) of each unit symbol used, from their definitions
_N = {"kg": 1, "m": 1, "s": -2}  # newton = kg·m/s²
_V = {"kg": 1, "m": 2, "s": -3, "A": -1}  # volt = W/A = N·m/(s·A)
_ATOMS: dict[str, dict[str, int]] = {
    "m": {"m": 1}, "kg": {"kg": 1}, "s": {"s": 1}, "A": {"A": 1}, "rad": {"rad": 1},
    "N": _N, "V": _V,
    "H": {**_V, "s": _V["s"] + 1, "A": _V["A"] - 1},  # henry = V·s/A
    "Ohm": {**_V, "A": _V["A"] - 1},  # ohm = V/A
}
# display units: the factor that turns the SI value into the shown one
_DISPLAY = {"deg": 180.0 / math.pi, "mm": 1e3, "g": 1e3, "mH": 1e3}


def _exponents(unit: str) -> dict[str, int]:
    """SI exponents of a unit written as FMI writes it: atoms joined by '.', one '/', a
    trailing digit a power ("N.m.s/rad", "rad/s2", "1/s")."""
    total: dict[str, int] = {}
    num, _, den = unit.partition("/")
    for sign, part in ((1, num), (-1, den)):
        for token in filter(None, part.split(".")):
            if token == "1":
                continue
            atom, power = re.fullmatch(r"([A-Za-z]+?)(\d*)", token).groups()
            for base, e in _ATOMS[atom].items():
                total[base] = total.get(base, 0) + sign * int(power or 1) * e
    return {b: e for b, e in total.items() if e}


def test_every_unit_is_its_si_definition():
    used = {v.unit for v in PLANT_VARIABLES + CONTROLLER_VARIABLES if v.unit}
    assert used <= set(UNITS)
    for unit, (exponents, shown) in UNITS.items():
        assert exponents == _exponents(unit), unit
        for name, factor in shown:
            prefix, _, rest = name.partition("/")
            # the shown unit is the SI one with its first atom replaced: deg/s for rad/s
            assert unit.partition("/")[2] == rest, (unit, name)
            assert factor == pytest.approx(_DISPLAY[prefix], rel=1e-15), (unit, name)


# Which parameters must be > 0, >= 0 or only finite, by what they are
_POSITIVE = {"m1", "m2", "l1", "l2", "r1", "r2", "ra", "J",  # masses, lengths, inertia
             "L", "Ra", "Kt", "Kb",  # the motor's electrics
             "lambda", "k1", "k2", "Ts", "E_max",  # gains and rates, sample time, limit
             "theta1_limit"}  # a bound on |theta1|
_NONNEGATIVE = {"B", "m_slider", "k_s1", "k_s2"}  # no damping, slider or spring is a case
_FINITE = {"g",  # either sign: the finger's orientation
           "theta1_start", "omega1_start", "step_amplitude", "step_time", "cubic_a2", "cubic_a3"}
_CODES = {"law", "reference"}  # enumerations
_FLAGS = {"start_at_equilibrium"}


@pytest.mark.parametrize("variables", [PLANT_VARIABLES, CONTROLLER_VARIABLES],
                         ids=["plant", "controller"])
def test_every_parameter_bound_is_the_physics_table(variables):
    parameters = {v.name: v for v in variables if v.causality == "parameter"}
    assert set(parameters) <= _POSITIVE | _NONNEGATIVE | _FINITE | _CODES | _FLAGS
    for name, v in parameters.items():
        if name in _POSITIVE | _NONNEGATIVE:
            assert v.bound is not None and v.bound.lower == 0.0 and v.bound.upper is None, name
            assert v.bound.lower_strict == (name in _POSITIVE), name
            assert v.bound.allow_inf == (name == "theta1_limit"), name
        elif name in _FINITE:
            assert v.bound is not None and v.bound.lower is None and v.bound.upper is None, name
            assert not v.bound.allow_inf, name
        elif name in _CODES:
            assert v.codes is not None and v.type == "Integer", name
        else:
            assert v.type == "Boolean" and v.bound is None, name


# --- theta1_start is limited in magnitude -------------------------------------------------

def _exit_status(fmu: str, start_values: dict[str, float]) -> tuple[int, str]:
    s = Slave(fmu, "p", None)
    try:
        s.set_start_values(start_values)
        s.fmu.setupExperiment(startTime=0.0)
        s.fmu.enterInitializationMode()
        try:
            s.fmu.exitInitializationMode()
        except FMICallException as exc:
            return exc.status, s.messages()
        return 0, s.messages()
    finally:
        s.close()


@pytest.mark.parametrize("which", ["python", "native"])
@pytest.mark.parametrize("start", [-2.0, 2.0])
def test_theta1_start_beyond_the_limit_is_refused_either_side(fmus, request, which, start):
    fmu = str(request.getfixturevalue("native") if which == "native" else fmus["plant"])
    status, messages = _exit_status(fmu, {"theta1_start": start, "theta1_limit": 1.5})
    assert status >= 3, messages  # fmi2Error (native) or fmi2Fatal (pythonfmu)
    assert f"parameter theta1_start = {start!r} rad is beyond theta1_limit = 1.5 rad" in messages
    status, messages = _exit_status(fmu, {"theta1_start": start / 2, "theta1_limit": 1.5})
    assert status == 0, messages


# --- substeps ----------------------------------------------------------------------------


def test_the_integrator_takes_the_fewest_substeps_of_at_most_max_substep():
    it = model.HeldVoltageIntegrator(model.ReducedModel(model.FingerParameters()))
    for h in (1e-4, 0.004, 0.005, 0.0051, 0.0099, 0.01, 0.012, 0.0149, 0.015, 0.1, 0.123):
        n = it.substeps(h)
        assert h / n <= model.MAX_SUBSTEP * (1 + 1e-9), (h, n)
        assert n == 1 or h / (n - 1) > model.MAX_SUBSTEP, (h, n)


@pytest.mark.parametrize("h", [0.012, 0.0073])
def test_python_and_natives_agree_at_steps_not_a_multiple_of_the_substep(fmus, native, h):
    """At h = 0.012 s (3 substeps of 4 ms) and 0.0073 s (2 of 3.65 ms), as at 0.01 s: the
    native plant's outputs equal the Python plant's bit for bit over 200 steps of a voltage
    that changes every step."""
    rows = {}
    for which, fmu in (("python", fmus["plant"]), ("native", native)):
        s = Slave(str(fmu), "p", None)
        try:
            s.fmu.setupExperiment(startTime=0.0)
            s.fmu.enterInitializationMode()
            s.fmu.exitInitializationMode()
            vrs = [s.vr(n) for n in ("theta1", "omega1", "tau_a", "current")]
            out = []
            for k in range(200):
                s.fmu.setReal([s.vr("E")], [4.0 + 2.0 * math.sin(0.05 * k)])
                s.fmu.doStep(k * h, h)
                out.append(tuple(s.fmu.getReal(vrs)))
            rows[which] = out
        finally:
            s.close()
    assert rows["native"] == rows["python"]


@pytest.mark.parametrize("which", ["python", "native"])
def test_slider_and_distal_angle_follow_the_tendon_geometry(fmus, request, which):
    """x = r1·theta1 (the slider moves with the proximal pulley, not the motor's: eq. 11)
    and theta2 = (r1/r2)·theta1 (eq. 3), checked with r1, r2 and ra all different, where
    the defaults (r1 = ra) would hide a mix-up."""
    fmu = str(request.getfixturevalue("native") if which == "native" else fmus["plant"])
    r1, r2, ra = 0.012, 0.006, 0.008  # m
    s = Slave(fmu, "p", None)
    try:
        s.set_start_values({"r1": r1, "r2": r2, "ra": ra, "theta1_start": 0.3})
        s.fmu.setupExperiment(startTime=0.0)
        s.fmu.enterInitializationMode()
        s.fmu.exitInitializationMode()
        vrs = [s.vr(n) for n in ("theta1", "theta2", "slider_x")]
        seen = set()
        for k in range(50):
            s.fmu.setReal([s.vr("E")], [3.0])
            s.fmu.doStep(k * 0.01, 0.01)
            th1, th2, x = s.fmu.getReal(vrs)
            assert x == pytest.approx(r1 * th1, rel=1e-15), (k, x, th1)
            assert th2 == pytest.approx(r1 / r2 * th1, rel=1e-15), (k, th2, th1)
            seen.add(round(th1, 6))
        assert len(seen) > 40  # the finger moves
    finally:
        s.close()
