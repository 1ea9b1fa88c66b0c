"""The package without the ros extra: report, doctor and resim work on a plant recording in a
virtual environment where rclpy cannot be imported. The install is editable (`pip install -e .`),
so that its compiled kernels are the ones numba has cached beside these sources: a copy installed
elsewhere compiles them all again (about 25 s of this test's 35). That the installed package holds
its data files is what the colcon test checks."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from flex_instrument_sim.bag.plant_recorder import write_paper_recording

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def ros_free_cli(tmp_path_factory) -> Path:
    """flex-instrument-sim from a fresh venv with `pip install -e .` only."""
    venv = tmp_path_factory.mktemp("without_ros") / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True, timeout=120)
    python = str(venv / "bin" / "python")
    # the installer setup-env.sh used: uv where it is there (seconds from its cache), else pip
    has_uv = subprocess.run([sys.executable, "-m", "uv", "--version"], capture_output=True).returncode == 0
    installer = [sys.executable, "-m", "uv", "pip", "install", "--python", python] if has_uv else \
        [python, "-m", "pip", "install"]
    subprocess.run([*installer, "--quiet", "-e", str(ROOT)], check=True, timeout=900)
    probe = subprocess.run([str(venv / "bin" / "python"), "-c", "import rclpy"], capture_output=True)
    assert probe.returncode != 0, "rclpy is importable: the venv is not ROS-free"
    return venv / "bin" / "flex-instrument-sim"


def _run(cli: Path, *args: str) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "AMENT_PREFIX_PATH")}
    return subprocess.run([str(cli), *args], capture_output=True, text=True, timeout=300, env=env)


def test_report_doctor_and_resim_need_no_ros(ros_free_cli, tmp_path):
    recording = tmp_path / "plant.mcap"
    write_paper_recording(recording, seconds=2.0, rate_hz=100.0)

    report = _run(ros_free_cli, "report", str(recording), "--out", str(tmp_path / "report"))
    assert report.returncode == 0, report.stderr
    summary = json.loads((tmp_path / "report" / "summary.json").read_text())
    assert {"motion.png", "forces.png", "shape.png"} <= set(summary["figures"])
    assert "joint_states.csv" in summary["csv"]

    doctor = _run(ros_free_cli, "doctor", str(recording))
    assert doctor.returncode == 0 and "complete" in doctor.stdout, doctor.stdout + doctor.stderr

    resim = _run(ros_free_cli, "resim", str(recording), "--set", "friction.mu=0.5", "--out", str(tmp_path / "mu05.mcap"),
                 "--quiet")
    assert resim.returncode == 0, resim.stderr
    assert (tmp_path / "mu05.mcap").stat().st_size > 0
