"""`flex-instrument-sim record`: topics of a running ROS graph recorded to MCAP as they arrive
(raw subscriptions: nothing is deserialized), each channel with its publishers' QoS and type
hash, stamped with the receive time. Topics are discovered as they appear; `--all` takes every
topic whose message type is installed. SIGINT or SIGTERM finish the file."""

from __future__ import annotations

import argparse
import sys
import time
from typing import Optional, Sequence

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions

from ..core.process import split_ros_args, stop_on_signals
from ..bag.schema import SchemaError, message_definition
from ..bag.writer import BagWriter, Topic
from .messages import message_class, table_qos

#: How often new topics are looked for, s.
DISCOVERY_PERIOD_S = 0.2


class RecorderNode(Node):
    """Subscribes (raw) to the wanted topics as they appear and writes every message."""

    def __init__(self, writer: BagWriter, topics: Sequence[str], record_all: bool, **options):
        super().__init__("flex_instrument_recorder", **options)
        self.writer = writer
        self.wanted = set(topics)
        self.record_all = record_all
        self._subscribed: set[str] = set()
        self.create_timer(DISCOVERY_PERIOD_S, self.discover)
        self.discover()

    def discover(self) -> None:
        for topic, types in self.get_topic_names_and_types():
            if topic in self._subscribed or not (self.record_all or topic in self.wanted):
                continue
            if self.record_all and topic in ("/rosout", "/parameter_events"):
                continue
            type_name = types[0]
            try:
                message_type = message_class(type_name)
                message_definition(type_name)
            except SchemaError as error:
                if topic in self.wanted:
                    self.get_logger().warning(f"cannot record {topic}: {error}", throttle_duration_sec=5.0)
                continue
            publishers = self.get_publishers_info_by_topic(topic)
            if not publishers:
                continue
            offered = [table_qos(info.qos_profile) for info in publishers]
            best_effort = any(p.reliability == "best_effort" for p in offered)
            latched = all(p.durability == "transient_local" for p in offered)
            qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                             reliability=ReliabilityPolicy.BEST_EFFORT if best_effort else ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)
            channel = self.writer.add_topic(Topic(topic, type_name, tuple(offered), str(publishers[0].topic_type_hash)))
            self.create_subscription(message_type, topic, lambda data, c=channel: self.writer.write(c, time.time_ns(), data),
                                     qos, raw=True)
            self._subscribed.add(topic)
            self.get_logger().info(f"recording {topic} ({type_name})")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="flex-instrument-sim record", description=__doc__.split("\n\n")[0])
    parser.add_argument("output", help="the MCAP file to write")
    parser.add_argument("topics", nargs="*", help="topics to record (absolute names)")
    parser.add_argument("--all", action="store_true", help="every topic of an installed message type")
    return parser


def main(argv: Optional[Sequence[str]] = None) -> int:
    own, ros_args = split_ros_args(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(own)
    if not args.topics and not args.all:
        print("flex-instrument-sim record: name the topics to record, or --all", file=sys.stderr)
        return 2
    topics = [t if t.startswith("/") else "/" + t for t in args.topics]
    rclpy.init(args=["record", *ros_args], signal_handler_options=SignalHandlerOptions.NO)
    stop = stop_on_signals()
    writer = BagWriter(args.output)
    node = RecorderNode(writer, topics, args.all)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        while not stop.is_set():
            executor.spin_once(timeout_sec=0.05)
    finally:
        executor.shutdown(timeout_sec=1.0)
        node.destroy_node()
        writer.close()
        rclpy.try_shutdown()
        print(f"recorded {writer.messages_written} messages to {args.output}", file=sys.stderr)
    return 0
