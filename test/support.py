"""Shared builders for the physics tests (imported by the test modules)."""

from flex_instrument_sim.physics import (
    PAPER_MATERIALS, ContactLaw, FrictionLaw, FrictionModel, Instrument, InstrumentInTube,
    WireSection,
)

STEEL = WireSection.round_wire(PAPER_MATERIALS["stainless_steel"], 0.5e-3)
NO_FRICTION = FrictionLaw(FrictionModel.COULOMB, 0.0, 0.0, 1.0, 1e4)
PAPER_CONTACT = ContactLaw(1e6, 10.0)


def coulomb(mu: float, regularisation_s_m: float = 1e4) -> FrictionLaw:
    return FrictionLaw(FrictionModel.COULOMB, mu, mu, 1.0, regularisation_s_m)


def free_beam(n_elements: int, length_m: float = 1.0, section: WireSection = STEEL, **kwargs) -> InstrumentInTube:
    """A cantilever in free space: clamped at the proximal node (the drive), free tip, undamped
    unless material_damping_s is given."""
    kwargs.setdefault("material_damping_s", 0.0)  # the energy-conservation checks need an undamped beam
    return InstrumentInTube(Instrument(length_m, n_elements, section), None, PAPER_CONTACT, NO_FRICTION, **kwargs)

