"""Opening slaves: the FMI version from the modelDescription, `loaded` (slaves freed on
every path out) and `SlaveCache` (slaves kept loaded between runs of the same FMUs). A file
that is not an FMU the master can run is refused in words (cosim.master.fmu_files) before
anything is unzipped.
"""

from __future__ import annotations

import hashlib
import os
import threading
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path

from fmpy.fmi1 import FMICallException

from .fmi2 import Slave
from .fmi3 import Slave3
from .fmu_files import check_fmu, read_description

__all__ = ["SlaveCache", "check_fmu", "fmi_version", "loaded", "open_slave", "read_description"]


def fmi_version(filename: str, role: str | None = None) -> str:
    """The fmiVersion of an FMU ("2.0", "3.0"); UserError naming the file (and its role)
    when it is not an FMU. Remembered by the SHA-256 of the file's bytes (the checked read
    of the modelDescription costs milliseconds, hashing the file a fraction of one): a file
    changed in place is read and checked again; a file refused is refused every time."""
    try:
        data = Path(filename).read_bytes()
    except OSError:
        data = None  # read_description says what is wrong with the path
    key = hashlib.sha256(data).digest() if data is not None else None
    version = _VERSIONS.get(key) if key is not None else None
    if version is None:
        version = read_description(filename, role).fmiVersion
        if key is not None:
            with _VERSIONS_LOCK:
                if len(_VERSIONS) >= _VERSIONS_KEPT:
                    _VERSIONS.clear()
                _VERSIONS[key] = version
    return version


# fmi_version's answers by the digest of the FMU's bytes (a few FMUs in a process; at
# most _VERSIONS_KEPT, then forgotten all at once)
_VERSIONS: dict[bytes, str] = {}
_VERSIONS_KEPT = 64
_VERSIONS_LOCK = threading.Lock()


def open_slave(filename: str, instance_name: str, echo: Callable[[str], None] | None = print,
               prefer: str = "cs") -> Slave:
    """A Slave for an FMI 2.0 FMU, a Slave3 for an FMI 3.0 one (prefer: the interface,
    "cs" or "me", of an FMU that offers both)."""
    if fmi_version(filename, instance_name).startswith("3"):
        return Slave3(filename, instance_name, echo, prefer)
    return Slave(filename, instance_name, echo, prefer)



def _identity(path: str | Path) -> tuple[int, int, int, int] | None:
    """The file at path now: device, inode, size, modification time (None: no file)."""
    try:
        st = os.stat(path)
    except OSError:
        return None
    return st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns


def _paths(key: tuple) -> tuple:
    """A SlaveCache key's names, paths and interface, without the files' identities."""
    return (*((name, path) for name, path, _ in key[:-1]), key[-1])


@contextmanager
def loaded(fmus: dict[str, str], echo: Callable[[str], None] | None = print, prefer: str = "cs"
           ) -> Iterator[dict[str, Slave]]:
    """Slaves for {instance name: FMU path}, freed on every path out, errors included;
    prefer: the interface of an FMU that offers both ("cs" or "me")."""
    with SlaveCache().loaded(fmus, echo, prefer) as slaves:  # a cache that keeps nothing
        yield slaves



class SlaveCache:
    """Slaves kept loaded between runs of the same FMUs: the next run of those FMUs resets
    them (fmi2Reset) instead of unzipping and instantiating again. Only slaves whose run
    ended well are kept (`keeps`); the rest are freed as `loaded` frees them. With
    `after_discard`, also the slaves of a run that stopped at a call the FMU discarded
    (fmi2Discard: a step it could not complete, which FMI allows to reset) while no slave
    had failed with an error: should their reset be refused, the next run gets freshly
    loaded FMUs. One cache serves one thread (runs in other threads need caches of their
    own)."""

    def __init__(self, after_discard: bool = False) -> None:
        self._kept: dict[tuple, dict[str, Slave]] = {}
        self.after_discard = after_discard
        self._discarded: set[tuple] = set()  # keys of slaves kept after a discarded call
        self._open: dict[int, tuple] = {}  # id of the slaves `loaded` yields -> their key

    @staticmethod
    def _key(fmus: dict[str, str], prefer: str = "cs") -> tuple:
        """The slaves' key: each name, path and the file there now (device, inode, size,
        modification time), so that an FMU rebuilt or replaced at the same path is loaded
        afresh, never served by the slaves of the file that was there before."""
        return (*sorted((name, str(path), _identity(path)) for name, path in fmus.items()),
                prefer)

    def keeps(self, status: str, slaves: Iterable[Slave]) -> bool:
        """Whether the slaves of a run that ended with `status` (RunResult.status) are to
        be kept: "ok"; with after_discard also "failed" when no slave failed with an
        error or a fatal (Slave.failed: the run stopped at a discarded call)."""
        if status == "ok":
            return True
        return self.after_discard and status == "failed" and not any(s.failed for s in slaves)

    @contextmanager
    def loaded(self, fmus: dict[str, str], echo: Callable[[str], None] | None = print,
               prefer: str = "cs") -> Iterator[dict[str, Slave]]:
        """Like `loaded`, from the kept slaves when there are some; `keep` inside the
        block holds them for the next run instead of freeing them."""
        key = self._key(fmus, prefer)
        for stale in [k for k in self._kept if _paths(k) == _paths(key) and k != key]:
            for s in self._kept.pop(stale).values():  # of a file no longer there
                s.close()
            self._discarded.discard(stale)
        slaves = self._kept.pop(key, None)
        after_discard = key in self._discarded
        self._discarded.discard(key)
        try:
            if slaves is not None and not self._reset(slaves, echo, after_discard):
                slaves = None  # a reset refused after a discarded call: freed, loaded again
            if slaves is None:
                slaves = {}

                for name, path in fmus.items():
                    slaves[name] = open_slave(str(path), name, echo, prefer)
            self._open[id(slaves)] = key
            yield slaves
        except BaseException:
            self._kept.pop(key, None)
            self._discarded.discard(key)
            raise
        finally:
            self._open.pop(id(slaves), None)
            kept = self._kept.get(key, {})
            for name, s in slaves.items():
                if kept.get(name) is not s:
                    s.close()

    @staticmethod
    def _reset(slaves: dict[str, Slave], echo: Callable[[str], None] | None,
               after_discard: bool) -> bool:
        """Reset every kept slave (True). A reset refused after a discarded call frees them
        all (False); refused after a run that ended well, it raises, as it always has."""
        try:
            for s in slaves.values():
                s.reset(echo)
        except FMICallException:
            if not after_discard:
                raise
            for s in slaves.values():
                s.close()
            return False
        return True

    def keep(self, slaves: dict[str, Slave], prefer: str = "cs", discarded: bool = False) -> None:
        """Hold these slaves (after a run that ended well, or with `discarded` after one
        that stopped at a discarded call: see `keeps`) for the next run."""
        key = self._open.get(id(slaves))  # the key of the files as they were loaded
        if key is None:
            key = self._key({name: s.filename for name, s in slaves.items()}, prefer)
        self._kept[key] = dict(slaves)
        if discarded:
            self._discarded.add(key)
        else:
            self._discarded.discard(key)

    def close(self) -> None:
        """Free every kept slave."""
        for slaves in self._kept.values():
            for s in slaves.values():
                s.close()
        self._kept.clear()


