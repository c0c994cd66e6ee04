"""Stepping of FMI 2.0 co-simulation slaves with fmpy: instantiate, initialize, step.

Time is t_k = t0 + k*h, computed, never accumulated. At each communication point the
connections are evaluated in the order their declared dependencies allow
(Gauss-Seidel: outputs without feedthrough first, then outputs that depend on inputs
set at that same point), then every slave steps to t_k + h. The Jacobi option reads all
outputs before setting any input, as a master that steps all FMUs at once does; it adds
one step of delay through a direct-feedthrough FMU.
"""

from __future__ import annotations

import ctypes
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
    fmi2Discard,
    fmi2Real,
    fmi2True,
    fmi2ValueReference,
    fmi2Warning,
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
        self.initialized = False  # fmi2ExitInitializationMode returned OK
        self.failed = False  # a call returned fmi2Error or fmi2Fatal: no fmi2Terminate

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

    # --- preallocated calls for the stepping loop --------------------------------------
    # fmpy's FMU2Slave.getReal/setReal build ctypes arrays and go through a logging
    # wrapper on every call (3-5 us each here); the loop calls the same C functions, with
    # the argument types fmpy declared, on arrays made once, and checks the status as
    # fmpy does (above fmi2Warning raises FMICallException).

    def _function(self, name: str):
        f = getattr(self.fmu.dll, name)
        if f.argtypes is None:  # fmpy declares them when it loads the library
            raise RuntimeError(f"{self.filename}: {name} has no declared argument types")
        return f

    def real_reader(self, vrs: list[int]) -> tuple[Callable[[], None], ctypes.Array]:
        """A call that fills the returned buffer with fmi2GetReal of vrs."""
        f = self._function("fmi2GetReal")
        c = self.fmu.component
        n = len(vrs)
        refs = (fmi2ValueReference * n)(*vrs)
        values = (fmi2Real * n)()

        def read() -> None:
            status = f(c, refs, n, values)
            if status > fmi2Warning:
                self.failed = status > fmi2Discard
                raise FMICallException(function="fmi2GetReal", status=status)

        return read, values

    def real_writer(self, vrs: list[int], values: ctypes.Array) -> Callable[[], None]:
        """A call that does fmi2SetReal of vrs from the first len(vrs) entries of values."""
        f = self._function("fmi2SetReal")
        c = self.fmu.component
        n = len(vrs)
        refs = (fmi2ValueReference * n)(*vrs)

        def write() -> None:
            status = f(c, refs, n, values)
            if status > fmi2Warning:
                self.failed = status > fmi2Discard
                raise FMICallException(function="fmi2SetReal", status=status)

        return write

    def stepper(self) -> Callable[[float, float], None]:
        """A call that does fmi2DoStep(t, h) with noSetFMUStatePriorToCurrentPoint true."""
        f = self._function("fmi2DoStep")
        c = self.fmu.component

        def step(t: float, h: float) -> None:
            status = f(c, t, h, fmi2True)
            if status > fmi2Warning:
                self.failed = status > fmi2Discard
                raise FMICallException(function="fmi2DoStep", status=status)

        return step

    @contextmanager
    def calling(self) -> Iterator[None]:
        """Mark the slave failed when a call inside returns fmi2Error or fmi2Fatal."""
        try:
            yield
        except FMICallException as exc:
            self.failed = exc.status is None or exc.status > fmi2Discard
            raise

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

    def reset(self, echo: Callable[[str], None] | None = print) -> None:
        """fmi2Reset: back to the state after instantiation, with an empty log."""
        self.fmu.reset()
        self.initialized = self.failed = False
        self.log.clear()
        self._echo = echo

    def close(self) -> None:
        """Terminate (where FMI allows it: after initialization, before any error) and free
        the instance, unload the library, remove the extraction."""
        if self._alive:
            self._alive = False
            if self.initialized and not self.failed:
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
    with SlaveCache().loaded(fmus, echo) as slaves:  # a cache that keeps nothing
        yield slaves


class SlaveCache:
    """Slaves kept loaded between runs of the same FMUs: the next run of those FMUs resets
    them (fmi2Reset) instead of unzipping and instantiating again. Only slaves whose run
    ended well are kept; the rest are freed as `loaded` frees them. One cache serves one
    thread (runs in other threads need caches of their own)."""

    def __init__(self) -> None:
        self._kept: dict[tuple, dict[str, Slave]] = {}

    @staticmethod
    def _key(fmus: dict[str, str]) -> tuple:
        return tuple(sorted((name, str(path)) for name, path in fmus.items()))

    @contextmanager
    def loaded(self, fmus: dict[str, str], echo: Callable[[str], None] | None = print
               ) -> Iterator[dict[str, Slave]]:
        """Like `loaded`, from the kept slaves when there are some; `keep` inside the
        block holds them for the next run instead of freeing them."""
        key = self._key(fmus)
        slaves = self._kept.pop(key, None)
        try:
            if slaves is None:
                slaves = {}
                for name, path in fmus.items():
                    slaves[name] = Slave(str(path), name, echo)
            else:
                for s in slaves.values():
                    s.reset(echo)
            yield slaves
        except BaseException:
            self._kept.pop(key, None)
            raise
        finally:
            kept = self._kept.get(key, {})
            for name, s in slaves.items():
                if kept.get(name) is not s:
                    s.close()

    def keep(self, slaves: dict[str, Slave]) -> None:
        """Hold these slaves (after a run that ended well) for the next run."""
        self._kept[self._key({name: s.filename for name, s in slaves.items()})] = dict(slaves)

    def close(self) -> None:
        """Free every kept slave."""
        for slaves in self._kept.values():
            for s in slaves.values():
                s.close()
        self._kept.clear()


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
        self._feed = {name: s.feedthrough() for name, s in slaves.items()}
        self.order = evaluation_order(connections, self._feed) if scheme == "gauss-seidel" \
            else list(connections)
        # Consecutive connections between the same two slaves go in one get and one set.
        self._groups: list[tuple[str, list[int], str, list[int]]] = []
        last = None
        for c in self.order:
            if last is not None and (last.src, last.dst) == (c.src, c.dst):
                self._groups[-1][1].append(slaves[c.src].vr(c.src_var))
                self._groups[-1][3].append(slaves[c.dst].vr(c.dst_var))
            else:
                self._groups.append((c.src, [slaves[c.src].vr(c.src_var)],
                                     c.dst, [slaves[c.dst].vr(c.dst_var)]))
            last = c
        self._exchange = self._calls({})[0]

    def _calls(self, record: dict[str, list[str]]
               ) -> tuple[Callable[[], None], Callable[[], list[float]]]:
        """The exchange at one communication point as preallocated FMI calls, and a
        function that returns the recorded values the exchange leaves behind.

        Each group of connections is one fmi2GetReal on the source and one fmi2SetReal on
        the destination, from the same buffer. A recorded variable is read in the last get
        of its slave when no input set after that get can change it (an output whose
        declared dependencies exclude those inputs); a recorded input that the exchange
        sets is the value set; parameters and inputs nothing connects do not change with
        the inputs; anything else is read in one more get after the exchange.
        """
        gets = [(src, list(svrs)) for src, svrs, _, _ in self._groups]  # buffers start
        sets = [(dst, dvrs, g) for g, (_, _, dst, dvrs) in enumerate(self._groups)]  # with svrs
        if self.scheme == "gauss-seidel":
            order = [op for g in range(len(gets)) for op in (("get", g), ("set", g))]
        else:
            order = [("get", g) for g in range(len(gets))] + [("set", g) for g in range(len(sets))]
        where: list[tuple[int, int]] = []  # per recorded value: (get, position in its buffer)
        for name, names in record.items():
            slave = self.slaves[name]
            feed = self._feed[name]
            mine = [n for n, (kind, g) in enumerate(order) if kind == "get" and gets[g][0] == name]
            last = mine[-1] if mine else None
            set_here = {vr: (g, pos) for kind, g in order if kind == "set" and sets[g][0] == name
                        for pos, vr in enumerate(sets[g][1])}
            later = {v.name for n, (kind, g) in enumerate(order)
                     if kind == "set" and sets[g][0] == name and (last is None or n > last)
                     for v in slave.md.modelVariables if v.valueReference in sets[g][1]}
            late: list[tuple[int, int]] = []  # (index in where, value reference)
            for var_name in names:
                var = slave.vars[var_name]
                vr = var.valueReference
                deps = feed.get(var_name)
                if vr in set_here:  # a connected input: the value the exchange sets
                    where.append(set_here[vr])
                elif last is not None and (
                        var.causality in ("parameter", "calculatedParameter", "input")
                        or var.variability in ("constant", "fixed", "tunable")
                        or (deps is not None and not deps & later)
                        or not later):
                    buf = gets[order[last][1]][1]
                    if vr not in buf:
                        buf.append(vr)
                    where.append((order[last][1], buf.index(vr)))
                else:
                    late.append((len(where), vr))
                    where.append((-1, -1))
            if late:
                gets.append((name, [vr for _, vr in late]))
                order.append(("get", len(gets) - 1))
                for pos, (n, _) in enumerate(late):
                    where[n] = (len(gets) - 1, pos)
        readers = [self.slaves[s].real_reader(vrs) for s, vrs in gets]
        writers = [self.slaves[s].real_writer(vrs, readers[g][1]) for s, vrs, g in sets]
        calls = [readers[g][0] if kind == "get" else writers[g] for kind, g in order]
        buffers = [buf for _, buf in readers]

        def exchange() -> None:
            for call in calls:
                call()

        def row() -> list[float]:
            return [buffers[g][p] for g, p in where]

        return exchange, row

    def initialize(self, start_values: dict[str, dict[str, float | int | bool]]) -> None:
        """Set start values, enter initialization, exchange once, exit initialization."""
        for name, s in self.slaves.items():
            with s.calling():
                s.fmu.setupExperiment(startTime=self.t0, stopTime=self.tf)
                s.set_start_values(start_values.get(name, {}))
        for s in self.slaves.values():
            with s.calling():
                s.fmu.enterInitializationMode()
        self._exchange()
        for s in self.slaves.values():
            with s.calling():
                s.fmu.exitInitializationMode()
            s.initialized = True

    def run(self, record: dict[str, list[str]], recorder: Recorder,
            start_values: dict[str, dict[str, float | int | bool]] | None = None) -> RunResult:
        """Initialize, step to stop_time and record; stop at the first non-OK status."""
        exchange, row = self._calls(record)
        steppers = [s.stepper() for s in self.slaves.values()]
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
                exchange()
                recorder.record(t, row())
                if k == self.n_steps:
                    break
                for step in steppers:
                    step(t, self.h)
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
