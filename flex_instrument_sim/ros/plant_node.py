"""The `flex_instrument_plant` node: INTERFACE.md's topics, services and parameters over `Plant`.

The node declares its interfaces from the interface table; `PlantLoop` runs it. Parameters are
validated when set (`_validate_parameters`) and applied after they are set (`_parameters_set`: some
at once, those that resim makes again by the loop, which records every change).
All physics is in the library.
"""

from __future__ import annotations

import os
import sys
import time
from dataclasses import dataclass, replace
from typing import Any, Optional, Sequence

import rclpy
from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor, SetParametersResult
from rclpy.callback_groups import CallbackGroup
from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.signals import SignalHandlerOptions
from std_srvs.srv import SetBool, Trigger
from visualization_msgs.msg import MarkerArray

from ..bag.plant_recorder import PlantRecorder
from ..core.config import DEFAULT_SCENARIO, ConfigError, load_scenario
from ..bag.schema import SchemaError
from ..core.plant import Plant
from ..core.pacing import DEFAULT_REALTIME_PRIORITY
from ..core.process import parent_gone, stop_on_signals
from ..interface.table import (LIMIT_PARAMETERS, LINK_PARAMETERS, NODE_NAME, RESIMULATED_PARAMETERS, Direction, Port,
                               ports_for)
from .messages import message_class, qos_profile, tube_markers
from .plant_loop import PlantLoop

TIME_MODES = ("realtime", "fast", "external", "lockstep")
JOINT_STATES_QOS = ("reliable", "sensor_data")


class TakenByTheLoop(CallbackGroup):
    """The group of the subscriptions that the loop reads itself: an executor never waits on them
    (each entity in its wait set costs every turn) and never runs them."""

    def can_execute(self, entity) -> bool:
        return False

    def beginning_execution(self, entity) -> bool:
        return False

    def ending_execution(self, entity) -> None:
        pass


@dataclass(frozen=True)
class StartSettings:
    """The parameters fixed when the node starts."""

    config: str
    time_mode: str
    physics_rate_hz: float
    record_path: str
    record_buffer_bytes: int
    spin_wait: bool
    joint_states_sensor_data: bool
    realtime_priority: int
    publish_ground_truth: bool
    crtk_interface: bool


@dataclass(frozen=True)
class ParameterSpec:
    name: str
    default: Any
    description: str
    low: Optional[float] = None
    high: Optional[float] = None
    at_runtime: bool = False

    def descriptor(self) -> ParameterDescriptor:
        descriptor = ParameterDescriptor(description=self.description)
        if self.low is not None:
            descriptor.floating_point_range = [FloatingPointRange(from_value=self.low, to_value=self.high, step=0.0)]
        return descriptor


#: The default ring between the loop and the recording's writer, MB: about 2 s of 1 kHz outputs,
#: and what a writer still draining it at the stop writes within about a second on a busy machine
#: (16 MB took 15 s beside three CPU-bound processes).
RECORD_BUFFER_MB = 4.0

#: The node's parameters (the drive limits' defaults come from the config: see _declare_parameters).
PARAMETERS = (
    ParameterSpec("config", DEFAULT_SCENARIO, "scenario YAML (a path, or a packaged name); fixed at start"),
    ParameterSpec("time_mode", "realtime", "realtime | fast | external | lockstep; fixed at start"),
    ParameterSpec("real_time_factor", 1.0, "pace in realtime mode (simulated s per wall s)", 0.01, 100.0, True),
    ParameterSpec("physics_rate", 1000.0, "Hz, fixed physics step; fixed at start", 10.0, 20000.0),
    ParameterSpec("publish_rate", 100.0, "Hz of simulated time, output rate (at most physics_rate)", 0.1, 20000.0, True),
    ParameterSpec("marker_rate", 30.0, "Hz of simulated time, contact/markers rate (at most publish_rate)", 0.1, 1000.0,
                  True),
    ParameterSpec("record_path", "", "MCAP file to record inputs and outputs to (empty: no recording); fixed at start"),
    ParameterSpec("record_buffer_mb", RECORD_BUFFER_MB, "MB (2^20 bytes), the buffer between the loop and the recording's writer "
                  "process; in realtime mode a message that finds it full is dropped and counted (diagnostics "
                  "recording_drops); fixed at start", 0.001, 4096.0),
    ParameterSpec("joint_states_qos", "reliable", "reliable | sensor_data: joint_states reliable (keep last 10) or "
                  "best effort (keep last 5, as rclpy's qos_profile_sensor_data); fixed at start"),
    ParameterSpec("spin_wait", True, "realtime mode: keep the loop's core busy between steps instead of sleeping "
                  "(steadier step times, costs one core); fixed at start"),
    ParameterSpec("realtime_priority", DEFAULT_REALTIME_PRIORITY, "realtime mode: SCHED_FIFO priority of the loop's "
                  "thread, 1 to 99 (it then sleeps until shortly before each step instead of spinning throughout); 0: "
                  "the normal policy. Needs CAP_SYS_NICE or an rtprio limit, else one warning and the normal policy; "
                  "fixed at start"),
    ParameterSpec("crtk_interface", True, "also the CRTK topics (measured_js, servo_jp, move_jp, operating_state ...) "
                  "beside the plant's own; fixed at start"),
    ParameterSpec("command_timeout", 0.5, "s, a velocity command older than this brings the drive to rest", 0.001,
                  3600.0, True),
    ParameterSpec("lockstep_timeout", 1.0, "wall s, lockstep mode: how long a publish period waits for a command "
                  "before going on with the last one", 0.001, 3600.0, True),
    ParameterSpec("lockstep_outputs_per_command", 1, "lockstep mode: publish periods simulated after each command "
                  "(a controller slower than the outputs answers every n-th); fixed at start"),
    ParameterSpec("max_speed", None, "m/s, drive speed limit (default from the config)", 1e-6, 10.0, True),
    ParameterSpec("max_accel", None, "m/s^2, drive acceleration limit (default from the config)", 1e-6, 1000.0, True),
    ParameterSpec("max_rotation_speed", None, "rad/s, spatial model only: rotation speed limit (default from the "
                  "config's drive.max_rotation_speed_deg_s)", 1e-6, 2000.0, True),
    ParameterSpec("max_rotation_accel", None, "rad/s^2, spatial model only: rotation acceleration limit (default "
                  "from the config's drive.max_rotation_accel_deg_s2)", 1e-6, 2e5, True),
    ParameterSpec("publish_ground_truth", False, "also publish the exact values of the measured outputs on "
                  "ground_truth/joint_states, ground_truth/tip/pose, ground_truth/proximal/wrench, "
                  "ground_truth/tip/wrench (never delayed, lost or noisy); fixed at start"),
    ParameterSpec("link_command_delay", None, "s, delay of each command (default: the config's "
                  "link.commands.delay_s; declared when the config has sensors: or link:)", 0.0, 100.0, True),
    ParameterSpec("link_command_jitter", None, "s, std of each command's normal jitter (link.commands.jitter_s)",
                  0.0, 100.0, True),
    ParameterSpec("link_command_loss", None, "probability of losing each command (link.commands.loss)", 0.0, 1.0, True),
    ParameterSpec("link_output_delay", None, "s, delay of each periodic output (link.outputs.delay_s)", 0.0, 100.0,
                  True),
    ParameterSpec("link_output_jitter", None, "s, std of each output's normal jitter (link.outputs.jitter_s)",
                  0.0, 100.0, True),
    ParameterSpec("link_output_loss", None, "probability of losing each output (link.outputs.loss)", 0.0, 1.0, True),
)
RUNTIME_PARAMETERS = tuple(spec.name for spec in PARAMETERS if spec.at_runtime)
#: Those that the planar model, driven in insertion alone, does not declare.
ROTATION_LIMIT_PARAMETERS = ("max_rotation_speed", "max_rotation_accel")


class PlantNode(Node):
    """The plant as a ROS 2 node. start() once it is built, close() to end; `loop` runs it."""

    def __init__(self, **node_options):
        super().__init__(NODE_NAME, **node_options)
        self.settings = self._declare_parameters()
        self.scenario = load_scenario(self.settings.config)
        self.get_logger().info(f"loading the physics of {self.scenario.name} (the first start after an install compiles "
                               "it: about 30 s, 70 s for the spatial model; cached afterwards)")
        loading_s = time.monotonic()
        plant = Plant(self.scenario, 1.0 / self.settings.physics_rate_hz, self.get_parameter("command_timeout").value)
        self.get_logger().info(f"physics loaded in {time.monotonic() - loading_s:.1f} s")
        self._declare_limit_parameters()
        self._declare_link_parameters()
        self.ports = self._installed(tuple(
            p for p in ports_for(self.settings.time_mode, self.settings.joint_states_sensor_data, self.scenario.spatial,
                                 self.settings.crtk_interface, plant.bend_joints)
            if p.direction is not Direction.GROUND_TRUTH or self.settings.publish_ground_truth))
        recorder = None
        if self.settings.record_path:
            recorder = PlantRecorder(self.settings.record_path, self.scenario, self.settings.physics_rate_hz,
                                     self.get_parameter("publish_rate").value, self.settings.time_mode,
                                     self.get_namespace(), self.get_parameter("command_timeout").value,
                                     replace(self.scenario.limits, **self._limit_parameters()),
                                     self.ports, self.settings.record_buffer_bytes)
            self.get_logger().info(f"recording to {self.settings.record_path} (writer process {recorder.writer.pid})")
        self.loop = PlantLoop(self, plant, recorder)
        self.loop.lockstep_outputs_per_command = self._outputs_per_command()
        self._make_interfaces()
        self._apply_parameters([self.get_parameter(name) for name in RUNTIME_PARAMETERS if self.has_parameter(name)])
        self.add_on_set_parameters_callback(self._validate_parameters)
        self.add_post_set_parameters_callback(self._parameters_set)

    @property
    def plant(self) -> Plant:
        return self.loop.plant

    def start(self) -> None:
        self.loop.start()

    def close(self) -> None:
        self.loop.close()

    # -- parameters ------------------------------------------------------------------------------

    def _declare_parameters(self) -> StartSettings:
        for spec in PARAMETERS:
            if spec.default is not None:
                self.declare_parameter(spec.name, spec.default, spec.descriptor())
        time_mode = self.get_parameter("time_mode").value
        if time_mode not in TIME_MODES:
            raise ConfigError(f"parameter time_mode = {time_mode!r} is not one of {', '.join(TIME_MODES)}")
        joint_states_qos = self.get_parameter("joint_states_qos").value
        if joint_states_qos not in JOINT_STATES_QOS:
            raise ConfigError(f"parameter joint_states_qos = {joint_states_qos!r} is not one of "
                              f"{', '.join(JOINT_STATES_QOS)}")
        priority = self.get_parameter("realtime_priority").value
        if not isinstance(priority, int) or not 0 <= priority <= 99:
            raise ConfigError(f"parameter realtime_priority = {priority!r} is not a whole number from 0 to 99")
        return StartSettings(self.get_parameter("config").value, time_mode,
                             float(self.get_parameter("physics_rate").value), self.get_parameter("record_path").value,
                             round(self.get_parameter("record_buffer_mb").value * (1 << 20)),
                             bool(self.get_parameter("spin_wait").value), joint_states_qos == "sensor_data", priority,
                             bool(self.get_parameter("publish_ground_truth").value),
                             bool(self.get_parameter("crtk_interface").value))

    def _installed(self, table: tuple[Port, ...]) -> tuple[Port, ...]:
        """The ports whose message types are installed; one warning naming those left out (the CRTK
        state topics where crtk_msgs was not built)."""
        kept, missing = [], []
        for p in table:
            try:
                message_class(p.type_name)
                kept.append(p)
            except SchemaError:
                missing.append(p)
        if missing:
            self.get_logger().warning(
                f"no {', '.join(sorted({p.type_name for p in missing}))} installed: running without "
                f"{', '.join(p.topic for p in missing)} (scripts/setup-env.sh builds crtk_msgs where cmake and a "
                "C++ compiler are present)")
        return tuple(kept)

    def _outputs_per_command(self) -> int:
        value = self.get_parameter("lockstep_outputs_per_command").value
        if not isinstance(value, int) or value < 1:
            raise ConfigError(f"parameter lockstep_outputs_per_command = {value!r} is not a whole number >= 1")
        return value

    def _declare_limit_parameters(self) -> None:
        """The drive limits, whose defaults are the config's (the rotation's for the spatial model
        alone)."""
        for spec in PARAMETERS:
            if spec.name in LIMIT_PARAMETERS and (self.scenario.spatial or spec.name not in ROTATION_LIMIT_PARAMETERS):
                self.declare_parameter(spec.name, getattr(self.scenario.limits, LIMIT_PARAMETERS[spec.name]),
                                       spec.descriptor())

    def _declare_link_parameters(self) -> None:
        """The link's delays, jitters and losses, whose defaults are the config's (when it has
        sensors: or link:; else the plant has no link to change)."""
        if not self.scenario.impaired:
            return
        for spec in PARAMETERS:
            if spec.name in LINK_PARAMETERS:
                direction, field = LINK_PARAMETERS[spec.name]
                self.declare_parameter(spec.name, getattr(getattr(self.scenario.link, direction), field),
                                       spec.descriptor())

    def _limit_parameters(self) -> dict[str, float]:
        """The declared limit parameters' values by DriveLimits field."""
        return {field: float(self.get_parameter(name).value) for name, field in LIMIT_PARAMETERS.items()
                if self.has_parameter(name)}

    def _validate_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
        """Refuse a change to a parameter fixed at start, and a publish rate above the physics rate
        (the declared ranges refuse the rest)."""
        fixed = [p.name for p in parameters if p.name not in RUNTIME_PARAMETERS]
        if fixed:
            return SetParametersResult(successful=False, reason=(
                f"{', '.join(fixed)} cannot change while the plant runs (the model would have to be rebuilt): "
                "restart the node with the new value"))
        for parameter in parameters:
            if parameter.name == "publish_rate" and float(parameter.value) > self.settings.physics_rate_hz:
                return SetParametersResult(successful=False, reason=(
                    f"publish_rate = {float(parameter.value):g} Hz exceeds physics_rate = "
                    f"{self.settings.physics_rate_hz:g} Hz"))
        return SetParametersResult(successful=True)

    def _parameters_set(self, parameters: list[Parameter]) -> None:
        """A validated runtime change: the pace, marker rate and lockstep timeout at once; the loop
        makes the rest (RESIMULATED_PARAMETERS) before its next commands and records the change."""
        self._apply_parameters([p for p in parameters if p.name not in RESIMULATED_PARAMETERS])
        self.loop.parameters_changed([(p.name, float(p.value)) for p in parameters])

    def _apply_parameters(self, parameters: list[Parameter]) -> None:
        """Hand validated runtime parameters to the loop (from the next step)."""
        loop = self.loop
        for parameter in parameters:
            name, value = parameter.name, float(parameter.value)
            if name == "real_time_factor":
                loop.set_real_time_factor(value)
            elif name == "marker_rate":
                loop.marker_period_s = 1.0 / value
            elif name == "lockstep_timeout":
                loop.lockstep_timeout_s = value
            else:
                loop.make_parameter(name, value)

    # -- interfaces ------------------------------------------------------------------------------

    def _make_interfaces(self) -> None:
        """Publishers, the loop's subscriptions and the services, all from the interface table."""
        table = self.ports
        taken = TakenByTheLoop()
        self.output_publishers = {p.name: self._publisher(p) for p in table
                                  if p.direction not in (Direction.COMMAND, Direction.STATE_COMMAND, Direction.CLOCK_IN)}
        #: The outputs published at publish_rate (ground truth too, if published), in table order.
        self.outputs: list[Port] = [p for p in table if p.direction in (Direction.OUTPUT, Direction.GROUND_TRUTH)]
        self.command_subscriptions = [(self._loop_subscription(p, taken), p) for p in table
                                      if p.direction in (Direction.COMMAND, Direction.STATE_COMMAND)]
        clock_in = [p for p in table if p.direction is Direction.CLOCK_IN]
        self.clock_subscription = self._loop_subscription(clock_in[0], taken) if clock_in else None
        self.create_service(Trigger, "reset", self._on_reset)
        self.create_service(SetBool, "pause", self._on_pause)

    def _publisher(self, port: Port):
        """A publisher without QoS event handlers: each handler is one more entity for the loop's
        executor to check every turn (a subscriber with incompatible QoS still warns on its side)."""
        return self.create_publisher(message_class(port.type_name), port.topic, qos_profile(port.qos),
                                     event_callbacks=PublisherEventCallbacks(use_default_callbacks=False))

    def _loop_subscription(self, port: Port, group: CallbackGroup):
        return self.create_subscription(message_class(port.type_name), port.topic, _taken_by_the_loop,
                                        qos_profile(port.qos), callback_group=group,
                                        event_callbacks=SubscriptionEventCallbacks(use_default_callbacks=False))

    def tube_markers_message(self) -> MarkerArray:
        """The tube as it is now (a bending section at its current angle), stamped with plant time."""
        return tube_markers(self.plant.model.tube, self.plant.time_s, self.scenario.spatial)

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        response.success, response.message = True, self.loop.reset()
        return response

    def _on_pause(self, request: SetBool.Request, response: SetBool.Response) -> SetBool.Response:
        self.loop.pause(bool(request.data))
        response.success, response.message = True, "paused" if request.data else "running"
        return response

    def diagnostics_values(self) -> dict[str, object]:
        return self.loop.diagnostics_values()

    @property
    def accepted_commands(self) -> int:
        return self.loop.accepted_commands


def _taken_by_the_loop(message) -> None:
    raise AssertionError("command and clock subscriptions are read by the plant's loop, not by an executor")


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
        print(f"{NODE_NAME}: {error}", file=sys.stderr)
        rclpy.try_shutdown()
        return 2
    node.get_logger().info(f"running {node.scenario.name} in {node.settings.time_mode} mode at "
                           f"{node.settings.physics_rate_hz:g} Hz")
    node.start()
    while not stop.wait(0.1):
        if parent_gone():
            node.get_logger().warning("the program that started the plant has ended: stopping")
            break
    node.close()
    node.destroy_node()
    rclpy.try_shutdown()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(0)


if __name__ == "__main__":
    sys.exit(main())
