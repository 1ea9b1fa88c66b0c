"""A bending section steered while the instrument is inside (MODEL.md §10), through the planar
model's set_bend, against known answers: quasi-static steering passes through the static
equilibria, the holding moment is dU/dtheta (EI theta / L_b for a wire along the section), and
friction acts on the slip over the moving wall."""

import math

import numpy as np
import pytest

from flex_instrument_sim.core.config import load_scenario, merge, parse_override
from flex_instrument_sim.core.simulation import run_scenario
from flex_instrument_sim.physics import DriveSetpoint
from flex_instrument_sim.physics import model as model_module
from flex_instrument_sim.physics.model import StepFailure

PAPER_SECTION_M = 0.5 * math.pi / 2  #: the paper's 90 deg arc of radius 0.5 m, as a bending section


def _scenario(angle_deg: float, mu: float = 0.0, length_m: float = PAPER_SECTION_M, elements: int = 10,
              diameters_m: tuple[float, float] = (0.004, 0.005)):
    """fine_arc_settled (SS, settled on the centre line) with its arc a bending section at angle_deg
    (turning right for angle_deg < 0), the wire long enough to reach 0.1 m into the exit."""
    return load_scenario("fine_arc_settled", _scenario_overrides(angle_deg, mu, length_m, elements, diameters_m))


def _scenario_overrides(angle_deg: float = 0.0, mu: float = 0.0, length_m: float = PAPER_SECTION_M, elements: int = 10,
                        diameters_m: tuple[float, float] = (0.004, 0.005)) -> dict:
    wire = 0.2 + length_m
    overrides = parse_override(
        f"tube={{inner_diameter_m: {diameters_m[0]}, outer_diameter_m: {diameters_m[1]}, segments: [{{line: "
        f"{{length_m: 0.1}}}}, {{bending: {{length_m: {length_m!r}, angle_deg: {angle_deg!r}}}}}, {{line: {{length_m: "
        "0.3}}]}")
    for text in (f"friction.mu={mu}", f"instrument.elements={elements}", f"instrument.length_m={wire!r}",
                 f"initial.insertion_m={wire!r}"):
        overrides = merge(overrides, parse_override(text))
    return overrides


def _steer(model, end_rad: float, duration_s: float, dt: float = 1e-3, every: int = 1):
    """Bend from the model's angle to end_rad over duration_s along a half cosine (no jolt at
    either end), the drive held where it is; yields (angle, model) after each `every` steps."""
    start, held = model.bend_angle_rad, model.insertion_m
    steps = int(round(duration_s / dt))
    for k in range(1, steps + 1):
        phase = math.pi * k / steps
        angle = start + (end_rad - start) * 0.5 * (1.0 - math.cos(phase))
        rate = (end_rad - start) * 0.5 * math.pi / duration_s * math.sin(phase)
        model.set_bend(angle, rate)
        model.step(DriveSetpoint.position(held), dt)
        if k % every == 0:
            yield angle, model


def test_quasi_static_steering_passes_through_the_static_equilibria():
    """Frictionless, the paper's arc length as a section bent from 0 to 90 deg over 10 s with the
    drive held: at 30, 60 and 90 deg the drive force and the total wall force equal those of a
    static run at that angle, started from the centre line, within 3 % or 2e-5 N."""
    model = _scenario(0.0).build_model()
    seen = {}
    for angle, steered in _steer(model, math.radians(-90.0), 10.0):
        degrees = round(-math.degrees(angle), 6)
        for target in (30.0, 60.0, 90.0):
            if target not in seen and degrees >= target - 1e-6:
                seen[target] = (steered.drive_axial_force_n, float(np.hypot(*steered.output().wall_force_n[:2])),
                                -math.degrees(angle))
    assert sorted(seen) == [30.0, 60.0, 90.0]
    for target, (drive_n, wall_n, at_deg) in seen.items():
        static = _scenario(-at_deg).build_model()
        for steered_value, static_value in ((drive_n, static.drive_axial_force_n),
                                            (wall_n, float(np.hypot(*static.output().wall_force_n[:2])))):
            assert steered_value == pytest.approx(static_value, rel=0.03, abs=2e-5), target
    assert seen[90.0][1] > 5e-3  # the wall does hold the wire in the bend


def test_holding_moment_is_ei_theta_over_length():
    """A wire along a 0.3 m section at 90 deg: joint bend's effort (bend_moment_nm) is dU/dtheta,
    by central differences of static runs at 90 +- 0.5 deg within 0.1 % (the paper's tube), and
    EI theta / L_b = 3.21e-3 N m within 5 % where the clearance is small against the section
    (Da 0.6 mm, Db 0.8 mm for the 0.5 mm wire; with the paper's 4 mm it is 9 % lower: the wire
    spreads the bend beyond the section's ends over about sqrt(clearance R))."""
    section_m, elements = 0.3, 60
    ei = _scenario(90.0, length_m=section_m).instrument.section.bending_stiffness_nm2
    expected = ei * (math.pi / 2) / section_m
    assert expected == pytest.approx(3.21e-3, rel=2e-3)
    model = _scenario(90.0, length_m=section_m, elements=elements).build_model()
    energies = [_scenario(90.0 + d, length_m=section_m, elements=elements).build_model().strain_energy_j()
                for d in (0.5, -0.5)]
    assert model.bend_moment_nm() == pytest.approx((energies[0] - energies[1]) / math.radians(1.0), rel=1e-3)
    tight = _scenario(90.0, length_m=section_m, elements=elements, diameters_m=(0.0006, 0.0008)).build_model()
    assert tight.bend_moment_nm() == pytest.approx(expected, rel=0.05)


def test_friction_opposes_the_slip_over_the_moving_wall():
    """mu 0.2, the drive held, the section bent from 0 to 90 deg in 2 s: on every node in contact,
    friction opposes the node's slip over the wall, the slip taken against the wall's material
    point under it, found from the tube's shape at two angles (the wall point at the node's arc
    length s and offset w from the centre line, not the contact kernel's velocity). (A wire on the
    inner wall of a tightening bend finds that wall shortening under it: held at the drive, it
    slides distally over it, and friction pulls it back.)"""
    model = _scenario(0.0, mu=0.2).build_model()
    checked, step_deg = 0, 1e-3
    for angle, steered in _steer(model, math.radians(-90.0), 2.0, every=250):
        out = steered.output()
        rate = steered.bend_rate_rad_s
        now, later = _scenario(math.degrees(angle)).tube, _scenario(math.degrees(angle) - step_deg).tube
        for node in np.flatnonzero(np.abs(out.tangential_force_n) > 1e-6):
            p = out.node_positions_m[node, :2]
            s = float(now.arc_lengths(p[None, :])[0])
            point, heading = now.pose_at(s)
            t, n = np.array([math.cos(heading), math.sin(heading)]), np.array([-math.sin(heading), math.cos(heading)])
            w = float((p - point) @ n)
            moved, moved_heading = later.pose_at(s)
            wall = (moved + w * np.array([-math.sin(moved_heading), math.cos(moved_heading)]) - p) / math.radians(-step_deg)
            slip = float(t @ out.node_velocities_m_s[node, :2] - rate * (t @ wall))
            if abs(slip) > 1e-4:
                assert np.sign(out.tangential_force_n[node]) == -np.sign(slip), (math.degrees(angle), node)
                checked += 1
    assert checked >= 10


def test_an_offline_run_follows_the_tube_profile_and_records_the_bend(tmp_path):
    """run_scenario steers the section by tube_profile: tube_bend_rad is the profile's angle at
    every sample (to round-off), bend_moment_nm holds it (negative for a section bent to negative
    angles), and both are columns of the CSV."""
    scenario = load_scenario("fine_arc_settled", merge(
        _scenario_overrides(), parse_override("tube_profile=[{bend: {angle_deg: -60, duration_s: 1.5}}]")))
    series = run_scenario(scenario, until_s=1.5)
    expected = [scenario.tube_profile.at(t)[0] for t in series["time_s"]]
    assert series["tube_bend_rad"] == pytest.approx(expected, abs=1e-12)
    assert series["tube_bend_rad"][-1] == pytest.approx(math.radians(-60.0))
    assert series["bend_moment_nm"][-1] < -1e-4
    series.write_csv(tmp_path / "run.csv")
    header = (tmp_path / "run.csv").read_text().splitlines()[0].split(",")
    assert header[20:22] == ["tube_bend_rad", "bend_moment_nm"]


# -- the spatial model: the section in any plane, the plane turned at run time ---------------------------------


def _spatial(angle_deg: float, plane_deg: float = 0.0, **options):
    """_scenario's case in the spatial model, its section bending in the plane plane_deg."""
    overrides = merge(_scenario_overrides(angle_deg, **options), parse_override("instrument.model=spatial"))
    return load_scenario("fine_arc_settled", merge(overrides, {"tube": {"segments": [
        {"line": {"length_m": 0.1}},
        {"bending": {"length_m": options.get("length_m", PAPER_SECTION_M), "angle_deg": angle_deg,
                     "plane_deg": plane_deg}},
        {"line": {"length_m": 0.3}}]}}))


def _about_x(plane_rad: float) -> np.ndarray:
    c, s = math.cos(plane_rad), math.sin(plane_rad)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def test_spatial_model_in_plane_0_steers_as_the_planar_one():
    """plane_deg 0, both models settled at -30 deg and bent to -60 deg in 1 s, the drive held.
    Frictionless: the spatial model's drive force, bend moment and every node's position equal the
    planar model's within 1e-4 relative (1e-9 N, 1e-12 N m, 1e-7 m absolute), z = 0 within 1e-12 m.
    With mu 0.2 the drive force and bend moment within 2 % (the spatial model's slip includes the
    wire's spin, r_o omega, as in the planar reduction of the paper's cases)."""
    for mu, rel, abs_m in ((0.0, 1e-4, 1e-7), (0.2, 0.02, 1e-4)):
        models = [scenario.build_model() for scenario in (_scenario(-30.0, mu=mu), _spatial(-30.0, mu=mu))]
        for model in models:
            for _ in _steer(model, math.radians(-60.0), 1.0, every=1000):
                pass
        planar, spatial = models
        assert spatial.bend_angle_rad == planar.bend_angle_rad == pytest.approx(math.radians(-60.0))
        assert spatial.drive_axial_force_n == pytest.approx(planar.drive_axial_force_n, rel=rel, abs=1e-9), mu
        assert spatial.bend_moment_nm() == pytest.approx(planar.bend_moment_nm(), rel=rel, abs=1e-12), mu
        assert abs(planar.bend_moment_nm()) > 1e-4
        positions = spatial.output().node_positions_m
        assert positions[:, :2] == pytest.approx(planar.output().node_positions_m[:, :2], abs=abs_m), mu
        assert np.abs(positions[:, 2]).max() < 1e-12


def test_spatial_plane_turned_turns_the_instrument_about_the_tube_axis():
    """Frictionless, the section at -60 deg: its plane turned from 0 to 90 deg over 2 s
    (set_bend_plane, along a half cosine), the drive held. Every node ends where the settled
    plane-0 wire's node is turned by 90 deg about the entry axis X (the section's start tangent):
    within 1 mm at once (the tip travels 0.53 m; the rest is the wire's lag behind the wall), and
    within 1e-9 m once settled (solve_static), with the drive force and the holding moment those of
    the plane-0 wire within 1e-6."""
    model = _spatial(-60.0).build_model()
    start = model.output().node_positions_m
    force, moment = model.drive_axial_force_n, model.bend_moment_nm()
    held, duration_s, steps = model.insertion_m, 2.0, 2000
    for k in range(1, steps + 1):
        phase = math.pi * k / steps
        model.set_bend_plane(0.25 * math.pi * (1.0 - math.cos(phase)), 0.25 * math.pi ** 2 / duration_s * math.sin(phase))
        model.step(DriveSetpoint.position(held), 1e-3)
    assert model.bend_plane_rad == pytest.approx(0.5 * math.pi)
    turned = start @ _about_x(0.5 * math.pi).T
    assert np.linalg.norm(turned[-1] - start[-1]) > 0.5
    assert np.abs(model.output().node_positions_m - turned).max() < 1e-3
    model.solve_static()
    assert np.abs(model.output().node_positions_m - turned).max() < 1e-9
    assert model.drive_axial_force_n == pytest.approx(force, rel=1e-6)
    assert model.bend_moment_nm() == pytest.approx(moment, rel=1e-6)


def test_spatial_holding_moment_is_ei_theta_over_length():
    """As the planar check: a 0.5 mm wire through a 0.3 m section at 90 deg bending in the plane
    45 deg, the tube tight (Da 0.6 mm, Db 0.8 mm): bend_moment_nm is EI theta / L_b within 5 %."""
    section_m = 0.3
    model = _spatial(90.0, 45.0, length_m=section_m, elements=60, diameters_m=(0.0006, 0.0008)).build_model()
    expected = model.instrument.section.bending_stiffness_nm2 * (math.pi / 2) / section_m
    assert model.bend_moment_nm() == pytest.approx(expected, rel=0.05)


def test_spatial_quasi_static_steering_passes_through_the_static_equilibria():
    """The planar check in the plane 90 deg (toward +Z, out of the XY plane): bent from 0 to 90
    deg over 10 s, frictionless, the drive held; at 30, 60 and 90 deg the drive force and the
    total wall force equal those of a static spatial run at that angle within 3 % or 2e-5 N."""
    model = _spatial(0.0, 90.0).build_model()
    seen = {}
    for angle, steered in _steer(model, math.radians(-90.0), 10.0):
        degrees = round(-math.degrees(angle), 6)
        for target in (30.0, 60.0, 90.0):
            if target not in seen and degrees >= target - 1e-6:
                seen[target] = (steered.drive_axial_force_n, float(np.linalg.norm(steered.output().wall_force_n)),
                                -math.degrees(angle))
    assert sorted(seen) == [30.0, 60.0, 90.0]
    for target, (drive_n, wall_n, at_deg) in seen.items():
        static = _spatial(-at_deg, 90.0).build_model()
        for steered_value, static_value in ((drive_n, static.drive_axial_force_n),
                                            (wall_n, float(np.linalg.norm(static.output().wall_force_n)))):
            assert steered_value == pytest.approx(static_value, rel=0.03, abs=2e-5), target
    assert seen[90.0][1] > 5e-3
    assert abs(model.output().node_positions_m[-1, 1]) < 1e-9  # it bent toward -Z, out of the XY plane


def test_an_offline_spatial_run_follows_the_tube_profile_and_records_the_plane(tmp_path):
    """run_scenario steers the spatial model's section by tube_profile (bend, then bend_plane):
    tube_bend_rad and tube_bend_plane_rad are the profile's at every sample (to round-off), the
    tip ends bent toward -Z (angle < 0 in the plane 90 deg), and the CSV has both columns."""
    scenario = load_scenario("fine_arc_settled", merge(merge(_scenario_overrides(), parse_override(
        "tube_profile=[{bend: {angle_deg: -60, duration_s: 1.2}}, {bend_plane: {plane_deg: 90, duration_s: 0.5}}]")),
        parse_override("instrument.model=spatial")))
    series = run_scenario(scenario, until_s=1.7)
    times = series["time_s"]
    assert series["tube_bend_rad"] == pytest.approx([scenario.tube_profile.at(t)[0] for t in times], abs=1e-12)
    assert series["tube_bend_plane_rad"] == pytest.approx([scenario.tube_profile.plane_at(t)[0] for t in times],
                                                          abs=1e-12)
    assert series["tube_bend_plane_rad"][-1] == pytest.approx(math.pi / 2)
    assert series["bend_moment_nm"][-1] < -1e-4
    assert series["tip_z_m"][-1] < -0.1
    series.write_csv(tmp_path / "run.csv")
    header = (tmp_path / "run.csv").read_text().splitlines()[0].split(",")
    assert {"tube_bend_rad", "bend_moment_nm", "tube_bend_plane_rad"} <= set(header)


def test_set_bend_plane_is_refused_where_the_plane_cannot_turn():
    """The planar model keeps its section in the XY plane: set_bend_plane to another plane (or at
    a rate) is refused in one line and changes nothing; a model whose tube has no bending section
    refuses set_bend and set_bend_plane."""
    model = _scenario(-30.0).build_model()
    model.set_bend_plane(0.0)  # its own plane: nothing to do
    for plane_rad, rate in ((0.1, 0.0), (0.0, 0.2)):
        with pytest.raises(ValueError, match=r"^set_bend_plane: this model bends the section in plane 0 rad only"):
            model.set_bend_plane(plane_rad, rate)
    assert (model.bend_plane_rad, model.bend_plane_rate_rad_s) == (0.0, 0.0)
    fixed = load_scenario("fine_arc_settled").build_model()
    for call in (lambda: fixed.set_bend(0.1), lambda: fixed.set_bend_plane(0.1)):
        with pytest.raises(ValueError, match=r"^set_bend(_plane)?: this model's tube has no bending section$"):
            call()


def test_a_bend_or_plane_that_is_not_finite_is_refused_by_name():
    """set_bend and set_bend_plane name a NaN or infinite angle or rate (not as a radius), and the
    section stays where it was."""
    model = _scenario(-30.0).build_model()
    before = (model.bend_angle_rad, model.bend_rate_rad_s)
    for angle, rate, message in ((math.nan, 0.0, "the angle must be finite"), (0.1, math.inf, "the rate must be finite")):
        with pytest.raises(ValueError, match=rf"^set_bend: {message} \(rad"):
            model.set_bend(angle, rate)
    assert (model.bend_angle_rad, model.bend_rate_rad_s) == before
    with pytest.raises(ValueError, match=r"^set_bend_plane: the plane and its rate must be finite .* nan$"):
        model.set_bend_plane(0.0, math.nan)


def _fast_steer(model, h: float, end_rad: float, duration_s: float) -> None:
    """Steer at 90 deg/s (a bending section's max rate here) from the model's angle toward end_rad,
    then hold it there, the drive held, in steps of h (s) for duration_s."""
    rate, angle, held = math.radians(90.0), model.bend_angle_rad, model.insertion_m
    for _ in range(int(round(duration_s / h))):
        target = min(angle + rate * h, end_rad)
        model.set_bend(target, (target - angle) / h)
        angle = target
        model.step(DriveSetpoint.position(held), h)


def test_steering_fast_with_much_friction_converges_by_backtracking(monkeypatch):
    """fine_arc_settled with its arc a bending section at -90 deg, mu = 0.5, straightened toward
    -60 deg at 90 deg/s, the drive held, in steps of 0.1 ms: plain Newton cycles between free and
    contact at the tip at every substep of some steps (the first at 73.8 ms; without the last
    resort, advance_backtracking, the run fails there); with it the run completes, every node ends inside the tube at -60
    deg (within b = 2.5 mm of its centre line, plus 0.1 mm of wall compression), and the tip ends
    within 1 mm of a run in steps of 1 ms (which plain Newton converges; its error is about first
    order in the step: 0.4 mm between them)."""
    overrides = merge(parse_override(
        f"tube.segments=[{{line: {{length_m: 0.1}}}}, {{bending: {{length_m: {PAPER_SECTION_M!r}, angle_deg: -90}}}}, "
        "{line: {length_m: 0.3}}]"), parse_override("friction.mu=0.5"))
    scenario = load_scenario("fine_arc_settled", overrides)
    end_rad = math.radians(-60.0)
    with monkeypatch.context() as without:  # the tiers before the last resort alone
        def give_up(*args, **kwargs):
            raise StepFailure("no last resort")
        without.setattr(model_module, "advance_backtracking", give_up)
        with pytest.raises(StepFailure, match="no last resort"):
            _fast_steer(scenario.build_model(), 1e-4, end_rad, 0.5)
    tips = []
    for h in (1e-4, 1e-3):
        model = scenario.build_model()
        _fast_steer(model, h, end_rad, 0.5)
        assert model.bend_angle_rad == pytest.approx(end_rad, abs=1e-12)
        tube = scenario.tube.bent(scenario.bending, end_rad)
        nodes = model.output().node_positions_m
        assert max(tube.closest_point(p).offset_m for p in nodes) < tube.outer_offset_m + 1e-4
        tips.append(nodes[-1])
    assert np.linalg.norm(tips[0] - tips[1]) < 1e-3


def test_spatial_plane_turned_fast_with_much_friction_converges_by_backtracking():
    """spatial_arc_rotation_mu05 (mu = 0.5) at 5 elements, fully inserted, its arc a bending
    section at 90 deg in the plane 90 deg (toward +Z: the same arc), the plane turned by -0.3 rad
    at 90 deg/s in steps of 1 ms, the drive held: it failed at 5 ms without the last resort and at
    106 ms with it at the solver's own 25 iterations; with twice those it completes, the plane
    there, every node inside the tube as turned (within b = 2.5 mm of its centre line, plus 0.1 mm)."""
    scenario = load_scenario("spatial_arc_rotation_mu05", merge(parse_override(
        f"tube.segments=[{{line: {{length_m: 0.1}}}}, {{bending: {{length_m: {PAPER_SECTION_M!r}, angle_deg: 90, "
        "plane_deg: 90}}, {line: {length_m: 0.3}}]"),
        {"instrument": {"elements": 5}, "initial": {"shape": "centre_line", "insertion_m": 1.0},
         "drive": {"profile": [{"hold": {"duration_s": 0.1}}]}}))
    model = scenario.build_model()
    rate, plane, goal, held = math.radians(90.0), model.bend_plane_rad, model.bend_plane_rad - 0.3, model.insertion_m
    for _ in range(300):
        target = max(plane - rate * 1e-3, goal)
        model.set_bend_plane(target, (target - plane) / 1e-3)
        plane = target
        model.step(DriveSetpoint.position(held), 1e-3)
    assert model.bend_plane_rad == goal
    tube = scenario.tube.bent(scenario.bending, scenario.bending.angle_rad, goal)
    offsets = [np.linalg.norm(tube.closest_point_3d(p).offset_m) for p in model.output().node_positions_m]
    assert max(offsets) < tube.outer_offset_m + 1e-4
