"""Figures of merit of a run: 2 % settling time, overshoot, tracking error, peak voltage.

`compute` takes whole columns; `Accumulator` takes them chunk by chunk (a recorder's
observer), keeping a few numbers, and gives the same Metrics bit for bit: maxima do not
depend on how the rows are split, and the settling time only needs to know where the
last sample outside the band was. The settling band is around the final reference value;
on the fly that is taken as the reference at the step, and if the reference moves after
the step the run's rows are gone over once more with the final value (`of_chunks`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass

import numpy as np

STEP_SLACK = 1e-12  # s, a sample this close before the step time counts as after it


@dataclass(frozen=True)
class Metrics:
    settling_time: float | None  # s after the step, None if it never settles (or no step)
    overshoot_deg: float | None  # deg beyond the final reference, None for no step
    max_error_deg: float  # deg, max |theta1 - theta1_d| over the run
    final_error_deg: float  # deg, |theta1 - theta1_d| at the last point
    peak_voltage: float  # V, max |E|
    end_time: float  # s, last recorded time


class Accumulator:
    """Metrics of rows given chunk by chunk, in time order.

    step = (step_time, amplitude) for a step reference; `final` is the final reference
    value the settling band is around (None: the reference at the first sample at or
    after the step, checked against the last sample by `final_known`). A NaN anywhere
    makes the maxima NaN.
    """

    def __init__(self, step: tuple[float, float] | None = None, band: float = 0.02,
                 final: float | None = None) -> None:
        self.step = step
        self.band = band
        self.final = final
        self._n = 0
        self._max_err = -math.inf
        self._last_err = math.nan
        self._peak = -math.inf
        self._end = math.nan
        self._last_ref = math.nan
        self._after = False  # a sample at or after the step has been seen
        self._inside_since: float | None = None
        self._over = -math.inf

    def update(self, time: np.ndarray, theta: np.ndarray, theta_d: np.ndarray,
               voltage: np.ndarray) -> None:
        """Take the next rows."""
        time, theta, theta_d, voltage = (np.asarray(a, dtype=np.float64)
                                         for a in (time, theta, theta_d, voltage))
        if not len(time):
            return
        err = np.abs(theta - theta_d)
        self._max_err = float(np.maximum(self._max_err, err.max()))
        self._last_err = float(err[-1])
        self._peak = float(np.maximum(self._peak, np.abs(voltage).max()))
        self._end = float(time[-1])
        self._last_ref = float(theta_d[-1])
        self._n += len(time)
        if self.step is None:
            return
        t_step, amp = self.step
        after = time >= t_step - STEP_SLACK
        if not after.any():
            return
        t_after, th_after = time[after], theta[after]
        if self.final is None:
            self.final = float(theta_d[after][0])
        final = self.final
        inside = np.abs(th_after - final) <= self.band * abs(amp)  # NaN: outside
        outside = np.flatnonzero(~inside)
        if len(outside):
            last_out = outside[-1]
            self._inside_since = float(t_after[last_out + 1]) if last_out + 1 < len(t_after) \
                else None
        elif self._inside_since is None:  # all inside, and the last sample before was not
            self._inside_since = float(t_after[0])
        self._after = True
        sign = 1.0 if amp >= 0 else -1.0
        self._over = float(np.maximum(self._over, (sign * (th_after - final)).max()))

    @property
    def final_known(self) -> bool:
        """False when the band was placed around a reference value that is not the final
        one (the reference moved after the step): the rows need a second pass."""
        return self.step is None or not self._after or self.final == self._last_ref

    def result(self) -> Metrics:
        """The metrics of all rows taken so far."""
        if not self._n:
            return Metrics(None, None, math.nan, math.nan, math.nan, math.nan)
        settling = overshoot = None
        if self.step is not None:
            t_step = self.step[0]
            settling = (on_time_grid(self._inside_since - t_step)
                        if self._inside_since is not None else None)
            overshoot = math.degrees(max(0.0, self._over)) if self._after else 0.0
        return Metrics(settling, overshoot, math.degrees(self._max_err),
                       math.degrees(self._last_err), self._peak, self._end)


def on_time_grid(t: float) -> float:
    """A time on the communication grid (a point k·h less the step's time) without the
    rounding of k·h: 83 · 0.01 is 0.8300000000000001 in floats, and 0.83 here. Rounded to
    12 significant digits, which keeps every point of a 1 µs grid over 1e5 s apart and
    lies far above the last-bit noise (1e-16 relative) it removes."""
    return float(f"{t:.12g}")


def compute(
    time: Iterable[float], theta: Iterable[float], theta_d: Iterable[float],
    voltage: Iterable[float], step: tuple[float, float] | None = None, band: float = 0.02,
) -> Metrics:
    """Metrics of one run; step = (step_time, amplitude) for a step reference."""
    time, theta, theta_d, voltage = (np.asarray(a, dtype=np.float64)
                                     for a in (time, theta, theta_d, voltage))
    acc = Accumulator(step, band, float(theta_d[-1]) if len(theta_d) else None)
    acc.update(time, theta, theta_d, voltage)
    return acc.result()


class Tracker:
    """A recorder observer that computes a run's metrics on the fly from its columns:
    `theta` against `theta_d` (a column name, or a function of the time column for a
    controller that does not output its reference), the peak of `voltage`."""

    def __init__(self, theta: str, theta_d: str | Callable[[np.ndarray], np.ndarray],
                 voltage: str, step: tuple[float, float] | None, band: float = 0.02) -> None:
        self.theta, self.theta_d, self.voltage = theta, theta_d, voltage
        self.step, self.band = step, band
        self.acc = Accumulator(step, band)

    def _columns(self, chunk: np.ndarray) -> tuple[np.ndarray, ...]:
        ref = chunk[self.theta_d] if isinstance(self.theta_d, str) else self.theta_d(chunk["time"])
        return chunk["time"], chunk[self.theta], ref, chunk[self.voltage]

    def __call__(self, chunk: np.ndarray) -> None:
        self.acc.update(*self._columns(chunk))

    def result(self, chunks: Callable[[], Iterable[np.ndarray]]) -> Metrics:
        """The metrics; `chunks` gives the rows again if a second pass is needed."""
        if self.acc.final_known:
            return self.acc.result()
        return of_chunks(chunks(), self._columns, self.step, self.band, self.acc._last_ref)


def of_chunks(chunks: Iterable[np.ndarray],
              columns: Callable[[np.ndarray], tuple[np.ndarray, ...]],
              step: tuple[float, float] | None, band: float, final: float) -> Metrics:
    """Metrics of rows given chunk by chunk with the final reference value known."""
    acc = Accumulator(step, band, final)
    for chunk in chunks:
        acc.update(*columns(chunk))
    return acc.result()
