"""Property-based tests over physically valid parameters: the plant's power balance and
the paper's Lyapunov derivative along the continuous closed loop."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from fmu_src import model


def _in(lo: float, hi: float):
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False)


@st.composite
def parameters(draw):
    Kt = draw(_in(0.01, 0.1))
    return model.FingerParameters(
        m1=draw(_in(0.01, 0.2)), m2=draw(_in(0.01, 0.2)), l1=draw(_in(0.02, 0.1)),
        l2=draw(_in(0.02, 0.1)), r1=draw(_in(0.005, 0.02)), r2=draw(_in(0.005, 0.02)),
        ra=draw(_in(0.005, 0.02)), J=draw(_in(1e-5, 1e-3)), B=draw(_in(1e-3, 0.1)),
        m_slider=draw(_in(0.005, 0.05)), k_s1=draw(_in(0.0, 0.2)), k_s2=draw(_in(0.0, 0.2)),
        g=draw(st.sampled_from([0.0, 9.81])), L=draw(_in(1e-4, 1e-2)), Ra=draw(_in(0.5, 10.0)),
        Kt=Kt, Kb=Kt,  # an ideal motor: Kb = Kt in SI units, so the motor conserves energy
    )


@pytest.mark.slow  # 40 random states, each integrated with DOP853
@settings(max_examples=40, deadline=None, derandomize=True)
@given(p=parameters(), th=_in(-1.2, 1.2), w=_in(-3.0, 3.0), tau=_in(-0.2, 0.2),
       E=_in(-24.0, 24.0))
def test_power_balance_over_a_step(p, th, w, tau, E):
    """Stored-energy change over one held-voltage step equals the electrical input minus
    resistive and viscous losses (integrated by DOP853)."""
    rm = model.ReducedModel(p)
    h = 0.01  # s
    x1 = model.HeldVoltageIntegrator(rm).step((th, w, tau), E, h)
    dstored = rm.stored_energy(*x1) - rm.stored_energy(th, w, tau)

    def rhs(_t, y):
        i = y[2] / p.Kt  # A
        losses = p.Ra * i * i + p.B * (y[1] / rm.n) ** 2  # W
        return [*rm.rhs(y[:3], E), rm.power_balance(y[1], y[2], E), abs(E * i) + losses]

    sol = solve_ivp(rhs, (0.0, h), [th, w, tau, 0.0, 0.0], method="DOP853", rtol=1e-12,
                    atol=1e-15)
    work, flow = sol.y[3, -1], sol.y[4, -1]
    # Relative to the energy that flowed in the step (input, losses, stored change):
    # along the tight DOP853 trajectory the balance holds to its tolerance, ...
    dstored_ref = rm.stored_energy(*sol.y[:3, -1]) - rm.stored_energy(th, w, tau)
    assert abs(dstored_ref - work) <= 1e-8 * (flow + abs(work)) + 1e-15
    # ... and at the end of the plant's fixed-step integrator within its accuracy over
    # this wide parameter range: the worst corner seen is 3.5e-4 of the flow (J = 1e-5
    # kg.m^2, L = 7.8 mH, theta1 = 1 rad: a mechanical mode fast against the 5 ms substep;
    # there the error falls as h^4 with the substep, 16 times per halving: an integration
    # error, not a leak), so the bound is 1e-3.
    assert abs(dstored - work) <= 1e-3 * (flow + abs(work)) + 1e-15


@settings(max_examples=60, deadline=None)
@given(p=parameters(), th=_in(-1.0, 1.0), w=_in(-2.0, 2.0), tau=_in(-0.2, 0.2),
       t=_in(0.0, 10.0), lam=_in(0.5, 10.0), k1=_in(1.0, 50.0), k2=_in(1.0, 80.0))
def test_lyapunov_derivative_is_negative_along_the_continuous_loop(p, th, w, tau, t, lam, k1, k2):
    """V = (s^2 + eta^2)/2 with the paper's law (31) in the loop: dV/dt = -k1 s^2 - k2 eta^2.

    ds/dt and deta/dt come from the plant's own right-hand side driven by the law's
    voltage, not from the law's algebra, so a wrong dx3d or a wrong sign shows here.
    """
    rm = model.ReducedModel(p)
    gains = model.ControllerGains(lam=lam, k1=k1, k2=k2, E_max=1e12)
    refset = model.ReferenceSettings(kind=model.REFERENCE_CUBIC)
    none = model.Reference(0.0, 0.0, 0.0, 0.0)
    x = (th, w, tau)
    ref = model.reference(refset, t, none)
    bt = model.backstepping_terms(rm, gains, x, ref)
    E = model.paper_law(rm, gains, bt, x)
    dth, dw, dtau = rm.rhs(x, E)
    ds = (dw - ref.ddtheta) + lam * (dth - ref.dtheta)
    deta = dtau - bt.dx3d
    dV = bt.s * ds + bt.eta * deta
    expected = -k1 * bt.s**2 - k2 * bt.eta**2
    scale = abs(bt.s * ds) + abs(bt.eta * deta) + abs(expected)
    assert abs(dV - expected) <= 1e-7 * scale + 1e-14
    if abs(bt.s) > 1e-9 or abs(bt.eta) > 1e-9:
        assert dV < 0.0
    assert math.isfinite(E)
