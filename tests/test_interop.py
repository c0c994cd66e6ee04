"""A second, independent master (libcosim, FMI Library based) and SSP packages."""

from __future__ import annotations

import csv

import pytest
from fmpy import read_model_description

from cosim import cli
from cosim.studies.scenarios import run_scenario, start_values
from cosim.studies.ssp import export_ssp

libcosim = pytest.importorskip("libcosimpy")

from libcosimpy.CosimExecution import CosimExecution  # noqa: E402
from libcosimpy.CosimLogging import CosimLogLevel, log_output_level  # noqa: E402
from libcosimpy.CosimObserver import CosimObserver  # noqa: E402
from libcosimpy.CosimSlave import CosimLocalSlave  # noqa: E402

log_output_level(CosimLogLevel.ERROR)
STEPS = 200  # 2 s of the cubic
TOL = 1e-12  # rad: same FMUs, same order; libcosim passes time in ns, 1e-16 apart


def _libcosim_theta(execution, plant_index, theta_vr):
    obs = CosimObserver.create_last_value()
    execution.add_observer(obs)
    out = []
    for _ in range(STEPS):
        execution.step()
        out.append(obs.last_real_values(plant_index, [theta_vr])[0])
    return out


def _jacobi(fmus):
    rec = run_scenario(fmus["plant"], fmus["controller"], "cubic", 2, stop_time=STEPS * 0.01,
                       scheme="jacobi", echo=None).result.recorder
    return rec.column("plant.theta1")[1:]  # libcosim observes after each step


@pytest.mark.slow  # libcosim run
def test_libcosim_matches_our_jacobi_run(fmus):
    vp = {v.name: v.valueReference for v in read_model_description(str(fmus["plant"])).modelVariables}
    vc = {v.name: v.valueReference
          for v in read_model_description(str(fmus["controller"])).modelVariables}
    ex = CosimExecution.from_step_size(step_size=10_000_000)  # ns
    ip = ex.add_local_slave(CosimLocalSlave(fmu_path=str(fmus["plant"]), instance_name="plant"))
    ic = ex.add_local_slave(CosimLocalSlave(fmu_path=str(fmus["controller"]),
                                            instance_name="controller"))
    ex.integer_initial_value(ic, vc["law"], 2)
    ex.integer_initial_value(ic, vc["reference"], 2)
    for n in ("theta1", "omega1", "tau_a"):
        ex.connect_real_variables(ip, vp[n], ic, vc[n])
    ex.connect_real_variables(ic, vc["E"], ip, vp["E"])
    theirs = _libcosim_theta(ex, ip, vp["theta1"])
    ours = _jacobi(fmus)
    assert max(abs(a - b) for a, b in zip(theirs, ours)) <= TOL
    assert abs(ours[-1]) > 0.05  # the loop really moved


@pytest.fixture(scope="module")
def ssp(fmus, tmp_path_factory):
    return export_ssp(fmus["plant"], fmus["controller"],
                      tmp_path_factory.mktemp("ssp") / "FingerLoop.ssp",
                      start_values("cubic", 2, None))


def test_fmpy_reads_and_validates_the_ssp(ssp):
    from fmpy.ssp.ssd import read_ssd

    ssd = read_ssd(str(ssp), validate=True)
    system = ssd.system
    assert sorted(e.name for e in system.elements) == ["controller", "plant"]
    assert len(system.connections) == 4
    ctrl = next(e for e in system.elements if e.name == "controller")
    values = {p.name: p.value for b in ctrl.parameterBindings for s in b.parameterValues
              for p in s.parameters}
    assert int(values["reference"]) == 2 and int(values["law"]) == 2
    assert float(values["k1"]) == 28.0


@pytest.mark.slow  # libcosim run
def test_libcosim_runs_the_ssp_like_our_jacobi_run(fmus, ssp):
    ex = CosimExecution.from_ssp_file(str(ssp))
    ip = ex.slave_index_from_instance_name("plant")
    vp = {v.name: v.valueReference for v in read_model_description(str(fmus["plant"])).modelVariables}
    theirs = _libcosim_theta(ex, ip, vp["theta1"])
    assert max(abs(a - b) for a, b in zip(theirs, _jacobi(fmus))) <= TOL


@pytest.mark.slow  # cosim run of an SSP package
def test_cosim_run_ssp_equals_the_direct_run(fmus, ssp, tmp_path, capsys):
    assert cli.main(["run", "--ssp", str(ssp), "--out", str(tmp_path)]) == 0
    assert "FingerLoop.ssp: cosim" in capsys.readouterr().out
    with open(tmp_path / "FingerLoop.csv") as f:
        rows = list(csv.DictReader(f))
    direct = run_scenario(fmus["plant"], fmus["controller"], "cubic", 2, echo=None)
    assert [float(r["plant.theta1 [rad]"]) for r in rows] == direct.result.recorder.column("plant.theta1")
