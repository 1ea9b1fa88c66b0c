"""How far a simulated run is from a measured one: the normalised RMS difference of each output the
measurement has, on the measured times.

Both sides are compared alike: the simulation's outputs interpolated onto the measured times, tip
travel counted from the first sample, then each output averaged over a centred window (the drive
force's spikes at stick-slip and wall impacts are chaotic: a hair's change of a parameter moves
them, and they would drown how the level of the force follows it). An output's normalised RMS
difference is the RMS of (simulated - measured) over the measured output's standard deviation;
the residual is the root mean square of those over the outputs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping

import numpy as np

from ..core.simulation import TimeSeries
from .measured import OUTPUTS, Measured, MeasuredError


def moving_average(time_s: np.ndarray, values: np.ndarray, window_s: float) -> np.ndarray:
    """values (on increasing time_s, s) averaged over a centred window of window_s (s) around each
    sample, the window cut at the ends; window_s = 0: the values as they are."""
    if window_s <= 0.0:
        return values
    integral = np.concatenate([[0.0], np.cumsum(0.5 * (values[1:] + values[:-1]) * np.diff(time_s))])
    low = np.maximum(time_s - 0.5 * window_s, time_s[0])
    high = np.minimum(time_s + 0.5 * window_s, time_s[-1])
    return (np.interp(high, time_s, integral) - np.interp(low, time_s, integral)) / (high - low)


@dataclass(frozen=True, eq=False)
class Target:
    """The measured outputs as simulations are compared with them: the sample times (s), each
    output prepared (tip travel from the first sample, averaged over smoothing_s, s) and its
    scale (its standard deviation, in its unit)."""

    time_s: np.ndarray
    outputs: dict[str, np.ndarray]
    scales: dict[str, float]
    smoothing_s: float

    @classmethod
    def of(cls, measured: Measured, smoothing_s: float) -> "Target":
        time_s = measured.time_s
        outputs = {name: prepared(name, time_s, values, smoothing_s) for name, values in measured.outputs().items()}
        scales = {name: float(np.std(values)) for name, values in outputs.items()}
        for name, scale in scales.items():
            if not scale > 0.0:
                raise MeasuredError(f"{measured.source}: {name} does not vary once averaged over {smoothing_s:g} s: "
                                    "nothing to fit it to")
        return cls(time_s, outputs, scales, smoothing_s)

    def simulated(self, series: TimeSeries) -> dict[str, np.ndarray]:
        """The series' outputs on the measured times, prepared as the measured ones are."""
        return {name: prepared(name, self.time_s, np.interp(self.time_s, series["time_s"], series[OUTPUTS[name]]),
                                self.smoothing_s) for name in self.outputs}

    def nrms(self, series: TimeSeries) -> dict[str, float]:
        """Each output's normalised RMS difference."""
        simulated = self.simulated(series)
        return {name: float(np.sqrt(np.mean((simulated[name] - measured) ** 2)) / self.scales[name])
                for name, measured in self.outputs.items()}


def residual(nrms: Mapping[str, float]) -> float:
    """The root mean square of the outputs' normalised RMS differences."""
    return math.sqrt(sum(value * value for value in nrms.values()) / len(nrms))


def prepared(name: str, time_s: np.ndarray, values: np.ndarray, smoothing_s: float) -> np.ndarray:
    """An output (named as in OUTPUTS) on time_s (s) as it is compared: tip travel from the first
    sample, then averaged over smoothing_s (s)."""
    if name == "tip_travel_m":
        values = values - values[0]
    return moving_average(time_s, values, smoothing_s)
