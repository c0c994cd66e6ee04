"""`cosim run --checkpoint-every N` and `--resume OUT`: the two options, the run's options
kept in its checkpoints, and taken back from them when a run is resumed."""

from __future__ import annotations

import argparse
from collections.abc import Mapping
from pathlib import Path

from cosim.master.checkpoint import SUFFIX, read_checkpoint
from cosim.master.errors import UserError

NOT_KEPT = ("func", "resume")  # options that are not the run's own


def add_options(run: argparse.ArgumentParser) -> None:
    """`cosim run`'s --checkpoint-every and --resume."""
    run.add_argument("--checkpoint-every", type=int, metavar="N",
                     help="every N communication steps, write a checkpoint of the run (each "
                     "FMU's serialized FMU state and the rows' position) to "
                     "OUT/<scenario>_law<law>.checkpoint, so that --resume OUT continues it")
    run.add_argument("--resume", type=Path, metavar="OUT",
                     help="continue the run whose --out folder is OUT from its last checkpoint, "
                     "with the run's own options (kept in the checkpoint; an option given "
                     "again replaces the kept one, and a setup that differs is refused); a run "
                     "that had finished says so and does nothing")


def saved_options(args: argparse.Namespace) -> dict[str, object]:
    """The run's options as JSON data, for its checkpoints (paths as {"path": text})."""
    return {key: {"path": str(value)} if isinstance(value, Path) else value
            for key, value in vars(args).items() if key not in NOT_KEPT}


def _restored(saved: Mapping[str, object]) -> dict[str, object]:
    return {key: Path(value["path"]) if isinstance(value, dict) and set(value) == {"path"}
            else value for key, value in saved.items()}


def resumed_options(args: argparse.Namespace, defaults: argparse.Namespace
                    ) -> argparse.Namespace:
    """The options of a `cosim run`: as given, or with --resume OUT, the run's own options
    from OUT's latest checkpoint, replaced by the ones given again (those that differ from
    `defaults`, the options of a bare `cosim run`); --out is OUT. UserError in words for
    a folder without a checkpoint, --ssp, --out naming another folder, N < 1."""
    if args.checkpoint_every is not None and args.checkpoint_every < 1:
        raise UserError(f"--checkpoint-every = {args.checkpoint_every!r} must be a whole number "
                        "of communication steps >= 1")
    if args.ssp is not None and (args.checkpoint_every is not None or args.resume is not None):
        raise UserError(f"--ssp {args.ssp}: an SSP package's run has no checkpoints "
                        "(--checkpoint-every, --resume are for the scenarios' runs)")
    if args.resume is None:
        return args
    folder = args.resume
    if args.out != defaults.out and args.out != folder:
        raise UserError(f"--resume {folder} writes into {folder}: --out {args.out} names "
                        "another folder")
    if not folder.is_dir():
        raise UserError(f"--resume {folder}: there is no such folder (give the --out folder "
                        "of the run to resume)")
    found = sorted(folder.glob(f"*{SUFFIX}"), key=lambda p: p.stat().st_mtime)
    if not found:
        raise UserError(f"--resume {folder}: the folder holds no checkpoint (*{SUFFIX}): the "
                        "run was not started with --checkpoint-every, or wrote elsewhere")
    kept = _restored(read_checkpoint(found[-1]).options)
    given = {key: value for key, value in vars(args).items()
             if key not in NOT_KEPT and value != getattr(defaults, key, None)}
    merged = argparse.Namespace(**{**vars(args), **kept, **given})
    merged.out, merged.resume, merged.func = folder, folder, args.func
    return merged
