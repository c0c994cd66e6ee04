"""Who may use a sweep's cluster: a scheduler reached over TLS with certificates (Dask's
configuration `distributed.comm.tls.*`, or files given to `cosim sweep`), the words of a
TLS handshake refused, and the warning for a plain scheduler address off this machine.

Whoever can reach a Dask scheduler can run any code on its workers (that is what a
client does), so a scheduler listening on a network needs TLS: Dask then asks every
client and worker for a certificate signed by the cluster's CA, and refuses the others.
"""

from __future__ import annotations

import ipaddress
import socket
import ssl
from collections.abc import Iterator, Mapping
from contextlib import contextmanager, nullcontext
from pathlib import Path

from cosim.master.errors import UserError

# cosim sweep's options -> the Dask configuration keys they set for the sweep's client
TLS_KEYS = {"--tls-ca-file": "distributed.comm.tls.ca-file",
            "--tls-cert": "distributed.comm.tls.client.cert",
            "--tls-key": "distributed.comm.tls.client.key"}
SECURE_SCHEMES = ("tls", "wss", "inproc")  # encrypted, or within this process
HOW_TO_SECURE = ("use a tls:// scheduler and certificates (--tls-ca-file, --tls-cert, --tls-key; "
                 "docs/sweeps.md, 'Securing a cluster')")


def scheme_and_host(address: str) -> tuple[str, str]:
    """('tcp', '10.0.0.7') of 'tcp://10.0.0.7:8786'; an address without a scheme is
    Dask's default, tcp; an IPv6 host loses its brackets."""
    scheme, sep, rest = address.partition("://")
    if not sep:
        scheme, rest = "tcp", address
    host = rest.split("/", 1)[0]
    if host.startswith("["):
        host = host[1:].split("]", 1)[0]
    elif host.count(":") == 1:
        host = host.rsplit(":", 1)[0]
    return scheme.lower(), host


def is_loopback(host: str) -> bool:
    """Whether every address `host` names is this machine's loopback (a name that does not
    resolve is not)."""
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        pass
    try:
        found = {info[4][0] for info in socket.getaddrinfo(host, None)}
    except (OSError, UnicodeError):
        return False
    return bool(found) and all(ipaddress.ip_address(a.split("%")[0]).is_loopback for a in found)


def plain_address_warning(address: str | None) -> str | None:
    """The one-line warning for a scheduler reached without encryption on another machine
    than this one (None for a local cluster, TLS, or loopback)."""
    if address is None:
        return None
    scheme, host = scheme_and_host(address)
    if scheme in SECURE_SCHEMES or is_loopback(host):
        return None
    return (f"cosim: warning: the scheduler {address} is not encrypted and not on this "
            f"machine: whoever can reach it can run code on its workers; {HOW_TO_SECURE}")


def tls_settings(address: str | None, given: Mapping[str, Path | None]) -> dict[str, str]:
    """The Dask configuration the sweep's client takes: the --tls-* files given (`given`,
    by option), which must exist; UserError when they are given without a tls://
    scheduler, a key without a certificate, or a tls:// scheduler has neither them nor
    Dask's own configuration of a CA and a client certificate."""
    import dask

    chosen = {option: path for option, path in given.items() if path is not None}
    for option, path in chosen.items():
        if not Path(path).is_file():
            raise UserError(f"{option} {path}: there is no such file")
    scheme = scheme_and_host(address)[0] if address is not None else None
    if chosen and scheme != "tls":
        where = f"--scheduler {address}" if address else "a local cluster (no --scheduler)"
        raise UserError(f"{', '.join(chosen)}: only for a tls:// scheduler; {where} is not one")
    if "--tls-key" in chosen and "--tls-cert" not in chosen:
        raise UserError(f"--tls-key {chosen['--tls-key']}: give the certificate it belongs to "
                        "with --tls-cert")
    settings = {TLS_KEYS[option]: str(Path(path).resolve()) for option, path in chosen.items()}
    if scheme == "tls":
        missing = [option for option in ("--tls-ca-file", "--tls-cert")
                   if not (settings.get(TLS_KEYS[option]) or dask.config.get(TLS_KEYS[option],
                                                                            None))]
        if missing:
            raise UserError(
                f"--scheduler {address} needs certificates, and {' and '.join(missing)} "
                f"{'is' if len(missing) == 1 else 'are'} not given (nor Dask's "
                f"{' and '.join(TLS_KEYS[m] for m in missing)}): --tls-ca-file is the CA "
                "that signed the scheduler's certificate, --tls-cert (and --tls-key) this "
                "client's certificate, signed by a CA the scheduler trusts")
    return settings


@contextmanager
def tls_configured(settings: Mapping[str, str]) -> Iterator[None]:
    """Within the block, Dask's configuration holds `settings` (the clients made there
    take them)."""
    import dask

    with dask.config.set(dict(settings)) if settings else nullcontext():
        yield


def tls_refusal(address: str, exc: BaseException) -> str | None:
    """The words for a connection to `address` that failed in its TLS handshake (None for
    any other failure)."""
    seen: set[int] = set()
    e: BaseException | None = exc
    while e is not None and id(e) not in seen:
        seen.add(id(e))
        text = str(e)
        if isinstance(e, ssl.SSLError) or "SSL" in text or "TLS certificate" in text:
            return (f"the Dask scheduler at {address} and this client do not accept each "
                    "other's certificates: the TLS handshake was refused (the scheduler's "
                    "certificate must be signed by the CA of --tls-ca-file, and this "
                    "client's, --tls-cert, by a CA the scheduler trusts)")
        e = e.__cause__ or e.__context__
    return None
