"""Stepping of FMI 2.0 co-simulation slaves with fmpy: instantiate, initialize, step (FMI 3.0
slaves: cosim.master.fmi3, mixed with FMI 2.0 ones as the FMUs are).

Time is t_k = t0 + k*h, computed, never accumulated. At each communication point the
connections are evaluated in the order their declared dependencies allow
(Gauss-Seidel: outputs without feedthrough first, then outputs that depend on inputs
set at that same point), then every slave steps to t_k + h. The Jacobi option reads all
outputs before setting any input, as a master that steps all FMUs at once does; it adds
one step of delay through a direct-feedthrough FMU.

With checkpoints (cosim.master.checkpoint) the run writes one every N steps, at the look
it takes now and then anyway (one integer comparison per step, with or without them), and
a resumed run starts at the checkpoint's step with the FMUs set to its states.
"""

from __future__ import annotations

import ctypes
import math
import time as _time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (
    fmi2Boolean,
    fmi2Integer,
    fmi2Real,
)

from .checkpoint import (
    Checkpoint,
    Checkpointing,
    check_capable,
    check_identity,
    read_checkpoint,
    run_identity,
    write_checkpoint,
)
from .compiled import ChunkRunner, loop_choice, loop_library
from .connections import Connection, evaluation_order
from .fmi2 import Slave, claim_fmi2_logger
from .interrupt import INTERRUPTED
from .plan import CallPlan, Get, Set, VarInfo, plan_calls
from .recording import Recorder, RecorderPosition

PROGRESS_STEPS = 2000  # communication steps between two looks at the clock
PROGRESS_EVERY = 5.0  # s of wall time between two progress reports


@dataclass
class RunResult:
    """What a co-simulation run produced."""

    recorder: Recorder
    status: str  # "ok", "failed", "interrupted"; "finished": resumed, nothing left to run
    message: str = ""
    wall_time: float = 0.0  # s
    steps: int = 0
    order: list[Connection] = field(default_factory=list)
    loop: str = "python"  # the stepping loop that ran: "python" or "compiled" (in C)


class Master:
    """Couples slaves through connections and steps them at t_k = t0 + k*h."""

    def __init__(
        self,
        slaves: dict[str, Slave],
        connections: list[Connection],
        step_size: float,
        start_time: float = 0.0,
        stop_time: float = 10.0,
        scheme: str = "gauss-seidel",
        loop: str | None = None,
    ) -> None:
        """loop: "python", "compiled" or "auto" (cosim.master.compiled; None: $COSIM_LOOP,
        else "auto")."""
        self.loop = loop_choice(loop)
        self._runner: ChunkRunner | None = None
        if not (step_size > 0.0 and math.isfinite(step_size)):
            raise ValueError(f"step_size = {step_size!r} must be > 0")
        if not (stop_time > start_time):
            raise ValueError(f"stop_time = {stop_time!r} must be > start_time = {start_time!r}")
        if scheme not in ("gauss-seidel", "jacobi"):
            raise ValueError(f"scheme = {scheme!r} must be 'gauss-seidel' or 'jacobi'")
        self.slaves = slaves
        self.h = step_size
        self.t0 = start_time
        self.tf = stop_time
        self.scheme = scheme
        n = round((stop_time - start_time) / step_size)
        if not math.isclose(start_time + n * step_size, stop_time, rel_tol=1e-9, abs_tol=1e-12):
            raise ValueError(
                f"stop_time - start_time = {stop_time - start_time!r} is not a multiple of "
                f"step_size = {step_size!r}"
            )
        self.n_steps = n
        self._layout = _layout(slaves, connections, scheme)
        self._vars, self._feed = self._layout.variables, self._layout.feedthrough
        self.order = list(self._layout.order)
        self._exchange = self._calls(self.plan({}))[0]

    def plan(self, record: Mapping[str, Sequence[str]]) -> CallPlan:
        """The call plan of a communication point recording `record` (see plan_calls),
        made once per layout (_Layout) and record."""
        key = tuple((s, tuple(vs)) for s, vs in record.items())
        plan = self._layout.plans.get(key)
        if plan is None:
            plan = plan_calls(self._vars, self._feed, self._layout.order, record, self.scheme)
            self._layout.plans[key] = plan
        return plan

    def _calls(self, plan: CallPlan, python: bool = True
               ) -> tuple[Callable[[], None], Callable[[], None], dict[str, ctypes.Array]]:
        """The plan's calls on staging arrays made once: the exchange, the extra gets of
        a recorded point, and the staging arrays by kind (`python` False: the staging
        arrays only, for the C loop, which makes the calls itself; the calls do nothing)."""
        ctype = {"Real": fmi2Real, "Integer": fmi2Integer, "Boolean": fmi2Boolean}
        staging = {kind: (ctype[kind] * n)() for kind, n in plan.sizes if n}
        if not python:
            return _nothing, _nothing, staging

        def view(kind: str, offset: int, n: int) -> ctypes.Array:
            return (ctype[kind] * n).from_buffer(staging[kind], offset * ctypes.sizeof(ctype[kind]))

        def made(op: Get | Set) -> Callable[[], None]:
            slave = self.slaves[op.slave]
            buf = view(op.kind, op.offset, len(op.vrs))
            return (slave.reader if isinstance(op, Get) else slave.writer)(op.kind, op.vrs, buf)

        calls = [made(op) for op in plan.exchange]
        extra = [made(op) for op in plan.recording]

        def exchange() -> None:
            for call in calls:
                call()

        def read_recorded() -> None:
            for call in extra:
                call()

        return exchange, read_recorded, staging

    def initialize(self, start_values: dict[str, dict[str, float | int | bool]]) -> None:
        """Set start values, enter initialization, exchange once, exit initialization."""
        claim_fmi2_logger()
        for name, s in self.slaves.items():
            with s.calling():
                s.setup_experiment(self.t0, self.tf)
                s.set_start_values(start_values.get(name, {}))
        for s in self.slaves.values():
            with s.calling():
                s.enter_initialization_mode()
        self._exchange()
        for s in self.slaves.values():
            with s.calling():
                s.fmu.exitInitializationMode()
            s.initialized = True
            s.after_initialization(self.t0)

    def recorded_rows(self, output_interval: int = 1) -> int:
        """Rows a full run records: every output_interval-th point and the last one."""
        return self.n_steps // output_interval + 1 + (1 if self.n_steps % output_interval else 0)

    def run(self, record: Mapping[str, Sequence[str]] | Sequence[tuple[str, str]],
            recorder: Recorder,
            start_values: dict[str, dict[str, float | int | bool]] | None = None,
            output_interval: int = 1,
            progress: Callable[[float, float], None] | None = None,
            checkpoint: Checkpointing | None = None) -> RunResult:
        """Initialize, step to stop_time and record every output_interval-th
        communication point (and the last); stop at the first non-OK status, or at the
        next point after an interrupt (cosim.master.interrupt: status "interrupted", rows kept).

        `record` is {slave: [variable, ...]} or [(slave, variable), ...], in the order of
        the recorder's columns. Names and types are checked before any FMI call.
        `progress(t, wall)` is called every PROGRESS_EVERY seconds of wall time.
        `checkpoint`: write a checkpoint every `checkpoint.every` steps and one when the run
        has finished, or resume from the one in `checkpoint.path` (cosim.master.checkpoint;
        status "finished" and nothing done if that run had finished)."""
        if not (isinstance(output_interval, int) and output_interval >= 1):
            raise ValueError(f"output_interval = {output_interval!r} must be an integer >= 1")
        pairs = self._pairs(record)
        if checkpoint is not None and recorder.npy is None:
            raise ValueError("checkpoints need the run's rows in a .npy file: the recorder "
                             "has none")
        saving = self._saving(checkpoint, pairs, start_values or {}, output_interval)
        resumed = saving.resumed if saving is not None else None
        if resumed is not None and resumed.finished:
            return RunResult(recorder, "finished", order=self.order, steps=resumed.step,
                             message=f"the run had finished at t = {self.tf:.6g} s "
                             f"({resumed.position.rows} rows): nothing to resume")
        calls = self._recording(pairs, recorder, output_interval,
                                resumed.position if resumed else None)
        result = self._stepping(calls, recorder, start_values or {}, output_interval,
                                progress, saving)
        if saving is not None and result.status == "ok":
            saving.finish(recorder, self.n_steps)
        return result

    def _stepping(self, calls: tuple[Callable[[], None], Callable[[float], None], list[Callable]],
                  recorder: Recorder, start_values: dict[str, dict[str, float | int | bool]],
                  output_interval: int, progress: Callable[[float, float], None] | None,
                  saving: _Saving | None) -> RunResult:
        """The run itself (see run): initialization (and the checkpoint's states), the loop
        (in C when _recording made a runner, cosim.master.compiled; else in Python)."""
        resumed = saving.resumed if saving is not None else None
        result = RunResult(recorder, "ok", order=self.order,
                           loop="compiled" if self._runner is not None else "python")
        wall = _time.perf_counter()
        k = start = resumed.step if resumed is not None else 0
        t = self.t0 + k * self.h
        phase = "initialization"
        look = _Looks(wall, progress, saving, start, recorder)
        try:
            self.initialize(start_values)
            if resumed is not None:
                phase = "restoring the checkpoint's FMU states"
                self._restore(resumed)
            phase = "stepping"
            k, t, stop = (self._runner.run(start, look, INTERRUPTED.is_set) if self._runner
                          is not None else self._python_steps(calls, start, output_interval, look))
            if isinstance(stop, FMICallException):
                raise stop
            if stop == "interrupted":
                result.status = "interrupted"
                result.message = (f"interrupted at t = {t:.6g} s of {self.tf:.6g} s: the rows "
                                  "up to there are kept")
            result.steps = k
        except FMICallException as exc:
            logs = "\n".join(m for m in (s.messages() for s in self.slaves.values()) if m)
            result.status = "failed"
            # the FMUs' own words first, then the call that reported it
            result.message = (f"{logs}\n" if logs else "") + f"({phase} stopped at t = {t:.6g} s: {exc})"
            result.steps = k
        finally:
            self._runner = None  # it holds the row buffer and the recorder: not past the run
            recorder.close()
            result.wall_time = _time.perf_counter() - wall
        return result

    def _python_steps(self, calls: tuple[Callable[[], None], Callable[[float], None],
                                         list[Callable]],
                      start: int, output_interval: int, look: _Looks
                      ) -> tuple[int, float, FMICallException | str | None]:
        """The loop in Python from point `start`: the last point, its time and what stopped
        it (None: the end, "interrupted", or the failed call's FMICallException)."""
        exchange, observe, steppers = calls
        n = self.n_steps
        interrupted = INTERRUPTED.is_set
        next_look = look.next
        k, t = start, self.t0 + start * self.h
        try:
            for k in range(start, n + 1):
                t = self.t0 + k * self.h
                exchange()
                if k % output_interval == 0 or k == n:
                    observe(t)
                if k == n:
                    break
                if interrupted():
                    return k, t, "interrupted"
                for step in steppers:
                    step(t, self.h)
                if k == next_look:  # now and then, not every step: the clock, a checkpoint
                    next_look = look(k, t)
        except FMICallException as exc:
            return k, t, exc
        return k, t, None

    @staticmethod
    def _pairs(record: Mapping[str, Sequence[str]] | Sequence[tuple[str, str]]
               ) -> list[tuple[str, str]]:
        """The recorded (slave, variable) pairs, in the recorder's column order."""
        return [(s, v) for s, vs in record.items() for v in vs] if isinstance(record, Mapping) \
            else [tuple(p) for p in record]

    def _saving(self, checkpoint: Checkpointing | None, pairs: list[tuple[str, str]],
                start_values: Mapping[str, Mapping[str, object]], output_interval: int
                ) -> _Saving | None:
        """The run's checkpoints (None: none): the FMUs checked for serializable states, the
        run's identity, and, to resume, the checkpoint read and checked against it."""
        if checkpoint is None:
            return None
        if not (isinstance(checkpoint.every, int) and checkpoint.every >= 1):
            raise ValueError(f"checkpoint every = {checkpoint.every!r} must be an integer >= 1")
        check_capable(self.slaves)
        identity = run_identity(self.slaves, step_size=self.h, start_time=self.t0,
                                stop_time=self.tf, scheme=self.scheme, record=pairs,
                                start_values=start_values, output_interval=output_interval,
                                about=checkpoint.about)
        resumed = None
        if checkpoint.resume:
            resumed = read_checkpoint(checkpoint.path)
            check_identity(checkpoint.path, resumed, identity)
        return _Saving(self, checkpoint, identity, resumed)

    def _restore(self, cp: Checkpoint) -> None:
        """Each slave set to the checkpoint's serialized FMU state."""
        for name, s in self.slaves.items():
            if name not in cp.states:
                raise ValueError(f"the checkpoint holds no FMU state of the {name} FMU")
            s.restore_state(cp.states[name])

    def _recording(self, pairs: list[tuple[str, str]], recorder: Recorder, output_interval: int,
                   resume: RecorderPosition | None = None
                   ) -> tuple[Callable[[], None], Callable[[float], None], list[Callable]]:
        """The exchange of a communication point; observe(t), which records one row (after
        the extra gets the plan makes at recorded points); the slaves' steppers (with the
        loop in C, self._runner, which makes the calls itself: calls that do nothing, no
        steppers). The recorder is opened last, once every call is made (at `resume`'s
        position if given)."""
        grouped: dict[str, list[str]] = {}
        for s, v in pairs:
            if s not in self.slaves:
                raise KeyError(f"record: no slave named '{s}' (variable {v!r})")
            grouped.setdefault(s, []).append(v)
        plan = self.plan(grouped)
        position = {p: j for j, p in enumerate((s, v) for s, vs in grouped.items() for v in vs)}
        sources = [plan.sources[position[p]] for p in pairs]
        if len(sources) != len(recorder.columns) - 1:
            raise ValueError(f"{len(sources)} recorded variables for {len(recorder.columns) - 1} "
                             f"recorder columns {recorder.columns[1:]}")
        lib = loop_library(self, INTERRUPTED)  # the C loop's, or None for the Python loop
        exchange, read_recorded, staging = self._calls(plan, python=lib is None)
        steppers = [s.stepper() for s in self.slaves.values()] if lib is None else []
        record_row = recorder.open(
            [src.kind for src in sources],
            {kind: np.ctypeslib.as_array(buf) for kind, buf in staging.items()},
            [src.index for src in sources], self.recorded_rows(output_interval), resume)
        self._runner = None if lib is None else ChunkRunner(lib, self, plan, staging, recorder,
                                                            sources, output_interval)
        if not plan.recording:
            return exchange, record_row, steppers

        def observe(t: float) -> None:
            read_recorded()
            record_row(t)

        return exchange, observe, steppers

    def close(self) -> None:
        """Close every slave."""
        for s in self.slaves.values():
            s.close()


def _nothing() -> None:
    """The Python calls of a run whose loop is in C (Master._calls): none."""


@dataclass(frozen=True)
class _Layout:
    """What a run derives from its slaves' modelDescriptions, connections and scheme alone:
    every variable's VarInfo, the feedthrough, the evaluation order, and the call plan of
    each record asked for (filled as they are asked: Master.plan)."""

    variables: dict[str, dict[str, VarInfo]]
    feedthrough: dict[str, dict[str, set[str]]]
    order: tuple[Connection, ...]
    plans: dict[tuple, CallPlan] = field(default_factory=dict)


LAYOUTS_KEPT = 8  # layouts a slave keeps (memo["layouts"]), then all forgotten at once


def _layout(slaves: Mapping[str, Slave], connections: Sequence[Connection],
            scheme: str) -> _Layout:
    """The run's _Layout, made once for the same slave objects (by identity: the key holds
    them), connections and scheme, and kept in the first slave's memo, which its close
    clears (a slave loaded again is another object: nothing of the old one is served).
    KeyError naming a connected variable a slave lacks; VariableTypeError for a connection
    between types the master cannot exchange (both raised each time: nothing kept)."""
    key = (tuple(slaves.items()), tuple(connections), scheme)
    memo = getattr(next(iter(slaves.values()), None), "memo", None)
    kept = memo.setdefault("layouts", {}) if memo is not None else None
    layout = kept.get(key) if kept is not None else None
    if layout is not None:
        return layout
    for c in connections:
        slaves[c.src].vr(c.src_var)
        slaves[c.dst].vr(c.dst_var)
    variables = {name: {v: s.variable(v) for v in s.vars} for name, s in slaves.items()}
    feed = {name: s.feedthrough() for name, s in slaves.items()}
    order = evaluation_order(list(connections), feed) if scheme == "gauss-seidel" \
        else list(connections)
    layout = _Layout(variables, feed, tuple(order))
    # the exchange's plan, which checks the connections' types, before the layout is kept
    layout.plans[()] = plan_calls(variables, feed, order, {}, scheme)
    if kept is not None:
        if len(kept) >= LAYOUTS_KEPT:
            kept.clear()
        kept[key] = layout
    return layout


class _Saving:
    """A run's checkpoints: `save(k)` after the steps of point k, `finish` at the end."""

    def __init__(self, master: Master, options: Checkpointing, identity: dict[str, object],
                 resumed: Checkpoint | None) -> None:
        self.master, self.options, self.identity, self.resumed = \
            master, options, identity, resumed

    def save(self, recorder: Recorder, k: int) -> None:
        """A checkpoint after the steps of point k: the run continues at k + 1."""
        position = recorder.position()
        states = {name: s.serialized_state() for name, s in self.master.slaves.items()}
        write_checkpoint(self.options.path, Checkpoint(
            self.identity, k + 1, False, position, states, self.options.every,
            self.options.options))

    def finish(self, recorder: Recorder, n: int) -> None:
        """The checkpoint of a finished run: its rows, no states."""
        rows = len(recorder)
        npy = recorder.npy
        size = npy.stat().st_size if npy is not None else 0
        csv = recorder.csv.stat().st_size if recorder.csv is not None else None
        last = recorder.data[rows - 1:rows].tobytes().hex() if rows else ""
        write_checkpoint(self.options.path, Checkpoint(
            self.identity, n, True, RecorderPosition(rows, size, csv, last), {},
            self.options.every, self.options.options))


class _Looks:
    """What the loop does now and then (at the step it is told, `next`): a progress report
    every PROGRESS_EVERY s of wall time (the clock read every PROGRESS_STEPS steps), a
    checkpoint every `every` steps."""

    def __init__(self, wall: float, progress: Callable[[float, float], None] | None,
                 saving: _Saving | None, start: int, recorder: Recorder) -> None:
        self.wall = self.last_report = wall
        self.progress = progress
        self.saving = saving
        self.clock = start + PROGRESS_STEPS
        self.every = saving.options.every if saving is not None else 0
        self.save_at = (start // self.every + 1) * self.every - 1 if saving is not None else -1
        self.recorder = recorder
        self.next = self._next()

    def _next(self) -> int:
        return min(self.clock, self.save_at) if self.save_at >= 0 else self.clock

    def __call__(self, k: int, t: float) -> int:
        """At point k (its steps done): report, checkpoint; the next point to look at."""
        if k == self.save_at:
            self.saving.save(self.recorder, k)
            self.save_at += self.every
        if k == self.clock:
            self.clock += PROGRESS_STEPS
            now = _time.perf_counter()
            if self.progress is not None and now - self.last_report >= PROGRESS_EVERY:
                self.last_report = now
                self.progress(t, now - self.wall)
        self.next = self._next()
        return self.next
