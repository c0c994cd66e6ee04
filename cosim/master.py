"""Stepping of FMI 2.0 co-simulation slaves with fmpy: instantiate, initialize, step (FMI 3.0
slaves: cosim.fmi3, mixed with FMI 2.0 ones as the FMUs are).

Time is t_k = t0 + k*h, computed, never accumulated. At each communication point the
connections are evaluated in the order their declared dependencies allow
(Gauss-Seidel: outputs without feedthrough first, then outputs that depend on inputs
set at that same point), then every slave steps to t_k + h. The Jacobi option reads all
outputs before setting any input, as a master that steps all FMUs at once does; it adds
one step of delay through a direct-feedthrough FMU.
"""

from __future__ import annotations

import ctypes
import itertools
import math
import shutil
import tempfile
import threading
import time as _time
import weakref
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field

import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (
    FMU2Model,
    FMU2Slave,
    fmi2Boolean,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
    fmi2Discard,
    fmi2Integer,
    fmi2Real,
    fmi2True,
    fmi2ValueReference,
    fmi2Warning,
)

from .connections import Connection, evaluation_order
from .interrupt import INTERRUPTED
from .model_exchange import ModelExchangeStepper
from .recording import Recorder

_STATUS = ["OK", "WARNING", "DISCARD", "ERROR", "FATAL", "PENDING"]
PROGRESS_STEPS = 2000  # communication steps between two looks at the clock
PROGRESS_EVERY = 5.0  # s of wall time between two progress reports


# --- the call plan: which FMI calls a communication point makes, by type ---------------

KINDS = ("Real", "Integer", "Boolean")  # the FMI 2.0 get/set families the master uses
_KIND_OF_TYPE = {"Real": "Real", "Integer": "Integer", "Enumeration": "Integer",
                 "Boolean": "Boolean"}


class VariableTypeError(TypeError):
    """A variable of a type the master cannot read, or a connection between two types."""


@dataclass(frozen=True)
class VarInfo:
    """What the call plan needs to know of one FMI variable."""

    name: str
    vr: int
    type: str  # the modelDescription's type: Real, Integer, Enumeration, Boolean, String
    causality: str
    variability: str | None


@dataclass(frozen=True)
class Get:
    """fmi2Get<kind>(slave, vrs) into the kind's staging array from `offset` on."""

    slave: str
    kind: str
    vrs: tuple[int, ...]
    offset: int


@dataclass(frozen=True)
class Set:
    """fmi2Set<kind>(slave, vrs) from the kind's staging array from `offset` on (the
    first entries of the source's get)."""

    slave: str
    kind: str
    vrs: tuple[int, ...]
    offset: int


@dataclass(frozen=True)
class Source:
    """Where a recorded value is after the exchange: kind's staging array, index."""

    kind: str
    index: int


@dataclass(frozen=True)
class CallPlan:
    """The FMI calls of one communication point and where the recorded values land.

    `exchange` runs at every point, `recording` (the gets of values no connection
    needs) only at the points that are recorded. Staging arrays are one per kind, of
    `sizes[kind]` entries; entry 0 of the Real one is left to the recorder (time).
    """

    exchange: tuple[Get | Set, ...]
    recording: tuple[Get, ...]
    sources: tuple[Source, ...]
    sizes: tuple[tuple[str, int], ...]


def kind_of(slave: str, var: VarInfo) -> str:
    """The get/set family of a variable; VariableTypeError naming it if there is none."""
    kind = _KIND_OF_TYPE.get(var.type)
    if kind is None:
        raise VariableTypeError(
            f"{slave}.{var.name}: type {var.type} is not supported "
            f"(Real, Integer, Enumeration, Boolean)")
    return kind


def plan_calls(
    variables: Mapping[str, Mapping[str, VarInfo]],
    feedthrough: Mapping[str, Mapping[str, set[str]]],
    connections: Sequence[Connection],
    record: Mapping[str, Sequence[str]],
    scheme: str = "gauss-seidel",
) -> CallPlan:
    """The calls of one communication point, made from the variables' descriptions only.

    `connections` are in evaluation order. Consecutive connections between the same two
    slaves and of the same kind are one get on the source and one set on the destination,
    from the same staging entries. Gauss-Seidel sets each group right after its get;
    Jacobi makes every get before any set. A recorded variable is taken

    - for a connected input, from the value the exchange sets;
    - else from the last get of its kind on its slave, when no input set after that get
      can change it (a parameter, an input, a constant, fixed or tunable variable, or an
      output whose declared dependencies exclude those inputs);
    - else from one more get of its kind on its slave after the exchange, made only at
      recorded points.

    Raises KeyError for an unknown variable and VariableTypeError for an unsupported type
    or a connection between different types, naming the variables.
    """
    if scheme not in ("gauss-seidel", "jacobi"):
        raise ValueError(f"scheme = {scheme!r} must be 'gauss-seidel' or 'jacobi'")

    def info(slave: str, name: str) -> VarInfo:
        try:
            return variables[slave][name]
        except KeyError:
            raise KeyError(f"{slave}: no variable named '{name}'") from None

    gets: list[tuple[str, str, list[int]]] = []  # (slave, kind, vrs)
    sets: list[tuple[str, str, list[int], int]] = []  # (slave, kind, vrs, source get)
    last_key = None
    for c in connections:
        src, dst = info(c.src, c.src_var), info(c.dst, c.dst_var)
        kind = kind_of(c.src, src)
        if kind_of(c.dst, dst) != kind or src.type != dst.type:
            raise VariableTypeError(
                f"connection {c.src}.{c.src_var} -> {c.dst}.{c.dst_var}: {c.src}.{c.src_var} "
                f"is {src.type}, {c.dst}.{c.dst_var} is {dst.type}")
        key = (c.src, c.dst, kind)
        if key == last_key:
            gets[-1][2].append(src.vr)
            sets[-1][2].append(dst.vr)
        else:
            gets.append((c.src, kind, [src.vr]))
            sets.append((c.dst, kind, [dst.vr], len(gets) - 1))
        last_key = key
    if scheme == "gauss-seidel":
        order = [op for g in range(len(gets)) for op in (("get", g), ("set", g))]
    else:
        order = [("get", g) for g in range(len(gets))] + [("set", g) for g in range(len(sets))]
    n_exchange_gets = len(gets)

    where: list[tuple[int, int]] = []  # per recorded value: (get, position in it)
    for slave, names in record.items():
        feed = feedthrough.get(slave, {})
        by_vr = {(_KIND_OF_TYPE.get(v.type), v.vr): v for v in variables.get(slave, {}).values()}
        set_here = {(sets[g][1], vr): (sets[g][3], pos) for kind, g in order
                    if kind == "set" and sets[g][0] == slave for pos, vr in enumerate(sets[g][2])}
        late: dict[str, list[tuple[int, int]]] = {}  # kind -> [(index in where, vr)]
        for var_name in names:
            var = info(slave, var_name)
            kind = kind_of(slave, var)
            mine = [n for n, (op, g) in enumerate(order)
                    if op == "get" and gets[g][0] == slave and gets[g][1] == kind]
            last = mine[-1] if mine else None
            later = {by_vr[(sets[g][1], vr)].name for n, (op, g) in enumerate(order)
                     if op == "set" and sets[g][0] == slave and (last is None or n > last)
                     for vr in sets[g][2] if (sets[g][1], vr) in by_vr}
            deps = feed.get(var_name)
            if (kind, var.vr) in set_here:  # a connected input: the value the exchange sets
                where.append(set_here[(kind, var.vr)])
            elif last is not None and (
                    var.causality in ("parameter", "calculatedParameter", "input")
                    or var.variability in ("constant", "fixed", "tunable")
                    or (deps is not None and not deps & later)
                    or not later):
                buf = gets[order[last][1]][2]
                if var.vr not in buf:
                    buf.append(var.vr)
                where.append((order[last][1], buf.index(var.vr)))
            else:
                late.setdefault(kind, []).append((len(where), var.vr))
                where.append((-1, -1))
        for kind, entries in late.items():
            vrs: list[int] = []
            for n, vr in entries:
                if vr not in vrs:
                    vrs.append(vr)
                where[n] = (len(gets), vrs.index(vr))
            gets.append((slave, kind, vrs))

    offsets: list[int] = []
    sizes = {kind: (1 if kind == "Real" else 0) for kind in KINDS}  # Real entry 0: time
    for _, kind, vrs in gets:
        offsets.append(sizes[kind])
        sizes[kind] += len(vrs)
    made_gets = [Get(s, kind, tuple(vrs), offsets[g]) for g, (s, kind, vrs) in enumerate(gets)]
    exchange = tuple(made_gets[g] if op == "get"
                     else Set(sets[g][0], sets[g][1], tuple(sets[g][2]), offsets[sets[g][3]])
                     for op, g in order)
    sources = tuple(Source(gets[g][1], offsets[g] + pos) for g, pos in where)
    return CallPlan(exchange, tuple(made_gets[n_exchange_gets:]), sources,
                    tuple(sizes.items()))


@dataclass
class LogEntry:
    """One message an FMU sent to the logger callback."""

    instance: str
    status: str
    category: str
    message: str


def release_embedded_python(dll: ctypes.CDLL) -> None:
    """Free the embedded-Python state of a pythonfmu or pythonfmu3 FMU's library now that
    its last instance is freed (each Slave loads its own copy of the library), before the
    library is unloaded.

    pythonfmu 0.7.0 and pythonfmu3 0.3.4 free that state in a library destructor, which
    runs at process exit after the static it lives in has been destroyed: valgrind shows
    the read of freed memory in every process that loaded one, and now and then the
    process aborts ("corrupted double-linked list") after a run that went well. Their
    exported `finalizePythonInterpreter` frees it while the process is whole, so that the
    destructor finds nothing left to free. A library without that function (a native FMU,
    another tool's) is left as it is."""
    finalize = getattr(dll, "finalizePythonInterpreter", None)
    if finalize is None:
        return
    finalize.argtypes = []
    finalize.restype = None
    finalize()


def interface_of(md, prefer: str, filename: str = "") -> str:
    """'cs' or 'me': the interface a Slave uses for an FMU with modelDescription md."""
    if prefer not in ("cs", "me"):
        raise ValueError(f"interface = {prefer!r} must be 'cs' or 'me'")
    offered = [k for k, spec in (("cs", md.coSimulation), ("me", md.modelExchange)) if spec]
    if not offered:
        raise ValueError(f"{filename}: the FMU offers neither co-simulation nor Model Exchange")
    return prefer if prefer in offered else offered[0]


class Slave:
    """One FMU instance driven through fmpy, with value references looked up by name."""

    fmi = "2.0"
    # fmpy's class for each interface, and the modelDescription attribute that holds the
    # token fmi*Instantiate checks
    _FMU_CLASSES = {"cs": FMU2Slave, "me": FMU2Model}
    _TOKEN = "guid"

    def __init__(self, filename: str, instance_name: str, echo: Callable[[str], None] | None = print,
                 prefer: str = "cs"):
        """prefer: the interface to use when the FMU offers both, "cs" (co-simulation, its
        own integrator) or "me" (Model Exchange, integrated by the master)."""
        self.filename = str(filename)
        self.name = instance_name
        self.md = read_model_description(self.filename)
        self.interface = interface_of(self.md, prefer, self.filename)
        self.vars = {v.name: v for v in self.md.modelVariables}
        self.log: list[LogEntry] = []
        self._echo = echo
        self._dir = extract(self.filename, tempfile.mkdtemp(prefix=f"cosim_{instance_name}_"))
        try:
            spec = self.md.coSimulation if self.interface == "cs" else self.md.modelExchange
            self.fmu = self._FMU_CLASSES[self.interface](
                guid=getattr(self.md, self._TOKEN),
                unzipDirectory=self._dir,
                modelIdentifier=spec.modelIdentifier,
                instanceName=instance_name,
            )
            self._instantiate()
            self._me = (ModelExchangeStepper(self.fmu, self.md, instance_name)
                        if self.interface == "me" else None)
        except BaseException:
            shutil.rmtree(self._dir, ignore_errors=True)
            raise
        self._alive = True
        self.initialized = False  # fmi2ExitInitializationMode returned OK
        self.failed = False  # a call returned fmi2Error or fmi2Fatal: no fmi2Terminate

    def _instantiate(self) -> None:
        """fmi2Instantiate with logging on, the log kept by _logger: the instance's
        componentEnvironment names this slave to the process's one FMI 2.0 logger."""
        self._callbacks = fmi2CallbackFunctions()
        self._callbacks.logger = FMI2_LOGGER
        self._log_key = self._callbacks.componentEnvironment = register_log_target(self)
        from fmpy.fmi2 import calloc, free

        self._callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        self._callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        try:
            from ctypes import byref

            from fmpy.logging import addLoggerProxy

            addLoggerProxy(byref(self._callbacks))
        except (ImportError, OSError, AttributeError):
            pass
        self.fmu.instantiate(callbacks=self._callbacks, loggingOn=True)

    def _logger(self, component, instance, status, category, message) -> None:
        self._record_log(instance.decode("utf-8", "replace") if instance else self.name,
                         status, category, message)

    def _record_log(self, instance: str, status: int, category: bytes | None,
                    message: bytes | None) -> None:
        """Keep one message of the FMU (and echo it when it is not OK)."""
        entry = LogEntry(
            instance,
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

    def variable(self, name: str) -> VarInfo:
        """Name, value reference, type, causality and variability of one variable."""
        v = self.vars.get(name)
        if v is None:
            raise KeyError(f"{self.filename}: no variable named '{name}'")
        return VarInfo(v.name, v.valueReference, v.type, v.causality, v.variability)

    def reader(self, kind: str, vrs: list[int] | tuple[int, ...], values: ctypes.Array
               ) -> Callable[[], None]:
        """A call that fills `values` with fmi2Get<kind> of vrs (kind Real, Integer or
        Boolean)."""
        name = f"fmi2Get{kind}"
        f = self._function(name)
        c = self.fmu.component
        n = len(vrs)
        refs = (fmi2ValueReference * n)(*vrs)

        def read() -> None:
            status = f(c, refs, n, values)
            if status > fmi2Warning:
                self.failed = status > fmi2Discard
                raise FMICallException(function=name, status=status)

        return read

    def real_reader(self, vrs: list[int]) -> tuple[Callable[[], None], ctypes.Array]:
        """A call that fills the returned buffer with fmi2GetReal of vrs."""
        values = (fmi2Real * len(vrs))()
        return self.reader("Real", vrs, values), values

    def writer(self, kind: str, vrs: list[int] | tuple[int, ...], values: ctypes.Array
               ) -> Callable[[], None]:
        """A call that does fmi2Set<kind> of vrs from the first len(vrs) entries of values."""
        name = f"fmi2Set{kind}"
        f = self._function(name)
        c = self.fmu.component
        n = len(vrs)
        refs = (fmi2ValueReference * n)(*vrs)

        def write() -> None:
            status = f(c, refs, n, values)
            if status > fmi2Warning:
                self.failed = status > fmi2Discard
                raise FMICallException(function=name, status=status)

        return write

    def after_initialization(self, t0: float) -> None:
        """What follows fmi2ExitInitializationMode: for Model Exchange, the event iteration,
        continuous-time mode and the master's integrator."""
        if self._me is not None:
            with self.calling():
                self._me.enter_continuous_time(t0)

    def stepper(self) -> Callable[[float, float], None]:
        """A call that does fmi2DoStep(t, h) with noSetFMUStatePriorToCurrentPoint true (a
        Model Exchange FMU: the master integrates it from t to t + h, its inputs held)."""
        if self._me is not None:
            return self._me.stepper()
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

    def setup_experiment(self, start_time: float, stop_time: float | None) -> None:
        """fmi2SetupExperiment (cosim.fmi3.Slave3 hands the times to fmi3EnterInitializationMode)."""
        self.fmu.setupExperiment(startTime=start_time, stopTime=stop_time)

    def enter_initialization_mode(self) -> None:
        """fmi2EnterInitializationMode."""
        self.fmu.enterInitializationMode()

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
        claim_fmi2_logger()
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
            # fmpy's freeInstance, with the embedded Python released between the instance
            # and the library
            free = getattr(self.fmu, f"fmi{self.fmi[0]}FreeInstance")
            try:
                free(self.fmu.component)
            except (FMICallException, OSError):
                pass
            forget_log_target(getattr(self, "_log_key", 0))
            release_embedded_python(self.fmu.dll)
            self.fmu.freeLibrary()
            shutil.rmtree(self._dir, ignore_errors=True)


@contextmanager
def loaded(fmus: dict[str, str], echo: Callable[[str], None] | None = print, prefer: str = "cs"
           ) -> Iterator[dict[str, Slave]]:
    """Slaves for {instance name: FMU path}, freed on every path out, errors included;
    prefer: the interface of an FMU that offers both ("cs" or "me")."""
    with SlaveCache().loaded(fmus, echo, prefer) as slaves:  # a cache that keeps nothing
        yield slaves


# FMI 2.0 messages carry printf arguments, which ctypes cannot pass to Python: fmpy's
# logger proxy (fmpy.logging.addLoggerProxy) formats them in C, but it keeps one logger for
# the whole process, the last one given to it. So every FMI 2.0 slave gives the same one,
# _route_fmi2_log, and its instance's componentEnvironment, a number of its own, says
# whose message it is: a message lands in its own slave's log, and none reaches a slave
# that is gone (whose callback would no longer exist). Another user of the proxy in the
# process (fmpy.simulate_fmu with a logger, say) takes it over; each run of the master and
# each reset of a kept slave takes it back (claim_fmi2_logger).
_LOG_TARGETS: dict[int, weakref.ref] = {}
_LOG_TARGET_IDS = itertools.count(1)
_LOG_TARGETS_LOCK = threading.Lock()


def _route_fmi2_log(env, instance, status, category, message) -> None:
    with _LOG_TARGETS_LOCK:
        ref = _LOG_TARGETS.get(env or 0)
    slave = ref() if ref is not None else None
    if slave is not None:
        slave._logger(env, instance, status, category, message)


FMI2_LOGGER = fmi2CallbackLoggerTYPE(_route_fmi2_log)  # the one callback, for the process


def claim_fmi2_logger() -> None:
    """Point fmpy's logger proxy at the master's router again."""
    try:
        from fmpy.logging import addLoggerProxy
    except (ImportError, OSError, AttributeError):
        return
    spare = fmi2CallbackFunctions()  # the proxy takes its logger and writes itself there
    spare.logger = FMI2_LOGGER
    addLoggerProxy(ctypes.byref(spare))


def register_log_target(target: Slave) -> int:
    """A componentEnvironment for target (a Slave, or anything with its _logger method):
    the messages of an instance made with it go to target._logger while target lives."""
    with _LOG_TARGETS_LOCK:
        key = next(_LOG_TARGET_IDS)
        _LOG_TARGETS[key] = weakref.ref(target, lambda _ref, key=key: forget_log_target(key))
    return key


def forget_log_target(key: int) -> None:
    """Drop the messages of componentEnvironment key from now on (its instance is freed)."""
    with _LOG_TARGETS_LOCK:
        _LOG_TARGETS.pop(key, None)


class SlaveCache:
    """Slaves kept loaded between runs of the same FMUs: the next run of those FMUs resets
    them (fmi2Reset) instead of unzipping and instantiating again. Only slaves whose run
    ended well are kept; the rest are freed as `loaded` frees them. One cache serves one
    thread (runs in other threads need caches of their own)."""

    def __init__(self) -> None:
        self._kept: dict[tuple, dict[str, Slave]] = {}

    @staticmethod
    def _key(fmus: dict[str, str], prefer: str = "cs") -> tuple:
        return (*sorted((name, str(path)) for name, path in fmus.items()), prefer)

    @contextmanager
    def loaded(self, fmus: dict[str, str], echo: Callable[[str], None] | None = print,
               prefer: str = "cs") -> Iterator[dict[str, Slave]]:
        """Like `loaded`, from the kept slaves when there are some; `keep` inside the
        block holds them for the next run instead of freeing them."""
        key = self._key(fmus, prefer)
        slaves = self._kept.pop(key, None)
        try:
            if slaves is None:
                slaves = {}
                from .fmi3 import open_slave  # FMI 2.0 or 3.0, from the modelDescription

                for name, path in fmus.items():
                    slaves[name] = open_slave(str(path), name, echo, prefer)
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

    def keep(self, slaves: dict[str, Slave], prefer: str = "cs") -> None:
        """Hold these slaves (after a run that ended well) for the next run."""
        key = self._key({name: s.filename for name, s in slaves.items()}, prefer)
        self._kept[key] = dict(slaves)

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
        self._vars = {name: {v: s.variable(v) for v in s.vars} for name, s in slaves.items()}
        self._feed = {name: s.feedthrough() for name, s in slaves.items()}
        self.order = evaluation_order(connections, self._feed) if scheme == "gauss-seidel" \
            else list(connections)
        self._exchange = self._calls(self.plan({}))[0]  # also checks the connections' types

    def plan(self, record: Mapping[str, Sequence[str]]) -> CallPlan:
        """The call plan of a communication point recording `record` (see plan_calls)."""
        return plan_calls(self._vars, self._feed, self.order, record, self.scheme)

    def _calls(self, plan: CallPlan
               ) -> tuple[Callable[[], None], Callable[[], None], dict[str, ctypes.Array]]:
        """The plan's calls on staging arrays made once: the exchange, the extra gets of
        a recorded point, and the staging arrays by kind."""
        ctype = {"Real": fmi2Real, "Integer": fmi2Integer, "Boolean": fmi2Boolean}
        staging = {kind: (ctype[kind] * n)() for kind, n in plan.sizes if n}

        def view(kind: str, offset: int, n: int) -> ctypes.Array:
            return (ctype[kind] * n).from_buffer(staging[kind], offset * ctypes.sizeof(ctype[kind]))

        def made(op: Get | Set) -> Callable[[], None]:
            slave = self.slaves[op.slave]
            buf = view(op.kind, op.offset, len(op.vrs))
            return (slave.reader if isinstance(op, Get) else slave.writer)(op.kind, op.vrs, buf)

        calls = [made(op) for op in plan.exchange]
        extra = [made(op) for op in plan.recording]

        def exchange() -> None:
            for call in calls:
                call()

        def read_recorded() -> None:
            for call in extra:
                call()

        return exchange, read_recorded, staging

    def initialize(self, start_values: dict[str, dict[str, float | int | bool]]) -> None:
        """Set start values, enter initialization, exchange once, exit initialization."""
        claim_fmi2_logger()
        for name, s in self.slaves.items():
            with s.calling():
                s.setup_experiment(self.t0, self.tf)
                s.set_start_values(start_values.get(name, {}))
        for s in self.slaves.values():
            with s.calling():
                s.enter_initialization_mode()
        self._exchange()
        for s in self.slaves.values():
            with s.calling():
                s.fmu.exitInitializationMode()
            s.initialized = True
            s.after_initialization(self.t0)

    def recorded_rows(self, output_interval: int = 1) -> int:
        """Rows a full run records: every output_interval-th point and the last one."""
        return self.n_steps // output_interval + 1 + (1 if self.n_steps % output_interval else 0)

    def run(self, record: Mapping[str, Sequence[str]] | Sequence[tuple[str, str]],
            recorder: Recorder,
            start_values: dict[str, dict[str, float | int | bool]] | None = None,
            output_interval: int = 1,
            progress: Callable[[float, float], None] | None = None) -> RunResult:
        """Initialize, step to stop_time and record every output_interval-th
        communication point (and the last); stop at the first non-OK status, or at the
        next point after an interrupt (cosim.interrupt: status "interrupted", rows kept).

        `record` is {slave: [variable, ...]} or [(slave, variable), ...], in the order of
        the recorder's columns. Names and types are checked before any FMI call.
        `progress(t, wall)` is called every PROGRESS_EVERY seconds of wall time."""
        if not (isinstance(output_interval, int) and output_interval >= 1):
            raise ValueError(f"output_interval = {output_interval!r} must be an integer >= 1")
        pairs = [(s, v) for s, vs in record.items() for v in vs] if isinstance(record, Mapping) \
            else [tuple(p) for p in record]
        grouped: dict[str, list[str]] = {}
        for s, v in pairs:
            if s not in self.slaves:
                raise KeyError(f"record: no slave named '{s}' (variable {v!r})")
            grouped.setdefault(s, []).append(v)
        plan = self.plan(grouped)
        position = {p: j for j, p in enumerate((s, v) for s, vs in grouped.items() for v in vs)}
        sources = [plan.sources[position[p]] for p in pairs]
        if len(sources) != len(recorder.columns) - 1:
            raise ValueError(f"{len(sources)} recorded variables for {len(recorder.columns) - 1} "
                             f"recorder columns {recorder.columns[1:]}")
        exchange, read_recorded, staging = self._calls(plan)
        steppers = [s.stepper() for s in self.slaves.values()]
        record_row = recorder.open(
            [src.kind for src in sources],
            {kind: np.ctypeslib.as_array(buf) for kind, buf in staging.items()},
            [src.index for src in sources], self.recorded_rows(output_interval))
        if plan.recording:
            def observe(t: float) -> None:
                read_recorded()
                record_row(t)
        else:
            observe = record_row
        result = RunResult(recorder, "ok", order=self.order)
        wall = _time.perf_counter()
        k = 0
        t = self.t0
        n = self.n_steps
        phase = "initialization"
        interrupted = INTERRUPTED.is_set
        next_look = PROGRESS_STEPS
        last_report = wall
        try:
            self.initialize(start_values or {})
            phase = "stepping"
            for k in range(n + 1):
                t = self.t0 + k * self.h
                exchange()
                if k % output_interval == 0 or k == n:
                    observe(t)
                if k == n:
                    break
                if interrupted():
                    result.status = "interrupted"
                    result.message = (f"interrupted at t = {t:.6g} s of {self.tf:.6g} s: the rows "
                                      "up to there are kept")
                    break
                if k == next_look:  # a look at the clock now and then, not every step
                    next_look += PROGRESS_STEPS
                    now = _time.perf_counter()
                    if progress is not None and now - last_report >= PROGRESS_EVERY:
                        last_report = now
                        progress(t, now - wall)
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
