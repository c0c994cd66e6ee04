"""The table `cosim run` prints: one line per run with its figures of merit."""

from __future__ import annotations

import math

from cosim.studies.metrics import Metrics


def _fmt(value: float | None, spec: str) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return format("-", ">" + spec.split(".")[0])
    return format(value, spec)


def format_table(rows: list[tuple[str, str, Metrics | None, float]]) -> str:
    """One line per run: settling, overshoot, max |e|, final |e|, peak |E|, wall time."""
    w = max([40, *(len(name) for name, _, _, _ in rows)])
    head = (f"{'run':<{w}} {'status':<11} {'t_settle 2% [s]':>15} {'overshoot [deg]':>15} "
            f"{'max|e| [deg]':>13} {'final|e| [deg]':>14} {'peak|E| [V]':>11} {'wall [s]':>9}")
    lines = [head, "-" * len(head)]
    for name, status, m, wall in rows:
        if m is None:
            lines.append(f"{name:<{w}} {status:<11}")
            continue
        lines.append(
            f"{name:<{w}} {status:<11} {_fmt(m.settling_time, '15.2f')} "
            f"{_fmt(m.overshoot_deg, '15.3g')} {_fmt(m.max_error_deg, '13.4g')} "
            f"{_fmt(m.final_error_deg, '14.3g')} {_fmt(m.peak_voltage, '11.2f')} {wall:9.2f}"
        )
    return "\n".join(lines)
