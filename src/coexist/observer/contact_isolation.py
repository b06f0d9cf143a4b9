"""isolate_contact: which of several contact candidates explains the residual.

Depth-space localisation can tie: an obstacle in front of the robot is at distance 0 from every
link it hides (SPEC section 3, occlusion rule), so a box on link 5 may also be "touching" links 4
and 6 in the image. The residual tells them apart: a contact force ``F`` at ``x_c`` on link ``i``
gives ``r = J_c^T F`` (SPEC eq. 5), with ``J_c`` zero beyond column ``i`` and torques about
joints ``1..i`` set by the line of action through ``x_c``. A candidate whose ``J_c^T`` leaves a
large part of ``r`` unexplained is not where the force acts.

The rule keeps the depth order unless the residual says otherwise: the first candidate (the
localizer's nearest) stays unless another one leaves less unexplained torque by more than
``rel_margin * |r|`` and ``abs_margin_nm``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from coexist._vec import norm
from coexist.errors import InputError
from coexist.observer.force_estimator import ForceEstimate, estimate_force


class Isolation(NamedTuple):
    """Result of :func:`isolate_contact`.

    Attributes:
        chosen: index of the chosen candidate (into the ``jacobians`` given).
        estimate: its force estimate (SPEC eq. 5).
        unexplained_nm: (k,) norm of the residual each candidate's ``J_c^T`` cannot explain [Nm].
    """

    chosen: int
    estimate: ForceEstimate
    unexplained_nm: np.ndarray  # (k,) [Nm]


def isolate_contact(
    jacobians: Sequence[np.ndarray],
    r: np.ndarray,
    rel_margin: float = 0.02,
    abs_margin_nm: float = 0.2,
    atol: float = 1e-4,
) -> Isolation:
    """The candidate contact whose Jacobian best explains the residual ``r``.

    Args:
        jacobians: one (3, n) contact Jacobian ``J_c`` per candidate, in the localizer's
            order (nearest first) [m/rad].
        r: (n,) residual [Nm].
        rel_margin: another candidate replaces the first only if it leaves less unexplained
            torque by more than this fraction of ``|r|`` [-] ...
        abs_margin_nm: ... and by more than this [Nm] (the residual's noise level).
        atol: singular values of ``J_c^T`` under this [m] count as zero (see
            :func:`~coexist.observer.force_estimator.estimate_force`).

    Raises:
        InputError: no candidate, or a Jacobian that does not match ``r``.
    """
    if len(jacobians) == 0:
        raise InputError("isolate_contact needs at least one candidate Jacobian")
    if not (rel_margin >= 0 and abs_margin_nm >= 0):
        raise InputError(
            f"margins must be >= 0, got rel_margin={rel_margin}, abs_margin_nm={abs_margin_nm}"
        )
    r = np.asarray(r, dtype=float)
    estimates = [estimate_force(J, r, atol=atol) for J in jacobians]
    unexplained = np.array([e.residual_nm for e in estimates])
    best = int(np.argmin(unexplained))
    margin = max(rel_margin * norm(r), abs_margin_nm)
    index = best if unexplained[0] - unexplained[best] > margin else 0
    return Isolation(index, estimates[index], unexplained)
