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

from cosim.master import recording
from cosim.master.recording import RecordingRefused, SizeEstimate, fitting_interval, fmt_bytes, rows_at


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
    said_yes = bool(getattr(args, "yes", False))

    def decide(estimate: SizeEstimate) -> None:
        nonlocal said_yes
        limit = recording.REFUSE_BYTES
        text = words(estimate, args.output_interval, limit)
        if said_yes:
            return
        if sys.stdin is not None and sys.stdin.isatty():
            said_yes = _ask(text)
            if said_yes:
                return
            raise RecordingRefused(f"not started, nothing written: {text}")
        raise RecordingRefused(f"not started, nothing written (standard input is not a "
                               f"terminal to ask): {text}")

    return decide


def guarded(args: argparse.Namespace) -> AbstractContextManager[None]:
    """recording.size_guard with this command's decision, the limit read now."""
    return recording.size_guard(recording.REFUSE_BYTES, decider(args))
