"""Opening slaves: the FMI version from the modelDescription, `loaded` (slaves freed on
every path out) and `SlaveCache` (slaves kept loaded between runs of the same FMUs). A file
that is not an FMU the master can run is refused in words (cosim.master.fmu_files) before
anything is unzipped.
"""

from __future__ import annotations

import hashlib
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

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
    ended well are kept; the rest are freed as `loaded` frees them. One cache serves one
    thread (runs in other threads need caches of their own)."""

    def __init__(self) -> None:
        self._kept: dict[tuple, dict[str, Slave]] = {}

    @staticmethod
    def _key(fmus: dict[str, str], prefer: str = "cs") -> tuple:
        return (*sorted((name, str(path)) for name, path in fmus.items()), prefer)

    @contextmanager
    def loaded(self, fmus: dict[str, str], echo: Callable[[str], None] | None = print,
               prefer: str = "cs") -> Iterator[dict[str, Slave]]:
        """Like `loaded`, from the kept slaves when there are some; `keep` inside the
        block holds them for the next run instead of freeing them."""
        key = self._key(fmus, prefer)
        slaves = self._kept.pop(key, None)
        try:
            if slaves is None:
                slaves = {}

                for name, path in fmus.items():
                    slaves[name] = open_slave(str(path), name, echo, prefer)
            else:
                for s in slaves.values():
                    s.reset(echo)
            yield slaves
        except BaseException:
            self._kept.pop(key, None)
            raise
        finally:
            kept = self._kept.get(key, {})
            for name, s in slaves.items():
                if kept.get(name) is not s:
                    s.close()

    def keep(self, slaves: dict[str, Slave], prefer: str = "cs") -> None:
        """Hold these slaves (after a run that ended well) for the next run."""
        key = self._key({name: s.filename for name, s in slaves.items()}, prefer)
        self._kept[key] = dict(slaves)

    def close(self) -> None:
        """Free every kept slave."""
        for slaves in self._kept.values():
            for s in slaves.values():
                s.close()
        self._kept.clear()


