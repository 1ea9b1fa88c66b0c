"""The paper's figures redrawn from a run (PNG, matplotlib's Agg backend: no display needed)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ..physics import Tube  # noqa: E402
from ..core.simulation import TimeSeries  # noqa: E402
from .numbering import DISTAL_NODES, node_index, node_label, paper_number  # noqa: E402


def _tube_outline(ax, tube: Tube) -> None:
    """The centre line in the XY plane, with the walls for a planar tube (a 3-D one: its projection)."""
    centre = tube.centre_line() if tube.planar else tube.centre_line_3d()
    ax.plot(centre[:, 0], centre[:, 1], "k-.", lw=0.8, label="centre line")
    if not tube.planar:
        return
    for offset in (tube.inner_offset_m, tube.outer_offset_m):
        for wall in tube.walls(offset):
            ax.plot(wall[:, 0], wall[:, 1], color="0.6" if offset == tube.outer_offset_m else "0.8", lw=0.6)


def node_paths(series: TimeSeries, tube: Tube, path: Path, title: str) -> None:
    """Figs. 7 and 9: paths of the two distal nodes with the wall force on them."""
    fig, ax = plt.subplots(figsize=(6, 6))
    _tube_outline(ax, tube)
    forces = series.contact_force_n
    scale = 0.05 / max(np.max(np.abs(forces[:, -2:])), 1e-12)
    every = max(1, len(series) // 40)
    n_nodes = forces.shape[1]
    for number, colour in zip(DISTAL_NODES[:2], ("tab:blue", "tab:red")):
        node = node_index(number, n_nodes)
        xy = series.node_positions_m[:, node]
        ax.plot(xy[:, 0], xy[:, 1], color=colour, lw=1.0, label=f"X{number} path")
        ax.quiver(xy[::every, 0], xy[::every, 1], forces[::every, node, 0] * scale, forces[::every, node, 1] * scale,
                  color=colour, angles="xy", scale_units="xy", scale=1, width=0.003, label=f"F{number}")
    ax.set(xlabel="x-axis, m", ylabel="y-axis, m", title=title, aspect="equal")
    ax.legend(loc="best", fontsize=8)
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)


def distal_forces(series: TimeSeries, path: Path, title: str) -> None:
    """Figs. 8 and 10: force magnitude at the four distal nodes over time."""
    fig, ax = plt.subplots(figsize=(7, 4))
    magnitude = series.contact_force_magnitude_n()
    for number in DISTAL_NODES:
        ax.plot(series["time_s"], magnitude[:, node_index(number, magnitude.shape[1])], lw=0.8, label=node_label(number))
    ax.set(xlabel="Time, s", ylabel="Force, N", title=title)
    ax.legend(fontsize=8)
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)


def final_forces(series: TimeSeries, tube: Tube, path: Path, title: str) -> None:
    """Fig. 11: the instrument's shape and the force at every node at the end of the run."""
    fig, ax = plt.subplots(figsize=(6, 6))
    _tube_outline(ax, tube)
    xy, force = series.node_positions_m[-1], series.contact_force_n[-1]
    ax.plot(xy[:, 0], xy[:, 1], "o-", color="tab:green", ms=3, lw=1.0, label="instrument")
    scale = 0.05 / max(np.max(np.abs(force)), 1e-12)
    ax.quiver(xy[:, 0], xy[:, 1], force[:, 0] * scale, force[:, 1] * scale, color="tab:red", angles="xy",
              scale_units="xy", scale=1, width=0.004, label="wall force")
    for index in range(len(xy)):
        ax.annotate(str(paper_number(index, len(xy))), xy[index], fontsize=7, xytext=(3, 3), textcoords="offset points")
    ax.set(xlabel="x-axis, m", ylabel="y-axis, m", title=title, aspect="equal")
    ax.legend(fontsize=8)
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)


def wall_force(series: TimeSeries, path: Path, title: str) -> None:
    """Figs. 12 to 14: total wall force on the instrument, Fx and Fy, with the drive force."""
    fig, ax = plt.subplots(figsize=(7, 4))
    t = series["time_s"]
    ax.plot(t, series["wall_force_x_n"], lw=0.8, label="Fx (wall)")
    ax.plot(t, series["wall_force_y_n"], lw=0.8, label="Fy (wall)")
    ax.plot(t, series["drive_force_x_n"], lw=0.8, ls="--", label="drive force (axial)")
    ax.set(xlabel="Time, s", ylabel="Force, N", title=title)
    ax.legend(fontsize=8)
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)


def hysteresis_loops(loops: list[tuple[str, np.ndarray, np.ndarray]], path: Path, title: str) -> None:
    """Figs. 15, 17, 18: output (tip travel along the tube) against input displacement, one
    (label, x_in_m, x_out_m) per curve."""
    fig, ax = plt.subplots(figsize=(5, 5))
    for label, x_in, x_out in loops:
        ax.plot(x_in * 1e3, x_out * 1e3, lw=0.8, label=label)
    reach = max(float(np.max(np.abs(x_in))) for _, x_in, _ in loops) * 1e3
    ax.plot([-reach, reach], [-reach, reach], "k:", lw=0.6, label="x_out = x_in")
    ax.set(xlabel="x in, mm", ylabel="x out, mm", title=title, aspect="equal")
    ax.legend(fontsize=8)
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)


def velocities(time_s: np.ndarray, v_in: np.ndarray, v_out: np.ndarray, path: Path, title: str) -> None:
    """Fig. 16: input and output velocity over time (stick-slip)."""
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.plot(time_s, v_in, lw=0.8, label="v in")
    ax.plot(time_s, v_out, lw=0.8, label="v out")
    ax.set(xlabel="Time, s", ylabel="Velocity, m/s", title=title)
    ax.legend(fontsize=8)
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)
