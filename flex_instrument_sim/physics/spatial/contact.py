"""Wall contact of one node in 3-D: the planar model's three-region normal law on the radial
offset, and friction on the slip velocity of the contact point including the wire's spin.

With c, t, k the closest centre-line point, tangent and curvature vector for a node at p (tube
frame), d = p - c (perpendicular to t), the radial offset x_n = |d| and e_n = d / x_n. The normal
force F_n(x_n, v_n = e_n . v) is MODEL.md §4's (contact.normal_force). The contact point is on the
wire's surface at p + r_o e_n; its slip over the wall, projected on the wall's tangent plane, is

    v_s = v - (e_n . v) e_n + r_o omega x e_n

and friction F_t = F_n mu(|v_s|) tanh(c_v |v_s|) v_s / |v_s| (contact.friction_ratio, the same
law as the planar model's on a 2-D slip) opposes it; its moment about the node is r_o e_n x F_t,
so that turning a wire that touches the wall takes torque.
Moving the node moves its foot point: ds = t . dp / (1 - k . d), dc = t ds, dt = k ds.
"""

from __future__ import annotations

from enum import auto

from ..contact import N_ALONG, ContactRegion, coefficients_along, friction_ratio, friction_ratio_weights, normal_force
from ..jit import inline_kernel, kernel
from ..layout import Indices
from ..centre_line import Closest3d as Foot

#: Below this c_v |v_s| the slip direction's turning term of the friction Jacobian is left out: it
#: is (g' - g/w)/w^2 w^2 ~ (c_v w)^2 of the rest there, and its two parts cancel to round-off.
_TINY_SLIP = 1e-4


class ContactOut(Indices):
    """Columns of the per-node contact output table: wall force (N) and moment (N m) on the node
    (tube frame), the normal force F_n (N, <= 0), the friction force's magnitude (N), the
    ContactRegion code."""

    FX = auto()
    FY = auto()
    FZ = auto()
    MX = auto()
    MY = auto()
    MZ = auto()
    FN = auto()
    FT = auto()
    REGION = auto()


N_CONTACT_OUT = len(ContactOut)


class ContactWrt(Indices):
    """Column blocks of the nodal contact Jacobian: d/d(position p, velocity v, angular velocity
    omega), three columns each. Its rows are the force (3) then the moment (3)."""

    P = 0
    V = 3
    W = 6


N_CONTACT_WRT = 9
N_CONTACT_ROWS = 6


class _Work(Indices):
    """Rows of the contact kernel's scratch (n, 9): d e_n, d v_s and d F_t (3 rows each), d F_n,
    over the ContactWrt columns."""

    DEN = 0
    DVS = 3
    DFT = 6
    DFN = 9


N_CONTACT_WORK = 10
_OUTSIDE, _FREE = float(ContactRegion.OUTSIDE), float(ContactRegion.FREE)
_TRANSITION, _FULL = float(ContactRegion.TRANSITION), float(ContactRegion.FULL)


@inline_kernel
def _cross(a, b):
    return a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]


@kernel
def node_contact(p, v, w, foot, prm_wall, seg_par, jac, work, out):
    """Wall force and moment on a node at p (3,) with velocity v and angular velocity w (tube
    frame) whose closest centre-line point is foot (centre_line.Closest3d): fills out (ContactOut) and, where there is a
    force, jac (6, 9): d(force, moment)/d(p, v, w). prm_wall: (a, b, k, c_w, friction model, mu_c,
    mu_s, v_s, c_v, r_o, along, blend) as WallParam; where along is set, the coefficients are those at
    the foot's arc length from the last contact.AlongColumn columns of seg_par (the packed segment
    table). work: scratch (N_CONTACT_WORK, 9)."""
    for r in range(N_CONTACT_OUT):
        out[r] = 0.0
    out[ContactOut.REGION] = _FREE
    a, b = prm_wall[WallParam.A], prm_wall[WallParam.B]
    d = (p[0] - foot[Foot.CX], p[1] - foot[Foot.CY], p[2] - foot[Foot.CZ])
    offset = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]) ** 0.5
    if offset < a:
        return
    out[ContactOut.REGION] = _TRANSITION if offset <= b else _FULL
    en = (d[0] / offset, d[1] / offset, d[2] / offset)
    vn = en[0] * v[0] + en[1] * v[1] + en[2] * v[2]
    fn, dfn_dx, dfn_dv = normal_force(offset, vn, a, b, prm_wall[WallParam.K], prm_wall[WallParam.C])
    if fn >= 0.0:
        return  # wall damping would pull the node into the wall: clipped (MODEL.md §4)
    ro = prm_wall[WallParam.WIRE_RADIUS]
    spin = _cross(w, en)
    vs = (v[0] - vn * en[0] + ro * spin[0], v[1] - vn * en[1] + ro * spin[1], v[2] - vn * en[2] + ro * spin[2])
    speed = (vs[0] * vs[0] + vs[1] * vs[1] + vs[2] * vs[2]) ** 0.5
    model = int(prm_wall[WallParam.FRICTION_MODEL])
    mu_c, mu_s, v_s, c_v = prm_wall[WallParam.MU_C], prm_wall[WallParam.MU_S], prm_wall[WallParam.V_S], prm_wall[WallParam.C_V]
    dmu_c = dmu_s = 0.0
    if prm_wall[WallParam.FRICTION_ALONG] != 0.0:
        mu_c, mu_s, dmu_c, dmu_s = coefficients_along(foot[Foot.S], seg_par, seg_par.shape[1] - N_ALONG,
                                                      prm_wall[WallParam.FRICTION_BLEND_M])
    g, dg = friction_ratio(speed, model, mu_c, mu_s, v_s, c_v)
    if speed > 0.0:
        ratio = g / speed  # F_t = F_n ratio v_s
        turn = (dg - ratio) / (speed * speed) if c_v * speed > _TINY_SLIP else 0.0
    else:
        ratio, turn = dg, 0.0
    ft = (fn * ratio * vs[0], fn * ratio * vs[1], fn * ratio * vs[2])
    moment = _cross(en, ft)
    out[ContactOut.FX], out[ContactOut.FY], out[ContactOut.FZ] = fn * en[0] + ft[0], fn * en[1] + ft[1], fn * en[2] + ft[2]
    out[ContactOut.MX], out[ContactOut.MY], out[ContactOut.MZ] = ro * moment[0], ro * moment[1], ro * moment[2]
    out[ContactOut.FN] = fn
    out[ContactOut.FT] = -fn * ratio * speed

    # d e_n / dp = ((I - e_n e_n^T) - t t^T / (1 - k . d)) / x_n; e_n depends on nothing else.
    t = (foot[Foot.TX], foot[Foot.TY], foot[Foot.TZ])
    kd = foot[Foot.KX] * d[0] + foot[Foot.KY] * d[1] + foot[Foot.KZ] * d[2]
    foot_scale = 1.0 / (1.0 - kd)
    work[:, :] = 0.0
    den, dvs, dft = work[_Work.DEN : _Work.DEN + 3], work[_Work.DVS : _Work.DVS + 3], work[_Work.DFT : _Work.DFT + 3]
    dfn = work[_Work.DFN]
    for i in range(3):
        for j in range(3):
            den[i, ContactWrt.P + j] = ((1.0 if i == j else 0.0) - en[i] * en[j] - t[i] * t[j] * foot_scale) / offset
    # d v_s / d e_n = -(e_n . v) I - e_n v^T + r_o [w]x, applied to d e_n / dp.
    wx = ((0.0, -w[2], w[1]), (w[2], 0.0, -w[0]), (-w[1], w[0], 0.0))
    for i in range(3):
        for j in range(3):
            acc = 0.0
            for m in range(3):
                dvs_den = -(vn if i == m else 0.0) - en[i] * v[m] + ro * wx[i][m]
                acc += dvs_den * den[m, ContactWrt.P + j]
            dvs[i, ContactWrt.P + j] = acc
            dvs[i, ContactWrt.V + j] = (1.0 if i == j else 0.0) - en[i] * en[j]
    # d(omega x e_n)/d omega = -[e_n]x
    enx = ((0.0, -en[2], en[1]), (en[2], 0.0, -en[0]), (-en[1], en[0], 0.0))
    for i in range(3):
        for j in range(3):
            dvs[i, ContactWrt.W + j] = -ro * enx[i][j]
    for j in range(3):
        dfn[ContactWrt.P + j] = dfn_dx * en[j] + dfn_dv * (v[0] * den[0, j] + v[1] * den[1, j] + v[2] * den[2, j])
        dfn[ContactWrt.V + j] = dfn_dv * en[j]
    dratio_ds = 0.0  # through the coefficients, where they change along the tube (ds = foot_scale t . dp)
    if dmu_c != 0.0 or dmu_s != 0.0:
        w_c, w_s, _, per_speed = friction_ratio_weights(speed, model, v_s, c_v)
        dratio_ds = (w_c * dmu_c + w_s * dmu_s) * per_speed * foot_scale
    for c in range(N_CONTACT_WRT):
        # d F_t = ratio v_s dF_n + F_n (ratio I + turn v_s v_s^T) d v_s
        vs_dvs = vs[0] * dvs[0, c] + vs[1] * dvs[1, c] + vs[2] * dvs[2, c]
        for i in range(3):
            dft[i, c] = ratio * vs[i] * dfn[c] + fn * (ratio * dvs[i, c] + turn * vs[i] * vs_dvs)
            if c < ContactWrt.V:
                dft[i, c] += fn * dratio_ds * vs[i] * t[c]
        for i in range(3):
            jac[i, c] = en[i] * dfn[c] + fn * den[i, c] + dft[i, c]
        # d M = r_o (d e_n x F_t + e_n x d F_t)
        de = (den[0, c], den[1, c], den[2, c])
        dt_ = (dft[0, c], dft[1, c], dft[2, c])
        m1 = _cross(de, ft)
        m2 = _cross(en, dt_)
        for i in range(3):
            jac[3 + i, c] = ro * (m1[i] + m2[i])


class WallParam(Indices):
    """The wall and friction entries node_contact reads, in this order (a slice of the model's
    parameter vector): offsets a < b (m), stiffness (N/m), damping (N s/m), a FrictionModel code,
    mu_c, mu_s, Stribeck speed (m/s), c_v (s/m), the wire's radius r_o (m), whether the coefficients
    vary along the tube (1) and their blend across a segment boundary (m)."""

    A = auto()
    B = auto()
    K = auto()
    C = auto()
    FRICTION_MODEL = auto()
    MU_C = auto()
    MU_S = auto()
    V_S = auto()
    C_V = auto()
    WIRE_RADIUS = auto()
    FRICTION_ALONG = auto()
    FRICTION_BLEND_M = auto()


N_WALL_PARAMS = len(WallParam)
