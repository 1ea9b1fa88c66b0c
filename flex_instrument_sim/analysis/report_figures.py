"""The report's figures, one function each, drawn from the plant's streams (PNG, matplotlib's Agg
backend: no display needed). `figures()` lists them with the streams each needs."""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Callable, Optional, Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ..core.outline import SteeredOutline  # noqa: E402
from ..physics.spatial.model import roll_about_own_axis  # noqa: E402
from .animation import FILE_NAME as ANIMATION_FILE, animate_recording  # noqa: E402
from .figures import AXIS_NAMES, tube_outline, view_axes  # noqa: E402
from .numbering import node_label, paper_number  # noqa: E402
from .streams import PlantStreams  # noqa: E402

#: node_forces.png names the nodes up to this paper number in its legend.
LAST_LABELLED_NODE = 11


@dataclass(frozen=True)
class Travel:
    """Input and tip motion on the input's (joint_states') times (s): insertion (m), the tip's
    travel (m) along the tube (along x without a tube) counted from the insertion's start, the
    input velocity (m/s), and what the travel is."""

    time_s: np.ndarray
    x_in_m: np.ndarray
    x_out_m: np.ndarray
    v_in_m_s: np.ndarray
    out_label: str


def travel(plant: PlantStreams) -> Travel:
    """The Travel of joint_states and tip_pose (both needed)."""
    joints, tip = plant.joint_states, plant.tip_pose
    t, x_in = joints.time_s, joints.values[:, 0]
    v_in = joints.values[:, plant.joint_column("insertion", "velocity")]
    tip_xyz = np.column_stack([np.interp(t, tip.time_s, tip.values[:, axis]) for axis in range(3)])
    if plant.tube is not None:
        angles = None if plant.bending is None else plant.bend_rad_at(t)
        if angles is not None:  # along the tube as it was then
            outline = SteeredOutline(plant.tube, plant.bending, spatial=plant.spatial)
            along = outline.arc_lengths(tip_xyz[:, :2] if outline.planar else tip_xyz, angles, plant.bend_plane_rad_at(t))
        elif plant.tube.planar:
            along = plant.tube.arc_lengths(tip_xyz[:, :2])
        else:
            along = plant.tube.arc_lengths_3d(tip_xyz)
        return Travel(t, x_in, along - along[0] + x_in[0], v_in, "tip travel along the tube (from the input's start)")
    return Travel(t, x_in, tip_xyz[:, 0] - tip_xyz[0, 0] + x_in[0], v_in, "tip x (from the input's start)")


@dataclass(frozen=True)
class Roll:
    """The drive's rotation and the tip's roll about its own tangent (rad, both from their first
    sample) on joint_states' times (s), of a spatial recording."""

    time_s: np.ndarray
    roll_in_rad: np.ndarray
    roll_out_rad: np.ndarray


def roll(plant: PlantStreams) -> Roll:
    """The Roll of a spatial recording's joint_states and tip_pose (both needed)."""
    joints, tip = plant.joint_states, plant.tip_pose
    rotation = joints.values[:, joints.columns.index("rotation_position_rad")]
    wxyz = tip.values[:, [6, 3, 4, 5]]  # (x, y, z, w) of the pose as the model's (w, x, y, z)
    twist = np.unwrap([roll_about_own_axis(wxyz[0], q) for q in wxyz])
    return Roll(joints.time_s, rotation - rotation[0], np.interp(joints.time_s, tip.time_s, twist))


def _figure(path: Path, title: str, xlabel: str, ylabel: str, curves, aspect: Optional[str] = None) -> None:
    fig, ax = plt.subplots(figsize=(7, 4) if aspect is None else (5, 5))
    for x, y, name, style in curves:
        ax.plot(x, y, style, lw=0.8, label=name)
    ax.set(title=title, xlabel=xlabel, ylabel=ylabel)
    if aspect:
        ax.set_aspect(aspect)
    ax.legend(fontsize=8)
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)


def motion(plant: PlantStreams, path: Path) -> None:
    """Insertion and tip travel (m) over time (s)."""
    moved = travel(plant)
    _figure(path, "input and tip motion", "time, s", "m",
            [(moved.time_s, moved.x_in_m, "insertion (input)", "-"), (moved.time_s, moved.x_out_m, moved.out_label, "-")])


def hysteresis(plant: PlantStreams, path: Path) -> None:
    """Tip travel against insertion (m)."""
    moved = travel(plant)
    _figure(path, "tip against input (hysteresis)", "x in, m", "x out, m",
            [(moved.x_in_m, moved.x_out_m, "x out", "-"), (moved.x_in_m, moved.x_in_m, "x out = x in", "k:")],
            aspect="equal")


def velocities(plant: PlantStreams, path: Path) -> None:
    """Input and tip velocity (m/s) over time (s): stick-slip."""
    moved = travel(plant)
    # outputs that a delayed link delivers in the same step share a time: one sample of each
    later = np.concatenate([[True], np.diff(moved.time_s) > 0.0])
    t_s, x_out_m = moved.time_s[later], moved.x_out_m[later]
    v_out = np.gradient(x_out_m, t_s) if len(t_s) > 1 else np.zeros_like(t_s)
    _figure(path, "input and tip velocity (stick-slip)", "time, s", "m/s",
            [(moved.time_s, moved.v_in_m_s, "v in", "-"), (t_s, v_out, "v out", "-")])


def rotation(plant: PlantStreams, path: Path) -> None:
    """The spatial model's rotation: input and tip roll (deg) over time (s), and tip roll against
    input roll (rotational hysteresis)."""
    turned = roll(plant)
    fig, (over_time, loop) = plt.subplots(1, 2, figsize=(10, 4))
    degrees = np.degrees
    over_time.plot(turned.time_s, degrees(turned.roll_in_rad), lw=0.8, label="rotation (input)")
    over_time.plot(turned.time_s, degrees(turned.roll_out_rad), lw=0.8, label="tip roll")
    over_time.set(title="input and tip roll", xlabel="time, s", ylabel="deg")
    loop.plot(degrees(turned.roll_in_rad), degrees(turned.roll_out_rad), lw=0.8, label="tip roll")
    loop.plot(degrees(turned.roll_in_rad), degrees(turned.roll_in_rad), "k:", lw=0.6, label="out = in")
    loop.set(title="tip roll against input roll (hysteresis)", xlabel="roll in, deg", ylabel="tip roll, deg",
             aspect="equal")
    for ax in (over_time, loop):
        ax.legend(fontsize=8)
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)


def forces(plant: PlantStreams, path: Path) -> None:
    """The proximal (drive) force and the wall force on the instrument (N) over time (s)."""
    proximal, wall = plant.proximal_wrench, plant.tube_wrench
    _figure(path, "proximal (drive) and wall force", "time, s", "N",
            [(proximal.time_s, proximal.values[:, 0], "proximal Fx (drive)", "-"),
             (wall.time_s, wall.values[:, 0], "wall Fx", "-"), (wall.time_s, wall.values[:, 1], "wall Fy", "-")])


def node_force_magnitudes(plant: PlantStreams) -> np.ndarray:
    """(samples, nodes): the wall force on each node (N, its magnitude in 3-D), proximal (0) to tip."""
    contact = plant.contact_forces.values
    return np.hypot(np.hypot(contact[:, :, 3], contact[:, :, 4]), contact[:, :, 5])


def node_forces(plant: PlantStreams, path: Path) -> None:
    """The wall force on every node (N) over time (s), by the paper's numbering."""
    magnitude = node_force_magnitudes(plant)
    n_nodes = magnitude.shape[1]
    fig, ax = plt.subplots(figsize=(7, 4))
    for index in reversed(range(n_nodes)):
        number = paper_number(index, n_nodes)
        ax.plot(plant.contact_forces.time_s, magnitude[:, index], lw=0.7,
                label=node_label(number) if number <= LAST_LABELLED_NODE else None)
    ax.set(title="contact force at every node (paper numbering: 1 = tip)", xlabel="time, s", ylabel="N")
    ax.legend(fontsize=7)
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)


def shape(plant: PlantStreams, path: Path, times_s: Optional[Sequence[float]] = None) -> None:
    """The instrument (node positions, m) in the tube at times_s (s; default five across the
    recording), each drawn at the recorded sample nearest to it; a steered tube (its bending
    section's recorded angle and plane) drawn at each of those times, in the colour of the
    instrument then."""
    times, nodes = plant.nodes.time_s, plant.nodes.values
    chosen = times_s if times_s else np.linspace(times[0], times[-1], 5)
    fig, ax = plt.subplots(figsize=(6, 6))
    tube = plant.tube
    angles = None if tube is None or plant.bending is None else plant.bend_rad_at(times)
    planes = None if angles is None else plant.bend_plane_rad_at(times)
    outline = None if angles is None else SteeredOutline(tube, plant.bending, spatial=plant.spatial)

    def tube_then(index: int):
        """The tube's lines at sample index (its section's angle and plane then)."""
        return outline.lines(angles[index], None if planes is None else planes[index])

    indices = [int(np.argmin(np.abs(times - when))) for when in chosen]
    shapes = [None] * len(indices) if outline is None else [tube_then(index) for index in indices]
    first, second = (0, 1) if tube is None else view_axes(tube, shapes)
    if tube is not None:
        tube_outline(ax, tube, view=(first, second), lines=None if outline is None else tube_then(0))
    for index, lines in zip(indices, shapes):
        (line,) = ax.plot(nodes[index, :, first], nodes[index, :, second], "o-", ms=2, lw=0.8,
                          label=f"t = {times[index]:.2f} s")
        if lines is not None:
            tube_outline(ax, tube, line.get_color(), (first, second), lines)
    ax.set(title="instrument in the tube", xlabel=f"{AXIS_NAMES[first]}, m", ylabel=f"{AXIS_NAMES[second]}, m",
           aspect="equal")
    ax.legend(fontsize=7)
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)


#: sensors.png's panels: (measured port, column) of each quantity drawn, measured against true.
SENSED_COLUMNS = (("joint_states", None), ("tip_pose", (0, 1, 2)), ("proximal_wrench", (0, 1, 2)),
                  ("tip_wrench", (0, 1, 2)))


def sensors(plant: PlantStreams, path: Path) -> None:
    """Each measured quantity against the truth, over the simulated time its values describe (the
    stamps, s): the truth a line, the measured values dots."""
    panels = []
    for name, columns in SENSED_COLUMNS:
        measured, truth = getattr(plant, name), plant.ground_truth.get(name)
        if measured is None or truth is None:
            continue
        panels += [(measured, truth, column) for column in (columns or range(len(measured.columns)))]
    rows = (len(panels) + 2) // 3
    fig, axes = plt.subplots(rows, 3, figsize=(12, 2.2 * rows), squeeze=False)
    for ax, (measured, truth, column) in zip(axes.ravel(), panels):
        ax.plot(truth.stamp_s, truth.table()[:, column], "-", lw=0.8, label="true")
        ax.plot(measured.stamp_s, measured.table()[:, column], ".", ms=2, label="measured")
        ax.set_title(f"{measured.topic} {measured.columns[column]}", fontsize=8)
        ax.tick_params(labelsize=7)
    for ax in axes.ravel()[len(panels):]:
        ax.set_visible(False)
    axes[0, 0].legend(fontsize=7)
    fig.supxlabel("stamp (simulated time of the state), s", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def link(plant: PlantStreams, path: Path) -> None:
    """What the link did to each periodic output: its age when it reached the controller (publish
    time minus stamp, s: sensor latency plus link delay and jitter) and the messages lost so far
    (the publish periods, ground_truth/joint_states' stamps, that never arrived; those that may
    still have been in flight at the end are not counted)."""
    periods = plant.ground_truth["joint_states"].stamp_s
    fig, (ages, losses) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    for name in PLANT_OUTPUT_NAMES:
        stream = getattr(plant, name)
        if stream is None or stream.stamp_s is None:
            continue
        age = stream.time_s - stream.stamp_s
        ages.plot(stream.stamp_s, age * 1e3, ".", ms=2, label=stream.topic)
        arrived_by = stream.time_s[-1] - age.max()
        expected = periods[periods <= arrived_by + 1e-9]
        lost = ~np.isin(np.round(expected, 9), np.round(stream.stamp_s, 9))
        losses.plot(expected, np.cumsum(lost), "-", lw=0.8,
                    label=f"{stream.topic}: {lost.sum()} of {len(expected)} ({100.0 * lost.mean():.1f} %)")
    ages.set(title="age on arrival (publish time - stamp)", ylabel="ms")
    losses.set(title="outputs lost", xlabel="stamp, s", ylabel="messages lost so far")
    ages.legend(fontsize=7)
    losses.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


#: The measured periodic outputs link.png draws, in the table's order.
PLANT_OUTPUT_NAMES = ("tip_pose", "tip_twist", "tip_wrench", "proximal_wrench", "tube_wrench", "contact_forces",
                      "nodes", "joint_states")


@dataclass(frozen=True)
class Figure:
    """One figure of the report: its file name, how it is drawn, and the PlantStreams fields it needs."""

    file: str
    draw: Callable[[PlantStreams, Path], None]
    needs: tuple[str, ...]
    #: drawn for recordings of the spatial model only
    spatial: bool = False
    #: drawn for recordings with the ground truth (of a plant with sensors: or link:) only
    ground_truth: bool = False

    def drawable(self, plant: PlantStreams) -> bool:
        return all(getattr(plant, name) is not None for name in self.needs) and (plant.spatial or not self.spatial) \
            and (plant.ground_truth is not None or not self.ground_truth)

    def applies(self, plant: PlantStreams) -> bool:
        """Whether the recording is of the kind the figure is for (a figure of the ground truth is
        not missed in a recording without one)."""
        return plant.ground_truth is not None or not self.ground_truth


def figures(shape_times_s: Optional[Sequence[float]] = None, animation_frames: Optional[int] = None) -> tuple[Figure, ...]:
    """The report's figures in order (shape.png at shape_times_s), and with animation_frames
    insertion.gif of that many frames."""
    motion_needs = ("joint_states", "tip_pose")
    animation = () if animation_frames is None else (
        Figure(ANIMATION_FILE, partial(animate_recording, count=animation_frames),
               ("nodes", "contact_forces", "proximal_wrench")),)
    return (
        Figure("motion.png", motion, motion_needs),
        Figure("hysteresis.png", hysteresis, motion_needs),
        Figure("velocities.png", velocities, motion_needs),
        Figure("rotation.png", rotation, motion_needs, spatial=True),
        Figure("forces.png", forces, ("proximal_wrench", "tube_wrench")),
        Figure("node_forces.png", node_forces, ("contact_forces",)),
        Figure("shape.png", partial(shape, times_s=shape_times_s), ("nodes",)),
        Figure("sensors.png", sensors, ("joint_states",), ground_truth=True),
        Figure("link.png", link, ("joint_states",), ground_truth=True),
        *animation,
    )
