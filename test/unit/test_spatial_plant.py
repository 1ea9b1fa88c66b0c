"""The spatial model in the ROS-free plant and offline runs: the rotation axis' commands shaped
like the insertion's (within max_rotation_speed, max_rotation_accel, max_torque), refusals, the
planar plant without that axis, and the time series' spatial columns."""

import math
import re

import numpy as np
import pytest

from flex_instrument_sim.core.config import load_scenario
from flex_instrument_sim.core.plant import CommandRefused, Plant
from flex_instrument_sim.core.simulation import SCALAR_COLUMNS, SPATIAL_COLUMNS, run_scenario
from flex_instrument_sim.interface import cdr
from flex_instrument_sim.interface.table import OutputEncoder, apply_command, model_ports
from flex_instrument_sim.physics import DriveMode, RotationMode
from flex_instrument_sim.physics.spatial.model import SpatialInstrumentInTube

#: The packaged rotation example, settled fully inserted on the centre line, 5 elements.
SETTLED = {"instrument": {"elements": 5}, "initial": {"shape": "centre_line", "insertion_m": 1.0},
           "drive": {"profile": [{"hold": {"duration_s": 0.2}}],
                     "max_rotation_speed_deg_s": 90.0, "max_rotation_accel_deg_s2": 900.0}}


def _plant(**changes) -> Plant:
    scenario = load_scenario("spatial_arc_rotation_mu05", {**SETTLED, **changes})
    return Plant(scenario, scenario.solver.time_step_s)


def _run(plant: Plant, seconds: float) -> tuple[np.ndarray, np.ndarray]:
    """The drive's rotation (rad) and torque (N m) after each step."""
    angles, torques = [], []
    for _ in range(int(round(seconds / plant.time_step_s))):
        assert plant.step(), plant.fault
        angles.append(plant.model.rotation_rad)
        torques.append(plant.model.drive_torque_nm)
    return np.array(angles), np.array(torques)


def test_a_rotation_jump_is_shaped_by_the_rotation_limits_and_stops_on_target():
    """0.5 rad at 90 deg/s, 900 deg/s^2: the trapezoid of 0.1 s ramps and 0.218 s at full speed
    is there by 0.42 s, exactly (the insertion's shaper on the rotation axis); the insertion held."""
    plant = _plant()
    plant.command(RotationMode.POSITION, 0.5)
    angle, _ = _run(plant, 0.8)
    speed = np.diff(angle, prepend=0.0) / plant.time_step_s
    accel = np.diff(speed, prepend=0.0) / plant.time_step_s
    assert np.max(np.abs(speed)) <= math.radians(90.0) * (1 + 1e-9)
    assert np.max(np.abs(accel)) <= math.radians(900.0) * (1 + 1e-6)
    assert angle[-1] == 0.5 and np.max(angle) == 0.5  # reached exactly, no overshoot
    assert angle[int(0.40 / plant.time_step_s)] < 0.5 and angle[int(0.44 / plant.time_step_s)] == 0.5
    assert plant.model.insertion_m == pytest.approx(1.0, abs=1e-12)


def test_a_rotation_velocity_command_ramps_to_its_speed_and_a_torque_to_its_torque():
    plant = _plant()
    plant.command(RotationMode.VELOCITY, 0.5, expires=False)
    angle, _ = _run(plant, 0.3)
    assert (angle[-1] - angle[-2]) / plant.time_step_s == pytest.approx(0.5, rel=1e-9)

    # a torque ramps from the drive's torque at max_torque_nm per 0.1 s (the insertion's force-rate
    # time); below the friction torque of the settled wire (about mu N r_o = 7e-7 N m) it turns slowly
    plant = _plant(drive={**SETTLED["drive"], "max_torque_nm": 1e-6})
    plant.command(RotationMode.TORQUE, 5e-7)
    _, torque = _run(plant, 0.1)
    assert torque[-1] == pytest.approx(5e-7, rel=1e-12)
    assert np.max(np.abs(np.diff(torque))) <= 1e-6 / 0.1 * plant.time_step_s * (1 + 1e-9)
    assert abs(torque[int(0.02 / plant.time_step_s)]) < 5e-7  # still ramping after 20 ms


@pytest.mark.parametrize("mode, value, words", [
    (RotationMode.POSITION, math.nan, "rotation position command nan is not a finite number"),
    (RotationMode.VELOCITY, -2.0, "rotation velocity command -2 rad/s exceeds max_rotation_speed 1.5708 rad/s"),
    (RotationMode.TORQUE, 0.02, "rotation torque command 0.02 N m exceeds max_torque 0.01 N m"),
])
def test_bad_rotation_commands_are_refused_and_the_last_good_one_kept(mode, value, words):
    plant = _plant()
    good = plant.command(RotationMode.POSITION, 0.1)
    with pytest.raises(CommandRefused, match=re.escape(words)):
        plant.command(mode, value)
    assert plant.rotation_shaper.command is good and plant.shaper.command is None


def test_changed_rotation_limits_shape_the_next_move_and_refuse_what_exceeds_them():
    """set_limits (the node's max_rotation_speed, max_rotation_accel parameters): 0.5 rad at 45
    deg/s instead of 90 takes two 0.05 s ramps and 0.587 s at full speed; 1 rad/s is refused."""
    plant = _plant()
    plant.set_limits(max_rotation_speed_rad_s=math.radians(45.0))
    assert plant.limits.max_rotation_speed_rad_s == math.radians(45.0) and plant.limits.max_speed_m_s == 0.1
    plant.command(RotationMode.POSITION, 0.5)
    angle, _ = _run(plant, 0.8)
    speed = np.diff(angle, prepend=0.0) / plant.time_step_s
    assert np.max(np.abs(speed)) == pytest.approx(math.radians(45.0), rel=1e-6)
    assert angle[int(0.66 / plant.time_step_s)] < 0.5 and angle[int(0.72 / plant.time_step_s)] == 0.5
    with pytest.raises(CommandRefused, match=re.escape("exceeds max_rotation_speed 0.785398 rad/s")):
        plant.command(RotationMode.VELOCITY, 1.0)


def test_the_planar_plant_has_no_rotation_axis():
    scenario = load_scenario("insertion_arc_mu0", {"drive": {"profile": [{"hold": {"duration_s": 0.1}}]}})
    plant = Plant(scenario, 1e-3)
    assert plant.rotation_shaper is None
    with pytest.raises(CommandRefused, match=re.escape("the planar model has no drive about the axis")):
        plant.command(RotationMode.VELOCITY, 0.1)
    with pytest.raises(CommandRefused, match=re.escape("max_rotation_speed_rad_s: the planar model has no drive")):
        plant.set_limits(max_rotation_speed_rad_s=1.0)
    assert plant.command(DriveMode.POSITION, 0.01).value == 0.01


def test_a_spatial_run_records_the_rotation_and_a_frictionless_tip_rolls_with_the_drive(tmp_path):
    """mu = 0: turning a round wire needs no torque, so the tip's roll follows the drive's
    (20 deg at 0.5 Hz: within 0.05 deg, inertia and damping alone); the CSV has the planar columns,
    then the spatial ones."""
    scenario = load_scenario("spatial_arc_rotation_mu05", {**SETTLED, "friction": {"mu": 0.0}, "drive": {
        "profile": [{"hold": {"duration_s": 0.2}}, {"rotation_sine": {"amplitude_deg": 20, "frequency_hz": 0.5,
                                                                        "cycles": 1}}]}})
    model = scenario.build_model()
    assert isinstance(model, SpatialInstrumentInTube)
    series = run_scenario(scenario, model=model)
    assert tuple(series.scalars) == SCALAR_COLUMNS + SPATIAL_COLUMNS
    assert np.max(np.abs(series["drive_rotation_rad"])) == pytest.approx(math.radians(20.0), rel=1e-3)
    np.testing.assert_allclose(series["tip_rotation_rad"], series["drive_rotation_rad"], atol=math.radians(0.05))
    np.testing.assert_allclose(series["tip_z_m"], series.node_positions_m[:, -1, 2], rtol=0, atol=0)
    series.write_csv(tmp_path / "timeseries.csv")
    header = (tmp_path / "timeseries.csv").read_text().splitlines()[0].split(",")
    assert header[:len(SCALAR_COLUMNS) + len(SPATIAL_COLUMNS)] == list(SCALAR_COLUMNS + SPATIAL_COLUMNS)


def test_a_planar_run_keeps_its_columns(tmp_path):
    scenario = load_scenario("insertion_arc_mu0", {"drive": {"profile": [{"hold": {"duration_s": 0.02}}]}})
    series = run_scenario(scenario)
    series.write_csv(tmp_path / "timeseries.csv")
    header = (tmp_path / "timeseries.csv").read_text().splitlines()[0].split(",")
    n = scenario.instrument.n_nodes
    assert header == list(SCALAR_COLUMNS) + [f"{kind}_{i}_n" for i in range(n) for kind in ("fn", "ft")]


def test_a_crtk_move_jp_without_names_moves_insertion_and_rotation_and_setpoint_js_has_both():
    """crtk_python_client's move_jp: positions in measured_js' order (insertion m, rotation rad)."""
    plant = _plant()
    goal = (plant.output().insertion_m - 0.004, 0.2)
    ports = {p.name: p for p in model_ports(True)}
    unnamed = cdr.LayoutBuilder().header("").uint32(0).uint32(2).doubles(2).uint32(0).uint32(0).build()
    assert apply_command(plant, ports["move_jp"], unnamed.encode(goal, 0.0)) == 2
    while plant.moving:
        assert plant.step() and plant.steps < 2000
    out = plant.output()
    assert out.insertion_m == pytest.approx(goal[0], abs=1e-12) and out.drive_rotation_rad == pytest.approx(0.2, abs=1e-12)
    setpoint = cdr.read_joint_state(OutputEncoder(plant.scenario.instrument.n_nodes, True).encode(ports["setpoint_js"], out))
    assert setpoint.names == ("insertion", "rotation") and setpoint.position == goal
    assert setpoint.velocity == (0.0, 0.0)
