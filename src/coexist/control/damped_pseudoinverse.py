"""DampedPseudoinverse: a singularity-robust right pseudoinverse of an (m, n) Jacobian, m <= n.

Choice (SPEC section 4, "singularity-robust pseudoinverse"): damped least squares with a damping
that is zero away from singularities and grows smoothly as the smallest singular value of the
Jacobian goes to zero (Maciejewski & Klein's variable damping):

    J# = J^T (J J^T + mu^2 I)^-1,
    mu^2 = mu_max^2 (1 - (sigma_min / eps)^2)   if sigma_min < eps,   else 0.

Away from singularities (``sigma_min >= eps``) this is the exact Moore-Penrose pseudoinverse, so
``P = I - J# J`` is the exact orthogonal null-space projector and the task is decoupled from the
null-space motion. Near a singularity the joint velocity stays bounded: along a singular direction
of singular value sigma the gain is ``sigma / (sigma^2 + mu^2) <= 1 / (2 mu)``, and exactly zero
for a lost rank (a contact Jacobian of a link near the base, or of a point on a joint axis).
``sigma_min^2`` is the smallest eigenvalue of the (m, m) matrix ``J J^T``, computed in closed form
for m = 3 (no LAPACK call on the 200 Hz path).
"""

from __future__ import annotations

import math

import numpy as np

from coexist.errors import ConfigError, InputError


def smallest_eigenvalue_sym3(A: np.ndarray) -> float:
    """Smallest eigenvalue of a symmetric (3, 3) matrix (closed form, trigonometric method)."""
    a00, a01, a02 = float(A[0, 0]), float(A[0, 1]), float(A[0, 2])
    a11, a12, a22 = float(A[1, 1]), float(A[1, 2]), float(A[2, 2])
    p1 = a01 * a01 + a02 * a02 + a12 * a12
    q = (a00 + a11 + a22) / 3.0
    b00, b11, b22 = a00 - q, a11 - q, a22 - q
    p2 = b00 * b00 + b11 * b11 + b22 * b22 + 2.0 * p1
    if p2 <= 1e-300:
        return q  # a multiple of the identity
    p = math.sqrt(p2 / 6.0)
    # r = det(B) / 2 with B = (A - q I) / p
    det = (
        b00 * (b11 * b22 - a12 * a12)
        - a01 * (a01 * b22 - a12 * a02)
        + a02 * (a01 * a12 - b11 * a02)
    )
    r = det / (2.0 * p * p * p)
    r = -1.0 if r < -1.0 else (1.0 if r > 1.0 else r)
    phi = math.acos(r) / 3.0
    return q + 2.0 * p * math.cos(phi + 2.0 * math.pi / 3.0)


class DampedPseudoinverse:
    """Variable-damping least-squares pseudoinverse of (m, n) matrices, with buffers.

    Args:
        m: rows of the Jacobian (task dimension).
        n: columns (joints).
        sigma_threshold: ``eps``, the smallest singular value below which damping starts
            [units of J, m/rad for positional Jacobians].
        damping_max: ``mu_max``, the damping reached at a singularity [same units].

    After :meth:`compute`, ``sigma_min`` and ``damping`` hold the values used.
    """

    def __init__(self, m: int, n: int, sigma_threshold: float, damping_max: float) -> None:
        if m < 1 or n < m:
            raise ConfigError(f"DampedPseudoinverse needs 1 <= m <= n, got m={m}, n={n}")
        if not (sigma_threshold >= 0.0 and damping_max >= 0.0):
            raise ConfigError(
                f"sigma_threshold and damping_max must be >= 0, got {sigma_threshold}, "
                f"{damping_max}"
            )
        if sigma_threshold == 0.0 or damping_max == 0.0:
            # a plain pseudoinverse needs a floor so that J J^T stays invertible
            sigma_threshold, damping_max = 1e-9, 1e-9
        self.m, self.n = m, n
        self.eps2 = sigma_threshold**2
        self.mu2_max = damping_max**2
        self._A = np.empty((m, m))
        self._inv = np.empty((m, m))
        self.sigma_min = 0.0
        self.damping = 0.0

    def compute(self, J: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """The (n, m) damped pseudoinverse of ``J`` (written into ``out`` when given)."""
        if J.shape != (self.m, self.n):
            raise InputError(f"Jacobian must have shape ({self.m}, {self.n}), got {J.shape}")
        A = self._A
        np.matmul(J, J.T, out=A)
        if not math.isfinite(float(np.trace(A))):  # its diagonal sums every squared entry
            raise InputError(f"Jacobian must be finite, got {J.tolist()}")
        lam = smallest_eigenvalue_sym3(A) if self.m == 3 else float(np.linalg.eigvalsh(A)[0])
        lam = max(lam, 0.0)
        self.sigma_min = math.sqrt(lam)
        mu2 = self.mu2_max * (1.0 - lam / self.eps2) if lam < self.eps2 else 0.0
        self.damping = math.sqrt(mu2)
        if mu2 > 0.0:
            A.flat[:: self.m + 1] += mu2
        if out is None:
            out = np.empty((self.n, self.m))
        if self.m == 3:
            # closed-form inverse of the symmetric positive (semi)definite 3x3 A
            a00, a01, a02 = float(A[0, 0]), float(A[0, 1]), float(A[0, 2])
            a11, a12, a22 = float(A[1, 1]), float(A[1, 2]), float(A[2, 2])
            c00 = a11 * a22 - a12 * a12
            c01 = a02 * a12 - a01 * a22
            c02 = a01 * a12 - a02 * a11
            det = a00 * c00 + a01 * c01 + a02 * c02
            if det <= 1e-300:
                out[...] = 0.0  # only for an all-zero J with damping disabled: no motion
                return out
            inv = self._inv
            inv[0, 0], inv[0, 1], inv[0, 2] = c00 / det, c01 / det, c02 / det
            inv[1, 1] = (a00 * a22 - a02 * a02) / det
            inv[1, 2] = (a01 * a02 - a00 * a12) / det
            inv[2, 2] = (a00 * a11 - a01 * a01) / det
            inv[1, 0], inv[2, 0], inv[2, 1] = inv[0, 1], inv[0, 2], inv[1, 2]
            np.matmul(J.T, inv, out=out)  # J^T (J J^T + mu^2 I)^-1
            return out
        try:
            X = np.linalg.solve(A, J)  # (J J^T + mu^2 I)^-1 J, A symmetric
        except np.linalg.LinAlgError:
            out[...] = 0.0
            return out
        np.copyto(out, X.T)
        return out
