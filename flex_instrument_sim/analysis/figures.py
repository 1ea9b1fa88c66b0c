"""The paper's figures redrawn from a run (PNG, matplotlib's Agg backend: no display needed).

Shapes are drawn in the XY plane; a spatial run in a tube that leaves it is drawn in the plane of
the two tube-frame axes along which the centre line spreads most (`view_axes`). A tube with a
steerable bending section is drawn as it was at the time a figure shows (core.outline's lines)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Optional, Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ..core.outline import Lines, tube_lines  # noqa: E402
from ..physics import Tube  # noqa: E402
from ..core.simulation import TimeSeries  # noqa: E402
from .numbering import DISTAL_NODES, node_index, node_label, paper_number  # noqa: E402


AXIS_NAMES = "xyz"


def view_axes(tube: Tube, shapes: Sequence[Optional[Lines]] = ()) -> tuple[int, int]:
    """The tube-frame axes (indices) a figure draws: x, y for a planar tube (whose other shapes
    drawn, core.outline's lines of it as a bending section moved it, are in the XY plane too), else
    the two along which the 3-D centre lines of the tube and of those shapes spread most, in order."""
    centres = [_xyz(lines[0][1]) for lines in shapes if lines is not None]
    if tube.planar and not any(np.any(centre[:, 2]) for centre in centres):
        return 0, 1
    points = np.concatenate([tube.centre_line_3d(), *centres])
    spread = np.ptp(points, axis=0)
    first, second = sorted(int(i) for i in np.argsort(spread)[-2:])
    return first, second


def outline_points(lines: Lines, view: tuple[int, int]) -> list[np.ndarray]:
    """core.outline's lines (the centre line, then the walls at a, then at b), each (points, 2) in
    the view plane (lines in the XY plane at z = 0)."""
    return [_xyz(points)[:, list(view)] for _, points in lines]


def _xyz(points: np.ndarray) -> np.ndarray:
    """(n, 3) points: (n, 2) ones in the XY plane at z = 0."""
    return np.pad(points, ((0, 0), (0, 3 - points.shape[1])))


def tube_outline(ax, tube: Tube, colour: Optional[str] = None, view: Optional[tuple[int, int]] = None,
                 lines: Optional[Lines] = None) -> list:
    """The centre line and the walls at a and b (of tube, or the tube's `lines` given), in the view
    plane (default the tube's `view_axes`), grey or all in colour; returns the lines (centre line
    first) for `move_tube_outline`."""
    lines = outline_points(lines or tube_lines(tube), view or view_axes(tube))
    walls = len(lines) - 1
    drawn = ax.plot(lines[0][:, 0], lines[0][:, 1], "-.", color=colour or "k", lw=0.8,
                    label="centre line" if colour is None else None)
    for index, wall in enumerate(lines[1:]):
        grey = "0.8" if index < walls // 2 else "0.6"
        drawn += ax.plot(wall[:, 0], wall[:, 1], color=colour or grey, lw=0.6, alpha=0.6 if colour else 1.0)
    return drawn


def move_tube_outline(drawn: Sequence, lines: Lines, view: tuple[int, int]) -> None:
    """Redraw tube_outline's lines as these (the same tube moved: a bending section steered)."""
    for line, points in zip(drawn, outline_points(lines, view)):
        line.set_data(points[:, 0], points[:, 1])


def _label_axes(ax, view: tuple[int, int], title: str) -> None:
    first, second = view
    ax.set(xlabel=f"{AXIS_NAMES[first]}-axis, m", ylabel=f"{AXIS_NAMES[second]}-axis, m", title=title, aspect="equal")


def node_paths(series: TimeSeries, tube: Tube, path: Path, title: str, end_lines: Optional[Lines] = None) -> None:
    """Figs. 7 and 9: paths of the two distal nodes with the wall force on them; end_lines: the
    tube's lines at the run's end where it moved (a bending section steered), drawn too, in cyan."""
    fig, ax = plt.subplots(figsize=(6, 6))
    view = view_axes(tube, (end_lines,))
    tube_outline(ax, tube, view=view)
    if end_lines is not None:
        tube_outline(ax, tube, "tab:cyan", view, end_lines)
    forces = series.contact_force_n[..., list(view)]
    scale = 0.05 / max(np.max(np.abs(forces[:, -2:])), 1e-12)
    every = max(1, len(series) // 40)
    n_nodes = forces.shape[1]
    for number, colour in zip(DISTAL_NODES[:2], ("tab:blue", "tab:red")):
        node = node_index(number, n_nodes)
        xy = series.node_positions_m[:, node][:, list(view)]
        ax.plot(xy[:, 0], xy[:, 1], color=colour, lw=1.0, label=f"X{number} path")
        ax.quiver(xy[::every, 0], xy[::every, 1], forces[::every, node, 0] * scale, forces[::every, node, 1] * scale,
                  color=colour, angles="xy", scale_units="xy", scale=1, width=0.003, label=f"F{number}")
    _label_axes(ax, view, title)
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


def final_forces(series: TimeSeries, tube: Tube, path: Path, title: str, lines: Optional[Lines] = None) -> None:
    """Fig. 11: the instrument's shape and the force at every node at the end of the run (lines:
    the tube's as it was then, where it moved)."""
    fig, ax = plt.subplots(figsize=(6, 6))
    view = view_axes(tube, (lines,))
    tube_outline(ax, tube, view=view, lines=lines)
    xy, force = series.node_positions_m[-1][:, list(view)], series.contact_force_n[-1][:, list(view)]
    ax.plot(xy[:, 0], xy[:, 1], "o-", color="tab:green", ms=3, lw=1.0, label="instrument")
    scale = 0.05 / max(np.max(np.abs(force)), 1e-12)
    ax.quiver(xy[:, 0], xy[:, 1], force[:, 0] * scale, force[:, 1] * scale, color="tab:red", angles="xy",
              scale_units="xy", scale=1, width=0.004, label="wall force")
    for index in range(len(xy)):
        ax.annotate(str(paper_number(index, len(xy))), xy[index], fontsize=7, xytext=(3, 3), textcoords="offset points")
    _label_axes(ax, view, title)
    ax.legend(fontsize=8)
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)


def wall_force(series: TimeSeries, path: Path, title: str) -> None:
    """Figs. 12 to 14: total wall force on the instrument, Fx and Fy (and Fz of a spatial run),
    with the drive force."""
    fig, ax = plt.subplots(figsize=(7, 4))
    t = series["time_s"]
    ax.plot(t, series["wall_force_x_n"], lw=0.8, label="Fx (wall)")
    ax.plot(t, series["wall_force_y_n"], lw=0.8, label="Fy (wall)")
    if series.spatial:
        ax.plot(t, series["wall_force_z_n"], lw=0.8, label="Fz (wall)")
    ax.plot(t, series["drive_force_x_n"], lw=0.8, ls="--", label="drive force (axial)")
    ax.set(xlabel="Time, s", ylabel="Force, N", title=title)
    ax.legend(fontsize=8)
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)


@dataclass(frozen=True)
class LoopAxes:
    """What a hysteresis figure draws: the scale from SI (m, rad) to its unit, the unit and the
    names of input and output."""

    scale: float
    unit: str
    input_name: str
    output_name: str


#: Tip travel along the tube against the drive's insertion, in mm.
TRAVEL = LoopAxes(1e3, "mm", "x in", "x out")
#: The tip's roll about its tangent against the drive's rotation, in deg.
ROLL = LoopAxes(180.0 / math.pi, "deg", "roll in", "tip roll")


def hysteresis_loops(loops: list[tuple[str, np.ndarray, np.ndarray]], path: Path, title: str,
                     axes: LoopAxes = TRAVEL, lag: bool = False) -> None:
    """Figs. 15, 17, 18: output (tip travel along the tube, or tip roll) against input (insertion,
    or the drive's rotation), one (label, input, output) per curve in SI units; lag: output minus
    input instead (a loop narrow beside its stroke)."""
    fig, ax = plt.subplots(figsize=(5, 5) if not lag else (7, 4))
    for label, x_in, x_out in loops:
        ax.plot(x_in * axes.scale, (x_out - x_in if lag else x_out) * axes.scale, lw=0.8, label=label)
    reach = max(float(np.max(np.abs(x_in))) for _, x_in, _ in loops) * axes.scale
    ax.plot([-reach, reach], [0.0, 0.0] if lag else [-reach, reach], "k:", lw=0.6, label="out = in")
    output = f"{axes.output_name} - {axes.input_name}" if lag else axes.output_name
    ax.set(xlabel=f"{axes.input_name}, {axes.unit}", ylabel=f"{output}, {axes.unit}", title=title)
    if not lag:
        ax.set_aspect("equal")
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


def against(x: np.ndarray, curves: list[tuple[str, np.ndarray]], path: Path, title: str, xlabel: str) -> None:
    """Quantities against one parameter, one panel per (label with unit, values) curve, sharing x."""
    fig, axes = plt.subplots(len(curves), 1, figsize=(6, 2.4 * len(curves)), sharex=True, squeeze=False)
    for ax, (label, values) in zip(axes[:, 0], curves):
        ax.plot(x, values, "o-", lw=0.9)
        ax.set(ylabel=label)
        ax.grid(True, lw=0.3)
    axes[0, 0].set_title(title)
    axes[-1, 0].set_xlabel(xlabel)
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)
