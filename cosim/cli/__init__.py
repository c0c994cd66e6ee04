"""Command line of the co-simulation master: `cosim run`, `export-ssp`, `cross-check`,
`bench`, `sweep`, `params`, `doctor`, `build`. One module per command family (run, ssp,
sweep, params, tools) and what they share (common); here, the parser and the entry point."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import fmu_src
from cosim.cli import bigrun, linearize, params, run, ssp, sweep, tools
from cosim.cli.common import Help
from cosim.cli.table import format_table
from cosim.master.errors import UserError, check_positive, unforeseen, where_raised
from cosim.master.interrupt import deferred_sigint, sigint_quits

__all__ = ["build_parser", "format_table", "main"]

DESCRIPTION = ("Command line of the co-simulation master: `cosim run`, `export-ssp`, "
               "`cross-check`, `bench`, `sweep`, `params`, `doctor`, `build`, `linearize`.")


def build_parser() -> argparse.ArgumentParser:
    """The `cosim` argument parser."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        own = version("fingerfmu")
    except PackageNotFoundError:  # run from a source tree that is not installed
        own = "unknown (not installed)"
    parser = argparse.ArgumentParser(prog="cosim", description=DESCRIPTION, formatter_class=Help)
    parser.add_argument("--version", action="version", version=f"cosim (fingerfmu) {own}")
    sub = parser.add_subparsers(dest="command", required=True)

    run.add(sub)
    ssp.add_export_ssp(sub)
    tools.add_cross_check(sub)
    tools.add_bench(sub)
    sweep.add(sub)
    params.add(sub)
    tools.add_doctor(sub)
    tools.add_build(sub)
    linearize.add(sub)
    return parser


RUN_NOTICE = ("cosim: interrupted (Ctrl-C): stopping at the next step; the table, the rows "
              "reached and the figure follow (Ctrl-C again quits at once)")
RUN_AGAIN = ("cosim: interrupted again (Ctrl-C): quit at once; the rows written so far are on "
             "disk, no table and no further figure")


def main(argv: list[str] | None = None) -> int:
    """Entry point of the `cosim` console command; returns the exit status. `cosim run`:
    the first Ctrl-C stops at the next step (co-simulation or reference) with one line of
    words, a second quits at once (exit 130, no traceback); a run that would record more
    than recording.REFUSE_BYTES asks first (bigrun). `cosim sweep`: see cli.sweep. The
    other commands have no steps to stop between: Ctrl-C ends them at once with words and
    exit 130, no traceback."""
    args = build_parser().parse_args(argv)
    if args.command == "sweep":  # the first Ctrl-C keeps the rows done
        with deferred_sigint(again=sweep.again_words):
            return _main(args)
    if args.command != "run":
        with sigint_quits(f"cosim {args.command}: interrupted (Ctrl-C): stopped at once; "
                          "a file it was writing may be incomplete"):
            return _main(args)
    with deferred_sigint(RUN_NOTICE, RUN_AGAIN), bigrun.guarded(args):
        return _main(args)


def _main(args: argparse.Namespace) -> int:
    try:
        if args.command == "run" and args.output_interval < 1:
            raise UserError(f"--output-interval = {args.output_interval!r} must be >= 1")
        if args.command in ("run", "sweep"):
            for name in (("step_size", "stop_time") if args.command == "run"
                         else ("stop_time", "connect_timeout", "worker_timeout")):
                check_positive(f"--{name.replace('_', '-')}", getattr(args, name))
        return args.func(args)
    except UserError as exc:  # the words of a mistake, raised where file and value are known
        print(f"cosim: {exc}", file=sys.stderr)
    except (KeyError, ValueError) as exc:
        if raised_by_this_project(exc):  # the commands' and the model's own checks: words
            print(f"cosim: {exc.args[0] if exc.args else exc}", file=sys.stderr)
        else:  # a library's own text would not say what went wrong in the user's terms
            print(f"cosim: {unforeseen(exc)}", file=sys.stderr)
    except OSError as exc:  # a file the command reads or writes
        where = f"cannot use {exc.filename}: " if exc.filename else ""
        print(f"cosim: {where}{exc.strerror or 'the system refused it'}", file=sys.stderr)
    except Exception as exc:  # noqa: BLE001 - no check foresaw it: words, not a traceback
        print(f"cosim: {unforeseen(exc)}", file=sys.stderr)
    return 2


# this project's packages: cosim (above cosim/cli) and fmu_src
PACKAGES = (Path(__file__).resolve().parent.parent, Path(fmu_src.__file__).resolve().parent)


def raised_by_this_project(exc: BaseException) -> bool:
    """Whether exc was raised in this project's own code (cosim, fmu_src), whose ValueErrors
    and KeyErrors carry sentences written for users."""
    filename, _ = where_raised(exc)
    where = Path(filename).resolve()
    return any(where.is_relative_to(package) for package in PACKAGES)

