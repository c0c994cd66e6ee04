"""FMI cross-check artefacts: valid for fmpy's cross-check validator, and each FMU
re-simulated from its _in.csv reproduces its own _ref.csv."""

from __future__ import annotations

import pytest
from fmpy.cross_check import validate_result
from fmpy.cross_check.validate_vendor_repo import validate_test_fmu
from fmpy.util import read_csv, read_ref_opt_file

from cosim.build.crosscheck import generate, simulate


@pytest.fixture(scope="module")
def dirs(fmus, tmp_path_factory):
    return generate(fmus["plant"], fmus["controller"], tmp_path_factory.mktemp("xc"))


def test_layout_follows_the_cross_check_rules(dirs):
    assert [d.name for d in dirs] == ["FingerPlant", "BacksteppingController"]
    for d in dirs:
        assert d.parts[-6:-1] == ("2.0", "cs", "linux64", "fingerfmu", "0.1.0")
        for suffix in (".fmu", "_in.csv", "_ref.csv", "_ref.opt"):
            assert (d / f"{d.name}{suffix}").is_file()
        assert (d / "ReadMe.md").is_file()


@pytest.mark.parametrize("index", [0, 1], ids=["plant", "controller"])
def test_fmpy_cross_check_validator_finds_no_problem(dirs, index):
    assert validate_test_fmu(str(dirs[index])) == []


@pytest.mark.parametrize("index", [0, 1], ids=["plant", "controller"])
def test_resimulation_reproduces_the_reference(dirs, index):
    d = dirs[index]
    opts = read_ref_opt_file(str(d / f"{d.name}_ref.opt"))
    ref = read_csv(str(d / f"{d.name}_ref.csv"))
    inputs = read_csv(str(d / f"{d.name}_in.csv"))
    result = simulate(d / f"{d.name}.fmu", inputs, list(ref.dtype.names[1:]))
    assert validate_result(result, ref, opts["StartTime"], opts["StopTime"]) is None
    for name in ref.dtype.names[1:]:  # and much closer than the validator's band
        assert max(abs(a - b) for a, b in zip(result[name], ref[name])) <= 1e-12, name
