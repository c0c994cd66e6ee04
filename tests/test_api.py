"""cosim.api: the Result's fields said in its docstring and in docs/cosimulation.md, its
figure titled by scenario and law with the changed parameters under it, and simulate's
`set` taking names without a role and values with a unit."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

from cosim import api
from cosim.studies import plots
from cosim.studies.metrics import Metrics
from cosim.studies.params import Change, Mismatch, RunParameters

ROOT = Path(__file__).resolve().parent.parent


@pytest.mark.parametrize("cls", [api.Result, Metrics])
def test_every_field_of_result_and_metrics_is_documented(cls):
    """A user's first guess `metrics.overshoot` fails: the real names are written where they
    look, in Result's docstring and in docs/cosimulation.md."""
    doc = (ROOT / "docs" / "cosimulation.md").read_text()
    for f in dataclasses.fields(cls):
        assert f"`{f.name}`" in api.Result.__doc__, f.name
        assert f"`{f.name}`" in doc, f.name


def _result(status: str = "ok") -> api.Result:
    t = np.linspace(0.0, 1.0, 11)
    data = np.zeros(len(t), dtype=[("time", "f8"), ("plant.theta1", "f8"), ("plant.E", "f8")])
    data["time"], data["plant.theta1"] = t, 1.0 - np.exp(-3.4 * t)
    changed = RunParameters({"plant": "P.fmu", "controller": "C.fmu"},
                            (Change("plant", "m1", 0.06, 0.05, "kg"),),
                            (Mismatch("m1", 0.06, 0.05, "kg"),))
    return api.Result(data, {"plant.theta1": "rad"}, None, status, scenario="step", law=2,
                      step_size=0.01, parameters=changed)


def test_plot_is_titled_by_scenario_and_law_with_the_changes_under_it(tmp_path, monkeypatch):
    seen = {}
    draw = plots.plot_run

    def spy(source, title, path, **kw):
        seen.update(title=title, subtitle=kw.get("subtitle"))
        return draw(source, title, path, **kw)

    monkeypatch.setattr(plots, "plot_run", spy)
    out = _result().plot(tmp_path / "r.png")
    assert out.stat().st_size > 0
    assert seen["title"] == "step: co-simulation 0.01 s, law 2"
    assert seen["subtitle"] == ("plant (P.fmu): m1 = 0.06 kg (default 0.05); model mismatch: "
                                "m1: plant 0.06 kg, controller 0.05 kg")
    assert _result("failed").title == "step: co-simulation 0.01 s, law 2 (failed)"


@pytest.mark.slow  # a 0.5 s co-simulation, with the FMUs loaded
def test_simulate_takes_names_without_role_and_units(fmus, tmp_path):
    r = api.simulate("step", fmus["plant"], fmus["controller"], stop_time=0.5,
                     set={"m1": 0.06, "step_amplitude": "30deg"}, out_dir=tmp_path)
    assert r.status == "ok" and (r.scenario, r.law) == ("step", 2)
    # the reference in use is the converted amplitude (1 ulp: 180/pi is rounded)
    assert r.data["controller.theta1_d"][-1] == pytest.approx(math.pi / 6, rel=2.3e-16)
    assert [(c.role, c.name) for c in r.parameters.changes] == [
        ("plant", "m1"), ("controller", "m1"), ("controller", "step_amplitude")]
    assert r.parameters.mismatches == ()
    side = json.loads((tmp_path / "step_law2.json").read_text())
    assert side["parameters"]["changed"]["plant"] == {
        "m1": {"value": 0.06, "default": 0.05, "unit": "kg"}}
