"""The plant's loop: one thread that takes the commands (and /clock), steps the plant, publishes
and records, and serves the node's services and parameters between steps.

One thread, because a second one (an executor spinning beside the loop) holds the interpreter
between steps and makes them late (doc/speed.md). The loop reads its subscriptions itself (`take`) at step
boundaries, so commands act in order and between steps, and waking an executor per message is
never paid.
"""

from __future__ import annotations

import math
import os
import threading
import time
import traceback
from collections import deque
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Optional

from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.executors import SingleThreadedExecutor
from rclpy.serialization import serialize_message

from ..bag.parameter_events import serialize_parameter_event
from ..core.pacing import FIFO_SPIN_S, RealtimePacer, use_fifo_scheduling
from ..core.plant import CommandRefused, Disabled, Plant, steps_per_output
from ..interface.cdr import nanoseconds
from ..interface.impairments import Impairments
from ..interface.table import (LINK_PARAMETERS, PARAMETER_EVENTS, RESIMULATED_PARAMETERS, Direction, OutputEncoder, Port,
                               apply_command, apply_state_command, operating_state, port, set_physics_parameter,
                               state_command)
from .messages import ContactMarkers, SteeredTubeMarkers, diagnostic_array, operating_state_message, time_of

if TYPE_CHECKING:
    from .plant_node import PlantNode

#: How often the loop serves services and parameter requests, wall s; in fast mode less often,
#: since each turn of the executor costs about a millisecond (about 8 % of a fast run at 0.02 s).
SERVICE_PERIOD_S = 0.02
FAST_SERVICE_PERIOD_S = 0.1
#: How often the loop asks DDS whether each output has a subscriber in fast mode, wall s (asking
#: at every publish costs about a microsecond per output). The other modes ask at every publish: a
#: lockstep controller that has just subscribed must get the very next outputs.
SUBSCRIBERS_PERIOD_S = 0.1
#: Fast mode sends its outputs in bursts, each of at most FAST_BURST_OUTPUTS publish periods'
#: outputs and at most FAST_BURST_PERIOD_S (wall s) after its first: Fast DDS wakes each receiving
#: process for a message it sends to a sleeping one (most of a publish's cost), and a receiver woken
#: by the first message of a burst is still awake for the rest. Half the outputs' queue depth (10),
#: so that a subscriber that keeps up loses nothing.
FAST_BURST_OUTPUTS = 5
FAST_BURST_PERIOD_S = 0.02
#: How often diagnostics are published, wall s.
DIAGNOSTICS_PERIOD_S = 1.0
#: Diagnostics warn above this share of late steps within one diagnostics period.
WARN_MISS_SHARE = 0.01
#: Diagnostics warn when simulated time trails the wall clock by more than this, s.
WARN_BEHIND_S = 0.010
_CONTACT_MARKERS = port("contact_markers")
_TUBE_MARKERS = port("tube_markers")
_DIAGNOSTICS = port("diagnostics")


def take(subscription, raw: bool = False) -> list:
    """Every message waiting on a subscription, oldest first (raw: the serialized bytes)."""
    return [message for message, _ in take_with_arrival(subscription, raw)]


def take_with_arrival(subscription, raw: bool = False) -> list[tuple[object, float]]:
    """Every message waiting on a subscription, oldest first, each with when the middleware
    received it (time.monotonic() s; the time of taking where the middleware does not say).

    The one use of an rclpy internal in this package: rclpy has no public call that takes a
    message outside an executor's callback; `Subscription.handle` is public, its `take_message`
    is the C binding the executor itself calls.
    """
    messages = []
    monotonic_minus_system_s = time.monotonic() - time.time()
    while True:
        with subscription.handle:
            taken = subscription.handle.take_message(subscription.msg_type, raw)
        if taken is None:
            return messages
        received_ns = taken[1].get("received_timestamp", 0)
        arrival_s = received_ns * 1e-9 + monotonic_minus_system_s if received_ns > 0 else time.monotonic()
        messages.append((taken[0], arrival_s))


@dataclass
class LoopStatistics:
    """What the loop measured since the last diagnostics (wall seconds)."""

    steps: int = 0
    step_time_s: float = 0.0
    max_step_time_s: float = 0.0
    iterations: int = 0
    deadline_misses_at_start: int = 0
    recording_drops_at_start: int = 0
    started_s: float = field(default_factory=time.monotonic)

    def add(self, seconds: float, iterations: int) -> None:
        self.steps += 1
        self.step_time_s += seconds
        self.max_step_time_s = max(self.max_step_time_s, seconds)
        self.iterations += iterations


class PlantLoop:
    """Runs a PlantNode's plant in its time mode (see module doc). start() once, close() to end."""

    def __init__(self, node: "PlantNode", plant: Plant, recorder=None):
        self.node = node
        self.plant = plant
        self.recorder = recorder
        self.time_mode = node.settings.time_mode
        self.paused = False
        self.refused_commands = 0
        self.accepted_commands = 0
        #: Motion commands refused because the drive was disabled (not counted as refused).
        self.disabled_refusals = 0
        self.publish_every = 1
        self.marker_period_s = 1.0
        self.lockstep_timeout_s = 1.0
        self.lockstep_timeouts = 0
        self.lockstep_outputs_per_command = 1
        self.realtime_priority = node.settings.realtime_priority if self.time_mode == "realtime" else 0
        #: The loop thread's scheduling, as diagnostics reports it.
        self.scheduling = "normal"
        self._spin_s = math.inf if node.settings.spin_wait else 0.0  # of each wait between steps
        self._pacer = RealtimePacer(plant.time_step_s)
        self._stats = LoopStatistics()
        self._encoder = OutputEncoder(node.scenario.instrument.n_nodes, node.scenario.spatial, plant.bend_joints)
        self._markers = ContactMarkers(node.scenario.instrument.n_nodes)
        #: The sensors and the link (`sensors:`, `link:`), or None: exact outputs, at once.
        self.impairments = Impairments(node.scenario, plant.time_step_s, plant.time_step_s) \
            if node.scenario.impaired else None
        self._measured: dict[str, tuple] = {}  # impaired: each measured output's (publisher, has a subscriber)
        self._clock_target_s: Optional[float] = None
        self._last_markers_s = -1e9
        self._last_tube_s = -1e9
        self._tube_shown: tuple[float, ...] = ()  # the bending section's angles tube/markers last showed
        # a steered section: its markers' bytes patched at each angle and plane
        self._steered_markers = SteeredTubeMarkers(node.scenario.tube, node.scenario.bending, node.scenario.spatial) \
            if plant.bend_joints else None
        self._last_service_s = 0.0
        self._service_period_s = FAST_SERVICE_PERIOD_S if self.time_mode == "fast" else SERVICE_PERIOD_S
        self._listeners_asked_s = -1e9
        self._listeners_period_s = SUBSCRIBERS_PERIOD_S if self.time_mode == "fast" else 0.0
        self._heard: list = []
        self._burst: list = []  # fast mode: (publisher, serialized message) to send, oldest first
        self._burst_started_s = 0.0
        self._burst_outputs = 0  # publish periods in the burst
        self._pending: deque = deque()  # (plant time due, s; command port; serialized message), oldest first
        self._changed_parameters: deque = deque()  # runtime parameter changes to make and record, oldest first
        self._node_name = node.get_fully_qualified_name()
        if recorder is not None:
            serialize_parameter_event(self._node_name, 0.0, [])  # the first takes milliseconds
        self._markers_heard = False
        #: CRTK's operating_state (None without it): the port, the last (state, busy) sent and its stamp (ns).
        self._operating_state = next((p for p in node.ports if p.direction is Direction.STATE), None)
        self._state_sent: Optional[tuple[str, bool]] = None
        self._state_stamp_ns = -1
        self._stop = threading.Event()
        self._executor = SingleThreadedExecutor(context=node.context)
        self._executor.add_node(node)
        self._thread = threading.Thread(target=self._run, name="plant-loop", daemon=True)

    # -- settings applied from the node's parameters ---------------------------------------------

    def set_publish_rate(self, publish_rate_hz: float) -> None:
        self.publish_every = steps_per_output(self.plant.time_step_s, publish_rate_hz)
        if self.impairments is not None:
            self.impairments.set_publish_period(self.publish_every * self.plant.time_step_s)

    def make_parameter(self, name: str, value: float) -> None:
        """Make one of RESIMULATED_PARAMETERS take value from the next step (as resim does)."""
        if name == "publish_rate":
            self.set_publish_rate(value)
        elif name in LINK_PARAMETERS:
            if self.impairments is not None:
                self.impairments.set_link(name, value)
        else:
            set_physics_parameter(self.plant, name, value)

    def set_real_time_factor(self, real_time_factor: float) -> None:
        self._pacer.set_real_time_factor(real_time_factor)

    # -- services ------------------------------------------------------------------------------------

    def reset(self) -> str:
        """Back to the configured initial state (time keeps running forward)."""
        self.plant.reset()
        self._pacer.restart()
        self._publish(markers=True)
        return f"reset to the configured initial state at t = {self.plant.time_s:.6f} s"

    def pause(self, paused: bool) -> None:
        self.paused = paused
        self._pacer.restart()

    # -- running ---------------------------------------------------------------------------------

    def start(self) -> None:
        """Publish the latched tube and the initial state, then start the thread (which also serves
        the node's services and parameters: do not add the node to another executor)."""
        self._publish_tube()
        self._publish(markers=True)
        self._publish_operating_state(always=True)
        self._pacer.restart()
        self._thread.start()

    def close(self) -> None:
        """Stop the thread (returns when it has ended) and finish the recording."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join()  # a turn of the loop is at most a few steps
        self._executor.shutdown(timeout_sec=1.0)
        if self.recorder is not None:
            recorder, self.recorder = self.recorder, None
            try:
                recorder.close()  # the writer drains the ring and writes the summary and indexes: a complete file
            except RuntimeError as error:
                self.node.get_logger().error(str(error))
                return
            writer = recorder.writer
            dropped = f", {writer.messages_dropped} dropped" if writer.messages_dropped else ""
            self.node.get_logger().info(f"recorded {writer.messages_written} messages{dropped} to {writer.path}")

    def _run(self) -> None:
        if self.realtime_priority:
            refused = use_fifo_scheduling(self.realtime_priority)
            if refused is None:
                self.scheduling = f"SCHED_FIFO {self.realtime_priority}"
                self._spin_s = min(self._spin_s, FIFO_SPIN_S)
            else:
                self.node.get_logger().warning(f"parameter realtime_priority: {refused}; the loop runs at the normal "
                                               "policy (give the user an rtprio limit, or CAP_SYS_NICE)")
        while not self._stop.is_set():
            try:
                self._turn()
            except Exception as error:  # a loop that died would leave the node up and silent
                self.plant.fault = f"the plant's loop failed: {error!r}"
                self.node.get_logger().error(f"{self.plant.fault}\n{traceback.format_exc()}")
                self._publish_diagnostics()
        self._send_burst(time.monotonic(), 0.0)

    def _turn(self) -> None:
        """One turn of the loop: the steps its time mode makes now, then the loop's other work."""
        stop = self._stop.is_set
        if self.paused or self.plant.fault is not None:
            self._take_commands()
            self._stop.wait(0.002)
        elif self.time_mode == "external":
            self._follow_clock()
        elif self.time_mode == "fast":
            self._fast_period()
        elif self.time_mode == "lockstep":
            self._lockstep_period()
        else:
            self._pacer.wait_until_due(stop, self._spin_s)
            if not stop():
                self._step_once()
                self._pacer.step_done()
        now = time.monotonic()
        self._send_burst(now, 0.0 if self.paused or self.plant.fault is not None else FAST_BURST_PERIOD_S)
        self._serve(now)
        if now - self._stats.started_s >= DIAGNOSTICS_PERIOD_S:
            self._publish_diagnostics()
            self._publish_operating_state(always=True)
        else:
            self._publish_operating_state()

    def _serve(self, now_s: float) -> None:
        """Every SERVICE_PERIOD_S of wall time (FAST_SERVICE_PERIOD_S in fast mode), the services
        and parameter requests that have arrived (never waiting)."""
        if now_s - self._last_service_s >= self._service_period_s:
            self._executor.spin_once(timeout_sec=0.0)
            self._last_service_s = now_s

    def parameters_changed(self, changed: list[tuple[str, float]]) -> None:
        """A change of runtime parameters (name, value), from any thread. Those that resim makes again
        (RESIMULATED_PARAMETERS) the loop makes before it takes its next commands, as resim does, and
        records the whole change then as a ParameterEvent."""
        self._changed_parameters.append(changed)

    def _take_commands(self) -> int:
        """Take every command that has arrived, in order of topic then arrival, and apply those that
        are due; returns how many motion commands arrived (refused ones included).

        In realtime mode a command is due at the plant time its arrival had on the pacer's schedule:
        when the loop was held up and catches up, the commands that arrived meanwhile act at the
        steps they arrived in, not all at once at the first step after (which squeezes a stream's
        motion into fewer steps: +14 % peak force in the streamed fine sine). Otherwise at once.
        """
        while self._changed_parameters:
            changed = self._changed_parameters.popleft()
            for name, value in changed:
                if name in RESIMULATED_PARAMETERS:
                    self.make_parameter(name, value)
            if self.recorder is not None:
                self._record(PARAMETER_EVENTS, serialize_parameter_event(self._node_name, self.plant.time_s, changed))
        arrived = 0
        paced = self.time_mode == "realtime" and not self.paused
        for subscription, command in self.node.command_subscriptions:
            for data, arrival_s in take_with_arrival(subscription, raw=True):
                arrived += command.direction is Direction.COMMAND  # a state_command answers no outputs
                due_s = self.plant.time_s + max(self._pacer.lag_s(arrival_s), 0.0) * self._pacer.real_time_factor \
                    if paced else -math.inf
                self._pending.append((due_s, command, data))
        self._apply_due_commands()
        return arrived

    def _apply_due_commands(self) -> None:
        """Apply the taken commands due by the coming step, oldest first."""
        pending, due_by_s = self._pending, self.plant.time_s + 0.5 * self.plant.time_step_s
        while pending and pending[0][0] <= due_by_s:
            _, command, data = pending.popleft()
            self._record(command, data)  # as it arrived: resim passes it through the link again
            if self.impairments is None:
                self._apply(command, data)
            else:
                self.impairments.send(self.plant.time_s, command, data)

    def _apply(self, command: Port, data: bytes) -> None:
        """Make a command (a motion command or a state_command) as it reaches the plant."""
        if command.direction is Direction.STATE_COMMAND:
            self._state_command(data)
            return
        try:
            self.accepted_commands += apply_command(self.plant, command, data)
            if command.move:
                self._publish_operating_state()  # busy from now, however short the move
        except Disabled as refusal:
            self.disabled_refusals += 1
            self.node.get_logger().warning(f"refused on {command.topic}: {refusal}", throttle_duration_sec=1.0)
        except CommandRefused as refusal:
            self.refused_commands += 1
            self.node.get_logger().warning(f"refused on {command.topic}: {refusal}; keeping the last good "
                                           "command", throttle_duration_sec=1.0)

    def _state_command(self, data: bytes) -> None:
        """Make a CRTK state_command and answer with the operating state (even if unchanged)."""
        try:
            word = state_command(data)
        except CommandRefused as refusal:
            self.refused_commands += 1
            self.node.get_logger().warning(f"refused on state_command: {refusal}", throttle_duration_sec=1.0)
            return
        if word in ("pause", "resume"):
            self.pause(word == "pause")
        elif word == "reset":
            self.reset()
        else:
            apply_state_command(self.plant, word)
        self._publish_operating_state(always=True)

    def _publish_operating_state(self, always: bool = False) -> None:
        """CRTK's operating_state when it has changed (always: also when not), stamped with
        simulated time, or a nanosecond after the last stamp while that stands still (clients keep
        only newer states)."""
        if self._operating_state is None:
            return
        state = (operating_state(self.plant, self.paused), self.plant.moving)
        if state == self._state_sent and not always:
            return
        self._state_sent = state
        self._state_stamp_ns = max(nanoseconds(self.plant.time_s), self._state_stamp_ns + 1)
        message = operating_state_message(self._state_stamp_ns, *state)
        self.node.output_publishers[self._operating_state.name].publish(message)
        self._record_message(self._operating_state, message, self.plant.time_s)

    def _lockstep_period(self) -> None:
        """Wait until a command arrives after the last outputs were published, or lockstep_timeout_s
        passes (counted; the last command is kept), then simulate lockstep_outputs_per_command
        publish periods, each ending by publishing its outputs."""
        deadline = time.monotonic() + self.lockstep_timeout_s
        while not self._take_commands():
            now = time.monotonic()
            if self._stop.is_set() or self.paused:
                return
            if now >= deadline:
                self.lockstep_timeouts += 1
                break
            self._serve(now)
            os.sched_yield()
        for _ in range(self.publish_every * self.lockstep_outputs_per_command):
            if self._stop.is_set() or self.paused or self.plant.fault is not None:
                return
            self._step_once()

    def _fast_period(self) -> None:
        """Fast mode: the steps to the end of the publish period (whose last publishes), without the
        loop's other work between them (bursts, services, diagnostics: about 2 us a step), for at
        most FAST_SERVICE_PERIOD_S of wall time (a long period goes on at the next call)."""
        give_up_s = time.monotonic() + FAST_SERVICE_PERIOD_S
        stop = self._stop.is_set
        for _ in range(self.publish_every - self.plant.steps % self.publish_every):
            self._step_once()
            if self.plant.fault is not None or stop() or time.monotonic() > give_up_s:
                return

    def _follow_clock(self) -> None:
        """Step up to the latest /clock time; wait briefly when there is nothing to do."""
        self._take_commands()
        for message in take(self.node.clock_subscription):
            self._clock_target_s = time_of(message.clock)
        target = self._clock_target_s
        half_step = 0.5 * self.plant.time_step_s
        if target is None or self.plant.time_s + half_step > target:
            time.sleep(0.0002)
            return
        while not self._stop.is_set() and not self.paused and self.plant.fault is None \
                and self.plant.time_s + half_step <= target:
            self._step_once()

    def _step_once(self) -> None:
        # In fast mode commands are taken before every published step: a controller cannot answer
        # between outputs it has not seen, and each take costs the loop time. In lockstep mode the
        # period's wait takes them, so that they act at the same step in every run.
        if self.time_mode == "realtime" or self.time_mode == "external" or (
                self.time_mode == "fast" and self.plant.steps % self.publish_every == 0):
            self._take_commands()
        impairments = self.impairments
        if impairments is not None:
            for command, data in impairments.commands_due(self.plant.time_s):
                self._apply(command, data)
        started = time.perf_counter()
        if not self.plant.step():
            self.node.get_logger().error(f"physics step failed, holding the last good state until reset: "
                                         f"{self.plant.fault}")
            self._publish_diagnostics()
            return
        self._stats.add(time.perf_counter() - started, self.plant.model.newton_iterations)
        if self.plant.steps % self.publish_every == 0:
            self._publish()
        elif impairments is not None:
            self._send_measured()

    def _publish_tube(self) -> None:
        """Publish (latched) and record tube/markers: the tube as it is now."""
        angles = tuple(shaper.angle_rad for shaper in self.plant.bend_shapers)
        publisher = self.node.output_publishers[_TUBE_MARKERS.name]
        if self._steered_markers is not None:
            data = self._steered_markers.serialized(angles[0], self.plant.time_s, *angles[1:])
            publisher.publish(data)
            self._record(_TUBE_MARKERS, data)
        else:
            markers = self.node.tube_markers_message()
            publisher.publish(markers)
            self._record_message(_TUBE_MARKERS, markers, self.plant.time_s)
        self._tube_shown = angles
        self._last_tube_s = self.plant.time_s

    def _publish(self, markers: bool = False) -> None:
        """Publish the outputs that someone listens to (the rest cost time and reach nobody) and
        record them all (as one StepOutput record); contact/markers at most at marker_rate, or now
        if `markers`; tube/markers again (latched: whoever joins later gets the latest) when the
        bending section has moved, at most at marker_rate, or now if `markers`."""
        time_s = self.plant.time_s
        recording = self.recorder is not None
        if self.plant.bend_shapers and (markers or time_s - self._last_tube_s >= self.marker_period_s - 1e-9) and \
                self._tube_shown != tuple(shaper.angle_rad for shaper in self.plant.bend_shapers):
            self._publish_tube()
        heard, markers_heard = self._listeners()
        markers = markers or time_s - self._last_markers_s >= self.marker_period_s - 1e-9
        markers_publisher = self.node.output_publishers[_CONTACT_MARKERS.name]
        markers_heard = markers and markers_heard
        impairments = self.impairments
        if impairments is None and not recording and not markers_heard and not any(heard_ for _, _, heard_ in heard):
            return
        out = self.plant.output()
        self._burst_outputs += 1
        if impairments is not None:
            impairments.capture(out)  # every period's draws, whoever listens (_listeners sets who does)
            self._send_measured()
        for output, publisher, listened in heard:
            if listened and (impairments is None or output.name not in self._measured):
                self._send(publisher, self._encoder.encode(output, out))  # serialized bytes: published as they are
        if recording:
            self.recorder.outputs(out)  # the writer process serializes them
        if markers and (markers_heard or recording):
            data = self._markers.serialized(out)
            if markers_heard:
                self._send(markers_publisher, data)
            self._record(_CONTACT_MARKERS, data)
            self._last_markers_s = time_s

    def _send_measured(self) -> None:
        """Publish (and record) the measured outputs that reach the controller at this step."""
        recording = self.recorder is not None
        for output, values, stamp_s in self.impairments.outputs_due(self.plant.time_s):
            publisher, listened = self._measured[output.name]
            if listened or recording:
                data = self._encoder.encode_values(output, values, stamp_s)
                if listened:
                    self._send(publisher, data)
                self._record(output, data)

    def _send(self, publisher, data: bytes) -> None:
        """Publish now, or in fast mode with the burst under way (FAST_BURST_OUTPUTS)."""
        if self.time_mode != "fast":
            publisher.publish(data)
            return
        if not self._burst:
            self._burst_started_s = time.monotonic()
        self._burst.append((publisher, data))

    def _send_burst(self, now_s: float, due_s: float = FAST_BURST_PERIOD_S) -> None:
        """Publish the burst under way once it holds FAST_BURST_OUTPUTS publish periods or is
        due_s old (0: now)."""
        if self._burst and (self._burst_outputs >= FAST_BURST_OUTPUTS or now_s - self._burst_started_s >= due_s):
            burst, self._burst, self._burst_outputs = self._burst, [], 0
            for publisher, data in burst:
                publisher.publish(data)

    def _listeners(self) -> tuple[list, bool]:
        """(output, publisher, has a subscriber) of every output and whether contact/markers has a
        subscriber, as DDS said now (in fast mode: at most SUBSCRIBERS_PERIOD_S of wall time ago)."""
        now = time.monotonic()
        if now - self._listeners_asked_s >= self._listeners_period_s:
            publishers = self.node.output_publishers
            self._heard = [(p, publishers[p.name], publishers[p.name].get_subscription_count() > 0)
                           for p in self.node.outputs]
            if self.impairments is not None:
                impaired = {p.name for p in self.impairments.ports}
                measured = self._measured = {p.name: (publisher, listened) for p, publisher, listened in self._heard
                                             if p.name in impaired}
                # the messages built for those who listen or the recording, of the node's measured outputs
                # (not the CRTK ones with crtk_interface false)
                recording = self.recorder is not None
                self.impairments.set_wanted([p.name in measured and (recording or measured[p.name][1])
                                             for p in self.impairments.ports])
            self._markers_heard = publishers[_CONTACT_MARKERS.name].get_subscription_count() > 0
            self._listeners_asked_s = now
        return self._heard, self._markers_heard

    def _record(self, port_: Port, data: bytes) -> None:
        if self.recorder is not None:
            self.recorder.write(port_, data, self.plant.time_s)

    def _record_message(self, port_: Port, message, time_s: float) -> None:
        if self.recorder is not None:
            self.recorder.write(port_, serialize_message(message), time_s)

    # -- diagnostics -----------------------------------------------------------------------------

    def diagnostics_values(self) -> dict[str, object]:
        """The numbers diagnostics reports (also for tests and the bench)."""
        stats, pacer = self._stats, self._pacer
        wall = max(time.monotonic() - stats.started_s, 1e-9)
        realtime = self.time_mode == "realtime"
        return {
            "time_mode": self.time_mode,
            "simulated_time_s": f"{self.plant.time_s:.6f}",
            "real_time_factor": f"{stats.steps * self.plant.time_step_s / wall:.3f}",
            "step_time_mean_us": f"{stats.step_time_s / max(stats.steps, 1) * 1e6:.1f}",
            "step_time_max_us": f"{stats.max_step_time_s * 1e6:.1f}",
            "steps": self.plant.steps,
            "deadline_misses": pacer.deadline_misses,
            "deadline_misses_last_period": pacer.deadline_misses - stats.deadline_misses_at_start,
            "simulated_behind_wall_ms": f"{pacer.simulated_behind_s() * 1e3:.3f}" if realtime else "",
            "loop_scheduling": self.scheduling,
            "resyncs": pacer.resyncs,
            "solver_iterations_mean": f"{stats.iterations / max(stats.steps, 1):.2f}",
            "accepted_commands": self.accepted_commands,
            "refused_commands": self.refused_commands,
            "disabled_refusals": self.disabled_refusals,
            "operating_state": operating_state(self.plant, self.paused),
            "lockstep_timeouts": self.lockstep_timeouts,
            "recording_drops": self._recording_drops(),
            "paused": self.paused,
            "fault": self.plant.fault or "",
            **({} if self.impairments is None else self.impairments.diagnostics()),
        }

    def _recording_drops(self) -> int:
        """Messages the recording has lost so far (its writer fell behind, or a message was larger
        than its buffer)."""
        return 0 if self.recorder is None else self.recorder.writer.messages_dropped

    def _level(self) -> tuple[bytes, str]:
        """ERROR on a fault; WARN when the last period had too many late steps, simulated time
        trails the wall clock, commands were refused, or the recording lost messages in the last
        period or lost its writer; else OK."""
        if self.plant.fault is not None:
            return DiagnosticStatus.ERROR, f"physics failed, reset to recover: {self.plant.fault}"
        warnings = []
        if self.time_mode == "realtime" and not self.paused:
            misses = self._pacer.deadline_misses - self._stats.deadline_misses_at_start
            if misses > WARN_MISS_SHARE * max(self._stats.steps, 1):
                warnings.append(f"{misses} of {self._stats.steps} steps late in the last period")
            behind_s = self._pacer.simulated_behind_s()
            if behind_s > WARN_BEHIND_S:
                warnings.append(f"simulated time {behind_s * 1e3:.1f} ms behind the wall clock")
        if self.refused_commands:
            warnings.append(f"{self.refused_commands} commands refused")
        if self.lockstep_timeouts:
            warnings.append(f"{self.lockstep_timeouts} lockstep periods went on without a command")
        drops = self._recording_drops() - self._stats.recording_drops_at_start
        if drops:
            warnings.append(f"{drops} recorded messages dropped in the last period (the writer fell behind: a larger "
                            "record_buffer_mb absorbs longer stalls)")
        if self.recorder is not None and not self.recorder.writer.running:
            warnings.append("the recording's writer has ended: nothing more is recorded")
        if warnings:
            return DiagnosticStatus.WARN, "; ".join(warnings)
        return DiagnosticStatus.OK, "paused" if self.paused else "running"

    def _publish_diagnostics(self) -> None:
        level, message = self._level()
        diagnostics = diagnostic_array(self.plant.time_s, level, message, self.diagnostics_values())
        self.node.output_publishers[_DIAGNOSTICS.name].publish(diagnostics)
        self._record_message(_DIAGNOSTICS, diagnostics, self.plant.time_s)
        self._stats = LoopStatistics(deadline_misses_at_start=self._pacer.deadline_misses,
                                     recording_drops_at_start=self._recording_drops())

