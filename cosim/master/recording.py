"""Recording of co-simulation results: typed rows streamed to disk in chunks.

A run's rows are a numpy structured array: `time` (float64), then one field per recorded
variable, float64 for Real, int32 for Integer and Enumeration, bool for Boolean. The
master's FMI calls leave each communication point's values in staging arrays (one per
type); the recorder copies the recorded entries into a bounded buffer of `chunk_rows`
rows, and each full buffer (or a partial one, when at a multiple of 256 rows the last
write is more than FLUSH_SECONDS old) goes to disk as

- `.npy`: the rows as they are in memory, after a header that is rewritten at every
  chunk, so the file is at every moment a valid array of all rows written so far
  (`numpy.load(path, mmap_mode="r")` maps it, nothing is parsed). Chosen over HDF5 and
  Parquet because it needs nothing but numpy, appends by plain writes and maps back as
  the same structured array; h5py or pyarrow would add a dependency and a copy on read.
- CSV: the same text fmpy's `fmpy.util.write_csv` writes for the same array (quoted
  header, each value as `str`, which for floats is the shortest text that reads back
  exactly), by one writer, chunk by chunk. fmpy's function writes a whole array to a
  fresh file and formats value by value, so it cannot append a run as it goes.

A run that ends in a failure still closes the recorder, so every row recorded is on
disk; a process that dies loses at most the rows since the last write. Results that fit
in `memory_bytes` are also kept in memory (`data` is then an ordinary array); longer
ones are handed back as a read-only memory map of the `.npy` file (a temporary one,
unlinked once mapped, when no path was given), so memory stays flat however long the
run.

A run resumed from a checkpoint (cosim.master.checkpoint) opens its recorder at the
checkpoint's position: both files are checked against it (sizes, the last row), cut back to
its rows and appended from there, and the rows kept go to memory and the observers again.

Within `size_guard(limit, decide)` (the command line's big-run rule), a recorder whose
files would exceed `limit` bytes calls `decide` with its `SizeEstimate` before it opens
anything; `decide` refuses by raising `RecordingRefused`, and nothing is written.
"""

from __future__ import annotations

import os
import shutil
import tempfile
import time as _time
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from contextvars import ContextVar
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import UserError

CHUNK_ROWS = 4096  # rows buffered before a write
FLUSH_SECONDS = 1.0  # a partial buffer is written when older than this
MEMORY_BYTES = 8 * 2**20  # results up to this size are also kept in memory
WARN_BYTES = 100 * 2**20  # the command line says where results above this size go
REFUSE_BYTES = 10**9  # 1 GB: the command line asks before a run records more (size_guard)
READ_ROWS = 65536  # rows per read when a file is read back in chunks

_DTYPE = {"Real": np.float64, "Integer": np.int32, "Boolean": np.bool_}
# Longest text of one value in the CSV: repr of a float64 is at most 24 characters
# ("-2.2250738585072014e-308"), an int32 11, a bool 5 ("False"); plus the separator.
_CSV_MAX = {"Real": 25, "Integer": 12, "Boolean": 6}
_HEADER_ROOM = 20  # digits kept for the row count in the .npy header (any uint64)
_MAX_HEADER = 2**24  # numpy refuses headers above 10000 characters unless told (many columns)


def row_dtype(columns: Sequence[str], kinds: Sequence[str]) -> np.dtype:
    """The structured dtype of rows: time, then one field per column of its kind."""
    if len(columns) != len(kinds):
        raise ValueError(f"{len(columns)} columns for {len(kinds)} kinds")
    names = ["time", *columns]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ValueError(f"columns recorded twice (or named 'time'): {', '.join(dup)}")
    for name, kind in zip(columns, kinds):
        if kind not in _DTYPE:
            raise ValueError(f"{name}: kind {kind!r} must be one of {sorted(_DTYPE)}")
    return np.dtype([("time", np.float64), *((n, _DTYPE[k]) for n, k in zip(columns, kinds))])


def expected_sizes(dtype: np.dtype, rows: int) -> tuple[int, int]:
    """(.npy bytes exactly, CSV bytes at most) of `rows` rows."""
    npy = len(_npy_header(dtype, 0)) + rows * dtype.itemsize
    kinds = [next(k for k, t in _DTYPE.items() if np.dtype(t) == dtype[n]) for n in dtype.names]
    head = len(_csv_header(dtype.names))
    return npy, head + rows * sum(_CSV_MAX[k] for k in kinds)


def _fmt_bytes(n: float) -> str:
    for unit in ("B", "kB", "MB", "GB", "TB"):
        if n < 1000 or unit == "TB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1000
    raise AssertionError  # not reached


# --- the size check before a run -----------------------------------------------------------

@dataclass(frozen=True)
class SizeEstimate:
    """What a recorder is about to write: `rows` rows of `columns` columns (time included),
    `fixed_bytes` of headers plus `row_bytes` per row (the .npy's exactly, the CSV's at most,
    of the files it has), and those words ('N rows of M columns will write ... to PATH')."""

    rows: int
    columns: int
    fixed_bytes: int
    row_bytes: int
    text: str

    @property
    def total(self) -> int:
        """Bytes of all files at most."""
        return self.fixed_bytes + self.rows * self.row_bytes


class RecordingRefused(ValueError):
    """A run stopped before it wrote anything, for the size of what it would record."""


_GUARD: ContextVar[tuple[int, Callable[[SizeEstimate], None]] | None] = \
    ContextVar("recording_size_guard", default=None)


@contextmanager
def size_guard(limit: int, decide: Callable[[SizeEstimate], None]) -> Iterator[None]:
    """Within the block, a recorder about to write more than `limit` bytes first calls
    decide(estimate), which raises (RecordingRefused) to refuse before any file is opened."""
    token = _GUARD.set((limit, decide))
    try:
        yield
    finally:
        _GUARD.reset(token)


def fitting_interval(estimate: SizeEstimate, output_interval: int, limit: int) -> int | None:
    """The smallest output interval whose rows fit in `limit` bytes, for the run that records
    `estimate.rows` rows at `output_interval` (None if not even two rows fit). A run of n
    steps at interval N records ceil(n/N) + 1 rows (every N-th point and the last, as the
    master counts them); n is at most (rows - 1) * output_interval."""
    room = (limit - estimate.fixed_bytes) // max(estimate.row_bytes, 1)
    if room < 2:
        return None
    steps = (estimate.rows - 1) * output_interval
    return max(1, -(-steps // (room - 1)))


def rows_at(estimate: SizeEstimate, output_interval: int, new_interval: int) -> int:
    """Rows the run of `estimate` (at output_interval) records at new_interval, at most."""
    steps = (estimate.rows - 1) * output_interval
    return -(-steps // new_interval) + 1


def fmt_bytes(n: float) -> str:
    """Bytes in words: '512 B', '12.8 GB'."""
    return _fmt_bytes(n)


# --- the two file formats -----------------------------------------------------------------

def _npy_header(dtype: np.dtype, rows: int) -> bytes:
    """A version 1.0 (or 2.0 if long) .npy header, padded to the same length for any
    row count, so it can be rewritten in place as rows are appended."""
    descr = np.lib.format.dtype_to_descr(dtype)
    def header(count: str) -> str:
        return "{'descr': " + repr(descr) + ", 'fortran_order': False, 'shape': (" + count + ",), }"

    text = header(str(rows))
    room = len(header("9" * _HEADER_ROOM))
    for magic, size in ((b"\x93NUMPY\x01\x00", 2), (b"\x93NUMPY\x02\x00", 4)):
        total = len(magic) + size + room + 1
        total += -total % 64  # numpy aligns the data to 64 bytes
        length = total - len(magic) - size
        if size == 2 and length > 0xFFFF:
            continue
        body = text.encode("latin1").ljust(length - 1) + b"\n"
        return magic + length.to_bytes(size, "little") + body
    raise AssertionError  # not reached: version 2.0 holds any header


def _csv_header(names: Sequence[str], units: Mapping[str, str] | None = None) -> str:
    """The quoted header; a column with a unit is named 'NAME [UNIT]' (time in s)."""
    units = units or {}
    return ",".join(f'"{n} [{units[n]}]"' if units.get(n) else f'"{n}"' for n in names) + "\n"


def _csv_text(chunk: np.ndarray) -> str:
    """Rows as fmpy's write_csv formats them (str of each value; repr of a Python float
    is the same text as str of a numpy float64)."""
    return "".join([",".join(map(repr, row)) + "\n" for row in chunk.tolist()])


@dataclass(frozen=True)
class RecorderPosition:
    """Where a recorder's files stand (a checkpoint's part): `rows` rows written, the .npy's
    and the CSV's sizes in bytes (None: no CSV), the last row's bytes in hex."""

    rows: int
    npy_bytes: int
    csv_bytes: int | None
    last_row: str


def _cannot_resume(path: Path, why: str) -> UserError:
    return UserError(f"cannot resume: {path} {why} (the file was changed, shortened or "
                     "written again by another run since the checkpoint)")


class _NpyFile:
    """A .npy file of one structured dtype, appended chunk by chunk (or, at a checkpoint's
    position, cut back to its rows and appended from there)."""

    def __init__(self, path: Path, dtype: np.dtype,
                 resume: RecorderPosition | None = None) -> None:
        self.path = path
        self.dtype = dtype
        self.rows = 0
        self.header = len(_npy_header(dtype, 0))
        self.last = b""
        if resume is not None:
            self._reopen(resume)
            return
        self._f = path.open("wb")
        self._f.write(_npy_header(dtype, 0))
        self._f.flush()

    def _reopen(self, at: RecorderPosition) -> None:
        """Check the file against the checkpoint's position, cut it there, append from there."""
        try:
            dtype, rows, offset = npy_layout(self.path)
        except (OSError, ValueError) as exc:
            raise _cannot_resume(self.path, f"cannot be read as the run's rows ({exc})") from None
        if dtype != self.dtype or offset != self.header:
            raise _cannot_resume(self.path, "holds rows of other columns")
        if offset + rows * dtype.itemsize < at.npy_bytes or self.path.stat().st_size < at.npy_bytes:
            raise _cannot_resume(self.path, f"has {rows} rows, the checkpoint {at.rows}")
        self._f = self.path.open("r+b")
        if at.rows:
            self._f.seek(at.npy_bytes - dtype.itemsize)
            if self._f.read(dtype.itemsize).hex() != at.last_row:
                self._f.close()
                raise _cannot_resume(self.path, f"differs from the checkpoint in row {at.rows}")
        self._f.truncate(at.npy_bytes)
        self.rows, self.last = at.rows, bytes.fromhex(at.last_row)
        self._f.seek(0)
        self._f.write(_npy_header(self.dtype, self.rows))
        self._f.seek(0, os.SEEK_END)
        self._f.flush()

    def append(self, chunk: np.ndarray) -> None:
        data = chunk.tobytes()
        self._f.write(data)
        self.rows += len(chunk)
        self.last = data[-self.dtype.itemsize:]
        self._f.seek(0)
        self._f.write(_npy_header(self.dtype, self.rows))
        self._f.seek(0, os.SEEK_END)
        self._f.flush()

    @property
    def size(self) -> int:
        """Bytes of the file: the header and the rows."""
        return self.header + self.rows * self.dtype.itemsize

    def sync(self) -> None:
        """Everything written on the disk (os.fsync)."""
        self._f.flush()
        os.fsync(self._f.fileno())

    def close(self) -> None:
        self._f.close()


class _CsvFile:
    """A CSV file written as fmpy's write_csv writes it, chunk by chunk (or, at a
    checkpoint's position, cut back to its rows and appended from there: `last` is then
    the checkpoint's last row, checked against the file's last line)."""

    def __init__(self, path: Path, names: Sequence[str],
                 units: Mapping[str, str] | None = None,
                 resume: tuple[RecorderPosition, np.ndarray] | None = None) -> None:
        self.path = path
        if resume is not None:
            self._reopen(*resume)
            return
        self._f = path.open("w", newline="")
        self._f.write(_csv_header(names, units))
        self._f.flush()

    def _reopen(self, at: RecorderPosition, last: np.ndarray) -> None:
        """Check the file's last line at the checkpoint's position, cut it there."""
        if at.csv_bytes is None:
            raise _cannot_resume(self.path, "was not written by the run of the checkpoint")
        size = at.csv_bytes
        try:
            have = self.path.stat().st_size
        except OSError as exc:
            raise _cannot_resume(self.path, f"cannot be read ({exc.strerror})") from None
        if have < size:
            raise _cannot_resume(self.path, f"has {have} bytes, the checkpoint's rows {size}")
        line = _csv_text(last).encode()
        with self.path.open("rb") as f:
            f.seek(max(0, size - len(line)))
            if len(last) and f.read(len(line)) != line:
                raise _cannot_resume(self.path, f"differs from the checkpoint in row {at.rows}")
        os.truncate(self.path, size)
        self._f = self.path.open("a", newline="")

    def append(self, chunk: np.ndarray) -> None:
        self._f.write(_csv_text(chunk))
        self._f.flush()

    @property
    def size(self) -> int:
        """Bytes of the file, as flushed."""
        self._f.flush()
        return os.fstat(self._f.fileno()).st_size

    def sync(self) -> None:
        """Everything written on the disk (os.fsync)."""
        self._f.flush()
        os.fsync(self._f.fileno())

    def close(self) -> None:
        self._f.close()


def write_csv(path: str | Path, data: np.ndarray, units: Mapping[str, str] | None = None) -> Path:
    """A whole structured array as CSV, the same text a recorder streams (units: column ->
    unit, written into the header)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    f = _CsvFile(path, data.dtype.names, units)
    try:
        for start in range(0, len(data), READ_ROWS):
            f.append(data[start:start + READ_ROWS])
    finally:
        f.close()
    return path


def npy_layout(path: str | Path) -> tuple[np.dtype, int, int]:
    """(dtype, rows, data offset) of a 1-D .npy file, read from its header only."""
    with Path(path).open("rb") as f:
        version = np.lib.format.read_magic(f)
        if version == (1, 0):
            shape, fortran, dtype = np.lib.format.read_array_header_1_0(f, _MAX_HEADER)
        else:
            shape, fortran, dtype = np.lib.format.read_array_header_2_0(f, _MAX_HEADER)
        offset = f.tell()
    if len(shape) != 1 or fortran:
        raise ValueError(f"{path}: not a 1-D array of rows (shape {shape})")
    return dtype, shape[0], offset


def read_chunks(path: str | Path, rows: int = READ_ROWS) -> Iterator[np.ndarray]:
    """The rows of a .npy file, `rows` at a time, read into fresh arrays (not mapped:
    memory stays at one chunk however large the file)."""
    dtype, total, offset = npy_layout(path)
    with Path(path).open("rb") as f:
        f.seek(offset)
        for start in range(0, total, rows):
            yield np.fromfile(f, dtype=dtype, count=min(rows, total - start))


# --- the recorder ---------------------------------------------------------------------------

class Recorder:
    """Rows of one run (time first), streamed to CSV and .npy files as they come.

    `columns` names the recorded values in the order of the master's record; `csv` and
    `npy` are the files (either may be None). `observers` are called with each chunk
    of rows (a structured array) after it is written, e.g. to compute metrics on the fly.
    A result above `warn_bytes` (None: never) is announced through `say` before the run.
    """

    def __init__(self, columns: Sequence[str], csv: str | Path | None = None,
                 npy: str | Path | None = None, *, memory_bytes: int = MEMORY_BYTES,
                 chunk_rows: int = CHUNK_ROWS,
                 observers: Sequence[Callable[[np.ndarray], None]] = (),
                 warn_bytes: int | None = None, say: Callable[[str], None] = print,
                 units: Mapping[str, str] | None = None,
                 stale: Sequence[str | Path] = ()) -> None:
        """units: column -> unit for the CSV header ('plant.theta1 [rad]'); stale: files
        that describe rows these files replace (an earlier run's checkpoint), removed when
        the files are opened (not before: a run refused earlier leaves them)."""
        if chunk_rows < 1:
            raise ValueError(f"chunk_rows = {chunk_rows!r} must be >= 1")
        self.columns = ["time", *columns]
        self.units = dict(units or {})
        self.csv = Path(csv) if csv is not None else None
        self.npy = Path(npy) if npy is not None else None
        self.memory_bytes = memory_bytes
        self.chunk_rows = chunk_rows
        self.observers = list(observers)
        self.warn_bytes = warn_bytes
        self._say = say
        self.dtype: np.dtype | None = None
        self.in_memory = True
        self._rows = 0
        self._data: np.ndarray | None = None
        self._full: np.ndarray | None = None
        self._files: list[_NpyFile | _CsvFile] = []
        self._npy_file: _NpyFile | None = None
        self._temporary = False
        self._finish: Callable[[], None] | None = None
        self._stale = [Path(p) for p in stale]

    def open(self, kinds: Sequence[str], staging: Mapping[str, np.ndarray],
             indices: Sequence[int], expected_rows: int,
             resume: RecorderPosition | None = None) -> Callable[[float], None]:
        """Start a run: column j is staging[kinds[j]][indices[j]] at each recorded point
        (entry 0 of the Real staging array is the time). Returns record(t).

        `resume`: continue a run from a checkpoint's position: the files are checked and
        cut back to its rows (UserError in words if they do not hold them), the rows kept
        are handed to the observers (read back from the .npy) and to memory, and the next
        rows follow them."""
        if self._finish is not None or self.dtype is not None:
            raise RuntimeError("a recorder records one run")
        self.dtype = row_dtype(self.columns[1:], kinds)
        self._start(expected_rows, resume)
        cap = max(1, min(self.chunk_rows, expected_rows))
        parts = self._blocks(kinds, staging, indices, cap)
        (real_block, real_st, real_idx, _, _), others = parts[0], parts[1:]
        other_copies = [(block, st, idx) for block, st, idx, _, _ in others]
        i = 0
        last_write = _time.perf_counter()

        def write(n: int) -> None:
            nonlocal last_write
            if n:
                chunk = np.empty(n, self.dtype)
                for block, _, _, fields, kind in parts:
                    for col, name in enumerate(fields):
                        chunk[name] = block[:n, col] != 0 if kind == "Boolean" else block[:n, col]
                self._append(chunk)
            last_write = _time.perf_counter()

        def record(t: float) -> None:
            nonlocal i
            real_st[0] = t
            real_block[i] = real_st[real_idx]
            for block, st, idx in other_copies:
                block[i] = st[idx]
            i += 1
            if i == cap or (not i & 255 and _time.perf_counter() - last_write > FLUSH_SECONDS):
                write(i)
                i = 0

        def finish() -> None:
            nonlocal i
            n, i = i, 0
            write(n)

        self._finish = finish
        return record

    def _append(self, chunk: np.ndarray) -> None:
        """Rows to the files, to memory and to the observers."""
        for f in self._files:
            f.append(chunk)
        if self._full is not None:
            self._full[self._rows:self._rows + len(chunk)] = chunk
        self._rows += len(chunk)
        for observer in self.observers:
            observer(chunk)

    def append_rows(self, chunk: np.ndarray) -> None:
        """Whole rows of the run's dtype, recorded after the rows buffered (for a loop that
        fills rows itself: cosim.master.compiled); the chunk is the recorder's from then on."""
        if self._finish is None or chunk.dtype != self.dtype:
            raise ValueError(f"rows of dtype {chunk.dtype} for a recorder "
                             + (f"of rows of dtype {self.dtype}" if self._finish else "not open"))
        self._finish()
        if len(chunk):
            self._append(chunk)

    def position(self) -> RecorderPosition:
        """Write the rows still buffered, fsync the files and say where they stand (for a
        checkpoint; the run goes on). Needs the .npy file."""
        if self._finish is None or self._npy_file is None or self._temporary:
            raise RuntimeError("a checkpoint needs an open recorder with a .npy file")
        self._finish()
        for f in self._files:
            f.sync()
        csv = next((f for f in self._files if isinstance(f, _CsvFile)), None)
        return RecorderPosition(self._rows, self._npy_file.size,
                                csv.size if csv is not None else None,
                                self._npy_file.last.hex())

    def _start(self, expected_rows: int, resume: RecorderPosition | None = None) -> None:
        """Where the rows go: the files (a temporary .npy for a long run without one, which
        comes back as a map), and memory for a short run; the size check (size_guard) and
        the size warning first."""
        guard = _GUARD.get()
        if guard is not None and (est := self.estimate(expected_rows)) and est.total > guard[0]:
            guard[1](est)  # raises to refuse: nothing opened yet
        self.in_memory = expected_rows * self.dtype.itemsize <= self.memory_bytes
        if not self.in_memory and self.npy is None:  # long runs come back as a file map
            fd, name = tempfile.mkstemp(prefix="cosim_rows_", suffix=".npy")
            os.close(fd)
            self.npy, self._temporary = Path(name), True
        if self.warn_bytes is not None:
            self._warn(expected_rows)
        for path in (self.csv, self.npy):
            if path is not None:
                path.parent.mkdir(parents=True, exist_ok=True)
        if resume is None:
            for path in self._stale:
                path.unlink(missing_ok=True)
        if resume is not None and (self.npy is None or self._temporary):
            raise RuntimeError("a run resumes from its .npy file: the recorder has none")
        if self.npy is not None:
            self._npy_file = _NpyFile(self.npy, self.dtype, resume)
            self._files.append(self._npy_file)
        if self.csv is not None:
            last = np.frombuffer(bytes.fromhex(resume.last_row), self.dtype) \
                if resume is not None else None
            self._files.append(_CsvFile(self.csv, self.columns, self.units,
                                        (resume, last) if resume is not None else None))
        if self.in_memory:
            self._full = np.empty(expected_rows, self.dtype)
        if resume is not None:
            self._replay(resume.rows)

    def _replay(self, rows: int) -> None:
        """The rows a resumed run keeps, read back from the .npy, into memory and through
        the observers, as if they had just been recorded."""
        for chunk in read_chunks(self.npy):
            chunk = chunk[:rows - self._rows]
            if self._full is not None:
                self._full[self._rows:self._rows + len(chunk)] = chunk
            self._rows += len(chunk)
            for observer in self.observers:
                observer(chunk)

    def _blocks(self, kinds: Sequence[str], staging: Mapping[str, np.ndarray],
                indices: Sequence[int], cap: int) -> list[tuple]:
        """Per kind with columns (Real always: time): (block of cap rows, staging array,
        index array into it, field names, kind), Real first."""
        parts = []
        for kind in _DTYPE:
            cols = [j for j, k in enumerate(kinds) if k == kind]
            if kind == "Real":
                st = staging["Real"]
                idx = np.array([0, *(indices[j] for j in cols)], dtype=np.intp)
                fields = ["time", *(self.columns[j + 1] for j in cols)]
            elif cols:
                st = staging[kind]
                idx = np.array([indices[j] for j in cols], dtype=np.intp)
                fields = [self.columns[j + 1] for j in cols]
            else:
                continue
            block = np.empty((cap, len(idx)), dtype=st.dtype)
            parts.append((block, st, idx, fields, kind))
        return parts

    def estimate(self, rows: int) -> SizeEstimate | None:
        """What `rows` rows would write to this recorder's files (None: it has none)."""
        if self.dtype is None:
            raise RuntimeError("the recorder was not opened: its columns' types are not known")
        files = [(f, path) for f, path in (("npy", self.npy), ("csv", self.csv)) if path]
        if not files:
            return None
        fixed, one = expected_sizes(self.dtype, 0), expected_sizes(self.dtype, 1)
        sizes = {"npy": (fixed[0], one[0] - fixed[0]), "csv": (fixed[1], one[1] - fixed[1])}
        parts = []
        for f, path in files:
            size = sizes[f][0] + rows * sizes[f][1]
            parts.append(f"{_fmt_bytes(size)} to {path}" if f == "npy"
                         else f"up to {_fmt_bytes(size)} to {path}")
        return SizeEstimate(rows, len(self.columns), sum(sizes[f][0] for f, _ in files),
                            sum(sizes[f][1] for f, _ in files),
                            f"{rows} rows of {len(self.columns)} columns will write "
                            + " and ".join(parts))

    def _warn(self, rows: int) -> None:
        est = self.estimate(rows)
        if est is None or est.total <= self.warn_bytes:
            return
        where = (self.npy or self.csv).parent
        where.mkdir(parents=True, exist_ok=True)
        free = shutil.disk_usage(where).free
        self._say(est.text + f" ({_fmt_bytes(free)} free there"
                  + (", not enough)" if est.total > free else ")"))

    def close(self) -> None:
        """Write the rows still buffered, close the files, and make `data`."""
        if self._finish is not None:
            finish, self._finish = self._finish, None
            try:
                finish()
            finally:
                for f in self._files:
                    f.close()
                self._files = []
        if self._data is None and self.dtype is not None:
            if self.in_memory:
                self._data = self._full[:self._rows]
            elif self._rows == 0:
                self._data = np.empty(0, self.dtype)
            else:
                self._data = np.load(self.npy, mmap_mode="r", max_header_size=_MAX_HEADER)
            if self._temporary:
                os.unlink(self.npy)  # the map keeps the pages; the name goes
                self.npy = None

    # --- results --------------------------------------------------------------------------

    @property
    def data(self) -> np.ndarray:
        """All rows as a structured array: in memory for a short run, a read-only memory
        map of the .npy file for a long one. Available once the run has ended."""
        if self._data is None:
            if self.dtype is None:
                raise RuntimeError("nothing recorded: the recorder was not opened")
            raise RuntimeError("the run has not ended: rows are available after close()")
        return self._data

    @property
    def rows(self) -> np.ndarray:
        """The same as `data`."""
        return self.data

    def __len__(self) -> int:
        return self._rows

    def column(self, name: str) -> list:
        """All recorded values of one column, as Python numbers (`data[name]` is the
        array; prefer it for long runs)."""
        if name not in self.columns:
            raise KeyError(f"no column '{name}' (recorded: {', '.join(self.columns)})")
        return self.data[name].tolist()

    def chunks(self, rows: int = READ_ROWS) -> Iterator[np.ndarray]:
        """The rows `rows` at a time: slices of the data in memory, or reads of the file
        (not through the map, so memory stays at one chunk)."""
        if self.in_memory or self.npy is None:
            data = self.data
            for start in range(0, len(data), rows):
                yield data[start:start + rows]
        else:
            yield from read_chunks(self.npy, rows)

