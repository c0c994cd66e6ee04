"""Support code for tests/test_hosts.py: where the independent hosts are, how to call them,
how to read what they write, and fmpy's reference run of one FMU on the same input.

The hosts (fmusim, the FMU Compliance Checker, OMSimulator) are not part of this project;
they are found through the environment variable FMU_HOSTS (set by .ci/run).
"""

from __future__ import annotations

import os
import re
import subprocess
from dataclasses import dataclass
from pathlib import Path

import numpy as np

ENV = "FMU_HOSTS"
WHAT = "the independent hosts (fmusim, fmuCheck, OMSimulator) are not run"


def hosts_dir() -> tuple[Path | None, str]:
    """The hosts folder, or None and why the host tests skip."""
    value = os.environ.get(ENV)
    if not value:
        return None, f"{ENV} is not set: {WHAT}"
    path = Path(value)
    if not path.is_dir():
        return None, f"{ENV}={value} is not a folder: {WHAT}"
    return path.resolve(), ""


def host_process_env() -> dict[str, str]:
    """This process's environment plus what a C host needs for the pythonfmu FMUs
    (PYTHONHOME, PYTHONPATH, LD_PRELOAD of libpython: cosim doctor's settings)."""
    from cosim.doctor import host_environment

    env = dict(os.environ)
    env.update(host_environment())
    return env


@dataclass
class Ran:
    """One host process: its command, exit status and output."""

    args: list[str]
    returncode: int
    stdout: str
    stderr: str

    def describe(self) -> str:
        return (f"{' '.join(self.args)}\nexit status {self.returncode}\n"
                f"stdout: {self.stdout[-3000:]}\nstderr: {self.stderr[-3000:]}")


def run(args: list[str | Path], cwd: Path, timeout: float = 120) -> Ran:
    """Run a host with the pythonfmu environment, in cwd."""
    args = [str(a) for a in args]
    p = subprocess.run(args, cwd=cwd, env=host_process_env(), capture_output=True, text=True,
                       timeout=timeout)
    return Ran(args, p.returncode, p.stdout, p.stderr)


# --- CSV files --------------------------------------------------------------------------

def write_input_csv(path: Path, data: np.ndarray) -> Path:
    """A host input file: header time,name,...; every value as the shortest text that
    reads back as the same double (repr), so a host reading it with strtod gets the exact
    values (and, at a row's own time, its linear interpolation returns the row)."""
    names = data.dtype.names
    with Path(path).open("w") as f:
        f.write(",".join(names) + "\n")
        for row in data:
            f.write(",".join(repr(float(v)) for v in row) + "\n")
    return Path(path)


def read_csv(path: Path) -> np.ndarray:
    """A host's output CSV (quoted or plain header) as a structured float array."""
    lines = Path(path).read_text().splitlines()
    names = [n.strip().strip('"') for n in lines[0].split(",")]
    rows = [tuple(float(x) for x in line.split(",")) for line in lines[1:] if line.strip()]
    return np.array(rows, dtype=[(n, float) for n in names])


def significant_digits(path: Path) -> int:
    """The largest number of significant digits of any number in a CSV file (the header
    left out): what the host's number format gives at most."""
    most = 0
    for line in Path(path).read_text().splitlines()[1:]:
        for text in line.split(","):
            mantissa = re.split("[eE]", text.strip().lstrip("+-"))[0].replace(".", "")
            most = max(most, len(mantissa.lstrip("0").rstrip("0")) or 1)
    return most


# --- the Compliance Checker's report ----------------------------------------------------

_SUMMARY = re.compile(r"FMU check summary:.*?Checker reported:\s*(\d+) Warning\(s\)\s*"
                      r"(\d+) Error\(s\)", re.S)


def checker_counts(log: str) -> tuple[int, int] | None:
    """(warnings, errors) the checker reports about the FMU in its summary, or None when
    the log has no summary."""
    m = _SUMMARY.search(log)
    return (int(m.group(1)), int(m.group(2))) if m else None


# --- OMSimulator's result file ----------------------------------------------------------

def read_mat(path: Path) -> dict[str, np.ndarray]:
    """An OpenModelica-layout result file (MAT v4: Aclass, name, description, dataInfo,
    data_1, data_2) as {variable name: values}, full doubles. dataInfo's first row says
    which matrix holds a variable (1: parameters, one value; 2 or 0 with the time: the
    trajectories), its second the 1-based column, negative for a negated alias."""
    from scipy.io import loadmat

    d = loadmat(str(path), chars_as_strings=False)
    aclass = ["".join(row).strip() for row in d["Aclass"]]
    if aclass[0] != "Atrajectory":
        raise ValueError(f"{path}: Aclass {aclass} is not an OpenModelica result file")
    # binTrans: one name per column of the char matrix, one variable per row of the data;
    # binNormal: the transpose of each
    transposed = aclass[3] == "binTrans"
    name, info = (d["name"].T, d["dataInfo"].T) if transposed else (d["name"], d["dataInfo"])
    data = {k: (d[k] if transposed else d[k].T) for k in ("data_1", "data_2") if k in d}
    out = {}
    for j, row in enumerate(name):
        which, col = int(info[j, 0]), int(info[j, 1])
        matrix = data["data_1" if which == 1 else "data_2"]
        out["".join(row).rstrip()] = matrix[abs(col) - 1] * (1.0 if col > 0 else -1.0)
    return out


# --- fmpy's run of one FMU on a given input ---------------------------------------------

def fmpy_run(fmu: Path, inputs: np.ndarray, stop_time: float, step: float,
             differences: bool = False) -> np.ndarray:
    """Co-simulation of one FMU with fmpy's FMU2Slave/FMU3Slave, as fmusim drives it:
    the inputs set in initialization mode and before each fmi*DoStep from time t_k = k*step
    (inputs holds a row at every t_k, or two rows of a constant), all outputs read at t_0
    and after each step. Each step is `step` long, or with differences=True t_{k+1} - t_k
    as fmusim computes it (FMI2CSSimulation.c: nextCommunicationPoint - time, which is
    0.009999999999999998 from 0.02 to 0.03). Rows: time, then every output by name (value
    references looked up in the modelDescription)."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave
    from fmpy.fmi3 import FMU3Slave

    from cosim.master.fmi2 import release_embedded_python

    md = read_model_description(str(fmu))
    fmi3 = md.fmiVersion.startswith("3")
    vr = {v.name: v.valueReference for v in md.modelVariables}
    outputs = [v.name for v in md.modelVariables if v.causality == "output"]
    in_names = [n for n in inputs.dtype.names if n != "time"]
    in_vrs = [vr[n] for n in in_names]
    out_vrs = [vr[n] for n in outputs]
    n = round(stop_time / step)
    times = np.array([k * step for k in range(n + 1)])
    values = np.column_stack([np.interp(times, inputs["time"], inputs[c]) for c in in_names])
    unzipped = extract(str(fmu))
    cls = FMU3Slave if fmi3 else FMU2Slave
    token = md.instantiationToken if fmi3 else md.guid
    s = cls(guid=token, unzipDirectory=unzipped, modelIdentifier=md.coSimulation.modelIdentifier,
            instanceName="reference")
    get = s.getFloat64 if fmi3 else s.getReal
    put = s.setFloat64 if fmi3 else s.setReal
    s.instantiate()
    try:
        if fmi3:
            s.enterInitializationMode(startTime=0.0)
        else:
            s.setupExperiment(startTime=0.0)
            s.enterInitializationMode()
        put(in_vrs, list(values[0]))
        s.exitInitializationMode()
        rows = [(0.0, *get(out_vrs))]
        for k in range(n):
            put(in_vrs, list(values[k]))
            h = times[k + 1] - times[k] if differences else step
            s.doStep(currentCommunicationPoint=times[k], communicationStepSize=h)
            rows.append((times[k + 1], *get(out_vrs)))
        s.terminate()
    finally:
        (s.fmi3FreeInstance if fmi3 else s.fmi2FreeInstance)(s.component)
        release_embedded_python(s.dll)
        s.freeLibrary()
    return np.array(rows, dtype=[("time", float)] + [(o, float) for o in outputs])
