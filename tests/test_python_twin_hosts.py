"""The pythonfmu and pythonfmu3 twins in plain fmpy (no project master, no debug logging):
FMU-state bytes checked before decoding, errors and warnings reaching the host's logger
whatever loggingOn says, the FMI 3.0 twins from a start time other than 0, and what the
wrappers let the slave know of the GUID / instantiation token (docs/hosts.md, "Python
twins: GUID, FMU state, start time").

Value references are looked up by name in each modelDescription, never written here.
"""

from __future__ import annotations

import math
import sys
import zlib
from pathlib import Path

import pytest
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave
from fmpy.fmi3 import FMU3Slave
from hosts_support.fmi2_log import Fmi2Log

from fmu_src import slave_logic

FMI2 = {"plant": "FingerPlant", "controller": "BacksteppingController"}
FMI3 = {"plant": "FingerPlant3", "controller": "BacksteppingController3"}
WORDS = "parameter m1 = -1.0 must be > 0"


@pytest.fixture(scope="module")
def built(fmus, fmus3) -> dict[str, Path]:
    """The pythonfmu and pythonfmu3 twins by modelIdentifier."""
    return {p.stem: p for p in [fmus["plant"], fmus["controller"], *fmus3.values()]}


class Host:
    """One FMU instance in plain fmpy: FMU2Slave or FMU3Slave, the host's own logger."""

    def __init__(self, path: Path, tmp: Path, name: str = "x", logging_on: bool = False,
                 guid: str | None = None):
        self.md = read_model_description(str(path))
        self.v3 = self.md.fmiVersion == "3.0"
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.log: list[tuple[int, str, str]] = []  # status, category, message
        token = self.md.instantiationToken if self.v3 else self.md.guid
        cls = FMU3Slave if self.v3 else FMU2Slave
        self.fmu = cls(guid=token if guid is None else guid,
                       unzipDirectory=extract(str(path), str(tmp / name)),
                       modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=name)
        self._log2: Fmi2Log | None = None
        if self.v3:  # fmpy gives each FMI 3.0 instance its own logMessage callback
            self.fmu.instantiate(loggingOn=logging_on, logMessage=self._log3)
        else:  # fmpy's FMI 2.0 proxy has one logger per process: routed by instance
            self._log2 = Fmi2Log(self.log)
            self.fmu.instantiate(callbacks=self._log2.callbacks, loggingOn=logging_on)
        self.alive = True

    def _log3(self, env, status, category, message) -> None:
        self.log.append((status, (category or b"").decode(), (message or b"").decode()))

    def messages(self, status: int | None = None) -> list[str]:
        return [m for s, _, m in self.log if status is None or s == status]

    def set_real(self, values: dict[str, float]) -> None:
        (self.fmu.setFloat64 if self.v3 else self.fmu.setReal)(
            [self.vr[k] for k in values], list(values.values()))

    def get_real(self, names: list[str]) -> list[float]:
        return (self.fmu.getFloat64 if self.v3 else self.fmu.getReal)([self.vr[n] for n in names])

    def start(self, t0: float = 0.0) -> None:
        if self.v3:
            self.fmu.enterInitializationMode(startTime=t0)
        else:
            self.fmu.setupExperiment(startTime=t0)
            self.fmu.enterInitializationMode()
        self.fmu.exitInitializationMode()

    def step(self, t: float, h: float) -> None:
        result = self.fmu.doStep(t, h)
        if self.v3:
            assert not any(result[:3]), result

    def get_state(self):
        return self.fmu.getFMUState() if self.v3 else self.fmu.getFMUstate()

    def set_state(self, state) -> None:
        self.fmu.setFMUState(state)

    def serialize(self, state) -> bytes:
        return self.fmu.serializeFMUState(state) if self.v3 else self.fmu.serializeFMUstate(state)

    def deserialize(self, blob: bytes):
        return self.fmu.deserializeFMUState(blob) if self.v3 else self.fmu.deSerializeFMUstate(blob)

    def close(self) -> None:
        if self.alive:
            self.alive = False
            self.fmu.freeInstance()
            if self._log2 is not None:
                self._log2.forget()


def _fatal(call) -> int:
    with pytest.raises(FMICallException) as exc:
        call()
    return exc.value.status


def _names(v3: bool) -> dict[str, str]:
    return FMI3 if v3 else FMI2


# --- errors and warnings reach the host without debug logging -----------------------------------

@pytest.mark.parametrize("v3", [False, True], ids=["fmi2", "fmi3"])
def test_a_refused_parameter_is_named_to_a_host_without_debug_logging(built, tmp_path, v3):
    """loggingOn false, a logger given: the error naming the parameter and value arrives
    (pythonfmu 0.7.0's wrapper alone drops every message with logging off), before the
    wrapper's own fatal message where the wrapper sends one (pythonfmu3)."""
    h = Host(built[_names(v3)["plant"]], tmp_path)
    try:
        h.set_real({"m1": -1.0})
        if v3:
            h.fmu.enterInitializationMode(startTime=0.0)
        else:
            h.fmu.setupExperiment(startTime=0.0)
            h.fmu.enterInitializationMode()
        assert _fatal(h.fmu.exitInitializationMode) == 4
        errors = h.messages(3)
        assert any(WORDS in m for m in errors), h.log
        assert h.log[0][0] == 3 and WORDS in h.log[0][2]  # the FMU's words come first
        assert not h.messages(0)
    finally:
        h.close()


@pytest.mark.parametrize("v3", [False, True], ids=["fmi2", "fmi3"])
def test_errors_and_warnings_pass_any_category_filter(built, tmp_path, v3):
    """Logging on with only logStatusDiscard named: a warning (the controller stepped at a
    step other than Ts) and an error (a step at the wrong time) still arrive."""
    h = Host(built[_names(v3)["controller"]], tmp_path, logging_on=True)
    try:
        h.fmu.setDebugLogging(True, ["logStatusDiscard"])
        h.start()
        h.step(0.0, 0.02)
        assert any("differs from Ts" in m for m in h.messages(1)), h.log
        with pytest.raises(FMICallException) as exc:
            h.fmu.doStep(1.0, 0.01)
        assert exc.value.status == 2  # discarded, in both versions
        assert any("currentCommunicationPoint = 1.0 but the FMU is at t = 0.02" in m
                   for m in h.messages(3)), h.log
    finally:
        h.close()


@pytest.mark.slow  # an instance per case
@pytest.mark.parametrize("v3", [False, True], ids=["fmi2", "fmi3"])
@pytest.mark.parametrize("logging_on", [False, True], ids=["off", "on"])
def test_status_ok_messages_follow_logging_on(built, tmp_path, v3, logging_on):
    """A status OK message (fmi*SetFMUState says which state it restored) reaches the host
    only with logging on; with it off nothing at all arrives from a run without problems."""
    h = Host(built[_names(v3)["plant"]], tmp_path, logging_on=logging_on)
    try:
        h.start()
        h.step(0.0, 0.01)
        state = h.get_state()
        h.step(0.01, 0.01)
        h.set_state(state)
        restored = [m for m in h.messages(0) if "FMU state of t = 0.01 restored" in m]
        assert len(restored) == (1 if logging_on else 0), h.log
        if not logging_on:
            assert h.log == []
    finally:
        h.close()


# --- FMI 3.0 twins from a start time other than 0 --------------------------------------------

@pytest.mark.slow  # runs of both versions
@pytest.mark.parametrize("kind", ["plant", "controller"])
def test_fmi3_twin_from_start_time_5_equals_the_fmi2_twin_bit_for_bit(built, tmp_path, kind):
    """fmpy FMU3Slave and FMU2Slave from startTime = 5, 100 steps of 0.01 with the same
    inputs: every output after every step is the same double. (pythonfmu3 0.3.4 does not
    pass the start time: the first fmi3DoStep's currentCommunicationPoint stands for it.)"""
    hosts = [Host(built[names[kind]], tmp_path / names[kind]) for names in (FMI2, FMI3)]
    inputs = {"plant": lambda t: {"E": 2.0 * math.sin(3.0 * t)},
              "controller": lambda t: {"theta1": 0.2 * math.sin(t), "omega1": 0.2 * math.cos(t),
                                       "tau_a": 0.01 * math.sin(2.0 * t)}}[kind]
    outputs = [v.name for v in hosts[0].md.modelVariables if v.causality == "output"]
    try:
        rows = []
        for h in hosts:
            h.start(5.0)
            row = []
            for k in range(100):
                t = 5.0 + k * 0.01
                h.set_real(inputs(t))
                h.step(t, 0.01)
                row.append(tuple(h.get_real(outputs)))
            rows.append(row)
        assert len(rows[1]) == 100
        assert rows[1] == rows[0]
        assert hosts[1].get_real(["time"]) == [5.0 + 99 * 0.01 + 0.01]
        # logging off: the note on the start time (status OK) stays in the FMU; the
        # warnings (the tendon going slack, for the plant) reach the host, the same from both
        assert hosts[1].messages(0) == [] and hosts[0].messages(0) == []
        assert hosts[1].log == hosts[0].log
    finally:
        for h in hosts:
            h.close()


# --- FMU-state bytes -----------------------------------------------------------------------------

def _blob(built, tmp_path, name: str) -> bytes:
    h = Host(built[name], tmp_path, name="src" + name)
    try:
        h.start()
        for k in range(20):
            h.step(k * 0.01, 0.01)
        state = h.get_state()
        return h.serialize(state)
    finally:
        h.close()


def _flip(b: bytes, at: int) -> bytes:
    return b[:at] + bytes([b[at] ^ 0x10]) + b[at + 1:]


CASES = {  # name -> (bytes from a good blob of this FMU and one of the other FMU, words)
    "garbage": (lambda b, other: b"not an FMU state at all", "(bad magic)"),
    "empty-json": (lambda b, other: b"{}", "(bad magic)"),
    "truncated": (lambda b, other: b[: len(b) // 2], "truncated: size"),
    "header-only": (lambda b, other: b[:30], "truncated: size 30"),
    "trailing": (lambda b, other: b + b"\0\0", "2 bytes after the FMU state"),
    "flipped-payload": (lambda b, other: _flip(b, len(b) - 40), "checksum mismatch"),
    "flipped-guid": (lambda b, other: _flip(b, 25), "checksum mismatch"),
    "flipped-magic": (lambda b, other: _flip(b, 0), "(bad magic)"),
    "other-fmu": (lambda b, other: other, "made by another FMU ({"),
}


@pytest.mark.slow  # an instance per case
@pytest.mark.parametrize("v3", [False, True], ids=["fmi2", "fmi3"])
@pytest.mark.parametrize("case", list(CASES))
def test_bad_state_bytes_are_refused_with_words_before_the_fatal(built, tmp_path, v3, case):
    """Bytes that are not a serialized state of this FMU: fmi*DeserializeFMUState answers
    Fatal (pythonfmu turns the refusal into it) after the FMU's words, logged as an error
    naming what is wrong; then the instance is freed cleanly."""
    names = _names(v3)
    blob = _blob(built, tmp_path, names["plant"])
    other = _blob(built, tmp_path, names["controller"])
    make, words = CASES[case]
    h = Host(built[names["plant"]], tmp_path, logging_on=True)  # to see pythonfmu's fatal too
    try:
        h.start()
        assert _fatal(lambda: h.deserialize(make(blob, other))) == 4
        first = next(i for i, (s, _, m) in enumerate(h.log) if s == 3)
        assert words in h.log[first][2], h.log
        function = "fmi3DeserializeFMUState" if v3 else "fmi2DeSerializeFMUstate"
        assert h.log[first][2].startswith(f"x: {function}: "), h.log
        assert "JSONDecodeError" not in " ".join(h.messages())
        fatal = [i for i, (s, _, _) in enumerate(h.log) if s == 4]
        assert fatal and fatal[0] > first, h.log  # pythonfmu's own message comes after
    finally:
        h.close()


@pytest.mark.slow  # instances of both versions
def test_the_fmi2_twins_state_is_another_fmu_to_the_fmi3_twin(built, tmp_path):
    blob = _blob(built, tmp_path, "FingerPlant")
    h = Host(built["FingerPlant3"], tmp_path)
    try:
        h.start()
        assert _fatal(lambda: h.deserialize(blob)) == 4
        guid2 = read_model_description(str(built["FingerPlant"])).guid
        assert f"made by another FMU ({guid2})" in h.messages(3)[0], h.log
    finally:
        h.close()


@pytest.mark.slow  # hundreds of refused calls in one process
@pytest.mark.parametrize("v3", [False, True], ids=["fmi2", "fmi3"])
def test_refusals_in_a_row_keep_the_interpreter_whole(built, tmp_path, v3):
    """The wrapper releases the caller's references twice after a refusal; raise_in_fmu
    compensates: 25 refused deserializations in one process, each instance then freed."""
    name = _names(v3)["plant"]
    for k in range(25):
        h = Host(built[name], tmp_path, name=f"r{k}")
        try:
            blob = b"FMUSTATE" + bytes(k)
            assert _fatal(lambda: h.deserialize(blob)) == 4  # noqa: B023 (called at once)
            assert h.messages(3), h.log
        finally:
            h.close()


@pytest.mark.slow  # several instances
@pytest.mark.parametrize("v3", [False, True], ids=["fmi2", "fmi3"])
def test_with_several_instances_bad_bytes_are_refused_where_the_state_is_set(built, tmp_path, v3):
    """The wrapper asks the slave class, not the instance, to decode the bytes: with two
    instances of the FMU alive the class cannot tell which one called, so it does not raise
    (that would release the wrong instance's references); the state it gives is refused
    by fmi*SetFMUState, with the words, on the instance it is given to."""
    name = _names(v3)["plant"]
    a, b = Host(built[name], tmp_path, name="a"), Host(built[name], tmp_path, name="b")
    try:
        for h in (a, b):
            h.start()
        state = b.deserialize(b"garbage")
        assert a.log == b.log == []
        assert _fatal(lambda: b.set_state(state)) == 4
        function = "fmi3SetFMUState" if v3 else "fmi2SetFMUstate"
        assert any(m.startswith(f"b: {function}: the FMU state given was refused by ")
                   and m.endswith("(bad magic)") for m in b.messages(3)), b.log
        assert a.log == []
        a.step(0.0, 0.01)  # the other instance goes on
        # and what a says lands in a's log, not in b's (b, made last, would get every
        # message with a logger per instance: fmpy's FMI 2.0 proxy keeps only the last)
        seen_by_b = list(b.log)
        with pytest.raises(FMICallException) as exc:
            a.fmu.doStep(1.0, 0.01)
        assert exc.value.status == 2
        assert a.messages(3) == ["a: currentCommunicationPoint = 1.0 but the FMU is at t = 0.01"]
        assert b.log == seen_by_b
    finally:
        a.close()
        b.close()


@pytest.mark.slow  # runs of both versions
@pytest.mark.parametrize("v3", [False, True], ids=["fmi2", "fmi3"])
def test_good_bytes_restore_and_rerun_bit_for_bit(built, tmp_path, v3):
    name = _names(v3)["plant"]
    src = Host(built[name], tmp_path, name="src")
    dst = Host(built[name], tmp_path, name="dst")
    try:
        for h in (src, dst):
            h.start()
        for k in range(50):
            src.set_real({"E": math.sin(k * 0.01)})
            src.step(k * 0.01, 0.01)
        blob = src.serialize(src.get_state())
        assert blob.startswith(slave_logic.STATE_MAGIC)

        def run(h: Host) -> list[list[float]]:
            out = []
            for k in range(50, 100):
                h.set_real({"E": math.sin(k * 0.01)})
                h.step(k * 0.01, 0.01)
                out.append(h.get_real(["theta1", "omega1", "tau_a", "tendon_tension"]))
            return out

        first = run(src)
        dst.set_state(dst.deserialize(blob))
        assert run(dst) == first
        assert dst.messages(3) == []
    finally:
        src.close()
        dst.close()


def test_state_checks_name_what_is_wrong():
    """slave_logic.state_problem, without an FMU: each check and its words."""
    guid = "{0000-test}"
    state = {"a": 1.5, "x": [0.1, -0.0, math.inf], slave_logic._STATE_KEY: guid}
    good = slave_logic.state_to_bytes(guid, state)
    problem, decoded = slave_logic.state_problem(guid, good)
    assert problem is None and decoded["x"][2] == math.inf and math.copysign(1, decoded["x"][1]) < 0
    version = good[:8] + (2).to_bytes(4, "little") + good[12:]
    version = version[:-4] + zlib.crc32(version[:-4]).to_bytes(4, "little")
    assert slave_logic.state_problem(guid, version)[0] == "format version 2, this FMU reads version 1"
    assert slave_logic.state_problem("{other}", good)[0] == \
        f"made by another FMU ({guid}), this is {{other}}"
    assert "checksum mismatch" in slave_logic.state_problem(guid, good[:-1] + b"\0")[0]
    assert slave_logic.state_problem(guid, b"")[0] == \
        "the 0 bytes are not an FMU state of this FMU (bad magic)"


# --- the GUID / instantiation token --------------------------------------------------------------

@pytest.mark.parametrize("name", [*FMI2.values(), *FMI3.values()])
def test_the_slave_knows_the_guid_its_modeldescription_has(built, tmp_path, name):
    """The slave computes its GUID from its package name (the build's digest), and it is
    the modelDescription's: the identity its serialized states carry."""
    h = Host(built[name], tmp_path)
    try:
        token = h.md.instantiationToken if h.v3 else h.md.guid
        module = next(m for n, m in sys.modules.items()
                      if n.startswith(f"_{name.lower()}_") and n.endswith(".slave_logic"))
        assert module.fmu_guid(name) == token
        h.start()
        assert token.encode() in h.serialize(h.get_state())
    finally:
        h.close()


@pytest.mark.slow  # an instance per FMU
@pytest.mark.parametrize("name", [*FMI2.values(), *FMI3.values()])
def test_a_wrong_guid_is_not_seen_by_the_python_twins(built, tmp_path, name):
    """pythonfmu 0.7.0 and pythonfmu3 0.3.4 do not hand the GUID / instantiation token to
    the slave (the keyword arguments are instance_name, resources, logger and visible:
    the format "{ss,ss,sn,si}" in both binaries), so the Python twins cannot refuse a
    wrong one: it instantiates and runs (docs/hosts.md). If a wrapper starts passing it,
    this test fails and the slave can check it."""
    h = Host(built[name], tmp_path, guid="{00000000-0000-0000-0000-000000000000}")
    try:
        h.start()
        h.step(0.0, 0.01)
    finally:
        h.close()
    binaries = Path(tmp_path / "x" / "binaries")
    lib = next(p for p in binaries.rglob("*.so"))
    data = lib.read_bytes()
    assert b"{ss,ss,sn,si}" in data
    for key in (b"instance_name", b"resources", b"visible"):
        assert key + b"\0" in data
    assert b"guid\0" not in data and b"instantiation_token\0" not in data and b"token\0" not in data


def test_outside_an_fmu_the_identity_is_model_and_source_digest():
    identity = slave_logic.fmu_guid("FingerPlant")
    assert identity.startswith("FingerPlant (sources ") and len(identity) == len("FingerPlant (sources ") + 17
