"""A sweep on a cluster nobody else can use: a scheduler and a worker started with TLS
certificates of a CA made here (openssl, on loopback), the sweep run through them with
the certificates given as options of `cosim sweep` or in Dask's configuration, its CSV the
bytes of a local sweep's; a client without the certificates, or with a stranger's, is
refused in words; a plain scheduler address off this machine gets a one-line warning."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from cosim.master.errors import UserError
from cosim.studies.sweep.security import (
    TLS_KEYS,
    is_loopback,
    plain_address_warning,
    scheme_and_host,
    tls_settings,
)

START_TIMEOUT = 120.0  # s for a scheduler or a worker to come up on a busy 2-core machine
SWEEP = ["--runs", "8", "--seed", "4", "--stop-time", "1"]

needs_openssl = pytest.mark.skipif(shutil.which("openssl") is None,
                                   reason="making the test's CA needs openssl")


def _openssl(*args: str, cwd: Path) -> None:
    subprocess.run(["openssl", *args], cwd=cwd, check=True, capture_output=True, timeout=60)


def _ca(folder: Path, name: str) -> None:
    _openssl("req", "-x509", "-newkey", "rsa:2048", "-nodes", "-keyout", f"{name}-ca.key",
             "-out", f"{name}-ca.pem", "-days", "2", "-subj", f"/CN={name} test CA", cwd=folder)


def _signed(folder: Path, name: str, ca: str) -> None:
    _openssl("req", "-newkey", "rsa:2048", "-nodes", "-keyout", f"{name}.key", "-out",
             f"{name}.csr", "-subj", f"/CN={name}", cwd=folder)
    _openssl("x509", "-req", "-in", f"{name}.csr", "-CA", f"{ca}-ca.pem", "-CAkey",
             f"{ca}-ca.key", "-CAcreateserial", "-out", f"{name}.pem", "-days", "2", cwd=folder)


@pytest.fixture(scope="module")
def certs(tmp_path_factory) -> Path:
    """The cluster's CA and a certificate it signed (for the scheduler, the worker and the
    client alike, as Dask's own examples do), and a stranger's: another CA's."""
    folder = tmp_path_factory.mktemp("certs")
    _ca(folder, "cluster")
    _signed(folder, "node", "cluster")
    _ca(folder, "other")
    _signed(folder, "stranger", "other")
    return folder


def _tls_options(folder: Path, name: str = "node", ca: str = "cluster") -> list[str]:
    return ["--tls-ca-file", str(folder / f"{ca}-ca.pem"), "--tls-cert",
            str(folder / f"{name}.pem"), "--tls-key", str(folder / f"{name}.key")]


def _end(p: subprocess.Popen) -> None:
    for sig in (signal.SIGTERM, signal.SIGKILL):
        try:
            os.killpg(p.pid, sig)
        except ProcessLookupError:
            return
        try:
            p.wait(20)
            return
        except subprocess.TimeoutExpired:
            continue


@pytest.fixture(scope="module")
def tls_cluster(certs, tmp_path_factory) -> Iterator[str]:
    """A `dask scheduler` and a `dask worker` on 127.0.0.1 speaking TLS only, with the
    cluster's certificates; yields the scheduler's tls:// address."""
    folder = tmp_path_factory.mktemp("tls-cluster")
    info = folder / "scheduler.json"
    procs = []

    def spawn(cmd: list[str], name: str) -> subprocess.Popen:
        log = open(folder / f"{name}.log", "w")
        procs.append(subprocess.Popen(cmd, cwd=folder, stdout=log, stderr=subprocess.STDOUT,
                                      stdin=subprocess.DEVNULL, start_new_session=True))
        log.close()
        return procs[-1]

    try:
        scheduler = spawn([sys.executable, "-m", "dask", "scheduler", "--protocol", "tls",
                           "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                           "--scheduler-file", str(info), *_tls_options(certs)], "scheduler")
        deadline = time.monotonic() + START_TIMEOUT
        while not info.is_file() or not info.read_text().strip().endswith("}"):
            assert time.monotonic() < deadline and scheduler.poll() is None, \
                (folder / "scheduler.log").read_text()
            time.sleep(0.1)
        address = json.loads(info.read_text())["address"]
        assert address.startswith("tls://127.0.0.1:")
        spawn([sys.executable, "-m", "dask", "worker", address, "--nthreads", "1", "--no-nanny",
               "--host", "127.0.0.1", "--no-dashboard", *_tls_options(certs)], "worker")
        yield address
    finally:
        for p in reversed(procs):
            _end(p)


def _cosim(*args: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "cosim.cli", *args], capture_output=True,
                          text=True, timeout=300, stdin=subprocess.DEVNULL,
                          env={**os.environ, **(env or {})})


@pytest.fixture(scope="module")
def local_csv(native, native_controller, tmp_path_factory) -> bytes:
    out = tmp_path_factory.mktemp("local")
    p = _cosim("sweep", *SWEEP, "--workers", "1", "--plant", str(native), "--controller",
               str(native_controller), "--out", str(out))
    assert p.returncode in (0, 1), p.stderr
    return (out / "sweep_mismatch.csv").read_bytes()


@needs_openssl
@pytest.mark.slow
@pytest.mark.parametrize("given", ["options", "dask configuration"])
def test_a_sweep_over_tls_gives_the_local_sweeps_rows(certs, tls_cluster, local_csv, native,
                                                      native_controller, tmp_path, given):
    if given == "options":
        options, env = _tls_options(certs), {}
    else:  # DASK_DISTRIBUTED__COMM__TLS__CA_FILE, ... as Dask reads its configuration
        options = []
        env = {"DASK_" + key.upper().replace(".", "__").replace("-", "_"): str(certs / name)
               for key, name in zip(TLS_KEYS.values(), ("cluster-ca.pem", "node.pem", "node.key"))}
    p = _cosim("sweep", *SWEEP, "--scheduler", tls_cluster, *options, "--plant", str(native),
               "--controller", str(native_controller), "--out", str(tmp_path), env=env)
    assert p.returncode in (0, 1), p.stderr
    assert "8 runs (" in p.stdout and f"on {tls_cluster}" in p.stdout
    assert "warning" not in p.stderr
    assert (tmp_path / "sweep_mismatch.csv").read_bytes() == local_csv


@needs_openssl
@pytest.mark.slow
def test_a_client_without_the_clusters_certificates_is_refused(certs, tls_cluster, native,
                                                               native_controller, tmp_path):
    fmus = ["--plant", str(native), "--controller", str(native_controller)]
    said = []
    # none at all: refused before connecting, saying what is missing
    p = _cosim("sweep", *SWEEP, "--scheduler", tls_cluster, *fmus, "--out", str(tmp_path / "a"))
    assert p.returncode == 2
    said.append(p.stderr)
    assert (f"cosim: --scheduler {tls_cluster} needs certificates, and --tls-ca-file and "
            "--tls-cert are not given (nor Dask's distributed.comm.tls.ca-file and "
            "distributed.comm.tls.client.cert)") in p.stderr
    # a stranger's certificate (another CA's): the scheduler refuses the handshake
    p = _cosim("sweep", *SWEEP, "--scheduler", tls_cluster,
               *_tls_options(certs, "stranger", "cluster"), *fmus, "--connect-timeout", "5",
               "--out", str(tmp_path / "b"))
    assert p.returncode == 2
    said.append(p.stderr)
    assert (f"cosim: the Dask scheduler at {tls_cluster} and this client do not accept each "
            "other's certificates: the TLS handshake was refused") in p.stderr
    # a client that does not trust the scheduler's certificate refuses it too
    p = _cosim("sweep", *SWEEP, "--scheduler", tls_cluster,
               *_tls_options(certs, "stranger", "other"), *fmus, "--connect-timeout", "5",
               "--out", str(tmp_path / "c"))
    assert p.returncode == 2
    said.append(p.stderr)
    assert "do not accept each other's certificates" in p.stderr
    for err in said:  # words only: no traceback, no exception's name, one line
        assert "Traceback" not in err and "Error" not in err and len(err.splitlines()) == 1
    assert not any((tmp_path / x).exists() for x in "abc")  # nothing written


@pytest.mark.slow  # the command's start and a connect timeout
def test_a_plain_scheduler_off_this_machine_gets_one_warning_line(native, native_controller,
                                                                 tmp_path):
    address = "tcp://192.0.2.1:8786"  # TEST-NET-1: never reached
    p = _cosim("sweep", *SWEEP, "--scheduler", address, "--connect-timeout", "1", "--plant",
               str(native), "--controller", str(native_controller), "--out", str(tmp_path))
    assert p.returncode == 2
    lines = p.stderr.splitlines()
    assert lines[0] == plain_address_warning(address)
    assert len([ln for ln in lines if "warning" in ln]) == 1
    assert "cannot reach the Dask scheduler at tcp://192.0.2.1:8786" in lines[1]


def test_which_addresses_are_warned_about():
    assert scheme_and_host("tcp://10.0.0.7:8786") == ("tcp", "10.0.0.7")
    assert scheme_and_host("10.0.0.7:8786") == ("tcp", "10.0.0.7")
    assert scheme_and_host("tls://[::1]:8786") == ("tls", "::1")
    assert is_loopback("127.0.0.1") and is_loopback("::1") and is_loopback("localhost")
    assert not is_loopback("10.0.0.7") and not is_loopback("no-such-host.invalid")
    for quiet in (None, "tcp://127.0.0.1:8786", "localhost:8786", "tls://10.0.0.7:8786",
                  "tcp://[::1]:8786"):
        assert plain_address_warning(quiet) is None, quiet
    warning = plain_address_warning("tcp://10.0.0.7:8786")
    assert warning is not None and "\n" not in warning
    assert warning.startswith("cosim: warning: the scheduler tcp://10.0.0.7:8786 is not "
                              "encrypted and not on this machine: whoever can reach it can run "
                              "code on its workers; use a tls:// scheduler")
    assert plain_address_warning("ws://192.0.2.1:8786") is not None


def test_tls_options_are_checked_in_words(certs_free_config, tmp_path):
    pem = tmp_path / "a.pem"
    pem.write_text("x")
    none = {"--tls-ca-file": None, "--tls-cert": None, "--tls-key": None}
    assert tls_settings(None, none) == {} and tls_settings("tcp://127.0.0.1:1", none) == {}
    cases = [
        ("tcp://127.0.0.1:1", {"--tls-ca-file": pem},
         "--tls-ca-file: only for a tls:// scheduler; --scheduler tcp://127.0.0.1:1 is not one"),
        (None, {"--tls-cert": pem}, "--tls-cert: only for a tls:// scheduler; a local cluster"),
        ("tls://127.0.0.1:1", {"--tls-ca-file": pem, "--tls-key": pem},
         f"--tls-key {pem}: give the certificate it belongs to with --tls-cert"),
        ("tls://127.0.0.1:1", {"--tls-cert": tmp_path / "missing.pem"},
         f"--tls-cert {tmp_path / 'missing.pem'}: there is no such file"),
        ("tls://127.0.0.1:1", {"--tls-cert": pem}, "and --tls-ca-file is not given (nor Dask's "
         "distributed.comm.tls.ca-file)"),
    ]
    for address, given, words in cases:
        with pytest.raises(UserError) as exc:
            tls_settings(address, {**none, **given})
        assert words in str(exc.value)
    assert tls_settings("tls://127.0.0.1:1", {**none, "--tls-ca-file": pem, "--tls-cert": pem}) \
        == {TLS_KEYS["--tls-ca-file"]: str(pem), TLS_KEYS["--tls-cert"]: str(pem)}


@pytest.fixture
def certs_free_config():
    """Dask's configuration without any TLS file, whatever the environment says."""
    import dask

    with dask.config.set({key: None for key in TLS_KEYS.values()}):
        yield
