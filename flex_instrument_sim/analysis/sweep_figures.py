"""A sweep's figures: each numeric metric against each swept key (PNG, matplotlib's Agg backend)."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping, Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from ..core.config import value_text  # noqa: E402

#: Most lines a panel names in its legend; past that the lines go unnamed.
MAX_LEGEND = 8


def is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def metric_figures(rows: Sequence[Mapping[str, Any]], keys: Sequence[str], metrics: Sequence[str],
                   out: Path) -> list[Path]:
    """out/<metric>.png for each metric: a panel per swept key with the metric against that key's
    values (a line over a number axis if they are all numbers, else points over one tick per
    value), one colour per combination of the other keys' values. A row holds a key only where its case sets it, and
    None for a metric it lacks (a failed case): those points are left out. Returns the paths."""
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for metric in metrics:
        fig, axes = plt.subplots(1, len(keys), figsize=(4.8 * len(keys), 3.8), squeeze=False)
        for ax, key in zip(axes[0], keys):
            _panel(ax, rows, key, [other for other in keys if other != key], metric)
        fig.suptitle(metric)
        fig.tight_layout()
        path = out / f"{metric}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path)
    return written


def _panel(ax, rows: Sequence[Mapping[str, Any]], key: str, others: Sequence[str], metric: str) -> None:
    values = [row[key] for row in rows if key in row]
    numeric = all(is_number(value) for value in values)
    ticks = list(dict.fromkeys(value_text(value) for value in values))
    lines: dict[str, list[tuple[float, float]]] = {}
    for row in rows:
        if key not in row or row.get(metric) is None:
            continue
        x = float(row[key]) if numeric else ticks.index(value_text(row[key]))
        label = ", ".join(f"{other}={value_text(row[other])}" for other in others if other in row) or metric
        lines.setdefault(label, []).append((x, float(row[metric])))
    for label, points in lines.items():
        points.sort()
        ax.plot([p[0] for p in points], [p[1] for p in points], "o-" if numeric else "o", ms=5, lw=1.0, label=label)
    if not numeric:
        ax.set_xticks(range(len(ticks)), ticks, rotation=20)
        ax.set_xlim(-0.5, len(ticks) - 0.5)
    ax.set(xlabel=key, ylabel=metric)
    ax.grid(alpha=0.3)
    if 1 < len(lines) <= MAX_LEGEND:
        ax.legend(fontsize=7)
