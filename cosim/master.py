"""Stepping of FMI 2.0 co-simulation slaves with fmpy: instantiate, initialize, step.

Time is t_k = t0 + k*h, computed, never accumulated. At each communication point the
connections are evaluated in the order their declared dependencies allow
(Gauss-Seidel: outputs without feedthrough first, then outputs that depend on inputs
set at that same point), then every slave steps to t_k + h. The Jacobi option reads all
outputs before setting any input, as a master that steps all FMUs at once does; it adds
one step of delay through a direct-feedthrough FMU.
"""

from __future__ import annotations

import math
import shutil
import tempfile
import time as _time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field

from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
)

from .connections import Connection, evaluation_order
from .recording import Recorder

_STATUS = ["OK", "WARNING", "DISCARD", "ERROR", "FATAL", "PENDING"]


@dataclass
class LogEntry:
    """One message an FMU sent to the logger callback."""

    instance: str
    status: str
    category: str
    message: str


class Slave:
    """One FMU instance driven through fmpy, with value references looked up by name."""

    def __init__(self, filename: str, instance_name: str, echo: Callable[[str], None] | None = print):
        self.filename = str(filename)
        self.name = instance_name
        self.md = read_model_description(self.filename)
        if self.md.coSimulation is None:
            raise ValueError(f"{filename}: the FMU has no co-simulation interface")
        self.vars = {v.name: v for v in self.md.modelVariables}
        self.log: list[LogEntry] = []
        self._echo = echo
        self._dir = extract(self.filename, tempfile.mkdtemp(prefix=f"cosim_{instance_name}_"))
        self._callbacks = fmi2CallbackFunctions()
        self._callbacks.logger = fmi2CallbackLoggerTYPE(self._logger)
        from fmpy.fmi2 import calloc, free

        self._callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        self._callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        try:
            from ctypes import byref

            from fmpy.logging import addLoggerProxy

            addLoggerProxy(byref(self._callbacks))
        except (ImportError, OSError, AttributeError):
            pass
        try:
            self.fmu = FMU2Slave(
                guid=self.md.guid,
                unzipDirectory=self._dir,
                modelIdentifier=self.md.coSimulation.modelIdentifier,
                instanceName=instance_name,
            )
            self.fmu.instantiate(callbacks=self._callbacks, loggingOn=True)
        except BaseException:
            shutil.rmtree(self._dir, ignore_errors=True)
            raise
        self._alive = True

    def _logger(self, component, instance, status, category, message) -> None:
        entry = LogEntry(
            instance.decode("utf-8", "replace") if instance else self.name,
            _STATUS[status] if 0 <= status < len(_STATUS) else str(status),
            category.decode("utf-8", "replace") if category else "",
            message.decode("utf-8", "replace") if message else "",
        )
        self.log.append(entry)
        if self._echo is not None and status > 0:
            self._echo(f"[{entry.status}] {entry.instance}: {entry.message}")

    def vr(self, name: str) -> int:
        """Value reference of the variable `name` (KeyError naming the FMU if absent)."""
        try:
            return self.vars[name].valueReference
        except KeyError:
            raise KeyError(f"{self.filename}: no variable named '{name}'") from None

    def feedthrough(self) -> dict[str, set[str]]:
        """For each output, the inputs it depends on at the same instant."""
        out: dict[str, set[str]] = {}
        inputs = {v.name for v in self.md.modelVariables if v.causality == "input"}
        for unknown in self.md.outputs:
            if unknown.dependencies is None:  # not declared: may depend on every input
                out[unknown.variable.name] = set(inputs)
            else:
                out[unknown.variable.name] = {
                    d.name for d in unknown.dependencies if d.causality == "input"
                }
        return out

    def set_start_values(self, values: dict[str, float | int | bool]) -> None:
        """Set parameters or inputs by name, each with the setter of its type."""
        for name, value in values.items():
            v = self.vars.get(name)
            if v is None:
                raise KeyError(f"{self.filename}: no variable named '{name}' (value {value!r})")
            if v.type == "Real":
                self.fmu.setReal([v.valueReference], [float(value)])
            elif v.type in ("Integer", "Enumeration"):
                self.fmu.setInteger([v.valueReference], [int(value)])
            elif v.type == "Boolean":
                self.fmu.setBoolean([v.valueReference], [bool(value)])
            else:
                raise TypeError(f"{name}: unsupported type {v.type}")

    def messages(self, min_status: int = 1) -> str:
        """The FMU's log messages of at least the given status, one per line."""
        return "\n".join(
            f"[{e.status}] {e.instance}: {e.message}" for e in self.log
            if e.status in _STATUS[min_status:]
        )

    def close(self) -> None:
        """Terminate and free the instance, unload the library, remove the extraction."""
        if self._alive:
            self._alive = False
            try:
                self.fmu.terminate()
            except FMICallException:
                pass
            try:
                self.fmu.freeInstance()
            except (FMICallException, OSError):
                pass
            shutil.rmtree(self._dir, ignore_errors=True)


@contextmanager
def loaded(fmus: dict[str, str], echo: Callable[[str], None] | None = print
           ) -> Iterator[dict[str, Slave]]:
    """Slaves for {instance name: FMU path}, freed on every path out, errors included."""
    slaves: dict[str, Slave] = {}
    try:
        for name, path in fmus.items():
            slaves[name] = Slave(str(path), name, echo)
        yield slaves
    finally:
        for s in slaves.values():
            s.close()


@dataclass
class RunResult:
    """What a co-simulation run produced."""

    recorder: Recorder
    status: str  # "ok" or "failed"
    message: str = ""
    wall_time: float = 0.0  # s
    steps: int = 0
    order: list[Connection] = field(default_factory=list)


class Master:
    """Couples slaves through connections and steps them at t_k = t0 + k*h."""

    def __init__(
        self,
        slaves: dict[str, Slave],
        connections: list[Connection],
        step_size: float,
        start_time: float = 0.0,
        stop_time: float = 10.0,
        scheme: str = "gauss-seidel",
    ) -> None:
        if not (step_size > 0.0 and math.isfinite(step_size)):
            raise ValueError(f"step_size = {step_size!r} must be > 0")
        if not (stop_time > start_time):
            raise ValueError(f"stop_time = {stop_time!r} must be > start_time = {start_time!r}")
        if scheme not in ("gauss-seidel", "jacobi"):
            raise ValueError(f"scheme = {scheme!r} must be 'gauss-seidel' or 'jacobi'")
        self.slaves = slaves
        self.h = step_size
        self.t0 = start_time
        self.tf = stop_time
        self.scheme = scheme
        n = round((stop_time - start_time) / step_size)
        if not math.isclose(start_time + n * step_size, stop_time, rel_tol=1e-9, abs_tol=1e-12):
            raise ValueError(
                f"stop_time - start_time = {stop_time - start_time!r} is not a multiple of "
                f"step_size = {step_size!r}"
            )
        self.n_steps = n
        for c in connections:
            slaves[c.src].vr(c.src_var)
            slaves[c.dst].vr(c.dst_var)
        feed = {name: s.feedthrough() for name, s in slaves.items()}
        self.order = evaluation_order(connections, feed) if scheme == "gauss-seidel" \
            else list(connections)
        # Consecutive connections between the same two slaves go in one get and one set.
        self._plan: list[tuple[FMU2Slave, list[int], FMU2Slave, list[int]]] = []
        last = None
        for c in self.order:
            if last is not None and (last.src, last.dst) == (c.src, c.dst):
                self._plan[-1][1].append(slaves[c.src].vr(c.src_var))
                self._plan[-1][3].append(slaves[c.dst].vr(c.dst_var))
            else:
                self._plan.append((slaves[c.src].fmu, [slaves[c.src].vr(c.src_var)],
                                   slaves[c.dst].fmu, [slaves[c.dst].vr(c.dst_var)]))
            last = c

    def _exchange(self) -> None:
        if self.scheme == "gauss-seidel":
            for src, svrs, dst, dvrs in self._plan:
                dst.setReal(dvrs, src.getReal(svrs))
        else:
            values = [src.getReal(svrs) for src, svrs, _, _ in self._plan]
            for (_, _, dst, dvrs), value in zip(self._plan, values):
                dst.setReal(dvrs, value)

    def initialize(self, start_values: dict[str, dict[str, float | int | bool]]) -> None:
        """Set start values, enter initialization, exchange once, exit initialization."""
        for name, s in self.slaves.items():
            s.fmu.setupExperiment(startTime=self.t0, stopTime=self.tf)
            s.set_start_values(start_values.get(name, {}))
        for s in self.slaves.values():
            s.fmu.enterInitializationMode()
        self._exchange()
        for s in self.slaves.values():
            s.fmu.exitInitializationMode()

    def run(self, record: dict[str, list[str]], recorder: Recorder,
            start_values: dict[str, dict[str, float | int | bool]] | None = None) -> RunResult:
        """Initialize, step to stop_time and record; stop at the first non-OK status."""
        plan = [(self.slaves[n].fmu, [self.slaves[n].vr(v) for v in names])
                for n, names in record.items()]
        fmus = [s.fmu for s in self.slaves.values()]
        result = RunResult(recorder, "ok", order=self.order)
        wall = _time.perf_counter()
        k = 0
        t = self.t0
        phase = "initialization"
        try:
            self.initialize(start_values or {})
            phase = "stepping"
            for k in range(self.n_steps + 1):
                t = self.t0 + k * self.h
                self._exchange()
                row: list[float] = []
                for fmu, vrs in plan:
                    row.extend(fmu.getReal(vrs))
                recorder.record(t, row)
                if k == self.n_steps:
                    break
                for fmu in fmus:
                    fmu.doStep(t, self.h)
            result.steps = k
        except FMICallException as exc:
            logs = "\n".join(m for m in (s.messages() for s in self.slaves.values()) if m)
            result.status = "failed"
            result.message = f"{phase} failed at t = {t:.6g} s: {exc}" + (f"\n{logs}" if logs else "")
            result.steps = k
        finally:
            recorder.close()
            result.wall_time = _time.perf_counter() - wall
        return result

    def close(self) -> None:
        """Close every slave."""
        for s in self.slaves.values():
            s.close()
