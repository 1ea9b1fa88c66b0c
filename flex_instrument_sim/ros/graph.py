"""The plant's ROS graph from outside: isolated domains, a client node spun in the background,
the plant and the other commands as subprocesses. Used by the harness (`testing`), the demo and the
benchmarks."""

from __future__ import annotations

import itertools
import os
import signal
import subprocess
import sys
import threading
import time
from typing import Any, Callable, Generic, Optional, Sequence, TypeVar

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from ..core.process import PARENT_PID_ENV, HarnessTimeout, wait_until

T = TypeVar("T")

#: The environment variable that fixes the harness's ROS domain id (else one is derived from the pid).
DOMAIN_ENV = "FLEX_SIM_TEST_DOMAIN_ID"

RELIABLE = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.RELIABLE)
#: A MessageLog's subscription: reliable, and deep enough (100 s of an output at 100 Hz) that a client
#: whose thread a fast plant in its process leaves few turns still logs every message (from a queue
#: of 100 it lost a stream's 0.2 s at cruise speed).
LOGGED = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10_000, reliability=ReliabilityPolicy.RELIABLE)
LATCHED = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)


def _domain_block() -> tuple[int, int]:
    """The first ROS domain id this process may use and how many: 100 from $FLEX_SIM_TEST_DOMAIN_ID
    (else from 1), or under pytest-xdist its worker's share of them, so that two workers never
    meet in one domain."""
    base = int(os.environ.get(DOMAIN_ENV) or 1)
    worker = os.environ.get("PYTEST_XDIST_WORKER", "")       # gw0, gw1, ...
    workers = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1"))
    if not worker.startswith("gw") or workers <= 1:
        return base, 100
    size = 100 // workers
    return base + int(worker[2:]) % workers * size, size


def isolated_domain_id() -> int:
    """A ROS domain id for this test process: the first of its block if $FLEX_SIM_TEST_DOMAIN_ID
    is set, else one from the pid (in its block: 1..100, or this pytest-xdist worker's share)."""
    first, size = _domain_block()
    return first if os.environ.get(DOMAIN_ENV) else first + os.getpid() % size


def offset_domain_id(offset: int) -> int:
    """The domain id `offset` places after isolated_domain_id(), within this process's share."""
    first, size = _domain_block()
    return first + (isolated_domain_id() - first + offset) % size


_fresh = itertools.count(1)


def fresh_domain_id() -> int:
    """Another domain id than this process has used before (within its share): a graph started
    after another one ended cannot match the old one's endpoints that discovery has not
    forgotten yet."""
    return offset_domain_id(next(_fresh))


def isolate_ros_traffic(domain_id: int) -> dict[str, str]:
    """Set (and return) the environment that keeps this process's ROS traffic to itself."""
    env = {"ROS_DOMAIN_ID": str(domain_id), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    os.environ.update(env)
    return env


class MessageLog(Generic[T]):
    """Messages received on one topic, in order, with their arrival time (monotonic s) and the
    time the publisher sent them (the middleware's source timestamp, system clock s): the sender's
    pacing, whatever delays this process's executor adds."""

    def __init__(self, topic: str):
        self.topic = topic
        self.messages: list[T] = []
        self.arrivals_s: list[float] = []
        self.sent_s: list[float] = []
        self._changed = threading.Condition()

    def _add(self, message: T, info: dict) -> None:
        with self._changed:
            self.messages.append(message)
            self.arrivals_s.append(time.monotonic())
            self.sent_s.append(info["source_timestamp"] * 1e-9)
            self._changed.notify_all()

    def __len__(self) -> int:
        return len(self.messages)

    @property
    def last(self) -> Optional[T]:
        return self.messages[-1] if self.messages else None

    def wait_for(self, predicate: Callable[[T], bool] = lambda _: True, timeout_s: float = 10.0,
                 after: int = 0) -> T:
        """The first message (from index `after` on) that satisfies predicate."""
        deadline = time.monotonic() + timeout_s
        index = after
        with self._changed:
            while True:
                while index < len(self.messages):
                    if predicate(self.messages[index]):
                        return self.messages[index]
                    index += 1
                left = deadline - time.monotonic()
                if left <= 0.0:
                    raise HarnessTimeout(f"no matching message on {self.topic} within {timeout_s:g} s "
                                         f"({len(self.messages)} received, last: {self.last!r:.300})")
                self._changed.wait(left)

    def wait_for_count(self, count: int, timeout_s: float = 10.0) -> None:
        wait_until(lambda: len(self.messages) >= count, timeout_s, f"{count} messages on {self.topic}")


#: How long the client's executor waits for work before it looks whether it is closing, s.
SPIN_PERIOD_S = 0.05


class RosClient:
    """The test's side of the graph: a node in its own context, spun in a background thread."""

    def __init__(self, domain_id: int, namespace: str = "", name: str = "flex_plant_test_client"):
        self.namespace = namespace.rstrip("/")
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = Node(name, context=self.context)
        self._executor = SingleThreadedExecutor(context=self.context)
        self._executor.add_node(self.node)
        self._closing = threading.Event()
        self._spinner = threading.Thread(target=self._spin, name="test-client-executor", daemon=True)
        self._spinner.start()
        self._publishers: dict[str, Any] = {}

    def name(self, topic: str) -> str:
        """The topic's full name in the plant's namespace (absolute names are kept)."""
        return topic if topic.startswith("/") else f"{self.namespace}/{topic}"

    def subscribe(self, topic: str, message_type: type, qos: QoSProfile = LOGGED, wait_matched: bool = True,
                  timeout_s: float = 10.0, raw: bool = False) -> MessageLog:
        """Log every message on topic (raw: the serialized bytes, not deserialized); with
        wait_matched, return once a publisher is matched (so that nothing published from then on
        is missed)."""
        log: MessageLog = MessageLog(self.name(topic))
        subscription = self.node.create_subscription(message_type, self.name(topic), log._add, qos, raw=raw)
        if wait_matched:
            wait_until(lambda: subscription.get_publisher_count() > 0, timeout_s, f"a publisher matched on {log.topic}")
        return log

    def publisher(self, topic: str, message_type: type, qos: QoSProfile = RELIABLE, timeout_s: float = 10.0):
        """A publisher on topic that has been matched by at least one subscriber (discovery done)."""
        key = self.name(topic)
        if key not in self._publishers:
            publisher = self.node.create_publisher(message_type, key, qos)
            wait_until(lambda: publisher.get_subscription_count() > 0, timeout_s, f"a subscriber on {key}")
            self._publishers[key] = publisher
        return self._publishers[key]

    def publish(self, topic: str, message: Any) -> None:
        self.publisher(topic, type(message)).publish(message)

    def wait_for_publisher(self, topic: str, timeout_s: float = 10.0) -> None:
        key = self.name(topic)
        wait_until(lambda: self.node.count_publishers(key) > 0, timeout_s, f"a publisher on {key}")

    def call(self, service: str, service_type: type, request: Any, timeout_s: float = 10.0) -> Any:
        client = self.node.create_client(service_type, self.name(service))
        try:
            if not client.wait_for_service(timeout_sec=timeout_s):
                raise HarnessTimeout(f"service {self.name(service)} did not appear within {timeout_s:g} s")
            future = client.call_async(request)
            wait_until(future.done, timeout_s, f"the reply of {self.name(service)}")
            return future.result()
        finally:
            self.node.destroy_client(client)

    def set_parameters(self, node_name: str, values: dict[str, Any], timeout_s: float = 10.0) -> list:
        """Set parameters of another node; returns its SetParametersResult list."""
        from rcl_interfaces.srv import SetParameters

        request = SetParameters.Request(parameters=[Parameter(k, value=v).to_parameter_msg() for k, v in values.items()])
        return self.call(f"{node_name}/set_parameters", SetParameters, request, timeout_s).results

    def get_parameters(self, node_name: str, names: list[str], timeout_s: float = 10.0) -> dict[str, Any]:
        from rcl_interfaces.srv import GetParameters

        reply = self.call(f"{node_name}/get_parameters", GetParameters, GetParameters.Request(names=names), timeout_s)
        return {name: Parameter.from_parameter_msg(_named(name, value)).value for name, value in zip(names, reply.values)}

    def _spin(self) -> None:
        while not self._closing.is_set() and self.context.ok():
            self._executor.spin_once(timeout_sec=SPIN_PERIOD_S)

    def close(self) -> None:
        # The spinning stops before the executor is shut down: Executor.shutdown destroys its guard
        # condition, which a spin_once under way in the other thread may still trigger (InvalidHandle).
        self._closing.set()
        self._spinner.join(timeout=2.0)
        self._executor.shutdown(timeout_sec=2.0)
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def _named(name: str, value: Any):
    from rcl_interfaces.msg import Parameter as ParameterMsg

    return ParameterMsg(name=name, value=value)


def cli_command(*arguments: str) -> list[str]:
    """`flex-instrument-sim ARGUMENTS` run by this interpreter (as users run it)."""
    return [sys.executable, "-m", "flex_instrument_sim.apps.cli", *arguments]


def plant_command(parameters: dict[str, Any], namespace: str = "", ros_args: Sequence[str] = ()) -> list[str]:
    """The command line that starts the plant with these parameters."""
    command = cli_command("plant", "--ros-args", *ros_args)
    for key, value in parameters.items():
        text = str(value).lower() if isinstance(value, bool) else str(value)
        command += ["-p", f"{key}:={text}"]
    if namespace:
        command += ["-r", f"__ns:={namespace}"]
    return command


class SubprocessPlant:
    """The plant as a separate process (`flex-instrument-sim plant --ros-args ...`)."""

    def __init__(self, parameters: dict[str, Any], domain_id: int, namespace: str = "", ros_args: Sequence[str] = ()):
        env = {**os.environ, **isolate_ros_traffic(domain_id), PARENT_PID_ENV: str(os.getpid())}
        self.process = subprocess.Popen(plant_command(parameters, namespace, ros_args), env=env, stdout=subprocess.PIPE,
                                        stderr=subprocess.STDOUT, text=True)
        self.output = ""

    def stop(self, signum: int = signal.SIGINT, timeout_s: float = 10.0) -> int:
        """Signal the plant and wait for it; returns its exit code (output in self.output)."""
        if self.process.poll() is None:
            self.process.send_signal(signum)
        try:
            self.output, _ = self.process.communicate(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.output, _ = self.process.communicate()
            raise HarnessTimeout(f"the plant did not end within {timeout_s:g} s of signal {signum}") from None
        return self.process.returncode


