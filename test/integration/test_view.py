"""`flex-instrument-sim view` beside a plant, seen by clients of the Foxglove WebSocket protocol
written here from its specification (the `websockets` library, not the SDK the server uses):
server info, the plant's channels advertised with their ros2msg schemas, joint_states' CDR
payloads decoded (rosbags, with the advertised schema) to the plant's insertion as it moves, two
clients at once, a client that vanishes mid-stream, a plant that restarts, and the ROS
subscriptions that exist only while a client subscribes."""

from __future__ import annotations

from contextlib import ExitStack
from functools import lru_cache

import pytest
from rosbags.typesys import Stores, get_typestore, get_types_from_msg
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64

from flex_instrument_sim.apps.foxglove_client import FoxgloveClient, ViewProcess
from flex_instrument_sim.bag.schema import message_definition
from flex_instrument_sim.interface.table import port
from flex_instrument_sim.core.process import wait_until
from flex_instrument_sim.ros.graph import RosClient, SubprocessPlant, fresh_domain_id
from flex_instrument_sim.ros.view import viewed_ports

#: A quiet plant: realtime, sleeping between steps instead of spinning a core.
PLANT = {"spin_wait": False}


@lru_cache(maxsize=None)
def _typestore(schema: str, schema_name: str):
    store = get_typestore(Stores.EMPTY)
    store.register(get_types_from_msg(schema, schema_name))
    return store


def decoded(client: FoxgloveClient, topic: str, last: int = 0) -> list:
    """The topic's payloads (the last `last` of them if not 0) deserialized by rosbags from the
    schema the server advertised."""
    channel = client.channels[topic]
    store = _typestore(channel["schema"], channel["schemaName"])
    return [store.deserialize_cdr(data, channel["schemaName"]) for data in client.received.get(topic, [])[-last:]]


def _stamp(message) -> tuple[int, int]:
    return message.header.stamp.sec, message.header.stamp.nanosec


def _insertion_m(client: FoxgloveClient) -> float:
    """The insertion (m) in the last joint_states received."""
    return float(decoded(client, port("joint_states").full_topic(""), last=1)[0].position[0])


@pytest.fixture
def view():
    """`flex-instrument-sim view --port 0` in a fresh domain, stopped however the test ends."""
    started = ViewProcess(fresh_domain_id())
    try:
        yield started
    finally:
        if started.process.poll() is None:
            started.process.kill()
            started.process.wait()


def test_view_serves_the_plant_to_two_clients_survives_one_vanishing_and_follows_a_restart(view):
    process, url, domain = view.process, view.url, view.domain
    connections = ExitStack()
    first = FoxgloveClient(connections, url)  # before the plant: the server answers, with no channels yet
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

        second = FoxgloveClient(connections, url)
        second.wait(lambda: {joints, markers} <= set(second.channels), "advertisements to the second client")
        for client in (first, second):
            client.subscribe(joints, markers)
        for client in (first, second):  # the latched tube markers reach each client, the later one too
            client.wait(lambda c=client: c.count(markers) >= 1 and c.count(joints) >= 3, "tube markers and joint_states")
        assert len(decoded(second, markers)[-1].markers) >= 3  # centre line and walls
        assert ros.node.count_subscribers(joints) == 1
        plant_joints = ros.subscribe(joints, JointState)  # what the plant published, over ROS

        target_m = 0.01
        command = ros.publisher(port("position_cmd").full_topic(""), Float64)

        def commanded() -> bool:
            """Sent again until the plant moves: matched on this side, a reader may not yet know
            the writer (a command lost so beside a loaded machine's suite)."""
            command.publish(Float64(data=target_m))
            return bool(plant_joints.messages) and plant_joints.messages[-1].position[0] > 1e-5

        wait_until(commanded, 30.0, "the plant moving to the commanded insertion", poll_s=0.2)
        for client in (first, second):
            client.wait(lambda c=client: abs(_insertion_m(c) - target_m) < 1e-6,
                        f"joint_states decoded to the commanded insertion of {target_m} m")
            moving = [float(m.position[0]) for m in decoded(client, joints)]
            assert any(1e-4 < x < target_m - 1e-4 for x in moving)  # seen on the way, not only at rest
            assert all(b >= a - 1e-9 for a, b in zip(moving, moving[1:]))  # in order
            published = {_stamp(m): m.position[0] for m in plant_joints.messages}
            served = {_stamp(m): m.position[0] for m in decoded(client, joints)}
            both = published.keys() & served.keys()
            assert len(both) >= 20 and all(served[t] == published[t] for t in both)  # the same numbers, bit for bit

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
        first.wait(lambda: first.count(markers) > seen and abs(_insertion_m(first)) < 1e-9,
                   "the restarted plant's tube markers and joint_states")
    finally:
        connections.close()
        ros.close()
        plant.stop()
    assert view.stop() == 0


def test_the_viewed_topics_are_what_the_plant_writes_under_its_namespace():
    assert sorted(viewed_ports("/left")) == [
        "/clock", "/left/contact/forces", "/left/contact/markers", "/left/diagnostics", "/left/instrument/nodes",
        "/left/joint_states", "/left/proximal/wrench", "/left/tip/pose", "/left/tip/twist", "/left/tip/wrench",
        "/left/tube/markers", "/left/tube/wrench"]  # no commands, no /parameter_events
