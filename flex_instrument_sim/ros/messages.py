"""StepOutput to ROS messages (INTERFACE.md): every stamped message in frame `tube`, SI units.

`OutputMessages` keeps one instance of each message and refills it per publication: building
fresh messages field by field costs more than the physics step at 1 kHz.
"""

from __future__ import annotations

import array
import math
import struct

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Point, Pose, PoseArray, PoseStamped, TwistStamped, Vector3, WrenchStamped
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import ColorRGBA, Float64, Float64MultiArray, MultiArrayDimension
from visualization_msgs.msg import Marker, MarkerArray

from ..physics import StepOutput, Tube

FRAME_ID = "tube"
CONTACT_COLUMNS = "x,y,z,fx,fy,fz,fn,ft"
JOINT_NAME = "insertion"
#: Length (m) of the contact-force arrow per newton in contact/markers.
ARROW_M_PER_N = 2.0


def stamp_parts(time_s: float) -> tuple[int, int]:
    """(sec, nanosec) of a time in seconds (>= 0)."""
    nanoseconds = int(round(time_s * 1e9))
    return nanoseconds // 1_000_000_000, nanoseconds % 1_000_000_000


def stamp(time_s: float) -> Time:
    """A builtin_interfaces/Time for a time in seconds (>= 0)."""
    sec, nanosec = stamp_parts(time_s)
    return Time(sec=sec, nanosec=nanosec)


def time_of(message_stamp: Time) -> float:
    return message_stamp.sec + message_stamp.nanosec * 1e-9


def float64_value(data: bytes) -> float:
    """The value of a serialized std_msgs/Float64 (little-endian CDR: 4-byte header, the double)."""
    if len(data) == 12 and data[1] == 1:
        return struct.unpack_from("<d", data, 4)[0]
    from rclpy.serialization import deserialize_message

    return deserialize_message(data, Float64).data


def _set_pose(pose: Pose, x: float, y: float, angle_rad: float) -> None:
    pose.position.x, pose.position.y, pose.position.z = x, y, 0.0
    pose.orientation.x, pose.orientation.y = 0.0, 0.0
    pose.orientation.z, pose.orientation.w = math.sin(0.5 * angle_rad), math.cos(0.5 * angle_rad)


def _set_vector(vector: Vector3, values: np.ndarray) -> None:
    vector.x, vector.y, vector.z = float(values[0]), float(values[1]), float(values[2])


#: The messages published at publish_rate, by OutputMessages attribute.
OUTPUTS = ("tip_pose", "tip_twist", "tip_wrench", "proximal_wrench", "tube_wrench", "contact_forces", "nodes",
           "joint_states", "clock")


class OutputMessages:
    """The plant's output messages, one instance each, refilled from a StepOutput by `filled`."""

    def __init__(self, n_nodes: int):
        self.n_nodes = n_nodes
        self.tip_pose = PoseStamped()
        self.tip_twist = TwistStamped()
        self.tip_wrench = WrenchStamped()
        self.proximal_wrench = WrenchStamped()
        self.tube_wrench = WrenchStamped()
        self.nodes = PoseArray()
        self.nodes.poses = [Pose() for _ in range(n_nodes)]
        self.joint_states = JointState(name=[JOINT_NAME])
        self.contact_forces = Float64MultiArray()
        self.contact_forces.layout.dim = [
            MultiArrayDimension(label="node", size=n_nodes, stride=8 * n_nodes),
            MultiArrayDimension(label=CONTACT_COLUMNS, size=8, stride=8),
        ]
        self.clock = Clock()
        self.contact_markers = MarkerArray(markers=[_contact_arrow(node) for node in range(n_nodes)])
        self._table = np.zeros((n_nodes, 8))
        for message in (self.tip_pose, self.tip_twist, self.tip_wrench, self.proximal_wrench, self.tube_wrench,
                        self.nodes, self.joint_states):
            message.header.frame_id = FRAME_ID

    def filled(self, name: str, out: StepOutput):
        """The output message `name` (one of OUTPUTS) refilled from out."""
        message = getattr(self, name)
        getattr(self, f"_fill_{name}")(message, out)
        return message

    @staticmethod
    def _fill_tip_pose(message: PoseStamped, out: StepOutput) -> None:
        message.header.stamp = stamp(out.time_s)
        tip = out.node_positions_m[-1]
        _set_pose(message.pose, float(tip[0]), float(tip[1]), float(out.node_angles_rad[-1]))

    @staticmethod
    def _fill_tip_twist(message: TwistStamped, out: StepOutput) -> None:
        message.header.stamp = stamp(out.time_s)
        _set_vector(message.twist.linear, out.node_velocities_m_s[-1])
        _set_vector(message.twist.angular, out.node_angular_velocities_rad_s[-1])

    @staticmethod
    def _set_wrench(message: WrenchStamped, time_s: float, force: np.ndarray, torque: np.ndarray) -> None:
        message.header.stamp = stamp(time_s)
        _set_vector(message.wrench.force, force)
        _set_vector(message.wrench.torque, torque)

    def _fill_tip_wrench(self, message: WrenchStamped, out: StepOutput) -> None:
        self._set_wrench(message, out.time_s, out.tip_load_force_n, out.tip_load_moment_nm)

    def _fill_proximal_wrench(self, message: WrenchStamped, out: StepOutput) -> None:
        self._set_wrench(message, out.time_s, out.drive_force_n, out.drive_moment_nm)

    def _fill_tube_wrench(self, message: WrenchStamped, out: StepOutput) -> None:
        self._set_wrench(message, out.time_s, out.wall_force_n, out.wall_moment_nm)

    @staticmethod
    def _fill_nodes(message: PoseArray, out: StepOutput) -> None:
        message.header.stamp = stamp(out.time_s)
        for pose, (x, y, _), angle in zip(message.poses, out.node_positions_m.tolist(), out.node_angles_rad.tolist()):
            _set_pose(pose, x, y, angle)

    @staticmethod
    def _fill_joint_states(message: JointState, out: StepOutput) -> None:
        message.header.stamp = stamp(out.time_s)
        message.position = array.array("d", [out.insertion_m])
        message.velocity = array.array("d", [float(out.node_velocities_m_s[0, 0])])
        message.effort = array.array("d", [float(out.drive_force_n[0])])

    def _fill_contact_forces(self, message: Float64MultiArray, out: StepOutput) -> None:
        table = self._table
        table[:, 0:3] = out.node_positions_m
        table[:, 3:6] = out.contact_force_n
        table[:, 6] = out.normal_force_n
        table[:, 7] = out.tangential_force_n
        message.data = array.array("d", table.tobytes())

    @staticmethod
    def _fill_clock(message: Clock, out: StepOutput) -> None:
        message.clock = stamp(out.time_s)

    def fill_markers(self, out: StepOutput) -> None:
        """contact/markers: an arrow per node from the node along its wall force
        (ARROW_M_PER_N m per N; zero length without contact, so that ids stay stable)."""
        when = stamp(out.time_s)
        for marker, (x, y, _), (fx, fy, _) in zip(self.contact_markers.markers, out.node_positions_m.tolist(),
                                                  out.contact_force_n.tolist()):
            marker.header.stamp = when
            start, end = marker.points
            start.x, start.y = x, y
            end.x, end.y = x + ARROW_M_PER_N * fx, y + ARROW_M_PER_N * fy


def _contact_arrow(node: int) -> Marker:
    marker = Marker(type=Marker.ARROW, action=Marker.ADD, id=node, ns="contact_force",
                    color=ColorRGBA(r=0.9, g=0.2, b=0.1, a=1.0))
    marker.header.frame_id = FRAME_ID
    marker.pose.orientation.w = 1.0
    marker.scale = Vector3(x=0.0005, y=0.001, z=0.001)
    marker.points = [Point(), Point()]
    return marker


def tube_markers(tube: Tube | None) -> MarkerArray:
    """The centre line (grey, dashed in spirit) and the walls at a and b as line strips."""
    if tube is None:
        return MarkerArray()
    lines = [("centre_line", tube.centre_line(), ColorRGBA(r=0.3, g=0.3, b=0.3, a=1.0))]
    for label, offset in (("wall_a", tube.inner_offset_m), ("wall_b", tube.outer_offset_m)):
        for side, wall in enumerate(tube.walls(offset)):
            lines.append((f"{label}_{side}", wall, ColorRGBA(r=0.6, g=0.6, b=0.8, a=0.8)))
    markers = []
    for index, (name, points, colour) in enumerate(lines):
        marker = Marker(type=Marker.LINE_STRIP, action=Marker.ADD, id=index, ns=name, color=colour)
        marker.header.frame_id = FRAME_ID
        marker.pose.orientation.w = 1.0
        marker.scale.x = 0.0005
        marker.points = [Point(x=float(x), y=float(y), z=0.0) for x, y in points]
        markers.append(marker)
    return MarkerArray(markers=markers)


def diagnostic_array(time_s: float, level: bytes, message: str, values: dict[str, object]) -> DiagnosticArray:
    status = DiagnosticStatus(level=level, name="flex_instrument_plant: physics", message=message,
                              hardware_id="flex_instrument_sim",
                              values=[KeyValue(key=k, value=str(v)) for k, v in values.items()])
    array_ = DiagnosticArray(status=[status])
    array_.header.stamp = stamp(time_s)
    array_.header.frame_id = FRAME_ID
    return array_


def _tail_numbers(name: str, out: StepOutput) -> np.ndarray:
    """The numbers that end the CDR bytes of output `name` (all after its header), in order."""
    if name == "tip_pose":
        x, y, _ = out.node_positions_m[-1]
        half = 0.5 * float(out.node_angles_rad[-1])
        return np.array([x, y, 0.0, 0.0, 0.0, math.sin(half), math.cos(half)])
    if name == "tip_twist":
        return np.concatenate([out.node_velocities_m_s[-1], out.node_angular_velocities_rad_s[-1]])
    if name == "tip_wrench":
        return np.concatenate([out.tip_load_force_n, out.tip_load_moment_nm])
    if name == "proximal_wrench":
        return np.concatenate([out.drive_force_n, out.drive_moment_nm])
    if name == "tube_wrench":
        return np.concatenate([out.wall_force_n, out.wall_moment_nm])
    if name == "contact_forces":
        return np.column_stack([out.node_positions_m, out.contact_force_n, out.normal_force_n,
                                out.tangential_force_n]).ravel()
    if name == "nodes":
        half = 0.5 * out.node_angles_rad
        zeros = np.zeros_like(half)
        return np.column_stack([out.node_positions_m[:, :2], zeros, zeros, zeros, np.sin(half), np.cos(half)]).ravel()
    if name == "joint_states":  # position, velocity, effort: each a 1-long sequence (count, pad, value)
        return np.array([out.insertion_m, float(out.node_velocities_m_s[0, 0]), float(out.drive_force_n[0])])
    return np.zeros(0)


#: Bytes from the end of a one-joint JointState's CDR to its position, velocity and effort (each
#: a 1-long sequence: count, padding, the double).
JOINT_STATE_OFFSETS = (40, 24, 8)
#: Where the numbers go, from the end of the bytes: one contiguous block, or (for joint_states)
#: one double per 16-byte sequence.
_SPREAD = {"joint_states": JOINT_STATE_OFFSETS}
_STAMPED = {"tip_pose", "tip_twist", "tip_wrench", "proximal_wrench", "tube_wrench", "nodes", "joint_states", "clock"}


class SerializedOutputs:
    """The output messages as CDR bytes built directly: the stamp and the numbers packed into a
    template that rclpy serialized once (rclpy's own serialization cost 10 to 40 us per message,
    more than a physics step). Each layout is checked against rclpy at start with made-up numbers;
    a message whose check fails is serialized by rclpy instead. The alignment padding comes from
    the template, so equal outputs give equal bytes."""

    def __init__(self, messages: OutputMessages, sample: StepOutput):
        from rclpy.serialization import deserialize_message, serialize_message

        self._serialize = serialize_message
        self.messages = messages
        self._templates: dict[str, bytes] = {}
        generator = np.random.default_rng(7)
        made_up = sample.__class__(**{
            field: (generator.normal(size=np.shape(value)) if isinstance(value, np.ndarray) and value.dtype.kind == "f"
                    else value)
            for field, value in vars(sample).items()})
        made_up = made_up.__class__(**{**vars(made_up), "time_s": 12.345678901, "insertion_m": 0.123})
        for name in OUTPUTS:
            template = serialize_message(messages.filled(name, sample))
            self._templates[name] = template
            # Compared as messages: rclpy leaves whatever was in memory in the alignment padding.
            expected = messages.filled(name, made_up)
            if deserialize_message(self._fast(name, made_up), type(expected)) != expected:
                del self._templates[name]

    @property
    def fast(self) -> list[str]:
        """The outputs built directly (the rest go through rclpy)."""
        return list(self._templates)

    def _fast(self, name: str, out: StepOutput) -> bytes:
        data = bytearray(self._templates[name])
        if name in _STAMPED:
            struct.pack_into("<iI", data, 4, *stamp_parts(out.time_s))
        numbers = _tail_numbers(name, out)
        if name in _SPREAD:
            for offset, value in zip(_SPREAD[name], numbers):
                struct.pack_into("<d", data, len(data) - offset, value)
        elif numbers.size:
            data[len(data) - 8 * numbers.size:] = numbers.astype("<f8").tobytes()
        return bytes(data)

    def serialized(self, name: str, out: StepOutput) -> bytes:
        if name in self._templates:
            return self._fast(name, out)
        return self._serialize(self.messages.filled(name, out))
