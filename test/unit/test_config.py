"""The scenario loader: every packaged case loads, and bad input is refused naming key, value and range."""

import dataclasses
import math
from pathlib import Path

import pytest

from flex_instrument_sim.core.config import (SCENARIO_SECTIONS, ConfigError, load_scenario, merge, packaged_config_dir,
                                         parse_override, scenario_from_dict)
from flex_instrument_sim.physics import FrictionModel, InitialShape, Line
from flex_instrument_sim.apps.study import PAPER_CASES


def test_every_paper_case_is_packaged_and_loads():
    names = sorted(p.stem for p in packaged_config_dir().glob("*.yaml"))
    # and the identification example's base, and the spatial model's example
    assert names == sorted([*PAPER_CASES, "fine_arc_settled", "spatial_arc_rotation_mu05"])
    for name in PAPER_CASES:
        scenario = load_scenario(f"{name}.yaml")
        assert scenario.name == name
        assert scenario.instrument.n_elements == 10
        assert scenario.duration_s > 100.0  # 1 m at 10 mm/s, then the fine-manipulation phases
    settled = load_scenario("fine_arc_settled")
    assert settled.duration_s == 2.0 and settled.initial.insertion_m == 1.0
    assert settled.initial.shape is InitialShape.CENTRE_LINE and settled.friction.kinetic_coefficient == 0.2


def test_extends_merges_and_overrides():
    base, fine = load_scenario("insertion_arc_mu0.yaml"), load_scenario("fine_arc_mu02.yaml")
    assert fine.tube.segments == base.tube.segments
    assert fine.friction.kinetic_coefficient == pytest.approx(0.2)
    assert fine.friction.model is FrictionModel.COULOMB
    assert fine.record_every_n_steps == 2
    tuned = load_scenario("insertion_arc_mu0.yaml", parse_override("friction.mu=0.7"))
    assert tuned.friction.kinetic_coefficient == pytest.approx(0.7)


def _write(tmp_path: Path, text: str, name: str = "case.yaml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def _refusal(tmp_path: Path, text: str) -> str:
    base = (packaged_config_dir() / "insertion_arc_mu0.yaml").resolve()
    path = _write(tmp_path, f"extends: {base}\n{text}")
    with pytest.raises(ConfigError) as caught:
        load_scenario(path)
    return str(caught.value)


def test_unknown_key_is_named_with_the_allowed_keys(tmp_path):
    message = _refusal(tmp_path, "friction: {mew: 0.3}")
    assert "unknown key friction.mew" in message
    assert "mu" in message and str(tmp_path) in message


def test_out_of_range_value_names_key_value_and_range(tmp_path):
    message = _refusal(tmp_path, "friction: {mu: -0.5}")
    assert "friction.mu" in message and "-0.5" in message and "allowed [0" in message
    message = _refusal(tmp_path, "instrument: {elements: 0}")
    assert "instrument.elements = 0 is out of range: allowed [1," in message


def test_wrong_type_and_missing_key(tmp_path):
    assert "must be a number" in _refusal(tmp_path, "contact: {stiffness_n_m: stiff}")
    path = _write(tmp_path, "name: x\n")
    with pytest.raises(ConfigError, match="instrument is missing"):
        load_scenario(path)


def test_unknown_material_lists_the_known_ones(tmp_path):
    message = _refusal(tmp_path, "instrument: {material: titanium}")
    assert "titanium" in message and "stainless_steel" in message


def test_tube_that_is_not_tangent_continuous_is_refused_naming_the_segment(tmp_path):
    text = ("tube: {segments: [{line: {length_m: 0.1}}, "
            "{bezier: {control_points_m: [[0.1, 0.0], [0.1, 0.1], [0.2, 0.1], [0.3, 0.1]]}}]}")
    message = _refusal(tmp_path, text)
    assert "tube segment 1 (bezier): not tangent-continuous" in message and "90 deg" in message


def test_extends_loop_is_refused(tmp_path):
    _write(tmp_path, "extends: b.yaml\nname: a\n", "a.yaml")
    _write(tmp_path, "extends: a.yaml\nname: b\n", "b.yaml")
    with pytest.raises(ConfigError, match="loops back"):
        load_scenario(tmp_path / "a.yaml")


def test_missing_file_and_bad_override():
    with pytest.raises(ConfigError, match="no such scenario"):
        load_scenario("does_not_exist.yaml")
    with pytest.raises(ConfigError, match="key.sub=value"):
        parse_override("friction.mu")


def _load_error(path: Path) -> str:
    with pytest.raises(ConfigError) as caught:
        load_scenario(path)
    return str(caught.value)


def test_file_that_is_not_text_is_refused_naming_the_byte(tmp_path):
    path = tmp_path / "binary.yaml"
    path.write_bytes(b"name: x\n\xff\xfe\x00")
    assert _load_error(path) == f"{path}: is not a text YAML file (byte 0xff at offset 8, line 2, is not UTF-8)"
    path.write_bytes(b"name: x\x00\n")
    assert "is not a text YAML file (character U+0000 at offset 7, line 1" in _load_error(path)


def test_yaml_that_is_not_a_scenario_mapping_is_refused_naming_the_line(tmp_path):
    message = _load_error(_write(tmp_path, "name: x\n bad: 2\n"))
    assert message.startswith(f"{tmp_path / 'case.yaml'}: not valid YAML at line 2, column 5: mapping values")
    assert "line 3: the top level is a list" in _load_error(_write(tmp_path, "# a list\n\n- name: x\n"))
    assert "line 1: the top level is the single value 'hello'" in _load_error(_write(tmp_path, "hello\n"))
    assert _load_error(_write(tmp_path, "# nothing\n")).startswith(f"{tmp_path / 'case.yaml'}: is empty")


def test_instrument_must_fit_in_the_tube(tmp_path):
    message = _refusal(tmp_path, "instrument: {diameter_m: 0.010}")
    assert message.endswith(
        "instrument.diameter_m = 0.01 must be smaller than tube.inner_diameter_m = 0.004: the instrument must fit in the tube"
    )
    message = _refusal(tmp_path, "tube: {outer_diameter_m: 0.003}")
    assert "tube.outer_diameter_m = 0.003 must be larger than inner_diameter_m = 0.004" in message


def test_drive_profile_must_stay_in_the_insertion_range(tmp_path):
    assert load_scenario("insertion_arc_mu0").limits.max_insertion_m == pytest.approx(1.1)  # 1 m wire + 0.1 m line
    message = _refusal(tmp_path, "drive: {profile: [{insertion: {distance_m: 50.0}}]}")
    assert message.endswith(
        "drive.profile[0] (insertion) reaches 50 m, outside the insertion range: allowed "
        "[-0.1, 1.1] m (drive.min_insertion_m .. drive.max_insertion_m; max_insertion_m not "
        "given: the instrument's length 1 m plus the tube's 0.1 m entrance straight, the farthest "
        "the guided proximal end can go)"
    )
    message = _refusal(
        tmp_path, "drive: {profile: [{insertion: {distance_m: 1.0}}, {hold: {duration_s: 1.0}}, {sine: {amplitude_m: 0.2}}]}"
    )
    assert "drive.profile[2] (sine) reaches 1.2 m" in message
    message = _refusal(
        tmp_path,
        "drive: {max_insertion_m: 1.5, profile: [{insertion: {distance_m: 1.0}}, "
        "{force: {duration_s: 1.0, force_n: 0.5}}, "  # not bounded: skipped
        "{velocity: {duration_s: 20.0, speed_m_s: -0.1}}]}",
    )
    assert message.endswith(
        "drive.profile[2] (velocity) reaches -1 m, outside the insertion range: allowed "
        "[-0.1, 1.5] m (drive.min_insertion_m .. drive.max_insertion_m)"
    )
    message = _refusal(tmp_path, "initial: {insertion_m: 1.5}")
    assert "initial.insertion_m = 1.5 is outside the insertion range" in message


def test_extends_finds_a_file_next_to_it_first_then_a_packaged_name(tmp_path):
    packaged = load_scenario("insertion_arc_mu0")
    for parent in ("insertion_arc_mu0.yaml", "insertion_arc_mu0"):
        mine = load_scenario(_write(tmp_path, f"extends: {parent}\nname: mine\n"))
        assert mine.name == "mine" and mine.tube.segments == packaged.tube.segments
    base = packaged_config_dir() / "insertion_arc_mu0.yaml"
    _write(tmp_path, f"extends: {base}\nname: local\nfriction: {{mu: 0.3}}\n", "insertion_arc_mu0.yaml")
    mine = load_scenario(_write(tmp_path, "extends: insertion_arc_mu0.yaml\nname: mine\n"))
    assert mine.friction.kinetic_coefficient == 0.3  # the file next to it, not the packaged one
    message = _load_error(_write(tmp_path, "extends: nope.yaml\nname: mine\n"))
    assert message == (
        f"{tmp_path / 'case.yaml'}: extends = 'nope.yaml' is neither a file relative to it "
        f"({tmp_path / 'nope.yaml'}) nor a packaged scenario (in {packaged_config_dir()})"
    )


@pytest.mark.parametrize(
    "content, expected",
    [
        (b"\x89PNG\r\n\x1a\n\x00\x00", "is not a text YAML file (byte 0x89 at offset 0"),
        (b"name: [x\n", "not valid YAML at line 2, column 1"),
        (b"- name: x\n", "line 1: the top level is a list"),
        (b"", "is empty"),
        (b"extends: insertion_arc_mu0\ninstrument: {diameter_m: 0.010}\n", "instrument.diameter_m = 0.01 must be smaller"),
        (b"extends: insertion_arc_mu0\ndrive: {profile: [{insertion: {distance_m: 50.0}}]}\n", "reaches 50 m"),
        (b"extends: nope\n", "extends = 'nope' is neither a file relative to it"),
        ((packaged_config_dir() / "insertion_arc_mu0.yaml").read_bytes()[:300], "instrument is missing"),
        (b"name: x\ninstrument: {length_m: 1.0, elements: 10, diameter_m: 0.0005, material: unobtanium}\n",
         "unobtanium"),
        (b"\xef\xbb\xbfname: [\x00]\n", "is not a text YAML file"),
    ],
    ids=["binary", "bad yaml", "list", "empty", "too thick", "too far", "extends nowhere", "truncated",
         "unknown material", "control character"],
)
def test_cli_answers_bad_input_with_one_line_and_exit_2(tmp_path, capsys, content, expected):
    from flex_instrument_sim.apps.cli import main

    path = tmp_path / "bad.yaml"
    path.write_bytes(content)
    assert main(["simulate", str(path), "--out", str(tmp_path / "out"), "--quiet"]) == 2
    captured = capsys.readouterr()
    assert captured.out == "" and captured.err.count("\n") == 1
    assert captured.err.startswith(f"flex-instrument-sim: {path}: ") and expected in captured.err
    assert not (tmp_path / "out").exists()


def test_cli_refuses_an_override_that_is_not_yaml(capsys, tmp_path):
    from flex_instrument_sim.apps.cli import main

    assert main(["simulate", "insertion_arc_mu0", "--out", str(tmp_path), "--set", "friction.mu=["]) == 2
    assert capsys.readouterr().err == "flex-instrument-sim: override 'friction.mu=[': '[' is not a valid YAML value\n"


def test_drive_following_keys_have_defaults_and_are_checked(tmp_path):
    limits = load_scenario("insertion_arc_mu0.yaml").limits
    assert (limits.max_jerk_m_s3, limits.max_force_rate_n_s, limits.stream_smoothing_s, limits.response_time_s) == \
        (100.0, 10.0, 0.02, 0.03)
    tuned = load_scenario("insertion_arc_mu0.yaml", parse_override("drive.max_jerk_m_s3=50")).limits
    assert tuned.max_jerk_m_s3 == 50.0
    assert "drive.max_jerk_m_s3 = 0 is out of range: allowed (0, 1e+07]" in _refusal(tmp_path, "drive: {max_jerk_m_s3: 0}")
    assert "drive.max_force_rate_n_s = -1 is out of range: allowed (0, 1e+07]" in \
        _refusal(tmp_path, "drive: {max_force_rate_n_s: -1}")
    assert "drive.stream_smoothing_s = 0 is out of range: allowed (0, 10]" in \
        _refusal(tmp_path, "drive: {stream_smoothing_s: 0}")
    assert "drive.response_time_s" in _refusal(tmp_path, "drive: {response_time_s: fast}")


def _two_arcs(tmp_path, segment_friction: str = "{mu: 0.6}", extra: str = "") -> Path:
    """insertion_arc_mu0 with mu 0.2 and its arc given segment_friction."""
    path = tmp_path / "two.yaml"
    path.write_text(f"extends: insertion_arc_mu0.yaml\nname: two\nfriction: {{mu: 0.2{extra}}}\ntube:\n"
                    "  inner_diameter_m: 0.004\n  outer_diameter_m: 0.005\n  segments:\n"
                    "    - line: {length_m: 0.1}\n"
                    f"    - arc: {{radius_m: 0.5, angle_deg: -90, friction: {segment_friction}}}\n"
                    "    - line: {length_m: 0.3}\n")
    return path


def test_segment_friction_merges_over_the_top_level_section(tmp_path):
    """A segment's friction: gives only mu; the others keep the top-level pair; the blend defaults
    to 5 mm and is set in the top-level section; a uniform tube has no pairs (the uniform path)."""
    scenario = load_scenario(_two_arcs(tmp_path))
    law = scenario.friction
    assert law.segment_coefficients == ((0.2, 0.2), (0.6, 0.6), (0.2, 0.2)) and law.varies_along
    assert law.blend_m == 0.005 and law.regularisation_s_m == 1e3
    assert load_scenario(_two_arcs(tmp_path, extra=", friction_blend_m: 0.01")).friction.blend_m == 0.01
    plain = load_scenario("fine_arc_mu02.yaml").friction
    assert plain.segment_coefficients == () and not plain.varies_along


def test_set_reaches_list_items():
    """--set tube.segments[1].arc.friction.mu=0.6 (and the arc's angle) on a packaged scenario."""
    overrides = parse_override("tube.segments[1].arc.friction.mu=0.6")
    assert overrides == {"tube": {"segments": {1: {"arc": {"friction": {"mu": 0.6}}}}}}
    overrides = merge(overrides, parse_override("tube.segments[1].arc.angle_deg=-45"))
    scenario = load_scenario("fine_arc_mu02.yaml", overrides)
    assert scenario.friction.segment_coefficients == ((0.2, 0.2), (0.6, 0.6), (0.2, 0.2))
    assert scenario.tube.segments[1].angle_rad == pytest.approx(-math.pi / 4)
    with pytest.raises(ConfigError, match=r"override segments\[5\]: segments has 3 items \(indices 0 \.\. 2\)"):
        load_scenario("fine_arc_mu02.yaml", parse_override("tube.segments[5].line.length_m=0.2"))
    with pytest.raises(ConfigError, match=r"'segments\[x\]' is neither a name nor a name with list indices"):
        parse_override("tube.segments[x].line.length_m=0.2")


@pytest.mark.parametrize("segment_friction, expected", [
    ("{model: stribeck, mu_c: 0.1, mu_s: 0.2, stribeck_speed_m_s: 0.001}",
     r"tube\.segments\[1\]\.arc\.friction\.model = 'stribeck' differs from the top-level friction section's 'coulomb'"),
    ("{regularisation_s_m: 1.0e4}", r"tube\.segments\[1\]\.arc\.friction\.regularisation_s_m = 10000 differs"),
    ("{friction_blend_m: 0.01}", r"tube\.segments\[1\]\.arc\.friction\.friction_blend_m belongs to the top-level"),
    ("{mu: 11}", r"tube\.segments\[1\]\.arc\.friction\.mu = 11 is out of range: allowed \[0, 10\]"),
    ("{mu_c: 0.3}", r"unknown key tube\.segments\[1\]\.arc\.friction\.mu_c"),
])
def test_bad_segment_friction_is_refused_naming_the_key(tmp_path, segment_friction, expected):
    with pytest.raises(ConfigError, match=expected):
        load_scenario(_two_arcs(tmp_path, segment_friction))


def _bent(body: str, after: str = "{line: {length_m: 0.3}}", first: str = "{line: {length_m: 0.1}}") -> dict:
    return parse_override(f"tube.segments=[{first}, {{bending: {body}}}, {after}]")


def test_bending_section_is_an_arc_of_radius_length_over_angle():
    """bending: at angle_deg -90 an arc of radius L / theta, straight at 0; the segments after it
    follow its end; --set reaches its angle; limits and rate are kept in radians."""
    length = 0.5 * math.pi / 2
    scenario = load_scenario("fine_arc_settled", _bent(f"{{length_m: {length}, angle_deg: -90, max_rate_deg_s: 45}}"))
    arc = scenario.tube.segments[1]
    assert arc.radius_m == pytest.approx(0.5, rel=1e-12) and arc.angle_rad == pytest.approx(-math.pi / 2)
    assert scenario.tube.length_m == pytest.approx(0.1 + length + 0.3, rel=1e-6)
    bending = scenario.bending
    assert bending.segment_index == 1 and bending.max_rate_rad_s == pytest.approx(math.pi / 4)
    assert (bending.min_angle_rad, bending.max_angle_rad) == pytest.approx((-math.pi, math.pi))
    end, _ = scenario.tube.pose_at(0.1 + length)
    assert end == pytest.approx([0.6, -0.5], abs=1e-6)  # the quarter circle of radius 0.5 from (0.1, 0)
    straight = load_scenario("fine_arc_settled", merge(_bent(f"{{length_m: {length}, angle_deg: -90}}"),
                                                       parse_override("tube.segments[1].bending.angle_deg=0")))
    assert straight.tube.segments[1] == Line(length)
    assert load_scenario("fine_arc_mu02").bending is None


@pytest.mark.parametrize("override, expected", [
    (_bent("{length_m: 0.001, angle_deg: 10}"),
     r"tube\.segments\[1\]\.bending\.max_angle_deg = 180 bends it to a radius length_m / angle = 0\.0003183 m, "
     r"which must exceed Db/2 = 0\.0025 m"),
    (_bent("{length_m: 0.3}", "{helix: {radius_m: 0.1, pitch_m: 0.01, turns: 1}}"),
     r"tube\.segments\[2\] \(helix\) follows the bending section tube\.segments\[1\]: only lines and arcs"),
    (_bent("{length_m: 0.3}", "{bezier: {control_points_m: [[0, 0], [1, 0], [2, 0], [3, 0]]}}"),
     r"tube\.segments\[2\] \(bezier\) follows the bending section"),
    (_bent("{length_m: 0.3, angle_deg: 200}"), r"tube\.segments\[1\]\.bending\.angle_deg = 200 is out of range: allowed "
                                               r"\[-180, 180\]"),
    (_bent("{length_m: 0.3, plane_deg: 20}"), r"tube\.segments\[1\]\.bending\.plane_deg = 20 turns it out of the XY plane"),
    (parse_override("tube.segments=[{bending: {length_m: 0.3}}, {line: {length_m: 0.3}}]"),
     r"tube\.segments\[0\] \(bending\) is the first segment"),
])
def test_bad_bending_section_is_refused_in_one_line(override, expected):
    with pytest.raises(ConfigError, match=expected):
        load_scenario("fine_arc_settled", override)


def _steered(profile: str, rate_deg_s: float = 120.0) -> dict:
    return merge(_bent(f"{{length_m: 0.785, max_rate_deg_s: {rate_deg_s}}}"), parse_override(f"tube_profile={profile}"))


def test_tube_profile_steers_the_bending_section_smoothly():
    """bend: a half cosine from the section's angle (no jolt at either end), then bend_sine about
    where it is, hold, and after the last phase it stays."""
    profile = load_scenario("fine_arc_settled", _steered(
        "[{bend: {angle_deg: -90, duration_s: 2}}, {bend_sine: {amplitude_deg: 10, frequency_hz: 0.5, cycles: 1}}, "
        "{hold: {duration_s: 1}}]")).tube_profile
    assert profile.duration_s == pytest.approx(5.0)
    assert profile.at(0.0) == pytest.approx((0.0, 0.0)) and profile.at(2.0 - 1e-9)[1] == pytest.approx(0.0, abs=1e-6)
    assert profile.at(1.0) == pytest.approx((-math.pi / 4, -math.pi / 2 * 0.5 * math.pi / 2))
    assert profile.at(2.5) == pytest.approx((-math.pi / 2 + math.radians(10.0), 0.0), abs=1e-12)
    assert profile.at(9.0) == pytest.approx((-math.pi / 2, 0.0), abs=1e-12)


def test_tube_profile_turns_the_spatial_sections_plane():
    """bend_plane (spatial model): the plane along a half cosine from the section's plane_deg, the
    angle held meanwhile; bend then moves the angle, the plane held."""
    profile = load_scenario("fine_arc_settled", merge(_steered(
        "[{bend_plane: {plane_deg: 90, duration_s: 2}}, {bend: {angle_deg: -90, duration_s: 2}}]"),
        parse_override("instrument.model=spatial"))).tube_profile
    assert profile.turns_plane and profile.duration_s == pytest.approx(4.0)
    assert profile.plane_at(0.0) == pytest.approx((0.0, 0.0))
    assert profile.plane_at(1.0) == pytest.approx((math.pi / 4, math.pi ** 2 / 8))
    assert profile.at(1.0) == pytest.approx((0.0, 0.0))
    assert profile.plane_at(3.0) == pytest.approx((math.pi / 2, 0.0)) and profile.at(3.0)[0] == pytest.approx(-math.pi / 4)
    assert profile.plane_at(9.0) == pytest.approx((math.pi / 2, 0.0))


@pytest.mark.parametrize("override, expected", [
    (_steered("[{bend: {angle_deg: -200, duration_s: 2}}]"),
     r"tube_profile reaches -200 deg, outside the section's limits: allowed \[-180, 180\] deg"),
    (_steered("[{bend: {angle_deg: -120, duration_s: 0.5}}]"),
     r"tube_profile moves the section at up to 376\.991 deg/s, faster than its max_rate_deg_s = 120"),
    (_steered("[{bend_sine: {amplitude_deg: 30, frequency_hz: 1, cycles: 2}}]"),
     r"tube_profile moves the section at up to 188\.496 deg/s"),
    (parse_override("tube_profile=[{hold: {duration_s: 1}}]"), r"tube_profile steers a bending section, and the tube has none"),
    (_steered("[{bend_plane: {plane_deg: 90, duration_s: 1}}]"),
     r"tube_profile\[0\] \(bend_plane\) turns the section out of the XY plane: this needs instrument\.model: spatial"),
    (_steered("[{turn: {duration_s: 1}}]"), r"tube_profile\[0\] must have exactly one of bend, bend_sine, hold"),
])
def test_bad_tube_profile_is_refused_in_one_line(override, expected):
    with pytest.raises(ConfigError, match=expected):
        load_scenario("fine_arc_settled", override)


def _every_section_given(tmp_path: Path) -> Path:
    """A scenario that gives every section, none of them as its defaults (insertion_arc_mu0 has no
    initial state nor tip load, its output is the default's, and its arc here is a bending section
    that a tube_profile steers)."""
    base = (packaged_config_dir() / "insertion_arc_mu0.yaml").resolve()
    return _write(tmp_path, f"extends: {base}\ninitial: {{insertion_m: 0.05}}\ntip_load: {{force: {{force_n: [0.0, 0.01]}}}}\n"
                            "tube: {segments: [{line: {length_m: 0.1}}, {bending: {length_m: 0.785, angle_deg: -90}}, "
                            "{line: {length_m: 0.3}}]}\ntube_profile: [{bend: {angle_deg: -80, duration_s: 2}}]\n"
                            "solver: {max_iterations: 30}\noutput: {every_n_steps: 3}\n"
                            "sensors: {seed: 3}\nlink: {commands: {delay_s: 0.01}}\n", "full.yaml")


def test_the_section_list_is_every_section_the_loader_reads(tmp_path):
    """SCENARIO_SECTIONS, which the tests below go over, is what the top level allows besides the
    name and the description (the loader's own list of keys it read, in its refusal)."""
    message = _load_error(_write(tmp_path, f"extends: {_every_section_given(tmp_path)}\nextra: {{}}\n"))
    allowed = message.split("(allowed here: ")[1].rstrip(")").split(", ")
    assert sorted(allowed) == sorted(["name", "description", *SCENARIO_SECTIONS])
    assert set(load_scenario(_every_section_given(tmp_path)).data) == set(allowed)  # the base gives every one


@pytest.mark.parametrize("section", [key for key, required in SCENARIO_SECTIONS.items() if required])
def test_a_required_section_set_to_null_is_refused_naming_it(tmp_path, section):
    path = _write(tmp_path, f"extends: {_every_section_given(tmp_path)}\n{section}: null\n")
    assert _load_error(path) == f"{path}: {section} is required and may not be null"
    # required because the loader needs keys of it that have no default: given empty, one is missing
    empty = {**load_scenario(_every_section_given(tmp_path)).data, section: {}}
    with pytest.raises(ConfigError, match=rf"^empty: {section}\.\w+ is missing$"):
        scenario_from_dict(empty, "empty")


@pytest.mark.parametrize("section", [key for key, required in SCENARIO_SECTIONS.items() if not required])
def test_an_optional_section_set_to_null_is_absent(tmp_path, section):
    """null in a file that extends one with the section drops it: the scenario is the one without it."""
    full = load_scenario(_every_section_given(tmp_path))
    path = _write(tmp_path, f"extends: {_every_section_given(tmp_path)}\n{section}: null\n")
    dropped = load_scenario(path)
    without = {key: value for key, value in full.data.items() if key != section}
    absent = scenario_from_dict(without, str(path))
    assert dropped.tube.segments == absent.tube.segments  # a Tube equals only itself
    assert dataclasses.replace(dropped, tube=None) == dataclasses.replace(absent, tube=None)
    assert dataclasses.replace(dropped, tube=None) != dataclasses.replace(full, tube=None, source=str(path))


def test_a_nested_required_section_set_to_null_is_refused_naming_it(tmp_path):
    path = _write(tmp_path, f"extends: {_every_section_given(tmp_path)}\ntip_load: {{force: null}}\n")
    assert _load_error(path) == f"{path}: tip_load.force is required and may not be null"


def test_cli_refuses_a_required_section_set_to_null_in_one_line_with_exit_2(tmp_path, capsys):
    from flex_instrument_sim.apps.cli import main

    path = _write(tmp_path, "extends: fine_arc_settled\ntube: null\n")
    assert main(["simulate", str(path), "--out", str(tmp_path / "out"), "--quiet"]) == 2
    captured = capsys.readouterr()
    assert captured.out == "" and captured.err == f"flex-instrument-sim: {path}: tube is required and may not be null\n"
    assert not (tmp_path / "out").exists()
