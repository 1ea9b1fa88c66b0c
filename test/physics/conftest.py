"""Builders shared by the physics known-answer tests (MODEL.md §8)."""

from typing import Callable

import numpy as np
import pytest

from flex_instrument_sim.physics import (
    PAPER_MATERIALS, ContactLaw, DriveSetpoint, FrictionLaw, FrictionModel, Instrument, InstrumentInTube, WireSection,
)


@pytest.fixture(scope="session")
def steel() -> WireSection:
    """The paper's 0.5 mm stainless-steel wire (Table 1)."""
    return WireSection.round_wire(PAPER_MATERIALS["stainless_steel"], 0.5e-3)


@pytest.fixture(scope="session")
def paper_contact() -> ContactLaw:
    """The paper's wall: k = 1e6 N/m, c_w = 10 N s/m."""
    return ContactLaw(1e6, 10.0)


@pytest.fixture(scope="session")
def coulomb() -> Callable[..., FrictionLaw]:
    """coulomb(mu, regularisation_s_m=1e4): a regularised Coulomb law."""
    def law(mu: float, regularisation_s_m: float = 1e4) -> FrictionLaw:
        return FrictionLaw(FrictionModel.COULOMB, mu, mu, 1.0, regularisation_s_m)
    return law


@pytest.fixture(scope="session")
def free_beam(steel, paper_contact, coulomb) -> Callable[..., InstrumentInTube]:
    """free_beam(n_elements, length_m=1.0, **model_options): a cantilever in free space, clamped at
    the proximal node (the drive), free tip; undamped unless material_damping_s is given."""
    def build(n_elements: int, length_m: float = 1.0, **kwargs) -> InstrumentInTube:
        kwargs.setdefault("material_damping_s", 0.0)  # the energy-conservation checks need an undamped beam
        return InstrumentInTube(Instrument(length_m, n_elements, steel), None, paper_contact, coulomb(0.0), **kwargs)
    return build


@pytest.fixture(scope="session")
def mean_pull_n() -> Callable[..., float]:
    """mean_pull_n(model): the drive's mean pull (N) over the last 1000 of 5000 steps pulling the
    wire back at 2 mm/s, as the capstan checks measure it (either model)."""
    def pull(model) -> float:
        forces = []
        for k in range(5000):
            model.step(DriveSetpoint.velocity(-2e-3))
            if k >= 4000:
                forces.append(-model.drive_axial_force_n)
        return float(np.mean(forces))
    return pull
