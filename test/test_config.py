"""The scenario loader: every packaged case loads, and bad input is refused naming key, value and range."""

from pathlib import Path

import pytest

from flex_instrument_sim.core.config import ConfigError, load_scenario, packaged_config_dir, parse_override
from flex_instrument_sim.physics import FrictionModel
from flex_instrument_sim.apps.study import PAPER_CASES


def test_every_paper_case_is_packaged_and_loads():
    names = sorted(p.stem for p in packaged_config_dir().glob("*.yaml"))
    assert names == sorted(PAPER_CASES)
    for name in names:
        scenario = load_scenario(f"{name}.yaml")
        assert scenario.name == name
        assert scenario.instrument.n_elements == 10
        assert scenario.duration_s > 100.0  # 1 m at 10 mm/s, then the fine-manipulation phases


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
    text = "tube: {segments: [{line: {length_m: 0.1}}, {bezier: {control_points_m: [[0.1, 0.0], [0.1, 0.1], [0.2, 0.1], [0.3, 0.1]]}}]}"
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
