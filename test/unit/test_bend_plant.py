"""The plant's bending section as joints (no ROS): tube/bend_cmd and joint bend in joint_commands
and the CRTK commands, refused by name outside the section's limits and max rate, held on disable,
back at its configured angle on reset, through the command link, exact beside measured joints."""

import math
import re

import numpy as np
import pytest

from flex_instrument_sim.core.config import load_scenario, merge, parse_override
from flex_instrument_sim.core.plant import CommandRefused, Disabled, Plant
from flex_instrument_sim.interface import cdr
from flex_instrument_sim.interface.impairments import Impairments
from flex_instrument_sim.interface.table import OutputEncoder, apply_command, ports_for

from test_interface import _joint_state_bytes

START_RAD = -0.5 * math.pi
MAX_RATE_RAD_S = math.radians(90.0)


def _scenario(extra: str = ""):
    """fine_arc_settled with its arc a bending section at -90 deg, limits -120 .. 0 deg, 90 deg/s."""
    overrides = parse_override(
        "tube.segments=[{line: {length_m: 0.1}}, {bending: {length_m: 0.7853981633974483, angle_deg: -90, "
        "min_angle_deg: -120, max_angle_deg: 0, max_rate_deg_s: 90}}, {line: {length_m: 0.3}}]")
    return load_scenario("fine_arc_settled", merge(overrides, parse_override(extra)) if extra else overrides)


@pytest.fixture(scope="module")
def scenario():
    return _scenario()


def _ports(plant: Plant) -> dict:
    return {p.name: p for p in ports_for("lockstep", bend=plant.bend_joints)}


def _float64(value: float) -> bytes:
    return cdr.float64().encode([value])


def _joint_states(plant: Plant) -> cdr.JointStateFields:
    out = plant.output()
    encoder = OutputEncoder(plant.scenario.instrument.n_nodes, False, plant.bend_joints)
    return cdr.read_joint_state(encoder.encode(_ports(plant)["joint_states"], out))


@pytest.mark.parametrize("topic, message, words", [
    ("bend_cmd", _float64(-2.2), "bend position command -2.2 rad is outside the section's limits [-2.0944, 0] rad "
                                 "(tube.segments[1].bending.min_angle_deg, max_angle_deg)"),
    ("bend_cmd", _float64(math.nan), "bend position command nan is not a finite number"),
    ("joint_commands", _joint_state_bytes(["bend"], [], [2.0]),
     "bend velocity command 2 rad/s exceeds the section's max rate 1.5708 rad/s (tube.segments[1].bending.max_rate_deg_s)"),
    ("joint_commands", _joint_state_bytes(["bend"], [], [], [0.1]), "bend effort command 0.1: the bending section is "
                                                                    "steered by its angle"),
], ids=["beyond_the_limit", "not_finite", "too_fast", "an_effort"])
def test_a_bend_command_beyond_the_section_is_refused_by_name_and_the_section_stays(scenario, topic, message, words):
    plant = Plant(scenario, 1e-3)
    with pytest.raises(CommandRefused, match=re.escape(words)):
        apply_command(plant, _ports(plant)[topic], message)
    for _ in range(10):
        plant.step()
    assert _joint_states(plant).position[1] == START_RAD


def test_joint_commands_and_servo_jp_steer_the_bend_beside_the_insertion(scenario):
    """A bend velocity on joint_commands holds (0.5 rad/s for 0.1 s: 0.05 rad); servo_jp without
    names gives measured_js' joints, insertion and bend, in that order; setpoint_js carries the bend."""
    plant = Plant(scenario, 1e-3)
    ports = _ports(plant)
    assert apply_command(plant, ports["joint_commands"], _joint_state_bytes(["bend", "insertion"], [], [0.5, 0.0])) == 2
    for _ in range(100):
        plant.step()
    states = _joint_states(plant)
    assert states.names == ("insertion", "bend")
    assert states.position[1] == pytest.approx(START_RAD + 0.05, abs=1e-12) and states.velocity[1] == pytest.approx(0.5)
    assert apply_command(plant, ports["servo_jp"], _joint_state_bytes([], [1.0, -1.2])) == 2
    for _ in range(300):
        plant.step()
    assert _joint_states(plant).position[1] == pytest.approx(-1.2, abs=1e-12)
    encoder = OutputEncoder(scenario.instrument.n_nodes, False, plant.bend_joints)
    setpoint = cdr.read_joint_state(encoder.encode(ports["setpoint_js"], plant.output()))
    assert setpoint.names == ("insertion", "bend") and setpoint.position[1] == pytest.approx(-1.2, abs=1e-12)


def test_disable_holds_the_section_and_reset_brings_it_back_to_its_configured_angle(scenario):
    plant = Plant(scenario, 1e-3)
    apply_command(plant, _ports(plant)["bend_cmd"], _float64(-1.0))
    for _ in range(100):
        plant.step()
    plant.disable()
    held = _joint_states(plant).position[1]
    with pytest.raises(Disabled):
        apply_command(plant, _ports(plant)["bend_cmd"], _float64(-1.2))
    for _ in range(100):
        plant.step()
    assert held == pytest.approx(START_RAD + 0.1 * MAX_RATE_RAD_S, abs=1e-12)
    assert _joint_states(plant).position[1] == held
    plant.enable()
    plant.reset()
    states = _joint_states(plant)
    assert states.position[1] == START_RAD and states.velocity[1] == 0.0
    assert plant.model.tube.segments[1].radius_m == pytest.approx(0.5, rel=1e-12)


def test_bend_cmd_goes_through_the_command_link_and_the_joint_sensors_leave_the_bend_exact():
    scenario = _scenario("link={commands: {delay_s: 0.05}}")
    scenario = load_scenario("fine_arc_settled", merge(scenario.data, parse_override(
        "sensors={seed: 2, joint_position: {noise_std: 1.0e-3}, joint_velocity: {noise_std: 1.0e-3}, "
        "joint_effort: {noise_std: 1.0e-3}}")))
    plant = Plant(scenario, 1e-3)
    impairments = Impairments(scenario, 1e-3, 0.01)
    bend_cmd = _ports(plant)["bend_cmd"]
    assert impairments.send(0.1, bend_cmd, _float64(-1.0)) == pytest.approx(0.15, abs=1e-12)
    out = plant.output()
    impairments.capture(out)
    measured = dict((p.name, np.array(v)) for p, v, _ in impairments.outputs_due(1.0))["joint_states"]
    exact = _ports(plant)["joint_states"].values(out)
    bend_columns = [1, 3, 5]  # position, velocity, effort of the second joint
    assert np.array_equal(measured[bend_columns], exact[bend_columns])
    assert np.all(measured[[0, 2, 4]] != exact[[0, 2, 4]])


def test_a_plant_without_a_bending_section_has_no_bend_ports_and_refuses_the_bend_joint():
    plant = Plant(load_scenario("fine_arc_settled"), 1e-3)
    assert plant.bend_joints == () and "bend_cmd" not in _ports(plant)
    with pytest.raises(CommandRefused, match=re.escape("names ['bend'], not the joint 'insertion'")):
        apply_command(plant, _ports(plant)["joint_commands"], _joint_state_bytes(["bend"], [0.1]))


def test_a_model_that_turns_the_section_s_plane_gets_joint_bend_plane_and_its_command(scenario, monkeypatch):
    """The spatial model's plane steering is the physics' (set_bend_plane); the plant's side is
    checked here on the planar model made to turn it, with a set_bend_plane that records its calls: the joint and
    tube/bend_plane_cmd appear, the plane moves at the section's max rate to the command and each
    step's plane and its rate reach the model."""
    from flex_instrument_sim.physics import InstrumentInTube
    planes = []
    monkeypatch.setattr(InstrumentInTube, "set_bend_plane",
                        lambda model, plane_rad, rate_rad_s: planes.append((plane_rad, rate_rad_s)))
    monkeypatch.setattr(InstrumentInTube, "turns_bend_plane", classmethod(lambda cls: True))
    plant = Plant(scenario, 1e-3)
    assert plant.bend_joints == ("bend", "bend_plane")
    ports = _ports(plant)
    apply_command(plant, ports["bend_plane_cmd"], _float64(0.1))
    for _ in range(100):
        plant.step()
    assert planes[0][0] == pytest.approx(1e-3 * MAX_RATE_RAD_S, abs=1e-15) and planes[-1][0] == pytest.approx(0.1, abs=1e-12)
    # the wall turns at the shaper's rate while the plane moves (the contact's wall velocity), at rest after
    assert planes[0][1] == pytest.approx(MAX_RATE_RAD_S, rel=1e-12) and planes[-1][1] == 0.0
    # set at each step while it moves and once as it comes to rest (its rate to 0), not after
    assert len(planes) == math.ceil(0.1 / (1e-3 * MAX_RATE_RAD_S)) + 1
    states = _joint_states(plant)
    assert states.names == ("insertion", "bend", "bend_plane") and states.position[2] == pytest.approx(0.1, abs=1e-12)


def test_the_spatial_steered_outline_is_the_tube_rebuilt_at_the_angle_and_plane(scenario):
    """SteeredOutline with spatial (the spatial plant's tube/markers) at three angles (0 among them)
    and three planes: nine lines along the 3-D wall, each within 1e-7 m of those of the tube
    rebuilt at that angle and plane (the rebuilt tube's own sampling lies within about 2e-8 m of
    its exact centre line); arc lengths along it within 5e-6 m of the rebuilt tube's; a planar
    outline refuses another plane by name; the figures draw the plane its shapes span."""
    from flex_instrument_sim.core.outline import SteeredOutline, tube_lines
    outline = SteeredOutline(scenario.tube, scenario.bending, spatial=True)
    for angle in (0.0, math.radians(-60.0), math.radians(30.0)):
        for plane in (0.0, 0.4, -1.2):
            rebuilt = tube_lines(scenario.tube.bent(scenario.bending, angle, plane), spatial=True)
            mine = outline.lines(angle, plane)
            assert len(mine) == len(rebuilt) == 9
            for (name, points), (their_name, theirs) in zip(mine, rebuilt):
                assert name == their_name and points.shape == theirs.shape == (theirs.shape[0], 3), name
                assert np.max(np.abs(points - theirs)) < 1e-7, (name, angle, plane)
    # arc lengths along it (the report's tip travel) of points on the rebuilt tube's centre line
    rebuilt = scenario.tube.bent(scenario.bending, math.radians(-60.0), 0.4)
    points = np.array([rebuilt.pose_at_3d(s)[0] for s in np.linspace(0.05, rebuilt.length_m - 0.05, 40)])
    along = outline.arc_lengths(points, np.full(40, math.radians(-60.0)), np.full(40, 0.4))
    assert np.max(np.abs(along - rebuilt.arc_lengths_3d(points))) < 5e-6
    with pytest.raises(ValueError, match="plane 0.4 rad leaves the XY plane"):
        SteeredOutline(scenario.tube, scenario.bending).lines(0.0, 0.4)
    # the figures' view: the tube straight as configured, with a shape bent in the XY plane XY, with
    # one turned toward -Z the XZ plane
    from flex_instrument_sim.analysis.figures import view_axes
    straight = _scenario("tube.segments[1].bending.angle_deg=0")
    steered = SteeredOutline(straight.tube, straight.bending, spatial=True)
    assert view_axes(straight.tube, [steered.lines(math.radians(-60.0), 0.0)]) == (0, 1)
    assert view_axes(straight.tube, [steered.lines(math.radians(-60.0), 0.5 * math.pi)]) == (0, 2)


def test_the_steered_outline_is_the_tube_rebuilt_at_the_angle(scenario):
    """SteeredOutline (tube/markers, the figures, the report's tip travel) at 0 and -60 deg: its
    lines within 1e-7 m of those of the tube rebuilt at that angle, and the arc lengths of points
    up to 2.5 mm off its centre line within 5e-6 m of the rebuilt tube's closest points."""
    from flex_instrument_sim.core.outline import SteeredOutline, tube_lines
    from flex_instrument_sim.physics import Tube
    outline = SteeredOutline(scenario.tube, scenario.bending)
    rng = np.random.default_rng(3)
    for angle in (0.0, math.radians(-60.0)):
        tube = Tube(scenario.bending.segments_at(scenario.tube.segments, angle), scenario.tube.inner_offset_m,
                    scenario.tube.outer_offset_m)
        for (name, mine), (theirs_name, theirs) in zip(outline.lines(angle), tube_lines(tube)):
            assert name == theirs_name and mine.shape == theirs.shape and np.max(np.abs(mine - theirs)) < 1e-7, name
        poses = [tube.pose_at(s) for s in rng.uniform(0.0, tube.length_m, 100)]
        offsets = rng.uniform(-2.5e-3, 2.5e-3, 100)
        points = np.array([p + d * np.array([-math.sin(h), math.cos(h)]) for (p, h), d in zip(poses, offsets)])
        assert np.max(np.abs(outline.arc_lengths(points, np.full(100, angle)) - tube.arc_lengths(points))) < 5e-6
