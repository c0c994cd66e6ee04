"""The FMI 3.0 twins through cosim's commands: `cosim run --fmi 3`, SSP export and run,
cross-check artefacts under fmus/3.0/cs/..., each against the FMI 2.0 FMUs."""

from __future__ import annotations

import sys
import zipfile
from pathlib import Path
from xml.etree import ElementTree

import pytest
from fmpy import read_model_description
from fmpy.ssp.ssd import read_ssd
from twins import same_rows

from cosim.cli import main
from cosim.studies.scenarios import start_values
from cosim.studies.ssp import SSD, export_ssp, run_ssp

pytestmark = pytest.mark.slow  # cosim runs of the FMI 3.0 pair beside the FMI 2.0 pair's


@pytest.fixture(scope="module")
def fmi3(fmus, fmus3):
    return {"plant": fmus3["FingerPlant3"], "controller": fmus3["BacksteppingController3"],
            "dir": fmus["dir"]}


def test_cosim_run_fmi3_writes_the_fmi2_csv_byte_for_byte(fmus, fmi3, tmp_path, capsys):
    """`cosim run --fmi 3` takes FingerPlant3 and BacksteppingController3 from the build
    folder; its CSVs and table are those of the default (FMI 2.0) run."""
    args = ["run", "--build-dir", str(fmus["dir"]), "--no-reference"]
    assert main([*args, "--fmi", "3", "--out", str(tmp_path / "3")]) == 0
    table3 = capsys.readouterr().out
    assert main([*args, "--out", str(tmp_path / "2")]) == 0
    table2 = capsys.readouterr().out
    for scenario in ("step", "cubic"):
        a = (tmp_path / "2" / f"{scenario}_law2.csv").read_bytes()
        b = (tmp_path / "3" / f"{scenario}_law2.csv").read_bytes()
        assert a == b and len(a.splitlines()) == 1002
    strip = [line.rsplit(maxsplit=1)[0] for line in table2.splitlines() if "cosim gauss" in line]
    assert strip == [line.rsplit(maxsplit=1)[0] for line in table3.splitlines() if "cosim gauss" in line]


def test_given_fmi3_fmus_run_without_the_option(fmus, fmi3, tmp_path):
    """A mixed pair given by path: FMI 2.0 plant, FMI 3.0 controller."""
    out = tmp_path / "mixed"
    assert main(["run", "--scenario", "step", "--plant", str(fmus["plant"]), "--controller",
                 str(fmi3["controller"]), "--no-reference", "--out", str(out)]) == 0
    ref = tmp_path / "ref"
    assert main(["run", "--scenario", "step", "--plant", str(fmus["plant"]), "--controller",
                 str(fmus["controller"]), "--no-reference", "--out", str(ref)]) == 0
    assert (out / "step_law2.csv").read_bytes() == (ref / "step_law2.csv").read_bytes()


def test_ssp_with_fmi3_fmus_reads_and_runs_as_the_fmi2_package(fmus, fmi3, tmp_path):
    values = start_values("cubic", 2, None)
    p3 = export_ssp(fmi3["plant"], fmi3["controller"], tmp_path / "l3.ssp", values, 0.01, 2.0)
    p2 = export_ssp(fmus["plant"], fmus["controller"], tmp_path / "l2.ssp", values, 0.01, 2.0)
    ssd = read_ssd(str(p3))  # schema-validated
    assert {c.name for c in ssd.system.elements} == {"plant", "controller"}
    with zipfile.ZipFile(p3) as z:
        root = ElementTree.fromstring(z.read("SystemStructure.ssd"))
    types = {t.tag.split("}")[1] for c in root.iter(f"{{{SSD}}}Connector") for t in c}
    assert types == {"Real"}  # SSP 1.0's name for Float64
    r3, _ = run_ssp(p3, tmp_path / "o3", 0.01, 2.0, echo=None)
    r2, _ = run_ssp(p2, tmp_path / "o2", 0.01, 2.0, echo=None)
    assert r3.status == r2.status == "ok"
    assert same_rows(r3.recorder.rows, r2.recorder.rows) and len(r3.recorder.rows) == 201


@pytest.mark.slow  # build_fmu.py: every FMU, four of them compiled
def test_build_fmu_builds_every_fmu_of_both_versions(cc, tmp_path, capsys):
    """`python build_fmu.py --out DIR`: the two pythonfmu FMUs, their pythonfmu3 twins and,
    the four native FMUs, all in DIR; `--fmi 3` builds only FMI 3.0."""
    sys.path.insert(0, str(Path(__file__).parents[1]))
    try:
        import build_fmu
    finally:
        sys.path.pop(0)
    python = ["FingerPlant", "BacksteppingController"]
    native = ["FingerPlantNative", "BacksteppingControllerNative"]
    names = python + native
    assert build_fmu.main(["--out", str(tmp_path / "all")]) == 0
    built = sorted(p.stem for p in (tmp_path / "all").glob("*.fmu"))
    assert built == sorted(names + [n + "3" for n in names])
    for n in names:
        assert read_model_description(str(tmp_path / "all" / f"{n}.fmu")).fmiVersion == "2.0"
        assert read_model_description(str(tmp_path / "all" / f"{n}3.fmu")).fmiVersion == "3.0"
    assert build_fmu.main(["--out", str(tmp_path / "3"), "--fmi", "3", "--no-native"]) == 0
    assert sorted(p.stem for p in (tmp_path / "3").glob("*.fmu")) == sorted(n + "3" for n in python)
    assert "built" in capsys.readouterr().out


def test_a_discarded_step_ends_the_fmi3_run_as_the_fmi2_one(fmus, fmi3, tmp_path):
    """Law 1 as written diverges within 0.06 s: the FMI 3.0 plant discards the step
    (fmi3Discard, terminateSimulation), the master stops with the FMU's words and keeps the
    rows reached, the same file as with the FMI 2.0 pair, exit status 1."""
    args = ["run", "--scenario", "step", "--law", "1", "--no-reference",
            "--build-dir", str(fmus["dir"])]
    assert main([*args, "--fmi", "3", "--out", str(tmp_path / "3")]) == 1
    assert main([*args, "--out", str(tmp_path / "2")]) == 1
    a = (tmp_path / "2" / "step_law1.csv").read_bytes()
    assert a == (tmp_path / "3" / "step_law1.csv").read_bytes()
    assert 3 < len(a.splitlines()) < 10
