"""`cosim bench --peers`: the same loop in OMSimulator, ecos and libcosim. Each peer's
theta1 at the stop time against our master's run of the same ordering (the peers are
masters nobody in this project wrote), and the words of a peer that is missing, cannot
load a pair or dies. No timing is asserted."""

from __future__ import annotations

import re
import sys
from pathlib import Path

import pytest

from cosim import cli
from cosim.studies import bench_peers
from cosim.studies.bench_peers import (
    PEERS,
    THETA1_TOLERANCE,
    PairRuns,
    PeerRun,
    compare,
    peers_table,
    run_child,
)

ECOS = next(p for p in PEERS if p.label == "ecos")
LIBCOSIM = next(p for p in PEERS if p.label == "libcosim")


def test_a_peer_not_installed_says_so_in_its_row(monkeypatch):
    """A master whose package is missing is not run: its row says what to install."""
    monkeypatch.setattr(bench_peers.importlib.util, "find_spec", lambda name: None)
    assert bench_peers.time_peer(ECOS, Path("loop.ssp"), 3, 1000) == PeerRun(
        None, note="not installed (pip install ecospy)")
    pair = PairRuns("native pair (FMI 2.0)", "2.0", 10.0, {"gauss-seidel": 1.0, "jacobi": 1.1},
                    {bench_peers.peer_label(p): (p, bench_peers._peer_run(p, "2.0", None))
                     for p in PEERS})
    lines = peers_table([pair], 3, 1000)
    assert re.search(r"^ +ecos \(ecospy [^)]+\) +not installed \(pip install ecospy\)$",
                     "\n".join(lines), re.M), lines
    assert all(line.endswith("(pip install " + p.dist + ")")
               for line, p in zip(lines[3:], PEERS))


def test_a_peer_that_cannot_load_a_pair_says_why_and_what_it_runs():
    """The child's words, and for a combination known not to run, why."""
    answer = [{"error": "cannot load: Unable to create execution from path."}]
    run = bench_peers._peer_run(LIBCOSIM, "3.0", answer)
    assert run == PeerRun(None, note="cannot load: Unable to create execution from path. "
                                     "(libcosimpy 0.0.6's libcosim runs FMI 1.0 and 2.0 only)")
    assert bench_peers._peer_run(LIBCOSIM, "2.0", answer).note == answer[0]["error"]
    pair = PairRuns("native pair (FMI 3.0)", "3.0", 10.0, {}, {"libcosim": (LIBCOSIM, run)})
    assert peers_table([pair], 3, 1000)[-1].endswith(run.note)
    missing = PairRuns("native pair (FMI 3.0)", "3.0", None, {}, {}, "no native FMUs: no C "
                       "compiler (cc or gcc) to build them")
    assert peers_table([missing], 3, 1000)[-1].endswith(missing.note)


def test_a_child_that_fails_or_dies_gives_words(tmp_path, monkeypatch):
    """A real child process: an unknown master raises in it (its words come back as
    JSON); a child killed by a signal is said with the signal."""
    answer = run_child("no such master", tmp_path / "loop.ssp", 10)
    assert answer == {"error": "did not run: KeyError: 'no such master'"}
    dying = tmp_path / "dying"
    dying.write_text("#!/bin/sh\necho 'last words' >&2\nkill -SEGV $$\n")
    dying.chmod(0o755)
    monkeypatch.setattr(sys, "executable", str(dying))
    assert run_child("ecos", tmp_path / "loop.ssp", 10) == {
        "error": "did not run: it ended with signal 11 (last words)"}


def test_peers_take_no_set_values(fmus, capsys):
    """--peers runs the exported package as it is: a --set is refused, not ignored."""
    code = cli.main(["bench", "--peers", "--plant", str(fmus["plant"]), "--controller",
                     str(fmus["controller"]), "--set", "m1=0.06"])
    err = capsys.readouterr().err
    assert code == 2 and "--set is not taken by --peers" in err, err


@pytest.mark.slow  # every installed peer runs three pairs, each run in a child process
def test_every_peer_runs_our_loop(fmus, native, native_controller, native3,
                                  native_controller3, tmp_path):
    """1 s of the cubic (100 steps), one round. Each peer that runs a pair ends within
    THETA1_TOLERANCE of our run of its ordering; the two orderings are far further apart
    than that, so the check tells them apart. libcosim does not load the FMI 3.0 pair."""
    pairs = {"pythonfmu pair (FMI 2.0)": (fmus["plant"], fmus["controller"]),
             "native pair (FMI 2.0)": (native, native_controller),
             "native pair (FMI 3.0)": (native3, native_controller3)}
    runs = compare(pairs, tmp_path, repeats=1, stop_time=1.0)
    assert [r.label for r in runs] == list(pairs)
    ran = 0
    for pair in runs:
        ours = pair.ours_theta1
        # one step of delay apart at 1 s: measured 1.6e-4 rad, against a tolerance of 1e-9
        assert abs(ours["gauss-seidel"] - ours["jacobi"]) > 1e3 * THETA1_TOLERANCE, ours
        for name, (peer, run) in pair.peers.items():
            if run.note.startswith("not installed"):
                continue
            if peer is LIBCOSIM and pair.fmi == "3.0":
                assert run.us is None and run.note.startswith("cannot load: "), run
                continue
            assert run.us is not None and run.us > 0.0, (pair.label, name, run)
            assert abs(run.theta1 - ours[peer.scheme]) <= THETA1_TOLERANCE, (pair.label, name,
                                                                               run, ours)
            ran += 1
    if ran == 0:
        pytest.skip("no other master is installed (pip install ecospy libcosimpy, and "
                    "OMSimulator's wheel)")
    text = "\n".join(peers_table(runs, 1, 100))
    assert "FAIL" not in text
    assert text.count("cosim (ours, gauss-seidel)") == 3
