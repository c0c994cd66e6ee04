"""`cosim sweep --resume OUT` and the sweep's identity on the command line: the options
that make a sweep's rows (kept in OUT/sweep_<study>.json from its start, taken back on
resume), the identity compared on resume, and the rows kept and the runs still to do.

The options of the identity (`IDENTITY_OPTIONS`) have no default in the parser, so that
one given again on resume can be told from one left out: `fill_defaults` gives them
theirs. Where the sweep runs (--workers, --scheduler, --tls-*, the timeouts, the batch
size) is not part of it: a sweep resumes on any cluster.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from cosim.master.errors import UserError
from fmu_src.contract import DEFAULT_LAW

# The sweep's modules (and Dask with them) are imported when a sweep runs, not with the
# command line: every other command starts without them.
if TYPE_CHECKING:
    from cosim.studies.sweep.resume import RowJournal
    from cosim.studies.sweep.specs import RunSpec

# option -> its default, for the options whose values make the sweep's rows
IDENTITY_OPTIONS = {"study": "mismatch", "runs": None, "spread": None, "seed": 1,
                    "lambdas": None, "k1s": None, "scenario": "cubic", "law": int(DEFAULT_LAW),
                    "stop_time": 10.0, "set": None, "plant": None, "controller": None}
# the options of each study's own (the others are not kept)
STUDY_OPTIONS = {"mismatch": ("runs", "spread", "seed"), "oat": ("spread",),
                 "gains": ("lambdas", "k1s")}


def add_options(sweep: argparse.ArgumentParser) -> None:
    """`cosim sweep --resume OUT`."""
    sweep.add_argument("--resume", type=Path, metavar="OUT",
                       help="finish the sweep whose --out folder is OUT: its options and FMUs "
                       "from OUT/sweep_<study>.json (an option given again must be the "
                       "same), the rows already in its CSV kept, only the runs missing, "
                       "not run or lost run (on the cluster given now)")


DEFAULT_OUT = Path("results")


def fill_defaults(args: argparse.Namespace) -> None:
    """The identity options and --out, when not given (nor taken from a resumed sweep), get
    their defaults."""
    for name, default in IDENTITY_OPTIONS.items():
        if getattr(args, name) is None and default is not None:
            setattr(args, name, default)
    if args.out is None:
        args.out = DEFAULT_OUT


def restore_options(args: argparse.Namespace) -> tuple[dict[str, object], Path] | None:
    """With --resume OUT: the sweep's options from OUT's identity file, under those given
    again (--out becomes OUT); returns (its identity, its path). None without --resume.
    UserError for a folder that holds no sweep, or several and no --study."""
    from cosim.studies.sweep.resume import identity_path, read_identity

    if args.resume is None:
        return None
    folder = Path(args.resume)
    if args.out is not None and Path(args.out) != folder:
        raise UserError(f"--resume {folder} writes into {folder}: --out {args.out} names "
                        "another folder")
    if not folder.is_dir():
        raise UserError(f"--resume {folder}: there is no such folder (give the --out folder "
                        "of the sweep to resume)")
    path = identity_path(folder, args.study) if args.study else _the_one_sweep(folder)
    identity, options = read_identity(path)
    for name in IDENTITY_OPTIONS:
        if getattr(args, name) is None and options.get(name) is not None:
            value = options[name]
            setattr(args, name, Path(value) if name in ("plant", "controller") else value)
    args.out = folder
    return identity, path


def _the_one_sweep(folder: Path) -> Path:
    found = sorted(folder.glob("sweep_*.json"))
    if not found:
        raise UserError(f"--resume {folder}: the folder holds no sweep (no sweep_<study>.json: "
                        "the sweep was not run by this cosim, or wrote into another folder)")
    if len(found) > 1:
        studies = ", ".join(p.stem.removeprefix("sweep_") for p in found)
        raise UserError(f"--resume {folder}: the folder holds the sweeps {studies}: give "
                        "--study to say which")
    return found[0]


def saved_options(args: argparse.Namespace, plant: Path, controller: Path) -> dict[str, object]:
    """The identity options of this sweep as JSON data (another study's left out)."""
    others = {n for names in STUDY_OPTIONS.values() for n in names} - set(
        STUDY_OPTIONS[args.study])
    options = {name: getattr(args, name) for name in IDENTITY_OPTIONS if name not in others}
    options.update(plant=str(Path(plant).resolve()), controller=str(Path(controller).resolve()))
    return options


def sweep_identity(args: argparse.Namespace, grids: dict[str, list[float]],
                   fixed: dict[str, dict], plant: Path, controller: Path) -> dict[str, object]:
    """What makes this sweep's rows, as JSON data: the study and its own options, the
    scenario, law, stop time, the --set values, both FMUs (GUID, SHA-256), the project's
    version and sources."""
    from cosim.studies.sweep.resume import fmu_identity

    own = {"runs": args.runs, "spread": args.spread, "seed": args.seed, **grids}
    project = sweep_project()
    return {"study": args.study,
            **{name: own[name] for name in STUDY_OPTIONS[args.study]},
            "scenario": args.scenario, "law": args.law, "stop time [s]": args.stop_time,
            "start values (--set)": fixed,
            "plant FMU": fmu_identity(plant, "plant"),
            "controller FMU": fmu_identity(controller, "controller"),
            "project": {"fingerfmu": project["version"], "sources": project["sources"]}}


def sweep_project() -> dict[str, str]:
    """This process's version of the project, as the sweep's workers are checked against."""
    from cosim.studies.sweep.worker import project_fingerprint

    return project_fingerprint()


@dataclass(frozen=True)
class Start:
    """Where a sweep starts: its CSV's journal, the runs to do, and the rows kept from
    before (none for a new sweep)."""

    journal: RowJournal
    todo: list[RunSpec]
    kept: list[dict]

    def every(self, rows: list[dict]) -> list[dict]:
        """The rows kept and `rows` (of the runs done now), once each, in run order."""
        from cosim.studies.sweep.resume import merged

        return merged(self.kept, rows)


def start(args: argparse.Namespace, resumed: tuple[dict, Path] | None, specs: list[RunSpec],
          identity: dict[str, object], options: dict[str, object]) -> Start:
    """A new sweep: its journal, which, before it first writes the CSV, removes an old
    one and writes the identity file. A resumed one: its identity compared (UserError
    saying what differs), its rows read back."""
    from cosim.studies.sweep.resume import (
        RowJournal,
        csv_path,
        differences,
        identity_path,
        read_rows,
        split_runs,
        write_identity,
    )

    path = csv_path(args.out, args.study)
    if resumed is None:
        def prologue() -> None:  # an old CSV goes first: none of its rows passes for this
            path.unlink(missing_ok=True)  # sweep's, whenever the process is killed
            write_identity(identity_path(args.out, args.study), identity, options)

        return Start(RowJournal(path, [], prologue=prologue), list(specs), [])
    then, where = resumed
    lines = differences(then, identity)
    if lines:
        raise UserError(f"--resume {args.out}: this is not the sweep of {where}:\n  "
                        + "\n  ".join(lines)
                        + "\n(resume with the sweep's own FMUs, options and version of this "
                        "project, or start a new sweep with another --out)")
    kept, todo = split_runs(path, specs, read_rows(path))
    return Start(RowJournal(path, kept), todo, kept)
