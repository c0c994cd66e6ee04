"""The closed loop plant + controller in OMSimulator, through its Python API, in a process
of its own (tests/test_hosts.py starts it: a crash in OMSimulator or an FMU then fails one
case instead of taking pytest down).

    python oms_loop.py PLANT.fmu CONTROLLER.fmu REFERENCE RESULT.mat

Connections as docs/model.md, "Coupling", gives them: plant theta1, omega1, tau_a to the
controller's inputs of the same names, the controller's E to the plant's E; the
controller's parameter `reference` set to REFERENCE (its code: 1 step, 2 cubic);
0..10 s at a fixed step of 0.01 s. Prints one JSON line {"status": "ok"} or
{"status": "failed", "error": ...}; exit status 0 only when the run went through.

Two settings of the host, both explained in docs/hosts.md ("Independent hosts"):
- `--algLoopSolver=fixedpoint`: this OMSimulator reads none of an FMI 3.0 FMU's
  InitialUnknown dependencies and takes every initial unknown to depend on every input,
  so with an FMI 3.0 plant it sees a loop plant.E -> plant outputs -> controller -> E at
  initialization. Its default loop solver (KINSOL) needs directional derivatives, which
  these FMUs do not offer; a fixed-point iteration converges at once (the plant's outputs
  do not depend on E) and gives the values of the loop-free ordering.
- the model is deleted whatever happened: else OMSimulator deletes it from an exit handler
  that runs after this Python has finalized, and calls fmi3Terminate of a pythonfmu3 FMU
  into the finalized interpreter (SIGSEGV).
"""

from __future__ import annotations

import json
import sys


def main(argv: list[str]) -> int:
    plant, controller, reference, result = argv[0], argv[1], int(argv[2]), argv[3]
    from OMSimulator import SSP, CRef
    from OMSimulator.capi import Capi

    Capi.setCommandLineOption("--algLoopSolver=fixedpoint")
    im = None
    try:
        m = SSP()
        m.addResource(plant, new_name="resources/plant.fmu")
        m.addResource(controller, new_name="resources/controller.fmu")
        m.addComponent(CRef("default", "plant"), "resources/plant.fmu")
        m.addComponent(CRef("default", "controller"), "resources/controller.fmu")
        for name in ("theta1", "omega1", "tau_a"):
            m.addConnection(CRef("default", "plant", name), CRef("default", "controller", name))
        m.addConnection(CRef("default", "controller", "E"), CRef("default", "plant", "E"))
        m.setValue(CRef("default", "controller", "reference"), reference)
        im = m.instantiate()
        im.setResultFile(result)
        im.setStopTime(10.0)
        im.setFixedStepSize(0.01)
        im.initialize()
        im.simulate()
        im.terminate()
    except Exception as exc:  # noqa: BLE001 - reported to the test, which fails with it
        print(json.dumps({"status": "failed", "error": f"{type(exc).__name__}: {exc}"}))
        return 1
    finally:
        if im is not None:
            im.delete()
    print(json.dumps({"status": "ok"}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
