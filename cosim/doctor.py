"""`cosim doctor`: the environment a non-Python host needs to run our pythonfmu FMUs, for
this machine, and a check that the built FMUs load.

A pythonfmu FMU's binary embeds the Python interpreter it finds in the host process. A
Python host (fmpy) has one already; a C/C++ host (Simulink, OMSimulator, fmusim, a plain
C program) needs: on Linux, libpython preloaded (LD_PRELOAD) because the FMU binary does
not link it; PYTHONHOME, the interpreter's prefix; PYTHONPATH, the site-packages of the
virtual environment when the model imports packages from it; on Windows, the folder of
the Python DLL on PATH. The native plant FMU needs none of this.
"""

from __future__ import annotations

import os
import sys
import sysconfig
from pathlib import Path


def host_environment() -> dict[str, str]:
    """Variables a non-Python host process needs for our pythonfmu FMUs on this machine."""
    env: dict[str, str] = {}
    site = [p for p in sys.path if p.endswith("site-packages")]
    env["PYTHONHOME"] = sys.base_prefix
    if site:
        env["PYTHONPATH"] = os.pathsep.join(site)
    if sys.platform.startswith("win"):
        env["PATH"] = os.pathsep.join([sys.base_prefix, "%PATH%"])
    else:
        libdir = sysconfig.get_config_var("LIBDIR") or ""
        lib = sysconfig.get_config_var("INSTSONAME") or sysconfig.get_config_var("LDLIBRARY")
        if sysconfig.get_config_var("Py_ENABLE_SHARED") and lib:
            env["LD_PRELOAD"] = str(Path(libdir) / lib)
    return env


def exports(env: dict[str, str]) -> str:
    """The settings as shell lines (Windows: `set`)."""
    if sys.platform.startswith("win"):
        return "\n".join(f"set {k}={v}" for k, v in env.items())
    return "\n".join(f"export {k}='{v}'" for k, v in env.items())


def check_fmus(paths: list[Path]) -> list[tuple[Path, str]]:
    """Check each FMU's file (cosim.master.fmu_files: zip, modelDescription, a binary for this
    platform), then load, initialize and step it once with fmpy: (path, 'ok' or what
    failed, in words)."""
    from fmpy import simulate_fmu

    from cosim.master.errors import UserError
    from cosim.master.fmu_files import check_fmu

    out = []
    for path in paths:
        try:
            check_fmu(path)
        except UserError as exc:
            out.append((path, str(exc)))
            continue
        try:
            simulate_fmu(str(path), stop_time=0.02, output_interval=0.01)
            out.append((path, "ok"))
        except Exception as exc:  # noqa: BLE001 - a report of what failed, for each FMU
            out.append((path, f"does not run in fmpy's simulate_fmu (0.02 s): {exc}"))
    return out


def report(build_dir: Path) -> tuple[str, bool]:
    """The doctor's text, and whether every FMU found loaded."""
    env = host_environment()
    lines = [
        f"Python: {sys.executable} ({sys.version.split()[0]})",
        "",
        "Environment for a non-Python host (Simulink, OMSimulator, a C program) "
        "running the pythonfmu FMUs:",
        exports(env),
    ]
    if "LD_PRELOAD" not in env and not sys.platform.startswith("win"):
        lines.append("# this Python has no shared libpython: a C host cannot embed it; "
                     "use a Python built with --enable-shared or the native plant")
    fmus = sorted(Path(build_dir).glob("*.fmu"))
    ok = True
    lines.append("")
    if not fmus:
        lines.append(f"no FMUs in {build_dir}: run `python build_fmu.py` first")
        ok = False
    for path, status in check_fmus(fmus):
        lines.append(f"{path}: {status}")
        ok &= status == "ok"
    return "\n".join(lines), ok
