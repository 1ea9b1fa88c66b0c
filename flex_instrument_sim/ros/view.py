"""`flex-instrument-sim view`: a running plant's topics served live to the Foxglove app over the
Foxglove WebSocket protocol (foxglove-sdk's server).

Every output of the plant under the namespace (interface table: the outputs, the contact and tube
markers, diagnostics) that the ROS graph shows is advertised as a channel with message encoding
`cdr` and its `ros2msg` schema, the same definition a recording carries (`bag.schema`). A topic is
subscribed (raw: the CDR bytes are forwarded untouched) with its port's QoS only while a Foxglove
client subscribes to its channel, so an idle viewer costs the plant nothing (the plant builds only
the outputs that have a subscriber). `tube/markers` is transient local: a new plant sends it again
to the subscription that stays, and a client that subscribes later gets the last one at once (the
SDK's server sends a message to every subscribed client, so the others see it again: the same
markers, replaced in place). Channels stay advertised while the plant is away: a plant that
restarts is followed. SIGINT or SIGTERM end it."""

from __future__ import annotations

import argparse
import queue
import sys
import time
from dataclasses import dataclass, field, replace
from typing import Optional, Sequence

import foxglove
import rclpy
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from ..bag.schema import SchemaError, message_definition
from ..core.config import packaged_config_dir
from ..core.process import split_ros_args, stop_on_signals
from ..interface.table import Direction, Port, model_ports
from .messages import message_class, qos_profile, table_qos

#: The plant's topics a viewer shows: what it writes.
VIEWED = (Direction.OUTPUT, Direction.MARKERS, Direction.LATCHED, Direction.STATUS)
#: How often new topics are looked for in the ROS graph, s.
DISCOVERY_PERIOD_S = 0.5
DEFAULT_PORT = 8765
#: The longest a client's subscription waits for the ROS subscription it needs, s.
REQUESTS_PERIOD_S = 0.05


def layout_path():
    """The packaged Foxglove layout (3D panel, plots, diagnostics)."""
    return packaged_config_dir() / "foxglove" / "flex_instrument.json"


def viewed_ports(namespace: str) -> dict[str, Port]:
    """The plant's written topics under namespace ('' or '/left'), by full name (the planar and
    spatial model's ports share topics and types); not the CRTK ones, which carry the same values
    under CRTK's names."""
    return {p.full_topic(namespace): p for p in model_ports(True) if p.direction in VIEWED and not p.crtk}


@dataclass
class Viewed:
    """One of the plant's topics served as a channel: the clients subscribed to it, the raw ROS
    subscription while there are any, and (transient local topics) the last message."""

    port: Port
    topic: str
    channel: foxglove.Channel
    clients: set[int] = field(default_factory=set)
    subscription: Optional[object] = None
    last: Optional[bytes] = None


class ViewNode(Node):
    """Finds the plant's topics, advertises them to Foxglove clients and forwards their messages
    while a client subscribes. The server's listener calls (on its own threads) only queue a
    request; serve_requests, called between the executor's turns, does the rest."""

    def __init__(self, namespace: str, context: foxglove.Context, **options):
        super().__init__("flex_instrument_view", **options)
        self._wanted = viewed_ports(namespace)
        self._sink = context
        self._topics: dict[str, Viewed] = {}
        self._channels: dict[int, Viewed] = {}
        self._requests: queue.SimpleQueue = queue.SimpleQueue()
        self.create_timer(DISCOVERY_PERIOD_S, self.discover)
        self.discover()

    # -- foxglove.websocket.ServerListener, called on the server's threads ------------------------

    def on_subscribe(self, client, channel) -> None:
        self._requests.put((client.id, channel.id, True))

    def on_unsubscribe(self, client, channel) -> None:
        self._requests.put((client.id, channel.id, False))

    # -- on the executor's thread -------------------------------------------------------------------

    def discover(self) -> None:
        """Advertise the plant's topics that the graph shows and that are not channels yet."""
        for topic, types in self.get_topic_names_and_types():
            port = self._wanted.get(topic)
            if port is None or topic in self._topics or port.type_name not in types:
                continue
            try:
                schema = foxglove.Schema(name=port.type_name, encoding="ros2msg",
                                         data=message_definition(port.type_name).encode())
            except SchemaError as error:
                self.get_logger().warning(f"cannot serve {topic}: {error}", throttle_duration_sec=5.0)
                continue
            channel = foxglove.Channel(topic, schema=schema, message_encoding="cdr", context=self._sink)
            viewed = Viewed(port, topic, channel)
            self._topics[topic] = viewed
            self._channels[channel.id()] = viewed
            self.get_logger().info(f"serving {topic} ({port.type_name})")

    def serve_requests(self) -> None:
        """Subscribe and unsubscribe as the clients asked since the last call."""
        while True:
            try:
                client, channel_id, subscribed = self._requests.get_nowait()
            except queue.Empty:
                return
            viewed = self._channels.get(channel_id)
            if viewed is None:
                continue
            if subscribed:
                self._add_client(viewed, client)
            else:
                viewed.clients.discard(client)
                if not viewed.clients and viewed.subscription is not None:
                    self.destroy_subscription(viewed.subscription)
                    viewed.subscription = None

    def _add_client(self, viewed: Viewed, client: int) -> None:
        viewed.clients.add(client)
        if viewed.subscription is None:
            viewed.subscription = self.create_subscription(
                message_class(viewed.port.type_name), viewed.topic, lambda data, v=viewed: self._forward(v, data),
                qos_profile(self._offered_qos(viewed)), raw=True)
        elif viewed.last is not None:
            viewed.channel.log(viewed.last, log_time=time.time_ns())

    def _offered_qos(self, viewed: Viewed):
        """The port's QoS, best effort where the plant offers that (joint_states as sensor data)."""
        offered = [table_qos(info.qos_profile) for info in self.get_publishers_info_by_topic(viewed.topic)]
        if any(qos.reliability == "best_effort" for qos in offered):
            return replace(viewed.port.qos, reliability="best_effort")
        return viewed.port.qos

    def _forward(self, viewed: Viewed, data: bytes) -> None:
        if viewed.port.qos.durability == "transient_local":
            viewed.last = data
        viewed.channel.log(data, log_time=time.time_ns())


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="flex-instrument-sim view", description=__doc__.split("\n\n")[0])
    parser.add_argument("--namespace", default="", metavar="NS", help="the plant's namespace (default: the root)")
    parser.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1; 0.0.0.0 for "
                        "every interface)")
    parser.add_argument("--port", type=int, default=DEFAULT_PORT, help=f"TCP port (default {DEFAULT_PORT}; 0: any free)")
    return parser


def main(argv: Optional[Sequence[str]] = None) -> int:
    own, ros_args = split_ros_args(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(own)
    namespace = "/" + args.namespace.strip("/") if args.namespace.strip("/") else ""
    rclpy.init(args=["view", *ros_args], signal_handler_options=SignalHandlerOptions.NO)
    stop = stop_on_signals()
    context = foxglove.Context()
    node = ViewNode(namespace, context)
    try:
        server = foxglove.start_server(name="flex_instrument_sim view", host=args.host, port=args.port,
                                       server_listener=node, supported_encodings=["cdr"], context=context)
    except Exception as error:  # the SDK raises a RuntimeError subclass naming the address
        print(f"flex-instrument-sim view: cannot listen on {args.host}:{args.port}: {error}", file=sys.stderr)
        node.destroy_node()
        rclpy.try_shutdown()
        return 2
    url = f"ws://{args.host}:{server.port}"
    print(f"serving the plant's topics{' under ' + namespace if namespace else ''} on {url}\n"
          f"open it in the Foxglove app (Open connection > Foxglove WebSocket > {url}) or at {server.app_url()}\n"
          f"the packaged layout (Layouts > Import from file): {layout_path()}", flush=True)
    # rclpy's events executor: a third of the wait-set executor's CPU per forwarded message
    executor = EventsExecutor()
    executor.add_node(node)
    try:
        while not stop.is_set():
            executor.spin_once(timeout_sec=REQUESTS_PERIOD_S)
            node.serve_requests()
    finally:
        server.stop()
        executor.shutdown(timeout_sec=1.0)
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
