"""The slave logic both FMI versions share: the contract, the state machine and the checks.

Version-free (no pythonfmu import): `fmu_src.slaves` (pythonfmu, FMI 2.0) and
`fmu_src.slaves3` (pythonfmu3, FMI 3.0) derive their slave classes from these and add only
what the two APIs name or answer differently: the base class, how a variable is
registered, the get/set method names, the status enum and the words for states and types.
They map FMI variables (fmu_src.contract) onto the pure model (fmu_src.model):
registration, parameter checks, the communication-step bookkeeping and logging.
"""

from __future__ import annotations

import gc
import hashlib
import json
import math
import struct
import uuid
import weakref
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import NoReturn

from . import model
from .contract import (
    ALLOWED,
    CONTROLLER_DESCRIPTION,
    CONTROLLER_VARIABLES,
    FATAL,
    INITIALIZATION_MODE,
    INSTANTIATED,
    MESSAGES,
    PLANT_DESCRIPTION,
    PLANT_PARAMETER_NAMES,
    PLANT_VARIABLES,
    STATE_FORMAT_VERSION,
    STATE_MAGIC,
    STATE_WORDS,
    STEP_COMPLETE,
    STEP_FAILED,
    TERMINATED,
    TYPE_WORDS,
    Var,
    allowed_set_states,
    validity,
)
from .pythonfmu_fixes import ALWAYS_SENT, drop_repeated_resources_path, raise_in_fmu

_NO_REFERENCE = model.Reference(0.0, 0.0, 0.0, 0.0)  # stands in when the reference is internal
_CAST = {"Real": float, "Integer": int, "Boolean": bool, "String": str}
_LAWS = {int(code): code for code in model.Law}  # what model.code_of gives for a known code


def _attr(name: str) -> str:
    """Python attribute holding FMI variable `name` ('lambda' is a keyword)."""
    return "lam" if name == "lambda" else name


class FMICallRejected(Exception):
    """A call the FMU refuses; its repr is the message, so a host's log shows words."""

    def __repr__(self) -> str:
        return str(self.args[0]) if self.args else "rejected"


def time_matches(current: float, expected: float, step: float) -> bool:
    """True when a communication point equals the slave's time within rounding."""
    return current == expected or math.isclose(current, expected, rel_tol=1e-9,
                                               abs_tol=1e-9 * max(step, 1e-300))



# --- the FMU's identity and its serialized FMU states ---------------------------------------
#
# The bytes of fmi2SerializeFMUstate / fmi3SerializeFMUState, laid out as the native twins lay
# theirs out (fmu_src/native/glue.c), all integers unsigned 32-bit little-endian:
#   magic "FMUSTATE" | format version | payload code | GUID length | GUID (UTF-8) |
#   payload length | payload | CRC-32 (zlib.crc32) of every byte before it
# The GUID is the FMU's as its modelDescription has it (fmu_guid); the payload code says what
# the payload is (here UTF-8 JSON of _get_fmu_state's dict; the native twins put a code of
# their C data layout there). Deserialization checks, in this order: magic, length (cut
# short or bytes after the state), checksum, format version, GUID (another FMU's state),
# payload code, payload.
STATE_PAYLOAD_CODE = zlib.crc32(b"fingerfmu pythonfmu state: JSON of the state dict")
_U32 = struct.Struct("<I")
_STATE_FIXED = 8 + 4 * 5  # magic; version, payload code, GUID length, payload length, CRC
_STATE_KEY = "__fmu__"  # the FMU's GUID, in the state dict itself (in-memory states too)
_REFUSED_KEY = "__refused__"  # a state dict of refused bytes: why
_LIVE: weakref.WeakSet = weakref.WeakSet()  # the slave objects of this FMU in the process
_IDENTITY: dict[str, str] = {}


def stable_guid(model_name: str, digest: str) -> str:
    """The GUID of the FMU model_name built from sources of that digest (same sources, same
    GUID): the build writes it (cosim.build), the slave works it out again (fmu_guid)."""
    return "{" + str(uuid.uuid5(uuid.NAMESPACE_URL, f"fingerfmu:{model_name}:{digest}")) + "}"


def fmu_guid(model_name: str) -> str:
    """The FMU's GUID (FMI 2.0) or instantiation token (FMI 3.0), as its modelDescription
    has it. The build (cosim.build) ships these sources as the package
    `_<modelname>_<digest>` and writes stable_guid(modelIdentifier, digest): the slave reads
    the digest back from its own package name. Outside an FMU (this module imported as
    fmu_src.slave_logic) there is no GUID: the identity is then the modelIdentifier and a
    digest of the sources beside this file."""
    known = _IDENTITY.get(model_name)
    if known is not None:
        return known
    package = __name__.rpartition(".")[0]
    prefix = f"_{model_name.lower()}_"
    if package.startswith(prefix) and len(package) > len(prefix):
        identity = stable_guid(model_name, package[len(prefix):])
    else:
        h = hashlib.sha256()
        for path in sorted(Path(__file__).parent.glob("*.py")):
            h.update(path.name.encode() + b"\0" + path.read_bytes())
        identity = f"{model_name} (sources {h.hexdigest()[:16]})"
    _IDENTITY[model_name] = identity
    return identity


def state_to_bytes(guid: str, state: dict) -> bytes:
    """The serialized form of an FMU state dict of the FMU with that GUID."""
    g = guid.encode("utf-8")
    payload = json.dumps(state, separators=(",", ":")).encode("utf-8")
    head = (STATE_MAGIC + _U32.pack(STATE_FORMAT_VERSION) + _U32.pack(STATE_PAYLOAD_CODE)
            + _U32.pack(len(g)) + g + _U32.pack(len(payload)) + payload)
    return head + _U32.pack(zlib.crc32(head))


def _text(raw: bytes) -> str:
    """Bytes read from a state, for a message: printable ASCII, at most 64 characters."""
    text = "".join(chr(b) if 32 <= b < 127 else "?" for b in raw[:64])
    return text + ("..." if len(raw) > 64 else "")


def state_problem(guid: str, data: bytes) -> tuple[str | None, dict | None]:
    """(what is wrong with data as a serialized state of the FMU with that GUID, None) or
    (None, the state dict). Checks before decoding anything."""
    n = len(data)
    if n < 8 or data[:8] != STATE_MAGIC:
        return MESSAGES["state_magic"].format(nbytes=n), None
    if n < _STATE_FIXED:
        return f"truncated: size {n}, at least {_STATE_FIXED} expected", None
    glen = _U32.unpack_from(data, 16)[0]
    if glen > n - _STATE_FIXED:
        return f"truncated: size {n}, at least {_STATE_FIXED + glen} expected (cut short)", None
    plen = _U32.unpack_from(data, 20 + glen)[0]
    if plen > n - _STATE_FIXED - glen:
        return f"truncated: size {n}, expected {_STATE_FIXED + glen + plen} (cut short)", None
    total = _STATE_FIXED + glen + plen
    if total != n:
        return f"{n - total} bytes after the FMU state: size {n}, expected {total}", None
    if zlib.crc32(data[:-4]) != _U32.unpack_from(data, n - 4)[0]:
        return MESSAGES["state_checksum"].format(nbytes=n), None
    version = _U32.unpack_from(data, 8)[0]
    if version != STATE_FORMAT_VERSION:
        return MESSAGES["state_version"].format(version=version, known=STATE_FORMAT_VERSION), None
    made_by = data[20:20 + glen]
    if made_by != guid.encode("utf-8"):
        return f"made by another FMU ({_text(made_by)}), this is {guid}", None
    if _U32.unpack_from(data, 12)[0] != STATE_PAYLOAD_CODE:
        return "made by a build of this FMU with another payload format", None
    try:
        state = json.loads(data[24 + glen:24 + glen + plen].decode("utf-8"))
    except (UnicodeDecodeError, ValueError) as exc:  # cannot be after the checksum, but say so
        return f"the payload is not a state of this FMU ({exc})", None
    if not isinstance(state, dict) or state.get(_STATE_KEY) != guid:
        return "the payload is not a state of this FMU", None
    return None, state


def not_allowed(function: str, state: str) -> str:
    """The words for a call made in a state where FMI forbids it."""
    return MESSAGES["not_allowed"].format(function=function, state=state)


@dataclass(frozen=True)
class FmiVersion:
    """What differs between the two FMI versions: names, words and allowed states."""

    prefix: str  # of the function names: "fmi2"

    @property
    def types(self) -> dict[str, str]:
        """contract type -> this version's type name (contract.TYPE_WORDS)."""
        return TYPE_WORDS[self.prefix]

    @property
    def states(self) -> dict[str, str]:
        """state -> its words in this version (contract.STATE_WORDS)."""
        return STATE_WORDS[self.prefix]

    @property
    def allowed(self) -> dict[str, tuple[str, ...]]:
        """function name without prefix -> the states it may be called in (contract.ALLOWED)."""
        return ALLOWED[self.prefix]


FMI2 = FmiVersion("fmi2")
FMI3 = FmiVersion("fmi3")


class ContractLogic:
    """Registers the variables of a contract list, holds the FMI state machine and checks
    every call against it; values live in plain attributes. Version-free: a subclass that
    also derives from pythonfmu's Fmi2Slave or pythonfmu3's Fmi3Slave names its FMI version
    (`fmi`), its status enum (`status`) and the classes and enums a contract variable is
    registered with (`variable_classes`, `causalities`, `variabilities`)."""

    variables: tuple[Var, ...] = ()
    fmi: FmiVersion  # the FMI version's function prefix, state words and type names
    status: type  # pythonfmu's Fmi2Status or pythonfmu3's Fmi3Status
    variable_classes: dict[str, type]  # contract type -> pythonfmu's variable class
    causalities: type  # pythonfmu's Fmi2Causality or pythonfmu3's Fmi3Causality
    variabilities: type  # and its Fmi2Variability or Fmi3Variability
    model_name = ""  # the FMU's modelName and modelIdentifier

    def __init__(self, **kwargs) -> None:
        super().__init__(**kwargs)
        if self.model_name:
            self.modelName = self.model_name
        self.time = 0.0  # s, the slave's current communication point
        self.fmi_state = INSTANTIATED
        self._start_given = False  # setup_experiment gave a start time (pythonfmu3 never calls it)
        self._awaiting_start = False  # initialized without a start time, no step made yet
        _LIVE.add(self)  # for the class methods the wrappers call (FMU state bytes)
        drop_repeated_resources_path(kwargs.get("resources"))  # sys.path stays as long
        self._dirty = True  # an input, parameter or the time changed since outputs were made
        self._outputs: dict[str, float] = {}  # all outputs, made when first read after a change
        self._real_out: dict[int, str] = {}  # value reference -> name, Real outputs
        self._get: dict[str, dict[int, object]] = {t: {} for t in _CAST}  # type -> vr -> getter
        self._set: dict[str, dict[int, object]] = {t: {} for t in _CAST}  # type -> vr -> setter
        self._var_of: dict[int, Var] = {}
        self._set_states: dict[int, frozenset[str]] = {}  # vr -> states Set* may change it
        self._allowed = self.fmi.allowed  # function (no prefix) -> the states it may be called in
        self._setter_names = {kind: f"{self.fmi.prefix}Set{word}"  # "fmi2SetReal"
                              for kind, word in self.fmi.types.items()}
        for v in self.variables:
            attr = _attr(v.name)
            if v.start is not None:
                setattr(self, attr, _CAST[v.type](v.start))
            var = self.make_variable(v, self._getter(v),
                                     self._setter(v) if v.causality != "output" else None)
            self.register_variable(var)
            self._var_of[var.value_reference] = v
            if v.type == "Real" and v.causality == "output":
                self._real_out[var.value_reference] = v.name
            else:
                self._get[v.type][var.value_reference] = var.getter
            if v.causality != "output":
                self._set[v.type][var.value_reference] = var.setter
            self._set_states[var.value_reference] = frozenset(allowed_set_states(v))
        self._parameter_vrs = frozenset(vr for vr, v in self._var_of.items()
                                        if v.causality == "parameter")
        # (attribute, name, unit, bound, whether the bound asks only for a finite value)
        self._input_bounds = tuple(
            (_attr(v.name), v.name, f" {v.unit}" if v.unit else "", v.bound,
             v.bound == model.FINITE)
            for v in self.variables if v.causality == "input" and v.bound is not None)

    def make_variable(self, v: Var, getter, setter):
        """The pythonfmu variable object for contract variable v, of the subclass's
        variable_classes (contract type -> pythonfmu's Real, Float64, ...), causalities and
        variabilities (pythonfmu's enums)."""
        return self.variable_classes[v.type](
            v.name,
            causality=getattr(self.causalities, v.causality),
            variability=getattr(self.variabilities, v.fmi_variability),
            description=v.full_description,
            getter=getter,
            setter=setter,
        )

    def register_variable(self, var, *args, **kwargs) -> None:
        """pythonfmu's register_variable, with value references from 1: each is the
        variable's 1-based position (contract.value_reference), as in the native twins.
        pythonfmu numbers a variable len(self.vars): a placeholder entry makes that the
        count so far + 1, and goes again."""
        self.vars[-1] = None
        try:
            super().register_variable(var, *args, **kwargs)
        finally:
            del self.vars[-1]

    def to_xml(self, model_options: dict[str, str] | None = None):
        """pythonfmu's build reads start values through the getters before any FMI call
        (the build then replaces the modelDescription it writes)."""
        saved, self.fmi_state = self.fmi_state, INITIALIZATION_MODE
        try:
            return super().to_xml(model_options or {})
        finally:
            self.fmi_state = saved

    # --- the state machine ------------------------------------------------------------------

    def reject(self, message: str) -> NoReturn:
        """Log message (Error) and refuse the call: pythonfmu answers Fatal."""
        self.error(f"{self.instance_name}: {message}")
        raise_in_fmu(self, FMICallRejected(f"{self.instance_name}: {message}"))

    def _require(self, function: str) -> None:
        """Refuse function (Fatal, nothing changed) unless the state allows it; function
        is the name without the version prefix ("DoStep")."""
        if self.fmi_state not in self.fmi.allowed[function]:
            self.reject(self.not_allowed(function))

    def not_allowed(self, function: str) -> str:
        """The words for function (no prefix) called in the current state."""
        return not_allowed(self.fmi.prefix + function, self.fmi.states[self.fmi_state])

    def setup_experiment(self, start_time: float, stop_time: float | None = None,
                         tolerance: float | None = None) -> None:
        """Start the slave's clock at start_time."""
        self._require("SetupExperiment")
        if not math.isfinite(start_time):
            self.reject(MESSAGES["start_not_finite"].format(
                function=f"{self.fmi.prefix}SetupExperiment", start=start_time))
        self.time = float(start_time)
        self._start_given = True
        self._dirty = True

    def enter_initialization_mode(self) -> None:
        self._require("EnterInitializationMode")
        self.fmi_state = INITIALIZATION_MODE

    def invalid_parameter(self) -> str | None:
        """The first parameter outside its bound or codes, as a message, or None."""
        for v in self.variables:
            if v.causality == "parameter" and v.type != "Boolean":
                value = getattr(self, _attr(v.name))
                problem = validity(v, value)
                if problem is not None:
                    return MESSAGES["parameter_value"].format(name=v.name, value=value,
                                                              problem=problem)
        return None

    def exit_initialization_mode(self) -> None:
        self._require("ExitInitializationMode")
        try:
            problem = self.invalid_parameter()
            if problem is not None:
                raise ValueError(problem)
            self.initialize()
        except ValueError as exc:
            self.fmi_state = FATAL
            self.reject(str(exc))
        self.fmi_state = STEP_COMPLETE
        self._awaiting_start = not self._start_given

    def initialize(self) -> None:
        """Check what the bounds cannot (ValueError) and build the model; subclasses."""

    def do_step(self, current_time: float, step_size: float) -> bool:
        if self.fmi_state not in self._allowed["DoStep"]:
            # pythonfmu's least severe non-OK answer for a step is Discard
            self.error(f"{self.instance_name}: {self.not_allowed('DoStep')}")
            return False
        if self._awaiting_start:
            self._take_start_time(current_time)
        ok = self.check_step(current_time, step_size) and self.check_inputs(current_time) \
            and self.step(current_time, step_size)
        self.fmi_state = STEP_COMPLETE if ok else STEP_FAILED
        return ok

    def _take_start_time(self, current_time: float) -> None:
        """The first step after initialization when no start time was given (pythonfmu3 0.3.4
        does not pass fmi3EnterInitializationMode's startTime to the slave): its
        currentCommunicationPoint is the start time. Only that step, only a finite time."""
        self._awaiting_start = False
        if not math.isfinite(current_time) or current_time == self.time:
            return
        self.log(f"{self.instance_name}: no start time was given to the FMU: the first "
                 f"{self.fmi.prefix}DoStep's currentCommunicationPoint = {current_time!r} is taken "
                 f"as the start time", self.status.ok)
        self.time = float(current_time)
        self._dirty = True

    def step(self, current_time: float, step_size: float) -> bool:
        """One communication step from current_time, arguments and inputs checked."""
        raise NotImplementedError

    def terminate(self) -> None:
        self._require("Terminate")
        self.fmi_state = TERMINATED

    def check_inputs(self, current_time: float) -> bool:
        """Reject a step whose inputs break their bounds, naming the input and value."""
        for attr, name, unit, bound, finite_only in self._input_bounds:
            value = getattr(self, attr)
            if finite_only and math.isfinite(value):
                continue  # FINITE's violation, without the call
            if bound.violation(value) is not None:
                self.error(f"{self.instance_name}: " + MESSAGES["bad_input"].format(
                    name=name, value=value, unit=unit, t=current_time))
                return False
        return True

    # --- Get* / Set* ----------------------------------------------------------------------
    # pythonfmu's own methods look up and type-check every variable on every call; these go
    # straight to the registered getters and setters, and check the state and the variable.

    def _no_variable(self, function: str, kind: str, vr: int) -> NoReturn:
        v = self._var_of.get(vr)
        if v is None:
            self.reject(MESSAGES["no_variable"].format(function=function, vr=vr))
        if v.type != kind:
            types = self.fmi.types
            self.reject(MESSAGES["wrong_type"].format(function=function, name=v.name, vr=vr,
                                                      type=types[v.type], kind=types[kind]))
        self.reject(MESSAGES["not_settable"].format(function=function, name=v.name,
                                                    what="an output"))

    def _getter_values(self, kind: str, vrs: list[int]) -> list:
        if self.fmi_state not in self._allowed["Get"]:
            self.reject(not_allowed(f"{self.fmi.prefix}Get{self.fmi.types[kind]}",
                                    self.fmi.states[self.fmi_state]))
        if kind == "Real":  # the usual call: outputs only, all from one computation
            out_names = self._real_out
            try:
                names = [out_names[vr] for vr in vrs]
            except (KeyError, TypeError):  # not all outputs: one by one
                return self._any_values(kind, vrs)
            outputs = self.outputs() if names else {}
            return [outputs[name] for name in names]
        return self._any_values(kind, vrs)

    def _any_values(self, kind: str, vrs: list[int]) -> list:
        """_getter_values of any variables, state checked: one by one."""
        function = f"{self.fmi.prefix}Get{self.fmi.types[kind]}"
        getters = self._get[kind]
        out_names = self._real_out if kind == "Real" else {}
        values = []
        outputs = None
        for vr in vrs:
            name = out_names.get(vr)
            if name is not None:
                if outputs is None:
                    outputs = self.outputs()
                values.append(outputs[name])
                continue
            get = getters.get(vr)
            if get is None:
                self._no_variable(function, kind, vr)
            values.append(_CAST[kind](get()))
        return values

    def _set_values(self, kind: str, vrs: list[int], values: list) -> None:
        function = self._setter_names[kind]
        fmi_state = self.fmi_state
        if fmi_state not in self._allowed["Set"]:
            self.reject(not_allowed(function, self.fmi.states[fmi_state]))
        setters = self._set[kind]
        set_states = self._set_states
        stepping = fmi_state == STEP_COMPLETE
        # a tunable parameter set while stepping is checked as it is set
        checked_now = self._parameter_vrs if stepping else ()
        checked = []
        for vr, value in zip(vrs, values):
            set_value = setters.get(vr)
            if set_value is None:
                self._no_variable(function, kind, vr)
            if fmi_state not in set_states[vr]:
                v = self._var_of[vr]
                state = self.fmi.states[fmi_state]
                if v.causality == "parameter" and stepping:  # a fixed one
                    self.reject(MESSAGES["fixed_parameter"].format(
                        function=function, name=v.name, state=state, prefix=self.fmi.prefix))
                self.reject(MESSAGES["not_settable_now"].format(function=function, name=v.name,
                                                                state=state))
            if vr in checked_now:
                v = self._var_of[vr]
                problem = validity(v, value)
                if problem is not None:
                    self.reject(MESSAGES["set_parameter"].format(function=function, name=v.name,
                                                                 value=value, problem=problem))
            checked.append((set_value, value))
        for set_value, value in checked:  # all or nothing
            set_value(value)

    def _getter(self, v: Var):
        attr = _attr(v.name)
        if v.causality == "output":
            return lambda: self.output(v.name)
        return lambda: getattr(self, attr)

    def _setter(self, v: Var):
        attr = _attr(v.name)
        cast = _CAST[v.type]

        def setter(value) -> None:
            setattr(self, attr, cast(value))
            self._dirty = True  # outputs depend on what was set

        return setter

    def output(self, name: str) -> float:
        """Value of output `name` at the current time."""
        return self.outputs()[name]

    def outputs(self) -> dict[str, float]:
        """All outputs for the inputs, parameters and time now, computed once per change."""
        if self._dirty:
            self._outputs = self._compute()
            self._dirty = False
        return self._outputs

    def _compute(self) -> dict[str, float]:
        """All outputs, by name."""
        raise NotImplementedError

    def _nan_outputs(self) -> dict[str, float]:
        """Every output NaN: what a slave reports when its outputs cannot be computed."""
        return dict.fromkeys(self._real_out.values(), math.nan)

    # --- FMU state (Get/Set FMU state, serialization) --------------------------------------

    # Attributes beyond the FMI variables that a step depends on; subclasses extend it.
    state_attributes: tuple[str, ...] = ("time", "fmi_state", "_start_given", "_awaiting_start")

    @classmethod
    def fmu_guid(cls) -> str:
        """The FMU's GUID / instantiation token as its modelDescription has it (contract.fmu_guid)."""
        return fmu_guid(cls.model_name)

    @classmethod
    def _function_name(cls, name: str) -> str:
        """An FMU-state function's name in this FMI version ("DeserializeFMUState")."""
        if cls.fmi.prefix == "fmi2":
            name = name.replace("FMUState", "FMUstate").replace("Deserialize", "DeSerialize")
        return cls.fmi.prefix + name

    def _get_fmu_state(self) -> dict:
        """Everything a later step depends on: inputs, parameters and internal state, and
        the FMU's GUID."""
        self._require("FMUState")
        state = {v.name: getattr(self, _attr(v.name)) for v in self.variables
                 if v.causality != "output"}
        for name in self.state_attributes:
            value = getattr(self, name)
            state["_" + name] = list(value) if isinstance(value, tuple) else value
        state[_STATE_KEY] = self.fmu_guid()
        return state

    def _set_fmu_state(self, state: dict) -> None:
        self._require("FMUState")
        function = self._function_name("SetFMUState")
        if not isinstance(state, dict):
            self.reject(f"{function}: the FMU state given is not one of this FMU")
        refused = state.get(_REFUSED_KEY)
        if refused is not None:
            self.reject(f"{function}: the FMU state given was refused by "
                        f"{self._function_name('DeserializeFMUState')}: {refused}")
        if state.get(_STATE_KEY) != self.fmu_guid():
            made_by = state.get(_STATE_KEY)
            self.reject(f"{function}: the FMU state given is of another FMU "
                        f"({made_by if isinstance(made_by, str) else 'unknown'}), this is "
                        f"{self.fmu_guid()}")
        for v in self.variables:
            if v.causality != "output":
                setattr(self, _attr(v.name), state[v.name])
        for name in self.state_attributes:
            value = state["_" + name]
            setattr(self, name, tuple(value) if isinstance(value, list) else value)
        self.restored()
        self.log(f"{self.instance_name}: {function}: the FMU state of t = {self.time!r} restored "
                 f"(state {self.fmi.states[self.fmi_state]})", self.status.ok)

    # pythonfmu 0.7.0 and pythonfmu3 0.3.4 call these two on the slave class, not on an
    # instance (PySlaveInstance: PyObject_CallMethod(pClass_, ...)).

    @classmethod
    def _fmu_state_to_bytes(cls, state: dict) -> bytes:
        if not isinstance(state, dict) or state.get(_REFUSED_KEY) is not None:
            raise FMICallRejected(f"{cls._function_name('SerializeFMUState')}: the FMU state "
                                  f"given is not one of {cls.model_name}")
        return state_to_bytes(cls.fmu_guid(), state)

    @classmethod
    def _fmu_state_from_bytes(cls, data: bytes) -> dict:
        """The state dict of bytes of _fmu_state_to_bytes, checked before anything is decoded
        (state_problem). Bytes that are not a state of this FMU are refused with words: the
        wrapper calls this on the class, not on the instance the host called, so the words
        go to that instance's log when it is the only slave of this FMU in the process (it
        must then be the caller): logged as an error, then raised (the wrapper answers
        Fatal). With several, which one called cannot be known here, and raising would
        release the caller's references twice (raise_in_fmu compensates for a known slave
        only): the bytes then give a refused state, which fmi*SetFMUState refuses with the
        words, on the instance it is given to."""
        problem, state = state_problem(cls.fmu_guid(), bytes(data))
        if problem is None:
            return state
        function = cls._function_name("DeserializeFMUState")
        if sum(isinstance(s, cls) for s in _LIVE) > 1:
            gc.collect()  # slaves the wrapper has released, still alive in reference cycles
        callers = [s for s in _LIVE if isinstance(s, cls)]
        if len(callers) == 1:
            slave = callers[0]
            message = f"{slave.instance_name}: {function}: {problem}"
            slave.error(message)
            raise_in_fmu(slave, FMICallRejected(message))
        return {_REFUSED_KEY: problem}

    def restored(self) -> None:
        """Rebuild what follows from parameters after a state was set."""
        self._dirty = True

    def plant_parameters(self) -> model.FingerParameters:
        """The plant parameters as currently set."""
        return model.FingerParameters(**{n: getattr(self, n) for n in PLANT_PARAMETER_NAMES})

    def error(self, msg: str) -> None:
        """Log msg with Error status (category logStatusError)."""
        self.log(msg, self.status.error)

    # pythonfmu3's log() marks a message as debug (sent only with logging on); pythonfmu's
    # has no such flag (its wrapper sends nothing with logging off)
    debug_flag: dict = {}

    def log(self, msg: str, status=None, category: str | None = None) -> None:
        """Queue msg for the host, as pythonfmu's log does. A message with status OK is
        debug logging: the wrapper sends it only as loggingOn and the categories of
        fmi*SetDebugLogging say. Warnings, discards and errors always reach the host: they
        are handed to its logger at once (HostLog.deliver, with the messages queued before
        them), whatever loggingOn and the categories say; where the host's logger cannot be
        reached, they stay queued for the wrapper, which filters them as it does."""
        status = self.status.ok if status is None else status
        if int(status) < ALWAYS_SENT:
            super().log(msg, status, category, **self.debug_flag)
            return
        super().log(msg, status, category)
        host_log = getattr(self, "host_log", None)
        if host_log is not None:
            host_log.deliver(self.log_queue)

    def check_step(self, current_time: float, step_size: float) -> bool:
        """Reject a wrong communication point or a step <= 0, logging both values."""
        if not (step_size > 0.0 and math.isfinite(step_size)):
            self.error(f"{self.instance_name}: " + MESSAGES["step_size"].format(h=step_size))
            return False
        if not time_matches(current_time, self.time, step_size):
            self.error(f"{self.instance_name}: " + MESSAGES["step_time"].format(t=current_time,
                                                                                 time=self.time))
            return False
        return True


class PlantLogic(ContractLogic):
    """Finger + slider + DC motor; integrates the reduced plant with E held per step."""

    description = PLANT_DESCRIPTION
    variables = PLANT_VARIABLES
    state_attributes = (*ContractLogic.state_attributes, "x", "_slack")

    def __init__(self, **kwargs) -> None:
        super().__init__(**kwargs)
        self.x: tuple | None = None  # (theta1, omega1, tau_a) once initialized
        self._model: model.ReducedModel | None = None
        self._integrator: model.HeldVoltageIntegrator | None = None
        self._slack = False  # the tendon is currently slack (one warning per episode)

    # --- initialization -----------------------------------------------------------------

    def _build(self) -> tuple[model.ReducedModel, tuple]:
        m = model.ReducedModel(self.plant_parameters())
        th0 = self.theta1_start
        tau0 = m.equilibrium_torque(th0) if self.start_at_equilibrium else 0.0
        return m, (th0, self.omega1_start, tau0)

    def initialize(self) -> None:
        if abs(self.theta1_start) > self.theta1_limit:
            raise ValueError(MESSAGES["start_beyond_limit"].format(start=self.theta1_start,
                                                                   limit=self.theta1_limit))
        self._model, self.x = self._build()
        self._integrator = model.HeldVoltageIntegrator(self._model)
        self._dirty = True
        self._slack = self._model.tendon_tension(*self.x) < 0.0
        if self._slack:
            self.log(MESSAGES["slack_at_start"].format(T=self._model.tendon_tension(*self.x),
                                                       t=self.time), self.status.warning)

    def restored(self) -> None:
        super().restored()
        if self.x is not None:
            self._model = model.ReducedModel(self.plant_parameters())
            self._integrator = model.HeldVoltageIntegrator(self._model)

    # --- outputs --------------------------------------------------------------------------

    def _compute(self) -> dict[str, float]:
        """All outputs now (in initialization mode: from the start parameters)."""
        if self.x is None:
            if self.invalid_parameter() is not None:
                # exitInitializationMode reports it with name and value; the outputs of an
                # invalid model are NaN
                return self._nan_outputs()
            m, x = self._build()
        else:
            m, x = self._model, self.x
        th, w, tau = x
        p = m.p
        return {
            "theta1": th,
            "omega1": w,
            "tau_a": tau,
            "theta2": (p.r1 / p.r2) * th,
            "current": m.current(tau),
            "tendon_tension": m.tendon_tension(th, w, tau),
            "slider_x": p.r1 * th,
        }

    # --- stepping -------------------------------------------------------------------------

    def step(self, current_time: float, step_size: float) -> bool:
        nsub = self._integrator.substeps(step_size)
        if nsub > model.MAX_SUBSTEPS:
            self.log(f"{self.instance_name}: " + MESSAGES["too_many_substeps"].format(
                h=step_size, nsub=nsub, max_substeps=model.MAX_SUBSTEPS, prefix=self.fmi.prefix,
                longest=model.MAX_SUBSTEPS * self._integrator.max_substep, time=self.time),
                self.status.discard)
            return False
        try:
            x = self._integrator.step(self.x, self.E, step_size)
        except (ValueError, OverflowError):  # math's cos(inf), exp overflow: C's NaN
            x = (math.nan, math.nan, math.nan)
        t_end = current_time + step_size
        finite = math.isfinite(x[0]) and math.isfinite(x[1]) and math.isfinite(x[2])
        if not finite or abs(x[0]) > self.theta1_limit:
            # a finite state past the limit is the joint's stop, not a divergence
            words = MESSAGES["joint_limit" if finite else "diverged"]
            self.log(words.format(t=t_end, theta1=x[0], omega1=x[1], tau_a=x[2],
                                  limit=self.theta1_limit, E=self.E),
                     self.status.discard)
            return False
        self.x = x
        self.time = t_end
        # The outputs follow from the state alone (no feedthrough of E, fixed parameters)
        self._outputs = self._compute()
        self._dirty = False
        tension = self._outputs["tendon_tension"]
        if tension < 0.0 and not self._slack:
            self.log(MESSAGES["slack"].format(T=tension, t=t_end), self.status.warning)
        self._slack = tension < 0.0
        return True


class ControllerLogic(ContractLogic):
    """Backstepping voltage controller; E is computed from the inputs at the same instant."""

    description = CONTROLLER_DESCRIPTION
    variables = CONTROLLER_VARIABLES
    state_attributes = (*ContractLogic.state_attributes, "_saturated", "_warned_step",
                        "_initialized")

    def __init__(self, **kwargs) -> None:
        super().__init__(**kwargs)
        self._law: model.SampledLaw | None = None
        self._model: model.ReducedModel | None = None
        self._gains: model.ControllerGains | None = None
        self._refset: model.ReferenceSettings | None = None
        self._warned_step = False
        self._saturated = False  # E is at the limit (one warning per episode)
        self._initialized = False

    def _settings(self):
        gains = model.ControllerGains(self.lam, self.k1, self.k2, self.Ts, self.E_max)
        refset = model.ReferenceSettings(
            self.reference, self.step_amplitude, self.step_time, self.cubic_a2, self.cubic_a3
        )
        return gains, refset

    def initialize(self) -> None:
        self._setup(*self._settings(), self.plant_parameters())

    def _setup(self, gains: model.ControllerGains, refset: model.ReferenceSettings,
               p: model.FingerParameters) -> None:
        self._gains, self._refset = gains, refset
        self._model = model.ReducedModel(p)
        self._law = model.SampledLaw(self._model, gains)
        self._initialized = True
        self._dirty = True

    def restored(self) -> None:
        super().restored()
        if self._initialized:
            self._setup(*self._settings(), self.plant_parameters())
        else:
            self._model = None

    def _compute(self) -> dict[str, float]:
        if self._model is None:  # initialization mode: from the current parameters
            if self.invalid_parameter() is not None:
                return self._nan_outputs()  # reported with name and value at exit
            gains, refset = self._settings()
            m = model.ReducedModel(self.plant_parameters())
            return self._outputs_for(gains, refset, m, model.SampledLaw(m, gains))
        return self._outputs_for(self._gains, self._refset, self._model, self._law)

    def _outputs_for(
        self, gains: model.ControllerGains, refset: model.ReferenceSettings,
        m: model.ReducedModel, law: model.SampledLaw,
    ) -> dict[str, float]:
        """All outputs at the current time and inputs."""
        x = (self.theta1, self.omega1, self.tau_a)
        if not (math.isfinite(x[0]) and math.isfinite(x[1]) and math.isfinite(x[2])):
            bad = next(n for n, v in zip(("theta1", "omega1", "tau_a"), x) if not math.isfinite(v))
            if self._model is not None:
                self.error(f"{self.instance_name}: " + MESSAGES["sensor_not_finite"].format(
                    name=bad, value=getattr(self, bad), t=self.time))
            return self._nan_outputs()
        external = _NO_REFERENCE if refset.kind != model.REFERENCE_EXTERNAL else model.Reference(
            self.theta1_ref, self.dtheta1_ref, self.ddtheta1_ref, self.dddtheta1_ref
        )
        ref = model.reference(refset, self.time, external)
        bt = model.backstepping_terms(m, gains, x, ref)
        try:
            code = _LAWS.get(self.law) or model.code_of(model.Law, "law", self.law)
            demand = model.demanded_voltage(code, m, gains, law, x, bt, refset, self.time, ref)
        except (ValueError, ArithmeticError):  # a math function out of its range
            demand = math.nan
        if not math.isfinite(demand):
            if self._model is not None:
                self.error(f"{self.instance_name}: " + MESSAGES["no_voltage"].format(
                    t=self.time, demand=demand))
            return self._nan_outputs()
        limited = model.limit(demand, gains.E_max)
        saturated = limited != demand
        if saturated and not self._saturated and self._model is not None:
            self.log(MESSAGES["voltage_limited"].format(t=self.time, demand=demand,
                                                        E_max=gains.E_max), self.status.warning)
        if self._model is not None:
            self._saturated = saturated
        return {
            "E": limited,
            "E_demand": demand,
            "theta1_d": ref.theta,
            "e": bt.e,
            "s": bt.s,
            "eta": bt.eta,
            "x3d": bt.x3d,
        }

    def step(self, current_time: float, step_size: float) -> bool:
        if not (self._warned_step or step_size == self.Ts
                or math.isclose(step_size, self.Ts, rel_tol=1e-9)):
            self.log(f"{self.instance_name}: " + MESSAGES["step_not_Ts"].format(h=step_size,
                                                                                 Ts=self.Ts),
                     self.status.warning)
            self._warned_step = True
        self.time = current_time + step_size
        self._dirty = True
        return True
