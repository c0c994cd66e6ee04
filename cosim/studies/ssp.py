"""SSP 1.0 packages of the loop: `cosim export-ssp` writes one, `cosim run --ssp` runs one.

The package holds SystemStructure.ssd and both FMUs under resources/: components with
their connectors, the four connections of docs/model.md, Coupling, parameter bindings with every
parameter's value, and a DefaultExperiment whose fixed step (0.01 s) is given by the
Open Simulation Platform annotation that libcosim and ecos read (and again by the system's
OpenModelica annotation, which OMSimulator's C++ importer needs).

Each component's bindings are one ParameterSet, and both sets carry the same name,
PARAMETER_SET: ecos merges the sets of all components by name and applies one name at
initialization (`EcosSimulation.init(parameter_set=PARAMETER_SET)`), so that one name
sets the whole scenario; libcosim and OMSimulator apply every component's bindings
anyway. Readers differ in what else they take from the package (docs/hosts.md, "The SSP
package in other readers").
"""

from __future__ import annotations

import math
import tempfile
import zipfile
from pathlib import Path
from xml.dom.minidom import parseString
from xml.etree.ElementTree import Element, SubElement, tostring

from fmpy import read_model_description

from cosim.master.connections import CONTROLLER, PLANT, Connection
from cosim.master.fmi3 import ssp_type
from cosim.master.loop import Master, RunResult
from cosim.master.recording import Recorder
from cosim.master.slaves import loaded
from fmu_src.model import REFERENCE_STEP, ReferenceSettings

from .metrics import Metrics, Tracker
from .params import RunParameters, run_parameters
from .scenarios import default_record
from .wiring import LOOP

SSD = "http://ssp-standard.org/SSP1/SystemStructureDescription"
SSC = "http://ssp-standard.org/SSP1/SystemStructureCommon"
SSV = "http://ssp-standard.org/SSP1/SystemStructureParameterValues"
OSP = "http://opensimulationplatform.com/SSP/OSPAnnotations"
OMS = "https://raw.githubusercontent.com/OpenModelica/OMSimulator/master/schema/oms.xsd"
# the name of both components' ParameterSets: one name for the whole scenario (ecos)
PARAMETER_SET = "FingerLoop"


def _value(v) -> tuple[str, str]:
    if ssp_type(v.type) == "Real":
        return "Real", repr(float(v.start))
    if v.type == "Boolean":
        return "Boolean", "true" if str(v.start).lower() in ("true", "1") else "false"
    return "Integer", str(int(v.start))


def export_ssp(plant: Path, controller: Path, out: Path, overrides: dict | None = None,
               step_size: float = 0.01, stop_time: float = 10.0) -> Path:
    """Write the loop as an SSP file; overrides[role][name] replaces a parameter value."""
    overrides = overrides or {}
    for name, value in (("step_size", step_size), ("stop_time", stop_time)):
        if not (value > 0 and math.isfinite(value)):
            raise ValueError(f"{name} = {value!r} must be > 0")
    root = Element("ssd:SystemStructureDescription", {
        "xmlns:ssd": SSD, "xmlns:ssc": SSC, "xmlns:ssv": SSV, "xmlns:osp": OSP, "xmlns:oms": OMS,
        "version": "1.0",
        "name": "FingerLoop"})
    system = SubElement(root, "ssd:System", {
        "name": "FingerLoop",
        "description": "tendon-driven finger plant and backstepping controller, "
                       "sampled at a fixed communication step"})
    elements = SubElement(system, "ssd:Elements")
    for role, fmu in ((PLANT, plant), (CONTROLLER, controller)):
        _component(elements, role, fmu, overrides.get(role, {}))
    connections = SubElement(system, "ssd:Connections")
    for (src, sv), (dst, dv) in LOOP:
        SubElement(connections, "ssd:Connection", {
            "startElement": src, "startConnector": sv, "endElement": dst, "endConnector": dv})
    # OMSimulator's C++ importer (its command-line tool, oms_importFile) needs the system's
    # type and step here and refuses the package without it; its Python API ignores it
    oms = SubElement(SubElement(SubElement(system, "ssd:Annotations"), "ssc:Annotation",
                                {"type": "org.openmodelica"}), "oms:Annotations")
    SubElement(SubElement(oms, "oms:SimulationInformation"), "oms:FixedStepMaster", {
        "description": "oms-ma", "stepSize": repr(float(step_size))})
    exp = SubElement(root, "ssd:DefaultExperiment", {"startTime": "0.0",
                                                     "stopTime": repr(float(stop_time))})
    ann = SubElement(SubElement(exp, "ssd:Annotations"), "ssc:Annotation",
                     {"type": "com.opensimulationplatform"})
    algorithm = SubElement(ann, "osp:Algorithm")
    SubElement(algorithm, "osp:FixedStepAlgorithm", {"baseStepSize": repr(float(step_size))})
    xml = parseString(tostring(root, "UTF-8")).toprettyxml(indent="  ", encoding="UTF-8")
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("SystemStructure.ssd", xml)
        z.write(plant, f"resources/{Path(plant).name}")
        z.write(controller, f"resources/{Path(controller).name}")
    return out


def _component(elements: Element, role: str, fmu: Path, overrides: dict) -> None:
    """One FMU as a component: its inputs and outputs as connectors, every parameter bound
    to its start value or to overrides[name]."""
    md = read_model_description(str(fmu))
    comp = SubElement(elements, "ssd:Component", {
        "name": role, "type": "application/x-fmu-sharedlibrary",
        "source": f"resources/{Path(fmu).name}"})
    conns = SubElement(comp, "ssd:Connectors")
    for v in md.modelVariables:
        if v.causality in ("input", "output"):
            c = SubElement(conns, "ssd:Connector", {"name": v.name, "kind": v.causality})
            SubElement(c, f"ssc:{ssp_type(v.type)}")
    bindings = SubElement(SubElement(comp, "ssd:ParameterBindings"), "ssd:ParameterBinding")
    pset = SubElement(SubElement(bindings, "ssd:ParameterValues"), "ssv:ParameterSet",
                      {"version": "1.0", "name": PARAMETER_SET})
    params = SubElement(pset, "ssv:Parameters")
    for v in md.modelVariables:
        if v.causality != "parameter":
            continue
        kind, text = _value(v)
        if v.name in overrides:
            value = overrides[v.name]
            text = repr(float(value)) if kind == "Real" else (
                str(bool(value)).lower() if kind == "Boolean" else str(int(value)))
        p = SubElement(params, "ssv:Parameter", {"name": v.name})
        SubElement(p, f"ssv:{kind}", {"value": text})


def package_experiment(ssp: Path) -> tuple[float, float, float]:
    """(start, stop, step) [s] of an SSP package: its DefaultExperiment, and the fixed step
    of its OSP FixedStepAlgorithm annotation (0.01 s when it has none)."""
    from xml.etree import ElementTree

    with zipfile.ZipFile(ssp) as z:
        root = ElementTree.fromstring(z.read("SystemStructure.ssd"))
    exp = root.find(f"{{{SSD}}}DefaultExperiment")
    start = float(exp.get("startTime", "0.0")) if exp is not None else 0.0
    stop = float(exp.get("stopTime", "10.0")) if exp is not None else 10.0
    algo = root.find(f".//{{{OSP}}}FixedStepAlgorithm")
    step = float(algo.get("baseStepSize")) if algo is not None else 0.01
    for name, value in (("stopTime", stop), ("baseStepSize", step)):
        if not (value > 0 and math.isfinite(value)):
            raise ValueError(f"{ssp}: {name} = {value!r} must be > 0")
    return start, stop, step


def package_parameters(ssp: Path) -> dict[str, dict[str, float | int | bool]]:
    """The parameter values bound in an SSP package, {component: {name: value}}, typed by
    their ssv element (Real: float, Integer: int, Boolean: bool from "true"/"false"/"1"/"0")."""
    from xml.etree import ElementTree

    with zipfile.ZipFile(ssp) as z:
        root = ElementTree.fromstring(z.read("SystemStructure.ssd"))
    out: dict[str, dict[str, float | int | bool]] = {}
    for comp in root.iter(f"{{{SSD}}}Component"):
        values = out.setdefault(comp.get("name"), {})
        for p in comp.iter(f"{{{SSV}}}Parameter"):
            for kind, convert in (("Real", float), ("Integer", int), ("Boolean", _boolean)):
                e = p.find(f"{{{SSV}}}{kind}")
                if e is not None:
                    values[p.get("name")] = convert(e.get("value"))
                    break
    return out


def package_run_parameters(ssp: Path) -> RunParameters | None:
    """What a package's run changes from its FMUs' defaults, and any model mismatch, as
    `cosim run` says it (cosim.studies.params); None when the system is not the loop's plant
    and controller."""
    from fmpy.ssp.ssd import read_ssd

    system = read_ssd(str(ssp)).system
    sources = {comp.name: comp.source for comp in system.elements}
    if set(sources) != {PLANT, CONTROLLER}:
        return None
    with tempfile.TemporaryDirectory(prefix="cosim_ssp_") as tmp:
        with zipfile.ZipFile(ssp) as z:
            z.extractall(tmp)
        return run_parameters({role: Path(tmp) / source for role, source in sources.items()},
                              package_parameters(ssp))


def _boolean(text: str) -> bool:
    if text.strip() in ("true", "1"):
        return True
    if text.strip() in ("false", "0"):
        return False
    raise ValueError(f"Boolean value {text!r} must be true, false, 1 or 0")


def _columns(slaves: dict) -> list[str]:
    """What a package's run records: for the loop's two components, `cosim run`'s columns
    (the contract's outputs and the plant's E); else every output of every component."""
    if set(slaves) == {PLANT, CONTROLLER}:
        return default_record({}, {role: set(s.vars) for role, s in slaves.items()})
    return [f"{n}.{v.name}" for n, s in slaves.items() for v in s.md.modelVariables
            if v.causality == "output"]


def run_ssp(ssp: Path, out_dir: Path | None = None, step_size: float | None = None,
            stop_time: float | None = None, echo=print) -> tuple[RunResult, Metrics | None]:
    """Run a system from an SSP package with our master (dependency-ordered), by the
    package's DefaultExperiment unless step_size or stop_time are given; with out_dir, the
    rows go to out_dir/<package stem>.csv and .npy, with units, as `cosim run`'s do."""
    from fmpy.ssp.ssd import read_ssd

    ssd = read_ssd(str(ssp))
    system = ssd.system
    _, stop, step = package_experiment(ssp)
    stop = stop_time if stop_time is not None else stop
    step_size = step_size if step_size is not None else step
    with tempfile.TemporaryDirectory(prefix="cosim_ssp_") as tmp:
        with zipfile.ZipFile(ssp) as z:
            z.extractall(tmp)
        values = package_parameters(ssp)  # typed: fmpy's reader gives the texts
        fmus = {comp.name: str(Path(tmp) / comp.source) for comp in system.elements}
        with loaded(fmus, echo) as slaves:
            conns = [Connection(c.startElement, c.startConnector, c.endElement, c.endConnector)
                     for c in system.connections]
            master = Master(slaves, conns, step_size, 0.0, stop)
            columns = _columns(slaves)
            record = [tuple(c.split(".", 1)) for c in columns]
            tracker = None
            if {"plant.theta1", "controller.theta1_d", "controller.E"} <= set(columns):
                ctrl = values.get(CONTROLLER, {})
                step = None
                default = ReferenceSettings()
                if int(ctrl.get("reference", default.kind)) == REFERENCE_STEP:
                    step = (float(ctrl.get("step_time", default.step_time)),
                            float(ctrl.get("step_amplitude", default.step_amplitude)))
                tracker = Tracker("plant.theta1", "controller.theta1_d", "controller.E", step)
            stem = Path(out_dir) / Path(ssp).stem if out_dir is not None else None
            units = {"time": "s"}
            units.update((c, unit) for c, (name, v) in zip(columns, record)
                         if (unit := getattr(slaves[name].vars.get(v), "unit", None)))
            recorder = Recorder(columns, stem and stem.with_suffix(".csv"),
                                stem and stem.with_suffix(".npy"),
                                observers=[tracker] if tracker else [], units=units)
            result = master.run(record, recorder, values)
    rec = result.recorder
    metrics = tracker.result(rec.chunks) if tracker is not None and len(rec) else None
    return result, metrics
