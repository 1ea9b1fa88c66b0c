"""Nodal wall contact (MODEL.md §4) and friction (§5) laws, as compiled scalar kernels.

Each law returns its value and its partial derivatives, so that the Newton Jacobian is exact.
Sign convention: a normal force F_n < 0 pushes the node back toward the centre line.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum
import math

from .jit import inline_kernel


class FrictionModel(IntEnum):
    """Which tangential law acts at the wall."""

    COULOMB = 0  #: regularised Coulomb, F_t = -mu |F_n| tanh(c_v v_t) (the paper's Eq. 13)
    STRIBECK = 1  #: mu(v) = mu_c + (mu_s - mu_c) exp(-(v/v_s)^2), same regularisation


class ContactRegion(IntEnum):
    """Where a node is relative to the wall (the regions of Eq. 12 by radial offset x_n)."""

    OUTSIDE = 0  #: not inside the tube (beyond the exit, or no tube): no wall
    FREE = 1  #: x_n < a
    TRANSITION = 2  #: a <= x_n <= b
    FULL = 3  #: x_n > b


@dataclass(frozen=True)
class ContactLaw:
    """Three-region normal law between the offsets a < b of the tube: wall stiffness k (N/m) and
    wall damping c_w (N s/m)."""

    stiffness_n_m: float
    damping_n_s_m: float


@dataclass(frozen=True)
class FrictionLaw:
    """Friction coefficients and regularisation. For COULOMB only kinetic_coefficient is used.

    kinetic_coefficient: mu (Coulomb) or mu_c (Stribeck); static_coefficient: mu_s;
    stribeck_speed_m_s: v_s; regularisation_s_m: c_v, the inverse width of the tanh transition.
    """

    model: FrictionModel
    kinetic_coefficient: float
    static_coefficient: float
    stribeck_speed_m_s: float
    regularisation_s_m: float


@inline_kernel
def normal_force(offset_m, normal_speed_m_s, a, b, k, c_w):
    """Eq. 12: (F_n, dF_n/dx_n, dF_n/dv_n) for radial offset x_n and its rate v_n."""
    if offset_m < a:
        return 0.0, 0.0, 0.0
    width = b - a
    xi = (offset_m - a) / width
    if offset_m <= b:
        shape = (3.0 - 2.0 * xi) * xi * xi
        force = -0.5 * k * width * xi * xi - c_w * shape * normal_speed_m_s
        d_dx = -k * xi - c_w * (6.0 * xi - 6.0 * xi * xi) / width * normal_speed_m_s
        return force, d_dx, -c_w * shape
    return -k * width * (xi - 0.5) - c_w * normal_speed_m_s, -k, -c_w


@inline_kernel
def friction_ratio(sliding_speed_m_s, model, mu_c, mu_s, v_s, c_v):
    """g(v_t) with F_t = g(v_t) F_n (F_n <= 0), i.e. g = mu(|v_t|) tanh(c_v v_t); returns (g, dg/dv_t)."""
    t = math.tanh(c_v * sliding_speed_m_s)
    dt = c_v * (1.0 - t * t)
    if model == FrictionModel.STRIBECK:
        decay = math.exp(-((sliding_speed_m_s / v_s) ** 2))
        mu = mu_c + (mu_s - mu_c) * decay
        dmu = (mu_s - mu_c) * decay * (-2.0 * sliding_speed_m_s / (v_s * v_s))
        return mu * t, dmu * t + mu * dt
    return mu_c * t, mu_c * dt
