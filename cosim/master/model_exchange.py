"""Model Exchange FMUs in the co-simulation loop: the master integrates them itself.

A Model Exchange FMU computes derivatives only; between two communication points the
master integrates it with CVode (BDF, fmpy's SUNDIALS binding: stiff-capable, which the
plant's electrical mode needs), its inputs held, as a co-simulation FMU would do inside
fmi2DoStep. FMI 2.0 and FMI 3.0 FMUs alike (fmpy's FMU2Model and FMU3Model: the same calls
under their version's names). The integrator is restarted at every communication point,
because a held input jumps there. Absolute tolerances are the relative tolerance times the
FMU's nominal state values. Events are not handled: an FMU that asks for one (state
events, time events, step events) is stopped with a message, so that no result silently
ignores it.

Where the FMU offers directional derivatives (providesDirectionalDerivative(s)), CVode's
Newton iteration takes its Jacobian from them, a column per state (fmi*GetDirectionalDerivative
of the state derivatives by one state), instead of difference quotients of the derivatives:
fewer right-hand-side calls, the same answer within the tolerance. fmpy's CVodeSolver has no
Jacobian argument; CVodeSetJacFn is bound with ctypes from the SUNDIALS library fmpy loads.
JACOBIAN_ENV = "0" in the environment (or jacobian=False) switches it off.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from ctypes import CFUNCTYPE, POINTER, c_double, c_int, c_void_p
from pathlib import Path
from typing import TYPE_CHECKING
from xml.etree import ElementTree

from fmpy.fmi1 import FMICallException

if TYPE_CHECKING:
    from fmpy.fmi2 import FMU2Model
    from fmpy.fmi3 import FMU3Model
    from fmpy.model_description import ModelDescription

# Relative tolerance of the integration between communication points: the Model Exchange
# plant then stays within 1e-7 rad of the co-simulation plant over the 10 s cubic (tests)
RELATIVE_TOLERANCE = 1e-10
JACOBIAN_ENV = "COSIM_ME_JACOBIAN"  # "0": CVode differences the derivatives itself


def offers_directional_derivatives(fmu: FMU2Model | FMU3Model,
                                   model_description: ModelDescription) -> bool:
    """The Model Exchange interface's providesDirectionalDerivative (FMI 2.0) or
    providesDirectionalDerivatives (FMI 3.0: fmpy 0.3.32 does not read this one, so it is
    read from the unzipped modelDescription.xml), "true" or "1" (xs:boolean); False for an
    FMU without Model Exchange."""
    me = model_description.modelExchange
    if me is None:
        return False
    if not model_description.fmiVersion.startswith("3"):
        return bool(me.providesDirectionalDerivative)
    xml = Path(fmu.unzipDirectory) / "modelDescription.xml"
    element = ElementTree.parse(xml).getroot().find("ModelExchange")
    return element is not None and element.get("providesDirectionalDerivatives") in ("true", "1")


def _jacobian_binding():
    """(CVLsJacFn, CVodeSetJacFn, SUNDenseMatrix_Data) from fmpy's SUNDIALS libraries."""
    from fmpy.sundials.libraries import sundials_cvode, sundials_sunmatrixdense
    from fmpy.sundials.sundials_nvector import N_Vector

    jac_fn = CFUNCTYPE(c_int, c_double, N_Vector, N_Vector, c_void_p, c_void_p, N_Vector,
                       N_Vector, N_Vector)
    set_jac = sundials_cvode.CVodeSetJacFn
    set_jac.argtypes = [c_void_p, jac_fn]
    set_jac.restype = c_int
    data = sundials_sunmatrixdense.SUNDenseMatrix_Data
    data.argtypes = [c_void_p]
    data.restype = POINTER(c_double)
    return jac_fn, set_jac, data


class ModelExchangeStepper:
    """fmi2DoStep for a Model Exchange FMU: CVode over [t, t + h] with the inputs held."""

    def __init__(self, fmu: FMU2Model | FMU3Model, model_description: ModelDescription, name: str,
                 relative_tolerance: float | None = None, jacobian: bool | None = None) -> None:
        """fmu: fmpy's FMU2Model or FMU3Model, instantiated, of model_description.
        jacobian: CVode's Jacobian from the FMU's directional derivatives; None: where the
        FMU offers them, unless JACOBIAN_ENV is "0"."""
        self.fmu = fmu
        self.md = model_description
        self.name = name
        fmi3 = model_description.fmiVersion.startswith("3")
        self.prefix = "fmi3" if fmi3 else "fmi2"
        # the event iteration and the derivatives, under the version's names
        self._discrete = (fmu.updateDiscreteStates if fmi3 else fmu.newDiscreteStates,
                          "fmi3UpdateDiscreteStates" if fmi3 else "fmi2NewDiscreteStates")
        self._derivatives = fmu.getContinuousStateDerivatives if fmi3 else fmu.getDerivatives
        self.rtol = RELATIVE_TOLERANCE if relative_tolerance is None else relative_tolerance
        self.solver = None
        if jacobian is None:
            jacobian = (os.environ.get(JACOBIAN_ENV, "1") != "0"
                        and offers_directional_derivatives(fmu, model_description))
        self.jacobian = jacobian
        self.rhs_calls = 0  # fmi*GetDerivatives calls of the integrator
        self.jacobian_calls = 0  # Jacobians taken from the directional derivatives
        self.jacobian_error: Exception | None = None  # raised in the callback, step() raises it
        if model_description.numberOfEventIndicators:
            raise ValueError(f"{name}: the Model Exchange FMU has event indicators, which the "
                             "master does not handle")

    def enter_continuous_time(self, t0: float) -> None:
        """After fmi*ExitInitializationMode: settle the discrete states (event iteration),
        enter continuous-time mode and start the integrator at t0."""
        from fmpy.sundials import CVodeSolver

        fmu = self.fmu
        discrete, discrete_name = self._discrete
        while True:
            (needs_update, terminate, _, _, time_defined, _) = discrete()
            if terminate:
                raise FMICallException(function=discrete_name, status=2)
            if time_defined:
                raise ValueError(f"{self.name}: the Model Exchange FMU asks for a time event, "
                                 "which the master does not handle")
            if not needs_update:
                break
        fmu.enterContinuousTimeMode()
        self.solver = CVodeSolver(
            nx=self.md.numberOfContinuousStates, nz=0,
            get_x=fmu.getContinuousStates, set_x=fmu.setContinuousStates,
            get_dx=self._counted_derivatives, get_z=fmu.getEventIndicators,
            get_nominals=fmu.getNominalsOfContinuousStates, set_time=fmu.setTime,
            input=_HeldInputs(), startTime=t0, relativeTolerance=self.rtol,
            maxNumSteps=100_000)
        if self.jacobian:
            self._set_jacobian()

    def _counted_derivatives(self, dx, nx) -> None:
        self.rhs_calls += 1
        self._derivatives(dx, nx)

    def _set_jacobian(self) -> None:
        """CVode's Jacobian from fmi*GetDirectionalDerivative: column j is the state
        derivatives' derivative by state j, written into the dense SUNMatrix (column-major)."""
        from fmpy.sundials.nvector_serial import NV_DATA_S

        jac_fn, set_jac, matrix_data = _jacobian_binding()
        fmu, solver, nx = self.fmu, self.solver, self.md.numberOfContinuousStates
        ders = [d.variable.valueReference for d in self.md.derivatives]
        states = [d.variable.derivative.valueReference for d in self.md.derivatives]

        def jac(t, y, fy, matrix, user_data, tmp1, tmp2, tmp3) -> int:
            try:
                fmu.setTime(t)
                fmu.setContinuousStates(NV_DATA_S(y), nx)
                data = matrix_data(matrix)
                for j, known in enumerate(states):
                    column = fmu.getDirectionalDerivative(ders, [known], [1.0])
                    for i in range(nx):
                        data[j * nx + i] = column[i]
            except Exception as exc:  # noqa: BLE001 (no exception can cross into C: kept, step() raises it)
                self.jacobian_error = exc
                return -1  # unrecoverable: CVode stops
            self.jacobian_calls += 1
            return 0

        self._jac = jac_fn(jac)  # kept: CVode holds the pointer
        flag = set_jac(solver.cvode_mem, self._jac)
        if flag != 0:
            raise RuntimeError(f"{self.name}: CVodeSetJacFn failed: return code {flag}")

    def stepper(self) -> Callable[[float, float], None]:
        """A call that integrates from t to t + h (the states and time end at t + h)."""
        fmu = self.fmu
        completed = f"{self.prefix}CompletedIntegratorStep"

        def step(t: float, h: float) -> None:
            solver = self.solver
            solver.reset(t)  # the held inputs changed at t
            try:
                _, _, reached = solver.step(t, t + h)
            except RuntimeError as exc:  # CVode failed (e.g. a diverging state)
                self._raise_jacobian_error()  # CVode stopped because the Jacobian call raised
                raise FMICallException(function="CVode", status=2) from exc
            self._raise_jacobian_error()
            fmu.setTime(reached)
            step_event, terminate = fmu.completedIntegratorStep()
            if terminate:
                raise FMICallException(function=completed, status=2)
            if step_event:
                raise ValueError(f"{self.name}: the Model Exchange FMU asks for a step event at "
                                 f"t = {reached!r}, which the master does not handle")

        return step

    def _raise_jacobian_error(self) -> None:
        """Raise (once) what the Jacobian callback caught, with its own traceback."""
        error, self.jacobian_error = self.jacobian_error, None
        if error is not None:
            raise error


class _HeldInputs:
    """fmpy's solver input: the master sets the inputs before each step, and holds them."""

    def apply(self, time: float, continuous: bool = True, discrete: bool = True,
              after_event: bool = False) -> None:
        return None

    def nextEvent(self, time: float) -> float:  # noqa: N802 (fmpy's name)
        return float("inf")
