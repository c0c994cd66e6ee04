"""config.h of a native FMU, written from the contract (fmu_src.contract): the variable
table, the value references, the GUID, the log categories and the integrator's limits. The
C sources have no list of their own."""

from __future__ import annotations

import math

from fmu_src import contract, model
from fmu_src.contract import Var

# The log categories of every FMU (FMI 2.0 names; the FMI 3.0 writer renames them)
LOG_CATEGORIES = {
    "logStatusWarning": "Log messages with fmi2Warning status.",
    "logStatusDiscard": "Log messages with fmi2Discard status.",
    "logStatusError": "Log messages with fmi2Error status.",
    "logStatusFatal": "Log messages with fmi2Fatal status.",
    "logAll": "Log all messages.",
}


def _c_double(x: float) -> str:
    if math.isnan(x):
        return "NAN"
    if math.isinf(x):
        return "INFINITY" if x > 0 else "(-INFINITY)"
    return repr(float(x))


def _c_string(text: str) -> str:
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"') + '"'


def _c_ident(name: str) -> str:
    """A C identifier for a variable name: der(theta1) -> der_theta1."""
    return name.replace("(", "_").replace(")", "").replace(".", "_")


def config_header(variables: tuple[Var, ...], guid: str, data_header: str,
                  model_exchange: bool = False) -> str:
    """config.h of a native FMU: the variable table (names, types, causality, variability,
    start, bounds, units, codes), the GUID, the log categories and the integrator's limits,
    all written from fmu_src (the C code has no list of its own)."""
    flag = {"min": "VAR_HAS_MIN", "max": "VAR_HAS_MAX", "strict": "VAR_MIN_STRICT",
            "inf": "VAR_ALLOW_INF", "checked": "VAR_CHECKED", "codes": "VAR_CODES"}

    def row(v: Var) -> str:
        flags = []
        if v.bound is not None or v.codes is not None:
            flags.append(flag["checked"])
        if v.codes is not None:
            flags += [flag["codes"], flag["min"], flag["max"]]
        elif v.bound is not None:
            if v.bound.lower is not None:
                flags.append(flag["min"])
            if v.bound.upper is not None:
                flags.append(flag["max"])
            if v.bound.lower_strict:
                flags.append(flag["strict"])
            if v.bound.allow_inf:
                flags.append(flag["inf"])
        start = float(v.start) if v.start is not None else math.nan
        lo, hi = v.min, v.max
        codes = model.describe_codes(v.codes) if v.codes is not None else ""
        return ("    {" + ", ".join([
            _c_string(v.name), f"'{v.type[0]}'", f"'{v.causality[0]}'", f"'{v.fmi_variability[0]}'",
            _c_double(start), _c_double(lo if lo is not None else math.nan),
            _c_double(hi if hi is not None else math.nan), " | ".join(flags) or "0",
            _c_string(v.unit or ""), _c_string(codes)]) + "}")

    cats = list(LOG_CATEGORIES)
    lines = [
        "/* Written by cosim/build from fmu_src/contract.py: do not edit. */",
        "#ifndef CONFIG_H",
        "#define CONFIG_H",
        "#include <math.h>",
        f'#define MODEL_GUID "{guid}"',
        f'#define MODEL_DATA_HEADER "{data_header}"',
        f"#define N_VARS {len(variables) + 1} /* the table's rows: value references 1..N_VARS-1 */",
        f"#define MAX_SUBSTEP {model.MAX_SUBSTEP!r}",
        f"#define MAX_SUBSTEPS {model.MAX_SUBSTEPS}",
        f"#define N_LOG_CATEGORIES {len(cats)}",
        "#define LOG_CATEGORY_NAMES {" + ", ".join(_c_string(c) for c in cats) + "}",
        f"#define LOG_CATEGORY_LIST {_c_string(', '.join(cats))}",
    ]
    assert cats[-1] == "logAll"
    # value reference = 1-based position (contract.value_reference); row 0 of the table is
    # a placeholder that no value reference names
    assert contract.value_reference(0) == 1
    lines += [f"#define VR_{_c_ident(v.name)} {contract.value_reference(i)}"
              for i, v in enumerate(variables)]
    ders = [v for v in variables if v.derivative_of is not None]
    lines.append(f"#define HAS_MODEL_EXCHANGE {1 if model_exchange else 0}")
    lines.append(f"#define N_STATES {len(ders)}")
    if ders:
        lines.append("#define STATE_VRS {" + ", ".join(f"VR_{d.derivative_of}" for d in ders) + "}")
        lines.append("#define DERIVATIVE_VRS {" + ", ".join(f"VR_{_c_ident(d.name)}" for d in ders)
                     + "}")
        lines.append("#define STATE_NOMINALS {" + ", ".join(
            repr(contract.STATE_NOMINALS[d.derivative_of]) for d in ders) + "}")
    lines.append("/* the variable table, by value reference (VarInfo of model.h) */")
    lines.append("#define VAR_TABLE { \\")
    lines.append('    {"", 0, 0, 0, 0.0, NAN, NAN, 0, "", ""}, /* value reference 0: none */ \\')
    lines += [row(v) + ", \\" for v in variables]
    lines.append("}")
    lines.append("#endif")
    return "\n".join(lines) + "\n"
