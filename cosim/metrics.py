"""Figures of merit of a run: 2 % settling time, overshoot, tracking error, peak voltage."""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class Metrics:
    settling_time: float | None  # s after the step, None if it never settles (or no step)
    overshoot_deg: float | None  # deg beyond the final reference, None for no step
    max_error_deg: float  # deg, max |theta1 - theta1_d| over the run
    final_error_deg: float  # deg, |theta1 - theta1_d| at the last point
    peak_voltage: float  # V, max |E|
    end_time: float  # s, last recorded time


def compute(
    time: list[float], theta: list[float], theta_d: list[float], voltage: list[float],
    step: tuple[float, float] | None = None, band: float = 0.02,
) -> Metrics:
    """Metrics of one run; step = (step_time, amplitude) for a step reference."""
    err = [abs(a - b) for a, b in zip(theta, theta_d)]
    settling = overshoot = None
    if step is not None and time:
        t_step, amp = step
        final = theta_d[-1]
        tol = band * abs(amp)
        settling = None
        inside_since = None
        for t, th in zip(time, theta):
            if t < t_step - 1e-12:
                continue
            if abs(th - final) <= tol:
                if inside_since is None:
                    inside_since = t
            else:
                inside_since = None
        if inside_since is not None:
            settling = inside_since - t_step
        sign = 1.0 if amp >= 0 else -1.0
        after = [sign * (th - final) for t, th in zip(time, theta) if t >= t_step - 1e-12]
        overshoot = math.degrees(max(0.0, max(after))) if after else 0.0
    return Metrics(
        settling,
        overshoot,
        math.degrees(max(err)) if err else float("nan"),
        math.degrees(err[-1]) if err else float("nan"),
        max((abs(v) for v in voltage), default=float("nan")),
        time[-1] if time else float("nan"),
    )


def of_recording(columns: list[str], rows: list[tuple], theta_d: list[float], voltage: str,
                 step: tuple[float, float] | None) -> Metrics:
    """Metrics of a recorded run: plant.theta1 against theta_d, peak of column `voltage`."""
    col = {name: i for i, name in enumerate(columns)}

    def column(name: str) -> list[float]:
        return [r[col[name]] for r in rows]

    return compute(column("time"), column("plant.theta1"), theta_d, column(voltage), step)
