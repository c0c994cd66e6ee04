"""FMI cross-check artefacts for each FMU, laid out as the FMI cross-check rules ask:
fmus/2.0/cs/linux64/fingerfmu/<version>/<Model>/ (fmus/3.0/... for FMI 3.0 FMUs) with
<Model>.fmu, <Model>_in.csv, <Model>_ref.csv, <Model>_ref.opt and ReadMe.md.

Inputs: for the plant a held-voltage profile around the voltage that holds the finger at
rest; for the controller the sensor signals of the closed-loop 60° step (its default
reference), recorded by our master. References: the FMU simulated by fmpy with those
inputs at the 0.01 s communication step.
"""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import numpy as np

from cosim.master.connections import CONTROLLER, PLANT
from cosim.studies import wiring
from cosim.studies.scenarios import run_scenario
from cosim.studies.wiring import LOOP
from fmu_src import model

VERSION = "0.1.0"
START, STOP, STEP = 0.0, 10.0, 0.01
README = """# {model}

Exported by fingerfmu {version} ({tool}) from `build_fmu.py`; artefacts written by
`cosim/build/crosscheck.py`.

- {what}
- `{model}_in.csv`: {inputs}
- `{model}_ref.csv`: the outputs, simulated by fmpy {fmpy} with these inputs at a fixed
  communication step of {step} s from {start} s to {stop} s (see `{model}_ref.opt`).
- The FMU embeds Python: a non-Python host needs the interpreter environment described
  in the project's docs/hosts.md.
"""


def _grid() -> np.ndarray:
    return np.array([START + k * STEP for k in range(round((STOP - START) / STEP) + 1)])


def plant_inputs() -> np.ndarray:
    """A slowly varying held voltage around the equilibrium voltage at theta1 = 0."""
    m = model.ReducedModel(model.FingerParameters())
    E0 = m.voltage_for_torque(m.equilibrium_torque(0.0), 0.0)
    t = _grid()
    E = E0 + 0.6 * np.sin(2 * math.pi * 0.3 * t) + 0.3 * np.sin(2 * math.pi * 1.1 * t)
    return np.array(list(zip(t, E)), dtype=[("time", float), ("E", float)])


def controller_inputs(plant: Path, controller: Path) -> np.ndarray:
    """The sensor signals of the closed-loop step, as the controller saw them (the inputs
    the loop does not feed, the external reference, are zero: unused with reference = 1)."""
    rec = run_scenario(plant, controller, "step", 2, echo=None).result.recorder
    fed = {dst: f"{role}.{name}" for (role, name), (to, dst) in LOOP if to == CONTROLLER}
    time = rec.column("time")
    zero = [0.0] * len(time)
    names = ("time", *wiring.names(CONTROLLER, "input"))
    cols = [time, *(rec.column(fed[n]) if n in fed else zero for n in names[1:])]
    return np.array(list(zip(*cols)), dtype=[(n, float) for n in names])


def simulate(fmu: Path, inputs: np.ndarray, outputs: list[str]) -> np.ndarray:
    """fmpy's co-simulation of one FMU with the given input signals."""
    from fmpy import simulate_fmu

    return simulate_fmu(str(fmu), start_time=START, stop_time=STOP, step_size=STEP,
                        output_interval=STEP, input=inputs, output=outputs)


def _write_csv(path: Path, data: np.ndarray) -> None:
    names = data.dtype.names
    with path.open("w") as f:
        f.write(",".join(f'"{n}"' if n != "time" else n for n in names) + "\n")
        for row in data:
            f.write(",".join(repr(float(v)) for v in row) + "\n")


def generate(plant: Path, controller: Path, root: Path) -> list[Path]:
    """Write the artefacts for both FMUs under root; returns the model directories."""
    import fmpy
    from fmpy import read_model_description

    # fmus/<FMI version>/cs/...: 2.0, or 3.0 for FMI 3.0 FMUs (the cross-check layout's
    # platform names, linux64, for both)
    fmi = read_model_description(str(plant)).fmiVersion
    base = Path(root) / "fmus" / fmi / "cs" / "linux64" / "fingerfmu" / VERSION
    cases = [
        (plant, plant_inputs(), list(wiring.names(PLANT, "output")),
         "The finger plant (input E, held over each step).",
         "a held voltage E [V] around the voltage that holds the finger at rest"),
        (controller, controller_inputs(plant, controller), list(wiring.names(CONTROLLER, "output")),
         "The backstepping controller with its defaults (law 2, 60 deg step reference).",
         "the sensor signals theta1, omega1, tau_a of the closed-loop 60 deg step"),
    ]
    dirs = []
    for fmu, inputs, outputs, what, described in cases:
        name = Path(fmu).stem
        d = base / name
        d.mkdir(parents=True, exist_ok=True)
        shutil.copy2(fmu, d / f"{name}.fmu")
        _write_csv(d / f"{name}_in.csv", inputs)
        _write_csv(d / f"{name}_ref.csv", simulate(d / f"{name}.fmu", inputs, outputs))
        (d / f"{name}_ref.opt").write_text(
            f"StartTime,{START}\nStopTime,{STOP}\nStepSize,{STEP}\nRelTol,1e-06\n")
        tool = read_model_description(str(fmu)).generationTool.split("(")[-1].rstrip(")")
        (d / "ReadMe.md").write_text(README.format(
            model=name, version=VERSION, tool=tool, what=what, inputs=described, fmpy=fmpy.__version__,
            step=STEP, start=START, stop=STOP))
        dirs.append(d)
    return dirs
