"""The contract's bounds reach every FMU: modelDescription min/max, and the same answer,
status and words to every value a bound excludes (one generator, tests/contract_cases.py)."""

from __future__ import annotations

import math

import pytest
from contract_cases import (
    CONTROLLER_CASES,
    CONTROLLER_RULE_CASES,
    PLANT_CASES,
    PLANT_RULE_CASES,
    Case,
)
from fmpy import read_model_description
from fmpy.fmi1 import FMICallException

from cosim.master.fmi2 import Slave
from fmu_src.contract import CONTROLLER_VARIABLES, PLANT_VARIABLES


@pytest.mark.parametrize("which", ["plant", "controller", pytest.param("native", marks=pytest.mark.slow),
                                   pytest.param("native_controller", marks=pytest.mark.slow)])
def test_model_descriptions_declare_the_bounds(fmus, request, which):
    fmu = request.getfixturevalue(which) if which.startswith("native") else fmus[which]
    variables = CONTROLLER_VARIABLES if which.endswith("controller") else PLANT_VARIABLES
    md = {v.name: v for v in read_model_description(str(fmu)).modelVariables}
    for v in variables:
        declared = md[v.name]
        lo = None if declared.min is None else float(declared.min)
        hi = None if declared.max is None else float(declared.max)
        if v.codes is not None:
            assert (lo, hi) == (min(map(int, v.codes)), max(map(int, v.codes))), v.name
            assert all(f"{int(c)} = " in declared.description for c in v.codes), v.name
        elif v.bound is not None and v.bound.lower is not None:
            assert lo == v.bound.lower and hi is None, v.name
            strict = ">" if v.bound.lower_strict else ">="
            assert f"({strict} {v.bound.lower:g}" in declared.description, v.name
        else:
            assert lo is None and hi is None, v.name
    # the physics of docs/model.md, Parameters: these are > 0, those >= 0, g either sign
    for name in ("m1", "l1", "r1", "r2", "ra", "J", "L", "Ra", "Kt", "Kb"):
        assert float(md[name].min) == 0.0 and "(> 0)" in md[name].description
    for name in ("k_s1", "k_s2", "B", "m_slider"):
        assert float(md[name].min) == 0.0 and "(>= 0)" in md[name].description
    assert md["g"].min is None


def _exit_init(fmu: str, case: Case) -> tuple[int, Slave]:
    s = Slave(fmu, "x", None)
    s.set_start_values({case.name: case.value})
    s.fmu.setupExperiment(startTime=0.0)
    s.fmu.enterInitializationMode()
    try:
        s.fmu.exitInitializationMode()
    except FMICallException as exc:
        return exc.status, s
    return 0, s


def _check(fmu: str, case: Case, refused: int) -> None:
    status, s = _exit_init(fmu, case)
    try:
        if case.words is None:
            assert status == 0, s.messages()
            return
        assert status == refused
        expected = f"parameter {case.name} = {case.value!r} {case.words}"
        errors = [e.message for e in s.log if e.category == "logStatusError"]
        assert any(expected in m for m in errors), (expected, errors)
    finally:
        s.close()


# pythonfmu answers a refused exitInitializationMode with fmi2Fatal (it has no fmi2Error);
# the check is one generic code path over the contract, so one parameter per rule suffices
@pytest.mark.parametrize("case", PLANT_RULE_CASES, ids=[c.id for c in PLANT_RULE_CASES])
def test_python_plant_answers_each_rule(fmus, case):
    _check(str(fmus["plant"]), case, refused=4)


@pytest.mark.slow  # an instance per case (the plant's cases stay quick)
@pytest.mark.parametrize("case", CONTROLLER_RULE_CASES, ids=[c.id for c in CONTROLLER_RULE_CASES])
def test_python_controller_answers_each_rule(fmus, case):
    _check(str(fmus["controller"]), case, refused=4)


# the native plant is a second implementation of the checks: every parameter
@pytest.mark.slow
@pytest.mark.parametrize("case", PLANT_CASES, ids=[c.id for c in PLANT_CASES])
def test_native_plant_answers_every_parameter(native, case):
    _check(str(native), case, refused=3)


@pytest.mark.slow
@pytest.mark.parametrize("case", CONTROLLER_CASES, ids=[c.id for c in CONTROLLER_CASES])
def test_native_controller_answers_every_parameter(native_controller, case):
    _check(str(native_controller), case, refused=3)


@pytest.mark.slow
def test_cross_parameter_rule_and_outputs_in_initialization(fmus, native):
    """theta1_start beyond theta1_limit: the same words from both plants; outputs read in
    initialization mode with an invalid parameter are NaN, not a crash."""
    for fmu, refused in ((str(fmus["plant"]), 4), (str(native), 3)):
        s = Slave(fmu, "x", None)
        try:
            s.set_start_values({"theta1_start": 2.0, "theta1_limit": 1.0})
            s.fmu.setupExperiment(startTime=0.0)
            s.fmu.enterInitializationMode()
            with pytest.raises(FMICallException) as exc:
                s.fmu.exitInitializationMode()
            assert exc.value.status == refused
            assert any("parameter theta1_start = 2.0 rad is beyond theta1_limit = 1.0 rad" in e.message
                       for e in s.log)
        finally:
            s.close()
        s = Slave(fmu, "x", None)
        try:
            s.set_start_values({"r2": 0.0})
            s.fmu.setupExperiment(startTime=0.0)
            s.fmu.enterInitializationMode()
            assert math.isnan(s.fmu.getReal([s.vr("theta2")])[0])
        finally:
            s.close()
