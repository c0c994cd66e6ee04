"""Shared fixtures: every FMU a test needs built once per test session, when first asked for.

- `fmus`: the pythonfmu (FMI 2.0) plant and controller, and the session's FMU folder;
- `fmus3`: the pythonfmu3 (FMI 3.0) twins, by modelIdentifier, in the same folder;
- `cc`: the C compiler; a test or fixture that compiles C asks for it, and without one
  it is skipped with the reason;
- `natives`: the native FMUs of both FMI versions by modelIdentifier, compiled (linux64)
  into the same folder the first time one is asked for, the four of them side by side;
  `natives.win64(name)`: the same FMU with its mingw-w64 DLL too;
- `fmu_named`: any of these by modelIdentifier, built only when a test asks for it (so
  that a test of a pythonfmu FMU compiles no C);
- `native`, `native_controller`, `native3`, `native_controller3`: the native plants and
  controllers of FMI 2.0 and 3.0.

A test that is slow says so itself, with @pytest.mark.slow (or a module's pytestmark);
`pytest -m "not slow"` is the quick suite.
"""

from __future__ import annotations

import shutil
import threading
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from cosim.build.native import NATIVE3_FMUS, NATIVE_FMUS, WIN64_CC, build_native
from cosim.build.python_fmus import FMUS, FMUS3, build_all, build_fmu


def find_cc() -> str | None:
    """The C compiler the native FMUs are built with (cc, else gcc), or None."""
    return shutil.which("cc") or shutil.which("gcc")


class NativeFmus:
    """The native FMUs (FMI 2.0 and 3.0) by modelIdentifier, each compiled once.

    The first one asked for compiles all of them at once, in parallel: most tests that need
    one native FMU need its partner or its twin too."""

    def __init__(self, out: Path, cc: str) -> None:
        self.out, self.cc = out, cc
        self._built: dict[str, Path] = {}
        self._win64: dict[str, Path] = {}
        self._lock = threading.Lock()

    def __contains__(self, name: object) -> bool:
        return name in NATIVE_FMUS or name in NATIVE3_FMUS

    def __getitem__(self, name: str) -> Path:
        if name not in self:
            raise KeyError(f"{name} is not a native FMU: one of "
                           f"{sorted([*NATIVE_FMUS, *NATIVE3_FMUS])}")
        with self._lock:
            if not self._built:
                names = [*NATIVE_FMUS, *NATIVE3_FMUS]
                with ThreadPoolExecutor(max_workers=len(names)) as pool:
                    paths = pool.map(lambda n: build_native(self.out, self.cc, n, win64=False),
                                     names)
                self._built = dict(zip(names, paths))
        return self._built[name]

    def win64(self, name: str) -> Path:
        """The FMU with its win64 DLL beside the linux64 binary (skipped without mingw-w64)."""
        if shutil.which(WIN64_CC) is None:
            pytest.skip(f"{WIN64_CC} is not installed (.ci/run installs it)")
        self[name]  # noqa: B018 - the same name check
        with self._lock:
            if name not in self._win64:
                self._win64[name] = build_native(self.out / "win64", self.cc, name, win64=True)
        return self._win64[name]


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
def natives(fmus, cc) -> NativeFmus:
    return NativeFmus(fmus["dir"], cc)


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
