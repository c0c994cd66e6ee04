"""The pure model against independent derivations: a sympy Lagrangian, finite
differences and a tight-tolerance scipy integration."""

from __future__ import annotations

import math
import random

import pytest
import sympy as sp
from scipy.integrate import solve_ivp

from fmu_src import model

# A geometry with r1 != ra, so the general form of eq. (13) is exercised.
ODD = model.FingerParameters(r1=0.012, r2=0.007, ra=0.009, m_slider=0.03, J=2e-4)


def _lagrangian(p: model.FingerParameters):
    """Kinetic energy T(q, dq) and potential V(q) of the two-link finger, symbolically."""
    q1, q2, dq1, dq2 = sp.symbols("q1 q2 dq1 dq2")
    m1, m2, l1, l2, g = (sp.nsimplify(v) for v in (p.m1, p.m2, p.l1, p.l2, p.g))
    c1, c2 = l1 / 2, l2 / 2
    I1, I2 = m1 * l1**2 / 12, m2 * l2**2 / 12
    # centre-of-mass positions, angles from the x axis, theta2 relative to link 1
    x1, y1 = c1 * sp.cos(q1), c1 * sp.sin(q1)
    x2 = l1 * sp.cos(q1) + c2 * sp.cos(q1 + q2)
    y2 = l1 * sp.sin(q1) + c2 * sp.sin(q1 + q2)

    def vel(f):
        return sp.diff(f, q1) * dq1 + sp.diff(f, q2) * dq2

    T = (m1 * (vel(x1) ** 2 + vel(y1) ** 2) / 2 + I1 * dq1**2 / 2
         + m2 * (vel(x2) ** 2 + vel(y2) ** 2) / 2 + I2 * (dq1 + dq2) ** 2 / 2)
    Vg = m1 * g * y1 + m2 * g * y2
    Vs = sp.nsimplify(p.k_s1) * q1**2 / 2 + sp.nsimplify(p.k_s2) * q2**2 / 2
    return (q1, q2, dq1, dq2), T, Vg, Vs


@pytest.mark.slow  # sympy
def test_two_link_terms_match_sympy_lagrangian():
    """M = d2T/ddq2, C*dq from Christoffel symbols, G = dVg/dq, against link_terms."""
    p = model.FingerParameters()
    (q1, q2, dq1, dq2), T, Vg, _ = _lagrangian(p)
    q, dq = (q1, q2), (dq1, dq2)
    M = sp.hessian(T, dq)
    C = [sum((sp.diff(M[i, j], q[k]) - sp.diff(M[j, k], q[i]) / 2) * dq[j] * dq[k]
             for j in range(2) for k in range(2)) for i in range(2)]
    G = [sp.diff(Vg, qi) for qi in q]
    f = sp.lambdify((q1, q2, dq1, dq2), [M[0, 0], M[0, 1], M[1, 1], *C, *G])
    rng = random.Random(3)
    for _ in range(20):
        args = (rng.uniform(-2, 2), rng.uniform(-2, 2), rng.uniform(-3, 3), rng.uniform(-3, 3))
        (M11, M12, M22), (C1, C2), (G1, G2) = model.link_terms(p, *args)
        ref = f(*args)
        assert [M11, M12, M22, C1, C2, G1, G2] == pytest.approx(ref, rel=1e-12, abs=1e-15)


@pytest.mark.slow  # sympy
@pytest.mark.parametrize("p", [model.FingerParameters(), ODD], ids=["r1=ra", "r1!=ra"])
def test_reduced_dynamics_match_constrained_lagrangian(p):
    """The constrained Lagrangian with rotor and slider, scaled by ra/r1, gives M'', Phi.

    Coordinate theta1; theta2 = (r1/r2)*theta1, phi = (r1/ra)*theta1, x = r1*theta1;
    the motor torque does work tau*dphi and B dissipates B*dphi^2.
    """
    (q1, q2, dq1, dq2), T, Vg, Vs = _lagrangian(p)
    th, w = sp.symbols("th w")
    rho = sp.nsimplify(p.r1) / sp.nsimplify(p.r2)
    n = sp.nsimplify(p.r1) / sp.nsimplify(p.ra)  # dphi/dtheta1
    red = {q1: th, q2: rho * th, dq1: w, dq2: rho * w}
    Tr = (T.subs(red) + sp.nsimplify(p.J) * (n * w) ** 2 / 2
          + sp.nsimplify(p.m_slider) * (sp.nsimplify(p.r1) * w) ** 2 / 2)
    Vr = (Vg + Vs).subs(red)
    Mr = sp.diff(Tr, w, 2)
    # Euler-Lagrange of a 1-DOF system: Mr*acc + dMr/dth*w^2 - dT/dth + dV/dth = n*tau - B*n^2*w
    rest = sp.diff(Mr, th) * w**2 - sp.diff(Tr, th) + sp.diff(Vr, th) + sp.nsimplify(p.B) * n**2 * w
    f = sp.lambdify((th, w), [Mr / n, rest / n])
    rm = model.ReducedModel(p)
    rng = random.Random(5)
    for _ in range(20):
        x, v = rng.uniform(-1.5, 1.5), rng.uniform(-4, 4)
        M_ref, Phi_ref = f(x, v)
        M, _, Phi, _, _ = rm.terms(x, v)
        assert M == pytest.approx(M_ref, rel=1e-12)
        assert Phi == pytest.approx(Phi_ref, rel=1e-10, abs=1e-14)


@pytest.mark.parametrize("p", [model.FingerParameters(), ODD], ids=["r1=ra", "r1!=ra"])
def test_partial_derivatives_match_finite_differences(p):
    rm = model.ReducedModel(p)
    h = 1e-6
    for th, w in ((0.3, 0.7), (-1.1, -2.0), (0.9, 0.0)):
        M, dM, Phi, dPth, dPw = rm.terms(th, w)
        assert dM == pytest.approx((rm.terms(th + h, w)[0] - rm.terms(th - h, w)[0]) / (2 * h),
                                   rel=1e-7, abs=1e-12)
        assert dPth == pytest.approx((rm.terms(th + h, w)[2] - rm.terms(th - h, w)[2]) / (2 * h),
                                     rel=1e-7)
        assert dPw == pytest.approx((rm.terms(th, w + h)[2] - rm.terms(th, w - h)[2]) / (2 * h),
                                    rel=1e-7)
        assert rm.acceleration(th, w, 0.1) == pytest.approx((0.1 - Phi) / M, rel=1e-14)


@pytest.mark.parametrize("p", [model.FingerParameters(), ODD], ids=["r1=ra", "r1!=ra"])
def test_dx3d_matches_finite_difference_along_trajectory(p):
    """dx3d/dt of eq. (23) along dx1 = x2, dx2 = (x3 - Phi)/M'' and the cubic reference."""
    rm = model.ReducedModel(p)
    gains = model.ControllerGains()
    refset = model.ReferenceSettings(kind=model.REFERENCE_CUBIC)
    none = model.Reference(0, 0, 0, 0)
    h = 1e-6  # s; central difference error ~h^2*dddx3d, far below the tolerance
    for t, x in ((1.3, (0.2, 0.4, 0.07)), (4.0, (0.9, -0.3, 0.02)), (7.5, (-0.4, 1.5, -0.05))):
        bt = model.backstepping_terms(rm, gains, x, model.reference(refset, t, none))
        dx = (x[1], rm.acceleration(*x), 0.0)  # x3d does not depend on x3 directly

        def x3d_at(dt, x=x, dx=dx, t=t):
            xs = tuple(xi + dt * di for xi, di in zip(x, dx))
            return model.backstepping_terms(rm, gains, xs, model.reference(refset, t + dt, none)).x3d

        fd = (x3d_at(h) - x3d_at(-h)) / (2 * h)
        assert bt.dx3d == pytest.approx(fd, rel=1e-6, abs=1e-9)


def test_tendon_tension_motor_side_equals_finger_side():
    """ra*(f1+f2) from eq. (12) equals (M' th'' + C'w + G' + K')/r1*ra from eq. (8)."""
    p = ODD
    rm = model.ReducedModel(p)
    th, w, tau = 0.4, 1.2, 0.09
    acc = rm.acceleration(th, w, tau)
    rho = p.r1 / p.r2
    (M11, M12, M22), (C1, C2), (G1, G2) = model.link_terms(p, th, rho * th, w, rho * w)
    finger = (M11 + 2 * rho * M12 + rho**2 * M22) * acc + C1 + rho * C2 + G1 + rho * G2 \
        + (p.k_s1 + rho**2 * p.k_s2) * th
    assert rm.tendon_tension(th, w, tau) == pytest.approx(finger / p.r1, rel=1e-10)


def test_equilibrium_torque_holds_the_finger():
    rm = model.ReducedModel(model.FingerParameters())
    for th in (0.0, 0.5, 1.0):
        assert rm.acceleration(th, 0.0, rm.equilibrium_torque(th)) == pytest.approx(0.0, abs=1e-12)


@pytest.mark.slow  # 1000 DOP853 steps
@pytest.mark.parametrize("p", [model.FingerParameters(), ODD,
                               model.FingerParameters(L=50e-3)], ids=["default", "r1!=ra", "L=50mH"])
def test_integrator_within_1e8_rad_of_tight_dop853_over_10s(p):
    """10 s (1000 held-voltage steps of 10 ms) against DOP853 at rtol 1e-12.

    The tolerance 1e-8 rad is the accuracy asked of the plant integrator; the measured error is about 1e-9.
    """
    rm = model.ReducedModel(p)
    integ = model.HeldVoltageIntegrator(rm)
    rng = random.Random(11)
    E_hold = rm.voltage_for_torque(rm.equilibrium_torque(0.0), 0.0)
    x = xr = (0.0, 0.0, rm.equilibrium_torque(0.0))
    worst = 0.0
    for k in range(1000):
        E = E_hold + 0.8 * math.sin(0.9 * k * 0.01) + rng.uniform(-0.5, 0.5)
        x = integ.step(x, E, 0.01)
        sol = solve_ivp(lambda _t, y, E=E: rm.rhs(y, E), (0, 0.01), xr, method="DOP853",
                        rtol=1e-12, atol=1e-14)
        xr = tuple(sol.y[:, -1])
        worst = max(worst, abs(x[0] - xr[0]))
    assert abs(xr[0]) > 0.05  # the profile really moves the finger
    assert worst < 1e-8


def _surface(gains: model.ControllerGains, x: tuple[float, float, float],
             ref: model.Reference) -> float:
    """s = de/dt + lambda*e, e = theta1 - theta1_ref, written here (rad/s)."""
    e = x[0] - ref.theta  # rad
    de = x[1] - ref.dtheta  # rad/s
    return de + gains.lam * e


def test_sampled_law_hits_its_target_surface():
    """With the controller's model equal to the plant, s(t_k+1) = exp(-k1 Ts) s(t_k) along
    the step response: s and the decay written here, not taken from the law (whose s is
    checked against this one), within 1e-6 relative or 1e-9 rad/s (the held voltage's
    one-step solution of its nonlinear equation)."""
    rm = model.ReducedModel(model.FingerParameters())
    gains = model.ControllerGains()
    law = model.SampledLaw(rm, gains)
    refset = model.ReferenceSettings()
    none = model.Reference(0, 0, 0, 0)
    decay = math.exp(-gains.k1 * gains.Ts)  # ds/dt = -k1*s over one sample
    x = (0.0, 0.0, rm.equilibrium_torque(0.0))
    moved = 0.0
    for k in range(50):
        t = k * gains.Ts
        ref = model.reference(refset, t, none)
        bt = model.backstepping_terms(rm, gains, x, ref)
        s_now = _surface(gains, x, ref)
        assert bt.s == pytest.approx(s_now, rel=1e-15, abs=1e-15)
        E = law.voltage(x, bt, model.reference_ahead(refset, t, ref, gains.Ts))
        x = law.integrator.step(x, E, gains.Ts)
        s_next = _surface(gains, x, model.reference(refset, t + gains.Ts, none))
        assert s_next == pytest.approx(decay * s_now, rel=1e-6, abs=1e-9), k
        moved = max(moved, abs(s_now))
    assert moved > 0.1  # rad/s: the step gives s something to decay


def test_sampled_law_hits_its_target_from_states_off_the_trajectory():
    """From random states (torque far from quasi-static, |omega1| <= 2 rad/s) the held
    voltage still puts s at exp(-k1 Ts) s after the step, checked on the controller's own
    plant model (its integrator, tested against DOP853 elsewhere), with s = e' + lambda e and
    the decay written here: within 1e-6 rad/s (2.4e-7 measured; one step with the linear
    part's slope alone misses by up to 4e-3 rad/s on these states)."""
    import random

    rng = random.Random(5)
    rm = model.ReducedModel(model.FingerParameters())
    gains = model.ControllerGains()
    law = model.SampledLaw(rm, gains)
    checked = 0
    for _ in range(300):
        x = (rng.uniform(-1.5, 1.5), rng.uniform(-2.0, 2.0), rng.uniform(-0.3, 0.3))
        ref = model.Reference(rng.uniform(-1.0, 1.0), rng.uniform(-2.0, 2.0), 0.0, 0.0)
        ref_next = model.Reference(ref.theta + gains.Ts * ref.dtheta, ref.dtheta, 0.0, 0.0)
        bt = model.backstepping_terms(rm, gains, x, ref)
        E = law.voltage(x, bt, ref_next)
        if abs(E) > gains.E_max:
            continue  # clipped anyway
        checked += 1
        s_now = (x[1] - ref.dtheta) + gains.lam * (x[0] - ref.theta)  # rad/s
        assert bt.s == pytest.approx(s_now, rel=1e-15, abs=1e-15)
        th, w, _ = law.integrator.step(x, E, gains.Ts)
        s_next = (w - ref_next.dtheta) + gains.lam * (th - ref_next.theta)  # rad/s
        assert abs(s_next - math.exp(-gains.k1 * gains.Ts) * s_now) < 1e-6, (x, ref, E)
    assert checked > 250
