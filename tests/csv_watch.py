"""When a sweep's CSV first holds a row for every run: the moment the command had dealt
with a fault (a lost scheduler, a Ctrl-C), apart from what it does after that (drawing its
figure, closing its cluster, the interpreter's exit), which a loaded machine slows down
without the sweep being at fault. The sweep writes that CSV whole and atomically as rows
arrive (cosim.studies.sweep.resume.RowJournal), so a read never sees half a file."""

from __future__ import annotations

import csv
import time
from collections.abc import Callable
from pathlib import Path

POLL = 0.05  # s between two reads of the CSV


def _rows(path: Path) -> int:
    try:
        with open(path, newline="") as f:
            return sum(1 for _ in csv.DictReader(f))
    except FileNotFoundError:
        return 0


def complete_at(path: Path, runs: int, running: Callable[[], bool], timeout: float) -> float:
    """The time.monotonic() at which `path` was first seen with `runs` rows, read every
    POLL s while running(); if the command ended first, the time it was seen ended (an
    upper bound). AssertionError if neither happens within timeout s."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        alive = running()
        if _rows(path) >= runs or not alive:
            return time.monotonic()
        time.sleep(POLL)
    raise AssertionError(f"{path} did not get its {runs} rows within {timeout} s")
