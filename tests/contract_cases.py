"""Bad-input cases generated from the contract's bounds (fmu_src.contract), for every FMU.

One generator: for each parameter, the values its declared bound or codes exclude, with
the words the FMU must answer them with, written here from the bound's meaning (not with
the FMUs' own checking code), and the edge values the bound admits.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from fmu_src.contract import CONTROLLER_VARIABLES, PLANT_VARIABLES, Var


@dataclass(frozen=True)
class Case:
    """One value for one parameter, and what the FMU must say of it (None: accepted)."""

    name: str
    kind: str  # which rule the value tests
    value: float | int
    words: str | None  # the end of 'parameter NAME = VALUE ...', None when the value is valid

    @property
    def id(self) -> str:
        return f"{self.name}-{self.kind}"


def cases(v: Var) -> list[Case]:
    """Values that break v's rule (with the expected words) and edges it admits."""
    if v.codes is not None:
        codes = sorted(int(c) for c in v.codes)
        return [Case(v.name, "code-below", codes[0] - 1, "is not a known code"),
                Case(v.name, "code-above", codes[-1] + 1, "is not a known code"),
                Case(v.name, "code-lowest", codes[0], None)]
    b = v.bound
    if b is None:
        return []
    out = [Case(v.name, "nan", math.nan, "is not finite")]
    if b.allow_inf:
        out.append(Case(v.name, "+inf-allowed", math.inf, None))
    else:
        out.append(Case(v.name, "+inf", math.inf, "is not finite"))
    if b.lower is None:
        out.append(Case(v.name, "-inf", -math.inf, "is not finite"))
        out.append(Case(v.name, "negative", -1.0, None))
    else:
        rule = f"must be {'>' if b.lower_strict else '>='} {b.lower:g}"
        out.append(Case(v.name, "-inf", -math.inf, rule))
        out.append(Case(v.name, "below", b.lower - 1.0, rule))
        out.append(Case(v.name, "at-lower", b.lower, rule if b.lower_strict else None))
    if b.upper is not None:
        out.append(Case(v.name, "above", b.upper + 1.0, f"must be <= {b.upper:g}"))
    return out


def parameter_cases(variables: tuple[Var, ...], one_per_rule: bool = False) -> list[Case]:
    """Cases for every parameter; one_per_rule: only the first parameter of each distinct
    rule (bound or codes), for implementations whose check is one generic code path."""
    out: list[Case] = []
    seen: set = set()
    for v in variables:
        if v.causality != "parameter" or v.type == "Boolean":
            continue
        rule = (v.bound, v.codes)
        if one_per_rule and rule in seen:
            continue
        seen.add(rule)
        out += cases(v)
    return out


PLANT_CASES = parameter_cases(PLANT_VARIABLES)
PLANT_RULE_CASES = parameter_cases(PLANT_VARIABLES, one_per_rule=True)
CONTROLLER_CASES = parameter_cases(CONTROLLER_VARIABLES)
CONTROLLER_RULE_CASES = parameter_cases(CONTROLLER_VARIABLES, one_per_rule=True)
