"""The instrument in 3-D: the SPACAR spatial beam element and a static cantilever (no ROS).

What exists: `element` (deformations with exact first and second derivatives, internal force and
exact tangent under incremental rotation vectors), `rotation` (unit-quaternion node frames),
`section` (EA, EI_y, EI_z, GJ of a round wire) and `cantilever` (a clamped wire under dead tip
loads, Newton with load stepping). Not yet: contact with spatial tubes, dynamics, the proximal
rotation drive, outputs for ROS.
"""

from .cantilever import SpatialCantilever, SpatialTipLoad, SpatialTolerances
from .element import Deformation, SectionStiffness, SpatialDof, element_deformation, element_force
from .rotation import Quaternion, rotate_quaternion, rotation_vector
from .section import SpatialSection

__all__ = [
    "Deformation", "Quaternion", "SectionStiffness", "SpatialCantilever", "SpatialDof", "SpatialSection",
    "SpatialTipLoad", "SpatialTolerances", "element_deformation", "element_force", "rotate_quaternion",
    "rotation_vector",
]
