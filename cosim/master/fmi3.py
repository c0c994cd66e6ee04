"""FMI 3.0 slaves for the master, beside the FMI 2.0 `Slave` of cosim.master.fmi2.

`Slave3` has the interface of `Slave` (value references by name, feedthrough, preallocated
calls for the stepping loop, start values, logging, reset, close), driven through fmpy's
FMU3Slave (or FMU3Model for Model Exchange, which the master integrates as it does for
FMI 2.0): fmi3GetFloat64/fmi3SetFloat64 with nValues, fmi3DoStep with its out-arguments,
fmi3EnterInitializationMode with the start and stop time (FMI 3.0 has no
fmi3SetupExperiment). `open_slave` (cosim.master.slaves) picks the class from the
modelDescription's fmiVersion, so the master mixes versions: an FMI 2.0 plant with an
FMI 3.0 controller and the other way round.
"""

from __future__ import annotations

import ctypes
import dataclasses
from collections.abc import Callable

from fmpy.fmi3 import (
    FMU3Model,
    FMU3Slave,
    fmi3Boolean,
    fmi3Float64,
    fmi3ValueReference,
    fmi3Warning,
)

from .fmi2 import Slave
from .plan import VarInfo

_FMI2_TYPES = {"Float64": "Real", "Int32": "Integer"}  # the call plan's kinds
_FMI3_KINDS = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean"}


def ssp_type(fmi_type: str) -> str:
    """The SSP 1.0 connector and parameter type of an FMI 2.0 or 3.0 variable type (SSP 1.0
    knows FMI 2.0's names: FMI 3.0's Float64 and Int32 are its Real and Integer)."""
    return _FMI2_TYPES.get(fmi_type, fmi_type)


class Slave3(Slave):
    """One FMI 3.0 instance driven through fmpy's FMU3Slave (co-simulation) or FMU3Model
    (Model Exchange, integrated by the master as Slave does for FMI 2.0)."""

    fmi = "3.0"
    _FMU_CLASSES = {"cs": FMU3Slave, "me": FMU3Model}
    _TOKEN = "instantiationToken"
    _REAL = fmi3Float64
    _SETTERS = {"Float64": ("setFloat64", float), "Int32": ("setInt32", int),
                "Enumeration": ("setInt32", int), "Boolean": ("setBoolean", bool)}

    _STATE_CALLS = ("getFMUState", "setFMUState", "freeFMUState", "serializeFMUState",
                    "deserializeFMUState")
    _STATE_WORDS = ("canGetAndSetFMUState", "canSerializeFMUState")

    def __init__(self, filename: str, instance_name: str,
                 echo: Callable[[str], None] | None = print, prefer: str = "cs"):
        super().__init__(filename, instance_name, echo, prefer)
        self.last_step: tuple[bool, bool, bool, float] | None = None  # fmi3DoStep's out-args

    def _instantiate(self) -> None:
        """fmi3Instantiate* with logging on, the log kept by _log_message."""
        self.fmu.instantiate(loggingOn=True, logMessage=self._log_message)

    def _log_message(self, env, status, category, message) -> None:
        # FMI 3.0's callback has no instance name: the FMUs' messages begin with it
        self._record_log(self.name, status, category, message)

    # --- preallocated calls for the stepping loop (as Slave's) ---------------------
    # The master's call plan works in FMI 2.0's kinds (Real, Integer, Boolean) on staging
    # arrays of fmi2Real, fmi2Integer and fmi2Boolean: Float64 and Int32 have the same C
    # types and are read and written in place; fmi3Boolean (C bool) goes through a buffer.

    def variable(self, name: str) -> VarInfo:
        """As Slave.variable, with FMI 3.0's Float64 and Int32 under FMI 2.0's names
        Real and Integer, so that the call plan connects variables of both versions."""
        v = super().variable(name)
        return dataclasses.replace(v, type=_FMI2_TYPES.get(v.type, v.type))

    def _transfer(self, direction: str, kind: str, vrs: list[int] | tuple[int, ...],
                  values: ctypes.Array) -> Callable[[], None]:
        """fmi3<direction><Float64|Int32|Boolean> of vrs on the first len(vrs) entries of
        values, as one call (Booleans through a buffer of C bool)."""
        name = f"fmi3{direction}{_FMI3_KINDS[kind]}"
        f = self._function(name)
        c = self.fmu.component
        n = len(vrs)
        refs = (fmi3ValueReference * n)(*vrs)
        if kind != "Boolean":  # Float64 and Int32 are read and written in place
            def transfer() -> None:
                status = f(c, refs, n, values, n)
                if status > fmi3Warning:
                    self._fail(name, status)

            return transfer
        buffer = (fmi3Boolean * n)()
        if direction == "Get":
            def transfer() -> None:
                status = f(c, refs, n, buffer, n)
                if status > fmi3Warning:
                    self._fail(name, status)
                for k in range(n):
                    values[k] = int(buffer[k])
        else:
            def transfer() -> None:
                for k in range(n):
                    buffer[k] = bool(values[k])
                status = f(c, refs, n, buffer, n)
                if status > fmi3Warning:
                    self._fail(name, status)

        return transfer

    def stepper(self) -> Callable[[float, float], None]:
        """A call that does fmi3DoStep(t, h) with noSetFMUStatePriorToCurrentPoint true; a
        status above fmi3Warning raises, and so does terminateSimulation with fmi3OK (a Model
        Exchange FMU: the master integrates it from t to t + h, its inputs held)."""
        if self._me is not None:
            return self._me.stepper()
        f = self._function("fmi3DoStep")
        c = self.fmu.component
        event, terminate, early, last = fmi3Boolean(), fmi3Boolean(), fmi3Boolean(), fmi3Float64()
        refs = (ctypes.byref(event), ctypes.byref(terminate), ctypes.byref(early),
                ctypes.byref(last))

        def step(t: float, h: float) -> None:
            status = f(c, t, h, fmi3Boolean(True), *refs)
            if status > fmi3Warning or terminate.value:
                self.last_step = (event.value, terminate.value, early.value, last.value)
                self._fail("fmi3DoStep", status)

        return step

    # --- initialization, start values ----------------------------------------------------

    def setup_experiment(self, start_time: float, stop_time: float | None) -> None:
        """FMI 3.0 has no fmi3SetupExperiment: the times go to fmi3EnterInitializationMode."""
        self._times = (start_time, stop_time)

    def enter_initialization_mode(self) -> None:
        start, stop = getattr(self, "_times", (0.0, None))
        self.fmu.enterInitializationMode(startTime=start, stopTime=stop)

    def reset(self, echo: Callable[[str], None] | None = print) -> None:
        """fmi3Reset: back to the state after instantiation, with an empty log."""
        super().reset(echo)
        self._times = (0.0, None)

