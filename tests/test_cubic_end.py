"""A run of the cubic past its 10 s is said before the run and marked in the table."""

from __future__ import annotations

import math

from cosim import cli
from cosim.studies.scenarios import CUBIC_END, PAST_CUBIC_MARK, past_cubic_end, run_scenario
from fmu_src import model


def test_the_cubic_ends_where_it_stops_rising():
    """theta1_d = a2 t^2 + a3 t^3 has its maximum at t = -2 a2 / (3 a3) = 9.968 s, 59.6 deg:
    the paper's 60 deg move over 0..10 s; past it the reference falls away (at 20 s it is
    -4.24 rad). Tolerance: the paper's coefficients have 3 significant digits, so 0.05 s
    and 0.5 deg."""
    s = model.ReferenceSettings()
    t_max = -2 * s.cubic_a2 / (3 * s.cubic_a3)
    assert math.isclose(t_max, CUBIC_END, abs_tol=0.05)
    peak = s.cubic_a2 * t_max**2 + s.cubic_a3 * t_max**3
    assert math.isclose(math.degrees(peak), 60.0, abs_tol=0.5)
    assert s.cubic_a2 * 20.0**2 + s.cubic_a3 * 20.0**3 < -4.0


def test_only_a_cubic_run_past_10_s_is_warned():
    assert past_cubic_end("cubic", 10.0) is None and past_cubic_end("step", 20.0) is None
    words = past_cubic_end("cubic", 20.0)
    assert words is not None and "20 s" in words and "10 s" in words and PAST_CUBIC_MARK in words


def test_run_scenario_says_it_before_the_run(fmus):
    said: list[str] = []
    run = run_scenario(fmus["plant"], fmus["controller"], "cubic", 2, stop_time=10.5, echo=said.append)
    assert run.result.status == "ok"
    warned = [w for w in said if "past the cubic trajectory's end at 10 s" in w]
    assert warned == [past_cubic_end("cubic", 10.5)]
    quiet: list[str] = []
    run_scenario(fmus["plant"], fmus["controller"], "cubic", 2, stop_time=1.0, echo=quiet.append)
    assert not any("cubic trajectory's end" in w for w in quiet)


def test_cosim_run_marks_the_rows_past_the_end(fmus, tmp_path, capsys):
    rc = cli.main(["run", "--scenario", "cubic", "--stop-time", "10.5", "--no-reference",
                   "--plant", str(fmus["plant"]), "--controller", str(fmus["controller"]),
                   "--out", str(tmp_path)])
    out = capsys.readouterr().out
    assert rc == 0
    warning = out.index("past the cubic trajectory's end")
    row = [line for line in out.splitlines() if line.startswith("cubic: cosim")]
    name = f"cubic: cosim gauss-seidel 0.01s, law 2 {PAST_CUBIC_MARK} "
    assert len(row) == 1 and row[0].startswith(name), row
    assert warning < out.index(row[0])
