"""Section stiffnesses of the spatial element: EA, two EI and the torsional GJ."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..materials import WireSection
from .element import N_SECTION_STIFFNESS, SectionStiffness

#: Poisson's ratio when none is given (MODEL.md §9).
DEFAULT_POISSON_RATIO = 0.3


@dataclass(frozen=True)
class SpatialSection:
    """Stiffnesses of the wire's section: axial EA (N), bending about the node's y and z axes EI
    (N m^2; equal for a round wire) and torsional GJ (N m^2)."""

    axial_stiffness_n: float
    bending_stiffness_y_nm2: float
    bending_stiffness_z_nm2: float
    torsional_stiffness_nm2: float

    @classmethod
    def round_wire(cls, section: WireSection, poisson_ratio: float = DEFAULT_POISSON_RATIO) -> "SpatialSection":
        """The round wire of a planar section: G = E / (2 (1 + nu)) and J = 2 I, so GJ = EI / (1 + nu)."""
        bending = section.bending_stiffness_nm2
        return cls(section.axial_stiffness_n, bending, bending, bending / (1.0 + poisson_ratio))

    def packed(self) -> np.ndarray:
        """The stiffnesses in the SectionStiffness layout the kernels read."""
        stiffness = np.empty(N_SECTION_STIFFNESS)
        stiffness[SectionStiffness.EA] = self.axial_stiffness_n
        stiffness[SectionStiffness.EI_Y] = self.bending_stiffness_y_nm2
        stiffness[SectionStiffness.EI_Z] = self.bending_stiffness_z_nm2
        stiffness[SectionStiffness.GJ] = self.torsional_stiffness_nm2
        return stiffness
