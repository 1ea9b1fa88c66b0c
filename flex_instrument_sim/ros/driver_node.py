"""The scenario driver: a separate node that publishes the paper's command profiles on the plant's
command topics, as a controller would (`flex-instrument-sim drive insertion|sine [...]`).

It follows the plant's clock (/clock): once the plant subscribes to its commands, at --rate-hz of
that clock it publishes the profile's position for the time since it started, relative to where
the instrument was (joint_states) when it started, and it ends when the profile has run its course.
"""

from __future__ import annotations

import argparse
import sys
import threading
from typing import Optional, Sequence

import rclpy
from rclpy.duration import Duration
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64

from ..core.process import split_ros_args, stop_on_signals
from ..interface.table import port
from ..physics import InsertionProfile, SineProfile
from ..physics.drive import Profile
from .messages import time_of

NODE_NAME = "flex_instrument_driver"
COMMAND_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE)


class DriverNode(Node):
    """Publishes profile.setpoint(t - t_start) + start position on insertion/position_cmd at
    rate_hz of the plant's clock (position profiles: insertion, sine)."""

    def __init__(self, profile: Profile, rate_hz: float = 100.0, **node_options):
        super().__init__(NODE_NAME, **node_options)
        self.profile = profile
        self.period_s = 1.0 / rate_hz
        self._next_command_s = -float("inf")
        self.start_position_m: Optional[float] = None
        self.start_time_s: Optional[float] = None
        self.finished = threading.Event()
        self.commands_sent = 0
        self._position = self.create_publisher(Float64, port("position_cmd").topic, COMMAND_QOS)
        self._joints = self.create_subscription(JointState, port("joint_states").topic, self._on_joints, COMMAND_QOS)
        self.create_subscription(Clock, port("clock").topic, self._on_clock, COMMAND_QOS)

    def wait_for_delivery(self, timeout_s: float = 2.0) -> bool:
        """Wait until the plant has acknowledged every command sent (reliable QoS): a process that
        ends straight after its last publish can take that message with it."""
        return self._position.wait_for_all_acked(Duration(seconds=timeout_s))

    def _on_joints(self, message: JointState) -> None:
        if self.start_position_m is None and message.position:
            self.start_position_m = float(message.position[0])
            self.destroy_subscription(self._joints)  # only the start was needed

    def _on_clock(self, message: Clock) -> None:
        if self.start_position_m is None or self.finished.is_set():
            return
        if self.start_time_s is None and self._position.get_subscription_count() == 0:
            return  # commands sent before the plant's subscription is matched would be lost
        now = time_of(message.clock)
        if self.start_time_s is None:
            self.start_time_s = now
            self.get_logger().info(f"driving from {self.start_position_m:.4f} m at t = {now:.3f} s, "
                                   f"{self.profile.duration_s:.2f} s of profile at {1.0 / self.period_s:g} Hz")
        elapsed = now - self.start_time_s
        if now < self._next_command_s and elapsed < self.profile.duration_s:
            return
        self._next_command_s = now + self.period_s - 1e-9
        setpoint = self.profile.setpoint(min(elapsed, self.profile.duration_s))
        self._position.publish(Float64(data=self.start_position_m + setpoint.value))
        self.commands_sent += 1
        if elapsed >= self.profile.duration_s:
            self.get_logger().info(f"profile done at t = {now:.3f} s after {self.commands_sent} commands")
            self.finished.set()


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="flex-instrument-sim drive", description=__doc__.split("\n\n")[0])
    parser.add_argument("--rate-hz", type=float, default=100.0, help="commands per second of simulated time")
    # --rate-hz also after the profile's name: the subcommand's copy only overrides when given.
    rate = argparse.ArgumentParser(add_help=False)
    rate.add_argument("--rate-hz", type=float, default=argparse.SUPPRESS, help="commands per second of simulated time")
    profiles = parser.add_subparsers(dest="profile", required=True)
    insertion = profiles.add_parser("insertion", parents=[rate], help="the paper's insertion: accelerate, cruise, stop")
    insertion.add_argument("--distance-m", type=float, default=1.0)
    insertion.add_argument("--speed-m-s", type=float, default=0.010)
    insertion.add_argument("--accel-m-s2", type=float, default=0.010)
    sine = profiles.add_parser("sine", parents=[rate], help="the paper's fine manipulation: a sine about the current position")
    sine.add_argument("--amplitude-m", type=float, default=0.010)
    sine.add_argument("--frequency-hz", type=float, default=1.0)
    sine.add_argument("--cycles", type=float, default=3.0)
    return parser


def profile_from_args(args: argparse.Namespace) -> Profile:
    """The profile the command line asks for (positions relative to the start), validated."""
    if args.profile == "insertion":
        if not (args.distance_m > 0 and args.speed_m_s > 0 and args.accel_m_s2 > 0):
            raise ValueError(f"insertion needs distance, speed and acceleration > 0, got "
                             f"{args.distance_m}, {args.speed_m_s}, {args.accel_m_s2}")
        return InsertionProfile(args.distance_m, args.speed_m_s, args.accel_m_s2)
    if not (args.amplitude_m > 0 and args.frequency_hz > 0 and args.cycles > 0):
        raise ValueError(f"sine needs amplitude, frequency and cycles > 0, got "
                         f"{args.amplitude_m}, {args.frequency_hz}, {args.cycles}")
    return SineProfile(args.amplitude_m, args.frequency_hz, args.cycles)


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Drive the plant through one profile, then exit (ROS arguments after --ros-args)."""
    own, ros_args = split_ros_args(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(own)
    try:
        profile = profile_from_args(args)
    except ValueError as error:
        print(f"flex-instrument-sim drive: {error}", file=sys.stderr)
        return 2
    if not args.rate_hz > 0:
        print(f"flex-instrument-sim drive: --rate-hz must be > 0, got {args.rate_hz}", file=sys.stderr)
        return 2
    rclpy.init(args=["drive", *ros_args], signal_handler_options=SignalHandlerOptions.NO)
    node = DriverNode(profile, args.rate_hz)
    stop = stop_on_signals()
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    while not stop.is_set() and not node.finished.wait(0.1):
        pass
    node.wait_for_delivery()
    executor.shutdown(timeout_sec=1.0)
    spinner.join(timeout=1.0)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0 if node.finished.is_set() else 130


if __name__ == "__main__":
    sys.exit(main())
