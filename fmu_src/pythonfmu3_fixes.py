"""The host's logger under pythonfmu3 0.3.4's C++ wrapper, for messages queued before a raise.

pythonfmu3 0.3.4 handles a slave method that raises as pythonfmu 0.7.0 does
(PySlaveInstance::handle_py_exception): it flushes the slave's log queue to the host with
the Python exception still set, then turns the exception into fmi3Fatal. On Python 3.13 a
host written in Python then fails inside its logger callback ("SystemError: ... returned
a result with an exception set") and the slave's message never reaches the log (the tests
saw it with fmpy). `pythonfmu_fixes.raise_in_fmu` therefore first hands the queued
messages to the host itself, while no exception is pending, through `HostLog3.deliver`:
the same callback, arguments and category filter as the wrapper's `cppfmu::Logger::Log`.

The callback is reached through the wrapper's logger object, whose address pythonfmu3
passes to the slave as the `logger` keyword argument. Its layout is that of pythonfmu3
0.3.4 (cppfmu_common.hpp, class Logger) compiled for x86-64 Linux with libstdc++, and is
checked before use. Anywhere else the messages stay in the queue and pythonfmu3 handles
them as it does.
"""

from __future__ import annotations

import ctypes
import sys

from .pythonfmu_fixes import ALWAYS_SENT

# cppfmu::Logger of pythonfmu3 0.3.4 (x86-64 Linux, libstdc++), offsets in bytes:
_ENVIRONMENT = 0x00  # fmi3InstanceEnvironment m_component
_CALLBACK = 0x08  # fmi3LogMessageCallback m_fmiLogger
_SETTINGS = 0x10  # std::shared_ptr<Settings> m_settings: Settings *, control block
# cppfmu::Logger::Settings: bool debugLoggingEnabled, std::vector<std::string> loggedCategories
_CATEGORIES = 0x08
_STRING_BYTES = 32  # sizeof(std::string)
WRAPPER_VERSION = "0.3.4"  # the pythonfmu3 version whose wrapper has that layout

# fmi3LogMessageCallback(instanceEnvironment, status, category, message), called with the
# GIL held as the wrapper calls it
_CALLBACK_TYPE = ctypes.PYFUNCTYPE(None, ctypes.c_void_p, ctypes.c_int, ctypes.c_char_p,
                                   ctypes.c_char_p)


def _pointer_at(address: int) -> int:
    return ctypes.c_void_p.from_address(address).value or 0


def _std_string(address: int) -> bytes:
    return ctypes.string_at(_pointer_at(address), ctypes.c_size_t.from_address(address + 8).value)


def _wrapper_version() -> str:
    try:
        from pythonfmu3 import __version__
    except ImportError:
        return ""
    return __version__


def _categories_at(settings: int) -> list[bytes] | None:
    """The categories fmi3SetDebugLogging named (empty: all), or None when the vector does
    not look like one."""
    begin, end = _pointer_at(settings + _CATEGORIES), _pointer_at(settings + _CATEGORIES + 8)
    if begin > end or (end - begin) % _STRING_BYTES or (end - begin) > 64 * _STRING_BYTES:
        return None
    if begin == 0:
        return []
    return [_std_string(p) for p in range(begin, end, _STRING_BYTES)]


class HostLog3:
    """The host's FMI 3.0 logger, reached as pythonfmu3 0.3.4's wrapper reaches it."""

    def __init__(self, logger_address: int | None) -> None:
        """logger_address: the `logger` keyword argument pythonfmu3 gives the slave."""
        self._address = None
        if (isinstance(logger_address, int) and logger_address > 0
                and sys.platform.startswith("linux") and sys.maxsize > 2**32
                and _wrapper_version() == WRAPPER_VERSION
                and _pointer_at(logger_address + _CALLBACK) != 0
                and _pointer_at(logger_address + _SETTINGS) != 0
                and _categories_at(_pointer_at(logger_address + _SETTINGS)) is not None):
            self._address = logger_address

    @property
    def reachable(self) -> bool:
        """True when messages can be handed to the host directly."""
        return self._address is not None

    def deliver(self, queue: list) -> bool:
        """Hand every message of a pythonfmu3 log queue to the host, in order, with the
        wrapper's status and category, and empty the queue. Messages with status OK are
        filtered as the wrapper filters them (a debug one only with logging on; any only in
        the categories fmi3SetDebugLogging named, if any); warnings, discards and errors are
        always handed over (the wrapper would drop them outside the named categories).
        Returns False, leaving the queue as it is, when the host is not reachable."""
        if self._address is None:
            return False
        categories = _categories_at(_pointer_at(self._address + _SETTINGS))
        if categories is None:
            return False
        settings = _pointer_at(self._address + _SETTINGS)
        debug_logging = ctypes.c_bool.from_address(settings).value
        messages = list(queue)
        del queue[:]  # the same list object: the wrapper holds it
        log = _CALLBACK_TYPE(_pointer_at(self._address + _CALLBACK))
        environment = _pointer_at(self._address + _ENVIRONMENT)
        for m in messages:
            category = (m.category or "").encode("utf-8", "backslashreplace")
            if int(m.status) < ALWAYS_SENT and (
                    (m.debug and not debug_logging)  # the wrapper's DebugLog
                    or (categories and category not in categories)):
                continue
            log(environment, int(m.status), category, str(m.msg).encode("utf-8", "backslashreplace"))
        return True
