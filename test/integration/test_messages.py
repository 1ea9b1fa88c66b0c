"""The plant's rclpy-built messages: the contact markers' and a steered tube's markers' patched
bytes are rclpy's message."""

import itertools

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from visualization_msgs.msg import MarkerArray

from flex_instrument_sim.core.config import load_scenario, parse_override
from flex_instrument_sim.physics import Tube
from flex_instrument_sim.ros.messages import ContactMarkers, SteeredTubeMarkers, tube_markers


def test_the_patched_contact_markers_are_the_message_rclpy_builds():
    scenario = load_scenario("insertion_arc_mu0")
    model = scenario.build_model()
    markers = ContactMarkers(scenario.instrument.n_nodes)
    outs = []
    for step in range(1, 30001):                     # at 30 s the tip is in the arc, pressing on its walls
        model.step(scenario.drive.setpoint(step * 1e-3), 1e-3)
        if step % 10000 == 0:
            outs.append(model.output())
    assert np.any(outs[-1].contact_force_n != 0.0)
    for out in outs:
        # Compared read back: rclpy leaves the CDR padding bytes as it finds them (and colours are float32).
        expected = deserialize_message(serialize_message(markers.filled(out)), MarkerArray)
        assert deserialize_message(markers.serialized(out), MarkerArray) == expected


@pytest.mark.parametrize("spatial, planes, count", [(False, (None,), 5), (True, (None, 0.4, -1.2), 9)],
                         ids=["planar", "spatial"])
def test_the_patched_markers_of_a_steered_tube_are_those_of_the_tube_built_at_its_angle(spatial, planes, count):
    """At -90 (as configured), -30 and +45 deg (and in the spatial model's markers, planes 0.4 and
    -1.2 rad too): the same markers (namespaces, ids, stamps, colours, point counts) as the tube
    rebuilt at that angle and plane, every point within 1e-7 m (the rebuilt tube's own sampling lies
    within about 2e-8 m of its exact centre line)."""
    scenario = load_scenario("insertion_arc_mu0", parse_override(
        "tube.segments=[{line: {length_m: 0.1}}, {bending: {length_m: 0.7853981633974483, angle_deg: -90}}, "
        "{line: {length_m: 0.3}}]"))
    markers = SteeredTubeMarkers(scenario.tube, scenario.bending, spatial)
    for angle, plane in itertools.product((-0.5 * np.pi, np.radians(-30.0), np.radians(45.0)), planes):
        got = deserialize_message(markers.serialized(angle, 2.5, plane), MarkerArray)
        tube = Tube(scenario.bending.segments_at(scenario.tube.segments, angle, plane), scenario.tube.inner_offset_m,
                    scenario.tube.outer_offset_m)
        expected = deserialize_message(serialize_message(tube_markers(tube, 2.5, spatial)), MarkerArray)
        assert len(got.markers) == len(expected.markers) == count
        for mine, theirs in zip(got.markers, expected.markers):
            points = [np.array([(p.x, p.y, p.z) for p in m.points]) for m in (mine, theirs)]
            assert np.max(np.abs(points[0] - points[1])) < 1e-7, mine.ns
            mine.points, theirs.points = [], []
            assert mine == theirs
