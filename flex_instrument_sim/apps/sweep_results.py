"""A sweep's table and figures from its outcomes: results.csv, one row per case (case_id, a column
per override key named as in the sweep file, the summary's metrics with nested keys joined by
dots, wall_time_s, worker, error), and figures/<metric>.png of each numeric metric that varies
against each swept key."""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Any, Mapping, Sequence

from ..analysis.sweep_figures import is_number, metric_figures
from ..core.config import value_text
from .sweep import CaseOutcome

#: Summary entries that are not metric columns: the case's own record, and the run's last columns.
NOT_METRICS = ("case", "wall_time_s", "worker")


def flatten(summary: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested mappings as one, keys joined by dots: {"a": {"b": 1}} -> {"a.b": 1}."""
    flat: dict[str, Any] = {}
    for key, value in summary.items():
        if isinstance(value, Mapping):
            flat.update(flatten(value, f"{prefix}{key}."))
        else:
            flat[f"{prefix}{key}"] = value
    return flat


def write_results(outcomes: Sequence[CaseOutcome], out: Path) -> tuple[Path, list[Path]]:
    """out/results.csv and out/figures/<metric>.png for each numeric metric (and wall_time_s)
    that varies across the cases; returns the table's path and the figures'."""
    keys = list(dict.fromkeys(key for outcome in outcomes for key in outcome.case.overrides))
    metrics_of = [flatten({k: v for k, v in (o.summary or {}).items() if k not in NOT_METRICS}) for o in outcomes]
    metrics = list(dict.fromkeys(name for flat in metrics_of for name in flat))
    rows = []
    for outcome, flat in zip(outcomes, metrics_of):
        rows.append({"case_id": outcome.case.case_id, **outcome.case.overrides,
                     **{name: flat.get(name) for name in metrics},
                     "wall_time_s": outcome.wall_time_s, "worker": outcome.worker, "error": outcome.error})
    columns = ["case_id", *keys, *metrics, "wall_time_s", "worker", "error"]
    out.mkdir(parents=True, exist_ok=True)
    table = out / "results.csv"

    def cell(row: dict, column: str) -> Any:
        if column in keys:  # as the sweep file gave it (a case that does not set it: empty)
            return value_text(row[column]) if column in row else ""
        return "" if row[column] is None else row[column]

    with open(table, "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(columns)
        writer.writerows([cell(row, column) for column in columns] for row in rows)
    varying = [name for name in [*metrics, "wall_time_s"]
               if all(row[name] is None or is_number(row[name]) for row in rows)
               and len({row[name] for row in rows if row[name] is not None}) > 1]
    return table, metric_figures(rows, keys, varying, out / "figures") if keys else []
