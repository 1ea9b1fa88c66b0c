"""Recording from a real-time loop: the loop copies serialized messages into a shared-memory ring
(ring.py), and a writer process drains the ring into an McapFile (compressing the chunks, writing
the indexes and the summary), so that the loop never waits for the file and never shares its
interpreter with the writer.

    python -m flex_instrument_sim.bag.recording_process FD CAPACITY   (started by RecordingProcess)

The writer reads what to write (path, metadata, topics) as one JSON line on stdin and answers
`ready` (or `error ...`) on stdout. It then drains the ring every POLL_S until its stdin ends:
when the recorder closes it, or when the recording process dies (a SIGKILL too), so the file is
finished either way and the writer never outlives its parent for longer than the last drain.
Beside a realtime loop it runs at SCHED_IDLE, so that it never preempts the loop. While it catches
up with a ring filled beyond CATCH_UP_FILL it runs, beside a loop under SCHED_FIFO, at SCHED_FIFO
CATCH_UP_PRIORITY (below the loop, above everything at the normal policy), moved there by the
recorder's side as the ring crosses that fill, since a SCHED_IDLE writer on a busy machine does not
run to see it; beside a loop at the normal policy, or where the OS refuses that, at the normal
policy, niceness WRITER_NICENESS, when it sees the fill itself. Beside a loop that waits for room (the
other time modes) it runs at the normal policy, since its pace is then the loop's. Once the plant
has closed it, at niceness 0 (where permitted), so that a stopped plant's file is finished promptly
on a busy machine. It ignores SIGINT and SIGTERM (a terminal's Ctrl-C reaches the whole process
group: the plant closes the recording in order). At the end it adds a
`flex_instrument_sim_recording` metadata record with the messages written and dropped, and answers
`done`.

A step's fixed-shape outputs go into the ring as one record, the StepOutput's bytes
(interface/step_record.py) on channel OUTPUTS_CHANNEL, and the writer serializes each output from
it: the loop then pays a few microseconds per step for recording, not the serializing of every
output. When the ring is full the record is dropped and its messages counted (`drop_when_full`,
for realtime), or the loop waits for room (for modes without a deadline).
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
from ..interface.step_record import StepRecord
from ..interface.table import OutputEncoder, Port, model_ports
from .ring import RECORD, Counter, Ring
from .writer import McapFile, Topic

#: The metadata record written when the writer finishes.
RECORDING_METADATA_NAME = "flex_instrument_sim_recording"
#: How often the writer drains the ring, s: short turns, so that a turn that lands on the loop's
#: core delays it little.
POLL_S = 0.002
#: Records taken from the ring at once (their room is freed after each batch).
BATCH_RECORDS = 512
#: A writer that finds the ring fuller than this share leaves SCHED_IDLE until it has emptied it.
CATCH_UP_FILL = 0.25
#: The writer's niceness while it catches up (and finishes the file).
WRITER_NICENESS = 5
#: How long a loop waiting for room sleeps between looks, s.
ROOM_WAIT_S = 0.0005
#: How long close() waits for the writer to finish the file, s.
CLOSE_TIMEOUT_S = 60.0
#: The ring channel of a step's outputs (StepRecord bytes), serialized by the writer.
OUTPUTS_CHANNEL = (1 << 32) - 1


@dataclasses.dataclass(frozen=True)
class Outputs:
    """What the writer serializes from a step's outputs: the plant's node count, the StepRecord
    layout, each output port with its channel (an index of the topics), and the plant's bending
    joints (core.plant.bend_joints)."""

    n_nodes: int
    record: StepRecord
    channels: tuple[tuple[Port, int], ...]
    bend: tuple[str, ...] = ()

    def to_json(self) -> dict:
        return {"n_nodes": self.n_nodes, "record": self.record.to_json(),
                "channels": [[p.name, channel] for p, channel in self.channels], "bend": list(self.bend)}

    @classmethod
    def from_json(cls, data: dict) -> "Outputs":
        record, bend = StepRecord.from_json(data["record"]), tuple(data["bend"])
        by_name = {p.name: p for p in model_ports(record.spatial, bend)}
        return cls(data["n_nodes"], record, tuple((by_name[name], channel) for name, channel in data["channels"]), bend)


class RecordingProcess:
    """An MCAP file written by a writer process from a ring of ring_bytes (see module doc);
    channel ids are the indexes of `topics`; `outputs`: how write_outputs' records are serialized.
    ValueError if the writer cannot open the file."""

    def __init__(self, path: Union[str, Path], metadata: dict[str, dict[str, str]], topics: Sequence[Topic],
                 ring_bytes: int, drop_when_full: bool = True, outputs: Optional[Outputs] = None):
        self.path = Path(path)
        self.drop_when_full = drop_when_full
        self.outputs = outputs
        self.closed = False
        self.ring = Ring.create(ring_bytes)
        self._catch_up_bytes = CATCH_UP_FILL * ring_bytes
        self._over_catch_up = False  # the ring fuller than CATCH_UP_FILL at the last write
        self._may_promote = drop_when_full  # until the OS refuses it
        self.process = subprocess.Popen([sys.executable, "-m", __name__, str(self.ring.fd), str(ring_bytes)],
                                        stdin=subprocess.PIPE, stdout=subprocess.PIPE, pass_fds=(self.ring.fd,),
                                        text=True)
        spec = {"path": str(self.path), "metadata": metadata, "yield_to_the_loop": drop_when_full,
                "topics": [dataclasses.asdict(topic) for topic in topics],
                "outputs": None if outputs is None else outputs.to_json()}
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

    def write(self, channel_id: int, time_ns: int, data: bytes, messages: int = 1) -> None:
        """Copy one serialized message (or a record of `messages`) into the ring (time in ns). A
        record larger than the whole ring is dropped and counted like one that finds it full."""
        if RECORD.size + len(data) > self.ring.capacity:
            self.ring.count_drop(messages)
            return
        if not self.drop_when_full:
            while not self.ring.has_room(len(data)) and self.process.poll() is None:
                time.sleep(ROOM_WAIT_S)
        self.ring.put(channel_id, time_ns, data, messages)
        if self._may_promote:
            over = self.ring.used() > self._catch_up_bytes
            if over and not self._over_catch_up:
                self._promote_writer()
            self._over_catch_up = over

    def _promote_writer(self) -> None:
        """The writer to catch up at SCHED_FIFO (catch_up) from this side, where the calling
        thread, the loop, is under SCHED_FIFO: a SCHED_IDLE writer beside a CPU-bound process does
        not run at all, not even to see its ring filling (the soak beside one such process dropped
        5967 messages in its first second; catching up at the normal policy and niceness
        WRITER_NICENESS, it still dropped 31 790 beside three). It goes back to SCHED_IDLE itself
        once it has emptied the ring. Beside a loop at the normal policy the writer's own catch-up
        is all there is: moved up from here it took that loop's core (8.8 % deadline misses in
        `bench --ros`'s realtime_recording_normal, against about 1 % and dropped messages without);
        likewise where the OS refuses (CAP_SYS_NICE)."""
        if os.sched_getscheduler(0) != os.SCHED_FIFO:
            return
        if not catch_up(self.pid, real_time=True) and self.running:
            self._may_promote = False

    def write_outputs(self, time_ns: int, data: bytes) -> None:
        """A step's outputs as StepRecord bytes (the writer serializes each output port)."""
        self.write(OUTPUTS_CHANNEL, time_ns, data, len(self.outputs.channels))

    def close(self) -> None:
        """End the writer's input; it drains the ring and finishes the file. RuntimeError if it
        failed, or is not done within CLOSE_TIMEOUT_S (it then finishes on its own)."""
        if self.closed:
            return
        finish_promptly(self.pid)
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


class _Expander:
    """Writes the ring's records to the file: a serialized message as it is, a step's outputs
    as each output port's message."""

    def __init__(self, file: McapFile, channel_ids: Sequence[int], outputs: Optional[Outputs]):
        self._file, self._ids, self._outputs = file, channel_ids, outputs
        self._encoder = None if outputs is None else OutputEncoder(outputs.n_nodes, outputs.record.spatial, outputs.bend)

    def write(self, channel: int, time_ns: int, data: bytes) -> int:
        """Returns the messages written."""
        if channel != OUTPUTS_CHANNEL:
            self._file.add_message(self._ids[channel], time_ns, data)
            return 1
        out = self._outputs.record.unpack(data)
        for output, index in self._outputs.channels:
            self._file.add_message(self._ids[index], time_ns, self._encoder.encode(output, out))
        return len(self._outputs.channels)


#: The writer's SCHED_FIFO priority while it catches up beside a loop under SCHED_FIFO, where the OS
#: permits: below the loop's (which preempts it), above every process at the normal policy (a busy
#: machine's CPU-bound processes, the controllers), so that a ring filled on an oversubscribed
#: machine is emptied.
CATCH_UP_PRIORITY = 1


def catch_up(pid: int = 0, real_time: bool = False) -> bool:
    """The writer (pid; 0: this process) to catch up: if real_time (the loop is under SCHED_FIFO)
    SCHED_FIFO at CATCH_UP_PRIORITY, else or where the OS refuses that, the normal policy at its
    niceness. False if the OS refuses both (it stays where it is) or the process is gone."""
    for policy, priority in ((os.SCHED_FIFO, CATCH_UP_PRIORITY), (os.SCHED_OTHER, 0))[0 if real_time else 1:]:
        try:
            os.sched_setscheduler(pid, policy, os.sched_param(priority))
            return True
        except PermissionError:
            continue
        except ProcessLookupError:
            return False
    return False


def _catch_up(urgent: bool) -> None:
    """SCHED_IDLE (the loop and everything else first), or, urgent, the normal policy (kept at
    SCHED_FIFO where the recorder's side has put it there)."""
    if not urgent:
        os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))
    elif os.sched_getscheduler(0) != os.SCHED_FIFO:
        catch_up()


def finish_promptly(pid: int = 0) -> None:
    """Once the producer has ended: the writer (pid; 0: this process) at the normal policy and
    niceness 0 where the OS permits (leaving SCHED_IDLE and lowering a niceness need CAP_SYS_NICE
    or an RLIMIT_NICE), since the one who waits for the file now is the user who stopped the
    plant. On a busy machine a SCHED_IDLE writer would not even run to see the end for seconds."""
    try:
        os.sched_setscheduler(pid, os.SCHED_OTHER, os.sched_param(0))
        os.setpriority(os.PRIO_PROCESS, pid, 0)
    except (PermissionError, ProcessLookupError):
        pass


def drain(ring: Ring, expander: _Expander, until_closed: IO, yield_to_the_loop: bool = True) -> None:
    """Write what the ring holds every POLL_S until until_closed is readable (its end: the
    producer closed it or died), then what is left. Yielding to a realtime loop, it writes at
    SCHED_IDLE and at the normal policy while catching up (from a ring fuller than CATCH_UP_FILL
    until it is empty); else (a loop that waits for room, which the writer's pace bounds) at the
    normal policy throughout. After the end at niceness 0 where permitted (finish_promptly)."""
    urgent = False
    while True:
        ended = bool(select.select([until_closed], [], [], POLL_S)[0])
        if ended:
            finish_promptly()
        elif yield_to_the_loop:
            catching_up = ring.used() > CATCH_UP_FILL * ring.capacity or (urgent and ring.used() > 0)
            if catching_up != urgent:
                _catch_up(urgent := catching_up)
        while records := ring.take(BATCH_RECORDS):
            ring.count_written(sum(expander.write(*record) for record in records))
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
    ring = Ring.attach(fd, capacity)
    try:
        spec = json.loads(sys.stdin.readline())
        if spec["yield_to_the_loop"]:
            # A realtime loop and its controllers come first (a SCHED_IDLE task never preempts
            # them); the ring absorbs the writer's waits.
            os.nice(WRITER_NICENESS)
            _catch_up(False)
        file = McapFile(spec["path"], spec["metadata"])
        channel_ids = [file.add_topic(_topic(t)) for t in spec["topics"]]
        outputs = None if spec["outputs"] is None else Outputs.from_json(spec["outputs"])
    except Exception as error:  # told to the parent, which raises it
        _answer(f"error {type(error).__name__}: {error}")
        return 1
    _answer("ready")
    try:
        drain(ring, _Expander(file, channel_ids, outputs), sys.stdin, spec["yield_to_the_loop"])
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
