"""Linearization of a plant FMU at an operating point, and the eigenvalues of the sampled
closed loop with a controller FMU (`cosim linearize`).

The plant's A, B, C, D (states x, input E, every output) come from the FMU itself, by the
first of these it offers:

- "directional derivatives": a Model Exchange FMU whose modelDescription declares
  providesDirectionalDerivative (FMI 2.0) or providesDirectionalDerivatives (FMI 3.0):
  fmi2GetDirectionalDerivative / fmi3GetDirectionalDerivative
  of the derivatives and outputs with respect to each state and the input;
- "central differences of the Model Exchange derivatives": fmi*SetContinuousStates and
  fmi*SetReal/SetFloat64 of the input at x +- dx, then the derivatives and outputs;
- "step map of the co-simulation FMU": for an FMU that only co-simulates, whose outputs
  theta1, omega1, tau_a are taken as its state. From the FMU state at the operating point
  (fmi*GetFMUstate / SetFMUstate), four doSteps of a short probe step dt with the input
  E0 +- dE on the first of them and E0 on the others: (x_k(+) - x_k(-))/(2 dE) are the
  Markov parameters Gamma, Phi Gamma, Phi^2 Gamma, Phi^3 Gamma of the discrete step map,
  so Phi = [Phi Gamma, Phi^2 Gamma, Phi^3 Gamma] [Gamma, Phi Gamma, Phi^2 Gamma]^-1 (the
  discrete map over dt, with the FMU's own integrator), and A = logm(Phi)/dt,
  B = (int_0^dt e^(As) ds)^-1 Gamma. At an equilibrium this is the FMU's Jacobian to about
  1e-6 of a column; at a point that moves (--at on a scenario), the Jacobian changes over
  the four steps and the Markov matrix's conditioning amplifies that (1e-3 of a column on
  the cubic at 2 s with dt = 1 ms): a Model Exchange plant is exact there.

The sampled loop at a communication step h: the plant over one step with E held (zero-order
hold: Phi = expm(A h), Gamma = int_0^h e^(As) ds B), the controller as the gain K of its
output E with respect to its inputs theta1, omega1, tau_a (central differences of the
controller FMU, the reference held at its operating value through the external-reference
inputs), so that x_(k+1) = (Phi + Gamma K C) x_k. The controller of this project is a static
map (no states); that it is one is checked (the same E before and after the differences).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import scipy.linalg
import scipy.optimize

from cosim.master.errors import UserError
from cosim.master.model_exchange import offers_directional_derivatives
from cosim.master.slaves import open_slave
from fmu_src import model

if TYPE_CHECKING:
    from cosim.master.fmi2 import Slave  # and its FMI 3.0 subclass Slave3

STATE_OUTPUTS = ("theta1", "omega1", "tau_a")  # a co-simulation plant's outputs taken as x
INPUT = "E"  # the plant's input, V
CONTROLLER_INPUTS = STATE_OUTPUTS  # what the controller reads from the plant
REFERENCE_INPUTS = ("theta1_ref", "dtheta1_ref", "ddtheta1_ref", "dddtheta1_ref")
UNLIMITED = 1e9  # V, E_max while the controller is differenced: the limit not active
PROBE_STEP = 1e-3  # s, default probe step of a co-simulation plant's step map
SETTLE_STEP = 0.01  # s, steps of a co-simulation plant held at E0 to reach equilibrium
SETTLE_TIME = 200.0  # s, the longest it is held
SCAN_CELL = 2e-3  # rad, the cells in theta1 a Model Exchange plant's equilibrium is sought in
UNBOUNDED_REACH = 100.0  # rad, how far it is sought for a plant with no finite theta1_limit
# 1/s, the largest |dx/dt| / max(|x|, 1) of an equilibrium: rounding leaves ~1e-13 (the
# 4000 1/s electrical rate times eps of tau_a; 1/M'' = 1470 times eps of the torques),
# while theta1 1e-11 rad off the root leaves 142 1/s^2 * 1e-11 = 1.4e-9
RESIDUAL_TOLERANCE = 1e-9
METHODS = ("auto", "directional", "differences", "step-map")


@dataclass(frozen=True)
class OperatingPoint:
    """Where a plant is linearized: its state, its held input and the held reference."""

    x: tuple[float, ...]  # the plant's states, in the order of PlantLinearization.states
    E: float  # V, the held input
    reference: tuple[float, float, float, float]  # rad, rad/s, rad/s^2, rad/s^3
    source: str  # in words: 'equilibrium at E = 4.47 V', 'step, law 2, t = 0.5 s'
    t: float = 0.0  # s, the time of the state


@dataclass(frozen=True)
class PlantLinearization:
    """dx/dt = A x + B E, y = C x + D E about an operating point, and how it was got."""

    A: np.ndarray
    B: np.ndarray  # (n,)
    C: np.ndarray
    D: np.ndarray  # (outputs,)
    states: tuple[str, ...]
    outputs: tuple[str, ...]
    method: str  # in words
    point: OperatingPoint
    discrete: tuple[np.ndarray, float] | None = None  # (Phi, dt) of a step map

    def eigenvalues(self) -> np.ndarray:
        """The eigenvalues of A [1/s], sorted by real part, slowest first."""
        lam = np.linalg.eigvals(self.A)
        return lam[np.argsort(-lam.real, kind="stable")]

    def response(self, output: str, w: np.ndarray) -> np.ndarray:
        """output/E at the angular frequencies w [rad/s]: C (jwI - A)^-1 B + D."""
        i = self.outputs.index(output)
        n = len(self.states)
        return np.array([self.C[i] @ np.linalg.solve(1j * wk * np.eye(n) - self.A, self.B)
                         + self.D[i] for wk in w])


def natural_frequency(lam: complex) -> tuple[float, float]:
    """(f_n [Hz], zeta) of an eigenvalue [1/s]: |lambda|/(2 pi) and -Re/|lambda|."""
    size = abs(lam)
    return size / (2.0 * math.pi), (-lam.real / size if size > 0.0 else float("nan"))


# --- the plant FMU ----------------------------------------------------------------------


class FmuValues:
    """Real values of a slave by name, for both FMI versions."""

    def __init__(self, slave: Slave) -> None:
        self.slave = slave
        self.fmi3 = slave.md.fmiVersion.startswith("3")

    def vrs(self, names: Sequence[str]) -> list[int]:
        """The value references of the named variables."""
        return [self.slave.vr(n) for n in names]

    def get(self, names: Sequence[str]) -> np.ndarray:
        """fmi2GetReal / fmi3GetFloat64 of the named variables."""
        f = self.slave.fmu.getFloat64 if self.fmi3 else self.slave.fmu.getReal
        return np.array(f(self.vrs(names)), dtype=float)

    def set(self, names: Sequence[str], values: Sequence[float]) -> None:
        """fmi2SetReal / fmi3SetFloat64 of the named variables."""
        f = self.slave.fmu.setFloat64 if self.fmi3 else self.slave.fmu.setReal
        f(self.vrs(names), [float(v) for v in values])


class PlantFmu(FmuValues):
    """A plant FMU, initialized at t = 0 with its start values: Model Exchange when it
    offers it (states and derivatives from its modelDescription), else co-simulation
    (states: STATE_OUTPUTS)."""

    def __init__(self, slave: Slave) -> None:
        super().__init__(slave)
        self.me = slave.interface == "me"
        md = slave.md
        self.outputs = tuple(v.name for v in md.modelVariables if v.causality == "output")
        if self.me:
            self.states = tuple(d.variable.derivative.name for d in md.derivatives)
            self.derivative_vrs = [d.variable.valueReference for d in md.derivatives]
        else:
            missing = [n for n in STATE_OUTPUTS if n not in self.outputs]
            if missing:
                raise UserError(f"{slave.filename}: a co-simulation plant is linearized "
                                f"through its outputs {', '.join(STATE_OUTPUTS)}; it has no "
                                f"output {', '.join(missing)}")
            self.states = STATE_OUTPUTS
        self.t = 0.0

    @property
    def directional(self) -> bool:
        """Whether the FMU is run by Model Exchange and its modelDescription offers
        directional derivatives there (cosim.master.model_exchange's reading)."""
        return self.me and offers_directional_derivatives(self.slave.fmu, self.slave.md)

    def initialize(self) -> None:
        """Setup, initialization mode and out of it; Model Exchange: continuous time."""
        s = self.slave
        s.setup_experiment(0.0, None)
        s.enter_initialization_mode()
        s.fmu.exitInitializationMode()
        s.initialized = True
        s.after_initialization(0.0)

    def state(self) -> np.ndarray:
        """The current state x."""
        if not self.me:
            return self.get(self.states)
        x = np.zeros(len(self.states))
        self.slave.fmu.getContinuousStates(x.ctypes.data_as(_real_pointer()), len(x))
        return x

    def derivatives(self, x: Sequence[float], E: float) -> np.ndarray:
        """dx/dt at state x and input E (Model Exchange)."""
        fmu = self.slave.fmu
        xs = np.array(x, dtype=float)
        dx = np.zeros(len(xs))
        self.set([INPUT], [E])
        fmu.setContinuousStates(xs.ctypes.data_as(_real_pointer()), len(xs))
        get = fmu.getContinuousStateDerivatives if self.fmi3 else fmu.getDerivatives
        get(dx.ctypes.data_as(_real_pointer()), len(dx))
        return dx

    def step(self, E: float, h: float) -> np.ndarray:
        """One doStep of h with E held (co-simulation); the state after it. The FMU is told
        that an earlier state may be set (noSetFMUStatePriorToCurrentPoint false): the step
        map goes back to the operating point's."""
        self.set([INPUT], [E])
        self.slave.fmu.doStep(self.t, h, False)
        self.t += h
        return self.state()

    def saved(self) -> tuple[object, float]:
        """The FMU state and the time (co-simulation), for `restore`."""
        fmu = self.slave.fmu
        return (fmu.getFMUState() if self.fmi3 else fmu.getFMUstate()), self.t

    def restore(self, saved: tuple[object, float]) -> None:
        """Set the FMU state and the time that `saved` returned (co-simulation)."""
        fmu = self.slave.fmu
        (fmu.setFMUState if self.fmi3 else fmu.setFMUstate)(saved[0])
        self.t = saved[1]


def _real_pointer() -> type:
    """ctypes' double*, for fmpy's array arguments."""
    import ctypes

    return ctypes.POINTER(ctypes.c_double)


@contextmanager
def plant_fmu(path: str | Path, method: str = "auto") -> Iterator[PlantFmu]:
    """The plant FMU, initialized, freed on every path out: Model Exchange unless it offers
    only co-simulation or method is "step-map"."""
    if method not in METHODS:
        raise UserError(f"method = {method!r} must be one of {', '.join(METHODS)}")
    slave = open_slave(str(path), "plant", None, "cs" if method == "step-map" else "me")
    try:
        plant = PlantFmu(slave)
        if method in ("directional", "differences") and not plant.me:
            raise UserError(f"{path}: method {method} needs Model Exchange, which the FMU "
                            "does not offer (it co-simulates only: use step-map)")
        plant.initialize()
        yield plant
    finally:
        slave.close()


# --- operating points ---------------------------------------------------------------------


def holding_voltage(plant: PlantFmu) -> float:
    """The input [V] that best holds the plant at its start state: the least-squares E of
    dx/dt(x0, E) = 0 (Model Exchange; dx/dt is affine in E), or of x(h) = x0 after one
    doStep of SETTLE_STEP (co-simulation: the mean over the states of what each asks, from
    E = 0 and 1 V, then once more from 1 V about that estimate, where x(h) is nearly
    affine in E)."""
    x0 = plant.state()
    if plant.me:
        d0 = plant.derivatives(x0, 0.0)
        g = plant.derivatives(x0, 1.0) - d0
        return float(-(g @ d0) / (g @ g))
    saved = plant.saved()
    E = 0.0
    for _ in range(2):
        after = []
        for Ek in (E - 0.5, E + 0.5):
            plant.restore(saved)
            after.append(plant.step(Ek, SETTLE_STEP) - x0)
        d0, g = after[0], after[1] - after[0]
        moving = np.abs(g) > 1e-12 * np.max(np.abs(g))
        E = float(E - 0.5 + np.mean(-d0[moving] / g[moving]))
    plant.restore(saved)
    return E


def equilibrium(plant: PlantFmu, E0: float, what: str | None = None) -> OperatingPoint:
    """The state where dx/dt = 0 with E0 held, the plant left there; `what` names the
    voltage in messages (default "E = E0 V"). Model Exchange: the rest state theta1 where
    the net torque balances (`rest_state`). Co-simulation: the plant held at E0 in doSteps
    of SETTLE_STEP until a step moves no state by more than 1e-13 of its scale (a stable
    equilibrium; UserError when none is reached within SETTLE_TIME, or when the plant
    stops, as at its joint limit)."""
    what = what if what is not None else f"E = {E0:g} V"
    x = rest_state(plant, E0, what) if plant.me else _settled(plant, E0, what)
    words = f"equilibrium at E = {E0:.6g} V"
    return OperatingPoint(tuple(float(v) for v in x), E0, (float(x[0]), 0.0, 0.0, 0.0),
                          words, plant.t)


def rest_state(plant: PlantFmu, E0: float, what: str) -> np.ndarray:
    """The Model Exchange plant's equilibrium with E0 held, the plant left there.

    At rest omega1 = 0, and tau_a' = -a tau_a - b omega1 + c E0 = 0 gives tau_a = (c/a) E0
    (read from the FMU: tau_a' is affine in tau_a); what is left is the one equation
    omega1' = (tau_a - Phi(theta1, 0))/M'' = 0 in theta1, within |theta1| <= theta1_limit.
    The root taken is the first one in the direction the net torque drives the finger from
    its start state, found by scanning theta1 in cells of SCAN_CELL from the start to the
    limit for a change of sign, then brentq in that cell. That is the one the plant held at
    E0 comes to rest at: from rest, the torque accelerates it toward that root and, past
    it, back (the root is stable: the net torque changes sign there), and the finger's
    motion is overdamped (real mechanical eigenvalues, the motor's back-EMF), so it creeps
    in rather than overshoots into the next well; the co-simulation path, which integrates
    it, settles there (tests). Success is judged by the FMU's own derivatives: max over
    the states of |dx/dt| / max(|x|, 1) <= RESIDUAL_TOLERANCE. UserError when the net
    torque keeps its sign up to the limit, in the joint-limit words of the plant."""
    if plant.states != STATE_OUTPUTS:
        raise UserError(f"{plant.slave.filename}: the equilibrium of a Model Exchange plant "
                        f"is sought at rest in theta1; its states {', '.join(plant.states)} "
                        f"are not {', '.join(STATE_OUTPUTS)}")
    theta0 = float(plant.state()[0])
    limit = (float(plant.get(["theta1_limit"])[0]) if "theta1_limit" in plant.slave.vars
             else math.inf)
    rate = [plant.derivatives((theta0, 0.0, tau), E0)[2] for tau in (0.0, 1.0)]
    tau = -rate[0] / (rate[1] - rate[0])  # N.m, where tau_a' = 0

    def net(theta: float) -> float:  # rad/s^2, omega1' at rest with tau_a held
        return float(plant.derivatives((theta, 0.0, tau), E0)[1])

    theta = _first_root(net, theta0, limit)
    if theta is None:
        reach = limit if math.isfinite(limit) else UNBOUNDED_REACH
        raise UserError(f"{what}: the plant held at it comes to rest at no theta1 within "
                        f"the joint limit: at rest with tau_a = {tau:.6g} N.m the net "
                        f"torque drives theta1 from {theta0:g} rad to "
                        f"{math.copysign(reach, net(theta0)):.6g} rad without changing sign "
                        f"(joint limit reached: |theta1| beyond theta1_limit = {limit!r} rad, "
                        f"E = {E0!r} V)")
    x = np.array([theta, 0.0, tau])
    dx = plant.derivatives(x, E0)
    residual = float(np.max(np.abs(dx) / np.maximum(np.abs(x), 1.0)))
    if not residual <= RESIDUAL_TOLERANCE:
        raise UserError(f"{what}: no equilibrium: at theta1 = {theta!r} rad, tau_a = "
                        f"{tau!r} N.m the FMU's derivatives are {dx.tolist()} (max |dx/dt| / "
                        f"max(|x|, 1) = {residual:.3g} 1/s > {RESIDUAL_TOLERANCE:g})")
    return x


def _first_root(f: Callable[[float], float], start: float, limit: float) -> float | None:
    """The first root of f from `start` in the direction of f(start)'s sign, within
    [-limit, limit] (UNBOUNDED_REACH for an infinite limit): a change of sign over a cell
    of SCAN_CELL, then brentq there; None when f keeps its sign to the end."""
    f0 = f(start)
    if f0 == 0.0:
        return start
    reach = limit if math.isfinite(limit) else UNBOUNDED_REACH
    end = math.copysign(reach, f0)
    cells = max(1, math.ceil(abs(end - start) / SCAN_CELL))
    a, fa = start, f0
    for b in np.linspace(start, end, cells + 1)[1:]:
        fb = f(float(b))
        if fb == 0.0:
            return float(b)
        if (fb < 0.0) != (fa < 0.0):
            # xtol far below a float's spacing: rtol (4 eps, scipy's least) decides, and
            # a root at 0 is found to 1e-20 rad
            return float(scipy.optimize.brentq(f, min(a, b), max(a, b), xtol=1e-20,
                                               rtol=4.0 * np.finfo(float).eps, maxiter=400))
        a, fa = float(b), fb
    return None


def _settled(plant: PlantFmu, E0: float, what: str) -> np.ndarray:
    from fmpy.fmi1 import FMICallException

    x = plant.state()
    for _ in range(int(SETTLE_TIME / SETTLE_STEP)):
        try:
            nxt = plant.step(E0, SETTLE_STEP)
        except FMICallException:
            said = plant.slave.messages(1).splitlines()
            raise UserError(f"{what}: the co-simulation plant held at it stopped "
                            f"at t = {plant.t:g} s before it came to rest"
                            + (f" ({said[-1]})" if said else "")) from None
        scale = np.maximum(np.abs(nxt), 1e-3)
        if np.all(np.abs(nxt - x) <= 1e-13 * scale):
            return nxt
        if not np.all(np.isfinite(nxt)):
            break
        x = nxt
    raise UserError(f"{what}: the co-simulation plant held at it did not come "
                    f"to rest within {SETTLE_TIME:g} s (no stable equilibrium there)")


def place(plant: PlantFmu, point: OperatingPoint, voltages: Sequence[float], h: float) -> None:
    """Put the plant in the state of `point`: Model Exchange: set its states; co-simulation:
    replay `voltages` (the co-simulation's held inputs, one per step of h from t = 0), then
    check that the state reached is the point's (to 1e-9 of its scale: the same FMU driven
    the same way; UserError otherwise)."""
    if plant.me:
        plant.derivatives(point.x, point.E)
        return
    for E in voltages:
        plant.step(E, h)
    x = plant.state()
    target = np.array(point.x)
    if not np.allclose(x, target, rtol=1e-9, atol=1e-12):
        raise UserError(f"the plant replayed alone with the co-simulation's voltages reaches "
                        f"x = {x.tolist()} at t = {plant.t:g} s, not the co-simulation's "
                        f"{target.tolist()}")


# --- the plant's linearization ------------------------------------------------------------


def linearize(plant: PlantFmu, point: OperatingPoint, method: str = "auto",
              probe: float = PROBE_STEP) -> PlantLinearization:
    """A, B, C, D of the plant at `point` (the plant in that state): by directional
    derivatives when its Model Exchange interface offers them (method "auto" or
    "directional"), else by central differences of its derivatives, else (co-simulation
    only, or "step-map") from its step map over `probe` seconds."""
    if method in ("auto", "directional") and plant.me and plant.directional:
        A, B, C, D = _directional(plant, point)
        words = ("directional derivatives of the Model Exchange FMU "
                 f"(fmi{3 if plant.fmi3 else 2}GetDirectionalDerivative)")
    elif method == "directional":
        word = "providesDirectionalDerivatives" if plant.fmi3 else "providesDirectionalDerivative"
        raise UserError(f"{plant.slave.filename}: method directional: the modelDescription "
                        f"does not declare {word}")
    elif plant.me:
        A, B, C, D = _differences(plant, point)
        words = ("central differences of the Model Exchange FMU's derivatives "
                 "(SetContinuousStates and SetReal at x +- dx, E +- dE; dx = 1e-6 of each "
                 "state's scale, at least 1e-6)")
    else:
        return _step_map(plant, point, probe)
    return PlantLinearization(A, B, C, D, plant.states, plant.outputs, words, point)


def _directional(plant: PlantFmu, point: OperatingPoint) -> tuple[np.ndarray, ...]:
    plant.derivatives(point.x, point.E)
    fmu = plant.slave.fmu
    unknowns = plant.derivative_vrs + plant.vrs(plant.outputs)
    n = len(plant.states)
    columns = []
    for known in plant.vrs([*plant.states, INPUT]):
        columns.append(fmu.getDirectionalDerivative(unknowns, [known], [1.0]))
    J = np.array(columns).T
    return J[:n, :n], J[:n, n], J[n:, :n], J[n:, n]


def _scale(values: Sequence[float]) -> np.ndarray:
    """Difference steps: 1e-6 of each value's size, at least 1e-6 (central differences:
    truncation ~ f''' dx^2, rounding ~ eps |f| / dx, both below 1e-9 relative here)."""
    return 1e-6 * np.maximum(np.abs(np.asarray(values, dtype=float)), 1.0)


def _differences(plant: PlantFmu, point: OperatingPoint) -> tuple[np.ndarray, ...]:
    x0 = np.array(point.x)
    n = len(x0)
    z0 = np.append(x0, point.E)

    def at(z: np.ndarray) -> np.ndarray:
        dx = plant.derivatives(z[:n], z[n])
        return np.concatenate([dx, plant.get(plant.outputs)])

    steps = _scale(z0)
    columns = []
    for i, dz in enumerate(steps):
        e = np.zeros(n + 1)
        e[i] = dz
        columns.append((at(z0 + e) - at(z0 - e)) / (2.0 * dz))
    plant.derivatives(x0, point.E)
    J = np.array(columns).T
    return J[:n, :n], J[:n, n], J[n:, :n], J[n:, n]


def _step_map(plant: PlantFmu, point: OperatingPoint, probe: float) -> PlantLinearization:
    """The co-simulation plant's step map over `probe`, from its Markov parameters."""
    saved = plant.saved()
    dE = 1e-6 * max(abs(point.E), 1.0)  # V
    n = len(plant.states)
    runs = []
    for sign in (1.0, -1.0):
        plant.restore(saved)
        xs, ys = [], []
        for k in range(n + 1):
            xs.append(plant.step(point.E + (sign * dE if k == 0 else 0.0), probe))
            ys.append(plant.get(plant.outputs))
        runs.append((np.array(xs).T, np.array(ys).T))
    plant.restore(saved)
    y_now = [plant.get(plant.outputs)]
    plant.set([INPUT], [point.E + dE])
    y_now.append(plant.get(plant.outputs))
    plant.set([INPUT], [point.E])
    D = (y_now[1] - y_now[0]) / dE
    markov = (runs[0][0] - runs[1][0]) / (2.0 * dE)  # columns Gamma, Phi Gamma, ...
    out_markov = (runs[0][1] - runs[1][1]) / (2.0 * dE)  # the first read with E0 +- dE set
    out_markov[:, 0] -= D
    K0 = markov[:, :n]
    Phi = markov[:, 1:] @ np.linalg.inv(K0)
    Gamma = markov[:, 0]
    C = out_markov[:, :n] @ np.linalg.inv(K0)
    A = np.real(scipy.linalg.logm(Phi)) / probe
    B = np.linalg.solve(_hold_integral(A, probe), Gamma)
    why = "--method step-map" if plant.slave.md.modelExchange else "it offers no Model Exchange"
    words = (f"step map of the co-simulation FMU ({why}): FMU state "
             f"get/set at the operating point, n + 1 doSteps of dt = {probe:g} s with E0 +- dE "
             "on the first, Phi from the Markov parameters, A = logm(Phi)/dt, "
             "B = (int_0^dt e^(As) ds)^-1 Gamma; states: its outputs "
             f"{', '.join(plant.states)}")
    return PlantLinearization(A, B, C, D, plant.states, plant.outputs, words, point,
                              (Phi, probe))


def _hold_integral(A: np.ndarray, h: float) -> np.ndarray:
    """int_0^h e^(As) ds, from the expm of the block matrix [[A h, I h], [0, 0]]."""
    n = len(A)
    M = np.zeros((2 * n, 2 * n))
    M[:n, :n] = A * h
    M[:n, n:] = np.eye(n) * h
    return scipy.linalg.expm(M)[:n, n:]


def zero_order_hold(lin: PlantLinearization, h: float) -> tuple[np.ndarray, np.ndarray]:
    """(Phi, Gamma) of the plant over one step h with E held: expm(A h) and
    int_0^h e^(As) ds B."""
    return scipy.linalg.expm(lin.A * h), _hold_integral(lin.A, h) @ lin.B


# --- the controller and the sampled loop --------------------------------------------------


@dataclass(frozen=True)
class ControllerGain:
    """dE/d(inputs) of the controller at the operating point, its law and Ts."""

    K: np.ndarray  # V per unit of each input
    inputs: tuple[str, ...]
    law: int
    Ts: float  # s
    E: float  # V, its output at the operating point
    method: str


def controller_gain(path: str | Path, point: OperatingPoint, law: int, h: float
                    ) -> ControllerGain:
    """The controller FMU's E against its inputs theta1, omega1, tau_a by central
    differences (1e-6 of each input's scale, at least 1e-6), at the point's state with the
    reference held at the point's through its external-reference inputs, law `law`, Ts = h
    and no voltage limit. UserError when E at the point differs after the differences (a
    controller with states of its own, which this does not linearize)."""
    slave = open_slave(str(path), "controller", None, "cs")
    try:
        c = FmuValues(slave)
        slave.set_start_values({"law": law, "reference": model.REFERENCE_EXTERNAL, "Ts": h,
                                "E_max": UNLIMITED})
        slave.setup_experiment(0.0, None)
        slave.enter_initialization_mode()
        slave.fmu.exitInitializationMode()
        slave.initialized = True
        c.set(REFERENCE_INPUTS, point.reference)
        y0 = np.array(point.x[:len(CONTROLLER_INPUTS)])

        def E_at(y: np.ndarray) -> float:
            c.set(CONTROLLER_INPUTS, y)
            return float(c.get([INPUT])[0])

        E0 = E_at(y0)
        K = []
        for i, dy in enumerate(_scale(y0)):
            e = np.zeros(len(y0))
            e[i] = dy
            K.append((E_at(y0 + e) - E_at(y0 - e)) / (2.0 * dy))
        again = E_at(y0)
    finally:
        slave.close()
    if again != E0:
        raise UserError(f"{path}: E at the operating point was {E0!r} V and is {again!r} V "
                        "after the differences: the controller has a state of its own")
    return ControllerGain(np.array(K), CONTROLLER_INPUTS, law, h, E0,
                          "central differences of the controller FMU's E (SetReal of its "
                          "inputs at y +- dy, GetReal of E; dy = 1e-6 of each input's scale, "
                          "at least 1e-6), reference held through its external-reference "
                          "inputs, no voltage limit")


def loop_matrix(lin: PlantLinearization, gain: ControllerGain, h: float) -> np.ndarray:
    """x_(k+1) = M x_k of the sampled loop at step h: Phi + Gamma K C, with C the rows of the
    plant's outputs the controller reads (the plant has no feedthrough: D = 0 there)."""
    Phi, Gamma = zero_order_hold(lin, h)
    rows = [lin.outputs.index(n) for n in gain.inputs]
    return Phi + np.outer(Gamma, gain.K @ lin.C[rows])


def loop_eigenvalues(lin: PlantLinearization, gain: ControllerGain, h: float) -> np.ndarray:
    """The sampled loop's eigenvalues z at step h, largest modulus first."""
    z = np.linalg.eigvals(loop_matrix(lin, gain, h))
    return z[np.argsort(-np.abs(z), kind="stable")]


def spectral_radius(lin: PlantLinearization, gain: ControllerGain, h: float) -> float:
    """max |z| of the sampled loop at step h."""
    return float(np.max(np.abs(np.linalg.eigvals(loop_matrix(lin, gain, h)))))


def stability_changes(lin: PlantLinearization, gain: ControllerGain, h_min: float,
                      h_max: float, points: int = 400) -> list[tuple[float, bool]]:
    """Where the sampled loop's spectral radius crosses 1 for h in [h_min, h_max]: each
    crossing found on a logarithmic grid of `points` steps, then bisected (to 1e-10 of h),
    as (h, stable above it). The gain is held as given (law 1 does not use Ts; for law 2,
    whose gain depends on Ts, the crossings are those of that one gain)."""
    hs = np.geomspace(h_min, h_max, points)
    radius = [spectral_radius(lin, gain, h) - 1.0 for h in hs]
    out = []
    for (a, ra), (b, rb) in zip(zip(hs, radius), zip(hs[1:], radius[1:])):
        if (ra < 0.0) != (rb < 0.0):
            h = bisect(lambda x: spectral_radius(lin, gain, x) - 1.0, a, b)
            out.append((h, rb < 0.0))
    return out


def bisect(f: Callable[[float], float], a: float, b: float, rtol: float = 1e-10) -> float:
    """The root of f in [a, b] (f(a), f(b) of opposite signs) by bisection, to rtol of b."""
    fa = f(a)
    while b - a > rtol * b:
        m = 0.5 * (a + b)
        fm = f(m)
        if (fm < 0.0) == (fa < 0.0):
            a, fa = m, fm
        else:
            b = m
    return 0.5 * (a + b)


def as_continuous(z: complex, h: float) -> complex:
    """The continuous-time eigenvalue [1/s] of a discrete one over h: ln(z)/h (principal
    branch: frequencies above the Nyquist pi/h fold back)."""
    return complex(np.log(complex(z)) / h)


# --- an operating point on a co-simulated scenario ----------------------------------------


def scenario_point(plant: str | Path, controller: str | Path, scenario: str, law: int,
                   T: float, h: float) -> tuple[OperatingPoint, list[float]]:
    """The state the co-simulated scenario (law, step h, the controller's Ts = h; law 1
    with no voltage limit, as `cosim run`) reaches at time T, the voltage held from T, the
    reference at T, and the voltages held over the steps before T (for `place`)."""
    from cosim.studies.scenarios import reference_settings, run_scenario

    columns = [f"plant.{n}" for n in (*STATE_OUTPUTS, INPUT)]
    run = run_scenario(plant, controller, scenario, law, h, T, None, echo=None,
                       e_max=UNLIMITED if law == model.LAW_PAPER else None,
                       extra_start_values={"controller": {"Ts": h}}, record=columns)
    result = run.result
    if result.status != "ok":
        raise UserError(f"--at {T:g}: the co-simulated {scenario} with law {law} at "
                        f"{h:g} s stopped before it ({result.status}): {result.message}")
    rows = np.asarray(result.recorder.data)
    last = rows[-1]
    x = tuple(float(last[c]) for c in columns[:3])
    ref = model.reference(reference_settings(scenario), T, model.Reference(0.0, 0.0, 0.0, 0.0))
    words = f"{scenario}, law {law}, co-simulated at {h:g} s to t = {T:g} s"
    point = OperatingPoint(x, float(last[columns[3]]), tuple(ref), words, T)
    return point, [float(E) for E in rows[columns[3]][:-1]]
