"""Hysteresis models of the tip's travel x_out (m, along the tube) against the proximal input x_in
(m, insertion), x_out = H[x_in], and their inverses for feed-forward compensation online.

Three rate-independent models (`fit-hysteresis` fits them; `analysis/hysteresis_fit.py`):

- `Backlash`: x_out = gain P_a[x_in] + offset_m, one play operator of width 2a = width_m,
  P_r[x](k) = min(x_k + r, max(x_k - r, P_r[x](k-1))). Inverse: the standard backlash inverse,
  x_in = z_d + a when the desired play output z_d = (x_d - offset_m) / gain rises, z_d - a when it
  falls, the last input while it holds.
- `PrandtlIshlinskii`: x_out = sum_i w_i P_{r_i}[x_in] + offset_m, thresholds 0 = r_0 < r_1 < ...,
  weights w_i >= 0, w_0 > 0. Inverse: again a PI operator, with the classical inversion formula
  r'_i = sum_{j<=i} w_j (r_i - r_j), w'_0 = 1 / w_0, w'_i = -w_i / (W_i W_{i-1}), W_i = w_0 + ... + w_i,
  applied to x_d and shifted by -offset_m / W_n.
- `BoucWen`: x_out = input_gain x_in + hysteretic_gain z + offset_m with
  dz = dx [1 - (beta sgn(dx z) + gamma) |z|^n] (A = 1), stored as saturation_m = (beta + gamma)^(-1/n)
  (the largest |z|), gamma_over_beta and exponent n; integrated by explicit Euler in input steps of
  at most saturation_m / (8 n), |z| kept <= saturation_m. Inverse: each command solves
  H(x_in) = x_d for the input by bracketing and false position (Illinois) on the model's one-step map from its present state
  (the map is continuous and non-decreasing in x_in when the parameters are invertible).

Every model's state starts "pushed in": as if the input had last moved forward to where it is
(each play operator at x - r_i, z = +saturation_m), as after an insertion.

Online use: `load` reads the `hysteresis.json` that `fit-hysteresis` writes and gives a stateful
`Compensator` whose `command` is O(1) (backlash), O(operators) (PI) or a root search of a few
O(1) model steps per call (Bouc-Wen). Imports numpy only (no ROS, no scipy)::

    from flex_instrument_sim import compensation
    compensator = compensation.load("out/hyst/hysteresis.json")
    compensator.reset(insertion_m)                    # the instrument was last pushed in to here
    target_m = compensator.output_m + 0.002           # 2 mm further along the tube than now
    position_cmd = compensator.command(target_m)      # each control period: send as insertion/position_cmd
"""

from __future__ import annotations

import json
import math
from abc import ABC, abstractmethod
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import ClassVar, Optional, Union

import numpy as np

#: Bouc-Wen: Euler steps per saturation_m / exponent of input travel.
BOUC_WEN_STEPS_PER_SATURATION = 8
#: Bouc-Wen inverse: the search stops when the input bracket is this narrow (m), or the output
#: is this close to the target (m).
BOUC_WEN_INPUT_TOLERANCE_M = 1e-12
BOUC_WEN_OUTPUT_TOLERANCE_M = 1e-13


def play(x_in_m: np.ndarray, thresholds_m: np.ndarray, state_m: np.ndarray) -> np.ndarray:
    """Play operators of half-widths thresholds_m (m) run over x_in_m from state_m (their outputs
    before the first sample); returns (samples, operators) outputs (m)."""
    state = np.array(state_m, dtype=float)
    lower, upper = -np.asarray(thresholds_m, dtype=float), np.asarray(thresholds_m, dtype=float)
    out = np.empty((len(x_in_m), len(state)))
    for k, x in enumerate(np.asarray(x_in_m, dtype=float)):
        state = np.minimum(x + upper, np.maximum(x + lower, state))
        out[k] = state
    return out


def _finite(name: str, value: float) -> float:
    if not math.isfinite(value):
        raise ValueError(f"{name} = {value} is not a finite number")
    return float(value)


@dataclass(frozen=True)
class Backlash:
    """x_out = gain P_{width/2}[x_in] + offset_m: a play of width_m (m) with a gain and offset (m)."""

    width_m: float
    gain: float
    offset_m: float
    name: ClassVar[str] = "backlash"

    def __post_init__(self) -> None:
        if not self.width_m >= 0.0:
            raise ValueError(f"backlash width_m = {self.width_m} must be >= 0")

    @property
    def half_width_m(self) -> float:
        return 0.5 * self.width_m

    def response(self, x_in_m: np.ndarray) -> np.ndarray:
        """x_out (m) over the input, starting pushed in at x_in_m[0]."""
        z = play(x_in_m, [self.half_width_m], [x_in_m[0] - self.half_width_m])[:, 0]
        return self.gain * z + self.offset_m

    def compensator(self, reference_input_m: float) -> "Compensator":
        return BacklashCompensator(self, reference_input_m)


@dataclass(frozen=True)
class PrandtlIshlinskii:
    """x_out = sum_i weights[i] P_{thresholds_m[i]}[x_in] + offset_m (m); thresholds ascending from 0."""

    thresholds_m: tuple[float, ...]
    weights: tuple[float, ...]
    offset_m: float
    name: ClassVar[str] = "prandtl-ishlinskii"

    def __post_init__(self) -> None:
        r = np.asarray(self.thresholds_m)
        if len(r) != len(self.weights) or len(r) == 0:
            raise ValueError(f"{len(r)} thresholds_m and {len(self.weights)} weights: need as many, at least one")
        if r[0] != 0.0 or np.any(np.diff(r) <= 0.0):
            raise ValueError(f"thresholds_m = {list(self.thresholds_m)} must start at 0 and ascend")

    def initial_states_m(self, x_in_m: float) -> np.ndarray:
        """The operators' outputs (m) pushed in to x_in_m."""
        return x_in_m - np.asarray(self.thresholds_m)

    def response(self, x_in_m: np.ndarray) -> np.ndarray:
        """x_out (m) over the input, starting pushed in at x_in_m[0]."""
        z = play(x_in_m, self.thresholds_m, self.initial_states_m(x_in_m[0]))
        return z @ np.asarray(self.weights) + self.offset_m

    def inverse(self) -> "PrandtlIshlinskii":
        """The PI operator with x_in = inverse[x_out] (the classical formula, module doc); needs w_0 > 0."""
        r, w = np.asarray(self.thresholds_m), np.asarray(self.weights)
        if not w[0] > 0.0 or np.any(w < 0.0):
            raise ValueError(f"weights = {list(self.weights)} are not invertible: need w_0 > 0 and every w_i >= 0")
        total = np.cumsum(w)
        r_inv = np.array([np.dot(w[: i + 1], r[i] - r[: i + 1]) for i in range(len(r))])
        w_inv = np.concatenate([[1.0 / w[0]], np.where(w[1:] > 0.0, -w[1:] / (total[1:] * total[:-1]), 0.0)])
        return PrandtlIshlinskii(tuple(r_inv.tolist()), tuple(w_inv.tolist()), -self.offset_m / total[-1])

    def compensator(self, reference_input_m: float) -> "Compensator":
        return PrandtlIshlinskiiCompensator(self, reference_input_m)


@dataclass(frozen=True)
class BoucWen:
    """x_out = input_gain x_in + hysteretic_gain z + offset_m (m), z of the Bouc-Wen law (module
    doc) with A = 1, beta = 1 / ((1 + gamma_over_beta) saturation_m^n), gamma = gamma_over_beta beta."""

    input_gain: float
    hysteretic_gain: float
    offset_m: float
    saturation_m: float
    gamma_over_beta: float
    exponent: float
    name: ClassVar[str] = "bouc-wen"

    def __post_init__(self) -> None:
        if not self.saturation_m > 0.0:
            raise ValueError(f"Bouc-Wen saturation_m = {self.saturation_m} must be > 0")
        if not -1.0 < self.gamma_over_beta <= 1.0:
            raise ValueError(f"Bouc-Wen gamma_over_beta = {self.gamma_over_beta} must be in (-1, 1]")
        if not self.exponent >= 1.0:
            raise ValueError(f"Bouc-Wen exponent = {self.exponent} must be >= 1")

    @property
    def beta(self) -> float:
        """beta, 1/m^n."""
        return 1.0 / ((1.0 + self.gamma_over_beta) * self.saturation_m**self.exponent)

    @property
    def gamma(self) -> float:
        """gamma, 1/m^n."""
        return self.gamma_over_beta * self.beta

    def step(self, z_m: float, dx_m: float) -> float:
        """z (m) after the input moves by dx_m from z_m: Euler steps of at most saturation_m / (8 n)."""
        if dx_m == 0.0:
            return z_m
        limit, n = self.saturation_m, self.exponent
        beta, gamma = self.beta, self.gamma
        largest = limit / (BOUC_WEN_STEPS_PER_SATURATION * n)
        direction = math.copysign(1.0, dx_m)
        left = abs(dx_m)
        while left > 0.0:
            if z_m == direction * limit:  # saturated in the direction of motion: dz/dx = 0 from here
                break
            h = min(largest, left)
            rate = 1.0 - (beta * math.copysign(1.0, direction * z_m) + gamma) * abs(z_m) ** n
            z_m = min(limit, max(-limit, z_m + direction * h * rate))
            left -= h
        return z_m

    def output_m(self, x_in_m: float, z_m: float) -> float:
        return self.input_gain * x_in_m + self.hysteretic_gain * z_m + self.offset_m

    def response(self, x_in_m: np.ndarray) -> np.ndarray:
        """x_out (m) over the input, starting pushed in (z = +saturation_m) at x_in_m[0]."""
        out = np.empty(len(x_in_m))
        z, last = self.saturation_m, float(x_in_m[0])
        for k, x in enumerate(np.asarray(x_in_m, dtype=float).tolist()):
            z = self.step(z, x - last)
            last = x
            out[k] = self.output_m(x, z)
        return out

    def check_invertible(self) -> None:
        """Raise ValueError unless x_out is non-decreasing in x_in (input_gain > 0 and
        input_gain + min(0, hysteretic_gain) max dz/dx >= 0)."""
        steepest = max(1.0, 2.0 / (1.0 + self.gamma_over_beta))
        if not (self.input_gain > 0.0 and self.input_gain + min(0.0, self.hysteretic_gain) * steepest >= -1e-12):
            raise ValueError(f"Bouc-Wen input_gain = {self.input_gain}, hysteretic_gain = {self.hysteretic_gain} "
                             f"(gamma_over_beta = {self.gamma_over_beta}): the output is not monotonic in the input, "
                             "no inverse")

    def compensator(self, reference_input_m: float) -> "Compensator":
        return BoucWenCompensator(self, reference_input_m)


HysteresisModel = Union[Backlash, PrandtlIshlinskii, BoucWen]
MODELS: dict[str, type] = {cls.name: cls for cls in (Backlash, PrandtlIshlinskii, BoucWen)}


class Compensator(ABC):
    """Feed-forward inverse of a model: desired tip travel in, the drive input to command out (m).

    Stateful: call `command` once per control period with the latest desired tip travel (in the
    fit's coordinates: tip arc length along the tube, m); `reset(input_m)` when the instrument has
    been pushed in to input_m (default: where the fit's record started) and rests there."""

    def __init__(self, model: HysteresisModel, reference_input_m: float):
        self.model = model
        self.reference_input_m = reference_input_m
        self.reset()

    @abstractmethod
    def reset(self, input_m: Optional[float] = None) -> None:
        """The instrument last pushed in to input_m (m; default reference_input_m), at rest."""

    @abstractmethod
    def command(self, desired_m: float) -> float:
        """The drive input (m) that the model says puts the tip at desired_m (m)."""

    @property
    @abstractmethod
    def output_m(self) -> float:
        """Where the model has the tip now (m): after reset, where it rests; after a command, its target."""


class BacklashCompensator(Compensator):
    """The backlash inverse: jumps the play (width_m) at each reversal of the desired motion."""

    model: Backlash

    def __init__(self, model: Backlash, reference_input_m: float):
        if not model.gain > 0.0:
            raise ValueError(f"backlash gain = {model.gain} must be > 0 to be inverted")
        super().__init__(model, reference_input_m)

    def reset(self, input_m: Optional[float] = None) -> None:
        self.input_m = self.reference_input_m if input_m is None else _finite("input_m", input_m)
        self._z = self.input_m - self.model.half_width_m

    def command(self, desired_m: float) -> float:
        z = (_finite("desired_m", desired_m) - self.model.offset_m) / self.model.gain
        if z > self._z:
            self.input_m = z + self.model.half_width_m
        elif z < self._z:
            self.input_m = z - self.model.half_width_m
        self._z = z
        return self.input_m

    @property
    def output_m(self) -> float:
        return self.model.gain * self._z + self.model.offset_m


class PrandtlIshlinskiiCompensator(Compensator):
    """The inverse PI operator (`PrandtlIshlinskii.inverse`) run on the desired tip travel."""

    model: PrandtlIshlinskii

    def __init__(self, model: PrandtlIshlinskii, reference_input_m: float):
        self.inverse = model.inverse()
        self._thresholds = np.asarray(self.inverse.thresholds_m)
        self._weights = np.asarray(self.inverse.weights)
        super().__init__(model, reference_input_m)

    def reset(self, input_m: Optional[float] = None) -> None:
        start = self.reference_input_m if input_m is None else _finite("input_m", input_m)
        self._desired = float(np.dot(self.model.weights, self.model.initial_states_m(start))) + self.model.offset_m
        self._z = self._desired - self._thresholds  # the inverse, pushed in at the output it rests at

    def command(self, desired_m: float) -> float:
        self._desired = _finite("desired_m", desired_m)
        self._z = np.minimum(self._desired + self._thresholds, np.maximum(self._desired - self._thresholds, self._z))
        return float(np.dot(self._weights, self._z)) + self.inverse.offset_m

    @property
    def output_m(self) -> float:
        return self._desired


class BoucWenCompensator(Compensator):
    """Solves the Bouc-Wen model for the input at each command (false position on its one-step map)."""

    model: BoucWen

    def __init__(self, model: BoucWen, reference_input_m: float):
        model.check_invertible()
        super().__init__(model, reference_input_m)

    def reset(self, input_m: Optional[float] = None) -> None:
        self.input_m = self.reference_input_m if input_m is None else _finite("input_m", input_m)
        self._z = self.model.saturation_m

    def _output_after(self, dx_m: float) -> float:
        return self.model.output_m(self.input_m + dx_m, self.model.step(self._z, dx_m))

    def command(self, desired_m: float) -> float:
        error = _finite("desired_m", desired_m) - self.output_m
        if error == 0.0:
            return self.input_m
        direction = math.copysign(1.0, error)
        # Bracket the input step: widen it (from what the input gain alone would need) until the
        # output reaches the target; near falls short (residual < 0), far reaches it (>= 0).
        near, near_residual = 0.0, -abs(error)
        far = direction * max(abs(error) / self.model.input_gain, BOUC_WEN_INPUT_TOLERANCE_M)
        far_residual = direction * (self._output_after(far) - desired_m)
        while far_residual < 0.0:
            near, near_residual, far = far, far_residual, 2.0 * far
            far_residual = direction * (self._output_after(far) - desired_m)
        # False position, Illinois variant (the residual is monotonic in the step): the end kept
        # twice in a row has its residual halved; a guess outside the bracket is bisected.
        moved = ""  # the end the last guess replaced
        while abs(far - near) > BOUC_WEN_INPUT_TOLERANCE_M and far_residual > BOUC_WEN_OUTPUT_TOLERANCE_M:
            middle = far - far_residual * (far - near) / (far_residual - near_residual)
            if not min(near, far) < middle < max(near, far):
                middle = 0.5 * (near + far)
            residual = direction * (self._output_after(middle) - desired_m)
            if residual < 0.0:
                near, near_residual = middle, residual
                far_residual, moved = (0.5 * far_residual if moved == "near" else far_residual), "near"
            else:
                far, far_residual = middle, residual
                near_residual, moved = (0.5 * near_residual if moved == "far" else near_residual), "far"
        self._z = self.model.step(self._z, far)
        self.input_m += far
        return self.input_m

    @property
    def output_m(self) -> float:
        return self.model.output_m(self.input_m, self._z)


def model_from_dict(name: str, parameters: dict) -> HysteresisModel:
    """A model from its name and parameters as `parameters_dict` writes them."""
    if name not in MODELS:
        raise ValueError(f"model {name!r} is not one of {', '.join(MODELS)}")
    cls = MODELS[name]
    try:
        values = {key: tuple(value) if isinstance(value, list) else value for key, value in parameters.items()}
        return cls(**values)
    except TypeError as error:
        raise ValueError(f"{name} parameters {sorted(parameters)}: {error}") from None


def parameters_dict(model: HysteresisModel) -> dict:
    """The model's parameters as JSON values (names with units)."""
    return {key: list(value) if isinstance(value, tuple) else value for key, value in asdict(model).items()}


def load(path: Union[str, Path]) -> Compensator:
    """The compensator of a `hysteresis.json` written by `fit-hysteresis` (keys `model`,
    `parameters`, `reference_input_m`), reset to the fit's first input."""
    data = json.loads(Path(path).read_text())
    try:
        name, parameters, reference = data["model"], data["parameters"], data["reference_input_m"]
    except KeyError as error:
        raise ValueError(f"{path}: no {error.args[0]!r}: not a hysteresis.json of fit-hysteresis") from None
    return model_from_dict(name, parameters).compensator(float(reference))
