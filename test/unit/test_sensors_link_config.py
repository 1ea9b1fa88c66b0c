"""`sensors:` and `link:` in the scenario: absent is off, every key settable with --set, bad values
refused naming the key, the value and what is allowed."""

import pytest

from flex_instrument_sim.core.config import (BurstLoss, ConfigError, Link, LinkDirection, SensorSpec, Sensors,
                                             load_scenario, merge, parse_override)

BASE = "insertion_arc_mu0.yaml"


def _load(*overrides: str):
    merged: dict = {}
    for text in overrides:
        merged = merge(merged, parse_override(text))
    return load_scenario(BASE, merged)


def test_absent_sections_are_off():
    scenario = load_scenario(BASE)
    assert scenario.sensors == Sensors() and scenario.link == Link()
    assert not scenario.impaired
    # a seed alone turns nothing on, but the plant goes through the (exact) sensors and link
    seeded = _load("sensors.seed=7")
    assert not seeded.sensors.on and not seeded.link.commands.on and seeded.impaired


def test_the_issue_example_loads_key_by_key_with_set():
    scenario = _load("sensors.seed=7", "sensors.joint_position={noise_std: 2.0e-6, quantization: 1.0e-6, bias: 0.0, "
                     "drift_std: 0.0, range: [-0.1, 1.2], latency_s: 0.0}",
                     "sensors.joint_effort.drift_std=1.0e-5", "sensors.tip_orientation.noise_std=0.002",
                     "sensors.wrench.torque_noise_std=1.0e-6",
                     "link.commands={delay_s: 0.05, jitter_s: 0.005, loss: 0.0, burst_loss: {enter: 0.0, exit: 1.0}, "
                     "reorder: false}", "link.outputs.loss=0.1", "link.outputs.burst_loss.enter=0.01")
    sensors, link = scenario.sensors, scenario.link
    assert sensors.seed == 7
    assert sensors.joint_position == SensorSpec(noise_std=2e-6, quantization=1e-6, range=(-0.1, 1.2))
    assert sensors.joint_effort == SensorSpec(drift_std=1e-5)
    assert sensors.tip_orientation == SensorSpec(noise_std=0.002)
    assert sensors.wrench.torque_noise_std == 1e-6 and sensors.wrench.force_noise_std == 0.0
    assert link.commands == LinkDirection(delay_s=0.05, jitter_s=0.005)
    assert link.outputs == LinkDirection(loss=0.1, burst_loss=BurstLoss(enter=0.01, exit=1.0))
    assert scenario.impaired


@pytest.mark.parametrize("override, message", [
    ("sensors.joint_position.noise_std=-1", r"sensors\.joint_position\.noise_std = -1 is out of range: allowed \[0"),
    ("sensors.joint_position.range=[1.0, 0.5]", r"sensors\.joint_position\.range = \[1\.0, 0\.5\] must have low < high"),
    ("sensors.joint_position.range=1.0", r"sensors\.joint_position\.range = 1\.0 must be \[low, high\]"),
    ("sensors.tip_orientation.bias=0.1", r"unknown key sensors\.tip_orientation\.bias \(allowed here: latency_s, "
                                         "noise_std\\)"),
    ("sensors.seed=1.5", r"sensors\.seed = 1\.5 must be a whole number"),
    ("sensors.gyro={noise_std: 1}", r"unknown key sensors\.gyro"),
    ("link.commands.loss=1.5", r"link\.commands\.loss = 1\.5 is out of range: allowed \[0, 1\]"),
    ("link.outputs.burst_loss.exit=0", r"link\.outputs\.burst_loss\.exit = 0 is out of range: allowed \(0, 1\]"),
    ("link.outputs.reorder=1", r"link\.outputs\.reorder = 1 must be true or false"),
    ("link.both={delay_s: 1}", r"unknown key link\.both \(allowed here: commands, outputs\)"),
])
def test_bad_values_are_refused_naming_key_value_and_range(override, message):
    with pytest.raises(ConfigError, match=message) as caught:
        _load(override)
    assert "insertion_arc_mu0.yaml" in str(caught.value) and "\n" not in str(caught.value)
