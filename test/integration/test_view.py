"""`flex-instrument-sim view` beside a plant, seen by clients of the Foxglove WebSocket protocol
written here from its specification (the `websockets` library, not the SDK the server uses):
server info, the plant's channels advertised with their ros2msg schemas, joint_states' CDR
payloads decoded (rosbags, with the advertised schema) to the plant's insertion as it moves, two
clients at once, a client that vanishes mid-stream, a plant that restarts, and the ROS
subscriptions that exist only while a client subscribes."""

from __future__ import annotations

import itertools
import json
import os
import re
import signal
import struct
import subprocess
import time
from contextlib import ExitStack
from typing import Optional

import pytest
from rosbags.typesys import Stores, get_typestore, get_types_from_msg
from std_msgs.msg import Float64
from websockets.sync.client import ClientConnection, connect

from flex_instrument_sim.bag.schema import message_definition
from flex_instrument_sim.interface.table import port
from flex_instrument_sim.ros.graph import RosClient, SubprocessPlant, cli_command, fresh_domain_id, isolate_ros_traffic
from flex_instrument_sim.ros.view import viewed_ports

#: The subprotocol foxglove-sdk 0.30's server speaks (the specification's foxglove.websocket.v1, renamed).
SUBPROTOCOL = "foxglove.sdk.v1"
MESSAGE_DATA = 0x01
#: A quiet plant: realtime, sleeping between steps instead of spinning a core.
PLANT = {"spin_wait": False}
TIMEOUT_S = 60.0


class ProtocolClient:
    """A Foxglove WebSocket client: the server's info and channels as they are advertised, and the
    message payloads of its subscriptions by topic."""

    def __init__(self, connections: ExitStack, url: str):
        self.socket: ClientConnection = connections.enter_context(
            # read all the while (an unbounded queue): a client that stops reading is one the server drops
            connect(url, subprotocols=[SUBPROTOCOL], open_timeout=TIMEOUT_S, max_queue=None))
        assert self.socket.subprotocol == SUBPROTOCOL
        self.server_info: Optional[dict] = None
        self.channels: dict[str, dict] = {}        # topic -> its advertisement
        self.received: dict[str, list[bytes]] = {}  # topic -> payloads, in order
        self._subscriptions: dict[int, str] = {}   # subscription id -> topic
        self._ids = itertools.count(1)

    def _receive(self, timeout_s: float) -> None:
        frame = self.socket.recv(timeout=timeout_s)
        if isinstance(frame, bytes):
            assert frame[0] == MESSAGE_DATA, f"binary opcode {frame[0]}"
            subscription, _receive_ns = struct.unpack_from("<IQ", frame, 1)
            self.received.setdefault(self._subscriptions[subscription], []).append(frame[13:])
            return
        message = json.loads(frame)
        if message["op"] == "serverInfo":
            self.server_info = message
        elif message["op"] == "advertise":
            self.channels.update({channel["topic"]: channel for channel in message["channels"]})
        elif message["op"] == "unadvertise":
            gone = set(message["channelIds"])
            self.channels = {topic: c for topic, c in self.channels.items() if c["id"] not in gone}

    def wait(self, condition, what: str, timeout_s: float = TIMEOUT_S) -> None:
        deadline = time.monotonic() + timeout_s
        while not condition():
            left = deadline - time.monotonic()
            if left <= 0:
                raise AssertionError(f"no {what} within {timeout_s:g} s (channels: {sorted(self.channels)}, "
                                     f"received: { {t: len(p) for t, p in self.received.items()} })")
            try:
                self._receive(left)
            except TimeoutError:
                pass

    def subscribe(self, *topics: str) -> None:
        subscriptions = []
        for topic in topics:
            identifier = next(self._ids)
            self._subscriptions[identifier] = topic
            subscriptions.append({"id": identifier, "channelId": self.channels[topic]["id"]})
        self.socket.send(json.dumps({"op": "subscribe", "subscriptions": subscriptions}))

    def unsubscribe(self, topic: str) -> None:
        ids = [i for i, t in self._subscriptions.items() if t == topic]
        self.socket.send(json.dumps({"op": "unsubscribe", "subscriptionIds": ids}))

    def count(self, topic: str) -> int:
        return len(self.received.get(topic, ()))

    def decoded(self, topic: str) -> list:
        """The topic's payloads deserialized by rosbags from the schema the server advertised."""
        channel = self.channels[topic]
        store = get_typestore(Stores.EMPTY)
        store.register(get_types_from_msg(channel["schema"], channel["schemaName"]))
        return [store.deserialize_cdr(data, channel["schemaName"]) for data in self.received.get(topic, ())]


def _insertion_m(joint_state) -> float:
    return float(joint_state.position[0])


@pytest.fixture
def view():
    """`flex-instrument-sim view --port 0` in a fresh domain: (process, its URL, the domain)."""
    domain = fresh_domain_id()
    env = {**os.environ, **isolate_ros_traffic(domain)}
    process = subprocess.Popen(cli_command("view", "--port", "0"), env=env, stdout=subprocess.PIPE,
                               stderr=subprocess.STDOUT, text=True)
    try:
        first = process.stdout.readline()
        found = re.search(r"ws://127\.0\.0\.1:\d+", first)
        assert found, first + process.stdout.read() if process.poll() is not None else first
        yield process, found.group(0), domain
    finally:
        if process.poll() is None:
            process.kill()
        process.communicate()


def test_view_serves_the_plant_to_two_clients_survives_one_vanishing_and_follows_a_restart(view):
    process, url, domain = view
    connections = ExitStack()
    first = ProtocolClient(connections, url)  # before the plant: the server answers, with no channels yet
    first.wait(lambda: first.server_info is not None, "serverInfo")
    assert first.server_info["name"] == "flex_instrument_sim view"
    plant = SubprocessPlant(PLANT, domain)
    ros = RosClient(domain, name="view_test_client")
    try:
        wanted = set(viewed_ports(""))  # the outputs, /clock, both marker topics, diagnostics
        first.wait(lambda: wanted <= set(first.channels), "advertisement of every plant output")
        for topic in wanted:
            channel = first.channels[topic]
            type_name = viewed_ports("")[topic].type_name
            assert (channel["encoding"], channel["schemaEncoding"], channel["schemaName"]) == ("cdr", "ros2msg", type_name)
            assert channel["schema"] == message_definition(type_name)
        joints, markers = port("joint_states").full_topic(""), port("tube_markers").full_topic("")
        assert ros.node.count_subscribers(joints) == 0  # nobody watches: the view does not subscribe

        second = ProtocolClient(connections, url)
        second.wait(lambda: {joints, markers} <= set(second.channels), "advertisements to the second client")
        for client in (first, second):
            client.subscribe(joints, markers)
        for client in (first, second):  # the latched tube markers reach each client, the later one too
            client.wait(lambda c=client: c.count(markers) >= 1 and c.count(joints) >= 3, "tube markers and joint_states")
        assert len(second.decoded(markers)[-1].markers) >= 3  # centre line and walls
        assert ros.node.count_subscribers(joints) == 1

        target_m = 0.01
        ros.publisher(port("position_cmd").full_topic(""), Float64).publish(Float64(data=target_m))
        for client in (first, second):
            client.wait(lambda c=client: abs(_insertion_m(c.decoded(joints)[-1]) - target_m) < 1e-6,
                        f"joint_states decoded to the commanded insertion of {target_m} m")
            moving = [_insertion_m(m) for m in client.decoded(joints)]
            assert any(1e-4 < x < target_m - 1e-4 for x in moving)  # seen on the way, not only at rest
            assert all(b >= a - 1e-9 for a, b in zip(moving, moving[1:]))  # in order

        second.socket.socket.close()  # vanishes mid-stream, without a closing handshake
        before = first.count(joints)
        first.wait(lambda: first.count(joints) >= before + 50, "joint_states after the other client vanished")
        assert process.poll() is None and plant.process.poll() is None

        first.unsubscribe(markers)
        first.wait(lambda: ros.node.count_subscribers(markers) == 0, "the view's tube/markers subscription gone")
        first.subscribe(markers)
        first.wait(lambda: first.count(markers) >= 2, "tube markers on subscribing again")

        assert plant.stop() == 0
        seen = first.count(markers)
        plant = SubprocessPlant(PLANT, domain)  # a new plant: its tube markers and outputs reach the client
        first.wait(lambda: first.count(markers) > seen and abs(_insertion_m(first.decoded(joints)[-1])) < 1e-9,
                   "the restarted plant's tube markers and joint_states")
    finally:
        connections.close()
        ros.close()
        plant.stop()
    process.send_signal(signal.SIGINT)
    assert process.wait(timeout=10) == 0
