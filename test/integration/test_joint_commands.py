"""ros2_control-style I/O: a controller shaped like topic_based_ros2_control sends JointState
commands on joint_commands (QoS depth 1, only when the command changes by more than a threshold)
and reads joint_states with SensorDataQoS."""

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64

from flex_instrument_sim.ros.messages import time_of
from flex_instrument_sim.testing import plant_session

#: topic_based_ros2_control's trigger_joint_command_threshold, m.
THRESHOLD_M = 1e-5


class TopicBasedHardware:
    """Position commands of a 10 mm/s ramp for ramp_s of plant time, each sent only when it
    differs from the last one sent by more than THRESHOLD_M; then silence."""

    def __init__(self, node, ramp_s: float, speed_m_s: float = 0.010):
        self.ramp_s, self.speed_m_s = ramp_s, speed_m_s
        self.last_sent_m = None
        self.sent = 0
        self._command = node.create_publisher(JointState, "joint_commands", 1)
        node.create_subscription(JointState, "joint_states", self._on_joints, qos_profile_sensor_data)

    def target_m(self, time_s: float) -> float:
        return self.speed_m_s * min(time_s, self.ramp_s)

    def _on_joints(self, message: JointState) -> None:
        target = self.target_m(time_of(message.header.stamp))
        if self.last_sent_m is not None and abs(target - self.last_sent_m) <= THRESHOLD_M:
            return
        self._command.publish(JointState(name=["insertion"], position=[target]))
        self.last_sent_m, self.sent = target, self.sent + 1


def test_a_topic_based_ros2_control_stream_is_followed_and_held_when_it_falls_silent():
    parameters = {"time_mode": "realtime", "publish_rate": 100.0, "joint_states_qos": "sensor_data"}
    with plant_session(parameters) as session:
        client = session.client
        joints = client.subscribe("joint_states", JointState, qos=qos_profile_sensor_data)
        hardware = TopicBasedHardware(client.node, ramp_s=0.5)
        start_s = time_of(joints.wait_for().header.stamp)
        settled = joints.wait_for(lambda m: time_of(m.header.stamp) > start_s + 2.0, timeout_s=30.0)
        held = [m for m in joints.messages if time_of(m.header.stamp) > start_s + 1.5]
    final_m = hardware.last_sent_m
    assert 0.004 < final_m <= 0.005  # the ramp was followed to its end: 10 mm/s for 0.5 s
    assert hardware.sent < 60        # only changes were sent, then nothing
    # Held exactly (to the round-off of insertion = x - x0) with the drive at rest.
    assert abs(settled.position[0] - final_m) < 1e-12
    assert all(abs(m.position[0] - final_m) < 1e-12 and m.velocity[0] == 0.0 for m in held)


def test_a_joint_command_for_another_joint_is_refused_and_counted():
    with plant_session({"time_mode": "fast"}) as session:
        client = session.client
        diagnostics = client.subscribe("diagnostics", DiagnosticArray)
        session.command("joint_commands", JointState(name=["elbow"], position=[0.1]))
        report = diagnostics.wait_for(lambda m: {kv.key: kv.value for kv in m.status[0].values}["refused_commands"] == "1",
                                      timeout_s=10.0)
        assert "refused" in report.status[0].message


def test_a_velocity_sent_once_on_joint_commands_holds_where_insertion_velocity_cmd_times_out():
    """ros2_control sends a velocity only when it changes: on joint_commands it holds, on
    insertion/velocity_cmd it expires after command_timeout."""
    parameters = {"time_mode": "realtime", "publish_rate": 100.0, "command_timeout": 0.2}
    with plant_session(parameters) as session:
        client = session.client
        joints = client.subscribe("joint_states", JointState)
        session.command("joint_commands", JointState(name=["insertion"], velocity=[0.005]))
        sent_s = time_of(joints.wait_for(lambda m: m.velocity[0] > 0.0).header.stamp)
        late = joints.wait_for(lambda m: time_of(m.header.stamp) > sent_s + 0.6, timeout_s=10.0)
        assert abs(late.velocity[0] - 0.005) < 1e-9  # still moving 0.6 s later (timeout 0.2 s)
        session.command("insertion/velocity_cmd", Float64(data=0.005))
        seen = len(joints)
        rest = joints.wait_for(lambda m: time_of(m.header.stamp) > time_of(late.header.stamp) + 0.8, after=seen,
                               timeout_s=10.0)
        assert rest.velocity[0] == 0.0  # the Float64 velocity timed out and the drive came to rest
