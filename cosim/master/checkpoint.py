"""Checkpoints of a long run: what `Master.run` writes every N communication steps, and
reads back to continue a run that was stopped (killed, interrupted, a machine gone).

A checkpoint holds the step the run continues from, each FMU's serialized FMU state
(fmi2GetFMUstate + fmi2SerializeFMUstate, FMI 3.0's fmi3GetFMUState +
fmi3SerializeFMUState), the recorder's position (rows, bytes of the CSV and the .npy, the
last row) and the run's identity: each FMU's GUID or instantiation token, the SHA-256 of
its file, its FMI version and interface, the step size, start and stop time, scheme,
start values, recorded columns, output interval, and what the caller adds (the project's
version, the scenario). Nothing else is carried from one step to the next: every
communication point reads all the outputs it sets or records again.

The file is `MAGIC`, a line with the SHA-256 of the rest, and the rest as JSON (the states
in base64). It is written atomically: a temporary file in the same folder, flushed and
fsync'ed, renamed over the old checkpoint (os.replace), the folder fsync'ed; a process
killed at any moment leaves the previous checkpoint or the new one, never a mix.
"""

from __future__ import annotations

import base64
import binascii
import hashlib
import json
import os
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

from .errors import UserError
from .fmi2 import Slave
from .recording import RecorderPosition

MAGIC = b"cosim checkpoint\n"
FORMAT = 1  # the layout of the JSON below MAGIC; another one is refused in words
SUFFIX = ".checkpoint"


@dataclass(frozen=True)
class Checkpointing:
    """How a run checkpoints: into `path` every `every` communication steps; `about` is the
    caller's part of the run's identity (compared on resume), `options` the caller's
    options of the run as JSON data (kept, not compared: the command line's, to resume
    with no option given again); `resume`: continue from the checkpoint at `path`."""

    path: Path
    every: int
    about: Mapping[str, object] = field(default_factory=dict)
    options: Mapping[str, object] = field(default_factory=dict)
    resume: bool = False


@dataclass(frozen=True)
class Checkpoint:
    """One checkpoint: the run continues at communication step `step` (its states are
    those after step - 1); `finished`: the run reached its stop time (no states)."""

    identity: Mapping[str, object]
    step: int
    finished: bool
    position: RecorderPosition
    states: Mapping[str, bytes]
    every: int
    options: Mapping[str, object] = field(default_factory=dict)


def file_digest(path: str | Path) -> str:
    """The SHA-256 of a file, in hex."""
    digest = hashlib.sha256()
    with Path(path).open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def check_capable(slaves: Mapping[str, Slave]) -> None:
    """UserError naming the FMU and the missing capability when a slave's FMU state cannot
    be serialized (checkpoints need every slave's)."""
    for name, s in slaves.items():
        missing = s.missing_state_capability()
        if missing:
            raise UserError(f"checkpoints need every FMU's serialized FMU state: the {name} FMU "
                            f"{s.filename} cannot give it: {missing}")


def run_identity(slaves: Mapping[str, Slave], *, step_size: float, start_time: float,
                 stop_time: float, scheme: str, record: Sequence[tuple[str, str]],
                 start_values: Mapping[str, Mapping[str, object]], output_interval: int,
                 about: Mapping[str, object]) -> dict[str, object]:
    """What makes a run this run, as JSON data (a resumed run's must be equal)."""
    fmus = {name: {"FMI version": s.fmi, "interface": s.interface,
                   "GUID": str(s.md.guid if s.fmi.startswith("2") else s.md.instantiationToken),
                   "SHA-256": file_digest(s.filename)}
            for name, s in slaves.items()}
    identity = {"FMUs": fmus, "step size": step_size, "start time": start_time,
                "stop time": stop_time, "scheme": scheme,
                "recorded columns": [f"{s}.{v}" for s, v in record],
                "output interval": output_interval,
                "start values": {name: dict(start_values.get(name, {})) for name in slaves},
                **about}
    return json.loads(json.dumps(identity, default=repr))


def _leaves(data: object, prefix: str = "") -> dict[str, str]:
    """Flattened JSON data: 'FMUs plant GUID' -> its JSON text."""
    if isinstance(data, Mapping):
        out: dict[str, str] = {}
        for key, value in data.items():
            out.update(_leaves(value, f"{prefix} {key}".strip()))
        return out
    return {prefix: json.dumps(data)}


def differences(saved: Mapping[str, object], now: Mapping[str, object]) -> list[str]:
    """What differs between two identities, one phrase each: 'stop time: 50.0 in the
    checkpoint, 10.0 now'."""
    old, new = _leaves(saved), _leaves(now)
    return [f"{key}: {old.get(key, '(none)')} in the checkpoint, {new.get(key, '(none)')} now"
            for key in sorted(set(old) | set(new), key=lambda k: (k not in old, k))
            if old.get(key) != new.get(key)]


def check_identity(path: Path, cp: Checkpoint, now: Mapping[str, object]) -> None:
    """UserError saying what differs when the checkpoint is of another run."""
    diff = differences(cp.identity, now)
    if diff:
        raise UserError(f"cannot resume from {path}: it was written by another run ("
                        + "; ".join(diff) + ")")


def write_checkpoint(path: str | Path, cp: Checkpoint) -> None:
    """Write `cp` to `path` atomically (see the module's docstring)."""
    body = {"format": FORMAT, "identity": cp.identity, "step": cp.step,
            "finished": cp.finished, "position": asdict(cp.position),
            "states": {name: base64.b64encode(data).decode("ascii")
                       for name, data in cp.states.items()},
            "every": cp.every, "options": cp.options}
    payload = json.dumps(body, indent=1).encode("utf-8")
    digest = hashlib.sha256(payload).hexdigest().encode("ascii")
    write_atomically(Path(path), MAGIC + b"sha256 " + digest + b"\n" + payload)


def write_atomically(path: Path, data: bytes) -> None:
    """`data` into `path` through `path`.tmp: write, flush, fsync, rename, fsync the folder."""
    tmp = path.with_name(path.name + ".tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    folder = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(folder)
    finally:
        os.close(folder)


def read_checkpoint(path: str | Path) -> Checkpoint:
    """The checkpoint in `path`; UserError in words for a file that is not one, is damaged
    (truncated, changed) or of another format."""
    path = Path(path)
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise UserError(f"{path}: there is no checkpoint there (the run was not started with "
                        "--checkpoint-every, or in another folder)") from None
    if not raw.startswith(MAGIC):
        raise UserError(f"{path} is not a checkpoint of cosim run (it does not begin with "
                        f"{MAGIC.decode().strip()!r})")
    line, _, payload = raw[len(MAGIC):].partition(b"\n")
    damaged = (f"{path} is damaged: its {len(raw)} bytes do not match the checksum written "
               "with them (truncated or changed after it was written)")
    if line != b"sha256 " + hashlib.sha256(payload).hexdigest().encode("ascii"):
        raise UserError(damaged)
    try:
        body = json.loads(payload)
        if body.get("format") != FORMAT:
            raise UserError(f"{path} is a checkpoint of format {body.get('format')!r}; this "
                            f"cosim reads format {FORMAT}")
        return Checkpoint(body["identity"], int(body["step"]), bool(body["finished"]),
                          RecorderPosition(**body["position"]),
                          {name: base64.b64decode(text, validate=True)
                           for name, text in body["states"].items()},
                          int(body["every"]), dict(body["options"]))
    except (ValueError, KeyError, TypeError, AttributeError, binascii.Error) as exc:
        if isinstance(exc, UserError):
            raise
        raise UserError(damaged) from None
