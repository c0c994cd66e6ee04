"""`cosim params`: every parameter of the plant and the controller FMU, with its value,
unit, bounds, description and where the default comes from, as a table, CSV or JSON."""

from __future__ import annotations

import argparse
import contextlib
import csv
import io
import json
import math
import sys
from dataclasses import asdict

from cosim.build.fmus import ensure_fmus
from cosim.cli.common import add_command, fmu_arguments
from cosim.master.connections import CONTROLLER, PLANT
from cosim.studies.params import Parameter, fmu_parameters, in_degrees

FIELDS = ("role", "fmu", "name", "type", "start", "unit", "min", "max", "valid", "variability",
          "description", "source")
COLUMNS = (("name", 0), ("value", 0), ("unit", 0), ("min", 0), ("max", 0), ("valid", 0),
           ("description", 0), ("source", 0))


def _bound(value: float | None) -> str:
    return "-" if value is None else f"{value:g}"


def _value(p: Parameter) -> str:
    if isinstance(p.start, bool):
        return "true" if p.start else "false"
    if isinstance(p.start, float):
        return f"{p.start!r}{in_degrees(p.start, p.unit)}"
    return "-" if p.start is None else str(p.start)


def _valid_and_description(p: Parameter) -> tuple[str, str]:
    """The rule, and the description; codes ('1 = ..., 2 = ...') as '1, 2' in the rule
    and their meaning after the description."""
    if p.valid is None:
        return "-", p.description
    if " = " not in p.valid:
        return p.valid, p.description
    codes = [part.split(" = ")[0] for part in p.valid.split(", ") if " = " in part]
    return ", ".join(codes), f"{p.description} ({p.valid})"


def format_parameters(params: list[Parameter]) -> str:
    """A table per FMU: name, value (start; angles in degrees too), unit, min, max, the
    contract's rule, description, source."""
    lines: list[str] = []
    for fmu in dict.fromkeys((p.role, p.fmu) for p in params):
        rows = [p for p in params if (p.role, p.fmu) == fmu]
        cells = [(p.name, _value(p), p.unit or "-", _bound(p.min), _bound(p.max),
                  *_valid_and_description(p), p.source) for p in rows]
        widths = [max([w, len(title), *(len(c[i]) for c in cells)])
                  for i, (title, w) in enumerate(COLUMNS)]
        widths[-1] = 0  # the last column is not padded
        head = "  ".join(f"{t:<{w}}" for (t, _), w in zip(COLUMNS, widths)).rstrip()
        lines += ["", f"{fmu[0]}: {fmu[1]} ({len(rows)} parameters)", head, "-" * len(head)]
        lines += ["  ".join(f"{c:<{w}}" for c, w in zip(cell, widths)).rstrip()
                  for cell in cells]
    return "\n".join(lines[1:])


def _jsonable(p: Parameter) -> dict:
    out = asdict(p)
    for key in ("start", "min", "max"):
        if isinstance(out[key], float) and not math.isfinite(out[key]):
            out[key] = repr(out[key])  # JSON has no inf: 'inf'
    return out


def render(params: list[Parameter], fmt: str) -> str:
    """The parameters as 'table', 'csv' or 'json' text."""
    if fmt == "json":
        return json.dumps([_jsonable(p) for p in params], indent=2)
    if fmt == "csv":
        buf = io.StringIO()
        writer = csv.DictWriter(buf, fieldnames=FIELDS, lineterminator="\n")
        writer.writeheader()
        writer.writerows(asdict(p) for p in params)
        return buf.getvalue().rstrip("\n")
    return format_parameters(params)


def cmd_params(args: argparse.Namespace) -> int:
    """`cosim params`: list both FMUs' parameters."""
    with contextlib.redirect_stdout(sys.stderr):  # 'building ...' is not the listing
        plant, controller = ensure_fmus(args.plant, args.controller, args.build_dir, args.fmi)
    params = fmu_parameters(PLANT, plant) + fmu_parameters(CONTROLLER, controller)
    print(render(params, args.format))
    return 0


def add(sub) -> None:
    """`cosim params`' options."""
    p = add_command(sub, "params", help="list the parameters of the plant and the controller",
                    description="Every parameter of both FMUs: name, start value (angles in "
                    "degrees too), unit, min and max, the contract's strict bound or codes, "
                    "description, and where the default comes from ('paper, Section IV', "
                    "'assumed: ...'; 'FMU' for an FMU of another contract: what its "
                    "modelDescription says). Names without a role in `cosim run --set "
                    "NAME=VALUE` set every FMU that lists the name.")
    fmu_arguments(p, settable=False,
                  build_dir_help="where default FMUs are built if missing or out of date")
    p.add_argument("--format", choices=["table", "csv", "json"], default="table",
                   help="table for reading, csv or json for tools")
    p.set_defaults(func=cmd_params)
