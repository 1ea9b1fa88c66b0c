"""The README's example: a user's controller tested against the plant with plain pytest.

The controller is a proportional velocity loop on the insertion joint (a stand-in for the user's
own package): it listens to joint_states and sends insertion/velocity_cmd.
"""

import pytest
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64


class InsertionController:
    """v = gain (target - x), limited to max_speed; one command per joint_states message."""

    def __init__(self, node, target_m: float, gain_1_s: float = 5.0, max_speed_m_s: float = 0.05):
        self.target_m, self.gain_1_s, self.max_speed_m_s = target_m, gain_1_s, max_speed_m_s
        self._command = node.create_publisher(Float64, "insertion/velocity_cmd", 10)
        node.create_subscription(JointState, "joint_states", self._on_joints, 10)

    def _on_joints(self, message: JointState) -> None:
        speed = self.gain_1_s * (self.target_m - message.position[0])
        self._command.publish(Float64(data=max(-self.max_speed_m_s, min(self.max_speed_m_s, speed))))


# lockstep: the plant simulates each publish period once the controller has answered the last one,
# so the loop runs as fast as both sides can and every run is the same (in fast mode the plant
# would outrun the controller).
@pytest.mark.flex_plant(parameters={"time_mode": "lockstep", "config": "insertion_arc_mu05.yaml"})
def test_controller_reaches_10_mm_without_overshoot(flex_plant):
    client = flex_plant.client                      # the test's node, spun in the background
    joints = client.subscribe("joint_states", JointState)
    InsertionController(client.node, target_m=0.010)
    joints.wait_for(lambda m: abs(m.position[0] - 0.010) < 1e-4, timeout_s=30.0)
    assert max(m.position[0] for m in joints.messages) < 0.0105
