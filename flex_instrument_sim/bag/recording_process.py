"""Recording from a real-time loop: the loop copies serialized messages into a shared-memory ring
(ring.py), and a writer process drains the ring into an McapFile (compressing the chunks, writing
the indexes and the summary), so that the loop never waits for the file and never shares its
interpreter with the writer.

    python -m flex_instrument_sim.bag.recording_process FD CAPACITY   (started by RecordingProcess)

The writer reads what to write (path, metadata, topics) as one JSON line on stdin and answers
`ready` (or `error ...`) on stdout. It then drains the ring every POLL_S until its stdin ends:
when the recorder closes it, or when the recording process dies (a SIGKILL too), so the file is
finished either way and the writer never outlives its parent for longer than the last drain. It
ignores SIGINT and SIGTERM (a terminal's Ctrl-C reaches the whole process group: the plant closes
the recording in order). At the end it adds a `flex_instrument_sim_recording` metadata record
with the messages written and dropped, and answers `done`.

When the ring is full the message is dropped and counted (`drop_when_full`, for realtime), or
the loop waits for room (for modes without a deadline).
"""

from __future__ import annotations

import dataclasses
import json
import os
import select
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import IO, Optional, Sequence, Union

from ..interface.qos import Qos
from .ring import RECORD, Counter, Ring
from .writer import McapFile, Topic

#: The metadata record written when the writer finishes.
RECORDING_METADATA_NAME = "flex_instrument_sim_recording"
#: How often the writer drains the ring, s.
POLL_S = 0.01
#: Records taken from the ring at once (their room is freed after each batch).
BATCH_RECORDS = 512
#: The writer runs at this niceness above its parent's: the loop and its controllers come first,
#: the ring absorbs the delay.
WRITER_NICENESS = 10
#: How long a loop waiting for room sleeps between looks, s.
ROOM_WAIT_S = 0.0005
#: How long close() waits for the writer to finish the file, s.
CLOSE_TIMEOUT_S = 60.0


class RecordingProcess:
    """An MCAP file written by a writer process from a ring of ring_bytes (see module doc);
    channel ids are the indexes of `topics`. ValueError if the writer cannot open the file."""

    def __init__(self, path: Union[str, Path], metadata: dict[str, dict[str, str]], topics: Sequence[Topic],
                 ring_bytes: int, drop_when_full: bool = True):
        self.path = Path(path)
        self.drop_when_full = drop_when_full
        self.closed = False
        self.ring = Ring.create(ring_bytes)
        self.process = subprocess.Popen([sys.executable, "-m", __name__, str(self.ring.fd), str(ring_bytes)],
                                        stdin=subprocess.PIPE, stdout=subprocess.PIPE, pass_fds=(self.ring.fd,),
                                        text=True)
        spec = {"path": str(self.path), "metadata": metadata,
                "topics": [dataclasses.asdict(topic) for topic in topics]}
        self.process.stdin.write(json.dumps(spec) + "\n")
        self.process.stdin.flush()
        answer = self.process.stdout.readline().strip()
        if answer != "ready":
            self.process.stdin.close()
            self.process.wait()
            self.ring.close()
            raise ValueError(f"cannot record to {self.path}: {answer.removeprefix('error ') or 'the writer process ended'}")

    @property
    def pid(self) -> int:
        return self.process.pid

    @property
    def running(self) -> bool:
        """Whether the writer process is still there to drain the ring."""
        return self.process.poll() is None

    @property
    def messages_written(self) -> int:
        return self._final[Counter.WRITTEN] if self.closed else self.ring.count(Counter.WRITTEN)

    @property
    def messages_dropped(self) -> int:
        return self._final[Counter.DROPPED] if self.closed else self.ring.count(Counter.DROPPED)

    def write(self, channel_id: int, time_ns: int, data: bytes) -> None:
        """Copy one serialized message into the ring (time in ns). A message larger than the whole
        ring is dropped and counted like one that finds it full."""
        if RECORD.size + len(data) > self.ring.capacity:
            self.ring.count_drop()
            return
        if not self.drop_when_full:
            while not self.ring.has_room(len(data)) and self.process.poll() is None:
                time.sleep(ROOM_WAIT_S)
        self.ring.put(channel_id, time_ns, data)

    def close(self) -> None:
        """End the writer's input; it drains the ring and finishes the file. RuntimeError if it
        failed, or is not done within CLOSE_TIMEOUT_S (it then finishes on its own)."""
        if self.closed:
            return
        self.process.stdin.close()
        try:
            self.process.wait(CLOSE_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            raise RuntimeError(f"the writer of {self.path} (pid {self.pid}) was not done within "
                               f"{CLOSE_TIMEOUT_S:g} s; it finishes the file on its own") from None
        answer = self.process.stdout.read().strip()
        self.process.stdout.close()
        self._final = {counter: self.ring.count(counter) for counter in Counter}
        self.closed = True
        self.ring.close()
        if self.process.returncode != 0 or answer != "done":
            raise RuntimeError(f"writing {self.path} failed: {answer.removeprefix('error ') or 'the writer process ended'} "
                               f"(exit code {self.process.returncode})")


def _topic(values: dict) -> Topic:
    return Topic(values["name"], values["type_name"], tuple(Qos(**q) for q in values["qos"]), values["type_hash"])


def drain(ring: Ring, file: McapFile, channel_ids: Sequence[int], until_closed: IO) -> None:
    """Write what the ring holds every POLL_S until until_closed is readable (its end: the
    producer closed it or died), then what is left."""
    while True:
        ended = bool(select.select([until_closed], [], [], POLL_S)[0])
        while records := ring.take(BATCH_RECORDS):
            for channel, time_ns, data in records:
                file.add_message(channel_ids[channel], time_ns, data)
            ring.count_written(len(records))
        if ended:
            return


def _answer(line: str) -> None:
    """One line to the recorder; nobody to tell if it is gone."""
    try:
        os.write(sys.stdout.fileno(), f"{line}\n".encode())
    except BrokenPipeError:
        pass


def main(argv: Optional[Sequence[str]] = None) -> int:
    fd, capacity = (int(a) for a in (sys.argv[1:] if argv is None else argv))
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, signal.SIG_IGN)
    os.nice(WRITER_NICENESS)
    ring = Ring.attach(fd, capacity)
    try:
        spec = json.loads(sys.stdin.readline())
        file = McapFile(spec["path"], spec["metadata"])
        channel_ids = [file.add_topic(_topic(t)) for t in spec["topics"]]
    except Exception as error:  # told to the parent, which raises it
        _answer(f"error {type(error).__name__}: {error}")
        return 1
    _answer("ready")
    try:
        drain(ring, file, channel_ids, sys.stdin)
        file.add_metadata(RECORDING_METADATA_NAME, {"messages_written": str(ring.count(Counter.WRITTEN)),
                                                    "messages_dropped": str(ring.count(Counter.DROPPED))})
        file.finish()
    except Exception as error:
        _answer(f"error {type(error).__name__}: {error}")
        return 1
    _answer("done")
    return 0


if __name__ == "__main__":
    sys.exit(main())
