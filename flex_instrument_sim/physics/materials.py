"""Wire materials and cross-section properties (MODEL.md §7, the paper's Tables 1 and 2)."""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class Material:
    """An isotropic material: Young's modulus in Pa, density in kg/m^3."""

    name: str
    youngs_modulus_pa: float
    density_kg_m3: float


#: Table 1 of the paper.
PAPER_MATERIALS: dict[str, Material] = {
    "stainless_steel": Material("stainless_steel", 200e9, 7.8e3),
    "kevlar": Material("kevlar", 80e9, 1.44e3),
    "nylon": Material("nylon", 3e9, 1.04e3),
}


@dataclass(frozen=True)
class WireSection:
    """Per-length properties of a round wire, the inputs of the beam elements.

    axial_stiffness_n: EA in N; bending_stiffness_nm2: EI in N m^2;
    mass_per_length_kg_m: rho A; rotary_inertia_kg_m: rho I (kg m^2 per m);
    diameter_m: wire diameter (contact acts at its surface, stress at d/2).
    """

    axial_stiffness_n: float
    bending_stiffness_nm2: float
    mass_per_length_kg_m: float
    rotary_inertia_kg_m: float
    diameter_m: float

    @property
    def radius_m(self) -> float:
        return 0.5 * self.diameter_m

    @property
    def second_moment_m4(self) -> float:
        """Area moment of inertia of the round section, pi d^4 / 64."""
        return math.pi * self.diameter_m**4 / 64.0

    def bending_stress_pa(self, curvature_1_m: float) -> float:
        """Extreme-fibre bending stress sigma = EI kappa (d/2) / I = E (d/2) kappa."""
        return self.bending_stiffness_nm2 * abs(curvature_1_m) * self.radius_m / self.second_moment_m4

    def scaled_stiffness(self, factor: float) -> "WireSection":
        """The same wire with E multiplied by factor (EA and EI scale, the mass does not)."""
        return WireSection(
            self.axial_stiffness_n * factor,
            self.bending_stiffness_nm2 * factor,
            self.mass_per_length_kg_m,
            self.rotary_inertia_kg_m,
            self.diameter_m,
        )

    @classmethod
    def round_wire(cls, material: Material, diameter_m: float) -> "WireSection":
        """EA, EI, rho A and rho I of a solid round wire of the given material (Table 2)."""
        area = math.pi * diameter_m**2 / 4.0
        second_moment = math.pi * diameter_m**4 / 64.0
        return cls(
            axial_stiffness_n=material.youngs_modulus_pa * area,
            bending_stiffness_nm2=material.youngs_modulus_pa * second_moment,
            mass_per_length_kg_m=material.density_kg_m3 * area,
            rotary_inertia_kg_m=material.density_kg_m3 * second_moment,
            diameter_m=diameter_m,
        )
