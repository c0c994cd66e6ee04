"""What a sweep is made of: its runs (`RunSpec`: the mismatch study's draws, the gains
study's grid), the fields of its rows, the rows of runs that did not run, and the errors
that stop it.
"""

from __future__ import annotations

import random
from dataclasses import dataclass

from fmu_src.contract import PLANT_PARAMETER_NAMES
from fmu_src.model import FingerParameters

FIELDS = ("run", "status", "settling_time_s", "overshoot_deg", "max_error_deg",
          "peak_voltage_V", "message")
NOT_RUN = "not run"  # the status of a run an interrupted sweep did not finish
# Parameters the mismatch study perturbs (g and the radii define the geometry, kept)
MISMATCH = ("m1", "m2", "l1", "l2", "J", "B", "m_slider", "k_s1", "k_s2", "L", "Ra", "Kt",
            "Kb")


@dataclass(frozen=True)
class RunSpec:
    """One run of a sweep: an index and the controller start values that differ."""

    index: int
    controller: tuple[tuple[str, float], ...]


def mismatch_specs(runs: int, spread: float = 0.2, seed: int = 1) -> list[RunSpec]:
    """Controller model parameters scaled by factors uniform in [1 - spread, 1 + spread]."""
    rng = random.Random(seed)
    nominal = FingerParameters()
    assert set(MISMATCH) <= set(PLANT_PARAMETER_NAMES)
    return [RunSpec(i, tuple((n, getattr(nominal, n) * rng.uniform(1 - spread, 1 + spread))
                             for n in MISMATCH)) for i in range(runs)]


def gain_specs(lams: list[float], k1s: list[float]) -> list[RunSpec]:
    """A grid over lambda and k1."""
    return [RunSpec(i, (("lambda", lam), ("k1", k1)))
            for i, (lam, k1) in enumerate((a, b) for a in lams for b in k1s)]


class SweepError(RuntimeError):
    """The sweep cannot go on: the scheduler cannot be reached or was lost, no worker
    joined, or a worker lacks this project or has another version of it. `rows`, when the
    sweep had started: one per run in run order, those not done failed with the reason."""

    def __init__(self, message: str, rows: list[dict] | None = None) -> None:
        super().__init__(message)
        self.rows = rows or []


class SweepInterrupted(SweepError):
    """Ctrl-C (SIGINT, see cosim.master.interrupt) during the sweep: nothing more starts,
    the runs not done are cancelled; `rows` holds every run, those not done with the
    status NOT_RUN (not failed: they say nothing of the parameters)."""


class SchedulerLost(SweepError):
    """The connection to the scheduler broke mid-sweep (`rows`: every run, those not done
    failed)."""


class UnfitWorker(SweepError):
    """Raised by a run on a worker that cannot run the sweep (it joined after the start
    with another version of this project, or without the sweep's FMUs): the sweep stops."""


def failed_row(spec: RunSpec, message: str) -> dict[str, object]:
    """The row of a run that failed or did not run, saying why."""
    return {"run": spec.index, **dict(spec.controller), "status": "error", "message": message}


def failed_rows(specs: list[RunSpec], message: str) -> list[dict[str, object]]:
    """failed_row of each spec."""
    return [failed_row(s, message) for s in specs]


def not_run_rows(specs: list[RunSpec], message: str) -> list[dict[str, object]]:
    """The rows of runs that a stopped sweep did not finish: status NOT_RUN, the reason."""
    return [{**failed_row(s, message), "status": NOT_RUN} for s in specs]
