"""Process helpers shared by the commands and the test harness (no ROS imports)."""

from __future__ import annotations

import os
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


#: Set by a program that starts the plant as its child (SubprocessPlant): that program's pid.
PARENT_PID_ENV = "FLEX_SIM_PARENT_PID"


def parent_gone() -> bool:
    """Whether the process named by $FLEX_SIM_PARENT_PID is no longer this one's parent (it
    ended, and this process was handed to another): a child plant then ends too rather than
    run on, spinning a core, after a benchmark or test that started it was killed."""
    given = os.environ.get(PARENT_PID_ENV)
    return bool(given) and os.getppid() != int(given)


class HarnessTimeout(AssertionError):
    """A wait that ran out; the message says what was waited for and what was seen."""


def wait_until(condition: Callable[[], bool], timeout_s: float, what: str, poll_s: float = 0.002) -> None:
    """Poll condition until it holds; HarnessTimeout naming `what` after timeout_s."""
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            raise HarnessTimeout(f"timed out after {timeout_s:g} s waiting for {what}")
        time.sleep(poll_s)
