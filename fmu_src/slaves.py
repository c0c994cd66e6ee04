"""pythonfmu slave classes: FingerPlant and BacksteppingController.

They only map FMI variables (fmu_src.interface) onto the pure model (fmu_src.model):
registration, parameter checks, the communication-step bookkeeping and logging.
"""

from __future__ import annotations

import math

from pythonfmu import Fmi2Slave
from pythonfmu.default_experiment import DefaultExperiment
from pythonfmu.enums import Fmi2Causality, Fmi2Status, Fmi2Variability
from pythonfmu.variables import Boolean, Integer, Real

from . import model
from .interface import (
    CONTROLLER_DESCRIPTION,
    CONTROLLER_VARIABLES,
    DEFAULT_EXPERIMENT,
    PLANT_DESCRIPTION,
    PLANT_PARAMETER_NAMES,
    PLANT_VARIABLES,
    Var,
)
from .pythonfmu_fixes import HostLog, raise_in_fmu

_NO_REFERENCE = model.Reference(0.0, 0.0, 0.0, 0.0)  # stands in when the reference is internal
_TYPES = {"Real": Real, "Integer": Integer, "Boolean": Boolean}
_CAST = {"Real": float, "Integer": int, "Boolean": bool}


def _attr(name: str) -> str:
    """Python attribute holding FMI variable `name` ('lambda' is a keyword)."""
    return "lam" if name == "lambda" else name


def time_matches(current: float, expected: float, step: float) -> bool:
    """True when a communication point equals the slave's time within rounding."""
    return math.isclose(current, expected, rel_tol=1e-9, abs_tol=1e-9 * max(step, 1e-300))


class _ContractSlave(Fmi2Slave):
    """Registers the variables of a contract list; values live in plain attributes."""

    variables: tuple[Var, ...] = ()

    def __init__(self, **kwargs) -> None:
        super().__init__(**kwargs)
        # the host's logger, for the messages queued before a method raises (raise_in_fmu)
        self.host_log = HostLog(kwargs.get("logger"), self.instance_name)
        self.default_experiment = DefaultExperiment(*DEFAULT_EXPERIMENT)
        self.time = 0.0  # s, the slave's current communication point
        self._dirty = True  # an input, parameter or the time changed since outputs were made
        self._outputs: dict[str, float] = {}  # all outputs, made when first read after a change
        self._real_out: dict[int, str] = {}  # value reference -> name, Real outputs
        self._real_get: dict[int, object] = {}  # value reference -> getter, other Real variables
        self._real_set: dict[int, object] = {}  # value reference -> setter, other Real variables
        for v in self.variables:
            attr = _attr(v.name)
            if v.start is not None:
                setattr(self, attr, _CAST[v.type](v.start))
            cls = _TYPES[v.type]
            var = cls(
                v.name,
                causality=getattr(Fmi2Causality, v.causality),
                variability=getattr(Fmi2Variability, v.fmi_variability),
                description=v.description,
                getter=self._getter(v),
                setter=self._setter(v) if v.causality != "output" else None,
            )
            self.register_variable(var)
            if v.type == "Real":
                if v.causality == "output":
                    self._real_out[var.value_reference] = v.name
                else:
                    self._real_get[var.value_reference] = var.getter
                    self._real_set[var.value_reference] = var.setter

    # --- fmi2GetReal / fmi2SetReal ---------------------------------------------------------
    # pythonfmu's own methods look up and type-check every variable on every call; these
    # go straight to the getters and setters registered above. A reference that is not a
    # Real variable (or an output given to fmi2SetReal) goes to pythonfmu's method, which
    # raises its own error for it.

    def get_real(self, vrs: list[int]) -> list[float]:
        out_names = self._real_out
        values = []
        outputs = None
        for vr in vrs:
            name = out_names.get(vr)
            if name is not None:
                if outputs is None:
                    outputs = self.outputs()
                values.append(outputs[name])
                continue
            get = self._real_get.get(vr)
            if get is None:
                return self._checked(super().get_real, vrs)
            values.append(float(get()))
        return values

    def set_real(self, vrs: list[int], values: list[float]) -> None:
        try:
            setters = [self._real_set[vr] for vr in vrs]
        except KeyError:
            self._checked(super().set_real, vrs, values)
            return
        for set_value, value in zip(setters, values):
            set_value(value)

    def _checked(self, method, *args):
        try:
            return method(*args)
        except (KeyError, TypeError) as exc:
            raise_in_fmu(self, exc)

    def _getter(self, v: Var):
        attr = _attr(v.name)
        if v.causality == "output":
            return lambda: self.output(v.name)
        return lambda: getattr(self, attr)

    def _setter(self, v: Var):
        attr = _attr(v.name)
        cast = _CAST[v.type]

        def setter(value) -> None:
            setattr(self, attr, cast(value))
            self._dirty = True  # outputs depend on what was set

        return setter

    def output(self, name: str) -> float:
        """Value of output `name` at the current time."""
        return self.outputs()[name]

    def outputs(self) -> dict[str, float]:
        """All outputs for the inputs, parameters and time now, computed once per change."""
        if self._dirty:
            self._outputs = self._compute()
            self._dirty = False
        return self._outputs

    def _compute(self) -> dict[str, float]:
        """All outputs, by name."""
        raise NotImplementedError

    def _nan_outputs(self) -> dict[str, float]:
        """Every output NaN: what a slave reports when its outputs cannot be computed."""
        return dict.fromkeys(self._real_out.values(), math.nan)

    # --- FMU state (fmi2GetFMUstate / fmi2SerializeFMUstate) ------------------------------

    # Attributes beyond the FMI variables that a step depends on; subclasses extend it.
    state_attributes: tuple[str, ...] = ("time",)

    def _get_fmu_state(self) -> dict:
        """Everything a later step depends on: inputs, parameters and internal state."""
        state = {v.name: getattr(self, _attr(v.name)) for v in self.variables
                 if v.causality != "output"}
        for name in self.state_attributes:
            value = getattr(self, name)
            state["_" + name] = list(value) if isinstance(value, tuple) else value
        return state

    def _set_fmu_state(self, state: dict) -> None:
        for v in self.variables:
            if v.causality != "output":
                setattr(self, _attr(v.name), state[v.name])
        for name in self.state_attributes:
            value = state["_" + name]
            setattr(self, name, tuple(value) if isinstance(value, list) else value)
        self.restored()

    def restored(self) -> None:
        """Rebuild what follows from parameters after a state was set."""
        self._dirty = True

    def setup_experiment(self, start_time: float, stop_time: float | None,
                         tolerance: float | None) -> None:
        """Start the slave's clock at start_time."""
        self.time = float(start_time)
        self._dirty = True

    def plant_parameters(self) -> model.FingerParameters:
        """The plant parameters as currently set."""
        return model.FingerParameters(**{n: getattr(self, n) for n in PLANT_PARAMETER_NAMES})

    def error(self, msg: str) -> None:
        """Log msg with fmi2Error status (category logStatusError)."""
        self.log(msg, Fmi2Status.error)

    def check_step(self, current_time: float, step_size: float) -> bool:
        """Reject a wrong communication point or a step <= 0, logging both values."""
        if not (step_size > 0.0 and math.isfinite(step_size)):
            self.error(f"{self.instance_name}: communicationStepSize = {step_size!r} must be > 0")
            return False
        if not time_matches(current_time, self.time, step_size):
            self.error(
                f"{self.instance_name}: currentCommunicationPoint = {current_time!r} "
                f"but the FMU is at t = {self.time!r}"
            )
            return False
        return True


class FingerPlant(_ContractSlave):
    """Finger + slider + DC motor; integrates the reduced plant with E held per step."""

    description = PLANT_DESCRIPTION
    variables = PLANT_VARIABLES
    state_attributes = ("time", "x", "_slack")

    def __init__(self, **kwargs) -> None:
        super().__init__(**kwargs)
        self.modelName = "FingerPlant"
        self.x: tuple | None = None  # (theta1, omega1, tau_a) once initialized
        self._model: model.ReducedModel | None = None
        self._integrator: model.HeldVoltageIntegrator | None = None
        self._slack = False  # the tendon is currently slack (one warning per episode)

    # --- initialization -----------------------------------------------------------------

    def _build(self) -> tuple[model.ReducedModel, tuple]:
        p = self.plant_parameters()
        p.validate()
        m = model.ReducedModel(p)
        th0 = self.theta1_start
        tau0 = m.equilibrium_torque(th0) if self.start_at_equilibrium else 0.0
        return m, (th0, self.omega1_start, tau0)

    def exit_initialization_mode(self) -> None:
        try:
            self._model, self.x = self._build()
            for name in ("theta1_start", "omega1_start"):
                if not math.isfinite(getattr(self, name)):
                    raise ValueError(f"parameter {name} = {getattr(self, name)!r} is not finite")
            if not (self.theta1_limit > 0.0):
                raise ValueError(f"parameter theta1_limit = {self.theta1_limit!r} must be > 0")
            if abs(self.theta1_start) > self.theta1_limit:
                raise ValueError(
                    f"parameter theta1_start = {self.theta1_start!r} rad is beyond "
                    f"theta1_limit = {self.theta1_limit!r} rad"
                )
        except ValueError as exc:
            self.error(f"{self.instance_name}: {exc}")
            raise_in_fmu(self, exc)
        self._integrator = model.HeldVoltageIntegrator(self._model)
        self._dirty = True
        self._slack = self._model.tendon_tension(*self.x) < 0.0
        if self._slack:
            self.log(
                f"tendon tension {self._model.tendon_tension(*self.x):.6g} N < 0 at the start "
                f"t = {self.time:.6g} s: the taut-tendon assumption of the model is violated",
                Fmi2Status.warning,
            )

    def restored(self) -> None:
        super().restored()
        if self.x is not None:
            self._model = model.ReducedModel(self.plant_parameters())
            self._integrator = model.HeldVoltageIntegrator(self._model)

    # --- outputs --------------------------------------------------------------------------

    def _compute(self) -> dict[str, float]:
        """All outputs now (in initialization mode: from the start parameters)."""
        if self.x is None:
            try:
                m, x = self._build()
            except (ValueError, ArithmeticError):
                # invalid parameters: exitInitializationMode reports them with names and
                # values; a getter must not raise (pythonfmu would corrupt its references)
                return self._nan_outputs()
        else:
            m, x = self._model, self.x
        th, w, tau = x
        p = m.p
        return {
            "theta1": th,
            "omega1": w,
            "tau_a": tau,
            "theta2": (p.r1 / p.r2) * th,
            "current": m.current(tau),
            "tendon_tension": m.tendon_tension(th, w, tau),
            "slider_x": p.r1 * th,
        }

    # --- stepping -------------------------------------------------------------------------

    def do_step(self, current_time: float, step_size: float) -> bool:
        if not self.check_step(current_time, step_size):
            return False
        if not math.isfinite(self.E):
            self.error(f"{self.instance_name}: input E = {self.E!r} V at t = {current_time!r}")
            return False
        x = self._integrator.step(self.x, self.E, step_size)
        t_end = current_time + step_size
        if not (math.isfinite(x[0]) and math.isfinite(x[1]) and math.isfinite(x[2])) \
                or abs(x[0]) > self.theta1_limit:
            self.log(
                f"plant diverged in the step to t = {t_end:.6g} s: "
                f"theta1 = {x[0]!r} rad, omega1 = {x[1]!r} rad/s, tau_a = {x[2]!r} N.m "
                f"(|theta1| bound theta1_limit = {self.theta1_limit!r} rad, E = {self.E!r} V)",
                Fmi2Status.discard,
            )
            return False
        self.x = x
        self.time = t_end
        # The outputs follow from the state alone (no feedthrough of E, fixed parameters)
        self._outputs = self._compute()
        self._dirty = False
        tension = self._outputs["tendon_tension"]
        if tension < 0.0 and not self._slack:
            self.log(
                f"tendon tension {tension:.6g} N < 0 at t = {t_end:.6g} s: "
                "the taut-tendon assumption of the model is violated",
                Fmi2Status.warning,
            )
        self._slack = tension < 0.0
        return True


class BacksteppingController(_ContractSlave):
    """Backstepping voltage controller; E is computed from the inputs at the same instant."""

    description = CONTROLLER_DESCRIPTION
    variables = CONTROLLER_VARIABLES
    state_attributes = ("time", "_saturated", "_warned_step", "_initialized")

    def __init__(self, **kwargs) -> None:
        super().__init__(**kwargs)
        self.modelName = "BacksteppingController"
        self._law: model.SampledLaw | None = None
        self._model: model.ReducedModel | None = None
        self._gains: model.ControllerGains | None = None
        self._refset: model.ReferenceSettings | None = None
        self._warned_step = False
        self._saturated = False  # E is at the limit (one warning per episode)
        self._initialized = False

    def _settings(self):
        gains = model.ControllerGains(self.lam, self.k1, self.k2, self.Ts, self.E_max)
        refset = model.ReferenceSettings(
            self.reference, self.step_amplitude, self.step_time, self.cubic_a2, self.cubic_a3
        )
        return gains, refset

    def exit_initialization_mode(self) -> None:
        try:
            gains, refset = self._settings()
            gains.validate()
            p = self.plant_parameters()
            p.validate()
            if self.law not in (model.LAW_PAPER, model.LAW_SAMPLED):
                raise ValueError(f"parameter law = {self.law!r} must be 1 or 2")
            if self.reference not in (0, 1, 2):
                raise ValueError(f"parameter reference = {self.reference!r} must be 0, 1 or 2")
            for name in ("step_amplitude", "step_time", "cubic_a2", "cubic_a3"):
                if not math.isfinite(getattr(self, name)):
                    raise ValueError(f"parameter {name} = {getattr(self, name)!r} is not finite")
        except ValueError as exc:
            self.error(f"{self.instance_name}: {exc}")
            raise_in_fmu(self, exc)
        self._setup(gains, refset, p)

    def _setup(self, gains: model.ControllerGains, refset: model.ReferenceSettings,
               p: model.FingerParameters) -> None:
        self._gains, self._refset = gains, refset
        self._model = model.ReducedModel(p)
        self._law = model.SampledLaw(self._model, gains)
        self._initialized = True
        self._dirty = True

    def restored(self) -> None:
        super().restored()
        if self._initialized:
            self._setup(*self._settings(), self.plant_parameters())
        else:
            self._model = None

    def _compute(self) -> dict[str, float]:
        if self._model is None:  # initialization mode: from the current parameters
            try:
                gains, refset = self._settings()
                p = self.plant_parameters()
                p.validate()
                gains.validate()
                m = model.ReducedModel(p)
                law = model.SampledLaw(m, gains)
                return self._outputs_for(gains, refset, m, law)
            except (ValueError, ArithmeticError):
                # reported with names and values at exitInitializationMode; a getter
                # must not raise (pythonfmu would corrupt its references)
                return self._nan_outputs()
        try:
            return self._outputs_for(self._gains, self._refset, self._model, self._law)
        except (ValueError, ArithmeticError) as exc:
            self.error(f"the control law failed at t = {self.time!r}: {exc!r}; E is NaN")
            return self._nan_outputs()

    def _outputs_for(
        self, gains: model.ControllerGains, refset: model.ReferenceSettings,
        m: model.ReducedModel, law: model.SampledLaw,
    ) -> dict[str, float]:
        """All outputs at the current time and inputs."""
        x = (self.theta1, self.omega1, self.tau_a)
        if not (math.isfinite(x[0]) and math.isfinite(x[1]) and math.isfinite(x[2])):
            bad = next(n for n, v in zip(("theta1", "omega1", "tau_a"), x) if not math.isfinite(v))
            if self._model is not None:
                self.error(f"input {bad} = {getattr(self, bad)!r} at t = {self.time!r}: E is NaN")
            return self._nan_outputs()
        external = _NO_REFERENCE if refset.kind != model.REFERENCE_EXTERNAL else model.Reference(
            self.theta1_ref, self.dtheta1_ref, self.ddtheta1_ref, self.dddtheta1_ref
        )
        ref = model.reference(refset, self.time, external)
        bt = model.backstepping_terms(m, gains, x, ref)
        if self.law == model.LAW_PAPER:
            demand = model.paper_law(m, gains, bt, x)
        else:
            demand = law.voltage(x, bt, model.reference_ahead(refset, self.time, ref, gains.Ts))
        limited = model.limit(demand, gains.E_max)
        saturated = limited != demand
        if saturated and not self._saturated and self._model is not None:
            self.log(
                f"voltage limited at t = {self.time:.6g} s: the law asks E = {demand:.6g} V, "
                f"beyond E_max = {gains.E_max!r} V (output E_demand shows the demand)",
                Fmi2Status.warning,
            )
        if self._model is not None:
            self._saturated = saturated
        return {
            "E": limited,
            "E_demand": demand,
            "theta1_d": ref.theta,
            "e": bt.e,
            "s": bt.s,
            "eta": bt.eta,
            "x3d": bt.x3d,
        }

    def do_step(self, current_time: float, step_size: float) -> bool:
        if not self.check_step(current_time, step_size):
            return False
        for name in ("theta1", "omega1", "tau_a"):
            value = getattr(self, name)
            if not math.isfinite(value):
                self.error(f"{self.instance_name}: input {name} = {value!r} at t = {current_time!r}")
                return False
        if not self._warned_step and not math.isclose(step_size, self.Ts, rel_tol=1e-9):
            self.log(
                f"{self.instance_name}: communication step {step_size!r} s differs from "
                f"Ts = {self.Ts!r} s that law 2 holds the voltage for",
                Fmi2Status.warning,
            )
            self._warned_step = True
        self.time = current_time + step_size
        self._dirty = True
        return True
