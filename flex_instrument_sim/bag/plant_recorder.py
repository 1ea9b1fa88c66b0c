"""What the plant records: its inputs (every command, as the loop took it) and its outputs (at the
publish rate, whoever listens), stamped with simulated time, plus a `flex_instrument_sim`
metadata record (the scenario and the rates) from which `resim` rebuilds the plant."""

from __future__ import annotations

import yaml
from rclpy.serialization import serialize_message

from ..physics import StepOutput
from ..ros.messages import OutputMessages, SerializedOutputs
from .reader import METADATA_NAME
from .writer import BagWriter, QosProfile

#: Relative topic and type of every recorded stream; the command topics are the inputs.
OUTPUT_TYPES = {
    "tip_pose": ("tip/pose", "geometry_msgs/msg/PoseStamped"),
    "tip_twist": ("tip/twist", "geometry_msgs/msg/TwistStamped"),
    "tip_wrench": ("tip/wrench", "geometry_msgs/msg/WrenchStamped"),
    "proximal_wrench": ("proximal/wrench", "geometry_msgs/msg/WrenchStamped"),
    "tube_wrench": ("tube/wrench", "geometry_msgs/msg/WrenchStamped"),
    "contact_forces": ("contact/forces", "std_msgs/msg/Float64MultiArray"),
    "nodes": ("instrument/nodes", "geometry_msgs/msg/PoseArray"),
    "joint_states": ("joint_states", "sensor_msgs/msg/JointState"),
    "clock": ("/clock", "rosgraph_msgs/msg/Clock"),
}
COMMAND_TYPE = "std_msgs/msg/Float64"
COMMAND_TOPICS = ("insertion/position_cmd", "insertion/velocity_cmd", "insertion/force_cmd")
OTHER_TYPES = {
    "contact/markers": "visualization_msgs/msg/MarkerArray",
    "tube/markers": "visualization_msgs/msg/MarkerArray",
    "diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
}
INPUT_QOS = [QosProfile(reliability="best_effort")]
LATCHED_QOS = [QosProfile(durability="transient_local", depth=1)]


def full_name(namespace: str, topic: str) -> str:
    """The absolute topic name in namespace ('' or '/left')."""
    return topic if topic.startswith("/") else f"{namespace.rstrip('/')}/{topic}"


def _ns(time_s: float) -> int:
    return int(round(time_s * 1e9))


class PlantRecorder:
    """Records one plant run into an MCAP file (see module doc)."""

    def __init__(self, path: str, scenario, physics_rate_hz: float, publish_rate_hz: float, time_mode: str,
                 namespace: str = "", command_timeout_s: float = 0.5, max_speed_m_s: float | None = None,
                 max_accel_m_s2: float | None = None):
        limits = scenario.limits
        metadata = {METADATA_NAME: {
            "scenario_yaml": yaml.safe_dump(scenario.data, sort_keys=False),
            "physics_rate_hz": repr(float(physics_rate_hz)),
            "publish_rate_hz": repr(float(publish_rate_hz)),
            "time_mode": time_mode,
            "command_timeout_s": repr(float(command_timeout_s)),
            "max_speed_m_s": repr(float(limits.max_speed_m_s if max_speed_m_s is None else max_speed_m_s)),
            "max_accel_m_s2": repr(float(limits.max_accel_m_s2 if max_accel_m_s2 is None else max_accel_m_s2)),
        }}
        self.writer = BagWriter(path, metadata)
        self.namespace = namespace
        self._serialized = None  # for outputs(), made from the first StepOutput
        self._channels: dict[str, int] = {}
        for name, (topic, type_name) in OUTPUT_TYPES.items():
            if name == "clock" and time_mode == "external":
                continue
            self._channels[topic] = self.writer.add_topic(full_name(namespace, topic), type_name)
        for topic in COMMAND_TOPICS:
            self._channels[topic] = self.writer.add_topic(full_name(namespace, topic), COMMAND_TYPE, INPUT_QOS)
        for topic, type_name in OTHER_TYPES.items():
            qos = LATCHED_QOS if topic == "tube/markers" else None
            self._channels[topic] = self.writer.add_topic(full_name(namespace, topic), type_name, qos)

    def output(self, name: str, data: bytes, time_s: float) -> None:
        """Record the serialized output `name` (an OutputMessages attribute) at time_s."""
        channel = self._channels.get(OUTPUT_TYPES[name][0])
        if channel is not None:
            self.writer.write(channel, _ns(time_s), data)

    def outputs(self, out: StepOutput) -> None:
        """Record every output at out.time_s (serialized by this recorder)."""
        if self._serialized is None:
            self._serialized = SerializedOutputs(OutputMessages(len(out.node_angles_rad)), out)
        for name in OUTPUT_TYPES:
            self.output(name, self._serialized.serialized(name, out), out.time_s)

    def message(self, topic: str, message, time_s: float) -> None:
        """Record a message on one of the plant's topics (relative name) at time_s."""
        self.serialized(topic, serialize_message(message), time_s)

    def serialized(self, topic: str, data: bytes, time_s: float) -> None:
        """Record serialized bytes on one of the plant's topics (relative name) at time_s."""
        self.writer.write(self._channels[topic], _ns(time_s), data)

    def close(self) -> None:
        self.writer.close()
