"""The plant-controller loop and its recorded variables as the contract has them
(fmu_src.contract), for the master, which knows no contract and is given them.

The loop feeds every input of one FMU that the other FMU has as an output of the same
name: the plant's theta1, omega1 and tau_a to the controller, the controller's E to the
plant, in the contract's order. A run records the plant's inputs and outputs and the
controller's outputs; the controller's inputs are the plant's outputs again.
"""

from __future__ import annotations

from cosim.master.connections import CONTROLLER, PLANT, Connection, named_connections
from fmu_src import contract

VARIABLES: dict[str, tuple[contract.Var, ...]] = {
    PLANT: contract.PLANT_VARIABLES,
    CONTROLLER: contract.CONTROLLER_VARIABLES,
}


def names(role: str, *causalities: str) -> tuple[str, ...]:
    """The contract names of `role`'s variables of those causalities, in the contract's
    order."""
    return tuple(v.name for v in VARIABLES[role] if v.causality in causalities)


def unit(role: str, name: str) -> str | None:
    """The unit of `role`'s contract variable `name` (None for a variable without one);
    KeyError naming it when the contract has no such variable."""
    for v in VARIABLES[role]:
        if v.name == name:
            return v.unit
    raise KeyError(f"{role}: the contract has no variable named '{name}'")


def _loop() -> tuple[tuple[tuple[str, str], tuple[str, str]], ...]:
    pairs = []
    for src, dst in ((PLANT, CONTROLLER), (CONTROLLER, PLANT)):
        outputs = names(src, "output")
        pairs += [((src, n), (dst, n)) for n in names(dst, "input") if n in outputs]
    return tuple(pairs)


# (source role, contract name) -> (destination role, contract name)
LOOP: tuple[tuple[tuple[str, str], tuple[str, str]], ...] = _loop()
PLANT_RECORD = names(PLANT, "input", "output")
CONTROLLER_RECORD = names(CONTROLLER, "output")


def loop_connections(name_map: dict[str, dict[str, str]]) -> list[Connection]:
    """The plant-controller loop with the name map applied (FMU variable names)."""
    return named_connections(LOOP, name_map)
