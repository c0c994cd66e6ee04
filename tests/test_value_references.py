"""Value references are 1-based positions in ModelVariables, in every FMU of both versions.

FMI 2.0 writes ModelStructure dependencies as positions, FMI 3.0 as value references, and
OMSimulator reads FMI 3.0's as positions too: where value reference = position, both
readings name the same variables. Checked on the Python FMUs as built and on the
modelDescriptions the native builds write (the same writers; tests/test_native_symbols.py
and the host tests build the native binaries themselves).
"""

from __future__ import annotations

import zipfile
from pathlib import Path
from xml.etree import ElementTree

import pytest
from fmpy import read_model_description

from cosim.build.description import model_description, model_description3
from cosim.build.native import NATIVE3_FMUS, NATIVE_FMUS
from fmu_src import contract
from fmu_src.slaves import BacksteppingController, FingerPlant
from fmu_src.slaves3 import BacksteppingController3, FingerPlant3

_STRUCTURE3 = ("Output", "ContinuousStateDerivative", "InitialUnknown")


@pytest.fixture(scope="module")
def descriptions(fmus, fmus3) -> dict[str, bytes]:
    """modelDescription.xml of all eight FMUs, by model identifier."""
    out: dict[str, bytes] = {}
    for fmu in [fmus["plant"], fmus["controller"], *fmus3.values()]:
        with zipfile.ZipFile(fmu) as z:
            out[Path(fmu).stem] = z.read("modelDescription.xml")
    for name, spec in NATIVE_FMUS.items():
        out[name] = model_description(name, spec.variables, spec.description, "{guid}", "test",
                                      spec.sources, spec.model_exchange)
    for name, spec in NATIVE3_FMUS.items():
        out[name] = model_description3(name, spec.variables, spec.description, "{token}", "test",
                                       True, spec.model_exchange)
    assert len(out) == 8
    return out


def _read(xml: bytes, tmp: Path):
    path = tmp / "modelDescription.xml"
    path.write_bytes(xml)
    return read_model_description(str(path))


def test_value_reference_is_position_in_every_fmu(descriptions, tmp_path):
    for name, xml in descriptions.items():
        md = _read(xml, tmp_path)
        assert [v.valueReference for v in md.modelVariables] == \
            list(range(1, len(md.modelVariables) + 1)), name
        if md.fmiVersion == "3.0":
            assert md.modelVariables[-1].name == "time", name


def test_fmi3_dependencies_name_the_same_variables_read_either_way(descriptions):
    """Each value reference in an FMI 3.0 dependency list (and of each unknown) names the
    same variable when read as a value reference (the standard) and as a 1-based position
    (OMSimulator 3.0.0)."""
    checked = 0
    for name, xml in descriptions.items():
        root = ElementTree.fromstring(xml)
        if root.get("fmiVersion") != "3.0":
            continue
        variables = list(root.find("ModelVariables"))
        by_vr = {int(v.get("valueReference")): v.get("name") for v in variables}
        by_position = {i: v.get("name") for i, v in enumerate(variables, 1)}
        for element in root.find("ModelStructure"):
            assert element.tag in _STRUCTURE3, (name, element.tag)
            refs = [int(element.get("valueReference"))]
            refs += [int(r) for r in (element.get("dependencies") or "").split()]
            for r in refs:
                assert by_vr[r] == by_position[r], (name, element.tag, r)
                checked += 1
    assert checked > 100  # the lists are not empty


def test_fmi2_and_fmi3_twins_share_every_value_reference(descriptions, tmp_path):
    for name3, xml3 in descriptions.items():
        if not name3.endswith("3"):
            continue
        v2 = {v.name: v.valueReference for v in _read(descriptions[name3[:-1]], tmp_path).modelVariables}
        v3 = {v.name: v.valueReference for v in _read(xml3, tmp_path).modelVariables}
        assert v3.pop("time") == len(v2) + 1
        assert v3 == v2, name3


@pytest.mark.parametrize("cls", [FingerPlant, BacksteppingController, FingerPlant3, BacksteppingController3])
def test_slaves_register_the_value_references_the_descriptions_name(cls):
    slave = cls(instance_name="s")
    variables = contract.PLANT_VARIABLES if "Plant" in cls.__name__ else contract.CONTROLLER_VARIABLES
    registered = {v.name: v.value_reference for v in slave.vars.values()}
    expected = {v.name: contract.value_reference(i) for i, v in enumerate(variables)}
    if cls in (FingerPlant3, BacksteppingController3):
        expected["time"] = contract.value_reference(len(variables))
    assert registered == expected
