"""`cosim run --e-max` reaches both monolithic references, the continuous law-1 one too."""

from __future__ import annotations

import pytest

from cosim import cli


@pytest.mark.slow  # three runs with the references: about 3 s
def test_every_reference_runs_at_the_given_limit(fmus, tmp_path, capsys):
    """The 60 deg step asks for 12.09 V at most with law 2 and for 24 V or more with the
    continuous law 1 (their peaks at the default 24 V limit, README's table), so at
    --e-max 10 every run saturates: peak |E| is the limit itself, 10 V, in the table's two
    decimals (the continuous row said 24.00 when --e-max did not reach it)."""
    rc = cli.main(["run", "--scenario", "step", "--stop-time", "0.5", "--e-max", "10",
                   "--plant", str(fmus["plant"]), "--controller", str(fmus["controller"]),
                   "--out", str(tmp_path / "out"), "--build-dir", str(tmp_path / "cache")])
    out = capsys.readouterr().out
    assert rc == 0, out
    rows = [line for line in out.splitlines() if line.startswith("step: ")]
    assert [r.split(",")[0] for r in rows] == ["step: cosim gauss-seidel 0.01s", "step: monolithic ZOH 0.01s",
                                               "step: monolithic continuous"]
    peaks = [float(r.split()[-2]) for r in rows]
    assert peaks == [10.0, 10.0, 10.0], rows
