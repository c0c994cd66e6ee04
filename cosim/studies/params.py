"""Parameters in one place: what an FMU declares (`cosim params`), and what a run changed.

`fmu_parameters` lists every parameter of an FMU as its modelDescription declares it
(start, unit, min, max, description), and, for an FMU of this project's contract
(recognised by its model description text), the contract's own words beside it: the
strict bound or the codes a modelDescription cannot state, and where the default comes
from (fmu_src.contract.PARAMETER_SOURCES). A foreign FMU's parameters have the source
"FMU": the modelDescription is all there is.

`run_parameters` compares a run's start values with the FMUs' defaults: which values
differ, per FMU, and which parameters both FMUs have (the controller's model of the plant)
with different values, a model mismatch. The run path prints it above the table, writes it
beside the CSV and `.npy` as `<stem>.json` and puts it under the figure's title.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

from cosim.master.connections import CONTROLLER, PLANT, fmu_name
from cosim.master.fmu_files import read_description
from fmu_src import contract

# FMI 2.0 and 3.0 type names -> the kind a value is read as
KINDS = {"Real": "Real", "Float64": "Real", "Float32": "Real", "Boolean": "Boolean",
         "Integer": "Integer", "Enumeration": "Integer",
         **{f"{s}Int{n}": "Integer" for s in ("", "U") for n in (8, 16, 32, 64)}}
_DESCRIPTIONS = {contract.PLANT_DESCRIPTION: PLANT, contract.CONTROLLER_DESCRIPTION: CONTROLLER}
_VARIABLES = {PLANT: contract.PLANT_VARIABLES, CONTROLLER: contract.CONTROLLER_VARIABLES}
FOREIGN_SOURCE = "FMU"  # the source of a foreign FMU's defaults: its modelDescription


@dataclass(frozen=True)
class FmuInfo:
    """What the --set checks and the listings read of one FMU's modelDescription."""

    path: Path
    variables: dict  # name -> fmpy ModelVariable, in the FMU's order
    display_units: dict[str, dict[str, tuple[float, float]]]  # unit -> display -> (factor, offset)
    contract_role: str | None  # PLANT or CONTROLLER for this project's FMUs, else None

    @property
    def name(self) -> str:
        """The FMU's file name."""
        return self.path.name

    def settable(self) -> list[str]:
        """The names of its parameters and inputs, in its order."""
        return [n for n, v in self.variables.items() if v.causality in ("parameter", "input")]

    def parameters(self) -> list[str]:
        """The names of its parameters, in its order."""
        return [n for n, v in self.variables.items() if v.causality == "parameter"]

    def default(self, name: str) -> float | int | bool | str | None:
        """The start value of variable `name`, typed."""
        v = self.variables[name]
        return typed_start(v.type, v.start)


def read_fmu(path: str | Path, role: str | None = None) -> FmuInfo:
    """The modelDescription of the FMU at path, as FmuInfo; UserError naming the file (and
    the role it was given for) when it is missing or cannot be read as an FMU."""
    path = Path(path)
    md = read_description(path, role)
    units = {u.name: {d.name: (float(d.factor), float(d.offset)) for d in u.displayUnits}
             for u in md.unitDefinitions}
    return FmuInfo(path, {v.name: v for v in md.modelVariables}, units,
                   contract_role(md.description or ""))


def contract_role(description: str) -> str | None:
    """PLANT or CONTROLLER when a modelDescription's description is this project's (the
    native FMUs add their own words after it), else None."""
    return next((role for text, role in _DESCRIPTIONS.items() if description.startswith(text)),
                None)


def typed_start(kind: str, start: str | None) -> float | int | bool | str | None:
    """A modelDescription's start text as a value of its kind (None without a start)."""
    if start is None:
        return None
    kind = KINDS.get(kind, kind)
    if kind == "Real":
        return float(start)
    if kind == "Integer":
        return int(start)
    if kind == "Boolean":
        return str(start).lower() in ("true", "1")
    return start


@dataclass(frozen=True)
class Parameter:
    """One parameter of an FMU, as `cosim params` lists it."""

    role: str
    fmu: str  # file name
    name: str
    type: str
    start: float | int | bool | str | None
    unit: str | None
    min: float | None
    max: float | None
    valid: str | None  # the contract's rule in words ('> 0', '1 = ..., 2 = ...'), if known
    variability: str
    description: str
    source: str  # where the default comes from


def fmu_parameters(role: str, path: str | Path) -> list[Parameter]:
    """Every parameter of the FMU at path, in its order, with the contract's rule and
    source when it is one of this project's FMUs (of either role), else source "FMU"."""
    info = read_fmu(path, role)
    declared = {v.name: v for v in _VARIABLES.get(info.contract_role, ())}
    out = []
    for name in info.parameters():
        v = info.variables[name]
        own = declared.get(name)
        out.append(Parameter(
            role, info.name, name, v.type, info.default(name), v.unit or _declared_unit(v),
            _number(v.min), _number(v.max), own.rule if own is not None else None,
            v.variability or "", own.description if own is not None else (v.description or ""),
            contract.PARAMETER_SOURCES.get(name, FOREIGN_SOURCE) if own is not None
            else FOREIGN_SOURCE))
    return out


def _declared_unit(v) -> str | None:
    declared = getattr(v, "declaredType", None)
    return getattr(declared, "unit", None) if declared is not None else None


def _number(text) -> float | None:
    return None if text is None else float(text)


def in_degrees(value: object, unit: str | None) -> str:
    """' (60 deg)' for an angle or angular rate in rad, else ''."""
    if unit is None or not unit.startswith("rad") or not isinstance(value, float):
        return ""
    shown = contract.UNITS.get(unit, ({}, ()))[1]
    if not shown or not math.isfinite(value):
        return ""
    name, factor = shown[0]
    return f" ({value * factor:.6g} {name})"


def value_text(value: object, unit: str | None) -> str:
    """A value with its unit and, for angles, in degrees: '1.0472 rad (60 deg)'."""
    if isinstance(value, bool):
        text = "true" if value else "false"
    elif isinstance(value, float):
        text = f"{value:.6g}"
    else:
        text = str(value)
    return f"{text} {unit}{in_degrees(value, unit)}" if unit else text


@dataclass(frozen=True)
class Change:
    """A start value a run gives that differs from the FMU's default."""

    role: str
    name: str  # contract name
    value: float | int | bool
    default: float | int | bool | str | None
    unit: str | None


@dataclass(frozen=True)
class Mismatch:
    """A parameter both FMUs have (the controller's model of the plant), with two values."""

    name: str
    plant: float | int | bool
    controller: float | int | bool
    unit: str | None


@dataclass(frozen=True)
class RunParameters:
    """What a run changed from the FMUs' defaults and where the FMUs disagree."""

    fmus: dict[str, str]  # role -> FMU file name
    changes: tuple[Change, ...]
    mismatches: tuple[Mismatch, ...]

    def _changed_words(self) -> list[str]:
        """'m1 = 0.06 kg (default 0.05) in both FMUs', then per FMU."""
        by_role = {role: {c.name: c for c in self.changes if c.role == role} for role in self.fmus}
        plant, ctrl = by_role.get(PLANT, {}), by_role.get(CONTROLLER, {})
        both = [n for n in plant if n in ctrl and plant[n].value == ctrl[n].value]
        words = [f"{_change_text(plant[n])} in both FMUs" for n in both]
        for role, changes in by_role.items():
            rest = [_change_text(c) for n, c in changes.items() if n not in both]
            if rest:
                words.append(f"{role} ({self.fmus[role]}): " + ", ".join(rest))
        return words

    def lines(self) -> list[str]:
        """The words printed above the table: the changed values, then any mismatch."""
        words = self._changed_words()
        out = ["parameters: " + ("; ".join(words) if words else
                                 "every parameter at the FMUs' defaults")]
        if self.mismatches:
            out.append("model mismatch (the controller's model differs from the plant): "
                       + ", ".join(_mismatch_text(m) for m in self.mismatches))
        return out

    def subtitle(self) -> str:
        """One line for a figure: the changed values and any mismatch, or ''."""
        words = self._changed_words()
        text = "; ".join(words)
        if self.mismatches:
            text += ("; " if text else "") + "model mismatch: " + ", ".join(
                _mismatch_text(m) for m in self.mismatches)
        return text

    def as_dict(self) -> dict:
        """The same as JSON-ready data (values in the FMUs' units)."""
        return {
            "fmus": dict(self.fmus),
            "changed": {role: {c.name: {"value": c.value, "default": c.default, "unit": c.unit}
                               for c in self.changes if c.role == role} for role in self.fmus},
            "model_mismatch": [{"name": m.name, "plant": m.plant, "controller": m.controller,
                                "unit": m.unit} for m in self.mismatches],
        }

    def write_sidecar(self, data_file: str | Path, **extra: object) -> Path:
        """`<stem>.json` beside a run's CSV and `.npy`: as_dict with the data files' names
        and `extra` (scenario, law, step size, ...)."""
        data_file = Path(data_file)
        path = data_file.with_suffix(".json")
        doc = {"csv": data_file.with_suffix(".csv").name, "npy": data_file.with_suffix(".npy").name,
               **extra, "parameters": self.as_dict()}
        path.write_text(json.dumps(doc, indent=2, allow_nan=True) + "\n")
        return path


def _change_text(c: Change) -> str:
    return f"{c.name} = {value_text(c.value, c.unit)} (default {value_text(c.default, None)})"


def _mismatch_text(m: Mismatch) -> str:
    return (f"{m.name}: plant {value_text(m.plant, m.unit)}, "
            f"controller {value_text(m.controller, m.unit)}")


def run_parameters(fmus: dict[str, str | Path], values: dict[str, dict[str, object]],
                   name_map: dict[str, dict[str, str]] | None = None) -> RunParameters:
    """The start values a run gives the FMUs ({role: {contract name: value}}, as --set
    gives them) against the FMUs' defaults, and the shared parameters whose values differ."""
    name_map = name_map or {}
    infos = {role: read_fmu(path, role) for role, path in fmus.items()}
    changes = []
    for role, info in infos.items():
        for name, value in values.get(role, {}).items():
            fname = fmu_name(name_map, role, name)
            if fname in info.variables and value != info.default(fname):
                changes.append(Change(role, name, value, info.default(fname),
                                      info.variables[fname].unit))
    mismatches = []
    if PLANT in infos and CONTROLLER in infos:
        contract_names = {fname: name for name, fname in name_map.get(PLANT, {}).items()}
        for fname in infos[PLANT].parameters():
            name = contract_names.get(fname, fname)
            cname = fmu_name(name_map, CONTROLLER, name)
            if infos[CONTROLLER].variables.get(cname) is None or \
                    infos[CONTROLLER].variables[cname].causality != "parameter":
                continue
            p = values.get(PLANT, {}).get(name, infos[PLANT].default(fname))
            c = values.get(CONTROLLER, {}).get(name, infos[CONTROLLER].default(cname))
            if p != c:
                mismatches.append(Mismatch(name, p, c, infos[PLANT].variables[fname].unit))
    return RunParameters({role: info.name for role, info in infos.items()}, tuple(changes),
                         tuple(mismatches))


def for_run(plant: str | Path, controller: str | Path, sets: dict[str, dict[str, object]],
            name_map: dict[str, dict[str, str]] | None = None,
            e_max: float | None = None) -> RunParameters:
    """run_parameters of a `cosim run`: its --set values (and the controller's Ts that
    follows the step), with E_max = e_max under them when a limit is given (--e-max, or
    law 1's none), as the scenarios' start values take them."""
    values = {role: dict(v) for role, v in sets.items()}
    if e_max is not None:
        values.setdefault(CONTROLLER, {}).setdefault("E_max", e_max)
    return run_parameters({PLANT: plant, CONTROLLER: controller}, values, name_map)
