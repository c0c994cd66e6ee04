"""`cosim sweep`: many runs with varied parameters on Dask, one CSV row each, and a plot."""

from __future__ import annotations

import argparse
import math
import os
import sys
import threading
from pathlib import Path

from cosim.build.fmus import ensure_fmus
from cosim.cli.common import LAW_HELP, LAWS, add_command, fmu_arguments, fmu_sets
from cosim.cli.sweep_resume import (
    Start,
    add_options,
    fill_defaults,
    restore_options,
    saved_options,
    start,
    sweep_identity,
)
from cosim.master.errors import UserError
from cosim.master.interrupt import EXIT_INTERRUPTED
from cosim.studies.scenarios import SCENARIOS, check_scenario
from fmu_src.contract import DEFAULT_LAW


def cmd_sweep(args: argparse.Namespace) -> int:
    """`cosim sweep`: many runs on Dask, one CSV row each, and a plot. Exit status 0 when
    every run is ok, 1 when some run failed, 2 when the sweep could not run (bad
    arguments, scheduler unreachable or lost, no worker, a worker without this project's
    version), 130 on Ctrl-C (the rows done kept, the others marked "not run"; a second
    Ctrl-C quits at once)."""
    from cosim.studies.sweep import SweepError, SweepInterrupted, run_sweep
    from cosim.studies.sweep.run import quiet_dask
    from cosim.studies.sweep.security import tls_configured

    resumed = restore_options(args)  # --resume OUT: the sweep's own options
    fill_defaults(args)
    if args.scheduler is None and args.workers < 1:
        raise ValueError(f"--workers = {args.workers} must be >= 1")
    runs_per_task = _runs_per_task(args.runs_per_task)
    tls = _security(args)
    grids = _study_arguments(args)
    plant, controller = ensure_fmus(args.plant, args.controller, args.build_dir, args.fmi)
    fixed = fmu_sets(args, plant, controller)
    _check_grids(grids, plant, controller)
    check_scenario({"plant": plant, "controller": controller}, args.scenario, args.law, 0.01,
                   args.stop_time, extra=fixed)  # every run's loop, before any worker starts
    specs = _sweep_specs(args, grids)
    out = Path(args.out)
    csv_path, png_path = out / f"sweep_{args.study}.csv", out / f"sweep_{args.study}.png"
    begun = start(args, resumed, specs, sweep_identity(args, grids, fixed, plant, controller),
                  saved_options(args, plant, controller))
    if not begun.todo:  # a resumed sweep that had every row
        return _summary(begun, begun.kept, None, args, csv_path, png_path)
    WRITING.clear()
    STOPPING.update(journal=begun.journal, out=out)
    with quiet_dask(), tls_configured(tls):
        try:
            rows, rate = run_sweep(begun.todo, plant, controller, args.scenario, args.law,
                                   args.stop_time, args.workers, args.scheduler,
                                   connect_timeout=args.connect_timeout,
                                   worker_timeout=args.worker_timeout, start_values=fixed,
                                   runs_per_task=runs_per_task, on_rows=begun.journal.add)
        except SweepError as exc:
            WRITING.set()
            exc.rows = begun.every(exc.rows) if exc.rows else []
            return _stopped(exc, args, csv_path, png_path,
                            EXIT_INTERRUPTED if isinstance(exc, SweepInterrupted) else 2,
                            begun.journal)
        WRITING.set()
    return _summary(begun, begun.every(rows), rate, args, csv_path, png_path)


def _summary(begun: Start, rows: list[dict], rate: float | None, args: argparse.Namespace,
             csv_path: Path, png_path: Path) -> int:
    """The CSV and the figure of every row (`rows`), the line that says what was done, the
    first failures; the exit status (0: every run ok, 1: not). `rate`: of the runs done
    now (None: none was); `begun.kept`: the rows kept from before (a resumed sweep)."""
    _report(rows, args, csv_path, png_path, journal=begun.journal)
    kept = len(begun.kept)
    failed = [r for r in rows if r["status"] != "ok"]
    where = args.scheduler or f"local cluster, {args.workers} workers"
    if rate is None:
        done = ": all done before, none to run"
    elif kept:
        done = (f", {len(rows) - kept} run now on {where} at {rate:.2f} runs/s, {kept} kept "
                "from before")
    else:
        done = f" on {where}: {rate:.2f} runs/s"
    print(f"{len(rows)} runs ({len(failed)} not ok){done}; wrote {csv_path} and {png_path}")
    for r in failed[:5]:
        print(f"run {r['run']} {r['status']}: {r.get('message', '')}", file=sys.stderr)
    if len(failed) > 5:
        print(f"... and {len(failed) - 5} more failed runs, see {csv_path}", file=sys.stderr)
    return 1 if failed else 0


def _report(rows: list[dict], args: argparse.Namespace, csv_path: Path, png_path: Path,
            stopped: bool = False, journal=None) -> None:
    """The CSV (through the sweep's resume.RowJournal, if given) and the figure of the rows."""
    from cosim.studies.sweep import plot_rows, write_rows

    if journal is not None:
        journal.replace(rows)
    else:
        write_rows(rows, csv_path)
    plot_rows(rows, png_path, f"{args.study} sweep, {args.scenario}"
              + (" (stopped)" if stopped else ""), args.study, args.scenario, args.spread)


def _stopped(exc, args: argparse.Namespace, csv_path: Path, png_path: Path, status: int,
             journal=None) -> int:
    """A sweep that stopped early: its rows written (if it had started), one line of words
    on stderr (two when files were written for a fault other than Ctrl-C), `status`."""
    if not exc.rows:
        print(f"cosim: {exc}", file=sys.stderr)
        return status
    _report(exc.rows, args, csv_path, png_path, stopped=True, journal=journal)
    if status == EXIT_INTERRUPTED:
        print(f"cosim: {exc}; wrote {csv_path} and {png_path}", file=sys.stderr)
        return status
    print(f"cosim: wrote {csv_path} ({len(exc.rows)} rows, the runs not done failed) and "
          f"{png_path}", file=sys.stderr)
    print(f"cosim: {exc}", file=sys.stderr)
    return status


# set when the sweep's CSV and figure start being written, which a second Ctrl-C's words say
WRITING = threading.Event()
# the sweep's journal of its CSV and its --out folder ("journal", "out"), for a second
# Ctrl-C's words
STOPPING: dict[str, object] = {}


def again_words() -> str:
    """What a second Ctrl-C says as it ends the process at once (interrupt.deferred_sigint):
    the local cluster's workers end as their parent does. The CSV, written atomically as
    rows arrive, is whole: the rows done so far, or none."""
    journal = STOPPING.get("journal")
    if WRITING.is_set():
        files = "while writing the sweep's figure (the CSV is whole, the figure may not be)"
    elif getattr(journal, "wrote", False):  # a resume.RowJournal that wrote the CSV
        files = (f"{journal.path} holds the rows done before, no figure is written; cosim "
                 f"sweep --resume {STOPPING['out']} runs the others")
    else:
        files = "the sweep's CSV and figure are not written"
    return f"\ncosim: stopped at once (Ctrl-C twice): {files}"


def _security(args: argparse.Namespace) -> dict[str, str]:
    """The Dask configuration of the --tls-* options (checked: UserError in words); a
    plain scheduler address off this machine gets its one-line warning on stderr."""
    from cosim.studies.sweep.security import plain_address_warning, tls_settings

    settings = tls_settings(args.scheduler, {"--tls-ca-file": args.tls_ca_file,
                                             "--tls-cert": args.tls_cert,
                                             "--tls-key": args.tls_key})
    warning = plain_address_warning(args.scheduler)
    if warning is not None:
        print(warning, file=sys.stderr)
    return settings


def _runs_per_task(text: str) -> int | None:
    """--runs-per-task: None for auto, else an integer >= 1."""
    if text == "auto":
        return None
    try:
        runs_per_task = int(text)
    except ValueError:
        runs_per_task = 0
    if runs_per_task < 1:
        raise ValueError(f"--runs-per-task = {text!r} must be 'auto' or an integer >= 1")
    return runs_per_task


def _study_arguments(args: argparse.Namespace) -> dict[str, list[float]]:
    """Check the study's options (and fill in their defaults); the gains study's grids."""
    other = {"mismatch": ("lambdas", "k1s"), "gains": ("runs", "spread"),
             "oat": ("runs", "lambdas", "k1s")}[args.study]
    given = [f"--{n}" for n in other if getattr(args, n) is not None]
    if given:
        raise ValueError(f"{', '.join(given)}: not an option of --study {args.study} (it "
                         f"belongs to another study)")
    args.runs = 20 if args.runs is None else args.runs
    args.spread = 0.2 if args.spread is None else args.spread
    args.lambdas = "2,3.4,5" if args.lambdas is None else args.lambdas
    args.k1s = "14,28,56" if args.k1s is None else args.k1s
    grids = {}
    if args.study in ("mismatch", "oat"):
        if args.runs < 1:
            raise ValueError(f"--runs = {args.runs} must be >= 1")
        if not (0.0 <= args.spread < 1.0):
            raise ValueError(f"--spread = {args.spread!r} must be >= 0 and < 1 (a spread of 1 or "
                             "more would draw masses and lengths of zero or less)")
        return grids
    for name in ("lambdas", "k1s"):
        text = getattr(args, name)
        try:
            values = [float(v) for v in text.split(",") if v.strip()]
        except ValueError:
            raise ValueError(f"--{name} {text!r}: expected comma-separated numbers") from None
        if not values or not all(math.isfinite(v) for v in values):
            raise ValueError(f"--{name} {text!r}: every value must be a finite number")
        grids[name] = values
    return grids


GRID_VARIABLES = {"lambdas": "lambda", "k1s": "k1"}  # option -> the controller's variable


def _check_grids(grids: dict[str, list[float]], plant: Path, controller: Path) -> None:
    """Each grid value checked as `--set controller.NAME=VALUE` would be (the FMU's declared
    bounds, the contract's), before any worker starts: UserError naming the option."""
    from cosim.studies.overrides import SettingError, check_sets

    fmus = {"plant": plant, "controller": controller}
    for option, values in grids.items():
        for value in values:
            try:
                check_sets([f"controller.{GRID_VARIABLES[option]}={value!r}"], fmus)
            except SettingError as exc:  # its words less their "--set ITEM: " opening
                words = str(exc).split(": ", 1)[-1]
                raise UserError(f"--{option}: {words}") from None


def _sweep_specs(args: argparse.Namespace, grids: dict[str, list[float]]) -> list:
    """The runs of the study."""
    from cosim.studies.sweep import gain_specs, mismatch_specs, oat_specs

    if args.study == "mismatch":
        return mismatch_specs(args.runs, args.spread, args.seed)
    if args.study == "oat":
        return oat_specs(args.spread)
    return gain_specs(grids["lambdas"], grids["k1s"])


def add(sub) -> None:
    """`cosim sweep`'s options."""
    sweep = add_command(sub, "sweep", help="many runs with varied parameters, on Dask")
    sweep.add_argument("--study", choices=["mismatch", "gains", "oat"],
                       help="mismatch: the controller's copy of the plant parameters drawn off "
                       "the plant's, all at once; oat: one parameter at a time, at -spread and "
                       "+spread (27 runs, a tornado figure); gains: a grid over lambda and k1 "
                       "(default: mismatch)")
    sweep.add_argument("--runs", type=int, help="mismatch: number of runs (default: 20)")
    sweep.add_argument("--spread", type=float,
                       help="mismatch, oat: +- relative spread of the parameters (default: 0.2)")
    sweep.add_argument("--seed", type=int, help="mismatch: random seed (default: 1)")
    sweep.add_argument("--lambdas", help="gains: comma-separated lambda values (default: 2,3.4,5)")
    sweep.add_argument("--k1s", help="gains: comma-separated k1 values (default: 14,28,56)")
    sweep.add_argument("--scenario", choices=list(SCENARIOS),
                       help="the scenario every run follows (default: cubic)")
    sweep.add_argument("--law", type=int, choices=LAWS,
                       help=f"{LAW_HELP} (default: {int(DEFAULT_LAW)})")
    sweep.add_argument("--stop-time", type=float, help="stop time of each run [s] (default: 10)")
    sweep.add_argument("--workers", type=int, default=os.cpu_count() or 1,
                       help="local Dask workers (one per core)")
    sweep.add_argument("--scheduler", help="address of a Dask scheduler (default: local "
                       "cluster); tls://HOST:PORT with certificates (--tls-*), see docs/sweeps.md")
    sweep.add_argument("--tls-ca-file", type=Path, metavar="PEM",
                       help="tls:// scheduler: the CA that signed the cluster's certificates "
                       "(default: Dask's distributed.comm.tls.ca-file)")
    sweep.add_argument("--tls-cert", type=Path, metavar="PEM",
                       help="tls:// scheduler: this client's certificate, signed by that CA "
                       "(default: Dask's distributed.comm.tls.client.cert)")
    sweep.add_argument("--tls-key", type=Path, metavar="PEM",
                       help="tls:// scheduler: the private key of --tls-cert, if not in its "
                       "file (default: Dask's distributed.comm.tls.client.key)")
    sweep.add_argument("--runs-per-task", default="auto",
                       help="runs per Dask task: an integer, or auto (about 8 tasks per worker thread, "
                            "at most 32 runs each; a task costs about as much as a native run)")
    sweep.add_argument("--connect-timeout", type=float, default=10.0,
                       help="seconds to reach the scheduler before giving up (exit 2)")
    sweep.add_argument("--worker-timeout", type=float, default=60.0,
                       help="seconds without any worker before giving up: at the start, "
                            "exit 2; mid-sweep, the runs not done fail")
    fmu_arguments(sweep)
    sweep.add_argument("--out", type=Path,
                       help="where the CSV, its identity file sweep_<study>.json and the figure "
                       "go (default: results)")
    add_options(sweep)
    sweep.set_defaults(func=cmd_sweep)
