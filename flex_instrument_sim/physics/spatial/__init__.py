"""The instrument in 3-D (no ROS): the SPACAR spatial beam element and the dynamic model.

`element` (deformations with exact first and second derivatives, internal force and exact tangent
under incremental rotation vectors), `rotation` (unit-quaternion node frames, the left Jacobian),
`section` (EA, EI_y, EI_z, GJ of a round wire), `cantilever` (a clamped wire under dead tip loads,
static), `contact` (the wall in 3-D with friction on the contact point's slip including spin),
`kernels` and `model` (SpatialInstrumentInTube: Lie-group generalised-alpha, Newton on the exact
Jacobian, driven in insertion and rotation).
"""

from .cantilever import SpatialCantilever, SpatialTipLoad, SpatialTolerances
from .element import Deformation, SectionStiffness, SpatialDof, element_deformation, element_force
from .rotation import Quaternion, rotate_quaternion, rotation_vector
from .model import SpatialInstrumentInTube, SpatialStepOutput
from .section import SpatialSection

__all__ = [
    "Deformation", "Quaternion", "SectionStiffness", "SpatialCantilever", "SpatialDof", "SpatialInstrumentInTube",
    "SpatialSection", "SpatialStepOutput", "SpatialTipLoad", "SpatialTolerances", "element_deformation", "element_force",
    "rotate_quaternion", "rotation_vector",
]
