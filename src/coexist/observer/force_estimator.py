"""Contact force estimation from the residual (SPEC eq. 5): ``F = (J_c^T)# r``.

Only force components outside the null space of ``J_c^T`` are observable; ``J_c^T`` (n x 3) can be
square, under- or over-determined and can lose rank (a contact on link 1 or 2 moves only one or
two joints). We solve by SVD with an explicit rank tolerance, return the minimum-norm force in
the observable subspace, and report that subspace: nothing unobservable is invented.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
from scipy.linalg.lapack import dgesdd as _gesdd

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
    if not (math.isfinite(np.vdot(J, J)) and math.isfinite(r.dot(r))):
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
    residual = math.sqrt(e.dot(e))
    cond = float(sk[0] / sk[-1]) if rank else float("inf")
    return ForceEstimate(force, Vk, rank, s, cond, residual)
