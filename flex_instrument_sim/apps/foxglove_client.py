"""A client of the Foxglove WebSocket protocol, written from its specification
(github.com/foxglove/ws-protocol, docs/spec.md) on the `websockets` library, not with the SDK that
`view` serves with: what the view's tests and the bench's view part connect with. And `view` as a
subprocess beside a plant."""

from __future__ import annotations

import itertools
import json
import os
import re
import signal
import struct
import subprocess
import threading
import time
from contextlib import ExitStack
from typing import Callable, Optional

from websockets.sync.client import ClientConnection, connect

from ..ros.graph import cli_command, isolate_ros_traffic

#: The subprotocol foxglove-sdk 0.30's server speaks (the specification's foxglove.websocket.v1, renamed).
SUBPROTOCOL = "foxglove.sdk.v1"
#: The binary opcode of Message Data: then uint32 subscription id, uint64 receive time (ns), payload.
MESSAGE_DATA = 0x01
_MESSAGE_HEADER = struct.Struct("<BIQ")
_UNKNOWN_CHANNEL = re.compile(r"Unknown channel ID: (\d+)")
TIMEOUT_S = 60.0


class FoxgloveClient:
    """The server's info and channels as they are advertised, and its subscriptions' message
    payloads by topic (keep=False: only counted). It reads while `wait` or `read_until` runs; its
    queue is unbounded, because a client that stops reading is one the server drops."""

    def __init__(self, connections: ExitStack, url: str, keep: bool = True):
        self.socket: ClientConnection = connections.enter_context(
            connect(url, subprotocols=[SUBPROTOCOL], open_timeout=TIMEOUT_S, max_queue=None))
        self.keep = keep
        self.server_info: Optional[dict] = None
        self.channels: dict[str, dict] = {}         # topic -> its advertisement
        self.received: dict[str, list[bytes]] = {}  # topic -> payloads, in order (keep)
        self.counts: dict[str, int] = {}            # topic -> messages received
        self._subscriptions: dict[int, str] = {}    # subscription id -> topic
        self._ids = itertools.count(1)

    def _receive(self, timeout_s: float) -> None:
        frame = self.socket.recv(timeout=timeout_s)
        if isinstance(frame, bytes):
            opcode, subscription, _receive_ns = _MESSAGE_HEADER.unpack_from(frame)
            if opcode != MESSAGE_DATA:
                return
            topic = self._subscriptions[subscription]
            self.counts[topic] = self.counts.get(topic, 0) + 1
            if self.keep:
                self.received.setdefault(topic, []).append(frame[_MESSAGE_HEADER.size:])
            return
        message = json.loads(frame)
        if message["op"] == "serverInfo":
            self.server_info = message
        elif message["op"] == "advertise":
            self.channels.update({channel["topic"]: channel for channel in message["channels"]})
        elif message["op"] == "unadvertise":
            gone = set(message["channelIds"])
            self.channels = {topic: c for topic, c in self.channels.items() if c["id"] not in gone}
        elif message["op"] == "status" and (unknown := _UNKNOWN_CHANNEL.fullmatch(message["message"])):
            # A subscription sent at once after the advertisement can reach the SDK's server before
            # the channel is in its table for this client (it says so in a status): sent again.
            channel_id = int(unknown.group(1))
            again = [{"id": i, "channelId": channel_id} for i, topic in self._subscriptions.items()
                     if self.channels.get(topic, {}).get("id") == channel_id]
            self.socket.send(json.dumps({"op": "subscribe", "subscriptions": again}))

    def wait(self, condition: Callable[[], bool], what: str, timeout_s: float = TIMEOUT_S) -> None:
        """Read until condition holds; AssertionError naming `what` after timeout_s."""
        deadline = time.monotonic() + timeout_s
        while not condition():
            left = deadline - time.monotonic()
            if left <= 0:
                raise AssertionError(f"no {what} within {timeout_s:g} s (channels: {sorted(self.channels)}, "
                                     f"received: {self.counts})")
            try:
                self._receive(left)
            except TimeoutError:
                pass

    def read_until(self, stop: threading.Event) -> None:
        """Read (and count) until stop is set."""
        while not stop.is_set():
            try:
                self._receive(0.1)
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
        return self.counts.get(topic, 0)


class ViewProcess:
    """`flex-instrument-sim view --port 0` in ROS domain `domain`: its process and URL."""

    def __init__(self, domain: int, *arguments: str):
        self.domain = domain
        env = {**os.environ, **isolate_ros_traffic(domain)}
        self.process = subprocess.Popen(cli_command("view", "--port", "0", *arguments), env=env,
                                        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        printed = []
        for line in self.process.stdout:  # its log lines (topics it found) may come first
            printed.append(line)
            found = re.search(r"ws://[\d.]+:\d+", line)
            if found:
                break
        else:
            self.process.wait()
            raise AssertionError(f"view printed no URL (exit code {self.process.returncode}): {''.join(printed)}")
        self.url = found.group(0)
        self.output = ""
        self._printed = printed
        # read on, so that a full pipe never blocks its logging
        self._drain = threading.Thread(target=lambda: printed.extend(self.process.stdout), daemon=True)
        self._drain.start()

    def cpu_s(self) -> float:
        """CPU seconds (user and system) the view has used so far (/proc/PID/stat)."""
        with open(f"/proc/{self.process.pid}/stat") as stat:
            fields = stat.read().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")

    def stop(self, timeout_s: float = 10.0) -> int:
        """SIGINT, then its exit code (killed after timeout_s: AssertionError)."""
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGINT)
        try:
            self.process.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait()
            raise AssertionError(f"view did not end within {timeout_s:g} s of SIGINT") from None
        finally:
            self._drain.join(timeout=5.0)
            self.output = "".join(self._printed)
        return self.process.returncode
