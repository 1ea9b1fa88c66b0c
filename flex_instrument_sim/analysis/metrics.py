"""Numbers drawn from a run: backlash of the hysteresis loop, peaks, the summary."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np


@dataclass(frozen=True)
class Hysteresis:
    """One cycle of output against input (m): the loop's width at mid-output is the backlash,
    the lost motion is how much shorter the output stroke is than the input stroke."""

    backlash_m: float
    lost_motion_m: float
    input_stroke_m: float
    output_stroke_m: float


def _crossing(x_in: np.ndarray, x_out: np.ndarray, level: float) -> float:
    """Input where the output first crosses level (linear interpolation)."""
    above = x_out >= level
    change = np.flatnonzero(above[1:] != above[:-1])
    if change.size == 0:
        raise ValueError("the output never crosses its mid level: no loop to measure")
    i = change[0]
    fraction = (level - x_out[i]) / (x_out[i + 1] - x_out[i])
    return float(x_in[i] + fraction * (x_in[i + 1] - x_in[i]))


def hysteresis(time_s: np.ndarray, x_in: np.ndarray, x_out: np.ndarray, period_s: float) -> Hysteresis:
    """Measure the last full cycle of a periodic input x_in (m) against the output x_out (m)."""
    cycle = time_s >= time_s[-1] - period_s + 1e-9
    xi, xo = x_in[cycle], x_out[cycle]
    # Start the cycle at the input's minimum: the rising branch runs to its maximum, then falls.
    start = int(np.argmin(xi))
    xi, xo = np.roll(xi, -start), np.roll(xo, -start)
    top = int(np.argmax(xi))
    level = 0.5 * (xo.max() + xo.min())
    up = _crossing(xi[: top + 1], xo[: top + 1], level)
    down = _crossing(xi[top:], xo[top:], level)
    stroke_in, stroke_out = float(np.ptp(xi)), float(np.ptp(xo))
    return Hysteresis(abs(up - down), stroke_in - stroke_out, stroke_in, stroke_out)


def peak(values: np.ndarray, mask: Optional[np.ndarray] = None) -> float:
    """Largest absolute value (of the masked part)."""
    selected = values if mask is None else values[mask]
    return float(np.max(np.abs(selected))) if selected.size else 0.0
