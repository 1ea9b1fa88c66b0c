"""`study steering` cut down (angles 0, 90 and 180 deg): at 90 deg the bending section is the
paper's arc (the same run as fine_arc_settled), the backlash and the peak drive force grow with the
bend angle, bending while the sine goes on makes each cycle's backlash larger than the last, and
the study writes its tables, figures and report."""

import csv
import math
from dataclasses import replace

import pytest

from flex_instrument_sim.apps.study_steering import (
    STEERED_CASE, SteeringStudy, case_id, run_steering_study, write_steering_report,
)
from flex_instrument_sim.analysis.run_outputs import summarise
from flex_instrument_sim.core.config import load_scenario
from flex_instrument_sim.core.simulation import run_scenario

CUT_DOWN = replace(SteeringStudy(), angles_deg=(0.0, 90.0, 180.0), steered_cycles=4)


def test_backlash_grows_with_the_bend_and_90_deg_is_the_papers_arc(tmp_path):
    results = run_steering_study(tmp_path, CUT_DOWN)
    assert list(results) == [case_id(a) for a in CUT_DOWN.angles_deg] + [STEERED_CASE]
    report = write_steering_report(results, tmp_path, CUT_DOWN).read_text()
    with open(tmp_path / "steering_study.csv") as handle:
        table = {float(row["bend_deg"]): row for row in csv.DictReader(handle)}
    paper = load_scenario("fine_arc_settled")
    reference = summarise(paper, run_scenario(paper))
    assert float(table[90.0]["backlash_mm"]) == pytest.approx(1e3 * reference["backlash_m"], rel=1e-6)
    assert float(table[90.0]["section_radius_m"]) == pytest.approx(0.5, rel=1e-9)
    backlash = [float(table[a]["backlash_mm"]) for a in CUT_DOWN.angles_deg]
    drive = [float(table[a]["peak_drive_force_n"]) for a in CUT_DOWN.angles_deg]
    assert backlash[0] < backlash[1] < backlash[2] and drive[0] < drive[1] < drive[2]
    for figure in ("steering_against_bend.png", "steering_loops.png"):
        assert (tmp_path / figure).stat().st_size > 10_000
    assert report.count("\n| ") == 2 + 3 + 2 + 4 and "(steering_against_bend.png)" in report
    # the steered run (0 to 120 deg over 4 cycles): the backlash grows as it bends
    with open(tmp_path / "steering_while_bending.csv") as handle:
        cycles = list(csv.DictReader(handle))
    bends = [float(c["bend_deg"]) for c in cycles]
    assert bends == pytest.approx([60.0 * (1.0 - math.cos(math.pi * (k - 0.5) / 4)) for k in range(1, 5)], abs=0.5)
    steered = [float(c["backlash_mm"]) for c in cycles]
    assert steered[3] > steered[2] > 2.0 * steered[1]
    assert (tmp_path / "steering_while_bending.png").stat().st_size > 10_000
