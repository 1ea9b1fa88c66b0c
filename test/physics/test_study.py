"""The paper study's plumbing: every case runs into its folder and the report links what it drew."""

import json
import re

from flex_instrument_sim.apps.study import PAPER_CASES, run_cases, write_report


def test_study_cut_short_writes_every_case_and_a_report(tmp_path):
    results = run_cases(tmp_path, jobs=1, until_s=0.05)
    assert list(results) == list(PAPER_CASES)
    for name in PAPER_CASES:
        summary = json.loads((tmp_path / name / "summary.json").read_text())
        assert abs(summary["simulated_s"] - 0.05) < 1e-12
        assert (tmp_path / name / "timeseries.csv").stat().st_size > 0
    report = write_report(results, tmp_path, cut_short_s=0.05).read_text()
    assert "cut short at 0.05 s" in report
    images = re.findall(r"!\[[^]]*\]\(([^)]+)\)", report)
    # No sine input is reached in 0.05 s: Figs. 7-14 are drawn, 15-18 need the fine-manipulation phase.
    assert [name[:5] for name in images] == [f"fig{n:02d}" for n in range(7, 15)]
    assert all((tmp_path / name).stat().st_size > 10_000 for name in images)
    table = [line for line in report.splitlines() if line.startswith("| Fig.") or line.startswith("| Maximum")]
    assert len(table) == 10
    assert "n/a (run cut short)" in report
