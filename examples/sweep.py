"""A small parameter sweep from Python with cosim.api: the 60 deg step for three values of
the controller's gain lambda, with the settling time, overshoot and largest error of each.

    python examples/sweep.py [FOLDER]    (the FMUs' folder; default: build/, made if missing)

(`cosim sweep` runs large studies on Dask: docs/sweeps.md.) Each line is what
`cosim run --scenario step --set controller.lambda=VALUE` prints in its table."""

import sys
from pathlib import Path

from cosim.api import simulate

BUILD = Path(sys.argv[1]) if len(sys.argv) > 1 else Path(__file__).resolve().parents[1] / "build"

for lam in (2.0, 5.0, 10.0):
    r = simulate("step", set={"controller.lambda": lam}, build_dir=BUILD)
    m = r.metrics
    settle = "never" if m.settling_time is None else f"{m.settling_time:.2f} s"
    print(f"lambda = {lam:g}: {r.status}, t_settle = {settle}, "
          f"overshoot = {m.overshoot_deg:.3g} deg, max|e| = {m.max_error_deg:.4g} deg, "
          f"peak|E| = {m.peak_voltage:.2f} V")
