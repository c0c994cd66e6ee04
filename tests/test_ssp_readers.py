"""The exported SSP package in readers that nobody in this project wrote: OMSimulator
(its Python import and its C++ importer), ecos (ecospy), libcosim (libcosimpy) and fmpy's
simulate_ssp, each on the cubic scenario (not the FMUs' default step, so that a reader
that drops the package's parameters runs a visibly different trajectory), 10 s at 0.01 s,
theta1 compared with cosim's own master on the same FMUs.

OMSimulator orders the connections by the declared dependencies, as cosim's Gauss-Seidel
master does; ecos and libcosim step all FMUs on the outputs of the previous communication
point, as `--scheme jacobi` does (one step of delay: their runs are 7.4e-4 rad from the
Gauss-Seidel run, and within TOL of the Jacobi one). OMSimulator and ecos accumulate time
(t += h: 9.99999999999983 s after 1000 steps), so the controller's reference is taken at
times up to 1.7e-13 s off: that is the 1e-14 rad they differ by. See docs/hosts.md, "The SSP
package in other readers"."""

from __future__ import annotations

import ctypes
import gc
import os
from pathlib import Path
from xml.etree import ElementTree

import numpy as np
import pytest
from fmpy import read_model_description

from cosim.build.description import fmi3_name
from cosim.build.native import NATIVE_CONTROLLER_NAME, NATIVE_NAME
from cosim.master.fmi2 import release_embedded_python
from cosim.studies.scenarios import run_scenario, start_values
from cosim.studies.ssp import PARAMETER_SET, export_ssp, package_experiment, package_parameters

pytestmark = pytest.mark.slow  # the SSP package in four other masters, with reference runs
STEPS = 1000  # 10 s at 0.01 s
H = 0.01
TOL = 1e-12  # rad: same FMUs, same ordering; the readers' accumulated time moves 1e-14
KINDS2 = ["python2", "native2"]
KINDS = KINDS2 + ["python3", "native3"]


def _import(module: str, why: str):
    try:
        return __import__(module, fromlist=["_"])
    except (ImportError, OSError) as e:  # ecospy: OSError when libtbb12 is missing
        pytest.skip(f"{module} cannot be imported ({e}): {why}")


class _Case:
    """One FMU pair: its exported cubic package and cosim's runs of the same FMUs."""

    def __init__(self, plant: Path, controller: Path, out: Path) -> None:
        self.plant, self.controller = plant, controller
        self.fmi = read_model_description(str(plant)).fmiVersion
        self.ssp = export_ssp(plant, controller, out / "loop.ssp",
                              start_values("cubic", 2, None), H, STEPS * H)
        self._runs: dict[tuple[str, str], np.ndarray] = {}

    def theta1(self, scheme: str = "gauss-seidel", scenario: str = "cubic") -> np.ndarray:
        """cosim's theta1 at t = 0, 0.01, ..., 10 s."""
        key = (scheme, scenario)
        if key not in self._runs:
            run = run_scenario(self.plant, self.controller, scenario, 2, H, STEPS * H,
                               scheme=scheme, echo=None)
            self._runs[key] = np.array(run.result.recorder.column("plant.theta1"))
            assert len(self._runs[key]) == STEPS + 1
        return self._runs[key]

    def vr(self, name: str) -> int:
        """The plant's value reference of a variable, from its modelDescription."""
        return next(v.valueReference for v in read_model_description(str(self.plant)).modelVariables
                    if v.name == name)


# each kind's (plant, controller), by modelIdentifier
_PAIRS = {"python2": ("FingerPlant", "BacksteppingController"),
          "native2": (NATIVE_NAME, NATIVE_CONTROLLER_NAME),
          "python3": (fmi3_name("FingerPlant"), fmi3_name("BacksteppingController")),
          "native3": (fmi3_name(NATIVE_NAME), fmi3_name(NATIVE_CONTROLLER_NAME))}


class _Cases:
    """The cases by kind, each made when a test first asks for it (so that the pythonfmu
    cases compile no C), kept for the module's other tests."""

    def __init__(self, made: dict[str, _Case], out: Path, fmu_named) -> None:
        self.made, self.out, self.fmu_named = made, out, fmu_named

    def __getitem__(self, kind: str) -> _Case:
        if kind not in self.made:
            pair = tuple(self.fmu_named(n) for n in _PAIRS[kind])
            out = self.out / kind
            out.mkdir()
            self.made[kind] = _Case(*pair, out)
        return self.made[kind]


@pytest.fixture(scope="module")
def made_cases(tmp_path_factory) -> tuple[dict[str, _Case], Path]:
    return {}, tmp_path_factory.mktemp("ssp_readers")


@pytest.fixture
def cases(made_cases, fmu_named) -> _Cases:
    return _Cases(*made_cases, fmu_named)


def _mapped_libraries() -> set[str]:
    with open("/proc/self/maps") as f:
        return {line.split(None, 5)[5].strip().removesuffix(" (deleted)")
                for line in f if len(line.split(None, 5)) == 6 and ".so" in line}


class _ReleasePythonFMUs:
    """Release the embedded Python of the pythonfmu libraries a foreign host loaded (as
    cosim's master does for its own, cosim.master.fmi2.release_embedded_python), once the host
    has freed its instances: pythonfmu 0.7.0 and pythonfmu3 0.3.4 otherwise free it at exit
    after its static is gone."""

    def __enter__(self):
        self.before = _mapped_libraries()
        return self

    def __exit__(self, *exc) -> None:
        gc.collect()  # libcosimpy frees its execution in __del__
        for path in sorted(_mapped_libraries() - self.before):
            try:
                lib = ctypes.CDLL(path, mode=os.RTLD_NOLOAD)
            except OSError:
                continue  # unloaded meanwhile
            release_embedded_python(lib)


def _max_diff(theirs, ours) -> float:
    theirs, ours = np.asarray(theirs, dtype=float), np.asarray(ours, dtype=float)
    assert theirs.shape == ours.shape, (theirs.shape, ours.shape)
    return float(np.max(np.abs(theirs - ours)))


def _check_trajectory(case: _Case, theirs, scheme: str, first: int = 0) -> float:
    """theirs (theta1 at 0, 0.01, ... 10 s, from index `first`) is cosim's run of the same
    scheme within TOL, and far from the other scheme and from the step scenario (the
    reader ran the package's scenario, in the order claimed)."""
    ours = case.theta1(scheme)[first:]
    other = case.theta1("jacobi" if scheme == "gauss-seidel" else "gauss-seidel")[first:]
    d = _max_diff(theirs, ours)
    assert d <= TOL, f"max |dtheta1| = {d:.3g} rad against cosim's {scheme} run"
    assert _max_diff(theirs, other) > 1e-4  # the ordering matters: 7.4e-4 rad
    assert _max_diff(theirs, case.theta1(scheme, "step")[first:]) > 0.5  # 0.99 rad
    print(f"{case.ssp.parent.name}: max |dtheta1| = {d:.3g} rad against cosim {scheme}")
    return d


# ---- the package itself


def test_both_parameter_sets_carry_one_name_and_the_scenario(cases):
    """One ParameterSet name over both components (ecos applies one name to all), with
    the cubic scenario's values, typed."""
    case = cases["python2"]
    import zipfile

    with zipfile.ZipFile(case.ssp) as z:
        root = ElementTree.fromstring(z.read("SystemStructure.ssd"))
    names = [e.get("name") for e in root.iter("{http://ssp-standard.org/SSP1/"
                                              "SystemStructureParameterValues}ParameterSet")]
    assert names == [PARAMETER_SET, PARAMETER_SET]
    values = package_parameters(case.ssp)
    assert values["controller"]["reference"] == 2 and values["controller"]["law"] == 2
    assert values["plant"]["start_at_equilibrium"] is True
    assert package_experiment(case.ssp) == (0.0, STEPS * H, H)


def test_run_ssp_sets_a_boolean_parameter_to_false(fmus, tmp_path):
    """cosim's own reader takes the bindings typed: `start_at_equilibrium = false` in the
    package is false in the plant (it was true when the text went through bool())."""
    from cosim.studies.ssp import run_ssp

    off = {"plant": {"start_at_equilibrium": False}}
    values = start_values("cubic", 2, None, off)
    ssp = export_ssp(fmus["plant"], fmus["controller"], tmp_path / "off.ssp", values, H, 0.5)
    assert package_parameters(ssp)["plant"]["start_at_equilibrium"] is False
    result, _ = run_ssp(ssp, echo=None)
    theirs = result.recorder.column("plant.theta1")
    direct = run_scenario(fmus["plant"], fmus["controller"], "cubic", 2, H, 0.5,
                          extra_start_values=off, echo=None).result.recorder.column("plant.theta1")
    default = run_scenario(fmus["plant"], fmus["controller"], "cubic", 2, H, 0.5,
                           echo=None).result.recorder.column("plant.theta1")
    assert theirs == direct and theirs != default


# ---- OMSimulator


def _read_oms_mat(path: Path, suffix: str = ".plant.theta1") -> tuple[np.ndarray, np.ndarray]:
    """(time, signal) of an OMSimulator result file (MAT v4, OpenModelica layout: names
    as a character matrix, dataInfo = (matrix, signed 1-based row), data_2 one row per
    signal), each communication point once (it writes most of them twice)."""
    from scipy.io import loadmat

    d = loadmat(str(path))
    rows = d["name"]  # numpy strips each row's trailing NULs: pad them back
    width = rows.dtype.itemsize // 4
    names = ["".join(c).rstrip("\x00 ") for c in zip(*(str(r).ljust(width, "\x00") for r in rows))]
    [i] = [k for k, n in enumerate(names) if n.endswith(suffix)]
    matrix, row = d["dataInfo"][0, i], d["dataInfo"][1, i]
    signal = np.sign(row) * d[f"data_{matrix}"][abs(row) - 1]
    time = d["data_2"][0]
    _, first = np.unique(time, return_index=True)
    first = np.sort(first)
    return time[first], signal[first]


def _oms_points(time: np.ndarray, theta1: np.ndarray) -> np.ndarray:
    """theta1 at the 1001 communication points k*H, by index: OMSimulator accumulates time
    (t += H), so after 1000 steps it is 1.7e-13 s short of 10 s and takes one step of that
    length more. Its times must be within 1e-9 s of k*H."""
    assert len(time) >= STEPS + 1, len(time)
    time, theta1 = time[:STEPS + 1], theta1[:STEPS + 1]
    assert np.max(np.abs(time - H * np.arange(STEPS + 1))) <= 1e-9
    return theta1


# OMSimulator (acb56d9d) takes every initial unknown of an FMI 3.0 FMU to depend on every
# input, so with an FMI 3.0 plant it sees an algebraic loop at initialization; its default
# loop solver (KINSOL) needs directional derivatives, which these FMUs do not offer. A
# fixed-point iteration converges at once (the plant's outputs do not depend on E):
# docs/hosts.md, "Independent hosts". The option is the process's; it changes nothing
# where there is no loop.
OMS_OPTION = "--algLoopSolver=fixedpoint"


@pytest.mark.parametrize("kind", KINDS)
def test_omsimulator_python_import_runs_the_package_as_our_gauss_seidel_master(
        cases, kind, tmp_path, monkeypatch):
    """`SSP("loop.ssp")`: the package's components, connections and parameters as written;
    its step size from the caller (it ignores the package's step annotations and would take
    1e-3 s). In this process, so the pythonfmu FMUs embed this process's own Python."""
    oms = _import("OMSimulator", "OMSimulator's Python API (.ci/run installs its wheel)")
    from OMSimulator.capi import Capi

    case = cases[kind]
    monkeypatch.chdir(tmp_path)
    result = tmp_path / "result.mat"
    with _ReleasePythonFMUs():
        Capi.setCommandLineOption(OMS_OPTION)
        model = oms.SSP(str(case.ssp))
        run = model.instantiate()
        try:  # a model left behind breaks the next import in this process
            run.setResultFile(str(result))
            run.setStopTime(STEPS * H)
            run.setFixedStepSize(H)
            run.initialize()
            run.simulate()
            run.terminate()
        finally:
            run.delete()
    _check_trajectory(case, _oms_points(*_read_oms_mat(result)), "gauss-seidel")


@pytest.mark.parametrize("kind", KINDS)
def test_omsimulator_cpp_importer_runs_the_package_at_its_own_step(cases, kind, tmp_path,
                                                                   monkeypatch):
    """libOMSimulator's `oms_importFile`, the call its command-line tool makes for an SSP:
    it needs the system's OpenModelica annotation (without it: "[NewSystem] internal
    error", "Unable to add System"), and takes the 0.01 s step from it (no step set here)."""
    oms = _import("OMSimulator", "OMSimulator's C library comes with its Python wheel")
    case = cases[kind]
    lib = ctypes.CDLL(str(Path(oms.__file__).parent / "libOMSimulator.so"))
    lib.oms_setCommandLineOption.argtypes = [ctypes.c_char_p]
    assert lib.oms_setCommandLineOption(OMS_OPTION.encode()) == 0
    lib.oms_importFile.argtypes = [ctypes.c_char_p, ctypes.POINTER(ctypes.c_char_p)]
    lib.oms_setResultFile.argtypes = [ctypes.c_char_p, ctypes.c_char_p, ctypes.c_int]
    lib.oms_setStopTime.argtypes = [ctypes.c_char_p, ctypes.c_double]
    calls = ("oms_instantiate", "oms_initialize", "oms_simulate", "oms_terminate", "oms_delete")
    for call in calls:
        getattr(lib, call).argtypes = [ctypes.c_char_p]
    monkeypatch.chdir(tmp_path)
    result = tmp_path / "result.mat"
    name = ctypes.c_char_p()
    with _ReleasePythonFMUs():
        assert lib.oms_importFile(str(case.ssp).encode(), ctypes.byref(name)) == 0
        model = name.value
        assert lib.oms_setResultFile(model, str(result).encode(), 1) == 0
        assert lib.oms_setStopTime(model, STEPS * H) == 0
        for call in calls:
            assert getattr(lib, call)(model) == 0, call
    _check_trajectory(case, _oms_points(*_read_oms_mat(result)), "gauss-seidel")


# ---- ecos


def _ecos_run(case: _Case, parameter_set: str | None) -> list[float]:
    ecospy = _import("ecospy", "pip install ecospy (it needs Debian's libtbb12)")
    theta1 = []
    with _ReleasePythonFMUs():
        sim = ecospy.EcosSimulation(H, ssp_path=str(case.ssp))
        try:
            assert sim.init(0, parameter_set)
            theta1.append(sim.get_real("plant::theta1"))
            for _ in range(STEPS):
                sim.step()
                theta1.append(sim.get_real("plant::theta1"))
            sim.terminate()
        finally:
            sim.free()
    return theta1


@pytest.mark.parametrize("kind", KINDS)
def test_ecos_runs_the_package_with_one_parameter_set_as_our_jacobi_master(cases, kind):
    """ecos applies the ParameterSet named at `init` to every component whose bindings
    carry that name: PARAMETER_SET is both components' name, so one call sets the whole
    scenario. ecos steps every FMU on the previous outputs (Jacobi)."""
    case = cases[kind]
    _check_trajectory(case, _ecos_run(case, PARAMETER_SET), "jacobi")


def test_ecos_without_a_parameter_set_runs_the_fmus_defaults(cases):
    """ecos's `init()` with no name applies no binding: the FMUs' own start values run,
    the step scenario (why the package's set must be named)."""
    case = cases["python2"]
    d = _max_diff(_ecos_run(case, None), case.theta1("jacobi", "step"))
    assert d <= TOL, d


# ---- libcosim


@pytest.mark.parametrize("kind", KINDS2)
def test_libcosim_runs_the_package_as_our_jacobi_master(cases, kind):
    """libcosim applies every component's bindings and reads the OSP step annotation;
    it steps all FMUs at once (Jacobi). FMI 3.0 FMUs are not run: libcosimpy 0.0.6's
    libcosim is FMI 1.0/2.0 only (from_ssp_file fails; adding one as a slave crashes)."""
    _import("libcosimpy", "pip install libcosimpy")
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver

    log_output_level(CosimLogLevel.ERROR)
    case = cases[kind]
    theta1 = []
    with _ReleasePythonFMUs():
        execution = CosimExecution.from_ssp_file(str(case.ssp))
        plant = execution.slave_index_from_instance_name("plant")
        observer = CosimObserver.create_last_value()
        execution.add_observer(observer)
        vr = case.vr("theta1")
        for _ in range(STEPS):
            execution.step()
            theta1.append(observer.last_real_values(plant, [vr])[0])
        del execution, observer
    _check_trajectory(case, theta1, "jacobi", first=1)


# ---- fmpy's simulate_ssp


def test_fmpy_simulate_ssp_ignores_the_bindings_and_runs_them_when_passed(cases):
    """fmpy 0.3.32's simulate_ssp reads neither the bindings nor the DefaultExperiment nor
    the step annotation: plain, it runs the FMUs' defaults (the step scenario). Given the
    package's values as its `parameter_set` (names "component.variable", typed values:
    it sets a Boolean to `value != 0.0`, so the text "false" would be true) and the
    experiment, it runs the cubic scenario, Jacobi-ordered, but from connector values of
    0 instead of the FMUs' initial outputs (the plant's first step gets E = 0, the
    controller's tau_a = 0): 0.019 rad from our Jacobi run at 0.1 s, below 1e-8 rad after
    5 s. Its rows are stamped with the time at the start of each step, and it steps once
    more past the stop time (its accumulated time is 1.7e-13 s short of it). FMI 2.0 only."""
    from fmpy.ssp.simulation import simulate_ssp
    from fmpy.ssp.ssd import Parameter, ParameterSet

    case = cases["python2"]
    _, stop, step = package_experiment(case.ssp)
    with _ReleasePythonFMUs():
        plain = simulate_ssp(str(case.ssp), stop_time=stop, step_size=step)
        values = package_parameters(case.ssp)
        pset = ParameterSet(parameters=[Parameter(name=f"{c}.{n}", value=v)
                                        for c, vs in values.items() for n, v in vs.items()])
        given = simulate_ssp(str(case.ssp), stop_time=stop, step_size=step, parameter_set=pset)
    for rows in (plain, given):
        assert len(rows) == STEPS + 1
        assert _max_diff(rows["time"][:STEPS], H * np.arange(STEPS)) <= 1e-9
    after = lambda rows: rows["plant.theta1"][:STEPS]  # noqa: E731 - after steps 1..1000
    cubic, step_run = case.theta1("jacobi")[1:], case.theta1("jacobi", "step")[1:]
    assert _max_diff(after(plain), cubic) > 0.9  # the wrong scenario, as on main
    assert np.max(np.abs(after(plain) - step_run)[STEPS // 2:]) <= 1e-8  # its zero start
    d = np.abs(after(given) - cubic)
    print(f"fmpy simulate_ssp: plain {_max_diff(after(plain), cubic):.3g} rad from the cubic; "
          f"with the package's values {d.max():.3g} rad at {H * (d.argmax() + 1):g} s, "
          f"{d[STEPS // 2:].max():.3g} rad after 5 s")
    assert 0.01 < d.max() < 0.03 and d.argmax() < 20  # the zero start, first 0.2 s
    assert d[STEPS // 2:].max() <= 1e-8  # and the same trajectory once it has died out
