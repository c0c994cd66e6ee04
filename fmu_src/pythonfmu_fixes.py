"""Raising out of a slave method under pythonfmu 0.7.0's C++ wrapper, alike on Python 3.10 to 3.13.

When a slave method raises, pythonfmu 0.7.0 (PySlaveInstance::handle_py_exception) turns
the exception into fmi2Fatal, but before it fetches the exception it flushes the slave's
log queue to the host (clearLogBuffer) and releases its references to the slave class,
the instance and the queue (cleanPyObject), all with the exception still set:

- The host is called with a Python exception pending. On Python 3.13, a host written in
  Python (fmpy, this project's master) then fails inside its logger callback
  ("SystemError: <method 'decode' of 'bytes' objects> returned a result with an exception
  set"), ctypes drops that, and the slave's message never reaches the log (once the
  callback's bytecode is specialized the check is skipped and later messages get through).
  On 3.10 to 3.12 the wrapper's first attribute lookup on a queued message happens to
  discard the pending exception (PyObject_GetAttr by a name that is not interned clears an
  exception already set there; on 3.13 it leaves it set), so the messages arrive, the
  exception is lost and the wrapper's fatal message reads "unknown error".
- The three references are released twice: once there and once when the instance is freed.

`raise_in_fmu` therefore first hands every queued message to the host itself, through the
same host callback, while no exception is pending (filtered as the wrapper's logger
filters, except that warnings and errors always go: see HostLog.deliver); the queue is
empty when the wrapper flushes it, so the wrapper calls the host only for its own fatal
message, after it has fetched and cleared the exception (which that message now quotes).
Then it takes one more reference to each of the three objects and
raises. The host sees the same statuses and messages on every Python version.

The host callback is reached through the wrapper's logger object, whose address pythonfmu
passes to the slave as the `logger` keyword argument. Its layout is that of pythonfmu 0.7.0
(Logger.hpp, class Fmi2Logger in fmi2.cpp) compiled for x86-64 Linux with libstdc++, which
is checked before use: the instance name the object holds must be the slave's. Anywhere
else (another pythonfmu version, another platform, a slave made outside an FMU) the
messages stay in the queue and pythonfmu handles them as it does.
"""

from __future__ import annotations

import ctypes
import sys
from typing import NoReturn

# pythonfmu 0.7.0's Fmi2Logger (x86-64 Linux, libstdc++), offsets in bytes:
_DEBUG_LOGGING = 0x08  # bool debugLogging_ (fmi2SetDebugLogging's loggingOn)
_NAME = 0x10  # std::string instanceName_: char *data, size_t size, 16-byte local buffer
_CATEGORIES = 0x30  # std::vector<std::string> categories_: begin, end, end of storage
_CALLBACKS = 0x48  # const fmi2CallbackFunctions *f_ (the host's callbacks)
_STRING_BYTES = 32  # sizeof(std::string)
_LOCAL_CAPACITY = 15  # libstdc++ keeps strings this short in the local buffer
WRAPPER_VERSION = "0.7.0"  # the pythonfmu version whose wrapper has that layout
ALWAYS_SENT = 1  # fmi2Warning = fmi3Warning: messages of this status and above reach the
# host whatever loggingOn and the categories say (both wrappers' fixes and the slaves)


class _CallbackFunctions(ctypes.Structure):
    """The first fields of fmi2CallbackFunctions (FMI 2.0, fmi2FunctionTypes.h)."""

    _fields_ = [
        ("logger", ctypes.c_void_p),
        ("allocateMemory", ctypes.c_void_p),
        ("freeMemory", ctypes.c_void_p),
        ("stepFinished", ctypes.c_void_p),
        ("componentEnvironment", ctypes.c_void_p),
    ]


# fmi2CallbackLogger, called with the GIL held as the wrapper calls it. It is variadic; the
# wrapper passes the message as the format and no further argument, and so does HostLog.
_LOGGER_TYPE = ctypes.PYFUNCTYPE(None, ctypes.c_void_p, ctypes.c_char_p, ctypes.c_int,
                                 ctypes.c_char_p, ctypes.c_char_p)


def _size_at(address: int) -> int:
    return ctypes.c_size_t.from_address(address).value


def _pointer_at(address: int) -> int:
    return ctypes.c_void_p.from_address(address).value or 0


def _std_string(address: int) -> bytes:
    return ctypes.string_at(_pointer_at(address), _size_at(address + 8))


def _wrapper_version() -> str:
    try:
        from pythonfmu import __version__
    except ImportError:
        return ""
    return __version__


def _is_wrapper_logger(address: int, instance_name: str) -> bool:
    """True when address holds pythonfmu 0.7.0's logger for instance_name."""
    name = instance_name.encode("utf-8")
    if _size_at(address + _NAME + 8) != len(name):
        return False
    data = _pointer_at(address + _NAME)
    if len(name) <= _LOCAL_CAPACITY and data != address + _NAME + 16:
        return False  # a short string's data is its local buffer
    if data == 0 or ctypes.string_at(data, len(name)) != name:
        return False
    callbacks = _pointer_at(address + _CALLBACKS)
    return callbacks != 0 and _CallbackFunctions.from_address(callbacks).logger is not None


class HostLog:
    """The host's FMI logger, reached as pythonfmu 0.7.0's wrapper reaches it."""

    def __init__(self, logger_address: int | None, instance_name: str) -> None:
        """logger_address: the `logger` keyword argument pythonfmu gives the slave."""
        self._address = None
        if (isinstance(logger_address, int) and logger_address > 0
                and sys.platform.startswith("linux") and sys.maxsize > 2**32
                and _wrapper_version() == WRAPPER_VERSION
                and _is_wrapper_logger(logger_address, instance_name)):
            self._address = logger_address

    @property
    def reachable(self) -> bool:
        """True when messages can be handed to the host directly."""
        return self._address is not None

    def _categories(self) -> list[bytes] | None:
        """The categories fmi2SetDebugLogging set (empty: all), None when logging is off."""
        a = self._address
        if not ctypes.c_bool.from_address(a + _DEBUG_LOGGING).value:
            return None
        begin, end = _pointer_at(a + _CATEGORIES), _pointer_at(a + _CATEGORIES + 8)
        return [_std_string(p) for p in range(begin, end, _STRING_BYTES)]

    def deliver(self, queue: list) -> bool:
        """Hand every message of a pythonfmu log queue to the host, in order, with the
        wrapper's status and category, and empty the queue. Messages with status OK are
        filtered as the wrapper filters them (nothing with loggingOn false; with it, only
        the categories fmi2SetDebugLogging named, if any); warnings, discards and errors
        are always handed over (the wrapper would drop them with logging off).
        Returns False, leaving the queue as it is, when the host is not reachable."""
        if self._address is None:
            return False
        messages = list(queue)
        del queue[:]  # the same list object: the wrapper holds it
        if not messages:
            return True
        categories = self._categories()
        callbacks = _CallbackFunctions.from_address(_pointer_at(self._address + _CALLBACKS))
        log = _LOGGER_TYPE(callbacks.logger)
        name = _std_string(self._address + _NAME)
        for m in messages:
            category = (m.category or "").encode("utf-8", "backslashreplace")
            if int(m.status) < ALWAYS_SENT and (
                    categories is None or (categories and category not in categories)):
                continue
            log(callbacks.componentEnvironment, name, int(m.status), category or None,
                str(m.msg).encode("utf-8", "backslashreplace"))
        return True


def raise_in_fmu(slave: object, exc: Exception) -> NoReturn:
    """Raise exc out of a pythonfmu slave method (it becomes fmi2Fatal): the queued
    messages go to the host first (HostLog.deliver, when the slave has a reachable
    `host_log`), then one more reference to the slave, its class and its log queue keeps
    the interpreter whole when the wrapper releases them twice. pythonfmu3 0.3.4's wrapper
    (PySlaveInstance::handle_py_exception, the same code) releases them twice too, so its
    slaves (fmu_src/slaves3.py, which have no host_log) raise through here as well; this
    module imports no pythonfmu, so that FMI 3.0 FMUs can carry it."""
    host_log = getattr(slave, "host_log", None)
    if host_log is not None:
        host_log.deliver(slave.log_queue)
    for obj in (slave, type(slave), slave.log_queue):
        ctypes.pythonapi.Py_IncRef(ctypes.py_object(obj))
    raise exc


def drop_repeated_resources_path(resources: object) -> None:
    """Take the resources folder out of the front of sys.path when an instance's wrapper has
    put it there again.

    pythonfmu 0.7.0's and pythonfmu3 0.3.4's wrappers (the PySlaveInstance constructor)
    insert the FMU's resources folder at the front of sys.path for every instance, with
    `PyList_Insert(sys_path, 0, PyUnicode_FromString(...))`, and never release the string
    they made: sys.path grows by one entry per instance, and each entry keeps a string the
    list does not own. Called from the slave's constructor, where that entry is sys.path[0]:
    when the same folder is further down sys.path already (an earlier instance's), the entry
    is taken out, and the wrapper's own reference is released when it is the only other one
    (the count then reads 3: the wrapper's, `entry`'s and getrefcount's argument). Anywhere
    else (the first instance, a slave made outside an FMU, a wrapper that inserts nothing or
    releases its string) it changes nothing."""
    path = sys.path
    if not isinstance(resources, str) or not path or path[0] != resources:
        return
    if resources not in path[1:]:
        return  # the first instance: the import of the slave's package found it here
    entry = path.pop(0)
    if sys.getrefcount(entry) == 3:
        ctypes.pythonapi.Py_DecRef(ctypes.py_object(entry))
