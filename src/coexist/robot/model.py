"""RobotModel: kinematics and rigid-body dynamics of a fixed-base arm on Pinocchio.

Conventions (SPEC section 1): ``M(q) ddq + C(q, dq) dq + g(q) = tau + tau_c`` with ``C`` the
Christoffel factorisation (so ``Mdot - 2C`` is skew-symmetric), world frame with gravity along -z,
Jacobians *world-aligned* (linear velocity of the link origin and angular velocity, both in world
coordinates). SI units everywhere: [m], [rad], [s], [N], [Nm].

Hot-path methods take ``out=`` buffers so that a 200 Hz loop allocates nothing of its own.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import pinocchio as pin

from coexist.errors import DescriptionError, InputError, UnknownNameError
from coexist.robot.description import RobotDescription
from coexist.robot.friction import JointFriction

_WORLD_ALIGNED = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


def skew(v: np.ndarray) -> np.ndarray:
    """The (3, 3) matrix ``S(v)`` with ``S(v) w = v x w``."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


class Dynamics(NamedTuple):
    """Buffers of :meth:`RobotModel.dynamics` (also usable as ``out=``)."""

    M: np.ndarray  # (n, n) [kg m^2]
    C: np.ndarray  # (n, n) [kg m^2 / s]
    g: np.ndarray  # (n,) [Nm]
    J: np.ndarray  # (6, n) world-aligned Jacobian of the requested link


class RobotModel:
    """Kinematics and dynamics of one arm.

    Args:
        description: the robot (see :func:`coexist.robot.load_description`).
        base_pose: (4, 4) pose of the robot's base frame in the world [m]; rotations other than
            about z change the direction of gravity in the base frame, which is handled.
        gravity: gravity vector in the world frame [m/s^2].
        friction: joint friction model; ``"default"`` takes the description's, None disables it.
    """

    def __init__(
        self,
        description: RobotDescription,
        base_pose: np.ndarray | None = None,
        gravity: tuple[float, float, float] = (0.0, 0.0, -9.81),
        friction: JointFriction | None | str = "default",
    ) -> None:
        self.description = description
        try:
            if description.mjcf_path is not None:
                full = pin.buildModelFromMJCF(str(description.mjcf_path))
            else:
                full = pin.buildModelFromXML(description.urdf)
        except Exception as exc:  # pinocchio raises plain RuntimeError/ValueError
            raise DescriptionError(f"{description.name}: Pinocchio cannot read it ({exc})") from exc
        if description.locked_joints:
            ids = []
            q_ref = pin.neutral(full)
            for jname, value in description.locked_joints.items():
                if not full.existJointName(jname):
                    raise UnknownNameError("joint", jname, list(full.names)[1:])
                jid = full.getJointId(jname)
                ids.append(jid)
                q_ref[full.joints[jid].idx_q] = value
            full = pin.buildReducedModel(full, ids, q_ref)
        for j in full.joints[1:]:
            if j.nq != 1 or j.nv != 1:
                raise DescriptionError(
                    f"{description.name}: joint {j.shortname()} has {j.nq} coordinates; "
                    "coexist supports 1-DoF revolute/prismatic joints only"
                )
        self.model = full
        self.base_pose = np.eye(4) if base_pose is None else np.asarray(base_pose, dtype=float)
        if self.base_pose.shape != (4, 4):
            raise InputError(f"base_pose must be (4, 4), got {self.base_pose.shape}")
        base = pin.SE3(self.base_pose[:3, :3], self.base_pose[:3, 3])
        # Put the base into the world: move what hangs on the universe joint.
        for jid in range(1, full.njoints):
            if full.parents[jid] == 0:
                full.jointPlacements[jid] = base * full.jointPlacements[jid]
        for frame in full.frames:
            if frame.parentJoint == 0 and frame.name != "universe":
                frame.placement = base * frame.placement
        full.gravity.linear = np.asarray(gravity, dtype=float)
        self.data = full.createData()
        self.n = full.nv
        self._shape = (self.n,)
        self._triu = np.triu_indices(self.n, 1)
        self.joint_names: tuple[str, ...] = tuple(full.names[1:])
        self.q_min = np.array(full.lowerPositionLimit)
        self.q_max = np.array(full.upperPositionLimit)
        self.dq_max = np.array(full.velocityLimit)
        self.tau_max = np.array(full.effortLimit)
        self.link_names: tuple[str, ...] = tuple(
            f.name for f in full.frames if f.type == pin.FrameType.BODY
        )
        self.friction: JointFriction | None = (
            description.friction if isinstance(friction, str) else friction
        )
        if isinstance(friction, str) and friction != "default":
            raise InputError(
                f"friction must be a JointFriction, None or 'default', not {friction!r}"
            )
        self.ee_frame = description.ee_frame
        self._frame_ids = {name: full.getFrameId(name) for name in self.link_names}
        self._poses_ids: dict[tuple[str, ...], list[int]] = {}
        self._ee_id = self.frame_id(self.ee_frame)
        self._J6 = np.zeros((6, self.n))
        self._IS = np.hstack([np.eye(3), np.zeros((3, 3))])

    def with_inertial_parameters(
        self, parameters: np.ndarray, friction: JointFriction | None | str = "same"
    ) -> RobotModel:
        """A copy of this model (same kinematics, base pose and gravity; ``friction``: the
        friction model of the copy, ``"same"``: this model's) whose
        bodies have ``parameters``, (10 nb,) in Pinocchio's order per body (m [kg], m c
        [kg m], Ixx, Ixy, Iyy, Ixz, Iyz, Izz [kg m^2] about the joint frame), e.g. those of
        :func:`coexist.robot.identification.identify_inertial_parameters`.

        Raises:
            InputError: the wrong number of parameters, non-finite ones, or a body whose mass
                is not > 0.
        """
        if isinstance(friction, str) and friction != "same":
            raise InputError(f"friction must be a JointFriction, None or 'same', not {friction!r}")
        p = np.asarray(parameters, dtype=float)
        nb = self.model.njoints - 1
        if p.shape != (10 * nb,) or not np.isfinite(p).all():
            raise InputError(
                f"parameters must be 10 finite values per body, ({10 * nb},); got {p.shape}"
            )
        masses = p[::10]
        if np.any(masses <= 0):
            raise InputError(
                f"every body's mass must be > 0 [kg], got {masses.round(4).tolist()} (an "
                "identification with a smaller prior_rel stays nearer the model's values)"
            )
        out = RobotModel(
            self.description,
            base_pose=self.base_pose,
            gravity=tuple(float(g) for g in self.model.gravity.linear),  # type: ignore[arg-type]
            friction=self.friction if isinstance(friction, str) else friction,
        )
        for b in range(nb):
            out.model.inertias[b + 1] = pin.Inertia.FromDynamicParameters(p[10 * b : 10 * b + 10])
        out.data = out.model.createData()
        return out

    # ----------------------------------------------------------------- names and checks
    @property
    def name(self) -> str:
        return self.description.name

    def frame_id(self, link: str) -> int:
        """Pinocchio frame id of a link; :class:`UnknownNameError` lists the valid links."""
        try:
            return self._frame_ids[link]
        except KeyError:
            raise UnknownNameError("link", link, self.link_names) from None

    def link_parent_joint(self, link: str) -> int:
        """Index (0-based, into q) of the joint that moves ``link``; -1 for the fixed base."""
        return self.model.frames[self.frame_id(link)].parentJoint - 1

    def check_q(self, q: np.ndarray, name: str = "q") -> np.ndarray:
        """``q`` as a float array of shape (n,), or :class:`InputError` saying what is wrong."""
        # fast path for the 200 Hz loop: the sum is finite iff every entry is (short of an
        # overflow, which the slow path below sorts out), in plain Python: NumPy's dot
        # releases the GIL around BLAS, and a thread beside the loop takes it each time
        if (
            type(q) is np.ndarray
            and q.dtype == np.float64
            and q.shape == self._shape
            and math.isfinite(sum(q.tolist()))
        ):
            return q
        arr = np.asarray(q, dtype=float)
        if arr.shape != (self.n,):
            raise InputError(
                f"{name} must have shape ({self.n},) for {self.name} (joints "
                f"{', '.join(self.joint_names)}), got shape {arr.shape}"
            )
        if not np.isfinite(arr).all():
            bad = np.flatnonzero(~np.isfinite(arr)).tolist()
            raise InputError(f"{name} has non-finite values at joints {bad}: {arr.tolist()}")
        return arr

    def random_configuration(self, rng: np.random.Generator, margin: float = 0.1) -> np.ndarray:
        """A uniform random ``q`` inside the joint limits shrunk by ``margin`` [rad] each side."""
        return rng.uniform(self.q_min + margin, self.q_max - margin)

    def posture(self, arm: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """(n,) ``q`` [rad]: ``arm``'s values for the first joints (a 7-joint arm posture) and
        the middle of their range for the joints past them (a gripper's), kept ``margin``
        [rad] inside the limits where the range allows (else at its middle; an unbounded
        joint's middle is 0)."""
        mid = (self.q_min + self.q_max) / 2
        mid[~np.isfinite(mid)] = 0.0
        q = mid.copy()
        a = np.asarray(arm, dtype=float)[: self.n]
        q[: a.size] = a
        lo = np.minimum(self.q_min + margin, mid)
        hi = np.maximum(self.q_max - margin, mid)
        return np.clip(q, lo, hi)

    # ----------------------------------------------------------------- kinematics
    def _fk(self, q: np.ndarray) -> None:
        pin.forwardKinematics(self.model, self.data, q)
        pin.updateFramePlacements(self.model, self.data)

    def link_pose(self, q: np.ndarray, link: str) -> np.ndarray:
        """(4, 4) world pose of ``link``'s frame [m]."""
        q = self.check_q(q)
        fid = self.frame_id(link)
        self._fk(q)
        return self.data.oMf[fid].homogeneous.copy()

    def link_poses(self, q: np.ndarray, links: tuple[str, ...] | None = None) -> np.ndarray:
        """(k, 4, 4) world poses of ``links`` (default: all links, in ``link_names`` order)."""
        q = self.check_q(q)
        links = self.link_names if links is None else tuple(links)
        ids = self._poses_ids.get(links)
        if ids is None:  # the renderer asks for the same links twice per frame: look up once
            ids = self._poses_ids[links] = [self.frame_id(name) for name in links]
        self._fk(q)
        oMf = self.data.oMf.tolist()  # one conversion of the vector (indexing it is slower)
        return np.array([oMf[i].homogeneous for i in ids])

    def ee_position(self, q: np.ndarray) -> np.ndarray:
        """World position of the end-effector frame [m], shape (3,)."""
        return self.link_pose(q, self.ee_frame)[:3, 3]

    def link_jacobian(self, q: np.ndarray, link: str, out: np.ndarray | None = None) -> np.ndarray:
        """(6, n) geometric Jacobian of ``link``'s origin, world-aligned: rows [v; omega].

        Columns of joints beyond the link are zero.
        """
        q = self.check_q(q)
        fid = self.frame_id(link)
        J = pin.computeFrameJacobian(self.model, self.data, q, fid, _WORLD_ALIGNED)
        if out is None:
            return J.copy()
        out[...] = J
        return out

    def ee_jacobian(self, q: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """(3, n) positional Jacobian of the end-effector frame [m/rad]."""
        J = self.link_jacobian(q, self.ee_frame, out=self._J6)
        if out is None:
            return J[:3].copy()
        out[...] = J[:3]
        return out

    def contact_jacobian(
        self, q: np.ndarray, link: str, point: np.ndarray, out: np.ndarray | None = None
    ) -> np.ndarray:
        """(3, n) Jacobian of a point on ``link`` at world position ``point`` [m] (SPEC eq. 10).

        ``J_c = [I  -S(x_ic)] J_i`` with ``x_ic = point - x_i``, ``x_i`` the link origin.
        """
        q = self.check_q(q)
        point = np.asarray(point, dtype=float)
        if point.shape != (3,) or not math.isfinite(float(point @ point)):
            raise InputError(f"contact point must be a finite (3,) world position, got {point}")
        fid = self.frame_id(link)
        J = pin.computeFrameJacobian(self.model, self.data, q, fid, _WORLD_ALIGNED)
        x, y, z = (point - self.data.oMf[fid].translation).tolist()
        A = self._IS  # [I  -S(x_ic)], identity part preset
        A[0, 4], A[0, 5] = z, -y
        A[1, 3], A[1, 5] = -z, x
        A[2, 3], A[2, 4] = y, -x
        if out is None:
            return A @ J
        np.matmul(A, J, out=out)
        return out

    # ----------------------------------------------------------------- dynamics
    def mass_matrix(self, q: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """(n, n) joint-space inertia matrix M(q) [kg m^2], symmetric."""
        q = self.check_q(q)
        M = pin.crba(self.model, self.data, q)  # upper triangle only
        if out is None:
            out = np.empty((self.n, self.n))
        np.copyto(out, M)
        iu = self._triu
        out[iu[1], iu[0]] = M[iu]
        return out

    def coriolis_matrix(
        self, q: np.ndarray, dq: np.ndarray, out: np.ndarray | None = None
    ) -> np.ndarray:
        """(n, n) Coriolis/centrifugal matrix C(q, dq) (Christoffel symbols) [kg m^2/s]."""
        q = self.check_q(q)
        dq = self.check_q(dq, "dq")
        C = pin.computeCoriolisMatrix(self.model, self.data, q, dq)
        if out is None:
            return C.copy()
        out[...] = C
        return out

    def gravity(self, q: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """(n,) gravity torque g(q) [Nm] (what holds the arm still)."""
        q = self.check_q(q)
        g = pin.computeGeneralizedGravity(self.model, self.data, q)
        if out is None:
            return g.copy()
        out[...] = g
        return out

    def nonlinear_effects(
        self, q: np.ndarray, dq: np.ndarray, out: np.ndarray | None = None
    ) -> np.ndarray:
        """(n,) ``C(q, dq) dq + g(q)`` [Nm]."""
        q = self.check_q(q)
        dq = self.check_q(dq, "dq")
        h = pin.nonLinearEffects(self.model, self.data, q, dq)
        if out is None:
            return h.copy()
        out[...] = h
        return out

    def observer_terms(
        self, q: np.ndarray, dq: np.ndarray, p_out: np.ndarray, h_out: np.ndarray
    ) -> None:
        """Momentum ``p = M dq`` and ``h = C^T dq - g`` [Nm s, Nm] into the given (n,) buffers.

        What the momentum observer needs each sample, in one pass (``q``, ``dq`` checked).
        """
        q = self.check_q(q)
        dq = self.check_q(dq, "dq")
        model, data = self.model, self.data
        M = pin.crba(model, data, q)  # upper triangle only
        iu = self._triu
        M[iu[1], iu[0]] = M[iu]
        np.matmul(M, dq, out=p_out)
        C = pin.computeCoriolisMatrix(model, data, q, dq)
        np.matmul(dq, C, out=h_out)  # C^T dq
        h_out -= pin.computeGeneralizedGravity(model, data, q)

    def momentum(self, q: np.ndarray, dq: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """(n,) generalized momentum ``p = M(q) dq`` [Nm s]."""
        M = self.mass_matrix(q)
        dq = self.check_q(dq, "dq")
        if out is None:
            return M @ dq
        np.matmul(M, dq, out=out)
        return out

    def friction_torque(self, dq: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """(n,) joint friction torque [Nm] of the model's friction model (zero without one)."""
        dq = self.check_q(dq, "dq")
        if self.friction is None:
            if out is None:
                return np.zeros(self.n)
            out[...] = 0.0
            return out
        return self.friction.torque(dq, out=out)

    def inverse_dynamics(
        self,
        q: np.ndarray,
        dq: np.ndarray,
        ddq: np.ndarray,
        with_friction: bool = True,
        out: np.ndarray | None = None,
    ) -> np.ndarray:
        """(n,) joint torque ``M ddq + C dq + g (+ friction)`` for a motion [Nm]."""
        q = self.check_q(q)
        dq = self.check_q(dq, "dq")
        ddq = self.check_q(ddq, "ddq")
        tau = pin.rnea(self.model, self.data, q, dq, ddq)
        if with_friction and self.friction is not None:
            tau = tau + self.friction.torque(dq)
        if out is None:
            return tau.copy()
        out[...] = tau
        return out

    def forward_dynamics(self, q: np.ndarray, dq: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """(n,) joint acceleration for joint torque ``tau`` (no friction) [rad/s^2]."""
        q = self.check_q(q)
        return pin.aba(self.model, self.data, q, self.check_q(dq, "dq"), self.check_q(tau, "tau"))

    def dynamics(
        self, q: np.ndarray, dq: np.ndarray, link: str, out: Dynamics | None = None
    ) -> Dynamics:
        """M, C, g and ``link``'s world-aligned Jacobian in one call (one kinematics pass)."""
        q = self.check_q(q)
        dq = self.check_q(dq, "dq")
        fid = self.frame_id(link)
        if out is None:
            out = Dynamics(
                np.empty((self.n, self.n)),
                np.empty((self.n, self.n)),
                np.empty(self.n),
                np.empty((6, self.n)),
            )
        model, data = self.model, self.data
        M = pin.crba(model, data, q)  # upper triangle only
        np.copyto(out.M, M)
        iu = self._triu
        out.M[iu[1], iu[0]] = M[iu]
        np.copyto(out.C, pin.computeCoriolisMatrix(model, data, q, dq))
        np.copyto(out.g, pin.computeGeneralizedGravity(model, data, q))
        # computeCoriolisMatrix ran forward kinematics and the joint Jacobians at q
        pin.updateFramePlacement(model, data, fid)
        np.copyto(out.J, pin.getFrameJacobian(model, data, fid, _WORLD_ALIGNED))
        return out
