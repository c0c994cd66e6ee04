"""Writes docs/performance.md: the cost of a communication step on this machine, measured now.

Run from the project folder, with the project installed:

    python docs/write_performance.py [--build-dir build] [--repeats 5] [--out docs/performance.md]

It builds all eight FMUs (`python build_fmu.py`), runs `cosim bench --profile` on them,
holds its medians to the targets (`TARGETS`: the bench itself states none), runs `cosim bench
--peers` (the pythonfmu pair and both native pairs in the other masters installed, side by
side with ours), and times the 10 s cubic through the master for every FMU pair; the page
records the date, the machine (CPU model, cores) and the load average before and after,
since the machine's other work moves every figure.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import time
from datetime import datetime, timezone
from pathlib import Path

# (label, plant FMU, controller FMU, interface) of the pairs timed through cosim.api
PAIRS = (
    ("pythonfmu pair (FMI 2.0)", "FingerPlant", "BacksteppingController", "cs"),
    ("pythonfmu3 pair (FMI 3.0)", "FingerPlant3", "BacksteppingController3", "cs"),
    ("native plant + pythonfmu controller", "FingerPlantNative", "BacksteppingController", "cs"),
    ("native pair (FMI 2.0)", "FingerPlantNative", "BacksteppingControllerNative", "cs"),
    ("native pair (FMI 3.0)", "FingerPlantNative3", "BacksteppingControllerNative3", "cs"),
    ("native Model Exchange plant + native controller (FMI 2.0)", "FingerPlantNative",
     "BacksteppingControllerNative", "me"),
)
STEPS = 1000  # communication steps of the 10 s cubic at 0.01 s

# What the measurements are held to: (target, its figure from the measures [µs per step,
# ratios, runs/s] or None when it did not run, the comparison, the bound, the command that
# measures it). `cosim bench` prints the figures; whether they meet these is said here only.
BENCH = "cosim bench"
PEERS = "cosim bench --peers"
SWEEP = "cosim sweep --runs 2000 --workers 2 --plant FingerPlantNative.fmu --controller ..."


def _ratio(m: dict, pair: str, master: str) -> float | None:
    """Ours against `master` on `pair` in `cosim bench --peers` (None: not measured)."""
    return m.get("peers", {}).get((pair, master))


TARGETS = (
    ("(a)/(c): the pythonfmu pair against its FMI call floor",
     lambda m: m["a"] / m["c"], "<=", 3.0, BENCH),
    ("(d)/(a): plain Python with solve_ivp per step against the pythonfmu pair",
     lambda m: m["d"] / m["a"], ">=", 10.0, BENCH),
    ("(a): µs per step, the pythonfmu pair", lambda m: m["a"], "<=", 100.0, BENCH),
    ("(b): µs per step, the native plant with the pythonfmu controller",
     lambda m: m.get("b"), "<=", 30.0, BENCH),
    ("(e): µs per step, the native pair", lambda m: m.get("e"), "<=", 10.0, BENCH),
    ("(e)/(e0): the native pair against its FMI call floor",
     lambda m: m["e"] / m["e0"] if "e" in m and "e0" in m else None, "<=", 1.5, BENCH),
    ("(e0): µs per step, the stepping loop's own floor (two trivial native FMUs)",
     lambda m: m.get("e0"), "<=", 2.0, BENCH),
    ("native pair (FMI 2.0): ours / ecos", lambda m: _ratio(m, "native pair (FMI 2.0)", "ecos"),
     "<=", 0.8, PEERS),
    ("native pair (FMI 2.0): ours / OMSimulator",
     lambda m: _ratio(m, "native pair (FMI 2.0)", "OMSimulator"), "<=", 0.6, PEERS),
    ("native pair (FMI 3.0): ours / ecos", lambda m: _ratio(m, "native pair (FMI 3.0)", "ecos"),
     "<=", 0.8, PEERS),
    ("native pair (FMI 3.0): ours / OMSimulator",
     lambda m: _ratio(m, "native pair (FMI 3.0)", "OMSimulator"), "<=", 0.6, PEERS),
    ("pythonfmu pair (FMI 2.0): ours / OMSimulator",
     lambda m: _ratio(m, "pythonfmu pair (FMI 2.0)", "OMSimulator"), "<=", 0.9, PEERS),
    ("runs per second, a sweep of the native pair (10 s cubic each) on 2 local workers",
     lambda m: m.get("sweep"), ">=", 400.0, SWEEP),
)

# Why a target is not met, where the reason is known (said on the page only when it is not)
WHY_NOT = {
    TARGETS[0][0]: "(c) is pythonfmu's bare FMI calls, a few µs since the C stepping loop; "
    "(a) - (c) is what our two Python FMUs do on top: the models' arithmetic (the plant's "
    "ETDRK4 step, law 2 with its two predictions of the plant) and the slaves' checks of "
    "every call, spread over many small functions with no one of them holding most of the "
    "time (\"where a step of (a) goes\", in the bench output above). Three times (c) would "
    "leave that code a third of its time now; CPython runs each of its floating-point "
    "operations as bytecode, fewer operations would change the outputs' bits, and moving "
    "the model's terms into the stepping code would give its equations a second home",
    TARGETS[3][0]: "law 2's two predictions of the plant in the Python controller cost about "
    "17 µs per step on their own",
    TARGETS[5][0]: "a bound set when the floor was the Python loop's 8 µs: the C loop's floor "
    "(e0) is a fraction of a µs, and (e) - (e0) is the two C models' own work (the plant's "
    "integrator, the law), about 1 µs per step",
}


def target_rows(measures: dict) -> list[str]:
    """Markdown rows: each target, its command, the figure measured, whether it is met."""
    rows = []
    for what, figure, op, bound, command in TARGETS:
        value = figure(measures)
        if value is None:
            rows.append(f"| {what} | `{command}` | {op} {bound:g} | not measured | - |")
            continue
        met = value <= bound if op == "<=" else value >= bound
        margin = value / bound
        verdict = (f"yes ({margin:.2f} of the bound)" if met else
                   f"no ({margin:.2f} of the bound){': ' + WHY_NOT[what] if what in WHY_NOT else ''}")
        rows.append(f"| {what} | `{command}` | {op} {bound:g} | {value:.2f} | {verdict} |")
    return rows


def cpu_model() -> str:
    """The CPU's model name from /proc/cpuinfo, or what platform knows elsewhere."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def load() -> str:
    """The 1, 5 and 15 minute load averages."""
    return ", ".join(f"{x:.2f}" for x in os.getloadavg())


def commit() -> str:
    """The checked-out commit, when this is a git clone."""
    try:
        out = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                             text=True, check=True)
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return out.stdout.strip()


def _summary(values: list[float]) -> str:
    """median (min–max), one decimal."""
    return f"{statistics.median(values):.1f} ({min(values):.1f}–{max(values):.1f})"


def time_pairs(build: Path, repeats: int) -> list[str]:
    """Markdown rows: µs per step of each pair, the whole call and the stepping loop alone."""
    from cosim.studies.scenarios import run_scenario

    rows = []
    for label, plant, controller, interface in PAIRS:
        whole, loop = [], []
        for _ in range(repeats):
            start = time.perf_counter()
            run = run_scenario(build / f"{plant}.fmu", build / f"{controller}.fmu", "cubic", 2,
                               echo=None, interface=interface)
            whole.append((time.perf_counter() - start) / STEPS * 1e6)  # µs
            loop.append(run.result.wall_time / STEPS * 1e6)  # µs
            if run.result.status != "ok":
                raise RuntimeError(f"{label}: the run ended {run.result.status}: "
                                   f"{run.result.message}")
        rows.append(f"| {label} | {_summary(loop)} | {_summary(whole)} |")
    return rows


def run_bench(build: Path, repeats: int) -> tuple[str, dict[str, float]]:
    """`cosim bench` on the FMUs in build: its output and each case's median µs per step."""
    medians_file = build / "bench_medians.json"
    out = subprocess.run(
        ["cosim", "bench", "--build-dir", str(build), "--repeats", str(repeats),
         "--native", str(build / "FingerPlantNative.fmu"),
         "--native-controller", str(build / "BacksteppingControllerNative.fmu"),
         "--json", str(medians_file), "--profile"],
        capture_output=True, text=True, check=True).stdout
    text = "\n".join(line for line in out.splitlines() if not line.startswith("building "))
    return text, json.loads(medians_file.read_text())["medians_us"]


def run_peers(build: Path, repeats: int = 3) -> tuple[str, str, dict]:
    """`cosim bench --peers` on the FMUs in build: its table, when it was measured, and ours
    against each master ({(pair, master): ratio})."""
    when = f"{datetime.now(timezone.utc):%Y-%m-%d %H:%M} UTC"
    answers = build / "bench_peers.json"
    out = subprocess.run(
        ["cosim", "bench", "--peers", "--build-dir", str(build), "--repeats", str(repeats),
         "--native", str(build / "FingerPlantNative.fmu"),
         "--native-controller", str(build / "BacksteppingControllerNative.fmu"),
         "--json", str(answers)],
        capture_output=True, text=True, check=True).stdout
    text = "\n".join(line for line in out.splitlines() if not line.startswith("building "))
    ratios = {}
    for pair in json.loads(answers.read_text())["peers"]:
        for master, run in pair["masters"].items():
            if pair["ours_us"] and run["us"]:
                # "OMSimulator (OMSimulator 3.0.0.post110)": the master's name before its package
                ratios[(pair["pair"], master.split(" (")[0])] = pair["ours_us"] / run["us"]
    return text, when, ratios


def run_sweep(build: Path, runs: int = 2000) -> tuple[float, str]:
    """Runs per second of a `cosim sweep` of the native pair on 2 local workers, and the
    line that says so."""
    import re
    import tempfile

    with tempfile.TemporaryDirectory(prefix="sweep_rate_") as out:
        done = subprocess.run(
            ["cosim", "sweep", "--runs", str(runs), "--workers", "2", "--plant",
             str(build / "FingerPlantNative.fmu"), "--controller",
             str(build / "BacksteppingControllerNative.fmu"), "--out", out],
            capture_output=True, text=True, stdin=subprocess.DEVNULL)
    line = next(ln for ln in done.stdout.splitlines() if "runs/s" in ln)
    return float(re.search(r"([0-9.]+) runs/s", line)[1]), line.split("; wrote")[0]


def _head(repeats: int, load_before: str) -> list[str]:
    """The title of docs/performance.md, and when, where and on what it was measured."""
    return [
        "# Performance",
        "",
        f"Written by `python docs/write_performance.py --repeats {repeats}`; "
        "run it again to measure another machine.",
        "",
        f"- date: {datetime.now(timezone.utc):%Y-%m-%d %H:%M} UTC, commit {commit()}",
        f"- machine: {cpu_model()}, {os.cpu_count()} cores, {platform.system()} "
        f"{platform.release()}",
        f"- Python {platform.python_version()}",
        f"- load average (1, 5, 15 min): {load_before} before, {load()} after",
        "",
    ]


def page(repeats: int, bench: str, measures: dict, pairs: list[str],
         load_before: str, peers: tuple[str, str], sweep: str) -> list[str]:
    """The lines of docs/performance.md."""
    return [
        *_head(repeats, load_before),
        "## `cosim bench`",
        "",
        "The 10 s cubic (1000 steps of 0.01 s); the cases are those of `cosim bench --help` "
        "and docs/cosimulation.md, \"Bench\": each against its floor, the native pair "
        "in the other masters installed here, and where a step of (a) goes (cProfile's own "
        "time of one run, by group, scaled to (a)'s median: cProfile's cost per call "
        "inflates the groups of many small calls).",
        "",
        "```",
        bench,
        "```",
        "",
        "## Targets",
        "",
        "What the measurements on this page are held to (`TARGETS` in "
        "docs/write_performance.py; the commands print the figures and their ratios, not "
        "these), each with the command that measures it; a ratio's margin is the figure "
        "over the bound:",
        "",
        "| target | command | bound | measured | met |",
        "|---|---|---|---|---|",
        *target_rows(measures),
        "",
        "## Every pair through the master",
        "",
        f"The 10 s cubic, law 2, recording the default columns in memory, {repeats} runs "
        "per pair (`cosim.studies.scenarios.run_scenario`): the stepping loop "
        "(`RunResult.wall_time`: initialization, steps, recording) and the whole call "
        "(loading and freeing the FMUs, metrics too), each divided by the 1000 steps:",
        "",
        "| plant + controller | loop, µs per step, median (min–max) | whole call, µs per step |",
        "|---|---|---|",
        *pairs,
        "",
        "## The same loop in other masters",
        "",
        f"`cosim bench --peers`, measured {peers[1]}: the pythonfmu pair and the native FMI "
        "2.0 and 3.0 pairs in our master and in every other master installed here, each "
        "peer run in a process of its own, the stepping loop alone; `ours / it` above 1 "
        "means ours is the slower. theta1 at 10 s against our run of the peer's ordering "
        "shows that each ran the same loop.",
        "",
        "```",
        peers[0],
        "```",
        "",
        "## A sweep",
        "",
        f"`{SWEEP.replace('...', 'BacksteppingControllerNative.fmu')}` (the mismatch "
        f"study, each run the 10 s cubic): {sweep}. Through a scheduler started apart, "
        "with 1, 2 and 4 worker processes: `bash docs/sweep_throughput.sh`, measured in "
        "docs/sweeps.md, \"Throughput\".",
        "",
    ]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--build-dir", type=Path, default=Path("build"))
    parser.add_argument("--repeats", type=int, default=5, help="runs per case (default: 5)")
    parser.add_argument("--out", type=Path, default=Path("docs/performance.md"))
    args = parser.parse_args(argv)
    build = args.build_dir.resolve()
    subprocess.run([sys.executable, "build_fmu.py", "--out", str(build)], check=True,
                   stdout=subprocess.DEVNULL)
    load_before = load()
    bench, medians = run_bench(build, args.repeats)
    pairs = time_pairs(build, args.repeats)
    text, when, ratios = run_peers(build)
    rate, sweep = run_sweep(build)
    measures = {**medians, "peers": ratios, "sweep": rate}
    args.out.write_text("\n".join(page(args.repeats, bench, measures, pairs, load_before,
                                        (text, when), sweep)))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
