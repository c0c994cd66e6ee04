"""Shared fixtures: every FMU a test needs built once per test session, when first asked for.

- `fmus`: the pythonfmu (FMI 2.0) plant and controller, and the session's FMU folder;
- `fmus3`: the pythonfmu3 (FMI 3.0) twins, by modelIdentifier, in the same folder;
- `cc`: the C compiler; a test or fixture that compiles C asks for it, and without one
  it is skipped with the reason;
- `natives`: the native FMUs of both FMI versions by modelIdentifier, compiled (linux64)
  once, in threads beside the first tests when a selected test may need them;
  `natives.win64(name)`: the same FMU with its mingw-w64 DLL too;
- `fmu_named`: any of these by modelIdentifier, built when a test first asks for it (a
  test of a pythonfmu FMU does not wait for the C compiler);
- `native`, `native_controller`, `native3`, `native_controller3`: the native plants and
  controllers of FMI 2.0 and 3.0.

`--hang-dump SECONDS`: a test still running after SECONDS has every thread's stack of the
test process, and of every Python process it started (Dask schedulers and workers, `cosim`
commands), written into `--hang-dump-dir` (see `hang_dump`).

A test that is slow says so itself, with @pytest.mark.slow (or a module's pytestmark);
`pytest -m "not slow"` is the quick suite. The sweep's fault tests are marked
`sweep_faults` (those of test_sweep_interrupt.py here, `SWEEP_FAULT_MODULES`), which the CI
adds to the quick suite: `pytest -m "not slow or sweep_faults"`.
"""

from __future__ import annotations

import faulthandler
import os
import shutil
import signal
import subprocess
import tempfile
import threading
import time
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path

import pytest

from cosim.build.native import NATIVE3_FMUS, NATIVE_FMUS, WIN64_CC, build_native
from cosim.build.python_fmus import FMUS, FMUS3, build_all, build_fmu


def find_cc() -> str | None:
    """The C compiler the native FMUs are built with (cc, else gcc), or None."""
    return shutil.which("cc") or shutil.which("gcc")


class NativeFmus:
    """The native FMUs (FMI 2.0 and 3.0) by modelIdentifier, each compiled once.

    All four are compiled together, two at a time, in threads: from the end of the
    collection when a selected test may ask for one (so that the compiler runs beside the
    first tests), else when one is first asked for."""

    def __init__(self, cc: str) -> None:
        self.cc = cc
        self.out = Path(tempfile.mkdtemp(prefix="fingerfmu-natives-"))
        self._pool = ThreadPoolExecutor(max_workers=2)
        self._builds: dict[str, Future] = {}
        self._win64: dict[str, Path] = {}
        self._lock = threading.Lock()

    def start(self) -> None:
        """Start compiling every native FMU (at most once)."""
        with self._lock:
            for name in (*NATIVE_FMUS, *NATIVE3_FMUS):
                if name not in self._builds:
                    self._builds[name] = self._pool.submit(build_native, self.out, self.cc, name,
                                                           win64=False)

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)
        shutil.rmtree(self.out, ignore_errors=True)

    def __contains__(self, name: object) -> bool:
        return name in NATIVE_FMUS or name in NATIVE3_FMUS

    def __getitem__(self, name: str) -> Path:
        if name not in self:
            raise KeyError(f"{name} is not a native FMU: one of "
                           f"{sorted([*NATIVE_FMUS, *NATIVE3_FMUS])}")
        self.start()
        return self._builds[name].result()

    def win64(self, name: str) -> Path:
        """The FMU with its win64 DLL beside the linux64 binary (skipped without mingw-w64)."""
        if shutil.which(WIN64_CC) is None:
            pytest.skip(f"{WIN64_CC} is not installed (.ci/run installs it)")
        self[name]  # noqa: B018 - the same name check
        with self._lock:
            if name not in self._win64:
                self._win64[name] = build_native(self.out / "win64", self.cc, name, win64=True)
        return self._win64[name]


_NATIVES: list[NativeFmus] = []  # the session's, once made


def _natives(cc: str) -> NativeFmus:
    if not _NATIVES:
        _NATIVES.append(NativeFmus(cc))
    return _NATIVES[0]


def pytest_collection_finish(session: pytest.Session) -> None:
    """Start the native builds now when a selected test may use them."""
    cc = find_cc()
    may_need = {"natives", "fmu_named"}
    if cc and any(may_need & set(getattr(item, "fixturenames", ())) for item in session.items):
        _natives(cc).start()


def pytest_sessionfinish(session: pytest.Session) -> None:
    if _NATIVES:
        _NATIVES.pop().close()


# Modules whose every test is a sweep fault test (test_sweep.py marks its own one by one)
SWEEP_FAULT_MODULES = ("test_sweep_interrupt.py",)


@pytest.hookimpl(tryfirst=True)  # before -m selects by marks
def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        if item.path.name in SWEEP_FAULT_MODULES:
            item.add_marker(pytest.mark.sweep_faults)


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption("--hang-dump", type=float, default=None, metavar="SECONDS",
                     help="a test still running after SECONDS: the stacks of every thread of "
                          "this process and of each Python process it started, into "
                          "--hang-dump-dir")
    parser.addoption("--hang-dump-dir", default="hang-dumps", metavar="DIR",
                     help="where --hang-dump writes (default: hang-dumps)")


def pytest_configure(config: pytest.Config) -> None:
    if config.getoption("--hang-dump"):
        # the processes the tests start dump their threads' stacks on SIGABRT, if they
        # must be asked so (without py-spy)
        os.environ["PYTHONFAULTHANDLER"] = "1"


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item: pytest.Item, nextitem: pytest.Item | None):
    seconds = item.config.getoption("--hang-dump")
    if not seconds:
        yield
        return
    folder = Path(item.config.getoption("--hang-dump-dir"))
    timer = threading.Timer(seconds, hang_dump, (item.nodeid, seconds, folder))
    timer.daemon = True
    timer.start()
    try:
        yield
    finally:
        timer.cancel()


def _descendants(pid: int) -> list[int]:
    """Every living process whose chain of parents reaches pid (from /proc)."""
    parent = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            parent[int(stat.parent.name)] = int(stat.read_text().rsplit(")", 1)[1].split()[1])
        except (OSError, ValueError, IndexError):
            continue  # ended meanwhile
    found, frontier = [], [pid]
    while frontier:
        children = [c for c, p in parent.items() if p in frontier]
        found += children
        frontier = children
    return found


def hang_dump(nodeid: str, seconds: float, folder: Path) -> None:
    """The stacks of a test that runs too long: this process's threads (faulthandler),
    then each descendant's: with py-spy when it is installed (the process goes on), else
    by SIGABRT to the Python ones (which then dump through PYTHONFAULTHANDLER into their
    stderr and end)."""
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"hang-{os.getpid()}-{time.strftime('%H%M%S')}.txt"
    spy = shutil.which("py-spy")
    with open(path, "w") as f:
        f.write(f"{nodeid}: still running after {seconds:g} s\n\n== test process {os.getpid()}\n")
        f.flush()
        faulthandler.dump_traceback(file=f, all_threads=True)
        for pid in _descendants(os.getpid()):
            try:
                cmdline = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
            except OSError:
                continue
            f.write(f"\n== process {pid}: {cmdline}\n")
            f.flush()
            if spy:
                dump = subprocess.run([spy, "dump", "--pid", str(pid)], capture_output=True,
                                      text=True, timeout=60)
                f.write(dump.stdout + dump.stderr)
            elif "python" in cmdline:
                os.kill(pid, signal.SIGABRT)
                f.write("sent SIGABRT: its stack is in its stderr\n")


@pytest.fixture(scope="session")
def fmus(tmp_path_factory):
    out = tmp_path_factory.mktemp("fmus")
    plant, controller = build_all(out)
    return {"plant": plant, "controller": controller, "dir": out}


@pytest.fixture(scope="session")
def fmus3(fmus) -> dict[str, Path]:
    """FingerPlant3 and BacksteppingController3 (pythonfmu3), by modelIdentifier."""
    return {name: build_fmu(name, fmus["dir"]) for name in FMUS3}


@pytest.fixture(scope="session")
def cc() -> str:
    """The C compiler's path; the test is skipped when there is none."""
    path = find_cc()
    if path is None:
        pytest.skip("no C compiler (cc or gcc) on PATH")
    return path


@pytest.fixture(scope="session")
def natives(cc) -> NativeFmus:
    return _natives(cc)


@pytest.fixture(scope="session")
def native(natives) -> Path:
    """FingerPlantNative.fmu."""
    return natives["FingerPlantNative"]


@pytest.fixture(scope="session")
def native_controller(natives) -> Path:
    """BacksteppingControllerNative.fmu."""
    return natives["BacksteppingControllerNative"]


@pytest.fixture(scope="session")
def native3(natives) -> Path:
    """FingerPlantNative3.fmu."""
    return natives["FingerPlantNative3"]


@pytest.fixture(scope="session")
def native_controller3(natives) -> Path:
    """BacksteppingControllerNative3.fmu."""
    return natives["BacksteppingControllerNative3"]


@pytest.fixture
def fmu_named(request) -> Callable[[str], Path]:
    """The project's FMU of that modelIdentifier (pythonfmu, pythonfmu3 or native)."""
    def get(name: str) -> Path:
        if name in FMUS:
            return request.getfixturevalue("fmus")["plant" if name.startswith("Finger") else "controller"]
        if name in FMUS3:
            return request.getfixturevalue("fmus3")[name]
        return request.getfixturevalue("natives")[name]
    return get
