"""Integration tests: real FMUs built with pythonfmu, run by fmpy through our master."""

from __future__ import annotations

import csv
import json
import math
import random
import shutil
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.validation import validate_fmu
from scipy.integrate import solve_ivp

from cosim import cli
from cosim.master.connections import AlgebraicLoopError, Connection, evaluation_order
from cosim.master.fmi2 import Slave
from cosim.studies import monolithic
from cosim.studies.scenarios import run_scenario
from fmu_src import model


@pytest.mark.parametrize("which", ["plant", "controller"])
def test_fmus_validate_with_zero_problems(fmus, which):
    assert validate_fmu(str(fmus[which])) == []


@pytest.mark.slow  # fmutool in a subprocess
@pytest.mark.skipif(shutil.which("fmutool") is None, reason="fmu-manipulation-toolbox missing")
@pytest.mark.parametrize("which", ["plant", "controller"])
def test_fmu_manipulation_toolbox_check_is_clean(fmus, which):
    import subprocess

    r = subprocess.run(["fmutool", "-input", str(fmus[which]), "-check"], capture_output=True,
                       text=True, timeout=120)
    out = r.stdout + r.stderr
    assert r.returncode == 0, out
    assert "No semantic error" in out and "ERROR" not in out


def test_model_descriptions_tell_units_descriptions_and_dependencies(fmus):
    plant = read_model_description(str(fmus["plant"]))
    ctrl = read_model_description(str(fmus["controller"]))
    for md in (plant, ctrl):
        assert md.defaultExperiment.stepSize == "0.01" or float(md.defaultExperiment.stepSize) == 0.01
        units = {u.name: u for u in md.unitDefinitions}
        assert [d.name for d in units["rad"].displayUnits] == ["deg"]
        for v in md.modelVariables:
            assert v.description, v.name
            if v.type == "Real":
                assert v.unit in units, v.name
            if v.causality == "parameter":
                assert v.variability in ("fixed", "tunable"), v.name
    # plant outputs: no direct feedthrough
    assert {u.variable.name for u in plant.outputs} == {
        "theta1", "omega1", "tau_a", "theta2", "current", "tendon_tension", "slider_x"}
    assert all(u.dependencies == [] for u in plant.outputs)
    # controller E depends on its inputs
    E = next(u for u in ctrl.outputs if u.variable.name == "E")
    assert {"theta1", "omega1", "tau_a"} <= {d.name for d in E.dependencies}


def test_each_fmu_bundles_its_model_under_a_unique_module_name(fmus):
    tops = []
    for which in ("plant", "controller"):
        with zipfile.ZipFile(fmus[which]) as z:
            names = {n.split("/")[1] for n in z.namelist()
                     if n.startswith("resources/") and n.count("/") >= 2}
            names.discard("pythonfmu")
            tops.append(names)
    assert len(tops[0]) == 1 and len(tops[1]) == 1 and tops[0] != tops[1]


def test_call_order_follows_declared_dependencies(fmus):
    slaves = {"plant": Slave(str(fmus["plant"]), "plant", None),
              "controller": Slave(str(fmus["controller"]), "controller", None)}
    try:
        feed = {k: s.feedthrough() for k, s in slaves.items()}
        conns = [Connection("controller", "E", "plant", "E"),
                 Connection("plant", "theta1", "controller", "theta1"),
                 Connection("plant", "omega1", "controller", "omega1"),
                 Connection("plant", "tau_a", "controller", "tau_a")]
        order = evaluation_order(conns, feed)
        assert order[-1] == conns[0]  # E is read after the sensors are set
        # a plant with feedthrough E -> theta1 would close an algebraic loop
        feed["plant"]["theta1"] = {"E"}
        with pytest.raises(AlgebraicLoopError):
            evaluation_order(conns, feed)
    finally:
        for s in slaves.values():
            s.close()


@pytest.mark.slow  # 1000 DOP853 steps at rtol 1e-12
def test_plant_fmu_matches_tight_reference_integration(fmus):
    """The plant FMU alone under a varying held voltage vs DOP853 (rtol 1e-12), 10 s."""
    s = Slave(str(fmus["plant"]), "plant", None)
    rm = model.ReducedModel(model.FingerParameters())
    try:
        f = s.fmu
        f.setupExperiment(startTime=0.0)
        f.enterInitializationMode()
        f.exitInitializationMode()
        vE, vth = s.vr("E"), s.vr("theta1")
        rng = random.Random(2)
        x = (0.0, 0.0, rm.equilibrium_torque(0.0))
        E0 = rm.voltage_for_torque(x[2], 0.0)
        worst = 0.0
        for k in range(1000):
            E = E0 + 0.8 * math.sin(1.1 * k * 0.01) + rng.uniform(-0.4, 0.4)
            f.setReal([vE], [E])
            f.doStep(k * 0.01, 0.01)
            sol = solve_ivp(lambda _t, y, E=E: rm.rhs(y, E), (0, 0.01), x, method="DOP853",
                            rtol=1e-12, atol=1e-14)
            x = tuple(sol.y[:, -1])
            worst = max(worst, abs(f.getReal([vth])[0] - x[0]))
        assert worst < 1e-8
    finally:
        s.close()


@pytest.fixture(scope="module")
def step_run(fmus, tmp_path_factory):
    return run_scenario(fmus["plant"], fmus["controller"], "step", 2,
                        out_dir=tmp_path_factory.mktemp("step"), echo=None)


@pytest.fixture(scope="module")
def cubic_run(fmus, tmp_path_factory):
    return run_scenario(fmus["plant"], fmus["controller"], "cubic", 2,
                        out_dir=tmp_path_factory.mktemp("cubic"), echo=None)


def test_step_scenario_meets_the_paper(step_run):
    m = step_run.metrics
    assert step_run.result.status == "ok"
    assert m.settling_time is not None and m.settling_time <= 1.5
    assert m.overshoot_deg <= 0.05
    assert m.peak_voltage <= 24.0


def test_cubic_scenario_meets_the_paper(cubic_run):
    assert cubic_run.result.status == "ok"
    assert cubic_run.metrics.max_error_deg <= 0.01


@pytest.mark.slow  # 1000 DOP853 steps
def test_cosim_matches_monolithic_zoh_reference(cubic_run):
    """Same loop, plant integrated by DOP853 instead of the FMU's ETDRK4: 1e-7 rad apart."""
    rec = cubic_run.result.recorder
    ref = monolithic.sampled(
        monolithic.Setup(reference=model.ReferenceSettings(kind=model.REFERENCE_CUBIC)),
        0.01, 10.0, rtol=1e-10, atol=1e-12)
    theta = np.array(rec.column("plant.theta1"))
    assert len(theta) == len(ref.theta1) == 1001
    assert np.max(np.abs(theta - ref.theta1)) < 1e-7


def test_recorded_csv_holds_connected_and_monitoring_variables(step_run):
    with open(step_run.csv) as f:
        rows = list(csv.reader(f))
    head = rows[0]  # each name with the unit its FMU declares
    for name in ("time [s]", "plant.theta1 [rad]", "plant.omega1 [rad/s]", "plant.tau_a [N.m]",
                 "plant.E [V]", "controller.E [V]", "controller.theta1_d [rad]",
                 "controller.e [rad]", "controller.s [rad/s]", "controller.eta [N.m]",
                 "controller.x3d [N.m]", "plant.tendon_tension [N]"):
        assert name in head
    assert len(rows) == 1002
    t = [float(r[0]) for r in rows[1:]]
    assert t[-1] == 10.0 and t[1] == 0.01 and t[500] == 500 * 0.01


@pytest.mark.slow  # cosim run
def test_law1_sampled_stops_with_message_and_partial_results(fmus, tmp_path, capsys):
    out = tmp_path / "law1"
    rc = cli.main(["run", "--scenario", "step", "--law", "1", "--no-reference",
                   "--plant", str(fmus["plant"]), "--controller", str(fmus["controller"]),
                   "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 1
    assert "joint limit reached" in err and "Partial results" in err
    with open(out / "step_law1.csv") as f:
        rows = list(csv.reader(f))
    assert 2 < len(rows) < 100  # some rows, written before the failure


def _renamed_plant(src, dst, renames):
    """A copy of the plant FMU whose ports are named otherwise, as another tool might."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w", zipfile.ZIP_DEFLATED) as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename == "modelDescription.xml":
                text = data.decode()
                for old, new in renames.items():
                    text = text.replace(f'name="{old}"', f'name="{new}"')
                data = text.encode()
            zout.writestr(item, data)


@pytest.mark.slow  # cosim run
def test_name_map_runs_a_plant_named_otherwise(fmus, tmp_path, step_run):
    renames = {"theta1": "q_prox", "omega1": "dq_prox", "tau_a": "motor.torque", "E": "u_volt"}
    other = tmp_path / "OtherPlant.fmu"
    _renamed_plant(fmus["plant"], other, renames)
    assert validate_fmu(str(other)) == []
    mapping = tmp_path / "map.json"
    mapping.write_text(json.dumps({"plant": renames}))
    run = run_scenario(other, fmus["controller"], "step", 2, name_map=mapping, echo=None)
    assert run.result.status == "ok"
    assert run.result.recorder.column("plant.theta1") == step_run.result.recorder.column(
        "plant.theta1")
    # without the map the contract names are missing and the error names one
    with pytest.raises(KeyError, match="theta1"):
        run_scenario(other, fmus["controller"], "step", 2, echo=None)


def test_jacobi_scheme_adds_one_step_of_delay(fmus):
    gs = run_scenario(fmus["plant"], fmus["controller"], "step", 2, stop_time=0.5, echo=None)
    jac = run_scenario(fmus["plant"], fmus["controller"], "step", 2, stop_time=0.5,
                       scheme="jacobi", echo=None)
    E_gs = gs.result.recorder.column("controller.E")
    E_plant_jac = jac.result.recorder.column("plant.E")
    # at t_k the plant holds the E the controller computed at t_(k-1)
    E_ctrl_jac = jac.result.recorder.column("controller.E")
    assert E_plant_jac[1:6] == E_ctrl_jac[0:5]
    assert gs.result.recorder.column("plant.E") == E_gs


@pytest.mark.slow  # a pythonfmu build
def test_cli_builds_missing_fmus(tmp_path, capsys):
    build = tmp_path / "b"
    rc = cli.main(["run", "--scenario", "step", "--stop-time", "0.1", "--no-reference",
                   "--build-dir", str(build), "--out", str(tmp_path / "r")])
    assert rc == 0
    assert (build / "FingerPlant.fmu").is_file() and (tmp_path / "r" / "step_law2.png").is_file()
    assert "t_settle" in capsys.readouterr().out
    shutil.rmtree(build)


def _same_description(a: Path, b: Path) -> bool:
    with zipfile.ZipFile(a) as za, zipfile.ZipFile(b) as zb:
        return za.read("modelDescription.xml") == zb.read("modelDescription.xml")


@pytest.mark.slow  # builds both pythonfmu FMUs again
def test_builds_are_reproducible(fmus, tmp_path):
    """The GUID follows from the sources, and no build time is written: two builds of the
    same sources give byte-identical modelDescriptions."""
    from cosim.build.python_fmus import build_all

    again = build_all(tmp_path)
    for first, second in zip((fmus["plant"], fmus["controller"]), again, strict=True):
        assert _same_description(first, second), first.name


@pytest.mark.slow  # compiles the native plant twice
def test_native_builds_are_reproducible(cc, tmp_path):
    from cosim.build.native import build_native

    one, two = build_native(tmp_path / "n1", cc), build_native(tmp_path / "n2", cc)
    assert _same_description(one, two)
    with zipfile.ZipFile(one) as a:
        assert b'guid="{' in a.read("modelDescription.xml")
