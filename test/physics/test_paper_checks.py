"""The dynamic checks of MODEL.md §8 and the paper's qualitative findings, against known answers."""

import math

import numpy as np
import pytest

from flex_instrument_sim.analysis.metrics import hysteresis
from flex_instrument_sim.core.config import load_scenario
from flex_instrument_sim.physics import (
    PAPER_MATERIALS,
    Arc,
    ConstantTipForce,
    DriveSetpoint,
    InitialShape,
    InitialState,
    Instrument,
    InstrumentInTube,
    Line,
    SolverSettings,
    Tube,
    WireSection,
)
from flex_instrument_sim.core.simulation import run_scenario


ARC_THETA = math.pi / 2


@pytest.mark.parametrize(
    "mu, ratio",
    [
        (0.2, 1.3691),
        (0.5, 2.1933),
        (1.0, 4.8105),
    ],
)
def test_capstan_pulling_force_ratio(mu, ratio, paper_contact, coulomb, mean_pull_n):
    """A nylon wire (EI/(T R^2) ~ 1e-3) pulled slowly back around a 90 deg arc against a tip load
    T_out: the pulling force is T_out exp(mu theta), within 2 %.

    The entry straight is long (0.5 m) because the wire leaves its guide on the centre line and
    reaches the inner wall a = 2 mm aside over that length: it turns a / 0.5 m = 0.004 rad before
    it touches, which the wrap angle loses (with 0.05 m it lost 0.02 rad, -3 % at mu = 1). The pull
    lasts 5 s (10 mm) because the elastic wire (EA 589 N) must stretch about 6 mm before it slides
    over the whole arc; the force is averaged over the last second.
    """
    nylon = WireSection.round_wire(PAPER_MATERIALS["nylon"], 0.5e-3)
    entry_m, radius_m, exit_m = 0.5, 0.1, 0.05
    tube = Tube([Line(entry_m), Arc(radius_m, -ARC_THETA), Line(0.2)], 2e-3, 2.5e-3)
    tension = 1.0
    model = InstrumentInTube(
        Instrument(0.75, 150, nylon),
        tube,
        paper_contact,
        coulomb(mu, 1e4),
        tip_load=ConstantTipForce((0.0, -tension)),
        initial=InitialState(InitialShape.CENTRE_LINE, entry_m + radius_m * ARC_THETA + exit_m),
        material_damping_s=1e-4,
    )
    assert mean_pull_n(model) / tension == pytest.approx(ratio, rel=0.02)


@pytest.fixture(scope="module")
def arc_insertion():
    """The paper's frictionless insertion into the 90 deg arc at dt = 1 ms and 0.25 ms (mu 0.5)."""
    return {
        dt: run_scenario(load_scenario("insertion_arc_mu05.yaml", overrides={"solver": {"time_step_s": dt}}))
        for dt in (1e-3, 2.5e-4)
    }


def test_frictionless_insertion_force_is_the_bending_energy_per_length():
    """While the tip is in the arc, pushing force = EI / (2 R^2) (1.228e-3 N for SS, R = 0.5 m)."""
    series = run_scenario(load_scenario("insertion_arc_mu0.yaml"))
    arc_start, arc_end = 0.1, 0.1 + 0.5 * ARC_THETA
    in_arc = (series["tip_arc_length_m"] > arc_start + 0.1) & (series["tip_arc_length_m"] < arc_end)
    steel_ei = WireSection.round_wire(PAPER_MATERIALS["stainless_steel"], 0.5e-3).bending_stiffness_nm2
    expected = steel_ei / (2 * 0.5**2)
    assert expected == pytest.approx(1.228e-3, rel=1e-3)
    assert np.mean(series["drive_force_x_n"][in_arc]) == pytest.approx(expected, rel=0.10)
    # and a wire lying in the arc carries the bending stress E d / (2R) = 100 MPa
    assert np.median(series["max_bending_stress_pa"][in_arc]) == pytest.approx(100e6, rel=0.10)


def test_insertion_force_at_1ms_agrees_with_quarter_ms(arc_insertion):
    coarse, fine = arc_insertion[1e-3], arc_insertion[2.5e-4]
    t = coarse["time_s"]
    fine_on_coarse = np.interp(t, fine["time_s"], fine["drive_force_x_n"])
    window = np.ones(100) / 100  # 1 s averages: the force the hand feels, not the wall chatter
    smooth_coarse = np.convolve(coarse["drive_force_x_n"], window, mode="valid")
    smooth_fine = np.convolve(fine_on_coarse, window, mode="valid")
    assert np.max(np.abs(smooth_coarse - smooth_fine)) < 0.05 * np.max(np.abs(smooth_fine))
    assert np.max(smooth_coarse) == pytest.approx(np.max(smooth_fine), rel=0.05)


def test_friction_raises_the_insertion_force(arc_insertion):
    """Paper Fig. 13 against Fig. 12: with mu = 0.5 the wall force reaches about 2e-2 N."""
    frictionless = run_scenario(load_scenario("insertion_arc_mu0.yaml"))
    with_friction = arc_insertion[1e-3]
    assert np.max(with_friction["drive_force_x_n"]) > 5 * np.max(frictionless["drive_force_x_n"])
    assert 0.5e-2 < np.max(np.hypot(with_friction["wall_force_x_n"], with_friction["wall_force_y_n"])) < 4e-2


def _backlash(name, **overrides):
    """Backlash of the last of two sine cycles after settling fully inserted."""
    settings = {
        "initial": {"shape": "centre_line", "insertion_m": 1.0},
        "drive": {"profile": [{"hold": {"duration_s": 0.5}}, {"sine": {"amplitude_m": 0.01, "frequency_hz": 1.0, "cycles": 2}}]},
        "output": {"every_n_steps": 1},
    }
    settings.update(overrides)
    series = run_scenario(load_scenario(name, overrides=settings))
    moving = series["time_s"] >= 0.5
    x_out = series["tip_arc_length_m"][moving]
    return hysteresis(series["time_s"][moving], series["insertion_m"][moving], x_out, 1.0).backlash_m


@pytest.fixture(scope="module")
def arc_backlash():
    return {mu: _backlash("fine_arc_mu02.yaml", friction={"mu": mu}) for mu in (0.2, 0.5, 1.0)}


def test_backlash_grows_with_friction_and_stays_below_the_path_difference(arc_backlash):
    bound = 2 * 2e-3 * ARC_THETA  # 2 a theta = 6.3 mm
    assert arc_backlash[0.2] < arc_backlash[0.5] < arc_backlash[1.0] < bound
    assert arc_backlash[0.2] > 0.1 * bound  # a real dead band, not noise


def test_backlash_grows_with_friction_in_the_bezier_tube():
    values = [_backlash("fine_bezier_mu02.yaml", friction={"mu": mu}) for mu in (0.2, 0.5, 1.0)]
    assert values[0] < values[1] < values[2]


def test_backlash_nearly_independent_of_the_material(arc_backlash):
    """Paper Fig. 18: SS, Kevlar and nylon within 20 % at mu = 0.5; E scaled by 10 changes nothing."""
    steel = arc_backlash[0.5]
    for material in ("kevlar", "nylon"):
        assert _backlash("fine_arc_mu02.yaml", friction={"mu": 0.5}, instrument={"material": material}) == pytest.approx(
            steel, rel=0.20
        )
    stiffer = _backlash("fine_arc_mu02.yaml", friction={"mu": 0.5}, instrument={"stiffness_scale": 10.0})
    assert stiffer == pytest.approx(steel, rel=0.10)


def test_a_step_that_does_not_converge_is_retried_in_substeps_and_never_accepted(paper_contact, coulomb):
    tube = Tube([Line(0.1), Arc(0.5, -ARC_THETA), Line(0.3)], 2e-3, 2.5e-3)
    steel = WireSection.round_wire(PAPER_MATERIALS["stainless_steel"], 0.5e-3)

    def model(**solver):
        return InstrumentInTube(
            Instrument(1.0, 10, steel),
            tube,
            paper_contact,
            coulomb(0.5, 1e3),
            solver=SolverSettings(**solver),
            initial=InitialState(InitialShape.CENTRE_LINE, 0.5),
        )

    strict = model(max_iterations=6)
    strict.step(DriveSetpoint.position(0.502), 1e-3)  # a 2 mm jump in one millisecond
    assert strict.output().substeps > 1
    assert strict.insertion_m == pytest.approx(0.502)
    assert strict.time_s == pytest.approx(1e-3)

    hopeless = model(max_iterations=1, max_substep_halvings=0)
    before = hopeless.q.copy()
    from flex_instrument_sim.physics import StepFailure

    with pytest.raises(StepFailure):
        hopeless.step(DriveSetpoint.position(0.505), 1e-3)
    np.testing.assert_array_equal(hopeless.q, before)
    assert hopeless.time_s == 0.0
