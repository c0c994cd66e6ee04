"""The plant FMU alone in fmpy's simulate_fmu, driven by an input signal: the motor
voltage E(t) that cosim's controller applied in a `cosim run` (its CSV), held over each
0.01 s step. The plant then moves as it did in the closed loop.

    cosim run --scenario step --no-reference          # writes results/step_law2.csv
    python examples/simulate_plant.py [RUN.csv [PLANT.fmu]]

Prints theta1 every second, beside the run's own: within 1e-12 rad (fmpy adds up its
time step by step, so it reads E a hair off the sample times)."""

import csv
import sys
from pathlib import Path

import numpy as np
from fmpy import simulate_fmu

ROOT = Path(__file__).resolve().parents[1]
RUN = Path(sys.argv[1]) if len(sys.argv) > 1 else ROOT / "results" / "step_law2.csv"
PLANT = Path(sys.argv[2]) if len(sys.argv) > 2 else ROOT / "build" / "FingerPlant.fmu"
STEP = 0.01  # s, the run's communication step

with open(RUN, newline="") as f:
    rows = list(csv.DictReader(f))
time = np.array([float(r["time [s]"]) for r in rows])
voltage = np.array([float(r["plant.E [V]"]) for r in rows])
theirs = [float(r["plant.theta1 [rad]"]) for r in rows]
# fmpy reads the input at the start of each step (linear between samples, exact on them)
signal = np.array(list(zip(time, voltage)), dtype=[("time", float), ("E", float)])
result = simulate_fmu(str(PLANT), start_time=0.0, stop_time=time[-1], step_size=STEP,
                      output_interval=STEP, input=signal, output=["theta1"])
for k in range(0, len(result), round(1.0 / STEP)):
    print(f"t = {result['time'][k]:g} s: theta1 = {float(result['theta1'][k])!r} rad "
          f"(cosim run: {theirs[k]!r} rad)")
