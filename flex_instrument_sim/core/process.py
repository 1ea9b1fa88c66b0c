"""Process helpers shared by the commands and the test harness (no ROS imports)."""

from __future__ import annotations

import signal
import threading
import time
from typing import Callable, Sequence


def split_ros_args(argv: Sequence[str]) -> tuple[list[str], list[str]]:
    """(the command's own arguments, the ROS arguments from --ros-args on, for rclpy untouched)."""
    argv = list(argv)
    split = argv.index("--ros-args") if "--ros-args" in argv else len(argv)
    return argv[:split], argv[split:]


def stop_on_signals() -> threading.Event:
    """An event that SIGINT and SIGTERM set (instead of a KeyboardInterrupt traceback)."""
    stop = threading.Event()
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda *_: stop.set())
    return stop


class HarnessTimeout(AssertionError):
    """A wait that ran out; the message says what was waited for and what was seen."""


def wait_until(condition: Callable[[], bool], timeout_s: float, what: str, poll_s: float = 0.002) -> None:
    """Poll condition until it holds; HarnessTimeout naming `what` after timeout_s."""
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            raise HarnessTimeout(f"timed out after {timeout_s:g} s waiting for {what}")
        time.sleep(poll_s)
