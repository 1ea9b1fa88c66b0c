"""`flex-instrument-sim replay`: a recording's messages published again on their topics with their
original timing (as `ros2 bag play` does), optionally with /clock so that nodes using sim time
follow the recording. Needs no plant."""

from __future__ import annotations

import argparse
import sys
import threading
import time
from typing import Optional, Sequence

import rclpy
import yaml
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rosgraph_msgs.msg import Clock

from ..core.process import HarnessTimeout, split_ros_args, stop_on_signals, wait_until
from ..bag.reader import Recording, RecordingError, open_recording
from ..bag.schema import SchemaError
from ..interface.table import PARAMETER_EVENTS
from .messages import message_class, stamp

#: History depth of the replay's publishers (at least).
REPLAY_DEPTH = 1000
#: /clock is published at most this often while replaying (wall s).
CLOCK_PERIOD_S = 0.01


def _qos(offered_yaml: str) -> QoSProfile:
    """The QoS to republish with: the first offered profile's reliability and durability."""
    try:
        offered = yaml.safe_load(offered_yaml) or []
    except yaml.YAMLError:
        offered = []
    first = offered[0] if offered else {}
    best_effort = str(first.get("reliability")) in ("best_effort", "2")
    latched = str(first.get("durability")) in ("transient_local", "1")
    reliability = ReliabilityPolicy.BEST_EFFORT if best_effort else ReliabilityPolicy.RELIABLE
    durability = DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE
    # A deep history: a reliable subscriber that falls behind for a moment still gets everything.
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=max(int(first.get("depth", 10) or 10), REPLAY_DEPTH),
                      reliability=reliability, durability=durability)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="flex-instrument-sim replay", description=__doc__.split("\n\n")[0])
    parser.add_argument("recording", help="an MCAP file")
    parser.add_argument("--rate", type=float, default=1.0, help="playback speed (2: twice as fast)")
    parser.add_argument("--loop", action="store_true", help="start again at the end")
    parser.add_argument("--topics", nargs="+", help="only these topics (a plant recording's /parameter_events is "
                        "replayed only when named here)")
    parser.add_argument("--start", type=float, default=0.0, help="s from the recording's start")
    parser.add_argument("--end", type=float, help="s from the recording's start")
    parser.add_argument("--clock", action="store_true", help="publish /clock with the recorded time")
    parser.add_argument("--wait-for-subscribers", type=float, metavar="SECONDS", default=0.0,
                        help="before playing, wait up to this long for a subscriber on every topic")
    return parser


def main(argv: Optional[Sequence[str]] = None) -> int:
    own, ros_args = split_ros_args(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(own)
    if not args.rate > 0:
        print(f"flex-instrument-sim replay: --rate must be > 0, got {args.rate}", file=sys.stderr)
        return 2
    try:
        recording = open_recording(args.recording)
    except RecordingError as error:
        print(f"flex-instrument-sim replay: {error}", file=sys.stderr)
        return 2
    # A plant's recorded parameter changes would reach every listener of the live /parameter_events as
    # if a plant had made them now: replayed only when asked for by name.
    held_back = PARAMETER_EVENTS.topic if recording.plant is not None else None
    topics = [t for t in recording.topics if (t in args.topics if args.topics else t != held_back)]
    if args.clock:
        topics = [t for t in topics if t != "/clock"]  # the replay's own clock replaces the recorded one
    missing = sorted(set(args.topics or []) - set(recording.topics))
    if missing:
        print(f"flex-instrument-sim replay: not in {args.recording}: {', '.join(missing)}", file=sys.stderr)
        return 2
    classes = _message_classes(recording, topics)
    if not classes:
        print(f"flex-instrument-sim replay: nothing to replay in {args.recording}: no topic of an installed "
              "ROS 2 message type in cdr", file=sys.stderr)
        return 2
    rclpy.init(args=["replay", *ros_args], signal_handler_options=SignalHandlerOptions.NO)
    stop = stop_on_signals()
    node = Node("flex_instrument_replay")
    publishers = {}
    for topic, kind in classes.items():
        offered = recording.channel_metadata[topic].get("offered_qos_profiles", "")
        publishers[topic] = node.create_publisher(kind, topic, _qos(offered))
    clock = node.create_publisher(Clock, "/clock", QoSProfile(depth=10)) if args.clock else None
    try:
        if args.wait_for_subscribers > 0:
            waited = {**publishers, **({"/clock": clock} if clock is not None else {})}
            _wait_for_subscribers(waited, args.wait_for_subscribers, stop)
        start_ns = recording.start_ns + int(args.start * 1e9)
        end_ns = None if args.end is None else recording.start_ns + int(args.end * 1e9)
        while not stop.is_set():
            _play(recording, publishers, clock, start_ns, end_ns, args.rate, stop)
            if not args.loop:
                break
    finally:
        # Reliable subscribers get the last messages only if the publishers live until acked.
        for publisher in publishers.values():
            publisher.wait_for_all_acked(Duration(seconds=2.0))
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


def _message_classes(recording: Recording, topics: Sequence[str]) -> dict[str, type]:
    """The message class of each topic that can be republished (cdr of an installed type); the
    others are named on stderr."""
    classes = {}
    for topic in topics:
        encoding = recording.encodings.get(topic, "")
        if encoding != "cdr":
            print(f"flex-instrument-sim replay: skipping {topic}: message encoding {encoding!r}, not cdr", file=sys.stderr)
            continue
        try:
            classes[topic] = message_class(recording.topics[topic])
        except SchemaError as error:
            print(f"flex-instrument-sim replay: skipping {topic}: {error}", file=sys.stderr)
    return classes


def _wait_for_subscribers(publishers: dict, timeout_s: float, stop: threading.Event) -> None:
    """Wait up to timeout_s (wall s) for a subscriber on every topic; then name on stderr those
    still without one (playing goes on: a recording often has topics nobody listens to)."""
    def unsubscribed() -> list[str]:
        return [topic for topic, publisher in publishers.items() if publisher.get_subscription_count() == 0]

    try:
        wait_until(lambda: not unsubscribed() or stop.is_set(), timeout_s, "a subscriber on every replayed topic")
    except HarnessTimeout:
        print(f"flex-instrument-sim replay: no subscriber after {timeout_s:g} s on {', '.join(unsubscribed())}; "
              "playing anyway", file=sys.stderr)


def _play(recording, publishers, clock, start_ns: int, end_ns: Optional[int], rate: float, stop: threading.Event) -> None:
    wall_start = time.monotonic()
    last_clock = -1.0
    for message in recording.messages(list(publishers), start_ns, end_ns):
        due = wall_start + (message.time_ns - start_ns) * 1e-9 / rate
        while not stop.is_set():
            left = due - time.monotonic()
            if left <= 0:
                break
            time.sleep(min(left, 0.05))
        if stop.is_set():
            return
        if clock is not None and time.monotonic() - last_clock >= CLOCK_PERIOD_S:
            clock.publish(Clock(clock=stamp(message.time_ns * 1e-9)))
            last_clock = time.monotonic()
        publishers[message.topic].publish(message.data)
