"""Writes docs/memory.md: how the process grows over FMU lifecycles and long runs, measured now.

Run from the project folder, with the project installed and the FMUs built into build/:

    nice -n 10 python docs/write_memory.py [--build-dir build] [--native-cycles 100000]
        [--python-cycles 10000] [--fresh-cycles 2000] [--trace-cycles 500]
        [--steps 1000000] [--out docs/memory.md] [--json FILE]

(`--from-json FILE` writes the page again from a measurement saved with `--json`.)

Every measurement runs in a fresh child process (`python docs/write_memory.py --child ...`,
which prints one JSON line), so that one does not inherit another's heap:

- lifecycles: one FMU extracted once and its library loaded once (fmpy's FMU2Slave or
  FMU3Slave, as a host does), then N times instantiate, set up and initialize, three
  steps, terminate, free; the resident set (RSS, /proc/self/statm) sampled 100 times;
- fresh: the same with a fresh extraction and library load (and unload) per lifecycle;
- trace: a Python FMU's 2N lifecycles under tracemalloc: what the second N leave
  allocated, per lifecycle, and where (the innermost Python line; what a C wrapper
  allocated shows the fmpy call that entered it), with sys.path's growth;
- run: a plant and controller pair coupled in a plain fmpy loop for N steps of 0.01 s (the
  60 deg step, law 2), RSS sampled every N/10 steps.

After its last instance each child frees a pythonfmu library's embedded Python before
unloading it (`cosim.master.fmi2.release_embedded_python`), as docs/hosts.md asks of
hosts: without it the process may abort at exit.

The growth per lifecycle is the least-squares slope of RSS over the lifecycles after a
warm-up (the first tenth: allocator pools and caches fill there); "in all" is the RSS
after the last lifecycle minus before the first.
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from datetime import datetime, timezone
from importlib import metadata
from pathlib import Path

NATIVE = ("FingerPlantNative", "BacksteppingControllerNative", "FingerPlantNative3",
          "BacksteppingControllerNative3")
PYTHON = ("FingerPlant", "BacksteppingController", "FingerPlant3", "BacksteppingController3")
# (label, plant, controller) of the 10^6-step runs
PAIRS = (("native pair (FMI 2.0)", "FingerPlantNative", "BacksteppingControllerNative"),
         ("pythonfmu pair (FMI 2.0)", "FingerPlant", "BacksteppingController"),
         ("native pair (FMI 3.0)", "FingerPlantNative3", "BacksteppingControllerNative3"),
         ("pythonfmu3 pair (FMI 3.0)", "FingerPlant3", "BacksteppingController3"))
SENSORS = ("theta1", "omega1", "tau_a")  # plant outputs, controller inputs of the same names
STEP = 0.01  # s, the communication step
SAMPLES = 100  # RSS samples over the lifecycles
NATIVE_BOUND = 1 << 20  # B: a native FMU's growth in all over its lifecycles
RUN_BOUND = 20 << 20  # B: a run's growth between 10^5 and 10^6 steps
_PAGE = os.sysconf("SC_PAGE_SIZE")


def rss() -> int:
    """The resident set of this process [B], from /proc/self/statm."""
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * _PAGE


def slope(points: list[tuple[int, int]]) -> float:
    """Least-squares slope of y over x [B per unit of x]."""
    n = len(points)
    mx = sum(x for x, _ in points) / n
    my = sum(y for _, y in points) / n
    sxx = sum((x - mx) ** 2 for x, _ in points)
    return sum((x - mx) * (y - my) for x, y in points) / sxx if sxx else 0.0


# --- the child's side ---------------------------------------------------------------------

class Fmu:
    """One FMU file, extracted and loaded with fmpy; make() gives a slave, cycle() a lifecycle."""

    def __init__(self, path: str) -> None:
        from fmpy import read_model_description

        self.path = path
        self.md = read_model_description(path)
        self.fmi3 = self.md.fmiVersion.startswith("3")
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}

    def make(self, unzip_dir: str) -> object:
        """An fmpy slave over the extracted FMU: its library is loaded here."""
        from fmpy.fmi2 import FMU2Slave
        from fmpy.fmi3 import FMU3Slave

        cls = FMU3Slave if self.fmi3 else FMU2Slave
        return cls(guid=self.md.guid, unzipDirectory=unzip_dir, instanceName="memory",
                   modelIdentifier=self.md.coSimulation.modelIdentifier)

    def start(self, s: object) -> None:
        """Instantiate and initialize at t = 0."""
        s.instantiate()
        if self.fmi3:
            s.enterInitializationMode(startTime=0.0)
        else:
            s.setupExperiment(startTime=0.0)
            s.enterInitializationMode()
        s.exitInitializationMode()

    def set(self, s: object, names: list[str], values: list[float]) -> None:
        """Set Real (Float64) inputs by name."""
        vrs = [self.vr[n] for n in names]
        (s.setFloat64 if self.fmi3 else s.setReal)(vrs, values)

    def get(self, s: object, names: list[str]) -> list[float]:
        """Get Real (Float64) variables by name."""
        vrs = [self.vr[n] for n in names]
        return (s.getFloat64 if self.fmi3 else s.getReal)(vrs)

    def cycle(self, s: object) -> None:
        """One lifecycle: instantiate, initialize, three steps, terminate, free."""
        self.start(s)
        if "E" in self.vr and "law" not in self.vr:
            self.set(s, ["E"], [1.0])  # the plant: a voltage, so that the steps compute
        for k in range(3):
            s.doStep(k * STEP, STEP)
        s.terminate()
        self.free(s)

    def free(self, s: object) -> None:
        """Free the instance, keeping the library loaded (fmpy's freeInstance unloads it)."""
        (s.fmi3FreeInstance if self.fmi3 else s.fmi2FreeInstance)(s.component)

    @staticmethod
    def unload(s: object) -> None:
        """After the last instance: a pythonfmu library's embedded Python freed while the
        process is whole (else it may abort at exit, docs/hosts.md), then the library."""
        from cosim.master.fmi2 import release_embedded_python

        release_embedded_python(s.dll)
        s.freeLibrary()


def sampled_cycles(n: int, cycle: object) -> dict:
    """n lifecycles, RSS sampled SAMPLES times; wall times of the first and last tenth."""
    every = max(1, n // SAMPLES)
    before = rss()
    samples, tenth, wall = [], max(1, n // 10), {}
    start = time.perf_counter()
    for i in range(1, n + 1):
        cycle()
        if i == tenth:
            wall["first"] = (time.perf_counter() - start) / tenth
            last = time.perf_counter()
        if i % every == 0:
            samples.append((i, rss()))
    wall["last"] = (time.perf_counter() - last) / (n - tenth) if n > tenth else wall["first"]
    fit = [p for p in samples if p[0] > tenth]
    return {"cycles": n, "before": before, "after": rss(), "samples": samples,
            "per_cycle": slope(fit), "warmup": tenth, "ms_first": wall["first"] * 1e3,
            "ms_last": wall["last"] * 1e3}


def child_lifecycles(path: str, n: int) -> dict:
    """Lifecycles of one FMU extracted and loaded once."""
    from fmpy import extract

    fmu = Fmu(path)
    unzip = extract(path, tempfile.mkdtemp(prefix="memory_"))
    try:
        s = fmu.make(unzip)
        paths = len(sys.path)
        out = sampled_cycles(n, lambda: fmu.cycle(s))
        out["sys_path_added"] = len(sys.path) - paths
        fmu.unload(s)
        return out
    finally:
        shutil.rmtree(unzip, ignore_errors=True)


def child_fresh(path: str, n: int) -> dict:
    """Lifecycles each with its own extraction and library load (a native FMU)."""
    from fmpy import extract

    fmu = Fmu(path)
    work = tempfile.mkdtemp(prefix="memory_")

    def cycle() -> None:
        unzip = extract(path, tempfile.mkdtemp(dir=work))
        s = fmu.make(unzip)
        fmu.cycle(s)
        fmu.unload(s)
        shutil.rmtree(unzip)

    try:
        return sampled_cycles(n, cycle)
    finally:
        shutil.rmtree(work, ignore_errors=True)


def child_trace(path: str, n: int) -> dict:
    """A Python FMU's lifecycles under tracemalloc: what the second n of 2n lifecycles leave
    allocated, and where."""
    import tracemalloc

    from fmpy import extract

    fmu = Fmu(path)
    unzip = extract(path, tempfile.mkdtemp(prefix="memory_"))
    try:
        s = fmu.make(unzip)
        for _ in range(50):  # warm up: first imports, caches
            fmu.cycle(s)
        gc.collect()
        paths = len(sys.path)
        tracemalloc.start(12)
        for _ in range(n):  # what is allocated once (caches, free lists) is allocated here
            fmu.cycle(s)
        gc.collect()
        first = tracemalloc.take_snapshot()
        for _ in range(n):
            fmu.cycle(s)
        gc.collect()
        stats = tracemalloc.take_snapshot().compare_to(first, "traceback")
        tracemalloc.stop()
        fmu.unload(s)
    finally:
        shutil.rmtree(unzip, ignore_errors=True)
    sites = [{"bytes": st.size_diff / n, "blocks": st.count_diff / n,
              "where": where(st.traceback)} for st in stats[:4] if st.size_diff > 0]
    return {"cycles": n, "bytes": sum(st.size_diff for st in stats) / n, "sites": sites,
            "sys_path_added": len(sys.path) - paths}


def where(traceback: object) -> str:
    """The innermost frame in the FMU's own code, else the fmpy function that was called."""
    frames = list(traceback)  # oldest first
    for frame in reversed(frames):
        if "/resources/" in frame.filename:
            return f"{Path(frame.filename).name}:{frame.lineno}"
    import linecache

    for frame in reversed(frames):
        line = linecache.getline(frame.filename, frame.lineno).strip()
        if "/fmpy/" in frame.filename and line.startswith("self.") and "fmi" in line:
            return line.split("(")[0].removeprefix("self.").removeprefix("component = self.")
    return "?"


def child_run(plant_path: str, controller_path: str, steps: int) -> dict:
    """A closed loop in plain fmpy for steps steps, RSS every steps/10."""
    from fmpy import extract

    plant, controller = Fmu(plant_path), Fmu(controller_path)
    dirs = [extract(p, tempfile.mkdtemp(prefix="memory_")) for p in (plant_path, controller_path)]
    try:
        p, c = plant.make(dirs[0]), controller.make(dirs[1])
        plant.start(p)
        controller.start(c)
        samples, every = [(0, rss())], max(1, steps // 10)
        start = time.perf_counter()
        for k in range(steps):
            controller.set(c, list(SENSORS), plant.get(p, list(SENSORS)))
            plant.set(p, ["E"], controller.get(c, ["E"]))
            c.doStep(k * STEP, STEP)
            p.doStep(k * STEP, STEP)
            if (k + 1) % every == 0:
                samples.append((k + 1, rss()))
        wall = time.perf_counter() - start
        theta1 = plant.get(p, ["theta1"])[0]
        for fmu, s in ((plant, p), (controller, c)):
            s.terminate()
            fmu.free(s)
            fmu.unload(s)
    finally:
        for d in dirs:
            shutil.rmtree(d, ignore_errors=True)
    return {"steps": steps, "samples": samples, "us_per_step": wall / steps * 1e6,
            "theta1": theta1}


CHILDREN = {"lifecycles": child_lifecycles, "fresh": child_fresh, "trace": child_trace}


def child_main(args: list[str]) -> int:
    """`--child MODE FMU... N`: one measurement, printed as one JSON line."""
    mode, *paths, n = args
    result = child_run(*paths, int(n)) if mode == "run" else CHILDREN[mode](paths[0], int(n))
    print(json.dumps(result))
    return 0


# --- the parent's side --------------------------------------------------------------------

def measure(mode: str, paths: list[Path], n: int, timeout: float = 7200) -> dict:
    """One measurement in a fresh child process."""
    r = subprocess.run([sys.executable, __file__, "--child", mode, *map(str, paths), str(n)],
                       capture_output=True, text=True, timeout=timeout)
    if r.returncode != 0:
        when = "after printing its result" if r.stdout.strip() else "before printing a result"
        raise RuntimeError(f"the {mode} measurement of {', '.join(map(str, paths))} "
                           f"ended with exit code {r.returncode} {when}: {r.stderr[-2000:]}")
    return json.loads(r.stdout.splitlines()[-1])


def kb(b: float) -> str:
    """Bytes as kB, one decimal."""
    return f"{b / 1024:.1f}"


def cycle_row(name: str, m: dict) -> str:
    """A markdown row of a lifecycle measurement."""
    added = m.get("sys_path_added")
    at = dict(m["samples"])
    last = max(at)
    half = min(at, key=lambda i: abs(i - last / 2))
    return (f"| {name} | {m['cycles']} | {m['warmup']} | {kb(m['before'])} | "
            f"{kb(m['after'] - m['before'])} | {kb(at[last] - at[half])} | "
            f"{m['per_cycle']:.1f} | {m['ms_first']:.3f} / {m['ms_last']:.3f} | "
            f"{'-' if added is None else added} |")


def run_row(label: str, m: dict) -> tuple[str, bool]:
    """A markdown row of a long run, and whether it stayed within RUN_BOUND."""
    at = dict(m["samples"])
    tenth, last = m["steps"] // 10, m["steps"]
    grown = at[last] - at[tenth]
    flat = grown <= RUN_BOUND
    return (f"| {label} | {m['steps']} | {kb(at[0])} | {kb(at[tenth])} | {kb(at[last])} | "
            f"{kb(grown)} | {m['us_per_step']:.1f} | {m['theta1']:.12g} |"), flat


def trace_rows(name: str, m: dict) -> list[str]:
    """Markdown rows of a tracemalloc measurement: the total and the largest sites."""
    rows = [f"| {name} | all | {m['bytes']:.0f} | - | sys.path +{m['sys_path_added']} |"]
    for s in m["sites"]:
        rows.append(f"| | {s['where']} | {s['bytes']:.0f} | {s['blocks']:.2f} | |")
    return rows


def versions() -> str:
    """The versions that decide the figures."""
    names = ("fmpy", "pythonfmu", "pythonfmu3", "numpy")
    found = []
    for n in names:
        try:
            found.append(f"{n} {metadata.version(n)}")
        except metadata.PackageNotFoundError:
            found.append(f"{n} not installed")
    libc = " ".join(platform.libc_ver())
    return f"Python {platform.python_version()}, {', '.join(found)}, {libc}"


def about(args: argparse.Namespace) -> dict:
    """What the page says of the run: the command, the date, commit, machine, versions, load."""
    from write_performance import commit, cpu_model, load

    return {"command": "nice -n 10 python docs/write_memory.py "
                       f"--native-cycles {args.native_cycles} "
                       f"--python-cycles {args.python_cycles} "
                       f"--fresh-cycles {args.fresh_cycles} "
                       f"--trace-cycles {args.trace_cycles} --steps {args.steps}",
            "date": f"{datetime.now(timezone.utc):%Y-%m-%d %H:%M} UTC", "commit": commit(),
            "machine": f"{cpu_model()}, {os.cpu_count()} cores, {platform.system()} "
                       f"{platform.release()}",
            "versions": versions(), "load_before": load()}


def header(meta: dict) -> list[str]:
    """The page's title, how it was written, the machine and the versions."""
    return [
        "# Memory",
        "",
        f"Written by `{meta['command']}`; run it again to measure another machine. Every "
        "figure comes from a fresh child process (the script's docstring says what each "
        "does); RSS is the resident set from /proc/self/statm.",
        "",
        f"- date: {meta['date']} (the measurement's start), commit {meta['commit']}",
        f"- machine: {meta['machine']}",
        f"- {meta['versions']}",
        f"- load average (1, 5, 15 min): {meta['load_before']} before, "
        f"{meta['load_after']} after (the machine's other work moves the times, hardly "
        "the memory)",
        "",
    ]


def targets(native: dict[str, dict], runs: list[tuple[str, dict]]) -> list[str]:
    """The targets table: each native FMU's growth in all, each run's growth."""
    rows = ["## Targets", "", "| target | bound | measured | met |", "|---|---|---|---|"]
    for name, m in native.items():
        grown = m["after"] - m["before"]
        rows.append(f"| {name}: RSS growth in all over {m['cycles']} lifecycles | < 1024 kB "
                    f"| {kb(grown)} kB | {'yes' if grown < NATIVE_BOUND else 'no'} |")
    for label, m in runs:
        at = dict(m["samples"])
        grown = at[m["steps"]] - at[m["steps"] // 10]
        rows.append(f"| {label}: RSS growth from step {m['steps'] // 10} to {m['steps']} | "
                    f"<= 20480 kB | {kb(grown)} kB | {'yes' if grown <= RUN_BOUND else 'no'} |")
    return rows + [""]


CYCLE_HEAD = ["| FMU | lifecycles | warm-up | RSS before [kB] | growth in all [kB] | "
              "growth over the second half [kB] | growth per lifecycle after warm-up [B] | "
              "ms per lifecycle, first / last tenth | sys.path entries added |",
              "|---|---|---|---|---|---|---|---|---|"]


def lifecycle_sections(native: dict, fresh: dict, python: dict) -> list[str]:
    """The lifecycle tables: native and Python FMUs loaded once, native ones loaded afresh."""
    return [
        "## Lifecycles",
        "",
        "One FMU extracted once and its library loaded once, as a host does, then each "
        "lifecycle: instantiate, set up and initialize at t = 0 (a plant also gets E = 1 V), "
        "three steps of 0.01 s, terminate, free. The growth per lifecycle is the "
        "least-squares slope of RSS over the samples after the warm-up; growth in all "
        "includes the warm-up.",
        "",
        *CYCLE_HEAD,
        *(cycle_row(n, m) for n, m in {**native, **python}.items()),
        "",
        "RSS before is taken with the library loaded and fmpy imported; the growth in all "
        "includes the first instance, which for a Python FMU starts the slave's package and "
        "model in the process (some 9 MB, once). The sys.path column counts entries added "
        "over all the lifecycles: 1 is the first instance's resources folder, which stays.",
        "",
        "A fresh extraction (into a new folder) and library load per lifecycle, unloaded "
        "(fmpy's freeLibrary) and deleted after it, for the native FMUs:",
        "",
        *CYCLE_HEAD,
        *(cycle_row(n, m) for n, m in fresh.items()),
        "",
        *fresh_note(native, fresh),
    ]


def fresh_note(native: dict[str, dict], fresh: dict[str, dict]) -> list[str]:
    """What a fresh extraction and load per lifecycle costs against one load, in words."""
    if not fresh:
        return []
    span = lambda xs: f"{min(xs):.3g} to {max(xs):.3g}"  # noqa: E731
    ms = [m["ms_last"] for m in fresh.values()]
    ms_once = [native[n]["ms_last"] for n in fresh if n in native]
    grow = [m["per_cycle"] for m in fresh.values()]
    return [
        f"A lifecycle with its own extraction and load costs {span(ms)} ms, against "
        f"{span(ms_once)} ms with the library loaded once, and grows RSS by {span(grow)} B "
        "per lifecycle where the FMU loaded once grows by none: the cost of loading, not of "
        "the FMU's instances (the loader's and the allocator's bookkeeping of each new "
        "folder and library; not traced further here). A host that loads an FMU once and "
        "makes instance after instance does not pay it.",
        "",
    ]


def run_section(runs: list[tuple[str, dict]]) -> list[str]:
    """The long runs' table."""
    steps = runs[0][1]["steps"] if runs else 0
    return [
        "## Long runs",
        "",
        f"The plant and controller coupled in a plain fmpy loop (as examples/fmpy_loop.py: "
        f"the controller reads the plant's theta1, omega1, tau_a, the plant the controller's "
        f"E; both step 0.01 s), {steps} steps (the 60° step, law 2, held for "
        f"{steps * STEP:g} s), RSS after initialization and every {steps // 10} steps:",
        "",
        "| pair | steps | RSS at start [kB] | at 10 % [kB] | at the end [kB] | "
        "growth from 10 % to the end [kB] | µs per step | theta1 at the end [rad] |",
        "|---|---|---|---|---|---|---|---|",
        *(run_row(label, m)[0] for label, m in runs),
        "",
    ]


def where_section(traces: dict[str, dict], python: dict[str, dict]) -> list[str]:
    """Where a Python FMU's growth is kept: the traced sites and the wrappers' source lines."""
    fmi2 = [n for n in traces if not n.endswith("3")]
    traced = " and ".join(f"{traces[n]['bytes']:.0f}" for n in fmi2)
    slopes = " and ".join(f"{python[n]['per_cycle']:.0f}" for n in fmi2 if n in python)
    return [
        "## Where a Python FMU's growth is kept",
        "",
        "What the lifecycles leave allocated, per lifecycle (tracemalloc over the second "
        "half of 2N lifecycles, after a 50-lifecycle warm-up, gc.collect() before each "
        "snapshot), in all and at the largest sites: the "
        "innermost line of the FMU's own code, or the FMI function during which a wrapper's "
        "C++ code allocated it (no Python frame of its own):",
        "",
        "| FMU | where | B per lifecycle | blocks per lifecycle | |",
        "|---|---|---|---|---|",
        *(row for name, m in traces.items() for row in trace_rows(name, m)),
        "",
        f"**pythonfmu 0.7.0 (FMI 2.0), {traced} B per lifecycle traced, {slopes} B of RSS** "
        "(FingerPlant, BacksteppingController), is kept by "
        "the wrapper's C++ code in fmi2Instantiate, in `findClass` of "
        "pythonfmu-export/src/pythonfmu/PySlaveInstance.cpp of PythonFMU's published "
        "source (the wheel ships only the compiled libpythonfmu-export.so, whose calls, in "
        "order, are those of this source; the line numbers are the source's). "
        "For every instance it evaluates the entry module's source again into a new "
        "namespace and walks the `__mro__` of every class bound there:",
        "",
        "- line 89, `PyObject* pMROList = PySequence_List(pMroAttribute);`: a list of the "
        "MRO, never released; it holds a reference to each of the 7 classes of the slave "
        "class's MRO (FingerPlant, PlantLogic, _ContractSlave, ContractLogic, Fmi2Slave, "
        "ABC, object), the class reference per instance that tests/test_python_versions.py "
        "counts;",
        "- line 94, `PyBytes_AsString(PyUnicode_AsUTF8String(PyObject_Repr(pItem)))`: for "
        "each of the 7, the class's repr (a str such as "
        "`<class '_fingerplant_d47b7a1ce4.slave_logic.PlantLogic'>`) and its UTF-8 bytes, "
        "neither released;",
        "- line 101, `PyUnicode_AsUTF8String(key)`: the slave class's name as bytes, not "
        "released.",
        "",
        "Nothing on the Python side owns these objects (the strings and bytes are not even "
        "tracked by the garbage collector), so the slave code cannot release them; their "
        "size follows the length of the slave class's MRO and of its module's name. The "
        "fix belongs in the wrapper (a Py_DECREF of each). A metaclass answering a cached "
        "repr would spare the strings of the project's four classes, not their bytes, the "
        "list or the reprs of Fmi2Slave, ABC and object; the project does not do it.",
        "",
        *wrapper_notes(traces, python),
    ]


def wrapper_notes(traces: dict[str, dict], python: dict[str, dict]) -> list[str]:
    """sys.path's growth, stopped; pythonfmu3's wrapper; the figures of earlier runs."""
    fmi3 = [n for n in traces if n.endswith("3")]
    traced = " and ".join(f"{traces[n]['bytes']:.0f}" for n in fmi3)
    slopes = " and ".join(f"{python[n]['per_cycle']:.1f}" for n in fmi3 if n in python)
    return [
        "Both wrappers also insert the resources folder at the front of sys.path for every "
        "instance, `PyList_Insert(sys_path, 0, PyUnicode_FromString(resourceLocation()"
        ".c_str()))` (line 148 of the same file, in PySlaveInstance's constructor; "
        "pythonfmu3 0.3.4's constructor does the same), and never release the string: "
        "sys.path grew by one entry per instance. That part the project stops: the slave's "
        "constructor (`ContractLogic.__init__` in fmu_src/slave_logic.py, through "
        "`drop_repeated_resources_path` in fmu_src/pythonfmu_fixes.py) takes the entry out "
        "again when the same folder is further down sys.path, and releases the wrapper's "
        "reference when it is the only other one: sys.path keeps the first instance's "
        "entry (the lifecycle tables' 1) and no other (the traced lifecycles' +0).",
        "",
        f"**pythonfmu3 0.3.4 (FMI 3.0): {traced} B per lifecycle traced, {slopes} B per "
        "lifecycle of RSS** (FingerPlant3, BacksteppingController3). Its wrapper finds the "
        "class in the source text (`findClassName`, a regular expression) and keeps "
        "nothing of the MRO; with the sys.path entry taken out, nothing of an instance "
        "stays. The sites listed for it, under one block per lifecycle during "
        "fmi3InstantiateCoSimulation and fmi3DoStep, are offset by what other sites give "
        "back (the total, first): free lists and caches settling, not traced to a "
        "source line here.",
        "",
        "Earlier figures of 1.3 kB per lifecycle in a plain process and up to 5.2 kB inside "
        "pytest came from 1000 lifecycles that also made a new fmpy FMU2Slave and unloaded "
        "the library each time (fmpy's freeInstance does), with sys.path still growing. "
        "The pytest figure is not reproduced here: tests/test_memory.py measures in a "
        "child process, outside pytest's heap.",
        "",
    ]


def measure_all(build: Path, args: argparse.Namespace) -> dict:
    """Every measurement, one child process each, in order; progress on stderr."""
    def one(what: str, mode: str, paths: list[Path], n: int) -> dict:
        start = time.perf_counter()
        m = measure(mode, paths, n)
        print(f"{what}: {time.perf_counter() - start:.0f} s", file=sys.stderr)
        return m

    fmu = {name: build / f"{name}.fmu" for name in NATIVE + PYTHON}
    return {
        "native": {n: one(n, "lifecycles", [fmu[n]], args.native_cycles) for n in NATIVE},
        "fresh": {n: one(f"{n} fresh", "fresh", [fmu[n]], args.fresh_cycles) for n in NATIVE},
        "python": {n: one(n, "lifecycles", [fmu[n]], args.python_cycles) for n in PYTHON},
        "traces": {n: one(f"{n} traced", "trace", [fmu[n]], args.trace_cycles) for n in PYTHON},
        "runs": [(label, one(label, "run", [fmu[p], fmu[c]], args.steps))
                 for label, p, c in PAIRS],
    }


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["--child"]:
        return child_main(argv[1:])
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--build-dir", type=Path, default=Path("build"))
    parser.add_argument("--native-cycles", type=int, default=100_000)
    parser.add_argument("--python-cycles", type=int, default=10_000)
    parser.add_argument("--fresh-cycles", type=int, default=2_000)
    parser.add_argument("--trace-cycles", type=int, default=500)
    parser.add_argument("--steps", type=int, default=1_000_000)
    parser.add_argument("--out", type=Path, default=Path("docs/memory.md"))
    parser.add_argument("--json", type=Path, help="also write every measurement here")
    parser.add_argument("--from-json", type=Path,
                        help="write the page from a measurement --json saved; measure nothing")
    args = parser.parse_args(argv)
    if args.from_json:
        m = json.loads(args.from_json.read_text())
    else:
        from write_performance import load

        meta = about(args)
        m = measure_all(args.build_dir.resolve(), args)
        m["about"] = {**meta, "load_after": load()}
        if args.json:
            args.json.write_text(json.dumps(m, indent=1))
    lines = [*header(m["about"]), *targets(m["native"], m["runs"]),
             *lifecycle_sections(m["native"], m["fresh"], m["python"]),
             *run_section(m["runs"]), *where_section(m["traces"], m["python"])]
    args.out.write_text("\n".join(lines))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
