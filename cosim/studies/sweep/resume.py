"""Resuming a sweep: its identity (what makes its rows these rows), kept in a JSON file
beside its CSV from the start, the rows already written read back, the runs still to do,
and the CSV written again as rows arrive (`RowJournal`), so that a sweep stopped in any
way (its process killed, its scheduler lost, Ctrl-C) leaves a folder it resumes from.

The files of a sweep of study S in its folder OUT: `sweep_S.json` (`identity_path`,
written atomically before any run starts), `sweep_S.csv` (`csv_path`, written atomically,
whole, at most every `JOURNAL_SECONDS` as rows arrive, and at the end) and `sweep_S.png`.
A run is done when its row is in the CSV and is the run's own outcome; a row the client
wrote for a run that did not finish (`UNFINISHED_WORDS`: not run, lost with the
scheduler, no worker left, its workers dead, cancelled) is run again.
"""

from __future__ import annotations

import csv
import json
import math
import re
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

from cosim.master.checkpoint import write_atomically
from cosim.master.errors import UserError
from cosim.master.fmu_files import read_description

from .report import RowLines, write_rows
from .specs import FIELDS, NOT_RUN, RunSpec
from .worker import FmuFile

FORMAT = 1  # the layout of the identity file; another one is refused in words
JOURNAL_SECONDS = 0.5  # at most this long between two writes of the CSV as rows arrive
# How the message of a row the client wrote for a run that did not finish begins (the
# words of collect.py and specs.NOT_RUN's rows): such a run is run again on resume
UNFINISHED_WORDS = ("not run: ", "lost ", "no worker on ", "the sweep stopped: ",
                    "cancelled: ", "KilledWorker: ")
_INTEGER = re.compile(r"-?\d+")


def csv_path(out: Path, study: str) -> Path:
    """The CSV of a sweep of `study` in its folder `out`."""
    return Path(out) / f"sweep_{study}.csv"


def identity_path(out: Path, study: str) -> Path:
    """The identity file of a sweep of `study` in its folder `out`."""
    return Path(out) / f"sweep_{study}.json"


def fmu_identity(path: Path, role: str) -> dict[str, str]:
    """An FMU as a sweep's identity holds it: its file, GUID (FMI 3.0: instantiation
    token) and SHA-256."""
    md = read_description(path, role)
    token = md.guid if md.fmiVersion.startswith("2") else md.instantiationToken
    return {"file": str(Path(path).resolve()), "GUID": str(token),
            "SHA-256": FmuFile.read(path).digest}


def write_identity(path: Path, identity: Mapping[str, object],
                   options: Mapping[str, object]) -> None:
    """The identity file (atomically): the identity, and the options that made it (to
    resume with none given again)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    body = {"format": FORMAT, "identity": identity, "options": options}
    write_atomically(path, (json.dumps(body, indent=1) + "\n").encode("utf-8"))


def read_identity(path: Path) -> tuple[dict[str, object], dict[str, object]]:
    """(identity, options) of the identity file at `path`; UserError in words for a file
    that is missing, damaged or of another format."""
    try:
        body = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise UserError(f"{path}: there is no sweep identity there (the sweep was not run "
                        "by this cosim, or wrote into another folder)") from None
    except (ValueError, UnicodeDecodeError):
        raise UserError(f"{path} is damaged: it is not the JSON a sweep writes") from None
    if not isinstance(body, dict) or body.get("format") != FORMAT or \
            not isinstance(body.get("identity"), dict) or not isinstance(body.get("options"), dict):
        raise UserError(f"{path} is not a sweep identity of format {FORMAT} (this cosim reads "
                        f"format {FORMAT}; the file has {body.get('format')!r})"
                        if isinstance(body, dict) else f"{path} is not a sweep identity")
    return body["identity"], body["options"]


def differences(then: Mapping[str, object], now: Mapping[str, object],
                prefix: str = "") -> list[str]:
    """One line per entry of the identity that differs: 'seed: 1 when the sweep started,
    2 now'. An FMU's file may move; its GUID and SHA-256 may not."""
    lines = []
    for key in [*then, *(k for k in now if k not in then)]:
        a, b = then.get(key), now.get(key)
        if key == "file" or a == b:
            continue
        if isinstance(a, Mapping) and isinstance(b, Mapping):
            lines += differences(a, b, f"{prefix}{key} ")
        else:
            lines.append(f"{prefix}{key}: {_text(a)} when the sweep started, {_text(b)} now")
    return lines


def _text(value: object) -> str:
    return "none" if value is None else json.dumps(value) if not isinstance(value, str) \
        else value


def unfinished(row: Mapping[str, object]) -> bool:
    """Whether a row is not a run's own outcome (the run is done again on resume)."""
    return row.get("status") == NOT_RUN or str(row.get("message") or "").startswith(
        UNFINISHED_WORDS)


def read_rows(path: Path) -> list[dict[str, object]]:
    """The rows of a sweep's CSV as the sweep had them (numbers as numbers: Python's repr
    reads back to the same float; an empty cell of a figure is None, of a parameter
    absent); [] when there is no CSV. UserError for a file that is not a sweep's CSV."""
    if not path.is_file():
        return []
    with path.open(newline="", encoding="utf-8") as f:
        reader = csv.DictReader(f)
        header = reader.fieldnames or []
        if header[:1] != ["run"] or not set(FIELDS) <= set(header):
            raise UserError(f"{path} is not a sweep's CSV (its header is "
                            f"{','.join(header) or 'empty'}; a sweep's begins with run and "
                            f"has {', '.join(FIELDS[1:])})")
        return [_row(path, n, raw) for n, raw in enumerate(reader, start=2)]


def _row(path: Path, line: int, raw: Mapping[str, str | None]) -> dict[str, object]:
    row: dict[str, object] = {}
    for key, text in raw.items():
        if key is None or text is None:
            raise UserError(f"{path}, line {line}: {len(raw)} cells where the header has "
                            f"{len([k for k in raw if k is not None])}")
        if key in ("status", "message"):
            row[key] = text
        elif text == "":
            if key in FIELDS:
                row[key] = None
        else:
            row[key] = _number(path, line, key, text)
    return row


def _number(path: Path, line: int, key: str, text: str) -> int | float:
    try:
        value = int(text) if _INTEGER.fullmatch(text) else float(text)
    except ValueError:
        raise UserError(f"{path}, line {line}: {key} = {text!r} is not a number") from None
    if key == "run" and not isinstance(value, int):
        raise UserError(f"{path}, line {line}: run = {text!r} is not a run number")
    return value


def split_runs(path: Path, specs: Sequence[RunSpec], rows: list[dict[str, object]]
               ) -> tuple[list[dict[str, object]], list[RunSpec]]:
    """(the rows of the runs done, the specs of the runs still to do) of a sweep whose CSV
    at `path` held `rows`; UserError when a row is not one of these runs (another sweep's
    CSV), or a run has two rows."""
    by_index = {s.index: s for s in specs}
    done: dict[int, dict[str, object]] = {}
    for row in rows:
        run = row["run"]
        spec = by_index.get(run)  # type: ignore[arg-type]
        if spec is None:
            raise UserError(f"{path}: run {run} is not a run of this sweep (it has "
                            f"{len(specs)} runs, 0 to {len(specs) - 1})")
        _check_parameters(path, spec, row)
        if run in done:
            raise UserError(f"{path}: run {run} has two rows")
        if not unfinished(row):
            done[run] = row  # type: ignore[index]
    todo = [s for s in specs if s.index not in done]
    return [done[i] for i in sorted(done)], todo


def _check_parameters(path: Path, spec: RunSpec, row: Mapping[str, object]) -> None:
    """UserError when a row's parameters are not its run's."""
    given = {k: v for k, v in row.items() if k not in FIELDS}
    mine = dict(spec.controller)
    for name in sorted(set(given) | set(mine)):
        a, b = given.get(name), mine.get(name)
        same = a == b or (isinstance(a, float) and isinstance(b, float)
                          and math.isnan(a) and math.isnan(b))
        if not same:
            raise UserError(f"{path}: run {spec.index} has {name} = {_text(a)} where this "
                            f"sweep's run {spec.index} has {name} = {_text(b)} (the CSV is "
                            "another sweep's)")


def merged(kept: Sequence[dict], new: Sequence[dict]) -> list[dict]:
    """Every row once, in run order: the new ones over the kept ones."""
    by_run = {r["run"]: r for r in kept}
    by_run.update({r["run"]: r for r in new})
    return [by_run[k] for k in sorted(by_run)]


class RowJournal:
    """The sweep's CSV written again, whole and atomically, as rows arrive: the rows kept
    from before and those that arrived, at most every JOURNAL_SECONDS (`add`), all of
    them on `flush`, and the sweep's last rows (`replace`). A process killed at any moment
    leaves the last CSV written. `prologue()` is called once, before the first CSV is
    written (a new sweep's identity file), so that a sweep that never starts writes
    nothing."""

    def __init__(self, path: Path, kept: Sequence[dict], seconds: float = JOURNAL_SECONDS,
                 prologue: Callable[[], None] | None = None):
        self.path = path
        self.rows = {r["run"]: r for r in kept}
        self.seconds = seconds
        self.prologue = prologue
        self.written = -math.inf
        self.dirty = False
        self.lines = RowLines()  # each row formatted once, not at every write

    def add(self, rows: Sequence[dict]) -> None:
        """Rows that arrived; the CSV written if the last write is JOURNAL_SECONDS old."""
        self.rows.update({r["run"]: r for r in rows})
        self.dirty = True
        if time.monotonic() - self.written >= self.seconds:
            self.flush()

    def flush(self) -> None:
        """The CSV with every row so far, in run order."""
        if not self.dirty:
            return
        if self.prologue is not None:
            self.prologue()
            self.prologue = None
        write_rows([self.rows[k] for k in sorted(self.rows)], self.path, self.lines)
        self.written = time.monotonic()
        self.dirty = False

    @property
    def wrote(self) -> bool:
        """Whether it has written the CSV (of this sweep's rows) yet."""
        return self.written > -math.inf

    def replace(self, rows: Sequence[dict]) -> None:
        """The CSV of exactly `rows` (the sweep's every row, at its end)."""
        self.rows = {r["run"]: r for r in rows}
        self.dirty = True
        self.flush()
