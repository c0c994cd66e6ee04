"""The C hosts of tests/host (no Python in their process), compiled and run for a test.

loop_host.c (FMI 2.0) and loop_host3.c (FMI 3.0) run the plant/controller loop and print a
first line "python: absent|present" and a row per communication point; fmu_host.c loads
and unloads one FMU repeatedly.
"""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

from fmpy import extract, read_model_description

HOST_DIR = Path(__file__).parent / "host"
WIN64_HOST_CC = "x86_64-w64-mingw32-gcc"
WINE = shutil.which("wine64") or next(
    (p for p in ("/usr/lib/wine/wine64",) if os.access(p, os.X_OK)), None)
LOOP_PORTS = ("theta1", "omega1", "tau_a", "E")  # each FMU's value references, in this order


def fmi_headers() -> Path:
    """fmpy's copy of the FMI 2.0 and 3.0 headers."""
    import fmpy

    return Path(fmpy.__file__).parent / "c-code"


def compile_host(cc: str, source: str, out_dir: Path, win64: bool = False) -> Path:
    """tests/host/<source>.c compiled into out_dir: with cc for Linux, or statically with
    mingw-w64 for Windows (win64)."""
    src = str(HOST_DIR / f"{source}.c")
    if win64:
        exe = out_dir / f"{source}.exe"
        cmd = [WIN64_HOST_CC, "-std=c99", "-O1", "-static", f"-I{fmi_headers()}", "-o", str(exe), src]
    else:
        exe = out_dir / source
        cmd = [cc, "-std=c99", "-O1", "-Wall", f"-I{fmi_headers()}", "-o", str(exe), src, "-ldl"]
    subprocess.run(cmd, check=True)
    return exe


def loop_host_args(pair: tuple[Path, Path], tmp: Path, prefix: str = "") -> list[str]:
    """The loop host's arguments for a (plant, controller) pair of either FMI version:
    each FMU's unzipped folder (prefix: 'Z:' under Wine), model identifier and GUID or
    instantiation token, 1000 steps, then each FMU's value references of LOOP_PORTS."""
    args = []
    mds = [read_model_description(str(f)) for f in pair]
    for fmu, md, which in zip(pair, mds, ("plant", "controller")):
        d = extract(str(fmu), str(tmp / which))
        token = md.instantiationToken if md.fmiVersion == "3.0" else md.guid
        args += [prefix + str(d), md.coSimulation.modelIdentifier, token]
    args.append("1000")
    for md in mds:
        vr = {v.name: v.valueReference for v in md.modelVariables}
        args += [str(vr[n]) for n in LOOP_PORTS]
    return args


def without_python_env() -> dict[str, str]:
    """This process's environment without what would put a Python into the host's."""
    return {k: v for k, v in os.environ.items() if not k.startswith(("PYTHON", "LD_PRELOAD"))}


def loop_rows(stdout: str) -> tuple[str, list[list[float]]]:
    """The loop host's first line and its rows of numbers (the time column left out)."""
    lines = stdout.splitlines()
    return lines[0], [[float(v) for v in ln.split()[1:]] for ln in lines[1:]]


def max_difference(a: list[list[float]], b: list[list[float]]) -> float:
    """The largest difference between two tables of the same shape."""
    return max(abs(x - y) for ra, rb in zip(a, b, strict=True) for x, y in zip(ra, rb, strict=True))


def linux_and_wine_rows(cc: str, source: str, pair: tuple[Path, Path], tmp: Path
                        ) -> tuple[list[list[float]], list[list[float]]]:
    """The loop host's rows on Linux and, built with mingw-w64, under Wine, on the same
    (plant, controller) pair (which must carry its win64 DLLs); neither has a Python."""
    linux = subprocess.run([str(compile_host(cc, source, tmp)), *loop_host_args(pair, tmp / "l")],
                           capture_output=True, text=True, timeout=120, check=True)
    env = dict(os.environ, WINEDEBUG="-all", WINEPREFIX=str(tmp / "wineprefix"))
    win = subprocess.run([WINE, str(compile_host(cc, source, tmp, win64=True)),
                          *loop_host_args(pair, tmp / "w", "Z:")],
                         capture_output=True, text=True, timeout=300, env=env)
    assert win.returncode == 0, win.stderr[-2000:]
    (lp, lrows), (wp, wrows) = loop_rows(linux.stdout), loop_rows(win.stdout)
    assert lp == wp == "python: absent"
    return lrows, wrows
