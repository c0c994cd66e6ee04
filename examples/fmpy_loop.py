"""The closed loop in a plain fmpy script: the plant and controller FMUs (FMI 2.0), coupled
at every 0.01 s communication point, 10 s of the FMUs' default scenario (the 60 deg step,
law 2). Uses only fmpy, nothing of this project.

    python examples/fmpy_loop.py [PLANT.fmu CONTROLLER.fmu]   (default: build/, as cosim run builds)

Prints theta1 every second; `cosim run --scenario step` gives the same numbers."""

import sys
from pathlib import Path

from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

BUILD = Path(__file__).resolve().parents[1] / "build"
if len(sys.argv) not in (1, 3):
    sys.exit(f"usage: python {sys.argv[0]} [PLANT.fmu CONTROLLER.fmu]")
PLANT, CONTROLLER = sys.argv[1:3] or [BUILD / "FingerPlant.fmu", BUILD / "BacksteppingController.fmu"]
STEP, STOP = 0.01, 10.0  # s
SENSORS = ["theta1", "omega1", "tau_a"]  # plant outputs, controller inputs of the same names


def start(path: Path | str, name: str) -> tuple[FMU2Slave, dict[str, int]]:
    """An FMU instance in initialized state, and its value references by name."""
    md = read_model_description(str(path))
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(path)), instanceName=name,
                    modelIdentifier=md.coSimulation.modelIdentifier)
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    return fmu, {v.name: v.valueReference for v in md.modelVariables}


plant, p = start(PLANT, "plant")
controller, c = start(CONTROLLER, "controller")
steps = round(STOP / STEP)
for k in range(steps + 1):
    t = k * STEP
    # the controller has direct feedthrough: it reads the plant's outputs at t, then gives E
    controller.setReal([c[n] for n in SENSORS], plant.getReal([p[n] for n in SENSORS]))
    plant.setReal([p["E"]], controller.getReal([c["E"]]))
    if k % 100 == 0:
        print(f"t = {t:g} s: theta1 = {plant.getReal([p['theta1']])[0]!r} rad")
    if k < steps:
        controller.doStep(currentCommunicationPoint=t, communicationStepSize=STEP)
        plant.doStep(currentCommunicationPoint=t, communicationStepSize=STEP)
for fmu in (plant, controller):
    fmu.terminate()
    fmu.fmi2FreeInstance(fmu.component)
    # a pythonfmu FMU: free its embedded Python now, not at exit (docs/hosts.md)
    getattr(fmu.dll, "finalizePythonInterpreter", lambda: None)()
    fmu.freeLibrary()
