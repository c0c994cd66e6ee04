"""The stepping loop in C: the Python loop's FMI calls, made by a small C library
(stepping_loop.c, shipped with the package) over chunks of communication points.

Once fmpy has loaded, instantiated and initialized the FMUs and the call plan is made, the
C loop takes the FMUs' function pointers and instances and, for each point, makes the
plan's gets and sets on the same staging arrays, writes a recorded point's row straight
into rows of the recorder's dtype (time t0 + k*h computed as Python computes it), and
steps every slave with the Python loop's arguments. It returns to Python at the loop's
next look (progress, checkpoint), at most every CHUNK_POINTS points and about every
CHUNK_SECONDS of wall time (the chunk's length follows the FMUs' speed), where Ctrl-C
(INTERRUPTED) is looked at, and at the first status above a warning, saying which call,
which point and which status: the slave then raises the Python loop's FMICallException
itself (Slave.fail), without a second call into the FMU.

The library is compiled at first use with cc (or gcc), cached under
$XDG_CACHE_HOME/fingerfmu (or ~/.cache/fingerfmu) by a digest of the source, the flags and
the compiler, written atomically. `loop`: "python", "compiled" (refused in words when the
C loop cannot run), "auto" (compiled when it can: co-simulation slaves of cosim's own
classes, a compiler); the environment variable COSIM_LOOP gives the default.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import shutil
import subprocess
import tempfile
import time as _time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Protocol

import numpy as np
from fmpy.fmi1 import FMICallException

from .errors import UserError
from .fmi2 import Slave
from .fmi3 import Slave3
from .interrupt import INTERRUPTED
from .plan import CallPlan, Get, Source
from .recording import FLUSH_SECONDS, Recorder

SOURCE = Path(__file__).with_name("stepping_loop.c")
LOOPS = ("python", "compiled", "auto")
ENV = "COSIM_LOOP"
CHUNK_POINTS = 2048  # communication points of one call into C at most
# wall time of one call into C that the chunk's length is kept near: Ctrl-C is looked at
# between two calls, so an FMU whose steps are slow gets short chunks (down to one point)
CHUNK_SECONDS = 0.05
# as the native FMUs' C_FLAGS (cosim.build.native): no fused multiply-add, so that
# t0 + k*h is rounded twice, as in Python
FLAGS = ("-std=c99", "-O2", "-ffp-contract=off", "-shared", "-fPIC")

_FLAVOR = {"2.0": 0, "3.0": 1}  # cl_call.flavor; FMI 3.0 Booleans: 2 (get), 3 (set)
_KIND = {"Real": 0, "Integer": 1, "Boolean": 2}
_NAMES = {"2.0": {"Real": "Real", "Integer": "Integer", "Boolean": "Boolean"},
          "3.0": {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean"}}
_WHERE_STEP = 2


class CCall(ctypes.Structure):
    """cl_call of stepping_loop.c: one get or set."""

    _fields_ = [("fn", ctypes.c_void_p), ("instance", ctypes.c_void_p),
                ("vrs", ctypes.c_void_p), ("n", ctypes.c_size_t), ("values", ctypes.c_void_p),
                ("buffer", ctypes.c_void_p), ("flavor", ctypes.c_int32),
                ("unused", ctypes.c_int32)]


class CStep(ctypes.Structure):
    """cl_step: one slave's doStep, with fmi3DoStep's out-arguments."""

    _fields_ = [("fn", ctypes.c_void_p), ("instance", ctypes.c_void_p),
                ("fmi", ctypes.c_int32), ("event", ctypes.c_bool), ("terminate", ctypes.c_bool),
                ("early", ctypes.c_bool), ("last", ctypes.c_double)]


class CColumn(ctypes.Structure):
    """cl_column: where a recorded value is in the staging arrays and in a row."""

    _fields_ = [("kind", ctypes.c_int32), ("index", ctypes.c_int32), ("offset", ctypes.c_int64)]


class CLoop(ctypes.Structure):
    """cl_loop: the run's calls, staging arrays, rows, and the first non-OK call."""

    _fields_ = [("t0", ctypes.c_double), ("h", ctypes.c_double), ("n", ctypes.c_int64),
                ("interval", ctypes.c_int64),
                ("exchange", ctypes.POINTER(CCall)), ("n_exchange", ctypes.c_int64),
                ("recording", ctypes.POINTER(CCall)), ("n_recording", ctypes.c_int64),
                ("steps", ctypes.POINTER(CStep)), ("n_steps", ctypes.c_int64),
                ("real", ctypes.c_void_p), ("integer", ctypes.c_void_p),
                ("boolean", ctypes.c_void_p),
                ("columns", ctypes.POINTER(CColumn)), ("n_columns", ctypes.c_int64),
                ("rows", ctypes.c_void_p), ("row_size", ctypes.c_int64),
                ("rows_used", ctypes.c_int64),
                ("k", ctypes.c_int64), ("where", ctypes.c_int32), ("index", ctypes.c_int32),
                ("status", ctypes.c_int32), ("unused", ctypes.c_int32)]


# --- the library: compiled once, cached ----------------------------------------------------

_LIBRARY: tuple[ctypes.CDLL | None, str] | None = None


def compiler() -> str | None:
    """The C compiler the native build uses: cc, else gcc (None: neither on PATH)."""
    return shutil.which("cc") or shutil.which("gcc")


def cache_dir() -> Path:
    """$XDG_CACHE_HOME/fingerfmu, or ~/.cache/fingerfmu."""
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "fingerfmu"


def _key(cc: str) -> str:
    """A digest of the source, the flags and the compiler (its resolved path, size, mtime)."""
    real = os.path.realpath(cc)
    st = os.stat(real)
    digest = hashlib.sha256(SOURCE.read_bytes())
    digest.update(repr((FLAGS, real, st.st_size, st.st_mtime_ns)).encode())
    return digest.hexdigest()[:20]


def _compile(cc: str, out: Path) -> None:
    """Compile the source to `out` through a temporary file in its folder and a rename, so
    that workers compiling at once each see a whole library or none."""
    out.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=out.stem + ".", suffix=".tmp.so", dir=out.parent)
    os.close(fd)
    try:
        proc = subprocess.run([cc, *FLAGS, "-o", tmp, str(SOURCE)], capture_output=True,
                              text=True, timeout=120)
        if proc.returncode != 0:
            raise RuntimeError(f"{cc} failed to compile {SOURCE.name}: {proc.stderr.strip()}")
        os.replace(tmp, out)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def library() -> tuple[ctypes.CDLL | None, str]:
    """The compiled loop (None when it cannot be had) and the words of where it is or why
    not; compiled at the first call of the process when not cached."""
    global _LIBRARY
    if _LIBRARY is None:
        _LIBRARY = _load()
    return _LIBRARY


def _load() -> tuple[ctypes.CDLL | None, str]:
    cc = compiler()
    if cc is None:
        return None, "no C compiler (cc or gcc) on PATH"
    try:
        path = cache_dir() / f"stepping_loop-{_key(cc)}.so"
        if not path.exists():
            _compile(cc, path)
        lib = ctypes.CDLL(str(path))
    except (OSError, RuntimeError, subprocess.SubprocessError) as exc:
        return None, f"the C loop could not be built or loaded: {exc}"
    for name in ("cl_head", "cl_steps"):
        f = getattr(lib, name)
        f.argtypes = [ctypes.POINTER(CLoop), ctypes.c_int64] + (
            [ctypes.c_int64] if name == "cl_steps" else [])
        f.restype = ctypes.c_int
    return lib, f"{path}, built with {cc}"


def loop_choice(loop: str | None) -> str:
    """The loop asked for: `loop`, else $COSIM_LOOP, else "auto" (ValueError naming a value
    that is none of LOOPS)."""
    chosen = loop if loop is not None else os.environ.get(ENV) or "auto"
    if chosen not in LOOPS:
        where = "loop" if loop is not None else ENV
        raise ValueError(f"{where} = {chosen!r} must be one of {', '.join(map(repr, LOOPS))}")
    return chosen


def unsupported(slaves: Mapping[str, object]) -> str | None:
    """Why the C loop cannot step these slaves (None: it can): a Model Exchange slave, a
    slave of another class, or one whose calls were replaced on the instance."""
    for name, s in slaves.items():
        if type(s) not in (Slave, Slave3):
            return f"the {name} slave is a {type(s).__name__}, which the C loop does not know"
        if s.interface != "cs":
            return f"the {name} slave runs as Model Exchange, integrated by the master in Python"
        replaced = sorted({"reader", "writer", "stepper", "fail"} & vars(s).keys())
        if replaced:
            return f"the {name} slave's {', '.join(replaced)} are replaced on the instance"
    return None


def loop_status(loop: str | None = None) -> str:
    """One line: which loop a run of co-simulation FMUs takes here, and why."""
    try:
        chosen = loop_choice(loop)
    except ValueError as exc:
        return f"stepping loop: Python ({exc})"
    if chosen == "python":
        return f"stepping loop: Python ({ENV}=python)"
    lib, words = library()
    if lib is None:
        return f"stepping loop: Python ({words})"
    return f"stepping loop: compiled C for co-simulation FMUs ({words}); Model Exchange in Python"


class SteppedRun(Protocol):
    """What the C loop reads of a run's master (cosim.master.loop.Master, which imports this
    module: hence a protocol, not that class)."""

    loop: str  # "python", "compiled" or "auto"
    t0: float  # start time [s]
    h: float  # communication step [s]
    n_steps: int

    @property
    def slaves(self) -> Mapping[str, Slave]: ...


def loop_library(master: SteppedRun, flag: object = INTERRUPTED) -> ctypes.CDLL | None:
    """The C loop's library for a run of `master` (a cosim.master.loop.Master), or None for
    the Python loop, as master.loop asks (UserError when "compiled" cannot be had). `flag`:
    the interrupt flag the master reads; the C loop knows the process's one (INTERRUPTED),
    looked at between chunks; another (a stand-in) is the Python loop's, read at every point."""
    if master.loop == "python":
        return None
    why = unsupported(master.slaves)
    if why is None and flag is not INTERRUPTED:
        why = "the interrupt flag is a stand-in, read at every point by the Python loop"
    lib, words = library() if why is None else (None, why)
    if lib is None and master.loop == "compiled":
        raise UserError(f"the compiled stepping loop cannot run: {words}")
    return lib


class ChunkRunner:
    """One run's loop in C (see the module's docstring); `run` stands for the Python loop."""

    def __init__(self, lib: ctypes.CDLL, master: SteppedRun, plan: CallPlan,
                 staging: Mapping[str, ctypes.Array], recorder: Recorder,
                 sources: Sequence[Source], output_interval: int) -> None:
        self._lib, self._recorder = lib, recorder
        self.t0, self.h, self.n = master.t0, master.h, master.n_steps
        slaves = master.slaves
        self._keep: list[object] = list(staging.values())  # what the C structs point into
        self._named = ([], [])  # per exchange and recording call: (slave, function name)
        exchange = self._calls(slaves, plan.exchange, staging, self._named[0])
        recording = self._calls(slaves, plan.recording, staging, self._named[1])
        self._stepped = list(slaves.values())
        steps = (CStep * max(1, len(self._stepped)))()
        for j, s in enumerate(self._stepped):
            name = f"fmi{s.fmi[0]}DoStep"
            steps[j] = CStep(_address(s, name), s.fmu.component, int(s.fmi[0]))
        self._steps = steps
        self._target = max(1, recorder.chunk_rows)
        # rows before a hand-over: fewer than target, plus a chunk's; never more than the run's
        rows = min(self._target + CHUNK_POINTS + 1, self.n // output_interval + 2)
        self._rows = np.zeros(rows, recorder.dtype)
        columns = self._columns(recorder, sources)
        loop = CLoop(self.t0, self.h, self.n, output_interval,
                     exchange, len(plan.exchange), recording, len(plan.recording),
                     steps, len(self._stepped),
                     *(ctypes.addressof(staging[k]) if k in staging else None
                       for k in ("Real", "Integer", "Boolean")),
                     columns, len(columns), self._rows.ctypes.data, recorder.dtype.itemsize, 0)
        self._loop, self._ref = loop, ctypes.byref(loop)
        self._handed = _time.perf_counter()

    def _calls(self, slaves: Mapping[str, Slave], ops: Sequence, staging: Mapping[str, ctypes.Array],
               named: list[tuple[Slave, str]]) -> ctypes.Array:
        """The C structs of the plan's calls `ops`, on the staging arrays."""
        calls = (CCall * max(1, len(ops)))()
        for j, op in enumerate(ops):
            s = slaves[op.slave]
            direction = "Get" if isinstance(op, Get) else "Set"
            name = f"fmi{s.fmi[0]}{direction}{_NAMES[s.fmi][op.kind]}"
            vrs = (ctypes.c_uint * len(op.vrs))(*op.vrs)
            flavor = _FLAVOR[s.fmi]
            buffer = None
            if s.fmi == "3.0" and op.kind == "Boolean":
                buffer = (ctypes.c_bool * len(op.vrs))()
                flavor = 2 if direction == "Get" else 3
                self._keep.append(buffer)
            self._keep.append(vrs)
            item = ctypes.sizeof(staging[op.kind]) // len(staging[op.kind])
            calls[j] = CCall(_address(s, name), s.fmu.component, ctypes.addressof(vrs),
                             len(op.vrs), ctypes.addressof(staging[op.kind]) + op.offset * item,
                             ctypes.addressof(buffer) if buffer is not None else None, flavor)
            named.append((s, name))
        self._keep.append(calls)
        return calls

    def _columns(self, recorder: Recorder, sources: Sequence[Source]) -> ctypes.Array:
        """Time (Real entry 0) and each recorded value: staging kind and index, row offset."""
        fields = recorder.dtype.fields
        where = [Source("Real", 0), *sources]
        columns = (CColumn * len(where))()
        for j, (name, src) in enumerate(zip(recorder.columns, where)):
            columns[j] = CColumn(_KIND[src.kind], src.index, fields[name][1])
        self._keep.append(columns)
        return columns

    def run(self, start: int, look: Callable[[int, float], int], interrupted: Callable[[], bool]
            ) -> tuple[int, float, FMICallException | str | None]:
        """The loop from point `start` (as Master's Python loop): the last point, its time and
        what stopped it (None: the end, "interrupted", or the failed call's FMICallException).
        `look` is the Python loop's _Looks: called after the steps of point look.next;
        `interrupted()` is asked after the head of each chunk's first point."""
        head, steps, ref, loop = self._lib.cl_head, self._lib.cl_steps, self._ref, self._loop
        n, t0, h, target = self.n, self.t0, self.h, self._target
        k = start
        span = 1  # points of the next chunk: doubled or halved to last about CHUNK_SECONDS
        try:
            while True:
                t = t0 + k * h
                if loop.rows_used >= target:
                    self._hand_over()
                if head(ref, k):
                    return self._failure()
                if k == n:
                    return k, t, None
                if interrupted():
                    return k, t, "interrupted"
                last = min(look.next, n - 1, k + span - 1)
                if loop.rows_used >= target or (
                        loop.rows_used and _time.perf_counter() - self._handed > FLUSH_SECONDS):
                    self._hand_over()
                began = _time.perf_counter()
                if steps(ref, k, last):
                    return self._failure()
                span = _next_span(span, last - k + 1, _time.perf_counter() - began)
                k = last
                if k == look.next:  # the rows on disk before a checkpoint
                    self._hand_over()
                    try:
                        look(k, t0 + k * h)
                    except FMICallException as exc:
                        return k, t0 + k * h, exc
                k += 1
        finally:
            self._hand_over()

    def _hand_over(self) -> None:
        """The rows the C loop wrote, to the recorder (a copy: the buffer is written again)."""
        used = self._loop.rows_used
        if used:
            self._recorder.append_rows(self._rows[:used].copy())
            self._loop.rows_used = 0
        self._handed = _time.perf_counter()

    def _failure(self) -> tuple[int, float, FMICallException]:
        """The failed call the C loop reported, raised by its slave as the Python loop's."""
        loop = self._loop
        k, status = loop.k, loop.status
        if loop.where == _WHERE_STEP:
            slave = self._stepped[loop.index]
            name = f"fmi{slave.fmi[0]}DoStep"
            if slave.fmi == "3.0":
                s = self._steps[loop.index]
                slave.last_step = (s.event, s.terminate, s.early, s.last)
        else:
            slave, name = self._named[loop.where][loop.index]
        try:
            slave.fail(name, status)
        except FMICallException as exc:
            return k, self.t0 + k * self.h, exc
        raise AssertionError(f"{name} of {slave.name}: fail returned")  # not reached


def _next_span(span: int, points: int, seconds: float) -> int:
    """The next chunk's length after one of `points` points that took `seconds`: doubled
    while a full chunk stays under half of CHUNK_SECONDS, halved when it took more than
    twice that, within 1 and CHUNK_POINTS."""
    if seconds > 2 * CHUNK_SECONDS:
        return max(1, span // 2)
    if points == span and seconds < CHUNK_SECONDS / 2:
        return min(CHUNK_POINTS, 2 * span)
    return span


def _address(slave: Slave, name: str) -> int:
    """The address of the FMU library's function `name`, looked up once per loaded FMU
    (kept in the slave's memo, which its close clears)."""
    addresses = slave.memo.setdefault("addresses", {})
    address = addresses.get(name)
    if address is None:
        address = addresses[name] = ctypes.cast(getattr(slave.fmu.dll, name),
                                                ctypes.c_void_p).value
    return address
