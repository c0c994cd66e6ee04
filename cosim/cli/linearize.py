"""`cosim linearize`: the plant's A, B, C, D at an operating point, its eigenvalues, a Bode
figure of theta1/E, and the eigenvalues of the sampled closed loop with both laws at the
communication step, with the step at which law 1 becomes stable."""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import sys
from pathlib import Path

import numpy as np

from cosim.build.fmus import ensure_fmus
from cosim.cli.common import LAW_HELP, LAWS, add_command, check_out, fmu_arguments, make_out
from cosim.master.errors import UserError, check_positive
from cosim.studies import linear
from cosim.studies.scenarios import SCENARIOS
from fmu_src import model

H_MIN = 1e-6  # s, the smallest step the search for law 1's stability boundary looks at


def _matrix(name: str, M: np.ndarray, rows: tuple[str, ...], columns: tuple[str, ...]) -> list[str]:
    width = max(len(r) for r in rows)
    head = " " * (width + 2) + "".join(f"{c:>16}" for c in columns)
    body = [f"  {r:<{width}}" + "".join(f"{v:16.8g}" for v in row) for r, row in zip(rows, M)]
    return [f"{name}:", head, *body]


def _eigen_lines(lam: np.ndarray) -> list[str]:
    """One line per real eigenvalue or complex pair: value, natural frequency, damping."""
    lines = [f"  {'eigenvalue [1/s]':<34}{'f_n [Hz]':>12}{'zeta':>10}"]
    for value in lam:
        if value.imag < 0:
            continue  # a pair once
        text = f"{value.real:.6g}" + (f" +- {value.imag:.6g}j" if value.imag else "")
        fn, zeta = linear.natural_frequency(value)
        lines.append(f"  {text:<34}{fn:12.6g}{zeta:10.4g}")
    return lines


def _point(args: argparse.Namespace, plant: linear.PlantFmu, plant_path: Path,
           controller_path: Path) -> linear.OperatingPoint:
    """The operating point the options ask for, the plant left in its state."""
    if args.at is None and args.voltage is not None:
        return linear.equilibrium(plant, args.voltage, f"--voltage {args.voltage:g} V")
    if args.at is None:
        E0 = linear.holding_voltage(plant)
        return linear.equilibrium(plant, E0, f"the voltage that holds the start state, "
                                  f"E = {E0:.6g} V")
    if plant.me and plant.states != linear.STATE_OUTPUTS:
        raise UserError(f"--at: the plant's states {', '.join(plant.states)} are not its "
                        f"outputs {', '.join(linear.STATE_OUTPUTS)}")
    point, voltages = linear.scenario_point(plant_path, controller_path, args.scenario,
                                            args.law, args.at, args.step_size)
    linear.place(plant, point, voltages, args.step_size)
    return point


def plant_lines(lin: linear.PlantLinearization) -> list[str]:
    """The linearization in words: point, method, matrices, eigenvalues."""
    p = lin.point
    state = ", ".join(f"{n} = {v:.6g}" for n, v in zip(lin.states, p.x))
    lines = [f"operating point: {p.source}: {state}, E = {p.E:.6g} V",
             f"method: {lin.method}"]
    lines += _matrix("A", lin.A, lin.states, lin.states)
    lines += _matrix("B", lin.B[:, None], lin.states, (linear.INPUT,))
    lines += _matrix("C", lin.C, lin.outputs, lin.states)
    lines += _matrix("D", lin.D[:, None], lin.outputs, (linear.INPUT,))
    lines += ["plant eigenvalues:", *_eigen_lines(lin.eigenvalues())]
    if lin.discrete is not None:
        Phi, dt = lin.discrete
        z = np.linalg.eigvals(Phi)
        lines.append(f"  (the step map's own eigenvalues over {dt:g} s: "
                     + ", ".join(f"{v:.8g}" for v in sorted(z.real, reverse=True)) + ")")
    return lines


def loop_lines(lin: linear.PlantLinearization, gains: dict[int, linear.ControllerGain],
               h: float) -> tuple[list[str], dict]:
    """The sampled loop of each law at h, and law 1's stability boundary."""
    lines = [f"sampled closed loop at h = {h:g} s (zero-order hold; the controller's Ts = h; "
             f"reference held at theta1 = {lin.point.reference[0]:.6g} rad):"]
    summary: dict = {}
    for law, gain in gains.items():
        z = linear.loop_eigenvalues(lin, gain, h)
        radius = float(np.max(np.abs(z)))
        word = "stable" if radius < 1.0 else "unstable"
        lines.append(f"  law {law}: K = dE/d({', '.join(gain.inputs)}) = "
                     f"[{', '.join(f'{k:.6g}' for k in gain.K)}]; spectral radius "
                     f"{radius:.6g}: {word}")
        for value in z:
            if value.imag < 0:
                continue
            lam = linear.as_continuous(value, h)
            fn, zeta = linear.natural_frequency(lam)
            lines.append(f"    z = {value:.6g}, |z| = {abs(value):.6g}; ln(z)/h = "
                         f"{lam:.6g} 1/s ({fn:.4g} Hz, zeta {zeta:.3g})")
        summary[f"law{law}"] = {"K": gain.K.tolist(), "spectral_radius": radius,
                                "z": [[v.real, v.imag] for v in z]}
    if model.LAW_PAPER in gains:
        changes = linear.stability_changes(lin, gains[model.LAW_PAPER], H_MIN, 2.0 * h)
        summary["law1_changes"] = changes
        lines.append(f"law 1, spectral radius = 1 (bisection on h over [{H_MIN:g}, "
                     f"{2 * h:g}] s, law 1's gain does not depend on h):")
        for hc, stable_above in changes:
            lines.append(f"  h = {hc:.6g} s: {'stable' if stable_above else 'unstable'} "
                         "above it")
        if changes:
            lines.append(boundary_words(changes, H_MIN))
        else:
            stable = linear.spectral_radius(lin, gains[model.LAW_PAPER], H_MIN) < 1.0
            lines.append(f"  no crossing: {'stable' if stable else 'unstable'} throughout")
    return lines, summary


def boundary_words(changes: list[tuple[float, bool]], h_min: float) -> str:
    """Law 1's stability at the smallest steps, from its first crossing (h, stable above
    it) of spectral radius 1 over [h_min, ...]: "becomes stable below h" only when the loop
    is unstable above that crossing (stable below it)."""
    if not changes:
        raise ValueError("changes = [] has no first crossing to name")
    h, stable_above = changes[0]
    if not stable_above:
        return f"law 1 becomes stable below h = {h:.6g} s"
    return f"law 1 is unstable at h = {h_min:g} s; stable above h = {h:.6g} s"


def plot_bode(lin: linear.PlantLinearization, path: Path, output: str = "theta1") -> Path:
    """Magnitude and phase of output/E over 0.01 Hz to 10 kHz, in the project's style."""
    from cosim.studies.plots import plt

    f = np.geomspace(1e-2, 1e4, 600)  # Hz
    H = lin.response(output, 2.0 * math.pi * f)
    fig, axes = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    axes[0].semilogx(f, 20.0 * np.log10(np.abs(H)), label=f"{output}/E")
    axes[1].semilogx(f, np.degrees(np.unwrap(np.angle(H))), label=f"{output}/E")
    for lam in lin.eigenvalues():
        if lam.imag >= 0:
            for ax in axes:
                ax.axvline(abs(lam) / (2 * math.pi), color="grey", lw=0.8, ls="--")
    axes[0].set_ylabel("magnitude [dB re 1 rad/V]")
    axes[1].set_ylabel("phase [deg]")
    axes[1].set_xlabel("frequency [Hz] (dashed: |eigenvalues| / 2 pi)")
    for ax in axes:
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    axes[0].set_title(f"{output}/E about {lin.point.source}", fontsize=10)
    fig.subplots_adjust(left=0.12, right=0.97, top=0.93, bottom=0.1, hspace=0.1)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=150)
    plt.close(fig)
    return path


def cmd_linearize(args: argparse.Namespace) -> int:
    """`cosim linearize`: print the linearization and the sampled loops, write the figure."""
    check_positive("--step-size", args.step_size)
    check_positive("--probe-step", args.probe_step)
    if args.at is not None and args.voltage is not None:
        raise UserError("--voltage and --at name two operating points: give one")
    if args.at is not None and args.at < 0.0:
        raise UserError(f"--at = {args.at!r} s must be >= 0")
    check_out(args.out)
    with contextlib.redirect_stdout(sys.stderr):  # 'building ...' is not the result
        plant_path, controller_path = ensure_fmus(args.plant, args.controller, args.build_dir,
                                                  args.fmi)
    with linear.plant_fmu(plant_path, args.method) as plant:
        point = _point(args, plant, plant_path, controller_path)
        lin = linear.linearize(plant, point, args.method, args.probe_step)
    print(f"plant: {plant_path}")
    print("\n".join(plant_lines(lin)))
    gains = {law: linear.controller_gain(controller_path, point, law, args.step_size)
             for law in LAWS}
    print(f"controller: {controller_path}: {gains[LAWS[0]].method}")
    lines, summary = loop_lines(lin, gains, args.step_size)
    print("\n".join(lines))
    make_out(args.out)
    figure = plot_bode(lin, args.out / "linear_bode.png")
    data = {"plant": str(plant_path), "controller": str(controller_path),
            "point": {"source": point.source, "x": list(point.x), "E": point.E},
            "method": lin.method, "A": lin.A.tolist(), "B": lin.B.tolist(),
            "eigenvalues": [[v.real, v.imag] for v in lin.eigenvalues()],
            "step_size": args.step_size, **summary}
    (args.out / "linear.json").write_text(json.dumps(data, indent=2) + "\n")
    print(f"figure: {figure}; numbers: {args.out / 'linear.json'}")
    return 0


def add(sub) -> None:
    """`cosim linearize`'s options."""
    p = add_command(sub, "linearize", help="the plant's linearization and the sampled loop's "
                    "eigenvalues", description="The plant's A, B, C, D at an operating point "
                    "(from its directional derivatives, central differences of its Model "
                    "Exchange derivatives, or its co-simulation step map: the output says "
                    "which), its eigenvalues, a Bode figure of theta1/E, and the discrete "
                    "eigenvalues of the sampled closed loop with law 1 and law 2 at the "
                    "communication step, with the step size at which law 1 becomes stable.")
    fmu_arguments(p, settable=False)
    p.add_argument("--voltage", type=float, help="operating point: the equilibrium with this "
                   "voltage held [V] (default: the voltage that holds the plant at its start)")
    p.add_argument("--at", type=float, metavar="T", help="operating point: the state the "
                   "co-simulated --scenario with --law reaches at time T [s]")
    p.add_argument("--scenario", choices=list(SCENARIOS), default="step", help="with --at")
    p.add_argument("--law", type=int, choices=LAWS, default=int(model.LAW_SAMPLED),
                   help=f"with --at: {LAW_HELP}")
    p.add_argument("--step-size", type=float, default=0.01,
                   help="communication step h of the sampled loop (and of --at's run) [s]")
    p.add_argument("--method", choices=linear.METHODS, default="auto",
                   help="auto: directional derivatives if offered, else differences of the "
                   "Model Exchange derivatives, else the co-simulation step map")
    p.add_argument("--probe-step", type=float, default=linear.PROBE_STEP,
                   help="the step map's doStep length for a co-simulation plant [s]")
    p.add_argument("--out", type=Path, default=Path("results"),
                   help="folder of linear_bode.png and linear.json")
    p.set_defaults(func=cmd_linearize)
