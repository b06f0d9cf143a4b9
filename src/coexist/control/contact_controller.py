"""ContactController: the contact-aware redundancy controller of the paper (Sec. IV, SPEC 4).

One call of :meth:`ContactController.step` per control period (200 Hz) maps the measured joint
positions and the current contact estimate to a joint-velocity command for the FRI interface.

States (eq. 13), with ``u = xd_dot + K_p (x_d - x)`` and ``P = I - J# J``:

- ``IDLE``  (``||F|| <= F_relax``):          ``dq = J# u + P K_0 (q_d - q)``
- ``RELAX`` (``F_relax < ||F|| <= F_abort``):
  ``dq = J# u + P (K_0 (q_d - q) + J_c# K_f F)`` (eq. 12)
- ``ABORT`` (``||F|| > F_abort``):            ``dq = J_c# xc_dot + P_c K_n (q_c,d - q)`` with the
  admittance ``xc_dot = K_a (F + K_e (x_c,d - x_c))`` (eqs. 6, 7), capped at
  ``max_contact_speed``; the task is abandoned and its clock frozen.
- ``SAFE_STOP`` (ours): a contact is being handled (residual flag or ``||F|| > F_relax``) but no
  contact point newer than ``point_timeout`` exists (vision lost, occlusion). Without a point
  there is no trustworthy ``J_c`` (and the observer's ``F`` is built on one), so the controller
  neither moves along a stale ``J_c`` nor keeps a task that may be pushing into the obstacle: it
  brings the last command linearly to zero in ``N_s`` periods and holds still. It leaves to ABORT
  as soon as a fresh point arrives while the contact persists (the task is already abandoned), or
  resumes the task once the contact has been over for ``release_dwell``. (Measured and not kept:
  leaving a stop that began in IDLE or RELAX to RELAX when the force is at most ``F_abort``, as
  the paper keeps its task under a light push. Over 13 drawn scenarios with such a stop the two
  light pushes seen late then relaxed, but four strong pushes, first seen under 25 N, stayed in
  relax while their true force reached 27-40 N for 0.1-0.18 s, estimated at 11-22 N at most (on
  link 3 the force along the line through the shoulder is unobservable): the abort after a stop
  is the safer exit.)

Contact point. A point given in ``ContactInput`` is stored as a *material point* of its link
(link-frame coordinates); ``x_c`` and ``J_c = [I  -S(x_c - x_i)] J_i`` (eq. 10) are re-evaluated at
the current ``q`` each period, so a point that is a few frames old still follows the link.
Contact onset ``t_c`` is the first period of the episode in which the contact is seen (residual
flag or ``||F|| > F_relax``); ``q_c,d = q(t_c)`` and ``x_c,d`` is the position of the contact's
material point at ``q_c,d``, so ``x_c,d - x_c`` is exactly how far the robot has yielded at the
contact (our reading of eqs. 6-7: "x_c,d = x_c(t_c)" for a point that vision may refine later).
In ABORT the admittance acts on the material point captured at the switch.

Transitions:
- into ABORT, eq. 14: ``dq_tr(h) = (h / N_s) dq_adm(h) + (1 - h / N_s) dq_abort``, ``h = 1..N_s``,
  ``dq_abort`` the last command; the state is ABORT from the first period in which
  ``||F|| > F_abort``.
- back to IDLE from ABORT when ``||F|| <= f_release`` (default ``F_relax``) and
  ``||x_c,d - x_c|| <= admittance_tolerance``; and from SAFE_STOP as described above. Beyond
  the paper: with no force left (``RETURN_MAX_FORCE_N``), an admittance error over
  ``RETURN_MIN_ERROR_M`` that does not shrink for ``RETURN_STALL_S`` (a shove drove joints into
  their guards, where the clipped motion may not reach ``x_c,d``) hands the return to joint
  space, ``dq = RETURN_GAIN (q_c,d - q)`` capped at ``RETURN_SPEED``, blended as eq. 14, and
  the arm is back when every joint is within ``RETURN_TOL_RAD`` of ``q_c,d``. So does a return
  that reaches ``x_c,d`` in a posture over ``RETURN_POSTURE_RAD`` off ``q_c,d`` which a
  kinematic flow of the task and its null space does not lead back (another elbow branch; see
  ``RETURN_POSTURE_RAD``), and it is back at ``q_c,d`` only. The task resumes
  where it was abandoned: a minimum-jerk re-entry (peak ``resume_speed``) brings
  ``x_d`` from the current end-effector position back to ``x_d(tau_a)``, then the trajectory clock
  restarts at ``tau_a`` with its rate ramped 0 -> 1 over ``resume_ramp_time`` (continuous
  ``xd_dot``); the command is blended over ``N_s`` periods as in eq. 14 (no jump in ``dq``).
  A new contact is then handled again like the first one.
- RELAX <-> IDLE switch as in the paper (eq. 12), without blending; the task clock runs on.

The force the relax and abort motions answer is ``F`` low-passed at ``force_filter_hz`` (5 Hz;
not in the paper); the state machine's thresholds see ``F`` itself. Without it the 200 Hz loop
command -> arm -> residual -> ``F`` -> command has a gain over 1 at 100 Hz: ``F`` reads the
inertia of the hand the arm pushes back and, with an inexact model, the arm's own acceleration,
and the command reverses every period (see :class:`~coexist.control.ControllerConfig`).

Discrete time, eq. 15: ``dq_c,k = dq_k + lambda P_k dq_c,k-1`` with ``P_k`` the null-space projector
of the task being executed (``P`` in IDLE/RELAX, ``P_c`` in ABORT — in abort the contact is the
task). Then :class:`~coexist.control.joint_limiter.JointLimiter` enforces velocity and position
limits (null-space part scaled first).

Bad input: non-finite or wrongly shaped ``q``, force or point raise
:class:`~coexist.errors.InputError`; an unknown link raises
:class:`~coexist.errors.UnknownNameError`; time going backwards raises ``InputError``. A point on
the fixed base (``J_c = 0``) is unusable and treated as "no contact point"; a rank-deficient
``J_c`` (links near the base, a point on a joint axis) is handled by the damped pseudoinverse,
which gives no motion along the lost directions.
"""

from __future__ import annotations

import math
from enum import StrEnum
from typing import NamedTuple

import numpy as np
import pinocchio as pin

from coexist._lowpass import ExactLowPass
from coexist._vec import norm
from coexist.control.controller_config import ControllerConfig
from coexist.control.damped_pseudoinverse import DampedPseudoinverse
from coexist.control.joint_limiter import JointLimiter
from coexist.control.trajectory import Trajectory, min_jerk
from coexist.errors import InputError
from coexist.robot.model import RobotModel

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED

# Beyond the paper: the return after an abort whose admittance stalls. Released (force at most
# f_release), the admittance pulls the contact point back to x_c,d; where a shove drove the
# arm into joint guards, the clipped motion may never get there (found by
# examples/random_scenarios.py: a Panda 0.7 m from its anchor with joints 1, 2 and 4 at their
# guards, the error growing to 1.2 m). Then the arm goes back to q_c,d in joint space.
RETURN_STALL_S = 1.0  # no progress for this long switches the return to joint space [s]
RETURN_PROGRESS = 0.1  # progress: the admittance error falls by this fraction of itself [-]
# only an error this large can stall [m]: twice the default admittance_tolerance. The
# admittance's own tail shrinks by K_a K_e = 1.75 1/s, far over RETURN_PROGRESS per second, but
# a force estimate's bias under a model mismatch holds it where K_e e equals the bias (0.15 N at
# 4.4 cm: `paper` with mass_spread 0.05, the identification and inertia_uncertainty 0.1, joints
# 1 and 3 at their guards, stayed in abort from 48.8 s to the end with 0.05 here)
RETURN_MIN_ERROR_M = 0.01
# only with no force left: while a light touch (up to f_release) holds the arm, the admittance
# is yielding to it, not stalled [N]
RETURN_MAX_FORCE_N = 1.0
RETURN_GAIN = 1.0  # joint-space return, dq = gain (q_c,d - q) [1/s] ...
RETURN_SPEED = 0.25  # ... its fastest joint at most this fast [rad/s] (the residual thresholds
# were calibrated on the task's motion: a faster return gave a false alarm on the Panda)
RETURN_TOL_RAD = 0.01  # back at q_c,d: every joint within this [rad]
# Back at x_c,d, the arm may hold another posture than q_c,d's. Where the task's own motion
# and its null space lead back to it (a shoulder turned about the base by a push on link 3:
# `paper`'s link-3 abort, joint 1 2.1 rad off), the task resumes as usual; where they cannot
# (a box that pushed the elbow through straight: joint 4 from -1.45 to +1.47 rad, the two
# elbow branches apart for the end effector's position), the arm resumed in the other branch
# and its posture drifted towards the guards. A posture more than RETURN_POSTURE_RAD off is
# tested by a kinematic flow of POSTURE_FLOW_S at POSTURE_FLOW_DT (the end effector to where
# it was at q_c,d, the null space towards q_c,d, both at the guards); if it does not end within
# POSTURE_FLOW_TOL_RAD of q_c,d, the arm goes back in joint space.
RETURN_POSTURE_RAD = 0.5  # [rad]
POSTURE_FLOW_S = 3.0  # [s] (150 steps, once per such return: control.posture_test_ms 3.8 ms)
POSTURE_FLOW_DT = 0.02  # [s]
POSTURE_FLOW_TOL_RAD = 0.2  # [rad]


class ControlState(StrEnum):
    """State of the contact controller (eq. 13, plus the safe stop)."""

    IDLE = "idle"
    RELAX = "relax"
    ABORT = "abort"
    SAFE_STOP = "safe_stop"


class ContactInput(NamedTuple):
    """What the observer and the vision give the controller at one period.

    Attributes:
        force: (3,) estimated contact force ``F_hat`` in the world frame [N].
        link: link the contact point is on (None when vision has no point).
        point: (3,) contact point in the world frame [m] (None when vision has no point).
        detected: the residual detector's flag (eq. 4).
        t_point: time stamp of ``point`` [s] (None: taken as the current time).
        motion_force: (3,) the force the relax term and the admittance answer [N], when it
            differs from ``force`` (e.g. eq. 5's observable part, while ``force``, which the
            thresholds see, also holds what a prior filled in); None: ``force``.
    """

    force: np.ndarray
    link: str | None = None
    point: np.ndarray | None = None
    detected: bool = True
    t_point: float | None = None
    motion_force: np.ndarray | None = None


class ControlOutput(NamedTuple):
    """One control period's result (arrays are fresh copies, safe to keep).

    Attributes:
        dq: (n,) joint velocity command [rad/s], within the velocity and position limits.
        state: the controller state after this period.
        x: (3,) end-effector position [m].
        x_d: (3,) desired end-effector position [m] (in ABORT / SAFE_STOP: where the task was
            abandoned).
        admittance_error: (3,) ``x_c,d - x_c`` [m] during a contact episode (RELAX, ABORT),
            zeros otherwise.
        task_error: ``||x_d - x||`` [m].
    """

    dq: np.ndarray
    state: ControlState
    x: np.ndarray
    x_d: np.ndarray
    admittance_error: np.ndarray
    task_error: float


def _vec3(name: str, v: object) -> np.ndarray:
    if type(v) is np.ndarray and v.dtype == np.float64 and v.shape == (3,):
        if math.isfinite(float(v @ v)):
            return v
    arr = np.asarray(v, dtype=float)
    if arr.shape != (3,):
        raise InputError(f"contact {name} must have shape (3,), got {arr.shape}")
    if not np.isfinite(arr).all():
        raise InputError(f"contact {name} must be finite, got {arr.tolist()}")
    return arr


class ContactController:
    """Three-state contact-aware redundancy controller (idle / relax / abort, + safe stop).

    Args:
        robot: the arm's kinematics (the controller keeps its own Pinocchio data).
        trajectory: desired end-effector trajectory, sampled on the controller's task clock.
        config: gains and thresholds (defaults: the paper's).
        q_d: (n,) desired posture of the null-space term [rad]; default: ``q`` at the first step.
    """

    def __init__(
        self,
        robot: RobotModel,
        trajectory: Trajectory,
        config: ControllerConfig | None = None,
        q_d: np.ndarray | None = None,
    ) -> None:
        self.robot = robot
        self.trajectory = trajectory
        self.config = cfg = config if config is not None else ControllerConfig()
        n = self.n = robot.n
        self._model = robot.model
        self._data = robot.model.createData()
        self._data_cd = robot.model.createData()  # kinematics at q_c,d
        self._ee = robot.frame_id(robot.ee_frame)
        self._q_d_given = None if q_d is None else robot.check_q(q_d, "q_d").copy()
        self.k_p = cfg.gain("k_p", 3)
        self.k_0 = cfg.gain("k_0", n)
        self.k_f = cfg.gain("k_f", 3)
        self.k_a = cfg.gain("k_a", 3)
        self.k_e = cfg.gain("k_e", 3)
        self.k_n = cfg.gain("k_n", n)
        self._f_release = cfg.release_force
        self.task_pinv = DampedPseudoinverse(3, n, cfg.task_sigma_threshold, cfg.task_damping_max)
        # the same for the posture test's flow (its own: the task's reports its last values)
        self._flow_pinv = DampedPseudoinverse(3, n, cfg.task_sigma_threshold, cfg.task_damping_max)
        self.contact_pinv = DampedPseudoinverse(
            3, n, cfg.contact_sigma_threshold, cfg.contact_damping_max
        )
        self.limiter = JointLimiter(
            robot,
            cfg.control_period,
            cfg.velocity_margin,
            cfg.limit_margin,
            cfg.limit_deceleration,
            None if cfg.max_acceleration is None else cfg.gain("max_acceleration", n),
            cfg.task_sigma_threshold,
            cfg.task_damping_max,
        )
        # buffers
        self._x = np.empty(3)
        self._xd = np.empty(3)
        self._vd = np.empty(3)
        self._u = np.empty(3)
        self._Jp = np.empty((n, 3))
        self._P = np.empty((n, n))
        self._Jc = np.empty((3, n))
        self._Jcp = np.empty((n, 3))
        self._Pc = np.empty((n, n))
        self._S = np.zeros((3, 3))
        self._xc = np.empty(3)
        self._xcd = np.empty(3)
        self._e_adm = np.zeros(3)
        self._w3 = np.empty(3)
        self._wn = np.empty(n)
        self._a = np.empty(n)
        self._b = np.empty(n)
        self._dq = np.zeros(n)
        self._zero3 = np.zeros(3)
        self._df = np.empty(3)
        self._force_filter = (
            None
            if cfg.force_filter_hz is None
            else ExactLowPass(2.0 * math.pi * float(cfg.force_filter_hz))
        )
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Back to the initial state: IDLE, task clock at 0 (restarts on the next step)."""
        self.state = ControlState.IDLE
        self.q_d = None if self._q_d_given is None else self._q_d_given.copy()
        self._t_prev: float | None = None
        self._dq_prev = np.zeros(self.n)
        # task clock: tau = tau_base + g(t - t_base), g = identity or a 0 -> 1 rate ramp
        self._mode = "track"  # "track" | "frozen" | "reentry"
        self._tau_base = 0.0
        self._t_base: float | None = None
        self._ramp = False
        self._tau = 0.0
        self._reentry: tuple[np.ndarray, np.ndarray, float, float] | None = None
        # contact bookkeeping
        self._pt_fid = -1  # material point: frame id, link-frame coordinates, time stamp
        self._pt_local = np.zeros(3)
        self._pt_time = -math.inf
        self._need_since: float | None = None
        self._over_since: float | None = None
        self._recovered_since: float | None = None
        # abort after the release: since when the admittance error has not shrunk [s], the
        # squared error it must get under to count as progress [m^2], and whether the arm
        # goes back to q_c,d in joint space instead (see _check_return)
        self._stall_since: float | None = None
        self._stall_e2 = math.inf
        self._joint_return = False
        self._posture_checked = False  # whether this return's posture was tested
        self._posture_return = False  # whether the joint-space return is for the posture
        #: aborts whose return went to joint space because the posture could not come back
        self.posture_returns = 0
        self._relax_low_since: float | None = None
        self._f_motion = np.zeros(3)  # the force the relax and abort motions use [N]
        self.q_cd: np.ndarray | None = None
        self._onset_fk = False
        self._anchor_fid = -1
        self._anchor_local = np.zeros(3)
        self.x_cd = np.zeros(3)
        # transitions
        self._blend_h = 0
        self._blend_n = 0
        self._blend_from = np.zeros(self.n)
        self._stop_h = 0
        self._stop_from = np.zeros(self.n)

    @property
    def task_time(self) -> float:
        """The trajectory clock ``tau`` [s] (stops in ABORT / SAFE_STOP, re-timed on resume)."""
        return self._tau

    # ------------------------------------------------------------------ helpers
    def _point_world(self, fid: int, local: np.ndarray, data: pin.Data, out: np.ndarray) -> None:
        M = data.oMf[fid]
        np.matmul(M.rotation, local, out=out)
        out += M.translation

    def _contact_jacobian(self, fid: int, xc: np.ndarray) -> np.ndarray:
        """``J_c = [I  -S(x_c - x_i)] J_i`` (eq. 10) at the current kinematics, into ``_Jc``."""
        J6 = pin.getFrameJacobian(self._model, self._data, fid, _LWA)
        r = xc - self._data.oMf[fid].translation
        S = self._S
        S[0, 1], S[0, 2] = -r[2], r[1]
        S[1, 0], S[1, 2] = r[2], -r[0]
        S[2, 0], S[2, 1] = -r[1], r[0]
        Jc = self._Jc
        np.matmul(S, J6[3:], out=Jc)
        np.subtract(J6[:3], Jc, out=Jc)
        return Jc

    def _projector(self, Jp: np.ndarray, J: np.ndarray, out: np.ndarray) -> np.ndarray:
        np.matmul(Jp, J, out=out)
        np.negative(out, out=out)
        out.flat[:: self.n + 1] += 1.0
        return out

    def _tau_at(self, t: float) -> float:
        assert self._t_base is not None
        s = t - self._t_base
        if not self._ramp:
            return self._tau_base + s
        T = self.config.resume_ramp_time
        if s >= T:
            return self._tau_base + s - 0.5 * T
        u = max(s, 0.0) / T
        return self._tau_base + T * u**3 * (1.0 - 0.5 * u)

    def _rate_at(self, t: float) -> float:
        assert self._t_base is not None
        if not self._ramp:
            return 1.0
        u = (t - self._t_base) / self.config.resume_ramp_time
        return 1.0 if u >= 1.0 else (0.0 if u <= 0.0 else u * u * (3.0 - 2.0 * u))

    def _desired(self, t: float) -> None:
        """``x_d``, ``xd_dot`` of the current mode into ``_xd``, ``_vd``."""
        if self._mode == "reentry":
            assert self._reentry is not None
            start, delta, t0, T = self._reentry
            if t - t0 < T:
                s, ds = min_jerk((t - t0) / T)
                np.multiply(delta, s, out=self._xd)
                self._xd += start
                np.multiply(delta, ds / T, out=self._vd)
                return
            # re-entry done: restart the clock at tau_a with a rate ramp
            self._mode, self._ramp = "track", True
            self._tau_base, self._t_base = self._tau, t0 + T
        if self._mode == "track":
            self._tau = self._tau_at(t)
            self.trajectory.sample(self._tau, self._xd, self._vd)
            rate = self._rate_at(t)
            if rate != 1.0:
                self._vd *= rate
        else:  # frozen
            self.trajectory.sample(self._tau, self._xd, self._vd)
            self._vd[:] = 0.0

    def _freeze(self) -> None:
        if self._mode == "track":
            self._mode = "frozen"
        elif self._mode == "reentry":
            self._mode = "frozen"  # tau still holds where the task was abandoned

    def _start_blend(self) -> None:
        self._blend_from[:] = self._dq_prev
        self._blend_h = 0
        self._blend_n = self.config.n_s

    def _onset_kinematics(self) -> None:
        if not self._onset_fk and self.q_cd is not None:
            pin.framesForwardKinematics(self._model, self._data_cd, self.q_cd)
            self._onset_fk = True

    def _enter_abort(self, q: np.ndarray) -> None:
        if self.q_cd is None:
            self.q_cd = q.copy()
        self._onset_kinematics()
        self._anchor_fid = self._pt_fid
        self._anchor_local[:] = self._pt_local
        self._recovered_since = None
        self._reset_return()
        self._point_world(self._anchor_fid, self._anchor_local, self._data_cd, self.x_cd)
        self._freeze()
        self._start_blend()  # eq. 14
        self.state = ControlState.ABORT

    def _reset_return(self) -> None:
        """No stall counted, and the return by the admittance."""
        self._stall_since, self._stall_e2, self._joint_return = None, math.inf, False
        self._posture_checked = self._posture_return = False

    def _check_return(self, t: float, f_norm: float, e2: float) -> None:
        """In ABORT: switch the return to joint space when, with no force left
        (``RETURN_MAX_FORCE_N``), the squared admittance error ``e2`` [m^2] (over
        ``RETURN_MIN_ERROR_M^2``) has not shrunk by ``RETURN_PROGRESS`` of the error in
        ``RETURN_STALL_S``; back to the admittance when a force over ``f_release`` returns."""
        if f_norm > self._f_release:
            self._reset_return()
            return
        if self._joint_return:
            return
        if f_norm > RETURN_MAX_FORCE_N or e2 <= RETURN_MIN_ERROR_M**2:
            self._stall_since, self._stall_e2 = None, math.inf  # yielding, or its tail
            return
        if self._stall_since is None or e2 < self._stall_e2:
            # progress: the error fell under (1 - RETURN_PROGRESS) of where it stood
            self._stall_since = t
            self._stall_e2 = e2 * (1.0 - RETURN_PROGRESS) ** 2
        elif t - self._stall_since >= RETURN_STALL_S - 1e-9:
            self._joint_return = True
            self._start_blend()  # from the admittance's last command (eq. 14)

    def _posture_lost(self, q: np.ndarray) -> bool:
        """Once per return: whether ``q`` [rad] is over ``RETURN_POSTURE_RAD`` from ``q_c,d``
        on some joint and a kinematic flow from it does not come back (see
        ``RETURN_POSTURE_RAD``). Allocates: it runs once, when a return completes."""
        if self._joint_return or self._posture_checked or self.q_cd is None:
            return False
        self._posture_checked = True
        q_cd = self.q_cd
        if float(np.max(np.abs(q - q_cd))) <= RETURN_POSTURE_RAD:
            return False
        robot, lim = self.robot, self.limiter
        x_goal = robot.ee_position(q_cd)
        qs = q.copy()
        eye = np.eye(robot.n)
        for _ in range(int(round(POSTURE_FLOW_S / POSTURE_FLOW_DT))):
            J = robot.ee_jacobian(qs)
            Jp = self._flow_pinv.compute(J)  # the task's damped pseudoinverse
            dq = Jp @ (self.k_p * (x_goal - robot.ee_position(qs)))
            dq += (eye - Jp @ J) @ (self.k_0 * (q_cd - qs))
            top = float(np.max(np.abs(dq / lim.v_max)))
            if top > 1.0:
                dq /= top
            qs = np.clip(qs + dq * POSTURE_FLOW_DT, lim.q_lo, lim.q_hi)
        return float(np.max(np.abs(qs - q_cd))) > POSTURE_FLOW_TOL_RAD

    def _enter_safe_stop(self) -> None:
        self._freeze()
        self._stop_from[:] = self._dq_prev
        self._stop_h = 0
        self._blend_n = 0
        self.state = ControlState.SAFE_STOP

    def _resume(self, t: float) -> None:
        """Back to IDLE: re-enter the path where it was left, blend the command."""
        self.trajectory.sample(self._tau, self._xd, self._vd)
        start = self._x.copy()
        delta = self._xd - start
        dist = norm(delta)
        T = max(self.config.resume_min_time, 1.875 * dist / self.config.resume_speed)
        self._reentry = (start, delta, t, T)
        self._mode = "reentry"
        self._start_blend()
        self.q_cd = None
        self._onset_fk = False
        self._need_since = None
        self._over_since = None
        self.state = ControlState.IDLE

    # ------------------------------------------------------------------ the control step
    def step(self, t: float, q: np.ndarray, contact: ContactInput | None) -> ControlOutput:
        """One control period at time ``t`` [s] with joint positions ``q`` (n,) [rad].

        Returns the joint-velocity command and the controller's view of the task and contact.
        """
        cfg = self.config
        q = self.robot.check_q(q)
        t = float(t)
        if not math.isfinite(t):
            raise InputError(f"time must be finite, got {t}")
        if self._t_prev is not None and t < self._t_prev:
            raise InputError(f"time went backwards: {t} s after {self._t_prev} s")
        if self._t_prev is None:
            self._t_base = t
            if self.q_d is None:
                self.q_d = q.copy()
        # the period since the last step [s] (the force filter's time step)
        dt = cfg.control_period if self._t_prev is None else t - self._t_prev
        self._t_prev = t

        # kinematics: one pass for every Jacobian of this period
        model, data = self._model, self._data
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacements(model, data)
        J = pin.getFrameJacobian(model, data, self._ee, _LWA)[:3]
        x = self._x
        x[:] = data.oMf[self._ee].translation

        # contact input
        f = fm = self._zero3
        f_norm = 0.0
        detected = False
        if contact is not None:
            f = fm = _vec3("force", contact.force)
            f_norm = norm(f)
            if contact.motion_force is not None:
                fm = _vec3("motion_force", contact.motion_force)
            detected = bool(contact.detected)
            if contact.point is not None:
                if contact.link is None:
                    raise InputError("a contact point needs the link it is on (link is None)")
                fid = self.robot.frame_id(contact.link)
                p = _vec3("point", contact.point)
                tp = t if contact.t_point is None else float(contact.t_point)
                if not math.isfinite(tp):
                    raise InputError(f"t_point must be finite, got {contact.t_point}")
                if (
                    t - tp <= cfg.point_timeout
                    and tp >= self._pt_time - 1e-12
                    and model.frames[fid].parentJoint > 0  # a point on the fixed base cannot move
                ):
                    M = data.oMf[fid]
                    self._pt_local[:] = M.rotation.T @ (p - M.translation)
                    self._pt_fid, self._pt_time = fid, tp
        # the force the motion answers: low-passed (force_filter_hz), the states see F itself
        if self._force_filter is None:
            self._f_motion[:] = fm
        else:
            self._df[:] = fm
            self._force_filter.step(self._f_motion, self._df, dt)
        need = detected or f_norm > cfg.f_relax
        if need:
            if self._need_since is None:
                self._need_since = t
            self._over_since = None
        else:
            self._need_since = None
            if self._over_since is None:
                self._over_since = t
        point_ok = self._pt_fid >= 0 and t - self._pt_time <= cfg.point_timeout
        vision_failed = (
            need
            and not point_ok
            and self._need_since is not None
            and t - self._need_since > cfg.point_timeout
        )

        # state machine (eq. 13 + safe stop)
        st = self.state
        if st is ControlState.IDLE:
            if need and self.q_cd is None:
                self.q_cd = q.copy()  # contact onset t_c
                self._onset_fk = False
            elif not need:
                self.q_cd = None
                self._onset_fk = False
            if vision_failed:
                self._enter_safe_stop()
            elif point_ok and f_norm > cfg.f_abort:
                self._enter_abort(q)
            elif point_ok and f_norm > cfg.f_relax:
                self.state = ControlState.RELAX
        elif st is ControlState.RELAX:
            if vision_failed:
                self._enter_safe_stop()
            elif f_norm > cfg.f_abort and point_ok:
                self._enter_abort(q)
            elif f_norm <= cfg.f_relax - cfg.relax_hysteresis:
                # leave RELAX only once the push has stayed low for relax_dwell
                if self._relax_low_since is None:
                    self._relax_low_since = t
                if t - self._relax_low_since >= cfg.relax_dwell - 1e-9:
                    self._relax_low_since = None
                    self.state = ControlState.IDLE
                    if not need:
                        self.q_cd = None
                        self._onset_fk = False
            else:
                self._relax_low_since = None
        elif st is ControlState.ABORT:
            if vision_failed:
                self._enter_safe_stop()
            else:
                self._point_world(self._anchor_fid, self._anchor_local, data, self._xc)
                np.subtract(self.x_cd, self._xc, out=self._e_adm)
                e2 = float(self._e_adm @ self._e_adm)
                self._check_return(t, f_norm, e2)
                back = e2 <= cfg.admittance_tolerance**2
                if self._joint_return:  # x_c,d is x_c at q_c,d: back when q is (and only
                    # then where the return is for the posture: x_c may be at x_c,d already)
                    assert self.q_cd is not None
                    at_q_cd = float(np.max(np.abs(q - self.q_cd))) <= RETURN_TOL_RAD
                    back = at_q_cd or (back and not self._posture_return)
                if f_norm <= self._f_release and back and self._posture_lost(q):
                    # back at x_c,d in a posture the task cannot lead back to q_c,d
                    self._joint_return = self._posture_return = True
                    self.posture_returns += 1
                    self._start_blend()  # from the admittance's last command (eq. 14)
                    back = False
                if f_norm <= self._f_release and back:
                    if self._recovered_since is None:
                        self._recovered_since = t
                    if t - self._recovered_since >= cfg.release_dwell - 1e-9:
                        self._resume(t)
                else:
                    self._recovered_since = None
        else:  # SAFE_STOP
            if not need:
                assert self._over_since is not None
                if t - self._over_since >= cfg.release_dwell - 1e-9:
                    self._resume(t)
            elif point_ok:
                self._enter_abort(q)

        self._desired(t)
        xd, vd = self._xd, self._vd
        st = self.state
        a, b, wn = self._a, self._b, self._wn
        lam = cfg.forgetting
        joint_return = st is ControlState.ABORT and self._joint_return

        if st is ControlState.IDLE or st is ControlState.RELAX:
            Jp = self.task_pinv.compute(J, out=self._Jp)
            P = self._projector(Jp, J, self._P)
            # u = xd_dot + K_p (x_d - x)   (eq. 11)
            u = self._u
            np.subtract(xd, x, out=u)
            u *= self.k_p
            u += vd
            np.matmul(Jp, u, out=a)
            # q0_dot = K_0 (q_d - q) [+ J_c# K_f F in relax]   (eq. 12), + lambda dq_prev (eq. 15)
            assert self.q_d is not None  # set at the first step
            np.subtract(self.q_d, q, out=wn)
            wn *= self.k_0
            if st is ControlState.RELAX:
                self._point_world(self._pt_fid, self._pt_local, data, self._xc)
                Jc = self._contact_jacobian(self._pt_fid, self._xc)
                Jcp = self.contact_pinv.compute(Jc, out=self._Jcp)
                np.multiply(self.k_f, self._f_motion, out=self._w3)
                wn += Jcp @ self._w3
                self._onset_kinematics()
                if self._onset_fk:
                    self._point_world(self._pt_fid, self._pt_local, self._data_cd, self._xcd)
                    np.subtract(self._xcd, self._xc, out=self._e_adm)
            else:
                self._e_adm[:] = 0.0
            wn += lam * self._dq_prev
            np.matmul(P, wn, out=b)
        elif joint_return:
            # released, but the admittance stalled (joints at their guards, x_c,d out of
            # reach along the clipped motion): straight back to q_c,d in joint space, which
            # lies within the limits
            assert self.q_cd is not None
            np.subtract(self.q_cd, q, out=a)
            a *= RETURN_GAIN
            top = float(np.max(np.abs(a)))
            if top > RETURN_SPEED:
                a *= RETURN_SPEED / top
            b[:] = 0.0
        elif st is ControlState.ABORT:
            xc = self._xc
            self._point_world(self._anchor_fid, self._anchor_local, data, xc)
            Jc = self._contact_jacobian(self._anchor_fid, xc)
            Jcp = self.contact_pinv.compute(Jc, out=self._Jcp)
            Pc = self._projector(Jcp, Jc, self._Pc)
            e = self._e_adm
            np.subtract(self.x_cd, xc, out=e)
            # F_a = F + K_e (x_c,d - x_c),  xc_dot = K_a F_a   (eq. 6)
            xcd = self._w3
            np.multiply(self.k_e, e, out=xcd)
            xcd += self._f_motion
            xcd *= self.k_a
            speed = norm(xcd)
            if speed > cfg.max_contact_speed:
                xcd *= cfg.max_contact_speed / speed
            np.matmul(Jcp, xcd, out=a)  # eq. 7
            assert self.q_cd is not None
            np.subtract(self.q_cd, q, out=wn)
            wn *= self.k_n
            wn += lam * self._dq_prev  # eq. 15 with P_c
            np.matmul(Pc, wn, out=b)
        else:  # SAFE_STOP: linear ramp of the last command to zero in N_s periods
            self._e_adm[:] = 0.0
            if self._stop_h < cfg.n_s:
                self._stop_h += 1
            np.multiply(self._stop_from, 1.0 - self._stop_h / cfg.n_s, out=a)
            b[:] = 0.0

        if self._blend_h < self._blend_n:  # eq. 14 (and the resume blend)
            self._blend_h += 1
            alpha = self._blend_h / self._blend_n
            a *= alpha
            a += (1.0 - alpha) * self._blend_from
            b *= alpha

        # the primary task's Jacobian, for the limiter's redistribution at a joint's guard,
        # and its null-space projector, for braking a self-motion within max_acceleration
        # (neither in a safe stop or a joint-space return: no task then)
        J_task: np.ndarray | None
        P_task: np.ndarray | None
        if st is ControlState.SAFE_STOP or joint_return:
            J_task = P_task = None
        elif st is ControlState.ABORT:
            J_task, P_task = Jc, Pc
        else:
            J_task, P_task = J, P
        if not cfg.limit_redistribution:
            J_task = None
        dq = self.limiter.apply(q, a, b, self._dq, self._dq_prev, J_task, P_task)
        self._dq_prev[:] = dq
        diff = self._u
        np.subtract(xd, x, out=diff)
        return ControlOutput(
            dq.copy(),
            self.state,
            x.copy(),
            xd.copy(),
            self._e_adm.copy(),
            norm(diff),
        )
