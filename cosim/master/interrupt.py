"""Ctrl-C for long runs: SIGINT sets a flag that the stepping loop reads between steps.

With Python's default handler a KeyboardInterrupt is raised wherever the interpreter is,
often inside a pythonfmu FMU's code, which pythonfmu then turns into fmi2Fatal: a lost run
that looks like an FMU failure. Here the interrupt only sets `INTERRUPTED`; the master stops
at the next communication point with every row kept, and the command exits with 130. A
second Ctrl-C while the first is being honoured raises KeyboardInterrupt as usual.
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager

INTERRUPTED = threading.Event()
EXIT_INTERRUPTED = 130  # 128 + SIGINT, as shells report it


@contextmanager
def deferred_sigint() -> Iterator[threading.Event]:
    """Within the block (main thread only), SIGINT sets INTERRUPTED instead of raising."""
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
            raise KeyboardInterrupt
        INTERRUPTED.set()

    signal.signal(signal.SIGINT, handler)
    try:
        yield INTERRUPTED
    finally:
        signal.signal(signal.SIGINT, previous)
        INTERRUPTED.clear()  # honoured within the block; runs after it start afresh
