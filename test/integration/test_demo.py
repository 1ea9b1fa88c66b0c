"""The README's main command: the plant and the driver in lockstep on the packaged default show
the physics (the drive force in the arc is offline simulation's)."""

import json
import subprocess

from PIL import Image

from flex_instrument_sim.ros.graph import cli_command


def test_the_demo_drive_force_in_the_arc_is_offline_simulations(tmp_path):
    run = subprocess.run(cli_command("demo", "--out", str(tmp_path)), capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-2000:]
    summary = json.loads((tmp_path / "report" / "summary.json").read_text())
    arc = summary["drive_force_in_the_arc"]
    assert arc["samples"] > 5000  # most of the 101 s at 100 Hz: the tip is in the arc from 10 s to 89 s
    assert abs(arc["plant_mean_n"] / arc["offline_mean_n"] - 1.0) < 0.05
    assert arc["difference_rms_n"] < 0.25e-3
    assert (tmp_path / "report" / "drive_force_vs_offline.png").is_file()
    assert {"motion.png", "forces.png", "shape.png"} <= set(summary["figures"])
    with Image.open(tmp_path / "insertion.gif") as animation:  # the default --frames
        assert animation.n_frames == 100
