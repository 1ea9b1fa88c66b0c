"""Shared by every test folder: each test marked by its folder (unit: no ROS, seconds; physics:
MODEL.md §8 known answers, tens of seconds; integration: ROS nodes and processes; `pytest -m unit`
runs the first alone; `wall_clock` marks the tests whose figures need the machine to themselves, which
scripts/test.sh runs after the rest, one at a time), and the `bags` fixture that makes MCAP files without ROS: copies of a
recording written another way (no summary, unchunked, uncompressed, renamed topics) and files of
made-up topics whose CDR data rosbags serializes from a ros2msg schema."""

import os
import subprocess
import sys
from types import SimpleNamespace
from pathlib import Path

import pytest
from typing import Callable, Optional, Sequence

from mcap.reader import make_reader
from mcap.writer import CompressionType, IndexType, Writer
from rosbags.typesys import Stores, get_typestore, get_types_from_msg

#: Writer options for a file without a summary section (no indexes, statistics or repeats).
NO_SUMMARY = {"index_types": IndexType.NONE, "repeat_channels": False, "repeat_schemas": False,
              "use_statistics": False, "use_summary_offsets": False}


def copy_recording(source: Path, out: Path, rename: Callable[[str], str] = lambda topic: topic,
                   metadata: bool = True, **writer_options) -> None:
    """Write source's channels, messages (and metadata) again into out with these mcap Writer options."""
    options = {"compression": CompressionType.ZSTD, **writer_options}
    with open(source, "rb") as stream, open(out, "wb") as sink:
        reader = make_reader(stream)
        writer = Writer(sink, **options)
        writer.start(profile=reader.get_header().profile, library="test copy")
        if metadata:
            for record in reader.iter_metadata():
                writer.add_metadata(record.name, dict(record.metadata))
        summary = reader.get_summary()
        schemas = {i: writer.register_schema(s.name, s.encoding, s.data) for i, s in summary.schemas.items()}
        channels = {i: writer.register_channel(rename(c.topic), c.message_encoding, schemas.get(c.schema_id, 0),
                                               dict(c.metadata)) for i, c in summary.channels.items()}
        for _, channel, message in reader.iter_messages(log_time_order=False):
            writer.add_message(channels[channel.id], log_time=message.log_time, data=message.data,
                               publish_time=message.publish_time)
        writer.finish()


def typestore(schema_text: str, type_name: str):
    """A rosbags typestore that knows type_name (and the types it uses) from its ros2msg schema
    text; messages are built from store.types[name] and serialized with store.serialize_cdr."""
    store = get_typestore(Stores.EMPTY)
    store.register(get_types_from_msg(schema_text, type_name))
    return store


def write_mcap(path: Path, channels: Sequence[tuple[str, str, str, bytes, str, Sequence[bytes]]],
               profile: str = "ros2", metadata: Optional[dict[str, dict[str, str]]] = None, **writer_options) -> Path:
    """An MCAP file of channels (topic, schema name, schema encoding, schema data, message
    encoding, messages); message i of each channel is logged at i ms."""
    with open(path, "wb") as sink:
        writer = Writer(sink, **writer_options)
        writer.start(profile=profile, library="test")
        for name, values in (metadata or {}).items():
            writer.add_metadata(name, values)
        for topic, schema_name, schema_encoding, schema_data, message_encoding, messages in channels:
            schema_id = writer.register_schema(schema_name, schema_encoding, schema_data) if schema_name else 0
            channel_id = writer.register_channel(topic, message_encoding, schema_id)
            for index, data in enumerate(messages):
                writer.add_message(channel_id, log_time=index * 1_000_000, data=data, publish_time=index * 1_000_000)
        writer.finish()
    return path

KINDS = ("unit", "physics", "integration")


def pytest_configure(config: pytest.Config) -> None:
    for kind in KINDS:
        config.addinivalue_line("markers", f"{kind}: a test in test/{kind}")
    config.addinivalue_line("markers", "wall_clock: a realtime figure that needs the machine to itself (run alone)")
    if not hasattr(config, "workerinput") and config.getoption("numprocesses", None):
        _compile_kernels()


def _compile_kernels() -> None:
    """Before the xdist workers start, fill numba's cache with the kernels of both models and of a
    learning environment's step, in two processes side by side: a spatial plant (about 46 s on a
    clean clone), and a planar plant then a single learning environment (about as long). The batched
    environment's parallel step (22 s more) is left to the first test that makes one: here it would
    run with the other core idle, there beside the other worker's tests. Otherwise
    both workers, and the plants and benches they start as processes, compile the same kernels at
    the same time. (Three processes, one each, took 57 s: the spatial one, the longest, then shared
    a core.)"""
    plant = ("import sys; from flex_instrument_sim.core.config import load_scenario; "
             "from flex_instrument_sim.core.plant import Plant; s = load_scenario(sys.argv[1]); "
             "Plant(s, s.solver.time_step_s)")
    environment = ("import gymnasium; e = gymnasium.make('flex_instrument_sim.gym:flex_instrument_sim/ReachTip-v0'); "
                   "e.reset(seed=0); e.step(e.action_space.sample())")
    compiling = [subprocess.Popen([sys.executable, "-c", plant, "spatial_arc_rotation_mu05"]),
                 subprocess.Popen([sys.executable, "-c", f"{plant}; {environment}", "insertion_arc_mu0"])]
    for process in compiling:
        process.wait()  # a failure shows again, with its message, in the tests that make that plant


#: scripts/test.sh runs the suite twice: FLEX_TESTS_WALL_CLOCK=skip leaves the wall_clock tests out,
#: =only keeps them alone (so that a -m of the user's still selects within either run).
WALL_CLOCK_RUN = "FLEX_TESTS_WALL_CLOCK"


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        folder = Path(str(item.fspath)).parent.name
        if folder in KINDS:
            item.add_marker(folder)
    run = os.environ.get(WALL_CLOCK_RUN, "")
    if run not in ("", "skip", "only"):
        raise pytest.UsageError(f"{WALL_CLOCK_RUN}={run!r}: skip, only or unset")
    if run:
        kept = [item for item in items if (item.get_closest_marker("wall_clock") is not None) == (run == "only")]
        config.hook.pytest_deselected(items=[item for item in items if item not in kept])
        items[:] = kept


@pytest.fixture(scope="session")
def bags() -> SimpleNamespace:
    """The MCAP builders above: bags.copy_recording, bags.write_mcap, bags.typestore, bags.NO_SUMMARY."""
    return SimpleNamespace(copy_recording=copy_recording, write_mcap=write_mcap, typestore=typestore,
                           NO_SUMMARY=NO_SUMMARY)
