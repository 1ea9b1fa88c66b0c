"""insertion.gif: `report --animate` and `simulate --animate` write --frames frames, within the
size allowed, and the last frame draws the recorded final node positions."""

from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from flex_instrument_sim.analysis.animation import MAX_BYTES, animate_recording, frame_samples
from flex_instrument_sim.analysis.streams import load
from flex_instrument_sim.apps.cli import main
from flex_instrument_sim.bag.plant_recorder import write_paper_recording
from flex_instrument_sim.bag.reader import open_recording


@pytest.fixture(scope="module")
def paper(tmp_path_factory) -> Path:
    """0.4 s of the plant's outputs at 100 Hz (41 samples), as the plant records them (made offline)."""
    path = tmp_path_factory.mktemp("paper") / "paper.mcap"
    write_paper_recording(path, 0.4, 100.0)
    return path


def _frames(path: Path) -> int:
    with Image.open(path) as gif:
        return gif.n_frames


def test_report_animate_writes_the_frames_asked_for_within_5_mb(paper, tmp_path, capsys):
    assert main(["report", str(paper), "--out", str(tmp_path), "--animate", "--frames", "12"]) == 0
    gif = tmp_path / "insertion.gif"
    assert _frames(gif) == 12
    assert 10_000 < gif.stat().st_size < MAX_BYTES
    assert "insertion.gif" in capsys.readouterr().out


def test_the_last_frame_draws_the_recorded_final_node_positions(paper, tmp_path, capsys):
    assert main(["report", str(paper), "--out", str(tmp_path)]) == 0  # instrument__nodes.csv, no animation
    assert not (tmp_path / "insertion.gif").exists()
    rows = np.loadtxt(tmp_path / "instrument__nodes.csv", delimiter=",", skiprows=1, ndmin=2)
    first_xy, final_xy = (rows[k, 1:].reshape(-1, 7)[:, :2] for k in (0, -1))  # time_s, then x, y, z, q per node
    assert np.abs(final_xy - first_xy).max() > 5e-4  # the wire moved 0.8 mm: another frame would not match
    drawn = animate_recording(load(open_recording(paper)).plant, tmp_path / "insertion.gif", 9)
    assert drawn.frames == 9 == _frames(drawn.path)
    # the CSV's 10 significant digits of positions up to 1 m
    np.testing.assert_allclose(drawn.instrument.get_xydata(), final_xy, rtol=0, atol=1e-9)
    np.testing.assert_allclose(drawn.arrows.get_offsets(), final_xy, rtol=0, atol=1e-9)


def test_simulate_animate_writes_the_frames_asked_for(tmp_path, capsys):
    profile = "drive.profile=[{insertion: {distance_m: 0.001, speed_m_s: 0.01, accel_m_s2: 0.1}}]"
    assert main(["simulate", "--out", str(tmp_path), "--quiet", "--set", profile, "--animate", "--frames", "7"]) == 0
    assert _frames(tmp_path / "insertion.gif") == 7


def test_frames_are_the_samples_nearest_to_even_times_ending_on_the_last():
    time_s = np.arange(0.0, 1.001, 0.01)
    np.testing.assert_array_equal(frame_samples(time_s, 5), [0, 25, 50, 75, 100])
    assert len(frame_samples(time_s[:3], 100)) == 3  # never a sample twice
    with pytest.raises(ValueError, match="201 frames"):
        frame_samples(time_s, 201)


def test_more_than_200_frames_is_refused_in_one_line(paper, tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["report", str(paper), "--out", str(tmp_path), "--animate", "--frames", "201"])
    assert exit_.value.code == 2
    assert "201 frames: an animation has 1 to 200" in capsys.readouterr().err
