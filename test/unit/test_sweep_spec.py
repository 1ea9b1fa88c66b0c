"""Sweep files validated once at load, case ids, and the results table and figures (no Dask here:
test/integration/test_sweep.py runs the cases)."""

import csv

import pytest

from flex_instrument_sim.apps.sweep import Case, CaseOutcome, case_id_for
from flex_instrument_sim.apps.sweep_results import flatten, write_results
from flex_instrument_sim.apps.sweep_spec import SpecError, load_spec
from flex_instrument_sim.core.config import load_scenario, parse_override, value_text

BASE = "base: fine_arc_mu02\n"


@pytest.mark.parametrize("text, message", [
    (BASE + "grid: {friction.mu: [0.1]}\nrepeat: 2\n", "unknown key 'repeat' (allowed here: base, grid, cases, until_s)"),
    ("grid: {friction.mu: [0.1]}\n", "base is missing"),
    ("base: no_such_case\ngrid: {friction.mu: [0.1]}\n", "base = 'no_such_case' is neither a file relative to it"),
    (BASE, "neither grid: nor cases: is given"),
    (BASE + "grid: {friction.mu: [0.1]}\ncases: [{friction.mu: 0.1}]\n", "both grid: and cases: are given"),
    (BASE + "grid: {friction.mu: []}\n", "grid.friction.mu = [] must be a non-empty list of values"),
    (BASE + "grid: {friction.mu: 0.1}\n", "grid.friction.mu = 0.1 must be a non-empty list of values"),
    (BASE + "grid: {friction.mu: [0.1, 0.10]}\n", "grid.friction.mu lists 0.1 twice"),
    (BASE + "grid: [friction.mu]\n", "grid = ['friction.mu'] must be a mapping of dotted keys to lists of values"),
    (BASE + "grid: {'friction..mu': [0.1]}\n", "grid key 'friction..mu' must be a dotted scenario key"),
    (BASE + "grid: {friction.muu: [0.1]}\n", "grid case friction.muu=0.1: "),
    (BASE + "grid: {friction.mu: [0.1, 11]}\n", "grid case friction.mu=11: "),
    (BASE + "cases: []\n", "cases = [] must be a non-empty list of mappings"),
    (BASE + "cases: [{friction.mu: 0.1}, {}]\n", "cases[1] = {} must be a non-empty mapping of dotted keys to values"),
    (BASE + "cases: [{friction.mu: 0.1}, {friction.mu: 0.1}]\n", "cases[1] repeats cases[0] (friction.mu=0.1)"),
    (BASE + "cases: [{friction.mu: 0.1}, {instrument.material: gold}]\n",
     "cases[1] (instrument.material=gold): "),
    (BASE + "until_s: 0\ncases: [{friction.mu: 0.1}]\n", "until_s = 0 must be a positive number of simulated seconds"),
    ("- base\n", "the top level is a list; a sweep is a mapping of keys (base:, grid: or cases:, until_s:)"),
])
def test_a_bad_sweep_file_is_refused_naming_the_file_the_key_and_the_value(tmp_path, text, message):
    spec = tmp_path / "sweep.yaml"
    spec.write_text(text)
    with pytest.raises(SpecError) as caught:
        load_spec(spec)
    assert str(caught.value).startswith(f"{spec}: ")
    assert message in str(caught.value)
    assert "\n" not in str(caught.value)


def test_the_scenario_loaders_own_words_follow_the_case(tmp_path):
    spec = tmp_path / "sweep.yaml"
    spec.write_text(BASE + "cases: [{friction.mu: 0.1}, {instrument.material: gold}]\n")
    with pytest.raises(SpecError, match=r"fine_arc_mu02.yaml: instrument.material = 'gold' is not one of "
                                        r"stainless_steel, kevlar, nylon$"):
        load_spec(spec)


def test_a_grid_is_the_cartesian_product_in_the_files_order(tmp_path):
    spec = tmp_path / "sweep.yaml"
    spec.write_text(BASE + "until_s: 0.5\ngrid:\n  instrument.material: [stainless_steel, nylon]\n"
                    "  friction.mu: [0.1, 0.3, 1.0e-1]\n")
    with pytest.raises(SpecError, match="grid.friction.mu lists 0.1 twice"):
        load_spec(spec)
    spec.write_text(spec.read_text().replace("1.0e-1", "1.0e-4"))
    loaded = load_spec(spec)
    assert loaded.keys == ("instrument.material", "friction.mu")
    assert [c.case_id for c in loaded.cases[:3]] == [
        "friction.mu=0.1__instrument.material=stainless_steel", "friction.mu=0.3__instrument.material=stainless_steel",
        "friction.mu=0.0001__instrument.material=stainless_steel"]
    assert len(loaded.cases) == 6 and all(c.until_s == 0.5 for c in loaded.cases)
    last = loaded.cases[-1]
    assert last.scenario.friction.kinetic_coefficient == 1e-4 and last.scenario.instrument.section.bending_stiffness_nm2 < 1e-4
    assert last.overrides == {"instrument.material": "nylon", "friction.mu": 1e-4}


def test_cases_may_set_different_keys_and_the_base_is_found_beside_the_file(tmp_path):
    (tmp_path / "mine.yaml").write_text("extends: fine_arc_mu02\nname: mine\n")
    spec = tmp_path / "sweep.yaml"
    spec.write_text("base: mine.yaml\ncases:\n  - {friction.mu: 0.4}\n  - {instrument.elements: 12, friction.mu: 0.2}\n")
    loaded = load_spec(spec)
    assert loaded.base == tmp_path / "mine.yaml" and loaded.until_s is None
    assert loaded.keys == ("friction.mu", "instrument.elements")
    assert [c.scenario.name for c in loaded.cases] == ["mine", "mine"]
    assert loaded.cases[1].scenario.instrument.n_elements == 12


def test_the_packaged_sweep_loads_by_name():
    loaded = load_spec("fine_arc_mu_material")
    assert len(loaded.cases) == 9 and loaded.until_s == 30.0
    assert loaded.keys == ("friction.mu", "instrument.material")


def test_a_case_id_is_spelled_out_or_made_safe_and_hashed():
    assert case_id_for({"instrument.material": "nylon", "friction.mu": 0.3}) == \
        "friction.mu=0.3__instrument.material=nylon"
    listed = case_id_for({"drive.profile": [{"hold": {"duration_s": 1.0}}]})
    assert listed[:-10] == "drive.profile=-hold-duration_s-1.0-"  # then the hash
    long = case_id_for({f"instrument.key_{i}": "x" * 20 for i in range(5)})
    assert len(long) == 96 and long != case_id_for({f"instrument.key_{i}": "y" * 20 for i in range(5)})
    with pytest.raises(ValueError, match="case id '../up' cannot name a folder"):
        Case("../up", load_scenario("fine_arc_mu02"))


def test_an_override_value_reads_back_as_given():
    for value in (0.3, 1e-05, True, "nylon", [0.1, 0.2], {"hold": {"duration_s": 1.0}}):
        assert parse_override(f"a.b={value_text(value)}") == {"a": {"b": value}}


def test_the_table_has_the_keys_the_metrics_the_worker_and_the_error(tmp_path):
    scenario = load_scenario("fine_arc_mu02")

    def outcome(overrides, summary=None, error=None):
        return CaseOutcome(Case(case_id_for(overrides), scenario, overrides), "tcp://127.0.0.1:1", 0.5, summary, error)

    summary = {"scenario": "fine_arc_mu02", "peak_n": 1.0, "nodes": {"tip": 2.0}, "same": 7.0,
               "case": {"id": "-"}, "wall_time_s": 0.5, "worker": "tcp://127.0.0.1:1"}
    outcomes = [outcome({"friction.mu": 0.1}, summary),
                outcome({"friction.mu": 0.3, "instrument.material": "nylon"}, {**summary, "peak_n": 3.0}),
                outcome({"friction.mu": 0.5}, error="StepFailure: no")]
    table, figures = write_results(outcomes, tmp_path)
    with open(table, newline="") as handle:
        rows = list(csv.reader(handle))
    assert rows[0] == ["case_id", "friction.mu", "instrument.material", "scenario", "peak_n", "nodes.tip", "same",
                       "wall_time_s", "worker", "error"]
    assert rows[1][1:] == ["0.1", "", "fine_arc_mu02", "1.0", "2.0", "7.0", "0.5", "tcp://127.0.0.1:1", ""]
    assert rows[3][1:] == ["0.5", "", "", "", "", "", "0.5", "tcp://127.0.0.1:1", "StepFailure: no"]
    assert [p.name for p in figures] == ["peak_n.png"]  # the only metric that varies
    assert figures[0].stat().st_size > 5_000
    assert flatten({"a": {"b": {"c": 1}}, "d": 2}) == {"a.b.c": 1, "d": 2}
