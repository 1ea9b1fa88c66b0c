"""An environment's frame: the instrument in the tube as the report's shape figures draw it (the
tube's centre line and walls, `analysis.figures.tube_outline`), with the tip and its target."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ..analysis.figures import tube_outline  # noqa: E402
from .tasks import Instruments  # noqa: E402

#: Frame size, pixels (width, height) at FRAME_DPI.
FRAME_PX = (640, 360)
FRAME_DPI = 80


def draw_instrument(instruments: Instruments, i: int) -> np.ndarray:
    """(height, width, 3) uint8 RGB frame of instrument i."""
    fig, ax = plt.subplots(figsize=(FRAME_PX[0] / FRAME_DPI, FRAME_PX[1] / FRAME_DPI), dpi=FRAME_DPI)
    tube_outline(ax, instruments.tube)
    nodes = instruments.batch.node_xy_m(i)
    ax.plot(nodes[:, 0], nodes[:, 1], "-o", color="tab:blue", lw=1.2, ms=2.5, label="instrument")
    target, _ = instruments.tube.pose_at(float(instruments.target_travel_m[i]))
    ax.plot(*nodes[-1], "o", color="tab:blue", ms=6, label="tip")
    ax.plot(*target, "x", color="tab:red", ms=9, mew=2, label="target")
    error_mm = 1e3 * (instruments.target_travel_m[i] - instruments.tip_travel_m[i])
    ax.set(aspect="equal", xlabel="x-axis, m", ylabel="y-axis, m",
           title=f"t = {instruments.episode_time_s[i]:.2f} s, target minus tip travel {error_mm:+.2f} mm")
    ax.legend(loc="upper right", fontsize=7)
    fig.canvas.draw()
    frame = np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()
    plt.close(fig)
    return frame
