"""Probe of a design not adopted (issue 23): SIMD across instruments, the instrument innermost
("lanes"), for the batched gym physics. Times three parts of the planar step at 10 elements in
the gym's tube, each written lane-wise against the package's scalar kernel run once per
instrument, in the same process: the element residual (e, D, stresses, assembly), the Bezier
closest-point quintic, and the banded LU solve with partial pivoting; then the Newton iterations
a step takes in the gym's task (random commands, 2000 periods) and what a step of W lanes that
iterate together until the slowest converges costs in iterations against one instrument's mean.

    .venv/bin/python scripts/probe_simd_lanes.py

Prints one line per part and lane count, and the iteration lines. doc/learning.md quotes a run.
"""

import math
import time

import numpy as np
from numba import njit
from flex_instrument_sim.physics import batch as B, kernels as K
from flex_instrument_sim.physics.bezier import nearest_parameter
from flex_instrument_sim.gym.tasks import Instruments, DEFAULT_SETTINGS

#: the package's kernel settings (physics/jit.py)
opts = dict(error_model="numpy", _nrt=False)


# ---------- 1. element residual (first order + stresses + accumulation), trig per node
@njit(**opts)
def elem_res_scalar(qs, vs, l0, ea, ei, damping, res, scratch, node_trig, reps):
    n_inst = qs.shape[0]
    for _r in range(reps):
        for i in range(n_inst):
            q = qs[i]
            v = vs[i]
            views = K.scratch_views(scratch[i])
            cache = views[-1]
            K._node_trig(q, node_trig[i])
            nn = q.shape[0] // 3
            for d in range(q.shape[0]):
                res[i, d] = 0.0
            for el in range(nn - 1):
                base = 3 * el
                l0e = l0[el]
                row, D = cache[el, 0], cache[el, 1:]
                K._element_first_order(q, node_trig[i], el, l0e, row, D)
                s0, s1, s2 = K._element_stresses(v, base, row, D, ea / l0e, ei / (l0e**3), damping)
                for j in range(6):
                    res[i, base + j] += D[0, j] * s0 + D[1, j] * s1 + D[2, j] * s2


@njit(**opts)
def elem_res_lanes(q, v, l0, ea, ei, damping, res, sn, cs, reps):
    # q, v, res: (dofs, W); sn, cs: (nodes, W)
    ndof, W = q.shape
    nn = ndof // 3
    for _r in range(reps):
        for node in range(nn):
            for k in range(W):
                sn[node, k] = math.sin(q[3 * node + 2, k])
                cs[node, k] = math.cos(q[3 * node + 2, k])
        for d in range(ndof):
            for k in range(W):
                res[d, k] = 0.0
        for el in range(nn - 1):
            b = 3 * el
            l0e = l0[el]
            s11 = ea / l0e
            sb = ei / (l0e**3)
            c30 = 1.0 / (30.0 * l0e)
            for k in range(W):
                lx = q[b + 3, k] - q[b, k]
                ly = q[b + 4, k] - q[b + 1, k]
                sp = sn[el, k]
                cp = cs[el, k]
                sq = sn[el + 1, k]
                cq = cs[el + 1, k]
                length = math.sqrt(lx * lx + ly * ly)
                e2 = sp * lx - cp * ly
                e3 = -sq * lx + cq * ly
                ux = lx / length
                uy = ly / length
                e1 = length - l0e + (2.0 * e2 * e2 + e2 * e3 + 2.0 * e3 * e3) * c30
                d10, d11, d12, d13, d14 = -sp, cp, cp * lx + sp * ly, sp, -cp
                d20, d21, d23, d24, d25 = sq, -cq, -sq, cq, -(cq * lx + sq * ly)
                g2 = (4.0 * e2 + e3) * c30
                g3 = (e2 + 4.0 * e3) * c30
                d00 = g2 * d10 + g3 * d20 - ux
                d01 = g2 * d11 + g3 * d21 - uy
                d02 = g2 * d12
                d03 = g2 * d13 + g3 * d23 + ux
                d04 = g2 * d14 + g3 * d24 + uy
                d05 = g3 * d25
                v0 = v[b, k]
                v1 = v[b + 1, k]
                v2 = v[b + 2, k]
                v3 = v[b + 3, k]
                v4 = v[b + 4, k]
                v5 = v[b + 5, k]
                r0 = d00 * v0 + d01 * v1 + d02 * v2 + d03 * v3 + d04 * v4 + d05 * v5
                r1 = d10 * v0 + d11 * v1 + d12 * v2 + d13 * v3 + d14 * v4
                r2 = d20 * v0 + d21 * v1 + d23 * v3 + d24 * v4 + d25 * v5
                t0 = e1 + damping * r0
                t1 = e2 + damping * r1
                t2 = e3 + damping * r2
                s0 = s11 * t0
                s1 = sb * (4.0 * t1 - 2.0 * t2)
                s2 = sb * (-2.0 * t1 + 4.0 * t2)
                res[b, k] += d00 * s0 + d10 * s1 + d20 * s2
                res[b + 1, k] += d01 * s0 + d11 * s1 + d21 * s2
                res[b + 2, k] += d02 * s0 + d12 * s1
                res[b + 3, k] += d03 * s0 + d13 * s1 + d23 * s2
                res[b + 4, k] += d04 * s0 + d14 * s1 + d24 * s2
                res[b + 5, k] += d05 * s0 + d25 * s2


# ---------- 2. Bezier quintic sign-change scan (the closest point's uniform part), per node
@njit(**opts)
def bez_scalar(px, py, P, c, reps):
    s = 0.0
    for _r in range(reps):
        for i in range(px.shape[0]):
            s += nearest_parameter(P[0], P[1], 0.0, P[2], P[3], 0.0, P[4], P[5], 0.0, P[6], P[7], 0.0, px[i], py[i], 0.0, c)
    return s


@njit(**opts)
def bez_lanes(px, py, P, c, best, reps):
    # px, py: (W,), c: (6, W); the scan's sign changes per lane, then a Newton refinement per lane (masked)
    W = px.shape[0]
    p1x, p1y, p2x, p2y, p3x, p3y, p4x, p4y = P[0], P[1], P[2], P[3], P[4], P[5], P[6], P[7]
    a2x, a2y = -3.0 * p1x + 3.0 * p2x, -3.0 * p1y + 3.0 * p2y
    a3x, a3y = 3.0 * p1x - 6.0 * p2x + 3.0 * p3x, 3.0 * p1y - 6.0 * p2y + 3.0 * p3y
    a4x = -p1x + 3.0 * p2x - 3.0 * p3x + p4x
    a4y = -p1y + 3.0 * p2y - 3.0 * p3y + p4y
    s = 0.0
    for _r in range(reps):
        for k in range(W):
            c[0, k] = p1x * a2x + p1y * a2y - (px[k] * a2x + py[k] * a2y)
            c[1, k] = 2.0 * (p1x * a3x + p1y * a3y) + a2x * a2x + a2y * a2y - 2.0 * (px[k] * a3x + py[k] * a3y)
            c[2, k] = 3.0 * (p1x * a4x + p1y * a4y) + 3.0 * (a2x * a3x + a2y * a3y) - 3.0 * (px[k] * a4x + py[k] * a4y)
            c[3, k] = 4.0 * (a2x * a4x + a2y * a4y) + 2.0 * (a3x * a3x + a3y * a3y)
            c[4, k] = 5.0 * (a3x * a4x + a3y * a4y)
            c[5, k] = 3.0 * (a4x * a4x + a4y * a4y)
            best[k] = -1.0
        for j in range(1, 33):
            lo = (j - 1) / 32.0
            hi = j / 32.0
            for k in range(W):
                flo = c[0, k] + lo * (c[1, k] + lo * (c[2, k] + lo * (c[3, k] + lo * (c[4, k] + lo * c[5, k]))))
                fhi = c[0, k] + hi * (c[1, k] + hi * (c[2, k] + hi * (c[3, k] + hi * (c[4, k] + hi * c[5, k]))))
                best[k] = lo if flo * fhi < 0.0 else best[k]
        for k in range(W):  # refinement: data-dependent, per lane
            u = best[k] + 1.0 / 64.0
            for _it in range(60):
                f = c[0, k] + u * (c[1, k] + u * (c[2, k] + u * (c[3, k] + u * (c[4, k] + u * c[5, k]))))
                sl = c[1, k] + u * (2.0 * c[2, k] + u * (3.0 * c[3, k] + u * (4.0 * c[4, k] + u * 5.0 * c[5, k])))
                un = u - f / sl
                if abs(un - u) < 1e-15:
                    u = un
                    break
                u = un
            s += u
    return s


# ---------- 3. band solve with partial pivoting (n=33, kl=ku=5): scalar per instrument vs lanes
@njit(**opts)
def band_scalar(bands, work, rhs, rwork, delta, reps):
    for _r in range(reps):
        for i in range(bands.shape[0]):
            for a in range(bands.shape[1]):
                rwork[a] = rhs[i, a]
                for b in range(bands.shape[2]):
                    work[a, b] = bands[i, a, b]
            K.band_solve(work, rwork, delta[i])


@njit(**opts)
def band_lanes(A0, b0, A, b, x, reps):
    # band storage with the lane innermost: A[i, c - i + kl, k] for columns i - kl .. i + kl + ku (the fill)
    n, width, W = A.shape
    kl = 5
    ku = 5
    for _r in range(reps):
        for i in range(n):  # a fresh copy each time, as the scalar side copies its band
            for c in range(width):
                for k in range(W):
                    A[i, c, k] = A0[i, c, k]
            for k in range(W):
                b[i, k] = b0[i, k]
        for j in range(n):
            last = min(n, j + kl + 1)
            right = min(n, j + kl + ku + 1)
            for k in range(W):
                # pivot per lane: the data-dependent row swap
                p = j
                best = abs(A[j, kl, k])
                for i in range(j + 1, last):
                    if abs(A[i, j - i + kl, k]) > best:
                        best = abs(A[i, j - i + kl, k])
                        p = i
                if p != j:
                    for c in range(j, right):
                        t = A[j, c - j + kl, k]
                        A[j, c - j + kl, k] = A[p, c - p + kl, k]
                        A[p, c - p + kl, k] = t
                    t = b[j, k]
                    b[j, k] = b[p, k]
                    b[p, k] = t
            for i in range(j + 1, last):
                for k in range(W):
                    f = A[i, j - i + kl, k] / A[j, kl, k]
                    A[i, j - i + kl, k] = f
                    b[i, k] -= f * b[j, k]
                for c in range(j + 1, right):
                    for k in range(W):
                        A[i, c - i + kl, k] -= A[i, j - i + kl, k] * A[j, c - j + kl, k]
        for j in range(n - 1, -1, -1):
            right = min(n, j + kl + ku + 1)
            for k in range(W):
                x[j, k] = b[j, k]
            for c in range(j + 1, right):
                for k in range(W):
                    x[j, k] -= A[j, c - j + kl, k] * x[c, k]
            for k in range(W):
                x[j, k] /= A[j, kl, k]


def timeit(fn, *a, rounds=7):
    fn(*a[:-1], 1)
    ts = []
    for _ in range(rounds):
        t0 = time.perf_counter()
        fn(*a)
        ts.append(time.perf_counter() - t0)
    return min(ts)


@njit(**opts)
def _period_iterations(
    dofs,
    fixed,
    prm,
    l0,
    seg_type,
    seg_par,
    step,
    band,
    scratch,
    node_out,
    node_trig,
    node_jac,
    reference,
    limits,
    command_m_s,
    h,
    steps,
    out,
):
    """One control period of one instrument as batch._step_instrument steps it, each step's Newton
    iterations in out (the halving pieces' summed)."""
    for s in range(steps):
        B.follow_velocity(reference, command_m_s, limits, h)
        drive_x = step[K.StepSetting.DRIVE_ORIGIN] + reference[B.Reference.X]
        out[s] = B._advance(
            dofs, fixed, prm, l0, seg_type, seg_par, step, band, scratch, node_out, node_trig, node_jac, h, drive_x, 25, 8
        )


def iteration_counts(inst, rng, periods=2000, episode=100):
    """Newton iterations of each physics step of one instrument under random speed commands."""
    b, a = inst.batch, inst.batch._arguments
    counts = []
    for k in range(periods):
        if k % episode == 0:
            inst.reset(0, rng)
        out = np.zeros(10, np.int64)
        _period_iterations(
            b.dofs[0],
            a[1],
            a[2],
            a[3],
            a[4],
            a[5],
            b.step_settings[0],
            a[7][0],
            a[8][0],
            a[9][0],
            a[10][0],
            a[11][0],
            b.reference[0],
            b.limits,
            rng.uniform(-0.1, 0.1),
            1e-3,
            10,
            out,
        )
        counts.extend(out)
    return np.array(counts)


def show(lanes: int, part: str, scalar_s: float, lanes_s: float, count: int, extra: str = "") -> None:
    """One line: the part's time per instrument (ns) scalar and lane-wise, and the gain."""
    print(f"W={lanes:2d} {part + ':':20s} scalar {scalar_s / count * 1e9:7.1f} ns  lanes {lanes_s / count * 1e9:7.1f} ns  "
          f"gain {scalar_s / lanes_s:4.2f}{extra}")


if __name__ == "__main__":
    inst = Instruments("reach", 1, "fine_bezier_mu05", None, 0.01, DEFAULT_SETTINGS)
    rng = np.random.default_rng(0)
    inst.reset(0, rng)
    b = inst.batch
    a = b._arguments
    for _ in range(50):
        b.advance(np.array([0.05]), np.zeros(1, bool))
    q0 = b.dofs[0, K._STATE + K.StateRow.Q].copy()
    v0 = b.dofs[0, K._STATE + K.StateRow.V].copy()
    prm = a[2]
    l0 = a[3]
    ea, ei, damp = prm[K.Param.EA], prm[K.Param.EI], prm[K.Param.DAMPING_S]
    reps = 20000
    for W in (4, 8, 16):
        qs = q0[None] + 1e-6 * rng.standard_normal((W, q0.size))
        vs = v0[None] + 1e-4 * rng.standard_normal((W, q0.size))
        res = np.zeros_like(qs)
        scratch = np.repeat(a[8][:1], W, axis=0)
        nt = np.zeros((W, q0.size // 3, 2))
        ql = np.ascontiguousarray(qs.T)
        vl = np.ascontiguousarray(vs.T)
        rl = np.zeros_like(ql)
        sn = np.zeros((q0.size // 3, W))
        cs = np.zeros_like(sn)
        ts = timeit(elem_res_scalar, qs, vs, l0, ea, ei, damp, res, scratch, nt, reps)
        tl = timeit(elem_res_lanes, ql, vl, l0, ea, ei, damp, rl, sn, cs, reps)
        err = np.abs(rl.T - res).max() / np.abs(res).max()
        show(W, "elements+stresses", ts, tl, reps * W, f"  rel.err {err:.1e}")
        # Bezier: the tube's second Bezier segment, points near its centre line
        P = a[5][1]
        from flex_instrument_sim.physics.tube import BezierPar

        Pc = np.array(
            [
                P[BezierPar.P1X],
                P[BezierPar.P1Y],
                P[BezierPar.P2X],
                P[BezierPar.P2Y],
                P[BezierPar.P3X],
                P[BezierPar.P3Y],
                P[BezierPar.P4X],
                P[BezierPar.P4Y],
            ]
        )
        uu = rng.uniform(0.05, 0.95, W)
        px = (
            (1 - uu) ** 3 * Pc[0]
            + 3 * uu * (1 - uu) ** 2 * Pc[2]
            + 3 * uu**2 * (1 - uu) * Pc[4]
            + uu**3 * Pc[6]
            + 1e-3 * rng.standard_normal(W)
        )
        py = (
            (1 - uu) ** 3 * Pc[1]
            + 3 * uu * (1 - uu) ** 2 * Pc[3]
            + 3 * uu**2 * (1 - uu) * Pc[5]
            + uu**3 * Pc[7]
            + 1e-3 * rng.standard_normal(W)
        )
        ts = timeit(bez_scalar, px, py, Pc, np.zeros(6), reps)
        tl = timeit(bez_lanes, px, py, Pc, np.zeros((6, W)), np.zeros(W), reps)
        show(W, "Bezier nearest", ts, tl, reps * W)
        # band: the Jacobian of a real iteration
        band = a[7][0].copy()
        K.assemble(q0, v0, prm, l0, a[4], a[5], 1.0, 1500.0, np.zeros_like(q0), band, a[8][0], a[9][0], a[10][0], a[11][0])
        fixed = a[1]
        for i in range(q0.size):
            if fixed[i]:
                band[i, :] = 0.0
                band[i, K.KL] = 1.0
            else:
                band[i, K.KL] += 1e6 * 1e-4
        bands = np.repeat(band[None], W, axis=0)
        rhs = rng.standard_normal((W, q0.size))
        ts = timeit(band_scalar, bands, band.copy(), rhs, np.zeros(q0.size), np.zeros((W, q0.size)), reps // 4)
        n = q0.size
        A = np.zeros((n, 16, W))
        for i in range(n):
            for j in range(max(0, i - 5), min(n, i + 6)):
                A[i, j - i + 5, :] = band[i, j - i + K.KL]
        bb = np.ascontiguousarray(rhs.T).copy()
        x = np.zeros((n, W))
        band_lanes(A, bb, A.copy(), bb.copy(), x, 1)
        ref = np.array(
            [
                np.linalg.solve(
                    np.array([[band[i, j - i + K.KL] if abs(i - j) <= 5 else 0.0 for j in range(n)] for i in range(n)]), rhs[w]
                )
                for w in range(W)
            ]
        )
        print("   lanes band solve rel.err", np.abs(x.T - ref).max() / np.abs(ref).max())
        t0 = time.perf_counter()
        band_lanes(A, bb, A.copy(), bb.copy(), x, reps // 4)
        tl = time.perf_counter() - t0  # later reps refactor factors: same operation count
        show(W, "band solve", ts, tl, (reps // 4) * W)

    counts = iteration_counts(inst, np.random.default_rng(1))
    print(f"newton iterations per step: mean {counts.mean():.2f}, failed steps {(counts < 0).sum()}")
    for W in (4, 8, 16):
        slowest = np.random.default_rng(2).choice(counts[counts >= 0], (200000, W)).max(axis=1).mean()
        print(
            f"W={W:2d} lanes iterating until the slowest: {slowest:.2f} iterations a step, "
            f"{slowest / counts.mean():.2f}x one instrument's mean"
        )
