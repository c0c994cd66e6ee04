"""`cosim bench`: cost per communication step of the 10 s cubic, with ratios measured in
one run: each case against its floor (the same FMI calls into FMUs that compute nothing),
and the native pair against the other masters installed (`bench_peers`). It states no
targets: those, and whether a measurement meets them, are in docs/performance.md.

Cases: (a) the two pythonfmu FMUs through our master; (b) a native plant FMU with the
Python controller, when one is given or built; (c) the FMI call floor: two trivial
pythonfmu FMUs exchanging the same values with the same calls; (d) the do-it-yourself
path: the same sampled loop in plain Python with scipy's solve_ivp per step, at a
tolerance that keeps it within 1e-8 rad of the tight reference. Each case runs several
times; the median, min and max are printed, so the machine's noise is visible.
"""

from __future__ import annotations

import statistics
import tempfile
import time
import tracemalloc
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cosim.master.connections import CONTROLLER, PLANT
from fmu_src import model

from . import monolithic
from .bench_peers import time_peers
from .scenarios import run_scenario
from .wiring import LOOP, names

STEP = 0.01  # s, the communication step
STEPS = 1000  # 10 s at 0.01 s
TOLERANCE = 1e-8  # rad, accuracy the timed cases must keep against the reference

TRIVIAL = '''"""Trivial FMU for the FMI call floor: {name}."""
from pythonfmu import Fmi2Slave, Fmi2Causality, Fmi2Variability, Integer, Real


class {name}(Fmi2Slave):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
{attrs}
{regs}

    def do_step(self, current_time, step_size):
        return True
'''


def _trivial_fmu(name: str, inputs: list[str], outputs: list[str], out_dir: Path,
                 parameters: tuple[str, ...] = ()) -> Path:
    from pythonfmu import FmuBuilder

    attrs = "\n".join([f"        self.{n} = 0.0" for n in inputs + outputs]
                      + [f"        self.{n} = 0" for n in parameters])
    regs = "\n".join(
        [f'        self.register_variable(Real("{n}", causality=Fmi2Causality.input))'
         for n in inputs]
        + [f'        self.register_variable(Real("{n}", causality=Fmi2Causality.output))'
           for n in outputs]
        + [f'        self.register_variable(Integer("{n}", causality=Fmi2Causality.parameter,'
           f' variability=Fmi2Variability.fixed))'
           for n in parameters])
    src = out_dir / f"bench_{name.lower()}.py"
    src.write_text(TRIVIAL.format(name=name, attrs=attrs, regs=regs))
    return Path(FmuBuilder.build_FMU(src, dest=out_dir))


def _declare_dependencies(fmu: Path, feedthrough: bool) -> None:
    """Outputs depend on no input (plant) or on every input (controller), as ours do."""
    import zipfile
    from xml.etree import ElementTree

    from cosim.build.python_fmus import replace_in_zip

    with zipfile.ZipFile(fmu) as z:
        root = ElementTree.fromstring(z.read("modelDescription.xml"))
    inputs = [str(i + 1) for i, v in enumerate(root.iter("ScalarVariable"))
              if v.get("causality") == "input"]
    for unknown in root.find("ModelStructure").find("Outputs"):
        unknown.set("dependencies", " ".join(inputs) if feedthrough else "")
    replace_in_zip(fmu, "modelDescription.xml", ElementTree.tostring(root, encoding="UTF-8"))


def trivial_pair(out_dir: Path) -> tuple[Path, Path]:
    """Plant and controller stand-ins with the contract's names and nothing inside."""
    plant = _trivial_fmu("FloorPlant", list(names(PLANT, "input")), list(names(PLANT, "output")),
                         out_dir)
    fed = [name for _, (role, name) in LOOP if role == CONTROLLER]  # the controller's sensors
    ctrl = _trivial_fmu("FloorController", fed, list(names(CONTROLLER, "output")), out_dir,
                        ("law", "reference"))
    _declare_dependencies(plant, feedthrough=False)
    _declare_dependencies(ctrl, feedthrough=True)
    return plant, ctrl


def diy_loop(rtol: float = 1e-10, atol: float = 1e-12,
             stop_time: float = STEPS * STEP) -> tuple[np.ndarray, None]:
    """The sampled cubic loop without FMUs: law 2 in Python, plant by solve_ivp per step."""
    setup = monolithic.Setup(reference=model.ReferenceSettings(kind=model.REFERENCE_CUBIC))
    tr = monolithic.sampled(setup, STEP, stop_time, rtol=rtol, atol=atol)
    return tr.theta1, None


def _peak_memory(fn) -> float:
    """Peak traced memory [MiB] of one run (tracemalloc slows Python down, so it stays
    out of the timed runs)."""
    tracemalloc.start()
    fn()
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return peak / 2**20


def trivial_native_pair(out_dir: Path) -> tuple[Path, Path] | None:
    """Native plant and controller stand-ins: the generic glue with no equations."""
    from cosim.build.native import TRIVIAL_NATIVE, build_native

    try:
        return tuple(build_native(out_dir, name=n, win64=False, spec=spec)
                     for n, spec in TRIVIAL_NATIVE.items())
    except (FileNotFoundError, RuntimeError):
        return None


@dataclass(frozen=True)
class BenchReport:
    """What `run_bench` measured: the report's text, each case's median µs per step
    (keys as the cases: a, b, c, b0, e, e0, d) and each other master's (by its label)."""

    text: str
    medians: dict[str, float]
    peers: dict[str, float]


def run_bench(plant: Path, controller: Path, native: Path | None, repeats: int = 5,
              profile: bool = False, native_controller: Path | None = None,
              extra_start_values: dict[str, dict] | None = None,
              stop_time: float = STEPS * STEP) -> BenchReport:
    """Run all cases (the cubic to `stop_time`, 10 s by default) and report them.

    The repeats go round the cases (a, b, c, d, a, b, ...), so a change of the machine's
    speed during the bench falls on every case alike and the ratios stay comparable.
    FMU cases count the master's initialize-and-step loop, not unzipping and loading.
    With the native pair, the same loop also runs in every other master installed
    (`peers`), timed the same way.
    """
    steps = round(stop_time / STEP)
    ref = monolithic.sampled(
        monolithic.Setup(reference=model.ReferenceSettings(kind=model.REFERENCE_CUBIC)),
        STEP, stop_time, rtol=1e-12, atol=1e-14).theta1

    mine = {plant, native}  # the trivial floor FMUs have none of the contract's parameters

    def cosim(p: Path, c: Path):
        def go():
            run = run_scenario(p, c, "cubic", 2, stop_time=stop_time, echo=None,
                               extra_start_values=extra_start_values if p in mine else None)
            return np.array(run.result.recorder.column("plant.theta1")), run.result.wall_time
        return go

    with tempfile.TemporaryDirectory(prefix="bench_") as tmp:
        cases = _cases(cosim, plant, controller, native, native_controller, Path(tmp),
                       stop_time)
        times, errors = _timed(cases, repeats, ref, steps)
        peaks = {key: _peak_memory(fn) for key, (_, fn, _) in cases.items()}
        peers = (time_peers(native, native_controller, Path(tmp), repeats, stop_time)
                 if native is not None and native_controller is not None else {})
    lines = _table(cases, times, errors, peaks, repeats, steps)
    med = {k: statistics.median(v) for k, v in times.items()}
    lines += against_floors(med)
    lines += against_peers(med, peers)
    if "e" in med:
        lines.append(master_costs(native, native_controller))
    if profile:
        lines += ["", profile_report(plant, controller, med["a"])]
    return BenchReport("\n".join(lines), med, {k: v for k, (v, _) in peers.items()
                                                if v is not None})


def _cases(cosim, plant: Path, controller: Path, native: Path | None,
           native_controller: Path | None, tmp: Path,
           stop_time: float) -> dict[str, tuple[str, object, bool]]:
    """{key: (label, run, whether its theta1 is checked against the reference)}; a run
    returns (theta1, loop seconds or None)."""
    floor_plant, floor_ctrl = trivial_pair(tmp)
    cases = {"a": ("two pythonfmu FMUs", cosim(plant, controller), True)}
    if native is not None:
        cases["b"] = ("native plant + pythonfmu controller", cosim(native, controller), True)
    cases["c"] = ("FMI call floor (trivial FMUs)", cosim(floor_plant, floor_ctrl), False)
    if native is not None:
        cases["b0"] = ("floor of (b): native + trivial ctrl", cosim(native, floor_ctrl),
                       False)
    if native is not None and native_controller is not None:
        cases["e"] = ("native plant + native controller", cosim(native, native_controller),
                      True)
        floor = trivial_native_pair(tmp)
        if floor is not None:
            cases["e0"] = ("floor of (e): two trivial native FMUs", cosim(*floor), False)
    cases["d"] = ("plain Python + solve_ivp per step",
                  lambda: diy_loop(stop_time=stop_time), True)
    return cases


def _timed(cases: dict, repeats: int, ref: np.ndarray, steps: int
           ) -> tuple[dict[str, list[float]], dict[str, float]]:
    """Microseconds per step of each round of each case, and each checked case's largest
    deviation from the reference [rad]."""
    times: dict[str, list[float]] = {k: [] for k in cases}
    errors: dict[str, float] = {}
    for r in range(repeats):
        for key, (_, fn, check) in cases.items():
            if key == "d" and r >= max(2, repeats // 2):
                continue  # the slow case needs fewer runs for a stable median
            t = time.perf_counter()
            out, loop = fn()
            elapsed = time.perf_counter() - t if loop is None else loop
            times[key].append(elapsed / steps * 1e6)
            if check:
                err = float(np.max(np.abs(np.asarray(out) - ref)))
                errors[key] = max(errors.get(key, 0.0), err)
    return times, errors


def _table(cases: dict, times: dict[str, list[float]], errors: dict[str, float],
           peaks: dict[str, float], repeats: int, steps: int) -> list[str]:
    lines = [f"{'case':<42} {'median':>9} {'min':>9} {'max':>9} {'peak MiB':>9} "
             f"{'|theta1-ref| rad':>17}   (us per step, {steps} steps, "
             f"{repeats} {'run' if repeats == 1 else 'runs'} each; ref: a tight-tolerance "
             "solution)"]
    for key, (label, _, _) in cases.items():
        err = errors.get(key)
        errs = "-" if err is None else f"{err:.2e}" + ("" if err <= TOLERANCE else " FAIL")
        ts = times[key]
        lines.append(f"{'(' + key + ')':<4} {label:<37} {statistics.median(ts):9.1f} "
                     f"{min(ts):9.1f} {max(ts):9.1f} {peaks[key]:9.2f} {errs:>17}")
    return lines


# (case, its floor, what the floor is, what the difference is) of `against_floors`
FLOORS = (("a", "c", "the same FMI calls into two trivial pythonfmu FMUs",
           "the two Python models"),
          ("b", "b0", "the native plant with a trivial pythonfmu controller",
           "the Python controller's law"),
          ("e", "e0", "the same FMI calls into two trivial native FMUs",
           "the two C models"))


def against_floors(med: dict[str, float]) -> list[str]:
    """Each case's cost per step and its ratio to its floor (what the FMI calls alone
    cost with FMUs that compute nothing): the rest is the models' own work."""
    lines = ["", "per step, against the floor of the same calls into FMUs that do nothing:"]
    for case, floor, what, rest in FLOORS:
        if case not in med or floor not in med:
            continue
        lines.append(f"  ({case}) {med[case]:7.1f} us = {med[case] / med[floor]:5.2f} x "
                     f"({floor}) {med[floor]:.1f} us, {what}; {rest}: "
                     f"{med[case] - med[floor]:.1f} us")
    if "b" not in med:
        lines.append("  (b), (e): no native plant FMU (--native, or a C compiler to build it)")
    lines.append(f"  (d) {med['d']:7.1f} us = {med['d'] / med['a']:5.2f} x (a): the same loop "
                 f"in plain Python with solve_ivp per step, at equal accuracy")
    return lines


def against_peers(med: dict[str, float], peers: dict[str, tuple[float | None, str]]
                  ) -> list[str]:
    """The native pair's cost per step in each other master, and ours (e) against it."""
    if "e" not in med:
        return []
    lines = ["", "the native pair (e) in other masters (their stepping loop alone, the "
                 "same FMUs and steps):"]
    if not peers:
        lines.append("  none installed (pip install ecospy libcosimpy)")
    for label, (us, note) in peers.items():
        if us is None:
            lines.append(f"  {label}: {note}")
        else:
            lines.append(f"  {label:<40} {us:7.1f} us per step; ours (e) "
                         f"{med['e']:.1f} us = {med['e'] / us:.2f} x it")
    return lines


def master_costs(plant: Path, controller: Path, rounds: int = 20000) -> str:
    """The master's own cost: one step of the loop, and one FMI call through it, measured
    on the native pair (C calls that take well under a microsecond)."""
    from cosim.master.slaves import loaded

    with loaded({"plant": str(plant), "controller": str(controller)}, echo=None) as slaves:
        p = slaves["plant"]
        for s in slaves.values():
            s.fmu.setupExperiment(startTime=0.0)
            s.fmu.enterInitializationMode()
            s.fmu.exitInitializationMode()
        read, _ = p.real_reader([p.vr("theta1"), p.vr("omega1"), p.vr("tau_a")])
        t = time.perf_counter()
        for _ in range(rounds):
            read()
        per_call = (time.perf_counter() - t) / rounds * 1e6
        t = time.perf_counter()
        for _ in range(rounds):
            pass
        empty = (time.perf_counter() - t) / rounds * 1e6
    return (f"master: one fmi2GetReal of 3 values costs {per_call:.2f} us from Python "
            f"(an empty Python loop turn {empty:.3f} us)")


# --- where the time of a step goes ---------------------------------------------------------

# Groups of the profile, by file and function. Each FMU runs its own copy of the model
# under a unique package name, so the plant's and the controller's time stay apart; the
# integrator also serves the controller's predictions of law 2.
INTEGRATOR = {"step", "_linear_part", "_matrix_functions", "_etd_weights", "_phi",
              "voltage_gain"}
LAW = {"voltage", "_s_after", "backstepping_terms", "reference", "reference_ahead", "limit",
       "paper_law"}
def _in_master(filename: str) -> bool:
    """Whether filename is one of the master's modules (recording aside)."""
    return "cosim/master/" in filename and not filename.endswith("recording.py")


FMI_DISPATCH = {"get_real", "set_real", "setter", "<lambda>", "_checked", "outputs", "output"}
GROUPS = (
    ("FMI calls (ctypes, pythonfmu, get/set)",
     lambda f, fmu, n: (_in_master(f) and n in {"transfer", "step"})
     or (fmu is not None and (f.endswith("fmi2slave.py")
                              or (f.endswith(("slaves.py", "slave_logic.py")) and n in FMI_DISPATCH)))),
    ("plant integrator", lambda f, fmu, n: fmu == "plant" and f.endswith("model.py")
     and n in INTEGRATOR),
    ("plant model equations", lambda f, fmu, n: fmu == "plant" and f.endswith("model.py")),
    ("controller law", lambda f, fmu, n: fmu == "controller" and f.endswith("model.py")
     and n in LAW),
    ("controller predictions (integrator)", lambda f, fmu, n: fmu == "controller"
     and f.endswith("model.py") and n in INTEGRATOR),
    ("controller model equations", lambda f, fmu, n: fmu == "controller"
     and f.endswith("model.py")),
    ("slave checks and bookkeeping", lambda f, fmu, n: fmu is not None),
    ("master loop", lambda f, fmu, n: _in_master(f)),
    ("recording", lambda f, fmu, n: f.endswith("cosim/master/recording.py")),
)


def _fmu_of(filename: str) -> str | None:
    """'plant' or 'controller' for a file inside an extracted pythonfmu FMU, else None."""
    if "/resources/" not in filename:
        return None
    return "plant" if "_fingerplant_" in filename else (
        "controller" if "_backsteppingcontroller_" in filename else "fmu")


def profile_report(plant: Path, controller: Path, per_step_us: float | None = None) -> str:
    """cProfile of one cubic run of the two FMUs, own time grouped per step.

    The master's call closures hold the time spent in the FMI layer itself (ctypes,
    pythonfmu's C++ wrapper, the interpreter switching in and out of the FMU), since the
    Python code the FMUs run is counted in their own groups. cProfile adds its own cost to
    every Python call, so the shares are scaled to `per_step_us` (an unprofiled median)
    when it is given.
    """
    import cProfile
    import pstats

    prof = cProfile.Profile()
    prof.enable()
    run = run_scenario(plant, controller, "cubic", 2, echo=None)
    prof.disable()
    stats = pstats.Stats(prof).stats
    loop_funcs = {"run", "transfer", "step", "exchange", "row", "record"}

    def group_of(func: tuple) -> str | None:
        filename, _, name = func
        if _in_master(filename) and name not in loop_funcs:
            return None  # loading and initialization, not the stepping loop
        fmu = _fmu_of(filename)
        for group, match in GROUPS:
            if match(filename, fmu, name):
                return group
        return None

    totals = dict.fromkeys([g for g, _ in GROUPS], 0.0)
    for func, (_, _, tottime, _, callers) in stats.items():
        if func[0] == "~":  # a builtin (math.cos, list.append): to its callers' groups
            for caller, entry in callers.items():
                group = group_of(caller)
                if group is not None:
                    totals[group] += entry[2]
            continue
        group = group_of(func)
        if group is not None:
            totals[group] += tottime
    steps = run.result.steps or STEPS
    total = sum(totals.values())
    scale = (per_step_us / (total / steps * 1e6)) if per_step_us else 1.0
    lines = [f"where a step of (a) goes (cProfile own time, {steps} steps"
             + (f", scaled to {per_step_us:.1f} us per step)" if per_step_us else ")")]
    for group, t in totals.items():
        lines.append(f"  {group:<38} {t / steps * 1e6 * scale:8.1f} us  {100 * t / total:5.1f} %")
    return "\n".join(lines)
