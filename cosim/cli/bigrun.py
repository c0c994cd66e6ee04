"""The big-run rule of `cosim run`: a run whose CSV and `.npy` would pass
cosim.master.recording.REFUSE_BYTES (1 GB) is not started unless `--yes` is given, or
standard input is a terminal and the user answers y; otherwise it stops before anything is
written (exit 2), with the estimate and the `--output-interval` that would fit."""

from __future__ import annotations

import argparse
import signal
import sys
from collections.abc import Callable
from contextlib import AbstractContextManager

import numpy as np

from cosim.master import recording
from cosim.master.recording import (
    RecordingRefused,
    SizeEstimate,
    expected_sizes,
    fitting_interval,
    fmt_bytes,
    rows_at,
)

# the columns of a monolithic reference's CSV (cosim.studies.monolithic.as_rows)
REFERENCE_COLUMNS = ("time", "plant.theta1", "plant.omega1", "plant.tau_a",
                     "controller.theta1_d", "controller.E")


def words(estimate: SizeEstimate, output_interval: int, limit: int) -> str:
    """The estimate, the limit and the ways out, in one sentence."""
    text = (f"{estimate.text}: {fmt_bytes(estimate.total)} in all, more than the "
            f"{fmt_bytes(limit)} a run writes without asking")
    way_out = "pass --yes to write it anyway"
    fit = fitting_interval(estimate, output_interval, limit)
    if fit is not None:
        rows = rows_at(estimate, output_interval, fit)
        size = estimate.fixed_bytes + rows * estimate.row_bytes
        way_out += (f", or --output-interval {fit} to record one row every {fit} steps "
                    f"({rows} rows, {fmt_bytes(size)})")
    return f"{text}; {way_out}"


def _ask(question: str) -> bool:
    """The question on standard error, an answer from the terminal: y or yes is yes; an
    empty line, end of input or Ctrl-C is no."""
    sys.stderr.write(f"cosim: {question}. Write it? [y/N] ")
    sys.stderr.flush()
    previous = signal.getsignal(signal.SIGINT)
    try:
        signal.signal(signal.SIGINT, signal.default_int_handler)  # Ctrl-C ends the wait
        answer = sys.stdin.readline()
    except KeyboardInterrupt:
        answer = ""
    finally:
        signal.signal(signal.SIGINT, previous)
    if not answer.endswith("\n"):
        sys.stderr.write("\n")
    return answer.strip().lower() in ("y", "yes")


def decider(args: argparse.Namespace) -> Callable[[SizeEstimate], None]:
    """For recording.size_guard: go on with --yes, or after a terminal's yes (asked once
    per command); else RecordingRefused with the words."""
    def decide(estimate: SizeEstimate) -> None:
        allowed(args, words(estimate, args.output_interval, recording.REFUSE_BYTES))

    return decide


def allowed(args: argparse.Namespace, text: str) -> None:
    """Go on with --yes, or after a terminal's yes to `text` (asked once per command: a yes
    stands for the rest of it); else RecordingRefused with the words."""
    if getattr(args, "yes", False):
        return
    if sys.stdin is not None and sys.stdin.isatty():
        if _ask(text):
            args.yes = True
            return
        raise RecordingRefused(f"not started, nothing written: {text}")
    raise RecordingRefused(f"not started, nothing written (standard input is not a "
                           f"terminal to ask): {text}")


def check_references(args: argparse.Namespace, scenarios: int) -> None:
    """The same rule for the monolithic references' CSVs (two per scenario, every
    communication point: --output-interval does not thin them): past the limit, go on with
    --yes or a terminal's yes, else RecordingRefused naming --no-reference."""
    if not args.reference:
        return
    rows = round(args.stop_time / args.step_size) + 1
    columns = np.dtype([(name, "f8") for name in REFERENCE_COLUMNS])
    size = 2 * scenarios * expected_sizes(columns, rows)[1]
    limit = recording.REFUSE_BYTES
    if size <= limit:
        return
    text = (f"the monolithic references would write {rows} rows each to {2 * scenarios} CSV "
            f"files in {args.out}, up to {fmt_bytes(size)} in all, more than the "
            f"{fmt_bytes(limit)} a run writes without asking; pass --no-reference to run "
            "without them, or --yes to write them anyway")
    allowed(args, text)


def guarded(args: argparse.Namespace) -> AbstractContextManager[None]:
    """recording.size_guard with this command's decision, the limit read now."""
    return recording.size_guard(recording.REFUSE_BYTES, decider(args))
