"""The `flex_instrument_plant` node: INTERFACE.md's topics, services and parameters over `Plant`.

The node wires parameters, subscriptions, publishers and services; one loop thread does all the
work: it steps the plant at the physics rate (paced to the wall clock, as fast as possible, or
following /clock), takes the commands (and /clock) itself at every step, publishes at the publish
rate, and serves services and parameters between steps with its own executor. One thread, because
a second one (an executor spinning beside the loop) held the interpreter long enough to make most
1 kHz steps late. All physics is in the library.
"""

from __future__ import annotations

import os
import sys
import threading
import time
from dataclasses import dataclass
from typing import Optional, Sequence

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PoseArray, PoseStamped, TwistStamped, WrenchStamped
from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor, SetParametersResult
from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, Float64MultiArray
from std_srvs.srv import SetBool, Trigger
from visualization_msgs.msg import MarkerArray

from ..core.process import stop_on_signals
from ..core.config import DEFAULT_SCENARIO, ConfigError, load_scenario
from ..core.pacing import RealtimePacer
from ..physics import DriveMode
from ..core.plant import CommandRefused, Plant
from .messages import OutputMessages, SerializedOutputs, diagnostic_array, float64_value, time_of, tube_markers

NODE_NAME = "flex_instrument_plant"
TIME_MODES = ("realtime", "fast", "external")
COMMAND_TOPICS = {
    "insertion/position_cmd": DriveMode.POSITION,
    "insertion/velocity_cmd": DriveMode.VELOCITY,
    "insertion/force_cmd": DriveMode.FORCE,
}
#: Parameters that take effect while running; the others are fixed when the node starts.
RUNTIME_PARAMETERS = ("real_time_factor", "publish_rate", "marker_rate", "command_timeout", "max_speed", "max_accel")
#: How often the loop serves services and parameter requests, wall s, and how many per turn.
SERVICE_PERIOD_S = 0.02
SERVICE_CALLBACKS_PER_TURN = 1
#: Interpreter hand-over interval between threads while recording, s (Python's default: 5 ms).
SWITCH_INTERVAL_S = 1e-4
#: How often diagnostics are published, wall seconds.
DIAGNOSTICS_PERIOD_S = 1.0

INPUT_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)
OUTPUT_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE)
LATCHED_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)


def _taken_by_the_loop(message) -> None:
    raise AssertionError("command and clock subscriptions are read by the plant's loop, not by an executor")


def _float_range(low: float, high: float) -> list[FloatingPointRange]:
    return [FloatingPointRange(from_value=low, to_value=high, step=0.0)]


@dataclass
class LoopStatistics:
    """What the loop measured since the last diagnostics (wall seconds)."""

    steps: int = 0
    step_time_s: float = 0.0
    max_step_time_s: float = 0.0
    iterations: int = 0

    def add(self, seconds: float, iterations: int) -> None:
        self.steps += 1
        self.step_time_s += seconds
        self.max_step_time_s = max(self.max_step_time_s, seconds)
        self.iterations += iterations


class PlantNode(Node):
    """The plant as a ROS 2 node. Call start() once the node is spun by an executor, close() to end."""

    def __init__(self, **node_options):
        super().__init__(NODE_NAME, **node_options)
        self._declare_parameters()
        self.time_mode = self.get_parameter("time_mode").value
        if self.time_mode not in TIME_MODES:
            raise ConfigError(f"parameter time_mode = {self.time_mode!r} is not one of {', '.join(TIME_MODES)}")
        self.physics_rate_hz = float(self.get_parameter("physics_rate").value)
        self._spin_wait = bool(self.get_parameter("spin_wait").value)
        self.scenario = load_scenario(self.get_parameter("config").value)
        self.plant = Plant(self.scenario, 1.0 / self.physics_rate_hz, self.get_parameter("command_timeout").value)
        self._declare_limit_parameters()
        self._apply_runtime(self.get_parameter(name) for name in RUNTIME_PARAMETERS)
        self._stop = threading.Event()
        self._paused = False
        self._clock_target_s: Optional[float] = None
        self.refused_commands = 0
        self.accepted_commands = 0
        self._stats = LoopStatistics()
        self._last_diagnostics = time.monotonic()
        self._pacer = RealtimePacer(self.plant.time_step_s, self.real_time_factor)
        self._messages = OutputMessages(self.scenario.instrument.n_nodes)
        self._serialized = SerializedOutputs(self._messages, self.plant.output())
        self.recorder = None
        record_path = self.get_parameter("record_path").value
        if record_path:
            from ..bag.plant_recorder import PlantRecorder

            limits = self.plant.shaper.limits
            self.recorder = PlantRecorder(record_path, self.scenario, self.physics_rate_hz, self.publish_rate_hz,
                                          self.time_mode, self.get_namespace(), self.plant.shaper.timeout_s,
                                          limits.max_speed_m_s, limits.max_accel_m_s2)
        self._last_markers_s = -1e9
        self._make_interfaces()
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self._executor = SingleThreadedExecutor(context=self.context)
        self._executor.add_node(self)
        self._last_service_s = 0.0
        self._thread = threading.Thread(target=self._loop, name="plant-loop", daemon=True)

    # -- parameters --------------------------------------------------------------------------

    def _declare_parameters(self) -> None:
        def declare(name, default, description, ranges=None):
            descriptor = ParameterDescriptor(description=description)
            if ranges is not None:
                descriptor.floating_point_range = ranges
            self.declare_parameter(name, default, descriptor)

        declare("config", DEFAULT_SCENARIO, "scenario YAML (a path, or a packaged name); fixed at start")
        declare("time_mode", "realtime", "realtime | fast | external; fixed at start")
        declare("real_time_factor", 1.0, "pace in realtime mode (simulated s per wall s)", _float_range(0.01, 100.0))
        declare("physics_rate", 1000.0, "Hz, fixed physics step; fixed at start", _float_range(10.0, 20000.0))
        declare("publish_rate", 100.0, "Hz of simulated time, output rate (at most physics_rate)", _float_range(0.1, 20000.0))
        declare("marker_rate", 30.0, "Hz of simulated time, contact/markers rate (at most publish_rate)", _float_range(0.1, 1000.0))
        declare("record_path", "", "MCAP file to record inputs and outputs to (empty: no recording); fixed at start")
        declare("spin_wait", True, "realtime mode: keep the loop's core busy between steps instead of sleeping "
                "(steadier step times, costs one core); fixed at start")
        declare("command_timeout", 0.5, "s, a velocity command older than this brings the drive to rest", _float_range(0.001, 3600.0))

    def _declare_limit_parameters(self) -> None:
        limits = self.scenario.limits
        self.declare_parameter("max_speed", limits.max_speed_m_s, ParameterDescriptor(
            description="m/s, drive speed limit (default from the config)", floating_point_range=_float_range(1e-6, 10.0)))
        self.declare_parameter("max_accel", limits.max_accel_m_s2, ParameterDescriptor(
            description="m/s^2, drive acceleration limit (default from the config)", floating_point_range=_float_range(1e-6, 1000.0)))

    def _on_set_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
        fixed = [p.name for p in parameters if p.name not in RUNTIME_PARAMETERS]
        if fixed:
            return SetParametersResult(successful=False, reason=(
                f"{', '.join(fixed)} cannot change while the plant runs (the model would have to be rebuilt): "
                "restart the node with the new value"))
        values = {p.name: p.value for p in parameters}
        publish = float(values.get("publish_rate", self.publish_rate_hz))
        if publish > self.physics_rate_hz:
            return SetParametersResult(successful=False, reason=(
                f"publish_rate = {publish:g} Hz exceeds physics_rate = {self.physics_rate_hz:g} Hz"))
        self._apply_runtime(parameters)
        self._pacer.set_real_time_factor(self.real_time_factor)
        return SetParametersResult(successful=True)

    def _apply_runtime(self, parameters) -> None:
        for parameter in parameters:
            name, value = parameter.name, parameter.value
            if name == "real_time_factor":
                self.real_time_factor = float(value)
            elif name == "publish_rate":
                self.publish_rate_hz = min(float(value), self.physics_rate_hz)
                self._publish_every = max(1, round(self.physics_rate_hz / self.publish_rate_hz))
            elif name == "marker_rate":
                self.marker_period_s = 1.0 / float(value)
            elif name == "command_timeout":
                self.plant.shaper.timeout_s = float(value)
            elif name == "max_speed":
                self.plant.set_speed_limits(float(value), self.plant.shaper.limits.max_accel_m_s2)
            elif name == "max_accel":
                self.plant.set_speed_limits(self.plant.shaper.limits.max_speed_m_s, float(value))

    # -- interfaces --------------------------------------------------------------------------

    def _make_interfaces(self) -> None:
        # The loop takes commands (and /clock) itself at every step: they act at a step boundary,
        # in order, and waking the executor a thousand times a second costs more than a step.
        self._command_subscriptions = [(self._loop_subscription(Float64, topic, INPUT_QOS), topic, mode)
                                       for topic, mode in COMMAND_TOPICS.items()]
        self._pub_pose = self._publisher(PoseStamped, "tip/pose", OUTPUT_QOS)
        self._pub_twist = self._publisher(TwistStamped, "tip/twist", OUTPUT_QOS)
        self._pub_tip_wrench = self._publisher(WrenchStamped, "tip/wrench", OUTPUT_QOS)
        self._pub_proximal_wrench = self._publisher(WrenchStamped, "proximal/wrench", OUTPUT_QOS)
        self._pub_tube_wrench = self._publisher(WrenchStamped, "tube/wrench", OUTPUT_QOS)
        self._pub_contact = self._publisher(Float64MultiArray, "contact/forces", OUTPUT_QOS)
        self._pub_contact_markers = self._publisher(MarkerArray, "contact/markers", OUTPUT_QOS)
        self._pub_nodes = self._publisher(PoseArray, "instrument/nodes", OUTPUT_QOS)
        self._pub_joints = self._publisher(JointState, "joint_states", OUTPUT_QOS)
        self._pub_tube_markers = self._publisher(MarkerArray, "tube/markers", LATCHED_QOS)
        self._pub_diagnostics = self._publisher(DiagnosticArray, "diagnostics", OUTPUT_QOS)
        self._pub_clock = None
        self._clock_subscription = None
        if self.time_mode == "external":
            self._clock_subscription = self._loop_subscription(Clock, "/clock", OUTPUT_QOS)
        else:
            self._pub_clock = self._publisher(Clock, "/clock", OUTPUT_QOS)
        #: (publisher, OutputMessages attribute) of the outputs published at publish_rate.
        self._outputs = [
            (self._pub_pose, "tip_pose"), (self._pub_twist, "tip_twist"), (self._pub_tip_wrench, "tip_wrench"),
            (self._pub_proximal_wrench, "proximal_wrench"), (self._pub_tube_wrench, "tube_wrench"),
            (self._pub_contact, "contact_forces"), (self._pub_nodes, "nodes"), (self._pub_joints, "joint_states"),
        ] + ([(self._pub_clock, "clock")] if self._pub_clock is not None else [])
        self.create_service(Trigger, "reset", self._on_reset)
        self.create_service(SetBool, "pause", self._on_pause)
        markers = tube_markers(self.scenario.tube)
        self._pub_tube_markers.publish(markers)
        if self.recorder is not None:
            self.recorder.message("tube/markers", markers, 0.0)

    def _publisher(self, message_type: type, topic: str, qos: QoSProfile):
        """A publisher without QoS event handlers: each handler is one more entity for the loop's
        executor to check every turn (a subscriber with incompatible QoS still warns on its side)."""
        return self.create_publisher(message_type, topic, qos,
                                     event_callbacks=PublisherEventCallbacks(use_default_callbacks=False))

    def _loop_subscription(self, message_type: type, topic: str, qos: QoSProfile):
        """A subscription that the loop reads with _take, kept out of the executor's wait set."""
        subscription = self.create_subscription(message_type, topic, _taken_by_the_loop, qos,
                                                event_callbacks=SubscriptionEventCallbacks(use_default_callbacks=False))
        self._subscriptions.remove(subscription)
        return subscription

    @staticmethod
    def _take(subscription, raw: bool = False) -> list:
        """Every message waiting on a loop subscription, oldest first (raw: serialized bytes)."""
        messages = []
        while True:
            with subscription.handle:
                taken = subscription.handle.take_message(subscription.msg_type, raw)
            if taken is None:
                return messages
            messages.append(taken[0])

    def _take_commands(self) -> None:
        """Apply every command that has arrived, in order."""
        for subscription, topic, mode in self._command_subscriptions:
            for data in self._take(subscription, raw=True):
                if self.recorder is not None:
                    self.recorder.serialized(topic, data, self.plant.time_s)
                try:
                    self.plant.command(mode, float64_value(data))
                except CommandRefused as refusal:
                    self.refused_commands += 1
                    self.get_logger().warning(f"refused on {topic}: {refusal}; keeping the last good command",
                                              throttle_duration_sec=1.0)
                    continue
                self.accepted_commands += 1

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        self.plant.reset()
        self._pacer.restart()
        self._publish(markers=True)
        response.success, response.message = True, f"reset to the configured initial state at t = {self.plant.time_s:.6f} s"
        return response

    def _on_pause(self, request: SetBool.Request, response: SetBool.Response) -> SetBool.Response:
        self._paused = bool(request.data)
        self._pacer.restart()
        response.success = True
        response.message = "paused" if self._paused else "running"
        return response

    # -- the loop ----------------------------------------------------------------------------

    def start(self) -> None:
        """Publish the initial state and start the loop (which also serves this node's services
        and parameters: do not add the node to another executor)."""
        self._publish(markers=True)
        self._pacer.restart()
        self._thread.start()

    def close(self) -> None:
        """Stop the loop (returns when it has ended) and release the loop's own subscriptions."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join()  # a turn of the loop is at most a few steps
        self._executor.shutdown(timeout_sec=1.0)
        for subscription in [s for s, _, _ in self._command_subscriptions] + [self._clock_subscription]:
            if subscription is not None:
                subscription.destroy()
        self._command_subscriptions, self._clock_subscription = [], None
        if self.recorder is not None:
            self.recorder.close()  # the summary and indexes: a complete file
            self.get_logger().info(f"recorded {self.recorder.writer.messages_written} messages to {self.recorder.writer.path}")
            self.recorder = None

    def _loop(self) -> None:
        stop = self._stop.is_set
        while not stop():
            if self._paused or self.plant.fault is not None:
                self._take_commands()
                self._stop.wait(0.002)
            elif self.time_mode == "external":
                self._follow_clock()
            elif self.time_mode == "fast":
                self._step_once()
            else:
                self._pacer.wait_until_due(stop, self._spin_wait)
                if not stop():
                    self._step_once()
                    self._pacer.step_done()
            now = time.monotonic()
            if now - self._last_service_s >= SERVICE_PERIOD_S:
                self._serve_ros()
                self._last_service_s = now
            if now - self._last_diagnostics >= DIAGNOSTICS_PERIOD_S:
                self._publish_diagnostics()

    def _serve_ros(self) -> None:
        """Services and parameter requests that have arrived (a few per turn, never waiting)."""
        for _ in range(SERVICE_CALLBACKS_PER_TURN):
            self._executor.spin_once(timeout_sec=0.0)

    def _follow_clock(self) -> None:
        """Step up to the latest /clock time; wait briefly when there is nothing to do."""
        self._take_commands()
        for message in self._take(self._clock_subscription):
            self._clock_target_s = time_of(message.clock)
        target = self._clock_target_s
        half_step = 0.5 * self.plant.time_step_s
        if target is None or self.plant.time_s + half_step > target:
            time.sleep(0.0002)
            return
        while not self._stop.is_set() and not self._paused and self.plant.fault is None \
                and self.plant.time_s + half_step <= target:
            self._step_once()

    def _step_once(self) -> None:
        # Commands are taken before every step; in fast mode before every published step (the
        # rate at which a controller sees the plant), which spares the loop a third of its work.
        if self.time_mode != "fast" or self.plant.steps % self._publish_every == 0:
            self._take_commands()
        started = time.perf_counter()
        if not self.plant.step():
            self.get_logger().error(f"physics step failed, holding the last good state until reset: {self.plant.fault}")
            self._publish_diagnostics()
            return
        self._stats.add(time.perf_counter() - started, self.plant.model.newton_iterations)
        if self.plant.steps % self._publish_every == 0:
            self._publish()

    def _publish(self, markers: bool = False) -> None:
        """Publish the outputs that someone listens to (the rest cost time and reach nobody);
        contact/markers at most at marker_rate, or now if `markers`."""
        time_s = self.plant.time_s
        markers = markers or time_s - self._last_markers_s >= self.marker_period_s - 1e-9
        recorder = self.recorder
        listened = [(publisher, name, publisher.get_subscription_count() > 0) for publisher, name in self._outputs]
        markers_listened = markers and self._pub_contact_markers.get_subscription_count() > 0
        if recorder is None and not markers_listened and not any(heard for _, _, heard in listened):
            return
        out = self.plant.output()
        messages = self._messages
        for publisher, name, heard in listened:
            if heard or recorder is not None:
                data = self._serialized.serialized(name, out)
                if heard:
                    publisher.publish(data)  # serialized bytes: rclpy publishes them as they are
                if recorder is not None:
                    recorder.output(name, data, time_s)
        if markers and (markers_listened or recorder is not None):
            messages.fill_markers(out)
            if markers_listened:
                self._pub_contact_markers.publish(messages.contact_markers)
            if recorder is not None:
                recorder.message("contact/markers", messages.contact_markers, time_s)
            self._last_markers_s = time_s

    def diagnostics_values(self) -> dict[str, object]:
        """The numbers diagnostics reports (also for tests and the bench)."""
        stats, pacer = self._stats, self._pacer
        wall = max(time.monotonic() - self._last_diagnostics, 1e-9)
        return {
            "time_mode": self.time_mode,
            "simulated_time_s": f"{self.plant.time_s:.6f}",
            "real_time_factor": f"{stats.steps * self.plant.time_step_s / wall:.3f}",
            "step_time_mean_us": f"{stats.step_time_s / max(stats.steps, 1) * 1e6:.1f}",
            "step_time_max_us": f"{stats.max_step_time_s * 1e6:.1f}",
            "steps": self.plant.steps,
            "deadline_misses": pacer.deadline_misses,
            "simulated_behind_wall_ms": f"{pacer.simulated_behind_s() * 1e3:.3f}" if self.time_mode == "realtime" else "",
            "resyncs": pacer.resyncs,
            "solver_iterations_mean": f"{stats.iterations / max(stats.steps, 1):.2f}",
            "accepted_commands": self.accepted_commands,
            "refused_commands": self.refused_commands,
            "paused": self._paused,
            "fault": self.plant.fault or "",
        }

    def _publish_diagnostics(self) -> None:
        values = self.diagnostics_values()
        if self.plant.fault is not None:
            level, message = DiagnosticStatus.ERROR, f"physics failed, reset to recover: {self.plant.fault}"
        elif self.refused_commands:
            level, message = DiagnosticStatus.WARN, f"{self.refused_commands} commands refused"
        else:
            level, message = DiagnosticStatus.OK, "paused" if self._paused else "running"
        diagnostics = diagnostic_array(self.plant.time_s, level, message, values)
        self._pub_diagnostics.publish(diagnostics)
        if self.recorder is not None:
            self.recorder.message("diagnostics", diagnostics, self.plant.time_s)
        self._stats = LoopStatistics()
        self._last_diagnostics = time.monotonic()


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Run the plant until SIGINT or SIGTERM (ROS arguments after --ros-args), then end the process.

    The process ends with os._exit once everything is closed and flushed: the interpreter's own
    teardown of the compiled kernels and the ROS libraries takes another 0.3 to 1 s, and the plant
    must be gone within a second of the signal. Embed PlantNode, not main, in other programs.
    """
    rclpy.init(args=list(argv) if argv is not None else sys.argv, signal_handler_options=SignalHandlerOptions.NO)
    stop = stop_on_signals()
    try:
        node = PlantNode()
    except (ConfigError, ValueError) as error:
        print(f"flex_instrument_plant: {error}", file=sys.stderr)
        rclpy.try_shutdown()
        return 2
    if node.recorder is not None:
        # The writer thread must hand the interpreter back within a fraction of a step.
        sys.setswitchinterval(SWITCH_INTERVAL_S)
    node.get_logger().info(f"running {node.scenario.name} in {node.time_mode} mode at {node.physics_rate_hz:g} Hz")
    node.start()
    while not stop.wait(0.1):
        pass
    node.close()
    node.destroy_node()
    rclpy.try_shutdown()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(0)


if __name__ == "__main__":
    sys.exit(main())
