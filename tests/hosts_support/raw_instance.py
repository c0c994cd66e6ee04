"""One instance of an FMU opened with fmpy's FMU2Slave / FMU3Slave / FMU2Model / FMU3Model
directly (not the master), for tests that make the FMI calls themselves: its
modelDescription, value references by name, its log [(status, category, message)], Real
get and set under either version's names, freed with its extraction."""

from __future__ import annotations

import shutil
from pathlib import Path

from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Model, FMU2Slave
from fmpy.fmi3 import FMU3Model, FMU3Slave

from .fmi2_log import Fmi2Log


class RawInstance:
    """An instance of `fmu` (FMI 2.0 or 3.0; Model Exchange when `me`), instantiated."""

    def __init__(self, fmu: Path, instance: str = "a", logging_on: bool = False,
                 me: bool = False) -> None:
        self.md = md = read_model_description(str(fmu))
        self.fmi3 = md.fmiVersion.startswith("3")
        self.me = me
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        self.log: list[tuple[int, str, str]] = []
        self.dir = extract(str(fmu))
        spec = md.modelExchange if me else md.coSimulation
        cls = {(False, False): FMU2Slave, (False, True): FMU2Model, (True, False): FMU3Slave,
               (True, True): FMU3Model}[(self.fmi3, me)]
        self.fmu = cls(guid=md.instantiationToken if self.fmi3 else md.guid, unzipDirectory=self.dir,
                       modelIdentifier=spec.modelIdentifier, instanceName=instance)
        if self.fmi3:
            self.fmu.instantiate(loggingOn=logging_on, logMessage=self._log3)
        else:
            # fmpy's FMI 2.0 proxy has one logger per process: routed by instance
            self._log2 = Fmi2Log(self.log)
            self.fmu.instantiate(callbacks=self._log2.callbacks, loggingOn=logging_on)

    def _log3(self, env, status, category, message) -> None:
        self.log.append((status, (category or b"").decode(), (message or b"").decode()))

    def messages(self, status: int | None = None) -> list[str]:
        """The logged messages (of one status, if given)."""
        return [m for s, _, m in self.log if status is None or s == status]

    def enter_initialization(self, start: float = 0.0) -> None:
        """Into initialization mode at `start` (FMI 2.0: after fmi2SetupExperiment)."""
        if self.fmi3:
            self.fmu.enterInitializationMode(startTime=start)
        else:
            self.fmu.setupExperiment(startTime=start)
            self.fmu.enterInitializationMode()

    def set_real(self, name: str, value: float) -> None:
        (self.fmu.setFloat64 if self.fmi3 else self.fmu.setReal)([self.vr[name]], [value])

    def get_reals(self, vrs) -> list[float]:
        return (self.fmu.getFloat64 if self.fmi3 else self.fmu.getReal)(list(vrs))

    def close(self) -> None:
        """Free the instance and remove its extraction."""
        try:
            self.fmu.freeInstance()
        finally:
            if not self.fmi3:
                self._log2.forget()
            shutil.rmtree(self.dir, ignore_errors=True)
