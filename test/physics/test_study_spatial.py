"""`study spatial` cut down (5 elements, 1.25 cycles, mu 0.1 and 0.5 in the 0.5 m arc): the
rotational hysteresis grows with mu, the drive's torque is the capstan estimate's, and the
study writes its table, figure and report."""

import csv
from dataclasses import replace

import pytest

from flex_instrument_sim.apps.study_spatial import SpatialStudy, case_id, run_spatial_study, write_spatial_report

CUT_DOWN = replace(SpatialStudy(), elements=5, cycles=1.25, mu_values=(0.1, 0.5), arc_radii_m=())


def test_rotational_hysteresis_grows_with_mu_and_the_torque_is_the_capstans(tmp_path):
    """Measured (this cut-down study): backlash 0.9 deg at mu = 0.1, 3.9 deg at mu = 0.5 (the full
    study's 10 elements: 0.97, 4.05); the peak drive torque within 20 % of mu T theta r_o /
    sqrt(1 + mu^2) (7.8e-6, 3.5e-5 N m; the wire slides once it has rolled up the wall)."""
    results = run_spatial_study(tmp_path, CUT_DOWN)
    assert list(results) == [case_id(0.1, 0.5), case_id(0.5, 0.5)]
    report = write_spatial_report(results, tmp_path, CUT_DOWN).read_text()
    with open(tmp_path / "spatial_study.csv") as handle:
        table = {float(row["mu"]): row for row in csv.DictReader(handle)}
    low, high = (float(table[mu]["rotational_backlash_deg"]) for mu in (0.1, 0.5))
    assert 0.5 < low < 1.5 and 3.0 < high < 5.0 and high > 3.0 * low
    for row in table.values():
        assert float(row["peak_drive_torque_nm"]) == pytest.approx(float(row["capstan_torque_nm"]), rel=0.2)
    assert (tmp_path / "rotational_hysteresis_mu.png").stat().st_size > 10_000
    assert not (tmp_path / "rotational_hysteresis_radius.png").exists()
    assert report.count("\n| 0.") == 2 and "![tip roll lag against input roll, by mu](rotational_hysteresis_mu.png)" in report
