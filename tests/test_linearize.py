"""`cosim linearize` and cosim.studies.linear: the plant's A and B against central differences
of fmu_src.model's reduced right-hand side in plain Python and against the entries the
equations give in closed form; the eigenvalues against what the model gives analytically
(the electrical mode near -Ra/L, law 1's continuous (s, eta) pair, law 2's designed decay
rates); the command's output for the default plant and for a plant given by path; law 1's
stability boundary in h confirmed by co-simulation on both sides of it; the equilibria of
the Model Exchange and co-simulation paths against each other and the model's rest angle,
and both refused beyond the joint limit in the same words."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from cosim.cli import main
from cosim.master.errors import UserError
from cosim.studies import linear
from fmu_src import model

PARAMS = model.FingerParameters()
GAINS = model.ControllerGains()
REDUCED = model.ReducedModel(PARAMS)
TAU0 = REDUCED.equilibrium_torque(0.0)  # N.m, holds the finger at rest at theta1 = 0
E0 = REDUCED.voltage_for_torque(TAU0, 0.0)  # V
G = 1.0 / REDUCED.inertia_and_bias(0.0, 0.0).M  # 1/(kg.m^2), the paper's g = 1/M''


def model_jacobian(x: tuple[float, float, float], E: float) -> tuple[np.ndarray, np.ndarray]:
    """A and B of ReducedModel.rhs by central differences in plain Python, steps 1e-6
    (truncation ~ f''' dx^2 ~ 1e-10 relative, rounding ~ 1e-16 |f| / 1e-6 ~ 1e-9)."""
    def f(z):
        return np.array(REDUCED.rhs(tuple(z[:3]), z[3]))

    z0 = np.array([*x, E])
    cols = []
    for i in range(4):
        dz = np.zeros(4)
        dz[i] = 1e-6 * max(abs(z0[i]), 1.0)
        cols.append((f(z0 + dz) - f(z0 - dz)) / (2.0 * dz[i]))
    J = np.array(cols).T
    return J[:, :3], J[:, 3]


def column_error(A: np.ndarray, reference: np.ndarray) -> float:
    """The largest error of a column relative to that column's size (the entries that are
    zero in the model are held to their column's scale, not to zero)."""
    return float(max(np.linalg.norm(A[:, j] - reference[:, j]) / np.linalg.norm(reference[:, j])
                     for j in range(reference.shape[1])))


def linearized(path, method: str = "auto", voltage: float | None = E0):
    with linear.plant_fmu(path, method) as plant:
        point = linear.equilibrium(plant, linear.holding_voltage(plant) if voltage is None
                                   else voltage)
        return linear.linearize(plant, point, method)


def test_the_step_map_of_the_pythonfmu_plant_gives_the_models_A_and_B(fmus):
    lin = linearized(fmus["plant"])
    assert lin.method.startswith("step map of the co-simulation FMU")
    assert lin.states == ("theta1", "omega1", "tau_a")
    A, B = model_jacobian(tuple(lin.point.x), E0)
    # The step map is the FMU's ETDRK4 over 1 ms, whose theta1 coupling (gravity, spring)
    # goes through its stages, not its exact linear part: measured 2e-7 of a column's
    # size; 1e-5 leaves room for the conditioning of the Markov matrix (cond ~ 1e5).
    assert column_error(lin.A, A) < 1e-5
    assert abs(lin.B[2] - B[2]) < 1e-5 * B[2]
    assert np.all(np.abs(lin.B[:2]) < 1e-4)  # B has only the tau_a entry Kt/L = 50
    # the equilibrium it settled to: theta1 = 0 with the exact holding voltage E0
    assert abs(lin.point.x[0]) < 1e-7 and abs(lin.point.x[2] - TAU0) < 1e-9


def test_the_held_voltage_at_the_start_is_the_one_that_holds_the_finger(fmus):
    with linear.plant_fmu(fmus["plant"]) as plant:
        E = linear.holding_voltage(plant)
    # (Ra/Kt) tau_eq(0) = 80 * 0.055917; the one-step estimate of a co-simulation FMU is
    # good to the ETDRK4 step's departure from affine in E: measured 1.7e-8 relative
    assert E == pytest.approx(E0, rel=1e-6)


@pytest.mark.slow  # compiles the native FMUs
@pytest.mark.parametrize("name", ["FingerPlantNative", "FingerPlantNative3"])
def test_the_model_exchange_plant_gives_the_models_A_and_B(natives, name):
    lin = linearized(natives[name])
    assert lin.method.startswith(("directional derivatives", "central differences"))
    A, B = model_jacobian(tuple(lin.point.x), E0)
    # both sides central differences of the same equations (or exact derivatives on one
    # side): each below 1e-9 relative (model_jacobian), so 1e-7 of a column
    assert column_error(lin.A, A) < 1e-7
    assert lin.B == pytest.approx(B, rel=1e-7, abs=1e-9)
    # and the closed-form entries of eq. (18): 1/M'', -Ra/L, -Kt Kb (r1/ra)/L, Kt/L
    assert lin.A[1, 2] == pytest.approx(G, rel=1e-7)
    assert lin.A[2, 2] == pytest.approx(-PARAMS.Ra / PARAMS.L, rel=1e-7)
    assert lin.A[2, 1] == pytest.approx(-REDUCED.b, rel=1e-7)
    assert lin.B[2] == pytest.approx(PARAMS.Kt / PARAMS.L, rel=1e-7)


@pytest.mark.slow  # compiles the native FMUs
@pytest.mark.parametrize("name", ["FingerPlantNative", "FingerPlantNative3"])
def test_directional_derivatives_agree_with_differences(natives, name):
    path = natives[name]
    with linear.plant_fmu(path) as plant:
        if not plant.directional:
            pytest.skip(f"{name} does not declare directional derivatives")
    exact = linearized(path, "directional")
    diff = linearized(path, "differences")
    assert exact.method.startswith("directional derivatives")
    assert column_error(exact.A, diff.A) < 1e-7  # differences: 1e-9 relative, as above
    assert exact.B == pytest.approx(diff.B, rel=1e-7, abs=1e-9)


def test_the_plant_eigenvalues_are_the_models(fmus):
    lam = linearized(fmus["plant"]).eigenvalues()
    a = PARAMS.Ra / PARAMS.L  # 1/s
    # the electrical mode: -a shifted by the back-EMF coupling b*g/(a - dPhi/dw/M''), to
    # first order in b*g/a^2 = 1e-4 (the next term ~ (b g)^2 / a^3 = 5e-5 1/s)
    damping = REDUCED.terms(0.0, 0.0).dPhi_dw * G  # 1/s
    fast = -a + REDUCED.b * G / (a - damping)
    assert lam[-1].real == pytest.approx(fast, abs=0.01)
    # the two mechanical ones: the roots of the 2x2 reduced (theta1, omega1) block with the
    # torque following quasi-statically (tau = -(b/a) omega1): s^2 + (damping + g b/a) s
    # + dPhi/dth g = 0, to the same first order in 1/a
    stiffness = REDUCED.terms(0.0, 0.0).dPhi_dth * G  # 1/s^2
    slow = np.sort(np.roots([1.0, damping + G * REDUCED.b / a, stiffness]).real)[::-1]
    assert lam[:2].real == pytest.approx(slow, rel=2e-3)


def gain(path, point, law: int, h: float = 0.01) -> linear.ControllerGain:
    return linear.controller_gain(path, point, law, h)


def test_law_1_closes_the_papers_s_eta_loop_in_continuous_time(fmus):
    lin = linearized(fmus["plant"])
    K = gain(fmus["controller"], lin.point, 1)
    A = lin.A + np.outer(lin.B, K.K @ lin.C[:3])
    lam = np.sort_complex(np.linalg.eigvals(A))
    # eq. (24), (27): e' = s - lambda e gives -lambda; (s, eta) the pair
    # -(k1 + k2)/2 +- j sqrt(g^2 - ((k2 - k1)/2)^2), g = 1/M''(0)
    pair = complex(-(GAINS.k1 + GAINS.k2) / 2, math.sqrt(G**2 - ((GAINS.k2 - GAINS.k1) / 2) ** 2))
    expected = np.sort_complex(np.array([-GAINS.lam, pair, pair.conjugate()]))
    # the step map's A to 1e-5 of a column (above) and the controller's differences
    # (1e-9): the pair's 1470 1/s within 1e-5 * 4000 = 0.04 1/s
    assert np.abs(lam - expected).max() < 0.05
    assert abs(pair) / (2 * math.pi) == pytest.approx(234.1, abs=0.1)  # Hz, the 234 Hz mode


def test_sampled_law_1_diverges_at_0_01_s_and_law_2_decays_as_designed(fmus):
    lin = linearized(fmus["plant"])
    h = 0.01
    z1 = linear.loop_eigenvalues(lin, gain(fmus["controller"], lin.point, 1, h), h)
    z2 = linear.loop_eigenvalues(lin, gain(fmus["controller"], lin.point, 2, h), h)
    assert abs(z1[0]) > 2.0  # 2.37 per step (docs/model.md)
    assert abs(z2[0]) < 1.0
    # law 2's design: s(t + Ts) = exp(-k1 Ts) s(t) and e' = s - lambda e: the loop has
    # exp(-k1 h) and exp(-lambda h) (its secant step misses by 1e-10 rad/s: 1e-6 here)
    for rate in (GAINS.k1, GAINS.lam):
        assert np.min(np.abs(z2 - math.exp(-rate * h))) < 1e-5


def test_at_a_small_step_law_1s_sampled_loop_is_its_continuous_one(fmus):
    lin = linearized(fmus["plant"])
    h = 1e-7
    z = linear.loop_eigenvalues(lin, gain(fmus["controller"], lin.point, 1, h), h)
    lam = np.array([linear.as_continuous(v, h) for v in z])
    pair = complex(-(GAINS.k1 + GAINS.k2) / 2, math.sqrt(G**2 - ((GAINS.k2 - GAINS.k1) / 2) ** 2))
    # the hold's lag: z = exp(lambda h) (1 + O(h |lambda|^2 / |Re lambda|)) = 0.6 % of the
    # real part at 1e-7 s; the imaginary part to 1e-4
    top = lam[np.argmax(lam.imag)]
    assert top.imag == pytest.approx(pair.imag, rel=1e-4)
    assert top.real == pytest.approx(pair.real, rel=0.02)


def test_law_1_becomes_stable_below_a_step_of_about_72_us(fmus):
    lin = linearized(fmus["plant"])
    K = gain(fmus["controller"], lin.point, 1)
    changes = linear.stability_changes(lin, K, 1e-6, 1e-3, points=60)
    h_star, stable_above = changes[0]
    assert not stable_above
    # below the forward-Euler bound 2|Re|/|lambda|^2 = 3.1e-5 s a held step is as good as
    # the continuous loop; above 1e-4 s (docs/model.md) it is not; bisected: 7.21e-5 s
    assert 3e-5 < h_star < 1e-4
    assert linear.spectral_radius(lin, K, h_star * (1 - 1e-6)) < 1.0
    assert linear.spectral_radius(lin, K, h_star * (1 + 1e-6)) > 1.0


def run_command(args: list[str], capsys) -> tuple[int, str]:
    status = main(["linearize", *args])
    return status, capsys.readouterr().out


def test_the_command_on_the_default_plant(fmus, tmp_path, capsys):
    status, out = run_command(["--build-dir", str(fmus["dir"]), "--out", str(tmp_path)], capsys)
    assert status == 0
    assert "method: step map of the co-simulation FMU" in out
    assert "operating point: equilibrium at E = 4.47336 V" in out
    assert "law 1 becomes stable below h = 7.21" in out
    assert "law 2: K = " in out and "stable" in out
    data = json.loads((tmp_path / "linear.json").read_text())
    assert data["law1"]["spectral_radius"] == pytest.approx(2.370, abs=1e-3)
    assert data["law2"]["spectral_radius"] < 1.0
    assert (tmp_path / "linear_bode.png").stat().st_size > 10_000


@pytest.mark.slow  # compiles the native FMUs
def test_the_command_on_a_plant_given_by_path(natives, fmus, tmp_path, capsys):
    status, out = run_command(["--plant", str(natives["FingerPlantNative3"]),
                               "--controller", str(fmus["controller"]),
                               "--voltage", "5", "--out", str(tmp_path)], capsys)
    assert status == 0
    assert "FingerPlantNative3.fmu" in out
    assert "method: directional derivatives of the Model Exchange FMU (fmi3GetDirectional" in out
    # the equilibrium at 5 V: G''(theta) + K''(theta) = (Kt/Ra) 5 V, solved here apart
    from scipy.optimize import brentq

    theta = brentq(lambda th: REDUCED.equilibrium_torque(th) - PARAMS.Kt / PARAMS.Ra * 5.0,
                   -1.0, 1.0, xtol=1e-15)
    data = json.loads((tmp_path / "linear.json").read_text())
    assert data["point"]["x"][0] == pytest.approx(theta, abs=1e-12)
    A, _ = model_jacobian(tuple(data["point"]["x"]), 5.0)
    assert column_error(np.array(data["A"]), A) < 1e-7


def test_the_command_at_a_time_on_the_cubic(fmus, tmp_path, capsys):
    status, out = run_command(["--build-dir", str(fmus["dir"]), "--at", "2", "--scenario",
                               "cubic", "--out", str(tmp_path)], capsys)
    assert status == 0
    assert "operating point: cubic, law 2, co-simulated at 0.01 s to t = 2 s" in out
    data = json.loads((tmp_path / "linear.json").read_text())
    ref = model.reference(model.ReferenceSettings(kind=model.REFERENCE_CUBIC), 2.0,
                          model.Reference(0.0, 0.0, 0.0, 0.0))
    # law 2 tracks the cubic within 0.002 deg (docs/model.md)
    assert data["point"]["x"][0] == pytest.approx(ref.theta, abs=math.radians(0.002))
    A, _ = model_jacobian(tuple(data["point"]["x"]), data["point"]["E"])
    # The step map at a point that moves: its Markov parameters come from four steps of
    # 1 ms along the trajectory, whose Jacobian changes on the way; the Markov matrix's
    # conditioning amplifies that to 1.1e-3 of a column here (measured; 0.02 with 0.3 ms
    # steps, 8e-4 with 3 ms). The Model Exchange plant at the same point: 1e-9.
    assert column_error(np.array(data["A"]), A) < 3e-3


@pytest.mark.slow  # compiles the native FMUs
def test_the_model_exchange_plant_at_a_moving_point_is_its_jacobian(natives, fmus, tmp_path,
                                                                    capsys):
    status, out = run_command(["--plant", str(natives["FingerPlantNative"]), "--controller",
                               str(fmus["controller"]), "--at", "2", "--scenario", "cubic",
                               "--out", str(tmp_path)], capsys)
    assert status == 0
    data = json.loads((tmp_path / "linear.json").read_text())
    A, B = model_jacobian(tuple(data["point"]["x"]), data["point"]["E"])
    # the states set on the Model Exchange FMU: its Jacobian there, as at rest (1e-7)
    assert column_error(np.array(data["A"]), A) < 1e-7
    assert np.array(data["B"]) == pytest.approx(B, rel=1e-7, abs=1e-9)


def test_a_time_after_the_scenario_stopped_is_refused(fmus, tmp_path, capsys):
    # law 1 at 0.01 s leaves |theta1| <= pi within 0.06 s (docs/model.md)
    assert main(["linearize", "--build-dir", str(fmus["dir"]), "--at", "0.2", "--law", "1",
                 "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "--at 0.2: the co-simulated step with law 1 at 0.01 s stopped before it" in err
    assert "joint limit" in err


def test_a_voltage_with_no_equilibrium_within_the_joint_limit_is_refused(fmus, tmp_path, capsys):
    # 40 V holds tau_a = (Kt/Ra) 40 = 0.5 N.m, which springs and gravity balance only
    # beyond theta1 = pi (G'' + K'' <= 0.056 + 0.097 * 3.14 there), the plant's limit
    assert REDUCED.equilibrium_torque(math.pi) < PARAMS.Kt / PARAMS.Ra * 40.0
    assert main(["linearize", "--build-dir", str(fmus["dir"]), "--voltage", "40",
                 "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "--voltage 40 V: the co-simulation plant held at it stopped at t = " in err
    assert "joint limit reached" in err
    assert not (tmp_path / "linear.json").exists()


def test_the_help_names_the_operating_points_and_methods(capsys):
    with pytest.raises(SystemExit):
        main(["linearize", "--help"])
    out = capsys.readouterr().out
    for word in ("--voltage", "--at T", "--scenario", "--law", "--step-size", "--method",
                 "step-map", "--probe-step", "--plant", "--out"):
        assert word in out


def test_voltage_and_at_together_are_refused(fmus, tmp_path, capsys):
    assert main(["linearize", "--build-dir", str(fmus["dir"]), "--voltage", "4", "--at", "1",
                 "--out", str(tmp_path)]) == 2
    assert "--voltage and --at" in capsys.readouterr().err


@pytest.mark.slow  # compiles the native FMUs; three runs of 20 000 steps
def test_co_simulation_confirms_law_1s_stability_boundary(natives):
    from cosim.api import simulate

    plant, controller = natives["FingerPlantNative"], natives["BacksteppingControllerNative"]
    lin = linearized(plant)
    K = gain(controller, lin.point, 1)
    h_star = linear.stability_changes(lin, K, 1e-6, 0.02)[0][0]
    steps = 20_000
    window = linear.stability_changes(lin, K, 1e-6, 0.02)[1:3]
    # and in the window of stability: its geometric middle, 4.83 ms (the run is 97 s)
    middle = math.sqrt(window[0][0] * window[1][0]) / h_star
    for factor, grows in ((0.9, False), (1.1, True), (middle, False)):
        h = factor * h_star
        rho = linear.spectral_radius(lin, K, h)
        r = simulate("step", plant, controller, law=1, step_size=h, stop_time=steps * h,
                     set={"step_amplitude": 1e-3}, e_max=1e9, record=["controller.eta"])
        assert r.status == "ok"
        eta = np.abs(r.data["controller.eta"])
        tenth = len(eta) // 10
        if factor == middle:  # |z| = 0.984 per step: eta at rounding long before the end
            assert eta[-tenth:].max() < 1e-12 * eta[:tenth].max()
            continue
        middle_eta, end = eta[len(eta) // 2:][:tenth].max(), eta[-tenth:].max()
        # eta's envelope over the second half, against rho^(steps/2): the same sign of
        # growth, and its rate per step within a factor of 2 (the windows' maxima sample
        # the envelope of a mode mixed with the slower ones)
        rate = math.log(end / middle_eta) / (len(eta) - len(eta) // 2 - tenth)
        assert (end > middle_eta) == grows
        assert 0.5 < rate / math.log(rho) < 2.0


@pytest.mark.parametrize("fmi3, word", [(False, "providesDirectionalDerivative"),
                                        (True, "providesDirectionalDerivatives")])
def test_method_directional_without_them_names_the_versions_attribute(fmi3, word):
    from types import SimpleNamespace

    # a Model Exchange plant that declares no directional derivatives (none of this
    # project's does so: a stand-in with the attributes linearize reads)
    plant = SimpleNamespace(me=True, directional=False, fmi3=fmi3,
                            slave=SimpleNamespace(filename="Plant.fmu"))
    point = linear.OperatingPoint((0.0, 0.0, 0.0), 0.0, (0.0, 0.0, 0.0, 0.0), "here")
    with pytest.raises(UserError) as caught:
        linear.linearize(plant, point, "directional")
    assert str(caught.value).endswith(f"does not declare {word}")


def test_the_words_of_law_1s_first_stability_boundary():
    from cosim.cli.linearize import boundary_words

    # unstable above the first crossing: stable below it
    assert boundary_words([(7.21e-5, False), (2.9e-3, True)], 1e-6) \
        == "law 1 becomes stable below h = 7.21e-05 s"
    # stable above the first crossing: unstable below it, down to the smallest step
    assert boundary_words([(3e-4, True)], 1e-6) \
        == "law 1 is unstable at h = 1e-06 s; stable above h = 0.0003 s"
    with pytest.raises(ValueError, match=r"changes = \[\]"):
        boundary_words([], 1e-6)


def model_rest_angle(E: float) -> float:
    """theta1 [rad] where G'' + K'' = (Kt/Ra) E, by brentq on fmu_src.model apart from the
    FMUs (G'' + K'' rises monotonically over [-pi, pi] with these parameters)."""
    from scipy.optimize import brentq

    return brentq(lambda th: REDUCED.equilibrium_torque(th) - PARAMS.Kt / PARAMS.Ra * E,
                  -math.pi, math.pi, xtol=1e-15)


@pytest.mark.slow  # compiles the native FMUs
@pytest.mark.parametrize("E", [6.0, -10.0, -20.0, 22.28])  # V; 22.28: 1e-3 rad below pi
def test_model_exchange_and_co_simulation_find_the_same_equilibrium(natives, fmus, E):
    with linear.plant_fmu(natives["FingerPlantNative"]) as plant:
        assert plant.me
        me = linear.equilibrium(plant, E)
        dx = plant.derivatives(me.x, E)  # the plant was left at the equilibrium
    with linear.plant_fmu(fmus["plant"]) as plant:
        assert not plant.me
        cs = linear.equilibrium(plant, E)
    # The co-simulation path stops when a 0.01 s step moves theta1 by less than 1e-13 rad
    # (its scale ~ 1), which leaves it 1e-13 / (|lambda| 0.01 s) from rest, below 1e-10 rad
    # for the slowest mode's |lambda| >= 0.1 1/s; measured 7e-14 rad at most
    assert me.x[0] == pytest.approx(cs.x[0], abs=1e-10)
    assert me.x[1] == 0.0 and abs(cs.x[1]) < 1e-9
    assert me.x[2] == pytest.approx(PARAMS.Kt / PARAMS.Ra * E, rel=1e-14)  # (c/a) E
    assert me.x[2] == pytest.approx(cs.x[2], rel=1e-12)
    # and both against the model's own rest angle (brentq to 1e-15, rounding ~1e-14)
    assert me.x[0] == pytest.approx(model_rest_angle(E), abs=1e-12)
    assert abs(me.x[0]) < math.pi
    assert np.max(np.abs(dx)) < linear.RESIDUAL_TOLERANCE


JOINT_LIMIT_WORDS = ("joint limit reached", "theta1_limit = 3.141592653589793 rad")


@pytest.mark.slow  # compiles the native FMUs
@pytest.mark.parametrize("E", ["25", "22.3", "-26.5"])  # V, just beyond pi for 22.3, -26.5
def test_the_model_exchange_plant_refuses_an_equilibrium_beyond_the_joint_limit(
        natives, fmus, tmp_path, capsys, E):
    # the rest angle at 22.3 V and -26.5 V lies beyond +-pi (the model's torque at +-pi)
    assert abs(float(E)) * PARAMS.Kt / PARAMS.Ra > min(REDUCED.equilibrium_torque(math.pi),
                                                       -REDUCED.equilibrium_torque(-math.pi))
    assert main(["linearize", "--plant", str(natives["FingerPlantNative"]), "--controller",
                 str(fmus["controller"]), "--voltage", E, "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert f"--voltage {E} V: the plant held at it comes to rest at no theta1 within" in err
    for words in JOINT_LIMIT_WORDS:  # the words of the co-simulation plant's refusal
        assert words in err
    assert not (tmp_path / "linear.json").exists()


def test_the_co_simulation_plant_refuses_just_beyond_the_limit_in_the_same_words(fmus):
    with linear.plant_fmu(fmus["plant"]) as plant:
        with pytest.raises(UserError) as caught:
            linear.equilibrium(plant, 22.3)
    said = str(caught.value)
    assert said.startswith("E = 22.3 V: the co-simulation plant held at it stopped")
    for words in JOINT_LIMIT_WORDS:
        assert words in said


@pytest.mark.slow  # compiles the native FMUs
def test_an_equilibrium_refused_without_voltage_does_not_name_the_option(natives):
    with linear.plant_fmu(natives["FingerPlantNative3"]) as plant:
        with pytest.raises(UserError) as caught:
            linear.equilibrium(plant, 25.0)
    assert str(caught.value).startswith("E = 25 V: the plant held at it comes to rest")
    assert "--voltage" not in str(caught.value)
