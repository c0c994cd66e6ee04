"""The closed loop in OMSimulator (OpenModelica's FMI/SSP co-simulation engine, through its
Python API): the native plant and controller FMUs (FMI 2.0), connected as the loop is
(theta1, omega1, tau_a to the controller, E back), the 60 deg step at law 2 (the FMUs'
defaults), 10 s at a fixed step of 0.01 s.

    python build_fmu.py                      # the native FMUs, into build/
    python examples/omsimulator_loop.py [PLANT.fmu CONTROLLER.fmu]

OMSimulator orders the calls by the FMUs' declared dependencies, as cosim's Gauss-Seidel
master does: theta1 every second, as `cosim run --scenario step` gives it (docs/hosts.md:
within 1e-14 rad: OMSimulator adds up its time step by step). For an FMI 3.0 plant, call
Capi.setCommandLineOption("--algLoopSolver=fixedpoint") first (docs/hosts.md)."""

import sys
from pathlib import Path

from OMSimulator import SSP, CRef

BUILD = Path(__file__).resolve().parents[1] / "build"
if len(sys.argv) not in (1, 3):
    sys.exit(f"usage: python {sys.argv[0]} [PLANT.fmu CONTROLLER.fmu]")
PLANT, CONTROLLER = sys.argv[1:3] or [BUILD / "FingerPlantNative.fmu",
                                      BUILD / "BacksteppingControllerNative.fmu"]

model = SSP()
model.addResource(str(PLANT), new_name="resources/plant.fmu")
model.addResource(str(CONTROLLER), new_name="resources/controller.fmu")
model.addComponent(CRef("default", "plant"), "resources/plant.fmu")
model.addComponent(CRef("default", "controller"), "resources/controller.fmu")
for name in ("theta1", "omega1", "tau_a"):
    model.addConnection(CRef("default", "plant", name), CRef("default", "controller", name))
model.addConnection(CRef("default", "controller", "E"), CRef("default", "plant", "E"))
run = model.instantiate()
try:  # delete the model whatever happens, else OMSimulator does it at exit (docs/hosts.md)
    run.setResultFile("")  # no result file: the values are read below
    run.setStopTime(10.0)
    run.setFixedStepSize(0.01)
    run.initialize()
    for t in range(11):
        if t:  # a hair early: its time, added up, falls 1e-13 s short of t
            run.stepUntil(t - 1e-9)
        print(f"t = {t:g} s: theta1 = {run.getValue(CRef('default', 'plant', 'theta1'))!r} rad")
    run.terminate()
finally:
    run.delete()
