"""Writes docs/performance.md: the cost of a communication step on this machine, measured now.

Run from the project folder, with the project installed:

    python docs/write_performance.py [--build-dir build] [--repeats 5] [--out docs/performance.md]

It builds all eight FMUs (`python build_fmu.py`), runs `cosim bench` on them, holds its
medians to the targets (`TARGETS`: the bench itself states none), runs `cosim bench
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

# What the bench's medians are held to: (target, its figure from the medians [µs per step]
# or None when a case did not run, the comparison, the bound). `cosim bench` prints the
# figures; whether they meet these is said here only.
TARGETS = (
    ("(a)/(c): the pythonfmu pair against its FMI call floor",
     lambda m: m["a"] / m["c"], "<=", 5.0),
    ("(d)/(a): plain Python with solve_ivp per step against the pythonfmu pair",
     lambda m: m["d"] / m["a"], ">=", 10.0),
    ("(a): µs per step, the pythonfmu pair", lambda m: m["a"], "<=", 100.0),
    ("(b): µs per step, the native plant with the pythonfmu controller",
     lambda m: m.get("b"), "<=", 30.0),
    ("(e): µs per step, the native pair", lambda m: m.get("e"), "<=", 10.0),
    ("(e)/(e0): the native pair against its FMI call floor",
     lambda m: m["e"] / m["e0"] if "e" in m and "e0" in m else None, "<=", 1.5),
)


def target_rows(medians: dict[str, float]) -> list[str]:
    """Markdown rows: each target, the figure measured, whether it is met."""
    rows = []
    for what, figure, op, bound in TARGETS:
        value = figure(medians)
        if value is None:
            rows.append(f"| {what} | {op} {bound:g} | not measured | - |")
            continue
        met = value <= bound if op == "<=" else value >= bound
        rows.append(f"| {what} | {op} {bound:g} | {value:.2f} | {'yes' if met else 'no'} |")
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
         "--json", str(medians_file)],
        capture_output=True, text=True, check=True).stdout
    text = "\n".join(line for line in out.splitlines() if not line.startswith("building "))
    return text, json.loads(medians_file.read_text())["medians_us"]


def run_peers(build: Path, repeats: int = 3) -> tuple[str, str]:
    """`cosim bench --peers` on the FMUs in build: its table and when it was measured."""
    when = f"{datetime.now(timezone.utc):%Y-%m-%d %H:%M} UTC"
    out = subprocess.run(
        ["cosim", "bench", "--peers", "--build-dir", str(build), "--repeats", str(repeats),
         "--native", str(build / "FingerPlantNative.fmu"),
         "--native-controller", str(build / "BacksteppingControllerNative.fmu")],
        capture_output=True, text=True, check=True).stdout
    text = "\n".join(line for line in out.splitlines() if not line.startswith("building "))
    return text, when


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


def page(repeats: int, bench: str, medians: dict[str, float], pairs: list[str],
         load_before: str, peers: tuple[str, str]) -> list[str]:
    """The lines of docs/performance.md."""
    return [
        *_head(repeats, load_before),
        "## `cosim bench`",
        "",
        "The 10 s cubic (1000 steps of 0.01 s); the cases are those of `cosim bench --help` "
        "and docs/cosimulation.md, \"Bench\": each against its floor, and the native pair "
        "in the other masters installed here.",
        "",
        "```",
        bench,
        "```",
        "",
        "## Targets",
        "",
        "What the bench's medians above are held to (`TARGETS` in docs/write_performance.py; "
        "`cosim bench` itself prints the figures and their ratios, not these):",
        "",
        "| target | bound | measured | met |",
        "|---|---|---|---|",
        *target_rows(medians),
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
        "Sweeps through Dask (runs per second with 1, 2 and 4 worker processes): "
        "`bash docs/sweep_throughput.sh`, measured in docs/sweeps.md, \"Throughput\".",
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
    peers = run_peers(build)
    args.out.write_text("\n".join(page(args.repeats, bench, medians, pairs, load_before,
                                        peers)))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
