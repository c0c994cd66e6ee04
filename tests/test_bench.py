"""`cosim bench`'s words: costs per step, ratios to the floors and to the other masters
installed, no targets (those are in docs/performance.md)."""

from __future__ import annotations

import json
import re

import pytest

from cosim import cli
from cosim.studies.bench import against_floors, against_peers

MEDIANS = {"a": 100.0, "b": 60.0, "c": 25.0, "b0": 20.0, "e": 10.0, "e0": 8.0, "d": 2500.0}


def test_floors_and_peers_in_words():
    floors = against_floors(MEDIANS)
    assert floors[1].startswith("per step, against the floor")
    assert floors[2:] == [
        "  (a)   100.0 us =  4.00 x (c) 25.0 us, the same FMI calls into two trivial pythonfmu "
        "FMUs; the two Python models: 75.0 us",
        "  (b)    60.0 us =  3.00 x (b0) 20.0 us, the native plant with a trivial pythonfmu "
        "controller; the Python controller's law: 40.0 us",
        "  (e)    10.0 us =  1.25 x (e0) 8.0 us, the same FMI calls into two trivial native "
        "FMUs; the two C models: 2.0 us",
        "  (d)  2500.0 us = 25.00 x (a): the same loop in plain Python with solve_ivp per step, "
        "at equal accuracy"]
    peers = against_peers(MEDIANS, {"ecos (ecospy 0.7.2)": (5.0, ""),
                                    "libcosim (libcosimpy 0.0.6)": (None, "did not run the "
                                                                    "package (no FMU)")})
    assert peers[2:] == ["  ecos (ecospy 0.7.2)                          5.0 us per step; ours (e) "
                         "10.0 us "
                         "= 2.00 x it",
                         "  libcosim (libcosimpy 0.0.6): did not run the package (no FMU)"]
    assert against_peers(MEDIANS, {})[2] == "  none installed (pip install ecospy libcosimpy)"
    assert against_peers({k: v for k, v in MEDIANS.items() if k != "e"}, {}) == []


@pytest.mark.slow  # builds the trivial floor FMUs (pythonfmu and C), runs every case once
def test_bench_prints_costs_and_ratios_and_no_target(fmus, native, native_controller,
                                                     tmp_path, capsys):
    """5 steps, one round: every case's line, each ratio as the medians written to JSON
    give it, no target."""
    out = tmp_path / "bench.json"
    assert cli.main(["bench", "--repeats", "1", "--stop-time", "0.05", "--plant",
                     str(fmus["plant"]), "--controller", str(fmus["controller"]),
                     "--native", str(native), "--native-controller", str(native_controller),
                     "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "target" not in text and "FAIL" not in text
    assert "(us per step, 5 steps, 1 run each; ref: a tight-tolerance solution)" in text
    med = json.loads(out.read_text())["medians_us"]
    assert set(med) == {"a", "b", "c", "b0", "e", "e0", "d"}
    for case, floor in (("a", "c"), ("b", "b0"), ("e", "e0")):
        m = re.search(rf"^  \({case}\) +([\d.]+) us = +([\d.]+) x \({floor}\) ([\d.]+) us",
                      text, re.M)
        assert m, text
        assert float(m[1]) == pytest.approx(med[case], abs=0.05)  # printed to 0.1 us
        assert float(m[2]) == pytest.approx(med[case] / med[floor], abs=0.005)
    peers = json.loads(out.read_text())["peers_us"]
    for label, us in peers.items():  # those installed here (ecospy, libcosimpy)
        assert re.search(rf"^  {re.escape(label)} +[\d.]+ us per step; ours \(e\) "
                         rf"{med['e']:.1f} us = {med['e'] / us:.2f} x it$", text, re.M), text


def test_the_targets_live_in_the_performance_page_script():
    """docs/write_performance.py holds the bench's medians to the targets, met or not."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "docs" / "write_performance.py"
    spec = importlib.util.spec_from_file_location("write_performance", path)
    page = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(page)
    peers = {("native pair (FMI 2.0)", "ecos"): 0.4, ("native pair (FMI 2.0)", "OMSimulator"): 0.75,
             ("pythonfmu pair (FMI 2.0)", "OMSimulator"): 0.9}
    rows = page.target_rows({**MEDIANS, "peers": peers, "sweep": 500.0})
    assert rows[0].startswith("| (a)/(c): the pythonfmu pair against its FMI call floor | "
                              "`cosim bench` | <= 3 | 4.00 | no (1.33 of the bound): ")
    assert rows[2] == ("| (a): µs per step, the pythonfmu pair | `cosim bench` | <= 100 | 100.00 "
                       "| yes (1.00 of the bound) |")
    assert "| <= 30 | 60.00 | no (2.00 of the bound): " in rows[3]
    assert rows[5].endswith("| <= 1.5 | 1.25 | yes (0.83 of the bound) |")
    assert rows[6].endswith("| <= 2 | 8.00 | no (4.00 of the bound) |")  # no reason known
    assert rows[7].endswith("| `cosim bench --peers` | <= 0.8 | 0.40 | yes (0.50 of the bound) |")
    assert rows[8].endswith("| <= 0.6 | 0.75 | no (1.25 of the bound) |")
    assert rows[9].endswith("| <= 0.8 | not measured | - |")  # no FMI 3.0 answer given
    assert rows[11].endswith("| <= 0.9 | 0.90 | yes (1.00 of the bound) |")
    assert rows[12].endswith("| >= 400 | 500.00 | yes (1.25 of the bound) |")
    without_native = page.target_rows({k: MEDIANS[k] for k in ("a", "c", "d")})
    assert without_native[4].endswith("| <= 10 | not measured | - |")
    assert without_native[12].endswith("| >= 400 | not measured | - |")
