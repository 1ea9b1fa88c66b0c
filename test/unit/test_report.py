"""The recording report and reader without ROS: the plant's ports decoded by their layouts and
checked against the stored schemas, any other topic decoded from its stored schema, files written
without a summary or chunk indexes, corrupt chunks, and the paper's node numbering."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.writer import CompressionType

from flex_instrument_sim.analysis.numbering import node_index, paper_number
from flex_instrument_sim.analysis.streams import load
from flex_instrument_sim.apps.cli import main
from flex_instrument_sim.bag.plant_recorder import write_paper_recording
from flex_instrument_sim.bag.reader import RecordingError, open_recording
from flex_instrument_sim.bag.schema import message_definition
from flex_instrument_sim.interface.table import port

SECONDS = 0.3
SAMPLES = 301  # the outputs at 0 s and after each of the 300 steps
N_NODES = 11   # the packaged default: 10 elements
FIGURES = ["motion.png", "hysteresis.png", "velocities.png", "forces.png", "node_forces.png", "shape.png"]

BASIC_TYPES = "bool flag\nbyte raw\nint32 count\nuint64 big\nfloat32 ratio\nfloat64 value\nstring label\n"
SEPARATOR = "=" * 80
ARRAYS = (f"float64[3] vector\ntest_msgs/BasicTypes[] items\nstring[] names\n{SEPARATOR}\n"
          f"MSG: test_msgs/BasicTypes\n{BASIC_TYPES}")


@pytest.fixture(scope="module")
def paper(tmp_path_factory) -> Path:
    """0.3 s of the plant's outputs at 1 kHz, as the plant records them (made offline)."""
    path = tmp_path_factory.mktemp("paper") / "paper.mcap"
    write_paper_recording(path, SECONDS)
    return path


def _report(capsys, recording: Path, out: Path) -> tuple[int, str, str]:
    code = main(["report", str(recording), "--out", str(out)])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def _csv(path: Path) -> tuple[list[str], np.ndarray]:
    lines = path.read_text().splitlines()
    return lines[0].split(","), np.loadtxt(lines[1:], delimiter=",", ndmin=2)


def test_report_of_a_plant_recording_writes_every_figure_and_a_csv_per_topic(paper, tmp_path, capsys):
    code, out, err = _report(capsys, paper, tmp_path)
    assert code == 0 and err == ""
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["figures"] == FIGURES
    assert all((tmp_path / f).stat().st_size > 10_000 for f in FIGURES)
    assert summary["csv"] == sorted(["insertion__position_cmd.csv", "tip__pose.csv", "tip__twist.csv", "tip__wrench.csv",
                                     "proximal__wrench.csv", "tube__wrench.csv", "contact__forces.csv",
                                     "instrument__nodes.csv", "joint_states.csv", "clock.csv"])
    assert summary["skipped"] == {topic: "0 messages" for topic in ("/insertion/velocity_cmd", "/insertion/force_cmd",
                                                                    "/joint_commands", "/contact/markers",
                                                                    "/tube/markers", "/diagnostics",
                                                                    "/parameter_events")}
    assert {"insertion_range_m", "tip_travel_range_m", "peak_drive_force_n", "peak_wall_force_n",
            "peak_node_force_n", "duration_s", "messages"} <= set(summary)
    assert "/joint_states sensor_msgs/msg/JointState: wrote joint_states.csv (301 messages)" in out.splitlines()
    assert "/diagnostics diagnostic_msgs/msg/DiagnosticArray: skipped, 0 messages" in out.splitlines()
    header, joints = _csv(tmp_path / "joint_states.csv")
    assert header == ["time_s", "position_m", "velocity_m_s", "effort_n"] and joints.shape == (SAMPLES, 4)
    assert summary["insertion_range_m"] == pytest.approx([joints[:, 1].min(), joints[:, 1].max()])
    header, contact = _csv(tmp_path / "contact__forces.csv")
    assert len(header) == 1 + 8 * N_NODES and header[1:3] == ["node0_x_m", "node0_y_m"] and header[-1] == "node10_ft_n"
    header, clock = _csv(tmp_path / "clock.csv")
    assert header == ["time_s", "stamp_s"] and np.allclose(clock[:, 0], clock[:, 1])


def test_the_plant_streams_have_a_node_axis_and_the_recorded_tube(paper):
    plant = load(open_recording(paper)).plant
    assert plant.namespace == "" and plant.tube is not None
    assert plant.contact_forces.values.shape == (SAMPLES, N_NODES, 8)
    assert plant.nodes.values.shape == (SAMPLES, N_NODES, 7)
    # The tip pose is the last node's pose, recorded on another topic.
    assert np.array_equal(plant.tip_pose.values[:, :3], plant.nodes.values[:, -1, :3])
    assert plant.joint_states.columns == ("position_m", "velocity_m_s", "effort_n")


def test_under_a_namespace_and_without_metadata_the_node_count_comes_from_the_messages(paper, tmp_path, capsys, bags):
    moved = tmp_path / "left.mcap"
    bags.copy_recording(paper, moved, rename=lambda topic: "/left" + topic, metadata=False)
    streams = load(open_recording(moved))
    assert streams.plant.namespace == "/left" and streams.plant.tube is None
    assert streams.plant.contact_forces.values.shape == (SAMPLES, N_NODES, 8)
    # /clock is absolute: /left/clock is no port of the plant and is decoded field by field.
    assert streams.decoded["/left/clock"].columns == ("clock.sec", "clock.nanosec")
    code, _, err = _report(capsys, moved, tmp_path / "report")
    assert code == 0 and err == ""
    assert json.loads((tmp_path / "report" / "summary.json").read_text())["figures"] == FIGURES


def test_a_plant_topic_that_reads_otherwise_with_its_stored_schema_is_decoded_field_by_field(tmp_path, capsys, bags):
    # The plant's Float64 bytes, but the file's schema says two float32.
    commands = [port("position_cmd").layout(0).encode([value]) for value in (0.25, 0.5)]
    joint_state = bags.typestore(message_definition("sensor_msgs/msg/JointState"), "sensor_msgs/msg/JointState")
    types = joint_state.types
    two_joints = [bytes(joint_state.serialize_cdr(types["sensor_msgs/msg/JointState"](
        header=types["std_msgs/msg/Header"](stamp=types["builtin_interfaces/msg/Time"](sec=0, nanosec=k), frame_id="tube"),
        name=["a", "b"], position=np.array([1.0, 2.0 + k]), velocity=np.array([3.0, 4.0]), effort=np.array([5.0, 6.0])),
        "sensor_msgs/msg/JointState")) for k in range(3)]
    path = bags.write_mcap(tmp_path / "other.mcap", [
        ("/insertion/position_cmd", "std_msgs/msg/Float64", "ros2msg", b"float32 low\nfloat32 high\n", "cdr", commands),
        ("/joint_states", "sensor_msgs/msg/JointState", "ros2msg", message_definition("sensor_msgs/msg/JointState").encode(),
         "cdr", two_joints),
    ])
    code, out, err = _report(capsys, path, tmp_path / "report")
    assert code == 0
    assert "not the plant's position_cmd layout (message 0 reads otherwise with the stored schema)" in out
    assert "not the plant's joint_states layout" in out
    header, values = _csv(tmp_path / "report" / "insertion__position_cmd.csv")
    assert header == ["time_s", "low", "high"] and values.shape == (2, 3)
    header, values = _csv(tmp_path / "report" / "joint_states.csv")
    assert header == ["time_s", "header.stamp.sec", "header.stamp.nanosec", "position[0]", "position[1]", "velocity[0]",
                      "velocity[1]", "effort[0]", "effort[1]"]
    assert values[:, 4].tolist() == [2.0, 3.0, 4.0] and values[:, 2].tolist() == [0.0, 1.0, 2.0]
    assert err.startswith("flex-instrument-sim: ") and "no figures" in err and len(err.splitlines()) == 1


def test_report_decodes_foreign_types_from_their_stored_schemas(tmp_path, capsys, bags):
    store = bags.typestore(ARRAYS, "test_msgs/msg/Arrays")
    basic, arrays = store.types["test_msgs/msg/BasicTypes"], store.types["test_msgs/msg/Arrays"]

    def basic_types(k: int):
        return basic(flag=k % 2 == 1, raw=7, count=-k, big=2**33, ratio=0.5, value=1.25 * k, label=f"#{k}")

    basics = [bytes(store.serialize_cdr(basic_types(k), "test_msgs/msg/BasicTypes")) for k in range(3)]
    # The first message fixes the columns: the third, with one item, has other fields.
    items = [[basic_types(0), basic_types(1)], [basic_types(1), basic_types(2)], [basic_types(2)]]
    nested = [bytes(store.serialize_cdr(arrays(vector=np.array([1.0, 2.0, 3.0 + k]), items=items[k], names=["x"]),
                                        "test_msgs/msg/Arrays")) for k in range(3)]
    strings = bags.typestore("string data\n", "std_msgs/msg/String")
    chatter = [bytes(strings.serialize_cdr(strings.types["std_msgs/msg/String"](data="hi"), "std_msgs/msg/String"))]
    path = bags.write_mcap(tmp_path / "foreign.mcap", [
        ("/basic", "test_msgs/msg/BasicTypes", "ros2msg", BASIC_TYPES.encode(), "cdr", basics),
        ("/nested", "test_msgs/msg/Arrays", "ros2msg", ARRAYS.encode(), "cdr", nested),
        ("/chatter", "std_msgs/msg/String", "ros2msg", b"string data\n", "cdr", chatter),
        ("/unknown", "", "", b"", "cdr", [b"\x00\x01\x00\x00\x01\x00\x00\x00"]),
        ("/quiet", "test_msgs/msg/BasicTypes", "ros2msg", BASIC_TYPES.encode(), "cdr", []),
        ("/json", "Thing", "jsonschema", b"{}", "json", [b'{"a": 1}']),
    ])
    code, out, err = _report(capsys, path, tmp_path / "report")
    assert code == 0
    header, values = _csv(tmp_path / "report" / "basic.csv")
    assert header == ["time_s", "flag", "raw", "count", "big", "ratio", "value"]
    assert values.tolist() == [[0.001 * k, k % 2, 7, -k, 2**33, 0.5, 1.25 * k] for k in range(3)]
    header, values = _csv(tmp_path / "report" / "nested.csv")
    assert header[:5] == ["time_s", "vector[0]", "vector[1]", "vector[2]", "items[0].flag"]
    assert header[-1] == "items[1].value" and len(header) == 1 + 3 + 2 * 6
    assert values[:, 3].tolist() == [3.0, 4.0] and values[:, -1].tolist() == [1.25, 2.5]
    summary = json.loads((tmp_path / "report" / "summary.json").read_text())
    assert summary["csv"] == ["basic.csv", "nested.csv"] and summary["figures"] == []
    assert summary["skipped"] == {"/chatter": "no numeric fields", "/unknown": "no schema in the file",
                                  "/quiet": "0 messages", "/json": "message encoding 'json', not cdr"}
    lines = out.splitlines()
    assert "/chatter std_msgs/msg/String: skipped, no numeric fields" in lines
    assert "/unknown: skipped, no schema in the file" in lines
    assert "/basic test_msgs/msg/BasicTypes: wrote basic.csv (3 messages)" in lines
    assert ("/nested test_msgs/msg/Arrays: wrote nested.csv (2 messages; left out 1 of 3 messages whose fields differ "
            "from the first's)") in lines
    assert err == (f"flex-instrument-sim: {path}: no figures: the figures need the plant's topics joint_states, tip/pose, "
                   "proximal/wrench, tube/wrench, contact/forces, instrument/nodes (under any namespace) and none was found; "
                   "wrote CSV files for the other topics\n")


def test_a_recording_with_nothing_to_decode_writes_nothing_and_exits_2(tmp_path, capsys, bags):
    path = bags.write_mcap(tmp_path / "strings.mcap", [
        ("/chatter", "std_msgs/msg/String", "ros2msg", b"string data\n", "cdr", [b"\x00\x01\x00\x00\x03\x00\x00\x00hi\x00"]),
        ("/unknown", "", "", b"", "cdr", [b"\x00\x01\x00\x00"]),
    ])
    code, out, err = _report(capsys, path, tmp_path / "report")
    assert code == 2 and not (tmp_path / "report").exists()
    assert out.splitlines() == ["/chatter std_msgs/msg/String: skipped, no numeric fields",
                                "/unknown: skipped, no schema in the file"]
    assert err.startswith(f"flex-instrument-sim: {path}: nothing written: no topic could be decoded (/chatter: no numeric "
                          "fields; /unknown: no schema in the file) and the figures need the plant's topics joint_states")
    assert len(err.splitlines()) == 1


@pytest.mark.parametrize("layout", ["no summary", "unchunked"])
def test_a_file_without_summary_or_chunk_indexes_is_read_linearly(paper, tmp_path, capsys, layout, bags):
    copy = tmp_path / "copy.mcap"
    bags.copy_recording(paper, copy, **(bags.NO_SUMMARY if layout == "no summary" else {"use_chunking": False}))
    with open(copy, "rb") as stream:
        summary = make_reader(stream).get_summary()
        assert summary is None or not summary.chunk_indexes
    original, linear = open_recording(paper), open_recording(copy)
    assert linear.counts == original.counts and linear.plant == original.plant
    assert (linear.start_ns, linear.end_ns) == (original.start_ns, original.end_ns)
    assert linear.payloads("/contact/forces")[1] == original.payloads("/contact/forces")[1]
    code, _, err = _report(capsys, copy, tmp_path / "report")
    assert code == 0 and err == ""
    assert json.loads((tmp_path / "report" / "summary.json").read_text())["figures"] == FIGURES


def test_a_chunk_whose_crc_does_not_match_is_named_by_its_offset(paper, tmp_path, capsys, bags):
    corrupt = tmp_path / "corrupt.mcap"
    bags.copy_recording(paper, corrupt, compression=CompressionType.NONE)
    last_pose = open_recording(corrupt).payloads("/tip/pose")[1][-1]
    data = bytearray(corrupt.read_bytes())
    data[data.index(last_pose) + len(last_pose) - 1] ^= 0xFF
    corrupt.write_bytes(bytes(data))
    with open(corrupt, "rb") as stream:
        offsets = {index.chunk_start_offset for index in make_reader(stream).get_summary().chunk_indexes}
    with pytest.raises(RecordingError, match=rf"^{corrupt}: chunk at offset (\d+): CRC mismatch") as raised:
        open_recording(corrupt).payloads("/tip/pose")
    assert int(str(raised.value).split("chunk at offset ")[1].split(":")[0]) in offsets
    code, _, err = _report(capsys, corrupt, tmp_path / "report")
    assert code == 2 and "CRC mismatch" in err and "doctor" in err and len(err.splitlines()) == 1


def test_a_cut_off_file_is_refused_with_a_pointer_to_doctor(paper, tmp_path):
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(paper.read_bytes()[: paper.stat().st_size // 2])
    with pytest.raises(RecordingError, match="cut off.*flex-instrument-sim doctor"):
        open_recording(cut)


def test_the_paper_numbers_nodes_from_the_tip_in_odd_numbers():
    assert [paper_number(index, 4) for index in range(4)] == [7, 5, 3, 1]
    assert [node_index(number, 4) for number in (1, 3, 5, 7)] == [3, 2, 1, 0]
    for bad in (0, 2, 9):
        with pytest.raises(ValueError, match=f"paper node {bad} is not one of 1, 3, ..., 7"):
            node_index(bad, 4)
    with pytest.raises(ValueError, match="outside 0..3"):
        paper_number(4, 4)


def test_the_report_and_the_reader_import_no_ros():
    code = ("import sys; import flex_instrument_sim.apps.cli, flex_instrument_sim.analysis.report, "
            "flex_instrument_sim.bag.stored_types, flex_instrument_sim.bag.doctor, flex_instrument_sim.bag.resim; "
            "loaded = sorted(m for m in sys.modules if m.split('.')[0] in ('rclpy', 'std_msgs', 'sensor_msgs')); "
            "assert not loaded, loaded")
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
