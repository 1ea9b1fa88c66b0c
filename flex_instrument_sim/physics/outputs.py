"""The numbers of `InstrumentInTube.output` filled by one compiled call, `fill_outputs`, into
arrays the caller allocates once per output (so that a StepOutput kept by its user is never
overwritten): about 40 small numpy operations per output before.

Every number is computed with the same floating-point operations, in the same order, as the numpy
expressions it replaces (the comments give them), so the outputs are bit for bit the same.
"""

from __future__ import annotations

from enum import auto

from .beam import DOFS_PER_NODE, NodeDof
from .jit import kernel
from .kernels import NodeOut, StateRow, _element_first_order, _node_trig, scratch_views
from .layout import Indices


class NodeVector(Indices):
    """Blocks of the (NodeVector, n_nodes, 3) array of per-node 3-vectors (x, y, z; tube frame)."""

    POSITION = auto()  #: m
    VELOCITY = auto()  #: m/s
    ANGULAR_VELOCITY = auto()  #: rad/s
    FORCE = auto()  #: wall force, N
    MOMENT = auto()  #: wall moment, N m


class NodeScalar(Indices):
    """Rows of the (NodeScalar, n_nodes) array of per-node numbers."""

    ANGLE = auto()  #: rad
    NORMAL_FORCE = auto()  #: N
    TANGENTIAL_FORCE = auto()  #: N
    WALL_MOMENT_Z = auto()  #: the node's wall moment about the origin, N m


class Total(Indices):
    """Rows of the (Total, 3) array of whole-instrument 3-vectors."""

    WALL_FORCE = auto()  #: N
    WALL_MOMENT = auto()  #: about the origin, N m
    DRIVE_FORCE = auto()  #: N
    DRIVE_MOMENT = auto()  #: N m
    TIP_LOAD_FORCE = auto()  #: N
    TIP_LOAD_MOMENT = auto()  #: N m


@kernel
def fill_outputs(state, node_out, l0, scratch, node_trig, vectors, scalars, totals):
    """Fill vectors (NodeVector x nodes x 3) and scalars (NodeScalar x nodes), both zeroed by the
    caller, and the wall force row of totals (Total x 3, zeroed) from the state (StateRow x dofs)
    and the contact table node_out; returns the largest |end curvature| (1/m) of the elements of
    reference lengths l0. The wall moment's sum is left to the caller (numpy's pairwise sum)."""
    q, v = state[StateRow.Q], state[StateRow.V]
    for node in range(node_out.shape[0]):
        base = DOFS_PER_NODE * node
        position, force = vectors[NodeVector.POSITION, node], vectors[NodeVector.FORCE, node]
        position[0], position[1] = q[base + NodeDof.X], q[base + NodeDof.Y]
        vectors[NodeVector.VELOCITY, node, 0] = v[base + NodeDof.X]
        vectors[NodeVector.VELOCITY, node, 1] = v[base + NodeDof.Y]
        vectors[NodeVector.ANGULAR_VELOCITY, node, 2] = v[base + NodeDof.PHI]
        force[0], force[1] = node_out[node, NodeOut.FX], node_out[node, NodeOut.FY]
        moment_z = node_out[node, NodeOut.MZ]
        vectors[NodeVector.MOMENT, node, 2] = moment_z
        scalars[NodeScalar.ANGLE, node] = q[base + NodeDof.PHI]
        scalars[NodeScalar.NORMAL_FORCE, node] = node_out[node, NodeOut.FN]
        scalars[NodeScalar.TANGENTIAL_FORCE, node] = node_out[node, NodeOut.FT]
        # x fy - y fx + mz
        scalars[NodeScalar.WALL_MOMENT_Z, node] = position[0] * force[1] - position[1] * force[0] + moment_z
        for axis in range(3):  # force.sum(axis=0): row after row
            totals[Total.WALL_FORCE, axis] += force[axis]
    # End curvatures (e2, e3) @ [[4, -2], [-2, 4]] / l0^2 (MODEL.md §2), their largest magnitude.
    e, D = scratch_views(scratch)[:2]
    _node_trig(q, node_trig)
    largest = 0.0
    for el in range(l0.shape[0]):
        _element_first_order(q, node_trig, el, l0[el], e, D)
        l0_squared = l0[el] * l0[el]
        for curvature in ((e[1] * 4.0 + e[2] * -2.0) / l0_squared, (e[1] * -2.0 + e[2] * 4.0) / l0_squared):
            magnitude = abs(curvature)
            if magnitude > largest or magnitude != magnitude:  # np.max: a NaN wins
                largest = magnitude
    return largest
