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

PLANT = "plant"
CONTROLLER = "controller"


class AlgebraicLoopError(ValueError):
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

    Names not in the map are the contract names themselves.
    """
    if path is None:
        return {PLANT: {}, CONTROLLER: {}}
    data = json.loads(Path(path).read_text())
    if not isinstance(data, dict) or set(data) - {PLANT, CONTROLLER}:
        raise ValueError(
            f"name map {path}: expected an object with keys 'plant' and/or 'controller', "
            f"got {sorted(data) if isinstance(data, dict) else type(data).__name__}"
        )
    out = {PLANT: {}, CONTROLLER: {}}
    for role, mapping in data.items():
        if not isinstance(mapping, dict) or not all(
            isinstance(k, str) and isinstance(v, str) for k, v in mapping.items()
        ):
            raise ValueError(f"name map {path}: '{role}' must map contract names to strings")
        out[role] = dict(mapping)
    return out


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
