"""The interface contract of both FMUs (docs/model.md, Interface), as data.

One description of every FMI variable: name, type, causality, variability, start value,
unit, description and dependencies. The slave classes register their variables from it
(in this order: value references are the list index + 1, see value_reference) and the build
writes the modelDescription.xml from it, so the two cannot drift apart. Beside it, what the
Python and the native FMUs share beyond the variables: the state machines (ALLOWED,
SET_STATES, STATE_WORDS, TYPE_WORDS), the serialized state's frame and the words of every
message (MESSAGES); the build writes them into the native FMUs' config.h.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from enum import IntEnum

from .model import (
    CHECK_WORDS,
    FINITE,
    Bound,
    ControllerGains,
    FingerParameters,
    Law,
    ReferenceKind,
    ReferenceSettings,
    describe_codes,
    fmi_name,
)

DEG = 180.0 / math.pi  # deg per rad


def value_reference(index: int) -> int:
    """The value reference of the variable at index of a variable list: its 1-based position
    in ModelVariables, in every FMU of both versions (FMI 3.0's `time` comes last, so it too).
    OMSimulator reads FMI 3.0's dependency lists, which hold value references, as 1-based
    positions, as FMI 2.0's are: with value reference = position both readings agree."""
    return index + 1


# Unit name -> (SI base-unit exponents, display units as (name, factor)).
UNITS: dict[str, tuple[dict[str, int], tuple[tuple[str, float], ...]]] = {
    "V": ({"kg": 1, "m": 2, "s": -3, "A": -1}, ()),
    "rad": ({"rad": 1}, (("deg", DEG),)),
    "rad/s": ({"rad": 1, "s": -1}, (("deg/s", DEG),)),
    "rad/s2": ({"rad": 1, "s": -2}, (("deg/s2", DEG),)),
    "rad/s3": ({"rad": 1, "s": -3}, (("deg/s3", DEG),)),
    "N.m": ({"kg": 1, "m": 2, "s": -2}, ()),
    "N.m/s": ({"kg": 1, "m": 2, "s": -3}, ()),
    "A": ({"A": 1}, ()),
    "N": ({"kg": 1, "m": 1, "s": -2}, ()),
    "m": ({"m": 1}, (("mm", 1000.0),)),
    "kg": ({"kg": 1}, (("g", 1000.0),)),
    "kg.m2": ({"kg": 1, "m": 2}, ()),
    "N.m.s/rad": ({"kg": 1, "m": 2, "s": -1, "rad": -1}, ()),
    "N.m/rad": ({"kg": 1, "m": 2, "s": -2, "rad": -1}, ()),
    "m/s2": ({"m": 1, "s": -2}, ()),
    "H": ({"kg": 1, "m": 2, "s": -2, "A": -2}, (("mH", 1000.0),)),
    "Ohm": ({"kg": 1, "m": 2, "s": -3, "A": -2}, ()),
    "N.m/A": ({"kg": 1, "m": 2, "s": -2, "A": -1}, ()),
    "V.s/rad": ({"kg": 1, "m": 2, "s": -2, "A": -1, "rad": -1}, ()),
    "s": ({"s": 1}, ()),
    "1/s": ({"s": -1}, ()),
}


@dataclass(frozen=True)
class Var:
    """One FMI scalar variable of the contract."""

    name: str
    type: str  # "Real", "Integer" or "Boolean"
    causality: str  # "parameter", "input" or "output"
    description: str
    start: float | int | bool | None = None
    unit: str | None = None
    variability: str | None = None  # None: "fixed" for parameters, "continuous" else
    depends: tuple[str, ...] = ()  # outputs: the inputs they depend on at an instant
    init_depends: tuple[str, ...] = ()  # outputs: extra exact-initial variables at init
    bound: Bound | None = None  # Real parameters and checked inputs: what values are valid
    codes: type[IntEnum] | None = None  # Integer parameters: the registry of valid codes
    derivative_of: str | None = None  # a state derivative (Model Exchange): of that state

    @property
    def min(self) -> float | int | None:
        """The modelDescription's min (a strict lower bound is written as the bound)."""
        if self.codes is not None:
            return min(int(c) for c in self.codes)
        return self.bound.lower if self.bound is not None else None

    @property
    def max(self) -> float | int | None:
        """The modelDescription's max."""
        if self.codes is not None:
            return max(int(c) for c in self.codes)
        return self.bound.upper if self.bound is not None else None

    @property
    def rule(self) -> str | None:
        """The validity rule in words, as the description states it."""
        if self.codes is not None:
            return describe_codes(self.codes)
        return self.bound.text() if self.bound is not None else None

    @property
    def full_description(self) -> str:
        """The description with the validity rule appended, as written for hosts."""
        return self.description if self.rule is None else f"{self.description} ({self.rule})"

    @property
    def display_unit(self) -> str | None:
        """The unit's first display unit (deg for rad), or None."""
        if self.unit is None:
            return None
        shown = UNITS[self.unit][1]
        return shown[0][0] if shown else None

    @property
    def fmi_variability(self) -> str:
        """FMI variability: fixed for parameters unless set, continuous for Reals."""
        if self.variability is not None:
            return self.variability
        if self.causality == "parameter":
            return "fixed"
        return "continuous" if self.type == "Real" else "discrete"


# Plant parameter units and descriptions, in FingerParameters' field order.
_PLANT_PARAMS: dict[str, tuple[str, str]] = {
    "m1": ("kg", "proximal link mass"),
    "m2": ("kg", "distal link mass"),
    "l1": ("m", "proximal link length"),
    "l2": ("m", "distal link length"),
    "r1": ("m", "proximal joint pulley radius"),
    "r2": ("m", "distal joint pulley radius (theta2 = (r1/r2)*theta1)"),
    "ra": ("m", "motor pulley radius"),
    "J": ("kg.m2", "motor rotor inertia"),
    "B": ("N.m.s/rad", "motor viscous damping"),
    "m_slider": ("kg", "slider mass"),
    "k_s1": ("N.m/rad", "proximal joint torsional spring stiffness"),
    "k_s2": ("N.m/rad", "distal joint torsional spring stiffness"),
    "g": ("m/s2", "gravity along -y in the finger plane (0 for a horizontal finger)"),
    "L": ("H", "armature inductance"),
    "Ra": ("Ohm", "armature resistance"),
    "Kt": ("N.m/A", "motor torque constant"),
    "Kb": ("V.s/rad", "back-EMF constant"),
}
assert tuple(_PLANT_PARAMS) == tuple(f.name for f in fields(FingerParameters))

PLANT_PARAMETER_NAMES = tuple(_PLANT_PARAMS)
_DEFAULT_PLANT = FingerParameters()


def bound_of(cls: type, name: str) -> Bound:
    """The bound a model parameter dataclass declares for its FMI variable `name`."""
    return next(f.metadata["bound"] for f in fields(cls) if fmi_name(f) == name)


def _plant_parameters(prefix: str = "") -> list[Var]:
    return [
        Var(name, "Real", "parameter", f"{prefix}{text}", getattr(_DEFAULT_PLANT, name), unit,
            bound=bound_of(FingerParameters, name))
        for name, (unit, text) in _PLANT_PARAMS.items()
    ]


# Which plant parameters each initial output depends on (through the initial state).
_GEOMETRY = ("m1", "m2", "l1", "l2", "r1", "r2", "ra", "k_s1", "k_s2", "g")
_START = ("theta1_start", "omega1_start", "start_at_equilibrium")
_INIT_TAU = ("theta1_start", "start_at_equilibrium") + _GEOMETRY
_ELECTRICAL = ("L", "Ra", "Kt", "Kb")  # enter the torque's rate only, not the tension
# the tension and the acceleration: the start and the mechanics, not the electrics
_INIT_TENSION = _START + tuple(n for n in PLANT_PARAMETER_NAMES if n not in _ELECTRICAL)

THETA1_LIMIT_BOUND = Bound(lower=0.0, lower_strict=True, allow_inf=True)

PLANT_VARIABLES: tuple[Var, ...] = (
    Var("E", "Real", "input", "motor input voltage, held over the communication step", 0.0, "V",
        bound=FINITE),
    Var("theta1", "Real", "output", "proximal joint angle from the x axis", None, "rad",
        init_depends=("theta1_start",)),
    Var("omega1", "Real", "output", "proximal joint angular velocity", None, "rad/s",
        init_depends=("omega1_start",)),
    Var("tau_a", "Real", "output", "motor torque Kt*i", None, "N.m", init_depends=_INIT_TAU),
    Var("theta2", "Real", "output", "distal joint angle relative to link 1", None, "rad",
        init_depends=("theta1_start", "r1", "r2")),
    Var("current", "Real", "output", "armature current", None, "A",
        init_depends=_INIT_TAU + ("Kt",)),
    Var("tendon_tension", "Real", "output",
        "tendon tension f1 + f2; negative means the tendon would go slack", None, "N",
        init_depends=_INIT_TENSION),
    Var("slider_x", "Real", "output", "slider displacement r1*theta1", None, "m",
        init_depends=("theta1_start", "r1")),
    *_plant_parameters(),
    Var("theta1_start", "Real", "parameter",
        "initial proximal joint angle, within +-theta1_limit", 0.0, "rad", bound=FINITE),
    Var("omega1_start", "Real", "parameter", "initial proximal joint velocity", 0.0, "rad/s",
        bound=FINITE),
    Var("start_at_equilibrium", "Boolean", "parameter",
        "start with the motor torque that holds the finger at rest at theta1_start "
        "(false: start with zero current)", True),
    Var("theta1_limit", "Real", "parameter",
        "joint-angle bound: a step that leaves |theta1| <= theta1_limit is discarded "
        "(inf: only a non-finite state is; tunable between steps)",
        math.pi, "rad", variability="tunable", bound=THETA1_LIMIT_BOUND),
)

# Model Exchange (the native plant): the continuous states are the outputs theta1, omega1,
# tau_a; their derivatives are local variables, after all the variables above (so value
# references of the co-simulation contract stay the same in every FMU). `depends`: the
# states and inputs a derivative depends on; `init_depends`: what it depends on at init.
PLANT_STATES = ("theta1", "omega1", "tau_a")
# In Model Exchange the states are knowns too: the plant's outputs are made from these
OUTPUT_STATE_DEPENDS = {
    "theta1": ("theta1",), "omega1": ("omega1",), "tau_a": ("tau_a",), "theta2": ("theta1",),
    "current": ("tau_a",), "tendon_tension": PLANT_STATES, "slider_x": ("theta1",),
}
STATE_NOMINALS = {"theta1": 1.0, "omega1": 10.0, "tau_a": 0.1}  # rad, rad/s, N.m
PLANT_DERIVATIVES: tuple[Var, ...] = (
    Var("der(theta1)", "Real", "local", "time derivative of theta1", None, "rad/s",
        derivative_of="theta1", depends=("omega1",), init_depends=("omega1_start",)),
    Var("der(omega1)", "Real", "local", "time derivative of omega1", None, "rad/s2",
        derivative_of="omega1", depends=("theta1", "omega1", "tau_a"), init_depends=_INIT_TENSION),
    Var("der(tau_a)", "Real", "local", "time derivative of tau_a (eq. 17)", None, "N.m/s",
        derivative_of="tau_a", depends=("omega1", "tau_a", "E"),
        init_depends=("omega1_start",) + _INIT_TAU + _ELECTRICAL),
)

_DEFAULT_GAINS = ControllerGains()
DEFAULT_LAW = Law.SAMPLED
_DEFAULT_REF = ReferenceSettings()
_SENSORS = ("theta1", "omega1", "tau_a")
_REF_INPUTS = ("theta1_ref", "dtheta1_ref", "ddtheta1_ref", "dddtheta1_ref")
_CTRL_ALL_PARAMS = (
    "lambda", "k1", "k2", *PLANT_PARAMETER_NAMES, "law", "Ts", "E_max",
    "reference", "step_amplitude", "step_time", "cubic_a2", "cubic_a3",
)
_REF_PARAMS = ("reference", "step_amplitude", "step_time", "cubic_a2", "cubic_a3")
_E_DEPENDS = _SENSORS + _REF_INPUTS
# The demand before the limit: everything but the limit
_DEMAND_PARAMS = tuple(n for n in _CTRL_ALL_PARAMS if n != "E_max")
# eq. (23): the mechanical model, lambda, k1 and the reference; not the motor's electrics,
# the law, Ts, k2 or the limit
_X3D_PARAMS = ("lambda", "k1", *(n for n in PLANT_PARAMETER_NAMES if n not in _ELECTRICAL),
               *_REF_PARAMS)

CONTROLLER_VARIABLES: tuple[Var, ...] = (
    Var("theta1", "Real", "input", "measured proximal joint angle", 0.0, "rad", bound=FINITE),
    Var("omega1", "Real", "input", "measured proximal joint velocity", 0.0, "rad/s",
        bound=FINITE),
    Var("tau_a", "Real", "input", "measured motor torque", 0.0, "N.m", bound=FINITE),
    Var("theta1_ref", "Real", "input", "external reference angle (reference = 0)", 0.0, "rad"),
    Var("dtheta1_ref", "Real", "input", "first derivative of the external reference",
        0.0, "rad/s"),
    Var("ddtheta1_ref", "Real", "input", "second derivative of the external reference",
        0.0, "rad/s2"),
    Var("dddtheta1_ref", "Real", "input", "third derivative of the external reference",
        0.0, "rad/s3"),
    Var("E", "Real", "output", "motor voltage command, limited to +-E_max", None, "V",
        depends=_E_DEPENDS, init_depends=_CTRL_ALL_PARAMS),
    Var("E_demand", "Real", "output", "voltage the law asks for before the +-E_max limit",
        None, "V", depends=_E_DEPENDS, init_depends=_DEMAND_PARAMS),
    Var("theta1_d", "Real", "output", "reference angle in use", None, "rad",
        depends=("theta1_ref",), init_depends=_REF_PARAMS),
    Var("e", "Real", "output", "tracking error theta1 - theta1_d", None, "rad",
        depends=("theta1", "theta1_ref"), init_depends=_REF_PARAMS),
    Var("s", "Real", "output", "error surface de/dt + lambda*e", None, "rad/s",
        depends=("theta1", "omega1", "theta1_ref", "dtheta1_ref"),
        init_depends=("lambda",) + _REF_PARAMS),
    Var("eta", "Real", "output", "error in virtual control tau_a - x3d", None, "N.m",
        depends=_SENSORS + _REF_INPUTS[:3], init_depends=_X3D_PARAMS),
    Var("x3d", "Real", "output", "virtual control, the desired motor torque (eq. 23)", None,
        "N.m", depends=_SENSORS[:2] + _REF_INPUTS[:3], init_depends=_X3D_PARAMS),
    Var("lambda", "Real", "parameter", "error surface slope", _DEFAULT_GAINS.lam, "1/s",
        bound=bound_of(ControllerGains, "lambda")),
    Var("k1", "Real", "parameter", "decay rate of s", _DEFAULT_GAINS.k1, "1/s",
        bound=bound_of(ControllerGains, "k1")),
    Var("k2", "Real", "parameter", "decay rate of eta (law 1)", _DEFAULT_GAINS.k2, "1/s",
        bound=bound_of(ControllerGains, "k2")),
    *_plant_parameters("controller model: "),
    Var("law", "Integer", "parameter", "control law", int(DEFAULT_LAW), codes=Law),
    Var("Ts", "Real", "parameter", "sampling period law 2 holds the voltage for",
        _DEFAULT_GAINS.Ts, "s", bound=bound_of(ControllerGains, "Ts")),
    Var("E_max", "Real", "parameter", "voltage limit", _DEFAULT_GAINS.E_max, "V",
        bound=bound_of(ControllerGains, "E_max")),
    Var("reference", "Integer", "parameter", "reference in use", int(_DEFAULT_REF.kind),
        codes=ReferenceKind),
    Var("step_amplitude", "Real", "parameter", "step reference amplitude",
        _DEFAULT_REF.step_amplitude, "rad", bound=bound_of(ReferenceSettings, "step_amplitude")),
    Var("step_time", "Real", "parameter", "step reference time", _DEFAULT_REF.step_time, "s",
        bound=bound_of(ReferenceSettings, "step_time")),
    Var("cubic_a2", "Real", "parameter", "cubic reference a2 in a2*t^2 + a3*t^3",
        _DEFAULT_REF.cubic_a2, "rad/s2", bound=bound_of(ReferenceSettings, "cubic_a2")),
    Var("cubic_a3", "Real", "parameter", "cubic reference a3 in a2*t^2 + a3*t^3",
        _DEFAULT_REF.cubic_a3, "rad/s3", bound=bound_of(ReferenceSettings, "cubic_a3")),
)

PLANT_DESCRIPTION = (
    "Two-link tendon-driven finger with slider and DC motor, reduced by the tendon "
    "constraint theta1 = (r2/r1)*theta2; input: motor voltage held over each step"
)
CONTROLLER_DESCRIPTION = (
    "Backstepping controller for the motor voltage of the tendon-driven finger "
    "(law 1: the paper's eq. 31; law 2: sampled-data variant for a held voltage)"
)

# Where each parameter's default comes from, in words: the one home of the sources (`cosim
# params` prints them, docs/model.md's Parameters table says the same). The controller's
# copies of the plant parameters share the plant's. "paper, Section IV": the paper's
# "Simulation results", which give the values in g and mm.
_PAPER = "paper, Section IV"
PARAMETER_SOURCES: dict[str, str] = {
    "m1": _PAPER,
    "m2": _PAPER,
    "l1": _PAPER,
    "l2": _PAPER,
    "r1": "assumed: the paper gives no joint pulley radii; r1 = ra makes its eq. (13) exact",
    "r2": "assumed: theta2 = 1.25*theta1, the distal joint turning faster as the finger curls",
    "ra": _PAPER,
    "J": _PAPER,
    "B": _PAPER,
    "m_slider": f"{_PAPER} (slider mass m)",
    "k_s1": "assumed: the paper has the springs (to keep the tendon taut) but no values",
    "k_s2": "assumed, as k_s1",
    "g": "assumed: the paper has G(theta) but no orientation; finger in a vertical plane",
    "L": "assumed: the paper models the motor's electrics (eq. 15-17) with no values; a small "
         "DC motor",
    "Ra": "assumed, as L (electrical time constant L/Ra = 0.25 ms)",
    "Kt": "assumed, as L",
    "Kb": "assumed: Kb = Kt, an ideal motor in SI units",
    "theta1_start": "assumed (the paper states no initial state)",
    "omega1_start": "assumed",
    "start_at_equilibrium": "assumed: start held at rest (docs/model.md, Start)",
    "theta1_limit": "the project: a step leaving |theta1| <= limit is discarded (tunable)",
    "lambda": _PAPER,
    "k1": _PAPER,
    "k2": f"{_PAPER} (used by law 1 only)",
    "law": "the project: 1 = the paper's eq. (31), 2 = the sampled-data law",
    "Ts": f"{_PAPER} (\"step size for simulation\"), taken as the sampling period",
    "E_max": "assumed: the paper sets no voltage limit; a small motor's supply",
    "reference": "the project: 0 = external inputs, 1 = step, 2 = cubic",
    "step_amplitude": f"{_PAPER}.A (60 deg)",
    "step_time": "assumed",
    "cubic_a2": f"{_PAPER}.B",
    "cubic_a3": f"{_PAPER}.B",
}
assert set(PARAMETER_SOURCES) == {v.name for v in PLANT_VARIABLES + CONTROLLER_VARIABLES
                                  if v.causality == "parameter"}


# (startTime, stopTime, stepSize) [s] of both FMUs' DefaultExperiment
DEFAULT_EXPERIMENT = (0.0, 10.0, 0.01)


def variable(variables: tuple[Var, ...], name: str) -> Var:
    """The contract variable `name` of a variable list."""
    return next(v for v in variables if v.name == name)


def validity(v: Var, value: float | int | bool) -> str | None:
    """What is wrong with value for variable v in words ('must be > 0'), or None."""
    if v.codes is not None:
        return None if value in {int(c) for c in v.codes} else (
            CHECK_WORDS["unknown_code"].format(codes=describe_codes(v.codes)))
    if v.bound is not None:
        return v.bound.violation(value)
    return None


# --- the state machines (names shared by the Python and C FMUs) --------------------------
#
# The words of every state (FMI 2.0's; FMI 3.0 renames two, STATE_WORDS) and where each
# function may be called, in the manner of the Reference FMUs' masks. The Python FMUs check
# their calls against ALLOWED; the build writes the same table into each native FMU's
# config.h (cosim/build/cheader.py) as MASK_fmi2DoStep-style macros. Model Exchange's states
# (ME_STATES) are the native plant's only: a Python FMU is never in them.

FMI_STATES = ("instantiated", "initialization mode", "step complete", "step failed",
              "terminated", "error", "fatal")
ME_STATES = ("event mode", "continuous-time mode")
INSTANTIATED, INITIALIZATION_MODE, STEP_COMPLETE, STEP_FAILED, TERMINATED, ERROR, FATAL = FMI_STATES
EVENT_MODE, CONTINUOUS_TIME_MODE = ME_STATES

# state -> its words in messages, per FMI version. FMI 3.0 has no "step failed" state: a
# discarded step leaves the FMU in step mode with terminateSimulation true; these FMUs then
# allow what FMI 2.0's step failed allows.
STATE_WORDS: dict[str, dict[str, str]] = {
    "fmi2": {s: s for s in FMI_STATES + ME_STATES},
    "fmi3": {**{s: s for s in FMI_STATES + ME_STATES}, STEP_COMPLETE: "step mode",
             STEP_FAILED: "step mode after a discarded step"},
}

# contract type -> its name in each FMI version's function names and messages
TYPE_WORDS: dict[str, dict[str, str]] = {
    "fmi2": {"Real": "Real", "Integer": "Integer", "Boolean": "Boolean", "String": "String"},
    "fmi3": {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean", "String": "String"},
}

_ANYWHERE = (INSTANTIATED, INITIALIZATION_MODE, *ME_STATES, STEP_COMPLETE, STEP_FAILED,
             TERMINATED, ERROR)
_GET = (INITIALIZATION_MODE, *ME_STATES, STEP_COMPLETE, STEP_FAILED, TERMINATED, ERROR)
_SET = (INSTANTIATED, INITIALIZATION_MODE, *ME_STATES, STEP_COMPLETE)
_ME_VALUES = (INITIALIZATION_MODE, *ME_STATES, TERMINATED, ERROR)
# The same in both versions: function name without the version prefix -> states
_ALLOWED_BOTH: dict[str, tuple[str, ...]] = {
    "SetDebugLogging": _ANYWHERE,
    "Reset": _ANYWHERE,
    "EnterInitializationMode": (INSTANTIATED,),
    "ExitInitializationMode": (INITIALIZATION_MODE,),
    "DoStep": (STEP_COMPLETE,),
    "Terminate": (*ME_STATES, STEP_COMPLETE, STEP_FAILED),
    "Get": _GET,
    "Set": _SET,
    "FMUState": _ANYWHERE,
    "EnterContinuousTimeMode": (EVENT_MODE,),
    "CompletedIntegratorStep": (CONTINUOUS_TIME_MODE,),
    "SetTime": ME_STATES,
    "SetContinuousStates": (CONTINUOUS_TIME_MODE,),
    "GetEventIndicators": _ME_VALUES,
    "GetContinuousStates": _ME_VALUES,
}
ALLOWED: dict[str, dict[str, tuple[str, ...]]] = {
    "fmi2": {
        **_ALLOWED_BOTH,
        "SetupExperiment": (INSTANTIATED,),
        "GetDirectionalDerivative": _GET,
        "SetRealInputDerivatives": (INSTANTIATED, INITIALIZATION_MODE, STEP_COMPLETE),
        "GetRealOutputDerivatives": (STEP_COMPLETE, STEP_FAILED, TERMINATED, ERROR),
        "CancelStep": (),  # fmi2DoStep never returns fmi2Pending: never a step to cancel
        "GetStatus": (STEP_COMPLETE, STEP_FAILED, TERMINATED),
        "EnterEventMode": ME_STATES,
        "NewDiscreteStates": (EVENT_MODE,),
        "GetDerivatives": (*ME_STATES, TERMINATED, ERROR),
        "GetNominalsOfContinuousStates": (INSTANTIATED, *ME_STATES, TERMINATED, ERROR),
    },
    "fmi3": {
        **_ALLOWED_BOTH,
        # pythonfmu3 never calls the slave's setup_experiment: the C glue has no such function
        "SetupExperiment": (INSTANTIATED,),
        "EnterConfigurationMode": (INSTANTIATED, STEP_COMPLETE),
        "GetDerivative": _GET,
        "GetOutputDerivatives": (STEP_COMPLETE, STEP_FAILED, TERMINATED, ERROR),
        "Dependencies": _ANYWHERE,
        "EnterEventMode": (CONTINUOUS_TIME_MODE,),  # FMI 2.0: event mode too
        "UpdateDiscreteStates": (EVENT_MODE,),
        "GetContinuousStateDerivatives": _ME_VALUES,
        "GetNominalsOfContinuousStates": _ME_VALUES,
        "GetNumberOf": (INSTANTIATED, *_ME_VALUES),
        # configuration mode's exit, step mode from event mode, clocks: never
        "Never": (),
    },
}

# Where fmi*Set* may change a variable, by kind (FMI 2.0, table of 4.2.4; in Model Exchange
# an input in event and continuous-time mode, a tunable parameter in event mode only)
SET_STATES: dict[str, tuple[str, ...]] = {
    "input": (INSTANTIATED, INITIALIZATION_MODE, *ME_STATES, STEP_COMPLETE),
    "tunable": (INSTANTIATED, INITIALIZATION_MODE, EVENT_MODE, STEP_COMPLETE),
    "fixed": (INSTANTIATED, INITIALIZATION_MODE),
}


def allowed_set_states(v: Var) -> tuple[str, ...]:
    """States in which fmi*Set* may change variable v (SET_STATES)."""
    if v.causality in ("output", "local"):
        return ()
    if v.causality == "input":
        return SET_STATES["input"]
    return SET_STATES["tunable" if v.fmi_variability == "tunable" else "fixed"]


# The frame of a serialized FMU state, the same in the Python and the native FMUs
# (fmu_src.slave_logic, fmu_src/native/glue.c; config.h has them as SER_MAGIC, SER_VERSION)
STATE_MAGIC = b"FMUSTATE"  # its first 8 bytes
STATE_FORMAT_VERSION = 1  # the format of the frame

# --- the words of every message both the Python and the C FMUs give ----------------------
#
# str.format templates (Python formats them as they stand); the build writes each into the
# native FMUs' config.h as a printf format, MSG_<key> (cosim/build/cheader.py: {x!r} is the
# C's repr_double text, {x:.6g} its %.6g, a plain {x} a string unless cheader says
# otherwise). A message of an FMI call starts with the instance name and ": ", which the
# templates leave out; function: the FMI function's name, with its version prefix.
MESSAGES: dict[str, str] = {
    **CHECK_WORDS,
    # instantiation (the native FMUs': pythonfmu instantiates the Python ones)
    "empty_name": "instanceName is empty",
    "only_cosimulation": "only co-simulation is supported",
    # the state machine and the calls' arguments
    "not_allowed": "{function} is not allowed in state {state}",
    "start_not_finite": "{function}: startTime = {start!r} is not finite",
    "no_variable": "{function}: no variable has value reference {vr}",
    "wrong_type": "{function}: {name} (value reference {vr}) is of type {type}, not {kind}",
    "not_settable": "{function}: {name} is {what}: it cannot be set",
    "fixed_parameter": "{function}: parameter {name} is fixed: it cannot be set in state {state} "
                       "(only before {prefix}ExitInitializationMode)",
    "not_settable_now": "{function}: {name} cannot be set in state {state}",
    "set_parameter": "{function}: parameter {name} = {value!r} {problem}",
    "time_not_settable": "{function}: time is the independent variable: it cannot be set",
    "time_type": "{function}: time (value reference {vr}) is of type Float64, not {kind}",
    # a communication step
    "step_size": "communicationStepSize = {h!r} must be > 0",
    "step_time": "currentCommunicationPoint = {t!r} but the FMU is at t = {time!r}",
    "bad_input": "input {name} = {value!r}{unit} at t = {t!r}",
    # serialized FMU states
    "state_magic": "the {nbytes} bytes are not an FMU state of this FMU (bad magic)",
    "state_checksum": "checksum mismatch: the {nbytes} bytes were changed after serialization",
    "state_version": "format version {version}, this FMU reads version {known}",
    # the plant
    "start_beyond_limit": "parameter theta1_start = {start!r} rad is beyond "
                          "theta1_limit = {limit!r} rad",
    "slack_at_start": "tendon tension {T:.6g} N < 0 at the start t = {t:.6g} s: the taut-tendon "
                      "assumption of the model is violated",
    "slack": "tendon tension {T:.6g} N < 0 at t = {t:.6g} s: the taut-tendon assumption of the "
             "model is violated",
    "too_many_substeps": "communicationStepSize = {h!r} s needs {nsub} inner steps, more than the "
                         "{max_substeps} one {prefix}DoStep takes (at most {longest:g} s): nothing "
                         "integrated, the FMU stays at t = {time!r} s",
    "joint_limit": "joint limit reached in the step to t = {t:.6g} s: theta1 = {theta1!r} rad, "
                   "omega1 = {omega1!r} rad/s, tau_a = {tau_a!r} N.m (|theta1| beyond "
                   "theta1_limit = {limit!r} rad, E = {E!r} V)",
    "diverged": "plant diverged in the step to t = {t:.6g} s: theta1 = {theta1!r} rad, "
                "omega1 = {omega1!r} rad/s, tau_a = {tau_a!r} N.m (|theta1| bound "
                "theta1_limit = {limit!r} rad, E = {E!r} V)",
    # the controller
    "sensor_not_finite": "input {name} = {value!r} at t = {t!r}: E is NaN",
    "no_voltage": "the control law gives no finite voltage at t = {t!r} (E_demand = {demand!r}): "
                  "E is NaN",
    "voltage_limited": "voltage limited at t = {t:.6g} s: the law asks E = {demand:.6g} V, beyond "
                       "E_max = {E_max!r} V (output E_demand shows the demand)",
    "step_not_Ts": "communication step {h!r} s differs from Ts = {Ts!r} s that law 2 holds the "
                   "voltage for",
}
