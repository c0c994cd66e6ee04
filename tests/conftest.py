"""Shared fixtures: FMUs built once per test session into a temporary directory.

Also marks the long checks `slow` (deselect them with `pytest -m "not slow"`), here in
one place so that the test files stay as they are:
- every test that compiles C: each test module compiles the native FMUs it uses in a
  module fixture. So a test is slow when it is in test_native.py or
  test_native_controller.py, when it uses a fixture named in NATIVE_FIXTURES (in
  test_fmi_states.py every test does, for the pythonfmu cases too), or when a parameter
  names a native FMU ("native..." in the modules that load the native FMUs with
  request.getfixturevalue, only for those cases; a modelIdentifier with "Native" in
  test_fmi3.py, whose fixture compiles a native FMU when a test first asks for it);
- the tests named in SLOW below, with the reason, and the modules in SLOW_MODULES.
A name in SLOW that no longer matches a collected test is an error, so the list cannot
go stale silently.

Native builds are shared within a session: several test modules build the same native
FMU into the same directory (the `fmus` fixture's) in their module fixtures, and a second
build there from the same sources (same digest, same compiler and targets) would write the
same file again, since builds are reproducible. So `build_native` returns the FMU built
earlier in this session for the same arguments and digest when its file is still there.
A build into another directory (test_builds_are_reproducible) still compiles.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from cosim.build import native as fmubuild
from cosim.build.python_fmus import build_all

_BUILD_NATIVE = fmubuild.build_native
_NATIVE_BUILDS: dict[tuple, Path] = {}


def _build_native_once(out_dir: Path, cc: str | None = None, name: str = fmubuild.NATIVE_NAME,
                       win64: bool | None = None, spec: fmubuild.NativeSpec | None = None) -> Path:
    """fmubuild.build_native, but a build already made in this session into the same
    directory from the same sources with the same arguments is not made again."""
    digest = fmubuild.native_digest(spec or fmubuild.NATIVE_FMUS[name])
    key = (Path(out_dir).resolve(), cc, name, win64, spec, digest)
    built = _NATIVE_BUILDS.get(key)
    if built is None or not built.exists():
        built = _NATIVE_BUILDS[key] = _BUILD_NATIVE(out_dir, cc, name, win64, spec)
    return built


# before the test modules import it (they import the name from cosim.build.native)
fmubuild.build_native = _build_native_once

NATIVE_MODULES = {"test_native.py", "test_native_controller.py"}
# whole modules that are slow, with the reason
SLOW_MODULES = {
    "test_hosts.py": "independent FMI hosts (fmusim, fmuCheck, OMSimulator), each in a subprocess",
    "test_ssp_readers.py": "the SSP package in four other masters, with reference runs",
}
# fixtures that compile C (lag: the Model Exchange FMU written apart, tests/host)
NATIVE_FIXTURES = {"native", "native3", "me_plant", "native_controller", "natives", "native_fmus", "lag"}

# file::test function -> why it is slow
SLOW = {
    # C compiles, subprocess hosts
    "test_fmus.py::test_builds_are_reproducible": "builds every FMU twice, C compiles",
    "test_faults.py::test_c_host_loads_and_unloads_repeatedly_and_exits_cleanly":
        "compiles a C host, runs it in 5 processes, cosim doctor in a subprocess",
    "test_native.py::test_native_sources_compile_without_warnings": "C compiles",
    "test_fmi3_cosim.py::test_build_fmu_builds_every_fmu_of_both_versions":
        "build_fmu.py: every FMU, four of them compiled",
    "test_fmi3.py::test_the_master_runs_fmi3_and_mixed_pairs_as_the_fmi2_pair":
        "the native pairs of both versions among them, compiled",
    "test_fmi3.py::test_a_c_host_runs_the_fmi3_native_pair_as_the_fmi2_one":
        "compiles a C host and the native pairs",
    "test_fmi3.py::test_native_refuses_event_mode_and_a_wrong_token":
        "compiles the FMI 3.0 native plant",
    "test_fmi3.py::test_the_instantiation_token_follows_from_the_sources":
        "compiles the FMI 3.0 native plant twice",
    "test_fmi3.py::test_fmpy_compile_rebuilds_the_fmi3_binary_from_sources":
        "fmpy compile of the native sources",
    "test_typed_streaming.py::test_native_plant_records_its_boolean_parameter":
        "compiles the native plant into its own directory",
    "test_fmus.py::test_fmu_manipulation_toolbox_check_is_clean": "fmutool in a subprocess",
    "test_python_twin_hosts.py::test_refusals_in_a_row_keep_the_interpreter_whole":
        "hundreds of refused calls in one process",
    "test_fmus.py::test_cli_builds_missing_fmus": "a pythonfmu build",
    # many FMU instances in one process
    "test_faults.py::test_1000_lifecycles_keep_memory_flat": "1000 FMU lifecycles",
    "test_faults.py::test_outputs_read_in_initialization_with_bad_parameters_never_crash":
        "80 FMU lifecycles per case",
    "test_master.py::test_kept_slaves_give_the_runs_of_fresh_ones": "205 runs through a cache",
    "test_recording.py::test_recording_memory_stays_flat_however_many_rows":
        "200 000 rows under tracemalloc",
    # cosim run, several times, writing CSV, .npy and figures
    "test_typed_streaming.py::test_cosim_run_output_interval_records_every_nth_step": "3 cosim runs",
    "test_typed_streaming.py::test_cosim_run_announces_a_large_result_before_the_run": "2 cosim runs",
    "test_typed_streaming.py::test_cosim_run_record_chooses_the_columns": "4 cosim runs",
    "test_cli_user.py::test_python_api_in_a_few_lines": "2 runs and a PDF figure",
    # Dask clusters
    "test_sweep.py::test_tiny_sweep_rows_match_single_runs": "a local Dask cluster",
    "test_sweep.py::test_sweep_runs_on_a_scheduler_given_by_address": "a Dask scheduler and worker",
    # 1000-step DOP853 references
    "test_fmus.py::test_plant_fmu_matches_tight_reference_integration": "1000 DOP853 steps, rtol 1e-12",
    "test_fmus.py::test_cosim_matches_monolithic_zoh_reference": "1000 DOP853 steps",
    "test_model.py::test_integrator_within_1e8_rad_of_tight_dop853_over_10s": "1000 DOP853 steps",
    # cosim run with its monolithic references (1000 DOP853 steps and a Radau run each)
    "test_cli_user.py::test_set_reaches_the_fmus_and_the_reference": "cosim run with references",
    "test_cli_user.py::test_step_size_sets_the_controllers_ts": "cosim run with references",
    "test_cli_user.py::test_figures_explain_the_limit_in_any_format": "cosim run with references",
    "test_cli_user.py::test_reference_and_cosim_csvs_share_names_and_units":
        "cosim run with references",
    "test_cli_user.py::test_references_are_cached_by_all_they_depend_on": "3 DOP853 references",
}


def _function_id(item: pytest.Item) -> str:
    return f"{item.path.name}::{getattr(item, 'originalname', item.name)}"


def _is_native(item: pytest.Item) -> bool:
    """A test of a native FMU, or one whose fixtures compile one."""
    if item.path.name in NATIVE_MODULES:
        return True
    if NATIVE_FIXTURES & set(getattr(item, "fixturenames", ())):
        return True
    params = getattr(getattr(item, "callspec", None), "params", {})
    # a parameter naming a native FMU: "native..." (a kind), or a modelIdentifier
    # (FingerPlantNative3, ...), alone or in a tuple
    def native(v: object) -> bool:
        if isinstance(v, (tuple, list)):
            return any(native(x) for x in v)
        return isinstance(v, str) and (v.startswith("native") or "Native" in v)

    return any(native(v) for v in params.values())


@pytest.hookimpl(tryfirst=True)  # before -m and -k deselect
def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    seen = set()
    collected_files = {item.path.name for item in items}
    for item in items:
        fid = _function_id(item)
        if fid in SLOW:
            seen.add(fid)
            item.add_marker(pytest.mark.slow)
        elif item.path.name in SLOW_MODULES:
            item.add_marker(pytest.mark.slow)
        elif _is_native(item):
            item.add_marker(pytest.mark.slow)
    whole_files = not any("::" in arg for arg in config.args)  # no single tests named
    stale = [f for f in SLOW if f not in seen and f.split("::")[0] in collected_files]
    if whole_files and stale:
        raise pytest.UsageError(f"tests/conftest.py SLOW names tests that do not exist: {stale}")


@pytest.fixture(scope="session")
def fmus(tmp_path_factory):
    out = tmp_path_factory.mktemp("fmus")
    plant, controller = build_all(out)
    return {"plant": plant, "controller": controller, "dir": out}


@pytest.fixture(scope="session")
def native(fmus):
    """FingerPlantNative.fmu, built into the `fmus` directory (skipped without a C compiler)."""
    if shutil.which("cc") is None and shutil.which("gcc") is None:
        pytest.skip("no C compiler")
    return fmubuild.build_native(fmus["dir"])
