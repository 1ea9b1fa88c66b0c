"""The interface table against a literal copy of the contract (INTERFACE.md), and the CDR layouts
against rosbags' independent serializer (no ROS)."""

from pathlib import Path

import numpy as np
import pytest
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from flex_instrument_sim.core.config import DEFAULT_SCENARIO, load_scenario
from flex_instrument_sim.interface import cdr
from flex_instrument_sim.core.plant import CommandRefused
from flex_instrument_sim.interface.table import (PORTS, SENSOR_DATA, SPATIAL_JOINT_NAMES, Direction, crtk_command,
                                                joint_command, port, ports_for, state_command)
from flex_instrument_sim.physics import DriveMode, RotationMode

#: INTERFACE.md, written out again by hand: (relative topic, type, direction, reliability, durability, depth).
CONTRACT = {
    ("insertion/position_cmd", "std_msgs/msg/Float64", "command", "best_effort", "volatile", 10),
    ("insertion/velocity_cmd", "std_msgs/msg/Float64", "command", "best_effort", "volatile", 10),
    ("insertion/force_cmd", "std_msgs/msg/Float64", "command", "best_effort", "volatile", 10),
    ("joint_commands", "sensor_msgs/msg/JointState", "command", "best_effort", "volatile", 10),
    ("/clock", "rosgraph_msgs/msg/Clock", "clock_in", "reliable", "volatile", 10),
    ("tip/pose", "geometry_msgs/msg/PoseStamped", "output", "reliable", "volatile", 10),
    ("tip/twist", "geometry_msgs/msg/TwistStamped", "output", "reliable", "volatile", 10),
    ("tip/wrench", "geometry_msgs/msg/WrenchStamped", "output", "reliable", "volatile", 10),
    ("proximal/wrench", "geometry_msgs/msg/WrenchStamped", "output", "reliable", "volatile", 10),
    ("tube/wrench", "geometry_msgs/msg/WrenchStamped", "output", "reliable", "volatile", 10),
    ("contact/forces", "std_msgs/msg/Float64MultiArray", "output", "reliable", "volatile", 10),
    ("instrument/nodes", "geometry_msgs/msg/PoseArray", "output", "reliable", "volatile", 10),
    ("joint_states", "sensor_msgs/msg/JointState", "output", "reliable", "volatile", 10),
    # the exact values beside the measured ones (publish_ground_truth; recorded with sensors: or link:)
    ("ground_truth/joint_states", "sensor_msgs/msg/JointState", "ground_truth", "reliable", "volatile", 10),
    ("ground_truth/tip/pose", "geometry_msgs/msg/PoseStamped", "ground_truth", "reliable", "volatile", 10),
    ("ground_truth/proximal/wrench", "geometry_msgs/msg/WrenchStamped", "ground_truth", "reliable", "volatile", 10),
    ("ground_truth/tip/wrench", "geometry_msgs/msg/WrenchStamped", "ground_truth", "reliable", "volatile", 10),
    ("/clock", "rosgraph_msgs/msg/Clock", "output", "reliable", "volatile", 10),
    ("contact/markers", "visualization_msgs/msg/MarkerArray", "markers", "reliable", "volatile", 10),
    ("tube/markers", "visualization_msgs/msg/MarkerArray", "latched", "reliable", "transient_local", 1),
    ("diagnostics", "diagnostic_msgs/msg/DiagnosticArray", "status", "reliable", "volatile", 10),
    # CRTK (doc/crtk.md): crtk_python_client's names and QoS
    ("state_command", "crtk_msgs/msg/StringStamped", "state_command", "reliable", "transient_local", 10),
    ("servo_jp", "sensor_msgs/msg/JointState", "command", "best_effort", "volatile", 10),
    ("servo_jv", "sensor_msgs/msg/JointState", "command", "best_effort", "volatile", 10),
    ("servo_jf", "sensor_msgs/msg/JointState", "command", "best_effort", "volatile", 10),
    ("move_jp", "sensor_msgs/msg/JointState", "command", "best_effort", "volatile", 10),
    ("measured_js", "sensor_msgs/msg/JointState", "output", "reliable", "volatile", 10),
    ("setpoint_js", "sensor_msgs/msg/JointState", "output", "reliable", "volatile", 10),
    ("measured_cp", "geometry_msgs/msg/PoseStamped", "output", "reliable", "volatile", 10),
    ("measured_cv", "geometry_msgs/msg/TwistStamped", "output", "reliable", "volatile", 10),
    ("measured_cf", "geometry_msgs/msg/WrenchStamped", "output", "reliable", "volatile", 10),
    ("operating_state", "crtk_msgs/msg/OperatingState", "state", "reliable", "volatile", 10),
}

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
REPO = Path(__file__).resolve().parents[2]


def test_the_table_is_the_contract():
    table = {(p.topic, p.type_name, p.direction.value, p.qos.reliability, p.qos.durability, p.qos.depth) for p in PORTS}
    assert table == CONTRACT
    assert len({p.name for p in PORTS}) == len(PORTS)


def test_the_plant_owns_the_clock_except_in_external_mode():
    assert port("clock") in ports_for("realtime") and port("external_clock") not in ports_for("fast")
    assert port("external_clock") in ports_for("external") and port("clock") not in ports_for("external")


def test_joint_states_can_be_published_as_sensor_data():
    assert port("joint_states").qos.reliability == "reliable"
    chosen = {p.name: p for p in ports_for("lockstep", joint_states_sensor_data=True)}
    assert chosen["joint_states"].qos == SENSOR_DATA and chosen["tip_pose"].qos == port("tip_pose").qos


def _joint_state_bytes(names, position=(), velocity=(), effort=()) -> bytes:
    t = TYPESTORE.types
    message = t["sensor_msgs/msg/JointState"](header=_header(t, 3, 4), name=list(names),
                                              position=np.array(position, dtype=float),
                                              velocity=np.array(velocity, dtype=float),
                                              effort=np.array(effort, dtype=float))
    return bytes(TYPESTORE.serialize_cdr(message, "sensor_msgs/msg/JointState"))


def test_a_ros2_control_joint_command_gives_the_filled_interface_of_the_insertion_joint():
    fields = cdr.read_joint_state(_joint_state_bytes(["rotation", "insertion"], [0.1, 0.2], [1.0, 2.0]))
    assert fields.names == ("rotation", "insertion") and fields.position == (0.1, 0.2) and fields.effort == ()
    assert joint_command(_joint_state_bytes(["insertion"], [0.25])) == ((DriveMode.POSITION, 0.25),)
    assert joint_command(_joint_state_bytes(["insertion"], [], [0.01])) == ((DriveMode.VELOCITY, 0.01),)
    assert joint_command(_joint_state_bytes(["rotation", "insertion"], [], [], [0.0, 0.3])) == ((DriveMode.FORCE, 0.3),)
    with pytest.raises(CommandRefused, match="not the joint 'insertion'"):
        joint_command(_joint_state_bytes(["elbow"], [0.1]))
    with pytest.raises(CommandRefused, match="fills none"):
        joint_command(_joint_state_bytes(["insertion"]))
    with pytest.raises(CommandRefused, match="JointState"):
        joint_command(b"\x00\x01\x00\x00\xff")


def test_a_crtk_joint_command_is_read_by_order_without_names_and_by_name_with_them():
    assert crtk_command(_joint_state_bytes([], [0.25], [0.5]), 0, "servo_jp") == ((DriveMode.POSITION, 0.25),)
    assert crtk_command(_joint_state_bytes([], [], [0.01]), 1, "servo_jv") == ((DriveMode.VELOCITY, 0.01),)
    assert crtk_command(_joint_state_bytes([], [0.1, 0.2], [], [0.3, 0.4]), 2, "servo_jf", SPATIAL_JOINT_NAMES) == (
        (DriveMode.FORCE, 0.3), (RotationMode.TORQUE, 0.4))
    assert crtk_command(_joint_state_bytes(["rotation", "insertion"], [0.1, 0.2]), 0, "servo_jp", SPATIAL_JOINT_NAMES) \
        == ((RotationMode.POSITION, 0.1), (DriveMode.POSITION, 0.2))
    with pytest.raises(CommandRefused, match="servo_jp has 2 position values for the 1 of measured_js"):
        crtk_command(_joint_state_bytes([], [0.1, 0.2]), 0, "servo_jp")
    with pytest.raises(CommandRefused, match="servo_jp has 1 position values for the 2 of measured_js"):
        crtk_command(_joint_state_bytes([], [0.1]), 0, "servo_jp", SPATIAL_JOINT_NAMES)
    with pytest.raises(CommandRefused, match=r"move_jp names \['elbow'\]"):
        crtk_command(_joint_state_bytes(["elbow"], [0.1]), 0, "move_jp")
    assert port("move_jp").move and port("servo_jv").held is False and port("servo_jp").held


def test_a_state_command_is_read_from_its_string_stamped_and_an_unknown_word_refused():
    store = get_typestore(Stores.ROS2_JAZZY)
    store.register(get_types_from_msg((REPO / "msg_packages/crtk_msgs/msg/StringStamped.msg").read_text(),
                                      "crtk_msgs/msg/StringStamped"))

    def serialized(word: str) -> bytes:
        message = store.types["crtk_msgs/msg/StringStamped"](header=_header(store.types, 3, 4), string=word)
        return bytes(store.serialize_cdr(message, "crtk_msgs/msg/StringStamped"))

    assert state_command(serialized("disable")) == "disable"
    with pytest.raises(CommandRefused, match="state_command 'unhome' is not one of enable, disable"):
        state_command(serialized("unhome"))


def test_crtk_interface_false_leaves_out_exactly_the_crtk_ports():
    with_crtk, without = ports_for("realtime"), ports_for("realtime", crtk=False)
    assert {p.name for p in with_crtk} - {p.name for p in without} == {
        "state_command", "servo_jp", "servo_jv", "servo_jf", "move_jp", "measured_js", "setpoint_js", "measured_cp",
        "measured_cv", "measured_cf", "operating_state"}
    assert port("measured_cp").layout(3) == port("tip_pose").layout(3) and port("measured_cp").values is port("tip_pose").values


def test_every_output_has_a_layout_values_and_columns_that_agree():
    scenario = load_scenario(DEFAULT_SCENARIO)
    model = scenario.build_model()
    out = model.output()
    n_nodes = scenario.instrument.n_nodes
    for output in [p for p in PORTS if p.direction is Direction.OUTPUT]:
        layout = output.layout(n_nodes)
        assert output.values(out).size == layout.n_values == len(output.columns(n_nodes)), output.name


def _reference(type_name, build):
    """rosbags' serialization of a message that build(types) makes."""
    types = TYPESTORE.types
    return bytes(TYPESTORE.serialize_cdr(build(types), type_name))


def _time(types, sec, nanosec):
    return types["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec)


def _header(types, sec, nanosec):
    return types["std_msgs/msg/Header"](stamp=_time(types, sec, nanosec), frame_id="tube")


def test_layouts_encode_what_rosbags_serializes_and_decode_it_back():
    """Each message shape built by the layout equals rosbags' bytes for the same values (padding
    zero in both), and decoding gives the values and stamp back."""
    rng = np.random.default_rng(3)
    sec, nanosec = 12, 345678901
    time_s = sec + nanosec * 1e-9

    def pose(types, v):
        return types["geometry_msgs/msg/Pose"](position=types["geometry_msgs/msg/Point"](x=v[0], y=v[1], z=v[2]),
                                               orientation=types["geometry_msgs/msg/Quaternion"](
                                                   x=v[3], y=v[4], z=v[5], w=v[6]))

    def vector(types, v):
        return types["geometry_msgs/msg/Vector3"](x=v[0], y=v[1], z=v[2])

    n_poses = 5
    cases = {
        "pose_stamped": (cdr.stamped_doubles(7, "tube"), 7, "geometry_msgs/msg/PoseStamped",
                         lambda t, v: t["geometry_msgs/msg/PoseStamped"](header=_header(t, sec, nanosec), pose=pose(t, v))),
        "wrench_stamped": (cdr.stamped_doubles(6, "tube"), 6, "geometry_msgs/msg/WrenchStamped",
                           lambda t, v: t["geometry_msgs/msg/WrenchStamped"](
                               header=_header(t, sec, nanosec),
                               wrench=t["geometry_msgs/msg/Wrench"](force=vector(t, v[:3]), torque=vector(t, v[3:])))),
        "pose_array": (cdr.pose_array(n_poses, "tube"), 7 * n_poses, "geometry_msgs/msg/PoseArray",
                       lambda t, v: t["geometry_msgs/msg/PoseArray"](
                           header=_header(t, sec, nanosec), poses=[pose(t, v[7 * i:7 * i + 7]) for i in range(n_poses)])),
        "joint_state": (cdr.joint_state(("insertion", "rotation"), "tube"), 6, "sensor_msgs/msg/JointState",
                        lambda t, v: t["sensor_msgs/msg/JointState"](
                            header=_header(t, sec, nanosec), name=["insertion", "rotation"], position=v[0:2],
                            velocity=v[2:4], effort=v[4:6])),
        "multi_array": (cdr.float64_multi_array([("node", 3, 24), ("x,y,z,fx,fy,fz,fn,ft", 8, 8)]), 24,
                        "std_msgs/msg/Float64MultiArray",
                        lambda t, v: t["std_msgs/msg/Float64MultiArray"](
                            layout=t["std_msgs/msg/MultiArrayLayout"](
                                dim=[t["std_msgs/msg/MultiArrayDimension"](label="node", size=3, stride=24),
                                     t["std_msgs/msg/MultiArrayDimension"](label="x,y,z,fx,fy,fz,fn,ft", size=8,
                                                                             stride=8)],
                                data_offset=0), data=v)),
        "float64": (cdr.float64(), 1, "std_msgs/msg/Float64", lambda t, v: t["std_msgs/msg/Float64"](data=v[0])),
        "clock": (cdr.clock(), 0, "rosgraph_msgs/msg/Clock",
                  lambda t, v: t["rosgraph_msgs/msg/Clock"](clock=_time(t, sec, nanosec))),
    }
    for name, (layout, count, type_name, build) in cases.items():
        values = rng.normal(size=count)
        encoded = layout.encode(values, time_s)
        assert encoded == _reference(type_name, lambda types, build=build, values=values: build(types, values)), name
        decoded = layout.decode([encoded, encoded])
        np.testing.assert_array_equal(decoded.values, [values, values])
        if layout.stamp_offset is not None:
            assert decoded.stamp_s == pytest.approx([time_s, time_s], abs=1e-9)


def test_decoding_refuses_another_shape_instead_of_misreading_it():
    layout = cdr.joint_state(("insertion",), "tube")
    other_name = cdr.joint_state(("rotation__",), "tube").encode(np.zeros(3), 1.0)
    with pytest.raises(cdr.LayoutMismatch, match="outside its numbers"):
        layout.decode([layout.encode(np.ones(3), 1.0), other_name])
    with pytest.raises(cdr.LayoutMismatch, match="lengths"):
        layout.decode([cdr.pose_array(2, "tube").encode(np.zeros(14), 1.0)])



def test_a_ground_truth_topic_is_no_namespace_of_the_measured_port():
    from flex_instrument_sim.interface.table import relative_topic
    assert relative_topic("/ground_truth/joint_states", port("joint_states")) is None
    assert relative_topic("/left/ground_truth/tip/pose", port("tip_pose")) is None
    assert relative_topic("/left/ground_truth/tip/pose", port("ground_truth_tip_pose")) == "/left"
    assert relative_topic("/left/joint_states", port("joint_states")) == "/left"
