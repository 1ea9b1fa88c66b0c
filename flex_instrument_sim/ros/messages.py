"""The plant's messages that rclpy builds (INTERFACE.md): contact and tube markers, diagnostics,
and the stamp conversions. The fixed-shape outputs are serialized without rclpy, by the layouts
of `interface.cdr` that `interface.table` names."""

from __future__ import annotations

import importlib
import struct

import numpy as np

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from std_msgs.msg import ColorRGBA
from rclpy.serialization import serialize_message
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from visualization_msgs.msg import Marker, MarkerArray
from geometry_msgs.msg import Point, Vector3

from ..bag.schema import SchemaError, split_type
from ..core.outline import CENTRE_LINE, Lines, SteeredOutline, tube_lines
from ..interface import cdr
from ..interface.table import FRAME_ID, NODE_NAME, Qos
from ..physics import StepOutput, Tube
from ..physics.segments import BendingSection

#: Length (m) of the contact-force arrow per newton in contact/markers.
ARROW_M_PER_N = 2.0


def message_class(type_name: str):
    """The Python class of an installed message type ('pkg/msg/Type')."""
    package, name = split_type(type_name)
    try:
        return getattr(importlib.import_module(f"{package}.msg"), name)
    except (ImportError, AttributeError):
        raise SchemaError(f"message type {type_name} is not installed (no {package}.msg.{name})") from None


def operating_state_message(stamp_ns: int, state: str, busy: bool):
    """crtk_msgs/OperatingState: state (ENABLED, DISABLED, PAUSED, FAULT), homed, busy while a move
    is under way, stamped stamp_ns (simulated time, ns)."""
    message = message_class("crtk_msgs/msg/OperatingState")(state=state, is_homed=True, is_busy=busy)
    message.header.stamp = Time(sec=stamp_ns // 1_000_000_000, nanosec=stamp_ns % 1_000_000_000)
    message.header.frame_id = FRAME_ID
    return message


def qos_profile(qos: Qos) -> QoSProfile:
    """The rclpy profile of an interface-table QoS."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=qos.depth,
                      reliability=ReliabilityPolicy[qos.reliability.upper()],
                      durability=DurabilityPolicy[qos.durability.upper()])


def table_qos(profile) -> Qos:
    """The interface-table QoS of an rclpy QoSProfile (or a TopicEndpointInfo's qos_profile)."""
    return Qos(profile.reliability.name.lower(), profile.durability.name.lower(), profile.history.name.lower(),
               int(profile.depth))


def stamp(time_s: float) -> Time:
    """A builtin_interfaces/Time for a time in seconds (>= 0)."""
    sec, nanosec = cdr.stamp_parts(time_s)
    return Time(sec=sec, nanosec=nanosec)


def time_of(message_stamp: Time) -> float:
    """Seconds of a builtin_interfaces/Time."""
    return message_stamp.sec + message_stamp.nanosec * 1e-9


class ContactMarkers:
    """contact/markers: one arrow per node, kept and refilled (building markers field by field
    costs more than a physics step), or its bytes patched (rclpy serializes it in about 1 ms)."""

    def __init__(self, n_nodes: int):
        self.message = MarkerArray(markers=[_contact_arrow(node) for node in range(n_nodes)])
        self._template = bytes(serialize_message(self.message))
        self._stamp_offsets, self._point_offsets = _marker_offsets(n_nodes)

    def filled(self, out: StepOutput) -> MarkerArray:
        """Each arrow from its node along the node's wall force in 3-D (ARROW_M_PER_N m per N;
        zero length without contact, so that ids stay stable; z = 0 in the planar model)."""
        when = stamp(out.time_s)
        for marker, (x, y, z), (fx, fy, fz) in zip(self.message.markers, out.node_positions_m.tolist(),
                                                   out.contact_force_n.tolist()):
            marker.header.stamp = when
            start, end = marker.points
            start.x, start.y, start.z = x, y, z
            end.x, end.y, end.z = x + ARROW_M_PER_N * fx, y + ARROW_M_PER_N * fy, z + ARROW_M_PER_N * fz
        return self.message

    def serialized(self, out: StepOutput) -> bytes:
        """filled(out) serialized: its stamps and arrow points written into the bytes of the
        message serialized once (the same message as serialize_message gives; the padding bytes
        are those of the first serialization)."""
        data = bytearray(self._template)
        when = _STAMP.pack(*cdr.stamp_parts(out.time_s))
        for offset in self._stamp_offsets:
            data[offset:offset + 8] = when
        for (start, end), (x, y, _), (fx, fy, _) in zip(self._point_offsets, out.node_positions_m.tolist(),
                                                        out.contact_force_n.tolist()):
            _XY.pack_into(data, start, x, y)
            _XY.pack_into(data, end, x + ARROW_M_PER_N * fx, y + ARROW_M_PER_N * fy)
        return bytes(data)


_STAMP = struct.Struct("<iI")
_XY = struct.Struct("<dd")


def _marker_offsets(n_nodes: int) -> tuple[list[int], list[tuple[int, int]]]:
    """Where each arrow's stamp and its two points' x, y are in the serialized contact markers:
    found in a probe message whose stamps and coordinates are values that occur nowhere else."""
    probe = MarkerArray(markers=[_contact_arrow(node) for node in range(n_nodes)])
    for node, marker in enumerate(probe.markers):
        marker.header.stamp = Time(sec=0x5A5A0000 + node, nanosec=0x3C3C0000 + node)
        start, end = marker.points
        start.x, start.y, end.x, end.y = (1.0e300 * (1.0 + 1e-6 * (4 * node + k)) for k in range(4))
    data = bytes(serialize_message(probe))

    def where(pattern: bytes) -> int:
        offset = data.find(pattern)
        if offset < 0 or data.find(pattern, offset + 1) >= 0:
            raise AssertionError("the contact markers' probe values are not unique in its bytes")
        return offset

    stamps = [where(_STAMP.pack(m.header.stamp.sec, m.header.stamp.nanosec)) for m in probe.markers]
    points = [(where(_XY.pack(m.points[0].x, m.points[0].y)), where(_XY.pack(m.points[1].x, m.points[1].y)))
              for m in probe.markers]
    return stamps, points


def _contact_arrow(node: int) -> Marker:
    marker = Marker(type=Marker.ARROW, action=Marker.ADD, id=node, ns="contact_force",
                    color=ColorRGBA(r=0.9, g=0.2, b=0.1, a=1.0))
    marker.header.frame_id = FRAME_ID
    marker.pose.orientation.w = 1.0
    marker.scale = Vector3(x=0.0005, y=0.001, z=0.001)
    marker.points = [Point(), Point()]
    return marker


def tube_markers(tube: Tube | None, time_s: float = 0.0, spatial: bool = False) -> MarkerArray:
    """The centre line (grey, dashed in spirit) and the walls at a and b as line strips (the
    lines of core.outline.tube_lines): the two in the XY plane of a planar tube, four along the 3-D
    wall (+-n, +-b) of any other or where spatial (the spatial model's); stamped time_s (s: the
    tube's shape then)."""
    return MarkerArray() if tube is None else _line_markers(tube_lines(tube, spatial=spatial), time_s)


def _line_markers(lines: Lines, time_s: float) -> MarkerArray:
    markers = []
    for index, (name, points) in enumerate(lines):
        colour = ColorRGBA(r=0.3, g=0.3, b=0.3, a=1.0) if name == CENTRE_LINE else ColorRGBA(r=0.6, g=0.6, b=0.8, a=0.8)
        marker = Marker(type=Marker.LINE_STRIP, action=Marker.ADD, id=index, ns=name, color=colour)
        marker.header.frame_id = FRAME_ID
        marker.header.stamp = stamp(time_s)
        marker.pose.orientation.w = 1.0
        marker.scale.x = 0.0005
        marker.points = [Point(x=float(p[0]), y=float(p[1]), z=float(p[2]) if len(p) == 3 else 0.0)
                         for p in points.tolist()]
        markers.append(marker)
    return MarkerArray(markers=markers)


class SteeredTubeMarkers:
    """tube/markers of a tube whose bending section is steered, serialized at any angle and plane
    by writing the stamps and points into the bytes of the message serialized once (rclpy builds
    and serializes the 6000 to 11 000 points of a 1.2 m tube in 0.2 to 0.5 s: a real-time loop
    cannot). Its lines are those of tube_markers(tube, spatial=spatial) with the section moved."""

    def __init__(self, tube: Tube, bending: BendingSection, spatial: bool = False):
        self.outline = SteeredOutline(tube, bending, spatial=spatial)
        lines = self.outline.lines(bending.angle_rad)
        probe = _line_markers(lines, 0.0)
        for index, marker in enumerate(probe.markers):  # values that occur nowhere else in the bytes
            marker.header.stamp = Time(sec=0x5A5A0000 + index, nanosec=0x3C3C0000 + index)
            marker.points[0].x = 1.0e300 * (1.0 + 1e-6 * index)
        data = bytes(serialize_message(probe))
        self._template = bytes(serialize_message(_line_markers(lines, 0.0)))
        self._stamps = [data.index(_STAMP.pack(m.header.stamp.sec, m.header.stamp.nanosec)) for m in probe.markers]
        self._points = [(data.index(struct.pack("<d", m.points[0].x)), len(m.points)) for m in probe.markers]

    def serialized(self, angle_rad: float, time_s: float, plane_rad: float | None = None) -> bytes:
        """The markers of the tube with its section at angle_rad in plane_rad (rad; None: its
        configured plane), stamped time_s (s)."""
        data = bytearray(self._template)
        when = _STAMP.pack(*cdr.stamp_parts(time_s))
        for offset in self._stamps:
            data[offset:offset + 8] = when
        for (offset, count), (_, points) in zip(self._points, self.outline.lines(angle_rad, plane_rad)):
            xyz = np.zeros((count, 3))
            xyz[:, :points.shape[1]] = points
            data[offset:offset + 24 * count] = xyz.astype("<f8").tobytes()
        return bytes(data)


def diagnostic_array(time_s: float, level: bytes, message: str, values: dict[str, object]) -> DiagnosticArray:
    status = DiagnosticStatus(level=level, name=f"{NODE_NAME}: physics", message=message,
                              hardware_id="flex_instrument_sim",
                              values=[KeyValue(key=k, value=str(v)) for k, v in values.items()])
    array_ = DiagnosticArray(status=[status])
    array_.header.stamp = stamp(time_s)
    array_.header.frame_id = FRAME_ID
    return array_
