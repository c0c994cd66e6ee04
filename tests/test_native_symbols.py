"""The native binaries export the FMI functions and nothing else.

A host process may already hold a library that defines a name our C sources use
internally (the FMI project's fmusim links libxml2, whose old SAX1 API exports `reference`,
`characters`, `comment`, ...). If the FMU exported its internals, the dynamic linker could
bind the FMU's own calls to the host's definitions. These tests read the export tables of
every native binary (nm for ELF, objdump for PE), compare them with the functions the FMI
headers declare, and run the native pairs in a C host after a library that defines every
internal name of the FMUs was loaded into the global scope first (LD_PRELOAD): the results
must be those of a plain run, bit for bit. A copy of the sources with the hiding taken out
shows what the check catches.
"""

from __future__ import annotations

import re
import shutil
import subprocess
import zipfile
from pathlib import Path

import fmpy
import pytest
from c_hosts import compile_host, loop_host_args, without_python_env
from fmpy import extract

from cosim.build.native import NATIVE3_FMUS, NATIVE_FMUS, WIN64_CC

pytestmark = [pytest.mark.slow,  # compiles the shipped sources and C hosts, runs them
              pytest.mark.skipif(shutil.which("nm") is None, reason="no nm (binutils)")]
HEADERS = Path(fmpy.__file__).parent / "c-code"
WIN64_OBJDUMP = "x86_64-w64-mingw32-objdump"
# names the C toolchain itself puts into a shared library (crtstuff), not the FMU's sources
_TOOLCHAIN = {"deregister_tm_clones", "register_tm_clones", "frame_dummy"}


def _declared(version: str) -> set[str]:
    """The FMI functions fmpy's copy of the standard's header declares for export."""
    text = (HEADERS / f"fmi{version}Functions.h").read_text()
    names = set(re.findall(rf"FMI{version}_Export\s+\w+TYPE\s+(fmi{version}\w+)\s*;", text))
    assert len(names) == {"2": 44, "3": 75}[version]  # FMI 2.0 CS+ME; FMI 3.0: all of them
    return names


def _elf_exports(so: Path) -> set[str]:
    out = subprocess.run(["nm", "-D", "--defined-only", str(so)], capture_output=True, text=True,
                         check=True).stdout
    return {ln.split()[-1] for ln in out.splitlines() if ln.strip()}


def _pe_exports(dll: Path) -> set[str]:
    out = subprocess.run([WIN64_OBJDUMP, "-p", str(dll)], capture_output=True, text=True,
                         check=True).stdout
    table = out.split("[Ordinal/Name Pointer] Table", 1)[1].split("\n\n", 1)[0]
    return {ln.split()[-1] for ln in table.splitlines()[1:] if ln.strip()}


def _internal_names(so: Path) -> set[str]:
    """Every function and variable the binary defines, from its full symbol table
    (hidden and file-local ones included), but the FMI functions and the toolchain's."""
    out = subprocess.run(["nm", "--defined-only", str(so)], capture_output=True, text=True,
                         check=True).stdout
    names = set()
    for ln in out.splitlines():
        parts = ln.split()
        if len(parts) == 3 and parts[1] in "tTdDrRbB" and re.fullmatch(r"[A-Za-z]\w*", parts[2]):
            names.add(parts[2])
    return {n for n in names if not n.startswith(("fmi2", "fmi3"))} - _TOOLCHAIN


def _binaries(fmu: Path, suffix: str) -> list[tuple[str, bytes]]:
    with zipfile.ZipFile(fmu) as z:
        return [(n, z.read(n)) for n in z.namelist() if n.startswith("binaries/") and n.endswith(suffix)]


@pytest.mark.parametrize("name", [*NATIVE_FMUS, *NATIVE3_FMUS])
def test_linux_binaries_export_exactly_the_fmi_functions(natives, name, tmp_path):
    version = "3" if name.endswith("3") else "2"
    (arcname, data), = _binaries(natives[name], ".so")
    so = tmp_path / Path(arcname).name
    so.write_bytes(data)
    assert _elf_exports(so) == _declared(version)
    assert len(_internal_names(so)) > 30  # the internals are there, only not exported


@pytest.mark.parametrize("name", [*NATIVE_FMUS, *NATIVE3_FMUS])
@pytest.mark.skipif(shutil.which(WIN64_OBJDUMP) is None or shutil.which(WIN64_CC) is None,
                    reason="mingw-w64 not installed (.ci/run installs it)")
def test_win64_dlls_export_exactly_the_fmi_functions(natives, name, tmp_path):
    version = "3" if name.endswith("3") else "2"
    (arcname, data), = _binaries(natives.win64(name), ".dll")
    dll = tmp_path / Path(arcname).name
    dll.write_bytes(data)
    assert _pe_exports(dll) == _declared(version)


def _plain_build(cc: str, sources: Path, out: Path, hide: bool = True) -> None:
    """What another tool's build of the shipped sources makes: cc -shared -fPIC, none of our
    flags. hide=False first takes the hiding out of visibility.h (the negative control)."""
    if not hide:
        text = (sources / "visibility.h").read_text()
        (sources / "visibility.h").write_text(
            text.replace('_Pragma("GCC visibility push(hidden)")', "")
                .replace('_Pragma("GCC visibility pop")', ""))
    c_files = sorted(str(p) for p in sources.glob("*.c"))
    subprocess.run([cc, "-shared", "-fPIC", "-O2", f"-I{sources}", "-o", str(out), *c_files, "-lm"],
                   check=True, capture_output=True)


@pytest.mark.parametrize("name", [*NATIVE_FMUS, *NATIVE3_FMUS])
def test_a_plain_build_of_the_shipped_sources_exports_only_fmi_functions(natives, cc, name, tmp_path):
    """The hiding is in the sources (visibility.h), so `fmpy compile` or any tool's build of
    them exports the FMI functions only; without it, the internals leak."""
    version = "3" if name.endswith("3") else "2"
    src = Path(extract(str(natives[name]), str(tmp_path / "x"))) / "sources"
    _plain_build(cc, src, tmp_path / "hidden.so")
    assert _elf_exports(tmp_path / "hidden.so") == _declared(version)
    _plain_build(cc, src, tmp_path / "leaky.so", hide=False)
    leaked = _elf_exports(tmp_path / "leaky.so") - _declared(version)
    assert {"log_message", "do_step", "VARS"} <= leaked


def _decoy_library(cc: str, names: set[str], tmp: Path) -> Path:
    """A library that defines every name in names as a function that says so and aborts."""
    lines = ["#include <stdio.h>", "#include <stdlib.h>"]
    for n in sorted(names):
        lines.append(f'void {n}(void) {{ fprintf(stderr, "decoy {n} called\\n"); abort(); }}')
    src = tmp / "decoy.c"
    src.write_text("\n".join(lines) + "\n")
    lib = tmp / "libdecoy.so"
    subprocess.run([cc, "-shared", "-fPIC", "-w", "-o", str(lib), str(src)], check=True)
    return lib


def _so_of(args: list[str], k: int) -> Path:
    """The linux binary of the k-th FMU in a loop_host argument list."""
    return next(Path(args[3 * k]).glob("binaries/*linux*/*.so"))


def _run(exe: Path, args: list[str], preload: Path | None) -> subprocess.CompletedProcess:
    env = without_python_env()
    if preload is not None:
        env["LD_PRELOAD"] = str(preload)
    return subprocess.run([str(exe), *args], capture_output=True, text=True, timeout=120, env=env)


@pytest.mark.parametrize("version", ["2", "3"])
def test_internal_names_loaded_first_by_the_host_change_nothing(natives, cc, version, tmp_path):
    """A library defining every internal name of both FMUs (each one aborts when called) is
    loaded into the host's global scope before the FMUs: the closed loop prints exactly what
    it prints without it. With the hiding taken out of the sources, the same host dies."""
    suffix = "3" if version == "3" else ""
    pair = (natives[f"FingerPlantNative{suffix}"], natives[f"BacksteppingControllerNative{suffix}"])
    exe = compile_host(cc, "loop_host3" if version == "3" else "loop_host", tmp_path)
    args = loop_host_args(pair, tmp_path / "fmus")
    names = _internal_names(_so_of(args, 0)) | _internal_names(_so_of(args, 1))
    assert {"reference", "do_step", "log_message", "VARS", "calculate_values"} <= names
    decoy = _decoy_library(cc, names, tmp_path)
    plain, clashing = _run(exe, args, None), _run(exe, args, decoy)
    assert plain.returncode == 0, plain.stderr
    assert clashing.returncode == 0, clashing.stderr[-2000:]
    assert len(plain.stdout.splitlines()) == 1002  # "python: absent" + 1001 points
    assert clashing.stdout == plain.stdout
    # the negative control: both binaries rebuilt from their sources without the hiding
    for k in (0, 1):
        so = _so_of(args, k)
        src = so.parents[2] / "sources"
        _plain_build(cc, src, so, hide=False)
    assert _run(exe, args, None).stdout == plain.stdout  # the leaky build alone runs as well
    leaky = _run(exe, args, decoy)
    assert leaky.returncode != 0 and "decoy " in leaky.stderr, (leaky.returncode, leaky.stderr[-500:])
