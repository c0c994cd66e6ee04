"""pythonfmu3 slave classes: FingerPlant3 and BacksteppingController3 (FMI 3.0 twins).

The contract, the state machine and the checks are in fmu_src.slave_logic, shared with the
FMI 2.0 classes (fmu_src.slaves); here is only what pythonfmu3's FMI 3.0 API names or
answers differently: the base class, how a variable is registered (Float64, Int32,
Boolean, and the independent variable time after the contract's variables), the get/set
method names, fmi3DoStep's result (fmi3Error for a step called where FMI forbids it,
fmi3Discard with terminateSimulation for a discarded one) and the statuses.
"""

from __future__ import annotations

from typing import NoReturn

from pythonfmu3 import Fmi3Slave
from pythonfmu3.default_experiment import DefaultExperiment
from pythonfmu3.enums import Fmi3Causality, Fmi3Status, Fmi3Variability
from pythonfmu3.fmi3slave import Fmi3StepResult
from pythonfmu3.variables import Boolean, Float64, Int32, String

from .contract import DEFAULT_EXPERIMENT, MESSAGES
from .pythonfmu3_fixes import HostLog3
from .slave_logic import (
    FMI3,
    ContractLogic,
    ControllerLogic,
    PlantLogic,
    not_allowed,
)

_TYPES = {"Real": Float64, "Integer": Int32, "Boolean": Boolean, "String": String}
TIME = "time"  # FMI 3.0's independent variable
_STEP_OK = Fmi3StepResult(status=Fmi3Status.ok)  # a named tuple: one for every step that went well


class _Contract3Slave(ContractLogic, Fmi3Slave):
    """contract.ContractLogic under pythonfmu3's FMI 3.0 API."""

    fmi = FMI3
    status = Fmi3Status
    variable_classes = _TYPES
    causalities = Fmi3Causality
    variabilities = Fmi3Variability
    debug_flag = {"debug": True}  # status OK messages: sent by the wrapper with logging on only

    def __init__(self, **kwargs) -> None:
        super().__init__(**kwargs)
        # the host's logger, for the messages queued before a method raises (raise_in_fmu)
        self.host_log = HostLog3(kwargs.get("logger"))
        self.default_experiment = DefaultExperiment(*DEFAULT_EXPERIMENT)
        time = Float64(TIME, causality=Fmi3Causality.independent,
                       variability=Fmi3Variability.continuous, description="simulation time",
                       getter=lambda: self.time)
        self.register_variable(time)
        self.time_vr = time.value_reference  # len(self.variables) + 1, as the native twin's
        self._get["Real"][self.time_vr] = time.getter

    def _no_variable(self, function: str, kind: str, vr: int) -> NoReturn:
        if vr == self.time_vr:
            if kind == "Real":
                self.reject(MESSAGES["time_not_settable"].format(function=function))
            self.reject(MESSAGES["time_type"].format(function=function, vr=vr,
                                                     kind=self.fmi.types.get(kind, kind)))
        super()._no_variable(function, kind, vr)

    def _no_type(self, function: str, kind: str, vrs: list[int]) -> list:
        """Get or set of a type the FMU has no variable of (Int64, UInt64, String)."""
        name = f"fmi3{function}{kind}"
        if self.fmi_state not in self.fmi.allowed[function]:
            self.reject(not_allowed(name, self.fmi.states[self.fmi_state]))
        for vr in vrs:
            v = self._var_of.get(vr)
            if v is None and vr != self.time_vr:
                self.reject(MESSAGES["no_variable"].format(function=name, vr=vr))
            self.reject(MESSAGES["wrong_type"].format(
                function=name, name=TIME if v is None else v.name, vr=vr,
                type="Float64" if v is None else self.fmi.types[v.type], kind=kind))
        return []

    # --- what pythonfmu3 calls ----------------------------------------------------------------

    def do_step(self, current_time: float, step_size: float) -> Fmi3StepResult:
        if self.fmi_state not in self._allowed["DoStep"]:
            # FMI 3.0 answers a call where it is not allowed with fmi3Error, state unchanged
            self.error(f"{self.instance_name}: {self.not_allowed('DoStep')}")
            return Fmi3StepResult(status=Fmi3Status.error)
        if super().do_step(current_time, step_size):
            return _STEP_OK
        # the FMU cannot go on after a discarded step: it asks the host to terminate
        return Fmi3StepResult(status=Fmi3Status.discard, terminateSimulation=True)

    def get_float64(self, vrs: list[int]) -> list[float]:
        return self._getter_values("Real", vrs)

    def get_int32(self, vrs: list[int]) -> list[int]:
        return self._getter_values("Integer", vrs)

    def get_boolean(self, vrs: list[int]) -> list[bool]:
        return self._getter_values("Boolean", vrs)

    def set_float64(self, vrs: list[int], values: list[float]) -> None:
        self._set_values("Real", vrs, values)

    def set_int32(self, vrs: list[int], values: list[int]) -> None:
        self._set_values("Integer", vrs, values)

    def set_boolean(self, vrs: list[int], values: list[bool]) -> None:
        self._set_values("Boolean", vrs, values)

    def get_int64(self, vrs: list[int]) -> list[int]:
        return self._no_type("Get", "Int64", vrs)

    def get_uint64(self, vrs: list[int]) -> list[int]:
        return self._no_type("Get", "UInt64", vrs)

    def get_string(self, vrs: list[int]) -> list[str]:
        return self._no_type("Get", "String", vrs)

    def set_int64(self, vrs: list[int], values: list[int]) -> None:
        self._no_type("Set", "Int64", vrs)

    def set_uint64(self, vrs: list[int], values: list[int]) -> None:
        self._no_type("Set", "UInt64", vrs)

    def set_string(self, vrs: list[int], values: list[str]) -> None:
        self._no_type("Set", "String", vrs)


class FingerPlant3(PlantLogic, _Contract3Slave):
    """FMI 3.0 twin of slaves.FingerPlant."""

    model_name = "FingerPlant3"


class BacksteppingController3(ControllerLogic, _Contract3Slave):
    """FMI 3.0 twin of slaves.BacksteppingController."""

    model_name = "BacksteppingController3"
