"""The spatial model's interface: the rotation ports (only in the spatial model's table), both
joints in joint_states and joint_commands, full 3-D orientations in the poses, and the planar
table left as it is (no ROS)."""

import re

import numpy as np
import pytest
from rosbags.typesys import Stores, get_typestore

from flex_instrument_sim.core.config import load_scenario
from flex_instrument_sim.core.plant import CommandRefused, Plant
from flex_instrument_sim.interface.table import (
    PORTS, ROTATION_PORTS, Direction, apply_command, joint_command, model_ports, port, ports_for, quaternion_z,
    set_physics_parameter,
)
from flex_instrument_sim.physics import DriveMode, RotationMode
from flex_instrument_sim.physics.spatial.rotation import quaternion_to_matrix

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
SPATIAL = {"instrument": {"elements": 4}, "initial": {"shape": "centre_line", "insertion_m": 1.0},
           "drive": {"profile": [{"hold": {"duration_s": 0.1}}]}}
#: INTERFACE.md's spatial additions: (relative topic, type, direction, reliability, durability, depth).
ROTATION_CONTRACT = {
    ("rotation/position_cmd", "std_msgs/msg/Float64", "command", "best_effort", "volatile", 10),
    ("rotation/velocity_cmd", "std_msgs/msg/Float64", "command", "best_effort", "volatile", 10),
    ("rotation/torque_cmd", "std_msgs/msg/Float64", "command", "best_effort", "volatile", 10),
}


def _row(p):
    return p.topic, p.type_name, p.direction.value, p.qos.reliability, p.qos.durability, p.qos.depth


def _joint_state_bytes(names, position=(), velocity=(), effort=()) -> bytes:
    t = TYPESTORE.types
    header = t["std_msgs/msg/Header"](stamp=t["builtin_interfaces/msg/Time"](sec=1, nanosec=2), frame_id="tube")
    message = t["sensor_msgs/msg/JointState"](header=header, name=list(names), position=np.array(position, dtype=float),
                                              velocity=np.array(velocity, dtype=float),
                                              effort=np.array(effort, dtype=float))
    return bytes(TYPESTORE.serialize_cdr(message, "sensor_msgs/msg/JointState"))


def test_the_rotation_ports_exist_in_the_spatial_model_only():
    assert {_row(p) for p in model_ports(True)} == {_row(p) for p in PORTS} | ROTATION_CONTRACT
    assert len({p.name for p in model_ports(True)}) == len(model_ports(True))
    for mode in ("realtime", "fast", "external", "lockstep"):
        assert not set(ROTATION_PORTS) & set(ports_for(mode))
        assert set(ROTATION_PORTS) <= set(ports_for(mode, spatial=True))
        assert ports_for(mode) == ports_for(mode, spatial=False)
    planar = {p.name: p for p in ports_for("fast")}
    assert planar["joint_states"] is port("joint_states") and planar["joint_commands"] is port("joint_commands")


def test_spatial_joint_commands_set_each_named_joint_by_its_filled_interface():
    spatial = {p.name: p for p in model_ports(True)}["joint_commands"]
    assert spatial.command(_joint_state_bytes(["rotation", "insertion"], [0.1, 0.2])) == (
        (RotationMode.POSITION, 0.1), (DriveMode.POSITION, 0.2))
    assert spatial.command(_joint_state_bytes(["rotation"], [], [], [0.003])) == ((RotationMode.TORQUE, 0.003),)
    assert spatial.command(_joint_state_bytes(["insertion", "rotation"], [], [0.01, 0.5])) == (
        (DriveMode.VELOCITY, 0.01), (RotationMode.VELOCITY, 0.5))
    with pytest.raises(CommandRefused, match=re.escape("not any of the joints 'insertion', 'rotation'")):
        spatial.command(_joint_state_bytes(["elbow"], [0.1]))
    # the planar model's reads the insertion alone, as before
    assert joint_command(_joint_state_bytes(["rotation", "insertion"], [0.1, 0.2])) == ((DriveMode.POSITION, 0.2),)


def test_a_refused_joint_leaves_the_other_joint_applied():
    scenario = load_scenario("spatial_arc_rotation_mu05", SPATIAL)
    plant = Plant(scenario, 1e-3)
    joint_commands = {p.name: p for p in model_ports(True)}["joint_commands"]
    with pytest.raises(CommandRefused, match=re.escape("rotation velocity command 100 rad/s exceeds max_rotation_speed")):
        apply_command(plant, joint_commands, _joint_state_bytes(["insertion", "rotation"], [], [0.01, 100.0]))
    assert plant.shaper.command.mode is DriveMode.VELOCITY and plant.rotation_shaper.command is None
    assert apply_command(plant, {p.name: p for p in model_ports(True)}["rotation_torque_cmd"],
                         port("force_cmd").layout(0).encode([0.002], 0.0)) == 1
    assert plant.rotation_shaper.command.value == 0.002


def test_a_runtime_command_timeout_and_rotation_limit_reach_the_rotation_axis():
    """The node's (and resim's) way of making a runtime parameter change: command_timeout holds
    velocity commands about the axis as long as along it; max_rotation_speed refuses faster ones."""
    plant = Plant(load_scenario("spatial_arc_rotation_mu05", SPATIAL), 1e-3)
    set_physics_parameter(plant, "command_timeout", 0.05)
    set_physics_parameter(plant, "max_rotation_speed", 0.2)
    assert plant.shaper.timeout_s == plant.rotation_shaper.timeout_s == 0.05
    with pytest.raises(CommandRefused, match=re.escape("rotation velocity command 0.3 rad/s exceeds max_rotation_speed 0.2")):
        plant.command(RotationMode.VELOCITY, 0.3)


@pytest.mark.parametrize("plane_deg", [0.0, 90.0])
def test_spatial_outputs_agree_with_their_layouts_and_carry_the_node_frames(plane_deg):
    """The published orientation turns the tube frame's axes into the node frame's (e_x along the
    wire: at the tip of the arc bent toward +Z, the tip's tangent), to 1e-12; in the arc of the
    XY plane it is the planar model's rotation about Z by the node's heading."""
    overrides = {**SPATIAL, "tube": {"segments": [{"line": {"length_m": 0.1}}, {"arc": {
        "radius_m": 0.5, "angle_deg": 90, "plane_deg": plane_deg}}, {"line": {"length_m": 0.3}}]}}
    scenario = load_scenario("spatial_arc_rotation_mu05", overrides)
    model = scenario.build_model()
    out = model.output()
    n = scenario.instrument.n_nodes
    chosen = {p.name: p for p in model_ports(True)}
    for output in [p for p in chosen.values() if p.direction is Direction.OUTPUT]:
        assert output.values(out).size == output.layout(n).n_values == len(output.columns(n)), output.name
    joints = chosen["joint_states"].values(out)
    np.testing.assert_array_equal(joints, [out.insertion_m, out.drive_rotation_rad, out.node_velocities_m_s[0, 0],
                                           out.node_angular_velocities_rad_s[0, 0], out.drive_force_n[0],
                                           out.drive_torque_nm])
    decoded = TYPESTORE.deserialize_cdr(chosen["joint_states"].layout(n).encode(joints, 1.5), "sensor_msgs/msg/JointState")
    assert list(decoded.name) == ["insertion", "rotation"]
    poses = chosen["nodes"].values(out).reshape(n, 7)
    frames = model.node_frames()
    for node in range(n):
        x, y, z, w = poses[node, 3:]
        turned = np.zeros((3, 3))
        quaternion_to_matrix(np.array([w, x, y, z]), turned)
        np.testing.assert_allclose(turned, frames[node], atol=1e-12)
    tip = chosen["tip_pose"].values(out)
    np.testing.assert_array_equal(tip, poses[-1])
    if plane_deg == 0.0:
        planar = quaternion_z(out.node_angles_rad[-1])
        assert min(np.max(np.abs(tip[3:] - planar)), np.max(np.abs(tip[3:] + planar))) < 1e-9
    else:
        # up the exit line, +Z (within 0.02 rad: 4 elements settled against the walls lean 0.01 rad)
        np.testing.assert_allclose(frames[-1][:, 0], [0.0, 0.0, 1.0], atol=0.02)
