"""modelDescription.xml of every FMU of the contract, FMI 2.0 or FMI 3.0 (fmi="2" or "3"),
written from fmu_src.contract: units with display units, log categories, variables
(descriptions, causality, variability, bounds, start values, derivatives and nominals),
DefaultExperiment and the ModelStructure (output, derivative and initial dependencies).
fmpy validates the result. Also sources/buildDescription.xml of the FMI 3.0 native FMUs.

fmpy's own modelDescription template (fmpy/templates/modelDescription.xml) writes Float64
variables only, without units, bounds, display units or dependencies, so it cannot carry
this contract. No generationDateAndTime: two builds of the same sources give the same file.
"""

from __future__ import annotations

from xml.dom.minidom import parseString
from xml.etree.ElementTree import Element, SubElement, tostring

from fmu_src import contract
from fmu_src.contract import UNITS, Var

from .cheader import LOG_CATEGORIES

FMI_VERSIONS = ("2", "3")
TIME = "time"  # FMI 3.0's independent variable, last: value reference len(variables) + 1
FMI3_TYPES = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean"}
LOG_CATEGORIES3 = {name: text.replace("fmi2", "fmi3") for name, text in LOG_CATEGORIES.items()}

# The flags of each interface after modelIdentifier and needsExecutionTool, in the order
# written. Every FMU saves, restores and serializes its state: the pythonfmu and pythonfmu3
# slaves and the native glue (glue.c) save and restore all they depend on. Model Exchange
# (native only) asks for completed integrator steps: it warns of a slack tendon there.
_INTERFACE_FLAGS = {
    ("2", "ModelExchange"): {
        "completedIntegratorStepNotNeeded": "false",
        "canBeInstantiatedOnlyOncePerProcess": "false",
        "canNotUseMemoryManagementFunctions": "true",
        "canGetAndSetFMUstate": "true",
        "canSerializeFMUstate": "true",
    },
    ("2", "CoSimulation"): {
        "canHandleVariableCommunicationStepSize": "true",
        "canInterpolateInputs": "false",
        "canBeInstantiatedOnlyOncePerProcess": "false",
        "canNotUseMemoryManagementFunctions": "true",
        "canGetAndSetFMUstate": "true",
        "canSerializeFMUstate": "true",
    },
    ("3", "ModelExchange"): {
        "canBeInstantiatedOnlyOncePerProcess": "false",
        "canGetAndSetFMUState": "true",
        "canSerializeFMUState": "true",
        "needsCompletedIntegratorStep": "true",
        "providesEvaluateDiscreteStates": "false",
    },
    ("3", "CoSimulation"): {
        "canBeInstantiatedOnlyOncePerProcess": "false",
        "canGetAndSetFMUState": "true",
        "canSerializeFMUState": "true",
        "canHandleVariableCommunicationStepSize": "true",
        "hasEventMode": "false",
    },
}
# the ModelStructure's outputs, derivatives and initial unknowns
_STRUCTURE_TAGS = {"2": ("Outputs", "Derivatives", "InitialUnknowns"),
                   "3": ("Output", "ContinuousStateDerivative", "InitialUnknown")}


def fmi3_name(fmi2_name: str) -> str:
    """The FMI 3.0 twin's name (and modelIdentifier) of an FMI 2.0 FMU."""
    return fmi2_name + "3"


def check_fmi(fmi: str) -> str:
    """fmi, when it is one of FMI_VERSIONS; else a ValueError naming it."""
    if fmi not in FMI_VERSIONS:
        raise ValueError(f"fmi: {fmi!r} is no FMI version of these FMUs (one of {FMI_VERSIONS})")
    return fmi


def xml_value(value: float | int | bool) -> str:
    """A value as xs:double, xs:int or xs:boolean writes it."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float) and value != value:
        return "NaN"
    if isinstance(value, float) and value in (float("inf"), float("-inf")):
        return "INF" if value > 0 else "-INF"
    if isinstance(value, float):
        return repr(value)
    return str(value)


Unknowns = list[tuple[Var, tuple[str, ...]]]


def model_structure(variables: tuple[Var, ...], model_exchange: bool
                    ) -> tuple[Unknowns, Unknowns, Unknowns]:
    """The ModelStructure of an FMU of the contract, by variable name, for FMI 2.0 and
    FMI 3.0 alike: its outputs, state derivatives and initial unknowns, each with what it
    depends on. At an instant, an output depends on the inputs in its `depends` (with
    Model Exchange, also on the continuous states it is made from), a derivative on its
    `depends` (states and inputs). At initialization a state is known from parameters
    only, an output or derivative also from the inputs it depends on."""
    outs = [v for v in variables if v.causality == "output"]
    ders = [v for v in variables if v.derivative_of is not None]
    states = {v.derivative_of for v in ders}
    order = {v.name: k for k, v in enumerate(variables)}

    def sort(names) -> tuple[str, ...]:
        return tuple(sorted(set(names), key=order.__getitem__))

    outputs = [(v, sort((*v.depends, *(contract.OUTPUT_STATE_DEPENDS.get(v.name, ())
                                       if model_exchange else ())))) for v in outs]
    derivatives = [(v, sort(v.depends)) for v in ders]
    initial = []
    for v in sorted(outs + ders, key=lambda v: order[v.name]):
        deps = set(v.init_depends)
        if v.name not in states:
            deps |= {d for d in v.depends if d not in states}
        initial.append((v, sort(deps)))
    return outputs, derivatives, initial


def _pretty(root: Element) -> bytes:
    return parseString(tostring(root, "UTF-8")).toprettyxml(indent="  ", encoding="UTF-8")


def _root(fmi: str, model_name: str, guid: str, description: str, generation_tool: str) -> Element:
    """fmiModelDescription: FMI 2.0 names the identity guid, FMI 3.0 instantiationToken."""
    attrs = {"fmiVersion": f"{fmi}.0", "modelName": model_name,
             ("guid" if fmi == "2" else "instantiationToken"): guid,
             "description": description, "generationTool": generation_tool,
             "variableNamingConvention": "flat"}
    if fmi == "2":
        attrs["numberOfEventIndicators"] = "0"
    return Element("fmiModelDescription", attrs)


# The flags of an FMU that offers partial derivatives (the native plant: glue.c), in both
# interfaces
_PARTIAL_FLAGS = {"2": {"providesDirectionalDerivative": "true"},
                  "3": {"providesDirectionalDerivatives": "true",
                        "providesAdjointDerivatives": "true"}}


def _interfaces(root: Element, fmi: str, model_name: str, source_files: tuple[str, ...],
                native: bool, model_exchange: bool, partials: bool = False) -> None:
    """ModelExchange (when model_exchange) and CoSimulation. FMI 2.0 lists the C sources
    there; FMI 3.0 in sources/buildDescription.xml (build_description)."""
    for kind in ("ModelExchange", "CoSimulation") if model_exchange else ("CoSimulation",):
        tool = "false" if native or kind == "ModelExchange" else "true"
        element = SubElement(root, kind, {"modelIdentifier": model_name, "needsExecutionTool": tool,
                                          **_INTERFACE_FLAGS[fmi, kind],
                                          **(_PARTIAL_FLAGS[fmi] if partials else {})})
        if fmi == "2" and (source_files or kind == "ModelExchange"):
            files = SubElement(element, "SourceFiles")
            for name in source_files:
                SubElement(files, "File", {"name": name})


def _units_categories_experiment(root: Element, fmi: str, variables: tuple[Var, ...]) -> None:
    """UnitDefinitions (FMI 3.0: also the time's unit, s), LogCategories, DefaultExperiment."""
    units = SubElement(root, "UnitDefinitions")
    used = {v.unit for v in variables if v.unit is not None} | ({"s"} if fmi == "3" else set())
    for name in sorted(used):
        exps, shown = UNITS[name]
        u = SubElement(units, "Unit", {"name": name})
        SubElement(u, "BaseUnit", {k: str(e) for k, e in exps.items()})
        for dname, factor in shown:
            SubElement(u, "DisplayUnit", {"name": dname, "factor": repr(factor)})
    cats = SubElement(root, "LogCategories")
    for name, text in (LOG_CATEGORIES if fmi == "2" else LOG_CATEGORIES3).items():
        SubElement(cats, "Category", {"name": name, "description": text})
    start, stop, step = contract.DEFAULT_EXPERIMENT
    SubElement(root, "DefaultExperiment", {
        "startTime": repr(start), "stopTime": repr(stop), "stepSize": repr(step),
    })


def _type_attributes(v: Var, refs: dict[str, int], model_exchange: bool) -> dict[str, str]:
    """Unit, display unit, derivative (refs: how the version names the state), nominal (a
    state, with Model Exchange), bounds and start of one variable."""
    attrs = {}
    if v.unit is not None:
        attrs["unit"] = v.unit
        if v.display_unit is not None:
            attrs["displayUnit"] = v.display_unit
    if v.derivative_of is not None:
        attrs["derivative"] = str(refs[v.derivative_of])
    if model_exchange and v.name in contract.STATE_NOMINALS:
        attrs["nominal"] = xml_value(contract.STATE_NOMINALS[v.name])
    for key, value in (("min", v.min), ("max", v.max), ("start", v.start)):
        if value is not None:
            attrs[key] = xml_value(value)
    return attrs


def _variables(root: Element, fmi: str, variables: tuple[Var, ...], refs: dict[str, int],
               model_exchange: bool) -> None:
    """ModelVariables: FMI 2.0 a ScalarVariable with a typed child each, FMI 3.0 one typed
    element each, and the independent variable last, so that its value reference too is
    its position (contract.value_reference)."""
    mv = SubElement(root, "ModelVariables")
    for i, v in enumerate(variables):
        attrs = {"name": v.name, "valueReference": str(contract.value_reference(i)),
                 "description": v.full_description, "causality": v.causality,
                 "variability": v.fmi_variability}
        if v.causality == "parameter":
            attrs["initial"] = "exact"
        typed = _type_attributes(v, refs, model_exchange)
        if fmi == "2":
            SubElement(SubElement(mv, "ScalarVariable", attrs), v.type, typed)
        else:
            SubElement(mv, FMI3_TYPES[v.type], attrs | typed)
    if fmi == "3":
        SubElement(mv, "Float64", {"name": TIME,
                                   "valueReference": str(contract.value_reference(len(variables))),
                                   "description": "simulation time", "causality": "independent",
                                   "variability": "continuous", "unit": "s"})


def _structure(root: Element, fmi: str, variables: tuple[Var, ...], refs: dict[str, int],
               model_exchange: bool) -> None:
    """ModelStructure: FMI 2.0 Unknown elements (by index) in Outputs, Derivatives and
    InitialUnknowns; FMI 3.0 Output, ContinuousStateDerivative and InitialUnknown elements
    (by value reference)."""
    ms = SubElement(root, "ModelStructure")
    key = "index" if fmi == "2" else "valueReference"
    for tag, unknowns in zip(_STRUCTURE_TAGS[fmi], model_structure(variables, model_exchange)):
        if not unknowns:
            continue
        parent, name = (SubElement(ms, tag), "Unknown") if fmi == "2" else (ms, tag)
        for v, deps in unknowns:
            SubElement(parent, name, {
                key: str(refs[v.name]),
                "dependencies": " ".join(str(k) for k in sorted(refs[d] for d in deps))})


def model_description(
    model_name: str, variables: tuple[Var, ...], description: str, guid: str,
    generation_tool: str, source_files: tuple[str, ...] = (), model_exchange: bool = False,
    *, fmi: str = "2", native: bool | None = None, partial_derivatives: bool = False,
) -> bytes:
    """modelDescription.xml for one FMU of the contract: FMI 2.0 or 3.0 (fmi) co-simulation,
    and Model Exchange beside it when model_exchange (the variables then include the
    derivatives). guid: the FMI 2.0 GUID or FMI 3.0 instantiation token.

    source_files: C sources shipped in sources/ (FMI 2.0 lists them here). native: a C
    FMU that needs no execution tool (by default: when there are source_files); else a
    pythonfmu or pythonfmu3 FMU. partial_derivatives: the FMU offers directional (and with
    FMI 3.0 adjoint) derivatives.
    """
    check_fmi(fmi)
    native = bool(source_files) if native is None else native
    # what a variable is called by in derivative and dependencies: FMI 2.0 its 1-based
    # position (index), FMI 3.0 its value reference
    refs = {v.name: (i + 1 if fmi == "2" else contract.value_reference(i))
            for i, v in enumerate(variables)}
    root = _root(fmi, model_name, guid, description, generation_tool)
    _interfaces(root, fmi, model_name, source_files, native, model_exchange, partial_derivatives)
    _units_categories_experiment(root, fmi, variables)
    _variables(root, fmi, variables, refs, model_exchange)
    _structure(root, fmi, variables, refs, model_exchange)
    return _pretty(root)


def model_description3(model_name: str, variables: tuple[Var, ...], description: str, token: str,
                       generation_tool: str, native: bool, model_exchange: bool = False) -> bytes:
    """model_description with fmi="3", under FMI 3.0's names (token, native)."""
    return model_description(model_name, variables, description, token, generation_tool,
                             model_exchange=model_exchange, fmi="3", native=native)


def build_description(model_identifier: str, sources: tuple[str, ...]) -> bytes:
    """sources/buildDescription.xml of an FMI 3.0 native FMU: how a tool (fmpy compile)
    rebuilds the binary."""
    root = Element("fmiBuildDescription", {"fmiVersion": "3.0"})
    config = SubElement(root, "BuildConfiguration", {"modelIdentifier": model_identifier})
    files = SubElement(config, "SourceFileSet", {"language": "C99"})
    for name in sources:
        SubElement(files, "SourceFile", {"name": name})
    return _pretty(root)
