"""`fit-hysteresis` refuses a SOURCE it cannot fit, naming the source and what it lacks (exit 2)."""

import json

import numpy as np
import pytest

from flex_instrument_sim.analysis.hysteresis_fit import FitError, Record
from flex_instrument_sim.apps.cli import main
from flex_instrument_sim.bag.plant_recorder import PlantRecorder
from flex_instrument_sim.core.config import DEFAULT_SCENARIO, load_scenario
from flex_instrument_sim.core.simulation import SCALAR_COLUMNS
from flex_instrument_sim.interface.table import port
from flex_instrument_sim.physics import DriveSetpoint


def _fails(capsys, *source_and_options: str) -> str:
    """fit-hysteresis's exit code must be 2; returns what it wrote to stderr."""
    assert main(["fit-hysteresis", *source_and_options, "--model", "backlash", "--out", "/nonexistent/out"]) == 2
    return capsys.readouterr().err


def _timeseries(folder, travel_m: float, travel_column: str = "tip_arc_length_m") -> None:
    """A timeseries.csv of a 1 Hz sine input and tip travel travel_m (in travel_column), and a
    summary.json naming a packaged scenario."""
    t = np.linspace(0.0, 2.0, 201)
    table = np.zeros((len(t), len(SCALAR_COLUMNS)))
    table[:, 0], table[:, 1] = t, 1.0 + 0.01 * np.sin(2 * np.pi * t)
    table[:, SCALAR_COLUMNS.index("tip_arc_length_m")] = travel_m
    header = ",".join(SCALAR_COLUMNS).replace("tip_arc_length_m", travel_column)
    np.savetxt(folder / "timeseries.csv", table, delimiter=",", header=header, comments="")
    (folder / "summary.json").write_text(json.dumps({"scenario": "insertion_arc_mu0"}))


def test_a_source_that_is_nothing_is_named(capsys):
    assert "SOURCE 'no_such_thing' is neither an MCAP recording (.mcap), a simulate output folder" in _fails(
        capsys, "no_such_thing")


def test_a_timeseries_without_tip_travel_is_refused(tmp_path, capsys):
    _timeseries(tmp_path, np.nan)
    assert f"SOURCE {tmp_path / 'timeseries.csv'} has no tip travel: 201 of 201 samples" in _fails(capsys, str(tmp_path))


def test_a_csv_without_the_columns_is_refused(tmp_path, capsys):
    _timeseries(tmp_path, 1.0, travel_column="tip_travel_m")
    assert "has no column tip_arc_length_m: not a simulate timeseries.csv" in _fails(capsys, str(tmp_path / "timeseries.csv"))


def test_a_timeseries_without_its_scenario_asks_for_the_plant(tmp_path, capsys):
    _timeseries(tmp_path, 1.0)
    (tmp_path / "summary.json").unlink()
    assert "no summary.json beside it names its scenario: pass --plant SCENARIO" in _fails(capsys, str(tmp_path))


def _recording(path, ports):
    """A plant recording of the default scenario's first steps with only these output ports."""
    scenario = load_scenario(DEFAULT_SCENARIO)
    model = scenario.build_model()
    recorder = PlantRecorder(str(path), scenario, 1000.0, 1000.0, "fast", plant_ports=[port(name) for name in ports])
    try:
        for k in range(1, 4):
            model.step(DriveSetpoint.position(1e-4 * k), 1e-3)
            recorder.outputs(model.output())
    finally:
        recorder.close()


def test_a_recording_without_the_tip_pose_has_no_tip_travel(tmp_path, capsys):
    _recording(tmp_path / "run.mcap", ["joint_states"])
    expected = (f"SOURCE {tmp_path / 'run.mcap'} has no tip travel: no plant tip_pose topic in it "
                "(topics: /joint_states, /parameter_events)")
    assert expected in _fails(capsys, str(tmp_path / "run.mcap"))


def test_a_recording_without_its_scenario_has_no_tube_to_measure_the_travel_along(tmp_path, capsys, bags):
    _recording(tmp_path / "run.mcap", ["joint_states", "tip_pose"])
    bags.copy_recording(tmp_path / "run.mcap", tmp_path / "bare.mcap", metadata=False)
    assert "has no tip travel: no recorded scenario to take the tube from (pass --plant SCENARIO)" in _fails(
        capsys, str(tmp_path / "bare.mcap"))


def test_an_input_that_never_reverses_has_no_loop_to_fit():
    t = np.linspace(0.0, 1.0, 11)
    with pytest.raises(FitError, match=r"SOURCE x: the input never reverses \(it moves 0.01 m one way\)"):
        Record.of(t, 0.01 * t, 0.01 * t, "SOURCE x")
