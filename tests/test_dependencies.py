"""The declared dependencies of every FMU, checked numerically.

The master trusts ModelStructure: it orders the reads and sets of a step by the Outputs'
dependencies and fetches recorded outputs in the same call where no input set later
changes them. So for each FMU (the two pythonfmu FMUs and the two native ones), read from
its own modelDescription.xml:

- Outputs (step mode, after initialization and after a step): perturbing an input
  changes exactly the outputs that list it;
- InitialUnknowns (initialization mode): perturbing an input or a parameter with
  initial="exact" changes exactly the initial unknowns that list it (the outputs, and the
  state derivatives of an FMU that also offers Model Exchange, read through its
  co-simulation interface);
- Derivatives (the native plant as Model Exchange, continuous-time mode): perturbing a
  state or the input changes exactly the derivatives that list it.

"Exactly" is checked both ways:
- not declared -> not changed, bit for bit, at every operating point: an output that
  does not read a variable is computed by the same operations from the same numbers, so
  any difference at all (even one ulp) means it reads it;
- declared -> changed at one operating point at least, by more than NOISE relative: the
  operating points are chosen so that each declared dependency is active somewhere (an
  external reference for the reference inputs, law 1 for k2, a saturated voltage for
  E_max, a start time on the step for step_time, a start off zero for the springs).

Perturbations: a Real x becomes x + DELTA*max(|x|, 1) (1 in the variable's own unit,
rad, V, s...). DELTA = 1e-4 is small enough to stay inside every bound (strict positive
bounds are relative), away from the voltage limit where it is not meant to be reached,
and on the same side of the step time except where the operating point puts the start
exactly on it; it is large enough that a true sensitivity shows far above rounding: a
change is counted when it exceeds NOISE = 1e3 eps relative to the output (or 1e3 eps
absolute for outputs near 0), so an elasticity above about 1e-9 is seen. Integers
(`law`, `reference`) go to another valid code; Booleans flip. Each perturbation is
undone before the next one and the outputs must then be back to the baseline, bit for bit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import pytest

from cosim.master.fmi2 import Slave

DELTA = 1e-4  # relative perturbation of a Real (absolute for |x| < 1)
NOISE = 1e3 * 2.0 ** -52  # a change below this, relative to the output, is not a dependency


@dataclass(frozen=True)
class OperatingPoint:
    """Start time and values (inputs and parameters) of one instance; `step`: take one step
    of `step` seconds before the step-mode check (0: check at the start time)."""

    name: str
    values: dict[str, float | int | bool] = field(default_factory=dict)
    start_time: float = 0.0
    step: float = 0.0


PLANT_POINTS = (
    OperatingPoint("at-equilibrium", {"theta1_start": 0.4, "omega1_start": 0.7, "E": 1.5}),
    OperatingPoint("zero-current", {"theta1_start": -0.3, "omega1_start": -0.5,
                                    "start_at_equilibrium": False, "E": -2.0}, step=0.01),
)
_INPUTS = {"theta1": 0.3, "omega1": 0.2, "tau_a": 0.02, "theta1_ref": 0.5, "dtheta1_ref": 0.1,
           "ddtheta1_ref": 0.05, "dddtheta1_ref": 0.01}
CONTROLLER_POINTS = (
    OperatingPoint("external-law2", {**_INPUTS, "reference": 0, "law": 2}),
    OperatingPoint("external-law1", {**_INPUTS, "reference": 0, "law": 1}, step=0.01),
    OperatingPoint("step-on-the-start", {**_INPUTS, "reference": 1, "step_time": 1.3}, 1.3),
    OperatingPoint("cubic", {**_INPUTS, "reference": 2}, start_time=1.3, step=0.01),
    OperatingPoint("saturated", {**_INPUTS, "reference": 0, "E_max": 0.5}),
    OperatingPoint("saturated-law1", {**_INPUTS, "reference": 0, "law": 1, "E_max": 0.5}),
)
OTHER_CODE = {"law": {1: 2, 2: 1}, "reference": {0: 1, 1: 2, 2: 0}}


def perturbed(v, value):
    """The perturbed value of variable v (fmpy ModelVariable) at `value`."""
    if v.type == "Boolean":
        return not value
    if v.type == "Integer":
        return OTHER_CODE[v.name][value]
    return value + DELTA * max(abs(value), 1.0)


def changed(a: float, b: float) -> bool:
    """b differs from a by more than rounding (NOISE relative, absolute near 0)."""
    if math.isnan(a) or math.isnan(b):
        return math.isnan(a) != math.isnan(b)
    return abs(a - b) > NOISE * max(abs(a), 1.0)


class Probe:
    """One FMU instance at one operating point: set values, read every output."""

    def __init__(self, path, point: OperatingPoint, tag: str) -> None:
        self.slave = Slave(path, f"dep_{tag}", echo=None)
        self.fmu = self.slave.fmu
        self.vars = self.slave.vars
        # what is read: the outputs; _check sets it to the unknowns of the list it checks
        self.outputs = [v for v in self.slave.md.modelVariables if v.causality == "output"]
        self.values = {v.name: v.start for v in self.slave.md.modelVariables
                       if v.causality in ("input", "parameter")}
        self.values = {k: _typed(self.vars[k], s) for k, s in self.values.items()}
        self.values.update(point.values)
        self.fmu.setupExperiment(startTime=point.start_time)
        self.fmu.enterInitializationMode()
        for name, value in point.values.items():
            self.set(name, value)

    def set(self, name: str, value) -> None:
        v = self.vars[name]
        setter = {"Real": self.fmu.setReal, "Integer": self.fmu.setInteger,
                  "Boolean": self.fmu.setBoolean}[v.type]
        setter([v.valueReference], [value])

    def read(self) -> dict[str, float]:
        vals = self.fmu.getReal([v.valueReference for v in self.outputs])
        return {v.name: x for v, x in zip(self.outputs, vals)}

    def effects(self, names: list[str]) -> dict[str, tuple[set[str], set[str]]]:
        """For each variable name: (the outputs its perturbation changes beyond NOISE, the
        outputs it changes at all, bit for bit)."""
        base = self.read()
        out: dict[str, tuple[set[str], set[str]]] = {}
        for name in names:
            v = self.vars[name]
            self.set(name, perturbed(v, self.values[name]))
            after = self.read()
            self.set(name, self.values[name])
            again = self.read()
            assert _same(again, base), f"{name}: outputs not back to the baseline after undoing it"
            out[name] = ({o for o in base if changed(base[o], after[o])},
                         {o for o in base if not _same({0: base[o]}, {0: after[o]})})
        return out

    def close(self) -> None:
        self.slave.close()


def _typed(v, start):
    if start is None:
        return None
    if v.type == "Boolean":
        return start in (True, "true", "1", 1)
    if v.type == "Integer":
        return int(start)
    return float(start)


def _same(a: dict, b: dict) -> bool:
    """Bit for bit (NaN equal to NaN)."""
    return all(x == b[k] or (math.isnan(x) and math.isnan(b[k])) for k, x in a.items())


def declared(slave: Slave, kind: str) -> dict[str, set[str]]:
    """Output name -> the variables its Outputs / InitialUnknowns entry lists."""
    unknowns = slave.md.outputs if kind == "outputs" else slave.md.initialUnknowns
    every = {v.name for v in slave.md.modelVariables if v.causality in ("input", "parameter")}
    return {u.variable.name: every if u.dependencies is None else {d.name for d in u.dependencies}
            for u in unknowns}


def _fmu(request, kind: str):
    points = CONTROLLER_POINTS if kind.endswith("controller") else PLANT_POINTS
    if kind.startswith("native"):
        return request.getfixturevalue(kind), points
    return request.getfixturevalue("fmus")[kind], points


KINDS = ("plant", "controller", pytest.param("native", marks=pytest.mark.slow),
         pytest.param("native_controller", marks=pytest.mark.slow))


def _check(path, points, kind: str) -> None:
    """The effects of every perturbation at every point against the declarations of
    kind "outputs" (step mode, inputs perturbed) or "initial" (initialization mode, inputs
    and exact parameters perturbed)."""
    witnessed: dict[tuple[str, str], str] = {}
    undeclared: list[str] = []
    perturbed: set[str] = set()
    decl = None
    for point in points:
        probe = Probe(path, point, f"{kind}_{point.name}")
        try:
            if decl is None:
                decl = declared(probe.slave, "outputs" if kind == "outputs" else "initial")
            # every unknown of the list: outputs, and for an FMU that also offers Model
            # Exchange the state derivatives among the initial unknowns
            probe.outputs = [probe.vars[name] for name in decl]
            if kind == "initial":
                names = [v.name for v in probe.slave.md.modelVariables
                         if v.causality == "input"
                         or (v.causality == "parameter" and v.initial in (None, "exact"))]
            else:
                probe.fmu.exitInitializationMode()
                if point.step:
                    probe.fmu.doStep(point.start_time, point.step)
                names = [v.name for v in probe.slave.md.modelVariables if v.causality == "input"]
            perturbed.update(names)
            for name, (changes, touches) in probe.effects(names).items():
                for out in touches:
                    if name not in decl[out]:
                        undeclared.append(f"{out} changes with {name} at {point.name}")
                for out in changes:
                    witnessed.setdefault((out, name), point.name)
        finally:
            probe.close()
    assert not undeclared, "not declared: " + "; ".join(undeclared)
    # (the continuous states a Model Exchange output lists, knowns of that interface only,
    # are not perturbed here)
    never = [f"{out} <- {name}" for out, deps in decl.items() for name in sorted(deps)
             if name in perturbed and (out, name) not in witnessed]
    assert not never, f"declared but never seen at {[p.name for p in points]}: " + ", ".join(never)


@pytest.mark.slow  # an instance per perturbation
@pytest.mark.parametrize("fmu_kind", KINDS)
def test_outputs_depend_on_exactly_the_declared_inputs(request, fmu_kind):
    path, points = _fmu(request, fmu_kind)
    _check(path, points, "outputs")


@pytest.mark.slow  # an instance per perturbation
@pytest.mark.parametrize("fmu_kind", KINDS)
def test_initial_unknowns_depend_on_exactly_the_declared_variables(request, fmu_kind):
    path, points = _fmu(request, fmu_kind)
    _check(path, points, "initial")


ME_POINTS = (((0.4, 0.7, 0.02), 1.5), ((-0.3, -5.0, -0.1), -2.0), ((1.2, 0.0, 0.0), 0.0))


@pytest.mark.slow
def test_model_exchange_derivatives_depend_on_exactly_the_declared_knowns(native, tmp_path):
    """The native plant's Derivatives (Model Exchange, continuous-time mode): perturbing a
    continuous state (fmi2SetContinuousStates) or the input changes exactly the derivatives
    that list it, by the same rules as above."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Model, fmi2Real

    path = native
    md = read_model_description(str(path))
    assert md.modelExchange is not None and md.derivatives
    states = [u.variable.derivative.name for u in md.derivatives]
    vr = {v.name: v.valueReference for v in md.modelVariables}
    decl = {u.variable.name: {d.name for d in u.dependencies} for u in md.derivatives}
    f = FMU2Model(guid=md.guid, unzipDirectory=extract(str(path), str(tmp_path / "me")),
                  modelIdentifier=md.modelExchange.modelIdentifier, instanceName="dep_me")
    f.instantiate()
    der_vrs = [vr[name] for name in decl]

    def derivatives(x, E) -> dict[str, float]:
        f.setReal([vr["E"]], [E])
        f.setContinuousStates((fmi2Real * len(x))(*x), len(x))
        return dict(zip(decl, f.getReal(der_vrs)))

    witnessed, undeclared = set(), []
    try:
        f.setupExperiment(startTime=0.0)
        f.enterInitializationMode()
        f.exitInitializationMode()
        f.newDiscreteStates()
        f.enterContinuousTimeMode()
        for x, E in ME_POINTS:
            base = derivatives(x, E)
            knowns = {s: (list(x), E) for s in states}
            for i, s in enumerate(states):
                knowns[s][0][i] = x[i] + DELTA * max(abs(x[i]), 1.0)
            knowns["E"] = (list(x), E + DELTA * max(abs(E), 1.0))
            for known, (xp, Ep) in knowns.items():
                after = derivatives(xp, Ep)
                assert _same(derivatives(x, E), base)  # undone: back to the baseline
                for d in decl:
                    if after[d] != base[d] and known not in decl[d]:
                        undeclared.append(f"{d} changes with {known} at x = {x}, E = {E}")
                    if changed(base[d], after[d]):
                        witnessed.add((d, known))
    finally:
        f.terminate()
        f.freeInstance()
    assert not undeclared, "not declared: " + "; ".join(undeclared)
    never = [f"{d} <- {k}" for d, ks in decl.items() for k in sorted(ks) if (d, k) not in witnessed]
    assert not never, "declared but never seen: " + ", ".join(never)
