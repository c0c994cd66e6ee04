"""The closed loop as one model (monolithic), integrated with scipy: fmu_src.model's
equations, no FMUs, no master.

Two settings, so co-simulation results can be compared with both:
- continuous: the controller inside the integrator (the paper's own setting), the
  voltage computed from the state at every right-hand-side evaluation;
- sampled: the controller evaluated at t_k = t0 + k*Ts and its voltage held (zero-order
  hold) over the step, the plant integrated by scipy's DOP853 at tight tolerance (not by
  the FMU's integrator; the electrical mode only limits its step size), so it is an
  independent check of the co-simulation.
Both use the same equations as the FMUs (fmu_src.model). Both stop between two integrator
steps when Ctrl-C has set cosim.master.interrupt.INTERRUPTED, and hand back the rows reached
with status "interrupted" (which `cached` never stores).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, fields

import numpy as np
from scipy.integrate import Radau, solve_ivp

from cosim.master.connections import CONTROLLER, PLANT
from cosim.master.interrupt import INTERRUPTED
from fmu_src import model

from .wiring import names, unit

PROGRESS_EVERY = 5.0  # s of wall time between two progress reports (as the master's)


@dataclass(frozen=True)
class Setup:
    """Plant, controller and reference configuration of one closed-loop run."""

    plant: model.FingerParameters = model.FingerParameters()
    controller_plant: model.FingerParameters = model.FingerParameters()
    gains: model.ControllerGains = model.ControllerGains()
    reference: model.ReferenceSettings = model.ReferenceSettings()
    law: int = model.LAW_SAMPLED
    theta1_start: float = 0.0  # rad
    omega1_start: float = 0.0  # rad/s
    start_at_equilibrium: bool = True
    theta1_limit: float = math.pi  # rad, the plant's: a state beyond it ends the run


@dataclass
class Trajectory:
    """Sampled closed-loop trajectory: arrays over the time grid."""

    time: np.ndarray  # s
    theta1: np.ndarray  # rad
    omega1: np.ndarray  # rad/s
    tau_a: np.ndarray  # N.m
    theta1_d: np.ndarray  # rad
    E: np.ndarray  # V, applied voltage at each grid point
    status: str = "ok"
    message: str = ""


class _Watch:
    """Between two integrator steps: whether Ctrl-C asked to stop, and progress(t, wall)
    every PROGRESS_EVERY s of wall time."""

    def __init__(self, progress: Callable[[float, float], None] | None) -> None:
        self.progress = progress
        self.start = self.last = time.perf_counter()

    def stop(self, t: float) -> bool:
        if INTERRUPTED.is_set():
            return True
        if self.progress is not None:
            now = time.perf_counter()
            if now - self.last >= PROGRESS_EVERY:
                self.last = now
                self.progress(t, now - self.start)
        return False


def _interrupted(t: float, stop_time: float) -> str:
    return f"interrupted at t = {t:.6g} s of {stop_time:.6g} s: the rows up to there are kept"


def _initial_state(setup: Setup, plant: model.ReducedModel) -> tuple[float, float, float]:
    th = setup.theta1_start
    tau = plant.equilibrium_torque(th) if setup.start_at_equilibrium else 0.0
    return (th, setup.omega1_start, tau)


class _Controller:
    def __init__(self, setup: Setup) -> None:
        self.setup = setup
        self.model = model.ReducedModel(setup.controller_plant)
        self.law = model.SampledLaw(self.model, setup.gains)
        self.code = model.code_of(model.Law, "law", setup.law)  # an unknown law is an error
        self.none = model.Reference(0.0, 0.0, 0.0, 0.0)

    def __call__(self, t: float, x: tuple) -> tuple[float, float]:
        s = self.setup
        ref = model.reference(s.reference, t, self.none)
        bt = model.backstepping_terms(self.model, s.gains, x, ref)
        E = model.demanded_voltage(self.code, self.model, s.gains, self.law, x, bt, s.reference, t, ref)
        return model.limit(E, s.gains.E_max), ref.theta


def sampled(setup: Setup, step: float, stop_time: float, rtol: float = 1e-11, atol: float = 1e-13,
            progress: Callable[[float, float], None] | None = None) -> Trajectory:
    """Controller sampled every `step` with zero-order hold; plant by DOP853, one
    solve_ivp per step (after Ctrl-C, none more: status "interrupted", the rows so far; a
    step that leaves |theta1| <= setup.theta1_limit, or a finite state: "failed", the rows
    before it, as the plant FMU discards that step)."""
    plant = model.ReducedModel(setup.plant)
    ctrl = _Controller(setup)
    n = round(stop_time / step)
    x = np.array(_initial_state(setup, plant))
    rows = []
    status, message = "ok", ""
    watch = _Watch(progress)
    for k in range(n + 1):
        t = k * step
        E, th_d = ctrl(t, tuple(x))
        rows.append((t, *x, th_d, E))
        if k == n:
            break
        if watch.stop(t):
            status, message = "interrupted", _interrupted(t, stop_time)
            break
        sol = solve_ivp(lambda _t, y, E=E: plant.rhs(y, E), (t, t + step), x, method="DOP853",
                        rtol=rtol, atol=atol)
        x = sol.y[:, -1]
        if not (np.all(np.isfinite(x)) and abs(x[0]) <= setup.theta1_limit):
            status, message = "failed", _beyond(x, t + step, setup.theta1_limit, "in the step to")
            break
    a = np.array(rows)
    return Trajectory(a[:, 0], a[:, 1], a[:, 2], a[:, 3], a[:, 4], a[:, 5], status, message)


def _beyond(x: np.ndarray, t: float, limit: float, when: str) -> str:
    """The words for a state x at t outside |theta1| <= limit or not finite."""
    what = "joint limit reached" if np.all(np.isfinite(x)) else "plant diverged"
    return f"{what} {when} t = {t:.6g} s: state {x.tolist()} (theta1_limit = {limit!r} rad)"


def continuous(setup: Setup, stop_time: float, output_step: float = 0.01,
               rtol: float = 1e-9, atol: float = 1e-12,
               progress: Callable[[float, float], None] | None = None) -> Trajectory:
    """Controller inside the integrator (continuous time): Radau, step by step (after
    Ctrl-C, no step more: status "interrupted", the grid points reached; the first grid point
    beyond |theta1| <= setup.theta1_limit, or not finite, ends it: "failed", the points
    before it)."""
    plant = model.ReducedModel(setup.plant)
    ctrl = _Controller(setup)

    def rhs(t, y):
        E, _ = ctrl(t, (y[0], y[1], y[2]))
        return plant.rhs(y, E)

    n = round(stop_time / output_step)
    grid = np.array([k * output_step for k in range(n + 1)])
    times, y, status, message = _radau(rhs, grid, _initial_state(setup, plant), rtol, atol,
                                       _Watch(progress), setup.theta1_limit)
    E = np.empty(len(times))
    th_d = np.empty(len(times))
    for i, t in enumerate(times):
        E[i], th_d[i] = ctrl(t, tuple(y[:, i]))
    return Trajectory(times, y[0], y[1], y[2], th_d, E, status, message)


def _radau(rhs: Callable, grid: np.ndarray, y0: tuple[float, float, float], rtol: float,
           atol: float, watch: _Watch, limit: float = math.inf
           ) -> tuple[np.ndarray, np.ndarray, str, str]:
    """(times, states, status, message) of solve_ivp(rhs, (0, grid[-1]), y0, "Radau",
    t_eval=grid) made as solve_ivp makes it (the same steps, each step's dense output at the
    grid points it covers: the same numbers), looking at Ctrl-C after every step."""
    solver = Radau(rhs, 0.0, y0, grid[-1], rtol=rtol, atol=atol)
    times, states = [], []
    done = 0  # grid points handed back so far
    status, message = "ok", ""
    while True:
        text = solver.step()
        if solver.status == "failed":
            status, message = "failed", text or "Radau failed"
            break
        reached = int(np.searchsorted(grid, solver.t, side="right"))
        if reached > done:
            points = solver.dense_output()(grid[done:reached])
            bad = np.flatnonzero(~(np.all(np.isfinite(points), axis=0)
                                   & (np.abs(points[0]) <= limit)))
            keep = bad[0] if len(bad) else reached - done
            times.append(grid[done:done + keep])
            states.append(points[:, :keep])
            if len(bad):
                status = "failed"
                message = _beyond(points[:, bad[0]], float(grid[done + bad[0]]), limit, "at")
                break
            done = reached
        if solver.status == "finished":
            break
        if watch.stop(solver.t):
            status, message = "interrupted", _interrupted(float(grid[done - 1]), float(grid[-1]))
            break
    if not times:
        return np.empty(0), np.empty((len(y0), 0)), status, message
    return np.hstack(times), np.hstack(states), status, message


def setup_for(values: dict[str, dict[str, float | int | bool]]) -> Setup:
    """The Setup of a loop whose FMUs get these contract start values ({"plant": {...},
    "controller": {...}}), so that the monolithic run runs what the co-simulation runs."""
    from dataclasses import replace

    plant_v, ctrl_v = values.get("plant", {}), values.get("controller", {})
    names = {f.name for f in fields(model.FingerParameters)}
    plant = replace(model.FingerParameters(), **{k: v for k, v in plant_v.items() if k in names})
    ctrl_plant = replace(model.FingerParameters(),
                         **{k: v for k, v in ctrl_v.items() if k in names})
    gains = model.ControllerGains(**{
        f.name: ctrl_v.get(model.fmi_name(f), getattr(model.ControllerGains(), f.name))
        for f in fields(model.ControllerGains)})
    reference = model.ReferenceSettings(**{
        f.name: ctrl_v.get(model.fmi_name(f), getattr(model.ReferenceSettings(), f.name))
        for f in fields(model.ReferenceSettings)})
    return Setup(plant, ctrl_plant, gains, reference,
                 int(ctrl_v.get("law", model.LAW_SAMPLED)),
                 float(plant_v.get("theta1_start", 0.0)), float(plant_v.get("omega1_start", 0.0)),
                 bool(plant_v.get("start_at_equilibrium", True)),
                 float(plant_v.get("theta1_limit", math.pi)))


def cached(kind: str, setup: Setup, cache_dir: str | None, *,
           progress: Callable[[float, float], None] | None = None, **kwargs) -> Trajectory:
    """sampled(setup, **kwargs) or continuous(...), from cache_dir when this exact run (the
    setup, the arguments and the model's and this module's sources) was computed before.
    An interrupted run is handed back, never stored. progress(t, wall) as the master's."""
    import hashlib
    from pathlib import Path

    fn = {"sampled": sampled, "continuous": continuous}[kind]
    if cache_dir is None:
        return fn(setup, progress=progress, **kwargs)
    h = hashlib.sha256()
    for module in (model, __import__(__name__, fromlist=["x"])):
        h.update(Path(module.__file__).read_bytes())
    h.update(repr((kind, setup, sorted(kwargs.items()))).encode())
    path = Path(cache_dir) / f"{kind}_{h.hexdigest()[:20]}.npz"
    if path.is_file():
        with np.load(path) as z:
            return Trajectory(z["time"], z["theta1"], z["omega1"], z["tau_a"], z["theta1_d"],
                              z["E"], str(z["status"]), str(z["message"]))
    tr = fn(setup, progress=progress, **kwargs)
    if tr.status == "interrupted":
        return tr  # partial: a later run computes it whole
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp.npz")
    np.savez(tmp, time=tr.time, theta1=tr.theta1, omega1=tr.omega1, tau_a=tr.tau_a,
             theta1_d=tr.theta1_d, E=tr.E, status=tr.status, message=tr.message)
    tmp.replace(path)
    return tr


def as_rows(tr: Trajectory) -> tuple[np.ndarray, dict[str, str]]:
    """The trajectory as a run's rows and units: time, then each array under the column a
    co-simulation records it as (plant.NAME for a plant output, else controller.NAME, a
    controller output), with the contract's units."""
    plant_outputs = names(PLANT, "output")
    columns = [("time", "time", "s")]
    for f in fields(Trajectory):
        if f.name == "time" or f.type != "np.ndarray":
            continue
        role = PLANT if f.name in plant_outputs else CONTROLLER
        columns.append((f"{role}.{f.name}", f.name, unit(role, f.name)))
    data = np.empty(len(tr.time), [(c, np.float64) for c, _, _ in columns])
    for c, attr, _ in columns:
        data[c] = getattr(tr, attr)
    return data, {c: u for c, _, u in columns if u}
