"""The SPACAR planar beam element (MODEL.md §2) and the instrument made of a chain of them.

Nodal coordinates of one element: q_e = (x_p, y_p, phi_p, x_q, y_q, phi_q), in m and rad, tube frame.
Generalised deformations (m):

    e2 = -n_y(phi_p) . l,   e3 = n_y(phi_q) . l,   l = x_q - x_p,   n_y(phi) = (-sin phi, cos phi)
    e1 = |l| - l0 + (2 e2^2 + e2 e3 + 2 e3^2) / (30 l0)      (with SPACAR's second-order term)

`element_deformation` gives e, D = de/dq_e (3x6) and the Hessians d2e_i/dq_e2 (3x6x6) so that the
geometric stiffness in the Newton Jacobian is exact. The assembly calls its two parts itself:
`element_first_order` (e, D: all the residual needs) and `element_hessian` (the Hessians in compact
form, only when a Jacobian is wanted), with the sines and cosines of the node angles taken once per node.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import auto

import numpy as np
from .jit import inline_kernel, kernel

from .layout import Indices
from .materials import WireSection


class NodeDof(Indices):
    """The coordinates of one node, in this order in every nodal vector: x, y (m) and phi (rad)."""

    X = auto()
    Y = auto()
    PHI = auto()


#: Degrees of freedom per node of the planar model, and of one element (its two nodes).
DOFS_PER_NODE = len(NodeDof)
ELEMENT_DOFS = 2 * DOFS_PER_NODE
#: Generalised deformations of one element: e1 (elongation), e2, e3 (bending).
N_DEFORMATIONS = 3
#: Where the end angles phi_p and phi_q sit in q_e (the rows of the bending Hessians, see
#: `element_hessian`).
PHI_P = NodeDof.PHI
PHI_Q = DOFS_PER_NODE + NodeDof.PHI


@kernel
def element_deformation(xp, yp, php, xq, yq, phq, l0, e, D, H):
    """Fill e (3,), D (3, 6) and H (3, 6, 6) for one element of reference length l0 (m)."""
    sp, cp = math.sin(php), math.cos(php)
    sq, cq = math.sin(phq), math.cos(phq)
    element_first_order(xq - xp, yq - yp, sp, cp, sq, cq, l0, e, D)
    H[:, :, :] = 0.0
    element_hessian(xq - xp, yq - yp, sp, cp, sq, cq, l0, e, D, H[0], H[1, PHI_P], H[2, PHI_Q])
    for k in range(ELEMENT_DOFS):
        H[1, k, PHI_P] = H[1, PHI_P, k]
        H[2, k, PHI_Q] = H[2, PHI_Q, k]


@inline_kernel
def element_first_order(lx, ly, sp, cp, sq, cq, l0, e, D):
    """Fill e (3,) and D (3, 6) of one element from l = x_q - x_p = (lx, ly) and the sines and
    cosines of its end angles (the assembly takes them once per node)."""
    length = math.sqrt(lx * lx + ly * ly)
    e2 = sp * lx - cp * ly
    e3 = -sq * lx + cq * ly
    ux, uy = lx / length, ly / length
    c30 = 1.0 / (30.0 * l0)
    e[0] = length - l0 + (2.0 * e2 * e2 + e2 * e3 + 2.0 * e3 * e3) * c30
    e[1] = e2
    e[2] = e3

    D[1, 0], D[1, 1], D[1, 2], D[1, 3], D[1, 4], D[1, 5] = -sp, cp, cp * lx + sp * ly, sp, -cp, 0.0
    D[2, 0], D[2, 1], D[2, 2], D[2, 3], D[2, 4], D[2, 5] = sq, -cq, 0.0, -sq, cq, -(cq * lx + sq * ly)
    g2 = (4.0 * e2 + e3) * c30
    g3 = (e2 + 4.0 * e3) * c30
    for j in range(6):
        D[0, j] = g2 * D[1, j] + g3 * D[2, j]
    D[0, 0] -= ux
    D[0, 1] -= uy
    D[0, 3] += ux
    D[0, 4] += uy


@inline_kernel
def element_hessian(lx, ly, sp, cp, sq, cq, l0, e, D, H0, bend_p, bend_q):
    """The Hessians of one element, given e and D from element_first_order (same arguments):
    H0 (6, 6) = d2e1/dq_e2 and the rows bend_p = d2e2/dq_e dphi_p and bend_q = d2e3/dq_e dphi_q
    (6,). e2 = n_y(phi_p) . l is linear in l and in (sin, cos) of phi_p alone, so d2e2/dq_e2 is
    zero outside the row and column PHI_P, where it is bend_p (symmetric); e3 likewise with PHI_Q."""
    length = math.sqrt(lx * lx + ly * ly)
    e2, e3 = e[1], e[2]
    ux, uy = lx / length, ly / length
    c30 = 1.0 / (30.0 * l0)
    g2 = (4.0 * e2 + e3) * c30
    g3 = (e2 + 4.0 * e3) * c30
    bend_p[0], bend_p[1], bend_p[2], bend_p[3], bend_p[4], bend_p[5] = -cp, -sp, -e2, cp, sp, 0.0
    bend_q[0], bend_q[1], bend_q[2], bend_q[3], bend_q[4], bend_q[5] = cq, sq, 0.0, -cq, -sq, -e3
    for i in range(ELEMENT_DOFS):
        d1i, d2i = D[1, i], D[2, i]
        for j in range(ELEMENT_DOFS):
            H0[i, j] = c30 * (4.0 * d1i * D[1, j] + d1i * D[2, j] + d2i * D[1, j] + 4.0 * d2i * D[2, j])
    # e1's second-order term through e2 and e3: g2 d2e2/dq2 + g3 d2e3/dq2, on their rows and columns.
    for k in range(ELEMENT_DOFS):
        H0[PHI_P, k] += g2 * bend_p[k]
        H0[PHI_Q, k] += g3 * bend_q[k]
        if k != PHI_P:
            H0[k, PHI_P] += g2 * bend_p[k]
        if k != PHI_Q:
            H0[k, PHI_Q] += g3 * bend_q[k]
    # Hessian of |l|: (I - u u^T)/|l| on the translations, with the signs of l = x_q - x_p.
    hxx = (1.0 - ux * ux) / length
    hxy = -ux * uy / length
    hyy = (1.0 - uy * uy) / length
    for a, sa in ((0, -1.0), (3, 1.0)):
        for b, sb in ((0, -1.0), (3, 1.0)):
            s = sa * sb
            H0[a, b] += s * hxx
            H0[a, b + 1] += s * hxy
            H0[a + 1, b] += s * hxy
            H0[a + 1, b + 1] += s * hyy


@dataclass(frozen=True)
class Instrument:
    """A uniform wire of the given length (m) divided into equal elements.

    Node 0 is the proximal (driven) end, node n_elements the distal tip; the paper numbers from the
    tip, so paper node 2k-1 is node n_elements - (k - 1) here.
    """

    length_m: float
    n_elements: int
    section: WireSection

    @property
    def n_nodes(self) -> int:
        return self.n_elements + 1

    @property
    def n_dofs(self) -> int:
        return DOFS_PER_NODE * self.n_nodes

    @property
    def element_length_m(self) -> float:
        return self.length_m / self.n_elements

    def lumped_mass(self) -> np.ndarray:
        """Diagonal mass (kg for x, y; kg m^2 for phi), half of each element at each end node."""
        half_element = 0.5 * self.element_length_m
        per_node = np.full(self.n_nodes, 2.0 * half_element)
        per_node[[0, -1]] = half_element
        mass = np.empty(self.n_dofs)
        mass[NodeDof.X :: DOFS_PER_NODE] = per_node * self.section.mass_per_length_kg_m
        mass[NodeDof.Y :: DOFS_PER_NODE] = per_node * self.section.mass_per_length_kg_m
        mass[NodeDof.PHI :: DOFS_PER_NODE] = per_node * self.section.rotary_inertia_kg_m
        return mass
