"""The scenario's sensors (`sensors:`) on an instrument's readings, as the plant measures its
joint_states (insertion, drive velocity, drive force: joint_position, joint_velocity,
joint_effort) and its tip/pose (tip_position): the same `core.sensors.SensorSuite`, one draw per
control period, keyed by a seed of the episode's own instead of sensors.seed. A sensor's latency
delays what it measures by whole control periods (round(latency_s / period)), the episode's
first value held before."""

from __future__ import annotations

from collections import deque
from dataclasses import replace

import numpy as np

from ..core.config import Sensors
from ..core.sensors import SensorSuite
from ..interface.impairments import sensor_layouts

#: The quantities whose sensors the observations go through.
OBSERVED_QUANTITIES = ("joint_position", "joint_velocity", "joint_effort", "tip_position")
_WIDTHS, _LAYOUTS = sensor_layouts(spatial=False)
#: The plant's measured vectors the readings fill: joint_states (position, velocity, effort) and
#: tip_pose (x, y, z, then an orientation that is not observed).
_VECTORS = (_LAYOUTS["joint_states"], _LAYOUTS["tip_pose"])
_NO_TURN = np.array([0.0, 0.0, 0.0, 1.0])


def changes_observations(sensors: Sensors) -> bool:
    """Whether a sensor of the observed quantities is configured."""
    return any(getattr(sensors, quantity).on for quantity in OBSERVED_QUANTITIES)


class EpisodeSensors:
    """The sensors of one instrument through one episode, their random streams keyed by seed."""

    def __init__(self, sensors: Sensors, seed: int, period_s: float):
        self._suite = SensorSuite(replace(sensors, seed=seed), _WIDTHS, _VECTORS, period_s)
        self._history = [deque(maxlen=round(latency / period_s) + 1) for latency in self._suite.latencies_s]

    def measure(self, joint: np.ndarray, tip_xy_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """This period's measured (insertion m, drive velocity m/s, drive force N) and tip (x, y)
        (m), given the true ones; call once a period, from the episode's first observation on."""
        self._suite.advance()
        true = (np.array(joint, dtype=float), np.concatenate([tip_xy_m, [0.0], _NO_TURN]))  # copies: kept
        for history, values in zip(self._history, true):
            history.append(values)
        measured_joint, measured_tip = self._suite.measure([history[0] for history in self._history])
        return measured_joint, measured_tip[:2]
