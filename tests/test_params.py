"""Parameters in one place: `cosim params` on every FMU and on a foreign one, `--set`
without a role (the plant and the controller's model of it alike), unit suffixes, the
words of a bad --set, and what every run says it changed (table header, JSON sidecar,
figure subtitle), checked against values written here, docs/model.md and the plain model."""

from __future__ import annotations

import csv
import io
import json
import math
import re
import zipfile
from pathlib import Path

import numpy as np
import pytest

from cosim import cli
from cosim.studies import monolithic
from cosim.studies.overrides import SettingError, check_sets
from cosim.studies.params import fmu_parameters, run_parameters
from fmu_src import model

ROOT = Path(__file__).resolve().parent.parent
PLANTS = ("FingerPlant", "FingerPlant3", "FingerPlantNative", "FingerPlantNative3")
CONTROLLERS = ("BacksteppingController", "BacksteppingController3",
               "BacksteppingControllerNative", "BacksteppingControllerNative3")
# written out here, apart from the contract: every parameter of each FMU, in order
PLANT_NAMES = ("m1 m2 l1 l2 r1 r2 ra J B m_slider k_s1 k_s2 g L Ra Kt Kb theta1_start "
               "omega1_start start_at_equilibrium theta1_limit").split()
CONTROLLER_NAMES = ("lambda k1 k2 m1 m2 l1 l2 r1 r2 ra J B m_slider k_s1 k_s2 g L Ra Kt Kb law "
                    "Ts E_max reference step_amplitude step_time cubic_a2 cubic_a3").split()

FOREIGN_XML = """<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="Pendulum"
  guid="{8c4e810f-3df3-4a00-8276-176fa3c9f000}" description="a pendulum of another tool">
  <CoSimulation modelIdentifier="Pendulum"/>
  <UnitDefinitions>
    <Unit name="rad"><BaseUnit rad="1"/><DisplayUnit name="deg" factor="57.29577951308232"/></Unit>
    <Unit name="kg"><BaseUnit kg="1"/><DisplayUnit name="g" factor="1000"/></Unit>
  </UnitDefinitions>
  <ModelVariables>
    <ScalarVariable name="mass" valueReference="1" causality="parameter" variability="fixed"
      description="bob mass"><Real start="0.5" unit="kg" min="0.01" max="10"/></ScalarVariable>
    <ScalarVariable name="phi0" valueReference="2" causality="parameter" variability="fixed"
      description="initial angle"><Real start="0.1" unit="rad"/></ScalarVariable>
    <ScalarVariable name="phi" valueReference="3" causality="output" variability="continuous"
      initial="calculated"><Real unit="rad"/></ScalarVariable>
  </ModelVariables>
  <ModelStructure><Outputs><Unknown index="3"/></Outputs></ModelStructure>
</fmiModelDescription>
"""


@pytest.fixture
def foreign(tmp_path) -> Path:
    """An FMU of another contract: only its modelDescription (all that is read here)."""
    path = tmp_path / "Pendulum.fmu"
    with zipfile.ZipFile(path, "w") as z:
        z.writestr("modelDescription.xml", FOREIGN_XML)
    return path


def _pair(fmus) -> dict[str, Path]:
    return {"plant": fmus["plant"], "controller": fmus["controller"]}


# --- where the defaults come from ---------------------------------------------------------


def _model_md_sources() -> dict[str, str]:
    """FMI name -> source cell of docs/model.md's Parameters table."""
    out = {}
    for line in (ROOT / "docs" / "model.md").read_text().splitlines():
        cells = [c.strip() for c in re.split(r"(?<!\\)\|", line)[1:-1]]  # '\|' is in a cell
        if len(cells) == 5 and re.fullmatch(r"`\w+`", cells[0]):
            out[cells[0].strip("`")] = cells[4]
    return out


def test_sources_say_paper_or_assumed_as_docs_model_md_does(fmus):
    """Each parameter's source in `cosim params` is of the kind docs/model.md's table
    gives it, written apart: 'paper' for the paper's values, 'assumed' for assumptions,
    'the project' for this project's own settings; both FMUs list all 49."""
    doc = _model_md_sources()
    listed = fmu_parameters("plant", fmus["plant"]) + fmu_parameters("controller", fmus["controller"])
    assert len(listed) == 21 + 28
    kinds = ("paper", "assumed", "the project")
    for p in listed:
        kind = next(k for k in kinds if p.source.startswith(k))
        assert doc[p.name].startswith(kind), (p.name, p.source, doc[p.name])
    by_name = {p.name: p for p in listed if p.role == "plant"}
    assert by_name["m1"].source == "paper, Section IV" and by_name["r1"].source.startswith("assumed")


@pytest.mark.parametrize("name", PLANTS + CONTROLLERS)
def test_cosim_params_lists_every_parameter_of_each_fmu(fmu_named, name, capsys):
    """JSON of `cosim params` for each of the eight FMUs: the parameters named here, in
    order, with the paper's values, units, bounds and sources (values written out here)."""
    path = fmu_named(name)
    role = "plant" if name.startswith("Finger") else "controller"
    assert cli.main(["params", f"--{role}", str(path), "--format", "json"]) == 0
    rows = [r for r in json.loads(capsys.readouterr().out) if r["fmu"] == path.name]
    assert [r["name"] for r in rows] == (PLANT_NAMES if role == "plant" else CONTROLLER_NAMES)
    got = {r["name"]: r for r in rows}
    m1 = got["m1"]
    assert (m1["start"], m1["unit"], m1["min"], m1["valid"]) == (0.05, "kg", 0.0, "> 0")
    assert m1["source"] == "paper, Section IV"
    assert got["g"]["valid"] == "finite" and got["g"]["source"].startswith("assumed")
    if role == "plant":
        assert got["theta1_limit"]["start"] == math.pi
        assert got["theta1_limit"]["valid"] == "> 0, inf allowed"
    else:
        assert got["step_amplitude"]["start"] == math.radians(60)
        assert (got["law"]["start"], got["law"]["min"], got["law"]["max"]) == (2, 1, 2)
        assert got["m1"]["description"] == "controller model: proximal link mass"


def test_cosim_params_table_shows_angles_in_degrees_and_csv_reads_back(fmus, capsys):
    args = ["params", "--plant", str(fmus["plant"]), "--controller", str(fmus["controller"])]
    assert cli.main(args) == 0
    table = capsys.readouterr().out
    assert re.search(r"^step_amplitude +1\.0471975511965976 \(60 deg\) +rad ", table, re.M)
    assert "plant: FingerPlant.fmu (21 parameters)" in table
    assert cli.main([*args, "--format", "csv"]) == 0
    rows = list(csv.DictReader(io.StringIO(capsys.readouterr().out)))
    assert len(rows) == 49 and rows[0]["name"] == "m1" and float(rows[0]["start"]) == 0.05


def test_cosim_params_of_a_foreign_fmu_says_what_its_modeldescription_says(fmus, foreign, capsys):
    assert cli.main(["params", "--plant", str(foreign), "--controller", str(fmus["controller"]),
                     "--format", "json"]) == 0
    rows = [r for r in json.loads(capsys.readouterr().out) if r["role"] == "plant"]
    assert rows == [
        {"role": "plant", "fmu": "Pendulum.fmu", "name": "mass", "type": "Real", "start": 0.5,
         "unit": "kg", "min": 0.01, "max": 10.0, "valid": None, "variability": "fixed",
         "description": "bob mass", "source": "FMU"},
        {"role": "plant", "fmu": "Pendulum.fmu", "name": "phi0", "type": "Real", "start": 0.1,
         "unit": "rad", "min": None, "max": None, "valid": None, "variability": "fixed",
         "description": "initial angle", "source": "FMU"},
    ]


def test_cosim_params_names_a_file_that_is_not_an_fmu(tmp_path, capsys):
    bad = tmp_path / "notes.fmu"
    bad.write_text("not a zip")
    assert cli.main(["params", "--plant", str(bad)]) == 2
    err = capsys.readouterr().err
    assert str(bad) in err and "not an FMU" in err and "BadZipFile" not in err


# --- --set without a role, and units --------------------------------------------------------


def test_a_name_without_role_goes_to_every_fmu_that_has_it(fmus):
    sets = check_sets(["m1=0.06", "lambda=5", "theta1_limit=2"], _pair(fmus))
    assert sets == {"plant": {"m1": 0.06, "theta1_limit": 2.0},
                    "controller": {"m1": 0.06, "lambda": 5.0}}
    # in order: a later item wins, so one side can still be set apart
    sets = check_sets(["m1=0.06", "controller.m1=0.055"], _pair(fmus))
    assert sets == {"plant": {"m1": 0.06}, "controller": {"m1": 0.055}}


def test_a_name_without_role_works_on_fmi3_and_native_fmus(fmu_named):
    pair = {"plant": fmu_named("FingerPlantNative3"),
            "controller": fmu_named("BacksteppingController3")}
    sets = check_sets(["m1=0.06", "law=1", "step_amplitude=30deg"], pair)
    assert sets == {"plant": {"m1": 0.06},
                    "controller": {"m1": 0.06, "law": 1, "step_amplitude": math.pi / 6}}


@pytest.mark.parametrize(("item", "role", "name", "value"), [
    ("step_amplitude=60deg", "controller", "step_amplitude", math.pi / 3),
    ("step_amplitude=-30 deg", "controller", "step_amplitude", -math.pi / 6),
    ("step_amplitude=0.5rad", "controller", "step_amplitude", 0.5),
    ("theta1_start=90deg", "plant", "theta1_start", math.pi / 2),
    ("omega1_start=180deg/s", "plant", "omega1_start", math.pi),
    ("omega1_start=2rad/s", "plant", "omega1_start", 2.0),
    ("cubic_a2=1.8deg/s2", "controller", "cubic_a2", 1.8 * math.pi / 180),
    ("plant.m1=60g", "plant", "m1", 0.06),  # a display unit the FMU declares
    ("plant.L=0.7mH", "plant", "L", 0.7e-3),
])
def test_a_unit_suffix_is_converted_to_the_fmus_unit(fmus, item, role, name, value):
    """deg for rad (and deg/s, deg/s2 for rad/s, rad/s2), and the FMU's display units;
    1 ulp of the converted value allowed (the factor 180/pi is itself rounded)."""
    got = check_sets([item], _pair(fmus))[role][name]
    assert got == pytest.approx(value, rel=2.3e-16, abs=0.0)


def test_a_foreign_fmus_display_units_are_taken(fmus, foreign):
    sets = check_sets(["plant.mass=250g", "plant.phi0=10deg"],
                      {"plant": foreign, "controller": fmus["controller"]})
    assert sets["plant"] == {"mass": 0.25, "phi0": pytest.approx(math.radians(10), rel=2.3e-16)}


@pytest.mark.parametrize(("item", "words"), [
    ("mass1=0.06", ["neither the plant FMU (FingerPlant.fmu) nor the controller FMU "
                    "(BacksteppingController.fmu) has a parameter or input named 'mass1'",
                    "(did you mean 'm1'?)"]),
    ("plant.thetaa_start=1", ["the plant FMU (FingerPlant.fmu) has no variable "
                              "'thetaa_start' to set to 1", "did you mean 'theta1_start'"]),
    ("controller.lamda=5", ["(BacksteppingController.fmu)", "'lamda'", "(did you mean 'lambda'?)"]),
    ("plnt.m1=0.06", ["role 'plnt' must be one of plant, controller", "'plant.m1'"]),
    ("zzzz=1", ["'zzzz'", "`cosim params` lists every parameter"]),
    ("step_amplitude=60dg", ["'60dg' is not a number (Real); units it takes: rad, deg"]),
    ("m1=60deg", ["'60deg' is not a number (Real); units it takes: kg, g"]),
    ("m1=0", ["plant.m1 = 0.0 must be > 0 (FingerPlant.fmu)"]),
    ("plant.m1=0", ["plant.m1 = 0.0 must be > 0 (FingerPlant.fmu)"]),
    ("lambda=-1", ["controller.lambda = -1.0 is below its min 0.0 (declared by "
                   "BacksteppingController.fmu)"]),
    ("theta1_limit=nan", ["plant.theta1_limit = nan is not a number"]),
    ("law=3", ["controller.law = 3 is above its max 2"]),
    ("m1", ["expected ROLE.NAME=VALUE or NAME=VALUE"]),
    ("=0.06", ["expected ROLE.NAME=VALUE or NAME=VALUE"]),
])
def test_bad_set_words_name_the_file_the_variable_and_the_value(fmus, item, words):
    with pytest.raises(SettingError) as info:
        check_sets([item], _pair(fmus))
    text = str(info.value)
    assert text.startswith(f"--set {item}:")
    for w in words:
        assert w in text
    for internal in ("Error", "Exception", "Traceback", '"'):
        assert internal not in text


def test_bad_set_from_the_command_line_exits_2_before_anything_is_written(fmus, tmp_path, capsys):
    out = tmp_path / "out"
    assert cli.main(["run", "--plant", str(fmus["plant"]), "--controller", str(fmus["controller"]),
                     "--out", str(out), "--set", "mass1=0.06"]) == 2
    assert "(did you mean 'm1'?)" in capsys.readouterr().err
    assert not out.exists()


# --- what a run says it changed -------------------------------------------------------------


def test_run_parameters_tell_a_plant_change_from_a_model_mismatch(fmus):
    pair = _pair(fmus)
    same = run_parameters(pair, check_sets(["m1=0.06"], pair))
    assert same.lines() == ["parameters: m1 = 0.06 kg (default 0.05) in both FMUs"]
    assert same.mismatches == ()
    apart = run_parameters(pair, check_sets(["plant.m1=0.06", "step_amplitude=30deg"], pair))
    assert apart.lines() == [
        "parameters: plant (FingerPlant.fmu): m1 = 0.06 kg (default 0.05); controller "
        "(BacksteppingController.fmu): step_amplitude = 0.523599 rad (30 deg) (default "
        "1.0472)",
        "model mismatch (the controller's model differs from the plant): m1: plant 0.06 kg, "
        "controller 0.05 kg",
    ]
    assert "model mismatch: m1: plant 0.06 kg, controller 0.05 kg" in apart.subtitle()
    none = run_parameters(pair, {"plant": {}, "controller": {"Ts": 0.01}})  # Ts at its default
    assert none.lines() == ["parameters: every parameter at the FMUs' defaults"]
    assert none.subtitle() == ""


def _cosim_run(fmus, out: Path, *sets: str) -> int:
    return cli.main(["run", "--plant", str(fmus["plant"]), "--controller", str(fmus["controller"]),
                     "--scenario", "step", "--stop-time", "3", "--no-reference", "--out", str(out),
                     *(a for s in sets for a in ("--set", s))])


@pytest.mark.slow  # two cosim runs
def test_cosim_run_says_what_it_changed_above_the_table_and_beside_the_csv(fmus, tmp_path, capsys):
    """The header line, the JSON sidecar (the CSV stays as pandas and numpy read it: no
    comment line) for a plant change and for a model mismatch."""
    assert _cosim_run(fmus, tmp_path / "same", "m1=0.06") == 0
    out = capsys.readouterr().out
    lines = out.splitlines()
    head = lines.index("parameters: m1 = 0.06 kg (default 0.05) in both FMUs")
    assert lines[head + 1].startswith("run ") and "model mismatch" not in out
    side = json.loads((tmp_path / "same" / "step_law2.json").read_text())
    assert side["csv"] == "step_law2.csv" and side["npy"] == "step_law2.npy"
    assert side["parameters"]["changed"]["controller"]["m1"] == {
        "value": 0.06, "default": 0.05, "unit": "kg"}
    assert side["parameters"]["model_mismatch"] == []
    rows = np.genfromtxt(tmp_path / "same" / "step_law2.csv", delimiter=",", names=True)
    assert len(rows) == 301 and rows.dtype.names[0] == "time_s"  # time [s]

    assert _cosim_run(fmus, tmp_path / "apart", "plant.m1=0.06") == 0
    out = capsys.readouterr().out
    assert ("model mismatch (the controller's model differs from the plant): m1: plant 0.06 kg, "
            "controller 0.05 kg") in out
    side = json.loads((tmp_path / "apart" / "step_law2.json").read_text())
    assert side["parameters"]["model_mismatch"] == [
        {"name": "m1", "plant": 0.06, "controller": 0.05, "unit": "kg"}]


@pytest.mark.slow  # a 3 s co-simulation and its monolithic reference
def test_a_role_less_mass_is_a_plant_change_the_controller_knows(fmus):
    """simulate(set={"m1": 0.06}) against the closed loop as one model, built here from the
    plain model with m1 = 0.06 on both sides: the same trajectory (the plant's ETDRK4 and the
    reference's DOP853 agree to 2.3e-8 rad here; 1e-7 rad allowed) and the same 2 %
    settling; with plant.m1 only, the controller's model is off and the error stays."""
    from cosim.api import simulate

    r = simulate("step", fmus["plant"], fmus["controller"], stop_time=3.0, set={"m1": 0.06})
    heavy = model.FingerParameters(m1=0.06)
    setup = monolithic.Setup(plant=heavy, controller_plant=heavy,
                             reference=model.ReferenceSettings(kind=model.REFERENCE_STEP))
    ref = monolithic.sampled(setup, step=0.01, stop_time=3.0)
    assert np.max(np.abs(r.data["plant.theta1"] - ref.theta1)) < 1e-7
    assert r.metrics.settling_time == pytest.approx(1.19, abs=0.011)
    assert r.metrics.final_error_deg < 0.01  # 2.6e-3 deg left at 3 s of the e^(-3.4 t) decay
    apart = simulate("step", fmus["plant"], fmus["controller"], stop_time=3.0,
                     set={"plant.m1": 0.06})
    assert apart.metrics.settling_time is None and apart.metrics.final_error_deg > 1.0
    assert [m.name for m in apart.parameters.mismatches] == ["m1"]


def test_help_says_names_without_role_and_units(capsys):
    """`cosim run --help` says what a name without a role does and which units a value may
    carry; `cosim params --help` what it lists."""
    for command, words in (("run", ["[ROLE.]NAME=VALUE", "m1=0.06 sets every FMU with that",
                                    "step_amplitude=30deg", "(rad for angles)"]),
                           ("params", ["--format {table,csv,json}", "where the default comes"])):
        with pytest.raises(SystemExit):
            cli.main([command, "--help"])
        text = " ".join(capsys.readouterr().out.split())
        for w in words:
            assert w in text, (command, w)


@pytest.mark.slow  # a 3 s co-simulation
def test_the_metrics_of_a_changed_step_are_those_of_the_step_the_run_followed(fmus):
    """--set step_amplitude=30deg: settling is measured against the 30° step the controller
    followed (the 2 % band of 30°), the same as the metrics computed afresh from the rows
    with the step given by hand; the default 60° step would give a wrong figure."""
    from cosim.api import simulate
    from cosim.studies.metrics import compute

    r = simulate("step", plant=fmus["plant"], controller=fmus["controller"], stop_time=3.0,
                 set={"step_amplitude": "30deg"})
    d = r.data
    amplitude = math.radians(30.0)
    assert np.max(np.abs(d["controller.theta1_d"] - amplitude)) == 0.0
    own = compute(d["time"], d["plant.theta1"], d["controller.theta1_d"], d["plant.E"],
                  (0.0, amplitude))
    wrong = compute(d["time"], d["plant.theta1"], d["controller.theta1_d"], d["plant.E"],
                    (0.0, math.radians(60.0)))
    assert r.metrics.settling_time == own.settling_time
    assert r.metrics.overshoot_deg == own.overshoot_deg
    assert own.settling_time != wrong.settling_time  # the check can tell them apart
