"""FMU state of the native FMUs (FMI 2.0 and 3.0, co-simulation and Model Exchange), and
their logging: errors and warnings reach the host whatever loggingOn says.

Written with fmpy's FMU2Slave / FMU3Slave / FMU2Model / FMU3Model directly (not the master),
value references looked up by name in the modelDescription. Outputs are compared bit for
bit (their bytes), not with ==.
"""

from __future__ import annotations

import csv
import math
import struct
import subprocess
import sys
import zlib
from ctypes import POINTER, byref, c_char, c_size_t, c_ubyte, c_void_p, cast
from pathlib import Path

import pytest
from fmpy.fmi1 import FMICallException
from hosts_support.raw_instance import RawInstance

from cosim.build.description import fmi3_name
from cosim.build.native import NATIVE_CONTROLLER_NAME, NATIVE_NAME

pytestmark = pytest.mark.slow  # every test runs the native FMUs (natives: tests/conftest.py)
PLANT2, CONTROLLER2 = NATIVE_NAME, NATIVE_CONTROLLER_NAME
PLANT3, CONTROLLER3 = fmi3_name(PLANT2), fmi3_name(CONTROLLER2)
ALL = [PLANT2, CONTROLLER2, PLANT3, CONTROLLER3]
OTHER = {PLANT2: CONTROLLER2, CONTROLLER2: PLANT2, PLANT3: CONTROLLER3, CONTROLLER3: PLANT3}
H = 0.01


class Inst(RawInstance):
    """One instance of a native FMU with its log: [(status, category, message)]."""

    def __init__(self, fmu: Path, instance: str = "a", logging_on: bool = False, me: bool = False):
        super().__init__(fmu, instance, logging_on, me)
        md = self.md
        self.reals = [v.valueReference for v in md.modelVariables
                      if v.causality == "output" and v.type in ("Real", "Float64")]
        self.inputs = [v.name for v in md.modelVariables if v.causality == "input"]

    def initialize(self, start: float = 0.0) -> None:
        self.enter_initialization(start)
        self.fmu.exitInitializationMode()

    def run(self, t0: float, n: int) -> bytes:
        """n steps from t0 with inputs that follow t; every Real output after each, as bytes."""
        out = []
        for k in range(n):
            t = t0 + k * H
            for j, name in enumerate(self.inputs):
                self.set_real(name, 0.5 * math.sin(3.0 * t + j) + (1.0 if name == "E" else 0.0))
            self.fmu.doStep(t, H)
            out += self.get_reals(self.reals)
        return struct.pack(f"{len(out)}d", *out)



def _status(call) -> int:
    try:
        call()
    except FMICallException as exc:
        return exc.status
    return 0


def _serialize(s: Inst, state) -> bytes:
    return bytes(s.fmu.serializeFMUState(state))


def _deserialize(s: Inst, blob: bytes) -> c_void_p:
    """fmi*DeserializeFMUState of exactly these bytes (fmpy's own call copies through a C
    string buffer)."""
    state = c_void_p()
    byte = c_ubyte if s.fmi3 else c_char
    buf = (byte * len(blob)).from_buffer_copy(blob) if blob else None
    if s.fmi3:
        s.fmu.fmi3DeserializeFMUState(s.fmu.component, cast(buf, POINTER(c_ubyte)), len(blob),
                                      byref(state))
    else:
        s.fmu.fmi2DeSerializeFMUstate(s.fmu.component, buf, len(blob), byref(state))
    return state


# --- get, set, serialize, deserialize: the same bits ----------------------------------------------

@pytest.mark.parametrize("name", ALL)
def test_a_restored_state_reruns_bit_for_bit(natives, name):
    """State at t = 1 s, run to 2 s, state set, run to 2 s again: the same bits; serialized,
    deserialized and set: the same; in a fresh instance: the same."""
    s, fresh = Inst(natives[name]), Inst(natives[name], "b")
    try:
        s.initialize()
        s.run(0.0, 100)
        state = s.fmu.getFMUState()
        first = s.run(1.0, 100)
        s.fmu.setFMUState(state)
        assert s.run(1.0, 100) == first
        blob = _serialize(s, state)
        assert blob == _serialize(s, state)  # serializing changes nothing
        again = _deserialize(s, blob)
        s.fmu.setFMUState(again)
        assert s.run(1.0, 100) == first
        s.fmu.freeFMUState(again)
        s.fmu.freeFMUState(state)
        # a fresh instance, only instantiated: the state brings it to t = 1 s in step mode
        restored = _deserialize(fresh, blob)
        fresh.fmu.setFMUState(restored)
        assert fresh.run(1.0, 100) == first
        fresh.fmu.freeFMUState(restored)
        assert not fresh.messages(3) and not s.messages(3), (s.log, fresh.log)
    finally:
        s.close()
        fresh.close()


@pytest.mark.parametrize("name", [PLANT2, PLANT3])
def test_a_state_taken_before_initialization_restores_that_state(natives, name):
    """Taken in instantiated, set after a run: the instance is instantiated again (startTime
    and initialization allowed), and the rerun gives the first run's bits. Taken in step
    mode, set after fmi*Terminate: stepping is allowed again."""
    s = Inst(natives[name])
    try:
        start = s.fmu.getFMUState()
        s.initialize()
        first = s.run(0.0, 50)
        s.fmu.setFMUState(start)
        s.initialize()  # enterInitializationMode is allowed only when instantiated
        assert s.run(0.0, 50) == first
        mid = s.fmu.getFMUState()
        tail = s.run(0.5, 20)
        s.fmu.terminate()
        assert _status(lambda: s.fmu.doStep(0.7, H)) == 3
        s.fmu.setFMUState(mid)
        assert s.run(0.5, 20) == tail
    finally:
        s.close()


@pytest.mark.parametrize("name", [PLANT2, PLANT3])
def test_a_state_after_a_discarded_step_and_back_before_it(natives, name):
    """A state taken before a discarded step brings the instance back to where it can step."""
    s = Inst(natives[name])
    try:
        s.initialize()
        s.run(0.0, 10)
        before = s.fmu.getFMUState()
        assert _status(lambda: s.fmu.doStep(0.5, H)) == 2  # wrong time: discarded
        failed = s.fmu.getFMUState()  # allowed after a discarded step too
        s.fmu.setFMUState(before)
        first = s.run(0.1, 10)
        s.fmu.setFMUState(failed)
        assert _status(lambda: s.fmu.doStep(0.1, H)) == 3  # step failed again: not allowed
        s.fmu.setFMUState(before)
        assert s.run(0.1, 10) == first
    finally:
        s.close()


@pytest.mark.parametrize("name", [PLANT2, PLANT3])
def test_model_exchange_state_restores_bit_for_bit(natives, name):
    """The plant's Model Exchange instance: state in continuous-time mode, explicit Euler
    steps, state set, the same steps: the same states and derivatives."""
    s = Inst(natives[name], me=True)
    try:
        fmu = s.fmu
        if s.fmi3:
            fmu.enterInitializationMode(startTime=0.0)
            fmu.exitInitializationMode()
            fmu.updateDiscreteStates()
            n = fmu.getNumberOfContinuousStates()
            get_x, get_dx = fmu.getContinuousStates, fmu.getContinuousStateDerivatives
        else:
            fmu.setupExperiment(startTime=0.0)
            fmu.enterInitializationMode()
            fmu.exitInitializationMode()
            fmu.newDiscreteStates()
            n = s.md.numberOfContinuousStates
            get_x, get_dx = fmu.getContinuousStates, fmu.getDerivatives
        fmu.enterContinuousTimeMode()
        from ctypes import c_double

        x, dx = (c_double * n)(), (c_double * n)()

        def integrate(t0: float, steps: int) -> bytes:
            rows = []
            for k in range(steps):
                s.set_real("E", 1.0 + 0.5 * math.sin(t0 + k * H))
                get_x(x, n)
                get_dx(dx, n)
                fmu.setTime(t0 + (k + 1) * H)
                fmu.setContinuousStates((c_double * n)(*[x[j] + H * dx[j] for j in range(n)]), n)
                fmu.completedIntegratorStep()
                rows += list(x) + list(dx)
            return struct.pack(f"{len(rows)}d", *rows)

        integrate(0.0, 50)
        state = fmu.getFMUState()
        blob = _serialize(s, state)
        first = integrate(0.5, 50)
        fmu.setFMUState(state)
        assert integrate(0.5, 50) == first
        restored = _deserialize(s, blob)
        fmu.setFMUState(restored)
        assert integrate(0.5, 50) == first
        # a co-simulation instance takes no Model Exchange state
        cs = Inst(natives[name], "cs")
        try:
            assert _status(lambda: _deserialize(cs, blob)) == 3
            assert any("it is of a Model Exchange instance, this one is for co-simulation" in m
                       for m in cs.messages(3)), cs.log
        finally:
            cs.close()
    finally:
        s.close()


# --- no addresses in the bytes: the same state, the same bytes ---------------------------------

def _state_bytes_at_one_second(fmu: Path, instance: str) -> tuple[bytes, bytes]:
    """(the serialized state at t = 1 s, the outputs of the run on to 2 s) of a new instance."""
    s = Inst(fmu, instance)
    try:
        s.initialize()
        s.run(0.0, 100)
        state = s.fmu.getFMUState()
        blob = _serialize(s, state)
        return blob, s.run(1.0, 100)
    finally:
        s.close()


_OTHER_PROCESS = """
import sys
from pathlib import Path
sys.path.insert(0, sys.argv[1])
import test_native_fmu_state as t
blob, _ = t._state_bytes_at_one_second(Path(sys.argv[2]), "p")
sys.stdout.write(blob.hex())
"""


@pytest.mark.parametrize("name", ALL)
def test_the_same_state_has_the_same_bytes_in_every_instance_and_process(natives, name):
    """The state holds no heap address (the model data's pointers are NULL in it): two
    instances (another one alive meanwhile, so the heap differs) and another process
    serialize the same state at t = 1 s to the same bytes, and those bytes, restored in a
    fresh instance, run on bit for bit."""
    keep = Inst(natives[name], "k")  # alive during the second run: other heap addresses
    try:
        first, run = _state_bytes_at_one_second(natives[name], "a")
        keep.initialize()
        second, _ = _state_bytes_at_one_second(natives[name], "b")
        assert first == second
        r = subprocess.run([sys.executable, "-c", _OTHER_PROCESS, str(Path(__file__).parent),
                            str(natives[name])], capture_output=True, text=True, timeout=120)
        assert r.returncode == 0, r.stderr
        assert bytes.fromhex(r.stdout) == first
        fresh = Inst(natives[name], "f")
        try:
            restored = _deserialize(fresh, bytes.fromhex(r.stdout))
            fresh.fmu.setFMUState(restored)
            assert fresh.run(1.0, 100) == run
            assert not fresh.messages(3), fresh.log
        finally:
            fresh.close()
    finally:
        keep.close()


# --- refusals ---------------------------------------------------------------------------------

def _token(s: Inst) -> str:
    return s.md.instantiationToken if s.fmi3 else s.md.guid


def _refused(s: Inst, blob: bytes, words: str) -> None:
    n = len(s.log)
    assert _status(lambda: _deserialize(s, blob)) == 3
    new = [m for st, _, m in s.log[n:] if st == 3]
    function = "fmi3DeserializeFMUState" if s.fmi3 else "fmi2DeSerializeFMUstate"
    assert any(f"{function}: {words}" in m for m in new), (words, s.log[n:])


@pytest.mark.parametrize("name", ALL)
def test_bad_bytes_are_refused_in_words(natives, name):
    s, other = Inst(natives[name]), Inst(natives[OTHER[name]], "o")
    try:
        s.initialize()
        s.run(0.0, 10)
        state = s.fmu.getFMUState()
        blob = _serialize(s, state)
        size = len(blob)
        _refused(s, bytes(range(37)), "the 37 bytes are not an FMU state of this FMU (bad magic)")
        _refused(s, b"", "the 0 bytes are not an FMU state of this FMU (bad magic)")
        _refused(s, blob[:-10], f"truncated: size {size - 10}, expected {size}")
        _refused(s, blob[:30], f"truncated: size 30, expected {size}")
        _refused(s, blob + b"\0", f"1 bytes after the FMU state: size {size + 1}, expected {size}")
        for at in (8, 40, size // 2, size - 1):  # version, GUID, payload, checksum
            flipped = bytearray(blob)
            flipped[at] ^= 0x10
            _refused(s, bytes(flipped), f"checksum mismatch: the {size} bytes were changed")
        other.initialize()
        theirs = _serialize(other, other.fmu.getFMUState())
        _refused(s, theirs, f"made by FMU {_token(other)}, this is {_token(s)}")
        # the instance is unchanged and usable: the state still restores
        s.fmu.setFMUState(state)
        s.run(0.1, 2)
        assert s.messages(3) and not [m for m in s.messages() if "Traceback" in m]
    finally:
        s.close()
        other.close()


def _n_vars(s: Inst) -> int:
    """The rows of the variable table (value reference = position, row 0 unused; FMI 3.0's
    independent variable time has a value reference past the table's)."""
    return max(v.valueReference for v in s.md.modelVariables if v.causality != "independent") + 1


def _crafted(s: Inst, blob: bytes, real: dict | None = None, integer: dict | None = None) -> bytes:
    """blob with the payload's r[vr] / i[vr] of the named variables changed and the CRC-32
    made valid again: bytes a host could make by hand."""
    g = struct.unpack_from("<I", blob, 16)[0]
    payload = 24 + g
    n = _n_vars(s)
    out = bytearray(blob[:-4])
    for name, value in (real or {}).items():
        struct.pack_into("=d", out, payload + 8 * s.vr[name], value)
    for name, value in (integer or {}).items():
        struct.pack_into("=i", out, payload + 8 * n + 4 * s.vr[name], value)
    return bytes(out) + struct.pack("<I", zlib.crc32(bytes(out)))


@pytest.mark.parametrize("name", ALL)
def test_hand_made_bytes_with_a_valid_checksum_and_bad_values_are_refused(natives, name):
    """A checksum proves the bytes intact, not where they came from: a state past
    initialization whose parameter is outside its bound or codes (which fmi*SetReal and
    exitInitializationMode would have refused) is refused in words naming it; the same bytes
    with a valid value are taken. A state of instantiated or initialization mode may hold an
    invalid parameter (exit refuses it then): taken, and exit refuses."""
    s = Inst(natives[name])
    try:
        controller = "law" in s.vr
        s.initialize()
        s.run(0.0, 10)
        state = s.fmu.getFMUState()
        blob = _serialize(s, state)
        mode = "step mode" if s.fmi3 else "step complete"
        assert _crafted(s, blob) == blob  # the offsets are the payload's
        _refused(s, _crafted(s, blob, real={"m1": -1.0}),
                 f"the state sets parameter m1 = -1.0, which must be > 0 (state {mode}): refused")
        _refused(s, _crafted(s, blob, real={"m1": math.nan}),
                 "the state sets parameter m1 = nan, which is not finite")
        if controller:
            _refused(s, _crafted(s, blob, integer={"law": 7}),
                     "the state sets parameter law = 7, which is not a known code (1 = ")
        else:
            _refused(s, _crafted(s, blob, integer={"start_at_equilibrium": 5}),
                     "the state sets parameter start_at_equilibrium = 5, which is not a Boolean")
        # a valid value, hand-made too: taken, and the run goes on from it
        good = _deserialize(s, _crafted(s, blob, real={"m1": 0.9 * s.get_reals([s.vr["m1"]])[0]}))
        s.fmu.setFMUState(good)
        s.run(0.1, 5)
        # a state of instantiated mode with m1 = -1.0 set legally: taken; exit refuses m1
        fresh = Inst(natives[name], "f")
        try:
            fresh.set_real("m1", -1.0)
            early = _serialize(fresh, fresh.fmu.getFMUState())
            t = Inst(natives[name], "t")
            try:
                t.fmu.setFMUState(_deserialize(t, early))
                if t.fmi3:
                    t.fmu.enterInitializationMode(startTime=0.0)
                else:
                    t.fmu.setupExperiment(startTime=0.0)
                    t.fmu.enterInitializationMode()
                assert _status(t.fmu.exitInitializationMode) == 3
                assert "t: parameter m1 = -1.0 must be > 0" in t.messages(3), t.log
            finally:
                t.close()
        finally:
            fresh.close()
    finally:
        s.close()


def test_bytes_of_the_other_fmi_version_are_refused(natives):
    s2, s3 = Inst(natives[PLANT2]), Inst(natives[PLANT3], "b")
    try:
        blob = _serialize(s2, s2.fmu.getFMUState())
        _refused(s3, blob, f"made by FMU {_token(s2)}, this is {_token(s3)}")
    finally:
        s2.close()
        s3.close()


@pytest.mark.parametrize("name", ALL)
def test_free_of_null_is_fine_and_unknown_pointers_are_refused(natives, name):
    s, other = Inst(natives[name]), Inst(natives[name], "o")
    try:
        fmi3 = s.fmi3
        free = s.fmu.fmi3FreeFMUState if fmi3 else s.fmu.fmi2FreeFMUstate
        set_ = s.fmu.fmi3SetFMUState if fmi3 else s.fmu.fmi2SetFMUstate
        null = c_void_p()
        assert _status(lambda: free(s.fmu.component, byref(null))) == 0
        assert _status(lambda: free(s.fmu.component, None)) == 0
        assert not s.log
        theirs = other.fmu.getFMUState()  # a state, but of another instance
        for bogus in (c_void_p(12345), theirs):
            n = len(s.log)
            assert _status(lambda b=bogus: set_(s.fmu.component, b)) == 3
            assert any("is not an FMU state of this instance" in m for _, _, m in s.log[n:]), s.log
            assert _status(lambda b=bogus: free(s.fmu.component, byref(c_void_p(b.value)))) == 3
            assert "not freed" in s.log[-1][2]
        mine = s.fmu.getFMUState()
        s.fmu.freeFMUState(mine)
        assert mine.value is None  # the host's variable is set to NULL
        other.fmu.freeFMUState(theirs)
    finally:
        s.close()
        other.close()


@pytest.mark.parametrize("name", [PLANT2, PLANT3])
def test_a_state_passed_where_its_address_belongs_is_freed(natives, name):
    """fmusim's bug: the state itself given to fmi*FreeFMUState. Freed, OK (said with
    loggingOn); the state is gone afterwards."""
    s = Inst(natives[name], logging_on=True)
    try:
        free = s.fmu.fmi3FreeFMUState if s.fmi3 else s.fmu.fmi2FreeFMUstate
        state = s.fmu.getFMUState()
        itself = cast(state, POINTER(c_void_p))  # (a c_void_p itself would be passed byref)
        assert _status(lambda: free(s.fmu.component, itself)) == 0
        assert "given an FMU state itself where the address of one belongs" in s.log[-1][2]
        assert _status(lambda: s.fmu.setFMUState(state)) == 3
    finally:
        s.close()


@pytest.mark.parametrize("name", ALL)
def test_a_state_freed_as_itself_is_stale_and_refused_in_words(natives, name):
    """After fmusim's kind of free the host's variable still holds the address: the state is
    retired (kept until fmi*FreeInstance), not freed, so that address is never read as freed
    memory nor reused by a new state, and every later use of it is refused in words: a
    second free given it itself, a free given its address, set, serialize, get into it."""
    s = Inst(natives[name])
    try:
        fmi3 = s.fmi3
        c = s.fmu.component
        free = s.fmu.fmi3FreeFMUState if fmi3 else s.fmu.fmi2FreeFMUstate
        get = s.fmu.fmi3GetFMUState if fmi3 else s.fmu.fmi2GetFMUstate
        size = s.fmu.fmi3SerializedFMUStateSize if fmi3 else s.fmu.fmi2SerializedFMUstateSize
        stale_words = "freed before (fmi*FreeFMUState was given the state itself"
        s.initialize()
        state = s.fmu.getFMUState()
        itself = cast(state, POINTER(c_void_p))
        assert _status(lambda: free(c, itself)) == 0
        assert not s.messages(3)

        def refused(call, words: str) -> None:
            n = len(s.log)
            assert _status(call) == 3
            assert any(words in m and stale_words in m for st, _, m in s.log[n:] if st == 3), s.log[n:]

        refused(lambda: free(c, itself), "given an FMU state freed before")
        refused(lambda: free(c, itself), "not freed again")
        held = c_void_p(state.value)
        refused(lambda: free(c, byref(held)), "*FMUstate is an FMU state freed before")
        assert held.value == state.value
        refused(lambda: s.fmu.setFMUState(state), "the FMUstate is an FMU state freed before")
        refused(lambda: size(c, state, byref(c_size_t())), "the FMUstate is an FMU state freed before")
        refused(lambda: get(c, byref(held)), "*FMUstate is an FMU state freed before")
        # new states never take the stale address
        new = [s.fmu.getFMUState() for _ in range(20)]
        assert state.value not in [v.value for v in new]
        for v in new:
            s.fmu.setFMUState(v)
            s.fmu.freeFMUState(v)
        s.run(0.0, 5)  # the instance is unharmed
    finally:
        s.close()  # fmi*FreeInstance frees the retired state too


# --- fmusim (the Reference FMUs' importer) ----------------------------------------------------

def _fmusim() -> Path:
    from hosts_support import hosts_dir

    hosts, why = hosts_dir()
    if hosts is None:
        pytest.skip(why)
    exe = hosts / "fmusim"
    if not exe.is_file():
        pytest.skip(f"{exe} is missing")
    return exe


@pytest.mark.parametrize("name", ALL)
def test_fmusim_continues_from_a_state_file(natives, name, tmp_path):
    """--final-fmu-state-file at 1 s, then --initial-fmu-state-file from 1 s to 2 s: both
    runs end with exit code 0 (fmusim passes the state itself to fmi*FreeFMUState), and the
    last row is the uninterrupted run's."""
    exe = _fmusim()
    fmu = str(natives[name])
    common = [str(exe), "--interface-type", "cs", "--output-interval", "0.01"]

    def fmusim(*args: str) -> list[list[str]]:
        out = tmp_path / "out.csv"
        r = subprocess.run([*common, *args, "--output-file", str(out), fmu], capture_output=True,
                           text=True, timeout=120, cwd=tmp_path)
        assert r.returncode == 0, r.stdout + r.stderr
        assert "[Error]" not in r.stdout + r.stderr, r.stdout + r.stderr
        with out.open() as f:
            return list(csv.reader(f))

    whole = fmusim("--stop-time", "2")
    state = tmp_path / "s.bin"
    fmusim("--stop-time", "1", "--final-fmu-state-file", str(state))
    assert state.stat().st_size > 0
    rest = fmusim("--start-time", "1", "--stop-time", "2", "--initial-fmu-state-file", str(state))
    assert rest[0] == whole[0] and float(rest[-1][0]) == 2.0
    assert rest[-1] == whole[-1]


# --- logging: errors and warnings whatever loggingOn says -------------------------------------

@pytest.mark.parametrize("name", [PLANT2, PLANT3])
def test_a_refused_parameter_is_said_with_logging_off(natives, name):
    s = Inst(natives[name], logging_on=False)
    try:
        s.set_real("m1", -1.0)
        if s.fmi3:
            s.fmu.enterInitializationMode(startTime=0.0)
        else:
            s.fmu.setupExperiment(startTime=0.0)
            s.fmu.enterInitializationMode()
        assert _status(s.fmu.exitInitializationMode) == 3
        assert (3, "logStatusError", "a: parameter m1 = -1.0 must be > 0") in s.log, s.log
    finally:
        s.close()


@pytest.mark.parametrize("name", [PLANT2, PLANT3])
def test_the_slack_tendon_warning_arrives_with_logging_off(natives, name):
    s = Inst(natives[name], logging_on=False)
    try:
        s.initialize()
        s.set_real("E", -24.0)
        for k in range(100):
            if _status(lambda k=k: s.fmu.doStep(k * H, H)) > 1 or s.messages(1):
                break
        warnings = s.messages(1)
        assert any("tendon tension" in m and "the taut-tendon assumption" in m for m in warnings), s.log
        assert all(c == "logStatusWarning" for st, c, _ in s.log if st == 1)
    finally:
        s.close()


@pytest.mark.parametrize("name", [CONTROLLER2, CONTROLLER3])
def test_the_controllers_step_warning_arrives_with_logging_off(natives, name):
    s = Inst(natives[name], logging_on=False)
    try:
        s.initialize()
        s.fmu.doStep(0.0, 2 * H)  # Ts is 0.01 s
        assert any("communication step 0.02 s differs from Ts = 0.01 s" in m
                   for m in s.messages(1)), s.log
    finally:
        s.close()


@pytest.mark.parametrize("name", [PLANT2, PLANT3])
@pytest.mark.parametrize("logging_on", [False, True])
def test_info_messages_follow_logging_on_and_the_categories(natives, name, logging_on):
    """What the FMU did (status OK: an FMU state set) is said only with loggingOn (or its
    category logAll switched on); a refusal always, also with every category off."""
    s = Inst(natives[name], logging_on=logging_on)
    try:
        s.initialize()
        state = s.fmu.getFMUState()
        s.fmu.setFMUState(state)
        infos = s.messages(0)
        if logging_on:
            function = "fmi3SetFMUState" if s.fmi3 else "fmi2SetFMUstate"
            mode = "step mode" if s.fmi3 else "step complete"
            assert infos == [f"a: {function}: back to t = 0.0 (state {mode})"], s.log
            assert [c for st, c, _ in s.log if st == 0] == ["logAll"]
        else:
            assert infos == [], s.log
        s.fmu.setDebugLogging(False, [])  # every category off
        s.fmu.setFMUState(state)
        assert s.messages(0) == infos
        assert _status(lambda: s.fmu.doStep(0.5, H)) == 2
        assert any("currentCommunicationPoint = 0.5 but the FMU is at t = 0.0" in m
                   for m in s.messages(3)), s.log
        s.fmu.setDebugLogging(True, ["logAll"])
        s.fmu.setFMUState(state)
        assert len(s.messages(0)) == len(infos) + 1
    finally:
        s.close()
