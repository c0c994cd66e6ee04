"""Ctrl-C for long runs: SIGINT sets a flag that the stepping loops read between steps.

With Python's default handler a KeyboardInterrupt is raised wherever the interpreter is,
often inside a pythonfmu FMU's code, which pythonfmu then turns into fmi2Fatal: a lost run
that looks like an FMU failure. Here the first interrupt only sets `INTERRUPTED` (and, if
given, writes a notice to standard error); the master and the monolithic references stop
at their next step with every row kept, and the command exits with 130. A second Ctrl-C
while the first is being honoured either raises KeyboardInterrupt as usual or, given the
words to say, says them and ends the process at once with 130 (`os._exit`: no traceback, no
clean-up; what was written to disk stays, nothing more is written).
"""

from __future__ import annotations

import os
import signal
import sys
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager

INTERRUPTED = threading.Event()
EXIT_INTERRUPTED = 130  # 128 + SIGINT, as shells report it


def _say(words: str) -> None:
    """One line to standard error by a plain write (a signal handler may run while the main
    thread is inside a print: Python's buffered streams are not re-entrant)."""
    os.write(2, (words.rstrip("\n") + "\n").encode(errors="replace"))


def quit_at_once(words: str) -> None:
    """Flush standard output, say `words` on standard error, end the process with 130."""
    try:
        sys.stdout.flush()
    except (RuntimeError, OSError, ValueError):  # re-entrant, closed pipe or closed stream:
        pass  # what is buffered is lost, the exit must not wait for it
    _say(words)
    os._exit(EXIT_INTERRUPTED)


@contextmanager
def sigint_quits(words: str) -> Iterator[None]:
    """Within the block (main thread only), SIGINT says `words` and ends the process at once
    with 130 (quit_at_once): for commands with no steps to stop between."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, lambda signum, frame: quit_at_once(words))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


@contextmanager
def deferred_sigint(notice: str | None = None,
                    again: str | Callable[[], str] | None = None) -> Iterator[threading.Event]:
    """Within the block (main thread only), SIGINT sets INTERRUPTED instead of raising, and
    writes `notice` (if given) to standard error. A second SIGINT: with `again` (words, or a
    function that gives them then), those words and the process ends at once with 130
    (quit_at_once); without, KeyboardInterrupt."""
    INTERRUPTED.clear()
    if threading.current_thread() is not threading.main_thread():
        try:
            yield INTERRUPTED
        finally:
            INTERRUPTED.clear()
        return
    previous = signal.getsignal(signal.SIGINT)

    def handler(signum, frame) -> None:
        if INTERRUPTED.is_set():
            if again is not None:
                quit_at_once(again() if callable(again) else again)
            raise KeyboardInterrupt
        INTERRUPTED.set()
        if notice is not None:
            _say(notice)

    signal.signal(signal.SIGINT, handler)
    try:
        yield INTERRUPTED
    finally:
        signal.signal(signal.SIGINT, previous)
        INTERRUPTED.clear()  # honoured within the block; runs after it start afresh
