"""`cosim run --ssp` writes what `cosim run` writes (CSV with units, `.npy`, figure), and
`cosim export-ssp --help` shows its defaults."""

from __future__ import annotations

import csv

import numpy as np
import pytest

from cosim import cli
from cosim.studies.scenarios import run_scenario


@pytest.mark.slow  # export, run, figure: about 3 s
def test_run_ssp_writes_csv_npy_and_figure_like_run(fmus, tmp_path, capsys):
    """The package of the step over 1 s, run: its CSV has `cosim run`'s columns and units,
    its `.npy` the same rows bit for bit, theta1 equals a direct run's, and a PNG is there."""
    ssp = tmp_path / "loop.ssp"
    base = ["--plant", str(fmus["plant"]), "--controller", str(fmus["controller"])]
    assert cli.main(["export-ssp", *base, "--scenario", "step", "--stop-time", "1",
                     "--out", str(ssp)]) == 0
    out = tmp_path / "r"
    assert cli.main(["run", "--ssp", str(ssp), "--out", str(out)]) == 0
    said = capsys.readouterr().out
    assert (f"wrote {out / 'loop.csv'}, {out / 'loop.npy'} (101 rows), {out / 'loop.json'} and "
            f"{out / 'loop.png'}") in said
    direct = run_scenario(fmus["plant"], fmus["controller"], "step", 2, stop_time=1.0,
                          out_dir=tmp_path / "direct", echo=None)
    with open(out / "loop.csv") as f, open(direct.csv) as g:
        header, theirs = next(csv.reader(f)), next(csv.reader(g))
    assert header == theirs  # the same columns, 'plant.theta1 [rad]', ...
    rows = np.load(out / "loop.npy")
    text = np.loadtxt(out / "loop.csv", delimiter=",", skiprows=1)
    assert rows.shape == (101,) and np.array_equal(np.array(rows.tolist(), dtype=float), text)
    assert rows["plant.theta1"].tolist() == direct.result.recorder.column("plant.theta1")
    png = (out / "loop.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000


@pytest.mark.slow  # export, run, figure: about 3 s
def test_run_ssp_says_what_the_package_changes_as_run_does(fmus, tmp_path, capsys):
    """A package exported with a role-less m1 = 0.06 and a mismatched lambda: `run --ssp`
    prints the same parameter lines above its table as `cosim run` with those --set values,
    and its sidecar holds the same changes (read back from the JSON)."""
    import json

    sets = ["--set", "m1=0.06", "--set", "plant.m2=0.03"]
    base = ["--plant", str(fmus["plant"]), "--controller", str(fmus["controller"])]
    ssp = tmp_path / "loop.ssp"
    assert cli.main(["export-ssp", *base, *sets, "--scenario", "step", "--stop-time", "0.5",
                     "--out", str(ssp)]) == 0
    capsys.readouterr()
    assert cli.main(["run", "--ssp", str(ssp), "--out", str(tmp_path / "p")]) == 0
    package = [ln for ln in capsys.readouterr().out.splitlines()
               if ln.startswith(("parameters:", "model mismatch"))]
    assert cli.main(["run", *base, *sets, "--scenario", "step", "--stop-time", "0.5",
                     "--no-reference", "--out", str(tmp_path / "r")]) == 0
    run = [ln for ln in capsys.readouterr().out.splitlines()
           if ln.startswith(("parameters:", "model mismatch"))]
    assert package == run and any("model mismatch" in ln for ln in run), (package, run)
    theirs = json.loads((tmp_path / "p" / "loop.json").read_text())["parameters"]
    ours = json.loads((tmp_path / "r" / "step_law2.json").read_text())["parameters"]
    assert theirs["changed"]["plant"] == ours["changed"]["plant"]
    assert theirs["model_mismatch"] == ours["model_mismatch"]


def test_export_ssp_help_shows_its_defaults(capsys):
    with pytest.raises(SystemExit):
        cli.main(["export-ssp", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "package binds (default: cubic)" in text
    assert "the SSP package file to write" in text and "(default: results/FingerLoop.ssp)" in text
