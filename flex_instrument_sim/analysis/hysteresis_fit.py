"""Fitting the compensation models (flex_instrument_sim.compensation) to a measured record of
input x_in and tip travel x_out (m).

Every model starts pushed in at the record's first input, but the friction state the record
really started in is not known: the residual counts from the input's first reversal on (by then
the motion before it has set every operator narrower than that motion). The fits use at most
MAX_FIT_SAMPLES samples spread evenly over the record; the RMS is over every counted sample.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares, minimize_scalar, nnls

from ..compensation import Backlash, BoucWen, HysteresisModel, PrandtlIshlinskii, play

MAX_FIT_SAMPLES = 4000
#: Motion (m) below which the input counts as standing still when looking for its first reversal.
STANDSTILL_M = 1e-9
#: Backlash: widths tried on a grid before the bounded refinement (up to the input's range).
BACKLASH_GRID = 200
#: PI: operators, thresholds spread evenly from 0 to this fraction of the input's amplitude.
PI_OPERATORS = 10
PI_THRESHOLD_SPAN = 0.5
#: PI: w_0 at least this fraction of the record's overall gain. A dead band (w_0 = 0) has no PI
#: inverse; this bounds the inverse's slope just after a reversal at 1 / 0.05 = 20.
PI_MIN_INITIAL_WEIGHT = 0.05
#: Bouc-Wen: at most this many samples in the nonlinear fit, and its evaluation budget.
BOUC_WEN_SAMPLES = 1500
BOUC_WEN_MAX_EVALUATIONS = 400


class FitError(ValueError):
    """A record a model cannot be fitted to; the message says what is wrong with it."""


@dataclass(frozen=True)
class Record:
    """Input x_in and output x_out (m) over time (s); the fit counts samples from `counted_from`
    (the input's first reversal) on."""

    time_s: np.ndarray
    x_in_m: np.ndarray
    x_out_m: np.ndarray
    counted_from: int

    @classmethod
    def of(cls, time_s: np.ndarray, x_in_m: np.ndarray, x_out_m: np.ndarray, what: str) -> "Record":
        """The record, counted from the input's first reversal; FitError naming `what` if it has none."""
        moves = np.flatnonzero(np.abs(np.diff(x_in_m)) > STANDSTILL_M)
        directions = np.sign(np.diff(x_in_m)[moves])
        reversals = moves[np.flatnonzero(directions != directions[0])] if moves.size else moves
        if reversals.size == 0:
            span = float(np.ptp(x_in_m)) if len(x_in_m) else 0.0
            raise FitError(f"{what}: the input never reverses (it moves {span:.4g} m one way): no hysteresis loop to fit")
        return cls(time_s, x_in_m, x_out_m, int(reversals[0]))

    @property
    def counted(self) -> slice:
        return slice(self.counted_from, None)

    @property
    def amplitude_m(self) -> float:
        """Half the input's range over the counted samples."""
        return 0.5 * float(np.ptp(self.x_in_m[self.counted]))

    def thinned(self, most: int) -> "Record":
        """At most `most` samples, evenly spread, the first counted one kept."""
        keep = np.unique(np.concatenate([np.linspace(0, len(self.time_s) - 1, min(most, len(self.time_s))).astype(int),
                                         [self.counted_from]]))
        return Record(self.time_s[keep], self.x_in_m[keep], self.x_out_m[keep], int(np.searchsorted(keep, self.counted_from)))


@dataclass(frozen=True)
class Fit:
    """A fitted model, its response over the whole record (m) and its RMS error over the counted part (m)."""

    model: HysteresisModel
    response_m: np.ndarray
    rms_m: float


def evaluate(model: HysteresisModel, record: Record) -> Fit:
    response = model.response(record.x_in_m)
    error = response[record.counted] - record.x_out_m[record.counted]
    return Fit(model, response, float(np.sqrt(np.mean(error**2))))


def fit(name: str, record: Record) -> Fit:
    """Fit the model called name (backlash, prandtl-ishlinskii, bouc-wen) to the record."""
    fitters = {Backlash.name: fit_backlash, PrandtlIshlinskii.name: fit_prandtl_ishlinskii, BoucWen.name: fit_bouc_wen}
    if name not in fitters:
        raise FitError(f"model {name!r} is not one of {', '.join(fitters)}")
    return evaluate(fitters[name](record.thinned(MAX_FIT_SAMPLES)), record)


def _linear(columns: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, float]:
    """Least-squares coefficients of target on columns (samples, k) and the residual's sum of squares."""
    coefficients, *_ = np.linalg.lstsq(columns, target, rcond=None)
    return coefficients, float(np.sum((columns @ coefficients - target) ** 2))


def fit_backlash(record: Record) -> Backlash:
    """Width by a grid and a bounded refinement; for each width, gain and offset by linear least
    squares (in coordinates from the record's first sample, for conditioning)."""
    x0, y0, counted = record.x_in_m[0], record.x_out_m[0], record.counted
    target = record.x_out_m[counted] - y0

    def solve(half_width_m: float) -> tuple[np.ndarray, float]:
        z = play(record.x_in_m, [half_width_m], [x0 - half_width_m])[counted, 0] - x0
        return _linear(np.column_stack([z, np.ones_like(z)]), target)

    largest = float(np.ptp(record.x_in_m[counted]))
    grid = np.linspace(0.0, 0.5 * largest, BACKLASH_GRID + 1)
    plays = play(record.x_in_m, grid, x0 - grid)[counted] - x0
    costs = [_linear(np.column_stack([plays[:, i], np.ones(len(target))]), target)[1] for i in range(len(grid))]
    best = int(np.argmin(costs))
    step = grid[1] - grid[0]
    refined = minimize_scalar(lambda a: solve(a)[1], bounds=(max(0.0, grid[best] - step), grid[best] + step),
                              method="bounded", options={"xatol": 1e-3 * step})
    half_width = float(refined.x) if refined.fun < costs[best] else float(grid[best])
    (gain, offset), _ = solve(half_width)
    if not gain > 0.0:
        raise FitError(f"the fitted backlash gain = {gain:.4g} is not positive: the tip does not follow the input")
    return Backlash(2.0 * half_width, float(gain), float(offset + y0 - gain * x0))


def _overall_gain(record: Record) -> float:
    """Slope (m/m) of the least-squares line of output on input over the counted samples."""
    counted = record.counted
    return float(np.polyfit(record.x_in_m[counted], record.x_out_m[counted], 1)[0])


def fit_prandtl_ishlinskii(record: Record) -> PrandtlIshlinskii:
    """Weights >= 0 by non-negative least squares (scipy.optimize.nnls) on PI_OPERATORS play
    operators, w_0 >= PI_MIN_INITIAL_WEIGHT x the overall gain; the offset as two non-negative
    columns (+1, -1)."""
    gain = _overall_gain(record)
    if not gain > 0.0:
        raise FitError(f"the record's overall gain = {gain:.4g} is not positive: the tip does not follow the input")
    thresholds = np.arange(PI_OPERATORS) * PI_THRESHOLD_SPAN * record.amplitude_m / PI_OPERATORS
    x0, y0, counted = record.x_in_m[0], record.x_out_m[0], record.counted
    plays = play(record.x_in_m, thresholds, x0 - thresholds)[counted] - x0
    floor = PI_MIN_INITIAL_WEIGHT * gain
    target = record.x_out_m[counted] - y0 - floor * plays[:, 0]
    ones = np.ones((len(target), 1))
    solution, _ = nnls(np.hstack([plays, ones, -ones]), target)
    weights = solution[:PI_OPERATORS].copy()
    weights[0] += floor
    offset = solution[PI_OPERATORS] - solution[PI_OPERATORS + 1]
    return PrandtlIshlinskii(tuple(thresholds.tolist()), tuple(weights.tolist()),
                             float(offset + y0 - np.sum(weights) * x0))


def _bouc_wen(theta: np.ndarray, x0: float, y0: float) -> BoucWen:
    """The model of the fit's parameters (input gain, mu, offset from (x0, y0), saturation,
    gamma/beta, n): hysteretic_gain = -mu input_gain (1 + gamma/beta) / 2, mu <= 1 keeps it invertible."""
    gain, mu, offset, saturation, ratio, exponent = theta
    return BoucWen(float(gain), float(-mu * gain * (1.0 + ratio) / 2.0), float(offset + y0 - gain * x0),
                   float(saturation), float(ratio), float(exponent))


def fit_bouc_wen(record: Record) -> BoucWen:
    """scipy.optimize.least_squares on the model's simulated output, started from the backlash fit
    (z saturating at its half width: x_out = gain (x_in - z) + offset is then a rounded backlash)."""
    start = fit_backlash(record)
    sample = record.thinned(BOUC_WEN_SAMPLES)
    x0, y0 = sample.x_in_m[0], sample.x_out_m[0]
    amplitude = max(record.amplitude_m, 1e-9)
    saturation = min(max(start.half_width_m, 1e-3 * amplitude), amplitude)
    mu, ratio, exponent = 0.95, 0.95, 3.0
    # The backlash's forward branch gain (x - a) + offset, from the saturated Bouc-Wen state.
    offset = start.offset_m - start.gain * start.half_width_m + start.gain * mu * (1 + ratio) / 2 * saturation
    theta = np.array([start.gain, mu, offset - y0 + start.gain * x0, saturation, ratio, exponent])
    lower = [1e-6, -2.0, -np.inf, 1e-4 * amplitude, -0.95, 1.0]
    upper = [10.0 * max(start.gain, 1.0), 1.0, np.inf, 2.0 * amplitude, 1.0, 20.0]
    counted = sample.counted

    def residual(parameters: np.ndarray) -> np.ndarray:
        return _bouc_wen(parameters, x0, y0).response(sample.x_in_m)[counted] - sample.x_out_m[counted]

    solution = least_squares(residual, np.clip(theta, lower, upper), bounds=(lower, upper), x_scale="jac",
                             max_nfev=BOUC_WEN_MAX_EVALUATIONS)
    return _bouc_wen(solution.x, x0, y0)
