"""The numba kernel of :class:`~coexist.observer.ContactRefiner`'s search over one link.

It computes, sample by sample, what the NumPy path of ``ContactRefiner._search`` computes
array-wise (:func:`~coexist.observer.contact_refiner._costs` and the cost around it): the
contact Jacobian of eq. 10 at the sample, the weighted least-squares force, the whitened
unexplained residual, the push test and the prior term. The 3x3 solve is Gaussian elimination
with partial pivoting (LAPACK's, in the same spirit), so costs agree with the NumPy path to
rounding (tested). One call replaces a dozen array passes and their temporaries: the search is
small work (a few hundred samples) done up to three times per control period.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np


@nb.njit(cache=True, nogil=True, error_model="numpy")
def search_link(  # type: ignore[no-untyped-def]
    points,  # (k, 3) samples, link frame [m]
    normals,  # (k, 3) outward normals, link frame
    R,  # (3, 3) link rotation, world
    o,  # (3,) link origin, world [m]
    prior,  # (3,) prior point, world [m]
    centre,  # (3,) centre of the searched ball, world [m]
    reach2,  # squared radius of the ball [m^2]
    jv,  # (3, n) linear part of the link Jacobian at o
    jw,  # (3, n) angular part
    r,  # (n,) residual [Nm]
    w,  # (n,) weights 1 / sigma_r [1/Nm]
    eps_w,  # regularisation of the weighted normal matrix
    inv_sd2,  # 1 / sigma_d^2 [1/m^2]
    min_push_cos,
    extra,  # cost added to every sample (another link than the camera's)
    prev,  # (3,) the same contact's point a tick ago, world [m]
    inv_st2,  # 1 / sigma_t^2 [1/m^2] (0: no such term)
    inv_sa,  # 1 / sigma_a [1/rad]: the force's angle to the inward normal (0: no such term)
):
    """(cost, index) of the cheapest admissible sample inside the ball; index -1: none."""
    n = r.shape[0]
    rw = np.empty(n)
    for j in range(n):
        rw[j] = r[j] * w[j]
    jc = np.empty((3, n))
    A = np.empty((3, 3))
    b = np.empty(3)
    best = np.inf
    best_k = -1
    for k in range(points.shape[0]):
        lx, ly, lz = points[k, 0], points[k, 1], points[k, 2]
        px = R[0, 0] * lx + R[0, 1] * ly + R[0, 2] * lz + o[0]
        py = R[1, 0] * lx + R[1, 1] * ly + R[1, 2] * lz + o[1]
        pz = R[2, 0] * lx + R[2, 1] * ly + R[2, 2] * lz + o[2]
        cx, cy, cz = px - centre[0], py - centre[1], pz - centre[2]
        if not cx * cx + cy * cy + cz * cz < reach2:
            continue
        dx, dy, dz = px - o[0], py - o[1], pz - o[2]
        # J_c = J_v - S(d) J_w (eq. 10), weighted per joint
        for j in range(n):
            jc[0, j] = (jv[0, j] - (dy * jw[2, j] - dz * jw[1, j])) * w[j]
            jc[1, j] = (jv[1, j] - (dz * jw[0, j] - dx * jw[2, j])) * w[j]
            jc[2, j] = (jv[2, j] - (dx * jw[1, j] - dy * jw[0, j])) * w[j]
        for a in range(3):
            s = 0.0
            for j in range(n):
                s += jc[a, j] * rw[j]
            b[a] = s
            for c in range(a, 3):
                s = 0.0
                for j in range(n):
                    s += jc[a, j] * jc[c, j]
                A[a, c] = s
                A[c, a] = s
            A[a, a] += eps_w
        f0, f1, f2 = _solve3(A, b)
        un2 = 0.0
        for j in range(n):
            e = rw[j] - (jc[0, j] * f0 + jc[1, j] * f1 + jc[2, j] * f2)
            un2 += e * e
        nlx, nly, nlz = normals[k, 0], normals[k, 1], normals[k, 2]
        nx = R[0, 0] * nlx + R[0, 1] * nly + R[0, 2] * nlz
        ny = R[1, 0] * nlx + R[1, 1] * nly + R[1, 2] * nlz
        nz = R[2, 0] * nlx + R[2, 1] * nly + R[2, 2] * nlz
        fn = math.sqrt(f0 * f0 + f1 * f1 + f2 * f2)
        push = -(f0 * nx + f1 * ny + f2 * nz) / max(fn, 1e-12)
        if not (push >= min_push_cos or fn < 1e-9):
            continue
        qx, qy, qz = px - prior[0], py - prior[1], pz - prior[2]
        cost = un2 + (qx * qx + qy * qy + qz * qz) * inv_sd2 + extra
        if inv_st2 > 0:
            tx, ty, tz = px - prev[0], py - prev[1], pz - prev[2]
            cost += (tx * tx + ty * ty + tz * tz) * inv_st2
        if inv_sa > 0 and fn >= 1e-9:
            a = math.acos(min(max(push, -1.0), 1.0)) * inv_sa
            cost += a * a
        if cost < best:
            best = cost
            best_k = k
    return best, best_k


@nb.njit(cache=True, nogil=True, error_model="numpy")
def _solve3(A, b):  # type: ignore[no-untyped-def]
    """x with A x = b for a 3x3 A (Gaussian elimination, partial pivoting; A, b are copied)."""
    M = np.empty((3, 4))
    for i in range(3):
        for j in range(3):
            M[i, j] = A[i, j]
        M[i, 3] = b[i]
    for col in range(3):
        piv = col
        for i in range(col + 1, 3):
            if abs(M[i, col]) > abs(M[piv, col]):
                piv = i
        if piv != col:
            for j in range(4):
                M[col, j], M[piv, j] = M[piv, j], M[col, j]
        for i in range(col + 1, 3):
            m = M[i, col] / M[col, col]
            for j in range(col, 4):
                M[i, j] -= m * M[col, j]
    x2 = M[2, 3] / M[2, 2]
    x1 = (M[1, 3] - M[1, 2] * x2) / M[1, 1]
    x0 = (M[0, 3] - M[0, 1] * x1 - M[0, 2] * x2) / M[0, 0]
    return x0, x1, x2
