"""Unit quaternions for the node orientations, and their incremental update.

A node's orientation is the unit quaternion (w, x, y, z) of the rotation R that takes the tube frame
into the node frame: the columns of R are the node's axes e_x (along the wire), e_y, e_z in tube
coordinates. Newton's unknowns are incremental rotation vectors theta (rad) about the current
orientation, in the tube frame (R <- exp([theta]x) R), so no parameterisation is singular.
"""

from __future__ import annotations

import math
from enum import auto

import numpy as np

from ..jit import inline_kernel
from ..layout import Indices


class Quaternion(Indices):
    """Entries of a unit quaternion: scalar part first."""

    W = auto()
    X = auto()
    Y = auto()
    Z = auto()


IDENTITY = np.array([1.0, 0.0, 0.0, 0.0])


@inline_kernel
def quaternion_to_matrix(q, R):
    """Fill R (3, 3) with the rotation matrix of the unit quaternion q (4,)."""
    w, x, y, z = q[Quaternion.W], q[Quaternion.X], q[Quaternion.Y], q[Quaternion.Z]
    R[0, 0] = 1.0 - 2.0 * (y * y + z * z)
    R[0, 1] = 2.0 * (x * y - w * z)
    R[0, 2] = 2.0 * (x * z + w * y)
    R[1, 0] = 2.0 * (x * y + w * z)
    R[1, 1] = 1.0 - 2.0 * (x * x + z * z)
    R[1, 2] = 2.0 * (y * z - w * x)
    R[2, 0] = 2.0 * (x * z - w * y)
    R[2, 1] = 2.0 * (y * z + w * x)
    R[2, 2] = 1.0 - 2.0 * (x * x + y * y)


@inline_kernel
def rotate_quaternion(theta, q):
    """q <- exp(theta) * q in place: the orientation turned by the rotation vector theta (3,) (rad,
    tube frame), renormalised so that round-off does not accumulate."""
    angle = math.sqrt(theta[0] * theta[0] + theta[1] * theta[1] + theta[2] * theta[2])
    pw = math.cos(0.5 * angle)
    # sin(angle/2)/angle by its series near 0, where the quotient loses its digits.
    half_sinc = 0.5 - angle * angle / 48.0 if angle < 1e-4 else math.sin(0.5 * angle) / angle
    px, py, pz = half_sinc * theta[0], half_sinc * theta[1], half_sinc * theta[2]
    w, x, y, z = q[Quaternion.W], q[Quaternion.X], q[Quaternion.Y], q[Quaternion.Z]
    nw = pw * w - px * x - py * y - pz * z
    nx = pw * x + px * w + py * z - pz * y
    ny = pw * y - px * z + py * w + pz * x
    nz = pw * z + px * y - py * x + pz * w
    norm = math.sqrt(nw * nw + nx * nx + ny * ny + nz * nz)
    q[Quaternion.W], q[Quaternion.X], q[Quaternion.Y], q[Quaternion.Z] = nw / norm, nx / norm, ny / norm, nz / norm


def rotation_vector(q: np.ndarray) -> np.ndarray:
    """The rotation vector (rad, tube frame) of the unit quaternion q, angle in [0, pi]."""
    w, vector = float(q[Quaternion.W]), np.asarray(q[Quaternion.X :], dtype=float)
    if w < 0.0:
        w, vector = -w, -vector
    sine = float(np.linalg.norm(vector))
    if sine == 0.0:
        return np.zeros(3)
    return 2.0 * math.atan2(sine, w) / sine * vector


@inline_kernel
def left_jacobian(phi, J):
    """Fill J (3, 3) with the left Jacobian of the rotation vector phi (3,) (rad):
    exp(phi + dphi) = exp(J dphi) exp(phi) to first order, so a change dphi of a step's rotation
    increment turns the node frame by the incremental rotation J dphi.
    J = I + (1 - cos a) / a^2 [phi]x + (a - sin a) / a^3 [phi]x^2, a = |phi|."""
    a2 = phi[0] * phi[0] + phi[1] * phi[1] + phi[2] * phi[2]
    if a2 < 1e-8:
        # The quotients by their series, where they lose their digits.
        c1, c2 = 0.5 - a2 / 24.0, 1.0 / 6.0 - a2 / 120.0
    else:
        a = math.sqrt(a2)
        c1, c2 = (1.0 - math.cos(a)) / a2, (a - math.sin(a)) / (a2 * a)
    x, y, z = phi[0], phi[1], phi[2]
    # [phi]x^2 = phi phi^T - a^2 I
    J[0, 0] = 1.0 + c2 * (x * x - a2)
    J[1, 1] = 1.0 + c2 * (y * y - a2)
    J[2, 2] = 1.0 + c2 * (z * z - a2)
    J[0, 1] = -c1 * z + c2 * x * y
    J[1, 0] = c1 * z + c2 * x * y
    J[0, 2] = c1 * y + c2 * x * z
    J[2, 0] = -c1 * y + c2 * x * z
    J[1, 2] = -c1 * x + c2 * y * z
    J[2, 1] = c1 * x + c2 * y * z


def matrix_to_quaternion(R: np.ndarray) -> np.ndarray:
    """The unit quaternion (w >= 0) of the rotation matrix R (3, 3) (Shepperd's method: the
    largest of the four squares first, so that no division is by a small number)."""
    trace = float(np.trace(R))
    squares = np.array([1.0 + trace, 1.0 + 2.0 * R[0, 0] - trace, 1.0 + 2.0 * R[1, 1] - trace,
                        1.0 + 2.0 * R[2, 2] - trace])
    big = int(np.argmax(squares))
    q = np.zeros(4)
    q[big] = 0.5 * math.sqrt(squares[big])
    scale = 0.25 / q[big]
    pairs = {  # the products 4 q_i q_j that the off-diagonal entries give
        (0, 1): R[2, 1] - R[1, 2], (0, 2): R[0, 2] - R[2, 0], (0, 3): R[1, 0] - R[0, 1],
        (1, 2): R[0, 1] + R[1, 0], (1, 3): R[0, 2] + R[2, 0], (2, 3): R[1, 2] + R[2, 1],
    }
    for (i, j), value in pairs.items():
        if big == i:
            q[j] = value * scale
        elif big == j:
            q[i] = value * scale
    return q if q[0] >= 0.0 else -q
