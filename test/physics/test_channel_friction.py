"""Friction that changes along the channel (MODEL.md §10), against known answers: belt friction
compounds arc by arc whatever the order, and a straight part adds friction only where a load
presses the wire on its wall, with the coefficient of the part it lies in."""

import math

import numpy as np
import pytest

from flex_instrument_sim.physics import (
    PAPER_MATERIALS, Arc, ConstantTipForce, ContactLaw, DriveSetpoint, FrictionLaw, FrictionModel, InitialShape,
    InitialState, Instrument, InstrumentInTube, Line, Tube, WireSection,
)
from flex_instrument_sim.physics.spatial import SpatialTipLoad
from flex_instrument_sim.physics.spatial.model import SpatialInstrumentInTube

PAPER_WALL = ContactLaw(1e6, 10.0)
NYLON = WireSection.round_wire(PAPER_MATERIALS["nylon"], 0.5e-3)
STEEL = WireSection.round_wire(PAPER_MATERIALS["stainless_steel"], 0.5e-3)


def _coulomb_along(pairs: tuple[float, ...], regularisation_s_m: float = 1e4) -> FrictionLaw:
    """Coulomb friction with mu per segment (the top-level mu the first segment's), blend 5 mm."""
    return FrictionLaw(FrictionModel.COULOMB, pairs[0], pairs[0], 1.0, regularisation_s_m,
                       tuple((mu, mu) for mu in pairs), 0.005)


@pytest.mark.parametrize("model_kind, mu1, mu2", [("planar", 0.2, 0.6), ("planar", 0.6, 0.2), ("spatial", 0.2, 0.6)])
def test_capstan_over_two_arcs_of_different_friction(model_kind, mu1, mu2, mean_pull_n):
    """A nylon wire pulled slowly back around two 90 deg arcs (a U-turn) of mu1 and mu2 against a
    tip tension along the exit tangent: pull / tension = exp((mu1 + mu2) pi / 2) = 3.514 within
    2 %, either order (the set-up of test_paper_checks' capstan check, one arc more)."""
    entry_m, radius_m, exit_m = 0.5, 0.1, 0.05
    quarter = math.pi / 2
    tube = Tube([Line(entry_m), Arc(radius_m, -quarter), Arc(radius_m, -quarter), Line(0.2)], 2e-3, 2.5e-3)
    friction = _coulomb_along((0.0, mu1, mu2, 0.0))
    initial = InitialState(InitialShape.CENTRE_LINE, entry_m + 2 * radius_m * quarter + exit_m)
    tension = 1.0
    if model_kind == "planar":
        model = InstrumentInTube(Instrument(0.75, 150, NYLON), tube, PAPER_WALL, friction,
                                 tip_load=ConstantTipForce((-tension, 0.0)), initial=initial, material_damping_s=1e-4)
    else:
        model = SpatialInstrumentInTube(Instrument(0.75, 150, NYLON), tube, PAPER_WALL, friction,
                                        tip_load=SpatialTipLoad(force_n=(-tension, 0.0, 0.0)), initial=initial,
                                        material_damping_s=1e-4)
    expected = math.exp((mu1 + mu2) * quarter)
    assert expected == pytest.approx(3.514, abs=1e-3)
    assert mean_pull_n(model) / tension == pytest.approx(expected, rel=0.02)


@pytest.mark.parametrize("tip_m, expected_pull_n", [(0.4, 0.0), (0.9, 0.5 * 0.01)])
def test_straight_tube_friction_only_in_its_rough_half(tip_m, expected_pull_n):
    """A straight tube, mu 0 over its first 0.5 m and 0.5 over the second, a steel wire pressed on
    the wall by a lateral tip load F = 0.01 N and pulled slowly back: with the tip in the first
    half no node has friction and the pull is nil (within 2e-5 N); with it in the second half
    friction acts only on nodes there and the pull is 0.5 F within 2 % (the wall also carries the
    bent wire's touch-down force, about EI a / l^3 ~ 1e-5 N)."""
    tube = Tube([Line(0.5), Line(0.5)], 2e-3, 2.5e-3)
    model = InstrumentInTube(Instrument(0.5, 50, STEEL), tube, PAPER_WALL, _coulomb_along((0.0, 0.5)),
                             tip_load=ConstantTipForce((0.0, -0.01)), initial=InitialState(InitialShape.STRAIGHT, tip_m),
                             material_damping_s=1e-4)
    pulls = []
    for k in range(2000):
        model.step(DriveSetpoint.velocity(-2e-3))
        if k >= 1500:
            out = model.output()
            pulls.append(-model.drive_axial_force_n)
            x = out.node_positions_m[:, 0]
            assert np.all(out.tangential_force_n[x < 0.5 - 0.0025] == 0.0)
    assert np.mean(pulls) == pytest.approx(expected_pull_n, rel=0.02, abs=2e-5)
