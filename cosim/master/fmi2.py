"""FMI 2.0 slaves for the master, driven through fmpy (FMU2Slave, or FMU2Model for Model
Exchange, which the master integrates), and the process's one FMI 2.0 logger callback.
"""

from __future__ import annotations

import ctypes
import itertools
import shutil
import tempfile
import threading
import weakref
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import NoReturn

from fmpy import extract
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (
    FMU2Model,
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

from .errors import UnknownName, UserError, did_you_mean
from .fmu_files import check_fmu, label
from .fmu_files import interface_of as _interface_of
from .model_exchange import ModelExchangeStepper
from .plan import VarInfo

_STATUS = ["OK", "WARNING", "DISCARD", "ERROR", "FATAL", "PENDING"]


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
    """'cs' or 'me': the interface a Slave uses for an FMU with modelDescription md
    (cosim.master.fmu_files.interface_of, which has the words)."""
    return _interface_of(md, prefer, filename)


class Slave:
    """One FMU instance driven through fmpy, with value references looked up by name."""

    fmi = "2.0"
    # fmpy's class for each interface, and the modelDescription attribute that holds the
    # token fmi*Instantiate checks
    _FMU_CLASSES = {"cs": FMU2Slave, "me": FMU2Model}
    _TOKEN = "guid"
    _REAL = fmi2Real  # the C type of a Real value
    # the fmpy setter of each variable type, and the Python type it takes
    _SETTERS = {"Real": ("setReal", float), "Integer": ("setInteger", int),
                "Enumeration": ("setInteger", int), "Boolean": ("setBoolean", bool)}

    def __init__(self, filename: str, instance_name: str, echo: Callable[[str], None] | None = print,
                 prefer: str = "cs"):
        """prefer: the interface to use when the FMU offers both, "cs" (co-simulation, its
        own integrator) or "me" (Model Exchange, integrated by the master)."""
        self.filename = str(filename)
        self.name = instance_name
        self.md, self.interface = check_fmu(self.filename, instance_name, prefer)
        self.vars = {v.name: v for v in self.md.modelVariables}
        self.log: list[LogEntry] = []
        self._echo = echo
        self._dir = extract(self.filename, tempfile.mkdtemp(prefix=f"cosim_{instance_name}_"))
        try:
            self._load(instance_name)
            self._me = (ModelExchangeStepper(self.fmu, self.md, instance_name)
                        if self.interface == "me" else None)
        except BaseException:
            shutil.rmtree(self._dir, ignore_errors=True)
            raise
        self._alive = True
        self.initialized = False  # fmi2ExitInitializationMode returned OK
        self.failed = False  # a call returned fmi2Error or fmi2Fatal: no fmi2Terminate
        # what the master derives from this loaded FMU's modelDescription (alone, or with
        # the other slaves of a run, which the key then holds): kept until close
        self.memo: dict[object, object] = {}

    def _load(self, instance_name: str) -> None:
        """Load the FMU's binary and instantiate it; UserError naming the file when the
        library cannot be loaded or the FMU refuses to make an instance."""
        spec = self.md.coSimulation if self.interface == "cs" else self.md.modelExchange
        what = label(self.filename, instance_name)
        try:
            self.fmu = self._FMU_CLASSES[self.interface](
                guid=getattr(self.md, self._TOKEN),
                unzipDirectory=self._dir,
                modelIdentifier=spec.modelIdentifier,
                instanceName=instance_name,
            )
        except Exception as exc:  # noqa: BLE001 - fmpy reports a failed load as plain Exception
            raise UserError(f"{what}: its binary cannot be loaded: {exc}") from None
        try:
            self._instantiate()
        except Exception:  # noqa: BLE001 - fmpy reports a refused instantiation as plain Exception
            said = self.messages(0) or "no message from the FMU"
            forget_log_target(getattr(self, "_log_key", 0))
            raise UserError(f"{what} refused to make an instance (fmi{self.fmi[0]}Instantiate "
                            f"returned no instance): {said}") from None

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
        return self.variable(name).vr

    def unknown(self, name: str, why: str = "") -> UnknownName:
        """The error for a variable the FMU lacks: file, name, the closest names."""
        return UnknownName(f"{label(self.filename, self.name)} has no variable named "
                           f"'{name}'{why}{did_you_mean(name, self.vars)}")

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
    # wrapper on every call (what that costs: docs/cosimulation.md, Bench); the loop calls
    # the same C functions, with the argument types fmpy declared, on arrays made once, and
    # checks the status as fmpy does (above fmi2Warning raises FMICallException).

    def _function(self, name: str):
        f = getattr(self.fmu.dll, name)
        if f.argtypes is None:  # fmpy declares them when it loads the library
            raise RuntimeError(f"{self.filename}: {name} has no declared argument types")
        return f

    def variable(self, name: str) -> VarInfo:
        """Name, value reference, type, causality and variability of one variable."""
        v = self.vars.get(name)
        if v is None:
            raise self.unknown(name)
        return VarInfo(v.name, v.valueReference, v.type, v.causality, v.variability)

    def reader(self, kind: str, vrs: list[int] | tuple[int, ...], values: ctypes.Array
               ) -> Callable[[], None]:
        """A call that fills `values` with fmi2Get<kind> of vrs (kind Real, Integer or
        Boolean)."""
        return self._transfer("Get", kind, vrs, values)

    def real_reader(self, vrs: list[int]) -> tuple[Callable[[], None], ctypes.Array]:
        """A call that fills the returned buffer with fmi2GetReal of vrs."""
        values = (self._REAL * len(vrs))()
        return self.reader("Real", vrs, values), values

    def writer(self, kind: str, vrs: list[int] | tuple[int, ...], values: ctypes.Array
               ) -> Callable[[], None]:
        """A call that does fmi2Set<kind> of vrs from the first len(vrs) entries of values."""
        return self._transfer("Set", kind, vrs, values)

    def _transfer(self, direction: str, kind: str, vrs: list[int] | tuple[int, ...],
                  values: ctypes.Array) -> Callable[[], None]:
        """fmi2<direction><kind> of vrs on the first len(vrs) entries of values, as one call."""
        name = f"fmi2{direction}{kind}"
        f = self._function(name)
        c = self.fmu.component
        n = len(vrs)
        refs = (fmi2ValueReference * n)(*vrs)

        def transfer() -> None:
            status = f(c, refs, n, values)
            if status > fmi2Warning:
                self._fail(name, status)

        return transfer

    def _fail(self, name: str, status: int) -> NoReturn:
        """A call returned more than a warning: the slave is failed on an error or a fatal
        (no fmi2Terminate then); FMICallException as fmpy raises it."""
        self.failed = status > fmi2Discard
        raise FMICallException(function=name, status=status)

    def fail(self, name: str, status: int) -> NoReturn:
        """What the stepping loop's call `name` does when it returns `status` above a warning
        (also when cosim.master.compiled's C loop made the call)."""
        self._fail(name, status)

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
                self._fail("fmi2DoStep", status)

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
        """fmi2SetupExperiment (cosim.master.fmi3.Slave3 hands the times to fmi3EnterInitializationMode)."""
        self.fmu.setupExperiment(startTime=start_time, stopTime=stop_time)

    def enter_initialization_mode(self) -> None:
        """fmi2EnterInitializationMode."""
        self.fmu.enterInitializationMode()

    def set_start_values(self, values: dict[str, float | int | bool]) -> None:
        """Set parameters or inputs by name, each with the setter of its type."""
        for name, value in values.items():
            v = self.vars.get(name)
            if v is None:
                raise self.unknown(name, f" to set to {value!r}")
            setter = self._SETTERS.get(v.type)
            if setter is None:
                raise UserError(f"{label(self.filename, self.name)}: {name} is of type {v.type}, "
                                f"which the master cannot set (to {value!r})")
            method, convert = setter
            getattr(self.fmu, method)([v.valueReference], [convert(value)])

    # --- FMU state: get, serialize, deserialize, set (the master's checkpoints) ------------
    # fmpy's names of each version's calls: get, set, free, serialize, deserialize
    _STATE_CALLS = ("getFMUstate", "setFMUstate", "freeFMUstate", "serializeFMUstate",
                    "deSerializeFMUstate")
    _STATE_WORDS = ("canGetAndSetFMUstate", "canSerializeFMUstate")

    def missing_state_capability(self) -> str | None:
        """None when the master can serialize this slave's state (a co-simulation FMU whose
        modelDescription declares both capabilities), else the words of what is missing."""
        if self.interface != "cs":
            return ("it runs as Model Exchange, whose integrator the master keeps outside "
                    "the FMU's state")
        spec = self.md.coSimulation
        missing = [word for word, have in zip(self._STATE_WORDS, (
            spec.canGetAndSetFMUstate, spec.canSerializeFMUstate)) if not have]
        if missing:
            return f"its modelDescription does not declare {' and '.join(missing)}"
        return None

    def serialized_state(self) -> bytes:
        """The instance's FMU state, serialized (get, serialize, free)."""
        get, _, free, serialize, _ = (getattr(self.fmu, n) for n in self._STATE_CALLS)
        with self.calling():
            state = get()
            try:
                return serialize(state)
            finally:
                free(state)

    def restore_state(self, data: bytes) -> None:
        """Set the instance to a serialized FMU state (deserialize, set, free)."""
        _, put, free, _, deserialize = (getattr(self.fmu, n) for n in self._STATE_CALLS)
        with self.calling():
            state = deserialize(data)
            try:
                put(state)
            finally:
                free(state)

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
            self.memo.clear()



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


