"""cosim.studies.metrics.compute against known answers and against python-control's step_info.

The metrics decide the paper's acceptance (settling within 1.5 s, no overshoot, 0.01 deg
on the cubic), so they are checked on signals whose answers are known in closed form:

- a first-order step amp*(1 - e^(-a t)) enters the 2 % band for good at ln(50)/a;
- a second-order step (damping zeta < 1) peaks at t_p = pi/omega_d with the overshoot
  amp*exp(-zeta*pi/sqrt(1 - zeta^2));
- max error, final error and peak voltage of signals whose extremes lie on a sample.

Sampling tolerance: compute() sees only the samples, so
- the settling time is the first sample at or after the exact one: exact <= got < exact + dt
  (one-sided, one sample interval), since a first-order step is monotone;
- the sampled peak of the second-order step lies below the true one by at most
  |y''|max/2 * (dt/2)^2 (Taylor at the peak, where y' = 0, with the nearest sample within
  dt/2), |y''| <= amp*omega_n^2/sqrt(1 - zeta^2) (y' = amp*omega_n/sqrt(1 - zeta^2) *
  e^(-zeta*omega_n*t)*sin(omega_d*t)); on a grid with a sample at t_p the peak is exact up
  to rounding (1e-12 relative: a few operations in double precision);
- extremes placed on a sample are exact up to rounding of the signal's own formula.

The cross-check runs compute() and python-control's step_info (an independent
implementation of the same definitions: 2 % band around the final value, overshoot as
peak beyond it) on the same samples: control's own step responses of first- and
second-order systems, and the co-simulated step scenario. Both pick a sample for the
settling time, so they must agree exactly (they differ only for a sample exactly on the
band's edge, where one uses <= and the other >=); overshoot agrees to rounding (1e-9 deg).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from cosim.studies import metrics
from cosim.studies.scenarios import run_scenario

DT = 0.01  # s, the co-simulation's communication step
ROUNDING = 1e-12  # relative: a handful of double operations on values of order 1
EPS = 2.0 ** -52


def grid(stop: float, dt: float = DT) -> list[float]:
    """Sample times k*dt (computed, not accumulated)."""
    return [k * dt for k in range(round(stop / dt) + 1)]


def first_order(time: list[float], a: float, amp: float, t_step: float) -> list[float]:
    return [0.0 if t < t_step else amp * (1.0 - math.exp(-a * (t - t_step))) for t in time]


def second_order(time: list[float], zeta: float, wn: float, amp: float, t_step: float) -> list[float]:
    wd = wn * math.sqrt(1.0 - zeta * zeta)
    phase = math.acos(zeta)
    out = []
    for t in time:
        tau = t - t_step
        out.append(0.0 if tau < 0 else amp * (1.0 - math.exp(-zeta * wn * tau)
                                               * math.sin(wd * tau + phase) / math.sqrt(1.0 - zeta * zeta)))
    return out


def step_reference(time: list[float], amp: float, t_step: float) -> list[float]:
    return [amp if t >= t_step else 0.0 for t in time]


# --- known answers ---------------------------------------------------------------------------


@pytest.mark.parametrize("a", [0.7, 3.3, 11.0, 45.0])
@pytest.mark.parametrize("amp, t_step", [(math.radians(60.0), 0.0), (-0.4, 0.253), (2.0, 1.0)])
@pytest.mark.parametrize("dt", [DT, 1e-4])
def test_first_order_step_settles_at_ln50_over_a(a, amp, t_step, dt):
    time = grid(min(10.0, t_step + 3.0 * math.log(50.0) / a), dt)  # well past the settling
    theta = first_order(time, a, amp, t_step)
    m = metrics.compute(time, theta, step_reference(time, amp, t_step), theta, (t_step, amp))
    exact = math.log(50.0) / a
    # the first sample at or after t_step + exact, relative to t_step
    assert exact - ROUNDING <= m.settling_time < exact + dt + ROUNDING, (m.settling_time, exact)
    assert m.overshoot_deg == 0.0  # monotone from below: no overshoot
    # largest error at the first sample on or after the step (a step between samples: the
    # response has already begun there)
    first = next(t for t in time if t >= t_step)
    assert m.max_error_deg == pytest.approx(math.degrees(abs(amp) * math.exp(-a * (first - t_step))),
                                            rel=ROUNDING)
    # final error amp*e^(-a t): 1 - e^(-a t) rounds to a few eps of amp
    assert m.final_error_deg == pytest.approx(
        math.degrees(abs(amp) * math.exp(-a * (time[-1] - t_step))), rel=1e-9,
        abs=math.degrees(4 * EPS * abs(amp)))


@pytest.mark.parametrize("zeta", [0.1, 0.3, 0.5, 0.7, 0.9])
@pytest.mark.parametrize("amp", [math.radians(60.0), -1.5])
def test_second_order_step_overshoots_by_exp_zeta_pi(zeta, amp):
    wn = 5.0  # rad/s
    time = grid(10.0)
    theta = second_order(time, zeta, wn, amp, 0.0)
    m = metrics.compute(time, theta, step_reference(time, amp, 0.0), theta, (0.0, amp))
    exact = math.degrees(abs(amp) * math.exp(-zeta * math.pi / math.sqrt(1.0 - zeta * zeta)))
    # the sampled peak is below the true one by at most |y''|/2 (dt/2)^2
    sampling = math.degrees(0.5 * abs(amp) * wn * wn / math.sqrt(1.0 - zeta * zeta) * (DT / 2) ** 2)
    assert exact - sampling - ROUNDING * exact <= m.overshoot_deg <= exact * (1 + ROUNDING)


@pytest.mark.parametrize("zeta", [0.2, 0.6])
def test_second_order_overshoot_is_exact_with_a_sample_on_the_peak(zeta):
    wn = 5.0
    tp = math.pi / (wn * math.sqrt(1.0 - zeta * zeta))  # s, time of the peak
    t_step = 0.5
    # shift the step so that the sample 100 lies exactly on the peak
    time = [t_step + (k - 100) * (tp / 100) for k in range(1200)]
    amp = math.radians(60.0)
    theta = second_order(time, zeta, wn, amp, t_step)
    m = metrics.compute(time, theta, step_reference(time, amp, t_step), theta, (t_step, amp))
    exact = math.degrees(amp * math.exp(-zeta * math.pi / math.sqrt(1.0 - zeta * zeta)))
    assert m.overshoot_deg == pytest.approx(exact, rel=1e-12)


def test_max_error_final_error_and_peak_voltage():
    time = [k / 100 for k in range(1001)]  # t = 3.0 and t = 5.0 are samples
    c = 0.004  # rad
    theta_d = [0.3 * math.sin(t) for t in time]
    err = [-c * math.exp(-((t - 3.0) / 0.5) ** 2) for t in time]  # largest |e| = c at t = 3
    theta = [d + e for d, e in zip(theta_d, err)]
    # largest |E| = 13.5 V at t = 5 (negative), a 12 V peak at t = 2; the two pulses are ten
    # widths apart (each adds e^-100 of itself at the other's peak)
    voltage = [12.0 * math.exp(-((t - 2.0) / 0.3) ** 2) - 13.5 * math.exp(-((t - 5.0) / 0.3) ** 2)
               for t in time]
    m = metrics.compute(time, theta, theta_d, voltage)
    assert m.max_error_deg == pytest.approx(math.degrees(c), rel=1e-12)
    assert m.final_error_deg == pytest.approx(math.degrees(c * math.exp(-196.0)), rel=1e-6)
    assert m.peak_voltage == pytest.approx(13.5, rel=1e-12)
    assert m.end_time == 10.0
    assert m.settling_time is None and m.overshoot_deg is None  # no step given


def test_a_step_that_leaves_the_band_at_the_end_has_not_settled():
    time = grid(5.0)
    amp = 1.0
    theta = first_order(time, 3.0, amp, 0.0)
    theta[-1] = 0.9  # outside the 2 % band at the last sample
    m = metrics.compute(time, theta, step_reference(time, amp, 0.0), theta, (0.0, amp))
    assert m.settling_time is None


def test_a_step_down_overshoots_below_the_final_value():
    time = grid(10.0)
    amp = -0.5
    theta = second_order(time, 0.4, 4.0, amp, 0.0)
    m = metrics.compute(time, theta, step_reference(time, amp, 0.0), theta, (0.0, amp))
    assert m.overshoot_deg > 0.0
    lowest = min(theta)
    assert m.overshoot_deg == pytest.approx(math.degrees(amp - lowest), rel=ROUNDING)


def test_samples_before_the_step_count_for_nothing():
    time = grid(6.0)
    t_step, amp = 2.0, 1.0
    theta = first_order(time, 3.0, amp, t_step)
    theta = [5.0 if t < t_step else th for t, th in zip(time, theta)]  # far off before the step
    m = metrics.compute(time, theta, step_reference(time, amp, t_step), theta, (t_step, amp))
    exact = math.log(50.0) / 3.0
    assert exact <= m.settling_time < exact + DT
    assert m.overshoot_deg == 0.0


def test_a_run_inside_the_band_before_the_step_settles_at_the_step():
    time = grid(3.0)
    t_step, amp = 1.0, 0.5
    theta = [amp] * len(time)  # at the final value all along, also before the step
    m = metrics.compute(time, theta, step_reference(time, amp, t_step), theta, (t_step, amp))
    assert m.settling_time == 0.0


def test_no_samples():
    m = metrics.compute([], [], [], [], (0.0, 1.0))
    assert m.settling_time is None and math.isnan(m.max_error_deg) and math.isnan(m.peak_voltage)


# --- cross-check with python-control ------------------------------------------------------


def _step_info(time, theta, final) -> dict:
    import control  # imported here: it takes a second, which the other tests need not wait for

    return control.step_info(np.asarray(theta), np.asarray(time), yfinal=final)


def _check_against_step_info(time, theta, theta_d, voltage, t_step, amp) -> metrics.Metrics:
    """compute() and step_info on the same samples (initial value 0, as step_info assumes)."""
    m = metrics.compute(list(time), list(theta), list(theta_d), list(voltage), (t_step, amp))
    final = theta_d[-1]
    info = _step_info(time, theta, final)
    if m.settling_time is None:
        assert math.isnan(info["SettlingTime"])
    else:
        assert m.settling_time + t_step == info["SettlingTime"]
    # step_info: overshoot in % of the final value
    assert m.overshoot_deg == pytest.approx(math.degrees(info["Overshoot"] / 100 * abs(final)),
                                            rel=1e-9, abs=1e-9)
    return m


@pytest.mark.parametrize("num, den", [
    ([2.0], [1.0, 2.0]),
    ([25.0], [1.0, 2.0, 25.0]),  # zeta 0.2
    ([25.0], [1.0, 7.0, 25.0]),  # zeta 0.7
    ([-9.0], [1.0, 1.2, 9.0]),  # a step down, zeta 0.2
], ids=["first-order", "zeta=0.2", "zeta=0.7", "step-down"])
@pytest.mark.slow  # scipy step responses
def test_metrics_agree_with_step_info_on_control_step_responses(num, den):
    import control

    system = control.tf(num, den)
    T = np.array(grid(12.0))
    resp = control.step_response(system, T)
    y = np.asarray(resp.outputs)
    gain = float(control.dcgain(system))
    m = _check_against_step_info(T, y, np.full_like(T, gain), y, 0.0, gain)
    assert m.settling_time is not None


@pytest.mark.parametrize("extra", [
    None,  # the paper's step
    {"controller": {"Kt": 0.0249}},  # a model mismatch: a 0.45 deg offset, so an overshoot
    {"controller": {"lambda": 2.0, "k1": 3.0}},  # slow gains
    {"controller": {"Kt": 0.024}},  # a 4.6 deg offset: never within the 2 % band
], ids=["paper", "Kt-mismatch", "slow-gains", "never-settles"])
@pytest.mark.slow  # 4 scenario runs
def test_scenario_metrics_agree_with_step_info(fmus, extra):
    run = run_scenario(fmus["plant"], fmus["controller"], "step", 2, extra_start_values=extra,
                       echo=None)
    assert run.result.status == "ok"
    rec = run.result.recorder
    time = rec.column("time")
    theta = rec.column("plant.theta1")
    theta_d = rec.column("controller.theta1_d")
    assert theta[0] == 0.0  # step_info measures from an initial value of 0
    m = _check_against_step_info(time, theta, theta_d, rec.column("plant.E"), 0.0, theta_d[-1])
    assert m == run.metrics  # the scenario's own figures are these
    if extra == {"controller": {"Kt": 0.0249}}:
        assert m.overshoot_deg > 0.1 and m.settling_time is not None


def test_the_settling_time_is_the_grid_time_as_a_person_writes_it():
    """On the grid t = k·0.01, a response that enters the band for good at k = 83 settles
    at 0.83 s, not at 83·0.01 = 0.8300000000000001 (the float product)."""
    t = np.array([k * 0.01 for k in range(200)])
    theta = np.where(np.arange(200) < 83, 0.0, 1.0)
    m = metrics.compute(t, theta, np.ones(200), np.zeros(200), (0.0, 1.0))
    assert t[83] == 0.8300000000000001 and m.settling_time == 0.83
    assert metrics.on_time_grid(119 * 0.01) == 1.19 and metrics.on_time_grid(1e5 + 1e-6) == 1e5 + 1e-6
