"""The shared-memory ring and the writer process that drains it (no ROS)."""

import os
import struct

import pytest

from flex_instrument_sim.bag.reader import open_recording
from flex_instrument_sim.bag.recording_process import RECORDING_METADATA_NAME, RecordingProcess
from flex_instrument_sim.bag.ring import RECORD, Counter, RecordTooLarge, Ring
from flex_instrument_sim.bag.writer import Topic


@pytest.fixture
def ring():
    made = Ring.create(100)
    yield made
    made.close()


def test_records_come_out_in_order_across_the_wraparound(ring):
    # 16-byte headers + 20-byte payloads = 36 bytes: the third record of each round wraps around
    # the 100-byte end at a different place every round.
    sent = []
    for n in range(40):
        record = (n % 3, 1_000_000 * n - 5, bytes([n]) * 20)
        assert ring.put(*record)
        sent.append(record)
        if n % 2 == 1:
            assert ring.take() == sent[-2:]
    assert ring.count(Counter.PUT) == ring.count(Counter.TAKEN) == 40 * 36
    assert ring.count(Counter.DROPPED) == 0


def test_a_full_ring_drops_and_counts_and_takes_again_once_emptied(ring):
    assert ring.put(1, 1, b"a" * 30) and ring.put(2, 2, b"b" * 30)   # 2 x 46 of 100 bytes
    assert not ring.has_room(0)                                       # a bare header is 16 of 8 free
    assert not ring.put(3, 3, b"c" * 30)
    assert not ring.put(4, 4, b"")
    assert ring.count(Counter.DROPPED) == 2
    assert ring.take(limit=1) == [(1, 1, b"a" * 30)]
    assert ring.put(5, 5, b"e" * 30)                                  # wraps around the end
    assert ring.take() == [(2, 2, b"b" * 30), (5, 5, b"e" * 30)]


def test_a_record_larger_than_the_ring_is_refused_naming_the_sizes(ring):
    with pytest.raises(RecordTooLarge, match="a message of 85 bytes .* cannot fit in a ring of 100 bytes"):
        ring.put(0, 0, b"x" * 85)
    assert ring.put(0, 0, b"x" * 84)                                  # exactly the ring


def test_another_process_sees_the_records_through_the_descriptor(ring):
    consumer = Ring.attach(ring.fd, ring.capacity)
    ring.put(7, -3, b"hello")
    assert consumer.take() == [(7, -3, b"hello")]
    assert ring.has_room(ring.capacity - RECORD.size)                 # its room is free for the producer


def _float64(value: float) -> bytes:
    return b"\x00\x01\x00\x00" + struct.pack("<d", value)


def test_the_writer_process_writes_every_message_and_counts_the_drops_in_the_file(tmp_path):
    path = tmp_path / "ring.mcap"
    topics = [Topic("/a", "std_msgs/msg/Float64"), Topic("/b", "std_msgs/msg/Float64")]
    # 1000 bytes hold 35 records of 28 bytes: writing 5000 at once drops most of them.
    writer = RecordingProcess(path, {"flex_instrument_sim": {"k": "v"}}, topics, 1000)
    assert os.sched_getscheduler(writer.pid) == os.SCHED_IDLE     # until the ring fills
    for n in range(5000):
        writer.write(n % 2, 1000 * n, _float64(n))
    writer.write(0, 0, b"z" * 1000)                                    # larger than the ring: dropped too
    writer.close()
    assert writer.messages_dropped > 0 and writer.messages_written + writer.messages_dropped == 5001
    recording = open_recording(path)
    assert sum(recording.counts.values()) == writer.messages_written
    assert recording.metadata[RECORDING_METADATA_NAME] == {"messages_written": str(writer.messages_written),
                                                          "messages_dropped": str(writer.messages_dropped)}
    assert recording.metadata["flex_instrument_sim"] == {"k": "v"}
    times, payloads = recording.payloads("/a")
    assert all(payload == _float64(round(t * 1e6)) for t, payload in zip(times, payloads))


@pytest.mark.parametrize("loop_policy, catching_up", [(os.SCHED_FIFO, os.SCHED_FIFO), (os.SCHED_OTHER, os.SCHED_IDLE)])
def test_the_recorder_moves_a_stalled_writer_to_catch_up_as_the_ring_crosses_its_catch_up_fill(
        tmp_path, loop_policy, catching_up):
    """A SCHED_IDLE writer on a busy machine does not run to see its ring filling (here: stopped):
    the recorder's side moves it to catch up once the ring is fuller than CATCH_UP_FILL, at
    SCHED_FIFO 1 (below the loop, above every normal process) where the writing thread, the loop,
    is under SCHED_FIFO; beside a loop at the normal policy it is left to catch up by itself (moved
    up from there it would take that loop's core); the writer, running again, empties the ring and
    is at SCHED_IDLE after."""
    import signal
    import threading
    import time

    from flex_instrument_sim.bag.recording_process import CATCH_UP_FILL

    if os.geteuid() != 0:
        pytest.skip("SCHED_FIFO and leaving SCHED_IDLE for another process need CAP_SYS_NICE (root here)")
    writer = RecordingProcess(tmp_path / "stalled.mcap", {}, [Topic("/a", "std_msgs/msg/Float64")], 10_000)
    record = RECORD.size + len(_float64(0.0))
    below = int(CATCH_UP_FILL * 10_000) // record
    seen = []

    def loop() -> None:  # the plant's loop thread, under its policy
        os.sched_setscheduler(0, loop_policy, os.sched_param(10 if loop_policy == os.SCHED_FIFO else 0))
        for n in range(below):
            writer.write(0, n, _float64(n))
        seen.append(os.sched_getscheduler(writer.pid))  # at the fill, not over it
        writer.write(0, below, _float64(below))
        seen.append(os.sched_getscheduler(writer.pid))

    os.kill(writer.pid, signal.SIGSTOP)
    try:
        thread = threading.Thread(target=loop)
        thread.start()
        thread.join()
    finally:
        os.kill(writer.pid, signal.SIGCONT)
    assert seen == [os.SCHED_IDLE, catching_up]
    deadline = time.monotonic() + 10.0
    while (writer.ring.used() or os.sched_getscheduler(writer.pid) != os.SCHED_IDLE) and time.monotonic() < deadline:
        time.sleep(0.01)
    assert writer.ring.used() == 0 and os.sched_getscheduler(writer.pid) == os.SCHED_IDLE
    writer.close()
    assert (writer.messages_written, writer.messages_dropped) == (below + 1, 0)


def test_a_writer_that_waits_for_room_loses_nothing(tmp_path):
    path = tmp_path / "waited.mcap"
    writer = RecordingProcess(path, {}, [Topic("/a", "std_msgs/msg/Float64")], 1000, drop_when_full=False)
    for n in range(3000):
        writer.write(0, 1000 * n, _float64(n))
    writer.close()
    assert (writer.messages_written, writer.messages_dropped) == (3000, 0)
    assert open_recording(path).counts == {"/a": 3000}


def test_a_file_the_writer_cannot_open_is_refused_naming_it(tmp_path):
    (tmp_path / "file").write_text("")
    with pytest.raises(ValueError, match="cannot record to .*file/x.mcap: .*Error"):
        RecordingProcess(tmp_path / "file" / "x.mcap", {}, [], 1000)


@pytest.mark.parametrize("config", ["fine_bezier_mu05", "spatial_arc_rotation_mu05"])
def test_a_step_record_gives_back_the_step_output_that_serializes_to_the_same_bytes(config):
    from flex_instrument_sim.core.config import load_scenario
    from flex_instrument_sim.interface.step_record import StepRecord
    from flex_instrument_sim.interface.table import Direction, OutputEncoder, ports

    scenario = load_scenario(config)
    out = scenario.build_model().output()
    record = StepRecord.like(out)
    back = StepRecord.from_json(record.to_json()).unpack(record.pack(out))
    assert type(back) is type(out)
    encoder = OutputEncoder(scenario.instrument.n_nodes, scenario.spatial)
    outputs = ports(Direction.OUTPUT, spatial=scenario.spatial)
    assert [encoder.encode(p, back) for p in outputs] == [encoder.encode(p, out) for p in outputs]
    assert (back.drive_mode, back.newton_iterations, back.time_s) == (out.drive_mode, out.newton_iterations, out.time_s)


def test_the_writer_serializes_a_step_s_outputs_as_the_loop_would(tmp_path):
    from flex_instrument_sim.bag.recording_process import Outputs
    from flex_instrument_sim.core.config import DEFAULT_SCENARIO, load_scenario
    from flex_instrument_sim.interface.step_record import StepRecord
    from flex_instrument_sim.interface.table import OutputEncoder, port

    scenario = load_scenario(DEFAULT_SCENARIO)
    model = scenario.build_model()
    chosen = [port("joint_states"), port("tip_pose")]
    topics = [Topic(p.full_topic(""), p.type_name, (p.qos,)) for p in chosen]
    record = StepRecord.like(model.output())
    path = tmp_path / "outputs.mcap"
    writer = RecordingProcess(path, {}, topics, 1 << 16, drop_when_full=False,
                              outputs=Outputs(scenario.instrument.n_nodes, record, ((chosen[0], 0), (chosen[1], 1))))
    outs = []
    for step in range(1, 51):
        model.step(scenario.drive.setpoint(step * 1e-3), 1e-3)
        outs.append(model.output())
        writer.write_outputs(round(outs[-1].time_s * 1e9), record.pack(outs[-1]))
    writer.write_outputs(0, b"x" * (1 << 16))   # larger than the ring: both its messages are counted as dropped
    writer.close()
    assert (writer.messages_written, writer.messages_dropped) == (100, 2)
    encoder = OutputEncoder(scenario.instrument.n_nodes)
    recording = open_recording(path)
    for output in chosen:
        assert recording.payloads(output.full_topic(""))[1] == [encoder.encode(output, out) for out in outs]
