"""The SSP package that `cosim export-ssp` writes, run by fmpy's simulate_ssp with the
package's parameter bindings passed in: fmpy reads neither the bindings nor the
experiment of a package itself (docs/hosts.md, "The SSP package in other readers").

    cosim export-ssp                         # results/FingerLoop.ssp: the cubic, law 2
    python examples/ssp_fmpy.py [PACKAGE.ssp]

fmpy steps both FMUs on the values of the previous point (as `cosim run --scheme jacobi`)
and starts its connectors at 0, so its first 0.2 s differ from cosim's by up to 0.02 rad;
from 5 s on, theta1 is cosim's Jacobi run's within 1e-8 rad. Prints theta1 every second."""

import sys
from pathlib import Path

from fmpy.ssp.simulation import simulate_ssp
from fmpy.ssp.ssd import Parameter, ParameterSet

from cosim.studies.ssp import package_experiment, package_parameters

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = Path(sys.argv[1]) if len(sys.argv) > 1 else ROOT / "results" / "FingerLoop.ssp"

# the bindings, typed ({component: {name: value}}), as fmpy's "component.name" parameters
values = package_parameters(PACKAGE)
bindings = ParameterSet(parameters=[Parameter(name=f"{component}.{name}", value=value)
                                    for component, named in values.items()
                                    for name, value in named.items()])
_, stop, step = package_experiment(PACKAGE)
rows = simulate_ssp(str(PACKAGE), stop_time=stop, step_size=step, parameter_set=bindings)
# fmpy stamps each row with the time at the start of its step, the values after it
for k in range(round(1.0 / step) - 1, round(stop / step), round(1.0 / step)):
    print(f"t = {(k + 1) * step:g} s: theta1 = {float(rows['plant.theta1'][k])!r} rad")
