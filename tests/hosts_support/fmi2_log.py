"""One FMI 2.0 instance's log when a test drives an FMU with fmpy directly.

FMI 2.0 messages carry printf arguments, which ctypes cannot pass to Python: fmpy's logger
proxy (fmpy.logging.addLoggerProxy) formats them in C, but it keeps one logger for the whole
process, the last one given to it. A logger per instance therefore sends every instance's
messages to the last instance made (and, once that one is gone, to a freed callback). So a
test instance uses the process's one FMI 2.0 logger, the project master's router
(cosim.master.fmi2.FMI2_LOGGER), with a componentEnvironment of its own that names its log:
master slaves and test instances in the same process share that one logger, and each
message lands in the log of the instance that sent it.
"""

from __future__ import annotations

from ctypes import byref

from fmpy.fmi2 import (
    calloc,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    free,
)
from fmpy.logging import addLoggerProxy

from cosim.master.fmi2 import FMI2_LOGGER, forget_log_target, register_log_target


def _text(b: bytes | None) -> str:
    return (b or b"").decode("utf-8", "replace")


class Fmi2Log:
    """The callbacks of one FMI 2.0 instance (give `callbacks` to fmi2Instantiate) and its
    log: entries [(status, category, message)]. Make it just before instantiating: it
    points fmpy's proxy at the router again (another user may have taken it over)."""

    def __init__(self, entries: list | None = None) -> None:
        self.entries: list[tuple[int, str, str]] = [] if entries is None else entries
        cb = self.callbacks = fmi2CallbackFunctions()
        cb.logger = FMI2_LOGGER
        # the router holds a weak reference: the key lives as long as this object
        self.key = cb.componentEnvironment = register_log_target(self)
        cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        addLoggerProxy(byref(cb))  # the proxy takes cb.logger and writes itself there

    def _logger(self, env, instance, status, category, message) -> None:  # the router's call
        self.entries.append((status, _text(category), _text(message)))

    def forget(self) -> None:
        """After fmi2FreeInstance: messages naming this key are dropped from now on."""
        forget_log_target(self.key)
