"""No traceback reaches the user on a malformed recording: `report`, `doctor`, `resim` and
`replay` on a cut-off file, an empty one, random bytes, a text file, MCAP files of other profiles
(json channels, ros1), a plant recording without a summary and a plant recording as it should be.
Exit 0 only where something useful was done; otherwise 1 or 2 and a last stderr line that says why.
Also: replay names the topics nobody subscribed to and plays anyway."""

import random
import signal
from pathlib import Path

import pytest

from flex_instrument_sim.apps.cli import main
from flex_instrument_sim.bag.plant_recorder import write_paper_recording

#: name -> exit codes of (report, doctor, resim, replay).
EXPECTED = {
    "cut_off": (2, 1, 2, 2),
    "empty": (2, 2, 2, 2),
    "random_bytes": (2, 2, 2, 2),
    "text": (2, 2, 2, 2),
    "json_profile": (2, 0, 2, 2),
    "ros1_profile": (2, 0, 2, 2),
    "no_summary": (0, 0, 0, 0),
    "plant": (0, 0, 0, 0),
}
COMMANDS = ("report", "doctor", "resim", "replay")


@pytest.fixture(scope="module")
def corpus(tmp_path_factory, bags) -> dict[str, Path]:
    folder = tmp_path_factory.mktemp("corpus")
    files = {name: folder / f"{name}.mcap" for name in EXPECTED}
    write_paper_recording(files["plant"], 0.2)
    whole = files["plant"].read_bytes()
    files["cut_off"].write_bytes(whole[: len(whole) * 2 // 3])
    files["empty"].write_bytes(b"")
    files["random_bytes"].write_bytes(random.Random(0).randbytes(4096))
    files["text"].write_text("time,value\n0,1\n" * 50)
    bags.write_mcap(files["json_profile"], [("/things", "Thing", "jsonschema", b'{"type": "object"}', "json",
                                        [b'{"a": 1}', b'{"a": 2}'])], profile="")
    bags.write_mcap(files["ros1_profile"], [("/chatter", "std_msgs/String", "ros1msg", b"string data\n", "ros1",
                                        [b"\x02\x00\x00\x00hi"])], profile="ros1")
    bags.copy_recording(files["plant"], files["no_summary"], **bags.NO_SUMMARY)
    return files


@pytest.fixture
def own_signal_handlers():
    """replay installs its SIGINT/SIGTERM handlers; the test process gets its own back."""
    saved = {signum: signal.getsignal(signum) for signum in (signal.SIGINT, signal.SIGTERM)}
    yield
    for signum, handler in saved.items():
        signal.signal(signum, handler)


@pytest.fixture
def isolated_ros(monkeypatch, own_signal_handlers):
    """This process's ROS traffic in the harness's own domain, localhost only."""
    from flex_instrument_sim.testing import isolated_domain_id

    monkeypatch.setenv("ROS_DOMAIN_ID", str(isolated_domain_id()))
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")


def _arguments(command: str, path: Path, scratch: Path) -> list[str]:
    return {
        "report": ["report", str(path), "--out", str(scratch / "report")],
        "doctor": ["doctor", str(path)],
        "resim": ["resim", str(path), "--out", str(scratch / "resim.mcap"), "--quiet"],
        "replay": ["replay", str(path)],
    }[command]


def _run_cli(capsys, arguments: list[str]) -> tuple[int, str, str]:
    code = main(arguments)
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def _assert_told(code: int, out: str, err: str, expected: int) -> None:
    assert "Traceback" not in out + err
    assert code == expected, out + err
    if code != 0:
        assert err.splitlines() and err.splitlines()[-1].startswith("flex-instrument-sim"), err


@pytest.mark.parametrize("name", list(EXPECTED))
@pytest.mark.parametrize("command", COMMANDS[:3])
def test_report_doctor_and_resim_say_what_is_wrong_without_a_traceback(corpus, tmp_path, capsys, command, name):
    code, out, err = _run_cli(capsys, _arguments(command, corpus[name], tmp_path))
    _assert_told(code, out, err, EXPECTED[name][COMMANDS.index(command)])


def test_report_of_a_cut_off_file_points_to_doctor(corpus, tmp_path, capsys):
    code, _, err = _run_cli(capsys, _arguments("report", corpus["cut_off"], tmp_path))
    assert code == 2 and err == (f"flex-instrument-sim: {corpus['cut_off']}: cut off: the file ends without the MCAP footer "
                                 "(was the recording interrupted?): run `flex-instrument-sim doctor "
                                 f"{corpus['cut_off']}` to see and recover what is readable\n")


@pytest.mark.parametrize("name", list(EXPECTED))
def test_replay_says_what_is_wrong_without_a_traceback(corpus, tmp_path, capsys, isolated_ros, name):
    code, out, err = _run_cli(capsys, _arguments("replay", corpus[name], tmp_path))
    _assert_told(code, out, err, EXPECTED[name][COMMANDS.index("replay")])


def test_replay_names_the_topics_without_a_subscriber_and_plays_anyway(tmp_path, capsys, isolated_ros):
    from rcl_interfaces.msg import Log, ParameterEvent
    from rclpy.serialization import serialize_message

    from flex_instrument_sim.bag.writer import BagWriter, Topic

    path = tmp_path / "graph.mcap"
    with BagWriter(path) as writer:
        for topic, type_name, message in (("/rosout", "rcl_interfaces/msg/Log", Log(msg="hello")),
                                          ("/parameter_events", "rcl_interfaces/msg/ParameterEvent", ParameterEvent(node="/x"))):
            writer.write(writer.add_topic(Topic(topic, type_name)), 1_000_000, serialize_message(message))
    code, out, err = _run_cli(capsys, ["replay", str(path), "--wait-for-subscribers", "1"])
    assert code == 0 and "Traceback" not in out + err
    assert err == "flex-instrument-sim replay: no subscriber after 1 s on /rosout, /parameter_events; playing anyway\n"
