"""Nodal wall contact (MODEL.md §4) and friction (§5) laws, as compiled scalar kernels.

Each law returns its value and its partial derivatives, so that the Newton Jacobian is exact.
Sign convention: a normal force F_n < 0 pushes the node back toward the centre line.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum, auto
import math
from typing import TYPE_CHECKING, Optional

import numpy as np

from .jit import inline_kernel
from .layout import Indices

if TYPE_CHECKING:
    from .tube import Tube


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


#: friction_blend_m's default: 5 mm of arc length, a few elements' worth of a typical run, wide enough that
#: Newton follows a node across a boundary between coefficients
DEFAULT_FRICTION_BLEND_M = 0.005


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
    #: per tube segment, (mu_c, mu_s) over that segment's length; () for one pair along the whole tube
    segment_coefficients: tuple[tuple[float, float], ...] = ()
    #: the width (m) of arc length over which a node's coefficients pass from one segment's to the next's
    blend_m: float = DEFAULT_FRICTION_BLEND_M

    @property
    def varies_along(self) -> bool:
        """Whether the coefficients change along the tube (else the uniform path is taken)."""
        return any(pair != (self.kinetic_coefficient, self.static_coefficient) for pair in self.segment_coefficients)


class AlongColumn(Indices):
    """Columns a model appends to its packed segment table when the friction varies along the tube
    (`along_columns`): the segment's start (m of arc length from the entrance), its length (m), its
    mu_c and mu_s."""

    S0 = auto()
    LENGTH = auto()
    MU_C = auto()
    MU_S = auto()


N_ALONG = len(AlongColumn)


def with_friction_along(segment_params: np.ndarray, friction: FrictionLaw, segment_lengths_m) -> np.ndarray:
    """A packed segment table (n_segments, columns) with the AlongColumn columns of a friction law
    appended (the model's table: `update_friction_along` rewrites them in place)."""
    table = np.zeros((segment_params.shape[0], segment_params.shape[1] + N_ALONG))
    table[:, : segment_params.shape[1]] = segment_params
    update_friction_along(table, friction, segment_lengths_m)
    return table


def update_friction_along(table: np.ndarray, friction: FrictionLaw, segment_lengths_m) -> None:
    """Write a friction law's AlongColumn columns, the last N_ALONG of table, for segments of these
    lengths (m)."""
    lengths = np.asarray(segment_lengths_m, dtype=float)
    if friction.segment_coefficients and len(friction.segment_coefficients) != lengths.size:
        raise ValueError(f"friction: {len(friction.segment_coefficients)} segment coefficient pairs for a tube of "
                         f"{lengths.size} segments")
    along = table[:, table.shape[1] - N_ALONG :]
    along[:, AlongColumn.S0] = np.concatenate(([0.0], np.cumsum(lengths)[:-1]))
    along[:, AlongColumn.LENGTH] = lengths
    pairs = friction.segment_coefficients or ((friction.kinetic_coefficient, friction.static_coefficient),) * lengths.size
    along[:, AlongColumn.MU_C], along[:, AlongColumn.MU_S] = np.asarray(pairs, dtype=float).T


def pack_wall_parameters(prm: np.ndarray, slots: type[Indices], tube: Optional[Tube], contact: ContactLaw,
                         friction: FrictionLaw, wire_radius_m: float) -> None:
    """Write the wall's entries of a model's parameter vector prm, at the slots of its kernels'
    Param (WALL_A, WALL_B, WALL_K, WALL_C, FRICTION_MODEL, MU_C, MU_S, V_S, C_V, FRICTION_ALONG,
    FRICTION_BLEND_M, WIRE_RADIUS): the tube's contact offsets a, b (m; inf without a tube), the
    contact law, the friction law and the wire's radius (m), the friction force's lever arm."""
    P = slots
    prm[P.WALL_A] = tube.inner_offset_m if tube else math.inf
    prm[P.WALL_B] = tube.outer_offset_m if tube else math.inf
    prm[P.WALL_K] = contact.stiffness_n_m
    prm[P.WALL_C] = contact.damping_n_s_m
    prm[P.FRICTION_MODEL] = int(friction.model)
    prm[P.MU_C] = friction.kinetic_coefficient
    prm[P.MU_S] = friction.static_coefficient
    prm[P.V_S] = friction.stribeck_speed_m_s
    prm[P.C_V] = friction.regularisation_s_m
    prm[P.FRICTION_ALONG] = float(tube is not None and friction.varies_along)
    prm[P.FRICTION_BLEND_M] = friction.blend_m
    prm[P.WIRE_RADIUS] = wire_radius_m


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


@inline_kernel
def friction_ratio_weights(sliding_speed_m_s, model, v_s, c_v):
    """(w_c, w_s, tanh(c_v v_t), tanh(c_v v_t) / v_t): g = (w_c mu_c + w_s mu_s) tanh(c_v v_t), so
    dg/dmu = w tanh, and the ratio g / v_t of a slip speed has dratio/dmu = w tanh / v_t (c_v at
    v_t = 0, the limit)."""
    t = math.tanh(c_v * sliding_speed_m_s)
    per_speed = t / sliding_speed_m_s if sliding_speed_m_s != 0.0 else c_v
    if model == FrictionModel.STRIBECK:
        decay = math.exp(-((sliding_speed_m_s / v_s) ** 2))
        return 1.0 - decay, decay, t, per_speed
    return 1.0, 0.0, t, per_speed


@inline_kernel
def coefficients_along(arc_length_m, table, first_column, blend_m):
    """(mu_c, mu_s, dmu_c/ds, dmu_s/ds) at arc length s (m) of a foot point: the coefficients of the
    segment it lies in, passing to the next segment's over blend_m centred on their boundary by a
    C1 cubic (3 x^2 - 2 x^3). table: a packed segment table whose AlongColumn columns start at
    first_column. Behind the entrance, the first segment's."""
    mu_c = table[0, first_column + AlongColumn.MU_C]
    mu_s = table[0, first_column + AlongColumn.MU_S]
    dmu_c = dmu_s = 0.0
    for i in range(1, table.shape[0]):
        x = (arc_length_m - table[i, first_column + AlongColumn.S0]) / blend_m + 0.5
        if x <= 0.0:
            break  # the boundaries increase along the tube
        jump_c = table[i, first_column + AlongColumn.MU_C] - table[i - 1, first_column + AlongColumn.MU_C]
        jump_s = table[i, first_column + AlongColumn.MU_S] - table[i - 1, first_column + AlongColumn.MU_S]
        if x >= 1.0:
            mu_c += jump_c
            mu_s += jump_s
            continue
        h, dh = x * x * (3.0 - 2.0 * x), 6.0 * x * (1.0 - x) / blend_m
        mu_c += jump_c * h
        mu_s += jump_s * h
        dmu_c += jump_c * dh
        dmu_s += jump_s * dh
    return mu_c, mu_s, dmu_c, dmu_s
