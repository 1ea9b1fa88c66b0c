"""The realtime bench's controller: a plain rclpy node in a process of its own, as a user's 1 kHz
haptic controller is. It deserializes every `joint_states` and `proximal/wrench` it receives and,
from a 1 ms timer, sends a velocity command that tracks the paper's insertion (1 m at 10 mm/s):

    v = v_ref(t) + TRACKING_GAIN_1_S (x_ref(t) - x_measured),   limited to MAX_SPEED_M_S,

with the drive force of the last wrench kept as the force a haptic device would render.

    python -m flex_instrument_sim.apps.haptic_controller   (in the bench's ROS domain; ends on SIGINT or SIGTERM)

It prints `seconds=S commands=N joint_states=N wrenches=N` when it ends (S from its first command).
"""

from __future__ import annotations

import sys
from typing import Optional

import rclpy
from geometry_msgs.msg import WrenchStamped
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64

from ..core.process import stop_on_signals
from ..interface.table import port
from ..physics import InsertionProfile
from ..ros.messages import qos_profile

#: The command period, s (a 1 kHz haptic loop).
PERIOD_S = 1e-3
#: How hard the commanded velocity pulls toward the reference position, 1/s.
TRACKING_GAIN_1_S = 20.0
#: The commanded speed's bound, m/s (the packaged drive's max_speed is larger).
MAX_SPEED_M_S = 0.05


class HapticController(Node):
    """Tracks the insertion profile by velocity commands, from the measured insertion."""

    def __init__(self) -> None:
        super().__init__("flex_plant_bench_haptic_controller")
        self.profile = InsertionProfile(1.0)
        self.insertion_m: Optional[float] = None
        self.rendered_force_n = 0.0
        self.joint_states = self.wrenches = self.commands = 0
        joints, wrench, command = port("joint_states"), port("proximal_wrench"), port("velocity_cmd")
        self.create_subscription(JointState, joints.topic, self._on_joints, qos_profile(joints.qos))
        self.create_subscription(WrenchStamped, wrench.topic, self._on_wrench, qos_profile(wrench.qos))
        self._command = self.create_publisher(Float64, command.topic, 10)
        self._started_ns: Optional[int] = None
        self.create_timer(PERIOD_S, self._on_tick)

    def commanding_s(self) -> float:
        """How long it has been sending commands, s."""
        return 0.0 if self._started_ns is None else (self.get_clock().now().nanoseconds - self._started_ns) * 1e-9

    def _on_joints(self, message: JointState) -> None:
        self.joint_states += 1
        self.insertion_m = message.position[0]

    def _on_wrench(self, message: WrenchStamped) -> None:
        self.wrenches += 1
        self.rendered_force_n = message.wrench.force.x

    def _on_tick(self) -> None:
        if self.insertion_m is None:  # nothing measured yet: nothing to track
            return
        now_ns = self.get_clock().now().nanoseconds
        if self._started_ns is None:
            self._started_ns = now_ns
        t = (now_ns - self._started_ns) * 1e-9
        reference_m = self.profile.position_m(t)
        reference_m_s = (self.profile.position_m(t + PERIOD_S) - reference_m) / PERIOD_S
        speed = reference_m_s + TRACKING_GAIN_1_S * (reference_m - self.insertion_m)
        self._command.publish(Float64(data=max(-MAX_SPEED_M_S, min(MAX_SPEED_M_S, speed))))
        self.commands += 1


def main() -> int:
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    stop = stop_on_signals()
    controller = HapticController()
    executor = SingleThreadedExecutor()
    executor.add_node(controller)
    while not stop.is_set():
        executor.spin_once(timeout_sec=0.05)
    print(f"seconds={controller.commanding_s():.3f} commands={controller.commands} "
          f"joint_states={controller.joint_states} wrenches={controller.wrenches}", flush=True)
    executor.shutdown(timeout_sec=1.0)
    controller.destroy_node()
    rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
