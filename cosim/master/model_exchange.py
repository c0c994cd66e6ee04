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
"""

from __future__ import annotations

from collections.abc import Callable

from fmpy.fmi1 import FMICallException

# Relative tolerance of the integration between communication points: the Model Exchange
# plant then stays within 1e-7 rad of the co-simulation plant over the 10 s cubic (tests)
RELATIVE_TOLERANCE = 1e-10


class ModelExchangeStepper:
    """fmi2DoStep for a Model Exchange FMU: CVode over [t, t + h] with the inputs held."""

    def __init__(self, fmu, model_description, name: str,
                 relative_tolerance: float | None = None) -> None:
        """fmu: fmpy's FMU2Model or FMU3Model, instantiated, of model_description."""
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
            get_dx=self._derivatives, get_z=fmu.getEventIndicators,
            get_nominals=fmu.getNominalsOfContinuousStates, set_time=fmu.setTime,
            input=_HeldInputs(), startTime=t0, relativeTolerance=self.rtol,
            maxNumSteps=100_000)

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
                raise FMICallException(function="CVode", status=2) from exc
            fmu.setTime(reached)
            step_event, terminate = fmu.completedIntegratorStep()
            if terminate:
                raise FMICallException(function=completed, status=2)
            if step_event:
                raise ValueError(f"{self.name}: the Model Exchange FMU asks for a step event at "
                                 f"t = {reached!r}, which the master does not handle")

        return step


class _HeldInputs:
    """fmpy's solver input: the master sets the inputs before each step, and holds them."""

    def apply(self, time: float, continuous: bool = True, discrete: bool = True,
              after_event: bool = False) -> None:
        return None

    def nextEvent(self, time: float) -> float:  # noqa: N802 (fmpy's name)
        return float("inf")
