"""The spatial model as a ROS 2 plant: a closed loop on the rotation joint in lockstep, its
joint_states, 3-D tip pose and markers, the recording re-simulated bit for bit, and its report."""

import math

import numpy as np
import pytest
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
from visualization_msgs.msg import MarkerArray
from geometry_msgs.msg import PoseStamped

from flex_instrument_sim.analysis.report import report
from flex_instrument_sim.bag.reader import open_recording
from flex_instrument_sim.bag.resim import resimulate
from flex_instrument_sim.ros.messages import time_of
from flex_instrument_sim.ros.graph import LATCHED
from flex_instrument_sim.testing import plant_session

#: The packaged rotation example, 5 elements, settled fully inserted in the arc bent toward +Z.
CONFIG = """extends: spatial_arc_rotation_mu05
instrument: {elements: 5}
initial: {shape: centre_line, insertion_m: 1.0}
drive: {profile: [{hold: {duration_s: 0.1}}]}
"""
TARGET_RAD = 0.3
#: the drive's limit, set by parameter: above the loop's own 1 rad/s (a faster command would be refused)
MAX_ROTATION_SPEED_RAD_S = 1.2


class RollLoop:
    """rotation velocity = gain (target - rotation), limited: one command per joint_states message."""

    def __init__(self, node, gain_1_s: float = 5.0, max_speed_rad_s: float = 1.0):
        self.gain_1_s, self.max_speed_rad_s = gain_1_s, max_speed_rad_s
        self.command = node.create_publisher(Float64, "rotation/velocity_cmd", 10)
        node.create_subscription(JointState, "joint_states", self._on_joints, 10)

    def _on_joints(self, message: JointState) -> None:
        speed = self.gain_1_s * (TARGET_RAD - message.position[message.name.index("rotation")])
        self.command.publish(Float64(data=max(-self.max_speed_rad_s, min(self.max_speed_rad_s, speed))))


def test_a_rotation_loop_in_lockstep_is_recorded_resimulated_bit_for_bit_and_reported(tmp_path):
    config, recorded, again = tmp_path / "spatial.yaml", tmp_path / "roll.mcap", tmp_path / "again.mcap"
    config.write_text(CONFIG)
    parameters = {"time_mode": "lockstep", "publish_rate": 100.0, "lockstep_timeout": 30.0, "config": str(config),
                  "record_path": str(recorded), "max_rotation_speed": MAX_ROTATION_SPEED_RAD_S}
    with plant_session(parameters) as session:
        client = session.client
        joints = client.subscribe("joint_states", JointState)
        poses = client.subscribe("tip/pose", PoseStamped)
        tube = client.subscribe("tube/markers", MarkerArray, LATCHED)
        RollLoop(client.node)
        session.wait_for_listeners("joint_states", 2)
        session.command("rotation/velocity_cmd", Float64(data=0.0))  # answers the initial outputs
        last = joints.wait_for(lambda m: time_of(m.header.stamp) >= 1.0, timeout_s=120.0)
        tip = poses.wait_for(lambda m: time_of(m.header.stamp) >= 1.0, timeout_s=10.0)
        walls = tube.wait_for(timeout_s=10.0)
        assert session.node.loop.lockstep_timeouts == 0
        assert session.node.plant.rotation_shaper.limits.max_speed_m_s == MAX_ROTATION_SPEED_RAD_S
    assert list(last.name) == ["insertion", "rotation"]
    # the loop's first-order approach to 0.3 rad (time constant 0.2 s, 1 rad/s at most): within 2 % after 1 s
    assert abs(last.position[1] - TARGET_RAD) < 0.02 * TARGET_RAD and abs(last.position[0] - 1.0) < 1e-12
    # the tip points up the exit line (+Z): its e_x turned by the pose's quaternion, within 0.02 rad
    q = tip.pose.orientation
    e_x = [1 - 2 * (q.y**2 + q.z**2), 2 * (q.x * q.y + q.w * q.z), 2 * (q.x * q.z - q.w * q.y)]
    assert math.acos(min(1.0, e_x[2])) < 0.02 and abs(tip.pose.position.z - 0.6) < 0.1
    assert max(abs(p.z) for marker in walls.markers for p in marker.points) > 0.5  # the tube in 3-D
    source = open_recording(recorded)
    assert source.counts["/rotation/velocity_cmd"] >= 90
    assert float(source.plant["max_rotation_speed_rad_s"]) == MAX_ROTATION_SPEED_RAD_S  # kept for resim
    resimulate(source, again)
    resimulated = open_recording(again)
    for topic in ("/joint_states", "/tip/pose", "/contact/forces", "/proximal/wrench"):
        times, payloads = source.payloads(topic)
        resim_times, resim_payloads = resimulated.payloads(topic)
        assert list(resim_times) == list(times) and resim_payloads == payloads, topic
    done = report(source, tmp_path / "report")
    assert "rotation.png" in done.summary["figures"] and (tmp_path / "report" / "rotation.png").stat().st_size > 0
    # the tip rolls with the drive (mu = 0.5 but little wall force: within 0.5 deg at the end)
    low, high = done.summary["rotation_range_deg"]
    assert low == 0.0 and np.degrees(TARGET_RAD) * 0.98 < high < np.degrees(TARGET_RAD) * 1.02
    assert abs(done.summary["tip_roll_range_deg"][1] - high) < 0.5


#: fine_arc_settled in the spatial model, 5 elements, its 90 deg arc a steerable bending section at
#: -90 deg (the same arc), steered at up to 90 deg/s: the wire lies through it from the start.
STEERED_CONFIG = f"""extends: fine_arc_settled
instrument: {{model: spatial, elements: 5}}
tube:
  segments:
    - line: {{length_m: 0.1}}
    - bending: {{length_m: {0.25 * math.pi!r}, angle_deg: -90, max_rate_deg_s: 90}}
    - line: {{length_m: 0.3}}
"""
TURNED_PLANE_RAD = -0.3


def test_a_spatial_plant_s_tube_markers_follow_its_turned_bending_plane(tmp_path):
    """tube/bend_plane_cmd turns the section's plane by -0.3 rad: tube/markers, republished as it
    turns, show the wall as nine lines (the centre line, +-n and +-b at a and at b) throughout, and
    its last message is the tube rebuilt at that plane within 1e-7 m; the recording's tube at the
    end is that tube, and insertion.gif's last frame draws its centre line there (1e-9 m)."""
    from flex_instrument_sim.analysis.animation import animate_recording
    from flex_instrument_sim.analysis.figures import view_axes
    from flex_instrument_sim.analysis.streams import load
    from flex_instrument_sim.core.outline import tube_lines
    from flex_instrument_sim.core.config import load_scenario
    config, recorded = tmp_path / "steered.yaml", tmp_path / "turned.mcap"
    config.write_text(STEERED_CONFIG)
    parameters = {"time_mode": "lockstep", "publish_rate": 100.0, "lockstep_timeout": 30.0, "config": str(config),
                  "record_path": str(recorded)}
    with plant_session(parameters) as session:
        client = session.client
        joints = client.subscribe("joint_states", JointState)
        tube = client.subscribe("tube/markers", MarkerArray, LATCHED)
        RollLoop(client.node, max_speed_rad_s=0.0)  # answers each output, holding the rotation
        session.wait_for_listeners("joint_states", 2)
        session.command("tube/bend_plane_cmd", Float64(data=TURNED_PLANE_RAD))
        session.command("rotation/velocity_cmd", Float64(data=0.0))  # answers the initial outputs
        joints.wait_for(lambda m: m.position[m.name.index("bend_plane")] == TURNED_PLANE_RAD, timeout_s=120.0)
        # the plane there after 0.3 rad / (90 deg/s), 0.191 s; republished at most at 30 Hz
        last = tube.wait_for(lambda m: time_of(m.markers[0].header.stamp) >= 0.191, timeout_s=30.0)
    assert len(tube.messages) >= 3 and all(len(m.markers) == 9 for m in tube.messages)
    scenario = load_scenario(config)
    expected = tube_lines(scenario.tube.bent(scenario.bending, scenario.bending.angle_rad, TURNED_PLANE_RAD),
                          spatial=True)
    for marker, (name, points) in zip(last.markers, expected):
        got = np.array([(p.x, p.y, p.z) for p in marker.points])
        assert marker.ns == name and got.shape == points.shape and np.max(np.abs(got - points)) < 1e-7, name
    streams = load(open_recording(recorded)).plant
    end_s = streams.nodes.time_s[-1]
    assert streams.tube_at(end_s).segments == scenario.bending.segments_at(
        scenario.tube.segments, scenario.bending.angle_rad, TURNED_PLANE_RAD)
    drawn = animate_recording(streams, tmp_path / "insertion.gif", count=2)
    first, second = view_axes(scenario.tube)
    centre_end = expected[0][1][-1]
    assert drawn.tube_lines[0].get_xydata()[-1] == pytest.approx(centre_end[[first, second]], abs=1e-9)
