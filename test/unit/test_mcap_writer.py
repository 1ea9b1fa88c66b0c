"""The MCAP writer's memory: what it keeps for the summary until the file ends stays small (a
realtime recording writes two chunks a second), and the summary still indexes every chunk."""

import tracemalloc

from mcap.reader import make_reader

from flex_instrument_sim.bag import writer
from flex_instrument_sim.bag.writer import McapFile, Topic

#: A chunk's index as the mcap Writer keeps it took about 1 KB (8 to 13 MB per hour of recording).
MAX_BYTES_PER_CHUNK = 300


def test_the_summary_indexes_every_chunk_for_a_few_hundred_bytes_of_memory_each(tmp_path, monkeypatch):
    monkeypatch.setattr(writer, "CHUNK_SIZE", 4096)  # many chunks from few messages
    path = tmp_path / "chunks.mcap"
    file = McapFile(path)
    channels = [file.add_topic(Topic(f"/topic_{i}", "std_msgs/msg/Float64")) for i in range(8)]
    payload = bytes(range(200))

    def write(first: int, count: int) -> None:
        for k in range(first, first + count):
            file.add_message(channels[k % 8], k * 1_000_000, payload)

    write(0, 4000)
    tracemalloc.start()
    before = tracemalloc.take_snapshot()
    write(4000, 40_000)  # about 2000 chunks
    grown = sum(stat.size_diff for stat in tracemalloc.take_snapshot().compare_to(before, "filename"))
    tracemalloc.stop()
    file.finish()

    with open(path, "rb") as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        chunks = summary.chunk_indexes
        assert len(chunks) > 1500
        assert summary.statistics.chunk_count == len(chunks)
        assert sum(1 for _ in reader.iter_messages()) == 44_000
        assert chunks[-1].message_end_time == 43_999 * 1_000_000
        assert set(chunks[len(chunks) // 2].message_index_offsets) == set(channels)
    assert grown / len(chunks) < MAX_BYTES_PER_CHUNK, f"{grown / len(chunks):.0f} B per chunk"
