"""`identify`: fit config keys so that simulating a base scenario with a measured insertion
reproduces the measured outputs.

The measured insertion replaces the base's drive profile (a `SampledProfile` from the first sample;
the base's initial shape stays, so the base should start the way the measured run did), and the
simulation records about as often as the measurement samples. The residual is that of
`analysis.comparison`. The search runs in unit coordinates of each key's bounds (`fit_keys`), every
batch of points one set of cases on the sweep engine's Dask client, each point simulated once:

1. global: differential evolution (scipy), `population_per_key` points per key from a Latin
   hypercube, `generations` generations more, each generation one batch (vectorized, deferred
   updating), no polish;
2. local: Nelder-Mead (scipy, bounded) from the best point so far, one simulation at a time (the
   method is sequential). Least squares on the residual vector, its forward differences one batch,
   stalled here: shifting a stick-slip event in time makes the force's difference far from linear
   in the parameters, and its steps shrank to nothing in the valley where mu and the wall
   stiffness trade off; the simplex follows that valley.

The result is the best point simulated in either stage.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Optional, Sequence, Union

import numpy as np
import yaml
from distributed import Client
from scipy.optimize import differential_evolution, minimize

from ..analysis.comparison import Target, prepared, residual
from ..analysis.fit_figure import measured_vs_fitted
from ..analysis.measured import Measured, MeasuredError, load_measured
from ..core.config import ConfigError, Scenario, load_scenario, merge, nest, resolve_config
from ..core.simulation import TimeSeries
from ..physics import SampledProfile
from .errors import IdentifyError
from .fit_keys import FitKey, fit_keys, parse_bounds
from .sweep import Case, run_cases

#: The window the outputs are averaged over before comparing (s): wide enough to average out the
#: drive force's chaotic spikes at a stiff wall (0 keeps the fast transients, where a soft wall's
#: stiffness shows).
SMOOTHING_S = 0.05
#: The residual of a point whose scenario or simulation failed (an output off by ten times its spread).
FAILED_RESIDUAL = 10.0


@dataclass(frozen=True)
class FitSettings:
    """The search's budget: differential evolution's population per key and its generations (after
    the first), the local stage's simulations and the size of its first simplex (in unit
    coordinates), and the random seed."""

    population_per_key: int = 8
    generations: int = 3
    local_evaluations: int = 40
    simplex_step: float = 0.05
    seed: int = 0


@dataclass(frozen=True)
class Fit:
    """An identification set up and checked, before anything runs: the base (path and scenario),
    the measured run, the keys, the base driven by the measured insertion, and the target."""

    base_path: Path
    base: Scenario
    measured: Measured
    keys: tuple[FitKey, ...]
    driven: Scenario
    target: Target


@dataclass(frozen=True)
class Evaluation:
    """One simulated point: its number (from 0), stage, values (key -> value), residual, each
    output's normalised RMS difference, and its error (None if it ran)."""

    number: int
    stage: str
    values: dict[str, float]
    residual: float
    nrms: dict[str, float]
    error: Optional[str] = None


@dataclass(frozen=True)
class Stage:
    """What one stage did: its name, the points it simulated, its wall time (s), the best point
    after it and the optimiser's closing message."""

    name: str
    evaluations: int
    wall_time_s: float
    best: Evaluation
    message: str


@dataclass(frozen=True)
class Identified:
    """The outcome: the best point, the stages, every evaluation, the fit's wall time (s), the Dask
    workers it ran on and the best point's simulation."""

    best: Evaluation
    stages: tuple[Stage, ...]
    evaluations: tuple[Evaluation, ...]
    wall_time_s: float
    workers: int
    fitted: TimeSeries


def prepare(measured_path: Path, base: Union[str, Path], keys: Sequence[str], bounds: Sequence[str] = (),
            smoothing_s: float = SMOOTHING_S) -> Fit:
    """Check everything before anything runs: the base scenario (a path or a packaged name), the
    keys and their bounds (`KEY=LO,HI` texts), the measured run (its insertion within the base's
    insertion range); the outputs are compared averaged over smoothing_s (s). IdentifyError or
    ConfigError naming what is wrong."""
    if not keys:
        raise IdentifyError("--fit needs at least one key, e.g. --fit friction.mu")
    base_path = resolve_config(base)
    scenario = load_scenario(base_path)
    chosen = fit_keys(base_path, scenario, list(keys), parse_bounds(bounds))
    try:
        measured = load_measured(measured_path, scenario.tube)
        target = Target.of(measured, smoothing_s)
    except MeasuredError as error:
        raise IdentifyError(str(error)) from None
    spacing_s = float(np.median(np.diff(measured.time_s)))
    every = max(1, round(spacing_s / scenario.solver.time_step_s))
    driven = dataclasses.replace(scenario.driven_by(SampledProfile(measured.time_s, measured.insertion_m)),
                                 record_every_n_steps=every)
    return Fit(base_path, scenario, measured, chosen, driven, target)


class _Objective:
    """Unit points to residuals, each point simulated once, in batches on the client."""

    def __init__(self, fit: Fit, client: Client, on_batch: Optional[Callable[[str, int, Evaluation], None]]):
        self.fit, self.client, self.on_batch = fit, client, on_batch
        self.stage = "global"
        self.evaluations: list[Evaluation] = []
        self.best: Optional[Evaluation] = None
        self.best_series: Optional[TimeSeries] = None
        self._done: dict[tuple[float, ...], float] = {}

    def residuals(self, points: Sequence[np.ndarray]) -> list[float]:
        """The residual of each point (unit coordinates), simulating those not done yet as one batch."""
        keys = [tuple(float(u) for u in np.clip(point, 0.0, 1.0)) for point in points]
        fresh = [key for key in dict.fromkeys(keys) if key not in self._done]
        cases: dict[str, tuple[tuple[float, ...], int]] = {}  # case id -> (point, evaluation number)
        runs = []
        for point in fresh:
            number = len(self.evaluations) + len(runs)
            values = {key.key: key.value(u) for key, u in zip(self.fit.keys, point)}
            try:
                scenario = self._scenario(values)
            except ConfigError as error:  # say, mu_s below mu_c: a point outside what the model allows
                self._record(point, Evaluation(number, self.stage, values, FAILED_RESIDUAL, {}, str(error)))
                continue
            runs.append(Case(f"eval-{number:05d}", scenario, values))
            cases[runs[-1].case_id] = (point, number)
        for outcome in run_cases(runs, None, self.client, resume=False, keep_series=True) if runs else ():
            point, number = cases[outcome.case.case_id]
            values = dict(outcome.case.overrides)
            if outcome.error is not None:
                self._record(point, Evaluation(number, self.stage, values, FAILED_RESIDUAL, {}, outcome.error))
                continue
            nrms = self.fit.target.nrms(outcome.series)
            self._record(point, Evaluation(number, self.stage, values, residual(nrms), nrms), outcome.series)
        if fresh and self.on_batch is not None:
            self.on_batch(self.stage, len(fresh), self.best)
        return [self._done[key] for key in keys]

    def _scenario(self, values: dict[str, float]) -> Scenario:
        """The base with the values, driven as the measured run was."""
        overrides: dict = {}
        for key, value in values.items():
            overrides = merge(overrides, nest(key, value))
        driven = self.fit.driven
        return dataclasses.replace(load_scenario(self.fit.base_path, overrides), drive=driven.drive,
                                   initial=driven.initial, record_every_n_steps=driven.record_every_n_steps)

    def _record(self, point: tuple[float, ...], evaluation: Evaluation, series: Optional[TimeSeries] = None) -> None:
        self._done[point] = evaluation.residual
        self.evaluations.append(evaluation)
        if series is not None and (self.best is None or evaluation.residual < self.best.residual):
            self.best, self.best_series = evaluation, series


def run_fit(fit: Fit, client: Client, settings: FitSettings = FitSettings(),
            on_batch: Optional[Callable[[str, int, Evaluation], None]] = None) -> Identified:
    """The two stages on the client (see the module doc); on_batch(stage, points simulated, best
    so far) after each batch. IdentifyError if no point could be simulated."""
    started = time.perf_counter()
    objective = _Objective(fit, client, on_batch)
    n = len(fit.keys)
    stages = []

    def population_cost(x: np.ndarray) -> np.ndarray:  # x: (keys, points)
        return np.array(objective.residuals(list(x.T)))

    global_result = differential_evolution(
        population_cost, [(0.0, 1.0)] * n, popsize=settings.population_per_key, maxiter=settings.generations,
        init="latinhypercube", polish=False, vectorized=True, updating="deferred", rng=settings.seed)
    stages.append(_stage(objective, "global", started, global_result.message))
    if objective.best is None:
        raise IdentifyError(f"no simulation of the {len(objective.evaluations)} points tried ran: "
                            f"{objective.evaluations[0].error}")

    objective.stage = "local"
    local_started = time.perf_counter()
    start = np.array([key.unit(objective.best.values[key.key]) for key in fit.keys])
    simplex = [start] + [start + (settings.simplex_step if u + settings.simplex_step <= 1.0 else -settings.simplex_step)
                         * np.eye(n)[j] for j, u in enumerate(start)]
    local_result = minimize(lambda u: objective.residuals([u])[0], start, method="Nelder-Mead",
                            bounds=[(0.0, 1.0)] * n, options={"maxfev": settings.local_evaluations, "xatol": 1e-4,
                                                              "fatol": 1e-6, "initial_simplex": np.array(simplex)})
    stages.append(_stage(objective, "local", local_started, local_result.message))
    workers = len(client.scheduler_info()["workers"])
    return Identified(objective.best, tuple(stages), tuple(objective.evaluations), time.perf_counter() - started,
                      workers, objective.best_series)


def _stage(objective: _Objective, name: str, started: float, message: str) -> Stage:
    count = sum(evaluation.stage == name for evaluation in objective.evaluations)
    return Stage(name, count, time.perf_counter() - started, objective.best, message)


def write_outputs(fit: Fit, identified: Identified, out: Path, total_wall_time_s: float) -> list[Path]:
    """out/identified.json (values, residual, evaluations, wall times, stages), identified.yaml
    (the base with the values, loadable as a scenario), evaluations.csv (one row per point) and
    measured_vs_fitted.png; returns their paths."""
    out.mkdir(parents=True, exist_ok=True)
    best = identified.best
    written = [out / name for name in ("identified.json", "identified.yaml", "evaluations.csv", "measured_vs_fitted.png")]
    summary = {
        "measured": fit.measured.source,
        "base": str(fit.base_path),
        "values": best.values,
        "residual": best.residual,
        "nrms": best.nrms,
        "evaluations": len(identified.evaluations),
        "failed_evaluations": sum(e.error is not None for e in identified.evaluations),
        "wall_time_s": identified.wall_time_s,
        "total_wall_time_s": total_wall_time_s,
        "workers": identified.workers,
        "bounds": {key.key: {"low": key.bounds.low, "high": key.bounds.high, "scale": "log" if key.bounds.log else "linear"}
                   for key in fit.keys},
        "stages": [{"name": stage.name, "evaluations": stage.evaluations, "wall_time_s": stage.wall_time_s,
                    "residual": stage.best.residual, "values": stage.best.values, "message": stage.message}
                   for stage in identified.stages],
        "smoothing_s": fit.target.smoothing_s,
        "samples": len(fit.measured.time_s),
    }
    written[0].write_text(json.dumps(summary, indent=2) + "\n")
    data: dict = dict(fit.base.data)
    for key, value in best.values.items():
        data = merge(data, nest(key, value))
    fitted = ", ".join(f"{key} = {value:.6g}" for key, value in best.values.items())
    data["name"] = f"{fit.base.name}_identified"
    data["description"] = f"{fit.base.name} with {fitted}, identified from {fit.measured.source}"
    written[1].write_text(f"# flex-instrument-sim identify: {fit.base_path} with {fitted} (residual {best.residual:.4g})\n"
                          + yaml.safe_dump(data, sort_keys=False))
    _write_evaluations(fit, identified.evaluations, written[2])
    time_s = fit.target.time_s
    simulated = fit.target.simulated(identified.fitted)
    curves = {name: (prepared(name, time_s, values, 0.0), fit.target.outputs[name], simulated[name])
              for name, values in fit.measured.outputs().items()}
    measured_vs_fitted(time_s, fit.measured.insertion_m, curves, written[3],
                       f"{fit.base.name}: {fitted} (residual {best.residual:.3g})")
    return written


def _write_evaluations(fit: Fit, evaluations: Sequence[Evaluation], path: Path) -> None:
    keys = [key.key for key in fit.keys]
    outputs = list(fit.target.outputs)
    with open(path, "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["number", "stage", *keys, "residual", *(f"nrms_{name}" for name in outputs), "error"])
        for e in evaluations:
            writer.writerow([e.number, e.stage, *(e.values[key] for key in keys), e.residual,
                             *(e.nrms.get(name, "") for name in outputs), e.error or ""])
