"""pythonfmu slave classes: FingerPlant and BacksteppingController (FMI 2.0).

The contract, the state machine and the checks are in fmu_src.slave_logic, shared with the
FMI 3.0 twins (fmu_src.slaves3); here is only what pythonfmu's FMI 2.0 API names: the
base class, how a variable is registered, the get/set method names and the statuses.
"""

from __future__ import annotations

from pythonfmu import Fmi2Slave
from pythonfmu.default_experiment import DefaultExperiment
from pythonfmu.enums import Fmi2Causality, Fmi2Status, Fmi2Variability
from pythonfmu.variables import Boolean, Integer, Real, String

from .contract import DEFAULT_EXPERIMENT
from .pythonfmu_fixes import HostLog
from .slave_logic import (
    FMI2,
    ContractLogic,
    ControllerLogic,
    FMICallRejected,
    PlantLogic,
)

__all__ = ["BacksteppingController", "FMICallRejected", "FingerPlant"]

_TYPES = {"Real": Real, "Integer": Integer, "Boolean": Boolean, "String": String}


class _ContractSlave(ContractLogic, Fmi2Slave):
    """contract.ContractLogic under pythonfmu's FMI 2.0 API."""

    fmi = FMI2
    status = Fmi2Status
    variable_classes = _TYPES
    causalities = Fmi2Causality
    variabilities = Fmi2Variability

    def __init__(self, **kwargs) -> None:
        super().__init__(**kwargs)
        # the host's logger, for the messages queued before a method raises (raise_in_fmu)
        self.host_log = HostLog(kwargs.get("logger"), self.instance_name)
        self.default_experiment = DefaultExperiment(*DEFAULT_EXPERIMENT)


    # pythonfmu's own methods look up and type-check every variable on every call; these go
    # straight to the registered getters and setters, and check the state and the variable.

    def get_real(self, vrs: list[int]) -> list[float]:
        return self._getter_values("Real", vrs)

    def get_integer(self, vrs: list[int]) -> list[int]:
        return self._getter_values("Integer", vrs)

    def get_boolean(self, vrs: list[int]) -> list[bool]:
        return self._getter_values("Boolean", vrs)

    def get_string(self, vrs: list[int]) -> list[str]:
        return self._getter_values("String", vrs) if vrs else []

    def set_real(self, vrs: list[int], values: list[float]) -> None:
        self._set_values("Real", vrs, values)

    def set_integer(self, vrs: list[int], values: list[int]) -> None:
        self._set_values("Integer", vrs, values)

    def set_boolean(self, vrs: list[int], values: list[bool]) -> None:
        self._set_values("Boolean", vrs, values)

    def set_string(self, vrs: list[int], values: list[str]) -> None:
        if vrs:
            self._set_values("String", vrs, values)


class FingerPlant(PlantLogic, _ContractSlave):
    """Finger + slider + DC motor; integrates the reduced plant with E held per step."""

    model_name = "FingerPlant"


class BacksteppingController(ControllerLogic, _ContractSlave):
    """Backstepping voltage controller; E is computed from the inputs at the same instant."""

    model_name = "BacksteppingController"
