"""The call plan: which FMI get and set calls a communication point makes, grouped by
variable type, from the connections (pure: no FMU is touched).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from .connections import Connection

# --- the call plan: which FMI calls a communication point makes, by type ---------------

KINDS = ("Real", "Integer", "Boolean")  # the FMI 2.0 get/set families the master uses
_KIND_OF_TYPE = {"Real": "Real", "Integer": "Integer", "Enumeration": "Integer",
                 "Boolean": "Boolean"}


class VariableTypeError(TypeError):
    """A variable of a type the master cannot read, or a connection between two types."""


@dataclass(frozen=True)
class VarInfo:
    """What the call plan needs to know of one FMI variable."""

    name: str
    vr: int
    type: str  # the modelDescription's type: Real, Integer, Enumeration, Boolean, String
    causality: str
    variability: str | None


@dataclass(frozen=True)
class Call:
    """One FMI call of the plan on `slave`: of the variables vrs, all of `kind`, on the
    kind's staging array from `offset` on."""

    slave: str
    kind: str
    vrs: tuple[int, ...]
    offset: int


class Get(Call):
    """fmi2Get<kind>(slave, vrs) into the kind's staging array from `offset` on."""


class Set(Call):
    """fmi2Set<kind>(slave, vrs) from the kind's staging array from `offset` on (the
    first entries of the source's get)."""


@dataclass(frozen=True)
class Source:
    """Where a recorded value is after the exchange: kind's staging array, index."""

    kind: str
    index: int


@dataclass(frozen=True)
class CallPlan:
    """The FMI calls of one communication point and where the recorded values land.

    `exchange` runs at every point, `recording` (the gets of values no connection
    needs) only at the points that are recorded. Staging arrays are one per kind, of
    `sizes[kind]` entries; entry 0 of the Real one is left to the recorder (time).
    """

    exchange: tuple[Get | Set, ...]
    recording: tuple[Get, ...]
    sources: tuple[Source, ...]
    sizes: tuple[tuple[str, int], ...]


def kind_of(slave: str, var: VarInfo) -> str:
    """The get/set family of a variable; VariableTypeError naming it if there is none."""
    kind = _KIND_OF_TYPE.get(var.type)
    if kind is None:
        raise VariableTypeError(
            f"{slave}.{var.name}: type {var.type} is not supported "
            f"(Real, Integer, Enumeration, Boolean)")
    return kind


def plan_calls(
    variables: Mapping[str, Mapping[str, VarInfo]],
    feedthrough: Mapping[str, Mapping[str, set[str]]],
    connections: Sequence[Connection],
    record: Mapping[str, Sequence[str]],
    scheme: str = "gauss-seidel",
) -> CallPlan:
    """The calls of one communication point, made from the variables' descriptions only.

    `connections` are in evaluation order. Consecutive connections between the same two
    slaves and of the same kind are one get on the source and one set on the destination,
    from the same staging entries. Gauss-Seidel sets each group right after its get;
    Jacobi makes every get before any set. A recorded variable is taken

    - for a connected input, from the value the exchange sets;
    - else from the last get of its kind on its slave, when no input set after that get
      can change it (a parameter, an input, a constant, fixed or tunable variable, or an
      output whose declared dependencies exclude those inputs);
    - else from one more get of its kind on its slave after the exchange, made only at
      recorded points.

    Raises KeyError for an unknown variable and VariableTypeError for an unsupported type
    or a connection between different types, naming the variables.
    """
    if scheme not in ("gauss-seidel", "jacobi"):
        raise ValueError(f"scheme = {scheme!r} must be 'gauss-seidel' or 'jacobi'")
    gets, sets = _group(variables, connections)
    if scheme == "gauss-seidel":
        order = [op for g in range(len(gets)) for op in (("get", g), ("set", g))]
    else:
        order = [("get", g) for g in range(len(gets))] + [("set", g) for g in range(len(sets))]
    n_exchange_gets = len(gets)
    where: list[tuple[int, int]] = []  # per recorded value: (get, position in it)
    for slave, names in record.items():
        _place(slave, names, variables, feedthrough.get(slave, {}), gets, sets, order, where)

    offsets: list[int] = []
    sizes = {kind: (1 if kind == "Real" else 0) for kind in KINDS}  # Real entry 0: time
    for _, kind, vrs in gets:
        offsets.append(sizes[kind])
        sizes[kind] += len(vrs)
    made_gets = [Get(s, kind, tuple(vrs), offsets[g]) for g, (s, kind, vrs) in enumerate(gets)]
    exchange = tuple(made_gets[g] if op == "get"
                     else Set(sets[g][0], sets[g][1], tuple(sets[g][2]), offsets[sets[g][3]])
                     for op, g in order)
    sources = tuple(Source(gets[g][1], offsets[g] + pos) for g, pos in where)
    return CallPlan(exchange, tuple(made_gets[n_exchange_gets:]), sources,
                    tuple(sizes.items()))


_Gets = list[tuple[str, str, list[int]]]  # (slave, kind, vrs)
_Sets = list[tuple[str, str, list[int], int]]  # (slave, kind, vrs, source get)


def _info(variables: Mapping[str, Mapping[str, VarInfo]], slave: str, name: str) -> VarInfo:
    try:
        return variables[slave][name]
    except KeyError:
        raise KeyError(f"{slave}: no variable named '{name}'") from None


def _group(variables: Mapping[str, Mapping[str, VarInfo]], connections: Sequence[Connection]
           ) -> tuple[_Gets, _Sets]:
    """The exchange's gets and sets: consecutive connections between the same two slaves
    and of the same kind are one get and one set, from the same staging entries."""
    gets: _Gets = []
    sets: _Sets = []
    last_key = None
    for c in connections:
        src, dst = _info(variables, c.src, c.src_var), _info(variables, c.dst, c.dst_var)
        kind = kind_of(c.src, src)
        if kind_of(c.dst, dst) != kind or src.type != dst.type:
            raise VariableTypeError(
                f"connection {c.src}.{c.src_var} -> {c.dst}.{c.dst_var}: {c.src}.{c.src_var} "
                f"is {src.type}, {c.dst}.{c.dst_var} is {dst.type}")
        key = (c.src, c.dst, kind)
        if key == last_key:
            gets[-1][2].append(src.vr)
            sets[-1][2].append(dst.vr)
        else:
            gets.append((c.src, kind, [src.vr]))
            sets.append((c.dst, kind, [dst.vr], len(gets) - 1))
        last_key = key
    return gets, sets


def _place(slave: str, names: Sequence[str], variables: Mapping[str, Mapping[str, VarInfo]],
           feed: Mapping[str, set[str]], gets: _Gets, sets: _Sets,
           order: list[tuple[str, int]], where: list[tuple[int, int]]) -> None:
    """Where each recorded variable of one slave is taken (see plan_calls), appended to
    `where`; a variable read by the last get of its kind joins that get, and the rest are
    read by one more get per kind, appended to `gets`."""
    by_vr = {(_KIND_OF_TYPE.get(v.type), v.vr): v for v in variables.get(slave, {}).values()}
    set_here = {(sets[g][1], vr): (sets[g][3], pos) for kind, g in order
                if kind == "set" and sets[g][0] == slave for pos, vr in enumerate(sets[g][2])}
    late: dict[str, list[tuple[int, int]]] = {}  # kind -> [(index in where, vr)]
    for var_name in names:
        var = _info(variables, slave, var_name)
        kind = kind_of(slave, var)
        mine = [n for n, (op, g) in enumerate(order)
                if op == "get" and gets[g][0] == slave and gets[g][1] == kind]
        last = mine[-1] if mine else None
        later = {by_vr[(sets[g][1], vr)].name for n, (op, g) in enumerate(order)
                 if op == "set" and sets[g][0] == slave and (last is None or n > last)
                 for vr in sets[g][2] if (sets[g][1], vr) in by_vr}
        deps = feed.get(var_name)
        if (kind, var.vr) in set_here:  # a connected input: the value the exchange sets
            where.append(set_here[(kind, var.vr)])
        elif last is not None and (
                var.causality in ("parameter", "calculatedParameter", "input")
                or var.variability in ("constant", "fixed", "tunable")
                or (deps is not None and not deps & later)
                or not later):
            buf = gets[order[last][1]][2]
            if var.vr not in buf:
                buf.append(var.vr)
            where.append((order[last][1], buf.index(var.vr)))
        else:
            late.setdefault(kind, []).append((len(where), var.vr))
            where.append((-1, -1))
    for kind, entries in late.items():
        vrs: list[int] = []
        for n, vr in entries:
            if vr not in vrs:
                vrs.append(vr)
            where[n] = (len(gets), vrs.index(vr))
        gets.append((slave, kind, vrs))
