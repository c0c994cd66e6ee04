"""`--set [ROLE.]NAME=VALUE`: start values from the command line, checked against the FMUs'
modelDescriptions before anything runs.

`plant.NAME=VALUE` and `controller.NAME=VALUE` set one FMU's variable (a model mismatch
when the controller's model of the plant is set apart from the plant). `NAME=VALUE`
without a role sets every FMU that has a parameter of that name: `m1=0.06` the plant's m1
and the controller's model of it alike, a true change of the plant; a name only one FMU
has (`lambda`, `theta1_limit`) goes to that one. The name is the contract name (a name map
applies, as for the connections); the value is read by the variable's type (Real, Integer
or Enumeration, Boolean, in FMI 2.0's or 3.0's names), with an optional unit suffix for a
Real (`60deg`, `-5deg/s`, `50g`: the variable's unit or one of its display units, those the
FMU declares and, for rad, rad/s, rad/s2 and rad/s3, deg, deg/s, deg/s2 and deg/s3), must
lie within the declared min and max, and, for a variable of this project's contract,
within its bound or codes (fmu_src.contract: strict bounds and codes that a
modelDescription cannot state). A misspelt name is answered with the closest valid ones.
"""

from __future__ import annotations

import math
from pathlib import Path

from cosim.master.connections import CONTROLLER, PLANT, fmu_name
from cosim.master.errors import UserError, did_you_mean
from fmu_src import contract

from .params import KINDS, FmuInfo, read_fmu
from .wiring import VARIABLES

ROLES = (PLANT, CONTROLLER)
CONTRACT = {role: {v.name: v for v in variables} for role, variables in VARIABLES.items()}
FORM = "expected ROLE.NAME=VALUE or NAME=VALUE, e.g. plant.m1=0.06 or m1=0.06 (both FMUs)"


class SettingError(UserError):
    """A --set that names no variable, has the wrong type or breaks a bound."""


def parse_sets(items: list[str] | None) -> list[tuple[str | None, str, str, str]]:
    """[(role or None, name, text, item)] from '[ROLE.]NAME=VALUE' items, in order; role
    None for a name without one (every FMU that has it)."""
    out = []
    for item in items or []:
        key, sep, text = item.partition("=")
        role, dot, name = key.strip().partition(".")
        if role not in ROLES or not dot:
            role, name = None, key.strip()
        if not sep or not name.strip() or not text.strip():
            raise SettingError(f"--set {item}: {FORM}")
        out.append((role, name.strip(), text.strip(), item))
    return out


# parameter names are short (m1, Ra, k1): a misspelt one is further from them in difflib's
# ratio than a misspelt long name (mass1 and m1 are 0.57 apart), so when nothing is within
# errors.closest's 0.6, the names within this are offered
PARAMETER_CUTOFF = 0.5


def _closest(name: str, candidates: list[str]) -> str:
    """" (did you mean 'm1'?); `cosim params` lists every parameter"."""
    near = did_you_mean(name, candidates) or did_you_mean(name, candidates, PARAMETER_CUTOFF)
    return near + "; `cosim params` lists every parameter"


def _units(info: FmuInfo, unit: str | None) -> dict[str, tuple[float, float]]:
    """Suffix -> (factor, offset) a value of that unit may be given in: the unit itself,
    its display units in the FMU and, for angles, the contract's (deg for rad, ...)."""
    if not unit:
        return {}
    out = {unit: (1.0, 0.0)}
    if unit.startswith("rad"):
        out.update((name, (factor, 0.0)) for name, factor in contract.UNITS.get(unit, ({}, ()))[1])
    out.update(info.display_units.get(unit, {}))
    return out


def _real(text: str, item: str, kind: str, units: dict[str, tuple[float, float]]) -> float:
    """A Real from its text, in the variable's unit or with a unit suffix converted."""
    try:
        return float(text)
    except ValueError:
        pass
    for suffix in sorted(units, key=len, reverse=True):
        number = text[:-len(suffix)].strip() if text.endswith(suffix) else None
        if number:
            try:
                factor, offset = units[suffix]
                return (float(number) - offset) / factor
            except ValueError:
                break
    accepted = f"; units it takes: {', '.join(units)}" if units else ""
    raise SettingError(f"--set {item}: '{text}' is not a number ({kind}){accepted}")


def _typed(kind: str, text: str, item: str,
           units: dict[str, tuple[float, float]] | None = None) -> float | int | bool:
    base = KINDS.get(kind)
    if base == "Real":
        return _real(text, item, kind, units or {})
    if base == "Integer":
        try:
            return int(text)
        except ValueError:
            raise SettingError(f"--set {item}: '{text}' is not an integer ({kind})") from None
    if base == "Boolean":
        words = {"true": True, "1": True, "false": False, "0": False}
        if text.lower() not in words:
            raise SettingError(f"--set {item}: '{text}' is not a Boolean (true/false/1/0)")
        return words[text.lower()]
    raise SettingError(f"--set {item}: variables of type {kind} cannot be set")


def _checked(role: str, name: str, text: str, item: str, info: FmuInfo,
             name_map: dict[str, dict[str, str]]) -> float | int | bool:
    """The value of one --set for one FMU, checked against its modelDescription and, for a
    contract variable, the contract's bound or codes."""
    fname = fmu_name(name_map, role, name)
    v = info.variables.get(fname)
    where = f"{role}.{fname}"
    if v is None:
        raise SettingError(f"--set {item}: the {role} FMU ({info.name}) has no variable "
                           f"'{fname}' to set to {text}" + _closest(fname, info.settable()))
    if v.causality not in ("parameter", "input"):
        raise SettingError(f"--set {item}: {where} is {v.causality}, not a parameter or an "
                           f"input of {info.name}")
    value = _typed(v.type, text, item, _units(info, v.unit))
    if KINDS.get(v.type) == "Real" and math.isnan(value):
        raise SettingError(f"--set {item}: {where} = nan is not a number")
    if v.min is not None and value < float(v.min):
        raise SettingError(f"--set {item}: {where} = {value!r} is below its min {v.min} "
                           f"(declared by {info.name})")
    if v.max is not None and value > float(v.max):
        raise SettingError(f"--set {item}: {where} = {value!r} is above its max {v.max} "
                           f"(declared by {info.name})")
    declared = CONTRACT.get(role, {}).get(name)
    if declared is not None and v.causality == "parameter" and declared.type != "Boolean":
        problem = contract.validity(declared, value)
        if problem is not None:
            raise SettingError(f"--set {item}: {where} = {value!r} {problem} ({info.name})")
    return value


def _owners(name: str, item: str, infos: dict[str, FmuInfo],
            name_map: dict[str, dict[str, str]]) -> list[str]:
    """The roles a --set without a role goes to: every FMU with a parameter of that name,
    else every FMU with an input of that name; SettingError with the closest names else."""
    for causality in ("parameter", "input"):
        roles = [role for role, info in infos.items()
                 if getattr(info.variables.get(fmu_name(name_map, role, name)), "causality",
                            None) == causality]
        if roles:
            return roles
    files = " nor ".join(f"the {role} FMU ({info.name})" for role, info in infos.items())
    candidates = sorted({n for info in infos.values() for n in info.parameters()}
                        | {f"{role}.{n}" for role, info in infos.items() for n in info.settable()})
    role, dot, _ = name.partition(".")
    words = f"role '{role}' must be one of {', '.join(ROLES)} (or none: both FMUs); " \
        if dot else ""
    raise SettingError(f"--set {item}: {words}neither {files} has a parameter or input "
                       f"named '{name}' to set" + _closest(name, candidates))


def check_sets(items: list[str] | None, fmus: dict[str, str | Path],
               name_map: dict[str, dict[str, str]] | None = None
               ) -> dict[str, dict[str, float | int | bool]]:
    """{role: {contract name: typed value}} for the --set items, in order (a later item
    wins), each checked against every FMU it goes to (through the name map); SettingError
    naming the FMU file, the variable and the value otherwise."""
    name_map = name_map or {}
    out: dict[str, dict[str, float | int | bool]] = {role: {} for role in fmus}
    parsed = parse_sets(items)
    infos = {role: read_fmu(path, role) for role, path in fmus.items()} if parsed else {}
    for role, name, text, item in parsed:
        for target in [role] if role is not None else _owners(name, item, infos, name_map):
            out[target][name] = _checked(target, name, text, item, infos[target], name_map)
    return out


def merge(base: dict[str, dict], extra: dict[str, dict]) -> dict[str, dict]:
    """Start values of base with those of extra on top, per role."""
    out = {role: dict(values) for role, values in base.items()}
    for role, values in extra.items():
        out.setdefault(role, {}).update(values)
    return out
