"""FMI cross-check artefacts of the Python FMUs of both FMI versions: laid out by the
cross-check rules, valid for fmpy's cross-check validator, and each FMU re-simulated from
its _in.csv reproduces its own _ref.csv."""

from __future__ import annotations

import pytest
from fmpy.cross_check import validate_result
from fmpy.cross_check.validate_vendor_repo import validate_test_fmu
from fmpy.util import read_csv, read_ref_opt_file

from cosim.build.crosscheck import generate, simulate

pytestmark = pytest.mark.slow  # generating the artefacts runs both FMUs, then again each
TOOL = {"2.0": "pythonfmu ", "3.0": "pythonfmu3 "}  # what ReadMe.md names as the exporting tool


@pytest.fixture(scope="module", params=["2.0", "3.0"])
def dirs(request, fmus, fmus3, tmp_path_factory):
    """The cross-check folders of the plant and the controller, and their FMI version."""
    if request.param == "2.0":
        pair = fmus["plant"], fmus["controller"]
    else:
        pair = fmus3["FingerPlant3"], fmus3["BacksteppingController3"]
    return request.param, generate(*pair, tmp_path_factory.mktemp("xc"))


def test_layout_follows_the_cross_check_rules(dirs):
    version, folders = dirs
    suffix = "3" if version == "3.0" else ""
    assert [d.name for d in folders] == [f"FingerPlant{suffix}", f"BacksteppingController{suffix}"]
    for d in folders:
        assert d.parts[-6:-1] == (version, "cs", "linux64", "fingerfmu", "0.1.0")
        for end in (".fmu", "_in.csv", "_ref.csv", "_ref.opt"):
            assert (d / f"{d.name}{end}").is_file()
        assert f"({TOOL[version]}" in (d / "ReadMe.md").read_text()


@pytest.mark.parametrize("index", [0, 1], ids=["plant", "controller"])
def test_fmpy_cross_check_validator_finds_no_problem(dirs, index):
    assert validate_test_fmu(str(dirs[1][index])) == []


@pytest.mark.parametrize("index", [0, 1], ids=["plant", "controller"])
def test_resimulation_reproduces_the_reference(dirs, index):
    d = dirs[1][index]
    opts = read_ref_opt_file(str(d / f"{d.name}_ref.opt"))
    ref = read_csv(str(d / f"{d.name}_ref.csv"))
    inputs = read_csv(str(d / f"{d.name}_in.csv"))
    result = simulate(d / f"{d.name}.fmu", inputs, list(ref.dtype.names[1:]))
    assert validate_result(result, ref, opts["StartTime"], opts["StopTime"]) is None
    for name in ref.dtype.names[1:]:  # and much closer than the validator's band
        assert max(abs(a - b) for a, b in zip(result[name], ref[name])) <= 1e-12, name
