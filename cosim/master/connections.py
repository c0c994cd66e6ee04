"""Connections between FMUs by contract name, name maps, and the call order.

The connections are given by the caller as (source role, contract name) -> (destination
role, contract name) pairs (the studies derive the plant-controller loop from the
contract); a name map lets an FMU whose variables are named otherwise take either role.
The order in which the connections are evaluated at a communication point follows from
the FMUs' declared output dependencies (ModelStructure), not from their names.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from .errors import UnknownName, UserError, did_you_mean

PLANT = "plant"
CONTROLLER = "controller"


class AlgebraicLoopError(UserError):
    """The connections form a cycle through direct feedthrough."""


@dataclass(frozen=True)
class Connection:
    """An output of one FMU instance feeding an input of another (FMU variable names)."""

    src: str  # instance (role) name
    src_var: str
    dst: str
    dst_var: str


def load_name_map(path: str | Path | None) -> dict[str, dict[str, str]]:
    """Read a name map: JSON {"plant": {contract: fmu name}, "controller": {...}}.

    Names not in the map are the contract names themselves. UserError naming the file, and
    the line and column of a JSON mistake, when it cannot be read or is not such a map.
    """
    if path is None:
        return {PLANT: {}, CONTROLLER: {}}
    data = _read_json(Path(path))
    if not isinstance(data, dict):
        raise UserError(f"name map {path}: expected an object with keys 'plant' and/or "
                        f"'controller', got {_json_kind(data)}")
    for role in data:
        if role not in (PLANT, CONTROLLER):
            raise UnknownName(f"name map {path}: key {role!r} must be 'plant' or "
                              f"'controller'{did_you_mean(role, (PLANT, CONTROLLER))}")
    out = {PLANT: {}, CONTROLLER: {}}
    for role, mapping in data.items():
        if not isinstance(mapping, dict):
            raise UserError(f"name map {path}: '{role}' must be an object of contract name: "
                            f"FMU name, got {_json_kind(mapping)}")
        for key, value in mapping.items():
            if not isinstance(value, str):
                raise UserError(f"name map {path}: {role} '{key}' must map to a variable name "
                                f"in double quotes, got {_json_kind(value)} {json.dumps(value)}")
        out[role] = dict(mapping)
    return out


_JSON_WORDS = {  # the json module's words, as a person would say them
    "Expecting property name enclosed in double quotes": "expected a name in double quotes",
    "Expecting value": "expected a value",
    "Expecting ',' delimiter": "expected a comma",
    "Expecting ':' delimiter": "expected a colon",
    "Extra data": "more text after the end of the object",
}


def _read_json(path: Path) -> object:
    """The JSON in the file, or UserError naming it (and where it goes wrong)."""
    if not path.is_file():
        raise UserError(f"name map {path} " + ("is a folder, not a JSON file" if path.is_dir()
                                               else "does not exist"))
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise UserError(f"name map {path} is not a text file (UTF-8 JSON)") from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        said = _JSON_WORDS.get(exc.msg, exc.msg[:1].lower() + exc.msg[1:])
        line = text.splitlines()[exc.lineno - 1] if text.strip() else ""
        raise UserError(f"name map {path} is not valid JSON: line {exc.lineno}, column "
                        f"{exc.colno}: {said}" + (f" (the line reads: {line.strip()})" if line
                                                   else " (the file is empty)")) from None


def _json_kind(value: object) -> str:
    """What a JSON value is, in JSON's words."""
    kinds = ((bool, "true/false"), (dict, "an object"), (list, "a list"), (str, "a string"),
             (int, "a number"), (float, "a number"), (type(None), "null"))
    return next(word for kind, word in kinds if isinstance(value, kind))


def check_name_map(name_map: dict[str, dict[str, str]], variables: dict[str, set[str]],
                   files: dict[str, str | Path], source: str | Path | None = None) -> None:
    """UnknownName when the map names, for a role, an FMU variable its FMU lacks: the map's
    file, the entry, the FMU's file and the closest names it has."""
    where = f"name map {source}" if source is not None else "the name map"
    for role, mapping in name_map.items():
        if role not in variables:
            continue
        for contract_name, fmu_var in mapping.items():
            if fmu_var not in variables[role]:
                raise UnknownName(
                    f"{where}: {role} '{contract_name}' -> '{fmu_var}': the {role} FMU "
                    f"{files[role]} has no variable '{fmu_var}'"
                    f"{did_you_mean(fmu_var, variables[role])}")


def fmu_name(name_map: dict[str, dict[str, str]], role: str, contract_name: str) -> str:
    """The FMU's own name for a contract variable."""
    return name_map.get(role, {}).get(contract_name, contract_name)


def named_connections(pairs: Sequence[tuple[tuple[str, str], tuple[str, str]]],
                      name_map: dict[str, dict[str, str]]) -> list[Connection]:
    """Connections from ((source role, contract name), (destination role, contract name))
    pairs, the name map applied."""
    return [
        Connection(s, fmu_name(name_map, s, sv), d, fmu_name(name_map, d, dv))
        for (s, sv), (d, dv) in pairs
    ]


Needs = dict[str, dict[str, frozenset[str] | None]]  # role -> FMU name -> causalities (None: any)


def loop_needs(connections: Sequence[Connection],
               start_names: dict[str, Sequence[str]] | None = None) -> Needs:
    """What a run needs of each role's FMU: each connection's source as an output and its
    destination as an input, and each start value's variable (of any causality)."""
    needs: Needs = {}
    for c in connections:
        needs.setdefault(c.src, {})[c.src_var] = frozenset({"output"})
        needs.setdefault(c.dst, {})[c.dst_var] = frozenset({"input"})
    for role, names in (start_names or {}).items():
        for name in names:
            needs.setdefault(role, {}).setdefault(name, None)
    return needs


def _fits(needs: dict[str, frozenset[str] | None], causality: dict[str, str]) -> bool:
    return all(n in causality and (ok is None or causality[n] in ok) for n, ok in needs.items())


def check_roles(needs: Needs, causality: dict[str, dict[str, str]],
                files: dict[str, str | Path]) -> None:
    """UserError when an FMU lacks a variable its role needs (or has it with another
    causality): the file, the variable, the closest names; FMUs given the wrong way round,
    or an FMU that has what the other role needs instead, are said to be so."""
    wrong = [role for role in needs if not _fits(needs[role], causality[role])]
    if not wrong:
        return
    if len(needs) == 2:
        a, b = needs
        if _fits(needs[a], causality[b]) and _fits(needs[b], causality[a]):
            raise UserError(f"the {a} FMU {files[a]} is a {b} and the {b} FMU {files[b]} is a "
                            f"{a}: they are given the wrong way round (swap them)")
        for role, other in ((a, b), (b, a)):
            if role in wrong and _fits(needs[other], causality[role]):
                raise UserError(f"the {role} FMU {files[role]} is a {other}, not a {role}: it has "
                                f"the variables the loop needs of a {other}, not those of a "
                                f"{role} (it has "
                                f"{_first_problem(role, needs[role], causality[role])})")
    role = wrong[0]
    raise UnknownName(f"the {role} FMU {files[role]} has "
                      f"{_first_problem(role, needs[role], causality[role], True)}")


def _first_problem(role: str, needs: dict[str, frozenset[str] | None],
                   causality: dict[str, str], hint: bool = False) -> str:
    """'no variable 'E' (...)' or ''theta1' as an output, not an input'."""
    for name, ok in needs.items():
        if name not in causality:
            near = did_you_mean(name, causality) if hint else ""
            return (f"no variable '{name}', which the loop needs{near}" +
                    ("; a name map can give the FMU's own name for it" if hint else ""))
        if ok is not None and causality[name] not in ok:
            return (f"'{name}' as an {causality[name]}, where the loop needs it as an "
                    f"{' or '.join(sorted(ok))}")
    return "nothing"


def evaluation_order(
    connections: list[Connection], feedthrough: dict[str, dict[str, set[str]]]
) -> list[Connection]:
    """Connections in an order where every source output is final when it is read.

    feedthrough[instance][output] is the set of that instance's inputs the output
    depends on at the same instant (from ModelStructure/Outputs). An output is ready
    once all of those inputs that are connected have been set. Raises
    AlgebraicLoopError when no such order exists.
    """
    connected_inputs = {(c.dst, c.dst_var) for c in connections}
    done: set[tuple[str, str]] = set()  # inputs set so far
    pending = list(connections)
    order: list[Connection] = []
    while pending:
        ready = []
        for c in pending:
            needs = feedthrough.get(c.src, {}).get(c.src_var, set())
            if all((c.src, i) in done or (c.src, i) not in connected_inputs for i in needs):
                ready.append(c)
        if not ready:
            loop = ", ".join(f"{c.src}.{c.src_var} -> {c.dst}.{c.dst_var}" for c in pending)
            raise AlgebraicLoopError(f"algebraic loop through direct feedthrough: {loop}")
        for c in ready:
            pending.remove(c)
            order.append(c)
            done.add((c.dst, c.dst_var))
    return order
