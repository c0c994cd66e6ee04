"""The master's CVode Jacobian callback (cosim.master.model_exchange): an exception raised
inside it cannot cross into C, so the callback keeps it and answers -1, and the step raises
that same exception once CVode has returned; the native plant's partial derivatives name
every output of the contract (a compile-time check in finger_plant.c)."""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Model

from cosim.master.model_exchange import ModelExchangeStepper

pytestmark = pytest.mark.slow  # the native plant (natives: tests/conftest.py), a C compile


def _stepper(fmu: Path, tmp: Path) -> tuple[FMU2Model, ModelExchangeStepper]:
    """The native FMI 2.0 plant as Model Exchange, initialized, in continuous-time mode,
    CVode with the FMU's Jacobian."""
    md = read_model_description(str(fmu))
    f = FMU2Model(guid=md.guid, unzipDirectory=extract(str(fmu), str(tmp / "p")),
                  modelIdentifier=md.modelExchange.modelIdentifier, instanceName="p")
    f.instantiate()
    f.setupExperiment(startTime=0.0)
    f.enterInitializationMode()
    f.exitInitializationMode()
    me = ModelExchangeStepper(f, md, "p", jacobian=True)
    me.enter_continuous_time(0.0)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    f.setReal([vr["E"]], [1.0])  # a held voltage: the states move, CVode iterates
    return f, me


def _close(f: FMU2Model) -> None:
    f.terminate()
    f.freeInstance()


def test_the_callback_is_called_and_the_step_ends(native, tmp_path):
    """Without a fault the Jacobian is taken (the raising test below is then no accident)."""
    f, me = _stepper(native, tmp_path)
    try:
        me.stepper()(0.0, 0.01)
        assert me.jacobian_calls > 0 and me.jacobian_error is None
    finally:
        _close(f)


@pytest.mark.parametrize("error", [ValueError("seeded fault in the directional derivative"),
                                   FMICallException(function="fmi2GetDirectionalDerivative",
                                                    status=3)],
                         ids=["ValueError", "FMICallException"])
def test_an_exception_in_the_callback_ends_the_step_with_itself(native, tmp_path, monkeypatch,
                                                                error):
    """The FMU call raises: step() raises that exception (not CVode's failure, nor a status
    ctypes made up), once: the stepper does not keep it for the next step."""
    f, me = _stepper(native, tmp_path)

    def broken(*args, **kwargs):
        raise error

    try:
        monkeypatch.setattr(f, "getDirectionalDerivative", broken)
        with pytest.raises(type(error)) as caught:
            me.stepper()(0.0, 0.01)
        assert caught.value is error
        assert me.jacobian_error is None and me.jacobian_calls == 0
    finally:
        _close(f)


def test_a_plant_output_count_other_than_finger_outputs_does_not_compile(cc, tmp_path):
    """config.h's N_OUTPUTS is checked against FINGER_OUTPUTS: the staged sources compile
    as written (syntax only), and not with one output more."""
    from cosim.build.native import NATIVE_FMUS, NATIVE_NAME, stage_native_sources

    spec = NATIVE_FMUS[NATIVE_NAME]
    stage_native_sources(tmp_path, spec.variables, "{token}", spec.data_header, spec,
                         spec.model_exchange)
    command = [cc, "-std=c99", "-fsyntax-only", f"-I{tmp_path}", str(tmp_path / "finger_plant.c")]
    assert subprocess.run(command, capture_output=True, text=True).returncode == 0
    config = tmp_path / "config.h"
    text = config.read_text()
    (line,) = [ln for ln in text.splitlines() if ln.startswith("#define N_OUTPUTS ")]
    config.write_text(text.replace(line, f"#define N_OUTPUTS {int(line.split()[2]) + 1}"))
    proc = subprocess.run(command, capture_output=True, text=True)
    assert proc.returncode != 0 and "finger_outputs_are_the_contracts" in proc.stderr
