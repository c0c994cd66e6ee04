"""config.h of a native FMU, written from the contract (fmu_src.contract): the variable
table, the value references, the GUID, the log categories, the integrator's limits, the
parameter structs and their mapping from the variables, the codes, the allowed-state masks
and the words of every message the Python twins give too. The C sources have no list of
their own."""

from __future__ import annotations

import dataclasses
import math
import re
from enum import IntEnum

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


# The C names of the states (ModelState of model.h, bit k is 1 << k), by their words
C_STATES = (("start and end", "StartAndEnd"), (contract.INSTANTIATED, "Instantiated"),
            (contract.INITIALIZATION_MODE, "InitializationMode"),
            (contract.STEP_COMPLETE, "StepComplete"), (contract.STEP_FAILED, "StepFailed"),
            (contract.TERMINATED, "Terminated"), (contract.ERROR, "ErrorState"),
            (contract.FATAL, "FatalState"), (contract.EVENT_MODE, "EventMode"),
            (contract.CONTINUOUS_TIME_MODE, "ContinuousTimeMode"))
_C_STATE = dict(C_STATES)

# The C conversion of a message field other than %s (a string, or repr_double's text for
# {x!r}), by field name
C_CONVERSIONS = {"vr": "%u", "nbytes": "%lu", "version": "%lu", "known": "%d", "nsub": "%ld",
                 "max_substeps": "%d"}

# The C structs written from the parameter dataclasses of fmu_src.model, with the C name of
# each: fields in the dataclass's order, each read from the variable of its FMI name
C_STRUCTS = (("FINGER_PARAMETERS", model.FingerParameters),
             ("CONTROLLER_GAINS", model.ControllerGains),
             ("REFERENCE_SETTINGS", model.ReferenceSettings))
C_CODES = (("LAW", model.Law), ("REFERENCE", model.ReferenceKind))


def c_format(template: str) -> str:
    """The printf format of a str.format template of fmu_src.contract.MESSAGES."""
    def field(m: re.Match) -> str:
        name, conversion, spec = m.group(1), m.group(2), m.group(3)
        if conversion == "!r":
            return "%s"
        if spec:
            return "%" + spec
        return C_CONVERSIONS.get(name, "%s")

    text = template.replace("%", "%%").replace("{{", "\x7b").replace("}}", "\x7d")
    return re.sub(r"\{(\w+)(![rs])?(?::([^}]*))?\}", field, text)


def _mask(states: tuple[str, ...]) -> str:
    names = [c for word, c in C_STATES if word in states]
    assert len(names) == len(set(states)), states
    if not names:
        return "0"
    return names[0] if len(names) == 1 else "(" + " | ".join(names) + ")"


def state_machine_lines() -> list[str]:
    """The allowed-state masks, the set masks and the words of the states of both versions."""
    lines = ["/* where each function may be called (fmu_src/contract.py ALLOWED) */"]
    for prefix, table in contract.ALLOWED.items():
        lines += [f"#define MASK_{prefix}{name} {_mask(states)}" for name, states in table.items()]
    lines.append("/* where fmi*Set* may change a variable (contract.SET_STATES) */")
    lines += [f"#define MASK_SET_{kind.upper()} {_mask(states)}"
              for kind, states in contract.SET_STATES.items()]
    lines.append("/* the words of each state, by ModelState bit (contract.STATE_WORDS) */")
    for prefix, words in contract.STATE_WORDS.items():
        lines.append(f"#define STATE_NAMES_{prefix} {{" + ", ".join(
            _c_string(words.get(word, word)) for word, _ in C_STATES) + "}")
    lines.append(f"#define N_MODEL_STATES {len(C_STATES)}")
    lines.append("/* the type names, by VarInfo type code (contract.TYPE_WORDS) */")
    for prefix, words in contract.TYPE_WORDS.items():
        lines += [f"#define TYPE_NAME_{prefix}_{t[0]} {_c_string(word)}" for t, word in words.items()]
    assert len(contract.STATE_MAGIC) == 8
    lines.append("/* the frame of a serialized FMU state (contract.STATE_MAGIC, STATE_FORMAT_VERSION) */")
    lines.append(f"#define SER_MAGIC {_c_string(contract.STATE_MAGIC.decode('ascii'))}")
    lines.append(f"#define SER_VERSION {contract.STATE_FORMAT_VERSION}")
    return lines


def message_lines() -> list[str]:
    """MSG_<key>: the printf format of each message of fmu_src.contract.MESSAGES."""
    return ["/* the words of the messages (fmu_src/contract.py MESSAGES), printf formats */"] + [
        f"#define MSG_{key} {_c_string(c_format(text))}" for key, text in contract.MESSAGES.items()]


def struct_lines() -> list[str]:
    """<NAME>_FIELDS, the members of each parameter struct, and <NAME>_FROM(p, r, i), which
    fills the struct *p from the Real and Integer variables r[], i[]; and the codes."""
    lines = ["/* the parameter structs (fmu_src/model.py), each from its variables */"]
    for cname, cls in C_STRUCTS:
        members, reads = [], []
        for f in dataclasses.fields(cls):
            ctype, array = ("int", "i") if f.type == "int" else ("double", "r")
            assert f.type in ("int", "float"), (cls, f.name, f.type)
            members.append(f"{ctype} {f.name};")
            reads.append(f"(p)->{f.name} = ({array})[VR_{_c_ident(model.fmi_name(f))}];")
        lines.append(f"#define {cname}_FIELDS " + " ".join(members))
        lines.append(f"#define {cname}_FROM(p, r, i) do {{ \\")
        lines += [f"    {read} \\" for read in reads]
        lines.append("} while (0)")
    lines.append("/* the codes of the Integer parameters (fmu_src/model.py) */")
    for cname, codes in C_CODES:
        assert issubclass(codes, IntEnum)
        lines += [f"#define {cname}_{c.name} {int(c)}" for c in codes]
    return lines


_FLAG = {"min": "VAR_HAS_MIN", "max": "VAR_HAS_MAX", "strict": "VAR_MIN_STRICT",
         "inf": "VAR_ALLOW_INF", "checked": "VAR_CHECKED", "codes": "VAR_CODES"}


def _var_flags(v: Var) -> list[str]:
    """The VAR_* flags of a variable's row: which checks its bound or codes ask for."""
    flags = []
    if v.bound is not None or v.codes is not None:
        flags.append(_FLAG["checked"])
    if v.codes is not None:
        flags += [_FLAG["codes"], _FLAG["min"], _FLAG["max"]]
    elif v.bound is not None:
        if v.bound.lower is not None:
            flags.append(_FLAG["min"])
        if v.bound.upper is not None:
            flags.append(_FLAG["max"])
        if v.bound.lower_strict:
            flags.append(_FLAG["strict"])
        if v.bound.allow_inf:
            flags.append(_FLAG["inf"])
    return flags


def _var_row(v: Var) -> str:
    """One row of VAR_TABLE (VarInfo of model.h)."""
    start = float(v.start) if v.start is not None else math.nan
    lo, hi = v.min, v.max
    codes = model.describe_codes(v.codes) if v.codes is not None else ""
    return ("    {" + ", ".join([
        _c_string(v.name), f"'{v.type[0]}'", f"'{v.causality[0]}'", f"'{v.fmi_variability[0]}'",
        _c_double(start), _c_double(lo if lo is not None else math.nan),
        _c_double(hi if hi is not None else math.nan), " | ".join(_var_flags(v)) or "0",
        _c_string(v.unit or ""), _c_string(codes)]) + "}")


def _identity_lines(n_vars: int, guid: str, data_header: str) -> list[str]:
    """The GUID, the model file's header, the table's size, the integrator's limits and the
    log categories."""
    cats = list(LOG_CATEGORIES)
    assert cats[-1] == "logAll"
    return [
        f'#define MODEL_GUID "{guid}"',
        f'#define MODEL_DATA_HEADER "{data_header}"',
        f"#define N_VARS {n_vars + 1} /* the table's rows: value references 1..N_VARS-1 */",
        f"#define MAX_SUBSTEP {model.MAX_SUBSTEP!r}",
        f"#define MAX_SUBSTEPS {model.MAX_SUBSTEPS}",
        f"#define N_LOG_CATEGORIES {len(cats)}",
        "#define LOG_CATEGORY_NAMES {" + ", ".join(_c_string(c) for c in cats) + "}",
        f"#define LOG_CATEGORY_LIST {_c_string(', '.join(cats))}",
    ]


def _reference_lines(variables: tuple[Var, ...], model_exchange: bool) -> list[str]:
    """VR_<name> of every variable, and the Model Exchange states, derivatives, nominals."""
    # value reference = 1-based position (contract.value_reference); row 0 of the table is
    # a placeholder that no value reference names
    assert contract.value_reference(0) == 1
    lines = [f"#define VR_{_c_ident(v.name)} {contract.value_reference(i)}"
             for i, v in enumerate(variables)]
    ders = [v for v in variables if v.derivative_of is not None]
    lines.append(f"#define N_OUTPUTS {sum(v.causality == 'output' for v in variables)}")
    lines.append(f"#define HAS_MODEL_EXCHANGE {1 if model_exchange else 0}")
    lines.append(f"#define N_STATES {len(ders)}")
    if ders:
        lines.append("#define STATE_VRS {" + ", ".join(f"VR_{d.derivative_of}" for d in ders) + "}")
        lines.append("#define DERIVATIVE_VRS {" + ", ".join(f"VR_{_c_ident(d.name)}" for d in ders)
                     + "}")
        lines.append("#define STATE_NOMINALS {" + ", ".join(
            repr(contract.STATE_NOMINALS[d.derivative_of]) for d in ders) + "}")
    return lines


def config_header(variables: tuple[Var, ...], guid: str, data_header: str,
                  model_exchange: bool = False) -> str:
    """config.h of a native FMU: the variable table (names, types, causality, variability,
    start, bounds, units, codes), the GUID, the log categories and the integrator's limits,
    all written from fmu_src (the C code has no list of its own)."""
    lines = [
        "/* Written by cosim/build from fmu_src/contract.py: do not edit. */",
        "#ifndef CONFIG_H",
        "#define CONFIG_H",
        "#include <math.h>",
        *_identity_lines(len(variables), guid, data_header),
        *_reference_lines(variables, model_exchange),
        *state_machine_lines(), *message_lines(), *struct_lines(),
        "/* the variable table, by value reference (VarInfo of model.h) */",
        "#define VAR_TABLE { \\",
        '    {"", 0, 0, 0, 0.0, NAN, NAN, 0, "", ""}, /* value reference 0: none */ \\',
        *(_var_row(v) + ", \\" for v in variables),
        "}",
        "#endif",
    ]
    return "\n".join(lines) + "\n"
