"""A launch-free harness for testing controllers against the plant with plain pytest and rclpy.

    from flex_instrument_sim.testing import plant_session

    def test_my_controller_reaches_10_mm():
        with plant_session({"time_mode": "fast"}) as session:
            joints = session.client.subscribe("joint_states", JointState)
            session.client.publish("insertion/position_cmd", Float64(data=0.01))
            joints.wait_for(lambda m: abs(m.position[0] - 0.01) < 1e-6, timeout_s=10.0)

Every session gets its own ROS domain id and localhost-only discovery, so parallel runs and other
ROS graphs on the machine do not see each other. The plant runs in-process (its own rclpy context
and executor thread; `session.plant` is the node) or as a subprocess (`in_process=False`, exactly
what users run). Teardown always happens, also when the test fails. Waiting is on conditions
(matched endpoints, received messages), never on fixed sleeps.
"""

from __future__ import annotations

import itertools
import time
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any, Iterator, Optional, Sequence

import rclpy
from rclpy.context import Context
from rclpy.parameter import Parameter

from .core.process import HarnessTimeout, wait_until
from .interface.table import port
from .ros.graph import (
    DOMAIN_ENV, LATCHED, RELIABLE, MessageLog, RosClient, SubprocessPlant, isolate_ros_traffic, isolated_domain_id,
    offset_domain_id,
)

__all__ = [
    "DOMAIN_ENV", "LATCHED", "RELIABLE", "HarnessTimeout", "InProcessPlant", "MessageLog", "PlantSession",
    "RosClient", "SubprocessPlant", "isolate_ros_traffic", "isolated_domain_id", "offset_domain_id",
    "plant_session", "wait_until",
]

_sessions = itertools.count()


class InProcessPlant:
    """The plant node in this process: its own context; its loop thread does the rest."""

    def __init__(self, parameters: dict[str, Any], domain_id: int, namespace: str = ""):
        from .ros.plant_node import PlantNode

        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        try:
            self.node = PlantNode(context=self.context, namespace=namespace or "",
                                  parameter_overrides=[Parameter(k, value=v) for k, v in parameters.items()])
        except Exception:
            rclpy.try_shutdown(context=self.context)
            raise
        self.node.start()  # the node's loop thread also serves its services and parameters

    def stop(self) -> None:
        self.node.close()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


#: How long PlantSession.command waits for the plant to take a command before sending it again, s.
COMMAND_RESEND_S = 0.5


@dataclass
class PlantSession:
    """A running plant and the test's client in one isolated domain."""

    client: RosClient
    plant: Any  # InProcessPlant or SubprocessPlant
    domain_id: int

    @property
    def node(self):
        """The plant node (in-process sessions only)."""
        return self.plant.node

    def wait_for_listeners(self, output: str, count: int, timeout_s: float = 10.0) -> None:
        """Wait until the plant's publisher of an output (a port name: "joint_states", "clock", ...)
        has matched count subscriptions (in-process sessions only). A lockstep controller waits
        for this before its first command: what the plant publishes before its side has matched
        the controller's subscription never reaches it, and the plant then waits lockstep_timeout
        for an answer."""
        publisher = self.node.output_publishers[output]
        wait_until(lambda: publisher.get_subscription_count() >= count, timeout_s,
                   f"{count} subscriptions matched by the plant's {output} publisher")

    def command(self, topic: str, message: Any, timeout_s: float = 10.0) -> None:
        """Publish one message on a command topic of an in-process plant once the plant's own
        subscription has matched the publisher (a best-effort subscription drops what arrives
        before it has, although the publisher's side already counts it: `client.publish` waits
        for that side only, enough for a stream, not for a single command), and again every
        COMMAND_RESEND_S until the plant has taken it (accepted or refused, also as disabled): best effort may
        also lose it on a busy machine."""
        publisher = self.client.publisher(topic, type(message), timeout_s=timeout_s)
        subscription = next(sub for sub, command in self.node.command_subscriptions if command.topic == topic)
        wait_until(lambda: subscription.get_publisher_count() > 0, timeout_s, f"the plant's subscription on {topic}")
        loop = self.node.loop

        def taken() -> int:
            return loop.accepted_commands + loop.refused_commands + loop.disabled_refusals

        before, give_up_s = taken(), time.monotonic() + timeout_s
        while True:
            publisher.publish(message)
            try:
                wait_until(lambda: taken() > before, min(COMMAND_RESEND_S, max(give_up_s - time.monotonic(), 0.0)),
                           f"the plant taking the command on {topic}")
                return
            except HarnessTimeout:
                if time.monotonic() >= give_up_s:
                    raise


@contextmanager
def plant_session(parameters: Optional[dict[str, Any]] = None, namespace: str = "", in_process: bool = True,
                  domain_id: Optional[int] = None, startup_timeout_s: float = 60.0,
                  ros_args: Sequence[str] = ()) -> Iterator[PlantSession]:
    """Start the plant (parameters as for `--ros-args -p`; a subprocess also takes further ROS
    arguments such as `--params-file F`), wait until its outputs are discovered, yield the session,
    and tear everything down however the test ends."""
    domain = isolated_domain_id() if domain_id is None else domain_id
    isolate_ros_traffic(domain)
    parameters = dict(parameters or {})
    if in_process:
        if ros_args:
            raise ValueError("ros_args are for a subprocess plant (in_process=False)")
        plant = InProcessPlant(parameters, domain, namespace)
    else:
        plant = SubprocessPlant(parameters, domain, namespace, ros_args)
    client = None
    try:
        client = RosClient(domain, namespace, name=f"flex_plant_test_client_{next(_sessions)}")
        client.wait_for_publisher(port("joint_states").topic, startup_timeout_s)
        yield PlantSession(client, plant, domain)
    finally:
        if client is not None:
            client.close()
        plant.stop()
