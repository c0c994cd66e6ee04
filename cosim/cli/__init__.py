"""Command line of the co-simulation master: `cosim run`, `export-ssp`, `cross-check`,
`bench`, `sweep`, `doctor`. One module per command family (run, sweep, tools) and what
they share (common); here, the parser and the entry point."""

from __future__ import annotations

import argparse
import math
import sys

from cosim.cli import run, ssp, sweep, tools
from cosim.cli.common import Help
from cosim.cli.table import format_table
from cosim.master.interrupt import deferred_sigint

__all__ = ["build_parser", "format_table", "main"]

DESCRIPTION = ("Command line of the co-simulation master: `cosim run`, `export-ssp`, "
               "`cross-check`, `bench`, `sweep`, `doctor`.")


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
    tools.add_doctor(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the `cosim` console command; returns the exit status."""
    args = build_parser().parse_args(argv)
    with deferred_sigint():
        return _main(args)


def _main(args: argparse.Namespace) -> int:
    if args.command == "run" and args.output_interval < 1:
        print(f"cosim: --output-interval = {args.output_interval!r} must be >= 1", file=sys.stderr)
        return 2
    if args.command in ("run", "sweep"):
        for name in (("step_size", "stop_time") if args.command == "run"
                     else ("stop_time", "connect_timeout", "worker_timeout")):
            value = getattr(args, name)
            if value is not None and not (value > 0 and math.isfinite(value)):
                print(f"cosim: --{name.replace('_', '-')} = {value!r} must be > 0",
                      file=sys.stderr)
                return 2
    try:
        return args.func(args)
    except (FileNotFoundError, KeyError, ValueError) as exc:
        print(f"cosim: {exc}", file=sys.stderr)
        return 2
    except Exception as exc:  # noqa: BLE001 - fmpy reports a failed load as plain Exception
        print(f"cosim: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 2
