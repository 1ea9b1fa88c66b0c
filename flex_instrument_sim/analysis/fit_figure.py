"""The identification's figure: the measured run against the fitted simulation (PNG, Agg backend)."""

from __future__ import annotations

from pathlib import Path
from typing import Mapping

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

#: Each output's axis label.
LABELS = {"drive_force_n": "drive force, N", "tip_travel_m": "tip travel along the tube, m"}


def measured_vs_fitted(time_s: np.ndarray, insertion_m: np.ndarray,
                       outputs: Mapping[str, tuple[np.ndarray, np.ndarray, np.ndarray]], path: Path, title: str) -> None:
    """The insertion (m, the input) over time (s), then one panel per output: measured as it was
    and as compared (averaged), and the fitted simulation as compared; outputs: name ->
    (measured, measured as compared, fitted as compared), on time_s."""
    fig, axes = plt.subplots(1 + len(outputs), 1, figsize=(8, 2.2 + 2.4 * len(outputs)), sharex=True)
    axes[0].plot(time_s, insertion_m, "k-", lw=0.8)
    axes[0].set(ylabel="insertion, m", title=title)
    for ax, (name, (measured, compared, fitted)) in zip(axes[1:], outputs.items()):
        ax.plot(time_s, measured, color="0.75", lw=0.6, label="measured")
        ax.plot(time_s, compared, "k-", lw=1.0, label="measured, as compared")
        ax.plot(time_s, fitted, "r--", lw=1.0, label="fitted, as compared")
        ax.set(ylabel=LABELS[name])
        ax.legend(fontsize=7)
    axes[-1].set(xlabel="time, s")
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)
