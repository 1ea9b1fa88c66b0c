"""`insertion.gif`: the instrument in the tube over a run, with the wall's contact force on every
node as an arrow scaled and coloured by its magnitude, and the time and drive force in a corner; a
tube whose bending section was steered is drawn at each frame's recorded angle. Drawn by matplotlib
and written by Pillow: the still parts once, then each frame redraws only what moves (FuncAnimation
would redraw the whole figure, ten times slower). From an offline run (`series_frames`) or a
recording's streams (`streams_frames`), in the view plane of the other figures (`view_axes`)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.colors import Normalize  # noqa: E402
from PIL import Image  # noqa: E402

from ..core.simulation import BENDING_COLUMNS, SPATIAL_BENDING_COLUMNS, TimeSeries  # noqa: E402
from ..physics import Tube  # noqa: E402
from ..physics.segments import BendingSection  # noqa: E402
from ..core.outline import SteeredOutline  # noqa: E402
from .figures import AXIS_NAMES, move_tube_outline, outline_points, tube_outline, view_axes  # noqa: E402
from .streams import PlantStreams, nearest  # noqa: E402

FILE_NAME = "insertion.gif"
DEFAULT_FRAMES = 100
MAX_FRAMES = 200
#: The largest GIF allowed (bytes): the drawing's size and resolution keep 200 frames below it.
MAX_BYTES = 5_000_000
FRAMES_PER_S = 10
#: The longest arrow (the run's largest node force) as a share of the drawing's larger extent.
ARROW_SHARE = 0.12
#: The drawing's width (inches; its height follows the tube's shape) and resolution.
WIDTH_IN, DOTS_PER_IN = 7.0, 90


@dataclass(frozen=True)
class Frames:
    """What each frame draws: its time (s), the node positions (frames, nodes, 2 or 3; m, tube
    frame, proximal node first), the wall's contact force on each node (same shape; N) and the
    axial drive force (frames; N), and the bending section's angle (frames; rad; None: the tube
    has none, or it was not recorded) and its plane (the spatial model's; None: not turned)."""

    time_s: np.ndarray
    node_positions_m: np.ndarray
    contact_force_n: np.ndarray
    drive_force_n: np.ndarray
    bend_rad: Optional[np.ndarray] = None
    bend_plane_rad: Optional[np.ndarray] = None

    def bend_at(self, k: int) -> tuple[float, Optional[float]]:
        """The section's angle and plane (rad; plane None: its configured one) at frame k."""
        return self.bend_rad[k], None if self.bend_plane_rad is None else self.bend_plane_rad[k]


def frame_samples(time_s: np.ndarray, count: int) -> np.ndarray:
    """Indices of the samples nearest to `count` evenly spaced times from the first sample's to
    the last's (the last frame is the last sample), each sample once: fewer than count when the
    run has fewer samples."""
    if not 1 <= count <= MAX_FRAMES:
        raise ValueError(f"{count} frames: an animation has 1 to {MAX_FRAMES}")
    wanted = np.linspace(time_s[0], time_s[-1], count)
    return np.unique(nearest(time_s, wanted))


def series_frames(series: TimeSeries, count: int = DEFAULT_FRAMES) -> Frames:
    """The frames of an offline run."""
    chosen = frame_samples(series["time_s"], count)
    bend, plane = series.scalars.get(BENDING_COLUMNS[0]), series.scalars.get(SPATIAL_BENDING_COLUMNS[0])
    return Frames(series["time_s"][chosen], series.node_positions_m[chosen], series.contact_force_n[chosen],
                  series["drive_force_x_n"][chosen], None if bend is None else bend[chosen],
                  None if plane is None else plane[chosen])


def streams_frames(plant: PlantStreams, count: int = DEFAULT_FRAMES) -> Frames:
    """The frames of a recording (needs instrument/nodes, contact/forces and proximal/wrench):
    the nodes' samples, each with the contact forces and drive force recorded nearest in time."""
    nodes, contact, drive = plant.nodes, plant.contact_forces, plant.proximal_wrench
    chosen = frame_samples(nodes.time_s, count)
    when = nodes.time_s[chosen]
    return Frames(when, nodes.values[chosen, :, :3], contact.values[nearest(contact.time_s, when), :, 3:6],
                  drive.values[nearest(drive.time_s, when), 0], plant.bend_rad_at(when), plant.bend_plane_rad_at(when))


@dataclass(frozen=True)
class Drawn:
    """An animation written: its file, its frame count, and its artists as the last frame left
    them (the instrument's line, the force arrows, the tube's lines: centre line first)."""

    path: Path
    frames: int
    instrument: matplotlib.lines.Line2D
    arrows: matplotlib.quiver.Quiver
    tube_lines: tuple = ()


def animate(frames: Frames, tube: Optional[Tube], path: Path, title: str = "instrument in the tube",
            bending: Optional[BendingSection] = None) -> Drawn:
    """Write the frames as a GIF to path (ValueError if it came out above MAX_BYTES); with the
    tube's bending section and the frames' angles, the tube drawn at each frame's angle."""
    outline = SteeredOutline(tube, bending, spatial=frames.bend_plane_rad is not None) \
        if tube is not None and bending is not None and frames.bend_rad is not None else None
    shapes = []  # the tube's lines at each shape it takes
    if outline is not None:
        planes = np.full(len(frames.bend_rad), bending.plane_rad) if frames.bend_plane_rad is None \
            else frames.bend_plane_rad
        shapes = [outline.lines(angle, plane) for angle, plane in np.unique(np.column_stack([frames.bend_rad, planes]),
                                                                             axis=0)]
    first, second = (0, 1) if tube is None else view_axes(tube, shapes)
    xy = frames.node_positions_m[..., [first, second]]
    force = frames.contact_force_n[..., [first, second]]
    magnitude = np.linalg.norm(frames.contact_force_n, axis=-1)
    fig, ax = plt.subplots(figsize=(WIDTH_IN, WIDTH_IN), dpi=DOTS_PER_IN)
    tube_lines = ()
    if tube is not None:
        tube_lines = tuple(tube_outline(ax, tube, view=(first, second),
                                        lines=None if outline is None else outline.lines(*frames.bend_at(0))))
        for lines in shapes:  # the limits hold the tube at every shape it takes
            ax.update_datalim(np.concatenate(outline_points(lines, (first, second))))
    _fit_limits(ax, xy)
    width, height = np.ptp(ax.get_xlim()), np.ptp(ax.get_ylim())
    fig.set_size_inches(WIDTH_IN, float(np.clip(0.8 * WIDTH_IN * height / width + 1.2, 3.0, WIDTH_IN)))
    extent = max(width, height)
    largest = max(float(magnitude.max()), 1e-12)
    scale = ARROW_SHARE * extent / largest
    (instrument,) = ax.plot(xy[0, :, 0], xy[0, :, 1], "o-", color="tab:green", ms=2.5, lw=1.2, label="instrument")
    arrows = ax.quiver(xy[0, :, 0], xy[0, :, 1], force[0, :, 0] * scale, force[0, :, 1] * scale, magnitude[0],
                       cmap="plasma", norm=Normalize(0.0, largest), angles="xy", scale_units="xy", scale=1,
                       width=0.006)
    fig.colorbar(arrows, ax=ax, shrink=0.8, label="wall force on the node, N")
    corner = ax.text(0.03, 0.97, "", transform=ax.transAxes, va="top", fontsize=9, family="monospace",
                     bbox={"facecolor": "white", "edgecolor": "0.8", "alpha": 0.9})
    ax.set(title=title, xlabel=f"{AXIS_NAMES[first]}, m", ylabel=f"{AXIS_NAMES[second]}, m", aspect="equal")
    ax.legend(loc="lower right", fontsize=7)
    fig.tight_layout()

    def draw(k: int):
        if outline is not None:
            move_tube_outline(tube_lines, outline.lines(*frames.bend_at(k)), (first, second))
        instrument.set_data(xy[k, :, 0], xy[k, :, 1])
        arrows.set_offsets(xy[k])
        arrows.set_UVC(force[k, :, 0] * scale, force[k, :, 1] * scale, magnitude[k])
        corner.set_text(f"t = {frames.time_s[k]:7.2f} s\ndrive force = {1e3 * frames.drive_force_n[k]:+.2f} mN")

    count = len(frames.time_s)
    try:
        moving_tube = () if outline is None else tuple(tube_lines)  # drawn first: under the instrument
        _write_gif(fig, (*moving_tube, instrument, arrows, corner), draw, count, path)
    finally:
        plt.close(fig)
    size = path.stat().st_size
    if size > MAX_BYTES:
        raise ValueError(f"{path} came out {size} bytes, above the {MAX_BYTES} allowed: ask for fewer frames")
    return Drawn(path, count, instrument, arrows, tube_lines)


def animate_recording(plant: PlantStreams, path: Path, count: int = DEFAULT_FRAMES) -> Drawn:
    """A recording's insertion.gif (see streams_frames for the streams it needs)."""
    return animate(streams_frames(plant, count), plant.tube, path, bending=plant.bending)


def _write_gif(fig, moving: tuple, draw, count: int, path: Path) -> None:
    """Draw the figure once without the moving artists, then for each frame k: draw(k) updates
    them, they are drawn over the still background, and the image is kept; Pillow writes the
    frames at FRAMES_PER_S, looping."""
    canvas = fig.canvas
    for artist in moving:
        artist.set_animated(True)
    canvas.draw()
    background = canvas.copy_from_bbox(fig.bbox)
    images = []
    for k in range(count):
        draw(k)
        canvas.restore_region(background)
        for artist in moving:
            fig.draw_artist(artist)
        images.append(Image.fromarray(np.array(canvas.buffer_rgba())))
    images[0].save(path, save_all=True, append_images=images[1:], duration=int(1000 / FRAMES_PER_S), loop=0)


def _fit_limits(ax, xy: np.ndarray) -> None:
    """Limits that hold the tube (already drawn) and every frame's nodes, with a margin."""
    ax.update_datalim(xy.reshape(-1, 2))
    ax.margins(0.05)
    ax.autoscale_view()
    ax.set_autoscale_on(False)
