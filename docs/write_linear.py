"""Writes the "Linear analysis" section of docs/model.md and the figure docs/linear_bode.png:
the plant's linearization at rest at theta1 = 0, the sampled closed loop's eigenvalues for
both laws at 0.01 s, law 1's stability boundaries in h, and co-simulations that check them.

Run from the project folder, with the project installed:

    python docs/write_linear.py [--build-dir build] [--model docs/model.md]

It builds all eight FMUs (`cosim.build.everything`), linearizes the pythonfmu plant (its
step map) and the native one (its directional derivatives) with cosim.studies.linear, as
`cosim linearize` does, and co-simulates law 1 on both sides of each boundary with the
native pair. The section lies between the markers BEGIN and END in docs/model.md; the
rest of the page is left as it is.
"""

from __future__ import annotations

import argparse
import math
import textwrap
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from cosim.api import simulate
from cosim.build.everything import build_everything
from cosim.cli.linearize import plot_bode
from cosim.studies import linear
from fmu_src import model

BEGIN = "<!-- BEGIN linear analysis: written by docs/write_linear.py -->"
END = "<!-- END linear analysis -->"
H = 0.01  # s, the communication step of the scenarios
SMALL_STEP = 1e-3  # rad, a step small enough for the linear loop to describe it
CONFIRM_STEPS = 20_000  # communication steps of each co-simulation near the boundary


def linearized(path: Path) -> linear.PlantLinearization:
    """The plant at rest at theta1 = 0 (the voltage that holds it at its start)."""
    with linear.plant_fmu(path) as plant:
        point = linear.equilibrium(plant, linear.holding_voltage(plant))
        return linear.linearize(plant, point)


def eigen_table(lin: linear.PlantLinearization) -> list[str]:
    """The plant's eigenvalues as a Markdown table: one row per real eigenvalue or complex
    pair, with its natural frequency and damping ratio."""
    rows = ["| eigenvalue [1/s] | f_n [Hz] | ζ |", "|---|---|---|"]
    for lam in lin.eigenvalues():
        if lam.imag < 0:
            continue
        fn, zeta = linear.natural_frequency(lam)
        text = f"{lam.real:.6g}" + (f" ± {lam.imag:.6g}j" if lam.imag else "")
        rows.append(f"| {text} | {fn:.4g} | {zeta:.3g} |")
    return rows


def loop_table(lin: linear.PlantLinearization, gains: dict[int, linear.ControllerGain]
               ) -> list[str]:
    """The sampled loop of each law at H as a Markdown table: the controller's gain K,
    the loop's eigenvalues z (a complex pair once) and its spectral radius."""
    rows = ["| law | K = ∂E/∂(θ1, ω1, τa) [V/rad, V·s/rad, V/(N·m)] | eigenvalues z at 0.01 s "
            "| spectral radius |", "|---|---|---|---|"]
    for law, gain in gains.items():
        z = linear.loop_eigenvalues(lin, gain, H)
        k = ", ".join(f"{v:.6g}" for v in gain.K)
        zs = ", ".join(f"{v.real:.6g}" + (f" ± {abs(v.imag):.4g}j" if v.imag else "")
                       for v in z if v.imag >= 0)
        rows.append(f"| {law} | {k} | {zs} | {np.max(np.abs(z)):.4g} |")
    return rows


def run_law1(plant: Path, controller: Path, h: float, amplitude: float, stop: float) -> str:
    """A law-1 step co-simulated at h: how |e| and |eta| end against how they start."""
    steps = round(stop / h)
    r = simulate("step", plant, controller, law=1, step_size=h, stop_time=steps * h,
                 set={"step_amplitude": amplitude}, e_max=1e9,
                 record=["controller.e", "controller.eta"])
    e = np.abs(r.data["controller.e"])
    eta = np.abs(r.data["controller.eta"])
    tenth = max(len(e) // 10, 1)
    if r.status != "ok":
        limit = [line for line in r.message.splitlines() if "joint limit" in line]
        why = "the plant's joint limit reached" if limit else r.message.splitlines()[-1]
        return f"{r.status}: stopped at t = {r.data['time'][-1]:.3g} s ({why})"
    return (f"ok; max \\|η\\| {eta[:tenth].max():.3g} → {eta[-tenth:].max():.3g} N·m, "
            f"max \\|e\\| {e[:tenth].max():.3g} → {e[-tenth:].max():.3g} rad "
            "(first and last tenth of the run)")


def confirmations(plant: Path, controller: Path, changes: list[tuple[float, bool]],
                  loop: tuple) -> list[str]:
    """Law 1 co-simulated at 0.9 and 1.1 times each boundary (a small step), in the window's
    middle (the 60 deg step) and at 0.01 s; loop: (linearization, law 1's gain)."""
    rows = ["| step h [s] | linear spectral radius | step | co-simulation |", "|---|---|---|---|"]
    cases = []
    for hc, _ in changes:
        cases += [(0.9 * hc, SMALL_STEP, None), (1.1 * hc, SMALL_STEP, None)]
    if len(changes) >= 3:  # the window: its middle, and 5 ms, with the paper's 60 deg step
        middle = round(math.sqrt(changes[1][0] * changes[2][0]), 4)
        cases += [(middle, math.radians(60.0), 2.0), (0.005, math.radians(60.0), 2.0)]
    cases.append((H, SMALL_STEP, 1.0))
    return rows + [_confirmation(plant, controller, loop, *case) for case in cases]


def _confirmation(plant: Path, controller: Path, loop: tuple, h: float, amplitude: float,
                  stop: float | None) -> str:
    stop = stop if stop is not None else CONFIRM_STEPS * h
    lin, gain = loop
    radius = linear.spectral_radius(lin, gain, h)
    step = f"{math.degrees(amplitude):.3g}°"
    return f"| {h:.4g} | {radius:.6f} | {step} over {stop:.3g} s | " \
           f"{run_law1(plant, controller, h, amplitude, stop)} |"


def section(build: Path) -> list[str]:
    """The section's lines, between the markers."""
    python_lin = linearized(build / "FingerPlant.fmu")
    native_lin = linearized(build / "FingerPlantNative.fmu")
    controller = build / "BacksteppingController.fmu"
    gains = {law: linear.controller_gain(controller, native_lin.point, law, H) for law in (1, 2)}
    changes = linear.stability_changes(native_lin, gains[1], 1e-6, 2 * H)
    pair = np.linalg.eigvals(native_lin.A + np.outer(native_lin.B, gains[1].K @ native_lin.C[:3]))
    omega = float(np.max(pair.imag))  # rad/s, law 1's continuous (s, eta) pair
    gains2 = model.ControllerGains()  # the controller FMU's defaults: law 2's design
    decays = [math.exp(-rate * H) for rate in (gains2.k1, gains2.lam)]  # per step
    # 1/s, d(tau_a')/d(tau_a) = -Ra/L, with the page's minus sign
    electrical = f"{float(native_lin.A[2, 2]):.6g}".replace("-", "−")
    plot_bode(native_lin, Path("docs/linear_bode.png"))
    when = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    err = float(np.max(np.abs(python_lin.A - native_lin.A) / np.maximum(np.abs(native_lin.A), 1)))
    lines = [BEGIN, "## Linear analysis", "",
             f"Written by `python docs/write_linear.py` on {when}; `cosim linearize` prints "
             "the same for any plant and controller FMUs (`--voltage E0` for another "
             "equilibrium, `--at T --scenario cubic|step --law 1|2` for the state a "
             "co-simulated scenario reaches at T; `cosim/studies/linear.py`).", "",
             f"**The plant** at rest at θ1 = 0 (E = {native_lin.point.E:.6g} V). The native "
             f"plant by its {native_lin.method.split(' (')[0]}; the pythonfmu plant, which "
             "only co-simulates, by its step map over 1 ms (FMU state get and set, Markov "
             f"parameters, A = logm(Φ)/dt), which agrees with it to {err:.1g} of each entry "
             "(relative, or absolute below 1). States θ1 [rad], ω1 [rad/s], τa [N·m], input "
             "E [V]:", "",
             "    A = " + np.array2string(native_lin.A, precision=7, separator=", ")
             .replace("\n", "\n        "),
             "    B = " + np.array2string(native_lin.B, precision=7, separator=", "), "",
             *eigen_table(native_lin), "",
             "The two slow eigenvalues are the finger on its springs and gravity, damped by the motor's "
             f"back-EMF; the fast one is the electrical mode, −Ra/L = {electrical} 1/s "
             "moved by the back-EMF coupling. θ1/E:", "",
             "![Bode plot of theta1/E at rest at theta1 = 0](linear_bode.png)", "",
             "**The sampled loop** at h = 0.01 s, zero-order hold (Φ = e^(Ah), Γ = ∫e^(As)ds·B), "
             "the controller FMU's E differenced in its inputs, the reference held at 0:", "",
             *loop_table(native_lin, gains), "",
             f"Law 2's eigenvalues are its design, e^(−k1·h) = {decays[0]:.4g} and "
             f"e^(−λ·h) = {decays[1]:.4g}. Law 1's largest is real and negative: the (s, η) "
             f"pair at ±{omega:.4g} rad/s ({omega / (2 * math.pi):.3g} Hz) aliased onto the "
             "Nyquist frequency and pumped by the hold. Where its "
             "spectral radius crosses 1 (bisection on h; law 1's gain does not depend on h):",
             "", *[f"- h = {hc:.4g} s: {'stable' if up else 'unstable'} above it"
                   for hc, up in changes], "",
             "So law 1 is stable for steps below the first boundary, and again, for small "
             "deviations, in a window where ω·h of its continuous pair (ω = "
             f"{omega:.6g} rad/s) runs from {omega * changes[1][0] / math.pi:.3g}π to "
             f"{omega * changes[2][0] / math.pi:.3g}π. Co-simulated with the native pair "
             "(law 1, no voltage limit, 20 000 steps or the time given), below and above "
             "each boundary with a step small enough for the linear loop: η decays where the "
             "spectral radius is below 1 and grows where it is above; the 60° step in the "
             "window may still leave it:", "",
             *confirmations(build / "FingerPlantNative.fmu",
                            build / "BacksteppingControllerNative.fmu", changes,
                            (native_lin, gains[1])), "",
             END]
    return [textwrap.fill(line, 90, break_on_hyphens=False)
            if line and line[0].isalpha() or line.startswith("**") else line for line in lines]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--build-dir", type=Path, default=Path("build"))
    parser.add_argument("--model", type=Path, default=Path("docs/model.md"))
    args = parser.parse_args(argv)
    build_everything(args.build_dir.resolve(), "2", True, say=lambda _: None)
    text = args.model.read_text()
    if BEGIN not in text or END not in text:
        raise SystemExit(f"{args.model}: the markers {BEGIN!r} and {END!r} are missing")
    head, rest = text.split(BEGIN, 1)
    tail = rest.split(END, 1)[1]
    args.model.write_text(head + "\n".join(section(args.build_dir.resolve())) + tail)
    print(f"wrote the linear analysis into {args.model} and docs/linear_bode.png")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
