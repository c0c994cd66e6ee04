"""`cosim sweep`: many closed-loop runs with varied parameters, spread over processes
with Dask (a local cluster by default, or a scheduler given by address).

Studies: `mismatch` draws the controller's copy of the plant parameters off by up to
±spread from the plant's (seeded, so a sweep can be repeated); `gains` is a grid over
lambda and k1. Every run becomes one row (its parameters, settling time, overshoot, max
error, peak voltage, status, message); a run that fails is a row too, never a lost sweep.
"""

from __future__ import annotations

import atexit
import csv
import math
import random
import threading
import time
from dataclasses import dataclass
from pathlib import Path

from fmu_src.interface import PLANT_PARAMETER_NAMES
from fmu_src.model import FingerParameters

from .master import SlaveCache
from .scenarios import run_scenario

FIELDS = ("run", "status", "settling_time_s", "overshoot_deg", "max_error_deg",
          "peak_voltage_V", "message")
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


# Per worker thread (a Dask worker may run several): the FMUs stay loaded from one run to
# the next (fmi2Reset, then the run's start values) instead of being unzipped and
# instantiated again; freed at exit.
_LOCAL = threading.local()


def _cache() -> SlaveCache:
    cache = getattr(_LOCAL, "cache", None)
    if cache is None:
        cache = _LOCAL.cache = SlaveCache()
        atexit.register(cache.close)
    return cache


def run_one(spec: RunSpec, plant: str, controller: str, scenario: str, law: int,
            stop_time: float) -> dict[str, object]:
    """One closed-loop run as a row; any failure is caught into the row."""
    row: dict[str, object] = {"run": spec.index, **dict(spec.controller)}
    try:
        run = run_scenario(plant, controller, scenario, law, stop_time=stop_time,
                           extra_start_values={"controller": dict(spec.controller)}, echo=None,
                           cache=_cache())
        m = run.metrics
        row.update(status=run.result.status,
                   message=" | ".join(run.result.message.splitlines()))
        if m is not None:
            row.update(settling_time_s=m.settling_time, overshoot_deg=m.overshoot_deg,
                       max_error_deg=m.max_error_deg, peak_voltage_V=m.peak_voltage)
    except Exception as exc:  # noqa: BLE001 - a sweep keeps every run, failed ones too
        row.update(status="error", message=f"{type(exc).__name__}: {exc}")
    return row


def run_sweep(specs: list[RunSpec], plant: Path, controller: Path, scenario: str = "cubic",
              law: int = 2, stop_time: float = 10.0, workers: int = 2,
              scheduler: str | None = None, progress: bool = True) -> tuple[list[dict], float]:
    """All runs on Dask; returns the rows (in run order) and the runs per second."""
    from dask.distributed import Client, LocalCluster, as_completed

    cluster = None
    if scheduler is None:
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                               dashboard_address=None)
        client = Client(cluster)
    else:
        client = Client(scheduler)
    try:
        t0 = time.perf_counter()
        futures = [client.submit(run_one, s, str(plant), str(controller), scenario, law,
                                 stop_time, pure=False) for s in specs]
        rows = []
        iterator = as_completed(futures)
        if progress:
            from tqdm import tqdm

            iterator = tqdm(iterator, total=len(futures), desc="sweep", unit="run")
        for fut in iterator:
            rows.append(fut.result())
        rate = len(rows) / (time.perf_counter() - t0)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    rows.sort(key=lambda r: r["run"])
    return rows, rate


def write_rows(rows: list[dict], path: Path) -> None:
    """CSV with the sweep's varied parameters first, then the figures."""
    params = sorted({k for r in rows for k in r} - set(FIELDS))
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=["run", *params, *FIELDS[1:]])
        w.writeheader()
        for r in rows:
            w.writerow({k: r.get(k, "") for k in w.fieldnames})


def plot_rows(rows: list[dict], path: Path, title: str) -> Path:
    """Max error and settling time per run, failed runs marked."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    ok = [r for r in rows if r.get("status") == "ok"]
    bad = [r for r in rows if r.get("status") != "ok"]
    axes[0].semilogy([r["run"] for r in ok], [r["max_error_deg"] for r in ok], "o")
    axes[0].set_ylabel("max |e| [deg]")
    axes[1].plot([r["run"] for r in ok],
                 [r["settling_time_s"] if r.get("settling_time_s") is not None else math.nan
                  for r in ok], "o")
    axes[1].set_ylabel("settling 2 % [s]")
    for a in axes:
        for r in bad:
            a.axvline(r["run"], color="r", alpha=0.4)
        a.grid(True, alpha=0.3)
    axes[1].set_xlabel("run (red: failed)")
    axes[0].set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
