"""`fit-hysteresis` end to end on a short fine-manipulation run (fine_arc_mu02 settled fully
inserted, two 1 Hz sine cycles of 10 mm), and the same record read from a timeseries.csv and from
an MCAP recording of the plant."""

import contextlib
import io
import json

import numpy as np
import pytest

from flex_instrument_sim import compensation
from flex_instrument_sim.analysis.hysteresis_fit import fit
from flex_instrument_sim.analysis.hysteresis_source import measure
from flex_instrument_sim.analysis.run_outputs import sine_window
from flex_instrument_sim.apps.cli import main
from flex_instrument_sim.bag.plant_recorder import PlantRecorder
from flex_instrument_sim.core.config import load_scenario
from flex_instrument_sim.core.plant import Plant
from flex_instrument_sim.core.simulation import run_scenario
from flex_instrument_sim.interface.table import port
from flex_instrument_sim.physics import DriveMode

SINE = "[{hold: {duration_s: 0.2}}, {sine: {amplitude_m: 0.01, frequency_hz: 1.0, cycles: 2}}]"
SETTINGS = ["initial.shape=centre_line", "initial.insertion_m=1.0", f"drive.profile={SINE}"]
OVERRIDES = {"initial": {"shape": "centre_line", "insertion_m": 1.0},
             "drive": {"profile": [{"hold": {"duration_s": 0.2}},
                                   {"sine": {"amplitude_m": 0.01, "frequency_hz": 1.0, "cycles": 2}}]}}


@pytest.fixture(scope="module")
def scenario():
    return load_scenario("fine_arc_mu02", OVERRIDES)


@pytest.fixture(scope="module")
def series(scenario):
    return run_scenario(scenario)


@pytest.fixture(scope="module")
def simulated():
    """The Measured of the scenario as a SOURCE (simulated here)."""
    return measure("fine_arc_mu02", OVERRIDES)


@pytest.fixture(scope="module")
def backlash_run(tmp_path_factory):
    """(output folder, printed lines) of `fit-hysteresis fine_arc_mu02 --model backlash`."""
    out = tmp_path_factory.mktemp("backlash")
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        code = main(["fit-hysteresis", "fine_arc_mu02", "--model", "backlash", "--out", str(out),
                     *[f"--set={setting}" for setting in SETTINGS]])
    assert code == 0
    return out, printed.getvalue().splitlines()


def test_the_fitted_backlash_is_the_measured_loop_and_its_inverse_cuts_the_held_out_error(backlash_run, scenario, series):
    out, lines = backlash_run
    result = json.loads((out / "hysteresis.json").read_text())
    loop = sine_window(scenario, series).loop
    width = result["parameters"]["width_m"]
    assert width == pytest.approx(loop.backlash_m, rel=0.10)      # the loop's width at mid output
    assert width == pytest.approx(loop.lost_motion_m, rel=0.03)   # and the stroke it loses
    assert result["fit"]["data"] == "the sine phase of fine_arc_mu02, 0.200 s to 2.200 s"
    assert result["fit"]["rms_m"] < 0.1 * width
    sine, point = result["held_out"]["motions"]["sine"], result["held_out"]["motions"]["point_to_point"]
    assert sine["motion"]["amplitude_m"] != 0.01 and sine["motion"]["frequency_hz"] != 1.0
    for drive in ("commanded", "direct"):
        assert sine[drive]["rms_without_m"] >= 2.0 * sine[drive]["rms_with_m"]
        assert point[drive]["rms_without_m"] >= 2.0 * point[drive]["rms_with_m"]
    assert (out / "fit.png").stat().st_size > 10_000 and (out / "held_out.png").stat().st_size > 10_000
    last = json.loads(lines[-1])
    assert last["parameters"] == result["parameters"]
    assert last["held_out_rms"]["sine"]["commanded"] == {"without_m": sine["commanded"]["rms_without_m"],
                                                         "with_m": sine["commanded"]["rms_with_m"]}
    compensator = compensation.load(out / "hysteresis.json")
    assert compensator.model == compensation.Backlash(**result["parameters"])
    assert compensator.reference_input_m == pytest.approx(1.0)


def test_the_pi_and_bouc_wen_fits_come_as_close_as_the_backlash(simulated):
    fits = {name: fit(name, simulated.record) for name in ("backlash", "prandtl-ishlinskii", "bouc-wen")}
    backlash = fits["backlash"].rms_m
    assert fits["prandtl-ishlinskii"].rms_m < 1.1 * backlash
    assert fits["bouc-wen"].rms_m < 1.02 * backlash
    weights = np.asarray(fits["prandtl-ishlinskii"].model.weights)
    assert np.all(weights >= 0.0) and weights[0] > 0.0
    for fitted in fits.values():  # each has an inverse that reproduces the record's output
        compensator = fitted.model.compensator(simulated.record.x_in_m[0])
        commands = [compensator.command(y) for y in fitted.response_m]
        np.testing.assert_allclose(fitted.model.response(np.concatenate([[simulated.record.x_in_m[0]], commands]))[1:],
                                   fitted.response_m, rtol=0, atol=1e-9)


def test_a_timeseries_csv_gives_the_record_the_simulation_gave(tmp_path, series, simulated):
    series.write_csv(tmp_path / "timeseries.csv")
    (tmp_path / "summary.json").write_text(json.dumps({"scenario": "fine_arc_mu02"}))
    from_csv = measure(str(tmp_path), OVERRIDES)
    assert from_csv.data == simulated.data
    assert from_csv.plant.name == "fine_arc_mu02" and from_csv.loop is not None
    # 1 um: the simulated source steps the sine on its own clock from the settled state (float-level differences)
    np.testing.assert_allclose(from_csv.record.x_out_m, simulated.record.x_out_m, rtol=0, atol=1e-6)


def _record_sine(path, scenario, publish_hz=500.0):
    """The plant stepped by position commands along the scenario's profile, recorded as it records
    itself (commands and outputs at publish_hz)."""
    dt = scenario.solver.time_step_s
    plant = Plant(scenario, dt)
    recorder = PlantRecorder(str(path), scenario, 1.0 / dt, publish_hz, "fast")
    command = port("position_cmd")
    every = round(1.0 / (dt * publish_hz))
    try:
        recorder.outputs(plant.output())
        while plant.time_s < scenario.duration_s - 1e-9:
            target = scenario.drive.setpoint(plant.time_s + dt).value
            recorder.write(command, command.layout(0).encode([target]), plant.time_s)
            plant.command(DriveMode.POSITION, target)
            assert plant.step()
            if plant.steps % every == 0:
                recorder.outputs(plant.output())
    finally:
        recorder.close()


def test_a_recording_gives_the_loop_of_its_joint_states_and_tip_pose(tmp_path, scenario, simulated):
    """The whole recording (a recording's input is whatever was commanded), counted from the
    first reversal: the same backlash as the simulated sine phase."""
    path = tmp_path / "run.mcap"
    _record_sine(path, scenario)
    recorded = measure(str(path))
    assert recorded.data.startswith("the whole record, 0.000 s to 2.200 s")
    assert recorded.plant.name == "fine_arc_mu02"
    assert fit("backlash", recorded.record).model.width_m == pytest.approx(
        fit("backlash", simulated.record).model.width_m, rel=0.02)
