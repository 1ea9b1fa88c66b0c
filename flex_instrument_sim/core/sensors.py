"""Sensor models (`sensors:`; no ROS): what a measured value is, given the true one.

Each quantity has its own random stream keyed by the seed (link.random_stream) and one draw per
publish period, whoever listens: white noise of noise_std, a constant bias, a random walk of
drift_std per square root of a second (0 at the first period), saturation to range, rounding to
multiples of quantization; tip_orientation a small random rotation (a rotation vector of normal
components of noise_std, rad) applied in the body frame. The draws are made in blocks of
link.BLOCK_DRAWS periods and assembled into the offsets of one flat array of every measured vector
(a port's values, one after the other), so that a period costs an index and one compiled call for
all of them.

A vector's latency is the largest latency_s of the quantities it carries: its values describe the
state at the period's time (its stamp) and reach the controller latency_s later (the output link
adds its own delay).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional, Sequence

import numpy as np
from numba.core import types

from ..physics.jit import BoundKernels, compiled_entry, kernel
from .config import SensorSpec, Sensors
from .link import BLOCK_DRAWS, random_stream


def quantity_spec(sensors: Sensors, quantity: str) -> SensorSpec:
    """The sensor of a quantity: a Sensors field, or wrench_force / wrench_torque (noise and
    latency of the wrench sensors)."""
    if quantity in ("wrench_force", "wrench_torque"):
        wrench = sensors.wrench
        std = wrench.force_noise_std if quantity == "wrench_force" else wrench.torque_noise_std
        return SensorSpec(noise_std=std, latency_s=wrench.latency_s)
    return getattr(sensors, quantity)


class QuantitySensor:
    """The additive part of one quantity's sensor over `width` components (bias + noise + drift),
    a block of BLOCK_DRAWS periods at a time."""

    def __init__(self, spec: SensorSpec, width: int, period_s: float, rng: np.random.Generator):
        self.spec = spec
        self.width = width
        self.period_s = period_s
        self._rng = rng
        self._random = spec.noise_std > 0.0 or spec.drift_std > 0.0
        self._drift = np.zeros(width)  # the walk before the block's first period
        self._walk = np.zeros((BLOCK_DRAWS, width))  # before each of the block's periods
        self._walk_end = self._drift
        self._draws: Optional[np.ndarray] = None  # (2, BLOCK_DRAWS, width): noise, drift steps
        #: The additive offsets of the block's periods, (BLOCK_DRAWS, width).
        self.offsets = np.full((BLOCK_DRAWS, width), spec.bias)

    def refill(self) -> None:
        """Draw the next block (the walk goes on from the last one's end)."""
        if not self._random:
            return
        self._drift = self._walk_end
        self._draws = self._rng.standard_normal((2, BLOCK_DRAWS, self.width))
        self.derive(0)

    def derive(self, start: int) -> None:
        """The offsets of the block's periods from `start` on (after a change of period_s)."""
        if self._draws is None or start >= BLOCK_DRAWS:
            return
        spec = self.spec
        offsets = self.offsets[start:]
        np.multiply(self._draws[0, start:], spec.noise_std, out=offsets)
        offsets += spec.bias
        if spec.drift_std > 0.0:
            steps = self._draws[1, start:] * (spec.drift_std * math.sqrt(self.period_s))
            walked = (self._drift if start == 0 else self._walk[start]) + np.cumsum(steps, axis=0)
            self._walk[start:] = walked - steps  # before each period's step: 0 at the very first period
            self._walk_end = walked[-1]
            offsets += self._walk[start:]


@dataclass(frozen=True)
class Part:
    """Columns of a measured vector and the quantity (with its components) that measures them."""

    quantity: str
    columns: tuple[int, ...]
    components: tuple[int, ...]


@dataclass(frozen=True)
class VectorLayout:
    """A measured vector of `width` values: its parts, and where an (x, y, z, w) orientation
    measured by tip_orientation starts (None: none)."""

    width: int
    parts: tuple[Part, ...]
    orientation_column: Optional[int] = None


class SensorSuite(BoundKernels):
    """The sensors of several vectors (see module doc): `advance()` once a publish period, then
    `measure(values)` of all of them at once (or `measure_into` a flat array of `width`).
    widths: each quantity's components.

    The vectors are measured into one flat array, in one compiled call a period that also gathers
    them (a numpy call on a handful of values, a concatenation say, costs about a microsecond;
    the whole measurement in Python floats several)."""

    COMPILED = ("_kernel",)

    def __init__(self, sensors: Sensors, widths: dict[str, int], layouts: Sequence[VectorLayout], period_s: float):
        self.layouts = tuple(layouts)
        specs = {q: quantity_spec(sensors, q) for q in widths}
        self._quantities = {q: QuantitySensor(specs[q], w, period_s, random_stream(sensors.seed, q))
                            for q, w in widths.items() if specs[q].on}
        orientation = specs.get("tip_orientation", SensorSpec())
        self._orientation_std = orientation.noise_std
        self._orientation_rng = random_stream(sensors.seed, "tip_orientation")
        self._rotations = np.zeros((BLOCK_DRAWS, 4))  # the block's small rotations (x, y, z, w)
        self.latencies_s = []
        #: Where each vector starts and ends in the flat array.
        self._bounds: list[tuple[int, int]] = []
        self._orientation_columns: list[int] = []  # flat columns where a measured orientation starts
        limits = []  # (flat column, low, high, quantization step) of each column saturated or quantized
        start = 0
        for layout in self.layouts:
            quantities = [p.quantity for p in layout.parts] + (["tip_orientation"] if layout.orientation_column is not None
                                                               else [])
            self.latencies_s.append(max([specs[q].latency_s for q in quantities], default=0.0))
            for part in layout.parts:
                spec = specs[part.quantity]
                if spec.range is not None or spec.quantization > 0.0:
                    low, high = spec.range or (-math.inf, math.inf)
                    limits += [(start + column, low, high, spec.quantization) for column in part.columns]
            if layout.orientation_column is not None and self._orientation_std > 0.0:
                self._orientation_columns.append(start + layout.orientation_column)
            self._bounds.append((start, start + layout.width))
            start += layout.width
        self._offsets = np.zeros((BLOCK_DRAWS, start))  # the flat array's additive offsets, per period of the block
        self._limit_columns = np.array([c for c, _, _, _ in limits], dtype=np.int64)
        self._limit_values = np.array([limit[1:] for limit in limits]).reshape(-1, 3)  # low, high, step
        self._orientation_at = np.array(self._orientation_columns, dtype=np.int64)
        #: The flat array's length: every vector's values.
        self.width = start
        self._bind_kernels()
        self._next = BLOCK_DRAWS

    def _bind_kernels(self) -> None:
        vectors = types.UniTuple(types.Array(types.float64, 1, "A"), len(self.layouts))
        self._kernel = compiled_entry(_measured, (vectors, types.Array(types.float64, 1, "A"), self._offsets, 0,
                                                  self._limit_columns, self._limit_values, self._orientation_at,
                                                  self._rotations))

    def set_period(self, period_s: float) -> None:
        """A new publish period (s), from the next period on (the drift's steps scale with it)."""
        for quantity in self._quantities.values():
            quantity.period_s = period_s
            quantity.derive(self._next + 1)
        self._assemble(self._next + 1)

    def advance(self) -> None:
        """The next publish period's draws (every quantity's, whatever is measured)."""
        self._next += 1
        if self._next >= BLOCK_DRAWS:
            for quantity in self._quantities.values():
                quantity.refill()
            if self._orientation_std > 0.0:
                self._rotations = small_rotations(self._orientation_rng.standard_normal((BLOCK_DRAWS, 3))
                                                  * self._orientation_std)
            self._assemble(0)
            self._next = 0

    def _assemble(self, start: int) -> None:
        if start >= BLOCK_DRAWS:
            return
        for layout, (first, _) in zip(self.layouts, self._bounds):
            for part in layout.parts:
                quantity = self._quantities.get(part.quantity)
                if quantity is not None:
                    self._offsets[start:, [first + c for c in part.columns]] = \
                        quantity.offsets[start:, list(part.components)]

    def measure(self, values: Sequence[np.ndarray]) -> list[np.ndarray]:
        """The measured values of every vector this period, given their true ones (in layouts'
        order): views of one new flat array. Saturated, then rounded, then the orientation turned."""
        flat = np.empty(self.width)
        self.measure_into(tuple(np.asarray(v, dtype=float) for v in values), flat)
        return [flat[first:last] for first, last in self._bounds]

    def measure_into(self, values: tuple[np.ndarray, ...], flat: np.ndarray) -> None:
        """measure's values written into flat (float64, `width`), given a tuple of the true
        ones (float64, as layouts); ValueError if their lengths are not the layouts'."""
        if not self._kernel(values, flat, self._offsets, self._next, self._limit_columns, self._limit_values,
                            self._orientation_at, self._rotations):
            raise ValueError(f"values of {[len(v) for v in values]} for vectors of "
                             f"{[layout.width for layout in self.layouts]} and a flat array of {len(flat)}")


@kernel
def _measured(values, flat, offsets, period, limit_columns, limits, orientation_columns, rotations):  # pragma: no cover
    """Whether values (a tuple of arrays) fill flat exactly; if so flat holds them measured: plus
    the period's offsets, saturated and rounded at limit_columns (low, high, step of each; step 0:
    not rounded), the orientation at each orientation column turned in its own frame by the
    period's rotation d (q d, quaternions x, y, z, w)."""
    filled = 0
    for vector in values:
        if filled + vector.size > flat.size:
            return False
        for j in range(vector.size):
            flat[filled + j] = vector[j] + offsets[period, filled + j]
        filled += vector.size
    if filled != flat.size:
        return False
    for j in range(limit_columns.size):
        column = limit_columns[j]
        value = min(max(flat[column], limits[j, 0]), limits[j, 1])
        step = limits[j, 2]
        flat[column] = np.rint(value / step) * step if step > 0.0 else value
    dx, dy, dz, dw = rotations[period, 0], rotations[period, 1], rotations[period, 2], rotations[period, 3]
    for column in orientation_columns:
        qx, qy, qz, qw = flat[column], flat[column + 1], flat[column + 2], flat[column + 3]
        flat[column] = qw * dx + qx * dw + qy * dz - qz * dy
        flat[column + 1] = qw * dy - qx * dz + qy * dw + qz * dx
        flat[column + 2] = qw * dz + qx * dy - qy * dx + qz * dw
        flat[column + 3] = qw * dw - qx * dx - qy * dy - qz * dz
    return True


def small_rotations(vectors: np.ndarray) -> np.ndarray:
    """(n, 4) unit quaternions (x, y, z, w) of rotation vectors (n, 3), rad."""
    angles = np.linalg.norm(vectors, axis=1)
    scale = np.where(angles > 0.0, np.sin(0.5 * angles) / np.where(angles > 0.0, angles, 1.0), 0.5)
    return np.column_stack([vectors * scale[:, None], np.cos(0.5 * angles)])
