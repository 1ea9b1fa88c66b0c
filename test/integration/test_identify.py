"""`identify` on a real Dask cluster (two worker processes): a "measured" run is a simulation of the
packaged fine_arc_settled at a known friction (one cycle of the sine, recorded every 1 ms step, or
every 2 and 10 ms), and the fit must find it again. Small budgets and narrowed bounds keep each fit
to seconds; doc/identification.md has the full-budget runs."""

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from flex_instrument_sim.apps.cli import main
from flex_instrument_sim.apps.identify import FitSettings, prepare, run_fit
from flex_instrument_sim.apps.sweep import dask_client
from flex_instrument_sim.bag.plant_recorder import write_paper_recording
from flex_instrument_sim.core.config import load_scenario
from flex_instrument_sim.core.simulation import run_scenario

MU = 0.35
ONE_CYCLE = {"drive": {"profile": [{"sine": {"amplitude_m": 0.010, "frequency_hz": 1.0, "cycles": 1}}]},
             "output": {"every_n_steps": 1}}
SMALL = FitSettings(population_per_key=6, generations=2, local_evaluations=15)
TINY = FitSettings(population_per_key=4, generations=1, local_evaluations=8)


@pytest.fixture(scope="module")
def client():
    with dask_client(workers=2) as client:
        yield client


def _measured_csv(path: Path, overrides: dict) -> Path:
    """A CSV of the documented columns from a simulated run of fine_arc_settled with overrides."""
    series = run_scenario(load_scenario("fine_arc_settled", {**ONE_CYCLE, **overrides}))
    with open(path, "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["time_s", "insertion_m", "drive_force_n", "tip_travel_m"])
        writer.writerows(np.column_stack([series["time_s"], series["insertion_m"], series["drive_force_x_n"],
                                          series["tip_arc_length_m"] - series["tip_arc_length_m"][0]]).tolist())
    return path


def test_the_command_finds_mu_from_a_csv_and_writes_its_outputs(client, tmp_path, capsys):
    measured = _measured_csv(tmp_path / "measured.csv", {"friction": {"mu": MU}})
    out = tmp_path / "fit"
    code = main(["identify", str(measured), "--config", "fine_arc_settled", "--fit", "friction.mu",
                 "--bounds", "friction.mu=0.2,0.5", "--out", str(out), "--scheduler", client.scheduler.address,
                 "--population", "6", "--generations", "2", "--local-evaluations", "15", "--quiet"])
    assert code == 0
    values = json.loads(capsys.readouterr().out.strip().splitlines()[-1])  # the last line: the values
    assert values["friction.mu"] == pytest.approx(MU, rel=0.02)
    summary = json.loads((out / "identified.json").read_text())
    assert summary["values"] == values and summary["evaluations"] == len((out / "evaluations.csv").read_text().splitlines()) - 1
    assert summary["residual"] < 0.05 and summary["wall_time_s"] > 0 and summary["workers"] == 2
    assert [stage["name"] for stage in summary["stages"]] == ["global", "local"]
    identified = load_scenario(out / "identified.yaml")  # the base with the value, as a scenario file
    assert identified.friction.kinetic_coefficient == values["friction.mu"]
    assert identified.duration_s == load_scenario("fine_arc_settled").duration_s  # its own drive profile
    assert (out / "measured_vs_fitted.png").stat().st_size > 10_000


def test_mu_is_found_from_a_plant_recording(client, tmp_path):
    recording = tmp_path / "plant.mcap"
    write_paper_recording(recording, seconds=1.0, rate_hz=1000.0,
                          scenario=load_scenario("fine_arc_settled", {"friction": {"mu": MU}}))
    fit = prepare(recording, "fine_arc_settled", ["friction.mu"], ["friction.mu=0.2,0.5"])
    assert set(fit.measured.outputs()) == {"drive_force_n", "tip_travel_m"} and len(fit.measured.time_s) == 1001
    identified = run_fit(fit, client, SMALL)
    assert identified.best.values["friction.mu"] == pytest.approx(MU, rel=0.02)


@pytest.mark.parametrize("every_n_steps", [2, 10])
def test_mu_is_found_from_a_csv_sampled_every_2_and_10_ms(client, tmp_path, every_n_steps):
    """Sampled at 500 and 100 Hz, the measured insertion is replayed through its cubic spline
    (linear interpolation held the drive's velocity between samples: mu 3.2 % off at 2 ms). On a
    soft wall (3e4 N/m), whose drive force has no chaotic spikes for samples 10 ms apart to catch
    at random: at the stiff wall the residual there is noise of +-0.05 around a hole at the true mu."""
    measured = _measured_csv(tmp_path / "measured.csv", {"friction": {"mu": MU}, "contact": {"stiffness_n_m": 3e4},
                                                         "output": {"every_n_steps": every_n_steps}})
    base = tmp_path / "soft_base.yaml"
    base.write_text("extends: fine_arc_settled\ncontact: {stiffness_n_m: 3.0e4}\n")
    fit = prepare(measured, base, ["friction.mu"], ["friction.mu=0.3,0.4"])
    assert len(fit.measured.time_s) == 1000 // every_n_steps + 1 and fit.driven.record_every_n_steps == every_n_steps
    identified = run_fit(fit, client, TINY)
    assert identified.best.values["friction.mu"] == pytest.approx(MU, rel=0.02)


def test_mu_and_a_soft_walls_stiffness_are_found_together(client, tmp_path):
    """The wall's stiffness shows in the drive force's fast transients only where the wall is soft
    (at the packaged 1e6 N/m it does not, beyond the chaos of the force's spikes): compared as
    they are (smoothing 0)."""
    measured = _measured_csv(tmp_path / "soft.csv", {"friction": {"mu": MU}, "contact": {"stiffness_n_m": 3e4}})
    fit = prepare(measured, "fine_arc_settled", ["friction.mu", "contact.stiffness_n_m"],
                  ["friction.mu=0.3,0.4", "contact.stiffness_n_m=2e4,5e4"], smoothing_s=0.0)
    identified = run_fit(fit, client, FitSettings(population_per_key=4, generations=2, local_evaluations=25))
    assert identified.best.values["friction.mu"] == pytest.approx(MU, rel=0.05)
    assert identified.best.values["contact.stiffness_n_m"] == pytest.approx(3e4, rel=0.05)
