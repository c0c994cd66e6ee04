"""`--set ROLE.NAME=VALUE`: start values from the command line, checked against the FMU's
modelDescription before anything runs.

The name is the contract name (a name map applies, as for the connections); the value is
read by the variable's type (Real, Integer or Enumeration, Boolean), must lie within the
declared min and max, and, for a variable of this project's contract, within its bound or
codes (fmu_src.contract: strict bounds and codes that a modelDescription cannot state).
"""

from __future__ import annotations

import math
from pathlib import Path

from fmpy import read_model_description

from cosim.master.connections import CONTROLLER, PLANT, fmu_name
from fmu_src import contract

from .wiring import VARIABLES

ROLES = (PLANT, CONTROLLER)
_CONTRACT = {role: {v.name: v for v in variables} for role, variables in VARIABLES.items()}


class SettingError(ValueError):
    """A --set that names no variable, has the wrong type or breaks a bound."""


def parse_sets(items: list[str] | None) -> list[tuple[str, str, str, str]]:
    """[(role, name, text, item)] from 'ROLE.NAME=VALUE' items, in order."""
    out = []
    for item in items or []:
        key, sep, text = item.partition("=")
        role, dot, name = key.strip().partition(".")
        if not sep or not dot or not name or not text.strip():
            raise SettingError(f"--set {item!r}: expected ROLE.NAME=VALUE, e.g. plant.m1=0.05")
        if role not in ROLES:
            raise SettingError(f"--set {item!r}: role {role!r} must be one of {', '.join(ROLES)}")
        out.append((role, name.strip(), text.strip(), item))
    return out


def _typed(kind: str, text: str, item: str) -> float | int | bool:
    if kind == "Real":
        try:
            return float(text)
        except ValueError:
            raise SettingError(f"--set {item}: {text!r} is not a number (Real)") from None
    if kind in ("Integer", "Enumeration"):
        try:
            return int(text)
        except ValueError:
            raise SettingError(f"--set {item}: {text!r} is not an integer ({kind})") from None
    if kind == "Boolean":
        words = {"true": True, "1": True, "false": False, "0": False}
        if text.lower() not in words:
            raise SettingError(f"--set {item}: {text!r} is not a Boolean (true/false/1/0)")
        return words[text.lower()]
    raise SettingError(f"--set {item}: variables of type {kind} cannot be set")


def check_sets(items: list[str] | None, fmus: dict[str, str | Path],
               name_map: dict[str, dict[str, str]] | None = None
               ) -> dict[str, dict[str, float | int | bool]]:
    """{role: {contract name: typed value}} for the --set items, each checked against the
    FMU it goes to (through the name map); SettingError naming the role, variable and value
    otherwise."""
    name_map = name_map or {}
    out: dict[str, dict[str, float | int | bool]] = {role: {} for role in fmus}
    cache: dict[str, object] = {}
    for role, name, text, item in parse_sets(items):
        path = str(fmus[role])
        md = cache.get(path) or read_model_description(path)
        cache[path] = md
        variables = {v.name: v for v in md.modelVariables}
        fname = fmu_name(name_map, role, name)
        v = variables.get(fname)
        if v is None:
            raise SettingError(f"--set {item}: the {role} FMU ({Path(path).name}) has no variable "
                               f"{fname!r}")
        if v.causality not in ("parameter", "input"):
            raise SettingError(f"--set {item}: {role}.{fname} is {v.causality}, not a parameter or "
                               "an input")
        value = _typed(v.type, text, item)
        if v.type == "Real" and math.isnan(value):
            raise SettingError(f"--set {item}: {role}.{fname} = nan is not a number")
        if v.min is not None and value < float(v.min):
            raise SettingError(f"--set {item}: {role}.{fname} = {value!r} is below its min "
                               f"{v.min} (declared by the FMU)")
        if v.max is not None and value > float(v.max):
            raise SettingError(f"--set {item}: {role}.{fname} = {value!r} is above its max "
                               f"{v.max} (declared by the FMU)")
        declared = _CONTRACT.get(role, {}).get(name)
        if declared is not None and v.causality == "parameter" and declared.type != "Boolean":
            problem = contract.validity(declared, value)
            if problem is not None:
                raise SettingError(f"--set {item}: {role}.{fname} = {value!r} {problem}")
        out[role][name] = value
    return out


def merge(base: dict[str, dict], extra: dict[str, dict]) -> dict[str, dict]:
    """Start values of base with those of extra on top, per role."""
    out = {role: dict(values) for role, values in base.items()}
    for role, values in extra.items():
        out.setdefault(role, {}).update(values)
    return out
