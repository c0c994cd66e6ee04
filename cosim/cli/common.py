"""What the `cosim` subcommands share: the law choices, the FMU options (--plant,
--controller, --build-dir, --set, --fmi), the --set and --e-max checks, the help format."""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from cosim.master.connections import CONTROLLER, fmu_name
from cosim.master.errors import UserError, check_positive
from cosim.studies.scenarios import UNLIMITED_VOLTAGE
from fmu_src import model

LAWS = [int(code) for code in model.Law]

LAW_HELP = f"control law: {model.describe_codes(model.Law)}"

DEFAULT_BUILD = Path("build")


def fmu_sets(args: argparse.Namespace, plant: Path, controller: Path,
          name_map: dict | None = None) -> dict[str, dict]:
    """The --set values, checked against the FMUs; the controller's Ts follows --step-size
    unless --set gives it."""
    from fmpy import read_model_description

    from cosim.studies.overrides import check_sets

    sets = check_sets(args.set, {"plant": plant, "controller": controller}, name_map)
    step = getattr(args, "step_size", None)
    if step is not None and "Ts" not in sets["controller"]:
        names = {v.name for v in read_model_description(str(controller)).modelVariables}
        ts = fmu_name(name_map or {}, CONTROLLER, "Ts")
        if ts in names:
            sets["controller"]["Ts"] = step
    return sets


def check_out(path: Path) -> None:
    """UserError naming the --out folder when it is a file, lies under a file or cannot be
    written to; nothing is made (the run makes it when it writes its first file, so that a
    run that cannot start leaves no empty folder)."""
    if path.exists() and not path.is_dir():
        raise UserError(f"--out {path} is a file, not a folder")
    above = path
    while not above.exists() and above != above.parent:
        above = above.parent
    if not above.is_dir():
        raise UserError(f"--out {path}: the folder cannot be made ({above} is a file)")
    if not os.access(above, os.W_OK):
        raise UserError(f"--out {path}: the folder cannot be written to ({above}: permission "
                        "denied)")


def make_out(path: Path) -> None:
    """Make the --out folder, once every other check has passed; UserError naming it when
    it is a file or cannot be made or written to."""
    check_out(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"--out {path}: the folder cannot be made ({exc.strerror})") from None


def check_e_max(e_max: float | None) -> None:
    check_positive("--e-max", e_max)


def e_max_for(law: int, e_max: float | None, say=print) -> float | None:
    """The paper's law 1 runs as written, with no voltage limit, unless --e-max gives one;
    the same rule for run and export-ssp."""
    if e_max is None and law == model.LAW_PAPER:
        say(f"law 1 is the paper's eq. (31) as written: no voltage limit (E_max = "
            f"{UNLIMITED_VOLTAGE:g} V); pass --e-max to limit it")
        return UNLIMITED_VOLTAGE
    return e_max


BUILD_DIR_HELP = ("where default FMUs are built if missing or out of date, and the monolithic "
                  "references are cached")


def fmu_arguments(p: argparse.ArgumentParser, settable: bool = True,
                  build_dir_help: str = BUILD_DIR_HELP) -> None:
    """--plant, --controller, --build-dir, --set (when `settable`) and --fmi, shared by the
    subcommands that load FMUs."""
    p.add_argument("--plant", type=Path, help="plant FMU (default: build/FingerPlant.fmu)")
    p.add_argument("--controller", type=Path,
                   help="controller FMU (default: build/BacksteppingController.fmu)")
    p.add_argument("--build-dir", type=Path, default=DEFAULT_BUILD, help=build_dir_help)
    if settable:
        _set_argument(p)
    p.add_argument("--fmi", choices=["2", "3"], default="2",
                   help="FMI version of the default FMUs: 2 (FingerPlant.fmu, ...) or 3 "
                        "(FingerPlant3.fmu, ...); given FMUs may be of either version")


def _set_argument(p: argparse.ArgumentParser) -> None:
    p.add_argument("--set", action="append", metavar="[ROLE.]NAME=VALUE",
                   help="a start value (repeatable, in order): m1=0.06 sets every FMU with that "
                   "parameter, the plant and the controller's model of it alike; plant.m1=0.06 "
                   "or controller.lambda=5 one FMU (a model mismatch for a plant parameter). "
                   "A Real may carry a unit: step_amplitude=30deg, omega1_start=90deg/s (deg, "
                   "deg/s, deg/s2, deg/s3 for rad, rad/s, ...), or a display unit of the FMU "
                   "(60g); without one, the FMU's unit (rad for angles). Checked against the "
                   "FMUs' modelDescriptions before anything runs; `cosim params` lists the names")


class Help(argparse.ArgumentDefaultsHelpFormatter):
    """--help shows each option's default (not when it has none)."""

    def _get_help_string(self, action: argparse.Action) -> str:
        if action.default is None or isinstance(action.default, bool):  # flags say it
            return action.help or ""
        return super()._get_help_string(action)


def add_command(sub, name: str, **kw) -> argparse.ArgumentParser:
    """A subcommand whose --help shows the defaults."""
    return sub.add_parser(name, formatter_class=Help, **kw)
