"""The closed loop of the FMI 3.0 pair in a plain fmpy script (FMU3Slave): the plant and
controller coupled at every 0.01 s communication point, 10 s of the FMUs' default
scenario (the 60 deg step, law 2). Uses only fmpy, nothing of this project.

    python examples/fmpy_loop_fmi3.py [PLANT3.fmu CONTROLLER3.fmu]   (default: build/, python build_fmu.py)

Prints theta1 every second; `cosim run --fmi 3 --scenario step` gives the same numbers."""

import sys
from pathlib import Path

from fmpy import extract, read_model_description
from fmpy.fmi3 import FMU3Slave

BUILD = Path(__file__).resolve().parents[1] / "build"
if len(sys.argv) not in (1, 3):
    sys.exit(f"usage: python {sys.argv[0]} [PLANT.fmu CONTROLLER.fmu]")
PLANT, CONTROLLER = sys.argv[1:3] or [BUILD / "FingerPlant3.fmu", BUILD / "BacksteppingController3.fmu"]
STEP, STOP = 0.01, 10.0  # s
SENSORS = ["theta1", "omega1", "tau_a"]  # plant outputs, controller inputs of the same names


def start(path: Path | str, name: str) -> tuple[FMU3Slave, dict[str, int]]:
    """An FMU instance in initialized state, and its value references by name."""
    md = read_model_description(str(path))
    fmu = FMU3Slave(guid=md.instantiationToken, unzipDirectory=extract(str(path)),
                    instanceName=name, modelIdentifier=md.coSimulation.modelIdentifier)
    fmu.instantiate()
    fmu.enterInitializationMode(startTime=0.0)
    fmu.exitInitializationMode()
    return fmu, {v.name: v.valueReference for v in md.modelVariables}


plant, p = start(PLANT, "plant")
controller, c = start(CONTROLLER, "controller")
steps = round(STOP / STEP)
for k in range(steps + 1):
    t = k * STEP
    # the controller has direct feedthrough: it reads the plant's outputs at t, then gives E
    controller.setFloat64([c[n] for n in SENSORS], plant.getFloat64([p[n] for n in SENSORS]))
    plant.setFloat64([p["E"]], controller.getFloat64([c["E"]]))
    if k % 100 == 0:
        print(f"t = {t:g} s: theta1 = {plant.getFloat64([p['theta1']])[0]!r} rad")
    if k < steps:
        controller.doStep(currentCommunicationPoint=t, communicationStepSize=STEP)
        plant.doStep(currentCommunicationPoint=t, communicationStepSize=STEP)
for fmu in (plant, controller):
    fmu.terminate()
    fmu.fmi3FreeInstance(fmu.component)
    # a pythonfmu3 FMU: free its embedded Python now, not at exit (docs/hosts.md)
    getattr(fmu.dll, "finalizePythonInterpreter", lambda: None)()
    fmu.freeLibrary()
