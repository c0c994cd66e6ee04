"""A table of the mistakes a user makes on the command line (and in cosim.api.simulate),
each run through `cosim.cli.main` in-process, some through a subprocess: each must exit
with 2, say in words the file, the variable, the value and the closest valid names, show
no traceback and no Python exception class, and leave no --out folder behind.

The expected words are written here by hand, apart from the code that says them.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from cosim import cli
from cosim.api import simulate
from cosim.master.errors import UserError, closest, did_you_mean

# what no message may show: a traceback or the class of a Python exception
INTERNALS = ("Traceback", "BadZipFile", "KeyError", "JSONDecodeError", "Exception", "Error:",
             "ValueError", "FileNotFoundError", "XMLSyntaxError", "OSError", "TypeError",
             "Errno", "ParseError", "ValidationError")


def _rewrite(src: Path, dst: Path, md=None, drop: str | None = None) -> Path:
    """A copy of the FMU src with its modelDescription.xml passed through md, and the
    entries under drop left out."""
    with zipfile.ZipFile(src) as zi, zipfile.ZipFile(dst, "w") as zo:
        for name in zi.namelist():
            if drop is not None and name.startswith(drop):
                continue
            data = zi.read(name)
            if name == "modelDescription.xml" and md is not None:
                data = md(data.decode()).encode()
            zo.writestr(name, data)
    return dst


@pytest.fixture(scope="module")
def files(fmus, tmp_path_factory) -> dict[str, Path]:
    """The wrong files of the table, beside the session's good FMUs."""
    d = tmp_path_factory.mktemp("mistakes")
    plant = Path(fmus["plant"])
    (d / "notzip.fmu").write_text("hello\n")
    with zipfile.ZipFile(d / "nomd.fmu", "w") as z:
        z.writestr("readme.txt", "no model description here")
    _rewrite(plant, d / "broken.fmu", md=lambda t: t[: len(t) // 2])
    _rewrite(plant, d / "schema.fmu",
             md=lambda t: t.replace('causality="output"', 'causality="outgoing"', 1))
    _rewrite(plant, d / "winonly.fmu", drop="binaries/linux64")
    _rewrite(plant, d / "nocs.fmu", md=lambda t: re.sub(r"<CoSimulation[^>]*/>", "", t))
    _rewrite(plant, d / "renamed.fmu", md=lambda t: t.replace('name="theta1"', 'name="theta_1"'))
    (d / "folder.fmu").mkdir()
    (d / "occupied").write_text("a file where a folder is wanted\n")
    (d / "bad.json").write_text("{plant: 1}\n")
    (d / "empty.json").write_text("")
    maps = {"miss": {"plant": {"theta1": "thetaa"}}, "role": {"plantt": {}},
            "key": {"plant": {"thetta1": "theta1"}}, "number": {"plant": {"theta1": 5}},
            "list": ["plant"]}
    for name, content in maps.items():
        (d / f"{name}.json").write_text(json.dumps(content))
    return {"dir": d, "plant": plant, "controller": Path(fmus["controller"]), "fmus": fmus["dir"]}


# (id, argv after `cosim`, words the message must hold). {plant}, {controller}: the good
# FMUs; {d}: the folder of wrong files; {fmus}: the good FMUs' folder; {out}: the --out
# folder, which must not exist afterwards. "run" cases get the good FMUs, --out, the step
# scenario and --no-reference first, so that a later option of the case wins.
RUN = ["run", "--plant", "{plant}", "--controller", "{controller}", "--out", "{out}",
       "--scenario", "step", "--no-reference"]
CASES = [
    # name maps
    ("json", [*RUN, "--name-map", "{d}/bad.json"],
     ["bad.json", "not valid JSON", "line 1, column 2", "double quotes", "{plant: 1}"]),
    ("json-empty", [*RUN, "--name-map", "{d}/empty.json"], ["empty.json", "empty"]),
    ("map-missing", [*RUN, "--name-map", "{d}/nomap.json"], ["nomap.json", "does not exist"]),
    ("map-list", [*RUN, "--name-map", "{d}/list.json"], ["list.json", "a list", "'plant'"]),
    ("map-role", [*RUN, "--name-map", "{d}/role.json"],
     ["role.json", "'plantt'", "did you mean 'plant'"]),
    ("map-key", [*RUN, "--name-map", "{d}/key.json"],
     ["key.json", "'thetta1'", "contract", "did you mean", "'theta1'"]),
    ("map-number", [*RUN, "--name-map", "{d}/number.json"], ["number.json", "theta1", "5"]),
    ("map-variable", [*RUN, "--name-map", "{d}/miss.json"],
     ["miss.json", "'thetaa'", "FingerPlant.fmu", "did you mean", "'theta1'"]),
    # --record
    ("record-name", [*RUN, "--record", "plant.thetaa"],
     ["plant.thetaa", "FingerPlant.fmu", "did you mean", "'plant.theta1'"]),
    ("record-controller", [*RUN, "--record", "plant.theta1,controller.lawe"],
     ["controller.lawe", "BacksteppingController.fmu", "did you mean", "'controller.law'"]),
    ("record-role", [*RUN, "--record", "plantt.theta1"],
     ["plantt.theta1", "plant.NAME", "did you mean 'plant.theta1'"]),
    ("record-empty", [*RUN, "--record", ","], ["--record", "','", "names no variable"]),
    ("record-twice", [*RUN, "--record", "plant.E,plant.E"], ["plant.E", "more than once"]),
    # FMU files
    ("fmu-missing", [*RUN, "--plant", "{fmus}/FingerPlnt.fmu"],
     ["plant FMU", "FingerPlnt.fmu", "does not exist", "did you mean", "FingerPlant.fmu"]),
    ("fmu-folder", [*RUN, "--controller", "{d}/folder.fmu"],
     ["controller FMU", "folder.fmu", "is a folder"]),
    ("fmu-not-zip", [*RUN, "--plant", "{d}/notzip.fmu"],
     ["plant FMU", "notzip.fmu", "not an FMU", "not a zip file"]),
    ("fmu-no-description", [*RUN, "--plant", "{d}/nomd.fmu"],
     ["plant FMU", "nomd.fmu", "not an FMU", "no modelDescription.xml"]),
    ("fmu-broken-xml", [*RUN, "--plant", "{d}/broken.fmu"],
     ["broken.fmu", "modelDescription.xml", "not well-formed XML at line"]),
    ("fmu-schema", [*RUN, "--plant", "{d}/schema.fmu"],
     ["schema.fmu", "modelDescription.xml", "FMI schema", "outgoing", "line 71"]),
    ("fmu-platform", [*RUN, "--plant", "{d}/winonly.fmu"],
     ["winonly.fmu", "no binary for this platform (linux64)", "win64"]),
    ("fmu-no-cosimulation", [*RUN, "--plant", "{d}/nocs.fmu"],
     ["nocs.fmu", "neither co-simulation nor Model Exchange"]),
    ("fmu-lacks-variable", [*RUN, "--plant", "{d}/renamed.fmu"],
     ["renamed.fmu", "no variable 'theta1'", "did you mean 'theta_1'", "name map"]),
    ("roles-plant-as-controller", [*RUN, "--controller", "{plant}"],
     ["controller FMU", "FingerPlant.fmu", "is a plant, not a controller"]),
    ("roles-swapped", [*RUN, "--plant", "{controller}", "--controller", "{plant}"],
     ["BacksteppingController.fmu", "FingerPlant.fmu", "wrong way round"]),
    # steps and times
    ("step-zero", [*RUN, "--step-size", "0"], ["--step-size", "0.0", "must be > 0"]),
    ("step-nan", [*RUN, "--step-size", "nan"], ["--step-size", "nan", "must be > 0"]),
    ("stop-negative", [*RUN, "--stop-time", "-1"], ["--stop-time", "-1.0", "must be > 0"]),
    ("step-not-dividing", [*RUN, "--step-size", "0.003"],
     ["stop time 10 s", "0.003 s", "whole number", "3333.33"]),
    ("output-interval", [*RUN, "--output-interval", "0"], ["--output-interval", "0", ">= 1"]),
    ("e-max", [*RUN, "--e-max", "-5"], ["--e-max", "-5.0", "must be > 0"]),
    # argparse's own words
    ("scenario", [*RUN, "--scenario", "stepp"], ["--scenario", "'stepp'", "'step'"]),
    ("law", [*RUN, "--law", "3"], ["--law", "3"]),
    ("step-text", [*RUN, "--step-size", "abc"], ["--step-size", "'abc'"]),
    # --out
    ("out-under-a-file", [*RUN, "--out", "{d}/occupied/results"],
     ["--out", "occupied/results", "cannot be made", "occupied is a file"]),
    ("out-is-a-file", [*RUN, "--out", "{d}/occupied"], ["--out", "occupied", "is a file"]),
    # --build-dir, where the default FMUs are built when missing
    ("build-dir-is-a-file", ["run", "--build-dir", "{d}/occupied", "--out", "{out}"],
     ["build folder", "occupied", "--build-dir", "is a file"]),
    ("build-dir-under-a-file", ["run", "--build-dir", "{d}/occupied/build", "--out", "{out}"],
     ["build folder", "occupied/build", "cannot be made", "Not a directory"]),
    # --set (its words: the variable, the value, the closest names)
    ("set-misspelt", [*RUN, "--set", "plant.mass1=1"],
     ["plant.mass1=1", "'mass1'", "did you mean", "m1"]),
    ("set-misspelt-both", [*RUN, "--set", "mass1=1"],
     ["mass1=1", "FingerPlant.fmu", "BacksteppingController.fmu", "did you mean 'm1'"]),
    ("set-not-a-number", [*RUN, "--set", "plant.m1=abc"], ["plant.m1", "'abc'", "not a number"]),
    ("set-zero", [*RUN, "--set", "plant.m1=0"], ["plant.m1", "0.0", "must be > 0"]),
    # SSP
    ("ssp-not-zip", ["run", "--ssp", "{d}/notzip.fmu", "--out", "{out}"],
     ["--ssp", "notzip.fmu", "not an SSP package", "not a zip file"]),
    ("ssp-an-fmu", ["run", "--ssp", "{plant}", "--out", "{out}"],
     ["--ssp", "FingerPlant.fmu", "not an SSP package", "SystemStructure.ssd",
      "give it as --plant"]),
    ("ssp-missing", ["run", "--ssp", "{d}/loop.ssp", "--out", "{out}"],
     ["--ssp", "loop.ssp", "does not exist"]),
    ("export-ssp-fmu", ["export-ssp", "--plant", "{d}/nomd.fmu", "--controller", "{controller}",
                        "--out", "{out}/loop.ssp"],
     ["plant FMU", "nomd.fmu", "no modelDescription.xml"]),
    ("export-ssp-out", ["export-ssp", "--plant", "{plant}", "--controller", "{controller}",
                        "--out", "{d}/occupied/loop.ssp"],
     ["--out", "occupied", "is a file, not a folder"]),
    ("ssp-out", ["run", "--ssp", "{d}/nomd.fmu", "--out", "{d}/occupied/results"],
     ["--ssp", "nomd.fmu", "SystemStructure.ssd"]),
    # other commands
    ("sweep-fmu", ["sweep", "--plant", "{plant}", "--controller", "{d}/notzip.fmu",
                   "--out", "{out}"], ["controller FMU", "notzip.fmu", "not a zip file"]),
    ("sweep-roles", ["sweep", "--plant", "{controller}", "--controller", "{plant}",
                     "--out", "{out}"], ["wrong way round"]),
    ("sweep-lambda", ["sweep", "--study", "gains", "--lambdas", "3.4,-1", "--plant", "{plant}",
                      "--controller", "{controller}", "--out", "{out}"],
     ["--lambdas", "controller.lambda = -1.0", "below its min 0.0", "BacksteppingController"]),
    ("sweep-k1", ["sweep", "--study", "gains", "--k1s", "0", "--plant", "{plant}",
                  "--controller", "{controller}", "--out", "{out}"],
     ["--k1s", "controller.k1 = 0.0"]),
    ("cross-check-fmu", ["cross-check", "--plant", "{d}/broken.fmu", "--controller",
                         "{controller}", "--out", "{out}"], ["broken.fmu", "not well-formed"]),
]


def _argv(template: list[str], files: dict[str, Path], out: Path) -> list[str]:
    where = {"plant": files["plant"], "controller": files["controller"], "d": files["dir"],
             "fmus": files["fmus"], "out": out}
    return [arg.format(**where) for arg in template]


def _main(argv: list[str]) -> int:
    """cosim.cli.main's exit status, argparse's SystemExit included."""
    try:
        return cli.main(argv)
    except SystemExit as exc:
        return exc.code


def check_words(err: str, words: list[str]) -> None:
    """The message says every expected word and nothing of Python's internals."""
    missing = [w for w in words if w not in err]
    assert not missing, f"missing {missing} in: {err}"
    shown = [w for w in INTERNALS if w in err]
    assert not shown, f"internals {shown} in: {err}"


def test_the_table_is_long_enough():
    assert len(CASES) >= 25 and len({c[0] for c in CASES}) == len(CASES)


@pytest.mark.parametrize(("template", "words"), [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_a_mistake_exits_2_with_words_and_writes_nothing(files, tmp_path, capsys, template,
                                                          words):
    out = tmp_path / "out"
    assert _main(_argv(template, files, out)) == 2
    captured = capsys.readouterr()
    check_words(captured.err, words)
    assert "Traceback" not in captured.out
    assert not out.exists()  # checked before anything was written
    assert not (files["dir"] / "occupied").is_dir()


@pytest.mark.slow  # three processes, each importing fmpy and numpy
@pytest.mark.parametrize("case", ["json", "fmu-not-zip", "record-name"])
def test_the_same_words_from_the_console_command(files, tmp_path, case):
    """As a user sees it: `python -m cosim.cli ...` exits 2 with one line of words on stderr."""
    template, words = next(c[1:] for c in CASES if c[0] == case)
    out = tmp_path / "out"
    done = subprocess.run([sys.executable, "-m", "cosim.cli", *_argv(template, files, out)],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 2
    check_words(done.stderr, words)
    lines = [ln for ln in done.stderr.splitlines() if ln.startswith("cosim: ")]
    assert len(lines) == 1, done.stderr
    assert not out.exists()


@pytest.mark.slow  # the native plant is compiled
def test_an_fmu_that_refuses_to_make_an_instance_is_named_with_its_words(native, files, tmp_path,
                                                                         capsys):
    """A modelDescription whose GUID is not the binary's: the native plant refuses
    fmi2Instantiate, and the message names the file and gives the FMU's own words."""
    wrong = _rewrite(native, tmp_path / "wrong_guid.fmu",
                     md=lambda t: re.sub(r'guid="[^"]*"', 'guid="{0-0-0-0}"', t, count=1))
    out = tmp_path / "out"
    argv = _argv([*RUN, "--plant", str(wrong)], files, out)
    assert _main(argv) == 2
    err = capsys.readouterr().err.splitlines()[-1]
    check_words(err, ["plant FMU", "wrong_guid.fmu", "refused to make an instance",
                      "the GUID does not match"])
    assert not out.exists()


@pytest.mark.parametrize(("kwargs", "words"), [
    ({"plant": "{d}/notzip.fmu"}, ["plant FMU", "notzip.fmu", "not a zip file"]),
    ({"controller": "{d}/winonly.fmu"}, ["controller FMU", "winonly.fmu", "linux64", "win64"]),
    ({"record": ["plant.thetaa"]}, ["plant.thetaa", "did you mean", "'plant.theta1'"]),
    ({"scenario": "stepp"}, ["'stepp'", "did you mean 'step'"]),
    ({"step_size": 0.003}, ["stop time 10 s", "0.003 s", "whole number"]),
    ({"name_map": {"plant": {"theta1": "thetaa"}}}, ["'thetaa'", "did you mean", "'theta1'"]),
    ({"name_map": {"plantt": {}}}, ["'plantt'", "did you mean 'plant'"]),
    ({"law": 3}, ["law = 3", "1 = ", "2 = "]),
    ({"step_size": 0.0}, ["step size = 0.0", "must be > 0"]),
    ({"record": []}, ["record names no column"]),
], ids=["not-zip", "platform", "record", "scenario", "step", "name-map", "name-map-role", "law",
        "step-zero", "record-empty"])
def test_simulate_refuses_in_the_same_words_before_writing(files, tmp_path, kwargs, words):
    out = tmp_path / "out"
    given = {k: (v.format(d=files["dir"]) if isinstance(v, str) and "{d}" in v else v)
             for k, v in kwargs.items()}
    given.setdefault("plant", files["plant"])
    given.setdefault("controller", files["controller"])
    with pytest.raises(UserError) as info:
        simulate(out_dir=out, **given)
    check_words(str(info.value), words)
    assert not out.exists()


def test_a_misspelt_variable_is_a_key_error_without_quotes(files):
    """Callers that look names up catch KeyError; its words are not KeyError's quoted repr."""
    with pytest.raises(KeyError) as info:
        simulate(plant=files["plant"], controller=files["controller"], record=["plant.thetaa"])
    assert str(info.value).startswith("record: column 'plant.thetaa'")


@pytest.mark.parametrize(("name", "candidates", "expected"), [
    ("thetaa", ["theta1", "omega1", "E"], ["theta1"]),
    ("Theta1", ["theta1", "theta2"], ["theta1", "theta2"]),  # case first
    ("mass1", ["m1", "m2", "L1"], []),  # too far for difflib's 0.6: no guess rather than a wild one
    ("plantt", ["plant", "controller"], ["plant"]),
])
def test_closest_names(name, candidates, expected):
    assert closest(name, candidates) == expected


def test_did_you_mean_lists_in_words():
    assert did_you_mean("thetaa", ["theta1"]) == " (did you mean 'theta1'?)"
    assert did_you_mean("xyz", ["theta1"]) == ""
    assert did_you_mean("theta", ["theta1", "theta2", "zeta"]) == \
        " (did you mean 'theta1', 'theta2' or 'zeta'?)"



def _doctor_raising(monkeypatch, error: BaseException) -> None:
    """`cosim doctor` made to raise `error` (its function in the parser replaced)."""
    from cosim import cli as package

    parser = package.build_parser

    def build():
        p = parser()
        doctor = next(a for a in p._subparsers._group_actions).choices["doctor"]
        doctor.set_defaults(func=lambda args: (_ for _ in ()).throw(error))
        return p

    monkeypatch.setattr(package, "build_parser", build)


def test_a_problem_no_check_foresaw_is_said_without_the_librarys_text(monkeypatch, capsys):
    """A ValueError raised outside this project (numpy's, from a reshape) is not printed: its
    text would not speak of what the user gave. One line says where it was raised and that it
    is cosim's fault; exit 2. A ValueError of this project's own code is its sentence."""
    import numpy as np

    from fmu_src import model

    try:
        np.zeros(3).reshape(2)
    except ValueError as exc:
        foreign = exc
    try:
        model.code_of(model.Law, "law", 7)
    except ValueError as exc:
        own = exc
    _doctor_raising(monkeypatch, foreign)
    assert cli.main(["doctor"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("cosim: the command stopped on a problem none of its checks foresaw")
    assert "reshape" not in err and "size 3" not in err and "ValueError" not in err, err
    _doctor_raising(monkeypatch, own)
    assert cli.main(["doctor"]) == 2
    assert capsys.readouterr().err == f"cosim: {own}\n"


def test_doctor_says_in_words_why_an_fmu_does_not_load(tmp_path, capsys):
    """`cosim doctor` over a folder holding a file that is not an FMU: that file's line says so
    in the FMU-file check's words (no exception class), and the exit status is 1."""
    (tmp_path / "Broken.fmu").write_text("not a zip")
    assert cli.main(["doctor", "--build-dir", str(tmp_path)]) == 1
    line = next(ln for ln in capsys.readouterr().out.splitlines() if "Broken.fmu" in ln)
    assert "not a zip file" in line and not any(word in line for word in INTERNALS), line


def test_in_words_says_each_kind_of_problem_without_its_class():
    """errors.in_words, for the messages a sweep's rows carry: a UserError's sentence, a
    system error's reason and file, a time-out, and anything else as a fault of cosim with
    the place it was raised; never the class's name."""
    from cosim.master.errors import in_words

    try:
        {}["x"]
    except KeyError as exc:
        other = exc
    said = {
        "user": in_words(UserError("plant.m1 = 0 must be > 0")),
        "os": in_words(FileNotFoundError(2, "No such file or directory", "a.fmu")),
        "timeout": in_words(TimeoutError("timed out after 30 s")),
        "other": in_words(other, "the run"),
    }
    assert said["user"] == "plant.m1 = 0 must be > 0"
    assert said["os"] == "a.fmu: No such file or directory"
    assert said["timeout"] == "no answer within the time allowed"
    assert said["other"].startswith("the run stopped on a problem none of its checks foresaw "
                                    "(raised at test_mistakes.py:")
    assert not any(word in text for text in said.values() for word in INTERNALS), said
