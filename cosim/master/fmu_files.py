"""An FMU file checked before it is loaded, with words for each way it can be wrong: a path
that does not exist, a file that is not a zip, a zip that is not an FMU, a broken
modelDescription.xml, an FMI version the master does not drive, no interface it can run,
no binary for this platform.
"""

from __future__ import annotations

import re
import zipfile
from pathlib import Path

from fmpy import platform, platform_tuple, read_model_description, sharedLibraryExtension
from fmpy.model_description import ModelDescription, ValidationError
from lxml import etree

from .errors import UserError, did_you_mean

_NOT_AN_FMU = "(an FMU is a zip file holding a modelDescription.xml)"


def label(filename: str | Path, role: str | None = None) -> str:
    """'the plant FMU build/FingerPlant.fmu', or 'the FMU ...' without a role."""
    return f"the {role} FMU {filename}" if role else f"the FMU {filename}"


def read_description(filename: str | Path, role: str | None = None) -> ModelDescription:
    """The FMU's modelDescription, read and validated; UserError naming the file (and the
    role it was given for) when the file is missing, not an FMU or its description broken."""
    path = Path(filename)
    what = label(filename, role)
    if not path.exists():
        raise UserError(f"{what} does not exist{_nearby(path)}")
    if path.is_dir():
        raise UserError(f"{what} is a folder, not an FMU file {_NOT_AN_FMU}")
    if not zipfile.is_zipfile(path):
        raise UserError(f"{what} is not an FMU: it is not a zip file {_NOT_AN_FMU}")
    with zipfile.ZipFile(path) as zf:
        if "modelDescription.xml" not in zf.namelist():
            raise UserError(f"{what} is a zip file but not an FMU: it holds no "
                            "modelDescription.xml")
    try:
        md = read_model_description(str(path))
    except etree.XMLSyntaxError as exc:
        line, column = exc.position
        said = re.sub(r", line \d+, column \d+$", "", exc.msg)  # the position is said once
        raise UserError(f"{what}: its modelDescription.xml is not well-formed XML at line "
                        f"{line}, column {column} ({said})") from None
    except ValidationError as exc:
        problems = "; ".join(str(p) for p in exc.problems[:3])
        raise UserError(f"{what}: its modelDescription.xml breaks the FMI schema: "
                        f"{problems}") from None
    except Exception as exc:  # noqa: BLE001 - fmpy raises plain Exception for what it refuses
        raise UserError(f"{what}: its modelDescription.xml cannot be read: {exc}") from None
    if not md.fmiVersion.startswith(("2.", "3.")):
        raise UserError(f"{what} is an FMI {md.fmiVersion} FMU; the master runs FMI 2.0 and 3.0")
    return md


def _nearby(path: Path) -> str:
    """' (did you mean ...?)' among the FMUs in the same folder, or ''."""
    if not path.parent.is_dir():
        return f" (nor does its folder {path.parent})"
    return did_you_mean(str(path), [str(p) for p in path.parent.glob("*.fmu")])


def interface_of(md: ModelDescription, prefer: str, filename: str | Path = "",
                 role: str | None = None) -> str:
    """'cs' or 'me': the interface a slave uses for an FMU with modelDescription md (the
    preferred one when the FMU offers both); UserError when it offers neither."""
    if prefer not in ("cs", "me"):
        raise UserError(f"interface = {prefer!r} must be 'cs' (co-simulation) or 'me' "
                        "(Model Exchange)")
    offered = [k for k, spec in (("cs", md.coSimulation), ("me", md.modelExchange)) if spec]
    if not offered:
        raise UserError(f"{label(filename, role)} offers neither co-simulation nor Model "
                        "Exchange, and the master runs only those")
    return prefer if prefer in offered else offered[0]


def check_binary(md: ModelDescription, interface: str, filename: str | Path,
                 role: str | None = None) -> None:
    """UserError when the FMU holds no binary of its interface for this platform, naming
    the platforms it has binaries for."""
    spec = md.coSimulation if interface == "cs" else md.modelExchange
    folder = platform_tuple if md.fmiVersion.startswith("3") else platform
    wanted = f"binaries/{folder}/{spec.modelIdentifier}{sharedLibraryExtension}"
    with zipfile.ZipFile(filename) as zf:
        names = zf.namelist()
    if wanted in names:
        return
    others = sorted({n.split("/")[1] for n in names
                     if n.startswith("binaries/") and n.count("/") >= 2 and n.split("/")[2]})
    has = (f"it has binaries for {', '.join(others)} only" if others
           else "it holds no binaries at all")
    raise UserError(f"{label(filename, role)} has no binary for this platform ({folder}): "
                    f"{wanted} is missing; {has}")


def check_fmu(filename: str | Path, role: str | None = None, prefer: str = "cs"
              ) -> tuple[ModelDescription, str]:
    """The modelDescription and the interface the master would run the FMU with, every
    check of this module passed."""
    md = read_description(filename, role)
    interface = interface_of(md, prefer, filename, role)
    check_binary(md, interface, filename, role)
    return md, interface
