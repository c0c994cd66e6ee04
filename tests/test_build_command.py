"""`cosim build` builds what `python build_fmu.py` builds, also from an installed (not
editable) wheel run outside the source tree: the FMUs carry the same GUIDs (a digest of
their sources and builder) as the ones this session built from the tree."""

from __future__ import annotations

import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest
from fmpy import read_model_description

from cosim import cli

ROOT = Path(__file__).parents[1]
PYTHON = ["FingerPlant", "BacksteppingController", "FingerPlant3", "BacksteppingController3"]
NATIVE = ["FingerPlantNative", "BacksteppingControllerNative", "FingerPlantNative3",
          "BacksteppingControllerNative3"]
# what a wheel is built from: the tree without build outputs (the top folders build/ and
# results/; cosim/build is a package), caches and version control
CACHES = shutil.ignore_patterns(".git", "*.egg-info", "__pycache__", ".pytest_cache",
                                ".ruff_cache", ".venv")


def _not_sources(folder: str, names: list[str]) -> set[str]:
    top = {"build", "results"} if Path(folder) == ROOT else set()
    return set(CACHES(folder, names)) | (top & set(names))


def _guids(folder: Path) -> dict[str, str]:
    return {p.stem: read_model_description(str(p)).guid for p in sorted(folder.glob("*.fmu"))}


def test_build_help_names_the_folder_and_the_choices(capsys):
    with pytest.raises(SystemExit):
        cli.main(["build", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    for words in ("the folder the FMUs are written to", "(default: build)", "--no-native",
                  "--fmi {2,3,all}", "(default: all)"):
        assert words in text, text


@pytest.mark.slow  # two pythonfmu builds
def test_cosim_build_makes_the_fmi2_python_fmus_of_the_tree(fmus, tmp_path, capsys):
    assert cli.main(["build", "--out", str(tmp_path / "b"), "--fmi", "2", "--no-native"]) == 0
    assert f"built {tmp_path / 'b' / 'FingerPlant.fmu'}" in capsys.readouterr().out
    built = _guids(tmp_path / "b")
    assert built == {name: read_model_description(str(fmus[role])).guid
                     for name, role in (("FingerPlant", "plant"), ("BacksteppingController", "controller"))}


def _run(args: list, cwd: Path, timeout: float = 600) -> str:
    r = subprocess.run([str(a) for a in args], cwd=cwd, capture_output=True, text=True,
                       timeout=timeout)
    assert r.returncode == 0, f"{' '.join(map(str, args))}:\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}"
    return r.stdout


def _installed_wheel(tmp: Path) -> Path:
    """A fresh venv in tmp holding the project's wheel (not editable); the dependencies
    come from this interpreter's site-packages by a path line (its .pth files, and with
    them an editable install of this project, are not read)."""
    tree = tmp / "tree"
    shutil.copytree(ROOT, tree, ignore=_not_sources)
    _run([sys.executable, "-m", "pip", "wheel", tree, "-w", tmp / "wheel", "--no-deps", "-q"], tmp)
    (wheel,) = (tmp / "wheel").glob("fingerfmu-*.whl")
    venv = tmp / "venv"
    _run([sys.executable, "-m", "venv", venv], tmp)
    site = Path(_run([venv / "bin" / "python", "-c", "import sysconfig; "
                      "print(sysconfig.get_paths()['purelib'])"], tmp).strip())
    (site / "dependencies.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    _run([venv / "bin" / "python", "-m", "pip", "install", "--no-deps", "--no-index", "-q", wheel], tmp)
    return venv


@pytest.mark.slow  # a wheel, a venv and all eight FMUs built: about 40 s
def test_cosim_build_from_an_installed_wheel_builds_all_eight(fmus, fmus3, natives, tmp_path):
    work = tmp_path / "elsewhere"
    work.mkdir()
    venv = _installed_wheel(tmp_path)
    where = _run([venv / "bin" / "python", "-c", "import cosim, fmu_src; "
                  "print(cosim.__file__); print(fmu_src.__file__)"], work)
    assert all(Path(line).is_relative_to(venv) for line in where.split()), where
    said = _run([venv / "bin" / "cosim", "build", "--out", work / "fmus"], work)
    assert said.count("built ") == 8, said
    built = _guids(work / "fmus")
    ours = {"FingerPlant": fmus["plant"], "BacksteppingController": fmus["controller"],
            **fmus3, **{name: natives[name] for name in NATIVE}}
    assert sorted(built) == sorted(PYTHON + NATIVE)
    assert built == {name: read_model_description(str(path)).guid for name, path in ours.items()}
