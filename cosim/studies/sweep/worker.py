"""What runs on a Dask worker: the FMUs as they travel (`FmuFile`, `FmuPlugin`), the
check that a worker has this project's version (`project_fingerprint`, `unfit_workers`),
and the runs themselves (`run_one`, `run_batch`), each caught into a row.
"""

from __future__ import annotations

import hashlib
import shutil
import tempfile
import threading
from dataclasses import dataclass
from pathlib import Path

from distributed import WorkerPlugin

from cosim.master.errors import in_words
from cosim.master.slaves import SlaveCache

from ..scenarios import run_scenario
from .specs import RunSpec, UnfitWorker


@dataclass(frozen=True)
class FmuFile:
    """An FMU as it travels to the workers: its file name, SHA-256 digest and bytes."""

    name: str
    digest: str
    data: bytes

    @classmethod
    def read(cls, path: str | Path) -> FmuFile:
        """The FMU at `path` (FileNotFoundError naming it if there is none)."""
        p = Path(path)
        if not p.is_file():
            raise FileNotFoundError(f"FMU not found: {path}")
        data = p.read_bytes()
        return cls(p.name, hashlib.sha256(data).hexdigest(), data)


def fingerprint_function():
    """A function, pickled by value (it is local), that tells which version of this project
    a process has: {"version": ..., "sources": digest of the packages' sources, "python":
    ...}; "error" instead when the project is not installed there. It imports nothing of
    the project, so it runs on a worker that lacks it. In a process that has imported this
    module, the answer is the one of that import (the code it runs, even if the files have
    changed since)."""
    module = __name__

    def fingerprint() -> dict[str, str]:
        import hashlib as _hashlib
        import importlib.metadata as _metadata
        import importlib.util as _util
        import os as _os
        import platform as _platform
        import sys as _sys

        loaded = getattr(_sys.modules.get(module), "FINGERPRINT_AT_IMPORT", None)
        if loaded is not None:
            return dict(loaded)
        out = {"python": _platform.python_version()}
        try:
            out["version"] = _metadata.version("fingerfmu")
        except _metadata.PackageNotFoundError:
            return {**out, "error": "the fingerfmu project is not installed"}
        except Exception:  # noqa: BLE001 - a broken install is reported, not raised
            return {**out, "error": "the fingerfmu project's metadata cannot be read there: "
                                    "its installation is broken"}
        h = _hashlib.sha256()
        for package in ("cosim", "fmu_src"):
            spec = _util.find_spec(package)
            if spec is None or not spec.submodule_search_locations:
                return {**out, "error": f"fingerfmu {out['version']} is installed but its "
                                        f"package {package} cannot be imported"}
            root = list(spec.submodule_search_locations)[0]
            for folder, dirs, files in _os.walk(root):  # top-down, in sorted order
                dirs[:] = sorted(d for d in dirs if d != "__pycache__")
                for f in sorted(files):
                    if f.endswith((".py", ".c", ".h")):
                        path = _os.path.join(folder, f)
                        h.update(f"{package}/{_os.path.relpath(path, root)}\0".encode())
                        with open(path, "rb") as fh:
                            h.update(fh.read())
        out["sources"] = h.hexdigest()[:16]
        return out

    return fingerprint


def project_fingerprint() -> dict[str, str]:
    """This process's version of the project, as it was when this module was imported
    (see `fingerprint_function`)."""
    return dict(FINGERPRINT_AT_IMPORT)


FINGERPRINT_AT_IMPORT: dict[str, str] = fingerprint_function()()


def describe(fp: dict[str, str]) -> str:
    """A fingerprint as text: 'fingerfmu 0.1.0 (sources 0123abcd..., Python 3.11.2)'."""
    if "error" in fp:
        return f"{fp['error']} (Python {fp.get('python', '?')})"
    return f"fingerfmu {fp['version']} (sources {fp['sources']}, Python {fp['python']})"


def unfit_workers(mine: dict[str, str], theirs: dict[str, object]) -> list[str]:
    """One line per worker whose fingerprint differs from `mine` (version or sources), or
    on which the check failed; Python versions are shown, not compared."""
    lines = []
    for address, fp in sorted(theirs.items()):
        if isinstance(fp, BaseException):
            lines.append(f"worker {address}: the version check failed there "
                         f"({in_words(fp, 'the check')})")
        elif not isinstance(fp, dict):
            lines.append(f"worker {address}: the version check returned {fp!r}")
        elif "error" in fp:
            lines.append(f"worker {address}: {describe(fp)}")
        elif (fp.get("version"), fp.get("sources")) != (mine["version"], mine["sources"]):
            lines.append(f"worker {address} has {describe(fp)}")
    return lines


class FmuPlugin(WorkerPlugin):
    """Carries the sweep's FMUs to each worker (the scheduler hands it to every worker,
    including those that join later). On a worker, `setup` writes them into a temporary
    folder of that worker's own, one file per digest, and drops the bytes; runs take the
    files by digest and a per-thread `SlaveCache`; `teardown` (at the end of the sweep, when
    the client unregisters the plugin, or when the worker closes) frees the kept FMUs and
    removes the folder. A worker whose project differs from the client's (`fingerprint`)
    gets no files, and its runs fail with the reason."""

    def __init__(self, fmus: tuple[FmuFile, ...], fingerprint: dict[str, str], token: str):
        self.fmus = fmus
        self.fingerprint = fingerprint
        self.name = f"fingerfmu-sweep-{token}"
        self.folder: str | None = None
        self.paths: dict[str, str] = {}
        self.problem: str | None = None
        self._caches: dict[int, SlaveCache] = {}
        self._lock: threading.Lock | None = None

    def __getstate__(self) -> dict:
        state = dict(self.__dict__)
        state["_lock"] = None
        state["_caches"] = {}
        return state

    def setup(self, worker) -> None:
        """Write the FMUs into this worker's own temporary folder."""
        self._lock = threading.Lock()
        mine = project_fingerprint()
        if unfit_workers(self.fingerprint, {worker.address: mine}):
            self.problem = (f"worker {worker.address}: {describe(mine)}; the client: "
                            f"{describe(self.fingerprint)}")
            self.fmus = ()
            return
        self.folder = tempfile.mkdtemp(prefix="fingerfmu-fmus-")
        for f in self.fmus:
            folder = Path(self.folder) / f.digest
            folder.mkdir(exist_ok=True)
            path = folder / f.name
            path.write_bytes(f.data)
            if hashlib.sha256(path.read_bytes()).hexdigest() != f.digest:
                raise OSError(f"{path}: written FMU does not match its digest {f.digest}")
            self.paths[f.digest] = str(path)
        self.fmus = ()  # the files hold them now

    def cache(self) -> SlaveCache:
        """The calling thread's cache of loaded FMUs (one per thread, see SlaveCache),
        which keeps them after a run that stopped at a discarded step too (after_discard:
        the next run resets them as after a run that ended well, instead of loading them
        again, which costs many runs' steps)."""
        assert self._lock is not None, "FmuPlugin.setup has not run"
        with self._lock:
            return self._caches.setdefault(threading.get_ident(),
                                           SlaveCache(after_discard=True))

    def teardown(self, worker) -> None:
        """Free the kept FMUs and remove the folder."""
        if self._lock is not None:
            with self._lock:
                caches = list(self._caches.values())
                self._caches.clear()
            for c in caches:
                c.close()
        if self.folder is not None:
            shutil.rmtree(self.folder, ignore_errors=True)
            self.folder = None
        self.paths = {}


def run_one(spec: RunSpec, plugin: str, plant: str, controller: str, scenario: str, law: int,
            stop_time: float, fixed: dict[str, dict[str, float | int | bool]] | None = None
            ) -> dict[str, object]:
    """One closed-loop run as a row, on a Dask worker holding the FmuPlugin named `plugin`;
    the FMUs are given by digest; `fixed`: start values of every run ({role: {name: value}},
    the spec's controller values over them). Any failure of the run is caught into the row; a worker
    unfit for the sweep raises UnfitWorker instead (the sweep stops: such a worker would
    fail every run it is given, at once)."""
    from distributed import get_worker

    worker = get_worker()
    fmus = worker.plugins.get(plugin)
    if not isinstance(fmus, FmuPlugin):
        raise UnfitWorker(f"worker {worker.address} has not received the sweep's FMUs "
                          f"(no worker plugin {plugin})")
    if fmus.problem is not None:
        raise UnfitWorker(fmus.problem)
    row: dict[str, object] = {"run": spec.index, **dict(spec.controller)}
    try:
        run = run_scenario(fmus.paths[plant], fmus.paths[controller], scenario, law,
                           stop_time=stop_time,
                           extra_start_values=_start_values(fixed, spec), echo=None,
                           cache=fmus.cache())
        m = run.metrics
        row.update(status=run.result.status,
                   message=" | ".join(run.result.message.splitlines()))
        if m is not None:
            row.update(settling_time_s=m.settling_time,  # on the grid: metrics.on_time_grid
                       overshoot_deg=m.overshoot_deg,
                       max_error_deg=m.max_error_deg, peak_voltage_V=m.peak_voltage)
    except Exception as exc:  # noqa: BLE001 - a sweep keeps every run, failed ones too
        row.update(status="error", message=in_words(exc, "the run"))
    return row


def _start_values(fixed: dict[str, dict] | None, spec: RunSpec) -> dict[str, dict]:
    """A run's extra start values: the fixed ones, the spec's controller values over them."""
    fixed = fixed or {}
    return {"plant": dict(fixed.get("plant", {})),
            "controller": {**fixed.get("controller", {}), **dict(spec.controller)}}


def run_batch(specs: list[RunSpec], *args) -> list[dict[str, object]]:
    """run_one for each spec, in one Dask task (args: run_one's after the spec)."""
    return [run_one(spec, *args) for spec in specs]
