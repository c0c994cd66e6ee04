"""Pure model of the constrained tendon-driven finger, its DC motor and the controllers.

This module is the one home of every equation: the reduced finger dynamics (general
form with r1 != ra), the motor, the tendon tension, the static equilibrium, the
references, the paper's backstepping law (eq. 31) with its analytic derivatives, and
the sampled-data law for a held voltage. It imports nothing but the standard library,
so that it can run inside any FMU host, and it works in plain floats on the hot path.
Used by the plant FMU, the controller FMU and the monolithic reference alike.
fmu_src/native/finger_model.c mirrors it operation for operation (keep them in step).

State of the reduced plant: x1 = theta1 [rad], x2 = omega1 [rad/s], x3 = tau_a [N.m].
"""

from __future__ import annotations

import cmath
import math
from dataclasses import dataclass, field, fields
from enum import IntEnum
from typing import NamedTuple

# --- codes and bounds: the one registry of what a parameter may be ----------------------

# The words of a value check, as str.format templates: the FMUs' messages (fmu_src.contract
# MESSAGES) and the native FMUs' config.h (cosim/build/cheader.py) take them from here.
CHECK_WORDS: dict[str, str] = {
    "parameter_value": "parameter {name} = {value!r} {problem}",
    "unknown_code": "is not a known code ({codes})",
    "not_finite": "is not finite",
    "above": "must be > {bound:g}",
    "at_least": "must be >= {bound:g}",
    "at_most": "must be <= {bound:g}",
}


class Law(IntEnum):
    """Codes of parameter `law`."""

    PAPER = 1
    SAMPLED = 2


class ReferenceKind(IntEnum):
    """Codes of parameter `reference`."""

    EXTERNAL = 0
    STEP = 1
    CUBIC = 2


# What each code means, per registry (IntEnum members of two registries compare equal)
CODE_TEXT: dict[type[IntEnum], dict[int, str]] = {
    Law: {
        Law.PAPER: "the paper's eq. (31)",
        Law.SAMPLED: "sampled-data backstepping for a held voltage",
    },
    ReferenceKind: {
        ReferenceKind.EXTERNAL: "external inputs",
        ReferenceKind.STEP: "step",
        ReferenceKind.CUBIC: "cubic polynomial",
    },
}

LAW_PAPER = Law.PAPER
LAW_SAMPLED = Law.SAMPLED
REFERENCE_EXTERNAL = ReferenceKind.EXTERNAL
REFERENCE_STEP = ReferenceKind.STEP
REFERENCE_CUBIC = ReferenceKind.CUBIC


def describe_codes(codes: type[IntEnum]) -> str:
    """'1 = ..., 2 = ...' for a code registry."""
    return ", ".join(f"{int(c)} = {CODE_TEXT[codes][c]}" for c in codes)


def code_of(codes: type[IntEnum], name: str, value: int) -> IntEnum:
    """The member of codes with that value, or ValueError naming the parameter and value."""
    try:
        return codes(value)
    except ValueError:
        problem = CHECK_WORDS["unknown_code"].format(codes=describe_codes(codes))
        raise ValueError(
            CHECK_WORDS["parameter_value"].format(name=name, value=value, problem=problem)
        ) from None


@dataclass(frozen=True)
class Bound:
    """What values a Real parameter or input may take.

    Finite unless allow_inf (+inf only); at least `lower` (strictly above it when
    lower_strict); at most `upper`. None: no bound on that side.
    """

    lower: float | None = None
    upper: float | None = None
    lower_strict: bool = False
    allow_inf: bool = False

    def violation(self, value: float) -> str | None:
        """What is wrong with value ('must be > 0', 'is not finite'), or None."""
        if math.isnan(value) or (math.isinf(value) and not (self.allow_inf and value > 0.0)):
            if not (math.isinf(value) and self.lower is not None and value < 0.0):
                return CHECK_WORDS["not_finite"]
        if self.lower is not None:
            if self.lower_strict and not value > self.lower:
                return CHECK_WORDS["above"].format(bound=self.lower)
            if not self.lower_strict and not value >= self.lower:
                return CHECK_WORDS["at_least"].format(bound=self.lower)
        if self.upper is not None and not value <= self.upper:
            return CHECK_WORDS["at_most"].format(bound=self.upper)
        return None

    def text(self) -> str:
        """The rule in words, for descriptions: '> 0', '>= 0', 'finite'."""
        parts = []
        if self.lower is not None:
            parts.append(f"{'>' if self.lower_strict else '>='} {self.lower:g}")
        if self.upper is not None:
            parts.append(f"<= {self.upper:g}")
        if not parts:
            return "finite"
        return " and ".join(parts) + (", inf allowed" if self.allow_inf else "")


FINITE = Bound()
POSITIVE = Bound(lower=0.0, lower_strict=True)
NON_NEGATIVE = Bound(lower=0.0)


def check_value(name: str, value: float, bound: Bound) -> None:
    """ValueError 'parameter NAME = VALUE must be ...' when value breaks bound."""
    problem = bound.violation(value)
    if problem is not None:
        raise ValueError(CHECK_WORDS["parameter_value"].format(name=name, value=value,
                                                               problem=problem))


def _param(default: float, bound: Bound, name: str | None = None):
    """A dataclass field with its bound (and its FMI name where it differs)."""
    meta = {"bound": bound} if name is None else {"bound": bound, "fmi_name": name}
    return field(default=default, metadata=meta)


def fmi_name(f) -> str:
    """FMI variable name of a parameter dataclass field."""
    return f.metadata.get("fmi_name", f.name)


def _validate(obj) -> None:
    for f in fields(obj):
        bound = f.metadata.get("bound")
        if bound is not None:
            check_value(fmi_name(f), getattr(obj, f.name), bound)


@dataclass(frozen=True)
class FingerParameters:
    """Finger, slider and DC-motor parameters (defaults: docs/model.md, Parameters), each with its bound.

    Zero is valid for the springs, the damping and the slider mass; g may have either
    sign (gravity along -y or +y of the finger plane) or be zero.
    """

    m1: float = _param(0.050, POSITIVE)  # kg, proximal link mass
    m2: float = _param(0.040, POSITIVE)  # kg, distal link mass
    l1: float = _param(0.060, POSITIVE)  # m, proximal link length
    l2: float = _param(0.040, POSITIVE)  # m, distal link length
    r1: float = _param(0.010, POSITIVE)  # m, proximal joint pulley radius
    r2: float = _param(0.008, POSITIVE)  # m, distal joint pulley radius
    ra: float = _param(0.010, POSITIVE)  # m, motor pulley radius
    J: float = _param(1.5e-4, POSITIVE)  # kg.m^2, motor rotor inertia
    B: float = _param(0.03, NON_NEGATIVE)  # N.m.s/rad, motor viscous damping
    m_slider: float = _param(0.020, NON_NEGATIVE)  # kg, slider mass
    k_s1: float = _param(0.05, NON_NEGATIVE)  # N.m/rad, proximal joint spring
    k_s2: float = _param(0.03, NON_NEGATIVE)  # N.m/rad, distal joint spring
    g: float = _param(9.81, FINITE)  # m/s^2, gravity along -y in the finger plane
    L: float = _param(0.5e-3, POSITIVE)  # H, armature inductance
    Ra: float = _param(2.0, POSITIVE)  # Ohm, armature resistance
    Kt: float = _param(0.025, POSITIVE)  # N.m/A, torque constant
    Kb: float = _param(0.025, POSITIVE)  # V.s/rad, back-EMF constant

    def validate(self) -> None:
        """Raise ValueError naming the first parameter outside its bound."""
        _validate(self)


@dataclass(frozen=True)
class ControllerGains:
    """Backstepping gains (paper values) and the sampled-data settings."""

    lam: float = _param(3.4, POSITIVE, "lambda")  # 1/s, slope lambda in s = de/dt + lambda*e
    k1: float = _param(28.0, POSITIVE)  # 1/s, decay rate of s
    k2: float = _param(40.0, POSITIVE)  # 1/s, decay rate of eta (law 1)
    Ts: float = _param(0.01, POSITIVE)  # s, sampling period the held voltage is designed for
    E_max: float = _param(24.0, POSITIVE)  # V, voltage limit

    def validate(self) -> None:
        """Raise ValueError naming the first gain outside its bound."""
        _validate(self)


@dataclass(frozen=True)
class ReferenceSettings:
    """Which reference the controller follows, and its shape parameters."""

    kind: int = field(default=ReferenceKind.STEP, metadata={"fmi_name": "reference"})
    step_amplitude: float = _param(math.radians(60.0), FINITE)  # rad
    step_time: float = _param(0.0, FINITE)  # s
    cubic_a2: float = _param(0.0314, FINITE)  # rad/s^2, theta1_d = a2*t^2 + a3*t^3
    cubic_a3: float = _param(-0.0021, FINITE)  # rad/s^3

    def validate(self) -> None:
        """Raise ValueError for an unknown reference code or a non-finite shape parameter."""
        code_of(ReferenceKind, "reference", self.kind)
        _validate(self)


class Reference(NamedTuple):
    """Desired proximal angle and its first three time derivatives."""

    theta: float  # rad
    dtheta: float  # rad/s
    ddtheta: float  # rad/s^2
    dddtheta: float  # rad/s^3


# The model's results are named tuples. On the stepping path they are made by tuple.__new__
# directly (a C call), not by the generated __new__ (a Python call, which would cost more
# than some of the short functions that make them), and the functions called most there
# (_inertia_and_bias, _terms) give plain tuples, which unpack faster.
_new = tuple.__new__


# --- the finger: two-link Euler-Lagrange terms --------------------------------------------


class LinkInertia(NamedTuple):
    """The symmetric 2x2 inertia matrix of the two links [kg.m^2]."""

    M11: float
    M12: float
    M22: float


class JointTorques(NamedTuple):
    """A torque at each joint [N.m]."""

    joint1: float
    joint2: float


class LinkTerms(NamedTuple):
    """The unreduced two-link terms: M(theta), C(theta, dtheta)*dtheta and G(theta)."""

    M: LinkInertia
    Cw: JointTorques
    G: JointTorques


def link_terms(
    p: FingerParameters, th1: float, th2: float, w1: float, w2: float
) -> LinkTerms:
    """Full two-link M (3 entries), C*dtheta (2) and G (2) for the conventions (docs/model.md, Conventions).

    Not used on the stepping path (ReducedModel holds the reduced closed form); kept as
    the unreduced statement of the finger that the tests check against a Lagrangian.
    """
    c1 = p.l1 / 2.0  # m, centre of mass of link 1
    c2 = p.l2 / 2.0  # m, centre of mass of link 2
    I1 = p.m1 * p.l1**2 / 12.0  # kg.m^2, link 1 about its centre
    I2 = p.m2 * p.l2**2 / 12.0  # kg.m^2, link 2 about its centre
    h = p.m2 * p.l1 * c2  # kg.m^2, coupling coefficient
    # Inertia matrix
    M11 = p.m1 * c1**2 + I1 + p.m2 * (p.l1**2 + c2**2 + 2.0 * p.l1 * c2 * math.cos(th2)) + I2
    M12 = p.m2 * (c2**2 + p.l1 * c2 * math.cos(th2)) + I2  # kg.m^2
    M22 = p.m2 * c2**2 + I2  # kg.m^2
    # Centripetal and Coriolis torques C(theta, dtheta)*dtheta
    Cw1 = -h * math.sin(th2) * (2.0 * w1 * w2 + w2**2)  # N.m
    Cw2 = h * math.sin(th2) * w1**2  # N.m
    # Gravity torques, gravity along -y, angles from the x axis
    G1 = (p.m1 * c1 + p.m2 * p.l1) * p.g * math.cos(th1) + p.m2 * c2 * p.g * math.cos(th1 + th2)
    G2 = p.m2 * c2 * p.g * math.cos(th1 + th2)  # N.m
    return LinkTerms(LinkInertia(M11, M12, M22), JointTorques(Cw1, Cw2), JointTorques(G1, G2))


# --- the reduced plant (docs/model.md, Reduced model; general form) -----------------------


class InertiaAndBias(NamedTuple):
    """The reduced equation M'' th'' + Phi = tau_a at one (theta1, omega1)."""

    M: float  # kg.m^2, M''
    Phi: float  # N.m, C''w + G'' + K''


class Terms(NamedTuple):
    """M'', Phi and their partial derivatives at one (theta1, omega1), analytic."""

    M: float  # kg.m^2, M''
    dM: float  # kg.m^2/rad, dM''/dtheta1
    Phi: float  # N.m
    dPhi_dth: float  # N.m/rad
    dPhi_dw: float  # N.m.s/rad


class ReducedModel:
    """Reduced finger + slider + motor: M''(th) th'' + Phi(th, w) = tau_a, and eq. (17).

    Phi = C''(th, w)*w + G''(th) + K''(th). With rho = r1/r2, theta2 = rho*theta1 and
    n = ra/r1, the finger terms of D^T M D etc. are, in closed form,
      M'  = A0 + A1*cos(rho*th)                  (A1 = 2*m2*l1*c2*(1 + rho))
      C'w = 1/2 * dM'/dth * w^2                  (Christoffel term of a 1-DOF system)
      G'  = ga*cos(th) + gb*cos((1 + rho)*th)
      K'  = ks*th                                (ks = k_s1 + rho^2*k_s2)
    and eq. (13) in general form adds the motor and slider reflected through r1/ra.
    The constants are computed once here so the per-step path is plain float math.
    """

    def __init__(self, p: FingerParameters) -> None:
        self.p = p
        rho = p.r1 / p.r2  # -, theta2/theta1 (eq. 5)
        c1 = p.l1 / 2.0  # m, centre of mass of link 1
        c2 = p.l2 / 2.0  # m, centre of mass of link 2
        I1 = p.m1 * p.l1**2 / 12.0  # kg.m^2
        I2 = p.m2 * p.l2**2 / 12.0  # kg.m^2
        self.rho = rho
        self.n = p.ra / p.r1  # -, finger torque to motor torque scaling
        # Reduced finger inertia M' = D^T M D = M11 + 2*rho*M12 + rho^2*M22
        self.A0 = (
            p.m1 * c1**2 + I1 + p.m2 * (p.l1**2 + c2**2) + I2  # kg.m^2, M11 without cos
            + 2.0 * rho * (p.m2 * c2**2 + I2)  # kg.m^2, 2*rho*M12 without cos
            + rho**2 * (p.m2 * c2**2 + I2)  # kg.m^2, rho^2*M22
        )
        self.A1 = 2.0 * p.m2 * p.l1 * c2 * (1.0 + rho)  # kg.m^2, cos(theta2) part
        # Reduced gravity G' = G1 + rho*G2
        self.ga = (p.m1 * c1 + p.m2 * p.l1) * p.g  # N.m, cos(theta1) part
        self.gb = (1.0 + rho) * p.m2 * c2 * p.g  # N.m, cos(theta1 + theta2) part
        # Reduced spring K' = (D^T K D)*theta1
        self.ks = p.k_s1 + rho**2 * p.k_s2  # N.m/rad
        # Motor rotor + slider, reflected to theta1 (phi = theta1*r1/ra)
        self.Jm = (p.J + p.m_slider * p.ra**2) / self.n  # kg.m^2
        self.Bm = p.B / self.n  # N.m.s/rad
        # Motor electrical equation (17): tau' = -a*tau - b*w + c*E
        self.a = p.Ra / p.L  # 1/s
        self.b = p.Kt * p.Kb * (p.r1 / p.ra) / p.L  # N.m/rad, back-EMF term of tau'
        self.c = p.Kt / p.L  # N.m/(V.s)
        # Products of the constants above, in the order the terms below multiply them
        # (each term then makes the same roundings with one multiplication fewer)
        self.rho1 = 1.0 + rho  # -, (theta1 + theta2)/theta1
        self.Cw0 = -0.5 * rho * self.A1  # kg.m^2, C'w = Cw0*sin(rho*th)*w^2
        self.dM0 = -rho * self.A1  # kg.m^2/rad, dM'/dth = dM0*sin(rho*th)
        self.ddM0 = -rho * rho * self.A1  # kg.m^2/rad^2, d2M'/dth2 = ddM0*cos(rho*th)
        self.dgb = self.rho1 * self.gb  # N.m, cos((1 + rho)*th) part of -dG'/dth
        # The last _terms and the float objects it was made from: the controller asks for
        # the terms of one state twice (its law, its predictions' linear part); identity,
        # not equality, so that a cached result is only ever the one of the very same bits
        self._terms_of: tuple = (None, None, None)

    def inertia_and_bias(self, th: float, w: float) -> InertiaAndBias:
        """(M'', Phi) at (theta1, omega1): the reduced equation M'' th'' + Phi = tau_a."""
        return _new(InertiaAndBias, self._inertia_and_bias(th, w))

    def _inertia_and_bias(self, th: float, w: float) -> tuple[float, float]:
        """inertia_and_bias as a plain tuple (M'', Phi), for the stepping path."""
        n = self.n
        rho = self.rho
        Mp = self.A0 + self.A1 * math.cos(rho * th)  # kg.m^2, M'
        Cw = self.Cw0 * math.sin(rho * th) * w * w  # N.m, C'(th, w)*w
        Gp = self.ga * math.cos(th) + self.gb * math.cos(self.rho1 * th)  # N.m, G'
        Kp = self.ks * th  # N.m, K'
        M = n * Mp + self.Jm  # kg.m^2, M''
        Phi = n * (Cw + Gp + Kp) + self.Bm * w  # N.m, C''w + G'' + K''
        return M, Phi

    def terms(self, th: float, w: float) -> Terms:
        """(M'', dM''/dth, Phi, dPhi/dth, dPhi/dw) at (theta1, omega1), analytic."""
        return _new(Terms, self._terms(th, w))

    def _terms(self, th: float, w: float) -> tuple[float, float, float, float, float]:
        """terms as a plain tuple, in the order of Terms, for the stepping path (a plain
        tuple unpacks faster than a named one)."""
        last_th, last_w, last = self._terms_of
        if th is last_th and w is last_w:
            return last
        M, Phi = self._inertia_and_bias(th, w)
        n = self.n
        rho = self.rho
        dMp = self.dM0 * math.sin(rho * th)  # kg.m^2/rad, dM'/dth
        ddMp = self.ddM0 * math.cos(rho * th)  # kg.m^2/rad^2
        dGp = (-self.ga * math.sin(th)
               - self.dgb * math.sin(self.rho1 * th))  # N.m/rad, dG'/dth
        dPhi_dth = n * (0.5 * ddMp * w * w + dGp + self.ks)  # N.m/rad
        dPhi_dw = n * dMp * w + self.Bm  # N.m.s/rad
        terms = (M, n * dMp, Phi, dPhi_dth, dPhi_dw)
        self._terms_of = (th, w, terms)
        return terms

    def acceleration(self, th: float, w: float, tau: float) -> float:
        """theta1'' [rad/s^2] from M'' th'' + Phi = tau_a."""
        M, Phi = self._inertia_and_bias(th, w)
        return (tau - Phi) / M

    def torque_rate(self, w: float, tau: float, E: float) -> float:
        """d tau_a/dt [N.m/s], eq. (17): (L/Kt) tau' + (Ra/Kt) tau + Kb (r1/ra) w = E."""
        return -self.a * tau - self.b * w + self.c * E

    def rhs(self, x: tuple, E: float) -> tuple:
        """Right-hand side of the state equations (18) with voltage E."""
        th, w, tau = x
        return (w, self.acceleration(th, w, tau), self.torque_rate(w, tau, E))

    def tendon_tension(self, th: float, w: float, tau: float) -> float:
        """f1 + f2 [N]; negative means the taut-tendon assumption is violated.

        Motor side of eq. (12): ra*(f1 + f2) = tau_a - (J + m*ra^2)*phi'' - B*phi',
        phi = (r1/ra)*theta1; equal to eq. (8) through the reduced dynamics.
        """
        # the acceleration from the state's terms, which the plant's next step starts from
        # (kept by _terms): the same M'' and Phi as acceleration's
        M, _, Phi, _, _ = self._terms(th, w)
        acc = (tau - Phi) / M  # rad/s^2
        motor_side = self.Jm * acc + self.Bm * w  # N.m at the motor shaft
        return (tau - motor_side) / self.p.ra

    def equilibrium_torque(self, th: float) -> float:
        """tau_a [N.m] that holds the finger at rest at theta1: G'' + K''."""
        return self.terms(th, 0.0).Phi

    def current(self, tau: float) -> float:
        """Armature current [A] for motor torque tau_a (eq. 16)."""
        return tau / self.p.Kt

    def stored_energy(self, th: float, w: float, tau: float) -> float:
        """Energy [J] stored in the plant: kinetic, spring, gravity and magnetic.

        Kinetic energy of finger, rotor and slider is 1/2*(r1/ra)*M''*w^2 (M'' is the
        inertia seen at the motor side scaled by ra/r1); gravity from the link centres of
        mass, angles from the x axis; magnetic 1/2*L*i^2.
        """
        p = self.p
        c1 = p.l1 / 2.0  # m
        c2 = p.l2 / 2.0  # m
        th2 = self.rho * th  # rad
        M = self.inertia_and_bias(th, 0.0).M  # kg.m^2, M''
        kinetic = 0.5 * M / self.n * w * w  # J
        spring = 0.5 * p.k_s1 * th * th + 0.5 * p.k_s2 * th2 * th2  # J
        gravity = p.g * (p.m1 * c1 * math.sin(th)
                         + p.m2 * (p.l1 * math.sin(th) + c2 * math.sin(th + th2)))  # J
        i = tau / p.Kt  # A
        magnetic = 0.5 * p.L * i * i  # J
        return kinetic + spring + gravity + magnetic

    def power_balance(self, w: float, tau: float, E: float) -> float:
        """Electrical input minus resistive and viscous losses [W]; equals dE_stored/dt.

        Exact when Kb = Kt (an ideal motor in SI units); otherwise the motor itself
        creates or destroys (Kb - Kt)*i*dphi of power.
        """
        p = self.p
        i = tau / p.Kt  # A
        dphi = w / self.n  # rad/s, motor speed (r1/ra)*w
        return E * i - p.Ra * i * i - p.B * dphi * dphi

    def voltage_for_torque(self, tau: float, w: float) -> float:
        """Steady-state voltage [V] for torque tau at speed w (eq. 17 with tau' = 0)."""
        return (self.p.Ra / self.p.Kt) * tau + self.p.Kb * (self.p.r1 / self.p.ra) * w


# --- fixed-step exponential integrator for the held-voltage step --------------------------

MAX_SUBSTEP = 5e-3  # s, longest inner step of the plant's integrator
MAX_SUBSTEPS = 10_000  # inner steps one communication step may take: bounds its run time
_SERIES_RADIUS = 0.1  # below |z|, phi functions by Taylor series (no cancellation)
_SERIES_TERMS = 10  # 0.1^10/10! < 1e-16


# The twelve ETDRK4 functions (Cox and Matthews 2002) of one step h, in this order: of the
# (omega1, tau_a) block J itself, e^(hJ), e^(hJ/2), Q = (h/2) phi1(hJ/2) and the stage
# weights A = h (phi1 - 3 phi2 + 4 phi3)(hJ), B = 2h (phi2 - 2 phi3)(hJ),
# C = h (4 phi3 - phi2)(hJ); then their divided differences g(J) = (f(J) - f(0)) J^-1, whose
# first row is the theta1 row of the 3x3 function (theta1' = omega1 is in the linear part
# too; the second row is not used).
ETD_FUNCTIONS = ("E", "H", "Q", "A", "B", "C", "gE", "gH", "gQ", "gA", "gB", "gC")

# The twelve functions of the block J, each by its four entries: E11 E12 E21 E22 for
# e^(hJ), ..., gC11 gC12 gC21 gC22. One flat named tuple: it is made twice per step.
EtdWeights = NamedTuple("EtdWeights", [(f"{name}{entry}", float) for name in ETD_FUNCTIONS
                                       for entry in ("11", "12", "21", "22")])


def _phi(z: float | complex, exp) -> tuple:
    """(e^z, phi1, phi2, phi3, phi4) of z, phi_k(z) = sum_j z^j/(j+k)!,
    phi_k = (phi_{k-1} - 1/(k-1)!)/z (a plain tuple: it is made eight times per step).

    exp is math.exp for real z (the usual case: real eigenvalues) or cmath.exp.
    """
    ez = exp(z)
    if abs(z) < _SERIES_RADIUS:
        p1 = p2 = p3 = p4 = 0.0
        term = 1.0  # z^j / j!
        for j in range(_SERIES_TERMS):
            d1 = j + 1.0
            d2 = d1 * (j + 2)
            d3 = d2 * (j + 3)
            p1 += term / d1
            p2 += term / d2
            p3 += term / d3
            p4 += term / (d3 * (j + 4))
            term *= z / d1
        return ez, p1, p2, p3, p4
    p1 = (ez - 1.0) / z
    p2 = (p1 - 1.0) / z
    p3 = (p2 - 0.5) / z
    p4 = (p3 - 1.0 / 6.0) / z
    return ez, p1, p2, p3, p4


def _etd_weights(z: float | complex, h: float, exp) -> tuple:
    """The twelve ETDRK4 functions of one eigenvalue lambda = z/h of the (omega1, tau_a)
    block, in the order of ETD_FUNCTIONS (a plain tuple: it is made four times per step):
    first those of lambda itself, then their divided differences (f(lambda) - f(0))/lambda.
    """
    ez, p1, p2, p3, p4 = _phi(z, exp)
    ehz, q1, q2, _, _ = _phi(0.5 * z, exp)
    return (
        ez,
        ehz,
        0.5 * h * q1,
        h * (p1 - 3.0 * p2 + 4.0 * p3),
        2.0 * h * (p2 - 2.0 * p3),
        h * (4.0 * p3 - p2),
        h * p1,
        0.5 * h * q1,
        0.25 * h * h * q2,
        h * h * (p2 - 3.0 * p3 + 4.0 * p4),
        2.0 * h * h * (p3 - 2.0 * p4),
        h * h * (4.0 * p4 - p3),
    )


def _matrix_functions(J11: float, J12: float, J21: float, J22: float, h: float) -> EtdWeights:
    """The ETDRK4 functions of the 2x2 block J, by entries.

    Sylvester's formula f(J) = alpha*J + beta*I with alpha, beta from the eigenvalues
    l1, l2; a (near) double eigenvalue is split symmetrically, which costs O(delta^2).
    """
    tr = J11 + J22
    det = J11 * J22 - J12 * J21
    disc = 0.25 * tr * tr - det
    real = disc >= 0.0
    root = math.sqrt(disc) if real else cmath.sqrt(disc)
    mean = 0.5 * tr
    scale = max(abs(mean), 1.0)
    if abs(root) < 1e-6 * scale:
        root = 1e-6 * scale
    l1 = mean + root
    l2 = mean - root
    d = l1 - l2
    exp = math.exp if real else cmath.exp
    pairs = zip(_etd_weights(h * l1, h, exp), _etd_weights(h * l2, h, exp))
    out: list[float] = []
    add = out.extend  # the four entries of each function, flat, in EtdWeights' order
    if real:
        for f1, f2 in pairs:
            alpha = (f1 - f2) / d
            beta = (f2 * l1 - f1 * l2) / d
            add((alpha * J11 + beta, alpha * J12, alpha * J21, alpha * J22 + beta))
        return _new(EtdWeights, out)
    for f1, f2 in pairs:
        alpha = (f1 - f2) / d
        beta = (f2 * l1 - f1 * l2) / d
        add(
            (
                (alpha * J11 + beta).real,
                (alpha * J12).real,
                (alpha * J21).real,
                (alpha * J22 + beta).real,
            )
        )
    return _new(EtdWeights, out)


class LinearPart(NamedTuple):
    """The linear part of a step from one state, with the model terms it was made from."""

    nsub: int  # substeps
    hs: float  # s, substep length
    J11: float  # 1/s
    J12: float  # 1/(kg.m^2)
    functions: EtdWeights  # of the substep
    M: float  # kg.m^2, M'' at the start
    Phi: float  # N.m, Phi at the start


class VoltageGain(NamedTuple):
    """What one volt more changes after one substep, of the linear part alone."""

    theta1: float  # rad/V
    omega1: float  # rad/(s.V)


class HeldVoltageIntegrator:
    """Integrates the reduced plant over one interval with the voltage E held constant.

    Method: exponential Runge-Kutta ETDRK4 (Cox and Matthews 2002) with a fixed number of
    substeps. Its linear part is the Jacobian of (theta1, omega1, tau_a)' in omega1 and
    tau_a at the interval's start: it holds the stiff electrical mode (Ra/L = 4000 1/s
    against a 10 ms step) and its coupling into the finger, and is integrated exactly;
    the rest (gravity, springs, Coriolis, the change of M'' along the step) goes through
    the fourth-order stages. Its accuracy, as tested: docs/model.md, "Accuracy".
    """

    def __init__(self, model: ReducedModel, max_substep: float = MAX_SUBSTEP) -> None:
        self.model = model
        self.max_substep = max_substep  # s
        # The linear part of the last step's start (law 2 predicts several voltages from one)
        self._last_start: tuple | None = None
        self._last_linear: LinearPart | None = None
        self._substeps_of = (math.nan, 0)  # the last h [s] and its substeps

    def substeps(self, h: float) -> int:
        """Number of inner steps for an interval of h seconds."""
        last_h, nsub = self._substeps_of
        if h == last_h:  # the same positive h (a NaN never equals)
            return nsub
        nsub = max(1, math.ceil(h / self.max_substep - 1e-9))
        self._substeps_of = (h, nsub)
        return nsub

    def _linear_part(self, x: tuple, h: float) -> LinearPart:
        """Substeps, substep length, J11, J12, the matrix functions, M'' and Phi for a step
        from x (kept for repeated steps from the same theta1, omega1 and h)."""
        if (x[0], x[1], h) == self._last_start:
            return self._last_linear
        m = self.model
        nsub = self.substeps(h)
        hs = h / nsub  # s
        M, _, Phi, _, dPhi_dw = m._terms(x[0], x[1])
        # Linear part: (w, tau)' = [[J11, J12], [J21, J22]] (w, tau) + (Nw, Nt), th' = w
        J11 = -dPhi_dw / M  # 1/s
        J12 = 1.0 / M  # 1/(kg.m^2)
        J21 = -m.b  # N.m/rad
        J22 = -m.a  # 1/s
        functions = _matrix_functions(J11, J12, J21, J22, hs)
        self._last_start = (x[0], x[1], h)
        self._last_linear = _new(LinearPart, (nsub, hs, J11, J12, functions, M, Phi))
        return self._last_linear

    def voltage_gain(self, x: tuple, h: float) -> VoltageGain:
        """(d theta1, d omega1)/dE [rad/V, rad/(s.V)] after one substep of h from x, of the
        linear part alone (leaves out how gravity and springs change with theta1 in the
        step; how much that is: docs/model.md, Accuracy). Only for h within one substep."""
        linear = self._linear_part(x, h)
        if linear.nsub != 1:
            raise ValueError(f"voltage_gain: h = {h!r} s is more than one substep")
        c = self.model.c
        f = linear.functions
        # the tau_a column (entry 12) of the weights of the constant forcing Nt = c*E
        return _new(VoltageGain, (c * (f.gA12 + 2.0 * f.gB12 + f.gC12), c * (f.A12 + 2.0 * f.B12 + f.C12)))

    def step(self, x: tuple, E: float, h: float) -> tuple:
        """State (theta1, omega1, tau_a) after h seconds from x with voltage E held."""
        m = self.model
        th, w, tau = x
        nsub, hs, J11, J12, functions, M0, Phi0 = self._linear_part(x, h)
        (
            E11, E12, E21, E22,
            H11, H12, H21, H22,
            Q11, Q12, Q21, Q22,
            A11, A12, A21, A22,
            B11, B12, B21, B22,
            C11, C12, C21, C22,
            gE1, gE2, _, _,
            gH1, gH2, _, _,
            gQ1, gQ2, _, _,
            gA1, gA2, _, _,
            gB1, gB2, _, _,
            gC1, gC2, _, _,
        ) = functions
        Nt = m.c * E  # N.m/s, remainder of the torque equation, which is linear otherwise
        acc = m.acceleration
        # Constant parts of the stage updates that only involve Nt
        qt1 = Q12 * Nt
        qt2 = Q22 * Nt
        gqt = gQ2 * Nt
        ft1 = (A12 + 2.0 * B12 + C12) * Nt
        ft2 = (A22 + 2.0 * B22 + C22) * Nt
        gft = (gA2 + 2.0 * gB2 + gC2) * Nt
        acc_start = (tau - Phi0) / M0  # rad/s^2, acceleration at x, from the linear part's terms
        for k in range(nsub):
            Hw = H11 * w + H12 * tau
            Ht = H21 * w + H22 * tau
            Hth = th + gH1 * w + gH2 * tau
            # stage a
            N1 = (acc_start if k == 0 else acc(th, w, tau)) - J11 * w - J12 * tau
            w_a = Hw + Q11 * N1 + qt1
            t_a = Ht + Q21 * N1 + qt2
            th_a = Hth + gQ1 * N1 + gqt
            # stage b
            N2 = acc(th_a, w_a, t_a) - J11 * w_a - J12 * t_a
            w_b = Hw + Q11 * N2 + qt1
            t_b = Ht + Q21 * N2 + qt2
            th_b = Hth + gQ1 * N2 + gqt
            # stage c
            N3 = acc(th_b, w_b, t_b) - J11 * w_b - J12 * t_b
            Nc = 2.0 * N3 - N1
            w_c = H11 * w_a + H12 * t_a + Q11 * Nc + qt1
            t_c = H21 * w_a + H22 * t_a + Q21 * Nc + qt2
            th_c = th_a + gH1 * w_a + gH2 * t_a + gQ1 * Nc + gqt
            # new state
            N4 = acc(th_c, w_c, t_c) - J11 * w_c - J12 * t_c
            N23 = N2 + N3
            th, w, tau = (
                th + gE1 * w + gE2 * tau + gA1 * N1 + gB1 * N23 + gC1 * N4 + gft,
                E11 * w + E12 * tau + A11 * N1 + B11 * N23 + C11 * N4 + ft1,
                E21 * w + E22 * tau + A21 * N1 + B21 * N23 + C21 * N4 + ft2,
            )
        return (th, w, tau)


# --- references ----------------------------------------------------------------------------


def reference(settings: ReferenceSettings, t: float, external: Reference) -> Reference:
    """Desired theta1 and derivatives at time t: external inputs, a step, or the cubic."""
    if settings.kind == REFERENCE_STEP:
        on = t >= settings.step_time - 1e-12 * max(1.0, abs(settings.step_time))
        return _new(Reference, (settings.step_amplitude if on else 0.0, 0.0, 0.0, 0.0))
    if settings.kind == REFERENCE_CUBIC:
        a2 = settings.cubic_a2  # rad/s^2
        a3 = settings.cubic_a3  # rad/s^3
        return _new(Reference, (
            a2 * t * t + a3 * t * t * t,
            2.0 * a2 * t + 3.0 * a3 * t * t,
            2.0 * a2 + 6.0 * a3 * t,
            6.0 * a3,
        ))
    return external


def reference_ahead(settings: ReferenceSettings, t: float, ref: Reference, dt: float) -> Reference:
    """The reference dt later: exact for step and cubic, Taylor from ref for external."""
    if settings.kind in (REFERENCE_STEP, REFERENCE_CUBIC):
        return reference(settings, t + dt, ref)
    th, d1, d2, d3 = ref
    return Reference(
        th + dt * (d1 + dt * (d2 / 2.0 + dt * d3 / 6.0)),
        d1 + dt * (d2 + dt * d3 / 2.0),
        d2 + dt * d3,
        d3,
    )


# --- backstepping control ------------------------------------------------------------------


class BacksteppingTerms(NamedTuple):
    """The paper's error variables and virtual control at one instant."""

    e: float  # rad, theta1 - theta1_d
    s: float  # rad/s, de/dt + lambda*e
    x3d: float  # N.m, virtual control (eq. 23)
    eta: float  # N.m, x3 - x3d
    dx3d: float  # N.m/s, time derivative of x3d along the state and the reference


def backstepping_terms(
    model: ReducedModel, gains: ControllerGains, x: tuple, ref: Reference
) -> BacksteppingTerms:
    """e, s, x3d (eq. 23), eta and the analytic dx3d/dt for state x and reference ref.

    x3d = M''*v + Phi with v = th1d'' - lambda*de - k1*s, i.e. eq. (23) with
    f = -Phi/M'' and g = 1/M''. Its derivative uses dx1 = x2, dx2 = (x3 - Phi)/M''.
    """
    th, w, tau = x
    lam = gains.lam
    k1 = gains.k1
    M, dM, Phi, dPhi_dth, dPhi_dw = model._terms(th, w)
    e = th - ref.theta  # rad
    de = w - ref.dtheta  # rad/s
    s = de + lam * e  # rad/s
    v = ref.ddtheta - lam * de - k1 * s  # rad/s^2, desired acceleration
    x3d = M * v + Phi  # N.m
    # Derivative along the trajectory
    dw = (tau - Phi) / M  # rad/s^2, measured-state acceleration
    dde = dw - ref.ddtheta  # rad/s^2
    ds = dde + lam * de  # rad/s^2
    dv = ref.dddtheta - lam * dde - k1 * ds  # rad/s^3
    dx3d = dM * w * v + M * dv + dPhi_dth * w + dPhi_dw * dw  # N.m/s
    return _new(BacksteppingTerms, (e, s, x3d, tau - x3d, dx3d))


def paper_law(model: ReducedModel, gains: ControllerGains, bt: BacksteppingTerms, x: tuple) -> float:
    """Voltage [V] of the paper's eq. (31), unlimited.

    E = (L/Kt)*((Ra/L)*x3 + (Kt*Kb*r1/(ra*L))*x2 + u),  u = dx3d - k2*eta - g*s, g = 1/M''.
    """
    p = model.p
    th, w, tau = x
    M = model.terms(th, w).M
    u = bt.dx3d - gains.k2 * bt.eta - bt.s / M  # N.m/s
    return (p.L / p.Kt) * ((p.Ra / p.L) * tau + model.b * w + u)


class SampledLaw:
    """Sampled-data backstepping for a voltage held over Ts (law 2).

    The error surface s = de/dt + lambda*e and its design dynamics ds/dt = -k1*s are the
    paper's. Sampled, that design asks s(t_k + Ts) = exp(-k1*Ts)*s(t_k) (the exact
    discretisation), with the torque following the virtual control inside the step.
    Because the electrical time constant L/Ra (0.25 ms) is far below Ts, the held voltage
    sets the torque over the whole step; the law picks the voltage whose ZOH response
    of the controller's own model (the plant's integrator, one substep) gives that s at
    the end of the step. s(E) is affine in E up to the change of gravity and
    Coriolis terms over one step: a first prediction from a quasi-static guess, a second
    one where the slope of the linear part puts the solution, and a secant step through
    the two. What that secant step misses is second order in both distances to the
    solution. When the linear part's slope was off by more than 0.3 % (states far from
    the quasi-static torque, fast motion over a long Ts that moves M''(theta1) within the
    step), a third prediction and a second secant step follow. The misses measured on the
    scenarios and on random states: docs/model.md, Accuracy.
    """

    def __init__(self, model: ReducedModel, gains: ControllerGains) -> None:
        self.model = model
        self.gains = gains
        # The plant's method with one substep over Ts: half the cost of two substeps, with
        # the scenarios' figures unchanged (docs/model.md, Accuracy).
        self.integrator = HeldVoltageIntegrator(model, max_substep=gains.Ts)
        self.decay = math.exp(-gains.k1 * gains.Ts)  # -, s(t_k+1)/s(t_k)

    def _s_after(self, x: tuple, E: float, ref_next: Reference) -> float:
        th, w, _ = self.integrator.step(x, E, self.gains.Ts)
        return (w - ref_next.dtheta) + self.gains.lam * (th - ref_next.theta)

    def voltage(self, x: tuple, bt: BacksteppingTerms, ref_next: Reference) -> float:
        """Held voltage [V] for state x, unlimited."""
        target = self.decay * bt.s  # rad/s
        E0 = self.model.voltage_for_torque(bt.x3d, x[1])  # V, quasi-static guess
        s0 = self._s_after(x, E0, ref_next)
        dth, dw = self.integrator.voltage_gain(x, self.gains.Ts)
        gain = dw + self.gains.lam * dth  # rad/s per V, linear part
        if not (gain > 0.0 and math.isfinite(gain) and math.isfinite(s0)):
            return E0
        E1 = E0 + (target - s0) / gain
        if abs(E1 - E0) <= 1e-12 * max(1.0, abs(E0)):
            return E1  # the guess is on target to rounding
        # Secant steps through the last two predictions: one when the linear part's slope
        # was within 0.3 % (the next voltage is then second-order close), else a second.
        Ea, sa, Eb = E0, s0, E1
        for _ in range(2):
            sb = self._s_after(x, Eb, ref_next)
            slope = (sb - sa) / (Eb - Ea)  # rad/s per V
            if not (slope > 0.0 and math.isfinite(slope)):
                return Eb
            E = Eb + (target - sb) / slope
            if abs(E - Eb) <= 3e-3 * abs(Eb - Ea):
                return E
            Ea, sa, Eb = Eb, sb, E
        return E


def demanded_voltage(
    law: Law, model: ReducedModel, gains: ControllerGains, sampled: SampledLaw, x: tuple,
    bt: BacksteppingTerms, settings: ReferenceSettings, t: float, ref: Reference,
) -> float:
    """The voltage [V] law asks for at time t, unlimited (law is a member of Law)."""
    if law == LAW_PAPER:  # the module's names: an enum class attribute is a slow lookup
        return paper_law(model, gains, bt, x)
    if law == LAW_SAMPLED:
        return sampled.voltage(x, bt, reference_ahead(settings, t, ref, gains.Ts))
    raise ValueError(f"law = {law!r} " + CHECK_WORDS["unknown_code"].format(codes=describe_codes(Law)))


def limit(E: float, E_max: float) -> float:
    """E clipped to [-E_max, E_max]."""
    return max(-E_max, min(E_max, E))
