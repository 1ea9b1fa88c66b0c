"""`flex-instrument-sim demo`: the plant and the scenario driver together, as a user runs them, on
the packaged default (the paper's insertion into the 90 deg arc): the plant records the run, the
recording is turned into the report's figures and the animation `insertion.gif`, and the drive
force while the tip is in the arc is compared with offline simulation of the same insertion
(`drive_force_vs_offline.png`)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from ..ros.graph import SubprocessPlant, cli_command, isolate_ros_traffic, isolated_domain_id


def run(out: Path, time_mode: str = "lockstep", profile: tuple[str, ...] = ("insertion",), frames: int = 100) -> int:
    out.mkdir(parents=True, exist_ok=True)
    recording = out / "run.mcap"
    recording.unlink(missing_ok=True)
    domain = isolated_domain_id()
    print(f"plant ({time_mode} mode, recording to {recording}) and driver ({' '.join(profile)}) in ROS domain {domain}",
          flush=True)
    plant = SubprocessPlant({"time_mode": time_mode, "record_path": str(recording)}, domain)
    env = {**os.environ, **isolate_ros_traffic(domain)}
    try:
        driver = subprocess.run(cli_command("drive", *profile), env=env)
    finally:
        code = plant.stop()
    if driver.returncode != 0 or code != 0:
        print(f"flex-instrument-sim demo: driver exited with {driver.returncode}, plant with {code}:\n{plant.output}",
              file=sys.stderr)
        return 1
    from ..analysis.animation import FILE_NAME, animate_recording
    from ..analysis.report import report
    from ..analysis.streams import load
    from ..bag.reader import open_recording

    source = open_recording(recording)
    summary = report(source, out / "report").summary
    plant_streams = load(source).plant
    animation = animate_recording(plant_streams, out / FILE_NAME, frames).path
    comparison = compare_with_offline(source, plant_streams, out / "report" / "drive_force_vs_offline.png")
    summary["drive_force_in_the_arc"] = asdict(comparison)
    (out / "report" / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    print(json.dumps({k: v for k, v in summary.items() if k not in ("messages", "csv", "skipped")}, indent=2))
    print(f"recording: {recording}\nanimation: {animation}\nfigures: "
          f"{', '.join(str(out / 'report' / f) for f in summary['figures'])}, {out / 'report' / 'drive_force_vs_offline.png'}")
    return 0


@dataclass(frozen=True)
class OfflineComparison:
    """The axial drive force (N) while the tip is in the tube's first arc, from the plant's
    recording (joint_states effort) and from offline simulation of the recorded scenario at the
    same times: their means, and the RMS of their difference (the part that is not physics)."""

    plant_mean_n: float
    offline_mean_n: float
    difference_rms_n: float
    samples: int


def _first_arc_m(tube) -> tuple[float, float]:
    """Where the tube's first arc starts and ends along the centre line, m."""
    from ..physics import Arc, Line

    start = 0.0
    for segment in tube.segments:
        if isinstance(segment, Arc):
            return start, start + segment.radius_m * abs(segment.angle_rad)
        if not isinstance(segment, Line):
            break
        start += segment.length_m
    raise ValueError("the tube has no arc after its first lines")


def compare_with_offline(source, plant, figure_path: Path) -> OfflineComparison:
    """Compare the recorded drive force in the arc (plant: the recording's PlantStreams) with
    `simulate` of the recorded scenario."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..analysis.report_figures import travel
    from ..analysis.streams import recorded_scenario
    from ..core.simulation import run_scenario

    scenario = recorded_scenario(source)
    motion = travel(plant)
    offline = run_scenario(scenario)
    start_m, end_m = _first_arc_m(scenario.tube)
    tip_m = plant.tube.arc_lengths(np.column_stack([np.interp(motion.time_s, plant.tip_pose.time_s,
                                                              plant.tip_pose.values[:, k]) for k in (0, 1)]))
    inside = (tip_m >= start_m) & (tip_m <= end_m)
    time_s, force_n = motion.time_s[inside], plant.joint_states.values[inside, 2]
    offline_n = np.interp(time_s, offline["time_s"], offline["drive_force_x_n"])
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.plot(offline["time_s"], offline["drive_force_x_n"], "-", lw=0.8, label="offline simulate")
    ax.plot(plant.joint_states.time_s, plant.joint_states.values[:, 2], "-", lw=0.6, label="plant (joint_states effort)")
    ax.axvspan(time_s[0], time_s[-1], color="0.9", label="tip in the arc")
    ax.set(title="drive force: plant driven over ROS against offline simulation", xlabel="time, s", ylabel="N")
    ax.legend(fontsize=8)
    fig.savefig(figure_path, dpi=120, bbox_inches="tight")
    plt.close(fig)
    return OfflineComparison(float(np.mean(force_n)), float(np.mean(offline_n)),
                             float(np.sqrt(np.mean((force_n - offline_n) ** 2))), int(inside.sum()))
