"""insertion.gif: `report --animate` and `simulate --animate` write --frames frames, within the
size allowed, and the last frame draws the recorded final node positions."""

from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from flex_instrument_sim.analysis.animation import MAX_BYTES, animate, animate_recording, frame_samples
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


def test_simulate_animate_writes_the_frames_asked_for(tmp_path, capsys, monkeypatch):
    """With the arc a bending section steered from -90 to -80 deg (tube_profile) over the run: each
    frame draws the tube at that frame's tube_bend_rad, the last at -80 deg."""
    from flex_instrument_sim.analysis import run_outputs
    from flex_instrument_sim.core.config import load_scenario
    from flex_instrument_sim.core.outline import SteeredOutline

    drawn = []
    monkeypatch.setattr(run_outputs, "animate", lambda *args, **kwargs: drawn.append(animate(*args, **kwargs)))
    profile = "drive.profile=[{insertion: {distance_m: 0.001, speed_m_s: 0.01, accel_m_s2: 0.1}}]"
    steered = ["--set", "tube.segments=[{line: {length_m: 0.1}}, {bending: {length_m: 0.7853981633974483, angle_deg: "
               "-90}}, {line: {length_m: 0.3}}]",
               "--set", "tube_profile=[{bend: {angle_deg: -80, duration_s: 0.2}}]"]
    assert main(["simulate", "--out", str(tmp_path), "--quiet", "--set", profile, *steered, "--animate",
                 "--frames", "7"]) == 0
    assert _frames(tmp_path / "insertion.gif") == 7
    header = (tmp_path / "timeseries.csv").read_text().splitlines()[0].split(",")
    last_rad = np.loadtxt(tmp_path / "timeseries.csv", delimiter=",", skiprows=1)[-1, header.index("tube_bend_rad")]
    assert last_rad == pytest.approx(np.radians(-80.0), abs=1e-12)
    scenario = load_scenario("insertion_arc_mu0", {"tube": {"segments": [
        {"line": {"length_m": 0.1}}, {"bending": {"length_m": 0.7853981633974483, "angle_deg": -90}},
        {"line": {"length_m": 0.3}}]}})
    expected = SteeredOutline(scenario.tube, scenario.bending).lines(last_rad)[0][1]
    np.testing.assert_allclose(drawn[0].tube_lines[0].get_xydata(), expected, rtol=0, atol=1e-12)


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
