"""Contact force estimation from the residual (SPEC eq. 5): ``F = (J_c^T)# r``.

Only force components outside the null space of ``J_c^T`` are observable; ``J_c^T`` (n x 3) can be
square, under- or over-determined and can lose rank (a contact on link 1 or 2 moves only one or
two joints). We solve by SVD with an explicit rank tolerance, return the minimum-norm force in
the observable subspace, and report that subspace: nothing unobservable is invented.
"""

from __future__ import annotations

__all__ = ["ForceEstimate", "complete_along_normal", "estimate_force"]

import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
from scipy.linalg.lapack import dgesdd as _gesdd

from coexist._vec import norm
from coexist.errors import InputError


class ForceEstimate(NamedTuple):
    """Result of :func:`estimate_force`.

    Attributes:
        force: estimated force(s) [N], (3,) for one contact or (3 k,) stacked for k contacts
            (or (6 k,) force and moment [N, Nm] with ``wrench=True``); world frame.
        observable: orthonormal basis of the observable force directions, (3 k, rank).
        rank: number of observable directions.
        singular_values: of ``J_c^T`` [m], descending.
        condition: ratio of largest to smallest kept singular value (inf when rank is 0).
        residual_nm: norm of the part of ``r`` no contact force explains [Nm].
    """

    force: np.ndarray
    observable: np.ndarray
    rank: int
    singular_values: np.ndarray
    condition: float
    residual_nm: float

    @property
    def full_rank(self) -> bool:
        return self.rank == self.force.shape[0]


def estimate_force(
    jacobians: np.ndarray | Sequence[np.ndarray],
    r: np.ndarray,
    rtol: float = 1e-3,
    atol: float = 1e-4,
) -> ForceEstimate:
    """Force(s) at contact point(s) that best explain the residual ``r``.

    Args:
        jacobians: contact Jacobian ``J_c`` (3, n), or several stacked / as a sequence
            ((3 k, n)); a (6, n) Jacobian ``[J_c; J_omega]`` gives a force-and-moment wrench.
        r: residual (n,) [Nm].
        rtol: singular values below ``rtol * sigma_max`` count as zero.
        atol: singular values below ``atol`` [m] count as zero (a lever arm under 0.1 mm).
    """
    J = jacobians if isinstance(jacobians, np.ndarray) else np.vstack(list(jacobians))
    if J.dtype != np.float64:
        J = J.astype(float)
    r = np.asarray(r, dtype=float)
    if J.ndim != 2 or r.ndim != 1 or J.shape[1] != r.shape[0]:
        raise InputError(
            f"contact Jacobian must be (3k, n) with n = len(r) = {r.shape}, got {J.shape}"
        )
    if not (math.isfinite(np.vdot(J, J)) and math.isfinite(r @ r)):
        raise InputError("contact Jacobian and residual must be finite")
    # J_c^T = U S V^T  with U (n, m), V (m, m): F = V S^-1 U^T r on the kept directions.
    # LAPACK's gesdd straight away: numpy's svd wrapper costs more than the 7x3 SVD itself.
    U, s, Vt, info = _gesdd(J.T, full_matrices=0)
    if info != 0:
        raise InputError(f"SVD of the contact Jacobian did not converge (LAPACK info {info})")
    rank = int(np.count_nonzero(s > max(atol, rtol * (s[0] if s.size else 0.0))))
    Uk, sk, Vk = U[:, :rank], s[:rank], Vt[:rank].T  # singular values come sorted
    coeff = r @ Uk
    force = Vk @ (coeff / sk)
    e = r - Uk @ coeff
    residual = norm(e)
    cond = float(sk[0] / sk[-1]) if rank else float("inf")
    return ForceEstimate(force, Vk, rank, s, cond, residual)


def complete_along_normal(
    estimate: ForceEstimate, normal: np.ndarray, max_gain: float = 2.0
) -> ForceEstimate:
    """``estimate`` with its unobservable part taken from the contact's surface normal.

    Of the forces ``F = F_0 + N a`` that explain the residual as ``F_0`` does (``F_0`` the
    minimum-norm estimate, ``N`` an orthonormal basis of the null space of ``J_c^T``), the one
    with the smallest component tangent to the surface: a contact force within a friction cone
    lies near the normal. With ``c = N^T n``, ``n`` the unit normal, that is
    ``a = c (n . F_0) / (1 - |c|^2)``: nothing is added where the normal is observable
    (``c = 0``) or ``F_0`` has no normal component. Where the normal is (nearly) unobservable
    itself the push's size cannot be inferred: the denominator is kept at ``>= 1 / max_gain``,
    so the added force is at most ``max_gain |n . F_0|``.

    Args:
        estimate: one contact's estimate from :func:`estimate_force`, force (3,).
        normal: (3,) surface normal at the contact point (either sign; need not be unit).
        max_gain: the denominator ``1 - |c|^2`` is kept ``>= 1 / max_gain`` [-], > 0.

    Returns:
        the same estimate with ``force`` completed; ``observable``, ``rank`` and the rest
        still describe what the residual measured.
    """
    f0 = estimate.force
    if f0.shape != (3,):
        raise InputError(f"one contact's force (3,) is needed, got {f0.shape}")
    n = np.asarray(normal, dtype=float)
    nn = norm(n) if n.shape == (3,) else float("nan")
    if not (math.isfinite(nn) and nn > 0):
        raise InputError(f"normal must be a finite nonzero (3,) vector, got {normal!r}")
    if not max_gain > 0:
        raise InputError(f"max_gain must be > 0, got {max_gain}")
    if estimate.rank >= 3:
        return estimate
    n = n / nn
    V = estimate.observable  # (3, rank)
    # the null-space direction nearest to n, scaled: N c = n - V V^T n
    nc = n - V @ (V.T @ n)
    c2 = float(nc @ nc)
    if c2 < 1e-12:
        return estimate
    a = float(n @ f0) / max(1.0 - c2, 1.0 / max_gain)
    return estimate._replace(force=f0 + a * nc)
