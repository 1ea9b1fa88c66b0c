"""The packaged Foxglove layout: every panel placed, the 3D panel on the tube frame with the tube,
the instrument (instrument/nodes as a line) and the contact forces, and every plotted message path
a float64 field of a topic the view serves."""

import json
import re

from rosbags.typesys.base import Nodetype

from flex_instrument_sim.bag.schema import jazzy_typestore
from flex_instrument_sim.core.config import packaged_config_dir
from flex_instrument_sim.interface.table import FRAME_ID, port
from flex_instrument_sim.ros.view import viewed_ports

LAYOUT = packaged_config_dir() / "foxglove" / "flex_instrument.json"


def _placed(tree) -> list[str]:
    """The panel ids in a layout tree (mosaic: a panel id, or a split with first and second)."""
    return [tree] if isinstance(tree, str) else _placed(tree["first"]) + _placed(tree["second"])


def _field_type(type_name: str, path: str) -> str:
    """The primitive type at path ('wrench.force.x', 'position[0]') in a message type."""
    fields = dict(jazzy_typestore().fielddefs[type_name][1])
    name, _, rest = path.partition(".")
    index = re.fullmatch(r"(\w+)(\[\d+\])?", name)
    node, detail = fields[index.group(1)]
    if index.group(2):
        assert node in (Nodetype.ARRAY, Nodetype.SEQUENCE), f"{name} of {type_name} is not an array"
        node, detail = detail[0]
    if node is Nodetype.NAME:
        return _field_type(detail, rest)
    assert not rest, f"{path}: {name} of {type_name} has no fields"
    return detail[0]


def test_the_layout_is_in_the_packaged_config_and_places_every_panel():
    assert LAYOUT.is_file()
    layout = json.loads(LAYOUT.read_text())
    assert sorted(_placed(layout["layout"])) == sorted(layout["configById"])


def test_the_3d_panel_draws_tube_instrument_and_forces_in_the_tube_frame():
    panel = json.loads(LAYOUT.read_text())["configById"]["3D!instrument"]
    assert panel["followTf"] == FRAME_ID
    topics = panel["topics"]
    for name in ("tube_markers", "contact_markers", "nodes"):
        assert topics[port(name).full_topic("")]["visible"] is True
    assert topics[port("nodes").full_topic("")]["type"] == "line"


def test_every_plot_and_the_diagnostics_read_a_topic_the_view_serves():
    panels = json.loads(LAYOUT.read_text())["configById"]
    served = viewed_ports("")
    plotted = set()
    for panel_id, config in panels.items():
        if panel_id.startswith("Plot!"):
            for series in config["paths"]:
                topic, _, path = series["value"].partition(".")
                assert topic in served, series["value"]
                assert _field_type(served[topic].type_name, path) == "float64", series["value"]
                plotted.add(topic)
    assert plotted == {port(name).full_topic("") for name in ("joint_states", "tip_pose", "proximal_wrench", "tube_wrench")}
    assert panels["DiagnosticSummary!plant"]["topicToRender"] == port("diagnostics").full_topic("")
