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
    assert f"wrote {out / 'loop.csv'}, {out / 'loop.npy'} (101 rows) and {out / 'loop.png'}" in said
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


def test_export_ssp_help_shows_its_defaults(capsys):
    with pytest.raises(SystemExit):
        cli.main(["export-ssp", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "package binds (default: cubic)" in text
    assert "the SSP package file to write" in text and "(default: results/FingerLoop.ssp)" in text
