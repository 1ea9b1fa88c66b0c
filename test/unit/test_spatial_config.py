"""The spatial model's scenario keys (instrument.model, poisson_ratio, 3-D tubes, rotation phases,
3-D tip loads): loaded into typed values, and refused by the planar model naming the key."""

import copy
import math
from pathlib import Path

import numpy as np
import pytest

from flex_instrument_sim.core.config import (
    ConfigError, InstrumentModel, load_scenario, packaged_config_dir, scenario_from_dict,
)
from flex_instrument_sim.physics import ConstantTipForce, RotationMode, RotationSetpoint, SampledProfile, TipSpring
from flex_instrument_sim.physics.spatial import SpatialTipLoad

SPATIAL = "spatial_arc_rotation_mu05"


def _load(tmp_path: Path, text: str, base: str = "insertion_arc_mu0.yaml"):
    path = tmp_path / "case.yaml"
    path.write_text(f"extends: {(packaged_config_dir() / base).resolve()}\n{text}")
    return load_scenario(path)


def _refusal(tmp_path: Path, text: str, base: str = "insertion_arc_mu0.yaml") -> str:
    with pytest.raises(ConfigError) as caught:
        _load(tmp_path, text, base)
    message = str(caught.value)
    assert "\n" not in message
    return message


def test_packaged_spatial_case_loads_with_its_section_tube_and_drive():
    scenario = load_scenario(SPATIAL)
    assert scenario.model is InstrumentModel.SPATIAL and not scenario.tube.planar
    section, planar = scenario.spatial_section, scenario.instrument.section
    assert section.axial_stiffness_n == planar.axial_stiffness_n
    assert section.bending_stiffness_y_nm2 == section.bending_stiffness_z_nm2 == planar.bending_stiffness_nm2
    # G J = E / (2 (1 + nu)) * 2 I = EI / (1 + nu)
    assert section.torsional_stiffness_nm2 == pytest.approx(planar.bending_stiffness_nm2 / 1.3, rel=1e-15)
    assert scenario.limits.max_rotation_speed_rad_s == pytest.approx(2.0 * math.pi, rel=1e-15)
    assert scenario.limits.max_torque_nm == 0.01
    end, frame = scenario.tube.pose_at_3d(scenario.tube.length_m)
    assert end == pytest.approx([0.6, 0.0, 0.8], abs=1e-12)  # 0.1 + R along X, R + 0.3 up Z
    drive = scenario.drive
    start = drive.phase_start_s(2)  # the rotation sine: +-90 deg at 0.5 Hz about the held 1 m
    for t, angle in ((0.0, 0.0), (0.5, 90.0), (1.5, -90.0), (2.0, 0.0)):
        setpoint = drive.setpoint(start + t)
        assert setpoint.value == pytest.approx(1.0, abs=1e-12)
        assert setpoint.rotation.mode is RotationMode.POSITION
        assert math.degrees(setpoint.rotation.value) == pytest.approx(angle, abs=1e-12)
    during_insertion = drive.setpoint(50.0)  # the other phases hold the angle
    assert during_insertion.rotation.mode is RotationMode.POSITION and during_insertion.rotation.value == 0.0


def test_rotation_phases_chain_and_hold_the_other_axis(tmp_path):
    scenario = _load(tmp_path, """
instrument: {model: spatial}
drive:
  profile:
    - insertion: {distance_m: 0.2, speed_m_s: 0.1, accel_m_s2: 1.0}
    - rotation: {angle_deg: 90, speed_deg_s: 90, accel_deg_s2: 180}
    - insertion: {distance_m: 0.1, speed_m_s: 0.1, accel_m_s2: 1.0}
    - rotation: {angle_deg: -30}
    - torque: {duration_s: 0.5, torque_nm: 0.002}
    - rotation_sine: {amplitude_deg: 10, frequency_hz: 1.0, cycles: 1}
""")
    drive = scenario.drive
    assert drive.held_rotation_rad == pytest.approx([0.0, 0.0, math.pi / 2, math.pi / 2, math.pi / 3, math.pi / 3])
    rotation = drive.phases[1]
    # 90 deg at 90 deg/s with 180 deg/s^2: 0.5 s up, 0.5 s cruise, 0.5 s down
    assert rotation.duration_s == pytest.approx(1.5, abs=1e-12)
    middle = drive.setpoint(drive.phase_start_s(1) + 0.75)
    assert middle.value == pytest.approx(0.2, abs=1e-12)  # insertion held
    assert math.degrees(middle.rotation.value) == pytest.approx(45.0, abs=1e-12)
    after = drive.setpoint(drive.phase_start_s(2) + 0.1)
    assert math.degrees(after.rotation.value) == pytest.approx(90.0, abs=1e-12) and after.value > 0.2
    back = drive.setpoint(drive.phase_start_s(4) - 1e-9)
    assert math.degrees(back.rotation.value) == pytest.approx(60.0, abs=1e-6)
    torque = drive.setpoint(drive.phase_start_s(4) + 0.25)
    assert torque.rotation.mode is RotationMode.TORQUE and torque.rotation.value == 0.002
    assert torque.value == pytest.approx(0.3, abs=1e-12)
    sine = drive.setpoint(drive.phase_start_s(5) + 0.25)  # a torque leaves the angle unknown: it stays
    assert math.degrees(sine.rotation.value) == pytest.approx(70.0, abs=1e-9)


def test_planar_setpoints_have_no_rotation_part():
    drive = load_scenario("fine_arc_mu02").drive
    assert drive.held_rotation_rad == ()
    assert all(drive.setpoint(t).rotation is None for t in (0.0, 50.0, 101.5, 103.0))


def _with_section(extra: dict):
    data = copy.deepcopy(load_scenario("insertion_arc_mu0").data)
    del data["instrument"]["material"]
    data["instrument"].update(model="spatial", poisson_ratio=0.4, stiffness_scale=2.0, section={
        "axial_stiffness_n": 100.0, "bending_stiffness_nm2": 0.001, "mass_per_length_kg_m": 0.01,
        "rotary_inertia_kg_m": 1.0e-10, **extra})
    return scenario_from_dict(data).spatial_section


def test_torsional_stiffness_override_and_poisson_ratio():
    derived = _with_section({})
    assert derived.torsional_stiffness_nm2 == pytest.approx(2.0 * 0.001 / 1.4, rel=1e-15)
    given = _with_section({"torsional_stiffness_nm2": 0.0005})
    assert given.torsional_stiffness_nm2 == pytest.approx(2.0 * 0.0005, rel=1e-15)  # E scaled, so G
    assert given.bending_stiffness_y_nm2 == pytest.approx(0.002, rel=1e-15)


def test_spatial_tip_loads(tmp_path):
    spatial = "instrument: {model: spatial}\ntip_load: "
    full = _load(tmp_path, spatial + "{force: {force_n: [0.1, 0.2, 0.3], moment_nm: [0.01, 0.02, 0.03]}}").tip_load
    assert full == SpatialTipLoad((0.1, 0.2, 0.3), (0.01, 0.02, 0.03))
    planar_form = _load(tmp_path, spatial + "{force: {force_n: [0.1, 0.2], moment_nm: 0.03}}").tip_load
    assert planar_form == SpatialTipLoad((0.1, 0.2, 0.0), (0.0, 0.0, 0.03))
    spring = _load(tmp_path, spatial + "{spring: {stiffness_n_m: 5.0, anchor_m: [0.5, 0.1, 0.2]}}").tip_load
    assert spring == TipSpring(5.0, (0.5, 0.1, 0.2))
    planar = _load(tmp_path, "tip_load: {force: {force_n: [0.1, 0.2], moment_nm: 0.03}}").tip_load
    assert planar == ConstantTipForce((0.1, 0.2), 0.03)


@pytest.mark.parametrize(("text", "named"), [
    ("tube: {segments: [{line: {length_m: 0.1}}, {arc: {radius_m: 0.5, angle_deg: 90, plane_deg: 90}}]}",
     "tube segment 1 (arc): plane_deg = 90 turns it out of the XY plane"),
    ("tube: {segments: [{line: {length_m: 0.1}}, {bezier: {control_points_m: "
     "[[0.1, 0, 0], [0.2, 0, 0], [0.3, 0.1, 0.05], [0.4, 0.2, 0.1]]}}]}",
     "tube segment 1 (bezier): a control point has z = 0.05 m"),
    ("tube: {segments: [{line: {length_m: 0.1}}, {helix: {radius_m: 0.05, pitch_m: 0.02, turns: 2}}]}",
     "tube segment 1 (helix): a helix is never planar"),
    ("drive: {profile: [{insertion: {distance_m: 0.1}}, {rotation: {angle_deg: 30}}]}",
     "drive.profile[1] (rotation) drives the rotation about the axis"),
    ("drive: {profile: [{torque: {duration_s: 1, torque_nm: 0.001}}]}", "drive.profile[0] (torque)"),
    ("drive: {profile: [{rotation_sine: {amplitude_deg: 10}}]}", "drive.profile[0] (rotation_sine)"),
    ("tip_load: {force: {force_n: [0.1, 0.2, 0.3]}}", "tip_load.force.force_n = [0.1, 0.2, 0.3] is 3-D"),
    ("tip_load: {force: {force_n: [0.1, 0.2], moment_nm: [0, 0, 0.01]}}", "tip_load.force.moment_nm = [0, 0, 0.01] is 3-D"),
    ("tip_load: {spring: {stiffness_n_m: 1.0, anchor_m: [0.5, 0, 0.1]}}", "tip_load.spring.anchor_m = [0.5, 0, 0.1] is 3-D"),
])
def test_planar_model_refuses_spatial_only_inputs(tmp_path, text, named):
    message = _refusal(tmp_path, text)
    assert named in message and "needs instrument.model: spatial" in message


@pytest.mark.parametrize(("text", "named"), [
    ("instrument: {model: spherical}", "instrument.model = 'spherical' is not one of planar, spatial"),
    ("instrument: {poisson_ratio: 0.7}", "instrument.poisson_ratio = 0.7 is out of range: allowed (-1, 0.5]"),
    ("instrument: {model: spatial}\ntube: {segments: [{line: {length_m: 0.1}}, "
     "{helix: {radius_m: 0.05, pitch_m: 0, turns: 2}}]}", "tube.segments[1].helix.pitch_m = 0 is not a helix"),
    ("instrument: {model: spatial}\ntube: {segments: [{line: {length_m: 0.1}}, "
     "{helix: {radius_m: 0.05, pitch_m: 0.004, turns: 2}}]}",
     "tube segment 1 (helix): pitch_m = 0.004 must exceed the outer diameter 2 b = 0.005 m"),
    ("instrument: {model: spatial}\ntube: {segments: [{line: {length_m: 0.1}}, "
     "{arc: {radius_m: 0.5, angle_deg: 90, plane_deg: 400}}]}", "tube.segments[1].arc.plane_deg = 400 is out of range"),
    ("instrument: {model: spatial}\ndrive: {profile: [{rotation: {angle_deg: 0}}]}",
     "drive.profile[0].rotation.angle_deg = 0 is no rotation"),
    ("instrument: {model: spatial}\ndrive: {profile: [{rotation: {angle_deg: 10}}], max_torque_nm: -1}",
     "drive.max_torque_nm = -1 is out of range"),
    ("instrument: {model: spatial}\ntip_load: {force: {force_n: [0.1, 0.2, 0.3, 0.4]}}",
     "tip_load.force.force_n = [0.1, 0.2, 0.3, 0.4] must be [fx, fy] or [fx, fy, fz] in N"),
])
def test_bad_spatial_values_are_refused_naming_key_and_value(tmp_path, text, named):
    assert named in _refusal(tmp_path, text)


def test_cut_and_replaced_drives_keep_the_held_angle():
    scenario = load_scenario(SPATIAL)
    rest = scenario.drive.from_phase(2)
    assert rest.phases == scenario.drive.phases[2:] and rest.held_rotation_rad == (0.0,)
    sampled = scenario.driven_by(SampledProfile(np.array([0.0, 1.0]), np.array([0.5, 0.6])))
    setpoint = sampled.drive.setpoint(0.5)
    assert setpoint.value == pytest.approx(0.55, abs=1e-15)
    assert setpoint.rotation == RotationSetpoint.position(0.0)
    planar = load_scenario("fine_arc_mu02").driven_by(SampledProfile(np.array([0.0, 1.0]), np.array([0.5, 0.6])))
    assert planar.drive.setpoint(0.5).rotation is None
