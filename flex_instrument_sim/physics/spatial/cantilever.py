"""Static equilibrium of a free spatial cantilever: the proximal node clamped, loads at the tip.

Nodes are numbered from the proximal end (0, clamped) to the tip (n_elements). The wire starts
straight along +X of the tube frame with its tip at the origin and every node frame equal to the
tube frame (as the planar model's straight initial state). Newton on the exact tangent of
element.py, the tip load ramped in load steps (halved where Newton fails).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..jit import kernel
from ..model import StepFailure
from .element import DOFS_PER_NODE, ELEMENT_DOFS, N_DEFORMATIONS, P_ROT, SpatialDof, element_force
from .rotation import IDENTITY, quaternion_to_matrix, rotate_quaternion, rotation_vector
from .section import SpatialSection

#: Newton iterations allowed per load level.
MAX_ITERATIONS = 100
#: Smallest load increment, as a fraction of the full load, before the solve gives up.
MIN_LOAD_INCREMENT = 1e-6


@dataclass(frozen=True)
class SpatialTipLoad:
    """A dead load on the tip node: force (N) and moment (N m) as vectors in the tube frame."""

    force_n: tuple[float, float, float] = (0.0, 0.0, 0.0)
    moment_nm: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class SpatialTolerances:
    """Largest residual accepted: force (N) and moment (N m) at any free node."""

    force_n: float = 1e-9
    moment_nm: float = 1e-12


@kernel
def node_frames(orientations, frames):
    """frames[n] (3, 3) = rotation matrix of the quaternion orientations[n] (4,) for every node."""
    for node in range(orientations.shape[0]):
        quaternion_to_matrix(orientations[node], frames[node])


@kernel
def assemble(positions, frames, l0, stiffness, residual, tangent, e, s, D, SD, H, f, K):
    """residual = internal force (N, N m; tube frame, node by node as SpatialDof) and tangent =
    its exact derivative (dense, n_dofs x n_dofs) for nodes at positions (n, 3) with frames
    (n, 3, 3); e .. K are one element's scratch (element_scratch: kernels do not allocate)."""
    residual[:] = 0.0
    tangent[:, :] = 0.0
    for el in range(l0.shape[0]):
        element_force(positions[el], frames[el], positions[el + 1], frames[el + 1], l0[el], stiffness,
                      e, D, H, s, SD, f, K)
        base = DOFS_PER_NODE * el
        for i in range(ELEMENT_DOFS):
            residual[base + i] += f[i]
            for j in range(ELEMENT_DOFS):
                tangent[base + i, base + j] += K[i, j]


def element_scratch() -> tuple[np.ndarray, ...]:
    """The arrays element_force fills for one element: e, s, D, SD, H, f, K."""
    return (np.zeros(N_DEFORMATIONS), np.zeros(N_DEFORMATIONS), np.zeros((N_DEFORMATIONS, ELEMENT_DOFS)),
            np.zeros((N_DEFORMATIONS, ELEMENT_DOFS)), np.zeros((N_DEFORMATIONS, ELEMENT_DOFS, ELEMENT_DOFS)),
            np.zeros(ELEMENT_DOFS), np.zeros((ELEMENT_DOFS, ELEMENT_DOFS)))


@kernel
def update_nodes(delta, positions, orientations):
    """Move each node by its increment in delta (node by node, SpatialDof): translate, and turn by
    the incremental rotation vector about the current orientation."""
    for node in range(positions.shape[0]):
        base = DOFS_PER_NODE * node
        for k in range(3):
            positions[node, k] += delta[base + SpatialDof.X + k]
        rotate_quaternion(delta[base + P_ROT : base + P_ROT + 3], orientations[node])


class SpatialCantilever:
    """A uniform wire of length_m (m) in n_elements spatial beam elements, clamped at node 0."""

    def __init__(self, length_m: float, n_elements: int, section: SpatialSection,
                 tip_load: SpatialTipLoad = SpatialTipLoad(), tolerances: SpatialTolerances = SpatialTolerances()):
        self.length_m = length_m
        self.n_elements = n_elements
        self.section = section
        self.tip_load = tip_load
        self.tolerances = tolerances
        self.n_nodes = n_elements + 1
        self.n_dofs = DOFS_PER_NODE * self.n_nodes
        self._l0 = np.full(n_elements, length_m / n_elements)
        self._stiffness = section.packed()
        self._frames = np.zeros((self.n_nodes, 3, 3))
        self._residual = np.zeros(self.n_dofs)
        self._tangent = np.zeros((self.n_dofs, self.n_dofs))
        self._element_scratch = element_scratch()
        self._is_moment = np.arange(self.n_dofs) % DOFS_PER_NODE >= P_ROT
        self.reset()

    def reset(self) -> None:
        """Straight along +X, tip at the origin, node frames equal to the tube frame."""
        self.positions_m = np.zeros((self.n_nodes, 3))
        self.positions_m[:, 0] = np.linspace(-self.length_m, 0.0, self.n_nodes)
        self.orientations = np.tile(IDENTITY, (self.n_nodes, 1))

    def node_frames(self) -> np.ndarray:
        """(n_nodes, 3, 3) node frames: columns e_x (along the wire), e_y, e_z in the tube frame."""
        frames = np.zeros((self.n_nodes, 3, 3))
        node_frames(self.orientations, frames)
        return frames

    def tip_rotation_vector_rad(self) -> np.ndarray:
        """Rotation vector (rad, tube frame) of the tip frame relative to the tube frame."""
        return rotation_vector(self.orientations[-1])

    def external_force(self, level: float = 1.0) -> np.ndarray:
        """The tip load scaled by level, as a nodal vector (N, N m)."""
        load = np.zeros(self.n_dofs)
        tip = DOFS_PER_NODE * (self.n_nodes - 1)
        load[tip + SpatialDof.X : tip + SpatialDof.X + 3] = level * np.asarray(self.tip_load.force_n, dtype=float)
        load[tip + P_ROT : tip + P_ROT + 3] = level * np.asarray(self.tip_load.moment_nm, dtype=float)
        return load

    def internal_force(self) -> tuple[np.ndarray, np.ndarray]:
        """(internal force (n_dofs,), its exact tangent (n_dofs, n_dofs)) at the current nodes."""
        node_frames(self.orientations, self._frames)
        assemble(self.positions_m, self._frames, self._l0, self._stiffness, self._residual, self._tangent,
                 *self._element_scratch)
        return self._residual, self._tangent

    def _newton(self, level: float) -> int:
        """Equilibrium under level times the tip load from the current nodes; returns the iterations,
        or -1 (nodes left where Newton stopped) if it does not converge."""
        external = self.external_force(level)
        free = slice(DOFS_PER_NODE, None)  # node 0 is clamped
        moment_rows = self._is_moment[free]
        delta = np.zeros(self.n_dofs)
        for iteration in range(MAX_ITERATIONS + 1):
            internal, tangent = self.internal_force()
            residual = (internal - external)[free]
            if (np.all(np.abs(residual[~moment_rows]) <= self.tolerances.force_n)
                    and np.all(np.abs(residual[moment_rows]) <= self.tolerances.moment_nm)):
                return iteration
            delta[free] = np.linalg.solve(tangent[free, free], -residual)
            if not np.all(np.isfinite(delta)):
                return -1
            update_nodes(delta, self.positions_m, self.orientations)
        return -1

    def solve_static(self, load_steps: int = 1) -> int:
        """Static equilibrium under the tip load, ramped in load_steps equal increments (each halved
        where Newton fails). Returns the Newton iterations; raises StepFailure if it cannot converge."""
        total, reached, increment = 0, 0.0, 1.0 / load_steps
        while reached < 1.0:
            level = min(1.0, reached + increment)
            saved = self.positions_m.copy(), self.orientations.copy()
            iterations = self._newton(level)
            if iterations < 0:
                self.positions_m, self.orientations = saved
                increment *= 0.5
                if increment < MIN_LOAD_INCREMENT:
                    raise StepFailure(f"static solve did not converge beyond load level {reached:.4g}")
                continue
            total += iterations
            reached = level
        return total
