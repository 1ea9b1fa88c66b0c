"""The plant's rclpy-built messages: the contact markers' patched bytes are rclpy's message."""

import numpy as np
from rclpy.serialization import deserialize_message, serialize_message
from visualization_msgs.msg import MarkerArray

from flex_instrument_sim.core.config import load_scenario
from flex_instrument_sim.ros.messages import ContactMarkers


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
