"""JointLimiter: keep a joint-velocity command inside the velocity and position limits.

The command arrives as two parts, ``dq = a + b``: ``a`` the primary part (the end-effector task
``J# u``, or in abort the admittance ``J_c# xc_dot``) and ``b`` the secondary, null-space part.
Per joint the admissible interval ``[lo, hi]`` is the intersection of

- the velocity limit: ``|dq_i| <= velocity_margin * dq_max_i``;
- the position-limit guard: with ``d`` the distance to the limit shrunk by ``limit_margin``, the
  joint may approach at most ``min(sqrt(2 a_max d), d / T_c)``, i.e. it can always brake with
  ``limit_deceleration`` before the margin and never crosses it within one period; past the margin
  (``d < 0``) it is driven back at ``d / T_c``.

Resolution (a simple task-priority saturation, documented in SPEC terms as "scaling of the whole
dq"):
1. if ``a + b`` is admissible it is returned unchanged (the common case, no cost);
2. else, against the velocity limits, the secondary part is scaled by the largest ``s`` in
   [0, 1] that keeps ``a + s b`` within them, so the task keeps its speed and the self-motion
   gives way first;
3. if ``a`` alone exceeds a velocity limit, ``a`` is scaled as a whole (direction kept: the end
   effector slows down along its path instead of leaving it) and ``b`` dropped;
4. a final per-joint clip enforces the whole interval, position guard included: a joint at its
   guard stops there (or is driven back past its margin) and the other joints keep their
   command. The command is thus continuous in ``q``. (When the guard's room also scaled the
   other joints, a joint just inside its margin stalled the whole command and, one period
   later just past it, was clipped alone: the command alternated between the two.)
5. with a Jacobian of the primary task (``apply(..., jacobian=J)``), what the clip of step 4
   took from the task velocity ``J dq`` is given back through the joints that are not at a
   bound: ``dq_F += (J_F)# J (dq_target - dq)`` with ``J_F`` the columns of the free joints and
   ``#`` a damped pseudoinverse; a joint that this pushes past its bound is clipped and leaves
   the free set, and the step is repeated (at most ``n`` times). This is the redistribution of
   the Saturation in the Null Space method (Flacco, De Luca, Khatib, "Control of redundant
   robots under hard joint constraints: saturation in the null space", IEEE T-RO 31(3), 2015)
   for one task: the end effector (in abort, the contact point) keeps its velocity while a
   joint sits at its guard, as long as the free joints can make it. Not in the paper;
   ``ControllerConfig.limit_redistribution`` turns it off.
6. where the free joints cannot make it (the task velocity lost over 0.1 mm/s), the secondary
   part is scaled down until they can (SNS's scaling of the secondary task, by bisection), and
   dropped if even the task alone cannot be kept. A joint clipped at its guard leaves the
   other joints' share of the self-motion moving the task; cancelling it may need more than
   their velocity limits, and then the task was lost (a posture pulling joints 1 and 3 past
   their guards: 12 mm, in a 130 ms cycle between that and the free motion).

With ``max_acceleration`` (optional, not in the paper), no joint's command may change by more
than ``a_max T_c`` from the previous command ``dq_prev`` in one period, with the same priority:
the secondary part is scaled (towards 0) first. Where that cannot do it, because the previous
command moved fast in the null space and the new one asks that self-motion to stop (a relax
push on a link near the base asks for fast opposite turns of joints 1 and 3 and then lets go),
and the primary task's null-space projector ``P`` is given, some of the previous command's
self-motion is kept: ``dq = dq_t + c P (dq_prev - dq_t)`` with the smallest ``c`` in [0, 1]
that bounds the change (``dq_t`` the command before the bound; ``c = 1`` leaves only the task
part of the change, ``(I - P) (dq_t - dq_prev)``), so the self-motion brakes at ``a_max`` while
the task keeps its velocity (``J P = 0``). Only if that does not suffice either (or without
``P``), the whole change from ``dq_prev`` is scaled (direction kept), and the task velocity with
it. The results stay within the velocity limits where ``dq_prev`` and ``dq_t`` do (convex
combinations; the carried share is chosen within them); the position guard's clip is applied
again after it and takes precedence.
"""

from __future__ import annotations

import math

import numpy as np

from coexist.control.damped_pseudoinverse import DampedPseudoinverse
from coexist.errors import InputError
from coexist.robot.model import RobotModel

#: task velocity the redistribution may leave lost before the secondary part is scaled [m/s]
_TASK_LOST_TOL = 1e-4


def _scale_interval(c: np.ndarray, r: np.ndarray, m: np.ndarray) -> tuple[float, float]:
    """``(s_lo, s_hi)``: the interval of the scales ``s`` with ``|c_i + s r_i| <= m_i`` on every
    joint (``s_lo > s_hi``: none). Velocity limits and the change bound are symmetric, so every
    scaling of the limiter is this one question."""
    s_lo, s_hi = -math.inf, math.inf
    for i in range(c.size):
        ci, ri, mi = c[i], r[i], m[i]
        if ri > 0.0:
            s_hi, s_lo = min(s_hi, (mi - ci) / ri), max(s_lo, (-mi - ci) / ri)
        elif ri < 0.0:
            s_hi, s_lo = min(s_hi, (-mi - ci) / ri), max(s_lo, (mi - ci) / ri)
        elif abs(ci) > mi:
            return 1.0, -1.0
    return s_lo, s_hi


class JointLimiter:
    """Velocity-limit scaling and position-limit guard for one robot.

    Args:
        robot: gives ``q_min``, ``q_max`` [rad] and ``dq_max`` [rad/s].
        control_period: ``T_c`` [s].
        velocity_margin: fraction of ``dq_max`` allowed.
        limit_margin: distance kept from the position limits [rad].
        limit_deceleration: braking deceleration assumed by the guard [rad/s^2].
        max_acceleration: (n,) or scalar bound on the command's change per period divided by
            ``T_c`` [rad/s^2]; None: no bound (the paper's controller).
        redistribution_sigma_threshold, redistribution_damping_max: the damped pseudoinverse
            of the free joints' (3, n) Jacobian in step 5 (see
            :class:`~coexist.control.damped_pseudoinverse.DampedPseudoinverse`) [m/rad].
    """

    def __init__(
        self,
        robot: RobotModel,
        control_period: float,
        velocity_margin: float = 0.95,
        limit_margin: float = 0.05,
        limit_deceleration: float = 10.0,
        max_acceleration: float | np.ndarray | None = None,
        redistribution_sigma_threshold: float = 0.04,
        redistribution_damping_max: float = 0.04,
    ) -> None:
        n = robot.n
        self.n = n
        self.v_max = velocity_margin * robot.dq_max
        self._v_min = -self.v_max
        self.q_hi = robot.q_max - limit_margin
        self.q_lo = robot.q_min + limit_margin
        self.T = float(control_period)
        self.two_a = 2.0 * float(limit_deceleration)
        self.dv_max = (
            None
            if max_acceleration is None
            else np.broadcast_to(np.asarray(max_acceleration, dtype=float), (n,)) * self.T
        )
        self._dv = np.empty(n)
        self._ratio = np.empty(n)
        self._pa = np.empty(n)
        self._rest = np.empty(n)
        self.lo = np.empty(n)
        self.hi = np.empty(n)
        self._d = np.empty(n)
        self._s = np.empty(n)
        self._target = np.empty(n)
        self._zero = np.zeros(n)
        self._free = np.empty(n, dtype=np.bool_)
        self._JF = np.empty((3, n))
        self._JFp = np.empty((n, 3))
        self._e = np.empty(3)
        self._step = np.empty(n)
        self._carry = np.empty(n)
        self._carry_dv = np.empty(n)
        self._pinv = DampedPseudoinverse(
            3, n, redistribution_sigma_threshold, redistribution_damping_max
        )
        #: scale applied to the secondary / primary part at the last call (1.0 = untouched)
        self.scale_secondary = 1.0
        self.scale_primary = 1.0
        #: ``max_acceleration``: scale of the secondary part (1.0 = untouched, 0.0: the primary
        #: part's change scaled too, or the previous self-motion carried)
        self.scale_change = 1.0
        #: ``max_acceleration``: share ``c`` of the previous command's self-motion kept (0.0:
        #: none; nan: it did not suffice and the whole change was scaled)
        self.carried = 0.0
        #: step 5: joints held at a bound, and the task velocity still lost after it [m/s]
        self.redistributed = False
        self.task_velocity_lost = 0.0

    def bounds(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Admissible joint velocity interval ``(lo, hi)`` at ``q`` [rad/s] (internal buffers)."""
        d, s, lo, hi = self._d, self._s, self.lo, self.hi
        np.subtract(self.q_hi, q, out=d)
        np.maximum(d, 0.0, out=s)
        np.multiply(s, self.two_a, out=s)
        np.sqrt(s, out=s)
        np.divide(d, self.T, out=hi)
        np.minimum(hi, s, out=hi)
        np.subtract(q, self.q_lo, out=d)
        np.maximum(d, 0.0, out=s)
        np.multiply(s, self.two_a, out=s)
        np.sqrt(s, out=s)
        np.divide(d, self.T, out=lo)
        np.minimum(lo, s, out=lo)
        np.negative(lo, out=lo)
        np.minimum(hi, self.v_max, out=hi)
        np.maximum(hi, self._v_min, out=hi)
        np.minimum(lo, self.v_max, out=lo)
        np.maximum(lo, self._v_min, out=lo)
        return lo, hi

    def apply(
        self,
        q: np.ndarray,
        a: np.ndarray,
        b: np.ndarray,
        out: np.ndarray,
        dq_prev: np.ndarray | None = None,
        jacobian: np.ndarray | None = None,
        projector: np.ndarray | None = None,
    ) -> np.ndarray:
        """The admissible command from primary ``a``, secondary ``b`` [rad/s], into ``out``
        (``dq_prev``: the previous command [rad/s], for ``max_acceleration``; ``jacobian``:
        the (3, n) Jacobian of the primary task [m/rad], for the redistribution of step 5;
        ``projector``: the (n, n) null-space projector of that task, for braking a
        self-motion within ``max_acceleration`` without touching the task).

        Raises:
            InputError: ``q``, ``a``, ``b``, ``dq_prev`` or ``out`` not a numpy array of shape
                (n,), a non-finite value in one of the first four, or a ``jacobian`` or
                ``projector`` of the wrong shape.
        """
        for name, v in (("q", q), ("a", a), ("b", b), ("dq_prev", dq_prev), ("out", out)):
            if v is None:
                continue
            if not isinstance(v, np.ndarray) or v.shape != (self.n,):
                raise InputError(
                    f"{name} must be a numpy array of shape ({self.n},), got "
                    f"{type(v).__name__} of shape {np.shape(v)}"
                )
            if name != "out" and not math.isfinite(float(v @ v)):  # one dot: cheap at 200 Hz
                raise InputError(f"{name} must be finite, got {v}")
        if jacobian is not None and jacobian.shape != (3, self.n):
            raise InputError(f"jacobian must have shape (3, {self.n}), got {jacobian.shape}")
        if projector is not None and projector.shape != (self.n, self.n):
            raise InputError(
                f"projector must have shape ({self.n}, {self.n}), got {projector.shape}"
            )
        lo, hi = self.bounds(q)
        np.add(a, b, out=out)
        self.scale_primary = self.scale_secondary = self.scale_change = 1.0
        self.carried = 0.0
        self.redistributed = False
        self.task_velocity_lost = 0.0
        if not ((out >= lo).all() and (out <= hi).all()):
            self._saturate(a, b, lo, hi, out, jacobian)
        if self.dv_max is not None and dq_prev is not None:
            self._bound_change(a, dq_prev, lo, hi, out, projector)
        return out

    def _bound_change(
        self,
        a: np.ndarray,
        prev: np.ndarray,
        lo: np.ndarray,
        hi: np.ndarray,
        out: np.ndarray,
        P: np.ndarray | None = None,
    ) -> None:
        """Bound ``out - prev`` by ``dv_max``: the secondary part's share of the command is
        scaled first (the task keeps its speed), then some of the previous self-motion is
        carried (with ``P``; the task keeps its speed), then, if neither suffices, the whole
        change is scaled (its direction kept)."""
        dv, ratio, dv_max = self._dv, self._ratio, self.dv_max
        assert dv_max is not None
        np.subtract(out, prev, out=dv)
        np.abs(dv, out=ratio)
        ratio /= dv_max
        if ratio.max() <= 1.0:
            return
        # the primary part as it stands in ``out`` and the rest (secondary, after saturation)
        pa = self._pa
        np.multiply(a, self.scale_primary, out=pa)
        rest = self._rest
        np.subtract(out, pa, out=rest)
        # largest s in [0, 1] with |pa + s rest - prev| <= dv_max on every joint
        np.subtract(pa, prev, out=dv)  # the change with s = 0
        s_lo, s_hi = _scale_interval(dv, rest, dv_max)
        s_lo, s_hi = max(s_lo, 0.0), min(s_hi, 1.0)
        if s_lo <= s_hi and s_hi >= 0.0:
            self.scale_change = s_hi
            np.multiply(rest, s_hi, out=out)
            out += pa
        elif P is not None and self._carry_self_motion(prev, out, P):
            self.scale_change = 0.0
        else:  # the primary part alone changes too fast: scale its whole change
            self.carried = math.nan
            np.abs(dv, out=ratio)
            ratio /= dv_max
            self.scale_change = 0.0
            dv *= 1.0 / max(float(ratio.max()), 1.0)
            np.add(prev, dv, out=out)
        np.minimum(out, hi, out=out)
        np.maximum(out, lo, out=out)

    def _carry_self_motion(self, prev: np.ndarray, out: np.ndarray, P: np.ndarray) -> bool:
        """``out += c P (prev - out)`` with the smallest ``c`` in [0, 1] that keeps
        ``|out - prev| <= dv_max`` (within the velocity limits); False, ``out`` untouched,
        where none does."""
        carry, dv, dv_max = self._carry, self._carry_dv, self.dv_max  # (self._dv untouched)
        assert dv_max is not None
        np.subtract(prev, out, out=dv)
        np.matmul(P, dv, out=carry)
        dv *= -1.0  # out - prev, the change with c = 0
        c_lo, c_hi = _scale_interval(dv, carry, dv_max)
        c_lo, c_hi = max(c_lo, 0.0), min(c_hi, 1.0)
        v_lo, v_hi = _scale_interval(out, carry, self.v_max)
        c_lo, c_hi = max(c_lo, v_lo), min(c_hi, v_hi)
        if c_lo > c_hi:
            return False
        self.carried = c_lo
        carry *= c_lo
        out += carry
        return True

    def _saturate(
        self,
        a: np.ndarray,
        b: np.ndarray,
        lo: np.ndarray,
        hi: np.ndarray,
        out: np.ndarray,
        jacobian: np.ndarray | None = None,
    ) -> None:
        # the scaling answers the velocity limits only; the position guard clips its joint
        # (a scale set by a joint's room before its margin would jump from about 0 to 1 as
        # the joint crosses it, and the whole command chatter at the margin)
        vhi = self.v_max
        if ((a < self._v_min) | (a > vhi)).any():
            # scale the primary part as a whole; the null space gets no room
            s_a = min(max(_scale_interval(self._zero, a, vhi)[1], 0.0), 1.0)
            np.multiply(a, s_a, out=out)
            self.scale_primary, self.scale_secondary = s_a, 0.0
            self._clip(out, lo, hi, jacobian)
            return
        s_b = min(max(_scale_interval(a, b, vhi)[1], 0.0), 1.0)
        self._secondary(a, b, s_b, lo, hi, out, jacobian)
        if jacobian is None or s_b == 0.0 or self.task_velocity_lost <= _TASK_LOST_TOL:
            return
        # the free joints cannot give the task back what the clip took: the self-motion gives
        # way to the task (SNS's scaling of the secondary part). A joint clipped at its guard
        # leaves the other joints' share of the self-motion moving the task, which the
        # redistribution must cancel; where that drives free joints to their velocity limits
        # the task is lost (0.4-0.6 m/s at a posture pulling a joint past its guard) and the
        # command cycled between that and the free motion. The largest scale (bisection to
        # s_b / 32) at which the task is kept; with none, none (the task alone)
        if self._secondary(a, b, 0.0, lo, hi, out, jacobian) > _TASK_LOST_TOL:
            return
        s_ok, s_bad, at_ok = 0.0, s_b, True  # at_ok: ``out`` holds s_ok's command
        for _ in range(5):
            s = 0.5 * (s_ok + s_bad)
            at_ok = self._secondary(a, b, s, lo, hi, out, jacobian) <= _TASK_LOST_TOL
            if at_ok:
                s_ok = s
            else:
                s_bad = s
        if not at_ok:
            self._secondary(a, b, s_ok, lo, hi, out, jacobian)

    def _secondary(
        self,
        a: np.ndarray,
        b: np.ndarray,
        s: float,
        lo: np.ndarray,
        hi: np.ndarray,
        out: np.ndarray,
        jacobian: np.ndarray | None,
    ) -> float:
        """``out = a + s b``, clipped and redistributed; returns the task velocity lost [m/s]."""
        np.multiply(b, s, out=out)
        out += a
        self.scale_secondary = s
        self._clip(out, lo, hi, jacobian)
        return self.task_velocity_lost

    def _clip(
        self, out: np.ndarray, lo: np.ndarray, hi: np.ndarray, jacobian: np.ndarray | None
    ) -> None:
        """Step 4's clip of ``out`` to ``[lo, hi]``, then step 5 (with ``jacobian``)."""
        target = self._target
        target[:] = out
        np.minimum(out, hi, out=out)
        np.maximum(out, lo, out=out)
        self.redistributed = False
        self.task_velocity_lost = 0.0
        if jacobian is not None:
            free = self._free
            np.equal(out, target, out=free)  # the joints the clip left alone
            if not free.all():
                self._redistribute(jacobian, target, lo, hi, out)

    def _redistribute(
        self, J: np.ndarray, target: np.ndarray, lo: np.ndarray, hi: np.ndarray, out: np.ndarray
    ) -> None:
        """Step 5: give the task velocity ``J (target - out)`` that the clip took back through
        the joints not at a bound (SNS redistribution), clipping and freezing any joint it
        pushes past its bound."""
        free, JF, e, step = self._free, self._JF, self._e, self._step  # free: set by the caller
        for _ in range(self.n):
            np.subtract(target, out, out=step)
            np.matmul(J, step, out=e)
            if not free.any() or float(e @ e) <= 1e-24:
                break
            np.multiply(J, free, out=JF)
            np.matmul(self._pinv.compute(JF, out=self._JFp), e, out=step)
            step *= free
            out += step
            self.redistributed = True
            over = (out > hi) | (out < lo)
            if not over.any():
                break
            np.minimum(out, hi, out=out)
            np.maximum(out, lo, out=out)
            free &= ~over
        np.subtract(target, out, out=step)
        np.matmul(J, step, out=e)
        self.task_velocity_lost = float(np.sqrt(e @ e))
